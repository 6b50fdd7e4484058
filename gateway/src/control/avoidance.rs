//! Avoiding the master in GOTO (paper section 2.2 and 3.2.1): slow down (Eq. 26) or change
//! the pathway by blending a feed-forward steering angle into the feedback one (Eqs. 27-28).
//!
//! Which action is allowed depends on the field operation (section 2.2): during tillage or
//! planting the pathway cannot be changed, so the slave slows down; in transport (e.g. hay on a
//! meadow) it may change its pathway.

use serde::{Deserialize, Serialize};

use super::error::{ControlError, ensure_non_negative, ensure_positive};
use super::pose::Pose;

/// The field operation in progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Operation {
    /// Tillage: the pathway is fixed, slow down only.
    Tillage,
    /// Planting: the pathway is fixed, slow down only.
    Planting,
    /// Transport: the pathway may be changed.
    Transport,
}

/// The action taken when the risk index rises.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AvoidanceMode {
    /// No avoidance: the risk is computed and reported only (Fig. 8's static-obstacle run).
    None,
    /// Reduce speed with the risk (Eq. 26).
    SlowDown,
    /// Blend in a feed-forward turn with the risk (Eqs. 27-28).
    ChangePathway,
}

impl Operation {
    /// Whether `mode` is permitted during this operation.
    #[must_use]
    pub fn allows(self, mode: AvoidanceMode) -> bool {
        match mode {
            AvoidanceMode::None | AvoidanceMode::SlowDown => true,
            AvoidanceMode::ChangePathway => self == Operation::Transport,
        }
    }

    /// `Ok(mode)` if permitted, else [`ControlError::AvoidanceNotAllowed`].
    pub fn check(self, mode: AvoidanceMode) -> Result<AvoidanceMode, ControlError> {
        if self.allows(mode) {
            Ok(mode)
        } else {
            Err(ControlError::AvoidanceNotAllowed {
                operation: self,
                mode,
            })
        }
    }
}

/// Coefficients of Eqs. 26-28 (defaults the paper's: slope 1.6, 40 deg, 0.04) and of our two
/// additions, which the paper does not have: the yield guard ([`yield_speed_cap`]) and the
/// feed-forward heading cap ([`feedforward_heading_factor`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AvoidanceParams {
    /// Eq. 26 slope: speed falls by `slope * risk` of the cruise speed. Default 1.6.
    pub slow_down_slope: f64,
    /// Eq. 27 feed-forward steering magnitude, rad. Default 40 deg.
    pub feedforward_steer_rad: f64,
    /// Eq. 28 risk scale. Default 0.04.
    pub risk_scale: f64,
    /// Yield guard: the slave stops at least this far (centre to the master's centre line,
    /// m) from the path of a master that has yet to cross its own. Default 6.0 m: 4.07 m at
    /// which two 3.6 m x 1.9 m footprints can first touch in any orientation (twice the
    /// half-diagonal), plus 2 m for the prediction and the stopping overshoot. 0 disables it.
    pub yield_clearance_m: f64,
    /// Yield guard: speed cap per metre left to the clearance line, 1/s. Default 0.25.
    pub yield_gain_per_s: f64,
    /// Yield guard: only a master due at the crossing within this time acts, s. Default 40.
    pub yield_horizon_s: f64,
    /// Eq. 27 feed-forward cap: the feed-forward is faded out linearly as the heading deviates
    /// from the path's between `feedforward_fade_start_rad` and this, rad (beyond it only the
    /// Eq. 25 feedback steers, so the slave swerves and returns, never loops). Default 90 deg.
    pub feedforward_max_deviation_rad: f64,
    /// Eq. 27 feed-forward cap: start of the fade, rad. Default 60 deg.
    pub feedforward_fade_start_rad: f64,
}

impl Default for AvoidanceParams {
    fn default() -> Self {
        Self {
            slow_down_slope: 1.6,
            feedforward_steer_rad: 40f64.to_radians(),
            risk_scale: 0.04,
            yield_clearance_m: 6.0,
            yield_gain_per_s: 0.25,
            yield_horizon_s: 40.0,
            feedforward_max_deviation_rad: 90f64.to_radians(),
            feedforward_fade_start_rad: 60f64.to_radians(),
        }
    }
}

impl AvoidanceParams {
    /// Errors unless slope >= 0, feed-forward >= 0, risk scale > 0, yield clearance >= 0,
    /// yield gain and horizon > 0, and 0 <= fade start < max deviation (all finite).
    pub fn validate(&self) -> Result<(), ControlError> {
        ensure_non_negative("slow_down_slope", self.slow_down_slope)?;
        ensure_non_negative("feedforward_steer_rad", self.feedforward_steer_rad)?;
        ensure_positive("risk_scale", self.risk_scale)?;
        ensure_non_negative("yield_clearance_m", self.yield_clearance_m)?;
        ensure_positive("yield_gain_per_s", self.yield_gain_per_s)?;
        ensure_positive("yield_horizon_s", self.yield_horizon_s)?;
        ensure_non_negative(
            "feedforward_fade_start_rad",
            self.feedforward_fade_start_rad,
        )?;
        ensure_positive(
            "feedforward_max_deviation_rad - feedforward_fade_start_rad",
            self.feedforward_max_deviation_rad - self.feedforward_fade_start_rad,
        )?;
        Ok(())
    }
}

/// Below this speed (m/s) the master is treated as having no path to yield to (Eq. 26 alone
/// handles a still master).
pub const YIELD_MIN_MASTER_SPEED_MPS: f64 = 0.05;

/// The slave's heading must close on the master's line at least this fast (sine of the angle
/// between them) for the yield guard to act: a slave running along the master's line has no
/// crossing to stop short of.
pub const YIELD_MIN_CLOSING_SINE: f64 = 0.2;

/// How far inside the clearance a slave closing on the master's line, held by the yield guard,
/// still stops (speed cap 0) rather than clears it, m: a slave stopped by the guard overshoots the clearance
/// line by a few cm to dm (0.15 m in fleet Monte Carlo seed 46), and 6 m - 1 m stays above
/// the 4.1 m contact distance; deeper inside it clears the line ([`MasterLine::Clearing`]).
pub const YIELD_OVERSHOOT_M: f64 = 1.0;

/// The yield guard, our addition to Eq. 26 (the paper has none). Eq. 26 stops the slave
/// wherever the risk says, which for a master approaching obliquely from ahead (crossing
/// angles ~120-135 deg) can be 2-3 m from the master's line: the master then drives into the
/// stopped slave (Monte Carlo seeds 768, 449, 507, 916, 958 before this guard). Like a driver
/// yielding at a crossing, the slave must stop short of the master's path instead, not on it.
///
/// With `p` the slave's distance from the master's (straight, predicted) centre line and
/// `c = sin` of the angle at which the slave's heading closes on that line, the distance along
/// the slave's heading to the clearance line is `d = (p - clearance) / c`, and the speed is
/// capped to `gain * d` (0 once `d <= 0`). The cap applies only while the master is moving,
/// the slave closes on its line, and the master has not yet passed the crossing point by the
/// clearance, but will reach it within `horizon`. A slave already inside the clearance
/// gets no cap (`None`): stopping there would be worse than Eq. 26's choice. Non-finite inputs
/// give `None`.
#[must_use]
pub fn yield_speed_cap(
    slave: &Pose,
    master: &Pose,
    master_speed_mps: f64,
    params: &AvoidanceParams,
) -> Option<f64> {
    let finite = [
        slave.x,
        slave.y,
        slave.heading,
        master.x,
        master.y,
        master.heading,
        master_speed_mps,
    ]
    .iter()
    .all(|v| v.is_finite());
    if !finite || params.yield_clearance_m <= 0.0 || master_speed_mps < YIELD_MIN_MASTER_SPEED_MPS {
        return None;
    }
    let rel = slave.position() - master.position();
    let signed_p = master.right().dot(&rel); // > 0: slave right of the master's line
    let p = signed_p.abs();
    // Rate at which moving forward brings the slave closer to the line, per metre.
    let closing = -signed_p.signum() * master.right().dot(&slave.forward());
    if closing < YIELD_MIN_CLOSING_SINE {
        return None;
    }
    if p <= params.yield_clearance_m {
        return None; // already inside: leave it to Eq. 26
    }
    let d = (p - params.yield_clearance_m) / closing;
    // Where the slave's heading meets the master's line, and the master's distance to it.
    let crossing = slave.position() + slave.forward() * (p / closing);
    let master_to_go = master.forward().dot(&(crossing - master.position()));
    let passed = master_to_go < -params.yield_clearance_m;
    let due_soon = master_to_go / master_speed_mps <= params.yield_horizon_s;
    if passed || !due_soon {
        return None;
    }
    Some((params.yield_gain_per_s * d).max(0.0))
}

/// What the master's line asks of a slave (our rule 1 of `right_of_way` for the fleet; the
/// paper has one slave). See [`master_line`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MasterLine {
    /// Nothing: the master is still, far off, past, or the slave does not cross its line.
    Free,
    /// The slave closes on the line of a master due at the crossing: this speed cap, m/s,
    /// stops it short of the line (the yield guard, [`yield_speed_cap`]).
    StopShort(f64),
    /// The slave is inside the clearance of the line of a master yet to pass: it clears the
    /// line on its path and does not slow down for the master (Eq. 26 would stop it on the
    /// line, and the master, which has the right of way, does not avoid).
    Clearing,
}

/// The master's line for the slave at `slave` cruising at `cruise_mps` (our rule; the paper
/// has one slave):
///
/// - **Outside the clearance** ([`AvoidanceParams::yield_clearance_m`] from the master's
///   predicted centre line) and closing on it: the yield guard's cap, for a master due at
///   the crossing within the horizon, or one that would come within the clearance of where
///   the slave leaves the band before the slave has crossed it at its cruise speed
///   (2 x clearance / closing sine / cruise; the exit lies clearance x cot of the crossing
///   angle towards the master when the slave's heading runs against the master's): a slave
///   may enter the band only when it can leave it before the master arrives. The master
///   has passed once it is the clearance past the crossing and, for a slave heading against
///   it, abeam of the slave (on a shallow crossing the crossing lies far behind the slave
///   along the master's line: fleet Monte Carlo seed 1628).
/// - **Up to [`YIELD_OVERSHOOT_M`] inside it**, still closing on it and slow (at most the
///   guard's cap 1 m out, `yield_gain_per_s` x 1 m = 0.25 m/s: the guard has been stopping
///   it): the cap is 0 (stopped at the clearance line, however far it overshot). A slave
///   reaching the line faster entered while the master was not yet due (it has the time to
///   cross) and clears it.
/// - **Deeper inside the clearance**, or moving away from the line, its heading crossing it
///   (closing sine of either sign at least [`YIELD_MIN_CLOSING_SINE`]) and the master moving
///   and yet to pass the slave by the clearance: [`MasterLine::Clearing`]. Stopping there is the one choice that lets the
///   master, which never avoids, drive into the slave; going on takes it off the line.
///
/// A slave running along the line (closing sine below the minimum) gets [`MasterLine::Free`]
/// (Eq. 26 as in the pair). Non-finite inputs give `Free`.
#[must_use]
pub fn master_line(
    slave: &Pose,
    slave_speed_mps: f64,
    master: &Pose,
    master_speed_mps: f64,
    cruise_mps: f64,
    params: &AvoidanceParams,
) -> MasterLine {
    let finite = [
        slave.x,
        slave.y,
        slave.heading,
        slave_speed_mps,
        master.x,
        master.y,
        master.heading,
        master_speed_mps,
        cruise_mps,
    ]
    .iter()
    .all(|v| v.is_finite());
    if !finite || params.yield_clearance_m <= 0.0 || master_speed_mps < YIELD_MIN_MASTER_SPEED_MPS {
        return MasterLine::Free;
    }
    let clearance = params.yield_clearance_m;
    let rel = slave.position() - master.position();
    let signed_p = master.right().dot(&rel);
    let p = signed_p.abs();
    let closing = -signed_p.signum() * master.right().dot(&slave.forward());
    let approaching = closing >= YIELD_MIN_CLOSING_SINE;
    // Stopped (or nearly) by the guard at the clearance line: at most the cap 1 m out.
    let held = slave_speed_mps <= params.yield_gain_per_s * YIELD_OVERSHOOT_M;
    if p < clearance && !(approaching && held && p >= clearance - YIELD_OVERSHOOT_M) {
        let master_to_slave = master.forward().dot(&rel);
        let crosses = closing.abs() >= YIELD_MIN_CLOSING_SINE;
        return if crosses && master_to_slave >= -clearance {
            MasterLine::Clearing
        } else {
            MasterLine::Free
        };
    }
    if !approaching {
        return MasterLine::Free;
    }
    let crossing = slave.position() + slave.forward() * (p / closing);
    let master_to_go = master.forward().dot(&(crossing - master.position()));
    // Passed: 6 m past the crossing and, for a slave heading against the master's heading,
    // abeam of the slave too (on a shallow crossing the crossing lies far behind the slave
    // along the master's line, and a master past it may still be coming at the slave).
    let against = master.forward().dot(&slave.forward()) < 0.0;
    let abeam = master.forward().dot(&rel) < 0.0;
    if master_to_go < -clearance && (!against || abeam) {
        return MasterLine::Free;
    }
    // Time to cross the band at cruise, and how far towards the master along its line the
    // slave leaves it (its heading's component against the master's, over the band).
    let cross_s = if cruise_mps > 0.0 {
        2.0 * clearance / (closing * cruise_mps)
    } else {
        f64::INFINITY
    };
    let towards = (-master.forward().dot(&slave.forward())).max(0.0) * clearance / closing;
    let within_horizon = master_to_go / master_speed_mps <= params.yield_horizon_s;
    let before_crossed = (master_to_go - towards - clearance) / master_speed_mps <= cross_s;
    if !(within_horizon || before_crossed) {
        return MasterLine::Free;
    }
    MasterLine::StopShort((params.yield_gain_per_s * (p - clearance) / closing).max(0.0))
}

/// Our cap on Eq. 27's feed-forward (the paper has none): the factor (0..1) scaling the blend
/// `e` of Eq. 28, from how far the heading has already turned from the path heading TOWARDS
/// the feed-forward's side (`heading_deviation_rad = wrap(heading - path heading)`, > 0 =
/// turned right): 1 up to `feedforward_fade_start_rad`, falling linearly to 0 at
/// `feedforward_max_deviation_rad`. Without it the 40 deg feed-forward, blended in at e ~ 1
/// for as long as the risk stays above ~0.1, turns the slave through a full loop; with it the
/// slave swerves out to the cap and the Eq. 25 feedback brings it back. A deviation to the
/// other side is not capped. Within the fade start Eqs. 27-28 act as written. A non-finite
/// deviation gives 0 (feedback only).
#[must_use]
pub fn feedforward_heading_factor(
    heading_deviation_rad: f64,
    side: TurnSide,
    params: &AvoidanceParams,
) -> f64 {
    if !heading_deviation_rad.is_finite() {
        return 0.0;
    }
    let towards_side = (heading_deviation_rad * side.sign()).max(0.0);
    let (a, b) = (
        params.feedforward_fade_start_rad,
        params.feedforward_max_deviation_rad,
    );
    ((b - towards_side) / (b - a)).clamp(0.0, 1.0)
}

/// Eq. 26 generalised to a cruise speed: `V = cruise * (1 - slope * risk)`, clamped to
/// `[0, cruise]`. With cruise 1 m/s and slope 1.6 it is the paper's `V = -1.6 risk + 1`,
/// which reaches 0 at risk 0.625. A non-finite risk or cruise speed gives 0 (stop).
#[must_use]
pub fn slow_down_speed(cruise_mps: f64, risk: f64, slope: f64) -> f64 {
    if !(cruise_mps.is_finite() && risk.is_finite() && slope.is_finite()) || cruise_mps <= 0.0 {
        return 0.0;
    }
    (cruise_mps * (1.0 - slope * risk)).clamp(0.0, cruise_mps)
}

/// Eq. 28: `e = 1 - exp(-risk / scale)`, in [0, 1]. A non-finite risk gives 1 (full avoidance).
#[must_use]
pub fn pathway_blend(risk: f64, risk_scale: f64) -> f64 {
    if !risk.is_finite() || !risk_scale.is_finite() || risk_scale <= 0.0 {
        return 1.0;
    }
    (1.0 - (-risk.max(0.0) / risk_scale).exp()).clamp(0.0, 1.0)
}

/// Which way the feed-forward turn of Eq. 27 goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TurnSide {
    /// Negative steering.
    Left,
    /// Positive steering.
    Right,
}

impl TurnSide {
    /// -1 for left, +1 for right.
    #[must_use]
    pub fn sign(self) -> f64 {
        match self {
            TurnSide::Left => -1.0,
            TurnSide::Right => 1.0,
        }
    }
}

/// A master moving across the slave's heading faster than this (m/s) is "crossing".
pub const CROSSING_SPEED_MPS: f64 = 0.05;

/// The side to turn to (our rule; the paper does not give one):
/// - master ahead of the slave and crossing its heading: turn against the master's lateral
///   motion, i.e. towards where it came from, so the slave passes BEHIND it;
/// - otherwise (master still, moving along the slave's line, or behind): turn away from the
///   master's side;
/// - master dead ahead and not crossing: turn right.
#[must_use]
pub fn choose_turn_side(slave: &Pose, master: &Pose, master_speed_mps: f64) -> TurnSide {
    let rel = master.position() - slave.position();
    let ahead = slave.forward().dot(&rel);
    let master_side = slave.right().dot(&rel); // > 0: master on the slave's right
    let v_lat = if master_speed_mps.is_finite() {
        master_speed_mps * slave.right().dot(&master.forward()) // > 0: moving to the slave's right
    } else {
        0.0
    };
    if ahead > 0.0 && v_lat.abs() > CROSSING_SPEED_MPS {
        if v_lat > 0.0 {
            TurnSide::Left
        } else {
            TurnSide::Right
        }
    } else if master_side > 0.0 {
        TurnSide::Left
    } else {
        TurnSide::Right
    }
}

/// Eq. 27: `delta* = (1 - e) delta + e * feedforward * side`, clamped to +-`max_steer_rad`.
#[must_use]
pub fn change_pathway_steer(
    feedback_steer_rad: f64,
    risk: f64,
    side: TurnSide,
    params: &AvoidanceParams,
    max_steer_rad: f64,
) -> f64 {
    let e = pathway_blend(risk, params.risk_scale);
    let feedback = if feedback_steer_rad.is_finite() {
        feedback_steer_rad
    } else {
        0.0
    };
    let delta = (1.0 - e) * feedback + e * params.feedforward_steer_rad * side.sign();
    let limit = max_steer_rad.abs();
    delta.clamp(-limit, limit)
}

/// Eq. 27 inside our heading envelope: as [`change_pathway_steer`] with the Eq. 28 blend
/// scaled by [`feedforward_heading_factor`], `delta* = (1 - e f) delta + e f feedforward side`.
/// `f = 1` (deviation within the fade start) is Eq. 27 as written; `f = 0` is the feedback.
#[must_use]
pub fn change_pathway_steer_capped(
    feedback_steer_rad: f64,
    risk: f64,
    side: TurnSide,
    heading_deviation_rad: f64,
    params: &AvoidanceParams,
    max_steer_rad: f64,
) -> f64 {
    let e = pathway_blend(risk, params.risk_scale)
        * feedforward_heading_factor(heading_deviation_rad, side, params);
    let feedback = if feedback_steer_rad.is_finite() {
        feedback_steer_rad
    } else {
        0.0
    };
    let delta = (1.0 - e) * feedback + e * params.feedforward_steer_rad * side.sign();
    let limit = max_steer_rad.abs();
    delta.clamp(-limit, limit)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

    #[test]
    fn operations_allow_the_papers_actions() {
        for op in [
            Operation::Tillage,
            Operation::Planting,
            Operation::Transport,
        ] {
            assert!(op.allows(AvoidanceMode::SlowDown));
        }
        assert!(Operation::Transport.allows(AvoidanceMode::ChangePathway));
        assert_eq!(
            Operation::Tillage.check(AvoidanceMode::ChangePathway),
            Err(ControlError::AvoidanceNotAllowed {
                operation: Operation::Tillage,
                mode: AvoidanceMode::ChangePathway
            })
        );
        assert!(
            Operation::Planting
                .check(AvoidanceMode::ChangePathway)
                .is_err()
        );
    }

    #[test]
    fn eq26_paper_numbers() {
        assert!((slow_down_speed(1.0, 0.0, 1.6) - 1.0).abs() < 1e-12);
        assert!(slow_down_speed(1.0, 0.625, 1.6).abs() < 1e-12);
        assert_eq!(slow_down_speed(1.0, 0.9, 1.6), 0.0); // clamped, never negative
        assert!((slow_down_speed(1.0, 0.59, 1.6) - 0.056).abs() < 1e-9); // ~0.05 m/s
        assert!((slow_down_speed(1.0, 0.3, 1.6) - 0.52).abs() < 1e-12);
        // Generalised to a cruise speed.
        assert!((slow_down_speed(2.0, 0.3, 1.6) - 1.04).abs() < 1e-12);
        assert_eq!(slow_down_speed(1.0, f64::NAN, 1.6), 0.0);
    }

    #[test]
    fn eq28_paper_numbers() {
        assert!((pathway_blend(0.01, 0.04) - 0.22).abs() < 0.005);
        assert!((pathway_blend(0.05, 0.04) - 0.71).abs() < 0.005);
        assert!((pathway_blend(0.1, 0.04) - 0.92).abs() < 0.005);
        assert!(pathway_blend(0.2, 0.04) > 0.99);
        assert_eq!(pathway_blend(0.0, 0.04), 0.0);
        assert_eq!(pathway_blend(f64::NAN, 0.04), 1.0);
    }

    #[test]
    fn eq27_blends_and_clamps() {
        let p = AvoidanceParams::default();
        let wide = 1.0;
        // No risk: the feedback steering passes through.
        assert!((change_pathway_steer(0.1, 0.0, TurnSide::Left, &p, wide) - 0.1).abs() < 1e-12);
        // High risk: almost all feed-forward, 40 deg to the chosen side.
        let d = change_pathway_steer(0.1, 0.5, TurnSide::Left, &p, wide);
        assert!((d + 40f64.to_radians()).abs() < 1e-3);
        // Clamped to the steering limit.
        let d = change_pathway_steer(0.0, 0.5, TurnSide::Right, &p, 35f64.to_radians());
        assert!((d - 35f64.to_radians()).abs() < 1e-12);
        // e = 0.71 at risk 0.05.
        let d = change_pathway_steer(0.0, 0.05, TurnSide::Right, &p, wide);
        assert!((d - 0.7135 * 40f64.to_radians()).abs() < 1e-3);
    }

    #[test]
    fn feedforward_fades_with_the_heading_deviation_towards_its_side() {
        let p = AvoidanceParams::default();
        let d = f64::to_radians;
        // Within 60 deg: Eq. 27 as written; faded out between 60 and 90 deg.
        let f = |deg: f64, side| feedforward_heading_factor(d(deg), side, &p);
        assert_eq!(f(50.0, TurnSide::Right), 1.0);
        assert!((f(75.0, TurnSide::Right) - 0.5).abs() < 1e-12);
        assert_eq!(f(95.0, TurnSide::Right), 0.0);
        // Turned left while the feed-forward turns left: capped; turned right: not.
        assert_eq!(f(-95.0, TurnSide::Left), 0.0);
        assert_eq!(f(95.0, TurnSide::Left), 1.0);
        assert_eq!(
            feedforward_heading_factor(f64::NAN, TurnSide::Left, &p),
            0.0
        );
        // Beyond the cap only the feedback steers.
        let s = change_pathway_steer_capped(0.1, 0.5, TurnSide::Left, d(-90.0), &p, 1.0);
        assert!((s - 0.1).abs() < 1e-12);
        let s = change_pathway_steer_capped(0.1, 0.5, TurnSide::Left, d(-10.0), &p, 1.0);
        assert!((s - change_pathway_steer(0.1, 0.5, TurnSide::Left, &p, 1.0)).abs() < 1e-12);
    }

    #[test]
    fn yield_guard_stops_short_of_an_oblique_oncoming_masters_path() {
        let p = AvoidanceParams::default();
        let slave = Pose::new(0.0, 20.0, 0.0); // heading north
        // Master heading -131 deg (south-west) through (0, 40): the seed-768 geometry.
        let h = (-131f64).to_radians();
        let master = Pose::new(-20.0 * h.sin(), 40.0 - 20.0 * h.cos(), h);
        let cap = yield_speed_cap(&slave, &master, 1.3, &p).unwrap();
        // Distance to the line along the heading: 20 m; closing sine sin(131 deg) = 0.755;
        // to the 6 m clearance: 20 - 6 / 0.755 = 12.05 m; cap 0.25 * 12.05.
        assert!((cap - 0.25 * (20.0 - 6.0 / 131f64.to_radians().sin())).abs() < 1e-9);
        // At the clearance line: stop.
        let at = Pose::new(0.0, 40.0 - 6.0 / 131f64.to_radians().sin() - 1e-6, 0.0);
        assert!(yield_speed_cap(&at, &master, 1.3, &p).unwrap() < 1e-5);
        // Inside the clearance, a still master, a master long past or far off: no cap.
        assert!(yield_speed_cap(&Pose::new(0.0, 39.0, 0.0), &master, 1.3, &p).is_none());
        assert!(yield_speed_cap(&slave, &master, 0.0, &p).is_none());
        let past = Pose::new(20.0 * h.sin(), 40.0 + 20.0 * h.cos(), h);
        assert!(yield_speed_cap(&slave, &past, 1.3, &p).is_none());
        assert!(yield_speed_cap(&slave, &master, 0.1, &p).is_none()); // 200 s away
        // Running along the master's line: nothing to stop short of.
        let along = Pose::new(20.0, 20.0, 0.0);
        assert!(yield_speed_cap(&slave, &along, 1.0, &p).is_none());
        let off = AvoidanceParams {
            yield_clearance_m: 0.0,
            ..p
        };
        assert!(yield_speed_cap(&slave, &master, 1.3, &off).is_none());
    }

    #[test]
    fn master_line_stops_short_outside_and_clears_inside() {
        let p = AvoidanceParams::default();
        // The master heading east along y = 0 at 1 m/s, 20 m short of the crossing (0, 0).
        let master = Pose::new(-20.0, 0.0, FRAC_PI_2);
        let line =
            |x: f64, y: f64, h: f64| master_line(&Pose::new(x, y, h), 0.1, &master, 1.0, 1.0, &p);
        // 20 m out, heading south onto it: the yield guard's cap, 0.25 * (20 - 6).
        let near = |ml: MasterLine, cap: f64| matches!(ml, MasterLine::StopShort(c) if (c - cap).abs() < 1e-9);
        assert!(near(line(0.0, 20.0, PI), 3.5), "{:?}", line(0.0, 20.0, PI));
        assert!(
            yield_speed_cap(&Pose::new(0.0, 20.0, PI), &master, 1.0, &p)
                .is_some_and(|c| (c - 3.5).abs() < 1e-9)
        );
        // Up to 1 m inside the 6 m clearance, still closing: stopped (cap 0), not clearing.
        assert_eq!(line(0.0, 5.9, PI), MasterLine::StopShort(0.0));
        assert_eq!(line(0.0, 5.05, PI), MasterLine::StopShort(0.0));
        // ... unless it arrives there fast: it entered before the master was due.
        let fast = master_line(&Pose::new(0.0, 5.9, PI), 0.26, &master, 1.0, 1.0, &p);
        assert_eq!(fast, MasterLine::Clearing);
        // Deeper inside, on the line, and past it moving away: clear it.
        assert_eq!(line(0.0, 4.9, PI), MasterLine::Clearing);
        assert_eq!(line(0.0, 0.0, PI), MasterLine::Clearing);
        assert_eq!(line(0.0, -3.0, PI), MasterLine::Clearing);
        assert_eq!(line(0.0, -5.9, PI), MasterLine::Clearing);
        // Out of the clearance moving away, or running along the line: nothing.
        assert_eq!(line(0.0, -6.1, PI), MasterLine::Free);
        assert_eq!(line(0.0, 3.0, FRAC_PI_2), MasterLine::Free);
        // The master 6 m past the slave, still or too slow: nothing.
        let past = Pose::new(6.5, 0.0, FRAC_PI_2);
        let s = Pose::new(0.0, 3.0, PI);
        assert_eq!(master_line(&s, 0.1, &past, 1.0, 1.0, &p), MasterLine::Free);
        assert_eq!(
            master_line(&s, 0.1, &Pose::new(5.5, 0.0, FRAC_PI_2), 1.0, 1.0, &p),
            MasterLine::Clearing
        );
        assert_eq!(
            master_line(&s, 0.1, &master, 0.04, 1.0, &p),
            MasterLine::Free
        );
        assert_eq!(
            master_line(&s, 0.1, &master, f64::NAN, 1.0, &p),
            MasterLine::Free
        );
        let off = AvoidanceParams {
            yield_clearance_m: 0.0,
            ..p
        };
        assert_eq!(
            master_line(&s, 0.1, &master, 1.0, 1.0, &off),
            MasterLine::Free
        );
    }

    #[test]
    fn master_line_waits_for_a_master_due_before_the_slave_could_cross_its_band() {
        let p = AvoidanceParams::default();
        // A shallow crossing: closing sine 0.25 (heading acos(-0.25) = 104.5 deg), 20 m from
        // the line y = 0, crossing it at (0, 0) after 80 m, heading with the master. To cross
        // the 12 m band at 1 m/s takes 12 / 0.25 = 48 s: a master due within 48 s after it
        // has come within 6 m of the crossing, longer than the 40 s horizon.
        let h = (-0.25f64).acos();
        let slave = Pose::new(-80.0 * h.sin(), 20.0, h);
        let at = |x: f64| Pose::new(x, 0.0, FRAC_PI_2);
        let cap = 0.25 * (20.0 - 6.0) / 0.25;
        let ml = master_line(&slave, 1.0, &at(-50.0), 1.0, 1.0, &p);
        assert!(
            matches!(ml, MasterLine::StopShort(c) if (c - cap).abs() < 1e-9),
            "{ml:?}"
        );
        // The pair's guard alone lets it go (the master is 50 s away).
        assert_eq!(yield_speed_cap(&slave, &at(-50.0), 1.0, &p), None);
        // 60 s away: the slave can cross first.
        assert_eq!(
            master_line(&slave, 1.0, &at(-60.0), 1.0, 1.0, &p),
            MasterLine::Free
        );
        // Running against the master (heading -104.5 deg, crossing (0, 0) too): it leaves the
        // band 6 x 0.968 / 0.25 = 23.2 m towards the master, which must stay 6 m short of
        // that point for the 48 s: due from 48 + 23.2 + 6 = 77.2 m away.
        let against = Pose::new(80.0 * h.sin(), 20.0, -h);
        assert!(matches!(
            master_line(&against, 1.0, &at(-77.0), 1.0, 1.0, &p),
            MasterLine::StopShort(_)
        ));
        assert_eq!(
            master_line(&against, 1.0, &at(-77.5), 1.0, 1.0, &p),
            MasterLine::Free
        );
        // A master past the crossing but not yet abeam of the slave still comes at it (seed
        // 1628): held until the master is abeam; one running with the slave is past at 6 m.
        let abeam_x = 80.0 * h.sin();
        for x in [10.0, abeam_x - 0.5] {
            let ml = master_line(&against, 0.0, &at(x), 1.0, 1.0, &p);
            assert!(
                matches!(ml, MasterLine::StopShort(c) if (c - 14.0).abs() < 1e-9),
                "master at x {x}: {ml:?}"
            );
        }
        let ml = master_line(&against, 0.0, &at(abeam_x + 0.5), 1.0, 1.0, &p);
        assert_eq!(ml, MasterLine::Free);
        assert_eq!(
            master_line(&slave, 0.0, &at(6.5), 1.0, 1.0, &p),
            MasterLine::Free
        );
        // A right-angle crossing needs 12 s (+ 6 m): the 40 s horizon rules.
        let square = Pose::new(0.0, 20.0, PI);
        assert!(matches!(
            master_line(&square, 1.0, &at(-39.0), 1.0, 1.0, &p),
            MasterLine::StopShort(_)
        ));
        assert_eq!(
            master_line(&square, 1.0, &at(-41.0), 1.0, 1.0, &p),
            MasterLine::Free
        );
    }

    /// The master's line at its exact boundaries. The master heads north along x = 0 from the
    /// origin (forward (0, 1) and right (1, 0) exactly, so distances below are exact floats).
    #[test]
    fn master_line_boundaries_hold_exactly() {
        let p = AvoidanceParams::default();
        let master = Pose::new(0.0, 0.0, 0.0);
        let west = -FRAC_PI_2;
        // A master moving at exactly 0.05 m/s still counts (the guard acts from 0.05 m/s): a
        // slave 20 m out heading west onto the line, the crossing 1 m ahead of the master.
        let slave = Pose::new(20.0, 1.0, west);
        let cap = 0.25 * (20.0 - 6.0);
        let stop_short =
            |ml: MasterLine, c: f64| matches!(ml, MasterLine::StopShort(x) if (x - c).abs() < 1e-9);
        let ml = master_line(&slave, 1.0, &master, YIELD_MIN_MASTER_SPEED_MPS, 1.0, &p);
        assert!(stop_short(ml, cap), "{ml:?}");
        let ml = master_line(&slave, 1.0, &master, 0.049, 1.0, &p);
        assert_eq!(ml, MasterLine::Free);
        // Exactly on the clearance line (p = 6 m), arriving at 1 m/s (not held by the guard):
        // still outside, so stopped there (cap 0), not clearing.
        let on_line = Pose::new(6.0, 10.0, west);
        assert_eq!(
            master_line(&on_line, 1.0, &master, 1.0, 1.0, &p),
            MasterLine::StopShort(0.0)
        );
        // The crossing exactly the clearance (6 m) behind the master: not yet passed.
        // (Crossing y = -6 + 7 * cos(-pi/2) = -6 exactly: 4.3e-16 is below half an ulp of 6.)
        let behind = Pose::new(7.0, -6.0, west);
        let ml = master_line(&behind, 1.0, &master, 1.0, 1.0, &p);
        assert!(stop_short(ml, 0.25), "{ml:?}");
        // A slave running against the master, exactly abeam of it (rel = (10, 0)), the
        // crossing 10 m behind the master: the master is past only once the slave is strictly
        // behind it, so the slave is still held.
        let against = Pose::new(10.0, 0.0, -3.0 * std::f64::consts::FRAC_PI_4);
        let ml = master_line(&against, 1.0, &master, 1.0, 1.0, &p);
        assert!(matches!(ml, MasterLine::StopShort(_)), "{ml:?}");
        // Half a metre behind the master (the master past abeam of it): free.
        let past = Pose::new(10.0, -0.5, -3.0 * std::f64::consts::FRAC_PI_4);
        assert_eq!(
            master_line(&past, 1.0, &master, 1.0, 1.0, &p),
            MasterLine::Free
        );
    }

    /// The band's crossing time scales with the slave's cruise speed, the master's time to
    /// the crossing with the master's speed (figures of the tests above at 1 m/s, here at 2).
    #[test]
    fn master_line_times_scale_with_cruise_and_master_speed() {
        let p = AvoidanceParams::default();
        let h = (-0.25f64).acos();
        let shallow = Pose::new(-80.0 * h.sin(), 20.0, h);
        let at = |x: f64| Pose::new(x, 0.0, FRAC_PI_2);
        // Master 45 m out at 1 m/s (beyond the 40 s horizon), 39 s from coming within 6 m:
        // at 1 m/s the slave needs 12 / 0.25 = 48 s to cross the band (held), at 2 m/s 24 s
        // (it may go).
        assert!(matches!(
            master_line(&shallow, 1.0, &at(-45.0), 1.0, 1.0, &p),
            MasterLine::StopShort(_)
        ));
        assert_eq!(
            master_line(&shallow, 1.0, &at(-45.0), 1.0, 2.0, &p),
            MasterLine::Free
        );
        // A master at 2 m/s 100 m out: 50 s away (beyond the horizon) but within 6 m of the
        // crossing after 47 s, before the slave's 48 s; 110 m out after 52 s.
        assert!(matches!(
            master_line(&shallow, 1.0, &at(-100.0), 2.0, 1.0, &p),
            MasterLine::StopShort(_)
        ));
        assert_eq!(
            master_line(&shallow, 1.0, &at(-110.0), 2.0, 1.0, &p),
            MasterLine::Free
        );
        // A right-angle crossing, master at 2 m/s: due in 70 / 2 = 35 s (within the 40 s
        // horizon), 90 m out in 45 s (not; and 84 m / 2 = 42 s > the 12 s to cross).
        let square = Pose::new(0.0, 20.0, PI);
        assert!(matches!(
            master_line(&square, 1.0, &at(-70.0), 2.0, 1.0, &p),
            MasterLine::StopShort(_)
        ));
        assert_eq!(
            master_line(&square, 1.0, &at(-90.0), 2.0, 1.0, &p),
            MasterLine::Free
        );
    }

    /// The yield guard's crossing point on a shallow crossing (closing sine 0.25): 80 m
    /// along the slave's heading, not 5 m; a master 30 m short of it is due.
    #[test]
    fn yield_guard_finds_the_crossing_of_a_shallow_heading() {
        let p = AvoidanceParams::default();
        let h = (-0.25f64).acos();
        let slave = Pose::new(-80.0 * h.sin(), 20.0, h);
        let master = Pose::new(-30.0, 0.0, FRAC_PI_2);
        let cap = yield_speed_cap(&slave, &master, 1.0, &p);
        assert!(
            cap.is_some_and(|c| (c - 0.25 * (20.0 - 6.0) / 0.25).abs() < 1e-9),
            "{cap:?}"
        );
    }

    #[test]
    fn params_validate_rejects_each_bad_coefficient() {
        let p = AvoidanceParams::default();
        assert_eq!(p.validate(), Ok(()));
        let bad = |q: AvoidanceParams| q.validate().is_err();
        assert!(bad(AvoidanceParams {
            slow_down_slope: -1.6,
            ..p
        }));
        assert!(bad(AvoidanceParams {
            risk_scale: 0.0,
            ..p
        }));
        assert!(bad(AvoidanceParams {
            yield_horizon_s: f64::NAN,
            ..p
        }));
        // The fade must start before the cap: 60 deg < 90 deg by default; equal or reversed
        // would divide by zero or invert the fade of feedforward_heading_factor.
        let d = f64::to_radians;
        for (start, max) in [(90.0, 90.0), (90.0, 60.0)] {
            assert_eq!(
                AvoidanceParams {
                    feedforward_fade_start_rad: d(start),
                    feedforward_max_deviation_rad: d(max),
                    ..p
                }
                .validate(),
                Err(ControlError::NotPositive {
                    what: "feedforward_max_deviation_rad - feedforward_fade_start_rad",
                    value: d(max) - d(start)
                }),
                "fade {start}..{max} deg"
            );
        }
    }

    #[test]
    fn yield_guard_acts_from_a_master_speed_of_0_05_m_per_s() {
        let p = AvoidanceParams::default();
        // Slave at the origin heading north; master 1 m short of the crossing (0, 20),
        // heading east. 20 m to its line, closing sine 1: cap 0.25 * (20 - 6) = 3.5 m/s.
        let slave = Pose::new(0.0, 0.0, 0.0);
        let master = Pose::new(-1.0, 20.0, FRAC_PI_2);
        let cap = |v| yield_speed_cap(&slave, &master, v, &p);
        assert!(cap(YIELD_MIN_MASTER_SPEED_MPS).is_some_and(|c| (c - 3.5).abs() < 1e-9));
        assert!(cap(1.0).is_some_and(|c| (c - 3.5).abs() < 1e-9));
        // Below 0.05 m/s the master counts as still (Eq. 26 alone), though it would reach
        // the crossing within the 40 s horizon (1 m at 0.04 m/s: 25 s).
        assert_eq!(cap(0.04), None);
        assert_eq!(cap(0.0), None);
    }

    #[test]
    fn yield_guard_needs_a_closing_sine_of_0_2_and_holds_until_the_master_is_6_m_past() {
        let p = AvoidanceParams::default();
        let slave = Pose::new(0.0, 0.0, 0.0); // heading north
        // Master 20 m to the west heading asin(0.2) east of north: the slave closes on its
        // line at a sine of exactly 0.2 (YIELD_MIN_CLOSING_SINE), p = 20 cos h from it, so
        // d = (p - 6) / 0.2 and the cap is 0.25 d; due at 5 m/s in 20 s.
        for (sine, acts) in [(0.2, true), (0.19, false)] {
            let h = f64::asin(sine);
            let master = Pose::new(-20.0, 0.0, h);
            let cap = yield_speed_cap(&slave, &master, 5.0, &p);
            if acts {
                let expected = 0.25 * (20.0 * h.cos() - 6.0) / 0.2;
                assert!(cap.is_some_and(|c| (c - expected).abs() < 1e-6), "{cap:?}");
            } else {
                assert_eq!(cap, None, "closing sine {sine}");
            }
        }
        // Heading away from the master's line (closing -1): nothing to stop short of.
        let away = Pose::new(0.0, 0.0, PI);
        let east = Pose::new(-1.0, 20.0, FRAC_PI_2);
        assert_eq!(yield_speed_cap(&away, &east, 1.0, &p), None);
        // The master heading east through (0, 20), the slave's crossing: the cap 3.5 m/s
        // (0.25 * (20 - 6)) holds while the master is short of the crossing or less than
        // the 6 m clearance past it, and goes once it is 6 m past or more.
        for (x, holds) in [
            (-3.0, true),
            (3.0, true),
            (6.0, true),
            (6.5, false),
            (20.0, false),
        ] {
            let master = Pose::new(x, 20.0, FRAC_PI_2);
            let cap = yield_speed_cap(&slave, &master, 1.0, &p);
            assert_eq!(
                cap.is_some_and(|c| (c - 3.5).abs() < 1e-9),
                holds,
                "x {x}: {cap:?}"
            );
            if !holds {
                assert_eq!(cap, None);
            }
        }
        // Non-finite poses or speed: no cap.
        for bad in [f64::NAN, f64::INFINITY] {
            assert_eq!(yield_speed_cap(&slave, &east, bad, &p), None);
            let s = Pose::new(bad, 0.0, 0.0);
            assert_eq!(yield_speed_cap(&s, &east, 1.0, &p), None);
            let m = Pose::new(-1.0, 20.0, bad);
            assert_eq!(yield_speed_cap(&slave, &m, 1.0, &p), None);
        }
    }

    #[test]
    fn eq28_blend_is_full_for_a_risk_scale_that_is_not_a_positive_number() {
        for scale in [0.0, -0.04, f64::INFINITY, f64::NAN] {
            assert_eq!(pathway_blend(0.05, scale), 1.0, "scale {scale}");
            assert_eq!(pathway_blend(0.0, scale), 1.0, "scale {scale}");
        }
        // A negative risk counts as no risk.
        assert_eq!(pathway_blend(-0.5, 0.04), 0.0);
        // Eq. 26 with a zero or negative cruise speed, or a non-finite slope: stop.
        for (cruise, slope) in [(0.0, 1.6), (-1.0, 1.6), (1.0, f64::NAN), (f64::NAN, 1.6)] {
            assert_eq!(slow_down_speed(cruise, 0.1, slope), 0.0, "{cruise} {slope}");
        }
    }

    #[test]
    fn turn_side_rules_hold_anywhere_on_the_field() {
        // The same geometries as above, moved 100 m east and 50 m north: only the relative
        // position counts.
        let (dx, dy) = (100.0, 50.0);
        let at = |x: f64, y: f64, h: f64| Pose::new(x + dx, y + dy, h);
        let slave = at(0.0, 0.0, 0.0);
        assert_eq!(
            choose_turn_side(&slave, &at(-10.0, 30.0, FRAC_PI_2), 1.0),
            TurnSide::Left
        );
        assert_eq!(
            choose_turn_side(&slave, &at(10.0, 30.0, -FRAC_PI_2), 1.0),
            TurnSide::Right
        );
        assert_eq!(
            choose_turn_side(&slave, &at(2.0, 30.0, 0.0), 0.0),
            TurnSide::Left
        );
        assert_eq!(
            choose_turn_side(&slave, &at(-2.0, 30.0, 0.0), 0.0),
            TurnSide::Right
        );
    }

    #[test]
    fn turn_side_crossing_rule_only_for_a_master_ahead_and_faster_than_0_05_m_per_s() {
        let slave = Pose::new(0.0, 0.0, 0.0); // heading north
        // Ahead on the left, moving east at exactly 0.05 m/s (CROSSING_SPEED_MPS): not
        // crossing, so turn away from its side (right); at 0.06 m/s it crosses: pass behind
        // it (left).
        let east = Pose::new(-10.0, 30.0, FRAC_PI_2);
        assert_eq!(
            choose_turn_side(&slave, &east, CROSSING_SPEED_MPS),
            TurnSide::Right
        );
        assert_eq!(choose_turn_side(&slave, &east, 0.06), TurnSide::Left);
        // Moving north-east at 0.06 m/s: its lateral speed 0.06 sin 45 deg = 0.042 m/s is
        // below 0.05: not crossing.
        let north_east = Pose::new(-10.0, 30.0, FRAC_PI_4);
        assert_eq!(choose_turn_side(&slave, &north_east, 0.06), TurnSide::Right);
        // Abeam (not ahead) on the right, moving west towards the slave's line: the crossing
        // rule does not apply, turn away from its side (left).
        assert_eq!(
            choose_turn_side(&slave, &Pose::new(10.0, 0.0, -FRAC_PI_2), 1.0),
            TurnSide::Left
        );
        // Behind on the left, moving east: turn away from its side (right).
        assert_eq!(
            choose_turn_side(&slave, &Pose::new(-10.0, -30.0, FRAC_PI_2), 1.0),
            TurnSide::Right
        );
    }

    #[test]
    fn turn_side_passes_behind_a_crossing_master() {
        let slave = Pose::new(0.0, 0.0, 0.0); // heading north
        // Master 30 m ahead, left of the line, moving east (to the slave's right): turn left.
        let master = Pose::new(-10.0, 30.0, FRAC_PI_2);
        assert_eq!(choose_turn_side(&slave, &master, 1.0), TurnSide::Left);
        // Moving west: turn right.
        let master = Pose::new(10.0, 30.0, -FRAC_PI_2);
        assert_eq!(choose_turn_side(&slave, &master, 1.0), TurnSide::Right);
    }

    #[test]
    fn turn_side_turns_away_from_a_still_or_head_on_master() {
        let slave = Pose::new(0.0, 0.0, 0.0);
        assert_eq!(
            choose_turn_side(&slave, &Pose::new(2.0, 30.0, 0.0), 0.0),
            TurnSide::Left
        );
        assert_eq!(
            choose_turn_side(&slave, &Pose::new(-2.0, 30.0, 0.0), 0.0),
            TurnSide::Right
        );
        // Head-on, dead ahead: keep right.
        assert_eq!(
            choose_turn_side(&slave, &Pose::new(0.0, 30.0, PI), 1.0),
            TurnSide::Right
        );
    }
}
