//! Hand-made adversarial fleets (issue 24): each asserts, from the plants' ground truth and by
//! code of its own, that every slave arrives (stands within 1 m of its target at the end) and
//! that no two vehicles' centres ever come within the 4.1 m contact distance; the time each
//! took is printed beside its time alone (straight distance / cruise speed).
//! `cargo test --release -p tools --test fleet_adversarial -- --nocapture`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tools::fleet_runner::{FleetOutput, FleetScenario, FleetSlave, run_fleet};
use tools::runner::RunOptions;
use tools::scenario::{Avoid, Command, GotoSpec, MasterSpec, SlaveSpec, SpeedSchedule};

/// Two footprints touch below this centre distance, m (as `monte_carlo::CONTACT_M`, written
/// out here so that this file computes its verdicts alone).
const CONTACT_M: f64 = 4.1;
/// Arrived: within this of the target at the end, m.
const ARRIVED_WITHIN_M: f64 = 1.0;
const CRUISE_MPS: f64 = 1.0;
/// A slave holding for another waits 1 m short of where its way comes within 6 m of the
/// other's (`control::intent::CONFLICT_CLEARANCE_M`): on crossings the two pass at least that
/// far apart (6.89 m measured on the cycle of four; 5.39 m when the hold is taken out and the
/// corridors alone keep them apart, so this bound shows the hold).
const HOLD_CLEARANCE_M: f64 = 6.0;

/// A slave from `from` to `to`, heading along the line.
fn slave(id: &str, from: (f64, f64), to: (f64, f64)) -> FleetSlave {
    let heading_deg = (to.0 - from.0).atan2(to.1 - from.1).to_degrees();
    FleetSlave {
        id: id.into(),
        start: SlaveSpec {
            x: from.0,
            y: from.1,
            heading_deg,
            speed_mps: 0.0,
        },
        command: Command::Goto {
            x: to.0,
            y: to.1,
            heading_deg,
        },
        command_at_s: None,
        leave: None,
        cruise_mps: Some(CRUISE_MPS),
    }
}

/// The fleet with the master far off (250 m south, driving away south): the slaves meet
/// each other only.
fn fleet(name: &str, slaves: Vec<FleetSlave>, duration_s: f64) -> FleetScenario {
    FleetScenario {
        name: name.into(),
        figure: "fleet".into(),
        duration_s,
        dt_s: 0.01,
        status_period_s: 0.5,
        link_delay_s: 0.1,
        command_at_s: 1.0,
        contact_m: CONTACT_M,
        master: MasterSpec {
            x: 0.0,
            y: -250.0,
            heading_deg: 180.0,
            speed: SpeedSchedule::Constant { mps: 0.5 },
        },
        slaves,
        goto: GotoSpec {
            avoidance: Avoid::SlowDown,
            cruise_mps: CRUISE_MPS,
            sigma_x_m: 10.0,
            sigma_y_m: 20.0,
        },
    }
}

/// Closest centre distance of any two vehicles (the master included) over the run, m.
fn closest(out: &FleetOutput) -> (f64, f64, String) {
    let steps = out.lanes.iter().map(|l| l.plant.len()).min().unwrap();
    let mut best = (f64::INFINITY, 0.0, String::new());
    for k in 0..steps {
        let mut at: Vec<(String, f64, f64)> = out
            .ids
            .iter()
            .zip(&out.lanes)
            .map(|(id, l)| (id.clone(), l.plant[k].state.x, l.plant[k].state.y))
            .collect();
        let m = &out.lanes[0].master[k];
        at.push(("master".into(), m.x, m.y));
        for i in 0..at.len() {
            for j in i + 1..at.len() {
                let d = (at[i].1 - at[j].1).hypot(at[i].2 - at[j].2);
                if d < best.0 {
                    best = (
                        d,
                        out.lanes[0].plant[k].t,
                        format!("{} - {}", at[i].0, at[j].0),
                    );
                }
            }
        }
    }
    best
}

/// Run `sc`; assert no two vehicles within `min_m` (at least the contact distance) and every
/// slave arrived; print each slave's time.
fn every_slave_arrives_without_contact(sc: &FleetScenario, min_m: f64) {
    let out = run_fleet(sc, &RunOptions::default()).unwrap();
    if std::env::var_os("FLEET_DEBUG").is_some() {
        dump(&out);
    }
    let (d, t, pair) = closest(&out);
    println!("{}: closest {d:.2} m at {t:.1} s ({pair})", sc.name);
    let mut late = Vec::new();
    for (s, lane) in sc.slaves.iter().zip(&out.lanes) {
        let Command::Goto { x, y, .. } = s.command else {
            unreachable!()
        };
        let away = |k: usize| {
            let p = &lane.plant[k].state;
            (p.x - x).hypot(p.y - y)
        };
        let n = lane.plant.len();
        // Arrived at the first step from which it stays within the bound to the end.
        let since = (0..n)
            .rev()
            .take_while(|&k| away(k) < ARRIVED_WITHIN_M)
            .last();
        let alone = (x - s.start.x).hypot(y - s.start.y) / CRUISE_MPS;
        match since {
            Some(k) => println!(
                "  {}: arrived {:.1} s after the command ({:.2} x its {alone:.1} s alone)",
                s.id,
                lane.plant[k].t - sc.command_at_s,
                (lane.plant[k].t - sc.command_at_s) / alone
            ),
            None => {
                println!(
                    "  {}: NOT arrived, {:.1} m from its target",
                    s.id,
                    away(n - 1)
                );
                late.push(s.id.clone());
            }
        }
    }
    assert!(
        d >= min_m.max(CONTACT_M),
        "{}: {pair} at {d:.2} m at {t:.1} s (bound {min_m} m)",
        sc.name
    );
    assert!(late.is_empty(), "{}: not arrived: {late:?}", sc.name);
}

#[test]
fn two_slaves_head_on_on_one_line() {
    // Each drives to the other's start: they meet head-on half way; the one without the
    // right of way (slave2) takes the side step (control::intent::side_step).
    every_slave_arrives_without_contact(
        &fleet(
            "head-on",
            vec![
                slave("slave1", (-30.0, 0.0), (30.0, 0.0)),
                slave("slave2", (30.0, 0.0), (-30.0, 0.0)),
            ],
            200.0,
        ),
        CONTACT_M,
    );
}

#[test]
fn four_slaves_on_a_cycle_of_crossings_timed_to_meet_at_once() {
    // Four lines round a 20 m square, each slave crossing the next one's line: slave1 east
    // along y = -10, slave2 north along x = 10, slave3 west along y = 10, slave4 south along
    // x = -10; by symmetry each reaches each crossing as the other does.
    every_slave_arrives_without_contact(
        &fleet(
            "cycle-of-four",
            vec![
                slave("slave1", (-40.0, -10.0), (40.0, -10.0)),
                slave("slave2", (10.0, -40.0), (10.0, 40.0)),
                slave("slave3", (40.0, 10.0), (-40.0, 10.0)),
                slave("slave4", (-10.0, 40.0), (-10.0, -40.0)),
            ],
            300.0,
        ),
        HOLD_CLEARANCE_M,
    );
}

/// Not yet passing (issue 24 stays open): the seven without the right of way hold on a ring
/// 9-10 m round the crossing, slave1 crosses and meets slave5, which holds head-on on its
/// way out; slave5's side step crosses slave4's way, slave4 holds for slave1: every one
/// waits for good, no contact (closest 6.7 m). A reservation of the crossing in the id order
/// (Open-RMF's way) is the fix this needs. Run it with `-- --ignored`.
#[test]
#[ignore = "issue 24: eight slaves through one crossing gridlock on the hold ring (docs/fleet.md)"]
fn eight_slaves_through_one_crossing() {
    // Eight on a 40 m circle, 45 deg apart, each to the opposite point: all through the
    // centre.
    let slaves = (0..8)
        .map(|i| {
            let a = (i as f64 * 45.0 + 10.0).to_radians();
            let (s, c) = a.sin_cos();
            slave(
                &format!("slave{}", i + 1),
                (40.0 * s, 40.0 * c),
                (-40.0 * s, -40.0 * c),
            )
        })
        .collect();
    every_slave_arrives_without_contact(&fleet("eight-through-one", slaves, 400.0), CONTACT_M);
}

/// Debug: `FLEET_DEBUG=1` prints the truth every 2 s.
#[allow(dead_code)]
fn dump(out: &FleetOutput) {
    for (id, lane) in out.ids.iter().zip(&out.lanes) {
        for k in (0..lane.plant.len()).step_by(200) {
            let p = &lane.plant[k];
            let g = &lane.gateway[k.min(lane.gateway.len() - 1)];
            println!(
                "  {id} t {:.0} ({:.1}, {:.1}) h {:.0} v {:.2} cmd {:.2} risk {:.2}",
                p.t,
                p.state.x,
                p.state.y,
                p.state.heading.to_degrees(),
                p.state.speed_mps,
                g.trace.speed_mps,
                g.trace.risk
            );
        }
    }
}
