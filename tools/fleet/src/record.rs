//! The supervisor's recording of a run in MCAP (`supervisor --record FILE.mcap`, issue #23 item
//! 3): every state and signals sample it accepts, as received, in a file for Foxglove.
//!
//! # Layout
//!
//! One channel per vehicle and topic, `/tractor/<fleet>/<vehicle>/state` and `…/signals`
//! ([`topic`]), message encoding `json`: a message is the payload as it came off zenoh, written
//! only after it decoded as its type ([`Sample`] holds the decoded value). Two schemas of
//! encoding `jsonschema` (the MCAP registry's well-known encodings), [`state_schema`] and
//! [`signals_schema`]. A message's `log_time` is the supervisor's receive time, never less than
//! the previous message's (a wall clock stepped back, or two zenoh threads racing, would
//! otherwise put them out of order); its `publish_time` is the sample's own `t_unix`; both in ns
//! since the Unix epoch. `sequence` counts the channel's messages from 0.
//!
//! The schemas are written for Foxglove's JSON Schema reader, which takes one `type` per
//! property and no arrays of arrays: a field that may be `null` is given its non-null type (its
//! description says when it is null), and `path` (pairs `[x, y]`) is left out of the properties
//! (JSON Schema then puts no constraint on it; every message still holds it).
//!
//! # Bounds
//!
//! At most [`MAX_CHANNELS`] channels: a sample for another is dropped and counted
//! ([`RecordError::ChannelsFull`]), and no table grows. A chunk is uncompressed (the crate
//! without its zstd and lz4 C code) and built in memory, then written whole when
//! [`Recorder::flush`] closes it (the supervisor calls it every [`FLUSH_PERIOD`]): the file on
//! disk is whole records, never a chunk whose length is still to be filled in (only a kill in
//! the middle of a chunk's own write leaves that chunk cut short). So memory
//! holds one period's samples, and the writer one chunk index per chunk (about 100 bytes) for the
//! summary, which grows by that much a period while samples come.
//!
//! # Failures and kills
//!
//! The first write error stops the recording: the writer is dropped without writing another
//! byte; the samples of the chunk that failed and every later one are counted as not written
//! ([`RecordError::Stopped`]). Such a file, like one whose writer was killed (SIGKILL, power
//! loss), has no summary and no footer, and holds every message up to the last chunk written,
//! i.e. all but at most the last [`FLUSH_PERIOD`]: readers that go through the file from its
//! start read them (`mcap recover`, which writes an indexed copy; the crate's readers with
//! `IgnoreEndMagic` / `skip_end_magic`), a reader that wants the footer (`mcap info`, the crate's
//! `Summary::read`) refuses the file. [`Recorder::finish`] writes the summary and the footer.

use gateway::telemetry::{SignalSample, VehicleState};
use mcap::records::MessageHeader;
use serde_json::{Value, json};
use std::collections::{BTreeMap, HashMap};
use std::io::{Seek, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Most channels a recording holds (vehicles × 2 topics).
pub const MAX_CHANNELS: usize = 256;
/// How often the supervisor writes the open chunk to the file (what a kill may lose).
pub const FLUSH_PERIOD: Duration = Duration::from_secs(1);
/// Schema name of the state channels.
pub const STATE_SCHEMA: &str = "tractor.VehicleState";
/// Schema name of the signals channels.
pub const SIGNALS_SCHEMA: &str = "tractor.SignalSample";

/// What the recording could not do.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file is there already: a recording is never overwritten.
    #[error("recording {}: already exists (a recording is never overwritten)", .0.display())]
    Exists(PathBuf),
    /// The file's directory is missing.
    #[error("recording {}: directory {} does not exist", path.display(), dir.display())]
    NoDirectory {
        /// The file.
        path: PathBuf,
        /// Its directory.
        dir: PathBuf,
    },
    /// The file's "directory" is something else.
    #[error("recording {}: {} is not a directory", path.display(), dir.display())]
    NotADirectory {
        /// The file.
        path: PathBuf,
        /// What stands where its directory should be.
        dir: PathBuf,
    },
    /// The file could not be created.
    #[error("recording {}: {source}", path.display())]
    Create {
        /// The file.
        path: PathBuf,
        /// The system's error.
        source: std::io::Error,
    },
    /// The MCAP header or a schema could not be written.
    #[error("recording: writing the MCAP header: {}", describe(.0))]
    Start(#[source] mcap::McapError),
    /// The channel table is full: this sample was dropped (the recording goes on).
    #[error("recording: {topic} not recorded: {MAX_CHANNELS} channels already")]
    ChannelsFull {
        /// The channel that would have been added.
        topic: String,
    },
    /// A write failed: the recording stopped here.
    #[error("recording stopped: writing {topic}: {}", describe(.source))]
    Write {
        /// The channel written to.
        topic: String,
        /// The writer's error.
        source: mcap::McapError,
    },
    /// Closing a chunk (or flushing the file) failed: the recording stopped here.
    #[error("recording stopped: closing a chunk: {}", describe(.0))]
    Flush(#[source] mcap::McapError),
    /// The recording had stopped at an earlier write error.
    #[error("recording stopped at an earlier write error")]
    Stopped,
    /// The summary and footer could not be written.
    #[error("recording: writing the summary and footer: {}", describe(.0))]
    Finish(#[source] mcap::McapError),
    /// The file could not be flushed after the footer.
    #[error("recording: flushing the file after the footer: {0}")]
    FinishIo(#[source] std::io::Error),
}

/// The writer's error with the system's underneath (McapError::Io's text alone does not say
/// which).
fn describe(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::Io(io) => format!("{e}: {io}"),
        _ => e.to_string(),
    }
}

/// A sample accepted by the supervisor: the decoded value, whose JSON is recorded.
#[derive(Debug, Clone, Copy)]
pub enum Sample<'a> {
    /// `tractor/<fleet>/<vehicle>/state`.
    State(&'a VehicleState),
    /// `tractor/<fleet>/<vehicle>/signals`.
    Signals(&'a SignalSample),
}

impl Sample<'_> {
    /// The channel it goes to.
    pub fn topic(&self) -> String {
        match self {
            Self::State(s) => topic(&s.fleet, &s.vehicle, "state"),
            Self::Signals(s) => topic(&s.fleet, &s.vehicle, "signals"),
        }
    }

    fn t_unix(&self) -> f64 {
        match self {
            Self::State(s) => s.t_unix,
            Self::Signals(s) => s.t_unix,
        }
    }
}

/// `/tractor/<fleet>/<vehicle>/<state|signals>`.
pub fn topic(fleet: &str, vehicle: &str, stream: &str) -> String {
    format!("/tractor/{fleet}/{vehicle}/{stream}")
}

/// Unix seconds to ns (whole seconds and the fraction apart, so that `….25` is exact); a
/// negative or not finite time is 0.
pub fn unix_s_to_ns(t: f64) -> u64 {
    if !t.is_finite() || t < 0.0 {
        return 0;
    }
    let s = t.floor();
    let frac_ns = ((t - s) * 1e9).round();
    // `as` saturates: a time past the year 2554 is u64::MAX.
    (s as u64)
        .saturating_mul(1_000_000_000)
        .saturating_add(frac_ns as u64)
}

/// What has been recorded so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct RecordStats {
    /// Messages written (the open chunk's included: on disk at the next flush).
    pub messages: u64,
    /// Channels opened.
    pub channels: usize,
    /// Samples dropped because the channel table was full.
    pub dropped: u64,
    /// Write errors (the first one stops the recording).
    pub write_errors: u64,
    /// Samples not written because of a write error (the failed chunk's, and every later one).
    pub not_written: u64,
    /// Whether a write error stopped the recording.
    pub stopped: bool,
}

struct Channel {
    id: u16,
    next_sequence: u32,
}

/// The MCAP writer of one recording, over any `Write + Seek` (the supervisor's is a
/// `BufWriter<File>`).
pub struct Recorder<W: Write + Seek> {
    /// `None` once a write failed.
    writer: Option<mcap::Writer<W>>,
    state_schema: u16,
    signals_schema: u16,
    channels: HashMap<String, Channel>,
    stats: RecordStats,
    last_log_time: u64,
    /// Messages in the open chunk (in memory until [`Recorder::flush`]).
    in_open_chunk: u64,
}

impl<W: Write + Seek> std::fmt::Debug for Recorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

/// Create the recording's file: refused, by name, when its directory is missing or the path
/// exists (anything at all, a dangling link included: `O_CREAT | O_EXCL`).
pub fn create_file(path: &Path) -> Result<std::fs::File, RecordError> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    match std::fs::metadata(dir) {
        Ok(m) if m.is_dir() => {}
        Ok(_) => {
            return Err(RecordError::NotADirectory {
                path: path.to_owned(),
                dir: dir.to_owned(),
            });
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(RecordError::NoDirectory {
                path: path.to_owned(),
                dir: dir.to_owned(),
            });
        }
        Err(source) => {
            return Err(RecordError::Create {
                path: path.to_owned(),
                source,
            });
        }
    }
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(path)
        .map_err(|source| {
            if source.kind() == std::io::ErrorKind::AlreadyExists {
                RecordError::Exists(path.to_owned())
            } else {
                RecordError::Create {
                    path: path.to_owned(),
                    source,
                }
            }
        })
}

impl<W: Write + Seek> Recorder<W> {
    /// Start a recording: the MCAP header and the two schemas.
    pub fn new(w: W) -> Result<Self, RecordError> {
        // No seeking: each chunk is built in memory and written whole (never a placeholder
        // length on disk); no size limit: a chunk ends at flush() alone.
        let opts = mcap::WriteOptions::new()
            .compression(None)
            .disable_seeking(true)
            .chunk_size(None)
            .profile("")
            .library(concat!("fleet supervisor ", env!("CARGO_PKG_VERSION")));
        let mut writer = opts.create(w).map_err(RecordError::Start)?;
        let state_schema = writer
            .add_schema(STATE_SCHEMA, "jsonschema", &schema_bytes(&state_schema()))
            .map_err(RecordError::Start)?;
        let signals_schema = writer
            .add_schema(
                SIGNALS_SCHEMA,
                "jsonschema",
                &schema_bytes(&signals_schema()),
            )
            .map_err(RecordError::Start)?;
        // The header and the schemas' chunk on disk at once: a reader of a killed recording
        // then knows the schemas whatever else was lost.
        writer.flush().map_err(RecordError::Start)?;
        Ok(Self {
            writer: Some(writer),
            state_schema,
            signals_schema,
            channels: HashMap::new(),
            stats: RecordStats::default(),
            last_log_time: 0,
            in_open_chunk: 0,
        })
    }

    /// Write one accepted sample: `payload` is its JSON as received, `log_time_ns` our
    /// receive time (ns since the Unix epoch).
    pub fn write(
        &mut self,
        sample: Sample<'_>,
        payload: &[u8],
        log_time_ns: u64,
    ) -> Result<(), RecordError> {
        let Some(writer) = self.writer.as_mut() else {
            self.stats.not_written += 1;
            return Err(RecordError::Stopped);
        };
        let topic = sample.topic();
        let found = self.channels.get(&topic).map(|c| c.id);
        let id = match found {
            Some(id) => id,
            None if self.channels.len() >= MAX_CHANNELS => {
                self.stats.dropped += 1;
                return Err(RecordError::ChannelsFull { topic });
            }
            None => {
                let (schema, fleet, vehicle) = match sample {
                    Sample::State(s) => (self.state_schema, &s.fleet, &s.vehicle),
                    Sample::Signals(s) => (self.signals_schema, &s.fleet, &s.vehicle),
                };
                let metadata = BTreeMap::from([
                    ("fleet".to_owned(), fleet.clone()),
                    ("vehicle".to_owned(), vehicle.clone()),
                ]);
                match writer.add_channel(schema, &topic, "json", &metadata) {
                    Ok(id) => {
                        self.channels.insert(
                            topic.clone(),
                            Channel {
                                id,
                                next_sequence: 0,
                            },
                        );
                        self.stats.channels = self.channels.len();
                        id
                    }
                    Err(source) => return Err(self.stop(Some(topic), source)),
                }
            }
        };
        let sequence = self.channels.get(&topic).map_or(0, |c| c.next_sequence);
        let log_time = log_time_ns.max(self.last_log_time);
        let header = MessageHeader {
            channel_id: id,
            sequence,
            log_time,
            publish_time: unix_s_to_ns(sample.t_unix()),
        };
        if let Err(source) = writer.write_to_known_channel(&header, payload) {
            return Err(self.stop(Some(topic), source));
        }
        if let Some(c) = self.channels.get_mut(&topic) {
            c.next_sequence = c.next_sequence.wrapping_add(1);
        }
        self.last_log_time = log_time;
        self.stats.messages += 1;
        self.in_open_chunk += 1;
        Ok(())
    }

    /// Write the open chunk and flush the file, so that a reader of a file without a footer
    /// (after a kill) sees every message up to here. Nothing to do when nothing was written
    /// since the last call, or when the recording has stopped.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        if self.in_open_chunk == 0 {
            return Ok(());
        }
        let Some(writer) = self.writer.as_mut() else {
            return Ok(());
        };
        match writer.flush() {
            Ok(()) => {
                self.in_open_chunk = 0;
                Ok(())
            }
            Err(source) => Err(self.stop(None, source)),
        }
    }

    /// Stop at a write error: the writer goes without another byte (its own drop would write
    /// the summary after whatever failed). The open chunk's messages are lost with it.
    fn stop(&mut self, topic: Option<String>, source: mcap::McapError) -> RecordError {
        if let Some(w) = self.writer.take() {
            drop(w.into_inner());
        }
        self.stats.write_errors += 1;
        self.stats.stopped = true;
        self.stats.messages = self.stats.messages.saturating_sub(self.in_open_chunk);
        self.stats.not_written += self.in_open_chunk;
        self.in_open_chunk = 0;
        match topic {
            Some(topic) => {
                self.stats.not_written += 1;
                RecordError::Write { topic, source }
            }
            None => RecordError::Flush(source),
        }
    }

    /// What has been recorded so far.
    pub fn stats(&self) -> RecordStats {
        self.stats
    }

    /// Write the summary and the footer, flush, and hand the stream back (to sync it).
    pub fn finish(mut self) -> Result<(RecordStats, W), RecordError> {
        let Some(mut writer) = self.writer.take() else {
            return Err(RecordError::Stopped);
        };
        writer.finish().map_err(RecordError::Finish)?;
        let mut w = writer.into_inner();
        w.flush().map_err(RecordError::FinishIo)?;
        Ok((self.stats, w))
    }
}

fn schema_bytes(v: &Value) -> Vec<u8> {
    serde_json::to_vec(v).unwrap_or_default()
}

fn number(description: &str) -> Value {
    json!({"type": "number", "description": description})
}

fn plane_pose(description: &str) -> Value {
    json!({
        "type": "object",
        "description": description,
        "properties": {
            "x_m": number("East, m"),
            "y_m": number("North, m"),
            "heading_deg": number("Heading, deg clockwise from north, [0, 360)"),
        },
        "required": ["x_m", "y_m", "heading_deg"],
    })
}

/// The JSON Schema of [`VehicleState`] (gateway/src/telemetry.rs).
pub fn state_schema() -> Value {
    let counter = |d: &str| json!({"type": "integer", "minimum": 0, "description": d});
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "VehicleState",
        "description": "One vehicle's state, 10 Hz on tractor/<fleet>/<vehicle>/state (gateway::telemetry). Fields described 'null when ...' may be null.",
        "$comment": "path ([[x, y], ...] on the field plane, m; the rest of the GOTO path) is left out of the properties: Foxglove's reader takes no arrays of arrays",
        "type": "object",
        "properties": {
            "v": {"type": "integer", "const": 1, "description": "Format version"},
            "fleet": {"type": "string", "description": "Fleet name"},
            "vehicle": {"type": "string", "description": "Vehicle (link) id"},
            "role": {"type": "string", "enum": ["slave", "master"]},
            "seq": {"type": "integer", "minimum": 0, "description": "Sample number (per publisher, from 0)"},
            "t_unix": number("Publisher's wall clock when the sample was made, Unix s"),
            "pose": plane_pose("Pose on the field plane; null when unknown"),
            "lat_deg": number("Latitude, WGS 84, deg; null when unknown"),
            "lon_deg": number("Longitude, WGS 84, deg; null when unknown"),
            "speed_mps": number("Speed over ground, m/s; null when unknown"),
            "mode": {"type": "string", "description": "idle, goto, follow (slave); the scenario's state (master)"},
            "gate": {"type": "string", "enum": ["silent", "engaged", "disengaged"]},
            "disengage_reason": {"type": "string", "description": "Why the gate released last; null when it never did"},
            "link_age_s": number("Age of the last authenticated master datagram, s (slaves); null otherwise"),
            "stale_feedback": {"type": "array", "items": {"type": "string"}, "description": "Feedback messages stale now (DBC names)"},
            "risk": number("Risk index of the last control period (GOTO); null otherwise"),
            "risk_ellipse": {
                "type": "object",
                "description": "The master's risk ellipse (paper Eq. 1); null when not published",
                "properties": {
                    "sigma_x_m": number("Lateral standard deviation, m"),
                    "sigma_y_m": number("Longitudinal standard deviation, m"),
                },
                "required": ["sigma_x_m", "sigma_y_m"],
            },
            "target": plane_pose("FOLLOW target point or GOTO goal on the field plane; null when none"),
            "lateral_error_m": number("Lateral error of the last control period, m; null when none"),
            "spacing_error_m": number("Spacing error, m (FOLLOW); null otherwise"),
            "link": {"type": "string", "description": "Where the vehicle's master link listens (udp/ADDR or zenoh); null when none"},
            "counters": {
                "type": "object",
                "description": "Counters, monotonic since the vehicle's start",
                "properties": {
                    "datagrams_ok": counter("Link datagrams accepted"),
                    "datagrams_rejected": counter("Link datagrams rejected"),
                    "wrong_role": counter("Of those: from a supervisor id with a message other than CS"),
                    "frames_in": counter("CAN frames received"),
                    "frames_out": counter("CAN frames sent"),
                    "engaged": counter("Times the gate engaged"),
                    "disengaged": counter("Times the gate released"),
                    "telemetry_dropped": counter("Telemetry samples dropped by the publisher's queue"),
                },
            },
            "transitions": {"type": "array", "items": {"type": "string"}, "description": "The gate's last transitions, oldest first"},
        },
        "required": ["v", "fleet", "vehicle", "role", "seq", "t_unix", "mode", "gate", "stale_feedback", "counters", "transitions"],
    })
}

/// The JSON Schema of [`SignalSample`] (gateway/src/telemetry.rs).
pub fn signals_schema() -> Value {
    json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "SignalSample",
        "description": "The decoded CAN signals of a vehicle's bus, on tractor/<fleet>/<vehicle>/signals (gateway::telemetry)",
        "type": "object",
        "properties": {
            "v": {"type": "integer", "const": 1, "description": "Format version"},
            "fleet": {"type": "string", "description": "Fleet name"},
            "vehicle": {"type": "string", "description": "Vehicle id"},
            "t_unix": number("Publisher's wall clock, Unix s"),
            "signals": {
                "type": "array",
                "description": "The latest value of every signal seen since the previous sample",
                "items": {
                    "type": "object",
                    "properties": {
                        "name": {"type": "string", "description": "MESSAGE.SIGNAL as in tractor.dbc"},
                        "value": number("Physical value in the DBC's unit; null when not available or error"),
                        "unit": {"type": "string", "description": "Unit from the DBC"},
                    },
                    "required": ["name", "unit"],
                },
            },
        },
        "required": ["v", "fleet", "vehicle", "t_unix", "signals"],
    })
}

#[cfg(test)]
mod tests;
