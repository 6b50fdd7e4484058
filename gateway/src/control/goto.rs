//! The GOTO behaviour (paper section 2.2, Fig. 2): follow the spline path to the commanded
//! target with the PD steering of Eq. 25, watch the risk index of the predicted master
//! (Eqs. 2-4) and avoid it by slowing down (Eq. 26) and/or changing the pathway (Eqs. 27-28),
//! then stop at the target.

use serde::{Deserialize, Serialize};

use super::avoidance::{
    AvoidanceMode, AvoidanceParams, MasterLine, Operation, TurnSide, change_pathway_steer_capped,
    choose_turn_side, master_line, pathway_blend, slow_down_speed, yield_speed_cap,
};
use super::error::{ControlError, ensure_finite, ensure_non_negative, ensure_positive};
use super::master_predictor::MasterEstimate;
use super::pd_steering::{PdSteering, PdSteeringGains};
use super::pose::{Pose, wrap_angle};
use super::risk_index::{RiskParams, risk_index};
use super::spline_path::SplinePath;

/// Eq. 28 blend above which an avoidance turn side is chosen and then held until the blend
/// falls below it again (keeps the turn side from flipping during one avoidance).
pub const TURN_LATCH_BLEND: f64 = 0.05;

/// GOTO configuration with documented defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GotoConfig {
    /// Cruise speed, m/s. Default 1.0 (paper section 3.2.1).
    pub cruise_speed_mps: f64,
    /// Eq. 25 gains.
    pub steering: PdSteeringGains,
    /// Steering limit, rad. Default 35 deg.
    pub max_steer_rad: f64,
    /// Risk-index shape. Default sigma 10 m / 20 m.
    pub risk: RiskParams,
    /// Field operation. Default tillage.
    pub operation: Operation,
    /// Avoidance action; must be allowed by `operation`. Default slow down.
    pub avoidance_mode: AvoidanceMode,
    /// In `ChangePathway` mode, also slow down with Eq. 26 (paper Figs. 11-12: "changing
    /// pathways in addition to slowing down"). Default true.
    pub slow_down_with_pathway_change: bool,
    /// Eqs. 26-28 coefficients.
    pub avoidance: AvoidanceParams,
    /// Arrived when this close to the target position, m. Default 0.5.
    pub arrival_tolerance_m: f64,
    /// Largest increase of the speed command, m/s^2 (decreases are immediate). Default 0.5.
    pub max_accel_mps2: f64,
    /// Arc length ahead of the last projection searched, m. Default 10.
    pub search_window_m: f64,
}

impl Default for GotoConfig {
    fn default() -> Self {
        Self {
            cruise_speed_mps: 1.0,
            steering: PdSteeringGains::default(),
            max_steer_rad: 35f64.to_radians(),
            risk: RiskParams::default(),
            operation: Operation::Tillage,
            avoidance_mode: AvoidanceMode::SlowDown,
            slow_down_with_pathway_change: true,
            avoidance: AvoidanceParams::default(),
            arrival_tolerance_m: 0.5,
            max_accel_mps2: 0.5,
            search_window_m: super::spline_path::DEFAULT_SEARCH_WINDOW_M,
        }
    }
}

impl GotoConfig {
    /// Errors on a bad value or an avoidance mode the operation does not allow.
    pub fn validate(&self) -> Result<(), ControlError> {
        ensure_non_negative("cruise_speed_mps", self.cruise_speed_mps)?;
        self.steering.validate()?;
        ensure_positive("max_steer_rad", self.max_steer_rad)?;
        self.risk.validate()?;
        self.operation.check(self.avoidance_mode)?;
        self.avoidance.validate()?;
        ensure_positive("arrival_tolerance_m", self.arrival_tolerance_m)?;
        ensure_positive("max_accel_mps2", self.max_accel_mps2)?;
        ensure_positive("search_window_m", self.search_window_m)?;
        Ok(())
    }
}

/// One GOTO step's commands and diagnostics.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GotoOutput {
    /// Steering command, rad (> 0 = right).
    pub steer_rad: f64,
    /// Speed command, m/s.
    pub speed_mps: f64,
    /// Risk index of the master at this step (0 without a master estimate).
    pub risk: f64,
    /// Lateral error to the path, m (> 0 = right of it).
    pub lateral_error: f64,
    /// Arc length left, m.
    pub remaining_m: f64,
    /// The target is reached: speed and steering are 0 from now on.
    pub done: bool,
}

/// The GOTO controller: holds the path and the few states the behaviour needs.
#[derive(Debug, Clone)]
pub struct GotoController {
    config: GotoConfig,
    path: SplinePath,
    steering: PdSteering,
    last_t: Option<f64>,
    last_speed_cmd: f64,
    turn_side: Option<TurnSide>,
    done: bool,
}

impl GotoController {
    /// A controller for `path` with a validated configuration.
    pub fn new(mut path: SplinePath, config: GotoConfig) -> Result<Self, ControlError> {
        config.validate()?;
        path.set_search_window(config.search_window_m)?;
        let steering = PdSteering::new(config.steering, config.max_steer_rad)?;
        Ok(Self {
            config,
            path,
            steering,
            last_t: None,
            last_speed_cmd: 0.0,
            turn_side: None,
            done: false,
        })
    }

    /// Builds the spline path from the slave's pose to the target (the GOTO command) and the
    /// controller for it.
    pub fn to_target(slave: Pose, target: Pose, config: GotoConfig) -> Result<Self, ControlError> {
        Self::new(SplinePath::new(slave, target)?, config)
    }

    /// The path being followed.
    #[must_use]
    pub fn path(&self) -> &SplinePath {
        &self.path
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &GotoConfig {
        &self.config
    }

    /// Whether the target has been reached.
    #[must_use]
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// One control step at time `t` (s): the slave's pose and speed, and the predicted master
    /// (`None` when there is no estimate; then the risk is 0).
    pub fn step(
        &mut self,
        slave: &Pose,
        slave_speed_mps: f64,
        master: Option<&MasterEstimate>,
        t: f64,
    ) -> Result<GotoOutput, ControlError> {
        self.step_holding(slave, slave_speed_mps, master, master, false, None, t)
    }

    /// What the master's line asks of the slave at `slave` ([`master_line`] with this
    /// controller's cruise speed and avoidance coefficients).
    #[must_use]
    pub fn master_line(
        &self,
        slave: &Pose,
        slave_speed_mps: f64,
        master: &MasterEstimate,
    ) -> MasterLine {
        master_line(
            slave,
            slave_speed_mps,
            &master.pose,
            master.speed,
            self.config.cruise_speed_mps,
            &self.config.avoidance,
        )
    }

    /// As [`GotoController::step`] in a fleet: `threat` is the most dangerous vehicle (see
    /// `fleet_risk`), avoided by Eqs. 26-28 and the yield guard; `master` is the master, whose
    /// line is respected always, whichever vehicle is the threat ([`master_line`]: stop short
    /// of it while the master is due; inside its clearance, clear it). The master has the
    /// right of way and never avoids: a slave must never be left to stop on its line because
    /// another vehicle was rated more dangerous, nor stop on it by Eq. 26 against the master
    /// itself (then the master, as `threat`, is not avoided). With `hold` (a stale vehicle
    /// within range: maximally risky) the speed target is 0 — the slave slows to a stop on
    /// its path — and the risk reported is 1. `cap` (issue 24: stop short of another slave's
    /// way, `control::intent`) caps the speed target while avoiding (slow-down or pathway
    /// change; not with avoidance off).
    #[allow(clippy::too_many_arguments)] // one event: the slave's state, the threats, the caps
    pub fn step_holding(
        &mut self,
        slave: &Pose,
        slave_speed_mps: f64,
        threat: Option<&MasterEstimate>,
        master: Option<&MasterEstimate>,
        hold: bool,
        cap: Option<f64>,
        t: f64,
    ) -> Result<GotoOutput, ControlError> {
        slave.validate("slave pose")?;
        ensure_finite("slave speed", slave_speed_mps)?;
        ensure_finite("t", t)?;
        for m in threat.iter().chain(master.iter()) {
            m.pose.validate("master pose")?;
            ensure_finite("master speed", m.speed)?;
        }
        let line = master.map_or(MasterLine::Free, |m| {
            self.master_line(slave, slave_speed_mps, m)
        });
        // Clearing the master's line: no Eq. 26 against the master (it would stop us on it).
        let threat = threat.filter(|&th| !(line == MasterLine::Clearing && Some(th) == master));
        let yield_cap = self.yield_cap(slave, threat, line);
        let dt = match self.last_t {
            Some(last_t) if t < last_t => {
                return Err(ControlError::TimeWentBackwards { t, last_t });
            }
            Some(last_t) => t - last_t,
            None => {
                self.last_speed_cmd = slave_speed_mps.max(0.0);
                0.0
            }
        };
        self.last_t = Some(t);

        let projection = self.path.project(slave.x, slave.y)?;
        let risk = match threat {
            Some(m) => risk_index(&self.config.risk, &m.pose, slave.x, slave.y)?,
            None => 0.0,
        };
        let risk = if hold { 1.0 } else { risk };

        let to_target = (self.path.target().position() - slave.position()).norm();
        let past_end = projection.remaining_m <= self.config.arrival_tolerance_m
            && projection.beyond_end_m >= 0.0;
        if self.done || to_target <= self.config.arrival_tolerance_m || past_end {
            self.done = true;
            self.last_speed_cmd = 0.0;
            return Ok(GotoOutput {
                steer_rad: 0.0,
                speed_mps: 0.0,
                risk,
                lateral_error: projection.lateral_error,
                remaining_m: projection.remaining_m,
                done: true,
            });
        }

        // Eq. 25 feedback.
        let mut steer = self.steering.steer(
            projection.path_heading,
            slave.heading,
            projection.lateral_error,
        )?;
        let cruise = self.config.cruise_speed_mps;
        let mut speed_target = cruise;
        match self.config.avoidance_mode {
            AvoidanceMode::None => self.turn_side = None,
            AvoidanceMode::SlowDown => {
                speed_target = slow_down_speed(cruise, risk, self.config.avoidance.slow_down_slope);
                // Our yield guard: stop short of the master's path, not on it.
                if let Some(cap) = yield_cap {
                    speed_target = speed_target.min(cap);
                }
                self.turn_side = None;
            }
            AvoidanceMode::ChangePathway => {
                let e = pathway_blend(risk, self.config.avoidance.risk_scale);
                match (threat, e >= TURN_LATCH_BLEND) {
                    (Some(m), true) => {
                        let side = *self
                            .turn_side
                            .get_or_insert_with(|| choose_turn_side(slave, &m.pose, m.speed));
                        // Eqs. 27-28, the feed-forward faded out beyond our heading cap.
                        steer = change_pathway_steer_capped(
                            steer,
                            risk,
                            side,
                            wrap_angle(slave.heading - projection.path_heading),
                            &self.config.avoidance,
                            self.config.max_steer_rad,
                        );
                    }
                    _ => self.turn_side = None,
                }
                if self.config.slow_down_with_pathway_change {
                    speed_target =
                        slow_down_speed(cruise, risk, self.config.avoidance.slow_down_slope);
                }
                // Our yield guard here too: never creep onto the master's path.
                if let Some(cap) = yield_cap {
                    speed_target = speed_target.min(cap);
                }
            }
        }

        if let (Some(c), false) = (cap, self.config.avoidance_mode == AvoidanceMode::None) {
            speed_target = speed_target.min(c.max(0.0));
        }
        if hold {
            speed_target = 0.0;
        }
        // Speed increases are rate-limited, decreases are immediate.
        let speed = speed_target
            .min(self.last_speed_cmd + self.config.max_accel_mps2 * dt)
            .max(0.0);
        self.last_speed_cmd = speed;
        Ok(GotoOutput {
            steer_rad: steer,
            speed_mps: speed,
            risk,
            lateral_error: projection.lateral_error,
            remaining_m: projection.remaining_m,
            done: false,
        })
    }

    /// The lower of the yield guards against the threat and against the master's line.
    fn yield_cap(
        &self,
        slave: &Pose,
        threat: Option<&MasterEstimate>,
        line: MasterLine,
    ) -> Option<f64> {
        let threat_cap =
            threat.and_then(|m| yield_speed_cap(slave, &m.pose, m.speed, &self.config.avoidance));
        let master_cap = match line {
            MasterLine::StopShort(cap) => Some(cap),
            MasterLine::Free | MasterLine::Clearing => None,
        };
        match (threat_cap, master_cap) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn straight() -> GotoController {
        GotoController::to_target(
            Pose::new(0.0, 0.0, 0.0),
            Pose::new(0.0, 50.0, 0.0),
            GotoConfig::default(),
        )
        .unwrap()
    }

    fn master_at(x: f64, y: f64, heading: f64, speed: f64) -> MasterEstimate {
        MasterEstimate {
            pose: Pose::new(x, y, heading),
            speed,
            yaw_rate: 0.0,
            age_s: 0.0,
        }
    }

    #[test]
    fn cruises_on_the_path_and_ramps_up() {
        let mut g = straight();
        let o = g.step(&Pose::new(0.0, 0.0, 0.0), 0.0, None, 0.0).unwrap();
        assert_eq!(o.speed_mps, 0.0);
        let o = g.step(&Pose::new(0.0, 0.0, 0.0), 0.0, None, 1.0).unwrap();
        assert!((o.speed_mps - 0.5).abs() < 1e-12);
        let o = g.step(&Pose::new(0.0, 0.5, 0.0), 0.5, None, 3.0).unwrap();
        assert!((o.speed_mps - 1.0).abs() < 1e-12);
        assert!(o.steer_rad.abs() < 1e-12 && !o.done && o.risk == 0.0);
    }

    #[test]
    fn right_of_path_steers_left() {
        let mut g = straight();
        let o = g.step(&Pose::new(1.0, 5.0, 0.0), 1.0, None, 0.0).unwrap();
        assert!(o.steer_rad < 0.0);
        assert!((o.lateral_error - 1.0).abs() < 1e-9);
    }

    #[test]
    fn slows_down_with_the_risk() {
        let mut g = straight();
        // Master 12.5 m to the side of the slave (master facing north): risk 0.458.
        let m = master_at(-12.5, 10.0, 0.0, 0.0);
        let o = g
            .step(&Pose::new(0.0, 10.0, 0.0), 1.0, Some(&m), 0.0)
            .unwrap();
        assert!((o.risk - 0.458).abs() < 1e-3);
        assert!((o.speed_mps - (1.0 - 1.6 * o.risk)).abs() < 1e-9);
        let m = master_at(0.0, 12.0, 0.0, 0.0);
        let o = g
            .step(&Pose::new(0.0, 10.0, 0.0), 1.0, Some(&m), 0.1)
            .unwrap();
        assert_eq!(o.speed_mps, 0.0);
    }

    #[test]
    fn the_masters_line_holds_whichever_vehicle_is_the_threat() {
        let mut g = straight();
        // Heading north at (0, 10); the master heading east along y = 30, 20 m short of our
        // crossing at 1 m/s: the yield guard caps us at 0.25 * (20 - 6) = 3.5 m/s, and then
        // stops us at y = 24 (0.5 m past it, at 0.2 m/s: within the overshoot, still held).
        let master = master_at(-20.0, 30.0, FRAC_PI_2, 1.0);
        // A slave 30 m to our side, slowly rated: Eq. 26 alone would hardly slow us.
        let other = master_at(30.0, 10.0, 0.0, 0.0);
        let o = g
            .step_holding(
                &Pose::new(0.0, 24.5, 0.0),
                0.2,
                Some(&other),
                Some(&master),
                false,
                None,
                0.0,
            )
            .unwrap();
        assert_eq!(o.speed_mps, 0.0, "stopped short of the master's line");
        assert!(o.risk < 0.2, "the threat is the other slave: {}", o.risk);
        // Without the master given, only the other slave counts: the bug of 92 contacts.
        let mut g = straight();
        let o = g
            .step_holding(
                &Pose::new(0.0, 24.5, 0.0),
                0.2,
                Some(&other),
                None,
                false,
                None,
                0.0,
            )
            .unwrap();
        assert!((o.speed_mps - 0.2).abs() < 1e-12, "{o:?}");
    }

    /// Issue 24: the cap of a slave holding short of another's way lowers the speed target
    /// while avoiding, never raises it, and does nothing with avoidance off.
    #[test]
    fn the_intent_cap_lowers_the_speed_target_while_avoiding() {
        let at = Pose::new(0.0, 10.0, 0.0);
        let run = |g: &mut GotoController, cap| {
            g.step_holding(&at, 1.0, None, None, false, cap, 0.0)
                .unwrap()
                .speed_mps
        };
        let free = run(&mut straight(), None);
        assert!(free > 0.5, "{free}");
        assert!((run(&mut straight(), Some(0.3)) - 0.3).abs() < 1e-12);
        assert_eq!(run(&mut straight(), Some(0.0)), 0.0);
        assert_eq!(run(&mut straight(), Some(-1.0)), 0.0);
        assert!((run(&mut straight(), Some(50.0)) - free).abs() < 1e-12);
        let mut off = straight();
        off.config.avoidance_mode = AvoidanceMode::None;
        let off_free = run(&mut off.clone(), None);
        assert!((run(&mut off, Some(0.0)) - off_free).abs() < 1e-12);
    }

    #[test]
    fn on_the_masters_line_the_slave_clears_it_rather_than_stop() {
        let mut g = straight();
        // On the master's line (y = 12), the master heading east 12 m short of us: Eq. 26
        // alone (risk exp(-0.5 (12/20)^2) = 0.84) would stop us there.
        let master = master_at(-12.0, 12.0, FRAC_PI_2, 1.0);
        let slave = Pose::new(0.0, 12.0, 0.0);
        assert_eq!(g.master_line(&slave, 1.0, &master), MasterLine::Clearing);
        let o = g.step(&slave, 1.0, Some(&master), 0.0).unwrap();
        assert!((o.speed_mps - 1.0).abs() < 1e-12, "{o:?}");
        assert_eq!(o.risk, 0.0);
        // Once the master is 6 m past us, Eq. 26 against it as before.
        let past = master_at(6.5, 12.0, FRAC_PI_2, 1.0);
        let o = g.step(&slave, 1.0, Some(&past), 0.1).unwrap();
        assert!(o.speed_mps < 0.1, "{o:?}");
    }

    #[test]
    fn change_pathway_is_rejected_for_tillage() {
        let cfg = GotoConfig {
            avoidance_mode: AvoidanceMode::ChangePathway,
            ..GotoConfig::default()
        };
        let r = GotoController::to_target(Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 50.0, 0.0), cfg);
        assert!(matches!(r, Err(ControlError::AvoidanceNotAllowed { .. })));
    }

    #[test]
    fn change_pathway_turns_behind_a_crossing_master() {
        let cfg = GotoConfig {
            operation: Operation::Transport,
            avoidance_mode: AvoidanceMode::ChangePathway,
            ..GotoConfig::default()
        };
        let mut g =
            GotoController::to_target(Pose::new(0.0, 0.0, 0.0), Pose::new(0.0, 80.0, 0.0), cfg)
                .unwrap();
        // Master ahead-left moving east across the slave's path: turn left, slow down too.
        let m = master_at(-10.0, 25.0, FRAC_PI_2, 1.0);
        let o = g
            .step(&Pose::new(0.0, 10.0, 0.0), 1.0, Some(&m), 0.0)
            .unwrap();
        assert!(o.risk > 0.2);
        assert!((o.steer_rad + cfg.max_steer_rad).abs() < 1e-3);
        assert!(o.speed_mps < 1.0);
        // The side is held while the risk stays up, even after the master moved right.
        // (A fresh choice for this master, moving west, would be Right.)
        let m = master_at(3.0, 25.0, -FRAC_PI_2, 1.0);
        assert_eq!(
            choose_turn_side(&Pose::new(0.0, 10.5, 0.0), &m.pose, m.speed),
            TurnSide::Right
        );
        let o = g
            .step(&Pose::new(0.0, 10.5, 0.0), 1.0, Some(&m), 0.5)
            .unwrap();
        assert!(o.steer_rad < 0.0);
        // Without a master the feedback steering alone is used.
        let o = g.step(&Pose::new(0.0, 11.0, 0.0), 1.0, None, 1.0).unwrap();
        assert!(o.steer_rad.abs() < 1e-9);
    }

    #[test]
    fn arrives_and_stays_done() {
        let mut g = straight();
        let o = g.step(&Pose::new(0.1, 49.7, 0.0), 1.0, None, 0.0).unwrap();
        assert!(o.done && o.speed_mps == 0.0 && o.steer_rad == 0.0);
        let o = g.step(&Pose::new(0.1, 45.0, 0.0), 1.0, None, 0.1).unwrap();
        assert!(o.done);
        // Past the end but off to the side also counts.
        let mut g = straight();
        for (k, y) in [8.0, 16.0, 24.0, 32.0, 40.0, 48.0].into_iter().enumerate() {
            let t = f64::from(u8::try_from(k).unwrap());
            assert!(!g.step(&Pose::new(2.0, y, 0.0), 1.0, None, t).unwrap().done);
        }
        assert!(
            g.step(&Pose::new(2.0, 50.5, 0.0), 1.0, None, 10.0)
                .unwrap()
                .done
        );
        // A target whose heading points back at the start is not "passed" at the start.
        let cfg = GotoConfig::default();
        let mut g = GotoController::to_target(
            Pose::new(0.0, 0.0, 0.0),
            Pose::new(20.0, 20.0, std::f64::consts::PI),
            cfg,
        )
        .unwrap();
        assert!(
            !g.step(&Pose::new(0.0, 0.0, 0.0), 1.0, None, 0.0)
                .unwrap()
                .done
        );
    }

    #[test]
    fn bad_inputs_are_errors() {
        let mut g = straight();
        assert!(
            g.step(&Pose::new(f64::NAN, 0.0, 0.0), 1.0, None, 0.0)
                .is_err()
        );
        g.step(&Pose::new(0.0, 0.0, 0.0), 1.0, None, 1.0).unwrap();
        assert_eq!(
            g.step(&Pose::new(0.0, 0.0, 0.0), 1.0, None, 0.5),
            Err(ControlError::TimeWentBackwards {
                t: 0.5,
                last_t: 1.0
            })
        );
    }
}
