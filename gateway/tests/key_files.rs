//! The key-file refusals (mode, format) and the CR LF acceptance of `common/key_cases.rs`,
//! the same table the fleet binaries are held to (issue 27 item 2).
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

#[path = "common/hostile_files.rs"]
mod hostile_files;
#[path = "common/key_cases.rs"]
mod key_cases;
use hostile_files::{run, s};
use key_cases::{assert_key_case, key_cases};

#[test]
fn gateway_judges_every_key_case() {
    let bin = env!("CARGO_BIN_EXE_gateway");
    for case in key_cases("gateway") {
        let out = run(
            bin,
            &[
                "--key",
                s(&case.path),
                "--listen",
                "127.0.0.1:0",
                "--duration",
                "0.2",
            ],
        );
        let loaded = out.code == Some(0) && out.stderr.contains("link rejected 0");
        assert_key_case("gateway", &case, out.code, &out.stderr, loaded);
    }
}
