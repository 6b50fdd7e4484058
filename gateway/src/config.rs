//! Gateway configuration: a TOML file (serde) with documented defaults; flags override it.

use crate::control::{GotoConfig, MasterPredictorConfig, PdFollowGains, SlidingModeGains};
use crate::error::GatewayError;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Which FOLLOW controller runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum FollowLaw {
    /// Sliding mode, Eqs. 5-13 (the paper's controller).
    #[default]
    Smc,
    /// PD baseline, Eqs. 29-30.
    Pd,
}

/// The J1939 addresses of the tractor's ECUs whose frames the gateway trusts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EcuAddresses {
    /// Engine (TSC1 to it, EEC1 from it).
    pub engine: u8,
    /// Transmission (TC1 to it; ETC2 and wheel-based speed from it).
    pub transmission: u8,
    /// Steering controller (guidance command to it; machine info from it).
    pub steering: u8,
    /// GNSS receiver (position, COG/SOG, heading, ground-based speed).
    pub gnss: u8,
}

impl Default for EcuAddresses {
    fn default() -> Self {
        Self {
            engine: 0x00,
            transmission: 0x03,
            steering: 0x13,
            gnss: 0x1C,
        }
    }
}

/// The gateway's own J1939 identity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Identity {
    /// Preferred source address (0x80 = 128).
    pub preferred_address: u8,
    /// NAME identity number (21 bits).
    pub identity_number: u32,
    /// NAME manufacturer code (11 bits).
    pub manufacturer_code: u16,
    /// NAME function (8 bits); 0x83 is not standardised here, 130 = "guidance" class in our bench.
    pub function: u8,
    /// NAME arbitrary-address capable.
    pub arbitrary_address_capable: bool,
}

impl Default for Identity {
    fn default() -> Self {
        Self {
            preferred_address: 0x80,
            identity_number: 0x1_2345,
            manufacturer_code: 0x7FF,
            function: 130,
            arbitrary_address_capable: true,
        }
    }
}

/// Safety limits and timeouts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
    /// Disengage when the master's newest status is older than this, s (two missed 2 Hz updates).
    pub master_timeout_s: f64,
    /// Disengage when a feedback message is older than this many of its periods.
    pub feedback_periods: f64,
    /// Largest commanded curvature rate, 1/m per s.
    pub curvature_rate_per_m_s: f64,
    /// Largest engine-speed request change, rpm per s.
    pub rpm_rate_per_s: f64,
    /// Wheels turning faster than this with the GNSS position frozen is a fault, m/s.
    pub frozen_gnss_speed_mps: f64,
    /// Over this long, s ...
    pub frozen_gnss_window_s: f64,
    /// ... the position must move at least this far, m.
    pub frozen_gnss_min_move_m: f64,
    /// A GNSS fix further than this from the dead-reckoned position is rejected, m.
    pub gnss_jump_m: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        Self {
            master_timeout_s: 1.0,
            feedback_periods: 3.0,
            curvature_rate_per_m_s: 0.5,
            rpm_rate_per_s: 2000.0,
            frozen_gnss_speed_mps: 0.3,
            frozen_gnss_window_s: 1.0,
            frozen_gnss_min_move_m: 0.05,
            gnss_jump_m: 5.0,
        }
    }
}

/// The field's origin for the local tangent plane (X east, Y north).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FieldOrigin {
    /// Latitude, deg.
    pub lat_deg: f64,
    /// Longitude, deg.
    pub lon_deg: f64,
}

impl Default for FieldOrigin {
    fn default() -> Self {
        // A field of Hokkaido University's farm, Sapporo (the seed paper's group).
        Self {
            lat_deg: 43.0731,
            lon_deg: 141.3375,
        }
    }
}

/// FOLLOW settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct FollowConfig {
    /// Which control law.
    pub law: FollowLaw,
    /// Sliding-mode gains.
    pub smc: SlidingModeGains,
    /// PD gains.
    pub pd: PdFollowGains,
}

/// Everything the slave controller needs besides the tractor profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GatewayConfig {
    /// Own identity.
    pub identity: Identity,
    /// Trusted ECU addresses.
    pub ecus: EcuAddresses,
    /// Safety limits.
    pub safety: SafetyConfig,
    /// Field origin.
    pub origin: FieldOrigin,
    /// Control period, s (TSC1 goes out every period: 10 ms, J1939-71).
    pub control_period_s: f64,
    /// Link latency assumed when predicting the master, s (0.1 s in the paper).
    pub link_latency_s: f64,
    /// GOTO settings.
    pub goto: GotoConfig,
    /// FOLLOW settings.
    pub follow: FollowConfig,
    /// Master predictor settings.
    pub predictor: MasterPredictorConfig,
    /// Transmit confirmation (own-frame echo) settings.
    pub transmit: crate::transmit_confirmation::TransmitConfig,
    /// Actuator plausibility settings.
    pub plausibility: crate::actuator_plausibility::PlausibilityConfig,
    /// Operator override settings.
    pub operator: crate::operator_override::OperatorConfig,
}

impl Default for GatewayConfig {
    fn default() -> Self {
        Self {
            identity: Identity::default(),
            ecus: EcuAddresses::default(),
            safety: SafetyConfig::default(),
            origin: FieldOrigin::default(),
            control_period_s: 0.01,
            link_latency_s: 0.1,
            goto: GotoConfig::default(),
            follow: FollowConfig::default(),
            predictor: MasterPredictorConfig::default(),
            transmit: Default::default(),
            plausibility: Default::default(),
            operator: Default::default(),
        }
    }
}

impl GatewayConfig {
    /// Parse TOML text.
    pub fn from_toml_str(text: &str) -> Result<Self, GatewayError> {
        let c: Self = toml::from_str(text).map_err(|e| GatewayError::ConfigFile {
            path: "<text>".into(),
            detail: e.to_string(),
        })?;
        c.validate()?;
        Ok(c)
    }

    /// Load a TOML file.
    pub fn load(path: &Path) -> Result<Self, GatewayError> {
        let text = std::fs::read_to_string(path).map_err(|e| GatewayError::ConfigFile {
            path: path.display().to_string(),
            detail: e.to_string(),
        })?;
        toml::from_str::<Self>(&text)
            .map_err(|e| GatewayError::ConfigFile {
                path: path.display().to_string(),
                detail: e.to_string(),
            })
            .and_then(|c| c.validate().map(|()| c))
    }

    /// Reject values that make no sense.
    pub fn validate(&self) -> Result<(), GatewayError> {
        let pos = |field: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(GatewayError::Config {
                    field,
                    value: v.to_string(),
                    why: "must be a positive number",
                })
            }
        };
        pos("control_period_s", self.control_period_s)?;
        pos("safety.master_timeout_s", self.safety.master_timeout_s)?;
        pos("safety.feedback_periods", self.safety.feedback_periods)?;
        pos(
            "safety.curvature_rate_per_m_s",
            self.safety.curvature_rate_per_m_s,
        )?;
        pos("safety.rpm_rate_per_s", self.safety.rpm_rate_per_s)?;
        pos("safety.gnss_jump_m", self.safety.gnss_jump_m)?;
        if !(self.link_latency_s.is_finite() && self.link_latency_s >= 0.0) {
            return Err(GatewayError::Config {
                field: "link_latency_s",
                value: self.link_latency_s.to_string(),
                why: "must be >= 0",
            });
        }
        if self.identity.preferred_address > 253 {
            return Err(GatewayError::Config {
                field: "identity.preferred_address",
                value: self.identity.preferred_address.to_string(),
                why: "J1939 addresses are 0..=253",
            });
        }
        self.goto.validate()?;
        pos("transmit.echo_timeout_s", self.transmit.echo_timeout_s)?;
        pos(
            "transmit.max_lost_in_row",
            f64::from(self.transmit.max_lost_in_row),
        )?;
        let p = &self.plausibility;
        for (field, v) in [
            ("plausibility.delay_window_s", p.delay_window_s),
            ("plausibility.sustain_s", p.sustain_s),
            (
                "plausibility.curvature_tolerance_per_m",
                p.curvature_tolerance_per_m,
            ),
            ("plausibility.rpm_tolerance", p.rpm_tolerance),
            ("plausibility.gear_margin_s", p.gear_margin_s),
            ("plausibility.controller_grace_s", p.controller_grace_s),
        ] {
            pos(field, v)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod example_file {
    /// gateway/examples/tractor-gateway.toml, which `gateway --print-default-config` prints.
    const EXAMPLE: &str = include_str!("../examples/tractor-gateway.toml");

    #[test]
    fn the_example_configuration_loads_and_equals_the_defaults() {
        let c = super::GatewayConfig::from_toml_str(EXAMPLE).unwrap();
        assert_eq!(c, super::GatewayConfig::default());
    }

    #[test]
    fn the_example_configuration_names_every_key() {
        // Key for key and value for value: a key added to the code without its line in the
        // example (or a default changed in one place only) fails here.
        let example: toml::Table = toml::from_str(EXAMPLE).unwrap();
        let defaults = toml::Table::try_from(super::GatewayConfig::default()).unwrap();
        assert_eq!(example, defaults);
    }

    #[test]
    fn the_example_file_loads_from_disk_as_gateway_config_does() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/tractor-gateway.toml");
        assert_eq!(
            super::GatewayConfig::load(&path).unwrap(),
            super::GatewayConfig::default()
        );
    }
}
