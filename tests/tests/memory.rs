//! master-sim's memory stays flat over a long simulated run (README: "its memory stays
//! constant over any run length"): FOLLOW in lockstep on vcan0 for 300 simulated seconds
//! (30,001 steps) with its truth CSV streamed to disk, RssAnon (heap and stacks) read from
//! /proc/PID/status while it runs.

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use gateway::config::FollowLaw;
use std::time::{Duration, Instant};
use vcan_tests::{bus_lock, make_key, start_plant_and_gateway, work_dir};

/// Simulated seconds after the command.
const RUN_S: f64 = 300.0;
/// Most RssAnon may grow from the end of the first fifth of the run to its end, kB. Kept truth
/// rows (48 bytes a step) would add 1,150 kB over the last four fifths (24,000 steps); a
/// datagram or frame kept per step at least as much. 64 kB is 16 pages: room for the
/// allocator's page-granular growth and the stack, nothing that grows with the run.
const MAX_GROWTH_KB: u64 = 64;

/// A field of /proc/PID/status in kB (None once the process has exited).
fn status_kb(text: &str, field: &str) -> Option<u64> {
    text.lines()
        .find_map(|l| l.strip_prefix(field))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
}

/// (VmRSS, RssAnon, RssFile) of process `pid`, kB (None once it has exited).
fn vm_rss_kb(pid: u32) -> Option<(u64, u64, u64)> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    Some((
        status_kb(&text, "VmRSS:")?,
        status_kb(&text, "RssAnon:")?,
        status_kb(&text, "RssFile:")?,
    ))
}

#[test]
fn master_sim_memory_is_flat_over_a_long_lockstep_run() {
    let _bus = bus_lock();
    let dir = work_dir("master_sim_memory");
    let key = make_key(&dir);
    let truth = dir.join("master-truth.csv");
    let mut lp = start_plant_and_gateway(
        &dir,
        "follow",
        FollowLaw::Smc,
        "lockstep",
        &key,
        &[],
        Some(RUN_S),
    );
    lp.start_master(
        "master-sim",
        "lockstep",
        &[
            format!("--duration={RUN_S}"),
            format!("--truth={}", truth.display()),
        ],
    );
    let pid = lp.master().pid();
    // (wall s since the start, VmRSS kB), every 50 ms until master-sim exits.
    let started = Instant::now();
    let mut samples: Vec<(f64, (u64, u64, u64))> = Vec::new();
    while lp.master().running() {
        if let Some(kb) = vm_rss_kb(pid) {
            samples.push((started.elapsed().as_secs_f64(), kb));
        }
        assert!(
            started.elapsed() < Duration::from_secs(3000),
            "master-sim still running after 3000 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    lp.master().expect_success(Duration::from_secs(10));
    lp.gateway.expect_success(Duration::from_secs(30));
    lp.plant.expect_success(Duration::from_secs(30));
    // The whole run happened: a truth row per step.
    let rows = std::fs::read_to_string(&truth).unwrap().lines().count() - 1;
    let steps = ((1.0 + RUN_S) / 0.01).round() as usize + 1;
    assert_eq!(rows, steps, "truth rows");
    let wall = samples.last().map_or(0.0, |s| s.0);
    assert!(
        samples.len() >= 50,
        "only {} VmRSS samples over {wall:.1} s",
        samples.len()
    );
    // Lockstep advances evenly in wall time: the first fifth of the samples is the first
    // fifth of the run (60 simulated s: start-up, the command at 1 s, engagement).
    // RssAnon is what a run can grow: heap and stacks. VmRSS also counts the program's own
    // pages as they are first run (RssFile; RssShmem in the guest, whose files live in the
    // initramfs): at most the binary's size, whatever the run's length. One CI run saw VmRSS
    // grow by 540 kB near its end (its parts not recorded); the bound is on RssAnon.
    for i in 0..=4 {
        let (t, (rss, anon, file)) = samples[(samples.len() - 1) * i / 4];
        println!(
            "master_sim_memory: at {t:5.1} s wall VmRSS {rss} kB, RssAnon {anon} kB, RssFile {file} kB"
        );
    }
    let fifth = samples.len() / 5;
    let anon = |s: &[(f64, (u64, u64, u64))]| s.iter().map(|s| s.1.1).max().unwrap();
    let warm = anon(&samples[..fifth]);
    let later = anon(&samples[fifth..]);
    let last = samples.last().unwrap().1.1;
    println!(
        "master_sim_memory: {} steps in {wall:.1} s wall; RssAnon {warm} kB by the end of the first fifth, at most {later} kB after it, {last} kB at the end ({} samples)",
        steps,
        samples.len()
    );
    assert!(
        later <= warm + MAX_GROWTH_KB,
        "master-sim's RssAnon grew from {warm} kB to {later} kB over the run (bound +{MAX_GROWTH_KB} kB)"
    );
}
