//! What goes on the bus: the whitelist of our command identifiers, the command frames of the
//! configured command profile when due ([`crate::command_profile`]: TSC1 / TC1 / guidance at
//! 10 / 50 / 100 ms, or MSSC / guidance at 100 ms), the release frames at shutdown, and the
//! bookkeeping of frames handed to the bus (counted, their echoes awaited).

use super::{Mode, Slave};
use crate::counters::LogKind;
use crate::safety_gate::{Command, GateState, Reason, StopCause};
use dbc::Frame;
impl Slave {
    /// Make the gate's whitelist that of our current address (none without one); replaced
    /// only when it changes, so the per-period call allocates nothing.
    pub(super) fn refresh_whitelist(&mut self) {
        let ids = self
            .claimer
            .address()
            .map(|sa| self.cfg.command_profile.whitelist_ids(sa, &self.cfg.ecus));
        let wanted = ids.as_ref().map_or(&[][..], |w| w.as_slice());
        if self.gate.whitelist() != wanted {
            self.gate.set_whitelist(wanted.to_vec());
        }
    }

    /// Start the address claim (J1939-81): the first frames to send.
    pub fn start(&mut self, t: f64) -> Vec<Frame> {
        let out = self.claimer.start(t);
        self.observe_claim(t);
        self.sent(&out, t);
        out
    }

    /// Tell the operator about a change of our address (info; cannot-claim as an error).
    pub(super) fn observe_claim(&mut self, t: f64) {
        let c = &self.claimer;
        if let Some(e) = self.claim_log.observe(c.state(), |a| c.claimed_by(a)) {
            e.log(&c.name(), t);
            if self.claim_events.len() >= 64 {
                self.claim_events.remove(0);
            }
            self.claim_events.push(e);
        }
    }

    /// Count frames handed to the bus and await their echoes.
    pub(super) fn sent(&mut self, out: &[Frame], t: f64) {
        self.counts.frames_out += out.len() as u64;
        let pgns = self.cfg.command_profile.command_pgns();
        for f in out {
            let command = f.is_extended() && pgns.contains(&dbc::j1939::pgn_of(f.id()));
            self.confirmation.on_sent(f, t, command);
        }
    }

    pub(super) fn emit(&mut self, cmd: Command, t: f64, out: &mut Vec<Frame>) {
        let Some(sa) = self.claimer.address() else {
            return;
        };
        let frames = self
            .emitter
            .frames(cmd, t, sa, &self.cfg.ecus, &self.profile.drivetrain);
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
    /// tractor and its claim stands, one round of release frames now — j1939-direct: TSC1
    /// override disabled, TC1 neutral with the driveline disengaged; isobus-tecu: MSSC zero
    /// speed; both: AGSC not intended to steer with curvature 0. Nothing else is to be sent
    /// after them (address-claim answers excepted).
    pub fn shutdown(&mut self, t: f64, cause: StopCause) -> Vec<Frame> {
        // Counted by reason like every other disengagement (the exit summary's link line).
        self.disengage(t, Reason::Shutdown(cause));
        self.mode = Mode::Idle;
        let mut out = Vec::new();
        if *self.gate.state() == GateState::Silent || !self.claimer.may_transmit(t) {
            return out;
        }
        self.emitter.all_due_at(t);
        self.last_cmd = Command::Release;
        self.emit(Command::Release, t, &mut out);
        self.sent(&out, t);
        out
    }
}
