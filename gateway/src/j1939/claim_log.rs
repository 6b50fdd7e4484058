//! What the operator is told about the gateway's J1939 address (ISO 11783-5 / J1939-81
//! address claim): the address it is claiming, the address it holds once the claim stands,
//! every change of it (lost to a stronger NAME, moved to another address), at info level; a
//! "cannot claim" (no address at all: the gateway stays silent) as an error.
//!
//! Pure: the claimer's state goes in after each frame / poll, typed events come out; the
//! caller logs them ([`ClaimEvent::log`]).

use dbc::address_claim::{ClaimState, Name};
use dbc::name_codes::NameLabels;

/// One change of the gateway's address.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClaimEvent {
    /// A claim for `address` went out.
    Claiming {
        /// The address claimed.
        address: u8,
    },
    /// The claim for `address` stood (250 ms without a winning contender).
    Claimed {
        /// The address held.
        address: u8,
    },
    /// The address changed from `from` to `to` (lost `from` to a lower NAME).
    Moved {
        /// The address given up.
        from: u8,
        /// The address claimed instead.
        to: u8,
        /// The NAME that took `from`, when known.
        winner: Option<Name>,
    },
    /// No address could be claimed: "cannot claim" sent, the gateway stays silent.
    CannotClaim {
        /// The address held or claimed before, if any.
        lost: Option<u8>,
        /// The NAME that took it, when known.
        winner: Option<Name>,
    },
}

impl ClaimEvent {
    /// The log level: an error for cannot-claim, info for the rest.
    pub fn level(&self) -> tracing::Level {
        match self {
            ClaimEvent::CannotClaim { .. } => tracing::Level::ERROR,
            _ => tracing::Level::INFO,
        }
    }

    /// Log the event at its level, with our NAME's table labels.
    pub fn log(&self, ours: &Name, t: f64) {
        let who = NameLabels::of(ours);
        match self.level() {
            tracing::Level::ERROR => tracing::error!(t, name = %who, "{self}"),
            _ => tracing::info!(t, name = %who, "{self}"),
        }
    }
}

impl std::fmt::Display for ClaimEvent {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let winner = |w: &Option<Name>| match w {
            Some(n) => format!(" to NAME 0x{:016X} ({})", n.to_u64(), NameLabels::of(n)),
            None => String::new(),
        };
        match self {
            ClaimEvent::Claiming { address } => {
                write!(f, "address claim: claiming 0x{address:02X}")
            }
            ClaimEvent::Claimed { address } => {
                write!(f, "address claim: claimed 0x{address:02X}")
            }
            ClaimEvent::Moved {
                from,
                to,
                winner: w,
            } => write!(
                f,
                "address claim: lost 0x{from:02X}{}, claiming 0x{to:02X}",
                winner(w)
            ),
            ClaimEvent::CannotClaim { lost, winner: w } => match lost {
                Some(a) => write!(
                    f,
                    "address claim: cannot claim an address (lost 0x{a:02X}{}); the gateway stays silent",
                    winner(w)
                ),
                None => write!(
                    f,
                    "address claim: cannot claim an address; the gateway stays silent"
                ),
            },
        }
    }
}

/// Turns successive claimer states into [`ClaimEvent`]s.
#[derive(Debug, Clone, Copy, Default)]
pub struct ClaimLog {
    last: Option<ClaimState>,
}

impl ClaimLog {
    /// A log that has seen nothing yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// The claimer's state now; `winner_of(address)` names the ECU that holds an address.
    /// Returns the event, if the state changed in a way worth telling.
    pub fn observe(
        &mut self,
        state: ClaimState,
        winner_of: impl Fn(u8) -> Option<Name>,
    ) -> Option<ClaimEvent> {
        let before = self.last.replace(state);
        let held = |s: Option<ClaimState>| match s {
            Some(ClaimState::Claiming { address, .. } | ClaimState::Claimed { address, .. }) => {
                Some(address)
            }
            _ => None,
        };
        let old = held(before);
        match state {
            ClaimState::Idle => None,
            ClaimState::Claiming { address, .. } => match old {
                Some(from) if from != address => Some(ClaimEvent::Moved {
                    from,
                    to: address,
                    winner: winner_of(from),
                }),
                // The same address again (a restart): tell only when it is news.
                Some(_) if matches!(before, Some(ClaimState::Claiming { .. })) => None,
                _ => Some(ClaimEvent::Claiming { address }),
            },
            ClaimState::Claimed { address, .. } => {
                (!matches!(before, Some(ClaimState::Claimed { address: a, .. }) if a == address))
                    .then_some(ClaimEvent::Claimed { address })
            }
            ClaimState::CannotClaim => {
                (!matches!(before, Some(ClaimState::CannotClaim))).then(|| {
                    ClaimEvent::CannotClaim {
                        lost: old,
                        winner: old.and_then(&winner_of),
                    }
                })
            }
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;
    use dbc::address_claim::{AddressClaimer, NameFields};
    use dbc::j1939::GLOBAL;
    use dbc::name_codes::{ProjectEcu, ecu_name_fields};

    fn name(identity: u32, arbitrary: bool) -> Name {
        Name::from_fields(&ecu_name_fields(
            ProjectEcu::Gateway,
            identity,
            0x7FF,
            arbitrary,
        ))
        .unwrap()
    }

    /// Drive a real claimer and collect the events, as the slave does.
    struct Rig {
        c: AddressClaimer,
        log: ClaimLog,
        events: Vec<ClaimEvent>,
    }

    impl Rig {
        fn new(me: Name) -> Self {
            Self {
                c: AddressClaimer::new(me, 0x80).unwrap(),
                log: ClaimLog::new(),
                events: Vec::new(),
            }
        }
        fn observe(&mut self) {
            let c = &self.c;
            if let Some(e) = self.log.observe(c.state(), |a| c.claimed_by(a)) {
                self.events.push(e);
            }
        }
    }

    #[test]
    fn claim_then_loss_to_a_stronger_name_then_cannot_claim() {
        let me = name(500, true);
        let mut r = Rig::new(me);
        r.observe();
        assert!(r.events.is_empty(), "idle tells nothing");
        r.c.start(0.0);
        r.observe();
        r.c.poll(0.1);
        r.observe();
        r.c.poll(0.3);
        r.observe();
        r.c.poll(0.4);
        r.observe();
        assert_eq!(
            r.events,
            vec![
                ClaimEvent::Claiming { address: 0x80 },
                ClaimEvent::Claimed { address: 0x80 }
            ]
        );
        // A lower NAME takes 0x80: we move to 0x81 and say to whom we lost it.
        let winner = Name::from_fields(&NameFields {
            identity_number: 1,
            ..NameFields::default()
        })
        .unwrap();
        let claim = winner.to_message().to_frame(0x80, GLOBAL).unwrap();
        r.c.on_frame(&claim, 1.0);
        r.observe();
        r.c.poll(1.3);
        r.observe();
        assert_eq!(
            r.events[2..],
            [
                ClaimEvent::Moved {
                    from: 0x80,
                    to: 0x81,
                    winner: Some(winner)
                },
                ClaimEvent::Claimed { address: 0x81 }
            ]
        );
        assert!(r.events.iter().all(|e| e.level() == tracing::Level::INFO));
        let moved = r.events[2].to_string();
        assert!(
            moved.contains("lost 0x80") && moved.contains("claiming 0x81"),
            "{moved}"
        );
        assert!(
            moved.contains("Global / Non-specific System / Engine"),
            "{moved}"
        );
    }

    #[test]
    fn cannot_claim_is_an_error_once() {
        let me = name(500, false);
        let mut r = Rig::new(me);
        r.c.start(0.0);
        r.observe();
        let winner = name(1, false);
        let claim = winner.to_message().to_frame(0x80, GLOBAL).unwrap();
        r.c.on_frame(&claim, 0.1);
        r.observe();
        r.c.poll(1.0);
        r.observe();
        assert_eq!(
            r.events,
            vec![
                ClaimEvent::Claiming { address: 0x80 },
                ClaimEvent::CannotClaim {
                    lost: Some(0x80),
                    winner: Some(winner)
                }
            ]
        );
        assert_eq!(r.events[1].level(), tracing::Level::ERROR);
        let text = r.events[1].to_string();
        assert!(
            text.contains("cannot claim") && text.contains("Off-vehicle Gateway"),
            "{text}"
        );
        // Logging does not panic without a subscriber.
        r.events[1].log(&me, 0.1);
    }
}
