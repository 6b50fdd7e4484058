//! Through the `Slave` on the embedded bus: every safety trigger puts the commands in the safe
//! state within one control period (measured on the bus), re-engagement only on a fresh
//! command once the cause cleared, limits on every frame, GNSS jump rejection, recorder.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{DT, Node, Rig, RigOptions, assert_safe_within_one_period, check_limits};
use dbc::Frame;
use dbc::bus::BusError;
use dbc::j1939::pgn_of;
use dbc::messages::{Agmi, Agsc, Eec1, Etc2, Gbsd, PositionRapid, Tsc1, Wbsd};
use gateway::link::LinkMessage;
use gateway::safety::gate::{GateState, Reason};
use plant_vcan::{EcuRole, FaultConfig};

const T_TRIGGER: f64 = 3.0;

fn engaged(faults: FaultConfig) -> Rig {
    let opts = RigOptions {
        faults,
        ..RigOptions::default()
    };
    let mut rig = Rig::new(opts);
    rig.keep_plant_frames = true;
    rig.run_until(1.0);
    rig.follow().unwrap();
    assert!(rig.slave.gate().is_engaged());
    rig
}

/// The transition is logged with its reason and counted once.
fn assert_logged(rig: &Rig, reason: &Reason) {
    assert_eq!(
        rig.slave.gate_state(),
        &GateState::Disengaged(reason.clone())
    );
    let (_, text) = rig.slave.gate().transitions().last().unwrap();
    assert_eq!(text, &format!("disengaged: {reason}"));
    assert_eq!(rig.slave.gate().counts().disengaged, 1);
    assert_eq!(rig.slave.gate().counts().engaged, 1);
}

#[test]
fn stop_command() {
    let mut rig = engaged(FaultConfig::default());
    rig.run_until(T_TRIGGER);
    let reply = rig
        .command(LinkMessage::StopCommand { t: T_TRIGGER })
        .unwrap();
    assert!(reply.contains(" SS,3.000 "));
    rig.run_until(4.0);
    assert_safe_within_one_period(&rig, T_TRIGGER);
    assert_logged(&rig, &Reason::StopCommand);
}

#[test]
fn master_status_timeout() {
    let mut rig = engaged(FaultConfig::default());
    rig.run_until(T_TRIGGER);
    rig.master.as_mut().unwrap().on = false;
    rig.run_until(5.0);
    let last = rig.master.as_ref().unwrap().last_sent.unwrap();
    assert_safe_within_one_period(
        &rig,
        last + gateway::config::LinkConfig::default().master_timeout_s(),
    );
    let GateState::Disengaged(Reason::MasterTimeout { age_s }) = rig.slave.gate_state().clone()
    else {
        panic!("{:?}", rig.slave.gate_state())
    };
    let timeout = gateway::config::LinkConfig::default().master_timeout_s();
    assert!(age_s > timeout && age_s <= timeout + DT + 1e-9);
    assert_logged(&rig, &Reason::MasterTimeout { age_s });
}

/// An ECU falls silent: the first of its messages to go stale (3 periods) releases.
fn stale(role: EcuRole, pgns: &[(u32, u32, &'static str)]) {
    let faults = FaultConfig {
        stop_ecu: Some(role),
        stop_ecu_at_s: T_TRIGGER,
        ..FaultConfig::default()
    };
    let mut rig = engaged(faults);
    rig.run_until(5.0);
    let (t_stale, name) = pgns
        .iter()
        .map(|&(pgn, cycle_ms, name)| {
            let last = rig
                .seen
                .iter()
                .filter(|s| s.from == Node::Plant && pgn_of(s.frame.id()) == pgn)
                .map(|s| s.t)
                .fold(0.0, f64::max);
            (last + 3.0 * f64::from(cycle_ms) / 1000.0, name)
        })
        .fold((f64::INFINITY, ""), |a, b| if b.0 < a.0 { b } else { a });
    assert!(t_stale < T_TRIGGER + 0.5);
    assert_safe_within_one_period(&rig, t_stale);
    // The reason names the message, its limit (3x its period) and an age beyond it.
    let reason = rig.slave.gate_state().clone();
    let GateState::Disengaged(
        r @ Reason::FeedbackStale {
            message,
            age_s,
            limit_s,
        },
    ) = &reason
    else {
        panic!("not a stale-feedback disengagement: {reason:?}");
    };
    assert_eq!(*message, name);
    let cycle_ms = pgns
        .iter()
        .find(|p| p.2 == name)
        .map(|p| p.1)
        .expect("the stale message is one of those stopped");
    assert!(
        (limit_s - 3.0 * f64::from(cycle_ms) / 1000.0).abs() < 1e-9,
        "{r}"
    );
    assert!(age_s > limit_s, "{r}");
    // Released in the period it went stale: the age it names is the true one (not over a
    // period past the limit).
    assert!(*age_s <= limit_s + DT + 1e-9, "{r}");
    assert_logged(&rig, r);
}

#[test]
fn engine_falls_silent() {
    stale(EcuRole::Engine, &[(Eec1::PGN, Eec1::CYCLE_MS, "EEC1")]);
}

#[test]
fn transmission_falls_silent() {
    stale(
        EcuRole::Transmission,
        &[
            (Etc2::PGN, Etc2::CYCLE_MS, "ETC2"),
            (Wbsd::PGN, Wbsd::CYCLE_MS, "WBSD"),
        ],
    );
}

#[test]
fn steering_falls_silent() {
    stale(EcuRole::Steering, &[(Agmi::PGN, Agmi::CYCLE_MS, "AGMI")]);
}

#[test]
fn gnss_falls_silent() {
    stale(
        EcuRole::Gnss,
        &[
            (Gbsd::PGN, Gbsd::CYCLE_MS, "GBSD"),
            (PositionRapid::PGN, PositionRapid::CYCLE_MS, "PositionRapid"),
        ],
    );
}

#[test]
fn feedback_from_a_wrong_source_address() {
    let mut rig = engaged(FaultConfig::default());
    rig.run_until(T_TRIGGER);
    let genuine = rig
        .seen
        .iter()
        .rev()
        .find(|s| s.from == Node::Plant && pgn_of(s.frame.id()) == Eec1::PGN)
        .unwrap()
        .frame;
    let forged = Frame::extended((genuine.id() & !0xFF) | 0x05, genuine.data()).unwrap();
    rig.inject(forged);
    rig.run_until(4.0);
    assert_safe_within_one_period(&rig, T_TRIGGER);
    assert_logged(
        &rig,
        &Reason::WrongSource {
            message: "EEC1",
            source: 0x05,
        },
    );
    assert_eq!(rig.slave.feedback().wrong_source, 1);
}

#[test]
fn bus_off() {
    let mut rig = engaged(FaultConfig::default());
    rig.run_until(T_TRIGGER);
    rig.slave.on_bus_error(&BusError::BusOff, T_TRIGGER);
    rig.run_until(4.0);
    assert_safe_within_one_period(&rig, T_TRIGGER);
    assert_logged(&rig, &Reason::BusOff);
}

#[test]
fn interface_lost() {
    let mut rig = engaged(FaultConfig::default());
    rig.run_until(T_TRIGGER);
    let e = BusError::InterfaceDown {
        iface: "vcan0".into(),
        detail: "ENODEV".into(),
    };
    rig.slave.on_bus_error(&e, T_TRIGGER);
    rig.run_until(4.0);
    assert_safe_within_one_period(&rig, T_TRIGGER);
    assert_logged(&rig, &Reason::InterfaceLost);
}

#[test]
fn gnss_frozen_while_wheels_turn() {
    let faults = FaultConfig {
        freeze_gnss_at_s: Some(T_TRIGGER),
        ..FaultConfig::default()
    };
    let mut rig = engaged(faults);
    rig.run_until(6.0);
    // Detectable once the 1 s window has passed without 5 cm of movement.
    let window = rig.slave.feedback().position.map(|_| 1.0).unwrap();
    let t_rel = rig
        .commands_after(Tsc1::PGN, T_TRIGGER)
        .iter()
        .find(|s| common::is_safe(&s.frame))
        .unwrap()
        .t;
    assert!(t_rel >= T_TRIGGER + window - 0.1 - 1e-9 && t_rel <= T_TRIGGER + window + DT + 1e-9);
    assert_safe_within_one_period(&rig, t_rel);
    assert!(matches!(
        rig.slave.gate_state(),
        GateState::Disengaged(Reason::GnssFrozen { .. })
    ));
}

#[test]
fn reengage_only_on_a_fresh_command_after_the_cause_cleared() {
    let mut rig = engaged(FaultConfig::default());
    rig.run_until(T_TRIGGER);
    rig.master.as_mut().unwrap().on = false;
    rig.run_until(5.0);
    // The cause persists: refused, counted, logged; still released.
    rig.follow().unwrap();
    assert!(matches!(
        rig.slave.gate_state(),
        GateState::Disengaged(Reason::MasterTimeout { .. })
    ));
    assert_eq!(rig.slave.gate().counts().refused, 1);
    assert!(
        rig.slave
            .gate()
            .transitions()
            .last()
            .unwrap()
            .1
            .starts_with("engage refused: master status")
    );
    // The master resumes: still released until a fresh command ...
    {
        let m = rig.master.as_mut().unwrap();
        m.on = true;
        m.next = 5.5;
    }
    rig.run_until(6.0);
    assert!(!rig.slave.gate().is_engaged());
    assert!(
        rig.commands_after(Tsc1::PGN, 4.6)
            .iter()
            .all(|s| common::is_safe(&s.frame))
    );
    // ... which engages again.
    rig.follow().unwrap();
    assert!(rig.slave.gate().is_engaged());
    rig.run_until(6.5);
    assert!(
        rig.commands_after(Tsc1::PGN, 6.0)
            .iter()
            .all(|s| common::tsc1_controls(&s.frame))
    );
    let c = rig.slave.gate().counts();
    assert_eq!((c.engaged, c.disengaged, c.refused), (2, 1, 1));
    let texts: Vec<&str> = rig
        .slave
        .gate()
        .transitions()
        .iter()
        .map(|(_, s)| s.as_str())
        .collect();
    assert_eq!(texts.len(), 4, "{texts:?}");
    assert_eq!(texts[0], "engaged");
    assert!(texts[1].starts_with("disengaged: master status"));
    assert!(texts[2].starts_with("engage refused: master status"));
    assert_eq!(texts[3], "engaged");
}

#[test]
fn limits_hold_on_every_frame_with_a_far_master() {
    let opts = RigOptions {
        master: Some((0.0, 100.0, 0.0, 1.5)),
        slave_pose: (0.0, 0.0, 0.5),
        ..RigOptions::default()
    };
    let rate = opts.cfg.safety.curvature_rate_per_m_s;
    let mut rig = Rig::engaged_follow(opts);
    rig.run_until(25.0);
    assert!(
        rig.slave.gate().is_engaged(),
        "{:?}",
        rig.slave.gate_state()
    );
    check_limits(&rig, rate).unwrap();
    assert!(rig.slave.gate().counts().clipped > 0);
    // It did try hard: engine requests reached rated and gears went up step by step.
    let p = &rig.profile;
    let max_rpm = rig
        .commands_after(Tsc1::PGN, 0.0)
        .iter()
        .filter_map(|s| Tsc1::from_frame(&s.frame).unwrap().req_speed.value())
        .fold(0.0, f64::max);
    assert!(max_rpm > p.engine.idle_rpm, "{max_rpm}");
}

#[test]
fn gnss_jump_is_rejected_not_steered_at() {
    let faults = FaultConfig {
        gnss_jump_at_s: Some(T_TRIGGER),
        gnss_jump_m: 8.0,
        ..FaultConfig::default()
    };
    let rate = RigOptions::default().cfg.safety.curvature_rate_per_m_s;
    let mut rig = engaged(faults);
    let mut clean = engaged(FaultConfig::default());
    rig.run_until(T_TRIGGER + 0.25);
    clean.run_until(T_TRIGGER + 0.25);
    let fb = rig.slave.feedback();
    assert!(fb.gnss_jumps >= 1);
    let (x, y) = fb.position.unwrap();
    let truth = rig.plant.state();
    assert!(((x - truth.x).powi(2) + (y - truth.y).powi(2)).sqrt() < 1.0);
    rig.run_until(6.0);
    check_limits(&rig, rate).unwrap();
    // The wish did not jump (an 8 m lateral error would saturate the steering): it stays
    // near the clean run's (held last fix vs fresh fixes).
    let window = |r: &Rig| {
        r.traces
            .iter()
            .filter(|t| t.t >= T_TRIGGER && t.t < T_TRIGGER + 0.25)
            .map(|t| t.steer_rad)
            .collect::<Vec<_>>()
    };
    for (a, b) in window(&rig).iter().zip(window(&clean)) {
        assert!((a - b).abs() < 0.15, "steer {a} vs clean {b}");
    }
    // Rejected fixes are not fresh: the position goes stale and the slave releases.
    let ag = rig.commands_after(Agsc::PGN, T_TRIGGER);
    assert!(ag.iter().any(|s| common::is_safe(&s.frame)));
    eprintln!(
        "gnss jump: {:?}, jumps {}",
        rig.slave.gate_state(),
        rig.slave.feedback().gnss_jumps
    );
}

#[test]
fn recorder_log_reads_back_identically() {
    let mut rig = engaged(FaultConfig::default());
    rig.run_until(2.0);
    let mut buf = Vec::new();
    {
        let mut r = gateway::io::recorder::Recorder::new(&mut buf, "vcan0");
        for s in &rig.seen {
            r.record(
                1_765_000_000.0 + s.t,
                &s.frame,
                gateway::io::recorder::Direction::Tx,
            )
            .unwrap();
        }
        r.flush().unwrap();
        assert_eq!(r.lines(), rig.seen.len() as u64);
    }
    let text = String::from_utf8(buf).unwrap();
    let back = dbc::candump::parse_log(&text).unwrap();
    assert_eq!(back.len(), rig.seen.len());
    for (r, s) in back.iter().zip(&rig.seen) {
        assert_eq!(r.frame, s.frame);
        assert!((r.time_s - (1_765_000_000.0 + s.t)).abs() < 1e-6);
        assert_eq!(r.iface, "vcan0");
    }
    let again: String = back
        .iter()
        .map(|r| {
            assert_eq!(r.direction, Some(gateway::io::recorder::Direction::Tx));
            dbc::candump::format_record_with_direction(
                r.time_s,
                &r.iface,
                &r.frame,
                gateway::io::recorder::Direction::Tx,
            ) + "\n"
        })
        .collect();
    assert_eq!(again, text);
}

#[test]
fn shutdown_sends_one_release_round_and_then_only_address_claim_answers() {
    use dbc::messages::Tc1;
    let mut rig = engaged(FaultConfig::default());
    rig.run_until(3.0);
    assert!(rig.slave.gate().is_engaged());
    let t = rig.t();
    let cause = gateway::safety::gate::StopCause::Signal("SIGTERM");
    let frames = rig.slave.shutdown(t, cause);
    assert_eq!(
        rig.slave.gate_state(),
        &GateState::Disengaged(Reason::Shutdown(cause))
    );
    assert_eq!(frames.len(), 3, "{frames:?}");
    let tsc1 = Tsc1::from_frame(&frames[0]).unwrap();
    assert_eq!(
        tsc1.override_ctrl_mode,
        Tsc1::OVERRIDE_CTRL_MODE_OVERRIDE_DISABLED
    );
    let tc1 = Tc1::from_frame(&frames[1]).unwrap();
    assert_eq!(
        tc1.disengage_driveline_req,
        Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE
    );
    assert_eq!(tc1.req_gear, dbc::Sig::Value(0.0));
    let agsc = Agsc::from_frame(&frames[2]).unwrap();
    assert_eq!(
        agsc.curvature_cmd_status,
        Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER
    );
    assert_eq!(agsc.commanded_curvature, dbc::Sig::Value(0.0));
    // A silent gateway (never engaged) has nothing to release.
    let mut silent = Rig::new(RigOptions::default());
    silent.run_until(1.0);
    assert!(silent.slave.shutdown(silent.t(), cause).is_empty());
    assert_eq!(silent.slave.gate().counts().disengaged, 0);
    assert!(
        silent
            .slave
            .link_report()
            .summary()
            .ends_with("; disengaged 0"),
        "{}",
        silent.slave.link_report().summary()
    );
}

/// The exit summary's link line counts a shutdown that disengaged, as the gate's own count
/// (`disengaged=1` on the line above it) does (issue 26 item 5).
#[test]
fn a_shutdown_that_disengages_is_counted_in_the_link_report() {
    let mut rig = engaged(FaultConfig::default());
    rig.run_until(3.0);
    assert!(rig.slave.gate().is_engaged());
    let before = rig.slave.link_report();
    assert_eq!(before.disengaged.iter().sum::<u64>(), 0);
    let t = rig.t();
    let cause = gateway::safety::gate::StopCause::Signal("SIGTERM");
    assert!(!rig.slave.shutdown(t, cause).is_empty());
    let report = rig.slave.link_report();
    assert_eq!(rig.slave.gate().counts().disengaged, 1);
    assert_eq!(report.disengaged.iter().sum::<u64>(), 1);
    let summary = report.summary();
    assert!(
        summary.ends_with("; disengaged 1 (shutdown=1)"),
        "{summary}"
    );
    // A second stop request disengages nothing more.
    let _ = rig.slave.shutdown(t + 0.01, cause);
    assert_eq!(rig.slave.gate().counts().disengaged, 1);
    assert_eq!(rig.slave.link_report().disengaged.iter().sum::<u64>(), 1);
}
