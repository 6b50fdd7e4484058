//! gpsd's JSON protocol, as a client that asked for `?WATCH={"enable":true,"json":true}`.
//!
//! gpsd sends one JSON object per line (CR LF). The master reads two classes (gpsd_json(5)):
//! `TPV` (`mode`: 0 unknown, 1 no fix, 2 2D, 3 3D; `lat`, `lon` in degrees; `track`, course
//! over ground in degrees from true north; `speed` over ground in m/s; `time`, ISO 8601 UTC)
//! and `ATT` (`heading`, degrees from true north: gpsd reports a receiver's NMEA 0183 `HDT` as
//! an ATT with `heading`). Everything else (VERSION, DEVICES, WATCH, SKY, ...) is skipped.
//!
//! gpsd emits a cycle's TPV when the cycle's position sentences are in, and the ATT of an
//! `HDT` as the sentence arrives, with no time of its own; so while ATT reports come in (one
//! within [`ATT_PRESENT_S`]), a TPV waits for the next ATT and the pair is one fix. Without
//! ATT, the TPV's `track` is the heading. A receiver that sends `HDT` before its position
//! sentences pairs one cycle late (docs/master.md).
//!
//! Lines are bounded ([`MAX_LINE_BYTES`]): a longer line, or one that never ends, is one
//! [`GpsdError::TooLong`] and is skipped to its newline, the memory held never more than the
//! bound. A line that does not parse, or a value out of range, is a typed error and changes
//! nothing.

use super::{Fix, FixEvent, FixRangeError, NoFixReason};
use serde_json::Value;

/// The request that starts gpsd's JSON reports.
pub const WATCH_REQUEST: &str = "?WATCH={\"enable\":true,\"json\":true}\n";
/// Longest line taken, bytes (gpsd's own reports are at most a few KiB).
pub const MAX_LINE_BYTES: usize = 16 * 1024;
/// Longest `time` string kept, characters (ISO 8601 needs 24 to 30).
pub const MAX_TIME_CHARS: usize = 40;
/// An ATT within this long before a TPV means the receiver reports heading: the TPV waits
/// for its ATT, s (one 1 Hz cycle with room to spare).
pub const ATT_PRESENT_S: f64 = 1.5;
/// Longest a TPV waits for its ATT, s.
pub const PAIR_WINDOW_S: f64 = 1.0;

/// Why a field of a report was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FieldProblem {
    /// Absent.
    Missing,
    /// Not a JSON number.
    NotANumber,
    /// Not an integer 0..=255.
    NotASmallInteger,
    /// Not a string of at most [`MAX_TIME_CHARS`] characters.
    NotAShortString,
}

impl std::fmt::Display for FieldProblem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FieldProblem::Missing => "missing",
            FieldProblem::NotANumber => "not a number",
            FieldProblem::NotASmallInteger => "not an integer 0..=255",
            FieldProblem::NotAShortString => "not a string of at most 40 characters",
        })
    }
}

/// A line gpsd sent that the master did not take.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GpsdError {
    /// Longer than [`MAX_LINE_BYTES`] (or without an end): skipped to its newline.
    #[error("line longer than {limit} bytes: skipped to its end")]
    TooLong {
        /// The bound, bytes.
        limit: usize,
    },
    /// Not JSON (or not UTF-8).
    #[error("not JSON: {why}")]
    Json {
        /// serde_json's message.
        why: String,
    },
    /// JSON, but not an object with a string `class`.
    #[error("not a gpsd report (no string \"class\")")]
    NoClass,
    /// A field of a TPV or ATT.
    #[error("{class} {field}: {problem}")]
    Field {
        /// `TPV` or `ATT`.
        class: &'static str,
        /// The field's name.
        field: &'static str,
        /// What was wrong.
        problem: FieldProblem,
    },
    /// A value outside its range.
    #[error("{class}: {source}")]
    Range {
        /// `TPV` or `ATT`.
        class: &'static str,
        /// Which value.
        source: FixRangeError,
    },
}

impl GpsdError {
    /// A required field was absent (a TPV before gpsd knows speed or course, say): not
    /// malformed, only incomplete.
    pub fn is_incomplete(&self) -> bool {
        matches!(
            self,
            GpsdError::Field {
                problem: FieldProblem::Missing,
                ..
            }
        )
    }
}

/// A TPV with a 2D or 3D fix.
#[derive(Debug, Clone, PartialEq)]
pub struct Tpv {
    /// 2 or 3.
    pub mode: u8,
    /// Latitude, deg.
    pub lat_deg: f64,
    /// Longitude, deg.
    pub lon_deg: f64,
    /// Course over ground, deg from true north (absent at first, or standing).
    pub track_deg: Option<f64>,
    /// Speed over ground, m/s.
    pub speed_mps: f64,
    /// The receiver's time of the fix, ISO 8601 UTC, as gpsd wrote it.
    pub time: Option<String>,
}

/// One line of gpsd, typed.
#[derive(Debug, Clone, PartialEq)]
pub enum Report {
    /// A TPV with a fix.
    Tpv(Tpv),
    /// A TPV with mode 0 or 1.
    TpvNoFix {
        /// Its mode.
        mode: u8,
    },
    /// An ATT; `heading` where it has one, deg from true north.
    Att {
        /// Heading, deg, [0, 360].
        heading_deg: Option<f64>,
    },
    /// Another class (VERSION, DEVICES, WATCH, SKY, ...).
    Other,
}

fn number(
    obj: &serde_json::Map<String, Value>,
    class: &'static str,
    field: &'static str,
) -> Result<Option<f64>, GpsdError> {
    match obj.get(field) {
        None => Ok(None),
        Some(Value::Number(n)) => n.as_f64().map(Some).ok_or(GpsdError::Field {
            class,
            field,
            problem: FieldProblem::NotANumber,
        }),
        Some(_) => Err(GpsdError::Field {
            class,
            field,
            problem: FieldProblem::NotANumber,
        }),
    }
}

fn required(
    obj: &serde_json::Map<String, Value>,
    class: &'static str,
    field: &'static str,
) -> Result<f64, GpsdError> {
    number(obj, class, field)?.ok_or(GpsdError::Field {
        class,
        field,
        problem: FieldProblem::Missing,
    })
}

fn range(
    class: &'static str,
    field: &'static str,
    v: f64,
    min: f64,
    max: f64,
) -> Result<f64, GpsdError> {
    super::within(field, v, min, max).map_err(|source| GpsdError::Range { class, source })
}

/// Parse one line (without its line terminator). Total: every input is a report or an error.
pub fn parse_report(line: &[u8]) -> Result<Report, GpsdError> {
    if line.len() > MAX_LINE_BYTES {
        return Err(GpsdError::TooLong {
            limit: MAX_LINE_BYTES,
        });
    }
    let v: Value =
        serde_json::from_slice(line).map_err(|e| GpsdError::Json { why: e.to_string() })?;
    let Value::Object(obj) = v else {
        return Err(GpsdError::NoClass);
    };
    let Some(Value::String(class)) = obj.get("class") else {
        return Err(GpsdError::NoClass);
    };
    match class.as_str() {
        "TPV" => {
            const C: &str = "TPV";
            let mode = match obj.get("mode") {
                None => {
                    return Err(GpsdError::Field {
                        class: C,
                        field: "mode",
                        problem: FieldProblem::Missing,
                    });
                }
                Some(m) => {
                    m.as_u64()
                        .and_then(|m| u8::try_from(m).ok())
                        .ok_or(GpsdError::Field {
                            class: C,
                            field: "mode",
                            problem: FieldProblem::NotASmallInteger,
                        })?
                }
            };
            let time = match obj.get("time") {
                None => None,
                Some(Value::String(s)) if s.chars().count() <= MAX_TIME_CHARS => Some(s.clone()),
                Some(_) => {
                    return Err(GpsdError::Field {
                        class: C,
                        field: "time",
                        problem: FieldProblem::NotAShortString,
                    });
                }
            };
            if mode < 2 {
                return Ok(Report::TpvNoFix { mode });
            }
            let lat_deg = range(C, "latitude", required(&obj, C, "lat")?, -90.0, 90.0)?;
            let lon_deg = range(C, "longitude", required(&obj, C, "lon")?, -180.0, 180.0)?;
            let speed_mps = range(
                C,
                "speed",
                required(&obj, C, "speed")?,
                -super::MAX_SPEED_MPS,
                super::MAX_SPEED_MPS,
            )?;
            let track_deg = match number(&obj, C, "track")? {
                Some(t) => Some(range(C, "track", t, 0.0, 360.0)?),
                None => None,
            };
            Ok(Report::Tpv(Tpv {
                mode,
                lat_deg,
                lon_deg,
                track_deg,
                speed_mps,
                time,
            }))
        }
        "ATT" => {
            let heading_deg = match number(&obj, "ATT", "heading")? {
                Some(h) => Some(range("ATT", "heading", h, 0.0, 360.0)?),
                None => None,
            };
            Ok(Report::Att { heading_deg })
        }
        _ => Ok(Report::Other),
    }
}

/// Splits gpsd's byte stream into lines, holding at most [`MAX_LINE_BYTES`] of one.
#[derive(Debug, Default)]
pub struct LineSplitter {
    buf: Vec<u8>,
    /// In a line that is already too long: drop bytes up to its newline.
    skipping: bool,
}

impl LineSplitter {
    /// An empty splitter.
    pub fn new() -> Self {
        Self::default()
    }

    /// Bytes held of the line not yet ended.
    pub fn held(&self) -> usize {
        self.buf.len()
    }

    /// Take `chunk`; `each` gets every line it completes (without CR LF, empty lines left
    /// out) or one [`GpsdError::TooLong`] per line over the bound, as soon as it passes it.
    pub fn feed(&mut self, chunk: &[u8], mut each: impl FnMut(Result<&[u8], GpsdError>)) {
        let too_long = GpsdError::TooLong {
            limit: MAX_LINE_BYTES,
        };
        for piece in chunk.split_inclusive(|&b| b == b'\n') {
            let ends = piece.last() == Some(&b'\n');
            let body = if ends {
                &piece[..piece.len() - 1]
            } else {
                piece
            };
            if self.skipping {
                if ends {
                    self.skipping = false;
                }
                continue;
            }
            if self.buf.len() + body.len() > MAX_LINE_BYTES {
                self.buf.clear();
                self.skipping = !ends;
                each(Err(too_long.clone()));
                continue;
            }
            if ends {
                let line = if self.buf.is_empty() {
                    body
                } else {
                    self.buf.extend_from_slice(body);
                    &self.buf[..]
                };
                let line = line.strip_suffix(b"\r").unwrap_or(line);
                if !line.is_empty() {
                    each(Ok(line));
                }
                self.buf.clear();
            } else {
                self.buf.extend_from_slice(body);
            }
        }
    }

    /// The connection closed: a line without its newline is dropped.
    pub fn reset(&mut self) {
        self.buf.clear();
        self.skipping = false;
    }
}

/// What the master took from gpsd, for the exit summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GpsdCounters {
    /// Lines read.
    pub lines: u64,
    /// TPVs with a fix.
    pub tpv: u64,
    /// TPVs with mode 0 or 1.
    pub tpv_no_fix: u64,
    /// ATTs with a heading.
    pub att: u64,
    /// Other classes.
    pub other: u64,
    /// Valid fixes made.
    pub fixes: u64,
    /// Lines over the bound.
    pub too_long: u64,
    /// Lines that are not gpsd JSON, or have a field of the wrong type.
    pub malformed: u64,
    /// TPVs without a field a fix needs (speed; track when there is no ATT).
    pub incomplete: u64,
    /// Values out of range.
    pub out_of_range: u64,
    /// TPVs that waited for an ATT that never came (superseded or too old).
    pub unpaired: u64,
}

impl GpsdCounters {
    /// Lines refused, all kinds.
    pub fn refused(&self) -> u64 {
        self.too_long + self.malformed + self.incomplete + self.out_of_range
    }
}

/// Where the heading of the newest fix came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HeadingSource {
    /// ATT `heading` (a receiver's HDT).
    Att,
    /// TPV `track` (course over ground).
    Track,
}

/// gpsd's reports to fixes: the pairing of TPV and ATT, the counters.
#[derive(Debug, Default)]
pub struct GpsdPose {
    pending: Option<(Tpv, f64)>,
    last_att_s: Option<f64>,
    heading_source: Option<HeadingSource>,
    counters: GpsdCounters,
}

impl GpsdPose {
    /// Nothing heard yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The counters so far.
    pub fn counters(&self) -> GpsdCounters {
        self.counters
    }

    /// Where the newest fix's heading came from.
    pub fn heading_source(&self) -> Option<HeadingSource> {
        self.heading_source
    }

    /// One line from [`LineSplitter::feed`], received at `t` (s, master clock): a fix, a
    /// no-fix, nothing (a TPV waiting for its ATT, another class), or the error that refused
    /// it (counted; nothing changed).
    pub fn on_line(
        &mut self,
        line: Result<&[u8], GpsdError>,
        t: f64,
    ) -> Result<Option<FixEvent>, GpsdError> {
        let out = line
            .and_then(parse_report)
            .and_then(|r| self.on_report(r, t));
        match &out {
            Err(GpsdError::TooLong { .. }) => self.counters.too_long += 1,
            Err(GpsdError::Range { .. }) => self.counters.out_of_range += 1,
            Err(e) if e.is_incomplete() => self.counters.incomplete += 1,
            Err(_) => self.counters.malformed += 1,
            Ok(Some(FixEvent::Valid(_))) => self.counters.fixes += 1,
            Ok(_) => {}
        }
        if !matches!(out, Err(GpsdError::TooLong { .. })) {
            self.counters.lines += 1;
        }
        out
    }

    /// A parsed report received at `t`.
    pub fn on_report(&mut self, r: Report, t: f64) -> Result<Option<FixEvent>, GpsdError> {
        match r {
            Report::Other => {
                self.counters.other += 1;
                Ok(None)
            }
            Report::TpvNoFix { mode } => {
                self.counters.tpv_no_fix += 1;
                self.drop_pending();
                Ok(Some(FixEvent::NoFix {
                    received_s: t,
                    why: NoFixReason::GpsdMode(mode),
                }))
            }
            Report::Tpv(tpv) => {
                self.counters.tpv += 1;
                let att_present = self
                    .last_att_s
                    .is_some_and(|a| t - a >= 0.0 && t - a <= ATT_PRESENT_S);
                if att_present {
                    self.drop_pending();
                    self.pending = Some((tpv, t));
                    return Ok(None);
                }
                let track = tpv.track_deg.ok_or(GpsdError::Field {
                    class: "TPV",
                    field: "track",
                    problem: FieldProblem::Missing,
                })?;
                let fix = make_fix(&tpv, track, t)?;
                self.heading_source = Some(HeadingSource::Track);
                Ok(Some(FixEvent::Valid(fix)))
            }
            Report::Att { heading_deg: None } => {
                self.counters.other += 1;
                Ok(None)
            }
            Report::Att {
                heading_deg: Some(h),
            } => {
                self.counters.att += 1;
                self.last_att_s = Some(t);
                match self.pending.take() {
                    Some((tpv, at)) if t - at >= 0.0 && t - at <= PAIR_WINDOW_S => {
                        let fix = make_fix(&tpv, h, at)?;
                        self.heading_source = Some(HeadingSource::Att);
                        Ok(Some(FixEvent::Valid(fix)))
                    }
                    Some(_) => {
                        self.counters.unpaired += 1;
                        Ok(None)
                    }
                    None => Ok(None),
                }
            }
        }
    }

    fn drop_pending(&mut self) {
        if self.pending.take().is_some() {
            self.counters.unpaired += 1;
        }
    }

    /// The connection to gpsd closed: a TPV waiting for its ATT is dropped.
    pub fn disconnected(&mut self) {
        self.drop_pending();
        self.last_att_s = None;
    }
}

/// The fix of `tpv` with `heading` (received at `t`: the TPV's receipt).
fn make_fix(tpv: &Tpv, heading: f64, t: f64) -> Result<Fix, GpsdError> {
    Fix::new(tpv.lat_deg, tpv.lon_deg, heading, tpv.speed_mps, t).map_err(|source| {
        GpsdError::Range {
            class: "TPV",
            source,
        }
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests;
