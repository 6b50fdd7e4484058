//! Every file option of the `tools` binaries given /dev/zero, /dev/urandom, a directory, a
//! FIFO and a 2 MiB file: an immediate clear error naming the file and "not a regular file"
//! or "too large", memory flat (issue 25 item 6). scenario: SCENARIO (a pair's or a fleet's
//! TOML); fleet-sim: SCENARIO, --key; decode: --dbc and FILE (a candump log is data, not a
//! side file: any size, streamed in bounded memory, but a regular file or `-`). keygen and
//! flood read no file they are given. One test: the children's peak memory is that of these
//! cases alone.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../../gateway/tests/common/hostile_files.rs"]
mod hostile_files;
use hostile_files::{
    BIG_BYTES, MAX_RSS_KIB, assert_refused, children_max_rss_kib, good_key, hostile_paths, run, s,
};

const GOOD_LOG: &str = "(1700000000.000000) vcan0 0CF00400#FFFF7D2012FFFFFF\n";

#[test]
fn every_file_option_refuses_devices_directories_fifos_and_large_files() {
    let scenario = env!("CARGO_BIN_EXE_scenario");
    let fleet_sim = env!("CARGO_BIN_EXE_fleet-sim");
    let decode = env!("CARGO_BIN_EXE_decode");
    let key = good_key("tools");
    let out_dir = std::env::temp_dir().join(format!("hostile-tools-out-{}", std::process::id()));
    let log = out_dir.join("good.log");
    std::fs::create_dir_all(&out_dir).unwrap();
    std::fs::write(&log, GOOD_LOG).unwrap();
    for h in hostile_paths("tools") {
        let p = s(&h.path);
        let out = run(scenario, &[p, "--no-plots", "--out", s(&out_dir)]);
        assert_refused("scenario", "SCENARIO", &h, &out);
        let out = run(fleet_sim, &[p, "--key", s(&key)]);
        assert_refused("fleet-sim", "SCENARIO", &h, &out);
        let out = run(fleet_sim, &["formation", "--key", p]);
        assert_refused("fleet-sim", "--key", &h, &out);
        if h.expect.starts_with("too large") {
            // A DBC may be up to 16 MiB (a J1939 Digital Annex export): 2 MiB of `#` is read
            // and refused by the parser, in one line.
            let out = run(decode, &[s(&log), "--dbc", p]);
            assert_eq!(out.code, Some(1), "{}", out.stderr);
            assert!(
                out.stderr
                    .contains(&format!("{p}: not a DBC file: line 1, column 1 at ")),
                "{}",
                out.stderr
            );
            assert_eq!(out.stderr.trim_end().lines().count(), 1, "{}", out.stderr);
            // As a candump log it is one over-long line, skipped in bounded memory; --strict
            // fails on it.
            let out = run(decode, &[p, "--strict"]);
            assert_eq!(out.code, Some(2), "{}", out.stderr);
            assert!(
                out.stderr.contains(&format!(
                    "line 1: {BIG_BYTES} bytes, longer than 1024; skipped"
                )),
                "{}",
                out.stderr
            );
            assert!(
                out.stderr.contains("1 line(s) longer than 1024 bytes"),
                "{}",
                out.stderr
            );
        } else {
            let out = run(decode, &[s(&log), "--dbc", p]);
            assert_refused("decode", "--dbc", &h, &out);
            let out = run(decode, &[p]);
            assert_refused("decode", "FILE", &h, &out);
            assert!(
                out.stderr.contains("give - to read a pipe or a device"),
                "{}",
                out.stderr
            );
        }
    }
    // A DBC past its own limit (a sparse file: no disk used).
    let huge = out_dir.join("huge.dbc");
    let f = std::fs::File::create(&huge).unwrap();
    f.set_len(dbc::side_file::MAX_DBC_FILE_BYTES + 1).unwrap();
    let out = run(decode, &[s(&log), "--dbc", s(&huge)]);
    assert_eq!(out.code, Some(1), "{}", out.stderr);
    assert!(
        out.stderr.contains(&format!(
            "DBC file {}: too large: 16777217 bytes, the limit is 16777216 bytes",
            huge.display()
        )),
        "{}",
        out.stderr
    );
    let rss = children_max_rss_kib();
    assert!(rss < MAX_RSS_KIB, "a child's peak RSS reached {rss} KiB");
}
