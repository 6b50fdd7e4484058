//! The slave reads its commands back (issue 16), in lockstep over the embedded bus: each
//! disobeying actuator, the operator's override and lost transmissions put the tractor in the
//! safe state within the documented bound from the fault's onset, with the reason logged; and
//! no read-back check trips in a fault-free or merely lossy run.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use gateway::config::{FollowLaw, GatewayConfig};
use plant_vcan::FaultConfig;
use tools::read_back::read_back_trips;
use tools::runner::{RunOptions, RunOutput, bench_key, run_embedded};
use tools::scenario::Scenario;

/// FOLLOW (Fig. 13, command at 1 s), shortened to `duration_s`.
fn follow(duration_s: f64, faults: FaultConfig, opts: RunOptions) -> RunOutput {
    let mut sc = Scenario::load("follow").unwrap();
    sc.duration_s = duration_s;
    let opts = RunOptions {
        law: FollowLaw::Smc,
        faults,
        key: Some(bench_key().unwrap()),
        ..opts
    };
    run_embedded(&sc, &opts).unwrap()
}

/// The first disengagement: (time, text).
fn first_disengagement(out: &RunOutput) -> (f64, String) {
    out.transitions
        .iter()
        .find(|(_, t)| t.starts_with("disengaged"))
        .cloned()
        .unwrap_or_else(|| panic!("no disengagement: {:?}", out.transitions))
}

/// Assert the safe state within `bound_s` of `onset_s` with a reason containing `why`; print
/// the measured time beside the bound.
fn assert_tripped(name: &str, out: &RunOutput, onset_s: f64, bound_s: f64, why: &str) {
    let (t, text) = first_disengagement(out);
    let took = t - onset_s;
    eprintln!("{name}: safe state {took:.3} s after the onset (bound {bound_s:.3} s): {text}");
    assert!(
        text.contains(why),
        "{name}: reason {text:?}, wanted {why:?}"
    );
    assert!(
        took >= 0.0 && took <= bound_s + 1e-9,
        "{name}: {took:.3} s after the onset, bound {bound_s:.3} s"
    );
    // Released: the gateway stays disengaged from then on (the master sends no new command).
    let after: Vec<_> = out
        .gateway
        .iter()
        .filter(|g| f64::from(g.step) * CONTROL_PERIOD_S > t + 1e-9)
        .collect();
    assert!(!after.is_empty(), "{name}: the run ended at the trip");
    assert!(
        after.iter().all(|g| !g.engaged),
        "{name}: engaged again after the trip"
    );
}

const CONTROL_PERIOD_S: f64 = 0.01;
/// AGMI and ETC2 period, s.
const FEEDBACK_100MS: f64 = 0.1;
/// EEC1 period, s (the envelope's window trails the newest EEC1 by up to one).
const EEC1_PERIOD_S: f64 = 0.02;

#[test]
fn stuck_steering_trips_the_steering_plausibility() {
    // 0.5 s into the FOLLOW transient, while the steering slews toward the 2 m / 5 deg error.
    let onset = 1.5;
    let out = follow(
        10.0,
        FaultConfig {
            stuck_steering_at_s: Some(onset),
            ..FaultConfig::default()
        },
        RunOptions::default(),
    );
    let p = GatewayConfig::default().plausibility;
    // The reference leaves the tolerance (< 0.3 s at the actuator's rate), the envelope's
    // window (latency and the AGMI's age, up to a period) trails it, then the violation is
    // sustained; one AGMI period to see it, one control period.
    let bound =
        0.3 + p.latency_s + FEEDBACK_100MS + p.sustain_s + FEEDBACK_100MS + CONTROL_PERIOD_S;
    assert_tripped(
        "stuck steering",
        &out,
        onset,
        bound,
        "actuator implausible: steering does not follow",
    );
}

#[test]
fn steering_in_manual_mode_disengages_at_once() {
    let onset = 5.0;
    let out = follow(
        8.0,
        FaultConfig {
            manual_steering_at_s: Some(onset),
            ..FaultConfig::default()
        },
        RunOptions::default(),
    );
    assert_tripped(
        "manual mode",
        &out,
        onset,
        FEEDBACK_100MS + CONTROL_PERIOD_S,
        "operator override: steering system not ready",
    );
}

#[test]
fn the_operator_grabbing_the_wheel_disengages_at_once() {
    let onset = 5.0;
    let out = follow(
        8.0,
        FaultConfig {
            operator_grabs_at_s: Some(onset),
            operator_releases_at_s: Some(6.0),
            ..FaultConfig::default()
        },
        RunOptions::default(),
    );
    assert_tripped(
        "operator grabs the wheel",
        &out,
        onset,
        FEEDBACK_100MS + CONTROL_PERIOD_S,
        "operator override: operator steering input active",
    );
}

#[test]
fn an_engine_held_by_another_controller_trips_on_spn_1483() {
    let onset = 5.0;
    let out = follow(
        8.0,
        FaultConfig {
            engine_held_at_s: Some(onset),
            ..FaultConfig::default()
        },
        RunOptions::default(),
    );
    let p = GatewayConfig::default().plausibility;
    // EEC1 every 20 ms, then the grace, then one control period.
    let bound = 0.02 + p.controller_grace_s + CONTROL_PERIOD_S;
    assert_tripped(
        "engine held",
        &out,
        onset,
        bound,
        "engine controlled by another device: SPN 1483 = 0x27",
    );
}

/// The same fault with the SPN 1483 check out of the way (an engine that does not report who
/// controls it): the engine-speed envelope trips once the request moves away from the held speed.
#[test]
fn an_engine_that_ignores_tsc1_trips_the_governor_envelope() {
    let onset = 1.0;
    let mut config = GatewayConfig::default();
    config.plausibility.controller_grace_s = 1e6;
    let out = follow(
        30.0,
        FaultConfig {
            engine_held_at_s: Some(onset),
            ..FaultConfig::default()
        },
        RunOptions {
            config: config.clone(),
            ..RunOptions::default()
        },
    );
    let held = out
        .plant
        .iter()
        .find(|r| r.t >= onset - 1e-9)
        .unwrap()
        .state
        .engine_rpm;
    let profile = dbc::profile::TractorProfile::default_profile().unwrap();
    let p = config.plausibility;
    // When the request first leaves the held speed by the tolerance plus one grid step.
    let departs = out
        .gateway
        .iter()
        .find(|g| {
            g.engaged
                && g.trace.t >= onset
                && (g.trace.rpm - held).abs() > p.rpm_tolerance + profile.engine.step_rpm
        })
        .map(|g| g.trace.t)
        .unwrap();
    let bound = (departs - onset)
        + (p.rpm_tolerance + profile.engine.step_rpm) / profile.engine.slew_rpm_per_s
        + p.latency_s
        + EEC1_PERIOD_S
        + p.sustain_s
        + 0.02
        + CONTROL_PERIOD_S;
    eprintln!("engine ignores TSC1: held at {held:.0} rpm, request departs at {departs:.2} s");
    assert_tripped(
        "engine ignores TSC1",
        &out,
        onset,
        bound,
        "actuator implausible: engine does not follow TSC1",
    );
}

#[test]
fn a_refused_gear_trips_the_transmission_plausibility() {
    // The master speeds up from 0.5 m/s: the spacing control shifts up soon after engaging.
    let onset = 1.0;
    let out = follow(
        30.0,
        FaultConfig {
            gear_refused_at_s: Some(onset),
            ..FaultConfig::default()
        },
        RunOptions::default(),
    );
    // The first shift request after the onset (the gate's gear differs from the current gear).
    let first_request = out
        .gateway
        .windows(2)
        .find(|w| w[0].engaged && w[0].trace.t >= onset && w[1].trace.gear != w[0].trace.gear)
        .map(|w| w[1].trace.t)
        .unwrap();
    let profile = dbc::profile::TractorProfile::default_profile().unwrap();
    let p = GatewayConfig::default().plausibility;
    // The shift time and margin from that request, one ETC2 period, one control period.
    let bound = (first_request - onset)
        + profile.transmission.shift_delay_s
        + p.gear_margin_s
        + FEEDBACK_100MS
        + CONTROL_PERIOD_S;
    eprintln!("gear refused: first shift request {first_request:.2} s");
    assert_tripped(
        "gear refused",
        &out,
        onset,
        bound,
        "actuator implausible: transmission does not reach the gear",
    );
}

#[test]
fn transmissions_accepted_but_never_delivered_trip_the_confirmation() {
    let onset = 5.0;
    let out = follow(
        8.0,
        FaultConfig::default(),
        RunOptions {
            gateway_tx_vanish_from_s: Some(onset),
            ..RunOptions::default()
        },
    );
    let bound = GatewayConfig::default()
        .transmit
        .detection_bound_s(0.01, CONTROL_PERIOD_S);
    assert_tripped(
        "dropped transmissions",
        &out,
        onset,
        bound,
        "commands not reaching the bus",
    );
}

/// Every paper scenario (FOLLOW with both laws, the three GOTO figures) runs without a single
/// read-back disengagement.
#[test]
fn no_false_trips_over_every_paper_scenario() {
    for (name, law) in [
        ("follow", FollowLaw::Smc),
        ("follow", FollowLaw::Pd),
        ("goto-static", FollowLaw::Smc),
        ("goto-slowdown", FollowLaw::Smc),
        ("goto-pathchange", FollowLaw::Smc),
    ] {
        let sc = Scenario::load(name).unwrap();
        let opts = RunOptions {
            law,
            key: Some(bench_key().unwrap()),
            ..RunOptions::default()
        };
        let out = run_embedded(&sc, &opts).unwrap();
        let trips = read_back_trips(&out.transitions);
        eprintln!("{name} ({law:?}): {} read-back disengagements", trips.len());
        assert!(trips.is_empty(), "{name}: {trips:?}");
    }
}

/// FOLLOW with 10 % feedback loss and 50 ms delay (the fault flags of tools/tests/faults.rs):
/// no read-back disengagement, with the staleness rule widened for a lossy bus (the run stays
/// engaged to the end) and with the default rule (which disengages on staleness by design).
#[test]
fn no_false_trips_in_follow_with_10_percent_loss_and_50_ms_delay() {
    let faults = FaultConfig {
        drop_fraction: 0.10,
        extra_delay_s: 0.05,
        seed: 7,
        ..FaultConfig::default()
    };
    let mut widened = GatewayConfig::default();
    widened.safety.feedback_periods = 5.0;
    for (what, config) in [
        ("5-period staleness", widened),
        ("default staleness", GatewayConfig::default()),
    ] {
        let out = follow(
            200.0,
            faults,
            RunOptions {
                config: config.clone(),
                ..RunOptions::default()
            },
        );
        let trips = read_back_trips(&out.transitions);
        eprintln!(
            "lossy FOLLOW, {what}: {} read-back disengagements, transitions {:?}",
            trips.len(),
            out.transitions
        );
        assert!(trips.is_empty(), "{what}: {trips:?}");
        if config.safety.feedback_periods == 5.0 {
            assert!(out.gateway.last().is_some_and(|g| g.engaged));
        }
    }
}

/// Issue #25 items 3-4: steering ECUs other than the profile's model, in lockstep for 200 s
/// of FOLLOW (Fig. 13) and GOTO (Fig. 12); the verdict: no implausibility or motion trip.
fn assert_no_steering_trip(name: &str, faults: FaultConfig) {
    for scenario in ["follow", "goto-pathchange"] {
        let mut sc = Scenario::load(scenario).unwrap();
        sc.duration_s = 200.0;
        let opts = RunOptions {
            law: FollowLaw::Smc,
            faults,
            key: Some(bench_key().unwrap()),
            ..RunOptions::default()
        };
        let out = run_embedded(&sc, &opts).unwrap();
        let engaged = out.gateway.iter().filter(|g| g.engaged).count();
        eprintln!(
            "{name}, {scenario}: engaged {:.1} s of {:.0}; transitions {:?}",
            engaged as f64 * CONTROL_PERIOD_S,
            sc.duration_s,
            out.transitions
        );
        assert!(engaged > 1000, "{name}, {scenario}: never engaged");
        for (t, text) in &out.transitions {
            assert!(
                !text.contains("actuator implausible") && !text.contains("contradicts the motion"),
                "{name}, {scenario}: tripped at {t:.2} s: {text}"
            );
        }
        if scenario == "follow" {
            assert!(
                out.transitions
                    .iter()
                    .all(|(_, t)| !t.starts_with("disengaged")),
                "{name}: FOLLOW disengaged: {:?}",
                out.transitions
            );
        }
    }
}

#[test]
fn a_steering_ecu_that_follows_at_once_30_ms_late_does_not_trip() {
    // AgIsoStack++'s steering controller: the commanded curvature reported ~30 ms later.
    assert_no_steering_trip(
        "at once, 30 ms late",
        FaultConfig {
            steering_follows_at_once: true,
            extra_delay_s: 0.03,
            ..FaultConfig::default()
        },
    );
}

#[test]
fn a_steering_ecu_at_the_profiles_rate_does_not_trip() {
    assert_no_steering_trip("the profile's rate", FaultConfig::default());
    assert_no_steering_trip(
        "twice the profile's rate",
        FaultConfig {
            steering_speed_factor: Some(2.0),
            ..FaultConfig::default()
        },
    );
}

#[test]
fn a_steering_ecu_twice_as_slow_as_the_profile_trips() {
    let out = follow(
        20.0,
        FaultConfig {
            steering_speed_factor: Some(0.5),
            ..FaultConfig::default()
        },
        RunOptions::default(),
    );
    let (t, text) = first_disengagement(&out);
    eprintln!("twice as slow: safe state at {t:.2} s: {text}");
    assert!(
        text.contains("actuator implausible: steering does not follow"),
        "{text}"
    );
    // In the FOLLOW transient (the 2 m / 5 deg start, command at 1 s).
    assert!(t < 10.0, "{t}");
}

#[test]
fn wheels_stuck_while_reporting_the_command_trip_the_motion_check() {
    // 0.5 s into the FOLLOW transient: the report follows the command, the wheels do not.
    let onset = 1.5;
    let out = follow(
        15.0,
        FaultConfig {
            wheels_stuck_reporting_command_at_s: Some(onset),
            ..FaultConfig::default()
        },
        RunOptions::default(),
    );
    let m = GatewayConfig::default().motion_check;
    let held = out
        .plant
        .iter()
        .find(|r| r.t >= onset - 1e-9)
        .unwrap()
        .state
        .estimated_curvature_per_m;
    // When the command (= the report) first leaves the held curvature by the band.
    let departs = out
        .gateway
        .iter()
        .find(|g| {
            g.engaged && g.trace.t >= onset && {
                let k = g.trace.curvature_per_m;
                (k - held).abs() > m.abs_tolerance_per_m + m.rel_tolerance * k.abs()
            }
        })
        .map(|g| g.trace.t)
        .unwrap();
    // Then the window's mean crosses the band (one window), a heading and an AGMI period to
    // see it, the sustain, a control period.
    let bound = (departs - onset)
        + m.window_s
        + FEEDBACK_100MS
        + FEEDBACK_100MS
        + m.sustain_s
        + CONTROL_PERIOD_S;
    eprintln!("stuck wheels reporting the command: held {held:.4} 1/m, departs at {departs:.2} s");
    assert_tripped(
        "stuck wheels reporting the command",
        &out,
        onset,
        bound,
        "steering report contradicts the motion",
    );
}
