//! Bounded reads of the side files every binary takes (configuration, tractor profile,
//! scenario, DBC, key, token): the path must name a regular file of at most
//! [`MAX_SIDE_FILE_BYTES`] (a DBC [`MAX_DBC_FILE_BYTES`]), checked before anything starts. `/dev/zero`, `/dev/urandom`, a
//! FIFO or a directory is refused as "not a regular file" without being read (a device is not
//! even opened); a larger file is refused as "too large" from its size, and the read stops at
//! the limit, so a file that grows while it is read is caught too. Memory stays within the
//! limit whatever the path names. The one place the project's binaries read such files.

use std::fmt;
use std::fs::{File, Metadata};
use std::io::Read;
use std::path::Path;
use thiserror::Error;

/// Largest side file, bytes (1 MiB; the largest shipped, a fleet scenario, is under 4 KiB).
pub const MAX_SIDE_FILE_BYTES: u64 = 1 << 20;
/// Largest DBC file, bytes (16 MiB: a J1939 Digital Annex export runs to a few MiB).
pub const MAX_DBC_FILE_BYTES: u64 = 16 << 20;

/// What a side file is for, named in the error.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    /// A gateway configuration (TOML).
    Configuration,
    /// A tractor profile (TOML).
    Profile,
    /// A scenario of a pair or a fleet (TOML).
    Scenario,
    /// A DBC file.
    Dbc,
    /// A master-link key file.
    Key,
    /// A supervisor's operator token file.
    Token,
    /// A field map: the boundary and no-go zones (GeoJSON).
    FieldMap,
    /// A scripted driver's schedule (plant-vcan --drive).
    Drive,
    /// A candump log (data, streamed line by line: no size limit, a regular file only).
    Log,
}

impl FileKind {
    /// The largest file of this kind, bytes: [`MAX_DBC_FILE_BYTES`] for a DBC, none for a log
    /// (streamed), else [`MAX_SIDE_FILE_BYTES`].
    pub fn limit(self) -> Option<u64> {
        match self {
            Self::Dbc => Some(MAX_DBC_FILE_BYTES),
            Self::Log => None,
            _ => Some(MAX_SIDE_FILE_BYTES),
        }
    }
}

impl fmt::Display for FileKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Configuration => "configuration",
            Self::Profile => "tractor profile",
            Self::Scenario => "scenario",
            Self::Dbc => "DBC",
            Self::Key => "key",
            Self::Token => "token",
            Self::FieldMap => "field map",
            Self::Drive => "drive schedule",
            Self::Log => "candump log",
        })
    }
}

/// Why a side file was not read.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum SideFileProblem {
    /// The path names something else than a regular file (what it is).
    #[error("not a regular file ({0})")]
    NotRegular(&'static str),
    /// The file is larger than the limit.
    #[error("too large: {size} bytes, the limit is {limit} bytes")]
    TooLarge {
        /// Its size, bytes.
        size: u64,
        /// The limit, bytes.
        limit: u64,
    },
    /// The file grew past the limit while it was read.
    #[error("too large: grew past the limit of {limit} bytes while read")]
    Grew {
        /// The limit, bytes.
        limit: u64,
    },
    /// Not UTF-8 text.
    #[error("not UTF-8 text (byte {0})")]
    NotUtf8(usize),
    /// Opening or reading failed (the OS's message).
    #[error("{0}")]
    Io(String),
}

/// A side file that was not read: which file, what for, and why.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
#[error("{kind} file {path}: {problem}")]
pub struct SideFileError {
    /// What the file is for.
    pub kind: FileKind,
    /// The path as given.
    pub path: String,
    /// Why it was not read.
    pub problem: SideFileProblem,
}

/// What a non-regular file is, in words.
fn what_it_is(meta: &Metadata) -> &'static str {
    let t = meta.file_type();
    if t.is_dir() {
        return "a directory";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    "not a file"
}

/// An opened regular side file, its size checked (see [`open`]).
#[derive(Debug)]
pub struct SideFile {
    file: File,
    meta: Metadata,
    kind: FileKind,
    path: String,
    limit: Option<u64>,
}

/// Open `path` as a regular file of at most `kind`'s [`FileKind::limit`]; the error names
/// `kind` and the path.
pub fn open(path: &Path, kind: FileKind) -> Result<SideFile, SideFileError> {
    let limit = kind.limit();
    let shown = path.display().to_string();
    let err = |problem| SideFileError {
        kind,
        path: shown.clone(),
        problem,
    };
    let io = |e: std::io::Error| err(SideFileProblem::Io(e.to_string()));
    // A device is not opened at all (opening one may block, as a FIFO's does, or act).
    let before = std::fs::metadata(path).map_err(io)?;
    if !before.is_file() {
        return Err(err(SideFileProblem::NotRegular(what_it_is(&before))));
    }
    let mut options = std::fs::OpenOptions::new();
    options.read(true);
    #[cfg(unix)]
    {
        // Swapped for a FIFO after the check, the open does not wait for a writer.
        use std::os::unix::fs::OpenOptionsExt;
        options.custom_flags(libc::O_NONBLOCK);
    }
    let file = options.open(path).map_err(io)?;
    // The file opened is the one judged.
    let meta = file.metadata().map_err(io)?;
    if !meta.is_file() {
        return Err(err(SideFileProblem::NotRegular(what_it_is(&meta))));
    }
    if let Some(limit) = limit
        && meta.len() > limit
    {
        return Err(err(SideFileProblem::TooLarge {
            size: meta.len(),
            limit,
        }));
    }
    Ok(SideFile {
        file,
        meta,
        kind,
        path: shown,
        limit,
    })
}

impl SideFile {
    /// The opened file's metadata (mode, size).
    pub fn metadata(&self) -> &Metadata {
        &self.meta
    }

    /// The file, to read as a stream ([`FileKind::Log`]: bound each line, not the file).
    pub fn into_file(self) -> File {
        self.file
    }

    /// Its bytes, at most the limit (a file that grew past it while read is an error).
    pub fn read(self) -> Result<Vec<u8>, SideFileError> {
        let Self {
            file,
            meta,
            kind,
            path,
            limit,
        } = self;
        // A log read whole is held to the side-file limit too.
        let limit = limit.unwrap_or(MAX_SIDE_FILE_BYTES);
        let mut bytes = Vec::with_capacity(usize::try_from(meta.len().min(limit)).unwrap_or(0));
        file.take(limit.saturating_add(1))
            .read_to_end(&mut bytes)
            .map_err(|e| SideFileError {
                kind,
                path: path.clone(),
                problem: SideFileProblem::Io(e.to_string()),
            })?;
        if bytes.len() as u64 > limit {
            return Err(SideFileError {
                kind,
                path,
                problem: SideFileProblem::Grew { limit },
            });
        }
        Ok(bytes)
    }

    /// Its text, at most the limit; not UTF-8 is an error naming the first bad byte.
    pub fn read_to_string(self) -> Result<String, SideFileError> {
        let (kind, path) = (self.kind, self.path.clone());
        String::from_utf8(self.read()?).map_err(|e| SideFileError {
            kind,
            path,
            problem: SideFileProblem::NotUtf8(e.utf8_error().valid_up_to()),
        })
    }
}

/// The text of the side file `path` ([`open`], then [`SideFile::read_to_string`]).
pub fn read_to_string(path: &Path, kind: FileKind) -> Result<String, SideFileError> {
    open(path, kind)?.read_to_string()
}

/// The bytes of the side file `path` ([`open`], then [`SideFile::read`]).
pub fn read(path: &Path, kind: FileKind) -> Result<Vec<u8>, SideFileError> {
    open(path, kind)?.read()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn temp(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("dbc-side-file-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn a_small_regular_file_is_read() {
        let p = temp("ok.toml");
        std::fs::write(&p, "a = 1\n").unwrap();
        assert_eq!(
            read_to_string(&p, FileKind::Configuration).unwrap(),
            "a = 1\n"
        );
        assert_eq!(read(&p, FileKind::Dbc).unwrap(), b"a = 1\n");
    }

    #[test]
    fn the_limit_itself_passes_and_one_byte_more_does_not() {
        let p = temp("limit.bin");
        std::fs::write(&p, vec![b'x'; MAX_SIDE_FILE_BYTES as usize]).unwrap();
        assert_eq!(
            read(&p, FileKind::Profile).unwrap().len() as u64,
            MAX_SIDE_FILE_BYTES
        );
        std::fs::write(&p, vec![b'x'; MAX_SIDE_FILE_BYTES as usize + 1]).unwrap();
        let e = read(&p, FileKind::Profile).unwrap_err();
        assert_eq!(
            e.problem,
            SideFileProblem::TooLarge {
                size: MAX_SIDE_FILE_BYTES + 1,
                limit: MAX_SIDE_FILE_BYTES
            }
        );
        assert_eq!(
            e.to_string(),
            format!(
                "tractor profile file {}: too large: 1048577 bytes, the limit is 1048576 bytes",
                p.display()
            )
        );
    }

    #[test]
    fn a_file_that_grows_past_the_limit_while_read_is_refused() {
        let p = temp("grows.toml");
        std::fs::write(&p, "a = 1\n").unwrap();
        let opened = open(&p, FileKind::Configuration).unwrap();
        // It grows after its size was judged.
        let mut more = std::fs::OpenOptions::new().append(true).open(&p).unwrap();
        std::io::Write::write_all(&mut more, &vec![b'#'; 2 * MAX_SIDE_FILE_BYTES as usize])
            .unwrap();
        let e = opened.read_to_string().unwrap_err();
        assert_eq!(
            e.problem,
            SideFileProblem::Grew {
                limit: MAX_SIDE_FILE_BYTES
            }
        );
        assert!(e.to_string().contains("too large"), "{e}");
    }

    #[cfg(unix)]
    #[test]
    fn devices_fifos_and_directories_are_not_regular_files() {
        let dir = temp("a-directory");
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = temp("a-fifo");
        let _ = std::fs::remove_file(&fifo);
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(made.success());
        for (path, what) in [
            (Path::new("/dev/zero"), "a character device"),
            (Path::new("/dev/urandom"), "a character device"),
            (Path::new("/dev/null"), "a character device"),
            (dir.as_path(), "a directory"),
            // Opening a FIFO for reading would wait for a writer: it is refused unopened.
            (fifo.as_path(), "a FIFO"),
        ] {
            let e = read_to_string(path, FileKind::Key).unwrap_err();
            assert_eq!(e.problem, SideFileProblem::NotRegular(what), "{path:?}");
            assert_eq!(
                e.to_string(),
                format!("key file {}: not a regular file ({what})", path.display())
            );
            assert!(open(path, FileKind::Log).is_err());
        }
    }

    #[test]
    fn a_dbc_may_be_larger_than_other_side_files() {
        let p = temp("large.dbc");
        let f = std::fs::File::create(&p).unwrap();
        f.set_len(2 * MAX_SIDE_FILE_BYTES).unwrap();
        assert!(open(&p, FileKind::Dbc).is_ok());
        assert!(matches!(
            open(&p, FileKind::Scenario).unwrap_err().problem,
            SideFileProblem::TooLarge { .. }
        ));
        f.set_len(MAX_DBC_FILE_BYTES + 1).unwrap();
        assert_eq!(
            open(&p, FileKind::Dbc).unwrap_err().problem,
            SideFileProblem::TooLarge {
                size: MAX_DBC_FILE_BYTES + 1,
                limit: MAX_DBC_FILE_BYTES
            }
        );
        let _ = std::fs::remove_file(&p);
    }

    #[test]
    fn missing_and_not_utf8_files_are_named() {
        let e = read_to_string(Path::new("/nonexistent/x.toml"), FileKind::Scenario).unwrap_err();
        assert!(matches!(e.problem, SideFileProblem::Io(_)), "{e}");
        assert!(
            e.to_string()
                .starts_with("scenario file /nonexistent/x.toml: ")
        );
        let p = temp("latin1.txt");
        std::fs::write(&p, b"ab\xffcd").unwrap();
        let e = read_to_string(&p, FileKind::Token).unwrap_err();
        assert_eq!(e.problem, SideFileProblem::NotUtf8(2));
        // Bytes are bytes: a DBC in Windows-1252 is read by `read`.
        assert_eq!(read(&p, FileKind::Dbc).unwrap(), b"ab\xffcd");
    }

    #[test]
    fn a_large_log_opens_as_a_stream() {
        let p = temp("big.log");
        std::fs::write(&p, vec![b'\n'; MAX_SIDE_FILE_BYTES as usize + 10]).unwrap();
        let mut f = open(&p, FileKind::Log).unwrap().into_file();
        let mut n = 0u64;
        let mut buf = [0u8; 4096];
        loop {
            let k = f.read(&mut buf).unwrap();
            if k == 0 {
                break;
            }
            n += k as u64;
        }
        assert_eq!(n, MAX_SIDE_FILE_BYTES + 10);
    }
}
