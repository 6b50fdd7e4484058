//! Every file option of the `fleet` binaries given /dev/zero, /dev/urandom, a directory, a
//! FIFO and a 2 MiB file: an immediate clear error naming the file and "not a regular file"
//! or "too large", memory flat (issue 25 item 6). master-sim: SCENARIO, --config, --key;
//! supervisor: --key, --token-file; master: --field. Each is refused before any socket or zenoh session is
//! opened. One test: the children's peak memory is that of these cases alone.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../../../gateway/tests/common/hostile_files.rs"]
mod hostile_files;
use hostile_files::{assert_refused, good_key, hostile_paths, run, s};

#[test]
fn every_file_option_refuses_devices_directories_fifos_and_large_files() {
    let master_sim = env!("CARGO_BIN_EXE_master-sim");
    let supervisor = env!("CARGO_BIN_EXE_supervisor");
    let master = env!("CARGO_BIN_EXE_master");
    let key = good_key("fleet");
    for h in hostile_paths("fleet") {
        let p = s(&h.path);
        let out = run(master_sim, &[p, "--key", s(&key)]);
        assert_refused("master-sim", "SCENARIO", &h, &out);
        let out = run(master_sim, &["follow", "--key", s(&key), "--config", p]);
        assert_refused("master-sim", "--config", &h, &out);
        let out = run(master_sim, &["follow", "--key", p]);
        assert_refused("master-sim", "--key", &h, &out);
        let out = run(
            supervisor,
            &["--key", p, "--token-file", s(&key), "--http", "127.0.0.1:0"],
        );
        assert_refused("supervisor", "--key", &h, &out);
        let out = run(
            supervisor,
            &["--key", s(&key), "--token-file", p, "--http", "127.0.0.1:0"],
        );
        assert_refused("supervisor", "--token-file", &h, &out);
        let out = run(
            master,
            &[
                "--pose",
                "sim",
                "--key",
                s(&key),
                "--slave",
                "slave1",
                "--operator",
                "operator1",
                "--field",
                p,
            ],
        );
        assert_refused("master", "--field", &h, &out);
    }
}
