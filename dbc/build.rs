//! Generates the typed messages from `tractor.dbc` (the one source of truth for every frame).

use can_dbc::{AttributeValue, ByteOrder, Dbc, MessageId, NumericValue, ValueType};
use std::fmt::Write as _;
use std::path::PathBuf;

fn num(v: &NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => *u as f64,
        NumericValue::Int(i) => *i as f64,
        NumericValue::Double(d) => *d,
    }
}

fn snake(name: &str) -> String {
    let mut out = String::new();
    let chars: Vec<char> = name.chars().collect();
    for (i, c) in chars.iter().enumerate() {
        if c.is_uppercase() {
            let prev_lower =
                i > 0 && (chars[i - 1].is_lowercase() || chars[i - 1].is_ascii_digit());
            let next_lower = i + 1 < chars.len() && chars[i + 1].is_lowercase();
            let prev_upper = i > 0 && chars[i - 1].is_uppercase();
            if i > 0 && (prev_lower || (prev_upper && next_lower)) {
                out.push('_');
            }
            out.extend(c.to_lowercase());
        } else {
            out.push(*c);
        }
    }
    out
}

fn camel(name: &str) -> String {
    // "TSC1" -> "Tsc1", "PositionRapid" stays.
    if name.chars().all(|c| c.is_uppercase() || c.is_ascii_digit()) {
        let mut s = String::new();
        for (i, c) in name.chars().enumerate() {
            if i == 0 {
                s.push(c);
            } else {
                s.extend(c.to_lowercase());
            }
        }
        s
    } else {
        name.to_string()
    }
}

fn attr_u64(v: Option<&AttributeValue>) -> u64 {
    match v {
        Some(AttributeValue::Uint(u)) => *u,
        Some(AttributeValue::Int(i)) => (*i).max(0) as u64,
        Some(AttributeValue::Double(d)) => d.max(0.0) as u64,
        _ => 0,
    }
}

fn lit(x: f64) -> String {
    let s = format!("{x:?}");
    if s.contains('.') || s.contains('e') || s.contains("inf") || s.contains("NaN") {
        s
    } else {
        format!("{s}.0")
    }
}

fn pgn_of(id: u32) -> u32 {
    let pf = (id >> 16) & 0xFF;
    let dp = (id >> 24) & 0x3;
    if pf < 240 {
        (dp << 16) | (pf << 8)
    } else {
        (dp << 16) | (pf << 8) | ((id >> 8) & 0xFF)
    }
}

fn main() {
    let path = PathBuf::from("tractor.dbc");
    println!("cargo:rerun-if-changed=tractor.dbc");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) => {
            println!("cargo:error=cannot read tractor.dbc: {e}");
            std::process::exit(1);
        }
    };
    let dbc = match Dbc::try_from(text.as_str()) {
        Ok(d) => d,
        Err(e) => {
            println!("cargo:error=tractor.dbc does not parse: {e:?}");
            std::process::exit(1);
        }
    };
    let mut out = String::new();
    let mut names = Vec::new();
    for msg in &dbc.messages {
        let id = match msg.id {
            MessageId::Extended(id) => id,
            MessageId::Standard(id) => {
                println!(
                    "cargo:error=message {} uses an 11-bit id {id}; J1939 needs 29-bit",
                    msg.name
                );
                std::process::exit(1);
            }
        };
        let ty = camel(&msg.name);
        let konst = msg.name.to_uppercase();
        let cycle = attr_u64(dbc.message_attribute(msg.id, "GenMsgCycleTime"));
        let stale = attr_u64(dbc.message_attribute(msg.id, "StaleTimeoutMs"));
        let conv = match dbc.message_attribute(msg.id, "Convention") {
            Some(AttributeValue::Uint(1)) | Some(AttributeValue::Int(1)) => "Nmea2000",
            Some(AttributeValue::Uint(2)) | Some(AttributeValue::Int(2)) => "Plain",
            _ => "J1939",
        };
        let comment = dbc.message_comment(msg.id).unwrap_or("").replace('"', "'");
        let mut sigdefs = String::new();
        let mut fields = String::new();
        let mut consts = String::new();
        let mut field_names = Vec::new();
        for s in &msg.signals {
            if s.byte_order != ByteOrder::LittleEndian {
                println!(
                    "cargo:error={}.{} is big-endian; J1939 signals are little-endian",
                    msg.name, s.name
                );
                std::process::exit(1);
            }
            let fname = snake(&s.name);
            let spn = attr_u64(dbc.signal_attribute(msg.id, &s.name, "SPN"));
            let mut values = String::new();
            let (min, max) = (num(&s.min), num(&s.max));
            if let Some(vds) = dbc.value_descriptions_for_signal(msg.id, &s.name) {
                for vd in vds {
                    let _ = write!(values, "({}, {:?}), ", vd.id, vd.description);
                    let phys = vd.id as f64 * s.factor + s.offset;
                    let cname = format!(
                        "{}_{}",
                        fname.to_uppercase(),
                        snake(&vd.description).to_uppercase()
                    );
                    let val = match vd.description.as_str() {
                        "Error" => "Sig::Error".to_string(),
                        "NotAvailable" => "Sig::NotAvailable".to_string(),
                        _ if phys >= min - 1e-9 && phys <= max + 1e-9 => {
                            format!("Sig::Value({})", lit(phys))
                        }
                        _ => format!("Sig::Special({})", vd.id),
                    };
                    let _ = writeln!(
                        consts,
                        "    /// `{}` = {:?} (raw {}).\n    pub const {cname}: Sig = {val};",
                        s.name, vd.description, vd.id
                    );
                }
            }
            let sc = dbc
                .signal_comment(msg.id, &s.name)
                .unwrap_or("")
                .replace('"', "'");
            let _ = writeln!(
                sigdefs,
                "        SignalDef {{ name: {:?}, start: {}, len: {}, signed: {}, factor: {}, offset: {}, min: {}, max: {}, unit: {:?}, spn: {spn}, values: &[{values}] }},",
                s.name,
                s.start_bit,
                s.size,
                s.value_type == ValueType::Signed,
                lit(s.factor),
                lit(s.offset),
                lit(min),
                lit(max),
                s.unit
            );
            let doc = if sc.is_empty() {
                format!("`{}` [{}..{}] {}", s.name, min, max, s.unit)
            } else {
                format!("{sc} [{min}..{max}] {}", s.unit)
            };
            let _ = writeln!(fields, "    /// {doc}\n    pub {fname}: Sig,");
            field_names.push(fname);
        }
        let n = field_names.len();
        let enc_list = field_names
            .iter()
            .map(|f| format!("self.{f}"))
            .collect::<Vec<_>>()
            .join(", ");
        let dec_list = field_names
            .iter()
            .enumerate()
            .map(|(i, f)| {
                format!("{f}: codec::decode_signal(&{konst}_DEF, &{konst}_DEF.signals[{i}], data)")
            })
            .collect::<Vec<_>>()
            .join(",\n            ");
        let _ = writeln!(
            out,
            "/// Definition of `{name}` from tractor.dbc.\npub const {konst}_DEF: MessageDef = MessageDef {{ name: {name:?}, id: 0x{id:08X}, pgn: {pgn}, len: {len}, cycle_ms: {cycle}, stale_ms: {stale}, convention: Convention::{conv}, sender: {sender:?}, signals: &[\n{sigdefs}    ] }};\n",
            name = msg.name,
            pgn = pgn_of(id),
            len = msg.size,
            sender = msg.transmitter.clone().unwrap_or_default()
        );
        let _ = writeln!(
            out,
            r#"/// {comment}
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct {ty} {{
{fields}}}

impl {ty} {{
    /// The message definition.
    pub const DEF: &'static MessageDef = &{konst}_DEF;
    /// DBC name.
    pub const NAME: &'static str = {name:?};
    /// Default identifier (default source / destination address).
    pub const ID: u32 = 0x{id:08X};
    /// PGN.
    pub const PGN: u32 = {pgn};
    /// Data length.
    pub const LEN: usize = {len};
    /// Transmission period in ms.
    pub const CYCLE_MS: u32 = {cycle};
    /// Receiver stale timeout in ms.
    pub const STALE_MS: u32 = {stale};
{consts}
    /// Encode to payload bytes (the first `LEN` are the frame's).
    pub fn encode(&self) -> Result<[u8; 8], DbcError> {{
        let sigs: [Sig; {n}] = [{enc_list}];
        codec::encode_message(Self::DEF, &sigs)
    }}

    /// Encode into a frame from `source` (and to `destination` for PDU1 PGNs).
    pub fn to_frame(&self, source: u8, destination: u8) -> Result<Frame, DbcError> {{
        let data = self.encode()?;
        Frame::extended(crate::j1939::with_addresses(Self::ID, source, destination), &data[..Self::LEN])
    }}

    /// Decode payload bytes; the length must be `LEN`.
    pub fn decode(data: &[u8]) -> Result<Self, DbcError> {{
        if data.len() != Self::LEN {{
            return Err(DbcError::WrongLength {{ message: Self::NAME, expected: Self::LEN, got: data.len() }});
        }}
        Ok(Self {{
            {dec_list}
        }})
    }}

    /// Decode a frame, checking its PGN and length.
    pub fn from_frame(frame: &Frame) -> Result<Self, DbcError> {{
        codec::check_frame(Self::DEF, frame.id(), frame.is_extended(), frame.len())?;
        Self::decode(frame.data())
    }}
}}
"#,
            name = msg.name,
            pgn = pgn_of(id),
            len = msg.size
        );
        names.push((ty, konst));
    }
    let _ = writeln!(
        out,
        "/// Every message of tractor.dbc.\npub static MESSAGES: &[&MessageDef] = &[{}];\n",
        names
            .iter()
            .map(|(_, k)| format!("&{k}_DEF"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        out,
        "/// Any typed message of tractor.dbc.\n#[derive(Debug, Clone, Copy, PartialEq)]\npub enum Message {{"
    );
    for (ty, _) in &names {
        let _ = writeln!(out, "    /// `{ty}`.\n    {ty}({ty}),");
    }
    let _ = writeln!(
        out,
        "}}\n\nimpl Message {{\n    /// Decode any frame of tractor.dbc by its PGN.\n    pub fn from_frame(frame: &Frame) -> Result<Self, DbcError> {{\n        if !frame.is_extended() {{ return Err(DbcError::NotExtended(frame.id())); }}\n        match crate::j1939::pgn_of(frame.id()) {{"
    );
    for (ty, _) in &names {
        let _ = writeln!(
            out,
            "            {ty}::PGN => Ok(Message::{ty}({ty}::from_frame(frame)?)),"
        );
    }
    let _ = writeln!(
        out,
        "            pgn => Err(DbcError::UnknownPgn {{ pgn, id: frame.id() }}),\n        }}\n    }}\n}}"
    );
    let dest =
        PathBuf::from(std::env::var("OUT_DIR").unwrap_or_else(|_| ".".into())).join("messages.rs");
    if let Err(e) = std::fs::write(&dest, out) {
        println!("cargo:error=cannot write {}: {e}", dest.display());
        std::process::exit(1);
    }
}
