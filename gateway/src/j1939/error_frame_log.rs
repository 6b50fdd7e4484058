//! Error-frame warnings, rate-limited with counts: a faulty bus can deliver thousands of error
//! frames a second (SocketCAN `CAN_ERR_FLAG` frames, linux/can/error.h), and one log line each
//! would drown the log and the disk. The first is reported at once; later ones are counted
//! and reported at most once per interval of our own clock, with how many arrived since the
//! last report, the total, and their error classes in words.

/// Error classes of linux/can/error.h (`CAN_ERR_*` bits of the identifier), in words.
pub const ERROR_CLASSES: [(u32, &str); 10] = [
    (0x0001, "TX timeout"),
    (0x0002, "lost arbitration"),
    (0x0004, "controller problem"),
    (0x0008, "protocol violation"),
    (0x0010, "transceiver status"),
    (0x0020, "no ACK on transmission"),
    (0x0040, "bus off"),
    (0x0080, "bus error"),
    (0x0100, "controller restarted"),
    (0x0200, "TX/RX error counters"),
];

/// The error classes set in `bits`, in words ("bus error, no ACK on transmission"); unknown
/// bits as hex.
pub fn class_words(bits: u32) -> String {
    let mut words: Vec<String> = ERROR_CLASSES
        .iter()
        .filter(|(b, _)| bits & b != 0)
        .map(|(_, w)| (*w).to_string())
        .collect();
    let known: u32 = ERROR_CLASSES.iter().map(|(b, _)| b).sum();
    if bits & !known != 0 {
        words.push(format!("class 0x{:X}", bits & !known));
    }
    if words.is_empty() {
        words.push("no class bits".into());
    }
    words.join(", ")
}

/// Default interval between two error-frame warnings, s.
pub const DEFAULT_INTERVAL_S: f64 = 5.0;

/// The rate limiter.
#[derive(Debug, Clone)]
pub struct ErrorFrameLog {
    interval_s: f64,
    last_report: Option<f64>,
    since_report: u64,
    classes_since: u32,
    total: u64,
}

impl Default for ErrorFrameLog {
    fn default() -> Self {
        Self::new(DEFAULT_INTERVAL_S)
    }
}

impl ErrorFrameLog {
    /// At most one warning per `interval_s` seconds (a non-finite or negative interval is
    /// taken as the default).
    pub fn new(interval_s: f64) -> Self {
        let interval_s = if interval_s.is_finite() && interval_s >= 0.0 {
            interval_s
        } else {
            DEFAULT_INTERVAL_S
        };
        Self {
            interval_s,
            last_report: None,
            since_report: 0,
            classes_since: 0,
            total: 0,
        }
    }

    /// One error frame with class `bits` at `t` (our clock, s): the warning to log now, if
    /// one is due.
    pub fn on_error_frame(&mut self, bits: u32, t: f64) -> Option<String> {
        self.total += 1;
        self.since_report += 1;
        self.classes_since |= bits;
        let due = match self.last_report {
            None => true,
            // A clock that went backwards reports rather than stays silent; a NaN time is
            // counted and reported with the next good one.
            Some(last) => t.is_finite() && (t < last || t - last >= self.interval_s),
        };
        if !due {
            return None;
        }
        let text = if self.total == 1 {
            format!("CAN error frame: {}", class_words(self.classes_since))
        } else {
            format!(
                "CAN error frames: {} since the last report, {} in all: {}",
                self.since_report,
                self.total,
                class_words(self.classes_since)
            )
        };
        // A NaN time never becomes the reference (the next good time reports).
        self.last_report = Some(if t.is_finite() { t } else { f64::NEG_INFINITY });
        self.since_report = 0;
        self.classes_since = 0;
        Some(text)
    }

    /// Error frames seen in all.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// Error frames seen since the last warning (not yet reported).
    pub fn unreported(&self) -> u64 {
        self.since_report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_for_the_classes() {
        assert_eq!(class_words(0x0080), "bus error");
        assert_eq!(class_words(0x00A0), "no ACK on transmission, bus error");
        assert_eq!(
            class_words(0x0004 | 0x8000),
            "controller problem, class 0x8000"
        );
        assert_eq!(class_words(0), "no class bits");
    }

    #[test]
    fn a_storm_is_one_warning_per_interval_with_counts() {
        let mut log = ErrorFrameLog::new(1.0);
        let mut warnings = Vec::new();
        // 1000 error frames a second for 3.5 s of our clock.
        for i in 0..3500u32 {
            let t = f64::from(i) * 0.001;
            let bits = if i % 2 == 0 { 0x80 } else { 0x20 };
            if let Some(w) = log.on_error_frame(bits, t) {
                warnings.push((t, w));
            }
        }
        let times: Vec<f64> = warnings.iter().map(|w| w.0).collect();
        assert_eq!(times.len(), 4, "{warnings:?}"); // t = 0, 1, 2, 3
        for (k, t) in times.iter().enumerate() {
            assert!((t - k as f64).abs() < 1e-9, "{times:?}");
        }
        assert_eq!(warnings[0].1, "CAN error frame: bus error");
        assert_eq!(
            warnings[1].1,
            "CAN error frames: 1000 since the last report, 1001 in all: \
             no ACK on transmission, bus error"
        );
        assert_eq!((log.total(), log.unreported()), (3500, 499));
    }

    #[test]
    fn a_clock_going_back_or_nan_still_reports() {
        let mut log = ErrorFrameLog::new(1.0);
        assert!(log.on_error_frame(0x80, 10.0).is_some());
        assert!(log.on_error_frame(0x80, 10.5).is_none());
        assert!(log.on_error_frame(0x80, f64::NAN).is_none());
        assert!(log.on_error_frame(0x80, 9.0).is_some());
        assert!(log.on_error_frame(0x80, 9.5).is_none());
        let mut nan_first = ErrorFrameLog::new(f64::NAN);
        assert!(nan_first.on_error_frame(1, f64::NAN).is_some());
        assert!(nan_first.on_error_frame(1, f64::NAN).is_none());
        assert!(nan_first.on_error_frame(1, 0.0).is_some());
    }
}
