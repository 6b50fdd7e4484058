//! What the link accepts: an authenticated datagram whose stamp is plausible on our clock
//! keeps the master alive; its message then updates a neighbour or starts, stops or answers
//! an operation (paper Table 1). Commands engage only through the gate.

use super::{Mode, ReplySigner, Slave};
use crate::control::{GotoController, MasterStatus, Pose};
use crate::counters::LogKind;
use crate::link::LinkMessage;
use crate::safety_gate::{GateState, Reason};
impl Slave {
    /// A received datagram from the master link. Returns the signed reply to send back.
    pub fn on_datagram(&mut self, bytes: &[u8], t: f64) -> Option<String> {
        let verified = match self.verifier.verify(bytes) {
            Ok(v) => v,
            Err(e) => {
                self.counts.datagrams_rejected += 1;
                self.rate_limited_warn_with(t, LogKind::DatagramRejected, || {
                    format!("dropped datagram: {e}")
                });
                return None;
            }
        };
        // The stamp is the master's clock: far ahead of ours is a wrong (or hostile) clock,
        // far behind is a datagram from before a restart (replayed). Neither keeps us alive.
        let stamp = verified.message.t();
        let lk = &self.cfg.link;
        if stamp - t > lk.max_stamp_ahead_s {
            self.report.stamp_ahead += 1;
            self.counts.datagrams_rejected += 1;
            let text = format!(
                "dropped datagram from {}: stamp {stamp:.3} is {:.3} s ahead of our clock",
                verified.sender,
                stamp - t
            );
            self.rate_limited_warn(t, LogKind::StampAhead, &text);
            return None;
        }
        if t - stamp > lk.max_stamp_age_s {
            self.report.stamp_stale += 1;
            self.counts.datagrams_rejected += 1;
            let text = format!(
                "dropped datagram from {}: stamp {stamp:.3} is {:.3} s old",
                verified.sender,
                t - stamp
            );
            self.rate_limited_warn(t, LogKind::StampStale, &text);
            return None;
        }
        self.counts.datagrams_ok += 1;
        self.last_master_rx = Some(self.last_master_rx.map_or(t, |l| l.max(t)));
        let reply = self.apply(verified.message, t);
        let reply = reply?;
        match &mut self.signer {
            ReplySigner::Signed(s) => s.sign(&reply).ok(),
            ReplySigner::Plain => reply.format().ok(),
        }
    }

    /// The slave's pose in WGS84 for SG and S answers (the field origin while GNSS is absent).
    pub(super) fn situation(&self) -> (f64, f64, f64) {
        match self.pose() {
            Some(p) => {
                let (lat, lon) = self.ltp.to_wgs84(p.x, p.y);
                (lat, lon, p.heading.to_degrees().rem_euclid(360.0) % 360.0)
            }
            None => (self.cfg.origin.lat_deg, self.cfg.origin.lon_deg, 0.0),
        }
    }

    /// Apply one verified message; commands engage through the gate.
    pub(super) fn apply(&mut self, msg: LinkMessage, t: f64) -> Option<LinkMessage> {
        match msg {
            LinkMessage::MasterState {
                t: stamp,
                lat_deg,
                lon_deg,
                heading_deg,
                speed_mps,
            } => {
                let (x, y) = self.ltp.from_wgs84(lat_deg, lon_deg);
                let status = MasterStatus {
                    stamp_t: stamp,
                    pose: Pose {
                        x,
                        y,
                        heading: crate::control::wrap_angle(heading_deg.to_radians()),
                    },
                    speed: speed_mps,
                };
                if let Err(e) = self.neighbours.on_master_status(status, t) {
                    self.rate_limited_warn(
                        t,
                        LogKind::StatusRejected,
                        &format!("master status rejected: {e}"),
                    );
                }
                // After a link timeout the slave tells the master it stands (SS) on each of
                // its statuses; the master re-issues its command, and only that fresh command
                // engages again (never after CS, never by itself).
                matches!(
                    self.gate.state(),
                    GateState::Disengaged(Reason::MasterTimeout { .. })
                )
                .then_some(LinkMessage::StopStatus { t: stamp })
            }
            LinkMessage::GotoCommand {
                t: tm,
                lat_deg,
                lon_deg,
                heading_deg,
            } => {
                let (x, y) = self.ltp.from_wgs84(lat_deg, lon_deg);
                let target = Pose {
                    x,
                    y,
                    heading: crate::control::wrap_angle(heading_deg.to_radians()),
                };
                if let Some(start) = self.pose() {
                    let mut gcfg = self.cfg.goto;
                    gcfg.max_steer_rad =
                        gcfg.max_steer_rad.min(self.profile.steering.max_angle_rad);
                    match GotoController::to_target(start, target, gcfg) {
                        Ok(g) => {
                            if self.engage(t) {
                                self.mode = Mode::Goto(Box::new(g));
                            }
                        }
                        Err(e) => self.rate_limited_warn(
                            t,
                            LogKind::CommandRefused,
                            &format!("GOTO refused: {e}"),
                        ),
                    }
                } else {
                    self.rate_limited_warn(
                        t,
                        LogKind::CommandRefused,
                        "GOTO refused: no GNSS pose",
                    );
                }
                let (lat, lon, h) = self.situation();
                Some(LinkMessage::GotoStatus {
                    t: tm,
                    lat_deg: lat,
                    lon_deg: lon,
                    heading_deg: h,
                })
            }
            LinkMessage::FollowCommand {
                t: tm,
                distance_m,
                offset_angle_deg,
            } => {
                match self.follow_controller() {
                    Ok(c) => {
                        if self.engage(t) {
                            self.mode = Mode::Follow {
                                controller: c,
                                d_m: distance_m,
                                gamma_rad: offset_angle_deg.to_radians(),
                            };
                        }
                    }
                    Err(e) => self.rate_limited_warn(
                        t,
                        LogKind::CommandRefused,
                        &format!("FOLLOW refused: {e}"),
                    ),
                }
                Some(LinkMessage::FollowStatus {
                    t: tm,
                    distance_m,
                    offset_angle_deg,
                })
            }
            LinkMessage::StopCommand { t: tm } => {
                self.disengage(t, Reason::StopCommand);
                self.mode = Mode::Idle;
                Some(LinkMessage::StopStatus { t: tm })
            }
            LinkMessage::SituationRequest { t: tm } => {
                let (lat, lon, h) = self.situation();
                Some(LinkMessage::Situation {
                    t: tm,
                    lat_deg: lat,
                    lon_deg: lon,
                    heading_deg: h,
                })
            }
            // Status messages travel slave -> master; a slave ignores them.
            LinkMessage::GotoStatus { .. }
            | LinkMessage::FollowStatus { .. }
            | LinkMessage::StopStatus { .. }
            | LinkMessage::Situation { .. } => None,
        }
    }
}
