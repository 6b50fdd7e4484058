//! The receive checks (panda's `RxCheck`): for every feedback message the gateway reads, its
//! expected period, the ECU allowed to send it and the staleness limit, in one table
//! ([`RX_CHECKS`]). The feedback intake ([`crate::feedback`]) takes a frame only from the
//! table's source; the engage checks ([`crate::slave`]) refuse or drop the engagement when a
//! message is older than its limit.
//!
//! Staleness limit: `safety.feedback_periods` (default 3, ISO 11783 practice) times the
//! period; at the default it equals the DBC's `StaleTimeoutMs` (tested below).

use crate::config::EcuAddresses;
use dbc::MessageDef;
use dbc::messages::{Agmi, CogSogRapid, Eec1, Etc2, Gbsd, Mss, PositionRapid, VesselHeading, Wbsd};

/// One kind of feedback message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FeedbackKind {
    /// EEC1 engine speed.
    EngineSpeed,
    /// ETC2 gears.
    Gear,
    /// Guidance machine info (steering controller).
    Steering,
    /// Wheel-based speed.
    WheelSpeed,
    /// Ground-based speed.
    GroundSpeed,
    /// GNSS position.
    Position,
    /// GNSS COG/SOG.
    CogSog,
    /// GNSS heading.
    Heading,
    /// Machine Selected Speed from the tractor ECU (isobus-tecu profile only).
    MachineSpeed,
}

/// The ECU role whose configured address may send a message (`[ecus]` in the configuration).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EcuRole {
    /// `ecus.engine`.
    Engine,
    /// `ecus.transmission`.
    Transmission,
    /// `ecus.steering`.
    Steering,
    /// `ecus.gnss`.
    Gnss,
    /// `ecus.tecu`.
    Tecu,
}

impl EcuRole {
    /// The configured address of this role.
    pub fn address(self, ecus: &EcuAddresses) -> u8 {
        match self {
            EcuRole::Engine => ecus.engine,
            EcuRole::Transmission => ecus.transmission,
            EcuRole::Steering => ecus.steering,
            EcuRole::Gnss => ecus.gnss,
            EcuRole::Tecu => ecus.tecu,
        }
    }
}

/// One row of the receive-check table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RxCheck {
    /// The feedback it carries.
    pub kind: FeedbackKind,
    /// The message (name, PGN, length) in tractor.dbc.
    pub message: &'static MessageDef,
    /// Expected period, ms (the DBC's GenMsgCycleTime).
    pub period_ms: u32,
    /// The only ECU allowed to send it; a frame from any other source address is a fault.
    pub source: EcuRole,
    /// Required only in the `isobus-tecu` command profile (otherwise it is other traffic).
    pub tecu_only: bool,
}

impl RxCheck {
    /// The staleness limit: `periods` x the expected period, s.
    pub fn stale_limit_s(&self, periods: f64) -> f64 {
        periods * f64::from(self.period_ms) / 1000.0
    }
}

/// Every feedback message: period (ms), sender, profile. The periods are written out, not taken
/// from the generated constants, so the test against tractor.dbc can fail.
pub const RX_CHECKS: &[RxCheck] = &[
    row(FeedbackKind::EngineSpeed, Eec1::DEF, 20, EcuRole::Engine),
    row(FeedbackKind::Gear, Etc2::DEF, 100, EcuRole::Transmission),
    row(FeedbackKind::Steering, Agmi::DEF, 100, EcuRole::Steering),
    row(
        FeedbackKind::WheelSpeed,
        Wbsd::DEF,
        100,
        EcuRole::Transmission,
    ),
    row(FeedbackKind::GroundSpeed, Gbsd::DEF, 100, EcuRole::Gnss),
    row(
        FeedbackKind::Position,
        PositionRapid::DEF,
        100,
        EcuRole::Gnss,
    ),
    row(FeedbackKind::CogSog, CogSogRapid::DEF, 250, EcuRole::Gnss),
    row(
        FeedbackKind::Heading,
        VesselHeading::DEF,
        100,
        EcuRole::Gnss,
    ),
    RxCheck {
        tecu_only: true,
        ..row(FeedbackKind::MachineSpeed, Mss::DEF, 100, EcuRole::Tecu)
    },
];

const fn row(
    kind: FeedbackKind,
    message: &'static MessageDef,
    period_ms: u32,
    source: EcuRole,
) -> RxCheck {
    RxCheck {
        kind,
        message,
        period_ms,
        source,
        tecu_only: false,
    }
}

/// The row of the message carried by `pgn`, if it is feedback.
pub fn rx_check_of_pgn(pgn: u32) -> Option<&'static RxCheck> {
    RX_CHECKS.iter().find(|c| c.message.pgn == pgn)
}

impl FeedbackKind {
    /// Every kind every command profile needs.
    pub const ALL: [FeedbackKind; 8] = [
        FeedbackKind::EngineSpeed,
        FeedbackKind::Gear,
        FeedbackKind::Steering,
        FeedbackKind::WheelSpeed,
        FeedbackKind::GroundSpeed,
        FeedbackKind::Position,
        FeedbackKind::CogSog,
        FeedbackKind::Heading,
    ];

    /// Its row of [`RX_CHECKS`].
    pub fn rx_check(self) -> &'static RxCheck {
        // Every kind has exactly one row (tested); the fallback row is never reached.
        RX_CHECKS
            .iter()
            .find(|c| c.kind == self)
            .unwrap_or(&RX_CHECKS[0])
    }

    /// Its message definition.
    pub fn def(self) -> &'static MessageDef {
        self.rx_check().message
    }

    /// The kind carried by a PGN.
    pub fn of_pgn(pgn: u32) -> Option<Self> {
        rx_check_of_pgn(pgn).map(|c| c.kind)
    }

    /// The ECU address expected to send it.
    pub fn expected_source(self, ecus: &EcuAddresses) -> u8 {
        self.rx_check().source.address(ecus)
    }

    /// The staleness limit: `periods` x its period, s.
    pub fn stale_limit_s(self, periods: f64) -> f64 {
        self.rx_check().stale_limit_s(periods)
    }

    pub(crate) fn index(self) -> usize {
        self as usize
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
mod tests {
    use super::*;
    use crate::config::SafetyConfig;
    use std::collections::BTreeMap;

    /// A message of tractor.dbc as its text declares it (parsed here, not by the generator).
    #[derive(Debug, Default)]
    struct DbcMessage {
        name: String,
        sender: String,
        read_by_gateway: bool,
        cycle_ms: Option<u32>,
        stale_ms: Option<u32>,
    }

    fn dbc_messages() -> BTreeMap<u32, DbcMessage> {
        let text = include_str!("../../../dbc/tractor.dbc");
        let mut out: BTreeMap<u32, DbcMessage> = BTreeMap::new();
        let mut current = None;
        for line in text.lines() {
            let words: Vec<&str> = line.split_whitespace().collect();
            match words.as_slice() {
                ["BO_", id, name, _len, sender, ..] => {
                    let raw: u32 = id.parse().unwrap();
                    let pgn = dbc::j1939::pgn_of(raw & 0x1FFF_FFFF);
                    out.insert(
                        pgn,
                        DbcMessage {
                            name: name.trim_end_matches(':').to_owned(),
                            sender: (*sender).to_owned(),
                            ..DbcMessage::default()
                        },
                    );
                    current = Some(pgn);
                }
                ["SG_", ..] => {
                    let receivers = words.last().unwrap();
                    if receivers.split(',').any(|r| r == "Gateway") {
                        out.get_mut(&current.unwrap()).unwrap().read_by_gateway = true;
                    }
                }
                ["BA_", attr, "BO_", id, value] => {
                    let raw: u32 = id.parse().unwrap();
                    let pgn = dbc::j1939::pgn_of(raw & 0x1FFF_FFFF);
                    let v: u32 = value.trim_end_matches(';').parse().unwrap_or(0);
                    let m = out.get_mut(&pgn).unwrap();
                    match *attr {
                        "\"GenMsgCycleTime\"" => m.cycle_ms = Some(v),
                        "\"StaleTimeoutMs\"" => m.stale_ms = Some(v),
                        _ => {}
                    }
                }
                _ => {}
            }
        }
        out
    }

    #[test]
    fn the_table_covers_every_message_the_dbc_has_the_gateway_read() {
        let dbc = dbc_messages();
        // The bench's lockstep clock is read in lockstep runs only: not tractor feedback.
        let feedback: Vec<(&u32, &DbcMessage)> = dbc
            .iter()
            .filter(|(_, m)| m.read_by_gateway && m.sender != "Bench")
            .collect();
        assert_eq!(feedback.len(), 9, "{feedback:?}");
        for (pgn, m) in feedback {
            let row =
                rx_check_of_pgn(*pgn).unwrap_or_else(|| panic!("{} not in RX_CHECKS", m.name));
            assert_eq!(row.message.name, m.name);
        }
        // And nothing else: each row is a message the gateway reads, once.
        for (i, c) in RX_CHECKS.iter().enumerate() {
            assert!(dbc[&c.message.pgn].read_by_gateway, "{}", c.message.name);
            assert_eq!(c.kind.index(), i, "rows in FeedbackKind order");
            assert_eq!(c.kind.rx_check(), c);
        }
    }

    #[test]
    fn periods_and_stale_limits_equal_the_dbc() {
        let dbc = dbc_messages();
        let periods = SafetyConfig::default().feedback_periods;
        for c in RX_CHECKS {
            let m = &dbc[&c.message.pgn];
            assert_eq!(Some(c.period_ms), m.cycle_ms, "{}", m.name);
            let stale_ms = m
                .stale_ms
                .expect("every feedback message has StaleTimeoutMs");
            assert!(
                (c.stale_limit_s(periods) - f64::from(stale_ms) / 1000.0).abs() < 1e-12,
                "{}: {} s vs {stale_ms} ms",
                m.name,
                c.stale_limit_s(periods)
            );
        }
    }

    #[test]
    fn the_sender_of_each_row_is_the_dbc_node_of_its_role() {
        let dbc = dbc_messages();
        for c in RX_CHECKS {
            let node = match c.source {
                EcuRole::Engine => "Engine",
                EcuRole::Transmission => "Transmission",
                EcuRole::Steering => "SteeringCtl",
                EcuRole::Gnss => "Gnss",
                EcuRole::Tecu => "Tecu",
            };
            assert_eq!(dbc[&c.message.pgn].sender, node, "{}", c.message.name);
        }
        // The configured addresses, not the DBC defaults, are what the intake compares.
        let ecus = EcuAddresses {
            engine: 0x21,
            ..EcuAddresses::default()
        };
        assert_eq!(FeedbackKind::EngineSpeed.expected_source(&ecus), 0x21);
        assert_eq!(FeedbackKind::MachineSpeed.expected_source(&ecus), 0xF0);
        assert!(FeedbackKind::MachineSpeed.rx_check().tecu_only);
        assert_eq!(RX_CHECKS.iter().filter(|c| c.tecu_only).count(), 1);
    }
}
