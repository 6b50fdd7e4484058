//! Golden bytes for the messages that had round-trip tests only (issue #17): each payload is
//! written here by hand from its standard's scaling (NMEA 2000 1e-7 deg and 1e-4 rad, J1939
//! 0.001 m/s and 0.25 km^-1 with offset -8032, J1939-81 NAME layout), decoded to the physical
//! values, and encoded back to the same bytes. A symmetric scaling or byte-order error in both
//! plant and gateway fails here. (TSC1, EEC1, TC1, ETC2 and AGSC: `codec.rs`; with these,
//! every message of tractor.dbc has golden bytes.)
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use dbc::Sig;
use dbc::messages::*;

fn v(x: f64) -> Sig {
    Sig::Value(x)
}

/// `value` equals `want` within half a bit of `lsb`.
fn close(s: Sig, want: f64, lsb: f64) {
    match s {
        Sig::Value(x) => assert!((x - want).abs() <= lsb / 2.0 + 1e-12, "{x} vs {want}"),
        other => panic!("{other:?}, wanted {want}"),
    }
}

#[test]
fn golden_position_rapid_129025() {
    // Latitude 52.1234567 deg / 1e-7 = 521234567 = 0x1F116887 (LE 87 68 11 1F); longitude
    // -1.2345678 deg / 1e-7 = -12345678 = 0xFF439EB2 two's complement (LE B2 9E 43 FF).
    let bytes = [0x87, 0x68, 0x11, 0x1F, 0xB2, 0x9E, 0x43, 0xFF];
    let m = PositionRapid::decode(&bytes).unwrap();
    close(m.latitude, 52.123_456_7, 1e-7);
    close(m.longitude, -1.234_567_8, 1e-7);
    assert_eq!(m.encode().unwrap(), bytes);
    let f = m.to_frame(0x1C, 0xFF).unwrap();
    assert_eq!(f.id(), 0x09F8_011C);
    let built = PositionRapid {
        latitude: v(52.123_456_7),
        longitude: v(-1.234_567_8),
    };
    assert_eq!(built.encode().unwrap(), bytes);
}

#[test]
fn golden_cog_sog_rapid_129026() {
    // SID 7; COG reference 0 (true) in bits 0-1 of byte 2, bits 2-7 reserved = 1 -> 0xFC;
    // COG 3.0 rad / 1e-4 = 30000 = 0x7530; SOG 1.23 m/s / 0.01 = 123 = 0x007B; reserved FF FF.
    let bytes = [0x07, 0xFC, 0x30, 0x75, 0x7B, 0x00, 0xFF, 0xFF];
    let m = CogSogRapid::decode(&bytes).unwrap();
    close(m.cog, 3.0, 1e-4);
    close(m.sog, 1.23, 0.01);
    assert_eq!(m.encode().unwrap(), bytes);
    assert_eq!(m.to_frame(0x1C, 0xFF).unwrap().id(), 0x09F8_021C);
}

#[test]
fn golden_vessel_heading_127250() {
    // SID 7; heading 1.2345 rad -> 12345 = 0x3039; deviation -0.1 rad -> -1000 = 0xFC18;
    // variation 0.05 rad -> 500 = 0x01F4; reference 0 (true), reserved bits 1 -> 0xFC.
    let bytes = [0x07, 0x39, 0x30, 0x18, 0xFC, 0xF4, 0x01, 0xFC];
    let m = VesselHeading::decode(&bytes).unwrap();
    close(m.heading, 1.2345, 1e-4);
    close(m.deviation, -0.1, 1e-4);
    close(m.variation, 0.05, 1e-4);
    assert_eq!(m.encode().unwrap(), bytes);
    assert_eq!(m.to_frame(0x1C, 0xFF).unwrap().id(), 0x09F1_121C);
}

#[test]
fn golden_wheel_based_speed_65096() {
    // 1.234 m/s / 0.001 = 1234 = 0x04D2; distance 100.5 m / 0.001 = 100500 = 0x00018894;
    // max time of tractor power n/a 0xFF; byte 8: direction 01 (forward), key switch, start/stop
    // and operator direction n/a (11) -> 0xFD. Reverse: 0xFC.
    let bytes = [0xD2, 0x04, 0x94, 0x88, 0x01, 0x00, 0xFF, 0xFD];
    let m = Wbsd::decode(&bytes).unwrap();
    close(m.wheel_based_speed, 1.234, 0.001);
    close(m.wheel_based_distance, 100.5, 0.001);
    assert_eq!(m.machine_direction, Wbsd::MACHINE_DIRECTION_FORWARD);
    assert_eq!(m.encode().unwrap(), bytes);
    let mut rev = bytes;
    rev[7] = 0xFC;
    assert_eq!(
        Wbsd::decode(&rev).unwrap().machine_direction,
        Wbsd::MACHINE_DIRECTION_REVERSE
    );
    assert_eq!(m.to_frame(0x03, 0xFF).unwrap().id(), 0x0CFE_4803);
}

#[test]
fn golden_ground_based_speed_65097() {
    // 0.5 m/s -> 500 = 0x01F4; distance 12.345 m -> 12345 = 0x00003039; byte 7 reserved;
    // byte 8: direction 01 (forward), reserved 1 -> 0xFD.
    let bytes = [0xF4, 0x01, 0x39, 0x30, 0x00, 0x00, 0xFF, 0xFD];
    let m = Gbsd::decode(&bytes).unwrap();
    close(m.ground_based_speed, 0.5, 0.001);
    close(m.ground_based_distance, 12.345, 0.001);
    assert_eq!(m.encode().unwrap(), bytes);
    assert_eq!(m.to_frame(0x1C, 0xFF).unwrap().id(), 0x0CFE_491C);
}

#[test]
fn golden_guidance_machine_info_44032() {
    // Estimated curvature -5 km^-1 -> (-5 + 8032) / 0.25 = 32108 = 0x7D6C; byte 3: lockout 00
    // (not active), readiness 01 (ready), input position 11, reset 11 -> 0xF4; byte 4: bits 0-4
    // reserved 1, limit status 000 (not limited) -> 0x1F; exit reason and remote switch n/a.
    let bytes = [0x6C, 0x7D, 0xF4, 0x1F, 0xFF, 0xFF, 0xFF, 0xFF];
    let m = Agmi::decode(&bytes).unwrap();
    close(m.estimated_curvature, -5.0, 0.25);
    assert_eq!(m.steering_readiness, Agmi::STEERING_READINESS_READY);
    assert_eq!(
        m.guidance_limit_status,
        Agmi::GUIDANCE_LIMIT_STATUS_NOT_LIMITED
    );
    assert_eq!(m.encode().unwrap(), bytes);
    assert_eq!(m.to_frame(0x13, 0xFF).unwrap().id(), 0x0CAC_FF13);
}

#[test]
fn golden_address_claimed_60928() {
    // NAME (J1939-81): identity 0x12345, manufacturer 0x123 << 21, ECU instance 1 << 32,
    // function instance 2 << 35, function 0x80 << 40, vehicle system 1 << 49, industry group
    // 2 << 60, arbitrary address capable << 63 = 0xA002_8011_2461_2345, little-endian.
    let bytes = [0x45, 0x23, 0x61, 0x24, 0x11, 0x80, 0x02, 0xA0];
    let m = AddressClaimed::decode(&bytes).unwrap();
    assert_eq!(m.identity_number, v(f64::from(0x12345)));
    assert_eq!(m.manufacturer_code, v(f64::from(0x123)));
    assert_eq!(m.ecu_instance, v(1.0));
    assert_eq!(m.function_instance, v(2.0));
    assert_eq!(m.function, v(128.0));
    assert_eq!(m.vehicle_system, v(1.0));
    assert_eq!(m.industry_group, v(2.0));
    assert_eq!(m.arbitrary_address_capable, v(1.0));
    assert_eq!(m.encode().unwrap(), bytes);
    let name = dbc::address_claim::Name::from_u64(u64::from_le_bytes(bytes));
    assert_eq!(name.to_u64(), 0xA002_8011_2461_2345);
    assert_eq!(m.to_frame(0x80, 0xFF).unwrap().id(), 0x18EE_FF80);
}

#[test]
fn golden_request_59904() {
    // Requested PGN 60928 = 0x00EE00, 3 bytes little-endian.
    let bytes = [0x00, 0xEE, 0x00];
    let m = Request::decode(&bytes).unwrap();
    assert_eq!(m.requested_pgn, v(60928.0));
    assert_eq!(&m.encode().unwrap()[..3], &bytes);
    let f = m.to_frame(0x80, 0xFF).unwrap();
    assert_eq!(f.id(), 0x18EA_FF80);
    assert_eq!(f.data(), &bytes);
}

#[test]
fn golden_bench_sync_65520() {
    // Kind 1 (PlantDone), step 1234 = 0x000004D2, datagrams 2 = 0x0002, byte 8 unused.
    let bytes = [0x01, 0xD2, 0x04, 0x00, 0x00, 0x02, 0x00, 0xFF];
    let m = BenchSync::decode(&bytes).unwrap();
    assert_eq!(m.step, v(1234.0));
    assert_eq!(m.datagrams_sent, v(2.0));
    assert_eq!(m.encode().unwrap(), bytes);
    assert_eq!(m.to_frame(0xF9, 0xFF).unwrap().id(), 0x18FF_F0F9);
}

/// Every signal of every message at its limits, exactly (the property tests rarely sample
/// there): min and max encode and decode back, up to half a step beyond is rounded in, more
/// than half a step beyond is rejected.
#[test]
fn every_signal_at_its_limits() {
    use dbc::DbcError;
    use dbc::codec::{decode_signal, encode_message};
    let mut checked = 0;
    for msg in MESSAGES {
        for (i, def) in msg.signals.iter().enumerate() {
            let step = def.factor.abs();
            let encode = |x: f64| {
                let mut sigs = vec![Sig::NotAvailable; msg.signals.len()];
                sigs[i] = Sig::Value(x);
                encode_message(msg, &sigs)
            };
            for x in [
                def.min,
                def.max,
                def.min - 0.49 * step,
                def.max + 0.49 * step,
            ] {
                let data =
                    encode(x).unwrap_or_else(|e| panic!("{}.{} {x}: {e}", msg.name, def.name));
                if let Sig::Value(back) = decode_signal(msg, def, &data[..msg.len]) {
                    let want = x.clamp(def.min, def.max);
                    assert!(
                        (back - want).abs() <= step / 2.0 + 1e-9 * want.abs().max(1.0),
                        "{}.{}: {x} -> {back}",
                        msg.name,
                        def.name
                    );
                }
                checked += 1;
            }
            for x in [def.min - 0.51 * step, def.max + 0.51 * step] {
                assert!(
                    matches!(encode(x), Err(DbcError::OutOfRange { .. })),
                    "{}.{}: {x} not rejected",
                    msg.name,
                    def.name
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 300, "{checked}");
}

#[test]
fn golden_machine_selected_speed_command_64835() {
    // ISO 11783-7 MSSC: set point 1.5 m/s / 0.001 = 1500 = 0x05DC (LE DC 05); limit 2.0 m/s ->
    // 2000 = 0x07D0 (LE D0 07); bytes 5-7 unused (FF); byte 8: direction 01 (forward) in bits
    // 0-1, bits 2-7 unused 1 -> 0xFD. Priority 3, PDU2 0xFD43, from the gateway 0x80.
    let bytes = [0xDC, 0x05, 0xD0, 0x07, 0xFF, 0xFF, 0xFF, 0xFD];
    let m = Mssc::decode(&bytes).unwrap();
    close(m.speed_setpoint_cmd, 1.5, 0.001);
    close(m.speed_setpoint_limit, 2.0, 0.001);
    assert_eq!(m.direction_cmd, v(1.0));
    assert_eq!(m.encode().unwrap(), bytes);
    assert_eq!(m.to_frame(0x80, 0xFF).unwrap().id(), 0x0CFD_4380);
    let built = Mssc {
        speed_setpoint_cmd: v(1.5),
        speed_setpoint_limit: v(2.0),
        direction_cmd: v(1.0),
    };
    assert_eq!(built.encode().unwrap(), bytes);
}

#[test]
fn golden_machine_selected_speed_61474() {
    // ISO 11783-7 MSS: speed 1.234 m/s / 0.001 = 1234 = 0x04D2 (LE D2 04); distance 123.456 m
    // / 0.001 = 123456 = 0x0001E240 (LE 40 E2 01 00); byte 7: exit/reason code 3 in bits 0-5,
    // bits 6-7 reserved 1 -> 0xC3; byte 8: direction 01 (forward) bits 0-1, speed source 001
    // (ground-based) bits 2-4, limit status 010 bits 5-7 -> 0b010_001_01 = 0x45. From the
    // tractor ECU 0xF0, priority 3, PDU2 0xF022.
    let bytes = [0xD2, 0x04, 0x40, 0xE2, 0x01, 0x00, 0xC3, 0x45];
    let m = Mss::decode(&bytes).unwrap();
    close(m.machine_selected_speed, 1.234, 0.001);
    close(m.machine_selected_distance, 123.456, 0.001);
    assert_eq!(m.exit_reason_code, v(3.0));
    assert_eq!(m.direction, v(1.0));
    assert_eq!(m.speed_source, v(1.0));
    assert_eq!(m.limit_status, v(2.0));
    assert_eq!(m.encode().unwrap(), bytes);
    assert_eq!(m.to_frame(0xF0, 0xFF).unwrap().id(), 0x0CF0_22F0);
}

#[test]
fn golden_acknowledgment_59392() {
    // J1939-21 NACK: control byte 1; group function value FF; bytes 3-4 reserved FF FF;
    // address acknowledged 0x25 (the requester); PGN 65262 = 0x00FEEE (LE EE FE 00).
    // Priority 6, PDU1 0xE8 to global, from the gateway 0x80.
    let bytes = [0x01, 0xFF, 0xFF, 0xFF, 0x25, 0xEE, 0xFE, 0x00];
    let m = Acknowledgment::decode(&bytes).unwrap();
    assert_eq!(m.control_byte, v(1.0));
    assert_eq!(m.group_function_value, v(255.0));
    assert_eq!(m.address_acknowledged, v(37.0));
    assert_eq!(m.acknowledged_pgn, v(65262.0));
    assert_eq!(m.encode().unwrap(), bytes);
    assert_eq!(m.to_frame(0x80, 0xFF).unwrap().id(), 0x18E8_FF80);
}
