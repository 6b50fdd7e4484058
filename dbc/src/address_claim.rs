//! J1939-81 / ISO 11783-5 address claim as a pure state machine: frames and time in, frames out.
//!
//! The claimer sends a request for address claim (PGN 59904 asking for PGN 60928, from the null
//! address 254 to global) and its own Address Claimed (PGN 60928) for the preferred address.
//! A contending claim for the same address is settled by NAME: the lower 64-bit NAME wins. The
//! winner re-sends its claim (defends); a loser that is arbitrary-address capable claims the
//! first free address in 128..=247, otherwise it sends "cannot claim" (Address Claimed from
//! 254) and stays silent. With no winning contender for 250 ms the claim stands, and the ECU
//! may transmit other traffic 250 ms after that (ISO 11783-5 4.5.2 d).
//!
//! Simplifications, documented: no random initial delay before the first claim and no random
//! 0–153 ms delay before a "cannot claim" answer to a request (answers go out at once); an
//! Address Claimed carrying our own NAME is taken as our own frame looped back and ignored.
//! Time is `t` in seconds; a non-finite `t` is replaced by the last finite time seen (0 before
//! any), and time never runs backwards inside the claimer (an earlier `t` counts as the latest).

use crate::DbcError;
use crate::frame::Frame;
use crate::j1939::{GLOBAL, J1939Id, NULL_ADDRESS, PGN_ADDRESS_CLAIMED, PGN_REQUEST, pgn_of};
use crate::messages::{AddressClaimed, Request};
use crate::signal::Sig;

/// The contention window after a claim (ISO 11783-5 4.5.2, J1939-81 4.4.3), s.
pub const CONTENTION_WINDOW_S: f64 = 0.25;
/// Delay after a claim stands before other traffic may start (ISO 11783-5 4.5.2 d), s.
pub const TRANSMIT_DELAY_S: f64 = 0.25;
/// First address of the self-configurable range an arbitrary-address-capable ECU may take.
pub const DYNAMIC_FIRST: u8 = 128;
/// Last address of that range.
pub const DYNAMIC_LAST: u8 = 247;
/// Highest address a CF may claim (254 is null, 255 global).
pub const MAX_CLAIMABLE: u8 = 253;

/// A 64-bit ISO 11783-5 / J1939-81 NAME, sent little-endian in bytes 1–8 of PGN 60928.
///
/// Bits: 0–20 identity number, 21–31 manufacturer code, 32–34 ECU instance, 35–39 function
/// instance, 40–47 function, 48 reserved (always 0 here), 49–55 vehicle system, 56–59 vehicle
/// system instance, 60–62 industry group, 63 arbitrary address capable.
///
/// Equality, hashing and ordering go by [`Name::to_u64`]: a lower NAME has higher priority and
/// wins a contended address. `to_u64` masks each field to its width; [`Name::from_fields`]
/// rejects a field that does not fit instead.
#[derive(Debug, Clone, Copy, Default)]
pub struct Name {
    /// Identity number, 21 bits (serial number).
    pub identity_number: u32,
    /// Manufacturer code, 11 bits.
    pub manufacturer_code: u16,
    /// ECU instance, 3 bits.
    pub ecu_instance: u8,
    /// Function instance, 5 bits.
    pub function_instance: u8,
    /// Function, 8 bits.
    pub function: u8,
    /// Vehicle system, 7 bits.
    pub vehicle_system: u8,
    /// Vehicle system instance, 4 bits.
    pub vehicle_system_instance: u8,
    /// Industry group, 3 bits (2 = agricultural and forestry equipment).
    pub industry_group: u8,
    /// Bit 63: may the ECU take an address of its own choosing after losing its preferred one.
    pub arbitrary_address_capable: bool,
}

/// The fields of a NAME before validation; the same struct as [`Name`].
pub type NameFields = Name;

impl PartialEq for Name {
    fn eq(&self, other: &Self) -> bool {
        self.to_u64() == other.to_u64()
    }
}

impl Eq for Name {}

impl std::hash::Hash for Name {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.to_u64().hash(state);
    }
}

impl PartialOrd for Name {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Name {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.to_u64().cmp(&other.to_u64())
    }
}

/// (field name, shift, width) of the NAME layout, reserved bit 48 and bit 63 excluded.
const LAYOUT: [(&str, u32, u32); 8] = [
    ("identity_number", 0, 21),
    ("manufacturer_code", 21, 11),
    ("ecu_instance", 32, 3),
    ("function_instance", 35, 5),
    ("function", 40, 8),
    ("vehicle_system", 49, 7),
    ("vehicle_system_instance", 56, 4),
    ("industry_group", 60, 3),
];

fn bits(raw: u64, shift: u32, width: u32) -> u64 {
    (raw >> shift) & ((1u64 << width) - 1)
}

impl Name {
    fn values(&self) -> [u64; 8] {
        [
            u64::from(self.identity_number),
            u64::from(self.manufacturer_code),
            u64::from(self.ecu_instance),
            u64::from(self.function_instance),
            u64::from(self.function),
            u64::from(self.vehicle_system),
            u64::from(self.vehicle_system_instance),
            u64::from(self.industry_group),
        ]
    }

    /// A NAME from its 64-bit value (the reserved bit 48 is dropped).
    pub fn from_u64(raw: u64) -> Self {
        Self {
            identity_number: bits(raw, 0, 21) as u32,
            manufacturer_code: bits(raw, 21, 11) as u16,
            ecu_instance: bits(raw, 32, 3) as u8,
            function_instance: bits(raw, 35, 5) as u8,
            function: bits(raw, 40, 8) as u8,
            vehicle_system: bits(raw, 49, 7) as u8,
            vehicle_system_instance: bits(raw, 56, 4) as u8,
            industry_group: bits(raw, 60, 3) as u8,
            arbitrary_address_capable: raw >> 63 == 1,
        }
    }

    /// The 64-bit value, each field masked to its width.
    pub fn to_u64(&self) -> u64 {
        let mut raw = u64::from(self.arbitrary_address_capable) << 63;
        for ((_, shift, width), v) in LAYOUT.iter().zip(self.values()) {
            raw |= (v & ((1u64 << width) - 1)) << shift;
        }
        raw
    }

    /// The 8 data bytes of an Address Claimed frame.
    pub fn to_le_bytes(&self) -> [u8; 8] {
        self.to_u64().to_le_bytes()
    }

    /// The NAME of `fields`, checked: a field wider than its bit width is an error.
    pub fn from_fields(fields: &NameFields) -> Result<Self, DbcError> {
        for ((field, _, width), v) in LAYOUT.iter().zip(fields.values()) {
            if v >> width != 0 {
                return Err(DbcError::BadJ1939Field {
                    field,
                    value: u32::try_from(v).unwrap_or(u32::MAX),
                });
            }
        }
        Ok(*fields)
    }

    /// True when this NAME wins an address contested by `other` (lower value wins).
    pub fn wins_against(&self, other: &Name) -> bool {
        self.to_u64() < other.to_u64()
    }

    /// The generated Address Claimed message carrying this NAME.
    pub fn to_message(&self) -> AddressClaimed {
        let raw = self.to_u64();
        let v = |shift, width| Sig::Value(bits(raw, shift, width) as f64);
        AddressClaimed {
            identity_number: v(0, 21),
            manufacturer_code: v(21, 11),
            ecu_instance: v(32, 3),
            function_instance: v(35, 5),
            function: v(40, 8),
            name_reserved: v(48, 1),
            vehicle_system: v(49, 7),
            vehicle_system_instance: v(56, 4),
            industry_group: v(60, 3),
            arbitrary_address_capable: v(63, 1),
        }
    }

    /// The NAME in a decoded Address Claimed message; `None` if a signal is not a whole value
    /// within its width.
    pub fn from_message(m: &AddressClaimed) -> Option<Self> {
        let parts = [
            (m.identity_number, 0, 21),
            (m.manufacturer_code, 21, 11),
            (m.ecu_instance, 32, 3),
            (m.function_instance, 35, 5),
            (m.function, 40, 8),
            (m.name_reserved, 48, 1),
            (m.vehicle_system, 49, 7),
            (m.vehicle_system_instance, 56, 4),
            (m.industry_group, 60, 3),
            (m.arbitrary_address_capable, 63, 1),
        ];
        let mut raw = 0u64;
        for (sig, shift, width) in parts {
            let v = sig.value()?;
            let max = ((1u64 << width) - 1) as f64;
            if !(0.0..=max).contains(&v) || v.fract() != 0.0 {
                return None;
            }
            raw |= (v as u64) << shift;
        }
        Some(Self::from_u64(raw))
    }

    /// The NAME and source address of an Address Claimed frame (PGN and length checked).
    pub fn from_claim_frame(frame: &Frame) -> Result<(Self, u8), DbcError> {
        AddressClaimed::from_frame(frame)?;
        let mut bytes = [0u8; 8];
        bytes.copy_from_slice(frame.data());
        Ok((
            Self::from_u64(u64::from_le_bytes(bytes)),
            J1939Id::from_raw(frame.id()).source,
        ))
    }
}

/// Where the claimer stands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClaimState {
    /// Not started yet.
    Idle,
    /// Claim for `address` sent at `since`; contention window open.
    Claiming {
        /// The address claimed.
        address: u8,
        /// When the claim was sent, s.
        since: f64,
    },
    /// The claim for `address` stood at `since` (claim time + 250 ms).
    Claimed {
        /// The address held.
        address: u8,
        /// When the claim stood, s.
        since: f64,
    },
    /// No address could be claimed; "cannot claim" was sent and the ECU stays silent.
    CannotClaim,
}

/// Address claim for one ECU, plus a table of the addresses other ECUs hold.
#[derive(Debug, Clone)]
pub struct AddressClaimer {
    name: Name,
    preferred: u8,
    state: ClaimState,
    /// NAME holding each address 0..=253, as last claimed by another ECU.
    others: [Option<Name>; MAX_CLAIMABLE as usize + 1],
    last_t: Option<f64>,
}

impl AddressClaimer {
    /// A claimer for `name` preferring `preferred_address` (0..=253).
    pub fn new(name: Name, preferred_address: u8) -> Result<Self, DbcError> {
        if preferred_address > MAX_CLAIMABLE {
            return Err(DbcError::BadJ1939Field {
                field: "preferred address",
                value: u32::from(preferred_address),
            });
        }
        Ok(Self {
            name,
            preferred: preferred_address,
            state: ClaimState::Idle,
            others: [None; MAX_CLAIMABLE as usize + 1],
            last_t: None,
        })
    }

    /// Our NAME.
    pub fn name(&self) -> Name {
        self.name
    }

    /// The current state.
    pub fn state(&self) -> ClaimState {
        self.state
    }

    /// The address being claimed or held; `None` when idle or unable to claim.
    pub fn address(&self) -> Option<u8> {
        match self.state {
            ClaimState::Claiming { address, .. } | ClaimState::Claimed { address, .. } => {
                Some(address)
            }
            ClaimState::Idle | ClaimState::CannotClaim => None,
        }
    }

    /// True once 250 ms have passed since the claim stood (ISO 11783-5 4.5.2 d). Answers to a
    /// request for address claim are sent regardless, by `on_frame`.
    pub fn may_transmit(&self, t: f64) -> bool {
        match self.state {
            ClaimState::Claimed { since, .. } => t >= since + TRANSMIT_DELAY_S,
            _ => false,
        }
    }

    /// The NAME of the other ECU that claimed `address`, if any.
    pub fn claimed_by(&self, address: u8) -> Option<Name> {
        self.others.get(usize::from(address)).copied().flatten()
    }

    /// The address another ECU with `name` claimed, if any.
    pub fn address_of(&self, name: Name) -> Option<u8> {
        self.others
            .iter()
            .position(|n| *n == Some(name))
            .and_then(|i| u8::try_from(i).ok())
    }

    /// True when `frame` comes from the address that the ECU named `name` has claimed.
    pub fn is_from(&self, frame: &Frame, name: Name) -> bool {
        frame.is_extended() && self.address_of(name) == Some(J1939Id::from_raw(frame.id()).source)
    }

    fn clock(&mut self, t: f64) -> f64 {
        let now = match self.last_t {
            Some(last) if !(t.is_finite() && t > last) => last,
            _ if t.is_finite() => t,
            _ => 0.0,
        };
        self.last_t = Some(now);
        now
    }

    /// Begin: the request for address claim (0x18EAFFFE, 00 EE 00) and our claim of the
    /// preferred address. Calling it again restarts the claim.
    pub fn start(&mut self, t: f64) -> Vec<Frame> {
        let now = self.clock(t);
        let mut out = Vec::new();
        let request = Request {
            requested_pgn: Sig::Value(f64::from(PGN_ADDRESS_CLAIMED)),
        };
        push(&mut out, request.to_frame(NULL_ADDRESS, GLOBAL));
        out.extend(self.claim(self.preferred, now));
        out
    }

    fn claim(&mut self, address: u8, now: f64) -> Vec<Frame> {
        self.state = ClaimState::Claiming {
            address,
            since: now,
        };
        self.claim_frame(address)
    }

    fn claim_frame(&self, source: u8) -> Vec<Frame> {
        let mut out = Vec::new();
        push(&mut out, self.name.to_message().to_frame(source, GLOBAL));
        out
    }

    /// Give up `lost` to a winner: move to a free dynamic address or announce cannot-claim.
    fn lose(&mut self, lost: u8, now: f64) -> Vec<Frame> {
        let free =
            (DYNAMIC_FIRST..=DYNAMIC_LAST).find(|&a| a != lost && self.claimed_by(a).is_none());
        match free {
            Some(a) if self.name.arbitrary_address_capable => self.claim(a, now),
            _ => {
                self.state = ClaimState::CannotClaim;
                self.claim_frame(NULL_ADDRESS)
            }
        }
    }

    fn forget(&mut self, name: Name) {
        for slot in self.others.iter_mut().filter(|n| **n == Some(name)) {
            *slot = None;
        }
    }

    /// Handle one received frame; returns the frames to send in reply.
    pub fn on_frame(&mut self, frame: &Frame, t: f64) -> Vec<Frame> {
        let now = self.clock(t);
        if !frame.is_extended() {
            return Vec::new();
        }
        match pgn_of(frame.id()) {
            PGN_ADDRESS_CLAIMED => self.on_claim(frame, now),
            PGN_REQUEST => self.on_request(frame),
            _ => Vec::new(),
        }
    }

    fn on_claim(&mut self, frame: &Frame, now: f64) -> Vec<Frame> {
        let Ok((their, source)) = Name::from_claim_frame(frame) else {
            return Vec::new();
        };
        if their == self.name {
            return Vec::new(); // our own frame looped back
        }
        self.forget(their);
        if source > MAX_CLAIMABLE {
            return Vec::new(); // "cannot claim" from 254: that ECU holds no address
        }
        match self.address() {
            Some(ours) if ours == source => {
                if self.name.wins_against(&their) {
                    self.claim_frame(ours) // defend; the contender must move
                } else {
                    self.others[usize::from(source)] = Some(their);
                    self.lose(ours, now)
                }
            }
            _ => {
                self.others[usize::from(source)] = Some(their);
                Vec::new()
            }
        }
    }

    fn on_request(&mut self, frame: &Frame) -> Vec<Frame> {
        let Ok(request) = Request::from_frame(frame) else {
            return Vec::new();
        };
        if request.requested_pgn != Sig::Value(f64::from(PGN_ADDRESS_CLAIMED)) {
            return Vec::new();
        }
        let destination = J1939Id::from_raw(frame.id()).destination.unwrap_or(GLOBAL);
        match (self.state, self.address()) {
            (_, Some(ours)) if destination == GLOBAL || destination == ours => {
                self.claim_frame(ours)
            }
            (ClaimState::CannotClaim, _) if destination == GLOBAL => self.claim_frame(NULL_ADDRESS),
            _ => Vec::new(),
        }
    }

    /// Advance time: a claim with no winning contender for 250 ms stands. Returns frames to
    /// send (none in this implementation; kept for delayed answers).
    pub fn poll(&mut self, t: f64) -> Vec<Frame> {
        let now = self.clock(t);
        if let ClaimState::Claiming { address, since } = self.state
            && now >= since + CONTENTION_WINDOW_S
        {
            self.state = ClaimState::Claimed {
                address,
                since: since + CONTENTION_WINDOW_S,
            };
        }
        Vec::new()
    }
}

/// Append a frame we built ourselves; the generated codec cannot fail for in-range NAMEs and
/// addresses, so an error here is a bug, logged rather than sent.
fn push(out: &mut Vec<Frame>, frame: Result<Frame, DbcError>) {
    match frame {
        Ok(f) => out.push(f),
        Err(e) => tracing::error!("address claim: cannot build frame: {e}"),
    }
}

#[cfg(test)]
#[allow(clippy::panic)] // tests fail by panicking
mod tests {
    use super::*;

    fn name(f: NameFields) -> Name {
        match Name::from_fields(&f) {
            Ok(n) => n,
            Err(e) => panic!("{e}"),
        }
    }

    /// An agricultural ECU NAME whose identity number sets its priority.
    fn ag_name(identity_number: u32, arbitrary: bool) -> Name {
        name(NameFields {
            identity_number,
            manufacturer_code: 0x2AB,
            function: 130,
            vehicle_system: 1,
            industry_group: 2,
            arbitrary_address_capable: arbitrary,
            ..NameFields::default()
        })
    }

    fn claimer(n: Name, preferred: u8) -> AddressClaimer {
        match AddressClaimer::new(n, preferred) {
            Ok(c) => c,
            Err(e) => panic!("{e}"),
        }
    }

    fn claim_from(n: Name, source: u8) -> Frame {
        match n.to_message().to_frame(source, GLOBAL) {
            Ok(f) => f,
            Err(e) => panic!("{e}"),
        }
    }

    fn request_to(destination: u8, source: u8, pgn: u32) -> Frame {
        let r = Request {
            requested_pgn: Sig::Value(f64::from(pgn)),
        };
        match r.to_frame(source, destination) {
            Ok(f) => f,
            Err(e) => panic!("{e}"),
        }
    }

    fn decoded(f: &Frame) -> (Name, u8) {
        match Name::from_claim_frame(f) {
            Ok(x) => x,
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn name_golden_bytes() {
        // identity 0x1ABCDE, manufacturer 0x2AB, ECU instance 3, function instance 5,
        // function 130, vehicle system 1, vehicle system instance 4, industry group 2
        // (agriculture), arbitrary address capable. By hand: bits 0-31 = 0x1ABCDE |
        // 0x2AB << 21 = 0x557ABCDE; byte 5 = 3 | 5 << 3 = 0x2B; byte 6 = 130 = 0x82;
        // byte 7 = 1 << 1 = 0x02; byte 8 = 4 | 2 << 4 | 1 << 7 = 0xA4.
        let n = name(NameFields {
            identity_number: 0x1ABCDE,
            manufacturer_code: 0x2AB,
            ecu_instance: 3,
            function_instance: 5,
            function: 130,
            vehicle_system: 1,
            vehicle_system_instance: 4,
            industry_group: 2,
            arbitrary_address_capable: true,
        });
        let golden = [0xDE, 0xBC, 0x7A, 0x55, 0x2B, 0x82, 0x02, 0xA4];
        assert_eq!(n.to_le_bytes(), golden);
        assert_eq!(n.to_u64(), 0xA402_822B_557A_BCDE);
        // The generated DBC codec is an independent encoder of the same layout.
        assert_eq!(
            n.to_message().encode().map(|b| b.to_vec()),
            Ok(golden.to_vec())
        );
        let f = claim_from(n, 0x80);
        assert_eq!(f.id(), 0x18EE_FF80);
        assert_eq!(decoded(&f), (n, 0x80));
        assert_eq!(
            AddressClaimed::from_frame(&f)
                .ok()
                .and_then(|m| Name::from_message(&m)),
            Some(n)
        );
        assert_eq!(Name::from_fields(&n), Ok(n));
        assert_eq!(Name::from_u64(n.to_u64()), n);
    }

    #[test]
    fn name_fields_are_width_checked_and_ordered() {
        let too_wide = NameFields {
            identity_number: 1 << 21,
            ..NameFields::default()
        };
        assert_eq!(
            Name::from_fields(&too_wide),
            Err(DbcError::BadJ1939Field {
                field: "identity_number",
                value: 1 << 21
            })
        );
        // to_u64 masks a field to its width; the reserved bit is dropped.
        let wide = Name {
            identity_number: u32::MAX,
            ..Name::default()
        };
        assert_eq!(wide.to_u64(), 0x1F_FFFF);
        assert_eq!(Name::from_u64(1 << 48).to_u64(), 0);
        let low = ag_name(1, true);
        let high = ag_name(2, true);
        assert!(low.wins_against(&high) && !high.wins_against(&low));
        assert!(low < high);
        // Not arbitrary-address capable sets bit 63 to 0: a higher priority NAME.
        assert!(ag_name(9, false).wins_against(&ag_name(1, true)));
    }

    #[test]
    fn uncontested_claim_stands_after_250_ms() {
        let me = ag_name(100, true);
        let mut c = claimer(me, 0x80);
        assert_eq!(c.state(), ClaimState::Idle);
        let out = c.start(10.0);
        assert_eq!(out.len(), 2);
        assert_eq!(out[0].id(), 0x18EA_FFFE);
        assert_eq!(out[0].data(), &[0x00, 0xEE, 0x00]);
        assert_eq!(out[1].id(), 0x18EE_FF80);
        assert_eq!(out[1].data(), &me.to_le_bytes());
        assert_eq!(
            c.state(),
            ClaimState::Claiming {
                address: 0x80,
                since: 10.0
            }
        );
        assert_eq!(c.address(), Some(0x80));
        assert!(c.poll(10.2).is_empty());
        assert!(matches!(c.state(), ClaimState::Claiming { .. }));
        assert!(!c.may_transmit(10.2));
        c.poll(10.3);
        assert_eq!(
            c.state(),
            ClaimState::Claimed {
                address: 0x80,
                since: 10.25
            }
        );
        assert!(!c.may_transmit(10.45));
        assert!(c.may_transmit(10.5));
    }

    #[test]
    fn lost_to_lower_name_moves_to_free_dynamic_address() {
        let me = ag_name(100, true);
        let mut c = claimer(me, 0x80);
        // Others already hold 129 and 130 (128 = 0x80 is the one we contend for).
        assert!(
            c.on_frame(&claim_from(ag_name(300, true), 129), 0.0)
                .is_empty()
        );
        assert!(
            c.on_frame(&claim_from(ag_name(301, true), 130), 0.0)
                .is_empty()
        );
        c.start(1.0);
        let winner = ag_name(5, true);
        let out = c.on_frame(&claim_from(winner, 0x80), 1.1);
        assert_eq!(out.len(), 1);
        assert_eq!(decoded(&out[0]), (me, 131));
        assert_eq!(
            c.state(),
            ClaimState::Claiming {
                address: 131,
                since: 1.1
            }
        );
        assert_eq!(c.claimed_by(0x80), Some(winner));
        c.poll(1.35);
        assert_eq!(c.address(), Some(131));
        assert!(c.may_transmit(1.6));
    }

    #[test]
    fn lost_without_arbitrary_capability_cannot_claim_and_goes_silent() {
        let me = ag_name(100, false);
        let mut c = claimer(me, 0x80);
        c.start(0.0);
        c.poll(0.3);
        // A NAME that is lower still (not arbitrary capable, lower identity).
        let winner = ag_name(1, false);
        let out = c.on_frame(&claim_from(winner, 0x80), 0.4);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].id(), 0x18EE_FFFE);
        assert_eq!(decoded(&out[0]), (me, NULL_ADDRESS));
        assert_eq!(c.state(), ClaimState::CannotClaim);
        assert_eq!(c.address(), None);
        assert!(!c.may_transmit(10.0));
        assert!(c.poll(10.0).is_empty());
        // Silent towards other traffic and addressed requests; answers a global request with
        // cannot-claim.
        assert!(
            c.on_frame(&claim_from(ag_name(7, false), 0x90), 11.0)
                .is_empty()
        );
        assert!(
            c.on_frame(&request_to(0x80, 0x10, PGN_ADDRESS_CLAIMED), 11.0)
                .is_empty()
        );
        let out = c.on_frame(&request_to(GLOBAL, 0x10, PGN_ADDRESS_CLAIMED), 11.0);
        assert_eq!(
            out.iter().map(decoded).collect::<Vec<_>>(),
            vec![(me, NULL_ADDRESS)]
        );
    }

    #[test]
    fn no_free_dynamic_address_means_cannot_claim() {
        let me = ag_name(1000, true);
        let mut c = claimer(me, 0x80);
        for a in DYNAMIC_FIRST..=DYNAMIC_LAST {
            c.on_frame(&claim_from(ag_name(2000 + u32::from(a), true), a), 0.0);
        }
        c.start(0.0);
        let out = c.on_frame(&claim_from(ag_name(1, true), 0x80), 0.1);
        assert_eq!(
            out.iter().map(decoded).collect::<Vec<_>>(),
            vec![(me, NULL_ADDRESS)]
        );
        assert_eq!(c.state(), ClaimState::CannotClaim);
    }

    #[test]
    fn contested_claim_we_win_is_defended() {
        let me = ag_name(5, true);
        let mut c = claimer(me, 0x80);
        c.start(0.0);
        let loser = ag_name(500, true);
        let out = c.on_frame(&claim_from(loser, 0x80), 0.1);
        assert_eq!(
            out.iter().map(decoded).collect::<Vec<_>>(),
            vec![(me, 0x80)]
        );
        assert_eq!(c.claimed_by(0x80), None);
        c.poll(0.25);
        assert_eq!(
            c.state(),
            ClaimState::Claimed {
                address: 0x80,
                since: 0.25
            }
        );
        // Also after the claim stands.
        let out = c.on_frame(&claim_from(loser, 0x80), 5.0);
        assert_eq!(
            out.iter().map(decoded).collect::<Vec<_>>(),
            vec![(me, 0x80)]
        );
        assert_eq!(c.address(), Some(0x80));
        // Our own claim looped back is ignored.
        assert!(c.on_frame(&claim_from(me, 0x80), 5.1).is_empty());
    }

    #[test]
    fn answers_requests_for_address_claimed() {
        let me = ag_name(5, true);
        let mut c = claimer(me, 0x80);
        assert!(
            c.on_frame(&request_to(GLOBAL, 0xFE, PGN_ADDRESS_CLAIMED), 0.0)
                .is_empty()
        );
        c.start(0.0);
        c.poll(1.0);
        for destination in [GLOBAL, 0x80] {
            let out = c.on_frame(&request_to(destination, 0xFE, PGN_ADDRESS_CLAIMED), 2.0);
            assert_eq!(
                out.iter().map(decoded).collect::<Vec<_>>(),
                vec![(me, 0x80)]
            );
        }
        // Addressed to someone else, or for another PGN: no answer.
        assert!(
            c.on_frame(&request_to(0x81, 0xFE, PGN_ADDRESS_CLAIMED), 2.0)
                .is_empty()
        );
        assert!(
            c.on_frame(&request_to(GLOBAL, 0xFE, 0xFEE5), 2.0)
                .is_empty()
        );
        // A malformed request (wrong length) is ignored.
        let short = Frame::extended(0x18EA_FFFE, &[0x00, 0xEE]);
        assert!(short.is_ok_and(|f| c.on_frame(&f, 2.0).is_empty()));
    }

    #[test]
    fn ecu_table_identifies_senders() {
        let mut c = claimer(ag_name(5, true), 0x80);
        c.start(0.0);
        let engine = ag_name(40, false);
        let steering = ag_name(41, false);
        c.on_frame(&claim_from(engine, 0x00), 0.1);
        c.on_frame(&claim_from(steering, 0x13), 0.1);
        assert_eq!(c.claimed_by(0x00), Some(engine));
        assert_eq!(c.address_of(steering), Some(0x13));
        assert_eq!(c.claimed_by(0x14), None);
        assert_eq!(c.claimed_by(GLOBAL), None);
        let eec1 = Frame::extended(0x0CF0_0400, &[0; 8]);
        assert!(eec1.is_ok_and(|f| c.is_from(&f, engine) && !c.is_from(&f, steering)));
        // The steering ECU moves to 0x14: its old entry goes.
        c.on_frame(&claim_from(steering, 0x14), 0.2);
        assert_eq!(c.claimed_by(0x13), None);
        assert_eq!(c.address_of(steering), Some(0x14));
        // Another NAME takes 0x00 from the engine.
        let usurper = ag_name(1, false);
        c.on_frame(&claim_from(usurper, 0x00), 0.3);
        assert_eq!(c.claimed_by(0x00), Some(usurper));
        assert_eq!(c.address_of(engine), None);
        // Cannot-claim removes the ECU from the table.
        c.on_frame(&claim_from(steering, NULL_ADDRESS), 0.4);
        assert_eq!(c.address_of(steering), None);
        // Wrong-length claims and standard frames are ignored.
        let bad = Frame::extended(0x18EE_FF22, &[1, 2, 3]);
        assert!(bad.is_ok_and(|f| c.on_frame(&f, 0.5).is_empty()));
        assert_eq!(c.claimed_by(0x22), None);
        let std = Frame::standard(0x123, &[0; 8]);
        assert!(std.is_ok_and(|f| c.on_frame(&f, 0.5).is_empty()));
    }

    #[test]
    fn a_name_hashes_as_its_64_bit_value_and_never_beats_itself() {
        use std::hash::BuildHasher;
        let state = std::collections::hash_map::RandomState::new();
        let n = ag_name(0x1ABCDE, true);
        // Hash agrees with Eq (by `to_u64`): the same as hashing the 64-bit NAME.
        assert_eq!(state.hash_one(n), state.hash_one(n.to_u64()));
        assert_ne!(state.hash_one(n), state.hash_one(ag_name(7, true)));
        // Lower value wins (J1939-81 4.4.3): strictly, so an equal NAME does not win.
        assert!(!n.wins_against(&n));
        assert!(!n.wins_against(&Name::from_u64(n.to_u64())));
    }

    #[test]
    fn a_decoded_claim_with_a_field_outside_its_width_or_not_whole_is_no_name() {
        let n = ag_name(0x1ABCDE, true);
        let good = n.to_message();
        assert_eq!(Name::from_message(&good), Some(n));
        // Identity number is 21 bits: 2^21 - 1 fits, 2^21 (and 2^21 + 1) do not.
        for (raw, ok) in [
            ((1u64 << 21) - 1, true),
            (1 << 21, false),
            ((1 << 21) + 1, false),
        ] {
            let m = AddressClaimed {
                identity_number: Sig::Value(raw as f64),
                ..good
            };
            assert_eq!(Name::from_message(&m).is_some(), ok, "identity {raw}");
        }
        // The reserved bit 48 is one bit wide: 1 fits, 2 does not.
        let m = |v: f64| AddressClaimed {
            name_reserved: Sig::Value(v),
            ..good
        };
        assert!(Name::from_message(&m(1.0)).is_some());
        assert_eq!(Name::from_message(&m(2.0)), None);
        // A fraction inside the range is not a NAME field either.
        let m = AddressClaimed {
            function: Sig::Value(130.5),
            ..good
        };
        assert_eq!(Name::from_message(&m), None);
        let m = AddressClaimed {
            function: Sig::Value(-1.0),
            ..good
        };
        assert_eq!(Name::from_message(&m), None);
    }

    #[test]
    fn a_claim_for_another_address_is_recorded_never_answered() {
        let me = ag_name(100, true);
        let mut c = claimer(me, 0x80);
        assert_eq!(c.name(), me);
        c.start(0.0);
        // A lower NAME (it would win) and a higher one (it would lose) claiming addresses
        // other than ours: no defence, no move, both recorded.
        for (other, address) in [(ag_name(1, false), 0x81), (ag_name(900, true), 0x82)] {
            assert!(c.on_frame(&claim_from(other, address), 0.1).is_empty());
            assert_eq!(c.claimed_by(address), Some(other));
        }
        assert_eq!(
            c.state(),
            ClaimState::Claiming {
                address: 0x80,
                since: 0.0
            }
        );
        // 253 is the highest claimable address (254 null, 255 global): a claim there holds it.
        let top = ag_name(901, true);
        assert!(c.on_frame(&claim_from(top, MAX_CLAIMABLE), 0.2).is_empty());
        assert_eq!(c.claimed_by(MAX_CLAIMABLE), Some(top));
        assert_eq!(c.address_of(top), Some(253));
    }

    #[test]
    fn time_never_runs_backwards_inside_the_claimer() {
        let me = ag_name(100, true);
        // Losing 128 moves to 129, the first free dynamic address. A lost claim at an
        // earlier or a non-finite time restarts the contention window at
        // the latest time seen (1.0 s), not at the earlier stamp or at 0.
        for t in [0.5, f64::NAN, f64::NEG_INFINITY] {
            let mut c = claimer(me, 0x80);
            c.start(1.0);
            let out = c.on_frame(&claim_from(ag_name(5, true), 0x80), t);
            assert_eq!(out.iter().map(decoded).collect::<Vec<_>>(), vec![(me, 129)]);
            assert_eq!(
                c.state(),
                ClaimState::Claiming {
                    address: 129,
                    since: 1.0
                },
                "lost at t = {t}"
            );
            // The window still runs from 1.0 s: 250 ms later the claim stands.
            c.poll(1.2);
            assert!(matches!(c.state(), ClaimState::Claiming { .. }));
            c.poll(1.25);
            assert_eq!(
                c.state(),
                ClaimState::Claimed {
                    address: 129,
                    since: 1.25
                }
            );
        }
    }

    #[test]
    fn preferred_address_is_checked_and_time_is_sanitised() {
        assert!(AddressClaimer::new(ag_name(1, true), NULL_ADDRESS).is_err());
        assert!(AddressClaimer::new(ag_name(1, true), GLOBAL).is_err());
        let mut c = claimer(ag_name(1, true), 0x80);
        c.start(f64::NAN);
        assert_eq!(
            c.state(),
            ClaimState::Claiming {
                address: 0x80,
                since: 0.0
            }
        );
        c.poll(1.0);
        c.poll(f64::INFINITY);
        c.poll(0.1); // backwards: stays at 1.0
        assert_eq!(
            c.state(),
            ClaimState::Claimed {
                address: 0x80,
                since: 0.25
            }
        );
        assert!(c.may_transmit(0.5));
    }
}
