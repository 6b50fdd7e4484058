//! The transmit check (openpilot panda's `tx_hook`): every frame the slave hands to the bus is
//! judged from its bytes, decoded with the generated codec, just before it leaves the library.
//! The gate judges the controller's wish; this judges what an encoder or a command profile
//! actually made of it, with state of its own (the last values sent).
//!
//! Rules, in order:
//! 1. J1939 network management passes by its own rule: Address Claimed (PGN 60928) with our
//!    NAME, Request for Address Claimed (PGN 59904) from the null address, NACK (PGN 59392,
//!    control byte 1) from our address, each to global (J1939-81, J1939-21).
//! 2. Anything else must be on the command profile's whitelist for our current address.
//! 3. It must decode (length, PGN, value tables).
//! 4. A release frame (TSC1 override disabled; TC1 neutral, driveline disengaged; AGSC not
//!    intended to steer, curvature 0; MSSC zero speed and limit) always passes: the safe state
//!    can always be sent.
//! 5. A command needs the gate engaged, then: TSC1 checksum and counter continuity (SPN 4207,
//!    4206), speed-control mode, rpm range and rate; TC1 direction at standstill only, gear
//!    range, one step at a time; AGSC curvature range and rate; MSSC direction at standstill
//!    only, speed range and the fastest change the gate's rpm rate and gear steps allow.
//!
//! Values are compared after the bus encoding: a range allows half an LSB (one value rounded
//! to nearest), a rate one LSB (two values rounded).

use crate::command::profile::CommandProfile;
use crate::config::EcuAddresses;
use crate::safety::gate::{GEAR_STEP_MIN_INTERVAL_S, Limits};
use dbc::drivetrain::DrivetrainTable;
use dbc::j1939::{GLOBAL, J1939Id, NULL_ADDRESS, PGN_ADDRESS_CLAIMED, PGN_REQUEST};
use dbc::messages::{Acknowledgment, Agsc, Mssc, Request, Tc1, Tsc1};
use dbc::{DbcError, Frame, Sig, tsc1_checksum};
use std::fmt;

/// TSC1 requested speed resolution (SPN 898), rpm.
pub const RPM_LSB: f64 = 0.125;
/// AGSC commanded curvature resolution (ISO 11783-7: 0.25 km^-1), 1/m.
pub const CURVATURE_LSB_PER_M: f64 = 0.000_25;
/// MSSC speed resolution (SPN 7103: 0.001 m/s), m/s.
pub const SPEED_LSB_MPS: f64 = 0.001;
/// At or below this wheel speed the tractor stands still (the gate's shift rule too), m/s.
pub const STANDSTILL_MPS: f64 = 0.05;
/// Acknowledgment control byte of a NACK (J1939-21 Table 8).
const CONTROL_NACK: f64 = 1.0;
/// Float slack of the comparisons (not a tolerance of the limits).
const EPS: f64 = 1e-9;

/// Whether the gate is engaged, and which engagement (the gate's count of engagements): a new
/// engagement starts the rate limits afresh, as the gate does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EngagedState {
    /// Silent or released: only release frames and network management pass.
    NotEngaged,
    /// Engaged: commands pass within the limits.
    Engaged {
        /// The gate's engagement count.
        engagement: u64,
    },
}

/// What the check needs besides the frame: the gate's state, our address, the measured motion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TxContext {
    /// The gate's state.
    pub engaged: EngagedState,
    /// Our claimed source address (none: only network management passes).
    pub address: Option<u8>,
    /// Measured wheel-based speed, m/s (direction changes only at standstill).
    pub speed_mps: Option<f64>,
    /// The gear the transmission reports (the first gear step of an engagement starts there).
    pub current_gear: Option<i32>,
}

/// Direction of travel a command asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// Forward.
    Forward,
    /// Reverse.
    Reverse,
}

impl fmt::Display for Direction {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Direction::Forward => "forward",
            Direction::Reverse => "reverse",
        })
    }
}

/// A frame the transmit check refused, naming the check and the values.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TxViolation {
    /// Not a network-management frame of ours and not on the whitelist of our address.
    #[error("identifier 0x{id:08X} not on the whitelist (our address {})", fmt_address(*address))]
    NotWhitelisted {
        /// The identifier.
        id: u32,
        /// Our address when it was refused.
        address: Option<u8>,
    },
    /// A network-management frame that is not ours to send.
    #[error("network management PGN {pgn}: {why}")]
    NetworkManagement {
        /// Its PGN.
        pgn: u32,
        /// What is wrong.
        why: &'static str,
    },
    /// A whitelisted identifier whose bytes do not decode.
    #[error("{message} does not decode: {error}")]
    Undecodable {
        /// Message name.
        message: &'static str,
        /// The codec's error.
        error: DbcError,
    },
    /// A command (not a release) while the gate is not engaged.
    #[error("{message} (PGN {pgn}) command while not engaged")]
    NotEngaged {
        /// Message name.
        message: &'static str,
        /// Its PGN.
        pgn: u32,
    },
    /// A field holds a value that is neither a command nor a release.
    #[error("{message}.{signal} = {value:?}: neither a command nor a release")]
    Field {
        /// Message name.
        message: &'static str,
        /// Signal name.
        signal: &'static str,
        /// The decoded value.
        value: Sig,
    },
    /// TSC1 checksum (SPN 4207) does not match bytes 1-7, the counter and the identifier.
    #[error("TSC1 checksum {got}, want {want}")]
    Tsc1Checksum {
        /// Checksum in the frame.
        got: u8,
        /// Checksum of the frame's bytes.
        want: u8,
    },
    /// TSC1 message counter (SPN 4206) does not follow the last one sent.
    #[error("TSC1 counter {got}, want {want}")]
    Tsc1Counter {
        /// Counter in the frame.
        got: u8,
        /// The counter after the last TSC1 sent.
        want: u8,
    },
    /// Engine speed request outside [idle, rated].
    #[error("engine speed request {rpm} rpm outside [{min}, {max}]")]
    RpmRange {
        /// Requested, rpm.
        rpm: f64,
        /// Idle, rpm.
        min: f64,
        /// Rated, rpm.
        max: f64,
    },
    /// Engine speed request changed faster than the rate limit.
    #[error("engine speed request {from} -> {to} rpm in {dt_s:.3} s, limit {limit_per_s} rpm/s")]
    RpmRate {
        /// Last sent, rpm.
        from: f64,
        /// This frame, rpm.
        to: f64,
        /// Since the last, s.
        dt_s: f64,
        /// The limit, rpm/s.
        limit_per_s: f64,
    },
    /// Requested gear outside 0 (neutral) ..= the highest gear.
    #[error("requested gear {gear} outside [0, {max}]")]
    GearRange {
        /// Requested gear.
        gear: i32,
        /// Highest gear.
        max: i32,
    },
    /// Requested gear more than one step from the last requested (or the reported) gear.
    #[error("requested gear {from} -> {to}: more than one step")]
    GearStep {
        /// Last requested (or reported) gear.
        from: i32,
        /// This frame's gear.
        to: i32,
    },
    /// A change of direction while the tractor moves (or its speed is unknown).
    #[error("direction {from} -> {to} at wheel speed {}", fmt_speed(*speed_mps))]
    DirectionChange {
        /// Last direction commanded.
        from: Direction,
        /// This frame's.
        to: Direction,
        /// Measured speed, m/s.
        speed_mps: Option<f64>,
    },
    /// Commanded curvature beyond the steering limit.
    #[error("curvature {curvature_per_m:.5} 1/m beyond +-{max:.5} 1/m")]
    CurvatureRange {
        /// Commanded, 1/m.
        curvature_per_m: f64,
        /// The limit, 1/m.
        max: f64,
    },
    /// Commanded curvature changed faster than the rate limit.
    #[error("curvature {from:.5} -> {to:.5} 1/m in {dt_s:.3} s, limit {limit_per_s} 1/m/s")]
    CurvatureRate {
        /// Last sent, 1/m.
        from: f64,
        /// This frame, 1/m.
        to: f64,
        /// Since the last, s.
        dt_s: f64,
        /// The limit, 1/m/s.
        limit_per_s: f64,
    },
    /// MSSC speed (setpoint or limit) beyond the drivetrain's top speed.
    #[error("MSSC speed {speed_mps:.3} m/s outside [0, {max:.3}]")]
    SpeedRange {
        /// Commanded, m/s.
        speed_mps: f64,
        /// Top speed, m/s.
        max: f64,
    },
    /// MSSC setpoint changed faster than the gate's rpm rate and gear steps allow.
    #[error("MSSC speed {from:.3} -> {to:.3} m/s in {dt_s:.3} s, at most {max_change:.3} m/s")]
    SpeedRate {
        /// Last sent, m/s.
        from: f64,
        /// This frame, m/s.
        to: f64,
        /// Since the last, s.
        dt_s: f64,
        /// Largest change allowed over `dt_s`, m/s.
        max_change: f64,
    },
}

fn fmt_address(a: Option<u8>) -> String {
    a.map_or_else(|| "none".to_owned(), |a| format!("0x{a:02X}"))
}

fn fmt_speed(v: Option<f64>) -> String {
    v.map_or_else(|| "unknown".to_owned(), |v| format!("{v:.3} m/s"))
}

impl TxViolation {
    /// The short name of the check that failed (for counters and logs).
    pub fn check(&self) -> &'static str {
        match self {
            TxViolation::NotWhitelisted { .. } => "whitelist",
            TxViolation::NetworkManagement { .. } => "network_management",
            TxViolation::Undecodable { .. } => "decode",
            TxViolation::NotEngaged { .. } => "engaged",
            TxViolation::Field { .. } => "field",
            TxViolation::Tsc1Checksum { .. } => "tsc1_checksum",
            TxViolation::Tsc1Counter { .. } => "tsc1_counter",
            TxViolation::RpmRange { .. } => "rpm_range",
            TxViolation::RpmRate { .. } => "rpm_rate",
            TxViolation::GearRange { .. } => "gear_range",
            TxViolation::GearStep { .. } => "gear_step",
            TxViolation::DirectionChange { .. } => "direction",
            TxViolation::CurvatureRange { .. } => "curvature_range",
            TxViolation::CurvatureRate { .. } => "curvature_rate",
            TxViolation::SpeedRange { .. } => "speed_range",
            TxViolation::SpeedRate { .. } => "speed_rate",
        }
    }
}

/// Counters of the check.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TxCounts {
    /// Frames passed.
    pub passed: u64,
    /// Frames refused.
    pub refused: u64,
}

/// The transmit check and the last values it let through.
#[derive(Debug, Clone)]
pub struct TxCheck {
    limits: Limits,
    profile: CommandProfile,
    ecus: EcuAddresses,
    name: [u8; 8],
    /// MSSC: top speed of the drivetrain table, m/s.
    max_speed_mps: f64,
    /// MSSC: largest ground-speed change of one gear step (at rated rpm), m/s.
    gear_step_mps: f64,
    /// MSSC: largest ground-speed change per rpm of any gear, m/s per rpm.
    speed_per_rpm: f64,
    engagement: Option<u64>,
    tsc1_counter: Option<u8>,
    /// Last engine speed request in control and when (none after a release).
    rpm: Option<(f64, f64)>,
    /// Last requested gear in control (none after a release: the reported gear instead).
    gear: Option<i32>,
    /// Last commanded curvature (a release commands 0) and when it was sent.
    curvature: (f64, Option<f64>),
    /// Last MSSC setpoint in control and when (none after a release).
    speed: Option<(f64, f64)>,
    direction: Option<Direction>,
    counts: TxCounts,
    last_violation: Option<TxViolation>,
}

impl TxCheck {
    /// A check for `profile` with the gate's `limits`, the ECUs we command, our J1939 `name`
    /// (its 8 bytes as in Address Claimed) and the drivetrain `table` (MSSC speeds).
    pub fn new(
        limits: Limits,
        profile: CommandProfile,
        ecus: EcuAddresses,
        name: [u8; 8],
        table: &DrivetrainTable,
    ) -> Self {
        let rated = table.rated_rpm();
        let mut previous = 0.0;
        let (mut step, mut per_rpm) = (0.0_f64, 0.0_f64);
        for &v in table.speed_at_rated_mps() {
            step = step.max(v - previous);
            per_rpm = per_rpm.max(v / rated);
            previous = v;
        }
        let max_gear = limits.max_gear.min(table.gears());
        Self {
            limits,
            profile,
            ecus,
            name,
            max_speed_mps: table.speed(limits.max_rpm, max_gear),
            gear_step_mps: step,
            speed_per_rpm: per_rpm,
            engagement: None,
            tsc1_counter: None,
            rpm: None,
            gear: None,
            curvature: (0.0, None),
            speed: None,
            direction: None,
            counts: TxCounts::default(),
            last_violation: None,
        }
    }

    /// Counters.
    pub fn counts(&self) -> TxCounts {
        self.counts
    }

    /// The last refusal, if any.
    pub fn last_violation(&self) -> Option<&TxViolation> {
        self.last_violation.as_ref()
    }

    /// Judge `frame`, about to be sent at `now_s`. `Ok`: send it (and it is now the last
    /// sent); `Err`: do not send it.
    pub fn check(&mut self, frame: &Frame, now_s: f64, ctx: &TxContext) -> Result<(), TxViolation> {
        let r = self.judge(frame, now_s, ctx);
        match &r {
            Ok(()) => self.counts.passed += 1,
            Err(v) => {
                self.counts.refused += 1;
                self.last_violation = Some(v.clone());
            }
        }
        r
    }

    fn judge(&mut self, frame: &Frame, now: f64, ctx: &TxContext) -> Result<(), TxViolation> {
        let id = frame.id();
        if !frame.is_extended() {
            return Err(TxViolation::NotWhitelisted {
                id,
                address: ctx.address,
            });
        }
        let j = J1939Id::from_raw(id);
        if let Some(r) = self.network_management(frame, &j, ctx) {
            return r;
        }
        let listed = ctx.address.is_some_and(|sa| {
            self.profile
                .whitelist_ids(sa, &self.ecus)
                .as_slice()
                .contains(&id)
        });
        if !listed {
            return Err(TxViolation::NotWhitelisted {
                id,
                address: ctx.address,
            });
        }
        if let EngagedState::Engaged { engagement } = ctx.engaged
            && self.engagement != Some(engagement)
        {
            // A new engagement: the gate starts its limits afresh (rpm and gear from the
            // engine and transmission, curvature from the released 0).
            self.engagement = Some(engagement);
            self.rpm = None;
            self.gear = None;
            self.speed = None;
            self.curvature.0 = 0.0;
        }
        match j.pgn {
            Tsc1::PGN => self.tsc1(frame, now, ctx),
            Tc1::PGN => self.tc1(frame, ctx),
            Agsc::PGN => self.agsc(frame, now, ctx),
            Mssc::PGN => self.mssc(frame, now, ctx),
            // A whitelisted identifier of no command message: the whitelist and this match
            // disagree, which only a new profile could cause.
            _ => Err(TxViolation::NotWhitelisted {
                id,
                address: ctx.address,
            }),
        }
    }

    /// `Some` for a network-management PGN: passed or refused by its own rule.
    fn network_management(
        &self,
        frame: &Frame,
        j: &J1939Id,
        ctx: &TxContext,
    ) -> Option<Result<(), TxViolation>> {
        let pgn = j.pgn;
        let refuse = |why| Some(Err(TxViolation::NetworkManagement { pgn, why }));
        let to_global = j.destination == Some(GLOBAL);
        match pgn {
            PGN_ADDRESS_CLAIMED => {
                if !to_global {
                    refuse("address claim not to global")
                } else if frame.data() != &self.name[..] {
                    refuse("address claim with a NAME not ours")
                } else {
                    Some(Ok(()))
                }
            }
            PGN_REQUEST => {
                let asks_claims = Request::from_frame(frame)
                    .is_ok_and(|r| r.requested_pgn == Sig::Value(f64::from(PGN_ADDRESS_CLAIMED)));
                if !to_global || !asks_claims {
                    refuse("only the request for address claimed, to global")
                } else if j.source != NULL_ADDRESS && Some(j.source) != ctx.address {
                    refuse("request from an address not ours")
                } else {
                    Some(Ok(()))
                }
            }
            Acknowledgment::PGN => {
                let nack = Acknowledgment::from_frame(frame)
                    .is_ok_and(|a| a.control_byte == Sig::Value(CONTROL_NACK));
                if !to_global || !nack {
                    refuse("only a NACK, to global")
                } else if Some(j.source) != ctx.address {
                    refuse("NACK from an address not ours")
                } else {
                    Some(Ok(()))
                }
            }
            _ => None,
        }
    }

    fn engaged(ctx: &TxContext, message: &'static str, pgn: u32) -> Result<(), TxViolation> {
        match ctx.engaged {
            EngagedState::Engaged { .. } => Ok(()),
            EngagedState::NotEngaged => Err(TxViolation::NotEngaged { message, pgn }),
        }
    }

    fn tsc1(&mut self, frame: &Frame, now: f64, ctx: &TxContext) -> Result<(), TxViolation> {
        let m = Tsc1::from_frame(frame).map_err(|error| TxViolation::Undecodable {
            message: Tsc1::NAME,
            error,
        })?;
        let byte8 = frame.data().get(7).copied().unwrap_or(0);
        let counter = byte8 & 0x0F;
        if m.override_ctrl_mode == Tsc1::OVERRIDE_CTRL_MODE_OVERRIDE_DISABLED {
            // Release: always passes; the counter runs on through it.
            self.tsc1_counter = Some(counter & 0x07);
            self.rpm = None;
            return Ok(());
        }
        Self::engaged(ctx, Tsc1::NAME, Tsc1::PGN)?;
        let got = byte8 >> 4;
        let want =
            tsc1_checksum::checksum(frame.id(), frame.data().get(..7).unwrap_or(&[]), counter);
        if got != want {
            return Err(TxViolation::Tsc1Checksum { got, want });
        }
        if let Some(last) = self.tsc1_counter {
            let want = tsc1_checksum::next_counter(last);
            if counter != want {
                return Err(TxViolation::Tsc1Counter { got: counter, want });
            }
        } else if counter > 7 {
            return Err(TxViolation::Tsc1Counter {
                got: counter,
                want: counter & 0x07,
            });
        }
        if m.override_ctrl_mode != Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL {
            return Err(TxViolation::Field {
                message: Tsc1::NAME,
                signal: "OverrideCtrlMode",
                value: m.override_ctrl_mode,
            });
        }
        let Sig::Value(rpm) = m.req_speed else {
            return Err(TxViolation::Field {
                message: Tsc1::NAME,
                signal: "ReqSpeed",
                value: m.req_speed,
            });
        };
        let l = self.limits;
        let half = RPM_LSB / 2.0 + EPS;
        if rpm < l.min_rpm - half || rpm > l.max_rpm + half {
            return Err(TxViolation::RpmRange {
                rpm,
                min: l.min_rpm,
                max: l.max_rpm,
            });
        }
        if let Some((from, t0)) = self.rpm {
            let dt_s = (now - t0).max(0.0);
            if (rpm - from).abs() > l.rpm_rate * dt_s + RPM_LSB + EPS {
                return Err(TxViolation::RpmRate {
                    from,
                    to: rpm,
                    dt_s,
                    limit_per_s: l.rpm_rate,
                });
            }
        }
        self.tsc1_counter = Some(counter);
        self.rpm = Some((rpm, now));
        Ok(())
    }

    fn check_direction(
        &mut self,
        to: Option<Direction>,
        ctx: &TxContext,
    ) -> Result<(), TxViolation> {
        let Some(to) = to else { return Ok(()) };
        if let Some(from) = self.direction
            && from != to
            && !ctx.speed_mps.is_some_and(|v| v.abs() <= STANDSTILL_MPS)
        {
            return Err(TxViolation::DirectionChange {
                from,
                to,
                speed_mps: ctx.speed_mps,
            });
        }
        Ok(())
    }

    fn tc1(&mut self, frame: &Frame, ctx: &TxContext) -> Result<(), TxViolation> {
        let m = Tc1::from_frame(frame).map_err(|error| TxViolation::Undecodable {
            message: Tc1::NAME,
            error,
        })?;
        if m.req_gear == Sig::Value(0.0)
            && m.disengage_driveline_req == Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE
        {
            // Release: neutral, driveline disengaged.
            self.gear = None;
            return Ok(());
        }
        Self::engaged(ctx, Tc1::NAME, Tc1::PGN)?;
        let Sig::Value(g) = m.req_gear else {
            return Err(TxViolation::Field {
                message: Tc1::NAME,
                signal: "ReqGear",
                value: m.req_gear,
            });
        };
        let gear = g.round() as i32;
        let direction = match gear {
            0 => None,
            g if g > 0 => Some(Direction::Forward),
            _ => Some(Direction::Reverse),
        };
        self.check_direction(direction, ctx)?;
        let max = self.limits.max_gear;
        if !(0..=max).contains(&gear) {
            return Err(TxViolation::GearRange { gear, max });
        }
        // After a release: one step from the reported gear, clamped as the gate clamps it.
        let from = self
            .gear
            .unwrap_or_else(|| ctx.current_gear.unwrap_or(0).clamp(0, max));
        if (gear - from).abs() > 1 {
            return Err(TxViolation::GearStep { from, to: gear });
        }
        self.gear = Some(gear);
        if direction.is_some() {
            self.direction = direction;
        }
        Ok(())
    }

    fn agsc(&mut self, frame: &Frame, now: f64, ctx: &TxContext) -> Result<(), TxViolation> {
        let m = Agsc::from_frame(frame).map_err(|error| TxViolation::Undecodable {
            message: Agsc::NAME,
            error,
        })?;
        if m.curvature_cmd_status == Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER
            && m.commanded_curvature == Sig::Value(0.0)
        {
            // Release: not steering, straight.
            self.curvature = (0.0, Some(now));
            return Ok(());
        }
        Self::engaged(ctx, Agsc::NAME, Agsc::PGN)?;
        if m.curvature_cmd_status != Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER {
            return Err(TxViolation::Field {
                message: Agsc::NAME,
                signal: "CurvatureCmdStatus",
                value: m.curvature_cmd_status,
            });
        }
        let Sig::Value(km) = m.commanded_curvature else {
            return Err(TxViolation::Field {
                message: Agsc::NAME,
                signal: "CommandedCurvature",
                value: m.commanded_curvature,
            });
        };
        let k = km / 1000.0;
        let l = self.limits;
        if k.abs() > l.max_curvature + CURVATURE_LSB_PER_M / 2.0 + EPS {
            return Err(TxViolation::CurvatureRange {
                curvature_per_m: k,
                max: l.max_curvature,
            });
        }
        if let (from, Some(t0)) = self.curvature {
            let dt_s = (now - t0).max(0.0);
            if (k - from).abs() > l.curvature_rate * dt_s + CURVATURE_LSB_PER_M + EPS {
                return Err(TxViolation::CurvatureRate {
                    from,
                    to: k,
                    dt_s,
                    limit_per_s: l.curvature_rate,
                });
            }
        }
        self.curvature = (k, Some(now));
        Ok(())
    }

    fn mssc(&mut self, frame: &Frame, now: f64, ctx: &TxContext) -> Result<(), TxViolation> {
        let m = Mssc::from_frame(frame).map_err(|error| TxViolation::Undecodable {
            message: Mssc::NAME,
            error,
        })?;
        if m.speed_setpoint_cmd == Sig::Value(0.0) && m.speed_setpoint_limit == Sig::Value(0.0) {
            // Release: zero speed (the tractor ECU's neutral).
            self.speed = None;
            return Ok(());
        }
        Self::engaged(ctx, Mssc::NAME, Mssc::PGN)?;
        let direction = if m.direction_cmd == Mssc::DIRECTION_CMD_FORWARD {
            Direction::Forward
        } else if m.direction_cmd == Mssc::DIRECTION_CMD_REVERSE {
            Direction::Reverse
        } else {
            return Err(TxViolation::Field {
                message: Mssc::NAME,
                signal: "DirectionCmd",
                value: m.direction_cmd,
            });
        };
        self.check_direction(Some(direction), ctx)?;
        let half = SPEED_LSB_MPS / 2.0 + EPS;
        let mut v = 0.0;
        for (signal, s) in [
            ("SpeedSetpointLimit", m.speed_setpoint_limit),
            ("SpeedSetpointCmd", m.speed_setpoint_cmd),
        ] {
            let Sig::Value(x) = s else {
                return Err(TxViolation::Field {
                    message: Mssc::NAME,
                    signal,
                    value: s,
                });
            };
            if x > self.max_speed_mps + half {
                return Err(TxViolation::SpeedRange {
                    speed_mps: x,
                    max: self.max_speed_mps,
                });
            }
            v = x;
        }
        if let Some((from, t0)) = self.speed {
            let dt_s = (now - t0).max(0.0);
            // Gear steps at most every GEAR_STEP_MIN_INTERVAL_S, and the rpm rate in between.
            let steps = (dt_s / GEAR_STEP_MIN_INTERVAL_S - EPS).ceil().max(1.0);
            let max_change = steps * self.gear_step_mps
                + self.speed_per_rpm * self.limits.rpm_rate * dt_s
                + SPEED_LSB_MPS
                + EPS;
            if (v - from).abs() > max_change {
                return Err(TxViolation::SpeedRate {
                    from,
                    to: v,
                    dt_s,
                    max_change,
                });
            }
        }
        self.speed = Some((v, now));
        self.direction = Some(direction);
        Ok(())
    }
}

#[cfg(test)]
#[path = "tx_check_tests.rs"]
mod tests;
