//! The gateway library's error type.

use thiserror::Error;

/// What can go wrong in the gateway's own logic (configuration, codecs, control).
#[derive(Debug, Error)]
pub enum GatewayError {
    /// A configuration value is invalid.
    #[error("configuration: {field} = {value}: {why}")]
    Config {
        /// Which field.
        field: &'static str,
        /// The offending value, printed.
        value: String,
        /// Why it is rejected.
        why: &'static str,
    },
    /// A configuration value or option outside its documented range.
    #[error("{field} = {value} is outside [{min}, {max}]")]
    Range {
        /// Which field or option.
        field: &'static str,
        /// The offending value, printed.
        value: String,
        /// Smallest allowed value.
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// The configuration file does not parse.
    #[error("configuration file {path}: {detail}")]
    ConfigFile {
        /// Path.
        path: String,
        /// Parser message.
        detail: String,
    },
    /// A side file (configuration, profile) could not be read: missing, not a regular file,
    /// too large ([`dbc::side_file`]).
    #[error(transparent)]
    File(#[from] dbc::side_file::SideFileError),
    /// A frame could not be encoded or decoded.
    #[error(transparent)]
    Dbc(#[from] dbc::DbcError),
    /// The tractor profile is invalid.
    #[error(transparent)]
    Profile(#[from] dbc::profile::ProfileError),
    /// Field origin invalid.
    #[error(transparent)]
    Geo(#[from] dbc::geo::GeoError),
    /// A controller rejected its input.
    #[error(transparent)]
    Control(#[from] crate::control::ControlError),
    /// The master link rejected a datagram.
    #[error(transparent)]
    Link(#[from] crate::link::LinkError),
}
