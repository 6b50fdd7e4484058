//! `decode`: decode a `candump -L` log (ours or one taken with can-utils' candump) through
//! tractor.dbc into a readable table: time, interface, identifier, message, source, values.

use clap::Parser;
use dbc::candump::parse_record;
use dbc::decoder::decode;
use std::io::{BufRead, BufReader, Write};
use tools::log_lines::{Line, Lines, MAX_LINE};

/// Malformed lines reported one by one; the rest are counted.
const MAX_LINE_MESSAGES: u64 = 20;
use std::path::PathBuf;

/// Decode a candump -L log through tractor.dbc.
///
/// Reads FILE (or standard input with `-`), one `(time) iface id#data` line per frame, and
/// prints one line per frame with the message name, source and destination addresses and every
/// signal in physical units; J1939 "not available" and "error" values print as n/a and error.
/// Frames that are not in tractor.dbc print as `?` and are counted. Lines that are not UTF-8,
/// longer than 1024 bytes or not a candump -L record are skipped with their line number (the
/// first 20, then a count); the rest still decodes and the summary still prints.
#[derive(Debug, Parser)]
#[command(name = "decode", version, about, long_about)]
struct Args {
    /// candump -L log file, or - for standard input.
    file: PathBuf,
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
    /// Frames whose identifier is not in tractor.dbc.
    unknown: u64,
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
            kinds.push(format!("{} frame(s) not in tractor.dbc", self.unknown));
        }
        (!kinds.is_empty()).then(|| format!("--strict: {}", kinds.join(", ")))
    }
}

fn main() {
    let args = Args::parse();
    match run(&args) {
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

fn run(args: &Args) -> Result<Skipped, String> {
    let reader: Box<dyn BufRead> = if args.file.as_os_str() == "-" {
        Box::new(BufReader::new(std::io::stdin()))
    } else {
        Box::new(BufReader::new(
            std::fs::File::open(&args.file).map_err(|e| format!("{}: {e}", args.file.display()))?,
        ))
    };
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut skipped = Skipped::default();
    let mut told = 0u64;
    let tell = |told: &mut u64, what: String| {
        *told += 1;
        if *told <= MAX_LINE_MESSAGES {
            eprintln!("decode: {what}; skipped");
        }
    };
    let mut lines = Lines::new(reader);
    let mut stats: Vec<(&'static str, u64, f64, f64)> = Vec::new();
    let (mut bits, mut bits_worst, mut t_first, mut t_last) =
        (0.0, 0.0, f64::INFINITY, f64::NEG_INFINITY);
    while let Some((no, line)) = lines.next_line().map_err(|e| e.to_string())? {
        let line = match line {
            Line::Text(l) => l,
            Line::NotUtf8 => {
                skipped.not_utf8 += 1;
                tell(&mut told, format!("line {no}: not UTF-8"));
                continue;
            }
            Line::TooLong(n) => {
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
        let rec = match parse_record(no, line.trim()) {
            Ok(r) => r,
            Err(e) => {
                skipped.bad_record += 1;
                tell(&mut told, e.to_string());
                continue;
            }
        };
        let (b, bw) = frame_bits(rec.frame.is_extended(), rec.frame.len());
        bits += b;
        bits_worst += bw;
        t_first = t_first.min(rec.time_s);
        t_last = t_last.max(rec.time_s);
        match decode(&rec.frame) {
            Ok(d) => {
                if !args.only.is_empty() && !args.only.iter().any(|n| n == d.message.name) {
                    continue;
                }
                match stats.iter_mut().find(|s| s.0 == d.message.name) {
                    Some(s) => {
                        s.1 += 1;
                        s.3 = rec.time_s;
                    }
                    None => stats.push((d.message.name, 1, rec.time_s, rec.time_s)),
                }
                let _ = writeln!(
                    out,
                    "{:>17.6} {} {:08X} {d}",
                    rec.time_s,
                    rec.iface,
                    rec.frame.id()
                );
            }
            Err(e) => {
                skipped.unknown += 1;
                if args.only.is_empty() {
                    let _ = writeln!(
                        out,
                        "{:>17.6} {} {:08X} ? ({e})",
                        rec.time_s,
                        rec.iface,
                        rec.frame.id()
                    );
                }
            }
        }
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
        for (name, n, t0, t1) in &stats {
            let rate = if *n > 1 && t1 > t0 {
                (*n - 1) as f64 / (t1 - t0)
            } else {
                0.0
            };
            let _ = writeln!(out, "{name:<16} {n:>8} {rate:>10.2}");
        }
        let _ = writeln!(out, "{:<16} {:>8}", "not in dbc", skipped.unknown);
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
    Ok(skipped)
}

#[cfg(test)]
mod tests {
    use super::frame_bits;

    #[test]
    fn frame_lengths_match_iso_11898() {
        // Classic CAN maxima: 29-bit id, 8 bytes: 131 bits, 160 with worst-case stuffing;
        // 11-bit id, 8 bytes: 111 and 135.
        assert_eq!(frame_bits(true, 8), (131.0, 160.0));
        assert_eq!(frame_bits(false, 8), (111.0, 135.0));
        assert_eq!(frame_bits(true, 3).0, 91.0);
    }
}
