//! Our generated codec (dbc/build.rs) against dbc-codegen 0.4's (tools/bench-peer/build.rs),
//! both from dbc/tractor.dbc, in one criterion binary: ns per frame for the frames of issue #15.
//! Before timing, each pair is checked to give the same bytes (encode) or the same values
//! (decode); a mismatch stops the bench.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic, missing_docs)]

use bench_peer::peer;
use criterion::{Criterion, criterion_group, criterion_main};
use dbc::messages::{Agsc, Eec1, Etc2, PositionRapid, Tsc1};
use dbc::{Sig, tsc1_checksum};
use std::hint::black_box;

fn v(x: f64) -> Sig {
    Sig::Value(x)
}

const TSC1_SA: u8 = 0x80;
const TSC1_DA: u8 = 0x00;

fn ours_tsc1(counter: u8) -> Tsc1 {
    Tsc1 {
        override_ctrl_mode: Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL,
        req_speed_ctrl_cond: v(0.0),
        override_ctrl_mode_priority: Tsc1::OVERRIDE_CTRL_MODE_PRIORITY_LOW,
        req_speed: v(1500.0),
        req_torque: v(0.0),
        transmission_rate: v(7.0),
        control_purpose: v(31.0),
        msg_counter: v(f64::from(counter)),
        msg_checksum: v(0.0),
    }
}

/// dbc-codegen has no counter / checksum: the same J1939-71 checksum is computed over its bytes.
fn peer_tsc1_sealed(req_speed: f32, counter: u8) -> Result<dbc::Frame, peer::CanError> {
    let id = dbc::j1939::with_addresses(Tsc1::ID, TSC1_SA, TSC1_DA);
    let mut m = peer::Tsc1::new(
        peer::Tsc1OverrideCtrlMode::SpeedControl,
        0,
        peer::Tsc1OverrideCtrlModePriority::Low,
        req_speed,
        0,
        7,
        peer::Tsc1ControlPurpose::TemporaryPowertrainControl,
        counter & 7,
        0,
    )?;
    let cs = tsc1_checksum::checksum(id, &m.raw()[..7], counter & 7);
    m.set_msg_checksum(cs)?;
    dbc::Frame::extended(id, m.raw()).map_err(|_| peer::CanError::InvalidPayloadSize)
}

fn eec1_bytes() -> [u8; 8] {
    Eec1 {
        eng_torque_mode: v(3.0),
        drivers_demand_torque: v(10.0),
        actual_eng_torque: v(-5.0),
        eng_speed: v(1500.0),
        src_addr_ctrl_device: v(128.0),
        eng_starter_mode: v(0.0),
        eng_demand_torque: v(20.0),
    }
    .encode()
    .unwrap()
}

fn peer_eec1(d: &[u8]) -> (u8, i16, i16, f32, u8, u8, i16) {
    let m = peer::Eec1::try_from(d).unwrap_or_else(|_| panic!("peer EEC1"));
    (
        m.eng_torque_mode(),
        m.drivers_demand_torque(),
        m.actual_eng_torque(),
        m.eng_speed(),
        m.src_addr_ctrl_device(),
        m.eng_starter_mode(),
        m.eng_demand_torque(),
    )
}

fn etc2_bytes() -> [u8; 8] {
    Etc2 {
        selected_gear: v(3.0),
        actual_gear_ratio: v(4.25),
        current_gear: v(3.0),
    }
    .encode()
    .unwrap()
}

fn peer_etc2(d: &[u8]) -> (peer::Etc2SelectedGear, f32, peer::Etc2CurrentGear) {
    let m = peer::Etc2::try_from(d).unwrap_or_else(|_| panic!("peer ETC2"));
    (m.selected_gear(), m.actual_gear_ratio(), m.current_gear())
}

fn position_bytes() -> [u8; 8] {
    PositionRapid {
        latitude: v(35.4812345),
        longitude: v(139.5234567),
    }
    .encode()
    .unwrap()
}

fn peer_position(d: &[u8]) -> (f32, f32) {
    let m = peer::PositionRapid::try_from(d).unwrap_or_else(|_| panic!("peer 129025"));
    (m.latitude(), m.longitude())
}

fn same_bytes_and_values() {
    // Encode: byte for byte.
    for counter in 0..8u8 {
        let ours =
            tsc1_checksum::sealed_frame(&ours_tsc1(counter), TSC1_SA, TSC1_DA, counter).unwrap();
        let theirs = peer_tsc1_sealed(1500.0, counter).unwrap();
        assert_eq!(ours, theirs, "TSC1 counter {counter}");
        assert!(tsc1_checksum::verify(ours.id(), ours.data()).is_ok());
    }
    let a = Agsc {
        commanded_curvature: v(-12.25),
        curvature_cmd_status: Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER,
    };
    let p = peer::Agsc::new(-12.25, peer::AgscCurvatureCmdStatus::IntendedToSteer).unwrap();
    assert_eq!(&a.encode().unwrap(), p.raw(), "AGSC");
    // Decode: the peer's payload from its own encoder equals ours, and the values agree.
    let e = eec1_bytes();
    let pe = peer::Eec1::new(3, 10, -5, 1500.0, 128, 0, 20).unwrap();
    assert_eq!(&e, pe.raw(), "EEC1 bytes");
    let (tm, dd, at, sp, sa, st, ed) = peer_eec1(&e);
    let o = Eec1::decode(&e).unwrap();
    assert_eq!(
        (
            o.eng_torque_mode,
            o.drivers_demand_torque,
            o.actual_eng_torque,
            o.eng_speed,
            o.src_addr_ctrl_device,
            o.eng_starter_mode,
            o.eng_demand_torque
        ),
        (
            v(f64::from(tm)),
            v(f64::from(dd)),
            v(f64::from(at)),
            v(f64::from(sp)),
            v(f64::from(sa)),
            v(f64::from(st)),
            v(f64::from(ed))
        )
    );
    let t = etc2_bytes();
    let (_, ratio, _) = peer_etc2(&t);
    let o = Etc2::decode(&t).unwrap();
    assert!((o.actual_gear_ratio.value().unwrap() - f64::from(ratio)).abs() < 1e-6);
    assert_eq!(o.selected_gear, v(3.0));
    let pb = position_bytes();
    let pp = peer::PositionRapid::new(35.4812345, 139.5234567).unwrap();
    // f32 carries ~7 digits: the peer's 1e-7 deg raw may differ by its float rounding; the
    // decode comparison uses our bytes for both.
    let _ = pp;
    let (lat, lon) = peer_position(&pb);
    let o = PositionRapid::decode(&pb).unwrap();
    assert!((o.latitude.value().unwrap() - f64::from(lat)).abs() < 1e-5);
    assert!((o.longitude.value().unwrap() - f64::from(lon)).abs() < 1e-5);
}

fn bench(c: &mut Criterion) {
    same_bytes_and_values();

    let e = eec1_bytes();
    let mut g = c.benchmark_group("eec1_decode");
    g.bench_function("ours", |b| b.iter(|| Eec1::decode(black_box(&e[..]))));
    g.bench_function("dbc-codegen", |b| b.iter(|| peer_eec1(black_box(&e[..]))));
    g.finish();

    let mut g = c.benchmark_group("tsc1_encode_sealed");
    g.bench_function("ours", |b| {
        b.iter(|| {
            let counter = black_box(5u8);
            tsc1_checksum::sealed_frame(&ours_tsc1(counter), TSC1_SA, TSC1_DA, counter)
        })
    });
    g.bench_function("dbc-codegen", |b| {
        b.iter(|| peer_tsc1_sealed(black_box(1500.0), black_box(5u8)))
    });
    g.finish();

    let mut g = c.benchmark_group("agsc_encode");
    g.bench_function("ours", |b| {
        b.iter(|| {
            Agsc {
                commanded_curvature: v(black_box(-12.25)),
                curvature_cmd_status: Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER,
            }
            .encode()
        })
    });
    g.bench_function("dbc-codegen", |b| {
        b.iter(|| {
            peer::Agsc::new(
                black_box(-12.25),
                peer::AgscCurvatureCmdStatus::IntendedToSteer,
            )
            .map(|m| *m.raw())
        })
    });
    g.finish();

    let pb = position_bytes();
    let mut g = c.benchmark_group("position_rapid_decode");
    g.bench_function("ours", |b| {
        b.iter(|| PositionRapid::decode(black_box(&pb[..])))
    });
    g.bench_function("dbc-codegen", |b| {
        b.iter(|| peer_position(black_box(&pb[..])))
    });
    g.finish();

    let t = etc2_bytes();
    let mut g = c.benchmark_group("etc2_decode");
    g.bench_function("ours", |b| b.iter(|| Etc2::decode(black_box(&t[..]))));
    g.bench_function("dbc-codegen", |b| b.iter(|| peer_etc2(black_box(&t[..]))));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
