//! `master-sim`: the master tractor as a process. It drives the scenario's straight path on its
//! speed schedule and sends its state (`M`), the scenario's command and situation requests to
//! the slave's gateway over UDP, signed with the link key.
//!
//! Realtime: every 10 ms of wall clock. Lockstep: it is the bench clock on the CAN bus
//! (`dbc::bench_sync`), stepping exactly as `tools::runner::run_embedded` does: per step the
//! datagrams first, then the Tick frame, then it waits for the gateway's `GatewayDone`.

use clap::{Parser, ValueEnum};
use dbc::bus::BusError;
use dbc::geo::LocalTangentPlane;
use dbc::socketcan_bus::SocketCanBus;
use gateway::config::GatewayConfig;
use gateway::link::{LinkMessage, Verifier};
use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tools::master::{MasterLink, MasterNode, MasterRow, MasterSim};
use tools::scenario::Scenario;

/// Realtime period of the master's loop, s.
const REALTIME_PERIOD_S: f64 = 0.01;
/// Lockstep: longest wall-clock wait for the gateway to finish a step.
const STEP_TIMEOUT: Duration = Duration::from_secs(10);

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
enum Clock {
    /// Wall clock, a loop every 10 ms.
    Realtime,
    /// Bench clock of a lockstep run on --iface.
    Lockstep,
}

/// The master tractor for bench runs: scenario motion and messages to the slave's gateway.
///
/// Scenarios: follow, goto-static, goto-slowdown, goto-pathchange, or a scenario TOML file.
#[derive(Debug, Parser)]
#[command(name = "master-sim", version, about, long_about)]
struct Args {
    /// Scenario name or TOML file.
    scenario: String,
    #[command(flatten)]
    out: fleet::master_link::LinkOptions,
    /// The gateway's sender id: only its signed replies are believed (its SS after a link
    /// timeout makes the master re-issue its command).
    #[arg(long, default_value = "slave1")]
    slave_id: String,
    /// realtime (wall clock) or lockstep (bench clock on --iface).
    #[arg(long, value_enum, default_value = "realtime")]
    clock: Clock,
    /// CAN interface of the bench clock (lockstep).
    #[arg(long, short = 'i')]
    iface: Option<String>,
    /// Realtime: Unix time, s, at which the scenario's clock reads 0 (the command goes out at
    /// epoch + command_at_s). Messages are stamped in Unix (GNSS) time, as the gateway ages them.
    /// Default: this process's start; give the same epoch to a restarted master to continue.
    #[arg(long, value_name = "UNIX_S")]
    epoch: Option<f64>,
    /// Write the master's truth CSV here (step,t,x,y,heading,speed).
    #[arg(long, value_name = "FILE.csv")]
    truth: Option<PathBuf>,
    /// Send a stop command (CS) at this time, s.
    #[arg(long, value_name = "S")]
    stop_at: Option<f64>,
    /// Send nothing at all from this time on, s (fault tests).
    #[arg(long, value_name = "S")]
    silent_from: Option<f64>,
    /// Override the scenario's duration after the command, s.
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Gateway configuration file (only its field origin is used, to place the master).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Realtime clock: send with SCHED_FIFO at this priority (1..=99) and locked memory;
    /// 0 = normal scheduling (a warning where the OS refuses).
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=99))]
    realtime_priority: u8,
    /// Publish the master's state on zenoh (`tractor/<fleet>/<sender-id>/state`, 10 Hz,
    /// with its risk ellipse), realtime clock.
    #[arg(long)]
    telemetry: bool,
    /// Fleet name in the key expressions.
    #[arg(long, default_value = "fleet1")]
    fleet: String,
    /// Master-link transport: udp (default) or zenoh (`tractor/<fleet>/<slave-id>/link`,
    /// replies on `…/reply`; needs --telemetry for the session). Realtime clock.
    #[arg(long, default_value = "udp", value_parser = ["udp", "zenoh"])]
    link: String,
    #[command(flatten)]
    zenoh: gateway::io::telemetry_zenoh::ZenohOptions,
    #[arg(long, default_value = "info,zenoh=warn", help = dbc::log_filter::LOG_HELP)]
    log: String,
}

/// The zenoh side of a realtime run: the telemetry publisher and, for `--link zenoh`, the
/// link's publisher and its replies.
struct ZenohSide {
    telemetry: gateway::io::telemetry_zenoh::TelemetrySender,
    link: Option<(
        zenoh::pubsub::Publisher<'static>,
        crossbeam_channel::Receiver<Vec<u8>>,
    )>,
    _replies: Option<zenoh::pubsub::Subscriber<()>>,
    seq: u64,
    next_state: f64,
}

fn open_zenoh(args: &Args) -> Result<Option<ZenohSide>, MasterSimError> {
    use gateway::telemetry::key_expr;
    use zenoh::Wait;
    if !args.telemetry {
        if args.link == "zenoh" {
            return Err(MasterSimError::Setup(
                "--link zenoh needs --telemetry (the zenoh session)".into(),
            ));
        }
        return Ok(None);
    }
    let session =
        gateway::io::telemetry_zenoh::open_session(&gateway::io::telemetry_zenoh::ZenohOptions {
            mode: args.zenoh.mode.clone(),
            connect: args.zenoh.connect.clone(),
            listen: args.zenoh.listen.clone(),
            no_multicast: args.zenoh.no_multicast,
        })
        .map_err(MasterSimError::Setup)?;
    let (link, replies) = if args.link == "zenoh" {
        let publisher = session
            .declare_publisher(key_expr(&args.fleet, &args.slave_id, "link"))
            .express(true)
            .wait()
            .map_err(setup)?;
        let (tx, rx) = crossbeam_channel::bounded::<Vec<u8>>(1024);
        let sub = session
            .declare_subscriber(key_expr(&args.fleet, &args.slave_id, "reply"))
            .callback(move |s| {
                let _ = tx.try_send(s.payload().to_bytes().to_vec());
            })
            .wait()
            .map_err(setup)?;
        (Some((publisher, rx)), Some(sub))
    } else {
        (None, None)
    };
    let telemetry =
        gateway::io::telemetry_zenoh::spawn_publisher(session, &args.fleet, &args.out.sender_id)
            .map_err(MasterSimError::Setup)?;
    Ok(Some(ZenohSide {
        telemetry,
        link,
        _replies: replies,
        seq: 0,
        next_state: 0.0,
    }))
}

impl ZenohSide {
    /// Publish the master's state when due (10 Hz).
    fn publish(
        &mut self,
        args: &Args,
        ltp: &LocalTangentPlane,
        row: &MasterRow,
        now_unix: f64,
        commanded: bool,
    ) {
        use gateway::telemetry::*;
        if now_unix < self.next_state {
            return;
        }
        self.next_state = now_unix + 0.1;
        let risk = gateway::control::risk_index::RiskParams::default();
        let wgs = ltp.to_wgs84(row.x, row.y);
        let s = VehicleState {
            v: TELEMETRY_VERSION,
            fleet: args.fleet.clone(),
            vehicle: args.out.sender_id.clone(),
            role: Role::Master,
            seq: self.seq,
            t_unix: now_unix,
            pose: Some(PlanePose {
                x_m: row.x,
                y_m: row.y,
                heading_deg: row.heading.to_degrees().rem_euclid(360.0),
            }),
            lat_deg: Some(wgs.0),
            lon_deg: Some(wgs.1),
            speed_mps: Some(row.speed),
            mode: if commanded { "commanding" } else { "standing" }.into(),
            gate: Gate::Engaged,
            disengage_reason: None,
            link_age_s: None,
            stale_feedback: Vec::new(),
            risk: None,
            risk_ellipse: Some(RiskEllipse {
                sigma_x_m: risk.sigma_x_m,
                sigma_y_m: risk.sigma_y_m,
            }),
            target: None,
            path: Vec::new(),
            lateral_error_m: None,
            spacing_error_m: None,
            link: None,
            counters: TelemetryCounters {
                telemetry_dropped: self.telemetry.dropped(),
                ..TelemetryCounters::default()
            },
            transitions: Vec::new(),
        };
        self.seq += 1;
        self.telemetry
            .offer(gateway::io::telemetry_zenoh::Outgoing::State(Box::new(s)));
    }
}

/// Why master-sim stopped.
#[derive(Debug, thiserror::Error)]
enum MasterSimError {
    #[error("{0}")]
    Setup(String),
    #[error("CAN {iface}: {source}")]
    Can { iface: String, source: BusError },
    #[error("UDP: {0}")]
    Udp(std::io::Error),
    #[error(
        "lockstep: no GatewayDone({step}) from the gateway within {secs} s: is the gateway running with --clock lockstep on this bus, and plant-vcan too?"
    )]
    Stalled { step: u32, secs: u64 },
    #[error("{path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
}

/// Every time option finite and within [0, 1e7] s (the duration within a scenario's
/// [0, 1e6] s); the epoch within [0, 1e10] s.
fn check_args(args: &Args) -> Result<(), MasterSimError> {
    use gateway::config::within;
    let e = |e: gateway::error::GatewayError| MasterSimError::Setup(e.to_string());
    if let Some(v) = args.duration {
        within("--duration", v, 0.0, 1e6).map_err(e)?;
    }
    for (name, v) in [
        ("--stop-at", args.stop_at),
        ("--silent-from", args.silent_from),
    ] {
        if let Some(v) = v {
            within(name, v, 0.0, 1e7).map_err(e)?;
        }
    }
    if let Some(v) = args.epoch {
        within("--epoch", v, 0.0, 1e10).map_err(e)?;
    }
    for (option, id) in [
        ("--sender-id", &args.out.sender_id),
        ("--slave-id", &args.slave_id),
    ] {
        gateway::link::check_sender(id)
            .map_err(|err| MasterSimError::Setup(format!("{option}: {err}")))?;
    }
    // The gateway refuses a command signed with its own id (a reflection), and a reply
    // verifier that believes our own id would take our datagrams for the gateway's.
    if args.out.sender_id == args.slave_id {
        return Err(MasterSimError::Setup(format!(
            "--sender-id = {:?}: the master's id must differ from --slave-id (the gateway's id, {:?})",
            args.out.sender_id, args.slave_id
        )));
    }
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Err(e) = tools::stderr_log::init(&args.log) {
        eprintln!("master-sim: {e}");
        return ExitCode::from(2);
    }
    match check_args(&args).and_then(|()| run(&args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("master-sim: {e}");
            ExitCode::FAILURE
        }
    }
}

fn setup<E: std::fmt::Display>(e: E) -> MasterSimError {
    MasterSimError::Setup(e.to_string())
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

fn run(args: &Args) -> Result<(), MasterSimError> {
    let mut sc = Scenario::load(&args.scenario).map_err(setup)?;
    if let Some(d) = args.duration {
        sc.duration_s = d;
        sc.validate().map_err(setup)?;
    }
    let cfg = match &args.config {
        Some(p) => GatewayConfig::load(p).map_err(setup)?,
        None => GatewayConfig::default(),
    };
    let ltp = LocalTangentPlane::new(cfg.origin.lat_deg, cfg.origin.lon_deg, 0.0).map_err(setup)?;
    let mut sim = MasterSim::new(&sc, ltp);
    let (link, key) = args.out.open(gateway::link::first_seq_now).map_err(setup)?;
    match key {
        Some(key) => {
            let replies =
                Verifier::with_allowed_senders(key, &[args.slave_id.as_str()]).map_err(setup)?;
            sim.set_reply_verifier(replies);
        }
        None => sim.accept_plain_replies(),
    }
    let udp = UdpSocket::bind(args.out.bind).map_err(MasterSimError::Udp)?;
    udp.set_nonblocking(true).map_err(MasterSimError::Udp)?;
    // The truth is streamed to disk row by row: memory stays constant over any run length.
    let mut truth = match &args.truth {
        Some(p) => Some(TruthWriter::create(p)?),
        None => None,
    };
    let (steps, replies) = match args.clock {
        Clock::Realtime => run_realtime(args, &sc, &ltp, sim, link, &udp, &mut truth)?,
        Clock::Lockstep => {
            let iface = args.iface.as_deref().ok_or_else(|| {
                MasterSimError::Setup(
                    "--clock lockstep needs --iface (the bus of the bench clock)".into(),
                )
            })?;
            run_lockstep(args, &sc, sim, link, &udp, iface, &mut truth)?
        }
    };
    if let Some(t) = truth.as_mut() {
        t.finish()?;
    }
    eprintln!("master-sim: {steps} steps, {replies} replies from the gateway");
    Ok(())
}

/// The truth CSV (step,t,x,y,heading,speed), written as the run goes.
struct TruthWriter {
    path: String,
    out: std::io::BufWriter<std::fs::File>,
}

impl TruthWriter {
    fn create(p: &std::path::Path) -> Result<Self, MasterSimError> {
        let path = p.display().to_string();
        let f = std::fs::File::create(p).map_err(|source| MasterSimError::Write {
            path: path.clone(),
            source,
        })?;
        let mut w = Self {
            path,
            out: std::io::BufWriter::new(f),
        };
        w.write_str("step,t,x,y,heading,speed\n")?;
        Ok(w)
    }

    fn write_str(&mut self, s: &str) -> Result<(), MasterSimError> {
        self.out
            .write_all(s.as_bytes())
            .map_err(|source| MasterSimError::Write {
                path: self.path.clone(),
                source,
            })
    }

    fn row(&mut self, r: &MasterRow) -> Result<(), MasterSimError> {
        self.write_str(&format!(
            "{},{:?},{:?},{:?},{:?},{:?}\n",
            r.step, r.t, r.x, r.y, r.heading, r.speed
        ))
    }

    fn finish(&mut self) -> Result<(), MasterSimError> {
        self.out.flush().map_err(|source| MasterSimError::Write {
            path: self.path.clone(),
            source,
        })
    }
}

/// Take every reply waiting on the socket; returns how many.
fn drain_replies(udp: &UdpSocket, mut each: impl FnMut(&[u8])) -> Result<u64, MasterSimError> {
    let mut buf = [0u8; 2048];
    let mut n = 0;
    loop {
        match udp.recv_from(&mut buf) {
            Ok((len, _)) => {
                n += 1;
                each(&buf[..len]);
            }
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return Ok(n),
            // A gateway not (yet) listening makes loopback answer ICMP port-unreachable.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
            Err(e) => return Err(MasterSimError::Udp(e)),
        }
    }
}

fn send(udp: &UdpSocket, to: SocketAddr, d: &str) -> Result<(), MasterSimError> {
    tools::bench_send::send_datagram(udp, to, d.as_bytes()).map_err(MasterSimError::Udp)
}

fn run_realtime(
    args: &Args,
    sc: &Scenario,
    ltp: &LocalTangentPlane,
    mut sim: MasterSim,
    mut link: MasterLink,
    udp: &UdpSocket,
    truth: &mut Option<TruthWriter>,
) -> Result<(u32, u64), MasterSimError> {
    let rt = dbc::realtime::request_realtime(args.realtime_priority);
    match &rt {
        dbc::realtime::RealtimeOutcome::NotPermitted { .. } => tracing::warn!("{rt}"),
        dbc::realtime::RealtimeOutcome::Fifo { .. } => tracing::info!("{rt}"),
        dbc::realtime::RealtimeOutcome::NotRequested => {}
    }
    let mut zside = open_zenoh(args)?;
    let epoch = args.epoch.unwrap_or_else(unix_now);
    // The gateway runs on UNIX (GNSS) time: stamp the messages on it.
    sim.set_epoch(epoch);
    let end = sc.command_at_s + sc.duration_s;
    let period = Duration::from_secs_f64(REALTIME_PERIOD_S);
    let mut replies = 0u64;
    let mut stop_sent = false;
    let mut step = 0u32;
    let mut next = Instant::now();
    loop {
        let t = unix_now() - epoch;
        if t >= end {
            break;
        }
        sim.advance(t);
        if let Some(w) = truth.as_mut() {
            w.row(&sim.row(step))?;
        }
        let mut msgs: Vec<LinkMessage> = sim.due(t);
        if let Some(s) = args.stop_at
            && !stop_sent
            && t >= s
        {
            stop_sent = true;
            msgs.push(sim.stop(t));
        }
        let silent = args.silent_from.is_some_and(|s| t >= s);
        if !silent {
            for m in &msgs {
                if let Some(d) = link.encode(m) {
                    match zside.as_ref().and_then(|z| z.link.as_ref()) {
                        Some((p, _)) => {
                            use zenoh::Wait;
                            if let Err(e) = p.put(d.as_bytes().to_vec()).wait() {
                                tracing::warn!("zenoh link: {e}");
                            }
                        }
                        None => send(udp, args.out.target, &d)?,
                    }
                }
            }
        }
        replies += drain_replies(udp, |r| {
            tracing::debug!(reply = %String::from_utf8_lossy(r), "reply");
            sim.on_reply(r, t);
        })?;
        if let Some(z) = zside.as_mut() {
            if let Some((_, rx)) = &z.link {
                for r in rx.try_iter() {
                    replies += 1;
                    sim.on_reply(&r, t);
                }
            }
            if !silent {
                z.publish(args, ltp, &sim.row(step), unix_now(), t >= sc.command_at_s);
            }
        }
        step = step.wrapping_add(1);
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else if now - next > Duration::from_millis(100) {
            next = now; // far behind (a stalled host): skip ahead rather than burst
        }
    }
    Ok((step, replies))
}

/// Transmit a lockstep frame (retried on a full queue: it must not be lost).
fn send_frame(bus: &mut SocketCanBus, f: &dbc::Frame) -> Result<(), MasterSimError> {
    tools::bench_send::transmit_insisting(bus, f).map_err(|source| MasterSimError::Can {
        iface: bus.iface().to_string(),
        source,
    })
}

fn run_lockstep(
    args: &Args,
    sc: &Scenario,
    sim: MasterSim,
    link: MasterLink,
    udp: &UdpSocket,
    iface: &str,
    truth: &mut Option<TruthWriter>,
) -> Result<(u32, u64), MasterSimError> {
    let can = |source| MasterSimError::Can {
        iface: iface.to_string(),
        source,
    };
    let mut bus = SocketCanBus::open(iface).map_err(can)?;
    // Datagrams before their Tick on every receiver (see dbc::realtime::pin_to_current_cpu).
    dbc::realtime::pin_for_lockstep();
    let mut master = MasterNode::new(sim, link, sc.dt_s);
    master.set_keep_truth(false);
    let steps = sc.steps();
    let started = Instant::now();
    let mut stop_sent = false;
    for k in 0..=steps {
        let t = f64::from(k) * sc.dt_s;
        let mut extra = Vec::new();
        if let Some(s) = args.stop_at
            && !stop_sent
            && t + 1e-9 >= s
        {
            stop_sent = true;
            extra.push(master.sim.stop(t));
        }
        let silent = args.silent_from.is_some_and(|s| t >= s);
        // Datagrams first, then the tick: the gateway runs step k only once it has both.
        let (dgs, tick) = master.begin_step_with(k, &extra, silent);
        for d in dgs {
            send(udp, args.out.target, d)?;
        }
        if let (Some(w), Some(r)) = (truth.as_mut(), master.truth().last()) {
            w.row(r)?;
        }
        if let Some(f) = tick {
            send_frame(&mut bus, &f)?;
        }
        let deadline = Instant::now() + STEP_TIMEOUT;
        loop {
            let now = Instant::now();
            if now >= deadline {
                return Err(MasterSimError::Stalled {
                    step: k,
                    secs: STEP_TIMEOUT.as_secs(),
                });
            }
            match bus.receive_timeout(deadline - now) {
                Ok(Some(f)) => {
                    if master.on_frame(&f) {
                        break;
                    }
                }
                Ok(None) => {}
                // Error frames and the like: not ours to act on; the deadline bounds the wait.
                Err(BusError::ErrorFrame(_)) | Err(BusError::BusOff) => {}
                Err(e) => return Err(can(e)),
            }
        }
        drain_replies(udp, |r| master.on_reply(r))?;
    }
    if let Some(e) = master.end_frame(steps) {
        send_frame(&mut bus, &e)?;
    }
    // Replies to the last steps may still be in flight.
    std::thread::sleep(Duration::from_millis(20));
    drain_replies(udp, |r| master.on_reply(r))?;
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "master-sim: lockstep {} steps ({:.1} simulated s) in {:.2} s wall: {:.2} simulated s per wall s",
        steps + 1,
        f64::from(steps) * sc.dt_s,
        wall,
        f64::from(steps) * sc.dt_s / wall.max(1e-9)
    );
    Ok((steps + 1, master.replies()))
}
