//! Issue #15: a closed-loop step on the embedded bus (master + plant + gateway in lockstep)
//! allocates nothing after warm-up. A counting global allocator (`stats_alloc`, in this test
//! binary only) counts every allocation and reallocation made during each step of a signed
//! FOLLOW run. The binary has no test harness (`harness = false`): the harness's own thread
//! allocates now and then while a test runs, which a process-wide count would see.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use stats_alloc::{INSTRUMENTED_SYSTEM, StatsAlloc};
use std::alloc::System;
use tools::runner::{EmbeddedRun, RunOptions, bench_key};
use tools::scenario::Scenario;

#[global_allocator]
static GLOBAL: &StatsAlloc<System> = &INSTRUMENTED_SYSTEM;

/// Allocations and reallocations so far.
fn allocations() -> usize {
    let s = GLOBAL.stats();
    s.allocations + s.reallocations
}

fn main() {
    closed_loop_step_allocates_nothing_after_warm_up();
    println!("step_allocations: 1 passed, 0 failed");
}

fn closed_loop_step_allocates_nothing_after_warm_up() {
    let opts = RunOptions {
        key: Some(bench_key().unwrap()),
        ..RunOptions::default()
    };
    let mut sc = Scenario::load("follow").unwrap();
    sc.duration_s = 20.0;
    let mut run = EmbeddedRun::new(&sc, &opts).unwrap();
    // Warm-up: address claims, the command at 1 s, engagement, every queue at its size.
    let warm_up = 500;
    for k in 0..warm_up {
        run.step(k).unwrap();
    }
    let mut per_step = Vec::with_capacity(run.steps() as usize + 1);
    for k in warm_up..=run.steps() {
        let before = allocations();
        run.step(k).unwrap();
        per_step.push((k, run.last_step_datagrams(), allocations() - before));
    }
    let out = run.finish().unwrap();
    // The run did what a FOLLOW run does: engaged, and the master got the slave's replies.
    assert!(out.gateway.iter().any(|r| r.engaged), "never engaged");
    assert!(out.replies > 0, "no reply reached the master");
    // Every step allocates nothing: the bus side (master tick, plant model and feedback,
    // gateway control period and commands, the sync) and the link (the master's `M` every
    // 0.5 s and its requests signed, verified, parsed and answered, the slave's replies
    // verified by the master), all of it in fixed buffers on the stack.
    let link: Vec<_> = per_step.iter().filter(|(_, d, _)| *d > 0).collect();
    assert!(
        per_step.len() > 1500 && link.len() > 20,
        "{} steps, {} with a datagram",
        per_step.len(),
        link.len()
    );
    let allocating: Vec<_> = per_step.iter().filter(|(_, _, n)| *n > 0).collect();
    assert!(
        allocating.is_empty(),
        "{} of {} steps allocated (step, datagrams, allocations): {:?}",
        allocating.len(),
        per_step.len(),
        &allocating[..allocating.len().min(20)]
    );
    let link_datagrams: usize = link.iter().map(|(_, d, _)| d).sum();
    eprintln!(
        "{} steps, {} of them with {} datagrams: 0 allocations",
        per_step.len(),
        link.len(),
        link_datagrams
    );
}
