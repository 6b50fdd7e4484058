//! `plant-vcan --log`: levels in any case, as `--help` says (the one parser of every binary,
//! `dbc::log_filter`); `INFO` filters as `info`, `WARN` as `warn`; an unknown level is an
//! error (issue 26 item 5).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../../gateway/tests/common/hostile_files.rs"]
mod hostile_files;
use hostile_files::{run, run_env};

#[test]
fn log_levels_are_taken_in_any_case_as_the_help_says() {
    let bin = env!("CARGO_BIN_EXE_plant-vcan");
    let help = std::process::Command::new(bin)
        .arg("--help")
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(help.contains("in any case (INFO = info)"), "{help}");
    // "starting already moving" is an INFO line written before the truth file is created
    // (which then fails: no such directory) and before the bus is opened.
    let base = [
        "--iface",
        "no-such-can0",
        "--start-speed",
        "1",
        "--truth",
        "/nonexistent/dir/truth.csv",
    ];
    for (log, info_shown) in [
        ("INFO", true),
        ("Info", true),
        ("info", true),
        ("WARN", false),
        ("plant_vcan=Info", true),
    ] {
        let args: Vec<&str> = base.iter().copied().chain(["--log", log]).collect();
        let out = run(bin, &args);
        assert_eq!(out.code, Some(1), "--log {log}: {}", out.stderr);
        assert!(
            out.stderr.contains("/nonexistent/dir/truth.csv"),
            "{}",
            out.stderr
        );
        assert_eq!(
            out.stderr.contains("starting already moving"),
            info_shown,
            "--log {log}: {}",
            out.stderr
        );
        let out = run_env(bin, &base, &[("RUST_LOG", log)]);
        assert_eq!(
            out.stderr.contains("starting already moving"),
            info_shown,
            "RUST_LOG={log}: {}",
            out.stderr
        );
    }
    let out = run(bin, &["--iface", "no-such-can0", "--log", "Infoo"]);
    assert_eq!(out.code, Some(2), "{}", out.stderr);
    assert!(out.stderr.contains("unknown log level"), "{}", out.stderr);
}
