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

/// Coefficients of Eqs. 26-28. Defaults are the paper's: slope 1.6, 40 deg, 0.04.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AvoidanceParams {
    /// Eq. 26 slope: speed falls by `slope * risk` of the cruise speed. Default 1.6.
    pub slow_down_slope: f64,
    /// Eq. 27 feed-forward steering magnitude, rad. Default 40 deg.
    pub feedforward_steer_rad: f64,
    /// Eq. 28 risk scale. Default 0.04.
    pub risk_scale: f64,
}

impl Default for AvoidanceParams {
    fn default() -> Self {
        Self {
            slow_down_slope: 1.6,
            feedforward_steer_rad: 40f64.to_radians(),
            risk_scale: 0.04,
        }
    }
}

impl AvoidanceParams {
    /// Errors unless slope >= 0, feed-forward >= 0 and risk scale > 0 (all finite).
    pub fn validate(&self) -> Result<(), ControlError> {
        ensure_non_negative("slow_down_slope", self.slow_down_slope)?;
        ensure_non_negative("feedforward_steer_rad", self.feedforward_steer_rad)?;
        ensure_positive("risk_scale", self.risk_scale)?;
        Ok(())
    }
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

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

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
