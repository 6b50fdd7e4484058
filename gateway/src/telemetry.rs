//! Fleet telemetry: the payloads every gateway and master-sim publishes for the supervisor.
//!
//! # Format
//!
//! JSON (UTF-8, one object per sample) through serde. JSON, not CBOR, because the consumer that
//! matters is a browser: the supervisor forwards the payloads to the page unchanged, so the
//! page parses them natively; they can be read with zenoh's own tools (`z_sub`) and `jq`; and at
//! 10 Hz with ~0.6 kB a sample the size CBOR would save (about a third) is a few kB/s per
//! vehicle on a LAN.
//!
//! Every payload carries `"v": 1` ([`TELEMETRY_VERSION`]). A reader refuses any other version
//! with [`TelemetryError::Version`] (never guesses); a change that breaks readers bumps it.
//! Unknown fields are ignored (a newer writer may add fields without a bump).
//!
//! # Key expressions
//!
//! - `tractor/<fleet>/<vehicle>/state`: [`VehicleState`], 10 Hz.
//! - `tractor/<fleet>/<vehicle>/signals`: [`SignalSample`], the decoded CAN signals of its bus
//!   at a configurable rate (default 5 Hz).
//! - `tractor/<fleet>/<vehicle>/link` and `…/reply`: the master link over zenoh
//!   (`--link zenoh`): the same authenticated envelope as the UDP datagrams.
//!
//! `<vehicle>` is the vehicle's link id (`[link] slave_id`, or the master's sender id).

use serde::{Deserialize, Serialize};

/// The format version written in every payload's `v`.
pub const TELEMETRY_VERSION: u32 = 1;
/// Largest payload a reader accepts, bytes.
pub const MAX_PAYLOAD: usize = 16 * 1024;
/// Most gate transitions a state carries.
pub const MAX_TRANSITIONS: usize = 4;

/// Most points of [`VehicleState::path`] (a 60 m spline at 1.5 m spacing, ~1 kB of JSON).
pub const MAX_PATH_POINTS: usize = 40;
/// Longest fleet or vehicle name in a key expression.
pub const MAX_NAME_LEN: usize = 32;

/// A telemetry payload that could not be read.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TelemetryError {
    /// Longer than [`MAX_PAYLOAD`].
    #[error("telemetry payload of {0} bytes is longer than {MAX_PAYLOAD}")]
    TooLong(usize),
    /// Not JSON, or not the expected object.
    #[error("telemetry payload is not a valid sample: {0}")]
    Malformed(String),
    /// A version this reader does not know.
    #[error("telemetry version {got} (this reader knows {TELEMETRY_VERSION})")]
    Version {
        /// The payload's `v`.
        got: u64,
    },
    /// A fleet or vehicle name not fit for a key expression.
    #[error("name {0:?} is not 1 to {MAX_NAME_LEN} of [A-Za-z0-9_-]")]
    BadName(String),
}

/// Which side of the master–slave pair published.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// A slave tractor's gateway.
    Slave,
    /// The master tractor (master-sim).
    Master,
}

/// The gate's state, as the page colours it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Gate {
    /// Never engaged.
    Silent,
    /// Commands pass.
    Engaged,
    /// Released (safe state); see `disengage_reason`.
    Disengaged,
}

/// A pose on the field's local plane (X east, Y north), heading clockwise from north.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PlanePose {
    /// East, m.
    pub x_m: f64,
    /// North, m.
    pub y_m: f64,
    /// Heading, deg clockwise from north, [0, 360).
    pub heading_deg: f64,
}

/// The risk ellipse around the master (paper Eq. 1: sigma_x lateral, sigma_y longitudinal).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RiskEllipse {
    /// Lateral standard deviation, m.
    pub sigma_x_m: f64,
    /// Longitudinal standard deviation, m.
    pub sigma_y_m: f64,
}

/// Counters a vehicle reports (monotonic since its start).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct TelemetryCounters {
    /// Link datagrams accepted.
    pub datagrams_ok: u64,
    /// Link datagrams rejected (any reason).
    pub datagrams_rejected: u64,
    /// Of those: from a supervisor id with a message other than CS.
    pub wrong_role: u64,
    /// CAN frames received.
    pub frames_in: u64,
    /// CAN frames sent.
    pub frames_out: u64,
    /// Times the gate engaged.
    pub engaged: u64,
    /// Times the gate released.
    pub disengaged: u64,
    /// Telemetry samples dropped because the publisher's queue was full.
    pub telemetry_dropped: u64,
}

/// One vehicle's state, 10 Hz on `tractor/<fleet>/<vehicle>/state`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleState {
    /// Format version ([`TELEMETRY_VERSION`]).
    pub v: u32,
    /// Fleet name.
    pub fleet: String,
    /// Vehicle (link) id.
    pub vehicle: String,
    /// Master or slave.
    pub role: Role,
    /// Sample number (per publisher, from 0).
    pub seq: u64,
    /// Publisher's wall clock when the sample was made, Unix s (for the page's latency).
    pub t_unix: f64,
    /// Pose on the field plane, when known (GNSS).
    pub pose: Option<PlanePose>,
    /// The same position in WGS 84, deg (a common frame for vehicles on different field
    /// origins).
    pub lat_deg: Option<f64>,
    /// Longitude, deg.
    pub lon_deg: Option<f64>,
    /// Speed over ground, m/s.
    pub speed_mps: Option<f64>,
    /// Mode: idle, goto, follow (slave); the scenario's state (master).
    pub mode: String,
    /// Gate state (slaves; masters report engaged while driving).
    pub gate: Gate,
    /// Why the gate released last, in words.
    pub disengage_reason: Option<String>,
    /// Age of the last authenticated master datagram, s (slaves).
    pub link_age_s: Option<f64>,
    /// Feedback messages that are stale now (DBC message names).
    pub stale_feedback: Vec<String>,
    /// Risk index of the last control period (GOTO), dimensionless.
    pub risk: Option<f64>,
    /// The master's risk ellipse (published by the master).
    pub risk_ellipse: Option<RiskEllipse>,
    /// The FOLLOW target point (behind the predicted master, Eq. 5's d and gamma) or the GOTO
    /// goal on the field plane, when there is one.
    pub target: Option<PlanePose>,
    /// The rest of the GOTO path (after a pathway change: the new one) on the field plane, `[x, y]`
    /// in m, at most [`MAX_PATH_POINTS`] points from the path's projection cursor to its end;
    /// empty (and left out) in FOLLOW and idle. Added within version 1: older readers ignore it.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub path: Vec<[f64; 2]>,
    /// Lateral error, m, and spacing error, m, of the last control period.
    pub lateral_error_m: Option<f64>,
    /// Spacing error, m (FOLLOW).
    pub spacing_error_m: Option<f64>,
    /// Where the vehicle's master link listens (`udp/127.0.0.1:47800` or `zenoh`), for STOP.
    pub link: Option<String>,
    /// Counters.
    pub counters: TelemetryCounters,
    /// The gate's last transitions in words, oldest first (at most [`MAX_TRANSITIONS`]).
    pub transitions: Vec<String>,
}

/// One decoded CAN signal value.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignalValue {
    /// `MESSAGE.SIGNAL` as in tractor.dbc.
    pub name: String,
    /// Physical value in the DBC's unit (absent when "not available" or "error").
    pub value: Option<f64>,
    /// Unit from the DBC.
    pub unit: String,
}

/// The decoded CAN signals of a vehicle's bus, on `tractor/<fleet>/<vehicle>/signals`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SignalSample {
    /// Format version ([`TELEMETRY_VERSION`]).
    pub v: u32,
    /// Fleet name.
    pub fleet: String,
    /// Vehicle id.
    pub vehicle: String,
    /// Publisher's wall clock, Unix s.
    pub t_unix: f64,
    /// The latest value of every signal seen since the previous sample.
    pub signals: Vec<SignalValue>,
}

/// Check a fleet or vehicle name for a key expression: 1 to 32 of `[A-Za-z0-9_-]`.
pub fn check_name(name: &str) -> Result<(), TelemetryError> {
    let ok = !name.is_empty()
        && name.len() <= MAX_NAME_LEN
        && name
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(TelemetryError::BadName(name.chars().take(40).collect()))
    }
}

/// `tractor/<fleet>/<vehicle>/<topic>`.
pub fn key_expr(fleet: &str, vehicle: &str, topic: &str) -> String {
    format!("tractor/{fleet}/{vehicle}/{topic}")
}

/// Encode any payload (always valid JSON: serde_json refuses NaN by writing `null`).
pub fn encode<T: Serialize>(sample: &T) -> Vec<u8> {
    serde_json::to_vec(sample).unwrap_or_default()
}

#[derive(Deserialize)]
struct VersionOnly {
    v: u64,
}

/// Read a payload of type `T`: size, then version, then the whole object.
pub fn decode<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, TelemetryError> {
    if bytes.len() > MAX_PAYLOAD {
        return Err(TelemetryError::TooLong(bytes.len()));
    }
    let v: VersionOnly =
        serde_json::from_slice(bytes).map_err(|e| TelemetryError::Malformed(e.to_string()))?;
    if v.v != u64::from(TELEMETRY_VERSION) {
        return Err(TelemetryError::Version { got: v.v });
    }
    serde_json::from_slice(bytes).map_err(|e| TelemetryError::Malformed(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> VehicleState {
        VehicleState {
            v: TELEMETRY_VERSION,
            fleet: "field7".into(),
            vehicle: "slave2".into(),
            role: Role::Slave,
            seq: 42,
            t_unix: 1_765_000_000.125,
            pose: Some(PlanePose {
                x_m: 12.5,
                y_m: -3.25,
                heading_deg: 90.0,
            }),
            lat_deg: Some(43.0731),
            lon_deg: Some(141.3456),
            speed_mps: Some(1.5),
            mode: "follow".into(),
            gate: Gate::Disengaged,
            disengage_reason: Some("stop command (CS) from a master or supervisor id".into()),
            link_age_s: Some(0.2),
            stale_feedback: vec!["ETC2".into()],
            risk: Some(0.01),
            risk_ellipse: Some(RiskEllipse {
                sigma_x_m: 10.0,
                sigma_y_m: 20.0,
            }),
            target: Some(PlanePose {
                x_m: 3.5,
                y_m: -2.0,
                heading_deg: 90.0,
            }),
            path: vec![[0.0, 0.0], [1.5, 0.25]],
            lateral_error_m: Some(0.1),
            spacing_error_m: None,
            link: Some("udp/127.0.0.1:47801".into()),
            counters: TelemetryCounters {
                datagrams_ok: 10,
                wrong_role: 1,
                ..TelemetryCounters::default()
            },
            transitions: vec!["engaged".into()],
        }
    }

    #[test]
    fn state_round_trips() {
        let s = state();
        let back: VehicleState = decode(&encode(&s)).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn signals_round_trip() {
        let s = SignalSample {
            v: TELEMETRY_VERSION,
            fleet: "f".into(),
            vehicle: "slave1".into(),
            t_unix: 1.0,
            signals: vec![
                SignalValue {
                    name: "EEC1.EngSpeed".into(),
                    value: Some(1234.5),
                    unit: "rpm".into(),
                },
                SignalValue {
                    name: "ETC2.CurrentGear".into(),
                    value: None,
                    unit: String::new(),
                },
            ],
        };
        let back: SignalSample = decode(&encode(&s)).unwrap();
        assert_eq!(back, s);
    }

    #[test]
    fn the_version_is_written_and_another_is_refused() {
        let bytes = encode(&state());
        let text = String::from_utf8(bytes).unwrap();
        assert!(text.starts_with("{\"v\":1,"), "{text}");
        let v2 = text.replacen("{\"v\":1,", "{\"v\":2,", 1);
        assert_eq!(
            decode::<VehicleState>(v2.as_bytes()),
            Err(TelemetryError::Version { got: 2 })
        );
        let none = text.replacen("{\"v\":1,", "{", 1);
        assert!(matches!(
            decode::<VehicleState>(none.as_bytes()),
            Err(TelemetryError::Malformed(_))
        ));
    }

    #[test]
    fn junk_and_oversize_are_typed_errors() {
        assert!(matches!(
            decode::<VehicleState>(b"\xff{"),
            Err(TelemetryError::Malformed(_))
        ));
        assert!(matches!(
            decode::<VehicleState>(b"{\"v\":1}"),
            Err(TelemetryError::Malformed(_))
        ));
        let big = vec![b' '; MAX_PAYLOAD + 1];
        assert_eq!(
            decode::<VehicleState>(&big),
            Err(TelemetryError::TooLong(MAX_PAYLOAD + 1))
        );
    }

    #[test]
    fn nan_is_written_as_null_not_as_invalid_json() {
        let mut s = state();
        s.speed_mps = Some(f64::NAN);
        let back: VehicleState = decode(&encode(&s)).unwrap();
        assert_eq!(back.speed_mps, None);
    }

    #[test]
    fn names_for_key_expressions() {
        assert!(check_name("slave1").is_ok());
        assert!(check_name("field-7_a").is_ok());
        for bad in ["", "a/b", "a*", "x".repeat(33).as_str(), "é"] {
            assert!(check_name(bad).is_err(), "{bad:?}");
        }
        assert_eq!(key_expr("f", "slave1", "state"), "tractor/f/slave1/state");
    }
}
