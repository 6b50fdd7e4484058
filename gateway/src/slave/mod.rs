//! The slave controller: one sans-I/O state machine that the gateway binary, the scenario
//! runner and the tests all drive the same way.
//!
//! Each control period `tick(t)` reads the freshest feedback, checks the safety triggers, runs
//! GOTO or FOLLOW, passes the wish through the safety gate, and returns the TSC1 / TC1 /
//! guidance frames that are due (10 / 50 / 100 ms), or in the `isobus-tecu` command profile
//! the Machine Selected Speed Command and guidance frames (100 ms). Frames and datagrams go in through
//! `on_frame` and `on_datagram`; nothing here reads a clock or touches a socket.
//!
//! One concept per file: `neighbours.rs` (the vehicles around us), `link_intake.rs` (what the
//! link accepts), `state_broadcast.rs` (what we tell the fleet), `control_mode.rs` (what the
//! control mode wants), `safety_checks.rs` (the preconditions of an engagement) and
//! `bus_output.rs` (what goes on the bus).

mod bus_output;
mod control_mode;
mod link_intake;
mod neighbours;
mod safety_checks;
mod state_broadcast;

pub use control_mode::{Mode, ModeOutcome};
pub use link_intake::{Admission, Refusal};
pub use neighbours::{Neighbours, Obstacle, SlaveNeighbour};

use crate::command::profile::CommandEmitter;
use crate::config::GatewayConfig;
use crate::control::{FollowController, Pose};
use crate::counters::{LinkReport, LogKind, LogLimits};
use crate::error::GatewayError;
use crate::feedback::{Feedback, FeedbackKind, Intake};
use crate::j1939::claim_log::{ClaimEvent, ClaimLog};
use crate::link::{NodeId, Signer, Verifier};
use crate::safety::TxCheck;
use crate::safety::actuator_plausibility::ActuatorPlausibility;
use crate::safety::gate::{Command, GateState, Limits, Reason, SafetyGate};
use crate::safety::transmit_confirmation::TransmitConfirmation;
use dbc::Frame;
use dbc::address_claim::{AddressClaimer, Name};
use dbc::bus::BusError;
use dbc::geo::LocalTangentPlane;
use dbc::profile::TractorProfile;

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControlTrace {
    /// Time, s.
    pub t: f64,
    /// Wished steering angle, rad.
    pub steer_rad: f64,
    /// Wished speed, m/s.
    pub speed_mps: f64,
    /// Risk index (GOTO; FOLLOW: of a slave on the way to the slot, 1 while stopped).
    pub risk: f64,
    /// Controller's lateral error, m.
    pub lateral_error: f64,
    /// Controller's spacing error, m (FOLLOW).
    pub spacing_error: f64,
    /// Commanded rpm after the gate.
    pub rpm: f64,
    /// Commanded gear after the gate.
    pub gear: i32,
    /// Commanded curvature after the gate, 1/m.
    pub curvature_per_m: f64,
}

/// Counters of the slave's intake.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SlaveCounts {
    /// Frames received.
    pub frames_in: u64,
    /// Frames sent.
    pub frames_out: u64,
    /// Datagrams accepted.
    pub datagrams_ok: u64,
    /// Datagrams rejected.
    pub datagrams_rejected: u64,
    /// Bus errors reported.
    pub bus_errors: u64,
    /// Warnings written to the log.
    pub logs_written: u64,
    /// Warnings suppressed by the log rate limit.
    pub logs_suppressed: u64,
    /// Frames the transmit check refused (not sent).
    pub tx_refused: u64,
}

pub use crate::counters::{LOG_BURST, LOG_PER_S};

#[derive(Debug)]
enum ReplySigner {
    Signed(Signer),
    Plain,
}

/// The slave controller.
#[derive(Debug)]
pub struct Slave {
    cfg: GatewayConfig,
    profile: TractorProfile,
    ltp: LocalTangentPlane,
    claimer: AddressClaimer,
    feedback: Feedback,
    gate: SafetyGate,
    neighbours: Neighbours,
    /// Our id in the fleet (`link.slave_id`).
    own_id: NodeId,
    /// The fleet's other slaves (`link.fleet_slave_ids` without our id).
    fleet_peers: Vec<NodeId>,
    next_state_broadcast: f64,
    /// The vehicles around us this period (reused: no allocation per period).
    vehicles: Vec<crate::control::Vehicle>,
    /// Our own path ahead this period (issue 24, reused).
    own_way: Vec<nalgebra::Vector2<f64>>,
    /// Since when we stand head-on with a slave with the right of way (issue 24).
    standoff_since: Option<f64>,
    /// On a path change around such a standoff: the GOTO target to resume afterwards.
    detour_final: Option<crate::control::Pose>,
    /// Since when we stand, the lowest in the order, on a cycle of waiting slaves (issue 24).
    cycle_since: Option<f64>,
    /// The path change is a deadlock's (`control::intent::deadlock`).
    cycle_detour: bool,
    /// The standing slaves with the right of way over us this period, and whether we wait
    /// for each (reused: no allocation per period).
    cycle_buf: Vec<(crate::control::Pose, bool)>,
    /// Where the other slaves stand, for the deadlock's side step (reused).
    cycle_around: Vec<nalgebra::Vector2<f64>>,
    mode: Mode,
    verifier: Verifier,
    signer: ReplySigner,
    emitter: CommandEmitter,
    claim_log: ClaimLog,
    claim_events: Vec<ClaimEvent>,
    last_tick: Option<f64>,
    last_cmd: Command,
    frozen_ref: Option<(f64, f64, f64)>,
    /// When this run started, our clock (the restart-safe link's floor).
    started_s: f64,
    trace: ControlTrace,
    counts: SlaveCounts,
    log: LogLimits,
    confirmation: TransmitConfirmation,
    plausibility: ActuatorPlausibility,
    motion: crate::safety::MotionCheck,
    /// The transmit check every frame passes last.
    tx: TxCheck,
    /// Our monotonic time of the last authenticated datagram from a master (liveness).
    last_master_rx: Option<f64>,
    report: LinkReport,
}

impl std::fmt::Debug for dyn FollowController + Send {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FollowController({})", self.name())
    }
}

impl Slave {
    /// A new slave started at `started_s` on our clock (datagrams stamped before it are a
    /// previous run's). `signer` is `None` for the insecure link (plain replies).
    pub fn new(
        cfg: GatewayConfig,
        profile: TractorProfile,
        verifier: Verifier,
        signer: Option<Signer>,
        started_s: f64,
    ) -> Result<Self, GatewayError> {
        cfg.validate()?;
        let ltp = LocalTangentPlane::new(cfg.origin.lat_deg, cfg.origin.lon_deg, 0.0)?;
        let id = &cfg.identity;
        // Industry group 2, device class and function from the configuration (defaults: 1
        // Tractor, 28 Off-vehicle Gateway; dbc::name_codes names them).
        let name = Name::from_fields(&id.name_fields())?;
        let claimer = AddressClaimer::new(name, id.preferred_address)?;
        let wheelbase = profile.wheelbase_m();
        let limits = Limits {
            min_rpm: profile.engine.idle_rpm,
            max_rpm: profile.engine.rated_rpm,
            rpm_rate: cfg.safety.rpm_rate_per_s,
            max_gear: profile.transmission.gears as i32,
            max_curvature: profile.steering.max_angle_rad.tan() / wheelbase,
            curvature_rate: cfg.safety.curvature_rate_per_m_s,
            shift_only_stopped: !profile.transmission.shift_while_moving,
        };
        let gate = SafetyGate::new(limits, Vec::new());
        let tx = TxCheck::new(
            limits,
            cfg.command_profile,
            cfg.ecus,
            claimer.name().to_le_bytes(),
            &profile.drivetrain,
        );
        let neighbours = Neighbours::new(cfg.predictor)?;
        let confirmation = TransmitConfirmation::new(cfg.transmit);
        let plausibility = ActuatorPlausibility::new(cfg.plausibility, &profile);
        let motion = crate::safety::MotionCheck::new(cfg.motion_check);
        let mut verifier = verifier;
        if let Some(s) = signer.as_ref().filter(|s| s.sender() != cfg.link.slave_id) {
            return Err(GatewayError::Config {
                field: "link.slave_id",
                value: format!("{} (replies signed as {})", cfg.link.slave_id, s.sender()),
                why: "replies and state broadcasts are signed as link.slave_id (--sender-id)",
            });
        }
        let own = vec![cfg.link.slave_id.clone()];
        verifier.bind_roles(&cfg.link.master_ids, &own)?;
        let peers = cfg.link.fleet_peers();
        verifier.bind_fleet(&peers)?;
        verifier.allow_supervisors(&cfg.link.supervisor_ids)?;
        let own_id = NodeId::new(&cfg.link.slave_id)?;
        let fleet_peers = peers
            .iter()
            .map(|p| NodeId::new(p))
            .collect::<Result<Vec<_>, _>>()?;
        let command_profile = cfg.command_profile;
        let mut s = Self {
            cfg,
            profile,
            ltp,
            claimer,
            feedback: Feedback::new(command_profile.uses_tecu()),
            emitter: CommandEmitter::new(command_profile),
            claim_log: ClaimLog::new(),
            claim_events: Vec::new(),
            gate,
            neighbours,
            own_id,
            fleet_peers,
            next_state_broadcast: 0.0,
            vehicles: Vec::new(),
            own_way: Vec::new(),
            standoff_since: None,
            detour_final: None,
            cycle_since: None,
            cycle_detour: false,
            cycle_buf: Vec::new(),
            cycle_around: Vec::new(),
            mode: Mode::Idle,
            verifier,
            signer: signer.map_or(ReplySigner::Plain, ReplySigner::Signed),
            last_tick: None,
            last_cmd: Command::Silent,
            frozen_ref: None,
            started_s,
            trace: ControlTrace::default(),
            counts: SlaveCounts::default(),
            log: LogLimits::default(),
            confirmation,
            plausibility,
            motion,
            tx,
            last_master_rx: None,
            report: LinkReport::default(),
        };
        s.refresh_whitelist();
        Ok(s)
    }

    /// Every change of our address so far (also logged: info, cannot-claim as an error),
    /// bounded to the last 64.
    pub fn claim_events(&self) -> &[ClaimEvent] {
        &self.claim_events
    }

    /// The transmit check (counters, the last refusal).
    pub fn tx_check(&self) -> &TxCheck {
        &self.tx
    }

    /// Break the encoding path (the transmit check's tests).
    #[cfg(test)]
    pub(crate) fn inject_encode_fault(&mut self, fault: crate::command::profile::EncodeFault) {
        self.emitter.fault = Some(fault);
    }

    /// Transmit confirmation (echo matching, write-to-echo latency).
    pub fn confirmation(&self) -> &TransmitConfirmation {
        &self.confirmation
    }

    /// Whether `frame` would be taken as the echo of one we sent (for recorders, which log a
    /// frame once).
    pub fn is_own_echo(&self, frame: &Frame) -> bool {
        self.confirmation.is_pending(frame)
    }

    /// The gate's state.
    pub fn gate_state(&self) -> &GateState {
        self.gate.state()
    }

    /// The gate (counters, transitions).
    pub fn gate(&self) -> &SafetyGate {
        &self.gate
    }

    /// The feedback store.
    pub fn feedback(&self) -> &Feedback {
        &self.feedback
    }

    /// Current mode.
    pub fn mode(&self) -> &Mode {
        &self.mode
    }

    /// The last control period's numbers.
    pub fn trace(&self) -> ControlTrace {
        self.trace
    }

    /// Counters.
    pub fn counts(&self) -> SlaveCounts {
        self.counts
    }

    /// Link rejection counters.
    pub fn link_counts(&self) -> crate::link::RejectCounts {
        self.verifier.counts()
    }

    /// Our claimed source address.
    pub fn address(&self) -> Option<u8> {
        self.claimer.address()
    }

    /// The local plane used for GNSS.
    pub fn plane(&self) -> &LocalTangentPlane {
        &self.ltp
    }

    /// The slave's pose from feedback, if GNSS is there.
    pub fn pose(&self) -> Option<Pose> {
        let (x, y) = self.feedback.position?;
        let heading = self.feedback.heading?;
        Some(Pose { x, y, heading })
    }

    /// The configuration.
    pub fn config(&self) -> &GatewayConfig {
        &self.cfg
    }

    /// The link and safe-state counters (rejections by reason, accepted per sender,
    /// re-engagements, disengagements by reason).
    pub fn link_report(&self) -> LinkReport {
        LinkReport {
            verifier: self.verifier.counts(),
            accepted_by: self.verifier.accepted_by_sender().to_vec(),
            ..self.report.clone()
        }
    }

    /// The vehicles around us as the link reports them.
    pub fn neighbours(&self) -> &Neighbours {
        &self.neighbours
    }

    /// Our id in the fleet.
    pub fn id(&self) -> NodeId {
        self.own_id
    }

    /// Our time of the last authenticated master datagram.
    pub fn last_master_rx(&self) -> Option<f64> {
        self.last_master_rx
    }

    /// Drop to the safe state for `reason`, counted by reason (no-op unless engaged).
    fn disengage(&mut self, t: f64, reason: Reason) {
        if self.gate.is_engaged() {
            self.report.count_disengage(&reason);
        }
        self.gate.disengage(t, reason);
    }

    /// Ask the gate to engage; an engagement out of a link timeout counts as a re-engagement.
    fn engage(&mut self, t: f64) -> bool {
        let after_timeout = matches!(
            self.gate.state(),
            GateState::Disengaged(Reason::MasterTimeout { .. })
        );
        // Engaging also needs a fresh master status (a command alone gives no master state).
        let status_age = self.neighbours.master_status_age(t);
        let status_fresh = status_age <= self.cfg.link.master_timeout_s(); // false for NaN
        let fault = self
            .fault(t)
            .or_else(|| (!status_fresh).then_some(Reason::MasterTimeout { age_s: status_age }));
        let ok = self.gate.request_engage(t, fault).is_ok();
        if ok && after_timeout {
            self.report.reengaged += 1;
        }
        ok
    }

    fn rate_limited_warn(&mut self, t: f64, kind: LogKind, text: &str) {
        self.rate_limited_warn_with(t, kind, || text.to_owned());
    }

    /// As `rate_limited_warn`, the text made only when the line is written (a flood of
    /// rejected datagrams costs no formatting).
    fn rate_limited_warn_with(&mut self, t: f64, kind: LogKind, text: impl FnOnce() -> String) {
        match self.log.admit(kind, t) {
            Some(0) => {
                self.counts.logs_written += 1;
                tracing::warn!(t, "{}", text());
            }
            Some(n) => {
                self.counts.logs_written += 1;
                tracing::warn!(t, "{} ({n} similar warnings suppressed)", text());
            }
            None => self.counts.logs_suppressed += 1,
        }
    }

    /// A received CAN frame; the frames to send at once (address-claim answers) are appended
    /// to the caller's `out` (no allocation of its own for a feedback frame: the lockstep step
    /// reuses one buffer).
    pub fn on_frame(&mut self, frame: &Frame, t: f64, out: &mut Vec<Frame>) {
        // Our own frame back from the bus: the confirmation, not another node's frame.
        if self.confirmation.on_received(frame, t) {
            return;
        }
        self.counts.frames_in += 1;
        let before = self.claimer.address();
        let first = out.len();
        out.extend(self.claimer.on_frame(frame, t));
        out.extend(crate::j1939::request_nack::nack_for(
            frame,
            self.claimer.address(),
        ));
        if self.claimer.address() != before {
            self.refresh_whitelist();
            if self.claimer.address().is_none() {
                self.disengage(t, Reason::NoAddress);
            }
        }
        self.observe_claim(t);
        let ecus = self.cfg.ecus;
        match self
            .feedback
            .intake(frame, t, &ecus, &self.ltp, self.cfg.safety.gnss_jump_m)
        {
            Intake::Applied(_) | Intake::NotFeedback => {}
            Intake::WrongSource { kind, source, .. } => {
                self.rate_limited_warn(
                    t,
                    LogKind::WrongSource,
                    &format!("{} from wrong source 0x{source:02X}", kind.def().name),
                );
                self.disengage(
                    t,
                    Reason::WrongSource {
                        message: kind.def().name,
                        source,
                    },
                );
            }
            Intake::Malformed(kind, e) => self.rate_limited_warn(
                t,
                LogKind::FrameMalformed,
                &format!("dropped malformed {}: {e}", kind.def().name),
            ),
            Intake::GnssJump { jump_m } => self.rate_limited_warn(
                t,
                LogKind::GnssJump,
                &format!("rejected GNSS fix jumping {jump_m:.1} m"),
            ),
        }
        self.judge_outbox(out, first, t);
    }

    /// A bus error from the interface.
    pub fn on_bus_error(&mut self, err: &BusError, t: f64) {
        self.counts.bus_errors += 1;
        match err {
            BusError::BusOff => self.disengage(t, Reason::BusOff),
            BusError::InterfaceDown { .. } => self.disengage(t, Reason::InterfaceLost),
            BusError::QueueFull | BusError::ErrorFrame(_) | BusError::Io(_) => {}
        }
    }

    /// One control period at time `t`: safety checks, control, and the frames that are due,
    /// appended to the caller's `out` (the control period itself allocates nothing: the
    /// lockstep step reuses one buffer).
    pub fn tick(&mut self, t: f64, out: &mut Vec<Frame>) {
        let dt = self
            .last_tick
            .map_or(self.cfg.control_period_s, |l| (t - l).max(0.0));
        self.last_tick = Some(t);
        let first = out.len();
        out.extend(self.claimer.poll(t));
        self.observe_claim(t);
        if self.claimer.address().is_some() {
            self.refresh_whitelist();
        }
        let read_back = self.read_back(t, dt);
        let motion = self.motion_mismatch(t);
        if self.gate.is_engaged() {
            let fault = self
                .fault(t)
                .or(read_back)
                .or(motion)
                .or_else(|| self.gnss_frozen(t));
            if let Some(r) = fault {
                self.disengage(t, r);
                self.mode = Mode::Idle;
            }
        }
        let wish = if self.gate.is_engaged() {
            let outcome = self.wish(t, dt);
            if let Some(reason) = outcome.stop_reason() {
                self.disengage(t, reason);
                self.mode = Mode::Idle;
            }
            match outcome {
                ModeOutcome::Wish(w) => Some(w),
                ModeOutcome::NoWish | ModeOutcome::Arrived | ModeOutcome::Fault(_) => None,
            }
        } else {
            None
        };
        let gear = self.feedback.current_gear.unwrap_or(0);
        let speed = self.feedback.wheel_speed_mps.unwrap_or(0.0);
        if let Some(rpm) = self.feedback.engine_rpm {
            self.gate.seed_engine_speed(rpm);
        }
        let cmd = self.gate.command(wish, dt, gear, speed);
        if let Command::Control {
            rpm,
            gear,
            curvature_per_m,
        } = cmd
        {
            self.trace.rpm = rpm;
            self.trace.gear = gear;
            self.trace.curvature_per_m = curvature_per_m;
        }
        // A change of command state goes out at once (safe state within one control period).
        let changed = std::mem::discriminant(&cmd) != std::mem::discriminant(&self.last_cmd);
        self.last_cmd = cmd;
        if changed {
            self.emitter.all_due_at(t);
        }
        if cmd != Command::Silent && self.claimer.may_transmit(t) {
            self.emit(cmd, t, out);
        }
        self.judge_outbox(out, first, t);
    }

    /// The control period of the configuration, s.
    pub fn control_period_s(&self) -> f64 {
        self.cfg.control_period_s
    }

    /// Which feedback kinds are stale now (for status displays).
    pub fn stale_feedback(&self, t: f64) -> Vec<FeedbackKind> {
        self.feedback
            .kinds()
            .filter(|k| {
                self.feedback
                    .is_stale(*k, t, self.cfg.safety.feedback_periods)
            })
            .collect()
    }
}
