//! The virtual tractor: vehicle model, steering actuator, engine governor, transmission and
//! the drivetrain table, stepped together from the three command streams.
//!
//! Each stream may be released (`None`, e.g. stale or never received), which puts that
//! actuator in its safe state: engine at idle, transmission in neutral, wheels straight.
//! Ground speed follows `drivetrain.speed(rpm, engaged gear)` through a first-order lag
//! (`vehicle.speed_lag_s`), so in neutral it decays to 0.

use dbc::drivetrain::DrivetrainTable;
use dbc::profile::TractorProfile;

use crate::engine_governor::EngineGovernor;
use crate::error::{PlantError, check_dt};
use crate::steering_actuator::SteeringActuator;
use crate::transmission::Transmission;
use crate::vehicle::{VehicleModel, wrap_angle};

/// The commands the tractor's ECUs act on; `None` = released/stale -> safe state.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantCommands {
    /// Requested engine speed, rpm (quantised to the grid; `None` -> idle).
    pub engine_rpm: Option<f64>,
    /// Requested gear, 0 = neutral (`None` -> neutral).
    pub gear: Option<i32>,
    /// Requested path curvature, 1/m, > 0 right (`None` -> straight).
    pub curvature_per_m: Option<f64>,
}

/// Everything observable about the tractor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TractorState {
    /// X, east, m.
    pub x: f64,
    /// Y, north, m.
    pub y: f64,
    /// Heading from north, clockwise, rad, in (-pi, pi].
    pub heading: f64,
    /// Lateral slip angle, rad.
    pub beta: f64,
    /// Yaw rate, rad/s.
    pub yaw_rate: f64,
    /// Ground speed, m/s.
    pub speed_mps: f64,
    /// Engine speed, rpm.
    pub engine_rpm: f64,
    /// Selected gear (0 = neutral).
    pub gear_selected: i32,
    /// Engaged gear (0 = neutral).
    pub gear_current: i32,
    /// Front wheel angle, rad, > 0 right.
    pub wheel_angle_rad: f64,
    /// Curvature estimated from the wheel angle, tan(delta) / L, 1/m.
    pub estimated_curvature_per_m: f64,
    /// Wheel-based distance travelled (unsigned, cumulative), m.
    pub distance_m: f64,
}

/// The virtual tractor.
#[derive(Debug, Clone)]
pub struct Tractor {
    profile: TractorProfile,
    vehicle: VehicleModel,
    steering: SteeringActuator,
    governor: EngineGovernor,
    transmission: Transmission,
    speed_mps: f64,
    distance_m: f64,
    /// The wheels take the commanded angle at once (fault `steering_follows_at_once`).
    steering_at_once: bool,
}

impl Tractor {
    /// A tractor at rest at the field origin heading north: engine idling, neutral, straight.
    #[must_use]
    pub fn new(profile: TractorProfile) -> Self {
        Self {
            vehicle: VehicleModel::new(profile.vehicle),
            steering: SteeringActuator::new(profile.steering, profile.wheelbase_m()),
            governor: EngineGovernor::new(profile.engine),
            transmission: Transmission::new(profile.transmission),
            profile,
            speed_mps: 0.0,
            distance_m: 0.0,
            steering_at_once: false,
        }
    }

    /// A steering actuator `factor` times as fast as the profile's (rate limit x factor,
    /// lag / factor), or one that takes the commanded angle at once (`at_once`): steering ECUs
    /// other than the profile's model, for the gateway's plausibility check.
    pub fn set_steering_response(&mut self, factor: f64, at_once: bool) {
        let mut p = self.profile.steering;
        if factor.is_finite() && factor > 0.0 {
            p.max_rate_rad_s *= factor;
            p.lag_s /= factor;
        }
        let angle = self.steering.angle_rad();
        self.steering = SteeringActuator::new(p, self.profile.wheelbase_m());
        self.steering.set_angle(angle);
        self.steering_at_once = at_once;
    }

    /// The profile the tractor was built from.
    #[must_use]
    pub fn profile(&self) -> &TractorProfile {
        &self.profile
    }

    /// The drivetrain look-up table the plant realises.
    #[must_use]
    pub fn drivetrain(&self) -> &DrivetrainTable {
        &self.profile.drivetrain
    }

    /// Places the tractor (X east, Y north, heading from north clockwise), at zero slip and yaw rate.
    ///
    /// # Errors
    /// [`PlantError::NonFiniteInput`] for non-finite values.
    pub fn set_pose(&mut self, x: f64, y: f64, heading: f64) -> Result<(), PlantError> {
        self.vehicle.set_pose(x, y, heading)
    }

    /// Puts the drivetrain in steady state at `rpm` (quantised) in `gear`, ground speed already
    /// at the table value (e.g. a scenario that starts moving).
    ///
    /// # Errors
    /// [`PlantError::GearOutOfRange`] outside 0..=gears.
    pub fn set_drive(&mut self, rpm: f64, gear: i32) -> Result<(), PlantError> {
        self.transmission.set_gear(gear)?;
        self.governor.set_rpm(rpm);
        self.speed_mps = self.profile.drivetrain.speed(self.governor.rpm(), gear);
        Ok(())
    }

    /// Advances every part by `dt` seconds under `cmds`. Non-finite commands are treated as
    /// released (safe state).
    ///
    /// # Errors
    /// [`PlantError::InvalidTimeStep`] unless dt is finite and > 0.
    pub fn step(&mut self, cmds: &PlantCommands, dt: f64) -> Result<(), PlantError> {
        check_dt(dt)?;
        if self.steering_at_once {
            let k = cmds.curvature_per_m.unwrap_or(0.0);
            self.steering
                .set_angle(self.steering.angle_for_curvature(k));
        } else {
            self.steering.step(cmds.curvature_per_m, dt)?;
        }
        self.governor.step(cmds.engine_rpm, dt)?;
        self.transmission.step(cmds.gear, self.speed_mps, dt)?;
        let target = self
            .profile
            .drivetrain
            .speed(self.governor.rpm(), self.transmission.current());
        // Exact first-order lag toward the target over dt, and its exact mean over the step.
        let tau = self.profile.vehicle.speed_lag_s;
        let (new_speed, mean_speed) = if tau > 0.0 {
            let decay = (-dt / tau).exp();
            let gap = self.speed_mps - target;
            (
                target + gap * decay,
                target + gap * tau * (1.0 - decay) / dt,
            )
        } else {
            (target, target)
        };
        self.speed_mps = new_speed;
        self.distance_m += mean_speed.abs() * dt;
        self.vehicle
            .step(self.steering.angle_rad(), mean_speed, dt)?;
        Ok(())
    }

    /// The current state.
    #[must_use]
    pub fn state(&self) -> TractorState {
        let v = self.vehicle.state();
        TractorState {
            x: v.x,
            y: v.y,
            heading: wrap_angle(v.heading),
            beta: v.beta,
            yaw_rate: v.yaw_rate,
            speed_mps: self.speed_mps,
            engine_rpm: self.governor.rpm(),
            gear_selected: self.transmission.selected(),
            gear_current: self.transmission.current(),
            wheel_angle_rad: self.steering.angle_rad(),
            estimated_curvature_per_m: self.steering.estimated_curvature_per_m(),
            distance_m: self.distance_m,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;

    fn tractor() -> Tractor {
        Tractor::new(TractorProfile::default_profile().unwrap())
    }

    #[test]
    fn starts_safe_and_stays_put_when_released() {
        let mut t = tractor();
        for _ in 0..100 {
            t.step(&PlantCommands::default(), 0.01).unwrap();
        }
        let s = t.state();
        assert_eq!((s.engine_rpm, s.gear_current, s.speed_mps), (800.0, 0, 0.0));
        assert_eq!((s.x, s.y, s.distance_m), (0.0, 0.0, 0.0));
    }

    #[test]
    fn ground_speed_follows_table_through_lag() {
        let mut t = tractor();
        t.set_drive(2000.0, 4).unwrap();
        let table_v = t.drivetrain().speed(2000.0, 4);
        assert_eq!(t.state().speed_mps, table_v);
        // Straight at steady speed: distance and pose match v t exactly.
        let cmds = PlantCommands {
            engine_rpm: Some(2000.0),
            gear: Some(4),
            curvature_per_m: Some(0.0),
        };
        for _ in 0..1000 {
            t.step(&cmds, 0.01).unwrap();
        }
        let s = t.state();
        assert!((s.distance_m - table_v * 10.0).abs() < 1e-9);
        assert!((s.y - table_v * 10.0).abs() < 1e-9 && s.x.abs() < 1e-12);
        // Speed-up to 2600 rpm: rpm slews (0.75 s), speed lags by 0.4 s, then settles exactly.
        let fast = PlantCommands {
            engine_rpm: Some(2600.0),
            ..cmds
        };
        for _ in 0..1000 {
            t.step(&fast, 0.01).unwrap();
        }
        assert!((t.state().speed_mps - 1.51).abs() < 1e-9);
    }

    #[test]
    fn lag_time_constant_of_speed() {
        let mut t = tractor();
        t.set_drive(2600.0, 4).unwrap();
        // Neutral: speed decays from 1.51 with tau = 0.4 s.
        let cmds = PlantCommands {
            engine_rpm: Some(2600.0),
            gear: Some(0),
            curvature_per_m: None,
        };
        for _ in 0..40 {
            t.step(&cmds, 0.01).unwrap();
        }
        assert!((t.state().speed_mps - 1.51 * (-1.0f64).exp()).abs() < 1e-9);
        // Distance = integral of the exponential: 1.51 * 0.4 * (1 - e^-1).
        assert!((t.state().distance_m - 1.51 * 0.4 * (1.0 - (-1.0f64).exp())).abs() < 1e-9);
    }

    #[test]
    fn releasing_every_stream_goes_to_safe_state() {
        let mut t = tractor();
        t.set_drive(2400.0, 5).unwrap();
        let cmds = PlantCommands {
            engine_rpm: Some(2400.0),
            gear: Some(5),
            curvature_per_m: Some(0.2),
        };
        for _ in 0..200 {
            t.step(&cmds, 0.01).unwrap();
        }
        assert!(t.state().wheel_angle_rad > 0.3);
        t.step(&PlantCommands::default(), 0.01).unwrap();
        assert_eq!(t.state().gear_current, 0, "neutral at once");
        for _ in 0..1000 {
            t.step(&PlantCommands::default(), 0.01).unwrap();
        }
        let s = t.state();
        assert_eq!(s.engine_rpm, 800.0);
        assert!(s.speed_mps < 1e-9);
        assert!(s.wheel_angle_rad.abs() < 1e-9);
        assert!(
            [s.x, s.y, s.heading, s.beta, s.yaw_rate]
                .iter()
                .all(|v| v.is_finite())
        );
    }

    #[test]
    fn turning_right_increases_heading() {
        let mut t = tractor();
        t.set_drive(2000.0, 4).unwrap();
        let cmds = PlantCommands {
            engine_rpm: Some(2000.0),
            gear: Some(4),
            curvature_per_m: Some(0.1),
        };
        for _ in 0..500 {
            t.step(&cmds, 0.01).unwrap();
        }
        let s = t.state();
        assert!(s.heading > 0.0 && s.x > 0.0, "{s:?}");
        assert!((s.estimated_curvature_per_m - 0.1).abs() < 1e-6);
        // The path curvature r / V is close to the commanded one (mild understeer at 1.2 m/s).
        assert!(((s.yaw_rate / s.speed_mps) - 0.1).abs() < 0.01, "{s:?}");
    }

    #[test]
    fn rejects_bad_step_and_drive() {
        let mut t = tractor();
        assert!(matches!(
            t.step(&PlantCommands::default(), 0.0),
            Err(PlantError::InvalidTimeStep { .. })
        ));
        assert!(matches!(
            t.set_drive(2000.0, 9),
            Err(PlantError::GearOutOfRange { .. })
        ));
        let garbage = PlantCommands {
            engine_rpm: Some(f64::NAN),
            gear: Some(3),
            curvature_per_m: Some(f64::INFINITY),
        };
        t.step(&garbage, 0.01).unwrap();
        assert_eq!(t.state().engine_rpm, 800.0);
        assert_eq!(t.state().wheel_angle_rad, 0.0);
    }
}
