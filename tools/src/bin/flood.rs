//! `flood`: the master link under a junk flood (issue 11). Starts the `gateway` next to this
//! program in demo mode, engages FOLLOW from an in-process master over loopback UDP, floods
//! the port with wrongly tagged datagrams at each `--rate` for `--seconds`, and reports
//! whether FOLLOW held (no disengagement). The figure in docs/link.md:
//! `cargo run --release -p tools --bin flood -- --seconds 60 --rate 200000`.

use clap::Parser;
use std::process::ExitCode;
use tools::flood::{FloodConfig, run};

/// Flood the gateway's master link with junk while FOLLOW runs; report whether it held.
#[derive(Debug, Parser)]
#[command(name = "flood", version, about, long_about)]
struct Args {
    /// Junk duration per rate, s, in [1, 3600].
    #[arg(long, default_value_t = 60.0)]
    seconds: f64,
    /// Junk rates to try, datagrams per second, each in [1, 1e7] (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "200000")]
    rate: Vec<f64>,
    /// Junk sender threads.
    #[arg(long, default_value_t = 1)]
    senders: usize,
    /// UDP port of the gateway on 127.0.0.1.
    #[arg(long, default_value_t = 47890)]
    port: u16,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let check = |name, v, lo, hi| gateway::config::within(name, v, lo, hi);
    if let Err(e) = check("--seconds", args.seconds, 1.0, 3600.0)
        .and_then(|()| {
            args.rate
                .iter()
                .try_for_each(|r| check("--rate", *r, 1.0, 1e7))
        })
        .and_then(|()| check("--senders", args.senders as f64, 1.0, 16.0))
    {
        eprintln!("flood: {e}");
        return ExitCode::from(2);
    }
    let Some(gateway) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|d| d.join("gateway")))
    else {
        eprintln!("flood: cannot find the gateway binary");
        return ExitCode::FAILURE;
    };
    let mut all_held = true;
    for rate in &args.rate {
        let cfg = FloodConfig {
            gateway: gateway.clone(),
            dir: std::env::temp_dir().join(format!("flood-{}", std::process::id())),
            seconds: args.seconds,
            rate: *rate,
            senders: args.senders,
            port: args.port,
        };
        match run(&cfg) {
            Ok(r) => {
                println!(
                    "junk {:.0}/s asked, {:.0}/s sent for {:.1} s ({} datagrams): FOLLOW {} \
                     (engaged {}, disengaged {}); gateway processed {} junk ({:.0}/s), {} lost in the kernel; master {} sent, {} accepted",
                    rate,
                    r.rate(),
                    r.junk_seconds,
                    r.junk_sent,
                    if r.held() { "held" } else { "did NOT hold" },
                    r.engaged,
                    r.disengaged,
                    r.rejected,
                    r.rejected as f64 / r.junk_seconds.max(1e-9),
                    r.junk_sent.saturating_sub(r.rejected),
                    r.master_sent,
                    r.accepted
                );
                println!("  {}", r.summary);
                all_held &= r.held();
            }
            Err(e) => {
                eprintln!("{e}");
                return ExitCode::FAILURE;
            }
        }
    }
    if all_held {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(3)
    }
}
