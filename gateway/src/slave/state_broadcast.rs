//! What this slave tells the fleet: its state `V` (id, pose, speed, operation, gate) every
//! `link.slave_state_period_s` (2 Hz), signed like its replies, so that the master and every
//! other slave know where it is.

use super::{Mode, ReplySigner, Slave};
use crate::link::{Datagram, GateWord, LinkMessage, VehicleMode};
use crate::safety::gate::GateState;

impl Slave {
    /// Our state as the fleet sees it at `t` (`None` while GNSS gives no pose).
    pub fn state_message(&self, t: f64) -> Option<LinkMessage> {
        let p = self.pose()?;
        let (lat_deg, lon_deg) = self.ltp.to_wgs84(p.x, p.y);
        let mode = match self.mode {
            Mode::Idle => VehicleMode::Idle,
            Mode::Goto(_) => VehicleMode::Goto,
            Mode::Follow { .. } => VehicleMode::Follow,
        };
        let gate = match self.gate.state() {
            GateState::Silent => GateWord::Silent,
            GateState::Engaged => GateWord::Engaged,
            GateState::Disengaged(_) => GateWord::Disengaged,
        };
        Some(LinkMessage::SlaveState {
            id: self.own_id,
            t,
            lat_deg,
            lon_deg,
            heading_deg: p.heading.to_degrees().rem_euclid(360.0) % 360.0,
            speed_mps: self
                .feedback
                .wheel_speed_mps
                .unwrap_or(0.0)
                .clamp(-10.0, 10.0),
            mode,
            gate,
        })
    }

    /// The state datagram to broadcast at `t`, when due (every `link.slave_state_period_s`,
    /// the first at the first call with a pose).
    pub fn state_broadcast(&mut self, t: f64) -> Option<Datagram> {
        if t + 1e-9 < self.next_state_broadcast {
            return None;
        }
        let msg = self.state_message(t)?;
        let period = self.cfg.link.slave_state_period_s;
        self.next_state_broadcast = if self.next_state_broadcast + period > t + 1e-9 {
            self.next_state_broadcast + period
        } else {
            t + period
        };
        match &mut self.signer {
            ReplySigner::Signed(s) => s.sign(&msg).ok(),
            ReplySigner::Plain => msg.format().ok(),
        }
    }
}
