//! Right of way between the slaves of a fleet (issue 13; our rule, the paper has one slave).
//!
//! Eq. 26 is symmetric: two slaves closing on the same crossing both see a risk above the
//! stopping level and both stop, for good. The rule that breaks the tie, the same on every
//! vehicle (each decides from the ids and the states it receives, no negotiation):
//!
//! 1. **The master always has the right of way** and every slave yields to it: Eq. 26 while
//!    the master is the most dangerous vehicle, and its line (`avoidance::master_line`)
//!    *always*, whichever vehicle is the most dangerous: a GOTO slave closing on the line of a
//!    master due at the crossing stops short of it (the yield guard). Reason: the master
//!    never avoids; before this, the guard acted against the most dangerous vehicle only, and
//!    while another slave was rated so a slave could reach the master's line and stop on it
//!    (92 of 1000 fleet Monte Carlo runs touched, all master - slave).
//! 2. **Between slaves, the one whose id orders first has the right of way**: shorter id first,
//!    then byte order (`slave1` < `slave2` < `slave10`). The one without it yields: Eq. 26 and
//!    the yield guard against the other, as against the master.
//! 3. **The one with the right of way keeps going**, but never drives into a slave standing in
//!    its [`Corridor`] (the strip ahead of it, [`CORRIDOR_LENGTH_M`] long and
//!    2 x [`CORRIDOR_HALF_WIDTH_M`] wide): then it stops until the corridor is clear.
//! 4. **A yielding slave that stands in that corridor clears it**: it does not slow down for
//!    the vehicle it blocks (it would stop there for good) unless that one is in its own
//!    corridor too (then both stop: no contact, and a human resolves the head-on).
//! 5. **A parked slave claims nothing**: one whose state says it is on no operation or not
//!    engaged does not move, so no one yields to it by Eq. 26 (a tractor parked 8 m beside a
//!    path would otherwise stop every slave on it for good, risk 0.73); like rule 3 it stops
//!    whoever has it in the corridor. Its next state, 0.5 s after it engages, ends it.
//! 6. **A slave on the master's line clears it**: one inside the clearance of the line of a
//!    master yet to pass (`avoidance::MasterLine::Clearing`) goes on along its path and slows
//!    for no vehicle by Eq. 26 — not for the master (Eq. 26 would stop it on the line) and not
//!    for a slave — stopping only for a vehicle in its own corridor (rule 3, shortened to
//!    [`CLEARING_CORRIDOR_LENGTH_M`]) or a stale one in range; and it has the right of way over every slave that is not clearing too (each
//!    vehicle decides this from the master's and the other's states), so a slave that would
//!    cut across its path yields to it instead of blocking it on the line.
//!
//! FOLLOW applies rules 2-5 only to the slaves on its way to its slot (`slot_way`, issue 13):
//! in its slot a slave of a formation yields to no one.
//!
//! Why it cannot touch: two vehicles only close on each other while at least one has the other
//! ahead of it; the one with the right of way stops for anything in its corridor, the one
//! without it slows to a stop on Eq. 26 (1.6 x risk >= 1 within ~9.7 m ahead and ~4.8 m beside
//! the other, Eq. 4) before it reaches the other's line (the yield guard), and the rule of 4
//! only moves it *out* of a corridor, never into the other. Against the master, which does
//! not stop for anything, rules 1 and 6: a slave enters the master's band (the clearance on
//! either side of its line) only when it can cross it at its cruise speed before the master
//! arrives, and once in it never stops there for Eq. 26.

use super::pose::Pose;
use crate::link::NodeId;

/// Length of the corridor ahead of a slave with the right of way, m: the contact distance of
/// two footprints (4.1 m, `tools::monte_carlo::CONTACT_M`) plus a stop from 1.5 m/s and the
/// predictor's error over the 0.5 s state period.
pub const CORRIDOR_LENGTH_M: f64 = 12.0;

/// Half width of that corridor, m: above the 4.1 m contact distance, so a vehicle that has
/// left it is passed without contact (the fleet-crossing scenario parks slave1 4.9 m beside
/// slave3's path).
pub const CORRIDOR_HALF_WIDTH_M: f64 = 4.5;

/// Length of the corridor of a slave clearing the master's line (rule 6), m: shorter than
/// [`CORRIDOR_LENGTH_M`] so that a vehicle coming the other way towards the band does not hold
/// the slave on the master's line from 12 m off; still a stop from 1.2 m/s plus the 0.5 s
/// state period's travel (~1.5 m) short of the 4.1 m contact distance.
pub const CLEARING_CORRIDOR_LENGTH_M: f64 = 7.0;

/// Who of two vehicles has the right of way, seen from the slave deciding.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Priority {
    /// The master: always has the right of way; yielded to as in the pair.
    Master,
    /// A slave whose id orders before ours: it has the right of way, we yield.
    Theirs,
    /// A slave whose id orders after ours: we have the right of way.
    Ours,
    /// A slave on no operation or not engaged (rule 5): an obstacle for our corridor only.
    Parked,
}

/// The priority of the slave `other` for the slave `me` (rule 2). Equal ids (never in a valid
/// fleet: our own state is refused as reflected) count as theirs, the cautious side.
#[must_use]
pub fn between_slaves(me: NodeId, other: NodeId) -> Priority {
    if me < other {
        Priority::Ours
    } else {
        Priority::Theirs
    }
}

/// The priority of the fleet's slave `other`, whose last state said `operating` (engaged on
/// GOTO or FOLLOW), for the slave `me` (rules 2 and 5).
#[must_use]
pub fn of_slave(me: NodeId, other: NodeId, operating: bool) -> Priority {
    if operating {
        between_slaves(me, other)
    } else {
        Priority::Parked
    }
}

/// The strip ahead of a vehicle (rule 3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Corridor {
    /// Length ahead, m.
    pub length_m: f64,
    /// Half width, m.
    pub half_width_m: f64,
}

impl Default for Corridor {
    fn default() -> Self {
        Self {
            length_m: CORRIDOR_LENGTH_M,
            half_width_m: CORRIDOR_HALF_WIDTH_M,
        }
    }
}

impl Corridor {
    /// Distance ahead of `vehicle` at which `other` stands in its corridor, if it does (ahead
    /// of it, at most `length_m`, less than `half_width_m` to either side). Non-finite poses
    /// are in no corridor (the caller validates them).
    #[must_use]
    pub fn ahead(&self, vehicle: &Pose, other: &Pose) -> Option<f64> {
        let rel = other.position() - vehicle.position();
        let ahead = vehicle.forward().dot(&rel);
        let side = vehicle.right().dot(&rel);
        (ahead > 0.0 && ahead <= self.length_m && side.abs() < self.half_width_m).then_some(ahead)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    fn id(s: &str) -> NodeId {
        NodeId::new(s).unwrap()
    }

    #[test]
    fn the_id_that_orders_first_has_the_right_of_way_on_both_sides() {
        assert_eq!(between_slaves(id("slave1"), id("slave2")), Priority::Ours);
        assert_eq!(between_slaves(id("slave2"), id("slave1")), Priority::Theirs);
        // Shorter first: slave2 before slave10 (not byte order of the texts).
        assert_eq!(between_slaves(id("slave2"), id("slave10")), Priority::Ours);
        assert_eq!(
            between_slaves(id("slave10"), id("slave2")),
            Priority::Theirs
        );
        // Exactly one of every two distinct ids has it.
        let ids = ["a", "b", "slave1", "slave3", "slave10", "z-9"].map(id);
        for &a in &ids {
            for &b in &ids {
                if a != b {
                    assert_ne!(between_slaves(a, b), between_slaves(b, a), "{a:?} {b:?}");
                }
            }
        }
        assert_eq!(between_slaves(id("x"), id("x")), Priority::Theirs);
        // Parked: whatever the ids.
        assert_eq!(of_slave(id("b"), id("a"), false), Priority::Parked);
        assert_eq!(of_slave(id("b"), id("a"), true), Priority::Theirs);
        assert_eq!(of_slave(id("a"), id("b"), true), Priority::Ours);
    }

    #[test]
    fn the_corridor_is_the_strip_ahead() {
        let c = Corridor::default();
        let north = Pose::new(0.0, 0.0, 0.0);
        assert_eq!(c.ahead(&north, &Pose::new(0.0, 8.0, 1.0)), Some(8.0));
        assert_eq!(c.ahead(&north, &Pose::new(4.4, 12.0, 0.0)), Some(12.0));
        assert_eq!(c.ahead(&north, &Pose::new(-4.4, 1.0, 0.0)), Some(1.0));
        assert_eq!(c.ahead(&north, &Pose::new(4.5, 6.0, 0.0)), None, "beside");
        assert_eq!(c.ahead(&north, &Pose::new(0.0, 12.1, 0.0)), None, "too far");
        assert_eq!(c.ahead(&north, &Pose::new(0.0, -3.0, 0.0)), None, "behind");
        // Facing east (heading 90 deg): ahead is +x.
        let east = Pose::new(10.0, 0.0, std::f64::consts::FRAC_PI_2);
        let d = c.ahead(&east, &Pose::new(16.0, 1.0, 0.0)).unwrap();
        assert!((d - 6.0).abs() < 1e-9);
        assert_eq!(c.ahead(&east, &Pose::new(10.0, 6.0, 0.0)), None);
        assert_eq!(c.ahead(&north, &Pose::new(f64::NAN, 1.0, 0.0)), None);
    }
}
