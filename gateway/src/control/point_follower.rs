//! FOLLOW geometry (paper Figs. 1, 4, 5; Eq. 5): the slave's target point at distance d and
//! relative angle gamma from the master, and the slave's errors to it.
//!
//! In the master's frame (X right, Y ahead, as Eq. 2) the target is at
//! `X = d sin(gamma)`, `Y = -d cos(gamma)`: gamma = 0 is directly behind the master, positive
//! gamma towards its right (paper: d = 2 m, gamma = 45 deg).
//!
//! Errors (signs ours):
//! - `eps_c`: lateral deviation of the slave's COG from the line through the target parallel to
//!   the master's heading, positive = slave to the RIGHT of it;
//! - `eps_s = eps_c + d_s (phi_s - phi_m)` (Eq. 5): the same at a point d_s ahead of the COG;
//! - `eta`: spacing error along the master's heading, positive = slave BEHIND its target.
//!
//! Rates are computed analytically from the two vehicles' motion (no differencing of the 2 Hz
//! master updates): the slave's COG velocity is the kinematic no-slip estimate
//! `V_s forward + b r_s right` (b = COG to rear axle), the target's velocity
//! `V_m forward_m + r_m x offset`.

use nalgebra::Vector2;

use super::error::{ControlError, ensure_finite, ensure_non_negative};
use super::pose::{Pose, wrap_angle};
use super::vehicle::VehicleMotion;

/// The slave's errors to its FOLLOW target point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FollowErrors {
    /// The target point `(east, north)`.
    pub target: Vector2<f64>,
    /// Heading error `wrap(phi_s - phi_m)`, rad.
    pub heading_error: f64,
    /// COG lateral error, m (> 0 = right).
    pub eps_c: f64,
    /// Look-ahead lateral error of Eq. 5, m (> 0 = right).
    pub eps_s: f64,
    /// Spacing error, m (> 0 = behind).
    pub eta: f64,
    /// d eps_c / dt, m/s.
    pub eps_c_dot: f64,
    /// d eps_s / dt, m/s.
    pub eps_s_dot: f64,
    /// d eta / dt, m/s.
    pub eta_dot: f64,
}

/// The target point of the slave in world coordinates.
#[must_use]
pub fn target_point(master: &Pose, d_m: f64, gamma_rad: f64) -> Vector2<f64> {
    let (x_t, y_t) = (d_m * gamma_rad.sin(), -d_m * gamma_rad.cos());
    master.position() + master.right() * x_t + master.forward() * y_t
}

/// The errors of `slave` to its target behind `master`; `b_m` is the slave's COG-to-rear-axle
/// distance and `d_s_m` the look-ahead of Eq. 5.
pub fn follow_errors(
    slave: &VehicleMotion,
    master: &VehicleMotion,
    d_m: f64,
    gamma_rad: f64,
    b_m: f64,
    d_s_m: f64,
) -> Result<FollowErrors, ControlError> {
    slave.validate("slave motion")?;
    master.validate("master motion")?;
    ensure_non_negative("d_m", d_m)?;
    ensure_finite("gamma_rad", gamma_rad)?;
    ensure_non_negative("b_m", b_m)?;
    ensure_non_negative("d_s_m", d_s_m)?;

    let (x_t, y_t) = (d_m * gamma_rad.sin(), -d_m * gamma_rad.cos());
    let f_m = master.pose.forward();
    let r_m = master.pose.right();
    let target = master.pose.position() + r_m * x_t + f_m * y_t;
    let rel = slave.pose.position() - target;
    let heading_error = wrap_angle(slave.pose.heading - master.pose.heading);
    let eps_c = r_m.dot(&rel);
    let eta = -f_m.dot(&rel);
    let eps_s = eps_c + d_s_m * heading_error; // Eq. 5

    let w_m = master.yaw_rate_radps;
    let v_s =
        slave.pose.forward() * slave.speed_mps + slave.pose.right() * (b_m * slave.yaw_rate_radps);
    // d/dt r_m = -w f_m, d/dt f_m = w r_m (heading clockwise).
    let v_t = f_m * master.speed_mps + (f_m * (-x_t) + r_m * y_t) * w_m;
    let dv = v_s - v_t;
    let eps_c_dot = r_m.dot(&dv) + w_m * eta;
    let eta_dot = -f_m.dot(&dv) - w_m * eps_c;
    let eps_s_dot = eps_c_dot + d_s_m * (slave.yaw_rate_radps - w_m);
    Ok(FollowErrors {
        target,
        heading_error,
        eps_c,
        eps_s,
        eta,
        eps_c_dot,
        eps_s_dot,
        eta_dot,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

    fn motion(x: f64, y: f64, h: f64, v: f64, w: f64) -> VehicleMotion {
        VehicleMotion {
            pose: Pose::new(x, y, h),
            speed_mps: v,
            yaw_rate_radps: w,
        }
    }

    #[test]
    fn target_point_matches_the_papers_geometry() {
        // Master at the origin facing north, d = 2 m, gamma = 45 deg: behind and to the right.
        let t = target_point(&Pose::new(0.0, 0.0, 0.0), 2.0, FRAC_PI_4);
        assert!((t - Vector2::new(2f64.sqrt(), -(2f64.sqrt()))).norm() < 1e-12);
        // gamma = 0: directly behind.
        let t = target_point(&Pose::new(0.0, 0.0, 0.0), 2.0, 0.0);
        assert!((t - Vector2::new(0.0, -2.0)).norm() < 1e-12);
        // Master facing east: behind is west, right is south.
        let t = target_point(&Pose::new(0.0, 0.0, FRAC_PI_2), 2.0, FRAC_PI_2);
        assert!((t - Vector2::new(0.0, -2.0)).norm() < 1e-12);
    }

    #[test]
    fn error_signs() {
        let m = motion(0.0, 0.0, 0.0, 1.0, 0.0);
        let t = target_point(&m.pose, 2.0, FRAC_PI_4);
        // 2 m to the right of the target and 0.5 m behind it, heading 5 deg right.
        let h = 5f64.to_radians();
        let s = motion(t.x + 2.0, t.y - 0.5, h, 1.0, 0.0);
        let e = follow_errors(&s, &m, 2.0, FRAC_PI_4, 1.2, 1.5).unwrap();
        assert!((e.eps_c - 2.0).abs() < 1e-12);
        assert!((e.eta - 0.5).abs() < 1e-12);
        assert!((e.heading_error - h).abs() < 1e-12);
        assert!((e.eps_s - (2.0 + 1.5 * h)).abs() < 1e-12);
        // Slave heading right of the master: drifting right; same speed along: eta shrinking a bit.
        assert!((e.eps_c_dot - h.sin()).abs() < 1e-12);
        assert!((e.eta_dot - (1.0 - h.cos())).abs() < 1e-12);
    }

    #[test]
    fn rates_match_finite_differences() {
        // Both vehicles turning: compare the analytic rates with a small time step.
        let m0 = motion(3.0, -2.0, 0.4, 1.2, 0.05);
        let s0 = motion(2.0, -5.0, 0.6, 0.9, -0.08);
        let (d, g, b, ds) = (2.0, FRAC_PI_4, 1.2, 1.5);
        let e0 = follow_errors(&s0, &m0, d, g, b, ds).unwrap();
        let h = 1e-6;
        let adv = |v: &VehicleMotion, lateral: f64| {
            let p =
                v.pose.position() + (v.pose.forward() * v.speed_mps + v.pose.right() * lateral) * h;
            VehicleMotion {
                pose: Pose::new(p.x, p.y, v.pose.heading + v.yaw_rate_radps * h),
                ..*v
            }
        };
        let e1 = follow_errors(
            &adv(&s0, b * s0.yaw_rate_radps),
            &adv(&m0, 0.0),
            d,
            g,
            b,
            ds,
        )
        .unwrap();
        assert!(((e1.eps_c - e0.eps_c) / h - e0.eps_c_dot).abs() < 1e-5);
        assert!(((e1.eta - e0.eta) / h - e0.eta_dot).abs() < 1e-5);
        assert!(((e1.eps_s - e0.eps_s) / h - e0.eps_s_dot).abs() < 1e-5);
    }

    #[test]
    fn invalid_inputs_are_errors() {
        let m = motion(0.0, 0.0, 0.0, 1.0, 0.0);
        let s = motion(f64::NAN, 0.0, 0.0, 1.0, 0.0);
        assert!(follow_errors(&s, &m, 2.0, 0.0, 1.2, 1.5).is_err());
        assert!(follow_errors(&m, &m, -1.0, 0.0, 1.2, 1.5).is_err());
    }
}
