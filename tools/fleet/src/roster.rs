//! The master's roster (issue #23 item 1): the fleet's slave ids, the Table 1 command each is
//! to run, and the life of that command — sent, re-sent every [`RESEND_S`] until the slave's
//! status for it comes back (SG for CG, SF with the same d and γ for CF, SS for CS; a slave that
//! did not engage answers SS, and the command keeps coming), acknowledged, or reported as not
//! acknowledged after [`ACK_DEADLINE_S`] (and still re-sent). A slave that answers SS while its
//! command was acknowledged and not a stop has stopped on its own (a link timeout, its
//! operator): the command is sent again, as master-sim does.
//!
//! Pure: time is passed in; [`Roster::due`] fills a caller-owned outbox.

use gateway::link::{LinkMessage, NodeId};

/// A command not acknowledged is sent again this often, s (the status period of Table 1).
pub const RESEND_S: f64 = 0.5;
/// A command not acknowledged this long after it was first sent is reported as failed, s.
pub const ACK_DEADLINE_S: f64 = 2.0;
/// Most slaves in a roster.
pub const MAX_SLAVES: usize = 64;

/// A Table 1 command for one slave, as given on the command line or by the operator
/// (JSON: `{"kind":"follow","distance_m":5,"angle_deg":90}`, `{"kind":"goto",...}`,
/// `{"kind":"stop"}`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum CommandSpec {
    /// FOLLOW at distance d, m, and angle γ, deg (Eq. 5).
    Follow {
        /// d, m.
        distance_m: f64,
        /// γ, deg.
        angle_deg: f64,
    },
    /// GOTO the target pose (WGS 84, deg; heading from north, deg).
    Goto {
        /// Latitude, deg.
        lat_deg: f64,
        /// Longitude, deg.
        lon_deg: f64,
        /// Heading, deg.
        heading_deg: f64,
    },
    /// STOP.
    Stop,
}

impl CommandSpec {
    /// The command stamped `t` (UNIX / GNSS time, s), rounded as the wire carries it.
    #[must_use]
    pub fn message(&self, t: f64) -> LinkMessage {
        match *self {
            Self::Follow {
                distance_m,
                angle_deg,
            } => LinkMessage::FollowCommand {
                t,
                distance_m,
                offset_angle_deg: angle_deg,
            },
            Self::Goto {
                lat_deg,
                lon_deg,
                heading_deg,
            } => LinkMessage::GotoCommand {
                t,
                lat_deg,
                lon_deg,
                heading_deg,
            },
            Self::Stop => LinkMessage::StopCommand { t },
        }
        .rounded()
    }

    /// Whether `status` is the slave's answer to this command: SF with the same d and γ as the
    /// wire carries them, any SG (it holds the slave's situation), SS for a STOP.
    #[must_use]
    pub fn acknowledged_by(&self, status: &LinkMessage) -> bool {
        let sent = self.message(0.0);
        match (sent, status.rounded()) {
            (
                LinkMessage::FollowCommand {
                    distance_m: d,
                    offset_angle_deg: a,
                    ..
                },
                LinkMessage::FollowStatus {
                    distance_m,
                    offset_angle_deg,
                    ..
                },
            ) => d == distance_m && a == offset_angle_deg,
            // SG carries the slave's situation, not the target (link_intake): it answers the GOTO.
            (LinkMessage::GotoCommand { .. }, LinkMessage::GotoStatus { .. }) => true,
            (LinkMessage::StopCommand { .. }, LinkMessage::StopStatus { .. }) => true,
            _ => false,
        }
    }

    /// FOLLOW, GOTO or STOP.
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            Self::Follow { .. } => "FOLLOW",
            Self::Goto { .. } => "GOTO",
            Self::Stop => "STOP",
        }
    }
}

/// What a roster or a command on the command line got wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RosterError {
    /// Not `SLAVE:follow:D:GAMMA`, `SLAVE:goto:LAT:LON:HEADING` or `SLAVE:stop`.
    #[error(
        "--command {0:?}: expected SLAVE:follow:D:GAMMA, SLAVE:goto:LAT:LON:HEADING or SLAVE:stop"
    )]
    Syntax(String),
    /// A number that does not parse or is not finite.
    #[error("--command {text:?}: {what} {value:?} is not a finite number")]
    Number {
        /// The whole spec.
        text: String,
        /// Which field.
        what: &'static str,
        /// What was given.
        value: String,
    },
    /// A value outside the link grammar's range (docs/link.md).
    #[error("--command {text:?}: {why}")]
    Range {
        /// The whole spec.
        text: String,
        /// The link's refusal.
        why: String,
    },
    /// A slave id outside the link grammar.
    #[error("slave id {0:?}: {1}")]
    BadId(String, String),
    /// A command for a slave not in the roster.
    #[error("--command for {0}, which is not in the roster (--slave)")]
    UnknownSlave(String),
    /// Two commands for one slave.
    #[error("two --command for {0}: give one")]
    TwoCommands(String),
    /// The same id twice in the roster.
    #[error("--slave {0} given twice")]
    Duplicate(String),
    /// More slaves than [`MAX_SLAVES`].
    #[error("{0} slaves in the roster: at most {MAX_SLAVES}")]
    TooMany(usize),
}

/// `SLAVE:follow:D:GAMMA`, `SLAVE:goto:LAT:LON:HEADING` or `SLAVE:stop`, values checked
/// against the link grammar.
pub fn parse_command(text: &str) -> Result<(NodeId, CommandSpec), RosterError> {
    let parts: Vec<&str> = text.split(':').collect();
    let num = |what: &'static str, v: &str| -> Result<f64, RosterError> {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| RosterError::Number {
                text: text.to_owned(),
                what,
                value: v.to_owned(),
            })
    };
    let (slave, spec) = match parts.as_slice() {
        [s, k, d, g] if k.eq_ignore_ascii_case("follow") => (
            *s,
            CommandSpec::Follow {
                distance_m: num("d", d)?,
                angle_deg: num("gamma", g)?,
            },
        ),
        [s, k, la, lo, h] if k.eq_ignore_ascii_case("goto") => (
            *s,
            CommandSpec::Goto {
                lat_deg: num("latitude", la)?,
                lon_deg: num("longitude", lo)?,
                heading_deg: num("heading", h)?,
            },
        ),
        [s, k] if k.eq_ignore_ascii_case("stop") => (*s, CommandSpec::Stop),
        _ => return Err(RosterError::Syntax(text.to_owned())),
    };
    let id = NodeId::new(slave).map_err(|e| RosterError::BadId(slave.to_owned(), e.to_string()))?;
    // The grammar's ranges: the message must format (and parse back) as the slave will read it.
    let m = spec.message(0.0);
    m.format()
        .map_err(|e| RosterError::Range {
            text: text.to_owned(),
            why: e.to_string(),
        })
        .and_then(|f| {
            LinkMessage::parse(f.as_bytes())
                .map(|_| ())
                .map_err(|e| RosterError::Range {
                    text: text.to_owned(),
                    why: e.to_string(),
                })
        })?;
    Ok((id, spec))
}

/// Where a slave's command stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Life {
    /// No command for it.
    Idle,
    /// Sent, not yet acknowledged.
    Sent {
        /// When first sent, s.
        first_t: f64,
        /// When last sent, s.
        last_t: f64,
        /// Datagrams sent.
        sends: u32,
        /// Reported as not acknowledged within [`ACK_DEADLINE_S`].
        late: bool,
    },
    /// Its status came back.
    Acknowledged {
        /// When first sent, s.
        first_t: f64,
        /// When the status came, s.
        ack_t: f64,
        /// Datagrams sent.
        sends: u32,
    },
    /// It answered SS to its command in force and, the roster holding after a stop
    /// ([`Roster::hold_after_stop`]), waits for the operator to command it again.
    Stopped {
        /// When the SS came, s.
        at_t: f64,
    },
}

/// Something worth saying about a command.
#[derive(Debug, Clone, PartialEq)]
pub enum RosterEvent {
    /// Its status came back.
    Acknowledged {
        /// The slave.
        slave: NodeId,
        /// FOLLOW, GOTO, STOP.
        command: &'static str,
        /// From the first send, s.
        latency_s: f64,
        /// Datagrams sent.
        sends: u32,
    },
    /// No status within [`ACK_DEADLINE_S`] (still re-sent).
    NotAcknowledged {
        /// The slave.
        slave: NodeId,
        /// FOLLOW, GOTO, STOP.
        command: &'static str,
        /// Datagrams sent.
        sends: u32,
    },
    /// It answered SS to a command in force: sent again.
    Reissued {
        /// The slave.
        slave: NodeId,
        /// FOLLOW, GOTO.
        command: &'static str,
    },
    /// It answered SS to a command in force; the roster holds it stopped until commanded again.
    Stopped {
        /// The slave.
        slave: NodeId,
        /// FOLLOW, GOTO.
        command: &'static str,
    },
}

#[derive(Debug, Clone)]
struct Slot {
    slave: NodeId,
    spec: Option<CommandSpec>,
    life: Life,
}

/// The fleet's slaves and their commands.
#[derive(Debug, Clone)]
pub struct Roster {
    slots: Vec<Slot>,
    /// Statuses that answered nothing we sent (counted, ignored).
    pub unmatched: u64,
    /// Commands sent again after an unrequested SS.
    pub reissued: u64,
    /// An unrequested SS holds the slave stopped instead of re-sending its command.
    hold_after_stop: bool,
}

impl Roster {
    /// The roster of `slaves` with one command at most each (`orders`).
    pub fn new(slaves: &[NodeId], orders: &[(NodeId, CommandSpec)]) -> Result<Self, RosterError> {
        if slaves.len() > MAX_SLAVES {
            return Err(RosterError::TooMany(slaves.len()));
        }
        let mut slots: Vec<Slot> = Vec::with_capacity(slaves.len());
        for s in slaves {
            if slots.iter().any(|x| x.slave == *s) {
                return Err(RosterError::Duplicate(s.to_string()));
            }
            slots.push(Slot {
                slave: *s,
                spec: None,
                life: Life::Idle,
            });
        }
        for (id, spec) in orders {
            let slot = slots
                .iter_mut()
                .find(|x| x.slave == *id)
                .ok_or_else(|| RosterError::UnknownSlave(id.to_string()))?;
            if slot.spec.is_some() {
                return Err(RosterError::TwoCommands(id.to_string()));
            }
            slot.spec = Some(*spec);
        }
        Ok(Self {
            slots,
            unmatched: 0,
            reissued: 0,
            hold_after_stop: false,
        })
    }

    /// From now on, a slave that answers SS to its command in force (a STOP from the
    /// supervisor, a link timeout, its own safety gate) stays stopped until the operator
    /// commands it again ([`Roster::command`]): with a human at the page, nothing re-engages a
    /// stopped tractor but that human.
    pub fn hold_after_stop(&mut self) {
        self.hold_after_stop = true;
    }

    /// Give `slave` a new command (the operator's): it is sent at the next [`Roster::due`], and
    /// its life starts again.
    pub fn command(&mut self, slave: &NodeId, spec: CommandSpec) -> Result<(), RosterError> {
        let slot = self
            .slots
            .iter_mut()
            .find(|x| x.slave == *slave)
            .ok_or_else(|| RosterError::UnknownSlave(slave.to_string()))?;
        slot.spec = Some(spec);
        slot.life = Life::Idle;
        Ok(())
    }

    /// Each slave with its command and where it stands, in roster order.
    pub fn entries(&self) -> impl Iterator<Item = (NodeId, Option<CommandSpec>, Life)> + '_ {
        self.slots.iter().map(|s| (s.slave, s.spec, s.life))
    }

    /// Whether `id` is one of ours.
    #[must_use]
    pub fn has(&self, id: &NodeId) -> bool {
        self.slots.iter().any(|s| s.slave == *id)
    }

    /// The life of `id`'s command.
    #[must_use]
    pub fn life(&self, id: &NodeId) -> Option<Life> {
        self.slots.iter().find(|s| s.slave == *id).map(|s| s.life)
    }

    /// The commands to send at `t` (first sends, and re-sends of those not acknowledged
    /// [`RESEND_S`] after the last), appended to `out` as (slave, message stamped `stamp`);
    /// the not-acknowledged reports due, appended to `events`.
    pub fn due(
        &mut self,
        t: f64,
        stamp: f64,
        out: &mut Vec<(NodeId, LinkMessage)>,
        events: &mut Vec<RosterEvent>,
    ) {
        for s in &mut self.slots {
            let Some(spec) = s.spec else { continue };
            match &mut s.life {
                Life::Idle => {
                    s.life = Life::Sent {
                        first_t: t,
                        last_t: t,
                        sends: 1,
                        late: false,
                    };
                    out.push((s.slave, spec.message(stamp)));
                }
                Life::Sent {
                    first_t,
                    last_t,
                    sends,
                    late,
                } => {
                    if !*late && t - *first_t >= ACK_DEADLINE_S - 1e-9 {
                        *late = true;
                        events.push(RosterEvent::NotAcknowledged {
                            slave: s.slave,
                            command: spec.name(),
                            sends: *sends,
                        });
                    }
                    if t - *last_t >= RESEND_S - 1e-9 {
                        *last_t = t;
                        *sends = sends.saturating_add(1);
                        out.push((s.slave, spec.message(stamp)));
                    }
                }
                Life::Acknowledged { .. } | Life::Stopped { .. } => {}
            }
        }
    }

    /// An authentic status `msg` from `from` at `t`.
    pub fn on_status(&mut self, from: &NodeId, msg: &LinkMessage, t: f64) -> Option<RosterEvent> {
        let Some(s) = self.slots.iter_mut().find(|s| s.slave == *from) else {
            self.unmatched += 1;
            return None;
        };
        let Some(spec) = s.spec else {
            self.unmatched += 1;
            return None;
        };
        match s.life {
            Life::Sent { first_t, sends, .. } if spec.acknowledged_by(msg) => {
                s.life = Life::Acknowledged {
                    first_t,
                    ack_t: t,
                    sends,
                };
                Some(RosterEvent::Acknowledged {
                    slave: s.slave,
                    command: spec.name(),
                    latency_s: t - first_t,
                    sends,
                })
            }
            // It stopped while its command was in force: hold it, or send the command again.
            Life::Acknowledged { .. }
                if matches!(msg, LinkMessage::StopStatus { .. })
                    && spec != CommandSpec::Stop
                    && self.hold_after_stop =>
            {
                s.life = Life::Stopped { at_t: t };
                Some(RosterEvent::Stopped {
                    slave: s.slave,
                    command: spec.name(),
                })
            }
            Life::Acknowledged { .. }
                if matches!(msg, LinkMessage::StopStatus { .. }) && spec != CommandSpec::Stop =>
            {
                s.life = Life::Idle;
                self.reissued += 1;
                Some(RosterEvent::Reissued {
                    slave: s.slave,
                    command: spec.name(),
                })
            }
            _ => {
                self.unmatched += 1;
                None
            }
        }
    }

    /// One line per slave for the exit summary.
    #[must_use]
    pub fn summary(&self) -> Vec<String> {
        self.slots
            .iter()
            .map(|s| {
                let what = s.spec.map_or("no command", |c| c.name());
                match s.life {
                    Life::Idle => format!("{}: {what}", s.slave),
                    Life::Sent { sends, .. } => {
                        format!("{}: {what} NOT acknowledged ({sends} sends)", s.slave)
                    }
                    Life::Stopped { .. } => {
                        format!(
                            "{}: {what} stopped (SS), held until commanded again",
                            s.slave
                        )
                    }
                    Life::Acknowledged {
                        first_t,
                        ack_t,
                        sends,
                    } => format!(
                        "{}: {what} acknowledged after {:.3} s ({sends} sends)",
                        s.slave,
                        ack_t - first_t
                    ),
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]
    use super::*;

    fn id(s: &str) -> NodeId {
        NodeId::new(s).unwrap()
    }

    #[test]
    fn commands_parse_and_the_grammar_s_ranges_are_kept() {
        assert_eq!(
            parse_command("slave1:follow:2:45").unwrap(),
            (
                id("slave1"),
                CommandSpec::Follow {
                    distance_m: 2.0,
                    angle_deg: 45.0
                }
            )
        );
        assert_eq!(
            parse_command("s2:GOTO:43.07:141.34:90").unwrap().1,
            CommandSpec::Goto {
                lat_deg: 43.07,
                lon_deg: 141.34,
                heading_deg: 90.0
            }
        );
        assert_eq!(parse_command("s3:stop").unwrap().1, CommandSpec::Stop);
        for bad in [
            "slave1:follow:2",
            "slave1:jump:1:2",
            "",
            "slave1",
            "slave1:stop:now",
        ] {
            assert!(
                matches!(parse_command(bad), Err(RosterError::Syntax(_))),
                "{bad}"
            );
        }
        for bad in ["s:follow:NaN:45", "s:follow:2:inf", "s:goto:x:1:2"] {
            assert!(
                matches!(parse_command(bad), Err(RosterError::Number { .. })),
                "{bad}"
            );
        }
        // d in (0, 100], gamma in [-180, 180], latitude in [-90, 90] (docs/link.md).
        for bad in [
            "s:follow:0:45",
            "s:follow:101:45",
            "s:follow:2:181",
            "s:goto:91:0:0",
        ] {
            assert!(
                matches!(parse_command(bad), Err(RosterError::Range { .. })),
                "{bad}"
            );
        }
        assert!(matches!(
            parse_command("bad id!:stop"),
            Err(RosterError::BadId(..))
        ));
    }

    #[test]
    fn a_roster_refuses_unknown_duplicate_and_double_orders() {
        let f = CommandSpec::Follow {
            distance_m: 2.0,
            angle_deg: 45.0,
        };
        assert!(matches!(
            Roster::new(&[id("a")], &[(id("b"), f)]),
            Err(RosterError::UnknownSlave(_))
        ));
        assert!(matches!(
            Roster::new(&[id("a"), id("a")], &[]),
            Err(RosterError::Duplicate(_))
        ));
        assert!(matches!(
            Roster::new(&[id("a")], &[(id("a"), f), (id("a"), CommandSpec::Stop)]),
            Err(RosterError::TwoCommands(_))
        ));
        let many: Vec<NodeId> = (0..=MAX_SLAVES).map(|i| id(&format!("s{i}"))).collect();
        assert!(matches!(
            Roster::new(&many, &[]),
            Err(RosterError::TooMany(_))
        ));
    }

    #[test]
    fn a_command_is_resent_every_half_second_until_its_status_comes_back() {
        let f = CommandSpec::Follow {
            distance_m: 2.0,
            angle_deg: 45.0,
        };
        let mut r = Roster::new(&[id("a"), id("b")], &[(id("a"), f)]).unwrap();
        let (mut out, mut ev) = (Vec::new(), Vec::new());
        let mut sends = Vec::new();
        // 10 ms steps over 3 s; no answer.
        for k in 0..=300 {
            let t = f64::from(k) * 0.01;
            out.clear();
            r.due(t, 1000.0 + t, &mut out, &mut ev);
            for (to, m) in &out {
                assert_eq!(*to, id("a"));
                assert_eq!(m.header(), "CF");
                sends.push(t);
            }
        }
        // At 0, 0.5, ..., 3.0 s: 7 sends; reported late once, at 2 s, after the 4 of [0, 2) s.
        assert_eq!(sends.len(), 7, "{sends:?}");
        assert!(
            (sends[1] - 0.5).abs() < 1e-9 && (sends[6] - 3.0).abs() < 1e-9,
            "{sends:?}"
        );
        assert_eq!(
            ev,
            [RosterEvent::NotAcknowledged {
                slave: id("a"),
                command: "FOLLOW",
                sends: 4
            }]
        );
        // A status with other values acknowledges nothing; the right one does.
        let other = LinkMessage::FollowStatus {
            t: 0.0,
            distance_m: 3.0,
            offset_angle_deg: 45.0,
        };
        assert_eq!(r.on_status(&id("a"), &other, 3.1), None);
        let sf = LinkMessage::FollowStatus {
            t: 0.0,
            distance_m: 2.0,
            offset_angle_deg: 45.0,
        };
        let e = r.on_status(&id("a"), &sf, 3.2).unwrap();
        assert!(
            matches!(e, RosterEvent::Acknowledged { sends: 7, .. }),
            "{e:?}"
        );
        if let RosterEvent::Acknowledged { latency_s, .. } = e {
            assert!((latency_s - 3.2).abs() < 1e-9);
        }
        out.clear();
        r.due(10.0, 0.0, &mut out, &mut ev);
        assert!(out.is_empty(), "acknowledged: nothing more to send");
        // b has no command: its statuses are unmatched; so are strangers'.
        assert_eq!(r.on_status(&id("b"), &sf, 3.3), None);
        assert_eq!(r.on_status(&id("zz"), &sf, 3.3), None);
        assert_eq!(r.unmatched, 3);
    }

    #[test]
    fn a_slave_that_stops_on_its_own_gets_its_command_again() {
        let g = CommandSpec::Goto {
            lat_deg: 43.0712345,
            lon_deg: 141.3456789,
            heading_deg: 90.0,
        };
        let mut r = Roster::new(&[id("a")], &[(id("a"), g)]).unwrap();
        let (mut out, mut ev) = (Vec::new(), Vec::new());
        r.due(0.0, 0.0, &mut out, &mut ev);
        let sg = LinkMessage::GotoStatus {
            t: 0.0,
            lat_deg: 43.0712345,
            lon_deg: 141.3456789,
            heading_deg: 90.0,
        };
        assert!(matches!(
            r.on_status(&id("a"), &sg, 0.1),
            Some(RosterEvent::Acknowledged { .. })
        ));
        let ss = LinkMessage::StopStatus { t: 0.0 };
        assert!(matches!(
            r.on_status(&id("a"), &ss, 5.0),
            Some(RosterEvent::Reissued { .. })
        ));
        out.clear();
        r.due(5.01, 0.0, &mut out, &mut ev);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].1.header(), "CG");
        assert_eq!(r.reissued, 1);
        // A STOP acknowledged by SS is not re-sent on the next SS.
        let mut s = Roster::new(&[id("a")], &[(id("a"), CommandSpec::Stop)]).unwrap();
        s.due(0.0, 0.0, &mut out, &mut ev);
        assert!(matches!(
            s.on_status(&id("a"), &ss, 0.1),
            Some(RosterEvent::Acknowledged { .. })
        ));
        assert_eq!(s.on_status(&id("a"), &ss, 0.6), None);
        assert_eq!(s.reissued, 0);
    }

    #[test]
    fn held_after_a_stop_a_slave_waits_for_the_operator() {
        let f = CommandSpec::Follow {
            distance_m: 5.0,
            angle_deg: 90.0,
        };
        let mut r = Roster::new(&[id("a"), id("b")], &[]).unwrap();
        r.hold_after_stop();
        let (mut out, mut ev) = (Vec::new(), Vec::new());
        r.due(0.0, 0.0, &mut out, &mut ev);
        assert!(out.is_empty(), "no command yet");
        assert_eq!(
            r.command(&id("zz"), f),
            Err(RosterError::UnknownSlave("zz".into()))
        );
        r.command(&id("a"), f).unwrap();
        r.due(1.0, 0.0, &mut out, &mut ev);
        assert_eq!(out.len(), 1);
        let sf = LinkMessage::FollowStatus {
            t: 0.0,
            distance_m: 5.0,
            offset_angle_deg: 90.0,
        };
        assert!(matches!(
            r.on_status(&id("a"), &sf, 1.1),
            Some(RosterEvent::Acknowledged { .. })
        ));
        let ss = LinkMessage::StopStatus { t: 0.0 };
        assert_eq!(
            r.on_status(&id("a"), &ss, 4.0),
            Some(RosterEvent::Stopped {
                slave: id("a"),
                command: "FOLLOW"
            })
        );
        assert_eq!(r.life(&id("a")), Some(Life::Stopped { at_t: 4.0 }));
        out.clear();
        for k in 0..100 {
            r.due(4.0 + f64::from(k) * 0.1, 0.0, &mut out, &mut ev);
        }
        assert!(out.is_empty(), "held: nothing re-sent: {out:?}");
        assert_eq!(r.reissued, 0);
        // RE-ENGAGE: the same command again.
        r.command(&id("a"), f).unwrap();
        r.due(20.0, 0.0, &mut out, &mut ev);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].1.header(), "CF");
        let entries: Vec<_> = r.entries().collect();
        assert_eq!(entries.len(), 2);
        assert!(matches!(entries[0].2, Life::Sent { sends: 1, .. }));
        assert_eq!(entries[1].1, None);
    }
}
