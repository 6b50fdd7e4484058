//! Gateway library: the slave of Noguchi et al.'s master-slave system as sans-I/O logic
//! (time passed in, frames and datagrams in and out); sockets, files, clocks and threads are
//! the `gateway` binary's (`main.rs`, `service/`).
//!
//! Module map, bottom up:
//! - [`control`] — the paper's algorithms: spline path, Eq. 25 PD, risk index (Eqs. 1-4),
//!   avoidance (Eqs. 26-28), sliding mode (Eqs. 5-13), PD follow (Eqs. 29-30), predictor.
//! - [`j1939`] — the bus's housekeeping: address-claim log, request NACK, receive filters,
//!   error-frame log.
//! - [`command`] — command profiles: how a wish becomes TSC1 / TC1 / AGSC or MSSC frames.
//! - [`link`] — Table 1's messages, the authenticated envelope, the verifier.
//! - [`safety`] — the safety core, as openpilot's panda: the gate, the transmit check, the
//!   receive-check table, transmit confirmation, actuator plausibility, the motion
//!   cross-check, operator override.
//! - [`feedback`] — the tractor's own ECUs as the slave sees them.
//! - [`slave`] — the controller that wires them: one `tick` / `on_frame` / `on_datagram` in,
//!   frames and replies out.
//! - [`lockstep`], [`config`], [`counters`], [`telemetry`], [`options`] — the node in
//!   simulated time, settings, counters, telemetry samples and the binary's options.
//! - `io` (feature `io`) — the binaries' I/O kept out of the rest: key files, the wall clock,
//!   the UDP socket, the recorder's files, zenoh (with `telemetry`).
pub mod command;
pub mod config;
pub mod control;
pub mod counters;
pub mod error;
pub mod feedback;
#[cfg(feature = "io")]
pub mod io;
pub mod j1939;
pub mod link;
pub mod lockstep;
pub mod options;
pub mod safety;
pub mod slave;
pub mod telemetry;
