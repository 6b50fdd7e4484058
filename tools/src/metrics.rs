//! Figures of merit computed from the ground truth of a run: RMS lateral and spacing errors
//! (FOLLOW), closest approach and the risk there (GOTO), contacts.

use crate::master::MasterRow;
use crate::runner::RunOutput;
use crate::scenario::{Command, Scenario};
use gateway::control::point_follower::{follow_errors, target_point};
use gateway::control::risk_index::risk_index;
use gateway::control::{Pose, RiskParams, VehicleMotion};
use plant_vcan::lockstep::TruthRow;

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
    let profile_b = dbc::profile::TractorProfile::default_profile()
        .map(|p| p.vehicle.cog_to_rear_axle_m)
        .unwrap_or(0.84);
    let risk = RiskParams {
        sigma_x_m: if sc.goto.sigma_x_m > 0.0 {
            sc.goto.sigma_x_m
        } else {
            10.0
        },
        sigma_y_m: if sc.goto.sigma_y_m > 0.0 {
            sc.goto.sigma_y_m
        } else {
            20.0
        },
    };
    let h0 = sc.slave.heading_deg.to_radians();
    pair(out)
        .filter(|(m, _, _)| m.t + 1e-9 >= sc.command_at_s)
        .map(|(m, p, engaged)| {
            let s = &p.state;
            let dist = ((s.x - m.x).powi(2) + (s.y - m.y).powi(2)).sqrt();
            let mpose = Pose {
                x: m.x,
                y: m.y,
                heading: m.heading,
            };
            let r = risk_index(&risk, &mpose, s.x, s.y).unwrap_or(0.0);
            let (lateral, spacing) = match sc.command {
                Command::Follow {
                    distance_m,
                    angle_deg,
                } => {
                    let slave = VehicleMotion {
                        pose: Pose {
                            x: s.x,
                            y: s.y,
                            heading: s.heading,
                        },
                        speed_mps: s.speed_mps,
                        yaw_rate_radps: s.yaw_rate,
                    };
                    let master = VehicleMotion {
                        pose: mpose,
                        speed_mps: m.speed,
                        yaw_rate_radps: 0.0,
                    };
                    match follow_errors(
                        &slave,
                        &master,
                        distance_m,
                        angle_deg.to_radians(),
                        profile_b,
                        0.0,
                    ) {
                        Ok(e) => (e.eps_c, e.eta),
                        Err(_) => (f64::NAN, f64::NAN),
                    }
                }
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
    let master = Pose {
        x: m.x,
        y: m.y,
        heading: m.heading,
    };
    let slot = target_point(&master, distance_m, angle_deg.to_radians());
    (slot.x - x).hypot(slot.y - y)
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
