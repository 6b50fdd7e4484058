//! The tractor's ECUs on a CAN bus: engine, transmission, steering controller and GNSS.
//!
//! Each claims its J1939 address, reads the gateway's TSC1, TC1 and guidance command, and sends
//! its feedback at the standard rates, all through the dbc crate. As a real ECU would, it
//! ignores (and counts) a TSC1 whose counter or checksum is wrong, and drops a command stream
//! that goes stale (older than its timeout) to that actuator's safe state, logging it.
//! With `tractor_ecu` set, a fifth ECU, the ISOBUS tractor ECU, takes Machine Selected Speed
//! Commands and picks engine speed and gear itself ([`crate::tractor_ecu`]).
//!
//! NAMEs: industry group 2, device class and function from the ISO 11783-1 / J1939 tables
//! (`dbc::name_codes`): Engine 0, Transmission 3, Steering Control 16, Vehicle Navigation 23,
//! Tractor ECU 134 (device class 0).

use crate::error::PlantError;
use crate::faults::{EcuRole, FaultConfig, Faults};
use crate::tractor::{PlantCommands, Tractor, TractorState};
use crate::tractor_ecu::TractorEcu;
use dbc::address_claim::{AddressClaimer, Name};
use dbc::geo::LocalTangentPlane;
use dbc::j1939::{J1939Id, pgn_of};
use dbc::messages::*;
use dbc::name_codes::{ProjectEcu, ecu_name_fields};
use dbc::profile::TractorProfile;
use dbc::{Frame, Sig, tsc1_checksum};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Addresses and origin of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlantConfig {
    /// Engine address.
    pub engine: u8,
    /// Transmission address.
    pub transmission: u8,
    /// Steering controller address.
    pub steering: u8,
    /// GNSS address.
    pub gnss: u8,
    /// Base NAME identity number (each ECU adds its index).
    pub identity_base: u32,
    /// Field origin latitude, deg.
    pub origin_lat_deg: f64,
    /// Field origin longitude, deg.
    pub origin_lon_deg: f64,
    /// Injected faults.
    pub faults: FaultConfig,
    /// Hold the initial state (pose and speed) until the first accepted speed-control TSC1
    /// (or MSSC): lets a scenario start "already moving at 0.5 m/s" at the moment the gateway
    /// engages.
    pub hold_until_commanded: bool,
    /// Address of the ISOBUS tractor ECU (0xF0 is its preferred address), when the plant plays
    /// one (the `isobus-tecu` command profile); `None`: no tractor ECU on the bus.
    pub tractor_ecu: Option<u8>,
}

impl Default for PlantConfig {
    fn default() -> Self {
        Self {
            engine: 0x00,
            transmission: 0x03,
            steering: 0x13,
            gnss: 0x1C,
            identity_base: 0x0_1000,
            origin_lat_deg: 43.0731,
            origin_lon_deg: 141.3375,
            faults: FaultConfig::default(),
            hold_until_commanded: false,
            tractor_ecu: None,
        }
    }
}

/// Counters of what the plant saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlantCounts {
    /// TSC1 accepted.
    pub tsc1_ok: u64,
    /// TSC1 ignored: bad checksum.
    pub tsc1_bad_checksum: u64,
    /// TSC1 ignored: counter not the next one.
    pub tsc1_bad_counter: u64,
    /// Machine Selected Speed Commands accepted by the tractor ECU.
    pub mssc_ok: u64,
    /// Command frames that did not decode.
    pub malformed: u64,
    /// Times a command stream went stale.
    pub stale_events: u64,
    /// Feedback frames sent.
    pub frames_out: u64,
}

#[derive(Debug, Clone, Copy, Default)]
struct Stream<T: Copy> {
    value: Option<T>,
    at: Option<f64>,
    stale: bool,
}

impl<T: Copy> Stream<T> {
    fn set(&mut self, v: Option<T>, t: f64) {
        self.value = v;
        self.at = Some(t);
        self.stale = false;
    }
    /// The value unless older than `timeout`; reports the transition to stale once.
    fn get(&mut self, t: f64, timeout: f64) -> (Option<T>, bool) {
        match self.at {
            Some(at) if t - at <= timeout + 1e-9 => (self.value, false),
            Some(_) => {
                let newly = !self.stale;
                self.stale = true;
                (None, newly)
            }
            None => (None, false),
        }
    }
}

/// The plant's ECUs.
#[derive(Debug)]
pub struct PlantEcus {
    cfg: PlantConfig,
    tractor: Tractor,
    ltp: LocalTangentPlane,
    claimers: Vec<(EcuRole, AddressClaimer)>,
    rpm: Stream<f64>,
    gear: Stream<i32>,
    curvature: Stream<f64>,
    last_counter: Option<u8>,
    last_seen_counter: Option<u8>,
    next_due: [f64; 9],
    sid: u8,
    faults: Faults,
    delayed: VecDeque<(f64, Frame)>,
    frozen_pos: Option<(f64, f64)>,
    counts: PlantCounts,
    log: Vec<(f64, String)>,
    holding: bool,
    /// Source address of the last accepted speed-control TSC1 (EEC1 SPN 1483).
    tsc1_source: Option<u8>,
    /// Whether the engine is under TSC1 speed control now.
    speed_controlled: bool,
    /// Values an actuator holds while a fault makes it disobey.
    held_curvature: Option<f64>,
    /// The commanded curvature AGMI reports under `wheels_stuck_reporting_command_at_s`.
    reported_curvature: Option<f64>,
    held_rpm: Option<f64>,
    /// The tractor ECU, when the plant plays one.
    tecu: Option<TractorEcu>,
    /// Whether the tractor ECU realises a fresh MSSC now (then it controls the engine).
    tecu_controls: bool,
    /// The feedback frames of one step before the faults filter them (reused: a step
    /// allocates nothing).
    encoded: Vec<(EcuRole, Result<Frame, dbc::DbcError>)>,
}

const MAX_LOG: usize = 256;
/// Largest angle the NMEA 2000 COG / heading fields carry in tractor.dbc, rad.
#[allow(clippy::approx_constant)]
const N2K_MAX_ANGLE_RAD: f64 = 6.2831;
const MAX_DELAYED: usize = 4096;

impl PlantEcus {
    /// A plant with the tractor at pose (x, y, heading) in the field plane.
    ///
    /// # Errors
    /// [`PlantError::Config`] for an invalid origin or address, [`PlantError::FaultOutOfRange`]
    /// for an invalid fault setting.
    pub fn new(profile: TractorProfile, cfg: PlantConfig) -> Result<Self, PlantError> {
        cfg.faults.validate()?;
        let ltp = LocalTangentPlane::new(cfg.origin_lat_deg, cfg.origin_lon_deg, 0.0)
            .map_err(|e| PlantError::Config(e.to_string()))?;
        let mut roles = vec![
            (EcuRole::Engine, cfg.engine, ProjectEcu::Engine),
            (
                EcuRole::Transmission,
                cfg.transmission,
                ProjectEcu::Transmission,
            ),
            (EcuRole::Steering, cfg.steering, ProjectEcu::Steering),
            (EcuRole::Gnss, cfg.gnss, ProjectEcu::Gnss),
        ];
        if let Some(addr) = cfg.tractor_ecu {
            roles.push((EcuRole::TractorEcu, addr, ProjectEcu::TractorEcu));
        }
        let mut claimers = Vec::with_capacity(roles.len());
        for (i, (role, addr, ecu)) in roles.iter().enumerate() {
            let fields =
                ecu_name_fields(*ecu, cfg.identity_base.wrapping_add(i as u32), 0x7FE, false);
            let bad = |e: dbc::DbcError| {
                PlantError::Config(format!("{role:?} ECU at address 0x{addr:02X}: {e}"))
            };
            let name = Name::from_fields(&fields).map_err(bad)?;
            claimers.push((*role, AddressClaimer::new(name, *addr).map_err(bad)?));
        }
        let mut tractor = Tractor::new(profile);
        if cfg.faults.steering_speed_factor.is_some() || cfg.faults.steering_follows_at_once {
            tractor.set_steering_response(
                cfg.faults.steering_speed_factor.unwrap_or(1.0),
                cfg.faults.steering_follows_at_once,
            );
        }
        Ok(Self {
            cfg,
            tractor,
            ltp,
            claimers,
            rpm: Stream::default(),
            gear: Stream::default(),
            curvature: Stream::default(),
            last_counter: None,
            last_seen_counter: None,
            next_due: [0.0; 9],
            sid: 0,
            faults: Faults::new(cfg.faults),
            delayed: VecDeque::new(),
            frozen_pos: None,
            counts: PlantCounts::default(),
            log: Vec::new(),
            holding: cfg.hold_until_commanded,
            tsc1_source: None,
            speed_controlled: false,
            held_curvature: None,
            reported_curvature: None,
            held_rpm: None,
            tecu: cfg.tractor_ecu.map(|_| TractorEcu::new()),
            tecu_controls: false,
            encoded: Vec::new(),
        })
    }

    /// Place the tractor.
    pub fn set_pose(&mut self, x: f64, y: f64, heading: f64) -> Result<(), PlantError> {
        self.tractor.set_pose(x, y, heading)
    }

    /// The driver's hands (`--drive`): wish engine speed, gear and curvature at `t` as the
    /// commands on the bus would, through the same actuator models; each wish is held for its
    /// command's staleness period, so a driver calls this every step.
    pub fn drive(&mut self, t: f64, rpm: f64, gear: i32, curvature_per_m: f64) {
        self.holding = false;
        self.rpm.set(Some(rpm), t);
        self.gear.set(Some(gear), t);
        self.curvature.set(Some(curvature_per_m), t);
    }

    /// Start moving already (scenario initial speed): engine rpm and gear.
    pub fn set_drive(&mut self, rpm: f64, gear: i32) -> Result<(), PlantError> {
        self.tractor.set_drive(rpm, gear)
    }

    /// The drivetrain table (engine speed and gear for a ground speed).
    pub fn drivetrain(&self) -> &dbc::drivetrain::DrivetrainTable {
        self.tractor.drivetrain()
    }

    /// The model's state (ground truth).
    pub fn state(&self) -> TractorState {
        self.tractor.state()
    }

    /// Counters.
    pub fn counts(&self) -> PlantCounts {
        self.counts
    }

    /// Log lines (time, text), bounded.
    pub fn log(&self) -> &[(f64, String)] {
        &self.log
    }

    /// The plane used for GNSS output.
    pub fn plane(&self) -> &LocalTangentPlane {
        &self.ltp
    }

    fn note(&mut self, t: f64, text: String) {
        tracing::warn!(t, "{text}");
        if self.log.len() >= MAX_LOG {
            self.log.remove(0);
        }
        self.log.push((t, text));
    }

    /// The address claims of all ECUs.
    pub fn start(&mut self, t: f64) -> Vec<Frame> {
        self.claimers
            .iter_mut()
            .flat_map(|(_, c)| c.start(t))
            .collect()
    }

    /// A frame from the bus. Returns frames to send at once (claim answers).
    pub fn on_frame(&mut self, frame: &Frame, t: f64) -> Vec<Frame> {
        let mut out: Vec<Frame> = Vec::new();
        for (_, c) in &mut self.claimers {
            out.extend(c.on_frame(frame, t));
        }
        if !frame.is_extended() {
            return out;
        }
        let id = J1939Id::from_raw(frame.id());
        let to =
            |addr: u8| id.destination == Some(addr) || id.destination == Some(dbc::j1939::GLOBAL);
        match pgn_of(frame.id()) {
            Tsc1::PGN if to(self.cfg.engine) => self.on_tsc1(frame, t),
            Tc1::PGN if to(self.cfg.transmission) => match Tc1::from_frame(frame) {
                Ok(m) => {
                    let gear = match (m.req_gear, m.disengage_driveline_req) {
                        (_, d) if d == Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE => Some(0),
                        (Sig::Value(g), _) => Some((g.round() as i32).clamp(0, 8)),
                        _ => Some(0),
                    };
                    self.gear.set(gear, t);
                }
                Err(e) => {
                    self.counts.malformed += 1;
                    self.note(t, format!("transmission: dropped TC1: {e}"));
                }
            },
            Mssc::PGN if self.tecu.is_some() => self.on_mssc(frame, t),
            Agsc::PGN if to(self.cfg.steering) => match Agsc::from_frame(frame) {
                Ok(m) => {
                    let k = match (m.curvature_cmd_status, m.commanded_curvature) {
                        (s, Sig::Value(k)) if s == Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER => {
                            Some(k / 1000.0)
                        }
                        _ => None,
                    };
                    self.curvature.set(k, t);
                }
                Err(e) => {
                    self.counts.malformed += 1;
                    self.note(t, format!("steering: dropped guidance command: {e}"));
                }
            },
            _ => {}
        }
        out
    }

    fn on_mssc(&mut self, frame: &Frame, t: f64) {
        let Some(tecu) = self.tecu.as_mut() else {
            return;
        };
        match tecu.on_mssc(frame, t) {
            Ok(_) => {
                self.counts.mssc_ok += 1;
                self.holding = false;
            }
            Err(e) => {
                self.counts.malformed += 1;
                self.note(t, format!("tractor ECU: dropped MSSC: {e}"));
            }
        }
    }

    fn on_tsc1(&mut self, frame: &Frame, t: f64) {
        let counter = match tsc1_checksum::verify(frame.id(), frame.data()) {
            Ok(c) => c,
            Err(dbc::DbcError::BadChecksum { .. }) => {
                self.counts.tsc1_bad_checksum += 1;
                if self.counts.tsc1_bad_checksum <= 10 {
                    self.note(t, "engine: TSC1 with bad checksum ignored".into());
                }
                return;
            }
            Err(e) => {
                self.counts.malformed += 1;
                self.note(t, format!("engine: dropped TSC1: {e}"));
                return;
            }
        };
        // SPN 4206: accept the counter that follows the last accepted one, or (resynchronising
        // after a sender restart) the one that follows the last received one. After the stream
        // was stale any counter starts it again.
        let fresh = self
            .rpm
            .at
            .is_some_and(|at| t - at <= f64::from(Tsc1::STALE_MS) / 1000.0 + 1e-9);
        let expected =
            [self.last_counter, self.last_seen_counter].map(|c| c.map(tsc1_checksum::next_counter));
        self.last_seen_counter = Some(counter);
        if fresh && self.last_counter.is_some() && !expected.contains(&Some(counter)) {
            self.counts.tsc1_bad_counter += 1;
            if self.counts.tsc1_bad_counter <= 10 {
                let last = self.last_counter.unwrap_or_default();
                self.note(
                    t,
                    format!("engine: TSC1 counter {counter} after {last} ignored"),
                );
            }
            return;
        }
        self.last_counter = Some(counter);
        match Tsc1::from_frame(frame) {
            Ok(m) => {
                self.counts.tsc1_ok += 1;
                let rpm = if m.override_ctrl_mode == Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL {
                    self.holding = false;
                    self.tsc1_source = Some(J1939Id::from_raw(frame.id()).source);
                    m.req_speed.value()
                } else {
                    None
                };
                self.rpm.set(rpm, t);
            }
            Err(e) => {
                self.counts.malformed += 1;
                self.note(t, format!("engine: dropped TSC1: {e}"));
            }
        }
    }

    /// Advance the tractor by `dt` to time `t` and return the feedback frames due at `t`.
    pub fn step(&mut self, t: f64, dt: f64) -> Result<Vec<Frame>, PlantError> {
        let mut out = Vec::new();
        self.step_into(t, dt, &mut out)?;
        Ok(out)
    }

    /// [`Self::step`] appending the feedback frames to `out` (a lockstep step reuses one
    /// buffer and allocates nothing).
    pub fn step_into(&mut self, t: f64, dt: f64, out: &mut Vec<Frame>) -> Result<(), PlantError> {
        let (rpm, s1) = self.rpm.get(t, f64::from(Tsc1::STALE_MS) / 1000.0);
        let (gear, s2) = self.gear.get(t, f64::from(Tc1::STALE_MS) / 1000.0);
        let (curv, s3) = self.curvature.get(t, f64::from(Agsc::STALE_MS) / 1000.0);
        for (stale, what) in [
            (s1, "engine: TSC1 stale -> idle"),
            (s2, "transmission: TC1 stale -> neutral"),
            (s3, "steering: guidance command stale -> straight"),
        ] {
            if stale {
                self.counts.stale_events += 1;
                self.note(t, what.to_string());
            }
        }
        let state = self.tractor.state();
        // The tractor ECU realises a fresh MSSC through the drivetrain table; it takes over
        // from the TSC1 / TC1 streams while it does (ISO 11783-9 class 3).
        let (tecu_cmd, tecu_stale) = self.tecu.as_mut().map_or((None, false), |te| te.command(t));
        if tecu_stale {
            self.counts.stale_events += 1;
            self.note(
                t,
                "tractor ECU: MSSC stale -> zero speed, neutral".to_string(),
            );
        }
        self.tecu_controls = tecu_cmd.is_some();
        let (rpm, gear) = match tecu_cmd {
            Some(v) => {
                let s = TractorEcu::realise(self.tractor.drivetrain(), v, state.gear_current);
                (Some(s.rpm), Some(s.gear))
            }
            None => (rpm, gear),
        };
        self.speed_controlled = rpm.is_some();
        // Disobeying actuators (faults): each holds where it was when the fault began.
        self.reported_curvature = if self.faults.wheels_stuck_reporting_command(t) {
            Some(curv.unwrap_or(0.0))
        } else {
            None
        };
        let curv = if self.faults.steering_ignores_commands(t) {
            Some(
                *self
                    .held_curvature
                    .get_or_insert(state.estimated_curvature_per_m),
            )
        } else {
            self.held_curvature = None;
            curv
        };
        let rpm = if self.faults.engine_held(t) {
            Some(*self.held_rpm.get_or_insert(state.engine_rpm))
        } else {
            self.held_rpm = None;
            rpm
        };
        let gear = match gear {
            Some(g) if g != 0 && self.faults.gear_refused(t) => Some(state.gear_current),
            g => g,
        };
        let cmds = PlantCommands {
            engine_rpm: rpm,
            gear,
            curvature_per_m: curv,
        };
        if !self.holding {
            self.tractor.step(&cmds, dt)?;
        }
        for (_, c) in &mut self.claimers {
            out.extend(c.poll(t));
        }
        self.feedback(t, out);
        Ok(())
    }

    fn due(&mut self, i: usize, t: f64, cycle_ms: u32) -> bool {
        let period = f64::from(cycle_ms) / 1000.0;
        if t + 1e-9 >= self.next_due[i] {
            self.next_due[i] += period;
            if self.next_due[i] <= t {
                self.next_due[i] = t + period;
            }
            true
        } else {
            false
        }
    }

    fn feedback(&mut self, t: f64, out: &mut Vec<Frame>) {
        let s = self.tractor.state();
        let mut frames = std::mem::take(&mut self.encoded);
        frames.clear();
        // An ECU sends only from the address it holds, once it may (ISO 11783-5 4.5.2 d).
        let source = |role: EcuRole| {
            self.claimers
                .iter()
                .find(|(r, _)| *r == role)
                .filter(|(_, cl)| cl.may_transmit(t))
                .and_then(|(_, cl)| cl.address())
        };
        let (sa_engine, sa_trans, sa_steer, sa_gnss, sa_tecu) = (
            source(EcuRole::Engine),
            source(EcuRole::Transmission),
            source(EcuRole::Steering),
            source(EcuRole::Gnss),
            source(EcuRole::TractorEcu),
        );
        if self.due(0, t, Eec1::CYCLE_MS)
            && let Some(sa) = sa_engine
        {
            // SPN 1483: the device whose TSC1 controls the engine, else the engine itself.
            let controller = if self.faults.engine_held(t) {
                crate::faults::ENGINE_HELD_BY
            } else if self.tecu_controls {
                self.cfg.tractor_ecu.unwrap_or(sa)
            } else if self.speed_controlled {
                self.tsc1_source.unwrap_or(sa)
            } else {
                sa
            };
            let m = Eec1 {
                eng_torque_mode: Sig::NotAvailable,
                drivers_demand_torque: Sig::NotAvailable,
                actual_eng_torque: Sig::NotAvailable,
                eng_speed: Sig::Value(s.engine_rpm.clamp(0.0, 8031.875)),
                src_addr_ctrl_device: Sig::Value(f64::from(controller)),
                eng_starter_mode: Sig::NotAvailable,
                eng_demand_torque: Sig::NotAvailable,
            };
            frames.push((EcuRole::Engine, m.to_frame(sa, 0xFF)));
        }
        if self.due(1, t, Etc2::CYCLE_MS)
            && let Some(sa) = sa_trans
        {
            let m = Etc2 {
                selected_gear: Sig::Value(f64::from(s.gear_selected)),
                actual_gear_ratio: Sig::NotAvailable,
                current_gear: Sig::Value(f64::from(s.gear_current)),
            };
            frames.push((EcuRole::Transmission, m.to_frame(sa, 0xFF)));
        }
        if self.due(2, t, Agmi::CYCLE_MS)
            && let Some(sa) = sa_steer
        {
            let manual = self.faults.cfg.manual_steering_at_s.is_some_and(|a| t >= a);
            let grabbed = self.faults.operator_holds(t);
            let reported = self
                .reported_curvature
                .unwrap_or(s.estimated_curvature_per_m);
            let m = Agmi {
                estimated_curvature: Sig::Value((reported * 1000.0).clamp(-8032.0, 8031.75)),
                mechanical_system_lockout: Agmi::MECHANICAL_SYSTEM_LOCKOUT_NOT_ACTIVE,
                steering_readiness: if manual {
                    Agmi::STEERING_READINESS_NOT_READY
                } else {
                    Agmi::STEERING_READINESS_READY
                },
                steering_input_position: if grabbed {
                    Agmi::STEERING_INPUT_POSITION_ACTIVE
                } else {
                    Sig::NotAvailable
                },
                request_reset_cmd_status: if grabbed {
                    Agmi::REQUEST_RESET_CMD_STATUS_RESET_REQUIRED
                } else {
                    Sig::NotAvailable
                },
                guidance_limit_status: Agmi::GUIDANCE_LIMIT_STATUS_NOT_LIMITED,
                exit_reason_code: if grabbed {
                    Agmi::EXIT_REASON_CODE_OPERATOR_OVERRIDE
                } else {
                    Sig::NotAvailable
                },
                remote_engage_switch: Sig::NotAvailable,
            };
            frames.push((EcuRole::Steering, m.to_frame(sa, 0xFF)));
        }
        let dir = if s.speed_mps < 0.0 {
            Wbsd::MACHINE_DIRECTION_REVERSE
        } else {
            Wbsd::MACHINE_DIRECTION_FORWARD
        };
        let dist = (s.distance_m.abs() % 4_211_081.0).max(0.0);
        if self.due(3, t, Wbsd::CYCLE_MS)
            && let Some(sa) = sa_trans
        {
            let m = Wbsd {
                wheel_based_speed: Sig::Value(s.speed_mps.abs().min(64.255)),
                wheel_based_distance: Sig::Value(dist),
                max_time_tractor_power: Sig::NotAvailable,
                machine_direction: dir,
                key_switch_state: Sig::NotAvailable,
                start_stop_state: Sig::NotAvailable,
                operator_dir_reversed: Sig::NotAvailable,
            };
            frames.push((EcuRole::Transmission, m.to_frame(sa, 0xFF)));
        }
        if self.due(4, t, Gbsd::CYCLE_MS)
            && let Some(sa) = sa_gnss
        {
            let m = Gbsd {
                ground_based_speed: Sig::Value(s.speed_mps.abs().min(64.255)),
                ground_based_distance: Sig::Value(dist),
                ground_based_direction: dir,
            };
            frames.push((EcuRole::Gnss, m.to_frame(sa, 0xFF)));
        }
        if self.due(5, t, PositionRapid::CYCLE_MS)
            && let Some(sa) = sa_gnss
        {
            let (mut x, mut y) = (s.x, s.y);
            let f = self.faults.cfg;
            if f.gnss_noise_m > 0.0 {
                x += f.gnss_noise_m * self.faults.gauss();
                y += f.gnss_noise_m * self.faults.gauss();
            }
            if f.gnss_jump_at_s.is_some_and(|at| t >= at) {
                x += f.gnss_jump_m;
            }
            if f.freeze_gnss_at_s.is_some_and(|at| t >= at) {
                let p = *self.frozen_pos.get_or_insert((x, y));
                (x, y) = p;
            }
            let (lat, lon) = self.ltp.to_wgs84(x, y);
            let m = PositionRapid {
                latitude: Sig::Value(lat),
                longitude: Sig::Value(lon),
            };
            frames.push((EcuRole::Gnss, m.to_frame(sa, 0xFF)));
        }
        let heading = s
            .heading
            .rem_euclid(2.0 * std::f64::consts::PI)
            .min(N2K_MAX_ANGLE_RAD);
        let sid = self.sid;
        if self.due(6, t, CogSogRapid::CYCLE_MS)
            && let Some(sa) = sa_gnss
        {
            let cog = (s.heading + s.beta)
                .rem_euclid(2.0 * std::f64::consts::PI)
                .min(N2K_MAX_ANGLE_RAD);
            let m = CogSogRapid {
                sid: Sig::Value(f64::from(sid)),
                cog_reference: CogSogRapid::COG_REFERENCE_TRUE,
                cog: Sig::Value(cog),
                sog: Sig::Value(s.speed_mps.abs().min(655.32)),
            };
            frames.push((EcuRole::Gnss, m.to_frame(sa, 0xFF)));
        }
        if self.due(7, t, VesselHeading::CYCLE_MS)
            && let Some(sa) = sa_gnss
        {
            let m = VesselHeading {
                sid: Sig::Value(f64::from(sid)),
                heading: Sig::Value(heading),
                deviation: Sig::NotAvailable,
                variation: Sig::NotAvailable,
                heading_reference: VesselHeading::HEADING_REFERENCE_TRUE,
            };
            frames.push((EcuRole::Gnss, m.to_frame(sa, 0xFF)));
            self.sid = (self.sid + 1) % 253;
        }
        if self.due(8, t, Mss::CYCLE_MS)
            && let (Some(sa), Some(tecu)) = (sa_tecu, self.tecu.as_ref())
        {
            frames.push((EcuRole::TractorEcu, tecu.answer(&s).to_frame(sa, 0xFF)));
        }
        let first = out.len();
        for (role, f) in frames.drain(..) {
            let frame = match f {
                Ok(f) => f,
                Err(e) => {
                    self.note(t, format!("feedback not encoded: {e}"));
                    continue;
                }
            };
            if self.faults.stopped(role, t) || self.faults.drop_frame() {
                continue;
            }
            if self.faults.cfg.extra_delay_s > 0.0 {
                if self.delayed.len() < MAX_DELAYED {
                    self.delayed
                        .push_back((t + self.faults.cfg.extra_delay_s, frame));
                }
            } else {
                out.push(frame);
            }
        }
        while let Some((at, _)) = self.delayed.front() {
            if *at <= t + 1e-9 {
                if let Some((_, f)) = self.delayed.pop_front() {
                    out.push(f);
                }
            } else {
                break;
            }
        }
        self.encoded = frames;
        self.counts.frames_out += (out.len() - first) as u64;
    }
}
