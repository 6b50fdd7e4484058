//! The control thread's telemetry tap: every state period it reads the slave (a few fields,
//! no allocation beyond the sample) and hands a [`VehicleState`] to the publisher thread; every
//! signals period it decodes the latest frame of each identifier seen and hands a
//! [`SignalSample`] over. Handing over never blocks (see `gateway::io::telemetry_zenoh`).

use dbc::Frame;
use gateway::control::Pose;
use gateway::control::point_follower::target_point;
use gateway::io::telemetry_zenoh::{Outgoing, TelemetrySender};
use gateway::safety::gate::GateState;
use gateway::slave::{Mode, Slave};
use gateway::telemetry::{
    Gate, MAX_PATH_POINTS, MAX_TRANSITIONS, PlanePose, Role, SignalSample, SignalValue,
    TELEMETRY_VERSION, TelemetryCounters, VehicleState,
};

/// Distinct CAN identifiers remembered for the signals sample (a bus with more is cut off;
/// the tractor's DBC has a dozen).
const MAX_IDS: usize = 64;

/// What the tap publishes and how often.
#[derive(Debug, Clone)]
pub struct TapOptions {
    /// Fleet name.
    pub fleet: String,
    /// Vehicle id (the link's slave id).
    pub vehicle: String,
    /// Where STOP can reach this vehicle (`udp/<addr>` or `zenoh`).
    pub link: String,
    /// State period, s (0.1 = 10 Hz).
    pub state_period_s: f64,
    /// Signals period, s.
    pub signals_period_s: f64,
}

/// See the module documentation.
#[derive(Debug)]
pub struct TelemetryTap {
    opts: TapOptions,
    sender: TelemetrySender,
    next_state: f64,
    next_signals: f64,
    seq: u64,
    latest: Vec<Frame>,
}

impl TelemetryTap {
    /// A tap publishing through `sender`.
    pub fn new(opts: TapOptions, sender: TelemetrySender) -> Self {
        Self {
            opts,
            sender,
            next_state: 0.0,
            next_signals: 0.0,
            seq: 0,
            latest: Vec::new(),
        }
    }

    /// Remember a frame seen on the bus (the latest per identifier).
    pub fn on_frame(&mut self, f: &Frame) {
        match self.latest.iter().position(|g| g.id() == f.id()) {
            Some(i) => {
                if let Some(slot) = self.latest.get_mut(i) {
                    *slot = *f;
                }
            }
            None if self.latest.len() < MAX_IDS => self.latest.push(*f),
            None => {}
        }
    }

    /// Publish what is due at `t` (our clock, Unix s).
    pub fn tick(&mut self, slave: &Slave, t: f64) {
        if t >= self.next_state {
            self.next_state = if t - self.next_state > self.opts.state_period_s {
                t + self.opts.state_period_s
            } else {
                self.next_state + self.opts.state_period_s
            };
            let s = self.state(slave, t);
            self.seq += 1;
            self.sender.offer(Outgoing::State(Box::new(s)));
        }
        if t >= self.next_signals && !self.latest.is_empty() {
            self.next_signals = t + self.opts.signals_period_s;
            let s = self.signals(t);
            self.sender.offer(Outgoing::Signals(Box::new(s)));
        }
    }

    fn state(&self, slave: &Slave, t: f64) -> VehicleState {
        let fb = slave.feedback();
        let (gate, reason) = match slave.gate_state() {
            GateState::Silent => (Gate::Silent, None),
            GateState::Engaged => (Gate::Engaged, None),
            GateState::Disengaged(r) => (Gate::Disengaged, Some(r.to_string())),
        };
        let trace = slave.trace();
        let link = slave.link_counts();
        let sc = slave.counts();
        let gc = slave.gate().counts();
        let tr = slave.gate().transitions();
        let follow = matches!(slave.mode(), Mode::Follow { .. });
        let engaged = gate == Gate::Engaged;
        let wgs = slave.pose().map(|p| slave.plane().to_wgs84(p.x, p.y));
        let (target, path) = mode_geometry(slave, t);
        VehicleState {
            v: TELEMETRY_VERSION,
            fleet: self.opts.fleet.clone(),
            vehicle: self.opts.vehicle.clone(),
            role: Role::Slave,
            seq: self.seq,
            t_unix: t,
            pose: slave.pose().map(|p| plane_pose(&p)),
            lat_deg: wgs.map(|w| w.0),
            lon_deg: wgs.map(|w| w.1),
            speed_mps: fb.ground_speed_mps.or(fb.sog).or(fb.wheel_speed_mps),
            mode: slave.mode().name().to_owned(),
            gate,
            disengage_reason: reason,
            link_age_s: slave.last_master_rx().map(|rx| (t - rx).max(0.0)),
            stale_feedback: slave
                .stale_feedback(t)
                .into_iter()
                .map(|k| k.def().name.to_owned())
                .collect(),
            risk: (engaged && !follow).then_some(trace.risk),
            risk_ellipse: None,
            target,
            path,
            lateral_error_m: engaged.then_some(trace.lateral_error),
            spacing_error_m: (engaged && follow).then_some(trace.spacing_error),
            link: Some(self.opts.link.clone()),
            counters: TelemetryCounters {
                datagrams_ok: sc.datagrams_ok,
                datagrams_rejected: sc.datagrams_rejected,
                wrong_role: link.wrong_role,
                frames_in: sc.frames_in,
                frames_out: sc.frames_out,
                engaged: gc.engaged,
                disengaged: gc.disengaged,
                telemetry_dropped: self.sender.dropped(),
            },
            transitions: tr
                .iter()
                .skip(tr.len().saturating_sub(MAX_TRANSITIONS))
                .map(|(at, text)| format!("{:.1} s ago: {text}", (t - at).max(0.0)))
                .collect(),
        }
    }

    fn signals(&self, t: f64) -> SignalSample {
        let mut signals = Vec::new();
        for f in &self.latest {
            let Ok(d) = dbc::decoder::decode(f) else {
                continue;
            };
            for s in &d.signals {
                signals.push(SignalValue {
                    name: format!("{}.{}", d.message.name, s.def.name),
                    value: s.value.value(),
                    unit: s.def.unit.to_owned(),
                });
            }
        }
        SignalSample {
            v: TELEMETRY_VERSION,
            fleet: self.opts.fleet.clone(),
            vehicle: self.opts.vehicle.clone(),
            t_unix: t,
            signals,
        }
    }
}

fn plane_pose(p: &Pose) -> PlanePose {
    PlanePose {
        x_m: p.x,
        y_m: p.y,
        heading_deg: p.heading.to_degrees().rem_euclid(360.0),
    }
}

/// What the mode steers to, on the field plane: the FOLLOW target point behind the predicted
/// master (Eq. 5's d and gamma) or the GOTO goal, and the GOTO path left to drive.
fn mode_geometry(slave: &Slave, t: f64) -> (Option<PlanePose>, Vec<[f64; 2]>) {
    match slave.mode() {
        Mode::Idle => (None, Vec::new()),
        Mode::Goto(g) => {
            let path = g.path();
            let ahead = path.remaining_points(MAX_PATH_POINTS);
            (
                Some(plane_pose(&path.target())),
                ahead.iter().map(|p| [p.x, p.y]).collect(),
            )
        }
        Mode::Follow { d_m, gamma_rad, .. } => {
            let latency = slave.config().link_latency_s;
            let target = slave.neighbours().master_at(t, latency).map(|m| {
                let xy = target_point(&m.pose, *d_m, *gamma_rad);
                plane_pose(&Pose::new(xy.x, xy.y, m.pose.heading))
            });
            (target, Vec::new())
        }
    }
}
