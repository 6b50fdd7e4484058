//! The `isobus-tecu` command profile on vcan0: plant-vcan (with its tractor ECU, `--tecu`),
//! the gateway (configured `command_profile = "isobus-tecu"`) and master-sim as three processes
//! in lockstep reproduce the in-process run bit for bit and meet the control bounds. (The
//! `j1939-direct` profile is the default of every other vcan0 test, e.g. tests/lockstep.rs.)

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use gateway::command_profile::CommandProfile;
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
    let m = follow_metrics(&samples(&sc, &out));
    println!("lockstep_follow_isobus_tecu: {m:?}");
    assert!(m.rms_lateral_m < 0.5, "{m:?}");
    assert!(m.rms_spacing_m < 0.3, "{m:?}");
    assert!(m.rms_lateral_steady_m < 0.1, "{m:?}");
    assert!(m.rms_spacing_steady_m < 0.15, "{m:?}");
}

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
