//! J1939-21 identifier layout: priority, (E)DP, PF, PS (destination or group extension), SA.

use crate::error::DbcError;

/// Global destination address.
pub const GLOBAL: u8 = 0xFF;
/// The null address, used by an ECU that cannot claim one (J1939-81).
pub const NULL_ADDRESS: u8 = 0xFE;

/// PGN 60928 Address Claimed.
pub const PGN_ADDRESS_CLAIMED: u32 = 0xEE00;
/// PGN 59904 Request.
pub const PGN_REQUEST: u32 = 0xEA00;

/// A decoded 29-bit J1939 identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct J1939Id {
    /// Priority 0 (highest) to 7.
    pub priority: u8,
    /// Parameter group number (18 bits: EDP, DP, PF and, for PDU2, PS).
    pub pgn: u32,
    /// Source address.
    pub source: u8,
    /// Destination address for PDU1 (PF < 240); `None` for PDU2 broadcasts.
    pub destination: Option<u8>,
}

impl J1939Id {
    /// Split a raw 29-bit identifier.
    pub fn from_raw(id: u32) -> Self {
        let priority = ((id >> 26) & 0x7) as u8;
        let pf = (id >> 16) & 0xFF;
        let ps = ((id >> 8) & 0xFF) as u8;
        let dp = (id >> 24) & 0x3;
        let source = (id & 0xFF) as u8;
        if pf < 240 {
            Self {
                priority,
                pgn: (dp << 16) | (pf << 8),
                source,
                destination: Some(ps),
            }
        } else {
            Self {
                priority,
                pgn: (dp << 16) | (pf << 8) | u32::from(ps),
                source,
                destination: None,
            }
        }
    }

    /// Assemble the raw identifier. PDU1 PGNs need a destination (global if `None`).
    pub fn to_raw(&self) -> Result<u32, DbcError> {
        if self.priority > 7 {
            return Err(DbcError::BadJ1939Field {
                field: "priority",
                value: u32::from(self.priority),
            });
        }
        if self.pgn > 0x3FFFF {
            return Err(DbcError::BadJ1939Field {
                field: "pgn",
                value: self.pgn,
            });
        }
        let pf = (self.pgn >> 8) & 0xFF;
        let low = if pf < 240 {
            if self.pgn & 0xFF != 0 {
                return Err(DbcError::BadJ1939Field {
                    field: "pdu1 pgn low byte",
                    value: self.pgn & 0xFF,
                });
            }
            u32::from(self.destination.unwrap_or(GLOBAL))
        } else {
            self.pgn & 0xFF
        };
        Ok((u32::from(self.priority) << 26)
            | ((self.pgn & 0x3FF00) << 8)
            | (low << 8)
            | u32::from(self.source))
    }
}

/// The PGN carried by a raw 29-bit identifier.
pub fn pgn_of(id: u32) -> u32 {
    J1939Id::from_raw(id).pgn
}

/// The source address of a raw identifier.
pub fn source_of(id: u32) -> u8 {
    (id & 0xFF) as u8
}

/// True when the PGN's PDU format is PDU1 (destination-specific, PF < 240).
pub fn is_pdu1(pgn: u32) -> bool {
    ((pgn >> 8) & 0xFF) < 240
}

/// Replace source (and, for PDU1, destination) address in a raw identifier.
pub fn with_addresses(id: u32, source: u8, destination: u8) -> u32 {
    let mut j = J1939Id::from_raw(id);
    j.source = source;
    if j.destination.is_some() {
        j.destination = Some(destination);
    }
    // from_raw always yields a valid priority and 18-bit PGN, so to_raw cannot fail here.
    j.to_raw().unwrap_or(id)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_identifiers() {
        let tsc1 = J1939Id::from_raw(0x0C00_0080);
        assert_eq!(tsc1.priority, 3);
        assert_eq!(tsc1.pgn, 0);
        assert_eq!(tsc1.destination, Some(0x00));
        assert_eq!(tsc1.source, 0x80);
        let eec1 = J1939Id::from_raw(0x0CF0_0400);
        assert_eq!((eec1.pgn, eec1.destination, eec1.source), (61444, None, 0));
        let tc1 = J1939Id::from_raw(0x0C01_0380);
        assert_eq!((tc1.pgn, tc1.destination), (256, Some(3)));
        let pos = J1939Id::from_raw(0x09F8_011C);
        assert_eq!((pos.priority, pos.pgn), (2, 129025));
        assert_eq!(pgn_of(0x09F1_121C), 127250);
        assert_eq!(pgn_of(0x18EE_FF80), PGN_ADDRESS_CLAIMED);
        assert_eq!(pgn_of(0x0CAD_1380), 44288);
        assert_eq!(pgn_of(0x0CAC_FF13), 44032);
    }

    #[test]
    fn round_trip_and_readdressing() {
        for id in [
            0x0C00_0080u32,
            0x0CF0_0400,
            0x18EA_FFFE,
            0x09F8_021C,
            0x1CFF_F0F9,
        ] {
            assert_eq!(J1939Id::from_raw(id).to_raw(), Ok(id));
        }
        assert_eq!(with_addresses(0x0C00_0080, 0x81, 0x00), 0x0C00_0081);
        assert_eq!(with_addresses(0x0CF0_0400, 0x05, 0x00), 0x0CF0_0405);
        assert!(is_pdu1(0xEA00));
        assert!(!is_pdu1(0xFE48));
        let bad = J1939Id {
            priority: 8,
            pgn: 0,
            source: 0,
            destination: None,
        };
        assert!(bad.to_raw().is_err());
    }
}
