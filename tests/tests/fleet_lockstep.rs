//! Lockstep of a fleet over one vcan bus per slave (issue 13): fleet-sim as the bench clock
//! and radio, and per slave a plant-vcan and a gateway on its own bus (as on real tractors),
//! all separate processes, reproduce the in-process `tools::fleet_runner::run_fleet` bit for
//! bit: every lane's plant truth, gateway trace and link counters, and the master's truth.

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use gateway::config::{FollowLaw, GatewayConfig};
use gateway::link::Key;
use gateway::lockstep::trace_csv;
use plant_vcan::lockstep::truth_csv;
use std::path::Path;
use std::time::Duration;
use tools::fleet_runner::{FleetScenario, lane_setups, min_pairwise, run_fleet};
use tools::master::master_csv;
use tools::runner::RunOptions;
use vcan_tests::fleet::{FleetLanes, start_fleet_lanes};
use vcan_tests::{Proc, bin, bus_lock, first_difference, make_key, work_dir};

/// Simulated seconds after the command of CI's fleet runs.
const FLEET_DURATION_S: f64 = 60.0;
/// Shortest fleet run: the command at 1 s and the formation closing up after it.
const MIN_FLEET_DURATION_S: f64 = 20.0;

/// Simulated seconds after the command: 60 s unless VCAN_FLEET_DURATION_S says otherwise (a
/// value under 20 s or one that does not parse fails the test rather than weakening it).
fn fleet_duration() -> f64 {
    let Ok(text) = std::env::var("VCAN_FLEET_DURATION_S") else {
        return FLEET_DURATION_S;
    };
    let d: f64 = text
        .trim()
        .parse()
        .unwrap_or_else(|e| panic!("VCAN_FLEET_DURATION_S={text:?}: {e}"));
    assert!(
        d.is_finite() && d >= MIN_FLEET_DURATION_S,
        "VCAN_FLEET_DURATION_S={d}: use >= {MIN_FLEET_DURATION_S}"
    );
    if d < FLEET_DURATION_S {
        vcan_tests::weakened(
            "fleet_lockstep",
            &format!(
                "VCAN_FLEET_DURATION_S={d}: the fleet compared bit for bit over {d} s, not {FLEET_DURATION_S} s"
            ),
        );
    }
    d
}

fn read(dir: &Path, f: &str) -> String {
    std::fs::read_to_string(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"))
}

/// Run fleet scenario `scenario` with its slaves on `ifaces` (in order) as processes, and
/// compare everything with the in-process run.
fn same_as_in_process(test: &str, scenario: &str, ifaces: &[&str]) {
    let _bus = bus_lock();
    let dir = work_dir(test);
    let key_path = make_key(&dir);
    let key = Key::load(&key_path).expect("load key");
    let mut sc = FleetScenario::load(scenario).expect("fleet scenario");
    sc.duration_s = fleet_duration();
    // A second command after the shortened end is dropped (fleet-sim runs this very file).
    let end = sc.command_at_s + sc.duration_s;
    for s in &mut sc.slaves {
        if s.leave.as_ref().is_some_and(|l| l.at_s >= end) {
            s.leave = None;
        }
    }
    sc.validate().expect("the shortened scenario");
    let sc_path = dir.join("scenario.toml");
    std::fs::write(&sc_path, toml::to_string(&sc).expect("scenario TOML")).expect("write");
    assert_eq!(
        sc.slaves.len(),
        ifaces.len(),
        "{scenario}: one bus per slave"
    );
    let law = FollowLaw::Smc;
    let setups = lane_setups(&sc, &GatewayConfig::default(), law, &key).expect("lane setups");
    let lanes = start_fleet_lanes(&dir, &setups, ifaces, "lockstep", &key_path, law, &[], &[]);
    let FleetLanes {
        mut plants,
        mut gateways,
        lane_args,
        relay,
    } = lanes;
    let mut fargs: Vec<String> = vec![
        sc_path.display().to_string(),
        "--key".into(),
        key_path.display().to_string(),
        format!("--bind=127.0.0.1:{relay}"),
        "--truth".into(),
        dir.join("master-truth.csv").display().to_string(),
    ];
    fargs.extend(lane_args);
    let mut fleet = Proc::spawn("fleet-sim", &dir, &bin("fleet-sim"), &fargs);
    fleet.expect_success(Duration::from_secs(1200));
    for p in gateways.iter_mut().chain(plants.iter_mut()) {
        p.expect_success(Duration::from_secs(30));
    }
    let logs: String = plants
        .iter()
        .chain(&gateways)
        .map(Proc::stderr)
        .chain(std::iter::once(fleet.stderr()))
        .collect();
    assert_eq!(
        logs.matches("lockstep: pinned to CPU").count(),
        2 * ifaces.len() + 1,
        "{test}: every plant, gateway and fleet-sim must pin itself:\n{logs}"
    );

    let out = run_fleet(
        &sc,
        &RunOptions {
            law,
            key: Some(key),
            ..RunOptions::default()
        },
    )
    .expect("run_fleet");
    for (i, ((id, lane), gw)) in out.ids.iter().zip(&out.lanes).zip(&gateways).enumerate() {
        for (what, file, reference) in [
            (
                "plant truth",
                format!("{id}-plant.csv"),
                truth_csv(&lane.plant),
            ),
            (
                "gateway trace",
                format!("{id}-gateway.csv"),
                trace_csv(&lane.gateway),
            ),
        ] {
            if let Some((line, p, e)) = first_difference(&read(&dir, &file), &reference) {
                panic!(
                    "{scenario}: {id}'s {what} on {} differs from run_fleet's at line {line}:\n  vcan:       {p}\n  in process: {e}",
                    ifaces[i]
                );
            }
        }
        // The link's counters: the same datagrams accepted (the others' V among them).
        let summary = format!("gateway: {}", lane.report.summary());
        assert!(
            gw.stderr().lines().any(|l| l.trim() == summary),
            "{id}: the gateway's link counters differ from run_fleet's {summary:?}:\n{}",
            gw.stderr()
        );
        assert!(
            lane.gateway.iter().any(|g| g.engaged),
            "{scenario}: {id}'s gateway never engaged"
        );
    }
    let master = master_csv(&out.lanes[0].master);
    if let Some((line, p, e)) = first_difference(&read(&dir, "master-truth.csv"), &master) {
        panic!(
            "{scenario}: the master's truth differs at line {line}:\n  vcan: {p}\n  in process: {e}"
        );
    }
    // The radio carried every slave's V to the others: at 2 Hz from each of N slaves to N-1.
    let err = fleet.stderr();
    let relayed: u64 = err
        .split_whitespace()
        .zip(err.split_whitespace().skip(1))
        .find(|(_, w)| *w == "state")
        .and_then(|(n, _)| n.parse().ok())
        .unwrap_or_else(|| panic!("no relay count in fleet-sim's summary:\n{err}"));
    let n = ifaces.len() as f64;
    let expected = 2.0 * sc.duration_s * n * (n - 1.0);
    assert!(
        relayed as f64 > 0.9 * expected,
        "{relayed} state broadcasts relayed, about {expected:.0} expected"
    );
    let (d, t, a, b) = min_pairwise(&out, sc.command_at_s).expect("closest approach");
    println!(
        "{test}: {} lanes bit-identical to run_fleet over {} steps; {relayed} V relayed; closest approach {d:.2} m ({a}-{b} at {t:.1} s); {}",
        ifaces.len(),
        out.lanes[0].plant.len(),
        err.lines()
            .find(|l| l.contains("simulated s per wall s"))
            .unwrap_or("")
            .trim()
    );
    assert!(d > sc.contact_m, "contact: {d:.2} m between {a} and {b}");
}

#[test]
fn fleet_lockstep_join_leave_on_vcan0_to_vcan2() {
    // The formation's slots joined one after the other, with the guard on the way to a slot
    // (slot_way.rs) rating the others' V: their timing shows in the traces.
    same_as_in_process(
        "fleet_lockstep_join_leave",
        "formation-join-leave",
        &["vcan0", "vcan1", "vcan2"],
    );
}

#[test]
fn fleet_lockstep_crossing_on_vcan1_to_vcan3() {
    same_as_in_process(
        "fleet_lockstep_crossing",
        "fleet-crossing",
        &["vcan1", "vcan2", "vcan3"],
    );
}
