//! Rough edges of the fleet binaries' command lines (issue 26 item 5): `--log` takes levels in
//! any case in master-sim and supervisor, as their `--help` says (the one parser of every
//! binary, `dbc::log_filter`).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../../../gateway/tests/common/hostile_files.rs"]
mod hostile_files;
use hostile_files::{run, run_env};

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
