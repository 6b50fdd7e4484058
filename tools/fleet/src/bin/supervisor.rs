//! `supervisor`: the human supervisor's live view of the fleet, with an authenticated STOP.
//!
//! Subscribes to `tractor/**` on zenoh (the telemetry of every gateway and master-sim) and
//! serves one page (all assets embedded in this binary): the field map, a card per vehicle,
//! live charts of any decoded CAN signal, STOP per vehicle and STOP ALL. A STOP is a CS signed
//! with the link key as a supervisor id (`[link] supervisor_ids` of the gateways), sent to the
//! vehicle's link (UDP unicast to the address in its telemetry, or zenoh for `--link zenoh`);
//! it is repeated every 200 ms until the vehicle's signed SS comes back, for at most 1 s, and
//! the page says which vehicles confirmed and which did not. Stopping needs the login token
//! read from `--token-file` at start; without it the page can only watch.
//!
//! `--audit FILE` keeps the audit trail in SQLite (`fleet::audit`): every STOP from the page
//! (who, what, which vehicles) is committed before it is sent, each vehicle's outcome after,
//! and every release a vehicle reports with its reason; the page shows it (`/api/audit`) and
//! `supervisor --audit FILE --export csv` writes it out.
//!
//! `--record FILE.mcap` records every state and signals sample accepted, as received, in MCAP
//! (`fleet::record`; a channel per vehicle and topic), for Foxglove. The file is created before
//! any socket opens and never overwritten. A write error stops the recording, never the page.
//! SIGINT or SIGTERM ends the page's event streams, then the server, and finishes the file
//! (summary and footer); a SIGKILL leaves it without them (docs/supervisor.md says what a
//! reader recovers).

use axum::Json;
use axum::Router;
use axum::extract::Query;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::{get, post};
use clap::Parser;
use fleet::audit::{AuditStore, Entry, Kind};
use fleet::operator::{CommandBoard, OperatorReply};
use fleet::record::{RecordError, RecordStats, Recorder};
use fleet::roster::CommandSpec;
use fleet::supervisor::{FleetView, Token, parse_key};
use gateway::io::telemetry_zenoh::ZenohOptions;
use gateway::link::{Key, LinkMessage, Signer, Verifier};
use gateway::telemetry::{self, SignalSample, VehicleState};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::signal::unix::{SignalKind, signal};
use tokio::sync::{broadcast, watch};
use zenoh::Wait;

const INDEX_HTML: &str = include_str!("../../../assets/supervisor/index.html");
/// A STOP is repeated this often until confirmed.
const STOP_RETRY: Duration = Duration::from_millis(200);
/// A STOP not confirmed within this long is reported as not confirmed.
const STOP_DEADLINE: Duration = Duration::from_secs(1);
/// Events that may wait for a slow page before it misses some (it then catches up).
const EVENT_QUEUE: usize = 1024;

/// The human supervisor: live fleet view in the browser, with an authenticated STOP.
#[derive(Debug, Parser)]
#[command(name = "supervisor", version, about, long_about)]
struct Args {
    /// HTTP address of the page.
    #[arg(long, default_value = "127.0.0.1:8080")]
    http: SocketAddr,
    /// File holding the login token the page must present to stop anything (one line,
    /// >= 16 printable characters; e.g. `head -c 24 /dev/urandom | base64 > token`).
    #[arg(long, value_name = "FILE", required_unless_present = "export")]
    token_file: Option<PathBuf>,
    /// The link key file (the gateways'); STOPs are signed with it.
    #[arg(long, value_name = "FILE", required_unless_present = "export")]
    key: Option<PathBuf>,
    /// Keep the audit trail (operator actions, their outcomes, every vehicle's releases) in
    /// this SQLite file (created if missing; WAL, each row synced before the action goes out).
    #[arg(long, value_name = "FILE")]
    audit: Option<PathBuf>,
    /// Record every state and signals sample in this MCAP file (a new file: an existing one
    /// is refused; finished on SIGINT or SIGTERM). Open it in Foxglove.
    #[arg(long, value_name = "FILE.mcap", conflicts_with = "export")]
    record: Option<PathBuf>,
    /// Write the --audit trail to standard output in this format and exit.
    #[arg(long, value_enum, requires = "audit")]
    export: Option<ExportFormat>,
    /// Sender id of the STOPs: one of the gateways' `[link] supervisor_ids`.
    #[arg(long, default_value = "supervisor1")]
    sender_id: String,
    /// Sender id of the operator's requests to the master (GOTO, FOLLOW, STOP, RE-ENGAGE from
    /// the page): one of the master's `--operator` ids. It must not be a master, slave or
    /// supervisor id.
    #[arg(long, default_value = "operator1")]
    operator_id: String,
    /// UDP address STOPs are sent from (the vehicles' SS replies come back here).
    #[arg(long, default_value = "0.0.0.0:0")]
    bind: SocketAddr,
    #[command(flatten)]
    zenoh: gateway::io::telemetry_zenoh::ZenohOptions,
    /// Load key and token files that group or others may read (tests only).
    #[arg(long)]
    allow_insecure_key_permissions: bool,
    #[arg(long, default_value = "info", help = dbc::log_filter::LOG_HELP)]
    log: String,
}

/// Formats of `--export`.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum ExportFormat {
    /// RFC 4180 CSV with a header line.
    Csv,
}

fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Our clock now: Unix s, and the same in ns (a recording's log time).
fn receive_time() -> (f64, u64) {
    let d = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default();
    (
        d.as_secs_f64(),
        u64::try_from(d.as_nanos()).unwrap_or(u64::MAX),
    )
}

/// One event for the page.
#[derive(Debug, Clone, Serialize)]
#[serde(tag = "type", rename_all = "lowercase")]
enum PageEvent {
    State {
        key: String,
        rx_unix: f64,
        state: Box<VehicleState>,
    },
    Signals {
        key: String,
        sample: Box<SignalSample>,
    },
    /// A master's command board (`fleet/master`).
    Commands {
        key: String,
        board: Box<CommandBoard>,
    },
    /// A master's field map.
    Field {
        key: String,
        field: Box<fleet::field_map::FieldMap>,
    },
}

/// How long a request waits for the master's answer.
const REQUEST_DEADLINE: Duration = Duration::from_secs(1);
/// Answers kept for the requests in flight (older ones are dropped).
const MAX_REPLIES: usize = 256;

/// Signed SS replies seen, by vehicle id: our clock when the latest arrived.
type Confirmations = Arc<Mutex<HashMap<String, Instant>>>;

struct Stopper {
    signer: Signer,
    udp: UdpSocket,
    session: zenoh::Session,
}

struct Shared {
    fleet: Mutex<FleetView>,
    /// The masters' command boards, by `fleet/master`.
    boards: Mutex<HashMap<String, CommandBoard>>,
    /// The masters' answers to our requests: (operator id, seq) → answer.
    replies: Mutex<HashMap<(String, u64), OperatorReply>>,
    operator: Mutex<Signer>,
    events: broadcast::Sender<String>,
    token: Token,
    stopper: Mutex<Stopper>,
    confirmations: Confirmations,
    received: AtomicU64,
    unauthorised: AtomicU64,
    /// The audit trail (`--audit`), and who the token's holder is in it.
    audit: Option<Mutex<AuditStore>>,
    identity: String,
    audit_failures: AtomicU64,
    /// The MCAP recording (`--record`).
    recording: Option<Recording>,
    /// Set on SIGINT / SIGTERM: the page's event streams end, so the server can stop.
    shutdown: watch::Sender<bool>,
}

/// `--record`: the file, and its writer (taken out when finished).
struct Recording {
    path: PathBuf,
    recorder: Mutex<Option<Recorder<std::io::BufWriter<std::fs::File>>>>,
}

/// Removes the recording file this run created when the page never started: it holds the
/// header alone, and the next run would be refused because of it.
struct RemoveUnlessStarted<'a> {
    path: Option<&'a Path>,
    started: &'a AtomicBool,
}

impl Drop for RemoveUnlessStarted<'_> {
    fn drop(&mut self) {
        if let Some(p) = self.path
            && !self.started.load(Ordering::Relaxed)
        {
            let _ = std::fs::remove_file(p);
        }
    }
}

impl Shared {
    /// Write a row to the audit trail (when kept); its id. A failure is logged and counted:
    /// a STOP still goes out (safety first), and the page is told the row is missing.
    fn audit(&self, e: &Entry<'_>) -> Result<Option<i64>, String> {
        let Some(a) = &self.audit else {
            return Ok(None);
        };
        match lock(a).append(e) {
            Ok(id) => Ok(Some(id)),
            Err(err) => {
                let n = self.audit_failures.fetch_add(1, Ordering::Relaxed) + 1;
                tracing::error!(failures = n, "{err}");
                Err(err.to_string())
            }
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

fn main() -> ExitCode {
    let args = Args::parse();
    if let Err(e) = tools::stderr_log::init(&args.log) {
        eprintln!("supervisor: {e}");
        return ExitCode::from(2);
    }
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("supervisor: {e}");
            ExitCode::FAILURE
        }
    }
}

fn export(path: &std::path::Path, format: ExportFormat) -> Result<(), String> {
    // Export reads an existing trail; it never creates one (AuditStore::open judges the rest).
    std::fs::metadata(path).map_err(|e| format!("audit database {}: {e}", path.display()))?;
    let store = AuditStore::open(path).map_err(|e| e.to_string())?;
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let n = match format {
        ExportFormat::Csv => store.export_csv(&mut out).map_err(|e| e.to_string())?,
    };
    std::io::Write::flush(&mut out).map_err(|e| e.to_string())?;
    eprintln!("supervisor: exported {n} rows of {}", path.display());
    Ok(())
}

fn run(args: &Args) -> Result<(), String> {
    if let (Some(f), Some(p)) = (args.export, &args.audit) {
        return export(p, f);
    }
    let (Some(key_path), Some(token_path)) = (&args.key, &args.token_file) else {
        return Err("--key and --token-file are needed (unless --export)".into());
    };
    let key =
        Key::load_with(key_path, args.allow_insecure_key_permissions).map_err(|e| e.to_string())?;
    // A regular file of at most 1 MiB first (dbc::side_file), then its mode, then its text.
    let token_file = dbc::side_file::open(token_path, dbc::side_file::FileKind::Token)
        .map_err(|e| e.to_string())?;
    if let Some(w) = token_mode_warning(token_file.metadata()) {
        if !args.allow_insecure_key_permissions {
            return Err(format!("token file {}: {w}", token_path.display()));
        }
        tracing::warn!("token file {}: {w}", token_path.display());
    }
    let token_text = token_file.read_to_string().map_err(|e| e.to_string())?;
    let token = Token::from_file_contents(&token_text).map_err(|e| e.to_string())?;
    let audit = match &args.audit {
        Some(p) => {
            let store = AuditStore::open(p).map_err(|e| e.to_string())?;
            let rows = store.len().map_err(|e| e.to_string())?;
            tracing::info!("audit trail {}: {rows} rows so far", p.display());
            Some(Mutex::new(store))
        }
        None => None,
    };
    let identity = token.identity();
    let signer = Signer::new(&args.sender_id, key.clone(), gateway::link::first_seq_now())
        .map_err(|e| e.to_string())?;
    if args.operator_id == args.sender_id {
        return Err(format!(
            "--operator-id {:?} is also the STOP sender id: give each role its own id",
            args.operator_id
        ));
    }
    let operator = Signer::new(
        &args.operator_id,
        key.clone(),
        gateway::link::first_seq_now(),
    )
    .map_err(|e| format!("--operator-id: {e}"))?;
    // The recording's file before any socket opens: a path that exists, or whose directory
    // does not, is refused by name here.
    let started = AtomicBool::new(false);
    let mut remove_unless_started = RemoveUnlessStarted {
        path: None,
        started: &started,
    };
    let recording = match &args.record {
        Some(p) => {
            let file = fleet::record::create_file(p).map_err(|e| e.to_string())?;
            // Created by this run: removed if the page never starts.
            remove_unless_started.path = Some(p);
            let rec = Recorder::new(std::io::BufWriter::new(file))
                .map_err(|e| format!("{}: {e}", p.display()))?;
            tracing::info!("recording to {}", p.display());
            Some(Recording {
                path: p.clone(),
                recorder: Mutex::new(Some(rec)),
            })
        }
        None => None,
    };
    let session = gateway::io::telemetry_zenoh::open_session(&ZenohOptions {
        mode: args.zenoh.mode.clone(),
        connect: args.zenoh.connect.clone(),
        listen: args.zenoh.listen.clone(),
        no_multicast: args.zenoh.no_multicast,
    })?;
    let udp = UdpSocket::bind(args.bind).map_err(|e| format!("UDP {}: {e}", args.bind))?;
    udp.set_read_timeout(Some(Duration::from_millis(100)))
        .map_err(|e| e.to_string())?;
    let (events, _) = broadcast::channel(EVENT_QUEUE);
    let confirmations: Confirmations = Arc::default();
    let shared = Arc::new(Shared {
        fleet: Mutex::new(FleetView::default()),
        boards: Mutex::new(HashMap::new()),
        replies: Mutex::new(HashMap::new()),
        operator: Mutex::new(operator),
        events,
        token,
        stopper: Mutex::new(Stopper {
            signer,
            udp: udp.try_clone().map_err(|e| e.to_string())?,
            session: session.clone(),
        }),
        confirmations: Arc::clone(&confirmations),
        received: AtomicU64::new(0),
        unauthorised: AtomicU64::new(0),
        audit,
        identity,
        audit_failures: AtomicU64::new(0),
        recording,
        shutdown: watch::Sender::new(false),
    });
    // SS replies: verified with the link key; only a vehicle's own id counts for it.
    let reply_verifier = Arc::new(Mutex::new(Verifier::new(key)));
    {
        let conf = Arc::clone(&confirmations);
        let v = Arc::clone(&reply_verifier);
        std::thread::Builder::new()
            .name("stop-replies".into())
            .spawn(move || {
                let mut buf = [0u8; 2048];
                loop {
                    match udp.recv_from(&mut buf) {
                        Ok((n, _)) => on_reply(&v, &conf, buf.get(..n).unwrap_or(&[])),
                        Err(e)
                            if matches!(
                                e.kind(),
                                std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                            ) => {}
                        Err(e) => {
                            tracing::warn!("UDP receive: {e}");
                            std::thread::sleep(Duration::from_millis(100));
                        }
                    }
                }
            })
            .map_err(|e| e.to_string())?;
    }
    let _replies = {
        let conf = Arc::clone(&confirmations);
        let v = Arc::clone(&reply_verifier);
        session
            .declare_subscriber("tractor/*/*/reply")
            .callback(move |s| on_reply(&v, &conf, &s.payload().to_bytes()))
            .wait()
            .map_err(|e| format!("zenoh: {e}"))?
    };
    let _operator_replies = {
        let shared = Arc::clone(&shared);
        session
            .declare_subscriber("tractor/*/*/operator-reply")
            .callback(move |s| on_operator_reply(&shared, &s.payload().to_bytes()))
            .wait()
            .map_err(|e| format!("zenoh: {e}"))?
    };
    let _telemetry = {
        let shared = Arc::clone(&shared);
        session
            .declare_subscriber("tractor/**")
            .callback(move |s| on_sample(&shared, s.key_expr().as_str(), &s.payload().to_bytes()))
            .wait()
            .map_err(|e| format!("zenoh: {e}"))?
    };
    let app = Router::new()
        .route("/", get(index))
        .route("/api/events", get(events_stream))
        .route("/api/fleet", get(fleet_snapshot))
        .route("/api/login", post(login))
        .route("/api/stop", post(stop))
        .route("/api/command", post(command))
        .route("/api/commands", get(command_boards))
        .route("/api/audit", get(audit_history))
        .with_state(Arc::clone(&shared));
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| e.to_string())?;
    let served = rt.block_on(async {
        // Before the address is printed: a signal from then on is ours, never the default
        // (which would kill us with the recording unfinished).
        let mut sigint = signal(SignalKind::interrupt()).map_err(|e| format!("SIGINT: {e}"))?;
        let mut sigterm = signal(SignalKind::terminate()).map_err(|e| format!("SIGTERM: {e}"))?;
        let listener = tokio::net::TcpListener::bind(args.http)
            .await
            .map_err(|e| format!("HTTP {}: {e}", args.http))?;
        let addr = listener.local_addr().map_err(|e| e.to_string())?;
        started.store(true, Ordering::Relaxed);
        if shared.recording.is_some() {
            tokio::spawn(flush_recording_every(Arc::clone(&shared)));
        }
        println!("supervisor: open http://{addr}/");
        tracing::info!("serving the page on http://{addr}/ (subscribed to tractor/**)");
        let sh = Arc::clone(&shared);
        axum::serve(listener, app)
            .with_graceful_shutdown(async move {
                let which = tokio::select! {
                    _ = sigint.recv() => "SIGINT",
                    _ = sigterm.recv() => "SIGTERM",
                };
                tracing::info!("{which}: stopping");
                // The page's event streams end; the server then stops once no request is open.
                sh.shutdown.send_replace(true);
            })
            .await
            .map_err(|e| e.to_string())
    });
    let recorded = if started.load(Ordering::Relaxed) {
        finish_recording(&shared)
    } else {
        Ok(())
    };
    served?;
    tracing::info!(
        samples = shared.received.load(Ordering::Relaxed),
        rejected = lock(&shared.fleet).rejected,
        unauthorised = shared.unauthorised.load(Ordering::Relaxed),
        audit_failures = shared.audit_failures.load(Ordering::Relaxed),
        "supervisor stopped"
    );
    recorded
}

/// Write the recording's open chunk every [`fleet::record::FLUSH_PERIOD`]: a kill loses at
/// most that much.
async fn flush_recording_every(shared: Arc<Shared>) {
    let mut tick = tokio::time::interval(fleet::record::FLUSH_PERIOD);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tick.tick().await;
        let Some(r) = &shared.recording else { return };
        let mut slot = lock(&r.recorder);
        let Some(rec) = slot.as_mut() else { return };
        if let Err(e) = rec.flush() {
            tracing::error!(file = %r.path.display(), "{e}; the page goes on without it");
        }
    }
}

/// Write an accepted sample to the recording (`--record`). A full channel table drops the
/// sample (logged at 1, 2, 4, … drops); a write error stops the recording, never the page.
fn record(shared: &Shared, sample: fleet::record::Sample<'_>, bytes: &[u8], rx_ns: u64) {
    let Some(r) = &shared.recording else { return };
    let mut slot = lock(&r.recorder);
    // None: finished at shutdown.
    let Some(rec) = slot.as_mut() else { return };
    match rec.write(sample, bytes, rx_ns) {
        Ok(()) | Err(RecordError::Stopped) => {}
        Err(e @ RecordError::ChannelsFull { .. }) => {
            let n = rec.stats().dropped;
            if n.is_power_of_two() {
                tracing::warn!(dropped = n, "{e}");
            }
        }
        Err(e) => tracing::error!(file = %r.path.display(), "{e}; the page goes on without it"),
    }
}

/// At shutdown: the summary and the footer, the file synced, and a line on stderr with what
/// was written. An error when the recording had stopped or cannot be finished (exit status 1).
fn finish_recording(shared: &Shared) -> Result<(), String> {
    let Some(r) = &shared.recording else {
        return Ok(());
    };
    let Some(rec) = lock(&r.recorder).take() else {
        return Ok(());
    };
    let path = r.path.display();
    let st = rec.stats();
    let dropped = if st.dropped > 0 {
        format!(
            "; {} samples dropped (more than {} channels)",
            st.dropped,
            fleet::record::MAX_CHANNELS
        )
    } else {
        String::new()
    };
    if st.stopped {
        return Err(format!(
            "recording {path} stopped at a write error after {} messages on {} channels \
             ({} samples not written{dropped}); it has no footer: `mcap recover` reads it",
            st.messages, st.channels, st.not_written
        ));
    }
    let synced = rec
        .finish()
        .map_err(|e| e.to_string())
        .and_then(|(_, w)| w.into_inner().map_err(|e| e.error().to_string()))
        .and_then(|f| f.sync_all().map_err(|e| e.to_string()));
    match synced {
        Ok(()) => {
            eprintln!(
                "supervisor: recorded {} messages on {} channels to {path}{dropped}",
                st.messages, st.channels
            );
            Ok(())
        }
        Err(e) => Err(format!(
            "recording {path}: {e} (after {} messages on {} channels)",
            st.messages, st.channels
        )),
    }
}

fn token_mode_warning(meta: &std::fs::Metadata) -> Option<String> {
    use std::os::unix::fs::PermissionsExt;
    let mode = meta.permissions().mode();
    (mode & 0o077 != 0).then(|| format!("mode {:o}: group or others may read it", mode & 0o777))
}

fn on_reply(v: &Mutex<Verifier>, conf: &Confirmations, bytes: &[u8]) {
    let Ok(ok) = lock(v).verify(bytes) else {
        return;
    };
    if let LinkMessage::StopStatus { .. } = ok.message {
        lock(conf).insert(ok.sender.as_str().to_owned(), Instant::now());
    }
}

fn on_sample(shared: &Shared, key: &str, bytes: &[u8]) {
    let Some(topic) = parse_key(key) else {
        return;
    };
    let (rx, rx_ns) = receive_time();
    let ev = match topic.topic.as_str() {
        "state" => match telemetry::decode::<VehicleState>(bytes) {
            Ok(s) => {
                let vkey = format!("{}/{}", topic.fleet, topic.vehicle);
                let was_engaged = {
                    let mut f = lock(&shared.fleet);
                    let before = f.vehicles().get(&vkey).map(|h| h.state.gate);
                    if !f.on_state(&topic, s.clone(), rx) {
                        return;
                    }
                    before == Some(telemetry::Gate::Engaged)
                };
                // Accepted: recorded as received.
                record(shared, fleet::record::Sample::State(&s), bytes, rx_ns);
                if was_engaged && s.gate == telemetry::Gate::Disengaged {
                    let reason = s.disengage_reason.as_deref().unwrap_or("no reason given");
                    let _ = shared.audit(&Entry {
                        t_unix: rx,
                        kind: Kind::Release,
                        who: &vkey,
                        what: "release",
                        vehicle: &vkey,
                        outcome: reason,
                        ref_id: None,
                    });
                }
                PageEvent::State {
                    key: format!("{}/{}", topic.fleet, topic.vehicle),
                    rx_unix: rx,
                    state: Box::new(s),
                }
            }
            Err(e) => {
                let mut f = lock(&shared.fleet);
                f.rejected += 1;
                if f.rejected.is_power_of_two() {
                    tracing::warn!(rejected = f.rejected, "{key}: {e}");
                }
                return;
            }
        },
        "commands" => match serde_json::from_slice::<CommandBoard>(bytes) {
            Ok(b) if b.v == fleet::operator::OPERATOR_JSON_VERSION && b.master == topic.vehicle => {
                let key = format!("{}/{}", topic.fleet, topic.vehicle);
                lock(&shared.boards).insert(key.clone(), b.clone());
                PageEvent::Commands {
                    key,
                    board: Box::new(b),
                }
            }
            _ => {
                lock(&shared.fleet).rejected += 1;
                return;
            }
        },
        "field" => match serde_json::from_slice::<fleet::field_map::FieldMap>(bytes) {
            Ok(f) => PageEvent::Field {
                key: format!("{}/{}", topic.fleet, topic.vehicle),
                field: Box::new(f),
            },
            Err(_) => {
                lock(&shared.fleet).rejected += 1;
                return;
            }
        },
        "signals" => match telemetry::decode::<SignalSample>(bytes) {
            Ok(s) => {
                if !lock(&shared.fleet).on_signals(&topic, s.clone()) {
                    return;
                }
                record(shared, fleet::record::Sample::Signals(&s), bytes, rx_ns);
                PageEvent::Signals {
                    key: format!("{}/{}", topic.fleet, topic.vehicle),
                    sample: Box::new(s),
                }
            }
            Err(_) => {
                lock(&shared.fleet).rejected += 1;
                return;
            }
        },
        _ => return,
    };
    shared.received.fetch_add(1, Ordering::Relaxed);
    if let Ok(text) = serde_json::to_string(&ev) {
        // No page connected is not an error.
        let _ = shared.events.send(text);
    }
}

async fn index() -> Html<&'static str> {
    Html(INDEX_HTML)
}

async fn events_stream(
    State(shared): State<Arc<Shared>>,
) -> Sse<impl futures_util::Stream<Item = Result<Event, std::convert::Infallible>>> {
    let rx = shared.events.subscribe();
    let stop = shared.shutdown.subscribe();
    // Each stream ends at shutdown: the server waits for open responses before it stops.
    let stream = futures_util::stream::unfold((rx, stop), |(mut rx, mut stop)| async move {
        loop {
            if *stop.borrow_and_update() {
                return None;
            }
            let got = tokio::select! {
                got = rx.recv() => got,
                changed = stop.changed() => match changed {
                    Ok(()) => continue,
                    // The sender is gone: so is the server.
                    Err(_) => return None,
                },
            };
            match got {
                Ok(text) => return Some((Ok(Event::default().data(text)), (rx, stop))),
                // A slow page missed some samples: carry on with the newest.
                Err(broadcast::error::RecvError::Lagged(_)) => continue,
                Err(broadcast::error::RecvError::Closed) => return None,
            }
        }
    });
    Sse::new(stream).keep_alive(KeepAlive::default())
}

#[derive(Debug, Serialize)]
struct Snapshot {
    now_unix: f64,
    rejected: u64,
    vehicles: Vec<SnapshotVehicle>,
    /// What `--record` has written so far (absent without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    recording: Option<RecordStats>,
}

#[derive(Debug, Serialize)]
struct SnapshotVehicle {
    key: String,
    stale: bool,
    age_s: f64,
    state: VehicleState,
}

async fn fleet_snapshot(State(shared): State<Arc<Shared>>) -> Json<Snapshot> {
    let now = unix_now();
    let recording = shared
        .recording
        .as_ref()
        .and_then(|r| lock(&r.recorder).as_ref().map(Recorder::stats));
    let f = lock(&shared.fleet);
    Json(Snapshot {
        now_unix: now,
        rejected: f.rejected,
        recording,
        vehicles: f
            .vehicles()
            .iter()
            .map(|(k, h)| SnapshotVehicle {
                key: k.clone(),
                stale: f.is_stale(k, now),
                age_s: now - h.rx_unix,
                state: h.state.clone(),
            })
            .collect(),
    })
}

fn authorised(shared: &Shared, headers: &HeaderMap) -> bool {
    let h = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok());
    let ok = shared.token.matches_bearer(h);
    if !ok {
        let n = shared.unauthorised.fetch_add(1, Ordering::Relaxed) + 1;
        tracing::warn!(attempts = n, "request without a valid login token refused");
    }
    ok
}

async fn login(State(shared): State<Arc<Shared>>, headers: HeaderMap) -> StatusCode {
    if authorised(&shared, &headers) {
        StatusCode::NO_CONTENT
    } else {
        StatusCode::UNAUTHORIZED
    }
}

#[derive(Debug, Deserialize)]
struct StopRequest {
    /// `all` or `<fleet>/<vehicle>`.
    target: String,
}

#[derive(Debug, Clone, Serialize)]
struct StopOutcome {
    key: String,
    confirmed: bool,
    latency_ms: Option<f64>,
    sends: u32,
    error: Option<String>,
}

/// The reply to a STOP: each vehicle's outcome, and whether the audit trail missed it.
#[derive(Debug, Serialize)]
struct StopReply {
    outcomes: Vec<StopOutcome>,
    audit: Option<String>,
}

#[derive(Debug, Deserialize)]
struct AuditQuery {
    /// Only the rows about this vehicle (`fleet/vehicle`).
    vehicle: Option<String>,
    /// The newest this many rows (default 200, at most `fleet::audit::MAX_HISTORY_ROWS`).
    limit: Option<usize>,
}

/// The audit trail's newest rows, in the order written (`--audit`; 404 without it).
async fn audit_history(State(shared): State<Arc<Shared>>, Query(q): Query<AuditQuery>) -> Response {
    let Some(a) = &shared.audit else {
        return (
            StatusCode::NOT_FOUND,
            "no audit trail: the supervisor runs without --audit",
        )
            .into_response();
    };
    let rows = lock(a).history(q.vehicle.as_deref(), q.limit.unwrap_or(200));
    match rows {
        Ok(r) => Json(r).into_response(),
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, e.to_string()).into_response(),
    }
}

/// A vehicle to stop: its key, its link id, where its link is.
type StopTarget = (String, String, Result<LinkTarget, String>);

/// Where a STOP goes.
#[derive(Debug, Clone)]
enum LinkTarget {
    Udp(SocketAddr),
    Zenoh(String),
}

async fn stop(
    State(shared): State<Arc<Shared>>,
    headers: HeaderMap,
    Json(req): Json<StopRequest>,
) -> Response {
    if !authorised(&shared, &headers) {
        return (StatusCode::UNAUTHORIZED, "login token required").into_response();
    }
    // Only slaves have a link to stop; the master is driven by its own operator.
    let targets: Vec<StopTarget> = {
        let f = lock(&shared.fleet);
        f.vehicles()
            .iter()
            .filter(|(k, h)| {
                h.state.role == telemetry::Role::Slave && (req.target == "all" || **k == req.target)
            })
            .map(|(k, h)| {
                let s = &h.state;
                let target = match s.link.as_deref() {
                    Some("zenoh") => Ok(LinkTarget::Zenoh(telemetry::key_expr(
                        &s.fleet, &s.vehicle, "link",
                    ))),
                    Some(l) => l
                        .strip_prefix("udp/")
                        .and_then(|a| a.parse().ok())
                        .map(LinkTarget::Udp)
                        .ok_or_else(|| format!("link {l:?} not understood")),
                    None => Err("no link address in its telemetry".into()),
                };
                (k.clone(), s.vehicle.clone(), target)
            })
            .collect()
    };
    let what = if req.target == "all" {
        "STOP ALL"
    } else {
        "STOP"
    };
    if targets.is_empty() {
        let _ = shared.audit(&Entry {
            t_unix: unix_now(),
            kind: Kind::Action,
            who: &shared.identity,
            what,
            vehicle: &req.target,
            outcome: "refused: no such vehicle",
            ref_id: None,
        });
        return (StatusCode::NOT_FOUND, "no such vehicle").into_response();
    }
    tracing::warn!(target = %req.target, vehicles = targets.len(), "STOP requested from the page");
    // Committed before anything is sent; a failed write is said, and the STOP still goes out.
    let sent = format!("sent to {} vehicle(s)", targets.len());
    let action = shared.audit(&Entry {
        t_unix: unix_now(),
        kind: Kind::Action,
        who: &shared.identity,
        what,
        vehicle: &req.target,
        outcome: &sent,
        ref_id: None,
    });
    let sh = Arc::clone(&shared);
    let outcome = tokio::task::spawn_blocking(move || send_stops(&sh, &targets)).await;
    match outcome {
        Ok(o) => {
            let action_id = action.as_ref().ok().copied().flatten();
            for r in &o {
                let outcome = if r.confirmed {
                    format!(
                        "confirmed in {:.1} ms ({} sends)",
                        r.latency_ms.unwrap_or(f64::NAN),
                        r.sends
                    )
                } else {
                    format!(
                        "NOT confirmed within 1 s ({} sends){}",
                        r.sends,
                        r.error
                            .as_ref()
                            .map(|e| format!(": {e}"))
                            .unwrap_or_default()
                    )
                };
                let _ = shared.audit(&Entry {
                    t_unix: unix_now(),
                    kind: Kind::Outcome,
                    who: &shared.identity,
                    what,
                    vehicle: &r.key,
                    outcome: &outcome,
                    ref_id: action_id,
                });
                if r.confirmed {
                    tracing::info!(
                        vehicle = %r.key,
                        latency_ms = r.latency_ms,
                        "STOP confirmed (signed SS)"
                    );
                } else {
                    tracing::error!(vehicle = %r.key, error = ?r.error, "STOP NOT confirmed within 1 s");
                }
            }
            Json(StopReply {
                outcomes: o,
                audit: action.err().map(|e| format!("NOT in the audit trail: {e}")),
            })
            .into_response()
        }
        Err(e) => (StatusCode::INTERNAL_SERVER_ERROR, e.to_string()).into_response(),
    }
}

/// The masters' command boards as last heard (every roster slave's command and its life).
async fn command_boards(State(shared): State<Arc<Shared>>) -> Json<Vec<CommandBoard>> {
    let mut b: Vec<CommandBoard> = lock(&shared.boards).values().cloned().collect();
    b.sort_by(|x, y| x.master.cmp(&y.master));
    Json(b)
}

/// A master's answer to one of our requests (`operator-reply`).
fn on_operator_reply(shared: &Shared, bytes: &[u8]) {
    let Ok(r) = serde_json::from_slice::<OperatorReply>(bytes) else {
        lock(&shared.fleet).rejected += 1;
        return;
    };
    let mut m = lock(&shared.replies);
    if m.len() >= MAX_REPLIES {
        m.clear();
    }
    m.insert((r.operator.clone(), r.seq), r);
}

/// An operator command from the page: `{"target":"fleet1/slave1","command":{"kind":"goto",
/// "lat_deg":..,"lon_deg":..,"heading_deg":..}}`, `{"kind":"follow","distance_m":5,
/// "angle_deg":90}`, `{"kind":"stop"}`, or `{"kind":"reengage"}` (the slave's last command
/// on its master's board, again).
#[derive(Debug, Deserialize)]
struct CommandRequest {
    target: String,
    command: PageCommand,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(untagged)]
enum PageCommand {
    Spec(CommandSpec),
    Reengage(Reengage),
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
enum Reengage {
    Reengage,
}

/// The answer to a command: the master's verdict, or why it never got one.
#[derive(Debug, Serialize)]
struct CommandReply {
    accepted: bool,
    /// The master that was asked, and the request's sequence number.
    master: Option<String>,
    seq: Option<u64>,
    /// What was sent (for RE-ENGAGE: the command sent again).
    command: Option<CommandSpec>,
    reason: Option<String>,
    /// From the request to the master's answer, ms.
    latency_ms: Option<f64>,
    audit: Option<String>,
}

fn describe_spec(c: &CommandSpec) -> String {
    match *c {
        CommandSpec::Goto {
            lat_deg,
            lon_deg,
            heading_deg,
        } => format!("GOTO {lat_deg:.7}, {lon_deg:.7}, heading {heading_deg:.1}°"),
        CommandSpec::Follow {
            distance_m,
            angle_deg,
        } => format!("FOLLOW d = {distance_m:.2} m, γ = {angle_deg:.1}°"),
        CommandSpec::Stop => "STOP (via the master)".into(),
    }
}

fn refused(status: StatusCode, reason: String, command: Option<CommandSpec>) -> Response {
    (
        status,
        Json(CommandReply {
            accepted: false,
            master: None,
            seq: None,
            command,
            reason: Some(reason),
            latency_ms: None,
            audit: None,
        }),
    )
        .into_response()
}

async fn command(
    State(shared): State<Arc<Shared>>,
    headers: HeaderMap,
    body: axum::body::Bytes,
) -> Response {
    if !authorised(&shared, &headers) {
        return (StatusCode::UNAUTHORIZED, "login token required").into_response();
    }
    let req: CommandRequest = match serde_json::from_slice(&body) {
        Ok(r) => r,
        Err(e) => {
            return refused(
                StatusCode::BAD_REQUEST,
                format!("not a command request: {e}"),
                None,
            );
        }
    };
    let Some((fleet_name, slave)) = req.target.split_once('/') else {
        return refused(
            StatusCode::BAD_REQUEST,
            format!("target {:?}: expected FLEET/SLAVE", req.target),
            None,
        );
    };
    // The master whose roster holds the slave.
    let found = lock(&shared.boards)
        .iter()
        .filter(|(k, _)| k.split_once('/').is_some_and(|(f, _)| f == fleet_name))
        .find_map(|(k, b)| {
            b.commands
                .iter()
                .find(|e| e.slave == slave)
                .map(|e| (k.clone(), b.master.clone(), e.command))
        });
    let what_kind = match req.command {
        PageCommand::Spec(c) => describe_spec(&c),
        PageCommand::Reengage(_) => "RE-ENGAGE".into(),
    };
    let audit_refusal = |reason: &str| {
        let _ = shared.audit(&Entry {
            t_unix: unix_now(),
            kind: Kind::Action,
            who: &shared.identity,
            what: &what_kind,
            vehicle: &req.target,
            outcome: &format!("refused: {reason}"),
            ref_id: None,
        });
    };
    let Some((master_key, master_id, last)) = found else {
        let why = format!(
            "no master lists {} in its roster (is `master --operator {}` running with --slave {slave}?)",
            req.target,
            lock(&shared.operator).sender()
        );
        audit_refusal(&why);
        return refused(StatusCode::NOT_FOUND, why, None);
    };
    let spec = match req.command {
        PageCommand::Spec(c) => c,
        PageCommand::Reengage(_) => match last {
            Some(c @ (CommandSpec::Goto { .. } | CommandSpec::Follow { .. })) => c,
            _ => {
                let why = "nothing to re-engage: the slave's last command is none or STOP; give GOTO or FOLLOW".to_string();
                audit_refusal(&why);
                return refused(StatusCode::CONFLICT, why, None);
            }
        },
    };
    let slave_id = match gateway::link::NodeId::new(slave) {
        Ok(id) => id,
        Err(e) => {
            let why = format!("slave {slave:?}: {e}");
            audit_refusal(&why);
            return refused(StatusCode::BAD_REQUEST, why, Some(spec));
        }
    };
    // Sign first: a field outside the link grammar's range is refused here, before any row
    // says it was sent.
    let datagram = {
        let msg = spec.message(unix_now());
        lock(&shared.operator).sign_to(Some(slave_id), &msg)
    };
    let datagram = match datagram {
        Ok(d) => d,
        Err(e) => {
            let why = e.to_string();
            audit_refusal(&why);
            return refused(StatusCode::UNPROCESSABLE_ENTITY, why, Some(spec));
        }
    };
    let seq = datagram
        .as_str()
        .split(' ')
        .nth(2)
        .and_then(|t| t.parse::<u64>().ok());
    let what = describe_spec(&spec);
    let what = if matches!(req.command, PageCommand::Reengage(_)) {
        format!("RE-ENGAGE: {what}")
    } else {
        what
    };
    let action = shared.audit(&Entry {
        t_unix: unix_now(),
        kind: Kind::Action,
        who: &shared.identity,
        what: &what,
        vehicle: &req.target,
        outcome: &format!("sent to {master_key}"),
        ref_id: None,
    });
    let key = fleet::operator::request_key(fleet_name, &master_id);
    let t0 = Instant::now();
    let put = lock(&shared.stopper)
        .session
        .put(key.as_str(), datagram.as_bytes().to_vec())
        .wait();
    let operator = lock(&shared.operator).sender().to_owned();
    let answer = match (put, seq) {
        (Err(e), _) => Err(format!("zenoh: {e}")),
        (Ok(()), None) => Err("the request has no sequence number".into()),
        (Ok(()), Some(seq)) => {
            let sh = Arc::clone(&shared);
            let op = operator.clone();
            tokio::task::spawn_blocking(move || {
                while t0.elapsed() < REQUEST_DEADLINE {
                    if let Some(r) = lock(&sh.replies).remove(&(op.clone(), seq)) {
                        return Ok(r);
                    }
                    std::thread::sleep(Duration::from_millis(2));
                }
                Err(format!(
                    "no answer from {master_key} within 1 s (is it running with --operator {op} and the same key?)"
                ))
            })
            .await
            .unwrap_or_else(|e| Err(e.to_string()))
        }
    };
    let latency_ms = t0.elapsed().as_secs_f64() * 1e3;
    let (status, reply) = match answer {
        Ok(r) => (
            if r.accepted {
                StatusCode::OK
            } else {
                StatusCode::UNPROCESSABLE_ENTITY
            },
            CommandReply {
                accepted: r.accepted,
                master: Some(master_id.clone()),
                seq,
                command: Some(spec),
                reason: r.reason,
                latency_ms: Some(latency_ms),
                audit: None,
            },
        ),
        Err(why) => (
            StatusCode::GATEWAY_TIMEOUT,
            CommandReply {
                accepted: false,
                master: Some(master_id.clone()),
                seq,
                command: Some(spec),
                reason: Some(why),
                latency_ms: None,
                audit: None,
            },
        ),
    };
    let outcome = if reply.accepted {
        format!("accepted by {master_id} in {latency_ms:.1} ms")
    } else {
        format!(
            "refused: {}",
            reply.reason.as_deref().unwrap_or("no reason given")
        )
    };
    let _ = shared.audit(&Entry {
        t_unix: unix_now(),
        kind: Kind::Outcome,
        who: &shared.identity,
        what: &what,
        vehicle: &req.target,
        outcome: &outcome,
        ref_id: action.as_ref().ok().copied().flatten(),
    });
    tracing::info!(target = %req.target, "{what}: {outcome}");
    let reply = CommandReply {
        audit: action.err().map(|e| format!("NOT in the audit trail: {e}")),
        ..reply
    };
    (status, Json(reply)).into_response()
}

/// Send CS to every target every [`STOP_RETRY`] until its SS is back or [`STOP_DEADLINE`].
fn send_stops(shared: &Shared, targets: &[StopTarget]) -> Vec<StopOutcome> {
    let t0 = Instant::now();
    let mut out: Vec<StopOutcome> = targets
        .iter()
        .map(|(k, _, t)| StopOutcome {
            key: k.clone(),
            confirmed: false,
            latency_ms: None,
            sends: 0,
            error: t.as_ref().err().cloned(),
        })
        .collect();
    let mut next_send = t0;
    while t0.elapsed() < STOP_DEADLINE {
        let now = Instant::now();
        if now >= next_send {
            next_send = now + STOP_RETRY;
            let mut st = lock(&shared.stopper);
            for (o, (_, _, target)) in out.iter_mut().zip(targets) {
                let Ok(target) = target else { continue };
                if o.confirmed {
                    continue;
                }
                let cs = LinkMessage::StopCommand { t: unix_now() };
                let d = match st.signer.sign(&cs) {
                    Ok(d) => d,
                    Err(e) => {
                        o.error = Some(e.to_string());
                        continue;
                    }
                };
                let res = match target {
                    LinkTarget::Udp(a) => st
                        .udp
                        .send_to(d.as_bytes(), a)
                        .map(|_| ())
                        .map_err(|e| e.to_string()),
                    LinkTarget::Zenoh(k) => st
                        .session
                        .put(k.as_str(), d.as_bytes().to_vec())
                        .wait()
                        .map_err(|e| e.to_string()),
                };
                o.sends += 1;
                if let Err(e) = res {
                    o.error = Some(e);
                }
            }
        }
        {
            let conf = lock(&shared.confirmations);
            for (o, (_, id, _)) in out.iter_mut().zip(targets) {
                if !o.confirmed
                    && let Some(at) = conf.get(id)
                    && *at >= t0
                {
                    o.confirmed = true;
                    o.latency_ms = Some(at.duration_since(t0).as_secs_f64() * 1e3);
                }
            }
        }
        if out.iter().all(|o| o.confirmed) {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    out
}
