//! The gateway as a lockstep node (see `dbc::bench_sync`): the control period of step N runs
//! once the plant has finished step N and the master's datagrams up to the tick have arrived.
//! Datagrams are buffered and applied at that point, in arrival order, so that the UDP and CAN
//! paths cannot race. The same code runs on vcan0 and on the embedded bus.

use crate::link::{Datagram, MAX_DATAGRAM_LEN};
use crate::slave::{ControlTrace, Slave};
use dbc::Frame;
use dbc::bench_sync::Sync;
use std::collections::VecDeque;

/// Most datagrams buffered between two control periods.
pub const MAX_PENDING_DATAGRAMS: usize = 1024;

/// One row of the gateway's trace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TraceRow {
    /// Step.
    pub step: u32,
    /// Engaged?
    pub engaged: bool,
    /// The control numbers.
    pub trace: ControlTrace,
}

/// The gateway in lockstep.
#[derive(Debug)]
pub struct GatewayNode {
    slave: Slave,
    dt: f64,
    t: f64,
    tick: Option<(u32, u16)>,
    plant_done: Option<u32>,
    datagrams: VecDeque<Vec<u8>>,
    /// Buffers of datagrams already applied, reused for the next ones.
    spare: Vec<Vec<u8>>,
    applied: u64,
    source: u8,
    finished: bool,
    trace: Vec<TraceRow>,
    record: bool,
    replies: Vec<Datagram>,
    deferred: Vec<Frame>,
    /// Send `GatewayDone` as a frame (false: an in-process run asks [`Self::done_step`]).
    sync_frames: bool,
    /// The last step whose control period ran.
    done: Option<u32>,
    /// Broadcast our state `V` at the end of each control period when due (a fleet).
    broadcast_states: bool,
    /// State broadcasts made so far (wrapping), as `GatewayDone` reports them.
    states_sent: u16,
    /// State broadcasts not yet taken by [`Self::drain_states`].
    states: Vec<Datagram>,
}

/// Most answer frames held for the next control period.
const MAX_DEFERRED: usize = 256;

impl GatewayNode {
    /// A node with period `dt`; `source` is the address on its sync frames.
    pub fn new(slave: Slave, dt: f64, source: u8, record: bool) -> Self {
        Self {
            slave,
            dt,
            t: 0.0,
            tick: None,
            plant_done: None,
            datagrams: VecDeque::new(),
            spare: Vec::new(),
            applied: 0,
            source,
            finished: false,
            trace: Vec::new(),
            record,
            replies: Vec::new(),
            deferred: Vec::new(),
            sync_frames: true,
            done: None,
            broadcast_states: false,
            states_sent: 0,
            states: Vec::new(),
        }
    }

    /// Whether the node sends `GatewayDone` on the bus (the default, as on vcan0). An
    /// in-process run turns it off and passes the sync as events ([`Self::on_tick`],
    /// [`Self::on_plant_done`], [`Self::done_step`]): nothing is encoded that never goes
    /// on a real bus.
    pub fn set_sync_frames(&mut self, on: bool) {
        self.sync_frames = on;
    }

    /// Make the state broadcast `V` part of the control period (a fleet, issue 13): when due
    /// it is made right after the period, counted in `GatewayDone`, and handed out by
    /// [`Self::drain_states`], so the bench clock knows how many to wait for and the same
    /// step's state reaches the others on vcan as in process.
    pub fn set_state_broadcast(&mut self, on: bool) {
        self.broadcast_states = on;
    }

    /// State broadcasts made since the last call (drained; the buffer is kept).
    pub fn drain_states(&mut self) -> std::vec::Drain<'_, Datagram> {
        self.states.drain(..)
    }

    /// State broadcasts made so far (wrapping), as the last `GatewayDone` reported them.
    pub fn states_sent(&self) -> u16 {
        self.states_sent
    }

    /// The last step whose control period has run.
    pub fn done_step(&self) -> Option<u32> {
        self.done
    }

    /// Room for `steps` more trace rows (a run of known length then allocates nothing per
    /// step).
    pub fn reserve(&mut self, steps: usize) {
        if self.record {
            self.trace.reserve(steps);
        }
    }

    /// The slave.
    pub fn slave(&self) -> &Slave {
        &self.slave
    }

    /// The slave, to stop it (release frames on a signal).
    pub fn slave_mut(&mut self) -> &mut Slave {
        &mut self.slave
    }

    /// Whether `frame` is our own frame back from the bus (a command or claim echo, or our
    /// GatewayDone), so a recorder logs it once.
    pub fn is_own_echo(&self, frame: &Frame) -> bool {
        self.slave.is_own_echo(frame)
            || (matches!(Sync::from_frame(frame), Some(Sync::GatewayDone { .. }))
                && dbc::j1939::J1939Id::from_raw(frame.id()).source == self.source)
    }

    /// Simulated time of the current step, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// True once `End` arrived.
    pub fn finished(&self) -> bool {
        self.finished
    }

    /// The trace so far.
    pub fn trace(&self) -> &[TraceRow] {
        &self.trace
    }

    /// Replies to the master produced since the last call (drained; the buffer is kept, so
    /// a step with a reply allocates nothing).
    pub fn drain_replies(&mut self) -> std::vec::Drain<'_, Datagram> {
        self.replies.drain(..)
    }

    /// A datagram from the master link (buffered until its step runs); frames to send are
    /// appended to the caller's `out`.
    pub fn on_datagram(&mut self, bytes: &[u8], out: &mut Vec<Frame>) {
        if self.datagrams.len() < MAX_PENDING_DATAGRAMS {
            // Room for the longest valid datagram from the start, so a longer one than any
            // before does not grow it (only an over-long, invalid one does).
            let mut b = self
                .spare
                .pop()
                .unwrap_or_else(|| Vec::with_capacity(MAX_DATAGRAM_LEN));
            b.clear();
            b.extend_from_slice(bytes);
            self.datagrams.push_back(b);
        }
        self.try_run(out);
    }

    /// A frame from the bus; frames to send are appended to the caller's `out` (a lockstep
    /// step reuses one buffer and allocates nothing).
    pub fn on_frame(&mut self, frame: &Frame, out: &mut Vec<Frame>) {
        match Sync::from_frame(frame) {
            Some(Sync::Tick { step, datagrams }) => self.on_tick(step, datagrams, out),
            Some(Sync::PlantDone(step)) => self.on_plant_done(step, out),
            Some(Sync::End(_)) => self.finished = true,
            Some(Sync::GatewayDone { .. }) => {}
            None => {
                // Answers wait for the next control period, at most MAX_DEFERRED of them.
                let held = self.deferred.len();
                let t = self.frame_time(frame);
                self.slave.on_frame(frame, t, &mut self.deferred);
                self.deferred.truncate(held.max(MAX_DEFERRED));
            }
        }
    }

    /// The simulated time a bus frame is taken at: that of the step it belongs to, never that of
    /// the last Tick seen. Our own echoes belong to the step that sent them (the last one run);
    /// every other frame to the next step, since the plant sends only after the Tick of a step
    /// and the gateway has run the step before. On vcan the clock's Tick(N) can reach the
    /// gateway after the plant's answer to it (two senders, two CPUs): stamping by the last
    /// Tick would then take the plant's step-N feedback at step N-1's time.
    fn frame_time(&self, frame: &Frame) -> f64 {
        let step = match self.done {
            None => 0,
            Some(d) if self.slave.is_own_echo(frame) => d,
            Some(d) => d.saturating_add(1),
        };
        f64::from(step) * self.dt
    }

    /// The clock's `Tick(step, datagrams sent)` (as a frame or an in-process event).
    pub fn on_tick(&mut self, step: u32, datagrams: u16, out: &mut Vec<Frame>) {
        self.t = f64::from(step) * self.dt;
        self.tick = Some((step, datagrams));
        self.try_run(out);
    }

    /// The plant's `PlantDone(step)` (as a frame or an in-process event).
    pub fn on_plant_done(&mut self, step: u32, out: &mut Vec<Frame>) {
        self.plant_done = Some(step);
        self.try_run(out);
    }

    fn try_run(&mut self, out: &mut Vec<Frame>) {
        let Some((step, n)) = self.tick else {
            return;
        };
        if self.plant_done != Some(step)
            || self.applied + (self.datagrams.len() as u64) < u64::from(n)
        {
            return;
        }
        while self.applied < u64::from(n) {
            let Some(d) = self.datagrams.pop_front() else {
                break;
            };
            self.applied += 1;
            if let Some(r) = self.slave.on_datagram(&d, self.t) {
                self.replies.push(r);
            }
            if self.spare.len() < MAX_PENDING_DATAGRAMS {
                self.spare.push(d);
            }
        }
        // Answers first, then (at step 0) the address claim, then the control period.
        out.append(&mut self.deferred);
        if step == 0 {
            out.extend(self.slave.start(self.t));
        }
        self.slave.tick(self.t, out);
        if self.record {
            self.trace.push(TraceRow {
                step,
                engaged: self.slave.gate().is_engaged(),
                trace: self.slave.trace(),
            });
        }
        if self.broadcast_states
            && let Some(d) = self.slave.state_broadcast(self.t)
        {
            self.states.push(d);
            self.states_sent = self.states_sent.wrapping_add(1);
        }
        if self.sync_frames
            && let Ok(f) = (Sync::GatewayDone {
                step,
                states: self.states_sent,
            })
            .to_frame(self.source)
        {
            out.push(f);
        }
        self.done = Some(step);
        self.tick = None;
    }
}

/// The trace as CSV (floats that read back exactly).
pub fn trace_csv(rows: &[TraceRow]) -> String {
    let mut s = String::from(
        "step,t,engaged,steer,speed_wish,risk,lateral_error,spacing_error,rpm,gear,curvature\n",
    );
    for r in rows {
        let c = &r.trace;
        s.push_str(&format!(
            "{},{:?},{},{:?},{:?},{:?},{:?},{:?},{:?},{},{:?}\n",
            r.step,
            c.t,
            u8::from(r.engaged),
            c.steer_rad,
            c.speed_mps,
            c.risk,
            c.lateral_error,
            c.spacing_error,
            c.rpm,
            c.gear,
            c.curvature_per_m
        ));
    }
    s
}
