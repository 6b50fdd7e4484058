//! The fleet's operator side: what runs beside the tractors rather than on them.
//!
//! - `supervisor`: the page's pure parts (login token, the fleet as last heard, key parsing);
//!   the server (axum), zenoh and the link are in `bin/supervisor.rs`.
//! - `bin/master-sim.rs`: the bench's simulated master (scenario files, UDP or zenoh link).
//!
//! Package `tools` holds the scenario runner and has no zenoh, axum or tokio (issue #26).

pub mod supervisor;
