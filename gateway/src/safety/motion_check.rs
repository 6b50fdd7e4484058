//! Motion cross-check (issue #25 item 4): the curvature the steering reports (AGMI SPN 5238)
//! against the curvature of the vehicle's own motion, yaw rate over ground speed, from GNSS
//! (Vessel Heading, PGN 127250, differentiated over `window_s`; speed: ground-based speed,
//! else SOG, else wheel-based). A reported turn the vehicle does not make — stuck wheels, a
//! wrong report — trips once it lasts `sustain_s`, above `min_speed_mps`.
//!
//! Both sides are averaged over the same window of receive times: the heading's slope, and
//! the mean of the AGMI values received in it. The band is `abs_tolerance_per_m` plus
//! `rel_tolerance` of the reported curvature (tyre slip: the dynamic model of Eqs. 14-19
//! understeers a little). Bound from the onset of a mismatch above the band: one window, one
//! heading period, `sustain_s` and a control period. Pure logic, time passed in.

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Settings (`[motion_check]` in the configuration file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionCheckConfig {
    /// Cross-check the reported curvature with the motion at all.
    pub enabled: bool,
    /// Below this ground speed the heading's rate says too little; no judgement, m/s.
    pub min_speed_mps: f64,
    /// The heading is differentiated, and the reports averaged, over this window, s.
    pub window_s: f64,
    /// Absolute band around the reported curvature, 1/m.
    pub abs_tolerance_per_m: f64,
    /// Relative band (fraction of the reported curvature).
    pub rel_tolerance: f64,
    /// A mismatch must last this long, s.
    pub sustain_s: f64,
}

impl Default for MotionCheckConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            min_speed_mps: 0.3,
            window_s: 0.5,
            abs_tolerance_per_m: 0.04,
            rel_tolerance: 0.3,
            sustain_s: 1.0,
        }
    }
}

/// A sustained mismatch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionMismatch {
    /// Mean reported curvature over the window, 1/m.
    pub reported_per_m: f64,
    /// Yaw rate over ground speed, 1/m.
    pub motion_per_m: f64,
    /// How long it has lasted, s.
    pub for_s: f64,
}

/// What the feedback holds this period (each value with its receive time).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MotionInput {
    /// AGMI estimated curvature, 1/m, and when it arrived.
    pub reported: Option<(f64, f64)>,
    /// GNSS heading, rad from north clockwise, and when it arrived.
    pub heading: Option<(f64, f64)>,
    /// Ground speed, m/s (magnitude is used).
    pub speed_mps: Option<f64>,
}

/// Most samples kept per series (a 0.5 s window at 10 Hz holds 6).
const MAX_SAMPLES: usize = 256;

/// The checker.
#[derive(Debug, Clone)]
pub struct MotionCheck {
    cfg: MotionCheckConfig,
    /// (receive time, unwrapped heading).
    headings: VecDeque<(f64, f64)>,
    /// (receive time, reported curvature).
    reports: VecDeque<(f64, f64)>,
    since: Option<f64>,
}

impl MotionCheck {
    /// A checker with these settings.
    pub fn new(cfg: MotionCheckConfig) -> Self {
        Self {
            cfg,
            headings: VecDeque::with_capacity(16),
            reports: VecDeque::with_capacity(16),
            since: None,
        }
    }

    /// Settings.
    pub fn config(&self) -> MotionCheckConfig {
        self.cfg
    }

    /// Forget everything (not engaged, or too slow to judge).
    pub fn reset(&mut self) {
        self.headings.clear();
        self.reports.clear();
        self.since = None;
    }

    /// One control period at `t` while engaged; `Some` on a sustained mismatch.
    pub fn check(&mut self, t: f64, input: &MotionInput) -> Option<MotionMismatch> {
        if !self.cfg.enabled || !t.is_finite() {
            return None;
        }
        let speed = input.speed_mps.filter(|v| v.is_finite()).map(f64::abs);
        if speed.is_none_or(|v| v < self.cfg.min_speed_mps) {
            self.reset();
            return None;
        }
        let v = speed.unwrap_or(0.0);
        if let Some((h, seen)) = input
            .heading
            .filter(|(h, s)| h.is_finite() && s.is_finite())
        {
            push_new(&mut self.headings, seen, |last| unwrap_near(h, last));
        }
        if let Some((k, seen)) = input
            .reported
            .filter(|(k, s)| k.is_finite() && s.is_finite())
        {
            push_new(&mut self.reports, seen, |_| k);
        }
        let from = t - self.cfg.window_s;
        // Keep one heading at or before the window's start, so that the slope spans it.
        while self.headings.len() > 2 && self.headings.get(1).is_some_and(|&(s, _)| s <= from) {
            self.headings.pop_front();
        }
        let (Some(&(t0, h0)), Some(&(t1, h1))) = (self.headings.front(), self.headings.back())
        else {
            return None;
        };
        while self.reports.front().is_some_and(|&(s, _)| s < t0 - 1e-9) {
            self.reports.pop_front();
        }
        if t1 - t0 < self.cfg.window_s - 1e-9 || self.reports.is_empty() {
            // Not a whole window yet: no judgement, and the clock does not run.
            self.since = None;
            return None;
        }
        let motion = (h1 - h0) / (t1 - t0) / v;
        let reported = self.reports.iter().map(|r| r.1).sum::<f64>() / self.reports.len() as f64;
        let band = self.cfg.abs_tolerance_per_m + self.cfg.rel_tolerance * reported.abs();
        let off = (reported - motion).abs() > band;
        if !off {
            self.since = None;
            return None;
        }
        let s = *self.since.get_or_insert(t);
        (t - s > self.cfg.sustain_s + 1e-9).then_some(MotionMismatch {
            reported_per_m: reported,
            motion_per_m: motion,
            for_s: t - s,
        })
    }
}

/// Append `(seen, value(last))` when `seen` is newer than the newest kept, within the bound.
fn push_new(q: &mut VecDeque<(f64, f64)>, seen: f64, value: impl Fn(f64) -> f64) {
    let last = q.back().copied();
    if last.is_some_and(|(s, _)| seen <= s) {
        return;
    }
    if q.len() >= MAX_SAMPLES {
        q.pop_front();
    }
    q.push_back((seen, value(last.map_or(0.0, |l| l.1))));
}

/// The angle `h` plus the whole turns that bring it within pi of `near`.
fn unwrap_near(h: f64, near: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    h + ((near - h) / tau).round() * tau
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;

    /// A vehicle at `v` m/s turning with `motion(t)` 1/m, heading reported at 10 Hz, AGMI
    /// reporting `reported(t)` at 10 Hz; the first mismatch.
    fn run(
        v: f64,
        secs: f64,
        motion: impl Fn(f64) -> f64,
        reported: impl Fn(f64) -> f64,
    ) -> Option<(f64, MotionMismatch)> {
        let mut c = MotionCheck::new(MotionCheckConfig::default());
        let mut heading = 3.0_f64; // crosses +-pi: the unwrap is exercised
        let mut frame_h = None;
        let mut frame_k = None;
        let steps = (secs / DT).round() as usize;
        for k in 0..steps {
            let t = k as f64 * DT;
            heading += v * motion(t) * DT;
            if k % 10 == 0 {
                let wrapped = (heading + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                    - std::f64::consts::PI;
                frame_h = Some((wrapped, t));
                frame_k = Some((reported(t), t));
            }
            let input = MotionInput {
                reported: frame_k,
                heading: frame_h,
                speed_mps: Some(v),
            };
            if let Some(m) = c.check(t, &input) {
                return Some((t, m));
            }
        }
        None
    }

    #[test]
    fn a_report_the_motion_confirms_never_trips() {
        // Turns both ways, up to full lock (0.3 1/m), reported as made.
        let k = |t: f64| 0.3 * (t * 0.5).sin();
        assert_eq!(run(1.0, 60.0, k, k), None);
        // 20 % understeer (the band's relative part) and a 0.1 s report lag.
        assert_eq!(run(2.0, 60.0, |t| 0.8 * k(t), |t| k(t - 0.1)), None);
    }

    #[test]
    fn a_reported_turn_the_vehicle_does_not_make_trips_within_the_bound() {
        // Wheels straight, the report says 0.2 1/m from 5 s on.
        let onset = 5.0;
        let (t, m) = run(1.0, 20.0, |_| 0.0, |t| if t >= onset { 0.2 } else { 0.0 }).unwrap();
        let cfg = MotionCheckConfig::default();
        let bound = cfg.window_s + 0.1 + cfg.sustain_s + DT;
        assert!(
            t - onset <= bound + 1e-9 && t > onset,
            "{t} (bound {bound})"
        );
        assert!(
            m.reported_per_m > 0.1 && m.motion_per_m.abs() < 1e-9,
            "{m:?}"
        );
        // A turn the other way than reported.
        assert!(run(1.0, 20.0, |_| -0.1, |_| 0.1).is_some());
    }

    #[test]
    fn below_the_minimum_speed_or_disabled_nothing_is_judged() {
        assert_eq!(run(0.2, 20.0, |_| 0.0, |_| 0.3), None);
        let mut c = MotionCheck::new(MotionCheckConfig {
            enabled: false,
            ..MotionCheckConfig::default()
        });
        let input = MotionInput {
            reported: Some((0.3, 0.0)),
            heading: Some((0.0, 0.0)),
            speed_mps: Some(2.0),
        };
        assert_eq!(c.check(0.0, &input), None);
    }

    #[test]
    fn angles_unwrap_across_north() {
        assert!((unwrap_near(-3.1, 3.1) - (-3.1 + std::f64::consts::TAU)).abs() < 1e-12);
        assert!((unwrap_near(0.1, 0.0) - 0.1).abs() < 1e-12);
        assert!((unwrap_near(3.1, -3.1) - (3.1 - std::f64::consts::TAU)).abs() < 1e-12);
    }

    #[test]
    fn queues_stay_bounded_and_nan_is_ignored() {
        let mut c = MotionCheck::new(MotionCheckConfig {
            window_s: 1e6,
            ..MotionCheckConfig::default()
        });
        for k in 0..10_000 {
            let t = f64::from(k) * DT;
            let input = MotionInput {
                reported: Some((if k % 7 == 0 { f64::NAN } else { 0.0 }, t)),
                heading: Some((0.0, t)),
                speed_mps: Some(1.0),
            };
            assert_eq!(c.check(t, &input), None);
            assert!(c.headings.len() <= MAX_SAMPLES && c.reports.len() <= MAX_SAMPLES);
        }
    }
}
