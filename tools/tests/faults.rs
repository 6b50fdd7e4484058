//! Injected plant faults in the closed loop (issue: trust and hostile input): a lossy, delayed
//! CAN link, a frozen GNSS, a GNSS jump, an ECU that stops.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use gateway::config::{FollowLaw, GatewayConfig};
use plant_vcan::{EcuRole, FaultConfig};
use tools::metrics::{FollowMetrics, follow_metrics, samples};
use tools::runner::{RunOptions, RunOutput, bench_key, run_embedded};
use tools::scenario::Scenario;

/// Control period, s.
const DT: f64 = 0.01;
/// docs/states.md: "GNSS position frozen while the wheels turn (> 0.3 m/s, < 5 cm in 1 s)".
const FROZEN_WINDOW_S: f64 = 1.0;
/// GNSS position fixes every 100 ms (PGN 129025).
const FIX_PERIOD_S: f64 = 0.1;
const FREEZE_AT_S: f64 = 30.0;
const JUMP_AT_S: f64 = 40.0;

fn run(faults: FaultConfig, config: GatewayConfig) -> (Scenario, RunOutput) {
    let sc = Scenario::load("follow").unwrap();
    let opts = RunOptions {
        law: FollowLaw::Smc,
        faults,
        key: Some(bench_key().unwrap()),
        config,
        ..RunOptions::default()
    };
    let out = run_embedded(&sc, &opts).unwrap();
    (sc, out)
}

fn metrics(sc: &Scenario, out: &RunOutput) -> FollowMetrics {
    follow_metrics(&samples(sc, out))
}

/// With independent 10 % loss, three frames of one 10 Hz message in a row are lost about once
/// per 1000 frames, so the default "3 periods" staleness rule trips several times in a 200 s
/// run — by design, and the slave then stops (next test). The lossy-link figure is measured
/// with the staleness rule widened to 5 periods (three in a row -> once per 100 000 frames), a
/// setting for a known-lossy bus; the default stays 3.
///
/// Lateral: within 2x the clean RMS. Spacing: 50 ms of delay that the gateway cannot observe
/// (NMEA 2000 rapid position carries no time stamp) shifts the slave's measured position back
/// by v * 50 ms, up to 0.075 m at 1.5 m/s; the clean run's spacing RMS (0.014 m) is below that
/// bias, so the bound is 2x the clean RMS plus the bias, and stays under the paper's 0.106 m.
#[test]
fn follow_with_10_percent_loss_and_50_ms_delay_stays_within_twice_the_clean_rms() {
    let mut cfg = GatewayConfig::default();
    cfg.safety.feedback_periods = 5.0;
    let (sc, clean) = run(FaultConfig::default(), cfg.clone());
    let clean_m = metrics(&sc, &clean);
    let delay = 0.05;
    let faults = FaultConfig {
        drop_fraction: 0.10,
        extra_delay_s: delay,
        seed: 7,
        ..FaultConfig::default()
    };
    let (sc, lossy) = run(faults, cfg);
    let lossy_m = metrics(&sc, &lossy);
    let engaged_to_end = lossy.gateway.last().is_some_and(|g| g.engaged);
    assert!(
        engaged_to_end,
        "lossy run disengaged: {:?}",
        lossy.transitions
    );
    assert!(
        lossy_m.rms_lateral_m <= 2.0 * clean_m.rms_lateral_m,
        "lateral {} vs clean {}",
        lossy_m.rms_lateral_m,
        clean_m.rms_lateral_m
    );
    let v_max = 1.5;
    assert!(
        lossy_m.rms_spacing_m <= 2.0 * clean_m.rms_spacing_m + v_max * delay,
        "spacing {} vs clean {}",
        lossy_m.rms_spacing_m,
        clean_m.rms_spacing_m
    );
    assert!(
        lossy_m.rms_spacing_m < 0.106,
        "spacing {} not under the paper's",
        lossy_m.rms_spacing_m
    );
    eprintln!(
        "clean: lateral {:.3} spacing {:.3}; 10% loss + 50 ms: lateral {:.3} spacing {:.3}",
        clean_m.rms_lateral_m, clean_m.rms_spacing_m, lossy_m.rms_lateral_m, lossy_m.rms_spacing_m
    );
}

/// The default rule under the same loss: the slave does disengage (and says why) rather than
/// steer on stale data.
#[test]
fn default_staleness_rule_disengages_on_a_lossy_bus_and_says_why() {
    let faults = FaultConfig {
        drop_fraction: 0.10,
        extra_delay_s: 0.05,
        seed: 7,
        ..FaultConfig::default()
    };
    let (_, out) = run(faults, GatewayConfig::default());
    assert!(
        out.transitions.iter().any(|(_, t)| t.contains("stale")),
        "{:?}",
        out.transitions
    );
}

#[test]
fn frozen_gnss_is_detected_and_disengages_the_slave() {
    let faults = FaultConfig {
        freeze_gnss_at_s: Some(FREEZE_AT_S),
        ..FaultConfig::default()
    };
    let (sc, out) = run(faults, GatewayConfig::default());
    let (t, why) = out
        .transitions
        .iter()
        .find(|(_, t)| t.starts_with("disengaged"))
        .cloned()
        .expect("no disengagement");
    assert!(why.contains("GNSS frozen"), "{why}");
    // docs/states.md: "< 5 cm in 1 s" with fixes every 100 ms: the last fix that moved is at most one
    // fix period before the freeze, so detection is 1 s after it, within one fix period and
    // one control period: [30.9, 31.01] s.
    eprintln!("frozen GNSS at 30 s detected at {t:.2} s");
    assert!(
        (FREEZE_AT_S + FROZEN_WINDOW_S - FIX_PERIOD_S - 1e-9
            ..=FREEZE_AT_S + FROZEN_WINDOW_S + DT + 1e-9)
            .contains(&t),
        "detected at {t}"
    );
    // The tractor comes to a stop afterwards.
    let last = out.plant.last().unwrap();
    assert!(
        last.state.speed_mps.abs() < 0.05,
        "still moving at {}",
        last.state.speed_mps
    );
    let _ = sc;
}

#[test]
fn gnss_jump_of_8_m_is_rejected_not_steered_at() {
    let (sc, clean) = run(FaultConfig::default(), GatewayConfig::default());
    let faults = FaultConfig {
        gnss_jump_at_s: Some(JUMP_AT_S),
        gnss_jump_m: 8.0,
        ..FaultConfig::default()
    };
    let (_, jumped) = run(faults, GatewayConfig::default());
    // Up to the release that the stale (rejected) position causes, the wish never swings
    // toward the phantom 8 m offset: the steering stays within 0.15 rad of the clean run.
    // Fault times are the plant's (absolute) time: the comparison starts at the jump itself.
    let start = (JUMP_AT_S / sc.dt_s).round() as usize;
    assert!((jumped.gateway[start].step as f64 * sc.dt_s - JUMP_AT_S).abs() < 1e-9);
    let mut compared = 0;
    for (a, b) in clean.gateway[start..]
        .iter()
        .zip(jumped.gateway[start..].iter())
    {
        if !b.engaged {
            break;
        }
        assert!(
            (a.trace.steer_rad - b.trace.steer_rad).abs() < 0.15,
            "steering jumped at step {}",
            b.step
        );
        compared += 1;
    }
    // The rejected fixes leave the position 3 periods (0.3 s) from stale: at least 20 control
    // periods after the jump were compared while engaged.
    eprintln!("gnss jump: {compared} engaged steps compared after the jump");
    assert!(
        compared >= 20,
        "only {compared} steps compared after the jump"
    );
    // And the slave never drove toward the phantom position.
    let max_dev = jumped
        .plant
        .iter()
        .zip(clean.plant.iter())
        .map(|(j, c)| (j.state.x - c.state.x).abs())
        .fold(0.0, f64::max);
    assert!(max_dev < 1.0, "slave moved {max_dev} m off the clean track");
}

#[test]
fn a_stopped_engine_ecu_disengages_the_slave() {
    let faults = FaultConfig {
        stop_ecu: Some(EcuRole::Engine),
        stop_ecu_at_s: 20.0,
        ..FaultConfig::default()
    };
    let (_, out) = run(faults, GatewayConfig::default());
    let (t, why) = out
        .transitions
        .iter()
        .find(|(_, t)| t.starts_with("disengaged"))
        .cloned()
        .expect("no disengagement");
    assert!(why.contains("EEC1"), "{why}");
    // EEC1 every 20 ms, stale after 3 periods: the last frame at 19.98-20.00 s, released at
    // the first control period more than 60 ms after it.
    eprintln!("engine ECU stopped at 20 s, released at {t:.2} s");
    assert!(
        (20.0 + 3.0 * 0.020 - 0.020 - 1e-9..=20.0 + 3.0 * 0.020 + DT + 1e-9).contains(&t),
        "at {t}"
    );
}
