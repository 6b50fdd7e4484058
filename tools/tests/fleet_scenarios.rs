//! The fleet's scenarios, asserted from the runner's own output (issue 13): no two vehicles
//! ever closer than the contact distance, and in formation each slave, started with the
//! pair's 2 m / 5 deg error, within 1.1 x the pair's RMS figures.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tools::fleet_monte_carlo::{arrivals, run_many_on, run_one, summarise};
use tools::fleet_runner::{FleetScenario, min_pairwise, run_fleet};
use tools::metrics::{follow_metrics, samples};
use tools::monte_carlo::CONTACT_M;
use tools::runner::{RunOptions, run_embedded};
use tools::scenario::Scenario;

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
    // the 1000-run figure (957, 807, 952, 727, 970) and seed 250, the README's example, each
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
    // way 10 m ahead, inside the 12 m corridor (now 7 m while clearing).
    for seed in [
        250, 957, 807, 952, 727, 970, 46, 80, 89, 252, 318, 517, 682, 677, 1628, 2808, 2531,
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
