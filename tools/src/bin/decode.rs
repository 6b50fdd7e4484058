//! `decode`: decode a `candump -L` log (ours or one taken with can-utils' candump) through
//! tractor.dbc into a readable table: time, interface, identifier, message, source, values.

use clap::Parser;
use dbc::candump::parse_record;
use dbc::decoder::decode;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;

/// Decode a candump -L log through tractor.dbc.
///
/// Reads FILE (or standard input with `-`), one `(time) iface id#data` line per frame, and
/// prints one line per frame with the message name, source and destination addresses and every
/// signal in physical units; J1939 "not available" and "error" values print as n/a and error.
/// Frames that are not in tractor.dbc print as `?` and are counted.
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
    /// Exit non-zero if any frame is not a message of tractor.dbc.
    #[arg(long)]
    strict: bool,
}

fn main() {
    let args = Args::parse();
    match run(&args) {
        Ok(unknown) if args.strict && unknown > 0 => {
            eprintln!("decode: {unknown} frame(s) not in tractor.dbc");
            std::process::exit(2);
        }
        Ok(_) => {}
        Err(e) => {
            eprintln!("decode: {e}");
            std::process::exit(1);
        }
    }
}

fn run(args: &Args) -> Result<u64, String> {
    let reader: Box<dyn BufRead> = if args.file.as_os_str() == "-" {
        Box::new(BufReader::new(std::io::stdin()))
    } else {
        Box::new(BufReader::new(
            std::fs::File::open(&args.file).map_err(|e| format!("{}: {e}", args.file.display()))?,
        ))
    };
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut unknown = 0u64;
    let mut bad_lines = 0u64;
    let mut stats: Vec<(&'static str, u64, f64, f64)> = Vec::new();
    for (i, line) in reader.lines().enumerate() {
        let line = line.map_err(|e| e.to_string())?;
        if line.trim().is_empty() {
            continue;
        }
        let rec = match parse_record(i + 1, line.trim()) {
            Ok(r) => r,
            Err(e) => {
                bad_lines += 1;
                eprintln!("decode: {e}");
                continue;
            }
        };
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
                unknown += 1;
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
        let _ = writeln!(out, "{:<16} {:>8}", "not in dbc", unknown);
        let _ = writeln!(out, "{:<16} {:>8}", "bad lines", bad_lines);
    }
    Ok(unknown)
}
