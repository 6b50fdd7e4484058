//! The slave reads its commands back (issue 16) over vcan0, plant-vcan, gateway and master-sim
//! as separate processes: stuck steering and the operator's override put the tractor in the
//! safe state within the bound from the fault's onset, with the reason in the gateway's log,
//! exactly as the in-process run does; and the write-to-echo latency of the gateway's commands
//! on vcan0 in realtime (p99 within two control periods).

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use gateway::config::{FollowLaw, GatewayConfig};
use gateway::lockstep::trace_csv;
use plant_vcan::FaultConfig;
use std::time::Duration;
use tools::runner::{RunOptions, run_embedded};
use tools::scenario::Scenario;
use vcan_tests::stall_probe::StallProbe;
use vcan_tests::{
    bus_lock, first_difference, make_key, start_plant_and_gateway, start_plant_and_gateway_with,
    work_dir,
};

/// Simulated seconds of FOLLOW after the command.
const RUN_S: f64 = 8.0;
const CONTROL_PERIOD_S: f64 = 0.01;
/// A wake-up of the stall probe this much later than asked is a stall of the guest.
const ECHO_STALL_THRESHOLD: Duration = Duration::from_millis(5);
/// AGMI period, s.
const AGMI_PERIOD_S: f64 = 0.1;

/// FOLLOW in lockstep as three processes with plant fault flags; returns the gateway's trace CSV,
/// its stderr and the key file.
fn lockstep_with_plant_flags(
    test: &str,
    plant_flags: &[String],
) -> (String, String, std::path::PathBuf) {
    let dir = work_dir(test);
    let key = make_key(&dir);
    let mut lp = start_plant_and_gateway_with(
        &dir,
        "follow",
        FollowLaw::Smc,
        "lockstep",
        &key,
        plant_flags,
        &[],
        Some(RUN_S),
    );
    lp.start_master("master-sim", "lockstep", &[format!("--duration={RUN_S}")]);
    lp.master().expect_success(Duration::from_secs(600));
    lp.gateway.expect_success(Duration::from_secs(30));
    lp.plant.expect_success(Duration::from_secs(30));
    let trace = std::fs::read_to_string(dir.join("gateway-trace.csv")).unwrap();
    (trace, lp.gateway.stderr(), key)
}

/// The in-process run with the same faults, as the gateway's trace CSV.
fn embedded_trace(faults: FaultConfig, key_file: &std::path::Path) -> String {
    let mut sc = Scenario::load("follow").unwrap();
    sc.duration_s = RUN_S;
    let key = gateway::link::Key::load(key_file).unwrap();
    let opts = RunOptions {
        law: FollowLaw::Smc,
        faults,
        key: Some(key),
        ..RunOptions::default()
    };
    trace_csv(&run_embedded(&sc, &opts).unwrap().gateway)
}

/// Time of the first step that is not engaged after an engaged one, from a trace CSV.
fn safe_state_at(trace: &str) -> f64 {
    let mut was_engaged = false;
    for line in trace.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let step: u32 = f[0].parse().unwrap();
        let engaged = f[2] == "1";
        if was_engaged && !engaged {
            return f64::from(step) * CONTROL_PERIOD_S;
        }
        was_engaged |= engaged;
    }
    panic!("the gateway never went from engaged to the safe state");
}

fn check(
    test: &str,
    plant_flags: &[String],
    faults: FaultConfig,
    onset: f64,
    bound: f64,
    why: &str,
) {
    let _bus = bus_lock();
    let (trace, log, key) = lockstep_with_plant_flags(test, plant_flags);
    let t = safe_state_at(&trace);
    let took = t - onset;
    let line = log
        .lines()
        .find(|l| l.contains("disengaged:"))
        .unwrap_or("(no disengagement in the gateway's log)")
        .trim()
        .to_string();
    println!(
        "{test}: safe state {took:.3} s after the onset (bound {bound:.3} s); gateway: {line}"
    );
    assert!(
        line.contains(why),
        "{test}: logged {line:?}, wanted {why:?}"
    );
    assert!(
        (0.0..=bound + 1e-9).contains(&took),
        "{test}: {took:.3} s after the onset, bound {bound:.3} s"
    );
    // The trace (engaged, every command) is the in-process run's bit for bit: the echo over
    // vcan0 and the embedded bus's echo confirm the same frames at the same steps.
    let reference = embedded_trace(faults, &key);
    if let Some((n, a, b)) = first_difference(&trace, &reference) {
        panic!(
            "{test}: trace differs from run_embedded at line {n}:\n  vcan0:    {a}\n  embedded: {b}"
        );
    }
}

#[test]
fn read_back_stuck_steering_lockstep() {
    let onset = 1.5;
    let p = GatewayConfig::default().plausibility;
    check(
        "read_back_stuck_steering",
        &[format!("--stuck-steering-at={onset}")],
        FaultConfig {
            stuck_steering_at_s: Some(onset),
            ..FaultConfig::default()
        },
        onset,
        0.3 + p.latency_s + AGMI_PERIOD_S + p.sustain_s + AGMI_PERIOD_S + CONTROL_PERIOD_S,
        "actuator implausible: steering does not follow",
    );
}

#[test]
fn read_back_operator_override_lockstep() {
    let onset = 5.0;
    check(
        "read_back_operator_override",
        &[format!("--operator-grabs-at={onset}")],
        FaultConfig {
            operator_grabs_at_s: Some(onset),
            ..FaultConfig::default()
        },
        onset,
        AGMI_PERIOD_S + CONTROL_PERIOD_S,
        "operator override: operator steering input active",
    );
}

/// Realtime FOLLOW on vcan0: every command comes back as its echo (CAN_RAW_RECV_OWN_MSGS);
/// the gateway prints the write-to-echo latency (from the control period that produced the
/// frame to the control thread taking its echo) when it stops. Bound: p99 within two control
/// periods. vcan hands the echo back within microseconds and the control thread waits on its
/// CAN queue, so an echo waits at most for the rest of its own period's work and one late
/// wake-up (the guest's timer floor: a SCHED_FIFO 99 thread wakes 4.4 ms late at p99 even
/// under a CPU hog; 6.26 ms p99 measured here): 20 ms leaves three times the figure. A stall
/// of the guest's CPUs (the probe's, wake-ups more than 5 ms late) holds every echo in flight
/// back by its length: the longest one in the run is added to the bound, and printed.
#[test]
fn read_back_echo_latency_realtime() {
    let _bus = bus_lock();
    let dir = work_dir("read_back_echo_latency");
    let key = make_key(&dir);
    let run_s = 10.0;
    let gw_s = 1.0 + run_s + 1.0;
    let probe = StallProbe::start(ECHO_STALL_THRESHOLD);
    let t0 = vcan_tests::unix_now();
    let mut lp = start_plant_and_gateway(
        &dir,
        "follow",
        FollowLaw::Smc,
        "realtime",
        &key,
        &[format!("--duration={gw_s}")],
        Some(run_s),
    );
    lp.start_master("master-sim", "realtime", &[format!("--duration={run_s}")]);
    lp.master()
        .expect_success(Duration::from_secs_f64(run_s + 30.0));
    lp.gateway.expect_success(Duration::from_secs(30));
    let t1 = vcan_tests::unix_now();
    lp.plant.expect_success(Duration::from_secs(30));
    let stalls = probe.finish();
    let err = lp.gateway.stderr();
    let line = err
        .lines()
        .find(|l| l.contains("write-to-echo"))
        .unwrap_or_else(|| panic!("no write-to-echo line from the gateway:\n{err}"))
        .trim()
        .to_string();
    println!("read_back_echo_latency (realtime FOLLOW {run_s} s on vcan0): {line}");
    let n: u64 = line
        .split(" over ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap();
    assert!(n > 100, "only {n} echoes measured: {line}");
    let p99_ms: f64 = line
        .split("p99 ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no p99 in {line:?}"));
    assert!(
        stalls.fifo,
        "the stall probe needs SCHED_FIFO to tell the guest's stalls from the gateway's lateness: {}",
        stalls.scheduling
    );
    // A guest CPU stall of length L can delay at most the echoes written from 2 control
    // periods before it to its end: rate x (L + 2 P) of them. While all the stalls together
    // can reach fewer than 1 % of the echoes, they cannot move the p99: the bound is two control
    // periods alone; otherwise the longest stall is added (a loaded host).
    let in_run = stalls.overlapping(t0, t1);
    let longest_ms = in_run
        .iter()
        .map(|s| s.length_s() * 1e3)
        .fold(0.0, f64::max);
    // Echoes come while FOLLOW runs (run_s), not over the whole start-up to exit.
    let rate = n as f64 / run_s;
    let reach: f64 = in_run
        .iter()
        .map(|s| rate * (s.length_s() + 2.0 * CONTROL_PERIOD_S))
        .sum();
    let stalls_reach_p99 = reach >= 0.01 * n as f64;
    let bound_ms = 2.0 * CONTROL_PERIOD_S * 1e3 + if stalls_reach_p99 { longest_ms } else { 0.0 };
    println!(
        "read_back_echo_latency: write-to-echo p99 {p99_ms:.3} ms, bound {bound_ms:.2} ms (two control periods{}); {} guest CPU stalls could delay at most {reach:.0} of {n} echoes",
        if stalls_reach_p99 {
            format!(" + the longest guest CPU stall, {longest_ms:.2} ms")
        } else {
            String::new()
        },
        in_run.len()
    );
    assert!(
        p99_ms <= bound_ms,
        "write-to-echo p99 {p99_ms} ms above {bound_ms:.2} ms: {line}"
    );
    // The median: stalls that cannot reach half the echoes cannot move it, so it is held to one
    // control period (measured 1.2-1.3 ms; a guest stalled half the time is not a test).
    let p50_ms: f64 = line
        .split("p50 ")
        .nth(1)
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("no p50 in {line:?}"));
    assert!(
        reach < 0.5 * n as f64,
        "the guest's stalls could reach {reach:.0} of {n} echoes: no median to judge"
    );
    assert!(
        p50_ms <= CONTROL_PERIOD_S * 1e3,
        "write-to-echo p50 {p50_ms} ms above one control period: {line}"
    );
}
