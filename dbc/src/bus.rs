//! The bus trait: as small as embedded-can's (`transmit`, `receive`).
//!
//! The same control loop runs over SocketCAN ([`crate::socketcan_bus::SocketCanBus`]) and over
//! the in-process bus ([`crate::embedded_bus::EmbeddedBus`]).

use crate::frame::Frame;
use thiserror::Error;

/// What a bus can report.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum BusError {
    /// The transmit queue is full (ENOBUFS / EAGAIN): the frame was not sent; retry later.
    #[error("transmit queue full")]
    QueueFull,
    /// The interface is down or gone (ENETDOWN, ENODEV, ENXIO).
    #[error("interface {iface} is down or gone: {detail}")]
    InterfaceDown {
        /// Interface name.
        iface: String,
        /// OS detail.
        detail: String,
    },
    /// The controller reported bus-off.
    #[error("bus-off")]
    BusOff,
    /// An error frame arrived (controller or protocol error); the raw error class bits.
    #[error("CAN error frame, class 0x{0:08X}")]
    ErrorFrame(u32),
    /// Any other I/O error.
    #[error("CAN I/O error: {0}")]
    Io(String),
}

/// A CAN bus endpoint. `receive` never blocks: `Ok(None)` means nothing is waiting.
pub trait Bus {
    /// Send one frame.
    fn transmit(&mut self, frame: &Frame) -> Result<(), BusError>;
    /// Take the next received frame, if any.
    fn receive(&mut self) -> Result<Option<Frame>, BusError>;
}
