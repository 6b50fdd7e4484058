//! `keygen`: write a new master-link key file (32 bytes from /dev/urandom, mode 0600).

use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use gateway::link::auth::{KEY_FILE_HEADER, KEY_LEN};
use gateway::link::{LinkError, generate_key_file_contents};

/// Generate a master-link key file for the gateway and the master.
///
/// The file holds one line, `tractor-link-key-v1 <64 hex digits>`: 32 random bytes read from
/// /dev/urandom. It is created with mode 0600. Copy the same file to the master and to the
/// slave gateway (`--key PATH`); anyone holding it can command the tractor.
#[derive(Debug, Parser)]
#[command(name = "keygen", version, about, long_about)]
struct Args {
    /// Where to write the key file (created with mode 0600).
    #[arg(long, value_name = "PATH")]
    out: PathBuf,
    /// Replace an existing file at PATH (its mode is reset to 0600).
    #[arg(long)]
    force: bool,
}

/// Why a key file could not be written.
#[derive(Debug, thiserror::Error)]
enum KeygenError {
    #[error("reading /dev/urandom: {0}")]
    Random(std::io::Error),
    #[error("{path}: already exists (use --force to replace it)")]
    Exists { path: String },
    #[error("{path}: {source}")]
    Write {
        path: String,
        source: std::io::Error,
    },
    #[error(transparent)]
    Key(#[from] LinkError),
}

fn random_bytes() -> Result<[u8; KEY_LEN], KeygenError> {
    let mut bytes = [0u8; KEY_LEN];
    File::open("/dev/urandom")
        .and_then(|mut f| f.read_exact(&mut bytes))
        .map_err(KeygenError::Random)?;
    Ok(bytes)
}

fn write_key_file(path: &Path, contents: &str, force: bool) -> Result<(), KeygenError> {
    let shown = path.display().to_string();
    let write_err = |source| KeygenError::Write {
        path: shown.clone(),
        source,
    };
    let mut options = OpenOptions::new();
    options.write(true).mode(0o600);
    if force {
        options.create(true).truncate(true);
    } else {
        options.create_new(true);
    }
    let mut file = options.open(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::AlreadyExists {
            KeygenError::Exists {
                path: shown.clone(),
            }
        } else {
            write_err(e)
        }
    })?;
    // `mode` only applies when the file is created; an overwritten file keeps its old mode.
    file.set_permissions(std::fs::Permissions::from_mode(0o600))
        .map_err(write_err)?;
    file.write_all(contents.as_bytes()).map_err(write_err)?;
    file.sync_all().map_err(write_err)?;
    Ok(())
}

fn run(args: &Args) -> Result<(), KeygenError> {
    let contents = generate_key_file_contents(&random_bytes()?)?;
    write_key_file(&args.out, &contents, args.force)?;
    eprintln!(
        "keygen: wrote a {KEY_FILE_HEADER} key to {} (mode 0600)",
        args.out.display()
    );
    Ok(())
}

fn main() -> ExitCode {
    let args = Args::parse();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("keygen: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
#[allow(clippy::panic)] // tests fail by panicking
mod tests {
    use super::*;
    use gateway::link::Key;

    #[test]
    fn writes_0600_and_refuses_to_overwrite() -> Result<(), KeygenError> {
        let dir = std::env::temp_dir().join(format!("keygen-test-{}", std::process::id()));
        let _ = std::fs::create_dir_all(&dir);
        let path = dir.join("link.key");
        let _ = std::fs::remove_file(&path);
        let first = generate_key_file_contents(&random_bytes()?)?;
        write_key_file(&path, &first, false)?;
        let mode = std::fs::metadata(&path)
            .map_err(KeygenError::Random)?
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600);
        let read = std::fs::read_to_string(&path).map_err(KeygenError::Random)?;
        assert!(Key::from_file_contents(&read).is_ok());
        match write_key_file(&path, "other", false) {
            Err(KeygenError::Exists { .. }) => {}
            other => panic!("expected Exists, got {other:?}"),
        }
        assert_eq!(
            std::fs::read_to_string(&path).map_err(KeygenError::Random)?,
            first
        );
        std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o644))
            .map_err(KeygenError::Random)?;
        let second = generate_key_file_contents(&random_bytes()?)?;
        write_key_file(&path, &second, true)?;
        let mode = std::fs::metadata(&path)
            .map_err(KeygenError::Random)?
            .permissions()
            .mode();
        assert_eq!(mode & 0o777, 0o600);
        assert_ne!(first, second);
        let _ = std::fs::remove_dir_all(&dir);
        Ok(())
    }

    #[test]
    fn cli_requires_out() {
        assert!(Args::try_parse_from(["keygen"]).is_err());
        let a = Args::try_parse_from(["keygen", "--out", "k", "--force"]);
        assert!(a.is_ok_and(|a| a.force && a.out == Path::new("k")));
    }
}
