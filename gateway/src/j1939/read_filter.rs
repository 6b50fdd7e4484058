//! What the gateway reads from CAN, as kernel receive filters (`CAN_RAW_FILTER`): the kernel
//! drops every other frame before it reaches the gateway's socket, so a busy bus (an
//! implement's ISOBUS traffic, diagnostics) costs the gateway no wake-ups. Filtered by PGN
//! only, never by source address: a feedback PGN from the wrong source must still arrive to be
//! detected (`Intake::WrongSource`). Error frames pass regardless (their own error mask).

use crate::feedback::FeedbackKind;
use dbc::MESSAGES;
use dbc::messages::{AddressClaimed, BenchSync, Request};
use dbc::raw_filter::RawFilter;

/// The DBC node that is the gateway: the senders of commands whose echoes confirm them.
pub const GATEWAY_NODE: &str = "Gateway";

/// Every PGN the gateway reads, without duplicates: the feedback messages, its own messages
/// (their echoes are the transmit confirmation; its claims and requests are network
/// management the claimer sees), every node's Address Claimed and Request, and the bench
/// clock of lockstep runs.
pub fn read_pgns() -> Vec<u32> {
    // Both command profiles' feedback: Machine Selected Speed (PGN 61474) too, so that one
    // filter set serves `j1939-direct` and `isobus-tecu`.
    let mut pgns: Vec<u32> = FeedbackKind::ALL
        .iter()
        .chain(&[FeedbackKind::MachineSpeed])
        .map(|k| k.def().pgn)
        .collect();
    pgns.extend(
        MESSAGES
            .iter()
            .filter(|m| m.sender == GATEWAY_NODE)
            .map(|m| m.pgn),
    );
    pgns.extend([AddressClaimed::PGN, Request::PGN, BenchSync::PGN]);
    let mut unique = Vec::with_capacity(pgns.len());
    for p in pgns {
        if !unique.contains(&p) {
            unique.push(p);
        }
    }
    unique
}

/// The filters for [`read_pgns`].
pub fn read_filters() -> Vec<RawFilter> {
    read_pgns().into_iter().map(RawFilter::pgn).collect()
}

/// Whether the kernel hands `frame` to the gateway.
pub fn is_read(frame: &dbc::Frame) -> bool {
    read_filters().iter().any(|f| f.passes(frame))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use dbc::Frame;

    #[test]
    fn exactly_the_pgns_the_gateway_reads() {
        let mut got = read_pgns();
        got.sort_unstable();
        // TSC1 0, TC1 256, AGMI 44032, AGSC 44288, Acknowledgment 59392, Request 59904,
        // Address Claimed 60928, EEC1 61444, ETC2 61445, MSS 61474, MSSC 64835 (echo),
        // WBSD 65096, GBSD 65097, BenchSync 65520, Vessel Heading 127250, Position Rapid
        // 129025, COG & SOG 129026.
        assert_eq!(
            got,
            vec![
                0, 256, 44032, 44288, 59392, 59904, 60928, 61444, 61445, 61474, 64835, 65096,
                65097, 65520, 127_250, 129_025, 129_026
            ]
        );
    }

    #[test]
    fn every_feedback_frame_from_any_source_passes_and_others_do_not() {
        for m in MESSAGES {
            for sa in [0x00u8, 0x1C, 0x80, 0xFE] {
                let id = (m.id & !0xFF) | u32::from(sa);
                let f = Frame::extended(id, &vec![0xFF; m.len]).unwrap();
                assert!(is_read(&f), "{} from 0x{sa:02X}", m.name);
            }
        }
        // Not read: Engine Temperature 1 (PGN 65262), DM1 (65226), TP.CM (60416), a
        // proprietary A (61184) and an 11-bit frame.
        for id in [0x18FE_EE00, 0x18FE_CA00, 0x1CEC_FF00, 0x18EF_8000] {
            assert!(!is_read(&Frame::extended(id, &[0; 8]).unwrap()), "{id:X}");
        }
        assert!(!is_read(&Frame::standard(0x0CF, &[0; 8]).unwrap()));
    }

    #[test]
    fn what_the_filter_drops_the_slave_ignores() {
        // Every PGN the feedback intake takes is in the filter (none would be lost).
        for pgn in 0..=0x3FFFF_u32 {
            if FeedbackKind::of_pgn(pgn).is_some() {
                assert!(
                    read_pgns().contains(&pgn),
                    "feedback PGN {pgn} filtered out"
                );
            }
        }
    }
}
