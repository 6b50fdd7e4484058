//! The freshest feedback from the tractor's ECUs, each with its arrival time and sender.
//!
//! A frame is applied only when it decodes whole (length, PGN) and comes from the address of
//! the ECU configured for it; a frame from any other source address is reported to the safety
//! gate, never applied. Periods, sources and staleness limits (3x the period, ISO 11783
//! practice) are the receive-check table's ([`crate::safety::rx_checks`]).
//! The tractor ECU's Machine Selected Speed (PGN 61474) is feedback only in the `isobus-tecu`
//! command profile ([`Feedback::new`]); otherwise it is other traffic.

use crate::config::EcuAddresses;
use dbc::geo::LocalTangentPlane;
use dbc::j1939::{J1939Id, pgn_of};
use dbc::messages::*;
use dbc::{DbcError, Frame, Sig};

/// The kinds of feedback, their periods, senders and staleness limits: one table,
/// [`crate::safety::rx_checks::RX_CHECKS`].
pub use crate::safety::rx_checks::FeedbackKind;

/// What happened to one received frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Intake {
    /// Applied.
    Applied(FeedbackKind),
    /// Not a feedback PGN (commands, claims, bench frames, other traffic).
    NotFeedback,
    /// A feedback PGN from a source address other than its ECU's.
    WrongSource {
        /// Which feedback.
        kind: FeedbackKind,
        /// Source address seen.
        source: u8,
        /// Source address expected.
        expected: u8,
    },
    /// A feedback PGN that does not decode (wrong length ...): dropped and counted.
    Malformed(FeedbackKind, DbcError),
    /// A GNSS fix that jumped further than allowed from the dead-reckoned position: rejected.
    GnssJump {
        /// Distance of the jump, m.
        jump_m: f64,
    },
}

/// The slave's view of its own tractor.
#[derive(Debug, Clone, Default)]
pub struct Feedback {
    last_seen: [Option<f64>; 9],
    /// Whether Machine Selected Speed is feedback (isobus-tecu profile).
    uses_tecu: bool,
    /// MSS SPN 4305: machine selected speed, m/s, signed by SPN 4309 direction.
    pub machine_speed_mps: Option<f64>,
    /// MSS SPN 5818: exit/reason code (0 = all clear), when reported.
    pub machine_speed_exit_code: Option<u8>,
    /// Engine speed, rpm.
    pub engine_rpm: Option<f64>,
    /// Current gear (0 neutral).
    pub current_gear: Option<i32>,
    /// Selected gear.
    pub selected_gear: Option<i32>,
    /// Estimated curvature, 1/m.
    pub curvature_per_m: Option<f64>,
    /// Steering readiness reported.
    pub steering_ready: bool,
    /// The operator-related AGMI fields (lockout, readiness, input, reset, exit code, switch).
    pub steering_status: Option<crate::safety::operator_override::SteeringStatus>,
    /// EEC1 SPN 1483: source address of the device controlling the engine, when reported.
    pub engine_controller: Option<u8>,
    /// Wheel-based speed, m/s, signed by the direction.
    pub wheel_speed_mps: Option<f64>,
    /// Ground-based speed, m/s.
    pub ground_speed_mps: Option<f64>,
    /// Position, local plane (x east, y north), m.
    pub position: Option<(f64, f64)>,
    /// Time of the position fix.
    pub position_t: Option<f64>,
    /// Heading, rad from north clockwise.
    pub heading: Option<f64>,
    /// Course over ground, rad.
    pub cog: Option<f64>,
    /// Speed over ground, m/s.
    pub sog: Option<f64>,
    /// Frames applied.
    pub applied: u64,
    /// Feedback frames dropped as malformed.
    pub malformed: u64,
    /// Feedback frames from a wrong source.
    pub wrong_source: u64,
    /// GNSS fixes rejected as jumps.
    pub gnss_jumps: u64,
}

impl Feedback {
    /// Feedback for a command profile: with `uses_tecu`, Machine Selected Speed from the
    /// tractor ECU is feedback (and must stay fresh) too.
    pub fn new(uses_tecu: bool) -> Self {
        Self {
            uses_tecu,
            ..Self::default()
        }
    }

    /// The kinds this feedback requires.
    pub fn kinds(&self) -> impl Iterator<Item = FeedbackKind> + use<> {
        let tecu = self.uses_tecu;
        crate::safety::rx_checks::RX_CHECKS
            .iter()
            .filter(move |c| tecu || !c.tecu_only)
            .map(|c| c.kind)
    }

    /// When `kind` last arrived.
    pub fn last_seen(&self, kind: FeedbackKind) -> Option<f64> {
        self.last_seen[kind.index()]
    }

    /// The first kind that is missing or older than `periods` x its period at time `t`.
    pub fn first_stale(&self, t: f64, periods: f64) -> Option<FeedbackKind> {
        self.kinds().find(|k| self.is_stale(*k, t, periods))
    }

    /// The age beyond which `kind` is stale: `periods` x its period, s.
    pub fn stale_limit_s(&self, kind: FeedbackKind, periods: f64) -> f64 {
        kind.stale_limit_s(periods)
    }

    /// Whether `kind` is missing or older than `periods` x its period at time `t`.
    pub fn is_stale(&self, kind: FeedbackKind, t: f64, periods: f64) -> bool {
        let limit = Self::stale_limit_s(self, kind, periods);
        self.last_seen(kind)
            .is_none_or(|seen| t - seen > limit + 1e-9)
    }

    /// Take one frame in. `jump_limit_m` rejects GNSS fixes that jump too far.
    pub fn intake(
        &mut self,
        frame: &Frame,
        t: f64,
        ecus: &EcuAddresses,
        ltp: &LocalTangentPlane,
        jump_limit_m: f64,
    ) -> Intake {
        if !frame.is_extended() {
            return Intake::NotFeedback;
        }
        let id = J1939Id::from_raw(frame.id());
        let Some(kind) = FeedbackKind::of_pgn(pgn_of(frame.id())) else {
            return Intake::NotFeedback;
        };
        if kind.rx_check().tecu_only && !self.uses_tecu {
            return Intake::NotFeedback;
        }
        let expected = kind.expected_source(ecus);
        if id.source != expected {
            self.wrong_source += 1;
            return Intake::WrongSource {
                kind,
                source: id.source,
                expected,
            };
        }
        match self.apply(kind, frame, t, ltp, jump_limit_m) {
            Ok(Some(jump_m)) => {
                self.gnss_jumps += 1;
                Intake::GnssJump { jump_m }
            }
            Ok(None) => {
                self.last_seen[kind.index()] = Some(t);
                self.applied += 1;
                Intake::Applied(kind)
            }
            Err(e) => {
                self.malformed += 1;
                Intake::Malformed(kind, e)
            }
        }
    }

    /// Decode first, then assign: a frame is applied whole or not at all. `Ok(Some(jump))` = rejected fix.
    fn apply(
        &mut self,
        kind: FeedbackKind,
        frame: &Frame,
        t: f64,
        ltp: &LocalTangentPlane,
        jump_limit_m: f64,
    ) -> Result<Option<f64>, DbcError> {
        match kind {
            FeedbackKind::EngineSpeed => {
                let m = Eec1::from_frame(frame)?;
                self.engine_rpm = m.eng_speed.value();
                self.engine_controller = m.src_addr_ctrl_device.value().map(|a| a as u8);
            }
            FeedbackKind::Gear => {
                let m = Etc2::from_frame(frame)?;
                self.current_gear = m.current_gear.value().map(|g| g.round() as i32);
                self.selected_gear = m.selected_gear.value().map(|g| g.round() as i32);
            }
            FeedbackKind::Steering => {
                let m = Agmi::from_frame(frame)?;
                self.curvature_per_m = m.estimated_curvature.value().map(|k| k / 1000.0);
                self.steering_ready = m.steering_readiness == Agmi::STEERING_READINESS_READY;
                self.steering_status = Some(
                    crate::safety::operator_override::SteeringStatus::from_agmi(&m),
                );
            }
            FeedbackKind::WheelSpeed => {
                let m = Wbsd::from_frame(frame)?;
                let sign = if m.machine_direction == Wbsd::MACHINE_DIRECTION_REVERSE {
                    -1.0
                } else {
                    1.0
                };
                self.wheel_speed_mps = m.wheel_based_speed.value().map(|v| sign * v);
            }
            FeedbackKind::GroundSpeed => {
                let m = Gbsd::from_frame(frame)?;
                self.ground_speed_mps = m.ground_based_speed.value();
            }
            FeedbackKind::Position => {
                let m = PositionRapid::from_frame(frame)?;
                let (Sig::Value(lat), Sig::Value(lon)) = (m.latitude, m.longitude) else {
                    self.position = None;
                    return Ok(None);
                };
                let (x, y) = ltp.from_wgs84(lat, lon);
                if let (Some((px, py)), Some(pt)) = (self.position, self.position_t) {
                    // Dead-reckon the last fix with the wheel speed and heading to now.
                    let dt = (t - pt).max(0.0);
                    let v = self.wheel_speed_mps.unwrap_or(0.0);
                    let h = self.heading.unwrap_or(0.0);
                    let (ex, ey) = (px + v * dt * h.sin(), py + v * dt * h.cos());
                    let jump = ((x - ex).powi(2) + (y - ey).powi(2)).sqrt();
                    if jump > jump_limit_m && dt < 1.0 {
                        return Ok(Some(jump));
                    }
                }
                self.position = Some((x, y));
                self.position_t = Some(t);
            }
            FeedbackKind::CogSog => {
                let m = CogSogRapid::from_frame(frame)?;
                self.cog = m.cog.value();
                self.sog = m.sog.value();
            }
            FeedbackKind::MachineSpeed => {
                let m = Mss::from_frame(frame)?;
                let sign = if m.direction == Mss::DIRECTION_REVERSE {
                    -1.0
                } else {
                    1.0
                };
                self.machine_speed_mps = m.machine_selected_speed.value().map(|v| sign * v);
                self.machine_speed_exit_code = m.exit_reason_code.value().map(|c| c as u8);
            }
            FeedbackKind::Heading => {
                let m = VesselHeading::from_frame(frame)?;
                self.heading = m.heading.value().map(|h| {
                    if h > std::f64::consts::PI {
                        h - 2.0 * std::f64::consts::PI
                    } else {
                        h
                    }
                });
            }
        }
        Ok(None)
    }
}
