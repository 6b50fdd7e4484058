//! What a neighbour is: the vehicles around this slave as the link reports them. The master
//! sends its state `M` at 2 Hz; every other slave of the fleet its state `V` at 2 Hz. Between
//! states each is dead-reckoned from its last two (paper section 2.2). Liveness of a state is
//! on our own clock (the time it was accepted), never its stamp.

use crate::control::intent::Way;
use crate::control::right_of_way::{Priority, of_slave};
use crate::control::{
    ControlError, MasterEstimate, MasterPredictor, MasterPredictorConfig, MasterStatus, Vehicle,
};
use crate::link::{GateWord, NodeId, VehicleMode, WayAhead};
use nalgebra::Vector2;

/// Another slave of the fleet, as its last state broadcast told.
#[derive(Debug, Clone)]
pub struct SlaveNeighbour {
    /// Its id.
    pub id: NodeId,
    /// Its operation in the last state.
    pub mode: VehicleMode,
    /// Its safety gate in the last state.
    pub gate: GateWord,
    /// Our time of the last state accepted, s.
    pub rx_t: f64,
    /// The points of its way ahead in its last state (issue 24), local (east, north), m.
    pub way_ahead: Option<[Vector2<f64>; crate::link::WAY_AHEAD_POINTS]>,
    predictor: MasterPredictor,
}

impl SlaveNeighbour {
    /// The neighbour predicted to `t`, `latency_s` being the link's latency.
    pub fn at(&self, t: f64, latency_s: f64) -> Option<MasterEstimate> {
        self.predictor.predict(t, latency_s)
    }

    /// The last state accepted (stamp, pose, speed).
    pub fn last_state(&self) -> Option<MasterStatus> {
        self.predictor.last_status()
    }

    /// Its way as others test it (`control::intent`): its position `now`, then the way ahead
    /// it told in its last state.
    pub fn way(&self, now: Vector2<f64>) -> Option<Way> {
        let ahead = self.way_ahead?;
        let mut way = [now; crate::control::intent::WAY_LEN];
        for (slot, p) in way.iter_mut().skip(1).zip(ahead) {
            *slot = p;
        }
        Some(way)
    }
}

/// A vehicle as an obstacle: where it is predicted to be, and whether its state is stale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Obstacle {
    /// The slave it is (`None`: the master).
    pub slave: Option<NodeId>,
    /// Its predicted state.
    pub estimate: MasterEstimate,
    /// No state from it within the timeout (its estimate is held at the last horizon).
    pub stale: bool,
}

/// The neighbours this slave knows of.
#[derive(Debug, Clone)]
pub struct Neighbours {
    predictor_config: MasterPredictorConfig,
    predictor: MasterPredictor,
    /// Our time of the last master status (M) the predictor accepted.
    last_status_rx: Option<f64>,
    /// The fleet's other slaves, at most one entry per configured id (bounded by the
    /// configuration), in order of their first state.
    slaves: Vec<SlaveNeighbour>,
}

impl Neighbours {
    /// No neighbour seen yet.
    pub fn new(predictor: MasterPredictorConfig) -> Result<Self, ControlError> {
        Ok(Self {
            predictor_config: predictor,
            predictor: MasterPredictor::new(predictor)?,
            last_status_rx: None,
            slaves: Vec::new(),
        })
    }

    /// A master status received at our time `t`; a rejected one changes nothing.
    pub fn on_master_status(&mut self, status: MasterStatus, t: f64) -> Result<(), ControlError> {
        self.predictor.update(status, t)?;
        self.last_status_rx = Some(t);
        Ok(())
    }

    /// Whether any master status was accepted.
    pub fn has_master_status(&self) -> bool {
        self.predictor.last_status().is_some()
    }

    /// Seconds since the last accepted master status at `t` (infinite before the first).
    pub fn master_status_age(&self, t: f64) -> f64 {
        self.last_status_rx.map_or(f64::INFINITY, |rx| t - rx)
    }

    /// The master predicted to `t`, `latency_s` being the link's latency.
    pub fn master_at(&self, t: f64, latency_s: f64) -> Option<MasterEstimate> {
        self.predictor.predict(t, latency_s)
    }

    /// A state of the fleet's slave `id` (the caller checked that `id` is one of the fleet's)
    /// received at our time `t`, with the way ahead it told (offsets from its position). A
    /// state not newer than the last one, or with a non-finite field, is rejected and changes
    /// nothing.
    pub fn on_slave_state(
        &mut self,
        id: NodeId,
        status: MasterStatus,
        mode: VehicleMode,
        gate: GateWord,
        way: Option<WayAhead>,
        t: f64,
    ) -> Result<(), ControlError> {
        let i = match self.slaves.iter().position(|s| s.id == id) {
            Some(i) => i,
            None => {
                self.slaves.push(SlaveNeighbour {
                    id,
                    mode,
                    gate,
                    rx_t: t,
                    way_ahead: None,
                    predictor: MasterPredictor::new(self.predictor_config)?,
                });
                self.slaves.len() - 1
            }
        };
        let n = &mut self.slaves[i];
        let first = n.predictor.last_status().is_none();
        match n.predictor.update(status, t) {
            Ok(()) => {
                n.mode = mode;
                n.gate = gate;
                n.rx_t = t;
                let (x, y) = (status.pose.x, status.pose.y);
                n.way_ahead =
                    way.map(|WayAhead(w)| w.map(|[e, north]| Vector2::new(x + e, y + north)));
                Ok(())
            }
            Err(e) => {
                if first {
                    self.slaves.remove(i);
                }
                Err(e)
            }
        }
    }

    /// The fleet's other slaves seen so far.
    pub fn slaves(&self) -> &[SlaveNeighbour] {
        &self.slaves
    }

    /// As [`Neighbours::obstacles`], into `out` (cleared first; no allocation once it has
    /// grown to the fleet's size): the master first, if any, each with its right of way over
    /// the slave `me` (`control::right_of_way`). Returns how many masters lead (0 or 1).
    pub fn vehicles_into(
        &self,
        me: NodeId,
        t: f64,
        latency_s: f64,
        master_timeout_s: f64,
        slave_timeout_s: f64,
        out: &mut Vec<Vehicle>,
    ) -> usize {
        out.clear();
        let fresh_master = self.master_status_age(t) <= master_timeout_s;
        let masters = match self.master_at(t, latency_s) {
            Some(estimate) => {
                out.push(Vehicle {
                    estimate,
                    stale: !fresh_master,
                    priority: Priority::Master,
                    way: None,
                });
                1
            }
            None => 0,
        };
        for s in &self.slaves {
            let fresh = t - s.rx_t <= slave_timeout_s;
            if let Some(estimate) = s.at(t, latency_s) {
                out.push(Vehicle {
                    estimate,
                    way: s.way(estimate.pose.position()),
                    stale: !fresh,
                    priority: of_slave(
                        me,
                        s.id,
                        s.mode != VehicleMode::Idle && s.gate == GateWord::Engaged,
                    ),
                });
            }
        }
        masters
    }

    /// Every vehicle as an obstacle at `t`: the master (stale after `master_timeout_s`) and
    /// every slave seen (stale after `slave_timeout_s`).
    pub fn obstacles(
        &self,
        t: f64,
        latency_s: f64,
        master_timeout_s: f64,
        slave_timeout_s: f64,
    ) -> Vec<Obstacle> {
        // Fresh only with an age within the timeout (a NaN age is stale).
        let fresh_master = self.master_status_age(t) <= master_timeout_s;
        let master = self.master_at(t, latency_s).map(|estimate| Obstacle {
            slave: None,
            estimate,
            stale: !fresh_master,
        });
        let slaves = self.slaves.iter().filter_map(|s| {
            let fresh = t - s.rx_t <= slave_timeout_s;
            s.at(t, latency_s).map(|estimate| Obstacle {
                slave: Some(s.id),
                estimate,
                stale: !fresh,
            })
        });
        master.into_iter().chain(slaves).collect()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;
    use crate::control::Pose;

    fn state(t: f64, x: f64, y: f64) -> MasterStatus {
        MasterStatus {
            stamp_t: t,
            pose: Pose::new(x, y, 0.0),
            speed: 1.0,
        }
    }

    #[test]
    fn slaves_are_kept_per_id_and_go_stale_on_our_clock() {
        let mut n = Neighbours::new(MasterPredictorConfig::default()).unwrap();
        let a = NodeId::new("slave2").unwrap();
        let b = NodeId::new("slave3").unwrap();
        n.on_slave_state(
            a,
            state(1.0, 0.0, 0.0),
            VehicleMode::Idle,
            GateWord::Silent,
            None,
            1.0,
        )
        .unwrap();
        n.on_slave_state(
            b,
            state(1.0, 5.0, 0.0),
            VehicleMode::Goto,
            GateWord::Engaged,
            None,
            1.0,
        )
        .unwrap();
        n.on_slave_state(
            a,
            state(1.5, 0.0, 0.5),
            VehicleMode::Follow,
            GateWord::Engaged,
            None,
            1.5,
        )
        .unwrap();
        assert_eq!(n.slaves().len(), 2);
        assert_eq!(n.slaves()[0].mode, VehicleMode::Follow);
        // An older state of a is refused and changes nothing.
        assert!(
            n.on_slave_state(
                a,
                state(1.2, 9.0, 9.0),
                VehicleMode::Idle,
                GateWord::Silent,
                None,
                1.6
            )
            .is_err()
        );
        assert_eq!(n.slaves()[0].rx_t, 1.5);
        let obs = n.obstacles(2.0, 0.0, 1.5, 1.5);
        assert_eq!(obs.len(), 2, "no master yet");
        assert!(obs.iter().all(|o| !o.stale));
        // a predicted ahead at 1 m/s from y = 0.5 at 1.5 s.
        assert!((obs[0].estimate.pose.y - 1.0).abs() < 1e-9);
        let obs = n.obstacles(2.7, 0.0, 1.5, 1.5);
        assert_eq!(
            obs.iter().map(|o| o.stale).collect::<Vec<_>>(),
            [false, true],
            "b last seen at 1.0 s is stale at 2.7 s, a (1.5 s) is not"
        );
        // A first state that is rejected leaves no entry behind.
        let c = NodeId::new("slave4").unwrap();
        assert!(
            n.on_slave_state(
                c,
                state(f64::NAN, 0.0, 0.0),
                VehicleMode::Idle,
                GateWord::Silent,
                None,
                3.0
            )
            .is_err()
        );
        assert_eq!(n.slaves().len(), 2);
    }

    /// Issue 24: the way a slave told is kept as points east / north of its stated position,
    /// and tested from where it is predicted to be now; a state without one drops it.
    #[test]
    fn the_way_ahead_is_kept_in_local_coordinates() {
        let mut n = Neighbours::new(MasterPredictorConfig::default()).unwrap();
        let a = NodeId::new("slave2").unwrap();
        let way = WayAhead([[8.0, 0.0], [16.0, 0.0], [24.0, 1.0], [32.0, 2.0]]);
        n.on_slave_state(
            a,
            state(1.0, 10.0, 20.0),
            VehicleMode::Goto,
            GateWord::Engaged,
            Some(way),
            1.0,
        )
        .unwrap();
        let s = &n.slaves()[0];
        let w = s.way(Vector2::new(11.0, 20.0)).unwrap();
        assert_eq!(w[0], Vector2::new(11.0, 20.0));
        assert_eq!(w[1], Vector2::new(18.0, 20.0));
        assert_eq!(w[4], Vector2::new(42.0, 22.0));
        let mut v = Vec::new();
        n.vehicles_into(NodeId::new("slave1").unwrap(), 1.2, 0.0, 1.5, 1.5, &mut v);
        assert!(v[0].way.is_some());
        n.on_slave_state(
            a,
            state(1.5, 10.0, 20.5),
            VehicleMode::Goto,
            GateWord::Engaged,
            None,
            1.5,
        )
        .unwrap();
        assert!(n.slaves()[0].way(Vector2::new(0.0, 0.0)).is_none());
    }

    #[test]
    fn the_master_is_an_obstacle_too() {
        let mut n = Neighbours::new(MasterPredictorConfig::default()).unwrap();
        n.on_master_status(state(0.0, 1.0, 2.0), 0.0).unwrap();
        let obs = n.obstacles(0.5, 0.0, 1.5, 1.5);
        assert_eq!(obs.len(), 1);
        assert_eq!(obs[0].slave, None);
        assert!(!obs[0].stale);
        assert!(n.obstacles(2.0, 0.0, 1.5, 1.5)[0].stale);
    }
}
