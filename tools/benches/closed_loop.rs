//! Closed loop on the embedded bus: one whole FOLLOW run (master + plant + gateway nodes in
//! lockstep, real frames and authenticated datagrams) and, from it, the cost of one step.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use tools::runner::{RunOptions, bench_key, run_embedded};
use tools::scenario::Scenario;

fn bench(c: &mut Criterion) {
    let opts = RunOptions {
        key: Some(bench_key().unwrap()),
        ..RunOptions::default()
    };
    // 2 s simulated = 300 lockstep steps (with the 1 s before the command): per step = time / 300.
    let mut short = Scenario::load("follow").unwrap();
    short.duration_s = 2.0;
    c.bench_function("closed_loop_300_steps_follow", |b| {
        b.iter(|| run_embedded(&short, &opts).unwrap())
    });
    let full = Scenario::load("follow").unwrap();
    let mut g = c.benchmark_group("scenario");
    g.sample_size(10);
    g.bench_function("follow_smc_201_s", |b| {
        b.iter(|| run_embedded(&full, &opts).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
