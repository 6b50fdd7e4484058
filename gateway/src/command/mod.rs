//! Command profiles: how the gate's command becomes frames on the bus (`j1939-direct`: TSC1,
//! TC1 and AGSC; `isobus-tecu`: MSSC to the tractor ECU and AGSC).

pub mod profile;

pub use profile::CommandProfile;
