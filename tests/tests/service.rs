//! The gateway as a service on vcan0: a stop signal releases the tractor, and realtime control
//! under a CPU hog on every (guest) CPU keeps its rates with `--realtime-priority`.

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use dbc::Frame;
use dbc::decoder::decode;
use gateway::config::FollowLaw;
use std::process::{Child, Command, Stdio};
use std::time::Duration;
use vcan_tests::stall_probe::StallProbe;
use vcan_tests::{
    Capture, bus_lock, make_key, pgn_sa, rates_off_standard_running, start_plant_and_gateway,
    start_plant_and_gateway_with, unix_now, weakened, work_dir,
};

/// A wake-up of the probe this much later than asked is a stall of the whole guest.
const STALL_THRESHOLD: Duration = Duration::from_millis(15);
/// The gateway's feedback staleness limit (tractor.dbc `StaleTimeoutMs` of EEC1, the
/// receive-check table's entry), ms.
const FEEDBACK_STALE_LIMIT_MS: f64 = 60.0;
/// EEC1's staleness bound (tractor.dbc `StaleTimeoutMs`, 3 periods) plus one control period,
/// s: the longest look-back from a staleness disengagement to the stall that caused it.
const STALE_LOOKBACK_S: f64 = 0.060 + 0.010 + 0.020;

/// The gateway's control period, s.
const CONTROL_PERIOD_S: f64 = 0.010;
/// Around the stop signal a wake-up this much later than asked counts as a stall.
const SIGTERM_STALL_THRESHOLD: Duration = Duration::from_millis(2);

/// The gateway's default source address.
const GW_SA: u8 = 0x80;
/// PGN of Address Claimed (J1939-81).
const PGN_ADDRESS_CLAIMED: u32 = 60928;

/// For a gateway line `feedback NAME stale: newest N ms old, limit L ms` logged at `t`: if
/// candump's newest NAME frame before `t` is older than L (the frame really was missing on
/// the bus), a sentence saying so; `None` for any other line, or a gap the bus does not show.
fn stale_confirmed_by_the_bus(line: &str, t: f64, frames: &[(f64, Frame)]) -> Option<String> {
    let rest = line.split_once("feedback ")?.1;
    let (name, rest) = rest.split_once(" stale: ")?;
    let limit_ms: f64 = rest
        .split_once("limit ")?
        .1
        .split_once(" ms")?
        .0
        .trim()
        .parse()
        .ok()?;
    let newest = frames
        .iter()
        .filter(|(ft, f)| *ft < t && name_of(f) == Some(name))
        .map(|(ft, _)| *ft)
        .fold(f64::NEG_INFINITY, f64::max);
    let gap_ms = (t - newest) * 1e3;
    // Against the configured limit too (feedback staleness 60 ms, docs/safety.md), so a
    // gateway that judged by a wrong, shorter limit is not excused by its own number.
    (gap_ms > limit_ms.max(FEEDBACK_STALE_LIMIT_MS)).then(|| {
        format!("the bus confirms it: candump's newest {name} {gap_ms:.1} ms before the verdict, limit {limit_ms:.0} ms; the plant was late")
    })
}

fn name_of(f: &Frame) -> Option<&'static str> {
    decode(f).ok().map(|d| d.message.name)
}

fn sig(f: &Frame, name: &str) -> Option<f64> {
    decode(f).ok()?.get(name)?.value()
}

fn from_gateway(f: &Frame) -> bool {
    pgn_sa(f).is_some_and(|(_, sa)| sa == GW_SA)
}

fn is_engaged_tsc1(f: &Frame) -> bool {
    from_gateway(f) && name_of(f) == Some("TSC1") && sig(f, "OverrideCtrlMode") == Some(1.0)
}

/// The three release frames of the safe state (docs/states.md).
fn is_release(f: &Frame) -> Option<&'static str> {
    if !from_gateway(f) {
        return None;
    }
    match name_of(f)? {
        "TSC1" if sig(f, "OverrideCtrlMode") == Some(0.0) => Some("TSC1"),
        "TC1" if sig(f, "DisengageDrivelineReq") == Some(1.0) && sig(f, "ReqGear") == Some(0.0) => {
            Some("TC1")
        }
        "AGSC"
            if sig(f, "CurvatureCmdStatus") == Some(0.0)
                && sig(f, "CommandedCurvature") == Some(0.0) =>
        {
            Some("AGSC")
        }
        _ => None,
    }
}

#[test]
fn sigterm_releases_the_tractor_within_one_period_and_the_recorder_agrees_with_candump() {
    let _bus = bus_lock();
    let dir = work_dir("sigterm_release");
    let key = make_key(&dir);
    let mut cap = Capture::start(&dir);
    let rec = dir.join("gateway-record.log");
    let mut lp = start_plant_and_gateway(
        &dir,
        "follow",
        FollowLaw::Smc,
        "realtime",
        &key,
        &[format!("--record={}", rec.display())],
        Some(30.0),
    );
    lp.start_master("master-sim", "realtime", &["--duration=30".to_string()]);
    // Engaged: speed-control TSC1 from the gateway for 2 s.
    cap.wait_for("the engaged gateway", Duration::from_secs(60), |fr| {
        fr.iter().filter(|(_, f)| is_engaged_tsc1(f)).count() >= 200
    });
    let pid = nix::unistd::Pid::from_raw(i32::try_from(lp.gateway.pid()).expect("pid"));
    // Stalls of the guest's CPUs around the signal (a wake-up of a SCHED_FIFO 99 probe more
    // than 2 ms late): the one thing that may hold the release back beyond its bound.
    let probe = StallProbe::start(SIGTERM_STALL_THRESHOLD);
    std::thread::sleep(Duration::from_millis(50));
    let t_kill = unix_now();
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).expect("kill");
    let status = lp
        .gateway
        .wait_for(Duration::from_secs(20))
        .expect("the gateway exits on SIGTERM");
    assert!(
        status.success(),
        "SIGTERM must exit 0 after releasing, got {status}; stderr:\n{}",
        lp.gateway.stderr()
    );
    let stalls = probe.finish();
    let frames = cap.stop();
    let err = lp.gateway.stderr();
    assert!(
        err.contains("stopping (SIGTERM): released the tractor (3 of 3 release frames sent, 3 seen on the bus)"),
        "no release report in the gateway's log:\n{err}"
    );
    assert!(
        err.contains("gateway stopped (SIGTERM)"),
        "no summary:\n{err}"
    );

    // What the gateway sent after the signal.
    let after: Vec<&(f64, Frame)> = frames
        .iter()
        .filter(|(t, f)| *t >= t_kill && from_gateway(f))
        .collect();
    let first_release = after
        .iter()
        .position(|(_, f)| is_release(f) == Some("TSC1"))
        .expect("a release TSC1 after SIGTERM");
    // Before it, at most one control period's commands (TSC1, TC1, AGSC of the tick that was
    // due when the signal came).
    let before: Vec<&str> = after[..first_release]
        .iter()
        .filter_map(|(_, f)| name_of(f))
        .collect();
    assert!(
        before.len() <= 3 && before.iter().filter(|n| **n == "TSC1").count() <= 1,
        "more than one control period of commands went out between SIGTERM and the release: {before:?}"
    );
    let round: Vec<&str> = after[first_release..]
        .iter()
        .take(3)
        .filter_map(|(_, f)| is_release(f))
        .collect();
    assert_eq!(
        round,
        ["TSC1", "TC1", "AGSC"],
        "the release round is TSC1 override disabled, TC1 neutral with the driveline disengaged, AGSC not intended to steer with curvature 0"
    );
    // The release within one control period of the signal, on candump's kernel time stamps
    // (the test's clock is the same CLOCK_REALTIME, read just before kill(2)). The signal
    // thread wakes the control loop at once; even without that wake-up the loop looks at the
    // stop request at its next deadline, at most one period later, and the release round is
    // the next thing it sends. Only a stall of the guest's CPUs (measured by the probe, never
    // assumed) may add to that: the time stalled in between is added to the bound and printed.
    let t_release = after[first_release].0;
    let latency_ms = (t_release - t_kill) * 1e3;
    assert!(
        stalls.fifo,
        "the stall probe needs SCHED_FIFO to tell the guest's stalls from the gateway's lateness: {}",
        stalls.scheduling
    );
    let stalled_ms = stalls.stalled_in(t_kill, t_release) * 1e3;
    let bound_ms = CONTROL_PERIOD_S * 1e3 + stalled_ms;
    println!(
        "sigterm_release: release TSC1 {latency_ms:.2} ms after SIGTERM ({} commands before it); bound {bound_ms:.2} ms (one control period{})",
        before.len(),
        if stalled_ms > 0.0 {
            format!(" + {stalled_ms:.2} ms of guest CPU stalls in between")
        } else {
            String::new()
        }
    );
    assert!(
        (0.0..=bound_ms).contains(&latency_ms),
        "the release TSC1 came {latency_ms:.2} ms after SIGTERM: more than one control period ({bound_ms:.2} ms with the guest's stalls)"
    );
    // After the round: nothing but address-claim answers.
    let later: Vec<String> = after[first_release + 3..]
        .iter()
        .filter(|(_, f)| pgn_sa(f).is_some_and(|(p, _)| p != PGN_ADDRESS_CLAIMED))
        .map(|(t, f)| format!("{t:.6} {:08X}", f.id()))
        .collect();
    assert!(
        later.is_empty(),
        "the gateway sent after its release round: {later:?}"
    );

    // The recorder wrote only what the socket accepted, flushed on the way out: its last
    // transmitted frame is candump's last frame from the gateway.
    let text = std::fs::read_to_string(&rec).expect("recorder log");
    let records = dbc::candump::parse_log(&text).expect("recorder log parses");
    let last_tx = records
        .iter()
        .rev()
        .find(|r| r.direction == Some(dbc::candump::Direction::Tx))
        .expect("transmitted frames in the recorder");
    let last_bus = frames
        .iter()
        .rev()
        .find(|(_, f)| from_gateway(f))
        .expect("gateway frames on the bus");
    assert_eq!(last_tx.frame, last_bus.1);
    assert!(
        records
            .iter()
            .any(|r| r.direction == Some(dbc::candump::Direction::Rx)),
        "received frames are recorded too"
    );
}

/// A busy loop on every CPU, at normal priority; killed when dropped.
struct CpuHog(Vec<Child>);

impl CpuHog {
    fn start() -> CpuHog {
        let n = std::thread::available_parallelism().map_or(2, |n| n.get());
        CpuHog(
            (0..n)
                .map(|_| {
                    Command::new("sh")
                        .args(["-c", "while :; do :; done"])
                        .stdin(Stdio::null())
                        .spawn()
                        .expect("hog")
                })
                .collect(),
        )
    }
}

impl Drop for CpuHog {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The CI setting of the hog run: 30 s of FOLLOW at SCHED_FIFO priority 50.
const HOG_RUN_S: f64 = 30.0;
const HOG_PRIORITY: u8 = 50;
/// Shortest hog run with a window left to judge (1 s after the engagement to 1 s before the end).
const MIN_HOG_RUN_S: f64 = 10.0;

/// Seconds of FOLLOW (the hog runs from the engagement on) and the SCHED_FIFO priority of
/// gateway, plant-vcan and master-sim: CI runs 30 s at priority 50 (it sets neither knob);
/// `tools/vcan-realtime-bench` runs 120 s at 50 and at 0 (normal scheduling) through
/// VCAN_HOG_RUN_S and VCAN_HOG_PRIORITY. A value that does not parse, or lies outside its range,
/// fails the test (never a quiet fallback to the default); a setting that weakens the test
/// (a shorter run, priority 0: no SCHED_FIFO assertion) says so in a `WEAKENED` line, which
/// tools/vcan-suite repeats in its summary.
fn hog_settings() -> (f64, u8) {
    let run_s = match std::env::var("VCAN_HOG_RUN_S") {
        Err(_) => HOG_RUN_S,
        Ok(text) => {
            let v: f64 = text
                .trim()
                .parse()
                .unwrap_or_else(|e| panic!("VCAN_HOG_RUN_S={text:?} does not parse: {e}"));
            assert!(
                v.is_finite() && (MIN_HOG_RUN_S..=3600.0).contains(&v),
                "VCAN_HOG_RUN_S={text:?} is outside [{MIN_HOG_RUN_S}, 3600] s"
            );
            if v < HOG_RUN_S {
                weakened(
                    "realtime_hog",
                    &format!("VCAN_HOG_RUN_S={v}: rates judged over {v} s, not {HOG_RUN_S} s"),
                );
            }
            v
        }
    };
    let prio = match std::env::var("VCAN_HOG_PRIORITY") {
        Err(_) => HOG_PRIORITY,
        Ok(text) => {
            let v: u8 = text
                .trim()
                .parse()
                .ok()
                .filter(|v| *v <= 99)
                .unwrap_or_else(|| {
                    panic!("VCAN_HOG_PRIORITY={text:?} is not a priority in 0..=99")
                });
            if v == 0 {
                weakened(
                    "realtime_hog",
                    "VCAN_HOG_PRIORITY=0: normal scheduling, the SCHED_FIFO assertion is DROPPED",
                );
            }
            v
        }
    };
    (run_s, prio)
}

#[test]
fn realtime_follow_under_a_cpu_hog_with_priority_keeps_its_rates() {
    let _bus = bus_lock();
    let (run_s, prio) = hog_settings();
    let priority = format!("--realtime-priority={prio}");
    println!("realtime_hog: {run_s} s of FOLLOW, CPU hog on every CPU, {priority}");
    let dir = work_dir("realtime_hog");
    let key = make_key(&dir);
    let mut cap = Capture::start(&dir);
    let gw_s = 1.0 + run_s + 1.0;
    let mut lp = start_plant_and_gateway_with(
        &dir,
        "follow",
        FollowLaw::Smc,
        "realtime",
        &key,
        std::slice::from_ref(&priority),
        &[format!("--duration={gw_s}"), priority.clone()],
        Some(run_s),
    );
    lp.start_master(
        "master-sim",
        "realtime",
        &[format!("--duration={run_s}"), priority.clone()],
    );
    // The hog starts once the gateway is engaged (FOLLOW is running): the engagement itself is
    // other tests' business; this one is about keeping the deadlines while it runs.
    cap.wait_for("the engaged gateway", Duration::from_secs(60), |fr| {
        fr.iter().any(|(_, f)| is_engaged_tsc1(f))
    });
    let probe = StallProbe::start(STALL_THRESHOLD);
    let hog = CpuHog::start();
    lp.master()
        .expect_success(Duration::from_secs_f64(run_s + 60.0));
    lp.gateway.expect_success(Duration::from_secs(60));
    let frames = cap.stop();
    lp.plant.expect_success(Duration::from_secs(60));
    drop(hog);
    let stalls = probe.finish();
    assert!(
        stalls.fifo,
        "the stall probe needs SCHED_FIFO to tell the guest's stalls from the programs' lateness: {}",
        stalls.scheduling
    );
    let err = lp.gateway.stderr();
    for l in err
        .lines()
        .filter(|l| l.contains("control period:") || l.contains("CAN receive latency"))
    {
        println!("realtime_hog: gateway {l}");
    }
    for l in lp
        .plant
        .stderr()
        .lines()
        .filter(|l| l.contains("model period"))
    {
        println!("realtime_hog: {l}");
    }
    let disengaged: Vec<&str> = err
        .lines()
        .filter(|l| l.contains("disengaged:") && !l.contains("gateway stopping"))
        .collect();
    // The master stops sending at the end: that timeout comes after the window below and is
    // the run's own end, not a fault.
    let engaged_at = frames
        .iter()
        .find(|(_, f)| is_engaged_tsc1(f))
        .map(|(t, _)| *t)
        .expect("the gateway engaged");
    let (w0, w1) = (engaged_at + 1.0, lp.epoch + 1.0 + run_s - 1.0);
    let stalled_s = stalls.stalled_in(w0, w1);
    let in_window = stalls.overlapping(w0, w1);
    let longest_ms = in_window
        .iter()
        .map(|s| s.length_s() * 1e3)
        .fold(0.0, f64::max);
    println!(
        "realtime_hog: guest CPUs stalled {} times in the window, {stalled_s:.3} s in all, longest {longest_ms:.0} ms (host load; probes: {})",
        in_window.len(),
        stalls.scheduling
    );
    // The best any timer-driven loop could do in this guest (measured, not asserted).
    for f in &stalls.floors {
        println!("realtime_hog: timer floor {f}");
    }
    // A disengagement counts against the gateway unless a guest CPU stood still within its
    // staleness look-back: the program on it (the gateway, or the plant sending EEC1) could not
    // have kept any deadline.
    let mut blamed = Vec::new();
    let mut excused = Vec::new();
    for l in &disengaged {
        let t = l
            .rsplit_once(" t=")
            .and_then(|(_, t)| t.trim().parse::<f64>().ok())
            .unwrap_or_else(|| panic!("no t= in the disengagement line {l:?}"));
        // From the engagement on, not only from the window's start: a verdict in the first
        // second (the hog starting) explains the release frames that follow it in the window
        // (seen on a loaded host: EEC1 stale 63 ms, 1887 releases "unexplained").
        if t < engaged_at || t >= w1 {
            continue;
        }
        let cause = stalls.overlapping(t - STALE_LOOKBACK_S, t);
        // A stale-feedback verdict the bus confirms (candump's newest frame of that message
        // before the verdict is older than the limit) is the gateway doing its job: the plant
        // was late (seen on a loaded host: plant-vcan's model period max 126 ms with no guest
        // CPU stalled), not the gateway. Excused, and said so; any other verdict is blamed.
        if let Some(late) = stale_confirmed_by_the_bus(l, t, &frames) {
            excused.push(format!("{l} ({late})"));
        } else if cause.is_empty() {
            blamed.push(l.to_string());
        } else {
            excused.push(format!(
                "{l} (a guest CPU stalled {:.0} ms just before)",
                cause.iter().map(|s| s.length_s() * 1e3).fold(0.0, f64::max)
            ));
        }
    }
    let releases_in_window = frames
        .iter()
        .filter(|(t, f)| *t >= w0 && *t < w1 && is_release(f) == Some("TSC1"))
        .count();
    println!(
        "realtime_hog: {releases_in_window} release TSC1 frames in the engaged window; gateway log: {} disengagement(s) {disengaged:?}; excused (a guest CPU stalled, or the bus confirms the stale feedback): {excused:?}",
        disengaged.len()
    );
    let mut tsc1_times = Vec::new();
    let mut eec1_times = Vec::new();
    for (t, f) in &frames {
        if *t < w0 || *t >= w1 {
            continue;
        }
        if let Some(n) = name_of(f) {
            if n == "TSC1" {
                tsc1_times.push(*t);
            }
            if n == "EEC1" {
                eec1_times.push(*t);
            }
        }
    }
    let pct = |times: &[f64], q: f64| {
        let mut gaps: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        gaps.sort_by(f64::total_cmp);
        if gaps.is_empty() {
            return 0.0;
        }
        let i = ((q * gaps.len() as f64).ceil() as usize).clamp(1, gaps.len()) - 1;
        gaps[i] * 1e3
    };
    println!(
        "realtime_hog: TSC1 period p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms; EEC1 period p99 {:.2} ms, max {:.2} ms (candump, {:.0} s window)",
        pct(&tsc1_times, 0.5),
        pct(&tsc1_times, 0.99),
        pct(&tsc1_times, 1.0),
        pct(&eec1_times, 0.99),
        pct(&eec1_times, 1.0),
        w1 - w0
    );
    // What the bus carried before each disengagement the stalls do not explain: EEC1's kernel
    // receive times on candump's socket, relative to the gateway's verdict.
    for l in &blamed {
        let Some(t) = l
            .rsplit_once(" t=")
            .and_then(|(_, t)| t.trim().parse::<f64>().ok())
        else {
            continue;
        };
        let before: Vec<String> = frames
            .iter()
            .filter(|(ft, f)| *ft >= t - 0.2 && *ft <= t + 0.05 && name_of(f) == Some("EEC1"))
            .map(|(ft, _)| format!("{:+.1}", (ft - t) * 1e3))
            .collect();
        println!("realtime_hog: EEC1 on candump around the verdict (ms): {before:?}");
    }
    // Rates over the time the guest ran (a stalled guest sends nothing, and the gateway skips
    // the periods it missed rather than bursting them).
    let wrong = rates_off_standard_running("realtime_hog", &frames, w0, w1, stalled_s);
    if prio > 0 {
        assert!(
            err.contains(&format!("SCHED_FIFO priority {prio}")),
            "the gateway did not run with SCHED_FIFO:\n{err}"
        );
    }
    // Judged on the log and the bus: no disengagement while the guest ran, and no release frame
    // in the window unless an excused disengagement explains it (the master's own end, after
    // the window, times the link out and is not counted).
    assert!(
        blamed.is_empty(),
        "the gateway disengaged under the hog while the guest's CPUs were running: {blamed:?}"
    );
    assert!(
        releases_in_window == 0 || !excused.is_empty(),
        "{releases_in_window} release frames in the window with no disengagement to explain them"
    );
    assert!(
        wrong.is_empty(),
        "rates off by more than 20 % under the hog: {wrong:?}"
    );
}
