//! A scripted driver (a person's hands on the pedals and the wheel): `plant-vcan --drive FILE`
//! drives the tractor through its own actuator models — the engine governor, the eight-step
//! transmission one shift at a time, the steering actuator — with no controller on its bus, so
//! that a plant can play the master vehicle of the fleet (issue #23 item 4).
//!
//! The file: one row per line, `T SPEED CURVATURE` (time since the start, s; wished ground
//! speed, m/s; path curvature, 1/m, signed as the guidance command AGSC signs it), separated
//! by spaces, tabs or commas;
//! `#` starts a comment. From each row's time until the next, the driver holds its speed and
//! curvature; after the last, the last. Times strictly increase from 0; at most
//! [`MAX_ROWS`] rows. Pure: text in, a typed schedule or error out.

use thiserror::Error;

/// Most rows of a drive file.
pub const MAX_ROWS: usize = 10_000;
/// Fastest wished speed, m/s (the link's speed range; faster than any tractor's table).
pub const MAX_SPEED_MPS: f64 = 10.0;
/// Sharpest curvature, 1/m (a 2 m radius; the profile's steering limit is applied by the
/// actuator model).
pub const MAX_CURVATURE_PER_M: f64 = 0.5;

/// One row: from `t_s` on, the driver wishes `speed_mps` and `curvature_per_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DriveRow {
    /// Time since the start, s.
    pub t_s: f64,
    /// Wished ground speed, m/s.
    pub speed_mps: f64,
    /// Path curvature, 1/m (signed as AGSC's).
    pub curvature_per_m: f64,
}

/// What a drive file got wrong.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DriveError {
    /// Not three numbers.
    #[error("line {line}: expected `T SPEED CURVATURE`, got {text:?}")]
    Syntax {
        /// 1-based line.
        line: usize,
        /// The line (at most 80 characters).
        text: String,
    },
    /// A number outside its range, or not finite.
    #[error("line {line}: {what} = {value} is outside [{min}, {max}]")]
    Range {
        /// 1-based line.
        line: usize,
        /// Which column.
        what: &'static str,
        /// The value.
        value: f64,
        /// Lowest accepted.
        min: f64,
        /// Highest accepted.
        max: f64,
    },
    /// A time not after the previous row's.
    #[error("line {line}: time {t_s} s does not come after the previous row's {prev_s} s")]
    NotIncreasing {
        /// 1-based line.
        line: usize,
        /// This row's time.
        t_s: f64,
        /// The previous row's.
        prev_s: f64,
    },
    /// More than [`MAX_ROWS`] rows.
    #[error("more than {MAX_ROWS} rows")]
    TooLong,
    /// No row at all.
    #[error("no row: give at least `0 SPEED CURVATURE`")]
    Empty,
}

/// A parsed drive schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveSchedule {
    rows: Vec<DriveRow>,
}

fn within(
    line: usize,
    what: &'static str,
    value: f64,
    min: f64,
    max: f64,
) -> Result<f64, DriveError> {
    if value.is_finite() && (min..=max).contains(&value) {
        Ok(value)
    } else {
        Err(DriveError::Range {
            line,
            what,
            value,
            min,
            max,
        })
    }
}

impl DriveSchedule {
    /// Parse a drive file's text.
    pub fn parse(text: &str) -> Result<Self, DriveError> {
        let mut rows: Vec<DriveRow> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let body = raw.split('#').next().unwrap_or("").trim();
            if body.is_empty() {
                continue;
            }
            let fields: Vec<&str> = body
                .split(|c: char| c == ',' || c.is_whitespace())
                .filter(|f| !f.is_empty())
                .collect();
            let nums: Option<Vec<f64>> = fields.iter().map(|f| f.parse::<f64>().ok()).collect();
            let Some([t, v, k]) = nums.and_then(|n| <[f64; 3]>::try_from(n).ok()) else {
                return Err(DriveError::Syntax {
                    line,
                    text: raw.chars().take(80).collect(),
                });
            };
            let t_s = within(line, "T", t, 0.0, 1e7)?;
            let speed_mps = within(line, "SPEED", v, 0.0, MAX_SPEED_MPS)?;
            let curvature_per_m = within(
                line,
                "CURVATURE",
                k,
                -MAX_CURVATURE_PER_M,
                MAX_CURVATURE_PER_M,
            )?;
            if let Some(prev) = rows.last()
                && t_s <= prev.t_s
            {
                return Err(DriveError::NotIncreasing {
                    line,
                    t_s,
                    prev_s: prev.t_s,
                });
            }
            if rows.len() >= MAX_ROWS {
                return Err(DriveError::TooLong);
            }
            rows.push(DriveRow {
                t_s,
                speed_mps,
                curvature_per_m,
            });
        }
        if rows.is_empty() {
            return Err(DriveError::Empty);
        }
        Ok(Self { rows })
    }

    /// The rows.
    #[must_use]
    pub fn rows(&self) -> &[DriveRow] {
        &self.rows
    }

    /// What the driver wishes at `t_s`: the last row at or before it (before the first row's
    /// time: standing straight).
    #[must_use]
    pub fn at(&self, t_s: f64) -> DriveRow {
        let i = self.rows.partition_point(|r| r.t_s <= t_s);
        match i.checked_sub(1).and_then(|j| self.rows.get(j)) {
            Some(r) => *r,
            None => DriveRow {
                t_s,
                speed_mps: 0.0,
                curvature_per_m: 0.0,
            },
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn a_drive_file_reads_and_holds_each_row_until_the_next() {
        let d = DriveSchedule::parse(
            "# the follow scenario's master, in steps\n0 0.5 0\n20, 1.0, 0.0\n40\t1.5\t-0.01 # a gentle right\n",
        )
        .unwrap();
        assert_eq!(d.rows().len(), 3);
        assert_eq!(d.at(0.0).speed_mps, 0.5);
        assert_eq!(d.at(19.99).speed_mps, 0.5);
        assert_eq!(d.at(20.0).speed_mps, 1.0);
        assert_eq!(d.at(1e6).curvature_per_m, -0.01);
        let late = DriveSchedule::parse("5 1 0").unwrap();
        assert_eq!(late.at(1.0).speed_mps, 0.0, "standing before the first row");
    }

    #[test]
    fn bad_drive_files_are_refused_by_name() {
        let cases: &[(&str, &str)] = &[
            ("", "no row"),
            ("# only a comment\n", "no row"),
            ("0 1", "expected `T SPEED CURVATURE`"),
            ("0 1 0 4", "expected `T SPEED CURVATURE`"),
            ("0 fast 0", "expected `T SPEED CURVATURE`"),
            ("0 NaN 0", "SPEED = NaN"),
            ("0 11 0", "SPEED = 11"),
            ("0 -1 0", "SPEED = -1"),
            ("0 1 0.6", "CURVATURE = 0.6"),
            ("-1 1 0", "T = -1"),
            ("0 1 0\n0 2 0", "does not come after"),
            ("5 1 0\n4 2 0", "line 2: time 4 s"),
        ];
        for (text, want) in cases {
            match DriveSchedule::parse(text) {
                Err(e) => assert!(e.to_string().contains(want), "{text:?}: {e}"),
                Ok(d) => panic!("{text:?}: accepted {d:?}"),
            }
        }
        let long: String = (0..=MAX_ROWS).map(|i| format!("{i} 1 0\n")).collect();
        assert_eq!(DriveSchedule::parse(&long), Err(DriveError::TooLong));
    }

    /// The driver drives the model through its actuators: the table speed nearest the wish,
    /// reached one gear at a time, and the vehicle turning at the curvature it holds.
    #[test]
    fn the_driver_s_hands_drive_the_model() {
        use crate::{PlantConfig, PlantEcus};
        let profile = dbc::profile::TractorProfile::default_profile().unwrap();
        let mut ecus = PlantEcus::new(profile, PlantConfig::default()).unwrap();
        let d = DriveSchedule::parse("0 1.0 0\n30 1.0 0.02\n").unwrap();
        let dt = 0.01;
        let mut gears = Vec::new();
        for k in 1..=6000 {
            let t = f64::from(k) * dt;
            let w = d.at(t);
            let gear = ecus.state().gear_current;
            let s = ecus.drivetrain().nearest_reachable(w.speed_mps, gear);
            ecus.drive(t, s.rpm, s.gear, w.curvature_per_m);
            ecus.step(t, dt).unwrap();
            let st = ecus.state();
            if gears.last() != Some(&st.gear_current) {
                gears.push(st.gear_current);
            }
            if (29.0..29.01).contains(&t) {
                assert!(
                    (st.speed_mps - 1.0).abs() < 0.1,
                    "speed {} at {t}",
                    st.speed_mps
                );
                assert!(
                    st.yaw_rate.abs() < 1e-6,
                    "straight: yaw rate {}",
                    st.yaw_rate
                );
            }
        }
        let st = ecus.state();
        // Yaw rate = speed x curvature once the steering has settled.
        assert!(
            (st.yaw_rate.abs() - st.speed_mps * 0.02).abs() < 0.003,
            "yaw rate {} at {} m/s",
            st.yaw_rate,
            st.speed_mps
        );
        // One shift at a time from neutral.
        assert!(
            gears.windows(2).all(|w| (w[1] - w[0]).abs() == 1),
            "{gears:?}"
        );
    }

    proptest::proptest! {
        /// No text panics the parser; what it accepts holds its invariants.
        #[test]
        fn any_text_is_parsed_or_refused(text in ".{0,200}") {
            if let Ok(d) = DriveSchedule::parse(&text) {
                proptest::prop_assert!(!d.rows().is_empty());
                proptest::prop_assert!(d.rows().windows(2).all(|w| w[0].t_s < w[1].t_s));
            }
        }
    }
}
