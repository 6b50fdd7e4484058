//! Signal definitions (from tractor.dbc) and the value a signal carries.

/// What a received signal holds: a physical value, or one of J1939's / NMEA 2000's indicators.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Sig {
    /// A physical value in the signal's unit.
    Value(f64),
    /// "Not available" (J1939: all ones; NMEA 2000: the largest raw value).
    NotAvailable,
    /// "Error" (J1939: 0xFE.. band or 0b10 for 2-bit states; NMEA 2000: largest raw value - 1).
    Error,
    /// A raw code outside the physical range that the signal's value table names
    /// (a parameter-specific indicator such as TC1's "park" or "hold").
    Special(u64),
}

impl Sig {
    /// The physical value, if there is one.
    pub fn value(self) -> Option<f64> {
        match self {
            Sig::Value(v) => Some(v),
            _ => None,
        }
    }

    /// The physical value or `default`.
    pub fn value_or(self, default: f64) -> f64 {
        self.value().unwrap_or(default)
    }
}

/// How a message marks "error" and "not available".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Convention {
    /// SAE J1939-71 ranges.
    J1939,
    /// NMEA 2000: the largest raw values are indicators.
    Nmea2000,
    /// Every raw value is a value (NAME fields, requests, test-bench messages).
    Plain,
}

/// One signal of tractor.dbc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SignalDef {
    /// Signal name as in the DBC.
    pub name: &'static str,
    /// Start bit (little-endian, `@1`).
    pub start: u8,
    /// Width in bits.
    pub len: u8,
    /// Two's-complement signed.
    pub signed: bool,
    /// Scale.
    pub factor: f64,
    /// Offset.
    pub offset: f64,
    /// Declared physical minimum.
    pub min: f64,
    /// Declared physical maximum.
    pub max: f64,
    /// Unit.
    pub unit: &'static str,
    /// J1939 SPN, 0 where none.
    pub spn: u32,
    /// Value table (raw, name).
    pub values: &'static [(u64, &'static str)],
}

/// One message of tractor.dbc.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MessageDef {
    /// Message name.
    pub name: &'static str,
    /// Default 29-bit identifier (default source and destination addresses).
    pub id: u32,
    /// Parameter group number.
    pub pgn: u32,
    /// Data length.
    pub len: usize,
    /// Transmission period in ms (0 = on request / event).
    pub cycle_ms: u32,
    /// Receiver stale timeout in ms (0 = none).
    pub stale_ms: u32,
    /// Indicator convention.
    pub convention: Convention,
    /// Sending node.
    pub sender: &'static str,
    /// Signals in DBC order.
    pub signals: &'static [SignalDef],
}

impl SignalDef {
    /// Name of `raw` in the value table.
    pub fn value_name(&self, raw: u64) -> Option<&'static str> {
        self.values.iter().find(|(r, _)| *r == raw).map(|(_, n)| *n)
    }
}
