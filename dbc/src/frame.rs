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

/// The `embedded-hal` CAN frame trait, so `dbc::Frame` goes straight into any driver that takes
/// an `embedded_can::Frame` (bxCAN, MCP2515, ESP32 TWAI, socketcan). Classic data frames only:
/// [`embedded_can::Frame::new_remote`] gives `None`.
impl embedded_can::Frame for Frame {
    fn new(id: impl Into<embedded_can::Id>, data: &[u8]) -> Option<Self> {
        match id.into() {
            embedded_can::Id::Standard(s) => Frame::standard(u32::from(s.as_raw()), data).ok(),
            embedded_can::Id::Extended(e) => Frame::extended(e.as_raw(), data).ok(),
        }
    }

    fn new_remote(_id: impl Into<embedded_can::Id>, _dlc: usize) -> Option<Self> {
        None
    }

    fn is_extended(&self) -> bool {
        self.extended
    }

    fn is_remote_frame(&self) -> bool {
        false
    }

    fn id(&self) -> embedded_can::Id {
        let id = if self.extended {
            embedded_can::ExtendedId::new(self.id).map(embedded_can::Id::Extended)
        } else {
            u16::try_from(self.id)
                .ok()
                .and_then(embedded_can::StandardId::new)
                .map(embedded_can::Id::Standard)
        };
        // The constructors range-check the identifier, so the conversion cannot fail.
        id.unwrap_or(embedded_can::Id::Standard(embedded_can::StandardId::ZERO))
    }

    fn dlc(&self) -> usize {
        usize::from(self.len)
    }

    fn data(&self) -> &[u8] {
        &self.data[..usize::from(self.len)]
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

    #[test]
    fn embedded_can_frame() {
        use embedded_can::{ExtendedId, Frame as _, Id, StandardId};
        let eid = ExtendedId::new(0x0CF0_0400).unwrap();
        let f = <Frame as embedded_can::Frame>::new(eid, &[1, 2, 3]).unwrap();
        assert_eq!(f, Frame::extended(0x0CF0_0400, &[1, 2, 3]).unwrap());
        assert_eq!(embedded_can::Frame::id(&f), Id::Extended(eid));
        assert_eq!(
            (f.dlc(), f.is_remote_frame(), f.is_data_frame()),
            (3, false, true)
        );
        let sid = StandardId::new(0x7FF).unwrap();
        let s = <Frame as embedded_can::Frame>::new(sid, &[]).unwrap();
        assert_eq!(embedded_can::Frame::id(&s), Id::Standard(sid));
        assert!(!embedded_can::Frame::is_extended(&s));
        assert!(<Frame as embedded_can::Frame>::new(sid, &[0; 9]).is_none());
        assert!(<Frame as embedded_can::Frame>::new_remote(sid, 2).is_none());
    }
}
