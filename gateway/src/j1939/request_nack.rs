//! J1939-21 §5.4.4 Acknowledgment (PGN 59392): the gateway's NACK for a Request (PGN 59904)
//! addressed to it for a parameter group it does not provide. A Request to global gets no NACK
//! (J1939-21: no negative answers to global requests), nor does one while we hold no address.

use dbc::Frame;
use dbc::j1939::{GLOBAL, J1939Id, pgn_of};
use dbc::messages::{Acknowledgment, AddressClaimed, Request};
use dbc::signal::Sig;

/// PGNs the gateway sends on request: Address Claimed (J1939-81, answered by the claimer).
pub const PROVIDED_ON_REQUEST: &[u32] = &[AddressClaimed::PGN];

/// Acknowledgment control byte 1: negative acknowledgment (J1939-21 Table 8).
pub const CONTROL_NACK: u8 = 1;

/// The NACK to send (from `our_address`, to global) for `frame`, if it is a Request to
/// `our_address` for a PGN not in [`PROVIDED_ON_REQUEST`]. Malformed requests get none.
pub fn nack_for(frame: &Frame, our_address: Option<u8>) -> Option<Frame> {
    let ours = our_address?;
    if !frame.is_extended() || pgn_of(frame.id()) != Request::PGN {
        return None;
    }
    let id = J1939Id::from_raw(frame.id());
    if id.destination != Some(ours) || ours == GLOBAL {
        return None;
    }
    let requested = Request::from_frame(frame).ok()?.requested_pgn.value()?;
    if PROVIDED_ON_REQUEST
        .iter()
        .any(|p| f64::from(*p) == requested)
    {
        return None;
    }
    Acknowledgment {
        control_byte: Sig::Value(f64::from(CONTROL_NACK)),
        group_function_value: Sig::Value(255.0),
        address_acknowledged: Sig::Value(f64::from(id.source)),
        acknowledged_pgn: Sig::Value(requested),
    }
    .to_frame(ours, GLOBAL)
    .ok()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn request(source: u8, destination: u8, pgn: u32) -> Frame {
        Request {
            requested_pgn: Sig::Value(f64::from(pgn)),
        }
        .to_frame(source, destination)
        .unwrap()
    }

    #[test]
    fn nack_for_a_pgn_we_do_not_provide() {
        // The engine (0x00) asks us (0x80) for Engine Temperature 1, PGN 65262 (0xFEEE).
        let nack = nack_for(&request(0x00, 0x80, 0xFEEE), Some(0x80)).unwrap();
        // Priority 6, PGN 0xE800 to global (0xFF), from 0x80.
        assert_eq!(nack.id(), 0x18E8_FF80);
        // Control 1 (NACK), group function 0xFF, reserved 0xFF 0xFF, requester 0x00, PGN LE.
        assert_eq!(
            nack.data(),
            &[0x01, 0xFF, 0xFF, 0xFF, 0x00, 0xEE, 0xFE, 0x00]
        );
        let ack = Acknowledgment::from_frame(&nack).unwrap();
        assert_eq!(ack.acknowledged_pgn, Sig::Value(65262.0));
        // A PDU1 PGN (TSC1, PGN 0) asked of us: NACKed with PGN 0.
        let n0 = nack_for(&request(0x27, 0x80, 0), Some(0x80)).unwrap();
        assert_eq!(n0.data(), &[0x01, 0xFF, 0xFF, 0xFF, 0x27, 0, 0, 0]);
    }

    #[test]
    fn no_nack_where_j1939_wants_none() {
        // To global, to another node, for Address Claimed (answered by the claimer), while we
        // have no address, and a malformed request (2 bytes).
        assert!(nack_for(&request(0x00, GLOBAL, 0xFEEE), Some(0x80)).is_none());
        assert!(nack_for(&request(0x00, 0x81, 0xFEEE), Some(0x80)).is_none());
        assert!(nack_for(&request(0x00, 0x80, AddressClaimed::PGN), Some(0x80)).is_none());
        assert!(nack_for(&request(0x00, 0x80, 0xFEEE), None).is_none());
        let short = Frame::extended(0x18EA_8000, &[0xEE, 0xFE]).unwrap();
        assert!(nack_for(&short, Some(0x80)).is_none());
        // Not a request at all.
        let eec1 = Frame::extended(0x0CF0_0400, &[0; 8]).unwrap();
        assert!(nack_for(&eec1, Some(0x80)).is_none());
    }
}
