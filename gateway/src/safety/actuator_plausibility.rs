//! Actuator plausibility: the slave reads its commands back from the actuators' feedback and
//! checks that each actuator obeys, within the envelope the tractor profile gives its dynamics
//! (openpilot keeps commanded values close to measured ones; here the measured ones must stay
//! close to what the commanded ones can have produced).
//!
//! The envelope (issue #25 item 3): a feedback frame received at `seen` may show any value
//! between the command and the profile's rate-limited response over `[seen - latency_s, now]`
//! (bus and ECU latency, default 100 ms), ± the tolerance. An actuator faster than the profile
//! lies between the two and passes; one slower than the profile, or elsewhere, falls behind
//! the window's oldest value and trips once that lasts `sustain_s`.
//!
//! - Steering: a reference of the steering actuator (angle limit, rate limit, first-order lag;
//!   profile `[steering]`) is driven by the commanded curvature (PGN 44288); the estimated
//!   curvature (AGMI, PGN 44032, SPN 5238) must lie within the envelope of the reference and
//!   the command (clamped to the angle limit).
//! - Engine: a reference governor (100 rpm grid, slew; profile `[engine]`) is driven by the TSC1
//!   request (SPN 898); EEC1 engine speed (SPN 190) must lie in the envelope of the reference
//!   and the request (on the grid).
//! - Transmission: ETC2 current gear (SPN 523) must reach the TC1 requested gear (SPN 525)
//!   within the profile's shift time plus a margin, counted from the last progress.
//! - Engine controller: EEC1 SPN 1483 (source address of the controlling device) must name us
//!   while engaged, after a grace period for the first EEC1 to reflect our TSC1 (in the
//!   `isobus-tecu` profile: must name the tractor ECU, which controls the engine for us).
//! - Tractor ECU (`isobus-tecu` profile, where engine speed and gear are the TECU's choice and
//!   not checked): Machine Selected Speed (PGN 61474, SPN 4305) must lie between the commanded
//!   MSSC setpoint (SPN 4310) and a slow reference moving towards it at `min_accel_mps2`, over
//!   the envelope's window, ± `speed_tolerance_mps`, sustained for the shift time + gear margin (a
//!   gear change may dip the speed); and its exit/reason code (SPN 5818) must read "no reason /
//!   all clear" (a TECU that refuses remote commands says so there).
//!
//! A violation must last `sustain_s` (steering, engine) before it counts. Pure logic, time
//! passed in.

use dbc::profile::TractorProfile;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::fmt;

/// Settings (`[plausibility]` in the configuration file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlausibilityConfig {
    /// Check the actuators at all.
    pub enabled: bool,
    /// Bus and ECU latency: a feedback frame received at `seen` may show any value the command
    /// or the profile's response took since `seen - latency_s`, s.
    pub latency_s: f64,
    /// A steering or engine violation must last this long, s.
    pub sustain_s: f64,
    /// Curvature tolerance around the steering envelope, 1/m.
    pub curvature_tolerance_per_m: f64,
    /// Engine-speed tolerance around the governor envelope, rpm.
    pub rpm_tolerance: f64,
    /// Added to the profile's shift time before a gear that was not reached counts, s.
    pub gear_margin_s: f64,
    /// How long EEC1 may name another controlling device (SPN 1483) while engaged, s; also how
    /// long the tractor ECU may report an exit/reason code other than "all clear".
    pub controller_grace_s: f64,
    /// Tolerance around the tractor ECU's speed envelope (isobus-tecu), m/s.
    pub speed_tolerance_mps: f64,
    /// The slowest acceleration towards the MSSC setpoint the tractor ECU must manage, m/s^2.
    pub min_accel_mps2: f64,
}

impl Default for PlausibilityConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            latency_s: 0.1,
            sustain_s: 0.5,
            curvature_tolerance_per_m: 0.02,
            rpm_tolerance: 150.0,
            gear_margin_s: 1.0,
            controller_grace_s: 0.3,
            speed_tolerance_mps: 0.3,
            min_accel_mps2: 0.1,
        }
    }
}

/// Which actuator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Actuator {
    /// The steering controller (guidance command vs. estimated curvature).
    Steering,
    /// The engine governor (TSC1 speed vs. EEC1 speed).
    Engine,
    /// The transmission (TC1 requested vs. ETC2 current gear).
    Transmission,
    /// The engine's controlling device (EEC1 SPN 1483 vs. our address).
    EngineController,
    /// The tractor ECU's speed (MSS vs. the MSSC setpoint).
    TractorEcuSpeed,
    /// The tractor ECU refuses remote commands (MSS exit/reason code).
    TractorEcuRefuses,
}

/// A sustained violation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Violation {
    /// Which actuator.
    pub actuator: Actuator,
    /// What we commanded (1/m, rpm, gear, or our address).
    pub commanded: f64,
    /// What it reports (same unit).
    pub measured: f64,
    /// How long the violation has lasted, s.
    pub for_s: f64,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (c, m, s) = (self.commanded, self.measured, self.for_s);
        match self.actuator {
            Actuator::Steering => write!(
                f,
                "steering does not follow: commanded curvature {c:.4} 1/m, measured {m:.4} 1/m for {s:.2} s"
            ),
            Actuator::Engine => write!(
                f,
                "engine does not follow TSC1: commanded {c:.0} rpm, measured {m:.0} rpm for {s:.2} s"
            ),
            Actuator::Transmission => write!(
                f,
                "transmission does not reach the gear: commanded gear {c:.0}, current gear {m:.0} for {s:.2} s"
            ),
            Actuator::EngineController => write!(
                f,
                "engine controlled by another device: SPN 1483 = 0x{:02X}, not 0x{:02X} for {s:.2} s",
                m as u8, c as u8
            ),
            Actuator::TractorEcuSpeed => write!(
                f,
                "tractor ECU does not follow MSSC: commanded {c:.3} m/s, machine selected speed {m:.3} m/s for {s:.2} s"
            ),
            Actuator::TractorEcuRefuses => write!(
                f,
                "tractor ECU refuses remote commands: MSS exit/reason code {m:.0} (SPN 5818) for {s:.2} s"
            ),
        }
    }
}

/// What was on the bus during the last period and what the ECUs report now.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ReadBack {
    /// Commanded curvature, 1/m.
    pub commanded_curvature_per_m: f64,
    /// Commanded engine speed, rpm.
    pub commanded_rpm: f64,
    /// Requested gear.
    pub commanded_gear: i32,
    /// AGMI estimated curvature, 1/m.
    pub measured_curvature_per_m: Option<f64>,
    /// EEC1 engine speed, rpm.
    pub measured_rpm: Option<f64>,
    /// ETC2 current gear.
    pub measured_gear: Option<i32>,
    /// EEC1 SPN 1483, when the engine reports it.
    pub engine_controller: Option<u8>,
    /// The device SPN 1483 must name: our claimed address (j1939-direct) or the tractor
    /// ECU's (isobus-tecu).
    pub our_address: Option<u8>,
    /// When the AGMI holding `measured_curvature_per_m` was received (our clock), s; `None`:
    /// now.
    pub steering_seen_s: Option<f64>,
    /// When the EEC1 holding `measured_rpm` was received, s; `None`: now.
    pub engine_seen_s: Option<f64>,
}

/// The tractor ECU's part of the read-back (isobus-tecu profile).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TecuReadBack {
    /// The MSSC speed setpoint on the bus, m/s.
    pub commanded_speed_mps: f64,
    /// MSS machine selected speed, m/s.
    pub machine_speed_mps: Option<f64>,
    /// MSS exit/reason code.
    pub machine_speed_exit_code: Option<u8>,
    /// When that MSS was received, s; `None`: now.
    pub machine_speed_seen_s: Option<f64>,
}

/// What one control period adds to the envelopes: for each series the least and greatest
/// value the actuator may show (the reference and the command; for the tractor ECU the
/// setpoint and the slow reference).
#[derive(Debug, Clone, Copy)]
struct Sample {
    t: f64,
    k_lo: f64,
    k_hi: f64,
    r_lo: f64,
    r_hi: f64,
    v_lo: f64,
    v_hi: f64,
}

/// Most samples a window keeps (10 s at 10 ms); the oldest leave first.
const MAX_SAMPLES: usize = 1024;

/// The window reaches back at most this much beyond the latency, s (feedback older than
/// this is stale: the receive-check table disengages first).
const MAX_FEEDBACK_AGE_S: f64 = 1.0;

/// The least (or greatest) value of a sliding window, NaN values ignored as `f64::min` /
/// `f64::max` ignore them (NaN when the window holds no other): a monotone queue of
/// (time, value), amortised O(1) per sample instead of a scan of the window. The window's
/// start only moves forward (the receive times it follows do).
#[derive(Debug, Clone)]
struct WindowExtreme {
    greatest: bool,
    queue: VecDeque<(f64, f64)>,
}

impl WindowExtreme {
    fn new(greatest: bool) -> Self {
        Self {
            greatest,
            queue: VecDeque::with_capacity(64),
        }
    }

    /// The value `v` at time `t` (times do not decrease).
    fn push(&mut self, t: f64, v: f64) {
        if v.is_nan() {
            return;
        }
        // An older value no better than `v` can never be the extreme again.
        while self
            .queue
            .back()
            .is_some_and(|&(_, b)| if self.greatest { b <= v } else { b >= v })
        {
            self.queue.pop_back();
        }
        if self.queue.len() >= MAX_SAMPLES {
            self.queue.pop_front();
        }
        self.queue.push_back((t, v));
    }

    /// Drop the values from before `from` (they left the window).
    fn expire(&mut self, from: f64) {
        while self.queue.front().is_some_and(|&(t, _)| t < from - 1e-9) {
            self.queue.pop_front();
        }
    }

    fn get(&self) -> f64 {
        self.queue.front().map_or(f64::NAN, |&(_, v)| v)
    }

    fn clear(&mut self) {
        self.queue.clear();
    }
}

/// The envelopes' extremes, kept as samples enter and leave: steering, engine and tractor-ECU
/// speed, each with its own window start (its feedback's receive time less the latency).
#[derive(Debug, Clone)]
struct Extremes {
    kappa: (WindowExtreme, WindowExtreme),
    rpm: (WindowExtreme, WindowExtreme),
    speed: (WindowExtreme, WindowExtreme),
}

impl Extremes {
    fn new() -> Self {
        Self {
            kappa: (WindowExtreme::new(false), WindowExtreme::new(true)),
            rpm: (WindowExtreme::new(false), WindowExtreme::new(true)),
            speed: (WindowExtreme::new(false), WindowExtreme::new(true)),
        }
    }

    fn all(&mut self) -> [&mut WindowExtreme; 6] {
        [
            &mut self.kappa.0,
            &mut self.kappa.1,
            &mut self.rpm.0,
            &mut self.rpm.1,
            &mut self.speed.0,
            &mut self.speed.1,
        ]
    }

    fn push(&mut self, s: &Sample) {
        self.kappa.0.push(s.t, s.k_lo);
        self.kappa.1.push(s.t, s.k_hi);
        self.rpm.0.push(s.t, s.r_lo);
        self.rpm.1.push(s.t, s.r_hi);
        self.speed.0.push(s.t, s.v_lo);
        self.speed.1.push(s.t, s.v_hi);
    }

    /// The windows start at these times: (steering, engine, speed).
    fn expire(&mut self, from: (f64, f64, f64)) {
        self.kappa.0.expire(from.0);
        self.kappa.1.expire(from.0);
        self.rpm.0.expire(from.1);
        self.rpm.1.expire(from.1);
        self.speed.0.expire(from.2);
        self.speed.1.expire(from.2);
    }

    fn clear(&mut self) {
        for e in self.all() {
            e.clear();
        }
    }
}

/// The checker.
#[derive(Debug, Clone)]
pub struct ActuatorPlausibility {
    cfg: PlausibilityConfig,
    wheelbase_m: f64,
    max_angle_rad: f64,
    max_rate_rad_s: f64,
    lag_s: f64,
    idle_rpm: f64,
    rated_rpm: f64,
    step_rpm: f64,
    slew_rpm_per_s: f64,
    shift_delay_s: f64,
    angle_ref: Option<f64>,
    rpm_ref: Option<f64>,
    /// The envelopes' extremes over their windows.
    extremes: Extremes,
    steering_since: Option<f64>,
    engine_since: Option<f64>,
    gear_since: Option<(f64, i32)>,
    controller_since: Option<f64>,
    speed_ref: Option<f64>,
    speed_since: Option<f64>,
    refuses_since: Option<f64>,
}

impl ActuatorPlausibility {
    /// A checker for the tractor `profile`.
    pub fn new(cfg: PlausibilityConfig, profile: &TractorProfile) -> Self {
        Self {
            cfg,
            wheelbase_m: profile.wheelbase_m(),
            max_angle_rad: profile.steering.max_angle_rad,
            max_rate_rad_s: profile.steering.max_rate_rad_s,
            lag_s: profile.steering.lag_s,
            idle_rpm: profile.engine.idle_rpm,
            rated_rpm: profile.engine.rated_rpm,
            step_rpm: profile.engine.step_rpm,
            slew_rpm_per_s: profile.engine.slew_rpm_per_s,
            shift_delay_s: profile.transmission.shift_delay_s,
            angle_ref: None,
            rpm_ref: None,
            extremes: Extremes::new(),
            steering_since: None,
            engine_since: None,
            gear_since: None,
            controller_since: None,
            speed_ref: None,
            speed_since: None,
            refuses_since: None,
        }
    }

    /// Settings.
    pub fn config(&self) -> PlausibilityConfig {
        self.cfg
    }

    /// Forget everything (not engaged): the next check starts the references from the
    /// measured values.
    pub fn reset(&mut self) {
        self.angle_ref = None;
        self.rpm_ref = None;
        self.extremes.clear();
        self.steering_since = None;
        self.engine_since = None;
        self.gear_since = None;
        self.controller_since = None;
        self.speed_ref = None;
        self.speed_since = None;
        self.refuses_since = None;
    }

    fn quantise(&self, rpm: f64) -> f64 {
        if !rpm.is_finite() || self.step_rpm <= 0.0 {
            return self.idle_rpm;
        }
        let k = ((rpm - self.idle_rpm) / self.step_rpm).round();
        (self.idle_rpm + k * self.step_rpm).clamp(self.idle_rpm, self.rated_rpm)
    }

    fn step_steering(&mut self, commanded: f64, dt: f64) -> f64 {
        let max = self.max_angle_rad;
        let target = if commanded.is_finite() {
            (self.wheelbase_m * commanded).atan().clamp(-max, max)
        } else {
            0.0
        };
        let angle = self.angle_ref.unwrap_or(0.0);
        let wish_rate = if self.lag_s > 0.0 {
            (target - angle) / self.lag_s
        } else if dt > 0.0 {
            (target - angle) / dt
        } else {
            0.0
        };
        let rate = wish_rate.clamp(-self.max_rate_rad_s, self.max_rate_rad_s);
        let mut next = angle + rate * dt;
        // Never overshoot the target within one step.
        if (target - angle) * (target - next) < 0.0 {
            next = target;
        }
        self.angle_ref = Some(next);
        next.tan() / self.wheelbase_m
    }

    /// The curvature the command asks for, within the angle limit (non-finite: straight).
    fn commanded_kappa(&self, commanded: f64) -> f64 {
        if !commanded.is_finite() {
            return 0.0;
        }
        let max = self.max_angle_rad;
        (self.wheelbase_m * commanded).atan().clamp(-max, max).tan() / self.wheelbase_m
    }

    fn step_engine(&mut self, commanded: f64, dt: f64) -> f64 {
        let target = self.quantise(commanded);
        let rpm = self.rpm_ref.unwrap_or(target);
        let max = self.slew_rpm_per_s * dt;
        let next = rpm + (target - rpm).clamp(-max, max);
        self.rpm_ref = Some(next);
        next
    }

    /// One control period at `t` (`dt` since the last) while engaged; `Some` on a sustained
    /// violation.
    pub fn check(&mut self, t: f64, dt: f64, rb: &ReadBack) -> Option<Violation> {
        self.check_with_tecu(t, dt, rb, None)
    }

    /// As [`Self::check`], plus the tractor ECU's speed and exit code when `tecu` is given
    /// (isobus-tecu profile: pass `measured_rpm` / `measured_gear` as `None`, the engine speed
    /// and gear being the TECU's choice, and the TECU's address as `our_address`).
    pub fn check_with_tecu(
        &mut self,
        t: f64,
        dt: f64,
        rb: &ReadBack,
        tecu: Option<&TecuReadBack>,
    ) -> Option<Violation> {
        let commanded_speed_mps = tecu.map(|x| x.commanded_speed_mps);
        let machine_speed_mps = tecu.and_then(|x| x.machine_speed_mps);
        let machine_speed_exit_code = tecu.and_then(|x| x.machine_speed_exit_code);
        if !self.cfg.enabled || !t.is_finite() {
            return None;
        }
        let dt = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
        // Start the references where the actuators are.
        if self.angle_ref.is_none() {
            let k = rb.measured_curvature_per_m.unwrap_or(0.0);
            let a = (self.wheelbase_m * k).atan();
            self.angle_ref = Some(if a.is_finite() { a } else { 0.0 });
        }
        if self.rpm_ref.is_none() {
            self.rpm_ref = rb.measured_rpm.filter(|r| r.is_finite());
        }
        let kappa = self.step_steering(rb.commanded_curvature_per_m, dt);
        let kappa_cmd = self.commanded_kappa(rb.commanded_curvature_per_m);
        let rpm = self.step_engine(rb.commanded_rpm, dt);
        let rpm_cmd = self.quantise(rb.commanded_rpm);
        let (v_lo, v_hi) = match commanded_speed_mps.filter(|v| v.is_finite()) {
            Some(cmd) => {
                let start = machine_speed_mps.filter(|v| v.is_finite()).unwrap_or(cmd);
                let r = *self.speed_ref.get_or_insert(start);
                let step = self.cfg.min_accel_mps2 * dt;
                let r = r + (cmd - r).clamp(-step, step);
                self.speed_ref = Some(r);
                (cmd.min(r), cmd.max(r))
            }
            None => (f64::NAN, f64::NAN),
        };
        self.extremes.push(&Sample {
            t,
            k_lo: kappa.min(kappa_cmd),
            k_hi: kappa.max(kappa_cmd),
            r_lo: rpm.min(rpm_cmd),
            r_hi: rpm.max(rpm_cmd),
            v_lo,
            v_hi,
        });
        // Each window starts `latency_s` before its feedback was received (now when not
        // given; never later than now, never more than MAX_FEEDBACK_AGE_S further back).
        let latency = self.cfg.latency_s;
        let from = |seen: Option<f64>| {
            let seen = seen.filter(|x| x.is_finite()).map_or(t, |x| x.min(t));
            seen.max(t - MAX_FEEDBACK_AGE_S) - latency
        };
        let speed_seen = tecu.and_then(|x| x.machine_speed_seen_s);
        self.extremes.expire((
            from(rb.steering_seen_s),
            from(rb.engine_seen_s),
            from(speed_seen),
        ));
        // The least and greatest of each envelope over its window (NaN ignored, as f64::min /
        // max ignore it: samples without a setpoint do not widen); `window_extremes_equal_a_scan`.
        let e = &self.extremes;
        let (kmin, kmax, rmin, rmax) = (
            e.kappa.0.get(),
            e.kappa.1.get(),
            e.rpm.0.get(),
            e.rpm.1.get(),
        );
        let (vmin, vmax) = (e.speed.0.get(), e.speed.1.get());
        let sustain = self.cfg.sustain_s;
        if let Some(m) = rb.measured_curvature_per_m {
            let tol = self.cfg.curvature_tolerance_per_m;
            let outside = m < kmin - tol || m > kmax + tol || !m.is_finite();
            if let Some(v) = sustained(&mut self.steering_since, outside, t, sustain) {
                return Some(Violation {
                    actuator: Actuator::Steering,
                    commanded: rb.commanded_curvature_per_m,
                    measured: m,
                    for_s: v,
                });
            }
        }
        if let Some(m) = rb.measured_rpm {
            let tol = self.cfg.rpm_tolerance;
            let outside = m < rmin - tol || m > rmax + tol || !m.is_finite();
            if let Some(v) = sustained(&mut self.engine_since, outside, t, sustain) {
                return Some(Violation {
                    actuator: Actuator::Engine,
                    commanded: rb.commanded_rpm,
                    measured: m,
                    for_s: v,
                });
            }
        }
        if let Some(g) = rb.measured_gear {
            if g == rb.commanded_gear {
                self.gear_since = None;
            } else {
                match self.gear_since {
                    // Progress (the current gear moved) restarts the shift clock.
                    Some((_, last)) if last != g => self.gear_since = Some((t, g)),
                    None => self.gear_since = Some((t, g)),
                    Some(_) => {}
                }
                if let Some((since, _)) = self.gear_since
                    && t - since > self.shift_delay_s + self.cfg.gear_margin_s + 1e-9
                {
                    return Some(Violation {
                        actuator: Actuator::Transmission,
                        commanded: f64::from(rb.commanded_gear),
                        measured: f64::from(g),
                        for_s: t - since,
                    });
                }
            }
        }
        if let (Some(cmd), Some(m)) = (commanded_speed_mps, machine_speed_mps) {
            let tol = self.cfg.speed_tolerance_mps;
            let outside = m < vmin - tol || m > vmax + tol || !m.is_finite() || !cmd.is_finite();
            let hold = sustain.max(self.shift_delay_s + self.cfg.gear_margin_s);
            if let Some(v) = sustained(&mut self.speed_since, outside, t, hold) {
                return Some(Violation {
                    actuator: Actuator::TractorEcuSpeed,
                    commanded: cmd,
                    measured: m,
                    for_s: v,
                });
            }
        }
        if let Some(code) = machine_speed_exit_code {
            let refuses = code != 0;
            let grace = self.cfg.controller_grace_s;
            if let Some(v) = sustained(&mut self.refuses_since, refuses, t, grace) {
                return Some(Violation {
                    actuator: Actuator::TractorEcuRefuses,
                    commanded: 0.0,
                    measured: f64::from(code),
                    for_s: v,
                });
            }
        }
        if let (Some(c), Some(us)) = (rb.engine_controller, rb.our_address) {
            let grace = self.cfg.controller_grace_s;
            if let Some(v) = sustained(&mut self.controller_since, c != us, t, grace) {
                return Some(Violation {
                    actuator: Actuator::EngineController,
                    commanded: f64::from(us),
                    measured: f64::from(c),
                    for_s: v,
                });
            }
        }
        None
    }
}

/// Track how long `outside` has held; `Some(duration)` once it exceeds `sustain`.
fn sustained(since: &mut Option<f64>, outside: bool, t: f64, sustain: f64) -> Option<f64> {
    if !outside {
        *since = None;
        return None;
    }
    let s = *since.get_or_insert(t);
    (t - s > sustain + 1e-9).then_some(t - s)
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;

    /// The monotone queues give each window's extremes as the scan `f64::min` / `max` folds
    /// give them (NaN ignored; equal as numbers, -0 and 0 alike: they feed comparisons only),
    /// over windows whose starts move forward by random steps, each series its own, with NaN,
    /// ties and infinities; and no queue holds more than its window.
    #[test]
    fn window_extremes_equal_a_scan() {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut rnd = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        let mut e = Extremes::new();
        let mut all: Vec<Sample> = Vec::new();
        let mut from = (0.0, 0.0, 0.0);
        for step in 0..20_000 {
            let r = rnd();
            let value = |k: u64| match k % 11 {
                0 => f64::NAN,
                1 => 0.0,
                2 => -0.0,
                3 => f64::INFINITY,
                4 => (k % 5) as f64,
                _ => (k as f64 / 7.0).sin(),
            };
            let t = f64::from(step);
            let s = Sample {
                t,
                k_lo: value(r),
                k_hi: value(r >> 6),
                r_lo: value(r >> 12),
                r_hi: value(r >> 18),
                v_lo: value(r >> 24),
                v_hi: value(r >> 30),
            };
            all.push(s);
            e.push(&s);
            // Each start moves forward now and then, up to now, keeping 1 to 60 samples.
            let advance = |f: f64, k: u64| {
                if k.is_multiple_of(3) {
                    f.max(t - (k % 60) as f64)
                } else {
                    f
                }
            };
            from = (
                advance(from.0, r >> 36),
                advance(from.1, r >> 44),
                advance(from.2, r >> 52),
            );
            e.expire(from);
            let fold = |f: fn(&Sample) -> f64, greatest: bool, start: f64| {
                all.iter().filter(|w| w.t >= start).fold(f64::NAN, |a, w| {
                    if greatest { a.max(f(w)) } else { a.min(f(w)) }
                })
            };
            let same = |a: f64, b: f64| a == b || (a.is_nan() && b.is_nan());
            for (got, want) in [
                (e.kappa.0.get(), fold(|w| w.k_lo, false, from.0)),
                (e.kappa.1.get(), fold(|w| w.k_hi, true, from.0)),
                (e.rpm.0.get(), fold(|w| w.r_lo, false, from.1)),
                (e.rpm.1.get(), fold(|w| w.r_hi, true, from.1)),
                (e.speed.0.get(), fold(|w| w.v_lo, false, from.2)),
                (e.speed.1.get(), fold(|w| w.v_hi, true, from.2)),
            ] {
                assert!(same(got, want), "step {step}: {got} vs {want}");
            }
            let held = |start: f64| all.iter().filter(|w| w.t >= start).count();
            assert!(e.kappa.0.queue.len() <= held(from.0));
            assert!(e.rpm.1.queue.len() <= held(from.1));
            assert!(e.speed.0.queue.len() <= held(from.2));
            // Keep the scan short: samples before every start can go.
            let oldest = from.0.min(from.1).min(from.2);
            all.retain(|w| w.t >= oldest);
        }
    }

    /// `clear` (at every reset) empties every window: nothing of an earlier engagement
    /// widens the next one's envelopes.
    #[test]
    fn clear_empties_every_window() {
        let mut e = Extremes::new();
        for k in 0..10 {
            let v = f64::from(k);
            e.push(&Sample {
                t: v,
                k_lo: v,
                k_hi: v,
                r_lo: v,
                r_hi: v,
                v_lo: v,
                v_hi: v,
            });
        }
        assert!(e.all().iter().all(|w| !w.get().is_nan()));
        e.clear();
        assert!(
            e.all()
                .iter()
                .all(|w| w.get().is_nan() && w.queue.is_empty())
        );
    }

    /// A window never holds more than MAX_SAMPLES, however long its start stays put.
    #[test]
    fn a_window_that_never_moves_stays_bounded() {
        let mut w = WindowExtreme::new(true);
        for k in 0..(3 * MAX_SAMPLES) {
            // Decreasing values: none replaces another, so only the bound trims the queue.
            w.push(k as f64, -(k as f64));
            w.expire(0.0);
            assert!(w.queue.len() <= MAX_SAMPLES);
        }
        assert_eq!(w.get(), -((2 * MAX_SAMPLES) as f64));
    }

    fn checker() -> ActuatorPlausibility {
        ActuatorPlausibility::new(
            PlausibilityConfig::default(),
            &TractorProfile::default_profile().unwrap(),
        )
    }

    fn rb(kc: f64, km: f64) -> ReadBack {
        ReadBack {
            commanded_curvature_per_m: kc,
            commanded_rpm: 1500.0,
            commanded_gear: 3,
            measured_curvature_per_m: Some(km),
            measured_rpm: Some(1500.0),
            measured_gear: Some(3),
            engine_controller: Some(0x80),
            our_address: Some(0x80),
            steering_seen_s: None,
            engine_seen_s: None,
        }
    }

    /// Run `steps` periods; the first violation's (time, violation).
    fn run(
        c: &mut ActuatorPlausibility,
        steps: usize,
        mut f: impl FnMut(f64) -> ReadBack,
    ) -> Option<(f64, Violation)> {
        for k in 0..steps {
            let t = k as f64 * DT;
            if let Some(v) = c.check(t, DT, &f(t)) {
                return Some((t, v));
            }
        }
        None
    }

    #[test]
    fn a_steering_that_follows_its_actuator_model_with_a_delay_never_trips() {
        // The plant's own actuator (exact solution) seen through 150 ms of delay, sampled at 10 Hz.
        let profile = TractorProfile::default_profile().unwrap();
        let mut plant = plant_like::Steering::new(profile.steering, profile.wheelbase_m());
        let mut c = checker();
        let mut history: Vec<(f64, f64)> = Vec::new();
        let cmd = |t: f64| 0.3 * (t * 0.8).sin().signum() * (t * 0.8).sin().abs().min(0.8);
        let got = run(&mut c, 3000, |t| {
            plant.step(cmd(t), DT);
            history.push((t, plant.kappa()));
            let seen_t = ((t - 0.15) / 0.1).floor() * 0.1;
            let km = history
                .iter()
                .rev()
                .find(|(ht, _)| *ht <= seen_t + 1e-9)
                .map_or(0.0, |h| h.1);
            rb(cmd(t), km)
        });
        assert_eq!(got, None);
    }

    /// A steering actuator driven by `cmd`, its wheel `speed` times the profile's (rate limit
    /// x speed, lag / speed), seen by AGMI frames every 100 ms that leave `latency` s after
    /// their sample; `None` or the first violation.
    fn steering_run(speed: f64, latency: f64, instant: bool) -> Option<(f64, Violation)> {
        steering_run_within(speed, latency, instant, PlausibilityConfig::default())
    }

    fn steering_run_within(
        speed: f64,
        latency: f64,
        instant: bool,
        cfg: PlausibilityConfig,
    ) -> Option<(f64, Violation)> {
        let profile = TractorProfile::default_profile().unwrap();
        let mut params = profile.steering;
        params.max_rate_rad_s *= speed;
        params.lag_s /= speed;
        let mut plant = plant_like::Steering::new(params, profile.wheelbase_m());
        let mut c = ActuatorPlausibility::new(cfg, &profile);
        // A FOLLOW-like command: swings between +-0.24 1/m at the gate's 0.5 1/m/s.
        let wish = |t: f64| 0.24 * (t * 0.4).sin().signum();
        let mut cmd = 0.0_f64;
        let mut history: Vec<(f64, f64)> = Vec::new();
        let mut frame: Option<(f64, f64)> = None; // (received, value)
        for k in 0..20_000 {
            let t = k as f64 * DT;
            cmd += (wish(t) - cmd).clamp(-0.5 * DT, 0.5 * DT);
            if instant {
                plant.set(cmd);
            } else {
                plant.step(cmd, DT);
            }
            history.push((t, plant.kappa()));
            // Sampled on the 100 ms grid, received `latency` later.
            let sampled = ((t - latency) / 0.1).floor() * 0.1;
            if sampled >= 0.0 && frame.is_none_or(|(r, _)| r < sampled + latency - 1e-9) {
                let v = history
                    .iter()
                    .rev()
                    .find(|(ht, _)| *ht <= sampled + 1e-9)
                    .map_or(0.0, |h| h.1);
                frame = Some((sampled + latency, v));
            }
            let (seen, km) = frame.unwrap_or((0.0, 0.0));
            let r = ReadBack {
                steering_seen_s: Some(seen),
                ..rb(cmd, km)
            };
            if let Some(v) = c.check(t, DT, &r) {
                return Some((t, v));
            }
        }
        None
    }

    /// A tolerance below the reference's own error (Euler steps against the exact actuator).
    const TIGHT: f64 = 0.005;

    /// Issue #25 item 3: faster than the profile is fine, slower is not.
    #[test]
    fn a_fast_or_profile_rate_steering_passes_and_a_slow_one_trips() {
        // Wheels at the command at once, reported 30 ms later (AgIsoStack++'s actuator).
        assert_eq!(steering_run(1.0, 0.03, true), None);
        // At the profile's own rate, up to the latency late.
        assert_eq!(steering_run(1.0, 0.03, false), None);
        assert_eq!(steering_run(1.0, 0.1, false), None);
        // Twice as fast as the profile.
        assert_eq!(steering_run(2.0, 0.05, false), None);
        // With almost no tolerance and no sustain the envelope alone decides: the profile's
        // actuator, its frames received up to the latency after their sample and judged for
        // a frame period after that, still passes because each window starts at its frame's
        // receive time less the latency, not at now less it.
        let tight = PlausibilityConfig {
            curvature_tolerance_per_m: TIGHT,
            sustain_s: 0.02,
            ..PlausibilityConfig::default()
        };
        assert_eq!(steering_run_within(1.0, 0.1, false, tight), None);
        // Twice as slow: falls behind the envelope in the first swing.
        let (t, v) = steering_run(0.5, 0.03, false).unwrap();
        assert_eq!(v.actuator, Actuator::Steering);
        assert!(t < 10.0, "tripped only at {t}");
    }

    #[test]
    fn stuck_steering_trips_within_the_bound_and_names_the_values() {
        let mut c = checker();
        // Commanded curvature ramps at the gate's 0.5 1/m/s from 0; the wheel stays at 0.
        let got = run(&mut c, 500, |t| rb((0.5 * t).min(0.3), 0.0)).unwrap();
        let (t, v) = got;
        assert_eq!(v.actuator, Actuator::Steering);
        assert_eq!(v.measured, 0.0);
        assert!(v.for_s > 0.5);
        // Command and reference leave the tolerance after ~0.05 s, then the 0.1 s latency, then
        // the 0.5 s sustain.
        assert!(t < 1.2, "tripped at {t}");
        assert!(v.to_string().contains("steering does not follow"), "{v}");
    }

    #[test]
    fn an_engine_that_ignores_tsc1_or_names_another_controller_trips() {
        let mut c = checker();
        let got = run(&mut c, 500, |t| {
            let mut r = rb(0.0, 0.0);
            r.commanded_rpm = if t < 0.5 { 1500.0 } else { 2200.0 };
            r
        })
        .unwrap();
        assert_eq!(got.1.actuator, Actuator::Engine);
        assert!(got.0 < 1.5, "{got:?}");
        let mut c = checker();
        let got = run(&mut c, 100, |_| {
            let mut r = rb(0.0, 0.0);
            r.engine_controller = Some(0x27);
            r
        })
        .unwrap();
        assert_eq!(got.1.actuator, Actuator::EngineController);
        assert!((got.0 - 0.31).abs() < 1e-9, "{got:?}");
        assert!(got.1.to_string().contains("0x27"), "{}", got.1);
    }

    #[test]
    fn a_governor_at_its_slew_rate_and_a_shift_in_time_do_not_trip() {
        let mut c = checker();
        let mut rpm: f64 = 800.0;
        let mut gear = 1;
        let got = run(&mut c, 1000, |t| {
            let cmd = if t < 2.0 { 2600.0 } else { 800.0 };
            rpm += (cmd - rpm).clamp(-8.0, 8.0);
            // The gear requested at 1 s arrives 0.5 s later plus a lost ETC2.
            let want = if t >= 1.0 { 2 } else { 1 };
            if t >= 1.7 {
                gear = 2;
            }
            ReadBack {
                commanded_rpm: cmd,
                commanded_gear: want,
                measured_rpm: Some(rpm),
                measured_gear: Some(gear),
                ..rb(0.0, 0.0)
            }
        });
        assert_eq!(got, None);
    }

    #[test]
    fn a_refused_gear_trips_after_the_shift_time_and_margin() {
        let mut c = checker();
        let got = run(&mut c, 500, |t| ReadBack {
            commanded_gear: if t >= 1.0 { 4 } else { 3 },
            ..rb(0.0, 0.0)
        })
        .unwrap();
        assert_eq!(got.1.actuator, Actuator::Transmission);
        assert!((got.0 - 2.51).abs() < 1e-9, "{got:?}");
        assert_eq!((got.1.commanded, got.1.measured), (4.0, 3.0));
    }

    #[test]
    fn reset_and_disabled() {
        let mut c = checker();
        for k in 0..40 {
            let t = f64::from(k) * DT;
            assert_eq!(c.check(t, DT, &rb(0.3, 0.0)), None);
        }
        c.reset();
        assert_eq!(c.check(0.4, DT, &rb(0.0, 0.3)), None);
        let mut off = ActuatorPlausibility::new(
            PlausibilityConfig {
                enabled: false,
                ..PlausibilityConfig::default()
            },
            &TractorProfile::default_profile().unwrap(),
        );
        assert_eq!(run(&mut off, 500, |_| rb(0.3, 0.0)), None);
    }

    /// "Elsewhere" is implausible too: a steering that reports twice the curvature it was
    /// given, or the opposite turn, is outside the envelope (the command bounds it).
    #[test]
    fn a_steering_beyond_the_command_or_the_other_way_trips() {
        for (name, measured) in [("twice", 0.2), ("opposite", -0.1)] {
            let mut c = checker();
            let got = run(&mut c, 500, |t| {
                // Following the command until 1 s, then the fault.
                rb(0.1, if t < 1.0 { 0.1 } else { measured })
            });
            let (t, v) = got.unwrap_or_else(|| panic!("{name}: no trip"));
            assert_eq!(v.actuator, Actuator::Steering, "{name}");
            assert!(t > 1.0 && t < 1.0 + 0.1 + 0.5 + 0.05, "{name}: {t}");
        }
    }

    /// The references move towards the request both ways: an engine that races up when the
    /// request drops, or a tractor ECU whose speed rises when the setpoint drops, trips.
    #[test]
    fn actuators_that_go_the_wrong_way_trip() {
        let mut c = checker();
        let got = run(&mut c, 600, |t| {
            let (cmd, m) = if t < 1.0 {
                (2000.0, 2000.0)
            } else {
                // Asked for 1000 rpm; climbs at 800 rpm/s instead.
                (1000.0, (2000.0 + 800.0 * (t - 1.0)).min(2400.0))
            };
            ReadBack {
                commanded_rpm: cmd,
                measured_rpm: Some(m),
                ..rb(0.0, 0.0)
            }
        });
        let (t, v) = got.expect("the engine going up does not trip");
        assert_eq!(v.actuator, Actuator::Engine);
        assert!(t < 2.5, "{t}");
        let mut c = checker();
        let got = run_tecu(&mut c, 1000, |t| {
            if t < 1.0 {
                tecu_rb(1.2, 1.2, 0)
            } else {
                // Asked for 0.5 m/s; speeds up at 0.2 m/s^2 instead.
                tecu_rb(0.5, (1.2 + 0.2 * (t - 1.0)).min(2.0), 0)
            }
        });
        let (t, v) = got.expect("the tractor ECU speeding up does not trip");
        assert_eq!(v.actuator, Actuator::TractorEcuSpeed);
        assert!(t < 6.0, "{t}");
    }

    /// `reset` restarts the references and the sustain timers: a violation that had run for
    /// most of its sustain before the reset trips only a whole sustain after it.
    #[test]
    fn reset_restarts_every_reference_and_timer() {
        let stuck = |t: f64| rb((0.5 * t).min(0.3), 0.0);
        let (t_trip, _) = run(&mut checker(), 500, stuck).unwrap();
        let mut c = checker();
        let reset_at = t_trip - 0.1;
        let mut tripped = None;
        for k in 0..500 {
            let t = k as f64 * DT;
            if (t - reset_at).abs() < DT / 2.0 {
                c.reset();
            }
            if let Some(v) = c.check(t, DT, &stuck(t)) {
                tripped = Some((t, v));
                break;
            }
        }
        let (t, v) = tripped.unwrap();
        assert_eq!(v.actuator, Actuator::Steering);
        assert!(
            t > reset_at + c.config().sustain_s,
            "{t} vs reset at {reset_at}"
        );
    }

    #[test]
    fn config_is_the_one_given() {
        let cfg = PlausibilityConfig {
            latency_s: 0.25,
            sustain_s: 0.75,
            ..PlausibilityConfig::default()
        };
        let c = ActuatorPlausibility::new(cfg, &TractorProfile::default_profile().unwrap());
        assert_eq!(c.config(), cfg);
    }

    /// The governor's grid: non-finite requests are idle, others round to the 100 rpm grid
    /// within [idle, rated].
    #[test]
    fn quantise_puts_requests_on_the_grid() {
        let c = checker();
        let p = TractorProfile::default_profile().unwrap().engine;
        for (req, want) in [
            (f64::NAN, p.idle_rpm),
            (f64::INFINITY, p.idle_rpm),
            (f64::NEG_INFINITY, p.idle_rpm),
            (p.idle_rpm + 0.49 * p.step_rpm, p.idle_rpm),
            (p.idle_rpm + 0.51 * p.step_rpm, p.idle_rpm + p.step_rpm),
            (p.rated_rpm + 10.0 * p.step_rpm, p.rated_rpm),
            (0.0, p.idle_rpm),
        ] {
            assert_eq!(c.quantise(req), want, "{req}");
        }
    }

    /// A profile without a steering lag (allowed: lag_s >= 0) keeps a finite reference: an
    /// actuator at the rate limit passes a step from standstill, and a stuck one trips.
    #[test]
    fn a_steering_profile_without_lag_keeps_its_reference() {
        let mut profile = TractorProfile::default_profile().unwrap();
        profile.steering.lag_s = 0.0;
        let mut plant = plant_like::Steering::new(profile.steering, profile.wheelbase_m());
        let mut c = ActuatorPlausibility::new(PlausibilityConfig::default(), &profile);
        // Straight for 1 s (target = angle), then a step to 0.2 1/m; every period is judged
        // twice, the second time with dt = 0 (a repeated time stamp), which must not lose
        // the reference either.
        let cmd = |t: f64| if t < 1.0 { 0.0 } else { 0.2 };
        for k in 0..600 {
            let t = k as f64 * DT;
            plant.step_rate_limited(cmd(t), DT);
            let r = rb(cmd(t), plant.kappa());
            assert_eq!(c.check(t, DT, &r), None, "at {t}");
            assert_eq!(c.check(t, 0.0, &r), None, "at {t}, dt 0");
        }
        let mut c = ActuatorPlausibility::new(PlausibilityConfig::default(), &profile);
        let (_, v) = run(&mut c, 600, |t| rb(cmd(t), 0.0)).unwrap();
        assert_eq!(v.actuator, Actuator::Steering);
    }

    /// An independent exact steering actuator (as plant-vcan's, which the library may not use).
    mod plant_like {
        use dbc::profile::SteeringParams;

        pub struct Steering {
            p: SteeringParams,
            l: f64,
            a: f64,
        }

        impl Steering {
            pub fn new(p: SteeringParams, l: f64) -> Self {
                Self { p, l, a: 0.0 }
            }

            pub fn step(&mut self, kappa: f64, dt: f64) {
                let target = (self.l * kappa)
                    .atan()
                    .clamp(-self.p.max_angle_rad, self.p.max_angle_rad);
                // Fine sub-steps approximate the exact solution.
                let h = dt / 100.0;
                for _ in 0..100 {
                    let r = ((target - self.a) / self.p.lag_s)
                        .clamp(-self.p.max_rate_rad_s, self.p.max_rate_rad_s);
                    self.a += r * h;
                }
            }

            pub fn kappa(&self) -> f64 {
                self.a.tan() / self.l
            }

            /// One step at the rate limit alone (a profile without lag).
            pub fn step_rate_limited(&mut self, kappa: f64, dt: f64) {
                let target = (self.l * kappa)
                    .atan()
                    .clamp(-self.p.max_angle_rad, self.p.max_angle_rad);
                let max = self.p.max_rate_rad_s * dt;
                self.a += (target - self.a).clamp(-max, max);
            }

            /// The wheels at the commanded curvature at once (within the angle limit).
            pub fn set(&mut self, kappa: f64) {
                self.a = (self.l * kappa)
                    .atan()
                    .clamp(-self.p.max_angle_rad, self.p.max_angle_rad);
            }
        }
    }

    /// A tractor ECU answer: MSSC setpoint `cmd`, MSS speed `m`, exit code `code`; engine and
    /// gear not checked (the TECU's choice), SPN 1483 names the TECU.
    fn tecu_rb(cmd: f64, m: f64, code: u8) -> (ReadBack, TecuReadBack) {
        let r = ReadBack {
            measured_rpm: None,
            measured_gear: None,
            engine_controller: Some(0xF0),
            our_address: Some(0xF0),
            ..rb(0.0, 0.0)
        };
        let x = TecuReadBack {
            commanded_speed_mps: cmd,
            machine_speed_mps: Some(m),
            machine_speed_exit_code: Some(code),
            machine_speed_seen_s: None,
        };
        (r, x)
    }

    fn run_tecu(
        c: &mut ActuatorPlausibility,
        steps: usize,
        mut f: impl FnMut(f64) -> (ReadBack, TecuReadBack),
    ) -> Option<(f64, Violation)> {
        for k in 0..steps {
            let t = k as f64 * DT;
            let (r, x) = f(t);
            if let Some(v) = c.check_with_tecu(t, DT, &r, Some(&x)) {
                return Some((t, v));
            }
        }
        None
    }

    #[test]
    fn a_tractor_ecu_that_follows_mssc_with_lag_and_shift_dips_never_trips() {
        let mut c = checker();
        let mut v: f64 = 0.5;
        let got = run_tecu(&mut c, 3000, |t| {
            let cmd = if (5.0..15.0).contains(&t) { 1.2 } else { 0.6 };
            // First-order lag 0.4 s, and a 0.5 s shift dip at 6 s into neutral.
            let target = if (6.0..6.5).contains(&t) { 0.0 } else { cmd };
            v += (target - v) * DT / 0.4;
            tecu_rb(cmd, v, 0)
        });
        assert_eq!(got, None);
    }

    #[test]
    fn a_stuck_or_refusing_tractor_ecu_trips_and_says_why() {
        let mut c = checker();
        // Stuck at 0.5 m/s while 1.2 m/s is commanded: the slow reference (0.1 m/s^2) leaves
        // 0.5 + 0.3 after 3 s, the 0.1 s latency later the envelope, then the 1.5 s hold
        // (shift time + gear margin): 4.6 s.
        let got = run_tecu(&mut c, 1000, |_| tecu_rb(1.2, 0.5, 0)).unwrap();
        assert_eq!(got.1.actuator, Actuator::TractorEcuSpeed);
        assert!((got.0 - 4.6).abs() < 0.03, "{got:?}");
        assert!(
            got.1.to_string().contains("does not follow MSSC"),
            "{}",
            got.1
        );
        // Remote command timeout (5) reported while engaged.
        let mut c = checker();
        let got = run_tecu(&mut c, 100, |_| tecu_rb(1.0, 1.0, 5)).unwrap();
        assert_eq!(got.1.actuator, Actuator::TractorEcuRefuses);
        assert!((got.0 - 0.31).abs() < 1e-9, "{got:?}");
        // SPN 1483 naming someone other than the tractor ECU.
        let mut c = checker();
        let got = run_tecu(&mut c, 100, |_| {
            let (r, x) = tecu_rb(1.0, 1.0, 0);
            let r = ReadBack {
                engine_controller: Some(0x80),
                ..r
            };
            (r, x)
        })
        .unwrap();
        assert_eq!(got.1.actuator, Actuator::EngineController);
        assert!(got.1.to_string().contains("not 0xF0"), "{}", got.1);
    }
}
