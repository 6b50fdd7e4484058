//! The fleet Monte Carlo (issue 13): randomised runs of one master and 2-4 slaves (3-5
//! vehicles) on GOTO through each other's paths and the master's, slow-down avoidance against
//! every vehicle with the fleet's right of way (`gateway::control::right_of_way`). Every run
//! has its own seed, so any run can be repeated alone
//! (`scenario fleet-monte-carlo --seed N --runs 1`, which also writes its CSVs and plots).
//!
//! Sampled, and why:
//! - 2-4 slaves, each starting at rest on a circle of [`circle_radius_m`] (30-40 m) around the conflict
//!   area, its target across it (opposite, +-[`PATH_SKEW_DEG`]): every two paths cross
//!   inside the circle, at different points;
//! - each slave's cruise speed in [`SLAVE_CRUISE_MPS`], so who reaches a crossing first varies;
//! - the master on a straight line within +-[`MASTER_OFFSET_M`] of the centre, any heading, at
//!   [`MASTER_SPEED_MPS`], due at the centre [`MASTER_AT_CENTRE_S`] after the command: it
//!   crosses every slave's path while they are on it;
//! - starts and targets [`ENDPOINT_SPACING_M`] apart and [`CLEAR_OF_PATHS_M`] from the
//!   master's line and from every other slave's path (a target on another's path would park a
//!   tractor on it for good, the master does not avoid); drawn again until they are, from the
//!   same generator.
//!
//! Contact as in the pair's Monte Carlo: a centre distance under
//! [`crate::monte_carlo::CONTACT_M`] = 4.1 m between any two of the vehicles.

use crate::fleet_runner::{FleetOutput, FleetScenario, FleetSlave, min_pairwise, run_fleet};
use crate::monte_carlo::CONTACT_M;
use crate::runner::{RunError, RunOptions};
use crate::scenario::{Avoid, Command, GotoSpec, MasterSpec, SlaveSpec, SpeedSchedule};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Radius of the circle two slaves start on, m; 5 m more for each further slave (room for
/// the spacing rules).
pub const CIRCLE_RADIUS_M: f64 = 30.0;

/// The circle's radius for `n` slaves, m.
#[must_use]
pub fn circle_radius_m(n: usize) -> f64 {
    CIRCLE_RADIUS_M + 5.0 * n.saturating_sub(2) as f64
}
/// Number of slaves (with the master: 3-5 vehicles).
pub const SLAVES: (usize, usize) = (2, 4);
/// A target lies opposite its start, +- this, deg.
pub const PATH_SKEW_DEG: f64 = 25.0;
/// Slave cruise speed, m/s.
pub const SLAVE_CRUISE_MPS: (f64, f64) = (0.8, 1.2);
/// Master speed, m/s.
pub const MASTER_SPEED_MPS: (f64, f64) = (0.5, 1.2);
/// The master's line passes within +- this of the centre, m.
pub const MASTER_OFFSET_M: f64 = 5.0;
/// The master is due at the centre this long after the command, s.
pub const MASTER_AT_CENTRE_S: (f64, f64) = (15.0, 60.0);
/// Least distance between any two starts or targets, m.
pub const ENDPOINT_SPACING_M: f64 = 12.0;
/// Least distance of a start or target from the master's line and another slave's path, m.
pub const CLEAR_OF_PATHS_M: f64 = 8.0;
/// Simulated length of every run after the command, s.
pub const RUN_DURATION_S: f64 = 200.0;
/// How close to its target a slave must be when it releases on arrival, m.
pub const ARRIVED_WITHIN_M: f64 = 1.0;
/// Draws before a seed is given up as unplaceable (never reached with the ranges above).
const MAX_DRAWS: usize = 10_000;

/// One randomised run.
#[derive(Debug, Clone, PartialEq)]
pub struct FleetMcRun {
    /// The run's seed.
    pub seed: u64,
    /// Vehicles, the master included.
    pub vehicles: usize,
    /// Master speed, m/s.
    pub master_mps: f64,
    /// Closest approach of any two vehicles, m.
    pub closest_m: f64,
    /// When, s.
    pub closest_at_s: f64,
    /// Between which two.
    pub closest_pair: (String, String),
    /// Closer than [`CONTACT_M`].
    pub contact: bool,
    /// Slaves that arrived: from the truth, within [`ARRIVED_WITHIN_M`] of their target to the end.
    pub arrived: usize,
    /// Slaves that engaged on their GOTO.
    pub engaged: usize,
    /// Per slave, from the truth: (arrival after the command, s, NaN if not arrived; time
    /// alone, s: straight distance / cruise speed; time standing, s: < 0.05 m/s between the
    /// command and its arrival or the end).
    pub slave_times: Vec<(f64, f64, f64)>,
}

/// A slave stands below this speed, m/s (its waiting time).
pub const STANDING_MPS: f64 = 0.05;

/// Per slave of `out`, from the plants' truth alone (issue 24 item 5): when it arrived (the
/// first step from which it stays within [`ARRIVED_WITHIN_M`] of its target to the end), its
/// time alone (straight distance / its cruise speed) and how long it stood.
pub fn slave_times(sc: &FleetScenario, out: &FleetOutput) -> Vec<(f64, f64, f64)> {
    sc.slaves
        .iter()
        .zip(&out.lanes)
        .map(|(s, lane)| {
            let Command::Goto { x, y, .. } = s.final_command() else {
                return (f64::NAN, f64::NAN, f64::NAN);
            };
            let t0 = s.command_at_s.unwrap_or(sc.command_at_s);
            let away =
                |p: &plant_vcan::lockstep::TruthRow| distance((p.state.x, p.state.y), (x, y));
            let arrived_at = lane
                .plant
                .iter()
                .rev()
                .take_while(|p| away(p) < ARRIVED_WITHIN_M)
                .last()
                .map(|p| p.t);
            let cruise = s.cruise_mps.unwrap_or(sc.goto.cruise_mps);
            let alone = distance((s.start.x, s.start.y), (x, y)) / cruise;
            let until = arrived_at.unwrap_or(f64::INFINITY);
            let dt = sc.dt_s;
            let standing = lane
                .plant
                .iter()
                .filter(|p| p.t >= t0 && p.t < until && p.state.speed_mps.abs() < STANDING_MPS)
                .count() as f64
                * dt;
            (arrived_at.map_or(f64::NAN, |t| t - t0), alone, standing)
        })
        .collect()
}

/// A point (east, north), m.
type Point = (f64, f64);

fn segment_distance(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let u = if len2 > 0.0 {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p.0 - a.0 - u * dx).powi(2) + (p.1 - a.1 - u * dy).powi(2)).sqrt()
}

fn distance(a: (f64, f64), b: (f64, f64)) -> f64 {
    ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
}

/// The fleet scenario of run `seed`.
pub fn randomised(seed: u64) -> Result<FleetScenario, RunError> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    // The number of slaves first, so that the spacing rules (harder with more) do not bias it.
    let n = rng.random_range(SLAVES.0..=SLAVES.1);
    for _ in 0..MAX_DRAWS {
        if let Some(sc) = draw(&mut rng, seed, n) {
            sc.validate()
                .map_err(|e| RunError::Setup(format!("fleet Monte Carlo seed {seed}: {e}")))?;
            return Ok(sc);
        }
    }
    Err(RunError::Setup(format!(
        "fleet Monte Carlo seed {seed}: no placement in {MAX_DRAWS} draws"
    )))
}

/// One draw; `None` when its starts and targets break the spacing rules.
fn draw(rng: &mut ChaCha8Rng, seed: u64, n: usize) -> Option<FleetScenario> {
    let radius = circle_radius_m(n);
    // The master: heading from north, its line through centre + offset.
    let m_heading = rng.random_range(0.0..360.0f64);
    let m_offset = rng.random_range(-MASTER_OFFSET_M..=MASTER_OFFSET_M);
    let m_speed = rng.random_range(MASTER_SPEED_MPS.0..=MASTER_SPEED_MPS.1);
    let m_due = rng.random_range(MASTER_AT_CENTRE_S.0..=MASTER_AT_CENTRE_S.1);
    let h = m_heading.to_radians();
    let (fwd, right) = ((h.sin(), h.cos()), (h.cos(), -h.sin()));
    let through = (m_offset * right.0, m_offset * right.1);
    let back = m_speed * m_due;
    let m_start = (through.0 - back * fwd.0, through.1 - back * fwd.1);
    let line_distance =
        |p: (f64, f64)| ((p.0 - through.0) * right.0 + (p.1 - through.1) * right.1).abs();
    let mut paths: Vec<(Point, Point, f64)> = Vec::with_capacity(n);
    for _ in 0..n {
        let a = rng.random_range(0.0..360.0f64).to_radians();
        let b = a
            + std::f64::consts::PI
            + rng
                .random_range(-PATH_SKEW_DEG..=PATH_SKEW_DEG)
                .to_radians();
        let cruise = rng.random_range(SLAVE_CRUISE_MPS.0..=SLAVE_CRUISE_MPS.1);
        let start = (radius * a.sin(), radius * a.cos());
        let target = (radius * b.sin(), radius * b.cos());
        paths.push((start, target, cruise));
    }
    for (i, &(s, t, _)) in paths.iter().enumerate() {
        for p in [s, t] {
            if line_distance(p) < CLEAR_OF_PATHS_M || distance(p, m_start) < ENDPOINT_SPACING_M {
                return None;
            }
            for (j, &(s2, t2, _)) in paths.iter().enumerate() {
                if i == j {
                    continue;
                }
                if distance(p, s2) < ENDPOINT_SPACING_M
                    || distance(p, t2) < ENDPOINT_SPACING_M
                    || segment_distance(p, s2, t2) < CLEAR_OF_PATHS_M
                {
                    return None;
                }
            }
        }
    }
    let slaves = paths
        .iter()
        .enumerate()
        .map(|(i, &(s, t, cruise))| {
            // Heading from north, clockwise: atan2(east, north).
            let heading_deg = (t.0 - s.0).atan2(t.1 - s.1).to_degrees();
            FleetSlave {
                id: format!("slave{}", i + 1),
                start: SlaveSpec {
                    x: s.0,
                    y: s.1,
                    heading_deg,
                    speed_mps: 0.0,
                },
                command: Command::Goto {
                    x: t.0,
                    y: t.1,
                    heading_deg,
                },
                command_at_s: None,
                leave: None,
                cruise_mps: Some(cruise),
            }
        })
        .collect();
    Some(FleetScenario {
        name: format!("fleet-mc-seed{seed}"),
        figure: "fleet".into(),
        duration_s: RUN_DURATION_S,
        dt_s: 0.01,
        status_period_s: 0.5,
        link_delay_s: 0.1,
        command_at_s: 1.0,
        contact_m: CONTACT_M,
        master: MasterSpec {
            x: m_start.0,
            y: m_start.1,
            heading_deg: m_heading,
            speed: SpeedSchedule::Constant { mps: m_speed },
        },
        slaves,
        goto: GotoSpec {
            avoidance: Avoid::SlowDown,
            cruise_mps: 1.0,
            sigma_x_m: 10.0,
            sigma_y_m: 20.0,
        },
    })
}

/// How many slaves engaged, and how many released on arrival within [`ARRIVED_WITHIN_M`] of
/// their (final) target (from the plant's truth and the gates' transitions).
pub fn arrivals(sc: &FleetScenario, out: &FleetOutput) -> (usize, usize) {
    let mut engaged = 0;
    let mut arrived = 0;
    for (s, o) in sc.slaves.iter().zip(&out.lanes) {
        engaged += usize::from(o.gateway.iter().any(|g| g.engaged));
        let Command::Goto { x, y, .. } = s.final_command() else {
            continue;
        };
        let logged = o
            .transitions
            .iter()
            .any(|(_, t)| t == "disengaged: GOTO target reached");
        let near = o
            .plant
            .last()
            .is_some_and(|p| distance((p.state.x, p.state.y), (x, y)) < ARRIVED_WITHIN_M);
        arrived += usize::from(logged && near);
    }
    (engaged, arrived)
}

/// Run `seed` alone (its own scenario, plants, gateways and clock), `duration_s` overriding
/// [`RUN_DURATION_S`].
pub fn run_one(seed: u64, duration_s: Option<f64>) -> Result<FleetMcRun, RunError> {
    let mut sc = randomised(seed)?;
    if let Some(d) = duration_s {
        sc.duration_s = d;
    }
    let out = run_fleet(&sc, &RunOptions::default())?;
    let (closest_m, closest_at_s, a, b) = min_pairwise(&out, 0.0)
        .ok_or_else(|| RunError::Setup(format!("seed {seed}: no samples")))?;
    let (engaged, _) = arrivals(&sc, &out);
    let slave_times = slave_times(&sc, &out);
    let arrived = slave_times.iter().filter(|t| t.0.is_finite()).count();
    let master_mps = match sc.master.speed {
        SpeedSchedule::Constant { mps } => mps,
        SpeedSchedule::Sinusoid { max_mps, .. } => max_mps,
    };
    Ok(FleetMcRun {
        seed,
        vehicles: sc.slaves.len() + 1,
        master_mps,
        closest_m,
        closest_at_s,
        closest_pair: (a, b),
        contact: closest_m < CONTACT_M,
        arrived,
        engaged,
        slave_times,
    })
}

/// Run `runs` fleets with seeds `seed0, seed0 + 1, ...` on `threads` worker threads (0 = one
/// per core, rayon), calling `progress` with the number done after each. The result is in
/// seed order and identical for any number of threads.
pub fn run_many_on(
    threads: usize,
    seed0: u64,
    runs: u64,
    duration_s: Option<f64>,
    progress: impl Fn(u64) + Sync,
) -> Result<Vec<FleetMcRun>, RunError> {
    use rayon::prelude::*;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| RunError::Setup(format!("thread pool: {e}")))?;
    let done = std::sync::Mutex::new(0u64);
    pool.install(|| {
        (0..runs)
            .into_par_iter()
            .map(|i| {
                let r = run_one(seed0.wrapping_add(i), duration_s);
                if let Ok(mut n) = done.lock() {
                    *n += 1;
                    progress(*n);
                }
                r
            })
            .collect()
    })
}

/// The summary: runs, contacts, arrivals, min / median closest approach, the 5 closest seeds.
#[derive(Debug, Clone, PartialEq)]
pub struct FleetMcSummary {
    /// Runs.
    pub runs: usize,
    /// Runs by number of vehicles (3, 4, 5).
    pub by_vehicles: [usize; 3],
    /// Runs with a contact between any two vehicles.
    pub contacts: usize,
    /// Slaves over all runs.
    pub slaves: usize,
    /// Slaves that engaged.
    pub engaged: usize,
    /// Slaves that arrived.
    pub arrived: usize,
    /// Runs in which every slave arrived.
    pub all_arrived: usize,
    /// Smallest closest approach, m.
    pub min_closest_m: f64,
    /// Median closest approach, m.
    pub median_closest_m: f64,
    /// (seed, closest, pair) of the five closest runs.
    pub closest5: Vec<(u64, f64, String)>,
    /// Seeds of the runs in which some slave did not arrive (at most 20).
    pub not_arrived_seeds: Vec<u64>,
    /// Median over the arrived slaves of arrival time / time alone.
    pub median_ratio: f64,
    /// Time standing per slave (every slave), s: p50, p99, max.
    pub standing_s: (f64, f64, f64),
}

/// The `q` quantile (nearest rank) of `v`, sorted in place; NaN when empty.
fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    let i = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1;
    v[i]
}

/// Summarise runs.
pub fn summarise(runs: &[FleetMcRun]) -> FleetMcSummary {
    let mut v: Vec<&FleetMcRun> = runs.iter().collect();
    v.sort_by(|a, b| a.closest_m.total_cmp(&b.closest_m));
    let mut by_vehicles = [0; 3];
    for r in runs {
        if let Some(n) = r
            .vehicles
            .checked_sub(3)
            .and_then(|i| by_vehicles.get_mut(i))
        {
            *n += 1;
        }
    }
    FleetMcSummary {
        runs: runs.len(),
        by_vehicles,
        contacts: runs.iter().filter(|r| r.contact).count(),
        slaves: runs.iter().map(|r| r.vehicles - 1).sum(),
        engaged: runs.iter().map(|r| r.engaged).sum(),
        arrived: runs.iter().map(|r| r.arrived).sum(),
        all_arrived: runs.iter().filter(|r| r.arrived + 1 == r.vehicles).count(),
        min_closest_m: v.first().map_or(f64::NAN, |r| r.closest_m),
        median_closest_m: v.get(v.len() / 2).map_or(f64::NAN, |r| r.closest_m),
        closest5: v
            .iter()
            .take(5)
            .map(|r| {
                let (a, b) = &r.closest_pair;
                (r.seed, r.closest_m, format!("{a} - {b}"))
            })
            .collect(),
        not_arrived_seeds: runs
            .iter()
            .filter(|r| r.arrived + 1 != r.vehicles)
            .map(|r| r.seed)
            .take(20)
            .collect(),
        median_ratio: quantile(
            &mut runs
                .iter()
                .flat_map(|r| &r.slave_times)
                .filter(|t| t.0.is_finite())
                .map(|t| t.0 / t.1)
                .collect::<Vec<_>>(),
            0.5,
        ),
        standing_s: {
            let mut w: Vec<f64> = runs
                .iter()
                .flat_map(|r| &r.slave_times)
                .map(|t| t.2)
                .collect();
            (
                quantile(&mut w, 0.5),
                quantile(&mut w, 0.99),
                quantile(&mut w, 1.0),
            )
        },
    }
}

/// The per-run results as CSV.
pub fn runs_csv(runs: &[FleetMcRun]) -> String {
    let mut s = String::from(
        "seed,vehicles,master_mps,closest_m,closest_at_s,closest_a,closest_b,contact,engaged,arrived\n",
    );
    for r in runs {
        s.push_str(&format!(
            "{},{},{:.3},{:.4},{:.2},{},{},{},{},{}\n",
            r.seed,
            r.vehicles,
            r.master_mps,
            r.closest_m,
            r.closest_at_s,
            r.closest_pair.0,
            r.closest_pair.1,
            u8::from(r.contact),
            r.engaged,
            r.arrived
        ));
    }
    s
}

impl std::fmt::Display for FleetMcSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "Fleet Monte Carlo: master + {}-{} slaves on GOTO across each other's paths and the \
             master's, slow-down avoidance with the fleet's right of way",
            SLAVES.0, SLAVES.1
        )?;
        writeln!(
            f,
            "sampled: slaves on a 30-40 m circle, targets opposite +-{PATH_SKEW_DEG} \
             deg, cruise {}-{} m/s; master any heading within +-{MASTER_OFFSET_M} m of the \
             centre at {}-{} m/s, due there {}-{} s after the command; contact = centre distance \
             < {CONTACT_M} m",
            SLAVE_CRUISE_MPS.0,
            SLAVE_CRUISE_MPS.1,
            MASTER_SPEED_MPS.0,
            MASTER_SPEED_MPS.1,
            MASTER_AT_CENTRE_S.0,
            MASTER_AT_CENTRE_S.1
        )?;
        let rows: [(&str, String); 11] = [
            ("runs", self.runs.to_string()),
            (
                "runs with 3 / 4 / 5 vehicles",
                format!(
                    "{} / {} / {}",
                    self.by_vehicles[0], self.by_vehicles[1], self.by_vehicles[2]
                ),
            ),
            ("contacts", self.contacts.to_string()),
            (
                "slaves engaged",
                format!("{} of {}", self.engaged, self.slaves),
            ),
            (
                "slaves arrived",
                format!("{} of {}", self.arrived, self.slaves),
            ),
            ("runs all arrived", self.all_arrived.to_string()),
            (
                "median arrival / time alone",
                format!("{:.3}", self.median_ratio),
            ),
            (
                "standing s p50 / p99 / max",
                format!(
                    "{:.1} / {:.1} / {:.1}",
                    self.standing_s.0, self.standing_s.1, self.standing_s.2
                ),
            ),
            (
                "min closest approach (m)",
                format!("{:.3}", self.min_closest_m),
            ),
            (
                "median closest approach (m)",
                format!("{:.3}", self.median_closest_m),
            ),
            ("contact distance (m)", format!("{CONTACT_M}")),
        ];
        writeln!(f, "| {:<30} | {:>16} |", "quantity", "value")?;
        writeln!(f, "|{:-<32}|{:->18}|", "", "")?;
        for (k, v) in rows {
            writeln!(f, "| {k:<30} | {v:>16} |")?;
        }
        let seeds: Vec<String> = self
            .closest5
            .iter()
            .map(|(s, d, p)| format!("{s} ({d:.2} m, {p})"))
            .collect();
        writeln!(f, "5 closest (seed): {}", seeds.join(", "))?;
        let na: Vec<String> = self.not_arrived_seeds.iter().map(u64::to_string).collect();
        write!(
            f,
            "seeds with a slave not arrived (first 20): {}",
            na.join(", ")
        )
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;
    use std::sync::Mutex;

    #[test]
    fn every_seed_places_3_to_5_vehicles_by_the_spacing_rules() {
        let mut counts = [0; 3];
        for seed in 0..200 {
            let sc = randomised(seed).unwrap();
            let n = sc.slaves.len();
            assert!((SLAVES.0..=SLAVES.1).contains(&n), "{n}");
            counts[n - SLAVES.0] += 1;
            assert_eq!(sc, randomised(seed).unwrap(), "deterministic per seed");
            for (i, a) in sc.slaves.iter().enumerate() {
                assert!(((a.start.x).hypot(a.start.y) - circle_radius_m(n)).abs() < 1e-9);
                for b in &sc.slaves[i + 1..] {
                    let d = distance((a.start.x, a.start.y), (b.start.x, b.start.y));
                    assert!(d >= ENDPOINT_SPACING_M, "seed {seed}: {d}");
                }
            }
        }
        assert!(counts.iter().all(|&c| c > 20), "{counts:?}");
        assert_ne!(randomised(1).unwrap(), randomised(2).unwrap());
    }

    #[test]
    fn parallel_runs_equal_single_thread_runs() {
        let (seed0, runs, dur) = (7, 4, Some(20.0));
        let single = run_many_on(1, seed0, runs, dur, |_| {}).unwrap();
        let seen = Mutex::new(Vec::new());
        let parallel = run_many_on(3, seed0, runs, dur, |n| seen.lock().unwrap().push(n)).unwrap();
        assert_eq!(format!("{single:?}"), format!("{parallel:?}"));
        let seeds: Vec<u64> = parallel.iter().map(|r| r.seed).collect();
        assert_eq!(seeds, (seed0..seed0 + runs).collect::<Vec<_>>());
        assert!(
            single
                .windows(2)
                .all(|w| w[0].master_mps != w[1].master_mps)
        );
        assert_eq!(seen.into_inner().unwrap(), (1..=runs).collect::<Vec<_>>());
    }
}
