//! The fleet's operator side: what runs beside the tractors rather than on them.
//!
//! - `supervisor`: the page's pure parts (login token, the fleet as last heard, key parsing);
//!   the server (axum), zenoh and the link are in `bin/supervisor.rs`.
//! - `pose`: a real master's pose (gpsd, the vehicle's NMEA 2000 bus) and the 1 s rule that
//!   decides when it is broadcast; the sockets and clocks are in `bin/master.rs`.
//! - `operator`: the manager's requests to the master (the operator role), judged; the
//!   master's answer and its command board. `field_map`: the field's boundary and no-go zones.
//! - `roster`: the master's slaves and the life of each one's command.
//! - `record`: the supervisor's recording of a run in MCAP (`supervisor --record FILE.mcap`).
//! - `master_link`: the link options and `M` that `master` and `master-sim` share.
//! - `bin/master-sim.rs`: the bench's simulated master (scenario files, UDP or zenoh link);
//!   `bin/master.rs`: the master node of a real vehicle (docs/master.md).
//!
//! Package `tools` holds the scenario runner and has no zenoh, axum or tokio (issue #26).

pub mod audit;
pub mod field_map;
pub mod master_link;
pub mod operator;
pub mod pose;
pub mod record;
pub mod roster;
pub mod supervisor;
