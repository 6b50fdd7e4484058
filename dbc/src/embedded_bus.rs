//! The in-process bus with SocketCAN's semantics: every frame one endpoint transmits is seen by
//! every other endpoint, in order (like vcan with loopback on and `recv_own_msgs` off). An
//! endpoint may ask for its own frames back as well ([`EmbeddedEndpoint::set_receive_own`], like
//! `CAN_RAW_RECV_OWN_MSGS`), and a test may make an endpoint's frames vanish after they were
//! accepted ([`EmbeddedEndpoint::set_vanish`]: the "accepted but never delivered" fault).
//!
//! Receive queues are bounded like a socket's receive buffer: when an endpoint falls behind,
//! its oldest frames are dropped and counted, never grown without bound.

use crate::bus::{Bus, BusError};
use crate::frame::Frame;
use std::collections::VecDeque;
use std::sync::{Arc, Mutex};

/// Default per-endpoint receive queue length (frames).
pub const DEFAULT_QUEUE: usize = 4096;

/// Which frames of an endpoint are accepted but never delivered (nor echoed).
pub type VanishFilter = fn(&Frame) -> bool;

#[derive(Debug, Default)]
struct Shared {
    queues: Vec<VecDeque<Frame>>,
    dropped: Vec<u64>,
    receive_own: Vec<bool>,
    vanish: Vec<Option<VanishFilter>>,
    vanished: Vec<u64>,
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

    fn add_endpoint(s: &mut Shared) -> usize {
        s.queues.push(VecDeque::new());
        s.dropped.push(0);
        s.receive_own.push(false);
        s.vanish.push(None);
        s.vanished.push(0);
        s.queues.len() - 1
    }

    /// A new endpoint (a socket bound to this bus).
    pub fn endpoint(&self) -> EmbeddedEndpoint {
        let index = match self.shared.lock() {
            Ok(mut s) => Self::add_endpoint(&mut s),
            Err(poisoned) => Self::add_endpoint(&mut poisoned.into_inner()),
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

    /// Receive this endpoint's own frames too, in bus order (SocketCAN `CAN_RAW_RECV_OWN_MSGS`):
    /// the echo that confirms a frame reached the bus.
    pub fn set_receive_own(&mut self, on: bool) {
        if let Ok(mut s) = self.shared.lock()
            && let Some(r) = s.receive_own.get_mut(self.index)
        {
            *r = on;
        }
    }

    /// Frames matching `filter` are accepted by `transmit` (it returns `Ok`) but reach nobody,
    /// not even this endpoint's echo: a transmit path that loses frames silently. `None` heals it.
    pub fn set_vanish(&mut self, filter: Option<VanishFilter>) {
        if let Ok(mut s) = self.shared.lock()
            && let Some(v) = s.vanish.get_mut(self.index)
        {
            *v = filter;
        }
    }

    /// Frames accepted but made to vanish so far.
    pub fn vanished(&self) -> u64 {
        self.shared
            .lock()
            .map(|s| s.vanished.get(self.index).copied().unwrap_or(0))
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
            receive_own,
            vanish,
            vanished,
            ..
        } = &mut *s;
        if vanish
            .get(self.index)
            .copied()
            .flatten()
            .is_some_and(|f| f(frame))
        {
            if let Some(v) = vanished.get_mut(self.index) {
                *v += 1;
            }
            return Ok(());
        }
        let own = receive_own.get(self.index).copied().unwrap_or(false);
        for (i, q) in queues.iter_mut().enumerate() {
            if i == self.index && !own {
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
    fn own_frames_come_back_only_when_asked_and_vanished_frames_reach_nobody() {
        let bus = EmbeddedBus::new();
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        a.transmit(&Frame::extended(1, &[]).unwrap()).unwrap();
        assert_eq!(a.receive().unwrap(), None);
        a.set_receive_own(true);
        a.transmit(&Frame::extended(2, &[]).unwrap()).unwrap();
        assert_eq!(a.receive().unwrap().map(|f| f.id()), Some(2));
        a.set_vanish(Some(|f: &Frame| f.id() == 3));
        a.transmit(&Frame::extended(3, &[]).unwrap()).unwrap();
        a.transmit(&Frame::extended(4, &[]).unwrap()).unwrap();
        assert_eq!(a.vanished(), 1);
        assert_eq!(a.receive().unwrap().map(|f| f.id()), Some(4));
        assert_eq!(a.receive().unwrap(), None);
        let ids: Vec<u32> = std::iter::from_fn(|| b.receive().unwrap())
            .map(|f| f.id())
            .collect();
        assert_eq!(ids, vec![1, 2, 4]);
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
