//! The realtime service (binary only): the control loop on its own thread, fed by a CAN reader
//! thread and a UDP reader thread through bounded channels, on a fixed grid of deadlines.
//!
//! - The control thread owns the [`Slave`]; nothing else touches it. It waits for a frame, a
//!   datagram or its next deadline, whichever comes first. A late tick counts the periods it
//!   missed; the command due then goes out at once, once (never a burst).
//! - `--realtime-priority N` puts the process on SCHED_FIFO (threads inherit it) and locks its
//!   memory, where permitted; otherwise a one-line warning and normal scheduling.
//! - Every way out — a signal, `--duration`, a fatal error — sends one round of release frames,
//!   flushes the recorder and prints the summary.
//! - The socket receives our own frames once they are on the bus (`CAN_RAW_RECV_OWN_MSGS`, the
//!   transmit confirmation). The recorder writes a transmitted frame from that echo, with the
//!   kernel's time stamp (`T`): only frames that reached the bus are in the log; a received one
//!   also with the kernel's time stamp (`R`).

pub mod can_port;
pub mod interface_state;
pub mod stop_signals;
#[cfg(feature = "telemetry")]
pub mod telemetry_tap;

use can_port::{CanEvent, CanPort};
use dbc::Frame;
use dbc::bus::{Bus, BusError};
use dbc::embedded_bus::{EmbeddedBus, EmbeddedEndpoint};
use dbc::realtime::{DeadlineSchedule, PeriodStats, RealtimeOutcome};
use gateway::io::recorder::{Direction, Recorder};
use gateway::safety::gate::{GateState, StopCause};
use gateway::slave::Slave;
use std::fs::File;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use stop_signals::StopSignals;

/// Largest datagram read (the link's grammar allows far less; longer ones are truncated and
/// then rejected by the verifier).
const MAX_DATAGRAM: usize = 2048;
/// Queue depths between the reader threads and the control thread.
const CAN_QUEUE: usize = 4096;
const UDP_QUEUE: usize = 16384;
/// Datagrams handled per wake-up at most (then the loop looks at its deadline again).
const MAX_DRAIN: usize = gateway::io::udp::MAX_DRAIN;
/// How often the release round is retried while the transmit queue is full, 1 ms apart.
const RELEASE_RETRIES: u32 = 50;
/// How long the service waits for the release frames' echoes before it exits.
const ECHO_WAIT: Duration = Duration::from_millis(200);

/// What the service needs besides the slave.
#[derive(Debug)]
pub struct ServiceOptions {
    /// CAN interface; `None` = the simulated tractor on the in-process bus.
    pub iface: Option<String>,
    /// UDP address of the master link.
    pub listen: SocketAddr,
    /// Control period, s.
    pub period_s: f64,
    /// Stop after this long, s.
    pub duration_s: Option<f64>,
    /// Warn about the unauthenticated link once a minute.
    pub insecure: bool,
    /// SCHED_FIFO priority (0 = normal scheduling).
    pub realtime_priority: u8,
    /// Where our 2 Hz state broadcast `V` goes (the fleet's broadcast address); `None`: not sent.
    pub fleet_addr: Option<SocketAddr>,
    /// Fleet telemetry and the zenoh master link.
    #[cfg(feature = "telemetry")]
    pub telemetry: Option<TelemetrySetup>,
}

/// Telemetry on zenoh, and optionally the master link over zenoh too.
#[cfg(feature = "telemetry")]
#[derive(Debug)]
pub struct TelemetrySetup {
    /// How to join zenoh.
    pub zenoh: gateway::io::telemetry_zenoh::ZenohOptions,
    /// What to publish.
    pub tap: telemetry_tap::TapOptions,
    /// Also take master-link envelopes from `tractor/<fleet>/<vehicle>/link` and answer on
    /// `…/reply` (`--link zenoh`).
    pub link_over_zenoh: bool,
}

/// Where a master-link datagram came from, so the reply goes back the same way.
#[derive(Debug, Clone, Copy)]
enum Peer {
    Udp(SocketAddr),
    #[cfg(feature = "telemetry")]
    Zenoh,
}

/// The outcome of a run.
#[derive(Debug)]
pub struct ServiceExit {
    /// Why it stopped.
    pub cause: StopCause,
    /// The fatal error, when that was the cause.
    pub error: Option<String>,
}

fn wall_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// The simulated tractor of the no-`--iface` demo.
struct EmbeddedSim {
    gw: EmbeddedEndpoint,
    plant_ep: EmbeddedEndpoint,
    plant: plant_vcan::PlantEcus,
}

enum Io {
    Can(Arc<CanPort>),
    Embedded(Box<EmbeddedSim>),
}

/// Counters of the service loop.
#[derive(Debug, Default)]
struct Counts {
    tx_ok: u64,
    tx_queue_full: u64,
    tx_errors: u64,
    rx_frames: u64,
    datagrams: u64,
    datagrams_dropped: u64,
    record_errors: u64,
}

/// The service: its I/O, its recorder, its statistics.
struct Service {
    slave: Slave,
    io: Io,
    can_rx: crossbeam_channel::Receiver<CanEvent>,
    udp: UdpSocket,
    rec: Option<Recorder<File>>,
    iface_name: String,
    counts: Counts,
    down_reported: bool,
    error_frames: gateway::j1939::error_frame_log::ErrorFrameLog,
    t0_wall: f64,
    start: Instant,
    fleet_addr: Option<SocketAddr>,
    /// From a frame's kernel receive time stamp to the control thread applying it.
    rx_latency: PeriodStats,
    #[cfg(feature = "telemetry")]
    tap: Option<telemetry_tap::TelemetryTap>,
    #[cfg(feature = "telemetry")]
    zenoh_reply: Option<zenoh::pubsub::Publisher<'static>>,
}

impl Service {
    fn now_s(&self) -> f64 {
        self.t0_wall + self.start.elapsed().as_secs_f64()
    }

    fn record(&mut self, t: f64, f: &Frame, dir: Direction) {
        // A write error is counted and logged (rate-limited) by the recorder; control goes on.
        if let Some(r) = self.rec.as_mut()
            && r.record(t, f, dir).is_err()
        {
            self.counts.record_errors += 1;
        }
    }

    /// Send one frame; record it only once the socket accepted it.
    fn send(&mut self, f: &Frame) {
        let res = match &mut self.io {
            Io::Can(port) => port.write(f),
            Io::Embedded(sim) => sim.gw.transmit(f),
        };
        match res {
            Ok(()) => self.counts.tx_ok += 1,
            Err(BusError::QueueFull) => {
                self.counts.tx_queue_full += 1;
                if self.counts.tx_queue_full.is_power_of_two() {
                    tracing::warn!(
                        dropped = self.counts.tx_queue_full,
                        "transmit queue full: frame dropped"
                    );
                }
            }
            Err(e) => {
                self.counts.tx_errors += 1;
                let t = self.now_s();
                self.slave.on_bus_error(&e, t);
                self.report_down(&e);
            }
        }
    }

    fn send_all(&mut self, frames: Vec<Frame>) {
        for f in &frames {
            self.send(f);
        }
    }

    fn report_down(&mut self, e: &BusError) {
        if matches!(e, BusError::InterfaceDown { .. } | BusError::Io(_)) && !self.down_reported {
            tracing::warn!("{e}; holding the safe state and reopening with backoff");
            self.down_reported = true;
        }
    }

    fn on_can(&mut self, ev: CanEvent) {
        let t = self.now_s();
        match ev {
            CanEvent::Frame { frame, at_s } => {
                self.counts.rx_frames += 1;
                self.rx_latency.record(t - at_s);
                if self.down_reported {
                    tracing::info!("{} is back", self.iface_name);
                    self.down_reported = false;
                }
                // Our own frame back from the bus: recorded as transmitted, at its bus time.
                let dir = if self.slave.is_own_echo(&frame) {
                    Direction::Tx
                } else {
                    Direction::Rx
                };
                self.record(at_s, &frame, dir);
                #[cfg(feature = "telemetry")]
                if let Some(tap) = self.tap.as_mut() {
                    tap.on_frame(&frame);
                }
                let mut out = Vec::new();
                self.slave.on_frame(&frame, t, &mut out);
                self.send_all(out);
            }
            CanEvent::Error(e) => {
                if let BusError::ErrorFrame(bits) = e
                    && let Some(w) = self.error_frames.on_error_frame(bits, t)
                {
                    tracing::warn!("{w}");
                }
                self.slave.on_bus_error(&e, t);
                self.report_down(&e);
            }
            CanEvent::Reopened => tracing::debug!("{} reopened", self.iface_name),
        }
    }

    fn on_datagram(&mut self, bytes: &[u8], from: Peer) {
        self.counts.datagrams += 1;
        let t = self.now_s();
        if let Some(reply) = self.slave.on_datagram(bytes, t) {
            match from {
                Peer::Udp(addr) => {
                    let _ = self.udp.send_to(reply.as_bytes(), addr);
                }
                #[cfg(feature = "telemetry")]
                Peer::Zenoh => {
                    if let Some(p) = &self.zenoh_reply {
                        use zenoh::Wait;
                        let _ = p.put(reply.as_bytes().to_vec()).wait();
                    }
                }
            }
        }
    }

    /// One control period: the simulated tractor (demo mode) and the slave.
    fn tick(&mut self, period_s: f64) {
        let t = self.now_s();
        if let Io::Embedded(sim) = &mut self.io {
            while let Ok(Some(f)) = sim.plant_ep.receive() {
                for r in sim.plant.on_frame(&f, t) {
                    let _ = sim.plant_ep.transmit(&r);
                }
            }
            if let Ok(fb) = sim.plant.step(t, period_s) {
                for f in fb {
                    let _ = sim.plant_ep.transmit(&f);
                }
            }
            let mut rx = Vec::new();
            while let Ok(Some(f)) = sim.gw.receive() {
                rx.push(f);
            }
            for f in rx {
                self.counts.rx_frames += 1;
                let dir = if self.slave.is_own_echo(&f) {
                    Direction::Tx
                } else {
                    Direction::Rx
                };
                self.record(wall_s(), &f, dir);
                #[cfg(feature = "telemetry")]
                if let Some(tap) = self.tap.as_mut() {
                    tap.on_frame(&f);
                }
                let mut out = Vec::new();
                self.slave.on_frame(&f, t, &mut out);
                self.send_all(out);
            }
        }
        let mut out = Vec::new();
        self.slave.tick(t, &mut out);
        self.send_all(out);
        if let Some(addr) = self.fleet_addr
            && let Some(d) = self.slave.state_broadcast(t)
        {
            let _ = self.udp.send_to(d.as_bytes(), addr);
        }
        #[cfg(feature = "telemetry")]
        if let Some(tap) = self.tap.as_mut() {
            tap.tick(&self.slave, t);
        }
    }

    /// The last act: one round of release frames (retried briefly while the queue is full).
    fn release(&mut self, cause: StopCause) {
        let t = self.now_s();
        let frames = self.slave.shutdown(t, cause);
        let n = frames.len();
        let mut sent = 0;
        for f in &frames {
            for attempt in 0..=RELEASE_RETRIES {
                let res = match &mut self.io {
                    Io::Can(port) => port.write(f),
                    Io::Embedded(sim) => sim.gw.transmit(f),
                };
                match res {
                    Ok(()) => {
                        sent += 1;
                        self.counts.tx_ok += 1;
                        break;
                    }
                    Err(BusError::QueueFull) if attempt < RELEASE_RETRIES => {
                        std::thread::sleep(Duration::from_millis(1));
                    }
                    Err(e) => {
                        tracing::error!("release frame 0x{:08X} not sent: {e}", f.id());
                        break;
                    }
                }
            }
        }
        let echoed = self.await_echoes(&frames);
        if n > 0 {
            tracing::info!(
                "stopping ({cause}): released the tractor ({sent} of {n} release frames sent, {echoed} seen on the bus)"
            );
        } else {
            tracing::info!("stopping ({cause}): never engaged, nothing to release");
        }
    }
}

impl Service {
    /// After the release round: take what arrives for a bounded while (at most
    /// `ECHO_WAIT`), so that the release frames' own echoes reach the recorder; returns how
    /// many of `frames` came back.
    fn await_echoes(&mut self, frames: &[Frame]) -> usize {
        let end = Instant::now() + ECHO_WAIT;
        let mut seen = 0;
        while seen < frames.len() && Instant::now() < end {
            let ev = match &mut self.io {
                Io::Can(_) => match self.can_rx.recv_timeout(Duration::from_millis(5)) {
                    Ok(ev) => Some(ev),
                    Err(crossbeam_channel::RecvTimeoutError::Timeout) => None,
                    Err(crossbeam_channel::RecvTimeoutError::Disconnected) => break,
                },
                Io::Embedded(sim) => match sim.gw.receive() {
                    Ok(Some(frame)) => Some(CanEvent::Frame {
                        frame,
                        at_s: wall_s(),
                    }),
                    _ => break,
                },
            };
            let Some(CanEvent::Frame { frame, at_s }) = ev else {
                continue;
            };
            if frames.contains(&frame) && self.slave.is_own_echo(&frame) {
                seen += 1;
                self.record(at_s, &frame, Direction::Tx);
                let t = self.now_s();
                self.slave.on_frame(&frame, t, &mut Vec::new());
            } else {
                let dir = if self.slave.is_own_echo(&frame) {
                    Direction::Tx
                } else {
                    Direction::Rx
                };
                self.record(at_s, &frame, dir);
            }
        }
        seen
    }
}

/// Run the realtime service until a signal, `--duration` or a fatal error.
pub fn run(
    opts: &ServiceOptions,
    slave: Slave,
    rec: Option<Recorder<File>>,
) -> Result<ServiceExit, String> {
    let stop = StopSignals::install().map_err(|e| format!("signal handlers: {e}"))?;
    tracing::info!("control period {} s", opts.period_s);
    let rt = dbc::realtime::request_realtime(opts.realtime_priority);
    match &rt {
        RealtimeOutcome::NotPermitted { .. } => tracing::warn!("{rt}"),
        RealtimeOutcome::Fifo { .. } => tracing::info!("{rt}"),
        RealtimeOutcome::NotRequested => {}
    }
    // A large receive buffer (SO_RCVBUF), so a burst of junk does not push a master datagram
    // out of the kernel's queue; the reader thread drains it as fast as it fills.
    let rcvbuf = slave.config().link.receive_buffer_bytes as usize;
    let (udp, granted) = gateway::io::udp::bind(opts.listen, rcvbuf)
        .map_err(|e| format!("UDP {}: {e}", opts.listen))?;
    tracing::info!(
        requested = rcvbuf,
        granted,
        "master link UDP receive buffer"
    );
    udp.set_nonblocking(false).map_err(|e| e.to_string())?;
    udp.set_read_timeout(Some(Duration::from_millis(50)))
        .map_err(|e| e.to_string())?;
    let udp_rx_sock = udp.try_clone().map_err(|e| e.to_string())?;
    let (can_tx, can_rx) = crossbeam_channel::bounded::<CanEvent>(CAN_QUEUE);
    let (udp_tx, udp_rx) = crossbeam_channel::bounded::<(Vec<u8>, Peer)>(UDP_QUEUE);
    let running = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let udp_dropped = Arc::new(std::sync::atomic::AtomicU64::new(0));

    let iface_name = opts.iface.clone().unwrap_or_else(|| "embedded".into());
    let io = match &opts.iface {
        Some(i) => {
            if let Some(note) = interface_state::describe(i) {
                note.log();
            }
            let (port, err) = CanPort::open(i);
            if let Some(e) = err {
                tracing::warn!("{e}; retrying");
            }
            let reader = Arc::clone(&port);
            std::thread::Builder::new()
                .name("can-reader".into())
                .spawn(move || reader.read_loop(&can_tx))
                .map_err(|e| format!("CAN reader thread: {e}"))?;
            Io::Can(port)
        }
        None => {
            tracing::warn!(
                "no --iface: driving a simulated tractor on the in-process embedded bus"
            );
            drop(can_tx);
            let bus = EmbeddedBus::new();
            let mut gw = bus.endpoint();
            // Our own frames back, as CAN_RAW_RECV_OWN_MSGS gives them (transmit confirmation).
            gw.set_receive_own(true);
            let profile =
                dbc::profile::TractorProfile::default_profile().map_err(|e| e.to_string())?;
            // The simulated tractor stands at this gateway's field origin (a fleet of
            // simulated tractors on different origins stands on different strips).
            let origin = slave.config().origin;
            let plant_cfg = plant_vcan::PlantConfig {
                origin_lat_deg: origin.lat_deg,
                origin_lon_deg: origin.lon_deg,
                ..plant_vcan::PlantConfig::default()
            };
            let plant =
                plant_vcan::PlantEcus::new(profile, plant_cfg).map_err(|e| e.to_string())?;
            Io::Embedded(Box::new(EmbeddedSim {
                gw,
                plant_ep: bus.endpoint(),
                plant,
            }))
        }
    };
    #[cfg(feature = "telemetry")]
    let zenoh_parts = match &opts.telemetry {
        Some(setup) => Some(start_telemetry(setup, &udp_tx, &udp_dropped)?),
        None => None,
    };
    {
        let running = Arc::clone(&running);
        let dropped = Arc::clone(&udp_dropped);
        std::thread::Builder::new()
            .name("udp-reader".into())
            .spawn(move || {
                let mut buf = [0u8; MAX_DATAGRAM];
                while running.load(std::sync::atomic::Ordering::SeqCst) {
                    match udp_rx_sock.recv_from(&mut buf) {
                        Ok((n, from)) => {
                            let d = buf.get(..n).unwrap_or(&[]).to_vec();
                            match udp_tx.try_send((d, Peer::Udp(from))) {
                                Ok(()) => {}
                                Err(crossbeam_channel::TrySendError::Full(_)) => {
                                    dropped.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                                }
                                Err(crossbeam_channel::TrySendError::Disconnected(_)) => return,
                            }
                        }
                        Err(e)
                            if e.kind() == std::io::ErrorKind::WouldBlock
                                || e.kind() == std::io::ErrorKind::TimedOut => {}
                        Err(e) => {
                            tracing::warn!("UDP receive: {e}");
                            std::thread::sleep(Duration::from_millis(10));
                        }
                    }
                }
            })
            .map_err(|e| format!("UDP reader thread: {e}"))?;
    }

    // No CAN reader in the demo mode: its queue never delivers (a closed one would be ready
    // at once, every time, and spin the loop).
    let can_rx = if matches!(io, Io::Can(_)) {
        can_rx
    } else {
        crossbeam_channel::never()
    };
    let start = Instant::now();
    let mut svc = Service {
        slave,
        io,
        can_rx: can_rx.clone(),
        udp,
        rec,
        iface_name,
        counts: Counts::default(),
        down_reported: false,
        error_frames: gateway::j1939::error_frame_log::ErrorFrameLog::default(),
        t0_wall: wall_s(),
        start,
        fleet_addr: opts.fleet_addr,
        rx_latency: PeriodStats::new(0.0),
        #[cfg(feature = "telemetry")]
        tap: None,
        #[cfg(feature = "telemetry")]
        zenoh_reply: None,
    };
    #[cfg(feature = "telemetry")]
    let _zenoh_link_subscriber = match zenoh_parts {
        Some(parts) => {
            svc.tap = Some(parts.tap);
            svc.zenoh_reply = parts.reply;
            parts.subscriber
        }
        None => None,
    };
    if let Io::Embedded(sim) = &mut svc.io {
        for f in sim.plant.start(svc.t0_wall) {
            let _ = sim.plant_ep.transmit(&f);
        }
    }
    let t = svc.now_s();
    let first = svc.slave.start(t);
    svc.send_all(first);

    // A silent gateway whose claim stands has nothing to send: it ticks every 100 ms only; a
    // fresh command brings the control period back at once.
    let period = Duration::from_secs_f64(opts.period_s);
    let idle_period = Duration::from_millis(100).max(period);
    let mut schedule = DeadlineSchedule::new(Instant::now(), period);
    let mut periods = PeriodStats::new(opts.period_s);
    let mut last_insecure_warn = Instant::now();
    let mut report = gateway::counters::PeriodicReport::default();
    let exit = loop {
        if let Some(cause) = stop.requested() {
            break ServiceExit { cause, error: None };
        }
        if let Some(d) = opts.duration_s
            && start.elapsed().as_secs_f64() >= d
        {
            break ServiceExit {
                cause: StopCause::DurationOver,
                error: None,
            };
        }
        if opts.insecure && last_insecure_warn.elapsed() >= Duration::from_secs(60) {
            tracing::warn!("master link still UNAUTHENTICATED (--insecure)");
            last_insecure_warn = Instant::now();
        }
        let wait = schedule
            .next_deadline()
            .saturating_duration_since(Instant::now());
        let mut fatal: Option<String> = None;
        crossbeam_channel::select! {
            recv(can_rx) -> ev => match ev {
                Ok(ev) => svc.on_can(ev),
                Err(_) => if matches!(svc.io, Io::Can(_)) {
                    fatal = Some("the CAN reader thread ended".into());
                },
            },
            recv(udp_rx) -> d => match d {
                Ok((bytes, from)) => {
                    svc.on_datagram(&bytes, from);
                    // Drain what else waits (bounded), so a flood cannot queue up behind us.
                    for (bytes, from) in udp_rx.try_iter().take(MAX_DRAIN) {
                        svc.on_datagram(&bytes, from);
                    }
                    if svc.slave.gate().is_engaged() {
                        // Engaged by this datagram: back to the control period now.
                        schedule.set_period(period, Instant::now());
                    }
                }
                Err(_) => fatal = Some("the UDP reader thread ended".into()),
            },
            recv(stop.wake()) -> _ => {}
            default(wait) => {}
        }
        // A stop goes before the tick that may be due: the release round is the next thing
        // the gateway sends.
        if let Some(cause) = stop.requested() {
            break ServiceExit { cause, error: None };
        }
        if let Some(error) = fatal {
            break ServiceExit {
                cause: StopCause::FatalError,
                error: Some(error),
            };
        }
        let now = Instant::now();
        if schedule.is_due(now) {
            // Every frame the reader took off the socket before the tick is applied before
            // the tick judges feedback ages (bounded: a flood cannot hold the tick back).
            for ev in can_rx.try_iter().take(MAX_DRAIN) {
                svc.on_can(ev);
            }
            let idle = matches!(svc.io, Io::Can(_))
                && *svc.slave.gate_state() == GateState::Silent
                && svc.slave.address().is_some();
            if idle {
                periods.pause();
            } else {
                periods.tick(svc.now_s());
            }
            let missed = schedule.on_tick(now);
            if missed > 0 && !idle {
                tracing::debug!(
                    missed,
                    "control period(s) missed: the due command goes out now"
                );
            }
            svc.tick(opts.period_s);
            let t = svc.now_s();
            if let Some(line) = report.due(t, &svc.slave.link_report()) {
                tracing::info!("{line}");
            }
            schedule.set_period(if idle { idle_period } else { period }, now);
        }
    };
    running.store(false, std::sync::atomic::Ordering::SeqCst);
    svc.counts.datagrams_dropped = udp_dropped.load(std::sync::atomic::Ordering::Relaxed);
    if let Some(e) = &exit.error {
        tracing::error!("{e}");
    }
    svc.release(exit.cause);
    if let Io::Can(port) = &svc.io {
        port.stop();
    }
    if let Some(r) = svc.rec.as_mut()
        && let Err(e) = r.flush()
    {
        tracing::error!("recorder flush failed: {e}");
    }
    let c = svc.slave.gate().counts();
    let p = periods.summary();
    tracing::info!(
        engaged = c.engaged,
        disengaged = c.disengaged,
        tx_ok = svc.counts.tx_ok,
        tx_dropped = svc.counts.tx_queue_full,
        tx_errors = svc.counts.tx_errors,
        rx_frames = svc.counts.rx_frames,
        datagrams = svc.counts.datagrams,
        datagrams_dropped = svc.counts.datagrams_dropped,
        record_errors = svc.counts.record_errors,
        missed_periods = schedule.missed(),
        "gateway stopped ({})",
        exit.cause
    );
    eprintln!(
        "control-period jitter: mean {:.3} ms, max {:.3} ms over {} periods",
        p.mean_jitter_s * 1e3,
        p.max_jitter_s * 1e3,
        p.n
    );
    eprintln!(
        "control period: {p}; {} missed periods ({rt})",
        schedule.missed()
    );
    let lat = &svc.rx_latency;
    eprintln!(
        "CAN receive latency (kernel time stamp to the control thread): p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms over {} frames",
        lat.quantile(0.5) * 1e3,
        lat.quantile(0.99) * 1e3,
        lat.summary().max_s * 1e3,
        lat.summary().n
    );
    eprintln!("{}", crate::echo_summary(&svc.slave));
    eprintln!("gateway: {}", svc.slave.link_report().summary());
    if let Some(r) = svc.rec.as_ref() {
        eprintln!(
            "gateway: recorded {} lines in {} rotations, {} lost to write errors",
            r.lines(),
            r.rotations(),
            r.errors()
        );
    }
    Ok(exit)
}

/// The telemetry tap, and for `--link zenoh` the link's subscriber and reply publisher.
#[cfg(feature = "telemetry")]
struct ZenohParts {
    tap: telemetry_tap::TelemetryTap,
    subscriber: Option<zenoh::pubsub::Subscriber<()>>,
    reply: Option<zenoh::pubsub::Publisher<'static>>,
}

/// Open the zenoh session, start the publisher thread; with the link over zenoh, feed its
/// envelopes into the same bounded queue as the UDP datagrams (drops counted the same way).
#[cfg(feature = "telemetry")]
fn start_telemetry(
    setup: &TelemetrySetup,
    link_tx: &crossbeam_channel::Sender<(Vec<u8>, Peer)>,
    dropped: &Arc<std::sync::atomic::AtomicU64>,
) -> Result<ZenohParts, String> {
    use gateway::telemetry::key_expr;
    use zenoh::Wait;
    let session = gateway::io::telemetry_zenoh::open_session(&setup.zenoh)?;
    let (fleet, vehicle) = (&setup.tap.fleet, &setup.tap.vehicle);
    let (subscriber, reply) = if setup.link_over_zenoh {
        let tx = link_tx.clone();
        let dropped = Arc::clone(dropped);
        let sub = session
            .declare_subscriber(key_expr(fleet, vehicle, "link"))
            .callback(move |sample| {
                let bytes = sample.payload().to_bytes();
                if bytes.len() > MAX_DATAGRAM {
                    // Longer than any datagram we read: cut as the UDP reader would.
                    let _ = tx.try_send((bytes[..MAX_DATAGRAM].to_vec(), Peer::Zenoh));
                    return;
                }
                if tx.try_send((bytes.to_vec(), Peer::Zenoh)).is_err() {
                    dropped.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            })
            .wait()
            .map_err(|e| format!("zenoh link subscriber: {e}"))?;
        let reply = session
            .declare_publisher(key_expr(fleet, vehicle, "reply"))
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .express(true)
            .wait()
            .map_err(|e| format!("zenoh reply publisher: {e}"))?;
        tracing::info!(
            key = %key_expr(fleet, vehicle, "link"),
            "master link also over zenoh (same authenticated envelope)"
        );
        (Some(sub), Some(reply))
    } else {
        (None, None)
    };
    let sender = gateway::io::telemetry_zenoh::spawn_publisher(session, fleet, vehicle)?;
    tracing::info!(
        key = %key_expr(fleet, vehicle, "state"),
        "publishing telemetry on zenoh"
    );
    Ok(ZenohParts {
        tap: telemetry_tap::TelemetryTap::new(setup.tap.clone(), sender),
        subscriber,
        reply,
    })
}
