#![allow(clippy::unwrap_used, clippy::panic)]

use super::*;
use gateway::link::Signer;

/// The link key's length, bytes (HMAC-SHA256).
const KEY_LEN: usize = 32;

const NOW: f64 = 1_800_000_000.0;
const MASTER: (f64, f64) = (43.07, 141.34);

fn key(seed: u8) -> Key {
    let mut b = [0u8; KEY_LEN];
    for (i, x) in b.iter_mut().enumerate() {
        *x = seed.wrapping_mul(37).wrapping_add(i as u8) | 1;
    }
    Key::from_bytes(b).unwrap()
}

fn id(s: &str) -> NodeId {
    NodeId::new(s).unwrap()
}

fn roster() -> Roster {
    Roster::new(&[id("slave1"), id("slave2")], &[]).unwrap()
}

fn intake() -> OperatorIntake {
    OperatorIntake::new(
        key(1),
        &["operator1".into()],
        &["master1".into(), "slave1".into(), "slave2".into()],
        FieldMap::default(),
    )
    .unwrap()
}

fn sign(sender: &str, k: Key, seq: u64, to: Option<&str>, m: &LinkMessage) -> Vec<u8> {
    let mut s = Signer::new(sender, k, seq).unwrap();
    s.sign_to(to.map(id), m).unwrap().as_bytes().to_vec()
}

fn follow(t: f64) -> LinkMessage {
    LinkMessage::FollowCommand {
        t,
        distance_m: 5.0,
        offset_angle_deg: 90.0,
    }
}

#[test]
fn an_operator_s_follow_for_a_roster_slave_is_taken() {
    let mut i = intake();
    let r = i
        .judge(
            &sign("operator1", key(1), 10, Some("slave2"), &follow(NOW)),
            NOW,
            &roster(),
            Some(MASTER),
        )
        .unwrap();
    assert_eq!(r.slave, id("slave2"));
    assert_eq!(r.seq, 10);
    assert_eq!(
        r.spec,
        CommandSpec::Follow {
            distance_m: 5.0,
            angle_deg: 90.0
        }
    );
    assert_eq!(i.counts().accepted, 1);
}

/// Every hostile request is refused, counted under its kind, and leaves the roster as it was
/// (`judge` takes it by shared reference: the caller applies only what is accepted).
#[test]
fn hostile_requests_change_nothing_and_are_counted() {
    let goto_far = LinkMessage::GotoCommand {
        t: NOW,
        lat_deg: 43.09,
        lon_deg: 141.34,
        heading_deg: 0.0,
    };
    // (what, datagram, the counter it lands in, text the reason must hold)
    type Case = (
        &'static str,
        Vec<u8>,
        fn(&IntakeCounts) -> u64,
        &'static str,
    );
    let cases: Vec<Case> = vec![
        (
            "wrong key",
            sign("operator1", key(2), 20, Some("slave1"), &follow(NOW)),
            |c| c.link,
            "tag",
        ),
        (
            "replayed (sequence number not above the last)",
            sign("operator1", key(1), 5, Some("slave1"), &follow(NOW)),
            |c| c.link,
            "replay",
        ),
        (
            "signed by a slave's id",
            sign("slave1", key(1), 30, Some("slave2"), &follow(NOW)),
            |c| c.link,
            "slave1",
        ),
        (
            "signed by the master's own id",
            sign("master1", key(1), 30, Some("slave2"), &follow(NOW)),
            |c| c.link,
            "master1",
        ),
        (
            "signed by the supervisor's STOP-only id",
            sign(
                "supervisor1",
                key(1),
                30,
                Some("slave1"),
                &LinkMessage::StopCommand { t: NOW },
            ),
            |c| c.link,
            "supervisor1",
        ),
        (
            "d out of the grammar's range",
            {
                // The signer refuses to format it: forge the envelope by hand with the real key.
                let payload = "@slave1,CF,1800000000.000,150.00,90.00";
                forged("operator1", 40, payload)
            },
            |c| c.link,
            "distance",
        ),
        (
            "an unknown slave",
            sign("operator1", key(1), 50, Some("slave9"), &follow(NOW)),
            |c| c.unknown_slave,
            "slave9",
        ),
        (
            "not addressed",
            sign("operator1", key(1), 51, None, &follow(NOW)),
            |c| c.not_addressed,
            "names no slave",
        ),
        (
            "a master state, not a command",
            sign(
                "operator1",
                key(1),
                52,
                None,
                &LinkMessage::MasterState {
                    t: NOW,
                    lat_deg: 43.0,
                    lon_deg: 141.0,
                    heading_deg: 0.0,
                    speed_mps: 0.0,
                },
            ),
            |c| c.not_a_command,
            "M is not",
        ),
        (
            "stamped 2 s ahead",
            sign("operator1", key(1), 53, Some("slave1"), &follow(NOW + 2.0)),
            |c| c.stamp,
            "ahead",
        ),
        (
            "stamped 6 s ago",
            sign("operator1", key(1), 54, Some("slave1"), &follow(NOW - 6.0)),
            |c| c.stamp,
            "old",
        ),
        (
            "a GOTO 2.2 km from the master, no boundary",
            sign("operator1", key(1), 55, Some("slave1"), &goto_far),
            |c| c.target,
            "2000 m",
        ),
    ];
    let mut i = intake();
    // One good request first, so that "replayed" has a last sequence number (10).
    i.judge(
        &sign("operator1", key(1), 10, Some("slave1"), &follow(NOW)),
        NOW,
        &roster(),
        Some(MASTER),
    )
    .unwrap();
    let r = roster();
    for (what, datagram, counter, reason) in cases {
        let before = i.counts();
        let got = i.judge(&datagram, NOW, &r, Some(MASTER));
        let after = i.counts();
        match got {
            Ok(req) => panic!("{what}: accepted {req:?}"),
            Err(e) => assert!(
                e.to_string().contains(reason),
                "{what}: reason {e:?} does not say {reason:?}"
            ),
        }
        assert_eq!(counter(&after), counter(&before) + 1, "{what}: not counted");
        assert_eq!(after.refused(), before.refused() + 1, "{what}");
        assert_eq!(after.accepted, 1, "{what}");
    }
    assert!(r.entries().all(|(_, spec, _)| spec.is_none()));
    // After all that, the operator's next request is still taken.
    assert!(
        i.judge(
            &sign("operator1", key(1), 100, Some("slave1"), &follow(NOW)),
            NOW,
            &r,
            Some(MASTER)
        )
        .is_ok()
    );
}

/// An envelope signed with the real key around a payload the signer would not format.
fn forged(sender: &str, seq: u64, payload: &str) -> Vec<u8> {
    use hmac::{KeyInit, Mac};
    let head = format!("AUTH1 {sender} {seq} {payload}");
    let mut mac = hmac::Hmac::<sha2::Sha256>::new_from_slice(&key_bytes(1)).unwrap();
    mac.update(head.as_bytes());
    let tag: String = mac
        .finalize()
        .into_bytes()
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    format!("{head} {tag}").into_bytes()
}

fn key_bytes(seed: u8) -> [u8; KEY_LEN] {
    let mut b = [0u8; KEY_LEN];
    for (i, x) in b.iter_mut().enumerate() {
        *x = seed.wrapping_mul(37).wrapping_add(i as u8) | 1;
    }
    b
}

#[test]
fn a_goto_is_judged_against_the_field_map() {
    let field = FieldMap::from_geojson(
        r#"{"type":"FeatureCollection","features":[
          {"type":"Feature","properties":{"kind":"boundary","name":"field"},
           "geometry":{"type":"Polygon","coordinates":[[[141.339,43.069],[141.3415,43.069],[141.3415,43.071],[141.339,43.071],[141.339,43.069]]]}},
          {"type":"Feature","properties":{"kind":"no-go","name":"trucks"},
           "geometry":{"type":"Polygon","coordinates":[[[141.3400,43.0698],[141.3405,43.0698],[141.3405,43.0702],[141.3400,43.0702],[141.3400,43.0698]]]}}]}"#,
    )
    .unwrap();
    let mut i = OperatorIntake::new(key(1), &["operator1".into()], &[], field).unwrap();
    let goto = |lat, lon| LinkMessage::GotoCommand {
        t: NOW,
        lat_deg: lat,
        lon_deg: lon,
        heading_deg: 90.0,
    };
    let r = roster();
    let cases = [
        (43.0705, 141.3410, None),
        (43.0700, 141.3402, Some("no-go zone \"trucks\"")),
        (
            43.0750,
            141.3410,
            Some("outside the field boundary \"field\""),
        ),
    ];
    for (k, (lat, lon, want)) in cases.into_iter().enumerate() {
        let d = sign(
            "operator1",
            key(1),
            10 + k as u64,
            Some("slave1"),
            &goto(lat, lon),
        );
        // The boundary is judged without the master's fix.
        match (i.judge(&d, NOW, &r, None), want) {
            (Ok(_), None) => {}
            (Err(e), Some(w)) => assert!(e.to_string().contains(w), "{e}"),
            (got, _) => panic!("{lat}, {lon}: {got:?}"),
        }
    }
    assert_eq!(i.counts().target, 2);
}

#[test]
fn the_board_says_where_each_command_stands() {
    let mut r = roster();
    r.hold_after_stop();
    r.command(&id("slave1"), CommandSpec::Stop).unwrap();
    let (mut out, mut ev) = (Vec::new(), Vec::new());
    r.due(1.0, 0.0, &mut out, &mut ev);
    let b = board_entries(&r, |t| t + 100.0);
    assert_eq!(b.len(), 2);
    assert_eq!(b[0].life, "sent");
    assert_eq!(b[0].sent_unix, Some(101.0));
    assert_eq!(b[0].command, Some(CommandSpec::Stop));
    assert_eq!(b[1].life, "idle");
    r.on_status(&id("slave1"), &LinkMessage::StopStatus { t: 0.0 }, 1.25);
    let b = board_entries(&r, |t| t + 100.0);
    assert_eq!(b[0].life, "acknowledged");
    assert_eq!(b[0].ack_latency_s, Some(0.25));
    let json = serde_json::to_string(&b[0]).unwrap();
    assert!(json.contains(r#""command":{"kind":"stop"}"#), "{json}");
    let back: BoardEntry = serde_json::from_str(&json).unwrap();
    assert_eq!(back, b[0]);
}

#[test]
fn apply_commands_the_roster_and_answers_only_what_the_link_took() {
    let mut i = intake();
    let mut r = roster();
    let (reply, got) = apply(
        &mut i,
        &mut r,
        &sign("operator1", key(1), 10, Some("slave1"), &follow(NOW)),
        NOW,
        Some(MASTER),
    );
    assert!(got.is_ok());
    let reply = reply.unwrap();
    assert!(reply.accepted && reply.seq == 10 && reply.slave.as_deref() == Some("slave1"));
    assert!(matches!(r.life(&id("slave1")), Some(Life::Idle)));
    assert!(
        r.entries().next().unwrap().1.is_some(),
        "slave1 has its FOLLOW"
    );
    // Authentic but for a stranger: answered, refused, with its sequence number.
    let (reply, got) = apply(
        &mut i,
        &mut r,
        &sign("operator1", key(1), 11, Some("slave9"), &follow(NOW)),
        NOW,
        Some(MASTER),
    );
    assert!(matches!(got, Err(Refusal::UnknownSlave(_))));
    let reply = reply.unwrap();
    assert!(!reply.accepted && reply.seq == 11);
    assert!(reply.reason.unwrap().contains("not in the master's roster"));
    // Wrong key: not answered.
    let (reply, got) = apply(
        &mut i,
        &mut r,
        &sign("operator1", key(7), 12, Some("slave2"), &follow(NOW)),
        NOW,
        Some(MASTER),
    );
    assert!(matches!(got, Err(Refusal::Link(_))));
    assert_eq!(reply, None);
    assert!(r.entries().nth(1).unwrap().1.is_none(), "slave2 untouched");
}
