//! Sends of the bench's master processes (master-sim, fleet-sim): a datagram to a gateway that
//! may not listen yet, and a lockstep frame that must not be lost.

use dbc::Frame;
use dbc::bus::{Bus, BusError};
use dbc::socketcan_bus::SocketCanBus;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

/// Tries of [`transmit_insisting`] on a full queue, [`FULL_QUEUE_PAUSE`] apart (0.5 s in all).
pub const FULL_QUEUE_TRIES: u32 = 2000;
/// Pause between two tries on a full queue.
pub const FULL_QUEUE_PAUSE: Duration = Duration::from_micros(250);

/// Send `d` to `to`. Nobody listening there (loopback's ICMP port unreachable: a gateway not
/// started yet, or one that died) is not an error: the master keeps going.
pub fn send_datagram(udp: &UdpSocket, to: SocketAddr, d: &[u8]) -> std::io::Result<()> {
    match udp.send_to(d, to) {
        Ok(_) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Ok(()),
        Err(e) => Err(e),
    }
}

/// Transmit `f`, retrying a full queue [`FULL_QUEUE_TRIES`] times (a lockstep frame must not be
/// lost); then [`BusError::QueueFull`].
pub fn transmit_insisting(bus: &mut SocketCanBus, f: &Frame) -> Result<(), BusError> {
    for _ in 0..FULL_QUEUE_TRIES {
        match bus.transmit(f) {
            Ok(()) => return Ok(()),
            Err(BusError::QueueFull) => std::thread::sleep(FULL_QUEUE_PAUSE),
            Err(e) => return Err(e),
        }
    }
    Err(BusError::QueueFull)
}
