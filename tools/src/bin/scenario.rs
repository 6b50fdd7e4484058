//! `scenario`: run the paper's scenarios closed-loop (gateway control loop + plant-vcan) in
//! lockstep over the embedded bus, print our figures beside the paper's, write CSV and plots.

use clap::{Parser, ValueEnum};
use gateway::config::FollowLaw;
use std::path::PathBuf;
use tools::metrics::{follow_metrics, goto_metrics, samples};
use tools::monte_carlo::{randomised, run_many, summarise};
use tools::plot::{follow_plots, goto_plots};
use tools::report::{borrow, follow_rows, goto_rows, samples_csv, table};
use tools::runner::{RunOptions, bench_key, run_embedded};
use tools::scenario::{Command, Scenario};

#[derive(Debug, Clone, Copy, ValueEnum, PartialEq, Eq)]
enum Law {
    /// Sliding mode (Eqs. 5-13).
    Smc,
    /// PD baseline (Eqs. 29-30).
    Pd,
    /// Both, one after the other (the Fig. 13 comparison).
    Both,
}

/// Run a scenario of the seed paper closed-loop and compare with the paper's figures.
///
/// Scenarios: follow (Fig. 13), goto-static (Fig. 8), goto-slowdown (Fig. 10),
/// goto-pathchange (Fig. 12), or a scenario TOML file.
#[derive(Debug, Parser)]
#[command(name = "scenario", version, about, long_about)]
struct Args {
    /// Scenario name or TOML file.
    scenario: String,
    /// FOLLOW controller.
    #[arg(long, value_enum, default_value = "both")]
    controller: Law,
    /// Output directory for CSV and plots.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// Run over the embedded bus without link authentication (plain datagrams).
    #[arg(long)]
    insecure: bool,
    /// Monte Carlo: number of randomised crossings (scenario `monte-carlo`, or a GOTO scenario
    /// as the base). Run i uses seed `seed + i`.
    #[arg(long)]
    runs: Option<u64>,
    /// Monte Carlo: first seed (repeat one run with `--seed N --runs 1`).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Monte Carlo: exit non-zero if any run touches the master.
    #[arg(long)]
    assert_no_contact: bool,
    /// Do not write plots.
    #[arg(long)]
    no_plots: bool,
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("scenario: {e}");
        std::process::exit(1);
    }
}

fn monte_carlo(args: &Args) -> Result<(), String> {
    let base_name = if args.scenario == "monte-carlo" {
        "goto-slowdown"
    } else {
        args.scenario.as_str()
    };
    let base = Scenario::load(base_name).map_err(|e| e.to_string())?;
    let runs = args.runs.unwrap_or(1000);
    let bar = indicatif::ProgressBar::new(runs);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} runs, {elapsed} elapsed, eta {eta}",
        )
        .map_err(|e| e.to_string())?,
    );
    let started = std::time::Instant::now();
    let all = run_many(&base, args.seed, runs, None, |i| bar.set_position(i))
        .map_err(|e| e.to_string())?;
    bar.finish();
    let wall = started.elapsed().as_secs_f64();
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let csv = args.out.join("monte-carlo.csv");
    let mut text = String::from(
        "seed,crossing_deg,master_mps,lead_s,closest_m,closest_at_s,risk_at_closest,min_speed_mps,contact\n",
    );
    for r in &all {
        let m = &r.metrics;
        text.push_str(&format!(
            "{},{:.2},{:.3},{:.2},{:.4},{:.2},{:.4},{:.3},{}\n",
            r.seed,
            r.crossing_deg,
            r.master_mps,
            r.lead_s,
            m.closest_m,
            m.closest_at_s,
            m.risk_at_closest,
            m.min_speed_mps,
            u8::from(m.contact)
        ));
    }
    std::fs::write(&csv, text).map_err(|e| format!("{}: {e}", csv.display()))?;
    if let ([one], false) = (all.as_slice(), args.no_plots) {
        // A single run (`--seed N --runs 1`): its time series and plots, to look into it.
        let sc = randomised(&base, one.seed);
        let out = run_embedded(&sc, &RunOptions::default()).map_err(|e| e.to_string())?;
        let s = samples(&sc, &out);
        let series = args.out.join(format!("{}.csv", sc.name));
        std::fs::write(&series, samples_csv(&s))
            .map_err(|e| format!("{}: {e}", series.display()))?;
        eprintln!("series in {}", series.display());
        for p in goto_plots(&args.out, &sc.name, "Monte Carlo", &s).map_err(|e| e.to_string())? {
            eprintln!("plot: {}", p.display());
        }
    }
    let summary = summarise(&all);
    eprintln!(
        "{runs} runs in {wall:.1} s wall; per-run results in {}",
        csv.display()
    );
    println!("{summary}");
    if args.assert_no_contact && summary.contacts > 0 {
        return Err(format!(
            "{} of {} runs touched the master",
            summary.contacts, summary.runs
        ));
    }
    Ok(())
}

fn run(args: &Args) -> Result<(), String> {
    if args.scenario == "monte-carlo" || args.runs.is_some() {
        return monte_carlo(args);
    }
    let sc = Scenario::load(&args.scenario).map_err(|e| e.to_string())?;
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let key = if args.insecure {
        None
    } else {
        Some(bench_key().map_err(|e| e.to_string())?)
    };
    let laws: Vec<(&str, FollowLaw)> = match (sc.command, args.controller) {
        (Command::Goto { .. }, _) => vec![("smc", FollowLaw::Smc)],
        (_, Law::Smc) => vec![("smc", FollowLaw::Smc)],
        (_, Law::Pd) => vec![("pd", FollowLaw::Pd)],
        (_, Law::Both) => vec![("smc", FollowLaw::Smc), ("pd", FollowLaw::Pd)],
    };
    let mut rows = Vec::new();
    let mut series = Vec::new();
    for (name, law) in laws {
        let opts = RunOptions {
            law,
            key: key.clone(),
            ..RunOptions::default()
        };
        let started = std::time::Instant::now();
        let out = run_embedded(&sc, &opts).map_err(|e| e.to_string())?;
        let wall = started.elapsed().as_secs_f64();
        let s = samples(&sc, &out);
        let stem = match sc.command {
            Command::Follow { .. } => format!("{}-{name}", sc.name),
            Command::Goto { .. } => sc.name.clone(),
        };
        let csv = args.out.join(format!("{stem}.csv"));
        std::fs::write(&csv, samples_csv(&s)).map_err(|e| format!("{}: {e}", csv.display()))?;
        eprintln!(
            "{stem}: {} steps in {wall:.2} s wall ({:.0} simulated s per wall s); series in {}",
            out.plant.len(),
            (sc.command_at_s + sc.duration_s) / wall.max(1e-9),
            csv.display()
        );
        match sc.command {
            Command::Follow { .. } => rows.extend(follow_rows(name, &follow_metrics(&s))),
            Command::Goto { .. } => rows.extend(goto_rows(&sc.name, &goto_metrics(&sc, &s))),
        }
        series.push(s);
    }
    if !args.no_plots {
        let written = match (sc.command, series.as_slice()) {
            (Command::Follow { .. }, [smc, pd]) => follow_plots(&args.out, &sc.name, smc, pd),
            (Command::Follow { .. }, [one]) => follow_plots(&args.out, &sc.name, one, &[]),
            (_, [one, ..]) => goto_plots(&args.out, &sc.name, &sc.figure, one),
            _ => Ok(Vec::new()),
        }
        .map_err(|e| e.to_string())?;
        for p in written {
            eprintln!("plot: {}", p.display());
        }
    }
    println!(
        "{}",
        table(
            &format!("{} ({}), ours beside the paper's", sc.name, sc.figure),
            &borrow(&rows)
        )
    );
    Ok(())
}
