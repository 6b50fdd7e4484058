//! Actuators that disobey the gateway (the faults behind the gateway's read-back checks): EEC1
//! SPN 1483 names the controlling device, and each fault flag makes its ECU disobey and report
//! as a real one would.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use dbc::Frame;
use dbc::bus::Bus;
use dbc::embedded_bus::{EmbeddedBus, EmbeddedEndpoint};
use dbc::j1939::pgn_of;
use dbc::messages::*;
use dbc::profile::TractorProfile;
use dbc::{Sig, tsc1_checksum};
use plant_vcan::faults::ENGINE_HELD_BY;
use plant_vcan::{FaultConfig, PlantConfig, PlantEcus};

const DT: f64 = 0.01;
const GW: u8 = 0x80;

/// A plant and a gateway endpoint; the gateway streams TSC1 / TC1 / AGSC every period.
struct Bench {
    plant: PlantEcus,
    p_ep: EmbeddedEndpoint,
    g_ep: EmbeddedEndpoint,
    k: u32,
    counter: u8,
    rpm: f64,
    gear: i32,
    curvature_per_m: f64,
    rx: Vec<(f64, Frame)>,
}

impl Bench {
    fn new(faults: FaultConfig) -> Self {
        let cfg = PlantConfig {
            faults,
            ..PlantConfig::default()
        };
        let bus = EmbeddedBus::new();
        let mut b = Self {
            plant: PlantEcus::new(TractorProfile::default_profile().unwrap(), cfg).unwrap(),
            p_ep: bus.endpoint(),
            g_ep: bus.endpoint(),
            k: 0,
            counter: 0,
            rpm: 1600.0,
            gear: 1,
            curvature_per_m: 0.0,
            rx: Vec::new(),
        };
        for f in b.plant.start(0.0) {
            b.p_ep.transmit(&f).unwrap();
        }
        b
    }

    fn run(&mut self, seconds: f64) {
        for _ in 0..(seconds / DT).round() as u32 {
            self.k += 1;
            let t = f64::from(self.k) * DT;
            let m = Tsc1 {
                override_ctrl_mode: Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL,
                req_speed_ctrl_cond: Sig::NotAvailable,
                override_ctrl_mode_priority: Tsc1::OVERRIDE_CTRL_MODE_PRIORITY_HIGH,
                req_speed: Sig::Value(self.rpm),
                req_torque: Sig::NotAvailable,
                transmission_rate: Sig::NotAvailable,
                control_purpose: Sig::NotAvailable,
                msg_counter: Sig::Value(0.0),
                msg_checksum: Sig::Value(0.0),
            };
            let f = tsc1_checksum::sealed_frame(&m, GW, 0x00, self.counter).unwrap();
            self.counter = tsc1_checksum::next_counter(self.counter);
            self.g_ep.transmit(&f).unwrap();
            let tc1 = Tc1 {
                gear_shift_inhibit_req: Sig::NotAvailable,
                torq_conv_lockup_disable_req: Sig::NotAvailable,
                disengage_driveline_req: Tc1::DISENGAGE_DRIVELINE_REQ_ALLOW_ENGAGE,
                reverse_gear_shift_inhibit_req: Sig::NotAvailable,
                req_percent_clutch_slip: Sig::NotAvailable,
                req_gear: Sig::Value(f64::from(self.gear)),
            };
            self.g_ep
                .transmit(&tc1.to_frame(GW, 0x03).unwrap())
                .unwrap();
            let agsc = Agsc {
                commanded_curvature: Sig::Value(self.curvature_per_m * 1000.0),
                curvature_cmd_status: Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER,
            };
            self.g_ep
                .transmit(&agsc.to_frame(GW, 0x13).unwrap())
                .unwrap();
            while let Some(f) = self.p_ep.receive().unwrap() {
                for a in self.plant.on_frame(&f, t) {
                    self.p_ep.transmit(&a).unwrap();
                }
            }
            for f in self.plant.step(t, DT).unwrap() {
                self.p_ep.transmit(&f).unwrap();
            }
            while let Some(f) = self.g_ep.receive().unwrap() {
                self.rx.push((t, f));
            }
        }
    }

    fn last<T>(&self, pgn: u32, decode: fn(&Frame) -> Result<T, dbc::DbcError>) -> T {
        let (_, f) = self
            .rx
            .iter()
            .rev()
            .find(|(_, f)| pgn_of(f.id()) == pgn)
            .expect("no such frame");
        decode(f).unwrap()
    }

    fn eec1(&self) -> Eec1 {
        self.last(Eec1::PGN, Eec1::from_frame)
    }

    fn agmi(&self) -> Agmi {
        self.last(Agmi::PGN, Agmi::from_frame)
    }
}

#[test]
fn eec1_names_the_controlling_device_spn_1483() {
    let mut b = Bench::new(FaultConfig::default());
    b.run(1.0);
    assert_eq!(b.eec1().src_addr_ctrl_device, Sig::Value(f64::from(GW)));
    // No TSC1 for longer than its timeout: the engine controls itself again.
    let t = f64::from(b.k) * DT;
    for k in 1..=20 {
        let tk = t + f64::from(k) * DT;
        for f in b.plant.step(tk, DT).unwrap() {
            b.p_ep.transmit(&f).unwrap();
        }
    }
    while let Some(f) = b.g_ep.receive().unwrap() {
        b.rx.push((t, f));
    }
    assert_eq!(b.eec1().src_addr_ctrl_device, Sig::Value(0.0));
}

#[test]
fn an_engine_held_by_another_controller_ignores_tsc1_and_says_who() {
    let mut b = Bench::new(FaultConfig {
        engine_held_at_s: Some(1.0),
        ..FaultConfig::default()
    });
    b.run(3.0);
    let held = b.eec1().eng_speed.value().unwrap();
    b.rpm = 2400.0;
    b.run(2.0);
    let e = b.eec1();
    assert_eq!(e.eng_speed.value().unwrap(), held);
    assert_eq!(
        e.src_addr_ctrl_device,
        Sig::Value(f64::from(ENGINE_HELD_BY))
    );
}

#[test]
fn stuck_steering_freezes_the_curvature() {
    let mut b = Bench::new(FaultConfig {
        stuck_steering_at_s: Some(1.5),
        ..FaultConfig::default()
    });
    b.curvature_per_m = 0.1;
    b.run(1.5);
    let frozen = b.plant.state().estimated_curvature_per_m;
    assert!(frozen > 0.0 && frozen < 0.1, "{frozen}");
    b.curvature_per_m = -0.2;
    b.run(2.0);
    let s = b.plant.state().estimated_curvature_per_m;
    assert!((s - frozen).abs() < 1e-9, "moved to {s}");
    // The steering controller does not know it is stuck: AGMI reports ready.
    assert_eq!(b.agmi().steering_readiness, Agmi::STEERING_READINESS_READY);
}

#[test]
fn manual_mode_reports_not_ready_and_ignores_guidance() {
    let mut b = Bench::new(FaultConfig {
        manual_steering_at_s: Some(1.0),
        ..FaultConfig::default()
    });
    b.run(1.0);
    b.curvature_per_m = 0.2;
    b.run(1.0);
    assert_eq!(b.plant.state().estimated_curvature_per_m, 0.0);
    assert_eq!(
        b.agmi().steering_readiness,
        Agmi::STEERING_READINESS_NOT_READY
    );
}

#[test]
fn the_operator_grabs_and_releases_the_wheel() {
    let mut b = Bench::new(FaultConfig {
        operator_grabs_at_s: Some(1.0),
        operator_releases_at_s: Some(2.0),
        ..FaultConfig::default()
    });
    b.run(1.5);
    let m = b.agmi();
    assert_eq!(
        m.steering_input_position,
        Agmi::STEERING_INPUT_POSITION_ACTIVE
    );
    assert_eq!(m.exit_reason_code, Agmi::EXIT_REASON_CODE_OPERATOR_OVERRIDE);
    assert_eq!(
        m.request_reset_cmd_status,
        Agmi::REQUEST_RESET_CMD_STATUS_RESET_REQUIRED
    );
    b.curvature_per_m = 0.1;
    b.run(0.4);
    assert_eq!(
        b.plant.state().estimated_curvature_per_m,
        0.0,
        "obeyed while held"
    );
    b.run(1.0);
    let m = b.agmi();
    assert_eq!(m.steering_input_position, Sig::NotAvailable);
    assert_eq!(m.exit_reason_code, Sig::NotAvailable);
    assert!(
        b.plant.state().estimated_curvature_per_m > 0.05,
        "not steering after release"
    );
}

#[test]
fn a_refused_gear_stays_but_neutral_still_engages() {
    let mut b = Bench::new(FaultConfig {
        gear_refused_at_s: Some(2.0),
        ..FaultConfig::default()
    });
    b.run(2.0);
    assert_eq!(b.plant.state().gear_current, 1);
    b.gear = 2;
    b.run(2.0);
    assert_eq!(b.plant.state().gear_current, 1);
    b.gear = 0;
    b.run(0.2);
    assert_eq!(b.plant.state().gear_current, 0);
}
