//! The `isobus-tecu` command profile on vcan0: plant-vcan (with its tractor ECU, `--tecu`),
//! the gateway (configured `command_profile = "isobus-tecu"`) and master-sim as three processes
//! in lockstep reproduce the in-process run bit for bit and meet the control bounds. (The
//! `j1939-direct` profile is the default of every other vcan0 test, e.g. tests/lockstep.rs.)

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use gateway::command::profile::CommandProfile;
use gateway::config::FollowLaw;
use tools::metrics::{follow_metrics, goto_metrics, samples};
use tools::processes::RunFiles;
use tools::scenario::Scenario;
use vcan_tests::{IFACE, bin_dir, bus_lock, csvs_of, first_difference, reference, work_dir};

fn isobus_tecu(test: &str, scenario: &str) -> (Scenario, tools::runner::RunOutput) {
    let _bus = bus_lock();
    let files = RunFiles::in_dir(&work_dir(test));
    let mut sc = Scenario::load(scenario).unwrap();
    sc.command_profile = CommandProfile::IsobusTecu;
    let procs = tools::processes::run_lockstep_processes(
        &bin_dir(),
        scenario,
        &sc,
        FollowLaw::Smc,
        IFACE,
        &files,
    )
    .unwrap_or_else(|e| panic!("{test}: {e}"));
    let config = std::fs::read_to_string(&files.config).unwrap();
    assert!(
        config.contains("command_profile = \"isobus-tecu\""),
        "{config}"
    );
    let out = reference(&sc, FollowLaw::Smc, &files.key);
    let refs = csvs_of(&out);
    for (what, a, b) in [
        ("master truth", &procs.master, &refs.master),
        ("plant truth", &procs.plant, &refs.plant),
        ("gateway trace", &procs.gateway, &refs.gateway),
    ] {
        if let Some((line, p, e)) = first_difference(a, b) {
            panic!(
                "{test}: the {what} over vcan0 differs from run_embedded's at line {line}:\n  vcan0:    {p}\n  embedded: {e}"
            );
        }
    }
    println!(
        "{test}: {} rows bit-identical to run_embedded (plant, gateway, master)",
        out.plant.len()
    );
    assert!(out.gateway.iter().any(|g| g.engaged), "never engaged");
    (sc, out)
}

#[test]
fn lockstep_follow_isobus_tecu() {
    let (sc, out) = isobus_tecu("lockstep_follow_isobus_tecu", "follow");
    let smp = samples(&sc, &out);
    let m = follow_metrics(&smp);
    let steady: Vec<f64> = smp
        .iter()
        .filter(|s| s.t >= 20.0)
        .map(|s| s.lateral)
        .collect();
    let steady_rms =
        (steady.iter().map(|e| e * e).sum::<f64>() / steady.len().max(1) as f64).sqrt();
    println!("lockstep_follow_isobus_tecu: {m:?}; lateral RMS over [20, 200] s {steady_rms:.5} m");
    // Held to the physical floor as j1939-direct is (tools/tests/scenarios.rs): the lateral
    // RMS of the 2 m / 5 deg start with 38 deg, 25 deg/s steering is at least 0.270 m (a direct
    // optimal-control solution); the tractor ECU adds nothing to the steering path (AGSC as in
    // j1939-direct) and realises MSSC's table speed, so 0.2748 m is measured here too.
    assert!(m.rms_lateral_m <= 1.05 * OPTIMAL_LATERAL_M, "{m:?}");
    assert!(
        m.rms_lateral_m <= 2.1 * tools::report::paper::SMC_LATERAL_M,
        "{m:?}"
    );
    assert!(steady_rms <= 0.01, "steady lateral RMS {steady_rms} m");
    // Spacing 0.0155 m (MSSC every 100 ms), within 10 %.
    assert!(m.rms_spacing_m <= 1.1 * 0.0155, "{m:?}");
    assert!(sc.duration_s >= 200.0, "the full run: {}", sc.duration_s);
}

/// The lateral RMS floor of the 2 m / 5 deg start (tools/tests/scenarios.rs), m.
const OPTIMAL_LATERAL_M: f64 = 0.270;

#[test]
fn lockstep_goto_slowdown_isobus_tecu() {
    let (sc, out) = isobus_tecu("lockstep_goto_slowdown_isobus_tecu", "goto-slowdown");
    let g = goto_metrics(&sc, &samples(&sc, &out));
    println!("lockstep_goto_slowdown_isobus_tecu: {g:?}");
    assert!(!g.contact, "{g:?}");
    assert!(
        (g.closest_m - tools::report::paper::SLOWDOWN_CLOSEST_M).abs() <= 1.5,
        "{g:?}"
    );
}
