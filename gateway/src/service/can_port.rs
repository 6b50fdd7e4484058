//! The CAN interface of the realtime service: one raw socket shared by a reader thread
//! (blocking reads with the kernel's receive time stamp, reopening with backoff when the
//! interface goes down) and the control thread (non-blocking writes).

use dbc::Frame;
use dbc::bus::BusError;
use dbc::socketcan_bus::{classify_io, from_socketcan, set_raw_filters, to_socketcan};
use socketcan::{CanSocket, Socket, SocketOptions};
use std::io;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// What the reader thread reports.
#[derive(Debug)]
pub enum CanEvent {
    /// A data frame and its receive time (kernel stamp, UNIX s).
    Frame { frame: Frame, at_s: f64 },
    /// An error frame or a socket error.
    Error(BusError),
    /// The interface was opened again after it went down.
    Reopened,
}

/// First and longest wait before reopening.
const REOPEN_FIRST: Duration = Duration::from_millis(100);
const REOPEN_MAX: Duration = Duration::from_secs(2);
/// How long a blocking read waits before it looks at the stop flag.
const READ_TIMEOUT: Duration = Duration::from_millis(50);

/// The shared socket (absent while the interface is down).
#[derive(Debug)]
pub struct CanPort {
    iface: String,
    socket: Mutex<Option<Arc<CanSocket>>>,
    stop: AtomicBool,
}

fn open(iface: &str) -> Result<CanSocket, BusError> {
    let s = CanSocket::open(iface).map_err(|e| classify_io(iface, &e))?;
    s.set_error_filter_accept_all()
        .map_err(|e| classify_io(iface, &e))?;
    // The kernel delivers only what the gateway reads (gateway::j1939::read_filter).
    set_raw_filters(&s, &gateway::j1939::read_filter::read_filters())
        .map_err(|e| classify_io(iface, &e))?;
    s.set_read_timeout(READ_TIMEOUT)
        .map_err(|e| classify_io(iface, &e))?;
    s.set_write_timeout(Duration::from_millis(1))
        .map_err(|e| classify_io(iface, &e))?;
    s.set_recv_timestamp(true)
        .map_err(|e| classify_io(iface, &e))?;
    // Our own frames come back once they are on the bus: the transmit confirmation, and the
    // recorder's `T` lines.
    s.set_recv_own_msgs(true)
        .map_err(|e| classify_io(iface, &e))?;
    Ok(s)
}

fn wall_s(t: SystemTime) -> f64 {
    t.duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

impl CanPort {
    /// Open `iface`; a failure leaves the port down (the reader keeps trying) and is returned
    /// so that the caller can report it.
    pub fn open(iface: &str) -> (Arc<Self>, Option<BusError>) {
        let (socket, err) = match open(iface) {
            Ok(s) => (Some(Arc::new(s)), None),
            Err(e) => (None, Some(e)),
        };
        let port = Arc::new(Self {
            iface: iface.to_string(),
            socket: Mutex::new(socket),
            stop: AtomicBool::new(false),
        });
        (port, err)
    }

    fn current(&self) -> Option<Arc<CanSocket>> {
        self.socket.lock().ok().and_then(|s| s.clone())
    }

    fn set(&self, s: Option<Arc<CanSocket>>) {
        if let Ok(mut g) = self.socket.lock() {
            *g = s;
        }
    }

    /// Send one frame without blocking; a down interface drops the socket (the reader
    /// reopens it).
    pub fn write(&self, frame: &Frame) -> Result<(), BusError> {
        let Some(s) = self.current() else {
            return Err(BusError::InterfaceDown {
                iface: self.iface.clone(),
                detail: "not open".into(),
            });
        };
        let cf = to_socketcan(frame)?;
        match s.write_frame(&cf) {
            Ok(()) => Ok(()),
            Err(e) if e.kind() == io::ErrorKind::TimedOut => Err(BusError::QueueFull),
            Err(e) => {
                let err = classify_io(&self.iface, &e);
                if matches!(err, BusError::InterfaceDown { .. } | BusError::Io(_)) {
                    self.set(None);
                }
                Err(err)
            }
        }
    }

    /// Ask the reader thread to end.
    pub fn stop(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    /// The reader thread's body: frames and errors into `tx` until stopped or `tx` closes.
    pub fn read_loop(&self, tx: &crossbeam_channel::Sender<CanEvent>) {
        let mut backoff = REOPEN_FIRST;
        while !self.stop.load(Ordering::SeqCst) {
            let Some(s) = self.current() else {
                std::thread::sleep(backoff);
                match open(&self.iface) {
                    Ok(s) => {
                        self.set(Some(Arc::new(s)));
                        backoff = REOPEN_FIRST;
                        if tx.send(CanEvent::Reopened).is_err() {
                            return;
                        }
                    }
                    Err(_) => backoff = (backoff * 2).min(REOPEN_MAX),
                }
                continue;
            };
            let ev = match s.read_frame_with_timestamps() {
                Ok((cf, ts)) => {
                    let at_s = wall_s(ts.socket.unwrap_or_else(SystemTime::now));
                    match from_socketcan(&cf) {
                        Ok(Some(frame)) => CanEvent::Frame { frame, at_s },
                        Ok(None) => continue,
                        Err(e) => CanEvent::Error(e),
                    }
                }
                Err(e)
                    if e.kind() == io::ErrorKind::WouldBlock
                        || e.kind() == io::ErrorKind::TimedOut =>
                {
                    continue;
                }
                Err(e) => {
                    let err = classify_io(&self.iface, &e);
                    if matches!(err, BusError::InterfaceDown { .. } | BusError::Io(_)) {
                        self.set(None);
                    }
                    CanEvent::Error(err)
                }
            };
            if tx.send(ev).is_err() {
                return;
            }
        }
    }
}
