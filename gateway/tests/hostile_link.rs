//! Hostile master link through the `Slave`: forged, truncated, wrongly keyed, replayed and
//! malformed datagrams are dropped, counted by reason, logged at a bounded rate, and change
//! nothing; every Table 1 message round-trips; a silent master still times out; the binary
//! refuses to start without a key.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{Rig, RigOptions, envelope, other_key, test_key, test_key_bytes};
use gateway::link::{LinkError, LinkMessage, Signer, Verifier};
use gateway::safety::gate::GateState;
use gateway::slave::{LOG_BURST, LOG_PER_S};

#[test]
fn every_table1_message_round_trips() {
    let mut rig = Rig::new(RigOptions::default());
    rig.run_until(1.0);
    let mut master_side = Verifier::new(test_key());
    let mut ask = |rig: &mut Rig, m: LinkMessage| {
        let r = rig.command(m).unwrap();
        master_side.verify(r.as_bytes()).unwrap()
    };
    let (lat, lon) = rig.slave.plane().to_wgs84(0.0, 30.0);
    let v = ask(
        &mut rig,
        LinkMessage::GotoCommand {
            t: 1.0,
            lat_deg: lat,
            lon_deg: lon,
            heading_deg: 0.0,
        },
    );
    assert_eq!(v.sender, "slave1");
    assert!(matches!(v.message, LinkMessage::GotoStatus { t, .. } if t == 1.0));
    assert_eq!(rig.slave.mode().name(), "goto");
    let v = ask(
        &mut rig,
        LinkMessage::FollowCommand {
            t: 1.0,
            distance_m: 2.0,
            offset_angle_deg: 45.0,
        },
    );
    assert_eq!(
        v.message,
        LinkMessage::FollowStatus {
            t: 1.0,
            distance_m: 2.0,
            offset_angle_deg: 45.0
        }
    );
    assert_eq!(rig.slave.mode().name(), "follow");
    let v = ask(&mut rig, LinkMessage::SituationRequest { t: 1.0 });
    let LinkMessage::Situation {
        lat_deg, lon_deg, ..
    } = v.message
    else {
        panic!()
    };
    let (x, y) = rig.slave.plane().from_wgs84(lat_deg, lon_deg);
    let truth = rig.plant.state();
    assert!((x - truth.x).abs() < 0.5 && (y - truth.y).abs() < 0.5);
    let v = ask(&mut rig, LinkMessage::StopCommand { t: 1.0 });
    assert_eq!(v.message, LinkMessage::StopStatus { t: 1.0 });
    assert_eq!(rig.slave.mode().name(), "idle");
    // M is accepted without a reply.
    let before = rig.slave.link_counts().accepted;
    let m = rig.master_state(1.0);
    assert_eq!(rig.command(m), None);
    assert_eq!(rig.slave.link_counts().accepted, before + 1);
    // Status messages sent to a slave are accepted and ignored.
    assert_eq!(rig.command(LinkMessage::StopStatus { t: 1.0 }), None);
}

/// Which error a malformed payload must produce.
type ErrorCheck = fn(&LinkError) -> bool;

fn snapshot(rig: &Rig) -> (GateState, &'static str, u64, u64) {
    let g = rig.slave.gate();
    (
        rig.slave.gate_state().clone(),
        rig.slave.mode().name(),
        g.counts().engaged,
        g.counts().disengaged,
    )
}

#[test]
fn malformed_messages_each_get_their_own_error_and_change_nothing() {
    let key = test_key_bytes();
    let cases: Vec<(&str, ErrorCheck)> = vec![
        ("XX,1.000", |e| matches!(e, LinkError::UnknownHeader(_))),
        ("CS,1.000,2.000", |e| {
            matches!(e, LinkError::WrongFieldCount { .. })
        }),
        ("CS,1.0.0", |e| matches!(e, LinkError::BadNumber { .. })),
        ("CS,+1.000", |e| matches!(e, LinkError::BadNumber { .. })),
        ("CS,1e3", |e| matches!(e, LinkError::BadNumber { .. })),
        ("CS,nan", |e| matches!(e, LinkError::BadNumber { .. })),
        ("CS,", |e| matches!(e, LinkError::BadNumber { .. })),
        ("CF,1.000,2.000,", |e| {
            matches!(
                e,
                LinkError::WrongFieldCount { .. } | LinkError::BadNumber { .. }
            )
        }),
        ("CF,1.000,0.000,0.00", |e| {
            matches!(
                e,
                LinkError::OutOfRange {
                    field: "distance",
                    ..
                }
            )
        }),
        ("CG,1.000,91.0,141.0,0.00", |e| {
            matches!(
                e,
                LinkError::OutOfRange {
                    field: "latitude",
                    ..
                }
            )
        }),
        ("CG,1.000,43.0,141.0,360.00", |e| {
            matches!(
                e,
                LinkError::OutOfRange {
                    field: "heading",
                    ..
                }
            )
        }),
        ("M,1.000,43.0,141.0,0.00,11.000", |e| {
            matches!(e, LinkError::OutOfRange { field: "speed", .. })
        }),
    ];
    let mut rig = Rig::engaged_follow(RigOptions::default());
    rig.run_until(1.5);
    let before = snapshot(&rig);
    for (i, (payload, want)) in cases.iter().enumerate() {
        let d = envelope(&key, "master1", 10_000 + i as u64, payload);
        let e = Verifier::new(test_key()).verify(d.as_bytes()).unwrap_err();
        assert!(want(&e), "{payload}: {e:?}");
        let c0 = rig.slave.link_counts();
        assert_eq!(rig.datagram(d.as_bytes()), None, "{payload}");
        let c1 = rig.slave.link_counts();
        assert_eq!(c1.malformed, c0.malformed + 1, "{payload}");
        assert_eq!(c1.rejected(), c0.rejected() + 1);
        assert_eq!(snapshot(&rig), before, "{payload}");
    }
    rig.run_until(2.0);
    assert!(rig.slave.gate().is_engaged());
}

#[test]
fn forged_truncated_wrongly_keyed_replayed_are_dropped_and_change_nothing() {
    let mut rig = Rig::engaged_follow(RigOptions::default());
    rig.run_until(1.5);
    let before = snapshot(&rig);
    let genuine_cs = rig.sign(LinkMessage::StopCommand { t: 1.5 });
    let genuine_m = rig.sign(rig.master_state(1.5));
    rig.datagram(genuine_m.as_bytes()); // accepted: seq advances past both
    let c0 = rig.slave.link_counts();
    // Forged CS: tag of another message, flipped tag digit, wrong key, truncated, replayed.
    let mut flipped = genuine_cs.clone().into_bytes();
    let last = flipped.len() - 1;
    flipped[last] = if flipped[last] == b'0' { b'1' } else { b'0' };
    let mut wrong = Signer::new("master1", other_key(), 99).unwrap();
    let wrong_key = wrong.sign(&LinkMessage::StopCommand { t: 1.5 }).unwrap();
    let forged_payload = genuine_m.replacen(genuine_m.split(' ').nth(3).unwrap(), "CS,1.500", 1);
    let truncated = &genuine_cs.as_bytes()[..genuine_cs.len() - 10];
    let attacks: Vec<(&[u8], &str)> = vec![
        (&flipped, "bad_tag"),
        (wrong_key.as_bytes(), "bad_tag"),
        (forged_payload.as_bytes(), "bad_tag"),
        (truncated, "bad_tag"),
        (genuine_cs.as_bytes(), "replayed"), // seq below the accepted M's
        (genuine_m.as_bytes(), "replayed"),
        (b"CS,1.500", "bad_envelope"),
        (b"AUTH1 master1 5 CS,1.500", "bad_envelope"),
        (&[0xFF, 0xFE, 0x00], "not_utf8"),
        (&[b'A'; 300], "too_long"),
    ];
    for (bytes, _) in &attacks {
        assert_eq!(rig.datagram(bytes), None);
        assert_eq!(snapshot(&rig), before);
    }
    let c = rig.slave.link_counts();
    assert_eq!(c.bad_tag - c0.bad_tag, 4);
    assert_eq!(c.replayed - c0.replayed, 2);
    assert_eq!(c.bad_envelope - c0.bad_envelope, 2);
    assert_eq!(c.not_utf8 - c0.not_utf8, 1);
    assert_eq!(c.too_long - c0.too_long, 1);
    assert_eq!(c.accepted, c0.accepted);
    assert_eq!(rig.slave.counts().datagrams_rejected, attacks.len() as u64);
    // The engaged slave stays engaged and keeps commanding.
    rig.run_until(2.5);
    assert!(rig.slave.gate().is_engaged());
    assert!(
        rig.commands_after(dbc::messages::Tsc1::PGN, 1.5)
            .iter()
            .all(|s| common::tsc1_controls(&s.frame))
    );
}

#[test]
fn a_flood_is_logged_at_a_bounded_rate() {
    let mut rig = Rig::engaged_follow(RigOptions::default());
    let w0 = rig.slave.counts().logs_written;
    // 10 000 forged datagrams over 10 s.
    for k in 0..1000 {
        for _ in 0..10 {
            rig.datagram(b"AUTH1 master1 1 CS,1.000 00");
        }
        if k % 100 == 0 {
            rig.run_step();
        }
    }
    rig.run_until(11.0);
    let c = rig.slave.counts();
    let written = c.logs_written - w0;
    let elapsed = rig.t() - 1.0;
    assert!(
        written as f64 <= LOG_BURST + LOG_PER_S * elapsed + 1.0,
        "{written} lines"
    );
    assert!(c.logs_suppressed >= 10_000 - written);
    assert_eq!(rig.slave.link_counts().bad_tag, 10_000);
}

#[test]
fn a_silent_master_still_times_out() {
    let mut rig = Rig::engaged_follow(RigOptions::default());
    rig.run_until(2.0);
    rig.master.as_mut().unwrap().on = false;
    // Only forgeries arrive now; they do not keep the link alive.
    for _ in 0..200 {
        let t = rig.t();
        let forged = envelope(
            &[0x11; 32],
            "master1",
            1_000_000 + rig.step,
            &format!("M,{t:.3},43.0731000,141.3375000,0.00,1.000"),
        );
        rig.datagram(forged.as_bytes());
        rig.run_step();
    }
    let last = rig.master.as_ref().unwrap().last_sent.unwrap();
    common::assert_safe_within_one_period(
        &rig,
        last + gateway::config::LinkConfig::default().master_timeout_s(),
    );
    assert!(matches!(
        rig.slave.gate_state(),
        GateState::Disengaged(gateway::safety::gate::Reason::MasterTimeout { .. })
    ));
}

fn run_gateway(args: &[&str]) -> (Option<i32>, String) {
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_gateway"))
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            return (status.code(), err);
        }
        if start.elapsed().as_secs() > 20 {
            child.kill().unwrap();
            child.wait().unwrap();
            panic!("gateway {args:?} did not exit");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

#[test]
fn binary_refuses_to_start_without_a_key() {
    let (code, err) = run_gateway(&["--iface", "none", "--listen", "127.0.0.1:0"]);
    assert_ne!(code, Some(0));
    assert!(err.contains("no master-link key"), "{err}");
    assert!(err.contains("--insecure"), "{err}");
}

#[test]
fn binary_insecure_mode_warns() {
    let (code, err) = run_gateway(&["--insecure", "--listen", "127.0.0.1:0", "--duration", "0.3"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("UNAUTHENTICATED"), "{err}");
}

/// A CF or CG that does not engage is answered SS ("I stand"), so that the master sends it
/// again; the same command once the gateway can engage is answered SF / SG (docs/link.md).
#[test]
fn a_command_that_does_not_engage_is_answered_ss_and_its_resend_engages() {
    let mut rig = Rig::new(RigOptions::default());
    let mut master_side = Verifier::new(test_key());
    let cf = |t| LinkMessage::FollowCommand {
        t,
        distance_m: 2.0,
        offset_angle_deg: 45.0,
    };
    let (lat, lon) = rig.slave.plane().to_wgs84(0.0, 30.0);
    let cg = |t| LinkMessage::GotoCommand {
        t,
        lat_deg: lat,
        lon_deg: lon,
        heading_deg: 0.0,
    };
    // At 0.05 s the J1939 address claim does not stand yet: nothing engages.
    rig.run_until(0.05);
    for m in [cf(0.05), cg(0.05)] {
        let r = rig.command(m).unwrap();
        let v = master_side.verify(r.as_bytes()).unwrap();
        assert_eq!(v.message, LinkMessage::StopStatus { t: 0.05 }, "{m:?}");
        assert_eq!(rig.slave.mode().name(), "idle");
        assert!(!rig.slave.gate().is_engaged());
    }
    rig.run_until(1.0);
    let r = rig.command(cf(1.0)).unwrap();
    let v = master_side.verify(r.as_bytes()).unwrap();
    assert_eq!(
        v.message,
        LinkMessage::FollowStatus {
            t: 1.0,
            distance_m: 2.0,
            offset_angle_deg: 45.0
        }
    );
    assert_eq!(rig.slave.mode().name(), "follow");
    let r = rig.command(cg(1.0)).unwrap();
    let v = master_side.verify(r.as_bytes()).unwrap();
    assert!(
        matches!(v.message, LinkMessage::GotoStatus { .. }),
        "{:?}",
        v.message
    );
    assert_eq!(rig.slave.mode().name(), "goto");
}
