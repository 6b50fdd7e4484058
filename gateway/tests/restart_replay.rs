//! The real gateway binary restarted: everything the master sent to its previous run, and
//! every reply that run signed, is rejected by the new run (stamps too old, reflections), and
//! the master rejects the previous run's replies as replayed while it accepts the new run's
//! (sequence numbers from the µs clock never repeat). Loopback UDP, demo mode (no CAN).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use gateway::link::{LinkError, LinkMessage, Signer, Verifier, first_seq_now};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

fn dir() -> PathBuf {
    let d = std::env::temp_dir().join(format!("gw-restart-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn key_file(d: &Path) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let p = d.join("link.key");
    let text = gateway::link::generate_key_file_contents(&[0x5C; 32]).unwrap();
    std::fs::write(&p, text).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    p
}

/// Start the gateway; returns once its UDP socket is bound (it says so on stderr).
fn start(d: &Path, run: u32, key: &Path, cfg: &Path, to: SocketAddr) -> (Child, PathBuf) {
    let err = d.join(format!("run{run}.err"));
    let child = Command::new(env!("CARGO_BIN_EXE_gateway"))
        .arg("--key")
        .arg(key)
        .arg("--config")
        .arg(cfg)
        .args([
            "--listen",
            &to.to_string(),
            "--duration",
            "6",
            "--log",
            "info",
        ])
        .env_remove("RUST_LOG")
        .stdout(Stdio::null())
        .stderr(Stdio::from(std::fs::File::create(&err).unwrap()))
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(30);
    while !std::fs::read_to_string(&err)
        .unwrap_or_default()
        .contains("master link UDP receive buffer")
    {
        assert!(Instant::now() < deadline, "gateway run {run} did not bind");
        std::thread::sleep(Duration::from_millis(20));
    }
    (child, err)
}

fn finish(mut child: Child, err: &Path) -> String {
    let status = child.wait().unwrap();
    let text = std::fs::read_to_string(err).unwrap();
    assert!(status.success(), "{text}");
    text
}

/// Replies arriving on `sock` within `wait`, or until `enough` came.
fn replies(sock: &UdpSocket, wait: Duration, enough: usize) -> Vec<String> {
    let mut out = Vec::new();
    let mut buf = [0u8; 512];
    let end = Instant::now() + wait;
    while Instant::now() < end && out.len() < enough {
        while let Ok((n, _)) = sock.recv_from(&mut buf) {
            out.push(String::from_utf8_lossy(&buf[..n]).into_owned());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    out
}

fn status(t: f64) -> LinkMessage {
    let o = gateway::config::GatewayConfig::default().origin;
    LinkMessage::MasterState {
        t,
        lat_deg: o.lat_deg,
        lon_deg: o.lon_deg,
        heading_deg: 0.0,
        speed_mps: 0.0,
    }
}

#[test]
fn a_restarted_gateway_and_its_master_reject_the_previous_run_both_ways() {
    let d = dir();
    let key_path = key_file(&d);
    let key = gateway::link::Key::load(&key_path).unwrap();
    // Stamps older than 0.5 s are stale (the smallest allowed bound keeps the test short).
    let cfg = d.join("gw.toml");
    std::fs::write(&cfg, "[link]\nmax_stamp_age_s = 0.5\n").unwrap();
    let to: SocketAddr = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let master = UdpSocket::bind("127.0.0.1:0").unwrap();
    master.set_nonblocking(true).unwrap();
    let mut signer = Signer::new("master1", key.clone(), first_seq_now()).unwrap();
    let mut master_side = Verifier::with_allowed_senders(key, &["slave1"]).unwrap();

    // Run 1: statuses, a FOLLOW, a situation request; the replies come back signed.
    let (child, err) = start(&d, 1, &key_path, &cfg, to);
    let mut old = Vec::new();
    for m in [
        status(unix_now()),
        LinkMessage::FollowCommand {
            t: unix_now(),
            distance_m: 2.0,
            offset_angle_deg: 45.0,
        },
        LinkMessage::SituationRequest { t: unix_now() },
        LinkMessage::StopCommand { t: unix_now() },
    ] {
        let dg = signer.sign(&m).unwrap().to_string();
        master.send_to(dg.as_bytes(), to).unwrap();
        old.push(dg);
    }
    let old_replies = replies(&master, Duration::from_secs(3), 3);
    assert_eq!(old_replies.len(), 3, "{old_replies:?}"); // SF, S, SS
    for r in &old_replies {
        master_side.verify(r.as_bytes()).unwrap();
    }
    let text1 = finish(child, &err);
    assert!(text1.contains("accepted 4 (master1=4)"), "{text1}");

    // Run 2, more than 0.5 s later: the old datagrams, then the old replies, come in first.
    std::thread::sleep(Duration::from_millis(600));
    let (child, err) = start(&d, 2, &key_path, &cfg, to);
    for dg in old.iter().chain(&old_replies) {
        master.send_to(dg.as_bytes(), to).unwrap();
    }
    assert_eq!(
        replies(&master, Duration::from_millis(400), usize::MAX),
        Vec::<String>::new()
    );
    // The live master is heard and answered.
    for m in [
        status(unix_now()),
        LinkMessage::SituationRequest { t: unix_now() },
    ] {
        master
            .send_to(signer.sign(&m).unwrap().as_bytes(), to)
            .unwrap();
    }
    let new_replies = replies(&master, Duration::from_secs(3), 1);
    assert_eq!(new_replies.len(), 1, "{new_replies:?}");
    master_side.verify(new_replies[0].as_bytes()).unwrap();
    for r in &old_replies {
        assert!(matches!(
            master_side.verify(r.as_bytes()),
            Err(LinkError::Replayed { .. })
        ));
    }
    let text2 = finish(child, &err);
    let summary = text2
        .lines()
        .find(|l| l.starts_with("gateway: link rejected"))
        .unwrap();
    assert!(
        summary.starts_with("gateway: link rejected 7 (reflected=3 stamp_stale=4)"),
        "{summary}"
    );
    assert!(summary.contains("disengaged 0"), "{summary}");
    assert!(!text2.contains("engaged t="), "run 2 engaged: {text2}");
}

/// Issue #25 item 5, at the default stamp bound (5 s, so every stamp below is fresh): the
/// previous run is stopped with SIGTERM, the next started at once, and everything captured
/// from the previous run is replayed within 1 s of the new start. All of it is rejected and
/// counted (`stamp_before_start` for the master's, `reflected` for the old replies), nothing
/// engages and nothing is answered; the live master is heard after it.
#[test]
fn datagrams_from_before_a_restart_are_rejected_however_fresh_their_stamp() {
    let d = dir().join("fresh");
    std::fs::create_dir_all(&d).unwrap();
    let key_path = key_file(&d);
    let key = gateway::link::Key::load(&key_path).unwrap();
    let cfg = d.join("gw.toml");
    std::fs::write(&cfg, "[link]\n").unwrap();
    let to: SocketAddr = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap();
    let master = UdpSocket::bind("127.0.0.1:0").unwrap();
    master.set_nonblocking(true).unwrap();
    let mut signer = Signer::new("master1", key.clone(), first_seq_now()).unwrap();

    let (child, err) = start(&d, 1, &key_path, &cfg, to);
    let mut old = Vec::new();
    for m in [
        status(unix_now()),
        LinkMessage::FollowCommand {
            t: unix_now(),
            distance_m: 2.0,
            offset_angle_deg: 45.0,
        },
        LinkMessage::SituationRequest { t: unix_now() },
    ] {
        let dg = signer.sign(&m).unwrap().to_string();
        master.send_to(dg.as_bytes(), to).unwrap();
        old.push(dg);
    }
    let old_replies = replies(&master, Duration::from_secs(3), 2);
    assert_eq!(old_replies.len(), 2, "{old_replies:?}"); // SF, S
    let stop = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(stop.success());
    let text1 = finish(child, &err);
    assert!(text1.contains("accepted 3 (master1=3)"), "{text1}");

    // At once: the new run, and the replay within 1 s of its start.
    let (child, err) = start(&d, 2, &key_path, &cfg, to);
    let started = Instant::now();
    for dg in old.iter().chain(&old_replies) {
        master.send_to(dg.as_bytes(), to).unwrap();
    }
    let newest_stamp_age = unix_now()
        - old
            .iter()
            .map(|dg| {
                let v = Verifier::new(key.clone());
                let mut v = v;
                v.verify(dg.as_bytes()).unwrap().message.t()
            })
            .fold(f64::NEG_INFINITY, f64::max);
    assert!(started.elapsed() < Duration::from_secs(1));
    eprintln!(
        "replayed {:.3} s after the new run started; the newest stamp was {newest_stamp_age:.3} s old (bound 5 s)",
        started.elapsed().as_secs_f64()
    );
    assert!(
        newest_stamp_age < 5.0,
        "the stamps must be fresh for this test to mean anything"
    );
    assert_eq!(
        replies(&master, Duration::from_millis(400), usize::MAX),
        Vec::<String>::new()
    );
    master
        .send_to(
            signer
                .sign(&LinkMessage::SituationRequest { t: unix_now() })
                .unwrap()
                .as_bytes(),
            to,
        )
        .unwrap();
    assert_eq!(replies(&master, Duration::from_secs(3), 1).len(), 1);
    let stop = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(stop.success());
    let text2 = finish(child, &err);
    let summary = text2
        .lines()
        .find(|l| l.starts_with("gateway: link rejected"))
        .unwrap();
    assert!(
        summary.starts_with("gateway: link rejected 5 (reflected=2 stamp_before_start=3)"),
        "{summary}"
    );
    assert!(text2.contains("before this gateway started"), "{text2}");
    assert!(!text2.contains("engaged t="), "run 2 engaged: {text2}");
}
