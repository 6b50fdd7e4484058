//! The dbc crate's error type.

use thiserror::Error;

/// Everything that can be wrong with a frame, a value or a bus operation at the CAN-contract level.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum DbcError {
    /// A physical value lies outside the signal's declared `[min|max]` range.
    #[error("{message}.{signal}: value {value} outside [{min}, {max}]")]
    OutOfRange {
        /// Message name.
        message: &'static str,
        /// Signal name.
        signal: &'static str,
        /// The rejected physical value.
        value: f64,
        /// Declared minimum.
        min: f64,
        /// Declared maximum.
        max: f64,
    },
    /// A physical value is NaN or infinite.
    #[error("{message}.{signal}: value is not finite ({value})")]
    NotFinite {
        /// Message name.
        message: &'static str,
        /// Signal name.
        signal: &'static str,
        /// The rejected value.
        value: f64,
    },
    /// A special raw code that the signal's value table does not define.
    #[error("{message}.{signal}: raw code {raw} is not in the signal's value table")]
    UnknownSpecial {
        /// Message name.
        message: &'static str,
        /// Signal name.
        signal: &'static str,
        /// The rejected raw value.
        raw: u64,
    },
    /// The frame's data length does not match the message.
    #[error("{message}: wrong length {got}, expected {expected}")]
    WrongLength {
        /// Message name.
        message: &'static str,
        /// Expected data length code.
        expected: usize,
        /// Received length.
        got: usize,
    },
    /// The frame carries another PGN than the message.
    #[error("{message}: wrong identifier 0x{id:08X} (PGN {got}), expected PGN {expected}")]
    WrongIdentifier {
        /// Message name.
        message: &'static str,
        /// The frame's identifier.
        id: u32,
        /// The PGN found in it.
        got: u32,
        /// The message's PGN.
        expected: u32,
    },
    /// A standard (11-bit) frame where a J1939 (29-bit) frame is required.
    #[error("standard 11-bit frame 0x{0:03X} is not a J1939 message")]
    NotExtended(u32),
    /// No message of tractor.dbc has this PGN.
    #[error("PGN {pgn} (id 0x{id:08X}) is not in tractor.dbc")]
    UnknownPgn {
        /// The PGN.
        pgn: u32,
        /// The frame identifier.
        id: u32,
    },
    /// An identifier that does not fit its format.
    #[error("identifier 0x{id:X} does not fit in {bits} bits")]
    BadIdentifier {
        /// The identifier.
        id: u32,
        /// Allowed width.
        bits: u8,
    },
    /// More than 8 data bytes.
    #[error("classic CAN carries at most 8 data bytes, got {0}")]
    TooLong(usize),
    /// A TSC1 whose checksum does not match its bytes.
    #[error("TSC1 checksum {got} does not match computed {expected}")]
    BadChecksum {
        /// Checksum in the frame.
        got: u8,
        /// Checksum computed from the frame.
        expected: u8,
    },
    /// A field of a J1939 identifier out of its range.
    #[error("J1939 {field} = {value} out of range")]
    BadJ1939Field {
        /// Which field (priority, pf, ...).
        field: &'static str,
        /// The value.
        value: u32,
    },
}
