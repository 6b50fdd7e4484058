//! What the control mode wants: GOTO or FOLLOW turned into a wish for the safety gate, once
//! per control period, with a typed outcome (no wish, a wish, arrived, a controller fault).

use super::{ControlTrace, Slave};
use crate::config::FollowLaw;
use crate::control::avoidance::slow_down_speed;
use crate::control::intent::{
    self, OWN_HORIZON_M, OWN_STEP_M, SIDE_STEP_GUARD_M, STANDING_MPS, STANDOFF_S, Yield, side_step,
};
use crate::control::point_follower::target_point;
use crate::control::right_of_way::{CLEARING_CORRIDOR_LENGTH_M, Corridor, Priority};
use crate::control::{
    ControlError, FollowController, FollowInput, GotoController, MasterLine, PdFollow, Pose,
    SlidingModeFollow, Threat, Vehicle, VehicleGeometry, VehicleMotion, most_dangerous,
    slot_way_threat,
};
use crate::safety::gate::{Reason, Wish};

/// What the slave is doing.
#[derive(Debug)]
pub enum Mode {
    /// No operation.
    Idle,
    /// GOTO to a target pose.
    Goto(Box<GotoController>),
    /// FOLLOW the master at distance d and angle gamma.
    Follow {
        /// The control law.
        controller: Box<dyn FollowController + Send>,
        /// Distance, m.
        d_m: f64,
        /// Relative angle, rad.
        gamma_rad: f64,
    },
}

impl Mode {
    /// Short name.
    pub fn name(&self) -> &'static str {
        match self {
            Mode::Idle => "idle",
            Mode::Goto(_) => "goto",
            Mode::Follow { .. } => "follow",
        }
    }
}

/// What the control mode wants this period.
#[derive(Debug, Clone, PartialEq)]
pub enum ModeOutcome {
    /// Nothing to command (idle, no pose yet, no master estimate for FOLLOW).
    NoWish,
    /// A wish for the safety gate.
    Wish(Wish),
    /// GOTO reached its target: disengage with [`Reason::Arrived`].
    Arrived,
    /// The controller refused its input: disengage with [`Reason::ControlFault`].
    Fault(ControlError),
}

impl ModeOutcome {
    /// The reason to disengage for, if the outcome ends the operation.
    pub fn stop_reason(&self) -> Option<Reason> {
        match self {
            ModeOutcome::NoWish | ModeOutcome::Wish(_) => None,
            ModeOutcome::Arrived => Some(Reason::Arrived),
            ModeOutcome::Fault(e) => Some(Reason::ControlFault(e.to_string())),
        }
    }
}

impl Slave {
    pub(super) fn geometry(&self) -> VehicleGeometry {
        VehicleGeometry {
            wheelbase_m: self.profile.wheelbase_m(),
            cog_to_rear_axle_m: self.profile.vehicle.cog_to_rear_axle_m,
            max_steer_rad: self.profile.steering.max_angle_rad,
        }
    }

    /// The pose dead-reckoned from the last GNSS fix to `t` with the wheel speed: a fix is up
    /// to one period (100 ms) old when the control period runs.
    pub fn pose_at(&self, t: f64) -> Option<Pose> {
        let p = self.pose()?;
        let age = self
            .feedback
            .position_t
            .map_or(0.0, |pt| (t - pt).clamp(0.0, 0.5));
        let v = self.feedback.wheel_speed_mps.unwrap_or(0.0);
        Some(Pose {
            x: p.x + v * age * p.heading.sin(),
            y: p.y + v * age * p.heading.cos(),
            heading: p.heading,
        })
    }

    /// The FOLLOW controller of the configured law.
    pub(super) fn follow_controller(
        &self,
    ) -> Result<Box<dyn FollowController + Send>, ControlError> {
        match self.cfg.follow.law {
            FollowLaw::Smc => SlidingModeFollow::new(self.cfg.follow.smc)
                .map(|c| Box::new(c) as Box<dyn FollowController + Send>),
            FollowLaw::Pd => PdFollow::new(self.cfg.follow.pd)
                .map(|c| Box::new(c) as Box<dyn FollowController + Send>),
        }
    }

    /// What the mode wants at `t` (`dt` since the last period).
    pub(super) fn wish(&mut self, t: f64, dt: f64) -> ModeOutcome {
        let Some(pose) = self.pose_at(t) else {
            return ModeOutcome::NoWish;
        };
        let speed = self.feedback.wheel_speed_mps.unwrap_or(0.0);
        let master = self.neighbours.master_at(t, self.cfg.link_latency_s);
        let geometry = self.geometry();
        // Every vehicle is an obstacle: the master and the fleet's other slaves, the most
        // dangerous one avoided; a stale one within range stops us (control::fleet_risk).
        let lk = &self.cfg.link;
        let masters = self.neighbours.vehicles_into(
            self.own_id,
            t,
            self.cfg.link_latency_s,
            lk.master_timeout_s(),
            lk.slave_state_timeout_s(),
            &mut self.vehicles,
        );
        let range = lk.stale_neighbour_range_m;
        let risk_params = self.cfg.goto.risk;
        let corridor = Corridor::default();
        // Clearing the master's line, the corridor is shorter (right_of_way rule 6).
        let clearing_corridor = Corridor {
            length_m: CLEARING_CORRIDOR_LENGTH_M,
            ..corridor
        };
        let threat = |vehicles: &[Vehicle], clearing: bool| {
            let c = if clearing {
                &clearing_corridor
            } else {
                &corridor
            };
            most_dangerous(&risk_params, &pose, vehicles, range, c, clearing)
        };
        // The master (fresh), whose line a GOTO slave respects whichever vehicle is the
        // threat: it stops short of it, or clears it when inside (control::avoidance).
        let right_of_way = self
            .vehicles
            .get(..masters)
            .and_then(|m| m.iter().find(|v| !v.stale))
            .map(|v| v.estimate);
        let (steer, v_wish, risk, lat, spacing) = match &mut self.mode {
            Mode::Idle => return ModeOutcome::NoWish,
            Mode::Goto(g) => {
                let clears = |p: &Pose, v: f64| {
                    right_of_way.is_some_and(|m| g.master_line(p, v, &m) == MasterLine::Clearing)
                };
                let clearing = clears(&pose, speed);
                if !clearing {
                    // Rule 6: a slave clearing the master's line has the right of way over
                    // every slave that is not.
                    for v in self.vehicles.iter_mut().skip(masters) {
                        if v.priority == Priority::Ours
                            && clears(&v.estimate.pose, v.estimate.speed)
                        {
                            v.priority = Priority::Theirs;
                        }
                    }
                }
                // Issue 24: a slave with the right of way that told its way is judged by the
                // two ways (control::intent): no threat where they do not meet or we go
                // first, a stop short of the zone where they meet; standing in its way
                // already, the rules before intent.
                let yield_gain = g.config().avoidance.yield_gain_per_s;
                let cruise = g.config().cruise_speed_mps;
                let path = g.path();
                let own_points = (OWN_HORIZON_M / OWN_STEP_M) as usize + 1;
                path.ahead_into(OWN_STEP_M, own_points, &mut self.own_way);
                if let Some(first) = self.own_way.first_mut() {
                    *first = pose.position();
                }
                let mut intent_cap: Option<f64> = None;
                // Near the master the rules before intent apply (rules 1 and 6 first: the
                // master never avoids): clearing its line, asked by its line to stop short, or
                // within its Eq. 4 risk of NEAR_MASTER_RISK. Intent let a slave into the
                // master's band ahead of a slave that then stopped short of the line in its
                // way, holding it there (fleet Monte Carlo seed 1568, 2.05 m).
                let own_way = &self.own_way;
                let near_master = right_of_way.is_some_and(|m| {
                    intent::crosses_master_line(own_way, &m.pose)
                        || g.master_line(&pose, speed, &m) != MasterLine::Free
                        || crate::control::risk_index::risk_index(
                            &risk_params,
                            &m.pose,
                            pose.x,
                            pose.y,
                        )
                        .map_or(true, |r| r >= intent::NEAR_MASTER_RISK)
                });
                // A head-on standoff with a slave with the right of way, both standing
                // (issue 24): after STANDOFF_S so, we take the path change
                // (control::intent::side_step), and on it we do not stop for one that still
                // stands with us in its corridor (it stands for us, rule 3) unless it is
                // within SIDE_STEP_GUARD_M ahead.
                let mutual = |v: &Vehicle| {
                    v.priority == Priority::Theirs
                        && !v.stale
                        && v.estimate.speed.abs() < STANDING_MPS
                        && corridor.ahead(&pose, &v.estimate.pose).is_some()
                        && corridor.ahead(&v.estimate.pose, &pose).is_some()
                };
                let standoff = self
                    .vehicles
                    .iter()
                    .skip(masters)
                    .find(|v| mutual(v))
                    .map(|v| v.estimate.pose.position());
                match (standoff, speed.abs() < STANDING_MPS) {
                    (Some(other), true) => {
                        let since = *self.standoff_since.get_or_insert(t);
                        if t - since >= STANDOFF_S && self.detour_final.is_none() {
                            let target = g.path().target();
                            let step = side_step(&pose, other);
                            if let Ok(d) = GotoController::to_target(pose, step, *g.config()) {
                                **g = d;
                                self.detour_final = Some(target);
                                self.standoff_since = None;
                            }
                        }
                    }
                    (Some(_), false) => {}
                    (None, _) => self.standoff_since = None,
                }
                // A deadlock (issue 24), from the states: we stand, and a cycle of standing
                // slaves with the right of way over us, each waiting for the next, comes back
                // to us (control::intent::deadlock). We, the lowest in the order on it, take
                // the path change (Fig. 12's intermediate pathway) after STANDOFF_S, to the
                // side clearer of the slaves around (intent::clear_side_step); on it we do not
                // stop for standing slaves with the right of way unless within
                // SIDE_STEP_GUARD_M ahead. Not near the master (rules 1 and 6 first).
                self.cycle_buf.clear();
                let may_resolve = (standoff.is_none() || self.detour_final.is_some())
                    && !clearing
                    && !near_master
                    && speed.abs() < STANDING_MPS;
                if may_resolve {
                    for v in self.vehicles.iter().skip(masters) {
                        let p = v.estimate.pose;
                        if v.priority != Priority::Theirs
                            || v.stale
                            || v.estimate.speed.abs() >= STANDING_MPS
                            || (p.position() - pose.position()).norm() > intent::DEADLOCK_RANGE_M
                        {
                            continue;
                        }
                        let held =
                            v.way
                                .is_some_and(|w| match intent::judge(&self.own_way, cruise, &w) {
                                    Yield::Hold { stop_in_m } => {
                                        stop_in_m <= intent::DEADLOCK_HOLD_M
                                    }
                                    Yield::InZone => true,
                                    Yield::Free | Yield::GoFirst => false,
                                });
                        self.cycle_buf
                            .push((p, held || corridor.ahead(&pose, &p).is_some()));
                    }
                }
                match intent::deadlock(&pose, &self.cycle_buf, &corridor) {
                    Some(_) => {
                        let since = *self.cycle_since.get_or_insert(t);
                        if t - since >= STANDOFF_S {
                            let target = self.detour_final.unwrap_or_else(|| g.path().target());
                            self.cycle_around.clear();
                            self.cycle_around.extend(
                                self.vehicles.iter().skip(masters).filter_map(|v| {
                                    let p = v.estimate.pose.position();
                                    let near =
                                        (p - pose.position()).norm() <= intent::DEADLOCK_RANGE_M;
                                    (!v.stale && near).then_some(p)
                                }),
                            );
                            let step = intent::clear_side_step(&pose, &self.cycle_around);
                            if let Ok(d) = GotoController::to_target(pose, step, *g.config()) {
                                **g = d;
                                self.detour_final = Some(target);
                                self.cycle_detour = true;
                                self.cycle_since = None;
                            }
                        }
                    }
                    None => self.cycle_since = None,
                }
                if self.detour_final.is_some() {
                    let cycle_detour = self.cycle_detour;
                    let mut k = 0;
                    self.vehicles.retain(|v| {
                        k += 1;
                        let rel = v.estimate.pose.position() - pose.position();
                        let guard =
                            rel.norm() < SIDE_STEP_GUARD_M && pose.forward().dot(&rel) > 0.0;
                        let standing_theirs = cycle_detour
                            && v.priority == Priority::Theirs
                            && !v.stale
                            && v.estimate.speed.abs() < STANDING_MPS;
                        k <= masters || !(mutual(v) || standing_theirs) || guard
                    });
                }
                // Rule 4, extended (issue 24): standing in the corridor of a slave with the
                // right of way we clear it, and no third slave holds us there: every slave is
                // an obstacle for our corridor only (as on the master's line, rule 6). Before,
                // a slave that blocked slave1 waited for slave2, which held for slave1, for
                // good (fleet Monte Carlo seed 16).
                let blocking = self.vehicles.iter().skip(masters).any(|v| {
                    v.priority == Priority::Theirs
                        && !v.stale
                        && corridor.ahead(&v.estimate.pose, &pose).is_some()
                });
                if blocking {
                    for v in self.vehicles.iter_mut().skip(masters) {
                        if v.priority == Priority::Theirs {
                            v.priority = Priority::Ours;
                        }
                    }
                }
                let judged = if clearing || near_master {
                    0
                } else {
                    self.vehicles.len()
                };
                for v in self.vehicles.iter_mut().skip(masters).take(judged) {
                    let (Priority::Theirs, false, Some(way)) = (v.priority, v.stale, v.way) else {
                        continue;
                    };
                    match intent::judge(&self.own_way, cruise, &way) {
                        Yield::Free | Yield::GoFirst => v.priority = Priority::Ours,
                        Yield::Hold { stop_in_m } => {
                            v.priority = Priority::Ours;
                            // 0 one test step short of the zone: we stop outside it.
                            let cap = yield_gain * (stop_in_m - OWN_STEP_M).max(0.0);
                            intent_cap = Some(intent_cap.map_or(cap, |c: f64| c.min(cap)));
                        }
                        Yield::InZone => {}
                    }
                }
                // The master by its line (issue 24): a fleet slave clear of it (more than
                // MASTER_FREE_M away, its way clear of the master's line ahead of it, and that
                // line asking nothing) does not slow for it by Eq. 26; the master still stops
                // us standing in our corridor (rule 3). The pair keeps Eq. 26.
                let fleet = !self.fleet_peers.is_empty();
                if fleet && !clearing {
                    for v in self.vehicles.iter_mut().take(masters) {
                        if !v.stale
                            && intent::clear_of_master(&self.own_way, &v.estimate.pose)
                            && g.master_line(&pose, speed, &v.estimate) == MasterLine::Free
                        {
                            v.priority = Priority::Ours;
                        }
                    }
                }
                let (chosen, hold) = match threat(&self.vehicles, clearing) {
                    Ok(Threat::Clear) => (None, false),
                    Ok(Threat::Vehicle { index, .. }) => {
                        (self.vehicles.get(index).map(|v| v.estimate), false)
                    }
                    // A stale vehicle in range, or a slave we have the right of way over
                    // standing in our corridor: stop on the path (control::right_of_way).
                    Ok(Threat::StaleInRange { .. } | Threat::Blocked { .. }) => (None, true),
                    Err(e) => return ModeOutcome::Fault(e),
                };
                let out = match g.step_holding(
                    &pose,
                    speed,
                    chosen.as_ref(),
                    right_of_way.as_ref(),
                    hold,
                    intent_cap,
                    t,
                ) {
                    Ok(out) => out,
                    Err(e) => return ModeOutcome::Fault(e),
                };
                if out.done {
                    // The end of a path change: on to the GOTO target.
                    self.cycle_detour = false;
                    let Some(target) = self.detour_final.take() else {
                        return ModeOutcome::Arrived;
                    };
                    match GotoController::to_target(pose, target, *g.config()) {
                        Ok(resumed) => **g = resumed,
                        Err(e) => return ModeOutcome::Fault(e),
                    }
                }
                (
                    out.steer_rad,
                    out.speed_mps,
                    out.risk,
                    out.lateral_error,
                    0.0,
                )
            }
            Mode::Follow {
                controller,
                d_m,
                gamma_rad,
            } => {
                let Some(m) = master else {
                    return ModeOutcome::NoWish;
                };
                let input = FollowInput {
                    slave: VehicleMotion {
                        pose,
                        speed_mps: speed,
                        yaw_rate_radps: speed * self.feedback.curvature_per_m.unwrap_or(0.0),
                    },
                    master: VehicleMotion {
                        pose: m.pose,
                        speed_mps: m.speed,
                        yaw_rate_radps: m.yaw_rate,
                    },
                    d_m: *d_m,
                    gamma_rad: *gamma_rad,
                    geometry,
                };
                let out = controller.step(&input, dt);
                // The formation's geometry keeps the spacing to the master; of the other
                // slaves, a stale one within range stops us until it is seen again, and one
                // on our way to the slot slows or stops us (control::slot_way, issue 13).
                let others = self.vehicles.get(masters..).unwrap_or_default();
                let hold = match threat(others, false) {
                    Ok(t) => matches!(t, Threat::StaleInRange { .. }),
                    Err(e) => return ModeOutcome::Fault(e),
                };
                let avoid = &self.cfg.goto.avoidance;
                let slot = target_point(&m.pose, *d_m, *gamma_rad);
                let way = match slot_way_threat(
                    &risk_params,
                    &pose,
                    slot,
                    others,
                    avoid.yield_clearance_m,
                    &corridor,
                ) {
                    Ok(w) => w,
                    Err(e) => return ModeOutcome::Fault(e),
                };
                let (v, risk) = match way {
                    _ if hold => (0.0, 1.0),
                    Threat::Vehicle { risk, .. } => (
                        slow_down_speed(out.speed_mps, risk, avoid.slow_down_slope),
                        risk,
                    ),
                    Threat::Blocked { .. } | Threat::StaleInRange { .. } => (0.0, 1.0),
                    Threat::Clear => (out.speed_mps, 0.0),
                };
                (out.steer_rad, v, risk, out.lateral_error, out.spacing_error)
            }
        };
        let current_gear = self.feedback.current_gear.unwrap_or(0);
        let setting = if v_wish <= 0.0 {
            dbc::drivetrain::Setting {
                rpm: self.profile.engine.idle_rpm,
                gear: 0,
                speed: 0.0,
            }
        } else {
            self.profile
                .drivetrain
                .nearest_reachable(v_wish, current_gear.max(1))
        };
        let kappa = steer.tan() / geometry.wheelbase_m;
        self.trace = ControlTrace {
            t,
            steer_rad: steer,
            speed_mps: v_wish,
            risk,
            lateral_error: lat,
            spacing_error: spacing,
            ..self.trace
        };
        ModeOutcome::Wish(Wish {
            rpm: setting.rpm,
            gear: setting.gear,
            curvature_per_m: kappa,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_arrival_and_faults_end_the_operation() {
        let wish = Wish {
            rpm: 1200.0,
            gear: 1,
            curvature_per_m: 0.0,
        };
        assert_eq!(ModeOutcome::NoWish.stop_reason(), None);
        assert_eq!(ModeOutcome::Wish(wish).stop_reason(), None);
        assert_eq!(ModeOutcome::Arrived.stop_reason(), Some(Reason::Arrived));
        let e = ControlError::TimeWentBackwards {
            t: 1.0,
            last_t: 2.0,
        };
        assert_eq!(
            ModeOutcome::Fault(e.clone()).stop_reason(),
            Some(Reason::ControlFault(e.to_string()))
        );
    }
}
