//! The tractor ECU (ISO 11783-9 TECU, class 3): it takes the Machine Selected Speed Command
//! (MSSC, PGN 64835, ISO 11783-7) from an implement or guidance system, picks engine speed and
//! gear itself through the drivetrain look-up table, and answers with Machine Selected Speed
//! (MSS, PGN 61474) every 100 ms: speed, distance, direction, source, exit/reason code.
//!
//! A command stream older than MSSC's stale timeout (3 periods, `StaleTimeoutMs` in the DBC)
//! drops to zero speed (neutral at idle) and the exit/reason code says "remote command
//! timeout" (SPN 5818). The tractor has no reverse gears: a reverse command is realised as
//! zero speed with "remote command out of range".

use crate::tractor::TractorState;
use dbc::drivetrain::{DrivetrainTable, Setting};
use dbc::j1939::J1939Id;
use dbc::messages::{Mss, Mssc};
use dbc::{DbcError, Frame, Sig};

/// ISO 11783-5 / J1939 preferred address of the tractor ECU.
pub const TECU_ADDRESS: u8 = 0xF0;

/// The tractor ECU's MSSC state.
#[derive(Debug, Clone)]
pub struct TractorEcu {
    setpoint_mps: f64,
    at: Option<f64>,
    stale: bool,
    commander: Option<u8>,
    exit_reason: Sig,
}

impl Default for TractorEcu {
    fn default() -> Self {
        Self::new()
    }
}

impl TractorEcu {
    /// A TECU that has not been commanded.
    pub fn new() -> Self {
        Self {
            setpoint_mps: 0.0,
            at: None,
            stale: false,
            commander: None,
            exit_reason: Mss::EXIT_REASON_CODE_NO_REASON_ALL_CLEAR,
        }
    }

    /// Take a Machine Selected Speed Command. The setpoint is limited by the command's own
    /// setpoint limit (SPN 4311); not forward, or no setpoint, means zero speed.
    ///
    /// # Errors
    /// The frame does not decode as MSSC (wrong length or PGN); nothing is applied.
    pub fn on_mssc(&mut self, frame: &Frame, t: f64) -> Result<f64, DbcError> {
        let m = Mssc::from_frame(frame)?;
        let forward = m.direction_cmd == Mssc::DIRECTION_CMD_FORWARD;
        let mut v = match m.speed_setpoint_cmd {
            Sig::Value(v) if forward => v,
            _ => 0.0,
        };
        if let Sig::Value(limit) = m.speed_setpoint_limit {
            v = v.min(limit);
        }
        self.exit_reason = if m.direction_cmd == Mssc::DIRECTION_CMD_REVERSE {
            Mss::EXIT_REASON_CODE_REMOTE_COMMAND_OUT_OF_RANGE
        } else {
            Mss::EXIT_REASON_CODE_NO_REASON_ALL_CLEAR
        };
        self.setpoint_mps = v.max(0.0);
        self.at = Some(t);
        self.stale = false;
        self.commander = Some(J1939Id::from_raw(frame.id()).source);
        Ok(self.setpoint_mps)
    }

    /// The speed setpoint in force at `t` (`None` before the first command and once stale),
    /// and whether the stream went stale just now (reported once).
    pub fn command(&mut self, t: f64) -> (Option<f64>, bool) {
        let timeout = f64::from(Mssc::STALE_MS) / 1000.0;
        match self.at {
            Some(at) if t - at <= timeout + 1e-9 => (Some(self.setpoint_mps), false),
            Some(_) => {
                let newly = !self.stale;
                self.stale = true;
                self.exit_reason = Mss::EXIT_REASON_CODE_REMOTE_COMMAND_TIMEOUT;
                (None, newly)
            }
            None => (None, false),
        }
    }

    /// Source address of the last accepted command.
    pub fn commander(&self) -> Option<u8> {
        self.commander
    }

    /// Engine speed and gear for `setpoint_mps` from `current_gear`: the same drivetrain
    /// look-up table the gateway uses in the direct profile, one gear step at a time.
    pub fn realise(table: &DrivetrainTable, setpoint_mps: f64, current_gear: i32) -> Setting {
        table.nearest_reachable(setpoint_mps, current_gear)
    }

    /// The Machine Selected Speed answer for the tractor's state (wheel-based source).
    pub fn answer(&self, s: &TractorState) -> Mss {
        Mss {
            machine_selected_speed: Sig::Value(s.speed_mps.abs().min(64.255)),
            machine_selected_distance: Sig::Value((s.distance_m.abs() % 4_211_081.0).max(0.0)),
            exit_reason_code: self.exit_reason,
            direction: if s.speed_mps < 0.0 {
                Mss::DIRECTION_REVERSE
            } else {
                Mss::DIRECTION_FORWARD
            },
            speed_source: Mss::SPEED_SOURCE_WHEEL_BASED,
            limit_status: Mss::LIMIT_STATUS_NOT_LIMITED,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;
    use dbc::profile::TractorProfile;

    fn mssc(v: Sig, limit: Sig, dir: Sig, sa: u8) -> Frame {
        Mssc {
            speed_setpoint_cmd: v,
            speed_setpoint_limit: limit,
            direction_cmd: dir,
        }
        .to_frame(sa, 0xFF)
        .unwrap()
    }

    #[test]
    fn setpoint_limit_direction_and_timeout() {
        let mut te = TractorEcu::new();
        assert_eq!(te.command(0.0), (None, false));
        let f = mssc(
            Sig::Value(1.2),
            Sig::Value(1.0),
            Mssc::DIRECTION_CMD_FORWARD,
            0x80,
        );
        assert_eq!(f.id(), 0x0CFD_4380);
        assert!((te.on_mssc(&f, 1.0).unwrap() - 1.0).abs() < 1e-9);
        assert_eq!(te.commander(), Some(0x80));
        assert!(te.command(1.3).0.is_some_and(|v| (v - 1.0).abs() < 1e-9));
        // 300 ms after the last command: stale once, then zero speed with the timeout code.
        assert_eq!(te.command(1.31), (None, true));
        assert_eq!(te.command(1.5), (None, false));
        let s = TractorProfile::default_profile().unwrap();
        let st = crate::tractor::Tractor::new(s).state();
        assert_eq!(
            te.answer(&st).exit_reason_code,
            Mss::EXIT_REASON_CODE_REMOTE_COMMAND_TIMEOUT
        );
        // Reverse: zero speed, out of range.
        let r = mssc(
            Sig::Value(1.0),
            Sig::NotAvailable,
            Mssc::DIRECTION_CMD_REVERSE,
            0x81,
        );
        assert_eq!(te.on_mssc(&r, 2.0).unwrap(), 0.0);
        assert_eq!(
            te.answer(&st).exit_reason_code,
            Mss::EXIT_REASON_CODE_REMOTE_COMMAND_OUT_OF_RANGE
        );
        // A short frame is rejected whole.
        let short = Frame::extended(0x0CFD_4380, &[0, 0, 0]).unwrap();
        assert!(te.on_mssc(&short, 2.1).is_err());
        assert_eq!(te.commander(), Some(0x81));
    }

    #[test]
    fn realises_speed_through_the_lookup_table() {
        let p = TractorProfile::default_profile().unwrap();
        let table = &p.drivetrain;
        // A table speed is met exactly: gear 3 at 1500 rpm (1.19 * 1500 / 2600).
        let v = table.speed(1500.0, 3);
        let s = TractorEcu::realise(table, v, 3);
        assert_eq!((s.rpm, s.gear), (1500.0, 3));
        // Zero speed is neutral at idle.
        let z = TractorEcu::realise(table, 0.0, 3);
        assert_eq!((z.rpm, z.gear), (800.0, 0));
    }
}
