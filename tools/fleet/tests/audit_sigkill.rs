//! The audit trail survives SIGKILL (issue #23, "Must show"): N operator actions, each
//! answered to the page, then the supervisor killed with SIGKILL at once; `supervisor --audit
//! FILE --export csv` afterwards lists all N, in order. Each action is a STOP for a vehicle
//! the supervisor has not heard of (refused, and recorded as refused): the row is committed
//! before the answer leaves, whatever the outcome.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

const N: usize = 25;
const TOKEN: &str = "audit-test-token-0123456789";

/// POST `body` to `path` with the token; the status code.
fn post(addr: &str, path: &str, body: &str) -> u16 {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "POST {path} HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {TOKEN}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .unwrap();
    let mut reply = String::new();
    s.read_to_string(&mut reply).unwrap();
    reply
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no status in {reply:?}"))
}

#[test]
fn every_action_answered_survives_a_sigkill_in_order() {
    let bin = env!("CARGO_BIN_EXE_supervisor");
    let dir = common::temp("audit", "sigkill");
    let key = common::secret(
        &dir,
        "link.key",
        &format!("tractor-link-key-v1 {}\n", "5a".repeat(32)),
    );
    let token = common::secret(&dir, "token", &format!("{TOKEN}\n"));
    let db = dir.join("audit.db");
    let mut child = Command::new(bin)
        .args(["--http", "127.0.0.1:0", "--bind", "127.0.0.1:0"])
        .arg("--key")
        .arg(&key)
        .arg("--token-file")
        .arg(&token)
        .arg("--audit")
        .arg(&db)
        .args([
            "--zenoh-no-multicast",
            "--zenoh-listen",
            &format!("tcp/127.0.0.1:{}", common::free_port()),
        ])
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    let addr = line
        .trim()
        .strip_prefix("supervisor: open http://")
        .and_then(|a| a.strip_suffix('/'))
        .unwrap_or_else(|| panic!("no address in {line:?}"))
        .to_owned();
    for i in 0..N {
        let status = post(
            &addr,
            "/api/stop",
            &format!("{{\"target\":\"fleet1/ghost{i}\"}}"),
        );
        assert_eq!(status, 404, "action {i}");
    }
    // At once after the last answer: no clean shutdown, no checkpoint.
    child.kill().unwrap();
    let st = child.wait().unwrap();
    assert!(!st.success(), "{st:?}");
    let ex = Command::new(bin)
        .arg("--audit")
        .arg(&db)
        .args(["--export", "csv"])
        .output()
        .unwrap();
    assert!(
        ex.status.success(),
        "{}",
        String::from_utf8_lossy(&ex.stderr)
    );
    let text = String::from_utf8(ex.stdout).unwrap();
    let rows: Vec<&str> = text.lines().skip(1).collect();
    assert_eq!(rows.len(), N, "{text}");
    for (i, r) in rows.iter().enumerate() {
        let f: Vec<&str> = r.split(',').collect();
        assert_eq!(f[0], (i + 1).to_string(), "{r}");
        assert_eq!(f[2], "action", "{r}");
        assert_eq!(f[4], "STOP", "{r}");
        assert_eq!(f[5], format!("fleet1/ghost{i}"), "in order: {r}");
        assert_eq!(f[6], "refused: no such vehicle", "{r}");
    }
}

#[test]
fn export_refuses_a_missing_or_foreign_file_by_name() {
    let bin = env!("CARGO_BIN_EXE_supervisor");
    let dir = common::temp("audit", "export");
    std::fs::create_dir_all(&dir).unwrap();
    let missing = dir.join("nope.db");
    let garbage = dir.join("garbage.db");
    std::fs::write(&garbage, vec![0x5a_u8; 4096]).unwrap();
    for (p, words) in [
        (&missing, "No such file"),
        (&dir, "not a regular file"),
        (
            &PathBuf::from("/dev/zero"),
            "not a regular file (a character device)",
        ),
        (&garbage, "not an audit trail"),
    ] {
        let ex = Command::new(bin)
            .arg("--audit")
            .arg(p)
            .args(["--export", "csv"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&ex.stderr);
        assert!(!ex.status.success(), "{}: {err}", p.display());
        assert!(
            err.contains(words) && err.contains(&p.display().to_string()),
            "{}: {err}",
            p.display()
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(!missing.exists(), "export never creates a trail");
}
