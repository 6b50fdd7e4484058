//! The control module's error type: every variant names what was wrong and with which value.

use super::avoidance::{AvoidanceMode, Operation};

/// Errors returned by the pure control algorithms under [`crate::control`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// An input or parameter was NaN or infinite.
    #[error("{what} is not finite: {value}")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A parameter that must be strictly positive was zero or negative.
    #[error("{what} must be > 0, got {value}")]
    NotPositive {
        /// Which quantity.
        what: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A parameter that must be zero or positive was negative.
    #[error("{what} must be >= 0, got {value}")]
    Negative {
        /// Which quantity.
        what: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A parameter was outside its allowed range.
    #[error("{what} = {value} is outside [{min}, {max}]")]
    OutOfRange {
        /// Which quantity.
        what: &'static str,
        /// The offending value.
        value: f64,
        /// Lowest allowed value.
        min: f64,
        /// Highest allowed value.
        max: f64,
    },
    /// The GOTO target coincides with the start: no path can be built.
    #[error("GOTO target is only {distance_m} m from the start; a path needs at least {min_m} m")]
    DegeneratePath {
        /// Straight-line distance start -> target, m.
        distance_m: f64,
        /// The minimum accepted distance, m.
        min_m: f64,
    },
    /// The configured avoidance action is not permitted for the field operation (paper section 2.2).
    #[error("avoidance mode {mode:?} is not allowed during {operation:?}")]
    AvoidanceNotAllowed {
        /// The field operation in progress.
        operation: Operation,
        /// The rejected avoidance mode.
        mode: AvoidanceMode,
    },
    /// A master status arrived with a stamp not newer than the last accepted one.
    #[error(
        "master status stamped {stamp_t} s is not newer than the last accepted {last_stamp_t} s"
    )]
    OutOfOrderStatus {
        /// Stamp of the rejected status, s.
        stamp_t: f64,
        /// Stamp of the last accepted status, s.
        last_stamp_t: f64,
    },
    /// Time passed to a stateful controller went backwards.
    #[error("time went backwards: {t} s after {last_t} s")]
    TimeWentBackwards {
        /// The time passed now, s.
        t: f64,
        /// The time passed on the previous call, s.
        last_t: f64,
    },
}

/// Returns `Err(NonFinite)` unless `value` is finite.
pub(crate) fn ensure_finite(what: &'static str, value: f64) -> Result<f64, ControlError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ControlError::NonFinite { what, value })
    }
}

/// Returns an error unless `value` is finite and strictly positive.
pub(crate) fn ensure_positive(what: &'static str, value: f64) -> Result<f64, ControlError> {
    ensure_finite(what, value)?;
    if value > 0.0 {
        Ok(value)
    } else {
        Err(ControlError::NotPositive { what, value })
    }
}

/// Returns an error unless `value` is finite and zero or positive.
pub(crate) fn ensure_non_negative(what: &'static str, value: f64) -> Result<f64, ControlError> {
    ensure_finite(what, value)?;
    if value >= 0.0 {
        Ok(value)
    } else {
        Err(ControlError::Negative { what, value })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)] // tests may unwrap (CONVENTIONS.md)
mod tests {
    use super::*;

    #[test]
    fn helpers_classify_values() {
        assert_eq!(ensure_finite("x", 1.0), Ok(1.0));
        assert!(matches!(
            ensure_finite("x", f64::NAN),
            Err(ControlError::NonFinite { what: "x", .. })
        ));
        assert_eq!(
            ensure_positive("sigma", 0.0),
            Err(ControlError::NotPositive {
                what: "sigma",
                value: 0.0
            })
        );
        assert_eq!(ensure_non_negative("k", 0.0), Ok(0.0));
        assert_eq!(
            ensure_non_negative("k", -1.0),
            Err(ControlError::Negative {
                what: "k",
                value: -1.0
            })
        );
    }

    #[test]
    fn messages_name_the_value() {
        let e = ControlError::OutOfOrderStatus {
            stamp_t: 1.0,
            last_stamp_t: 2.0,
        };
        assert!(e.to_string().contains("1 s") && e.to_string().contains("2 s"));
    }
}
