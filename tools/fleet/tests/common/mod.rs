//! Helpers the fleet package's process tests share: a fresh temporary directory, a secret file
//! (key or token, mode 0600), a free TCP port on loopback.
#![allow(dead_code, clippy::unwrap_used)]

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

/// A fresh, empty directory `<tmp>/<test>-<name>-<pid>`.
pub fn temp(test: &str, name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("{test}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `text` written to `dir/name` with mode 0600 (a key or token file the binaries accept).
pub fn secret(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    p
}

/// A TCP port free on 127.0.0.1 now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}
