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

fn mask(len: u64) -> u64 {
    if len >= 64 {
        u64::MAX
    } else {
        (1u64 << len) - 1
    }
}

/// What the specialised code of one signal needs, computed here exactly as `codec.rs` does at run time.
struct Spec {
    start: u64,
    len: u64,
    signed: bool,
    factor: f64,
    offset: f64,
    min: f64,
    max: f64,
    /// Raw values the value table names "NotAvailable" / "Error".
    named_na: Vec<u64>,
    named_err: Vec<u64>,
    /// Convention indicators (error, not available), as `codec::indicators`.
    ind_err: Option<u64>,
    ind_na: Option<u64>,
    banded: bool,
    /// Every raw value of the value table.
    table: Vec<u64>,
}

impl Spec {
    fn raw_range(&self) -> (i64, i64) {
        let lo = ((self.min - self.offset) / self.factor).round() as i64;
        let hi = ((self.max - self.offset) / self.factor).round() as i64;
        (lo.min(hi), lo.max(hi))
    }

    fn ind_test(&self, ind: Option<u64>) -> Option<String> {
        let i = ind?;
        Some(if self.banded {
            let sh = self.len - 8;
            format!("(raw >> {sh}) == 0x{:X}", i >> sh)
        } else {
            format!("raw == 0x{i:X}")
        })
    }

    /// The expression computing `Sig` from the payload word `w`.
    fn decode_expr(&self) -> String {
        let m = mask(self.len);
        let mut b = String::new();
        let _ = write!(
            b,
            "{{\n            let raw = (w >> {}) & 0x{m:X};\n",
            self.start
        );
        let ors = |v: &[u64]| {
            v.iter()
                .map(|r| format!("raw == 0x{r:X}"))
                .collect::<Vec<_>>()
                .join(" || ")
        };
        if !self.named_na.is_empty() {
            let _ = writeln!(
                b,
                "            if {} {{ Sig::NotAvailable }} else",
                ors(&self.named_na)
            );
        }
        if !self.named_err.is_empty() {
            let _ = writeln!(
                b,
                "            if {} {{ Sig::Error }} else",
                ors(&self.named_err)
            );
        }
        let r = if self.signed {
            let sh = 64 - self.len;
            format!("((raw << {sh}) as i64) >> {sh}")
        } else {
            "raw as i64".to_string()
        };
        let (lo, hi) = self.raw_range();
        let _ = write!(
            b,
            "            {{\n                let r = {r};\n                if ({lo}..={hi}).contains(&r) {{ Sig::Value(r as f64 * {} + {}) }}",
            lit(self.factor),
            lit(self.offset)
        );
        if let Some(t) = self.ind_test(self.ind_na) {
            let _ = write!(b, " else if {t} {{ Sig::NotAvailable }}");
        }
        if let Some(t) = self.ind_test(self.ind_err) {
            let _ = write!(b, " else if {t} {{ Sig::Error }}");
        }
        let _ = write!(
            b,
            " else {{ Sig::Special(raw) }}\n            }}\n        }}"
        );
        b
    }

    /// Statements that put `sig` into the word `w` (or return the error the generic codec would).
    fn encode_stmts(&self, msg: &str, sig: &str, field: &str) -> String {
        let m = mask(self.len);
        let half = self.factor.abs() / 2.0;
        let (lo, hi) = self.raw_range();
        let na = self.ind_na.unwrap_or(m);
        let err = match self.ind_err {
            Some(e) => format!("0x{e:X}"),
            None => format!(
                "return Err(DbcError::UnknownSpecial {{ message: {msg:?}, signal: {sig:?}, raw: {} }})",
                m.saturating_sub(1)
            ),
        };
        let pow2 = self.factor != 0.0 && {
            let inv = 1.0 / self.factor;
            inv.is_normal() && self.factor.abs().log2().fract() == 0.0 && inv * self.factor == 1.0
        };
        // x / 2^k and x * 2^-k are the same correctly rounded number: fold the division only then.
        let scaled = if pow2 {
            format!("(v - {}) * {}", lit(self.offset), lit(1.0 / self.factor))
        } else {
            format!("(v - {}) / {}", lit(self.offset), lit(self.factor))
        };
        let special = if self.table.is_empty() {
            format!(
                "return Err(DbcError::UnknownSpecial {{ message: {msg:?}, signal: {sig:?}, raw }})"
            )
        } else {
            let list = self
                .table
                .iter()
                .map(|r| format!("0x{r:X}"))
                .collect::<Vec<_>>()
                .join(" | ");
            format!(
                "match raw {{ {list} if raw <= 0x{m:X} => raw, _ => return Err(DbcError::UnknownSpecial {{ message: {msg:?}, signal: {sig:?}, raw }}) }}"
            )
        };
        format!(
            r#"        let raw: u64 = match self.{field} {{
            Sig::Value(v) => {{
                if !v.is_finite() {{
                    return Err(DbcError::NotFinite {{ message: {msg:?}, signal: {sig:?}, value: v }});
                }}
                if v < {below} || v > {above} {{
                    return Err(DbcError::OutOfRange {{ message: {msg:?}, signal: {sig:?}, value: v, min: {min}, max: {max} }});
                }}
                (codec::round_half_away({scaled}).clamp({lo}, {hi}) as u64) & 0x{m:X}
            }}
            Sig::NotAvailable => 0x{na:X},
            Sig::Error => {err},
            Sig::Special(raw) => {special},
        }};
        w = (w & !(0x{m:X}u64 << {start})) | (raw << {start});
"#,
            below = lit(self.min - half),
            above = lit(self.max + half),
            min = lit(self.min),
            max = lit(self.max),
            start = self.start,
        )
    }
}

fn spec_of(s: &can_dbc::Signal, conv: &str, values: &[(u64, String)]) -> Spec {
    let len = s.size;
    let signed = s.value_type == ValueType::Signed;
    let named = |n: &str| {
        values
            .iter()
            .filter(|(_, d)| d == n)
            .map(|(r, _)| *r)
            .collect::<Vec<_>>()
    };
    let (named_na, named_err) = (named("NotAvailable"), named("Error"));
    let (ind_err, ind_na) = if !values.is_empty() {
        (named_err.first().copied(), named_na.first().copied())
    } else {
        match conv {
            "Plain" => (None, None),
            "Nmea2000" => {
                let max = if signed { mask(len - 1) } else { mask(len) };
                (Some(max - 1), Some(max))
            }
            _ => {
                if len >= 8 && len.is_multiple_of(8) {
                    (Some(0xFE << (len - 8)), Some(mask(len)))
                } else if len >= 2 {
                    (None, Some(mask(len)))
                } else {
                    (None, None)
                }
            }
        }
    };
    let banded = conv == "J1939" && values.is_empty() && len >= 8 && len.is_multiple_of(8);
    Spec {
        start: s.start_bit,
        len,
        signed,
        factor: s.factor,
        offset: s.offset,
        min: num(&s.min),
        max: num(&s.max),
        named_na,
        named_err,
        ind_err,
        ind_na,
        banded,
        table: values.iter().map(|(r, _)| *r).collect(),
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
        let mut specs = Vec::new();
        for s in &msg.signals {
            if s.start_bit + s.size > 64 || s.size == 0 {
                println!(
                    "cargo:error={}.{} (start {}, {} bits) does not fit a classic CAN payload",
                    msg.name, s.name, s.start_bit, s.size
                );
                std::process::exit(1);
            }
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
            let mut table: Vec<(u64, String)> = Vec::new();
            let (min, max) = (num(&s.min), num(&s.max));
            if let Some(vds) = dbc.value_descriptions_for_signal(msg.id, &s.name) {
                for vd in vds {
                    let _ = write!(values, "({}, {:?}), ", vd.id as u64, vd.description);
                    table.push((vd.id as u64, vd.description.clone()));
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
            specs.push((spec_of(s, conv, &table), s.name.clone()));
            field_names.push(fname);
        }
        let n = field_names.len();
        let enc_list = field_names
            .iter()
            .map(|f| format!("self.{f}"))
            .collect::<Vec<_>>()
            .join(", ");
        let ref_dec_list = field_names
            .iter()
            .enumerate()
            .map(|(i, f)| {
                format!("{f}: codec::decode_signal(&{konst}_DEF, &{konst}_DEF.signals[{i}], data)")
            })
            .collect::<Vec<_>>()
            .join(",\n            ");
        let dec_list = field_names
            .iter()
            .zip(specs.iter())
            .map(|(f, (sp, _))| format!("{f}: {}", sp.decode_expr()))
            .collect::<Vec<_>>()
            .join(",\n        ");
        let enc_body = field_names
            .iter()
            .zip(specs.iter())
            .map(|(f, (sp, sname))| sp.encode_stmts(&msg.name, sname, f))
            .collect::<String>();
        let sig_list = field_names
            .iter()
            .enumerate()
            .map(|(i, f)| format!("{f}: s[{i}]"))
            .collect::<Vec<_>>()
            .join(", ");
        let word = if msg.size >= 8 {
            "let w = u64::from_le_bytes([data[0], data[1], data[2], data[3], data[4], data[5], data[6], data[7]]);".to_string()
        } else {
            "let mut b = [0u8; 8];\n        b[..Self::LEN].copy_from_slice(data);\n        let w = u64::from_le_bytes(b);".to_string()
        };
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
    /// Encode to payload bytes (the first `LEN` are the frame's); unused bits are 1 (J1939-71).
    /// Specialised from tractor.dbc: constant shifts and masks on one little-endian word.
    #[inline]
    pub fn encode(&self) -> Result<[u8; 8], DbcError> {{
        let mut w = u64::MAX;
{enc_body}        Ok(w.to_le_bytes())
    }}

    /// The generic, table-driven encoder (`codec::encode_message`): the reference that `encode`
    /// is proven equal to.
    pub fn encode_reference(&self) -> Result<[u8; 8], DbcError> {{
        codec::encode_message(Self::DEF, &self.signals())
    }}

    /// The signals in DBC order.
    pub fn signals(&self) -> [Sig; {n}] {{
        [{enc_list}]
    }}

    /// The message from its signals in DBC order.
    pub fn from_signals(s: [Sig; {n}]) -> Self {{
        Self {{ {sig_list} }}
    }}

    /// Encode into a frame from `source` (and to `destination` for PDU1 PGNs).
    pub fn to_frame(&self, source: u8, destination: u8) -> Result<Frame, DbcError> {{
        let data = self.encode()?;
        Frame::extended(crate::j1939::with_addresses(Self::ID, source, destination), &data[..Self::LEN])
    }}

    /// Decode payload bytes; the length must be `LEN`.
    /// Specialised from tractor.dbc: one little-endian word, raw range and indicators as integers.
    #[inline]
    pub fn decode(data: &[u8]) -> Result<Self, DbcError> {{
        if data.len() != Self::LEN {{
            return Err(DbcError::WrongLength {{ message: Self::NAME, expected: Self::LEN, got: data.len() }});
        }}
        {word}
        Ok(Self {{
        {dec_list}
        }})
    }}

    /// The generic, table-driven decoder (`codec::decode_signal`): the reference that `decode`
    /// is proven equal to.
    pub fn decode_reference(data: &[u8]) -> Result<Self, DbcError> {{
        if data.len() != Self::LEN {{
            return Err(DbcError::WrongLength {{ message: Self::NAME, expected: Self::LEN, got: data.len() }});
        }}
        Ok(Self {{
            {ref_dec_list}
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
        names.push((ty, konst, n));
    }
    let _ = writeln!(
        out,
        "/// Every message of tractor.dbc.\npub static MESSAGES: &[&MessageDef] = &[{}];\n",
        names
            .iter()
            .map(|(_, k, _)| format!("&{k}_DEF"))
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(
        out,
        "/// Any typed message of tractor.dbc.\n#[derive(Debug, Clone, Copy, PartialEq)]\npub enum Message {{"
    );
    for (ty, _, _) in &names {
        let _ = writeln!(out, "    /// `{ty}`.\n    {ty}({ty}),");
    }
    let _ = writeln!(
        out,
        "}}\n\nimpl Message {{\n    /// Decode any frame of tractor.dbc by its PGN.\n    pub fn from_frame(frame: &Frame) -> Result<Self, DbcError> {{\n        if !frame.is_extended() {{ return Err(DbcError::NotExtended(frame.id())); }}\n        match crate::j1939::pgn_of(frame.id()) {{"
    );
    for (ty, _, _) in &names {
        let _ = writeln!(
            out,
            "            {ty}::PGN => Ok(Message::{ty}({ty}::from_frame(frame)?)),"
        );
    }
    let _ = writeln!(
        out,
        "            pgn => Err(DbcError::UnknownPgn {{ pgn, id: frame.id() }}),\n        }}\n    }}\n}}"
    );
    // Dispatch by definition to the specialised codec, for the equality tests and the benches.
    let _ = writeln!(
        out,
        "\n/// The specialised encoder of `def` on signals in DBC order (`None`: not a message of tractor.dbc or wrong count).\npub fn specialised_encode(def: &MessageDef, sigs: &[Sig]) -> Option<Result<[u8; 8], DbcError>> {{\n    match def.name {{"
    );
    for (ty, _, n) in &names {
        let _ = writeln!(
            out,
            "        {ty}::NAME => {{ let s: [Sig; {n}] = sigs.try_into().ok()?; Some({ty}::from_signals(s).encode()) }}"
        );
    }
    let _ = writeln!(
        out,
        "        _ => None,\n    }}\n}}\n\n/// The specialised decoder of `def`: signals in DBC order into `out` (`None`: not a message of tractor.dbc or `out` too short).\npub fn specialised_decode(def: &MessageDef, data: &[u8], out: &mut [Sig]) -> Option<Result<(), DbcError>> {{\n    match def.name {{"
    );
    for (ty, _, n) in &names {
        let _ = writeln!(
            out,
            "        {ty}::NAME => {{ let o = out.get_mut(..{n})?; Some({ty}::decode(data).map(|m| o.copy_from_slice(&m.signals()))) }}"
        );
    }
    let _ = writeln!(out, "        _ => None,\n    }}\n}}");
    let dest =
        PathBuf::from(std::env::var("OUT_DIR").unwrap_or_else(|_| ".".into())).join("messages.rs");
    if let Err(e) = std::fs::write(&dest, out) {
        println!("cargo:error=cannot write {}: {e}", dest.display());
        std::process::exit(1);
    }
}
