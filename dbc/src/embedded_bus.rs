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
use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;
use std::sync::{Arc, Mutex};

/// Default per-endpoint receive queue length (frames).
pub const DEFAULT_QUEUE: usize = 4096;

/// Which frames of an endpoint are accepted but never delivered (nor echoed).
pub type VanishFilter = fn(&Frame) -> bool;

/// The bus's queues and counters (behind a [`Cell`]).
#[derive(Debug, Default)]
pub struct BusState {
    queues: Vec<VecDeque<Frame>>,
    dropped: Vec<u64>,
    receive_own: Vec<bool>,
    vanish: Vec<Option<VanishFilter>>,
    vanished: Vec<u64>,
    capacity: usize,
    log: Option<Vec<Frame>>,
}

/// How endpoints share the [`BusState`]: a mutex for endpoints on several threads
/// ([`EmbeddedBus`]), a plain `RefCell` for the single-threaded lockstep runs ([`LocalBus`]: no
/// lock taken per frame).
pub trait Cell: Clone + std::fmt::Debug {
    /// A new cell.
    fn new_cell(state: BusState) -> Self;
    /// Run `f` on the state (an error if the cell is poisoned or already borrowed).
    fn with<R>(&self, f: impl FnOnce(&mut BusState) -> R) -> Result<R, BusError>;
}

impl Cell for Arc<Mutex<BusState>> {
    fn new_cell(state: BusState) -> Self {
        Arc::new(Mutex::new(state))
    }
    fn with<R>(&self, f: impl FnOnce(&mut BusState) -> R) -> Result<R, BusError> {
        match self.lock() {
            Ok(mut s) => Ok(f(&mut s)),
            Err(_) => Err(BusError::Io("embedded bus poisoned".into())),
        }
    }
}

impl Cell for Rc<RefCell<BusState>> {
    fn new_cell(state: BusState) -> Self {
        Rc::new(RefCell::new(state))
    }
    fn with<R>(&self, f: impl FnOnce(&mut BusState) -> R) -> Result<R, BusError> {
        match self.try_borrow_mut() {
            Ok(mut s) => Ok(f(&mut s)),
            Err(_) => Err(BusError::Io("local bus borrowed re-entrantly".into())),
        }
    }
}

/// A bus shared by several endpoints in one process, generic over how they share it.
#[derive(Debug, Clone)]
pub struct BusOf<C: Cell> {
    shared: C,
}

/// One endpoint of a [`BusOf`].
#[derive(Debug)]
pub struct EndpointOf<C: Cell> {
    shared: C,
    index: usize,
}

/// The in-process bus for endpoints on several threads (a mutex per frame).
pub type EmbeddedBus = BusOf<Arc<Mutex<BusState>>>;
/// An endpoint of an [`EmbeddedBus`].
pub type EmbeddedEndpoint = EndpointOf<Arc<Mutex<BusState>>>;
/// The in-process bus of a single-threaded lockstep run: the same semantics, no lock.
pub type LocalBus = BusOf<Rc<RefCell<BusState>>>;
/// An endpoint of a [`LocalBus`].
pub type LocalEndpoint = EndpointOf<Rc<RefCell<BusState>>>;

impl<C: Cell> Default for BusOf<C> {
    fn default() -> Self {
        Self::new()
    }
}

impl<C: Cell> BusOf<C> {
    /// A new bus with the default receive queue length.
    pub fn new() -> Self {
        Self::with_capacity(DEFAULT_QUEUE)
    }

    /// A new bus whose endpoints queue at most `capacity` frames each.
    pub fn with_capacity(capacity: usize) -> Self {
        Self {
            shared: C::new_cell(BusState {
                capacity: capacity.max(1),
                ..BusState::default()
            }),
        }
    }

    /// Record every frame transmitted from now on (a bus-side capture, like candump).
    pub fn start_capture(&self) {
        let _ = self.shared.with(|s| s.log = Some(Vec::new()));
    }

    /// Take the capture so far.
    pub fn take_capture(&self) -> Vec<Frame> {
        self.shared
            .with(|s| s.log.as_mut().map(std::mem::take).unwrap_or_default())
            .unwrap_or_default()
    }

    /// A new endpoint (a socket bound to this bus).
    pub fn endpoint(&self) -> EndpointOf<C> {
        // Never fails: a poisoned or busy cell only happens during a panic elsewhere.
        let index = self
            .shared
            .with(|s| {
                s.queues.push(VecDeque::new());
                s.dropped.push(0);
                s.receive_own.push(false);
                s.vanish.push(None);
                s.vanished.push(0);
                s.queues.len() - 1
            })
            .unwrap_or(usize::MAX);
        EndpointOf {
            shared: self.shared.clone(),
            index,
        }
    }
}

impl<C: Cell> EndpointOf<C> {
    /// Frames this endpoint lost because its queue was full.
    pub fn dropped(&self) -> u64 {
        self.shared
            .with(|s| s.dropped.get(self.index).copied().unwrap_or(0))
            .unwrap_or(0)
    }

    /// Receive this endpoint's own frames too, in bus order (SocketCAN `CAN_RAW_RECV_OWN_MSGS`):
    /// the echo that confirms a frame reached the bus.
    pub fn set_receive_own(&mut self, on: bool) {
        let _ = self.shared.with(|s| {
            if let Some(r) = s.receive_own.get_mut(self.index) {
                *r = on;
            }
        });
    }

    /// Frames matching `filter` are accepted by `transmit` (it returns `Ok`) but reach nobody,
    /// not even this endpoint's echo: a transmit path that loses frames silently. `None` heals it.
    pub fn set_vanish(&mut self, filter: Option<VanishFilter>) {
        let _ = self.shared.with(|s| {
            if let Some(v) = s.vanish.get_mut(self.index) {
                *v = filter;
            }
        });
    }

    /// Frames accepted but made to vanish so far.
    pub fn vanished(&self) -> u64 {
        self.shared
            .with(|s| s.vanished.get(self.index).copied().unwrap_or(0))
            .unwrap_or(0)
    }
}

impl BusState {
    fn transmit(&mut self, index: usize, frame: &Frame) {
        let cap = self.capacity;
        if self
            .vanish
            .get(index)
            .copied()
            .flatten()
            .is_some_and(|f| f(frame))
        {
            if let Some(v) = self.vanished.get_mut(index) {
                *v += 1;
            }
            return;
        }
        let own = self.receive_own.get(index).copied().unwrap_or(false);
        for (i, q) in self.queues.iter_mut().enumerate() {
            if i == index && !own {
                continue;
            }
            if q.len() >= cap {
                q.pop_front();
                if let Some(d) = self.dropped.get_mut(i) {
                    *d += 1;
                }
            }
            q.push_back(*frame);
        }
        if let Some(l) = self.log.as_mut() {
            l.push(*frame);
        }
    }
}

impl<C: Cell> Bus for EndpointOf<C> {
    fn transmit(&mut self, frame: &Frame) -> Result<(), BusError> {
        self.shared.with(|s| s.transmit(self.index, frame))
    }

    fn receive(&mut self) -> Result<Option<Frame>, BusError> {
        self.shared
            .with(|s| s.queues.get_mut(self.index).and_then(VecDeque::pop_front))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The same behaviour on the lock-free local bus.
    #[test]
    fn the_local_bus_behaves_as_the_threaded_one() {
        let bus = LocalBus::with_capacity(3);
        let mut a = bus.endpoint();
        let mut b = bus.endpoint();
        bus.start_capture();
        for i in 0..5u32 {
            a.transmit(&Frame::extended(i, &[]).unwrap()).unwrap();
        }
        assert_eq!(a.receive().unwrap(), None);
        assert_eq!(b.dropped(), 2);
        let ids: Vec<u32> = std::iter::from_fn(|| b.receive().unwrap())
            .map(|f| f.id())
            .collect();
        assert_eq!(ids, vec![2, 3, 4]);
        a.set_receive_own(true);
        a.set_vanish(Some(|f: &Frame| f.id() == 7));
        a.transmit(&Frame::extended(7, &[]).unwrap()).unwrap();
        a.transmit(&Frame::extended(8, &[]).unwrap()).unwrap();
        assert_eq!(a.vanished(), 1);
        assert_eq!(a.receive().unwrap().map(|f| f.id()), Some(8));
        assert_eq!(b.receive().unwrap().map(|f| f.id()), Some(8));
        assert_eq!(bus.take_capture().len(), 6);
    }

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
