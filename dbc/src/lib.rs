//! The tractor's CAN contract.
//!
//! `tractor.dbc` is the single source of truth for every frame; `build.rs` turns it into typed
//! messages. Around them: J1939 identifier helpers, the bus trait with its SocketCAN and
//! in-process implementations, the candump log format, and the tractor profile (geometry,
//! steering limits, drivetrain lookup table) that both the gateway and the plant read.

pub mod codec;
pub mod error;
pub mod frame;
pub mod j1939;
pub mod messages;
pub mod signal;
pub mod tsc1_checksum;

pub use error::DbcError;
pub use frame::Frame;
pub use messages::*;
pub use signal::{Convention, MessageDef, Sig, SignalDef};
pub mod address_claim;
pub mod bench_sync;
pub mod bus;
pub mod candump;
pub mod decoder;
pub mod drivetrain;
pub mod embedded_bus;
pub mod geo;
pub mod log_filter;
pub mod name_codes;
pub mod profile;
pub mod raw_filter;
pub mod realtime;
pub mod side_file;
#[cfg(feature = "socketcan")]
pub mod socketcan_bus;
pub mod text;
