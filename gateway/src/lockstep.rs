//! The gateway as a lockstep node (see `dbc::bench_sync`): the control period of step N runs
//! once the plant has finished step N and the master's datagrams up to the tick have arrived.
//! Datagrams are buffered and applied at that point, in arrival order, so that the UDP and CAN
//! paths cannot race. The same code runs on vcan0 and on the embedded bus.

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
    applied: u64,
    source: u8,
    finished: bool,
    trace: Vec<TraceRow>,
    record: bool,
    replies: Vec<String>,
    deferred: Vec<Frame>,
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
            applied: 0,
            source,
            finished: false,
            trace: Vec::new(),
            record,
            replies: Vec::new(),
            deferred: Vec::new(),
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
            || (matches!(Sync::from_frame(frame), Some(Sync::GatewayDone(_)))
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

    /// Replies to the master produced since the last call.
    pub fn take_replies(&mut self) -> Vec<String> {
        std::mem::take(&mut self.replies)
    }

    /// A datagram from the master link (buffered until its step runs).
    pub fn on_datagram(&mut self, bytes: &[u8]) -> Vec<Frame> {
        if self.datagrams.len() < MAX_PENDING_DATAGRAMS {
            self.datagrams.push_back(bytes.to_vec());
        }
        self.try_run()
    }

    /// A frame from the bus; returns frames to send.
    pub fn on_frame(&mut self, frame: &Frame) -> Vec<Frame> {
        match Sync::from_frame(frame) {
            Some(Sync::Tick { step, datagrams }) => {
                self.t = f64::from(step) * self.dt;
                self.tick = Some((step, datagrams));
                self.try_run()
            }
            Some(Sync::PlantDone(step)) => {
                self.plant_done = Some(step);
                self.try_run()
            }
            Some(Sync::End(_)) => {
                self.finished = true;
                Vec::new()
            }
            Some(Sync::GatewayDone(_)) => Vec::new(),
            None => {
                let answers = self.slave.on_frame(frame, self.t);
                let room = MAX_DEFERRED.saturating_sub(self.deferred.len());
                self.deferred.extend(answers.into_iter().take(room));
                Vec::new()
            }
        }
    }

    fn try_run(&mut self) -> Vec<Frame> {
        let Some((step, n)) = self.tick else {
            return Vec::new();
        };
        if self.plant_done != Some(step)
            || self.applied + (self.datagrams.len() as u64) < u64::from(n)
        {
            return Vec::new();
        }
        while self.applied < u64::from(n) {
            let Some(d) = self.datagrams.pop_front() else {
                break;
            };
            self.applied += 1;
            if let Some(r) = self.slave.on_datagram(&d, self.t) {
                self.replies.push(r);
            }
        }
        // Answers first, then (at step 0) the address claim, then the control period.
        let mut out = std::mem::take(&mut self.deferred);
        if step == 0 {
            out.extend(self.slave.start(self.t));
        }
        out.extend(self.slave.tick(self.t));
        if self.record {
            self.trace.push(TraceRow {
                step,
                engaged: self.slave.gate().is_engaged(),
                trace: self.slave.trace(),
            });
        }
        if let Ok(f) = Sync::GatewayDone(step).to_frame(self.source) {
            out.push(f);
        }
        self.tick = None;
        out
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
