//! What goes on the bus: the whitelist of our command identifiers, the TSC1 / TC1 / guidance
//! frames when due (10 / 50 / 100 ms), the release frames at shutdown, and the bookkeeping of
//! frames handed to the bus (counted, their echoes awaited).

use super::{Mode, Slave};
use crate::counters::LogKind;
use crate::safety_gate::{Command, GateState, Reason, StopCause};
use dbc::messages::{Agsc, Tc1, Tsc1};
use dbc::{Frame, Sig, tsc1_checksum};
impl Slave {
    /// The identifiers we may send from `sa`: TSC1 to the engine, TC1 to the transmission,
    /// the guidance command to the steering controller.
    pub(super) fn whitelist_for(&self, sa: u8) -> Vec<u32> {
        let e = &self.cfg.ecus;
        vec![
            dbc::j1939::with_addresses(Tsc1::ID, sa, e.engine),
            dbc::j1939::with_addresses(Tc1::ID, sa, e.transmission),
            dbc::j1939::with_addresses(Agsc::ID, sa, e.steering),
        ]
    }

    pub(super) fn refresh_whitelist(&mut self) {
        let ids = self
            .claimer
            .address()
            .map(|sa| self.whitelist_for(sa))
            .unwrap_or_default();
        self.gate.set_whitelist(ids);
    }

    /// Start the address claim (J1939-81): the first frames to send.
    pub fn start(&mut self, t: f64) -> Vec<Frame> {
        let out = self.claimer.start(t);
        self.sent(&out, t);
        out
    }

    /// Count frames handed to the bus and await their echoes.
    pub(super) fn sent(&mut self, out: &[Frame], t: f64) {
        self.counts.frames_out += out.len() as u64;
        for f in out {
            let command = f.is_extended()
                && matches!(dbc::j1939::pgn_of(f.id()), Tsc1::PGN | Tc1::PGN | Agsc::PGN);
            self.confirmation.on_sent(f, t, command);
        }
    }

    pub(super) fn due(next: &mut f64, t: f64, period: f64) -> bool {
        if t + 1e-9 >= *next {
            *next += period;
            // Late by a period or more: restart the period from now (same tolerance as above,
            // or a period exactly one late sends twice, 10 ms apart).
            if *next <= t + 1e-9 {
                *next = t + period;
            }
            true
        } else {
            false
        }
    }

    pub(super) fn emit(&mut self, cmd: Command, t: f64, out: &mut Vec<Frame>) {
        let Some(sa) = self.claimer.address() else {
            return;
        };
        let e = self.cfg.ecus;
        let (rpm, gear, kappa, control) = match cmd {
            Command::Control {
                rpm,
                gear,
                curvature_per_m,
            } => (rpm, gear, curvature_per_m, true),
            _ => (self.profile.engine.idle_rpm, 0, 0.0, false),
        };
        let mut frames = Vec::new();
        if Self::due(&mut self.next_tsc1, t, f64::from(Tsc1::CYCLE_MS) / 1000.0) {
            let m = Tsc1 {
                override_ctrl_mode: if control {
                    Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL
                } else {
                    Tsc1::OVERRIDE_CTRL_MODE_OVERRIDE_DISABLED
                },
                req_speed_ctrl_cond: Sig::Value(0.0),
                override_ctrl_mode_priority: Tsc1::OVERRIDE_CTRL_MODE_PRIORITY_MEDIUM,
                req_speed: if control {
                    Sig::Value(rpm)
                } else {
                    Sig::NotAvailable
                },
                req_torque: Sig::NotAvailable,
                transmission_rate: Sig::NotAvailable,
                control_purpose: Sig::Value(0.0),
                msg_counter: Sig::Value(0.0),
                msg_checksum: Sig::Value(0.0),
            };
            frames.push(tsc1_checksum::sealed_frame(
                &m,
                sa,
                e.engine,
                self.tsc1_counter,
            ));
            self.tsc1_counter = tsc1_checksum::next_counter(self.tsc1_counter);
        }
        if Self::due(&mut self.next_tc1, t, f64::from(Tc1::CYCLE_MS) / 1000.0) {
            let m = Tc1 {
                gear_shift_inhibit_req: Tc1::GEAR_SHIFT_INHIBIT_REQ_ALLOWED,
                torq_conv_lockup_disable_req: Sig::NotAvailable,
                disengage_driveline_req: if control {
                    Tc1::DISENGAGE_DRIVELINE_REQ_ALLOW_ENGAGE
                } else {
                    Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE
                },
                reverse_gear_shift_inhibit_req: Sig::Value(1.0),
                req_percent_clutch_slip: Sig::NotAvailable,
                req_gear: Sig::Value(f64::from(gear)),
            };
            frames.push(m.to_frame(sa, e.transmission));
        }
        if Self::due(&mut self.next_agsc, t, f64::from(Agsc::CYCLE_MS) / 1000.0) {
            let m = Agsc {
                commanded_curvature: Sig::Value((kappa * 1000.0).clamp(-8032.0, 8031.75)),
                curvature_cmd_status: if control {
                    Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER
                } else {
                    Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER
                },
            };
            frames.push(m.to_frame(sa, e.steering));
        }
        for f in frames {
            match f {
                Ok(frame) if self.gate.allow(frame.id()) => out.push(frame),
                Ok(frame) => self.rate_limited_warn(
                    t,
                    LogKind::Transmit,
                    &format!("whitelist blocked 0x{:08X}", frame.id()),
                ),
                Err(e) => self.rate_limited_warn(
                    t,
                    LogKind::Transmit,
                    &format!("command not encoded: {e}"),
                ),
            }
        }
    }

    /// The process is stopping (`cause`): disengage, and if this gateway ever commanded the
    /// tractor and its claim stands, one round of release frames now — TSC1 override disabled,
    /// TC1 neutral with the driveline disengaged, AGSC not intended to steer with curvature 0.
    /// Nothing else is to be sent after them (address-claim answers excepted).
    pub fn shutdown(&mut self, t: f64, cause: StopCause) -> Vec<Frame> {
        self.gate.disengage(t, Reason::Shutdown(cause));
        self.mode = Mode::Idle;
        let mut out = Vec::new();
        if *self.gate.state() == GateState::Silent || !self.claimer.may_transmit(t) {
            return out;
        }
        self.next_tsc1 = t;
        self.next_tc1 = t;
        self.next_agsc = t;
        self.last_cmd = Command::Release;
        self.emit(Command::Release, t, &mut out);
        self.sent(&out, t);
        out
    }
}
