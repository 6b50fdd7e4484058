//! The safety core, as openpilot's panda does it: the transmit check judges every outgoing
//! frame from its bytes ([`tx_check`], panda's `tx_hook`), and one table holds every feedback
//! message's period, sender and staleness limit ([`rx_checks`], panda's `RxCheck`); the
//! steering's reports are judged against the vehicle's own motion ([`motion_check`]).
//!
//! Beside them: the gate ([`gate`]: engage, limits, safe state), transmit confirmation
//! ([`transmit_confirmation`]: every command frame's own echo), actuator plausibility
//! ([`actuator_plausibility`]: each actuator against the profile's envelope) and operator
//! override ([`operator_override`]: AGMI's operator fields). The slave's engage checks
//! (`slave/safety_checks.rs`) wire them in every control period.

pub mod actuator_plausibility;
pub mod gate;
pub mod motion_check;
pub mod operator_override;
pub mod rx_checks;
pub mod transmit_confirmation;
pub mod tx_check;

#[cfg(test)]
mod encoding_mutations;

pub use motion_check::{MotionCheck, MotionCheckConfig, MotionInput, MotionMismatch};
pub use rx_checks::{EcuRole, FeedbackKind, RX_CHECKS, RxCheck};
pub use tx_check::{EngagedState, TxCheck, TxContext, TxCounts, TxViolation};
