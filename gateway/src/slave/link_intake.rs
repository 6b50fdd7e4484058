//! What the link accepts: an authenticated datagram whose stamp is plausible on our clock,
//! from a sender in the role its message needs, addressed to us (or to all). A master's
//! datagram keeps the master alive; its message then updates the master or starts, stops or
//! answers an operation (paper Table 1). Another slave's state updates that neighbour.
//! Commands engage only through the gate.

use std::fmt;

use super::{Mode, ReplySigner, Slave};
use crate::control::{GotoController, MasterStatus, Pose};
use crate::counters::LogKind;
use crate::link::{Datagram, LinkMessage, NodeId, Verified};
use crate::safety::gate::{GateState, Reason};

/// What the link makes of one authentic, timely datagram.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Admission {
    /// A master's message for us (or for all): applied; the master is alive.
    ForUs,
    /// A master's command to another slave of the fleet: ignored; the master is alive.
    NotForUs(NodeId),
    /// Another slave's state broadcast: that neighbour is updated.
    Neighbour(NodeId),
    /// A supervisor's stop (CS; the verifier takes nothing else from a supervisor id) for us
    /// or for all: applied; it never keeps the master alive.
    SupervisorStop,
    /// Refused for its sender's role or its address; nothing changes.
    Refused(Refusal),
}

/// Why an authentic datagram is refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Refusal {
    /// A slave's datagram that is not its state (a slave never commands, never sends `M`).
    SlaveNotMaster {
        /// The message header.
        header: &'static str,
    },
    /// A state broadcast from an id outside the fleet (or our own id).
    NotInFleet(NodeId),
    /// A state broadcast signed by another sender than the slave it names.
    SignedByAnother(NodeId),
    /// A command without a recipient while the fleet has other slaves.
    Unaddressed {
        /// The message header.
        header: &'static str,
    },
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::SlaveNotMaster { header } => {
                write!(f, "{header} from a slave: only masters command")
            }
            Self::NotInFleet(id) => write!(f, "state of {id}, not one of the fleet's slaves"),
            Self::SignedByAnother(id) => write!(f, "state of {id} signed by another sender"),
            Self::Unaddressed { header } => write!(
                f,
                "{header} without a recipient while the fleet has other slaves"
            ),
        }
    }
}

impl Slave {
    /// Decide, by sender role and recipient, what an authentic datagram is (no state
    /// touched). On the insecure link there is no sender: a `V` is a slave's, anything else a
    /// master's.
    fn admit(&self, v: &Verified) -> Admission {
        let insecure = self.verifier.is_insecure();
        let from_master = insecure
            || self
                .cfg
                .link
                .master_ids
                .iter()
                .any(|m| v.sender == *m.as_str());
        if let LinkMessage::SlaveState { id, .. } = v.message {
            return if !self.fleet_peers.contains(&id) {
                Admission::Refused(Refusal::NotInFleet(id))
            } else if !insecure && id != v.sender {
                Admission::Refused(Refusal::SignedByAnother(id))
            } else {
                Admission::Neighbour(id)
            };
        }
        let header = v.message.header();
        if !insecure && self.verifier.is_supervisor(v.sender.as_str()) {
            return match v.to {
                Some(to) if to != self.own_id => Admission::NotForUs(to),
                _ if matches!(v.message, LinkMessage::StopCommand { .. }) => {
                    Admission::SupervisorStop
                }
                _ => Admission::Refused(Refusal::SlaveNotMaster { header }),
            };
        }
        if !from_master {
            return Admission::Refused(Refusal::SlaveNotMaster { header });
        }
        match v.to {
            Some(to) if to == self.own_id => Admission::ForUs,
            Some(to) => Admission::NotForUs(to),
            None if v.message.is_command() && !self.fleet_peers.is_empty() => {
                Admission::Refused(Refusal::Unaddressed { header })
            }
            None => Admission::ForUs,
        }
    }

    /// A received datagram from the master link. Returns the signed reply to send back.
    pub fn on_datagram(&mut self, bytes: &[u8], t: f64) -> Option<Datagram> {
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
        // Restart-safe (issue #25 item 5): a datagram stamped before this run started is a
        // previous run's, however fresh its stamp (threat model, docs/threat-model.md).
        let floor = self.started_s + lk.restart_guard_s;
        if stamp < floor {
            self.report.stamp_before_start += 1;
            self.counts.datagrams_rejected += 1;
            let text = format!(
                "dropped datagram from {}: stamp {stamp:.3} is before this gateway started ({floor:.3})",
                verified.sender
            );
            self.rate_limited_warn(t, LogKind::StampStale, &text);
            return None;
        }
        match self.admit(&verified) {
            Admission::Refused(why) => {
                self.report.role_refused += 1;
                self.counts.datagrams_rejected += 1;
                let sender = verified.sender;
                self.rate_limited_warn_with(t, LogKind::DatagramRejected, || {
                    format!("refused datagram from {sender}: {why}")
                });
                return None;
            }
            Admission::Neighbour(id) => {
                self.counts.datagrams_ok += 1;
                self.on_slave_state(id, verified.message, t);
                return None;
            }
            Admission::NotForUs(_) => {
                self.counts.datagrams_ok += 1;
                self.report.not_for_us += 1;
                // A supervisor's stop for another slave says nothing of the master.
                if !self.verifier.is_supervisor(verified.sender.as_str()) {
                    self.last_master_rx = Some(self.last_master_rx.map_or(t, |l| l.max(t)));
                }
                return None;
            }
            Admission::SupervisorStop => {
                self.counts.datagrams_ok += 1;
                self.report.supervisor_stops += 1;
                let reply = self.apply(verified.message, t)?;
                return match &mut self.signer {
                    ReplySigner::Signed(s) => s.sign(&reply).ok(),
                    ReplySigner::Plain => reply.format().ok(),
                };
            }
            Admission::ForUs => {}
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

    /// Another slave's state `V` (admitted): that neighbour dead-reckoned from it.
    fn on_slave_state(&mut self, id: NodeId, msg: LinkMessage, t: f64) {
        let LinkMessage::SlaveState {
            t: stamp,
            lat_deg,
            lon_deg,
            heading_deg,
            speed_mps,
            mode,
            gate,
            way,
            ..
        } = msg
        else {
            return;
        };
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
        match self
            .neighbours
            .on_slave_state(id, status, mode, gate, way, t)
        {
            Ok(()) => self.report.neighbour_states += 1,
            Err(e) => self.rate_limited_warn_with(t, LogKind::StatusRejected, || {
                format!("state of {id} rejected: {e}")
            }),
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
                // The status says what the slave does: SG once GOTO runs, SS when it did not
                // engage (the master sends the command again).
                let mut running = false;
                if let Some(start) = self.pose() {
                    let mut gcfg = self.cfg.goto;
                    gcfg.max_steer_rad =
                        gcfg.max_steer_rad.min(self.profile.steering.max_angle_rad);
                    match GotoController::to_target(start, target, gcfg) {
                        Ok(g) => {
                            if self.engage(t) {
                                self.mode = Mode::Goto(Box::new(g));
                                self.standoff_since = None;
                                self.detour_final = None;
                                self.cycle_since = None;
                                self.cycle_detour = false;
                                running = true;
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
                if !running {
                    return Some(LinkMessage::StopStatus { t: tm });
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
                let mut running = false;
                match self.follow_controller() {
                    Ok(c) => {
                        if self.engage(t) {
                            self.mode = Mode::Follow {
                                controller: c,
                                d_m: distance_m,
                                gamma_rad: offset_angle_deg.to_radians(),
                            };
                            running = true;
                        }
                    }
                    Err(e) => self.rate_limited_warn(
                        t,
                        LogKind::CommandRefused,
                        &format!("FOLLOW refused: {e}"),
                    ),
                }
                if !running {
                    return Some(LinkMessage::StopStatus { t: tm });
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
            // Admitted only as a neighbour's state (see `admit`).
            LinkMessage::SlaveState { .. } => None,
        }
    }
}
