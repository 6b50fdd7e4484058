//! Path-following steering, paper Eq. 25: `delta = k_phi * dphi + k_p * eps`.
//!
//! Sign convention (ours): `dphi = wrap(path_heading - heading)` and `eps = -lateral_error`
//! (lateral error positive = vehicle right of the path). Both terms steer back to the path:
//! right of the path -> eps < 0 -> delta < 0 (steer left); heading turned right of the path
//! -> dphi < 0 -> steer left. The result is clamped to +-max steering angle.
//!
//! Our addition (the paper has none): the offset term `k_p * eps` is limited to what
//! `k_phi` times [`MAX_INTERCEPT_RAD`] balances, so far off the path (> 3.9 m with the default
//! gains) the vehicle heads back at up to a 45 deg intercept instead of circling: unlimited,
//! `0.3 rad/m * 30 m = 9 rad` outweighs any heading error and holds full lock for ever.

use serde::{Deserialize, Serialize};

use super::error::{ControlError, ensure_finite, ensure_non_negative, ensure_positive};
use super::pose::wrap_angle;

/// Largest intercept angle towards the path the offset term may ask for, rad (45 deg).
pub const MAX_INTERCEPT_RAD: f64 = std::f64::consts::FRAC_PI_4;

/// Gains of Eq. 25. Defaults: `k_phi = 1.5` rad/rad, `k_p = 0.3` rad/m. With a kinematic
/// vehicle of wheelbase 2.5 m at 1 m/s they give a lateral mode with natural frequency about
/// 0.35 rad/s and damping about 0.87 (`s^2 + V k_phi / l s + V^2 k_p / l`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PdSteeringGains {
    /// Heading-error gain k_phi, rad per rad.
    pub k_phi: f64,
    /// Offset gain k_p, rad per m.
    pub k_p: f64,
}

impl Default for PdSteeringGains {
    fn default() -> Self {
        Self {
            k_phi: 1.5,
            k_p: 0.3,
        }
    }
}

impl PdSteeringGains {
    /// Errors unless both gains are finite and >= 0.
    pub fn validate(&self) -> Result<(), ControlError> {
        ensure_non_negative("k_phi", self.k_phi)?;
        ensure_non_negative("k_p", self.k_p)?;
        Ok(())
    }
}

/// Eq. 25 with its steering limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PdSteering {
    gains: PdSteeringGains,
    max_steer_rad: f64,
}

impl PdSteering {
    /// Validated gains and a positive steering limit, rad.
    pub fn new(gains: PdSteeringGains, max_steer_rad: f64) -> Result<Self, ControlError> {
        gains.validate()?;
        ensure_positive("max_steer_rad", max_steer_rad)?;
        Ok(Self {
            gains,
            max_steer_rad,
        })
    }

    /// The gains in use.
    #[must_use]
    pub fn gains(&self) -> PdSteeringGains {
        self.gains
    }

    /// The steering limit, rad.
    #[must_use]
    pub fn max_steer_rad(&self) -> f64 {
        self.max_steer_rad
    }

    /// Steering angle (rad, > 0 = right) for the vehicle's heading against the path heading and
    /// its lateral error (m, > 0 = right of the path).
    pub fn steer(
        &self,
        path_heading: f64,
        heading: f64,
        lateral_error: f64,
    ) -> Result<f64, ControlError> {
        ensure_finite("path_heading", path_heading)?;
        ensure_finite("heading", heading)?;
        ensure_finite("lateral_error", lateral_error)?;
        let dphi = wrap_angle(path_heading - heading);
        let eps = -lateral_error;
        let offset_limit = self.gains.k_phi * MAX_INTERCEPT_RAD;
        let offset = (self.gains.k_p * eps).clamp(-offset_limit, offset_limit);
        let delta = self.gains.k_phi * dphi + offset; // Eq. 25, offset term limited
        Ok(delta.clamp(-self.max_steer_rad, self.max_steer_rad))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

    fn pd() -> PdSteering {
        PdSteering::new(
            PdSteeringGains {
                k_phi: 1.0,
                k_p: 0.5,
            },
            0.6,
        )
        .unwrap()
    }

    #[test]
    fn right_of_path_steers_left() {
        let d = pd().steer(0.0, 0.0, 0.4).unwrap();
        assert!((d + 0.2).abs() < 1e-12);
    }

    #[test]
    fn heading_right_of_path_steers_left() {
        let d = pd().steer(0.0, 0.1, 0.0).unwrap();
        assert!((d + 0.1).abs() < 1e-12);
        // Across the +-pi seam the wrapped difference is used.
        let d = pd().steer(3.1, -3.1, 0.0).unwrap();
        assert!(d < 0.0 && d > -0.1);
    }

    #[test]
    fn output_is_clamped() {
        assert!((pd().steer(0.0, 0.0, 10.0).unwrap() + 0.6).abs() < 1e-12);
        assert!((pd().steer(0.0, 0.0, -10.0).unwrap() - 0.6).abs() < 1e-12);
    }

    #[test]
    fn far_off_the_path_it_intercepts_at_45_deg_instead_of_circling() {
        let pd = PdSteering::new(PdSteeringGains::default(), 1.0).unwrap();
        // 30 m left of a north path, heading 45 deg right (towards it): steering 0.
        let d = pd.steer(0.0, FRAC_PI_4, -30.0).unwrap();
        assert!(d.abs() < 1e-12, "{d}");
        // Heading west, away from it: full right.
        assert!((pd.steer(0.0, -FRAC_PI_2, -30.0).unwrap() - 1.0).abs() < 1e-12);
        // Within 3.9 m Eq. 25 as written: 1.5 * 0 + 0.3 * 2.
        assert!((pd.steer(0.0, 0.0, -2.0).unwrap() - 0.6).abs() < 1e-12);
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(pd().steer(f64::NAN, 0.0, 0.0).is_err());
        assert!(
            PdSteering::new(
                PdSteeringGains {
                    k_phi: -1.0,
                    k_p: 0.1
                },
                0.5
            )
            .is_err()
        );
        assert!(PdSteering::new(PdSteeringGains::default(), 0.0).is_err());
    }
}
