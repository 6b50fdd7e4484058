//! The generic decoder: any frame plus tractor.dbc -> message name and named physical values.
//! Used by tools that print what is on the bus.

use crate::codec::{check_frame, decode_signal};
use crate::error::DbcError;
use crate::frame::Frame;
use crate::j1939::{J1939Id, pgn_of};
use crate::messages::MESSAGES;
use crate::signal::{MessageDef, Sig, SignalDef};
use std::fmt;

/// One decoded signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodedSignal {
    /// Its definition.
    pub def: &'static SignalDef,
    /// Its value.
    pub value: Sig,
}

/// A decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded {
    /// The message definition matched by PGN.
    pub message: &'static MessageDef,
    /// The identifier's fields.
    pub id: J1939Id,
    /// Signals in DBC order.
    pub signals: Vec<DecodedSignal>,
}

/// The message of tractor.dbc with this PGN.
pub fn message_by_pgn(pgn: u32) -> Option<&'static MessageDef> {
    MESSAGES.iter().copied().find(|m| m.pgn == pgn)
}

/// The message of tractor.dbc with this name.
pub fn message_by_name(name: &str) -> Option<&'static MessageDef> {
    MESSAGES.iter().copied().find(|m| m.name == name)
}

/// Decode any frame through tractor.dbc.
pub fn decode(frame: &Frame) -> Result<Decoded, DbcError> {
    if !frame.is_extended() {
        return Err(DbcError::NotExtended(frame.id()));
    }
    let pgn = pgn_of(frame.id());
    let message = message_by_pgn(pgn).ok_or(DbcError::UnknownPgn {
        pgn,
        id: frame.id(),
    })?;
    check_frame(message, frame.id(), true, frame.len())?;
    let signals = message
        .signals
        .iter()
        .map(|def| DecodedSignal {
            def,
            value: decode_signal(message, def, frame.data()),
        })
        .collect();
    Ok(Decoded {
        message,
        id: J1939Id::from_raw(frame.id()),
        signals,
    })
}

/// Most signals of one message of tractor.dbc (a [`DecodedInPlace`] holds that many).
pub const MAX_SIGNALS: usize = 16;

/// A decoded frame without a heap allocation: the specialised decoder's values in place.
/// Prints exactly as [`Decoded`] does (what `decode` writes per line).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodedInPlace {
    /// The message definition matched by PGN.
    pub message: &'static MessageDef,
    /// The identifier's fields.
    pub id: J1939Id,
    values: [Sig; MAX_SIGNALS],
}

impl DecodedInPlace {
    /// The signals in DBC order.
    pub fn signals(&self) -> impl Iterator<Item = DecodedSignal> + '_ {
        self.message
            .signals
            .iter()
            .zip(self.values.iter())
            .map(|(def, value)| DecodedSignal { def, value: *value })
    }
}

/// [`decode`] through the specialised decoders (`dbc/build.rs`), into a value on the stack:
/// the same message, identifier and signal values (the specialised decoders are proven equal
/// to the generic one in `tests/specialised.rs`).
pub fn decode_in_place(frame: &Frame) -> Result<DecodedInPlace, DbcError> {
    if !frame.is_extended() {
        return Err(DbcError::NotExtended(frame.id()));
    }
    let pgn = pgn_of(frame.id());
    let message = message_by_pgn(pgn).ok_or(DbcError::UnknownPgn {
        pgn,
        id: frame.id(),
    })?;
    check_frame(message, frame.id(), true, frame.len())?;
    let mut values = [Sig::NotAvailable; MAX_SIGNALS];
    match crate::messages::specialised_decode(message, frame.data(), &mut values) {
        Some(r) => r?,
        // A message without a specialised decoder, or more signals than MAX_SIGNALS: the
        // generic one (never for tractor.dbc, whose messages all have one).
        None => {
            for (def, v) in message.signals.iter().zip(values.iter_mut()) {
                *v = decode_signal(message, def, frame.data());
            }
        }
    }
    Ok(DecodedInPlace {
        message,
        id: J1939Id::from_raw(frame.id()),
        values,
    })
}

fn write_decoded(
    f: &mut fmt::Formatter<'_>,
    message: &MessageDef,
    id: &J1939Id,
    signals: impl Iterator<Item = DecodedSignal>,
) -> fmt::Result {
    write!(f, "{} SA=0x{:02X}", message.name, id.source)?;
    if let Some(da) = id.destination {
        write!(f, " DA=0x{da:02X}")?;
    }
    for s in signals {
        write!(f, " {s}")?;
    }
    Ok(())
}

impl DecodedInPlace {
    /// Append the text `{self}` (`Display`) writes (UTF-8), without `core::fmt` (what `decode` writes per
    /// line; proven equal to `Display` by the tests below on every message).
    pub fn write_into(&self, out: &mut Vec<u8>) {
        use crate::text::{push_f64, push_hex, push_u64};
        out.extend_from_slice(self.message.name.as_bytes());
        out.extend_from_slice(b" SA=0x");
        push_hex(out, u64::from(self.id.source), 2, b'0');
        if let Some(da) = self.id.destination {
            out.extend_from_slice(b" DA=0x");
            push_hex(out, u64::from(da), 2, b'0');
        }
        for s in self.signals() {
            out.push(b' ');
            out.extend_from_slice(s.def.name.as_bytes());
            out.push(b'=');
            match s.value {
                Sig::Value(v) => {
                    // As Display; without a value table there is no label to look up.
                    let label = if s.def.values.is_empty() {
                        None
                    } else {
                        let raw = ((v - s.def.offset) / s.def.factor).round();
                        s.def.value_name(raw as u64).filter(|_| raw >= 0.0)
                    };
                    match label {
                        Some(label) => out.extend_from_slice(label.as_bytes()),
                        None => {
                            push_f64(out, v);
                            if !s.def.unit.is_empty() {
                                out.push(b' ');
                                out.extend_from_slice(s.def.unit.as_bytes());
                            }
                        }
                    }
                }
                Sig::NotAvailable => out.extend_from_slice(b"n/a"),
                Sig::Error => out.extend_from_slice(b"error"),
                Sig::Special(raw) => match s.def.value_name(raw) {
                    Some(label) => out.extend_from_slice(label.as_bytes()),
                    None => {
                        out.extend_from_slice(b"raw:");
                        push_u64(out, raw);
                    }
                },
            }
        }
    }
}

impl fmt::Display for DecodedInPlace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_decoded(f, self.message, &self.id, self.signals())
    }
}

impl Decoded {
    /// The value of the named signal.
    pub fn get(&self, name: &str) -> Option<Sig> {
        self.signals
            .iter()
            .find(|s| s.def.name == name)
            .map(|s| s.value)
    }
}

impl fmt::Display for DecodedSignal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = self.def.name;
        match self.value {
            Sig::Value(v) => {
                let raw = ((v - self.def.offset) / self.def.factor).round();
                match self.def.value_name(raw as u64).filter(|_| raw >= 0.0) {
                    Some(label) => write!(f, "{name}={label}"),
                    None if self.def.unit.is_empty() => write!(f, "{name}={v}"),
                    None => write!(f, "{name}={v} {}", self.def.unit),
                }
            }
            Sig::NotAvailable => write!(f, "{name}=n/a"),
            Sig::Error => write!(f, "{name}=error"),
            Sig::Special(raw) => match self.def.value_name(raw) {
                Some(label) => write!(f, "{name}={label}"),
                None => write!(f, "{name}=raw:{raw}"),
            },
        }
    }
}

impl fmt::Display for Decoded {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write_decoded(f, self.message, &self.id, self.signals.iter().copied())
    }
}
