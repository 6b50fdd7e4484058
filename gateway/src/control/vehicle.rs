//! Vehicle geometry and instantaneous motion, shared by the GOTO and FOLLOW controllers.

use serde::{Deserialize, Serialize};

use super::error::{ControlError, ensure_finite, ensure_non_negative, ensure_positive};
use super::pose::Pose;

/// The slave's geometry as the controllers need it (paper Fig. 6, Eq. 9).
///
/// Defaults are placeholders of a mid-size tractor; the real values come from the tractor
/// profile in the `dbc` crate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct VehicleGeometry {
    /// Wheelbase l, m. Default 2.5 m.
    pub wheelbase_m: f64,
    /// Distance b from the rear axle to the COG, m. Default 1.2 m.
    pub cog_to_rear_axle_m: f64,
    /// Largest steering angle magnitude, rad. Default 35 deg.
    pub max_steer_rad: f64,
}

impl Default for VehicleGeometry {
    fn default() -> Self {
        Self {
            wheelbase_m: 2.5,
            cog_to_rear_axle_m: 1.2,
            max_steer_rad: 35f64.to_radians(),
        }
    }
}

impl VehicleGeometry {
    /// Errors unless l > 0, b >= 0 and 0 < max steer < 90 deg.
    pub fn validate(&self) -> Result<(), ControlError> {
        ensure_positive("wheelbase_m", self.wheelbase_m)?;
        ensure_non_negative("cog_to_rear_axle_m", self.cog_to_rear_axle_m)?;
        ensure_positive("max_steer_rad", self.max_steer_rad)?;
        if self.max_steer_rad >= std::f64::consts::FRAC_PI_2 {
            return Err(ControlError::OutOfRange {
                what: "max_steer_rad",
                value: self.max_steer_rad,
                min: 0.0,
                max: std::f64::consts::FRAC_PI_2,
            });
        }
        Ok(())
    }

    /// Clamps a steering angle to +-max steer.
    #[must_use]
    pub fn clamp_steer(&self, steer_rad: f64) -> f64 {
        steer_rad.clamp(-self.max_steer_rad, self.max_steer_rad)
    }
}

/// A vehicle's pose with its speed along the heading and its yaw rate.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct VehicleMotion {
    /// COG pose in the world frame.
    pub pose: Pose,
    /// Forward speed, m/s.
    pub speed_mps: f64,
    /// Yaw rate, rad/s, positive = heading increasing (turning right).
    pub yaw_rate_radps: f64,
}

impl VehicleMotion {
    /// Errors if any component is non-finite; `what` names the vehicle in the error.
    pub fn validate(&self, what: &'static str) -> Result<(), ControlError> {
        self.pose.validate(what)?;
        ensure_finite(what, self.speed_mps)?;
        ensure_finite(what, self.yaw_rate_radps)?;
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;

    #[test]
    fn default_geometry_is_valid_and_clamps() {
        let g = VehicleGeometry::default();
        assert!(g.validate().is_ok());
        assert!((g.clamp_steer(1.0) - g.max_steer_rad).abs() < 1e-12);
        assert!((g.clamp_steer(-1.0) + g.max_steer_rad).abs() < 1e-12);
        assert_eq!(g.clamp_steer(0.1), 0.1);
    }

    #[test]
    fn invalid_geometry_is_rejected() {
        let g = VehicleGeometry {
            wheelbase_m: 0.0,
            ..VehicleGeometry::default()
        };
        assert!(matches!(
            g.validate(),
            Err(ControlError::NotPositive {
                what: "wheelbase_m",
                ..
            })
        ));
        let g = VehicleGeometry {
            max_steer_rad: 2.0,
            ..VehicleGeometry::default()
        };
        assert!(matches!(g.validate(), Err(ControlError::OutOfRange { .. })));
    }

    #[test]
    fn geometry_deserialises_with_defaults() {
        let g: VehicleGeometry = toml::from_str("wheelbase_m = 2.8").unwrap();
        assert_eq!(g.wheelbase_m, 2.8);
        assert_eq!(g.cog_to_rear_axle_m, 1.2);
    }
}
