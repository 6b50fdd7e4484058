//! `decoder::decode_in_place` (the specialised decoders, no allocation; what the `decode` tool
//! prints) equals `decoder::decode` (the generic reference) on random frames of every message
//! of tractor.dbc: same message, same identifier fields, bit-identical values, the same text
//! (also through `write_into`, without core::fmt), and the same error for wrong lengths, 11-bit and unknown identifiers.
#![allow(clippy::unwrap_used)]

use dbc::decoder::{MAX_SIGNALS, decode, decode_in_place};
use dbc::messages::MESSAGES;
use dbc::{Frame, Sig};
use proptest::prelude::*;

fn same(a: Sig, b: Sig) -> bool {
    match (a, b) {
        (Sig::Value(x), Sig::Value(y)) => x.to_bits() == y.to_bits(),
        _ => a == b,
    }
}

fn check(frame: &Frame) -> Result<(), TestCaseError> {
    match (decode_in_place(frame), decode(frame)) {
        (Ok(fast), Ok(reference)) => {
            prop_assert_eq!(fast.message.name, reference.message.name);
            prop_assert_eq!(fast.id, reference.id);
            let got: Vec<_> = fast.signals().collect();
            prop_assert_eq!(got.len(), reference.signals.len());
            for (g, w) in got.iter().zip(reference.signals.iter()) {
                prop_assert!(
                    same(g.value, w.value),
                    "{}: {g:?} vs {w:?}",
                    fast.message.name
                );
            }
            prop_assert_eq!(fast.to_string(), reference.to_string());
            // The fast text (no core::fmt) is the Display text.
            let mut text = b"x".to_vec();
            fast.write_into(&mut text);
            let want = fast.to_string();
            prop_assert_eq!(&text[1..], want.as_bytes());
        }
        (Err(a), Err(b)) => prop_assert_eq!(a, b),
        (a, b) => prop_assert!(false, "in place {a:?}, reference {b:?}"),
    }
    Ok(())
}

#[test]
fn every_message_fits_in_place() {
    for m in MESSAGES {
        assert!(m.signals.len() <= MAX_SIGNALS, "{}", m.name);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2048))]

    #[test]
    fn in_place_equals_reference_on_random_frames(
        data in proptest::collection::vec(any::<u8>(), 8),
        ones in any::<u64>(),
        source in any::<u8>(),
        cut in 0usize..=8,
        other_pgn in any::<u32>(),
    ) {
        let mut biased = [0u8; 8];
        for (i, b) in biased.iter_mut().enumerate() {
            *b = data[i] | (ones >> (8 * i)) as u8;
        }
        for m in MESSAGES {
            let id = (m.id & !0xFF) | u32::from(source);
            check(&Frame::extended(id, &data[..m.len]).unwrap())?;
            check(&Frame::extended(id, &biased[..m.len]).unwrap())?;
            check(&Frame::extended(id, &data[..cut]).unwrap())?;
        }
        check(&Frame::extended(other_pgn & 0x1FFF_FFFF, &data).unwrap())?;
        check(&Frame::standard(other_pgn & 0x7FF, &data).unwrap())?;
    }
}
