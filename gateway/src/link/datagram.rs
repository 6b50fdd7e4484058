//! One link datagram's text in a fixed buffer of [`MAX_DATAGRAM_LEN`] bytes: formatting,
//! signing and replying build it on the stack, so a control step with a datagram allocates
//! nothing (issue #15). Text that would not fit is not written; its length is kept, so the
//! caller reports [`LinkError::TooLong`] with the length the datagram would have had.

use std::fmt;
use std::ops::Deref;

use crate::link::{LinkError, MAX_DATAGRAM_LEN};

/// A datagram's text, at most [`MAX_DATAGRAM_LEN`] bytes, printable ASCII in practice.
#[derive(Clone)]
pub struct Datagram {
    len: usize,
    wanted: usize,
    bytes: [u8; MAX_DATAGRAM_LEN],
}

impl Datagram {
    /// An empty datagram.
    pub const fn new() -> Self {
        Self {
            len: 0,
            wanted: 0,
            bytes: [0; MAX_DATAGRAM_LEN],
        }
    }

    /// Append `s`; when it does not fit, nothing more is written and the datagram is over-long.
    pub fn push_str(&mut self, s: &str) {
        self.wanted = self.wanted.saturating_add(s.len());
        if self.wanted <= MAX_DATAGRAM_LEN {
            self.bytes[self.len..self.wanted].copy_from_slice(s.as_bytes());
            self.len = self.wanted;
        }
    }

    /// The text (whole `str` pieces only, so always UTF-8).
    pub fn as_str(&self) -> &str {
        std::str::from_utf8(&self.bytes[..self.len]).unwrap_or_default()
    }

    /// The bytes to send.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len]
    }

    /// The datagram, or [`LinkError::TooLong`] with the length everything asked for would
    /// have had.
    pub fn checked(self) -> Result<Self, LinkError> {
        if self.wanted > MAX_DATAGRAM_LEN {
            Err(LinkError::TooLong(self.wanted))
        } else {
            Ok(self)
        }
    }

    /// Whether everything written fitted.
    pub fn fits(&self) -> bool {
        self.wanted <= MAX_DATAGRAM_LEN
    }
}

impl Default for Datagram {
    fn default() -> Self {
        Self::new()
    }
}

impl fmt::Write for Datagram {
    fn write_str(&mut self, s: &str) -> fmt::Result {
        self.push_str(s);
        Ok(())
    }
}

impl Deref for Datagram {
    type Target = str;
    fn deref(&self) -> &str {
        self.as_str()
    }
}

impl AsRef<[u8]> for Datagram {
    fn as_ref(&self) -> &[u8] {
        self.as_bytes()
    }
}

impl fmt::Debug for Datagram {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Datagram({:?})", self.as_str())
    }
}

impl fmt::Display for Datagram {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl PartialEq for Datagram {
    fn eq(&self, other: &Self) -> bool {
        self.as_bytes() == other.as_bytes() && self.wanted == other.wanted
    }
}

impl Eq for Datagram {}

impl PartialEq<str> for Datagram {
    fn eq(&self, other: &str) -> bool {
        self.as_str() == other
    }
}

impl PartialEq<&str> for Datagram {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

impl PartialEq<Datagram> for &str {
    fn eq(&self, other: &Datagram) -> bool {
        *self == other.as_str()
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;
    use std::fmt::Write;

    #[test]
    fn text_up_to_256_bytes_is_kept_and_longer_text_is_too_long_with_its_length() {
        let mut d = Datagram::new();
        write!(d, "CS,{:.3}", 1.5).unwrap();
        assert_eq!(d, "CS,1.500");
        assert_eq!(d.as_bytes(), b"CS,1.500");
        let mut full = Datagram::new();
        full.push_str(&"a".repeat(MAX_DATAGRAM_LEN));
        assert!(full.fits());
        assert_eq!(full.clone().checked().unwrap().len(), MAX_DATAGRAM_LEN);
        full.push_str("bc");
        assert!(!full.fits());
        // Nothing of the piece that did not fit was written.
        assert_eq!(full.len(), MAX_DATAGRAM_LEN);
        assert!(matches!(
            full.checked(),
            Err(LinkError::TooLong(n)) if n == MAX_DATAGRAM_LEN + 2
        ));
    }

    #[test]
    fn a_piece_that_does_not_fit_is_dropped_whole_so_the_text_stays_utf8() {
        let mut d = Datagram::new();
        d.push_str(&"x".repeat(MAX_DATAGRAM_LEN - 1));
        d.push_str("éé");
        assert_eq!(d.len(), MAX_DATAGRAM_LEN - 1);
        assert!(d.as_str().bytes().all(|b| b == b'x'));
    }
}
