//! A classic CAN frame, independent of any driver.

use crate::error::DbcError;

/// A classic CAN 2.0 data frame (at most 8 bytes), 11-bit or 29-bit identifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Frame {
    id: u32,
    extended: bool,
    len: u8,
    data: [u8; 8],
}

impl Frame {
    /// A 29-bit (J1939) frame.
    pub fn extended(id: u32, data: &[u8]) -> Result<Self, DbcError> {
        if id > 0x1FFF_FFFF {
            return Err(DbcError::BadIdentifier { id, bits: 29 });
        }
        Self::build(id, true, data)
    }

    /// An 11-bit frame.
    pub fn standard(id: u32, data: &[u8]) -> Result<Self, DbcError> {
        if id > 0x7FF {
            return Err(DbcError::BadIdentifier { id, bits: 11 });
        }
        Self::build(id, false, data)
    }

    fn build(id: u32, extended: bool, data: &[u8]) -> Result<Self, DbcError> {
        if data.len() > 8 {
            return Err(DbcError::TooLong(data.len()));
        }
        let mut d = [0u8; 8];
        d[..data.len()].copy_from_slice(data);
        Ok(Self {
            id,
            extended,
            len: data.len() as u8,
            data: d,
        })
    }

    /// The identifier (without any flag bits).
    pub fn id(&self) -> u32 {
        self.id
    }

    /// Whether the identifier is 29 bits.
    pub fn is_extended(&self) -> bool {
        self.extended
    }

    /// The data bytes.
    pub fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
    }

    /// Data length.
    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// True for a frame without data.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limits() {
        assert!(Frame::extended(0x1FFF_FFFF, &[0; 8]).is_ok());
        assert_eq!(
            Frame::extended(0x2000_0000, &[]),
            Err(DbcError::BadIdentifier {
                id: 0x2000_0000,
                bits: 29
            })
        );
        assert_eq!(
            Frame::standard(0x800, &[]).err(),
            Some(DbcError::BadIdentifier {
                id: 0x800,
                bits: 11
            })
        );
        assert_eq!(Frame::extended(1, &[0; 9]), Err(DbcError::TooLong(9)));
        let f = Frame::extended(0x0CF00400, &[1, 2, 3]).unwrap();
        assert_eq!(f.data(), &[1, 2, 3]);
        assert_eq!(f.len(), 3);
    }
}
