//! Stalls of the whole guest, told apart from the programs' own lateness.
//!
//! Under QEMU's emulation each of the guest's CPUs is a thread of the host: when the host gives
//! it no time, everything on that CPU stops, realtime priority or not, while the guest's clock
//! runs on. One SCHED_FIFO 99 thread per CPU, pinned there, sleeps 1 ms at a time; it preempts
//! every program under test, so a wake-up much later than 1 ms means that CPU did not run: a
//! stall of the host, not a missed deadline of the gateway. The realtime tests judge the
//! programs outside those stalls.
//!
//! The same probe measures the guest's timer floor: how late the highest-priority thread wakes
//! on its own CPU. A loop woken every period P by that timer sees spacings P + L(k) - L(k-1),
//! L the lateness: no program at a lower priority can do better (issue #10's TSC1 p99 target).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use dbc::realtime::PeriodStats;
use std::fmt;

/// Most stalls kept (a guest stalled that often has failed the test long before).
const MAX_STALLS: usize = 100_000;

/// One stall: guest CPU `cpu` did not run from `start_unix_s` to `end_unix_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stall {
    /// The guest CPU.
    pub cpu: usize,
    /// When the probe went to sleep, s since the epoch (the clock of candump and the logs).
    pub start_unix_s: f64,
    /// When it woke, s.
    pub end_unix_s: f64,
}

impl Stall {
    /// Length, s.
    pub fn length_s(&self) -> f64 {
        self.end_unix_s - self.start_unix_s
    }

    /// Whether the stall overlaps [a, b].
    pub fn overlaps(&self, a: f64, b: f64) -> bool {
        self.start_unix_s <= b && self.end_unix_s >= a
    }
}

/// What the probe saw.
#[derive(Debug, Clone)]
pub struct StallReport {
    /// The probes' scheduling (`SCHED_FIFO priority 99, …`, or why not) and CPUs.
    pub scheduling: String,
    /// Whether every probe ran at SCHED_FIFO on its own CPU (without that, they prove nothing).
    pub fifo: bool,
    /// Every wake-up later than the threshold.
    pub stalls: Vec<Stall>,
    /// The timer floor seen on each CPU.
    pub floors: Vec<TimerFloor>,
}

/// What the probe's wake-ups on one CPU say about the best a timer-driven loop can do there.
#[derive(Debug, Clone)]
pub struct TimerFloor {
    /// The guest CPU.
    pub cpu: usize,
    /// Lateness of each 1 ms sleep's wake-up (stalls included), s.
    pub lateness: PeriodStats,
    /// The spacing a perfect 10 ms loop on this timer would see: 10 ms + L(k) - L(k-1).
    pub period_10ms: PeriodStats,
}

impl fmt::Display for TimerFloor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (l, p) = (self.lateness.summary(), self.period_10ms.summary());
        write!(
            f,
            "CPU {}: SCHED_FIFO 99 wakes late by p50 {:.3} ms, p99 {:.3} ms, max {:.3} ms over {} \
             sleeps; a perfect 10 ms loop on this timer: period p99 {:.3} ms, max {:.3} ms",
            self.cpu,
            l.p50_s * 1e3,
            l.p99_s * 1e3,
            l.max_s * 1e3,
            l.n,
            p.p99_s * 1e3,
            p.max_s * 1e3
        )
    }
}

/// A 10 ms loop's spacing when its wake-ups are `prev_late_s` and `late_s` late.
fn spacing_10ms(prev_late_s: f64, late_s: f64) -> f64 {
    PERIOD_10MS_S + late_s - prev_late_s
}

/// TSC1's period, s.
const PERIOD_10MS_S: f64 = 0.010;

impl StallReport {
    /// Seconds of [a, b] during which some guest CPU was stalled (the union of the stalls).
    pub fn stalled_in(&self, a: f64, b: f64) -> f64 {
        let mut spans: Vec<(f64, f64)> = self
            .stalls
            .iter()
            .map(|s| (s.start_unix_s.max(a), s.end_unix_s.min(b)))
            .filter(|(x, y)| y > x)
            .collect();
        spans.sort_by(|p, q| p.0.total_cmp(&q.0));
        let (mut total, mut cur): (f64, Option<(f64, f64)>) = (0.0, None);
        for (x, y) in spans {
            cur = match cur {
                Some((cx, cy)) if x <= cy => Some((cx, cy.max(y))),
                Some((cx, cy)) => {
                    total += cy - cx;
                    Some((x, y))
                }
                None => Some((x, y)),
            };
        }
        total + cur.map_or(0.0, |(x, y)| y - x)
    }

    /// The stalls that overlap [a, b].
    pub fn overlapping(&self, a: f64, b: f64) -> Vec<Stall> {
        self.stalls
            .iter()
            .copied()
            .filter(|s| s.overlaps(a, b))
            .collect()
    }
}

/// Running probes, one per guest CPU; [`StallProbe::finish`] stops them.
#[derive(Debug)]
pub struct StallProbe {
    stop: Arc<AtomicBool>,
    handles: Vec<JoinHandle<ProbeResult>>,
}

/// One probe thread's findings: FIFO on its CPU, its scheduling, its stalls, its timer floor.
type ProbeResult = (bool, String, Vec<Stall>, TimerFloor);

/// Pin the calling thread to `cpu`.
fn pin(cpu: usize) -> Result<(), String> {
    use nix::sched::{CpuSet, sched_setaffinity};
    let mut set = CpuSet::new();
    set.set(cpu).map_err(|e| e.to_string())?;
    sched_setaffinity(nix::unistd::Pid::from_raw(0), &set).map_err(|e| e.to_string())
}

impl StallProbe {
    /// Start one SCHED_FIFO 99 thread per CPU, each recording every wake-up more than
    /// `threshold` late.
    pub fn start(threshold: Duration) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let handles = (0..cpus)
            .map(|cpu| {
                let flag = Arc::clone(&stop);
                std::thread::spawn(move || {
                    let pinned = pin(cpu);
                    let rt = dbc::realtime::request_realtime(99);
                    let ok =
                        pinned.is_ok() && matches!(rt, dbc::realtime::RealtimeOutcome::Fifo { .. });
                    let what = match pinned {
                        Ok(()) => format!("CPU {cpu}: {rt}"),
                        Err(e) => format!("CPU {cpu}: not pinned ({e}); {rt}"),
                    };
                    let mut stalls = Vec::new();
                    let mut floor = TimerFloor {
                        cpu,
                        lateness: PeriodStats::new(0.0),
                        period_10ms: PeriodStats::new(PERIOD_10MS_S),
                    };
                    let mut prev_late = None;
                    let nap = Duration::from_millis(1);
                    while !flag.load(Ordering::Relaxed) {
                        let (t0, w0) = (Instant::now(), crate::unix_now());
                        std::thread::sleep(nap);
                        let slept = t0.elapsed();
                        let late = slept.saturating_sub(nap).as_secs_f64();
                        floor.lateness.record(late);
                        if let Some(p) = prev_late {
                            floor.period_10ms.record(spacing_10ms(p, late));
                        }
                        prev_late = Some(late);
                        if slept > nap + threshold && stalls.len() < MAX_STALLS {
                            stalls.push(Stall {
                                cpu,
                                start_unix_s: w0,
                                end_unix_s: crate::unix_now(),
                            });
                        }
                    }
                    (ok, what, stalls, floor)
                })
            })
            .collect();
        Self { stop, handles }
    }

    /// Stop the probes and return what they saw.
    pub fn finish(mut self) -> StallReport {
        self.stop.store(true, Ordering::Relaxed);
        let mut report = StallReport {
            scheduling: String::new(),
            fifo: true,
            stalls: Vec::new(),
            floors: Vec::new(),
        };
        let mut what = Vec::new();
        for h in self.handles.drain(..) {
            let (ok, w, stalls, floor) = h.join().expect("probe thread");
            report.fifo &= ok;
            what.push(w);
            report.stalls.extend(stalls);
            report.floors.push(floor);
        }
        report.scheduling = what.join("; ");
        report
    }
}

impl Drop for StallProbe {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stalled_time_is_clipped_to_the_window() {
        let r = StallReport {
            scheduling: String::new(),
            fifo: true,
            stalls: vec![
                Stall {
                    cpu: 0,
                    start_unix_s: 9.9,
                    end_unix_s: 10.1,
                },
                Stall {
                    cpu: 1,
                    start_unix_s: 12.0,
                    end_unix_s: 12.05,
                },
                // Overlaps the one before on the other CPU: counted once.
                Stall {
                    cpu: 0,
                    start_unix_s: 12.03,
                    end_unix_s: 12.06,
                },
            ],
            floors: Vec::new(),
        };
        assert!((r.stalled_in(10.0, 20.0) - 0.16).abs() < 1e-9);
        assert_eq!(r.overlapping(10.06, 10.2).len(), 1);
        assert_eq!(r.overlapping(10.2, 11.9).len(), 0);
        assert!((r.stalls[1].length_s() - 0.05).abs() < 1e-9);
    }

    #[test]
    fn a_loop_on_a_late_timer_sees_the_change_of_lateness() {
        // On time, then 3 ms late: that period is 13 ms; late by the same again: 10 ms.
        assert!((spacing_10ms(0.0, 0.003) - 0.013).abs() < 1e-12);
        assert!((spacing_10ms(0.003, 0.003) - 0.010).abs() < 1e-12);
        assert!((spacing_10ms(0.003, 0.0) - 0.007).abs() < 1e-12);
    }
}
