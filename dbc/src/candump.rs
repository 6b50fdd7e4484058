//! The `candump -L` log format (can-utils), read and written, so logs replay with `canplayer`.
//!
//! A line: `(1700000000.123456) vcan0 0CF00400#FFFF7D2012FFFFFF` — 29-bit ids have 8 hex digits,
//! 11-bit ids 3. `candump -L -x` appends the direction as a fourth field, `R` (received) or `T`
//! (transmitted by this host); `canplayer` ignores it. Both forms are read and written.
//!
//! [`parse_line`] reads every line candump writes: data frames, remote frames (`123#R`,
//! `123#R4`), error frames (an 8-digit id with `CAN_ERR_FLAG` 0x20000000 set, the eight
//! error-class bytes as data, linux/can/error.h) and CAN FD frames (`123##<flags><data>`). Its
//! grammar is socketcan's `dump` module's (can-utils `lib.h` `parse_canframe()`), and a property
//! test (`tests/candump_reference.rs`) proves the two equal on the same inputs; it needs no
//! socketcan, so it builds on any platform. The one deviation: a line with a fifth field is
//! refused here (socketcan ignores what follows the direction). [`parse_record`] keeps to the
//! data frames the tractor's code handles.

use crate::frame::Frame;
use std::fmt::Write as _;
use thiserror::Error;

/// A malformed log line.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum LogError {
    /// The line does not have the three fields.
    #[error("line {line}: expected '(time) iface id#data', got {text:?}")]
    Shape {
        /// 1-based line number.
        line: usize,
        /// The text (truncated).
        text: String,
    },
    /// A bad timestamp.
    #[error("line {line}: bad timestamp {text:?}")]
    Time {
        /// 1-based line number.
        line: usize,
        /// The field.
        text: String,
    },
    /// A bad identifier or data field.
    #[error("line {line}: bad frame {text:?}")]
    FrameField {
        /// 1-based line number.
        line: usize,
        /// The field.
        text: String,
    },
    /// A well-formed line whose frame is not a classic data frame.
    #[error("line {line}: {kind}, not a data frame")]
    NotData {
        /// 1-based line number.
        line: usize,
        /// What it holds.
        kind: FrameKind,
    },
}

/// Direction mark of a `candump -x` line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// `R`: received from the bus.
    Rx,
    /// `T`: transmitted by this host.
    Tx,
}

impl Direction {
    /// The mark candump writes.
    pub fn mark(self) -> char {
        match self {
            Direction::Rx => 'R',
            Direction::Tx => 'T',
        }
    }
}

/// One record of a candump log.
#[derive(Debug, Clone, PartialEq)]
pub struct LogRecord {
    /// Seconds (since the epoch for live captures; simulated seconds for lockstep logs).
    pub time_s: f64,
    /// Interface name.
    pub iface: String,
    /// The frame.
    pub frame: Frame,
    /// The `-x` direction mark, where the line has one.
    pub direction: Option<Direction>,
}

/// Format one record exactly as `candump -L` does.
pub fn format_record(time_s: f64, iface: &str, frame: &Frame) -> String {
    let micros = (time_s * 1e6).round().max(0.0) as u64;
    let mut s = format!(
        "({}.{:06}) {} ",
        micros / 1_000_000,
        micros % 1_000_000,
        iface
    );
    if frame.is_extended() {
        let _ = write!(s, "{:08X}#", frame.id());
    } else {
        let _ = write!(s, "{:03X}#", frame.id());
    }
    for b in frame.data() {
        let _ = write!(s, "{b:02X}");
    }
    s
}

/// Format one record as `candump -L -x` does: the `-L` line and the direction mark.
pub fn format_record_with_direction(
    time_s: f64,
    iface: &str,
    frame: &Frame,
    direction: Direction,
) -> String {
    let mut s = format_record(time_s, iface, frame);
    s.push(' ');
    s.push(direction.mark());
    s
}

/// `CAN_ERR_FLAG` of linux/can.h: the identifier word of an error frame.
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;
/// `CAN_ERR_MASK` of linux/can.h: the error-class bits.
pub const CAN_ERR_MASK: u32 = 0x1FFF_FFFF;
/// `CANFD_FDF` of linux/can.h: set in every CAN FD frame's flags.
pub const CANFD_FDF: u8 = 0x04;

/// What kind of frame a candump line holds (for [`LogError::NotData`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrameKind {
    /// A classic data frame.
    Data,
    /// A remote transmission request.
    Remote,
    /// An error frame.
    Error,
    /// A CAN FD frame.
    Fd,
}

impl std::fmt::Display for FrameKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FrameKind::Data => "data frame",
            FrameKind::Remote => "remote frame",
            FrameKind::Error => "error frame",
            FrameKind::Fd => "CAN FD frame",
        })
    }
}

/// The frame of one candump line, any kind.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DumpFrame {
    /// A classic data frame.
    Data(Frame),
    /// A remote transmission request: identifier and requested length (0..=8).
    Remote {
        /// Identifier.
        id: u32,
        /// 29-bit identifier (8 hex digits).
        extended: bool,
        /// Requested data length.
        dlc: u8,
    },
    /// An error frame: the error-class bits (identifier without `CAN_ERR_FLAG`) and the eight
    /// bytes of detail (linux/can/error.h; missing bytes are zero).
    Error {
        /// Error class, `CAN_ERR_*` bits.
        class: u32,
        /// Detail bytes.
        data: [u8; 8],
    },
    /// A CAN FD frame: flags nibble as written (BRS 0x1, ESI 0x2, FDF 0x4) and 0..=64 bytes.
    Fd {
        /// Identifier.
        id: u32,
        /// 29-bit identifier (8 hex digits).
        extended: bool,
        /// The flags nibble.
        flags: u8,
        /// Data as written.
        data: Vec<u8>,
    },
}

impl DumpFrame {
    /// Its kind.
    pub fn kind(&self) -> FrameKind {
        match self {
            DumpFrame::Data(_) => FrameKind::Data,
            DumpFrame::Remote { .. } => FrameKind::Remote,
            DumpFrame::Error { .. } => FrameKind::Error,
            DumpFrame::Fd { .. } => FrameKind::Fd,
        }
    }
}

/// One line of a candump log, any frame kind.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DumpRecord {
    /// Time stamp, microseconds (candump writes exactly six fractional digits).
    pub t_us: u64,
    /// Interface name.
    pub iface: String,
    /// The frame.
    pub frame: DumpFrame,
    /// The `-x` direction mark, where the line has one.
    pub direction: Option<Direction>,
}

impl DumpRecord {
    /// The time stamp in seconds.
    pub fn time_s(&self) -> f64 {
        self.t_us as f64 / 1e6
    }
}

/// One line of a candump log as [`parse_line_ref`] reads it: the interface borrowed from the
/// line (a data frame's line is read without a heap allocation).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DumpLine<'a> {
    /// Time stamp, microseconds (candump writes exactly six fractional digits).
    pub t_us: u64,
    /// Interface name.
    pub iface: &'a str,
    /// The frame.
    pub frame: DumpFrame,
    /// The `-x` direction mark, where the line has one.
    pub direction: Option<Direction>,
}

impl DumpLine<'_> {
    /// The time stamp in seconds.
    pub fn time_s(&self) -> f64 {
        self.t_us as f64 / 1e6
    }

    /// The record owning its interface name.
    pub fn into_record(self) -> DumpRecord {
        DumpRecord {
            t_us: self.t_us,
            iface: self.iface.to_string(),
            frame: self.frame,
            direction: self.direction,
        }
    }
}

/// Format any record as candump -L (-x with a direction) writes it.
pub fn format_dump_record(rec: &DumpRecord) -> String {
    let mut s = format!(
        "({}.{:06}) {} ",
        rec.t_us / 1_000_000,
        rec.t_us % 1_000_000,
        rec.iface
    );
    let id = |s: &mut String, id: u32, ext: bool| {
        let _ = if ext {
            write!(s, "{id:08X}")
        } else {
            write!(s, "{id:03X}")
        };
    };
    match &rec.frame {
        DumpFrame::Data(f) => {
            id(&mut s, f.id(), f.is_extended());
            s.push('#');
            hex_into(&mut s, f.data());
        }
        DumpFrame::Remote {
            id: i,
            extended,
            dlc,
        } => {
            id(&mut s, *i, *extended);
            s.push_str("#R");
            if *dlc > 0 {
                let _ = write!(s, "{dlc:X}");
            }
        }
        DumpFrame::Error { class, data } => {
            let _ = write!(s, "{:08X}#", (class & CAN_ERR_MASK) | CAN_ERR_FLAG);
            hex_into(&mut s, data);
        }
        DumpFrame::Fd {
            id: i,
            extended,
            flags,
            data,
        } => {
            id(&mut s, *i, *extended);
            let _ = write!(s, "##{:X}", flags & 0x0F);
            hex_into(&mut s, data);
        }
    }
    if let Some(d) = rec.direction {
        s.push(' ');
        s.push(d.mark());
    }
    s
}

fn hex_into(s: &mut String, bytes: &[u8]) {
    for b in bytes {
        let _ = write!(s, "{b:02X}");
    }
}

/// Decode an even-length string of hex digits (either case), as the `hex` crate does.
fn from_hex(text: &str) -> Option<Vec<u8>> {
    let b = text.as_bytes();
    if !b.len().is_multiple_of(2) {
        return None;
    }
    let nibble = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    b.chunks(2)
        .map(|p| Some((nibble(p[0])? << 4) | nibble(p[1])?))
        .collect()
}

/// `text` as hex bytes into `buf` (None: odd length, not hex, or longer than `buf`); the
/// bytes written.
fn hex_bytes_into<'b>(text: &str, buf: &'b mut [u8]) -> Option<&'b [u8]> {
    let b = text.as_bytes();
    if !b.len().is_multiple_of(2) || b.len() / 2 > buf.len() {
        return None;
    }
    let nibble = |c: u8| (c as char).to_digit(16).map(|d| d as u8);
    let out = buf.get_mut(..b.len() / 2)?;
    for (o, p) in out.iter_mut().zip(b.chunks_exact(2)) {
        *o = (nibble(p[0])? << 4) | nibble(p[1])?;
    }
    Some(out)
}

/// Parse one line of a candump log, any frame kind (line number for errors).
///
/// The grammar of socketcan's `dump::Reader` (see the module text): the line is trimmed and
/// split at single spaces; `(sec.usec)` with exactly six digits; the interface; the frame; an
/// optional `R`/`T` (either case). A fifth field is refused.
pub fn parse_line(line_no: usize, line: &str) -> Result<DumpRecord, LogError> {
    parse_line_ref(line_no, line).map(DumpLine::into_record)
}

/// [`parse_line`] borrowing the interface name from `line`.
///
/// A data frame's line as candump writes it takes a byte-level fast path
/// (`parse_data_line_fast`); every other line, malformed ones included, the full grammar
/// ([`parse_line_reference`]), so errors are always the reference's.
pub fn parse_line_ref(line_no: usize, line: &str) -> Result<DumpLine<'_>, LogError> {
    match parse_data_line_fast(line.trim()) {
        Some(l) => Ok(l),
        None => parse_line_reference(line_no, line),
    }
}

/// Hex digit value (either case).
fn hex_val(c: u8) -> Option<u8> {
    match c {
        b'0'..=b'9' => Some(c - b'0'),
        b'a'..=b'f' => Some(c - b'a' + 10),
        b'A'..=b'F' => Some(c - b'A' + 10),
        _ => None,
    }
}

/// The common line, read byte by byte: `(SECS.USEC) IFACE ID#DATA` with an optional ` R`/` T`
/// (either case), decimal digits only in the stamp, a 3- or 8-digit identifier in range and
/// without `CAN_ERR_FLAG`, 0..=8 data bytes. `None` for anything else (then
/// [`parse_line_reference`] decides); where it answers, it answers as that does (property test
/// below).
fn parse_data_line_fast(line: &str) -> Option<DumpLine<'_>> {
    let b = line.as_bytes();
    let mut i = 1;
    if b.first() != Some(&b'(') {
        return None;
    }
    let mut secs: u64 = 0;
    let start = i;
    while let Some(&c) = b.get(i).filter(|c| c.is_ascii_digit()) {
        secs = secs.checked_mul(10)?.checked_add(u64::from(c - b'0'))?;
        i += 1;
    }
    if i == start || b.get(i) != Some(&b'.') {
        return None;
    }
    i += 1;
    let mut usec: u64 = 0;
    for _ in 0..6 {
        let c = *b.get(i).filter(|c| c.is_ascii_digit())?;
        usec = usec * 10 + u64::from(c - b'0');
        i += 1;
    }
    if b.get(i) != Some(&b')') || b.get(i + 1) != Some(&b' ') {
        return None;
    }
    let t_us = secs.checked_mul(1_000_000)?.checked_add(usec)?;
    i += 2;
    let iface_start = i;
    while b.get(i).is_some_and(|&c| c != b' ') {
        i += 1;
    }
    if i == iface_start || b.get(i) != Some(&b' ') {
        return None;
    }
    // ASCII ' ' bounds: char boundaries.
    let iface = line.get(iface_start..i)?;
    i += 1;
    let id_start = i;
    let mut raw_id: u32 = 0;
    while let Some(d) = b.get(i).and_then(|&c| hex_val(c)) {
        if i - id_start == 8 {
            return None;
        }
        raw_id = (raw_id << 4) | u32::from(d);
        i += 1;
    }
    let extended = match i - id_start {
        3 => false,
        8 => true,
        _ => return None,
    };
    let max_id = if extended { 0x1FFF_FFFF } else { 0x7FF };
    if b.get(i) != Some(&b'#') || raw_id & CAN_ERR_FLAG != 0 || raw_id > max_id {
        return None;
    }
    i += 1;
    let mut data = [0u8; 8];
    let mut len = 0;
    while let Some(hi) = b.get(i).and_then(|&c| hex_val(c)) {
        let lo = b.get(i + 1).and_then(|&c| hex_val(c))?;
        *data.get_mut(len)? = (hi << 4) | lo;
        len += 1;
        i += 2;
    }
    let direction = match b.get(i..) {
        Some([]) => None,
        Some([b' ', b'R' | b'r']) => Some(Direction::Rx),
        Some([b' ', b'T' | b't']) => Some(Direction::Tx),
        _ => return None,
    };
    let data = data.get(..len)?;
    let frame = if extended {
        Frame::extended(raw_id, data)
    } else {
        Frame::standard(raw_id, data)
    }
    .ok()?;
    Some(DumpLine {
        t_us,
        iface,
        frame: DumpFrame::Data(frame),
        direction,
    })
}

/// The full grammar of [`parse_line_ref`] (every frame kind, every error), without the fast
/// path.
pub fn parse_line_reference(line_no: usize, line: &str) -> Result<DumpLine<'_>, LogError> {
    let line = line.trim();
    let shape = || LogError::Shape {
        line: line_no,
        text: line.chars().take(80).collect(),
    };
    let mut fields = line.split(' ');
    let ts = fields.next().ok_or_else(shape)?;
    let time_err = || LogError::Time {
        line: line_no,
        text: ts.chars().take(40).collect(),
    };
    let inner = ts
        .strip_prefix('(')
        .and_then(|x| x.strip_suffix(')'))
        .filter(|_| ts.len() >= 3)
        .ok_or_else(time_err)?;
    let (secs, usec) = inner.split_once('.').ok_or_else(time_err)?;
    if usec.len() != 6 {
        return Err(time_err());
    }
    let secs: u64 = secs.parse().map_err(|_| time_err())?;
    let usec: u64 = usec.parse().map_err(|_| time_err())?;
    let t_us = secs
        .checked_mul(1_000_000)
        .and_then(|v| v.checked_add(usec))
        .ok_or_else(time_err)?;
    let iface = fields.next().ok_or_else(shape)?;
    let raw = fields.next().ok_or_else(shape)?;
    let ferr = || LogError::FrameField {
        line: line_no,
        text: raw.chars().take(160).collect(),
    };
    let (id_txt, data_txt) = raw.split_once('#').ok_or_else(ferr)?;
    let extended = match id_txt.len() {
        3 => false,
        8 => true,
        _ => return Err(ferr()),
    };
    let raw_id = u32::from_str_radix(id_txt, 16).map_err(|_| ferr())?;
    let max_id = if extended { 0x1FFF_FFFF } else { 0x7FF };
    let frame = if raw_id & CAN_ERR_FLAG != 0 {
        let bytes = from_hex(data_txt)
            .filter(|d| d.len() <= 8)
            .ok_or_else(ferr)?;
        let mut data = [0u8; 8];
        data[..bytes.len()].copy_from_slice(&bytes);
        DumpFrame::Error {
            class: raw_id & CAN_ERR_MASK,
            data,
        }
    } else if raw_id > max_id {
        return Err(ferr());
    } else if let Some(fd) = data_txt.strip_prefix('#') {
        let flags = fd
            .get(..1)
            .and_then(|f| u8::from_str_radix(f, 16).ok())
            .ok_or_else(ferr)?;
        let data = fd
            .get(1..)
            .and_then(from_hex)
            .filter(|d| d.len() <= 64)
            .ok_or_else(ferr)?;
        DumpFrame::Fd {
            id: raw_id,
            extended,
            flags,
            data,
        }
    } else if let Some(len) = data_txt.strip_prefix('R') {
        let dlc = if len.is_empty() {
            0
        } else {
            usize::from_str_radix(len, 16).map_err(|_| ferr())?
        };
        DumpFrame::Remote {
            id: raw_id,
            extended,
            dlc: u8::try_from(dlc)
                .ok()
                .filter(|d| *d <= 8)
                .ok_or_else(ferr)?,
        }
    } else {
        let mut buf = [0u8; 8];
        let data = hex_bytes_into(data_txt, &mut buf).ok_or_else(ferr)?;
        let f = if extended {
            Frame::extended(raw_id, data)
        } else {
            Frame::standard(raw_id, data)
        };
        DumpFrame::Data(f.map_err(|_| ferr())?)
    };
    let direction = match fields.next() {
        None => None,
        Some("R" | "r") => Some(Direction::Rx),
        Some("T" | "t") => Some(Direction::Tx),
        Some(_) => return Err(shape()),
    };
    if fields.next().is_some() {
        return Err(shape());
    }
    Ok(DumpLine {
        t_us,
        iface,
        frame,
        direction,
    })
}

/// Parse one line of a candump -L log holding a data frame (line number for errors); remote,
/// error and CAN FD lines are [`LogError::NotData`].
pub fn parse_record(line_no: usize, line: &str) -> Result<LogRecord, LogError> {
    let rec = parse_line(line_no, line)?;
    let time_s = rec.time_s();
    match rec.frame {
        DumpFrame::Data(frame) => Ok(LogRecord {
            time_s,
            iface: rec.iface,
            frame,
            direction: rec.direction,
        }),
        other => Err(LogError::NotData {
            line: line_no,
            kind: other.kind(),
        }),
    }
}

/// Parse a whole log; blank lines are skipped.
pub fn parse_log(text: &str) -> Result<Vec<LogRecord>, LogError> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| parse_record(i + 1, l.trim()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A candump line from random parts: stamps, interfaces, identifiers, data and marks
    /// as candump writes them and as it does not.
    fn line_strategy() -> impl Strategy<Value = String> {
        let secs = prop_oneof![
            Just(String::new()),
            any::<u32>().prop_map(|v| v.to_string()),
            any::<u64>().prop_map(|v| v.to_string()),
            Just("99999999999999999999".to_string()),
            Just("+1".to_string()),
            Just("0001".to_string()),
        ];
        let usec = prop_oneof![
            (0u32..1_000_000).prop_map(|v| format!("{v:06}")),
            (0u32..100_000).prop_map(|v| v.to_string()),
            Just("+12345".to_string()),
            Just("1234567".to_string()),
        ];
        let iface = prop_oneof![
            Just("vcan0"),
            Just("can0"),
            Just(""),
            Just("a#b"),
            Just("ä"),
        ];
        let id = prop_oneof![
            (0u32..0x800).prop_map(|v| format!("{v:03X}")),
            (0u32..0x1000).prop_map(|v| format!("{v:03x}")),
            any::<u32>().prop_map(|v| format!("{v:08X}")),
            (0u32..0x2000_0000).prop_map(|v| format!("{v:08x}")),
            (0u32..0x10000).prop_map(|v| format!("{v:X}")),
            Just("+12".to_string()),
            Just("20000004".to_string()),
        ];
        let data = prop_oneof![
            proptest::collection::vec(any::<u8>(), 0..=9)
                .prop_map(|d| { d.iter().map(|b| format!("{b:02X}")).collect::<String>() }),
            proptest::collection::vec(any::<u8>(), 0..=8)
                .prop_map(|d| { d.iter().map(|b| format!("{b:02x}")).collect::<String>() }),
            Just("0".to_string()),
            Just("0G".to_string()),
            Just("R".to_string()),
            Just("R4".to_string()),
            Just("#5001122".to_string()),
        ];
        let mark = prop_oneof![
            Just(""),
            Just(" R"),
            Just(" t"),
            Just(" X"),
            Just(" RR"),
            Just(" T T"),
            Just("  R"),
            Just(" "),
        ];
        let mutation = proptest::option::of((
            any::<usize>(),
            proptest::sample::select(b"0123456789abcdefABCDEFGgRrTtx#.() +-\t".to_vec()),
            0u8..3,
        ));
        (secs, usec, iface, id, data, mark, mutation, any::<bool>()).prop_map(
            |(s, u, i, id, d, m, mutation, pad)| {
                let mut line = format!("({s}.{u}) {i} {id}#{d}{m}");
                if let Some((at, c, kind)) = mutation {
                    let mut bytes = line.into_bytes();
                    let at = at % (bytes.len() + 1);
                    match kind {
                        0 => bytes.insert(at, c),
                        1 if at < bytes.len() => bytes[at] = c,
                        _ if at < bytes.len() => {
                            bytes.remove(at);
                        }
                        _ => {}
                    }
                    line = String::from_utf8_lossy(&bytes).into_owned();
                }
                if pad {
                    line = format!(" {line}\t");
                }
                line
            },
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]

        /// The fast path answers as the full grammar does, on good and bad lines alike (the
        /// same record, or the same typed error).
        #[test]
        fn fast_path_equals_the_reference(line in line_strategy(), no in 1usize..1_000_000) {
            prop_assert_eq!(parse_line_ref(no, &line), parse_line_reference(no, &line));
        }
    }

    #[test]
    fn fast_path_takes_the_lines_candump_writes() {
        for line in [
            "(1700000000.123456) vcan0 0CF00400#FFFF7D2012FFFFFF",
            "(0.500000) can0 123#",
            "(2.500000) can0 18eaff80#00ee00 t",
            "(1.000000) can0 7FF#0011223344556677 R",
        ] {
            let fast = parse_data_line_fast(line);
            assert!(fast.is_some(), "{line}");
            assert_eq!(fast.map(Ok), Some(parse_line_reference(1, line)));
        }
        for line in [
            "(1.000000) can0 20000004#000C000000000000 R",
            "(1.000000) can0 123#R",
            "(1.000000) can0 120##5001122",
            "(1.000000) can0 800#00",
            "(1.000000) can0 123#000000000000000000",
        ] {
            assert!(parse_data_line_fast(line).is_none(), "{line}");
        }
    }

    #[test]
    fn round_trip() {
        let f = Frame::extended(
            0x0CF0_0400,
            &[0xFF, 0xFF, 0x7D, 0x20, 0x12, 0xFF, 0xFF, 0xFF],
        )
        .unwrap();
        let line = format_record(1_700_000_000.123_456, "vcan0", &f);
        assert_eq!(line, "(1700000000.123456) vcan0 0CF00400#FFFF7D2012FFFFFF");
        let r = parse_record(1, &line).unwrap();
        assert_eq!(r.frame, f);
        assert_eq!(r.iface, "vcan0");
        assert!((r.time_s - 1_700_000_000.123_456).abs() < 1e-6);
        let s = Frame::standard(0x123, &[]).unwrap();
        assert_eq!(format_record(0.5, "can0", &s), "(0.500000) can0 123#");
        let tx = format_record_with_direction(0.5, "can0", &s, Direction::Tx);
        assert_eq!(tx, "(0.500000) can0 123# T");
        let back = parse_record(1, &tx).unwrap();
        assert_eq!((back.frame, back.direction), (s, Some(Direction::Tx)));
        let rx = parse_record(1, "(0.500000) can0 123#11 R").unwrap();
        assert_eq!(rx.direction, Some(Direction::Rx));
        assert_eq!(
            parse_record(1, "(0.500000) can0 123#").unwrap().direction,
            None
        );
        assert!(parse_record(1, "(0.500000) can0 123# X").is_err());
        assert!(parse_record(1, "(0.500000) can0 123# T T").is_err());
        assert_eq!(parse_record(1, "(0.500000) can0 123#").unwrap().frame, s);
    }

    #[test]
    fn rejects_bad_lines() {
        for bad in [
            "",
            "(1.000000) vcan0",
            "1.000000 vcan0 123#00",
            "(1.0) vcan0 123#00",
            "(x.000000) vcan0 123#00",
            "(1.000000) vcan0 123#0",
            "(1.000000) vcan0 1234#00",
            "(1.000000) vcan0 800#00",
            "(1.000000) vcan0 123#000000000000000000",
            "(1.000000) vcan0 GG3#00",
            "(1.000000) vcan0 123#00 extra",
            "(1.000000) vcan0 123#R9",
            "(1.000000) vcan0 123##",
            "(1.000000) vcan0 20000004#000000000000000000",
        ] {
            assert!(parse_line(1, bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn every_frame_kind_candump_writes() {
        let cases = [
            (
                "(1.000000) can0 20000004#000C000000000000 R",
                DumpFrame::Error {
                    class: 0x4,
                    data: [0, 0x0C, 0, 0, 0, 0, 0, 0],
                },
            ),
            (
                "(1.000000) can0 123#R",
                DumpFrame::Remote {
                    id: 0x123,
                    extended: false,
                    dlc: 0,
                },
            ),
            (
                "(1.000000) can0 18EAFF80#R3",
                DumpFrame::Remote {
                    id: 0x18EA_FF80,
                    extended: true,
                    dlc: 3,
                },
            ),
            (
                "(1.000000) can0 120##5001122",
                DumpFrame::Fd {
                    id: 0x120,
                    extended: false,
                    flags: 5,
                    data: vec![0, 0x11, 0x22],
                },
            ),
        ];
        for (line, frame) in cases {
            let rec = parse_line(7, line).unwrap();
            assert_eq!(rec.frame, frame, "{line}");
            assert_eq!(rec.t_us, 1_000_000);
            assert_eq!(format_dump_record(&rec), line);
            assert_eq!(
                parse_record(7, line),
                Err(LogError::NotData {
                    line: 7,
                    kind: frame.kind()
                })
            );
        }
        // An error frame with fewer than eight bytes reads as zero-padded.
        let short = parse_line(1, "(1.000000) can0 20000100#01").unwrap();
        assert_eq!(
            short.frame,
            DumpFrame::Error {
                class: 0x100,
                data: [1, 0, 0, 0, 0, 0, 0, 0]
            }
        );
        // Lower case, as hand-written logs have it, and candump's direction marks.
        let lc = parse_line(1, "(2.500000) can0 18eaff80#00ee00 t").unwrap();
        assert_eq!(lc.direction, Some(Direction::Tx));
        assert_eq!(
            lc.frame,
            DumpFrame::Data(Frame::extended(0x18EA_FF80, &[0, 0xEE, 0]).unwrap())
        );
    }
}
