//! The fleet runner at scale (issue 13): wall time per simulated second with N slaves in
//! lockstep, each with its own plant, embedded bus and gateway. The fleet: N slaves on GOTO
//! side by side, 20 m apart (Eq. 4 risk 0.14 between neighbours), heading north at 1 m/s, and the
//! master driving north 30 m east of the last of them; every slave rates the master and every
//! other slave each control period (N^2 risk pairs) and verifies every other slave's state
//! broadcast (N^2 HMACs per 0.5 s).
//!
//! Measured by `scenario fleet-scale` (a tools command: speed is never asserted in a test).

use crate::fleet_runner::{FleetScenario, FleetSlave, run_fleet};
use crate::monte_carlo::CONTACT_M;
use crate::runner::{RunError, RunOptions};
use crate::scenario::{Avoid, Command, GotoSpec, MasterSpec, SlaveSpec, SpeedSchedule};

/// Spacing of the slaves' lanes, m.
pub const LANE_SPACING_M: f64 = 20.0;

/// The fleet of `n` slaves for `duration_s` simulated seconds after the command.
pub fn scale_scenario(n: usize, duration_s: f64) -> FleetScenario {
    let slaves = (0..n)
        .map(|i| {
            let x = LANE_SPACING_M * i as f64;
            FleetSlave {
                id: format!("slave{}", i + 1),
                start: SlaveSpec {
                    x,
                    y: 0.0,
                    heading_deg: 0.0,
                    speed_mps: 0.0,
                },
                command: Command::Goto {
                    x,
                    y: 1000.0,
                    heading_deg: 0.0,
                },
                command_at_s: None,
                leave: None,
                cruise_mps: None,
            }
        })
        .collect();
    FleetScenario {
        name: format!("fleet-scale-{n}"),
        figure: "fleet".into(),
        duration_s,
        dt_s: 0.01,
        status_period_s: 0.5,
        link_delay_s: 0.1,
        command_at_s: 1.0,
        contact_m: CONTACT_M,
        master: MasterSpec {
            x: LANE_SPACING_M * n.saturating_sub(1) as f64 + 30.0,
            y: 0.0,
            heading_deg: 0.0,
            speed: SpeedSchedule::Constant { mps: 1.0 },
        },
        slaves,
        goto: GotoSpec {
            avoidance: Avoid::SlowDown,
            cruise_mps: 1.0,
            sigma_x_m: 10.0,
            sigma_y_m: 20.0,
        },
    }
}

/// One row of the table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleRow {
    /// Slaves.
    pub slaves: usize,
    /// Simulated seconds (command time included).
    pub simulated_s: f64,
    /// Wall seconds of the run.
    pub wall_s: f64,
}

impl ScaleRow {
    /// Wall milliseconds per simulated second.
    #[must_use]
    pub fn ms_per_simulated_s(&self) -> f64 {
        1e3 * self.wall_s / self.simulated_s
    }

    /// The same per slave.
    #[must_use]
    pub fn ms_per_simulated_s_per_slave(&self) -> f64 {
        self.ms_per_simulated_s() / self.slaves.max(1) as f64
    }
}

/// Run the fleet of `n` slaves for `duration_s` and time it (the best of `rounds`).
pub fn measure(n: usize, duration_s: f64, rounds: usize) -> Result<ScaleRow, RunError> {
    let sc = scale_scenario(n, duration_s);
    sc.validate().map_err(RunError::Setup)?;
    let mut best = f64::INFINITY;
    for _ in 0..rounds.max(1) {
        let started = std::time::Instant::now();
        let out = run_fleet(&sc, &RunOptions::default())?;
        best = best.min(started.elapsed().as_secs_f64());
        std::hint::black_box(out);
    }
    Ok(ScaleRow {
        slaves: n,
        simulated_s: sc.duration_s + sc.command_at_s,
        wall_s: best,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;
    use crate::fleet_runner::min_pairwise;

    #[test]
    fn the_scale_fleet_is_valid_and_runs_side_by_side_without_stopping() {
        assert!(scale_scenario(32, 10.0).validate().is_ok());
        let sc = scale_scenario(3, 6.0);
        let out = run_fleet(&sc, &RunOptions::default()).unwrap();
        let (d, ..) = min_pairwise(&out, 0.0).unwrap();
        assert!(d >= LANE_SPACING_M - 0.5, "{d}");
        // Every slave engaged and moved off (no one holds for a neighbour beside it).
        for l in &out.lanes {
            assert!(l.gateway.iter().any(|g| g.engaged));
            assert!(l.plant.last().unwrap().state.y > 1.0);
        }
    }
}
