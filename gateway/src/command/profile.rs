//! How the gated command reaches the tractor: the two command profiles, chosen in the
//! configuration (`command_profile`).
//!
//! - `j1939-direct`: TSC1 (PGN 0, 10 ms) speed control to the engine, TC1 (PGN 256, 50 ms)
//!   requested gear to the transmission, AGSC (PGN 44288, 100 ms) curvature to the steering
//!   controller. The gateway picks engine speed and gear from the drivetrain table.
//! - `isobus-tecu`: Machine Selected Speed Command (MSSC, PGN 64835, ISO 11783-7, 100 ms) to a
//!   class 3 tractor ECU, which picks engine speed and gear itself and answers with Machine
//!   Selected Speed (PGN 61474); AGSC as above. The setpoint is the ground speed of the gated
//!   (rpm, gear) in the same drivetrain table, so the safety gate's limits (rpm rate, one gear
//!   step at a time) shape the speed command in both profiles alike.
//!
//! Release (safe state): j1939-direct sends TSC1 override disabled, TC1 neutral with the
//! driveline disengaged; isobus-tecu sends MSSC zero speed (the tractor ECU's neutral), forward,
//! setpoint limit zero. Both send AGSC not intended to steer with curvature 0 (straight).
//!
//! TSC1 control purpose (SPN 3350) is P32 "Temporary Powertrain Control" (raw 31): the J1939
//! Digital Annex notes on PGN 0 that the 10 ms rate is intended for temporary powertrain
//! control (P32), the slower rates for P1..P31.

use crate::config::EcuAddresses;
use crate::safety::gate::Command;
use dbc::drivetrain::DrivetrainTable;
use dbc::messages::{Agsc, Mssc, Tc1, Tsc1};
use dbc::{DbcError, Frame, Sig, tsc1_checksum};
use serde::{Deserialize, Serialize};

/// Which messages carry the speed command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum CommandProfile {
    /// TSC1 + TC1 + AGSC straight to engine, transmission and steering controller.
    #[default]
    J1939Direct,
    /// MSSC to the tractor ECU (answered by MSS) + AGSC.
    IsobusTecu,
}

impl CommandProfile {
    /// Both profiles.
    pub const ALL: [CommandProfile; 2] = [CommandProfile::J1939Direct, CommandProfile::IsobusTecu];

    /// The name used in configuration files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            CommandProfile::J1939Direct => "j1939-direct",
            CommandProfile::IsobusTecu => "isobus-tecu",
        }
    }

    /// Whether the tractor ECU's Machine Selected Speed is part of the feedback.
    pub fn uses_tecu(self) -> bool {
        self == CommandProfile::IsobusTecu
    }

    /// The PGNs of the command messages of this profile (for the transmit confirmation).
    pub fn command_pgns(self) -> &'static [u32] {
        match self {
            CommandProfile::J1939Direct => &[Tsc1::PGN, Tc1::PGN, Agsc::PGN],
            CommandProfile::IsobusTecu => &[Mssc::PGN, Agsc::PGN],
        }
    }

    /// The identifiers the gateway may send from `sa` in this profile (the gate's whitelist).
    pub fn whitelist(self, sa: u8, ecus: &EcuAddresses) -> Vec<u32> {
        self.whitelist_ids(sa, ecus).as_slice().to_vec()
    }

    /// [`Self::whitelist`] without a heap allocation (the slave compares it every period).
    pub fn whitelist_ids(self, sa: u8, ecus: &EcuAddresses) -> WhitelistIds {
        use dbc::j1939::with_addresses;
        match self {
            CommandProfile::J1939Direct => WhitelistIds {
                ids: [
                    with_addresses(Tsc1::ID, sa, ecus.engine),
                    with_addresses(Tc1::ID, sa, ecus.transmission),
                    with_addresses(Agsc::ID, sa, ecus.steering),
                ],
                len: 3,
            },
            CommandProfile::IsobusTecu => WhitelistIds {
                ids: [
                    // PDU2: the destination byte is the group extension, kept as in the DBC.
                    with_addresses(Mssc::ID, sa, dbc::j1939::GLOBAL),
                    with_addresses(Agsc::ID, sa, ecus.steering),
                    0,
                ],
                len: 2,
            },
        }
    }
}

/// A profile's whitelist in place (at most three identifiers).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WhitelistIds {
    ids: [u32; 3],
    len: usize,
}

impl WhitelistIds {
    /// The identifiers.
    pub fn as_slice(&self) -> &[u32] {
        &self.ids[..self.len.min(self.ids.len())]
    }
}

/// The frames one control period emits, in place (at most three: TSC1, TC1, AGSC), so that a
/// period allocates nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandFrames {
    items: [Option<Result<Frame, DbcError>>; 3],
    len: usize,
}

impl CommandFrames {
    fn new() -> Self {
        Self {
            items: [None, None, None],
            len: 0,
        }
    }

    fn push(&mut self, f: Result<Frame, DbcError>) {
        if let Some(slot) = self.items.get_mut(self.len) {
            *slot = Some(f);
            self.len += 1;
        }
    }

    /// How many frames.
    pub fn len(&self) -> usize {
        self.len
    }

    /// No frame due?
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

impl IntoIterator for CommandFrames {
    type Item = Result<Frame, DbcError>;
    type IntoIter = std::iter::Flatten<std::array::IntoIter<Option<Result<Frame, DbcError>>, 3>>;
    fn into_iter(self) -> Self::IntoIter {
        self.items.into_iter().flatten()
    }
}

impl std::fmt::Display for CommandProfile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for CommandProfile {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("unknown command profile {s:?} (j1939-direct, isobus-tecu)"))
    }
}

/// The machine-selected-speed setpoint of a gated command, m/s: the drivetrain table's ground
/// speed of (rpm, gear); 0 for neutral and for release.
pub fn speed_setpoint_mps(table: &DrivetrainTable, cmd: Command) -> f64 {
    match cmd {
        Command::Control { rpm, gear, .. } => table.speed(rpm, gear).clamp(0.0, 64.255),
        Command::Release | Command::Silent => 0.0,
    }
}

/// The periodic command frames of one profile: schedules, TSC1 counter, frame contents.
#[derive(Debug, Clone)]
pub struct CommandEmitter {
    profile: CommandProfile,
    tsc1_counter: u8,
    next_tsc1: f64,
    next_tc1: f64,
    next_agsc: f64,
    next_mssc: f64,
    /// A broken encoder, for the transmit check's tests.
    #[cfg(test)]
    pub(crate) fault: Option<EncodeFault>,
}

/// Test-only mutations of the encoding path (each must be caught by the transmit check).
#[cfg(test)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum EncodeFault {
    /// AGSC curvature multiplied by this factor in control.
    ScaleCurvature(f64),
    /// TSC1 checksum plus this (mod 16) in control.
    Tsc1ChecksumOffset(u8),
    /// TC1 gear plus `steps` in control from time `from_s` on.
    GearOffset {
        /// From when, s.
        from_s: f64,
        /// Gears added.
        steps: i32,
    },
    /// AGSC sent to this destination address instead of the steering controller's.
    AgscDestination(u8),
    /// Release encoded as control at idle, neutral, straight (commands while not engaged).
    ControlWhileReleased,
}

fn due(next: &mut f64, t: f64, period: f64) -> bool {
    if t + 1e-9 >= *next {
        *next += period;
        // Late by a period or more: restart the period from now (same tolerance as above, or
        // a period exactly one late sends twice, 10 ms apart).
        if *next <= t + 1e-9 {
            *next = t + period;
        }
        true
    } else {
        false
    }
}

impl CommandEmitter {
    /// An emitter for `profile`; every message is due at once.
    pub fn new(profile: CommandProfile) -> Self {
        Self {
            profile,
            tsc1_counter: 0,
            next_tsc1: 0.0,
            next_tc1: 0.0,
            next_agsc: 0.0,
            next_mssc: 0.0,
            #[cfg(test)]
            fault: None,
        }
    }

    /// The profile.
    pub fn profile(&self) -> CommandProfile {
        self.profile
    }

    /// Every message is due at `t` (a change of command state goes out at once).
    pub fn all_due_at(&mut self, t: f64) {
        self.next_tsc1 = t;
        self.next_tc1 = t;
        self.next_agsc = t;
        self.next_mssc = t;
    }

    /// The frames due at `t` for `cmd`, from `sa`. `idle_rpm` fills TSC1 on release; `table`
    /// turns (rpm, gear) into the MSSC setpoint.
    pub fn frames(
        &mut self,
        cmd: Command,
        t: f64,
        sa: u8,
        ecus: &EcuAddresses,
        table: &DrivetrainTable,
    ) -> CommandFrames {
        let (rpm, gear, kappa, control) = match cmd {
            Command::Control {
                rpm,
                gear,
                curvature_per_m,
            } => (rpm, gear, curvature_per_m, true),
            _ => (table.idle_rpm(), 0, 0.0, false),
        };
        #[cfg(test)]
        let (gear, kappa, control) = match self.fault {
            Some(EncodeFault::ScaleCurvature(s)) if control => (gear, kappa * s, control),
            Some(EncodeFault::GearOffset { from_s, steps }) if control && t >= from_s => {
                (gear + steps, kappa, control)
            }
            Some(EncodeFault::ControlWhileReleased) => (gear, kappa, true),
            _ => (gear, kappa, control),
        };
        let mut frames = CommandFrames::new();
        match self.profile {
            CommandProfile::J1939Direct => {
                if due(&mut self.next_tsc1, t, f64::from(Tsc1::CYCLE_MS) / 1000.0) {
                    frames.push(self.tsc1(control, rpm, sa, ecus.engine));
                }
                if due(&mut self.next_tc1, t, f64::from(Tc1::CYCLE_MS) / 1000.0) {
                    frames.push(tc1(control, gear).to_frame(sa, ecus.transmission));
                }
            }
            CommandProfile::IsobusTecu => {
                if due(&mut self.next_mssc, t, f64::from(Mssc::CYCLE_MS) / 1000.0) {
                    frames.push(mssc(speed_setpoint_mps(table, cmd), control).to_frame(sa, 0xFF));
                }
            }
        }
        if due(&mut self.next_agsc, t, f64::from(Agsc::CYCLE_MS) / 1000.0) {
            let m = Agsc {
                commanded_curvature: Sig::Value((kappa * 1000.0).clamp(-8032.0, 8031.75)),
                curvature_cmd_status: if control {
                    Agsc::CURVATURE_CMD_STATUS_INTENDED_TO_STEER
                } else {
                    Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER
                },
            };
            #[cfg(test)]
            if let Some(EncodeFault::AgscDestination(d)) = self.fault {
                frames.push(m.to_frame(sa, d));
                return frames;
            }
            frames.push(m.to_frame(sa, ecus.steering));
        }
        frames
    }

    fn tsc1(&mut self, control: bool, rpm: f64, sa: u8, engine: u8) -> Result<Frame, DbcError> {
        let m = Tsc1 {
            override_ctrl_mode: if control {
                Tsc1::OVERRIDE_CTRL_MODE_SPEED_CONTROL
            } else {
                Tsc1::OVERRIDE_CTRL_MODE_OVERRIDE_DISABLED
            },
            req_speed_ctrl_cond: Sig::Value(0.0),
            override_ctrl_mode_priority: Tsc1::OVERRIDE_CTRL_MODE_PRIORITY_MEDIUM,
            req_speed: if control {
                Sig::Value(rpm)
            } else {
                Sig::NotAvailable
            },
            req_torque: Sig::NotAvailable,
            transmission_rate: Sig::NotAvailable,
            // SPN 3350 P32: temporary powertrain control at 10 ms (J1939 DA, PGN 0).
            control_purpose: Tsc1::CONTROL_PURPOSE_TEMPORARY_POWERTRAIN_CONTROL,
            msg_counter: Sig::Value(0.0),
            msg_checksum: Sig::Value(0.0),
        };
        let f = tsc1_checksum::sealed_frame(&m, sa, engine, self.tsc1_counter);
        self.tsc1_counter = tsc1_checksum::next_counter(self.tsc1_counter);
        #[cfg(test)]
        if let (Some(EncodeFault::Tsc1ChecksumOffset(d)), true, Ok(fr)) = (self.fault, control, &f)
        {
            let mut data = [0u8; 8];
            data.copy_from_slice(fr.data());
            data[7] = (((data[7] >> 4).wrapping_add(d) & 0x0F) << 4) | (data[7] & 0x0F);
            return Frame::extended(fr.id(), &data);
        }
        f
    }
}

fn tc1(control: bool, gear: i32) -> Tc1 {
    Tc1 {
        gear_shift_inhibit_req: Tc1::GEAR_SHIFT_INHIBIT_REQ_ALLOWED,
        torq_conv_lockup_disable_req: Sig::NotAvailable,
        disengage_driveline_req: if control {
            Tc1::DISENGAGE_DRIVELINE_REQ_ALLOW_ENGAGE
        } else {
            Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE
        },
        reverse_gear_shift_inhibit_req: Sig::Value(1.0),
        req_percent_clutch_slip: Sig::NotAvailable,
        req_gear: Sig::Value(f64::from(gear)),
    }
}

/// MSSC: forward at `speed_mps`; released = zero speed and a zero setpoint limit.
fn mssc(speed_mps: f64, control: bool) -> Mssc {
    let v = if control { speed_mps } else { 0.0 };
    Mssc {
        speed_setpoint_cmd: Sig::Value(v),
        speed_setpoint_limit: Sig::Value(v),
        direction_cmd: Mssc::DIRECTION_CMD_FORWARD,
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;
    use dbc::j1939::pgn_of;
    use dbc::profile::TractorProfile;

    fn table() -> DrivetrainTable {
        TractorProfile::default_profile().unwrap().drivetrain
    }

    fn control() -> Command {
        Command::Control {
            rpm: 2000.0,
            gear: 3,
            curvature_per_m: 0.05,
        }
    }

    fn run(p: CommandProfile, cmd: Command, seconds: f64) -> Vec<Frame> {
        let mut e = CommandEmitter::new(p);
        let mut out = Vec::new();
        for k in 0..(seconds / 0.01).round() as u32 {
            let t = f64::from(k) * 0.01;
            for f in e.frames(cmd, t, 0x80, &EcuAddresses::default(), &table()) {
                out.push(f.unwrap());
            }
        }
        out
    }

    fn count(frames: &[Frame], pgn: u32) -> usize {
        frames.iter().filter(|f| pgn_of(f.id()) == pgn).count()
    }

    #[test]
    fn profiles_parse_by_name_and_from_toml() {
        for p in CommandProfile::ALL {
            assert_eq!(p.name().parse::<CommandProfile>(), Ok(p));
        }
        assert!("isobus".parse::<CommandProfile>().is_err());
        #[derive(Deserialize)]
        struct W {
            p: CommandProfile,
        }
        let w: W = toml::from_str("p = \"isobus-tecu\"").unwrap();
        assert_eq!(w.p, CommandProfile::IsobusTecu);
        assert_eq!(CommandProfile::default(), CommandProfile::J1939Direct);
    }

    #[test]
    fn j1939_direct_sends_tsc1_tc1_agsc_at_their_rates_with_purpose_p32() {
        let f = run(CommandProfile::J1939Direct, control(), 1.0);
        assert_eq!(count(&f, Tsc1::PGN), 100);
        assert_eq!(count(&f, Tc1::PGN), 20);
        assert_eq!(count(&f, Agsc::PGN), 10);
        assert_eq!(count(&f, Mssc::PGN), 0);
        let tsc1 = f.iter().find(|f| pgn_of(f.id()) == Tsc1::PGN).unwrap();
        assert_eq!(tsc1.id(), 0x0C00_0080);
        // Byte 5 bits 4-8: control purpose 31 (0b11111); bits 1-3 transmission rate n/a.
        assert_eq!(tsc1.data()[4], 0xFF);
        let m = Tsc1::from_frame(tsc1).unwrap();
        assert_eq!(m.control_purpose, Sig::Value(31.0));
        assert_eq!(m.req_speed, Sig::Value(2000.0));
        assert!(tsc1_checksum::verify(tsc1.id(), tsc1.data()).is_ok());
    }

    #[test]
    fn isobus_tecu_sends_mssc_with_the_table_speed_and_agsc_only() {
        let f = run(CommandProfile::IsobusTecu, control(), 1.0);
        assert_eq!(count(&f, Tsc1::PGN), 0);
        assert_eq!(count(&f, Tc1::PGN), 0);
        assert_eq!(count(&f, Agsc::PGN), 10);
        assert_eq!(count(&f, Mssc::PGN), 10);
        let mssc = f.iter().find(|f| pgn_of(f.id()) == Mssc::PGN).unwrap();
        assert_eq!(mssc.id(), 0x0CFD_4380);
        let m = Mssc::from_frame(mssc).unwrap();
        // 1.19 m/s at 2600 rpm in gear 3 -> 0.915 m/s at 2000 rpm, 1 mm/s resolution.
        let v = m.speed_setpoint_cmd.value().unwrap();
        assert!((v - 1.19 * 2000.0 / 2600.0).abs() < 0.0006, "{v}");
        assert_eq!(m.direction_cmd, Mssc::DIRECTION_CMD_FORWARD);
        // Bytes 5-7 unused, sent as 1s.
        assert_eq!(&mssc.data()[4..7], &[0xFF, 0xFF, 0xFF]);
        let wl = CommandProfile::IsobusTecu.whitelist(0x80, &EcuAddresses::default());
        assert!(f.iter().all(|fr| wl.contains(&fr.id())));
    }

    #[test]
    fn release_is_zero_speed_neutral_and_straight_in_both_profiles() {
        for p in CommandProfile::ALL {
            let f = run(p, Command::Release, 0.2);
            let agsc =
                Agsc::from_frame(f.iter().find(|f| pgn_of(f.id()) == Agsc::PGN).unwrap()).unwrap();
            assert_eq!(agsc.commanded_curvature, Sig::Value(0.0), "{p}");
            assert_eq!(
                agsc.curvature_cmd_status,
                Agsc::CURVATURE_CMD_STATUS_NOT_INTENDED_TO_STEER
            );
            match p {
                CommandProfile::J1939Direct => {
                    let t =
                        Tsc1::from_frame(f.iter().find(|f| pgn_of(f.id()) == Tsc1::PGN).unwrap())
                            .unwrap();
                    assert_eq!(
                        t.override_ctrl_mode,
                        Tsc1::OVERRIDE_CTRL_MODE_OVERRIDE_DISABLED
                    );
                    let c = Tc1::from_frame(f.iter().find(|f| pgn_of(f.id()) == Tc1::PGN).unwrap())
                        .unwrap();
                    assert_eq!(c.req_gear, Sig::Value(0.0));
                    assert_eq!(
                        c.disengage_driveline_req,
                        Tc1::DISENGAGE_DRIVELINE_REQ_DISENGAGE
                    );
                }
                CommandProfile::IsobusTecu => {
                    let m =
                        Mssc::from_frame(f.iter().find(|f| pgn_of(f.id()) == Mssc::PGN).unwrap())
                            .unwrap();
                    assert_eq!(m.speed_setpoint_cmd, Sig::Value(0.0));
                    assert_eq!(m.speed_setpoint_limit, Sig::Value(0.0));
                }
            }
        }
        // Neutral in the table is zero speed whatever the rpm.
        let neutral = Command::Control {
            rpm: 2600.0,
            gear: 0,
            curvature_per_m: 0.0,
        };
        assert_eq!(speed_setpoint_mps(&table(), neutral), 0.0);
        assert_eq!(speed_setpoint_mps(&table(), Command::Silent), 0.0);
    }

    #[test]
    fn a_change_of_state_goes_out_at_once() {
        let mut e = CommandEmitter::new(CommandProfile::IsobusTecu);
        let (ecus, tab) = (EcuAddresses::default(), table());
        assert_eq!(e.frames(control(), 0.0, 0x80, &ecus, &tab).len(), 2);
        assert!(e.frames(control(), 0.05, 0x80, &ecus, &tab).is_empty());
        e.all_due_at(0.05);
        let f = e.frames(Command::Release, 0.05, 0x80, &ecus, &tab);
        assert_eq!(f.len(), 2);
    }
}
