//! Rough edges of the fleet binaries' command lines (issue 26 item 5): master-sim refuses a
//! `--sender-id` equal to `--slave-id`; `--log` takes levels in any case in master-sim and
//! supervisor, as their `--help` says (the one parser of every binary, `dbc::log_filter`).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../../../gateway/tests/common/hostile_files.rs"]
mod hostile_files;
use hostile_files::{run, run_env};

#[test]
fn master_sim_refuses_a_sender_id_equal_to_the_slave_id() {
    let bin = env!("CARGO_BIN_EXE_master-sim");
    for args in [
        vec!["follow", "--insecure", "--sender-id", "slave1"],
        vec![
            "follow",
            "--insecure",
            "--sender-id",
            "tractor7",
            "--slave-id",
            "tractor7",
        ],
    ] {
        let out = run(bin, &args);
        assert_eq!(out.code, Some(1), "{args:?}: {}", out.stderr);
        assert!(
            out.stderr
                .contains("the master's id must differ from --slave-id (the gateway's id"),
            "{args:?}: {}",
            out.stderr
        );
        assert_eq!(out.stderr.trim_end().lines().count(), 1, "{}", out.stderr);
    }
    // Different ids pass that check and stop at the next one (no bench clock interface).
    let out = run(
        bin,
        &[
            "follow",
            "--insecure",
            "--sender-id",
            "slave2",
            "--clock",
            "lockstep",
        ],
    );
    assert_eq!(out.code, Some(1), "{}", out.stderr);
    assert!(out.stderr.contains("needs --iface"), "{}", out.stderr);
}

#[test]
fn log_levels_are_taken_in_any_case_as_the_help_says() {
    let master_sim = env!("CARGO_BIN_EXE_master-sim");
    let supervisor = env!("CARGO_BIN_EXE_supervisor");
    for bin in [master_sim, supervisor] {
        let help = std::process::Command::new(bin)
            .arg("--help")
            .output()
            .unwrap();
        let help = String::from_utf8_lossy(&help.stdout);
        assert!(help.contains("in any case (INFO = info)"), "{bin}: {help}");
    }
    // Past the log check, each stops at its next check.
    let next = |bin: &str| -> (Vec<&'static str>, &'static str) {
        if bin == master_sim {
            (
                vec!["follow", "--insecure", "--clock", "lockstep"],
                "needs --iface",
            )
        } else {
            (
                vec!["--key", "/nonexistent/k", "--token-file", "/nonexistent/t"],
                "key file /nonexistent/k",
            )
        }
    };
    for bin in [master_sim, supervisor] {
        let (args, then) = next(bin);
        for log in ["INFO", "Info", "WARN", "info,zenoh=Warn"] {
            let with: Vec<&str> = args.iter().copied().chain(["--log", log]).collect();
            let out = run(bin, &with);
            assert_eq!(out.code, Some(1), "{bin} --log {log}: {}", out.stderr);
            assert!(
                out.stderr.contains(then),
                "{bin} --log {log}: {}",
                out.stderr
            );
            let out = run_env(bin, &args, &[("RUST_LOG", log)]);
            assert!(
                out.stderr.contains(then),
                "{bin} RUST_LOG={log}: {}",
                out.stderr
            );
        }
        let with: Vec<&str> = args.iter().copied().chain(["--log", "Infoo"]).collect();
        let out = run(bin, &with);
        assert_eq!(out.code, Some(2), "{bin}: {}", out.stderr);
        assert!(
            out.stderr.contains("unknown log level"),
            "{bin}: {}",
            out.stderr
        );
    }
}
