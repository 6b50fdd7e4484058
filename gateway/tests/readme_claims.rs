//! One test per claim of docs/states.md's tables of the gateway's states and its limits (the
//! README's until issue #26), asserted on the frames the slave puts on the bus and their times
//! in simulated time (issue #17). The documented constants are written here, never read back
//! from the configuration under test, so a changed default fails a test.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{
    CURVATURE_LSB, DT, Node, Rig, RigOptions, Seen, assert_safe_within_one_period, is_safe,
    tsc1_controls,
};
use dbc::Frame;
use dbc::j1939::pgn_of;
use dbc::messages::{
    Agmi, Agsc, CogSogRapid, Eec1, Etc2, Gbsd, PositionRapid, Tc1, Tsc1, VesselHeading, Wbsd,
};
use dbc::profile::TractorProfile;
use gateway::config::GatewayConfig;
use gateway::link::LinkMessage;
use gateway::safety::gate::{Command, GateState, Limits, Reason, SafetyGate, Wish};
use plant_vcan::FaultConfig;

/// docs/states.md: "≤ 2000 rpm/s change".
const DOC_RPM_RATE_PER_S: f64 = 2000.0;
/// docs/states.md: "≤ 0.5 m⁻¹/s change".
const DOC_CURVATURE_RATE_PER_M_S: f64 = 0.5;
/// docs/threat-model.md: "rejects GNSS jumps over 5 m".
const DOC_GNSS_JUMP_M: f64 = 5.0;
/// The default profile (dbc/profiles/tractor.toml): idle, rated, steering limit, wheelbase.
const IDLE_RPM: f64 = 800.0;
const RATED_RPM: f64 = 2600.0;
const MAX_STEER_DEG: f64 = 38.0;
const WHEELBASE_M: f64 = 2.10;
/// TSC1 requested speed resolution (SPN 898: 0.125 rpm/bit).
const RPM_LSB: f64 = 0.125;

const T_TRIGGER: f64 = 3.0;

fn max_curvature() -> f64 {
    MAX_STEER_DEG.to_radians().tan() / WHEELBASE_M
}

#[test]
fn the_default_profile_is_the_one_these_constants_describe() {
    let p = TractorProfile::default_profile().unwrap();
    assert_eq!(p.engine.idle_rpm, IDLE_RPM);
    assert_eq!(p.engine.rated_rpm, RATED_RPM);
    assert!((p.steering.max_angle_rad.to_degrees() - MAX_STEER_DEG).abs() < 1e-9);
    assert!((p.wheelbase_m() - WHEELBASE_M).abs() < 1e-9);
}

/// A far master (100 m ahead, 1.5 m/s) and a slave 0.5 rad off: the controller wants full
/// speed and full lock, so every limit binds.
fn far_master(profile: Option<TractorProfile>) -> Rig {
    let opts = RigOptions {
        master: Some((0.0, 100.0, 0.0, 1.5)),
        slave_pose: (0.0, 0.0, 0.5),
        profile,
        ..RigOptions::default()
    };
    let mut rig = Rig::new(opts);
    rig.keep_plant_frames = true;
    rig.run_until(1.0);
    rig.follow().unwrap();
    assert!(rig.slave.gate().is_engaged());
    rig.run_until(25.0);
    assert!(
        rig.slave.gate().is_engaged(),
        "{:?}",
        rig.slave.gate_state()
    );
    rig
}

fn controlling_tsc1(rig: &Rig) -> Vec<(f64, f64)> {
    rig.commands_after(Tsc1::PGN, 0.0)
        .iter()
        .filter(|s| tsc1_controls(&s.frame))
        .map(|s| {
            let m = Tsc1::from_frame(&s.frame).unwrap();
            (s.t, m.req_speed.value().unwrap())
        })
        .collect()
}

fn steering_agsc(rig: &Rig) -> Vec<(f64, f64)> {
    rig.commands_after(Agsc::PGN, 0.0)
        .iter()
        .filter_map(|s| {
            let m = Agsc::from_frame(&s.frame).unwrap();
            (m.curvature_cmd_status == Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER)
                .then(|| (s.t, m.commanded_curvature.value().unwrap() / 1000.0))
        })
        .collect()
}

#[test]
fn engine_speed_within_idle_and_rated_and_at_most_2000_rpm_per_s() {
    let rig = far_master(None);
    let tsc1 = controlling_tsc1(&rig);
    assert!(tsc1.len() > 2000, "{}", tsc1.len());
    let mut steepest: f64 = 0.0;
    for w in tsc1.windows(2) {
        let ((t0, r0), (t1, r1)) = (w[0], w[1]);
        assert!((IDLE_RPM..=RATED_RPM).contains(&r1), "{r1} rpm at {t1}");
        let allowed = DOC_RPM_RATE_PER_S * (t1 - t0) + RPM_LSB;
        assert!(
            (r1 - r0).abs() <= allowed + 1e-9,
            "{r0} rpm at {t0} -> {r1} rpm at {t1}: over {DOC_RPM_RATE_PER_S} rpm/s"
        );
        steepest = steepest.max((r1 - r0).abs() / (t1 - t0));
    }
    // The limit binds (the wish jumps between table entries): a gate without it would show.
    assert!(
        steepest >= 0.95 * DOC_RPM_RATE_PER_S,
        "steepest change {steepest} rpm/s: the limit never bound"
    );
}

#[test]
fn curvature_within_the_steering_limit_and_at_most_0_5_per_m_s() {
    let rig = far_master(None);
    let agsc = steering_agsc(&rig);
    assert!(agsc.len() > 200, "{}", agsc.len());
    let kmax = max_curvature();
    // The first command after engaging starts from straight.
    let engaged_at = 1.0;
    let (t_first, k_first) = agsc[0];
    assert!((t_first - engaged_at).abs() < DT, "{t_first}");
    assert!(
        k_first.abs() <= DOC_CURVATURE_RATE_PER_M_S * DT + CURVATURE_LSB,
        "first curvature {k_first}"
    );
    let mut steepest: f64 = 0.0;
    let mut largest: f64 = 0.0;
    for w in agsc.windows(2) {
        let ((t0, k0), (t1, k1)) = (w[0], w[1]);
        assert!(k1.abs() <= kmax + CURVATURE_LSB, "curvature {k1} at {t1}");
        let allowed = DOC_CURVATURE_RATE_PER_M_S * (t1 - t0) + 2.0 * CURVATURE_LSB;
        assert!(
            (k1 - k0).abs() <= allowed + 1e-12,
            "{k0} at {t0} -> {k1} at {t1}: over {DOC_CURVATURE_RATE_PER_M_S}/m/s"
        );
        steepest = steepest.max((k1 - k0).abs() / (t1 - t0));
        largest = largest.max(k1.abs());
    }
    assert!(
        steepest >= 0.9 * DOC_CURVATURE_RATE_PER_M_S,
        "steepest {steepest}/m/s: the rate limit never bound"
    );
    assert!(
        largest > 0.5 * kmax,
        "largest {largest}: never steered hard"
    );
}

/// Every engaged TC1 with the gear ETC2 reported and the wheel speed WBSD reported just before.
fn tc1_with_reports(rig: &Rig) -> Vec<(f64, i32, i32, f64)> {
    let mut gear: Option<i32> = None;
    let mut speed: Option<f64> = None;
    let mut out = Vec::new();
    for s in &rig.seen {
        let id = s.frame.id();
        match (s.from, pgn_of(id)) {
            (Node::Plant, Etc2::PGN) => {
                gear = Etc2::from_frame(&s.frame)
                    .unwrap()
                    .current_gear
                    .value()
                    .map(|g| g.round() as i32);
            }
            (Node::Plant, Wbsd::PGN) => {
                speed = Wbsd::from_frame(&s.frame)
                    .unwrap()
                    .wheel_based_speed
                    .value();
            }
            (Node::Slave, Tc1::PGN) => {
                let m = Tc1::from_frame(&s.frame).unwrap();
                if m.disengage_driveline_req != Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE
                    && let (Some(g), Some(v)) = (gear, speed)
                {
                    out.push((s.t, m.req_gear.value().unwrap() as i32, g, v));
                }
            }
            _ => {}
        }
    }
    out
}

#[test]
fn gear_steps_one_at_a_time_from_the_reported_gear() {
    let rig = far_master(None);
    let tc1 = tc1_with_reports(&rig);
    assert!(tc1.len() > 400);
    let mut shifts = 0;
    for w in tc1.windows(2) {
        let ((t0, g0, _, _), (t1, g1, current, _)) = (w[0], w[1]);
        assert!((g1 - g0).abs() <= 1, "gear {g0} at {t0} -> {g1} at {t1}");
        assert!(
            (g1 - current).abs() <= 1,
            "gear {g1} at {t1} with {current} reported"
        );
        shifts += usize::from(g1 != g0);
    }
    assert!(shifts >= 2, "{shifts} shifts: the scenario never shifted");
}

#[test]
fn shifts_only_at_standstill_where_the_profile_says_so() {
    // With the default profile (shifting while moving allowed) the same run does shift on the
    // move, so the rule below has something to hold back.
    let free = tc1_with_reports(&far_master(None));
    assert!(
        free.iter()
            .any(|&(_, g, cur, v)| g != cur && v.abs() > 0.05),
        "no shift on the move with the default profile"
    );
    let mut p = TractorProfile::default_profile().unwrap();
    p.transmission.shift_while_moving = false;
    let strict = tc1_with_reports(&far_master(Some(p)));
    assert!(strict.len() > 400);
    for (t, g, current, v) in strict {
        if v.abs() > 0.05 {
            assert_eq!(
                g, current,
                "gear {g} requested at {t} while moving at {v} m/s in {current}"
            );
        }
    }
}

#[test]
fn a_non_finite_wish_is_replaced_by_idle_and_straight() {
    let limits = Limits {
        min_rpm: IDLE_RPM,
        max_rpm: RATED_RPM,
        rpm_rate: DOC_RPM_RATE_PER_S,
        max_gear: 8,
        max_curvature: max_curvature(),
        curvature_rate: DOC_CURVATURE_RATE_PER_M_S,
        shift_only_stopped: false,
    };
    for (rpm, kappa) in [
        (f64::NAN, f64::NAN),
        (f64::INFINITY, 0.1),
        (1500.0, f64::NEG_INFINITY),
        (f64::NEG_INFINITY, f64::NAN),
    ] {
        let mut g = SafetyGate::new(limits, vec![]);
        g.request_engage(0.0, None).unwrap();
        let w = Wish {
            rpm,
            gear: 1,
            curvature_per_m: kappa,
        };
        // Straight after engaging and idle: exactly, not "some command".
        assert_eq!(
            g.command(Some(w), DT, 1, 0.0),
            Command::Control {
                rpm: IDLE_RPM,
                gear: 1,
                curvature_per_m: 0.0
            },
            "wish {rpm} rpm, {kappa} 1/m"
        );
        assert_eq!(g.counts().clipped, 1);
        // From a standing 1500 rpm and 0.2 1/m the replacement pulls toward idle and straight
        // at the rate limits.
        let mut g = SafetyGate::new(limits, vec![]);
        g.request_engage(0.0, None).unwrap();
        let steady = Wish {
            rpm: 1500.0,
            gear: 1,
            curvature_per_m: 0.2,
        };
        for _ in 0..100 {
            g.command(Some(steady), DT, 1, 0.0);
        }
        let Command::Control {
            rpm: r,
            curvature_per_m: k,
            ..
        } = g.command(Some(w), DT, 1, 0.0)
        else {
            panic!()
        };
        assert!((r - (1500.0 - DOC_RPM_RATE_PER_S * DT)).abs() < 1e-9, "{r}");
        assert!(
            (k - (0.2 - DOC_CURVATURE_RATE_PER_M_S * DT)).abs() < 1e-12,
            "{k}"
        );
    }
}

#[test]
fn only_whitelisted_identifiers_leave_the_gate() {
    let limits = Limits {
        min_rpm: IDLE_RPM,
        max_rpm: RATED_RPM,
        rpm_rate: DOC_RPM_RATE_PER_S,
        max_gear: 8,
        max_curvature: max_curvature(),
        curvature_rate: DOC_CURVATURE_RATE_PER_M_S,
        shift_only_stopped: false,
    };
    let ours = [0x0C00_0080, 0x0C01_0380, 0x0CAD_1380];
    let mut g = SafetyGate::new(limits, ours.to_vec());
    for id in ours {
        assert!(g.allow(id));
    }
    for id in [0x0C00_0081, 0x0C00_0180, 0x0CF0_0400, 0x18EE_FF80, 0] {
        assert!(!g.allow(id), "0x{id:08X} passed");
    }
    assert_eq!(g.counts().blocked, 5);
    g.set_whitelist(vec![]);
    assert!(!g.allow(ours[0]));
    assert_eq!(g.counts().blocked, 6);
    // On the bus: from our claimed address, nothing but the three command identifiers.
    let rig = far_master(None);
    for s in rig.slave_frames() {
        if !common::is_network_management(&s.frame) {
            assert!(
                ours.contains(&s.frame.id()),
                "0x{:08X} at {}",
                s.frame.id(),
                s.t
            );
        }
    }
}

/// Frame intervals of one command PGN from `t0` to `t1`.
fn intervals(rig: &Rig, pgn: u32, t0: f64, t1: f64) -> Vec<f64> {
    let ts: Vec<f64> = rig
        .commands_after(pgn, t0)
        .iter()
        .filter(|s| s.t < t1 - 1e-9)
        .map(|s| s.t)
        .collect();
    ts.windows(2).map(|w| w[1] - w[0]).collect()
}

#[test]
fn engaged_frames_at_10_50_100_ms_and_release_frames_after_cs() {
    let mut rig = Rig::engaged_follow(RigOptions::default());
    rig.keep_plant_frames = true;
    rig.run_until(T_TRIGGER);
    rig.command(LinkMessage::StopCommand { t: T_TRIGGER })
        .unwrap();
    rig.run_until(15.0);
    for (pgn, period, from, to) in [
        (Tsc1::PGN, 0.010, 1.0, T_TRIGGER),
        (Tc1::PGN, 0.050, 1.0, T_TRIGGER),
        (Agsc::PGN, 0.100, 1.0, T_TRIGGER),
        (Tsc1::PGN, 0.010, T_TRIGGER, 15.0),
        (Tc1::PGN, 0.050, T_TRIGGER, 15.0),
        (Agsc::PGN, 0.100, T_TRIGGER, 15.0),
    ] {
        let iv = intervals(&rig, pgn, from, to);
        let expected = ((to - from) / period).round() as usize - 1;
        assert_eq!(iv.len(), expected, "PGN {pgn:X} from {from}");
        assert!(
            iv.iter().all(|d| (d - period).abs() < 1e-6),
            "PGN {pgn:X}: {iv:?}"
        );
    }
    // Engaged: in control; released: the safe state, exactly.
    for s in rig.commands_after(Tsc1::PGN, 1.0) {
        let m = Tsc1::from_frame(&s.frame).unwrap();
        if s.t < T_TRIGGER - 1e-9 {
            assert_eq!(m.override_ctrl_mode, Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL);
        } else {
            assert_eq!(
                m.override_ctrl_mode,
                Tsc1::OVERRIDE_CTRL_MODE_OVERRIDE_DISABLED
            );
        }
    }
    for s in rig.commands_after(Tc1::PGN, T_TRIGGER) {
        let m = Tc1::from_frame(&s.frame).unwrap();
        assert_eq!(m.req_gear.value(), Some(0.0));
        assert_eq!(
            m.disengage_driveline_req,
            Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE
        );
    }
    for s in rig.commands_after(Agsc::PGN, T_TRIGGER) {
        let m = Agsc::from_frame(&s.frame).unwrap();
        assert_eq!(m.commanded_curvature.value(), Some(0.0));
        assert_eq!(
            m.curvature_cmd_status,
            Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER
        );
    }
    assert_safe_within_one_period(&rig, T_TRIGGER);
    // "the tractor stops and stays stopped"
    let speed_after = |t0: f64| {
        rig.seen
            .iter()
            .filter(|s| s.from == Node::Plant && s.t >= t0 && pgn_of(s.frame.id()) == Wbsd::PGN)
            .map(|s| {
                Wbsd::from_frame(&s.frame)
                    .unwrap()
                    .wheel_based_speed
                    .value()
                    .unwrap()
            })
            .fold(0.0, f64::max)
    };
    assert!(speed_after(8.0) < 0.01, "moving at {}", speed_after(8.0));
}

/// GOTO to a target 12 m ahead, the master parked 200 m away; returns the rig, the time of the
/// release and the true distance to the target then.
fn goto_run() -> (Rig, Option<(f64, f64)>) {
    let opts = RigOptions {
        master: Some((200.0, 0.0, 0.0, 0.0)),
        slave_pose: (0.0, 0.0, 0.0),
        ..RigOptions::default()
    };
    let mut rig = Rig::new(opts);
    rig.run_until(1.0);
    let target = (0.0, 12.0);
    let (lat, lon) = rig.slave.plane().to_wgs84(target.0, target.1);
    let reply = rig
        .command(LinkMessage::GotoCommand {
            t: 1.0,
            lat_deg: lat,
            lon_deg: lon,
            heading_deg: 0.0,
        })
        .unwrap();
    assert!(reply.contains(" SG,1.000,"), "{reply}");
    assert!(rig.slave.gate().is_engaged());
    let mut released = None;
    while rig.t() < 60.0 {
        rig.run_step();
        if released.is_none() && !rig.slave.gate().is_engaged() {
            let s = rig.plant.state();
            let d = ((s.x - target.0).powi(2) + (s.y - target.1).powi(2)).sqrt();
            released = Some((rig.t() - DT, d));
        }
    }
    (rig, released)
}

#[test]
fn goto_target_reached_releases_the_tractor() {
    let (rig, released) = goto_run();
    let (t_rel, d) = released.expect("GOTO never released: arrival does not disengage");
    assert_eq!(
        rig.slave.gate_state(),
        &GateState::Disengaged(Reason::Arrived)
    );
    let (_, text) = rig.slave.gate().transitions().last().unwrap();
    assert_eq!(text, "disengaged: GOTO target reached");
    assert!(d < 1.0, "released {d} m from the target");
    assert!(t_rel > 5.0, "released at {t_rel}: before driving there");
    assert_safe_within_one_period(&rig, t_rel);
    // It drove there under control, then stayed released.
    let controlled = rig
        .commands_after(Tsc1::PGN, 1.0)
        .iter()
        .filter(|s| s.t < t_rel - 1e-9)
        .all(|s| tsc1_controls(&s.frame));
    assert!(controlled);
    assert!(rig.plant.state().speed_mps.abs() < 0.01);
}

/// A genuine feedback frame of `pgn`, re-sent from `source`.
fn forged(rig: &Rig, pgn: u32, source: u8) -> Frame {
    let genuine = rig
        .seen
        .iter()
        .rev()
        .find(|s: &&Seen| s.from == Node::Plant && pgn_of(s.frame.id()) == pgn)
        .unwrap_or_else(|| panic!("no {pgn:X} on the bus"))
        .frame;
    Frame::extended((genuine.id() & !0xFF) | u32::from(source), genuine.data()).unwrap()
}

#[test]
fn every_feedback_message_from_a_wrong_source_address_disengages() {
    for (pgn, name) in [
        (Eec1::PGN, Eec1::NAME),
        (Etc2::PGN, Etc2::NAME),
        (Agmi::PGN, Agmi::NAME),
        (Wbsd::PGN, Wbsd::NAME),
        (Gbsd::PGN, Gbsd::NAME),
        (PositionRapid::PGN, PositionRapid::NAME),
        (CogSogRapid::PGN, CogSogRapid::NAME),
        (VesselHeading::PGN, VesselHeading::NAME),
    ] {
        // 0x1D: next to the GNSS receiver's 0x1C; 0x00: the engine's address.
        for source in [0x1D_u8, 0x00] {
            let mut rig = Rig::engaged_follow(RigOptions::default());
            rig.keep_plant_frames = true;
            rig.run_until(T_TRIGGER);
            let f = forged(&rig, pgn, source);
            let expected = dbc::j1939::source_of(f.id());
            if pgn == Eec1::PGN && source == 0x00 {
                continue; // the engine's own address: genuine
            }
            rig.inject(f);
            rig.run_until(T_TRIGGER + 0.5);
            assert_eq!(
                rig.slave.gate_state(),
                &GateState::Disengaged(Reason::WrongSource {
                    message: name,
                    source: expected
                }),
                "{name} from 0x{source:02X}"
            );
            assert_safe_within_one_period(&rig, T_TRIGGER);
            assert_eq!(rig.slave.feedback().wrong_source, 1, "{name}");
        }
    }
}

/// A slave engaged in FOLLOW whose GNSS jumps `jump_m` east at `T_TRIGGER`.
fn jumped(jump_m: f64) -> Rig {
    let opts = RigOptions {
        faults: FaultConfig {
            gnss_jump_at_s: Some(T_TRIGGER),
            gnss_jump_m: jump_m,
            ..FaultConfig::default()
        },
        cfg: GatewayConfig::default(),
        ..RigOptions::default()
    };
    let mut rig = Rig::engaged_follow(opts);
    rig.run_until(T_TRIGGER + 0.25);
    rig
}

#[test]
fn gnss_jump_of_4_9_m_is_accepted_and_5_1_m_rejected() {
    let below = jumped(DOC_GNSS_JUMP_M - 0.1);
    let fb = below.slave.feedback();
    assert_eq!(fb.gnss_jumps, 0, "a 4.9 m jump was rejected");
    let (x, _) = fb.position.unwrap();
    let truth = below.plant.state();
    assert!(
        (x - truth.x - (DOC_GNSS_JUMP_M - 0.1)).abs() < 0.1,
        "{x} vs {}",
        truth.x
    );
    let above = jumped(DOC_GNSS_JUMP_M + 0.1);
    let fb = above.slave.feedback();
    assert!(fb.gnss_jumps >= 1, "a 5.1 m jump was accepted");
    let (x, _) = fb.position.unwrap();
    assert!((x - above.plant.state().x).abs() < 0.2, "{x}");
}

/// The limit exactly, on the intake: a standing tractor, fixes 4.99 / 5.01 m off the last.
#[test]
fn gnss_jump_limit_is_exactly_5_m_at_the_intake() {
    use gateway::feedback::{Feedback, Intake};
    let cfg = GatewayConfig::default();
    let ltp =
        dbc::geo::LocalTangentPlane::new(cfg.origin.lat_deg, cfg.origin.lon_deg, 0.0).unwrap();
    let fix = |x: f64, y: f64| {
        let (lat, lon) = ltp.to_wgs84(x, y);
        PositionRapid {
            latitude: dbc::Sig::Value(lat),
            longitude: dbc::Sig::Value(lon),
        }
        .to_frame(cfg.ecus.gnss, 0xFF)
        .unwrap()
    };
    // Positions on the wire are quantised to 1e-7 deg (about 1 cm): stay 2 cm from the limit.
    for (dy, accepted) in [
        (DOC_GNSS_JUMP_M - 0.02, true),
        (DOC_GNSS_JUMP_M + 0.02, false),
    ] {
        let mut fb = Feedback::default();
        let first = fb.intake(&fix(0.0, 0.0), 0.0, &cfg.ecus, &ltp, cfg.safety.gnss_jump_m);
        assert!(matches!(first, Intake::Applied(_)), "{first:?}");
        let next = fb.intake(&fix(0.0, dy), 0.1, &cfg.ecus, &ltp, cfg.safety.gnss_jump_m);
        if accepted {
            assert!(matches!(next, Intake::Applied(_)), "{dy}: {next:?}");
        } else {
            assert!(matches!(next, Intake::GnssJump { .. }), "{dy}: {next:?}");
        }
    }
}

/// Silent until engaged, then (docs/states.md, "Silent" row) nothing but the address claim.
#[test]
fn silent_until_a_fresh_command() {
    let mut rig = Rig::new(RigOptions::default());
    rig.run_until(5.0);
    assert_eq!(rig.slave.gate_state(), &GateState::Silent);
    assert!(rig.slave_frames().count() > 0);
    assert!(
        rig.slave_frames()
            .all(|s| common::is_network_management(&s.frame))
    );
    rig.follow().unwrap();
    rig.run_until(5.5);
    assert!(rig.slave.gate().is_engaged());
    let first = rig
        .slave_frames()
        .find(|s| !common::is_network_management(&s.frame))
        .unwrap();
    assert!((first.t - 5.0).abs() < 1e-9, "first command at {}", first.t);
    assert!(!is_safe(&first.frame) || pgn_of(first.frame.id()) != Tsc1::PGN);
}

/// The slave's frame counter counts every frame it put on the bus, claim answers included
/// (a contender makes the slave answer from `on_frame`).
#[test]
fn frames_out_counts_every_frame_the_slave_sent() {
    use dbc::address_claim::{AddressClaimer, Name};
    let opts = RigOptions::default();
    let mut probe = Rig::new(opts.clone());
    probe.run_step();
    let claim = probe
        .slave_frames()
        .find(|s| pgn_of(s.frame.id()) == dbc::j1939::PGN_ADDRESS_CLAIMED)
        .unwrap();
    let ours = Name::from_claim_frame(&claim.frame).unwrap().0;
    let mut rig = Rig::engaged_follow(opts);
    rig.run_until(2.0);
    rig.start_aux(AddressClaimer::new(Name::from_u64(ours.to_u64() + 1), 0x80).unwrap());
    rig.run_until(3.0);
    let sent = rig.slave_frames().count() as u64;
    assert!(sent > 200, "{sent}");
    assert_eq!(rig.slave.counts().frames_out, sent);
    assert_eq!(rig.slave.address(), Some(0x80));
}

/// Bus errors are counted; only bus-off and a lost interface release (safe_state.rs).
#[test]
fn bus_errors_are_counted_and_a_full_queue_does_not_release() {
    let mut rig = Rig::engaged_follow(RigOptions::default());
    rig.run_until(2.0);
    rig.slave
        .on_bus_error(&dbc::bus::BusError::QueueFull, rig.t());
    rig.slave
        .on_bus_error(&dbc::bus::BusError::QueueFull, rig.t());
    rig.run_until(2.5);
    assert_eq!(rig.slave.counts().bus_errors, 2);
    assert!(rig.slave.gate().is_engaged());
}

/// A GNSS frozen from 2 s, the wheels reported at `wheel_mps` on every control period from
/// the transmission's address (the plant's own WBSD every 100 ms in between).
fn frozen_with_wheels(wheel_mps: f64) -> Rig {
    let opts = RigOptions {
        faults: FaultConfig {
            freeze_gnss_at_s: Some(2.0),
            ..FaultConfig::default()
        },
        ..RigOptions::default()
    };
    let tx = opts.cfg.ecus.transmission;
    let mut rig = Rig::engaged_follow(opts);
    let mut m = Wbsd::decode(&[0, 0, 0, 0, 0, 0, 0xFF, 0xFD]).unwrap();
    m.wheel_based_speed = dbc::Sig::Value(wheel_mps);
    let f = m.to_frame(tx, 0xFF).unwrap();
    while rig.t() < 5.0 {
        rig.inject(f);
        rig.run_step();
    }
    rig
}

/// docs/states.md: "GNSS position frozen while the wheels turn (> 0.3 m/s, < 5 cm in 1 s)": wheels
/// under 0.3 m/s are no evidence against a frozen fix.
#[test]
fn gnss_frozen_needs_the_wheels_over_0_3_m_per_s() {
    let slow = frozen_with_wheels(0.29);
    assert!(
        !matches!(
            slow.slave.gate_state(),
            GateState::Disengaged(Reason::GnssFrozen { .. })
        ),
        "{:?}",
        slow.slave.gate_state()
    );
}

/// The control trace (logs, scenario CSVs) carries the period's own numbers.
#[test]
fn the_control_trace_is_filled_each_period() {
    let mut rig = Rig::engaged_follow(RigOptions::default());
    rig.run_until(3.0);
    let tr = rig.slave.trace();
    assert!((tr.t - (rig.t() - DT)).abs() < 1e-9, "{}", tr.t);
    let any = |f: &dyn Fn(&gateway::slave::ControlTrace) -> bool| rig.traces.iter().any(f);
    assert!(any(&|t| t.steer_rad != 0.0));
    assert!(any(&|t| t.speed_mps > 0.0));
    assert!(any(&|t| t.lateral_error != 0.0));
    assert!(any(&|t| t.spacing_error != 0.0));
    let (goto, _) = goto_run();
    assert!(goto.traces.iter().any(|t| t.risk > 0.0));
}

/// A late control period (the host stalled 60 ms) sends what is due once and then keeps each
/// message on its period from there: no burst of TC1 / AGSC catching up.
#[test]
fn a_late_control_period_does_not_bunch_frames() {
    let mut rig = Rig::engaged_follow(RigOptions::default());
    rig.run_until(2.0);
    let t_gap = rig.t();
    rig.step += 5; // 2.00 -> 2.06: no control period (and no plant step) in between
    rig.run_until(3.0);
    assert!(
        rig.slave.gate().is_engaged(),
        "{:?}",
        rig.slave.gate_state()
    );
    for (pgn, period) in [(Tc1::PGN, 0.050), (Agsc::PGN, 0.100)] {
        let ts: Vec<f64> = rig
            .commands_after(pgn, t_gap + 0.05)
            .iter()
            .map(|s| s.t)
            .collect();
        assert!(ts.len() >= 5, "{pgn:X}: {ts:?}");
        // Late by less than a period: back on the grid at once (one shorter interval);
        // never twice within two control periods.
        for w in ts.windows(2) {
            assert!(
                w[1] - w[0] > 2.0 * DT + 1e-6,
                "PGN {pgn:X} at {} and {}",
                w[0],
                w[1]
            );
        }
        for w in ts[1..].windows(2) {
            assert!((w[1] - w[0] - period).abs() < 1e-6, "PGN {pgn:X}: {ts:?}");
        }
        // Back on the grid: TC1 (one period late) restarts from the late period, AGSC (half a
        // period late) keeps its 100 ms grid, 2.10 s.
        assert!((ts[1] - (t_gap + 0.10)).abs() < 1e-6, "PGN {pgn:X}: {ts:?}");
    }
}
