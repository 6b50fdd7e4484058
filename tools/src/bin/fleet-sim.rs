//! `fleet-sim`: the fleet's master as a process (issue 13). It is the lockstep bench clock of
//! one CAN bus per slave (vcan0 … vcan3, each with its own plant-vcan and gateway, as on real
//! tractors), sends every slave the master's state and that slave's addressed commands, and
//! is the radio between the slaves: each gateway's state broadcast `V` (sent to
//! `--bind`, the gateways' `--fleet-addr`) reaches every other gateway after the link delay.
//!
//! Lockstep (`--clock lockstep`, the default), per step exactly as
//! `tools::fleet_runner::run_fleet` does in process: for each lane the relayed `V` due, then
//! the master's datagrams, then the Tick on its bus; then it waits for every lane's
//! `GatewayDone(step, states)` and for the `states` broadcasts it announces. Realtime
//! (`--clock realtime`): every 10 ms of wall clock, messages stamped in Unix (GNSS) time as
//! master-sim's are, each `V` relayed to the others as soon as it arrives.

use clap::Parser;
use dbc::bench_sync::Sync;
use dbc::bus::BusError;
use dbc::socketcan_bus::SocketCanBus;
use gateway::config::{FollowLaw, GatewayConfig};
use gateway::link::{Datagram, Key, LinkMessage, Verifier};
use nix::poll::{PollFd, PollFlags, PollTimeout, poll};
use std::collections::VecDeque;
use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsFd;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use tools::fleet_runner::{FleetScenario, LaneSetup, fleet_steps, lane_setups, pop_due};
use tools::master::{MasterNode, master_csv};

/// Realtime period of the master's loop, s.
const REALTIME_PERIOD_S: f64 = 0.01;
/// Longest wall-clock wait for every gateway to finish a step and announce its broadcasts.
const STEP_TIMEOUT: Duration = Duration::from_secs(10);

/// The fleet's master for bench runs: one bench clock per slave's bus, and the slaves' radio.
///
/// Scenarios: formation, fleet-crossing, formation-join-leave, or a fleet scenario TOML file. `--print-setup DIR`
/// writes each lane's gateway configuration and prints the plant-vcan and gateway commands
/// that go with it.
#[derive(Debug, Parser)]
#[command(name = "fleet-sim", version, about, long_about)]
struct Args {
    /// Fleet scenario name or TOML file.
    scenario: String,
    /// One lane per slave, in the scenario's order: its CAN interface and its gateway's
    /// master-link UDP address, e.g. `vcan1=127.0.0.1:47801`.
    #[arg(long = "lane", value_name = "IFACE=ADDR")]
    lanes: Vec<String>,
    /// Own UDP address: the master's datagrams go out from here, and the gateways' replies and
    /// state broadcasts come back here (their `--fleet-addr`).
    #[arg(long, default_value = "127.0.0.1:47900")]
    bind: SocketAddr,
    /// Pre-shared link key file (the gateways' --key).
    #[arg(long, value_name = "FILE")]
    key: Option<PathBuf>,
    /// Load a key file that group or others may read (tests only; refused otherwise).
    #[arg(long)]
    allow_insecure_key_permissions: bool,
    /// FOLLOW law of the gateways' configurations (--print-setup).
    #[arg(long, default_value = "smc", value_parser = ["smc", "pd"])]
    controller: String,
    /// lockstep (bench clock on each lane's bus) or realtime (wall clock; the gateways and
    /// plants run with --clock realtime).
    #[arg(long, default_value = "lockstep", value_parser = ["lockstep", "realtime"])]
    clock: String,
    /// Realtime clock: send with SCHED_FIFO at this priority (1..=99) and locked memory;
    /// 0 = normal scheduling (a warning where the OS refuses).
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=99))]
    realtime_priority: u8,
    /// Realtime: Unix time, s, at which the scenario's clock reads 0 (default: now).
    #[arg(long, value_name = "UNIX_S")]
    epoch: Option<f64>,
    /// Override the scenario's duration after the command, s.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Write the master's truth CSV here (step,t,x,y,heading,speed).
    #[arg(long, value_name = "FILE.csv")]
    truth: Option<PathBuf>,
    /// Write each lane's gateway configuration to `DIR/<slave id>.toml`, print the commands of
    /// a vcan run (vcan0, vcan1, … and ports 47800, 47801, …) and exit.
    #[arg(long, value_name = "DIR")]
    print_setup: Option<PathBuf>,
    #[arg(long, default_value = "info", help = dbc::log_filter::LOG_HELP)]
    log: String,
}

/// Why fleet-sim stopped.
#[derive(Debug, thiserror::Error)]
enum FleetSimError {
    #[error("{0}")]
    Setup(String),
    #[error("CAN {iface}: {source}")]
    Can { iface: String, source: BusError },
    #[error("UDP: {0}")]
    Udp(std::io::Error),
    #[error(
        "lockstep: step {step} unfinished after {secs} s on {missing}: is every lane's gateway and plant-vcan running with --clock lockstep on its bus, and each gateway's --fleet-addr this --bind?"
    )]
    Stalled {
        step: u32,
        secs: u64,
        missing: String,
    },
    #[error("{path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
}

fn setup<E: std::fmt::Display>(e: E) -> FleetSimError {
    FleetSimError::Setup(e.to_string())
}

/// One lane on its own bus.
struct Lane {
    iface: String,
    target: SocketAddr,
    bus: SocketCanBus,
    master: MasterNode,
    /// The state broadcasts this lane's gateway has announced (wrapping, as in GatewayDone).
    announced: u16,
    /// Those received.
    received: u16,
    /// This step: GatewayDone seen.
    done: bool,
    /// This step's broadcasts from this lane, to relay once the step is over.
    states: Vec<Datagram>,
    /// Broadcasts of the others in flight to this lane: (arrival time, datagram).
    inbox: VecDeque<(f64, Datagram)>,
    /// Tells this lane's broadcasts from its replies.
    states_verifier: Verifier,
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Err(e) = tools::stderr_log::init(&args.log) {
        eprintln!("fleet-sim: {e}");
        return ExitCode::from(2);
    }
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fleet-sim: {e}");
            ExitCode::FAILURE
        }
    }
}

fn law(args: &Args) -> FollowLaw {
    if args.controller == "pd" {
        FollowLaw::Pd
    } else {
        FollowLaw::Smc
    }
}

/// Longest interface name (IFNAMSIZ - 1).
const MAX_IFACE_LEN: usize = 15;

/// Every option within its range, and every `--lane` an `IFACE=ADDR`, before anything is
/// loaded or opened: a one-line error naming the option and the value.
fn check_args(args: &Args) -> Result<Vec<(String, SocketAddr)>, FleetSimError> {
    use gateway::config::within;
    if let Some(d) = args.duration {
        within("--duration", d, 0.0, 1e6).map_err(setup)?;
    }
    if let Some(e) = args.epoch {
        within("--epoch", e, 0.0, 1e10).map_err(setup)?;
    }
    args.lanes
        .iter()
        .map(|spec| {
            let (iface, target) = spec
                .split_once('=')
                .ok_or_else(|| setup(format!("--lane {spec:?}: not IFACE=ADDR")))?;
            if iface.is_empty() || iface.len() > MAX_IFACE_LEN || iface.contains(['/', ' ']) {
                return Err(setup(format!(
                    "--lane {spec:?}: {iface:?} is no interface name (1 to {MAX_IFACE_LEN} characters, no '/' or space)"
                )));
            }
            let target: SocketAddr = target
                .parse()
                .map_err(|e| setup(format!("--lane {spec:?}: {e}")))?;
            Ok((iface.to_string(), target))
        })
        .collect()
}

fn run(args: &Args) -> Result<(), FleetSimError> {
    let lane_specs = check_args(args)?;
    let mut sc = FleetScenario::load(&args.scenario).map_err(setup)?;
    if let Some(d) = args.duration {
        sc.duration_s = d;
        sc.validate().map_err(setup)?;
    }
    let key = match &args.key {
        Some(p) => Key::load_with(p, args.allow_insecure_key_permissions).map_err(setup)?,
        None => {
            return Err(FleetSimError::Setup(
                "no link key: give --key FILE (the gateways')".into(),
            ));
        }
    };
    let setups = lane_setups(&sc, &GatewayConfig::default(), law(args), &key).map_err(setup)?;
    if let Some(dir) = &args.print_setup {
        return print_setup(args, &sc, &setups, dir);
    }
    if args.lanes.len() != setups.len() {
        return Err(FleetSimError::Setup(format!(
            "{} has {} slaves: give --lane IFACE=ADDR {} times, in its order ({} given)",
            sc.name,
            setups.len(),
            setups.len(),
            args.lanes.len()
        )));
    }
    let udp = UdpSocket::bind(args.bind).map_err(FleetSimError::Udp)?;
    udp.set_nonblocking(true).map_err(FleetSimError::Udp)?;
    let mut lanes = Vec::with_capacity(setups.len());
    for ((iface, target), ls) in lane_specs.into_iter().zip(setups) {
        let bus = SocketCanBus::open(&iface).map_err(|source| FleetSimError::Can {
            iface: iface.clone(),
            source,
        })?;
        let states_verifier =
            Verifier::with_allowed_senders(key.clone(), &[ls.id.as_str()]).map_err(setup)?;
        let mut master = ls.master;
        master.set_keep_truth(false);
        lanes.push(Lane {
            iface,
            target,
            bus,
            master,
            announced: 0,
            received: 0,
            done: false,
            states: Vec::new(),
            inbox: VecDeque::new(),
            states_verifier,
        });
    }
    if args.clock == "realtime" {
        return run_realtime(args, &sc, &mut lanes, &udp);
    }
    // Datagrams before their Tick on every receiver (see dbc::realtime::pin_to_current_cpu).
    dbc::realtime::pin_for_lockstep();
    let mut truth = match &args.truth {
        Some(p) => Some(TruthFile::create(p)?),
        None => None,
    };
    let steps = fleet_steps(&sc);
    let started = Instant::now();
    let mut relayed: u64 = 0;
    for k in 0..=steps {
        let t = f64::from(k) * sc.dt_s;
        for lane in &mut lanes {
            while let Some(d) = pop_due(&mut lane.inbox, t) {
                lane.master.count_relayed(1);
                relayed += 1;
                send(&udp, lane.target, d.as_bytes())?;
            }
            let (dgs, tick) = lane.master.begin_step(k);
            for d in dgs {
                send(&udp, lane.target, d.as_bytes())?;
            }
            if let Some(f) = tick {
                send_frame(&mut lane.bus, &lane.iface, &f)?;
            }
            lane.done = false;
        }
        if let (Some(w), Some(r)) = (
            truth.as_mut(),
            lanes.first().and_then(|l| l.master.truth().last()),
        ) {
            w.write(&master_csv(std::slice::from_ref(r)), true)?;
        }
        await_step(&mut lanes, &udp, k)?;
        // Every slave's V of this step, to every other slave after the link delay (lane order).
        for i in 0..lanes.len() {
            let states = std::mem::take(&mut lanes[i].states);
            for (j, other) in lanes.iter_mut().enumerate() {
                if j != i {
                    for d in &states {
                        other.inbox.push_back((t + sc.link_delay_s, d.clone()));
                    }
                }
            }
        }
    }
    for lane in &mut lanes {
        if let Some(e) = lane.master.end_frame(steps) {
            send_frame(&mut lane.bus, &lane.iface, &e)?;
        }
    }
    if let Some(w) = truth.as_mut() {
        w.flush()?;
    }
    let wall = started.elapsed().as_secs_f64();
    let replies: u64 = lanes.iter().map(|l| l.master.replies()).sum();
    eprintln!(
        "fleet-sim: lockstep {} lanes, {} steps ({:.1} simulated s) in {:.2} s wall: {:.2} simulated s per wall s; {relayed} state broadcasts relayed, {replies} replies",
        lanes.len(),
        steps + 1,
        f64::from(steps) * sc.dt_s,
        wall,
        f64::from(steps) * sc.dt_s / wall.max(1e-9)
    );
    Ok(())
}

fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The realtime run: every lane's master every 10 ms, and the radio between the slaves.
fn run_realtime(
    args: &Args,
    sc: &FleetScenario,
    lanes: &mut [Lane],
    udp: &UdpSocket,
) -> Result<(), FleetSimError> {
    if let Some(e) = args.epoch {
        gateway::config::within("--epoch", e, 0.0, 1e10).map_err(setup)?;
    }
    let rt = dbc::realtime::request_realtime(args.realtime_priority);
    match &rt {
        dbc::realtime::RealtimeOutcome::NotPermitted { .. } => tracing::warn!("{rt}"),
        dbc::realtime::RealtimeOutcome::Fifo { .. } => tracing::info!("{rt}"),
        dbc::realtime::RealtimeOutcome::NotRequested => {}
    }
    let epoch = args.epoch.unwrap_or_else(unix_now);
    for lane in lanes.iter_mut() {
        // The gateways run on Unix (GNSS) time: stamp the messages on it.
        lane.master.sim.set_epoch(epoch);
    }
    let end = sc.command_at_s + sc.duration_s;
    let period = Duration::from_secs_f64(REALTIME_PERIOD_S);
    let mut next = Instant::now();
    let mut relayed: u64 = 0;
    let mut loops: u64 = 0;
    loop {
        let t = unix_now() - epoch;
        if t >= end {
            break;
        }
        for lane in lanes.iter_mut() {
            let target = lane.target;
            for d in lane.master.due_datagrams(t) {
                send(udp, target, d.as_bytes())?;
            }
        }
        drain_udp(lanes, udp)?;
        // The radio: each V to every other slave at once.
        for i in 0..lanes.len() {
            let states = std::mem::take(&mut lanes[i].states);
            for d in &states {
                for (j, other) in lanes.iter().enumerate() {
                    if j != i {
                        relayed += 1;
                        send(udp, other.target, d.as_bytes())?;
                    }
                }
            }
        }
        loops += 1;
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else if now - next > Duration::from_millis(100) {
            next = now; // far behind (a stalled host): skip ahead rather than burst
        }
    }
    let replies: u64 = lanes.iter().map(|l| l.master.replies()).sum();
    eprintln!(
        "fleet-sim: realtime {} lanes, {loops} loops over {end:.1} s; {relayed} state broadcasts relayed, {replies} replies",
        lanes.len()
    );
    Ok(())
}

/// Wait until every lane's gateway finished step `k` and every broadcast it announced came.
fn await_step(lanes: &mut [Lane], udp: &UdpSocket, k: u32) -> Result<(), FleetSimError> {
    let deadline = Instant::now() + STEP_TIMEOUT;
    loop {
        drain_udp(lanes, udp)?;
        for lane in lanes.iter_mut() {
            loop {
                match lane.bus.receive_timeout(Duration::ZERO) {
                    Ok(Some(f)) => {
                        if let Some(Sync::GatewayDone { step, states }) = Sync::from_frame(&f)
                            && lane.master.on_gateway_done(step)
                        {
                            lane.done = true;
                            lane.announced = states;
                        }
                    }
                    Ok(None) => break,
                    // Error frames and the like: not ours to act on; the deadline bounds the wait.
                    Err(BusError::ErrorFrame(_)) | Err(BusError::BusOff) => {}
                    Err(source) => {
                        return Err(FleetSimError::Can {
                            iface: lane.iface.clone(),
                            source,
                        });
                    }
                }
            }
        }
        if lanes.iter().all(|l| l.done && l.received == l.announced) {
            return Ok(());
        }
        let now = Instant::now();
        if now >= deadline {
            let missing: Vec<String> = lanes
                .iter()
                .filter(|l| !(l.done && l.received == l.announced))
                .map(|l| {
                    if l.done {
                        format!(
                            "{} ({} of {} state broadcasts)",
                            l.iface, l.received, l.announced
                        )
                    } else {
                        format!("{} (no GatewayDone)", l.iface)
                    }
                })
                .collect();
            return Err(FleetSimError::Stalled {
                step: k,
                secs: STEP_TIMEOUT.as_secs(),
                missing: missing.join(", "),
            });
        }
        let wait = (deadline - now).min(Duration::from_millis(100));
        let mut fds: Vec<PollFd<'_>> = lanes
            .iter()
            .map(|l| PollFd::new(l.bus.as_fd(), PollFlags::POLLIN))
            .collect();
        fds.push(PollFd::new(udp.as_fd(), PollFlags::POLLIN));
        let ms = u16::try_from(wait.as_millis()).unwrap_or(100).max(1);
        match poll(&mut fds, PollTimeout::from(ms)) {
            Ok(_) | Err(nix::errno::Errno::EINTR) => {}
            Err(e) => return Err(FleetSimError::Udp(std::io::Error::from(e))),
        }
    }
}

/// Take every datagram waiting: a lane's state broadcast is held for the relay, anything
/// else is a reply to that lane's master.
fn drain_udp(lanes: &mut [Lane], udp: &UdpSocket) -> Result<(), FleetSimError> {
    let mut buf = [0u8; 2048];
    loop {
        match udp.recv_from(&mut buf) {
            Ok((len, from)) => {
                let bytes = &buf[..len];
                let Some(lane) = lanes.iter_mut().find(|l| l.target == from) else {
                    tracing::warn!(%from, "datagram from no lane's gateway: dropped");
                    continue;
                };
                let is_state = matches!(
                    lane.states_verifier.verify(bytes),
                    Ok(v) if matches!(v.message, LinkMessage::SlaveState { .. })
                );
                if is_state {
                    // A verified datagram is text that fits (the gateway built it so).
                    let mut d = Datagram::new();
                    d.push_str(std::str::from_utf8(bytes).unwrap_or_default());
                    lane.states.push(d);
                    lane.received = lane.received.wrapping_add(1);
                } else {
                    lane.master.on_reply(bytes);
                }
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(()),
            // A gateway not (yet) listening makes loopback answer ICMP port-unreachable.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
            Err(e) => return Err(FleetSimError::Udp(e)),
        }
    }
}

fn send(udp: &UdpSocket, to: SocketAddr, d: &[u8]) -> Result<(), FleetSimError> {
    tools::bench_send::send_datagram(udp, to, d).map_err(FleetSimError::Udp)
}

/// Transmit a lockstep frame (retried on a full queue: it must not be lost).
fn send_frame(bus: &mut SocketCanBus, iface: &str, f: &dbc::Frame) -> Result<(), FleetSimError> {
    tools::bench_send::transmit_insisting(bus, f).map_err(|source| FleetSimError::Can {
        iface: iface.to_string(),
        source,
    })
}

/// The master's truth, streamed row by row (memory stays constant over any run length).
struct TruthFile {
    path: String,
    out: std::io::BufWriter<std::fs::File>,
    header_done: bool,
}

impl TruthFile {
    fn create(p: &std::path::Path) -> Result<Self, FleetSimError> {
        let path = p.display().to_string();
        let f = std::fs::File::create(p).map_err(|source| FleetSimError::Write {
            path: path.clone(),
            source,
        })?;
        Ok(Self {
            path,
            out: std::io::BufWriter::new(f),
            header_done: false,
        })
    }

    /// Write `csv` (a header line and rows), the header only the first time.
    fn write(&mut self, csv: &str, skip_repeated_header: bool) -> Result<(), FleetSimError> {
        let body = match csv.split_once('\n') {
            Some((_, rows)) if skip_repeated_header && self.header_done => rows,
            _ => csv,
        };
        self.header_done = true;
        self.out
            .write_all(body.as_bytes())
            .map_err(|source| FleetSimError::Write {
                path: self.path.clone(),
                source,
            })
    }

    fn flush(&mut self) -> Result<(), FleetSimError> {
        self.out.flush().map_err(|source| FleetSimError::Write {
            path: self.path.clone(),
            source,
        })
    }
}

/// `--print-setup DIR`: each lane's gateway configuration, and the commands of a vcan run.
fn print_setup(
    args: &Args,
    sc: &FleetScenario,
    setups: &[LaneSetup],
    dir: &std::path::Path,
) -> Result<(), FleetSimError> {
    let write = |path: PathBuf, text: String| {
        std::fs::write(&path, text).map_err(|source| FleetSimError::Write {
            path: path.display().to_string(),
            source,
        })
    };
    std::fs::create_dir_all(dir).map_err(|source| FleetSimError::Write {
        path: dir.display().to_string(),
        source,
    })?;
    let key = args
        .key
        .as_ref()
        .map_or_else(|| "KEY".to_string(), |p| p.display().to_string());
    let mut lanes = Vec::new();
    println!(
        "# {}: {} slaves, one bus each. Start each lane's plant-vcan and gateway, then fleet-sim.",
        sc.name,
        setups.len()
    );
    for (i, ls) in setups.iter().enumerate() {
        let iface = format!("vcan{i}");
        let port = 47800 + i;
        let cfg_path = dir.join(format!("{}.toml", ls.id));
        let text = toml::to_string(&ls.config).map_err(setup)?;
        write(cfg_path.clone(), text)?;
        let plant = tools::processes::plant_args(
            &ls.scenario,
            &iface,
            "lockstep",
            &dir.join(format!("{}-plant-truth.csv", ls.id)),
        );
        println!("plant-vcan {} &", plant.join(" "));
        println!(
            "gateway --iface {iface} --listen 127.0.0.1:{port} --key {key} --clock lockstep --config {} --fleet-addr {} --trace {} &",
            cfg_path.display(),
            args.bind,
            dir.join(format!("{}-gateway-trace.csv", ls.id)).display()
        );
        lanes.push(format!("--lane {iface}=127.0.0.1:{port}"));
    }
    println!(
        "fleet-sim {} --key {key} --bind {} {} --truth {}",
        args.scenario,
        args.bind,
        lanes.join(" "),
        dir.join("master-truth.csv").display()
    );
    Ok(())
}
