//! A recorder that writes every frame in the `candump -L -x` log format (with the `R` / `T`
//! direction mark), so a session replays with can-utils' `canplayer` and decodes with `tools
//! decode`. The binaries record a transmitted frame only once the socket accepted it, and a
//! received frame with the kernel's time stamp where SocketCAN gives one.

use dbc::Frame;
pub use dbc::candump::Direction;
use dbc::candump::format_record_with_direction;
use std::io::{self, BufWriter, Write};

/// Writes candump -L lines to any writer.
#[derive(Debug)]
pub struct Recorder<W: Write> {
    out: BufWriter<W>,
    iface: String,
    lines: u64,
}

impl<W: Write> Recorder<W> {
    /// A recorder naming `iface` in each line.
    pub fn new(out: W, iface: &str) -> Self {
        Self {
            out: BufWriter::new(out),
            iface: iface.to_string(),
            lines: 0,
        }
    }

    /// Record one frame seen (`Rx`) or sent (`Tx`) at `time_s`.
    pub fn record(&mut self, time_s: f64, frame: &Frame, direction: Direction) -> io::Result<()> {
        self.lines += 1;
        writeln!(
            self.out,
            "{}",
            format_record_with_direction(time_s, &self.iface, frame, direction)
        )
    }

    /// Lines written.
    pub fn lines(&self) -> u64 {
        self.lines
    }

    /// Flush to the writer.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use dbc::candump::parse_log;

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
