//! The key-file refusals (mode, format) and the CR LF acceptance of `gateway/tests/common/
//! key_cases.rs` for fleet-sim (issue 27 item 2); `--print-setup` loads the key, writes the
//! lanes' configurations and exits.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "../../gateway/tests/common/hostile_files.rs"]
mod hostile_files;
#[path = "../../gateway/tests/common/key_cases.rs"]
mod key_cases;
use hostile_files::{run, s};
use key_cases::{assert_key_case, key_cases};

#[test]
fn fleet_sim_judges_every_key_case() {
    let bin = env!("CARGO_BIN_EXE_fleet-sim");
    let dir = std::env::temp_dir().join(format!("key-cases-setup-{}", std::process::id()));
    for case in key_cases("fleet-sim") {
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let out = run(
            bin,
            &[
                "formation",
                "--key",
                s(&case.path),
                "--print-setup",
                s(&dir),
            ],
        );
        let wrote = std::fs::read_dir(&dir).unwrap().count();
        let loaded = out.code == Some(0) && wrote > 0;
        assert_key_case("fleet-sim", &case, out.code, &out.stderr, loaded);
    }
}
