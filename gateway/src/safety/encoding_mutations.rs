//! Issue 25's mutations of the encoding path, each caught by the transmit check: the slave
//! runs FOLLOW with the simulated tractor (plant-vcan) on an in-process bus while its command
//! emitter is broken in one way; the refused frame never reaches the bus, the gateway goes to
//! its safe state and the reason names the check.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use crate::command::profile::EncodeFault;
use crate::config::GatewayConfig;
use crate::link::{Key, LinkMessage, Signer, Verifier};
use crate::safety::TxViolation;
use crate::safety::gate::{GateState, Reason};
use crate::slave::Slave;
use dbc::Frame;
use dbc::bus::Bus;
use dbc::embedded_bus::{EmbeddedBus, EmbeddedEndpoint};
use dbc::j1939::pgn_of;
use dbc::messages::{Agsc, Tc1, Tsc1};
use dbc::profile::TractorProfile;
use dbc::tsc1_checksum;
use plant_vcan::{PlantConfig, PlantEcus};

const DT: f64 = 0.01;

struct Rig {
    _bus: EmbeddedBus,
    plant: PlantEcus,
    slave: Slave,
    master: Signer,
    plant_ep: EmbeddedEndpoint,
    slave_ep: EmbeddedEndpoint,
    step: u64,
    /// Every frame the slave put on the bus, with its time.
    on_bus: Vec<(f64, Frame)>,
}

impl Rig {
    /// The slave at (x, y, heading), the master from the origin north at 1 m/s.
    fn new(pose: (f64, f64, f64)) -> Self {
        let key = Key::from_bytes([0x37; 32]).unwrap();
        let cfg = GatewayConfig::default();
        let profile = TractorProfile::default_profile().unwrap();
        let slave = Slave::new(
            cfg.clone(),
            profile.clone(),
            Verifier::new(key.clone()),
            Some(Signer::new("slave1", key.clone(), 1).unwrap()),
            0.0,
        )
        .unwrap();
        let pc = PlantConfig {
            origin_lat_deg: cfg.origin.lat_deg,
            origin_lon_deg: cfg.origin.lon_deg,
            hold_until_commanded: true,
            ..PlantConfig::default()
        };
        let mut plant = PlantEcus::new(profile.clone(), pc).unwrap();
        plant.set_pose(pose.0, pose.1, pose.2).unwrap();
        let s = profile.drivetrain.nearest(0.5);
        plant.set_drive(s.rpm, s.gear).unwrap();
        let bus = EmbeddedBus::new();
        let plant_ep = bus.endpoint();
        let mut slave_ep = bus.endpoint();
        slave_ep.set_receive_own(true);
        Self {
            _bus: bus,
            plant,
            slave,
            master: Signer::new("master1", key, 1).unwrap(),
            plant_ep,
            slave_ep,
            step: 0,
            on_bus: Vec::new(),
        }
    }

    fn t(&self) -> f64 {
        self.step as f64 * DT
    }

    fn take_from_slave(&mut self, frames: Vec<Frame>, t: f64) {
        for f in frames {
            self.slave_ep.transmit(&f).unwrap();
            self.on_bus.push((t, f));
        }
    }

    fn deliver(&mut self, t: f64) {
        for _ in 0..16 {
            let mut moved = false;
            while let Some(f) = self.plant_ep.receive().unwrap() {
                moved = true;
                for out in self.plant.on_frame(&f, t) {
                    self.plant_ep.transmit(&out).unwrap();
                }
            }
            while let Some(f) = self.slave_ep.receive().unwrap() {
                moved = true;
                let mut out = Vec::new();
                self.slave.on_frame(&f, t, &mut out);
                self.take_from_slave(out, t);
            }
            if !moved {
                break;
            }
        }
    }

    fn command(&mut self, m: &LinkMessage) {
        let d = self.master.sign(m).unwrap();
        let t = self.t();
        let _ = self.slave.on_datagram(d.as_bytes(), t);
    }

    fn run_until(&mut self, t_end: f64) {
        while self.t() < t_end - 1e-9 {
            let t = self.t();
            if self.step == 0 {
                let out = self.slave.start(t);
                self.take_from_slave(out, t);
                for f in self.plant.start(t) {
                    self.plant_ep.transmit(&f).unwrap();
                }
            }
            for f in self.plant.step(t, DT).unwrap() {
                self.plant_ep.transmit(&f).unwrap();
            }
            if self.step.is_multiple_of(10) {
                let (lat, lon) = self.slave.plane().to_wgs84(0.0, t);
                self.command(&LinkMessage::MasterState {
                    t,
                    lat_deg: lat,
                    lon_deg: lon,
                    heading_deg: 0.0,
                    speed_mps: 1.0,
                });
            }
            self.deliver(t);
            let mut out = Vec::new();
            self.slave.tick(t, &mut out);
            self.take_from_slave(out, t);
            self.deliver(t);
            self.step += 1;
        }
    }

    /// Claims and feedback for 1 s, then FOLLOW (d = 2 m, gamma = 45 deg): engaged.
    fn follow(&mut self) {
        self.run_until(1.0);
        let t = self.t();
        self.command(&LinkMessage::FollowCommand {
            t,
            distance_m: 2.0,
            offset_angle_deg: 45.0,
        });
        assert!(
            self.slave.gate().is_engaged(),
            "{:?}",
            self.slave.gate_state()
        );
    }

    /// The violation that disengaged the gate, and when.
    fn tripped(&self) -> (f64, TxViolation) {
        let GateState::Disengaged(Reason::TxCheck(v)) = self.slave.gate_state().clone() else {
            panic!("not a transmit-check trip: {:?}", self.slave.gate_state());
        };
        let (t, text) = self.slave.gate().transitions().last().unwrap();
        assert!(
            text.starts_with(&format!("disengaged: transmit check {}: ", v.check())),
            "{text}"
        );
        assert!(self.slave.counts().tx_refused >= 1);
        let i = crate::counters::REASON_NAMES
            .iter()
            .position(|n| *n == "tx_check")
            .unwrap();
        assert_eq!(
            self.slave.link_report().disengaged[i],
            1,
            "tx_check counted"
        );
        (*t, v)
    }

    fn frames(&self, pgn: u32) -> impl Iterator<Item = &(f64, Frame)> {
        self.on_bus
            .iter()
            .filter(move |(_, f)| pgn_of(f.id()) == pgn)
    }

    /// The release frames went out at the trip itself (the safe state within the period).
    fn released_at(&self, t_trip: f64) {
        let at = |pgn| {
            self.frames(pgn)
                .filter(|(t, _)| (*t - t_trip).abs() < 1e-9)
                .map(|(_, f)| *f)
                .collect::<Vec<_>>()
        };
        assert!(at(Tsc1::PGN).iter().any(|f| {
            Tsc1::from_frame(f).unwrap().override_ctrl_mode
                == Tsc1::OVERRIDE_CTRL_MODE_OVERRIDE_DISABLED
        }));
        assert!(at(Agsc::PGN).iter().any(|f| {
            Agsc::from_frame(f).unwrap().curvature_cmd_status
                == Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER
        }));
    }
}

fn curvature(f: &Frame) -> Option<f64> {
    let m = Agsc::from_frame(f).unwrap();
    (m.curvature_cmd_status == Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER)
        .then(|| m.commanded_curvature.value().unwrap() / 1000.0)
}

#[test]
fn curvature_scaled_x2_in_the_command_profile_is_caught() {
    // Heading 60 deg right of the master's line: the controller steers left at the gate's
    // full curvature rate, which the broken profile doubles.
    let mut rig = Rig::new((1.914, -1.414, 60f64.to_radians()));
    rig.slave
        .inject_encode_fault(EncodeFault::ScaleCurvature(2.0));
    rig.follow();
    rig.run_until(4.0);
    let (t_trip, v) = rig.tripped();
    let TxViolation::CurvatureRate { from, to, dt_s, .. } = v else {
        panic!("{v:?}");
    };
    // What reached the bus, judged here from the bytes (0.5 1/m/s, one LSB): within the rate.
    let sent: Vec<(f64, f64)> = rig
        .frames(Agsc::PGN)
        .filter_map(|(t, f)| curvature(f).map(|k| (*t, k)))
        .collect();
    assert!(!sent.is_empty());
    for w in sent.windows(2) {
        let ((t0, k0), (t1, k1)) = (w[0], w[1]);
        assert!(
            (k1 - k0).abs() <= 0.5 * (t1 - t0) + 0.000_25 + 1e-9,
            "{w:?}"
        );
    }
    // The refused value is twice a rate-limited step: never on the bus.
    assert!((to - from).abs() > 0.5 * dt_s + 0.000_25);
    assert!(sent.iter().all(|(_, k)| (k - to).abs() > 1e-9));
    assert!(sent.iter().all(|(t, _)| *t < t_trip));
    rig.released_at(t_trip);
}

#[test]
fn tsc1_checksum_off_by_one_is_caught() {
    let mut rig = Rig::new((1.914, -1.414, 0.0));
    rig.slave
        .inject_encode_fault(EncodeFault::Tsc1ChecksumOffset(1));
    rig.follow();
    rig.run_until(2.0);
    let (t_trip, v) = rig.tripped();
    let TxViolation::Tsc1Checksum { got, want } = v else {
        panic!("{v:?}");
    };
    assert_eq!(got, (want + 1) & 0x0F);
    // Every TSC1 on the bus checks out; none in speed control.
    for (_, f) in rig.frames(Tsc1::PGN) {
        assert!(tsc1_checksum::verify(f.id(), f.data()).is_ok());
        assert_ne!(
            Tsc1::from_frame(f).unwrap().override_ctrl_mode,
            Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL
        );
    }
    rig.released_at(t_trip);
}

#[test]
fn a_gear_two_steps_up_is_caught() {
    let mut rig = Rig::new((1.914, -1.414, 0.0));
    rig.slave.inject_encode_fault(EncodeFault::GearOffset {
        from_s: 2.0,
        steps: 2,
    });
    rig.follow();
    rig.run_until(3.0);
    let (t_trip, v) = rig.tripped();
    let TxViolation::GearStep { from, to } = v else {
        panic!("{v:?}");
    };
    // Two steps above what the gate asked; the gate may itself be moving one step then.
    assert!(to - from >= 2, "{v:?}");
    assert!((2.0..2.0 + 0.05 + 1e-9).contains(&t_trip), "{t_trip}");
    // The gears on the bus move one step at a time; the refused one never appears after 2 s.
    let gears: Vec<(f64, i32)> = rig
        .frames(Tc1::PGN)
        .map(|(t, f)| {
            let g = Tc1::from_frame(f).unwrap().req_gear;
            (*t, g.value().unwrap().round() as i32)
        })
        .collect();
    for w in gears.windows(2) {
        assert!((w[1].1 - w[0].1).abs() <= 1 || w[1].1 == 0, "{w:?}");
    }
    assert!(gears.iter().all(|(t, g)| *t < 2.0 || *g != to));
    rig.released_at(t_trip);
}

#[test]
fn an_identifier_off_the_whitelist_is_caught() {
    let mut rig = Rig::new((1.914, -1.414, 0.0));
    rig.slave
        .inject_encode_fault(EncodeFault::AgscDestination(0x14));
    rig.follow();
    rig.run_until(2.0);
    let (_, v) = rig.tripped();
    let TxViolation::NotWhitelisted { id, address } = v else {
        panic!("{v:?}");
    };
    assert_eq!(id, 0x0CAD_1480);
    assert_eq!(address, Some(0x80));
    assert!(rig.on_bus.iter().all(|(_, f)| f.id() != id));
    assert!(rig.slave.gate().counts().blocked >= 1);
}

#[test]
fn a_command_while_not_engaged_is_caught() {
    let mut rig = Rig::new((1.914, -1.414, 0.0));
    rig.slave
        .inject_encode_fault(EncodeFault::ControlWhileReleased);
    rig.follow();
    rig.run_until(2.0);
    rig.command(&LinkMessage::StopCommand { t: 2.0 });
    assert_eq!(
        rig.slave.gate_state(),
        &GateState::Disengaged(Reason::StopCommand)
    );
    let before = rig.slave.counts().tx_refused;
    rig.run_until(3.0);
    // The broken profile encodes the release as commands: each one refused, none on the bus.
    let v = rig.slave.tx_check().last_violation().cloned();
    assert!(matches!(v, Some(TxViolation::NotEngaged { .. })), "{v:?}");
    assert!(
        rig.slave.counts().tx_refused >= before + 100,
        "TSC1 every 10 ms for 1 s"
    );
    for (t, f) in rig.on_bus.iter().filter(|(t, _)| *t >= 2.0) {
        let control = match pgn_of(f.id()) {
            Tsc1::PGN => {
                Tsc1::from_frame(f).unwrap().override_ctrl_mode
                    != Tsc1::OVERRIDE_CTRL_MODE_OVERRIDE_DISABLED
            }
            Tc1::PGN => {
                Tc1::from_frame(f).unwrap().disengage_driveline_req
                    != Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE
            }
            Agsc::PGN => curvature(f).is_some(),
            _ => false,
        };
        assert!(!control, "command on the bus at {t}: {f:?}");
    }
}
