//! The PD FOLLOW baseline (paper Eqs. 29-30).
//!
//! Lateral: `delta = -(alpha_d (phi_s - phi_m) + beta_d eps_c)` (Eq. 29) — as printed, with our
//! signs (eps_c > 0 = right, delta > 0 = right): right of the line or heading right of the
//! master steers left. Spacing: `V_s = V_m + alpha_v eta_dot + beta_v eta` (Eq. 30) — as
//! printed, with eta > 0 = behind: behind or falling behind speeds up. Linearised, the spacing
//! loop is first order with time constant `(1 + alpha_v) / beta_v`.

use serde::{Deserialize, Serialize};

use super::error::{ControlError, ensure_non_negative, ensure_positive};

/// PD FOLLOW gains. Defaults: alpha_d = 1.5 rad/rad, beta_d = 0.4 rad/m, alpha_v = 0.2,
/// beta_v = 0.5 1/s, speed at most 2.5 m/s.
///
/// Origin: linearised on the kinematic vehicle (`eps_c' = V psi`, `psi' = V delta / l`) Eq. 29
/// gives `s^2 + (V alpha_d / l) s + V^2 beta_d / l`, i.e. `zeta = alpha_d / (2 sqrt(beta_d l))`
/// = 0.82 for l = 2.1 m at any speed, and w_n = 0.22 rad/s at 0.5 m/s: a conventional
/// well-damped guidance PD, NOT detuned for the comparison. A PD matched to the sliding-mode
/// loop's w_n (alpha_d = 3.95, beta_d = 1.54) reaches 0.285 m RMS lateral in `scenario follow`
/// against the sliding mode's 0.269 m, so the ordering does not hinge on this choice. The
/// spacing loop (Eq. 30) is first order with time constant `(1 + alpha_v) / beta_v` = 2.4 s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct PdFollowGains {
    /// alpha_delta of Eq. 29, rad per rad.
    pub alpha_delta: f64,
    /// beta_delta of Eq. 29, rad per m.
    pub beta_delta: f64,
    /// alpha_v of Eq. 30, (m/s) per (m/s).
    pub alpha_v: f64,
    /// beta_v of Eq. 30, 1/s.
    pub beta_v: f64,
    /// Speed command ceiling, m/s.
    pub max_speed_mps: f64,
}

impl Default for PdFollowGains {
    fn default() -> Self {
        Self {
            alpha_delta: 1.5,
            beta_delta: 0.4,
            alpha_v: 0.2,
            beta_v: 0.5,
            max_speed_mps: 2.5,
        }
    }
}

impl PdFollowGains {
    /// Errors on a non-finite or negative gain, or a non-positive speed ceiling.
    pub fn validate(&self) -> Result<(), ControlError> {
        ensure_non_negative("alpha_delta", self.alpha_delta)?;
        ensure_non_negative("beta_delta", self.beta_delta)?;
        ensure_non_negative("alpha_v", self.alpha_v)?;
        ensure_non_negative("beta_v", self.beta_v)?;
        ensure_positive("max_speed_mps", self.max_speed_mps)?;
        Ok(())
    }
}

/// Eq. 29, clamped to +-`max_steer_rad`. `heading_error = wrap(phi_s - phi_m)`.
#[must_use]
pub fn pd_lateral_steer(
    gains: &PdFollowGains,
    heading_error: f64,
    eps_c: f64,
    max_steer_rad: f64,
) -> f64 {
    let delta = -(gains.alpha_delta * heading_error + gains.beta_delta * eps_c);
    let limit = max_steer_rad.abs();
    if delta.is_finite() {
        delta.clamp(-limit, limit)
    } else {
        0.0
    }
}

/// Eq. 30, clamped to `[0, max_speed]`; a non-finite result gives 0.
#[must_use]
pub fn pd_speed(gains: &PdFollowGains, master_speed_mps: f64, eta: f64, eta_dot: f64) -> f64 {
    let v = master_speed_mps + gains.alpha_v * eta_dot + gains.beta_v * eta;
    if v.is_finite() {
        v.clamp(0.0, gains.max_speed_mps)
    } else {
        0.0
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;

    #[test]
    fn eq29_signs_and_clamp() {
        let g = PdFollowGains::default();
        assert!((pd_lateral_steer(&g, 0.0, 0.5, 1.0) + 0.2).abs() < 1e-12);
        assert!((pd_lateral_steer(&g, 0.1, 0.0, 1.0) + 0.15).abs() < 1e-12);
        assert!(pd_lateral_steer(&g, 0.0, -0.5, 1.0) > 0.0);
        assert!((pd_lateral_steer(&g, 0.0, 10.0, 0.6) + 0.6).abs() < 1e-12);
        assert_eq!(pd_lateral_steer(&g, f64::NAN, 0.0, 0.6), 0.0);
    }

    #[test]
    fn eq30_signs_and_clamp() {
        let g = PdFollowGains::default();
        assert!((pd_speed(&g, 1.0, 0.4, 0.1) - (1.0 + 0.02 + 0.2)).abs() < 1e-12);
        assert!(pd_speed(&g, 1.0, -0.4, 0.0) < 1.0);
        assert_eq!(pd_speed(&g, 0.0, -5.0, 0.0), 0.0);
        assert_eq!(pd_speed(&g, 2.4, 5.0, 0.0), g.max_speed_mps);
    }

    #[test]
    fn gains_validate() {
        assert!(PdFollowGains::default().validate().is_ok());
        assert!(
            PdFollowGains {
                beta_v: -0.1,
                ..PdFollowGains::default()
            }
            .validate()
            .is_err()
        );
    }
}
