//! FOLLOW over a real WLAN (issue 11), in lockstep, seeded: 10 simulated minutes with 1 % and
//! with 5 % independent loss of the master's datagrams and a delay of 0.1 s ± 0.2 s (uniform
//! in [0, 0.3] s; datagrams may overtake each other). No single lost datagram disengages the
//! slave; every disengagement follows two or more consecutive lost statuses (each listed with
//! its cause) and is followed by automatic re-engagement (the slave's SS, the master's fresh
//! command) within 1.5 s of the link returning. Prints the count and the RMS figures:
//! `cargo test -p tools --test wlan -- --nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use gateway::config::{FollowLaw, LinkConfig};
use tools::master::{LinkEvent, LinkModel};
use tools::metrics::{follow_metrics, samples};
use tools::runner::{RunOptions, RunOutput, bench_key, run_embedded};
use tools::scenario::Scenario;

const MINUTES_10: f64 = 600.0;

fn run(loss: f64, seed: u64) -> (Scenario, RunOutput) {
    let mut sc = Scenario::load("follow").unwrap();
    sc.duration_s = MINUTES_10;
    let opts = RunOptions {
        law: FollowLaw::Smc,
        key: Some(bench_key().unwrap()),
        link_model: Some(LinkModel {
            seed,
            loss,
            delay_min_s: 0.0,
            delay_max_s: 0.3,
        }),
        ..RunOptions::default()
    };
    let out = run_embedded(&sc, &opts).unwrap();
    (sc, out)
}

/// One disengagement and what the link did around it.
#[derive(Debug)]
struct Outage {
    at: f64,
    cause: String,
    last_received: f64,
    lost_in_a_row: usize,
    link_back: f64,
    reengaged: Option<f64>,
}

fn outages(out: &RunOutput, dt: f64) -> Vec<Outage> {
    // A datagram due at `d` reaches the gateway at the first lockstep step at or after `d`.
    let ev: Vec<LinkEvent> = out
        .link_events
        .iter()
        .map(|e| LinkEvent {
            delivered_t: e.delivered_t.map(|d| (d / dt - 1e-6).ceil() * dt),
            ..*e
        })
        .collect();
    let mut list = Vec::new();
    for (i, (at, text)) in out.transitions.iter().enumerate() {
        let Some(cause) = text.strip_prefix("disengaged: ") else {
            continue;
        };
        let last_received = ev
            .iter()
            .filter_map(|e| e.delivered_t)
            .filter(|d| *d <= *at + 1e-9)
            .fold(f64::NEG_INFINITY, f64::max);
        // Statuses sent after the last one that arrived before the disengagement, lost.
        let last_m_sent = ev
            .iter()
            .filter(|e| e.header == "M" && e.delivered_t.is_some_and(|d| d <= *at + 1e-9))
            .map(|e| e.sent_t)
            .fold(f64::NEG_INFINITY, f64::max);
        let lost_in_a_row = ev
            .iter()
            .filter(|e| e.header == "M" && e.sent_t > last_m_sent && e.sent_t <= *at)
            .filter(|e| e.delivered_t.is_none_or(|d| d > *at))
            .count();
        let link_back = ev
            .iter()
            .filter_map(|e| e.delivered_t)
            .filter(|d| *d > *at + 1e-9)
            .fold(f64::INFINITY, f64::min);
        let reengaged = out.transitions[i + 1..]
            .iter()
            .find(|(_, t)| t == "engaged")
            .map(|(t, _)| *t);
        list.push(Outage {
            at: *at,
            cause: cause.to_string(),
            last_received,
            lost_in_a_row,
            link_back,
            reengaged,
        });
    }
    list
}

/// Runs one seed, checks every outage, returns (disengagements, re-engagements, RMS lateral,
/// RMS spacing).
fn check(loss: f64, seed: u64) -> (usize, u64, f64, f64) {
    let (sc, out) = run(loss, seed);
    let timeout = LinkConfig::default().master_timeout_s();
    let sent = out.link_events.len();
    let lost = out
        .link_events
        .iter()
        .filter(|e| e.delivered_t.is_none())
        .count();
    let list = outages(&out, sc.dt_s);
    let m = follow_metrics(&samples(&sc, &out));
    println!(
        "loss {:.0} %, delay 0.1 s ± 0.2 s, seed {seed}: {sent} datagrams, {lost} lost; \
         {} disengagements, {} re-issued commands, {} re-engagements; RMS lateral {:.3} m, \
         spacing {:.3} m (after 60 s: {:.3} / {:.3} m)",
        loss * 100.0,
        list.len(),
        out.reissued,
        out.report.reengaged,
        m.rms_lateral_m,
        m.rms_spacing_m,
        m.rms_lateral_steady_m,
        m.rms_spacing_steady_m,
    );
    println!("  gateway: {}", out.report.summary());
    for o in &list {
        println!(
            "  t = {:.2} s: {} — {} statuses missing in a row, last datagram received {:.2} s \
             before; link back at {:.2} s, re-engaged {}",
            o.at,
            o.cause,
            o.lost_in_a_row,
            o.at - o.last_received,
            o.link_back,
            o.reengaged.map_or("never".to_string(), |r| format!(
                "{:.2} s after",
                r - o.link_back
            )),
        );
    }
    assert!(lost > 0);
    for o in &list {
        // Only the link timeout, only after two or more lost statuses in a row.
        assert!(o.cause.starts_with("master status"), "{o:?}");
        assert!(o.lost_in_a_row >= 2, "single loss disengaged: {o:?}");
        assert!(o.at - o.last_received > timeout - 1e-9, "{o:?}");
        assert!(o.at - o.last_received <= timeout + sc.dt_s + 1e-9, "{o:?}");
        // Automatic re-engagement within 1.5 s of the link returning (unless the run ended).
        let end = sc.command_at_s + sc.duration_s;
        if o.link_back + 1.5 < end {
            let r = o.reengaged.unwrap_or(f64::INFINITY);
            assert!(r - o.link_back <= 1.5, "{o:?}");
        }
    }
    assert_eq!(
        out.report.disengaged.iter().sum::<u64>() as usize,
        list.len(),
        "{}",
        out.report.summary()
    );
    // Every disengagement ends in a re-engagement (the last one unless the run ended first).
    assert!(out.report.reengaged as usize + 1 >= list.len());
    (
        list.len(),
        out.report.reengaged,
        m.rms_lateral_m,
        m.rms_spacing_m,
    )
}

/// Ten seeds per rate (6000 simulated s, about 12 000 statuses each).
const SEEDS: std::ops::RangeInclusive<u64> = 1..=10;

fn check_rate(loss: f64) -> usize {
    let (mut d, mut r, mut lat, mut sp) = (0, 0, Vec::new(), Vec::new());
    for seed in SEEDS {
        let (di, ri, l, s) = check(loss, seed);
        d += di;
        r += ri;
        lat.push(l);
        sp.push(s);
    }
    let range = |v: &[f64]| {
        (
            v.iter().copied().fold(f64::INFINITY, f64::min),
            v.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        )
    };
    let ((l0, l1), (s0, s1)) = (range(&lat), range(&sp));
    println!(
        "loss {:.0} %: {d} disengagements (each after >= 2 missing statuses), {r} automatic \
         re-engagements, over {} x 10 simulated minutes; RMS lateral {l0:.3}-{l1:.3} m, \
         spacing {s0:.3}-{s1:.3} m",
        loss * 100.0,
        SEEDS.count()
    );
    d
}

#[test]
fn follow_10_minutes_with_1_percent_loss_and_jitter() {
    check_rate(0.01);
}

#[test]
fn follow_10_minutes_with_5_percent_loss_and_jitter() {
    // At 5 % two statuses in a row are lost about 3 times in 10 minutes: the seeds do hit
    // the re-engagement path, so its bound above is exercised.
    assert!(check_rate(0.05) > 0);
}
