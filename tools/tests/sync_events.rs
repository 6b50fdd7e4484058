//! Issue #15: the embedded runner passes the lockstep sync as in-process events (nothing
//! encoded that never goes on a real bus) unless a capture asks for every frame as on vcan0,
//! where the sync goes on the bus as frames. Both ways must give the same run, step for step:
//! the same truths, traces, transitions, replies and counters, in clean runs and in faults.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use tools::runner::{RunOptions, RunOutput, bench_key, run_embedded};
use tools::scenario::Scenario;

/// Everything but the capture, exactly (Debug prints floats so that they read back).
fn run_text(o: &RunOutput) -> Vec<String> {
    vec![
        format!("{:?}", o.master),
        format!("{:?}", o.plant),
        format!("{:?}", o.gateway),
        format!("{:?}", o.transitions),
        format!("{:?}", o.replies),
        format!("{:?}", o.link_events),
        format!("{:?}", o.reissued),
        format!("{:?}", o.report),
    ]
}

fn same_both_ways(name: &str, duration_s: f64, opts: RunOptions) {
    let mut sc = Scenario::load(name).unwrap();
    sc.duration_s = duration_s;
    same_both_ways_for(name, sc, opts);
}

fn same_both_ways_for(name: &str, sc: Scenario, opts: RunOptions) {
    let events = run_embedded(
        &sc,
        &RunOptions {
            capture: false,
            ..opts.clone()
        },
    )
    .unwrap();
    let frames = run_embedded(
        &sc,
        &RunOptions {
            capture: true,
            ..opts
        },
    )
    .unwrap();
    assert!(events.frames.is_empty());
    assert!(!frames.frames.is_empty());
    assert_same_run(
        name,
        &events,
        &frames,
        "between sync as events and sync as frames",
    );
}

/// Both runs engaged and agree field for field (everything but the capture).
fn assert_same_run(name: &str, first: &RunOutput, second: &RunOutput, how: &str) {
    assert!(
        first.gateway.iter().any(|r| r.engaged),
        "{name}: never engaged"
    );
    let (a, b) = (run_text(first), run_text(second));
    for (i, (x, y)) in a.iter().zip(b.iter()).enumerate() {
        assert!(x == y, "{name}: field {i} differs {how}");
    }
}

#[test]
fn follow_signed_is_the_same_with_sync_as_events_or_frames() {
    same_both_ways(
        "follow",
        20.0,
        RunOptions {
            key: Some(bench_key().unwrap()),
            ..RunOptions::default()
        },
    );
}

#[test]
fn goto_is_the_same_with_sync_as_events_or_frames() {
    same_both_ways("goto-slowdown", 30.0, RunOptions::default());
}

#[test]
fn faults_are_the_same_with_sync_as_events_or_frames() {
    // The gateway's frames vanish (its commands never reach the plant nor its own echo): the
    // read-back trips the same way in both.
    same_both_ways(
        "follow",
        8.0,
        RunOptions {
            gateway_tx_vanish_from_s: Some(4.0),
            ..RunOptions::default()
        },
    );
    // Lossy, late feedback and a GNSS fix that jumps: the same drops, delays and disengagement.
    same_both_ways(
        "follow",
        8.0,
        RunOptions {
            faults: plant_vcan::FaultConfig {
                drop_fraction: 0.05,
                extra_delay_s: 0.02,
                gnss_jump_at_s: Some(5.0),
                gnss_jump_m: 3.0,
                seed: 7,
                ..plant_vcan::FaultConfig::default()
            },
            ..RunOptions::default()
        },
    );
}

#[test]
fn isobus_tecu_follow_is_the_same_with_sync_as_events_or_frames() {
    // The tractor ECU's MSSC -> MSS path (vcan0 diverged from the embedded run at 99.31 s).
    let mut sc = Scenario::load("follow").unwrap();
    sc.duration_s = 110.0;
    sc.command_profile = gateway::command::profile::CommandProfile::IsobusTecu;
    same_both_ways_for("follow (isobus-tecu)", sc, RunOptions::default());
}

/// The vcan0 race of two senders: the clock's Tick reaches the plant, which answers (on the
/// other CPU) before the gateway's socket has the Tick. The gateway takes a frame at the time
/// of the step it belongs to, so the run is the same as with the Tick first (before the fix
/// the plant's feedback was taken at the previous step's time: the pose extrapolated one
/// period less, the traces apart in the 5th digit).
fn same_with_tick_last(name: &str, sc: Scenario) {
    let opts = RunOptions {
        capture: true,
        ..RunOptions::default()
    };
    let first = run_embedded(&sc, &opts).unwrap();
    let last = run_embedded(
        &sc,
        &RunOptions {
            tick_reaches_gateway_last: true,
            ..opts
        },
    )
    .unwrap();
    assert_same_run(
        name,
        &first,
        &last,
        "when the Tick reaches the gateway after the plant's answer",
    );
}

#[test]
fn a_tick_reaching_the_gateway_after_the_plants_answer_changes_nothing() {
    let mut sc = Scenario::load("follow").unwrap();
    sc.duration_s = 20.0;
    same_with_tick_last("follow", sc.clone());
    sc.command_profile = gateway::command::profile::CommandProfile::IsobusTecu;
    same_with_tick_last("follow (isobus-tecu)", sc);
    let mut sc = Scenario::load("goto-slowdown").unwrap();
    sc.duration_s = 30.0;
    sc.command_profile = gateway::command::profile::CommandProfile::IsobusTecu;
    same_with_tick_last("goto-slowdown (isobus-tecu)", sc);
}
