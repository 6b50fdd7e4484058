//! The transmission: forward gears 1..=N (8 in the paper) and neutral (0).
//!
//! A change between gears goes one gear at a time, each taking the shift delay; engaging gear 1
//! from neutral counts as one shift. Neutral is engaged immediately. When shifting on the move
//! is not allowed, gear changes wait for standstill (neutral still engages at once).

use dbc::profile::TransmissionParams;

use crate::error::{PlantError, check_dt};

/// Below this ground speed the tractor counts as standing still, m/s.
pub const STANDSTILL_MPS: f64 = 0.01;

/// Tolerance on the shift timer, s.
const SHIFT_TIME_EPSILON_S: f64 = 1e-9;

/// The transmission.
#[derive(Debug, Clone)]
pub struct Transmission {
    params: TransmissionParams,
    selected: i32,
    current: i32,
    shift_timer_s: f64,
}

impl Transmission {
    /// A transmission in neutral.
    #[must_use]
    pub fn new(params: TransmissionParams) -> Self {
        Self {
            params,
            selected: 0,
            current: 0,
            shift_timer_s: 0.0,
        }
    }

    /// Number of forward gears.
    #[must_use]
    pub fn gears(&self) -> i32 {
        i32::try_from(self.params.gears).unwrap_or(i32::MAX)
    }

    /// The selected (requested, clamped) gear.
    #[must_use]
    pub fn selected(&self) -> i32 {
        self.selected
    }

    /// The engaged gear (0 = neutral).
    #[must_use]
    pub fn current(&self) -> i32 {
        self.current
    }

    /// Whether a shift toward the selected gear is pending.
    #[must_use]
    pub fn is_shifting(&self) -> bool {
        self.current != self.selected
    }

    /// Engages `gear` at once (initialisation).
    ///
    /// # Errors
    /// [`PlantError::GearOutOfRange`] outside 0..=gears.
    pub fn set_gear(&mut self, gear: i32) -> Result<(), PlantError> {
        if !(0..=self.gears()).contains(&gear) {
            return Err(PlantError::GearOutOfRange {
                gear,
                gears: self.gears(),
            });
        }
        self.selected = gear;
        self.current = gear;
        self.shift_timer_s = 0.0;
        Ok(())
    }

    /// Advances by `dt` with gear request `request` at ground speed `speed_mps`. `None`
    /// (released/stale) selects neutral; requests are clamped to 0..=gears (no reverse gears:
    /// negative is neutral).
    ///
    /// # Errors
    /// [`PlantError::InvalidTimeStep`] unless dt is finite and > 0.
    pub fn step(
        &mut self,
        request: Option<i32>,
        speed_mps: f64,
        dt: f64,
    ) -> Result<(), PlantError> {
        check_dt(dt)?;
        self.selected = request.map_or(0, |g| g.clamp(0, self.gears()));
        if self.selected == 0 {
            self.current = 0;
            self.shift_timer_s = 0.0;
            return Ok(());
        }
        let may_shift = self.params.shift_while_moving || speed_mps.abs() < STANDSTILL_MPS;
        if self.current == self.selected || !may_shift {
            self.shift_timer_s = 0.0;
            return Ok(());
        }
        self.shift_timer_s += dt;
        // SHIFT_TIME_EPSILON_S absorbs the rounding of summed dt (50 x 0.01 s < 0.5 s).
        while self.current != self.selected
            && self.shift_timer_s >= self.params.shift_delay_s - SHIFT_TIME_EPSILON_S
        {
            self.shift_timer_s -= self.params.shift_delay_s;
            self.current += (self.selected - self.current).signum();
        }
        if self.current == self.selected {
            self.shift_timer_s = 0.0;
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use dbc::profile::TractorProfile;

    fn params() -> TransmissionParams {
        TractorProfile::default_profile().unwrap().transmission
    }

    #[test]
    fn shifts_one_gear_at_a_time_with_delay() {
        let mut t = Transmission::new(params());
        let dt = 0.01;
        let mut history = Vec::new();
        for _ in 0..200 {
            t.step(Some(3), 1.0, dt).unwrap();
            history.push(t.current());
        }
        assert_eq!(t.selected(), 3);
        // 0.5 s per gear: gear 1 at step 50, 2 at 100, 3 at 150.
        assert_eq!(history[48], 0);
        assert_eq!(history[49], 1);
        assert_eq!(history[98], 1);
        assert_eq!(history[99], 2);
        assert_eq!(history[149], 3);
        assert!(history.windows(2).all(|w| (w[1] - w[0]).abs() <= 1));
        // And back down, one at a time.
        for _ in 0..49 {
            t.step(Some(1), 1.0, dt).unwrap();
        }
        assert_eq!(t.current(), 3);
        t.step(Some(1), 1.0, dt).unwrap();
        assert_eq!(t.current(), 2);
    }

    #[test]
    fn neutral_is_immediate_and_release_means_neutral() {
        let mut t = Transmission::new(params());
        t.set_gear(5).unwrap();
        t.step(Some(0), 2.0, 0.01).unwrap();
        assert_eq!(t.current(), 0);
        t.set_gear(5).unwrap();
        t.step(None, 2.0, 0.01).unwrap();
        assert_eq!((t.selected(), t.current()), (0, 0));
        t.set_gear(5).unwrap();
        t.step(Some(-1), 2.0, 0.01).unwrap();
        assert_eq!(t.current(), 0);
    }

    #[test]
    fn requests_clamp_to_top_gear() {
        let mut t = Transmission::new(params());
        t.set_gear(8).unwrap();
        t.step(Some(12), 2.0, 0.01).unwrap();
        assert_eq!((t.selected(), t.current()), (8, 8));
        assert!(t.set_gear(9).is_err());
    }

    #[test]
    fn standstill_only_shifting_waits_for_standstill() {
        let mut p = params();
        p.shift_while_moving = false;
        let mut t = Transmission::new(p);
        t.set_gear(2).unwrap();
        for _ in 0..200 {
            t.step(Some(3), 1.0, 0.01).unwrap();
        }
        assert_eq!(t.current(), 2);
        assert!(t.is_shifting());
        for _ in 0..50 {
            t.step(Some(3), 0.0, 0.01).unwrap();
        }
        assert_eq!(t.current(), 3);
        // Neutral still engages at once while moving.
        t.step(Some(0), 1.0, 0.01).unwrap();
        assert_eq!(t.current(), 0);
    }

    #[test]
    fn zero_delay_shifts_straight_through() {
        let mut p = params();
        p.shift_delay_s = 0.0;
        let mut t = Transmission::new(p);
        t.step(Some(8), 0.0, 0.01).unwrap();
        assert_eq!(t.current(), 8);
    }
}
