//! Injected faults for the plant's outgoing frames (scenario flags): frame loss, extra delay,
//! a frozen sensor, GNSS noise and jumps, an ECU that stops; and actuators that disobey:
//! stuck steering, steering in manual mode, an operator who grabs the wheel, an engine held by
//! another controller, a transmission that refuses gears. All randomness is seeded.

use crate::error::PlantError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Which ECU of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EcuRole {
    /// Engine (EEC1).
    Engine,
    /// Transmission (ETC2, wheel-based speed).
    Transmission,
    /// Steering controller (guidance machine info).
    Steering,
    /// GNSS (position, COG/SOG, heading, ground-based speed).
    Gnss,
    /// ISOBUS tractor ECU (Machine Selected Speed).
    #[serde(rename = "tecu")]
    TractorEcu,
}

impl std::str::FromStr for EcuRole {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "engine" => Ok(Self::Engine),
            "transmission" => Ok(Self::Transmission),
            "steering" => Ok(Self::Steering),
            "gnss" => Ok(Self::Gnss),
            "tecu" => Ok(Self::TractorEcu),
            other => Err(format!(
                "unknown ECU {other:?} (engine, transmission, steering, gnss, tecu)"
            )),
        }
    }
}

/// Fault settings; the default injects nothing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct FaultConfig {
    /// Fraction of outgoing feedback frames dropped, 0..1.
    pub drop_fraction: f64,
    /// Extra delay of every outgoing feedback frame, s.
    pub extra_delay_s: f64,
    /// GNSS position frozen from this time on, s.
    pub freeze_gnss_at_s: Option<f64>,
    /// Gaussian GNSS position noise (1 sigma, per axis), m.
    pub gnss_noise_m: f64,
    /// A GNSS jump: from `gnss_jump_at_s` on, the position is offset east by `gnss_jump_m`.
    pub gnss_jump_at_s: Option<f64>,
    /// Size of the jump, m.
    pub gnss_jump_m: f64,
    /// This ECU stops sending at `stop_ecu_at_s`.
    pub stop_ecu: Option<EcuRole>,
    /// When the ECU stops, s.
    pub stop_ecu_at_s: f64,
    /// RNG seed.
    pub seed: u64,
    /// Stuck steering: from this time on the wheel angle stays where it is (the estimated
    /// curvature freezes), whatever the guidance command says, s.
    pub stuck_steering_at_s: Option<f64>,
    /// Steering in manual mode from this time on: guidance commands ignored, AGMI readiness
    /// "not ready" (SPN 5242), s.
    pub manual_steering_at_s: Option<f64>,
    /// The operator grabs the wheel at this time: AGMI steering input active (SPN 5241), exit
    /// reason 3 "operator override" (SPN 5725), reset requested (SPN 5240); the wheel goes
    /// where the operator turns it (held), s.
    pub operator_grabs_at_s: Option<f64>,
    /// ... and lets go at this time (AGMI clear again, guidance commands obeyed), s.
    pub operator_releases_at_s: Option<f64>,
    /// From this time on another controller holds the engine: TSC1 ignored, engine speed held,
    /// EEC1 SPN 1483 names `ENGINE_HELD_BY`, s.
    pub engine_held_at_s: Option<f64>,
    /// From this time on the transmission refuses gear changes (neutral still engages), s.
    pub gear_refused_at_s: Option<f64>,
    /// The steering actuator's speed against the profile's: rate limit x factor, lag / factor
    /// (0.5: twice as slow; `None`: the profile's).
    pub steering_speed_factor: Option<f64>,
    /// The wheels take the commanded angle at once (a steering ECU faster than the profile;
    /// with `extra_delay_s`, reported that much later).
    pub steering_follows_at_once: bool,
    /// From this time on the wheels stay where they are while AGMI reports the commanded
    /// curvature (stuck wheels, a wrong report: the motion cross-check's fault), s.
    pub wheels_stuck_reporting_command_at_s: Option<f64>,
}

/// The source address of the other controller that holds the engine in the
/// `engine_held_at_s` fault (0x27: an implement ECU, any address but the gateway's).
pub const ENGINE_HELD_BY: u8 = 0x27;

impl FaultConfig {
    /// Checks every setting.
    ///
    /// # Errors
    /// [`PlantError::FaultOutOfRange`] for a drop fraction outside 0..=1, a negative or
    /// non-finite delay, noise or stop time, or a non-finite freeze/jump time or jump size.
    pub fn validate(&self) -> Result<(), PlantError> {
        let bad = |what, value, range| Err(PlantError::FaultOutOfRange { what, value, range });
        if !(0.0..=1.0).contains(&self.drop_fraction) {
            return bad("drop fraction", self.drop_fraction, "0..=1");
        }
        for (what, v) in [
            ("extra delay, s", self.extra_delay_s),
            ("GNSS noise, m", self.gnss_noise_m),
            ("ECU stop time, s", self.stop_ecu_at_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(what, v, "finite, >= 0");
            }
        }
        for (what, v) in [
            ("GNSS freeze time, s", self.freeze_gnss_at_s.unwrap_or(0.0)),
            ("GNSS jump time, s", self.gnss_jump_at_s.unwrap_or(0.0)),
            ("GNSS jump, m", self.gnss_jump_m),
            (
                "stuck steering time, s",
                self.stuck_steering_at_s.unwrap_or(0.0),
            ),
            (
                "manual steering time, s",
                self.manual_steering_at_s.unwrap_or(0.0),
            ),
            (
                "operator grab time, s",
                self.operator_grabs_at_s.unwrap_or(0.0),
            ),
            (
                "operator release time, s",
                self.operator_releases_at_s.unwrap_or(0.0),
            ),
            ("engine held time, s", self.engine_held_at_s.unwrap_or(0.0)),
            (
                "gear refused time, s",
                self.gear_refused_at_s.unwrap_or(0.0),
            ),
            (
                "stuck wheels (reporting the command) time, s",
                self.wheels_stuck_reporting_command_at_s.unwrap_or(0.0),
            ),
        ] {
            if !v.is_finite() {
                return bad(what, v, "finite");
            }
        }
        if let Some(f) = self.steering_speed_factor
            && !(f.is_finite() && (0.01..=100.0).contains(&f))
        {
            return bad("steering speed factor", f, "0.01..=100");
        }
        Ok(())
    }
}

/// Seeded fault state.
#[derive(Debug, Clone)]
pub struct Faults {
    /// Settings.
    pub cfg: FaultConfig,
    rng: ChaCha8Rng,
    /// Frames dropped.
    pub dropped: u64,
}

impl Faults {
    /// New fault state.
    pub fn new(cfg: FaultConfig) -> Self {
        Self {
            cfg,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed),
            dropped: 0,
        }
    }

    /// Whether to drop the next frame.
    pub fn drop_frame(&mut self) -> bool {
        if self.cfg.drop_fraction <= 0.0 {
            return false;
        }
        let d = self.rng.random::<f64>() < self.cfg.drop_fraction;
        if d {
            self.dropped += 1;
        }
        d
    }

    /// One standard-normal sample (Box-Muller).
    pub fn gauss(&mut self) -> f64 {
        let u1: f64 = self.rng.random::<f64>().max(1e-12);
        let u2: f64 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    /// Whether the operator holds the wheel at `t`.
    pub fn operator_holds(&self, t: f64) -> bool {
        self.cfg.operator_grabs_at_s.is_some_and(|a| t >= a)
            && self.cfg.operator_releases_at_s.is_none_or(|r| t < r)
    }

    /// Whether the wheels stay put while AGMI reports the commanded curvature at `t`.
    pub fn wheels_stuck_reporting_command(&self, t: f64) -> bool {
        self.cfg
            .wheels_stuck_reporting_command_at_s
            .is_some_and(|a| t >= a)
    }

    /// Whether the steering ignores guidance commands at `t` (stuck, manual or operator).
    pub fn steering_ignores_commands(&self, t: f64) -> bool {
        let from = |o: Option<f64>| o.is_some_and(|a| t >= a);
        self.wheels_stuck_reporting_command(t)
            || from(self.cfg.stuck_steering_at_s)
            || from(self.cfg.manual_steering_at_s)
            || self.operator_holds(t)
    }

    /// Whether another controller holds the engine at `t`.
    pub fn engine_held(&self, t: f64) -> bool {
        self.cfg.engine_held_at_s.is_some_and(|a| t >= a)
    }

    /// Whether the transmission refuses gear changes at `t`.
    pub fn gear_refused(&self, t: f64) -> bool {
        self.cfg.gear_refused_at_s.is_some_and(|a| t >= a)
    }

    /// Whether `role` has stopped at `t`.
    pub fn stopped(&self, role: EcuRole, t: f64) -> bool {
        self.cfg.stop_ecu == Some(role) && t >= self.cfg.stop_ecu_at_s
    }
}
