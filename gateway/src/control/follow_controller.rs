//! The FOLLOW controllers behind one trait: the paper's sliding-mode controller (Eqs. 5-13)
//! and its PD baseline (Eqs. 29-30), both steering the slave to its target point at distance d
//! and relative angle gamma from the (predicted) master.

use serde::{Deserialize, Serialize};

use super::error::{ControlError, ensure_finite, ensure_non_negative};
use super::pd_follow::{PdFollowGains, pd_lateral_steer, pd_speed};
use super::point_follower::{FollowErrors, follow_errors};
use super::sliding_mode::{LateralSmc, LateralSmcGains, SpacingSmc, SpacingSmcGains};
use super::vehicle::{VehicleGeometry, VehicleMotion};

/// Everything a FOLLOW step needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FollowInput {
    /// The slave: COG pose, speed and yaw rate (measured, or `V tan(delta) / l`).
    pub slave: VehicleMotion,
    /// The master as predicted for now (pose, speed, yaw rate).
    pub master: VehicleMotion,
    /// Commanded spacing d, m (paper: 2 m).
    pub d_m: f64,
    /// Commanded relative angle gamma, rad, 0 = directly behind, > 0 = to the master's right
    /// (paper: 45 deg).
    pub gamma_rad: f64,
    /// The slave's geometry.
    pub geometry: VehicleGeometry,
}

impl FollowInput {
    /// Errors on any non-finite field, a negative d or a bad geometry.
    pub fn validate(&self) -> Result<(), ControlError> {
        self.slave.validate("slave motion")?;
        self.master.validate("master motion")?;
        ensure_non_negative("d_m", self.d_m)?;
        ensure_finite("gamma_rad", self.gamma_rad)?;
        self.geometry.validate()
    }

    /// Validate, then the errors to the target point (Eq. 5) with look-ahead `d_s_m`.
    pub fn errors(&self, d_s_m: f64) -> Result<FollowErrors, ControlError> {
        self.validate()?;
        follow_errors(
            &self.slave,
            &self.master,
            self.d_m,
            self.gamma_rad,
            self.geometry.cog_to_rear_axle_m,
            d_s_m,
        )
    }
}

/// One FOLLOW step's commands and errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowOutput {
    /// Steering command, rad (> 0 = right), within the steering limit.
    pub steer_rad: f64,
    /// Speed command, m/s, >= 0.
    pub speed_mps: f64,
    /// eps_c, m (> 0 = slave right of its line).
    pub lateral_error: f64,
    /// eta, m (> 0 = slave behind its target).
    pub spacing_error: f64,
}

impl FollowOutput {
    /// The output for an invalid input: stop, steer straight, errors unknown (NaN).
    pub const STOP: FollowOutput = FollowOutput {
        steer_rad: 0.0,
        speed_mps: 0.0,
        lateral_error: f64::NAN,
        spacing_error: f64::NAN,
    };
}

/// A FOLLOW controller.
pub trait FollowController {
    /// One step over the control interval `dt` (s), or the input's validation error.
    fn try_step(&mut self, input: &FollowInput, dt: f64) -> Result<FollowOutput, ControlError>;

    /// One step over `dt` (s). An invalid input gives [`FollowOutput::STOP`] and leaves the
    /// controller's state unchanged; use [`FollowController::try_step`] to see why.
    fn step(&mut self, input: &FollowInput, dt: f64) -> FollowOutput {
        self.try_step(input, dt).unwrap_or(FollowOutput::STOP)
    }

    /// Clears the controller's states (integrals, speed offset).
    fn reset(&mut self);

    /// A short name for logs and reports.
    fn name(&self) -> &'static str;
}

/// Gains of [`SlidingModeFollow`], see [`LateralSmcGains`] and [`SpacingSmcGains`].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct SlidingModeGains {
    /// Lateral loop (Eqs. 6-9).
    pub lateral: LateralSmcGains,
    /// Spacing loop (Eqs. 10-13).
    pub spacing: SpacingSmcGains,
}

/// The paper's sliding-mode FOLLOW controller.
#[derive(Debug, Clone, PartialEq)]
pub struct SlidingModeFollow {
    lateral: LateralSmc,
    spacing: SpacingSmc,
}

impl SlidingModeFollow {
    /// A controller with validated gains.
    pub fn new(gains: SlidingModeGains) -> Result<Self, ControlError> {
        Ok(Self {
            lateral: LateralSmc::new(gains.lateral)?,
            spacing: SpacingSmc::new(gains.spacing)?,
        })
    }

    /// The lateral loop.
    #[must_use]
    pub fn lateral(&self) -> &LateralSmc {
        &self.lateral
    }

    /// The spacing loop.
    #[must_use]
    pub fn spacing(&self) -> &SpacingSmc {
        &self.spacing
    }
}

impl FollowController for SlidingModeFollow {
    fn try_step(&mut self, input: &FollowInput, dt: f64) -> Result<FollowOutput, ControlError> {
        let e = input.errors(self.lateral.gains().lookahead_m)?;
        let lat = self.lateral.step(
            e.eps_s,
            e.eps_s_dot,
            input.slave.speed_mps,
            &input.geometry,
            dt,
        );
        let spc = self
            .spacing
            .step(e.eta, e.eta_dot, input.master.speed_mps, dt);
        Ok(FollowOutput {
            steer_rad: lat.steer_rad,
            speed_mps: spc.speed_mps,
            lateral_error: e.eps_c,
            spacing_error: e.eta,
        })
    }

    fn reset(&mut self) {
        self.lateral.reset();
        self.spacing.reset();
    }

    fn name(&self) -> &'static str {
        "sliding-mode"
    }
}

/// The PD FOLLOW baseline (Eqs. 29-30); stateless.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdFollow {
    gains: PdFollowGains,
}

impl PdFollow {
    /// A controller with validated gains.
    pub fn new(gains: PdFollowGains) -> Result<Self, ControlError> {
        gains.validate()?;
        Ok(Self { gains })
    }

    /// The gains.
    #[must_use]
    pub fn gains(&self) -> &PdFollowGains {
        &self.gains
    }
}

impl FollowController for PdFollow {
    fn try_step(&mut self, input: &FollowInput, _dt: f64) -> Result<FollowOutput, ControlError> {
        let e = input.errors(0.0)?;
        Ok(FollowOutput {
            steer_rad: pd_lateral_steer(
                &self.gains,
                e.heading_error,
                e.eps_c,
                input.geometry.max_steer_rad,
            ),
            speed_mps: pd_speed(&self.gains, input.master.speed_mps, e.eta, e.eta_dot),
            lateral_error: e.eps_c,
            spacing_error: e.eta,
        })
    }

    fn reset(&mut self) {}

    fn name(&self) -> &'static str {
        "pd"
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use crate::control::point_follower::target_point;
    use crate::control::pose::Pose;
    use std::f64::consts::FRAC_PI_4;

    fn input_with_offset(lateral: f64, behind: f64) -> FollowInput {
        let master = VehicleMotion {
            pose: Pose::new(0.0, 0.0, 0.0),
            speed_mps: 1.0,
            yaw_rate_radps: 0.0,
        };
        let t = target_point(&master.pose, 2.0, FRAC_PI_4);
        FollowInput {
            slave: VehicleMotion {
                pose: Pose::new(t.x + lateral, t.y - behind, 0.0),
                speed_mps: 1.0,
                yaw_rate_radps: 0.0,
            },
            master,
            d_m: 2.0,
            gamma_rad: FRAC_PI_4,
            geometry: VehicleGeometry::default(),
        }
    }

    fn controllers() -> Vec<Box<dyn FollowController>> {
        vec![
            Box::new(SlidingModeFollow::new(SlidingModeGains::default()).unwrap()),
            Box::new(PdFollow::new(PdFollowGains::default()).unwrap()),
        ]
    }

    #[test]
    fn on_target_holds_the_masters_speed() {
        for mut c in controllers() {
            let o = c.step(&input_with_offset(0.0, 0.0), 0.1);
            assert!(o.steer_rad.abs() < 1e-12, "{}", c.name());
            assert!((o.speed_mps - 1.0).abs() < 1e-12, "{}", c.name());
            assert!(o.lateral_error.abs() < 1e-12 && o.spacing_error.abs() < 1e-12);
        }
    }

    #[test]
    fn right_and_behind_steers_left_and_speeds_up() {
        for mut c in controllers() {
            let o = c.step(&input_with_offset(1.0, 1.0), 0.1);
            assert!(o.steer_rad < 0.0, "{}", c.name());
            assert!(o.speed_mps > 1.0, "{}", c.name());
            assert!((o.lateral_error - 1.0).abs() < 1e-12 && (o.spacing_error - 1.0).abs() < 1e-12);
            c.reset();
        }
    }

    #[test]
    fn invalid_input_stops_without_touching_state() {
        let mut c = SlidingModeFollow::new(SlidingModeGains::default()).unwrap();
        c.step(&input_with_offset(0.1, 0.1), 0.1);
        let before = c.clone();
        let mut bad = input_with_offset(0.1, 0.1);
        bad.master.speed_mps = f64::NAN;
        let o = c.step(&bad, 0.1);
        assert_eq!((o.steer_rad, o.speed_mps), (0.0, 0.0));
        assert!(o.lateral_error.is_nan());
        assert_eq!(c, before);
        assert!(matches!(
            c.try_step(&bad, 0.1),
            Err(ControlError::NonFinite { .. })
        ));
    }

    #[test]
    fn names_and_gain_config() {
        assert_eq!(
            SlidingModeFollow::new(SlidingModeGains::default())
                .unwrap()
                .name(),
            "sliding-mode"
        );
        assert_eq!(
            PdFollow::new(PdFollowGains::default()).unwrap().name(),
            "pd"
        );
        let g: SlidingModeGains =
            toml::from_str("[lateral]\np1 = 1.5\n[spacing]\nq2 = 0.3\n").unwrap();
        assert_eq!(g.lateral.p1, 1.5);
        assert_eq!(g.spacing.q2, 0.3);
        assert_eq!(g.spacing.q1, SpacingSmcGains::default().q1);
    }
}
