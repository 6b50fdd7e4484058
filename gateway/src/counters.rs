//! What the gateway counts about its master link and its safe state, and how it says so:
//! rejections by reason, accepted datagrams per sender, re-engagements and disengagements by
//! reason (printed at shutdown and every 60 s while any moved), and one log rate limit per
//! reason so a flood of one kind cannot hide another.

use crate::link::RejectCounts;
use crate::safety::gate::Reason;
use std::fmt::Write as _;

/// Warnings allowed in a burst, per reason.
pub const LOG_BURST: f64 = 20.0;
/// Sustained warnings per second and reason once the burst is spent.
pub const LOG_PER_S: f64 = 1.0;
/// How often the counters are printed while any moved, s.
pub const REPORT_PERIOD_S: f64 = 60.0;

/// What a warning is about: each kind has its own rate limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogKind {
    /// A datagram rejected by the verifier (envelope, tag, sender, replay, message).
    DatagramRejected,
    /// A master stamp too far ahead of our clock.
    StampAhead,
    /// A master stamp too far behind our clock.
    StampStale,
    /// A master status the predictor refused (out of order, non-finite).
    StatusRejected,
    /// A command refused (no pose, bad target, controller).
    CommandRefused,
    /// A malformed feedback frame.
    FrameMalformed,
    /// Feedback from the wrong source address.
    WrongSource,
    /// A GNSS jump.
    GnssJump,
    /// A frame blocked by the whitelist or not encoded.
    Transmit,
}

impl LogKind {
    const COUNT: usize = 9;

    fn index(self) -> usize {
        self as usize
    }
}

/// A token bucket for warnings: a flood of bad input costs at most `LOG_BURST` lines and then
/// `LOG_PER_S` a second, and the next line written says how many were suppressed.
#[derive(Debug, Clone, Copy)]
struct LogLimiter {
    tokens: f64,
    last_t: Option<f64>,
    suppressed_since: u64,
}

impl LogLimiter {
    fn new() -> Self {
        Self {
            tokens: LOG_BURST,
            last_t: None,
            suppressed_since: 0,
        }
    }

    /// `Some(suppressed before this one)` when a line may be written at `t`.
    fn admit(&mut self, t: f64) -> Option<u64> {
        if t.is_finite() {
            if let Some(last) = self.last_t
                && t > last
            {
                self.tokens = (self.tokens + (t - last) * LOG_PER_S).min(LOG_BURST);
            }
            if self.last_t.is_none_or(|l| t > l) {
                self.last_t = Some(t);
            }
        }
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            Some(std::mem::take(&mut self.suppressed_since))
        } else {
            self.suppressed_since += 1;
            None
        }
    }
}

/// One rate limit per [`LogKind`].
#[derive(Debug, Clone)]
pub struct LogLimits {
    each: [LogLimiter; LogKind::COUNT],
}

impl Default for LogLimits {
    fn default() -> Self {
        Self {
            each: [LogLimiter::new(); LogKind::COUNT],
        }
    }
}

impl LogLimits {
    /// `Some(suppressed before this one)` when a line of `kind` may be written at `t`.
    pub fn admit(&mut self, kind: LogKind, t: f64) -> Option<u64> {
        self.each[kind.index()].admit(t)
    }
}

/// The short name of a disengagement reason (its counter's name).
pub fn reason_name(r: &Reason) -> &'static str {
    match r {
        Reason::StopCommand => "stop_command",
        Reason::Arrived => "arrived",
        Reason::MasterTimeout { .. } => "master_timeout",
        Reason::FeedbackStale { .. } => "feedback_stale",
        Reason::WrongSource { .. } => "wrong_source",
        Reason::BusOff => "bus_off",
        Reason::InterfaceLost => "interface_lost",
        Reason::GnssFrozen { .. } => "gnss_frozen",
        Reason::NoAddress => "no_address",
        Reason::ControlFault(_) => "control_fault",
        Reason::Shutdown(_) => "shutdown",
        Reason::CommandsNotReachingBus { .. } => "commands_not_reaching_bus",
        Reason::ActuatorImplausible(_) => "actuator_implausible",
        Reason::OperatorOverride(_) => "operator_override",
        Reason::TxCheck(_) => "tx_check",
        Reason::MotionMismatch(_) => "motion_mismatch",
    }
}

/// The reasons, in report order.
pub const REASON_NAMES: [&str; 16] = [
    "stop_command",
    "arrived",
    "master_timeout",
    "feedback_stale",
    "wrong_source",
    "bus_off",
    "interface_lost",
    "gnss_frozen",
    "no_address",
    "control_fault",
    "commands_not_reaching_bus",
    "actuator_implausible",
    "operator_override",
    "tx_check",
    "motion_mismatch",
    "shutdown",
];

/// The master link's and the gate's counters that the gateway reports.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LinkReport {
    /// The verifier's counters.
    pub verifier: RejectCounts,
    /// Authentic datagrams whose stamp was ahead of our clock by more than the bound.
    pub stamp_ahead: u64,
    /// Authentic datagrams whose stamp was older than the bound (a previous run's).
    pub stamp_stale: u64,
    /// Authentic datagrams stamped before this gateway started (+ `link.restart_guard_s`):
    /// a previous run's, however fresh their stamp.
    pub stamp_before_start: u64,
    /// Datagrams accepted per sender.
    pub accepted_by: Vec<(String, u64)>,
    /// Engagements after a master-link timeout.
    pub reengaged: u64,
    /// Disengagements per reason, in [`REASON_NAMES`] order.
    pub disengaged: [u64; REASON_NAMES.len()],
    /// Authentic datagrams refused for their sender's role or their address (a slave's
    /// command, a `V` from an id outside the fleet or signed by another, an unaddressed
    /// command in a fleet).
    pub role_refused: u64,
    /// A master's commands addressed to another slave of the fleet (ignored).
    pub not_for_us: u64,
    /// State broadcasts of the fleet's other slaves taken.
    pub neighbour_states: u64,
    /// Stops (CS) taken from a supervisor id (`link.supervisor_ids`).
    pub supervisor_stops: u64,
}

impl LinkReport {
    /// Count a disengagement.
    pub fn count_disengage(&mut self, r: &Reason) {
        let name = reason_name(r);
        if let Some(c) = REASON_NAMES
            .iter()
            .position(|n| *n == name)
            .and_then(|i| self.disengaged.get_mut(i))
        {
            *c += 1;
        }
    }

    /// All rejections, verifier and stamp checks.
    pub fn rejected(&self) -> u64 {
        self.verifier.rejected()
            + self.stamp_ahead
            + self.stamp_stale
            + self.stamp_before_start
            + self.role_refused
    }

    /// One line: `rejected: too_long=0 ...; accepted: master1=1203; reengaged=2; disengaged: ...`.
    /// Zero counters are left out except the totals.
    pub fn summary(&self) -> String {
        let v = &self.verifier;
        let mut s = format!("link rejected {}", self.rejected());
        let reasons = [
            ("too_long", v.too_long),
            ("not_utf8", v.not_utf8),
            ("bad_envelope", v.bad_envelope),
            ("bad_tag", v.bad_tag),
            ("unknown_sender", v.unknown_sender),
            ("reflected", v.reflected),
            ("wrong_role", v.wrong_role),
            ("replayed", v.replayed),
            ("malformed", v.malformed),
            ("stamp_ahead", self.stamp_ahead),
            ("stamp_stale", self.stamp_stale),
            ("stamp_before_start", self.stamp_before_start),
            ("role_refused", self.role_refused),
        ];
        let mut first = true;
        for (name, n) in reasons {
            if n > 0 {
                let _ = write!(s, "{}{name}={n}", if first { " (" } else { " " });
                first = false;
            }
        }
        if !first {
            s.push(')');
        }
        let _ = write!(s, "; accepted {}", v.accepted);
        if !self.accepted_by.is_empty() {
            s.push_str(" (");
            for (i, (who, n)) in self.accepted_by.iter().enumerate() {
                let _ = write!(s, "{}{who}={n}", if i == 0 { "" } else { " " });
            }
            s.push(')');
        }
        if self.not_for_us > 0 || self.neighbour_states > 0 {
            let _ = write!(
                s,
                "; not for us {}; neighbour states {}",
                self.not_for_us, self.neighbour_states
            );
        }
        if self.supervisor_stops > 0 {
            let _ = write!(s, "; supervisor stops {}", self.supervisor_stops);
        }
        let _ = write!(s, "; re-engaged {}", self.reengaged);
        let total: u64 = self.disengaged.iter().sum();
        let _ = write!(s, "; disengaged {total}");
        let mut first = true;
        for (name, n) in REASON_NAMES.iter().zip(self.disengaged) {
            if n > 0 {
                let _ = write!(s, "{}{name}={n}", if first { " (" } else { " " });
                first = false;
            }
        }
        if !first {
            s.push(')');
        }
        s
    }
}

/// Prints the report every [`REPORT_PERIOD_S`] while anything moved since the last print.
#[derive(Debug, Clone, Default)]
pub struct PeriodicReport {
    last_t: Option<f64>,
    last: Option<LinkReport>,
}

impl PeriodicReport {
    /// The line to print at `t`, if a period passed and the counters moved.
    pub fn due(&mut self, t: f64, now: &LinkReport) -> Option<String> {
        let Some(last_t) = self.last_t else {
            self.last_t = Some(t);
            self.last = Some(now.clone());
            return None;
        };
        let period_passed = t - last_t >= REPORT_PERIOD_S; // false for NaN
        if !period_passed {
            return None;
        }
        self.last_t = Some(t);
        let moved = self.last.as_ref() != Some(now);
        self.last = Some(now.clone());
        moved.then(|| now.summary())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn each_reason_has_its_own_budget() {
        let mut l = LogLimits::default();
        for _ in 0..LOG_BURST as usize {
            assert!(l.admit(LogKind::DatagramRejected, 1.0).is_some());
        }
        assert_eq!(l.admit(LogKind::DatagramRejected, 1.0), None);
        // Another reason is not silenced by the flood of the first.
        assert_eq!(l.admit(LogKind::StampAhead, 1.0), Some(0));
        // One second later one more line of the first, saying one was suppressed.
        assert_eq!(l.admit(LogKind::DatagramRejected, 2.0), Some(1));
    }

    #[test]
    fn summary_names_every_moved_counter() {
        let mut r = LinkReport::default();
        r.verifier.bad_tag = 3;
        r.verifier.reflected = 1;
        r.verifier.accepted = 7;
        r.stamp_ahead = 2;
        r.accepted_by = vec![("master1".into(), 7)];
        r.reengaged = 1;
        r.count_disengage(&Reason::MasterTimeout { age_s: 1.5 });
        assert_eq!(
            r.summary(),
            "link rejected 6 (bad_tag=3 reflected=1 stamp_ahead=2); accepted 7 (master1=7); \
             re-engaged 1; disengaged 1 (master_timeout=1)"
        );
    }

    #[test]
    fn periodic_report_only_when_moved() {
        let mut p = PeriodicReport::default();
        let mut r = LinkReport::default();
        assert_eq!(p.due(0.0, &r), None);
        assert_eq!(p.due(59.0, &r), None);
        assert_eq!(p.due(60.0, &r), None); // nothing moved
        r.stamp_stale = 1;
        assert_eq!(p.due(100.0, &r), None); // not a period yet
        assert!(p.due(120.0, &r).unwrap().contains("stamp_stale=1"));
        assert_eq!(p.due(180.0, &r), None);
        assert_eq!(p.due(f64::NAN, &r), None);
    }
}
