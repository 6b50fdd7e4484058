//! Transmit confirmation: every frame the gateway hands to the bus must come back as its own
//! echo (SocketCAN `CAN_RAW_RECV_OWN_MSGS`; the embedded bus offers the same). A command frame
//! (TSC1, TC1, guidance command) whose echo does not arrive within the bound counts as lost; a
//! run of lost commands means the commands are not reaching the bus, and the slave goes to
//! the safe state. The write-to-echo time is kept in a bounded histogram (p50 / p99 / max).
//!
//! Pure logic: time is passed in; the bus and its clock live in the binaries.

use dbc::Frame;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Settings (`[transmit]` in the configuration file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TransmitConfig {
    /// Trip on a run of lost commands (off only for a bus without echo). Echoes are recognised
    /// as ours either way, so a socket with own-frame reception never mistakes them for another
    /// node's frames.
    pub confirm: bool,
    /// A frame whose echo has not arrived this long after it was handed to the bus is lost, s.
    pub echo_timeout_s: f64,
    /// This many command frames lost in a row (no confirmed one between) -> safe state.
    pub max_lost_in_row: u32,
}

impl Default for TransmitConfig {
    fn default() -> Self {
        Self {
            confirm: true,
            echo_timeout_s: 0.1,
            max_lost_in_row: 10,
        }
    }
}

impl TransmitConfig {
    /// The longest time from the moment frames stop reaching the bus to the safe state, s, with
    /// commands sent at least every `command_period_s` (TSC1: 10 ms) and checked every control
    /// period: up to one period to the next command, the run of `max_lost_in_row` commands, the
    /// echo timeout of the last, and the control period that sees it.
    pub fn detection_bound_s(&self, command_period_s: f64, control_period_s: f64) -> f64 {
        self.echo_timeout_s
            + f64::from(self.max_lost_in_row.max(1)) * command_period_s
            + control_period_s
    }
}

/// Commands are not reaching the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LostRun {
    /// Command frames lost in a row.
    pub lost_in_row: u32,
    /// Time the first of them was handed to the bus, s.
    pub since_t: f64,
}

/// Write-to-echo latency figures, s.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LatencySummary {
    /// Echoes measured.
    pub n: u64,
    /// Median.
    pub p50_s: f64,
    /// 99th percentile.
    pub p99_s: f64,
    /// Largest.
    pub max_s: f64,
}

/// Counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ConfirmationCounts {
    /// Frames handed to the bus and tracked.
    pub sent: u64,
    /// Echoes matched.
    pub confirmed: u64,
    /// Command frames lost (no echo within the bound).
    pub lost_commands: u64,
    /// Other frames (network management) lost.
    pub lost_other: u64,
    /// Frames not tracked because too many were pending (bounded memory).
    pub untracked: u64,
    /// Echoes that arrived after their frame had been counted lost (a stalled host, not a
    /// lost frame): still ours, never taken for another node's frame.
    pub late: u64,
}

#[derive(Debug, Clone, Copy)]
struct Pending {
    frame: Frame,
    sent_t: f64,
    command: bool,
}

/// Most frames awaiting their echo (at 10 ms TSC1 + claims this is seconds of traffic).
pub const MAX_PENDING: usize = 512;
/// Most frames remembered after they were counted lost, so a late echo is still known as ours.
pub const MAX_LATE: usize = 64;

/// Microsecond buckets below 1 ms, then 10 us buckets to 100 ms; one overflow bucket.
const FINE_BUCKETS: usize = 1000;
const COARSE_BUCKETS: usize = 9900;
const BUCKETS: usize = FINE_BUCKETS + COARSE_BUCKETS + 1;

/// A bounded histogram of latencies.
#[derive(Debug, Clone)]
struct Histogram {
    counts: Vec<u64>,
    n: u64,
    max_s: f64,
}

impl Histogram {
    fn new() -> Self {
        Self {
            counts: vec![0; BUCKETS],
            n: 0,
            max_s: 0.0,
        }
    }

    fn bucket(latency_s: f64) -> usize {
        let us = (latency_s.max(0.0) * 1e6).floor();
        if us < FINE_BUCKETS as f64 {
            us as usize
        } else {
            let coarse = ((us - FINE_BUCKETS as f64) / 10.0).floor();
            if coarse < COARSE_BUCKETS as f64 {
                FINE_BUCKETS + coarse as usize
            } else {
                BUCKETS - 1
            }
        }
    }

    /// Upper edge of a bucket, s.
    fn upper_s(b: usize) -> f64 {
        if b >= BUCKETS - 1 {
            f64::INFINITY
        } else if b < FINE_BUCKETS {
            (b as f64 + 1.0) * 1e-6
        } else {
            (FINE_BUCKETS as f64 + (b - FINE_BUCKETS) as f64 * 10.0 + 10.0) * 1e-6
        }
    }

    fn add(&mut self, latency_s: f64) {
        if !latency_s.is_finite() {
            return;
        }
        let l = latency_s.max(0.0);
        if let Some(c) = self.counts.get_mut(Self::bucket(l)) {
            *c += 1;
        }
        self.n += 1;
        self.max_s = self.max_s.max(l);
    }

    /// The `q` quantile (0..1), as the upper edge of its bucket, never above the maximum.
    fn quantile(&self, q: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let rank = ((q * self.n as f64).ceil() as u64).clamp(1, self.n);
        let mut seen = 0;
        for (b, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return Self::upper_s(b).min(self.max_s);
            }
        }
        self.max_s
    }
}

/// Matches frames handed to the bus with their echoes.
#[derive(Debug, Clone)]
pub struct TransmitConfirmation {
    cfg: TransmitConfig,
    pending: VecDeque<Pending>,
    overdue: VecDeque<Pending>,
    lost_in_row: u32,
    first_lost_t: Option<f64>,
    counts: ConfirmationCounts,
    latency: Histogram,
}

impl TransmitConfirmation {
    /// A new tracker.
    pub fn new(cfg: TransmitConfig) -> Self {
        Self {
            cfg,
            pending: VecDeque::new(),
            overdue: VecDeque::new(),
            lost_in_row: 0,
            first_lost_t: None,
            counts: ConfirmationCounts::default(),
            latency: Histogram::new(),
        }
    }

    /// Settings.
    pub fn config(&self) -> TransmitConfig {
        self.cfg
    }

    /// A frame handed to the bus at `t`; `command` for TSC1 / TC1 / guidance command.
    pub fn on_sent(&mut self, frame: &Frame, t: f64, command: bool) {
        if self.pending.len() >= MAX_PENDING {
            self.counts.untracked += 1;
            return;
        }
        self.counts.sent += 1;
        self.pending.push_back(Pending {
            frame: *frame,
            sent_t: t,
            command,
        });
    }

    /// A frame received at `t`. `true` when it is the echo of one we sent (then it is ours and
    /// nothing else should take it as another node's frame).
    pub fn on_received(&mut self, frame: &Frame, t: f64) -> bool {
        let found = match self.pending.iter().position(|p| p.frame == *frame) {
            Some(i) => self.pending.remove(i),
            None => {
                let late = self
                    .overdue
                    .iter()
                    .position(|p| p.frame == *frame)
                    .and_then(|i| self.overdue.remove(i));
                if late.is_some() {
                    self.counts.late += 1;
                }
                late
            }
        };
        let Some(p) = found else {
            return false;
        };
        self.counts.confirmed += 1;
        self.latency.add(t - p.sent_t);
        if p.command {
            self.lost_in_row = 0;
            self.first_lost_t = None;
        }
        true
    }

    /// Expire frames whose echo is overdue at `t`; `Some` once the run of lost commands reaches
    /// the configured length (and for as long as it lasts).
    pub fn poll(&mut self, t: f64) -> Option<LostRun> {
        while let Some(p) = self.pending.front() {
            if t - p.sent_t <= self.cfg.echo_timeout_s + 1e-9 {
                break;
            }
            let Some(p) = self.pending.pop_front() else {
                break;
            };
            if p.command {
                self.counts.lost_commands += 1;
                self.lost_in_row = self.lost_in_row.saturating_add(1);
                self.first_lost_t.get_or_insert(p.sent_t);
            } else {
                self.counts.lost_other += 1;
            }
            if self.overdue.len() >= MAX_LATE {
                self.overdue.pop_front();
            }
            self.overdue.push_back(p);
        }
        self.lost_run()
    }

    /// The run of lost commands, once it has reached the configured length (no expiry here).
    pub fn lost_run(&self) -> Option<LostRun> {
        if self.cfg.confirm && self.lost_in_row >= self.cfg.max_lost_in_row.max(1) {
            Some(LostRun {
                lost_in_row: self.lost_in_row,
                since_t: self.first_lost_t.unwrap_or(0.0),
            })
        } else {
            None
        }
    }

    /// Whether `frame` is awaiting its echo, or was counted lost recently (it would be taken as
    /// ours).
    pub fn is_pending(&self, frame: &Frame) -> bool {
        self.pending
            .iter()
            .chain(self.overdue.iter())
            .any(|p| p.frame == *frame)
    }

    /// Forget the run of lost commands (after the safe state was entered: a new engagement
    /// starts counting afresh). Pending frames stay tracked.
    pub fn reset_run(&mut self) {
        self.lost_in_row = 0;
        self.first_lost_t = None;
    }

    /// Command frames lost in a row now.
    pub fn lost_in_row(&self) -> u32 {
        self.lost_in_row
    }

    /// Counters.
    pub fn counts(&self) -> ConfirmationCounts {
        self.counts
    }

    /// Write-to-echo latency so far.
    pub fn latency(&self) -> LatencySummary {
        LatencySummary {
            n: self.latency.n,
            p50_s: self.latency.quantile(0.5),
            p99_s: self.latency.quantile(0.99),
            max_s: self.latency.max_s,
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn f(id: u32, b: u8) -> Frame {
        Frame::extended(id, &[b; 8]).unwrap()
    }

    #[test]
    fn an_echo_confirms_its_frame_and_is_measured() {
        let mut c = TransmitConfirmation::new(TransmitConfig::default());
        c.on_sent(&f(1, 0), 1.0, true);
        assert!(
            !c.on_received(&f(1, 1), 1.0001),
            "other data is not our echo"
        );
        assert!(c.on_received(&f(1, 0), 1.0002));
        assert!(!c.on_received(&f(1, 0), 1.0003), "one echo per frame");
        assert_eq!(c.counts().confirmed, 1);
        let l = c.latency();
        assert_eq!(l.n, 1);
        assert!((l.max_s - 0.0002).abs() < 1e-9, "{l:?}");
        assert!((l.p50_s - 0.0002).abs() < 1.5e-6, "{l:?}");
        assert_eq!(c.poll(5.0), None);
    }

    #[test]
    fn a_run_of_lost_commands_trips_and_a_confirmed_one_ends_the_run() {
        let cfg = TransmitConfig {
            confirm: true,
            echo_timeout_s: 0.05,
            max_lost_in_row: 3,
        };
        let mut c = TransmitConfirmation::new(cfg);
        for k in 0..2 {
            c.on_sent(&f(1, k), 0.01 * f64::from(k), true);
        }
        // Network management lost does not count toward the run.
        c.on_sent(&f(2, 0), 0.0, false);
        assert_eq!(c.poll(0.2), None);
        assert_eq!(c.lost_in_row(), 2);
        assert_eq!(c.counts().lost_other, 1);
        c.on_sent(&f(1, 9), 0.2, true);
        assert!(c.on_received(&f(1, 9), 0.2));
        assert_eq!(c.lost_in_row(), 0);
        for k in 0..3 {
            c.on_sent(&f(1, k), 1.0 + 0.01 * f64::from(k), true);
        }
        // Not yet overdue at the bound itself.
        assert_eq!(c.poll(1.05), None);
        assert_eq!(
            c.poll(1.0701),
            Some(LostRun {
                lost_in_row: 3,
                since_t: 1.0
            })
        );
        c.reset_run();
        assert_eq!(c.poll(2.0), None);
    }

    #[test]
    fn a_late_echo_is_still_ours_and_ends_the_run() {
        let cfg = TransmitConfig {
            confirm: true,
            echo_timeout_s: 0.05,
            max_lost_in_row: 3,
        };
        let mut c = TransmitConfirmation::new(cfg);
        c.on_sent(&f(1, 1), 0.0, true);
        c.on_sent(&f(1, 2), 0.0, true);
        assert_eq!(c.poll(0.2), None);
        assert_eq!(c.lost_in_row(), 2);
        assert!(c.is_pending(&f(1, 1)));
        // The host stalled: the echoes arrive after the bound.
        assert!(c.on_received(&f(1, 1), 0.21));
        assert_eq!(c.lost_in_row(), 0);
        assert_eq!(c.counts().late, 1);
        assert!((c.latency().max_s - 0.21).abs() < 1e-9);
        assert!(!c.on_received(&f(1, 1), 0.22), "one echo per frame");
    }

    #[test]
    fn off_never_trips_but_still_knows_its_echoes_and_pending_stays_bounded() {
        let mut c = TransmitConfirmation::new(TransmitConfig {
            confirm: false,
            ..TransmitConfig::default()
        });
        c.on_sent(&f(1, 0), 0.0, true);
        assert!(
            c.on_received(&f(1, 0), 0.0),
            "an echo is ours even when off"
        );
        for k in 0..20 {
            c.on_sent(&f(1, k), 0.0, true);
        }
        assert_eq!(c.poll(10.0), None);
        assert_eq!(c.lost_run(), None);
        let mut c = TransmitConfirmation::new(TransmitConfig::default());
        for k in 0..(MAX_PENDING as u32 + 10) {
            c.on_sent(&f(k, 0), 0.0, false);
        }
        assert_eq!(c.counts().untracked, 10);
    }

    #[test]
    fn percentiles_come_from_the_histogram() {
        let mut h = Histogram::new();
        for k in 1..=100 {
            h.add(f64::from(k) * 1e-5); // 10 us .. 1 ms
        }
        assert!(
            (h.quantile(0.5) - 0.0005).abs() < 2e-6,
            "{}",
            h.quantile(0.5)
        );
        assert!((h.quantile(0.99) - 0.00099).abs() < 2e-6);
        assert_eq!(h.max_s, 0.001);
        h.add(5.0);
        assert_eq!(Histogram::bucket(5.0), BUCKETS - 1);
        assert_eq!(h.quantile(1.0), 5.0);
        assert_eq!(
            TransmitConfig::default().detection_bound_s(0.01, 0.01),
            0.1 + 10.0 * 0.01 + 0.01
        );
    }
}
