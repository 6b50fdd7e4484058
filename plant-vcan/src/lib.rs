//! Plant: the virtual tractor.
//!
//! Pure physical model (no I/O): the paper's two-degree-of-freedom vehicle model (section 3.1),
//! the steering, engine and transmission actuators, and the [`tractor::Tractor`] aggregate that
//! the ECU simulators drive from CAN.

pub mod engine_governor;
pub mod error;
pub mod steering_actuator;
pub mod tractor;
pub mod tractor_ecu;
pub mod transmission;
pub mod vehicle;

pub use error::PlantError;
pub use tractor::{PlantCommands, Tractor, TractorState};
pub mod drive;
pub mod ecus;
pub mod faults;

pub use ecus::{PlantConfig, PlantCounts, PlantEcus};
pub use faults::{EcuRole, FaultConfig};
pub mod lockstep;
