//! Zenoh at the edge (feature `telemetry`): opening a session, and the publisher thread that
//! takes telemetry off the control loop.
//!
//! The control thread hands samples to [`TelemetrySender::offer`], which never blocks: a
//! bounded queue ([`QUEUE_DEPTH`]) to the publisher thread; a sample that does not fit is
//! dropped and counted ([`TelemetrySender::dropped`], published in every state). The publisher
//! thread owns the zenoh publishers; zenoh's own congestion control is `Drop` as well, so a
//! slow network never pushes back into the gateway.
//!
//! Peer mode with multicast scouting is zenoh's default: on one LAN every node finds every
//! other with no router. Across networks every node is pointed at a router with
//! `connect = ["tcp/<router>:7447"]` (see docs/supervisor.md).

use crate::telemetry::{self, SignalSample, VehicleState};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use zenoh::Wait;

/// Samples that may wait for the publisher thread.
pub const QUEUE_DEPTH: usize = 64;

/// How to join the zenoh network: the `--zenoh-*` options of every binary that takes them
/// (gateway, master-sim, supervisor: `#[command(flatten)]`), defined once here.
#[derive(Debug, Clone, Default, PartialEq, Eq, clap::Args)]
pub struct ZenohOptions {
    /// Zenoh mode: peer (default, LAN, no router) or client (through a router).
    #[arg(id = "zenoh_mode", long = "zenoh-mode", value_name = "MODE")]
    pub mode: Option<String>,
    /// Zenoh endpoint to connect to, e.g. tcp/192.168.1.10:7447 (a router or a peer;
    /// repeatable).
    #[arg(id = "zenoh_connect", long = "zenoh-connect", value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(id = "zenoh_listen", long = "zenoh-listen", value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Turn zenoh's multicast scouting off (loopback tests; networks without multicast).
    #[arg(id = "zenoh_no_multicast", long = "zenoh-no-multicast")]
    pub no_multicast: bool,
}

fn json_list(items: &[String]) -> String {
    serde_json::to_string(items).unwrap_or_else(|_| "[]".into())
}

/// Open a zenoh session (blocking; zenoh runs its own runtime threads).
pub fn open_session(opts: &ZenohOptions) -> Result<zenoh::Session, String> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v)
            .map_err(|e| format!("zenoh config {k} = {v}: {e}"))
    };
    if let Some(m) = &opts.mode {
        if m != "peer" && m != "client" {
            return Err(format!("zenoh mode {m:?}: expected peer or client"));
        }
        set(&mut c, "mode", &format!("{m:?}"))?;
    }
    if !opts.connect.is_empty() {
        set(&mut c, "connect/endpoints", &json_list(&opts.connect))?;
    }
    if !opts.listen.is_empty() {
        set(&mut c, "listen/endpoints", &json_list(&opts.listen))?;
    }
    if opts.no_multicast {
        set(&mut c, "scouting/multicast/enabled", "false")?;
    }
    zenoh::open(c)
        .wait()
        .map_err(|e| format!("zenoh session: {e}"))
}

/// One thing to publish.
#[derive(Debug)]
pub enum Outgoing {
    /// A state sample.
    State(Box<VehicleState>),
    /// A signals sample.
    Signals(Box<SignalSample>),
}

/// The control thread's end: hand samples over without ever waiting.
#[derive(Debug, Clone)]
pub struct TelemetrySender {
    tx: crossbeam_channel::Sender<Outgoing>,
    dropped: Arc<AtomicU64>,
    published: Arc<AtomicU64>,
}

impl TelemetrySender {
    /// Queue `o` for the publisher; a full queue drops it (counted). Never blocks.
    pub fn offer(&self, o: Outgoing) {
        if self.tx.try_send(o).is_err() {
            self.dropped.fetch_add(1, Ordering::Relaxed);
        }
    }

    /// Samples dropped so far (queue full, or the publisher gone).
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Samples handed to zenoh so far.
    pub fn published(&self) -> u64 {
        self.published.load(Ordering::Relaxed)
    }
}

/// Start the publisher thread for `tractor/<fleet>/<vehicle>/{state,signals}`.
pub fn spawn_publisher(
    session: zenoh::Session,
    fleet: &str,
    vehicle: &str,
) -> Result<TelemetrySender, String> {
    telemetry::check_name(fleet).map_err(|e| e.to_string())?;
    telemetry::check_name(vehicle).map_err(|e| e.to_string())?;
    let declare = |topic: &str| {
        session
            .declare_publisher(telemetry::key_expr(fleet, vehicle, topic))
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .express(true)
            .wait()
            .map_err(|e| format!("zenoh publisher: {e}"))
    };
    let state_pub = declare("state")?;
    let signals_pub = declare("signals")?;
    let (tx, rx) = crossbeam_channel::bounded::<Outgoing>(QUEUE_DEPTH);
    let published = Arc::new(AtomicU64::new(0));
    let sent = Arc::clone(&published);
    std::thread::Builder::new()
        .name("telemetry".into())
        .spawn(move || {
            let _session = session;
            let mut errors = 0u64;
            for o in rx.iter() {
                let res = match &o {
                    Outgoing::State(s) => state_pub.put(telemetry::encode(s.as_ref())).wait(),
                    Outgoing::Signals(s) => signals_pub.put(telemetry::encode(s.as_ref())).wait(),
                };
                match res {
                    Ok(()) => {
                        sent.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(e) => {
                        errors += 1;
                        if errors.is_power_of_two() {
                            tracing::warn!(errors, "telemetry publish failed: {e}");
                        }
                    }
                }
            }
        })
        .map_err(|e| format!("telemetry thread: {e}"))?;
    Ok(TelemetrySender {
        tx,
        dropped: Arc::new(AtomicU64::new(0)),
        published,
    })
}

/// A sender whose queue nobody empties (tests of the drop counting).
pub fn detached_sender(depth: usize) -> (TelemetrySender, crossbeam_channel::Receiver<Outgoing>) {
    let (tx, rx) = crossbeam_channel::bounded(depth);
    (
        TelemetrySender {
            tx,
            dropped: Arc::new(AtomicU64::new(0)),
            published: Arc::new(AtomicU64::new(0)),
        },
        rx,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::TELEMETRY_VERSION;

    fn sample() -> Outgoing {
        Outgoing::Signals(Box::new(SignalSample {
            v: TELEMETRY_VERSION,
            fleet: "f".into(),
            vehicle: "v".into(),
            t_unix: 0.0,
            signals: Vec::new(),
        }))
    }

    #[test]
    fn a_full_queue_drops_and_counts_without_blocking() {
        let (s, rx) = detached_sender(3);
        for _ in 0..10 {
            s.offer(sample());
        }
        assert_eq!(s.dropped(), 7);
        assert_eq!(rx.len(), 3);
        drop(rx);
        s.offer(sample());
        assert_eq!(s.dropped(), 8);
    }

    #[test]
    fn a_bad_mode_is_refused_before_zenoh_starts() {
        let o = ZenohOptions {
            mode: Some("router-ish".into()),
            ..ZenohOptions::default()
        };
        assert!(open_session(&o).is_err());
    }
}
