//! The fleet's scenarios, asserted from the runner's own output (issue 13): no two vehicles
//! ever closer than the contact distance, in formation each slave, started with the pair's
//! 2 m / 5 deg error, within 1.1 x the pair's RMS figures, and slaves joining and leaving a
//! formation each where its commands send it.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tools::fleet_monte_carlo::{ARRIVED_WITHIN_M, arrivals, run_many_on, run_one, summarise};
use tools::fleet_runner::{FleetOutput, FleetScenario, min_pairwise, run_fleet};
use tools::metrics::{follow_metrics, samples, slot_distance_m};
use tools::monte_carlo::CONTACT_M;
use tools::runner::{RunOptions, run_embedded};
use tools::scenario::{Command, Scenario};

#[test]
fn formation_of_three_keeps_the_pairs_figures_and_its_distance() {
    let pair_sc = Scenario::load("follow").unwrap();
    let pair = run_embedded(&pair_sc, &RunOptions::default()).unwrap();
    let pair_m = follow_metrics(&samples(&pair_sc, &pair));
    let sc = FleetScenario::load("formation").unwrap();
    let out = run_fleet(&sc, &RunOptions::default()).unwrap();
    assert_eq!(out.lanes.len(), 3);
    for (s, lane) in sc.slaves.iter().zip(&out.lanes) {
        let m = follow_metrics(&samples(&sc.lane(s), lane));
        println!(
            "{}: RMS lateral {:.3} m (pair {:.3}), spacing {:.3} m (pair {:.3})",
            s.id, m.rms_lateral_m, pair_m.rms_lateral_m, m.rms_spacing_m, pair_m.rms_spacing_m
        );
        assert!(
            lane.gateway.last().is_some_and(|g| g.engaged),
            "{} not engaged at the end: {:?}",
            s.id,
            lane.transitions
        );
        assert!(
            m.rms_lateral_m <= 1.1 * pair_m.rms_lateral_m,
            "{}: {m:?}",
            s.id
        );
        assert!(
            m.rms_spacing_m <= 1.1 * pair_m.rms_spacing_m,
            "{}: {m:?}",
            s.id
        );
        assert!(
            lane.report.neighbour_states > 700,
            "{}: {:?}",
            s.id,
            lane.report
        );
        assert_eq!(lane.report.role_refused, 0);
    }
    let (d, t, a, b) = min_pairwise(&out, 0.0).unwrap();
    println!("closest approach {d:.2} m at {t:.2} s ({a} - {b})");
    assert!(d > sc.contact_m, "{a} and {b} at {d} m at {t} s");
    // The footprints (3.6 m x 1.9 m) can touch below 4.1 m; the closest slots are 5 m off the
    // master (5.00 m measured), so a slave that drifts 0.9 m towards it fails here.
    assert!(
        d > CONTACT_M,
        "footprints may touch: {a} and {b} at {d} m at {t} s"
    );
}

#[test]
fn three_slaves_crossing_each_other_and_the_master_all_arrive_without_touching() {
    // The right of way (gateway::control::right_of_way): the master first, then slave1,
    // slave2, slave3; each yields to those before it, and no one stops for good.
    let sc = FleetScenario::load("fleet-crossing").unwrap();
    let out = run_fleet(&sc, &RunOptions::default()).unwrap();
    let (d, t, a, b) = min_pairwise(&out, 0.0).unwrap();
    println!("closest approach {d:.2} m at {t:.2} s ({a} - {b})");
    assert!(d > sc.contact_m, "{a} and {b} at {d} m at {t} s");
    assert!(
        d > CONTACT_M,
        "footprints may touch: {a} and {b} at {d} m at {t} s"
    );
    for (id, lane) in out.ids.iter().zip(&out.lanes) {
        let last = lane.plant.last().unwrap().state;
        let arrived = lane
            .transitions
            .iter()
            .find(|(_, t)| t == "disengaged: GOTO target reached");
        println!(
            "{id}: end ({:.1}, {:.1}); arrived {:?}",
            last.x,
            last.y,
            arrived.map(|(t, _)| t - sc.command_at_s)
        );
        if std::env::var_os("FLEET_DEBUG").is_some() {
            for k in (0..lane.plant.len()).step_by(500) {
                let p = &lane.plant[k];
                let g = &lane.gateway[k.min(lane.gateway.len() - 1)];
                println!(
                    "  {id} t {:.0} ({:.1}, {:.1}) v {:.2} cmd {:.2} risk {:.2}",
                    p.t, p.state.x, p.state.y, p.state.speed_mps, g.trace.speed_mps, g.trace.risk
                );
            }
        }
    }
    for (id, lane) in out.ids.iter().zip(&out.lanes) {
        // Each was engaged on its GOTO (not refused as unaddressed), and released on arrival only.
        assert!(lane.gateway.iter().any(|g| g.engaged), "{id}");
        assert_eq!(lane.transitions.len(), 2, "{id}: {:?}", lane.transitions);
    }
    let (engaged, arrived) = arrivals(&sc, &out);
    assert_eq!((engaged, arrived), (3, 3), "every slave at its target");
}

#[test]
fn fleet_monte_carlo_seeds_1_to_6_never_touch() {
    // Six full-length runs (seeds 1..=6: 3-5 vehicles) as a regression guard; the seeds that
    // touched before the master's line rules are guarded by the test below.
    let runs = run_many_on(0, 1, 6, None, |_| {}).unwrap();
    let s = summarise(&runs);
    println!("{s}");
    assert_eq!(s.contacts, 0, "{runs:?}");
    assert!(s.min_closest_m > CONTACT_M, "{s:?}");
    assert_eq!(s.engaged, s.slaves, "{s:?}");
    assert!(
        s.by_vehicles.iter().filter(|&&n| n > 0).count() >= 2,
        "{s:?}"
    );
}

#[test]
fn fleet_monte_carlo_seeds_that_touched_the_master_keep_clear_of_it() {
    // Full-length runs of the seeds in which the master (which does not avoid) drove into a
    // slave before the rules of `gateway::control::right_of_way` 1 and 6: the five closest of
    // the 1000-run figure (957, 807, 952, 727, 970) and seed 250, docs/fleet.md's example, each
    // a slave stopped on the master's line by Eq. 26 while another slave was rated the most
    // dangerous; 46, 80, 89 and 252 touched with the master's yield guard applied always but
    // before a slave on its line cleared it (46: stopped 0.15 m inside the clearance, then
    // crept onto the line; 80 and 252: held on the line by a slave crossing its path); 318,
    // 517, 682 and 677 touched or came within 0.1 m of it with rule 6 but the master due only
    // within the 40 s horizon (318: reached the line fast as the master became due; 682: a
    // shallow crossing against the master's heading, entered 78 s ahead of it); 1628 (of the
    // held-out seeds 1001-2000) with all that: released once the master had passed the
    // crossing, though on that shallow crossing it was not yet abeam of the slave; 2808 and
    // 2531 (of seeds 2001-3000) with that too: held in the band by a slave coming the other
    // way 10 m ahead, inside the 12 m corridor (now 7 m while clearing). Issue 24: 1568 with
    // yield by intent near the master's line (2.05 m: the rules before intent apply near it
    // now) and 168 with a side step guarded at 4.6 m (4.08 m: 6 m now).
    for seed in [
        250, 957, 807, 952, 727, 970, 46, 80, 89, 252, 318, 517, 682, 677, 1628, 2808, 2531, 1568,
        168,
    ] {
        let r = run_one(seed, None).unwrap();
        println!(
            "seed {seed}: {} vehicles, closest {:.2} m ({} - {}) at {:.1} s, {} of {} arrived",
            r.vehicles,
            r.closest_m,
            r.closest_pair.0,
            r.closest_pair.1,
            r.closest_at_s,
            r.arrived,
            r.engaged
        );
        assert!(!r.contact, "seed {seed}: {r:?}");
        assert!(r.closest_m > CONTACT_M, "seed {seed}: {r:?}");
        assert_eq!(r.engaged, r.vehicles - 1, "seed {seed}: {r:?}");
    }
}

/// In its slot at the end of a run: 0.005 m measured for each slave of
/// `formation-join-leave`; the bound is ten times that, a tenth of the 0.5 m the scenario
/// runner calls "in its slot" (a slave 0.05 m off is already 0.045 m worse than any measured).
const IN_SLOT_M: f64 = 0.05;
/// In its slot at 79 s, before slave1 leaves: the latest joiner is still closing in (0.093 m).
const IN_SLOT_BY_79_S_M: f64 = 0.15;

/// How far slave `i` is from its FOLLOW slot `command` at step `k`.
fn off_slot(out: &FleetOutput, i: usize, k: usize, command: Command) -> f64 {
    let Command::Follow {
        distance_m,
        angle_deg,
    } = command
    else {
        panic!("{command:?} is no slot")
    };
    let lane = &out.lanes[i];
    let s = lane.plant[k].state;
    slot_distance_m(&lane.master[k], s.x, s.y, distance_m, angle_deg)
}

/// The step at time `t`.
fn step_at(sc: &FleetScenario, t: f64) -> usize {
    (t / sc.dt_s).round() as usize
}

#[test]
fn slaves_join_leave_and_change_slot_without_coming_within_the_contact_distance() {
    // tools/scenarios/formation-join-leave.toml: slave1 joins at 1 s, slave2 at 15 s, slave3
    // at 25 s; slave1 leaves by a GOTO at 80 s, slave2 takes its slot at 140 s.
    let sc = FleetScenario::load("formation-join-leave").unwrap();
    let out = run_fleet(&sc, &RunOptions::default()).unwrap();
    let (d, t, a, b) = min_pairwise(&out, 0.0).unwrap();
    println!("closest approach {d:.2} m at {t:.2} s ({a} - {b})");
    for (id, lane) in out.ids.iter().zip(&out.lanes) {
        println!("{id}: {:?}", lane.transitions);
    }
    // Each engaged once its own command arrived (0.1 s link delay), not before.
    for (s, lane) in sc.slaves.iter().zip(&out.lanes) {
        let at = s.command_at_s.unwrap_or(sc.command_at_s);
        let first = lane.transitions.first().unwrap();
        assert_eq!(first.1, "engaged", "{}: {:?}", s.id, lane.transitions);
        assert!(
            (first.0 - (at + sc.link_delay_s)).abs() < 1e-6,
            "{}: {first:?}",
            s.id
        );
    }
    // All three in their slots before slave1 leaves at 80 s.
    let k = step_at(&sc, 79.0);
    for (i, s) in sc.slaves.iter().enumerate() {
        let e = off_slot(&out, i, k, s.command);
        println!("{} at 79 s: {e:.3} m off its slot", s.id);
        // 0.014 / 0.029 / 0.093 m measured (slave3 joined last, at 25 s, from 25 m behind).
        assert!(
            e <= IN_SLOT_BY_79_S_M,
            "{}: {e} m off its slot at 79 s",
            s.id
        );
    }
    // slave1 released on arrival at its spot, after leaving at 80 s.
    let s1 = &out.lanes[0];
    assert_eq!(s1.transitions.len(), 2, "{:?}", s1.transitions);
    let (arrived_t, text) = &s1.transitions[1];
    assert_eq!(text, "disengaged: GOTO target reached");
    assert!(*arrived_t > 80.0, "{arrived_t}");
    let end = s1.plant.last().unwrap().state;
    let Command::Goto { x, y, .. } = sc.slaves[0].final_command() else {
        panic!("slave1 leaves by GOTO")
    };
    let parked = (end.x - x).hypot(end.y - y);
    println!("slave1 arrived at {arrived_t:.2} s, {parked:.2} m from its spot");
    assert!(parked < ARRIVED_WITHIN_M, "{parked}");
    assert_eq!(arrivals(&sc, &out), (3, 1));
    // slave2 and slave3 engaged to the end (FOLLOW never ends by itself), each in the slot
    // of its last command: slave2 in the right slot slave1 left.
    let last = out.lanes[0].plant.len() - 1;
    for i in [1, 2] {
        let lane = &out.lanes[i];
        assert_eq!(lane.transitions.len(), 1, "{:?}", lane.transitions);
        assert!(lane.gateway.last().unwrap().engaged);
        let e = off_slot(&out, i, last, sc.slaves[i].final_command());
        println!("{} at the end: {e:.3} m off its slot", sc.slaves[i].id);
        assert!(e <= IN_SLOT_M, "{}: {e} m off its slot", sc.slaves[i].id);
    }
    // No two vehicles closer than the footprints' contact distance, master included.
    assert!(d > sc.contact_m, "{a} and {b} at {d} m at {t} s");
    assert!(
        d > CONTACT_M,
        "footprints may touch: {a} and {b} at {d} m at {t} s"
    );
}

#[test]
fn without_its_second_command_a_slave_stays_in_formation() {
    // The second command is what makes them leave: without it slave1 never disengages and
    // slave2 stays behind the master, in the slots of their first commands.
    let mut sc = FleetScenario::load("formation-join-leave").unwrap();
    for s in &mut sc.slaves {
        s.leave = None;
    }
    let out = run_fleet(&sc, &RunOptions::default()).unwrap();
    let last = out.lanes[0].plant.len() - 1;
    for (i, (s, lane)) in sc.slaves.iter().zip(&out.lanes).enumerate() {
        assert_eq!(
            lane.transitions.len(),
            1,
            "{}: {:?}",
            s.id,
            lane.transitions
        );
        assert!(lane.gateway.last().unwrap().engaged, "{}", s.id);
        let e = off_slot(&out, i, last, s.command);
        println!(
            "{} at the end (no second command): {e:.3} m off its slot",
            s.id
        );
        assert!(e <= IN_SLOT_M, "{}: {e} m off its slot", s.id);
    }
    let (d, t, a, b) = min_pairwise(&out, 0.0).unwrap();
    assert!(d > CONTACT_M, "{a} and {b} at {d} m at {t} s");
}
