//! The two-degree-of-freedom vehicle model of the paper, section 3.1 (Eqs. 14-24).
//!
//! State: lateral slip `beta` (angle of the COG velocity to the body axis, > 0 to the right) and
//! yaw rate `r` (> 0 clockwise seen from above, i.e. heading increasing = turning right), plus
//! the pose (X east, Y north, heading `phi` from north, clockwise).
//!
//! # Method
//! * Dynamic model (Eqs. 14-19): linear tyres Y = -K alpha (Eqs. 16-17), slip angles
//!   alpha_f = beta + a r / V - delta and alpha_r = beta - b r / V (Eqs. 18-19), two tyres per
//!   axle: I dr/dt = 2 a Y_f - 2 b Y_r (Eq. 14) and m V (dbeta/dt + r) = 2 Y_f + 2 Y_r (Eq. 15).
//!   This is Eq. 20 exactly; Eq. 21 as printed has `2 (a K_f - b K_r) / V r`, a typo for the
//!   `2 (a^2 K_f + b^2 K_r) / V r` that Eq. 14 gives, which is what is implemented.
//! * Pose (Eqs. 22-24 are the Euler form of): dX/dt = V sin(phi + beta),
//!   dY/dt = V cos(phi + beta), dphi/dt = r. Pose and (beta, r) are integrated together with
//!   classic fourth-order Runge-Kutta, inputs (delta, V) held over the step.
//! * Low speed: the 1/V terms make the dynamic model singular at standstill (and stiff: its
//!   eigenvalues grow like 1/V). Below [`DYNAMIC_ABOVE_MPS`] the derivatives are blended with
//!   weight w(V) (a smoothstep, w = 0 below [`KINEMATIC_BELOW_MPS`], 1 above
//!   [`DYNAMIC_ABOVE_MPS`]) into a kinematic bicycle model, whose beta and r are relaxed with
//!   time constant [`KINEMATIC_RELAXATION_S`] toward beta_k = atan(b tan(delta) / L),
//!   r_k = V cos(beta_k) tan(delta) / L (rolling without side slip; the low-speed limit of the
//!   dynamic model's steady state). The dynamic part is only evaluated where w > 0, i.e.
//!   V >= 0.25 m/s, so no division by a small V ever happens.
//! * Reversing (V < 0) uses the kinematic model only: the linear-tyre model defined on the
//!   forward velocity is meaningless (and open-loop unstable) backwards, and tractors reverse at
//!   walking pace where kinematics hold. r_k changes sign with V; beta_k does not.
//! * Step size: [`VehicleModel::step`] splits dt into equal RK4 sub-steps so that
//!   h * rho <= [`RK4_MAX_H_RHO`], with rho a Gershgorin bound on the (beta, r) Jacobian, which
//!   keeps RK4 stable and accurate at any caller dt.

use std::f64::consts::{FRAC_PI_2, PI};

use dbc::profile::VehicleParams;

use crate::error::{PlantError, check_dt};

/// Below this speed (and when reversing) the model is purely kinematic, m/s.
pub const KINEMATIC_BELOW_MPS: f64 = 0.25;
/// Above this speed the model is purely the paper's dynamic model, m/s.
pub const DYNAMIC_ABOVE_MPS: f64 = 0.5;
/// Time constant with which the kinematic part relaxes beta and r to their kinematic values, s.
/// Short against the steering lag (0.15 s), long against the RK4 step.
pub const KINEMATIC_RELAXATION_S: f64 = 0.02;
/// Largest h * (spectral-radius bound) allowed per RK4 sub-step (RK4's real stability limit is
/// 2.78; 0.5 keeps the local error small too).
pub const RK4_MAX_H_RHO: f64 = 0.5;

/// Vehicle state: pose and the two degrees of freedom.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct VehicleState {
    /// X, east, m.
    pub x: f64,
    /// Y, north, m.
    pub y: f64,
    /// phi, heading from north, clockwise, rad (wrapped to (-pi, pi] by [`VehicleModel::step`]).
    pub heading: f64,
    /// beta, lateral slip angle of the COG velocity, rad (> 0 to the right).
    pub beta: f64,
    /// r, yaw rate, rad/s (> 0 turning right).
    pub yaw_rate: f64,
    /// V, speed of the COG along its velocity, m/s (< 0 reversing); the last step's input.
    pub speed: f64,
}

/// Time derivative of the integrated part of [`VehicleState`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StateDerivative {
    /// dX/dt, m/s.
    pub x: f64,
    /// dY/dt, m/s.
    pub y: f64,
    /// dphi/dt, rad/s.
    pub heading: f64,
    /// dbeta/dt, rad/s.
    pub beta: f64,
    /// dr/dt, rad/s^2.
    pub yaw_rate: f64,
}

/// Weight of the dynamic model at speed `speed_mps` (0 = kinematic, 1 = dynamic).
#[must_use]
pub fn dynamic_weight(speed_mps: f64) -> f64 {
    let t = ((speed_mps - KINEMATIC_BELOW_MPS) / (DYNAMIC_ABOVE_MPS - KINEMATIC_BELOW_MPS))
        .clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Kinematic bicycle values (beta_k, r_k) for wheel angle `delta_rad` at speed `speed_mps`.
#[must_use]
pub fn kinematic_slip_and_yaw_rate(
    p: &VehicleParams,
    delta_rad: f64,
    speed_mps: f64,
) -> (f64, f64) {
    let l = p.wheelbase_m();
    let tan_d = delta_rad.tan();
    let beta_k = (p.cog_to_rear_axle_m * tan_d / l).atan();
    (beta_k, speed_mps * beta_k.cos() * tan_d / l)
}

/// The model's right-hand side (pure). `delta_rad` must lie inside (-pi/2, pi/2) and all inputs
/// be finite (checked by [`VehicleModel::step`]).
#[must_use]
pub fn derivatives(
    p: &VehicleParams,
    s: &VehicleState,
    delta_rad: f64,
    speed_mps: f64,
) -> StateDerivative {
    let v = speed_mps;
    let w = dynamic_weight(v);
    let mut d_beta = 0.0;
    let mut d_r = 0.0;
    if w > 0.0 {
        // Here v > KINEMATIC_BELOW_MPS > 0.
        let (a, b) = (p.cog_to_front_axle_m, p.cog_to_rear_axle_m);
        let alpha_f = s.beta + a * s.yaw_rate / v - delta_rad; // Eq. 18
        let alpha_r = s.beta - b * s.yaw_rate / v; // Eq. 19
        let y_f = -p.cornering_power_front_n_per_rad * alpha_f; // Eq. 16
        let y_r = -p.cornering_power_rear_n_per_rad * alpha_r; // Eq. 17
        d_r += w * (2.0 * a * y_f - 2.0 * b * y_r) / p.yaw_inertia_kgm2; // Eq. 14
        d_beta += w * ((2.0 * y_f + 2.0 * y_r) / (p.mass_kg * v) - s.yaw_rate); // Eq. 15
    }
    if w < 1.0 {
        let (beta_k, r_k) = kinematic_slip_and_yaw_rate(p, delta_rad, v);
        d_beta += (1.0 - w) * (beta_k - s.beta) / KINEMATIC_RELAXATION_S;
        d_r += (1.0 - w) * (r_k - s.yaw_rate) / KINEMATIC_RELAXATION_S;
    }
    let (sin_c, cos_c) = (s.heading + s.beta).sin_cos();
    StateDerivative {
        x: v * sin_c,        // Eq. 22
        y: v * cos_c,        // Eq. 23
        heading: s.yaw_rate, // Eq. 24
        beta: d_beta,
        yaw_rate: d_r,
    }
}

fn advance(s: &VehicleState, d: &StateDerivative, h: f64) -> VehicleState {
    VehicleState {
        x: s.x + h * d.x,
        y: s.y + h * d.y,
        heading: s.heading + h * d.heading,
        beta: s.beta + h * d.beta,
        yaw_rate: s.yaw_rate + h * d.yaw_rate,
        speed: s.speed,
    }
}

/// One classic RK4 step of length `h` (no sub-stepping, heading not wrapped). Same input
/// preconditions as [`derivatives`].
#[must_use]
pub fn rk4_step(
    p: &VehicleParams,
    s: &VehicleState,
    delta_rad: f64,
    speed_mps: f64,
    h: f64,
) -> VehicleState {
    let k1 = derivatives(p, s, delta_rad, speed_mps);
    let k2 = derivatives(p, &advance(s, &k1, h / 2.0), delta_rad, speed_mps);
    let k3 = derivatives(p, &advance(s, &k2, h / 2.0), delta_rad, speed_mps);
    let k4 = derivatives(p, &advance(s, &k3, h), delta_rad, speed_mps);
    let comb = |a: f64, b: f64, c: f64, d: f64| h / 6.0 * (a + 2.0 * b + 2.0 * c + d);
    VehicleState {
        x: s.x + comb(k1.x, k2.x, k3.x, k4.x),
        y: s.y + comb(k1.y, k2.y, k3.y, k4.y),
        heading: s.heading + comb(k1.heading, k2.heading, k3.heading, k4.heading),
        beta: s.beta + comb(k1.beta, k2.beta, k3.beta, k4.beta),
        yaw_rate: s.yaw_rate + comb(k1.yaw_rate, k2.yaw_rate, k3.yaw_rate, k4.yaw_rate),
        speed: speed_mps,
    }
}

/// Upper bound on the spectral radius of the model's Jacobian at speed `speed_mps`, 1/s
/// (Gershgorin row sums of the (beta, r) block, weighted as in [`derivatives`]).
#[must_use]
pub fn stiffness_bound(p: &VehicleParams, speed_mps: f64) -> f64 {
    let w = dynamic_weight(speed_mps);
    let mut rho = (1.0 - w) / KINEMATIC_RELAXATION_S;
    if w > 0.0 {
        let v = speed_mps.abs();
        let (a, b) = (p.cog_to_front_axle_m, p.cog_to_rear_axle_m);
        let (kf, kr) = (
            p.cornering_power_front_n_per_rad,
            p.cornering_power_rear_n_per_rad,
        );
        let (m, i) = (p.mass_kg, p.yaw_inertia_kgm2);
        let row_beta =
            2.0 * (kf + kr) / (m * v) + (1.0 + 2.0 * (a * kf - b * kr) / (m * v * v)).abs();
        let row_r = 2.0 * (a * kf - b * kr).abs() / i + 2.0 * (a * a * kf + b * b * kr) / (i * v);
        rho += w * row_beta.max(row_r);
    }
    // The pose rows: d(dX/dt)/d(phi, beta) etc. are bounded by 2 |V|.
    rho.max(2.0 * speed_mps.abs())
}

/// Wraps an angle to (-pi, pi].
#[must_use]
pub fn wrap_angle(a: f64) -> f64 {
    let w = a - 2.0 * PI * ((a + PI) / (2.0 * PI)).floor();
    if w <= -PI { w + 2.0 * PI } else { w }
}

/// The vehicle: parameters and state, stepped with the steering angle and speed as inputs.
#[derive(Debug, Clone)]
pub struct VehicleModel {
    params: VehicleParams,
    state: VehicleState,
}

impl VehicleModel {
    /// A vehicle at rest at the origin, heading north.
    #[must_use]
    pub fn new(params: VehicleParams) -> Self {
        Self {
            params,
            state: VehicleState::default(),
        }
    }

    /// The parameters.
    #[must_use]
    pub fn params(&self) -> &VehicleParams {
        &self.params
    }

    /// The current state.
    #[must_use]
    pub fn state(&self) -> VehicleState {
        self.state
    }

    /// Places the vehicle (X east, Y north, heading from north clockwise), zeroing beta and r.
    ///
    /// # Errors
    /// [`PlantError::NonFiniteInput`] for a non-finite value.
    pub fn set_pose(&mut self, x: f64, y: f64, heading: f64) -> Result<(), PlantError> {
        for (what, value) in [("x", x), ("y", y), ("heading", heading)] {
            finite(what, value)?;
        }
        self.state = VehicleState {
            x,
            y,
            heading: wrap_angle(heading),
            ..VehicleState::default()
        };
        Ok(())
    }

    /// Advances the model by `dt` seconds with wheel angle `delta_rad` (> 0 right) and speed
    /// `speed_mps` (< 0 reversing) held constant, using as many RK4 sub-steps as stability
    /// needs (see the module docs).
    ///
    /// # Errors
    /// [`PlantError::InvalidTimeStep`], [`PlantError::NonFiniteInput`], or
    /// [`PlantError::SteeringAngleOutOfRange`] when |delta| >= pi/2.
    pub fn step(&mut self, delta_rad: f64, speed_mps: f64, dt: f64) -> Result<(), PlantError> {
        check_dt(dt)?;
        finite("delta_rad", delta_rad)?;
        finite("speed_mps", speed_mps)?;
        if delta_rad.abs() >= FRAC_PI_2 {
            return Err(PlantError::SteeringAngleOutOfRange { delta_rad });
        }
        let rho = stiffness_bound(&self.params, speed_mps);
        // rho is finite and >= 0; at most a few thousand sub-steps for dt = 1 s.
        let n = (dt * rho / RK4_MAX_H_RHO).ceil().clamp(1.0, 1.0e6) as u32;
        let h = dt / f64::from(n);
        let mut s = self.state;
        for _ in 0..n {
            s = rk4_step(&self.params, &s, delta_rad, speed_mps, h);
        }
        s.heading = wrap_angle(s.heading);
        s.speed = speed_mps;
        self.state = s;
        Ok(())
    }
}

fn finite(what: &'static str, value: f64) -> Result<(), PlantError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(PlantError::NonFiniteInput { what, value })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use dbc::profile::TractorProfile;

    fn params() -> VehicleParams {
        TractorProfile::default_profile().unwrap().vehicle
    }

    fn all_finite(s: &VehicleState) -> bool {
        [s.x, s.y, s.heading, s.beta, s.yaw_rate, s.speed]
            .iter()
            .all(|v| v.is_finite())
    }

    #[test]
    fn straight_line_at_constant_speed_matches_closed_form() {
        let mut m = VehicleModel::new(params());
        m.set_pose(10.0, -5.0, 0.5).unwrap();
        let (v, dt) = (3.0, 0.01);
        for _ in 0..1000 {
            m.step(0.0, v, dt).unwrap();
        }
        let s = m.state();
        let t = 10.0;
        assert!((s.x - (10.0 + v * t * 0.5f64.sin())).abs() < 1e-9, "{s:?}");
        assert!((s.y - (-5.0 + v * t * 0.5f64.cos())).abs() < 1e-9, "{s:?}");
        assert!((s.heading - 0.5).abs() < 1e-12 && s.beta == 0.0 && s.yaw_rate == 0.0);
    }

    /// Runs to steady state, returns (R = V / r, centre drift of the path's circle).
    fn steady_circle(p: VehicleParams, v: f64, delta: f64) -> (f64, VehicleState, f64) {
        let mut m = VehicleModel::new(p);
        let dt = 0.01;
        for _ in 0..3000 {
            m.step(delta, v, dt).unwrap();
        }
        let centre = |s: &VehicleState, r: f64| {
            let psi = s.heading + s.beta;
            (s.x + r * psi.cos(), s.y - r * psi.sin())
        };
        let s1 = m.state();
        let radius = v / s1.yaw_rate;
        let c1 = centre(&s1, radius);
        for _ in 0..700 {
            m.step(delta, v, dt).unwrap();
        }
        let s2 = m.state();
        let c2 = centre(&s2, radius);
        (radius, s2, (c1.0 - c2.0).hypot(c1.1 - c2.1))
    }

    #[test]
    fn steady_cornering_radius_follows_understeer_gradient() {
        let default = params();
        let mut strong = default;
        strong.cornering_power_front_n_per_rad = 20_000.0;
        for p in [default, strong] {
            let a = p.stability_factor_s2_per_m2();
            assert!(a > 0.0);
            let l = p.wheelbase_m();
            for &(v, delta) in &[(2.0, 0.05), (5.0, 0.05), (8.0, 0.02)] {
                let (radius, s, drift) = steady_circle(p, v, delta);
                let expected = l / delta * (1.0 + a * v * v);
                assert!(
                    ((radius - expected) / expected).abs() < 1e-6,
                    "V {v}: R {radius} vs {expected} (A {a})"
                );
                // The COG really moves on that circle.
                assert!(drift < 1e-3 * radius, "centre drift {drift}");
                // Steady-state slip from Eqs. 20-21: beta = (b/L - m a V^2 / (2 L^2 K_r)) delta / (1 + A V^2).
                let beta = (p.cog_to_rear_axle_m / l
                    - p.mass_kg * p.cog_to_front_axle_m * v * v
                        / (2.0 * l * l * p.cornering_power_rear_n_per_rad))
                    * delta
                    / (1.0 + a * v * v);
                assert!((s.beta - beta).abs() < 1e-9, "beta {} vs {beta}", s.beta);
            }
        }
        // With the strong-understeer set the effect is large at 8 m/s (> 40 %).
        assert!(strong.stability_factor_s2_per_m2() * 64.0 > 0.4);
    }

    #[test]
    fn rk4_converges_at_fourth_order() {
        let p = params();
        let s0 = VehicleState {
            heading: 0.3,
            ..VehicleState::default()
        };
        let (v, delta, t_end) = (5.0, 0.1, 2.0);
        let run = |h: f64| {
            let n = (t_end / h).round() as usize;
            let mut s = s0;
            for _ in 0..n {
                s = rk4_step(&p, &s, delta, v, h);
            }
            s
        };
        let reference = run(t_end / 16384.0);
        let err = |s: VehicleState| {
            [
                s.x - reference.x,
                s.y - reference.y,
                s.heading - reference.heading,
                s.beta - reference.beta,
                s.yaw_rate - reference.yaw_rate,
            ]
            .iter()
            .fold(0.0f64, |m, e| m.max(e.abs()))
        };
        let errors: Vec<f64> = [t_end / 128.0, t_end / 256.0, t_end / 512.0]
            .iter()
            .map(|&h| err(run(h)))
            .collect();
        eprintln!("RK4 errors at h = T/128, T/256, T/512: {errors:?}");
        for w in errors.windows(2) {
            let ratio = w[0] / w[1];
            assert!(
                (12.0..=20.0).contains(&ratio),
                "errors {errors:?}, ratio {ratio}"
            );
        }
    }

    #[test]
    fn low_speed_is_kinematic() {
        let p = params();
        let mut m = VehicleModel::new(p);
        let (v, delta) = (0.1, 0.4);
        for _ in 0..200 {
            m.step(delta, v, 0.01).unwrap();
        }
        let (beta_k, r_k) = kinematic_slip_and_yaw_rate(&p, delta, v);
        let s = m.state();
        assert!((s.beta - beta_k).abs() < 1e-9 && (s.yaw_rate - r_k).abs() < 1e-9);
        // r_k = V sin(beta_k) / b: the COG circle of the kinematic bicycle.
        assert!((r_k - v * beta_k.sin() / p.cog_to_rear_axle_m).abs() < 1e-12);
    }

    #[test]
    fn standstill_gives_no_nan_and_no_motion() {
        let mut m = VehicleModel::new(params());
        m.set_pose(1.0, 2.0, 0.1).unwrap();
        for _ in 0..500 {
            m.step(0.5, 0.0, 0.01).unwrap();
        }
        let s = m.state();
        assert!(all_finite(&s));
        assert_eq!((s.x, s.y, s.heading), (1.0, 2.0, 0.1));
        assert!(s.yaw_rate.abs() < 1e-12);
    }

    #[test]
    fn reversing_gives_no_nan_and_turns_the_other_way() {
        let p = params();
        for &v in &[-0.01, -0.5, -3.0] {
            let mut m = VehicleModel::new(p);
            for _ in 0..300 {
                m.step(0.3, v, 0.01).unwrap();
            }
            let s = m.state();
            assert!(all_finite(&s), "{s:?}");
            assert!(
                s.yaw_rate < 0.0 && s.heading < 0.0,
                "right steer backwards: heading falls"
            );
            assert!(s.y < 0.0, "moved backwards (south)");
        }
    }

    #[test]
    fn speed_sweep_through_blend_band_stays_finite_and_continuous() {
        let p = params();
        let mut m = VehicleModel::new(p);
        let mut v = -1.0;
        // Settle at the first speed, then sweep slowly.
        for _ in 0..100 {
            m.step(0.2, v, 0.02).unwrap();
        }
        let mut prev = m.state();
        while v < 2.0 {
            m.step(0.2, v, 0.02).unwrap();
            let s = m.state();
            assert!(all_finite(&s), "V {v}: {s:?}");
            assert!(
                (s.yaw_rate - prev.yaw_rate).abs() < 0.05,
                "V {v}: yaw-rate jump"
            );
            prev = s;
            v += 0.002;
        }
        assert_eq!(dynamic_weight(-1.0), 0.0);
        assert_eq!(dynamic_weight(0.25), 0.0);
        assert_eq!(dynamic_weight(0.5), 1.0);
        assert!((dynamic_weight(0.375) - 0.5).abs() < 1e-12);
    }

    #[test]
    fn large_time_step_is_substepped_and_stable() {
        let p = params();
        let mut coarse = VehicleModel::new(p);
        let mut fine = VehicleModel::new(p);
        for _ in 0..10 {
            coarse.step(0.2, 0.6, 0.5).unwrap();
        }
        for _ in 0..5000 {
            fine.step(0.2, 0.6, 0.001).unwrap();
        }
        let (c, f) = (coarse.state(), fine.state());
        assert!((c.x - f.x).hypot(c.y - f.y) < 1e-3, "{c:?} {f:?}");
    }

    #[test]
    fn rejects_bad_inputs() {
        let mut m = VehicleModel::new(params());
        assert!(matches!(
            m.step(0.0, 1.0, 0.0),
            Err(PlantError::InvalidTimeStep { .. })
        ));
        assert!(matches!(
            m.step(f64::NAN, 1.0, 0.01),
            Err(PlantError::NonFiniteInput { .. })
        ));
        assert!(matches!(
            m.step(0.0, f64::INFINITY, 0.01),
            Err(PlantError::NonFiniteInput { .. })
        ));
        assert!(matches!(
            m.step(2.0, 1.0, 0.01),
            Err(PlantError::SteeringAngleOutOfRange { .. })
        ));
        assert!(all_finite(&m.state()));
    }

    #[test]
    fn wrap_angle_range() {
        assert_eq!(wrap_angle(PI), PI);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-15);
        assert!((wrap_angle(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((wrap_angle(0.1 + 4.0 * PI) - 0.1).abs() < 1e-12);
    }
}
