//! The scenario runner's lockstep loop over the embedded bus: master (bench clock), plant and
//! gateway as three nodes exchanging real frames and real datagrams, exactly as the three
//! processes do on vcan0.

use crate::master::{LinkEvent, LinkModel, MasterLink, MasterNode, MasterRow, MasterSim};
use crate::scenario::{Avoid, Command, Scenario};
use dbc::Frame;
use dbc::bus::Bus;
use dbc::embedded_bus::{LocalBus, LocalEndpoint};
use dbc::geo::LocalTangentPlane;
use dbc::profile::TractorProfile;
use gateway::config::{FollowLaw, GatewayConfig};
use gateway::control::{AvoidanceMode, Operation};
use gateway::link::{Key, Signer, Verifier};
use gateway::lockstep::{GatewayNode, TraceRow};
use gateway::slave::Slave;
use plant_vcan::lockstep::{PlantNode, TruthRow};
use plant_vcan::{FaultConfig, PlantConfig, PlantEcus};

/// Address the plant's and gateway's sync frames carry.
pub const PLANT_SYNC_SA: u8 = 0xF7;
/// Address the gateway's sync frames carry.
pub const GATEWAY_SYNC_SA: u8 = 0xF8;

/// A run failure.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// Setting up a node failed.
    #[error("setup: {0}")]
    Setup(String),
    /// The lockstep stalled (a node did not finish its step).
    #[error("lockstep stalled at step {0}")]
    Stalled(u32),
}

/// Options of one run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// FOLLOW law.
    pub law: FollowLaw,
    /// Faults injected in the plant.
    pub faults: FaultConfig,
    /// Key for the link (None = insecure plain text).
    pub key: Option<Key>,
    /// Keep every frame (for trace comparison).
    pub capture: bool,
    /// Gateway configuration to start from.
    pub config: GatewayConfig,
    /// Stop the master link (silence) from this time on (fault tests).
    pub master_silent_from_s: Option<f64>,
    /// From this time on the gateway's frames are accepted by its endpoint but never delivered
    /// (nor echoed); the bench-sync frames still go (fault tests), s.
    pub gateway_tx_vanish_from_s: Option<f64>,
    /// A lossy, jittery WLAN instead of the scenario's fixed delay (fault tests).
    pub link_model: Option<LinkModel>,
    /// With the sync as frames: the gateway takes each Tick after the plant's answer to it (its
    /// feedback and PlantDone), as on vcan0 when the clock's frame reaches the plant's socket
    /// first and the plant, on the other CPU, answers before the gateway's socket gets the Tick.
    pub tick_reaches_gateway_last: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            law: FollowLaw::Smc,
            faults: FaultConfig::default(),
            key: None,
            capture: false,
            config: GatewayConfig::default(),
            master_silent_from_s: None,
            gateway_tx_vanish_from_s: None,
            link_model: None,
            tick_reaches_gateway_last: false,
        }
    }
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct RunOutput {
    /// Master truth per step.
    pub master: Vec<MasterRow>,
    /// Plant truth per step.
    pub plant: Vec<TruthRow>,
    /// Gateway trace per step.
    pub gateway: Vec<TraceRow>,
    /// Every frame on the bus, in order (if captured).
    pub frames: Vec<Frame>,
    /// Gate transitions (time, text).
    pub transitions: Vec<(f64, String)>,
    /// Replies the master received.
    pub replies: u64,
    /// Every datagram through the link model (empty without one).
    pub link_events: Vec<LinkEvent>,
    /// Commands the master re-issued after the slave's link-timeout SS.
    pub reissued: u64,
    /// The gateway's link and safe-state counters.
    pub report: gateway::counters::LinkReport,
}

/// The gateway configuration a scenario implies.
pub fn gateway_config(sc: &Scenario, base: &GatewayConfig, law: FollowLaw) -> GatewayConfig {
    let mut cfg = base.clone();
    cfg.control_period_s = sc.dt_s;
    cfg.link_latency_s = sc.link_delay_s;
    cfg.command_profile = sc.command_profile;
    cfg.follow.law = law;
    // GOTO settings for a GOTO, first or second (`leave`, issue 13).
    let goto = |c: &Command| matches!(c, Command::Goto { .. });
    if goto(&sc.command) || sc.leave.is_some_and(|l| goto(&l.command)) {
        cfg.goto.cruise_speed_mps = sc.goto.cruise_mps;
        cfg.goto.risk.sigma_x_m = sc.goto.sigma_x_m;
        cfg.goto.risk.sigma_y_m = sc.goto.sigma_y_m;
        match sc.goto.avoidance {
            Avoid::None => {
                cfg.goto.operation = Operation::Tillage;
                cfg.goto.avoidance_mode = AvoidanceMode::None;
            }
            Avoid::SlowDown => {
                cfg.goto.operation = Operation::Tillage;
                cfg.goto.avoidance_mode = AvoidanceMode::SlowDown;
            }
            Avoid::ChangePathway => {
                cfg.goto.operation = Operation::Transport;
                cfg.goto.avoidance_mode = AvoidanceMode::ChangePathway;
            }
        }
    }
    cfg
}

/// The plant set-up a scenario implies (initial pose and speed, held until engaged).
pub fn plant_for(
    sc: &Scenario,
    profile: &TractorProfile,
    cfg: &GatewayConfig,
    faults: FaultConfig,
) -> Result<PlantEcus, RunError> {
    let pc = PlantConfig {
        origin_lat_deg: cfg.origin.lat_deg,
        origin_lon_deg: cfg.origin.lon_deg,
        faults,
        hold_until_commanded: true,
        // The isobus-tecu profile needs the tractor ECU on the bus.
        tractor_ecu: cfg.command_profile.uses_tecu().then_some(cfg.ecus.tecu),
        ..PlantConfig::default()
    };
    let mut plant =
        PlantEcus::new(profile.clone(), pc).map_err(|e| RunError::Setup(e.to_string()))?;
    plant
        .set_pose(sc.slave.x, sc.slave.y, sc.slave.heading_deg.to_radians())
        .map_err(|e| RunError::Setup(e.to_string()))?;
    if sc.slave.speed_mps > 0.0 {
        let s = profile.drivetrain.nearest(sc.slave.speed_mps);
        plant
            .set_drive(s.rpm, s.gear)
            .map_err(|e| RunError::Setup(e.to_string()))?;
    }
    Ok(plant)
}

/// The bench key of the scenario runner and the tests (never used by a real gateway, which
/// refuses to start without a key file of its own).
pub fn bench_key() -> Result<Key, RunError> {
    let mut b = [0u8; 32];
    for (i, x) in b.iter_mut().enumerate() {
        *x = (i as u8).wrapping_mul(37).wrapping_add(11);
    }
    Key::from_bytes(b).map_err(|e| RunError::Setup(e.to_string()))
}

/// Run `sc` in lockstep over the embedded bus.
pub fn run_embedded(sc: &Scenario, opts: &RunOptions) -> Result<RunOutput, RunError> {
    let mut run = EmbeddedRun::new(sc, opts)?;
    for k in 0..=run.steps() {
        run.step(k)?;
    }
    run.finish()
}

/// One lockstep run over the embedded bus, step by step (what [`run_embedded`] drives; a
/// benchmark or an allocation count can drive it one step at a time). Frames pass through one
/// reused buffer: after warm-up a step allocates nothing.
///
/// The lockstep sync (`dbc::bench_sync`) never goes on a real bus here, so it is passed as
/// in-process events in the order the frames would have arrived, and never encoded — except
/// with [`RunOptions::capture`], where the bus capture is to hold every frame the three
/// processes would exchange on vcan0: then the sync frames go on the bus as there. Both ways
/// give the same run (a test compares them).
pub struct EmbeddedRun {
    bus: LocalBus,
    m_ep: LocalEndpoint,
    p_ep: LocalEndpoint,
    g_ep: LocalEndpoint,
    master: MasterNode,
    plant: PlantNode,
    gw: GatewayNode,
    steps: u32,
    dt: f64,
    master_silent_from_s: Option<f64>,
    gateway_tx_vanish_from_s: Option<f64>,
    /// Sync as frames on the bus (with a capture) or as in-process events.
    sync_frames: bool,
    /// See [`RunOptions::tick_reaches_gateway_last`].
    tick_reaches_gateway_last: bool,
    /// Datagrams the master sent in the last step.
    last_datagrams: usize,
    /// The frames one node hands to the bus (reused).
    out: Vec<Frame>,
}

impl std::fmt::Debug for EmbeddedRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EmbeddedRun")
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

fn bus_error(e: dbc::bus::BusError) -> RunError {
    RunError::Setup(e.to_string())
}

impl EmbeddedRun {
    /// Master, plant and gateway of `sc` on a new in-process bus, before step 0.
    pub fn new(sc: &Scenario, opts: &RunOptions) -> Result<Self, RunError> {
        let profile =
            TractorProfile::default_profile().map_err(|e| RunError::Setup(e.to_string()))?;
        let cfg = gateway_config(sc, &opts.config, opts.law);
        let ltp = LocalTangentPlane::new(cfg.origin.lat_deg, cfg.origin.lon_deg, 0.0)
            .map_err(|e| RunError::Setup(e.to_string()))?;
        let (verifier, slave_signer, master_link) = match &opts.key {
            Some(k) => (
                Verifier::new(k.clone()),
                Some(
                    Signer::new("slave1", k.clone(), 1)
                        .map_err(|e| RunError::Setup(e.to_string()))?,
                ),
                MasterLink::Signed(
                    Signer::new("master1", k.clone(), 1)
                        .map_err(|e| RunError::Setup(e.to_string()))?,
                ),
            ),
            None => (Verifier::insecure(), None, MasterLink::Plain),
        };
        let slave = Slave::new(cfg.clone(), profile.clone(), verifier, slave_signer, 0.0)
            .map_err(|e| RunError::Setup(e.to_string()))?;
        let plant = plant_for(sc, &profile, &cfg, opts.faults)?;
        let bus = LocalBus::new();
        if opts.capture {
            bus.start_capture();
        }
        let m_ep = bus.endpoint();
        let p_ep = bus.endpoint();
        let mut g_ep = bus.endpoint();
        // The gateway reads its own frames back (CAN_RAW_RECV_OWN_MSGS on vcan0).
        g_ep.set_receive_own(true);
        let mut sim = MasterSim::new(sc, ltp);
        match &opts.key {
            Some(k) => sim.set_reply_verifier(
                Verifier::with_allowed_senders(k.clone(), &["slave1"])
                    .map_err(|e| RunError::Setup(e.to_string()))?,
            ),
            None => sim.accept_plain_replies(),
        }
        if let Some(m) = opts.link_model {
            sim.set_link_model(m);
        }
        let steps = sc.steps();
        let rows = usize::try_from(steps).unwrap_or(0).saturating_add(1);
        let mut master = MasterNode::new(sim, master_link, sc.dt_s);
        master.reserve(rows);
        let sync_frames = opts.capture;
        let mut plant = PlantNode::new(plant, sc.dt_s, PLANT_SYNC_SA, true);
        plant.reserve(rows);
        plant.set_sync_frames(sync_frames);
        let mut gw = GatewayNode::new(slave, sc.dt_s, GATEWAY_SYNC_SA, true);
        gw.reserve(rows);
        gw.set_sync_frames(sync_frames);
        Ok(Self {
            bus,
            m_ep,
            p_ep,
            g_ep,
            master,
            plant,
            gw,
            steps,
            dt: sc.dt_s,
            master_silent_from_s: opts.master_silent_from_s,
            gateway_tx_vanish_from_s: opts.gateway_tx_vanish_from_s,
            sync_frames,
            tick_reaches_gateway_last: opts.tick_reaches_gateway_last,
            last_datagrams: 0,
            out: Vec::with_capacity(64),
        })
    }

    /// Datagrams the master sent in the last step (status, commands, requests).
    pub fn last_step_datagrams(&self) -> usize {
        self.last_datagrams
    }

    /// The last step (a run is steps `0..=steps()`).
    pub fn steps(&self) -> u32 {
        self.steps
    }

    /// Step `k`: the master's datagrams and tick, then every node drains its queue until the
    /// gateway has finished the step.
    pub fn step(&mut self, k: u32) -> Result<(), RunError> {
        let io = bus_error;
        let t = f64::from(k) * self.dt;
        if self.gateway_tx_vanish_from_s.is_some_and(|s| t >= s - 1e-9) {
            self.g_ep.set_vanish(Some(|f: &Frame| {
                dbc::bench_sync::Sync::from_frame(f).is_none()
            }));
        }
        let (dgs, tick) = self.master.begin_step(k);
        let silent = self.master_silent_from_s.is_some_and(|s| t >= s);
        self.last_datagrams = dgs.len();
        for d in dgs {
            if !silent {
                self.out.clear();
                self.gw.on_datagram(d.as_bytes(), &mut self.out);
                for f in &self.out {
                    self.g_ep.transmit(f).map_err(io)?;
                }
            }
        }
        if !self.sync_frames {
            return self.sync_as_events(k);
        }
        if let Some(t) = tick {
            self.m_ep.transmit(&t).map_err(io)?;
        }
        // Each node drains its queue; repeat until quiet so every answer is delivered.
        let mut done = false;
        for _round in 0..8 {
            let mut moved = false;
            while let Some(f) = self.p_ep.receive().map_err(io)? {
                moved = true;
                self.out.clear();
                self.plant.on_frame(&f, &mut self.out);
                for o in &self.out {
                    self.p_ep.transmit(o).map_err(io)?;
                }
            }
            let mut late_tick = None;
            while let Some(f) = self.g_ep.receive().map_err(io)? {
                moved = true;
                if self.tick_reaches_gateway_last
                    && matches!(
                        dbc::bench_sync::Sync::from_frame(&f),
                        Some(dbc::bench_sync::Sync::Tick { .. })
                    )
                {
                    late_tick = Some(f);
                    continue;
                }
                self.out.clear();
                self.gw.on_frame(&f, &mut self.out);
                for o in &self.out {
                    self.g_ep.transmit(o).map_err(io)?;
                }
            }
            if let Some(f) = late_tick {
                self.out.clear();
                self.gw.on_frame(&f, &mut self.out);
                for o in &self.out {
                    self.g_ep.transmit(o).map_err(io)?;
                }
            }
            while let Some(f) = self.m_ep.receive().map_err(io)? {
                moved = true;
                done |= self.master.on_frame(&f);
            }
            if done || !moved {
                break;
            }
        }
        for r in self.gw.drain_replies() {
            self.master.on_reply(r.as_bytes());
        }
        if done {
            Ok(())
        } else {
            Err(RunError::Stalled(k))
        }
    }

    /// The rest of step `k` with the sync as events, in the order its frames would arrive:
    /// the plant takes last step's commands, then the tick (its model step and feedback); the
    /// gateway takes its own echoes, the tick, the feedback, then the plant's done (its
    /// control period); the master's step is complete when the gateway's is.
    fn sync_as_events(&mut self, k: u32) -> Result<(), RunError> {
        let io = bus_error;
        let (step, datagrams) = self.master.awaited_tick().ok_or(RunError::Stalled(k))?;
        self.drain_gateway()?;
        self.out.clear();
        self.gw.on_tick(step, datagrams, &mut self.out);
        for o in &self.out {
            self.g_ep.transmit(o).map_err(io)?;
        }
        while let Some(f) = self.p_ep.receive().map_err(io)? {
            self.out.clear();
            self.plant.on_frame(&f, &mut self.out);
            for o in &self.out {
                self.p_ep.transmit(o).map_err(io)?;
            }
        }
        self.out.clear();
        self.plant.on_tick(step, &mut self.out);
        for o in &self.out {
            self.p_ep.transmit(o).map_err(io)?;
        }
        self.drain_gateway()?;
        self.out.clear();
        self.gw.on_plant_done(step, &mut self.out);
        for o in &self.out {
            self.g_ep.transmit(o).map_err(io)?;
        }
        // Its own frames back (CAN_RAW_RECV_OWN_MSGS), in the same step as on vcan0.
        self.drain_gateway()?;
        // The master reads nothing but the sync from the bus: its queue only needs emptying.
        while self.m_ep.receive().map_err(io)?.is_some() {}
        for r in self.gw.drain_replies() {
            self.master.on_reply(r.as_bytes());
        }
        if self.gw.done_step() == Some(step) && self.master.on_gateway_done(step) {
            Ok(())
        } else {
            Err(RunError::Stalled(k))
        }
    }

    /// The gateway takes every frame in its queue.
    fn drain_gateway(&mut self) -> Result<(), RunError> {
        while let Some(f) = self.g_ep.receive().map_err(bus_error)? {
            self.out.clear();
            self.gw.on_frame(&f, &mut self.out);
            for o in &self.out {
                self.g_ep.transmit(o).map_err(bus_error)?;
            }
        }
        Ok(())
    }

    /// The End frame and everything the run produced.
    pub fn finish(mut self) -> Result<RunOutput, RunError> {
        if let Some(e) = self.master.end_frame(self.steps) {
            self.m_ep.transmit(&e).map_err(bus_error)?;
        }
        let gw = &self.gw;
        Ok(RunOutput {
            master: self.master.truth().to_vec(),
            plant: self.plant.truth().to_vec(),
            gateway: gw.trace().to_vec(),
            frames: self.bus.take_capture(),
            transitions: gw.slave().gate().transitions().to_vec(),
            replies: self.master.replies(),
            link_events: self.master.sim.link_events().to_vec(),
            reissued: self.master.sim.reissued(),
            report: gw.slave().link_report(),
        })
    }
}
