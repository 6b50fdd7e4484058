//! The fleet's link through the `Slave` (issue 13): commands carry their recipient, every
//! slave broadcasts its state `V`, roles as for the pair (only masters command, a `V` only
//! from the fleet's slave ids and signed by the slave it names), hostile variants of each.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{Rig, RigOptions, envelope, test_key, test_key_bytes};
use gateway::config::GatewayConfig;
use gateway::link::{GateWord, LinkMessage, NodeId, Signer, VehicleMode, Verifier};

fn fleet_cfg() -> GatewayConfig {
    let mut cfg = GatewayConfig::default();
    cfg.link.fleet_slave_ids = vec!["slave1".into(), "slave2".into(), "slave3".into()];
    cfg
}

fn fleet_rig() -> Rig {
    let mut rig = Rig::new(RigOptions {
        cfg: fleet_cfg(),
        ..RigOptions::default()
    });
    rig.run_until(1.0);
    rig
}

fn id(s: &str) -> NodeId {
    NodeId::new(s).unwrap()
}

fn follow(t: f64) -> LinkMessage {
    LinkMessage::FollowCommand {
        t,
        distance_m: 2.0,
        offset_angle_deg: 45.0,
    }
}

/// A `V` of slave `who` at local (x, y), stamped `t`.
fn state_of(rig: &Rig, who: &str, t: f64, x: f64, y: f64) -> LinkMessage {
    let (lat, lon) = rig.slave.plane().to_wgs84(x, y);
    LinkMessage::SlaveState {
        id: id(who),
        t,
        lat_deg: lat,
        lon_deg: lon,
        heading_deg: 0.0,
        speed_mps: 1.0,
        mode: VehicleMode::Follow,
        gate: GateWord::Engaged,
        way: None,
    }
}

fn master_to(rig: &mut Rig, to: Option<&str>, m: LinkMessage) -> Option<String> {
    let d = rig
        .master
        .as_mut()
        .unwrap()
        .signer
        .sign_to(to.map(id), &m)
        .unwrap();
    rig.datagram(d.as_bytes())
}

#[test]
fn with_one_slave_the_pairs_and_addressed_commands_both_work() {
    let mut rig = Rig::new(RigOptions::default());
    rig.run_until(1.0);
    let t = rig.t();
    // Addressed to us: obeyed, even in a pair.
    let reply = master_to(&mut rig, Some("slave1"), follow(t)).unwrap();
    assert!(reply.contains(" SF,"), "{reply}");
    assert!(rig.slave.gate().is_engaged());
    let t = rig.t();
    // The pair's unaddressed CS, unchanged.
    assert!(rig.command(LinkMessage::StopCommand { t }).is_some());
    assert!(!rig.slave.gate().is_engaged());
    assert_eq!(rig.slave.link_report().role_refused, 0);
}

#[test]
fn in_a_fleet_only_commands_addressed_to_us_are_obeyed() {
    let mut rig = fleet_rig();
    let t = rig.t();
    // Unaddressed: could be meant for any slave; refused, counted, no reply.
    assert_eq!(master_to(&mut rig, None, follow(t)), None);
    assert!(!rig.slave.gate().is_engaged());
    assert_eq!(rig.slave.link_report().role_refused, 1);
    // For slave2: not ours, ignored, no reply; the master is alive all the same.
    assert_eq!(master_to(&mut rig, Some("slave2"), follow(t)), None);
    assert!(!rig.slave.gate().is_engaged());
    let r = rig.slave.link_report();
    assert_eq!((r.not_for_us, r.role_refused), (1, 1));
    assert_eq!(rig.slave.last_master_rx(), Some(t));
    // For a slave the fleet does not know: not ours either.
    assert_eq!(master_to(&mut rig, Some("slave9"), follow(t)), None);
    assert_eq!(rig.slave.link_report().not_for_us, 2);
    // For us: obeyed.
    let reply = master_to(&mut rig, Some("slave1"), follow(t)).unwrap();
    assert!(reply.contains(" SF,"), "{reply}");
    assert!(rig.slave.gate().is_engaged());
    // A CS for slave3 does not stop us; an unaddressed CS is refused too.
    rig.run_until(1.5);
    let t = rig.t();
    assert_eq!(
        master_to(&mut rig, Some("slave3"), LinkMessage::StopCommand { t }),
        None
    );
    assert_eq!(
        master_to(&mut rig, None, LinkMessage::StopCommand { t }),
        None
    );
    assert!(rig.slave.gate().is_engaged());
    assert!(master_to(&mut rig, Some("slave1"), LinkMessage::StopCommand { t }).is_some());
    assert!(!rig.slave.gate().is_engaged());
    // The master's M is a broadcast: it kept the predictor fed throughout.
    assert!(rig.slave.neighbours().has_master_status());
}

#[test]
fn the_fleets_states_are_taken_and_every_forgery_is_refused() {
    let mut rig = fleet_rig();
    let k = test_key();
    let mut slave2 = Signer::new("slave2", k.clone(), 1).unwrap();
    let mut slave9 = Signer::new("slave9", k.clone(), 1).unwrap();
    let mut as_me = Signer::new("slave1", k.clone(), 1).unwrap();
    let t = rig.t();
    // slave2's own state: taken.
    let d = slave2
        .sign(&state_of(&rig, "slave2", t, 10.0, 0.0))
        .unwrap();
    assert_eq!(rig.datagram(d.as_bytes()), None);
    let n = rig.slave.neighbours().slaves();
    assert_eq!(n.len(), 1);
    assert_eq!(n[0].id, id("slave2"));
    assert_eq!(n[0].mode, VehicleMode::Follow);
    let p = n[0].last_state().unwrap().pose;
    assert!((p.x - 10.0).abs() < 0.01 && p.y.abs() < 0.01, "{p:?}");
    // The same datagram again: replayed.
    assert_eq!(rig.datagram(d.as_bytes()), None);
    assert_eq!(rig.slave.link_counts().replayed, 1);
    // slave2 speaking for slave3: refused.
    let d = slave2.sign(&state_of(&rig, "slave3", t, 0.0, 0.0)).unwrap();
    rig.datagram(d.as_bytes());
    // The master speaking for slave2: refused.
    let d = rig.sign(state_of(&rig, "slave2", t, 0.0, 0.0));
    rig.datagram(d.as_bytes());
    // A slave commanding: refused (only masters command), also when addressed to us.
    let d = slave2.sign(&follow(t)).unwrap();
    assert_eq!(rig.datagram(d.as_bytes()), None);
    let d = slave2.sign_to(Some(id("slave1")), &follow(t)).unwrap();
    assert_eq!(rig.datagram(d.as_bytes()), None);
    // A slave sending M: refused.
    let m = rig.master_state(t);
    let d = slave2.sign(&m).unwrap();
    rig.datagram(d.as_bytes());
    assert!(!rig.slave.gate().is_engaged());
    assert_eq!(rig.slave.link_report().role_refused, 5);
    // An id outside the fleet: unknown to the verifier.
    let d = slave9.sign(&state_of(&rig, "slave9", t, 0.0, 0.0)).unwrap();
    rig.datagram(d.as_bytes());
    assert_eq!(rig.slave.link_counts().unknown_sender, 1);
    // Our own state sent back to us: a reflection.
    let d = as_me.sign(&state_of(&rig, "slave1", t, 0.0, 0.0)).unwrap();
    rig.datagram(d.as_bytes());
    assert_eq!(rig.slave.link_counts().reflected, 1);
    // Authentic envelopes around malformed states: malformed, nothing applied.
    for (i, payload) in [
        "V,slave2,1.000,43.0,141.0,0.00,1.000,follow,bogus",
        "V,slave2,1.000,43.0,141.0,0.00,1.000,follow",
        "V,slave2,1.000,43.0,141.0,0.00,nan,follow,engaged",
        "@slave1,V,slave2,1.000,43.0,141.0,0.00,1.000,follow,engaged",
        "V,slave2,1.000,43.0,141.0,0.00,11.000,follow,engaged",
    ]
    .into_iter()
    .enumerate()
    {
        let d = envelope(&test_key_bytes(), "slave2", 100 + i as u64, payload);
        assert_eq!(rig.datagram(d.as_bytes()), None, "{payload}");
    }
    assert_eq!(rig.slave.link_counts().malformed, 5);
    // A state stamped far ahead of our clock: refused by the stamp check.
    let d = slave2
        .sign(&state_of(&rig, "slave2", t + 60.0, 0.0, 0.0))
        .unwrap();
    rig.datagram(d.as_bytes());
    assert_eq!(rig.slave.link_report().stamp_ahead, 1);
    // Still exactly the one good state of slave2, where it said it was.
    let n = rig.slave.neighbours().slaves();
    assert_eq!(n.len(), 1);
    assert!((n[0].last_state().unwrap().pose.x - 10.0).abs() < 0.01);
    assert_eq!(rig.slave.link_report().neighbour_states, 1);
}

#[test]
fn another_slaves_states_never_keep_the_master_alive() {
    let mut rig = fleet_rig();
    let t = rig.t();
    master_to(&mut rig, Some("slave1"), follow(t)).unwrap();
    assert!(rig.slave.gate().is_engaged());
    rig.master.as_mut().unwrap().on = false;
    let mut slave2 = Signer::new("slave2", test_key(), 1).unwrap();
    let silent_from = rig.t();
    while rig.t() < silent_from + 2.0 {
        let t = rig.t();
        let d = slave2
            .sign(&state_of(&rig, "slave2", t, 20.0, 0.0))
            .unwrap();
        rig.datagram(d.as_bytes());
        rig.run_step();
    }
    assert!(!rig.slave.gate().is_engaged());
    assert!(
        format!("{:?}", rig.slave.gate_state()).contains("MasterTimeout"),
        "{:?}",
        rig.slave.gate_state()
    );
    assert!(rig.slave.link_report().neighbour_states >= 150);
}

#[test]
fn our_state_goes_out_at_2_hz_signed_as_our_id() {
    let mut rig = fleet_rig();
    let t = rig.t();
    master_to(&mut rig, Some("slave1"), follow(t)).unwrap();
    let mut v = Verifier::with_allowed_senders(test_key(), &["slave1"]).unwrap();
    let mut got = Vec::new();
    let t0 = rig.t();
    while rig.t() < t0 + 3.0 - 1e-9 {
        let t = rig.t();
        if let Some(d) = rig.slave.state_broadcast(t) {
            got.push((t, v.verify(d.as_bytes()).unwrap().message));
        }
        rig.run_step();
    }
    assert_eq!(
        got.len(),
        6,
        "{:?}",
        got.iter().map(|g| g.0).collect::<Vec<_>>()
    );
    for w in got.windows(2) {
        assert!((w[1].0 - w[0].0 - 0.5).abs() < 1e-6);
    }
    for (t, m) in &got {
        let LinkMessage::SlaveState {
            id: who,
            t: stamp,
            mode,
            gate,
            ..
        } = *m
        else {
            panic!("{m:?}");
        };
        assert_eq!(who, id("slave1"));
        assert!((stamp - t).abs() < 1e-3);
        assert_eq!((mode, gate), (VehicleMode::Follow, GateWord::Engaged));
    }
}

#[test]
fn on_the_insecure_link_a_state_is_taken_by_its_id_only() {
    let mut rig = Rig::new(RigOptions {
        cfg: fleet_cfg(),
        key: None,
        ..RigOptions::default()
    });
    rig.master = None;
    rig.run_until(1.0);
    let t = rig.t();
    let good = state_of(&rig, "slave3", t, 5.0, 5.0).format().unwrap();
    rig.datagram(good.as_bytes());
    let outsider = state_of(&rig, "slave7", t, 5.0, 5.0).format().unwrap();
    rig.datagram(outsider.as_bytes());
    let n = rig.slave.neighbours().slaves();
    assert_eq!(n.len(), 1);
    assert_eq!(n[0].id, id("slave3"));
    assert_eq!(rig.slave.link_report().role_refused, 1);
}

#[test]
fn a_fleet_configuration_is_checked() {
    let profile = dbc::profile::TractorProfile::default_profile().unwrap();
    let build = |cfg: GatewayConfig, signer: &str| {
        gateway::slave::Slave::new(
            cfg,
            profile.clone(),
            Verifier::new(test_key()),
            Some(Signer::new(signer, test_key(), 1).unwrap()),
            0.0,
        )
    };
    let mut cfg = fleet_cfg();
    cfg.link.slave_id = "slave2".into();
    assert!(build(cfg.clone(), "slave2").is_ok());
    let e = build(cfg, "slave1").unwrap_err().to_string();
    assert!(e.contains("link.slave_id"), "{e}");
    let mut cfg = fleet_cfg();
    cfg.link.fleet_slave_ids.push("master1".into());
    let e = build(cfg, "slave1").unwrap_err().to_string();
    assert!(e.contains("master1"), "{e}");
    let mut cfg = fleet_cfg();
    cfg.link.fleet_slave_ids.push("slave2".into());
    let e = build(cfg, "slave1").unwrap_err().to_string();
    assert!(e.contains("twice"), "{e}");
    let mut cfg = fleet_cfg();
    cfg.link.fleet_slave_ids.push("bad id".into());
    assert!(build(cfg, "slave1").is_err());
    let mut cfg = fleet_cfg();
    cfg.link.fleet_slave_ids = (0..65).map(|i| format!("s{i}")).collect();
    assert!(build(cfg, "slave1").is_err());
}

/// A supervisor (issue 14): its CS stops us and is answered, addressed to us or to all; a CS
/// for another slave does not; nothing a supervisor sends keeps the master alive, and any other
/// message from it is refused by the verifier (`wrong_role`).
#[test]
fn a_supervisors_stop_stops_us_but_never_keeps_the_master_alive() {
    let mut cfg = fleet_cfg();
    cfg.link.supervisor_ids = vec!["super1".into()];
    let mut rig = Rig::new(RigOptions {
        cfg,
        ..RigOptions::default()
    });
    rig.run_until(1.0);
    let mut sup = Signer::new("super1", test_key(), 1).unwrap();
    let t = rig.t();
    assert!(master_to(&mut rig, Some("slave1"), follow(t)).is_some());
    assert!(rig.slave.gate().is_engaged());
    // The supervisor cannot command.
    let d = sup.sign_to(Some(id("slave1")), &follow(t)).unwrap();
    assert_eq!(rig.datagram(d.as_bytes()), None);
    assert_eq!(rig.slave.link_report().verifier.wrong_role, 1);
    // A stop for slave2 is not ours.
    rig.run_until(1.2);
    let t = rig.t();
    let d = sup
        .sign_to(Some(id("slave2")), &LinkMessage::StopCommand { t })
        .unwrap();
    let master_rx = rig.slave.last_master_rx();
    assert_eq!(rig.datagram(d.as_bytes()), None);
    assert!(rig.slave.gate().is_engaged());
    assert_eq!(rig.slave.last_master_rx(), master_rx);
    // A stop for us: released and answered with a signed SS.
    let d = sup
        .sign_to(Some(id("slave1")), &LinkMessage::StopCommand { t })
        .unwrap();
    let reply = rig.datagram(d.as_bytes()).unwrap();
    assert!(reply.contains(" SS,"), "{reply}");
    assert!(!rig.slave.gate().is_engaged());
    assert_eq!(rig.slave.link_report().supervisor_stops, 1);
    assert_eq!(rig.slave.last_master_rx(), master_rx);
    // A stop to all (unaddressed) is taken as well.
    let t = rig.t();
    let d = sup.sign_to(None, &LinkMessage::StopCommand { t }).unwrap();
    assert!(rig.datagram(d.as_bytes()).is_some());
    assert_eq!(rig.slave.link_report().supervisor_stops, 2);
}
