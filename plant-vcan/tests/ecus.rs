//! The plant's ECUs on the embedded bus: claims, command intake (counter, checksum, stale
//! fallback, addressing, length), feedback rates and sources, and every injected fault.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use dbc::Frame;
use dbc::bus::Bus;
use dbc::embedded_bus::{EmbeddedBus, EmbeddedEndpoint};
use dbc::j1939::{J1939Id, pgn_of};
use dbc::messages::*;
use dbc::profile::TractorProfile;
use dbc::{Sig, tsc1_checksum};
use plant_vcan::{EcuRole, FaultConfig, PlantConfig, PlantEcus};

const DT: f64 = 0.01;
/// The gateway's address in these tests.
const GW: u8 = 0x80;
const ENGINE: u8 = 0x00;
const TRANSMISSION: u8 = 0x03;
const STEERING: u8 = 0x13;
const GNSS: u8 = 0x1C;

/// Which command streams the test gateway sends.
#[derive(Debug, Clone, Copy)]
struct Streams {
    tsc1: bool,
    tc1: bool,
    agsc: bool,
}

const ALL: Streams = Streams {
    tsc1: true,
    tc1: true,
    agsc: true,
};

/// A plant and a gateway endpoint on one embedded bus, in simulated time.
struct Bench {
    plant: PlantEcus,
    p_ep: EmbeddedEndpoint,
    g_ep: EmbeddedEndpoint,
    k: u32,
    counter: u8,
    rpm: f64,
    gear: i32,
    curvature_per_m: f64,
    /// Every frame the gateway received, with the time it was sent.
    rx: Vec<(f64, Frame)>,
}

fn profile() -> TractorProfile {
    TractorProfile::default_profile().unwrap()
}

fn tsc1(rpm: f64) -> Tsc1 {
    Tsc1 {
        override_ctrl_mode: Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL,
        req_speed_ctrl_cond: Sig::NotAvailable,
        override_ctrl_mode_priority: Tsc1::OVERRIDE_CTRL_MODE_PRIORITY_HIGH,
        req_speed: Sig::Value(rpm),
        req_torque: Sig::NotAvailable,
        transmission_rate: Sig::NotAvailable,
        control_purpose: Sig::NotAvailable,
        msg_counter: Sig::Value(0.0),
        msg_checksum: Sig::Value(0.0),
    }
}

fn tc1(gear: i32) -> Tc1 {
    Tc1 {
        gear_shift_inhibit_req: Sig::NotAvailable,
        torq_conv_lockup_disable_req: Sig::NotAvailable,
        disengage_driveline_req: Tc1::DISENGAGE_DRIVELINE_REQ_ALLOW_ENGAGE,
        reverse_gear_shift_inhibit_req: Sig::NotAvailable,
        req_percent_clutch_slip: Sig::NotAvailable,
        req_gear: Sig::Value(f64::from(gear)),
    }
}

fn agsc(curvature_per_m: f64) -> Agsc {
    Agsc {
        commanded_curvature: Sig::Value(curvature_per_m * 1000.0),
        curvature_cmd_status: Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER,
    }
}

impl Bench {
    fn new(faults: FaultConfig) -> Self {
        let cfg = PlantConfig {
            faults,
            ..PlantConfig::default()
        };
        let bus = EmbeddedBus::new();
        let mut b = Self {
            plant: PlantEcus::new(profile(), cfg).unwrap(),
            p_ep: bus.endpoint(),
            g_ep: bus.endpoint(),
            k: 0,
            counter: 0,
            rpm: 1600.0,
            gear: 3,
            curvature_per_m: 0.0,
            rx: Vec::new(),
        };
        for f in b.plant.start(0.0) {
            b.p_ep.transmit(&f).unwrap();
        }
        b.collect(0.0);
        b
    }

    fn t(&self) -> f64 {
        f64::from(self.k) * DT
    }

    fn collect(&mut self, t: f64) {
        while let Some(f) = self.g_ep.receive().unwrap() {
            self.rx.push((t, f));
        }
    }

    /// The next TSC1 of the stream (correct counter and checksum).
    fn next_tsc1(&mut self) -> Frame {
        let f = tsc1_checksum::sealed_frame(&tsc1(self.rpm), GW, ENGINE, self.counter).unwrap();
        self.counter = tsc1_checksum::next_counter(self.counter);
        f
    }

    fn send(&mut self, f: &Frame) {
        self.g_ep.transmit(f).unwrap();
    }

    /// One 10 ms period: the gateway's due commands, the plant reads them, steps and answers.
    fn period(&mut self, streams: Streams) {
        self.k += 1;
        let ms = self.k * 10;
        if streams.tsc1 {
            let f = self.next_tsc1();
            self.send(&f);
        }
        if streams.tc1 && ms.is_multiple_of(Tc1::CYCLE_MS) {
            self.send(&tc1(self.gear).to_frame(GW, TRANSMISSION).unwrap());
        }
        if streams.agsc && ms.is_multiple_of(Agsc::CYCLE_MS) {
            self.send(&agsc(self.curvature_per_m).to_frame(GW, STEERING).unwrap());
        }
        self.plant_period();
    }

    /// The plant's half of a period: drain, step, transmit.
    fn plant_period(&mut self) {
        let t = self.t();
        while let Some(f) = self.p_ep.receive().unwrap() {
            for a in self.plant.on_frame(&f, t) {
                self.p_ep.transmit(&a).unwrap();
            }
        }
        for f in self.plant.step(t, DT).unwrap() {
            self.p_ep.transmit(&f).unwrap();
        }
        self.collect(t);
    }

    fn run(&mut self, seconds: f64, streams: Streams) {
        let n = (seconds / DT).round() as u32;
        for _ in 0..n {
            self.period(streams);
        }
    }

    /// Received frames of `pgn` sent at or after `from`.
    fn of(&self, pgn: u32, from: f64) -> Vec<(f64, Frame)> {
        self.rx
            .iter()
            .filter(|(t, f)| *t >= from - 1e-9 && pgn_of(f.id()) == pgn)
            .copied()
            .collect()
    }

    fn eec1_rpm(&self) -> f64 {
        let (_, f) = *self.of(Eec1::PGN, 0.0).last().expect("no EEC1");
        Eec1::from_frame(&f).unwrap().eng_speed.value().unwrap()
    }

    fn log_has(&self, text: &str) -> bool {
        self.plant.log().iter().any(|(_, l)| l.contains(text))
    }
}

/// Past the claims (250 ms contention + 250 ms transmit delay) with commands flowing.
fn claimed_bench(faults: FaultConfig) -> Bench {
    let mut b = Bench::new(faults);
    b.run(1.0, ALL);
    b
}

#[test]
fn claims_go_out_first_and_feedback_waits_for_them() {
    let mut b = Bench::new(FaultConfig::default());
    let claims: Vec<u8> =
        b.rx.iter()
            .filter(|(_, f)| pgn_of(f.id()) == AddressClaimed::PGN)
            .map(|(_, f)| J1939Id::from_raw(f.id()).source)
            .collect();
    assert_eq!(claims, vec![ENGINE, TRANSMISSION, STEERING, GNSS]);
    b.run(0.2, ALL);
    assert!(
        b.of(Eec1::PGN, 0.0).is_empty(),
        "feedback before the claim stood"
    );
    b.run(0.4, ALL);
    assert!(
        !b.of(Eec1::PGN, 0.0).is_empty(),
        "no feedback after the claim stood"
    );
}

#[test]
fn valid_command_stream_gives_feedback_at_standard_rates_from_the_right_sources() {
    let mut b = claimed_bench(FaultConfig::default());
    let from = b.t() + DT / 2.0;
    b.run(2.0, ALL);
    let expect = [
        (Eec1::PGN, ENGINE, 100usize),
        (Etc2::PGN, TRANSMISSION, 20),
        (Wbsd::PGN, TRANSMISSION, 20),
        (Gbsd::PGN, GNSS, 20),
        (Agmi::PGN, STEERING, 20),
        (PositionRapid::PGN, GNSS, 20),
        (VesselHeading::PGN, GNSS, 20),
        (CogSogRapid::PGN, GNSS, 8),
    ];
    for (pgn, sa, n) in expect {
        let got = b.of(pgn, from);
        assert!(
            got.len().abs_diff(n) <= 1,
            "PGN {pgn}: {} frames in 2 s, expected {n}",
            got.len()
        );
        assert!(
            got.iter()
                .all(|(_, f)| J1939Id::from_raw(f.id()).source == sa),
            "PGN {pgn} not all from 0x{sa:02X}"
        );
    }
    let c = b.plant.counts();
    assert_eq!(
        (
            c.tsc1_bad_checksum,
            c.tsc1_bad_counter,
            c.malformed,
            c.stale_events
        ),
        (0, 0, 0, 0)
    );
    assert!(c.tsc1_ok >= 290);
}

#[test]
fn tractor_moves_at_the_table_speed() {
    let p = profile();
    let setting = p.drivetrain.nearest(1.5);
    let mut b = Bench::new(FaultConfig::default());
    b.rpm = setting.rpm;
    b.gear = setting.gear;
    b.run(8.0, ALL);
    let s = b.plant.state();
    assert_eq!(s.gear_current, setting.gear);
    assert!(
        (s.engine_rpm - setting.rpm).abs() < 1.0,
        "rpm {} vs {}",
        s.engine_rpm,
        setting.rpm
    );
    assert!(
        (s.speed_mps - setting.speed).abs() < 0.02 * setting.speed,
        "speed {} vs table {}",
        s.speed_mps,
        setting.speed
    );
    assert!(s.y > 1.0, "moved north: y = {}", s.y);
    // WBSD reports it.
    let (_, f) = *b.of(Wbsd::PGN, 0.0).last().unwrap();
    let v = Wbsd::from_frame(&f)
        .unwrap()
        .wheel_based_speed
        .value()
        .unwrap();
    assert!((v - setting.speed).abs() < 0.01, "WBSD {v}");
}

#[test]
fn tsc1_with_bad_checksum_is_ignored_and_counted() {
    let mut b = claimed_bench(FaultConfig::default());
    let rpm_before = b.plant.state().engine_rpm;
    b.rpm = 2100.0;
    for _ in 0..5 {
        let good = b.next_tsc1();
        let mut data = [0u8; 8];
        data.copy_from_slice(good.data());
        data[7] ^= 0x30; // checksum nibble wrong, counter right
        let bad = Frame::extended(good.id(), &data).unwrap();
        b.k += 1;
        b.send(&bad);
        b.plant_period();
    }
    b.rpm = 1600.0;
    let c = b.plant.counts();
    assert_eq!(c.tsc1_bad_checksum, 5);
    // The bad frames do not refresh the request (it may go stale toward idle) and the engine
    // never moves toward their 2100 rpm.
    assert!(b.plant.state().engine_rpm <= rpm_before + 1.0);
    assert!(b.log_has("bad checksum"));
}

#[test]
fn tsc1_with_wrong_counter_is_ignored_and_counted() {
    let mut b = claimed_bench(FaultConfig::default());
    let rpm_before = b.plant.state().engine_rpm;
    // A frame repeating the last counter with a valid checksum, asking for more rpm.
    let last = (b.counter + 7) & 7;
    let replay = tsc1_checksum::sealed_frame(&tsc1(2200.0), GW, ENGINE, last).unwrap();
    b.send(&replay);
    b.period(ALL);
    let c = b.plant.counts();
    assert_eq!(c.tsc1_bad_counter, 1);
    assert_eq!(c.tsc1_bad_checksum, 0);
    b.run(0.5, ALL);
    assert_eq!(
        b.plant.counts().tsc1_bad_counter,
        1,
        "the stream after it is accepted"
    );
    assert!((b.plant.state().engine_rpm - rpm_before).abs() < 1.0);
    assert!(b.log_has("counter"));
}

#[test]
fn stale_tsc1_falls_back_to_idle_within_its_timeout() {
    let mut b = claimed_bench(FaultConfig::default());
    let idle = profile().engine.idle_rpm;
    assert!(b.plant.state().engine_rpm > idle + 100.0);
    let stop = b.t();
    b.run(0.06, Streams { tsc1: false, ..ALL });
    assert!(b.plant.log().iter().any(|(t, l)| l.contains("TSC1 stale")
        && *t <= stop + f64::from(Tsc1::STALE_MS) / 1000.0 + DT + 1e-9));
    assert_eq!(b.plant.counts().stale_events, 1);
    b.run(3.0, Streams { tsc1: false, ..ALL });
    assert!((b.plant.state().engine_rpm - idle).abs() < 1.0);
    assert!((b.eec1_rpm() - idle).abs() < 1.0);
    assert_eq!(b.plant.counts().stale_events, 1, "reported once");
}

#[test]
fn stale_tc1_falls_back_to_neutral_within_its_timeout() {
    let mut b = claimed_bench(FaultConfig::default());
    b.run(1.0, ALL);
    assert_eq!(b.plant.state().gear_selected, 3);
    let stop = b.t();
    b.run(0.3, Streams { tc1: false, ..ALL });
    let at = b
        .plant
        .log()
        .iter()
        .find(|(_, l)| l.contains("TC1 stale"))
        .map(|(t, _)| *t)
        .expect("no stale log");
    assert!(
        at <= stop + f64::from(Tc1::STALE_MS) / 1000.0 + DT + 1e-9,
        "stale at {at}"
    );
    b.run(1.0, Streams { tc1: false, ..ALL });
    assert_eq!(b.plant.state().gear_selected, 0);
    assert_eq!(b.plant.counts().stale_events, 1);
}

#[test]
fn stale_guidance_falls_back_to_straight_within_its_timeout() {
    let mut b = Bench::new(FaultConfig::default());
    b.curvature_per_m = 0.1;
    b.run(3.0, ALL);
    assert!(b.plant.state().estimated_curvature_per_m > 0.05);
    let stop = b.t();
    b.run(0.3, Streams { agsc: false, ..ALL });
    let at = b
        .plant
        .log()
        .iter()
        .find(|(_, l)| l.contains("guidance command stale"))
        .map(|(t, _)| *t)
        .expect("no stale log");
    assert!(
        at <= stop + f64::from(Agsc::STALE_MS) / 1000.0 + DT + 1e-9,
        "stale at {at}"
    );
    b.run(3.0, Streams { agsc: false, ..ALL });
    assert!(b.plant.state().estimated_curvature_per_m.abs() < 1e-3);
    assert_eq!(b.plant.counts().stale_events, 1);
}

#[test]
fn commands_to_another_destination_are_ignored() {
    let mut b = Bench::new(FaultConfig::default());
    for _ in 0..300 {
        b.k += 1;
        let f = tsc1_checksum::sealed_frame(&tsc1(2200.0), GW, 0x27, b.counter).unwrap();
        b.counter = tsc1_checksum::next_counter(b.counter);
        b.send(&f);
        b.send(&tc1(4).to_frame(GW, 0x27).unwrap());
        b.send(&agsc(0.1).to_frame(GW, 0x27).unwrap());
        b.plant_period();
    }
    let s = b.plant.state();
    let c = b.plant.counts();
    assert_eq!(
        (
            c.tsc1_ok,
            c.malformed,
            c.tsc1_bad_checksum,
            c.tsc1_bad_counter
        ),
        (0, 0, 0, 0)
    );
    assert_eq!(s.gear_selected, 0);
    assert!((s.engine_rpm - profile().engine.idle_rpm).abs() < 1.0);
    assert!(s.estimated_curvature_per_m.abs() < 1e-9);
}

#[test]
fn wrong_length_command_frames_are_counted_as_malformed() {
    let mut b = claimed_bench(FaultConfig::default());
    let before = b.plant.counts();
    let good = tsc1_checksum::sealed_frame(&tsc1(b.rpm), GW, ENGINE, b.counter).unwrap();
    b.send(&Frame::extended(good.id(), &good.data()[..6]).unwrap());
    let tc = tc1(3).to_frame(GW, TRANSMISSION).unwrap();
    b.send(&Frame::extended(tc.id(), &tc.data()[..4]).unwrap());
    let ag = agsc(0.0).to_frame(GW, STEERING).unwrap();
    b.send(&Frame::extended(ag.id(), &ag.data()[..2]).unwrap());
    b.period(ALL);
    let c = b.plant.counts();
    assert_eq!(c.malformed - before.malformed, 3);
    assert_eq!(
        c.tsc1_ok - before.tsc1_ok,
        1,
        "the good TSC1 of the period still counts"
    );
    assert_eq!(c.tsc1_bad_counter, 0);
}

#[test]
fn drop_fraction_matches_observed_loss() {
    let mut clean = claimed_bench(FaultConfig::default());
    let mut lossy = claimed_bench(FaultConfig {
        drop_fraction: 0.3,
        seed: 7,
        ..FaultConfig::default()
    });
    let from = clean.t() + DT / 2.0;
    clean.run(10.0, ALL);
    lossy.run(10.0, ALL);
    let n = |b: &Bench| {
        b.rx.iter()
            .filter(|(t, f)| *t >= from && pgn_of(f.id()) != AddressClaimed::PGN)
            .count() as f64
    };
    let loss = 1.0 - n(&lossy) / n(&clean);
    assert!((loss - 0.3).abs() < 0.04, "observed loss {loss}");
}

#[test]
fn extra_delay_shifts_frames() {
    let mut clean = claimed_bench(FaultConfig::default());
    let mut late = claimed_bench(FaultConfig {
        extra_delay_s: 0.2,
        ..FaultConfig::default()
    });
    clean.run(1.0, ALL);
    late.run(1.0, ALL);
    let first = |b: &Bench| b.of(Eec1::PGN, 0.0).first().unwrap().0;
    let shift = first(&late) - first(&clean);
    assert!((shift - 0.2).abs() < 1e-6, "shift {shift}");
    // Same rate once flowing.
    assert!(
        late.of(Eec1::PGN, 1.2)
            .len()
            .abs_diff(clean.of(Eec1::PGN, 1.2).len())
            <= 1
    );
}

fn positions(b: &Bench, from: f64) -> Vec<(f64, f64, f64)> {
    b.of(PositionRapid::PGN, from)
        .iter()
        .map(|(t, f)| {
            let m = PositionRapid::from_frame(f).unwrap();
            let (x, y) = b
                .plant
                .plane()
                .from_wgs84(m.latitude.value().unwrap(), m.longitude.value().unwrap());
            (*t, x, y)
        })
        .collect()
}

fn moving_bench(faults: FaultConfig) -> Bench {
    let mut b = Bench::new(faults);
    let s = profile().drivetrain.nearest(2.0);
    b.rpm = s.rpm;
    b.gear = s.gear;
    b
}

#[test]
fn gnss_freeze_repeats_the_position() {
    let mut b = moving_bench(FaultConfig {
        freeze_gnss_at_s: Some(4.0),
        ..FaultConfig::default()
    });
    b.run(6.0, ALL);
    let before = positions(&b, 3.0);
    let pre: Vec<_> = before.iter().filter(|p| p.0 < 4.0 - 1e-9).collect();
    assert!(
        pre.last().unwrap().2 > pre.first().unwrap().2 + 0.5,
        "moving before the freeze"
    );
    let frozen: Vec<_> = before.iter().filter(|p| p.0 >= 4.0 - 1e-9).collect();
    assert!(frozen.len() >= 19);
    assert!(
        frozen
            .iter()
            .all(|p| p.1 == frozen[0].1 && p.2 == frozen[0].2),
        "position not repeated"
    );
    assert!(
        b.plant.state().y > frozen[0].2 + 2.0,
        "the tractor itself kept moving"
    );
}

#[test]
fn gnss_jump_offsets_the_position() {
    let mut b = moving_bench(FaultConfig {
        gnss_jump_at_s: Some(3.0),
        gnss_jump_m: 5.0,
        ..FaultConfig::default()
    });
    b.run(4.0, ALL);
    for (t, x, _) in positions(&b, 1.0) {
        let want = if t >= 3.0 - 1e-9 { 5.0 } else { 0.0 };
        assert!((x - want).abs() < 0.05, "t {t}: x {x}, expected {want}");
    }
}

#[test]
fn gnss_noise_has_the_configured_sigma() {
    let mut b = Bench::new(FaultConfig {
        gnss_noise_m: 0.5,
        seed: 3,
        ..FaultConfig::default()
    });
    b.gear = 0; // standing at the origin: every GNSS offset is noise
    b.run(30.0, ALL);
    let p = positions(&b, 1.0);
    let var = p.iter().map(|(_, x, y)| x * x + y * y).sum::<f64>() / (2.0 * p.len() as f64);
    assert!((var.sqrt() - 0.5).abs() < 0.06, "sigma {}", var.sqrt());
}

#[test]
fn stop_ecu_silences_that_ecu_only() {
    let mut b = claimed_bench(FaultConfig {
        stop_ecu: Some(EcuRole::Gnss),
        stop_ecu_at_s: 2.0,
        ..FaultConfig::default()
    });
    b.run(2.0, ALL);
    let src = |f: &Frame| J1939Id::from_raw(f.id()).source;
    let after: Vec<u8> =
        b.rx.iter()
            .filter(|(t, _)| *t >= 2.0 - 1e-9)
            .map(|(_, f)| src(f))
            .collect();
    let before: Vec<u8> =
        b.rx.iter()
            .filter(|(t, _)| (1.0..2.0 - 1e-9).contains(t))
            .map(|(_, f)| src(f))
            .collect();
    assert!(before.contains(&GNSS));
    assert!(!after.contains(&GNSS), "GNSS still sending");
    for sa in [ENGINE, TRANSMISSION, STEERING] {
        assert!(after.contains(&sa), "0x{sa:02X} went silent too");
    }
}

#[test]
fn bad_fault_settings_are_rejected() {
    for faults in [
        FaultConfig {
            drop_fraction: 1.5,
            ..FaultConfig::default()
        },
        FaultConfig {
            extra_delay_s: f64::NAN,
            ..FaultConfig::default()
        },
        FaultConfig {
            gnss_noise_m: -1.0,
            ..FaultConfig::default()
        },
    ] {
        let cfg = PlantConfig {
            faults,
            ..PlantConfig::default()
        };
        assert!(
            PlantEcus::new(profile(), cfg).is_err(),
            "{faults:?} accepted"
        );
    }
}

#[test]
fn lockstep_node_answers_every_tick_and_logs_the_truth() {
    use dbc::bench_sync::{BENCH_ADDRESS, Sync};
    use plant_vcan::lockstep::{PlantNode, truth_csv};
    let plant = PlantEcus::new(profile(), PlantConfig::default()).unwrap();
    let mut node = PlantNode::new(plant, DT, 0xF7, true);
    let mut dones = Vec::new();
    for step in 0..=100u32 {
        let tick = Sync::Tick { step, datagrams: 0 }
            .to_frame(BENCH_ADDRESS)
            .unwrap();
        let mut out = Vec::new();
        node.on_frame(&tick, &mut out);
        let last = out.last().and_then(Sync::from_frame);
        assert_eq!(
            last,
            Some(Sync::PlantDone(step)),
            "PlantDone last in step {step}"
        );
        assert_eq!(J1939Id::from_raw(out.last().unwrap().id()).source, 0xF7);
        dones.push(step);
        if step == 0 {
            assert!(out.iter().any(|f| pgn_of(f.id()) == AddressClaimed::PGN));
        }
        if step == 60 {
            assert!(
                out.iter().any(|f| pgn_of(f.id()) == Eec1::PGN),
                "feedback after the claims"
            );
        }
    }
    assert!(!node.finished());
    let mut out = Vec::new();
    node.on_frame(&Sync::End(101).to_frame(BENCH_ADDRESS).unwrap(), &mut out);
    assert!(out.is_empty());
    assert!(node.finished());
    assert_eq!(node.truth().len(), 101);
    let csv = truth_csv(node.truth());
    assert_eq!(csv.lines().count(), 102);
    assert!(csv.starts_with("step,t,x,y,heading"));
}
