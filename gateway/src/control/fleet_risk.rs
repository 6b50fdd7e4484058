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

use super::error::{ControlError, ensure_finite, ensure_non_negative};
use super::master_predictor::MasterEstimate;
use super::pose::Pose;
use super::risk_index::{RiskParams, risk_index};

/// One vehicle around the slave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vehicle {
    /// Its predicted state.
    pub estimate: MasterEstimate,
    /// No state from it within its timeout.
    pub stale: bool,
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
}

impl Threat {
    /// The risk the threat stands for: 1 for a stale vehicle in range (contact).
    #[must_use]
    pub fn risk(&self) -> f64 {
        match *self {
            Threat::Clear => 0.0,
            Threat::Vehicle { risk, .. } => risk,
            Threat::StaleInRange { .. } => 1.0,
        }
    }
}

/// The most dangerous of `vehicles` for a slave at `slave`: the nearest stale vehicle within
/// `stale_range_m` if any, else the fresh one of highest risk index. Work is linear in the
/// number of vehicles (N - 1 per slave, N^2 over a fleet).
pub fn most_dangerous(
    params: &RiskParams,
    slave: &Pose,
    vehicles: &[Vehicle],
    stale_range_m: f64,
) -> Result<Threat, ControlError> {
    slave.validate("slave pose")?;
    ensure_non_negative("stale_range_m", stale_range_m)?;
    let mut stale: Option<(usize, f64)> = None;
    let mut worst: Option<(usize, f64)> = None;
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
        let r = risk_index(params, p, slave.x, slave.y)?;
        if r > 0.0 && worst.is_none_or(|(_, best)| r > best) {
            worst = Some((i, r));
        }
    }
    Ok(match (stale, worst) {
        (Some((index, distance_m)), _) => Threat::StaleInRange { index, distance_m },
        (None, Some((index, risk))) => Threat::Vehicle { index, risk },
        (None, None) => Threat::Clear,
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
        }
    }

    #[test]
    fn the_highest_risk_index_wins() {
        let p = RiskParams::default();
        let me = Pose::new(0.0, 0.0, 0.0);
        // 12.5 m to the side: 0.458 (the paper's sigma 10 m / 20 m); 5 m behind: 0.969.
        let v = [
            at(-12.5, 0.0, false),
            at(0.0, -5.0, false),
            at(30.0, 0.0, false),
        ];
        let t = most_dangerous(&p, &me, &v, 30.0).unwrap();
        let Threat::Vehicle { index, risk } = t else {
            panic!("{t:?}")
        };
        assert_eq!(index, 1);
        assert!((risk - (-0.5f64 * 0.0625).exp()).abs() < 1e-12);
        assert_eq!(t.risk(), risk);
        assert_eq!(most_dangerous(&p, &me, &[], 30.0).unwrap(), Threat::Clear);
    }

    #[test]
    fn a_stale_vehicle_in_range_is_maximally_risky_out_of_range_ignored() {
        let p = RiskParams::default();
        let me = Pose::new(0.0, 0.0, 0.0);
        // A fresh vehicle at contact distance still loses to a stale one 25 m away.
        let v = [
            at(0.0, 3.0, false),
            at(25.0, 0.0, true),
            at(20.0, 0.0, true),
        ];
        let t = most_dangerous(&p, &me, &v, 30.0).unwrap();
        assert_eq!(
            t,
            Threat::StaleInRange {
                index: 2,
                distance_m: 20.0
            }
        );
        assert_eq!(t.risk(), 1.0);
        // Out of range: only the fresh one counts.
        let t = most_dangerous(&p, &me, &v, 10.0).unwrap();
        assert!(matches!(t, Threat::Vehicle { index: 0, .. }), "{t:?}");
        // Range 0 turns the rule off (but for a vehicle exactly on top of us).
        let t = most_dangerous(&p, &me, &v[1..], 0.0).unwrap();
        assert_eq!(t, Threat::Clear);
    }

    #[test]
    fn bad_input_is_an_error_not_a_choice() {
        let p = RiskParams::default();
        let me = Pose::new(0.0, 0.0, 0.0);
        assert!(most_dangerous(&p, &me, &[at(f64::NAN, 0.0, false)], 30.0).is_err());
        assert!(most_dangerous(&p, &me, &[at(f64::NAN, 0.0, true)], 30.0).is_err());
        assert!(most_dangerous(&p, &me, &[], f64::NAN).is_err());
        assert!(most_dangerous(&p, &Pose::new(f64::INFINITY, 0.0, 0.0), &[], 1.0).is_err());
    }
}
