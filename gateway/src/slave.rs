//! The slave controller: one sans-I/O state machine that the gateway binary, the scenario
//! runner and the tests all drive the same way.
//!
//! Each control period `tick(t)` reads the freshest feedback, checks the safety triggers, runs
//! GOTO or FOLLOW, passes the wish through the safety gate, and returns the TSC1 / TC1 /
//! guidance frames that are due (10 / 50 / 100 ms). Frames and datagrams go in through
//! `on_frame` and `on_datagram`; nothing here reads a clock or touches a socket.

use crate::actuator_plausibility::{ActuatorPlausibility, ReadBack};
use crate::config::{FollowLaw, GatewayConfig};
use crate::control::{
    FollowController, FollowInput, GotoController, MasterPredictor, MasterStatus, PdFollow, Pose,
    SlidingModeFollow, VehicleGeometry, VehicleMotion,
};
use crate::counters::{LinkReport, LogKind, LogLimits};
use crate::error::GatewayError;
use crate::feedback::{Feedback, FeedbackKind, Intake};
use crate::link::{LinkMessage, Signer, Verifier};
use crate::safety_gate::{Command, GateState, Limits, Reason, SafetyGate, StopCause, Wish};
use crate::transmit_confirmation::TransmitConfirmation;
use dbc::address_claim::{AddressClaimer, Name, NameFields};
use dbc::bus::BusError;
use dbc::geo::LocalTangentPlane;
use dbc::messages::{Agsc, Tc1, Tsc1};
use dbc::profile::TractorProfile;
use dbc::{Frame, Sig, tsc1_checksum};

/// What the slave is doing.
#[derive(Debug)]
pub enum Mode {
    /// No operation.
    Idle,
    /// GOTO to a target pose.
    Goto(Box<GotoController>),
    /// FOLLOW the master at distance d and angle gamma.
    Follow {
        /// The control law.
        controller: Box<dyn FollowController + Send>,
        /// Distance, m.
        d_m: f64,
        /// Relative angle, rad.
        gamma_rad: f64,
    },
}

impl Mode {
    /// Short name.
    pub fn name(&self) -> &'static str {
        match self {
            Mode::Idle => "idle",
            Mode::Goto(_) => "goto",
            Mode::Follow { .. } => "follow",
        }
    }
}

/// One control period's numbers, for logs and scenario traces.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ControlTrace {
    /// Time, s.
    pub t: f64,
    /// Wished steering angle, rad.
    pub steer_rad: f64,
    /// Wished speed, m/s.
    pub speed_mps: f64,
    /// Risk index (GOTO).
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
    predictor: MasterPredictor,
    mode: Mode,
    verifier: Verifier,
    signer: ReplySigner,
    tsc1_counter: u8,
    next_tsc1: f64,
    next_tc1: f64,
    next_agsc: f64,
    last_tick: Option<f64>,
    last_cmd: Command,
    frozen_ref: Option<(f64, f64, f64)>,
    trace: ControlTrace,
    counts: SlaveCounts,
    log: LogLimits,
    confirmation: TransmitConfirmation,
    plausibility: ActuatorPlausibility,
    /// Our monotonic time of the last authenticated datagram from a master (liveness).
    last_master_rx: Option<f64>,
    /// Our time of the last master status (M) the predictor accepted.
    last_status_rx: Option<f64>,
    report: LinkReport,
}

impl std::fmt::Debug for dyn FollowController + Send {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "FollowController({})", self.name())
    }
}

impl Slave {
    /// A new slave. `signer` is `None` for the insecure link (plain replies).
    pub fn new(
        cfg: GatewayConfig,
        profile: TractorProfile,
        verifier: Verifier,
        signer: Option<Signer>,
    ) -> Result<Self, GatewayError> {
        cfg.validate()?;
        let ltp = LocalTangentPlane::new(cfg.origin.lat_deg, cfg.origin.lon_deg, 0.0)?;
        let id = &cfg.identity;
        let name = Name::from_fields(&NameFields {
            identity_number: id.identity_number & 0x1F_FFFF,
            manufacturer_code: id.manufacturer_code & 0x7FF,
            ecu_instance: 0,
            function_instance: 0,
            function: id.function,
            vehicle_system: 1,
            vehicle_system_instance: 0,
            industry_group: 2,
            arbitrary_address_capable: id.arbitrary_address_capable,
        })?;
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
        let predictor = MasterPredictor::new(cfg.predictor)?;
        let confirmation = TransmitConfirmation::new(cfg.transmit);
        let plausibility = ActuatorPlausibility::new(cfg.plausibility, &profile);
        let mut verifier = verifier;
        let own: Vec<String> = signer.iter().map(|s| s.sender().to_owned()).collect();
        verifier.bind_roles(&cfg.link.master_ids, &own)?;
        let mut s = Self {
            cfg,
            profile,
            ltp,
            claimer,
            feedback: Feedback::default(),
            gate,
            predictor,
            mode: Mode::Idle,
            verifier,
            signer: signer.map_or(ReplySigner::Plain, ReplySigner::Signed),
            tsc1_counter: 0,
            next_tsc1: 0.0,
            next_tc1: 0.0,
            next_agsc: 0.0,
            last_tick: None,
            last_cmd: Command::Silent,
            frozen_ref: None,
            trace: ControlTrace::default(),
            counts: SlaveCounts::default(),
            log: LogLimits::default(),
            confirmation,
            plausibility,
            last_master_rx: None,
            last_status_rx: None,
            report: LinkReport::default(),
        };
        s.refresh_whitelist();
        Ok(s)
    }

    /// The identifiers we may send from `sa`: TSC1 to the engine, TC1 to the transmission,
    /// the guidance command to the steering controller.
    fn whitelist_for(&self, sa: u8) -> Vec<u32> {
        let e = &self.cfg.ecus;
        vec![
            dbc::j1939::with_addresses(Tsc1::ID, sa, e.engine),
            dbc::j1939::with_addresses(Tc1::ID, sa, e.transmission),
            dbc::j1939::with_addresses(Agsc::ID, sa, e.steering),
        ]
    }

    fn refresh_whitelist(&mut self) {
        let ids = self
            .claimer
            .address()
            .map(|sa| self.whitelist_for(sa))
            .unwrap_or_default();
        self.gate.set_whitelist(ids);
    }

    /// Start the address claim (J1939-81): the first frames to send.
    pub fn start(&mut self, t: f64) -> Vec<Frame> {
        let out = self.claimer.start(t);
        self.sent(&out, t);
        out
    }

    /// Count frames handed to the bus and await their echoes.
    fn sent(&mut self, out: &[Frame], t: f64) {
        self.counts.frames_out += out.len() as u64;
        for f in out {
            let command = f.is_extended()
                && matches!(dbc::j1939::pgn_of(f.id()), Tsc1::PGN | Tc1::PGN | Agsc::PGN);
            self.confirmation.on_sent(f, t, command);
        }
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
        let status_age = self.last_status_rx.map_or(f64::INFINITY, |rx| t - rx);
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

    /// A received CAN frame. Returns frames to send at once (address-claim answers).
    pub fn on_frame(&mut self, frame: &Frame, t: f64) -> Vec<Frame> {
        // Our own frame back from the bus: the confirmation, not another node's frame.
        if self.confirmation.on_received(frame, t) {
            return Vec::new();
        }
        self.counts.frames_in += 1;
        let before = self.claimer.address();
        let mut out = self.claimer.on_frame(frame, t);
        out.extend(crate::request_nack::nack_for(frame, self.claimer.address()));
        if self.claimer.address() != before {
            self.refresh_whitelist();
            if self.claimer.address().is_none() {
                self.disengage(t, Reason::NoAddress);
            }
        }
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
        self.sent(&out, t);
        out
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

    /// The first safety precondition that fails at `t`.
    fn fault(&self, t: f64) -> Option<Reason> {
        if !self.claimer.may_transmit(t) {
            return Some(Reason::NoAddress);
        }
        // Liveness on our own clock: the time since an authenticated master datagram was
        // received; the master's stamp only feeds the predictor.
        let age = match (self.last_master_rx, self.predictor.last_status()) {
            (Some(rx), Some(_)) => t - rx,
            _ => f64::INFINITY,
        };
        let alive = age <= self.cfg.link.master_timeout_s(); // false for NaN
        if !alive {
            return Some(Reason::MasterTimeout { age_s: age });
        }
        if let Some(k) = self
            .feedback
            .first_stale(t, self.cfg.safety.feedback_periods)
        {
            return Some(Reason::FeedbackStale {
                message: k.def().name,
            });
        }
        if let Some(c) = self
            .feedback
            .steering_status
            .as_ref()
            .and_then(|s| crate::operator_override::override_cause(s, &self.cfg.operator))
        {
            return Some(Reason::OperatorOverride(c));
        }
        if let Some(run) = self.confirmation.lost_run() {
            return Some(Reason::CommandsNotReachingBus {
                lost_in_row: run.lost_in_row,
                for_s: t - run.since_t,
            });
        }
        None
    }

    /// The read-back checks of one control period: commands confirmed by their echoes, and
    /// actuators that obey the command that was on the bus.
    fn read_back(&mut self, t: f64, dt: f64) -> Option<Reason> {
        // Expire overdue echoes; a run of lost commands is reported by `fault`.
        let _ = self.confirmation.poll(t);
        if !self.gate.is_engaged() {
            self.plausibility.reset();
            return None;
        }
        let Command::Control {
            rpm,
            gear,
            curvature_per_m,
        } = self.last_cmd
        else {
            // Nothing commanded yet in this engagement: references start at the next period.
            self.plausibility.reset();
            return None;
        };
        let rb = ReadBack {
            commanded_curvature_per_m: curvature_per_m,
            commanded_rpm: rpm,
            commanded_gear: gear,
            measured_curvature_per_m: self.feedback.curvature_per_m,
            measured_rpm: self.feedback.engine_rpm,
            measured_gear: self.feedback.current_gear,
            engine_controller: self.feedback.engine_controller,
            our_address: self.claimer.address(),
        };
        self.plausibility
            .check(t, dt, &rb)
            .map(Reason::ActuatorImplausible)
    }

    /// Actuator plausibility settings in force.
    pub fn plausibility(&self) -> &ActuatorPlausibility {
        &self.plausibility
    }

    fn geometry(&self) -> VehicleGeometry {
        VehicleGeometry {
            wheelbase_m: self.profile.wheelbase_m(),
            cog_to_rear_axle_m: self.profile.vehicle.cog_to_rear_axle_m,
            max_steer_rad: self.profile.steering.max_angle_rad,
        }
    }

    /// A received datagram from the master link. Returns the signed reply to send back.
    pub fn on_datagram(&mut self, bytes: &[u8], t: f64) -> Option<String> {
        let verified = match self.verifier.verify(bytes) {
            Ok(v) => v,
            Err(e) => {
                self.counts.datagrams_rejected += 1;
                self.rate_limited_warn_with(t, LogKind::DatagramRejected, || {
                    format!("dropped datagram: {e}")
                });
                return None;
            }
        };
        // The stamp is the master's clock: far ahead of ours is a wrong (or hostile) clock,
        // far behind is a datagram from before a restart (replayed). Neither keeps us alive.
        let stamp = verified.message.t();
        let lk = &self.cfg.link;
        if stamp - t > lk.max_stamp_ahead_s {
            self.report.stamp_ahead += 1;
            self.counts.datagrams_rejected += 1;
            let text = format!(
                "dropped datagram from {}: stamp {stamp:.3} is {:.3} s ahead of our clock",
                verified.sender,
                stamp - t
            );
            self.rate_limited_warn(t, LogKind::StampAhead, &text);
            return None;
        }
        if t - stamp > lk.max_stamp_age_s {
            self.report.stamp_stale += 1;
            self.counts.datagrams_rejected += 1;
            let text = format!(
                "dropped datagram from {}: stamp {stamp:.3} is {:.3} s old",
                verified.sender,
                t - stamp
            );
            self.rate_limited_warn(t, LogKind::StampStale, &text);
            return None;
        }
        self.counts.datagrams_ok += 1;
        self.last_master_rx = Some(self.last_master_rx.map_or(t, |l| l.max(t)));
        let reply = self.apply(verified.message, t);
        let reply = reply?;
        match &mut self.signer {
            ReplySigner::Signed(s) => s.sign(&reply).ok(),
            ReplySigner::Plain => reply.format().ok(),
        }
    }

    /// The slave's pose in WGS84 for SG and S answers (the field origin while GNSS is absent).
    fn situation(&self) -> (f64, f64, f64) {
        match self.pose() {
            Some(p) => {
                let (lat, lon) = self.ltp.to_wgs84(p.x, p.y);
                (lat, lon, p.heading.to_degrees().rem_euclid(360.0) % 360.0)
            }
            None => (self.cfg.origin.lat_deg, self.cfg.origin.lon_deg, 0.0),
        }
    }

    /// Apply one verified message; commands engage through the gate.
    fn apply(&mut self, msg: LinkMessage, t: f64) -> Option<LinkMessage> {
        match msg {
            LinkMessage::MasterState {
                t: stamp,
                lat_deg,
                lon_deg,
                heading_deg,
                speed_mps,
            } => {
                let (x, y) = self.ltp.from_wgs84(lat_deg, lon_deg);
                let status = MasterStatus {
                    stamp_t: stamp,
                    pose: Pose {
                        x,
                        y,
                        heading: crate::control::wrap_angle(heading_deg.to_radians()),
                    },
                    speed: speed_mps,
                };
                match self.predictor.update(status, t) {
                    Ok(()) => self.last_status_rx = Some(t),
                    Err(e) => self.rate_limited_warn(
                        t,
                        LogKind::StatusRejected,
                        &format!("master status rejected: {e}"),
                    ),
                }
                // After a link timeout the slave tells the master it stands (SS) on each of
                // its statuses; the master re-issues its command, and only that fresh command
                // engages again (never after CS, never by itself).
                matches!(
                    self.gate.state(),
                    GateState::Disengaged(Reason::MasterTimeout { .. })
                )
                .then_some(LinkMessage::StopStatus { t: stamp })
            }
            LinkMessage::GotoCommand {
                t: tm,
                lat_deg,
                lon_deg,
                heading_deg,
            } => {
                let (x, y) = self.ltp.from_wgs84(lat_deg, lon_deg);
                let target = Pose {
                    x,
                    y,
                    heading: crate::control::wrap_angle(heading_deg.to_radians()),
                };
                if let Some(start) = self.pose() {
                    let mut gcfg = self.cfg.goto;
                    gcfg.max_steer_rad =
                        gcfg.max_steer_rad.min(self.profile.steering.max_angle_rad);
                    match GotoController::to_target(start, target, gcfg) {
                        Ok(g) => {
                            if self.engage(t) {
                                self.mode = Mode::Goto(Box::new(g));
                            }
                        }
                        Err(e) => self.rate_limited_warn(
                            t,
                            LogKind::CommandRefused,
                            &format!("GOTO refused: {e}"),
                        ),
                    }
                } else {
                    self.rate_limited_warn(
                        t,
                        LogKind::CommandRefused,
                        "GOTO refused: no GNSS pose",
                    );
                }
                let (lat, lon, h) = self.situation();
                Some(LinkMessage::GotoStatus {
                    t: tm,
                    lat_deg: lat,
                    lon_deg: lon,
                    heading_deg: h,
                })
            }
            LinkMessage::FollowCommand {
                t: tm,
                distance_m,
                offset_angle_deg,
            } => {
                let controller: Result<Box<dyn FollowController + Send>, _> =
                    match self.cfg.follow.law {
                        FollowLaw::Smc => SlidingModeFollow::new(self.cfg.follow.smc)
                            .map(|c| Box::new(c) as Box<dyn FollowController + Send>),
                        FollowLaw::Pd => PdFollow::new(self.cfg.follow.pd)
                            .map(|c| Box::new(c) as Box<dyn FollowController + Send>),
                    };
                match controller {
                    Ok(c) => {
                        if self.engage(t) {
                            self.mode = Mode::Follow {
                                controller: c,
                                d_m: distance_m,
                                gamma_rad: offset_angle_deg.to_radians(),
                            };
                        }
                    }
                    Err(e) => self.rate_limited_warn(
                        t,
                        LogKind::CommandRefused,
                        &format!("FOLLOW refused: {e}"),
                    ),
                }
                Some(LinkMessage::FollowStatus {
                    t: tm,
                    distance_m,
                    offset_angle_deg,
                })
            }
            LinkMessage::StopCommand { t: tm } => {
                self.disengage(t, Reason::StopCommand);
                self.mode = Mode::Idle;
                Some(LinkMessage::StopStatus { t: tm })
            }
            LinkMessage::SituationRequest { t: tm } => {
                let (lat, lon, h) = self.situation();
                Some(LinkMessage::Situation {
                    t: tm,
                    lat_deg: lat,
                    lon_deg: lon,
                    heading_deg: h,
                })
            }
            // Status messages travel slave -> master; a slave ignores them.
            LinkMessage::GotoStatus { .. }
            | LinkMessage::FollowStatus { .. }
            | LinkMessage::StopStatus { .. }
            | LinkMessage::Situation { .. } => None,
        }
    }

    /// The GNSS-vs-wheels plausibility check: position frozen while the wheels turn.
    fn gnss_frozen(&mut self, t: f64) -> Option<Reason> {
        let s = self.cfg.safety;
        let v = self.feedback.wheel_speed_mps.unwrap_or(0.0);
        let Some((x, y)) = self.feedback.position else {
            self.frozen_ref = None;
            return None;
        };
        if v.abs() < s.frozen_gnss_speed_mps {
            self.frozen_ref = None;
            return None;
        }
        match self.frozen_ref {
            None => {
                self.frozen_ref = Some((t, x, y));
                None
            }
            Some((t0, x0, y0)) => {
                let moved = ((x - x0).powi(2) + (y - y0).powi(2)).sqrt();
                if moved >= s.frozen_gnss_min_move_m {
                    self.frozen_ref = Some((t, x, y));
                    None
                } else if t - t0 >= s.frozen_gnss_window_s {
                    Some(Reason::GnssFrozen {
                        wheel_speed_mps: v,
                        moved_m: moved,
                    })
                } else {
                    None
                }
            }
        }
    }

    /// The pose dead-reckoned from the last GNSS fix to `t` with the wheel speed: a fix is up
    /// to one period (100 ms) old when the control period runs.
    pub fn pose_at(&self, t: f64) -> Option<Pose> {
        let p = self.pose()?;
        let age = self
            .feedback
            .position_t
            .map_or(0.0, |pt| (t - pt).clamp(0.0, 0.5));
        let v = self.feedback.wheel_speed_mps.unwrap_or(0.0);
        Some(Pose {
            x: p.x + v * age * p.heading.sin(),
            y: p.y + v * age * p.heading.cos(),
            heading: p.heading,
        })
    }

    fn wish(&mut self, t: f64, dt: f64) -> Result<Option<Wish>, String> {
        let Some(pose) = self.pose_at(t) else {
            return Ok(None);
        };
        let speed = self.feedback.wheel_speed_mps.unwrap_or(0.0);
        let master = self.predictor.predict(t, self.cfg.link_latency_s);
        let geometry = self.geometry();
        let (steer, v_wish, risk, lat, spacing) = match &mut self.mode {
            Mode::Idle => return Ok(None),
            Mode::Goto(g) => {
                let out = g
                    .step(&pose, speed, master.as_ref(), t)
                    .map_err(|e| e.to_string())?;
                if out.done {
                    return Err("arrived".into());
                }
                (
                    out.steer_rad,
                    out.speed_mps,
                    out.risk,
                    out.lateral_error,
                    0.0,
                )
            }
            Mode::Follow {
                controller,
                d_m,
                gamma_rad,
            } => {
                let Some(m) = master else { return Ok(None) };
                let input = FollowInput {
                    slave: VehicleMotion {
                        pose,
                        speed_mps: speed,
                        yaw_rate_radps: speed * self.feedback.curvature_per_m.unwrap_or(0.0),
                    },
                    master: VehicleMotion {
                        pose: m.pose,
                        speed_mps: m.speed,
                        yaw_rate_radps: m.yaw_rate,
                    },
                    d_m: *d_m,
                    gamma_rad: *gamma_rad,
                    geometry,
                };
                let out = controller.step(&input, dt);
                (
                    out.steer_rad,
                    out.speed_mps,
                    0.0,
                    out.lateral_error,
                    out.spacing_error,
                )
            }
        };
        let current_gear = self.feedback.current_gear.unwrap_or(0);
        let setting = if v_wish <= 0.0 {
            dbc::drivetrain::Setting {
                rpm: self.profile.engine.idle_rpm,
                gear: 0,
                speed: 0.0,
            }
        } else {
            self.profile
                .drivetrain
                .nearest_reachable(v_wish, current_gear.max(1))
        };
        let kappa = steer.tan() / geometry.wheelbase_m;
        self.trace = ControlTrace {
            t,
            steer_rad: steer,
            speed_mps: v_wish,
            risk,
            lateral_error: lat,
            spacing_error: spacing,
            ..self.trace
        };
        Ok(Some(Wish {
            rpm: setting.rpm,
            gear: setting.gear,
            curvature_per_m: kappa,
        }))
    }

    /// One control period at time `t`: safety checks, control, and the frames that are due.
    pub fn tick(&mut self, t: f64) -> Vec<Frame> {
        let dt = self
            .last_tick
            .map_or(self.cfg.control_period_s, |l| (t - l).max(0.0));
        self.last_tick = Some(t);
        let mut out = self.claimer.poll(t);
        if self.claimer.address().is_some() {
            self.refresh_whitelist();
        }
        let read_back = self.read_back(t, dt);
        if self.gate.is_engaged() {
            let fault = self.fault(t).or(read_back).or_else(|| self.gnss_frozen(t));
            if let Some(r) = fault {
                self.disengage(t, r);
                self.mode = Mode::Idle;
            }
        }
        let wish = if self.gate.is_engaged() {
            match self.wish(t, dt) {
                Ok(w) => w,
                Err(e) => {
                    let reason = if e == "arrived" {
                        Reason::Arrived
                    } else {
                        Reason::ControlFault(e)
                    };
                    self.disengage(t, reason);
                    self.mode = Mode::Idle;
                    None
                }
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
            self.next_tsc1 = t;
            self.next_tc1 = t;
            self.next_agsc = t;
        }
        if cmd != Command::Silent && self.claimer.may_transmit(t) {
            self.emit(cmd, t, &mut out);
        }
        self.sent(&out, t);
        out
    }

    fn due(next: &mut f64, t: f64, period: f64) -> bool {
        if t + 1e-9 >= *next {
            *next += period;
            // Late by a period or more: restart the period from now (same tolerance as above,
            // or a period exactly one late sends twice, 10 ms apart).
            if *next <= t + 1e-9 {
                *next = t + period;
            }
            true
        } else {
            false
        }
    }

    fn emit(&mut self, cmd: Command, t: f64, out: &mut Vec<Frame>) {
        let Some(sa) = self.claimer.address() else {
            return;
        };
        let e = self.cfg.ecus;
        let (rpm, gear, kappa, control) = match cmd {
            Command::Control {
                rpm,
                gear,
                curvature_per_m,
            } => (rpm, gear, curvature_per_m, true),
            _ => (self.profile.engine.idle_rpm, 0, 0.0, false),
        };
        let mut frames = Vec::new();
        if Self::due(&mut self.next_tsc1, t, f64::from(Tsc1::CYCLE_MS) / 1000.0) {
            let m = Tsc1 {
                override_ctrl_mode: if control {
                    Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL
                } else {
                    Tsc1::OVERRIDE_CTRL_MODE_OVERRIDE_DISABLED
                },
                req_speed_ctrl_cond: Sig::Value(0.0),
                override_ctrl_mode_priority: Tsc1::OVERRIDE_CTRL_MODE_PRIORITY_MEDIUM,
                req_speed: if control {
                    Sig::Value(rpm)
                } else {
                    Sig::NotAvailable
                },
                req_torque: Sig::NotAvailable,
                transmission_rate: Sig::NotAvailable,
                control_purpose: Sig::Value(0.0),
                msg_counter: Sig::Value(0.0),
                msg_checksum: Sig::Value(0.0),
            };
            frames.push(tsc1_checksum::sealed_frame(
                &m,
                sa,
                e.engine,
                self.tsc1_counter,
            ));
            self.tsc1_counter = tsc1_checksum::next_counter(self.tsc1_counter);
        }
        if Self::due(&mut self.next_tc1, t, f64::from(Tc1::CYCLE_MS) / 1000.0) {
            let m = Tc1 {
                gear_shift_inhibit_req: Tc1::GEAR_SHIFT_INHIBIT_REQ_ALLOWED,
                torq_conv_lockup_disable_req: Sig::NotAvailable,
                disengage_driveline_req: if control {
                    Tc1::DISENGAGE_DRIVELINE_REQ_ALLOW_ENGAGE
                } else {
                    Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE
                },
                reverse_gear_shift_inhibit_req: Sig::Value(1.0),
                req_percent_clutch_slip: Sig::NotAvailable,
                req_gear: Sig::Value(f64::from(gear)),
            };
            frames.push(m.to_frame(sa, e.transmission));
        }
        if Self::due(&mut self.next_agsc, t, f64::from(Agsc::CYCLE_MS) / 1000.0) {
            let m = Agsc {
                commanded_curvature: Sig::Value((kappa * 1000.0).clamp(-8032.0, 8031.75)),
                curvature_cmd_status: if control {
                    Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER
                } else {
                    Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER
                },
            };
            frames.push(m.to_frame(sa, e.steering));
        }
        for f in frames {
            match f {
                Ok(frame) if self.gate.allow(frame.id()) => out.push(frame),
                Ok(frame) => self.rate_limited_warn(
                    t,
                    LogKind::Transmit,
                    &format!("whitelist blocked 0x{:08X}", frame.id()),
                ),
                Err(e) => self.rate_limited_warn(
                    t,
                    LogKind::Transmit,
                    &format!("command not encoded: {e}"),
                ),
            }
        }
    }

    /// The process is stopping (`cause`): disengage, and if this gateway ever commanded the
    /// tractor and its claim stands, one round of release frames now — TSC1 override disabled,
    /// TC1 neutral with the driveline disengaged, AGSC not intended to steer with curvature 0.
    /// Nothing else is to be sent after them (address-claim answers excepted).
    pub fn shutdown(&mut self, t: f64, cause: StopCause) -> Vec<Frame> {
        self.gate.disengage(t, Reason::Shutdown(cause));
        self.mode = Mode::Idle;
        let mut out = Vec::new();
        if *self.gate.state() == GateState::Silent || !self.claimer.may_transmit(t) {
            return out;
        }
        self.next_tsc1 = t;
        self.next_tc1 = t;
        self.next_agsc = t;
        self.last_cmd = Command::Release;
        self.emit(Command::Release, t, &mut out);
        self.sent(&out, t);
        out
    }

    /// The control period of the configuration, s.
    pub fn control_period_s(&self) -> f64 {
        self.cfg.control_period_s
    }

    /// Which feedback kinds are stale now (for status displays).
    pub fn stale_feedback(&self, t: f64) -> Vec<FeedbackKind> {
        FeedbackKind::ALL
            .into_iter()
            .filter(|k| {
                self.feedback
                    .is_stale(*k, t, self.cfg.safety.feedback_periods)
            })
            .collect()
    }
}
