//! The paper's outcomes asserted from the scenario runner's own output (embedded bus, real
//! frames and authenticated datagrams). The 1000-run Monte Carlo runs in release from
//! tools/test-all (`scenario monte-carlo --runs 1000 --assert-no-contact`).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use gateway::config::FollowLaw;
use tools::metrics::{FollowMetrics, GotoMetrics, follow_metrics, goto_metrics, samples};
use tools::report::{borrow, follow_rows, goto_rows, paper, table};
use tools::runner::{RunOptions, RunOutput, bench_key, run_embedded};
use tools::scenario::Scenario;

/// The paper's figures (section 3.2), written here rather than read from the tool.
const PAPER_SLOWDOWN_CLOSEST_M: f64 = 12.5;
const PAPER_SLOWDOWN_RISK: f64 = 0.46;
const PAPER_PATHCHANGE_CLOSEST_M: f64 = 12.6;
const PAPER_PATHCHANGE_RISK: f64 = 0.49;
/// Closest approach within +-0.5 m of the paper's, risk there within +-0.05 (issue #17).
const CLOSEST_TOL_M: f64 = 0.5;
const RISK_TOL: f64 = 0.05;

/// Test-side figures from the ground truth, written from the paper's equations (not the
/// gateway's `risk_index` / `follow_errors`, so an error there cannot cancel out).
mod reference {
    use super::RunOutput;

    /// Eqs. 2-4 with sigma_x = 10 m, sigma_y = 20 m: the slave in the master's frame (X right,
    /// Y ahead; heading phi from north, clockwise), risk = exp(-(X^2/sx^2 + Y^2/sy^2)/2).
    pub fn risk(mx: f64, my: f64, phi: f64, sx: f64, sy: f64) -> f64 {
        let (dx, dy) = (sx - mx, sy - my);
        let x = dx * phi.cos() - dy * phi.sin();
        let y = dx * phi.sin() + dy * phi.cos();
        (-0.5 * ((x / 10.0).powi(2) + (y / 20.0).powi(2))).exp()
    }

    /// GOTO: (closest centre distance, risk there, largest and final distance from the
    /// straight start line) after the command.
    pub fn goto(out: &RunOutput, command_at_s: f64, x0: f64, y0: f64, h0: f64) -> [f64; 4] {
        let (mut closest, mut r_closest, mut dev_max, mut dev_end) =
            (f64::INFINITY, 0.0, 0.0_f64, 0.0);
        for (m, p) in out.master.iter().zip(&out.plant) {
            if m.t + 1e-9 < command_at_s {
                continue;
            }
            let s = &p.state;
            let d = ((s.x - m.x).powi(2) + (s.y - m.y).powi(2)).sqrt();
            if d < closest {
                closest = d;
                r_closest = risk(m.x, m.y, m.heading, s.x, s.y);
            }
            // Perpendicular distance from the line through the start along the start heading.
            dev_end = ((s.x - x0) * h0.cos() - (s.y - y0) * h0.sin()).abs();
            dev_max = dev_max.max(dev_end);
        }
        [closest, r_closest, dev_max, dev_end]
    }

    /// FOLLOW (section 2.3): the target point d behind-right of the master at angle gamma,
    /// T = M + d sin(gamma) r - d cos(gamma) f (f forward, r right of the master); lateral
    /// error = r . (S - T), spacing error = -f . (S - T). Per step after the command: (time
    /// since the command, lateral, spacing).
    pub fn follow_errors(
        out: &RunOutput,
        command_at_s: f64,
        d: f64,
        gamma: f64,
    ) -> Vec<(f64, f64, f64)> {
        let mut e = Vec::new();
        for (m, p) in out.master.iter().zip(&out.plant) {
            if m.t + 1e-9 < command_at_s {
                continue;
            }
            let (f, r) = (
                (m.heading.sin(), m.heading.cos()),
                (m.heading.cos(), -m.heading.sin()),
            );
            let tx = m.x + d * gamma.sin() * r.0 - d * gamma.cos() * f.0;
            let ty = m.y + d * gamma.sin() * r.1 - d * gamma.cos() * f.1;
            let (ex, ey) = (p.state.x - tx, p.state.y - ty);
            e.push((
                m.t - command_at_s,
                r.0 * ex + r.1 * ey,
                -(f.0 * ex + f.1 * ey),
            ));
        }
        e
    }

    /// RMS of the lateral and spacing errors over the run after the command.
    pub fn follow_rms(out: &RunOutput, command_at_s: f64, d: f64, gamma: f64) -> (f64, f64) {
        let e = follow_errors(out, command_at_s, d, gamma);
        let rms = |k: fn(&(f64, f64, f64)) -> f64| {
            (e.iter().map(|x| k(x).powi(2)).sum::<f64>() / e.len() as f64).sqrt()
        };
        (rms(|x| x.1), rms(|x| x.2))
    }
}

fn run(name: &str, law: FollowLaw) -> (Scenario, RunOutput) {
    let sc = Scenario::load(name).unwrap();
    let opts = RunOptions {
        law,
        key: Some(bench_key().unwrap()),
        ..RunOptions::default()
    };
    let out = run_embedded(&sc, &opts).unwrap();
    (sc, out)
}

fn goto_reference(name: &str) -> ([f64; 4], GotoMetrics) {
    let (sc, out) = run(name, FollowLaw::Smc);
    let r = reference::goto(
        &out,
        sc.command_at_s,
        sc.slave.x,
        sc.slave.y,
        sc.slave.heading_deg.to_radians(),
    );
    let tool = goto_metrics(&sc, &samples(&sc, &out));
    // The tool's figures agree with the reference (so docs/results.md's table is right too).
    assert!((tool.closest_m - r[0]).abs() < 1e-9, "{tool:?} {r:?}");
    assert!((tool.risk_at_closest - r[1]).abs() < 1e-9, "{tool:?} {r:?}");
    (r, tool)
}

fn follow(law: FollowLaw) -> FollowMetrics {
    let sc = Scenario::load("follow").unwrap();
    let opts = RunOptions {
        law,
        key: Some(bench_key().unwrap()),
        ..RunOptions::default()
    };
    follow_metrics(&samples(&sc, &run_embedded(&sc, &opts).unwrap()))
}

fn goto(name: &str) -> GotoMetrics {
    let sc = Scenario::load(name).unwrap();
    let opts = RunOptions {
        key: Some(bench_key().unwrap()),
        ..RunOptions::default()
    };
    goto_metrics(&sc, &samples(&sc, &run_embedded(&sc, &opts).unwrap()))
}

/// The 2 m / 5 deg start saturates the steering (38 deg, 25 deg/s) for ~8 s at 0.5 m/s: a
/// time-optimal bang-bang S-turn on the kinematic model gives 0.281 m RMS over 200 s, so the
/// paper's 0.134 m (x1.3 = 0.174 m) cannot be reached with this plant. We hold the sliding mode
/// to within 2.1x of the paper (at the actuator floor) and PD to 1.8x.
const SMC_LATERAL_RATIO_MAX: f64 = 2.1;
const PD_LATERAL_RATIO_MAX: f64 = 1.8;

#[test]
fn fig13_follow_reference_errors_match_the_tool() {
    for law in [FollowLaw::Smc, FollowLaw::Pd] {
        let (sc, out) = run("follow", law);
        let (lat, spc) = reference::follow_rms(&out, sc.command_at_s, 2.0, 45f64.to_radians());
        let tool = follow_metrics(&samples(&sc, &out));
        eprintln!("{law:?}: reference lateral {lat:.4} spacing {spc:.4}; tool {tool:?}");
        assert!((tool.rms_lateral_m - lat).abs() < 1e-6, "{lat} vs {tool:?}");
        assert!((tool.rms_spacing_m - spc).abs() < 1e-6, "{spc} vs {tool:?}");
    }
}

#[test]
fn fig13_follow_bounds() {
    let smc = follow(FollowLaw::Smc);
    let pd = follow(FollowLaw::Pd);
    assert!(smc.rms_lateral_m < pd.rms_lateral_m, "{smc:?} {pd:?}");
    assert!(smc.rms_spacing_m < pd.rms_spacing_m, "{smc:?} {pd:?}");
    assert!(smc.rms_spacing_m <= 1.3 * paper::SMC_SPACING_M, "{smc:?}");
    assert!(pd.rms_spacing_m <= 1.3 * paper::PD_SPACING_M, "{pd:?}");
    assert!(
        smc.rms_lateral_m <= SMC_LATERAL_RATIO_MAX * paper::SMC_LATERAL_M,
        "{smc:?}"
    );
    assert!(
        pd.rms_lateral_m <= PD_LATERAL_RATIO_MAX * paper::PD_LATERAL_M,
        "{pd:?}"
    );
    assert!(smc.rms_lateral_steady_m < 0.025 && pd.rms_lateral_steady_m < 0.025);
}

/// The pair's FOLLOW held to the physical limit (#13): from the 2 m / 5 deg start at 0.5 m/s
/// the sideways speed never exceeds V, so the lateral RMS over 200 s is at least
/// sqrt(e0^3 / (3 V 200 s)) = 0.163 m; with the profile's 38 deg and 25 deg/s steering limits
/// a direct optimal-control solution of the kinematic model gives 0.270 m (its time-optimal
/// S-turn takes 12.1 s). Bounds: sliding mode <= 1.05 x 0.270 m, PD <= 1.25 x 0.270 m;
/// steady state (sliding mode): RMS over [20, 200] s <= 0.01 m and max |e| <= 0.02 m there;
/// PD: RMS over [30, 200] s <= 0.01 m; sliding mode within 5 cm for good by 14.5 s
/// (1.2 x 12.1 s). Computed with the test-side errors, not the gateway's.
/// The README's spacing RMS figures (Fig. 13 table, ours), m.
const SMC_SPACING_FIGURE_M: f64 = 0.0141;
const PD_SPACING_FIGURE_M: f64 = 0.0250;

#[test]
fn fig13_follow_held_to_the_physical_limit() {
    const OPTIMAL_M: f64 = tools::report::FOLLOW_LATERAL_FLOOR_M;
    let errors = |law| {
        let (sc, out) = run("follow", law);
        reference::follow_errors(&out, sc.command_at_s, 2.0, 45f64.to_radians())
    };
    let rms_from = |e: &[(f64, f64, f64)], t0: f64| {
        let v: Vec<f64> = e.iter().filter(|x| x.0 >= t0).map(|x| x.1).collect();
        (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
    };
    let (smc, pd) = (errors(FollowLaw::Smc), errors(FollowLaw::Pd));
    let (smc_rms, pd_rms) = (rms_from(&smc, 0.0), rms_from(&pd, 0.0));
    let spacing_rms =
        |e: &[(f64, f64, f64)]| (e.iter().map(|x| x.2 * x.2).sum::<f64>() / e.len() as f64).sqrt();
    let (smc_spc, pd_spc) = (spacing_rms(&smc), spacing_rms(&pd));
    let smc_steady = rms_from(&smc, 20.0);
    let smc_max_steady = smc
        .iter()
        .filter(|x| x.0 >= 20.0)
        .map(|x| x.1.abs())
        .fold(0.0, f64::max);
    let pd_steady = rms_from(&pd, 30.0);
    let settled_at = smc
        .iter()
        .rev()
        .find(|x| x.1.abs() > 0.05)
        .map_or(0.0, |x| x.0);
    eprintln!(
        "FOLLOW lateral: SMC RMS {smc_rms:.4} m, PD {pd_rms:.4} m; SMC RMS [20,200] s {smc_steady:.5} m, max {smc_max_steady:.5} m; PD RMS [30,200] s {pd_steady:.5} m; SMC within 5 cm for good from {settled_at:.2} s; spacing RMS SMC {smc_spc:.4} m, PD {pd_spc:.4} m"
    );
    assert!(smc_rms <= 1.05 * OPTIMAL_M, "sliding mode {smc_rms} m");
    assert!(pd_rms <= 1.25 * OPTIMAL_M, "PD {pd_rms} m");
    assert!(smc_rms < pd_rms, "sliding mode {smc_rms} m, PD {pd_rms} m");
    // "Sliding mode beats PD on both figures": the spacing too (0.0141 against 0.0250 m),
    // each held within 10 % of its figure (lockstep: the run is deterministic, the margin is
    // for a deliberate retune, not noise).
    assert!(
        smc_spc < pd_spc,
        "spacing RMS: sliding mode {smc_spc} m, PD {pd_spc} m"
    );
    assert!(
        smc_spc <= SMC_SPACING_FIGURE_M * 1.1,
        "sliding mode spacing RMS {smc_spc} m"
    );
    assert!(
        pd_spc <= PD_SPACING_FIGURE_M * 1.1,
        "PD spacing RMS {pd_spc} m"
    );
    assert!(smc_steady <= 0.01, "sliding mode steady RMS {smc_steady} m");
    assert!(
        smc_max_steady <= 0.02,
        "sliding mode steady max {smc_max_steady} m"
    );
    assert!(pd_steady <= 0.01, "PD steady RMS {pd_steady} m");
    assert!(settled_at <= 14.5, "sliding mode settled at {settled_at} s");
}

#[test]
fn fig8_risk_reaches_one_at_contact() {
    let g = goto("goto-static");
    assert!(g.contact, "{g:?}");
    assert!(g.max_risk >= 0.99 && g.risk_at_closest >= 0.99, "{g:?}");
}

#[test]
fn fig10_slowdown_closest_approach_and_risk_there() {
    let ([closest, risk, _, _], g) = goto_reference("goto-slowdown");
    eprintln!("Fig. 10: closest {closest:.3} m, risk there {risk:.4}");
    assert!(!g.contact, "{g:?}");
    assert!(
        (closest - PAPER_SLOWDOWN_CLOSEST_M).abs() <= CLOSEST_TOL_M,
        "closest {closest}"
    );
    assert!(
        (risk - PAPER_SLOWDOWN_RISK).abs() <= RISK_TOL,
        "risk {risk}"
    );
    assert!(g.min_speed_mps < 0.5, "{g:?}");
}

/// The pathway change swerves this far off its line and no further (docs/results.md: "detour").
const PATHCHANGE_DETOUR_M: (f64, f64) = (32.0, 40.0);

#[test]
fn fig12_pathchange_closest_approach_risk_detour_and_return() {
    let ([closest, risk, detour, end], g) = goto_reference("goto-pathchange");
    eprintln!(
        "Fig. 12: closest {closest:.3} m, risk there {risk:.4}, detour {detour:.2} m, end {end:.4} m"
    );
    assert!(!g.contact, "{g:?}");
    assert!(
        (closest - PAPER_PATHCHANGE_CLOSEST_M).abs() <= CLOSEST_TOL_M,
        "closest {closest}"
    );
    assert!(
        (risk - PAPER_PATHCHANGE_RISK).abs() <= RISK_TOL,
        "risk {risk}"
    );
    assert!(
        (PATHCHANGE_DETOUR_M.0..=PATHCHANGE_DETOUR_M.1).contains(&detour),
        "detour {detour} m outside {PATHCHANGE_DETOUR_M:?}"
    );
    assert!(end < 0.1, "returns to its path: {end}");
}

#[test]
fn results_table_snapshot() {
    let smc = follow(FollowLaw::Smc);
    let pd = follow(FollowLaw::Pd);
    let mut rows = follow_rows("smc", &smc);
    rows.extend(follow_rows("pd", &pd));
    let mut text = table("follow (Fig. 13)", &borrow(&rows));
    for name in ["goto-static", "goto-slowdown", "goto-pathchange"] {
        text.push('\n');
        text.push_str(&table(name, &borrow(&goto_rows(name, &goto(name)))));
    }
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/snapshots/results.txt");
    if std::env::var_os("UPDATE_SNAPSHOTS").is_some() {
        std::fs::write(&path, &text).unwrap();
    }
    let want = std::fs::read_to_string(&path).unwrap_or_default();
    assert_eq!(
        text, want,
        "results changed; rerun with UPDATE_SNAPSHOTS=1 if intended"
    );
}

#[test]
fn monte_carlo_20_runs_engage_pass_the_crossing_and_arrive_without_contact() {
    // 20 randomised crossings in debug (full duration); the full 1000 run in release from tools/test-all.
    let base = Scenario::load("goto-slowdown").unwrap();
    let runs = tools::monte_carlo::run_many(&base, 1, 20, None, |_| {}).unwrap();
    let s = tools::monte_carlo::summarise(&runs);
    assert_eq!(s.contacts, 0, "{s}");
    // 0 contacts also holds for a slave that never moves: each run engaged, passed the
    // crossing and reached its target.
    assert_eq!(s.engaged, 20, "{s}");
    assert_eq!(s.passed_crossing, 20, "{s}");
    assert_eq!(s.reached_target, 20, "{s}");
    s.check().unwrap();
    // The same seed repeats the same run.
    let again = tools::monte_carlo::run_many(&base, 5, 1, None, |_| {}).unwrap();
    assert_eq!(again[0], runs[4]);
}
