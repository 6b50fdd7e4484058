//! The master link on a real WLAN and a hostile one, through the `Slave`: liveness on our own
//! receive time (a single lost status with jitter tolerated, release within 1.6 s of the last
//! received datagram, a master clock ahead cannot stretch it), stamps too far ahead or behind
//! rejected and counted, reflected replies rejected, a previous run's datagrams and replies
//! rejected after a restart in both directions, and the SS that lets the master re-engage.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{DT, Rig, RigOptions, assert_safe_within_one_period, test_key, test_key_bytes};
use gateway::config::LinkConfig;
use gateway::link::{LinkError, LinkMessage, Signer, Verifier};
use gateway::safety::gate::{GateState, Reason};

/// The paper's 2 Hz status.
fn opts_2hz() -> RigOptions {
    RigOptions {
        master_period_s: 0.5,
        ..RigOptions::default()
    }
}

fn timeout() -> f64 {
    LinkConfig::default().master_timeout_s()
}

#[test]
fn the_default_timeout_is_three_missed_2hz_updates() {
    let l = LinkConfig::default();
    assert_eq!(l.missed_updates, 3);
    assert_eq!(l.status_period_s, 0.5);
    // One lost status at 2 Hz with 0.3 s of jitter: 1.3 s between received statuses.
    assert!(timeout() > 1.3);
    // Released within 1.6 s of the last received datagram (timeout + one control period).
    assert!(timeout() + DT <= 1.6);
}

#[test]
fn a_single_lost_status_with_jitter_does_not_disengage() {
    let mut rig = Rig::engaged_follow(opts_2hz());
    rig.run_until(3.05);
    let last = rig.master.as_ref().unwrap().last_sent.unwrap();
    assert!((last - 3.0).abs() < 1e-9);
    // The status of 3.5 s is lost and the one of 4.0 s arrives 0.3 s late.
    rig.master.as_mut().unwrap().next = last + 1.3;
    rig.run_until(8.0);
    assert!(
        rig.slave.gate().is_engaged(),
        "{:?}",
        rig.slave.gate_state()
    );
    assert_eq!(rig.slave.gate().counts().disengaged, 0);
    assert_eq!(rig.slave.link_report().disengaged.iter().sum::<u64>(), 0);
}

#[test]
fn silence_releases_within_1_6_s_of_the_last_received_datagram() {
    let mut rig = Rig::engaged_follow(opts_2hz());
    rig.run_until(3.05);
    rig.master.as_mut().unwrap().on = false;
    rig.run_until(6.0);
    let last = rig.slave.last_master_rx().unwrap();
    assert!((last - 3.0).abs() < 1e-9);
    assert_safe_within_one_period(&rig, last + timeout());
    let GateState::Disengaged(Reason::MasterTimeout { age_s }) = rig.slave.gate_state().clone()
    else {
        panic!("{:?}", rig.slave.gate_state())
    };
    assert!(age_s > timeout() && age_s <= 1.6, "{age_s}");
    assert_eq!(rig.slave.link_report().disengaged[2], 1); // master_timeout
}

#[test]
fn a_master_clock_ahead_cannot_stretch_the_timeout() {
    // 0.4 s ahead: within the bound, so its statuses are used (for prediction) ...
    let mut rig = Rig::new(opts_2hz());
    rig.master.as_mut().unwrap().stamp_offset_s = 0.4;
    rig.run_until(1.0);
    rig.follow().unwrap();
    assert!(rig.slave.gate().is_engaged());
    rig.run_until(3.05);
    rig.master.as_mut().unwrap().on = false;
    rig.run_until(6.0);
    // ... but the release comes from our receive time, not from the stamp 0.4 s later.
    let last = rig.slave.last_master_rx().unwrap();
    assert!((last - 3.0).abs() < 1e-9);
    assert_safe_within_one_period(&rig, last + timeout());
    assert_eq!(rig.slave.link_report().stamp_ahead, 0);
}

#[test]
fn a_master_clock_5_s_ahead_is_rejected_and_counted() {
    let mut rig = Rig::engaged_follow(opts_2hz());
    rig.run_until(2.05);
    rig.master.as_mut().unwrap().stamp_offset_s = 5.0;
    rig.run_until(6.0);
    // Its statuses are rejected as their own reason and do not keep the link alive.
    let r = rig.slave.link_report();
    assert!(r.stamp_ahead >= 7, "{r:?}");
    assert_eq!(rig.slave.last_master_rx(), Some(2.0));
    assert_safe_within_one_period(&rig, 2.0 + timeout());
    assert!(r.summary().contains("stamp_ahead="), "{}", r.summary());
    // A command stamped 5 s ahead engages nothing.
    let t = rig.t();
    let d = rig.sign(LinkMessage::FollowCommand {
        t: t + 5.0,
        distance_m: 2.0,
        offset_angle_deg: 45.0,
    });
    assert_eq!(rig.datagram(d.as_bytes()), None);
    assert!(!rig.slave.gate().is_engaged());
}

#[test]
fn reflected_replies_and_other_slaves_are_rejected() {
    let mut rig = Rig::engaged_follow(RigOptions::default());
    let (_, reply) = rig.replies.last().unwrap().clone();
    assert!(reply.starts_with("AUTH1 slave1 "), "{reply}");
    let before = rig.slave.gate_state().clone();
    assert_eq!(rig.datagram(reply.as_bytes()), None);
    // Even a fresh "command" signed as slave1 (our id) is a reflection.
    let mut as_me = Signer::new("slave1", test_key(), 1 << 40).unwrap();
    let stop = as_me
        .sign(&LinkMessage::StopCommand { t: rig.t() })
        .unwrap();
    assert_eq!(rig.datagram(stop.as_bytes()), None);
    let mut other = Signer::new("slave2", test_key(), 1).unwrap();
    let stop = other
        .sign(&LinkMessage::StopCommand { t: rig.t() })
        .unwrap();
    assert_eq!(rig.datagram(stop.as_bytes()), None);
    assert_eq!(rig.slave.gate_state(), &before);
    let c = rig.slave.link_counts();
    assert_eq!(c.reflected, 2);
    assert_eq!(c.unknown_sender, 1);
    rig.run_until(2.0);
    assert!(rig.slave.gate().is_engaged());
    let r = rig.slave.link_report();
    assert!(r.summary().contains("reflected=2"), "{}", r.summary());
    assert_eq!(r.accepted_by.len(), 1);
    assert_eq!(r.accepted_by[0].0, "master1");
}

#[test]
fn a_configuration_naming_our_own_id_as_master_is_refused() {
    let mut cfg = gateway::config::GatewayConfig::default();
    cfg.link.master_ids = vec!["slave1".into()];
    let profile = dbc::profile::TractorProfile::default_profile().unwrap();
    let e = gateway::slave::Slave::new(
        cfg,
        profile,
        Verifier::new(test_key()),
        Some(Signer::new("slave1", test_key(), 1).unwrap()),
        0.0,
    )
    .unwrap_err();
    assert!(e.to_string().contains("slave1"), "{e}");
}

#[test]
fn after_a_restart_the_previous_runs_datagrams_and_replies_are_rejected_both_ways() {
    // Run 1: the gateway started at wall clock "1 s" (seq from µs), the master talks to it.
    let mut run1 = Rig::new(RigOptions {
        slave_first_seq: 1_000_000,
        ..RigOptions::default()
    });
    run1.run_until(1.0);
    let mut old_datagrams = Vec::new();
    for k in 0..20 {
        let t = run1.t();
        let msg = match k % 3 {
            0 => run1.master_state(t),
            1 => LinkMessage::FollowCommand {
                t,
                distance_m: 2.0,
                offset_angle_deg: 45.0,
            },
            _ => LinkMessage::SituationRequest { t },
        };
        let d = run1.sign(msg);
        run1.datagram(d.as_bytes());
        old_datagrams.push(d);
        run1.run_step();
    }
    old_datagrams.push(run1.sign(LinkMessage::StopCommand { t: run1.t() }));
    let old_replies: Vec<String> = run1.replies.iter().map(|(_, r)| r.clone()).collect();
    assert!(old_replies.len() >= 13, "{}", old_replies.len());
    // The master's side of the link saw run 1's replies.
    let mut master_side = Verifier::with_allowed_senders(test_key(), &["slave1"]).unwrap();
    for r in &old_replies {
        master_side.verify(r.as_bytes()).unwrap();
    }

    // Run 2: the gateway restarted (new verifier, no memory), its clock 10 s later.
    let mut run2 = Rig::new(RigOptions {
        slave_first_seq: 11_000_000,
        ..RigOptions::default()
    });
    run2.master.as_mut().unwrap().signer = Signer::new("master1", test_key(), 5_000_000).unwrap();
    run2.master.as_mut().unwrap().on = false;
    run2.run_until(10.0);
    assert!(!run2.slave.gate().is_engaged());
    let state = run2.slave.gate_state().clone();
    // Master -> gateway: every old datagram (commands, statuses, the stop) is rejected.
    let ok_before = run2.slave.link_report().verifier.accepted;
    for d in &old_datagrams {
        assert_eq!(run2.datagram(d.as_bytes()), None, "{d}");
    }
    let r = run2.slave.link_report();
    assert_eq!(r.stamp_stale, old_datagrams.len() as u64, "{r:?}");
    assert_eq!(run2.slave.gate_state(), &state);
    assert!(run2.replies.is_empty());
    // The live master speaks; replayed again, the old datagrams are below its sequence too.
    run2.master.as_mut().unwrap().on = true;
    run2.run_until(11.0);
    for d in &old_datagrams {
        assert_eq!(run2.datagram(d.as_bytes()), None, "{d}");
    }
    assert_eq!(
        run2.slave.link_counts().replayed,
        old_datagrams.len() as u64
    );
    assert_eq!(run2.slave.gate_state(), &state);
    // Old replies sent to the restarted gateway: reflections.
    for rep in &old_replies {
        assert_eq!(run2.datagram(rep.as_bytes()), None);
    }
    assert_eq!(run2.slave.link_counts().reflected, old_replies.len() as u64);
    assert_eq!(run2.slave.gate_state(), &state);
    // The live master still engages it.
    run2.follow().unwrap();
    assert!(run2.slave.gate().is_engaged());
    assert!(run2.slave.link_report().verifier.accepted > ok_before);
    // Gateway -> master: the new run's replies are accepted, the old ones replayed.
    for (_, rep) in &run2.replies {
        master_side.verify(rep.as_bytes()).unwrap();
    }
    for rep in &old_replies {
        assert!(matches!(
            master_side.verify(rep.as_bytes()),
            Err(LinkError::Replayed { .. })
        ));
    }
    let _ = test_key_bytes();
}

#[test]
fn after_a_link_timeout_the_slave_answers_statuses_with_ss_until_a_fresh_command() {
    let mut rig = Rig::engaged_follow(opts_2hz());
    rig.run_until(3.05);
    // While engaged, statuses get no answer.
    let n = rig.replies.len();
    rig.run_until(4.0);
    assert_eq!(rig.replies.len(), n);
    rig.master.as_mut().unwrap().on = false;
    rig.run_until(6.0);
    assert!(!rig.slave.gate().is_engaged());
    // The link returns: each status is answered with SS (the slave stands) ...
    {
        let m = rig.master.as_mut().unwrap();
        m.on = true;
        m.next = 6.0;
    }
    rig.run_until(7.05);
    let ss: Vec<&(f64, String)> = rig.replies[n..]
        .iter()
        .filter(|(_, r)| r.contains(" SS,"))
        .collect();
    assert_eq!(ss.len(), 3, "{:?}", &rig.replies[n..]);
    assert!(ss[0].1.contains(" SS,6.000 "), "{}", ss[0].1);
    // ... but nothing engages by itself.
    assert!(!rig.slave.gate().is_engaged());
    assert_eq!(rig.slave.link_report().reengaged, 0);
    // The master's fresh command re-engages, counted as a re-engagement.
    rig.follow().unwrap();
    assert!(rig.slave.gate().is_engaged());
    assert_eq!(rig.slave.link_report().reengaged, 1);
    let n = rig.replies.len();
    rig.run_until(8.05);
    assert!(rig.replies[n..].iter().all(|(_, r)| !r.contains(" SS,")));
}

#[test]
fn after_a_stop_statuses_get_no_ss_and_only_a_command_engages() {
    let mut rig = Rig::engaged_follow(opts_2hz());
    rig.run_until(2.0);
    rig.command(LinkMessage::StopCommand { t: 2.0 }).unwrap();
    let n = rig.replies.len();
    rig.run_until(5.0);
    assert_eq!(rig.replies.len(), n, "{:?}", &rig.replies[n..]);
    assert_eq!(
        rig.slave.gate_state(),
        &GateState::Disengaged(Reason::StopCommand)
    );
    assert_eq!(rig.slave.link_report().disengaged[0], 1); // stop_command
}
