//! `decode`: decode a `candump -L` log (ours or one taken with can-utils' candump) through
//! tractor.dbc (and any `--dbc FILE`) into a readable table: time, interface, identifier,
//! message, source, values. Live behind `candump -L can0 | decode -`: every line is written
//! out as soon as it is decoded.

use clap::Parser;
use dbc::candump::{DumpFrame, parse_line_ref};
use dbc::decoder::decode_in_place;
use dbc::text::push_hex;
use std::io::{BufRead, BufReader, Write};
use tools::dbc_file::DbcFile;
use tools::log_lines::{LineRef, Lines, MAX_LINE};

/// Malformed lines reported one by one; the rest are counted.
const MAX_LINE_MESSAGES: u64 = 20;
use std::path::PathBuf;

/// Decode a candump -L log through tractor.dbc and any other DBC.
///
/// Reads FILE (or standard input with `-`, live: `candump -L can0 | decode -`), one
/// `(time) iface id#data [R|T]` line per frame (candump -L, -L -x), and prints one line per
/// frame with the message name, source and destination addresses and every signal in physical
/// units; J1939 "not available" and "error" values print as n/a and error. A frame is looked up
/// in tractor.dbc first, then in each `--dbc FILE` in order (J1939 messages match by PGN, from
/// any source address). Error frames print their causes in words (linux/can/error.h), remote
/// and CAN FD frames print as such; all three are counted. Frames found in no DBC print as `?`
/// and are counted. Lines that are not UTF-8, longer than 1024 bytes or not a candump record
/// are skipped with their line number (the first 20, then a count); the rest still decodes and
/// the summary still prints.
#[derive(Debug, Parser)]
#[command(name = "decode", version, about, long_about)]
struct Args {
    /// candump -L log file (a regular file, any size), or - for standard input (a pipe).
    file: PathBuf,
    /// Another DBC file to decode with (an OEM's, a J1939 Digital Annex export); repeatable,
    /// tried in order after the built-in tractor.dbc. A regular file of at most 1 MiB.
    #[arg(long = "dbc", value_name = "FILE")]
    dbc: Vec<PathBuf>,
    /// Only messages with this name (e.g. TSC1, EEC1, AGSC); repeatable.
    #[arg(long = "only")]
    only: Vec<String>,
    /// Print a per-message summary (count, rate) at the end.
    #[arg(long)]
    summary: bool,
    /// Exit non-zero (2) if any frame is not a message of tractor.dbc or any line is malformed.
    #[arg(long)]
    strict: bool,
    /// Bit rate for the bus-load figure of --summary, bit/s (ISOBUS / J1939: 250 kbit/s).
    #[arg(long, default_value_t = 250_000.0)]
    bitrate: f64,
}

/// Bits on the wire of one classic CAN data frame, without and with worst-case bit stuffing
/// (ISO 11898-1: SOF, arbitration, control, data, CRC, ACK, EOF and the 3-bit intermission).
fn frame_bits(extended: bool, len: usize) -> (f64, f64) {
    let n = 8 * len as u32;
    let (head, stuffable) = if extended { (39, 54 + n) } else { (19, 34 + n) };
    let nominal = head + n + 16 + 2 + 7 + 3;
    let stuff = (stuffable - 1) / 4;
    (f64::from(nominal), f64::from(nominal + stuff))
}

/// What did not decode.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
struct Skipped {
    /// Frames whose identifier is in no DBC.
    unknown: u64,
    /// Error frames (decoded to words, not counted as malformed).
    error_frames: u64,
    /// Remote frames.
    remote_frames: u64,
    /// CAN FD frames (not decoded: tractor.dbc is classic CAN).
    fd_frames: u64,
    /// Lines that are not UTF-8.
    not_utf8: u64,
    /// Lines longer than MAX_LINE bytes.
    too_long: u64,
    /// Lines that are not a candump -L record.
    bad_record: u64,
}

impl Skipped {
    fn malformed(&self) -> u64 {
        self.not_utf8 + self.too_long + self.bad_record
    }

    /// The --strict failure, naming each kind found.
    fn strict_failure(&self) -> Option<String> {
        let mut kinds = Vec::new();
        if self.not_utf8 > 0 {
            kinds.push(format!("{} line(s) not UTF-8", self.not_utf8));
        }
        if self.too_long > 0 {
            kinds.push(format!(
                "{} line(s) longer than {MAX_LINE} bytes",
                self.too_long
            ));
        }
        if self.bad_record > 0 {
            kinds.push(format!(
                "{} line(s) not a candump -L record",
                self.bad_record
            ));
        }
        if self.unknown > 0 {
            kinds.push(format!("{} frame(s) in no DBC", self.unknown));
        }
        (!kinds.is_empty()).then(|| format!("--strict: {}", kinds.join(", ")))
    }
}

/// The range of `--bitrate`, bit/s (classic CAN runs at 10 kbit/s to 1 Mbit/s).
const BITRATE_RANGE: (f64, f64) = (1e3, 1e7);

fn main() {
    let args = Args::parse();
    if let Err(e) =
        gateway::config::within("--bitrate", args.bitrate, BITRATE_RANGE.0, BITRATE_RANGE.1)
    {
        eprintln!("decode: {e}");
        std::process::exit(1);
    }
    let mut dbcs = Vec::with_capacity(args.dbc.len());
    for p in &args.dbc {
        match DbcFile::load(p) {
            Ok(d) => dbcs.push(d),
            Err(e) => {
                eprintln!("decode: {e}");
                std::process::exit(1);
            }
        }
    }
    let reader: Box<dyn BufRead> = if args.file.as_os_str() == "-" {
        Box::new(BufReader::with_capacity(1 << 16, std::io::stdin()))
    } else {
        // A regular file of any size, read line by line in bounded memory; a device or a
        // pipe goes through standard input (`-`).
        match dbc::side_file::open(&args.file, dbc::side_file::FileKind::Log)
            .map(dbc::side_file::SideFile::into_file)
        {
            Ok(f) => Box::new(BufReader::with_capacity(1 << 16, f)),
            Err(e) => {
                let hint = if matches!(e.problem, dbc::side_file::SideFileProblem::NotRegular(_)) {
                    "; give - to read a pipe or a device on standard input"
                } else {
                    ""
                };
                eprintln!("decode: {e}{hint}");
                std::process::exit(1);
            }
        }
    };
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::with_capacity(1 << 16, stdout.lock());
    match run(&args, &dbcs, reader, &mut out) {
        Ok(skipped) if args.strict && skipped.strict_failure().is_some() => {
            eprintln!("decode: {}", skipped.strict_failure().unwrap_or_default());
            std::process::exit(2);
        }
        Ok(_) => {}
        Err(e) => {
            eprintln!("decode: {e}");
            std::process::exit(1);
        }
    }
}

/// Per-message counts for the summary.
#[derive(Debug, Default)]
struct Stats(Vec<(String, u64, f64, f64)>);

impl Stats {
    fn count(&mut self, name: &str, t: f64) {
        match self.0.iter_mut().find(|s| s.0 == name) {
            Some(s) => {
                s.1 += 1;
                s.3 = t;
            }
            None => self.0.push((name.to_string(), 1, t, t)),
        }
    }
}

/// The causes of an error frame in words (socketcan's error types, linux/can/error.h).
fn error_words(class: u32, data: &[u8; 8]) -> String {
    match socketcan::CanErrorFrame::new_error(class, data) {
        Ok(f) => f.into_error().to_string(),
        Err(e) => format!("error class 0x{class:08X} ({e})"),
    }
}

/// Write the time stamp `t` (= `t_us` / 1e6) as `{t:>17.6}` does, from the integer
/// microseconds where that is exact: below 2^32 s the double `t` lies within half an ulp
/// (at most 2.4e-7 s) of `t_us` / 1e6, which has six decimals, so rounding `t` to six decimals
/// gives exactly those digits. Larger stamps go through `core::fmt`.
fn write_time(text: &mut Vec<u8>, t_us: u64, t: f64) {
    const LIMIT_US: u64 = (1 << 32) * 1_000_000;
    if t_us >= LIMIT_US {
        let _ = write!(text, "{t:>17.6}");
        return;
    }
    let (secs, micros) = (t_us / 1_000_000, t_us % 1_000_000);
    let mut digits = [b'0'; 17];
    let mut i = digits.len();
    let mut m = micros;
    for _ in 0..6 {
        i -= 1;
        digits[i] = b'0' + (m % 10) as u8;
        m /= 10;
    }
    i -= 1;
    digits[i] = b'.';
    let mut s = secs;
    loop {
        i -= 1;
        digits[i] = b'0' + (s % 10) as u8;
        s /= 10;
        if s == 0 {
            break;
        }
    }
    for _ in 0..i {
        text.push(b' ');
    }
    text.extend_from_slice(&digits[i..]);
}

/// Decode every line of `reader` to `out`; the output is flushed whenever the next input line
/// is not yet in the reader's buffer (before a read that may wait), so that `decode -` behind
/// candump is live on a pipe while a file decodes in large writes.
fn run<R: BufRead, W: Write>(
    args: &Args,
    dbcs: &[DbcFile],
    reader: R,
    out: &mut W,
) -> Result<Skipped, String> {
    let mut skipped = Skipped::default();
    let mut told = 0u64;
    let tell = |told: &mut u64, what: String| {
        *told += 1;
        if *told <= MAX_LINE_MESSAGES {
            eprintln!("decode: {what}; skipped");
        }
    };
    let mut lines = Lines::new(reader);
    let mut stats = Stats::default();
    let (mut bits, mut bits_worst, mut t_first, mut t_last) =
        (0.0, 0.0, f64::INFINITY, f64::NEG_INFINITY);
    let wanted = |name: &str| args.only.is_empty() || args.only.iter().any(|n| n == name);
    let write_err = |e: std::io::Error| format!("writing the output: {e}");
    // One output line, reused.
    let mut text: Vec<u8> = Vec::with_capacity(256);
    loop {
        if !lines.more_buffered() {
            out.flush().map_err(write_err)?;
        }
        let Some((no, line)) = lines.next_line_ref().map_err(|e| e.to_string())? else {
            break;
        };
        let line = match line {
            LineRef::Text(l) => l,
            LineRef::NotUtf8 => {
                skipped.not_utf8 += 1;
                tell(&mut told, format!("line {no}: not UTF-8"));
                continue;
            }
            LineRef::TooLong(n) => {
                skipped.too_long += 1;
                tell(
                    &mut told,
                    format!("line {no}: {n} bytes, longer than {MAX_LINE}"),
                );
                continue;
            }
        };
        if line.trim().is_empty() {
            continue;
        }
        let rec = match parse_line_ref(no, line) {
            Ok(r) => r,
            Err(e) => {
                skipped.bad_record += 1;
                tell(&mut told, e.to_string());
                continue;
            }
        };
        let t = rec.time_s();
        t_first = t_first.min(t);
        t_last = t_last.max(t);
        text.clear();
        let t_us = rec.t_us;
        let head = |text: &mut Vec<u8>, id: u32, ext: bool| {
            write_time(text, t_us, t);
            // As " {iface} {id:08X}" (29-bit) or " {iface} {id:>8X}" (11-bit) writes it.
            text.push(b' ');
            text.extend_from_slice(rec.iface.as_bytes());
            text.push(b' ');
            push_hex(text, u64::from(id), 8, if ext { b'0' } else { b' ' });
        };
        match &rec.frame {
            DumpFrame::Data(frame) => {
                let (b, bw) = frame_bits(frame.is_extended(), frame.len());
                bits += b;
                bits_worst += bw;
                match decode_in_place(frame) {
                    Ok(d) => {
                        let name = d.message.name;
                        if !wanted(name) {
                            continue;
                        }
                        stats.count(name, t);
                        head(&mut text, frame.id(), frame.is_extended());
                        text.push(b' ');
                        d.write_into(&mut text);
                    }
                    Err(e) => match dbcs.iter().find_map(|f| f.find(frame)) {
                        Some(m) => {
                            if !wanted(&m.name) {
                                continue;
                            }
                            stats.count(&m.name, t);
                            head(&mut text, frame.id(), frame.is_extended());
                            let _ = write!(text, " {}", m.render(frame));
                        }
                        None => {
                            skipped.unknown += 1;
                            if !args.only.is_empty() {
                                continue;
                            }
                            head(&mut text, frame.id(), frame.is_extended());
                            let _ = write!(text, " ? ({e})");
                        }
                    },
                }
            }
            DumpFrame::Error { class, data } => {
                skipped.error_frames += 1;
                if !args.only.is_empty() {
                    continue;
                }
                head(&mut text, class | dbc::candump::CAN_ERR_FLAG, true);
                let _ = write!(text, " ERROR FRAME {}", error_words(*class, data));
            }
            DumpFrame::Remote { id, extended, dlc } => {
                skipped.remote_frames += 1;
                let (b, bw) = frame_bits(*extended, 0);
                bits += b;
                bits_worst += bw;
                if !args.only.is_empty() {
                    continue;
                }
                head(&mut text, *id, *extended);
                let _ = write!(text, " REMOTE dlc={dlc}");
            }
            DumpFrame::Fd {
                id,
                extended,
                flags,
                data,
            } => {
                skipped.fd_frames += 1;
                if !args.only.is_empty() {
                    continue;
                }
                head(&mut text, *id, *extended);
                let _ = write!(text, " CAN FD flags=0x{flags:X} len={} ", data.len());
                for b in data {
                    let _ = write!(text, "{b:02X}");
                }
            }
        }
        text.push(b'\n');
        out.write_all(&text).map_err(write_err)?;
    }
    if told > MAX_LINE_MESSAGES {
        eprintln!(
            "decode: {} more malformed line(s) not shown",
            told - MAX_LINE_MESSAGES
        );
    }
    if args.summary {
        let _ = writeln!(
            out,
            "\n{:<16} {:>8} {:>10}",
            "message", "frames", "rate (Hz)"
        );
        for (name, n, t0, t1) in &stats.0 {
            let rate = if *n > 1 && t1 > t0 {
                (*n - 1) as f64 / (t1 - t0)
            } else {
                0.0
            };
            let _ = writeln!(out, "{name:<16} {n:>8} {rate:>10.2}");
        }
        let _ = writeln!(out, "{:<16} {:>8}", "not in dbc", skipped.unknown);
        let _ = writeln!(out, "{:<16} {:>8}", "error frames", skipped.error_frames);
        let _ = writeln!(out, "{:<16} {:>8}", "remote frames", skipped.remote_frames);
        let _ = writeln!(out, "{:<16} {:>8}", "CAN FD frames", skipped.fd_frames);
        let _ = writeln!(
            out,
            "{:<16} {:>8} (not UTF-8 {}, too long {}, not a record {})",
            "bad lines",
            skipped.malformed(),
            skipped.not_utf8,
            skipped.too_long,
            skipped.bad_record
        );
        if t_last > t_first {
            let span = t_last - t_first;
            let _ = writeln!(
                out,
                "bus load at {:.0} kbit/s: {:.1} % ({:.1} % with worst-case bit stuffing) over {span:.1} s",
                args.bitrate / 1000.0,
                100.0 * bits / span / args.bitrate,
                100.0 * bits_worst / span / args.bitrate
            );
        }
    }
    out.flush().map_err(write_err)?;
    Ok(skipped)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::{Args, frame_bits, run, write_time};

    #[test]
    fn time_stamps_print_as_core_fmt_does() {
        let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut stamps = vec![
            0,
            1,
            999_999,
            1_000_000,
            4_294_967_295_999_999,
            4_294_967_296_000_000,
            u64::MAX,
        ];
        for _ in 0..200_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            // Every magnitude: shift a random value down by a random amount.
            stamps.push(x >> (x % 64));
        }
        for t_us in stamps {
            let t = t_us as f64 / 1e6;
            let mut got = Vec::new();
            write_time(&mut got, t_us, t);
            assert_eq!(got, format!("{t:>17.6}").as_bytes(), "{t_us}");
        }
    }
    use clap::Parser;
    use std::cell::RefCell;
    use std::io::{BufReader, Read, Write};
    use std::rc::Rc;

    /// Output that becomes visible only when flushed (as a pipe behind a buffer does).
    #[derive(Default)]
    struct Shared {
        pending: Vec<u8>,
        visible: Vec<u8>,
    }
    struct Sink(Rc<RefCell<Shared>>);
    impl Write for Sink {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.borrow_mut().pending.extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            let mut s = self.0.borrow_mut();
            let p = std::mem::take(&mut s.pending);
            s.visible.extend(p);
            Ok(())
        }
    }
    /// candump on a pipe: one line per read; each read notes how many output lines were
    /// visible by then.
    struct Candump {
        lines: Vec<&'static str>,
        next: usize,
        out: Rc<RefCell<Shared>>,
        visible_at_read: Vec<usize>,
    }
    impl Read for Candump {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            let seen = self
                .out
                .borrow()
                .visible
                .iter()
                .filter(|b| **b == b'\n')
                .count();
            self.visible_at_read.push(seen);
            let Some(line) = self.lines.get(self.next) else {
                return Ok(0);
            };
            self.next += 1;
            let n = line.len().min(buf.len());
            buf[..n].copy_from_slice(&line.as_bytes()[..n]);
            Ok(n)
        }
    }

    #[test]
    fn each_line_is_out_before_the_next_is_read() {
        let shared = Rc::new(RefCell::new(Shared::default()));
        let mut feed = Candump {
            lines: vec![
                "(1700000000.000000) can0 0CF00400#FFFF7D2012FFFFFF\n",
                "(1700000000.010000) can0 20000004#000C000000000000 R\n",
                "(1700000000.020000) can0 18EEFF80#0100A00000820120 T\n",
            ],
            next: 0,
            out: Rc::clone(&shared),
            visible_at_read: Vec::new(),
        };
        let args = Args::parse_from(["decode", "-"]);
        let mut sink = Sink(Rc::clone(&shared));
        run(&args, &[], BufReader::new(&mut feed), &mut sink).unwrap();
        // Before line k is read, the k lines before it are out; the EOF read sees all three.
        assert_eq!(feed.visible_at_read, vec![0, 1, 2, 3]);
        let text = String::from_utf8(shared.borrow().visible.clone()).unwrap();
        assert!(
            text.lines().next().unwrap().contains("EEC1 SA=0x00"),
            "{text}"
        );
    }

    #[test]
    fn frame_lengths_match_iso_11898() {
        // Classic CAN maxima: 29-bit id, 8 bytes: 131 bits, 160 with worst-case stuffing;
        // 11-bit id, 8 bytes: 111 and 135.
        assert_eq!(frame_bits(true, 8), (131.0, 160.0));
        assert_eq!(frame_bits(false, 8), (111.0, 135.0));
        assert_eq!(frame_bits(true, 3).0, 91.0);
    }
}
