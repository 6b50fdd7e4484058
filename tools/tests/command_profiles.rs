//! Both command profiles closed-loop over the embedded bus: every paper scenario in
//! `isobus-tecu` (Machine Selected Speed Command to the plant's tractor ECU, which picks engine
//! speed and gear through the drivetrain table) holds the same bounds as in `j1939-direct`; the
//! bus carries exactly the profile's command messages; the read-back checks never trip; and the
//! safe state in isobus-tecu is MSSC zero speed + AGSC straight, after which the tractor stands
//! in neutral.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use dbc::j1939::{J1939Id, pgn_of};
use dbc::messages::{Agsc, Eec1, Mss, Mssc, Tc1, Tsc1};
use dbc::{Frame, Sig};
use gateway::command::profile::CommandProfile;
use gateway::config::FollowLaw;
use tools::metrics::{follow_metrics, goto_metrics, samples};
use tools::report::paper;
use tools::runner::{RunOptions, RunOutput, bench_key, run_embedded};
use tools::scenario::Scenario;

fn run(
    name: &str,
    profile: CommandProfile,
    law: FollowLaw,
    opts: RunOptions,
) -> (Scenario, RunOutput) {
    let mut sc = Scenario::load(name).unwrap();
    sc.command_profile = profile;
    let opts = RunOptions {
        law,
        key: Some(bench_key().unwrap()),
        capture: true,
        ..opts
    };
    let out = run_embedded(&sc, &opts).unwrap();
    (sc, out)
}

fn from_gateway(frames: &[Frame], pgn: u32) -> usize {
    frames
        .iter()
        .filter(|f| pgn_of(f.id()) == pgn && J1939Id::from_raw(f.id()).source == 0x80)
        .count()
}

/// No disengagement other than the end of the scenario (arrival): no read-back trip, no stale
/// feedback, no controller fault.
fn assert_no_trip(profile: CommandProfile, out: &RunOutput) {
    let bad: Vec<_> = out
        .transitions
        .iter()
        .filter(|(_, t)| t.starts_with("disengaged") && !t.contains("GOTO target reached"))
        .collect();
    assert!(bad.is_empty(), "{profile}: {bad:?}");
}

fn assert_profile_frames(profile: CommandProfile, out: &RunOutput) {
    let f = &out.frames;
    let (tsc1, tc1, agsc, mssc) = (
        from_gateway(f, Tsc1::PGN),
        from_gateway(f, Tc1::PGN),
        from_gateway(f, Agsc::PGN),
        from_gateway(f, Mssc::PGN),
    );
    assert!(agsc > 100, "{profile}: {agsc} AGSC");
    match profile {
        CommandProfile::J1939Direct => {
            assert!(tsc1 > 1000 && tc1 > 200, "{tsc1} TSC1, {tc1} TC1");
            assert_eq!(mssc, 0);
        }
        CommandProfile::IsobusTecu => {
            assert_eq!((tsc1, tc1), (0, 0), "isobus-tecu sends no TSC1 / TC1");
            assert!(mssc > 100, "{mssc} MSSC");
            // The tractor ECU answered and controlled the engine.
            assert!(f.iter().any(|f| pgn_of(f.id()) == Mss::PGN));
            let controlled = f
                .iter()
                .filter(|f| pgn_of(f.id()) == Eec1::PGN)
                .filter_map(|f| Eec1::from_frame(f).ok())
                .any(|m| m.src_addr_ctrl_device == Sig::Value(240.0));
            assert!(controlled, "EEC1 SPN 1483 never named the tractor ECU");
        }
    }
}

/// The lateral RMS floor of the 2 m / 5 deg start with the profile's steering limits (38 deg,
/// 25 deg/s): a direct optimal-control solution of the kinematic model, m (see
/// tools/tests/scenarios.rs, `fig13_follow_held_to_the_physical_limit`).
const OPTIMAL_LATERAL_M: f64 = 0.270;

#[test]
fn fig13_follow_in_both_profiles_holds_the_paper_bounds() {
    for profile in CommandProfile::ALL {
        let (sc, out) = run("follow", profile, FollowLaw::Smc, RunOptions::default());
        assert_no_trip(profile, &out);
        assert_profile_frames(profile, &out);
        let smp = samples(&sc, &out);
        let m = follow_metrics(&smp);
        let steady: Vec<f64> = smp
            .iter()
            .filter(|s| s.t >= 20.0)
            .map(|s| s.lateral)
            .collect();
        let steady_rms =
            (steady.iter().map(|e| e * e).sum::<f64>() / steady.len().max(1) as f64).sqrt();
        eprintln!("{profile}: {m:?}; lateral RMS over [20, 200] s {steady_rms:.5} m");
        assert!(
            m.rms_spacing_m <= 1.3 * paper::SMC_SPACING_M,
            "{profile}: {m:?}"
        );
        // Both profiles at the physical floor: the steering path (AGSC) is the same in both,
        // and the tractor ECU realises the table speed of MSSC (100 ms) as TSC1 (10 ms) does,
        // so the lateral figure is the same 0.275 m (isobus-tecu 0.2748 m).
        assert!(
            m.rms_lateral_m <= 2.1 * paper::SMC_LATERAL_M,
            "{profile}: {m:?}"
        );
        assert!(
            m.rms_lateral_m <= 1.05 * OPTIMAL_LATERAL_M,
            "{profile}: lateral RMS {} m above 1.05 x {OPTIMAL_LATERAL_M} m: {m:?}",
            m.rms_lateral_m
        );
        assert!(
            steady_rms <= 0.01,
            "{profile}: steady lateral RMS {steady_rms} m: {m:?}"
        );
        // Spacing: MSSC every 100 ms against TSC1's 10 ms costs 1.5 mm (0.0155 against
        // 0.0141 m); each within 10 % of its figure.
        let spacing_figure = match profile {
            CommandProfile::J1939Direct => 0.0141,
            CommandProfile::IsobusTecu => 0.0155,
        };
        assert!(
            m.rms_spacing_m <= 1.1 * spacing_figure,
            "{profile}: spacing RMS {} m above 1.1 x {spacing_figure} m",
            m.rms_spacing_m
        );
    }
}

#[test]
fn goto_scenarios_in_both_profiles_keep_their_outcomes() {
    for profile in CommandProfile::ALL {
        let (sc, out) = run(
            "goto-static",
            profile,
            FollowLaw::Smc,
            RunOptions::default(),
        );
        let g = goto_metrics(&sc, &samples(&sc, &out));
        assert!(g.contact && g.max_risk >= 0.99, "{profile}: {g:?}");
        for (name, closest, risk) in [
            ("goto-slowdown", 12.5, 0.46),
            ("goto-pathchange", 12.6, 0.49),
        ] {
            let (sc, out) = run(name, profile, FollowLaw::Smc, RunOptions::default());
            assert_no_trip(profile, &out);
            assert_profile_frames(profile, &out);
            let g = goto_metrics(&sc, &samples(&sc, &out));
            eprintln!("{profile} {name}: {g:?}");
            assert!(!g.contact, "{profile} {name}: {g:?}");
            assert!(
                (g.closest_m - closest).abs() <= 0.5,
                "{profile} {name}: {g:?}"
            );
            assert!(
                (g.risk_at_closest - risk).abs() <= 0.05,
                "{profile} {name}: {g:?}"
            );
        }
    }
}

#[test]
fn isobus_tecu_safe_state_is_zero_speed_and_straight_then_neutral() {
    // The tractor ECU falls silent at 20 s: its Machine Selected Speed goes stale (3 periods),
    // the gateway disengages and sends MSSC zero speed and AGSC not intended to steer,
    // curvature 0, at once.
    let opts = RunOptions {
        faults: plant_vcan::FaultConfig {
            stop_ecu: Some(plant_vcan::EcuRole::TractorEcu),
            stop_ecu_at_s: 20.0,
            ..plant_vcan::FaultConfig::default()
        },
        ..RunOptions::default()
    };
    let (_, out) = run("follow", CommandProfile::IsobusTecu, FollowLaw::Smc, opts);
    let (t_off, why) = out
        .transitions
        .iter()
        .find(|(_, t)| t.starts_with("disengaged"))
        .cloned()
        .expect("no disengagement");
    assert!(why.contains("feedback MSS stale"), "{why}");
    assert!(t_off > 20.2 && t_off < 20.5, "{t_off}");
    // Frames are captured in order; the plant's truth rows carry the time. After the last
    // commanding MSSC every MSSC is zero speed and every AGSC straight / not steering.
    let last_moving = out
        .frames
        .iter()
        .rposition(|f| {
            pgn_of(f.id()) == Mssc::PGN
                && Mssc::from_frame(f)
                    .is_ok_and(|m| m.speed_setpoint_cmd.value().is_some_and(|v| v > 0.0))
        })
        .unwrap();
    let after = &out.frames[last_moving + 1..];
    let msscs: Vec<Mssc> = after
        .iter()
        .filter(|f| pgn_of(f.id()) == Mssc::PGN)
        .map(|f| Mssc::from_frame(f).unwrap())
        .collect();
    assert!(!msscs.is_empty());
    for m in &msscs {
        assert_eq!(m.speed_setpoint_cmd, Sig::Value(0.0));
        assert_eq!(m.speed_setpoint_limit, Sig::Value(0.0));
    }
    // The AGSC of the last commanding period follows its MSSC; from the first zero-speed MSSC
    // on, every AGSC is straight and not intended to steer.
    let release = after
        .iter()
        .position(|f| pgn_of(f.id()) == Mssc::PGN)
        .unwrap();
    let agscs: Vec<Agsc> = after[release..]
        .iter()
        .filter(|f| pgn_of(f.id()) == Agsc::PGN && J1939Id::from_raw(f.id()).source == 0x80)
        .map(|f| Agsc::from_frame(f).unwrap())
        .collect();
    assert!(!agscs.is_empty());
    assert!(
        agscs
            .iter()
            .all(|a| a.commanded_curvature == Sig::Value(0.0)
                && a.curvature_cmd_status == Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER)
    );
    // Between the last commanding MSSC and the first zero-speed one, at most the AGSC of that
    // same last commanding period.
    let steering_between = after[..release]
        .iter()
        .filter(|f| pgn_of(f.id()) == Agsc::PGN && J1939Id::from_raw(f.id()).source == 0x80)
        .count();
    assert!(steering_between <= 1, "{steering_between}");
    // No TSC1 / TC1 ever; the tractor ends in neutral, stopped.
    assert_eq!(from_gateway(&out.frames, Tsc1::PGN), 0);
    let end = out.plant.last().unwrap();
    assert_eq!(end.state.gear_current, 0, "{:?}", end.state);
    assert!(end.state.speed_mps.abs() < 0.01, "{:?}", end.state);
}
