//! The tools binaries' log output (master-sim, supervisor): `--log` checked with
//! `dbc::log_filter` (RUST_LOG overrides), lines on stderr, colour only on a terminal.

use dbc::log_filter::LogFilterError;

/// Install the stderr subscriber for `--log` (or RUST_LOG); an unknown level is an error and
/// nothing is installed.
pub fn init(log: &str) -> Result<(), LogFilterError> {
    let filter = dbc::log_filter::choose(log, std::env::var("RUST_LOG").ok().as_deref())?;
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new(filter))
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    Ok(())
}
