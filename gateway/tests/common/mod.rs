//! Test rig: a `Slave` and a `PlantEcus` (plus an auxiliary node for contenders and injected
//! frames) on one `dbc::embedded_bus`, stepped in simulated time exactly like the scenario
//! runner: plant step, master datagrams, frame delivery, control period, delivery again.
#![allow(dead_code, clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use dbc::Frame;
use dbc::address_claim::AddressClaimer;
use dbc::bus::Bus;
use dbc::embedded_bus::{EmbeddedBus, EmbeddedEndpoint};
use dbc::j1939::{J1939Id, PGN_ADDRESS_CLAIMED, PGN_REQUEST, pgn_of};
use dbc::messages::{Agsc, Tc1, Tsc1};
use dbc::profile::TractorProfile;
use gateway::config::GatewayConfig;
use gateway::link::{Key, LinkMessage, Signer, Verifier};
use gateway::slave::Slave;
use plant_vcan::{FaultConfig, PlantConfig, PlantEcus};

/// Control period of every rig, s.
pub const DT: f64 = 0.01;

/// The bytes of the test key of the link (never a real one).
pub fn test_key_bytes() -> [u8; 32] {
    let mut b = [0u8; 32];
    for (i, x) in b.iter_mut().enumerate() {
        *x = (i as u8).wrapping_mul(29).wrapping_add(7);
    }
    b
}

/// The test key.
pub fn test_key() -> Key {
    Key::from_bytes(test_key_bytes()).unwrap()
}

/// An envelope around any payload text, authentic under `key` (HMAC-SHA256 over
/// `AUTH1 sender seq payload`), for malformed-but-authentic datagrams.
pub fn envelope(key: &[u8; 32], sender: &str, seq: u64, payload: &str) -> String {
    use hmac::{Hmac, KeyInit, Mac};
    let signed = format!("AUTH1 {sender} {seq} {payload}");
    let mut mac = <Hmac<sha2::Sha256> as KeyInit>::new_from_slice(key).unwrap();
    mac.update(signed.as_bytes());
    format!("{signed} {}", hex::encode(mac.finalize().into_bytes()))
}

/// Another key (the "wrong" one).
pub fn other_key() -> Key {
    Key::from_bytes([0x5A; 32]).unwrap()
}

/// The master: a straight run at constant speed, broadcasting `M` every `period_s`.
#[derive(Debug)]
pub struct MasterSim {
    pub signer: Signer,
    pub x0: f64,
    pub y0: f64,
    pub heading: f64,
    pub speed: f64,
    pub period_s: f64,
    pub on: bool,
    pub next: f64,
    pub last_sent: Option<f64>,
    /// The master's clock minus ours, s (a master clock running ahead > 0).
    pub stamp_offset_s: f64,
}

impl MasterSim {
    /// Master pose at `t` (straight line from (x0, y0) along `heading`).
    pub fn pose(&self, t: f64) -> (f64, f64) {
        (
            self.x0 + self.speed * t * self.heading.sin(),
            self.y0 + self.speed * t * self.heading.cos(),
        )
    }
}

/// Who sent a frame seen on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Node {
    Slave,
    Plant,
    Aux,
}

/// One frame on the bus with its time and sender.
#[derive(Debug, Clone, Copy)]
pub struct Seen {
    pub t: f64,
    pub from: Node,
    pub frame: Frame,
}

/// Options of a rig.
#[derive(Debug, Clone)]
pub struct RigOptions {
    pub cfg: GatewayConfig,
    pub faults: FaultConfig,
    pub slave_pose: (f64, f64, f64),
    pub slave_speed: f64,
    pub master: Option<(f64, f64, f64, f64)>,
    pub master_period_s: f64,
    pub key: Option<Key>,
    /// First sequence number of the slave's replies (the binary uses the wall clock in µs).
    pub slave_first_seq: u64,
    /// The tractor profile of slave and plant (`None`: `dbc/profiles/tractor.toml`).
    pub profile: Option<TractorProfile>,
}

impl Default for RigOptions {
    fn default() -> Self {
        Self {
            cfg: GatewayConfig::default(),
            faults: FaultConfig::default(),
            // The Fig. 13 geometry: d = 2 m, gamma = 45 deg, slave 0.5 m right of its target.
            slave_pose: (1.914, -1.414, 0.0),
            slave_speed: 0.5,
            master: Some((0.0, 0.0, 0.0, 1.0)),
            master_period_s: 0.1,
            key: Some(test_key()),
            slave_first_seq: 1,
            profile: None,
        }
    }
}

/// The rig.
#[derive(Debug)]
pub struct Rig {
    pub bus: EmbeddedBus,
    pub plant: PlantEcus,
    pub slave: Slave,
    pub master: Option<MasterSim>,
    pub profile: TractorProfile,
    plant_ep: EmbeddedEndpoint,
    slave_ep: EmbeddedEndpoint,
    aux_ep: EmbeddedEndpoint,
    pub aux_claimer: Option<AddressClaimer>,
    pub step: u64,
    pub seen: Vec<Seen>,
    pub replies: Vec<(f64, String)>,
    pub keep_plant_frames: bool,
    pub traces: Vec<gateway::slave::ControlTrace>,
    started: bool,
}

impl Rig {
    pub fn new(opts: RigOptions) -> Self {
        let profile = opts
            .profile
            .clone()
            .unwrap_or_else(|| TractorProfile::default_profile().unwrap());
        let (verifier, signer) = match &opts.key {
            Some(k) => (
                Verifier::new(k.clone()),
                Some(Signer::new("slave1", k.clone(), opts.slave_first_seq).unwrap()),
            ),
            None => (Verifier::insecure(), None),
        };
        let slave = Slave::new(opts.cfg.clone(), profile.clone(), verifier, signer, 0.0).unwrap();
        let pc = PlantConfig {
            origin_lat_deg: opts.cfg.origin.lat_deg,
            origin_lon_deg: opts.cfg.origin.lon_deg,
            faults: opts.faults,
            hold_until_commanded: true,
            ..PlantConfig::default()
        };
        let mut plant = PlantEcus::new(profile.clone(), pc).unwrap();
        let (x, y, h) = opts.slave_pose;
        plant.set_pose(x, y, h).unwrap();
        if opts.slave_speed > 0.0 {
            let s = profile.drivetrain.nearest(opts.slave_speed);
            plant.set_drive(s.rpm, s.gear).unwrap();
        }
        let master = opts.master.map(|(x0, y0, heading, speed)| MasterSim {
            signer: Signer::new("master1", opts.key.clone().unwrap_or_else(test_key), 1).unwrap(),
            x0,
            y0,
            heading,
            speed,
            period_s: opts.master_period_s,
            on: true,
            next: 0.0,
            last_sent: None,
            stamp_offset_s: 0.0,
        });
        let bus = EmbeddedBus::new();
        let plant_ep = bus.endpoint();
        let mut slave_ep = bus.endpoint();
        // The slave reads its own frames back (transmit confirmation), as on SocketCAN.
        slave_ep.set_receive_own(true);
        let aux_ep = bus.endpoint();
        Self {
            bus,
            plant,
            slave,
            master,
            profile,
            plant_ep,
            slave_ep,
            aux_ep,
            aux_claimer: None,
            step: 0,
            seen: Vec::new(),
            replies: Vec::new(),
            keep_plant_frames: false,
            traces: Vec::new(),
            started: false,
        }
    }

    /// Forget the capture except the slave's last address claim (which `check_limits` needs).
    pub fn clear_capture(&mut self) {
        let claim = self
            .seen
            .iter()
            .rev()
            .find(|s| s.from == Node::Slave && pgn_of(s.frame.id()) == PGN_ADDRESS_CLAIMED)
            .copied();
        self.seen.clear();
        self.seen.extend(claim);
    }

    /// Simulated time of the current step.
    pub fn t(&self) -> f64 {
        self.step as f64 * DT
    }

    fn send(&mut self, from: Node, frames: Vec<Frame>, t: f64) {
        for f in frames {
            let ep = match from {
                Node::Slave => &mut self.slave_ep,
                Node::Plant => &mut self.plant_ep,
                Node::Aux => &mut self.aux_ep,
            };
            ep.transmit(&f).unwrap();
            if from != Node::Plant || self.keep_plant_frames {
                self.seen.push(Seen { t, from, frame: f });
            }
        }
    }

    /// Start a contending ECU on the auxiliary node now.
    pub fn start_aux(&mut self, mut c: AddressClaimer) {
        let t = self.t();
        let out = c.start(t);
        self.aux_claimer = Some(c);
        self.send(Node::Aux, out, t);
    }

    /// Put a frame on the bus from the auxiliary node (delivered in this step, before the tick).
    pub fn inject(&mut self, frame: Frame) {
        let t = self.t();
        self.send(Node::Aux, vec![frame], t);
    }

    fn deliver(&mut self, t: f64) {
        for _ in 0..16 {
            let mut moved = false;
            while let Some(f) = self.plant_ep.receive().unwrap() {
                moved = true;
                let out = self.plant.on_frame(&f, t);
                self.send(Node::Plant, out, t);
            }
            while let Some(f) = self.slave_ep.receive().unwrap() {
                moved = true;
                let mut out = Vec::new();
                self.slave.on_frame(&f, t, &mut out);
                self.send(Node::Slave, out, t);
            }
            while let Some(f) = self.aux_ep.receive().unwrap() {
                moved = true;
                if let Some(c) = self.aux_claimer.as_mut() {
                    let out = c.on_frame(&f, t);
                    self.send(Node::Aux, out, t);
                }
            }
            if !moved {
                break;
            }
        }
    }

    /// Hand a datagram to the slave now; its reply (if any) is kept and returned.
    pub fn datagram(&mut self, bytes: &[u8]) -> Option<String> {
        let t = self.t();
        let r = self.slave.on_datagram(bytes, t).map(|d| d.to_string());
        if let Some(r) = &r {
            self.replies.push((t, r.clone()));
        }
        r
    }

    /// A message signed by the master, handed to the slave now.
    pub fn command(&mut self, m: LinkMessage) -> Option<String> {
        let d = self.sign(m);
        self.datagram(d.as_bytes())
    }

    /// Sign a message with the master's signer (consumes a sequence number).
    pub fn sign(&mut self, m: LinkMessage) -> String {
        self.master
            .as_mut()
            .unwrap()
            .signer
            .sign(&m)
            .unwrap()
            .to_string()
    }

    /// The `M` message of the master at `t`.
    pub fn master_state(&self, t: f64) -> LinkMessage {
        let m = self.master.as_ref().unwrap();
        let (x, y) = m.pose(t);
        let (lat, lon) = self.slave.plane().to_wgs84(x, y);
        LinkMessage::MasterState {
            t,
            lat_deg: lat,
            lon_deg: lon,
            heading_deg: m.heading.to_degrees().rem_euclid(360.0),
            speed_mps: m.speed,
        }
    }

    /// One step: plant, master, delivery, control period, delivery.
    pub fn run_step(&mut self) {
        let t = self.t();
        if !self.started {
            self.started = true;
            let out = self.slave.start(t);
            self.send(Node::Slave, out, t);
            let out = self.plant.start(t);
            self.send(Node::Plant, out, t);
            if let Some(c) = self.aux_claimer.as_mut() {
                let out = c.start(t);
                self.send(Node::Aux, out, t);
            }
        }
        let out = self.plant.step(t, DT).unwrap();
        self.send(Node::Plant, out, t);
        if let Some(c) = self.aux_claimer.as_mut() {
            let out = c.poll(t);
            self.send(Node::Aux, out, t);
        }
        let due = self
            .master
            .as_ref()
            .is_some_and(|m| m.on && t + 1e-9 >= m.next);
        if due {
            let offset = self.master.as_ref().map_or(0.0, |m| m.stamp_offset_s);
            let msg = self.master_state(t + offset);
            let m = self.master.as_mut().unwrap();
            m.next = t + m.period_s;
            m.last_sent = Some(t);
            let d = m.signer.sign(&msg).unwrap();
            self.datagram(d.as_bytes());
        }
        self.deliver(t);
        let mut out = Vec::new();
        self.slave.tick(t, &mut out);
        self.send(Node::Slave, out, t);
        self.deliver(t);
        let mut tr = self.slave.trace();
        tr.t = t;
        self.traces.push(tr);
        self.step += 1;
    }

    /// Run until simulated time `t_end` (exclusive).
    pub fn run_until(&mut self, t_end: f64) {
        while self.t() < t_end - 1e-9 {
            self.run_step();
        }
    }

    /// Start FOLLOW (d = 2 m, gamma = 45 deg) at the current time.
    pub fn follow(&mut self) -> Option<String> {
        let t = self.t();
        self.command(LinkMessage::FollowCommand {
            t,
            distance_m: 2.0,
            offset_angle_deg: 45.0,
        })
    }

    /// Run 1 s for the claims and feedback, then FOLLOW; returns once engaged.
    pub fn engaged_follow(opts: RigOptions) -> Self {
        let mut rig = Self::new(opts);
        rig.run_until(1.0);
        rig.follow().unwrap();
        assert!(
            rig.slave.gate().is_engaged(),
            "{:?}",
            rig.slave.gate_state()
        );
        rig
    }

    /// Frames the slave sent.
    pub fn slave_frames(&self) -> impl Iterator<Item = &Seen> {
        self.seen.iter().filter(|s| s.from == Node::Slave)
    }

    /// The slave's command frames of one PGN sent at or after `t0`.
    pub fn commands_after(&self, pgn: u32, t0: f64) -> Vec<Seen> {
        self.slave_frames()
            .filter(|s| s.t + 1e-9 >= t0 && pgn_of(s.frame.id()) == pgn)
            .copied()
            .collect()
    }
}

/// J1939 network management: address claim and request.
pub fn is_network_management(f: &Frame) -> bool {
    f.is_extended() && matches!(pgn_of(f.id()), PGN_ADDRESS_CLAIMED | PGN_REQUEST)
}

/// Source address of a frame.
pub fn source(f: &Frame) -> u8 {
    J1939Id::from_raw(f.id()).source
}

/// TSC1 in speed control?
pub fn tsc1_controls(f: &Frame) -> bool {
    Tsc1::from_frame(f).unwrap().override_ctrl_mode == Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL
}

/// The safe state of each command frame: TSC1 override disabled, TC1 neutral and disengaged,
/// guidance not intended to steer.
pub fn is_safe(f: &Frame) -> bool {
    match pgn_of(f.id()) {
        Tsc1::PGN => {
            Tsc1::from_frame(f).unwrap().override_ctrl_mode
                == Tsc1::OVERRIDE_CTRL_MODE_OVERRIDE_DISABLED
        }
        Tc1::PGN => {
            let m = Tc1::from_frame(f).unwrap();
            m.disengage_driveline_req == Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE
                && m.req_gear.value() == Some(0.0)
        }
        Agsc::PGN => {
            Agsc::from_frame(f).unwrap().curvature_cmd_status
                == Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER
        }
        _ => true,
    }
}

/// Asserts the safe state reached the bus within one control period of `t_cause`: the first
/// TSC1, TC1 and guidance frames sent after `t_cause + DT` ... are safe, and every later one.
/// Returns the time of the first safe TSC1.
pub fn assert_safe_within_one_period(rig: &Rig, t_cause: f64) -> f64 {
    let tsc1 = rig.commands_after(Tsc1::PGN, 0.0);
    let before: Vec<_> = tsc1.iter().filter(|s| s.t < t_cause - 1e-9).collect();
    assert!(
        before.last().is_some_and(|s| tsc1_controls(&s.frame)),
        "not in control before the trigger at {t_cause}"
    );
    let first_safe = tsc1
        .iter()
        .find(|s| s.t + 1e-9 >= t_cause && is_safe(&s.frame))
        .unwrap_or_else(|| panic!("no safe TSC1 after {t_cause}"));
    assert!(
        first_safe.t <= t_cause + DT + 1e-9,
        "safe state at {} for a trigger at {t_cause}",
        first_safe.t
    );
    // Every TSC1 from the trigger's control period on is safe ...
    for s in tsc1.iter().filter(|s| s.t > t_cause + DT + 1e-9) {
        assert!(
            is_safe(&s.frame),
            "TSC1 in control at {} after release",
            s.t
        );
    }
    // ... and TC1 and the guidance command go out safe in that same control period.
    for pgn in [Tc1::PGN, Agsc::PGN] {
        let first = rig.commands_after(pgn, first_safe.t);
        let f = first.first().unwrap_or_else(|| panic!("no {pgn:X} after"));
        assert!((f.t - first_safe.t).abs() < 1e-9, "{pgn:X} late: {}", f.t);
        assert!(first.iter().all(|s| is_safe(&s.frame)));
    }
    first_safe.t
}

/// Resolution of the guidance curvature on the wire, 1/m (0.25 km^-1).
pub const CURVATURE_LSB: f64 = 0.25e-3;

/// Checks every command frame the slave sent against the gate's limits; returns the first
/// violation. `curvature_rate` in 1/m/s.
pub fn check_limits(rig: &Rig, curvature_rate: f64) -> Result<(), String> {
    let p = &rig.profile;
    let kmax = p.steering.max_angle_rad.tan() / p.wheelbase_m();
    let (idle, rated) = (p.engine.idle_rpm, p.engine.rated_rpm);
    let mut last_gear: Option<(f64, f64)> = None;
    let mut last_k: Option<(f64, f64)> = None;
    let mut claimed: Option<u8> = None;
    for s in rig.slave_frames() {
        let f = &s.frame;
        if is_network_management(f) {
            if pgn_of(f.id()) == PGN_ADDRESS_CLAIMED {
                claimed = Some(source(f));
            }
            continue;
        }
        if claimed != Some(source(f)) || claimed == Some(dbc::j1939::NULL_ADDRESS) {
            return Err(format!(
                "t={} command from 0x{:02X}, last claim {claimed:02X?}",
                s.t,
                source(f)
            ));
        }
        match pgn_of(f.id()) {
            Tsc1::PGN => {
                let m = Tsc1::from_frame(f).map_err(|e| e.to_string())?;
                if m.override_ctrl_mode == Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL {
                    let rpm = m.req_speed.value().ok_or("TSC1 without speed")?;
                    if !(idle - 0.125..=rated + 0.125).contains(&rpm) {
                        return Err(format!(
                            "t={} TSC1 {rpm} rpm outside [{idle}, {rated}]",
                            s.t
                        ));
                    }
                }
            }
            Tc1::PGN => {
                let m = Tc1::from_frame(f).map_err(|e| e.to_string())?;
                let g = m.req_gear.value().ok_or("TC1 without gear")?;
                if !(0.0..=f64::from(p.transmission.gears)).contains(&g) {
                    return Err(format!("t={} gear {g}", s.t));
                }
                if m.disengage_driveline_req != Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE {
                    if let Some((t0, g0)) = last_gear
                        && (g - g0).abs() > 1.0
                    {
                        return Err(format!("gear {g0} at {t0} -> {g} at {}", s.t));
                    }
                    last_gear = Some((s.t, g));
                } else {
                    // A release asks for neutral; the next control period steps from the gear
                    // the transmission reports, which the gate limits to +-1.
                    last_gear = None;
                }
            }
            Agsc::PGN => {
                let m = Agsc::from_frame(f).map_err(|e| e.to_string())?;
                let steer = m.curvature_cmd_status == Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER;
                let k = if steer {
                    m.commanded_curvature
                        .value()
                        .ok_or("AGSC without curvature")?
                        / 1000.0
                } else {
                    0.0
                };
                if k.abs() > kmax + CURVATURE_LSB {
                    return Err(format!("t={} curvature {k} > {kmax}", s.t));
                }
                if steer && let Some((t0, k0)) = last_k {
                    let allowed = curvature_rate * (s.t - t0) + 2.0 * CURVATURE_LSB;
                    if (k - k0).abs() > allowed {
                        return Err(format!(
                            "curvature {k0} at {t0} -> {k} at {} (rate limit {curvature_rate}/s)",
                            s.t
                        ));
                    }
                }
                last_k = Some((s.t, k));
            }
            other => {
                return Err(format!(
                    "t={} unexpected PGN 0x{other:X} from the slave",
                    s.t
                ));
            }
        }
    }
    Ok(())
}

/// Number of fuzz cases: `FUZZ_CASES` or the default.
pub fn fuzz_cases(default: u32) -> u32 {
    std::env::var("FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(default)
}

/// A tiny deterministic generator (xorshift64*), for the long seeded runs.
#[derive(Debug, Clone)]
pub struct XorShift(pub u64);

impl XorShift {
    pub fn next_u64(&mut self) -> u64 {
        let mut x = self.0.max(1);
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n.max(1)
    }
}
