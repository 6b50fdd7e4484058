//! The engine governor: engine speed moves toward the requested speed at the governor's slew
//! rate. Requests are quantised to the 100 rpm grid between idle and rated (paper, section
//! 3.2.2); a released request goes to idle.

use dbc::profile::EngineParams;

use crate::error::{PlantError, check_dt};

/// The engine governor.
#[derive(Debug, Clone)]
pub struct EngineGovernor {
    params: EngineParams,
    rpm: f64,
    target_rpm: f64,
}

impl EngineGovernor {
    /// An engine running at idle.
    #[must_use]
    pub fn new(params: EngineParams) -> Self {
        Self {
            params,
            rpm: params.idle_rpm,
            target_rpm: params.idle_rpm,
        }
    }

    /// Engine speed, rpm.
    #[must_use]
    pub fn rpm(&self) -> f64 {
        self.rpm
    }

    /// The quantised speed the governor is heading for, rpm.
    #[must_use]
    pub fn target_rpm(&self) -> f64 {
        self.target_rpm
    }

    /// A request quantised to the grid (nearest step, clamped to [idle, rated]); `None` or
    /// non-finite gives idle.
    #[must_use]
    pub fn quantise(&self, request_rpm: Option<f64>) -> f64 {
        let p = &self.params;
        match request_rpm {
            Some(r) if r.is_finite() => {
                let k = ((r - p.idle_rpm) / p.step_rpm).round();
                (p.idle_rpm + k * p.step_rpm).clamp(p.idle_rpm, p.rated_rpm)
            }
            _ => p.idle_rpm,
        }
    }

    /// Sets the engine speed directly (initialisation), quantised like a request.
    pub fn set_rpm(&mut self, rpm: f64) {
        self.target_rpm = self.quantise(Some(rpm));
        self.rpm = self.target_rpm;
    }

    /// Advances by `dt` toward the (quantised) request.
    ///
    /// # Errors
    /// [`PlantError::InvalidTimeStep`] unless dt is finite and > 0.
    pub fn step(&mut self, request_rpm: Option<f64>, dt: f64) -> Result<(), PlantError> {
        check_dt(dt)?;
        self.target_rpm = self.quantise(request_rpm);
        let max = self.params.slew_rpm_per_s * dt;
        self.rpm += (self.target_rpm - self.rpm).clamp(-max, max);
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use dbc::profile::TractorProfile;

    fn governor() -> EngineGovernor {
        EngineGovernor::new(TractorProfile::default_profile().unwrap().engine)
    }

    #[test]
    fn reaches_quantised_target_at_slew_rate() {
        let mut g = governor();
        assert_eq!(g.rpm(), 800.0);
        // 1849 -> 1800; 1000 rpm at 800 rpm/s takes 1.25 s.
        for _ in 0..50 {
            g.step(Some(1849.0), 0.01).unwrap();
        }
        assert_eq!(g.target_rpm(), 1800.0);
        assert!((g.rpm() - 1200.0).abs() < 1e-9);
        for _ in 0..100 {
            g.step(Some(1849.0), 0.01).unwrap();
        }
        assert_eq!(g.rpm(), 1800.0);
    }

    #[test]
    fn requests_clamp_to_idle_and_rated() {
        let g = governor();
        assert_eq!(g.quantise(Some(5000.0)), 2600.0);
        assert_eq!(g.quantise(Some(0.0)), 800.0);
        assert_eq!(g.quantise(Some(f64::NAN)), 800.0);
        assert_eq!(g.quantise(Some(1850.0)), 1900.0);
        assert_eq!(g.quantise(None), 800.0);
    }

    #[test]
    fn released_request_returns_to_idle() {
        let mut g = governor();
        g.set_rpm(2600.0);
        for _ in 0..300 {
            g.step(None, 0.01).unwrap();
        }
        assert_eq!(g.rpm(), 800.0);
        assert!(g.step(None, f64::NAN).is_err());
    }
}
