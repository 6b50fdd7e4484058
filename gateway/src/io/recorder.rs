//! A recorder that writes every frame in the `candump -L -x` log format (the `-L` line and the
//! `R` / `T` direction mark), so a session replays with can-utils' `canplayer` (which ignores
//! the mark) and decodes with `tools decode`. The realtime gateway records a transmitted frame
//! from its own echo off the bus, with the kernel's time stamp, and a received frame with the
//! kernel's time stamp: only what reached the bus is in the log.
//!
//! A write error (disk full) never stops control: it is counted, the first one is logged at
//! once and then at most one a minute, and the shutdown summary says how many lines were lost.
//! With a size cap the file rotates: `gw.log` full → renamed `gw.log.1` (`.1` → `.2`, ...,
//! the oldest beyond [`KEEP_FILES`] deleted) and a fresh `gw.log` begins.

use dbc::Frame;
pub use dbc::candump::Direction;
#[cfg(test)]
use dbc::candump::format_record;
use dbc::candump::format_record_with_direction;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Rotated files kept besides the active one.
pub const KEEP_FILES: u32 = 9;
/// Longest time a recorded line waits in the buffer before it is written out, s.
pub const FLUSH_INTERVAL_S: f64 = 0.2;
/// Shortest time between two logged write errors, s.
const ERROR_LOG_INTERVAL_S: f64 = 60.0;

struct Rotation {
    path: PathBuf,
    max_bytes: u64,
}

/// Writes candump -L lines to any writer.
pub struct Recorder<W: Write> {
    out: BufWriter<W>,
    iface: String,
    lines: u64,
    errors: u64,
    bytes: u64,
    rotations: u64,
    rotation: Option<Rotation>,
    reopen: Option<fn(&Path) -> io::Result<W>>,
    last_flush_t: Option<f64>,
    last_error_log_t: Option<f64>,
}

impl<W: Write> std::fmt::Debug for Recorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recorder")
            .field("iface", &self.iface)
            .field("lines", &self.lines)
            .field("errors", &self.errors)
            .field("bytes", &self.bytes)
            .finish()
    }
}

impl Recorder<File> {
    /// A recorder writing to `path`, rotating when it reaches `max_bytes` (if given).
    pub fn create(path: &Path, iface: &str, max_bytes: Option<u64>) -> io::Result<Self> {
        let f = File::create(path)?;
        let mut r = Self::new(f, iface);
        r.rotation = max_bytes.map(|max_bytes| Rotation {
            path: path.to_path_buf(),
            max_bytes: max_bytes.max(1),
        });
        r.reopen = Some(|p| File::create(p));
        Ok(r)
    }
}

fn numbered(path: &Path, n: u32) -> PathBuf {
    let mut s = path.as_os_str().to_owned();
    s.push(format!(".{n}"));
    PathBuf::from(s)
}

impl<W: Write> Recorder<W> {
    /// A recorder naming `iface` in each line.
    pub fn new(out: W, iface: &str) -> Self {
        Self {
            out: BufWriter::new(out),
            iface: iface.to_string(),
            lines: 0,
            errors: 0,
            bytes: 0,
            rotations: 0,
            rotation: None,
            reopen: None,
            last_flush_t: None,
            last_error_log_t: None,
        }
    }

    /// Record one frame seen (`Rx`) or sent (`Tx`) at `time_s`. An error is counted and logged (at a bounded rate)
    /// here; the caller may ignore the result and carry on controlling.
    pub fn record(&mut self, time_s: f64, frame: &Frame, direction: Direction) -> io::Result<()> {
        let line = format_record_with_direction(time_s, &self.iface, frame, direction);
        let result = self.write_line(&line, time_s);
        if let Err(e) = &result {
            self.errors += 1;
            let due = self.last_error_log_t.is_none_or(|l| {
                (time_s - l).partial_cmp(&ERROR_LOG_INTERVAL_S) != Some(std::cmp::Ordering::Less)
            });
            if due {
                self.last_error_log_t = Some(time_s);
                tracing::error!(
                    lost = self.errors,
                    "recorder: write failed ({e}); control goes on, frames are not recorded"
                );
            }
        }
        result
    }

    fn write_line(&mut self, line: &str, time_s: f64) -> io::Result<()> {
        if let Some(rot) = &self.rotation
            && self.bytes + line.len() as u64 + 1 > rot.max_bytes
            && self.bytes > 0
        {
            self.rotate()?;
        }
        writeln!(self.out, "{line}")?;
        self.lines += 1;
        self.bytes += line.len() as u64 + 1;
        if self.last_flush_t.is_none_or(|l| {
            (time_s - l).partial_cmp(&FLUSH_INTERVAL_S) != Some(std::cmp::Ordering::Less)
        }) {
            self.last_flush_t = Some(time_s);
            self.out.flush()?;
        }
        Ok(())
    }

    fn rotate(&mut self) -> io::Result<()> {
        let (Some(rot), Some(reopen)) = (&self.rotation, self.reopen) else {
            return Ok(());
        };
        self.out.flush()?;
        let path = rot.path.clone();
        let _ = std::fs::remove_file(numbered(&path, KEEP_FILES));
        for n in (1..KEEP_FILES).rev() {
            let from = numbered(&path, n);
            if from.exists() {
                std::fs::rename(&from, numbered(&path, n + 1))?;
            }
        }
        std::fs::rename(&path, numbered(&path, 1))?;
        let fresh = reopen(&path)?;
        // The old writer is flushed: replacing it drops (closes) the old file.
        self.out = BufWriter::new(fresh);
        self.bytes = 0;
        self.rotations += 1;
        Ok(())
    }

    /// Lines written.
    pub fn lines(&self) -> u64 {
        self.lines
    }

    /// Lines lost to write errors.
    pub fn errors(&self) -> u64 {
        self.errors
    }

    /// Rotations so far.
    pub fn rotations(&self) -> u64 {
        self.rotations
    }

    /// Flush to the writer (an error is counted as one lost write).
    pub fn flush(&mut self) -> io::Result<()> {
        let r = self.out.flush();
        if r.is_err() {
            self.errors += 1;
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dbc::candump::parse_log;

    fn frame() -> Frame {
        Frame::extended(
            0x0C00_0080,
            &[0xF1, 0xE0, 0x2E, 0xFF, 0xFF, 0xFF, 0xFF, 0x42],
        )
        .unwrap()
    }

    #[test]
    fn disk_full_is_counted_and_control_goes_on() {
        // /dev/full: every write fails with ENOSPC.
        let Ok(mut r) = Recorder::create(Path::new("/dev/full"), "vcan0", None) else {
            panic!("/dev/full missing");
        };
        // The first line is flushed at once: the error shows at the first frame.
        assert!(r.record(1.0, &frame(), Direction::Tx).is_err());
        assert_eq!(r.errors(), 1);
        for k in 0..100 {
            let _ = r.record(1.0 + f64::from(k) * 0.01, &frame(), Direction::Tx);
        }
        assert!(r.errors() >= 2);
        assert!(r.flush().is_err());
    }

    #[test]
    fn rotates_to_numbered_files_and_keeps_a_bounded_number() {
        let dir = std::env::temp_dir().join(format!("rec-rot-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("gw.log");
        let line_len = format_record(1000.0, "vcan0", &frame()).len() as u64 + 3;
        let mut r = Recorder::create(&path, "vcan0", Some(10 * line_len)).unwrap();
        for k in 0..125 {
            r.record(1000.0 + f64::from(k), &frame(), Direction::Rx)
                .unwrap();
        }
        r.flush().unwrap();
        assert_eq!(r.errors(), 0);
        assert_eq!(r.rotations(), 12);
        let len = |p: &Path| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0);
        assert_eq!(len(&path), 5 * line_len);
        for n in 1..=KEEP_FILES {
            assert_eq!(len(&numbered(&path, n)), 10 * line_len, "{n}");
        }
        assert!(!numbered(&path, KEEP_FILES + 1).exists());
        // The newest rotated file holds the lines just before the active file's.
        let text = std::fs::read_to_string(numbered(&path, 1)).unwrap();
        assert!(text.starts_with("(1110.000000) "), "{text}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn canplayer_format_reads_back_identically() {
        let frames = [
            Frame::extended(
                0x0C00_0080,
                &[0xF1, 0xE0, 0x2E, 0xFF, 0xFF, 0xFF, 0xFF, 0x42],
            )
            .unwrap(),
            Frame::extended(0x18EA_FFFE, &[0x00, 0xEE, 0x00]).unwrap(),
            Frame::standard(0x7FF, &[]).unwrap(),
        ];
        let mut buf = Vec::new();
        {
            let mut r = Recorder::new(&mut buf, "vcan0");
            for (i, f) in frames.iter().enumerate() {
                let dir = if i == 0 { Direction::Tx } else { Direction::Rx };
                r.record(1_765_000_000.0 + i as f64 * 0.010_001, f, dir)
                    .unwrap();
            }
            r.flush().unwrap();
            assert_eq!(r.lines(), 3);
        }
        let text = String::from_utf8(buf).unwrap();
        let back = parse_log(&text).unwrap();
        assert_eq!(
            back.iter().map(|r| r.frame).collect::<Vec<_>>(),
            frames.to_vec()
        );
        assert!(text.starts_with("(1765000000.000000) vcan0 0C000080#F1E02EFFFFFFFF42 T\n"));
        assert_eq!(back[0].direction, Some(Direction::Tx));
        assert_eq!(back[1].direction, Some(Direction::Rx));
        // Writing what we read gives the same text: the format round-trips.
        let mut again = String::new();
        for r in &back {
            let dir = r.direction.unwrap_or(Direction::Rx);
            again.push_str(&format_record_with_direction(
                r.time_s, &r.iface, &r.frame, dir,
            ));
            again.push('\n');
        }
        assert_eq!(again, text);
    }
}
