//! What goes on the bus: the whitelist of our command identifiers, the command frames of the
//! configured command profile when due ([`crate::command::profile`]: TSC1 / TC1 / guidance at
//! 10 / 50 / 100 ms, or MSSC / guidance at 100 ms), the release frames at shutdown, the
//! transmit check every frame passes last ([`crate::safety::tx_check`]), and the bookkeeping
//! of frames handed to the bus (counted, their echoes awaited).

use super::{Mode, Slave};
use crate::counters::LogKind;
use crate::safety::gate::{Command, GateState, Reason, StopCause};
use crate::safety::{EngagedState, TxContext, TxViolation};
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
        let mut out = self.claimer.start(t);
        self.observe_claim(t);
        self.judge_outbox(&mut out, 0, t);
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

    /// What the transmit check needs to know now.
    fn tx_context(&self) -> TxContext {
        TxContext {
            engaged: if self.gate.is_engaged() {
                EngagedState::Engaged {
                    engagement: self.gate.counts().engaged,
                }
            } else {
                EngagedState::NotEngaged
            },
            address: self.claimer.address(),
            speed_mps: self.feedback.wheel_speed_mps,
            current_gear: self.feedback.current_gear,
        }
    }

    /// The transmit check of `out[first..]`: frames that fail are removed (never sent),
    /// counted and logged. Returns whether a failure disengaged the gate.
    fn judge(&mut self, out: &mut Vec<Frame>, first: usize, t: f64) -> bool {
        let mut tripped = false;
        let mut keep = first;
        for i in first..out.len() {
            let Some(&frame) = out.get(i) else { break };
            let ctx = self.tx_context();
            match self.tx.check(&frame, t, &ctx) {
                Ok(()) => {
                    if let Some(slot) = out.get_mut(keep) {
                        *slot = frame;
                    }
                    keep += 1;
                }
                Err(v) => {
                    self.counts.tx_refused += 1;
                    if matches!(v, TxViolation::NotWhitelisted { .. }) {
                        self.gate.count_blocked();
                    }
                    self.rate_limited_warn_with(t, LogKind::Transmit, || {
                        format!("transmit check refused 0x{:08X}: {v}", frame.id())
                    });
                    if self.gate.is_engaged() {
                        tripped = true;
                        self.disengage(t, Reason::TxCheck(v));
                        self.mode = Mode::Idle;
                    }
                }
            }
        }
        out.truncate(keep);
        tripped
    }

    /// Hand `out[first..]` to the bus: the transmit check, then the bookkeeping. A failure
    /// while engaged puts the release frames out at once (they pass by rule).
    pub(super) fn judge_outbox(&mut self, out: &mut Vec<Frame>, first: usize, t: f64) {
        if self.judge(out, first, t) && self.claimer.may_transmit(t) {
            let from = out.len();
            self.emitter.all_due_at(t);
            self.last_cmd = Command::Release;
            self.emit(Command::Release, t, out);
            self.judge(out, from, t);
        }
        self.sent(out.get(first..).unwrap_or_default(), t);
    }

    /// Count frames handed to the bus and await their echoes.
    fn sent(&mut self, out: &[Frame], t: f64) {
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
                // The whitelist and every value: the transmit check, in `to_bus`.
                Ok(frame) => out.push(frame),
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
        self.judge_outbox(&mut out, 0, t);
        out
    }
}
