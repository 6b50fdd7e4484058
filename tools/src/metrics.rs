//! Figures of merit computed from the ground truth of a run: RMS lateral and spacing errors
//! (FOLLOW), closest approach and the risk there (GOTO), contacts.
//!
//! The geometry is this file's own (issue #24 item 5): the risk index (paper Eqs. 2-4) and the
//! slot errors (Eq. 5's target point) are written out here from the paper, with no call into
//! `gateway::control`, so that a bug in the gateway's own `risk_index` or `follow_errors`
//! fails the tests that assert these figures instead of passing through them. The arithmetic
//! is done in the same order as the paper's formulas are written, so the figures (and the
//! CSVs) are the same to the last bit where both are right; the tests below hold the two
//! implementations against each other and against the paper's numbers.

use crate::master::MasterRow;
use crate::runner::RunOutput;
use crate::scenario::{Command, Scenario};
use plant_vcan::lockstep::TruthRow;

/// The master's pose in the truth log: east, north, heading from north clockwise (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthPose {
    /// East, m.
    pub x: f64,
    /// North, m.
    pub y: f64,
    /// Heading from north, clockwise, rad.
    pub heading: f64,
}

impl TruthPose {
    /// The master's row as a pose.
    #[must_use]
    pub fn of_master(m: &MasterRow) -> Self {
        Self {
            x: m.x,
            y: m.y,
            heading: m.heading,
        }
    }

    /// Forward unit vector (sin, cos) of a heading from north, clockwise.
    fn forward(&self) -> (f64, f64) {
        (self.heading.sin(), self.heading.cos())
    }

    /// Right-hand unit vector (cos, -sin).
    fn right(&self) -> (f64, f64) {
        (self.heading.cos(), -self.heading.sin())
    }
}

/// The paper's risk index of a point `(x, y)` around the master `m` (Eqs. 2-4): the offset in
/// the master's frame (X to its right, Y ahead), `exp(-(X^2/sx^2 + Y^2/sy^2) / 2)`; 1 at the
/// master's centre. Non-finite inputs give NaN.
#[must_use]
pub fn truth_risk(sigma_x_m: f64, sigma_y_m: f64, m: &TruthPose, x: f64, y: f64) -> f64 {
    let (s, c) = m.heading.sin_cos();
    let (dx, dy) = (x - m.x, y - m.y);
    // Eq. 2: [X; Y] = [c -s; s c] [dx; dy].
    let big_x = c * dx + -s * dy;
    let big_y = s * dx + c * dy;
    let qx = big_x / sigma_x_m;
    let qy = big_y / sigma_y_m;
    (-0.5 * (qx * qx + qy * qy)).exp()
}

/// Eq. 5's target point: `d_m` from the master at `gamma_rad` (0 straight behind, positive to
/// the master's right), (east, north).
#[must_use]
pub fn truth_slot(m: &TruthPose, d_m: f64, gamma_rad: f64) -> (f64, f64) {
    let (x_t, y_t) = (d_m * gamma_rad.sin(), -d_m * gamma_rad.cos());
    let (f, r) = (m.forward(), m.right());
    (m.x + r.0 * x_t + f.0 * y_t, m.y + r.1 * x_t + f.1 * y_t)
}

/// The slave at `(x, y)` against its slot: (lateral error, positive to the master's right of
/// the slot; spacing error, positive when the slave is ahead of the slot), m.
#[must_use]
pub fn truth_slot_errors(m: &TruthPose, d_m: f64, gamma_rad: f64, x: f64, y: f64) -> (f64, f64) {
    let target = truth_slot(m, d_m, gamma_rad);
    let rel = (x - target.0, y - target.1);
    let (f, r) = (m.forward(), m.right());
    let lateral = r.0 * rel.0 + r.1 * rel.1;
    let spacing = -(f.0 * rel.0 + f.1 * rel.1);
    (lateral, spacing)
}

/// FOLLOW figures.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FollowMetrics {
    /// RMS lateral error over the run, m.
    pub rms_lateral_m: f64,
    /// RMS spacing error over the run, m.
    pub rms_spacing_m: f64,
    /// RMS lateral error after 60 s, m.
    pub rms_lateral_steady_m: f64,
    /// RMS spacing error after 60 s, m.
    pub rms_spacing_steady_m: f64,
    /// Largest |lateral error| after 60 s, m.
    pub max_lateral_steady_m: f64,
    /// Samples.
    pub samples: usize,
}

/// GOTO figures.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GotoMetrics {
    /// Closest centre distance, m.
    pub closest_m: f64,
    /// Time of it after the command, s.
    pub closest_at_s: f64,
    /// Risk index there (true poses).
    pub risk_at_closest: f64,
    /// Highest risk index.
    pub max_risk: f64,
    /// Lowest slave speed while the master was within 30 m, m/s.
    pub min_speed_mps: f64,
    /// Whether the tractors touched.
    pub contact: bool,
    /// Largest distance from the original straight path, m.
    pub max_path_deviation_m: f64,
    /// Distance from the original path at the end, m.
    pub final_path_deviation_m: f64,
}

/// One time series sample for CSV and plots.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sample {
    /// Time after the command, s.
    pub t: f64,
    /// Master x, y.
    pub mx: f64,
    /// Master y.
    pub my: f64,
    /// Slave x.
    pub sx: f64,
    /// Slave y.
    pub sy: f64,
    /// Master speed.
    pub mv: f64,
    /// Slave speed.
    pub sv: f64,
    /// Lateral error (FOLLOW) or path deviation (GOTO), m.
    pub lateral: f64,
    /// Spacing error (FOLLOW), m.
    pub spacing: f64,
    /// Centre distance, m.
    pub distance: f64,
    /// Risk index (true poses).
    pub risk: f64,
    /// Engaged.
    pub engaged: bool,
}

fn pair<'a>(out: &'a RunOutput) -> impl Iterator<Item = (&'a MasterRow, &'a TruthRow, bool)> + 'a {
    out.master
        .iter()
        .zip(out.plant.iter())
        .enumerate()
        .map(move |(i, (m, p))| {
            let engaged = out.gateway.get(i).is_some_and(|g| g.engaged);
            (m, p, engaged)
        })
}

/// The time series of a run.
pub fn samples(sc: &Scenario, out: &RunOutput) -> Vec<Sample> {
    // The paper's sigma_x = 10 m, sigma_y = 20 m unless the scenario sets its own.
    let sigma_x = if sc.goto.sigma_x_m > 0.0 {
        sc.goto.sigma_x_m
    } else {
        10.0
    };
    let sigma_y = if sc.goto.sigma_y_m > 0.0 {
        sc.goto.sigma_y_m
    } else {
        20.0
    };
    let h0 = sc.slave.heading_deg.to_radians();
    pair(out)
        .filter(|(m, _, _)| m.t + 1e-9 >= sc.command_at_s)
        .map(|(m, p, engaged)| {
            let s = &p.state;
            let dist = ((s.x - m.x).powi(2) + (s.y - m.y).powi(2)).sqrt();
            let mpose = TruthPose::of_master(m);
            let r = truth_risk(sigma_x, sigma_y, &mpose, s.x, s.y);
            let (lateral, spacing) = match sc.command {
                Command::Follow {
                    distance_m,
                    angle_deg,
                } => truth_slot_errors(&mpose, distance_m, angle_deg.to_radians(), s.x, s.y),
                Command::Goto { .. } => {
                    // Signed distance from the original straight path (start pose, start heading).
                    let (dx, dy) = (s.x - sc.slave.x, s.y - sc.slave.y);
                    (dx * h0.cos() - dy * h0.sin(), 0.0)
                }
            };
            Sample {
                t: m.t - sc.command_at_s,
                mx: m.x,
                my: m.y,
                sx: s.x,
                sy: s.y,
                mv: m.speed,
                sv: s.speed_mps,
                lateral,
                spacing,
                distance: dist,
                risk: r,
                engaged,
            }
        })
        .collect()
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x * x;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

/// Distance of a slave at `(x, y)` from its FOLLOW slot (Eq. 5's target point, `distance_m` at
/// `angle_deg` from the master `m`), m.
pub fn slot_distance_m(m: &MasterRow, x: f64, y: f64, distance_m: f64, angle_deg: f64) -> f64 {
    let slot = truth_slot(&TruthPose::of_master(m), distance_m, angle_deg.to_radians());
    (slot.0 - x).hypot(slot.1 - y)
}

/// FOLLOW figures from the samples.
pub fn follow_metrics(samples: &[Sample]) -> FollowMetrics {
    let steady: Vec<&Sample> = samples.iter().filter(|s| s.t >= 60.0).collect();
    FollowMetrics {
        rms_lateral_m: rms(samples.iter().map(|s| s.lateral)),
        rms_spacing_m: rms(samples.iter().map(|s| s.spacing)),
        rms_lateral_steady_m: rms(steady.iter().map(|s| s.lateral)),
        rms_spacing_steady_m: rms(steady.iter().map(|s| s.spacing)),
        max_lateral_steady_m: steady.iter().map(|s| s.lateral.abs()).fold(0.0, f64::max),
        samples: samples.len(),
    }
}

/// GOTO figures from the samples.
pub fn goto_metrics(sc: &Scenario, samples: &[Sample]) -> GotoMetrics {
    let mut g = GotoMetrics {
        closest_m: f64::INFINITY,
        min_speed_mps: f64::INFINITY,
        ..GotoMetrics::default()
    };
    for s in samples {
        if s.distance < g.closest_m {
            g.closest_m = s.distance;
            g.closest_at_s = s.t;
            g.risk_at_closest = s.risk;
        }
        g.max_risk = g.max_risk.max(s.risk);
        if s.distance < 30.0 {
            g.min_speed_mps = g.min_speed_mps.min(s.sv);
        }
        g.max_path_deviation_m = g.max_path_deviation_m.max(s.lateral.abs());
    }
    if !g.min_speed_mps.is_finite() {
        g.min_speed_mps = samples.iter().map(|s| s.sv).fold(f64::INFINITY, f64::min);
    }
    g.final_path_deviation_m = samples.last().map_or(0.0, |s| s.lateral.abs());
    g.contact = g.closest_m < sc.contact_m;
    g
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use gateway::control::point_follower::follow_errors;
    use gateway::control::risk_index::risk_index;
    use gateway::control::{Pose, RiskParams, VehicleMotion};
    use proptest::prelude::*;

    fn north(x: f64, y: f64) -> TruthPose {
        TruthPose { x, y, heading: 0.0 }
    }

    /// The paper's numbers (Fig. 10: 0.46 at 12.5 m beside; one sigma_y ahead: exp(-1/2)).
    #[test]
    fn risk_matches_the_paper() {
        let m = north(0.0, 0.0);
        for (x, y, want, tol) in [
            (12.5, 0.0, 0.458, 5e-4),
            (12.6, 0.0, 0.452, 5e-4),
            (0.0, 0.0, 1.0, 1e-15),
            (0.0, 20.0, (-0.5f64).exp(), 1e-15),
            (0.0, -20.0, (-0.5f64).exp(), 1e-15),
            (10.0, 0.0, (-0.5f64).exp(), 1e-15),
        ] {
            let r = truth_risk(10.0, 20.0, &m, x, y);
            assert!((r - want).abs() < tol, "({x}, {y}): {r} vs {want}");
        }
        // The axes turn with the master: facing east, 20 m east is ahead (sigma_y).
        let east = TruthPose {
            x: 0.0,
            y: 0.0,
            heading: std::f64::consts::FRAC_PI_2,
        };
        assert!((truth_risk(10.0, 20.0, &east, 20.0, 0.0) - (-0.5f64).exp()).abs() < 1e-12);
    }

    /// Slot geometry: 5 m behind a master facing north is (0, -5); at gamma = 90 deg it is
    /// 5 m to the master's right (east).
    #[test]
    fn slots_and_their_errors() {
        let m = north(10.0, 20.0);
        let (x, y) = truth_slot(&m, 5.0, 0.0);
        assert!((x - 10.0).abs() < 1e-12 && (y - 15.0).abs() < 1e-12);
        let (x, y) = truth_slot(&m, 5.0, std::f64::consts::FRAC_PI_2);
        assert!((x - 15.0).abs() < 1e-12 && (y - 20.0).abs() < 1e-12);
        // 0.3 m right of and 0.2 m ahead of the slot behind.
        let (lat, spa) = truth_slot_errors(&m, 5.0, 0.0, 10.3, 15.2);
        assert!(
            (lat - 0.3).abs() < 1e-12 && (spa + 0.2).abs() < 1e-12,
            "{lat} {spa}"
        );
    }

    proptest! {
        /// This file's geometry and the gateway's agree to the last bit on finite poses (the
        /// same formulas in the same order); a bug in either shows here.
        #[test]
        fn agrees_with_the_gateway(
            mx in -500.0..500.0f64, my in -500.0..500.0f64, h in -7.0..7.0f64,
            x in -500.0..500.0f64, y in -500.0..500.0f64,
            d in 0.0..30.0f64, g in -3.2..3.2f64,
        ) {
            let m = TruthPose { x: mx, y: my, heading: h };
            let gm = Pose::new(mx, my, h);
            let ours = truth_risk(10.0, 20.0, &m, x, y);
            let theirs = risk_index(&RiskParams::default(), &gm, x, y).unwrap();
            prop_assert_eq!(ours.to_bits(), theirs.to_bits());
            let motion = |pose| VehicleMotion { pose, speed_mps: 1.0, yaw_rate_radps: 0.0 };
            let e = follow_errors(&motion(Pose::new(x, y, 0.3)), &motion(gm), d, g, 0.84, 0.0)
                .unwrap();
            let (lat, spa) = truth_slot_errors(&m, d, g, x, y);
            prop_assert_eq!(lat.to_bits(), e.eps_c.to_bits());
            prop_assert_eq!(spa.to_bits(), e.eta.to_bits());
        }
    }
}
