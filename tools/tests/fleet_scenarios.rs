//! The fleet's scenarios, asserted from the runner's own output (issue 13): no two vehicles
//! ever closer than the contact distance, and in formation each slave, started with the
//! pair's 2 m / 5 deg error, within 1.1 x the pair's RMS figures.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use tools::fleet_monte_carlo::{arrivals, run_many_on, summarise};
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
    // Six full-length runs (seeds 1..=6: 3-5 vehicles) as a regression guard. Not a proof: the
    // 300-run figure in the README has 30 runs in which the master (which does not avoid)
    // drives into a slave held on its line by another slave; seed 11 is the first of them.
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
