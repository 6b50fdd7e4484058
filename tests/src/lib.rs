//! End-to-end test helpers: find the programs, start them as processes on vcan0 (killed when
//! the guard drops), wait with bounds, capture the bus with candump, and produce the in-process
//! reference CSVs of `tools::runner::run_embedded` for bit-for-bit comparison.
//!
//! The tests need a real vcan0: run them through `tools/vcan-suite` (natively where the host has
//! CAN, otherwise in a QEMU guest via `tools/vcan-run`).

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)] // test support: fail loudly

use dbc::Frame;
use gateway::config::{FollowLaw, GatewayConfig};
use gateway::link::Key;
use gateway::lockstep::trace_csv;
use plant_vcan::lockstep::truth_csv;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Mutex, MutexGuard};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tools::master::master_csv;
pub use tools::processes::{can_receivers, first_difference, law_arg, tail, udp_bound};
use tools::runner::{RunOptions, RunOutput, gateway_config, run_embedded};
use tools::scenario::Scenario;

pub mod fleet;
pub mod stall_probe;

/// The interface every test uses.
pub const IFACE: &str = "vcan0";

/// Seconds since the Unix epoch (the time base of candump's timestamps).
pub fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// An environment knob of the suite weakened a check of `test`: say what, on stdout and
/// stderr, in a `WEAKENED` line that tools/vcan-suite repeats in its summary.
pub fn weakened(test: &str, what: &str) {
    println!("WEAKENED {test}: {what}");
    eprintln!("WEAKENED {test}: {what}");
}

/// Fail (never skip) unless vcan0 exists.
pub fn require_vcan0() {
    if !Path::new("/sys/class/net").join(IFACE).exists() {
        panic!(
            "{IFACE} does not exist on this machine: the end-to-end tests need a real SocketCAN vcan0. \
             Run them through `tools/vcan-suite` (it uses vcan0 natively where the kernel has CAN, \
             otherwise boots a QEMU guest with tools/vcan-run)."
        );
    }
}

static BUS: Mutex<()> = Mutex::new(());

/// Every test owns vcan0 alone: take this first (a failed test does not poison the others).
pub fn bus_lock() -> MutexGuard<'static, ()> {
    require_vcan0();
    BUS.lock().unwrap_or_else(|e| e.into_inner())
}

/// Where gateway, plant-vcan, master-sim and keygen live: `TRACTOR_BIN_DIR`, else the
/// `target/<profile>/` directory above this test executable (`target/<profile>/deps/`).
pub fn bin_dir() -> PathBuf {
    if let Some(d) = std::env::var_os("TRACTOR_BIN_DIR") {
        return PathBuf::from(d);
    }
    let exe = std::env::current_exe().expect("current_exe");
    exe.parent()
        .and_then(Path::parent)
        .map(Path::to_path_buf)
        .expect("test executable has no target/<profile>/deps parent")
}

/// The path of program `name`, which must exist.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.is_file(),
        "{} not found (set TRACTOR_BIN_DIR, or build with `cargo build --release -p gateway -p plant-vcan -p tools`; tools/vcan-suite does both)",
        p.display()
    );
    p
}

/// A fresh, empty directory for one test's files.
pub fn work_dir(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("vcan-tests-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create work dir");
    d
}

/// A fresh link key made with the keygen binary.
pub fn make_key(dir: &Path) -> PathBuf {
    let path = dir.join("link.key");
    let out = Command::new(bin("keygen"))
        .arg("--out")
        .arg(&path)
        .arg("--force")
        .output()
        .expect("run keygen");
    assert!(
        out.status.success(),
        "keygen failed: {}: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    path
}

/// A child process, killed (SIGKILL) and reaped when dropped. Its stdout and stderr go to
/// `<dir>/<name>.out` and `<dir>/<name>.err`.
#[derive(Debug)]
pub struct Proc {
    /// Short name for messages.
    pub name: String,
    child: Child,
    status: Option<ExitStatus>,
    /// Its stdout file.
    pub out: PathBuf,
    /// Its stderr file.
    pub err: PathBuf,
}

impl Proc {
    /// Start `cmd` with `args`.
    pub fn spawn<S: AsRef<std::ffi::OsStr>>(
        name: &str,
        dir: &Path,
        program: &Path,
        args: &[S],
    ) -> Proc {
        let out = dir.join(format!("{name}.out"));
        let err = dir.join(format!("{name}.err"));
        let child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(File::create(&out).expect("stdout file"))
            .stderr(File::create(&err).expect("stderr file"))
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name} ({}): {e}", program.display()));
        Proc {
            name: name.to_string(),
            child,
            status: None,
            out,
            err,
        }
    }

    /// Process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Exit status if it has ended.
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    /// Still running?
    pub fn running(&mut self) -> bool {
        self.try_status().is_none()
    }

    /// Wait at most `limit` for the exit; `None` if still running then.
    pub fn wait_for(&mut self, limit: Duration) -> Option<ExitStatus> {
        let end = Instant::now() + limit;
        loop {
            if let Some(s) = self.try_status() {
                return Some(s);
            }
            if Instant::now() >= end {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Wait at most `limit` and require exit status 0 (the stderr tail goes into the failure).
    pub fn expect_success(&mut self, limit: Duration) {
        match self.wait_for(limit) {
            Some(s) if s.success() => {}
            Some(s) => panic!(
                "{} failed ({s}); stderr:\n{}",
                self.name,
                tail(&self.stderr(), 40)
            ),
            None => panic!(
                "{} still running after {limit:?}; stderr:\n{}",
                self.name,
                tail(&self.stderr(), 40)
            ),
        }
    }

    /// SIGKILL now; returns the Unix time just before the signal.
    pub fn kill(&mut self) -> f64 {
        let t = unix_now();
        let _ = self.child.kill();
        let _ = self.wait_for(Duration::from_secs(5));
        t
    }

    /// SIGTERM (lets candump flush its output) and wait at most `limit`, then SIGKILL.
    pub fn terminate(&mut self, limit: Duration) {
        if self.running() {
            let _ = Command::new("kill")
                .arg("-TERM")
                .arg(self.pid().to_string())
                .status();
            if self.wait_for(limit).is_none() {
                self.kill();
            }
        }
    }

    /// Its stderr so far.
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(&self.err).unwrap_or_default()
    }

    /// Its stdout so far.
    pub fn stdout(&self) -> String {
        std::fs::read_to_string(&self.out).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.running() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

/// Poll `cond` every 10 ms for at most `limit`; panic with `what` on timeout.
pub fn wait_until(what: &str, limit: Duration, mut cond: impl FnMut() -> bool) {
    let end = Instant::now() + limit;
    while !cond() {
        assert!(
            Instant::now() < end,
            "timed out after {limit:?} waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Wait until `n` more receive-all sockets are bound to vcan0 than `base`.
pub fn wait_can_receivers(base: usize, n: usize, what: &str) {
    wait_until(
        &format!("{what} to open {IFACE}"),
        Duration::from_secs(20),
        || can_receivers(IFACE) >= base + n,
    );
}

/// A UDP port on 127.0.0.1 that nobody uses now.
pub fn free_udp_port() -> u16 {
    tools::processes::free_udp_port().expect("free UDP port")
}

/// The gateway configuration `run_embedded` uses for `sc`, as the TOML the gateway reads.
pub fn gateway_config_toml(sc: &Scenario, law: FollowLaw) -> String {
    toml::to_string(&gateway_config(sc, &GatewayConfig::default(), law)).expect("config to TOML")
}

/// The CSVs of one lockstep run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunCsvs {
    /// plant-vcan's truth (`plant_vcan::lockstep::truth_csv`).
    pub plant: String,
    /// The gateway's control trace (`gateway::lockstep::trace_csv`).
    pub gateway: String,
    /// The master's truth (`tools::master::master_csv`).
    pub master: String,
}

/// The three CSVs of an in-process run.
pub fn csvs_of(out: &RunOutput) -> RunCsvs {
    RunCsvs {
        plant: truth_csv(&out.plant),
        gateway: trace_csv(&out.gateway),
        master: master_csv(&out.master),
    }
}

/// The in-process reference run: `run_embedded` with the same key and law.
pub fn reference(sc: &Scenario, law: FollowLaw, key_file: &Path) -> RunOutput {
    let key = Key::load(key_file).expect("load key");
    let opts = RunOptions {
        law,
        key: Some(key),
        ..RunOptions::default()
    };
    run_embedded(sc, &opts).expect("run_embedded")
}

/// Start arguments of plant-vcan on vcan0 for scenario `sc`.
pub fn plant_args(sc: &Scenario, clock: &str, truth: &Path) -> Vec<String> {
    tools::processes::plant_args(sc, IFACE, clock, truth)
}

/// The processes of one closed loop.
#[derive(Debug)]
pub struct Loop {
    /// plant-vcan.
    pub plant: Proc,
    /// Unix time just before plant-vcan started (its realtime truth times count from about then).
    pub plant_started: f64,
    /// gateway.
    pub gateway: Proc,
    /// master-sim (None once killed and dropped).
    pub master: Option<Proc>,
    /// The gateway's UDP port.
    pub port: u16,
    /// Unix time just before the gateway started (the shared time base of the master).
    pub epoch: f64,
    /// Files.
    pub dir: PathBuf,
    /// Key file.
    pub key: PathBuf,
    /// Scenario name.
    pub scenario: String,
}

/// Start plant-vcan and the gateway (both open vcan0 and the UDP port before this returns).
pub fn start_plant_and_gateway(
    dir: &Path,
    scenario: &str,
    law: FollowLaw,
    clock: &str,
    key: &Path,
    extra_gateway: &[String],
    duration: Option<f64>,
) -> Loop {
    start_plant_and_gateway_with(dir, scenario, law, clock, key, &[], extra_gateway, duration)
}

/// As [`start_plant_and_gateway`], with extra plant-vcan arguments (fault flags).
#[allow(clippy::too_many_arguments)]
pub fn start_plant_and_gateway_with(
    dir: &Path,
    scenario: &str,
    law: FollowLaw,
    clock: &str,
    key: &Path,
    extra_plant: &[String],
    extra_gateway: &[String],
    duration: Option<f64>,
) -> Loop {
    let mut sc = Scenario::load(scenario).expect("scenario");
    if let Some(d) = duration {
        sc.duration_s = d;
    }
    let cfg_path = dir.join("gateway.toml");
    std::fs::write(&cfg_path, gateway_config_toml(&sc, law)).expect("write gateway config");
    let base = can_receivers(IFACE);
    let mut pargs = plant_args(&sc, clock, &dir.join("plant-truth.csv"));
    pargs.extend_from_slice(extra_plant);
    if clock == "realtime" {
        pargs.push(format!(
            "--duration={}",
            sc.command_at_s + sc.duration_s + 3.0
        ));
    }
    let plant_started = unix_now();
    let plant = Proc::spawn("plant-vcan", dir, &bin("plant-vcan"), &pargs);
    wait_can_receivers(base, 1, "plant-vcan");
    let port = free_udp_port();
    let mut gargs: Vec<String> = vec![
        "--iface".into(),
        IFACE.into(),
        format!("--listen=127.0.0.1:{port}"),
        "--key".into(),
        key.display().to_string(),
        "--clock".into(),
        clock.into(),
        "--controller".into(),
        law_arg(law).into(),
        "--config".into(),
        cfg_path.display().to_string(),
        format!("--period={}", sc.dt_s),
    ];
    if clock == "lockstep" {
        gargs.push("--trace".into());
        gargs.push(dir.join("gateway-trace.csv").display().to_string());
    }
    gargs.extend_from_slice(extra_gateway);
    let epoch = unix_now();
    let gateway = Proc::spawn("gateway", dir, &bin("gateway"), &gargs);
    wait_can_receivers(base, 2, "the gateway");
    wait_until("the gateway's UDP socket", Duration::from_secs(20), || {
        udp_bound(port)
    });
    Loop {
        plant,
        plant_started,
        gateway,
        master: None,
        port,
        epoch,
        dir: dir.to_path_buf(),
        key: key.to_path_buf(),
        scenario: scenario.to_string(),
    }
}

impl Loop {
    /// Start master-sim with `clock` and extra arguments.
    pub fn start_master(&mut self, name: &str, clock: &str, extra: &[String]) {
        let mut a: Vec<String> = vec![
            self.scenario.clone(),
            format!("--target=127.0.0.1:{}", self.port),
            "--key".into(),
            self.key.display().to_string(),
            "--clock".into(),
            clock.into(),
            "--iface".into(),
            IFACE.into(),
            "--config".into(),
            self.dir.join("gateway.toml").display().to_string(),
        ];
        if clock == "realtime" {
            a.push(format!("--epoch={}", self.epoch));
        }
        a.extend_from_slice(extra);
        self.master = Some(Proc::spawn(name, &self.dir, &bin("master-sim"), &a));
    }

    /// The master, which must have been started.
    pub fn master(&mut self) -> &mut Proc {
        self.master.as_mut().expect("master-sim started")
    }
}

/// Run `scenario` in lockstep as three processes; returns their CSVs, their stderr (plant,
/// gateway, master-sim, one after the other) and the key file.
pub fn run_lockstep_processes(
    test: &str,
    scenario: &str,
    law: FollowLaw,
    duration: Option<f64>,
) -> (RunCsvs, String, PathBuf) {
    let dir = work_dir(test);
    let key = make_key(&dir);
    let mut lp = start_plant_and_gateway(&dir, scenario, law, "lockstep", &key, &[], duration);
    let mut extra = vec![
        "--truth".to_string(),
        dir.join("master-truth.csv").display().to_string(),
    ];
    if let Some(d) = duration {
        extra.push(format!("--duration={d}"));
    }
    lp.start_master("master-sim", "lockstep", &extra);
    lp.master().expect_success(Duration::from_secs(900));
    lp.gateway.expect_success(Duration::from_secs(30));
    lp.plant.expect_success(Duration::from_secs(30));
    let read =
        |f: &str| std::fs::read_to_string(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
    let csvs = RunCsvs {
        plant: read("plant-truth.csv"),
        gateway: read("gateway-trace.csv"),
        master: read("master-truth.csv"),
    };
    let err = format!(
        "{}{}{}",
        lp.plant.stderr(),
        lp.gateway.stderr(),
        lp.master().stderr()
    );
    (csvs, err, key)
}

/// A running `candump -L` capture of vcan0.
#[derive(Debug)]
pub struct Capture {
    proc: Proc,
    path: PathBuf,
}

impl Capture {
    /// Start candump and return once its socket is bound to vcan0 (frames sent from then on are
    /// in the capture). Each capture in `dir` gets its own file (`candump.out`, `candump-2.out`,
    /// ...): two candumps writing one file overwrite each other's lines.
    pub fn start(dir: &Path) -> Capture {
        Self::start_on(dir, IFACE)
    }

    /// [`Self::start`] on `iface` (a fleet's other buses).
    pub fn start_on(dir: &Path, iface: &str) -> Capture {
        let name = (1..)
            .map(|n| {
                if n == 1 {
                    "candump".to_string()
                } else {
                    format!("candump-{n}")
                }
            })
            .find(|n| !dir.join(format!("{n}.out")).exists())
            .expect("a free capture file name");
        let base = can_receivers(iface);
        let proc = Proc::spawn(
            &name,
            dir,
            Path::new("candump"),
            &["-L", "-D", "-r", "4194304", iface],
        );
        let path = proc.out.clone();
        let mut c = Capture { proc, path };
        wait_until(
            &format!("candump to open {iface}"),
            Duration::from_secs(20),
            || {
                assert!(c.proc.running(), "candump exited: {}", c.proc.stderr());
                can_receivers(iface) > base
            },
        );
        c
    }

    /// The capture so far (what candump has flushed to its file), parsed as [`parse_capture`]
    /// does: an unterminated last line is still being written and is left out.
    pub fn frames_so_far(&self) -> (Vec<(f64, Frame)>, Vec<String>) {
        parse_capture(&std::fs::read_to_string(&self.path).unwrap_or_default())
    }

    /// Poll the capture every 50 ms until `cond` holds for the frames so far; returns them.
    /// Panics with `what` after `limit` (or if candump has died).
    pub fn wait_for(
        &mut self,
        what: &str,
        limit: Duration,
        mut cond: impl FnMut(&[(f64, Frame)]) -> bool,
    ) -> Vec<(f64, Frame)> {
        let end = Instant::now() + limit;
        loop {
            let (frames, _) = self.frames_so_far();
            if cond(&frames) {
                return frames;
            }
            assert!(
                self.proc.running(),
                "candump exited while waiting for {what}: {}",
                self.proc.stderr()
            );
            assert!(
                Instant::now() < end,
                "timed out after {limit:?} waiting for {what} in the capture ({} frames so far)",
                frames.len()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// Stop candump (SIGTERM: it flushes) and parse the capture: (Unix time, frame). Every
    /// line must parse, except a torn (unterminated) last line (see [`parse_capture`]).
    pub fn stop(self) -> Vec<(f64, Frame)> {
        let (frames, bad) = self.stop_lenient();
        assert!(
            bad.is_empty(),
            "{} capture lines do not parse, e.g. {:?}",
            bad.len(),
            &bad[..bad.len().min(5)]
        );
        frames
    }

    /// Stop candump and parse what parses; also returns the lines that do not.
    pub fn stop_lenient(mut self) -> (Vec<(f64, Frame)>, Vec<String>) {
        std::thread::sleep(Duration::from_millis(200));
        self.proc.terminate(Duration::from_secs(5));
        let text = std::fs::read_to_string(&self.path).expect("read capture");
        parse_capture(&text)
    }
}

/// Parse a `candump -L` capture: (Unix time, frame) of every line that parses, and the lines
/// that do not. A last line without its newline is torn (candump was stopped, or has not yet
/// flushed, in the middle of it): it is skipped whether or not it parses, as a cut data field
/// can still parse as a shorter frame. Every other line counts.
pub fn parse_capture(text: &str) -> (Vec<(f64, Frame)>, Vec<String>) {
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    let mut frames = Vec::new();
    let mut bad = Vec::new();
    for (i, line) in complete.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match dbc::candump::parse_record(i + 1, line) {
            Ok(r) => frames.push((r.time_s, r.frame)),
            Err(e) => bad.push(format!("line {}: {line:?}: {e}", i + 1)),
        }
    }
    (frames, bad)
}

/// PGN and source address of an extended frame.
pub fn pgn_sa(f: &Frame) -> Option<(u32, u8)> {
    f.is_extended()
        .then(|| (dbc::j1939::pgn_of(f.id()), dbc::j1939::source_of(f.id())))
}

/// The standard rate of every message on the bus, per s (J1939-71, ISO 11783-7, NMEA 2000).
pub const STANDARD_RATES: [(&str, f64); 11] = [
    ("TSC1", 100.0),
    ("TC1", 20.0),
    ("AGSC", 10.0),
    ("EEC1", 50.0),
    ("ETC2", 10.0),
    ("AGMI", 10.0),
    ("WBSD", 10.0),
    ("GBSD", 10.0),
    ("PositionRapid", 10.0),
    ("VesselHeading", 10.0),
    ("CogSogRapid", 4.0),
];

/// The rate of each standard message among `frames` in [w0, w1), printed as
/// `label: NAME x/s`; returns the ones more than 20 % off their standard rate.
pub fn rates_off_standard(label: &str, frames: &[(f64, Frame)], w0: f64, w1: f64) -> Vec<String> {
    rates_off_standard_running(label, frames, w0, w1, 0.0)
}

/// [`rates_off_standard`] over the time the guest ran: `stalled_s` of the window, when the
/// whole guest was stopped by its host ([`stall_probe`]), do not count.
pub fn rates_off_standard_running(
    label: &str,
    frames: &[(f64, Frame)],
    w0: f64,
    w1: f64,
    stalled_s: f64,
) -> Vec<String> {
    let running_s = (w1 - w0 - stalled_s).max(1e-9);
    let mut counts: std::collections::BTreeMap<&str, usize> = std::collections::BTreeMap::new();
    for (t, f) in frames {
        if *t >= w0
            && *t < w1
            && let Ok(d) = dbc::decoder::decode(f)
        {
            *counts.entry(d.message.name).or_default() += 1;
        }
    }
    let mut wrong = Vec::new();
    for (name, rate) in STANDARD_RATES {
        let got = counts.get(name).copied().unwrap_or(0) as f64 / running_s;
        println!("{label}: {name:<14} {got:7.2}/s (standard {rate}/s)");
        if (got - rate).abs() > 0.2 * rate {
            wrong.push(format!("{name}: {got:.2}/s, standard {rate}/s"));
        }
    }
    wrong
}

#[cfg(test)]
mod tests {
    use super::parse_capture;

    const A: &str = "(1797122060.100000) vcan0 0CFE6CEE#0102030405060708\n";
    const B: &str = "(1797122060.110000) vcan0 18F00400#1122334455667788\n";

    #[test]
    fn every_terminated_line_counts() {
        let (f, bad) = parse_capture(&format!("{A}{B}"));
        assert_eq!((f.len(), bad.len()), (2, 0));
        let (f, bad) = parse_capture(&format!("{A}garbage\n{B}"));
        assert_eq!((f.len(), bad.len()), (2, 1));
    }

    #[test]
    fn a_torn_last_line_is_skipped() {
        // Cut inside the data field: it would still parse, as a shorter frame.
        let torn = &B[..B.len() - 5];
        let (f, bad) = parse_capture(&format!("{A}{torn}"));
        assert_eq!((f.len(), bad.len()), (1, 0));
        let (f, bad) = parse_capture(&format!("{A}(17971"));
        assert_eq!((f.len(), bad.len()), (1, 0));
        assert_eq!(parse_capture("(17971").0.len(), 0);
    }
}
