//! The `--pose` argument of `master`: `sim`, `gpsd[:HOST:PORT]` or `can:IFACE`.

/// gpsd's default address.
pub const GPSD_DEFAULT_HOST: &str = "127.0.0.1";
/// gpsd's default port (IANA 2947).
pub const GPSD_DEFAULT_PORT: u16 = 2947;
/// Longest Linux interface name (IFNAMSIZ - 1).
pub const MAX_IFACE_LEN: usize = 15;

/// Where the master's pose comes from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PoseSpec {
    /// The bench's simulated motion (master-sim's).
    Sim,
    /// A gpsd daemon's JSON reports.
    Gpsd {
        /// Host name or address.
        host: String,
        /// TCP port.
        port: u16,
    },
    /// NMEA 2000 GNSS frames on this CAN interface.
    Can {
        /// Interface name.
        iface: String,
    },
}

/// A `--pose` value that is none of the three.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PoseSpecError {
    /// Not `sim`, `gpsd...` or `can:...`.
    #[error("{0:?}: expected sim, gpsd, gpsd:HOST:PORT or can:IFACE")]
    Unknown(String),
    /// `gpsd:` without `HOST:PORT`, or an empty host.
    #[error("{0:?}: expected gpsd:HOST:PORT (e.g. gpsd:127.0.0.1:2947)")]
    GpsdAddress(String),
    /// The port is not 1..=65535.
    #[error("{0:?}: the port must be 1..=65535")]
    Port(String),
    /// An interface name that Linux would not have.
    #[error("{0:?}: an interface name is 1 to 15 characters, no '/', ':' or whitespace")]
    Iface(String),
}

impl std::str::FromStr for PoseSpec {
    type Err = PoseSpecError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s == "sim" {
            return Ok(PoseSpec::Sim);
        }
        if s == "gpsd" {
            return Ok(PoseSpec::Gpsd {
                host: GPSD_DEFAULT_HOST.into(),
                port: GPSD_DEFAULT_PORT,
            });
        }
        if let Some(rest) = s.strip_prefix("gpsd:") {
            let (host, port) = rest
                .rsplit_once(':')
                .ok_or_else(|| PoseSpecError::GpsdAddress(s.into()))?;
            // [::1] for an IPv6 address.
            let host = host
                .strip_prefix('[')
                .and_then(|h| h.strip_suffix(']'))
                .unwrap_or(host);
            if host.is_empty() || host.chars().any(char::is_whitespace) {
                return Err(PoseSpecError::GpsdAddress(s.into()));
            }
            let port = port
                .parse::<u16>()
                .ok()
                .filter(|p| *p != 0)
                .ok_or_else(|| PoseSpecError::Port(s.into()))?;
            return Ok(PoseSpec::Gpsd {
                host: host.into(),
                port,
            });
        }
        if let Some(iface) = s.strip_prefix("can:") {
            let ok = !iface.is_empty()
                && iface.len() <= MAX_IFACE_LEN
                && !iface
                    .chars()
                    .any(|c| c == '/' || c == ':' || c.is_whitespace() || c.is_control());
            return if ok {
                Ok(PoseSpec::Can {
                    iface: iface.into(),
                })
            } else {
                Err(PoseSpecError::Iface(s.into()))
            };
        }
        Err(PoseSpecError::Unknown(s.into()))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn the_three_forms_and_their_errors() {
        let gpsd = |h: &str, p| PoseSpec::Gpsd {
            host: h.into(),
            port: p,
        };
        for (s, want) in [
            ("sim", Ok(PoseSpec::Sim)),
            ("gpsd", Ok(gpsd("127.0.0.1", 2947))),
            ("gpsd:10.0.0.2:12947", Ok(gpsd("10.0.0.2", 12947))),
            ("gpsd:[::1]:2947", Ok(gpsd("::1", 2947))),
            ("gpsd:localhost:2947", Ok(gpsd("localhost", 2947))),
            (
                "can:vcan1",
                Ok(PoseSpec::Can {
                    iface: "vcan1".into(),
                }),
            ),
            ("gpsd:", Err(PoseSpecError::GpsdAddress("gpsd:".into()))),
            (
                "gpsd::2947",
                Err(PoseSpecError::GpsdAddress("gpsd::2947".into())),
            ),
            ("gpsd:h:0", Err(PoseSpecError::Port("gpsd:h:0".into()))),
            (
                "gpsd:h:70000",
                Err(PoseSpecError::Port("gpsd:h:70000".into())),
            ),
            ("can:", Err(PoseSpecError::Iface("can:".into()))),
            (
                "can:a-very-long-interface",
                Err(PoseSpecError::Iface("can:a-very-long-interface".into())),
            ),
            ("can:../x", Err(PoseSpecError::Iface("can:../x".into()))),
            ("serial", Err(PoseSpecError::Unknown("serial".into()))),
        ] {
            assert_eq!(s.parse::<PoseSpec>(), want, "{s}");
        }
    }
}
