//! Every vehicle is an obstacle (issue 13): the risk index (Eqs. 1-4) of the slave against the
//! master *and* every other slave, from their predicted states; the most dangerous one is the
//! one GOTO avoids (Eqs. 26-28, as for the master alone).
//!
//! The rule for a vehicle we have lost: a neighbour whose state is stale while its last
//! known position lies within `stale_range_m` of us counts as maximally risky — GOTO slows to a
//! stop — until it is seen again. Reason: its prediction is held at the predictor's horizon,
//! so it may be anywhere near its last position by now; stopping is the one action that cannot
//! bring us into contact with a vehicle whose position we do not know. Out of that range a
//! stale neighbour is ignored (it cannot reach us before its state is stale for much longer).
//!
//! Between slaves the right of way (`right_of_way`) decides who yields: we rate by Eq. 4 only
//! the master and the slaves with the right of way over us (unless we block one of them, rule
//! 4); a slave we have the right of way over stops us only while it stands in our corridor.

use super::error::{ControlError, ensure_finite, ensure_non_negative};
use super::master_predictor::MasterEstimate;
use super::pose::Pose;
use super::right_of_way::{Corridor, Priority};
use super::risk_index::{RiskParams, risk_index};

/// One vehicle around the slave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vehicle {
    /// Its predicted state.
    pub estimate: MasterEstimate,
    /// No state from it within its timeout.
    pub stale: bool,
    /// Who has the right of way, it or we.
    pub priority: Priority,
    /// Its way (issue 24), if it told one: see `control::intent`.
    pub way: Option<super::intent::Way>,
}

/// The most dangerous vehicle, by the rule above.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Threat {
    /// No vehicle, or none with a risk above 0.
    Clear,
    /// The fresh vehicle `index` with the highest risk index (in [0, 1]).
    Vehicle {
        /// Its index in the slice given.
        index: usize,
        /// Its risk index.
        risk: f64,
    },
    /// The stale vehicle `index` within range (the nearest of them): maximally risky.
    StaleInRange {
        /// Its index in the slice given.
        index: usize,
        /// Distance to its last predicted position, m.
        distance_m: f64,
    },
    /// A slave we have the right of way over stands in our corridor (the nearest of them):
    /// we stop until it has left it.
    Blocked {
        /// Its index in the slice given.
        index: usize,
        /// How far ahead of us it stands, m.
        ahead_m: f64,
    },
}

impl Threat {
    /// The risk the threat stands for: 1 for a stale vehicle in range (contact).
    #[must_use]
    pub fn risk(&self) -> f64 {
        match *self {
            Threat::Clear => 0.0,
            Threat::Vehicle { risk, .. } => risk,
            Threat::StaleInRange { .. } | Threat::Blocked { .. } => 1.0,
        }
    }
}

/// The most dangerous of `vehicles` for a slave at `slave`: the nearest stale vehicle within
/// `stale_range_m` if any, else the nearest slave we have the right of way over standing in
/// our `corridor`, else the fresh vehicle of highest risk index among those we yield to (the
/// master; a slave with the right of way, unless we stand in its corridor and it is not in
/// ours). With `clearing_master_line` (the slave stands inside the clearance of the master's
/// line, `avoidance::MasterLine::Clearing`) the fresh master is not rated: the slave clears
/// its line rather than stop on it by Eq. 26 (rule 4 for the master), and the threat is the
/// most dangerous of the others. Work is linear in the number of vehicles (N - 1 per slave,
/// N^2 over a fleet).
pub fn most_dangerous(
    params: &RiskParams,
    slave: &Pose,
    vehicles: &[Vehicle],
    stale_range_m: f64,
    corridor: &Corridor,
    clearing_master_line: bool,
) -> Result<Threat, ControlError> {
    slave.validate("slave pose")?;
    ensure_non_negative("stale_range_m", stale_range_m)?;
    let mut stale: Option<(usize, f64)> = None;
    let mut worst: Option<(usize, f64)> = None;
    let mut blocked: Option<(usize, f64)> = None;
    for (i, v) in vehicles.iter().enumerate() {
        let p = &v.estimate.pose;
        if v.stale {
            let d = ensure_finite(
                "stale vehicle distance",
                (p.position() - slave.position()).norm(),
            )?;
            if d <= stale_range_m && stale.is_none_or(|(_, best)| d < best) {
                stale = Some((i, d));
            }
            continue;
        }
        p.validate("vehicle pose")?;
        // Clearing the master's line, any slave stops us only in our corridor: Eq. 26 against
        // a slave would stop us on the line.
        let corridor_only = match v.priority {
            Priority::Master if clearing_master_line => continue,
            Priority::Master => false,
            // Rules 3 and 5: only a slave standing in our corridor stops us.
            Priority::Ours | Priority::Parked => true,
            Priority::Theirs => clearing_master_line,
        };
        if corridor_only {
            if let Some(ahead) = corridor.ahead(slave, p)
                && blocked.is_none_or(|(_, best)| ahead < best)
            {
                blocked = Some((i, ahead));
            }
            continue;
        }
        // Rule 4: standing in the corridor of a slave with the right of way (and it not in
        // ours), we clear it.
        if v.priority == Priority::Theirs
            && corridor.ahead(p, slave).is_some()
            && corridor.ahead(slave, p).is_none()
        {
            continue;
        }
        let r = risk_index(params, p, slave.x, slave.y)?;
        if r > 0.0 && worst.is_none_or(|(_, best)| r > best) {
            worst = Some((i, r));
        }
    }
    Ok(match (stale, blocked, worst) {
        (Some((index, distance_m)), _, _) => Threat::StaleInRange { index, distance_m },
        (None, Some((index, ahead_m)), _) => Threat::Blocked { index, ahead_m },
        (None, None, Some((index, risk))) => Threat::Vehicle { index, risk },
        (None, None, None) => Threat::Clear,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap
mod tests {
    use super::*;

    fn at(x: f64, y: f64, stale: bool) -> Vehicle {
        Vehicle {
            estimate: MasterEstimate {
                pose: Pose::new(x, y, 0.0),
                speed: 1.0,
                yaw_rate: 0.0,
                age_s: 0.0,
            },
            stale,
            priority: Priority::Master,
            way: None,
        }
    }

    fn slave(x: f64, y: f64, heading_deg: f64, priority: Priority) -> Vehicle {
        let mut v = at(x, y, false);
        v.estimate.pose.heading = heading_deg.to_radians();
        v.priority = priority;
        v
    }

    #[test]
    fn the_highest_risk_index_wins() {
        let p = RiskParams::default();
        let c = Corridor::default();
        let me = Pose::new(0.0, 0.0, 0.0);
        // 12.5 m to the side: 0.458 (the paper's sigma 10 m / 20 m); 5 m behind: 0.969.
        let v = [
            at(-12.5, 0.0, false),
            at(0.0, -5.0, false),
            at(30.0, 0.0, false),
        ];
        let t = most_dangerous(&p, &me, &v, 30.0, &c, false).unwrap();
        let Threat::Vehicle { index, risk } = t else {
            panic!("{t:?}")
        };
        assert_eq!(index, 1);
        assert!((risk - (-0.5f64 * 0.0625).exp()).abs() < 1e-12);
        assert_eq!(t.risk(), risk);
        assert_eq!(
            most_dangerous(&p, &me, &[], 30.0, &c, false).unwrap(),
            Threat::Clear
        );
    }

    #[test]
    fn a_stale_vehicle_in_range_is_maximally_risky_out_of_range_ignored() {
        let p = RiskParams::default();
        let c = Corridor::default();
        let me = Pose::new(0.0, 0.0, 0.0);
        // A fresh vehicle at contact distance still loses to a stale one 25 m away.
        let v = [
            at(0.0, 3.0, false),
            at(25.0, 0.0, true),
            at(20.0, 0.0, true),
        ];
        let t = most_dangerous(&p, &me, &v, 30.0, &c, false).unwrap();
        assert_eq!(
            t,
            Threat::StaleInRange {
                index: 2,
                distance_m: 20.0
            }
        );
        assert_eq!(t.risk(), 1.0);
        // Out of range: only the fresh one counts.
        let t = most_dangerous(&p, &me, &v, 10.0, &c, false).unwrap();
        assert!(matches!(t, Threat::Vehicle { index: 0, .. }), "{t:?}");
        // Range 0 turns the rule off (but for a vehicle exactly on top of us).
        let t = most_dangerous(&p, &me, &v[1..], 0.0, &c, false).unwrap();
        assert_eq!(t, Threat::Clear);
    }

    #[test]
    fn bad_input_is_an_error_not_a_choice() {
        let p = RiskParams::default();
        let c = Corridor::default();
        let me = Pose::new(0.0, 0.0, 0.0);
        assert!(most_dangerous(&p, &me, &[at(f64::NAN, 0.0, false)], 30.0, &c, false).is_err());
        assert!(most_dangerous(&p, &me, &[at(f64::NAN, 0.0, true)], 30.0, &c, false).is_err());
        assert!(most_dangerous(&p, &me, &[], f64::NAN, &c, false).is_err());
        assert!(
            most_dangerous(&p, &Pose::new(f64::INFINITY, 0.0, 0.0), &[], 1.0, &c, false).is_err()
        );
    }

    #[test]
    fn the_slave_without_the_right_of_way_yields_the_other_goes_on() {
        let p = RiskParams::default();
        let c = Corridor::default();
        // Two slaves closing on a crossing at right angles, 8 m from it each: we head north,
        // the other east, 8 m to our left and 8 m ahead.
        let me = Pose::new(0.0, -8.0, 0.0);
        let theirs = [slave(-8.0, 0.0, 90.0, Priority::Theirs)];
        let ours = [slave(-8.0, 0.0, 90.0, Priority::Ours)];
        // It has the right of way: we rate it by Eq. 4 (8 m beside, 8 m behind it: 0.67, a
        // stop on Eq. 26).
        let t = most_dangerous(&p, &me, &theirs, 30.0, &c, false).unwrap();
        let Threat::Vehicle { index: 0, risk } = t else {
            panic!("{t:?}")
        };
        assert!(
            (risk - (-0.5f64 * (0.64 + 0.16)).exp()).abs() < 1e-12,
            "{risk}"
        );
        // We have it: it is not in our corridor (8 m to the side), so we go on.
        assert_eq!(
            most_dangerous(&p, &me, &ours, 30.0, &c, false).unwrap(),
            Threat::Clear
        );
        // ... until it stands in our corridor: then we stop for it.
        let ahead = [slave(1.0, -1.0, 90.0, Priority::Ours)];
        assert_eq!(
            most_dangerous(&p, &me, &ahead, 30.0, &c, false).unwrap(),
            Threat::Blocked {
                index: 0,
                ahead_m: 7.0
            }
        );
        assert_eq!(
            Threat::Blocked {
                index: 0,
                ahead_m: 7.0
            }
            .risk(),
            1.0
        );
        // A parked slave: the same, whatever its id.
        let parked = [slave(-8.0, 0.0, 90.0, Priority::Parked)];
        assert_eq!(
            most_dangerous(&p, &me, &parked, 30.0, &c, false).unwrap(),
            Threat::Clear
        );
        let parked = [slave(1.0, -1.0, 90.0, Priority::Parked)];
        assert!(matches!(
            most_dangerous(&p, &me, &parked, 30.0, &c, false).unwrap(),
            Threat::Blocked { index: 0, .. }
        ));
        // The master is never passed over, even standing nowhere near our corridor.
        let m = [slave(-8.0, 0.0, 90.0, Priority::Master)];
        assert!(matches!(
            most_dangerous(&p, &me, &m, 30.0, &c, false).unwrap(),
            Threat::Vehicle { index: 0, .. }
        ));
    }

    #[test]
    fn a_slave_clearing_the_masters_line_stops_only_for_its_corridor() {
        let p = RiskParams::default();
        let c = Corridor::default();
        let me = Pose::new(0.0, 0.0, 0.0);
        // The master 15 m behind us (risk 0.75, a stop on Eq. 26) and a slave with the right
        // of way 8 m beside us, heading east across our path (risk 0.67).
        let v = [
            slave(0.0, -15.0, 0.0, Priority::Master),
            slave(-8.0, 0.0, 90.0, Priority::Theirs),
        ];
        assert!(matches!(
            most_dangerous(&p, &me, &v, 30.0, &c, false).unwrap(),
            Threat::Vehicle { index: 0, .. }
        ));
        // Clearing the master's line: neither slows us.
        assert_eq!(
            most_dangerous(&p, &me, &v, 30.0, &c, true).unwrap(),
            Threat::Clear
        );
        // ... but a slave in our corridor stops us, whatever its priority, and so does a
        // stale vehicle in range.
        for priority in [Priority::Theirs, Priority::Ours, Priority::Parked] {
            let ahead = [v[0], slave(1.0, 7.0, 90.0, priority)];
            assert_eq!(
                most_dangerous(&p, &me, &ahead, 30.0, &c, true).unwrap(),
                Threat::Blocked {
                    index: 1,
                    ahead_m: 7.0
                },
                "{priority:?}"
            );
        }
        let stale = [v[0], at(0.0, 20.0, true)];
        assert!(matches!(
            most_dangerous(&p, &me, &stale, 30.0, &c, true).unwrap(),
            Threat::StaleInRange { index: 1, .. }
        ));
    }

    #[test]
    fn a_yielding_slave_in_the_others_corridor_clears_it_unless_facing_it() {
        let p = RiskParams::default();
        let c = Corridor::default();
        // We stand 6 m ahead of a slave with the right of way heading north, we head east.
        let me = Pose::new(0.0, 6.0, std::f64::consts::FRAC_PI_2);
        let behind = [slave(0.0, 0.0, 0.0, Priority::Theirs)];
        assert_eq!(
            most_dangerous(&p, &me, &behind, 30.0, &c, false).unwrap(),
            Threat::Clear,
            "we block it: we go on, out of its way"
        );
        // Head-on (each in the other's corridor): we yield as usual, both stop.
        let facing = Pose::new(0.0, 6.0, std::f64::consts::PI);
        assert!(matches!(
            most_dangerous(&p, &facing, &behind, 30.0, &c, false).unwrap(),
            Threat::Vehicle { index: 0, .. }
        ));
        // Out of its corridor, Eq. 4 again.
        let beside = Pose::new(6.0, 6.0, std::f64::consts::FRAC_PI_2);
        assert!(matches!(
            most_dangerous(&p, &beside, &behind, 30.0, &c, false).unwrap(),
            Threat::Vehicle { index: 0, .. }
        ));
        // A stale vehicle in range still wins over everything.
        let mut v = vec![slave(1.0, 9.0, 0.0, Priority::Ours), at(0.0, 20.0, true)];
        assert!(matches!(
            most_dangerous(&p, &me, &v, 30.0, &c, false).unwrap(),
            Threat::StaleInRange { index: 1, .. }
        ));
        v[0].estimate.pose.x = f64::NAN;
        assert!(most_dangerous(&p, &me, &v[..1], 30.0, &c, false).is_err());
    }
}
