//! `fleet-sim --log`: levels in any case, as `--help` says (the one parser of every binary,
//! `dbc::log_filter`); an unknown level is an error (issue 26 item 5). The binaries of this
//! package without `--log` (scenario, decode, keygen, flood) log nothing through a filter.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../../gateway/tests/common/hostile_files.rs"]
mod hostile_files;
use hostile_files::{run, run_env};

#[test]
fn log_levels_are_taken_in_any_case_as_the_help_says() {
    let bin = env!("CARGO_BIN_EXE_fleet-sim");
    let help = std::process::Command::new(bin)
        .arg("--help")
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(help.contains("in any case (INFO = info)"), "{help}");
    for log in ["INFO", "Info", "WARN", "fleet_sim=Debug"] {
        // Past the log check it stops at the next one: no key.
        let out = run(bin, &["formation", "--log", log]);
        assert_eq!(out.code, Some(1), "--log {log}: {}", out.stderr);
        assert!(
            out.stderr.contains("no link key"),
            "--log {log}: {}",
            out.stderr
        );
        let out = run_env(bin, &["formation"], &[("RUST_LOG", log)]);
        assert!(
            out.stderr.contains("no link key"),
            "RUST_LOG={log}: {}",
            out.stderr
        );
    }
    let out = run(bin, &["formation", "--log", "Infoo"]);
    assert_eq!(out.code, Some(2), "{}", out.stderr);
    assert!(out.stderr.contains("unknown log level"), "{}", out.stderr);
}
