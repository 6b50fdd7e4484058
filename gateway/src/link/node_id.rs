//! The id of a vehicle on the link: a master or a slave, `[A-Za-z0-9_-]{1,16}`, the same
//! alphabet as the envelope's sender. Fixed-size and `Copy`, so messages that carry one stay
//! plain values.

use std::fmt;

use crate::link::LinkError;

/// Longest id, bytes.
pub const MAX_NODE_ID_LEN: usize = 16;

/// A vehicle id (`[A-Za-z0-9_-]{1,16}`).
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId {
    len: u8,
    bytes: [u8; MAX_NODE_ID_LEN],
}

impl NodeId {
    /// The id `text`, or [`LinkError::BadSender`] outside `[A-Za-z0-9_-]{1,16}`.
    pub fn new(text: &str) -> Result<Self, LinkError> {
        let ok = !text.is_empty()
            && text.len() <= MAX_NODE_ID_LEN
            && text
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if !ok {
            return Err(LinkError::BadSender(text.chars().take(32).collect()));
        }
        let mut bytes = [0u8; MAX_NODE_ID_LEN];
        bytes[..text.len()].copy_from_slice(text.as_bytes());
        Ok(Self {
            len: text.len() as u8,
            bytes,
        })
    }

    /// The id as text.
    pub fn as_str(&self) -> &str {
        // Only ASCII bytes are ever stored (checked in `new`).
        std::str::from_utf8(&self.bytes[..usize::from(self.len)]).unwrap_or_default()
    }
}

impl fmt::Debug for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "NodeId({:?})", self.as_str())
    }
}

impl fmt::Display for NodeId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl PartialEq<str> for NodeId {
    fn eq(&self, other: &str) -> bool {
        self.as_str() == other
    }
}

impl PartialEq<&str> for NodeId {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests may unwrap
mod tests {
    use super::*;

    #[test]
    fn accepts_the_sender_alphabet_and_rejects_the_rest() {
        for ok in ["slave1", "a", "A-b_9", "sixteen_chars_16"] {
            assert_eq!(NodeId::new(ok).unwrap().as_str(), ok);
        }
        for bad in [
            "",
            "seventeen_chars_1",
            "sla ve",
            "slave,1",
            "@x",
            "ünï",
            "a\n",
        ] {
            assert!(
                matches!(NodeId::new(bad), Err(LinkError::BadSender(_))),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn equal_ids_compare_equal_whatever_was_stored_before() {
        let a = NodeId::new("slave2").unwrap();
        let b = NodeId::new("slave2").unwrap();
        assert_eq!(a, b);
        assert_ne!(a, NodeId::new("slave20").unwrap());
        assert!(a == *"slave2");
    }
}
