//! The scenario as three processes in lockstep on a SocketCAN interface and loopback UDP:
//! plant-vcan, gateway and master-sim (found in one directory), each killed when its guard
//! drops, every wait bounded; and the parsers that read their CSVs back into the rows of
//! `crate::runner::RunOutput` (floats are written with `{:?}`, so they read back exactly).

use crate::master::{MasterRow, master_csv};
use crate::runner::gateway_config;
use crate::scenario::Scenario;
use gateway::config::{FollowLaw, GatewayConfig};
use gateway::link::auth::generate_key_file_contents;
use gateway::lockstep::{TraceRow, trace_csv};
use gateway::slave::ControlTrace;
use plant_vcan::TractorState;
use plant_vcan::lockstep::{TruthRow, truth_csv};
use std::fs::File;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// Longest wait for a program to open the CAN interface or its UDP socket.
pub const OPEN_LIMIT: Duration = Duration::from_secs(20);
/// Longest wait for master-sim to finish the whole scenario.
pub const RUN_LIMIT: Duration = Duration::from_secs(900);
/// Longest wait for plant-vcan and the gateway to end after master-sim did.
pub const END_LIMIT: Duration = Duration::from_secs(30);

/// A failure of the process run or of reading its CSVs.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// A program is not in the binary directory.
    #[error(
        "{0} not found (build it: `cargo build --release -p gateway -p plant-vcan -p tools`; it must sit next to `scenario`)"
    )]
    Missing(PathBuf),
    /// The CAN interface does not exist (plant-vcan and the gateway could not open it).
    #[error(
        "there is no CAN interface {0} on this host (/sys/class/net/{0} is missing): plant-vcan and the gateway cannot open it; create it with `ip link add dev {0} type vcan && ip link set up {0}` (needs the vcan kernel module), or run without --iface"
    )]
    NoInterface(String),
    /// A file or process operation failed.
    #[error("{what}: {reason}")]
    Io {
        /// What was done, with the path.
        what: String,
        /// The OS's reason.
        reason: String,
    },
    /// A program ended before its job was done, or with a failure status.
    #[error("{name} ended ({status}){hint}; its stderr ends with:\n{stderr}")]
    Ended {
        /// Program.
        name: String,
        /// Exit status.
        status: String,
        /// A hint about the likely cause.
        hint: String,
        /// The last lines of its stderr.
        stderr: String,
    },
    /// A bounded wait ran out.
    #[error("timed out after {limit:?} waiting for {what}; {name}'s stderr ends with:\n{stderr}")]
    Timeout {
        /// What was awaited.
        what: String,
        /// The bound.
        limit: Duration,
        /// The program concerned.
        name: String,
        /// The last lines of its stderr.
        stderr: String,
    },
    /// The link key could not be made.
    #[error("link key: {0}")]
    Key(String),
    /// The gateway configuration could not be written as TOML.
    #[error("gateway configuration: {0}")]
    Config(String),
    /// A CSV line does not parse.
    #[error("{csv} CSV line {line}: {reason}")]
    Csv {
        /// Which CSV.
        csv: &'static str,
        /// 1-based line number.
        line: usize,
        /// What is wrong, with the text.
        reason: String,
    },
}

fn io_err(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> ProcessError {
    let what = what.into();
    move |e| ProcessError::Io {
        what,
        reason: e.to_string(),
    }
}

/// The last `n` lines of `s`, without terminal colour codes (ESC [ ... letter).
pub fn tail(s: &str, n: usize) -> String {
    let mut plain = String::with_capacity(s.len());
    let mut chars = s.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' && chars.peek() == Some(&'[') {
            for d in chars.by_ref() {
                if d.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            plain.push(c);
        }
    }
    let v: Vec<&str> = plain.lines().collect();
    v[v.len().saturating_sub(n)..].join("\n")
}

/// Does network interface `iface` exist? (Assumed so where /sys/class/net is not there.)
pub fn interface_exists(iface: &str) -> bool {
    let net = Path::new("/sys/class/net");
    !net.is_dir() || net.join(iface).exists()
}

/// A child process, killed (SIGKILL) and reaped when dropped. Its stdout and stderr go to
/// `<dir>/<name>.out` and `<dir>/<name>.err`.
#[derive(Debug)]
pub struct Proc {
    name: String,
    child: Child,
    status: Option<ExitStatus>,
    err: PathBuf,
}

impl Proc {
    /// Start `program` with `args`.
    pub fn spawn(
        name: &str,
        dir: &Path,
        program: &Path,
        args: &[String],
    ) -> Result<Proc, ProcessError> {
        if !program.is_file() {
            return Err(ProcessError::Missing(program.to_path_buf()));
        }
        let out = dir.join(format!("{name}.out"));
        let err = dir.join(format!("{name}.err"));
        let child = Command::new(program)
            .args(args)
            .stdin(Stdio::null())
            .stdout(File::create(&out).map_err(io_err(format!("create {}", out.display())))?)
            .stderr(File::create(&err).map_err(io_err(format!("create {}", err.display())))?)
            .spawn()
            .map_err(io_err(format!("start {name} ({})", program.display())))?;
        Ok(Proc {
            name: name.to_string(),
            child,
            status: None,
            err,
        })
    }

    /// Exit status if it has ended.
    pub fn try_status(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    /// The last 40 lines of its stderr so far.
    pub fn stderr_tail(&self) -> String {
        tail(&std::fs::read_to_string(&self.err).unwrap_or_default(), 40)
    }

    fn ended(&self, status: ExitStatus, hint: String) -> ProcessError {
        ProcessError::Ended {
            name: self.name.clone(),
            status: status.to_string(),
            hint,
            stderr: self.stderr_tail(),
        }
    }

    /// Wait at most `limit` for a successful exit.
    pub fn expect_success(&mut self, limit: Duration) -> Result<(), ProcessError> {
        let end = Instant::now() + limit;
        loop {
            match self.try_status() {
                Some(s) if s.success() => return Ok(()),
                Some(s) => return Err(self.ended(s, String::new())),
                None if Instant::now() >= end => {
                    return Err(ProcessError::Timeout {
                        what: format!("{} to end", self.name),
                        limit,
                        name: self.name.clone(),
                        stderr: self.stderr_tail(),
                    });
                }
                None => std::thread::sleep(Duration::from_millis(20)),
            }
        }
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if self.try_status().is_none() {
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
    }
}

/// Raw CAN sockets bound to `iface` now, from the kernel's receive lists
/// (/proc/net/can/rcvlist_*, the socket in the `userdata` column).
pub fn can_receivers(iface: &str) -> usize {
    let mut socks = std::collections::BTreeSet::new();
    for list in ["all", "fil", "inv", "eff", "sff", "err"] {
        let text =
            std::fs::read_to_string(format!("/proc/net/can/rcvlist_{list}")).unwrap_or_default();
        for l in text.lines() {
            let t: Vec<&str> = l.split_whitespace().collect();
            if t.len() >= 5 && t[0] == iface {
                socks.insert(t[4].to_string());
            }
        }
    }
    socks.len()
}

/// Is a UDP socket bound to 127.0.0.1:`port` (or any address)? From /proc/net/udp.
pub fn udp_bound(port: u16) -> bool {
    let want = [
        format!("0100007F:{port:04X}"),
        format!("00000000:{port:04X}"),
    ];
    std::fs::read_to_string("/proc/net/udp")
        .unwrap_or_default()
        .lines()
        .any(|l| {
            l.split_whitespace()
                .nth(1)
                .is_some_and(|a| want.iter().any(|w| w == a))
        })
}

/// A UDP port on 127.0.0.1 that nobody uses now.
pub fn free_udp_port() -> Result<u16, ProcessError> {
    std::net::UdpSocket::bind("127.0.0.1:0")
        .and_then(|s| s.local_addr())
        .map(|a| a.port())
        .map_err(io_err("find a free UDP port"))
}

/// Write a fresh link key (32 bytes from /dev/urandom) to `path`, mode 0600.
pub fn make_key(path: &Path) -> Result<(), ProcessError> {
    let mut random = [0u8; 32];
    File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut random))
        .map_err(io_err("read /dev/urandom"))?;
    let text = generate_key_file_contents(&random).map_err(|e| ProcessError::Key(e.to_string()))?;
    let mut opts = std::fs::OpenOptions::new();
    opts.write(true).create(true).truncate(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.mode(0o600);
    }
    let mut f = opts
        .open(path)
        .map_err(io_err(format!("create {}", path.display())))?;
    std::io::Write::write_all(&mut f, text.as_bytes())
        .map_err(io_err(format!("write {}", path.display())))
}

/// Law name on the gateway's command line.
pub fn law_arg(law: FollowLaw) -> &'static str {
    match law {
        FollowLaw::Smc => "smc",
        FollowLaw::Pd => "pd",
    }
}

/// Start arguments of plant-vcan for `sc` on `clock` (`lockstep` or `realtime`): pose, speed,
/// origin, hold until commanded, as `run_embedded` sets the plant up.
pub fn plant_args(sc: &Scenario, iface: &str, clock: &str, truth: &Path) -> Vec<String> {
    let cfg = GatewayConfig::default();
    let mut args: Vec<String> = vec![
        "--iface".into(),
        iface.into(),
        "--clock".into(),
        clock.into(),
        format!("--start-x={}", sc.slave.x),
        format!("--start-y={}", sc.slave.y),
        format!("--start-heading={}", sc.slave.heading_deg),
        format!("--start-speed={}", sc.slave.speed_mps),
        "--hold-until-commanded".into(),
        format!("--origin-lat={}", cfg.origin.lat_deg),
        format!("--origin-lon={}", cfg.origin.lon_deg),
        format!("--period={}", sc.dt_s),
        "--truth".into(),
        truth.display().to_string(),
    ];
    if sc.command_profile.uses_tecu() {
        // The isobus-tecu profile needs the tractor ECU on the bus.
        args.push(format!("--tecu={}", cfg.ecus.tecu));
    }
    args
}

/// Start arguments of the gateway in lockstep.
pub fn gateway_args(
    sc: &Scenario,
    iface: &str,
    port: u16,
    law: FollowLaw,
    files: &RunFiles,
) -> Vec<String> {
    vec![
        "--iface".into(),
        iface.into(),
        format!("--listen=127.0.0.1:{port}"),
        "--key".into(),
        files.key.display().to_string(),
        "--clock".into(),
        "lockstep".into(),
        "--controller".into(),
        law_arg(law).into(),
        "--config".into(),
        files.config.display().to_string(),
        format!("--period={}", sc.dt_s),
        "--trace".into(),
        files.gateway.display().to_string(),
    ]
}

/// Start arguments of master-sim in lockstep (`scenario` as given on our command line).
pub fn master_args(scenario: &str, iface: &str, port: u16, files: &RunFiles) -> Vec<String> {
    vec![
        scenario.into(),
        format!("--target=127.0.0.1:{port}"),
        "--key".into(),
        files.key.display().to_string(),
        "--clock".into(),
        "lockstep".into(),
        "--iface".into(),
        iface.into(),
        "--config".into(),
        files.config.display().to_string(),
        "--truth".into(),
        files.master.display().to_string(),
    ]
}

/// The files of one process run, all in `dir`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunFiles {
    /// The run's directory.
    pub dir: PathBuf,
    /// Link key.
    pub key: PathBuf,
    /// Gateway configuration TOML.
    pub config: PathBuf,
    /// plant-vcan's truth CSV.
    pub plant: PathBuf,
    /// The gateway's trace CSV.
    pub gateway: PathBuf,
    /// master-sim's truth CSV.
    pub master: PathBuf,
}

impl RunFiles {
    /// The file names in `dir`.
    pub fn in_dir(dir: &Path) -> Self {
        Self {
            dir: dir.to_path_buf(),
            key: dir.join("link.key"),
            config: dir.join("gateway.toml"),
            plant: dir.join("plant-truth.csv"),
            gateway: dir.join("gateway-trace.csv"),
            master: dir.join("master-truth.csv"),
        }
    }
}

/// The three CSVs of one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunCsvs {
    /// plant-vcan's truth (`plant_vcan::lockstep::truth_csv`).
    pub plant: String,
    /// The gateway's trace (`gateway::lockstep::trace_csv`).
    pub gateway: String,
    /// The master's truth (`crate::master::master_csv`).
    pub master: String,
}

/// A fresh, empty directory under the system's temp dir for one run.
pub fn fresh_dir(tag: &str) -> Result<PathBuf, ProcessError> {
    let d = std::env::temp_dir().join(format!("scenario-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).map_err(io_err(format!("create {}", d.display())))?;
    Ok(d)
}

/// Wait until `cond` holds, `proc` ends (an error) or `OPEN_LIMIT` passes (an error).
fn wait_open(
    proc: &mut Proc,
    what: &str,
    iface: &str,
    mut cond: impl FnMut() -> bool,
) -> Result<(), ProcessError> {
    let end = Instant::now() + OPEN_LIMIT;
    loop {
        if cond() {
            return Ok(());
        }
        if let Some(s) = proc.try_status() {
            let hint = if interface_exists(iface) {
                format!(" before {what}")
            } else {
                format!(
                    " before {what}: there is no interface {iface} on this host (create one: \
                     `ip link add dev {iface} type vcan && ip link set up {iface}`)"
                )
            };
            return Err(proc.ended(s, hint));
        }
        if Instant::now() >= end {
            return Err(ProcessError::Timeout {
                what: what.to_string(),
                limit: OPEN_LIMIT,
                name: proc.name.clone(),
                stderr: proc.stderr_tail(),
            });
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// Run `sc` (named `scenario` on the command line) in lockstep as three processes from
/// `bin_dir` on `iface`, with a fresh key, in `files.dir`; returns their CSVs.
pub fn run_lockstep_processes(
    bin_dir: &Path,
    scenario: &str,
    sc: &Scenario,
    law: FollowLaw,
    iface: &str,
    files: &RunFiles,
) -> Result<RunCsvs, ProcessError> {
    let programs = ["plant-vcan", "gateway", "master-sim"].map(|n| bin_dir.join(n));
    if let Some(p) = programs.iter().find(|p| !p.is_file()) {
        return Err(ProcessError::Missing(p.clone()));
    }
    let [plant_bin, gateway_bin, master_bin] = programs;
    if !interface_exists(iface) {
        return Err(ProcessError::NoInterface(iface.to_string()));
    }
    make_key(&files.key)?;
    let toml = toml::to_string(&gateway_config(sc, &GatewayConfig::default(), law))
        .map_err(|e| ProcessError::Config(e.to_string()))?;
    std::fs::write(&files.config, toml)
        .map_err(io_err(format!("write {}", files.config.display())))?;
    let dir = &files.dir;
    let base = can_receivers(iface);
    let mut plant = Proc::spawn(
        "plant-vcan",
        dir,
        &plant_bin,
        &plant_args(sc, iface, "lockstep", &files.plant),
    )?;
    wait_open(&mut plant, &format!("opening {iface}"), iface, || {
        can_receivers(iface) > base
    })?;
    let port = free_udp_port()?;
    let mut gw = Proc::spawn(
        "gateway",
        dir,
        &gateway_bin,
        &gateway_args(sc, iface, port, law, files),
    )?;
    wait_open(&mut gw, &format!("opening {iface}"), iface, || {
        can_receivers(iface) >= base + 2
    })?;
    wait_open(
        &mut gw,
        &format!("binding UDP 127.0.0.1:{port}"),
        iface,
        || udp_bound(port),
    )?;
    let mut master = Proc::spawn(
        "master-sim",
        dir,
        &master_bin,
        &master_args(scenario, iface, port, files),
    )?;
    // While the master runs, a plant or gateway that fails ends the run at once.
    let end = Instant::now() + RUN_LIMIT;
    loop {
        if master.try_status().is_some() {
            master.expect_success(Duration::ZERO)?;
            break;
        }
        for p in [&mut plant, &mut gw] {
            if let Some(s) = p.try_status().filter(|s| !s.success()) {
                return Err(p.ended(s, " while master-sim ran".into()));
            }
        }
        if Instant::now() >= end {
            return Err(ProcessError::Timeout {
                what: "master-sim to finish the scenario".into(),
                limit: RUN_LIMIT,
                name: master.name.clone(),
                stderr: master.stderr_tail(),
            });
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    gw.expect_success(END_LIMIT)?;
    plant.expect_success(END_LIMIT)?;
    let read =
        |p: &Path| std::fs::read_to_string(p).map_err(io_err(format!("read {}", p.display())));
    Ok(RunCsvs {
        plant: read(&files.plant)?,
        gateway: read(&files.gateway)?,
        master: read(&files.master)?,
    })
}

/// The data lines of a CSV (1-based line number, fields), after checking its header against
/// `header` (the writer's output for no rows) and each line's field count.
fn data_lines<'a>(
    csv: &'static str,
    text: &'a str,
    header: &str,
) -> Result<Vec<(usize, Vec<&'a str>)>, ProcessError> {
    let header = header.trim_end();
    let mut lines = text.lines();
    let first = lines.next().unwrap_or("");
    if first != header {
        return Err(ProcessError::Csv {
            csv,
            line: 1,
            reason: format!("header {first:?}, expected {header:?}"),
        });
    }
    let n = header.split(',').count();
    let mut out = Vec::new();
    for (i, l) in lines.enumerate() {
        let f: Vec<&str> = l.split(',').collect();
        if f.len() != n {
            return Err(ProcessError::Csv {
                csv,
                line: i + 2,
                reason: format!("{} fields, expected {n}: {l:?}", f.len()),
            });
        }
        out.push((i + 2, f));
    }
    Ok(out)
}

fn field<T: std::str::FromStr>(
    csv: &'static str,
    line: usize,
    name: &str,
    text: &str,
) -> Result<T, ProcessError> {
    text.parse().map_err(|_| ProcessError::Csv {
        csv,
        line,
        reason: format!("{name} {text:?} does not parse"),
    })
}

/// Read plant-vcan's truth CSV (`plant_vcan::lockstep::truth_csv`) back. The CSV does not
/// hold the selected gear nor the distance travelled: `gear_selected` is the engaged gear and
/// `distance_m` is 0 (the metrics use neither).
pub fn parse_truth_csv(text: &str) -> Result<Vec<TruthRow>, ProcessError> {
    const CSV: &str = "plant truth";
    data_lines(CSV, text, &truth_csv(&[]))?
        .into_iter()
        .map(|(n, f)| {
            let x = |i: usize, name: &str| field::<f64>(CSV, n, name, f[i]);
            let gear = field::<i32>(CSV, n, "gear", f[9])?;
            Ok(TruthRow {
                step: field(CSV, n, "step", f[0])?,
                t: x(1, "t")?,
                state: TractorState {
                    x: x(2, "x")?,
                    y: x(3, "y")?,
                    heading: x(4, "heading")?,
                    beta: x(5, "beta")?,
                    yaw_rate: x(6, "yaw_rate")?,
                    speed_mps: x(7, "speed")?,
                    engine_rpm: x(8, "rpm")?,
                    gear_selected: gear,
                    gear_current: gear,
                    wheel_angle_rad: x(10, "wheel_angle")?,
                    estimated_curvature_per_m: x(11, "curvature")?,
                    distance_m: 0.0,
                },
            })
        })
        .collect()
}

/// Read the gateway's trace CSV (`gateway::lockstep::trace_csv`) back.
pub fn parse_trace_csv(text: &str) -> Result<Vec<TraceRow>, ProcessError> {
    const CSV: &str = "gateway trace";
    data_lines(CSV, text, &trace_csv(&[]))?
        .into_iter()
        .map(|(n, f)| {
            let x = |i: usize, name: &str| field::<f64>(CSV, n, name, f[i]);
            let engaged = match f[2] {
                "0" => false,
                "1" => true,
                other => {
                    return Err(ProcessError::Csv {
                        csv: CSV,
                        line: n,
                        reason: format!("engaged {other:?} is not 0 or 1"),
                    });
                }
            };
            Ok(TraceRow {
                step: field(CSV, n, "step", f[0])?,
                engaged,
                trace: ControlTrace {
                    t: x(1, "t")?,
                    steer_rad: x(3, "steer")?,
                    speed_mps: x(4, "speed_wish")?,
                    risk: x(5, "risk")?,
                    lateral_error: x(6, "lateral_error")?,
                    spacing_error: x(7, "spacing_error")?,
                    rpm: x(8, "rpm")?,
                    gear: field(CSV, n, "gear", f[9])?,
                    curvature_per_m: x(10, "curvature")?,
                },
            })
        })
        .collect()
}

/// Read the master's truth CSV (`crate::master::master_csv`) back.
pub fn parse_master_csv(text: &str) -> Result<Vec<MasterRow>, ProcessError> {
    const CSV: &str = "master truth";
    data_lines(CSV, text, &master_csv(&[]))?
        .into_iter()
        .map(|(n, f)| {
            let x = |i: usize, name: &str| field::<f64>(CSV, n, name, f[i]);
            Ok(MasterRow {
                step: field(CSV, n, "step", f[0])?,
                t: x(1, "t")?,
                x: x(2, "x")?,
                y: x(3, "y")?,
                heading: x(4, "heading")?,
                speed: x(5, "speed")?,
            })
        })
        .collect()
}

/// The first line where two CSVs differ: (1-based line, ours, theirs).
pub fn first_difference(a: &str, b: &str) -> Option<(usize, String, String)> {
    let (mut la, mut lb) = (a.lines(), b.lines());
    let mut i = 1;
    loop {
        match (la.next(), lb.next()) {
            (None, None) => return None,
            (x, y) if x == y => i += 1,
            (x, y) => {
                return Some((
                    i,
                    x.unwrap_or("<end>").to_string(),
                    y.unwrap_or("<end>").to_string(),
                ));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runner::{RunOptions, RunOutput, bench_key, run_embedded};
    use std::sync::OnceLock;

    /// A short FOLLOW run in process (5 s after the command).
    fn short_run() -> &'static RunOutput {
        static OUT: OnceLock<RunOutput> = OnceLock::new();
        OUT.get_or_init(|| {
            let mut sc = Scenario::load("follow").unwrap();
            sc.duration_s = 5.0;
            let opts = RunOptions {
                key: Some(bench_key().unwrap()),
                ..RunOptions::default()
            };
            run_embedded(&sc, &opts).unwrap()
        })
    }

    /// Exact equality, NaN included (`{:?}` of a float reads back to the same bits).
    fn same<T: std::fmt::Debug>(a: &[T], b: &[T]) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert_eq!(format!("{x:?}"), format!("{y:?}"));
        }
    }

    #[test]
    fn truth_csv_round_trips() {
        let out = short_run();
        assert!(out.plant.len() > 100);
        let csv = truth_csv(&out.plant);
        let back = parse_truth_csv(&csv).unwrap();
        assert_eq!(truth_csv(&back), csv);
        // Equal rows, but for the two fields the CSV does not hold.
        let expect: Vec<TruthRow> = out
            .plant
            .iter()
            .map(|r| {
                let mut r = *r;
                r.state.gear_selected = r.state.gear_current;
                r.state.distance_m = 0.0;
                r
            })
            .collect();
        same(&back, &expect);
    }

    #[test]
    fn trace_csv_round_trips() {
        let out = short_run();
        assert!(out.gateway.iter().any(|g| g.engaged));
        let csv = trace_csv(&out.gateway);
        let back = parse_trace_csv(&csv).unwrap();
        same(&back, &out.gateway);
        assert_eq!(trace_csv(&back), csv);
    }

    #[test]
    fn master_csv_round_trips() {
        let out = short_run();
        let csv = master_csv(&out.master);
        let back = parse_master_csv(&csv).unwrap();
        same(&back, &out.master);
        assert_eq!(master_csv(&back), csv);
    }

    #[test]
    fn special_floats_read_back() {
        let csv = "step,t,x,y,heading,speed\n3,NaN,inf,-inf,1e-7,-0.0\n";
        let back = parse_master_csv(csv).unwrap();
        assert_eq!(master_csv(&back), csv);
    }

    #[test]
    fn bad_csvs_name_the_line_and_value() {
        let e = parse_master_csv("step,t,x\n").unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("header"), "{e}");
        let e = parse_master_csv("step,t,x,y,heading,speed\n0,0.0,1.0,2.0,0.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 2") && e.contains("5 fields"), "{e}");
        let e = parse_master_csv("step,t,x,y,heading,speed\n0,0.0,1.0,zz,0.0,0.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("y \"zz\""), "{e}");
        let mut csv = trace_csv(&short_run().gateway[..1]);
        csv = csv.replacen(",0,", ",2,", 1).replacen(",1,", ",2,", 1);
        let e = parse_trace_csv(&csv).unwrap_err().to_string();
        assert!(e.contains("engaged"), "{e}");
    }

    #[test]
    fn first_difference_finds_the_line() {
        assert_eq!(first_difference("a\nb\n", "a\nb\n"), None);
        assert_eq!(
            first_difference("a\nb\n", "a\nc\n"),
            Some((2, "b".into(), "c".into()))
        );
        assert_eq!(
            first_difference("a\n", "a\nc\n"),
            Some((2, "<end>".into(), "c".into()))
        );
    }

    #[test]
    fn missing_programs_are_named() {
        let dir = fresh_dir("missing-test").unwrap();
        let sc = Scenario::load("follow").unwrap();
        let files = RunFiles::in_dir(&dir);
        let e = run_lockstep_processes(&dir, "follow", &sc, FollowLaw::Smc, "vcan0", &files)
            .unwrap_err()
            .to_string();
        assert!(e.contains("plant-vcan not found"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_missing_interface_is_named() {
        assert!(interface_exists("lo"));
        let iface = "novcan9";
        assert!(!interface_exists(iface));
        let dir = fresh_dir("noiface-test").unwrap();
        for p in ["plant-vcan", "gateway", "master-sim"] {
            std::fs::write(dir.join(p), "").unwrap();
        }
        let sc = Scenario::load("follow").unwrap();
        let files = RunFiles::in_dir(&dir);
        let e =
            run_lockstep_processes(&dir, "follow", &sc, FollowLaw::Smc, iface, &files).unwrap_err();
        assert!(matches!(e, ProcessError::NoInterface(_)), "{e}");
        assert!(e.to_string().contains("no CAN interface novcan9"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn stderr_tails_lose_colour_codes() {
        let s = "a\n\u{1b}[2m2026\u{1b}[0m \u{1b}[33m WARN\u{1b}[0m x\nb\nc\n";
        assert_eq!(tail(s, 3), "2026  WARN x\nb\nc");
    }

    #[test]
    fn fresh_keys_load_and_differ() {
        let dir = fresh_dir("key-test").unwrap();
        let (a, b) = (dir.join("a.key"), dir.join("b.key"));
        make_key(&a).unwrap();
        make_key(&b).unwrap();
        let (ka, kb) = (
            gateway::link::Key::load(&a).unwrap(),
            gateway::link::Key::load(&b).unwrap(),
        );
        assert_ne!(ka, kb);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
