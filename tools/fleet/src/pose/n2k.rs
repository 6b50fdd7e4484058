//! The master vehicle's own bus: NMEA 2000 GNSS, decoded with the generated codec.
//!
//! PGN 129025 Position, Rapid Update makes a fix; its heading is the newest PGN 127250 Vessel
//! Heading (true), or, without one, the course over ground of PGN 129026 COG & SOG, Rapid
//! Update (true); its speed is 129026's speed over ground, negative when the course points
//! behind the heading (reversing). The heading and speed must have been received within
//! [`COMPANION_MAX_AGE_S`] of the position. Frames count only from the configured GNSS
//! source address (`--gnss-source`, plant-vcan's GNSS ECU 0x1C by default); the same PGNs
//! from any other address are refused and counted.
//!
//! NMEA 2000's "not available" (or "error") in the position, in the speed, or in every
//! heading there is makes a no-fix: the broadcast stops.

use super::{Fix, FixEvent, FixRangeError, NoFixReason};
use dbc::messages::{CogSogRapid, PositionRapid, VesselHeading};
use dbc::{DbcError, Frame, Sig};

/// The GNSS ECU's default source address (plant-vcan's, `plant_vcan::ecus`).
pub const DEFAULT_GNSS_SOURCE: u8 = 0x1C;
/// Oldest heading or speed combined with a position, s.
pub const COMPANION_MAX_AGE_S: f64 = 1.0;
/// Slowest speed at which the course says which way the vehicle moves, m/s.
pub const REVERSE_MIN_SPEED_MPS: f64 = 0.2;

/// A frame the master refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum N2kError {
    /// One of the three PGNs from another address than the GNSS source.
    #[error("PGN {pgn} from 0x{sender:02X}, not from the GNSS source 0x{expected:02X}")]
    WrongSource {
        /// The PGN.
        pgn: u32,
        /// Its sender's address.
        sender: u8,
        /// `--gnss-source`.
        expected: u8,
    },
    /// The codec refused it (length, identifier).
    #[error("{0}")]
    Decode(#[from] DbcError),
    /// A heading or course referenced to magnetic north (or the reference unknown).
    #[error("PGN {pgn}: reference is not true north")]
    NotTrue {
        /// The PGN.
        pgn: u32,
    },
    /// A position before any heading or speed, or after they stopped.
    #[error("position without a {what} received in the last {COMPANION_MAX_AGE_S} s")]
    Incomplete {
        /// `heading` or `speed`.
        what: &'static str,
    },
    /// A value outside its range.
    #[error("{0}")]
    Range(#[from] FixRangeError),
}

/// Frames taken and refused, for the exit summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct N2kCounters {
    /// Frames of the three PGNs from the GNSS source.
    pub frames: u64,
    /// Valid fixes.
    pub fixes: u64,
    /// No-fix reports (not available).
    pub not_available: u64,
    /// Frames of the three PGNs from another address.
    pub wrong_source: u64,
    /// Refused by the codec, or not referenced to true north.
    pub bad_frames: u64,
    /// Positions without a recent heading or speed.
    pub incomplete: u64,
    /// Values out of range.
    pub out_of_range: u64,
}

#[derive(Debug, Clone, Copy)]
struct Stamped<T> {
    value: T,
    at: f64,
}

/// The three PGNs to fixes.
#[derive(Debug)]
pub struct N2kPose {
    source: u8,
    heading: Option<Stamped<Option<f64>>>,
    cog_sog: Option<Stamped<(Option<f64>, Option<f64>)>>,
    counters: N2kCounters,
}

impl N2kPose {
    /// Taking frames from `source` only.
    pub fn new(source: u8) -> Self {
        Self {
            source,
            heading: None,
            cog_sog: None,
            counters: N2kCounters::default(),
        }
    }

    /// Counters so far.
    pub fn counters(&self) -> N2kCounters {
        self.counters
    }

    /// One frame received at `t` (s, master clock). Other PGNs are `Ok(None)`.
    pub fn on_frame(&mut self, f: &Frame, t: f64) -> Result<Option<FixEvent>, N2kError> {
        if !f.is_extended() {
            return Ok(None);
        }
        let pgn = dbc::j1939::pgn_of(f.id());
        if ![PositionRapid::PGN, CogSogRapid::PGN, VesselHeading::PGN].contains(&pgn) {
            return Ok(None);
        }
        let out = self.take(f, pgn, t);
        let c = &mut self.counters;
        match &out {
            Err(N2kError::WrongSource { .. }) => c.wrong_source += 1,
            Err(N2kError::Decode(_) | N2kError::NotTrue { .. }) => c.bad_frames += 1,
            Err(N2kError::Incomplete { .. }) => c.incomplete += 1,
            Err(N2kError::Range(_)) => c.out_of_range += 1,
            Ok(Some(FixEvent::Valid(_))) => c.fixes += 1,
            Ok(Some(FixEvent::NoFix { .. })) => c.not_available += 1,
            Ok(None) => {}
        }
        if !matches!(out, Err(N2kError::WrongSource { .. })) {
            c.frames += 1;
        }
        out
    }

    fn take(&mut self, f: &Frame, pgn: u32, t: f64) -> Result<Option<FixEvent>, N2kError> {
        let source = dbc::j1939::source_of(f.id());
        if source != self.source {
            return Err(N2kError::WrongSource {
                pgn,
                sender: source,
                expected: self.source,
            });
        }
        let no_fix = |field| {
            Ok(Some(FixEvent::NoFix {
                received_s: t,
                why: NoFixReason::N2kNotAvailable(field),
            }))
        };
        if pgn == VesselHeading::PGN {
            let m = VesselHeading::from_frame(f)?;
            let value = m.heading.value();
            if value.is_some() && m.heading_reference != VesselHeading::HEADING_REFERENCE_TRUE {
                return Err(N2kError::NotTrue { pgn });
            }
            self.heading = Some(Stamped { value, at: t });
            return Ok(None);
        }
        if pgn == CogSogRapid::PGN {
            let m = CogSogRapid::from_frame(f)?;
            let cog = m.cog.value();
            if cog.is_some() && m.cog_reference != CogSogRapid::COG_REFERENCE_TRUE {
                return Err(N2kError::NotTrue { pgn });
            }
            self.cog_sog = Some(Stamped {
                value: (cog, m.sog.value()),
                at: t,
            });
            return Ok(None);
        }
        let m = PositionRapid::from_frame(f)?;
        let (Sig::Value(lat), Sig::Value(lon)) = (m.latitude, m.longitude) else {
            return no_fix("position");
        };
        let recent = |at: f64| t - at >= 0.0 && t - at <= COMPANION_MAX_AGE_S;
        let heading = self.heading.filter(|h| recent(h.at));
        let cog_sog = self.cog_sog.filter(|c| recent(c.at));
        let Some(cs) = cog_sog else {
            return Err(N2kError::Incomplete { what: "speed" });
        };
        let (cog, sog) = cs.value;
        let Some(sog) = sog else {
            return no_fix("speed over ground");
        };
        let heading_rad = match (heading, cog) {
            (Some(Stamped { value: Some(h), .. }), _) => h,
            (_, Some(c)) => c,
            (Some(Stamped { value: None, .. }), None) => return no_fix("heading"),
            (None, None) => return Err(N2kError::Incomplete { what: "heading" }),
        };
        // Reversing: the course points behind the heading.
        let reversing = match (heading, cog) {
            (Some(Stamped { value: Some(h), .. }), Some(c)) if sog >= REVERSE_MIN_SPEED_MPS => {
                let d = (c - h).rem_euclid(std::f64::consts::TAU);
                d > std::f64::consts::FRAC_PI_2 && d < 3.0 * std::f64::consts::FRAC_PI_2
            }
            _ => false,
        };
        let speed = if reversing { -sog } else { sog };
        let fix = Fix::new(lat, lon, heading_rad.to_degrees(), speed, t)?;
        Ok(Some(FixEvent::Valid(fix)))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const SA: u8 = DEFAULT_GNSS_SOURCE;

    fn position(lat: Sig, lon: Sig, sa: u8) -> Frame {
        PositionRapid {
            latitude: lat,
            longitude: lon,
        }
        .to_frame(sa, 0xFF)
        .unwrap()
    }

    fn cog_sog(cog: Sig, sog: Sig) -> Frame {
        CogSogRapid {
            sid: Sig::Value(1.0),
            cog_reference: CogSogRapid::COG_REFERENCE_TRUE,
            cog,
            sog,
        }
        .to_frame(SA, 0xFF)
        .unwrap()
    }

    fn heading(h: Sig, reference: Sig) -> Frame {
        VesselHeading {
            sid: Sig::Value(1.0),
            heading: h,
            deviation: Sig::NotAvailable,
            variation: Sig::NotAvailable,
            heading_reference: reference,
        }
        .to_frame(SA, 0xFF)
        .unwrap()
    }

    fn v(x: f64) -> Sig {
        Sig::Value(x)
    }

    #[test]
    fn position_heading_and_speed_make_a_fix() {
        let mut p = N2kPose::new(SA);
        let pos = position(v(43.0712345), v(141.3456789), SA);
        assert_eq!(
            p.on_frame(&pos, 0.0),
            Err(N2kError::Incomplete { what: "speed" })
        );
        assert_eq!(p.on_frame(&cog_sog(v(1.0), v(1.5)), 0.05), Ok(None));
        // COG alone is the heading.
        let Ok(Some(FixEvent::Valid(f))) = p.on_frame(&pos, 0.1) else {
            panic!()
        };
        assert!((f.heading_deg - 1.0f64.to_degrees()).abs() < 0.01);
        assert_eq!(f.speed_mps, 1.5);
        assert!((f.lat_deg - 43.0712345).abs() < 1e-9 && (f.lon_deg - 141.3456789).abs() < 1e-9);
        // Vessel Heading takes precedence.
        let h = heading(v(1.2), VesselHeading::HEADING_REFERENCE_TRUE);
        assert_eq!(p.on_frame(&h, 0.15), Ok(None));
        let Ok(Some(FixEvent::Valid(f))) = p.on_frame(&pos, 0.2) else {
            panic!()
        };
        assert!((f.heading_deg - 1.2f64.to_degrees()).abs() < 0.01);
        assert_eq!((f.received_s, f.speed_mps), (0.2, 1.5));
        // Both go stale after 1 s.
        assert_eq!(
            p.on_frame(&pos, 1.5),
            Err(N2kError::Incomplete { what: "speed" })
        );
        let c = p.counters();
        assert_eq!((c.frames, c.fixes, c.incomplete), (6, 2, 2));
    }

    #[test]
    fn course_behind_the_heading_is_reversing() {
        let mut p = N2kPose::new(SA);
        let h = heading(v(0.5), VesselHeading::HEADING_REFERENCE_TRUE);
        p.on_frame(&h, 0.0).unwrap();
        p.on_frame(&cog_sog(v(0.5 + std::f64::consts::PI), v(0.8)), 0.0)
            .unwrap();
        let Ok(Some(FixEvent::Valid(f))) = p.on_frame(&position(v(1.0), v(2.0), SA), 0.1) else {
            panic!()
        };
        assert_eq!(f.speed_mps, -0.8);
    }

    #[test]
    fn not_available_is_no_fix_and_other_senders_are_refused() {
        let mut p = N2kPose::new(SA);
        p.on_frame(&cog_sog(v(1.0), v(1.0)), 0.0).unwrap();
        let na = |field| {
            Ok(Some(FixEvent::NoFix {
                received_s: 0.1,
                why: NoFixReason::N2kNotAvailable(field),
            }))
        };
        assert_eq!(
            p.on_frame(&position(Sig::NotAvailable, v(2.0), SA), 0.1),
            na("position")
        );
        assert_eq!(
            p.on_frame(&position(v(1.0), Sig::Error, SA), 0.1),
            na("position")
        );
        p.on_frame(&heading(Sig::NotAvailable, Sig::NotAvailable), 0.1)
            .unwrap();
        p.on_frame(&cog_sog(Sig::NotAvailable, v(1.0)), 0.1)
            .unwrap();
        let pos = position(v(1.0), v(2.0), SA);
        assert_eq!(p.on_frame(&pos, 0.1), na("heading"));
        p.on_frame(&cog_sog(v(1.0), Sig::NotAvailable), 0.1)
            .unwrap();
        assert_eq!(p.on_frame(&pos, 0.1), na("speed over ground"));
        // Another sender of the same PGNs: refused, and it changes nothing.
        let other = position(v(10.0), v(20.0), 0x2A);
        assert_eq!(
            p.on_frame(&other, 0.1),
            Err(N2kError::WrongSource {
                pgn: PositionRapid::PGN,
                sender: 0x2A,
                expected: SA
            })
        );
        // A magnetic heading is refused.
        let mag = heading(v(1.0), VesselHeading::HEADING_REFERENCE_MAGNETIC);
        assert_eq!(
            p.on_frame(&mag, 0.1),
            Err(N2kError::NotTrue {
                pgn: VesselHeading::PGN
            })
        );
        // A short frame is a codec error; an unrelated PGN is nothing.
        let short = Frame::extended(pos.id(), &[0; 4]).unwrap();
        assert!(matches!(p.on_frame(&short, 0.1), Err(N2kError::Decode(_))));
        let eec1 = Frame::extended(0x0CF0_0400, &[0; 8]).unwrap();
        assert_eq!(p.on_frame(&eec1, 0.1), Ok(None));
        let c = p.counters();
        assert_eq!((c.not_available, c.wrong_source, c.bad_frames), (4, 1, 2));
    }

    proptest! {
        /// No frame panics; a fix is always in range.
        #[test]
        fn no_frame_panics(
            pgn in prop_oneof![Just(PositionRapid::PGN), Just(CogSogRapid::PGN), Just(VesselHeading::PGN)],
            sa in prop_oneof![Just(SA), any::<u8>()],
            data in proptest::collection::vec(any::<u8>(), 0..=8),
        ) {
            let mut p = N2kPose::new(SA);
            p.on_frame(&cog_sog(v(1.0), v(1.0)), 0.0).unwrap();
            let id = dbc::j1939::with_addresses((6 << 26) | (pgn << 8), sa, 0xFF);
            let f = Frame::extended(id, &data).unwrap();
            if let Ok(Some(FixEvent::Valid(fix))) = p.on_frame(&f, 0.1) {
                prop_assert!((-90.0..=90.0).contains(&fix.lat_deg));
                prop_assert!((-180.0..=180.0).contains(&fix.lon_deg));
            }
        }
    }
}
