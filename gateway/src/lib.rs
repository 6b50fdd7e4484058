//! Gateway library.
pub mod control;
pub mod link;
