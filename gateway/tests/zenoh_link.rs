//! The master link over zenoh (`--link zenoh`) keeps every rule of the UDP link: the same
//! authenticated envelope; forged, replayed and wrong-role payloads are rejected and counted.
//!
//! A real gateway process (simulated tractor on the embedded bus) with the link over zenoh on
//! loopback (multicast scouting off); the test is a zenoh peer that publishes envelopes on
//! `tractor/t/slave1/link` and reads the replies on `tractor/t/slave1/reply`. Order is
//! established by replies, never by sleeping: a payload sent before one that got its reply has
//! been handled (one publisher to one subscriber over one reliable link keeps order). The
//! counters are read from the gateway's own summary line when it stops.
#![cfg(feature = "telemetry")]
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use gateway::io::telemetry_zenoh::{ZenohOptions, open_session};
use gateway::link::{Key, LinkMessage, Signer, Verifier};
use gateway::telemetry::{self, VehicleState};
use std::io::Read;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use zenoh::Wait;

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

const KEY_TEXT: &str =
    "tractor-link-key-v1 3a1f0c9e5b7d2a4c6e8f0a1b3c5d7e9f1a2b3c4d5e6f708192a3b4c5d6e7f809";
const OTHER_KEY: &str =
    "tractor-link-key-v1 0f0e0d0c0b0a09080706050403020100f0e0d0c0b0a090807060504030201000";

#[test]
fn zenoh_link_rejects_forged_replayed_and_wrong_role_payloads() {
    let dir = std::env::temp_dir().join(format!("zenoh-link-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let key_path = dir.join("link.key");
    std::fs::write(&key_path, KEY_TEXT).unwrap();
    let cfg = dir.join("gw.toml");
    std::fs::write(
        &cfg,
        "[link]\nmaster_ids = [\"master1\"]\nslave_id = \"slave1\"\nsupervisor_ids = [\"super1\"]\n",
    )
    .unwrap();
    let zport = free_port();
    let udp = free_port();
    let ep = format!("tcp/127.0.0.1:{zport}");
    let mut gw = Command::new(env!("CARGO_BIN_EXE_gateway"))
        .args(["--key", key_path.to_str().unwrap(), "--config"])
        .arg(&cfg)
        .args(["--allow-insecure-key-permissions", "--listen"])
        .arg(format!("127.0.0.1:{udp}"))
        .args([
            "--telemetry",
            "--fleet",
            "t",
            "--link",
            "zenoh",
            "--zenoh-listen",
            &ep,
            "--zenoh-no-multicast",
            "--duration",
            "120",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();

    let session = open_session(&ZenohOptions {
        connect: vec![ep.clone()],
        no_multicast: true,
        ..ZenohOptions::default()
    })
    .unwrap();
    let link = session
        .declare_publisher("tractor/t/slave1/link")
        .wait()
        .unwrap();
    let replies = session
        .declare_subscriber("tractor/t/slave1/reply")
        .wait()
        .unwrap();
    let states = session
        .declare_subscriber("tractor/t/slave1/state")
        .wait()
        .unwrap();
    let key = Key::from_file_contents(KEY_TEXT).unwrap();
    let mut master = Signer::new("master1", key.clone(), 1_000).unwrap();
    let mut sup = Signer::new("super1", key.clone(), 5_000).unwrap();
    let mut forger = Signer::new(
        "master1",
        Key::from_file_contents(OTHER_KEY).unwrap(),
        9_000,
    )
    .unwrap();
    let mut reply_check = Verifier::with_allowed_senders(key, &["slave1"]).unwrap();
    let send = |d: &str| link.put(d.as_bytes().to_vec()).wait().unwrap();
    let expect_reply = |check: &mut Verifier, what: &str| -> LinkMessage {
        let s = replies
            .recv_timeout(Duration::from_secs(20))
            .unwrap()
            .unwrap_or_else(|| panic!("no reply to {what}"));
        check.verify(&s.payload().to_bytes()).unwrap().message
    };

    // Telemetry arrives, in the documented format, naming the link.
    let s = states
        .recv_timeout(Duration::from_secs(30))
        .unwrap()
        .expect("telemetry state");
    let st: VehicleState = telemetry::decode(&s.payload().to_bytes()).unwrap();
    assert_eq!((st.fleet.as_str(), st.vehicle.as_str()), ("t", "slave1"));
    assert_eq!(st.link.as_deref(), Some("zenoh"));

    // A signed situation request, repeated (new seq each time) until the gateway answers:
    // the link is up.
    let start = Instant::now();
    let first = loop {
        let d = master
            .sign(&LinkMessage::SituationRequest { t: unix_now() })
            .unwrap();
        send(&d);
        if let Ok(Some(s)) = replies.recv_timeout(Duration::from_millis(500)) {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no reply over zenoh"
        );
    };
    let m = reply_check.verify(&first.payload().to_bytes()).unwrap();
    assert!(matches!(m.message, LinkMessage::Situation { .. }), "{m:?}");
    // Any further answers to the repeated requests.
    while replies.try_recv().ok().flatten().is_some() {}

    // Forged (wrong key), replayed (the same bytes twice), wrong role (a supervisor's FOLLOW).
    let forged = forger
        .sign(&LinkMessage::StopCommand { t: unix_now() })
        .unwrap();
    send(&forged);
    let r = master
        .sign(&LinkMessage::SituationRequest { t: unix_now() })
        .unwrap();
    send(&r);
    assert!(matches!(
        expect_reply(&mut reply_check, "R"),
        LinkMessage::Situation { .. }
    ));
    send(&r); // replayed
    let wrong = sup
        .sign(&LinkMessage::FollowCommand {
            t: unix_now(),
            distance_m: 10.0,
            offset_angle_deg: 0.0,
        })
        .unwrap();
    send(&wrong);
    // The supervisor's stop is accepted (SS back, signed by the slave).
    let cs = sup
        .sign(&LinkMessage::StopCommand { t: unix_now() })
        .unwrap();
    send(&cs);
    assert!(matches!(
        expect_reply(&mut reply_check, "the supervisor's CS"),
        LinkMessage::StopStatus { .. }
    ));

    nix_kill(gw.id());
    let status = gw.wait().unwrap();
    let mut log = String::new();
    gw.stderr.take().unwrap().read_to_string(&mut log).unwrap();
    assert!(status.success(), "{log}");
    let summary = log
        .lines()
        .find(|l| l.starts_with("gateway: link rejected"))
        .unwrap_or_else(|| panic!("no summary in {log}"));
    assert!(summary.contains("bad_tag=1"), "{summary}");
    assert!(summary.contains("replayed=1"), "{summary}");
    assert!(summary.contains("wrong_role=1"), "{summary}");
    assert!(
        summary.contains("link rejected 3 "),
        "exactly the three bad payloads: {summary}"
    );
    assert!(summary.contains("super1=1"), "{summary}");
    let _ = std::fs::remove_dir_all(&dir);
}

fn nix_kill(pid: u32) {
    let _ = Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status();
}
