//! CAN_RAW_FILTER on a real vcan0: a socket with the gateway's receive filters
//! (`gateway::j1939::read_filter`) gets exactly the frames of the PGNs the gateway reads, from any
//! source address, and none of the others (11-bit frames, other PGNs).

#![allow(clippy::panic, clippy::expect_used, clippy::unwrap_used)]

use dbc::Frame;
use dbc::bus::Bus;
use dbc::socketcan_bus::SocketCanBus;
use gateway::j1939::read_filter::{is_read, read_filters};
use std::time::Duration;
use vcan_tests::{IFACE, bus_lock};

#[test]
fn gateway_socket_gets_exactly_what_it_reads() {
    let _bus = bus_lock();
    let mut rx = SocketCanBus::open(IFACE).unwrap();
    rx.set_filters(&read_filters()).unwrap();
    let mut tx = SocketCanBus::open(IFACE).unwrap();
    let f = |id: u32| Frame::extended(id, &[0x11; 8]).unwrap();
    let sent = vec![
        f(0x0CF0_0400),                           // EEC1 from the engine: read
        f(0x0CF0_0427),                           // EEC1 from 0x27: read (wrong source is detected)
        f(0x18FE_EE00),                           // Engine Temperature 1: not read
        Frame::standard(0x0CF, &[1, 2]).unwrap(), // 11-bit: not read
        f(0x18FE_CA00),                           // DM1: not read
        f(0x0CAC_FF13),                           // AGMI: read
        f(0x1CEC_FF00),                           // TP.CM: not read
        f(0x09F8_011C),                           // Position, Rapid Update: read
        f(0x18EE_FF1C),                           // Address Claimed by the GNSS: read
        Frame::extended(0x18EA_8027, &[0xEE, 0xFE, 0x00]).unwrap(), // Request to us: read
        f(0x18EF_8000),                           // proprietary A: not read
        f(0x18FF_F0F9),                           // BenchSync: the marker, read
    ];
    for fr in &sent {
        tx.transmit(fr).unwrap();
    }
    let want: Vec<Frame> = sent.iter().copied().filter(is_read).collect();
    assert_eq!(want.len(), 7);
    let mut got = Vec::new();
    // vcan delivers in order: read until the marker (the bound only guards a broken filter).
    while got.last() != want.last() {
        match rx.receive_timeout(Duration::from_secs(10)).unwrap() {
            Some(fr) => got.push(fr),
            None => break,
        }
    }
    assert_eq!(got, want, "the filtered socket's frames");
    // Nothing else is queued behind the marker.
    assert_eq!(rx.receive().unwrap(), None);
}
