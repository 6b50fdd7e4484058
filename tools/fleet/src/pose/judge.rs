//! The 1 s rule: the master broadcasts `M` at 2 Hz from the newest valid fix only.
//!
//! A fix older than [`MAX_FIX_AGE_S`] at a broadcast slot (judged on the master's own clock,
//! from the fix's receipt), or a newest report that says "no fix", makes the slot silent: the
//! first such slot is a stop (a warning and a counter), so that every slave times out into
//! its safe state (the link timeout, docs/link.md) instead of following a frozen pose. The
//! first slot with a fresh valid fix again is a resume.
//!
//! A fix is broadcast once: a slot whose newest fix already went out (a receiver slower than
//! 2 Hz) sends nothing, since every slave refuses a stamp not newer than the last one it took
//! (`gateway::control::master_predictor`, `OutOfOrderStatus`) and re-sending would only be
//! counted there; it is neither a stop nor a silence.

use super::{Fix, FixEvent, NoFixReason};

/// Oldest fix broadcast, s (time of receipt to the broadcast slot).
pub const MAX_FIX_AGE_S: f64 = 1.0;
/// Broadcast period, s (2 Hz, the paper's Sec. 2.2).
pub const PERIOD_S: f64 = 0.5;

/// Why a slot is silent.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Silence {
    /// No fix received yet.
    NoFixYet,
    /// The newest fix is this old, s.
    Stale {
        /// Age at the slot, s.
        age_s: f64,
    },
    /// The newest report says no fix.
    NoFix(NoFixReason),
}

impl std::fmt::Display for Silence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Silence::NoFixYet => f.write_str("no fix yet"),
            Silence::Stale { age_s } => write!(
                f,
                "the newest fix is {age_s:.2} s old (more than {MAX_FIX_AGE_S} s)"
            ),
            Silence::NoFix(why) => write!(f, "{why}"),
        }
    }
}

/// The decision at one moment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Not a broadcast slot.
    Wait,
    /// Broadcast this fix; `resumed` on the first slot after a silence.
    Broadcast {
        /// The fix.
        fix: Fix,
        /// The broadcast resumes after a stop.
        resumed: bool,
    },
    /// The newest fix is fresh but already went out at an earlier slot: nothing to send.
    AlreadySent,
    /// A silent slot; `stopped` on the first one after broadcasting.
    Silent {
        /// Why.
        why: Silence,
        /// The broadcast stops here.
        stopped: bool,
    },
}

/// The judge's counters, for the exit summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct JudgeCounters {
    /// Valid fixes taken.
    pub fixes: u64,
    /// No-fix reports taken.
    pub no_fix_reports: u64,
    /// Reports older than the newest one, ignored.
    pub out_of_order: u64,
    /// Slots broadcast.
    pub broadcasts: u64,
    /// Slots silent.
    pub silent_slots: u64,
    /// Slots whose fresh fix had already gone out.
    pub already_sent: u64,
    /// Stops because the newest fix was too old.
    pub stops_stale: u64,
    /// Stops because the source said no fix.
    pub stops_no_fix: u64,
    /// Resumes after a stop.
    pub resumes: u64,
}

/// Newest report, slot grid and state.
#[derive(Debug, Clone)]
pub struct Judge {
    newest: Option<FixEvent>,
    /// Receipt time of the last fix broadcast.
    last_sent_s: Option<f64>,
    next_slot_s: f64,
    broadcasting: bool,
    ever_broadcast: bool,
    counters: JudgeCounters,
}

impl Judge {
    /// The first slot at `start_s` (master clock).
    pub fn new(start_s: f64) -> Self {
        Self {
            newest: None,
            last_sent_s: None,
            next_slot_s: start_s,
            broadcasting: false,
            ever_broadcast: false,
            counters: JudgeCounters::default(),
        }
    }

    /// Counters so far.
    pub fn counters(&self) -> JudgeCounters {
        self.counters
    }

    /// The next broadcast slot, s.
    pub fn next_slot_s(&self) -> f64 {
        self.next_slot_s
    }

    /// The newest report.
    pub fn newest(&self) -> Option<FixEvent> {
        self.newest
    }

    /// Take a source's report; one received before the newest is ignored (counted).
    pub fn on_event(&mut self, e: FixEvent) {
        if self.newest.is_some_and(|n| e.received_s() < n.received_s()) {
            self.counters.out_of_order += 1;
            return;
        }
        match e {
            FixEvent::Valid(_) => self.counters.fixes += 1,
            FixEvent::NoFix { .. } => self.counters.no_fix_reports += 1,
        }
        self.newest = Some(e);
    }

    /// What to do at `now` (s, master clock): at each slot of the 2 Hz grid, broadcast the
    /// newest fix if it is valid and at most [`MAX_FIX_AGE_S`] old, else stay silent.
    pub fn decide(&mut self, now: f64) -> Decision {
        if now < self.next_slot_s {
            return Decision::Wait;
        }
        self.next_slot_s += PERIOD_S;
        if self.next_slot_s <= now {
            // Far behind (a stalled host): the next slot from now, no burst.
            self.next_slot_s = now + PERIOD_S;
        }
        let verdict = match self.newest {
            None => Err(Silence::NoFixYet),
            Some(FixEvent::NoFix { why, .. }) => Err(Silence::NoFix(why)),
            Some(FixEvent::Valid(fix)) => {
                let age_s = now - fix.received_s;
                if age_s <= MAX_FIX_AGE_S {
                    Ok(fix)
                } else {
                    Err(Silence::Stale { age_s })
                }
            }
        };
        match verdict {
            Ok(fix) if self.last_sent_s.is_some_and(|s| fix.received_s <= s) => {
                self.counters.already_sent += 1;
                Decision::AlreadySent
            }
            Ok(fix) => {
                self.last_sent_s = Some(fix.received_s);
                self.counters.broadcasts += 1;
                let resumed = !self.broadcasting && self.ever_broadcast;
                if resumed {
                    self.counters.resumes += 1;
                }
                self.broadcasting = true;
                self.ever_broadcast = true;
                Decision::Broadcast { fix, resumed }
            }
            Err(why) => {
                self.counters.silent_slots += 1;
                let stopped = self.broadcasting;
                if stopped {
                    match why {
                        Silence::NoFix(_) => self.counters.stops_no_fix += 1,
                        _ => self.counters.stops_stale += 1,
                    }
                }
                self.broadcasting = false;
                Decision::Silent { why, stopped }
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;

    fn fix(t: f64) -> FixEvent {
        FixEvent::Valid(Fix::new(43.0, 141.0, 90.0, 1.0, t).unwrap())
    }

    /// Slots every 10 ms of simulated time from `from` to `to`: (slot time, decision).
    fn slots(j: &mut Judge, from: f64, to: f64) -> Vec<(f64, Decision)> {
        let mut out = Vec::new();
        let mut k = (from * 100.0).round() as i64;
        while (k as f64) / 100.0 <= to + 1e-9 {
            let t = k as f64 / 100.0;
            let d = j.decide(t);
            if d != Decision::Wait {
                out.push((t, d));
            }
            k += 1;
        }
        out
    }

    #[test]
    fn silent_until_the_first_fix_then_on_the_2_hz_grid() {
        let mut j = Judge::new(0.0);
        assert_eq!(
            j.decide(0.0),
            Decision::Silent {
                why: Silence::NoFixYet,
                stopped: false
            }
        );
        j.on_event(fix(0.3));
        let s = slots(&mut j, 0.01, 1.2);
        let times: Vec<f64> = s.iter().map(|(t, _)| *t).collect();
        assert_eq!(times, [0.5, 1.0]);
        assert!(matches!(s[0].1, Decision::Broadcast { resumed: false, .. }));
        assert_eq!(s[1].1, Decision::AlreadySent);
    }

    #[test]
    fn a_fix_is_broadcast_once_and_the_broadcast_stops_when_it_is_over_1_s_old() {
        let mut j = Judge::new(0.0);
        j.on_event(fix(0.0));
        // Slot 0 sends it; 0.5 and 1.0 (age 1.0 s exactly: still fresh) have nothing new;
        // 1.5 stops.
        let s = slots(&mut j, 0.0, 2.0);
        let kinds: Vec<(f64, &str)> = s
            .iter()
            .map(|(t, d)| {
                let k = match d {
                    Decision::Broadcast { .. } => "sent",
                    Decision::AlreadySent => "already sent",
                    Decision::Silent { stopped: true, .. } => "stop",
                    Decision::Silent { .. } => "silent",
                    Decision::Wait => "wait",
                };
                (*t, k)
            })
            .collect();
        assert_eq!(
            kinds,
            [
                (0.0, "sent"),
                (0.5, "already sent"),
                (1.0, "already sent"),
                (1.5, "stop"),
                (2.0, "silent")
            ]
        );
        assert!(matches!(
            s[3].1,
            Decision::Silent {
                why: Silence::Stale { .. },
                stopped: true
            }
        ));
        // A fresh fix resumes.
        j.on_event(fix(2.2));
        assert!(matches!(
            j.decide(2.5),
            Decision::Broadcast { resumed: true, .. }
        ));
        let c = j.counters();
        assert_eq!(
            (
                c.broadcasts,
                c.already_sent,
                c.silent_slots,
                c.stops_stale,
                c.resumes
            ),
            (2, 2, 2, 1, 1)
        );
    }

    #[test]
    fn a_fix_1_s_old_goes_out_and_one_a_microsecond_older_does_not() {
        for (slot, sent) in [(1.0, true), (1.0 + 1e-6, false)] {
            let mut j = Judge::new(slot);
            j.on_event(fix(0.0));
            assert_eq!(
                matches!(j.decide(slot), Decision::Broadcast { .. }),
                sent,
                "slot {slot}"
            );
        }
    }

    #[test]
    fn every_new_fix_goes_out_at_the_next_slot() {
        let mut j = Judge::new(0.0);
        for k in 0..20 {
            let t = f64::from(k) * 0.5;
            j.on_event(fix(t - 0.2_f64.min(t)));
            assert!(
                matches!(j.decide(t), Decision::Broadcast { .. }),
                "slot {t}"
            );
        }
        assert_eq!(j.counters().broadcasts, 20);
    }

    #[test]
    fn no_fix_stops_at_the_next_slot_and_a_late_report_is_ignored() {
        let mut j = Judge::new(0.0);
        j.on_event(fix(0.0));
        assert!(matches!(j.decide(0.0), Decision::Broadcast { .. }));
        j.on_event(FixEvent::NoFix {
            received_s: 0.2,
            why: NoFixReason::GpsdMode(1),
        });
        // A valid fix received before the no-fix (reordered) does not undo it.
        j.on_event(fix(0.1));
        assert_eq!(
            j.decide(0.5),
            Decision::Silent {
                why: Silence::NoFix(NoFixReason::GpsdMode(1)),
                stopped: true
            }
        );
        let c = j.counters();
        assert_eq!((c.stops_no_fix, c.out_of_order), (1, 1));
    }

    #[test]
    fn a_stalled_host_does_not_burst() {
        let mut j = Judge::new(0.0);
        j.on_event(fix(0.0));
        assert!(matches!(j.decide(0.0), Decision::Broadcast { .. }));
        // 10 s late: one slot, then the grid from there.
        j.on_event(fix(10.0));
        assert!(matches!(j.decide(10.0), Decision::Broadcast { .. }));
        assert_eq!(j.decide(10.1), Decision::Wait);
        assert!((j.next_slot_s() - 10.5).abs() < 1e-9);
    }

    /// Whatever the reports and their times, nothing older than 1 s, nor anything after a
    /// no-fix, is ever broadcast, and no fix twice.
    #[test]
    fn never_a_stale_fix_property() {
        use proptest::prelude::*;
        proptest!(|(events in proptest::collection::vec((0.0f64..20.0, any::<bool>()), 0..40))| {
            let mut events = events;
            events.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut j = Judge::new(0.0);
            let mut i = 0;
            let mut last_sent: Option<f64> = None;
            for k in 0..2100 {
                let t = f64::from(k) / 100.0;
                while i < events.len() && events[i].0 <= t {
                    let (at, valid) = events[i];
                    j.on_event(if valid { fix(at) } else {
                        FixEvent::NoFix { received_s: at, why: NoFixReason::GpsdMode(0) }
                    });
                    i += 1;
                }
                if let Decision::Broadcast { fix, .. } = j.decide(t) {
                    prop_assert!(t - fix.received_s <= MAX_FIX_AGE_S);
                    prop_assert!(matches!(j.newest(), Some(FixEvent::Valid(_))));
                    // Each fix once: stamps strictly increase, as the slaves require.
                    prop_assert!(last_sent.is_none_or(|l| fix.received_s > l));
                    last_sent = Some(fix.received_s);
                }
            }
        });
    }
}
