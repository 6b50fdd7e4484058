//! Golden byte vectors (computed by hand from the standards' scaling), property tests for every
//! message of tractor.dbc, and one test per kind of bad input.

use dbc::codec::{decode_signal, encode_message};
use dbc::decoder;
use dbc::messages::*;
use dbc::tsc1_checksum;
use dbc::{DbcError, Frame, MessageDef, Sig};
use proptest::prelude::*;

const NA: Sig = Sig::NotAvailable;

fn v(x: f64) -> Sig {
    Sig::Value(x)
}

#[test]
fn golden_tsc1_with_counter_and_checksum() {
    // Byte 1: mode 01 (speed control), conditions 00, priority 11 (lowest), bits 7-8 unused = 1 -> 0xF1.
    // Bytes 2-3: 1500 rpm / 0.125 = 12000 = 0x2EE0. Byte 4 torque n/a, byte 5 n/a, 6-7 unused.
    // Byte 8: counter 2; checksum over F1 E0 2E FF FF FF FF (1531) + 2 + id bytes 80 00 00 0C (140) = 1673:
    // ((1673>>6)&3) + (1673>>3) + 1673 = 2 + 209 + 1673 = 1884; & 7 = 4 -> 0x42.
    let m = Tsc1 {
        override_ctrl_mode: Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL,
        req_speed_ctrl_cond: v(0.0),
        override_ctrl_mode_priority: Tsc1::OVERRIDE_CTRL_MODE_PRIORITY_LOW,
        req_speed: v(1500.0),
        req_torque: NA,
        transmission_rate: NA,
        control_purpose: NA,
        msg_counter: v(0.0),
        msg_checksum: v(0.0),
    };
    let f = tsc1_checksum::sealed_frame(&m, 0x80, 0x00, 2).unwrap();
    assert_eq!(f.id(), 0x0C00_0080);
    assert_eq!(f.data(), &[0xF1, 0xE0, 0x2E, 0xFF, 0xFF, 0xFF, 0xFF, 0x42]);
    assert_eq!(tsc1_checksum::verify(f.id(), f.data()), Ok(2));
    let back = Tsc1::from_frame(&f).unwrap();
    assert_eq!(back.req_speed, v(1500.0));
    assert_eq!(back.msg_counter, v(2.0));
    assert_eq!(back.msg_checksum, v(4.0));
    assert_eq!(back.req_torque, NA);
}

#[test]
fn golden_eec1() {
    // Actual torque 40 % -> 165 = 0xA5 (offset -125); 1500 rpm -> 0x2EE0 in bytes 4-5; SA of
    // controlling device 0x80 in byte 6; the rest not available.
    let m = Eec1 {
        eng_torque_mode: NA,
        drivers_demand_torque: NA,
        actual_eng_torque: v(40.0),
        eng_speed: v(1500.0),
        src_addr_ctrl_device: v(128.0),
        eng_starter_mode: NA,
        eng_demand_torque: NA,
    };
    let f = m.to_frame(0x00, 0xFF).unwrap();
    assert_eq!(f.id(), 0x0CF0_0400);
    assert_eq!(f.data(), &[0xFF, 0xFF, 0xA5, 0xE0, 0x2E, 0x80, 0xFF, 0xFF]);
    assert_eq!(Eec1::from_frame(&f).unwrap(), m);
}

#[test]
fn golden_tc1() {
    // Gear 3 -> raw 128 (offset -125) in byte 3; shift inhibit 00 (allowed), other requests 11.
    let m = Tc1 {
        gear_shift_inhibit_req: Tc1::GEAR_SHIFT_INHIBIT_REQ_ALLOWED,
        torq_conv_lockup_disable_req: NA,
        disengage_driveline_req: Tc1::DISENGAGE_DRIVELINE_REQ_DONT_CARE,
        reverse_gear_shift_inhibit_req: NA,
        req_percent_clutch_slip: NA,
        req_gear: v(3.0),
    };
    let f = m.to_frame(0x80, 0x03).unwrap();
    assert_eq!(f.id(), 0x0C01_0380);
    assert_eq!(f.data(), &[0xFC, 0xFF, 0x80, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]);
    let neutral = Tc1 {
        req_gear: Tc1::REQ_GEAR_NEUTRAL,
        ..m
    };
    assert_eq!(neutral.encode().unwrap()[2], 125);
    let park = Tc1 {
        req_gear: Tc1::REQ_GEAR_PARK,
        ..m
    };
    let pf = park.to_frame(0x80, 0x03).unwrap();
    assert_eq!(pf.data()[2], 251);
    assert_eq!(Tc1::from_frame(&pf).unwrap().req_gear, Sig::Special(251));
}

#[test]
fn golden_etc2() {
    // Selected gear 3 -> 0x80; ratio 2.500 -> 2500 = 0x09C4; current gear 3.
    let m = Etc2 {
        selected_gear: v(3.0),
        actual_gear_ratio: v(2.5),
        current_gear: v(3.0),
    };
    let f = m.to_frame(0x03, 0xFF).unwrap();
    assert_eq!(f.id(), 0x18F0_0503);
    assert_eq!(f.data(), &[0x80, 0xC4, 0x09, 0x80, 0xFF, 0xFF, 0xFF, 0xFF]);
}

#[test]
fn golden_guidance_command() {
    // +10 km^-1 -> (10 + 8032) / 0.25 = 32168 = 0x7DA8; status 01 intended to steer, rest 1 -> 0xFD.
    let m = Agsc {
        commanded_curvature: v(10.0),
        curvature_cmd_status: Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER,
    };
    let f = m.to_frame(0x80, 0x13).unwrap();
    assert_eq!(f.id(), 0x0CAD_1380);
    assert_eq!(f.data(), &[0xA8, 0x7D, 0xFD, 0xFF, 0xFF, 0xFF, 0xFF, 0xFF]);
    let zero = Agsc {
        commanded_curvature: v(0.0),
        curvature_cmd_status: Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER,
    };
    assert_eq!(&zero.encode().unwrap()[..3], &[0x80, 0x7D, 0xFC]);
}

#[test]
fn scaling_rounds_to_nearest_never_truncates() {
    // 1500.06 rpm is 12000.48 raw -> 12000; 1500.07 is 12000.56 -> 12001.
    let mk = |rpm| Eec1 {
        eng_torque_mode: NA,
        drivers_demand_torque: NA,
        actual_eng_torque: NA,
        eng_speed: v(rpm),
        src_addr_ctrl_device: NA,
        eng_starter_mode: NA,
        eng_demand_torque: NA,
    };
    assert_eq!(&mk(1500.06).encode().unwrap()[3..5], &[0xE0, 0x2E]);
    assert_eq!(&mk(1500.07).encode().unwrap()[3..5], &[0xE1, 0x2E]);
}

#[test]
fn out_of_range_and_non_finite_are_rejected() {
    let mk = |rpm| Eec1 {
        eng_torque_mode: NA,
        drivers_demand_torque: NA,
        actual_eng_torque: NA,
        eng_speed: v(rpm),
        src_addr_ctrl_device: NA,
        eng_starter_mode: NA,
        eng_demand_torque: NA,
    };
    assert!(matches!(
        mk(8100.0).encode(),
        Err(DbcError::OutOfRange {
            signal: "EngSpeed",
            ..
        })
    ));
    assert!(matches!(
        mk(-1.0).encode(),
        Err(DbcError::OutOfRange { .. })
    ));
    assert!(matches!(
        mk(f64::NAN).encode(),
        Err(DbcError::NotFinite { .. })
    ));
    assert!(matches!(
        mk(f64::INFINITY).encode(),
        Err(DbcError::NotFinite { .. })
    ));
    let g = Tc1 {
        gear_shift_inhibit_req: NA,
        torq_conv_lockup_disable_req: NA,
        disengage_driveline_req: NA,
        reverse_gear_shift_inhibit_req: NA,
        req_percent_clutch_slip: NA,
        req_gear: Sig::Special(240),
    };
    assert!(matches!(
        g.encode(),
        Err(DbcError::UnknownSpecial { raw: 240, .. })
    ));
}

#[test]
fn wrong_length_and_identifier_are_rejected() {
    let f = Frame::extended(0x0CF0_0400, &[0xFF; 7]).unwrap();
    assert_eq!(
        Eec1::from_frame(&f),
        Err(DbcError::WrongLength {
            message: "EEC1",
            expected: 8,
            got: 7
        })
    );
    let other = Frame::extended(0x18F0_0503, &[0xFF; 8]).unwrap();
    assert!(matches!(
        Eec1::from_frame(&other),
        Err(DbcError::WrongIdentifier {
            got: 61445,
            expected: 61444,
            ..
        })
    ));
    let std = Frame::standard(0x123, &[0; 8]).unwrap();
    assert_eq!(Eec1::from_frame(&std), Err(DbcError::NotExtended(0x123)));
    let unknown = Frame::extended(0x18FE_EE00, &[0; 8]).unwrap();
    assert!(matches!(
        decoder::decode(&unknown),
        Err(DbcError::UnknownPgn { pgn: 0xFEEE, .. })
    ));
    assert!(matches!(
        Message::from_frame(&unknown),
        Err(DbcError::UnknownPgn { .. })
    ));
}

#[test]
fn indicators_are_reported_as_such() {
    // EEC1 engine speed 0xFFxx = not available, 0xFExx = error, 0xFBxx = parameter-specific.
    let mut d = [0xFFu8; 8];
    let f = Frame::extended(Eec1::ID, &d).unwrap();
    assert_eq!(Eec1::from_frame(&f).unwrap().eng_speed, Sig::NotAvailable);
    d[3] = 0x12;
    d[4] = 0xFE;
    let f = Frame::extended(Eec1::ID, &d).unwrap();
    assert_eq!(Eec1::from_frame(&f).unwrap().eng_speed, Sig::Error);
    d[4] = 0xFB;
    let f = Frame::extended(Eec1::ID, &d).unwrap();
    assert_eq!(
        Eec1::from_frame(&f).unwrap().eng_speed,
        Sig::Special(0xFB12)
    );
    // NMEA 2000: latitude 0x7FFFFFFF = not available.
    let mut p = [0u8; 8];
    p[..4].copy_from_slice(&0x7FFF_FFFFu32.to_le_bytes());
    let f = Frame::extended(PositionRapid::ID, &p).unwrap();
    let pos = PositionRapid::from_frame(&f).unwrap();
    assert_eq!(pos.latitude, Sig::NotAvailable);
    assert_eq!(pos.longitude, Sig::Value(0.0));
    // TSC1 counter 0xF = not available.
    let f = Frame::extended(Tsc1::ID, &[0xFF; 8]).unwrap();
    assert_eq!(Tsc1::from_frame(&f).unwrap().msg_counter, Sig::NotAvailable);
}

#[test]
fn generic_decoder_names_every_signal() {
    let m = Agsc {
        commanded_curvature: v(-20.25),
        curvature_cmd_status: Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER,
    };
    let f = m.to_frame(0x81, 0x13).unwrap();
    let d = decoder::decode(&f).unwrap();
    assert_eq!(d.message.name, "AGSC");
    assert_eq!(d.id.source, 0x81);
    assert_eq!(d.get("CommandedCurvature"), Some(v(-20.25)));
    assert_eq!(
        d.to_string(),
        "AGSC SA=0x81 DA=0x13 CommandedCurvature=-20.25 km-1 CurvatureCmdStatus=IntendedToSteer"
    );
}

#[test]
fn tsc1_with_a_wrong_checksum_fails_verification() {
    let m = Tsc1 {
        override_ctrl_mode: Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL,
        req_speed_ctrl_cond: v(0.0),
        override_ctrl_mode_priority: v(3.0),
        req_speed: v(1200.0),
        req_torque: NA,
        transmission_rate: NA,
        control_purpose: NA,
        msg_counter: v(0.0),
        msg_checksum: v(0.0),
    };
    for c in 0..8u8 {
        let f = tsc1_checksum::sealed_frame(&m, 0x80, 0x00, c).unwrap();
        assert_eq!(tsc1_checksum::verify(f.id(), f.data()), Ok(c));
        let mut d = f.data().to_vec();
        d[1] ^= 0x01;
        assert!(
            tsc1_checksum::verify(f.id(), &d).is_err(),
            "flipped bit passed with counter {c}"
        );
    }
}

fn raw_step_value(def: &'static dbc::SignalDef, frac: f64) -> Option<f64> {
    // A physical value inside the declared range that is not a table-named indicator.
    let x = def.min + (def.max - def.min) * frac;
    let raw = ((x - def.offset) / def.factor).round();
    let named_ind = def
        .values
        .iter()
        .any(|(r, n)| *r as f64 == raw && (*n == "Error" || *n == "NotAvailable"));
    if named_ind { None } else { Some(x) }
}

fn check_round_trip(msg: &'static MessageDef, fracs: &[f64]) -> Result<(), TestCaseError> {
    let mut sigs = Vec::new();
    let mut expect = Vec::new();
    for (def, f) in msg.signals.iter().zip(fracs.iter().cycle()) {
        match raw_step_value(def, *f) {
            Some(x) => {
                sigs.push(Sig::Value(x));
                expect.push(Some(x));
            }
            None => {
                sigs.push(Sig::NotAvailable);
                expect.push(None);
            }
        }
    }
    let data = encode_message(msg, &sigs).map_err(|e| TestCaseError::fail(e.to_string()))?;
    for (i, def) in msg.signals.iter().enumerate() {
        let got = decode_signal(msg, def, &data[..msg.len]);
        match expect[i] {
            Some(x) => {
                let back = got.value().ok_or_else(|| {
                    TestCaseError::fail(format!("{}.{} gave {got:?}", msg.name, def.name))
                })?;
                prop_assert!(
                    (back - x).abs() <= def.factor.abs() / 2.0 + 1e-9 * x.abs().max(1.0),
                    "{}.{}: {x} -> {back}",
                    msg.name,
                    def.name
                );
            }
            None => prop_assert_eq!(got, Sig::NotAvailable),
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn every_message_round_trips_within_half_a_step(fracs in proptest::collection::vec(0.0f64..=1.0, 12)) {
        for msg in MESSAGES {
            check_round_trip(msg, &fracs)?;
        }
    }

    #[test]
    fn arbitrary_frames_never_panic_the_decoders(id in 0u32..0x2000_0000, data in proptest::collection::vec(any::<u8>(), 0..=8)) {
        let f = Frame::extended(id, &data).unwrap();
        let _ = decoder::decode(&f);
        let _ = Message::from_frame(&f);
        for msg in MESSAGES {
            // Force each message's PGN onto the frame so every decoder sees arbitrary bytes.
            let forced = Frame::extended((msg.id & !0xFF) | (id & 0xFF), &data).unwrap();
            if let Ok(d) = decoder::decode(&forced) {
                prop_assert_eq!(d.signals.len(), msg.signals.len());
                let _ = d.to_string();
            }
            let _ = Message::from_frame(&forced);
        }
    }

    #[test]
    fn arbitrary_physical_values_are_encoded_or_rejected_never_wrapped(x in proptest::num::f64::ANY) {
        for msg in MESSAGES {
            for (i, def) in msg.signals.iter().enumerate() {
                let mut sigs = vec![Sig::NotAvailable; msg.signals.len()];
                sigs[i] = Sig::Value(x);
                match encode_message(msg, &sigs) {
                    Ok(data) => {
                        prop_assert!(x.is_finite());
                        prop_assert!(x >= def.min - def.factor.abs() && x <= def.max + def.factor.abs());
                        let _ = decode_signal(msg, def, &data[..msg.len]);
                    }
                    Err(DbcError::OutOfRange { .. }) => prop_assert!(x < def.min || x > def.max),
                    Err(DbcError::NotFinite { .. }) => prop_assert!(!x.is_finite()),
                    Err(e) => prop_assert!(false, "unexpected {e}"),
                }
            }
        }
    }
}
