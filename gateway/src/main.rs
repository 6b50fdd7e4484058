//! `gateway`: the slave tractor's control gateway.
//!
//! Bridges the master's wireless link (UDP datagrams, Table 1 of the paper) to the tractor's
//! CAN bus (J1939 / ISO 11783), with the GOTO and FOLLOW controllers and the safety gate inside.

// Binary-only modules (not part of the library): the realtime service and its threads.
mod service;

use clap::{Parser, ValueEnum};
use dbc::Frame;
use dbc::bus::{Bus, BusError};
use dbc::profile::TractorProfile;
use dbc::socketcan_bus::SocketCanBus;
use gateway::config::{FollowLaw, GatewayConfig};
use gateway::io::recorder::{Direction, Recorder};
use gateway::link::{Key, Signer, Verifier};
use gateway::lockstep::{GatewayNode, trace_csv};
use gateway::safety::gate::StopCause;
use gateway::slave::Slave;
use std::fs::File;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// The example configuration: every key with its default, range and meaning
/// (`--print-default-config` prints it; a test checks that it parses to the defaults).
const DEFAULT_CONFIG_TOML: &str = include_str!("../examples/tractor-gateway.toml");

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
    /// Sender id this gateway signs its replies and state broadcasts with; sets the
    /// configuration's `link.slave_id` (default there: slave1).
    #[arg(long)]
    sender_id: Option<String>,
    /// UDP address the 2 Hz state broadcast `V` goes to (the fleet's broadcast or multicast
    /// address, e.g. 192.168.1.255:47800). Without it no state is broadcast (a pair).
    #[arg(long)]
    fleet_addr: Option<SocketAddr>,
    /// Gateway configuration file (TOML). Every key, its default, range and meaning:
    /// `gateway --print-default-config` (the same text as gateway/examples/tractor-gateway.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Print the default configuration (TOML, every key documented) and exit.
    #[arg(long)]
    print_default_config: bool,
    /// Tractor profile (TOML); default: the built-in mid-size robot tractor.
    #[arg(long)]
    profile: Option<PathBuf>,
    /// FOLLOW control law, overriding the configuration.
    #[arg(long, value_enum)]
    controller: Option<Law>,
    /// Clock: realtime (wall) or lockstep (simulated, from master-sim's BenchSync ticks).
    #[arg(long, value_enum, default_value = "realtime")]
    clock: Clock,
    /// Control period, s, in [0.001, 1] (TSC1 rate). Overrides `control_period_s` of the
    /// configuration only when given (default 0.01).
    #[arg(long)]
    period: Option<f64>,
    /// Realtime clock: run the control loop with SCHED_FIFO at this priority (1..=99) and lock
    /// memory; 0 = normal scheduling. Where the OS refuses: a warning, normal scheduling.
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=99))]
    realtime_priority: u8,
    /// Record every frame sent and received in candump -L format (replay with canplayer).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Write the control trace CSV here (lockstep).
    #[arg(long)]
    trace: Option<PathBuf>,
    /// Stop after this many seconds of the chosen clock.
    #[arg(long)]
    duration: Option<f64>,
    #[arg(long, default_value = "info", help = dbc::log_filter::LOG_HELP)]
    log: String,
    /// Rotate the --record file when it reaches this size, MB, in [1, 1e6]
    /// (gw.log -> gw.log.1 ... gw.log.9).
    #[arg(long, value_name = "MB")]
    record_max_mb: Option<f64>,
    /// Load a key file that group or others may read (tests only; refused otherwise).
    #[arg(long)]
    allow_insecure_key_permissions: bool,
    /// Publish fleet telemetry on zenoh: `tractor/<fleet>/<slave_id>/state` at 10 Hz and
    /// `…/signals` (the decoded CAN signals) at --signals-hz.
    #[arg(long)]
    telemetry: bool,
    /// Fleet name in the telemetry key expressions.
    #[arg(long, default_value = "fleet1")]
    fleet: String,
    /// Decoded CAN signals published per second, in [0.5, 50].
    #[arg(long, default_value_t = 5.0)]
    signals_hz: f64,
    /// Master-link transport: udp (the paper's; default) or zenoh (envelopes on
    /// `tractor/<fleet>/<slave_id>/link`, replies on `…/reply`; UDP stays open too).
    #[arg(long, value_enum, default_value = "udp")]
    link: LinkTransport,
    #[command(flatten)]
    zenoh: gateway::io::telemetry_zenoh::ZenohOptions,
}

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
enum LinkTransport {
    /// UDP datagrams (the paper's link).
    Udp,
    /// Zenoh payloads (plus UDP).
    Zenoh,
}

/// Every option within its documented range, before anything starts.
fn check_args(args: &Args) -> Result<String, gateway::error::GatewayError> {
    use gateway::options as o;
    if let Some(p) = args.period {
        o::check_period(p)?;
    }
    if let Some(d) = args.duration {
        o::check_duration(d)?;
    }
    if let Some(mb) = args.record_max_mb {
        o::check_record_max_mb(mb)?;
    }
    gateway::config::within("--signals-hz", args.signals_hz, 0.5, 50.0)?;
    if args.link == LinkTransport::Zenoh && !args.telemetry {
        return Err(gateway::error::GatewayError::Config {
            field: "--link",
            value: "zenoh".into(),
            why: "the zenoh link needs --telemetry (the zenoh session)",
        });
    }
    o::log_filter(&args.log, std::env::var("RUST_LOG").ok().as_deref())
}

fn main() -> ExitCode {
    let args = Args::parse();
    if args.print_default_config {
        print!("{DEFAULT_CONFIG_TOML}");
        return ExitCode::SUCCESS;
    }
    let filter = match check_args(&args) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("gateway: {e}");
            return ExitCode::from(2);
        }
    };
    // tracing's `Targets` filter: the `level` / `target=level` directives that
    // dbc::log_filter checked, without EnvFilter's regex engine in the build.
    let targets = match filter.parse::<tracing_subscriber::filter::Targets>() {
        Ok(t) => t,
        Err(e) => {
            eprintln!("gateway: --log {filter:?}: {e}");
            return ExitCode::from(2);
        }
    };
    {
        use tracing_subscriber::layer::SubscriberExt as _;
        use tracing_subscriber::util::SubscriberInitExt as _;
        tracing_subscriber::registry()
            .with(
                tracing_subscriber::fmt::layer()
                    .with_writer(std::io::stderr)
                    .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr())),
            )
            .with(targets)
            .init();
    }
    match run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("gateway: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The control period: `--period` when given, else the configuration's; within [1 ms, 1 s].
fn control_period(args: &Args, cfg: &GatewayConfig) -> Result<f64, String> {
    let p = args.period.unwrap_or(cfg.control_period_s);
    if !(p.is_finite() && (0.001..=1.0).contains(&p)) {
        return Err(format!(
            "control period {p} s is outside [0.001, 1] s ({})",
            if args.period.is_some() {
                "--period"
            } else {
                "control_period_s in the configuration"
            }
        ));
    }
    Ok(p)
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
    cfg.control_period_s = control_period(args, &cfg)?;
    if let Some(id) = &args.sender_id {
        cfg.link.slave_id.clone_from(id);
    }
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
                Signer::new(&cfg.link.slave_id, key.clone(), first_seq).map_err(|e| e.to_string())?;
            // Roles (masters, fleet, supervisors) are bound from the configuration by Slave::new.
            (Verifier::new(key), Some(signer))
        }
        (None, true) => {
            tracing::warn!("master link is UNAUTHENTICATED (--insecure): any host on the network can command this tractor");
            (Verifier::insecure(), None)
        }
        (None, false) => return Err("no master-link key: give --key FILE (make one with `keygen`), or --insecure on a bench".into()),
    };
    // The restart-safe link's floor: this run's start on the control loop's clock (lockstep:
    // the bench clock starts at 0; realtime: the wall clock, as the master's stamps).
    let started_s = match args.clock {
        Clock::Lockstep => 0.0,
        Clock::Realtime => std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64()),
    };
    Slave::new(cfg, profile, verifier, signer, started_s).map_err(|e| e.to_string())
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
    let period_s = slave.control_period_s();
    match (args.clock, args.iface.clone()) {
        (Clock::Lockstep, Some(iface)) => run_lockstep(&args, slave, &iface, period_s),
        (Clock::Lockstep, None) => {
            Err("--clock lockstep needs --iface (the bench clock is master-sim on that bus)".into())
        }
        (Clock::Realtime, iface) => {
            let rec = open_recorder(&args, iface.as_deref().unwrap_or("embedded"))?;
            #[cfg(feature = "telemetry")]
            let telemetry = args.telemetry.then(|| service::TelemetrySetup {
                zenoh: gateway::io::telemetry_zenoh::ZenohOptions {
                    mode: args.zenoh.mode.clone(),
                    connect: args.zenoh.connect.clone(),
                    listen: args.zenoh.listen.clone(),
                    no_multicast: args.zenoh.no_multicast,
                },
                tap: service::telemetry_tap::TapOptions {
                    fleet: args.fleet.clone(),
                    vehicle: args
                        .sender_id
                        .clone()
                        .unwrap_or_else(|| slave.config().link.slave_id.clone()),
                    link: match args.link {
                        LinkTransport::Udp => format!("udp/{}", args.listen),
                        LinkTransport::Zenoh => "zenoh".into(),
                    },
                    state_period_s: 0.1,
                    signals_period_s: 1.0 / args.signals_hz,
                },
                link_over_zenoh: args.link == LinkTransport::Zenoh,
            });
            #[cfg(not(feature = "telemetry"))]
            if args.telemetry {
                return Err("this gateway was built without the `telemetry` feature".into());
            }
            let opts = service::ServiceOptions {
                iface,
                listen: args.listen,
                period_s,
                duration_s: args.duration,
                insecure: args.insecure,
                realtime_priority: args.realtime_priority,
                fleet_addr: args.fleet_addr,
                #[cfg(feature = "telemetry")]
                telemetry,
            };
            let exit = service::run(&opts, slave, rec)?;
            match exit.error {
                Some(e) => Err(e),
                None => Ok(()),
            }
        }
    }
}

/// Lockstep: blocking socket, driven by BenchSync frames.
fn run_lockstep(args: &Args, slave: Slave, iface: &str, period_s: f64) -> Result<(), String> {
    let stop = service::stop_signals::StopSignals::install()
        .map_err(|e| format!("signal handlers: {e}"))?;
    let mut bus = SocketCanBus::open(iface).map_err(|e| e.to_string())?;
    bus.set_receive_own(true).map_err(|e| e.to_string())?;
    bus.set_filters(&gateway::j1939::read_filter::read_filters())
        .map_err(|e| e.to_string())?;
    // Commands before GatewayDone on every receiver (see dbc::realtime::pin_to_current_cpu).
    dbc::realtime::pin_for_lockstep();
    let udp = UdpSocket::bind(args.listen).map_err(|e| format!("UDP {}: {e}", args.listen))?;
    udp.set_nonblocking(true).map_err(|e| e.to_string())?;
    let mut rec = open_recorder(args, iface)?;
    let mut error_frames = gateway::j1939::error_frame_log::ErrorFrameLog::default();
    let mut node = GatewayNode::new(
        slave,
        period_s,
        dbc::bench_sync::BENCH_ADDRESS - 1,
        args.trace.is_some(),
    );
    // A fleet: V is made at the end of the control period and counted in GatewayDone, so the
    // bench clock (fleet-sim) relays every one at the same step as an in-process run.
    node.set_state_broadcast(args.fleet_addr.is_some());
    let mut master_addr: Option<SocketAddr> = None;
    let mut buf = [0u8; 2048];
    let mut last_activity = Instant::now();
    tracing::info!(iface, listen = %args.listen, "gateway in lockstep, waiting for the bench clock");
    while !node.finished() {
        if let Some(cause) = stop.requested() {
            let t = node.time();
            let frames = node.slave_mut().shutdown(t, cause);
            for f in &frames {
                send_insist(&mut bus, f)?;
                if let Some(r) = rec.as_mut() {
                    let _ = r.record(t, f, Direction::Tx);
                }
            }
            tracing::info!("stopping ({cause}): {} release frames sent", frames.len());
            break;
        }
        let mut out: Vec<Frame> = Vec::new();
        loop {
            match udp.recv_from(&mut buf) {
                Ok((n, from)) => {
                    master_addr = Some(from);
                    node.on_datagram(&buf[..n], &mut out);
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
                // Our own frames come back as echoes: recorded once, when sent.
                if let Some(r) = rec.as_mut()
                    && !node.is_own_echo(&f)
                {
                    let _ = r.record(node.time(), &f, Direction::Rx);
                }
                node.on_frame(&f, &mut out);
            }
            Ok(None) => {}
            Err(BusError::ErrorFrame(bits)) => {
                if let Some(w) = error_frames.on_error_frame(bits, node.time()) {
                    tracing::warn!("{w}");
                }
            }
            Err(e) => tracing::warn!("CAN: {e}"),
        }
        for f in &out {
            send_insist(&mut bus, f)?;
            if let Some(r) = rec.as_mut() {
                let _ = r.record(node.time(), f, Direction::Tx);
            }
        }
        if let Some(addr) = master_addr {
            for r in node.drain_replies() {
                let _ = udp.send_to(r.as_bytes(), addr);
            }
        }
        if let Some(addr) = args.fleet_addr {
            for d in node.drain_states() {
                let _ = udp.send_to(d.as_bytes(), addr);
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
        "lockstep run over ({})",
        StopCause::BenchEnded
    );
    eprintln!("{}", echo_summary(node.slave()));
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

/// The write-to-echo line of the summary (transmit confirmation).
pub(crate) fn echo_summary(slave: &Slave) -> String {
    let c = slave.confirmation();
    let l = c.latency();
    let n = c.counts();
    format!(
        "write-to-echo: p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms over {} echoes; lost commands {}, other {} (late echoes {})",
        l.p50_s * 1e3,
        l.p99_s * 1e3,
        l.max_s * 1e3,
        l.n,
        n.lost_commands,
        n.lost_other,
        n.late
    )
}
