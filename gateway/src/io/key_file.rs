//! Key files (the binaries' I/O, feature `io`): a regular file of at most 1 MiB
//! (`dbc::side_file`), mode 0600 or stricter, one line of 64 hex digits
//! ([`Key::from_file_contents`]).

use crate::link::{Key, LinkError, key_file_mode_warning};
use std::path::Path;

impl Key {
    /// Load a key file. A file readable or writable by group or others is refused.
    pub fn load(path: &Path) -> Result<Self, LinkError> {
        Self::load_with(path, false)
    }

    /// Load a key file; with `allow_insecure_permissions` a file that group or others may
    /// access is loaded with a `tracing` warning instead of being refused (tests only).
    pub fn load_with(path: &Path, allow_insecure_permissions: bool) -> Result<Self, LinkError> {
        // A regular file of at most 1 MiB first (a directory or /dev/null is not a key file
        // whatever its mode), then its mode, then its text.
        let file = dbc::side_file::open(path, dbc::side_file::FileKind::Key)?;
        let mode = permissions_mode(file.metadata());
        if let Some(warning) = key_file_mode_warning(mode) {
            if !allow_insecure_permissions {
                return Err(LinkError::KeyPermissions {
                    path: path.display().to_string(),
                    mode: mode & 0o7777,
                });
            }
            tracing::warn!(path = %path.display(), "{warning}");
        }
        Self::from_file_contents(&file.read_to_string()?)
    }
}

#[cfg(unix)]
fn permissions_mode(meta: &std::fs::Metadata) -> u32 {
    use std::os::unix::fs::PermissionsExt;
    meta.permissions().mode()
}

#[cfg(not(unix))]
fn permissions_mode(_meta: &std::fs::Metadata) -> u32 {
    0o600
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::panic)]
mod tests {
    use super::*;
    use crate::link::generate_key_file_contents;

    #[test]
    fn load_reads_a_key_file() -> Result<(), LinkError> {
        let dir = std::env::temp_dir().join(format!("link-key-test-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let path = dir.join("link.key");
        let random = [0x42u8; 32];
        let text = generate_key_file_contents(&random)?;
        std::fs::write(&path, text).map_err(|_| LinkError::KeyFormat("write"))?;
        let chmod = |mode: u32| {
            use std::os::unix::fs::PermissionsExt;
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(mode))
        };
        for mode in [0o644, 0o640, 0o604, 0o660, 0o602] {
            chmod(mode).map_err(|_| LinkError::KeyFormat("chmod"))?;
            assert_eq!(
                Key::load(&path),
                Err(LinkError::KeyPermissions {
                    path: path.display().to_string(),
                    mode
                }),
                "{mode:o}"
            );
            // Tests may opt in explicitly.
            assert_eq!(Key::load_with(&path, true)?, Key::from_bytes(random)?);
        }
        for mode in [0o600, 0o400] {
            chmod(mode).map_err(|_| LinkError::KeyFormat("chmod"))?;
            assert_eq!(Key::load(&path)?, Key::from_bytes(random)?);
        }
        let _ = std::fs::remove_dir_all(&dir);
        assert!(matches!(
            Key::load(&dir.join("missing")),
            Err(LinkError::KeyFile(_))
        ));
        Ok(())
    }

    /// A directory, /dev/null or a device is "not a regular file" before its mode is looked
    /// at (they are all mode 0666 or 0755); a 2 MiB file is too large (issue 26 item 5).
    #[test]
    fn a_key_path_that_is_no_regular_file_is_named_so_before_its_mode() {
        let dir = std::env::temp_dir().join(format!("link-key-kind-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (path, what) in [
            (dir.as_path(), "a directory"),
            (Path::new("/dev/null"), "a character device"),
            (Path::new("/dev/zero"), "a character device"),
        ] {
            let e = Key::load(path).unwrap_err();
            assert!(matches!(e, LinkError::KeyFile(_)), "{e:?}");
            assert_eq!(
                e.to_string(),
                format!("key file {}: not a regular file ({what})", path.display())
            );
        }
        let big = dir.join("big.key");
        std::fs::write(&big, vec![b'a'; 2 << 20]).unwrap();
        let e = Key::load(&big).unwrap_err().to_string();
        assert!(e.contains("too large: 2097152 bytes"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
