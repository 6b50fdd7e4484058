//! The preconditions of an engagement, checked every control period: our address, the master's
//! liveness on our clock, fresh feedback, no operator override, commands reaching the bus,
//! actuators obeying the command, GNSS moving with the wheels.

use super::Slave;
use crate::feedback::FeedbackKind;
use crate::safety::actuator_plausibility::{ActuatorPlausibility, ReadBack, TecuReadBack};
use crate::safety::gate::{Command, Reason};
impl Slave {
    /// The first safety precondition that fails at `t`.
    pub(super) fn fault(&self, t: f64) -> Option<Reason> {
        if !self.claimer.may_transmit(t) {
            return Some(Reason::NoAddress);
        }
        // Liveness on our own clock: the time since an authenticated master datagram was
        // received; the master's stamp only feeds the predictor.
        let age = match (self.last_master_rx, self.neighbours.has_master_status()) {
            (Some(rx), true) => t - rx,
            _ => f64::INFINITY,
        };
        let alive = age <= self.cfg.link.master_timeout_s(); // false for NaN
        if !alive {
            return Some(Reason::MasterTimeout { age_s: age });
        }
        if let Some(k) = self
            .feedback
            .first_stale(t, self.cfg.safety.feedback_periods)
        {
            let limit_s = self
                .feedback
                .stale_limit_s(k, self.cfg.safety.feedback_periods);
            return Some(Reason::FeedbackStale {
                message: k.def().name,
                age_s: self
                    .feedback
                    .last_seen(k)
                    .map_or(f64::INFINITY, |seen| t - seen),
                limit_s,
            });
        }
        if let Some(c) =
            self.feedback.steering_status.as_ref().and_then(|s| {
                crate::safety::operator_override::override_cause(s, &self.cfg.operator)
            })
        {
            return Some(Reason::OperatorOverride(c));
        }
        if let Some(run) = self.confirmation.lost_run() {
            return Some(Reason::CommandsNotReachingBus {
                lost_in_row: run.lost_in_row,
                for_s: t - run.since_t,
            });
        }
        None
    }

    /// The read-back checks of one control period: commands confirmed by their echoes, and
    /// actuators that obey the command that was on the bus.
    pub(super) fn read_back(&mut self, t: f64, dt: f64) -> Option<Reason> {
        // Expire overdue echoes; a run of lost commands is reported by `fault`.
        let _ = self.confirmation.poll(t);
        if !self.gate.is_engaged() {
            self.plausibility.reset();
            return None;
        }
        let Command::Control {
            rpm,
            gear,
            curvature_per_m,
        } = self.last_cmd
        else {
            // Nothing commanded yet in this engagement: references start at the next period.
            self.plausibility.reset();
            return None;
        };
        let rb = ReadBack {
            commanded_curvature_per_m: curvature_per_m,
            commanded_rpm: rpm,
            commanded_gear: gear,
            measured_curvature_per_m: self.feedback.curvature_per_m,
            measured_rpm: self.feedback.engine_rpm,
            measured_gear: self.feedback.current_gear,
            engine_controller: self.feedback.engine_controller,
            our_address: self.claimer.address(),
            steering_seen_s: self.feedback.last_seen(FeedbackKind::Steering),
            engine_seen_s: self.feedback.last_seen(FeedbackKind::EngineSpeed),
        };
        if !self.cfg.command_profile.uses_tecu() {
            return self
                .plausibility
                .check(t, dt, &rb)
                .map(Reason::ActuatorImplausible);
        }
        // isobus-tecu: the tractor ECU picks engine speed and gear (not checked); it must
        // follow the MSSC setpoint (MSS speed), accept remote commands (MSS exit code) and
        // be the device controlling the engine (SPN 1483).
        let rb = ReadBack {
            measured_rpm: None,
            measured_gear: None,
            our_address: Some(self.cfg.ecus.tecu),
            ..rb
        };
        let tecu = TecuReadBack {
            commanded_speed_mps: crate::command::profile::speed_setpoint_mps(
                &self.profile.drivetrain,
                self.last_cmd,
            ),
            machine_speed_mps: self.feedback.machine_speed_mps,
            machine_speed_exit_code: self.feedback.machine_speed_exit_code,
            machine_speed_seen_s: self.feedback.last_seen(FeedbackKind::MachineSpeed),
        };
        self.plausibility
            .check_with_tecu(t, dt, &rb, Some(&tecu))
            .map(Reason::ActuatorImplausible)
    }

    /// The steering's reported curvature against the vehicle's motion (GNSS heading rate
    /// over ground speed); resets while not engaged.
    pub(super) fn motion_mismatch(&mut self, t: f64) -> Option<Reason> {
        if !self.gate.is_engaged() {
            self.motion.reset();
            return None;
        }
        let f = &self.feedback;
        let seen = |k: FeedbackKind| f.last_seen(k);
        let input = crate::safety::MotionInput {
            reported: f.curvature_per_m.zip(seen(FeedbackKind::Steering)),
            heading: f.heading.zip(seen(FeedbackKind::Heading)),
            speed_mps: f.ground_speed_mps.or(f.sog).or(f.wheel_speed_mps),
        };
        self.motion.check(t, &input).map(Reason::MotionMismatch)
    }

    /// Actuator plausibility settings in force.
    pub fn plausibility(&self) -> &ActuatorPlausibility {
        &self.plausibility
    }

    /// The GNSS-vs-wheels plausibility check: position frozen while the wheels turn.
    pub(super) fn gnss_frozen(&mut self, t: f64) -> Option<Reason> {
        let s = self.cfg.safety;
        let v = self.feedback.wheel_speed_mps.unwrap_or(0.0);
        let Some((x, y)) = self.feedback.position else {
            self.frozen_ref = None;
            return None;
        };
        if v.abs() < s.frozen_gnss_speed_mps {
            self.frozen_ref = None;
            return None;
        }
        match self.frozen_ref {
            None => {
                self.frozen_ref = Some((t, x, y));
                None
            }
            Some((t0, x0, y0)) => {
                let moved = ((x - x0).powi(2) + (y - y0).powi(2)).sqrt();
                if moved >= s.frozen_gnss_min_move_m {
                    self.frozen_ref = Some((t, x, y));
                    None
                } else if t - t0 >= s.frozen_gnss_window_s {
                    Some(Reason::GnssFrozen {
                        wheel_speed_mps: v,
                        moved_m: moved,
                    })
                } else {
                    None
                }
            }
        }
    }
}
