//! Monte Carlo crossings (slow-down avoidance): the goto-slowdown scenario with the slave's start
//! pose, the crossing angle, the master's speed and its timing randomised. Every run has its
//! own seed, so any run can be repeated alone (`scenario monte-carlo --seed N --runs 1`, which
//! also writes its time series and plots).
//!
//! Sampled ranges, and why (the paper's claim is about crossings, "the pathways and the speed
//! of the master and the slave were set up so that they would crash at a certain position ...
//! the master passed safely in front of the slave"):
//! - slave start +-2 m east and north, heading +-5 deg: a GOTO from a roughly placed slave;
//! - crossing angle 45-135 deg between the paths, from the west or the east: the master moves
//!   ACROSS the slave's path, so slowing down can avert the crash; a master head-on into, or
//!   overtaking from behind, the slave on its own line (0 or 180 deg) is no crossing and
//!   slowing down is no remedy there, so those are not sampled;
//! - master speed 0.5-1.5 m/s (half to one and a half the slave's cruise speed);
//! - the master due at the crossing point between 15 s before and 15 s after the slave would
//!   be at cruise speed: both are there within +-15 m of each other, a crash without avoidance.
//!
//! Contact is a centre distance under [`CONTACT_M`] = 4.1 m: twice the half-diagonal
//! (2.04 m) of a 3.6 m x 1.9 m tractor footprint, the distance beyond which two footprints
//! cannot touch in any orientation (side by side they touch at 1.9 m, nose to side at
//! 2.75 m, corner to corner at 4.07 m). The scenario files' 2.0 m would miss nose-to-side
//! contacts.

use crate::metrics::{GotoMetrics, goto_metrics, samples};
use crate::runner::{RunError, RunOptions, run_embedded};
use crate::scenario::{Scenario, SpeedSchedule};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Where the crossing point lies on the slave's nominal path, m north of its start.
pub const CROSSING_AHEAD_M: f64 = 40.0;

/// Centre distance under which the two footprints may touch, m (see the module text).
pub const CONTACT_M: f64 = 4.1;

/// Simulated length of every run, s: long enough for the slowed-down slave to reach the
/// target 100 m ahead (the scenario file's 120 s ends at about 88 m).
pub const RUN_DURATION_S: f64 = 200.0;

/// Slave start offset, +- m east and north.
pub const SLAVE_OFFSET_M: f64 = 2.0;
/// Slave start heading, +- deg.
pub const SLAVE_HEADING_DEG: f64 = 5.0;
/// Crossing angle between the paths, deg.
pub const CROSSING_ANGLE_DEG: (f64, f64) = (45.0, 135.0);
/// Master speed, m/s.
pub const MASTER_SPEED_MPS: (f64, f64) = (0.5, 1.5);
/// How long before (+) or after (-) the slave the master is due at the crossing, +- s.
pub const MASTER_LEAD_S: f64 = 15.0;

/// One randomised run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct McRun {
    /// The run's seed.
    pub seed: u64,
    /// Crossing angle between the paths, deg.
    pub crossing_deg: f64,
    /// Master speed, m/s.
    pub master_mps: f64,
    /// Master due at the crossing this long before the slave, s.
    pub lead_s: f64,
    /// Its figures.
    pub metrics: GotoMetrics,
    /// Disengagements by a read-back check (transmit confirmation, actuator plausibility,
    /// operator override): false trips in a fault-free run.
    pub read_back_trips: usize,
    /// The gateway engaged on the GOTO command.
    pub engaged: bool,
    /// The slave got past the crossing point (5 m beyond it along its start-to-target line).
    pub passed_crossing: bool,
    /// The gateway released with "GOTO target reached", within 1 m of the target.
    pub reached_target: bool,
}

/// How far past the crossing point the slave must get to have passed it, m.
pub const PASSED_BEYOND_M: f64 = 5.0;
/// How close to the target the slave must be when it releases on arrival, m.
pub const ARRIVED_WITHIN_M: f64 = 1.0;

/// Whether the run engaged, passed the crossing and reached its target (from the plant's truth
/// and the gate's transitions, not from the controller's own view).
fn outcome(sc: &Scenario, o: &crate::runner::RunOutput) -> (bool, bool, bool) {
    let engaged = o.gateway.iter().any(|g| g.engaged);
    let crate::scenario::Command::Goto { x: tx, y: ty, .. } = sc.command else {
        return (engaged, false, false);
    };
    let (sx, sy) = (sc.slave.x, sc.slave.y);
    let len = ((tx - sx).powi(2) + (ty - sy).powi(2)).sqrt().max(1e-9);
    let (ux, uy) = ((tx - sx) / len, (ty - sy) / len);
    let furthest = o
        .plant
        .iter()
        .map(|p| (p.state.x - sx) * ux + (p.state.y - sy) * uy)
        .fold(f64::NEG_INFINITY, f64::max);
    let passed = furthest >= CROSSING_AHEAD_M + PASSED_BEYOND_M;
    let arrived_logged = o
        .transitions
        .iter()
        .any(|(_, t)| t == "disengaged: GOTO target reached");
    let at_target = o.plant.last().is_some_and(|p| {
        ((p.state.x - tx).powi(2) + (p.state.y - ty).powi(2)).sqrt() < ARRIVED_WITHIN_M
    });
    (engaged, passed, arrived_logged && at_target)
}

/// The sampled values of run `seed`: (scenario, crossing angle deg, master speed, lead s).
fn draw(base: &Scenario, seed: u64) -> (Scenario, f64, f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut sc = base.clone();
    sc.contact_m = CONTACT_M;
    sc.duration_s = sc.duration_s.max(RUN_DURATION_S);
    sc.slave.x += rng.random_range(-SLAVE_OFFSET_M..=SLAVE_OFFSET_M);
    sc.slave.y += rng.random_range(-SLAVE_OFFSET_M..=SLAVE_OFFSET_M);
    sc.slave.heading_deg += rng.random_range(-SLAVE_HEADING_DEG..=SLAVE_HEADING_DEG);
    let side = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let crossing = rng.random_range(CROSSING_ANGLE_DEG.0..=CROSSING_ANGLE_DEG.1);
    let heading = crossing * side; // from the west or the east
    let speed = rng.random_range(MASTER_SPEED_MPS.0..=MASTER_SPEED_MPS.1);
    let cruise = if sc.goto.cruise_mps > 0.0 {
        sc.goto.cruise_mps
    } else {
        1.0
    };
    let lead_s = rng.random_range(-MASTER_LEAD_S..=MASTER_LEAD_S);
    let t_master = (CROSSING_AHEAD_M / cruise - lead_s).max(5.0);
    let back = speed * t_master;
    let h = f64::to_radians(heading);
    sc.master.heading_deg = heading;
    sc.master.x = -back * h.sin();
    sc.master.y = CROSSING_AHEAD_M - back * h.cos();
    sc.master.speed = SpeedSchedule::Constant { mps: speed };
    sc.name = format!("{}-seed{seed}", base.name);
    (sc, crossing, speed, lead_s)
}

/// The scenario of run `seed`, derived from `base` (goto-slowdown), with the ranges of the
/// module text and contact at [`CONTACT_M`].
pub fn randomised(base: &Scenario, seed: u64) -> Scenario {
    draw(base, seed).0
}

/// Run `seed` alone (every run is independent: its own scenario, plant, gateway and clock).
fn run_one(
    base: &Scenario,
    seed: u64,
    duration_s: Option<f64>,
    opts: &RunOptions,
) -> Result<McRun, RunError> {
    let (mut sc, crossing_deg, master_mps, lead_s) = draw(base, seed);
    if let Some(d) = duration_s {
        sc.duration_s = d;
    }
    let o = run_embedded(&sc, opts)?;
    let m = goto_metrics(&sc, &samples(&sc, &o));
    let (engaged, passed_crossing, reached_target) = outcome(&sc, &o);
    Ok(McRun {
        seed,
        crossing_deg,
        master_mps,
        lead_s,
        metrics: m,
        read_back_trips: crate::read_back::read_back_trips(&o.transitions).len(),
        engaged,
        passed_crossing,
        reached_target,
    })
}

/// Run `runs` crossings with seeds `seed0, seed0 + 1, ...` over every core, calling `progress`
/// with the number of runs done after each (monotonic, from 1 to `runs`). The result is in seed
/// order and identical to a single-thread run ([`run_many_on`] with 1 thread).
pub fn run_many(
    base: &Scenario,
    seed0: u64,
    runs: u64,
    duration_s: Option<f64>,
    progress: impl Fn(u64) + Sync,
) -> Result<Vec<McRun>, RunError> {
    run_many_on(0, base, seed0, runs, duration_s, progress)
}

/// [`run_many`] on `threads` worker threads (0 = one per core).
pub fn run_many_on(
    threads: usize,
    base: &Scenario,
    seed0: u64,
    runs: u64,
    duration_s: Option<f64>,
    progress: impl Fn(u64) + Sync,
) -> Result<Vec<McRun>, RunError> {
    use rayon::prelude::*;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| RunError::Setup(format!("thread pool: {e}")))?;
    let opts = RunOptions::default();
    // Counted and reported under one lock, so the count reaches the bar in order; taken once per
    // run (200 s simulated), never in the closed loop.
    let done = std::sync::Mutex::new(0u64);
    pool.install(|| {
        (0..runs)
            .into_par_iter()
            .map(|i| {
                let r = run_one(base, seed0.wrapping_add(i), duration_s, &opts);
                if let Ok(mut n) = done.lock() {
                    *n += 1;
                    progress(*n);
                }
                r
            })
            .collect()
    })
}

/// The summary: runs, contacts, min / median closest approach, the seeds of the 5 closest.
#[derive(Debug, Clone, PartialEq)]
pub struct McSummary {
    /// Runs.
    pub runs: usize,
    /// Runs with contact.
    pub contacts: usize,
    /// Runs that engaged.
    pub engaged: usize,
    /// Runs that passed the crossing.
    pub passed_crossing: usize,
    /// Runs that reached their target (released on arrival).
    pub reached_target: usize,
    /// Smallest closest approach, m.
    pub min_closest_m: f64,
    /// Median closest approach, m.
    pub median_closest_m: f64,
    /// (seed, closest) of the five closest runs.
    pub closest5: Vec<(u64, f64)>,
    /// Read-back disengagements over all runs (false trips).
    pub read_back_trips: usize,
}

impl McSummary {
    /// `Ok` when no run touched the master and every run engaged, passed the crossing and
    /// reached its target (0 contacts alone also holds for a slave that never moves).
    pub fn check(&self) -> Result<(), String> {
        let mut bad = Vec::new();
        if self.contacts > 0 {
            bad.push(format!(
                "{} of {} runs touched the master",
                self.contacts, self.runs
            ));
        }
        for (what, n) in [
            ("engaged", self.engaged),
            ("passed the crossing", self.passed_crossing),
            ("reached the target", self.reached_target),
        ] {
            if n != self.runs {
                bad.push(format!("only {n} of {} runs {what}", self.runs));
            }
        }
        if self.runs == 0 {
            bad.push("no runs".into());
        }
        if bad.is_empty() {
            Ok(())
        } else {
            Err(bad.join("; "))
        }
    }
}

/// Summarise runs.
pub fn summarise(runs: &[McRun]) -> McSummary {
    let mut v: Vec<(u64, f64)> = runs.iter().map(|r| (r.seed, r.metrics.closest_m)).collect();
    v.sort_by(|a, b| a.1.total_cmp(&b.1));
    McSummary {
        runs: runs.len(),
        contacts: runs.iter().filter(|r| r.metrics.contact).count(),
        engaged: runs.iter().filter(|r| r.engaged).count(),
        passed_crossing: runs.iter().filter(|r| r.passed_crossing).count(),
        reached_target: runs.iter().filter(|r| r.reached_target).count(),
        min_closest_m: v.first().map_or(f64::NAN, |x| x.1),
        median_closest_m: v.get(v.len() / 2).map_or(f64::NAN, |x| x.1),
        closest5: v.into_iter().take(5).collect(),
        read_back_trips: runs.iter().map(|r| r.read_back_trips).sum(),
    }
}

impl std::fmt::Display for McSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "Monte Carlo crossings, slow-down avoidance (Eq. 26 + yield guard)"
        )?;
        writeln!(
            f,
            "sampled: crossing angle {}-{} deg from the west or east (the master moves across the \
             slave's path; head-on / overtaking on its line not sampled), master {}-{} m/s, due at \
             the crossing +-{} s of the slave, slave start +-{} m, +-{} deg; contact = centre \
             distance < {} m (footprints 3.6 m x 1.9 m cannot touch beyond)",
            CROSSING_ANGLE_DEG.0,
            CROSSING_ANGLE_DEG.1,
            MASTER_SPEED_MPS.0,
            MASTER_SPEED_MPS.1,
            MASTER_LEAD_S,
            SLAVE_OFFSET_M,
            SLAVE_HEADING_DEG,
            CONTACT_M
        )?;
        writeln!(f, "| {:<28} | {:>12} |", "quantity", "value")?;
        writeln!(f, "|{:-<30}|{:->14}|", "", "")?;
        writeln!(f, "| {:<28} | {:>12} |", "runs", self.runs)?;
        writeln!(f, "| {:<28} | {:>12} |", "contacts", self.contacts)?;
        writeln!(f, "| {:<28} | {:>12} |", "engaged", self.engaged)?;
        writeln!(
            f,
            "| {:<28} | {:>12} |",
            "passed the crossing", self.passed_crossing
        )?;
        writeln!(
            f,
            "| {:<28} | {:>12} |",
            "reached the target", self.reached_target
        )?;
        writeln!(
            f,
            "| {:<28} | {:>12} |",
            "read-back disengagements", self.read_back_trips
        )?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    #[test]
    fn parallel_runs_equal_single_thread_runs_and_progress_counts_up() {
        let base = Scenario::load("goto-slowdown").unwrap();
        let (seed0, runs, dur) = (11, 6, Some(40.0));
        let single = run_many_on(1, &base, seed0, runs, dur, |_| {}).unwrap();
        let seen = Mutex::new(Vec::new());
        let parallel = run_many_on(3, &base, seed0, runs, dur, |n| {
            seen.lock().unwrap().push(n);
        })
        .unwrap();
        // Bit-identical, in seed order (Debug also tells NaN and -0.0 apart).
        assert_eq!(format!("{single:?}"), format!("{parallel:?}"));
        let seeds: Vec<u64> = parallel.iter().map(|r| r.seed).collect();
        assert_eq!(seeds, (seed0..seed0 + runs).collect::<Vec<_>>());
        // Every run differs from the others (the seeds are really used).
        assert!(
            single
                .windows(2)
                .all(|w| w[0].crossing_deg != w[1].crossing_deg)
        );
        assert_eq!(seen.into_inner().unwrap(), (1..=runs).collect::<Vec<_>>());
    }
}
