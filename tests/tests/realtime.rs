//! Realtime FOLLOW over vcan0, captured with candump: message rates, control-period jitter,
//! every frame a tractor.dbc message, and the decoded feedback agreeing with the plant's truth.

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use dbc::decoder::{decode, message_by_name};
use gateway::config::FollowLaw;
use std::time::Duration;
use vcan_tests::{
    Capture, bus_lock, make_key, pgn_sa, rates_off_standard, start_plant_and_gateway, work_dir,
};

/// Seconds of FOLLOW after the command.
const RUN_S: f64 = 20.0;

#[test]
fn realtime_follow_rates_decode_and_truth() {
    let _bus = bus_lock();
    let dir = work_dir("realtime_follow");
    let key = make_key(&dir);
    let cap = Capture::start(&dir); // first: every frame of the run is in it
    let gw_s = 1.0 + RUN_S + 1.0;
    let mut lp = start_plant_and_gateway(
        &dir,
        "follow",
        FollowLaw::Smc,
        "realtime",
        &key,
        &[format!("--duration={gw_s}")],
        Some(RUN_S),
    );
    let plant_start = lp.plant_started;
    lp.start_master("master-sim", "realtime", &[format!("--duration={RUN_S}")]);
    lp.master()
        .expect_success(Duration::from_secs_f64(RUN_S + 30.0));
    lp.gateway.expect_success(Duration::from_secs(30));
    let jitter = lp
        .gateway
        .stderr()
        .lines()
        .find(|l| l.contains("control-period jitter"))
        .map(str::to_string);
    let frames = cap.stop();
    lp.plant.expect_success(Duration::from_secs(30)); // ends by its --duration, truth flushed
    println!("realtime_follow: {} frames captured", frames.len());
    println!(
        "realtime_follow: gateway {}",
        jitter.as_deref().unwrap_or("printed no jitter line")
    );
    assert!(
        jitter.is_some(),
        "the gateway printed no control-period jitter on exit"
    );

    // 1. Every frame is a message of tractor.dbc.
    let mut bad = Vec::new();
    for (t, f) in &frames {
        if let Err(e) = decode(f) {
            bad.push(format!("{t:.6} id {:08X}: {e}", f.id()));
        }
    }
    assert!(
        bad.is_empty(),
        "{} frames are not tractor.dbc messages, e.g.\n{}",
        bad.len(),
        bad[..bad.len().min(10)].join("\n")
    );

    // 2. Rates over the engaged, steady part of the run (3 s after the command to 1 s before the end).
    let (w0, w1) = (lp.epoch + 4.0, lp.epoch + 1.0 + RUN_S - 1.0);
    let wrong = rates_off_standard("realtime_follow", &frames, w0, w1);
    assert!(wrong.is_empty(), "rates off by more than 20 %: {wrong:?}");

    // 3. Decoded feedback agrees with the plant's truth (wheel- and ground-based speed).
    let truth = std::fs::read_to_string(dir.join("plant-truth.csv")).expect("plant truth");
    let rows: Vec<(f64, f64)> = truth
        .lines()
        .skip(1)
        .filter_map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            Some((c.get(1)?.parse().ok()?, c.get(7)?.parse().ok()?))
        })
        .collect();
    assert!(rows.len() > 100, "plant truth has {} rows", rows.len());
    let mut checked = 0;
    let mut worst = 0.0f64;
    for (t, f) in &frames {
        let Ok(d) = decode(f) else { continue };
        let sig = match d.message.name {
            "WBSD" => "WheelBasedSpeed",
            "GBSD" => "GroundBasedSpeed",
            _ => continue,
        };
        let Some(v) = d.get(sig).and_then(|s| s.value()) else {
            continue;
        };
        let tp = t - plant_start;
        // The truth row nearest in time within +-0.3 s (process start-up offsets are ms).
        let near: Vec<f64> = rows
            .iter()
            .filter(|(rt, _)| (rt - tp).abs() <= 0.3)
            .map(|(_, s)| (s - v).abs())
            .collect();
        if near.is_empty() {
            continue;
        }
        let e = near.iter().copied().fold(f64::INFINITY, f64::min);
        worst = worst.max(e);
        checked += 1;
        assert!(
            e <= 0.05,
            "{sig} {v:.3} m/s at plant time {tp:.2} s is {e:.3} m/s from the truth"
        );
    }
    println!("realtime_follow: {checked} speed frames agree with the truth (worst {worst:.4} m/s)");
    assert!(
        checked > 100,
        "only {checked} speed frames could be compared with the truth"
    );
    let tsc1 = message_by_name("TSC1").unwrap().pgn;
    assert!(
        frames
            .iter()
            .any(|(_, f)| pgn_sa(f).is_some_and(|(p, _)| p == tsc1)),
        "no TSC1 on the bus"
    );
}
