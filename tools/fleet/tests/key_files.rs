//! The key-file refusals (mode, format) and the CR LF acceptance of `gateway/tests/common/
//! key_cases.rs` for every fleet binary that reads a link key: master-sim, master and the
//! supervisor (issue 27 item 2).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../../../gateway/tests/common/hostile_files.rs"]
mod hostile_files;
#[path = "../../../gateway/tests/common/key_cases.rs"]
mod key_cases;
use hostile_files::{HANG_GUARD, run, s};
use key_cases::{assert_key_case, key_cases};
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Instant;

#[test]
fn master_sim_judges_every_key_case() {
    let bin = env!("CARGO_BIN_EXE_master-sim");
    for case in key_cases("master-sim") {
        let out = run(
            bin,
            &["follow", "--key", s(&case.path), "--duration", "0.2"],
        );
        let loaded = out.code == Some(0)
            && out.stderr.contains("master-sim: ")
            && out.stderr.contains(" steps");
        assert_key_case("master-sim", &case, out.code, &out.stderr, loaded);
    }
}

#[test]
fn master_judges_every_key_case() {
    let bin = env!("CARGO_BIN_EXE_master");
    for case in key_cases("master") {
        let out = run(
            bin,
            &["--key", s(&case.path), "--pose", "sim", "--duration", "0.3"],
        );
        let loaded = out.code == Some(0) && out.stderr.contains("M sent");
        assert_key_case("master", &case, out.code, &out.stderr, loaded);
    }
}

/// The supervisor serves until stopped: a case loads when it says it serves the page (then
/// it is killed), and is refused when it exits at once.
#[test]
fn supervisor_judges_every_key_case() {
    let bin = env!("CARGO_BIN_EXE_supervisor");
    let token = std::env::temp_dir().join(format!("key-cases-token-{}", std::process::id()));
    std::fs::write(&token, "tok-abcdefghijklmnopqrstuvwxyz012345\n").unwrap();
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&token, std::fs::Permissions::from_mode(0o600)).unwrap();
    }
    for case in key_cases("supervisor") {
        let mut child = Command::new(bin)
            .args([
                "--key",
                s(&case.path),
                "--token-file",
                s(&token),
                "--http",
                "127.0.0.1:0",
                "--bind",
                "127.0.0.1:0",
                "--zenoh-no-multicast",
            ])
            .env_remove("RUST_LOG")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        let err = child.stderr.take().unwrap();
        let reader = std::thread::spawn(move || {
            let mut all = String::new();
            for line in BufReader::new(err).lines().map_while(Result::ok) {
                if line.contains("serving the page on") {
                    let _ = tx.send(());
                }
                all.push_str(&line);
                all.push('\n');
            }
            all
        });
        let start = Instant::now();
        let mut loaded = false;
        let code = loop {
            if rx.try_recv().is_ok() {
                loaded = true;
                let _ = child.kill();
                let _ = child.wait();
                break None;
            }
            if let Some(st) = child.try_wait().unwrap() {
                break st.code();
            }
            if start.elapsed() > HANG_GUARD {
                let _ = child.kill();
                let _ = child.wait();
                panic!(
                    "supervisor {}: neither served nor exited within {HANG_GUARD:?}",
                    case.name
                );
            }
            std::thread::sleep(std::time::Duration::from_millis(10));
        };
        let stderr = reader.join().unwrap();
        assert_key_case("supervisor", &case, code, &stderr, loaded);
    }
}
