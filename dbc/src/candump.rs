//! The `candump -L` log format (can-utils), read and written, so logs replay with `canplayer`.
//!
//! A line: `(1700000000.123456) vcan0 0CF00400#FFFF7D2012FFFFFF` — 29-bit ids have 8 hex digits,
//! 11-bit ids 3. `candump -L -x` appends the direction as a fourth field, `R` (received) or `T`
//! (transmitted by this host); `canplayer` ignores it. Both forms are read and written.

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

/// Parse one line of a candump -L log (line number for errors).
pub fn parse_record(line_no: usize, line: &str) -> Result<LogRecord, LogError> {
    let shape = || LogError::Shape {
        line: line_no,
        text: line.chars().take(80).collect(),
    };
    let mut parts = line.split_whitespace();
    let (t, iface, fr, direction) = match (
        parts.next(),
        parts.next(),
        parts.next(),
        parts.next(),
        parts.next(),
    ) {
        (Some(t), Some(i), Some(f), None, None) => (t, i, f, None),
        (Some(t), Some(i), Some(f), Some("R"), None) => (t, i, f, Some(Direction::Rx)),
        (Some(t), Some(i), Some(f), Some("T"), None) => (t, i, f, Some(Direction::Tx)),
        _ => return Err(shape()),
    };
    let t_inner = t
        .strip_prefix('(')
        .and_then(|x| x.strip_suffix(')'))
        .ok_or_else(shape)?;
    let time_err = || LogError::Time {
        line: line_no,
        text: t_inner.to_string(),
    };
    let (secs, frac) = t_inner.split_once('.').ok_or_else(time_err)?;
    if secs.is_empty()
        || frac.is_empty()
        || !secs.bytes().all(|b| b.is_ascii_digit())
        || !frac.bytes().all(|b| b.is_ascii_digit())
    {
        return Err(time_err());
    }
    let time_s: f64 = t_inner.parse().map_err(|_| time_err())?;
    let ferr = || LogError::FrameField {
        line: line_no,
        text: fr.to_string(),
    };
    let (id_txt, data_txt) = fr.split_once('#').ok_or_else(ferr)?;
    if data_txt.starts_with('R') || data_txt.starts_with('#') {
        return Err(ferr()); // remote and CAN FD frames are not ours
    }
    let id = u32::from_str_radix(id_txt, 16).map_err(|_| ferr())?;
    if data_txt.len() % 2 != 0 || data_txt.len() > 16 {
        return Err(ferr());
    }
    let mut data = Vec::with_capacity(8);
    for i in (0..data_txt.len()).step_by(2) {
        let b = data_txt.get(i..i + 2).ok_or_else(ferr)?;
        data.push(u8::from_str_radix(b, 16).map_err(|_| ferr())?);
    }
    let frame = match id_txt.len() {
        8 => Frame::extended(id, &data),
        3 => Frame::standard(id, &data),
        _ => return Err(ferr()),
    }
    .map_err(|_| ferr())?;
    Ok(LogRecord {
        time_s,
        iface: iface.to_string(),
        frame,
        direction,
    })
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
            "(1.0) vcan0",
            "1.0 vcan0 123#00",
            "(x.0) vcan0 123#00",
            "(1.0) vcan0 123#0",
            "(1.0) vcan0 1234#00",
            "(1.0) vcan0 123#R",
            "(1.0) vcan0 123##100",
            "(1.0) vcan0 123#000000000000000000",
            "(1.0) vcan0 GG3#00",
            "(1.0) vcan0 123#00 extra",
        ] {
            assert!(parse_record(1, bad).is_err(), "{bad:?} accepted");
        }
    }
}
