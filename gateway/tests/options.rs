//! The gateway binary on bad input: every option and configuration value outside its range
//! gets a one-line error and a non-zero exit, never a panic; an unknown log level is an
//! error; a key file readable by others is refused unless explicitly allowed; each fatal
//! error is printed once. A property test drives the real CLI with arbitrary values.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use proptest::prelude::*;
use std::path::PathBuf;
use std::process::{Command, Stdio};

fn run(args: &[&str], env: &[(&str, &str)]) -> (Option<i32>, String) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_gateway"));
    cmd.args(args)
        .env_remove("RUST_LOG")
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    for (k, v) in env {
        cmd.env(k, v);
    }
    let mut child = cmd.spawn().unwrap();
    // The child is killed if it ever outlives the bound (a hang is a failure too).
    let start = std::time::Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            return (status.code(), err);
        }
        if start.elapsed().as_secs() > 30 {
            child.kill().unwrap();
            child.wait().unwrap();
            panic!("gateway {args:?} did not exit");
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("gw-options-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn key_file(name: &str, mode: u32) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let p = temp(name);
    let text = gateway::link::generate_key_file_contents(&[0x42; 32]).unwrap();
    std::fs::write(&p, text).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
    p
}

/// One line of error, named after the binary, no panic, no backtrace.
fn assert_one_line_error(code: Option<i32>, err: &str, needle: &str) {
    assert!(code.is_some_and(|c| c != 0), "{code:?} {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "{err}");
    assert!(err.starts_with("gateway: "), "{err}");
    assert!(err.contains(needle), "{needle:?} not in {err}");
}

#[test]
fn out_of_range_options_are_one_line_errors() {
    for (args, needle) in [
        (
            vec!["--period", "1e30"],
            "--period = 1000000000000000000000000000000 is outside [0.001, 1]",
        ),
        (vec!["--period", "0"], "--period"),
        (vec!["--period", "NaN"], "--period = NaN"),
        (vec!["--period=-inf"], "--period"),
        (vec!["--duration", "inf"], "--duration"),
        (vec!["--duration=-1"], "--duration"),
        (vec!["--record-max-mb", "0"], "--record-max-mb"),
        (vec!["--log", "warning"], "unknown log level"),
        (vec!["--log", ""], "empty log filter"),
    ] {
        let (code, err) = run(&args, &[]);
        assert_one_line_error(code, &err, needle);
    }
    let (code, err) = run(&[], &[("RUST_LOG", "warning")]);
    assert_one_line_error(code, &err, "RUST_LOG");
}

#[test]
fn an_empty_rust_log_is_ignored_not_a_silent_filter() {
    let (code, err) = run(&["--listen", "127.0.0.1:0"], &[("RUST_LOG", "")]);
    // Gets as far as the key check: --log info applies.
    assert_one_line_error(code, &err, "no master-link key");
}

#[test]
fn out_of_range_configuration_values_are_one_line_errors() {
    for (toml, needle) in [
        (
            "[link]\nmissed_updates = 20\n",
            "link.missed_updates = 20 is outside [1, 10]",
        ),
        (
            "[link]\nstatus_period_s = 2.0\nmissed_updates = 3\n",
            "must be <= 5 s",
        ),
        (
            "[link]\nmax_stamp_ahead_s = -1.0\n",
            "link.max_stamp_ahead_s",
        ),
        ("[link]\nmaster_ids = []\n", "link.master_ids"),
        (
            "[safety]\nfrozen_gnss_speed_mps = -0.3\n",
            "safety.frozen_gnss_speed_mps",
        ),
        (
            "[safety]\nfeedback_periods = 1e9\n",
            "safety.feedback_periods",
        ),
        ("control_period_s = 1e30\n", "control_period_s"),
        ("[safety]\nmaster_timeout_s = 1e9\n", "unknown field"),
    ] {
        let p = temp("bad.toml");
        std::fs::write(&p, toml).unwrap();
        let key = key_file("cfg.key", 0o600);
        let (code, err) = run(
            &[
                "--config",
                p.to_str().unwrap(),
                "--key",
                key.to_str().unwrap(),
                "--listen",
                "127.0.0.1:0",
                "--duration",
                "0",
            ],
            &[],
        );
        assert!(!err.contains("panicked"), "{err}");
        assert!(code.is_some_and(|c| c != 0), "{toml}: {err}");
        assert!(err.contains(needle), "{toml}: {needle:?} not in {err}");
        assert!(err.starts_with("gateway: "), "{err}");
        // Printed once.
        assert_eq!(err.matches(needle).count(), 1, "{err}");
    }
}

#[test]
fn a_key_file_readable_by_others_is_refused_unless_allowed() {
    let key = key_file("open.key", 0o644);
    let k = key.to_str().unwrap();
    let (code, err) = run(
        &["--key", k, "--listen", "127.0.0.1:0", "--duration", "0.2"],
        &[],
    );
    assert_one_line_error(code, &err, "mode 0644 gives group/others access");
    let (code, err) = run(
        &[
            "--key",
            k,
            "--allow-insecure-key-permissions",
            "--listen",
            "127.0.0.1:0",
            "--duration",
            "0.2",
        ],
        &[],
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("gives group/others access"), "{err}");
    let key = key_file("closed.key", 0o600);
    let (code, err) = run(
        &[
            "--key",
            key.to_str().unwrap(),
            "--listen",
            "127.0.0.1:0",
            "--duration",
            "0.2",
        ],
        &[],
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(
        err.contains("link rejected 0"),
        "the shutdown summary: {err}"
    );
}

/// `--key DIR` or `--key /dev/null` (mode 0755 / 0666) is "not a regular file", not a mode
/// complaint (issue 26 item 5).
#[test]
fn a_key_path_that_is_no_file_is_named_so_not_by_its_mode() {
    let dir = temp("key-dir");
    std::fs::create_dir_all(&dir).unwrap();
    for (path, what) in [
        (dir.to_str().unwrap(), "a directory"),
        ("/dev/null", "a character device"),
    ] {
        let (code, err) = run(
            &[
                "--key",
                path,
                "--listen",
                "127.0.0.1:0",
                "--duration",
                "0.2",
            ],
            &[],
        );
        assert_one_line_error(
            code,
            &err,
            &format!("key file {path}: not a regular file ({what})"),
        );
        assert!(!err.contains("mode"), "{err}");
    }
}

/// A key file saved with CR LF (a Windows editor) is the same key; a CR inside the line is
/// named as such (issue 26 item 5).
#[test]
fn a_cr_lf_key_file_loads_and_a_cr_inside_the_line_is_named() {
    let crlf = key_file("crlf.key", 0o600);
    let text = std::fs::read_to_string(&crlf).unwrap();
    std::fs::write(&crlf, text.replace('\n', "\r\n")).unwrap();
    assert!(std::fs::read(&crlf).unwrap().ends_with(b"\r\n"));
    let (code, err) = run(
        &[
            "--key",
            crlf.to_str().unwrap(),
            "--listen",
            "127.0.0.1:0",
            "--duration",
            "0.2",
        ],
        &[],
    );
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("link rejected 0"), "{err}");
    std::fs::write(&crlf, text.replacen(' ', "\r ", 1)).unwrap();
    let (code, err) = run(
        &["--key", crlf.to_str().unwrap(), "--listen", "127.0.0.1:0"],
        &[],
    );
    assert_one_line_error(code, &err, "carriage return (CR)");
}

/// Log levels in any case, as `--help` says (one parser for every binary,
/// `dbc::log_filter`): `INFO` filters as `info` does, `WARN` as `warn` (issue 26 item 5).
#[test]
fn log_levels_are_taken_in_any_case_as_the_help_says() {
    let help = std::process::Command::new(env!("CARGO_BIN_EXE_gateway"))
        .arg("--help")
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(help.contains("in any case (INFO = info)"), "{help}");
    let demo = ["--insecure", "--listen", "127.0.0.1:0", "--duration", "0.2"];
    for (log, info_shown) in [
        ("INFO", true),
        ("Info", true),
        ("info", true),
        ("WARN", false),
        ("warn", false),
        ("gateway=Info", true),
    ] {
        let args: Vec<&str> = demo.iter().copied().chain(["--log", log]).collect();
        let (code, err) = run(&args, &[]);
        assert_eq!(code, Some(0), "--log {log}: {err}");
        // `INFO gateway::service: control period 0.01 s` is an INFO line of the service.
        let info = "INFO gateway::service: control period 0.01 s";
        assert_eq!(err.contains(info), info_shown, "--log {log}: {err}");
        let (code, err) = run(&demo, &[("RUST_LOG", log)]);
        assert_eq!(code, Some(0), "RUST_LOG={log}: {err}");
        assert_eq!(err.contains(info), info_shown, "RUST_LOG={log}: {err}");
    }
    let (code, err) = run(&["--log", "Infoo"], &[]);
    assert_one_line_error(code, &err, "unknown log level");
}

#[test]
fn a_record_file_on_a_full_disk_is_reported_and_control_goes_on() {
    let key = key_file("rec.key", 0o600);
    let (code, err) = run(
        &[
            "--key",
            key.to_str().unwrap(),
            "--listen",
            "127.0.0.1:0",
            "--record",
            "/dev/full",
            "--duration",
            "0.5",
        ],
        &[],
    );
    // The run completes (control did not stop) and says the recording failed.
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("recorder: write failed"), "{err}");
    let lost: u64 = err
        .split(" lost to write errors")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(lost > 0, "{err}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
    /// Any value of the numeric options, any log filter: never a panic, always an exit.
    #[test]
    fn no_option_value_panics(
        period in prop_oneof![any::<f64>().prop_map(|v| v.to_string()), "[-+0-9.eE]{0,12}"],
        duration in prop_oneof![any::<f64>().prop_map(|v| v.to_string()), "[-+0-9.eEinfa]{0,8}"],
        log in "[a-z=,:]{0,12}",
        mb in any::<f64>().prop_map(|v| v.to_string()),
    ) {
        let (code, err) = run(
            &[
                "--period", &period, "--duration", &duration, "--log", &log,
                "--record-max-mb", &mb, "--listen", "127.0.0.1:0",
            ],
            &[],
        );
        prop_assert!(!err.contains("panicked"), "{}", err);
        prop_assert!(code.is_some(), "{}", err);
    }
}
