//! plant-vcan's command line: a log-level typo is an error, not a silent log.

#![allow(clippy::unwrap_used)]

#[test]
fn an_unknown_log_level_is_refused_with_one_line() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_plant-vcan"))
        .args(["--iface", "vcan0", "--log", "warning"])
        .env_remove("RUST_LOG")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("unknown log level"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
}
