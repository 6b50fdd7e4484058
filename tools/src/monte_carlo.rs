//! Monte Carlo crossings (slow-down avoidance): the goto-slowdown scenario with the slave's start
//! pose, the crossing angle, the master's speed (0.5-1.5 m/s) and its timing randomised. Every
//! run has its own seed, so any run can be repeated alone (`scenario monte-carlo --seed N
//! --runs 1`).

use crate::metrics::{GotoMetrics, goto_metrics, samples};
use crate::runner::{RunError, RunOptions, run_embedded};
use crate::scenario::{Scenario, SpeedSchedule};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Where the crossing point lies on the slave's nominal path, m north of its start.
pub const CROSSING_AHEAD_M: f64 = 40.0;

/// One randomised run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct McRun {
    /// The run's seed.
    pub seed: u64,
    /// Its figures.
    pub metrics: GotoMetrics,
}

/// The scenario of run `seed`, derived from `base` (goto-slowdown): slave start +-2 m east
/// and north and +-5 deg; master crossing angle 90 +- 45 deg from the slave's path, speed
/// 0.5-1.5 m/s, due at the crossing point between 15 s before and 15 s after the slave would be
/// at its cruise speed.
pub fn randomised(base: &Scenario, seed: u64) -> Scenario {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut sc = base.clone();
    sc.slave.x += rng.random_range(-2.0..=2.0);
    sc.slave.y += rng.random_range(-2.0..=2.0);
    sc.slave.heading_deg += rng.random_range(-5.0..=5.0);
    let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let heading = (90.0 + rng.random_range(-45.0..=45.0)) * side; // from the west or the east
    let speed = rng.random_range(0.5..=1.5);
    let cruise = if sc.goto.cruise_mps > 0.0 {
        sc.goto.cruise_mps
    } else {
        1.0
    };
    let lead_s = rng.random_range(-15.0..=15.0);
    let t_master = (CROSSING_AHEAD_M / cruise - lead_s).max(5.0);
    let back = speed * t_master;
    let h = f64::to_radians(heading);
    sc.master.heading_deg = heading;
    sc.master.x = -back * h.sin();
    sc.master.y = CROSSING_AHEAD_M - back * h.cos();
    sc.master.speed = SpeedSchedule::Constant { mps: speed };
    sc.name = format!("{}-seed{seed}", base.name);
    sc
}

/// Run `runs` crossings with seeds `seed0, seed0 + 1, ...`, calling `progress` after each.
pub fn run_many(
    base: &Scenario,
    seed0: u64,
    runs: u64,
    duration_s: Option<f64>,
    mut progress: impl FnMut(u64),
) -> Result<Vec<McRun>, RunError> {
    let opts = RunOptions::default();
    let mut out = Vec::new();
    for i in 0..runs {
        let seed = seed0.wrapping_add(i);
        let mut sc = randomised(base, seed);
        if let Some(d) = duration_s {
            sc.duration_s = d;
        }
        let o = run_embedded(&sc, &opts)?;
        let m = goto_metrics(&sc, &samples(&sc, &o));
        out.push(McRun { seed, metrics: m });
        progress(i + 1);
    }
    Ok(out)
}

/// The summary: runs, contacts, min / median closest approach, the seeds of the 5 closest.
#[derive(Debug, Clone, PartialEq)]
pub struct McSummary {
    /// Runs.
    pub runs: usize,
    /// Runs with contact.
    pub contacts: usize,
    /// Smallest closest approach, m.
    pub min_closest_m: f64,
    /// Median closest approach, m.
    pub median_closest_m: f64,
    /// (seed, closest) of the five closest runs.
    pub closest5: Vec<(u64, f64)>,
}

/// Summarise runs.
pub fn summarise(runs: &[McRun]) -> McSummary {
    let mut v: Vec<(u64, f64)> = runs.iter().map(|r| (r.seed, r.metrics.closest_m)).collect();
    v.sort_by(|a, b| a.1.total_cmp(&b.1));
    McSummary {
        runs: runs.len(),
        contacts: runs.iter().filter(|r| r.metrics.contact).count(),
        min_closest_m: v.first().map_or(f64::NAN, |x| x.1),
        median_closest_m: v.get(v.len() / 2).map_or(f64::NAN, |x| x.1),
        closest5: v.into_iter().take(5).collect(),
    }
}

impl std::fmt::Display for McSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "Monte Carlo crossings, slow-down avoidance (Eq. 26)")?;
        writeln!(f, "| {:<28} | {:>12} |", "quantity", "value")?;
        writeln!(f, "|{:-<30}|{:->14}|", "", "")?;
        writeln!(f, "| {:<28} | {:>12} |", "runs", self.runs)?;
        writeln!(f, "| {:<28} | {:>12} |", "contacts", self.contacts)?;
        writeln!(
            f,
            "| {:<28} | {:>12.3} |",
            "min closest approach (m)", self.min_closest_m
        )?;
        writeln!(
            f,
            "| {:<28} | {:>12.3} |",
            "median closest approach (m)", self.median_closest_m
        )?;
        let seeds: Vec<String> = self
            .closest5
            .iter()
            .map(|(s, d)| format!("{s} ({d:.2} m)"))
            .collect();
        writeln!(f, "5 closest (seed): {}", seeds.join(", "))
    }
}
