//! Cost of one control step: the sliding-mode FOLLOW step and the GOTO step (spline projection,
//! risk index, Eq. 25 and the avoidance blend).

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use gateway::control::{
    AvoidanceMode, FollowController, FollowInput, GotoConfig, GotoController, MasterEstimate,
    Operation, Pose, SlidingModeFollow, SlidingModeGains, VehicleGeometry, VehicleMotion,
};

fn follow_step(c: &mut Criterion) {
    let Ok(mut controller) = SlidingModeFollow::new(SlidingModeGains::default()) else {
        return;
    };
    let input = FollowInput {
        slave: VehicleMotion {
            pose: Pose::new(3.4, -1.4, 0.087),
            speed_mps: 0.9,
            yaw_rate_radps: -0.02,
        },
        master: VehicleMotion {
            pose: Pose::new(0.0, 0.5, 0.0),
            speed_mps: 1.0,
            yaw_rate_radps: 0.0,
        },
        d_m: 2.0,
        gamma_rad: FRAC_PI_4,
        geometry: VehicleGeometry::default(),
    };
    c.bench_function("smc_follow_step", |b| {
        b.iter(|| black_box(controller.step(black_box(&input), black_box(0.05))));
    });
}

fn goto_step(c: &mut Criterion) {
    let config = GotoConfig {
        operation: Operation::Transport,
        avoidance_mode: AvoidanceMode::ChangePathway,
        ..GotoConfig::default()
    };
    let Ok(template) = GotoController::to_target(
        Pose::new(0.0, 0.0, 0.0),
        Pose::new(30.0, 60.0, FRAC_PI_2),
        config,
    ) else {
        return;
    };
    let master = MasterEstimate {
        pose: Pose::new(-10.0, 30.0, FRAC_PI_2),
        speed: 1.0,
        yaw_rate: 0.0,
        age_s: 0.2,
    };
    let slave = Pose::new(0.3, 12.0, 0.1);
    c.bench_function("goto_step", |b| {
        // A fresh controller per batch keeps the projection cursor (and so the work) the same.
        b.iter_batched_ref(
            || template.clone(),
            |g| black_box(g.step(black_box(&slave), 1.0, Some(black_box(&master)), 1.0)),
            criterion::BatchSize::SmallInput,
        );
    });
}

criterion_group!(benches, follow_step, goto_step);
criterion_main!(benches);
