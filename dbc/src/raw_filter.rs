//! Receive filters in the kernel's form (`struct can_filter` of linux/can.h, set with
//! `CAN_RAW_FILTER`): a frame passes when `(can_id & mask) == (id & mask)` for any filter.
//! Built here without socketcan, so the set can be unit-tested on any platform.

use crate::frame::Frame;

/// `CAN_EFF_FLAG`: the identifier word of a 29-bit frame.
pub const CAN_EFF_FLAG: u32 = 0x8000_0000;
/// `CAN_RTR_FLAG`: a remote frame.
pub const CAN_RTR_FLAG: u32 = 0x4000_0000;
/// Identifier bits of a PDU1 PGN (extended data page, data page, PDU format): J1939-21.
pub const PDU1_PGN_MASK: u32 = 0x03FF_0000;
/// Identifier bits of a PDU2 PGN (also the PDU specific / group extension byte).
pub const PDU2_PGN_MASK: u32 = 0x03FF_FF00;

/// One `struct can_filter`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RawFilter {
    /// `can_id`, with `CAN_EFF_FLAG`.
    pub id: u32,
    /// `can_mask`.
    pub mask: u32,
}

impl RawFilter {
    /// Every 29-bit data frame of parameter group `pgn`, from any source and (PDU1) to any
    /// destination; no 11-bit and no remote frames.
    pub fn pgn(pgn: u32) -> Self {
        let pf = (pgn >> 8) & 0xFF;
        let bits = if pf < 240 {
            PDU1_PGN_MASK
        } else {
            PDU2_PGN_MASK
        };
        Self {
            id: CAN_EFF_FLAG | ((pgn << 8) & bits),
            mask: CAN_EFF_FLAG | CAN_RTR_FLAG | bits,
        }
    }

    /// Whether the kernel would pass `frame` (a data frame) through this filter.
    pub fn passes(&self, frame: &Frame) -> bool {
        let word = frame.id() | if frame.is_extended() { CAN_EFF_FLAG } else { 0 };
        (word & self.mask) == (self.id & self.mask)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn pgn_filters_ignore_addresses_and_priority() {
        let eec1 = RawFilter::pgn(61444); // PDU2 0xF004
        assert_eq!((eec1.id, eec1.mask), (0x80F0_0400, 0xC3FF_FF00));
        for id in [0x0CF0_0400, 0x18F0_0427, 0x0CF0_04FE] {
            assert!(
                eec1.passes(&Frame::extended(id, &[0; 8]).unwrap()),
                "{id:X}"
            );
        }
        // Another group extension, another PGN; an 11-bit frame with the same low bits.
        assert!(!eec1.passes(&Frame::extended(0x0CF0_0500, &[0; 8]).unwrap()));
        assert!(!eec1.passes(&Frame::standard(0x400, &[0; 8]).unwrap()));
        let tsc1 = RawFilter::pgn(0); // PDU1: any destination
        assert!(tsc1.passes(&Frame::extended(0x0C00_0080, &[0; 8]).unwrap()));
        assert!(tsc1.passes(&Frame::extended(0x0C00_2780, &[0; 8]).unwrap()));
        assert!(!tsc1.passes(&Frame::extended(0x0C01_0080, &[0; 8]).unwrap()));
        // NMEA 2000 PGN 129025 (data page 1).
        let pos = RawFilter::pgn(129_025);
        assert!(pos.passes(&Frame::extended(0x09F8_011C, &[0; 8]).unwrap()));
        assert!(!pos.passes(&Frame::extended(0x08F8_011C, &[0; 8]).unwrap()));
    }
}
