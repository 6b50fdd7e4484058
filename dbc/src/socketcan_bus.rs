//! The bus trait over a real SocketCAN interface (vcan0, can0, slcan0), non-blocking.
//!
//! Error frames are enabled and surface as [`BusError::ErrorFrame`] / [`BusError::BusOff`];
//! ENOBUFS is reported as [`BusError::QueueFull`] (never spun on); a downed or removed
//! interface as [`BusError::InterfaceDown`].

use crate::bus::{Bus, BusError};
use crate::frame::Frame;
use crate::raw_filter::RawFilter;
use socketcan::{
    CanFilter, CanFrame, CanSocket, EmbeddedFrame, ExtendedId, Frame as _, Id, Socket,
    SocketOptions, StandardId,
};
use std::io;

/// SocketCAN's error-class bit for bus-off (linux/can/error.h CAN_ERR_BUSOFF).
pub const CAN_ERR_BUSOFF: u32 = 0x0000_0040;

/// Convert our frame into the socketcan crate's.
pub fn to_socketcan(frame: &Frame) -> Result<CanFrame, BusError> {
    let id: Id = if frame.is_extended() {
        ExtendedId::new(frame.id())
            .map(Id::Extended)
            .ok_or_else(|| BusError::Io(format!("bad extended id 0x{:X}", frame.id())))?
    } else {
        let sid = u16::try_from(frame.id())
            .map_err(|_| BusError::Io(format!("bad standard id 0x{:X}", frame.id())))?;
        StandardId::new(sid)
            .map(Id::Standard)
            .ok_or_else(|| BusError::Io(format!("bad standard id 0x{:X}", frame.id())))?
    };
    CanFrame::new(id, frame.data()).ok_or_else(|| BusError::Io("frame construction failed".into()))
}

/// Convert a received socketcan frame; error frames become errors, remote frames are ignored.
pub fn from_socketcan(frame: &CanFrame) -> Result<Option<Frame>, BusError> {
    match frame {
        CanFrame::Data(d) => {
            let f = if d.is_extended() {
                Frame::extended(d.raw_id(), d.data())
            } else {
                Frame::standard(d.raw_id(), d.data())
            };
            f.map(Some).map_err(|e| BusError::Io(e.to_string()))
        }
        CanFrame::Remote(_) => Ok(None),
        CanFrame::Error(e) => {
            let bits = e.error_bits();
            if bits & CAN_ERR_BUSOFF != 0 {
                Err(BusError::BusOff)
            } else {
                Err(BusError::ErrorFrame(bits))
            }
        }
    }
}

/// Classify an OS error from a CAN socket.
pub fn classify_io(iface: &str, e: &io::Error) -> BusError {
    match e.raw_os_error() {
        Some(libc::ENOBUFS) | Some(libc::EAGAIN) => BusError::QueueFull,
        Some(libc::ENETDOWN) | Some(libc::ENODEV) | Some(libc::ENXIO) | Some(libc::ENETUNREACH) => {
            BusError::InterfaceDown {
                iface: iface.to_string(),
                detail: e.to_string(),
            }
        }
        _ => BusError::Io(format!("{iface}: {e}")),
    }
}

/// Install receive filters (`CAN_RAW_FILTER`) on `socket`: only frames passing one of them
/// are delivered (error frames pass by their own mask). An empty set delivers every frame.
pub fn set_raw_filters(socket: &CanSocket, filters: &[RawFilter]) -> io::Result<()> {
    if filters.is_empty() {
        return socket.set_filter_accept_all();
    }
    let f: Vec<CanFilter> = filters
        .iter()
        .map(|f| CanFilter::new(f.id, f.mask))
        .collect();
    socket.set_filters(&f)
}

/// A non-blocking raw CAN socket bound to one interface.
#[derive(Debug)]
pub struct SocketCanBus {
    socket: CanSocket,
    iface: String,
}

impl SocketCanBus {
    /// Open `iface` non-blocking, with every error frame class enabled.
    pub fn open(iface: &str) -> Result<Self, BusError> {
        let socket = CanSocket::open(iface).map_err(|e| classify_io(iface, &e))?;
        socket
            .set_nonblocking(true)
            .map_err(|e| classify_io(iface, &e))?;
        socket
            .set_error_filter_accept_all()
            .map_err(|e| classify_io(iface, &e))?;
        Ok(Self {
            socket,
            iface: iface.to_string(),
        })
    }

    /// Receive our own frames back once they are on the bus (`CAN_RAW_RECV_OWN_MSGS`): the
    /// echo that confirms a transmission.
    pub fn set_receive_own(&self, on: bool) -> Result<(), BusError> {
        self.socket
            .set_recv_own_msgs(on)
            .map_err(|e| classify_io(&self.iface, &e))
    }

    /// Deliver only frames passing one of `filters` (`CAN_RAW_FILTER`); empty: all frames.
    pub fn set_filters(&self, filters: &[RawFilter]) -> Result<(), BusError> {
        set_raw_filters(&self.socket, filters).map_err(|e| classify_io(&self.iface, &e))
    }

    /// The interface name.
    pub fn iface(&self) -> &str {
        &self.iface
    }

    /// Block until a frame arrives or `timeout` passes (used by bench tools, not in control code).
    pub fn receive_timeout(
        &mut self,
        timeout: std::time::Duration,
    ) -> Result<Option<Frame>, BusError> {
        match self.socket.read_frame_timeout(timeout) {
            Ok(f) => from_socketcan(&f),
            Err(e)
                if e.kind() == io::ErrorKind::WouldBlock || e.kind() == io::ErrorKind::TimedOut =>
            {
                Ok(None)
            }
            Err(e) => Err(classify_io(&self.iface, &e)),
        }
    }
}

/// The socket, for `poll(2)` over several buses (a bench clock driving one bus per slave).
impl std::os::fd::AsFd for SocketCanBus {
    fn as_fd(&self) -> std::os::fd::BorrowedFd<'_> {
        std::os::fd::AsFd::as_fd(&self.socket)
    }
}

impl Bus for SocketCanBus {
    fn transmit(&mut self, frame: &Frame) -> Result<(), BusError> {
        let f = to_socketcan(frame)?;
        self.socket
            .write_frame(&f)
            .map_err(|e| classify_io(&self.iface, &e))
    }

    fn receive(&mut self) -> Result<Option<Frame>, BusError> {
        loop {
            match self.socket.read_frame() {
                Ok(f) => match from_socketcan(&f)? {
                    Some(frame) => return Ok(Some(frame)),
                    None => continue,
                },
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(None),
                Err(e) => return Err(classify_io(&self.iface, &e)),
            }
        }
    }
}
