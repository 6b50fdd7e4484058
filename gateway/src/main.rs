//! `gateway`: the slave tractor's control gateway.
//!
//! Bridges the master's wireless link (UDP datagrams, Table 1 of the paper) to the tractor's
//! CAN bus (J1939 / ISO 11783), with the GOTO and FOLLOW controllers and the safety gate inside.

use clap::{Parser, ValueEnum};
use dbc::Frame;
use dbc::bus::{Bus, BusError};
use dbc::embedded_bus::EmbeddedBus;
use dbc::profile::TractorProfile;
use dbc::socketcan_bus::{SocketCanBus, classify_io, from_socketcan, to_socketcan};
use gateway::config::{FollowLaw, GatewayConfig};
use gateway::link::{Key, Signer, Verifier};
use gateway::lockstep::{GatewayNode, trace_csv};
use gateway::recorder::Recorder;
use gateway::safety_gate::GateState;
use gateway::slave::Slave;
use std::fs::File;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
enum Clock {
    /// Wall clock: bench tests with candump, real ECUs.
    Realtime,
    /// Simulated time driven by master-sim's BenchSync ticks (needs --iface).
    Lockstep,
}

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
enum Law {
    /// Sliding mode (paper Eqs. 5-13).
    Smc,
    /// PD baseline (paper Eqs. 29-30).
    Pd,
}

/// Slave-tractor control gateway: master link (UDP) <-> tractor CAN bus (J1939 / ISO 11783).
///
/// Silent until engaged by a fresh GOTO or FOLLOW command from the master; every command
/// passes the safety gate; any timeout or fault puts the tractor in the safe state (engine
/// released to idle, neutral, not steering) and logs why.
#[derive(Debug, Parser)]
#[command(name = "gateway", version, about, long_about)]
struct Args {
    /// SocketCAN interface (vcan0, can0, slcan0). Without one the gateway drives a simulated
    /// tractor (plant-vcan) on the in-process embedded bus.
    #[arg(long, short = 'i')]
    iface: Option<String>,
    /// UDP address to listen on for the master link.
    #[arg(long, default_value = "127.0.0.1:47800")]
    listen: SocketAddr,
    /// Pre-shared key file for the authenticated master link (make one with `keygen`).
    #[arg(long)]
    key: Option<PathBuf>,
    /// Accept unauthenticated master datagrams. Bench use only; warns once a minute.
    #[arg(long)]
    insecure: bool,
    /// Sender id this gateway signs its replies with.
    #[arg(long, default_value = "slave1")]
    sender_id: String,
    /// Gateway configuration file (TOML); defaults are documented in the README.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Tractor profile (TOML); default: the built-in mid-size robot tractor.
    #[arg(long)]
    profile: Option<PathBuf>,
    /// FOLLOW control law, overriding the configuration.
    #[arg(long, value_enum)]
    controller: Option<Law>,
    /// Clock: realtime (wall) or lockstep (simulated, from master-sim's BenchSync ticks).
    #[arg(long, value_enum, default_value = "realtime")]
    clock: Clock,
    /// Control period, s (TSC1 rate).
    #[arg(long, default_value_t = 0.01)]
    period: f64,
    /// Record every frame sent and received in candump -L format (replay with canplayer).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Write the control trace CSV here (lockstep).
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Stop after this many seconds of the chosen clock.
    #[arg(long)]
    duration: Option<f64>,
    /// Log filter, e.g. info or gateway=debug (RUST_LOG overrides); an unknown level is an error.
    #[arg(long, default_value = "info")]
    log: String,
    /// Rotate the --record file when it reaches this size, MB, in [1, 1e6]
    /// (gw.log -> gw.log.1 ... gw.log.9).
    #[arg(long, value_name = "MB")]
    record_max_mb: Option<f64>,
    /// Load a key file that group or others may read (tests only; refused otherwise).
    #[arg(long)]
    allow_insecure_key_permissions: bool,
}

/// Every option within its documented range, before anything starts.
fn check_args(args: &Args) -> Result<String, gateway::error::GatewayError> {
    use gateway::options as o;
    o::check_period(args.period)?;
    if let Some(d) = args.duration {
        o::check_duration(d)?;
    }
    if let Some(mb) = args.record_max_mb {
        o::check_record_max_mb(mb)?;
    }
    o::log_filter(&args.log, std::env::var("RUST_LOG").ok().as_deref())
}

fn main() {
    let args = Args::parse();
    let filter = match check_args(&args) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("gateway: {e}");
            std::process::exit(2);
        }
    };
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new(filter))
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    if let Err(e) = run(args) {
        // Printed once (not also through the log).
        eprintln!("gateway: {e}");
        std::process::exit(1);
    }
}

fn build_slave(args: &Args) -> Result<Slave, String> {
    let mut cfg = match &args.config {
        Some(p) => GatewayConfig::load(p).map_err(|e| e.to_string())?,
        None => GatewayConfig::default(),
    };
    if let Some(l) = args.controller {
        cfg.follow.law = match l {
            Law::Smc => FollowLaw::Smc,
            Law::Pd => FollowLaw::Pd,
        };
    }
    cfg.control_period_s = args.period;
    let profile = match &args.profile {
        Some(p) => TractorProfile::load(p).map_err(|e| e.to_string())?,
        None => TractorProfile::default_profile().map_err(|e| e.to_string())?,
    };
    let (verifier, signer) = match (&args.key, args.insecure) {
        (Some(path), _) => {
            let key = Key::load_with(path, args.allow_insecure_key_permissions)
                .map_err(|e| e.to_string())?;
            // Replies never reuse a sequence number across restarts: start from the µs clock.
            let first_seq = gateway::link::first_seq_now();
            let signer =
                Signer::new(&args.sender_id, key.clone(), first_seq).map_err(|e| e.to_string())?;
            (Verifier::new(key), Some(signer))
        }
        (None, true) => {
            tracing::warn!("master link is UNAUTHENTICATED (--insecure): any host on the network can command this tractor");
            (Verifier::insecure(), None)
        }
        (None, false) => return Err("no master-link key: give --key FILE (make one with `keygen`), or --insecure on a bench".into()),
    };
    Slave::new(cfg, profile, verifier, signer).map_err(|e| e.to_string())
}

fn wall_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

fn open_recorder(args: &Args, iface: &str) -> Result<Option<Recorder<File>>, String> {
    match &args.record {
        Some(p) => {
            let max = args.record_max_mb.map(|mb| (mb * 1e6) as u64);
            Recorder::create(p, iface, max)
                .map(Some)
                .map_err(|e| format!("record file {}: {e}", p.display()))
        }
        None => Ok(None),
    }
}

fn run(args: Args) -> Result<(), String> {
    let slave = build_slave(&args)?;
    match (args.clock, args.iface.clone()) {
        (Clock::Lockstep, Some(iface)) => run_lockstep(&args, slave, &iface),
        (Clock::Lockstep, None) => {
            Err("--clock lockstep needs --iface (the bench clock is master-sim on that bus)".into())
        }
        (Clock::Realtime, iface) => {
            let rt = tokio::runtime::Builder::new_current_thread()
                .enable_all()
                .build()
                .map_err(|e| e.to_string())?;
            rt.block_on(run_realtime(&args, slave, iface))
        }
    }
}

/// Lockstep: blocking socket, driven by BenchSync frames.
fn run_lockstep(args: &Args, slave: Slave, iface: &str) -> Result<(), String> {
    let mut bus = SocketCanBus::open(iface).map_err(|e| e.to_string())?;
    let udp = UdpSocket::bind(args.listen).map_err(|e| format!("UDP {}: {e}", args.listen))?;
    udp.set_nonblocking(true).map_err(|e| e.to_string())?;
    let mut rec = open_recorder(args, iface)?;
    let mut node = GatewayNode::new(
        slave,
        args.period,
        dbc::bench_sync::BENCH_ADDRESS - 1,
        args.trace.is_some(),
    );
    let mut master_addr: Option<SocketAddr> = None;
    let mut buf = [0u8; 2048];
    let mut last_activity = Instant::now();
    tracing::info!(iface, listen = %args.listen, "gateway in lockstep, waiting for the bench clock");
    while !node.finished() {
        let mut out: Vec<Frame> = Vec::new();
        loop {
            match udp.recv_from(&mut buf) {
                Ok((n, from)) => {
                    master_addr = Some(from);
                    out.extend(node.on_datagram(&buf[..n]));
                    last_activity = Instant::now();
                }
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) => return Err(format!("UDP: {e}")),
            }
        }
        match bus.receive_timeout(
            Duration::from_millis(if out.is_empty() { 2 } else { 0 })
                .max(Duration::from_micros(200)),
        ) {
            Ok(Some(f)) => {
                last_activity = Instant::now();
                if let Some(r) = rec.as_mut() {
                    let _ = r.record(node.time(), &f);
                }
                out.extend(node.on_frame(&f));
            }
            Ok(None) => {}
            Err(e) => tracing::warn!("CAN: {e}"),
        }
        for f in &out {
            send_insist(&mut bus, f)?;
            if let Some(r) = rec.as_mut() {
                let _ = r.record(node.time(), f);
            }
        }
        if let Some(addr) = master_addr {
            for r in node.take_replies() {
                let _ = udp.send_to(r.as_bytes(), addr);
            }
        }
        if last_activity.elapsed() > Duration::from_secs(30) {
            return Err("lockstep: no bench-clock activity for 30 s".into());
        }
    }
    if let Some(p) = &args.trace {
        std::fs::write(p, trace_csv(node.trace())).map_err(|e| e.to_string())?;
    }
    if let Some(r) = rec.as_mut() {
        let _ = r.flush();
    }
    let c = node.slave().gate().counts();
    tracing::info!(
        engaged = c.engaged,
        disengaged = c.disengaged,
        "lockstep run over"
    );
    eprintln!("gateway: {}", node.slave().link_report().summary());
    Ok(())
}

/// In lockstep a frame must not be lost: retry a full queue a bounded number of times.
fn send_insist(bus: &mut SocketCanBus, f: &Frame) -> Result<(), String> {
    for _ in 0..1000 {
        match bus.transmit(f) {
            Ok(()) => return Ok(()),
            Err(BusError::QueueFull) => std::thread::yield_now(),
            Err(e) => return Err(e.to_string()),
        }
    }
    Err("CAN transmit queue stayed full".into())
}

enum CanIo {
    Socket(socketcan::tokio::CanSocket),
    Down {
        retry_at: Instant,
        backoff: Duration,
    },
    Embedded(Box<EmbeddedSim>),
}

struct EmbeddedSim {
    gw: dbc::embedded_bus::EmbeddedEndpoint,
    plant_ep: dbc::embedded_bus::EmbeddedEndpoint,
    plant: plant_vcan::PlantEcus,
}

fn open_socket(iface: &str) -> Result<socketcan::tokio::CanSocket, BusError> {
    use socketcan::SocketOptions;
    let s = socketcan::tokio::CanSocket::open(iface).map_err(|e| classify_io(iface, &e))?;
    s.set_error_filter_accept_all()
        .map_err(|e| classify_io(iface, &e))?;
    Ok(s)
}

async fn run_realtime(args: &Args, mut slave: Slave, iface: Option<String>) -> Result<(), String> {
    let rcvbuf = slave.config().link.receive_buffer_bytes as usize;
    let (udp, granted) = gateway::link::udp::bind(args.listen, rcvbuf)
        .map_err(|e| format!("UDP {}: {e}", args.listen))?;
    tracing::info!(
        requested = rcvbuf,
        granted,
        "master link UDP receive buffer"
    );
    let udp = tokio::net::UdpSocket::from_std(udp).map_err(|e| format!("UDP: {e}"))?;
    let mut report = gateway::counters::PeriodicReport::default();
    let name = iface.clone().unwrap_or_else(|| "embedded".into());
    let mut rec = open_recorder(args, &name)?;
    // Realtime runs on UNIX time: the master stamps its status with the same (GNSS) clock, so
    // the slave can age it. Monotonic enough for a bench; a tractor's clock is GNSS-disciplined.
    let start = Instant::now();
    let t0 = wall_s();
    let now = |s: &Instant| t0 + s.elapsed().as_secs_f64();
    let mut io = match &iface {
        Some(i) => match open_socket(i) {
            Ok(s) => CanIo::Socket(s),
            Err(e) => {
                tracing::warn!("{e}; retrying");
                CanIo::Down {
                    retry_at: Instant::now(),
                    backoff: Duration::from_millis(100),
                }
            }
        },
        None => {
            tracing::warn!(
                "no --iface: driving a simulated tractor on the in-process embedded bus"
            );
            let bus = EmbeddedBus::new();
            let profile = TractorProfile::default_profile().map_err(|e| e.to_string())?;
            let plant = plant_vcan::PlantEcus::new(profile, plant_vcan::PlantConfig::default())
                .map_err(|e| e.to_string())?;
            CanIo::Embedded(Box::new(EmbeddedSim {
                gw: bus.endpoint(),
                plant_ep: bus.endpoint(),
                plant,
            }))
        }
    };
    let mut pending: Vec<Frame> = slave.start(t0);
    if let CanIo::Embedded(sim) = &mut io {
        for f in sim.plant.start(t0) {
            let _ = sim.plant_ep.transmit(&f);
        }
    }
    // Ticks stay on the control-period grid (a late tick does not push the later ones back).
    // A silent gateway whose claim stands has nothing to send: it ticks every 100 ms only, so
    // an idle gateway costs next to no CPU; a fresh command brings the 10 ms tick back at once.
    let period = Duration::from_secs_f64(args.period);
    let idle_period = Duration::from_millis(100).max(period);
    let mut next_tick = tokio::time::Instant::now();
    let mut buf = [0u8; 2048];
    let mut last_insecure_warn = Instant::now();
    let mut dropped_tx: u64 = 0;
    let mut jitter = Jitter::default();
    let mut link = LinkHealth::default();
    loop {
        let t_now = now(&start);
        if let Some(d) = args.duration
            && t_now - t0 >= d
        {
            break;
        }
        if args.insecure && last_insecure_warn.elapsed() >= Duration::from_secs(60) {
            tracing::warn!("master link still UNAUTHENTICATED (--insecure)");
            last_insecure_warn = Instant::now();
        }
        // Send what is pending (non-blocking; a full queue drops the frame and counts it).
        for f in pending.drain(..) {
            if let Some(r) = rec.as_mut() {
                let _ = r.record(wall_s(), &f);
            }
            match &mut io {
                CanIo::Socket(s) => {
                    let cf = to_socketcan(&f).map_err(|e| e.to_string())?;
                    match s.try_write_frame(cf) {
                        Ok(()) => link.confirm(&name),
                        Err(e) => match classify_io(&name, &e) {
                            BusError::QueueFull => dropped_tx += 1,
                            err => {
                                slave.on_bus_error(&err, t_now);
                                io = link.down(&err);
                            }
                        },
                    }
                }
                CanIo::Embedded(sim) => {
                    let _ = sim.gw.transmit(&f);
                }
                CanIo::Down { .. } => {}
            }
        }
        let mut socket_err: Option<BusError> = None;
        tokio::select! {
            _ = tokio::time::sleep_until(next_tick) => {
                let t = now(&start);
                let idle = !matches!(io, CanIo::Embedded(_))
                    && *slave.gate_state() == GateState::Silent
                    && slave.address().is_some();
                if idle {
                    jitter.pause();
                } else {
                    jitter.add(t);
                }
                let step = if idle { idle_period } else { period };
                next_tick += step;
                let now_i = tokio::time::Instant::now();
                if next_tick <= now_i {
                    let missed = (now_i - next_tick).as_nanos() / step.as_nanos().max(1) + 1;
                    next_tick += step * u32::try_from(missed).unwrap_or(u32::MAX);
                }
                if let CanIo::Down { retry_at, backoff } = &mut io
                    && Instant::now() >= *retry_at
                        && let Some(i) = &iface {
                            match open_socket(i) {
                                Ok(s) => { tracing::debug!("{i} reopened"); link.reopened = true; io = CanIo::Socket(s); }
                                Err(_) => { *backoff = (*backoff * 2).min(Duration::from_secs(2)); *retry_at = Instant::now() + *backoff; }
                            }
                        }
                if let CanIo::Embedded(sim) = &mut io {
                    while let Ok(Some(f)) = sim.plant_ep.receive() {
                        for r in sim.plant.on_frame(&f, t) { let _ = sim.plant_ep.transmit(&r); }
                    }
                    if let Ok(fb) = sim.plant.step(t, args.period) {
                        for f in fb { let _ = sim.plant_ep.transmit(&f); }
                    }
                    while let Ok(Some(f)) = sim.gw.receive() {
                        if let Some(r) = rec.as_mut() { let _ = r.record(wall_s(), &f); }
                        pending.extend(slave.on_frame(&f, t));
                    }
                }
                pending.extend(slave.tick(t));
                if let Some(line) = report.due(t, &slave.link_report()) {
                    tracing::info!("{line}");
                }
            }
            res = async {
                match &io { CanIo::Socket(s) => s.read_frame().await, _ => std::future::pending().await }
            } => {
                let t = now(&start);
                match res {
                    Ok(cf) => match from_socketcan(&cf) {
                        Ok(Some(f)) => {
                            link.confirm(&name);
                            if let Some(r) = rec.as_mut() { let _ = r.record(wall_s(), &f); }
                            pending.extend(slave.on_frame(&f, t));
                        }
                        Ok(None) => {}
                        Err(e) => { tracing::warn!("{e}"); slave.on_bus_error(&e, t); }
                    },
                    Err(e) => socket_err = Some(classify_io(&name, &e)),
                }
            }
            res = udp.recv_from(&mut buf) => {
                let t = now(&start);
                if let Ok((n, from)) = res
                    && let Some(reply) = slave.on_datagram(&buf[..n], t) {
                        let _ = udp.try_send_to(reply.as_bytes(), from);
                    }
                // Drain the socket to empty (bounded) so a flood cannot queue up behind us.
                gateway::link::udp::drain(&mut buf, |b| udp.try_recv_from(b), |d, from| {
                    if let Some(reply) = slave.on_datagram(d, t) {
                        let _ = udp.try_send_to(reply.as_bytes(), from);
                    }
                });
                if slave.gate().is_engaged() {
                    // Engaged by this datagram: back to the 10 ms tick now.
                    next_tick = next_tick.min(tokio::time::Instant::now() + period);
                }
            }
            _ = tokio::signal::ctrl_c() => { tracing::info!("interrupted"); break; }
        }
        if let Some(err) = socket_err {
            slave.on_bus_error(&err, now(&start));
            if matches!(err, BusError::InterfaceDown { .. } | BusError::Io(_)) {
                io = link.down(&err);
            }
        }
    }
    if let Some(r) = rec.as_mut() {
        let _ = r.flush();
    }
    let c = slave.gate().counts();
    let (mean, max) = jitter.stats(args.period);
    tracing::info!(
        engaged = c.engaged,
        disengaged = c.disengaged,
        tx_dropped = dropped_tx,
        jitter_mean_ms = mean * 1e3,
        jitter_max_ms = max * 1e3,
        "gateway stopped"
    );
    eprintln!(
        "control-period jitter: mean {:.3} ms, max {:.3} ms over {} periods",
        mean * 1e3,
        max * 1e3,
        jitter.n
    );
    eprintln!("gateway: {}", slave.link_report().summary());
    if let Some(r) = rec.as_ref() {
        eprintln!(
            "gateway: recorded {} lines in {} rotations, {} lost to write errors",
            r.lines(),
            r.rotations(),
            r.errors()
        );
    }
    Ok(())
}

/// Down / back reporting and the reopen backoff of the CAN interface: "down" is said once,
/// "back" only after a frame really went out or came in, and the backoff grows (0.1 s .. 2 s)
/// until then, so a socket that opens on a still-down interface neither spins nor lies.
#[derive(Debug)]
struct LinkHealth {
    backoff: Duration,
    reported_down: bool,
    reopened: bool,
}

impl Default for LinkHealth {
    fn default() -> Self {
        Self {
            backoff: Duration::from_millis(100),
            reported_down: false,
            reopened: false,
        }
    }
}

impl LinkHealth {
    fn down(&mut self, err: &BusError) -> CanIo {
        if !self.reported_down {
            tracing::warn!("{err}; holding the safe state and reopening with backoff");
            self.reported_down = true;
        }
        let wait = self.backoff;
        self.backoff = (self.backoff * 2).min(Duration::from_secs(2));
        self.reopened = false;
        CanIo::Down {
            retry_at: Instant::now() + wait,
            backoff: wait,
        }
    }

    fn confirm(&mut self, iface: &str) {
        if self.reopened {
            tracing::info!("{iface} is back");
            self.reopened = false;
            self.reported_down = false;
            self.backoff = Duration::from_millis(100);
        }
    }
}

/// Control-period jitter (deviation of tick spacing from the period).
#[derive(Debug, Default)]
struct Jitter {
    last: Option<f64>,
    sum: f64,
    max: f64,
    n: u64,
    gaps: Vec<f64>,
}

impl Jitter {
    /// Idle ticks are not control periods: forget the last tick.
    fn pause(&mut self) {
        self.last = None;
    }

    fn add(&mut self, t: f64) {
        if let Some(l) = self.last
            && self.gaps.len() < 1_000_000
        {
            self.gaps.push(t - l);
        }
        self.last = Some(t);
    }
    fn stats(&mut self, period: f64) -> (f64, f64) {
        for g in &self.gaps {
            let j = (g - period).abs();
            self.sum += j;
            self.max = self.max.max(j);
            self.n += 1;
        }
        if self.n == 0 {
            (0.0, 0.0)
        } else {
            (self.sum / self.n as f64, self.max)
        }
    }
}
