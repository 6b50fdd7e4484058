//! Every vehicle is an obstacle (issue 13), through the `Slave` on the embedded bus: GOTO
//! avoids another slave of the fleet by the risk index as it avoids the master, and a
//! neighbour that goes stale within `link.stale_neighbour_range_m` stops it (slowly, engaged)
//! until it is seen again.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{Rig, RigOptions, test_key};
use gateway::config::GatewayConfig;
use gateway::link::{GateWord, LinkMessage, NodeId, Signer, VehicleMode};

/// A slave at the origin facing north, the master parked far away (its risk ~0), a fleet of
/// two slaves.
fn goto_rig(cfg: GatewayConfig) -> Rig {
    let mut rig = Rig::new(RigOptions {
        cfg,
        slave_pose: (0.0, 0.0, 0.0),
        slave_speed: 0.0,
        master: Some((-300.0, 0.0, 0.0, 0.0)),
        ..RigOptions::default()
    });
    rig.run_until(1.0);
    rig
}

fn fleet_cfg() -> GatewayConfig {
    let mut cfg = GatewayConfig::default();
    // slave0 has the right of way over us (slave1), slave2 has not (control::right_of_way).
    cfg.link.fleet_slave_ids = vec!["slave0".into(), "slave1".into(), "slave2".into()];
    cfg
}

fn goto_north(rig: &mut Rig, y: f64) {
    let t = rig.t();
    let (lat, lon) = rig.slave.plane().to_wgs84(0.0, y);
    let d = rig
        .master
        .as_mut()
        .unwrap()
        .signer
        .sign_to(
            Some(NodeId::new("slave1").unwrap()),
            &LinkMessage::GotoCommand {
                t,
                lat_deg: lat,
                lon_deg: lon,
                heading_deg: 0.0,
            },
        )
        .unwrap();
    assert!(rig.datagram(d.as_bytes()).is_some());
    assert!(
        rig.slave.gate().is_engaged(),
        "{:?}",
        rig.slave.gate_state()
    );
}

/// A slave standing at (x, y), its state sent every 0.5 s while `on(t)`: slave2, parked
/// (idle, silent), or with `Neighbour::operating` slave0, engaged on GOTO (standing still).
struct Neighbour {
    id: &'static str,
    signer: Signer,
    x: f64,
    y: f64,
    next: f64,
    mode: VehicleMode,
    gate: GateWord,
}

impl Neighbour {
    fn new(x: f64, y: f64) -> Self {
        Self {
            id: "slave2",
            signer: Signer::new("slave2", test_key(), 1).unwrap(),
            x,
            y,
            next: 0.0,
            mode: VehicleMode::Idle,
            gate: GateWord::Silent,
        }
    }

    fn operating(x: f64, y: f64) -> Self {
        Self {
            id: "slave0",
            signer: Signer::new("slave0", test_key(), 1).unwrap(),
            mode: VehicleMode::Goto,
            gate: GateWord::Engaged,
            ..Self::new(x, y)
        }
    }

    fn step(&mut self, rig: &mut Rig, on: bool) {
        let t = rig.t();
        if on && t + 1e-9 >= self.next {
            self.next = t + 0.5;
            let (lat, lon) = rig.slave.plane().to_wgs84(self.x, self.y);
            let m = LinkMessage::SlaveState {
                id: NodeId::new(self.id).unwrap(),
                t,
                lat_deg: lat,
                lon_deg: lon,
                heading_deg: 0.0,
                speed_mps: 0.0,
                mode: self.mode,
                gate: self.gate,
                way: None,
            };
            let d = self.signer.sign(&m).unwrap();
            assert_eq!(rig.datagram(d.as_bytes()), None);
        }
        rig.run_step();
    }
}

fn y_of(rig: &Rig) -> f64 {
    rig.slave.pose().unwrap().y
}

#[test]
fn goto_slows_for_another_slave_on_its_path_as_it_would_for_the_master() {
    // Without the neighbour the slave arrives at (0, 40).
    let mut free = goto_rig(fleet_cfg());
    goto_north(&mut free, 40.0);
    free.run_until(70.0);
    assert!(y_of(&free) > 39.0, "free run ended at y = {}", y_of(&free));
    // slave0 (the right of way over us) engaged, standing on the path at (0, 35): Eq. 26
    // stops us at the latest where the risk reaches 0.625, 20 m x sqrt(2 ln 1.6) = 19.4 m
    // behind it (y = 15.6 m), a little before that where its wish falls below the slowest
    // gear's creep speed; we stay there.
    let mut rig = goto_rig(fleet_cfg());
    goto_north(&mut rig, 40.0);
    let mut n = Neighbour::operating(0.0, 35.0);
    let mut max_risk: f64 = 0.0;
    while rig.t() < 70.0 {
        n.step(&mut rig, true);
        max_risk = max_risk.max(rig.slave.trace().risk);
    }
    let y = y_of(&rig);
    assert!(
        (12.0..=15.7).contains(&y),
        "stopped at y = {y}, expected a little short of 35 - 19.4 = 15.6 m"
    );
    assert!(
        rig.slave.gate().is_engaged(),
        "{:?}",
        rig.slave.gate_state()
    );
    assert!(max_risk > 0.5 && max_risk < 0.63, "max risk {max_risk}");
    assert!(rig.slave.feedback().wheel_speed_mps.unwrap().abs() < 0.05);
}

#[test]
fn a_parked_slave_on_the_path_stops_us_only_at_our_corridor() {
    // slave2, parked (idle, silent) on the path at (0, 35), claims nothing by Eq. 26 (rule 5
    // of control::right_of_way) but stands in our corridor from 35 - 12 = 23 m on: we stop
    // there (within our stopping distance from 1 m/s, ~1 m, after entering it), short of it
    // and far from contact (4.1 m), and stay, engaged.
    let mut rig = goto_rig(fleet_cfg());
    goto_north(&mut rig, 40.0);
    let mut n = Neighbour::new(0.0, 35.0);
    while rig.t() < 70.0 {
        n.step(&mut rig, true);
    }
    let y = y_of(&rig);
    assert!(
        (20.0..=24.5).contains(&y),
        "stopped at y = {y}, expected about 23 m"
    );
    assert!(
        rig.slave.gate().is_engaged(),
        "{:?}",
        rig.slave.gate_state()
    );
    assert_eq!(rig.slave.trace().risk, 1.0);
    assert!(rig.slave.feedback().wheel_speed_mps.unwrap().abs() < 0.05);
}

#[test]
fn a_neighbour_lost_within_range_stops_goto_until_it_is_seen_again() {
    // Narrow risk shape: slave2, 8 m beside the path, is no risk while it is seen.
    let mut cfg = fleet_cfg();
    cfg.goto.risk.sigma_x_m = 2.0;
    cfg.goto.risk.sigma_y_m = 4.0;
    let mut rig = goto_rig(cfg.clone());
    goto_north(&mut rig, 60.0);
    let mut n = Neighbour::new(8.0, 20.0);
    // Seen until 5 s, lost (stale 1.5 s later), seen again from 20 s.
    let seen = |t: f64| !(5.0..20.0).contains(&t);
    while rig.t() < 14.0 {
        let on = seen(rig.t());
        n.step(&mut rig, on);
    }
    let y_stopped = y_of(&rig);
    let v = rig.slave.feedback().wheel_speed_mps.unwrap();
    assert!(
        v.abs() < 0.05,
        "still at {v} m/s with slave2 lost 17 m away"
    );
    assert!(
        rig.slave.gate().is_engaged(),
        "{:?}",
        rig.slave.gate_state()
    );
    assert_eq!(rig.slave.trace().risk, 1.0);
    while rig.t() < 19.5 {
        let on = seen(rig.t());
        n.step(&mut rig, on);
    }
    assert!(
        (y_of(&rig) - y_stopped).abs() < 0.05,
        "moved while slave2 was lost"
    );
    while rig.t() < 35.0 {
        let on = seen(rig.t());
        n.step(&mut rig, on);
    }
    assert!(
        y_of(&rig) > y_stopped + 5.0,
        "did not go on once slave2 was seen again: y {} vs {y_stopped}",
        y_of(&rig)
    );
    // The same loss outside the range (5 m) changes nothing.
    cfg.link.stale_neighbour_range_m = 5.0;
    let mut far = goto_rig(cfg);
    goto_north(&mut far, 60.0);
    let mut n = Neighbour::new(8.0, 20.0);
    while far.t() < 14.0 {
        let on = seen(far.t());
        n.step(&mut far, on);
    }
    assert!(far.slave.feedback().wheel_speed_mps.unwrap() > 0.5);
}
