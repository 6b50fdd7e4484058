//! The tools package's binaries on bad input (issue 27, as gateway/tests/options.rs for the
//! gateway): no option or configuration value makes `scenario`, `fleet-sim` or `decode` panic
//! or hang; a value outside its range is a one-line error naming the option and the value.
//! Property tests drive the real binaries with arbitrary values; the binaries check every
//! option before they load or open anything, so each case stops at the first later step
//! (a scenario name that does not exist), and in range the error is that later step's.
//! Scenario files (the configuration of `scenario`, `master-sim` and `fleet-sim`) are loaded
//! in process with arbitrary values: a typed error or a scenario that validates, never a panic.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use proptest::prelude::*;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use tools::fleet_runner::FleetScenario;
use tools::scenario::Scenario;

/// Longest a rejected invocation may take (a hang is a failure too).
const EXIT_WITHIN: Duration = Duration::from_secs(30);

/// Run `bin` with `args`; its exit code and stderr. Panics if it outlives [`EXIT_WITHIN`].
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

/// A non-zero exit with one line of error, named after the binary, without a panic.
fn one_line_error(bin: &str, code: Option<i32>, err: &str) -> Result<(), TestCaseError> {
    prop_assert!(!err.contains("panicked"), "{}", err);
    prop_assert!(code.is_some_and(|c| c != 0), "{:?} {}", code, err);
    prop_assert_eq!(err.trim_end().lines().count(), 1, "{}", err);
    prop_assert!(err.starts_with(&format!("{bin}: ")), "{}", err);
    Ok(())
}

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("tools-options-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A number as text: any f64 (NaN, infinities, subnormals, huge), or a short string of
/// number-like characters (most do not parse).
fn number() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|v| v.to_string()),
        (-1e7f64..1e7).prop_map(|v| v.to_string()),
        "[-+0-9.eEinfNa]{0,10}",
    ]
}

/// An integer as text: any u64 or i64, or number-like characters.
fn integer() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<u64>().prop_map(|v| v.to_string()),
        (0u64..3000).prop_map(|v| v.to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        "[-+0-9xe]{0,8}",
    ]
}

/// The option's value as the binary's check reads it: `Some` inside [lo, hi], `None` outside
/// (or unparsable, which clap refuses before the check).
fn in_range_f64(text: &str, lo: f64, hi: f64) -> Option<bool> {
    let v: f64 = text.parse().ok()?;
    Some(v.is_finite() && v >= lo && v <= hi)
}

fn in_range_u64(text: &str, lo: u64, hi: u64) -> Option<bool> {
    let v: u64 = text.parse().ok()?;
    Some((lo..=hi).contains(&v))
}

/// Whether the error names `option`: an unparsable value (clap) or one out of range (ours).
fn names(err: &str, option: &str) -> bool {
    err.contains(option)
}

const NO_SCENARIO: &str = "no-such-scenario-issue-27";

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// `scenario`: any --runs, --seconds, --rounds, --threads, --slaves, --seed. Each value
    /// outside its range (or not a number) is refused naming its option; with all in range
    /// the run gets as far as the scenario, which does not exist.
    #[test]
    fn scenario_no_option_value_panics(
        runs in integer(),
        seconds in number(),
        rounds in integer(),
        threads in integer(),
        slaves in prop::collection::vec(integer(), 1..4),
        seed in integer(),
    ) {
        let bin = env!("CARGO_BIN_EXE_scenario");
        let slaves_arg = slaves.join(",");
        let args = [
            NO_SCENARIO.to_string(), format!("--runs={runs}"), format!("--seconds={seconds}"),
            format!("--rounds={rounds}"), format!("--threads={threads}"),
            format!("--slaves={slaves_arg}"), format!("--seed={seed}"), "--no-plots".into(),
            "--out".into(), temp("scenario-out").to_str().unwrap().to_string(),
        ];
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, err) = run(bin, &argv);
        prop_assert!(!err.contains("panicked"), "{}", err);
        prop_assert!(code.is_some_and(|c| c != 0), "{:?} {}", code, err);
        let checks = [
            ("--runs", in_range_u64(&runs, 1, 10_000_000)),
            ("--seconds", in_range_f64(&seconds, 0.01, 1e5)),
            ("--rounds", in_range_u64(&rounds, 1, 1000)),
            ("--threads", in_range_u64(&threads, 0, 1024)),
            ("--seed", in_range_u64(&seed, 0, u64::MAX)),
        ];
        let slaves_ok = slaves.iter().map(|s| in_range_u64(s, 1, 1024)).collect::<Vec<_>>();
        let all_ok = checks.iter().all(|(_, ok)| *ok == Some(true))
            && slaves_ok.iter().all(|ok| *ok == Some(true));
        if all_ok {
            prop_assert!(err.contains("no scenario"), "all in range, yet: {}", err);
            one_line_error("scenario", code, &err)?;
        } else {
            // The first bad value clap meets, or ours: either way an option is named.
            let named = checks.iter().filter(|(_, ok)| *ok != Some(true)).any(|(o, _)| names(&err, o))
                || (slaves_ok.iter().any(|ok| *ok != Some(true)) && names(&err, "--slaves"));
            prop_assert!(named, "no bad option named: {}", err);
            prop_assert!(!err.contains("no scenario"), "a bad option went unchecked: {}", err);
        }
    }

    /// `fleet-sim`: any --duration, --epoch, --lane, --realtime-priority. Out of range or not
    /// IFACE=ADDR: refused naming the option; all good: as far as the scenario.
    #[test]
    fn fleet_sim_no_option_value_panics(
        duration in number(),
        epoch in number(),
        lanes in prop::collection::vec(
            prop_oneof![
                "nocan[0-9]{1,2}=127\\.0\\.0\\.1:[0-9]{1,5}",
                "[a-z0-9/ =:.]{0,20}",
                "[a-z]{16,20}=127\\.0\\.0\\.1:1",
            ],
            0..4,
        ),
        prio in integer(),
    ) {
        let bin = env!("CARGO_BIN_EXE_fleet-sim");
        let mut args = vec![
            NO_SCENARIO.to_string(), format!("--duration={duration}"), format!("--epoch={epoch}"),
            format!("--realtime-priority={prio}"),
        ];
        for l in &lanes {
            args.push(format!("--lane={l}"));
        }
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, err) = run(bin, &argv);
        prop_assert!(!err.contains("panicked"), "{}", err);
        prop_assert!(code.is_some_and(|c| c != 0), "{:?} {}", code, err);
        let lane_ok = |l: &str| {
            l.split_once('=').is_some_and(|(i, a)| {
                !i.is_empty() && i.len() <= 15 && !i.contains(['/', ' '])
                    && a.parse::<std::net::SocketAddr>().is_ok()
            })
        };
        let checks = [
            ("--duration", in_range_f64(&duration, 0.0, 1e6)),
            ("--epoch", in_range_f64(&epoch, 0.0, 1e10)),
            ("--realtime-priority", in_range_u64(&prio, 0, 99)),
        ];
        let lanes_ok = lanes.iter().all(|l| lane_ok(l));
        if checks.iter().all(|(_, ok)| *ok == Some(true)) && lanes_ok {
            prop_assert!(err.contains("fleet scenario") || err.contains(NO_SCENARIO), "all in range, yet: {}", err);
            one_line_error("fleet-sim", code, &err)?;
        } else {
            let named = checks.iter().filter(|(_, ok)| *ok != Some(true)).any(|(o, _)| names(&err, o))
                || (!lanes_ok && names(&err, "--lane"));
            prop_assert!(named, "no bad option named: {}", err);
        }
    }

    /// `decode`: any --bitrate and --only, any bytes in the log, any text as a --dbc file:
    /// never a panic, always an exit; a bitrate outside [1e3, 1e7] bit/s is refused naming it.
    #[test]
    fn decode_no_option_or_input_panics(
        bitrate in number(),
        only in "[A-Za-z0-9_ ]{0,8}",
        log in prop::collection::vec(any::<u8>(), 0..400),
        dbc in prop_oneof![
            Just(None),
            "[ -~\n]{0,200}".prop_map(Some),
            Just(Some("VERSION \"\"\nBO_ 2364540158 EEC1: 8 Vector__XXX\n SG_ X : 0|99@1+ (1,0) [0|0] \"\" Vector__XXX\n".to_string())),
        ],
    ) {
        let bin = env!("CARGO_BIN_EXE_decode");
        static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let log_path = temp(&format!("decode-{n}.log"));
        std::fs::write(&log_path, &log).unwrap();
        let mut args = vec![
            log_path.to_str().unwrap().to_string(), "--summary".into(),
            format!("--bitrate={bitrate}"), format!("--only={only}"),
        ];
        if let Some(text) = &dbc {
            let p = temp(&format!("decode-{n}.dbc"));
            std::fs::write(&p, text).unwrap();
            args.push("--dbc".into());
            args.push(p.to_str().unwrap().to_string());
        }
        let argv: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, err) = run(bin, &argv);
        prop_assert!(!err.contains("panicked"), "{}", err);
        prop_assert!(code.is_some(), "killed by a signal: {}", err);
        match in_range_f64(&bitrate, 1e3, 1e7) {
            Some(true) => prop_assert!(!names(&err, "--bitrate"), "{}", err),
            _ => {
                prop_assert!(names(&err, "--bitrate"), "bitrate {:?} accepted: {}", bitrate, err);
                prop_assert!(code.is_some_and(|c| c != 0), "{}", err);
            }
        }
    }
}

/// A scenario file: `base` with the value of `key` (a `key = value` line) replaced by `value`.
fn with_value(base: &str, key: &str, value: &str) -> String {
    base.lines()
        .map(|l| {
            if l.trim_start().starts_with(&format!("{key} =")) {
                format!("{key} = {value}")
            } else {
                l.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// A TOML value: a float (any, as TOML writes it), an integer, a string, a bool, an array.
fn toml_value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<f64>().prop_map(|v| {
            if v.is_nan() {
                "nan".to_string()
            } else if v.is_infinite() {
                if v > 0.0 { "inf" } else { "-inf" }.to_string()
            } else {
                format!("{v:?}")
            }
        }),
        any::<i64>().prop_map(|v| v.to_string()),
        (-1e6f64..1e6).prop_map(|v| format!("{v:?}")),
        "\"[a-z]{0,6}\"",
        Just("true".to_string()),
        Just("[]".to_string()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Every numeric key of every built-in pair scenario, given any value: `Scenario::load`
    /// returns a scenario that validates, or an error naming the file; never a panic.
    #[test]
    fn scenario_file_values_never_panic(
        which in 0usize..tools::scenario::BUILTIN.len(),
        line in any::<prop::sample::Index>(),
        value in toml_value(),
    ) {
        let (name, base) = tools::scenario::BUILTIN[which];
        let keys: Vec<&str> = base
            .lines()
            .filter_map(|l| l.split_once(" = ").map(|(k, _)| k.trim()))
            .filter(|k| !k.is_empty() && !k.starts_with('#'))
            .collect();
        prop_assume!(!keys.is_empty());
        let key = keys[line.index(keys.len())];
        let text = with_value(base, key, &value);
        static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let p = temp(&format!("{name}-{n}.toml"));
        std::fs::write(&p, &text).unwrap();
        match Scenario::load(p.to_str().unwrap()) {
            Ok(sc) => prop_assert!(sc.validate().is_ok(), "{key} = {value}: loaded but invalid"),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    /// The same for the fleet's scenarios (`FleetScenario::load`).
    #[test]
    fn fleet_scenario_file_values_never_panic(
        which in 0usize..tools::fleet_runner::BUILTIN_FLEET.len(),
        line in any::<prop::sample::Index>(),
        value in toml_value(),
    ) {
        let (name, base) = tools::fleet_runner::BUILTIN_FLEET[which];
        let keys: Vec<&str> = base
            .lines()
            .filter_map(|l| l.split_once(" = ").map(|(k, _)| k.trim()))
            .filter(|k| !k.is_empty() && !k.starts_with('#'))
            .collect();
        prop_assume!(!keys.is_empty());
        let key = keys[line.index(keys.len())];
        let text = with_value(base, key, &value);
        static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let p = temp(&format!("{name}-{n}.toml"));
        std::fs::write(&p, &text).unwrap();
        match FleetScenario::load(p.to_str().unwrap()) {
            Ok(sc) => prop_assert!(sc.validate().is_ok(), "{key} = {value}: loaded but invalid"),
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}

#[test]
fn out_of_range_options_are_one_line_errors() {
    let scenario = env!("CARGO_BIN_EXE_scenario");
    for (args, needle) in [
        (
            vec![NO_SCENARIO, "--runs", "0"],
            "--runs = 0 is outside [1, 10000000]",
        ),
        (vec![NO_SCENARIO, "--seconds", "NaN"], "--seconds = NaN"),
        (vec![NO_SCENARIO, "--seconds", "1e300"], "--seconds"),
        (vec![NO_SCENARIO, "--rounds", "0"], "--rounds = 0"),
        (
            vec![NO_SCENARIO, "--threads", "100000"],
            "--threads = 100000",
        ),
        (vec![NO_SCENARIO, "--slaves", "0"], "--slaves = 0"),
        (vec![NO_SCENARIO, "--slaves", "5000"], "--slaves = 5000"),
    ] {
        let (code, err) = run(scenario, &args);
        one_line_error("scenario", code, &err).unwrap();
        assert!(err.contains(needle), "{needle:?} not in {err}");
    }
    let fleet = env!("CARGO_BIN_EXE_fleet-sim");
    for (args, needle) in [
        (vec![NO_SCENARIO, "--duration", "inf"], "--duration = inf"),
        (vec![NO_SCENARIO, "--epoch=-1"], "--epoch = -1"),
        (vec![NO_SCENARIO, "--lane", "vcan0"], "not IFACE=ADDR"),
        (
            vec![NO_SCENARIO, "--lane", "averyveryverylongname=127.0.0.1:1"],
            "is no interface name",
        ),
        (vec![NO_SCENARIO, "--lane", "vcan0=nowhere"], "--lane"),
    ] {
        let (code, err) = run(fleet, &args);
        one_line_error("fleet-sim", code, &err).unwrap();
        assert!(err.contains(needle), "{needle:?} not in {err}");
    }
    let decode = env!("CARGO_BIN_EXE_decode");
    for rate in ["0", "-250000", "NaN", "inf", "1e30"] {
        let arg = format!("--bitrate={rate}");
        let (code, err) = run(decode, &["-", &arg]);
        one_line_error("decode", code, &err).unwrap();
        assert!(err.contains("--bitrate"), "{err}");
    }
}
