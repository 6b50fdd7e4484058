//! The authenticated envelope around every master-link datagram, the link key and its file.
//!
//! # Envelope
//!
//! ```text
//! (* Printable ASCII, fields separated by single spaces, no terminator, <= 256 bytes. *)
//! envelope = "AUTH1" , " " , sender , " " , seq , " " , message , " " , tag ;
//! sender   = id-char , { id-char } ;            (* 1 to 16 characters *)
//! id-char  = "A".."Z" | "a".."z" | "0".."9" | "_" | "-" ;
//! seq      = "0" | nonzero , { digit } ;        (* canonical decimal u64, no leading zeros *)
//! message  = (* see crate::link::message: `addressed`, a message with an optional recipient *) ;
//! tag      = 64 * hex-lower ;                   (* HMAC-SHA256, lowercase hex *)
//! hex-lower = digit | "a".."f" ;
//! ```
//!
//! The tag is HMAC-SHA256 under the link key over every byte before the last space, that is
//! over `AUTH1 <sender> <seq> <message>`. It is compared in constant time. The sequence number
//! must strictly increase per sender; a verifier remembers the last one it accepted from each
//! of at most [`MAX_SENDERS`] senders. A sender should start its sequence above anything it has
//! used before (the binaries start from the wall clock in microseconds), because a restarted
//! verifier accepts any first sequence number from a sender (the gateway also rejects master
//! stamps older than `link.max_stamp_age_s`, so a previous run's datagrams do not pass).
//!
//! Example: `AUTH1 master 17 CS,12.000 3f9c...` (64 hex digits).
//!
//! # Key file
//!
//! ```text
//! key-file = "tractor-link-key-v1" , " " , 64 * hex-digit , [ "\n" | "\r\n" ] ;
//! ```
//!
//! One line: the header, one space, the 32-byte key as 64 hex digits (the `keygen` tool writes
//! lowercase from /dev/urandom), an optional final newline (LF, or CR LF as a Windows editor
//! saves it) and nothing else. A short or long key, non-hex digits, a wrong header, extra
//! lines, any other carriage return and an all-zero key are rejected. The path must name a
//! regular file of at most 1 MiB ([`dbc::side_file`]: a directory or `/dev/null` is "not a
//! regular file", checked first). A file that group or others may read or write is refused
//! (it must be mode 0600 or stricter) unless the caller allows it explicitly
//! (`--allow-insecure-key-permissions`, tests only).
//! There is no default key: a gateway without a key file runs only with `--insecure`.

use std::fmt;

use hmac::{Hmac, KeyInit, Mac};
use sha2::Sha256;

use crate::link::message::{Addressed, check_chars, datagram_text};
use crate::link::node_id::NodeId;
use std::fmt::Write as _;

use crate::link::{Datagram, LinkError, LinkMessage};

/// First token of the envelope, naming its version.
pub const ENVELOPE_VERSION: &str = "AUTH1";
/// First token of a key file.
pub const KEY_FILE_HEADER: &str = "tractor-link-key-v1";
/// Key length in bytes.
pub const KEY_LEN: usize = 32;
/// Most senders a verifier tracks.
pub const MAX_SENDERS: usize = 16;
/// Most other slaves of a fleet a verifier accepts state broadcasts from.
pub const MAX_FLEET_PEERS: usize = 63;
/// Most supervisor ids a verifier takes.
pub const MAX_SUPERVISORS: usize = 8;
/// Longest sender id.
pub const MAX_SENDER_LEN: usize = 16;
/// The sender reported for datagrams accepted by an insecure verifier.
pub const INSECURE_SENDER: &str = "insecure";
/// HMAC-SHA256 tag, bytes (64 hex digits on the wire).
const TAG_LEN: usize = 32;

type HmacSha256 = Hmac<Sha256>;

/// The 32-byte link key shared by master and slave. Its `Debug` output never shows the bytes.
#[derive(Clone, PartialEq, Eq)]
pub struct Key([u8; KEY_LEN]);

impl fmt::Debug for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Key(<redacted>)")
    }
}

impl Key {
    /// A key from raw bytes; an all-zero key is rejected as a placeholder.
    pub fn from_bytes(bytes: [u8; KEY_LEN]) -> Result<Self, LinkError> {
        if bytes.iter().all(|&b| b == 0) {
            return Err(LinkError::KeyFormat("all-zero key"));
        }
        Ok(Self(bytes))
    }

    /// Parse the contents of a key file (format in the module documentation).
    pub fn from_file_contents(text: &str) -> Result<Self, LinkError> {
        // One final LF or CR LF (a Windows editor's) ends the line.
        let line = text
            .strip_suffix("\r\n")
            .or_else(|| text.strip_suffix('\n'))
            .unwrap_or(text);
        if line.contains('\n') {
            return Err(LinkError::KeyFormat("a key file holds exactly one line"));
        }
        if line.contains('\r') {
            return Err(LinkError::KeyFormat(
                "a carriage return (CR) that does not end the line; the line ends in LF or CR LF",
            ));
        }
        let Some((header, hex_key)) = line.split_once(' ') else {
            return Err(LinkError::KeyFormat(
                "expected `tractor-link-key-v1 <64 hex digits>`",
            ));
        };
        if header != KEY_FILE_HEADER {
            return Err(LinkError::KeyHeader(header.chars().take(32).collect()));
        }
        if hex_key.len() != 2 * KEY_LEN {
            return Err(LinkError::KeyLength {
                got: hex_key.len(),
                expected: 2 * KEY_LEN,
            });
        }
        let mut bytes = [0u8; KEY_LEN];
        hex::decode_to_slice(hex_key, &mut bytes).map_err(|_| LinkError::KeyHex)?;
        Self::from_bytes(bytes)
    }

    /// A fresh HMAC-SHA256 instance under this key (HMAC accepts any key length, so the
    /// error is unreachable in practice).
    fn mac(&self) -> Result<HmacSha256, LinkError> {
        <HmacSha256 as KeyInit>::new_from_slice(&self.0)
            .map_err(|_| LinkError::KeyFormat("key rejected by HMAC-SHA256"))
    }
}

/// The warning for a key file's Unix mode, if group or others have any access to it.
pub fn key_file_mode_warning(mode: u32) -> Option<String> {
    if mode & 0o077 == 0 {
        return None;
    }
    Some(format!(
        "key file mode {:04o} gives group/others access; use chmod 600",
        mode & 0o7777
    ))
}

/// The text of a key file for 32 random bytes (read them from /dev/urandom). Fails only for
/// an all-zero input, which a working random source does not produce.
pub fn generate_key_file_contents(random: &[u8; KEY_LEN]) -> Result<String, LinkError> {
    let key = Key::from_bytes(*random)?;
    Ok(format!("{KEY_FILE_HEADER} {}\n", hex::encode(key.0)))
}

/// A sender id as the link grammar allows it: 1 to `MAX_SENDER_LEN` of `[A-Za-z0-9_-]`.
pub fn check_sender(sender: &str) -> Result<(), LinkError> {
    let ok = !sender.is_empty()
        && sender.len() <= MAX_SENDER_LEN
        && sender
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
    if ok {
        Ok(())
    } else {
        Err(LinkError::BadSender(sender.chars().take(32).collect()))
    }
}

fn parse_seq(text: &str) -> Result<u64, LinkError> {
    let canonical = !text.is_empty()
        && text.bytes().all(|b| b.is_ascii_digit())
        && (text == "0" || !text.starts_with('0'));
    if !canonical {
        return Err(LinkError::BadSeq(text.chars().take(32).collect()));
    }
    text.parse::<u64>()
        .map_err(|_| LinkError::BadSeq(text.chars().take(32).collect()))
}

/// The first sequence number of a sender started at `unix_s` (the wall clock in µs), so a
/// restarted sender's numbers lie above everything its previous run used (at fewer than a
/// million datagrams per second).
pub fn first_seq_at(unix_s: f64) -> u64 {
    if unix_s.is_finite() && unix_s > 0.0 {
        // Saturates at u64::MAX for absurd clocks (an `as` cast of a finite f64 cannot panic).
        (unix_s * 1e6) as u64
    } else {
        1
    }
}

/// Signs outgoing messages as one sender, with strictly increasing sequence numbers.
#[derive(Debug, Clone)]
pub struct Signer {
    sender: String,
    key: Key,
    next_seq: Option<u64>,
}

impl Signer {
    /// A signer for `sender` (`[A-Za-z0-9_-]{1,16}`) whose first datagram carries `first_seq`.
    pub fn new(sender: &str, key: Key, first_seq: u64) -> Result<Self, LinkError> {
        check_sender(sender)?;
        Ok(Self {
            sender: sender.to_owned(),
            key,
            next_seq: Some(first_seq),
        })
    }

    /// The sender id.
    pub fn sender(&self) -> &str {
        &self.sender
    }

    /// The sequence number the next datagram will carry (`None` once exhausted).
    pub fn next_seq(&self) -> Option<u64> {
        self.next_seq
    }

    /// The authenticated datagram for `message`; uses up one sequence number.
    pub fn sign(&mut self, message: &LinkMessage) -> Result<Datagram, LinkError> {
        self.sign_addressed(&Addressed::plain(*message))
    }

    /// The authenticated datagram for a command to one slave of a fleet (`to`), or for a
    /// message to all (`None`); uses up one sequence number.
    pub fn sign_to(
        &mut self,
        to: Option<NodeId>,
        message: &LinkMessage,
    ) -> Result<Datagram, LinkError> {
        self.sign_addressed(&Addressed {
            to,
            message: *message,
        })
    }

    /// `AUTH1 <sender> <seq> <payload> <tag>`, built on the stack (no allocation).
    fn sign_addressed(&mut self, addressed: &Addressed) -> Result<Datagram, LinkError> {
        let seq = self.next_seq.ok_or(LinkError::SeqExhausted)?;
        let payload = addressed.format()?;
        let mut datagram = Datagram::new();
        let _ = write!(
            datagram,
            "{ENVELOPE_VERSION} {} {seq} {}",
            self.sender,
            payload.as_str()
        );
        let mut mac = self.key.mac()?;
        mac.update(datagram.as_bytes());
        let mut tag = [0u8; 2 * TAG_LEN];
        hex::encode_to_slice(mac.finalize().into_bytes(), &mut tag)
            .map_err(|_| LinkError::BadTag)?;
        datagram.push_str(" ");
        datagram.push_str(std::str::from_utf8(&tag).map_err(|_| LinkError::BadTag)?);
        let datagram = datagram.checked()?;
        self.next_seq = seq.checked_add(1);
        Ok(datagram)
    }
}

/// An accepted datagram.
#[derive(Debug, Clone, PartialEq)]
pub struct Verified {
    /// Sender id ([`INSECURE_SENDER`] in insecure mode).
    pub sender: NodeId,
    /// Sequence number (in insecure mode: the count of datagrams accepted before this one).
    pub seq: u64,
    /// The message.
    pub message: LinkMessage,
    /// The recipient in front of a command (`None`: the pair's unaddressed datagram).
    pub to: Option<NodeId>,
}

/// Datagrams accepted and rejected, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RejectCounts {
    /// Datagrams accepted.
    pub accepted: u64,
    /// Longer than [`MAX_DATAGRAM_LEN`](crate::link::MAX_DATAGRAM_LEN).
    pub too_long: u64,
    /// Not UTF-8.
    pub not_utf8: u64,
    /// Empty, bad characters, not `AUTH1 sender seq message tag`, bad sender id or seq syntax.
    pub bad_envelope: u64,
    /// Tag malformed or not matching.
    pub bad_tag: u64,
    /// Sender not allowed, or new sender with the table full.
    pub unknown_sender: u64,
    /// Sequence number not above the sender's last accepted one.
    pub replayed: u64,
    /// Signed by a slave id (our own replies sent back to us).
    pub reflected: u64,
    /// Signed by a supervisor id around a message other than a stop command (CS).
    pub wrong_role: u64,
    /// Authentic envelope around a message that does not parse (or, insecure, a bad message).
    pub malformed: u64,
}

impl RejectCounts {
    /// All rejections.
    pub fn rejected(&self) -> u64 {
        self.too_long
            + self.not_utf8
            + self.bad_envelope
            + self.bad_tag
            + self.unknown_sender
            + self.replayed
            + self.reflected
            + self.wrong_role
            + self.malformed
    }
}

#[derive(Debug, Clone)]
enum Mode {
    Authenticated {
        key: Key,
        allowed: Option<Vec<String>>,
        slaves: Vec<String>,
        supervisors: Vec<String>,
    },
    Insecure,
}

/// Checks incoming datagrams: envelope, tag, sender, sequence, message.
///
/// A rejected datagram never changes the verifier's sequence state; a sender's sequence
/// number is recorded only after its tag and its message have both been accepted.
#[derive(Debug, Clone)]
pub struct Verifier {
    mode: Mode,
    last_seq: Vec<(String, u64)>,
    accepted_by: Vec<(String, u64)>,
    counts: RejectCounts,
}

impl Verifier {
    /// Accept authenticated datagrams from any sender, tracking the first [`MAX_SENDERS`]
    /// that send an accepted datagram; further senders are rejected as unknown.
    pub fn new(key: Key) -> Self {
        Self {
            mode: Mode::Authenticated {
                key,
                allowed: None,
                slaves: Vec::new(),
                supervisors: Vec::new(),
            },
            last_seq: Vec::new(),
            accepted_by: Vec::new(),
            counts: RejectCounts::default(),
        }
    }

    /// Accept authenticated datagrams only from the listed senders (at most [`MAX_SENDERS`]).
    pub fn with_allowed_senders(key: Key, senders: &[&str]) -> Result<Self, LinkError> {
        let mut allowed = Vec::new();
        for s in senders {
            check_sender(s)?;
            if allowed.len() == MAX_SENDERS {
                return Err(LinkError::UnknownSender((*s).to_owned()));
            }
            allowed.push((*s).to_owned());
        }
        Ok(Self {
            mode: Mode::Authenticated {
                key,
                allowed: Some(allowed),
                slaves: Vec::new(),
                supervisors: Vec::new(),
            },
            last_seq: Vec::new(),
            accepted_by: Vec::new(),
            counts: RejectCounts::default(),
        })
    }

    /// Accept plain, unauthenticated messages (the bare grammar of `crate::link::message`).
    ///
    /// Only for the gateway's `--insecure` flag on a closed test bench: anyone who can send a
    /// datagram can then command the tractor.
    pub fn insecure() -> Self {
        Self {
            mode: Mode::Insecure,
            last_seq: Vec::new(),
            accepted_by: Vec::new(),
            counts: RejectCounts::default(),
        }
    }

    /// Bind senders to roles: accept only `masters` (1..=[`MAX_SENDERS`] ids); a datagram
    /// signed as one of `slaves` (our own id: a reflected reply) is rejected as
    /// [`LinkError::Reflected`]. No-op for an insecure verifier (it has no senders).
    pub fn bind_roles(&mut self, masters: &[String], slaves: &[String]) -> Result<(), LinkError> {
        for s in masters.iter().chain(slaves) {
            check_sender(s)?;
        }
        if masters.is_empty() || masters.len() > MAX_SENDERS {
            return Err(LinkError::BadSender(format!(
                "{} master ids",
                masters.len()
            )));
        }
        if let Some(m) = masters.iter().find(|m| slaves.contains(m)) {
            return Err(LinkError::Reflected(m.clone()));
        }
        if let Mode::Authenticated {
            allowed,
            slaves: own,
            ..
        } = &mut self.mode
        {
            *allowed = Some(masters.to_vec());
            *own = slaves.to_vec();
        }
        Ok(())
    }

    /// Also accept datagrams from the fleet's other slaves (their `V` state broadcasts), at
    /// most [`MAX_FLEET_PEERS`] ids; call after [`Verifier::bind_roles`]. An id that is one of
    /// ours is rejected as [`LinkError::Reflected`], one that is also a master as
    /// [`LinkError::RoleConflict`]. What a peer may say is the slave's to decide (it takes
    /// only `V` from a slave). No-op for an insecure verifier.
    pub fn bind_fleet(&mut self, peers: &[String]) -> Result<(), LinkError> {
        for p in peers {
            check_sender(p)?;
        }
        if peers.len() > MAX_FLEET_PEERS {
            return Err(LinkError::BadSender(format!(
                "{} fleet slave ids",
                peers.len()
            )));
        }
        if let Mode::Authenticated {
            allowed,
            slaves: own,
            ..
        } = &mut self.mode
        {
            let list = allowed.get_or_insert_with(Vec::new);
            for p in peers {
                if own.contains(p) {
                    return Err(LinkError::Reflected(p.clone()));
                }
                if list.contains(p) {
                    return Err(LinkError::RoleConflict(p.clone()));
                }
            }
            list.extend(peers.iter().cloned());
        }
        Ok(())
    }

    /// The supervisor role: envelopes signed by one of `ids` (0..=8, none of them a master or
    /// slave id bound by [`Verifier::bind_roles`]) are accepted for a stop command (CS) only;
    /// any other message from them is rejected as [`LinkError::WrongRole`] and counted.
    /// No-op for an insecure verifier.
    pub fn allow_supervisors(&mut self, ids: &[String]) -> Result<(), LinkError> {
        for s in ids {
            check_sender(s)?;
        }
        if ids.len() > MAX_SUPERVISORS {
            return Err(LinkError::BadSender(format!(
                "{} supervisor ids",
                ids.len()
            )));
        }
        if let Mode::Authenticated {
            allowed,
            slaves,
            supervisors,
            ..
        } = &mut self.mode
        {
            if let Some(id) = ids
                .iter()
                .find(|id| slaves.contains(id) || allowed.as_ref().is_some_and(|a| a.contains(id)))
            {
                return Err(LinkError::BadSender(format!(
                    "{id:?} cannot be a supervisor and a master or slave"
                )));
            }
            *supervisors = ids.to_vec();
        }
        Ok(())
    }

    /// Whether `sender` is one of the supervisor ids.
    pub fn is_supervisor(&self, sender: &str) -> bool {
        matches!(&self.mode, Mode::Authenticated { supervisors, .. } if supervisors.iter().any(|s| s == sender))
    }

    /// Datagrams accepted per sender id, in order of first acceptance.
    pub fn accepted_by_sender(&self) -> &[(String, u64)] {
        &self.accepted_by
    }

    /// True for a verifier made by [`Verifier::insecure`].
    pub fn is_insecure(&self) -> bool {
        matches!(self.mode, Mode::Insecure)
    }

    /// Counters of accepted and rejected datagrams.
    pub fn counts(&self) -> RejectCounts {
        self.counts
    }

    /// The last sequence number accepted from `sender`.
    pub fn last_seq(&self, sender: &str) -> Option<u64> {
        self.last_seq
            .iter()
            .find(|(s, _)| s == sender)
            .map(|&(_, seq)| seq)
    }

    /// Check one datagram; on success the sender's sequence number is recorded.
    pub fn verify(&mut self, datagram: &[u8]) -> Result<Verified, LinkError> {
        let result = match &self.mode {
            Mode::Insecure => Addressed::parse(datagram).and_then(|a| {
                Ok(Verified {
                    sender: NodeId::new(INSECURE_SENDER)?,
                    seq: self.counts.accepted,
                    message: a.message,
                    to: a.to,
                })
            }),
            Mode::Authenticated {
                key,
                allowed,
                slaves,
                supervisors,
            } => check_authenticated(
                key,
                allowed.as_deref(),
                slaves,
                supervisors,
                &self.last_seq,
                datagram,
            ),
        };
        match result {
            Ok(v) => {
                self.counts.accepted += 1;
                if !self.is_insecure() {
                    match self
                        .last_seq
                        .iter_mut()
                        .find(|(s, _)| v.sender == *s.as_str())
                    {
                        Some(entry) => entry.1 = v.seq,
                        None => self.last_seq.push((v.sender.as_str().to_owned(), v.seq)),
                    }
                }
                let full = self.accepted_by.len() >= MAX_SENDERS;
                match self
                    .accepted_by
                    .iter_mut()
                    .find(|(s, _)| v.sender == *s.as_str())
                {
                    Some(entry) => entry.1 += 1,
                    None if !full => {
                        self.accepted_by.push((v.sender.as_str().to_owned(), 1));
                    }
                    None => {}
                }
                Ok(v)
            }
            Err(e) => {
                let insecure = self.is_insecure();
                let c = &mut self.counts;
                let counter = match e {
                    LinkError::TooLong(_) => &mut c.too_long,
                    LinkError::NotUtf8 { .. } => &mut c.not_utf8,
                    LinkError::BadTag => &mut c.bad_tag,
                    LinkError::UnknownSender(_) => &mut c.unknown_sender,
                    LinkError::Replayed { .. } => &mut c.replayed,
                    LinkError::Reflected(_) => &mut c.reflected,
                    LinkError::WrongRole { .. } => &mut c.wrong_role,
                    LinkError::Empty
                    | LinkError::BadChar { .. }
                    | LinkError::BadEnvelope { .. }
                    | LinkError::BadSender(_)
                    | LinkError::BadSeq(_)
                        if !insecure =>
                    {
                        &mut c.bad_envelope
                    }
                    _ => &mut c.malformed,
                };
                *counter += 1;
                Err(e)
            }
        }
    }
}

/// The pure part of [`Verifier::verify`] in authenticated mode: no state is touched.
fn check_authenticated(
    key: &Key,
    allowed: Option<&[String]>,
    slaves: &[String],
    supervisors: &[String],
    last_seq: &[(String, u64)],
    datagram: &[u8],
) -> Result<Verified, LinkError> {
    // Bounded work before any allocation: length (<= 256 bytes), UTF-8 and characters are
    // checked on the borrowed bytes, the fields split without a Vec, one HMAC at most.
    let text = datagram_text(datagram)?;
    check_chars(text, true)?;
    let mut it = text.split(' ');
    let (Some(version), Some(sender), Some(seq_text), Some(payload), Some(tag_text), None) = (
        it.next(),
        it.next(),
        it.next(),
        it.next(),
        it.next(),
        it.next(),
    ) else {
        return Err(LinkError::BadEnvelope {
            reason: "expected `AUTH1 <sender> <seq> <message> <tag>`",
        });
    };
    if version != ENVELOPE_VERSION {
        return Err(LinkError::BadEnvelope {
            reason: "does not start with AUTH1",
        });
    }
    check_sender(sender)?;
    let seq = parse_seq(seq_text)?;
    let tag_ok = tag_text.len() == 64
        && tag_text
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b));
    let mut tag = [0u8; 32];
    if !tag_ok || hex::decode_to_slice(tag_text, &mut tag).is_err() {
        return Err(LinkError::BadTag);
    }
    let last = last_seq
        .iter()
        .find(|(s, _)| s == sender)
        .map(|&(_, seq)| seq);
    if slaves.iter().any(|s| s == sender) {
        return Err(LinkError::Reflected(sender.to_owned()));
    }
    let supervisor = supervisors.iter().any(|s| s == sender);
    let known = supervisor
        || match allowed {
            Some(list) => list.iter().any(|s| s == sender),
            None => last.is_some() || last_seq.len() < MAX_SENDERS,
        };
    if !known {
        return Err(LinkError::UnknownSender(sender.to_owned()));
    }
    let signed_len = text.len() - tag_text.len() - 1;
    let mut mac = key.mac()?;
    mac.update(&datagram[..signed_len]);
    mac.verify_slice(&tag).map_err(|_| LinkError::BadTag)?;
    if let Some(last) = last
        && seq <= last
    {
        return Err(LinkError::Replayed {
            sender: sender.to_owned(),
            seq,
            last,
        });
    }
    let addressed = Addressed::parse_str(payload)?;
    if supervisor && !matches!(addressed.message, LinkMessage::StopCommand { .. }) {
        return Err(LinkError::WrongRole {
            sender: sender.to_owned(),
            header: addressed.message.header(),
        });
    }
    Ok(Verified {
        sender: NodeId::new(sender)?,
        seq,
        message: addressed.message,
        to: addressed.to,
    })
}

#[cfg(test)]
#[allow(clippy::panic, clippy::unwrap_used)] // tests fail by panicking
mod tests {
    use super::*;
    use crate::link::MAX_DATAGRAM_LEN;
    use proptest::prelude::*;

    /// Test-only keys derived from a seed; the code has no default key.
    fn test_key(seed: u8) -> Key {
        let mut b = [0u8; KEY_LEN];
        for (i, x) in b.iter_mut().enumerate() {
            *x = seed.wrapping_mul(31).wrapping_add(i as u8).wrapping_mul(97) | 1;
        }
        Key(b)
    }

    fn stop(t: f64) -> LinkMessage {
        LinkMessage::StopCommand { t }
    }

    fn goto() -> LinkMessage {
        LinkMessage::GotoCommand {
            t: 12.5,
            lat_deg: 43.0712345,
            lon_deg: 141.3456789,
            heading_deg: 90.0,
        }
    }

    fn signer(sender: &str, seed: u8, first: u64) -> Signer {
        match Signer::new(sender, test_key(seed), first) {
            Ok(s) => s,
            Err(e) => panic!("{e}"),
        }
    }

    fn sign(s: &mut Signer, m: &LinkMessage) -> String {
        match s.sign(m) {
            Ok(d) => d.to_string(),
            Err(e) => panic!("{e}"),
        }
    }

    #[test]
    fn signed_message_round_trips() -> Result<(), LinkError> {
        let mut s = signer("master", 1, 41);
        let mut v = Verifier::new(test_key(1));
        let d = sign(&mut s, &goto());
        assert!(d.starts_with("AUTH1 master 41 CG,12.500,43.0712345,141.3456789,90.00 "));
        assert_eq!(
            d.len(),
            "AUTH1 master 41 CG,12.500,43.0712345,141.3456789,90.00 ".len() + 64
        );
        let got = v.verify(d.as_bytes())?;
        assert_eq!(
            got,
            Verified {
                sender: NodeId::new("master")?,
                seq: 41,
                message: goto(),
                to: None,
            }
        );
        assert_eq!(s.next_seq(), Some(42));
        assert_eq!(v.last_seq("master"), Some(41));
        let d2 = sign(&mut s, &stop(13.0));
        assert_eq!(v.verify(d2.as_bytes())?.seq, 42);
        assert_eq!(v.counts().accepted, 2);
        assert_eq!(v.counts().rejected(), 0);
        Ok(())
    }

    #[test]
    fn hmac_sha256_matches_rfc4231_case_2() {
        // HMAC-SHA256 test case 2 of RFC 4231 checks the primitive wiring.
        let mut mac = match <HmacSha256 as KeyInit>::new_from_slice(b"Jefe") {
            Ok(m) => m,
            Err(e) => panic!("{e}"),
        };
        mac.update(b"what do ya want for nothing?");
        assert_eq!(
            hex::encode(mac.finalize().into_bytes()),
            "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"
        );
    }

    #[test]
    fn forged_tag_is_rejected_and_state_unchanged() {
        let mut s = signer("master", 1, 5);
        let mut v = Verifier::new(test_key(1));
        let d = sign(&mut s, &stop(1.0));
        let mut forged = d.clone().into_bytes();
        let last = forged.len() - 1;
        forged[last] = if forged[last] == b'0' { b'1' } else { b'0' };
        assert_eq!(v.verify(&forged), Err(LinkError::BadTag));
        // Payload changed, tag kept.
        let tampered = d.replace("CS,1.000", "CS,2.000");
        assert_eq!(v.verify(tampered.as_bytes()), Err(LinkError::BadTag));
        // Uppercase hex is not the canonical tag.
        let upper = format!(
            "{} {}",
            &d[..d.len() - 65],
            d[d.len() - 64..].to_uppercase()
        );
        assert_eq!(v.verify(upper.as_bytes()), Err(LinkError::BadTag));
        assert_eq!(v.counts().bad_tag, 3);
        assert_eq!(v.last_seq("master"), None);
        assert!(v.verify(d.as_bytes()).is_ok());
    }

    #[test]
    fn wrong_key_is_rejected() {
        let mut s = signer("master", 2, 0);
        let mut v = Verifier::new(test_key(1));
        assert_eq!(
            v.verify(sign(&mut s, &stop(0.0)).as_bytes()),
            Err(LinkError::BadTag)
        );
    }

    #[test]
    fn truncated_datagrams_are_rejected() {
        let mut s = signer("master", 1, 0);
        let mut v = Verifier::new(test_key(1));
        let d = sign(&mut s, &goto());
        for cut in 1..d.len() {
            assert!(v.verify(&d.as_bytes()[..cut]).is_err(), "cut at {cut}");
        }
        assert_eq!(v.verify(b""), Err(LinkError::Empty));
        assert_eq!(v.counts().accepted, 0);
        assert_eq!(v.last_seq("master"), None);
        assert!(v.verify(d.as_bytes()).is_ok());
    }

    #[test]
    fn replayed_and_reordered_sequences_are_rejected() -> Result<(), LinkError> {
        let mut s = signer("master", 1, 10);
        let mut v = Verifier::new(test_key(1));
        let d10 = sign(&mut s, &stop(1.0));
        let d11 = sign(&mut s, &stop(1.5));
        let d12 = sign(&mut s, &stop(2.0));
        v.verify(d10.as_bytes())?;
        v.verify(d12.as_bytes())?;
        assert_eq!(
            v.verify(d12.as_bytes()),
            Err(LinkError::Replayed {
                sender: "master".into(),
                seq: 12,
                last: 12
            })
        );
        assert_eq!(
            v.verify(d11.as_bytes()),
            Err(LinkError::Replayed {
                sender: "master".into(),
                seq: 11,
                last: 12
            })
        );
        assert_eq!(v.counts().replayed, 2);
        assert_eq!(v.last_seq("master"), Some(12));
        // Sequences are per sender.
        let mut other = signer("master-2", 1, 0);
        assert_eq!(v.verify(sign(&mut other, &stop(3.0)).as_bytes())?.seq, 0);
        Ok(())
    }

    #[test]
    fn unknown_and_invalid_senders_are_rejected() -> Result<(), LinkError> {
        let mut v = Verifier::with_allowed_senders(test_key(1), &["master"])?;
        let mut stranger = signer("intruder", 1, 0);
        assert_eq!(
            v.verify(sign(&mut stranger, &stop(0.0)).as_bytes()),
            Err(LinkError::UnknownSender("intruder".into()))
        );
        // Learning verifier: full after MAX_SENDERS.
        let mut v = Verifier::new(test_key(1));
        for i in 0..MAX_SENDERS {
            let mut s = signer(&format!("m{i}"), 1, 0);
            v.verify(sign(&mut s, &stop(0.0)).as_bytes())?;
        }
        let mut late = signer("late", 1, 0);
        assert_eq!(
            v.verify(sign(&mut late, &stop(0.0)).as_bytes()),
            Err(LinkError::UnknownSender("late".into()))
        );
        assert_eq!(v.counts().unknown_sender, 1);
        // A known sender still gets through with the table full.
        let mut m0 = signer("m0", 1, 1);
        assert!(v.verify(sign(&mut m0, &stop(0.5)).as_bytes()).is_ok());
        // Invalid sender syntax.
        for bad in ["", "seventeen-chars-x", "has.dot", "ümlaut"] {
            assert!(Signer::new(bad, test_key(1), 0).is_err(), "{bad:?}");
        }
        let forged = format!("AUTH1 bad.id 1 CS,0 {}", "0".repeat(64));
        assert_eq!(
            v.verify(forged.as_bytes()),
            Err(LinkError::BadSender("bad.id".into()))
        );
        Ok(())
    }

    #[test]
    fn oversize_and_non_utf8_are_rejected() {
        let mut v = Verifier::new(test_key(1));
        let big = vec![b'A'; MAX_DATAGRAM_LEN + 1];
        assert_eq!(
            v.verify(&big),
            Err(LinkError::TooLong(MAX_DATAGRAM_LEN + 1))
        );
        assert_eq!(
            v.verify(b"AUTH1 master 1 CS,0 \xff\xfe"),
            Err(LinkError::NotUtf8 { valid_up_to: 20 })
        );
        let c = v.counts();
        assert_eq!((c.too_long, c.not_utf8), (1, 1));
    }

    #[test]
    fn envelope_structure_errors() {
        let mut v = Verifier::new(test_key(1));
        let tag = "a".repeat(64);
        for d in [
            format!("AUTH2 master 1 CS,0 {tag}"),
            "AUTH1 master 1 CS,0".to_owned(),
            format!("AUTH1  master 1 CS,0 {tag}"),
            format!("AUTH1 master 1 CS,0 {tag} "),
            format!("AUTH1 master 1 CS, 0 {tag}"),
        ] {
            assert!(
                matches!(v.verify(d.as_bytes()), Err(LinkError::BadEnvelope { .. })),
                "{d}"
            );
        }
        for seq in ["01", "-1", "18446744073709551616", "1e3", "x"] {
            let d = format!("AUTH1 master {seq} CS,0 {tag}");
            assert_eq!(v.verify(d.as_bytes()), Err(LinkError::BadSeq(seq.into())));
        }
        let d = format!("AUTH1 master 1 CS,0 {}", "a".repeat(63));
        assert_eq!(v.verify(d.as_bytes()), Err(LinkError::BadTag));
        assert_eq!(
            v.verify(b"AUTH1 master 1 CS,0\tx"),
            Err(LinkError::BadChar {
                index: 19,
                ch: '\t'
            })
        );
        assert_eq!(v.counts().bad_envelope, 11);
    }

    #[test]
    fn authentic_but_malformed_message_does_not_record_seq() {
        let key = test_key(1);
        let signed = "AUTH1 master 7 CS,nan";
        let Ok(mut mac) = key.mac() else {
            panic!("HMAC key")
        };
        mac.update(signed.as_bytes());
        let d = format!("{signed} {}", hex::encode(mac.finalize().into_bytes()));
        let mut v = Verifier::new(key);
        assert!(matches!(
            v.verify(d.as_bytes()),
            Err(LinkError::BadNumber { field: "time", .. })
        ));
        assert_eq!(v.counts().malformed, 1);
        assert_eq!(v.last_seq("master"), None);
    }

    #[test]
    fn insecure_mode_accepts_plain_messages_only() -> Result<(), LinkError> {
        let mut v = Verifier::insecure();
        assert!(v.is_insecure());
        let got = v.verify(b"CS,1.000")?;
        assert_eq!(got.message, stop(1.0));
        assert_eq!(got.sender, INSECURE_SENDER);
        assert_eq!(v.verify(b"R,2")?.seq, 1);
        let mut s = signer("master", 1, 0);
        assert!(v.verify(sign(&mut s, &stop(0.0)).as_bytes()).is_err());
        assert_eq!(v.counts().malformed, 1);
        assert!(!Verifier::new(test_key(1)).is_insecure());
        Ok(())
    }

    #[test]
    fn signer_exhausts_at_u64_max() {
        let mut s = signer("master", 1, u64::MAX);
        assert!(s.sign(&stop(0.0)).is_ok());
        assert_eq!(s.sign(&stop(0.0)), Err(LinkError::SeqExhausted));
        // An invalid message uses up no sequence number.
        let mut s = signer("master", 1, 3);
        assert!(s.sign(&stop(-1.0)).is_err());
        assert_eq!(s.next_seq(), Some(3));
    }

    #[test]
    fn key_file_round_trip_and_rejections() -> Result<(), LinkError> {
        let random: [u8; 32] = std::array::from_fn(|i| (i as u8).wrapping_mul(37) ^ 0x5A);
        let text = generate_key_file_contents(&random)?;
        assert_eq!(text.len(), KEY_FILE_HEADER.len() + 1 + 64 + 1);
        assert!(text.starts_with("tractor-link-key-v1 5a7f"));
        assert_eq!(Key::from_file_contents(&text)?, Key(random));
        assert_eq!(Key::from_file_contents(text.trim_end())?, Key(random));
        let hexkey = hex::encode(random);
        assert_eq!(
            Key::from_file_contents(&format!("tractor-link-key-v2 {hexkey}")),
            Err(LinkError::KeyHeader("tractor-link-key-v2".into()))
        );
        assert_eq!(
            Key::from_file_contents(&format!("{KEY_FILE_HEADER} {}", &hexkey[..62])),
            Err(LinkError::KeyLength {
                got: 62,
                expected: 64
            })
        );
        assert_eq!(
            Key::from_file_contents(&format!("{KEY_FILE_HEADER} {}zz", &hexkey[..62])),
            Err(LinkError::KeyHex)
        );
        assert!(matches!(
            Key::from_file_contents(&format!("{text}extra\n")),
            Err(LinkError::KeyFormat(_))
        ));
        assert!(matches!(
            Key::from_file_contents(&hexkey),
            Err(LinkError::KeyFormat(_))
        ));
        assert!(matches!(
            Key::from_file_contents(&format!("{KEY_FILE_HEADER} {}", "0".repeat(64))),
            Err(LinkError::KeyFormat(_))
        ));
        assert!(generate_key_file_contents(&[0; 32]).is_err());
        assert_eq!(format!("{:?}", Key(random)), "Key(<redacted>)");
        Ok(())
    }

    #[test]
    fn key_file_mode_warnings() {
        assert_eq!(key_file_mode_warning(0o100600), None);
        assert_eq!(key_file_mode_warning(0o400), None);
        assert!(key_file_mode_warning(0o644).is_some_and(|w| w.contains("0644")));
        assert!(key_file_mode_warning(0o640).is_some());
    }

    #[test]
    fn first_seq_follows_the_wall_clock() {
        assert_eq!(first_seq_at(1_765_000_000.5), 1_765_000_000_500_000);
        assert!(first_seq_at(1_765_000_001.0) > first_seq_at(1_765_000_000.999_998) + 1);
        assert_eq!(first_seq_at(f64::NAN), 1);
        assert_eq!(first_seq_at(-5.0), 1);
        assert_eq!(first_seq_at(1e300), u64::MAX);
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let mut v = Verifier::new(test_key(1));
            let before = v.counts();
            prop_assert!(v.verify(&bytes).is_err());
            prop_assert_eq!(v.counts().rejected(), before.rejected() + 1);
            prop_assert_eq!(v.last_seq("master"), None);
            let _ = Verifier::insecure().verify(&bytes);
            let _ = Key::from_file_contents(&String::from_utf8_lossy(&bytes));
        }

        #[test]
        fn arbitrary_envelopes_never_verify(s in "AUTH1 [a-z]{1,6} [0-9]{1,4} [A-Z,0-9.]{1,20} [0-9a-f]{64}") {
            let mut v = Verifier::new(test_key(1));
            prop_assert!(v.verify(s.as_bytes()).is_err());
        }

        #[test]
        fn signed_messages_verify(m in crate::link::message::tests::arb_message(), first in 0u64..1_000_000) {
            let mut s = signer("master", 3, first);
            let mut v = Verifier::new(test_key(3));
            let d = s.sign(&m).map_err(|e| TestCaseError::fail(e.to_string()))?;
            let got = v.verify(d.as_bytes()).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert_eq!(got.message, m.rounded());
            prop_assert_eq!(got.seq, first);
        }
    }

    fn roles() -> Verifier {
        let mut v = Verifier::new(test_key(1));
        let ok = v.bind_roles(&["master1".into()], &["slave1".into()]);
        assert!(ok.is_ok());
        assert!(v.allow_supervisors(&["super1".into()]).is_ok());
        v
    }

    #[test]
    fn a_supervisor_may_stop_and_nothing_else() -> Result<(), LinkError> {
        let mut v = roles();
        let mut sup = signer("super1", 1, 100);
        // FOLLOW, GOTO, the master's state and a situation request: rejected, counted, and
        // the sequence number is not consumed.
        let follow = LinkMessage::FollowCommand {
            t: 12.0,
            distance_m: 10.0,
            offset_angle_deg: 0.0,
        };
        let state = LinkMessage::MasterState {
            t: 12.0,
            lat_deg: 43.0,
            lon_deg: 141.0,
            heading_deg: 0.0,
            speed_mps: 1.0,
        };
        let req = LinkMessage::SituationRequest { t: 12.0 };
        for (i, m) in [goto(), follow, state, req].iter().enumerate() {
            let d = sign(&mut sup, m);
            match v.verify(d.as_bytes()) {
                Err(LinkError::WrongRole { sender, header }) => {
                    assert_eq!(sender, "super1");
                    assert_eq!(header, m.header());
                }
                other => panic!("{m:?}: {other:?}"),
            }
            assert_eq!(v.counts().wrong_role, i as u64 + 1);
        }
        assert_eq!(v.last_seq("super1"), None);
        let d = sign(&mut sup, &stop(13.0));
        let got = v.verify(d.as_bytes())?;
        assert_eq!(got.sender, "super1");
        assert_eq!(got.message, stop(13.0));
        assert!(v.is_supervisor("super1") && !v.is_supervisor("master1"));
        // Replayed and forged supervisor stops are rejected as any other.
        assert!(matches!(
            v.verify(d.as_bytes()),
            Err(LinkError::Replayed { .. })
        ));
        let mut forger = signer("super1", 2, 10_000);
        let f = sign(&mut forger, &stop(14.0));
        assert_eq!(v.verify(f.as_bytes()), Err(LinkError::BadTag));
        let c = v.counts();
        assert_eq!(
            (c.accepted, c.wrong_role, c.replayed, c.bad_tag),
            (1, 4, 1, 1)
        );
        // The master keeps its full command set.
        let mut m = signer("master1", 1, 5);
        assert!(v.verify(sign(&mut m, &goto()).as_bytes()).is_ok());
        Ok(())
    }

    #[test]
    fn a_supervisor_id_is_never_a_master_or_slave_id() {
        let mut v = roles();
        assert!(v.allow_supervisors(&["master1".into()]).is_err());
        assert!(v.allow_supervisors(&["slave1".into()]).is_err());
        assert!(v.allow_supervisors(&["bad id".into()]).is_err());
        let many: Vec<String> = (0..=MAX_SUPERVISORS).map(|i| format!("s{i}")).collect();
        assert!(v.allow_supervisors(&many).is_err());
        // Without the role a supervisor's stop is an unknown sender.
        let mut plain = Verifier::new(test_key(1));
        assert!(
            plain
                .bind_roles(&["master1".into()], &["slave1".into()])
                .is_ok()
        );
        let mut sup = signer("super1", 1, 1);
        assert!(matches!(
            plain.verify(sign(&mut sup, &stop(1.0)).as_bytes()),
            Err(LinkError::UnknownSender(_))
        ));
    }

    #[test]
    fn rejected_sums_every_rejection_counter_and_not_the_accepted() {
        let c = RejectCounts {
            accepted: 1 << 20,
            too_long: 1,
            not_utf8: 2,
            bad_envelope: 4,
            bad_tag: 8,
            unknown_sender: 16,
            replayed: 32,
            reflected: 64,
            wrong_role: 128,
            malformed: 256,
        };
        assert_eq!(c.rejected(), 511);
        assert_eq!(RejectCounts::default().rejected(), 0);
    }

    #[test]
    fn sender_ids_are_1_to_16_of_letters_digits_underscore_and_dash() -> Result<(), LinkError> {
        for id in ["m", "sixteen-chars-xy", "Master_2-b", "0"] {
            let mut s = Signer::new(id, test_key(1), 1)?;
            let mut v = Verifier::new(test_key(1));
            assert_eq!(v.verify(sign(&mut s, &stop(0.0)).as_bytes())?.sender, id);
        }
        for bad in ["m m", "m+1", "m/1", "m:1", "m~"] {
            assert_eq!(
                Signer::new(bad, test_key(1), 1).map(|_| ()),
                Err(LinkError::BadSender(bad.into())),
                "{bad:?}"
            );
        }
        Ok(())
    }

    #[test]
    fn the_first_sequence_number_at_the_epoch_or_before_is_1() {
        assert_eq!(first_seq_at(0.0), 1);
        assert_eq!(first_seq_at(f64::INFINITY), 1);
        assert_eq!(first_seq_at(2.0), 2_000_000);
    }

    /// A key file saved by a Windows editor (CR LF) is the same key; any other CR is named
    /// as such, not as a second line (issue 26 item 5).
    #[test]
    fn a_final_cr_lf_is_a_line_end_and_any_other_cr_is_named() {
        let text = format!("{KEY_FILE_HEADER} {}", "5a".repeat(32));
        let key = Key::from_file_contents(&text);
        assert!(key.is_ok());
        assert_eq!(Key::from_file_contents(&format!("{text}\n")), key);
        assert_eq!(Key::from_file_contents(&format!("{text}\r\n")), key);
        for bad in [
            format!("{text}\r"),
            format!("{text}\r\r\n"),
            format!("tractor-link-key-v1\r {}", "5a".repeat(32)),
        ] {
            let e = Key::from_file_contents(&bad).unwrap_err().to_string();
            assert!(e.contains("carriage return (CR)"), "{bad:?}: {e}");
        }
        for bad in [
            format!("\n{text}"),
            format!("{text}\n\n"),
            format!("{text}\nx"),
            format!("{text}\r\n\r\n"),
        ] {
            let e = Key::from_file_contents(&bad).unwrap_err().to_string();
            assert!(e.contains("exactly one line"), "{bad:?}: {e}");
        }
    }

    #[test]
    fn masters_are_1_to_16_ids_none_of_them_ours() {
        let ids = |n: usize, p: &str| (0..n).map(|i| format!("{p}{i}")).collect::<Vec<_>>();
        let mut v = Verifier::new(test_key(1));
        assert!(
            v.bind_roles(&ids(MAX_SENDERS, "m"), &["slave1".into()])
                .is_ok()
        );
        assert_eq!(
            v.bind_roles(&ids(MAX_SENDERS + 1, "m"), &[]),
            Err(LinkError::BadSender("17 master ids".into()))
        );
        assert_eq!(
            v.bind_roles(&[], &["slave1".into()]),
            Err(LinkError::BadSender("0 master ids".into()))
        );
        assert_eq!(
            v.bind_roles(&["slave1".into()], &["slave1".into()]),
            Err(LinkError::Reflected("slave1".into()))
        );
        assert!(v.bind_roles(&["bad id".into()], &[]).is_err());
        // Our own signed reply sent back is reflected, counted, and records nothing.
        let mut v = roles();
        let mut me = signer("slave1", 1, 1);
        assert_eq!(
            v.verify(sign(&mut me, &stop(1.0)).as_bytes()),
            Err(LinkError::Reflected("slave1".into()))
        );
        assert_eq!((v.counts().reflected, v.counts().rejected()), (1, 1));
        assert_eq!(v.last_seq("slave1"), None);
        // A sender in no role is unknown.
        let mut other = signer("master2", 1, 1);
        assert_eq!(
            v.verify(sign(&mut other, &stop(1.0)).as_bytes()),
            Err(LinkError::UnknownSender("master2".into()))
        );
        // Insecure: no senders, nothing to bind.
        let mut plain = Verifier::insecure();
        assert!(plain.bind_roles(&["master1".into()], &[]).is_ok());
        assert!(plain.is_insecure());
    }

    #[test]
    fn fleet_peers_are_up_to_63_ids_neither_ours_nor_a_masters() -> Result<(), LinkError> {
        let ids = |n: usize| (0..n).map(|i| format!("peer{i}")).collect::<Vec<_>>();
        let mut v = roles();
        assert_eq!(
            v.bind_fleet(&ids(MAX_FLEET_PEERS + 1)),
            Err(LinkError::BadSender("64 fleet slave ids".into()))
        );
        assert_eq!(
            v.bind_fleet(&["slave1".into()]),
            Err(LinkError::Reflected("slave1".into()))
        );
        assert_eq!(
            v.bind_fleet(&["master1".into()]),
            Err(LinkError::RoleConflict("master1".into()))
        );
        assert!(v.bind_fleet(&["bad id".into()]).is_err());
        v.bind_fleet(&ids(MAX_FLEET_PEERS))?;
        // A peer's datagram passes the envelope (what it may say is the slave's to decide);
        // the master still commands.
        let mut peer = signer("peer62", 1, 1);
        assert_eq!(
            v.verify(sign(&mut peer, &stop(1.0)).as_bytes())?.sender,
            "peer62"
        );
        let mut m = signer("master1", 1, 1);
        assert!(v.verify(sign(&mut m, &goto()).as_bytes()).is_ok());
        // A learning verifier bound to a fleet takes the peers only.
        let mut learning = Verifier::new(test_key(1));
        learning.bind_fleet(&["peer0".into()])?;
        let mut stranger = signer("stranger", 1, 1);
        assert!(matches!(
            learning.verify(sign(&mut stranger, &stop(1.0)).as_bytes()),
            Err(LinkError::UnknownSender(_))
        ));
        let mut plain = Verifier::insecure();
        assert!(plain.bind_fleet(&ids(3)).is_ok());
        Ok(())
    }

    #[test]
    fn up_to_8_supervisors_and_accepts_counted_for_the_first_16_senders() -> Result<(), LinkError> {
        let ids = |n: usize, p: &str| (0..n).map(|i| format!("{p}{i}")).collect::<Vec<_>>();
        let mut v = Verifier::new(test_key(1));
        v.bind_roles(&ids(MAX_SENDERS, "m"), &["slave1".into()])?;
        v.allow_supervisors(&ids(MAX_SUPERVISORS, "s"))?;
        assert!(v.is_supervisor("s7") && !v.is_supervisor("s8"));
        // 16 masters and 8 supervisors each send; m0 twice. Accepts per sender are kept for
        // the first 16 senders (MAX_SENDERS), in order of first acceptance.
        let mut m0 = signer("m0", 1, 1);
        for _ in 0..2 {
            v.verify(sign(&mut m0, &stop(1.0)).as_bytes())?;
        }
        for id in ids(MAX_SENDERS, "m")
            .iter()
            .skip(1)
            .chain(&ids(MAX_SUPERVISORS, "s"))
        {
            let mut s = signer(id, 1, 1);
            v.verify(sign(&mut s, &stop(1.0)).as_bytes())?;
        }
        assert_eq!(v.counts().accepted, 2 + 15 + 8);
        let by = v.accepted_by_sender();
        assert_eq!(by.len(), MAX_SENDERS);
        assert_eq!(by[0], ("m0".to_owned(), 2));
        assert_eq!(by[15], ("m15".to_owned(), 1));
        // Insecure: every accept under one sender.
        let mut plain = Verifier::insecure();
        plain.verify(b"CS,1.000")?;
        plain.verify(b"CS,2.000")?;
        assert_eq!(
            plain.accepted_by_sender(),
            &[(INSECURE_SENDER.to_owned(), 2)]
        );
        assert_eq!(plain.last_seq(INSECURE_SENDER), None);
        Ok(())
    }

    #[test]
    fn insecure_envelope_errors_count_as_malformed() {
        let mut v = Verifier::insecure();
        assert!(v.verify(b"").is_err());
        assert!(v.verify(b"CS,1.000\t").is_err());
        let c = v.counts();
        assert_eq!((c.malformed, c.bad_envelope), (2, 0));
        let mut a = Verifier::new(test_key(1));
        assert!(a.verify(b"").is_err());
        assert!(a.verify(b"AUTH1 master 1 CS,0\tx").is_err());
        let c = a.counts();
        assert_eq!((c.malformed, c.bad_envelope), (0, 2));
    }

    #[test]
    fn a_command_signed_to_one_slave_carries_its_recipient() -> Result<(), LinkError> {
        let mut s = signer("master", 1, 7);
        assert_eq!(s.sender(), "master");
        let to = NodeId::new("slave2")?;
        let d = s.sign_to(Some(to), &stop(3.0))?;
        assert!(d.starts_with("AUTH1 master 7 @slave2,CS,3.000 "), "{d}");
        assert_eq!(d.len(), "AUTH1 master 7 @slave2,CS,3.000 ".len() + 64);
        let mut v = Verifier::new(test_key(1));
        let got = v.verify(d.as_bytes())?;
        assert_eq!((got.to, got.message, got.seq), (Some(to), stop(3.0), 7));
        // To all: no recipient.
        let d = s.sign_to(None, &stop(4.0))?;
        assert!(d.starts_with("AUTH1 master 8 CS,4.000 "), "{d}");
        assert_eq!(v.verify(d.as_bytes())?.to, None);
        Ok(())
    }

    #[test]
    fn the_longest_signed_datagram_is_249_bytes_below_the_256_byte_limit() -> Result<(), LinkError>
    {
        // The longest message of the grammar is a slave state with a 16-character id, every
        // field at its widest and the way ahead (issue 24: 8 x ",-99.9", 48 bytes): 140 bytes;
        // with a 16-character sender and a 20-digit sequence number the envelope is
        // 6 + 17 + 21 + 141 + 64 = 249 bytes, so the Signer's TooLong guard (> 256) cannot
        // trigger for any message the grammar allows.
        let widest = LinkMessage::SlaveState {
            id: NodeId::new("aaaaaaaaaaaaaaaa")?,
            t: 1e10,
            lat_deg: -90.0,
            lon_deg: -180.0,
            heading_deg: 359.99,
            speed_mps: -10.0,
            mode: crate::link::VehicleMode::Follow,
            gate: crate::link::GateWord::Disengaged,
            way: Some(crate::link::WayAhead(
                [[-99.9; 2]; crate::link::WAY_AHEAD_POINTS],
            )),
        };
        let mut s = signer("bbbbbbbbbbbbbbbb", 1, u64::MAX);
        let d = s.sign(&widest)?;
        assert_eq!(d.len(), 249);
        assert!(d.len() <= MAX_DATAGRAM_LEN);
        Ok(())
    }
}
