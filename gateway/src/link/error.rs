//! Everything that can be wrong with a master-link datagram, its envelope or the link key.

use thiserror::Error;

/// A rejected master-link datagram, envelope or key file. Each variant names what was wrong
/// and carries the offending value where there is one (never key material).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum LinkError {
    /// The datagram (or message text) has no bytes at all.
    #[error("empty datagram")]
    Empty,
    /// The datagram is longer than the link allows.
    #[error("datagram of {0} bytes exceeds the {max}-byte limit", max = crate::link::MAX_DATAGRAM_LEN)]
    TooLong(usize),
    /// The bytes are not valid UTF-8.
    #[error("datagram is not UTF-8 (valid up to byte {valid_up_to})")]
    NotUtf8 {
        /// Length of the valid UTF-8 prefix.
        valid_up_to: usize,
    },
    /// A character outside the grammar's printable-ASCII set (control character, space in a
    /// message, non-ASCII).
    #[error("character {ch:?} at byte {index} is not allowed")]
    BadChar {
        /// Byte offset of the character.
        index: usize,
        /// The character.
        ch: char,
    },
    /// The first field is not one of the link's headers.
    #[error("unknown header {0:?}")]
    UnknownHeader(String),
    /// A message with more or fewer fields than its header defines.
    #[error("{header}: expected {expected} fields after the header, got {got}")]
    WrongFieldCount {
        /// The message header.
        header: &'static str,
        /// Number of fields the header defines (header not counted).
        expected: usize,
        /// Number of fields found.
        got: usize,
    },
    /// A field that is not a plain decimal number.
    #[error("{field}: {text:?} is not a plain decimal number")]
    BadNumber {
        /// Field name.
        field: &'static str,
        /// The field's text.
        text: String,
    },
    /// A field whose value is NaN or infinite (too many digits, or a non-finite value to format).
    #[error("{field}: value is not finite")]
    NotFinite {
        /// Field name.
        field: &'static str,
    },
    /// A field outside its range.
    #[error("{field}: {value} outside [{min}, {max}]")]
    OutOfRange {
        /// Field name.
        field: &'static str,
        /// The value.
        value: f64,
        /// Smallest allowed value (exclusive bounds are named in the field's documentation).
        min: f64,
        /// Largest allowed value.
        max: f64,
    },
    /// The authenticated envelope is not `AUTH1 <sender> <seq> <payload> <tag>`.
    #[error("bad envelope: {reason}")]
    BadEnvelope {
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A sender id outside `[A-Za-z0-9_-]{1,16}`.
    #[error("invalid sender id {0:?}")]
    BadSender(String),
    /// A sequence number that is not a canonical decimal u64.
    #[error("invalid sequence number {0:?}")]
    BadSeq(String),
    /// The tag is not 64 lowercase hex digits, or does not authenticate the datagram.
    #[error("authentication tag rejected")]
    BadTag,
    /// A sender that is not allowed, or a new sender when the sender table is full.
    #[error("unknown sender {0:?}")]
    UnknownSender(String),
    /// A datagram signed with this gateway's own id (or another slave's): a reflected reply.
    #[error("sender {0:?} is a slave, not a master: reflected reply rejected")]
    Reflected(String),
    /// A sender id named both as a master and as a slave of the fleet.
    #[error("sender {0:?} is named both as a master and as a fleet slave")]
    RoleConflict(String),
    /// A word field (slave id, recipient, mode, gate) that is not one of its words.
    #[error("{field}: {text:?} is not a valid word here")]
    BadWord {
        /// Field name.
        field: &'static str,
        /// The field's text (at most 32 characters).
        text: String,
    },
    /// A recipient in front of a message that is not a command (`M`, `V`, statuses).
    #[error("{0}: only commands (CG, CF, CS, R) take a recipient")]
    NotAddressable(&'static str),
    /// A supervisor may only stop (CS); it sent something else.
    #[error(
        "sender {sender:?} is a supervisor: only a stop command (CS) is accepted, not {header}"
    )]
    WrongRole {
        /// The supervisor id.
        sender: String,
        /// The message's header.
        header: &'static str,
    },
    /// A sequence number not above the last one accepted from the same sender.
    #[error("sender {sender:?}: seq {seq} replayed or reordered (last accepted {last})")]
    Replayed {
        /// Sender id.
        sender: String,
        /// The datagram's sequence number.
        seq: u64,
        /// The last sequence number accepted from that sender.
        last: u64,
    },
    /// The signer's sequence numbers are used up.
    #[error("sequence numbers exhausted")]
    SeqExhausted,
    /// The key file could not be read: missing, not a regular file, too large
    /// ([`dbc::side_file`]).
    #[error(transparent)]
    KeyFile(#[from] dbc::side_file::SideFileError),
    /// The key file may be read or written by group or others.
    #[error(
        "key file {path}: mode {mode:04o} gives group/others access; chmod 600 it (or pass --allow-insecure-key-permissions, tests only)"
    )]
    KeyPermissions {
        /// The file.
        path: String,
        /// Its permission bits.
        mode: u32,
    },
    /// The key file does not start with the `tractor-link-key-v1` header.
    #[error("key file: wrong header {0:?}, expected \"tractor-link-key-v1\"")]
    KeyHeader(String),
    /// The key file's key is not hex.
    #[error("key file: key is not hexadecimal")]
    KeyHex,
    /// The key file's key has the wrong number of hex digits.
    #[error("key file: key has {got} hex digits, expected {expected}")]
    KeyLength {
        /// Hex digits found.
        got: usize,
        /// Hex digits required.
        expected: usize,
    },
    /// The key file has extra content or the key is degenerate (all zero bytes).
    #[error("key file: {0}")]
    KeyFormat(&'static str),
}
