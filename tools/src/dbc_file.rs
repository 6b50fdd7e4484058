//! A DBC file read at run time (an OEM's, a J1939 Digital Annex export), for `decode --dbc`.
//!
//! J1939 messages (a 29-bit id marked `VFrameFormat` "J1939PG", or in a database whose
//! `ProtocolType` is "J1939") match a frame by PGN whatever its source and destination
//! addresses (J1939-21: PDU1 PGNs carry no destination, PDU2 PGNs include the group extension);
//! other messages match their identifier exactly. Signals of either byte order (`@1` Intel,
//! `@0` Motorola), signed or not, scaled, with their value tables. Multiplexed signals are all
//! printed; float signals (`SIG_VALTYPE_`) read as integers.

use can_dbc::{AttributeValue, ByteOrder, Dbc, MessageId, ValueDescription, ValueType};
use dbc::Frame;
use dbc::j1939::pgn_of;
use std::fmt::Write as _;
use std::path::Path;
use thiserror::Error;

/// Why a DBC file could not be used.
#[derive(Debug, Error)]
pub enum DbcFileError {
    /// It could not be read: missing, not a regular file, too large ([`dbc::side_file`]).
    #[error(transparent)]
    Read(#[from] dbc::side_file::SideFileError),
    /// It is not a DBC file can-dbc parses.
    #[error("{path}: not a DBC file: {detail}")]
    Parse {
        /// The file.
        path: String,
        /// The parser's message.
        detail: String,
    },
    /// A signal that does not fit its message.
    #[error("{path}: message {message}: signal {signal} ({start}|{size}) does not fit 64 bits")]
    Signal {
        /// The file.
        path: String,
        /// The message.
        message: String,
        /// The signal.
        signal: String,
        /// Start bit.
        start: u64,
        /// Width.
        size: u64,
    },
}

/// One signal of a run-time DBC.
#[derive(Debug, Clone, PartialEq)]
pub struct FileSignal {
    /// Name.
    pub name: String,
    /// Start bit as the DBC writes it.
    pub start: u32,
    /// Width in bits (1..=64).
    pub size: u32,
    /// Motorola (`@0`) byte order.
    pub big_endian: bool,
    /// Two's complement.
    pub signed: bool,
    /// Scale.
    pub factor: f64,
    /// Offset.
    pub offset: f64,
    /// Unit.
    pub unit: String,
    /// Value table.
    pub values: Vec<(i64, String)>,
}

/// One message of a run-time DBC.
#[derive(Debug, Clone, PartialEq)]
pub struct FileMessage {
    /// Name.
    pub name: String,
    /// Identifier (without the extended flag).
    pub id: u32,
    /// 29-bit identifier.
    pub extended: bool,
    /// Matched by PGN (J1939).
    pub j1939: bool,
    /// Signals in DBC order.
    pub signals: Vec<FileSignal>,
}

/// A DBC file's messages.
#[derive(Debug, Clone, PartialEq)]
pub struct DbcFile {
    /// Where it came from (for messages).
    pub path: String,
    /// Its messages.
    pub messages: Vec<FileMessage>,
}

fn is_j1939_value(v: &AttributeValue) -> bool {
    // VFrameFormat is ENUM "StandardCAN","ExtendedCAN","reserved","J1939PG",...: index 3.
    match v {
        AttributeValue::Uint(3) | AttributeValue::Int(3) => true,
        AttributeValue::Double(d) => *d == 3.0,
        AttributeValue::String(s) => s == "J1939PG",
        _ => false,
    }
}

/// can-dbc's parse error in one line: where (line:column) and what the parser expected, with
/// the start of the offending line; pest's own text spans several lines with an ASCII arrow.
fn parse_error_line(e: &can_dbc::DbcError) -> String {
    const MAX_CHARS: usize = 300;
    let one_line = match e {
        can_dbc::DbcError::Pest(p) => {
            let text = p.to_string();
            // pest writes ` --> LINE:COL` first and `= MESSAGE` last.
            let at = text
                .lines()
                .find_map(|l| l.trim().strip_prefix("--> "))
                .map(|lc| format!("line {}", lc.replace(':', ", column ")));
            let found: String = p.line().trim().chars().take(40).collect();
            format!(
                "{} at {found:?}: {}",
                at.as_deref().unwrap_or("somewhere"),
                p.variant.message()
            )
        }
        other => other.to_string(),
    };
    let one_line = one_line.split_whitespace().collect::<Vec<_>>().join(" ");
    if one_line.chars().count() <= MAX_CHARS {
        return one_line;
    }
    let cut: String = one_line.chars().take(MAX_CHARS - 3).collect();
    cut + "..."
}

impl DbcFile {
    /// Read and parse `path` (a regular file of at most 1 MiB, [`dbc::side_file`]).
    pub fn load(path: &Path) -> Result<Self, DbcFileError> {
        let shown = path.display().to_string();
        let bytes = dbc::side_file::read(path, dbc::side_file::FileKind::Dbc)?;
        // DBC files are often Windows-1252; every byte outside ASCII becomes its Latin-1 char.
        let text: String = match String::from_utf8(bytes) {
            Ok(t) => t,
            Err(e) => e.into_bytes().into_iter().map(char::from).collect(),
        };
        Self::parse(&shown, &text)
    }

    /// Parse DBC text (`path` names it in errors).
    pub fn parse(path: &str, text: &str) -> Result<Self, DbcFileError> {
        let dbc = Dbc::try_from(text).map_err(|e| DbcFileError::Parse {
            path: path.to_string(),
            detail: parse_error_line(&e),
        })?;
        let protocol_j1939 = dbc
            .attribute_values_database
            .iter()
            .any(|a| a.name == "ProtocolType" && a.value == AttributeValue::String("J1939".into()));
        let default_j1939 = dbc
            .attribute_defaults
            .iter()
            .any(|a| a.name == "VFrameFormat" && is_j1939_value(&a.value));
        let mut messages = Vec::with_capacity(dbc.messages.len());
        for m in &dbc.messages {
            let (id, extended) = match m.id {
                MessageId::Standard(s) => (u32::from(s), false),
                MessageId::Extended(e) => (e, true),
            };
            let j1939 = extended
                && match dbc.message_attribute(m.id, "VFrameFormat") {
                    Some(v) => is_j1939_value(v),
                    None => default_j1939 || protocol_j1939,
                };
            let mut signals = Vec::with_capacity(m.signals.len());
            for s in &m.signals {
                let fits = (1..=64).contains(&s.size) && s.start_bit < 512;
                if !fits {
                    return Err(DbcFileError::Signal {
                        path: path.to_string(),
                        message: m.name.clone(),
                        signal: s.name.clone(),
                        start: s.start_bit,
                        size: s.size,
                    });
                }
                let values = dbc
                    .value_descriptions
                    .iter()
                    .find_map(|v| match v {
                        ValueDescription::Signal {
                            message_id,
                            name,
                            value_descriptions,
                        } if *message_id == m.id && *name == s.name => Some(
                            value_descriptions
                                .iter()
                                .map(|d| (d.id, d.description.clone()))
                                .collect(),
                        ),
                        _ => None,
                    })
                    .unwrap_or_default();
                signals.push(FileSignal {
                    name: s.name.clone(),
                    start: s.start_bit as u32,
                    size: s.size as u32,
                    big_endian: s.byte_order == ByteOrder::BigEndian,
                    signed: s.value_type == ValueType::Signed,
                    factor: s.factor,
                    offset: s.offset,
                    unit: s.unit.clone(),
                    values,
                });
            }
            messages.push(FileMessage {
                name: m.name.clone(),
                id,
                extended,
                j1939,
                signals,
            });
        }
        Ok(Self {
            path: path.to_string(),
            messages,
        })
    }

    /// The message `frame` is an instance of.
    pub fn find(&self, frame: &Frame) -> Option<&FileMessage> {
        let pgn = frame.is_extended().then(|| pgn_of(frame.id()));
        self.messages.iter().find(|m| {
            m.extended == frame.is_extended()
                && if m.j1939 {
                    pgn == Some(pgn_of(m.id))
                } else {
                    m.id == frame.id()
                }
        })
    }
}

impl FileSignal {
    /// The raw bits of this signal in `data` (missing bytes read as zero), or `None` where the
    /// signal reaches past the frame's data.
    pub fn raw(&self, data: &[u8]) -> Option<u64> {
        let bit = |pos: u32| -> Option<u64> {
            let byte = data.get(usize::try_from(pos / 8).ok()?)?;
            Some(u64::from((byte >> (pos % 8)) & 1))
        };
        let mut raw = 0u64;
        if self.big_endian {
            // Motorola: the start bit is the most significant; bits run down within a byte and
            // on into the next byte's bit 7 ("sawtooth" numbering).
            let mut pos = self.start;
            for _ in 0..self.size {
                raw = (raw << 1) | bit(pos)?;
                pos = if pos.is_multiple_of(8) {
                    pos + 15
                } else {
                    pos - 1
                };
            }
        } else {
            for i in (0..self.size).rev() {
                raw = (raw << 1) | bit(self.start + i)?;
            }
        }
        Some(raw)
    }

    /// The raw value as an integer (sign-extended where signed).
    pub fn raw_int(&self, raw: u64) -> i128 {
        if self.signed && self.size < 64 && ((raw >> (self.size - 1)) & 1) == 1 {
            i128::from(raw) - (1i128 << self.size)
        } else if self.signed && self.size == 64 {
            i128::from(raw as i64)
        } else {
            i128::from(raw)
        }
    }

    /// `name=value unit`, `name=Label` from the value table, or `name=?` past the data.
    pub fn render(&self, data: &[u8]) -> String {
        let mut s = format!("{}=", self.name);
        match self.raw(data) {
            None => s.push('?'),
            Some(raw) => {
                let int = self.raw_int(raw);
                match self.values.iter().find(|(v, _)| i128::from(*v) == int) {
                    Some((_, label)) => s.push_str(label),
                    None => {
                        let v = int as f64 * self.factor + self.offset;
                        let _ = write!(s, "{v}");
                        if !self.unit.is_empty() {
                            let _ = write!(s, " {}", self.unit);
                        }
                    }
                }
            }
        }
        s
    }
}

impl FileMessage {
    /// `Name SA=0x.. [DA=0x..] sig=value ...` for `frame`, as the built-in decoder prints.
    pub fn render(&self, frame: &Frame) -> String {
        let mut s = self.name.clone();
        if self.j1939 {
            let id = dbc::j1939::J1939Id::from_raw(frame.id());
            let _ = write!(s, " SA=0x{:02X}", id.source);
            if let Some(da) = id.destination {
                let _ = write!(s, " DA=0x{da:02X}");
            }
        }
        for sig in &self.signals {
            s.push(' ');
            s.push_str(&sig.render(frame.data()));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OEM: &str = r#"VERSION ""

NS_ :

BS_:

BU_: Oem

BO_ 2364540158 EEC1: 8 Oem
 SG_ EngineSpeed : 24|16@1+ (0.125,0) [0|8031.875] "rpm" Vector__XXX
 SG_ TorqueMode : 0|4@1+ (1,0) [0|15] "" Vector__XXX

BO_ 1280 Motorola: 8 Oem
 SG_ Word : 7|16@0- (0.5,-1) [-100|100] "V" Vector__XXX

BA_DEF_ "ProtocolType" STRING ;
BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","J1939PG";
BA_DEF_DEF_ "ProtocolType" "";
BA_DEF_DEF_ "VFrameFormat" "StandardCAN";
BA_ "ProtocolType" "J1939";
BA_ "VFrameFormat" BO_ 2364540158 3;
VAL_ 2364540158 TorqueMode 0 "LowIdle" 1 "AcceleratorPedal" ;
"#;

    #[test]
    fn j1939_messages_match_by_pgn_others_exactly() {
        let f = DbcFile::parse("oem.dbc", OEM).unwrap();
        assert_eq!(f.messages.len(), 2);
        assert!(f.messages[0].j1939 && !f.messages[1].j1939);
        // EEC1 from 0x00 (the OEM file has source 0xFE): found by PGN 61444.
        let eec1 = Frame::extended(0x0CF0_0400, &[0x01, 0, 0, 0x20, 0x1C, 0, 0, 0]).unwrap();
        let m = f.find(&eec1).unwrap();
        assert_eq!(
            m.render(&eec1),
            "EEC1 SA=0x00 EngineSpeed=900 rpm TorqueMode=AcceleratorPedal"
        );
        // Exact ids: 0x500 standard only.
        assert!(f.find(&Frame::standard(0x500, &[0; 8]).unwrap()).is_some());
        assert!(f.find(&Frame::standard(0x501, &[0; 8]).unwrap()).is_none());
        assert!(f.find(&Frame::extended(0x500, &[0; 8]).unwrap()).is_none());
    }

    #[test]
    fn motorola_signed_signal() {
        let f = DbcFile::parse("oem.dbc", OEM).unwrap();
        let m = &f.messages[1];
        // 16-bit big-endian starting at bit 7: bytes 0..2 = 0xFF 0xFE = -2 -> -2 * 0.5 - 1 = -2.
        let fr = Frame::standard(0x500, &[0xFF, 0xFE, 0, 0, 0, 0, 0, 0]).unwrap();
        assert_eq!(m.render(&fr), "Motorola Word=-2 V");
        let fr = Frame::standard(0x500, &[0x01, 0x02]).unwrap();
        assert_eq!(m.signals[0].raw(fr.data()), Some(0x0102));
        // Past the data: `?`, not a made-up value.
        let short = Frame::standard(0x500, &[0x01]).unwrap();
        assert_eq!(m.render(&short), "Motorola Word=?");
    }

    #[test]
    fn bad_files_are_typed_errors() {
        assert!(matches!(
            DbcFile::parse("x.dbc", "not a dbc"),
            Err(DbcFileError::Parse { .. })
        ));
        assert!(matches!(
            DbcFile::load(Path::new("/nonexistent/x.dbc")),
            Err(DbcFileError::Read(_))
        ));
    }

    /// The parser's error in one line with its place, not a debug dump (issue 26 item 5).
    #[test]
    fn a_parse_error_is_one_line_naming_line_and_column() {
        let text = "VERSION \"\"\n\nNS_ :\n\nBS_:\nBU_: A\nBO_ 100 M: 8 A\n \
                    SG_ x : 0|8@1+ (1,0) [0|1] \"\" A\n garbage here\n";
        let Err(DbcFileError::Parse { path, detail }) = DbcFile::parse("x.dbc", text) else {
            panic!("parsed");
        };
        assert_eq!(path, "x.dbc");
        assert!(
            detail.starts_with("line 9, column 2 at \"garbage here\": expected EOI, "),
            "{detail}"
        );
        assert!(
            !detail.contains('\n') && detail.chars().count() <= 300,
            "{detail}"
        );
        let Err(e) = DbcFile::parse("y.dbc", "BO_ this is not a DBC") else {
            panic!("parsed");
        };
        assert_eq!(
            e.to_string(),
            "y.dbc: not a DBC file: line 1, column 5 at \"BO_ this is not a DBC\": expected message_id"
        );
    }
}
