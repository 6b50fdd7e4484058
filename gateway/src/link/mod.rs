//! The master link: the text messages of the paper's Table 1 (plus the master's state `M`),
//! inside an authenticated envelope (HMAC-SHA256, per-sender sequence numbers).
//!
//! [`message`] holds the message grammar, [`auth`] the envelope, the key file and the
//! verifier. Transport (UDP) and key files are the binaries' ([`crate::io`]).

pub mod auth;
pub mod datagram;
pub mod error;
pub mod message;
pub mod node_id;
pub mod slave_state;

/// The wall clock's first sequence number, for the binaries (feature `io`).
#[cfg(feature = "io")]
pub use crate::io::clock::first_seq_now;
pub use auth::{
    Key, MAX_FLEET_PEERS, RejectCounts, Signer, Verified, Verifier, check_sender, first_seq_at,
    generate_key_file_contents, key_file_mode_warning,
};
pub use datagram::Datagram;
pub use error::LinkError;
pub use message::{Addressed, LinkMessage, WAY_AHEAD_POINTS, WayAhead};
pub use node_id::NodeId;
pub use slave_state::{GateWord, VehicleMode};

/// Longest datagram accepted or produced, bytes (message or envelope).
pub const MAX_DATAGRAM_LEN: usize = 256;
