//! The tools binaries' log output (master-sim, supervisor): `--log` checked with
//! `dbc::log_filter` (RUST_LOG overrides), lines on stderr, colour only on a terminal.

use dbc::log_filter::LogFilterError;

/// Install the stderr subscriber for `--log` (or RUST_LOG); an unknown level is an error and
/// nothing is installed.
pub fn init(log: &str) -> Result<(), LogFilterError> {
    use tracing_subscriber::layer::SubscriberExt as _;
    use tracing_subscriber::util::SubscriberInitExt as _;
    let filter = dbc::log_filter::choose(log, std::env::var("RUST_LOG").ok().as_deref())?;
    // tracing's `Targets` filter: the directives just checked, without EnvFilter's regex engine.
    let targets = filter
        .parse::<tracing_subscriber::filter::Targets>()
        .map_err(|_| LogFilterError {
            source_name: "--log",
            value: format!("{:?}", filter.chars().take(64).collect::<String>()),
            why: "tracing refuses this filter",
        })?;
    tracing_subscriber::registry()
        .with(
            tracing_subscriber::fmt::layer()
                .with_writer(std::io::stderr)
                .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr())),
        )
        .with(targets)
        .init();
    Ok(())
}
