//! The gateway binary as a service: its configuration file, its option bounds, and a clean
//! stop on SIGTERM (the engaged case, with release frames on the bus, is a vcan0 test in
//! tests/tests/service.rs).

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

const EXAMPLE: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/tractor-gateway.toml");

/// Poll `cond` every 20 ms for at most `limit`.
fn wait_until(what: &str, limit: Duration, mut cond: impl FnMut() -> bool) {
    let end = Instant::now() + limit;
    while !cond() {
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Run the gateway to its end (at most 20 s); (exit code, stdout, stderr).
fn run(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_gateway"))
        .args(args)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn print_default_config_prints_the_example_file() {
    let (code, out, _) = run(&["--print-default-config"]);
    assert_eq!(code, Some(0));
    assert_eq!(out, std::fs::read_to_string(EXAMPLE).unwrap());
}

#[test]
fn the_example_configuration_runs_the_gateway() {
    let (code, _, err) = run(&[
        "--config",
        EXAMPLE,
        "--insecure",
        "--listen",
        "127.0.0.1:0",
        "--duration",
        "0.3",
    ]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("gateway stopped (--duration over)"), "{err}");
    assert!(err.contains("never engaged, nothing to release"), "{err}");
    assert!(err.contains("control period: p50"), "{err}");
}

#[test]
fn control_periods_outside_1_ms_to_1_s_are_refused_with_one_line() {
    for p in ["1e30", "0.0001", "NaN", "-0.01", "inf"] {
        let arg = format!("--period={p}");
        let (code, _, err) = run(&["--insecure", "--listen", "127.0.0.1:0", &arg]);
        assert_eq!(code, Some(2), "--period {p}: {err}");
        assert!(
            err.contains("--period = ") && err.contains("is outside [0.001, 1]"),
            "--period {p}: {err}"
        );
        assert_eq!(err.lines().count(), 1, "one line: {err}");
        assert!(!err.contains("panicked"), "--period {p}: {err}");
    }
    // From the configuration too, named as such.
    let dir = std::env::temp_dir().join(format!("gw-period-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("slow.toml");
    std::fs::write(&cfg, "control_period_s = 5.0\n").unwrap();
    let (code, _, err) = run(&[
        "--insecure",
        "--listen",
        "127.0.0.1:0",
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("control_period_s"), "{err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
}

#[test]
fn the_configured_period_holds_unless_period_is_given() {
    let dir = std::env::temp_dir().join(format!("gw-cfgp-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("p.toml");
    std::fs::write(&cfg, "control_period_s = 0.5\n").unwrap();
    let cfg = cfg.to_str().unwrap();
    let base = [
        "--insecure",
        "--listen",
        "127.0.0.1:0",
        "--duration",
        "0.2",
        "--config",
        cfg,
    ];
    let (code, _, err) = run(&base);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("control period 0.5 s"), "{err}");
    let mut with_flag = base.to_vec();
    with_flag.push("--period=0.25");
    let (code, _, err) = run(&with_flag);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("control period 0.25 s"), "{err}");
    // Without either: the default 10 ms.
    let (code, _, err) = run(&["--insecure", "--listen", "127.0.0.1:0", "--duration", "0.2"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("control period 0.01 s"), "{err}");
}

#[test]
fn sigterm_stops_a_silent_gateway_cleanly_with_its_summary() {
    let dir = std::env::temp_dir().join(format!("gw-term-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rec = dir.join("rec.log");
    let mut child = Command::new(env!("CARGO_BIN_EXE_gateway"))
        .args([
            "--insecure",
            "--listen",
            "127.0.0.1:0",
            "--record",
            rec.to_str().unwrap(),
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait (bounded) until its signal handlers stand: it logs the control period right after
    // installing them.
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let mut err = String::new();
    let end = Instant::now() + Duration::from_secs(20);
    loop {
        let line = rx
            .recv_timeout(end.saturating_duration_since(Instant::now()))
            .unwrap_or_else(|_| panic!("the gateway did not start: {err}"));
        err.push_str(&line);
        err.push('\n');
        if line.contains("control period") {
            break;
        }
    }
    // And until its address claim is on the (demo) bus: the recorder has its echo (it writes
    // each line out within 0.2 s).
    wait_until(
        "the claim's echo in the recorder",
        Duration::from_secs(20),
        || {
            std::fs::read_to_string(&rec)
                .unwrap_or_default()
                .lines()
                .any(|l| l.contains("18EEFF80#") && l.ends_with(" T"))
        },
    );
    let st = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(st.success());
    let end = Instant::now() + Duration::from_secs(20);
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < end, "the gateway ignored SIGTERM");
        std::thread::sleep(Duration::from_millis(20));
    };
    reader.join().unwrap();
    for line in rx.try_iter() {
        err.push_str(&line);
        err.push('\n');
    }
    assert_eq!(status.code(), Some(0), "{err}");
    assert!(err.contains("gateway stopped (SIGTERM)"), "{err}");
    // The recorder was flushed: the address claim it sent is in the log, marked T.
    let log = std::fs::read_to_string(&rec).unwrap();
    let records = dbc::candump::parse_log(&log).unwrap();
    assert!(
        records
            .iter()
            .any(|r| r.direction == Some(dbc::candump::Direction::Tx)
                && dbc::j1939::pgn_of(r.frame.id()) == 60928),
        "{log}"
    );
}

#[test]
fn a_refused_realtime_priority_warns_once_and_runs_normally() {
    // Unprivileged (as root: drop to nobody with setpriv, which has no CAP_SYS_NICE and an
    // RLIMIT_RTPRIO of 0), SCHED_FIFO is refused: one warning line, normal scheduling, exit 0.
    let gw = env!("CARGO_BIN_EXE_gateway");
    let args = [
        "--insecure",
        "--listen",
        "127.0.0.1:0",
        "--duration",
        "0.2",
        "--realtime-priority",
        "50",
    ];
    let root = nix::unistd::Uid::effective().is_root();
    let out = if root {
        Command::new("setpriv")
            .args([
                "--reuid=65534",
                "--regid=65534",
                "--clear-groups",
                "--inh-caps=-all",
                "--",
                gw,
            ])
            .args(args)
            .stdin(Stdio::null())
            .output()
            .expect("setpriv (util-linux)")
    } else {
        Command::new(gw)
            .args(args)
            .stdin(Stdio::null())
            .output()
            .unwrap()
    };
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let warnings: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("WARN") && l.contains("realtime priority 50 not permitted"))
        .collect();
    assert_eq!(warnings.len(), 1, "{err}");
    assert!(
        warnings[0].contains("running with normal scheduling"),
        "{err}"
    );
    assert!(
        err.contains("missed periods (realtime priority 50 not permitted"),
        "{err}"
    );
}
