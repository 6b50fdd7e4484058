//! The gateway's I/O for its binaries and tools (feature `io`, on by default): key files,
//! the wall clock, the master link's UDP socket, the candump recorder's files and, with
//! `telemetry`, zenoh. Nothing else in the library touches a socket, a file or the clock
//! (`tools/test-all` checks it); `gateway --no-default-features` is pure logic.

pub mod clock;
pub mod key_file;
pub mod recorder;
#[cfg(feature = "telemetry")]
pub mod telemetry_zenoh;
pub mod udp;
