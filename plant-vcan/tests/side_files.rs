//! The `plant-vcan` binary's file option (--profile) given /dev/zero, /dev/urandom, a
//! directory, a FIFO and a 2 MiB file: an immediate clear error naming the file and "not a
//! regular file" or "too large", memory flat (issue 25 item 6). The profile is read before
//! the bus is opened, so no CAN interface is needed. One test: the children's peak memory is
//! that of these cases alone.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../../gateway/tests/common/hostile_files.rs"]
mod hostile_files;
use hostile_files::{assert_refused, hostile_paths, run, s};

#[test]
fn the_profile_option_refuses_devices_directories_fifos_and_large_files() {
    let bin = env!("CARGO_BIN_EXE_plant-vcan");
    for h in hostile_paths("plant-vcan") {
        let out = run(bin, &["--iface", "no-such-can0", "--profile", s(&h.path)]);
        assert_refused("plant-vcan", "--profile", &h, &out);
    }
}
