//! Typed messages generated at build time from `tractor.dbc` (see `build.rs`).
//!
//! Every message has a struct whose fields are [`Sig`] values in physical units, `encode` /
//! `to_frame` (range-checked, rounded to nearest) and `decode` / `from_frame` (length- and
//! PGN-checked; J1939 / NMEA 2000 indicators reported as such).

#![allow(
    missing_docs,
    clippy::unreadable_literal,
    clippy::excessive_precision,
    clippy::approx_constant
)]

use crate::codec;
use crate::error::DbcError;
use crate::frame::Frame;
use crate::signal::{Convention, MessageDef, Sig, SignalDef};

include!(concat!(env!("OUT_DIR"), "/messages.rs"));
