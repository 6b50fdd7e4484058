//! Why fleet Monte Carlo slaves do not arrive, and where their standing time goes (issue 24),
//! classified from the plants' truth alone:
//! `cargo run --release -p tools --example fleet_diagnose -- FIRST_SEED RUNS`.
//!
//! Each step a slave stands (< 0.05 m/s, after its command, before arrival) is put down to:
//! `master` (the master within [`MASTER_NEAR_M`]), `parked` (a slave at rest and not moving
//! again — arrived, or never commanded — within [`NEAR_M`]), `standing` (only standing,
//! engaged slaves within [`NEAR_M`]: a knot), `moving` (a moving slave within [`NEAR_M`]) or
//! `none`. A slave not arrived at the end is `driving` (moved in the last 10 s) or `stuck`
//! with the cause of its last standing step; `knot` when every slave within [`NEAR_M`] of it
//! stands too and none of them arrives.

use tools::fleet_monte_carlo::{ARRIVED_WITHIN_M, STANDING_MPS, randomised, slave_times};
use tools::fleet_runner::run_fleet;
use tools::runner::RunOptions;
use tools::scenario::Command;

/// The master counts as near within this, m.
const MASTER_NEAR_M: f64 = 30.0;
/// A slave counts as near within this, m.
const NEAR_M: f64 = 15.0;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let seed0: u64 = args.get(1).map_or(Ok(1), |s| s.parse())?;
    let runs: u64 = args.get(2).map_or(Ok(200), |s| s.parse())?;
    // (cause, arrived?) -> standing s.
    let mut cause_s = std::collections::BTreeMap::<(&str, bool), f64>::new();
    let mut end = std::collections::BTreeMap::<String, Vec<String>>::new();
    for seed in seed0..seed0 + runs {
        let sc = randomised(seed)?;
        let out = run_fleet(&sc, &RunOptions::default())?;
        let times = slave_times(&sc, &out);
        let n = out.lanes.len();
        let master = &out.lanes[0].master;
        let targets: Vec<(f64, f64)> = sc
            .slaves
            .iter()
            .map(|s| match s.final_command() {
                Command::Goto { x, y, .. } => (x, y),
                _ => (f64::NAN, f64::NAN),
            })
            .collect();
        let steps = out.lanes.iter().map(|l| l.plant.len()).min().unwrap_or(0);
        // The last step each slave moved.
        let last_move: Vec<usize> = out
            .lanes
            .iter()
            .map(|l| {
                l.plant
                    .iter()
                    .rposition(|p| p.state.speed_mps.abs() >= STANDING_MPS)
                    .unwrap_or(0)
            })
            .collect();
        let arrived: Vec<bool> = times.iter().map(|t| t.0.is_finite()).collect();
        let mut last_cause = vec!["none"; n];
        // Per slave: standing s by cause.
        let mut own_s = vec![std::collections::BTreeMap::<&str, f64>::new(); n];
        for k in 0..steps {
            for i in 0..n {
                let p = &out.lanes[i].plant[k];
                let t0 = sc.command_at_s;
                let until = times[i].0 + t0;
                if p.t < t0 || (arrived[i] && p.t >= until) {
                    continue;
                }
                if p.state.speed_mps.abs() >= STANDING_MPS {
                    continue;
                }
                let at = (p.state.x, p.state.y);
                let d = |q: (f64, f64)| ((q.0 - at.0).powi(2) + (q.1 - at.1).powi(2)).sqrt();
                let cause = if master.get(k).is_some_and(|m| d((m.x, m.y)) < MASTER_NEAR_M) {
                    "master"
                } else {
                    let mut c = "none";
                    let mut all_standing = true;
                    let mut any = false;
                    for j in (0..n).filter(|&j| j != i) {
                        let q = &out.lanes[j].plant[k];
                        if d((q.state.x, q.state.y)) >= NEAR_M {
                            continue;
                        }
                        any = true;
                        let standing = q.state.speed_mps.abs() < STANDING_MPS;
                        let tj = targets[j];
                        let at_target = ((q.state.x - tj.0).powi(2) + (q.state.y - tj.1).powi(2))
                            .sqrt()
                            < ARRIVED_WITHIN_M;
                        if standing && (at_target || k > last_move[j]) {
                            c = "parked";
                        } else if !standing {
                            all_standing = false;
                        }
                    }
                    if c == "parked" {
                        c
                    } else if any && all_standing {
                        "standing"
                    } else if any {
                        "moving"
                    } else {
                        "none"
                    }
                };
                *cause_s.entry((cause, arrived[i])).or_default() += sc.dt_s;
                *own_s[i].entry(cause).or_default() += sc.dt_s;
                last_cause[i] = cause;
            }
        }
        for i in (0..n).filter(|&i| !arrived[i]) {
            let l = &out.lanes[i].plant;
            let Some(p) = l.last() else { continue };
            let left =
                ((p.state.x - targets[i].0).powi(2) + (p.state.y - targets[i].1).powi(2)).sqrt();
            let cruise = sc.slaves[i].cruise_mps.unwrap_or(1.0);
            let driving = l.len() - last_move[i] < 1000;
            let class = if driving {
                "driving".to_string()
            } else {
                // A knot: every slave near it stands too, none arrives.
                let at = (p.state.x, p.state.y);
                let knot = (0..n).filter(|&j| j != i).any(|j| {
                    out.lanes[j].plant.last().is_some_and(|q| {
                        ((q.state.x - at.0).powi(2) + (q.state.y - at.1).powi(2)).sqrt() < NEAR_M
                            && !arrived[j]
                            && out.lanes[j].plant.len() - last_move[j] >= 1000
                    })
                });
                if knot {
                    "stuck:knot".to_string()
                } else {
                    format!("stuck:{}", last_cause[i])
                }
            };
            let by: Vec<String> = own_s[i]
                .iter()
                .map(|(c, s)| format!("{c} {s:.0}"))
                .collect();
            println!(
                "seed {seed} slave{} n={n} {class} left {left:.1} m (alone {:.0} s at {cruise:.2} m/s) stood {:.1} s ({}), last moved {:.1} s",
                i + 1,
                times[i].1,
                times[i].2,
                by.join(", "),
                l[last_move[i]].t
            );
            end.entry(class)
                .or_default()
                .push(format!("{seed}/slave{}", i + 1));
        }
    }
    for ((cause, arrived), s) in &cause_s {
        println!("standing s, cause {cause}, arrived {arrived}: {s:.0}");
    }
    for (k, v) in &end {
        println!(
            "{k}: {} e.g. {}",
            v.len(),
            v.iter().take(6).cloned().collect::<Vec<_>>().join(" ")
        );
    }
    Ok(())
}
