//! A fleet in realtime on vcan1..vcan3 (issue 13): fleet-sim on the wall clock, three
//! plant-vcan + gateway pairs each on its own bus, candump on every bus. Every slave engages
//! and stays engaged, every standard message keeps its rate (±20 %) on every bus, and each
//! gateway hears the other two slaves' state broadcasts through fleet-sim's relay.

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use gateway::config::{FollowLaw, GatewayConfig};
use gateway::link::Key;
use std::time::Duration;
use tools::fleet_runner::{FleetScenario, lane_setups};
use vcan_tests::fleet::start_fleet_lanes;
use vcan_tests::stall_probe::StallProbe;
use vcan_tests::{
    Capture, Proc, bin, bus_lock, make_key, rates_off_standard_running, unix_now, work_dir,
};

/// Seconds of formation after the command.
const RUN_S: f64 = 20.0;
/// A guest CPU standing still this long counts as a host stall (as in tests/tests/service.rs).
const STALL_THRESHOLD: Duration = Duration::from_millis(15);
/// EEC1's staleness bound (3 periods) plus one control period plus 20 ms, s: the longest
/// look-back from a staleness disengagement to the stall that caused it (as service.rs).
const STALE_LOOKBACK_S: f64 = 0.060 + 0.010 + 0.020;
/// SCHED_FIFO priority of every lane's plant and gateway and of fleet-sim (as a tractor runs
/// them): candump and the rest of the guest wait for the control loops, not the reverse.
const PRIORITY: &str = "--realtime-priority=50";

#[test]
fn fleet_realtime_formation_on_vcan1_to_vcan3_keeps_every_bus_rate() {
    let _bus = bus_lock();
    let ifaces = ["vcan1", "vcan2", "vcan3"];
    let dir = work_dir("fleet_realtime");
    let key_path = make_key(&dir);
    let key = Key::load(&key_path).expect("load key");
    let mut sc = FleetScenario::load("formation").expect("formation");
    sc.duration_s = RUN_S;
    let setups = lane_setups(&sc, &GatewayConfig::default(), FollowLaw::Smc, &key).expect("lanes");
    // Captures first: every frame of the run is in them.
    let caps: Vec<Capture> = ifaces.iter().map(|i| Capture::start_on(&dir, i)).collect();
    let end = sc.command_at_s + sc.duration_s;
    let mut lanes = start_fleet_lanes(
        &dir,
        &setups,
        &ifaces,
        "realtime",
        &key_path,
        FollowLaw::Smc,
        // No --duration: the lanes start one after the other before the epoch is set, so a
        // duration from each one's start would end the first ones early; they are stopped
        // (SIGTERM: release, summary, exit 0) once fleet-sim is done.
        &[PRIORITY.into()],
        &[PRIORITY.into()],
    );
    let epoch = unix_now() + 0.5;
    let mut fargs: Vec<String> = vec![
        "formation".into(),
        "--clock=realtime".into(),
        format!("--epoch={epoch}"),
        "--key".into(),
        key_path.display().to_string(),
        format!("--bind=127.0.0.1:{}", lanes.relay),
        format!("--duration={RUN_S}"),
        PRIORITY.into(),
    ];
    fargs.extend(lanes.lane_args.iter().cloned());
    let probe = StallProbe::start(STALL_THRESHOLD);
    let mut fleet = Proc::spawn("fleet-sim", &dir, &bin("fleet-sim"), &fargs);
    fleet.expect_success(Duration::from_secs_f64(end + 60.0));
    for (ls, p) in setups.iter().zip(lanes.plants.iter_mut()) {
        assert!(
            p.running(),
            "{}'s plant-vcan ended early: {}",
            ls.id,
            p.stderr()
        );
    }
    for (ls, g) in setups.iter().zip(lanes.gateways.iter_mut()) {
        assert!(
            g.running(),
            "{}'s gateway ended early: {}",
            ls.id,
            g.stderr()
        );
        g.terminate(Duration::from_secs(30));
        let status = g.try_status();
        assert!(
            status.is_some_and(|s| s.success()),
            "{}'s gateway on SIGTERM: {status:?}\n{}",
            ls.id,
            g.stderr()
        );
    }
    let frames: Vec<_> = caps.into_iter().map(Capture::stop).collect();
    for p in &mut lanes.plants {
        p.terminate(Duration::from_secs(10));
    }
    let stalls = probe.finish();
    println!("fleet_realtime: {}", fleet.stderr().trim());
    // Rates over the engaged, steady part (3 s after the command to 1 s before the end), less
    // the time the whole guest stood still (its host's load, not the programs'). A
    // disengagement counts against the gateway unless a guest CPU stood still within its
    // staleness look-back (then no program on it could have kept a deadline, as in the hog
    // test); the rates are then taken up to the first such excused disengagement.
    let (w0, mut w1) = (epoch + sc.command_at_s + 3.0, epoch + end - 1.0);
    let mut blamed = Vec::new();
    let mut excused = Vec::new();
    for (ls, gw) in setups.iter().zip(&lanes.gateways) {
        let err = gw.stderr();
        assert!(
            err.lines().any(|l| l.contains(" engaged t=")),
            "{}: never engaged:\n{err}",
            ls.id
        );
        for l in err
            .lines()
            .filter(|l| l.contains("disengaged:") && !l.contains("gateway stopping"))
        {
            let t = l
                .rsplit_once(" t=")
                .and_then(|(_, t)| t.trim().parse::<f64>().ok())
                .unwrap_or_else(|| panic!("no t= in the disengagement line {l:?}"));
            if t < w0 || t >= w1 {
                continue;
            }
            if stalls.overlapping(t - STALE_LOOKBACK_S, t).is_empty() {
                blamed.push(format!("{}: {l}", ls.id));
            } else {
                excused.push(format!("{}: {l} (a guest CPU stalled just before)", ls.id));
                w1 = w1.min(t);
            }
        }
    }
    println!("fleet_realtime: disengagements excused by a stall of a guest CPU: {excused:?}");
    assert!(
        blamed.is_empty(),
        "disengaged while the formation ran, with no stall of the guest to excuse it: {blamed:?}"
    );
    let stalled_s = stalls.stalled_in(w0, w1);
    println!(
        "fleet_realtime: rates over {:.2} s; guest stalled {stalled_s:.3} s in it ({})",
        w1 - w0,
        stalls.scheduling
    );
    let mut wrong = Vec::new();
    for ((iface, fr), (ls, gw)) in ifaces
        .iter()
        .zip(&frames)
        .zip(setups.iter().zip(&lanes.gateways))
    {
        let label = format!("fleet_realtime {iface} ({})", ls.id);
        for w in rates_off_standard_running(&label, fr, w0, w1, stalled_s) {
            wrong.push(format!("{iface}: {w}"));
        }
        let err = gw.stderr();
        // The others' V through the relay: at 2 Hz from each of the two others.
        let heard = err
            .lines()
            .find(|l| l.starts_with("gateway: "))
            .unwrap_or_else(|| panic!("{}: no link summary:\n{err}", ls.id));
        println!("fleet_realtime: {}: {heard}", ls.id);
        let states = heard
            .split_once("neighbour states ")
            .and_then(|(_, r)| r.split(|c: char| !c.is_ascii_digit()).next())
            .and_then(|n| n.parse::<f64>().ok())
            .unwrap_or(0.0);
        assert!(
            states > 0.8 * 2.0 * 2.0 * RUN_S,
            "{}: {states} neighbour states accepted, about {} expected:\n{heard}",
            ls.id,
            4.0 * RUN_S
        );
    }
    assert!(wrong.is_empty(), "rates off by more than 20 %: {wrong:?}");
}
