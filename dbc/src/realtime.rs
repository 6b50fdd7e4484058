//! Realtime helpers shared by the binaries' control loops (gateway, plant-vcan).
//!
//! - [`request_realtime`]: SCHED_FIFO at a chosen priority plus `mlockall`, where the process
//!   is permitted; otherwise a typed outcome that the caller warns about once and then runs
//!   with normal scheduling. Threads spawned afterwards inherit the policy.
//! - [`DeadlineSchedule`]: a fixed grid of deadlines. A tick that comes late by one or more
//!   whole periods counts them as missed; the command due goes out once, at once, and the grid
//!   is kept (a late tick never pushes the later ones back).
//! - [`PeriodStats`]: the spacing of ticks, p50 / p99 / max, in bounded memory.
//!
//! - [`pin_to_current_cpu`]: keep the calling thread on one CPU, so that the frames and
//!   datagrams it sends on vcan and loopback reach every receiver in the order it sent them
//!   (lockstep runs need it, see the function).
//!
//! Pure logic takes time as an argument; only `request_realtime` and `pin_to_current_cpu`
//! touch the OS.

use std::fmt;
use std::time::{Duration, Instant};

/// What [`request_realtime`] achieved.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RealtimeOutcome {
    /// No realtime priority was asked for (priority 0).
    NotRequested,
    /// SCHED_FIFO at this priority; `memory_locked` tells whether `mlockall` succeeded.
    Fifo {
        /// SCHED_FIFO priority, 1..=99.
        priority: u8,
        /// `mlockall(MCL_CURRENT | MCL_FUTURE)` succeeded.
        memory_locked: bool,
    },
    /// The OS refused; the process runs with normal scheduling.
    NotPermitted {
        /// The priority asked for.
        priority: u8,
        /// What the OS said.
        detail: String,
    },
}

impl fmt::Display for RealtimeOutcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            RealtimeOutcome::NotRequested => write!(f, "normal scheduling"),
            RealtimeOutcome::Fifo {
                priority,
                memory_locked: true,
            } => write!(f, "SCHED_FIFO priority {priority}, memory locked"),
            RealtimeOutcome::Fifo {
                priority,
                memory_locked: false,
            } => write!(
                f,
                "SCHED_FIFO priority {priority}, memory NOT locked (mlockall refused)"
            ),
            RealtimeOutcome::NotPermitted { priority, detail } => write!(
                f,
                "realtime priority {priority} not permitted ({detail}); running with normal scheduling \
                 (run as root, or grant CAP_SYS_NICE / LimitRTPRIO)"
            ),
        }
    }
}

/// Largest SCHED_FIFO priority on Linux.
pub const MAX_FIFO_PRIORITY: u8 = 99;

#[cfg(feature = "realtime")]
/// Put the calling thread (and every thread it spawns later) on SCHED_FIFO at `priority`
/// (1..=99; 0 = leave scheduling alone) and lock the process's memory. Never fails: what the
/// OS refused comes back as [`RealtimeOutcome::NotPermitted`].
pub fn request_realtime(priority: u8) -> RealtimeOutcome {
    use thread_priority::unix::{
        RealtimeThreadSchedulePolicy, ThreadSchedulePolicy, set_thread_priority_and_policy,
        thread_native_id,
    };
    use thread_priority::{ThreadPriority, ThreadPriorityValue};
    if priority == 0 {
        return RealtimeOutcome::NotRequested;
    }
    let p = priority.min(MAX_FIFO_PRIORITY);
    let value = match ThreadPriorityValue::try_from(p) {
        Ok(v) => v,
        Err(e) => {
            return RealtimeOutcome::NotPermitted {
                priority: p,
                detail: e.to_string(),
            };
        }
    };
    if let Err(e) = set_thread_priority_and_policy(
        thread_native_id(),
        ThreadPriority::Crossplatform(value),
        ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo),
    ) {
        return RealtimeOutcome::NotPermitted {
            priority: p,
            detail: e.to_string(),
        };
    }
    let memory_locked = nix::sys::mman::mlockall(
        nix::sys::mman::MlockAllFlags::MCL_CURRENT | nix::sys::mman::MlockAllFlags::MCL_FUTURE,
    )
    .is_ok();
    RealtimeOutcome::Fifo {
        priority: p,
        memory_locked,
    }
}

/// What [`pin_to_current_cpu`] achieved.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PinOutcome {
    /// The calling thread (and the threads it spawns later) now runs on this CPU only.
    Pinned {
        /// The CPU number.
        cpu: usize,
    },
    /// The OS refused; sends may be reordered if the thread migrates.
    Failed {
        /// What the OS said.
        detail: String,
    },
}

impl fmt::Display for PinOutcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            PinOutcome::Pinned { cpu } => write!(f, "pinned to CPU {cpu}"),
            PinOutcome::Failed { detail } => write!(
                f,
                "could not pin to one CPU ({detail}); a send may overtake an earlier one"
            ),
        }
    }
}

#[cfg(feature = "realtime")]
/// Keep the calling thread on the CPU it runs on now.
///
/// vcan (and the loopback device for UDP) hand a sent frame to `netif_rx`, which queues it
/// on the *sending* CPU's backlog; each CPU drains its own backlog. A thread that migrates
/// between two sends can therefore have the second delivered before the first. On one CPU
/// every receiver sees a sender's frames in the order sent, which the lockstep protocol
/// (`dbc::bench_sync`) relies on.
pub fn pin_to_current_cpu() -> PinOutcome {
    use nix::sched::{CpuSet, sched_getcpu, sched_setaffinity};
    use nix::unistd::Pid;
    let cpu = match sched_getcpu() {
        Ok(c) => c,
        Err(e) => {
            return PinOutcome::Failed {
                detail: format!("sched_getcpu: {e}"),
            };
        }
    };
    let mut set = CpuSet::new();
    if let Err(e) = set.set(cpu) {
        return PinOutcome::Failed {
            detail: format!("CPU {cpu}: {e}"),
        };
    }
    match sched_setaffinity(Pid::from_raw(0), &set) {
        Ok(()) => PinOutcome::Pinned { cpu },
        Err(e) => PinOutcome::Failed {
            detail: format!("sched_setaffinity: {e}"),
        },
    }
}

#[cfg(feature = "realtime")]
/// [`pin_to_current_cpu`] for a lockstep node, logged: `lockstep: pinned to CPU n` (info) or
/// why not (warning).
pub fn pin_for_lockstep() -> PinOutcome {
    let p = pin_to_current_cpu();
    match &p {
        PinOutcome::Pinned { .. } => tracing::info!("lockstep: {p}"),
        PinOutcome::Failed { .. } => tracing::warn!("lockstep: {p}"),
    }
    p
}

/// A fixed grid of deadlines `start + k * period`.
#[derive(Debug, Clone)]
pub struct DeadlineSchedule {
    period: Duration,
    next: Instant,
    missed: u64,
}

impl DeadlineSchedule {
    /// The first deadline is `start`.
    pub fn new(start: Instant, period: Duration) -> Self {
        Self {
            period: period.max(Duration::from_micros(1)),
            next: start,
            missed: 0,
        }
    }

    /// The next deadline.
    pub fn next_deadline(&self) -> Instant {
        self.next
    }

    /// The period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Whether the deadline has come at `now`.
    pub fn is_due(&self, now: Instant) -> bool {
        now >= self.next
    }

    /// A tick ran at `now` (at or after the deadline): move to the first grid point after
    /// `now`. Returns how many whole periods were missed (deadlines passed with no tick of
    /// their own); their commands are not repeated.
    pub fn on_tick(&mut self, now: Instant) -> u64 {
        let late = now.saturating_duration_since(self.next);
        let missed = (late.as_nanos() / self.period.as_nanos()) as u64;
        let steps = u32::try_from(missed.saturating_add(1)).unwrap_or(u32::MAX);
        self.next += self.period * steps;
        self.missed = self.missed.saturating_add(missed);
        missed
    }

    /// Change the period (idle / active); the next deadline is `now + period` or the current
    /// one, whichever comes first.
    pub fn set_period(&mut self, period: Duration, now: Instant) {
        let period = period.max(Duration::from_micros(1));
        if period != self.period {
            self.period = period;
            self.next = self.next.min(now + period);
        }
    }

    /// Pull the next deadline in to `at` if that is sooner (a command arrived).
    pub fn advance_to(&mut self, at: Instant) {
        self.next = self.next.min(at);
    }

    /// Periods missed since the start.
    pub fn missed(&self) -> u64 {
        self.missed
    }
}

/// Resolution of [`PeriodStats`]: 10 µs bins.
const BIN_S: f64 = 10e-6;
/// Bins up to 0.5 s; longer spacings land in the last bin (their exact maximum is kept apart).
const BINS: usize = 50_000;

/// Spacing of consecutive ticks: count, p50, p99, max, in bounded memory (a 10 µs histogram).
#[derive(Debug, Clone)]
pub struct PeriodStats {
    bins: Vec<u32>,
    n: u64,
    max_s: f64,
    max_abs_dev: f64,
    sum_abs_dev: f64,
    nominal_s: f64,
    last: Option<f64>,
}

/// A summary of [`PeriodStats`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeriodSummary {
    /// Intervals measured.
    pub n: u64,
    /// Median interval, s.
    pub p50_s: f64,
    /// 99th percentile interval, s.
    pub p99_s: f64,
    /// Longest interval, s.
    pub max_s: f64,
    /// Mean |interval - nominal|, s.
    pub mean_jitter_s: f64,
    /// Largest |interval - nominal|, s.
    pub max_jitter_s: f64,
}

impl fmt::Display for PeriodSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms, mean jitter {:.3} ms over {} periods",
            self.p50_s * 1e3,
            self.p99_s * 1e3,
            self.max_s * 1e3,
            self.mean_jitter_s * 1e3,
            self.n
        )
    }
}

impl PeriodStats {
    /// Statistics of a loop whose nominal period is `nominal_s`.
    pub fn new(nominal_s: f64) -> Self {
        Self {
            bins: vec![0; BINS],
            n: 0,
            max_s: 0.0,
            max_abs_dev: 0.0,
            sum_abs_dev: 0.0,
            nominal_s,
            last: None,
        }
    }

    /// A tick at time `t_s`; the interval since the previous tick is recorded.
    pub fn tick(&mut self, t_s: f64) {
        if let Some(l) = self.last {
            self.record(t_s - l);
        }
        self.last = Some(t_s);
    }

    /// The loop paused (idle ticks are not control periods): the next tick starts afresh.
    pub fn pause(&mut self) {
        self.last = None;
    }

    /// Record one interval, s (negative or non-finite intervals are ignored).
    pub fn record(&mut self, interval_s: f64) {
        if !(interval_s.is_finite() && interval_s >= 0.0) {
            return;
        }
        let bin = ((interval_s / BIN_S) as usize).min(BINS - 1);
        if let Some(b) = self.bins.get_mut(bin) {
            *b = b.saturating_add(1);
        }
        self.n += 1;
        self.max_s = self.max_s.max(interval_s);
        let dev = (interval_s - self.nominal_s).abs();
        self.sum_abs_dev += dev;
        self.max_abs_dev = self.max_abs_dev.max(dev);
    }

    /// The interval below which a fraction `q` (0..=1) of the intervals lie (bin centre), s.
    pub fn quantile(&self, q: f64) -> f64 {
        if self.n == 0 {
            return 0.0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.n as f64).ceil() as u64).max(1);
        let mut seen = 0u64;
        for (i, &c) in self.bins.iter().enumerate() {
            seen += u64::from(c);
            if seen >= rank {
                return ((i as f64 + 0.5) * BIN_S).min(self.max_s);
            }
        }
        self.max_s
    }

    /// Count, p50, p99, max and mean jitter.
    pub fn summary(&self) -> PeriodSummary {
        PeriodSummary {
            n: self.n,
            p50_s: self.quantile(0.5),
            p99_s: self.quantile(0.99),
            max_s: self.max_s,
            mean_jitter_s: if self.n == 0 {
                0.0
            } else {
                self.sum_abs_dev / self.n as f64
            },
            max_jitter_s: self.max_abs_dev,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn on_time_ticks_miss_nothing_and_keep_the_grid() {
        let t0 = Instant::now();
        let p = Duration::from_millis(10);
        let mut s = DeadlineSchedule::new(t0, p);
        for k in 0..100u32 {
            let now = t0 + p * k + Duration::from_micros(300); // a little late, same period
            assert!(s.is_due(now));
            assert_eq!(s.on_tick(now), 0);
            assert_eq!(s.next_deadline(), t0 + p * (k + 1));
        }
        assert_eq!(s.missed(), 0);
    }

    #[test]
    fn a_late_tick_counts_whole_missed_periods_and_runs_once() {
        let t0 = Instant::now();
        let p = Duration::from_millis(10);
        let mut s = DeadlineSchedule::new(t0, p);
        assert_eq!(s.on_tick(t0), 0);
        // Woken 35 ms after the deadline at 10 ms: the deadlines at 20, 30 and 40 ms passed.
        let now = t0 + Duration::from_millis(45);
        assert_eq!(s.on_tick(now), 3);
        assert_eq!(s.next_deadline(), t0 + Duration::from_millis(50));
        assert!(!s.is_due(now));
        assert_eq!(s.missed(), 3);
    }

    #[test]
    fn period_change_and_advance_pull_the_deadline_in_only() {
        let t0 = Instant::now();
        let mut s = DeadlineSchedule::new(t0, Duration::from_millis(100));
        s.on_tick(t0);
        assert_eq!(s.next_deadline(), t0 + Duration::from_millis(100));
        s.set_period(Duration::from_millis(10), t0 + Duration::from_millis(5));
        assert_eq!(s.next_deadline(), t0 + Duration::from_millis(15));
        s.advance_to(t0 + Duration::from_millis(7));
        assert_eq!(s.next_deadline(), t0 + Duration::from_millis(7));
        s.advance_to(t0 + Duration::from_millis(9));
        assert_eq!(s.next_deadline(), t0 + Duration::from_millis(7));
    }

    #[test]
    fn stats_give_percentiles_within_a_bin() {
        let mut st = PeriodStats::new(0.01);
        // 990 periods of 10 ms, 9 of 12 ms, one of 52 ms.
        let mut t = 0.0;
        st.tick(t);
        for i in 0..1000 {
            t += if i == 500 {
                0.052
            } else if i % 100 == 7 && i < 900 {
                0.012
            } else {
                0.010
            };
            st.tick(t);
        }
        let s = st.summary();
        assert_eq!(s.n, 1000);
        assert!((s.p50_s - 0.010).abs() <= 1e-5, "{s}");
        assert!((s.p99_s - 0.010).abs() <= 1e-5, "{s}");
        assert!((s.max_s - 0.052).abs() < 1e-12, "{s}");
        assert!(st.quantile(0.995) > 0.0115, "{}", st.quantile(0.995));
        assert!(s.mean_jitter_s > 0.0);
        assert!((s.max_jitter_s - 0.042).abs() < 1e-12, "{s}");
    }

    #[test]
    fn stats_ignore_bad_intervals_and_pause_breaks_the_chain() {
        let mut st = PeriodStats::new(0.01);
        st.record(f64::NAN);
        st.record(-1.0);
        st.tick(0.0);
        st.pause();
        st.tick(5.0); // not a 5 s period: the loop was idle
        st.tick(5.01);
        let s = st.summary();
        assert_eq!(s.n, 1);
        assert!(s.max_s < 0.011);
        assert_eq!(PeriodStats::new(0.01).summary().p99_s, 0.0);
    }

    #[cfg(feature = "realtime")]
    #[test]
    fn pinning_leaves_the_thread_one_cpu_and_a_spawned_thread_inherits_it() {
        use nix::sched::{sched_getaffinity, sched_getcpu};
        use nix::unistd::Pid;
        // A thread of its own, so the test harness's threads keep their CPUs.
        let (cpu, inherited) = std::thread::spawn(|| {
            let PinOutcome::Pinned { cpu } = pin_to_current_cpu() else {
                panic!("pinning failed");
            };
            let allowed = |set: &nix::sched::CpuSet| {
                (0..nix::sched::CpuSet::count())
                    .filter(|&i| set.is_set(i).unwrap_or(false))
                    .collect::<Vec<_>>()
            };
            let mine = allowed(&sched_getaffinity(Pid::from_raw(0)).unwrap());
            assert_eq!(mine, vec![cpu]);
            assert_eq!(sched_getcpu().unwrap(), cpu);
            let child =
                std::thread::spawn(move || allowed(&sched_getaffinity(Pid::from_raw(0)).unwrap()))
                    .join()
                    .unwrap();
            (cpu, child)
        })
        .join()
        .unwrap();
        assert_eq!(inherited, vec![cpu]);
        assert_eq!(PinOutcome::Pinned { cpu: 1 }.to_string(), "pinned to CPU 1");
    }

    #[cfg(feature = "realtime")]
    #[test]
    fn priority_zero_is_not_requested() {
        assert_eq!(request_realtime(0), RealtimeOutcome::NotRequested);
    }
}
