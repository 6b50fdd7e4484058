//! The master between its 2 Hz status updates (paper section 2.2): dead reckoning from the last
//! status at constant speed and yaw rate, the yaw rate estimated from the last two statuses.
//!
//! Time base: `stamp_t` is the master's time of the state, on the time base shared with the
//! slave (both robots carry GNSS time). `t_received` is the slave's time of arrival. The age of
//! the estimate is `max(t_now - stamp_t, (t_now - t_received) + latency_s)`, never negative: the
//! state cannot be younger than the link latency allows (paper: 0.1 s), which also bounds a
//! master clock running ahead of the slave's.

use serde::{Deserialize, Serialize};

use super::error::{ControlError, ensure_finite, ensure_non_negative, ensure_positive};
use super::pose::{Pose, wrap_angle};

/// One status from the master.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MasterStatus {
    /// Time of the state, s (shared time base).
    pub stamp_t: f64,
    /// The master's pose at `stamp_t`.
    pub pose: Pose,
    /// The master's forward speed at `stamp_t`, m/s.
    pub speed: f64,
}

/// The predicted master state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MasterEstimate {
    /// Predicted pose.
    pub pose: Pose,
    /// Speed (held from the last status), m/s.
    pub speed: f64,
    /// Estimated yaw rate used for the prediction, rad/s.
    pub yaw_rate: f64,
    /// Age of the status the estimate is based on, s.
    pub age_s: f64,
}

/// Limits of the prediction. Defaults: extrapolate at most 2 s, estimate the yaw rate only
/// from statuses at most 2 s apart, yaw rate at most 1 rad/s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MasterPredictorConfig {
    /// Longest dead-reckoning horizon, s; older estimates are held there (age still reported).
    pub max_extrapolation_s: f64,
    /// Two statuses further apart than this give yaw rate 0, s.
    pub max_yaw_rate_gap_s: f64,
    /// Yaw-rate magnitude clamp, rad/s.
    pub max_yaw_rate_radps: f64,
}

impl Default for MasterPredictorConfig {
    fn default() -> Self {
        Self {
            max_extrapolation_s: 2.0,
            max_yaw_rate_gap_s: 2.0,
            max_yaw_rate_radps: 1.0,
        }
    }
}

impl MasterPredictorConfig {
    /// Errors unless the horizon is >= 0 and the gap and yaw-rate limit are > 0.
    pub fn validate(&self) -> Result<(), ControlError> {
        ensure_non_negative("max_extrapolation_s", self.max_extrapolation_s)?;
        ensure_positive("max_yaw_rate_gap_s", self.max_yaw_rate_gap_s)?;
        ensure_non_negative("max_yaw_rate_radps", self.max_yaw_rate_radps)?;
        Ok(())
    }
}

/// Dead-reckons the master from its last status.
#[derive(Debug, Clone, Default)]
pub struct MasterPredictor {
    config: MasterPredictorConfig,
    last: Option<(MasterStatus, f64)>,
    yaw_rate: f64,
}

/// Pose after `tau` seconds at constant speed `v` and yaw rate `w` (exact arc).
#[must_use]
pub fn dead_reckon(pose: &Pose, v: f64, w: f64, tau: f64) -> Pose {
    let h1 = pose.heading + w * tau;
    let (dx, dy) = if (w * tau).abs() < 1e-6 {
        let hm = pose.heading + 0.5 * w * tau;
        (v * tau * hm.sin(), v * tau * hm.cos())
    } else {
        // x' = V sin(phi), y' = V cos(phi), phi = phi0 + w t (Eqs. 22-24 without slip).
        (
            v / w * (pose.heading.cos() - h1.cos()),
            v / w * (h1.sin() - pose.heading.sin()),
        )
    };
    Pose::new(pose.x + dx, pose.y + dy, wrap_angle(h1))
}

impl MasterPredictor {
    /// A predictor with validated limits.
    pub fn new(config: MasterPredictorConfig) -> Result<Self, ControlError> {
        config.validate()?;
        Ok(Self {
            config,
            last: None,
            yaw_rate: 0.0,
        })
    }

    /// The last accepted status.
    #[must_use]
    pub fn last_status(&self) -> Option<MasterStatus> {
        self.last.map(|(s, _)| s)
    }

    /// Forgets all statuses.
    pub fn reset(&mut self) {
        self.last = None;
        self.yaw_rate = 0.0;
    }

    /// Accepts a status received at `t_received`. Rejects non-finite fields and a stamp not
    /// newer than the last accepted one (out of order or duplicate); a rejected status leaves
    /// the predictor unchanged.
    pub fn update(&mut self, status: MasterStatus, t_received: f64) -> Result<(), ControlError> {
        ensure_finite("master status stamp_t", status.stamp_t)?;
        status.pose.validate("master status pose")?;
        ensure_finite("master status speed", status.speed)?;
        ensure_finite("t_received", t_received)?;
        if let Some((prev, _)) = self.last {
            if status.stamp_t <= prev.stamp_t {
                return Err(ControlError::OutOfOrderStatus {
                    stamp_t: status.stamp_t,
                    last_stamp_t: prev.stamp_t,
                });
            }
            let gap = status.stamp_t - prev.stamp_t;
            self.yaw_rate = if gap <= self.config.max_yaw_rate_gap_s {
                let lim = self.config.max_yaw_rate_radps;
                (wrap_angle(status.pose.heading - prev.pose.heading) / gap).clamp(-lim, lim)
            } else {
                0.0
            };
        }
        self.last = Some((status, t_received));
        Ok(())
    }

    /// The master at `t_now`, dead-reckoned from the last status, or `None` before the first
    /// status or when `t_now` / `latency_s` are not finite. See the module doc for the age.
    #[must_use]
    pub fn predict(&self, t_now: f64, latency_s: f64) -> Option<MasterEstimate> {
        let (status, t_received) = self.last?;
        if !t_now.is_finite() || !latency_s.is_finite() {
            return None;
        }
        let age_s = (t_now - status.stamp_t)
            .max(t_now - t_received + latency_s.max(0.0))
            .max(0.0);
        let tau = age_s.min(self.config.max_extrapolation_s);
        let pose = dead_reckon(&status.pose, status.speed, self.yaw_rate, tau);
        Some(MasterEstimate {
            pose,
            speed: status.speed,
            yaw_rate: self.yaw_rate,
            age_s,
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn status(t: f64, x: f64, y: f64, h: f64, v: f64) -> MasterStatus {
        MasterStatus {
            stamp_t: t,
            pose: Pose::new(x, y, h),
            speed: v,
        }
    }

    #[test]
    fn none_before_the_first_status() {
        let p = MasterPredictor::default();
        assert!(p.predict(1.0, 0.1).is_none());
    }

    #[test]
    fn straight_dead_reckoning_and_age() {
        let mut p = MasterPredictor::new(MasterPredictorConfig::default()).unwrap();
        p.update(status(10.0, 0.0, 0.0, 0.0, 1.0), 10.1).unwrap(); // 0.1 s link latency
        let e = p.predict(10.5, 0.1).unwrap();
        assert!((e.age_s - 0.5).abs() < 1e-12);
        assert!((e.pose.y - 0.5).abs() < 1e-12 && e.pose.x.abs() < 1e-12);
        // Facing east.
        let mut p = MasterPredictor::default();
        p.update(status(0.0, 0.0, 0.0, FRAC_PI_2, 2.0), 0.1)
            .unwrap();
        let e = p.predict(0.6, 0.1).unwrap();
        assert!((e.pose.x - 1.2).abs() < 1e-9 && e.pose.y.abs() < 1e-9);
    }

    #[test]
    fn latency_bounds_the_age_when_the_stamp_is_ahead() {
        let mut p = MasterPredictor::default();
        // Master clock 1 s ahead: the stamp says the state is from the future.
        p.update(status(11.0, 0.0, 0.0, 0.0, 1.0), 10.1).unwrap();
        let e = p.predict(10.3, 0.1).unwrap();
        assert!((e.age_s - 0.3).abs() < 1e-12);
    }

    #[test]
    fn yaw_rate_from_the_last_two_statuses() {
        let mut p = MasterPredictor::default();
        p.update(status(0.0, 0.0, 0.0, 0.0, 1.0), 0.1).unwrap();
        p.update(status(0.5, 0.0, 0.5, 0.05, 1.0), 0.6).unwrap();
        let e = p.predict(1.0, 0.1).unwrap();
        assert!((e.yaw_rate - 0.1).abs() < 1e-12);
        assert!((e.pose.heading - 0.1).abs() < 1e-12);
        // On the arc: the chord from the last status has the mean heading.
        let d = e.pose.position() - Pose::new(0.0, 0.5, 0.0).position();
        assert!((d.x.atan2(d.y) - 0.075).abs() < 1e-6);
        assert!((d.norm() - 0.5).abs() < 1e-3);
    }

    #[test]
    fn yaw_rate_across_the_seam_and_after_a_gap() {
        let mut p = MasterPredictor::default();
        p.update(status(0.0, 0.0, 0.0, 3.1, 1.0), 0.0).unwrap();
        p.update(status(0.5, 0.0, 0.0, -3.1, 1.0), 0.5).unwrap();
        let w = p.predict(0.5, 0.0).unwrap().yaw_rate;
        assert!((w - 2.0 * (std::f64::consts::PI - 3.1) / 0.5).abs() < 1e-9);
        p.update(status(10.0, 0.0, 0.0, 1.0, 1.0), 10.0).unwrap();
        assert_eq!(p.predict(10.0, 0.0).unwrap().yaw_rate, 0.0);
    }

    #[test]
    fn extrapolation_is_capped_but_age_is_reported() {
        let mut p = MasterPredictor::default();
        p.update(status(0.0, 0.0, 0.0, 0.0, 1.0), 0.1).unwrap();
        let e = p.predict(10.0, 0.1).unwrap();
        assert!((e.age_s - 10.0).abs() < 1e-12);
        assert!((e.pose.y - 2.0).abs() < 1e-12);
    }

    #[test]
    fn rejects_out_of_order_and_non_finite() {
        let mut p = MasterPredictor::default();
        p.update(status(1.0, 0.0, 0.0, 0.0, 1.0), 1.1).unwrap();
        assert_eq!(
            p.update(status(0.5, 9.0, 9.0, 0.0, 1.0), 1.2),
            Err(ControlError::OutOfOrderStatus {
                stamp_t: 0.5,
                last_stamp_t: 1.0
            })
        );
        assert!(p.update(status(1.0, 9.0, 9.0, 0.0, 1.0), 1.2).is_err()); // duplicate
        assert!(matches!(
            p.update(status(2.0, f64::NAN, 0.0, 0.0, 1.0), 2.1),
            Err(ControlError::NonFinite { .. })
        ));
        assert!(
            p.update(status(2.0, 0.0, 0.0, 0.0, f64::INFINITY), 2.1)
                .is_err()
        );
        // The predictor still holds the first status.
        assert_eq!(p.last_status().unwrap().pose.x, 0.0);
        assert!(p.predict(f64::NAN, 0.1).is_none());
    }
}
