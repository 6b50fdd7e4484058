//! The master-link messages: the paper's Table 1 as text datagrams, plus the master's state.
//!
//! # Grammar (EBNF, ISO 14977)
//!
//! ```text
//! (* A message is printable ASCII (0x21..0x7E): no spaces, no tabs, no line terminator.   *)
//! (* Fields are separated by single commas; the header decides the exact field count.     *)
//! (* The whole datagram (message or authenticated envelope) is at most 256 bytes.         *)
//! message           = goto-command | goto-status | follow-command | follow-status
//!                   | stop-command | stop-status | situation-request | situation
//!                   | master-state | slave-state ;
//! goto-command      = "CG" , "," , time , "," , latitude , "," , longitude , "," , heading ;
//! goto-status       = "SG" , "," , time , "," , latitude , "," , longitude , "," , heading ;
//! follow-command    = "CF" , "," , time , "," , distance , "," , offset-angle ;
//! follow-status     = "SF" , "," , time , "," , distance , "," , offset-angle ;
//! stop-command      = "CS" , "," , time ;
//! stop-status       = "SS" , "," , time ;
//! situation-request = "R"  , "," , time ;
//! situation         = "S"  , "," , time , "," , latitude , "," , longitude , "," , heading ;
//! master-state      = "M"  , "," , time , "," , latitude , "," , longitude , "," , heading ,
//!                     "," , speed ;                     (* extension, not in Table 1 *)
//! slave-state       = "V"  , "," , node-id , "," , time , "," , latitude , "," , longitude ,
//!                     "," , heading , "," , speed , "," , mode , "," , gate ,
//!                     [ way-ahead ] ;                   (* extension: the fleet, issue 13 *)
//! way-ahead         = 4 * ( "," , offset , "," , offset ) ;
//!                     (* issue 24: four points of the path the slave will drive next, each
//!                        east then north of the position above; absent: no path known *)
//! addressed         = [ "@" , node-id , "," ] , message ; (* what a datagram carries *)
//! node-id           = id-char , { id-char } ;           (* 1 to 16 characters *)
//! id-char           = "A".."Z" | "a".."z" | "0".."9" | "_" | "-" ;
//! mode              = "idle" | "goto" | "follow" ;
//! gate              = "silent" | "engaged" | "disengaged" ;
//! time              = decimal ;  (* s, master clock,           0 <= t <= 1e10,  written .3f *)
//! latitude          = decimal ;  (* deg WGS 84, north > 0,   -90 <= lat <= 90,  written .7f *)
//! longitude         = decimal ;  (* deg WGS 84, east > 0,   -180 <= lon <= 180, written .7f *)
//! heading           = decimal ;  (* deg from north, clockwise, 0 <= h < 360,    written .2f *)
//! distance          = decimal ;  (* m, master to slave,        0 < d <= 100,    written .3f *)
//! offset-angle      = decimal ;  (* deg, relative angle,    -180 <= g <= 180,   written .2f *)
//! speed             = decimal ;  (* m/s, master speed V_m,   -10 <= v <= 10,    written .3f *)
//! offset            = decimal ;  (* m, east or north,      -99.9 <= o <= 99.9,  written .1f *)
//! decimal           = [ "-" ] , digit , { digit } , [ "." , digit , { digit } ] ;
//! digit             = "0" | "1" | "2" | "3" | "4" | "5" | "6" | "7" | "8" | "9" ;
//! ```
//!
//! Rejected, among others: empty fields, a leading `+`, exponents, `nan`, `inf`, hex, `.5`,
//! `5.`, whitespace anywhere, a trailing comma or newline. (A decimal long enough to overflow to
//! infinity does not fit in a datagram; it would be rejected as not finite.)
//!
//! Example: `CG,12.500,43.0712345,141.3456789,90.00`.
//!
//! # The fleet (one master, several slaves)
//!
//! A command (`CG`, `CF`, `CS`, `R`) may carry its recipient in front:
//! `@slave2,CF,12.000,5.000,90.00` is for the slave whose `link.slave_id` is `slave2` only;
//! every other slave ignores it (counted as not for us). Only commands take a recipient; an
//! `@` before any other message is rejected. A command without a recipient is the pair's
//! datagram, unchanged: a slave accepts it only while it knows of no other slave
//! (`link.fleet_slave_ids` empty apart from its own id); in a fleet it is refused, so that a
//! command can never steer more tractors than the master meant.
//!
//! The master's `M` is a broadcast to every slave. Every slave broadcasts its own state `V`
//! at 2 Hz: `V,slave2,12.500,43.0712345,141.3456789,90.00,1.000,follow,engaged` — its id,
//! its clock's stamp, pose (WGS 84), speed (m/s), operation and safety gate. A slave takes a
//! `V` only from an id in its `link.fleet_slave_ids` (and, on the authenticated link, only if
//! the envelope's sender is that same id); never from a master, never its own.
//!
//! Table 1 of the paper defines the eight headers CG, SG, CF, SF, CS, SS, R and S. `M` extends
//! it: the master's own state broadcast at 2 Hz ("the master continuously broadcasts its state
//! information, consisting of the current location, orientation, and operating condition",
//! Sec. 2.2), which also carries the master speed V_m that Eq. 13 reads "coded in a status
//! string from the master".

use std::fmt::Write as _;

use crate::link::MAX_DATAGRAM_LEN;
use crate::link::node_id::NodeId;
use crate::link::slave_state::{GateWord, VehicleMode};
use crate::link::{Datagram, LinkError};

/// Points of a slave's way ahead in `V` (issue 24).
pub const WAY_AHEAD_POINTS: usize = 4;

/// What a slave will do next, in its state `V` (issue 24): [`WAY_AHEAD_POINTS`] points of the
/// path it is driving, in order, each `[east, north]` of the position the `V` states, m, in
/// [-99.9, 99.9] (0.1 m on the wire). The others yield to it only where this way and theirs
/// meet (`control::intent`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WayAhead(pub [[f64; 2]; WAY_AHEAD_POINTS]);

/// One master-link message (Table 1 of the paper, plus `M`). Angles in degrees and positions in
/// WGS 84 degrees, as on the wire; the controllers convert to SI at their edge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LinkMessage {
    /// `CG` GOTO command, master to slave: drive to this pose.
    GotoCommand {
        /// Master clock, s.
        t: f64,
        /// Target latitude, deg.
        lat_deg: f64,
        /// Target longitude, deg.
        lon_deg: f64,
        /// Target heading, deg clockwise from north, [0, 360).
        heading_deg: f64,
    },
    /// `SG` GOTO status, slave to master.
    GotoStatus {
        /// Master clock, s.
        t: f64,
        /// Latitude, deg.
        lat_deg: f64,
        /// Longitude, deg.
        lon_deg: f64,
        /// Heading, deg clockwise from north, [0, 360).
        heading_deg: f64,
    },
    /// `CF` FOLLOW command, master to slave: follow at distance d and angle gamma (Fig. 1).
    FollowCommand {
        /// Master clock, s.
        t: f64,
        /// Relative distance d, m, (0, 100].
        distance_m: f64,
        /// Relative angle gamma, deg, [-180, 180].
        offset_angle_deg: f64,
    },
    /// `SF` FOLLOW status, slave to master.
    FollowStatus {
        /// Master clock, s.
        t: f64,
        /// Relative distance, m, (0, 100].
        distance_m: f64,
        /// Relative angle, deg, [-180, 180].
        offset_angle_deg: f64,
    },
    /// `CS` STOP command, master to slave.
    StopCommand {
        /// Master clock, s.
        t: f64,
    },
    /// `SS` STOP status, slave to master.
    StopStatus {
        /// Master clock, s.
        t: f64,
    },
    /// `R` situation request, master to slave.
    SituationRequest {
        /// Master clock, s.
        t: f64,
    },
    /// `S` situation, slave to master: the slave's pose.
    Situation {
        /// Master clock, s.
        t: f64,
        /// Latitude, deg.
        lat_deg: f64,
        /// Longitude, deg.
        lon_deg: f64,
        /// Heading, deg clockwise from north, [0, 360).
        heading_deg: f64,
    },
    /// `M` master state broadcast, 2 Hz (extends Table 1; Sec. 2.2 and Eq. 13's V_m).
    MasterState {
        /// Master clock, s.
        t: f64,
        /// Latitude, deg.
        lat_deg: f64,
        /// Longitude, deg.
        lon_deg: f64,
        /// Heading, deg clockwise from north, [0, 360).
        heading_deg: f64,
        /// Master speed V_m, m/s, [-10, 10] (negative = reversing).
        speed_mps: f64,
    },
    /// `V` a slave's state broadcast, 2 Hz, to the master and every other slave (the fleet).
    SlaveState {
        /// The slave's id (its `link.slave_id`).
        id: NodeId,
        /// The slave's clock (shared time base), s.
        t: f64,
        /// Latitude, deg.
        lat_deg: f64,
        /// Longitude, deg.
        lon_deg: f64,
        /// Heading, deg clockwise from north, [0, 360).
        heading_deg: f64,
        /// Speed, m/s, [-10, 10].
        speed_mps: f64,
        /// Its operation.
        mode: VehicleMode,
        /// Its safety gate.
        gate: GateWord,
        /// The path it will drive next (GOTO), if it has one to tell.
        way: Option<WayAhead>,
    },
}

/// Range, bound kind and wire precision of one field.
#[derive(Debug, Clone, Copy)]
struct FieldSpec {
    name: &'static str,
    min: f64,
    max: f64,
    min_exclusive: bool,
    max_exclusive: bool,
    decimals: usize,
}

const TIME: FieldSpec = FieldSpec {
    name: "time",
    min: 0.0,
    max: 1e10,
    min_exclusive: false,
    max_exclusive: false,
    decimals: 3,
};
const LATITUDE: FieldSpec = FieldSpec {
    name: "latitude",
    min: -90.0,
    max: 90.0,
    min_exclusive: false,
    max_exclusive: false,
    decimals: 7,
};
const LONGITUDE: FieldSpec = FieldSpec {
    name: "longitude",
    min: -180.0,
    max: 180.0,
    min_exclusive: false,
    max_exclusive: false,
    decimals: 7,
};
const HEADING: FieldSpec = FieldSpec {
    name: "heading",
    min: 0.0,
    max: 360.0,
    min_exclusive: false,
    max_exclusive: true,
    decimals: 2,
};
const DISTANCE: FieldSpec = FieldSpec {
    name: "distance",
    min: 0.0,
    max: 100.0,
    min_exclusive: true,
    max_exclusive: false,
    decimals: 3,
};
const OFFSET_ANGLE: FieldSpec = FieldSpec {
    name: "offset angle",
    min: -180.0,
    max: 180.0,
    min_exclusive: false,
    max_exclusive: false,
    decimals: 2,
};
const SPEED: FieldSpec = FieldSpec {
    name: "speed",
    min: -10.0,
    max: 10.0,
    min_exclusive: false,
    max_exclusive: false,
    decimals: 3,
};

/// Round to the field's wire precision exactly as `format` then `parse` would.
fn quantize(spec: FieldSpec, v: f64) -> f64 {
    let mut text = Datagram::new();
    let _ = write!(text, "{:.*}", spec.decimals, v);
    // `{:.N}` of a finite f64 is always a valid f64 literal; a non-finite value stays as is.
    // Text longer than a datagram is a magnitude above 1e247: an integer, which the
    // round trip would return unchanged.
    let q = if text.fits() {
        text.parse::<f64>().unwrap_or(v)
    } else {
        v
    } + 0.0; // + 0.0 turns -0.0 into +0.0
    if spec.max_exclusive && spec.name == HEADING.name && q >= HEADING.max {
        0.0 // 359.996 deg rounds to 360.00 = 0.00
    } else {
        q
    }
}

fn write_field(out: &mut Datagram, spec: FieldSpec, v: f64) -> Result<(), LinkError> {
    if !v.is_finite() {
        return Err(LinkError::NotFinite { field: spec.name });
    }
    let _ = write!(out, ",{:.*}", spec.decimals, quantize(spec, v));
    Ok(())
}

/// Most numeric fields of a message (`M` and `V`: time, latitude, longitude, heading, speed).
const MAX_NUMBERS: usize = 5;
/// Most fields after the header (`V`: id, five numbers, mode, gate, the way ahead).
const MAX_FIELDS: usize = MAX_NUMBERS + 3 + 2 * WAY_AHEAD_POINTS;

/// A way-ahead offset (issue 24), m.
const WAY_OFFSET: FieldSpec = FieldSpec {
    name: "way-ahead offset",
    min: -99.9,
    max: 99.9,
    min_exclusive: false,
    max_exclusive: false,
    decimals: 1,
};

/// Up to `N` values in order, without a heap allocation: a message's fields with their specs,
/// its parsed or rounded numbers, its comma-separated texts.
#[derive(Clone, Copy)]
struct Fixed<T: Copy, const N: usize> {
    len: usize,
    items: [T; N],
}

impl<T: Copy, const N: usize> Fixed<T, N> {
    /// Empty; `fill` only initialises the unused slots.
    fn new(fill: T) -> Self {
        Self {
            len: 0,
            items: [fill; N],
        }
    }

    /// Append `x`; beyond `N` items it is dropped (callers count what they push).
    fn push(&mut self, x: T) {
        if let Some(slot) = self.items.get_mut(self.len) {
            *slot = x;
            self.len += 1;
        }
    }

    fn as_slice(&self) -> &[T] {
        &self.items[..self.len]
    }
}

/// A message's numeric fields with their specs, in wire order.
type Numbers = Fixed<(FieldSpec, f64), MAX_NUMBERS>;

impl Numbers {
    fn of(items: &[(FieldSpec, f64)]) -> Self {
        let mut n = Self::new((TIME, 0.0));
        for &x in items {
            n.push(x);
        }
        n
    }
}

fn check_range(spec: FieldSpec, value: f64) -> Result<f64, LinkError> {
    let below = if spec.min_exclusive {
        value <= spec.min
    } else {
        value < spec.min
    };
    let above = if spec.max_exclusive {
        value >= spec.max
    } else {
        value > spec.max
    };
    if below || above {
        return Err(LinkError::OutOfRange {
            field: spec.name,
            value,
            min: spec.min,
            max: spec.max,
        });
    }
    Ok(value)
}

fn all_digits(b: &[u8]) -> bool {
    !b.is_empty() && b.iter().all(u8::is_ascii_digit)
}

/// `decimal = [ "-" ] , digit , { digit } , [ "." , digit , { digit } ]`, then range-checked.
fn parse_field(spec: FieldSpec, text: &str) -> Result<f64, LinkError> {
    let bytes = text.as_bytes();
    let unsigned = bytes.strip_prefix(b"-").unwrap_or(bytes);
    let well_formed = match unsigned.iter().position(|&b| b == b'.') {
        Some(dot) => all_digits(&unsigned[..dot]) && all_digits(&unsigned[dot + 1..]),
        None => all_digits(unsigned),
    };
    let bad = || LinkError::BadNumber {
        field: spec.name,
        text: text.to_owned(),
    };
    if !well_formed {
        return Err(bad());
    }
    let value = text.parse::<f64>().map_err(|_| bad())?;
    if !value.is_finite() {
        return Err(LinkError::NotFinite { field: spec.name });
    }
    check_range(spec, value)
}

/// The numbers of `specs` from `texts` (the caller has checked that the counts match).
fn parse_numbers(
    specs: &[FieldSpec],
    texts: &[&str],
) -> Result<Fixed<f64, MAX_NUMBERS>, LinkError> {
    let mut values = Fixed::new(0.0);
    for (&spec, text) in specs.iter().zip(texts) {
        values.push(parse_field(spec, text)?);
    }
    Ok(values)
}

/// Check that every byte is printable ASCII without space (0x21..=0x7E).
pub(crate) fn check_chars(text: &str, allow_space: bool) -> Result<(), LinkError> {
    for (index, ch) in text.char_indices() {
        let ok = ch.is_ascii_graphic() || (allow_space && ch == ' ');
        if !ok {
            return Err(LinkError::BadChar { index, ch });
        }
    }
    Ok(())
}

/// Length, UTF-8 and emptiness checks shared by message and envelope.
pub(crate) fn datagram_text(bytes: &[u8]) -> Result<&str, LinkError> {
    if bytes.is_empty() {
        return Err(LinkError::Empty);
    }
    if bytes.len() > MAX_DATAGRAM_LEN {
        return Err(LinkError::TooLong(bytes.len()));
    }
    std::str::from_utf8(bytes).map_err(|e| LinkError::NotUtf8 {
        valid_up_to: e.valid_up_to(),
    })
}

impl LinkMessage {
    /// The header (first field) of this message.
    pub fn header(&self) -> &'static str {
        match self {
            Self::GotoCommand { .. } => "CG",
            Self::GotoStatus { .. } => "SG",
            Self::FollowCommand { .. } => "CF",
            Self::FollowStatus { .. } => "SF",
            Self::StopCommand { .. } => "CS",
            Self::StopStatus { .. } => "SS",
            Self::SituationRequest { .. } => "R",
            Self::Situation { .. } => "S",
            Self::MasterState { .. } => "M",
            Self::SlaveState { .. } => "V",
        }
    }

    /// Whether this is a command to a slave (`CG`, `CF`, `CS`, `R`): the messages that may
    /// carry a recipient.
    pub fn is_command(&self) -> bool {
        matches!(
            self,
            Self::GotoCommand { .. }
                | Self::FollowCommand { .. }
                | Self::StopCommand { .. }
                | Self::SituationRequest { .. }
        )
    }

    /// The master-clock time stamp, s.
    pub fn t(&self) -> f64 {
        match *self {
            Self::GotoCommand { t, .. }
            | Self::GotoStatus { t, .. }
            | Self::FollowCommand { t, .. }
            | Self::FollowStatus { t, .. }
            | Self::StopCommand { t }
            | Self::StopStatus { t }
            | Self::SituationRequest { t }
            | Self::Situation { t, .. }
            | Self::MasterState { t, .. }
            | Self::SlaveState { t, .. } => t,
        }
    }

    /// The message's field values with their specs, in wire order (header excluded).
    fn fields(&self) -> Numbers {
        match *self {
            Self::GotoCommand {
                t,
                lat_deg,
                lon_deg,
                heading_deg,
            }
            | Self::GotoStatus {
                t,
                lat_deg,
                lon_deg,
                heading_deg,
            }
            | Self::Situation {
                t,
                lat_deg,
                lon_deg,
                heading_deg,
            } => Numbers::of(&[
                (TIME, t),
                (LATITUDE, lat_deg),
                (LONGITUDE, lon_deg),
                (HEADING, heading_deg),
            ]),
            Self::FollowCommand {
                t,
                distance_m,
                offset_angle_deg,
            }
            | Self::FollowStatus {
                t,
                distance_m,
                offset_angle_deg,
            } => Numbers::of(&[
                (TIME, t),
                (DISTANCE, distance_m),
                (OFFSET_ANGLE, offset_angle_deg),
            ]),
            Self::StopCommand { t } | Self::StopStatus { t } | Self::SituationRequest { t } => {
                Numbers::of(&[(TIME, t)])
            }
            Self::MasterState {
                t,
                lat_deg,
                lon_deg,
                heading_deg,
                speed_mps,
            }
            | Self::SlaveState {
                t,
                lat_deg,
                lon_deg,
                heading_deg,
                speed_mps,
                ..
            } => Numbers::of(&[
                (TIME, t),
                (LATITUDE, lat_deg),
                (LONGITUDE, lon_deg),
                (HEADING, heading_deg),
                (SPEED, speed_mps),
            ]),
        }
    }

    /// Rebuild a message of header `header` from values in wire order.
    fn from_values(header: &'static str, v: &[f64]) -> Option<Self> {
        Some(match (header, v) {
            ("CG", &[t, lat_deg, lon_deg, heading_deg]) => Self::GotoCommand {
                t,
                lat_deg,
                lon_deg,
                heading_deg,
            },
            ("SG", &[t, lat_deg, lon_deg, heading_deg]) => Self::GotoStatus {
                t,
                lat_deg,
                lon_deg,
                heading_deg,
            },
            ("S", &[t, lat_deg, lon_deg, heading_deg]) => Self::Situation {
                t,
                lat_deg,
                lon_deg,
                heading_deg,
            },
            ("CF", &[t, distance_m, offset_angle_deg]) => Self::FollowCommand {
                t,
                distance_m,
                offset_angle_deg,
            },
            ("SF", &[t, distance_m, offset_angle_deg]) => Self::FollowStatus {
                t,
                distance_m,
                offset_angle_deg,
            },
            ("CS", &[t]) => Self::StopCommand { t },
            ("SS", &[t]) => Self::StopStatus { t },
            ("R", &[t]) => Self::SituationRequest { t },
            ("M", &[t, lat_deg, lon_deg, heading_deg, speed_mps]) => Self::MasterState {
                t,
                lat_deg,
                lon_deg,
                heading_deg,
                speed_mps,
            },
            _ => return None,
        })
    }

    /// The field specs of a header, in wire order; `None` for an unknown header.
    fn specs_of(header: &str) -> Option<(&'static str, &'static [FieldSpec])> {
        const POSE: &[FieldSpec] = &[TIME, LATITUDE, LONGITUDE, HEADING];
        const FOLLOW: &[FieldSpec] = &[TIME, DISTANCE, OFFSET_ANGLE];
        const TIME_ONLY: &[FieldSpec] = &[TIME];
        const STATE: &[FieldSpec] = &[TIME, LATITUDE, LONGITUDE, HEADING, SPEED];
        Some(match header {
            "CG" => ("CG", POSE),
            "SG" => ("SG", POSE),
            "S" => ("S", POSE),
            "CF" => ("CF", FOLLOW),
            "SF" => ("SF", FOLLOW),
            "CS" => ("CS", TIME_ONLY),
            "SS" => ("SS", TIME_ONLY),
            "R" => ("R", TIME_ONLY),
            "M" => ("M", STATE),
            "V" => ("V", STATE),
            _ => return None,
        })
    }

    /// The message with every field rounded to its wire precision (heading 360.00 becomes
    /// 0.00): what `parse(format(m))` returns for a valid `m`.
    pub fn rounded(&self) -> Self {
        let mut rounded = Fixed::<f64, MAX_NUMBERS>::new(0.0);
        for &(s, v) in self.fields().as_slice() {
            rounded.push(quantize(s, v));
        }
        let values = rounded.as_slice();
        if let (
            Self::SlaveState {
                id,
                mode,
                gate,
                way,
                ..
            },
            &[t, lat_deg, lon_deg, heading_deg, speed_mps],
        ) = (*self, values)
        {
            return Self::SlaveState {
                id,
                t,
                lat_deg,
                lon_deg,
                heading_deg,
                speed_mps,
                mode,
                gate,
                way: way.map(|WayAhead(points)| {
                    WayAhead(points.map(|p| p.map(|o| quantize(WAY_OFFSET, o))))
                }),
            };
        }
        Self::from_values(self.header(), values).unwrap_or(*self)
    }

    /// Write the message text (see the grammar above) with each field's fixed precision.
    ///
    /// Fails when a field is not finite or lies outside its range after rounding (for
    /// example a distance of 0.0004 m, which would be written as the invalid `0.000`), so the
    /// output always parses back.
    pub fn format(&self) -> Result<Datagram, LinkError> {
        let mut out = Datagram::new();
        out.push_str(self.header());
        if let Self::SlaveState { id, .. } = self {
            out.push_str(",");
            out.push_str(id.as_str());
        }
        for &(spec, v) in self.fields().as_slice() {
            write_field(&mut out, spec, v)?;
        }
        if let Self::SlaveState {
            mode, gate, way, ..
        } = self
        {
            out.push_str(",");
            out.push_str(mode.token());
            out.push_str(",");
            out.push_str(gate.token());
            for &o in way.iter().flat_map(|w| w.0.iter().flatten()) {
                write_field(&mut out, WAY_OFFSET, o)?;
            }
        }
        let out = out.checked()?;
        Self::parse_str(&out)?;
        Ok(out)
    }

    /// Parse one datagram holding a plain message (total: every input gives a message or a
    /// typed error).
    pub fn parse(bytes: &[u8]) -> Result<Self, LinkError> {
        Self::parse_str(datagram_text(bytes)?)
    }

    /// Parse message text (the grammar above; at most [`MAX_DATAGRAM_LEN`] bytes).
    pub fn parse_str(text: &str) -> Result<Self, LinkError> {
        if text.is_empty() {
            return Err(LinkError::Empty);
        }
        if text.len() > MAX_DATAGRAM_LEN {
            return Err(LinkError::TooLong(text.len()));
        }
        check_chars(text, false)?;
        let mut parts = text.split(',');
        let header_text = parts.next().unwrap_or_default();
        let (header, specs) = Self::specs_of(header_text)
            .ok_or_else(|| LinkError::UnknownHeader(header_text.to_owned()))?;
        let mut kept = Fixed::<&str, MAX_FIELDS>::new("");
        let mut count = 0;
        for part in parts {
            kept.push(part);
            count += 1;
        }
        let fields = kept.as_slice();
        if header == "V" {
            return Self::parse_slave_state(specs, fields, count);
        }
        if count != specs.len() {
            return Err(LinkError::WrongFieldCount {
                header,
                expected: specs.len(),
                got: count,
            });
        }
        let values = parse_numbers(specs, fields)?;
        Self::from_values(header, values.as_slice()).ok_or(LinkError::WrongFieldCount {
            header,
            expected: specs.len(),
            got: values.len,
        })
    }

    /// `V`'s fields after the header: the id, the numbers of `specs`, the mode, the gate.
    fn parse_slave_state(
        specs: &[FieldSpec],
        fields: &[&str],
        count: usize,
    ) -> Result<Self, LinkError> {
        let expected = specs.len() + 3;
        let with_way = expected + 2 * WAY_AHEAD_POINTS;
        let (Some((id_text, rest)), true) =
            (fields.split_first(), count == expected || count == with_way)
        else {
            return Err(LinkError::WrongFieldCount {
                header: "V",
                expected,
                got: count,
            });
        };
        let id = NodeId::new(id_text).map_err(|_| LinkError::BadWord {
            field: "slave id",
            text: id_text.chars().take(32).collect(),
        })?;
        let (numbers, words) = rest.split_at(specs.len());
        let (words, way_texts) = words.split_at(2.min(words.len()));
        let values = parse_numbers(specs, numbers)?;
        let way = if way_texts.is_empty() {
            None
        } else {
            let mut points = [[0.0; 2]; WAY_AHEAD_POINTS];
            for (i, text) in way_texts.iter().enumerate() {
                if let Some(slot) = points.get_mut(i / 2).and_then(|p| p.get_mut(i % 2)) {
                    *slot = parse_field(WAY_OFFSET, text)?;
                }
            }
            Some(WayAhead(points))
        };
        let (&[t, lat_deg, lon_deg, heading_deg, speed_mps], &[mode, gate]) =
            (values.as_slice(), words)
        else {
            return Err(LinkError::WrongFieldCount {
                header: "V",
                expected,
                got: count,
            });
        };
        Ok(Self::SlaveState {
            id,
            t,
            lat_deg,
            lon_deg,
            heading_deg,
            speed_mps,
            mode: VehicleMode::from_token(mode)?,
            gate: GateWord::from_token(gate)?,
            way,
        })
    }
}

/// What a datagram carries: a message and, for a command in a fleet, its recipient
/// (`[ "@" , node-id , "," ] , message`, see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Addressed {
    /// The slave the command is for; `None`: the pair's unaddressed message.
    pub to: Option<NodeId>,
    /// The message.
    pub message: LinkMessage,
}

impl Addressed {
    /// An unaddressed message (the pair's datagram).
    pub fn plain(message: LinkMessage) -> Self {
        Self { to: None, message }
    }

    /// Parse one datagram holding a plain (possibly addressed) message.
    pub fn parse(bytes: &[u8]) -> Result<Self, LinkError> {
        Self::parse_str(datagram_text(bytes)?)
    }

    /// Parse `[ "@" , node-id , "," ] , message` (at most [`MAX_DATAGRAM_LEN`] bytes).
    pub fn parse_str(text: &str) -> Result<Self, LinkError> {
        if text.len() > MAX_DATAGRAM_LEN {
            return Err(LinkError::TooLong(text.len()));
        }
        let Some(rest) = text.strip_prefix('@') else {
            return LinkMessage::parse_str(text).map(Self::plain);
        };
        check_chars(rest, false)?;
        let Some((id_text, message_text)) = rest.split_once(',') else {
            return Err(LinkError::BadWord {
                field: "recipient",
                text: rest.chars().take(32).collect(),
            });
        };
        let to = NodeId::new(id_text).map_err(|_| LinkError::BadWord {
            field: "recipient",
            text: id_text.chars().take(32).collect(),
        })?;
        let message = LinkMessage::parse_str(message_text)?;
        if !message.is_command() {
            return Err(LinkError::NotAddressable(message.header()));
        }
        Ok(Self {
            to: Some(to),
            message,
        })
    }

    /// The datagram text: the recipient (if any) in front of the message.
    pub fn format(&self) -> Result<Datagram, LinkError> {
        let mut text = Datagram::new();
        if let Some(to) = self.to {
            if !self.message.is_command() {
                return Err(LinkError::NotAddressable(self.message.header()));
            }
            text.push_str("@");
            text.push_str(to.as_str());
            text.push_str(",");
        }
        text.push_str(&self.message.format()?);
        text.checked()
    }
}

#[cfg(test)]
#[allow(clippy::panic)] // tests fail by panicking
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;

    fn ok(text: &str) -> LinkMessage {
        match LinkMessage::parse(text.as_bytes()) {
            Ok(m) => m,
            Err(e) => panic!("{text:?} rejected: {e}"),
        }
    }

    fn err(text: &str) -> LinkError {
        match LinkMessage::parse(text.as_bytes()) {
            Ok(m) => panic!("{text:?} accepted as {m:?}"),
            Err(e) => e,
        }
    }

    #[test]
    fn parses_every_header_of_table_1_and_m() {
        assert_eq!(
            ok("CG,12.500,43.0712345,141.3456789,90.00"),
            LinkMessage::GotoCommand {
                t: 12.5,
                lat_deg: 43.0712345,
                lon_deg: 141.3456789,
                heading_deg: 90.0
            }
        );
        assert_eq!(ok("SG,1,-43.5,-141,0").header(), "SG");
        assert_eq!(
            ok("CF,3.000,10.000,-90.00"),
            LinkMessage::FollowCommand {
                t: 3.0,
                distance_m: 10.0,
                offset_angle_deg: -90.0
            }
        );
        assert_eq!(ok("SF,3,0.001,180").header(), "SF");
        assert_eq!(ok("CS,0"), LinkMessage::StopCommand { t: 0.0 });
        assert_eq!(ok("SS,7.25"), LinkMessage::StopStatus { t: 7.25 });
        assert_eq!(ok("R,1.5"), LinkMessage::SituationRequest { t: 1.5 });
        assert_eq!(ok("S,2,90,180,359.99").header(), "S");
        assert_eq!(
            ok("M,0.500,43.0000000,141.0000000,45.00,-1.250"),
            LinkMessage::MasterState {
                t: 0.5,
                lat_deg: 43.0,
                lon_deg: 141.0,
                heading_deg: 45.0,
                speed_mps: -1.25
            }
        );
    }

    #[test]
    fn formats_with_fixed_precision() -> Result<(), LinkError> {
        let m = LinkMessage::GotoCommand {
            t: 12.5,
            lat_deg: 43.07123454,
            lon_deg: 141.3456789,
            heading_deg: 90.0,
        };
        assert_eq!(m.format()?, "CG,12.500,43.0712345,141.3456789,90.00");
        let m = LinkMessage::MasterState {
            t: 1.0,
            lat_deg: -0.00000001,
            lon_deg: 0.0,
            heading_deg: 359.996,
            speed_mps: 2.0,
        };
        assert_eq!(m.format()?, "M,1.000,0.0000000,0.0000000,0.00,2.000");
        assert_eq!(
            LinkMessage::FollowStatus {
                t: 0.0,
                distance_m: 5.0,
                offset_angle_deg: 30.0
            }
            .format()?,
            "SF,0.000,5.000,30.00"
        );
        Ok(())
    }

    #[test]
    fn format_rejects_values_that_would_not_parse_back() {
        let tiny = LinkMessage::FollowCommand {
            t: 0.0,
            distance_m: 0.0004,
            offset_angle_deg: 0.0,
        };
        assert!(matches!(
            tiny.format(),
            Err(LinkError::OutOfRange {
                field: "distance",
                ..
            })
        ));
        let nan = LinkMessage::StopCommand { t: f64::NAN };
        assert_eq!(nan.format(), Err(LinkError::NotFinite { field: "time" }));
        let far = LinkMessage::Situation {
            t: 0.0,
            lat_deg: 91.0,
            lon_deg: 0.0,
            heading_deg: 0.0,
        };
        assert!(matches!(far.format(), Err(LinkError::OutOfRange { .. })));
    }

    #[test]
    fn rejects_malformed_numbers() {
        for text in [
            "CS,nan", "CS,inf", "CS,NaN", "CS,+1", "CS,0x10", "CS,", "CS,.5", "CS,5.", "CS,1e3",
            "CS,1.2.3", "CS,--1", "CS,-", "CS,1_0",
        ] {
            assert!(
                matches!(err(text), LinkError::BadNumber { field: "time", .. }),
                "{text}"
            );
        }
        // The longest decimal that fits a datagram is finite (~1e252) and out of range.
        let huge = format!("CS,1{}", "0".repeat(MAX_DATAGRAM_LEN - 4));
        assert!(matches!(
            err(&huge),
            LinkError::OutOfRange { field: "time", .. }
        ));
    }

    #[test]
    fn rejects_out_of_range_with_the_value() {
        assert_eq!(
            err("CS,-1"),
            LinkError::OutOfRange {
                field: "time",
                value: -1.0,
                min: 0.0,
                max: 1e10
            }
        );
        assert!(matches!(
            err("CG,1,90.0000001,0,0"),
            LinkError::OutOfRange {
                field: "latitude",
                ..
            }
        ));
        assert!(matches!(
            err("CG,1,0,-180.5,0"),
            LinkError::OutOfRange {
                field: "longitude",
                ..
            }
        ));
        assert!(matches!(
            err("CG,1,0,0,360"),
            LinkError::OutOfRange {
                field: "heading",
                ..
            }
        ));
        assert!(matches!(
            err("CF,1,0,0"),
            LinkError::OutOfRange {
                field: "distance",
                ..
            }
        ));
        assert!(matches!(
            err("CF,1,100.001,0"),
            LinkError::OutOfRange {
                field: "distance",
                ..
            }
        ));
        assert!(matches!(
            err("SF,1,1,-180.01"),
            LinkError::OutOfRange {
                field: "offset angle",
                ..
            }
        ));
        assert!(matches!(
            err("M,1,0,0,0,10.5"),
            LinkError::OutOfRange { field: "speed", .. }
        ));
    }

    #[test]
    fn rejects_structure_errors() {
        assert_eq!(err(""), LinkError::Empty);
        assert_eq!(err("XX,1"), LinkError::UnknownHeader("XX".into()));
        assert_eq!(err("cg,1,0,0,0"), LinkError::UnknownHeader("cg".into()));
        assert_eq!(
            err("CG,1,0,0"),
            LinkError::WrongFieldCount {
                header: "CG",
                expected: 4,
                got: 3
            }
        );
        assert_eq!(
            err("CS,1,"),
            LinkError::WrongFieldCount {
                header: "CS",
                expected: 1,
                got: 2
            }
        );
        assert_eq!(
            err("R"),
            LinkError::WrongFieldCount {
                header: "R",
                expected: 1,
                got: 0
            }
        );
        assert_eq!(err("CS, 1"), LinkError::BadChar { index: 3, ch: ' ' });
        assert_eq!(err("CS,1\n"), LinkError::BadChar { index: 4, ch: '\n' });
        assert_eq!(err("CS,1é"), LinkError::BadChar { index: 4, ch: 'é' });
        assert_eq!(
            LinkMessage::parse(b"CS,\xff"),
            Err(LinkError::NotUtf8 { valid_up_to: 3 })
        );
        let long = format!("CS,{}", "1".repeat(MAX_DATAGRAM_LEN));
        assert_eq!(err(&long), LinkError::TooLong(MAX_DATAGRAM_LEN + 3));
    }

    pub(crate) fn arb_message() -> impl Strategy<Value = LinkMessage> {
        let t = 0.0..1e6f64;
        let lat = -90.0..=90.0f64;
        let lon = -180.0..=180.0f64;
        let hdg = 0.0..360.0f64;
        let dist = 0.001..=100.0f64;
        let ang = -180.0..=180.0f64;
        let v = -10.0..=10.0f64;
        prop_oneof![
            (t.clone(), lat.clone(), lon.clone(), hdg.clone()).prop_map(|(t, a, o, h)| {
                LinkMessage::GotoCommand {
                    t,
                    lat_deg: a,
                    lon_deg: o,
                    heading_deg: h,
                }
            }),
            (t.clone(), lat.clone(), lon.clone(), hdg.clone()).prop_map(|(t, a, o, h)| {
                LinkMessage::GotoStatus {
                    t,
                    lat_deg: a,
                    lon_deg: o,
                    heading_deg: h,
                }
            }),
            (t.clone(), dist.clone(), ang.clone()).prop_map(|(t, d, g)| {
                LinkMessage::FollowCommand {
                    t,
                    distance_m: d,
                    offset_angle_deg: g,
                }
            }),
            (t.clone(), dist, ang).prop_map(|(t, d, g)| LinkMessage::FollowStatus {
                t,
                distance_m: d,
                offset_angle_deg: g,
            }),
            t.clone().prop_map(|t| LinkMessage::StopCommand { t }),
            t.clone().prop_map(|t| LinkMessage::StopStatus { t }),
            t.clone().prop_map(|t| LinkMessage::SituationRequest { t }),
            (t.clone(), lat.clone(), lon.clone(), hdg.clone()).prop_map(|(t, a, o, h)| {
                LinkMessage::Situation {
                    t,
                    lat_deg: a,
                    lon_deg: o,
                    heading_deg: h,
                }
            }),
            (t.clone(), lat.clone(), lon.clone(), hdg.clone(), v.clone()).prop_map(
                |(t, a, o, h, v)| LinkMessage::MasterState {
                    t,
                    lat_deg: a,
                    lon_deg: o,
                    heading_deg: h,
                    speed_mps: v,
                }
            ),
            (
                "[A-Za-z0-9_-]{1,16}",
                t,
                lat,
                lon,
                hdg,
                v,
                0..3usize,
                0..3usize,
                proptest::option::of(proptest::array::uniform4(proptest::array::uniform2(
                    -99.9..=99.9f64
                )))
            )
                .prop_map(|(id, t, a, o, h, v, m, g, w)| LinkMessage::SlaveState {
                    id: NodeId::new(&id).unwrap_or_else(|e| panic!("{e}")),
                    t,
                    lat_deg: a,
                    lon_deg: o,
                    heading_deg: h,
                    speed_mps: v,
                    mode: VehicleMode::ALL[m],
                    gate: GateWord::ALL[g],
                    way: w.map(WayAhead),
                }),
        ]
    }

    fn id(text: &str) -> NodeId {
        NodeId::new(text).unwrap_or_else(|e| panic!("{text:?}: {e}"))
    }

    #[test]
    fn parses_and_formats_the_slave_state() -> Result<(), LinkError> {
        let text = "V,slave2,12.500,43.0712345,141.3456789,90.00,1.000,follow,engaged";
        let m = ok(text);
        assert_eq!(
            m,
            LinkMessage::SlaveState {
                id: id("slave2"),
                t: 12.5,
                lat_deg: 43.0712345,
                lon_deg: 141.3456789,
                heading_deg: 90.0,
                speed_mps: 1.0,
                mode: VehicleMode::Follow,
                gate: GateWord::Engaged,
                way: None,
            }
        );
        assert_eq!(m.format()?, text);
        assert_eq!(m.t(), 12.5);
        assert!(!m.is_command());
        Ok(())
    }

    /// Issue 24: the way ahead, four points east and north of the stated position.
    #[test]
    fn the_slave_state_carries_the_way_ahead() -> Result<(), LinkError> {
        let text = "V,slave2,12.500,43.0712345,141.3456789,90.00,1.000,goto,engaged,\
                    8.0,0.0,16.0,0.1,24.0,-0.5,-99.9,99.9";
        let m = ok(text);
        let LinkMessage::SlaveState { way, .. } = m else {
            panic!("{m:?}");
        };
        assert_eq!(
            way,
            Some(WayAhead([
                [8.0, 0.0],
                [16.0, 0.1],
                [24.0, -0.5],
                [-99.9, 99.9]
            ]))
        );
        assert_eq!(m.format()?, text);
        // Out of range, too few or too many points, a bad number: refused, typed.
        let base = "V,slave2,12.500,43.0712345,141.3456789,90.00,1.000,goto,engaged";
        for (tail, want) in [
            (",8.0,0.0,16.0,0.1,24.0,-0.5,-100.0,0.0", "OutOfRange"),
            (",8.0,0.0,16.0,0.1,24.0,-0.5,100.0,0.0", "OutOfRange"),
            (",8.0,0.0,16.0,0.1,24.0,-0.5,1.0", "WrongFieldCount"),
            (",8.0", "WrongFieldCount"),
            (
                ",8.0,0.0,16.0,0.1,24.0,-0.5,1.0,1.0,1.0,1.0",
                "WrongFieldCount",
            ),
            (",8.0,0.0,16.0,0.1,24.0,-0.5,nan,1.0", "BadNumber"),
            (",8.0,0.0,16.0,0.1,24.0,-0.5,1.0,", "BadNumber"),
        ] {
            let e = LinkMessage::parse(format!("{base}{tail}").as_bytes())
                .err()
                .unwrap_or_else(|| panic!("{tail} was accepted"));
            assert!(format!("{e:?}").starts_with(want), "{tail}: {e:?}");
        }
        // A way that does not fit the wire is refused when formatted, never sent cut.
        let mut far = m;
        if let LinkMessage::SlaveState { way, .. } = &mut far {
            *way = Some(WayAhead([[120.0, 0.0]; WAY_AHEAD_POINTS]));
        }
        assert!(far.format().is_err());
        Ok(())
    }

    #[test]
    fn rejects_malformed_slave_states() {
        let good = "V,slave2,12.500,43.0712345,141.3456789,90.00,1.000,follow,engaged";
        assert!(LinkMessage::parse(good.as_bytes()).is_ok());
        for (bad, want) in [
            ("V,slave2,12.5,43,141,90,1,follow", "fields"),
            ("V,slave2,12.5,43,141,90,1,follow,engaged,x", "fields"),
            ("V,12.5,43,141,90,1,follow,engaged", "fields"),
            ("V,,12.5,43,141,90,1,follow,engaged", "slave id"),
            (
                "V,seventeen_chars_1,12.5,43,141,90,1,follow,engaged",
                "slave id",
            ),
            ("V,slave2,12.5,43,141,90,1,Follow,engaged", "mode"),
            ("V,slave2,12.5,43,141,90,1,follow,on", "gate"),
            ("V,slave2,12.5,43,141,90,1,engaged,follow", "mode"),
            ("V,slave2,12.5,91,141,90,1,follow,engaged", "latitude"),
            ("V,slave2,12.5,43,141,360,1,follow,engaged", "heading"),
            ("V,slave2,12.5,43,141,90,10.5,follow,engaged", "speed"),
            ("V,slave2,nan,43,141,90,1,follow,engaged", "time"),
            ("V,slave2,12.5,43,141,90,1,follow,engaged,", "fields"),
        ] {
            let e = err(bad);
            let text = e.to_string();
            let matched = match want {
                "fields" => matches!(e, LinkError::WrongFieldCount { header: "V", .. }),
                w => text.contains(w),
            };
            assert!(matched, "{bad:?}: {e}");
        }
    }

    #[test]
    fn a_recipient_goes_in_front_of_commands_only() -> Result<(), LinkError> {
        let a = Addressed::parse(b"@slave2,CF,3.000,5.000,90.00")?;
        assert_eq!(a.to, Some(id("slave2")));
        assert_eq!(
            a.message,
            LinkMessage::FollowCommand {
                t: 3.0,
                distance_m: 5.0,
                offset_angle_deg: 90.0
            }
        );
        assert_eq!(a.format()?, "@slave2,CF,3.000,5.000,90.00");
        for cmd in ["CG,1,43,141,0", "CS,1", "R,1"] {
            let text = format!("@s-3,{cmd}");
            assert_eq!(Addressed::parse(text.as_bytes())?.to, Some(id("s-3")));
        }
        // The pair's datagram: no recipient, the same message.
        let plain = Addressed::parse(b"CS,1.000")?;
        assert_eq!(plain, Addressed::plain(LinkMessage::StopCommand { t: 1.0 }));
        assert_eq!(plain.format()?, "CS,1.000");
        // Statuses and broadcasts take no recipient.
        for bad in [
            "@slave2,M,1,43,141,0,1",
            "@slave2,SS,1",
            "@slave2,V,slave1,1,43,141,0,1,idle,silent",
        ] {
            assert!(
                matches!(
                    Addressed::parse(bad.as_bytes()),
                    Err(LinkError::NotAddressable(_))
                ),
                "{bad:?}"
            );
        }
        let m = LinkMessage::StopStatus { t: 1.0 };
        assert_eq!(
            Addressed {
                to: Some(id("slave2")),
                message: m
            }
            .format(),
            Err(LinkError::NotAddressable("SS"))
        );
        // Malformed recipients.
        for bad in [
            "@,CS,1",
            "@CS,1",
            "@slave 2,CS,1",
            "@seventeen_chars_1,CS,1",
            "@@s,CS,1",
            "@slave2",
        ] {
            assert!(Addressed::parse(bad.as_bytes()).is_err(), "{bad:?}");
        }
        Ok(())
    }

    proptest! {
        #[test]
        fn round_trip_after_rounding(m in arb_message()) {
            let text = m.format().map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert!(text.len() <= MAX_DATAGRAM_LEN);
            let back = LinkMessage::parse(text.as_bytes())
                .map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert_eq!(back, m.rounded());
            // Rounding moves each field by at most half a unit in the last written digit
            // (heading: or wraps 360 to 0).
            for (&(spec, a), &(_, b)) in m.fields().as_slice().iter().zip(back.fields().as_slice()) {
                let half = 0.5 * 10f64.powi(-(spec.decimals as i32)) + 1e-9;
                let wrapped = spec.name == "heading" && b == 0.0 && a > 359.0;
                prop_assert!((a - b).abs() <= half || wrapped, "{} {} -> {}", spec.name, a, b);
            }
            prop_assert_eq!(back.format().ok(), Some(text));
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let _ = LinkMessage::parse(&bytes);
            let _ = Addressed::parse(&bytes);
        }

        #[test]
        fn addressed_round_trip(m in arb_message(), to in "[A-Za-z0-9_-]{1,16}") {
            let a = Addressed { to: Some(id(&to)), message: m };
            match a.format() {
                Ok(text) => {
                    prop_assert!(m.is_command());
                    let back = Addressed::parse(text.as_bytes())
                        .map_err(|e| TestCaseError::fail(e.to_string()))?;
                    prop_assert_eq!(back, Addressed { to: Some(id(&to)), message: m.rounded() });
                }
                Err(e) => prop_assert!(
                    !m.is_command() && e == LinkError::NotAddressable(m.header()),
                    "{}", e
                ),
            }
        }

        #[test]
        fn arbitrary_near_miss_fleet_text_never_panics(
            s in "@?[a-z0-9]{0,3},?(V|CF|CS|M),[a-z0-9,.-]{0,60}"
        ) {
            if let Ok(a) = Addressed::parse(s.as_bytes()) {
                prop_assert!(a.to.is_none() || a.message.is_command());
            }
        }

        #[test]
        fn arbitrary_near_miss_text_never_panics(s in "[CGSFRM,0-9.+-]{0,64}") {
            if let Ok(m) = LinkMessage::parse(s.as_bytes()) {
                // Whatever is accepted formats and re-parses to itself after rounding.
                // The one exception: a distance below half a millimetre rounds to 0.000.
                match m.format() {
                    Ok(again) => prop_assert_eq!(
                        LinkMessage::parse(again.as_bytes()).ok(),
                        Some(m.rounded())
                    ),
                    Err(e) => prop_assert!(
                        matches!(e, LinkError::OutOfRange { field: "distance", .. }),
                        "{}", e
                    ),
                }
            }
        }
    }
}
