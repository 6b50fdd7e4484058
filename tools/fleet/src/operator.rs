//! The manager's requests to the master (issue #23 item 2): the page asks, the master commands.
//!
//! The master alone commands slaves (the paper's structure). The supervisor sends the master
//! a request in the link's own envelope, `AUTH1 <operator-id> <seq> @<slave>,<CG|CF|CS,...>
//! <tag>`, signed with the fleet key as an **operator** id: the role the master accepts for
//! requests and nothing else (a slave knows no operator id, so a request sent to a slave is an
//! unknown sender there). The master takes a request only
//! - authentic, from one of its operator ids, with a sequence number above the last (the link's
//!   [`Verifier`]; a datagram signed as the master itself or as one of its slaves is refused as
//!   reflected, a supervisor's STOP-only id is unknown here);
//! - stamped within the gateway's bounds of the master's clock ([`MAX_STAMP_AHEAD_S`],
//!   [`MAX_STAMP_AGE_S`]);
//! - a Table 1 command (CG, CF, CS) addressed to a slave of its roster, its fields within the
//!   link grammar's ranges;
//! - for a GOTO, a target inside the field ([`FieldMap::check_target`]).
//!
//! Anything else is refused with a typed [`Refusal`], counted, and changes nothing. Pure: bytes
//! and times in; the zenoh keys and the JSON the master answers with are here too, so the
//! master and the supervisor read them alike.

use crate::field_map::{FieldMap, TargetRefusal};
use crate::roster::{CommandSpec, Life, Roster};
use gateway::link::{Key, LinkError, LinkMessage, NodeId, Verifier};
use serde::{Deserialize, Serialize};

/// A request stamped further ahead of the master's clock than this is refused, s (the
/// gateway's `link.max_stamp_ahead_s` default).
pub const MAX_STAMP_AHEAD_S: f64 = 0.5;
/// A request stamped longer ago than this is refused, s (the gateway's `link.max_stamp_age_s`).
pub const MAX_STAMP_AGE_S: f64 = 5.0;
/// Version of the JSON of [`OperatorReply`] and [`CommandBoard`].
pub const OPERATOR_JSON_VERSION: u32 = 1;

/// The zenoh key the master takes requests on.
#[must_use]
pub fn request_key(fleet: &str, master: &str) -> String {
    gateway::telemetry::key_expr(fleet, master, "operator")
}

/// The zenoh key the master answers requests on.
#[must_use]
pub fn reply_key(fleet: &str, master: &str) -> String {
    gateway::telemetry::key_expr(fleet, master, "operator-reply")
}

/// The zenoh key of the master's command board (every slave's command and its life).
#[must_use]
pub fn board_key(fleet: &str, master: &str) -> String {
    gateway::telemetry::key_expr(fleet, master, "commands")
}

/// The zenoh key of the master's field map (published every second).
#[must_use]
pub fn field_key(fleet: &str, master: &str) -> String {
    gateway::telemetry::key_expr(fleet, master, "field")
}

/// An accepted request: `slave` is to run `spec`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request {
    /// The operator id that signed it.
    pub operator: NodeId,
    /// Its sequence number.
    pub seq: u64,
    /// The slave.
    pub slave: NodeId,
    /// The command.
    pub spec: CommandSpec,
}

/// Why a request was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// Not authentic, replayed, from an id that is not an operator, or not the link's grammar
    /// (a field out of its range among them).
    #[error("link: {0}")]
    Link(#[from] LinkError),
    /// Authentic, but not a request an operator may make.
    #[error("{header} is not an operator request (only CG, CF and CS are)")]
    NotACommand {
        /// The message's header.
        header: &'static str,
    },
    /// A command that names no slave.
    #[error("the command names no slave (@SLAVE,...)")]
    NotAddressed,
    /// A slave the master does not command.
    #[error("{0} is not in the master's roster")]
    UnknownSlave(String),
    /// Stamped too far ahead of the master's clock.
    #[error("stamp {stamp:.3} is {by_s:.3} s ahead of the master's clock (at most 0.5 s)")]
    StampAhead {
        /// The request's stamp, UNIX s.
        stamp: f64,
        /// By how much, s.
        by_s: f64,
    },
    /// Stamped too long ago.
    #[error("stamp {stamp:.3} is {by_s:.3} s old (at most 5 s)")]
    StampStale {
        /// The request's stamp, UNIX s.
        stamp: f64,
        /// By how much, s.
        by_s: f64,
    },
    /// A GOTO target outside the field.
    #[error("{0}")]
    Target(#[from] TargetRefusal),
}

/// Requests taken and refused, by kind.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct IntakeCounts {
    /// Accepted.
    pub accepted: u64,
    /// Refused by the link (see the verifier's own counts for which check).
    pub link: u64,
    /// Not CG, CF or CS.
    pub not_a_command: u64,
    /// Not addressed.
    pub not_addressed: u64,
    /// For a slave not in the roster.
    pub unknown_slave: u64,
    /// Stamped outside the bounds.
    pub stamp: u64,
    /// A GOTO target outside the field.
    pub target: u64,
}

impl IntakeCounts {
    /// All refusals.
    #[must_use]
    pub fn refused(&self) -> u64 {
        self.link
            + self.not_a_command
            + self.not_addressed
            + self.unknown_slave
            + self.stamp
            + self.target
    }
}

/// The master's intake of operator requests.
#[derive(Debug)]
pub struct OperatorIntake {
    verifier: Verifier,
    field: FieldMap,
    counts: IntakeCounts,
}

impl OperatorIntake {
    /// Requests signed with `key` by one of `operators` (1..=8 ids); `reflected`: the master's
    /// own id and its slaves' (a request signed as one of them is refused as reflected).
    pub fn new(
        key: Key,
        operators: &[String],
        reflected: &[String],
        field: FieldMap,
    ) -> Result<Self, LinkError> {
        let mut verifier = Verifier::new(key);
        verifier.bind_roles(operators, reflected)?;
        Ok(Self {
            verifier,
            field,
            counts: IntakeCounts::default(),
        })
    }

    /// The field the targets are judged against.
    #[must_use]
    pub fn field(&self) -> &FieldMap {
        &self.field
    }

    /// Counters.
    #[must_use]
    pub fn counts(&self) -> IntakeCounts {
        self.counts
    }

    /// The link's own counters of the datagrams it refused.
    #[must_use]
    pub fn link_counts(&self) -> gateway::link::RejectCounts {
        self.verifier.counts()
    }

    /// Judge one datagram received at `now_unix` (the master's clock, UNIX s); `master`: the
    /// master's newest fix (lat, lon). Nothing of `roster` changes here: the caller applies an
    /// accepted request ([`Roster::command`]).
    pub fn judge(
        &mut self,
        datagram: &[u8],
        now_unix: f64,
        roster: &Roster,
        master: Option<(f64, f64)>,
    ) -> Result<Request, Refusal> {
        self.judged(datagram, now_unix, roster, master)
            .map_err(|(why, _)| why)
    }

    /// [`OperatorIntake::judge`], with the authentic sender, sequence number and slave of a
    /// request refused after the link took it.
    fn judged(
        &mut self,
        datagram: &[u8],
        now_unix: f64,
        roster: &Roster,
        master: Option<(f64, f64)>,
    ) -> Result<Request, (Refusal, Option<Authentic>)> {
        let r = self.check(datagram, now_unix, roster, master);
        let c = &mut self.counts;
        match &r {
            Ok(_) => c.accepted += 1,
            Err((Refusal::Link(_), _)) => c.link += 1,
            Err((Refusal::NotACommand { .. }, _)) => c.not_a_command += 1,
            Err((Refusal::NotAddressed, _)) => c.not_addressed += 1,
            Err((Refusal::UnknownSlave(_), _)) => c.unknown_slave += 1,
            Err((Refusal::StampAhead { .. } | Refusal::StampStale { .. }, _)) => c.stamp += 1,
            Err((Refusal::Target(_), _)) => c.target += 1,
        }
        r
    }

    fn check(
        &mut self,
        datagram: &[u8],
        now_unix: f64,
        roster: &Roster,
        master: Option<(f64, f64)>,
    ) -> Result<Request, (Refusal, Option<Authentic>)> {
        let v = self
            .verifier
            .verify(datagram)
            .map_err(|e| (Refusal::Link(e), None))?;
        let from = Authentic {
            operator: v.sender,
            seq: v.seq,
            slave: v.to,
        };
        self.check_request(&v, now_unix, roster, master)
            .map_err(|e| (e, Some(from)))
    }

    fn check_request(
        &self,
        v: &gateway::link::Verified,
        now_unix: f64,
        roster: &Roster,
        master: Option<(f64, f64)>,
    ) -> Result<Request, Refusal> {
        let spec = match v.message {
            LinkMessage::GotoCommand {
                lat_deg,
                lon_deg,
                heading_deg,
                ..
            } => CommandSpec::Goto {
                lat_deg,
                lon_deg,
                heading_deg,
            },
            LinkMessage::FollowCommand {
                distance_m,
                offset_angle_deg,
                ..
            } => CommandSpec::Follow {
                distance_m,
                angle_deg: offset_angle_deg,
            },
            LinkMessage::StopCommand { .. } => CommandSpec::Stop,
            other => {
                return Err(Refusal::NotACommand {
                    header: other.header(),
                });
            }
        };
        let slave = v.to.ok_or(Refusal::NotAddressed)?;
        if !roster.has(&slave) {
            return Err(Refusal::UnknownSlave(slave.to_string()));
        }
        let stamp = v.message.t();
        if stamp - now_unix > MAX_STAMP_AHEAD_S {
            return Err(Refusal::StampAhead {
                stamp,
                by_s: stamp - now_unix,
            });
        }
        if now_unix - stamp > MAX_STAMP_AGE_S || stamp.is_nan() {
            return Err(Refusal::StampStale {
                stamp,
                by_s: now_unix - stamp,
            });
        }
        if let CommandSpec::Goto {
            lat_deg, lon_deg, ..
        } = spec
        {
            self.field.check_target(lat_deg, lon_deg, master)?;
        }
        Ok(Request {
            operator: v.sender,
            seq: v.seq,
            slave,
            spec,
        })
    }
}

/// Who sent a request the link took.
#[derive(Debug, Clone, Copy)]
struct Authentic {
    operator: NodeId,
    seq: u64,
    slave: Option<NodeId>,
}

/// Judge one request and apply it to `roster` when accepted: the request or the refusal, and
/// the answer to send (none for a datagram the link refused: its sender and sequence number
/// cannot be trusted, and an answer would only help a forger).
pub fn apply(
    intake: &mut OperatorIntake,
    roster: &mut Roster,
    datagram: &[u8],
    now_unix: f64,
    master: Option<(f64, f64)>,
) -> (Option<OperatorReply>, Result<Request, Refusal>) {
    let (from, result) = match intake.judged(datagram, now_unix, roster, master) {
        // judged() found the slave in the roster, so `command` cannot refuse it; were it to,
        // the refusal is answered, never a silent success.
        Ok(req) => (
            Some(Authentic {
                operator: req.operator,
                seq: req.seq,
                slave: Some(req.slave),
            }),
            roster
                .command(&req.slave, req.spec)
                .map(|()| req)
                .map_err(|e| Refusal::UnknownSlave(e.to_string())),
        ),
        Err((why, from)) => (from, Err(why)),
    };
    let reply = from.map(|a| OperatorReply {
        v: OPERATOR_JSON_VERSION,
        operator: a.operator.to_string(),
        seq: a.seq,
        slave: a.slave.map(|s| s.to_string()),
        accepted: result.is_ok(),
        reason: result.as_ref().err().map(ToString::to_string),
    });
    (reply, result)
}

/// The master's answer to an authentic request (`operator-reply`). A datagram the link refused
/// is not answered (its sender and sequence number cannot be trusted): the supervisor reports
/// "no answer".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OperatorReply {
    /// [`OPERATOR_JSON_VERSION`].
    pub v: u32,
    /// The operator id of the request.
    pub operator: String,
    /// Its sequence number.
    pub seq: u64,
    /// The slave it named, if any.
    pub slave: Option<String>,
    /// Taken into the roster.
    pub accepted: bool,
    /// Why not.
    pub reason: Option<String>,
}

/// One slave's line of the command board.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoardEntry {
    /// The slave.
    pub slave: String,
    /// Its command, if it has one.
    pub command: Option<CommandSpec>,
    /// `idle`, `sent`, `late` (sent, not acknowledged within 2 s), `acknowledged`, `stopped`.
    pub life: String,
    /// When first sent, UNIX s.
    pub sent_unix: Option<f64>,
    /// From the first send to the slave's status, s.
    pub ack_latency_s: Option<f64>,
    /// Datagrams sent for it.
    pub sends: u32,
    /// When its unrequested SS came, UNIX s.
    pub stopped_unix: Option<f64>,
}

/// What the master publishes of its roster (`commands`, at the telemetry's rate).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandBoard {
    /// [`OPERATOR_JSON_VERSION`].
    pub v: u32,
    /// The master's id.
    pub master: String,
    /// When published, UNIX s.
    pub t_unix: f64,
    /// One entry per roster slave.
    pub commands: Vec<BoardEntry>,
    /// The intake's counters.
    pub intake: IntakeCounts,
}

/// The board of `roster`; `to_unix` turns the roster's (monotonic) times into UNIX s.
#[must_use]
pub fn board_entries(roster: &Roster, to_unix: impl Fn(f64) -> f64) -> Vec<BoardEntry> {
    roster
        .entries()
        .map(|(slave, command, life)| {
            let (name, sent, ack, sends, stopped) = match life {
                Life::Idle => ("idle", None, None, 0, None),
                Life::Sent {
                    first_t,
                    sends,
                    late,
                    ..
                } => (
                    if late { "late" } else { "sent" },
                    Some(to_unix(first_t)),
                    None,
                    sends,
                    None,
                ),
                Life::Acknowledged {
                    first_t,
                    ack_t,
                    sends,
                } => (
                    "acknowledged",
                    Some(to_unix(first_t)),
                    Some(ack_t - first_t),
                    sends,
                    None,
                ),
                Life::Stopped { at_t } => ("stopped", None, None, 0, Some(to_unix(at_t))),
            };
            BoardEntry {
                slave: slave.to_string(),
                command,
                life: name.into(),
                sent_unix: sent,
                ack_latency_s: ack,
                sends,
                stopped_unix: stopped,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests;
