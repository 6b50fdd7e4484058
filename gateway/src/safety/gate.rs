//! The safety gate, modelled on openpilot's panda safety: silent until engaged by a fresh
//! command; every outgoing frame passes a whitelist; every command passes absolute and rate
//! limits; any fault disengages to the safe state (stopped, neutral, straight) and says why.

use std::fmt;

/// Why the gate is not engaged.
/// Why the gateway process stops (every way out releases the tractor first).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopCause {
    /// A signal: SIGTERM (systemd's stop), SIGINT (Ctrl-C), SIGHUP.
    Signal(&'static str),
    /// An internal fatal error (the error is logged beside).
    FatalError,
    /// `--duration` ran out.
    DurationOver,
    /// The bench clock ended the lockstep run.
    BenchEnded,
}

impl fmt::Display for StopCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopCause::Signal(name) => write!(f, "{name}"),
            StopCause::FatalError => write!(f, "fatal error"),
            StopCause::DurationOver => write!(f, "--duration over"),
            StopCause::BenchEnded => write!(f, "bench clock ended the run"),
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum Reason {
    /// The master sent CS.
    StopCommand,
    /// GOTO reached its target.
    Arrived,
    /// The master's status is older than the timeout.
    MasterTimeout {
        /// Age of the newest status, s (infinite if none).
        age_s: f64,
    },
    /// A feedback message is missing or older than 3x its period.
    FeedbackStale {
        /// Message name.
        message: &'static str,
        /// Time since it last arrived, s (infinite if it never did).
        age_s: f64,
        /// The limit it passed: 3x its period, s.
        limit_s: f64,
    },
    /// A feedback frame came from a source other than the ECU that claimed that role.
    WrongSource {
        /// Message name.
        message: &'static str,
        /// Source address seen.
        source: u8,
    },
    /// The controller reported bus-off.
    BusOff,
    /// The CAN interface went down or disappeared.
    InterfaceLost,
    /// The steering reports a curvature the vehicle's motion does not show.
    MotionMismatch(crate::safety::MotionMismatch),
    /// GNSS position frozen while the wheels turn.
    GnssFrozen {
        /// Wheel speed, m/s.
        wheel_speed_mps: f64,
        /// Distance moved in the window, m.
        moved_m: f64,
    },
    /// Our address claim does not stand (lost, contested, not yet 250 ms old).
    NoAddress,
    /// The controller rejected its input.
    ControlFault(String),
    /// The process is stopping.
    Shutdown(StopCause),
    /// Command frames handed to the bus did not come back as their own echo.
    CommandsNotReachingBus {
        /// Command frames lost in a row.
        lost_in_row: u32,
        /// Since the first of them was sent, s.
        for_s: f64,
    },
    /// An actuator does not obey its command (sustained).
    ActuatorImplausible(crate::safety::actuator_plausibility::Violation),
    /// The operator took over, or the steering system left guidance (AGMI).
    OperatorOverride(crate::safety::operator_override::OverrideCause),
    /// A frame about to be sent failed the transmit check (it was not sent).
    TxCheck(crate::safety::TxViolation),
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Reason::StopCommand => write!(f, "stop command (CS) from a master or supervisor id"),
            Reason::Arrived => write!(f, "GOTO target reached"),
            Reason::MasterTimeout { age_s } => write!(f, "master status {age_s:.2} s old"),
            Reason::FeedbackStale {
                message,
                age_s,
                limit_s,
            } => write!(
                f,
                "feedback {message} stale: newest {:.1} ms old, limit {:.1} ms",
                age_s * 1e3,
                limit_s * 1e3
            ),
            Reason::WrongSource { message, source } => {
                write!(f, "{message} from unexpected source address 0x{source:02X}")
            }
            Reason::BusOff => write!(f, "CAN bus-off"),
            Reason::InterfaceLost => write!(f, "CAN interface down or gone"),
            Reason::MotionMismatch(m) => write!(
                f,
                "steering report contradicts the motion: reported curvature {:.4} 1/m, \
                 GNSS heading rate over speed {:.4} 1/m for {:.2} s",
                m.reported_per_m, m.motion_per_m, m.for_s
            ),
            Reason::GnssFrozen {
                wheel_speed_mps,
                moved_m,
            } => {
                write!(
                    f,
                    "GNSS frozen: moved {moved_m:.3} m while wheels at {wheel_speed_mps:.2} m/s"
                )
            }
            Reason::NoAddress => write!(f, "J1939 address claim does not stand"),
            Reason::ControlFault(e) => write!(f, "controller fault: {e}"),
            Reason::Shutdown(cause) => write!(f, "gateway stopping ({cause})"),
            Reason::CommandsNotReachingBus { lost_in_row, for_s } => write!(
                f,
                "commands not reaching the bus: {lost_in_row} command frames without their echo over {for_s:.3} s"
            ),
            Reason::ActuatorImplausible(v) => write!(f, "actuator implausible: {v}"),
            Reason::OperatorOverride(c) => write!(f, "operator override: {c}"),
            Reason::TxCheck(v) => write!(f, "transmit check {}: {v}", v.check()),
        }
    }
}

/// The gate's state.
#[derive(Debug, Clone, PartialEq)]
pub enum GateState {
    /// Never engaged: nothing but network management goes out.
    Silent,
    /// Commands pass (within limits).
    Engaged,
    /// Released: the release frames go out (override disabled, neutral, not steering).
    Disengaged(Reason),
}

/// A wished actuator command, before the gate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Wish {
    /// Engine speed, rpm.
    pub rpm: f64,
    /// Gear, 0 = neutral, 1..=8.
    pub gear: i32,
    /// Curvature, 1/m (> 0 right).
    pub curvature_per_m: f64,
}

/// What goes on the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Control: TSC1 speed control, TC1 gear, guidance intended to steer.
    Control {
        /// Engine speed request, rpm.
        rpm: f64,
        /// Requested gear.
        gear: i32,
        /// Commanded curvature, 1/m.
        curvature_per_m: f64,
    },
    /// Release: TSC1 override disabled, TC1 neutral, guidance not intended to steer, curvature 0.
    Release,
    /// Nothing at all.
    Silent,
}

/// Absolute limits the gate enforces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Lowest engine request (idle), rpm.
    pub min_rpm: f64,
    /// Highest engine request (rated), rpm.
    pub max_rpm: f64,
    /// Engine request rate limit, rpm/s.
    pub rpm_rate: f64,
    /// Highest gear.
    pub max_gear: i32,
    /// Largest |curvature|, 1/m (from the steering angle limit).
    pub max_curvature: f64,
    /// Curvature rate limit, 1/m/s.
    pub curvature_rate: f64,
    /// Shifts allowed only at standstill.
    pub shift_only_stopped: bool,
}

/// Counters of everything the gate did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct GateCounts {
    /// Engagements.
    pub engaged: u64,
    /// Disengagements.
    pub disengaged: u64,
    /// Engage requests refused.
    pub refused: u64,
    /// Commands clipped by a limit.
    pub clipped: u64,
    /// Frames blocked by the whitelist.
    pub blocked: u64,
}

/// The gate.
#[derive(Debug, Clone)]
pub struct SafetyGate {
    state: GateState,
    limits: Limits,
    /// The last engine request while in control (None after a release: the first request
    /// after engaging is limited only absolutely).
    last_rpm: Option<f64>,
    /// The last curvature on the bus: a release commands straight (0), so the rate limit
    /// applies from 0 after every (re)engagement too.
    last_kappa: f64,
    /// The last gear requested while in control: the request also moves one step at a time
    /// from it, whatever the transmission reports (a bad ETC2 cannot make the request jump).
    last_gear: Option<i32>,
    /// Time since the requested gear last changed, s.
    since_gear_step: f64,
    counts: GateCounts,
    whitelist: Vec<u32>,
    transitions: Vec<(f64, String)>,
}

/// Shortest time between two steps of the requested gear, s: two TC1 periods (PGN 256 is
/// sent every 50 ms), so every requested gear reaches the transmission.
pub const GEAR_STEP_MIN_INTERVAL_S: f64 = 0.1;

/// Transitions kept for inspection (bounded).
const MAX_TRANSITIONS: usize = 256;

impl SafetyGate {
    /// A silent gate with these limits, allowing exactly the identifiers in `whitelist`.
    pub fn new(limits: Limits, whitelist: Vec<u32>) -> Self {
        Self {
            state: GateState::Silent,
            limits,
            last_rpm: None,
            last_kappa: 0.0,
            last_gear: None,
            since_gear_step: 0.0,
            counts: GateCounts::default(),
            whitelist,
            transitions: Vec::new(),
        }
    }

    /// Current state.
    pub fn state(&self) -> &GateState {
        &self.state
    }

    /// True when engaged.
    pub fn is_engaged(&self) -> bool {
        self.state == GateState::Engaged
    }

    /// Counters.
    pub fn counts(&self) -> GateCounts {
        self.counts
    }

    /// The last transitions (time, text), oldest first.
    pub fn transitions(&self) -> &[(f64, String)] {
        &self.transitions
    }

    /// The identifiers we may send.
    pub fn whitelist(&self) -> &[u32] {
        &self.whitelist
    }

    /// Replace the whitelist (after the address claim changes our source address).
    pub fn set_whitelist(&mut self, ids: Vec<u32>) {
        self.whitelist = ids;
    }

    fn log(&mut self, t: f64, text: String) {
        tracing::info!(t, "{text}");
        if self.transitions.len() >= MAX_TRANSITIONS {
            self.transitions.remove(0);
        }
        self.transitions.push((t, text));
    }

    /// A fresh command asks to engage; `fault` is the first failing precondition, if any.
    pub fn request_engage(&mut self, t: f64, fault: Option<Reason>) -> Result<(), Reason> {
        if let Some(r) = fault {
            self.counts.refused += 1;
            self.log(t, format!("engage refused: {r}"));
            return Err(r);
        }
        if !self.is_engaged() {
            self.counts.engaged += 1;
            self.last_rpm = None;
            self.last_kappa = 0.0;
            self.last_gear = None;
            self.since_gear_step = GEAR_STEP_MIN_INTERVAL_S;
            self.state = GateState::Engaged;
            self.log(t, "engaged".to_string());
        }
        Ok(())
    }

    /// Seed the engine-speed rate limit with the measured speed (EEC1) when the first request
    /// after an engagement has no predecessor, so that request too starts from where the
    /// engine is (openpilot keeps commands close to measured values). No-op otherwise.
    pub fn seed_engine_speed(&mut self, measured_rpm: f64) {
        if self.is_engaged() && self.last_rpm.is_none() && measured_rpm.is_finite() {
            self.last_rpm = Some(measured_rpm.clamp(self.limits.min_rpm, self.limits.max_rpm));
        }
    }

    /// Drop to the safe state for `reason` (no-op if already released or silent).
    pub fn disengage(&mut self, t: f64, reason: Reason) {
        if self.is_engaged() {
            self.counts.disengaged += 1;
            self.log(t, format!("disengaged: {reason}"));
            self.state = GateState::Disengaged(reason);
        }
    }

    /// Pass a wish through the limits. `dt` since the last call, `current_gear` from ETC2,
    /// `speed_mps` the measured speed (for the standstill-only shift rule).
    pub fn command(
        &mut self,
        wish: Option<Wish>,
        dt: f64,
        current_gear: i32,
        speed_mps: f64,
    ) -> Command {
        match (&self.state, wish) {
            (GateState::Silent, _) => Command::Silent,
            (GateState::Disengaged(_), _) | (GateState::Engaged, None) => {
                self.last_rpm = None;
                self.last_kappa = 0.0;
                self.last_gear = None;
                self.since_gear_step = GEAR_STEP_MIN_INTERVAL_S;
                Command::Release
            }
            (GateState::Engaged, Some(w)) => {
                let l = self.limits;
                let finite = w.rpm.is_finite() && w.curvature_per_m.is_finite();
                let (mut rpm, mut kappa) = if finite {
                    (w.rpm, w.curvature_per_m)
                } else {
                    (l.min_rpm, 0.0)
                };
                let mut clipped = !finite;
                let dt = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
                let r0 = rpm;
                rpm = rpm.clamp(l.min_rpm, l.max_rpm);
                let k0 = kappa;
                kappa = kappa.clamp(-l.max_curvature, l.max_curvature);
                // One gear step at a time from the gear the transmission reports.
                let mut gear = w.gear.clamp(0, l.max_gear);
                gear = gear
                    .clamp(current_gear - 1, current_gear + 1)
                    .clamp(0, l.max_gear);
                // One step at a time on the bus as well: the next step only once the
                // transmission reports the last requested gear, and not within
                // GEAR_STEP_MIN_INTERVAL_S of the previous step.
                self.since_gear_step += dt;
                if let Some(lg) = self.last_gear {
                    gear = if current_gear != lg
                        || self.since_gear_step + 1e-9 < GEAR_STEP_MIN_INTERVAL_S
                    {
                        lg
                    } else {
                        gear.clamp(lg - 1, lg + 1).clamp(0, l.max_gear)
                    };
                    if gear != lg {
                        self.since_gear_step = 0.0;
                    }
                } else if gear != current_gear {
                    // The first step after engaging starts the interval too.
                    self.since_gear_step = 0.0;
                }
                if l.shift_only_stopped && gear != current_gear && speed_mps.abs() > 0.05 {
                    gear = current_gear.clamp(0, l.max_gear);
                }
                if let Some(last_rpm) = self.last_rpm {
                    rpm = rpm.clamp(last_rpm - l.rpm_rate * dt, last_rpm + l.rpm_rate * dt);
                }
                let last_kappa = self.last_kappa;
                kappa = kappa.clamp(
                    last_kappa - l.curvature_rate * dt,
                    last_kappa + l.curvature_rate * dt,
                );
                clipped |= rpm != r0 || kappa != k0 || gear != w.gear;
                if clipped {
                    self.counts.clipped += 1;
                }
                self.last_rpm = Some(rpm);
                self.last_kappa = kappa;
                self.last_gear = Some(gear);
                Command::Control {
                    rpm,
                    gear,
                    curvature_per_m: kappa,
                }
            }
        }
    }

    /// Count a frame the whitelist blocked (the transmit check judged it).
    pub fn count_blocked(&mut self) {
        self.counts.blocked += 1;
    }

    /// Whitelist check for an outgoing identifier.
    pub fn allow(&mut self, id: u32) -> bool {
        let ok = self.whitelist.contains(&id);
        if !ok {
            self.counts.blocked += 1;
        }
        ok
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gate() -> SafetyGate {
        SafetyGate::new(
            Limits {
                min_rpm: 800.0,
                max_rpm: 2600.0,
                rpm_rate: 1000.0,
                max_gear: 8,
                max_curvature: 0.4,
                curvature_rate: 0.5,
                shift_only_stopped: false,
            },
            vec![0x0C00_0080],
        )
    }

    #[test]
    fn the_whitelist_reads_back_as_set() {
        // Slave::refresh_whitelist compares against it each period and replaces it only on a
        // change: a wrong read-back would rebuild it every period or hide a stale one.
        let mut g = gate();
        assert_eq!(g.whitelist(), &[0x0C00_0080]);
        g.set_whitelist(vec![0x0C00_0081, 0x0CFE_4981]);
        assert_eq!(g.whitelist(), &[0x0C00_0081, 0x0CFE_4981]);
        g.set_whitelist(Vec::new());
        assert!(g.whitelist().is_empty());
    }

    #[test]
    fn first_request_after_engaging_starts_from_the_measured_engine_speed() {
        let mut g = gate();
        g.seed_engine_speed(900.0); // not engaged: ignored
        g.request_engage(0.0, None).unwrap();
        g.seed_engine_speed(900.0);
        let w = Wish {
            rpm: 2000.0,
            gear: 0,
            curvature_per_m: 0.0,
        };
        match g.command(Some(w), 0.01, 0, 0.0) {
            // 1000 rpm/s from the measured 900 rpm: 910 after 10 ms, not 2000.
            Command::Control { rpm, .. } => assert!((rpm - 910.0).abs() < 1e-9, "{rpm}"),
            other => panic!("{other:?}"),
        }
        // Seeding again while a request stands changes nothing.
        g.seed_engine_speed(2500.0);
        match g.command(Some(w), 0.01, 0, 0.0) {
            Command::Control { rpm, .. } => assert!((rpm - 920.0).abs() < 1e-9, "{rpm}"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn silent_until_engaged_then_limited_then_released() {
        let mut g = gate();
        let w = Wish {
            rpm: 5000.0,
            gear: 8,
            curvature_per_m: 3.0,
        };
        assert_eq!(g.command(Some(w), 0.01, 0, 0.0), Command::Silent);
        assert!(g.request_engage(0.0, Some(Reason::NoAddress)).is_err());
        assert_eq!(g.state(), &GateState::Silent);
        g.request_engage(0.0, None).unwrap();
        // Absolute limits; the curvature also starts from the released 0 at 0.5/s.
        assert_eq!(
            g.command(Some(w), 0.01, 0, 0.0),
            Command::Control {
                rpm: 2600.0,
                gear: 1,
                curvature_per_m: 0.005
            }
        );
        for _ in 0..100 {
            g.command(Some(w), 0.01, 1, 0.0);
        }
        assert!(matches!(
            g.command(Some(w), 0.01, 1, 0.0),
            Command::Control { curvature_per_m, .. } if (curvature_per_m - 0.4).abs() < 1e-12
        ));
        // Rate limits: curvature may move 0.5/s * 0.01 s per call.
        let w2 = Wish {
            rpm: 800.0,
            gear: 1,
            curvature_per_m: -0.4,
        };
        match g.command(Some(w2), 0.01, 1, 1.0) {
            Command::Control {
                rpm,
                curvature_per_m,
                ..
            } => {
                assert!((rpm - 2590.0).abs() < 1e-9);
                assert!((curvature_per_m - 0.395).abs() < 1e-9);
            }
            other => panic!("{other:?}"),
        }
        let nan = Wish {
            rpm: f64::NAN,
            gear: 1,
            curvature_per_m: f64::NAN,
        };
        assert!(matches!(
            g.command(Some(nan), 0.01, 1, 1.0),
            Command::Control { .. }
        ));
        assert!(g.counts().clipped >= 2);
        g.disengage(1.0, Reason::StopCommand);
        assert_eq!(g.command(Some(w), 0.01, 1, 1.0), Command::Release);
        assert_eq!(g.state(), &GateState::Disengaged(Reason::StopCommand));
        assert_eq!(g.counts().disengaged, 1);
        assert!(g.allow(0x0C00_0080));
        assert!(!g.allow(0x0C00_0081));
        assert_eq!(g.counts().blocked, 1);
    }

    #[test]
    fn gear_request_steps_once_per_reported_shift_and_interval() {
        let mut g = gate();
        g.request_engage(0.0, None).unwrap();
        let w = Wish {
            rpm: 1500.0,
            gear: 8,
            curvature_per_m: 0.0,
        };
        let gear = |c: Command| match c {
            Command::Control { gear, .. } => gear,
            other => panic!("{other:?}"),
        };
        assert_eq!(gear(g.command(Some(w), 0.01, 2, 0.0)), 3);
        // The transmission has not reported 3 yet: hold 3, whatever the wish.
        for _ in 0..20 {
            assert_eq!(gear(g.command(Some(w), 0.01, 2, 0.0)), 3);
        }
        // A bogus ETC2 reporting gear 7 cannot make the request jump.
        assert_eq!(gear(g.command(Some(w), 0.01, 7, 0.0)), 3);
        // Reported 3 and the interval passed: next step.
        assert_eq!(gear(g.command(Some(w), 0.01, 3, 0.0)), 4);
        // Reported 4 at once: still not within GEAR_STEP_MIN_INTERVAL_S of the last step.
        assert_eq!(gear(g.command(Some(w), 0.01, 4, 0.0)), 4);
        g.disengage(1.0, Reason::StopCommand);
        assert_eq!(g.command(Some(w), 0.01, 4, 0.0), Command::Release);
    }
}
