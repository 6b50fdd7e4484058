//! Gateway library.
pub mod control;
