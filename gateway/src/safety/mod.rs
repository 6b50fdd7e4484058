//! The safety core, as openpilot's panda does it: the transmit check judges every outgoing
//! frame from its bytes ([`tx_check`], panda's `tx_hook`), and one table holds every feedback
//! message's period, sender and staleness limit ([`rx_checks`], panda's `RxCheck`); the
//! steering's reports are judged against the vehicle's own motion ([`motion_check`]).
//!
//! The gate ([`crate::safety_gate`]), transmit confirmation, actuator plausibility and
//! operator override still live beside this folder (issue 25 item 7 moves them here).

pub mod motion_check;
pub mod rx_checks;
pub mod tx_check;

#[cfg(test)]
mod encoding_mutations;

pub use motion_check::{MotionCheck, MotionCheckConfig, MotionInput, MotionMismatch};
pub use rx_checks::{EcuRole, FeedbackKind, RX_CHECKS, RxCheck};
pub use tx_check::{EngagedState, TxCheck, TxContext, TxCounts, TxViolation};
