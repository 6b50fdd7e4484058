//! Lockstep over vcan0: plant-vcan, gateway and master-sim as three processes reproduce the
//! in-process `tools::runner::run_embedded` bit for bit, and meet the control bounds.

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use gateway::config::FollowLaw;
use tools::metrics::{follow_metrics, goto_metrics, samples};
use tools::scenario::Scenario;
use vcan_tests::{bus_lock, csvs_of, first_difference, reference, run_lockstep_processes};

/// Shortest FOLLOW run that still has a steady state to assert (it starts at 60 s), s.
const MIN_FOLLOW_DURATION_S: f64 = 90.0;

/// Simulated seconds of the FOLLOW runs after the command: the scenario's 200 s unless
/// VCAN_FOLLOW_DURATION_S says otherwise. A knob that shortens a test never drops an
/// assertion: a value under 90 s (no steady state left to check) or one that does not parse
/// fails the test instead of skipping the steady-state checks.
fn follow_duration() -> Option<f64> {
    let text = std::env::var("VCAN_FOLLOW_DURATION_S").ok()?;
    let d: f64 = text
        .trim()
        .parse()
        .unwrap_or_else(|e| panic!("VCAN_FOLLOW_DURATION_S={text:?}: {e}"));
    assert!(
        d.is_finite() && d >= MIN_FOLLOW_DURATION_S,
        "VCAN_FOLLOW_DURATION_S={d} would drop the steady-state assertions (after 60 s): use >= {MIN_FOLLOW_DURATION_S}"
    );
    let full = Scenario::load("follow").unwrap().duration_s;
    if d < full {
        vcan_tests::weakened(
            "lockstep_follow",
            &format!(
                "VCAN_FOLLOW_DURATION_S={d}: FOLLOW compared bit for bit over {d} s, not {full} s"
            ),
        );
    }
    Some(d)
}

fn same_as_embedded(
    test: &str,
    scenario: &str,
    law: FollowLaw,
    duration: Option<f64>,
) -> tools::runner::RunOutput {
    let _bus = bus_lock();
    let (procs, logs, key) = run_lockstep_processes(test, scenario, law, duration);
    // Each node keeps its sends in order on vcan0 only on one CPU (dbc::bench_sync).
    assert_eq!(
        logs.matches("lockstep: pinned to CPU").count(),
        3,
        "{test}: plant, gateway and master-sim must each pin themselves:\n{logs}"
    );
    let mut sc = Scenario::load(scenario).unwrap();
    if let Some(d) = duration {
        sc.duration_s = d;
    }
    let started = std::time::Instant::now();
    let out = reference(&sc, law, &key);
    let embedded_wall = started.elapsed().as_secs_f64();
    let refs = csvs_of(&out);
    for (what, a, b) in [
        ("plant truth", &procs.plant, &refs.plant),
        ("gateway trace", &procs.gateway, &refs.gateway),
        ("master truth", &procs.master, &refs.master),
    ] {
        if let Some((line, p, e)) = first_difference(a, b) {
            panic!(
                "{scenario} ({law:?}): the {what} over vcan0 differs from run_embedded's at line {line}:\n  vcan0:    {p}\n  embedded: {e}"
            );
        }
    }
    let rate = logs
        .lines()
        .find(|l| l.contains("simulated s per wall s"))
        .unwrap_or("(no rate line from master-sim)");
    println!(
        "{test}: {} rows bit-identical to run_embedded; {}",
        out.plant.len(),
        rate.trim()
    );
    println!(
        "{test}: in-process run_embedded: {:.0} simulated s per wall s",
        (sc.command_at_s + sc.duration_s) / embedded_wall.max(1e-9)
    );
    assert!(
        out.gateway.iter().any(|g| g.engaged),
        "{scenario}: the gateway never engaged"
    );
    out
}

fn follow(test: &str, law: FollowLaw) {
    let d = follow_duration();
    let out = same_as_embedded(test, "follow", law, d);
    let mut sc = Scenario::load("follow").unwrap();
    if let Some(d) = d {
        sc.duration_s = d;
    }
    let m = follow_metrics(&samples(&sc, &out));
    println!("{test}: {m:?}");
    assert!(
        m.rms_lateral_m < 0.5,
        "RMS lateral error {:.3} m",
        m.rms_lateral_m
    );
    assert!(
        m.rms_spacing_m < 0.3,
        "RMS spacing error {:.3} m",
        m.rms_spacing_m
    );
    assert!(sc.duration_s >= MIN_FOLLOW_DURATION_S, "{}", sc.duration_s);
    {
        assert!(
            m.rms_lateral_steady_m < 0.1,
            "steady RMS lateral error {:.3} m",
            m.rms_lateral_steady_m
        );
        assert!(
            m.rms_spacing_steady_m < 0.15,
            "steady RMS spacing error {:.3} m",
            m.rms_spacing_steady_m
        );
        assert!(
            m.max_lateral_steady_m < 0.3,
            "steady max lateral error {:.3} m",
            m.max_lateral_steady_m
        );
    }
}

#[test]
fn lockstep_follow_smc() {
    follow("lockstep_follow_smc", FollowLaw::Smc);
}

#[test]
fn lockstep_follow_pd() {
    follow("lockstep_follow_pd", FollowLaw::Pd);
}

fn goto(test: &str, scenario: &str) -> tools::metrics::GotoMetrics {
    let out = same_as_embedded(test, scenario, FollowLaw::Smc, None);
    let sc = Scenario::load(scenario).unwrap();
    let g = goto_metrics(&sc, &samples(&sc, &out));
    println!("{test}: {g:?}");
    g
}

#[test]
fn lockstep_goto_static() {
    // No avoidance (Fig. 8): the path runs through the parked master, the risk reaches 1.
    let g = goto("lockstep_goto_static", "goto-static");
    assert!(g.max_risk > 0.99, "highest risk {:.3}", g.max_risk);
    assert!(
        g.max_path_deviation_m < 0.2,
        "left the straight path by {:.3} m",
        g.max_path_deviation_m
    );
}

#[test]
fn lockstep_goto_slowdown() {
    // Fig. 10: slows down and keeps clear. The scenario is timed so that the slave creeps at
    // the drivetrain table's slowest speed (0.2 m/s, gear 1 at idle) rather than stopping
    // (tools/scenarios/goto-slowdown.toml): the bound is tools/tests/scenarios.rs's, half the
    // 1 m/s cruise speed, and the closest approach the paper's 12.5 m within 1.5 m.
    let g = goto("lockstep_goto_slowdown", "goto-slowdown");
    assert!(!g.contact, "contact");
    assert!(
        (g.closest_m - tools::report::paper::SLOWDOWN_CLOSEST_M).abs() <= 1.5,
        "closest approach {:.2} m",
        g.closest_m
    );
    assert!(
        g.min_speed_mps < 0.5,
        "slowest speed {:.3} m/s",
        g.min_speed_mps
    );
    assert!(
        g.max_path_deviation_m < 0.2,
        "slow-down must not leave the path ({:.3} m)",
        g.max_path_deviation_m
    );
}

#[test]
fn lockstep_goto_pathchange() {
    // Fig. 12: swerves and comes back to the path.
    let g = goto("lockstep_goto_pathchange", "goto-pathchange");
    assert!(!g.contact, "contact");
    assert!(g.closest_m > 5.0, "closest approach {:.2} m", g.closest_m);
    assert!(
        g.max_path_deviation_m > 2.0,
        "no pathway change ({:.2} m)",
        g.max_path_deviation_m
    );
    assert!(
        g.final_path_deviation_m < 0.5,
        "not back on the path ({:.2} m)",
        g.final_path_deviation_m
    );
}
