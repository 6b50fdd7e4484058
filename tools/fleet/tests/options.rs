//! The fleet package's binaries on bad input (issue 27, as gateway/tests/options.rs for the
//! gateway): no option or configuration value makes `master-sim` or `supervisor` panic or
//! hang; a value outside its range is a one-line error naming it. Property tests drive the
//! real binaries; each case is built so that the binary stops at the first step after the
//! values under test (no key, a bad sender id, a bad zenoh mode, lockstep without a bus), and
//! with every value good the error is that step's: a bad value cannot slip through unchecked.
//! (The key files' refusals, mode, size and format, are tested with the other binaries'.)
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use proptest::prelude::*;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Longest a rejected invocation may take (a hang is a failure too).
const EXIT_WITHIN: Duration = Duration::from_secs(30);

fn run(bin: &str, args: &[&str]) -> (Option<i32>, String) {
    let mut child = Command::new(bin)
        .args(args)
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            return (status.code(), err);
        }
        if start.elapsed() > EXIT_WITHIN {
            child.kill().unwrap();
            child.wait().unwrap();
            panic!("{bin} {args:?} did not exit within {EXIT_WITHIN:?}");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("fleet-options-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A file with `text`, mode 0600, under a fresh name.
fn private_file(stem: &str, text: &[u8]) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let p = temp(&format!("{stem}-{n}"));
    std::fs::write(&p, text).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    p
}

fn key_file() -> PathBuf {
    let text = gateway::link::generate_key_file_contents(&[0x42; 32]).unwrap();
    private_file("link.key", text.as_bytes())
}

/// A valid login token file.
fn token_file() -> PathBuf {
    private_file("token", b"0123456789abcdefghijklmnop\n")
}

/// Non-zero exit, one line of error named after the binary, no panic.
fn one_line_error(bin: &str, code: Option<i32>, err: &str) -> Result<(), TestCaseError> {
    prop_assert!(!err.contains("panicked"), "{}", err);
    prop_assert!(code.is_some_and(|c| c != 0), "{:?} {}", code, err);
    prop_assert_eq!(err.trim_end().lines().count(), 1, "{}", err);
    prop_assert!(err.starts_with(&format!("{bin}: ")), "{}", err);
    Ok(())
}

fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|v| v.to_string()),
        (-1e7f64..2e10).prop_map(|v| v.to_string()),
        "[-+0-9.eEinfNa]{0,10}",
    ]
}

fn integer() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<u64>().prop_map(|v| v.to_string()),
        (0u64..200).prop_map(|v| v.to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        "[-+0-9xe]{0,8}",
    ]
}

fn in_range_f64(text: &str, lo: f64, hi: f64) -> bool {
    text.parse::<f64>()
        .is_ok_and(|v| v.is_finite() && v >= lo && v <= hi)
}

/// A sender id as the link's grammar allows it (1-16 of [A-Za-z0-9_-], `MAX_SENDER_LEN`).
fn sender_ok(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= gateway::link::auth::MAX_SENDER_LEN
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

fn sender_id() -> impl Strategy<Value = String> {
    prop_oneof![
        "[A-Za-z0-9_-]{1,16}",
        "[ -~]{0,40}",
        "[a-z]{17,24}",
        Just(String::new()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// master-sim: any --duration, --stop-at, --silent-from, --epoch (checked to [0, 1e6],
    /// [0, 1e7], [0, 1e7] and [0, 1e10] s), --first-seq, --realtime-priority; no key, so
    /// with every value good it stops at "no link key".
    #[test]
    fn master_sim_no_option_value_panics(
        duration in number(),
        stop_at in number(),
        silent_from in number(),
        epoch in number(),
        first_seq in integer(),
        prio in integer(),
    ) {
        let bin = env!("CARGO_BIN_EXE_master-sim");
        let args = [
            "follow".to_string(), format!("--duration={duration}"), format!("--stop-at={stop_at}"),
            format!("--silent-from={silent_from}"), format!("--epoch={epoch}"),
            format!("--first-seq={first_seq}"), format!("--realtime-priority={prio}"),
        ];
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, err) = run(bin, &argv);
        prop_assert!(!err.contains("panicked"), "{}", err);
        prop_assert!(code.is_some_and(|c| c != 0), "{:?} {}", code, err);
        let checks = [
            ("--duration", in_range_f64(&duration, 0.0, 1e6)),
            ("--stop-at", in_range_f64(&stop_at, 0.0, 1e7)),
            ("--silent-from", in_range_f64(&silent_from, 0.0, 1e7)),
            ("--epoch", in_range_f64(&epoch, 0.0, 1e10)),
            ("--first-seq", first_seq.parse::<u64>().is_ok()),
            ("--realtime-priority", prio.parse::<u64>().is_ok_and(|p| p <= 99)),
        ];
        if checks.iter().all(|(_, ok)| *ok) {
            prop_assert!(err.contains("no link key"), "all good, yet: {}", err);
            one_line_error("master-sim", code, &err)?;
        } else {
            let named = checks.iter().filter(|(_, ok)| !*ok).any(|(o, _)| err.contains(o));
            prop_assert!(named, "no bad option named: {}", err);
            prop_assert!(!err.contains("no link key"), "a bad option went unchecked: {}", err);
        }
    }

    /// master-sim: any --sender-id and --slave-id with a good key; lockstep without --iface
    /// stops it right after the link is set up.
    #[test]
    fn master_sim_no_sender_id_panics(sender in sender_id(), slave in sender_id()) {
        let bin = env!("CARGO_BIN_EXE_master-sim");
        let key = key_file();
        let args = [
            "follow".to_string(), "--key".into(), key.display().to_string(),
            format!("--sender-id={sender}"), format!("--slave-id={slave}"),
            "--clock=lockstep".into(),
        ];
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, err) = run(bin, &argv);
        one_line_error("master-sim", code, &err)?;
        if sender_ok(&sender) && sender_ok(&slave) && sender == slave {
            prop_assert!(err.contains("must differ from --slave-id"), "{}", err);
        } else if sender_ok(&sender) && sender_ok(&slave) {
            prop_assert!(err.contains("needs --iface"), "{}", err);
        } else {
            prop_assert!(err.contains("invalid sender id"), "{}", err);
        }
    }

    /// supervisor: any token file contents (printable, >= 16 characters after trimming, or
    /// refused naming the token file); a bad sender id stops it right after the token.
    #[test]
    fn supervisor_no_token_file_panics(token in prop_oneof![
        prop::collection::vec(any::<u8>(), 0..40),
        "[ -~]{10,30}\n?".prop_map(String::into_bytes),
    ]) {
        let bin = env!("CARGO_BIN_EXE_supervisor");
        let key = key_file();
        let token_path = private_file("token", &token);
        let args = [
            "--key".to_string(), key.display().to_string(), "--token-file".into(),
            token_path.display().to_string(), "--sender-id=bad id".into(),
            "--http=127.0.0.1:0".into(),
        ];
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, err) = run(bin, &argv);
        one_line_error("supervisor", code, &err)?;
        let good = std::str::from_utf8(&token).ok().map(str::trim).is_some_and(|t| {
            t.len() >= 16 && t.bytes().all(|b| (0x21..=0x7e).contains(&b))
        });
        if good {
            prop_assert!(err.contains("invalid sender id"), "{}", err);
        } else {
            prop_assert!(!err.contains("invalid sender id"), "a bad token was taken: {}", err);
        }
    }

    /// supervisor: any --sender-id, --http, --bind, --log; a bad zenoh mode stops it before
    /// any network.
    #[test]
    fn supervisor_no_option_value_panics(
        sender in sender_id(),
        http in prop_oneof!["127\\.0\\.0\\.1:[0-9]{1,6}", "[0-9.:\\[\\]a-z]{0,16}"],
        bind in prop_oneof!["0\\.0\\.0\\.0:[0-9]{1,6}", "[0-9.:a-z]{0,16}"],
        log in "[a-z=,:]{0,12}",
    ) {
        let bin = env!("CARGO_BIN_EXE_supervisor");
        let (key, token) = (key_file(), token_file());
        let args = [
            "--key".to_string(), key.display().to_string(), "--token-file".into(),
            token.display().to_string(), format!("--sender-id={sender}"),
            format!("--http={http}"), format!("--bind={bind}"), format!("--log={log}"),
            "--zenoh-mode=neither".into(),
        ];
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, err) = run(bin, &argv);
        prop_assert!(!err.contains("panicked"), "{}", err);
        prop_assert!(code.is_some_and(|c| c != 0), "{:?} {}", code, err);
        let addrs_ok = http.parse::<std::net::SocketAddr>().is_ok()
            && bind.parse::<std::net::SocketAddr>().is_ok();
        let log_ok = dbc::log_filter::choose(&log, None).is_ok();
        if !addrs_ok {
            prop_assert!(err.contains("--http") || err.contains("--bind"), "{}", err);
        } else if !log_ok {
            prop_assert_eq!(code, Some(2), "{}", err);
            one_line_error("supervisor", code, &err)?;
        } else {
            // Past the log filter: the sender id, then the zenoh mode, are judged in order.
            if sender_ok(&sender) {
                prop_assert!(err.contains("zenoh mode \"neither\""), "{}", err);
            } else {
                prop_assert!(err.contains("invalid sender id"), "{}", err);
            }
            one_line_error("supervisor", code, &err)?;
        }
    }
}
