//! Yield by intent (issue 24; our rule, the paper has one slave).
//!
//! Eq. 26 against another slave slows a GOTO slave whenever the other is inside the
//! sigma = 10 m / 20 m ellipse, whether or not their paths meet: in the fleet Monte Carlo the
//! slaves crawled past each other at 0.2-0.5 m/s for minutes and a third of them did not
//! arrive within 200 s. Here each slave tells the fleet its way ahead (`V`'s
//! [`crate::link::WayAhead`]: four points of its path, [`WAY_SPACING_M`] apart), and a slave
//! without the right of way over another (`right_of_way` rule 2) judges that other by the
//! two ways instead:
//!
//! - **Free**: no point of our way within [`CONFLICT_CLEARANCE_M`] of its way: it is no
//!   threat by Eq. 26 (it still stops us if it stands in our corridor, rule 3).
//! - **Go first**: the ways meet, but we leave the conflict zone (the part of our way within
//!   the clearance of its way) at our cruise speed [`GO_FIRST_MARGIN_S`] before it could
//!   enter the zone at [`ASSUMED_TOP_SPEED_MPS`], whatever speed it has now. Its corridor
//!   (rule 3) is the backstop should it come sooner.
//! - **Hold**: otherwise we stop short of the zone (a speed cap falling to 0 at its entry,
//!   as the yield guard does against the master's line) and wait there, at least the
//!   clearance from its way, until its way no longer meets ours: it has passed.
//! - **In the zone**: we already stand within the clearance of its way: the rules before
//!   intent apply (Eq. 26 and rule 4, clear its corridor), the cautious side.
//!
//! Why no wait lasts forever: a slave holds only for a slave with the right of way (the id
//! order, total), so every chain of holding slaves ends at one that holds for nobody; that
//! one stops only for the master (which passes), a stale vehicle in range, or a vehicle in its
//! corridor — and a holding slave waits at least [`CONFLICT_CLEARANCE_M`] (6 m) from the way
//! of the one it holds for, outside its corridor (4.5 m half width). See docs/fleet.md.

use nalgebra::Vector2;

/// Spacing of the points of the way ahead a slave broadcasts, m (four of them: 32 m, 27 s
/// at 1.2 m/s).
pub const WAY_SPACING_M: f64 = 8.0;

/// Two ways conflict where they come within this of each other, m: above the 4.1 m contact
/// distance of two footprints and the corridor's 4.5 m half width
/// (`right_of_way::CORRIDOR_HALF_WIDTH_M`), so a slave holding at the zone's edge stands
/// outside the corridor of the one it waits for, plus 1.5 m for the 0.1 m wire rounding,
/// the chords of a curved way and the prediction over the 0.5 s state period.
pub const CONFLICT_CLEARANCE_M: f64 = 6.0;

/// The speed the other slave is assumed to reach when we judge whether we go first, m/s:
/// above every cruise speed of the fleet (the Monte Carlo draws 0.8-1.2 m/s).
pub const ASSUMED_TOP_SPEED_MPS: f64 = 1.5;

/// We go first only if we leave the zone this long before the other could enter it, s.
pub const GO_FIRST_MARGIN_S: f64 = 3.0;

/// Points of another vehicle's way as we test it: where it is predicted to be now, then the
/// points of the way ahead it told.
pub const WAY_LEN: usize = crate::link::WAY_AHEAD_POINTS + 1;

/// Another slave's way: its predicted position, then its way ahead, local (east, north), m.
pub type Way = [Vector2<f64>; WAY_LEN];

/// At or above this Eq. 4 risk of the master at us, the rules before intent apply (the
/// master's line rules first): 0.1 is ~21 m beside the master or ~43 m ahead of it.
pub const NEAR_MASTER_RISK: f64 = 0.1;

/// Our way comes within this of the master's line, m (its 6 m clearance plus 2 m): the rules
/// before intent apply while the master is yet to pass there.
pub const MASTER_LINE_MARGIN_M: f64 = 8.0;

/// Whether any point of `own` (our way ahead) lies within [`MASTER_LINE_MARGIN_M`] of the
/// line of the master at `master` (its heading, both ways) at a point the master has not
/// passed by that margin. Intent let a slave into the master's band ahead of a slave that
/// then stopped short of the line in its way, holding it there (fleet Monte Carlo seed 1568,
/// 2.05 m); near the master's line a slave keeps yielding by Eq. 26 as before.
#[must_use]
pub fn crosses_master_line(own: &[Vector2<f64>], master: &crate::control::Pose) -> bool {
    own.iter().any(|p| {
        let rel = p - master.position();
        master.right().dot(&rel).abs() < MASTER_LINE_MARGIN_M
            && master.forward().dot(&rel) > -MASTER_LINE_MARGIN_M
    })
}

/// Beyond this from the master, m (the paper's sigma_x = 10 m plus 2 m), a fleet slave
/// whose way keeps clear of the master's line does not slow for it by Eq. 26 (issue 24).
pub const MASTER_FREE_M: f64 = 12.0;

/// Whether the master at `master` asks nothing of our way `own` (from our position,
/// `own[0]`) by Eq. 26: we are more than [`MASTER_FREE_M`] from it and no point of our way
/// comes within [`MASTER_LINE_MARGIN_M`] of its line where it has yet to pass
/// ([`crosses_master_line`]). Eq. 26 held slaves driving 9 m beside the master's line for
/// 95 s while it passed (fleet Monte Carlo seed 35); the master never avoids, so wherever our
/// ways come near, the rules before intent apply. Empty or non-finite input: `false`.
#[must_use]
pub fn clear_of_master(own: &[Vector2<f64>], master: &crate::control::Pose) -> bool {
    let Some(at) = own.first() else {
        return false;
    };
    let d = (at - master.position()).norm();
    d.is_finite() && d > MASTER_FREE_M && !crosses_master_line(own, master)
}

/// How far ahead we look along our own path, m.
pub const OWN_HORIZON_M: f64 = 40.0;

/// Spacing of the points of our own path we test, m.
pub const OWN_STEP_M: f64 = 1.0;

/// What another slave's way asks of us.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Yield {
    /// Our ways do not meet.
    Free,
    /// They meet, but we leave the zone well before it can enter.
    GoFirst,
    /// Stop short of the zone, which begins this far ahead along our path, m.
    Hold {
        /// Distance along our path to the first point within the clearance of its way, m.
        stop_in_m: f64,
    },
    /// We stand within the clearance of its way already.
    InZone,
}

/// Distance from `p` to the segment `a`-`b`, and how far along it the closest point lies.
fn to_segment(p: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>) -> (f64, f64) {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let u = if len2 > 0.0 {
        ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p - (a + ab * u)).norm(), u * len2.sqrt())
}

/// Distance from `p` to the polyline `way` and the arc length along it of the closest point.
fn to_way(p: Vector2<f64>, way: &[Vector2<f64>]) -> (f64, f64) {
    let mut best = (f64::INFINITY, 0.0);
    let mut arc = 0.0;
    if let [only] = way {
        return ((p - only).norm(), 0.0);
    }
    for w in way.windows(2) {
        let (d, u) = to_segment(p, w[0], w[1]);
        if d < best.0 {
            best = (d, arc + u);
        }
        arc += (w[1] - w[0]).norm();
    }
    best
}

/// Judge the other slave's `way` (its position first, then its way ahead) against `own`, our
/// path ahead from our position (`own[0]`), its points [`OWN_STEP_M`] apart; `own_cruise_mps`
/// is our cruise speed. Non-finite or empty input gives [`Yield::InZone`] (the rules before
/// intent: the cautious side).
#[must_use]
pub fn judge(own: &[Vector2<f64>], own_cruise_mps: f64, way: &[Vector2<f64>]) -> Yield {
    let finite = |v: &Vector2<f64>| v.x.is_finite() && v.y.is_finite();
    if own.is_empty() || way.is_empty() || !own.iter().chain(way).all(finite) {
        return Yield::InZone;
    }
    // The bounding test first: no point of ours near any of its points' hull.
    let mut zone: Option<(f64, f64, f64)> = None; // (s_in, s_out, u_min)
    let mut s = 0.0;
    for (k, p) in own.iter().enumerate() {
        if k > 0 {
            s += (p - own[k - 1]).norm();
        }
        let (d, u) = to_way(*p, way);
        if d < CONFLICT_CLEARANCE_M {
            zone = Some(match zone {
                None => (s, s, u),
                Some((s_in, _, u_min)) => (s_in, s, u_min.min(u)),
            });
        }
    }
    let Some((s_in, s_out, u_min)) = zone else {
        return Yield::Free;
    };
    if s_in <= 0.0 {
        return Yield::InZone;
    }
    let other_in_s = (u_min - CONFLICT_CLEARANCE_M).max(0.0) / ASSUMED_TOP_SPEED_MPS;
    let own_out_s = if own_cruise_mps > 0.0 {
        (s_out + OWN_STEP_M) / own_cruise_mps
    } else {
        f64::INFINITY
    };
    if own_out_s + GO_FIRST_MARGIN_S < other_in_s {
        Yield::GoFirst
    } else {
        Yield::Hold { stop_in_m: s_in }
    }
}

/// A head-on standoff (issue 24): a slave with the right of way stands in our corridor and we
/// in its (`right_of_way` rules 3 and 4 stop both). After standing so for this long, s, the
/// one without the right of way takes a path change.
pub const STANDOFF_S: f64 = 5.0;

/// Below this speed a slave counts as standing, m/s.
pub const STANDING_MPS: f64 = 0.05;

/// The path change of a standoff: a side step by this much, m, away from the side the other
/// stands on (above the corridor's 4.5 m half width: its corridor is clear once we are
/// there) ...
pub const SIDE_STEP_M: f64 = 8.0;

/// ... reached this far ahead, m (an S-curve the tractors' 4 m turning radius drives).
pub const SIDE_STEP_AHEAD_M: f64 = 12.0;

/// On the path change we still stop for the one we stood head-on with once its centre comes
/// within this of ours ahead of us, m: the contact distance (4.1 m) plus a stop from 1 m/s
/// and the prediction's error over the 0.5 s state period (fleet Monte Carlo seed 168
/// stopped 4.08 m off with 4.6 m).
pub const SIDE_STEP_GUARD_M: f64 = 6.0;

/// The intermediate pose of the path change (Fig. 12's intermediate pathway) of the slave at
/// `pose` standing head-on with a vehicle at `other`: the side step away from the side
/// `other` stands on (to the right when straight ahead), heading as `pose`. While on it, the
/// slave does not stop for that vehicle while it still has the slave in its corridor (with
/// the right of way, it stands for the slave: rule 3) unless it comes within
/// [`SIDE_STEP_GUARD_M`] ahead; the side step takes the slave out of its corridor.
#[must_use]
pub fn side_step(pose: &crate::control::Pose, other: Vector2<f64>) -> crate::control::Pose {
    let side = if pose.right().dot(&(other - pose.position())) > 0.0 {
        -1.0
    } else {
        1.0
    };
    let p =
        pose.position() + pose.right() * (side * SIDE_STEP_M) + pose.forward() * SIDE_STEP_AHEAD_M;
    crate::control::Pose::new(p.x, p.y, pose.heading)
}

/// The path change of a deadlock: the side step ([`SIDE_STEP_M`] aside, [`SIDE_STEP_AHEAD_M`]
/// ahead) to the side whose way — to the step point, then as far on — keeps farther from
/// every vehicle at `around` (their positions); to the right when both keep as far. A
/// cycle of waits stands round one spot, so the side away from one of them may lead into
/// another (fleet Monte Carlo seed 17: 4.6 m short of slave2, for good).
#[must_use]
pub fn clear_side_step(
    pose: &crate::control::Pose,
    around: &[Vector2<f64>],
) -> crate::control::Pose {
    let at = pose.position();
    let clearance = |side: f64| {
        let p = at + pose.right() * (side * SIDE_STEP_M) + pose.forward() * SIDE_STEP_AHEAD_M;
        let on = p + pose.forward() * SIDE_STEP_AHEAD_M;
        let c = around
            .iter()
            .map(|q| to_segment(*q, at, p).0.min(to_segment(*q, p, on).0))
            .fold(f64::INFINITY, f64::min);
        (c, p)
    };
    let (right, left) = (clearance(1.0), clearance(-1.0));
    let p = if left.0 > right.0 { left.1 } else { right.1 };
    crate::control::Pose::new(p.x, p.y, pose.heading)
}

/// A deadlock (issue 24): standing slaves, each waiting for the next, round to us. We look
/// for one among at most this many standing slaves with the right of way over us.
pub const DEADLOCK_MAX: usize = 16;

/// ... within this of us, m.
pub const DEADLOCK_RANGE_M: f64 = 30.0;

/// A hold by intent counts as waiting when it stops us within this, m (its speed cap is
/// under 0.25 /s x 1 m).
pub const DEADLOCK_HOLD_M: f64 = 2.0;

/// The deadlock detector (issue 24): `others` are standing slaves with the right of way over
/// us (their poses from the state broadcasts), each with whether we wait for it (it stands
/// in our corridor, or we hold by intent for its way). One of them waits for another, or
/// for us, when that one stands in its `corridor` (rule 3 stops it; the rules before intent
/// stop it too). If a chain of such waits leads from one we wait for back to us, we are the
/// lowest in the order on a cycle: nobody on it will move first. Returns the index of the
/// one we wait for on that cycle. Only the first [`DEADLOCK_MAX`] of `others` count.
#[must_use]
pub fn deadlock(
    me: &crate::control::Pose,
    others: &[(crate::control::Pose, bool)],
    corridor: &crate::control::right_of_way::Corridor,
) -> Option<usize> {
    let others = others
        .get(..others.len().min(DEADLOCK_MAX))
        .unwrap_or(others);
    // `leads`: the set (bits) of the others from which a chain of waits reaches us.
    let mut leads: u32 = 0;
    for (i, (p, _)) in others.iter().enumerate() {
        if corridor.ahead(p, me).is_some() {
            leads |= 1 << i;
        }
    }
    loop {
        let before = leads;
        for (i, (p, _)) in others.iter().enumerate() {
            let waits_on_lead = others.iter().enumerate().any(|(j, (q, _))| {
                j != i && leads & (1 << j) != 0 && corridor.ahead(p, q).is_some()
            });
            if waits_on_lead {
                leads |= 1 << i;
            }
        }
        if leads == before {
            break;
        }
    }
    others
        .iter()
        .enumerate()
        .position(|(i, (_, we_wait))| *we_wait && leads & (1 << i) != 0)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;

    fn line(from: (f64, f64), dir: (f64, f64), n: usize, step: f64) -> Vec<Vector2<f64>> {
        let d = Vector2::new(dir.0, dir.1).normalize();
        (0..n)
            .map(|k| Vector2::new(from.0, from.1) + d * (k as f64 * step))
            .collect()
    }

    /// Our way north from (0, -20); theirs east along y = 0 from `x0`, 32 m ahead.
    fn crossing(x0: f64) -> Yield {
        let own = line((0.0, -20.0), (0.0, 1.0), 41, 1.0);
        let way = line((x0, 0.0), (1.0, 0.0), 5, 8.0);
        judge(&own, 1.0, &way)
    }

    #[test]
    fn ways_that_do_not_meet_are_free() {
        // Theirs runs parallel 7 m to the side: beyond the 6 m clearance.
        let own = line((0.0, 0.0), (0.0, 1.0), 41, 1.0);
        let way = line((7.0, 40.0), (0.0, -1.0), 5, 8.0);
        assert_eq!(judge(&own, 1.0, &way), Yield::Free);
        // 5.9 m: within it, from where their way ends (40 - 32 = 8 m ahead of us).
        let way = line((5.9, 40.0), (0.0, -1.0), 5, 8.0);
        assert!(matches!(judge(&own, 1.0, &way), Yield::Hold { .. }));
        // Past the crossing: their way starts 7 m beyond our path and leads away.
        assert_eq!(crossing(7.0), Yield::Free);
    }

    #[test]
    fn a_crossing_holds_us_short_of_the_zone() {
        // They are 10 m before the crossing: we hold 6 m before it (20 - 6 = 14 m ahead).
        let Yield::Hold { stop_in_m } = crossing(-10.0) else {
            panic!("{:?}", crossing(-10.0));
        };
        assert!((stop_in_m - 15.0).abs() <= 1.0, "{stop_in_m}");
    }

    #[test]
    fn we_go_first_when_we_clear_the_zone_long_before_they_can_come() {
        // Zone from 14 to 26 m at 1 m/s: out at 27 s. They are 32 m off the crossing but the
        // way they tell ends there: (32 - 6) / 1.5 = 17.3 s: hold.
        assert!(matches!(crossing(-32.0), Yield::Hold { .. }));
        // Nearer the crossing at 1.2 m/s: our zone is 3-13 m, out in (13 + 1) / 1.2 = 11.7 s;
        // they enter no sooner than (32 - 6) / 1.5 = 17.3 s: 11.7 + 3 < 17.3.
        let own = line((0.0, -8.0), (0.0, 1.0), 41, 1.0);
        let way = line((-32.0, 0.0), (1.0, 0.0), 5, 8.0);
        assert_eq!(judge(&own, 1.2, &way), Yield::GoFirst);
        // Slower, 0.8 m/s: out in 17.5 s: hold.
        assert!(matches!(judge(&own, 0.8, &way), Yield::Hold { .. }));
    }

    #[test]
    fn standing_in_their_way_is_the_cautious_case() {
        let own = line((0.0, -3.0), (0.0, 1.0), 41, 1.0);
        let way = line((-10.0, 0.0), (1.0, 0.0), 5, 8.0);
        assert_eq!(judge(&own, 1.0, &way), Yield::InZone);
        // Bad input: the cautious case too.
        assert_eq!(judge(&[], 1.0, &way), Yield::InZone);
        let nan = vec![Vector2::new(f64::NAN, 0.0)];
        assert_eq!(judge(&own, 1.0, &nan), Yield::InZone);
    }

    #[test]
    fn the_side_step_is_to_the_right_and_ahead() {
        // Heading north, the other straight ahead: right (east).
        let at = crate::control::Pose::new(1.0, 2.0, 0.0);
        let s = side_step(&at, Vector2::new(1.0, 14.0));
        assert!((s.x - 9.0).abs() < 1e-12 && (s.y - 14.0).abs() < 1e-12 && s.heading == 0.0);
        // The other a little to our right: left (west), away from it.
        let s = side_step(&at, Vector2::new(2.0, 14.0));
        assert!((s.x + 7.0).abs() < 1e-12 && (s.y - 14.0).abs() < 1e-12);
        // Heading east, the other ahead a little to the left (north): right is south.
        let east = crate::control::Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let s = side_step(&east, Vector2::new(12.0, 1.0));
        assert!(
            (s.x - 12.0).abs() < 1e-9 && (s.y + 8.0).abs() < 1e-9,
            "{s:?}"
        );
    }

    #[test]
    fn a_way_across_the_masters_line_ahead_of_it_is_near_the_master() {
        // The master at the origin heading east: its line is y = 0.
        let m = crate::control::Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let across = line((20.0, -30.0), (0.0, 1.0), 41, 1.0);
        assert!(crosses_master_line(&across, &m));
        // Ending 8.5 m short of the line: not near.
        let short = line((20.0, -48.5), (0.0, 1.0), 41, 1.0);
        assert!(!crosses_master_line(&short, &m));
        // Crossing 10 m behind the master (it has passed there): not near.
        let behind = line((-10.0, -30.0), (0.0, 1.0), 41, 1.0);
        assert!(!crosses_master_line(&behind, &m));
    }

    #[test]
    fn a_way_of_one_point_is_a_vehicle_standing_there() {
        let own = line((0.0, 0.0), (0.0, 1.0), 41, 1.0);
        assert!(matches!(
            judge(&own, 1.0, &[Vector2::new(0.0, 20.0)]),
            Yield::Hold { stop_in_m } if (stop_in_m - 15.0).abs() <= 1.0
        ));
        assert_eq!(judge(&own, 1.0, &[Vector2::new(10.0, 20.0)]), Yield::Free);
    }

    #[test]
    fn a_cycle_of_standing_slaves_back_to_us_is_a_deadlock() {
        use crate::control::Pose;
        use crate::control::right_of_way::Corridor;
        let c = Corridor::default();
        let deg = |d: f64| d.to_radians();
        // Fleet Monte Carlo seed 17 at the end: slave3 (us) has slave1 in its corridor,
        // slave1 has slave2 in its, slave2 has us in its.
        let me = Pose::new(1.8, 6.5, deg(-127.0));
        let s1 = Pose::new(-7.9, -0.4, deg(160.0));
        let s2 = Pose::new(-3.7, -3.5, deg(22.0));
        assert!(c.ahead(&me, &s1).is_some() && c.ahead(&s1, &s2).is_some());
        assert!(c.ahead(&s2, &me).is_some());
        assert_eq!(deadlock(&me, &[(s2, false), (s1, true)], &c), Some(1));
        // We wait for no one: no deadlock of ours.
        assert_eq!(deadlock(&me, &[(s2, false), (s1, false)], &c), None);
        // The chain does not come back to us (slave2 faces away): none.
        let s2_away = Pose::new(-3.7, -3.5, deg(-158.0));
        assert_eq!(deadlock(&me, &[(s2_away, false), (s1, true)], &c), None);
        // Head-on: a cycle of two.
        let ahead = Pose::new(
            1.8 + 8.0 * deg(-127.0).sin(),
            6.5 + 8.0 * deg(-127.0).cos(),
            deg(53.0),
        );
        assert_eq!(deadlock(&me, &[(ahead, true)], &c), Some(0));
        assert_eq!(deadlock(&me, &[], &c), None);
    }

    #[test]
    fn the_deadlock_detector_looks_at_the_first_sixteen_only() {
        use crate::control::Pose;
        use crate::control::right_of_way::Corridor;
        let c = Corridor::default();
        let me = Pose::new(0.0, 0.0, 0.0);
        // Head-on 8 m ahead; sixteen others far off, in no one's corridor.
        let head_on = (Pose::new(0.0, 8.0, std::f64::consts::PI), true);
        let far: Vec<(Pose, bool)> = (0..16)
            .map(|k| (Pose::new(100.0 + 20.0 * f64::from(k), 0.0, 0.0), false))
            .collect();
        let mut first = vec![head_on];
        first.extend_from_slice(&far);
        assert_eq!(deadlock(&me, &first, &c), Some(0));
        let mut last = far.clone();
        last.push(head_on);
        assert_eq!(deadlock(&me, &last, &c), None);
    }

    #[test]
    fn the_deadlocks_side_step_keeps_clear_of_the_others() {
        use crate::control::Pose;
        // Heading north: nobody around, to the right.
        let at = Pose::new(0.0, 0.0, 0.0);
        let s = clear_side_step(&at, &[]);
        assert!((s.x - 8.0).abs() < 1e-12 && (s.y - 12.0).abs() < 1e-12 && s.heading == 0.0);
        // One ahead a little to the left, one 6 m to the right, 10 m ahead: the right step
        // passes 2 m from that one, the left 7 m from the first: left.
        let s = clear_side_step(&at, &[Vector2::new(-1.0, 12.0), Vector2::new(6.0, 10.0)]);
        assert!((s.x + 8.0).abs() < 1e-12, "{s:?}");
        // Seed 17 at 88 s: slave3 at (1.8, 6.5) heading -127 deg, slave1 at (-7.9, -0.4)
        // just right of ahead, slave2 at (-3.7, -3.5) left: the step goes right, away from
        // slave2 (the way away from slave1 alone led 4.6 m short of slave2).
        let me = Pose::new(1.8, 6.5, (-127.0f64).to_radians());
        let s = clear_side_step(&me, &[Vector2::new(-7.9, -0.4), Vector2::new(-3.7, -3.5)]);
        let rel = s.position() - me.position();
        assert!(me.right().dot(&rel) > 0.0, "{s:?}");
    }

    #[test]
    fn a_way_beside_the_masters_line_is_clear_of_it_beyond_twelve_metres() {
        // The master at the origin heading east; our way west along y = -9, 30 m ahead of it.
        let m = crate::control::Pose::new(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        let beside = line((30.0, -9.0), (-1.0, 0.0), 41, 1.0);
        assert!(clear_of_master(&beside, &m));
        // 7 m beside its line: within its 8 m margin, Eq. 26 as before.
        let near = line((30.0, -7.0), (-1.0, 0.0), 41, 1.0);
        assert!(!clear_of_master(&near, &m));
        // 9 m beside but abeam of it (within 12 m): Eq. 26 as before.
        let abeam = line((3.0, -9.0), (-1.0, 0.0), 41, 1.0);
        assert!(!clear_of_master(&abeam, &m));
        // Across its line ahead of it: not clear.
        let across = line((20.0, -30.0), (0.0, 1.0), 41, 1.0);
        assert!(!clear_of_master(&across, &m));
        assert!(!clear_of_master(&[], &m));
        assert!(!clear_of_master(&[Vector2::new(f64::NAN, 0.0)], &m));
    }
}
