//! `plant-vcan`: the virtual tractor's four ECUs (engine, transmission, steering controller,
//! GNSS) on a SocketCAN interface.
//!
//! Two clocks: `realtime` steps the model every `--period` of wall-clock time (a deadline
//! sleep, never a busy loop); `lockstep` steps only when the bench clock's `Tick` frame arrives
//! (`dbc::bench_sync`), so a run on vcan0 repeats bit for bit and matches the embedded-bus run.

use clap::{Parser, ValueEnum};
use dbc::Frame;
use dbc::bus::{Bus, BusError};
use dbc::profile::TractorProfile;
use dbc::socketcan_bus::SocketCanBus;
use plant_vcan::lockstep::{PlantNode, TRUTH_HEADER, TruthRow, truth_csv, truth_line};
use plant_vcan::{EcuRole, FaultConfig, PlantConfig, PlantEcus, PlantError};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Source address of the plant's bench-sync frames in lockstep (tools' `PLANT_SYNC_SA`).
const PLANT_SYNC_SA: u8 = 0xF7;
/// Lockstep gives up when no frame at all arrived for this long.
const LOCKSTEP_SILENCE: Duration = Duration::from_secs(30);
/// How often a lockstep send is retried while the transmit queue is full.
const LOCKSTEP_TX_RETRIES: u32 = 200;
/// Pause between those retries (lets the kernel drain the queue; not a spin).
const LOCKSTEP_TX_PAUSE: Duration = Duration::from_micros(250);
/// First and longest wait before reopening an interface that went down.
const REOPEN_FIRST: Duration = Duration::from_millis(100);
const REOPEN_MAX: Duration = Duration::from_secs(5);
/// Realtime: behind the schedule by more than this, the plant skips ahead instead of catching up.
const MAX_CATCH_UP: Duration = Duration::from_secs(5);
/// Realtime: a status line this often.
const STATUS_EVERY_S: f64 = 10.0;

/// Which clock drives the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Clock {
    /// Step every --period of wall-clock time.
    Realtime,
    /// Step on each bench-sync Tick frame; exit on End.
    Lockstep,
}

/// The virtual tractor's ECUs on a SocketCAN bus.
///
/// Claims the J1939 addresses of the engine (0x00), transmission (0x03), steering controller
/// (0x13) and GNSS (0x1C), reads TSC1 / TC1 / guidance curvature commands (counter and checksum
/// checked, stale streams dropped to idle / neutral / straight) and sends EEC1, ETC2, WBSD,
/// GBSD, AGMI and the NMEA 2000 position, COG/SOG and heading at their standard rates.
///
/// The plant needs a SocketCAN interface (e.g. `sudo ip link add dev vcan0 type vcan && sudo ip
/// link set up vcan0`, or `tools/vcan-run`). Without one, use the in-process embedded bus: the
/// `scenario` tool and the gateway's demo mode run the same plant in their own process.
#[derive(Debug, Parser)]
#[command(name = "plant-vcan", version, about, long_about, verbatim_doc_comment)]
struct Cli {
    /// SocketCAN interface the ECUs sit on (vcan0, can0, ...). Required.
    #[arg(long, value_name = "IFACE")]
    iface: Option<String>,

    /// realtime: step every --period on the wall clock; lockstep: step on bench-sync Tick
    /// frames from the bench clock, exit on End.
    #[arg(long, value_enum, default_value_t = Clock::Realtime)]
    clock: Clock,

    /// Tractor profile (TOML: geometry, steering, engine, transmission, drivetrain table).
    /// Default: the built-in profile dbc/profiles/tractor.toml.
    #[arg(long, value_name = "FILE")]
    profile: Option<PathBuf>,

    /// Initial position east of the field origin, m.
    #[arg(
        long,
        value_name = "M",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    start_x: f64,

    /// Initial position north of the field origin, m.
    #[arg(
        long,
        value_name = "M",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    start_y: f64,

    /// Initial heading, degrees from north, clockwise positive.
    #[arg(
        long,
        value_name = "DEG",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    start_heading: f64,

    /// Initial ground speed, m/s (>= 0): the drivetrain starts at the nearest table setting
    /// (engine rpm, gear) in steady state.
    #[arg(long, value_name = "MPS", default_value_t = 0.0)]
    start_speed: f64,

    /// Hold the initial pose and speed until the first accepted speed-control TSC1 (a scenario
    /// that starts "already moving" at the moment the gateway engages).
    #[arg(long)]
    hold_until_commanded: bool,

    /// Also play the ISOBUS tractor ECU (TECU class 3) at this address (default 240 = 0xF0,
    /// its preferred address): it takes Machine Selected Speed Commands (PGN 64835), picks
    /// engine speed and gear from the drivetrain table, and answers with Machine Selected
    /// Speed (PGN 61474). For the gateway's `isobus-tecu` command profile.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "240")]
    tecu: Option<u8>,

    /// Latitude of the field origin (X east / Y north plane), degrees. Default 43.0731.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    origin_lat: Option<f64>,

    /// Longitude of the field origin, degrees. Default 141.3375.
    #[arg(long, value_name = "DEG", allow_negative_numbers = true)]
    origin_lon: Option<f64>,

    /// Model step, s (realtime: also the wall-clock period; lockstep: time per Tick).
    #[arg(long, value_name = "S", default_value_t = 0.01)]
    period: f64,

    /// Write the ground truth (one row per step: pose, slip, yaw rate, speed, rpm, gear, wheel
    /// angle, curvature) to this CSV file.
    #[arg(long, value_name = "FILE.csv")]
    truth: Option<PathBuf>,

    /// Realtime only: stop after this many seconds (default: run until killed).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,

    /// Fault: fraction of outgoing feedback frames dropped, 0..1.
    #[arg(long, value_name = "F", default_value_t = 0.0)]
    drop_fraction: f64,

    /// Fault: extra delay of every outgoing feedback frame, s.
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    extra_delay_s: f64,

    /// Fault: the GNSS position freezes (repeats) from this time on, s.
    #[arg(long, value_name = "S")]
    freeze_gnss_at: Option<f64>,

    /// Fault: Gaussian GNSS position noise, 1 sigma per axis, m.
    #[arg(long, value_name = "M", default_value_t = 0.0)]
    gnss_noise_m: f64,

    /// Fault: the GNSS position jumps east by --gnss-jump-m from this time on, s.
    #[arg(long, value_name = "S")]
    gnss_jump_at: Option<f64>,

    /// Fault: size of the GNSS jump, m (east; negative = west).
    #[arg(
        long,
        value_name = "M",
        default_value_t = 0.0,
        allow_negative_numbers = true
    )]
    gnss_jump_m: f64,

    /// Fault: this ECU stops sending (engine, transmission, steering, gnss) at --stop-ecu-at.
    #[arg(long, value_name = "ECU")]
    stop_ecu: Option<EcuRole>,

    /// A scripted driver, the human stand-in of a master vehicle (realtime only): one row per
    /// line, `T SPEED CURVATURE` (s since the start, wished ground speed m/s, curvature 1/m as
    /// AGSC signs it); from each row's time the driver holds that speed (through the engine
    /// governor and one gear shift at a time) and curvature (through the steering actuator).
    /// With it, commands from the bus are overridden every step.
    #[arg(long, value_name = "FILE")]
    drive: Option<PathBuf>,

    /// Fault: when the --stop-ecu ECU stops, s.
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    stop_ecu_at: f64,

    /// Seed of the fault RNG (drops, noise); the same seed repeats the same faults.
    #[arg(long, value_name = "N", default_value_t = 0)]
    fault_seed: u64,

    /// Realtime only: run the model loop with SCHED_FIFO at this priority (1..=99) and lock
    /// memory; 0 = normal scheduling. Where the OS refuses, a one-line warning and normal
    /// scheduling.
    #[arg(long, value_name = "N", default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..=99))]
    realtime_priority: u8,
    #[command(flatten)]
    disobey: DisobeyArgs,

    #[arg(long, value_name = "FILTER", default_value = "info", help = dbc::log_filter::LOG_HELP)]
    log: String,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // A typo such as `warning` is an error, not a filter that drops every line.
    let chosen = match dbc::log_filter::choose(&cli.log, std::env::var("RUST_LOG").ok().as_deref())
    {
        Ok(f) => f,
        Err(e) => {
            eprintln!("plant-vcan: {e}");
            return ExitCode::from(2);
        }
    };
    // tracing's `Targets` filter: the directives dbc::log_filter checked, no regex engine.
    let targets = match chosen.parse::<tracing_subscriber::filter::Targets>() {
        Ok(t) => t,
        Err(e) => {
            eprintln!("plant-vcan: --log {chosen:?}: {e}");
            return ExitCode::from(2);
        }
    };
    {
        use tracing_subscriber::layer::SubscriberExt as _;
        use tracing_subscriber::util::SubscriberInitExt as _;
        tracing_subscriber::registry()
            .with(tracing_subscriber::fmt::layer().with_writer(std::io::stderr))
            .with(targets)
            .init();
    }
    let Some(iface) = cli.iface.clone() else {
        eprintln!(
            "plant-vcan: --iface is required: the plant needs a SocketCAN interface (e.g. vcan0: \
             `ip link add dev vcan0 type vcan && ip link set up vcan0`, or tools/vcan-run).\n\
             Without CAN, the in-process embedded bus runs the same plant: use the `scenario` \
             tool or the gateway's demo mode instead."
        );
        return ExitCode::from(2);
    };
    let result = build_plant(&cli).and_then(|ecus| match cli.clock {
        Clock::Realtime => run_realtime(&cli, &iface, ecus),
        Clock::Lockstep => run_lockstep(&cli, &iface, ecus),
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("plant-vcan: {e}");
            ExitCode::FAILURE
        }
    }
}

/// The plant the options describe, placed and (optionally) already moving.
fn build_plant(cli: &Cli) -> Result<PlantEcus, PlantError> {
    if !(cli.period.is_finite() && cli.period > 0.0 && cli.period <= 1.0) {
        return Err(PlantError::Config(format!(
            "--period {} s must be in (0, 1]",
            cli.period
        )));
    }
    if let Some(d) = cli.duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(PlantError::Config(format!(
            "--duration {d} s must be finite and > 0"
        )));
    }
    if cli.drive.is_some() && matches!(cli.clock, Clock::Lockstep) {
        return Err(PlantError::Config(
            "--drive is for realtime runs (a lockstep plant is driven by its gateway)".into(),
        ));
    }
    if !(cli.start_speed.is_finite() && cli.start_speed >= 0.0) {
        return Err(PlantError::Config(format!(
            "--start-speed {} m/s must be finite and >= 0",
            cli.start_speed
        )));
    }
    let profile = match &cli.profile {
        Some(p) => TractorProfile::load(p)?,
        None => TractorProfile::default_profile()?,
    };
    let defaults = PlantConfig::default();
    let cfg = PlantConfig {
        origin_lat_deg: cli.origin_lat.unwrap_or(defaults.origin_lat_deg),
        origin_lon_deg: cli.origin_lon.unwrap_or(defaults.origin_lon_deg),
        hold_until_commanded: cli.hold_until_commanded,
        tractor_ecu: cli.tecu,
        faults: FaultConfig {
            drop_fraction: cli.drop_fraction,
            extra_delay_s: cli.extra_delay_s,
            freeze_gnss_at_s: cli.freeze_gnss_at,
            gnss_noise_m: cli.gnss_noise_m,
            gnss_jump_at_s: cli.gnss_jump_at,
            gnss_jump_m: cli.gnss_jump_m,
            stop_ecu: cli.stop_ecu,
            stop_ecu_at_s: cli.stop_ecu_at,
            seed: cli.fault_seed,
            ..cli.disobey.faults()
        },
        ..defaults
    };
    let drive = (cli.start_speed > 0.0).then(|| profile.drivetrain.nearest(cli.start_speed));
    let mut ecus = PlantEcus::new(profile, cfg)?;
    ecus.set_pose(cli.start_x, cli.start_y, cli.start_heading.to_radians())?;
    if let Some(s) = drive {
        ecus.set_drive(s.rpm, s.gear)?;
        tracing::info!(
            rpm = s.rpm,
            gear = s.gear,
            speed_mps = s.speed,
            "starting already moving"
        );
    }
    Ok(ecus)
}

/// Counters of the plant's side of the bus.
#[derive(Debug, Default)]
struct BusCounts {
    sent: u64,
    queue_full: u64,
    rx_errors: u64,
    tx_errors: u64,
    reopens: u64,
}

/// The interface, reopened with backoff whenever it goes down.
#[derive(Debug)]
struct Link {
    iface: String,
    bus: Option<SocketCanBus>,
    next_try: Instant,
    backoff: Duration,
    counts: BusCounts,
}

impl Link {
    fn new(iface: &str) -> Self {
        Self {
            iface: iface.to_string(),
            bus: None,
            next_try: Instant::now(),
            backoff: REOPEN_FIRST,
            counts: BusCounts::default(),
        }
    }

    /// Try to (re)open if it is time; true when the bus was just opened.
    fn ensure_open(&mut self, now: Instant) -> bool {
        if self.bus.is_some() || now < self.next_try {
            return false;
        }
        match SocketCanBus::open(&self.iface) {
            Ok(b) => {
                tracing::info!(iface = %self.iface, "CAN interface open");
                self.bus = Some(b);
                self.backoff = REOPEN_FIRST;
                true
            }
            Err(e) => {
                tracing::warn!(iface = %self.iface, retry_in_s = self.backoff.as_secs_f64(), "cannot open: {e}");
                self.next_try = now + self.backoff;
                self.backoff = (self.backoff * 2).min(REOPEN_MAX);
                false
            }
        }
    }

    fn down(&mut self, e: &BusError) {
        tracing::error!(iface = %self.iface, "{e}; reopening with backoff");
        self.bus = None;
        self.counts.reopens += 1;
        self.next_try = Instant::now() + self.backoff;
    }

    /// Send once; a full queue drops the frame (counted), never spins.
    fn send(&mut self, frame: &Frame) {
        let Some(bus) = self.bus.as_mut() else {
            return;
        };
        match bus.transmit(frame) {
            Ok(()) => self.counts.sent += 1,
            Err(BusError::QueueFull) => {
                self.counts.queue_full += 1;
                if self.counts.queue_full.is_power_of_two() {
                    tracing::warn!(
                        dropped = self.counts.queue_full,
                        "transmit queue full (ENOBUFS): frame dropped"
                    );
                }
            }
            Err(e @ BusError::InterfaceDown { .. }) => self.down(&e),
            Err(e) => {
                self.counts.tx_errors += 1;
                if self.counts.tx_errors.is_power_of_two() {
                    tracing::warn!(errors = self.counts.tx_errors, "transmit: {e}");
                }
            }
        }
    }

    /// Send, retrying a full queue a bounded number of times (lockstep must not lose frames).
    fn send_retrying(&mut self, frame: &Frame) {
        for _ in 0..LOCKSTEP_TX_RETRIES {
            let Some(bus) = self.bus.as_mut() else {
                return;
            };
            match bus.transmit(frame) {
                Ok(()) => {
                    self.counts.sent += 1;
                    return;
                }
                Err(BusError::QueueFull) => std::thread::sleep(LOCKSTEP_TX_PAUSE),
                Err(e @ BusError::InterfaceDown { .. }) => return self.down(&e),
                Err(e) => {
                    self.counts.tx_errors += 1;
                    tracing::warn!("transmit: {e}");
                    return;
                }
            }
        }
        self.counts.queue_full += 1;
        tracing::warn!(
            retries = LOCKSTEP_TX_RETRIES,
            "transmit queue stayed full: frame dropped"
        );
    }

    /// A receive error other than "interface down": counted, logged sparsely.
    fn rx_error(&mut self, e: &BusError) {
        self.counts.rx_errors += 1;
        if self.counts.rx_errors.is_power_of_two() {
            tracing::warn!(errors = self.counts.rx_errors, "receive: {e}");
        }
    }
}

/// The truth CSV, written as the run goes (realtime) so a killed run keeps what it had.
#[derive(Debug)]
struct TruthFile {
    path: PathBuf,
    out: std::io::BufWriter<std::fs::File>,
}

impl TruthFile {
    fn create(path: &Path) -> Result<Self, PlantError> {
        let file = std::fs::File::create(path).map_err(|e| output_error(path, &e))?;
        let mut t = Self {
            path: path.to_path_buf(),
            out: std::io::BufWriter::new(file),
        };
        t.write(TRUTH_HEADER)?;
        Ok(t)
    }

    fn write(&mut self, text: &str) -> Result<(), PlantError> {
        self.out
            .write_all(text.as_bytes())
            .map_err(|e| output_error(&self.path, &e))
    }

    fn flush(&mut self) -> Result<(), PlantError> {
        self.out.flush().map_err(|e| output_error(&self.path, &e))
    }
}

fn output_error(path: &Path, e: &std::io::Error) -> PlantError {
    PlantError::Output {
        path: path.display().to_string(),
        detail: e.to_string(),
    }
}

/// Realtime: step every period on the wall clock; between steps, take every waiting frame.
///
/// The steps run on a fixed grid of deadlines. Woken late, the plant catches up: it runs every
/// model step it missed (so its time stays the wall clock's) but sends each feedback message
/// at most once, with the newest values, and counts the missed periods. Behind by more than
/// `MAX_CATCH_UP` it skips ahead instead (counted and logged).
fn run_realtime(cli: &Cli, iface: &str, mut ecus: PlantEcus) -> Result<(), PlantError> {
    let dt = cli.period;
    let period = Duration::from_secs_f64(dt);
    let rt = dbc::realtime::request_realtime(cli.realtime_priority);
    match &rt {
        dbc::realtime::RealtimeOutcome::NotPermitted { .. } => tracing::warn!("{rt}"),
        _ => tracing::info!("{rt}"),
    }
    let mut truth = cli.truth.as_deref().map(TruthFile::create).transpose()?;
    let drive = match &cli.drive {
        Some(p) => {
            let text = dbc::side_file::read_to_string(p, dbc::side_file::FileKind::Drive)
                .map_err(|e| PlantError::Config(e.to_string()))?;
            let d = plant_vcan::drive::DriveSchedule::parse(&text)
                .map_err(|e| PlantError::Config(format!("--drive {}: {e}", p.display())))?;
            tracing::info!(rows = d.rows().len(), "scripted driver: {}", p.display());
            Some(d)
        }
        None => None,
    };
    let mut link = Link::new(iface);
    let origin = Instant::now();
    let elapsed = |now: Instant| now.duration_since(origin).as_secs_f64();
    let mut schedule = dbc::realtime::DeadlineSchedule::new(origin, period);
    let mut periods = dbc::realtime::PeriodStats::new(dt);
    // Step k is due at origin + k * period.
    let mut k: u64 = 0;
    let mut skipped: u64 = 0;
    let mut next_status = STATUS_EVERY_S;
    let mut batch: Vec<Frame> = Vec::new();
    // Truth time 0 on the wall clock, so that two plants' truths can be put on one time line.
    let start_unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
        - origin.elapsed().as_secs_f64();
    tracing::info!(
        iface,
        period_s = dt,
        start_unix = format!("{start_unix:.6}"),
        "plant running in realtime"
    );
    loop {
        let now = Instant::now();
        let deadline = schedule.next_deadline();
        if deadline > now {
            std::thread::sleep(deadline - now);
        }
        let woke = Instant::now();
        periods.tick(elapsed(woke));
        let missed = schedule.on_tick(woke);
        // The steps due up to now: this one and every one that was missed.
        let mut steps = missed + 1;
        let max_steps = (MAX_CATCH_UP.as_secs_f64() / dt).ceil() as u64;
        if steps > max_steps {
            let behind = steps - 1;
            k += behind;
            skipped += behind;
            steps = 1;
            tracing::warn!(
                skipped_steps = behind,
                "realtime overrun beyond {} s: skipping ahead",
                MAX_CATCH_UP.as_secs_f64()
            );
        }
        let t_now = (k + steps - 1) as f64 * dt;
        if link.ensure_open(Instant::now()) {
            // (Re)joining the bus: claim the addresses again before sending anything else.
            for f in ecus.start(t_now) {
                link.send(&f);
            }
        }
        // Frames that arrived since the last step.
        while let Some(bus) = link.bus.as_mut() {
            match bus.receive() {
                Ok(Some(f)) => {
                    let at = elapsed(Instant::now()).min(t_now);
                    for answer in ecus.on_frame(&f, at) {
                        link.send(&answer);
                    }
                }
                Ok(None) => break,
                Err(e @ BusError::InterfaceDown { .. }) => link.down(&e),
                Err(e) => link.rx_error(&e),
            }
        }
        batch.clear();
        for _ in 0..steps {
            let t = k as f64 * dt;
            if k > 0 {
                if let Some(d) = &drive {
                    // The driver's hands: the wish of the schedule's row, one shift at a time.
                    let w = d.at(t);
                    let gear = ecus.state().gear_current;
                    let s = ecus.drivetrain().nearest_reachable(w.speed_mps, gear);
                    ecus.drive(t, s.rpm, s.gear, w.curvature_per_m);
                }
                batch.extend(ecus.step(t, dt)?);
            }
            if let Some(tf) = truth.as_mut() {
                let row = TruthRow {
                    step: u32::try_from(k).unwrap_or(u32::MAX),
                    t,
                    state: ecus.state(),
                };
                tf.write(&truth_line(&row))?;
                if k.is_multiple_of(100) {
                    tf.flush()?;
                }
            }
            k += 1;
        }
        k -= 1;
        for f in newest_per_id(&mut batch) {
            link.send(f);
        }
        let t = k as f64 * dt;
        if t >= next_status {
            next_status += STATUS_EVERY_S;
            let c = ecus.counts();
            let s = ecus.state();
            tracing::info!(
                t,
                x = s.x,
                y = s.y,
                speed_mps = s.speed_mps,
                tsc1_ok = c.tsc1_ok,
                tsc1_bad_checksum = c.tsc1_bad_checksum,
                tsc1_bad_counter = c.tsc1_bad_counter,
                malformed = c.malformed,
                stale_events = c.stale_events,
                sent = link.counts.sent,
                queue_full = link.counts.queue_full,
                reopens = link.counts.reopens,
                missed_periods = schedule.missed(),
                skipped,
                "status"
            );
        }
        if cli.duration.is_some_and(|d| t >= d) {
            break;
        }
        k += 1;
    }
    if let Some(tf) = truth.as_mut() {
        tf.flush()?;
    }
    let p = periods.summary();
    tracing::info!(counts = ?ecus.counts(), bus = ?link.counts, missed_periods = schedule.missed(), skipped, "plant stopped");
    eprintln!(
        "plant-vcan: model period {p}; {} missed periods caught up, {skipped} steps skipped ({rt})",
        schedule.missed()
    );
    Ok(())
}

/// The newest frame of each identifier in `frames`, in the order of their newest copies (a
/// message due at several missed steps goes out once, with the newest values).
fn newest_per_id(frames: &mut Vec<Frame>) -> &[Frame] {
    let mut seen: Vec<u32> = Vec::with_capacity(frames.len());
    let mut keep: Vec<Frame> = Vec::with_capacity(frames.len());
    for f in frames.iter().rev() {
        if !seen.contains(&f.id()) {
            seen.push(f.id());
            keep.push(*f);
        }
    }
    keep.reverse();
    *frames = keep;
    frames
}

/// Lockstep: every frame goes to the node, every answer back on the bus; End finishes.
fn run_lockstep(cli: &Cli, iface: &str, ecus: PlantEcus) -> Result<(), PlantError> {
    let mut node = PlantNode::new(ecus, cli.period, PLANT_SYNC_SA, cli.truth.is_some());
    // Feedback before PlantDone on every receiver (see dbc::realtime::pin_to_current_cpu).
    dbc::realtime::pin_for_lockstep();
    let mut link = Link::new(iface);
    let mut last_frame = Instant::now();
    // The caller-owned outbox the node appends its frames to (one buffer for the run).
    let mut outbox: Vec<Frame> = Vec::new();
    tracing::info!(
        iface,
        dt_s = cli.period,
        "plant waiting for bench-sync ticks (lockstep)"
    );
    while !node.finished() {
        let now = Instant::now();
        if now.duration_since(last_frame) > LOCKSTEP_SILENCE {
            return Err(PlantError::LockstepSilent {
                waited_s: LOCKSTEP_SILENCE.as_secs_f64(),
            });
        }
        link.ensure_open(now);
        let Some(bus) = link.bus.as_mut() else {
            std::thread::sleep(
                link.next_try
                    .saturating_duration_since(now)
                    .min(Duration::from_millis(100)),
            );
            continue;
        };
        match bus.receive_timeout(Duration::from_millis(200)) {
            Ok(Some(f)) => {
                last_frame = Instant::now();
                outbox.clear();
                node.on_frame(&f, &mut outbox);
                for out in &outbox {
                    link.send_retrying(out);
                }
            }
            Ok(None) => {}
            Err(e @ BusError::InterfaceDown { .. }) => link.down(&e),
            Err(e) => link.rx_error(&e),
        }
    }
    if let Some(path) = &cli.truth {
        std::fs::write(path, truth_csv(node.truth())).map_err(|e| output_error(path, &e))?;
        tracing::info!(path = %path.display(), rows = node.truth().len(), "truth written");
    }
    tracing::info!(counts = ?node.ecus().counts(), bus = ?link.counts, "lockstep run ended");
    Ok(())
}

/// Fault flags of actuators that disobey the gateway (the gateway's read-back checks).
#[derive(Debug, Clone, Copy, clap::Args)]
struct DisobeyArgs {
    /// Fault: the steering sticks (wheel angle and estimated curvature frozen) from this time, s.
    #[arg(long, value_name = "S")]
    stuck_steering_at: Option<f64>,
    /// Fault: the steering goes to manual mode (guidance ignored, AGMI not ready) at this time, s.
    #[arg(long, value_name = "S")]
    manual_steering_at: Option<f64>,
    /// Fault: the operator grabs the wheel (AGMI steering input active, exit reason 3) at this
    /// time, s.
    #[arg(long, value_name = "S")]
    operator_grabs_at: Option<f64>,
    /// Fault: the operator lets go of the wheel at this time, s.
    #[arg(long, value_name = "S")]
    operator_releases_at: Option<f64>,
    /// Fault: another controller holds the engine (TSC1 ignored, EEC1 SPN 1483 = 0x27) from this
    /// time, s.
    #[arg(long, value_name = "S")]
    engine_held_at: Option<f64>,
    /// Fault: the transmission refuses gear changes (neutral still engages) from this time, s.
    #[arg(long, value_name = "S")]
    gear_refused_at: Option<f64>,
    /// A steering ECU this many times as fast as the profile's (rate limit x F, lag / F;
    /// 0.5 = twice as slow), 0.01..=100.
    #[arg(long, value_name = "F")]
    steering_speed_factor: Option<f64>,
    /// A steering ECU whose wheels take the commanded angle at once (with --extra-delay, its
    /// reports come that much later).
    #[arg(long)]
    steering_follows_at_once: bool,
    /// Fault: the wheels stay where they are while AGMI reports the commanded curvature, from
    /// this time, s (the gateway's motion cross-check).
    #[arg(long, value_name = "S")]
    wheels_stuck_reporting_command_at: Option<f64>,
}

impl DisobeyArgs {
    fn faults(self) -> FaultConfig {
        FaultConfig {
            stuck_steering_at_s: self.stuck_steering_at,
            manual_steering_at_s: self.manual_steering_at,
            operator_grabs_at_s: self.operator_grabs_at,
            operator_releases_at_s: self.operator_releases_at,
            engine_held_at_s: self.engine_held_at,
            gear_refused_at_s: self.gear_refused_at,
            steering_speed_factor: self.steering_speed_factor,
            steering_follows_at_once: self.steering_follows_at_once,
            wheels_stuck_reporting_command_at_s: self.wheels_stuck_reporting_command_at,
            ..FaultConfig::default()
        }
    }
}
