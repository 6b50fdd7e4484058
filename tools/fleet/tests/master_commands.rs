//! `master`'s roster and commands (issue #23 item 1): a Table 1 command addressed to a roster
//! slave goes out once the first `M` has, is re-sent every 0.5 s until the slave's status for it
//! comes back, and is reported when not within 2 s. With a real `gateway` (its embedded
//! simulated tractor) the FOLLOW engages, is acknowledged by its SF, and when the master ends the
//! slave times out into its safe state; with nobody answering the command keeps coming, signed
//! and addressed to the slave; bad rosters and commands are refused by name.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../../../gateway/tests/common/hostile_files.rs"]
mod hostile_files;
use gateway::link::{Key, LinkMessage, Verifier};
use hostile_files::{run, s};
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const MASTER: &str = env!("CARGO_BIN_EXE_master");

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("master-commands-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn key_file(dir: &Path) -> (PathBuf, Key) {
    use std::os::unix::fs::PermissionsExt;
    let text = gateway::link::generate_key_file_contents(&[9u8; 32]).unwrap();
    let p = dir.join("link.key");
    std::fs::write(&p, &text).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    (p, Key::from_file_contents(&text).unwrap())
}

fn gateway_config(dir: &Path) -> PathBuf {
    let p = dir.join("gw.toml");
    std::fs::write(
        &p,
        "[link]\nmaster_ids = [\"master1\"]\nslave_id = \"slave1\"\n\n[origin]\nlat_deg = 43.0731\nlon_deg = 141.3375\n",
    )
    .unwrap();
    p
}

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

#[test]
fn a_follow_from_the_roster_engages_a_real_gateway_and_is_acknowledged_by_its_sf() {
    // The gateway binary of the same build (cargo builds every workspace binary for the tests).
    let gw_bin = Path::new(MASTER).with_file_name("gateway");
    assert!(
        gw_bin.is_file(),
        "{} missing: build the workspace (cargo test --workspace) so that gateway sits beside master",
        gw_bin.display()
    );
    let d = dir("engage");
    let (key, _) = key_file(&d);
    let cfg = gateway_config(&d);
    let port = free_udp_port();
    let mut gw = Command::new(&gw_bin)
        .args(["--key", s(&key), "--config", s(&cfg)])
        // The master runs 3 s once the socket is bound; its last M times out 1.5 s later.
        .args(["--listen", &format!("127.0.0.1:{port}"), "--duration", "8"])
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // The gateway's socket first (a datagram before it is bound would be lost): its log says
    // when; its stderr is kept for the checks below.
    let (bound_tx, bound_rx) = std::sync::mpsc::channel();
    let err = gw.stderr.take().unwrap();
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        let mut all = String::new();
        for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
            if line.contains("master link UDP receive buffer") {
                let _ = bound_tx.send(());
            }
            all.push_str(&line);
            all.push('\n');
        }
        all
    });
    bound_rx
        .recv_timeout(Duration::from_secs(30))
        .expect("the gateway never bound its master-link socket");
    let m = run(
        MASTER,
        &[
            "--pose",
            "sim",
            "--scenario",
            "follow",
            "--config",
            s(&cfg),
            "--key",
            s(&key),
            "--target",
            &format!("127.0.0.1:{port}"),
            "--slave",
            "slave1",
            "--command",
            "slave1:follow:2:45",
            "--duration",
            "3",
        ],
    );
    gw.wait().unwrap();
    let gw_err = reader.join().unwrap();
    assert_eq!(m.code, Some(0), "{}", m.stderr);
    assert!(
        m.stderr
            .contains("slave1: FOLLOW acknowledged by its status after"),
        "{}",
        m.stderr
    );
    assert!(
        m.stderr
            .contains("roster: slave1: FOLLOW acknowledged after")
            && m.stderr.contains("statuses refused 0"),
        "{}",
        m.stderr
    );
    // Engaged by the command, released into the safe state when the master went quiet.
    assert!(
        gw_err.contains("gateway::safety::gate: engaged"),
        "{gw_err}"
    );
    assert!(
        gw_err.contains("disengaged: master status") && gw_err.contains("(master_timeout=1)"),
        "{gw_err}"
    );
}

#[test]
fn without_an_answer_the_command_keeps_coming_signed_and_addressed() {
    let d = dir("silent");
    let (key, k) = key_file(&d);
    let cfg = gateway_config(&d);
    let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
    sink.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let target = sink.local_addr().unwrap().to_string();
    let child = Command::new(MASTER)
        .args(["--pose", "sim", "--config", s(&cfg), "--key", s(&key)])
        .args([
            "--target", &target, "--slave", "slave1", "--slave", "slave2",
        ])
        .args([
            "--command",
            "slave2:goto:43.0735:141.3380:90",
            "--duration",
            "3",
        ])
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut v = Verifier::new(k);
    let (mut ms, mut cgs) = (0u32, 0u32);
    let mut buf = [0u8; 512];
    let start = Instant::now();
    while start.elapsed() < Duration::from_secs(8) {
        let Ok((n, _)) = sink.recv_from(&mut buf) else {
            if start.elapsed() > Duration::from_secs(4) {
                break;
            }
            continue;
        };
        let ok = v
            .verify(&buf[..n])
            .unwrap_or_else(|e| panic!("a datagram the gateway would refuse: {e}"));
        assert_eq!(ok.sender.as_str(), "master1");
        match ok.message {
            LinkMessage::MasterState { .. } => {
                assert_eq!(ok.to, None, "M goes to all");
                ms += 1;
            }
            LinkMessage::GotoCommand { heading_deg, .. } => {
                assert_eq!(ok.to.map(|t| t.to_string()), Some("slave2".into()));
                assert_eq!(heading_deg, 90.0);
                assert!(ms > 0, "a command before the first M");
                cgs += 1;
            }
            other => panic!("unexpected {other:?}"),
        }
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // What the master says it sent is what came; re-sent at least once, late reported.
    assert!(cgs >= 2, "{cgs} CG in 3 s: {err}");
    assert!(
        err.contains(&format!("slave2: GOTO NOT acknowledged ({cgs} sends)")),
        "{cgs} received: {err}"
    );
    assert!(err.contains("slave1: no command"), "{err}");
    assert!(
        err.contains("slave2: GOTO NOT acknowledged within 2 s"),
        "{err}"
    );
}

#[test]
fn bad_rosters_and_commands_are_refused_by_name() {
    let d = dir("bad");
    let (key, _) = key_file(&d);
    for (extra, words) in [
        (
            vec!["--slave", "slave1", "--command", "ghost:follow:2:45"],
            "ghost, which is not in the roster",
        ),
        (
            vec!["--slave", "slave1", "--command", "slave1:follow:0:45"],
            "--command \"slave1:follow:0:45\"",
        ),
        (
            vec!["--slave", "slave1", "--command", "slave1:follow:2:NaN"],
            "is not a finite number",
        ),
        (
            vec!["--slave", "slave1", "--command", "slave1:jump"],
            "expected SLAVE:follow:D:GAMMA",
        ),
        (vec!["--slave", "bad id"], "--slave \"bad id\""),
        (
            vec!["--slave", "a", "--slave", "a"],
            "--slave a given twice",
        ),
        (
            vec![
                "--slave",
                "a",
                "--command",
                "a:stop",
                "--command",
                "a:follow:2:45",
            ],
            "two --command for a",
        ),
    ] {
        let mut args = vec!["--pose", "sim", "--key", s(&key), "--duration", "1"];
        args.extend(extra.iter().copied());
        let out = run(MASTER, &args);
        assert!(
            matches!(out.code, Some(c) if c != 0),
            "{extra:?}: {}",
            out.stderr
        );
        assert!(
            out.stderr.contains(words),
            "{extra:?}: {words:?} not in {}",
            out.stderr
        );
        assert!(!out.stderr.contains("panicked"), "{}", out.stderr);
    }
}
