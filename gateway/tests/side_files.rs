//! Every file option of the `gateway` binary (--config, --profile, --key) given /dev/zero,
//! /dev/urandom, a directory, a FIFO and a 2 MiB file: an immediate clear error naming the
//! file and "not a regular file" or "too large", memory flat (issue 25 item 6). One test, so
//! the children's peak memory is that of these cases alone.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "common/hostile_files.rs"]
mod hostile_files;
use hostile_files::{assert_refused, hostile_paths, run, s};

#[test]
fn every_file_option_refuses_devices_directories_fifos_and_large_files() {
    let bin = env!("CARGO_BIN_EXE_gateway");
    for h in hostile_paths("gateway") {
        for option in ["--config", "--profile", "--key"] {
            let out = run(
                bin,
                &[
                    "--insecure",
                    "--listen",
                    "127.0.0.1:0",
                    "--duration",
                    "1",
                    option,
                    s(&h.path),
                ],
            );
            assert_refused("gateway", option, &h, &out);
        }
    }
}
