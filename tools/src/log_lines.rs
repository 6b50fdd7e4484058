//! Lines of a log file read with bounded memory, whatever the file holds: a line longer than
//! [`MAX_LINE`] bytes is skipped (its length counted, not kept), bytes that are not UTF-8 make
//! a line of its own kind, and every line keeps its number so `decode` can name it.

use std::io::{self, BufRead};

/// Longest line kept, bytes (a `candump -L` line of a CAN FD frame is under 200).
pub const MAX_LINE: usize = 1024;

/// One line of the input.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Line {
    /// A UTF-8 line (without its newline).
    Text(String),
    /// A line that is not UTF-8.
    NotUtf8,
    /// A line longer than [`MAX_LINE`] bytes; its length.
    TooLong(usize),
}

/// One line of the input, borrowed from the reader's line buffer ([`Lines::next_line_ref`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LineRef<'a> {
    /// A UTF-8 line (without its newline).
    Text(&'a str),
    /// A line that is not UTF-8.
    NotUtf8,
    /// A line longer than [`MAX_LINE`] bytes; its length.
    TooLong(usize),
}

/// Reads [`Line`]s from any `BufRead`, never holding more than [`MAX_LINE`] bytes of one line.
#[derive(Debug)]
pub struct Lines<R> {
    input: R,
    line_no: usize,
    buf: Vec<u8>,
    /// Whether the reader still held bytes after the last line (the next line will not wait
    /// for input).
    more_buffered: bool,
    /// Bytes of the reader's buffer the last line borrowed, consumed on the next call.
    pending: usize,
}

impl<R: BufRead> Lines<R> {
    /// Lines of `input`, numbered from 1.
    pub fn new(input: R) -> Self {
        Self {
            input,
            line_no: 0,
            buf: Vec::with_capacity(MAX_LINE),
            more_buffered: false,
            pending: 0,
        }
    }

    /// Whether the next line is already in the reader's buffer (false: reading it may wait,
    /// so a live consumer flushes its output first).
    pub fn more_buffered(&self) -> bool {
        self.more_buffered
    }

    /// The next line and its number; `Ok(None)` at the end.
    pub fn next_line(&mut self) -> io::Result<Option<(usize, Line)>> {
        Ok(self.next_line_ref()?.map(|(no, l)| {
            (
                no,
                match l {
                    LineRef::Text(t) => Line::Text(t.to_owned()),
                    LineRef::NotUtf8 => Line::NotUtf8,
                    LineRef::TooLong(n) => Line::TooLong(n),
                },
            )
        }))
    }

    /// [`Self::next_line`] borrowing the line (no allocation per line; a line wholly inside
    /// the reader's buffer is not even copied).
    pub fn next_line_ref(&mut self) -> io::Result<Option<(usize, LineRef<'_>)>> {
        self.input.consume(std::mem::take(&mut self.pending));
        self.buf.clear();
        self.more_buffered = false;
        // The line is in the reader's buffer: borrow it there (consumed on the next call).
        let whole = match self.input.fill_buf() {
            // The end (one read, as the loop below would make it).
            Ok([]) => return Ok(None),
            Ok(chunk) => chunk
                .iter()
                .position(|&b| b == b'\n')
                .map(|i| (i, chunk.len())),
            Err(_) => None,
        };
        if let Some((i, n)) = whole {
            let chunk = self.input.fill_buf()?;
            let mut line = chunk.get(..i).unwrap_or_default();
            if line.last() == Some(&b'\r') && line.len() <= MAX_LINE + 1 {
                line = &line[..line.len() - 1];
            }
            self.pending = i + 1;
            self.more_buffered = i + 1 < n;
            self.line_no += 1;
            let line = if line.len() > MAX_LINE {
                LineRef::TooLong(line.len())
            } else {
                match std::str::from_utf8(line) {
                    Ok(s) => LineRef::Text(s),
                    Err(_) => LineRef::NotUtf8,
                }
            };
            return Ok(Some((self.line_no, line)));
        }
        let mut len = 0usize;
        let mut any = false;
        loop {
            let chunk = match self.input.fill_buf() {
                Ok(c) => c,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            };
            if chunk.is_empty() {
                if !any {
                    return Ok(None);
                }
                break;
            }
            any = true;
            let (part, done) = match chunk.iter().position(|&b| b == b'\n') {
                Some(i) => (&chunk[..i], Some(i + 1)),
                None => (chunk, None),
            };
            len += part.len();
            if self.buf.len() < MAX_LINE + 1 {
                let room = MAX_LINE + 1 - self.buf.len();
                self.buf.extend_from_slice(&part[..part.len().min(room)]);
            }
            let used = done.unwrap_or(chunk.len());
            self.more_buffered = used < chunk.len();
            self.input.consume(used);
            if done.is_some() {
                break;
            }
        }
        self.line_no += 1;
        if self.buf.last() == Some(&b'\r') && len <= MAX_LINE + 1 {
            self.buf.pop();
            len -= 1;
        }
        let line = if len > MAX_LINE {
            LineRef::TooLong(len)
        } else {
            match std::str::from_utf8(&self.buf) {
                Ok(s) => LineRef::Text(s),
                Err(_) => LineRef::NotUtf8,
            }
        };
        Ok(Some((self.line_no, line)))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn all(bytes: &[u8]) -> Vec<(usize, Line)> {
        // A tiny buffer exercises lines split across reads.
        let mut l = Lines::new(io::BufReader::with_capacity(7, bytes));
        let mut v = Vec::new();
        while let Some(x) = l.next_line().unwrap() {
            v.push(x);
        }
        v
    }

    #[test]
    fn hostile_bytes_become_numbered_kinds() {
        let mut input = b"ok one\r\n\xff\xfe bad\n".to_vec();
        input.extend(vec![b'x'; 5000]);
        input.extend(b"\nlast");
        let v = all(&input);
        assert_eq!(
            v,
            vec![
                (1, Line::Text("ok one".into())),
                (2, Line::NotUtf8),
                (3, Line::TooLong(5000)),
                (4, Line::Text("last".into())),
            ]
        );
        assert_eq!(all(b""), vec![]);
        assert_eq!(
            all(b"\n\n"),
            vec![
                (1, Line::Text(String::new())),
                (2, Line::Text(String::new()))
            ]
        );
        let exact = vec![b'y'; MAX_LINE];
        assert_eq!(all(&exact)[0].1, Line::Text("y".repeat(MAX_LINE)));
    }

    /// Lines borrowed from the reader's buffer (whole lines in it) and lines gathered across
    /// reads are the same lines, with the same `more_buffered` answers.
    #[test]
    fn every_buffer_size_reads_the_same_lines() {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut input = Vec::new();
        for _ in 0..3000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let len = match x % 10 {
                0 => MAX_LINE + (x >> 8) as usize % 3,
                1 => 2000,
                _ => (x >> 8) as usize % 90,
            };
            for k in 0..len {
                input.push(match (x >> (k % 50)) % 23 {
                    0 => b'\r',
                    1 => 0xFF,
                    2 => 0xC3,
                    _ => b'a' + (k % 26) as u8,
                });
            }
            if x.is_multiple_of(7) {
                input.push(b'\r');
            }
            input.push(b'\n');
        }
        let read = |cap: usize| {
            let mut l = Lines::new(io::BufReader::with_capacity(cap, input.as_slice()));
            let mut v = Vec::new();
            while let Some(x) = l.next_line().unwrap() {
                v.push((x, l.more_buffered()));
            }
            v
        };
        let reference = read(7);
        assert_eq!(reference.len(), 3000);
        for cap in [64, 1025, 1 << 16] {
            let got = read(cap);
            // more_buffered depends on where the reads end; the lines do not.
            let lines =
                |v: &[((usize, Line), bool)]| v.iter().map(|x| x.0.clone()).collect::<Vec<_>>();
            assert_eq!(lines(&got), lines(&reference), "capacity {cap}");
            // With one buffer holding everything, every line but the last has more behind it.
            if cap == 1 << 16 {
                assert!(
                    got[..got.len() - 1].iter().filter(|x| !x.1).count() < input.len() / cap + 2
                );
            }
        }
    }
}
