//! What this slave tells the fleet: its state `V` (id, pose, speed, operation, gate) every
//! `link.slave_state_period_s` (2 Hz), signed like its replies, so that the master and every
//! other slave know where it is.

use super::{Mode, ReplySigner, Slave};
use crate::control::intent::WAY_SPACING_M;
use crate::link::{Datagram, GateWord, LinkMessage, VehicleMode, WAY_AHEAD_POINTS, WayAhead};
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
            way: self.way_ahead(),
        })
    }

    /// The way ahead we tell the fleet (issue 24, `control::intent`): while engaged on GOTO,
    /// the points of our path [`WAY_SPACING_M`] apart from where we are on it, as offsets
    /// from our position; `None` otherwise, or if one would not fit the wire's range.
    fn way_ahead(&self) -> Option<WayAhead> {
        let (Mode::Goto(g), GateState::Engaged, Some(p)) =
            (&self.mode, self.gate.state(), self.pose())
        else {
            return None;
        };
        let path = g.path();
        let mut way = [[0.0; 2]; WAY_AHEAD_POINTS];
        for (k, slot) in way.iter_mut().enumerate() {
            let q = path.point_at(path.cursor_s() + (k + 1) as f64 * WAY_SPACING_M);
            let (e, n) = (q.x - p.x, q.y - p.y);
            if !(e.abs() <= 99.9 && n.abs() <= 99.9) {
                return None;
            }
            *slot = [e, n];
        }
        Some(WayAhead(way))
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
