//! The in-process bus with SocketCAN's semantics: every frame one endpoint transmits is seen by
//! every other endpoint, in order (like vcan with loopback on and `recv_own_msgs` off).
//!
//! Receive queues are bounded like a socket's receive buffer: when an endpoint falls behind,
//! its oldest frames are dropped and counted, never grown without bound.

use crate::bus::{Bus, BusError};
use crate::frame::Frame;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

/// Default per-endpoint receive queue length (frames).
pub const DEFAULT_QUEUE: usize = 4096;

#[derive(Debug, Default)]
struct Shared {
    queues: Vec<VecDeque<Frame>>,
    dropped: Vec<u64>,
    capacity: usize,
    log: Option<Vec<Frame>>,
}

/// A bus shared by several endpoints in one process.
#[derive(Debug, Clone)]
pub struct EmbeddedBus {
    shared: Arc<Mutex<Shared>>,
}

/// One endpoint of an [`EmbeddedBus`].
#[derive(Debug)]
pub struct EmbeddedEndpoint {
    shared: Arc<Mutex<Shared>>,
    index: usize,
}

impl Default for EmbeddedBus {
    fn default() -> Self {
        Self::new()
    }
}

impl EmbeddedBus {
    /// A new bus with the default receive queue length.
    pub fn new() -> Self {
        Self::with_capacity(DEFAULT_QUEUE)
    }

    /// A new bus whose endpoints queue at most `capacity` frames each.
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            shared: Arc::new(Mutex::new(Shared {
                capacity: capacity.max(1),
                ..Shared::default()
            })),
        }
    }

    /// Record every frame transmitted from now on (a bus-side capture, like candump).
    pub fn start_capture(&self) {
        if let Ok(mut s) = self.shared.lock() {
            s.log = Some(Vec::new());
        }
    }

    /// Take the capture so far.
    pub fn take_capture(&self) -> Vec<Frame> {
        match self.shared.lock() {
            Ok(mut s) => s.log.as_mut().map(std::mem::take).unwrap_or_default(),
            Err(_) => Vec::new(),
        }
    }

    /// A new endpoint (a socket bound to this bus).
    pub fn endpoint(&self) -> EmbeddedEndpoint {
        let index = match self.shared.lock() {
            Ok(mut s) => {
                s.queues.push(VecDeque::new());
                s.dropped.push(0);
                s.queues.len() - 1
            }
            Err(poisoned) => {
                let mut s = poisoned.into_inner();
                s.queues.push(VecDeque::new());
                s.dropped.push(0);
                s.queues.len() - 1
            }
        };
        EmbeddedEndpoint {
            shared: Arc::clone(&self.shared),
            index,
        }
    }
}

impl EmbeddedEndpoint {
    /// Frames this endpoint lost because its queue was full.
    pub fn dropped(&self) -> u64 {
        self.shared
            .lock()
            .map(|s| s.dropped.get(self.index).copied().unwrap_or(0))
            .unwrap_or(0)
    }
}

impl Bus for EmbeddedEndpoint {
    fn transmit(&mut self, frame: &Frame) -> Result<(), BusError> {
        let mut s = self
            .shared
            .lock()
            .map_err(|_| BusError::Io("embedded bus poisoned".into()))?;
        let cap = s.capacity;
        let Shared {
            queues,
            dropped,
            log,
            ..
        } = &mut *s;
        for (i, q) in queues.iter_mut().enumerate() {
            if i == self.index {
                continue;
            }
            if q.len() >= cap {
                q.pop_front();
                if let Some(d) = dropped.get_mut(i) {
                    *d += 1;
                }
            }
            q.push_back(*frame);
        }
        if let Some(l) = log.as_mut() {
            l.push(*frame);
        }
        Ok(())
    }

    fn receive(&mut self) -> Result<Option<Frame>, BusError> {
        let mut s = self
            .shared
            .lock()
            .map_err(|_| BusError::Io("embedded bus poisoned".into()))?;
        Ok(s.queues.get_mut(self.index).and_then(VecDeque::pop_front))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_other_endpoint_sees_every_frame_in_order() {
        let bus = EmbeddedBus::new();
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        let mut c = bus.endpoint();
        for i in 0..5u8 {
            a.transmit(&Frame::extended(0x100 + u32::from(i), &[i]).unwrap())
                .unwrap();
        }
        b.transmit(&Frame::extended(0x200, &[9]).unwrap()).unwrap();
        assert_eq!(a.receive().unwrap().map(|f| f.id()), Some(0x200));
        assert_eq!(a.receive().unwrap(), None);
        let ids: Vec<u32> = std::iter::from_fn(|| c.receive().unwrap())
            .map(|f| f.id())
            .collect();
        assert_eq!(ids, vec![0x100, 0x101, 0x102, 0x103, 0x104, 0x200]);
        let ids_b: Vec<u32> = std::iter::from_fn(|| b.receive().unwrap())
            .map(|f| f.id())
            .collect();
        assert_eq!(ids_b, vec![0x100, 0x101, 0x102, 0x103, 0x104]);
    }

    #[test]
    fn a_slow_endpoint_loses_its_oldest_frames_and_counts_them() {
        let bus = EmbeddedBus::with_capacity(3);
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        for i in 0..5u32 {
            a.transmit(&Frame::extended(i, &[]).unwrap()).unwrap();
        }
        assert_eq!(b.dropped(), 2);
        let ids: Vec<u32> = std::iter::from_fn(|| b.receive().unwrap())
            .map(|f| f.id())
            .collect();
        assert_eq!(ids, vec![2, 3, 4]);
    }
}
