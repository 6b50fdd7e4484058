//! Typed messages generated at build time from `tractor.dbc` (see `build.rs`).
//!
//! Every message has a struct whose fields are [`Sig`] values in physical units, `encode` /
//! `to_frame` (range-checked, rounded to nearest) and `decode` / `from_frame` (length- and
//! PGN-checked; J1939 / NMEA 2000 indicators reported as such). `encode` / `decode` are
//! specialised per signal (constants from the DBC, one little-endian word); `encode_reference`
//! / `decode_reference` run the generic, table-driven `codec` that they are proven equal to
//! (`tests/specialised.rs`).

#![allow(
    missing_docs,
    clippy::unreadable_literal,
    clippy::excessive_precision,
    clippy::approx_constant,
    clippy::identity_op,
    clippy::erasing_op,
    clippy::unnecessary_cast,
    clippy::precedence,
    clippy::suspicious_else_formatting,
    clippy::manual_range_contains,
    clippy::manual_range_patterns
)]

use crate::codec;
use crate::error::DbcError;
use crate::frame::Frame;
use crate::signal::{Convention, MessageDef, Sig, SignalDef};

include!(concat!(env!("OUT_DIR"), "/messages.rs"));
