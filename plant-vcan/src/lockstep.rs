//! The plant as a lockstep node: driven only by the frames it receives, so the same code runs
//! on vcan0 (fed by a socket) and on the embedded bus (fed in-process). See `dbc::bench_sync`.

use crate::ecus::PlantEcus;
use crate::tractor::TractorState;
use dbc::Frame;
use dbc::bench_sync::Sync;

/// One row of the plant's truth log.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthRow {
    /// Step.
    pub step: u32,
    /// Time, s.
    pub t: f64,
    /// State after the step.
    pub state: TractorState,
}

/// The plant in lockstep.
#[derive(Debug)]
pub struct PlantNode {
    ecus: PlantEcus,
    dt: f64,
    t: f64,
    source: u8,
    finished: bool,
    truth: Vec<TruthRow>,
    record: bool,
    deferred: Vec<Frame>,
    /// Send `PlantDone` as a frame (false: an in-process run knows the step is done when
    /// [`PlantNode::on_tick`] returns).
    sync_frames: bool,
}

/// Most answer frames held for the next step.
const MAX_DEFERRED: usize = 256;

impl PlantNode {
    /// A node stepping `dt` per tick; `source` is the address its sync frames carry.
    pub fn new(ecus: PlantEcus, dt: f64, source: u8, record: bool) -> Self {
        Self {
            ecus,
            dt,
            t: 0.0,
            source,
            finished: false,
            truth: Vec::new(),
            record,
            deferred: Vec::new(),
            sync_frames: true,
        }
    }

    /// Whether the node sends `PlantDone` on the bus (the default, as on vcan0); an in-process
    /// run turns it off and passes the sync as events, encoding nothing that never goes on a
    /// real bus.
    pub fn set_sync_frames(&mut self, on: bool) {
        self.sync_frames = on;
    }

    /// The ECUs.
    pub fn ecus(&self) -> &PlantEcus {
        &self.ecus
    }

    /// True once `End` arrived.
    pub fn finished(&self) -> bool {
        self.finished
    }

    /// The truth log so far.
    pub fn truth(&self) -> &[TruthRow] {
        &self.truth
    }

    /// Room for `steps` more truth rows (a run of known length then allocates nothing per
    /// step).
    pub fn reserve(&mut self, steps: usize) {
        if self.record {
            self.truth.reserve(steps);
        }
    }

    /// Take one frame from the bus; the frames to send are appended to the caller's `out` (a
    /// lockstep step reuses one buffer and allocates nothing).
    pub fn on_frame(&mut self, frame: &Frame, out: &mut Vec<Frame>) {
        match Sync::from_frame(frame) {
            Some(Sync::Tick { step, .. }) => self.on_tick(step, out),
            Some(Sync::End(_)) => self.finished = true,
            Some(_) => {}
            None => {
                let answers = self.ecus.on_frame(frame, self.t);
                let room = MAX_DEFERRED.saturating_sub(self.deferred.len());
                self.deferred.extend(answers.into_iter().take(room));
            }
        }
    }

    /// The clock's `Tick(step)` (as a frame or an in-process event): step the model, append
    /// the answers of the last step, the feedback due and (with sync frames) `PlantDone`.
    pub fn on_tick(&mut self, step: u32, out: &mut Vec<Frame>) {
        self.t = f64::from(step) * self.dt;
        // Answers to frames of the last step go first, so every frame is sent in
        // response to a sync frame and the bus order is the same on every run.
        out.append(&mut self.deferred);
        if step == 0 {
            out.extend(self.ecus.start(self.t));
        } else if let Err(e) = self.ecus.step_into(self.t, self.dt, out) {
            tracing::error!("plant step failed: {e}");
        }
        if self.record {
            self.truth.push(TruthRow {
                step,
                t: self.t,
                state: self.ecus.state(),
            });
        }
        if self.sync_frames
            && let Ok(f) = Sync::PlantDone(step).to_frame(self.source)
        {
            out.push(f);
        }
    }
}

/// Header line of the truth CSV (with its newline).
pub const TRUTH_HEADER: &str =
    "step,t,x,y,heading,beta,yaw_rate,speed,rpm,gear,wheel_angle,curvature\n";

/// One truth row as a CSV line (with its newline; floats printed so that they read back exactly).
pub fn truth_line(r: &TruthRow) -> String {
    let st = &r.state;
    format!(
        "{},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{:?},{},{:?},{:?}\n",
        r.step,
        r.t,
        st.x,
        st.y,
        st.heading,
        st.beta,
        st.yaw_rate,
        st.speed_mps,
        st.engine_rpm,
        st.gear_current,
        st.wheel_angle_rad,
        st.estimated_curvature_per_m
    )
}

/// The truth log as CSV (floats printed so that they read back exactly).
pub fn truth_csv(rows: &[TruthRow]) -> String {
    let mut s = String::from(TRUTH_HEADER);
    for r in rows {
        s.push_str(&truth_line(r));
    }
    s
}
