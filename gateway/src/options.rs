//! Command-line values checked before anything starts: every option has a documented range
//! and a one-line error outside it, and no value can panic a binary (property-tested in
//! `tests/options.rs`). Shared by `gateway`, `master-sim` and `plant-vcan`.

use crate::config::within;
use crate::error::GatewayError;

/// Control period range, s.
pub const PERIOD_RANGE_S: (f64, f64) = (0.001, 1.0);
/// Run duration range, s (about 115 days).
pub const DURATION_RANGE_S: (f64, f64) = (0.0, 1e7);
/// Recorder size cap range, MB.
pub const RECORD_MAX_MB_RANGE: (f64, f64) = (1.0, 1e6);
/// The log levels a filter may name.
pub use dbc::log_filter::LOG_LEVELS;

/// `--period`: finite, within [1 ms, 1 s].
pub fn check_period(period_s: f64) -> Result<(), GatewayError> {
    within("--period", period_s, PERIOD_RANGE_S.0, PERIOD_RANGE_S.1)
}

/// `--duration`: finite, within [0, 1e7] s.
pub fn check_duration(duration_s: f64) -> Result<(), GatewayError> {
    within(
        "--duration",
        duration_s,
        DURATION_RANGE_S.0,
        DURATION_RANGE_S.1,
    )
}

/// `--record-max-mb`: within [1, 1e6] MB.
pub fn check_record_max_mb(mb: f64) -> Result<(), GatewayError> {
    within(
        "--record-max-mb",
        mb,
        RECORD_MAX_MB_RANGE.0,
        RECORD_MAX_MB_RANGE.1,
    )
}

/// A log filter (`--log` or `RUST_LOG`): see [`dbc::log_filter::check`] (shared by every
/// binary). `source` names where it came from in the error.
pub fn check_log_filter(source: &'static str, filter: &str) -> Result<(), GatewayError> {
    dbc::log_filter::check(source, filter).map_err(log_error)
}

/// The log filter to use: `RUST_LOG` when set and not empty, else `--log`
/// ([`dbc::log_filter::choose`]).
pub fn log_filter(cli: &str, env: Option<&str>) -> Result<String, GatewayError> {
    dbc::log_filter::choose(cli, env).map_err(log_error)
}

fn log_error(e: dbc::log_filter::LogFilterError) -> GatewayError {
    GatewayError::Config {
        field: e.source_name,
        value: e.value,
        why: e.why,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn periods_and_durations_have_ranges() {
        assert!(check_period(0.01).is_ok());
        assert!(check_period(0.001).is_ok() && check_period(1.0).is_ok());
        for bad in [0.0, -0.01, 0.000_9, 1.01, 1e30, f64::NAN, f64::INFINITY] {
            let e = check_period(bad).unwrap_err().to_string();
            assert!(
                e.starts_with("--period = ") && e.contains("[0.001, 1]"),
                "{e}"
            );
            assert!(!e.contains('\n'));
        }
        assert!(check_duration(0.0).is_ok() && check_duration(20.0).is_ok());
        for bad in [-1.0, 1e30, f64::NAN, f64::NEG_INFINITY] {
            assert!(check_duration(bad).is_err());
        }
        assert!(check_record_max_mb(0.5).is_err() && check_record_max_mb(10.0).is_ok());
    }

    #[test]
    fn log_levels_typos_and_empty() {
        for ok in [
            "info",
            "WARN",
            "gateway=debug",
            "info,gateway::slave=trace",
            "off",
        ] {
            assert!(check_log_filter("--log", ok).is_ok(), "{ok}");
        }
        for bad in [
            "warning",
            "",
            " ",
            "gateway=loud",
            "=info",
            "info,",
            "a b=info",
        ] {
            let e = check_log_filter("--log", bad).unwrap_err().to_string();
            assert!(e.starts_with("configuration: --log = "), "{e}");
        }
        assert_eq!(log_filter("info", Some("")).unwrap(), "info");
        assert_eq!(log_filter("info", None).unwrap(), "info");
        assert_eq!(log_filter("info", Some("debug")).unwrap(), "debug");
        assert!(
            log_filter("info", Some("warning"))
                .unwrap_err()
                .to_string()
                .contains("RUST_LOG")
        );
    }

    proptest! {
        #[test]
        fn no_value_panics(v in any::<f64>(), text in ".{0,40}") {
            let _ = check_period(v);
            let _ = check_duration(v);
            let _ = check_record_max_mb(v);
            let _ = check_log_filter("--log", &text);
            let _ = log_filter(&text, Some(&text));
        }
    }
}
