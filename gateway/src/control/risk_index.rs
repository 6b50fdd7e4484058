//! Collision risk index (paper Eqs. 2-4).
//!
//! Eq. 2 rotates the slave's offset from the master into the master's frame: X to the master's
//! right, Y ahead of it (with heading from north, clockwise). Eqs. 3-4: a 2-D normal with
//! standard deviations sigma_x (lateral) and sigma_y (longitudinal), normalised by its peak,
//! so `risk = exp(-(X^2/sigma_x^2 + Y^2/sigma_y^2) / 2)`, 1.0 at contact.

use nalgebra::{Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use super::error::{ControlError, ensure_finite, ensure_positive};
use super::pose::Pose;

/// Shape of the risk index. Defaults: the paper's sigma_x = 10 m, sigma_y = 20 m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RiskParams {
    /// Lateral standard deviation sigma_x (master's right), m.
    pub sigma_x_m: f64,
    /// Longitudinal standard deviation sigma_y (master's forward), m.
    pub sigma_y_m: f64,
}

impl Default for RiskParams {
    fn default() -> Self {
        Self {
            sigma_x_m: 10.0,
            sigma_y_m: 20.0,
        }
    }
}

impl RiskParams {
    /// Errors unless both deviations are finite and > 0.
    pub fn validate(&self) -> Result<(), ControlError> {
        ensure_positive("sigma_x_m", self.sigma_x_m)?;
        ensure_positive("sigma_y_m", self.sigma_y_m)?;
        Ok(())
    }
}

/// Eq. 2: the point `(x, y)` in the master's frame, `(X right, Y ahead)`.
#[must_use]
pub fn to_master_frame(master: &Pose, x: f64, y: f64) -> Vector2<f64> {
    let (s, c) = master.heading.sin_cos();
    let rotation = Matrix2::new(c, -s, s, c);
    rotation * Vector2::new(x - master.x, y - master.y)
}

/// Eqs. 3-4 evaluated in the master's frame: `P(X, Y) / P(0, 0)`.
#[must_use]
pub fn risk_in_master_frame(params: &RiskParams, local: Vector2<f64>) -> f64 {
    let qx = local.x / params.sigma_x_m;
    let qy = local.y / params.sigma_y_m;
    (-0.5 * (qx * qx + qy * qy)).exp()
}

/// The risk index of the slave at `(x, y)` given the master's pose (Eqs. 1-4), in [0, 1].
pub fn risk_index(params: &RiskParams, master: &Pose, x: f64, y: f64) -> Result<f64, ControlError> {
    params.validate()?;
    master.validate("master pose")?;
    ensure_finite("slave x", x)?;
    ensure_finite("slave y", y)?;
    Ok(risk_in_master_frame(params, to_master_frame(master, x, y)))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn eq2_matches_the_paper_facts() {
        let m = Pose::new(100.0, 200.0, 0.0);
        let l = to_master_frame(&m, 103.0, 204.0);
        assert!((l - Vector2::new(3.0, 4.0)).norm() < 1e-12);
        // Facing east: X = -dy, Y = dx.
        let m = Pose::new(100.0, 200.0, FRAC_PI_2);
        let l = to_master_frame(&m, 103.0, 204.0);
        assert!((l - Vector2::new(-4.0, 3.0)).norm() < 1e-12);
    }

    #[test]
    fn paper_risk_numbers() {
        let p = RiskParams::default();
        let m = Pose::new(0.0, 0.0, 0.0);
        // 12.5 m straight to the side: 0.458 (paper Fig. 10: 0.46).
        assert!((risk_index(&p, &m, 12.5, 0.0).unwrap() - 0.458).abs() < 5e-4);
        // 12.6 m: 0.452.
        assert!((risk_index(&p, &m, 12.6, 0.0).unwrap() - 0.452).abs() < 5e-4);
        // Contact: 1.0.
        assert!((risk_index(&p, &m, 0.0, 0.0).unwrap() - 1.0).abs() < 1e-12);
        // 20 m ahead is one sigma_y: exp(-0.5).
        assert!((risk_index(&p, &m, 0.0, 20.0).unwrap() - (-0.5f64).exp()).abs() < 1e-12);
    }

    #[test]
    fn lateral_axis_follows_the_master_heading() {
        let p = RiskParams::default();
        // Master facing east; the slave 12.5 m north of it is 12.5 m to its left: same risk.
        let m = Pose::new(0.0, 0.0, FRAC_PI_2);
        assert!((risk_index(&p, &m, 0.0, 12.5).unwrap() - 0.458).abs() < 5e-4);
        // 12.5 m east of it is 12.5 m ahead: higher risk (sigma_y is larger).
        assert!(risk_index(&p, &m, 12.5, 0.0).unwrap() > 0.8);
    }

    #[test]
    fn invalid_inputs_are_errors() {
        let m = Pose::new(0.0, 0.0, 0.0);
        let bad = RiskParams {
            sigma_x_m: 0.0,
            sigma_y_m: 20.0,
        };
        assert!(matches!(
            risk_index(&bad, &m, 1.0, 1.0),
            Err(ControlError::NotPositive { .. })
        ));
        assert!(risk_index(&RiskParams::default(), &m, f64::NAN, 1.0).is_err());
    }
}
