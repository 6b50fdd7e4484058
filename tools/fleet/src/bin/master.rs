//! `master`: the master node of a real vehicle (issue 23 item 1). It takes the vehicle's pose
//! from gpsd, from its own NMEA 2000 bus, or from the bench's simulated motion, and broadcasts
//! `M` at 2 Hz from the newest valid fix only: a fix older than 1 s, or a source saying "no
//! fix", stops the broadcast (a warning, a counter) so every slave times out into its safe
//! state (docs/master.md).
//!
//! The pure parts are `fleet::pose`; this file holds the sockets, the TCP connection, the CAN
//! socket, the clocks and the signals.

use clap::Parser;
use crossbeam_channel::{RecvTimeoutError, Sender, bounded};
use dbc::geo::LocalTangentPlane;
use fleet::field_map::FieldMap;
use fleet::master_link::{LinkOptions, master_state};
use fleet::operator::{CommandBoard, OPERATOR_JSON_VERSION, OperatorIntake, OperatorReply};
use fleet::pose::gpsd::{GpsdError, GpsdPose, LineSplitter, WATCH_REQUEST};
use fleet::pose::judge::{Decision, Judge};
use fleet::pose::n2k::N2kPose;
use fleet::pose::spec::PoseSpec;
use fleet::pose::{Fix, FixEvent};
use fleet::roster::{Roster, RosterEvent, parse_command};
use gateway::config::GatewayConfig;
use gateway::link::{LinkMessage, NodeId, Verifier};
use std::io::{Read, Write};
use std::net::{TcpStream, ToSocketAddrs, UdpSocket};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tools::master::MasterSim;
use zenoh::Wait;

/// Longest wait of the main loop between two looks at the stop flag and the clock.
const LOOP_WAIT: Duration = Duration::from_millis(20);
/// Pause before connecting to gpsd again.
const RECONNECT_PAUSE: Duration = Duration::from_secs(1);
/// A refused input is warned about at most this often (with the count since), s.
const WARN_EVERY_S: f64 = 5.0;

/// The master node of a real vehicle: its pose from gpsd, its own NMEA 2000 bus, or the
/// bench's simulation, broadcast as the link's `M` at 2 Hz from the newest valid fix only.
///
/// A fix older than 1 s (from its receipt, on this process's clock), a gpsd TPV with mode < 2
/// or an NMEA 2000 "not available" stops the broadcast with a warning, so that every slave
/// times out into its safe state; it resumes on the next fresh valid fix. SIGINT, SIGTERM,
/// SIGHUP or --duration end it with a summary of the counters on stderr.
#[derive(Debug, Parser)]
#[command(name = "master", version, about, long_about)]
struct Args {
    /// Where the pose comes from: `gpsd` (127.0.0.1:2947) or `gpsd:HOST:PORT` (gpsd's JSON:
    /// TPV, with the ATT heading of a receiver's HDT where present, else the TPV track);
    /// `can:IFACE` (NMEA 2000 PGNs 129025, 129026, 127250 from --gnss-source); `sim` (the
    /// scenario's simulated master path, as master-sim drives it).
    #[arg(long, value_name = "SOURCE")]
    pose: PoseSpec,
    /// --pose can: the GNSS receiver's source address; frames of the three PGNs from any
    /// other address are refused and counted. Decimal or 0x hex, 0..=253.
    #[arg(long, value_name = "ADDR", default_value = "0x1C", value_parser = parse_address)]
    gnss_source: u8,
    #[command(flatten)]
    out: LinkOptions,
    /// Another slave's master-link address, for a fleet without a broadcast address (each
    /// slave's gateway listening on its own unicast address): every datagram goes to --target
    /// and to each of these. Repeat for each.
    #[arg(long = "also-target", value_name = "ADDR")]
    also_target: Vec<std::net::SocketAddr>,
    /// --pose sim: the scenario whose master path is driven (name or TOML file).
    #[arg(long, default_value = "follow")]
    scenario: String,
    /// Gateway configuration file: only its field origin is used (--pose sim's path, and the
    /// plane of the published pose; without it, the first fix is the plane's origin).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Stop after this many seconds (default: run until SIGINT / SIGTERM / SIGHUP).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// A slave of the fleet's roster (its link id, the gateway's `link.slave_id`); repeat for
    /// each. Only these slaves' signed statuses are taken.
    #[arg(long = "slave", value_name = "ID")]
    slaves: Vec<String>,
    /// A Table 1 command for a roster slave: `SLAVE:follow:D:GAMMA` (m, deg),
    /// `SLAVE:goto:LAT:LON:HEADING` (deg) or `SLAVE:stop`; sent addressed to it, re-sent every
    /// 0.5 s until its status (SG / SF / SS) comes back, reported when not within 2 s, and sent
    /// again when it answers SS to a command in force. Repeat for each slave.
    #[arg(long = "command", value_name = "SPEC")]
    commands: Vec<String>,
    /// Publish the master's own state on zenoh (`tractor/<fleet>/<sender-id>/state`, 10 Hz):
    /// its newest fix, broadcasting or silent and why (the supervisor's page and audit trail
    /// show it; a silent master is drawn released, with the reason), and its roster's commands.
    #[arg(long)]
    telemetry: bool,
    /// An operator id (a supervisor's `--operator-id`): its signed requests on zenoh
    /// (`tractor/<fleet>/<sender-id>/operator`) command the roster's slaves, each answered on
    /// `.../operator-reply`; the roster's commands and their life go out on `.../commands`. With
    /// an operator, a slave that stops stays stopped until commanded again. Repeat for each
    /// (at most 8); needs --key and --slave.
    #[arg(long = "operator", value_name = "ID")]
    operators: Vec<String>,
    /// The field map (GeoJSON: the boundary and the no-go zones, docs/master.md): an operator's
    /// GOTO target must lie inside the boundary and outside every zone. Without it, within
    /// 2 km of the master.
    #[arg(long, value_name = "FILE")]
    field: Option<PathBuf>,
    /// Fleet name in the key expressions.
    #[arg(long, default_value = "fleet1")]
    fleet: String,
    #[command(flatten)]
    zenoh: gateway::io::telemetry_zenoh::ZenohOptions,
    #[arg(long, default_value = "info", help = dbc::log_filter::LOG_HELP)]
    log: String,
}

fn parse_address(s: &str) -> Result<u8, String> {
    let v = match s.strip_prefix("0x").or_else(|| s.strip_prefix("0X")) {
        Some(h) => u8::from_str_radix(h, 16),
        None => s.parse::<u8>(),
    }
    .map_err(|_| format!("{s:?}: not an address 0..=253 (decimal or 0x hex)"))?;
    if v > 253 {
        return Err(format!(
            "{s}: 254 and 255 are not source addresses (J1939-81)"
        ));
    }
    Ok(v)
}

/// Why master stopped early.
#[derive(Debug, thiserror::Error)]
enum MasterError {
    #[error("{0}")]
    Setup(String),
    #[error("UDP: {0}")]
    Udp(std::io::Error),
}

fn setup<E: std::fmt::Display>(e: E) -> MasterError {
    MasterError::Setup(e.to_string())
}

/// The master's clocks: monotonic seconds since the start (the 1 s rule is judged on it) and
/// the UNIX time they correspond to (the stamps of `M`).
#[derive(Debug, Clone, Copy)]
struct Clock {
    start: Instant,
    unix_at_start: f64,
}

impl Clock {
    fn new() -> Self {
        Self {
            start: Instant::now(),
            unix_at_start: SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64()),
        }
    }
    fn now(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }
    fn unix(&self, t: f64) -> f64 {
        self.unix_at_start + t
    }
}

/// What the reader threads pass to the main loop.
#[derive(Debug)]
enum Input {
    /// A line from gpsd (or a line over the bound), received at `t`.
    GpsdLine(Result<Vec<u8>, GpsdError>, f64),
    /// Connected to gpsd and asked for its reports.
    GpsdConnected,
    /// The connection to gpsd closed (`was_connected`) or could not be made.
    GpsdLost { was_connected: bool, why: String },
    /// A CAN frame received at `t`.
    Frame(dbc::Frame, f64),
    /// The CAN socket failed.
    CanError(String),
    /// An operator request (zenoh), received at `t`.
    Operator(Vec<u8>, f64),
    /// A datagram on the master's UDP socket (a slave's status), received at `t`.
    Status(Vec<u8>, f64),
}

/// Warns about refused inputs and failures at most every [`WARN_EVERY_S`] with the count since.
#[derive(Debug, Default)]
struct Warner {
    last_s: Option<f64>,
    since: u64,
}

impl Warner {
    fn refused(&mut self, t: f64, what: &str, e: &dyn std::fmt::Display) {
        self.since += 1;
        if self.last_s.is_none_or(|l| t - l >= WARN_EVERY_S) {
            tracing::warn!(
                "{what} refused: {e} ({} refused since the last warning)",
                self.since
            );
            self.last_s = Some(t);
            self.since = 0;
        } else {
            tracing::debug!("{what}: {e}");
        }
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Err(e) = tools::stderr_log::init(&args.log) {
        eprintln!("master: {e}");
        return ExitCode::from(2);
    }
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("master: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The pose source as the main loop drives it.
enum Source {
    Sim {
        sim: Box<MasterSim>,
        ltp: LocalTangentPlane,
    },
    Gpsd(GpsdPose),
    Can(N2kPose),
}

fn run(args: &Args) -> Result<(), MasterError> {
    args.out.check().map_err(setup)?;
    if let Some(d) = args.duration {
        gateway::config::within("--duration", d, 0.0, 1e7).map_err(setup)?;
    }
    let (mut link, key) = args.out.open(gateway::link::first_seq_now).map_err(setup)?;
    let slaves = args
        .slaves
        .iter()
        .map(|s| NodeId::new(s).map_err(|e| MasterError::Setup(format!("--slave {s:?}: {e}"))))
        .collect::<Result<Vec<_>, _>>()?;
    let orders = args
        .commands
        .iter()
        .map(|c| parse_command(c))
        .collect::<Result<Vec<_>, _>>()
        .map_err(setup)?;
    let mut roster = Roster::new(&slaves, &orders).map_err(setup)?;
    let mut intake = match (&args.operators[..], &key) {
        ([], _) => None,
        (_, None) => {
            return Err(MasterError::Setup(
                "--operator needs --key: an unauthenticated master takes no requests".into(),
            ));
        }
        (_, Some(_)) if slaves.is_empty() => {
            return Err(MasterError::Setup(
                "--operator needs the roster: give --slave ID for each slave".into(),
            ));
        }
        (ops, Some(k)) => {
            let field = match &args.field {
                Some(p) => {
                    let text =
                        dbc::side_file::read_to_string(p, dbc::side_file::FileKind::FieldMap)
                            .map_err(setup)?;
                    FieldMap::from_geojson(&text)
                        .map_err(|e| MasterError::Setup(format!("--field {}: {e}", p.display())))?
                }
                None => FieldMap::default(),
            };
            let mut reflected = vec![args.out.sender_id.clone()];
            reflected.extend(args.slaves.iter().cloned());
            roster.hold_after_stop();
            Some(
                OperatorIntake::new(k.clone(), ops, &reflected, field)
                    .map_err(|e| MasterError::Setup(format!("--operator: {e}")))?,
            )
        }
    };
    if args.field.is_some() && intake.is_none() {
        return Err(MasterError::Setup(
            "--field is the operators' field map: it needs --operator".into(),
        ));
    }
    let session = if args.telemetry || intake.is_some() {
        Some(gateway::io::telemetry_zenoh::open_session(&args.zenoh).map_err(setup)?)
    } else {
        None
    };
    let mut telemetry = match (&session, args.telemetry) {
        (Some(s), true) => Some(
            gateway::io::telemetry_zenoh::spawn_publisher(
                s.clone(),
                &args.fleet,
                &args.out.sender_id,
            )
            .map_err(setup)?,
        ),
        _ => None,
    };
    // The field plane of the published pose: the configuration's origin, else the first fix.
    let mut plane = match &args.config {
        Some(p) => {
            let cfg = GatewayConfig::load(p).map_err(setup)?;
            Some(
                LocalTangentPlane::new(cfg.origin.lat_deg, cfg.origin.lon_deg, 0.0)
                    .map_err(setup)?,
            )
        }
        None => None,
    };
    let mut state = OwnState::default();
    // The slaves' statuses: signed with the link key (plain with --insecure).
    let mut replies = key.map(Verifier::new);
    let udp = UdpSocket::bind(args.out.bind).map_err(MasterError::Udp)?;
    // A broadcast target (the field's WLAN) needs SO_BROADCAST; harmless otherwise.
    let _ = udp.set_broadcast(true);
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [
        signal_hook::consts::SIGINT,
        signal_hook::consts::SIGTERM,
        signal_hook::consts::SIGHUP,
    ] {
        signal_hook::flag::register(sig, Arc::clone(&stop)).map_err(setup)?;
    }
    let clock = Clock::new();
    // At most 256 lines of at most 16 KiB in flight: memory stays bounded whatever gpsd sends.
    let (tx, rx) = bounded::<Input>(256);
    // Operator requests: at most what the queue holds; the rest are dropped and counted.
    let requests_dropped = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let _requests = match (&session, &intake) {
        (Some(s), Some(_)) => {
            let tx = tx.clone();
            let dropped = Arc::clone(&requests_dropped);
            let key = fleet::operator::request_key(&args.fleet, &args.out.sender_id);
            tracing::info!("operator requests from {:?} on {key}", args.operators);
            Some(
                s.declare_subscriber(key)
                    .callback(move |sample| {
                        let bytes = sample.payload().to_bytes().to_vec();
                        if tx.try_send(Input::Operator(bytes, clock.now())).is_err() {
                            dropped.fetch_add(1, Ordering::Relaxed);
                        }
                    })
                    .wait()
                    .map_err(setup)?,
            )
        }
        _ => None,
    };
    // The slaves' statuses: a reader thread hands each datagram to the main loop as it comes
    // (the loop wakes for it; no polling delay between a status and its acknowledgement).
    if !slaves.is_empty() {
        udp.set_read_timeout(Some(Duration::from_millis(100)))
            .map_err(MasterError::Udp)?;
        let sock = udp.try_clone().map_err(MasterError::Udp)?;
        let tx = tx.clone();
        let stop = Arc::clone(&stop);
        std::thread::Builder::new()
            .name("statuses".into())
            .spawn(move || status_reader(&sock, clock, &tx, &stop))
            .map_err(setup)?;
    }
    let mut source = match &args.pose {
        PoseSpec::Sim => {
            let sc = tools::scenario::Scenario::load(&args.scenario).map_err(setup)?;
            let cfg = match &args.config {
                Some(p) => GatewayConfig::load(p).map_err(setup)?,
                None => GatewayConfig::default(),
            };
            let ltp = LocalTangentPlane::new(cfg.origin.lat_deg, cfg.origin.lon_deg, 0.0)
                .map_err(setup)?;
            Source::Sim {
                sim: Box::new(MasterSim::new(&sc, ltp)),
                ltp,
            }
        }
        PoseSpec::Gpsd { host, port } => {
            let (host, port) = (host.clone(), *port);
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("gpsd".into())
                .spawn(move || gpsd_reader(&host, port, clock, &tx, &stop))
                .map_err(setup)?;
            Source::Gpsd(GpsdPose::new())
        }
        PoseSpec::Can { iface } => {
            let bus = dbc::socketcan_bus::SocketCanBus::open(iface)
                .map_err(|e| MasterError::Setup(format!("CAN {iface}: {e}")))?;
            let stop = Arc::clone(&stop);
            std::thread::Builder::new()
                .name("can".into())
                .spawn(move || can_reader(bus, clock, &tx, &stop))
                .map_err(setup)?;
            Source::Can(N2kPose::new(args.gnss_source))
        }
    };
    tracing::info!(
        "master {}: pose {}, M to {} at 2 Hz from fixes at most 1 s old",
        args.out.sender_id,
        describe(&args.pose, args.gnss_source),
        args.out.target
    );
    let mut judge = Judge::new(0.0);
    // One for refused input, one for a failing source, one for failing sends.
    let (mut warn_input, mut warn_source, mut warn_send) =
        (Warner::default(), Warner::default(), Warner::default());
    let mut connects = 0u64;
    let mut lost = 0u64;
    let mut send_errors = 0u64;
    let mut heading_source = None;
    let mut outbox: Vec<(NodeId, LinkMessage)> = Vec::new();
    let mut events: Vec<RosterEvent> = Vec::new();
    let mut refused_replies = 0u64;
    loop {
        let now = clock.now();
        if stop.load(Ordering::Relaxed) || args.duration.is_some_and(|d| now >= d) {
            break;
        }
        let wait =
            Duration::from_secs_f64((judge.next_slot_s() - now).clamp(0.0, 1.0)).min(LOOP_WAIT);
        let first = match rx.recv_timeout(wait) {
            Ok(i) => Some(i),
            Err(RecvTimeoutError::Timeout) => None,
            Err(RecvTimeoutError::Disconnected) => {
                // The reader thread ended (only on stop); keep the clock going.
                std::thread::sleep(wait);
                None
            }
        };
        for input in first.into_iter().chain(rx.try_iter()) {
            let event = match (input, &mut source) {
                (Input::GpsdLine(line, t), Source::Gpsd(g)) => {
                    let line = match &line {
                        Ok(l) => Ok(&l[..]),
                        Err(e) => Err(e.clone()),
                    };
                    let r = g.on_line(line, t);
                    if g.heading_source() != heading_source {
                        heading_source = g.heading_source();
                        tracing::info!("gpsd: heading from {:?}", heading_source);
                    }
                    r.map_err(|e| warn_input.refused(t, "gpsd line refused", &e))
                        .ok()
                        .flatten()
                }
                (Input::GpsdConnected, Source::Gpsd(_)) => {
                    connects += 1;
                    tracing::info!("gpsd: connected, watching");
                    None
                }
                (Input::GpsdLost { was_connected, why }, Source::Gpsd(g)) => {
                    if was_connected {
                        lost += 1;
                        g.disconnected();
                        tracing::warn!("gpsd: {why}; connecting again every {RECONNECT_PAUSE:?}");
                    } else {
                        warn_source.refused(clock.now(), "gpsd connection failed", &why);
                    }
                    None
                }
                (Input::Frame(f, t), Source::Can(n)) => n
                    .on_frame(&f, t)
                    .map_err(|e| warn_input.refused(t, "NMEA 2000 frame refused", &e))
                    .ok()
                    .flatten(),
                (Input::CanError(why), _) => {
                    warn_source.refused(clock.now(), "CAN receive", &why);
                    None
                }
                (Input::Status(bytes, t), _) => {
                    let got = match &mut replies {
                        Some(v) => v.verify(&bytes).ok().map(|ok| (ok.sender, ok.message)),
                        None => None,
                    };
                    match got {
                        Some((from, msg)) if roster.has(&from) => {
                            events.extend(roster.on_status(&from, &msg, t));
                        }
                        _ => {
                            refused_replies += 1;
                            warn_input.refused(
                                t,
                                "status refused",
                                &"not authentic, or not from a roster slave",
                            );
                        }
                    }
                    None
                }
                (Input::Operator(bytes, t), _) => {
                    if let (Some(i), Some(s)) = (intake.as_mut(), &session) {
                        let master = state.fix.map(|f| (f.lat_deg, f.lon_deg));
                        let reply = on_request(i, &mut roster, &bytes, clock.unix(t), master);
                        if let Some(r) = reply {
                            let key = fleet::operator::reply_key(&args.fleet, &args.out.sender_id);
                            match serde_json::to_vec(&r) {
                                Ok(json) => {
                                    if let Err(e) = s.put(key, json).wait() {
                                        warn_send.refused(t, "operator reply not sent", &e);
                                    }
                                }
                                Err(e) => warn_send.refused(t, "operator reply", &e),
                            }
                        }
                    }
                    None
                }
                _ => None,
            };
            if let Some(e) = event {
                judge.on_event(e);
            }
        }
        let now = clock.now();
        if let Source::Sim { sim, ltp } = &mut source
            && now >= judge.next_slot_s()
        {
            sim.advance(now);
            let r = sim.row(0);
            let (lat, lon) = ltp.to_wgs84(r.x, r.y);
            match Fix::new(lat, lon, r.heading.to_degrees(), r.speed, now) {
                Ok(f) => judge.on_event(FixEvent::Valid(f)),
                Err(e) => warn_input.refused(now, "simulated pose refused", &e),
            }
        }
        match judge.decide(now) {
            Decision::Wait => {}
            Decision::AlreadySent => tracing::debug!("slot: the newest fix already went out"),
            Decision::Broadcast { fix, resumed } => {
                if resumed {
                    tracing::info!("M broadcast resumes: a fresh valid fix");
                }
                state.fix = Some(fix);
                state.silent = None;
                let m = master_state(&fix, clock.unix(fix.received_s));
                match link.encode(&m) {
                    Some(d) => {
                        if let Err(e) = send_all(&udp, args, d.as_bytes()) {
                            send_errors += 1;
                            warn_send.refused(now, "UDP send failed", &e);
                        }
                    }
                    None => warn_send.refused(
                        now,
                        "M not sent",
                        &"it does not format (sequence numbers exhausted?)",
                    ),
                }
            }
            Decision::Silent { why, stopped } => {
                state.silent = Some(why.to_string());
                if stopped {
                    tracing::warn!(
                        "M broadcast stopped: {why}; the slaves will time out into their safe state"
                    );
                } else {
                    tracing::debug!("silent slot: {why}");
                }
            }
        }
        if let Some(tx) = telemetry.as_mut()
            && clock.unix(now) >= state.next_publish
        {
            state.next_publish = clock.unix(now) + 0.1;
            if plane.is_none()
                && let Some(f) = state.fix
            {
                plane = LocalTangentPlane::new(f.lat_deg, f.lon_deg, 0.0).ok();
            }
            let s =
                state.vehicle_state(args, plane.as_ref(), &roster, clock.unix(now), tx.dropped());
            state.seq += 1;
            tx.offer(gateway::io::telemetry_zenoh::Outgoing::State(Box::new(s)));
        }
        // The command board, at the telemetry's rate: every slave's command and its life.
        if let (Some(s), Some(i)) = (&session, &intake)
            && clock.unix(now) >= state.next_board
        {
            state.next_board = clock.unix(now) + 0.1;
            let board = CommandBoard {
                v: OPERATOR_JSON_VERSION,
                master: args.out.sender_id.clone(),
                t_unix: clock.unix(now),
                commands: fleet::operator::board_entries(&roster, |t| clock.unix(t)),
                intake: i.counts(),
            };
            let key = fleet::operator::board_key(&args.fleet, &args.out.sender_id);
            if let Ok(json) = serde_json::to_vec(&board)
                && let Err(e) = s.put(key, json).wait()
            {
                warn_send.refused(now, "command board not published", &e);
            }
        }
        // The field map, every second (the page draws it; a page opened later gets it too).
        if let (Some(s), Some(i)) = (&session, &intake)
            && clock.unix(now) >= state.next_field
        {
            state.next_field = clock.unix(now) + 1.0;
            let key = fleet::operator::field_key(&args.fleet, &args.out.sender_id);
            if let Ok(json) = serde_json::to_vec(i.field())
                && let Err(e) = s.put(key, json).wait()
            {
                warn_send.refused(now, "field map not published", &e);
            }
        }
        if !slaves.is_empty() {
            // A slave engages FOLLOW or GOTO only with a fresh master state: the commands go
            // out once an M has (after it, in the same pass, on the same socket).
            outbox.clear();
            if judge.counters().broadcasts > 0 {
                roster.due(now, clock.unix(now), &mut outbox, &mut events);
            }
            for (to, m) in &outbox {
                match link.encode_to(Some(*to), m) {
                    Some(d) => {
                        if let Err(e) = send_all(&udp, args, d.as_bytes()) {
                            send_errors += 1;
                            warn_send.refused(now, "UDP send failed", &e);
                        }
                    }
                    None => warn_send.refused(now, "command not sent", &"it does not format"),
                }
            }
            for e in events.drain(..) {
                match e {
                    RosterEvent::Acknowledged {
                        slave,
                        command,
                        latency_s,
                        sends,
                    } => tracing::info!(
                        "{slave}: {command} acknowledged by its status after {:.3} s ({sends} sends)",
                        latency_s
                    ),
                    RosterEvent::NotAcknowledged {
                        slave,
                        command,
                        sends,
                    } => tracing::warn!(
                        "{slave}: {command} NOT acknowledged within 2 s ({sends} sends); still sending it every 0.5 s"
                    ),
                    RosterEvent::Reissued { slave, command } => tracing::warn!(
                        "{slave}: answered SS to its {command} in force (it stopped on its own): sending it again"
                    ),
                    RosterEvent::Stopped { slave, command } => tracing::warn!(
                        "{slave}: answered SS to its {command} in force: held stopped until the operator commands it again"
                    ),
                }
            }
        }
    }
    stop.store(true, Ordering::Relaxed);
    summary(args, &judge, &source, connects, lost, send_errors);
    if !slaves.is_empty() {
        eprintln!(
            "master: roster: {}; statuses refused {refused_replies}, unmatched {}, commands re-issued {}",
            roster.summary().join("; "),
            roster.unmatched,
            roster.reissued
        );
    }
    if let Some(i) = &intake {
        let c = i.counts();
        let l = i.link_counts();
        eprintln!(
            "master: operator requests: accepted {}, refused {} (link {}: bad tag {}, replayed {}, unknown sender {}, reflected {}, malformed {}; not a command {}, not addressed {}, unknown slave {}, stamp {}, target outside the field {}), dropped (queue full) {}",
            c.accepted,
            c.refused(),
            c.link,
            l.bad_tag,
            l.replayed,
            l.unknown_sender,
            l.reflected,
            l.malformed + l.bad_envelope,
            c.not_a_command,
            c.not_addressed,
            c.unknown_slave,
            c.stamp,
            c.target,
            requests_dropped.load(Ordering::Relaxed)
        );
    }
    Ok(())
}

/// Send one datagram to --target and every --also-target; the first failure.
fn send_all(udp: &UdpSocket, args: &Args, bytes: &[u8]) -> std::io::Result<()> {
    let mut first = Ok(());
    for a in std::iter::once(&args.out.target).chain(&args.also_target) {
        if let Err(e) = tools::bench_send::send_datagram(udp, *a, bytes)
            && first.is_ok()
        {
            first = Err(e);
        }
    }
    first
}

/// Judge one operator request and apply it when accepted; the answer to send (none for a
/// datagram the link refused: its sender cannot be trusted).
fn on_request(
    intake: &mut OperatorIntake,
    roster: &mut Roster,
    bytes: &[u8],
    now_unix: f64,
    master: Option<(f64, f64)>,
) -> Option<OperatorReply> {
    let (reply, outcome) = fleet::operator::apply(intake, roster, bytes, now_unix, master);
    match &outcome {
        Ok(req) => tracing::info!(
            "operator {} (seq {}): {} for {}",
            req.operator,
            req.seq,
            req.spec.name(),
            req.slave
        ),
        Err(e) => tracing::warn!("operator request refused: {e}"),
    }
    reply
}

/// What the master publishes about itself (`--telemetry`).
#[derive(Debug, Default)]
struct OwnState {
    /// The newest fix broadcast.
    fix: Option<Fix>,
    /// Why the broadcast is silent now (None: broadcasting).
    silent: Option<String>,
    seq: u64,
    next_publish: f64,
    next_board: f64,
    next_field: f64,
}

impl OwnState {
    fn vehicle_state(
        &self,
        args: &Args,
        plane: Option<&LocalTangentPlane>,
        roster: &Roster,
        now_unix: f64,
        dropped: u64,
    ) -> gateway::telemetry::VehicleState {
        use gateway::telemetry::*;
        let risk = gateway::control::risk_index::RiskParams::default();
        let pose = self.fix.zip(plane).map(|(f, p)| {
            let (x, y) = p.from_wgs84(f.lat_deg, f.lon_deg);
            PlanePose {
                x_m: x,
                y_m: y,
                heading_deg: f.heading_deg,
            }
        });
        let commands = roster.summary();
        let mode = match (&self.silent, commands.is_empty()) {
            (Some(_), _) => "silent".to_owned(),
            (None, true) => "broadcasting M".to_owned(),
            (None, false) => format!("broadcasting M; {}", commands.join("; ")),
        };
        VehicleState {
            v: TELEMETRY_VERSION,
            fleet: args.fleet.clone(),
            vehicle: args.out.sender_id.clone(),
            role: Role::Master,
            seq: self.seq,
            t_unix: now_unix,
            pose,
            lat_deg: self.fix.map(|f| f.lat_deg),
            lon_deg: self.fix.map(|f| f.lon_deg),
            speed_mps: self.fix.map(|f| f.speed_mps),
            mode,
            // Broadcasting is the master's engaged state; silent, its slaves time out.
            // Before its first fix it has released nothing: silent, not disengaged.
            gate: match (self.fix.is_some(), self.silent.is_some()) {
                (false, _) => Gate::Silent,
                (true, true) => Gate::Disengaged,
                (true, false) => Gate::Engaged,
            },
            disengage_reason: self.silent.clone(),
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
                telemetry_dropped: dropped,
                ..TelemetryCounters::default()
            },
            transitions: Vec::new(),
        }
    }
}

fn describe(p: &PoseSpec, gnss: u8) -> String {
    match p {
        PoseSpec::Sim => "sim".into(),
        PoseSpec::Gpsd { host, port } => format!("gpsd {host}:{port}"),
        PoseSpec::Can { iface } => format!("NMEA 2000 on {iface} from 0x{gnss:02X}"),
    }
}

fn summary(
    args: &Args,
    judge: &Judge,
    source: &Source,
    connects: u64,
    lost: u64,
    send_errors: u64,
) {
    let j = judge.counters();
    eprintln!(
        "master: pose {}; M sent {}, slots with the fix already sent {}, silent slots {}; stops: stale {}, no fix {}; resumes {}; fixes {}, no-fix reports {}, out of order {}; UDP send errors {}",
        describe(&args.pose, args.gnss_source),
        j.broadcasts,
        j.already_sent,
        j.silent_slots,
        j.stops_stale,
        j.stops_no_fix,
        j.resumes,
        j.fixes,
        j.no_fix_reports,
        j.out_of_order,
        send_errors
    );
    match source {
        Source::Gpsd(g) => {
            let c = g.counters();
            eprintln!(
                "master: gpsd: lines {}, TPV {} (no fix {}), ATT {}, other {}; fixes {}; refused {} (too long {}, malformed {}, incomplete {}, out of range {}); unpaired TPV {}; connects {}, connection lost {}",
                c.lines,
                c.tpv,
                c.tpv_no_fix,
                c.att,
                c.other,
                c.fixes,
                c.refused(),
                c.too_long,
                c.malformed,
                c.incomplete,
                c.out_of_range,
                c.unpaired,
                connects,
                lost
            );
        }
        Source::Can(n) => {
            let c = n.counters();
            eprintln!(
                "master: NMEA 2000: frames {}, fixes {}, not available {}; refused: wrong source {}, bad frames {}, incomplete {}, out of range {}",
                c.frames,
                c.fixes,
                c.not_available,
                c.wrong_source,
                c.bad_frames,
                c.incomplete,
                c.out_of_range
            );
        }
        Source::Sim { .. } => {}
    }
}

/// Connects to gpsd, asks for its reports and passes the lines on, until `stop`; connects
/// again after a failure or a close.
fn gpsd_reader(host: &str, port: u16, clock: Clock, tx: &Sender<Input>, stop: &AtomicBool) {
    let mut splitter = LineSplitter::new();
    let mut buf = [0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        match gpsd_connect(host, port) {
            Ok(mut stream) => {
                if tx.send(Input::GpsdConnected).is_err() {
                    return;
                }
                splitter.reset();
                let why = loop {
                    if stop.load(Ordering::Relaxed) {
                        return;
                    }
                    match stream.read(&mut buf) {
                        Ok(0) => break "gpsd closed the connection".to_string(),
                        Ok(n) => {
                            let t = clock.now();
                            let mut gone = false;
                            splitter.feed(&buf[..n], |line| {
                                let line = line.map(<[u8]>::to_vec);
                                gone |= tx.send(Input::GpsdLine(line, t)).is_err();
                            });
                            if gone {
                                return;
                            }
                        }
                        Err(e)
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::WouldBlock
                                    | std::io::ErrorKind::TimedOut
                                    | std::io::ErrorKind::Interrupted
                            ) => {}
                        Err(e) => break format!("reading from gpsd: {e}"),
                    }
                };
                let lost = Input::GpsdLost {
                    was_connected: true,
                    why,
                };
                if tx.send(lost).is_err() {
                    return;
                }
            }
            Err(why) => {
                let failed = Input::GpsdLost {
                    was_connected: false,
                    why,
                };
                if tx.send(failed).is_err() {
                    return;
                }
            }
        }
        std::thread::sleep(RECONNECT_PAUSE);
    }
}

fn gpsd_connect(host: &str, port: u16) -> Result<TcpStream, String> {
    let addr = (host, port)
        .to_socket_addrs()
        .map_err(|e| format!("gpsd {host}:{port}: {e}"))?
        .next()
        .ok_or_else(|| format!("gpsd {host}:{port}: no address"))?;
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(2))
        .map_err(|e| format!("gpsd {addr}: {e}"))?;
    s.set_read_timeout(Some(Duration::from_millis(200)))
        .and_then(|()| s.set_nodelay(true))
        .and_then(|()| s.write_all(WATCH_REQUEST.as_bytes()))
        .map_err(|e| format!("gpsd {addr}: {e}"))?;
    Ok(s)
}

/// Reads datagrams from the master's socket until `stop` and passes them on with their receipt
/// time (at most 512 bytes each: a status is at most 256).
fn status_reader(udp: &UdpSocket, clock: Clock, tx: &Sender<Input>, stop: &AtomicBool) {
    let mut buf = [0u8; 512];
    while !stop.load(Ordering::Relaxed) {
        match udp.recv_from(&mut buf) {
            Ok((n, _)) => {
                let bytes = buf.get(..n).unwrap_or(&[]).to_vec();
                if tx.send(Input::Status(bytes, clock.now())).is_err() {
                    return;
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                        | std::io::ErrorKind::ConnectionRefused
                ) => {}
            Err(_) => std::thread::sleep(Duration::from_millis(100)),
        }
    }
}

/// Reads frames until `stop` and passes them on with their receipt time.
fn can_reader(
    mut bus: dbc::socketcan_bus::SocketCanBus,
    clock: Clock,
    tx: &Sender<Input>,
    stop: &AtomicBool,
) {
    use dbc::bus::BusError;
    while !stop.load(Ordering::Relaxed) {
        let input = match bus.receive_timeout(Duration::from_millis(100)) {
            Ok(Some(f)) => Input::Frame(f, clock.now()),
            Ok(None) => continue,
            Err(BusError::ErrorFrame(e)) => Input::CanError(format!("error frame {e:?}")),
            Err(e) => {
                let i = Input::CanError(e.to_string());
                std::thread::sleep(Duration::from_millis(100));
                i
            }
        };
        if tx.send(input).is_err() {
            return;
        }
    }
}
