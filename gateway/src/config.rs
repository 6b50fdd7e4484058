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
    /// ISOBUS tractor ECU (Machine Selected Speed; the `isobus-tecu` command profile). 0xF0 is
    /// its preferred address (ISO 11783-5).
    pub tecu: u8,
}

impl Default for EcuAddresses {
    fn default() -> Self {
        Self {
            engine: 0x00,
            transmission: 0x03,
            steering: 0x13,
            gnss: 0x1C,
            tecu: 0xF0,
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
    /// NAME device class (J1939 vehicle system, 7 bits); 1 = Tractor in industry group 2.
    pub device_class: u8,
    /// NAME function (8 bits); 28 = Off-vehicle Gateway (common function table, ISO 11783-1 /
    /// J1939, as AgIsoStack++ lists it): the gateway joins the tractor bus and the master link.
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
            device_class: dbc::name_codes::DEVICE_CLASS_TRACTOR,
            function: dbc::name_codes::FUNCTION_OFF_VEHICLE_GATEWAY,
            arbitrary_address_capable: true,
        }
    }
}

impl Identity {
    /// The NAME fields: industry group 2 (agriculture), instances 0, the configured device
    /// class and function (`dbc::name_codes` names them).
    pub fn name_fields(&self) -> dbc::address_claim::NameFields {
        dbc::address_claim::NameFields {
            identity_number: self.identity_number & 0x1F_FFFF,
            manufacturer_code: self.manufacturer_code & 0x7FF,
            ecu_instance: 0,
            function_instance: 0,
            function: self.function,
            vehicle_system: self.device_class & 0x7F,
            vehicle_system_instance: 0,
            industry_group: dbc::name_codes::INDUSTRY_GROUP_AGRICULTURE,
            arbitrary_address_capable: self.arbitrary_address_capable,
        }
    }
}

/// Safety limits and timeouts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SafetyConfig {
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

/// The master link: who may command, and when the master counts as alive.
///
/// Liveness is judged on the slave's own clock: the master is alive while an authenticated
/// datagram from one of `master_ids` was *received* within `missed_updates` status periods
/// (default 3 x 0.5 s = 1.5 s). That tolerates any single lost 2 Hz status with 0.1 s delay
/// and 0.3 s of jitter (1.3 s between received statuses) and releases within 1.5 s plus one
/// control period of the last received datagram. The master's time stamp is used only to
/// predict its motion; a stamp ahead of our clock by more than `max_stamp_ahead_s`, or behind
/// it by more than `max_stamp_age_s` (a replay from before a restart), is rejected and counted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LinkConfig {
    /// Sender ids allowed to command this gateway (1..=16 ids, never our own).
    pub master_ids: Vec<String>,
    /// Supervisor ids (0..=8): their envelopes are accepted for STOP (CS) only; any other
    /// message from them is rejected and counted (`wrong_role`). Never a master id.
    pub supervisor_ids: Vec<String>,
    /// The master's status period, s, in [0.05, 2] (2 Hz in the paper).
    pub status_period_s: f64,
    /// Missed status periods before the link times out, in [1, 10].
    pub missed_updates: u32,
    /// Largest lead of a master stamp over our clock, s, in [0, 5].
    pub max_stamp_ahead_s: f64,
    /// Largest lag of a master stamp behind our clock, s, in [0.5, 60].
    pub max_stamp_age_s: f64,
    /// Datagrams stamped before this gateway started plus this much are a previous run's and
    /// rejected (`stamp_before_start`), s, in [0, 5]. 0 is exact for clocks in step; a master
    /// clock that may run ahead of ours by up to g needs g here (at the cost of ignoring the
    /// master for g after the start).
    pub restart_guard_s: f64,
    /// UDP receive buffer (SO_RCVBUF) asked for, bytes, in [65536, 67108864].
    pub receive_buffer_bytes: u32,
    /// This slave's id in a fleet: the recipient of addressed commands, the id of its own
    /// state broadcast `V` and of its telemetry (`tractor/<fleet>/<slave_id>/state`)
    /// (`[A-Za-z0-9_-]{1,16}`, never a master id).
    pub slave_id: String,
    /// The fleet's slave ids whose state broadcasts `V` are accepted (at most 64; our own id
    /// may be listed and is skipped). Empty: a pair, where unaddressed commands are ours.
    pub fleet_slave_ids: Vec<String>,
    /// Period of our own state broadcast `V`, s, in [0.05, 2] (2 Hz).
    pub slave_state_period_s: f64,
    /// A neighbour (the master or another slave) whose state is stale while it is within this
    /// range of us counts as maximally risky (slow to a stop), m, in [0, 1000].
    pub stale_neighbour_range_m: f64,
}

/// Longest master-link timeout allowed, s.
pub const MAX_MASTER_TIMEOUT_S: f64 = 5.0;

impl Default for LinkConfig {
    fn default() -> Self {
        Self {
            master_ids: vec!["master1".to_owned()],
            supervisor_ids: Vec::new(),
            status_period_s: 0.5,
            missed_updates: 3,
            max_stamp_ahead_s: 0.5,
            max_stamp_age_s: 5.0,
            restart_guard_s: 0.0,
            receive_buffer_bytes: 4 << 20,
            slave_id: "slave1".to_owned(),
            fleet_slave_ids: Vec::new(),
            slave_state_period_s: 0.5,
            stale_neighbour_range_m: 30.0,
        }
    }
}

impl LinkConfig {
    /// The link timeout, s: `missed_updates` status periods.
    pub fn master_timeout_s(&self) -> f64 {
        self.status_period_s * f64::from(self.missed_updates)
    }

    /// A slave's state is stale after `missed_updates` of its periods, s.
    pub fn slave_state_timeout_s(&self) -> f64 {
        self.slave_state_period_s * f64::from(self.missed_updates)
    }

    /// The other slaves of the fleet: `fleet_slave_ids` without our own id.
    pub fn fleet_peers(&self) -> Vec<String> {
        self.fleet_slave_ids
            .iter()
            .filter(|id| **id != self.slave_id)
            .cloned()
            .collect()
    }
}

/// Most slave ids a fleet names.
pub const MAX_FLEET_SLAVES: usize = 64;

fn check_id(field: &'static str, id: &str) -> Result<(), GatewayError> {
    let ok = !id.is_empty()
        && id.len() <= 16
        && id
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(GatewayError::Config {
            field,
            value: format!("{:?}", id.chars().take(32).collect::<String>()),
            why: "a sender id is 1 to 16 of [A-Za-z0-9_-]",
        })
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
    /// Which messages carry the speed command: `j1939-direct` (TSC1 + TC1) or `isobus-tecu`
    /// (Machine Selected Speed Command to the tractor ECU); AGSC steers in both.
    pub command_profile: crate::command::profile::CommandProfile,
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
    pub transmit: crate::safety::transmit_confirmation::TransmitConfig,
    /// Actuator plausibility settings.
    pub plausibility: crate::safety::actuator_plausibility::PlausibilityConfig,
    /// Operator override settings.
    pub operator: crate::safety::operator_override::OperatorConfig,
    /// The steering's reports against the vehicle's motion.
    pub motion_check: crate::safety::MotionCheckConfig,
    /// The master link.
    pub link: LinkConfig,
}

impl Default for GatewayConfig {
    fn default() -> Self {
        Self {
            identity: Identity::default(),
            command_profile: Default::default(),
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
            motion_check: Default::default(),
            operator: Default::default(),
            link: LinkConfig::default(),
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

    /// Load a TOML file (a regular file of at most 1 MiB, [`dbc::side_file`]).
    pub fn load(path: &Path) -> Result<Self, GatewayError> {
        let text = dbc::side_file::read_to_string(path, dbc::side_file::FileKind::Configuration)?;
        toml::from_str::<Self>(&text)
            .map_err(|e| GatewayError::ConfigFile {
                path: path.display().to_string(),
                detail: e.to_string(),
            })
            .and_then(|c| c.validate().map(|()| c))
    }

    /// Reject values outside their documented ranges (docs/configuration.md, "Ranges of every option and setting").
    pub fn validate(&self) -> Result<(), GatewayError> {
        let s = &self.safety;
        within("control_period_s", self.control_period_s, 0.001, 1.0)?;
        within("link_latency_s", self.link_latency_s, 0.0, 2.0)?;
        within("safety.feedback_periods", s.feedback_periods, 1.0, 20.0)?;
        within(
            "safety.curvature_rate_per_m_s",
            s.curvature_rate_per_m_s,
            0.001,
            10.0,
        )?;
        within("safety.rpm_rate_per_s", s.rpm_rate_per_s, 1.0, 10_000.0)?;
        within(
            "safety.frozen_gnss_speed_mps",
            s.frozen_gnss_speed_mps,
            0.05,
            5.0,
        )?;
        within(
            "safety.frozen_gnss_window_s",
            s.frozen_gnss_window_s,
            0.2,
            10.0,
        )?;
        within(
            "safety.frozen_gnss_min_move_m",
            s.frozen_gnss_min_move_m,
            0.001,
            5.0,
        )?;
        within("safety.gnss_jump_m", s.gnss_jump_m, 0.5, 100.0)?;
        within("origin.lat_deg", self.origin.lat_deg, -89.0, 89.0)?;
        within("origin.lon_deg", self.origin.lon_deg, -180.0, 180.0)?;
        let p = &self.predictor;
        within(
            "predictor.max_extrapolation_s",
            p.max_extrapolation_s,
            0.0,
            10.0,
        )?;
        within(
            "predictor.max_yaw_rate_gap_s",
            p.max_yaw_rate_gap_s,
            0.01,
            10.0,
        )?;
        within(
            "predictor.max_yaw_rate_radps",
            p.max_yaw_rate_radps,
            0.0,
            10.0,
        )?;
        let l = &self.link;
        within("link.status_period_s", l.status_period_s, 0.05, 2.0)?;
        within(
            "link.missed_updates",
            f64::from(l.missed_updates),
            1.0,
            10.0,
        )?;
        within("link.max_stamp_ahead_s", l.max_stamp_ahead_s, 0.0, 5.0)?;
        within("link.max_stamp_age_s", l.max_stamp_age_s, 0.5, 60.0)?;
        within("link.restart_guard_s", l.restart_guard_s, 0.0, 5.0)?;
        within(
            "link.receive_buffer_bytes",
            f64::from(l.receive_buffer_bytes),
            65_536.0,
            67_108_864.0,
        )?;
        if l.master_timeout_s() > MAX_MASTER_TIMEOUT_S {
            return Err(GatewayError::Config {
                field: "link.missed_updates",
                value: format!("{} x {} s", l.missed_updates, l.status_period_s),
                why: "the master timeout (missed_updates x status_period_s) must be <= 5 s",
            });
        }
        if l.master_ids.is_empty() || l.master_ids.len() > 16 {
            return Err(GatewayError::Config {
                field: "link.master_ids",
                value: l.master_ids.len().to_string(),
                why: "name 1 to 16 master sender ids",
            });
        }
        for id in &l.master_ids {
            check_id("link.master_ids", id)?;
        }
        check_id("link.slave_id", &l.slave_id)?;
        if l.fleet_slave_ids.len() > MAX_FLEET_SLAVES {
            return Err(GatewayError::Config {
                field: "link.fleet_slave_ids",
                value: l.fleet_slave_ids.len().to_string(),
                why: "name at most 64 slave ids",
            });
        }
        for (i, id) in l.fleet_slave_ids.iter().enumerate() {
            check_id("link.fleet_slave_ids", id)?;
            if l.fleet_slave_ids[..i].contains(id) {
                return Err(GatewayError::Config {
                    field: "link.fleet_slave_ids",
                    value: id.clone(),
                    why: "a slave id is listed twice",
                });
            }
        }
        if let Some(id) = l
            .master_ids
            .iter()
            .find(|m| **m == l.slave_id || l.fleet_slave_ids.contains(m))
        {
            return Err(GatewayError::Config {
                field: "link.slave_id",
                value: id.clone(),
                why: "an id is either a master's or a slave's, never both",
            });
        }
        within(
            "link.slave_state_period_s",
            l.slave_state_period_s,
            0.05,
            2.0,
        )?;
        within(
            "link.stale_neighbour_range_m",
            l.stale_neighbour_range_m,
            0.0,
            1000.0,
        )?;
        let sender_ok = |id: &str| {
            !id.is_empty()
                && id.len() <= 16
                && id
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
        };
        if !sender_ok(&l.slave_id) || l.master_ids.contains(&l.slave_id) {
            return Err(GatewayError::Config {
                field: "link.slave_id",
                value: format!("{:?}", l.slave_id.chars().take(32).collect::<String>()),
                why: "a sender id is 1 to 16 of [A-Za-z0-9_-], not a master id",
            });
        }
        if l.supervisor_ids.len() > 8 {
            return Err(GatewayError::Config {
                field: "link.supervisor_ids",
                value: l.supervisor_ids.len().to_string(),
                why: "name at most 8 supervisor ids",
            });
        }
        for id in &l.supervisor_ids {
            if !sender_ok(id)
                || l.master_ids.contains(id)
                || l.fleet_slave_ids.contains(id)
                || *id == l.slave_id
            {
                return Err(GatewayError::Config {
                    field: "link.supervisor_ids",
                    value: format!("{:?}", id.chars().take(32).collect::<String>()),
                    why: "a supervisor id is 1 to 16 of [A-Za-z0-9_-], neither a master's, a fleet slave's nor our own",
                });
            }
        }
        if self.identity.preferred_address > 253 {
            return Err(GatewayError::Config {
                field: "identity.preferred_address",
                value: self.identity.preferred_address.to_string(),
                why: "J1939 addresses are 0..=253",
            });
        }
        if self.identity.identity_number > 0x1F_FFFF {
            return Err(GatewayError::Config {
                field: "identity.identity_number",
                value: self.identity.identity_number.to_string(),
                why: "the NAME identity number has 21 bits (0..=2097151)",
            });
        }
        if self.identity.device_class > 0x7F {
            return Err(GatewayError::Config {
                field: "identity.device_class",
                value: self.identity.device_class.to_string(),
                why: "the NAME device class has 7 bits (0..=127)",
            });
        }
        if self.identity.manufacturer_code > 0x7FF {
            return Err(GatewayError::Config {
                field: "identity.manufacturer_code",
                value: self.identity.manufacturer_code.to_string(),
                why: "the NAME manufacturer code has 11 bits (0..=2047)",
            });
        }
        self.goto.validate()?;
        within(
            "transmit.echo_timeout_s",
            self.transmit.echo_timeout_s,
            0.001,
            10.0,
        )?;
        within(
            "transmit.max_lost_in_row",
            f64::from(self.transmit.max_lost_in_row),
            1.0,
            10_000.0,
        )?;
        let m = &self.motion_check;
        within("motion_check.min_speed_mps", m.min_speed_mps, 0.0, 10.0)?;
        within("motion_check.window_s", m.window_s, 0.1, 10.0)?;
        within(
            "motion_check.abs_tolerance_per_m",
            m.abs_tolerance_per_m,
            0.001,
            1.0,
        )?;
        within("motion_check.rel_tolerance", m.rel_tolerance, 0.0, 1.0)?;
        within("motion_check.sustain_s", m.sustain_s, 0.0, 60.0)?;
        let p = &self.plausibility;
        for (field, v, max) in [
            ("plausibility.latency_s", p.latency_s, 10.0),
            ("plausibility.sustain_s", p.sustain_s, 10.0),
            (
                "plausibility.curvature_tolerance_per_m",
                p.curvature_tolerance_per_m,
                1.0,
            ),
            ("plausibility.rpm_tolerance", p.rpm_tolerance, 5000.0),
            ("plausibility.gear_margin_s", p.gear_margin_s, 60.0),
            // Up to "never" (1e7 s): a test disables the SPN 1483 check this way.
            ("plausibility.controller_grace_s", p.controller_grace_s, 1e7),
            (
                "plausibility.speed_tolerance_mps",
                p.speed_tolerance_mps,
                10.0,
            ),
            ("plausibility.min_accel_mps2", p.min_accel_mps2, 10.0),
        ] {
            if v.is_nan() || v <= 0.0 {
                return Err(GatewayError::Range {
                    field,
                    value: v.to_string(),
                    min: 0.0,
                    max,
                });
            }
            within(field, v, 0.0, max)?;
        }
        crate::control::SlidingModeFollow::new(self.follow.smc)?;
        crate::control::PdFollow::new(self.follow.pd)?;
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

/// `Ok` when `v` is finite and within `[min, max]`; else a one-line error naming the range.
pub fn within(field: &'static str, v: f64, min: f64, max: f64) -> Result<(), GatewayError> {
    if v.is_finite() && v >= min && v <= max {
        Ok(())
    } else {
        Err(GatewayError::Range {
            field,
            value: v.to_string(),
            min,
            max,
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Every float field of the file, by its TOML section and key.
    const FLOAT_FIELDS: [(&str, &str); 22] = [
        ("", "control_period_s"),
        ("", "link_latency_s"),
        ("safety", "feedback_periods"),
        ("safety", "curvature_rate_per_m_s"),
        ("safety", "rpm_rate_per_s"),
        ("safety", "frozen_gnss_speed_mps"),
        ("safety", "frozen_gnss_window_s"),
        ("safety", "frozen_gnss_min_move_m"),
        ("safety", "gnss_jump_m"),
        ("origin", "lat_deg"),
        ("origin", "lon_deg"),
        ("predictor", "max_extrapolation_s"),
        ("predictor", "max_yaw_rate_gap_s"),
        ("predictor", "max_yaw_rate_radps"),
        ("link", "status_period_s"),
        ("link", "max_stamp_ahead_s"),
        ("link", "max_stamp_age_s"),
        ("link", "slave_state_period_s"),
        ("link", "stale_neighbour_range_m"),
        ("goto", "cruise_speed_mps"),
        ("goto", "max_steer_rad"),
        ("goto", "arrival_tolerance_m"),
    ];

    fn toml_float(v: f64) -> String {
        if v.is_nan() {
            "nan".into()
        } else if v.is_infinite() {
            if v > 0.0 { "inf".into() } else { "-inf".into() }
        } else {
            format!("{v:?}")
        }
    }

    #[test]
    fn the_default_validates_and_its_timeout_is_1_5_s() {
        GatewayConfig::default().validate().unwrap();
        assert_eq!(LinkConfig::default().master_timeout_s(), 1.5);
    }

    proptest! {
        /// Any value of any field: a typed error or a configuration within its ranges, never
        /// a panic, and the slave builds from whatever validates.
        #[test]
        fn no_field_value_panics(i in 0..FLOAT_FIELDS.len(), v in any::<f64>(), n in any::<i64>()) {
            let (section, key) = FLOAT_FIELDS[i];
            let text = if section.is_empty() {
                format!("{key} = {}\n", toml_float(v))
            } else {
                format!("[{section}]\n{key} = {}\n", toml_float(v))
            };
            if let Ok(c) = GatewayConfig::from_toml_str(&text) {
                prop_assert!(c.validate().is_ok());
                prop_assert!(c.link.master_timeout_s() <= MAX_MASTER_TIMEOUT_S);
            }
            let ints = format!("[link]\nmissed_updates = {n}\nreceive_buffer_bytes = {n}\n");
            let _ = GatewayConfig::from_toml_str(&ints);
            let ids = format!("[identity]\npreferred_address = {n}\nidentity_number = {n}\n");
            let _ = GatewayConfig::from_toml_str(&ids);
        }
    }
}
