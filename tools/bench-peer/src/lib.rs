//! dbc-codegen 0.4's code for dbc/tractor.dbc, for the side-by-side benches only.
#![allow(clippy::all, missing_docs, unused)]

/// dbc-codegen's messages.
pub mod peer {
    include!(concat!(env!("OUT_DIR"), "/peer_messages.rs"));
}
