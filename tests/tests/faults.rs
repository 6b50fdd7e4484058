//! Faults over vcan0 in realtime: the master falls silent, the plant dies, the interface goes
//! down and up, the bus is flooded. Every judgement is made on the frames candump saw.

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use dbc::Frame;
use dbc::decoder::{decode, message_by_name};
use gateway::config::{FollowLaw, GatewayConfig};
use std::process::Command;
use std::time::Duration;
use vcan_tests::{
    Capture, Loop, Proc, bus_lock, make_key, pgn_sa, start_plant_and_gateway, unix_now, work_dir,
};

/// TSC1 period, s.
const PERIOD_S: f64 = 0.01;
/// The gateway's master timeout (GatewayConfig default: 3 missed 2 Hz statuses), s.
const MASTER_TIMEOUT_S: f64 = 1.5;
/// EEC1 period, s.
const EEC1_PERIOD_S: f64 = 0.02;
/// Allowance for process start-up offsets and scheduling in a TCG guest, s.
const MARGIN_S: f64 = 0.3;

fn gateway_sa() -> u8 {
    GatewayConfig::default().identity.preferred_address
}

fn pgn(name: &str) -> u32 {
    message_by_name(name).unwrap().pgn
}

/// TSC1 from the gateway: (time, engine override control mode: 0 disabled, 1 speed control).
fn tsc1_modes(frames: &[(f64, Frame)]) -> Vec<(f64, u8)> {
    let (p, sa) = (pgn("TSC1"), gateway_sa());
    frames
        .iter()
        .filter(|(_, f)| pgn_sa(f) == Some((p, sa)))
        .map(|(t, f)| (*t, f.data()[0] & 0x03))
        .collect()
}

fn sleep_until(unix: f64) {
    let d = unix - unix_now();
    if d > 0.0 {
        std::thread::sleep(Duration::from_secs_f64(d));
    }
}

/// Capture, plant, gateway (running `gw_s` seconds) and a realtime master.
fn start(test: &str, gw_s: f64) -> (Capture, Loop) {
    let dir = work_dir(test);
    let key = make_key(&dir);
    let cap = Capture::start(&dir);
    let mut lp = start_plant_and_gateway(
        &dir,
        "follow",
        FollowLaw::Smc,
        "realtime",
        &key,
        &[format!("--duration={gw_s}")],
        Some(gw_s),
    );
    lp.start_master("master-sim", "realtime", &["--duration=60".to_string()]);
    (cap, lp)
}

/// The first released TSC1 after `t0`, requiring an engaged one before it.
fn release_after(modes: &[(f64, u8)], t0: f64, what: &str) -> f64 {
    assert!(
        modes.iter().any(|(t, m)| *t < t0 && *m == 1),
        "the gateway was not engaged (no speed-control TSC1) before {what}"
    );
    modes
        .iter()
        .find(|(t, m)| *t >= t0 && *m == 0)
        .map(|(t, _)| *t)
        .unwrap_or_else(|| panic!("no released (override-disabled) TSC1 after {what}"))
}

#[test]
fn fault_master_killed_releases_within_timeout() {
    let _bus = bus_lock();
    assert_eq!(
        GatewayConfig::default().link.master_timeout_s(),
        MASTER_TIMEOUT_S
    );
    let (cap, mut lp) = start("fault_master_killed", 10.0);
    sleep_until(lp.epoch + 5.0);
    let t_kill = lp.master().kill();
    lp.gateway.expect_success(Duration::from_secs(30));
    let frames = cap.stop();
    let modes = tsc1_modes(&frames);
    let t_rel = release_after(&modes, t_kill, "master-sim was killed");
    let delay = t_rel - t_kill;
    println!(
        "fault_master_killed: TSC1 released {delay:.3} s after the master died (bound {:.2} s + {MARGIN_S} s margin)",
        MASTER_TIMEOUT_S + PERIOD_S
    );
    assert!(
        delay <= MASTER_TIMEOUT_S + PERIOD_S + MARGIN_S,
        "released {delay:.3} s after the master died"
    );
    assert!(
        modes
            .iter()
            .filter(|(t, _)| *t >= t_rel)
            .all(|(_, m)| *m == 0),
        "the gateway re-engaged without a master"
    );
}

#[test]
fn fault_plant_killed_disengages() {
    let _bus = bus_lock();
    let (cap, mut lp) = start("fault_plant_killed", 8.0);
    sleep_until(lp.epoch + 5.0);
    let t_kill = lp.plant.kill();
    lp.gateway.expect_success(Duration::from_secs(30));
    let frames = cap.stop();
    let modes = tsc1_modes(&frames);
    let t_rel = release_after(&modes, t_kill, "plant-vcan was killed");
    let (eec1, engine) = (pgn("EEC1"), GatewayConfig::default().ecus.engine);
    let last_eec1 = frames
        .iter()
        .filter(|(t, f)| *t < t_rel && pgn_sa(f) == Some((eec1, engine)))
        .map(|(t, _)| *t)
        .fold(f64::NAN, f64::max);
    let bound = 3.0 * EEC1_PERIOD_S + PERIOD_S + 0.1;
    println!(
        "fault_plant_killed: TSC1 released {:.3} s after the last EEC1, {:.3} s after the kill (bound {bound:.2} s)",
        t_rel - last_eec1,
        t_rel - t_kill
    );
    assert!(
        t_rel - last_eec1 <= bound,
        "released {:.3} s after the last EEC1",
        t_rel - last_eec1
    );
    assert!(
        t_rel - t_kill <= bound + 0.05,
        "released {:.3} s after the kill",
        t_rel - t_kill
    );
}

fn ip_link(state: &str) {
    let st = Command::new("ip")
        .args(["link", "set", vcan_tests::IFACE, state])
        .status()
        .expect("run ip");
    assert!(
        st.success(),
        "ip link set {} {state}: {st}",
        vcan_tests::IFACE
    );
}

#[test]
fn fault_link_down_up_gateway_survives_and_reengages() {
    let _bus = bus_lock();
    // The gateway runs long enough for the bounded waits below; it ends on its own.
    let (mut cap, mut lp) = start("fault_link_down_up", 30.0);
    // Process start-up in a TCG guest takes seconds: take the link down only once the capture
    // shows the gateway commanding (an engaged TSC1), within a bound.
    let engaged = cap.wait_for(
        "an engaged TSC1 from the gateway",
        Duration::from_secs(12),
        |f| tsc1_modes(f).iter().any(|(_, m)| *m == 1),
    );
    let t_engaged = tsc1_modes(&engaged)
        .iter()
        .find(|(_, m)| *m == 1)
        .map(|(t, _)| *t)
        .unwrap();
    let t_down = unix_now();
    ip_link("down");
    let t_is_down = unix_now(); // frames stamped before this may still have gone out
    std::thread::sleep(Duration::from_secs(1));
    ip_link("up");
    let t_up = unix_now();
    std::thread::sleep(Duration::from_secs(2));
    assert!(
        lp.gateway.running(),
        "the gateway died when {} went down:\n{}",
        vcan_tests::IFACE,
        lp.gateway.stderr()
    );
    // A fresh command: a new master (new sequence numbers, same time base).
    let mut cap2 = Capture::start(&lp.dir);
    lp.master().kill();
    let t_restart = unix_now();
    lp.start_master("master-sim-2", "realtime", &["--duration=60".to_string()]);
    let after = cap2.wait_for(
        "an engaged TSC1 after the link came back and a fresh command arrived",
        Duration::from_secs(12),
        |f| tsc1_modes(f).iter().any(|(t, m)| *t > t_restart && *m == 1),
    );
    let t_re = tsc1_modes(&after)
        .iter()
        .find(|(t, m)| *t > t_restart && *m == 1)
        .map(|(t, _)| *t)
        .unwrap();
    lp.gateway.expect_success(Duration::from_secs(40));
    let err = lp.gateway.stderr();
    let f1 = cap.stop();
    let _ = cap2.stop();
    println!(
        "fault_link_down_up: engaged {:.2} s after the gateway started; {} went down {:.2} s later",
        t_engaged - lp.epoch,
        vcan_tests::IFACE,
        t_down - t_engaged
    );
    // Down, the gateway must drop to the safe state and stay there until the fresh command.
    let stale: Vec<f64> = tsc1_modes(&f1)
        .iter()
        .filter(|(t, m)| *t >= t_is_down && *t < t_restart && *m == 1)
        .map(|(t, _)| *t - t_is_down)
        .collect();
    assert!(
        stale.is_empty(),
        "the gateway commanded ({} engaged TSC1) between the link going down and the fresh command, from {:.3} to {:.3} s after it was down",
        stale.len(),
        stale.first().copied().unwrap_or(f64::NAN),
        stale.last().copied().unwrap_or(f64::NAN)
    );
    let reported: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("is down or gone") || l.contains("is back"))
        .collect();
    let shown: Vec<&str> = if reported.len() > 6 {
        let mut v = reported[..3].to_vec();
        v.push("...");
        v.extend_from_slice(&reported[reported.len() - 3..]);
        v
    } else {
        reported.clone()
    };
    println!(
        "fault_link_down_up: gateway reported {} down/back lines:\n  {}",
        reported.len(),
        shown.join("\n  ")
    );
    let down_at = err
        .lines()
        .position(|l| l.contains(&format!("interface {} is down or gone", vcan_tests::IFACE)));
    let Some(down_at) = down_at else {
        panic!("the gateway did not report the interface going down:\n{err}");
    };
    assert!(
        err.lines()
            .skip(down_at)
            .any(|l| l.contains(&format!("{} is back", vcan_tests::IFACE))),
        "the gateway did not report reopening {} after it went down:\n{err}",
        vcan_tests::IFACE
    );
    println!(
        "fault_link_down_up: commanding again {:.2} s after the link came up ({:.2} s after the new master)",
        t_re - t_up,
        t_re - t_restart
    );
}

/// The flood's identifier (cangen syntax) and its value.
const FLOOD_ID: &str = "18FFA042";
const FLOOD_ID_RAW: u32 = 0x18FF_A042;

#[test]
fn fault_cangen_flood_keeps_limits() {
    let _bus = bus_lock();
    let (cap, mut lp) = start("fault_cangen_flood", 10.0);
    sleep_until(lp.epoch + 2.5);
    let t_flood = unix_now();
    let mut flood = Proc::spawn(
        "cangen",
        &lp.dir,
        std::path::Path::new("cangen"),
        // Extended frames (-e): cangen's default standard frames are ignored by the intake
        // before any PGN lookup, so they would test nothing. One proprietary-B identifier from
        // a foreign address (PGN 0xFFA0 from 0x42) with random length and data: every frame
        // goes through the J1939 intake. (Random 29-bit identifiers hit a feedback PGN from a
        // wrong source about once in 30 000 frames, which rightly disengages: not this test.)
        &[
            vcan_tests::IFACE,
            "-e",
            "-g",
            "1",
            "-I",
            FLOOD_ID,
            "-L",
            "r",
            "-D",
            "r",
        ],
    );
    lp.gateway.expect_success(Duration::from_secs(40));
    assert!(
        lp.plant.running(),
        "plant-vcan died under the flood:\n{}",
        lp.plant.stderr()
    );
    flood.terminate(Duration::from_secs(2));
    let (frames, bad) = cap.stop_lenient();
    let before = tsc1_modes(&frames)
        .iter()
        .filter(|(t, m)| *t < t_flood && *m == 1)
        .count();
    println!(
        "fault_cangen_flood: {} garbled capture lines; {before} commanding TSC1 before the flood",
        bad.len()
    );
    println!(
        "fault_cangen_flood: gateway stderr:\n{}",
        vcan_tests::tail(&lp.gateway.stderr(), 15)
    );
    let sa = gateway_sa();
    let (tsc1, agsc) = (pgn("TSC1"), pgn("AGSC"));
    let kappa_max = 38f64.to_radians().tan() / 2.1 * 1000.0; // km^-1
    let (mut n_tsc1, mut n_agsc, mut engaged, mut flooded) = (0, 0, 0, 0);
    for (t, f) in &frames {
        if f.is_extended() && f.id() == FLOOD_ID_RAW && *t >= t_flood {
            flooded += 1;
        }
        let Some((p, s)) = pgn_sa(f) else { continue };
        if s != sa || *t < t_flood {
            continue;
        }
        if p == tsc1 {
            let d = decode(f).unwrap();
            n_tsc1 += 1;
            if f.data()[0] & 0x03 == 1 {
                engaged += 1;
            }
            if let Some(rpm) = d.get("ReqSpeed").and_then(|s| s.value()) {
                assert!(
                    (800.0..=2600.0).contains(&rpm),
                    "TSC1 at {t:.3} requests {rpm} rpm"
                );
            }
        } else if p == agsc {
            let d = decode(f).unwrap();
            n_agsc += 1;
            if let Some(k) = d.get("CommandedCurvature").and_then(|s| s.value()) {
                assert!(
                    k.abs() <= kappa_max + 0.25,
                    "AGSC at {t:.3} commands {k} km^-1 (limit {kappa_max:.1})"
                );
            }
        }
    }
    println!(
        "fault_cangen_flood: {flooded} flood frames; during it the gateway sent {n_tsc1} TSC1 ({engaged} commanding) and {n_agsc} AGSC, all within limits"
    );
    assert!(
        flooded > 1000,
        "the flood did not reach the bus ({flooded} frames)"
    );
    assert!(
        n_tsc1 > 100 && n_agsc > 10,
        "the gateway went quiet under the flood"
    );
    // And it kept commanding: the flood is no reason to release.
    assert!(
        engaged > 100,
        "only {engaged} commanding TSC1 during the flood (of {n_tsc1})"
    );
}
