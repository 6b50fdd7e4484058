//! dbc-codegen's messages from the same tractor.dbc that dbc/build.rs reads.

use dbc_codegen::{Config, FeatureConfig};
use std::path::PathBuf;

fn main() {
    let dbc_path = "../../dbc/tractor.dbc";
    println!("cargo:rerun-if-changed={dbc_path}");
    let text = match std::fs::read_to_string(dbc_path) {
        Ok(t) => t,
        Err(e) => {
            println!("cargo:error=cannot read {dbc_path}: {e}");
            std::process::exit(1);
        }
    };
    let out = PathBuf::from(std::env::var("OUT_DIR").unwrap_or_else(|_| ".".into()))
        .join("peer_messages.rs");
    // Unused bits 1 (J1939-71, as ours), range checks on (as ours).
    let r = Config::builder()
        .dbc_name("tractor.dbc")
        .dbc_content(&text)
        .impl_debug(FeatureConfig::Always)
        .check_ranges(FeatureConfig::Always)
        .padding_bit_value(true)
        .allow_dead_code(true)
        .build()
        .write_to_file(&out);
    if let Err(e) = r {
        println!("cargo:error=dbc-codegen failed on tractor.dbc: {e:#}");
        std::process::exit(1);
    }
}
