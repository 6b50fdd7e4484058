//! The way to the slot (issue 13, joining and leaving a formation; the paper has one slave).
//!
//! FOLLOW drives the slave to its slot (Eq. 5's target point) whatever stands between: in a
//! formation the slots keep the slaves apart, but a slave joining late or changing slot crosses
//! the field between them (the `formation-join-leave` scenario: slave2, joining, drove within
//! 0.50 m of slave3, parked until its own command, before this guard). The guard, each FOLLOW
//! period, against the fleet's other slaves (the master's distance is the slot's, Eq. 5):
//!
//! - **On the way**: a fresh slave ahead of us (in front of our heading) within `clearance_m`
//!   of the straight segment from us to our slot. The clearance is the yield guard's
//!   (`AvoidanceParams::yield_clearance_m`, 6 m: the 4.07 m at which two footprints can first
//!   touch plus 2 m for prediction and stopping: FOLLOW overshoots its straight way on a join
//!   from 6-7 m aside, and with the corridor's 4.5 m half width the scenario's slave2 and
//!   slave3 still came within 3.46 m). A slave in its slot has
//!   nothing on its way while the other slots lie further than that from it (`formation`:
//!   9.4 m).
//! - **Who yields** (`right_of_way`): to a slave on the way that has the right of way over us,
//!   or is parked (rule 5; it cannot move out of the way), we yield by Eq. 26 with its risk
//!   index, as GOTO does, unless we stand in its corridor and it is not in ours (rule 4: we
//!   clear it); one on the way that we have the right of way over stops us only while it stands
//!   in our corridor (rule 3), else it yields to us.
//!
//! Limit: the way is straight, the guard only slows; a joiner whose way runs past a slave
//! holding its slot with the right of way waits behind it (no path around it is planned).

use nalgebra::Vector2;

use super::error::{ControlError, ensure_finite, ensure_non_negative};
use super::fleet_risk::{Threat, Vehicle};
use super::pose::Pose;
use super::right_of_way::{Corridor, Priority};
use super::risk_index::{RiskParams, risk_index};

/// Distance of `p` from the segment `a`-`b`.
fn distance_to_segment(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let s = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p - (a + ab * s)).norm()
}

/// The vehicle a FOLLOW slave at `slave` on its way to `slot` must slow or stop for, among the
/// fleet's other slaves `vehicles` (stale ones are left to `fleet_risk::most_dangerous`):
/// [`Threat::Blocked`] by the nearest slave we have the right of way over that is on the way
/// and in our `corridor`, else [`Threat::Vehicle`], the one of highest Eq. 4 risk among those
/// on the way that we yield to, else [`Threat::Clear`].
pub fn slot_way_threat(
    params: &RiskParams,
    slave: &Pose,
    slot: Vector2<f64>,
    vehicles: &[Vehicle],
    clearance_m: f64,
    corridor: &Corridor,
) -> Result<Threat, ControlError> {
    slave.validate("slave pose")?;
    ensure_non_negative("clearance_m", clearance_m)?;
    ensure_finite("slot x", slot.x)?;
    ensure_finite("slot y", slot.y)?;
    let me = slave.position();
    let mut worst: Option<(usize, f64)> = None;
    let mut blocked: Option<(usize, f64)> = None;
    for (i, v) in vehicles.iter().enumerate() {
        if v.stale || v.priority == Priority::Master {
            continue;
        }
        let p = &v.estimate.pose;
        p.validate("vehicle pose")?;
        let ahead = slave.forward().dot(&(p.position() - me)) > 0.0;
        let on_way = ahead && distance_to_segment(p.position(), me, slot) < clearance_m;
        let in_corridor = corridor.ahead(slave, p);
        // Rule 3: one we have the right of way over on our way and in our corridor stops us.
        let stops = match v.priority {
            Priority::Ours => in_corridor.filter(|_| on_way),
            Priority::Theirs | Priority::Parked | Priority::Master => None,
        };
        // Rule 4: standing in the corridor of a slave with the right of way (and it not in
        // ours), we clear it rather than stop there.
        let clears = v.priority == Priority::Theirs
            && corridor.ahead(p, slave).is_some()
            && in_corridor.is_none();
        if let Some(d) = stops {
            if blocked.is_none_or(|(_, best)| d < best) {
                blocked = Some((i, d));
            }
        } else if on_way && !clears && v.priority != Priority::Ours {
            let r = risk_index(params, p, slave.x, slave.y)?;
            if r > 0.0 && worst.is_none_or(|(_, best)| r > best) {
                worst = Some((i, r));
            }
        }
    }
    Ok(match (blocked, worst) {
        (Some((index, ahead_m)), _) => Threat::Blocked { index, ahead_m },
        (None, Some((index, risk))) => Threat::Vehicle { index, risk },
        (None, None) => Threat::Clear,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap
mod tests {
    use super::*;
    use crate::control::MasterEstimate;

    fn slave(x: f64, y: f64, heading_deg: f64, priority: Priority) -> Vehicle {
        Vehicle {
            estimate: MasterEstimate {
                pose: Pose::new(x, y, heading_deg.to_radians()),
                speed: 0.0,
                yaw_rate: 0.0,
                age_s: 0.0,
            },
            stale: false,
            priority,
            way: None,
        }
    }

    fn threat(me: &Pose, slot: (f64, f64), v: &[Vehicle]) -> Threat {
        let c = Corridor::default();
        let slot = Vector2::new(slot.0, slot.1);
        slot_way_threat(&RiskParams::default(), me, slot, v, 6.0, &c).unwrap()
    }

    #[test]
    fn a_parked_slave_on_the_way_to_the_slot_slows_us_by_eq_26() {
        // The scenario's case: we head north-east from (-4, -24) to our slot at (0, 0);
        // slave3 stands parked at (2, -20), 5.3 m from the way and 7.2 m from us.
        let me = Pose::new(-4.0, -24.0, 30f64.to_radians());
        let parked = [slave(2.0, -20.0, 0.0, Priority::Parked)];
        let t = threat(&me, (0.0, 0.0), &parked);
        let Threat::Vehicle { index: 0, risk } = t else {
            panic!("{t:?}")
        };
        // Its Eq. 4 risk at us (6 m to its left, 4 m behind it): 0.80, a stop on Eq. 26.
        let expected = (-0.5f64 * (0.36 + 0.04)).exp();
        assert!((risk - expected).abs() < 1e-12, "{risk}");
        // One that has the right of way over us: the same.
        let theirs = [slave(2.0, -20.0, 0.0, Priority::Theirs)];
        assert_eq!(threat(&me, (0.0, 0.0), &theirs), t);
        // 6.1 m from the way, behind us, stale, or the master: nothing on the way.
        for v in [
            slave(3.0, -19.0, 0.0, Priority::Parked),
            slave(-5.0, -26.0, 0.0, Priority::Parked),
            Vehicle {
                stale: true,
                ..parked[0]
            },
            slave(2.0, -20.0, 0.0, Priority::Master),
        ] {
            assert_eq!(threat(&me, (0.0, 0.0), &[v]), Threat::Clear, "{v:?}");
        }
    }

    #[test]
    fn in_its_slot_a_slave_of_the_formation_has_nothing_on_its_way() {
        // `formation`: slave3 8 m behind the master, slave1 and slave2 5 m beside it (9.4 m
        // from slave3), slave3 just off its slot: nothing on its way, whoever has priority.
        let me = Pose::new(0.3, -8.0, 5f64.to_radians());
        let v = [
            slave(5.0, 0.0, 0.0, Priority::Theirs),
            slave(-5.0, 0.0, 0.0, Priority::Theirs),
        ];
        assert_eq!(threat(&me, (0.0, -8.0), &v), Threat::Clear);
    }

    #[test]
    fn a_slave_we_have_the_right_of_way_over_stops_us_only_in_our_corridor() {
        let me = Pose::new(0.0, 0.0, 0.0);
        // On the way 8 m ahead, in the corridor: stop.
        let ahead = [slave(1.0, 8.0, 90.0, Priority::Ours)];
        assert_eq!(
            threat(&me, (0.0, 30.0), &ahead),
            Threat::Blocked {
                index: 0,
                ahead_m: 8.0
            }
        );
        // Near the way (5 m beside it) but out of the corridor: it yields to us, we go on.
        let beside = [slave(5.0, 8.0, 90.0, Priority::Ours)];
        assert_eq!(threat(&me, (0.0, 30.0), &beside), Threat::Clear);
        // A blocking one wins over one we yield to.
        let both = [slave(-3.0, 10.0, 0.0, Priority::Theirs), ahead[0]];
        assert!(matches!(
            threat(&me, (0.0, 30.0), &both),
            Threat::Blocked { index: 1, .. }
        ));
    }

    #[test]
    fn a_yielding_slave_in_the_corridor_of_the_other_clears_it() {
        // We head east from (0, 6) to our slot at (10, 4); a slave with the right of way at
        // (3, 0) heads north, 5.3 m from our way: we stand 6 m ahead in its corridor and it
        // is 6 m beside ours, so we go on (rule 4) rather than stop there and block it.
        let me = Pose::new(0.0, 6.0, 90f64.to_radians());
        let other = [slave(3.0, 0.0, 0.0, Priority::Theirs)];
        assert_eq!(threat(&me, (10.0, 4.0), &other), Threat::Clear);
        // Without its corridor (it heading east too) we yield to it by Eq. 26.
        let beside = [slave(3.0, 0.0, 90.0, Priority::Theirs)];
        assert!(matches!(
            threat(&me, (10.0, 4.0), &beside),
            Threat::Vehicle { index: 0, .. }
        ));
        // Each in the other's corridor (we head south at it): we yield, as in `fleet_risk`.
        let facing = Pose::new(0.0, 6.0, std::f64::consts::PI);
        assert!(matches!(
            threat(&facing, (0.0, -10.0), &other),
            Threat::Vehicle { index: 0, .. }
        ));
    }

    #[test]
    fn bad_input_is_an_error() {
        let c = Corridor::default();
        let p = RiskParams::default();
        let me = Pose::new(0.0, 0.0, 0.0);
        let ok = Vector2::new(0.0, 10.0);
        let nan = [slave(f64::NAN, 1.0, 0.0, Priority::Parked)];
        assert!(slot_way_threat(&p, &me, ok, &nan, 6.0, &c).is_err());
        assert!(slot_way_threat(&p, &me, Vector2::new(f64::NAN, 0.0), &[], 6.0, &c).is_err());
        assert!(slot_way_threat(&p, &me, ok, &[], f64::NAN, &c).is_err());
        let bad = Pose::new(f64::INFINITY, 0.0, 0.0);
        assert!(slot_way_threat(&p, &bad, ok, &[], 6.0, &c).is_err());
    }
}
