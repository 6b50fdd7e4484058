//! The speed look-up table of the paper (section 3.2.2): engine speed set in 100 rpm steps from
//! idle to rated, times an eight-step transmission, gives the ground speed.
//!
//! The data is one ground speed per gear at rated engine speed (`speed_at_rated_mps` in the
//! profile TOML); with no wheel slip the ground speed is proportional to engine speed, so
//! `speed(rpm, gear) = speed_at_rated[gear] * rpm / rated_rpm`. The plant realises exactly this
//! function, and the gateway inverts it with [`DrivetrainTable::nearest`] /
//! [`DrivetrainTable::nearest_reachable`].

use crate::profile::ProfileError;

/// One achievable drivetrain setting: engine speed on the rpm grid, gear, resulting ground speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setting {
    /// Engine speed, rpm (on the idle + k * step grid).
    pub rpm: f64,
    /// Gear: 0 = neutral, 1..=gears forward.
    pub gear: i32,
    /// Ground speed, m/s.
    pub speed: f64,
}

/// The drivetrain look-up table: rpm grid x gears -> ground speed.
#[derive(Debug, Clone, PartialEq)]
pub struct DrivetrainTable {
    idle_rpm: f64,
    rated_rpm: f64,
    step_rpm: f64,
    speed_at_rated_mps: Vec<f64>,
}

impl DrivetrainTable {
    /// Builds and validates a table.
    ///
    /// # Errors
    /// [`ProfileError`] when an rpm value is not positive/finite, rated <= idle, the rpm span is
    /// not a whole number of steps, there are no gears, or the per-gear speeds are not positive,
    /// finite and strictly increasing.
    pub fn new(
        idle_rpm: f64,
        rated_rpm: f64,
        step_rpm: f64,
        speed_at_rated_mps: Vec<f64>,
    ) -> Result<Self, ProfileError> {
        positive("engine.idle_rpm", idle_rpm)?;
        positive("engine.rated_rpm", rated_rpm)?;
        positive("engine.step_rpm", step_rpm)?;
        let steps = (rated_rpm - idle_rpm) / step_rpm;
        if rated_rpm <= idle_rpm || (steps - steps.round()).abs() > 1e-9 {
            return Err(ProfileError::RpmRangeNotOnGrid {
                idle_rpm,
                rated_rpm,
                step_rpm,
            });
        }
        if speed_at_rated_mps.is_empty() {
            return Err(ProfileError::NoGears);
        }
        let mut previous = 0.0;
        for (i, &v) in speed_at_rated_mps.iter().enumerate() {
            positive("drivetrain.speed_at_rated_mps", v)?;
            if v <= previous {
                return Err(ProfileError::TableNotIncreasing {
                    gear: i + 1,
                    speed_mps: v,
                    previous_mps: previous,
                });
            }
            previous = v;
        }
        Ok(Self {
            idle_rpm,
            rated_rpm,
            step_rpm,
            speed_at_rated_mps,
        })
    }

    /// Number of forward gears.
    #[must_use]
    pub fn gears(&self) -> i32 {
        i32::try_from(self.speed_at_rated_mps.len()).unwrap_or(i32::MAX)
    }

    /// Idle engine speed, rpm.
    #[must_use]
    pub fn idle_rpm(&self) -> f64 {
        self.idle_rpm
    }

    /// Rated engine speed, rpm.
    #[must_use]
    pub fn rated_rpm(&self) -> f64 {
        self.rated_rpm
    }

    /// Engine speed command resolution, rpm (100 rpm in the paper).
    #[must_use]
    pub fn step_rpm(&self) -> f64 {
        self.step_rpm
    }

    /// Ground speed of each forward gear at rated engine speed, m/s (index 0 = gear 1).
    #[must_use]
    pub fn speed_at_rated_mps(&self) -> &[f64] {
        &self.speed_at_rated_mps
    }

    /// The engine speed grid: idle, idle + step, ..., rated.
    #[must_use]
    pub fn rpm_steps(&self) -> Vec<f64> {
        let n = ((self.rated_rpm - self.idle_rpm) / self.step_rpm).round() as usize;
        (0..=n)
            .map(|i| self.idle_rpm + i as f64 * self.step_rpm)
            .collect()
    }

    /// Engine speed quantised to the grid (nearest step, clamped to [idle, rated]).
    /// A non-finite request gives idle.
    #[must_use]
    pub fn quantise_rpm(&self, rpm: f64) -> f64 {
        if !rpm.is_finite() {
            return self.idle_rpm;
        }
        let k = ((rpm - self.idle_rpm) / self.step_rpm).round();
        (self.idle_rpm + k * self.step_rpm).clamp(self.idle_rpm, self.rated_rpm)
    }

    /// Ground speed, m/s, at engine speed `rpm` in `gear`. Any rpm is accepted (the governor
    /// moves continuously between grid points): it is clamped to [0, rated]; a non-finite rpm,
    /// gear 0 (neutral) or a gear outside 1..=gears gives 0.
    #[must_use]
    pub fn speed(&self, rpm: f64, gear: i32) -> f64 {
        if !rpm.is_finite() || gear < 1 {
            return 0.0;
        }
        let Some(&v_rated) = usize::try_from(gear - 1)
            .ok()
            .and_then(|i| self.speed_at_rated_mps.get(i))
        else {
            return 0.0;
        };
        v_rated * rpm.clamp(0.0, self.rated_rpm) / self.rated_rpm
    }

    /// Ground-speed change of one rpm step in `gear`, m/s (0 for neutral/invalid).
    #[must_use]
    pub fn speed_per_step(&self, gear: i32) -> f64 {
        self.speed(self.step_rpm, gear)
    }

    fn neutral(&self) -> Setting {
        Setting {
            rpm: self.idle_rpm,
            gear: 0,
            speed: 0.0,
        }
    }

    /// The nearest grid setting in one gear (neutral for gear 0 / out of range).
    fn nearest_in_gear(&self, wished: f64, gear: i32) -> Setting {
        if gear < 1 || gear > self.gears() {
            return self.neutral();
        }
        let per_rpm = self.speed(self.rated_rpm, gear) / self.rated_rpm;
        let rpm = self.quantise_rpm(wished / per_rpm);
        Setting {
            rpm,
            gear,
            speed: self.speed(rpm, gear),
        }
    }

    fn nearest_among(&self, wished: f64, gears: impl Iterator<Item = i32>) -> Setting {
        let mut best = self.neutral();
        let mut best_err = wished.abs();
        for g in gears.filter(|&g| g >= 1) {
            let s = self.nearest_in_gear(wished, g);
            let err = (s.speed - wished).abs();
            if err < best_err {
                best = s;
                best_err = err;
            }
        }
        best
    }

    /// The achievable setting (any gear, or neutral at idle for ~0) whose ground speed is
    /// nearest `wished_mps`. Ties go to the lower gear. Negative (no reverse gears) or
    /// non-finite wishes give neutral.
    #[must_use]
    pub fn nearest(&self, wished_mps: f64) -> Setting {
        if !wished_mps.is_finite() || wished_mps <= 0.0 {
            return self.neutral();
        }
        self.nearest_among(wished_mps, 1..=self.gears())
    }

    /// The nearest setting reachable from `current_gear` by the next shift: the transmission
    /// shifts one gear at a time, so only gears `current_gear - 1 ..= current_gear + 1` (0 =
    /// neutral) are candidates, plus neutral itself, which engages at once. The current gear is kept whenever it gets within one rpm
    /// step's speed of the wish. `current_gear` is clamped to 0..=gears; negative or non-finite
    /// wishes give neutral.
    #[must_use]
    pub fn nearest_reachable(&self, wished_mps: f64, current_gear: i32) -> Setting {
        if !wished_mps.is_finite() || wished_mps <= 0.0 {
            return self.neutral();
        }
        let cur = current_gear.clamp(0, self.gears());
        if cur >= 1 {
            let stay = self.nearest_in_gear(wished_mps, cur);
            if (stay.speed - wished_mps).abs() <= self.speed_per_step(cur) {
                return stay;
            }
        }
        self.nearest_among(wished_mps, (cur - 1).max(1)..=(cur + 1).min(self.gears()))
    }
}

fn positive(field: &'static str, value: f64) -> Result<(), ProfileError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ProfileError::OutOfRange {
            field,
            value,
            expected: "a finite value > 0",
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use crate::profile::TractorProfile;
    use std::fmt::Write as _;

    fn table() -> DrivetrainTable {
        TractorProfile::default_profile().unwrap().drivetrain
    }

    fn all_speeds(t: &DrivetrainTable) -> Vec<f64> {
        let mut v: Vec<f64> = (1..=t.gears())
            .flat_map(|g| t.rpm_steps().into_iter().map(move |r| (r, g)))
            .map(|(r, g)| t.speed(r, g))
            .collect();
        v.sort_by(f64::total_cmp);
        v
    }

    /// Largest gap between neighbouring achievable speeds covering [lo, hi] (union over gears).
    fn max_gap(t: &DrivetrainTable, lo: f64, hi: f64) -> f64 {
        let s = all_speeds(t);
        let start = s.iter().rposition(|&v| v <= lo).unwrap();
        let end = s.iter().position(|&v| v >= hi).unwrap();
        s[start..=end]
            .windows(2)
            .map(|w| w[1] - w[0])
            .fold(0.0, f64::max)
    }

    #[test]
    fn follow_range_resolution_finer_than_5_cm_per_s() {
        let gap = max_gap(&table(), 0.5, 1.5);
        assert!(gap < 0.05, "max gap in [0.5, 1.5] m/s is {gap}");
        assert!((gap - 0.035).abs() < 1e-9, "measured max gap {gap}");
    }

    #[test]
    fn rpm_grid_is_idle_to_rated_in_100_rpm_steps() {
        let t = table();
        let r = t.rpm_steps();
        assert_eq!(r.len(), 19);
        assert_eq!(r[0], 800.0);
        assert_eq!(r[18], 2600.0);
        assert!(r.windows(2).all(|w| (w[1] - w[0] - 100.0).abs() < 1e-12));
        assert_eq!(t.gears(), 8);
    }

    #[test]
    fn neutral_and_invalid_gears_give_zero() {
        let t = table();
        assert_eq!(t.speed(2000.0, 0), 0.0);
        assert_eq!(t.speed(2000.0, -1), 0.0);
        assert_eq!(t.speed(2000.0, 9), 0.0);
        assert_eq!(t.speed(f64::NAN, 3), 0.0);
        assert_eq!(t.speed(2600.0, 8), 8.33);
    }

    #[test]
    fn whole_table_snapshot() {
        let t = table();
        let mut s = String::new();
        for rpm in t.rpm_steps() {
            write!(s, "{rpm:4.0}").unwrap();
            for g in 1..=t.gears() {
                write!(s, " {:5.3}", t.speed(rpm, g)).unwrap();
            }
            s.push('\n');
        }
        let expected = r"
 800 0.200 0.305 0.366 0.465 0.578 0.911 1.415 2.563
 900 0.225 0.343 0.412 0.523 0.651 1.025 1.592 2.883
1000 0.250 0.381 0.458 0.581 0.723 1.138 1.769 3.204
1100 0.275 0.419 0.503 0.639 0.795 1.252 1.946 3.524
1200 0.300 0.457 0.549 0.697 0.868 1.366 2.123 3.845
1300 0.325 0.495 0.595 0.755 0.940 1.480 2.300 4.165
1400 0.350 0.533 0.641 0.813 1.012 1.594 2.477 4.485
1500 0.375 0.571 0.687 0.871 1.085 1.708 2.654 4.806
1600 0.400 0.609 0.732 0.929 1.157 1.822 2.831 5.126
1700 0.425 0.647 0.778 0.987 1.229 1.935 3.008 5.447
1800 0.450 0.685 0.824 1.045 1.302 2.049 3.185 5.767
1900 0.475 0.723 0.870 1.103 1.374 2.163 3.362 6.087
2000 0.500 0.762 0.915 1.162 1.446 2.277 3.538 6.408
2100 0.525 0.800 0.961 1.220 1.518 2.391 3.715 6.728
2200 0.550 0.838 1.007 1.278 1.591 2.505 3.892 7.048
2300 0.575 0.876 1.053 1.336 1.663 2.618 4.069 7.369
2400 0.600 0.914 1.098 1.394 1.735 2.732 4.246 7.689
2500 0.625 0.952 1.144 1.452 1.808 2.846 4.423 8.010
2600 0.650 0.990 1.190 1.510 1.880 2.960 4.600 8.330
";
        assert_eq!(s, expected.trim_start_matches('\n'));
    }

    #[test]
    fn nearest_is_the_closest_achievable_speed() {
        let t = table();
        let speeds = all_speeds(&t);
        let mut wished = 0.0;
        while wished < 9.0 {
            let s = t.nearest(wished);
            let best = speeds
                .iter()
                .chain(std::iter::once(&0.0))
                .map(|v| (v - wished).abs())
                .fold(f64::INFINITY, f64::min);
            assert!(
                ((s.speed - wished).abs() - best).abs() < 1e-12,
                "wished {wished}: got {s:?}, best error {best}"
            );
            assert_eq!(s.speed, t.speed(s.rpm, s.gear));
            assert_eq!(s.rpm, t.quantise_rpm(s.rpm));
            wished += 0.0137;
        }
    }

    #[test]
    fn nearest_examples() {
        let t = table();
        // 1.0 m/s: gear 5 at 1800 rpm gives 1.302 ... the closest is 0.990 (g2 @ 2600) or
        // 1.007 (g3 @ 2200).
        let s = t.nearest(1.0);
        assert_eq!((s.gear, s.rpm), (3, 2200.0));
        assert_eq!(t.nearest(0.0).gear, 0);
        assert_eq!(t.nearest(-1.0).gear, 0);
        assert_eq!(t.nearest(f64::NAN).gear, 0);
        assert_eq!(t.nearest(0.05).gear, 0);
        let top = t.nearest(100.0);
        assert_eq!((top.gear, top.rpm), (8, 2600.0));
    }

    #[test]
    fn nearest_reachable_keeps_gear_within_one_step() {
        let t = table();
        // In gear 4 (0.465..1.510 m/s, 0.058 m/s per step) a wish of 1.2 stays in gear 4.
        let s = t.nearest_reachable(1.2, 4);
        assert_eq!(s.gear, 4);
        assert_eq!(s.rpm, 2100.0);
        // Just above gear 4's top but within one step: still gear 4 at rated.
        let s = t.nearest_reachable(1.55, 4);
        assert_eq!((s.gear, s.rpm), (4, 2600.0));
        // Far above: one gear up only, even though gear 8 would fit better.
        let s = t.nearest_reachable(5.0, 4);
        assert_eq!((s.gear, s.rpm), (5, 2600.0));
        // Far below: one gear down only.
        let s = t.nearest_reachable(0.2, 4);
        assert_eq!(s.gear, 3);
        assert_eq!(s.rpm, 800.0);
        // From neutral only gear 1 is reachable.
        let s = t.nearest_reachable(1.0, 0);
        assert_eq!((s.gear, s.rpm), (1, 2600.0));
        // A stop wish goes to neutral from any gear.
        assert_eq!(t.nearest_reachable(0.0, 6).gear, 0);
    }

    #[test]
    fn nearest_reachable_is_nearest_among_neighbours() {
        let t = table();
        for cur in 0..=8 {
            let mut wished = 0.1;
            while wished < 9.0 {
                let s = t.nearest_reachable(wished, cur);
                assert!(
                    s.gear == 0 || (s.gear - cur).abs() <= 1,
                    "cur {cur} wished {wished} {s:?}"
                );
                let stay_ok = cur >= 1 && {
                    let st = t.nearest_in_gear(wished, cur);
                    (st.speed - wished).abs() <= t.speed_per_step(cur)
                };
                if !stay_ok {
                    // Neutral (error = wished) is always reachable: it is engaged at once.
                    let best = ((cur - 1).max(0)..=(cur + 1).min(8))
                        .map(|g| (t.nearest_in_gear(wished, g).speed - wished).abs())
                        .fold(wished, f64::min);
                    assert!(((s.speed - wished).abs() - best).abs() < 1e-12);
                }
                wished += 0.071;
            }
        }
    }

    #[test]
    fn rejects_bad_tables() {
        assert!(matches!(
            DrivetrainTable::new(800.0, 2600.0, 100.0, vec![1.0, 0.9]),
            Err(ProfileError::TableNotIncreasing { gear: 2, .. })
        ));
        assert!(matches!(
            DrivetrainTable::new(800.0, 2650.0, 100.0, vec![1.0]),
            Err(ProfileError::RpmRangeNotOnGrid { .. })
        ));
        assert!(matches!(
            DrivetrainTable::new(800.0, 2600.0, 100.0, vec![]),
            Err(ProfileError::NoGears)
        ));
        assert!(matches!(
            DrivetrainTable::new(800.0, 2600.0, 100.0, vec![f64::NAN]),
            Err(ProfileError::OutOfRange { .. })
        ));
    }
}
