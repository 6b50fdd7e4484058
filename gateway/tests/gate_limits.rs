//! The safety gate's limits one by one, exactly (issue #17: the survivors of a mutation run
//! over `safety_gate.rs`): gear steps down as well as up, the step interval to the period, the
//! standstill-shift rule at its threshold, the "clipped" counter.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use gateway::safety::gate::{Command, GEAR_STEP_MIN_INTERVAL_S, Limits, SafetyGate, Wish};

/// docs/states.md: engine speed within [idle, rated], <= 2000 rpm/s; curvature <= 0.5 1/m/s.
const LIMITS: Limits = Limits {
    min_rpm: 800.0,
    max_rpm: 2600.0,
    rpm_rate: 2000.0,
    max_gear: 8,
    max_curvature: 0.37,
    curvature_rate: 0.5,
    shift_only_stopped: false,
};

fn engaged(limits: Limits) -> SafetyGate {
    let mut g = SafetyGate::new(limits, vec![]);
    g.request_engage(0.0, None).unwrap();
    g
}

fn wish(rpm: f64, gear: i32, kappa: f64) -> Option<Wish> {
    Some(Wish {
        rpm,
        gear,
        curvature_per_m: kappa,
    })
}

fn gear_of(c: Command) -> i32 {
    match c {
        Command::Control { gear, .. } => gear,
        other => panic!("{other:?}"),
    }
}

#[test]
fn gear_steps_down_one_at_a_time_from_the_reported_gear() {
    let mut g = engaged(LIMITS);
    // Reported 5, wished neutral: 4 first ...
    assert_eq!(gear_of(g.command(wish(900.0, 0, 0.0), 0.01, 5, 0.0)), 4);
    // ... held until the transmission reports 4 and the interval passed ...
    for _ in 0..20 {
        assert_eq!(gear_of(g.command(wish(900.0, 0, 0.0), 0.01, 5, 0.0)), 4);
    }
    // ... then 3, from the last request (not from a bogus report of 7).
    assert_eq!(gear_of(g.command(wish(900.0, 0, 0.0), 0.01, 4, 0.0)), 3);
    assert_eq!(gear_of(g.command(wish(900.0, 0, 0.0), 0.01, 7, 0.0)), 3);
    // Up again: one step.
    let mut g = engaged(LIMITS);
    assert_eq!(gear_of(g.command(wish(900.0, 8, 0.0), 0.01, 2, 0.0)), 3);
    let mut g = engaged(LIMITS);
    assert_eq!(gear_of(g.command(wish(900.0, 2, 0.0), 0.01, 2, 0.0)), 2);
}

#[test]
fn the_next_gear_step_comes_exactly_one_interval_after_the_last() {
    assert_eq!(
        GEAR_STEP_MIN_INTERVAL_S, 0.1,
        "docs/states.md, DBC: two TC1 periods"
    );
    let mut g = engaged(LIMITS);
    let w = wish(900.0, 8, 0.0);
    assert_eq!(gear_of(g.command(w, 0.05, 2, 0.0)), 3);
    // 0.05 s later, reported 3: too soon.
    assert_eq!(gear_of(g.command(w, 0.05, 3, 0.0)), 3);
    // 0.10 s after the step (0.05 + 0.05, exact in binary): the next step.
    assert_eq!(gear_of(g.command(w, 0.05, 3, 0.0)), 4);
    // Just under the interval is too soon.
    let mut g = engaged(LIMITS);
    assert_eq!(gear_of(g.command(w, 0.05, 2, 0.0)), 3);
    assert_eq!(gear_of(g.command(w, 0.0999, 3, 0.0)), 3);
    assert_eq!(gear_of(g.command(w, 0.0002, 3, 0.0)), 4);
}

#[test]
fn shifts_only_at_standstill_when_the_profile_says_so() {
    let strict = Limits {
        shift_only_stopped: true,
        ..LIMITS
    };
    for (speed, expected) in [
        (1.0, 3),
        (-1.0, 3),
        (0.051, 3),
        (0.05, 4),
        (0.0, 4),
        (-0.05, 4),
    ] {
        let mut g = engaged(strict);
        assert_eq!(
            gear_of(g.command(wish(900.0, 8, 0.0), 0.01, 3, speed)),
            expected,
            "at {speed} m/s"
        );
        let mut g = engaged(strict);
        assert_eq!(
            gear_of(g.command(wish(900.0, 0, 0.0), 0.01, 3, speed)),
            if expected == 3 { 3 } else { 2 },
            "down at {speed} m/s"
        );
    }
    // Staying in gear while moving is no shift.
    let mut g = engaged(strict);
    assert_eq!(gear_of(g.command(wish(900.0, 3, 0.0), 0.01, 3, 2.0)), 3);
    assert_eq!(g.counts().clipped, 0);
    // Without the rule, the same wish shifts on the move.
    let mut g = engaged(LIMITS);
    assert_eq!(gear_of(g.command(wish(900.0, 8, 0.0), 0.01, 3, 1.0)), 4);
}

#[test]
fn clipped_counts_each_limit_and_nothing_else() {
    let mut g = engaged(LIMITS);
    // Within every limit (first request: no rate limit on rpm; curvature from 0 at 0.5/s).
    g.command(wish(1200.0, 1, 0.004), 0.01, 1, 0.0);
    assert_eq!(g.counts().clipped, 0);
    g.command(wish(1210.0, 1, 0.008), 0.01, 1, 0.0);
    assert_eq!(g.counts().clipped, 0);
    // Only the engine speed over its rate.
    g.command(wish(1300.0, 1, 0.008), 0.01, 1, 0.0);
    assert_eq!(g.counts().clipped, 1);
    // Only the curvature over its rate.
    g.command(wish(1300.0, 1, 0.1), 0.01, 1, 0.0);
    assert_eq!(g.counts().clipped, 2);
    // Only the gear.
    let mut g = engaged(LIMITS);
    g.command(wish(1200.0, 5, 0.0), 0.01, 1, 0.0);
    assert_eq!(g.counts().clipped, 1);
    // Only the absolute engine limit.
    let mut g = engaged(LIMITS);
    assert_eq!(
        g.command(wish(3000.0, 1, 0.0), 0.01, 1, 0.0),
        Command::Control {
            rpm: 2600.0,
            gear: 1,
            curvature_per_m: 0.0
        }
    );
    assert_eq!(g.counts().clipped, 1);
}

#[test]
fn rates_are_exact_per_period() {
    let mut g = engaged(LIMITS);
    g.seed_engine_speed(1000.0);
    let c = g.command(wish(2600.0, 1, 0.37), 0.01, 1, 0.0);
    assert_eq!(
        c,
        Command::Control {
            rpm: 1020.0,
            gear: 1,
            curvature_per_m: 0.005
        }
    );
    let c = g.command(wish(800.0, 1, -0.37), 0.02, 1, 0.0);
    match c {
        Command::Control {
            rpm,
            curvature_per_m,
            ..
        } => {
            assert!((rpm - 980.0).abs() < 1e-9, "{rpm}");
            assert!(
                (curvature_per_m - (-0.005)).abs() < 1e-12,
                "{curvature_per_m}"
            );
        }
        other => panic!("{other:?}"),
    }
    // A non-finite or negative dt moves nothing.
    for dt in [f64::NAN, -1.0] {
        let before = g.command(wish(800.0, 1, -0.005), 0.0, 1, 0.0);
        assert_eq!(g.command(wish(2600.0, 1, 0.37), dt, 1, 0.0), before);
    }
}

#[test]
fn curvature_never_exceeds_the_steering_limit() {
    let mut g = engaged(LIMITS);
    let mut last = 0.0;
    for _ in 0..200 {
        if let Command::Control {
            curvature_per_m, ..
        } = g.command(wish(900.0, 1, 3.0), 0.01, 1, 0.0)
        {
            last = curvature_per_m;
        }
    }
    assert_eq!(last, LIMITS.max_curvature);
    for _ in 0..400 {
        if let Command::Control {
            curvature_per_m, ..
        } = g.command(wish(900.0, 1, -3.0), 0.01, 1, 0.0)
        {
            last = curvature_per_m;
        }
    }
    assert_eq!(last, -LIMITS.max_curvature);
}
