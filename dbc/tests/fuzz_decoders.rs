//! Fuzzing the CAN contract's decoders (issue 7): every generated `decode` / `from_frame`, the
//! generic decoder, `Message::from_frame`, and the candump parser, with arbitrary input.
//! Properties: total (no panic), decode -> encode -> decode is the identity where the value
//! re-encodes, the generic and typed decoders agree on what decodes, and a parsed candump
//! record formats and parses back to the same frame.
//!
//! Case count: `FUZZ_CASES` (default 2000); a long run:
//! `FUZZ_CASES=2000000 cargo test --release -p dbc --test fuzz_decoders`.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use dbc::Frame;
use dbc::candump::{format_record, parse_log, parse_record};
use dbc::decoder;
use dbc::messages::*;
use proptest::prelude::*;

fn cases() -> u32 {
    std::env::var("FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(2000)
}

macro_rules! each_decoder {
    ($data:expr, $frame:expr, $($t:ty),*) => {{
        $(
            let _ = <$t>::from_frame($frame);
            if let Ok(m) = <$t>::decode($data) {
                if let Ok(bytes) = m.encode() {
                    // `encode` fills 8 bytes; the message is its DLC long.
                    let again = <$t>::decode(&bytes[..<$t>::DEF.len]).unwrap();
                    prop_assert_eq!(again, m, "{} decode/encode/decode", stringify!($t));
                }
            }
        )*
    }};
}

fn frame() -> impl Strategy<Value = Frame> {
    (
        any::<u32>(),
        prop::collection::vec(any::<u8>(), 0..=8),
        any::<bool>(),
        0u8..4,
    )
        .prop_map(|(id, data, std, pick)| {
            // Bias towards the PGNs of tractor.dbc with random priority, addresses, length.
            let id = if pick == 0 {
                id
            } else {
                let def = MESSAGES[(id as usize) % MESSAGES.len()];
                let pgn = if pick == 1 && (def.pgn >> 8) & 0xFF < 240 {
                    (def.pgn & 0x3FF00) | ((id >> 8) & 0xFF) // PDU1: random destination
                } else {
                    def.pgn & 0x3FFFF
                };
                (id & 0x1C00_00FF) | (pgn << 8)
            };
            if std {
                Frame::standard(id & 0x7FF, &data).unwrap()
            } else {
                Frame::extended(id & 0x1FFF_FFFF, &data).unwrap()
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: cases(), ..ProptestConfig::default() })]

    /// Every typed decoder, on arbitrary payloads (also longer than a classic frame).
    #[test]
    fn typed_decoders(data in prop::collection::vec(any::<u8>(), 0..=16), f in frame()) {
        each_decoder!(&data, &f, Tsc1, Eec1, Tc1, Etc2, Agsc, Agmi, Wbsd, Gbsd, PositionRapid,
            CogSogRapid, VesselHeading, AddressClaimed, Request, BenchSync);
    }

    /// The generic decoder and the message enum agree on which frames decode.
    #[test]
    fn generic_decoder(f in frame()) {
        let g = decoder::decode(&f);
        let m = Message::from_frame(&f);
        prop_assert_eq!(g.is_ok(), m.is_ok(), "{:?}: {:?} vs {:?}", f, g.as_ref().err(), m.as_ref().err());
        if let Ok(d) = g {
            for s in &d.signals {
                prop_assert!(d.get(s.def.name).is_some());
            }
        }
    }

    /// Arbitrary text lines to the candump parser.
    #[test]
    fn candump_arbitrary(line in "\\PC{0,80}") {
        if let Ok(r) = parse_record(1, &line) {
            round_trip(&r);
        }
        let _ = parse_log(&line);
    }

    /// Lines close to `candump -L`.
    #[test]
    fn candump_near_format(
        secs in "[0-9+-]{0,12}",
        frac in "[0-9]{0,8}",
        iface in "[a-z0-9]{0,6}",
        id in "[0-9A-Fa-f+-]{0,9}",
        sep in prop_oneof![Just("#"), Just("##"), Just("#R"), Just(""), Just("  ")],
        data in "[0-9A-Fa-f]{0,18}",
    ) {
        let line = format!("({secs}.{frac}) {iface} {id}{sep}{data}");
        if let Ok(r) = parse_record(1, &line) {
            round_trip(&r);
        }
        let two = format!("{line}\n\n{line}\n");
        if let Ok(rs) = parse_log(&two) {
            prop_assert_eq!(rs.len(), 2);
        }
    }

    /// Every frame formats and parses back identically.
    #[test]
    fn candump_frames(f in frame(), micros in 0u64..4_000_000_000_000_000) {
        let t = micros as f64 / 1e6;
        let line = format_record(t, "vcan0", &f);
        let r = parse_record(1, &line).unwrap();
        prop_assert_eq!(r.frame, f);
        prop_assert_eq!(format_record(r.time_s, &r.iface, &r.frame), line);
    }
}

fn round_trip(r: &dbc::candump::LogRecord) {
    let line = format_record(r.time_s, &r.iface, &r.frame);
    let back = parse_record(1, &line).unwrap();
    assert_eq!(back.frame, r.frame);
    assert_eq!(back.iface, r.iface);
}
