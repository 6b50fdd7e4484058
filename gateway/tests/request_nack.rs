//! Through the `Slave` on the embedded bus: a Request addressed to the gateway for a PGN it
//! does not provide is answered with a J1939-21 NACK (PGN 59392, control byte 1) on the same
//! step; a global Request for it, and a Request for Address Claimed, are not.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

mod common;

use common::{Rig, RigOptions, source};
use dbc::j1939::{GLOBAL, J1939Id, pgn_of};
use dbc::messages::{Acknowledgment, AddressClaimed, Request};
use dbc::signal::Sig;

fn request(from: u8, to: u8, pgn: u32) -> dbc::Frame {
    Request {
        requested_pgn: Sig::Value(f64::from(pgn)),
    }
    .to_frame(from, to)
    .unwrap()
}

fn acks_after(rig: &Rig, t0: f64) -> Vec<dbc::Frame> {
    rig.slave_frames()
        .filter(|s| s.t >= t0 && pgn_of(s.frame.id()) == Acknowledgment::PGN)
        .map(|s| s.frame)
        .collect()
}

#[test]
fn addressed_request_for_a_pgn_we_do_not_send_is_nacked() {
    let mut rig = Rig::new(RigOptions::default());
    rig.run_until(1.0); // the claim of 0x80 stands
    let t0 = rig.t();
    rig.inject(request(0x27, 0x80, 0xFEEE)); // Engine Temperature 1
    rig.run_step();
    let acks = acks_after(&rig, t0);
    assert_eq!(acks.len(), 1, "{acks:?}");
    let nack = acks[0];
    assert_eq!(source(&nack), 0x80);
    let id = J1939Id::from_raw(nack.id());
    assert_eq!((id.destination, id.priority), (Some(GLOBAL), 6));
    let a = Acknowledgment::from_frame(&nack).unwrap();
    assert_eq!(a.control_byte, Sig::Value(1.0));
    assert_eq!(a.address_acknowledged, Sig::Value(f64::from(0x27u8)));
    assert_eq!(a.acknowledged_pgn, Sig::Value(f64::from(0xFEEEu32)));
}

#[test]
fn global_requests_and_address_claim_requests_get_no_nack() {
    let mut rig = Rig::new(RigOptions::default());
    rig.run_until(1.0);
    let t0 = rig.t();
    rig.inject(request(0x27, GLOBAL, 0xFEEE));
    rig.inject(request(0x27, 0x80, AddressClaimed::PGN));
    rig.inject(request(0x27, 0x81, 0xFEEE)); // someone else's
    rig.run_step();
    assert!(acks_after(&rig, t0).is_empty());
    // The address-claim request to us is answered with our claim instead.
    assert!(
        rig.slave_frames()
            .any(|s| s.t >= t0 && pgn_of(s.frame.id()) == AddressClaimed::PGN)
    );
}
