//! Bit packing and scaling for the generated messages and the generic decoder.
//!
//! Encoding rounds to the nearest raw step (never truncates or wraps) and rejects
//! out-of-range or non-finite values. Unused bits are sent as 1 (J1939-71).

use crate::error::DbcError;
use crate::signal::{Convention, MessageDef, Sig, SignalDef};

fn mask(len: u8) -> u64 {
    if len >= 64 {
        u64::MAX
    } else {
        (1u64 << len) - 1
    }
}

/// Read `len` bits from little-endian bit position `start`.
pub fn read_bits(data: &[u8], start: u8, len: u8) -> u64 {
    let mut v: u64 = 0;
    for i in 0..len {
        let bit = usize::from(start) + usize::from(i);
        let byte = data.get(bit / 8).copied().unwrap_or(0);
        if (byte >> (bit % 8)) & 1 == 1 {
            v |= 1 << i;
        }
    }
    v
}

/// Write `len` bits of `v` at little-endian bit position `start`.
pub fn write_bits(data: &mut [u8], start: u8, len: u8, v: u64) {
    for i in 0..len {
        let bit = usize::from(start) + usize::from(i);
        if let Some(byte) = data.get_mut(bit / 8) {
            if (v >> i) & 1 == 1 {
                *byte |= 1 << (bit % 8);
            } else {
                *byte &= !(1 << (bit % 8));
            }
        }
    }
}

/// Indicator raw values (error, not available) of a signal under a convention.
fn indicators(def: &SignalDef, conv: Convention) -> (Option<u64>, Option<u64>) {
    let named = |n: &str| {
        def.values
            .iter()
            .find(|(_, name)| *name == n)
            .map(|(r, _)| *r)
    };
    let (e, na) = (named("Error"), named("NotAvailable"));
    if !def.values.is_empty() {
        // A value table governs the signal: only its named indicators count.
        return (e, na);
    }
    match conv {
        Convention::Plain => (None, None),
        Convention::Nmea2000 => {
            let max = if def.signed {
                mask(def.len - 1)
            } else {
                mask(def.len)
            };
            (Some(max - 1), Some(max))
        }
        Convention::J1939 => {
            if def.len >= 8 && def.len.is_multiple_of(8) {
                // J1939-71: top byte 0xFE = error indicator, 0xFF = not available.
                (Some(0xFE << (def.len - 8)), Some(mask(def.len)))
            } else if def.len >= 2 {
                (None, Some(mask(def.len)))
            } else {
                (None, None)
            }
        }
    }
}

/// Round half away from zero to an integer, as `f64::round` then `as i64` (saturating), without
/// the libm call that `round` is on baseline x86-64: truncate (one `cvttsd2si`), then compare the
/// fraction, which `x - trunc(x)` gives exactly (Sterbenz) for |x| < 2^52 and is 0 beyond.
#[inline]
pub fn round_half_away(x: f64) -> i64 {
    let t = x as i64;
    let frac = x - t as f64;
    if frac >= 0.5 {
        t.saturating_add(1)
    } else if frac <= -0.5 {
        t.saturating_sub(1)
    } else {
        t
    }
}

fn raw_range(def: &SignalDef) -> (i64, i64) {
    let lo = ((def.min - def.offset) / def.factor).round() as i64;
    let hi = ((def.max - def.offset) / def.factor).round() as i64;
    (lo.min(hi), lo.max(hi))
}

fn to_signed(raw: u64, len: u8) -> i64 {
    if len < 64 && raw & (1 << (len - 1)) != 0 {
        (raw as i64) - (1i64 << len)
    } else {
        raw as i64
    }
}

/// Decode one signal. Order: an indicator named in the signal's value table; a raw value inside
/// the declared range is a value; then the convention's indicators; anything else is `Special`.
pub fn decode_signal(msg: &MessageDef, def: &SignalDef, data: &[u8]) -> Sig {
    let raw = read_bits(data, def.start, def.len);
    let named = |n: &str| def.values.iter().any(|(r, name)| *r == raw && *name == n);
    if named("NotAvailable") {
        return Sig::NotAvailable;
    }
    if named("Error") {
        return Sig::Error;
    }
    let r = if def.signed {
        to_signed(raw, def.len)
    } else {
        raw as i64
    };
    let (lo, hi) = raw_range(def);
    if (lo..=hi).contains(&r) {
        return Sig::Value(r as f64 * def.factor + def.offset);
    }
    let (err, na) = indicators(def, msg.convention);
    let banded = msg.convention == Convention::J1939
        && def.values.is_empty()
        && def.len >= 8
        && def.len.is_multiple_of(8);
    let matches = |ind: Option<u64>| -> bool {
        match ind {
            None => false,
            // J1939-71: the whole top-byte band is the indicator.
            Some(i) if banded => (raw >> (def.len - 8)) == (i >> (def.len - 8)),
            Some(i) => raw == i,
        }
    };
    if matches(na) {
        Sig::NotAvailable
    } else if matches(err) {
        Sig::Error
    } else {
        Sig::Special(raw)
    }
}

/// Encode one signal into `data`.
pub fn encode_signal(
    msg: &MessageDef,
    def: &SignalDef,
    sig: Sig,
    data: &mut [u8],
) -> Result<(), DbcError> {
    let (err, na) = indicators(def, msg.convention);
    let raw: u64 = match sig {
        Sig::Value(v) => {
            if !v.is_finite() {
                return Err(DbcError::NotFinite {
                    message: msg.name,
                    signal: def.name,
                    value: v,
                });
            }
            let half = def.factor.abs() / 2.0;
            if v < def.min - half || v > def.max + half {
                return Err(DbcError::OutOfRange {
                    message: msg.name,
                    signal: def.name,
                    value: v,
                    min: def.min,
                    max: def.max,
                });
            }
            let (lo, hi) = raw_range(def);
            let r = ((v - def.offset) / def.factor).round() as i64;
            let r = r.clamp(lo, hi);
            (r as u64) & mask(def.len)
        }
        Sig::NotAvailable => na.unwrap_or(mask(def.len)),
        Sig::Error => match err {
            Some(e) => e,
            None => {
                return Err(DbcError::UnknownSpecial {
                    message: msg.name,
                    signal: def.name,
                    raw: mask(def.len).saturating_sub(1),
                });
            }
        },
        Sig::Special(raw) => {
            if def.value_name(raw).is_none() || raw > mask(def.len) {
                return Err(DbcError::UnknownSpecial {
                    message: msg.name,
                    signal: def.name,
                    raw,
                });
            }
            raw
        }
    };
    write_bits(data, def.start, def.len, raw);
    Ok(())
}

/// Encode all signals of `msg` (in DBC order) into a payload; unused bits are 1.
pub fn encode_message(msg: &MessageDef, sigs: &[Sig]) -> Result<[u8; 8], DbcError> {
    let mut data = [0xFFu8; 8];
    for (def, sig) in msg.signals.iter().zip(sigs.iter()) {
        encode_signal(msg, def, *sig, &mut data)?;
    }
    Ok(data)
}

/// Check length and PGN of a frame against a message definition.
pub fn check_frame(msg: &MessageDef, id: u32, extended: bool, len: usize) -> Result<(), DbcError> {
    if !extended {
        return Err(DbcError::NotExtended(id));
    }
    let pgn = crate::j1939::pgn_of(id);
    if pgn != msg.pgn {
        return Err(DbcError::WrongIdentifier {
            message: msg.name,
            id,
            got: pgn,
            expected: msg.pgn,
        });
    }
    if len != msg.len {
        return Err(DbcError::WrongLength {
            message: msg.name,
            expected: msg.len,
            got: len,
        });
    }
    Ok(())
}
