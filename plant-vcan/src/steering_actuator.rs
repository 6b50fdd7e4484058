//! The steering actuator: realises a commanded path curvature as a front wheel angle through
//! an angle limit, a rate limit and a first-order lag.
//!
//! Target delta* = atan(L kappa) (kappa = tan(delta) / L, ISO 11783-7 sign: > 0 turns right),
//! clamped to +-max_angle. The wheel angle follows d(delta)/dt = (delta* - delta) / tau with
//! |d(delta)/dt| <= max_rate. That ODE is solved exactly over each step (constant-rate phase,
//! then exponential phase), so the response does not depend on the caller's dt.

use dbc::profile::SteeringParams;

use crate::error::{PlantError, check_dt};

/// The steering actuator.
#[derive(Debug, Clone)]
pub struct SteeringActuator {
    params: SteeringParams,
    wheelbase_m: f64,
    angle_rad: f64,
    target_rad: f64,
}

impl SteeringActuator {
    /// A straight-ahead actuator for a vehicle with wheelbase `wheelbase_m` (> 0, from a
    /// validated profile).
    #[must_use]
    pub fn new(params: SteeringParams, wheelbase_m: f64) -> Self {
        Self {
            params,
            wheelbase_m,
            angle_rad: 0.0,
            target_rad: 0.0,
        }
    }

    /// Front wheel angle, rad (> 0 right).
    #[must_use]
    pub fn angle_rad(&self) -> f64 {
        self.angle_rad
    }

    /// The current (limited) target wheel angle, rad.
    #[must_use]
    pub fn target_rad(&self) -> f64 {
        self.target_rad
    }

    /// The curvature the present wheel angle gives, kappa = tan(delta) / L, 1/m.
    #[must_use]
    pub fn estimated_curvature_per_m(&self) -> f64 {
        self.angle_rad.tan() / self.wheelbase_m
    }

    /// The wheel angle that realises curvature `kappa`, within the angle limit. Non-finite
    /// gives 0 (straight).
    #[must_use]
    pub fn angle_for_curvature(&self, curvature_per_m: f64) -> f64 {
        if !curvature_per_m.is_finite() {
            return 0.0;
        }
        let max = self.params.max_angle_rad;
        (self.wheelbase_m * curvature_per_m).atan().clamp(-max, max)
    }

    /// Sets the wheel angle directly (initialisation), clamped to the limit; non-finite gives 0.
    pub fn set_angle(&mut self, angle_rad: f64) {
        let max = self.params.max_angle_rad;
        self.angle_rad = if angle_rad.is_finite() {
            angle_rad.clamp(-max, max)
        } else {
            0.0
        };
        self.target_rad = self.angle_rad;
    }

    /// Advances by `dt` toward the commanded curvature. `None` (released or stale command
    /// stream) and non-finite commands steer straight (the safe state).
    ///
    /// # Errors
    /// [`PlantError::InvalidTimeStep`] unless dt is finite and > 0.
    pub fn step(&mut self, curvature_per_m: Option<f64>, dt: f64) -> Result<(), PlantError> {
        check_dt(dt)?;
        self.target_rad = curvature_per_m.map_or(0.0, |k| self.angle_for_curvature(k));
        let (tau, rate) = (self.params.lag_s, self.params.max_rate_rad_s);
        let error = self.target_rad - self.angle_rad;
        let dir = error.signum();
        // Beyond this error the lag would ask for more than the rate limit.
        let saturating_error = rate * tau;
        let mut remaining = dt;
        let mut angle = self.angle_rad;
        if error.abs() > saturating_error {
            let t_sat = (error.abs() - saturating_error) / rate;
            if dt <= t_sat {
                self.angle_rad = angle + dir * rate * dt;
                return Ok(());
            }
            angle = self.target_rad - dir * saturating_error;
            remaining = dt - t_sat;
        }
        self.angle_rad = if tau > 0.0 {
            self.target_rad + (angle - self.target_rad) * (-remaining / tau).exp()
        } else {
            self.target_rad
        };
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use dbc::profile::TractorProfile;

    fn actuator() -> SteeringActuator {
        let p = TractorProfile::default_profile().unwrap();
        SteeringActuator::new(p.steering, p.wheelbase_m())
    }

    #[test]
    fn rate_limit_bounds_large_steps() {
        let mut s = actuator();
        let rate = 25f64.to_radians();
        // Full right lock: 38 deg, far beyond rate * lag.
        let dt = 0.01;
        let mut prev = 0.0;
        for _ in 0..50 {
            s.step(Some(10.0), dt).unwrap();
            let d = s.angle_rad() - prev;
            assert!(d <= rate * dt + 1e-12, "rate {}", d / dt);
            prev = s.angle_rad();
        }
        // The first 0.5 s is all at the rate limit (saturation lasts (0.663 - 0.065) / 0.436 s).
        assert!((s.angle_rad() - rate * 0.5).abs() < 1e-12);
    }

    #[test]
    fn angle_limit_holds() {
        let mut s = actuator();
        for _ in 0..1000 {
            s.step(Some(-100.0), 0.01).unwrap();
        }
        assert!((s.angle_rad() + 38f64.to_radians()).abs() < 1e-9);
        assert_eq!(s.angle_for_curvature(1e9), 38f64.to_radians());
    }

    #[test]
    fn lag_time_constant_is_respected_for_small_steps() {
        let mut s = actuator();
        let target: f64 = 0.02; // below rate * lag = 0.065 rad: pure first-order lag
        let kappa = target.tan() / 2.1;
        let n = 15; // 0.15 s = one time constant
        for _ in 0..n {
            s.step(Some(kappa), 0.01).unwrap();
        }
        assert!((s.angle_rad() / target - (1.0 - (-1.0f64).exp())).abs() < 1e-9);
    }

    #[test]
    fn response_is_independent_of_dt() {
        let mut a = actuator();
        let mut b = actuator();
        a.step(Some(0.3), 0.8).unwrap();
        for _ in 0..80 {
            b.step(Some(0.3), 0.01).unwrap();
        }
        assert!((a.angle_rad() - b.angle_rad()).abs() < 1e-12);
    }

    #[test]
    fn realises_commanded_curvature_and_reports_it() {
        let mut s = actuator();
        for _ in 0..500 {
            s.step(Some(0.1), 0.01).unwrap();
        }
        assert!((s.estimated_curvature_per_m() - 0.1).abs() < 1e-9);
        assert!((s.angle_rad() - (2.1f64 * 0.1).atan()).abs() < 1e-9);
    }

    #[test]
    fn released_or_garbage_command_steers_straight() {
        let mut s = actuator();
        s.set_angle(0.3);
        for _ in 0..500 {
            s.step(None, 0.01).unwrap();
        }
        assert!(s.angle_rad().abs() < 1e-9);
        s.set_angle(0.3);
        s.step(Some(f64::NAN), 0.01).unwrap();
        assert_eq!(s.target_rad(), 0.0);
        assert!(s.step(Some(0.0), -0.01).is_err());
    }
}
