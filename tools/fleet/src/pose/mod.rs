//! Where a real master's pose comes from, and when it may be broadcast (issue 23 item 1).
//!
//! Sans-I/O, as the gateway library (CONVENTIONS.md, Layers): bytes, frames and times in,
//! typed fixes and errors out; the sockets, TCP and clocks are in `bin/master.rs`.
//!
//! - [`gpsd`]: gpsd's JSON protocol (bounded lines, TPV and ATT reports, their pairing).
//! - [`n2k`]: the vehicle's own bus, NMEA 2000 PGNs 129025, 129026 and 127250, decoded with
//!   the generated codec.
//! - [`judge`]: the 1 s rule: `M` at 2 Hz from the newest valid fix only, silent otherwise.
//! - [`spec`]: the `--pose` argument.

pub mod gpsd;
pub mod judge;
pub mod n2k;
pub mod spec;

/// Fastest master speed the link's `M` can carry, m/s (the grammar's speed range).
pub const MAX_SPEED_MPS: f64 = 10.0;

/// A valid fix: WGS 84 position, true heading, speed, and when the master received it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// Latitude, deg, [-90, 90].
    pub lat_deg: f64,
    /// Longitude, deg, [-180, 180].
    pub lon_deg: f64,
    /// True heading, deg clockwise from north, [0, 360).
    pub heading_deg: f64,
    /// Speed, m/s, [-10, 10].
    pub speed_mps: f64,
    /// When the master received it, s on its own (monotonic) clock.
    pub received_s: f64,
}

/// A field of a fix that is not a number or lies outside its range.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("{field} = {value}: outside [{min}, {max}] or not a number")]
pub struct FixRangeError {
    /// Which field.
    pub field: &'static str,
    /// Its value.
    pub value: f64,
    /// Lowest accepted.
    pub min: f64,
    /// Highest accepted.
    pub max: f64,
}

fn within(field: &'static str, value: f64, min: f64, max: f64) -> Result<f64, FixRangeError> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(value)
    } else {
        Err(FixRangeError {
            field,
            value,
            min,
            max,
        })
    }
}

impl Fix {
    /// A fix from its fields, every one checked; the heading is taken modulo 360°.
    pub fn new(
        lat_deg: f64,
        lon_deg: f64,
        heading_deg: f64,
        speed_mps: f64,
        received_s: f64,
    ) -> Result<Self, FixRangeError> {
        let heading = within("heading", heading_deg, -720.0, 720.0)?.rem_euclid(360.0);
        Ok(Self {
            lat_deg: within("latitude", lat_deg, -90.0, 90.0)?,
            lon_deg: within("longitude", lon_deg, -180.0, 180.0)?,
            // rem_euclid of a tiny negative number can round up to 360.0 itself.
            heading_deg: if heading >= 360.0 { 0.0 } else { heading },
            speed_mps: within("speed", speed_mps, -MAX_SPEED_MPS, MAX_SPEED_MPS)?,
            received_s: within("receipt time", received_s, 0.0, f64::MAX)?,
        })
    }
}

/// Why a source says it has no fix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NoFixReason {
    /// gpsd's TPV mode below 2 (0 unknown, 1 no fix).
    GpsdMode(u8),
    /// An NMEA 2000 field marked not available or error (the field's name).
    N2kNotAvailable(&'static str),
}

impl std::fmt::Display for NoFixReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NoFixReason::GpsdMode(m) => write!(f, "gpsd reports mode {m} (no fix)"),
            NoFixReason::N2kNotAvailable(field) => {
                write!(f, "NMEA 2000 {field} not available")
            }
        }
    }
}

/// What a pose source reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FixEvent {
    /// A valid fix.
    Valid(Fix),
    /// The source says it has no fix (at `received_s` on the master's clock).
    NoFix {
        /// When the master received the report, s.
        received_s: f64,
        /// What the source said.
        why: NoFixReason,
    },
}

impl FixEvent {
    /// When the master received it, s.
    pub fn received_s(&self) -> f64 {
        match self {
            FixEvent::Valid(f) => f.received_s,
            FixEvent::NoFix { received_s, .. } => *received_s,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn a_fix_checks_every_field_and_wraps_the_heading() {
        let f = Fix::new(43.0, 141.0, -90.0, 1.0, 2.0).unwrap();
        assert_eq!(f.heading_deg, 270.0);
        assert_eq!(
            Fix::new(43.0, 141.0, 360.0, 1.0, 2.0).unwrap().heading_deg,
            0.0
        );
        assert!(Fix::new(43.0, 141.0, -1e-18, 0.0, 0.0).unwrap().heading_deg < 360.0);
        for (lat, lon, h, v, t, field) in [
            (90.5, 0.0, 0.0, 0.0, 0.0, "latitude"),
            (f64::NAN, 0.0, 0.0, 0.0, 0.0, "latitude"),
            (0.0, -180.1, 0.0, 0.0, 0.0, "longitude"),
            (0.0, 0.0, f64::INFINITY, 0.0, 0.0, "heading"),
            (0.0, 0.0, 0.0, 10.5, 0.0, "speed"),
            (0.0, 0.0, 0.0, 0.0, -1.0, "receipt time"),
        ] {
            assert_eq!(Fix::new(lat, lon, h, v, t).unwrap_err().field, field);
        }
    }
}
