//! `dbc::candump::parse_line` against socketcan's `dump` module, the reference it replaces: on
//! the same lines both accept or both refuse, and what they read is the same frame (issue #12).
//! Inputs: every frame kind candump writes (data, remote, error, FD, with and without `-x`),
//! and the same lines mutated character by character. The one documented deviation: a fifth
//! field, which socketcan ignores and we refuse.
#![cfg(target_os = "linux")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

use dbc::candump::{CANFD_FDF, Direction, DumpFrame, DumpRecord, format_dump_record, parse_line};
use proptest::prelude::*;
use socketcan::dump::{Direction as RefDirection, Reader};
use socketcan::{CanAnyFrame, EmbeddedFrame, Frame as _};

/// What socketcan reads from `line`, in our types (FD data padded and FDF set, as it stores
/// them).
fn reference(line: &str) -> Option<DumpRecord> {
    let mut r = Reader::from_reader(line.as_bytes());
    let rec = r.next_record().ok()??;
    let frame = match rec.frame {
        CanAnyFrame::Normal(d) => DumpFrame::Data(if d.is_extended() {
            dbc::Frame::extended(d.raw_id(), d.data()).unwrap()
        } else {
            dbc::Frame::standard(d.raw_id(), d.data()).unwrap()
        }),
        CanAnyFrame::Remote(f) => DumpFrame::Remote {
            id: f.raw_id(),
            extended: f.is_extended(),
            dlc: u8::try_from(f.dlc()).unwrap(),
        },
        CanAnyFrame::Error(e) => DumpFrame::Error {
            class: e.error_bits(),
            data: e.data().try_into().unwrap(),
        },
        CanAnyFrame::Fd(f) => DumpFrame::Fd {
            id: f.raw_id(),
            extended: f.is_extended(),
            // The nibble socketcan stores (`flags()` drops the unnamed bit 0x8; its own
            // candump rendering keeps it).
            flags: {
                let text = format!("{f:X}");
                let nibble = text.split("##").nth(1).and_then(|r| r.get(..1)).unwrap();
                u8::from_str_radix(nibble, 16).unwrap() | (f.flags().bits() & 0xF0)
            },
            data: f.data().to_vec(),
        },
    };
    Some(DumpRecord {
        t_us: rec.t_us,
        iface: rec.device,
        frame,
        direction: rec.direction.map(|d| match d {
            RefDirection::Received => Direction::Rx,
            RefDirection::Transmitted => Direction::Tx,
        }),
    })
}

/// Ours, stored the way socketcan stores it (FD: FDF set, data padded to a valid FD length).
fn ours(line: &str) -> Option<DumpRecord> {
    let mut rec = parse_line(1, line).ok()?;
    if let DumpFrame::Fd { flags, data, .. } = &mut rec.frame {
        *flags |= CANFD_FDF;
        let valid = [0usize, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64];
        let len = valid
            .iter()
            .copied()
            .find(|v| *v >= data.len())
            .unwrap_or(64);
        data.resize(len, 0);
    }
    Some(rec)
}

fn assert_equal(line: &str) -> Result<(), TestCaseError> {
    let (a, b) = (ours(line), reference(line));
    let fifth_field = line.trim().split(' ').count() > 4;
    if fifth_field && a.is_none() {
        return Ok(()); // the documented deviation
    }
    prop_assert_eq!(a, b, "line {:?}", line);
    Ok(())
}

fn arb_frame() -> impl Strategy<Value = DumpFrame> {
    let id = (any::<bool>(), any::<u32>()).prop_map(|(ext, raw)| {
        if ext {
            (raw & 0x1FFF_FFFF, true)
        } else {
            (raw & 0x7FF, false)
        }
    });
    prop_oneof![
        (id.clone(), prop::collection::vec(any::<u8>(), 0..=8)).prop_map(|((id, ext), d)| {
            DumpFrame::Data(if ext {
                dbc::Frame::extended(id, &d).unwrap()
            } else {
                dbc::Frame::standard(id, &d).unwrap()
            })
        }),
        (id.clone(), 0u8..=8).prop_map(|((id, extended), dlc)| DumpFrame::Remote {
            id,
            extended,
            dlc
        }),
        (any::<u32>(), any::<[u8; 8]>()).prop_map(|(c, data)| DumpFrame::Error {
            class: c & 0x1FFF_FFFF,
            data
        }),
        (
            id,
            0u8..16,
            prop::sample::select(vec![0usize, 3, 8, 12, 16, 20, 24, 32, 48, 64])
        )
            .prop_flat_map(|((id, extended), flags, n)| {
                prop::collection::vec(any::<u8>(), n).prop_map(move |data| DumpFrame::Fd {
                    id,
                    extended,
                    flags,
                    data,
                })
            }),
    ]
}

fn arb_line() -> impl Strategy<Value = String> {
    (
        any::<u64>().prop_map(|t| t % 10_000_000_000_000_000),
        prop::sample::select(vec!["vcan0", "can0", "slcan12"]),
        arb_frame(),
        prop::option::of(any::<bool>()),
    )
        .prop_map(|(t_us, iface, frame, dir)| {
            format_dump_record(&DumpRecord {
                t_us,
                iface: iface.to_string(),
                frame,
                direction: dir.map(|tx| if tx { Direction::Tx } else { Direction::Rx }),
            })
        })
}

/// Characters that make near-miss lines: the grammar's own, and a few that are not.
const ALPHABET: &[char] = &[
    '0', '1', '7', '8', '9', 'A', 'F', 'a', 'f', 'G', 'R', 'r', 'T', 't', 'x', '#', '.', '(', ')',
    ' ', '+', '-', '_', '\t', 'é',
];

proptest! {
    #![proptest_config(ProptestConfig::with_cases(4000))]

    #[test]
    fn every_line_candump_writes_reads_the_same(line in arb_line()) {
        // Both accept our own rendering, and read the same frame.
        prop_assert!(ours(&line).is_some(), "ours refused {:?}", line);
        assert_equal(&line)?;
        // And we write back exactly the line we read.
        let back = format_dump_record(&parse_line(1, &line).unwrap());
        prop_assert_eq!(back, line);
    }

    #[test]
    fn mutated_lines_are_accepted_or_refused_alike(
        line in arb_line(),
        edits in prop::collection::vec((any::<prop::sample::Index>(), 0u8..3, prop::sample::select(ALPHABET.to_vec())), 1..4),
    ) {
        let mut chars: Vec<char> = line.chars().collect();
        for (at, op, c) in edits {
            let i = at.index(chars.len() + 1);
            match op {
                0 if i < chars.len() => { chars.remove(i); }
                1 if i < chars.len() => chars[i] = c,
                _ => chars.insert(i.min(chars.len()), c),
            }
        }
        let mutated: String = chars.into_iter().collect();
        assert_equal(&mutated)?;
    }
}

#[test]
fn hand_picked_lines_agree() {
    for line in [
        "(1735270496.916858) can0 110#00112233",
        "(1735270588.936508) can0 120##500112233445566778899AABB",
        "(1735279041.257318) can1 104#R",
        "(1735279048.349278) can1 110#R4",
        "(1469439874.299654) can1 104#",
        "(1785099856.242430) can1 20000004#000C000000000000",
        "(1785099856.242430) can1 20000004#000C000000000000 R",
        "(1785099856.242430) can1 20000040# T",
        "(1.000000) vcan0 18EAFF80#00EE00 t",
        "(1.000000) vcan0 18eaff80#00ee00",
        "(1.00000) vcan0 18EAFF80#00EE00",
        "(1.000000) vcan0 800#01",
        "(1.000000) vcan0 123#R9",
        "(1.000000) vcan0 123#1122334455667788_E",
        "(+1.000000) vcan0 +23#",
        "(1.000000)  vcan0 123#",
        "  (1.000000) vcan0 123#  ",
    ] {
        assert_equal(line).unwrap();
    }
}
