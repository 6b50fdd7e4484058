//! `scenario`: run the paper's scenarios closed-loop (gateway control loop + plant-vcan) in
//! lockstep over the embedded bus, print our figures beside the paper's, write CSV and plots.
//! With `--iface`, plant-vcan, gateway and master-sim run as three processes in lockstep on
//! that SocketCAN interface instead (`tools::processes`), and `--compare` checks their CSVs
//! against the in-process run's.

use clap::{Parser, ValueEnum};
use gateway::config::FollowLaw;
use gateway::link::Key;
use gateway::lockstep::trace_csv;
use plant_vcan::lockstep::truth_csv;
use std::path::{Path, PathBuf};
use tools::fleet_files::write_fleet_files;
use tools::fleet_monte_carlo::{self as fleet_mc, arrivals};
use tools::fleet_runner::{BUILTIN_FLEET, FleetScenario, min_pairwise, run_fleet};
use tools::fleet_scale;
use tools::master::master_csv;
use tools::metrics::{follow_metrics, goto_metrics, samples, slot_distance_m};
use tools::monte_carlo::{randomised, run_many, summarise};
use tools::plot::{follow_plots, goto_plots};
use tools::processes::{
    RunCsvs, RunFiles, first_difference, fresh_dir, parse_master_csv, parse_trace_csv,
    parse_truth_csv, run_lockstep_processes,
};
use tools::report::{borrow, follow_rows, goto_rows, samples_csv, table};
use tools::runner::{RunOptions, RunOutput, bench_key, run_embedded};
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
/// goto-pathchange (Fig. 12), or a scenario TOML file; `monte-carlo` (the pair's crossings).
/// The fleet (issue 13): formation, fleet-crossing, formation-join-leave (or a fleet TOML file
/// with `[[slaves]]`),
/// `fleet-monte-carlo` (randomised runs of 3-5 vehicles), `fleet-scale` (wall time per
/// simulated second for N slaves).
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
    /// Run plant-vcan, gateway and master-sim (found next to this program) as three processes
    /// in lockstep on this SocketCAN interface (e.g. vcan0) and loopback UDP, with a fresh
    /// link key, instead of in process.
    #[arg(long, value_name = "IFACE", conflicts_with_all = ["insecure", "runs"])]
    iface: Option<String>,
    /// With --iface: also run in process and check that the plant truth, gateway trace and
    /// master truth CSVs are identical; exit non-zero if not.
    #[arg(long, requires = "iface")]
    compare: bool,
    /// Monte Carlo: number of randomised crossings (scenario `monte-carlo`, or a GOTO scenario
    /// as the base). Run i uses seed `seed + i`.
    #[arg(long)]
    runs: Option<u64>,
    /// Monte Carlo: first seed (repeat one run with `--seed N --runs 1`).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Monte Carlo: exit non-zero if any run touches the master, or fails to engage, pass the
    /// crossing or reach its target (the fleet's: any two vehicles touch, or a slave does not
    /// arrive).
    #[arg(long)]
    assert_no_contact: bool,
    /// Monte Carlo: exit non-zero if any run disengages by a read-back check (transmit
    /// confirmation, actuator plausibility, operator override): a false trip.
    #[arg(long)]
    assert_no_false_trips: bool,
    /// Do not write plots.
    #[arg(long)]
    no_plots: bool,
    /// fleet-scale: the numbers of slaves to time.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8,16,32")]
    slaves: Vec<usize>,
    /// fleet-scale: simulated seconds per run (after the 1 s before the command).
    #[arg(long, default_value_t = 30.0)]
    seconds: f64,
    /// fleet-scale: rounds per N (the fastest is reported).
    #[arg(long, default_value_t = 1)]
    rounds: usize,
    /// Monte Carlo: worker threads (0 = one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Command profile of the gateway: j1939-direct (TSC1 + TC1 + AGSC) or isobus-tecu
    /// (Machine Selected Speed Command to the plant's tractor ECU + AGSC). Default: the
    /// scenario's (j1939-direct). Output files of isobus-tecu runs carry the suffix
    /// `-isobus-tecu`.
    #[arg(long, value_name = "PROFILE")]
    command_profile: Option<gateway::command::profile::CommandProfile>,
}

fn main() {
    let args = Args::parse();
    if let Err(e) = run(&args) {
        eprintln!("scenario: {e}");
        std::process::exit(1);
    }
}

fn progress_bar(runs: u64) -> Result<indicatif::ProgressBar, String> {
    let bar = indicatif::ProgressBar::new(runs);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{bar:40} {pos}/{len} runs, {elapsed} elapsed, eta {eta}",
        )
        .map_err(|e| e.to_string())?,
    );
    Ok(bar)
}

/// A fleet scenario: its figures, one CSV per vehicle, the pairs' distances, plots.
fn fleet(args: &Args) -> Result<(), String> {
    let sc = FleetScenario::load(&args.scenario).map_err(|e| e.to_string())?;
    let started = std::time::Instant::now();
    let out = run_fleet(&sc, &RunOptions::default()).map_err(|e| e.to_string())?;
    let wall = started.elapsed().as_secs_f64();
    eprintln!(
        "{}: {} slaves, {:.0} simulated s in {wall:.2} s wall",
        sc.name,
        sc.slaves.len(),
        sc.duration_s + sc.command_at_s
    );
    for p in write_fleet_files(&args.out, &sc, &out, !args.no_plots)? {
        eprintln!("wrote {}", p.display());
    }
    for (s, lane) in sc.slaves.iter().zip(&out.lanes) {
        let m_sc = sc.lane(s);
        if s.command_at_s.is_some() || s.leave.is_some() {
            println!("{}", joined_and_left(&m_sc, lane));
            continue;
        }
        let smp = samples(&m_sc, lane);
        match s.command {
            Command::Follow { .. } => {
                let m = follow_metrics(&smp);
                println!(
                    "{}: RMS lateral {:.3} m, RMS spacing {:.3} m",
                    s.id, m.rms_lateral_m, m.rms_spacing_m
                );
            }
            Command::Goto { .. } => {
                let arrived = lane
                    .transitions
                    .iter()
                    .find(|(_, t)| t == "disengaged: GOTO target reached")
                    .map_or("not arrived".to_owned(), |(t, _)| {
                        format!("arrived at {:.1} s", t - sc.command_at_s)
                    });
                println!("{}: {arrived}", s.id);
            }
        }
    }
    let (engaged, arrived) = arrivals(&sc, &out);
    if let Some((d, t, a, b)) = min_pairwise(&out, 0.0) {
        println!(
            "closest approach of any two vehicles: {d:.2} m at {:.1} s ({a} - {b}); contact {} m",
            t - sc.command_at_s,
            sc.contact_m
        );
        if d < sc.contact_m {
            return Err(format!("{a} and {b} touched ({d:.2} m)"));
        }
    }
    println!(
        "slaves engaged {engaged} of {n}, arrived (GOTO) {arrived}",
        n = sc.slaves.len()
    );
    Ok(())
}

/// Within this of its slot a joining slave counts as in it, m.
const IN_SLOT_M: f64 = 0.5;

/// The first time from step `from` on at which the slave of `lane` is within [`IN_SLOT_M`] of
/// the slot of `command` (a FOLLOW), s after the start.
fn in_slot_at(lane: &RunOutput, from: usize, command: Command) -> Option<f64> {
    let Command::Follow {
        distance_m,
        angle_deg,
    } = command
    else {
        return None;
    };
    lane.master
        .iter()
        .zip(&lane.plant)
        .skip(from)
        .find(|(m, p)| slot_distance_m(m, p.state.x, p.state.y, distance_m, angle_deg) < IN_SLOT_M)
        .map(|(m, _)| m.t)
}

/// What a slave that joined later or left did (times after the start): when it engaged and
/// was in its slot, its FOLLOW figures from then while its first command was in force, and
/// where its second left it.
fn joined_and_left(sc: &Scenario, lane: &RunOutput) -> String {
    let id = sc.name.rsplit('/').next().unwrap_or_default();
    let step = |t: f64| (t / sc.dt_s).round() as usize;
    let mut text = match lane.transitions.iter().find(|(_, t)| t == "engaged") {
        Some((t, _)) => format!("{id}: engaged at {t:.1} s"),
        None => return format!("{id}: never engaged"),
    };
    let until = sc.leave.map_or(f64::INFINITY, |l| l.at_s);
    if let Some(t_in) =
        in_slot_at(lane, step(sc.command_time_s()), sc.command).filter(|t| *t < until)
    {
        let t0 = sc.command_at_s;
        let smp: Vec<_> = samples(sc, lane)
            .into_iter()
            .filter(|x| x.t + t0 >= t_in && x.t + t0 < until)
            .collect();
        let m = follow_metrics(&smp);
        text.push_str(&format!(
            ", in its slot at {t_in:.1} s (within {IN_SLOT_M} m); from then RMS lateral {:.3} m, RMS spacing {:.3} m",
            m.rms_lateral_m, m.rms_spacing_m
        ));
    }
    let Some(leave) = sc.leave else { return text };
    text.push_str(&format!("; second command at {:.1} s: ", leave.at_s));
    match leave.command {
        Command::Goto { x, y, .. } => {
            let arrived = lane
                .transitions
                .iter()
                .find(|(_, t)| t == "disengaged: GOTO target reached");
            let end = lane.plant.last().map(|p| p.state);
            match (arrived, end) {
                (Some((t, _)), Some(e)) => text.push_str(&format!(
                    "GOTO, arrived at {t:.1} s, {:.2} m from its spot",
                    (e.x - x).hypot(e.y - y)
                )),
                _ => text.push_str("GOTO, not arrived"),
            }
        }
        Command::Follow {
            distance_m,
            angle_deg,
        } => {
            let t_in = in_slot_at(lane, step(leave.at_s), leave.command)
                .map_or("never in that slot".to_owned(), |t| {
                    format!("in that slot at {t:.1} s")
                });
            let off = lane
                .master
                .last()
                .zip(lane.plant.last())
                .map_or(f64::NAN, |(m, p)| {
                    slot_distance_m(m, p.state.x, p.state.y, distance_m, angle_deg)
                });
            text.push_str(&format!(
                "FOLLOW {distance_m} m at {angle_deg} deg, {t_in}, {off:.3} m off it at the end"
            ));
        }
    }
    text
}

fn fleet_monte_carlo(args: &Args) -> Result<(), String> {
    let runs = args.runs.unwrap_or(1000);
    let bar = progress_bar(runs)?;
    let started = std::time::Instant::now();
    let all = fleet_mc::run_many_on(args.threads, args.seed, runs, None, |i| bar.set_position(i))
        .map_err(|e| e.to_string())?;
    bar.finish();
    let wall = started.elapsed().as_secs_f64();
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let csv = args.out.join("fleet-monte-carlo.csv");
    std::fs::write(&csv, fleet_mc::runs_csv(&all))
        .map_err(|e| format!("{}: {e}", csv.display()))?;
    if let [one] = all.as_slice() {
        // A single run (`--seed N --runs 1`): its CSVs and plots, to look into it.
        let sc = fleet_mc::randomised(one.seed).map_err(|e| e.to_string())?;
        let out = run_fleet(&sc, &RunOptions::default()).map_err(|e| e.to_string())?;
        for p in write_fleet_files(&args.out, &sc, &out, !args.no_plots)? {
            eprintln!("wrote {}", p.display());
        }
    }
    let summary = fleet_mc::summarise(&all);
    eprintln!(
        "{runs} runs in {wall:.1} s wall on {} threads; per-run results in {}",
        if args.threads == 0 {
            rayon::current_num_threads()
        } else {
            args.threads
        },
        csv.display()
    );
    println!("{summary}");
    if args.assert_no_contact && summary.contacts > 0 {
        return Err(format!(
            "{} of {} runs with a contact",
            summary.contacts, summary.runs
        ));
    }
    // Issue 24: a slave that does not arrive fails the assertion too.
    if args.assert_no_contact && summary.arrived < summary.slaves {
        return Err(format!(
            "{} of {} slaves did not arrive within the run",
            summary.slaves - summary.arrived,
            summary.slaves
        ));
    }
    Ok(())
}

fn fleet_scale(args: &Args) -> Result<(), String> {
    println!("| slaves | simulated s | wall s | wall ms per simulated s | per slave |");
    println!("|---:|---:|---:|---:|---:|");
    for &n in &args.slaves {
        let r = fleet_scale::measure(n, args.seconds, args.rounds).map_err(|e| e.to_string())?;
        println!(
            "| {} | {:.0} | {:.2} | {:.1} | {:.2} |",
            r.slaves,
            r.simulated_s,
            r.wall_s,
            r.ms_per_simulated_s(),
            r.ms_per_simulated_s_per_slave()
        );
    }
    Ok(())
}

fn monte_carlo(args: &Args) -> Result<(), String> {
    let base_name = if args.scenario == "monte-carlo" {
        "goto-slowdown"
    } else {
        args.scenario.as_str()
    };
    let base = Scenario::load(base_name).map_err(|e| e.to_string())?;
    let runs = args.runs.unwrap_or(1000);
    let bar = progress_bar(runs)?;
    let started = std::time::Instant::now();
    let all = run_many(&base, args.seed, runs, None, |i| bar.set_position(i))
        .map_err(|e| e.to_string())?;
    bar.finish();
    let wall = started.elapsed().as_secs_f64();
    std::fs::create_dir_all(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    let csv = args.out.join("monte-carlo.csv");
    let mut text = String::from(
        "seed,crossing_deg,master_mps,lead_s,closest_m,closest_at_s,risk_at_closest,min_speed_mps,contact,engaged,passed_crossing,reached_target\n",
    );
    for r in &all {
        let m = &r.metrics;
        text.push_str(&format!(
            "{},{:.2},{:.3},{:.2},{:.4},{:.2},{:.4},{:.3},{},{},{},{}\n",
            r.seed,
            r.crossing_deg,
            r.master_mps,
            r.lead_s,
            m.closest_m,
            m.closest_at_s,
            m.risk_at_closest,
            m.min_speed_mps,
            u8::from(m.contact),
            u8::from(r.engaged),
            u8::from(r.passed_crossing),
            u8::from(r.reached_target)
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
    if args.assert_no_false_trips && summary.read_back_trips > 0 {
        return Err(format!(
            "{} read-back disengagements (false trips) in {} runs",
            summary.read_back_trips, summary.runs
        ));
    }
    if args.assert_no_contact {
        // No contact, and every run engaged, passed the crossing and reached its target.
        summary.check()?;
    }
    Ok(())
}

/// Run `sc` with `law` as three processes on `iface`; the outputs read back from their CSVs,
/// and whether they equal the in-process run's (with `--compare`).
fn run_processes(
    args: &Args,
    iface: &str,
    sc: &Scenario,
    law: FollowLaw,
    stem: &str,
) -> Result<(RunOutput, Option<bool>), String> {
    let exe = std::env::current_exe().map_err(|e| format!("current executable: {e}"))?;
    let bin_dir = exe
        .parent()
        .ok_or_else(|| format!("{} has no parent directory", exe.display()))?;
    let dir = fresh_dir(stem).map_err(|e| e.to_string())?;
    let files = RunFiles::in_dir(&dir);
    let csvs = run_lockstep_processes(bin_dir, &args.scenario, sc, law, iface, &files)
        .map_err(|e| format!("{stem} over {iface}: {e}"))?;
    eprintln!(
        "{stem}: plant-vcan, gateway and master-sim on {iface}; their files in {}",
        dir.display()
    );
    let out = RunOutput {
        master: parse_master_csv(&csvs.master).map_err(|e| e.to_string())?,
        plant: parse_truth_csv(&csvs.plant).map_err(|e| e.to_string())?,
        gateway: parse_trace_csv(&csvs.gateway).map_err(|e| e.to_string())?,
        frames: Vec::new(),
        transitions: Vec::new(),
        replies: 0,
        link_events: Vec::new(),
        reissued: 0,
        report: Default::default(),
    };
    let same = if args.compare {
        Some(compare(sc, law, &files.key, &csvs, stem, iface)?)
    } else {
        None
    };
    Ok((out, same))
}

/// Run `sc` in process with the processes' key and report, per CSV, whether it is identical.
fn compare(
    sc: &Scenario,
    law: FollowLaw,
    key: &Path,
    csvs: &RunCsvs,
    stem: &str,
    iface: &str,
) -> Result<bool, String> {
    let key = Key::load(key).map_err(|e| e.to_string())?;
    let opts = RunOptions {
        law,
        key: Some(key),
        ..RunOptions::default()
    };
    let reference = run_embedded(sc, &opts).map_err(|e| e.to_string())?;
    let mut all = true;
    for (what, ours, theirs) in [
        ("plant truth", &csvs.plant, truth_csv(&reference.plant)),
        (
            "gateway trace",
            &csvs.gateway,
            trace_csv(&reference.gateway),
        ),
        ("master truth", &csvs.master, master_csv(&reference.master)),
    ] {
        match first_difference(ours, &theirs) {
            None => eprintln!(
                "{stem}: {what}: {} lines identical to the in-process run's",
                ours.lines().count()
            ),
            Some((line, a, b)) => {
                all = false;
                eprintln!(
                    "{stem}: {what} DIFFERS from the in-process run's at line {line}:\n  {iface}: {a}\n  in-process: {b}"
                );
            }
        }
    }
    Ok(all)
}

fn is_fleet(name: &str) -> bool {
    BUILTIN_FLEET.iter().any(|(n, _)| *n == name)
        || (name.ends_with(".toml")
            && dbc::side_file::read_to_string(Path::new(name), dbc::side_file::FileKind::Scenario)
                .is_ok_and(|t| t.contains("[[slaves]]")))
}

/// Most Monte Carlo runs, fleet-scale slaves, rounds and worker threads.
const MAX_RUNS: u64 = 10_000_000;
const MAX_SLAVES: usize = 1024;
const MAX_ROUNDS: usize = 1000;
const MAX_THREADS: usize = 1024;

/// Every numeric option within its range before anything runs (a value outside is a one-line
/// error naming the option and the value, never a panic, a hang or a silent no-op: `--runs 0`
/// would pass `--assert-no-contact` with nothing run).
fn check_args(args: &Args) -> Result<(), String> {
    let count = |name: &str, v: u64, min: u64, max: u64| {
        if (min..=max).contains(&v) {
            Ok(())
        } else {
            Err(format!("{name} = {v} is outside [{min}, {max}]"))
        }
    };
    if let Some(r) = args.runs {
        count("--runs", r, 1, MAX_RUNS)?;
    }
    gateway::config::within("--seconds", args.seconds, 0.01, 1e5).map_err(|e| e.to_string())?;
    count("--rounds", args.rounds as u64, 1, MAX_ROUNDS as u64)?;
    count("--threads", args.threads as u64, 0, MAX_THREADS as u64)?;
    if args.slaves.is_empty() {
        return Err("--slaves: give at least one number of slaves".into());
    }
    for &n in &args.slaves {
        count("--slaves", n as u64, 1, MAX_SLAVES as u64)?;
    }
    Ok(())
}

fn run(args: &Args) -> Result<(), String> {
    check_args(args)?;
    let fleet_run = matches!(args.scenario.as_str(), "fleet-monte-carlo" | "fleet-scale")
        || is_fleet(&args.scenario);
    if fleet_run && args.iface.is_some() {
        return Err("--iface runs one pair's scenario, not a fleet".into());
    }
    match args.scenario.as_str() {
        "fleet-monte-carlo" => return fleet_monte_carlo(args),
        "fleet-scale" => return fleet_scale(args),
        name if is_fleet(name) => return fleet(args),
        _ => {}
    }
    if args.scenario == "monte-carlo" || args.runs.is_some() {
        if args.iface.is_some() {
            return Err("--iface runs one scenario, not a Monte Carlo".into());
        }
        return monte_carlo(args);
    }
    let mut sc = Scenario::load(&args.scenario).map_err(|e| e.to_string())?;
    if let Some(p) = args.command_profile {
        sc.command_profile = p;
    }
    let suffix = match sc.command_profile {
        gateway::command::profile::CommandProfile::J1939Direct => String::new(),
        p => format!("-{p}"),
    };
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
    let stem_of = |name: &str| match sc.command {
        Command::Follow { .. } => format!("{}-{name}{suffix}", sc.name),
        Command::Goto { .. } => format!("{}{suffix}", sc.name),
    };
    // The series of a run and its CSV: (samples, CSV path, seconds spent writing it).
    let series_of = |out: &RunOutput, stem: &str| -> Result<_, String> {
        let s = samples(&sc, out);
        let csv = args.out.join(format!("{stem}.csv"));
        let csv_started = std::time::Instant::now();
        std::fs::write(&csv, samples_csv(&s)).map_err(|e| format!("{}: {e}", csv.display()))?;
        Ok((s, csv, csv_started.elapsed().as_secs_f64()))
    };
    // In process, the laws' runs are independent: one on each core, each with its series and
    // CSV (the same runs and files as one after the other; printed in order below).
    type Embedded = (RunOutput, f64, (Vec<tools::metrics::Sample>, PathBuf, f64));
    let embedded: Vec<Result<Embedded, String>> = if args.iface.is_none() {
        use rayon::prelude::*;
        laws.par_iter()
            .map(|&(name, law)| {
                let started = std::time::Instant::now();
                let opts = RunOptions {
                    law,
                    key: key.clone(),
                    ..RunOptions::default()
                };
                let out = run_embedded(&sc, &opts).map_err(|e| e.to_string())?;
                let wall = started.elapsed().as_secs_f64();
                let series = series_of(&out, &stem_of(name))?;
                Ok((out, wall, series))
            })
            .collect()
    } else {
        Vec::new()
    };
    let mut rows = Vec::new();
    let mut series = Vec::new();
    let mut differ = Vec::new();
    let mut embedded = embedded.into_iter();
    for (name, law) in laws {
        let stem = stem_of(name);
        let started = std::time::Instant::now();
        let (out, wall, (s, csv, csv_s)) = match &args.iface {
            Some(iface) => {
                let (out, same) = run_processes(args, iface, &sc, law, &stem)?;
                if same == Some(false) {
                    differ.push(stem.clone());
                }
                let wall = started.elapsed().as_secs_f64();
                let series = series_of(&out, &stem)?;
                (out, wall, series)
            }
            None => embedded.next().ok_or_else(|| format!("{stem}: no run"))??,
        };
        eprintln!(
            "{stem}: {} steps in {wall:.2} s wall ({:.0} simulated s per wall s); series in {} (csv {csv_s:.4} s)",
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
        let plot_name = format!("{}{suffix}", sc.name);
        let written = match (sc.command, series.as_slice()) {
            (Command::Follow { .. }, [smc, pd]) => follow_plots(&args.out, &plot_name, smc, pd),
            (Command::Follow { .. }, [one]) => follow_plots(&args.out, &plot_name, one, &[]),
            (_, [one, ..]) => goto_plots(&args.out, &plot_name, &sc.figure, one),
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
            &format!(
                "{} ({}, {}), ours beside the paper's",
                sc.name, sc.figure, sc.command_profile
            ),
            &borrow(&rows)
        )
    );
    if !differ.is_empty() {
        return Err(format!(
            "the process run over {} differs from the in-process run: {}",
            args.iface.as_deref().unwrap_or("?"),
            differ.join(", ")
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(a: &[&str]) -> Result<Args, clap::Error> {
        Args::try_parse_from(std::iter::once("scenario").chain(a.iter().copied()))
    }

    #[test]
    fn iface_and_compare_parse() {
        let a = parse(&["follow", "--iface", "vcan0", "--compare"]).unwrap();
        assert_eq!(a.iface.as_deref(), Some("vcan0"));
        assert!(a.compare);
        let a = parse(&["follow"]).unwrap();
        assert_eq!(a.iface, None);
        assert!(!a.compare);
    }

    #[test]
    fn compare_needs_iface_and_iface_excludes_insecure_and_runs() {
        assert!(parse(&["follow", "--compare"]).is_err());
        assert!(parse(&["follow", "--iface", "vcan0", "--insecure"]).is_err());
        assert!(parse(&["goto-slowdown", "--iface", "vcan0", "--runs", "3"]).is_err());
    }

    #[test]
    fn fleet_names_are_fleets_and_scale_takes_a_list() {
        assert!(is_fleet("formation") && is_fleet("fleet-crossing"));
        assert!(is_fleet("formation-join-leave"));
        assert!(!is_fleet("follow") && !is_fleet("monte-carlo"));
        let a = parse(&["fleet-scale", "--slaves", "1,4,9"]).unwrap();
        assert_eq!(a.slaves, [1, 4, 9]);
        let a = parse(&["fleet-monte-carlo", "--iface", "vcan0"]).unwrap();
        assert!(run(&a).unwrap_err().contains("fleet"));
    }

    #[test]
    fn monte_carlo_over_an_interface_is_refused() {
        let a = parse(&["monte-carlo", "--iface", "vcan0"]).unwrap();
        let e = run(&a).unwrap_err();
        assert!(e.contains("Monte Carlo"), "{e}");
    }
}
