//! The plant's ISOBUS tractor ECU over the embedded bus: it claims 0xF0 with the Tractor ECU
//! NAME, realises Machine Selected Speed Commands through the drivetrain table (engine speed and
//! gear of its own choice), answers with Machine Selected Speed, names itself in EEC1 SPN 1483,
//! and falls back to zero speed in neutral when the commands stop. Every plant ECU's NAME
//! decodes to its function-table name.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use dbc::address_claim::Name;
use dbc::bus::Bus;
use dbc::embedded_bus::{EmbeddedBus, EmbeddedEndpoint};
use dbc::j1939::{J1939Id, pgn_of};
use dbc::messages::*;
use dbc::name_codes::NameLabels;
use dbc::profile::TractorProfile;
use dbc::{Frame, Sig};
use plant_vcan::tractor_ecu::TECU_ADDRESS;
use plant_vcan::{PlantConfig, PlantEcus};

const DT: f64 = 0.01;
const GW: u8 = 0x80;

struct Bench {
    plant: PlantEcus,
    p_ep: EmbeddedEndpoint,
    g_ep: EmbeddedEndpoint,
    k: u32,
    rx: Vec<(f64, Frame)>,
}

impl Bench {
    fn new() -> Self {
        let cfg = PlantConfig {
            tractor_ecu: Some(TECU_ADDRESS),
            ..PlantConfig::default()
        };
        let bus = EmbeddedBus::new();
        let mut b = Self {
            plant: PlantEcus::new(TractorProfile::default_profile().unwrap(), cfg).unwrap(),
            p_ep: bus.endpoint(),
            g_ep: bus.endpoint(),
            k: 0,
            rx: Vec::new(),
        };
        for f in b.plant.start(0.0) {
            b.p_ep.transmit(&f).unwrap();
        }
        b
    }

    /// `seconds` of 10 ms steps; MSSC every 100 ms while `speed` is `Some`.
    fn run(&mut self, seconds: f64, speed: Option<f64>) {
        for _ in 0..(seconds / DT).round() as u32 {
            self.k += 1;
            let t = f64::from(self.k) * DT;
            if let Some(v) = speed
                && self.k.is_multiple_of(10)
            {
                let m = Mssc {
                    speed_setpoint_cmd: Sig::Value(v),
                    speed_setpoint_limit: Sig::Value(3.0),
                    direction_cmd: Mssc::DIRECTION_CMD_FORWARD,
                };
                self.g_ep.transmit(&m.to_frame(GW, 0xFF).unwrap()).unwrap();
            }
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

    fn last<T>(&self, pgn: u32, decode: fn(&Frame) -> Result<T, dbc::DbcError>) -> (u8, T) {
        let (_, f) = self
            .rx
            .iter()
            .rev()
            .find(|(_, f)| pgn_of(f.id()) == pgn)
            .expect("no such frame");
        (J1939Id::from_raw(f.id()).source, decode(f).unwrap())
    }
}

#[test]
fn every_plant_ecu_claims_a_name_with_its_table_function() {
    let mut b = Bench::new();
    b.run(0.6, None);
    let mut seen: Vec<(u8, String)> =
        b.rx.iter()
            .filter(|(_, f)| pgn_of(f.id()) == AddressClaimed::PGN)
            .map(|(_, f)| {
                let (n, sa): (Name, u8) = Name::from_claim_frame(f).unwrap();
                (sa, NameLabels::of(&n).to_string())
            })
            .collect();
    seen.sort();
    seen.dedup();
    let ag = "Agricultural and Forestry Equipment";
    assert_eq!(
        seen,
        vec![
            (0x00, format!("{ag} / Tractor / Engine")),
            (0x03, format!("{ag} / Tractor / Transmission")),
            (0x13, format!("{ag} / Tractor / Steering Control")),
            (0x1C, format!("{ag} / Tractor / Vehicle Navigation")),
            (0xF0, format!("{ag} / Non-specific System / Tractor ECU")),
        ]
    );
}

#[test]
fn mssc_is_realised_through_the_lookup_table_and_answered() {
    let profile = TractorProfile::default_profile().unwrap();
    let mut b = Bench::new();
    // Gear 3 at 2000 rpm: 1.19 * 2000 / 2600 = 0.915 m/s, a table speed.
    let target = profile.drivetrain.speed(2000.0, 3);
    b.run(20.0, Some(target));
    let s = b.plant.state();
    assert!(
        (s.speed_mps - target).abs() < 0.01,
        "speed {} vs {target}",
        s.speed_mps
    );
    // The TECU picked a table setting one gear step at a time from neutral (gear 2 at 2400
    // rpm is within one rpm step of the wish, so it stays there).
    let table = &profile.drivetrain;
    assert!(s.gear_current >= 1);
    let v_table = table.speed(s.engine_rpm, s.gear_current);
    assert!(
        (v_table - target).abs() <= table.speed_per_step(s.gear_current),
        "gear {} at {} rpm gives {v_table}",
        s.gear_current,
        s.engine_rpm
    );
    let (sa, mss) = b.last(Mss::PGN, Mss::from_frame);
    assert_eq!(sa, TECU_ADDRESS);
    let v = mss.machine_selected_speed.value().unwrap();
    assert!((v - target).abs() < 0.01, "MSS {v}");
    assert_eq!(
        mss.exit_reason_code,
        Mss::EXIT_REASON_CODE_NO_REASON_ALL_CLEAR
    );
    assert_eq!(mss.direction, Mss::DIRECTION_FORWARD);
    // SPN 1483: the tractor ECU controls the engine.
    let (_, e) = b.last(Eec1::PGN, Eec1::from_frame);
    assert_eq!(e.src_addr_ctrl_device, Sig::Value(f64::from(TECU_ADDRESS)));
    assert_eq!(b.plant.counts().mssc_ok, 200);
    // MSS comes every 100 ms.
    let n =
        b.rx.iter()
            .filter(|(_, f)| pgn_of(f.id()) == Mss::PGN)
            .count();
    assert!((195..=200).contains(&n), "{n} MSS in 20 s");
}

#[test]
fn mssc_zero_and_mssc_timeout_stop_the_tractor_in_neutral() {
    let mut b = Bench::new();
    b.run(10.0, Some(0.9));
    assert!(b.plant.state().speed_mps > 0.8);
    b.run(10.0, Some(0.0));
    let s = b.plant.state();
    assert_eq!(s.gear_current, 0);
    assert!(s.speed_mps.abs() < 0.01, "{}", s.speed_mps);
    b.run(10.0, Some(0.9));
    assert!(b.plant.state().speed_mps > 0.8);
    // Commands stop: after 300 ms the TECU goes to zero speed, neutral, and says why.
    b.run(10.0, None);
    let s = b.plant.state();
    assert_eq!(s.gear_current, 0);
    assert!(s.speed_mps.abs() < 0.01);
    let (_, mss) = b.last(Mss::PGN, Mss::from_frame);
    assert_eq!(
        mss.exit_reason_code,
        Mss::EXIT_REASON_CODE_REMOTE_COMMAND_TIMEOUT
    );
    let (_, e) = b.last(Eec1::PGN, Eec1::from_frame);
    assert_eq!(e.src_addr_ctrl_device, Sig::Value(0.0));
    assert!(
        b.plant
            .log()
            .iter()
            .any(|(_, l)| l.contains("MSSC stale -> zero speed, neutral"))
    );
}
