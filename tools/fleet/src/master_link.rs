//! The master's side of the link, shared by `master` and `master-sim`: the command-line
//! options of the link (where to, the key, the sender id) and the signer they make, and the
//! `M` of a fix.

use crate::pose::Fix;
use gateway::link::{Key, LinkMessage, Signer};
use std::net::SocketAddr;
use std::path::PathBuf;
use tools::master::MasterLink;

/// The link options of both masters (flattened into their command lines).
#[derive(Debug, Clone, clap::Args)]
pub struct LinkOptions {
    /// The gateway's master-link UDP address (a broadcast or a slave's address).
    #[arg(long, default_value = "127.0.0.1:47800")]
    pub target: SocketAddr,
    /// Own UDP address (master-sim: the gateway's replies come back here).
    #[arg(long, default_value = "127.0.0.1:0")]
    pub bind: SocketAddr,
    /// Pre-shared link key file (the gateway's --key).
    #[arg(long, value_name = "FILE")]
    pub key: Option<PathBuf>,
    /// Send plain, unauthenticated datagrams (the gateway's --insecure).
    #[arg(long)]
    pub insecure: bool,
    /// Sender id the datagrams are signed as: one of the slaves' `link.master_ids` (master-sim:
    /// not its --slave-id).
    #[arg(long, default_value = "master1")]
    pub sender_id: String,
    /// First sequence number. Default: the wall clock in microseconds, so a restarted master
    /// never repeats a sequence number and is not taken for a replay.
    #[arg(long, value_name = "N")]
    pub first_seq: Option<u64>,
    /// Load a key file that group or others may read (tests only; refused otherwise).
    #[arg(long)]
    pub allow_insecure_key_permissions: bool,
}

/// Why the link could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum LinkSetupError {
    /// Neither `--key` nor `--insecure`.
    #[error(
        "no link key: give --key FILE (the gateway's), or --insecure for a gateway started with --insecure"
    )]
    NoKey,
    /// The sender id is not a link id.
    #[error("--sender-id: {0}")]
    SenderId(gateway::link::LinkError),
    /// The key file or the signer.
    #[error("{0}")]
    Key(gateway::link::LinkError),
}

impl LinkOptions {
    /// The sender id against the link grammar.
    pub fn check(&self) -> Result<(), LinkSetupError> {
        gateway::link::check_sender(&self.sender_id).map_err(LinkSetupError::SenderId)
    }

    /// The signer (and its key, for a reply verifier), or plain text with `--insecure`;
    /// `first_seq_now` gives the default first sequence number.
    pub fn open(
        &self,
        first_seq_now: impl FnOnce() -> u64,
    ) -> Result<(MasterLink, Option<Key>), LinkSetupError> {
        match (&self.key, self.insecure) {
            (Some(path), _) => {
                let key = Key::load_with(path, self.allow_insecure_key_permissions)
                    .map_err(LinkSetupError::Key)?;
                let first = self.first_seq.unwrap_or_else(first_seq_now);
                let signer = Signer::new(&self.sender_id, key.clone(), first)
                    .map_err(LinkSetupError::Key)?;
                Ok((MasterLink::Signed(signer), Some(key)))
            }
            (None, true) => Ok((MasterLink::Plain, None)),
            (None, false) => Err(LinkSetupError::NoKey),
        }
    }
}

/// The `M` of `fix`, stamped `stamp_unix_s` (the fix's receipt in UNIX / GNSS time, as the
/// gateway ages the master's state) and rounded to the wire's precision.
pub fn master_state(fix: &Fix, stamp_unix_s: f64) -> LinkMessage {
    LinkMessage::MasterState {
        t: stamp_unix_s,
        lat_deg: fix.lat_deg,
        lon_deg: fix.lon_deg,
        heading_deg: fix.heading_deg,
        speed_mps: fix.speed_mps,
    }
    .rounded()
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;

    #[test]
    fn the_m_of_a_fix_formats_and_parses_back() {
        let fix = Fix::new(43.0712345, 141.3456789, 359.999, -0.5, 3.0).unwrap();
        let m = master_state(&fix, 1_800_000_000.25);
        let text = m.format().unwrap();
        assert_eq!(
            text.as_str(),
            "M,1800000000.250,43.0712345,141.3456789,0.00,-0.500"
        );
        assert_eq!(LinkMessage::parse(text.as_bytes()).unwrap(), m);
    }
}
