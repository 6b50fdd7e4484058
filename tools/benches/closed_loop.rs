//! Closed loop on the embedded bus: one step of a running FOLLOW run (master + plant + gateway
//! nodes in lockstep, real frames and authenticated datagrams, after the claims and the
//! engagement), and whole runs (set-up included).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use criterion::{Criterion, criterion_group, criterion_main};
use std::time::{Duration, Instant};
use tools::runner::{EmbeddedRun, RunOptions, bench_key, run_embedded};
use tools::scenario::Scenario;

fn bench(c: &mut Criterion) {
    let opts = RunOptions {
        key: Some(bench_key().unwrap()),
        ..RunOptions::default()
    };
    let full = Scenario::load("follow").unwrap();
    // Steps 500.. of the 201 s run (engaged, following), timed one after the other; a new run
    // is set up (untimed) whenever one ends.
    const WARM_UP: u32 = 500;
    c.bench_function("closed_loop_step_follow", |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            let mut left = iters;
            while left > 0 {
                let mut run = EmbeddedRun::new(&full, &opts).unwrap();
                for k in 0..WARM_UP {
                    run.step(k).unwrap();
                }
                let n = left.min(u64::from(run.steps() - WARM_UP + 1));
                let started = Instant::now();
                for k in WARM_UP..WARM_UP + n as u32 {
                    run.step(std::hint::black_box(k)).unwrap();
                }
                total += started.elapsed();
                left -= n;
            }
            total
        })
    });
    // 2 s simulated = 300 lockstep steps (with the 1 s before the command): per step = time / 300.
    let mut short = Scenario::load("follow").unwrap();
    short.duration_s = 2.0;
    c.bench_function("closed_loop_300_steps_follow", |b| {
        b.iter(|| run_embedded(&short, &opts).unwrap())
    });
    let mut g = c.benchmark_group("scenario");
    g.sample_size(10);
    g.bench_function("follow_smc_201_s", |b| {
        b.iter(|| run_embedded(&full, &opts).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
