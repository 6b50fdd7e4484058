//! The supervisor's pure parts: the login token, the fleet as last heard, key-expression
//! parsing. The server, zenoh and the link live in `bin/supervisor.rs`.

use gateway::telemetry::{self, SignalSample, VehicleState};
use std::collections::BTreeMap;

/// Shortest login token accepted from the token file.
pub const MIN_TOKEN_LEN: usize = 16;
/// A vehicle not heard from for this long is drawn stale, s.
pub const STALE_AFTER_S: f64 = 1.0;
/// Most vehicles tracked (a flood of invented names cannot grow memory without bound).
pub const MAX_VEHICLES: usize = 64;

/// Why the token file was refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TokenError {
    /// Shorter than [`MIN_TOKEN_LEN`] after trimming.
    #[error("login token has {0} characters; at least {MIN_TOKEN_LEN} are needed")]
    TooShort(usize),
    /// Not printable ASCII.
    #[error("login token must be printable ASCII without spaces")]
    BadChar,
}

/// The login token the page must present to stop anything.
#[derive(Clone, PartialEq, Eq)]
pub struct Token(String);

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(<redacted>)")
    }
}

impl Token {
    /// The token from a token file's contents (one line; surrounding whitespace ignored).
    pub fn from_file_contents(text: &str) -> Result<Self, TokenError> {
        let t = text.trim();
        if !t.bytes().all(|b| (0x21..=0x7e).contains(&b)) {
            return Err(TokenError::BadChar);
        }
        if t.len() < MIN_TOKEN_LEN {
            return Err(TokenError::TooShort(t.len()));
        }
        Ok(Self(t.to_owned()))
    }

    /// Compare with a presented token in time independent of where they differ.
    pub fn matches(&self, presented: &str) -> bool {
        let a = self.0.as_bytes();
        let b = presented.as_bytes();
        let mut diff = u8::from(a.len() != b.len());
        for (i, x) in a.iter().enumerate() {
            diff |= x ^ b.get(i).copied().unwrap_or(0);
        }
        diff == 0
    }

    /// Who holds this token, for the audit trail: `token:` and the first 8 hex digits of its
    /// SHA-256 (names the token without revealing it).
    #[must_use]
    pub fn identity(&self) -> String {
        use sha2::Digest;
        let d = sha2::Sha256::digest(self.0.as_bytes());
        let hex: String = d.iter().take(4).map(|b| format!("{b:02x}")).collect();
        format!("token:{hex}")
    }

    /// Check an `Authorization: Bearer <token>` header value.
    pub fn matches_bearer(&self, header: Option<&str>) -> bool {
        header
            .and_then(|h| h.strip_prefix("Bearer "))
            .is_some_and(|t| self.matches(t))
    }
}

/// What a key expression under `tractor/**` names.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topic {
    /// Fleet name.
    pub fleet: String,
    /// Vehicle id.
    pub vehicle: String,
    /// `state`, `signals`, `link`, `reply`.
    pub topic: String,
}

/// Parse `tractor/<fleet>/<vehicle>/<topic>`; anything else is `None`.
pub fn parse_key(key: &str) -> Option<Topic> {
    let mut it = key.split('/');
    let (Some("tractor"), Some(fleet), Some(vehicle), Some(topic), None) =
        (it.next(), it.next(), it.next(), it.next(), it.next())
    else {
        return None;
    };
    telemetry::check_name(fleet).ok()?;
    telemetry::check_name(vehicle).ok()?;
    Some(Topic {
        fleet: fleet.to_owned(),
        vehicle: vehicle.to_owned(),
        topic: topic.to_owned(),
    })
}

/// One vehicle as last heard.
#[derive(Debug, Clone)]
pub struct Heard {
    /// The last state.
    pub state: VehicleState,
    /// Our clock when it arrived, Unix s.
    pub rx_unix: f64,
    /// The last signals sample.
    pub signals: Option<SignalSample>,
}

/// The fleet, keyed by `<fleet>/<vehicle>`.
#[derive(Debug, Default)]
pub struct FleetView {
    vehicles: BTreeMap<String, Heard>,
    /// Payloads refused (bad JSON, wrong version, key and payload disagreeing, table full).
    pub rejected: u64,
}

impl FleetView {
    /// Take a state; its fleet and vehicle must match the key it came on.
    pub fn on_state(&mut self, topic: &Topic, s: VehicleState, rx_unix: f64) -> bool {
        if s.fleet != topic.fleet || s.vehicle != topic.vehicle {
            self.rejected += 1;
            return false;
        }
        let key = format!("{}/{}", topic.fleet, topic.vehicle);
        let full = self.vehicles.len() >= MAX_VEHICLES;
        match self.vehicles.get_mut(&key) {
            Some(h) => {
                h.state = s;
                h.rx_unix = rx_unix;
            }
            None if !full => {
                self.vehicles.insert(
                    key,
                    Heard {
                        state: s,
                        rx_unix,
                        signals: None,
                    },
                );
            }
            None => {
                self.rejected += 1;
                return false;
            }
        }
        true
    }

    /// Take a signals sample for a vehicle already known by its state.
    pub fn on_signals(&mut self, topic: &Topic, s: SignalSample) -> bool {
        let key = format!("{}/{}", topic.fleet, topic.vehicle);
        match self.vehicles.get_mut(&key) {
            Some(h) if s.fleet == topic.fleet && s.vehicle == topic.vehicle => {
                h.signals = Some(s);
                true
            }
            _ => {
                self.rejected += 1;
                false
            }
        }
    }

    /// Every vehicle, by key.
    pub fn vehicles(&self) -> &BTreeMap<String, Heard> {
        &self.vehicles
    }

    /// Whether the vehicle under `key` is stale at `now_unix` (unknown counts as stale).
    pub fn is_stale(&self, key: &str, now_unix: f64) -> bool {
        self.vehicles.get(key).is_none_or(|h| {
            let age = now_unix - h.rx_unix;
            age.is_nan() || age > STALE_AFTER_S
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use gateway::telemetry::{Gate, Role, TELEMETRY_VERSION, TelemetryCounters};

    #[test]
    fn a_token_s_identity_names_it_without_revealing_it() {
        let a = Token::from_file_contents("abcdefghijklmnopqrstuvwxyz")
            .unwrap_or_else(|e| panic!("{e}"));
        let b = Token::from_file_contents("abcdefghijklmnopqrstuvwxyZ")
            .unwrap_or_else(|e| panic!("{e}"));
        // SHA-256("abcdefghijklmnopqrstuvwxyz") = 71c480df…
        assert_eq!(a.identity(), "token:71c480df");
        assert_ne!(a.identity(), b.identity());
        assert!(!a.identity().contains("abcdef"));
    }

    fn state(fleet: &str, vehicle: &str) -> VehicleState {
        VehicleState {
            v: TELEMETRY_VERSION,
            fleet: fleet.into(),
            vehicle: vehicle.into(),
            role: Role::Slave,
            seq: 0,
            t_unix: 0.0,
            pose: None,
            lat_deg: None,
            lon_deg: None,
            speed_mps: None,
            mode: "idle".into(),
            gate: Gate::Silent,
            disengage_reason: None,
            link_age_s: None,
            stale_feedback: vec![],
            risk: None,
            risk_ellipse: None,
            target: None,
            path: Vec::new(),
            lateral_error_m: None,
            spacing_error_m: None,
            link: None,
            counters: TelemetryCounters::default(),
            transitions: vec![],
        }
    }

    #[test]
    fn token_rules() {
        assert_eq!(
            Token::from_file_contents("short\n"),
            Err(TokenError::TooShort(5))
        );
        assert_eq!(
            Token::from_file_contents("has a space in it ok"),
            Err(TokenError::BadChar)
        );
        let t = Token::from_file_contents("  0123456789abcdef\n").unwrap();
        assert!(t.matches("0123456789abcdef"));
        assert!(!t.matches("0123456789abcdeF"));
        assert!(!t.matches("0123456789abcde"));
        assert!(!t.matches("0123456789abcdef0"));
        assert!(!t.matches(""));
        assert!(t.matches_bearer(Some("Bearer 0123456789abcdef")));
        assert!(!t.matches_bearer(Some("0123456789abcdef")));
        assert!(!t.matches_bearer(None));
        assert_eq!(format!("{t:?}"), "Token(<redacted>)");
    }

    #[test]
    fn keys() {
        let t = parse_key("tractor/f1/slave2/state").unwrap();
        assert_eq!((t.fleet.as_str(), t.vehicle.as_str()), ("f1", "slave2"));
        assert_eq!(t.topic, "state");
        for bad in [
            "tractor/f1/slave2",
            "tractor/f1/slave2/state/x",
            "other/f1/s/state",
            "tractor//s/state",
        ] {
            assert!(parse_key(bad).is_none(), "{bad}");
        }
    }

    #[test]
    fn stale_after_one_second_of_our_clock() {
        let mut f = FleetView::default();
        let t = parse_key("tractor/f/slave1/state").unwrap();
        assert!(f.on_state(&t, state("f", "slave1"), 100.0));
        assert!(!f.is_stale("f/slave1", 100.0));
        assert!(!f.is_stale("f/slave1", 101.0));
        assert!(f.is_stale("f/slave1", 101.001));
        assert!(f.is_stale("f/nobody", 100.0));
    }

    #[test]
    fn payload_must_match_its_key_and_the_table_is_bounded() {
        let mut f = FleetView::default();
        let t = parse_key("tractor/f/slave1/state").unwrap();
        assert!(!f.on_state(&t, state("f", "slave9"), 1.0));
        assert_eq!(f.rejected, 1);
        for i in 0..MAX_VEHICLES + 3 {
            let name = format!("v{i}");
            let t = parse_key(&format!("tractor/f/{name}/state")).unwrap();
            f.on_state(&t, state("f", &name), 1.0);
        }
        assert_eq!(f.vehicles().len(), MAX_VEHICLES);
        assert_eq!(f.rejected, 4);
    }
}
