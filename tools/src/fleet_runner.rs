//! One master, several slaves in lockstep (issue 13): each slave has its own plant, its own
//! embedded bus and its own gateway, exactly as in the pair's runner (`runner`), and every
//! lane's bench clock steps together. The master drives one trajectory; each lane's copy of
//! it broadcasts the same `M` and sends that lane's slave its own addressed command. Every
//! slave's state broadcast `V` reaches every other slave after the link delay, relayed by the
//! bench clock through the gateway's datagram path and counted in its tick, exactly as
//! `fleet-sim` relays them between the processes of a vcan run. A slave may join later (its
//! own `command_at_s`) and leave or change slot (`leave`: a second command), each command sent
//! by its lane's master copy.

use crate::master::{MasterLink, MasterNode, MasterSim};
use crate::runner::{
    GATEWAY_SYNC_SA, PLANT_SYNC_SA, RunError, RunOptions, RunOutput, bench_key, gateway_config,
    plant_for,
};
use crate::scenario::{Command, GotoSpec, Leave, MasterSpec, Scenario, SlaveSpec};
use dbc::Frame;
use dbc::bus::Bus;
use dbc::embedded_bus::{EmbeddedBus, EmbeddedEndpoint};
use dbc::geo::LocalTangentPlane;
use dbc::profile::TractorProfile;
use gateway::config::{FollowLaw, GatewayConfig};
use gateway::link::{Datagram, Key, NodeId, Signer, Verifier};
use gateway::lockstep::GatewayNode;
use gateway::slave::Slave;
use plant_vcan::lockstep::PlantNode;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::path::Path;

/// One slave of a fleet scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetSlave {
    /// Its id (`link.slave_id`).
    pub id: String,
    /// Its start.
    pub start: SlaveSpec,
    /// Its command.
    pub command: Command,
    /// When the master sends it its command, s after the start (default: the scenario's
    /// `command_at_s`; a slave joining later).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_at_s: Option<f64>,
    /// Its second command (leaving the formation, or another slot).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leave: Option<Leave>,
    /// Its GOTO cruise speed, m/s (default: the scenario's `goto.cruise_mps`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cruise_mps: Option<f64>,
}

/// A fleet scenario: the pair's scenario fields, one master, several slaves.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetScenario {
    /// Name.
    pub name: String,
    /// What it shows.
    pub figure: String,
    /// Simulated seconds after the command.
    pub duration_s: f64,
    /// Control / simulation step, s.
    pub dt_s: f64,
    /// Master status period, s.
    pub status_period_s: f64,
    /// Link delay, s (also of the slaves' state broadcasts).
    pub link_delay_s: f64,
    /// When the master sends the commands, s.
    pub command_at_s: f64,
    /// Centre distance under which two tractors touch, m.
    pub contact_m: f64,
    /// The master.
    pub master: MasterSpec,
    /// The slaves.
    pub slaves: Vec<FleetSlave>,
    /// GOTO settings (all slaves).
    #[serde(default)]
    pub goto: GotoSpec,
}

impl FleetSlave {
    /// The command in force at the end of the run (its second one, if any).
    pub fn final_command(&self) -> Command {
        self.leave.map_or(self.command, |l| l.command)
    }
}

/// The built-in fleet scenarios.
pub const BUILTIN_FLEET: [(&str, &str); 3] = [
    ("formation", include_str!("../scenarios/formation.toml")),
    (
        "fleet-crossing",
        include_str!("../scenarios/fleet-crossing.toml"),
    ),
    (
        "formation-join-leave",
        include_str!("../scenarios/formation-join-leave.toml"),
    ),
];

impl FleetScenario {
    /// A built-in fleet scenario by name, or a TOML file by path.
    pub fn load(name_or_path: &str) -> Result<Self, RunError> {
        let text = match BUILTIN_FLEET.iter().find(|(n, _)| *n == name_or_path) {
            Some((_, t)) => (*t).to_string(),
            None if Path::new(name_or_path).exists() => dbc::side_file::read_to_string(
                Path::new(name_or_path),
                dbc::side_file::FileKind::Scenario,
            )
            .map_err(|e| RunError::Setup(e.to_string()))?,
            None => {
                return Err(RunError::Setup(format!(
                    "no fleet scenario {name_or_path:?} (built-in: formation, fleet-crossing, formation-join-leave)"
                )));
            }
        };
        let sc: Self =
            toml::from_str(&text).map_err(|e| RunError::Setup(format!("{name_or_path}: {e}")))?;
        sc.validate()
            .map_err(|e| RunError::Setup(format!("{name_or_path}: {e}")))?;
        Ok(sc)
    }

    /// Errors unless it has 1 to 64 slaves of distinct ids and every lane is a valid scenario
    /// (its commands within the run, the second after the first).
    pub fn validate(&self) -> Result<(), String> {
        if self.slaves.is_empty() || self.slaves.len() > 64 {
            return Err(format!("1 to 64 slaves, not {}", self.slaves.len()));
        }
        for (i, s) in self.slaves.iter().enumerate() {
            if self.slaves[..i].iter().any(|o| o.id == s.id) {
                return Err(format!("slave id {:?} twice", s.id));
            }
            if let Some(v) = s.cruise_mps {
                gateway::config::within("cruise_mps", v, 0.0, 10.0).map_err(|e| e.to_string())?;
            }
            self.lane(s).validate().map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    /// The pair's scenario of one slave (same master, its start and commands).
    pub fn lane(&self, s: &FleetSlave) -> Scenario {
        Scenario {
            name: format!("{}/{}", self.name, s.id),
            figure: self.figure.clone(),
            duration_s: self.duration_s,
            dt_s: self.dt_s,
            status_period_s: self.status_period_s,
            link_delay_s: self.link_delay_s,
            command_at_s: self.command_at_s,
            contact_m: self.contact_m,
            master: self.master,
            slave: s.start,
            command: s.command,
            command_sent_at_s: s.command_at_s,
            leave: s.leave,
            goto: GotoSpec {
                cruise_mps: s.cruise_mps.unwrap_or(self.goto.cruise_mps),
                ..self.goto
            },
            command_profile: Default::default(),
        }
    }
}

/// One slave's lane: its master copy (bench clock), plant, bus and gateway.
struct Lane {
    id: NodeId,
    master: MasterNode,
    plant: PlantNode,
    gw: GatewayNode,
    bus: EmbeddedBus,
    m_ep: EmbeddedEndpoint,
    p_ep: EmbeddedEndpoint,
    g_ep: EmbeddedEndpoint,
    /// State broadcasts of the others in flight to this lane: (arrival time, datagram).
    inbox: VecDeque<(f64, Datagram)>,
}

impl Lane {
    fn step(&mut self, k: u32) -> Result<(), RunError> {
        let io = |e: dbc::bus::BusError| RunError::Setup(e.to_string());
        let (dgs, tick) = self.master.begin_step(k);
        let mut out = Vec::new();
        for d in dgs {
            self.gw.on_datagram(d.as_bytes(), &mut out);
            for f in out.drain(..) {
                self.g_ep.transmit(&f).map_err(io)?;
            }
        }
        if let Some(t) = tick {
            self.m_ep.transmit(&t).map_err(io)?;
        }
        let mut done = false;
        for _round in 0..8 {
            let mut moved = false;
            while let Some(f) = self.p_ep.receive().map_err(io)? {
                moved = true;
                self.plant.on_frame(&f, &mut out);
                for o in out.drain(..) {
                    self.p_ep.transmit(&o).map_err(io)?;
                }
            }
            while let Some(f) = self.g_ep.receive().map_err(io)? {
                moved = true;
                self.gw.on_frame(&f, &mut out);
                for o in out.drain(..) {
                    self.g_ep.transmit(&o).map_err(io)?;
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

    /// Relay the state broadcasts due at `t` to the gateway, before the master's datagrams of
    /// the step, and count them in its tick.
    fn deliver_states(&mut self, t: f64) -> Result<(), RunError> {
        let io = |e: dbc::bus::BusError| RunError::Setup(e.to_string());
        while let Some(d) = pop_due(&mut self.inbox, t) {
            self.master.count_relayed(1);
            let mut out = Vec::new();
            self.gw.on_datagram(d.as_bytes(), &mut out);
            for f in out {
                self.g_ep.transmit(&f).map_err(io)?;
            }
        }
        Ok(())
    }

    fn output(&mut self, frames: Vec<Frame>) -> RunOutput {
        RunOutput {
            master: self.master.truth().to_vec(),
            plant: self.plant.truth().to_vec(),
            gateway: self.gw.trace().to_vec(),
            frames,
            transitions: self.gw.slave().gate().transitions().to_vec(),
            replies: self.master.replies(),
            link_events: Vec::new(),
            reissued: self.master.sim.reissued(),
            report: self.gw.slave().link_report(),
        }
    }
}

/// The first state broadcast of `inbox` due at `t` (arrival time at or before it), taken off.
pub fn pop_due(inbox: &mut VecDeque<(f64, Datagram)>, t: f64) -> Option<Datagram> {
    if inbox.front().is_some_and(|(at, _)| *at <= t + 1e-9) {
        inbox.pop_front().map(|(_, d)| d)
    } else {
        None
    }
}

/// What one lane of a fleet runs: its pair scenario, its gateway's configuration and its
/// copy of the master (the bench clock of its bus), shared by [`run_fleet`] and `fleet-sim`.
#[derive(Debug)]
pub struct LaneSetup {
    /// The slave's id.
    pub id: NodeId,
    /// The lane as a pair scenario (same master, this slave's start and command).
    pub scenario: Scenario,
    /// The gateway's configuration (`link.slave_id` and `link.fleet_slave_ids` set).
    pub config: GatewayConfig,
    /// The master's copy for this lane: it addresses its commands to this slave only.
    pub master: MasterNode,
}

/// Set up every lane of `sc`, signing with `key`.
pub fn lane_setups(
    sc: &FleetScenario,
    base: &GatewayConfig,
    law: FollowLaw,
    key: &Key,
) -> Result<Vec<LaneSetup>, RunError> {
    let ids: Vec<String> = sc.slaves.iter().map(|s| s.id.clone()).collect();
    let setup = |e: String| RunError::Setup(e);
    let mut out = Vec::with_capacity(sc.slaves.len());
    for s in &sc.slaves {
        let lane_sc = sc.lane(s);
        let mut cfg = gateway_config(&lane_sc, base, law);
        cfg.link.slave_id.clone_from(&s.id);
        cfg.link.fleet_slave_ids.clone_from(&ids);
        let ltp = LocalTangentPlane::new(cfg.origin.lat_deg, cfg.origin.lon_deg, 0.0)
            .map_err(|e| setup(e.to_string()))?;
        let mut sim = MasterSim::new(&lane_sc, ltp);
        sim.set_reply_verifier(
            Verifier::with_allowed_senders(key.clone(), &[s.id.as_str()])
                .map_err(|e| setup(e.to_string()))?,
        );
        let master_signer =
            Signer::new("master1", key.clone(), 1).map_err(|e| setup(e.to_string()))?;
        let mut master = MasterNode::new(sim, MasterLink::Signed(master_signer), sc.dt_s);
        let id = NodeId::new(&s.id).map_err(|e| setup(e.to_string()))?;
        master.set_recipient(Some(id));
        out.push(LaneSetup {
            id,
            scenario: lane_sc,
            config: cfg,
            master,
        });
    }
    Ok(out)
}

/// The bench clock's steps of `sc`: 0 ..= this.
pub fn fleet_steps(sc: &FleetScenario) -> u32 {
    let steps = (sc.duration_s + sc.command_at_s) / sc.dt_s;
    steps.round().clamp(0.0, f64::from(u32::MAX - 1)) as u32
}

/// Everything a fleet run produced: one pair's output per slave (its master truth is the
/// shared master's).
#[derive(Debug, Clone)]
pub struct FleetOutput {
    /// The slaves' ids, in scenario order.
    pub ids: Vec<String>,
    /// Per slave, in the same order.
    pub lanes: Vec<RunOutput>,
}

/// Run a fleet scenario in lockstep. `opts.key` signs every datagram (`None`: bench key).
pub fn run_fleet(sc: &FleetScenario, opts: &RunOptions) -> Result<FleetOutput, RunError> {
    let profile = TractorProfile::default_profile().map_err(|e| RunError::Setup(e.to_string()))?;
    let key = match &opts.key {
        Some(k) => k.clone(),
        None => bench_key()?,
    };
    let ids: Vec<String> = sc.slaves.iter().map(|s| s.id.clone()).collect();
    let setup = |e: String| RunError::Setup(e);
    let mut lanes = Vec::with_capacity(sc.slaves.len());
    for ls in lane_setups(sc, &opts.config, opts.law, &key)? {
        let cfg = ls.config;
        let signer =
            Signer::new(ls.id.as_str(), key.clone(), 1).map_err(|e| setup(e.to_string()))?;
        let slave = Slave::new(
            cfg.clone(),
            profile.clone(),
            Verifier::new(key.clone()),
            Some(signer),
            0.0,
        )
        .map_err(|e| setup(e.to_string()))?;
        let plant = plant_for(&ls.scenario, &profile, &cfg, opts.faults)?;
        let bus = EmbeddedBus::new();
        if opts.capture {
            bus.start_capture();
        }
        let m_ep = bus.endpoint();
        let p_ep = bus.endpoint();
        let mut g_ep = bus.endpoint();
        g_ep.set_receive_own(true);
        let mut gw = GatewayNode::new(slave, sc.dt_s, GATEWAY_SYNC_SA, true);
        gw.set_state_broadcast(true);
        lanes.push(Lane {
            id: ls.id,
            master: ls.master,
            plant: PlantNode::new(plant, sc.dt_s, PLANT_SYNC_SA, true),
            gw,
            bus,
            m_ep,
            p_ep,
            g_ep,
            inbox: VecDeque::new(),
        });
    }
    let steps = fleet_steps(sc);
    let mut outbox: Vec<(NodeId, Datagram)> = Vec::new();
    for k in 0..=steps {
        let t = f64::from(k) * sc.dt_s;
        for lane in &mut lanes {
            lane.deliver_states(t)?;
            lane.step(k)?;
        }
        // Every slave's V of this step, to every other slave after the link delay.
        outbox.clear();
        for lane in &mut lanes {
            let id = lane.id;
            outbox.extend(lane.gw.drain_states().map(|d| (id, d)));
        }
        for lane in &mut lanes {
            for (from, d) in &outbox {
                if *from != lane.id {
                    lane.inbox.push_back((t + sc.link_delay_s, d.clone()));
                }
            }
        }
    }
    let io = |e: dbc::bus::BusError| RunError::Setup(e.to_string());
    let mut outs = Vec::with_capacity(lanes.len());
    for lane in &mut lanes {
        if let Some(e) = lane.master.end_frame(steps) {
            lane.m_ep.transmit(&e).map_err(io)?;
        }
        let frames = lane.bus.take_capture();
        outs.push(lane.output(frames));
    }
    Ok(FleetOutput { ids, lanes: outs })
}

/// Closest approach between any two vehicles (the master and every slave) after `from_s`:
/// (distance m, time s, the two names).
pub fn min_pairwise(out: &FleetOutput, from_s: f64) -> Option<(f64, f64, String, String)> {
    let mut best: Option<(f64, f64, String, String)> = None;
    let master = out.lanes.first().map(|l| &l.master)?;
    let steps = out.lanes.iter().map(|l| l.plant.len()).min().unwrap_or(0);
    for (i, m) in master.iter().enumerate().take(steps) {
        let t = m.t;
        if t + 1e-9 < from_s {
            continue;
        }
        let mut pos: Vec<(&str, f64, f64)> = vec![("master", m.x, m.y)];
        for (id, l) in out.ids.iter().zip(&out.lanes) {
            let s = &l.plant[i].state;
            pos.push((id.as_str(), s.x, s.y));
        }
        for a in 0..pos.len() {
            for b in a + 1..pos.len() {
                let d = ((pos[a].1 - pos[b].1).powi(2) + (pos[a].2 - pos[b].2).powi(2)).sqrt();
                if best.as_ref().is_none_or(|x| d < x.0) {
                    best = Some((d, t, pos[a].0.to_owned(), pos[b].0.to_owned()));
                }
            }
        }
    }
    best
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    const PARK: Command = Command::Goto {
        x: 20.0,
        y: 0.0,
        heading_deg: 0.0,
    };

    /// `formation` with slave3 commanded at 25 s and leaving at `leave_at_s`.
    fn joining(leave_at_s: f64) -> FleetScenario {
        let mut sc = FleetScenario::load("formation").unwrap();
        sc.slaves[2].command_at_s = Some(25.0);
        sc.slaves[2].leave = Some(Leave {
            at_s: leave_at_s,
            command: PARK,
        });
        sc
    }

    #[test]
    fn a_slaves_own_command_time_and_second_command_reach_its_lane() {
        let sc = joining(80.0);
        sc.validate().unwrap();
        let lane = sc.lane(&sc.slaves[2]);
        assert_eq!(
            lane.command_at_s, sc.command_at_s,
            "the master starts as before"
        );
        assert_eq!(lane.command_sent_at_s, Some(25.0));
        assert_eq!(lane.command_time_s(), 25.0);
        assert_eq!(lane.leave, sc.slaves[2].leave);
        assert_eq!(lane.final_command(), PARK);
        assert_eq!(sc.slaves[2].final_command(), PARK);
        // Without them a lane is the scenario it was (no new keys in its TOML either).
        for name in ["formation", "fleet-crossing"] {
            let sc = FleetScenario::load(name).unwrap();
            for s in &sc.slaves {
                let lane = sc.lane(s);
                assert_eq!((lane.command_sent_at_s, lane.leave), (None, None));
                let text = toml::to_string(&lane).unwrap();
                assert!(!text.contains("leave") && !text.contains("command_sent_at_s"));
                assert_eq!(s.final_command(), s.command);
            }
        }
    }

    #[test]
    fn commands_outside_the_run_or_in_the_wrong_order_are_refused() {
        let ok = joining(80.0);
        let end = ok.command_at_s + ok.duration_s;
        let refused = |f: &dyn Fn(&mut FleetSlave), field: &str| {
            let mut bad = ok.clone();
            f(&mut bad.slaves[2]);
            let e = bad.validate().unwrap_err();
            assert!(e.starts_with(field), "{field}: {e}");
        };
        for at in [f64::NAN, -1.0, end + 1.0] {
            refused(&|s| s.command_at_s = Some(at), "command_sent_at_s");
        }
        // slave3's command goes out at 25 s: a second one must follow it, within the run.
        for at in [25.0, 24.0, end + 1.0, f64::INFINITY] {
            refused(
                &|s| {
                    s.leave = Some(Leave {
                        at_s: at,
                        command: PARK,
                    });
                },
                "leave.at_s",
            );
        }
        refused(
            &|s| {
                s.leave = Some(Leave {
                    at_s: 50.0,
                    command: Command::Follow {
                        distance_m: 5.0,
                        angle_deg: 270.0,
                    },
                });
            },
            "leave.command.angle_deg",
        );
        // One step after the first is enough.
        joining(25.01).validate().unwrap();
    }

    #[test]
    fn a_second_command_is_read_from_the_file_and_unknown_keys_refused() {
        let with = |leave: &str| {
            include_str!("../scenarios/formation.toml").replace(
                "command = { kind = \"follow\", distance_m = 8.0, angle_deg = 0.0 }",
                &format!(
                    "command = {{ kind = \"follow\", distance_m = 8.0, angle_deg = 0.0 }}\n{leave}"
                ),
            )
        };
        let text = with(
            "command_at_s = 25.0\nleave = { at_s = 80.0, command = { kind = \"goto\", x = 20.0, y = 0.0, heading_deg = 0.0 } }",
        );
        let sc: FleetScenario = toml::from_str(&text).unwrap();
        assert_eq!(sc, joining(80.0));
        let text = with(
            "leave = { at_s = 80.0, when = 3.0, command = { kind = \"goto\", x = 20.0, y = 0.0, heading_deg = 0.0 } }",
        );
        let e = toml::from_str::<FleetScenario>(&text).unwrap_err();
        assert!(e.to_string().contains("when"), "{e}");
    }
}
