//! The paper's outcomes asserted from the scenario runner's own output (embedded bus, real
//! frames and authenticated datagrams). The 1000-run Monte Carlo runs in release from
//! tools/test-all (`scenario monte-carlo --runs 1000 --assert-no-contact`).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use gateway::config::FollowLaw;
use tools::metrics::{FollowMetrics, GotoMetrics, follow_metrics, goto_metrics, samples};
use tools::report::{borrow, follow_rows, goto_rows, paper, table};
use tools::runner::{RunOptions, bench_key, run_embedded};
use tools::scenario::Scenario;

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

#[test]
fn fig8_risk_reaches_one_at_contact() {
    let g = goto("goto-static");
    assert!(g.contact, "{g:?}");
    assert!(g.max_risk >= 0.99 && g.risk_at_closest >= 0.99, "{g:?}");
}

#[test]
fn fig10_slowdown_closest_approach() {
    let g = goto("goto-slowdown");
    assert!(!g.contact, "{g:?}");
    assert!(
        (g.closest_m - paper::SLOWDOWN_CLOSEST_M).abs() <= 1.5,
        "{g:?}"
    );
    assert!(g.min_speed_mps < 0.5, "{g:?}");
}

#[test]
fn fig12_pathchange_closest_approach_and_return() {
    let g = goto("goto-pathchange");
    assert!(!g.contact, "{g:?}");
    assert!(
        (g.closest_m - paper::PATHCHANGE_CLOSEST_M).abs() <= 1.5,
        "{g:?}"
    );
    assert!(
        g.max_path_deviation_m > 2.0,
        "it did change its pathway: {g:?}"
    );
    assert!(g.final_path_deviation_m < 0.1, "returns to its path: {g:?}");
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
fn monte_carlo_short_horizon_no_contact() {
    // 20 randomised crossings in debug; the full 1000 run in release from tools/test-all.
    let base = Scenario::load("goto-slowdown").unwrap();
    let runs = tools::monte_carlo::run_many(&base, 1, 20, Some(90.0), |_| {}).unwrap();
    let s = tools::monte_carlo::summarise(&runs);
    assert_eq!(s.contacts, 0, "{s}");
    // The same seed repeats the same run.
    let again = tools::monte_carlo::run_many(&base, 5, 1, Some(90.0), |_| {}).unwrap();
    assert_eq!(again[0], runs[4]);
}
