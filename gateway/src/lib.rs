//! Gateway library.
//!
//! Module map (so far): `safety` — the transmit check every outgoing frame passes and the
//! receive-check table of the feedback; `safety_gate` — engage, limits, safe state;
//! `slave` — the sans-I/O controller that wires them.
pub mod actuator_plausibility;
pub mod claim_log;
pub mod command_profile;
pub mod config;
pub mod control;
pub mod counters;
pub mod error;
pub mod error_frame_log;
pub mod feedback;
pub mod link;
pub mod lockstep;
pub mod operator_override;
pub mod options;
pub mod read_filter;
pub mod recorder;
pub mod request_nack;
pub mod safety;
pub mod safety_gate;
pub mod slave;
pub mod telemetry;
#[cfg(feature = "telemetry")]
pub mod telemetry_zenoh;
pub mod transmit_confirmation;
