//! TSC1 message counter (SPN 4206) and checksum (SPN 4207), J1939-71.
//!
//! Sources disagree on the checksum width; we implement the SAE Digital Annex formula, a 3-bit
//! result carried in the 4-bit field, with the counter counting 0..7:
//! `cs = byte1 + .. + byte7 + counter + id0 + id1 + id2 + id3`,
//! `checksum = (((cs >> 6) & 3) + (cs >> 3) + cs) & 7`.

/// The checksum of a TSC1 with identifier `id`, data bytes 1..7 and `counter` (0..7).
pub fn checksum(id: u32, bytes_1_to_7: &[u8], counter: u8) -> u8 {
    let mut cs: u32 = bytes_1_to_7.iter().take(7).map(|&b| u32::from(b)).sum();
    cs += u32::from(counter & 0x0F);
    cs += id.to_le_bytes().iter().map(|&b| u32::from(b)).sum::<u32>();
    ((((cs >> 6) & 0x03) + (cs >> 3) + cs) & 0x07) as u8
}

/// The next counter value after `c`: 0..7, then wraps.
pub fn next_counter(c: u8) -> u8 {
    (c + 1) & 0x07
}

/// Check byte 8 of a received TSC1. Returns the counter when the checksum matches.
pub fn verify(id: u32, data: &[u8]) -> Result<u8, crate::DbcError> {
    if data.len() != 8 {
        return Err(crate::DbcError::WrongLength {
            message: "TSC1",
            expected: 8,
            got: data.len(),
        });
    }
    let counter = data[7] & 0x0F;
    let got = data[7] >> 4;
    let expected = checksum(id, &data[..7], counter);
    if got == expected && counter <= 7 {
        Ok(counter)
    } else {
        Err(crate::DbcError::BadChecksum { got, expected })
    }
}

/// Encode a TSC1 from `source` to `destination` with `counter` (0..7) and its checksum.
pub fn sealed_frame(
    msg: &crate::messages::Tsc1,
    source: u8,
    destination: u8,
    counter: u8,
) -> Result<crate::Frame, crate::DbcError> {
    let mut m = *msg;
    m.msg_counter = crate::Sig::Value(f64::from(counter & 0x07));
    m.msg_checksum = crate::Sig::Value(0.0);
    let id = crate::j1939::with_addresses(crate::messages::Tsc1::ID, source, destination);
    let mut data = m.encode()?;
    let cs = checksum(id, &data[..7], counter & 0x07);
    data[7] = (cs << 4) | (counter & 0x07);
    crate::Frame::extended(id, &data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed() {
        // Id 0x0C000080: bytes 80 00 00 0C sum to 140. Data 01 80 3E FF FF FF FF sum to 1211.
        // Counter 3: cs = 1211 + 3 + 140 = 1354. ((1354>>6)&3) = 1, 1354>>3 = 169, 1 + 169 + 1354 = 1524, &7 = 4.
        let data = [0x01, 0x80, 0x3E, 0xFF, 0xFF, 0xFF, 0xFF];
        assert_eq!(checksum(0x0C00_0080, &data, 3), 4);
        let mut full = data.to_vec();
        full.push((4 << 4) | 3);
        assert_eq!(verify(0x0C00_0080, &full), Ok(3));
        full[7] = (2 << 4) | 3;
        assert!(verify(0x0C00_0080, &full).is_err());
        assert_eq!(next_counter(7), 0);
        assert_eq!(next_counter(3), 4);
    }
}
