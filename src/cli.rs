//! The `shoal` command line: argument parsing, exit statuses and dispatch. Bad input
//! (unreadable or invalid mission, bad flag, unusable run folder) exits 2 having
//! started nothing; any other failure exits 1.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand};
use shoal_core::mission::EXAMPLE;
use shoal_core::Mission;

use crate::output::{check_run_dir, metrics_table, run_dir, write_run_dir};
use crate::sim;

#[derive(Parser, Debug)]
#[command(
    name = "shoal",
    version,
    about = "Leader-follower AUV formation control over slow, lossy acoustic links",
    long_about = "Leader-follower AUV formation control over slow, lossy acoustic links.\n\n\
        A mission file (TOML) describes the whole run: vehicles, their roles, guidance laws and \
        predictors, and the acoustic channel. `shoal --example` prints one with every field and \
        its default.\n\n\
        Exit status: 0 on success, 2 for bad input (nothing is started), 1 for any other failure."
)]
struct Cli {
    /// Print a complete mission file with every field at its default, and exit.
    #[arg(long)]
    example: bool,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run a whole mission in one process, in lockstep, deterministic for its seed.
    ///
    /// Writes summary.json, trace.csv, trajectory.svg and errors.svg into DIR (default
    /// runs/<name>/) and prints each follower's metrics. An existing DIR is replaced only
    /// if it is empty or an earlier run folder.
    Sim {
        /// The mission file (TOML).
        mission: PathBuf,
        /// The run folder to write (default: runs/<mission name>/).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// Print nothing but errors.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Measure the simulator: simulated seconds per wall second, one core, no file output.
    Bench {
        /// The mission to run.
        #[arg(default_value = "configs/paper/fig2-constrained.toml")]
        mission: PathBuf,
        /// Keep running the mission for at least this many wall seconds.
        #[arg(long, default_value_t = 3.0, value_name = "S")]
        seconds: f64,
    },
}

/// A failure and its exit status.
enum Failure {
    /// Exit 2: the user's input is wrong; nothing was started.
    BadInput(String),
    /// Exit 1.
    Other(anyhow::Error),
}

impl From<anyhow::Error> for Failure {
    fn from(e: anyhow::Error) -> Self {
        Failure::Other(e)
    }
}

/// Reads and validates a mission file; every problem is reported with the file name.
pub fn load_mission(path: &Path) -> Result<Mission, String> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| format!("{name}: cannot read: {e}"))?;
    Mission::parse(&text).map_err(|e| e.with_file(&name))
}

/// Runs the command line; returns the process exit status.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            // clap exits 0 for --help/--version and 2 for usage errors.
            e.exit();
        }
    };
    match run(cli) {
        Ok(()) => 0,
        Err(Failure::BadInput(msg)) => {
            eprintln!("error: {msg}");
            2
        }
        Err(Failure::Other(e)) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}

fn run(cli: Cli) -> Result<(), Failure> {
    if cli.example {
        print!("{EXAMPLE}");
        return Ok(());
    }
    match cli.command {
        None => Err(Failure::BadInput(
            "no command given (try `shoal sim MISSION`, or `shoal --help`)".into(),
        )),
        Some(Command::Sim {
            mission,
            out,
            quiet,
        }) => {
            let m = load_mission(&mission).map_err(Failure::BadInput)?;
            let dir = run_dir(&m, out.as_deref());
            check_run_dir(&dir).map_err(|e| Failure::BadInput(format!("{e:#}")))?;
            let t0 = Instant::now();
            let log = sim::run(&m);
            let report = write_run_dir(&dir, &m, &log)
                .with_context(|| format!("writing the run folder {}", dir.display()))?;
            if !quiet {
                print!("{}", metrics_table(&m, &report));
                println!(
                    "{}: {} s simulated in {:.3} s; wrote {}",
                    m.name,
                    m.duration_s,
                    t0.elapsed().as_secs_f64(),
                    dir.display()
                );
            }
            Ok(())
        }
        Some(Command::Bench { mission, seconds }) => {
            let m = load_mission(&mission).map_err(Failure::BadInput)?;
            if !seconds.is_finite() || seconds <= 0.0 {
                return Err(Failure::BadInput(format!(
                    "--seconds: must be positive, found {seconds}"
                )));
            }
            bench(&m, seconds);
            Ok(())
        }
    }
}

fn bench(m: &Mission, seconds: f64) {
    // Warm up once, then repeat whole missions until the wall budget is spent.
    std::hint::black_box(sim::run(m));
    let mut runs = 0u64;
    let t0 = Instant::now();
    let mut best = f64::INFINITY;
    while runs < 3 || t0.elapsed().as_secs_f64() < seconds {
        let t = Instant::now();
        std::hint::black_box(sim::run(m));
        best = best.min(t.elapsed().as_secs_f64());
        runs += 1;
    }
    let wall = t0.elapsed().as_secs_f64();
    println!(
        "{}: {} runs of {} s simulated in {:.3} s wall: {:.0} simulated s per wall s (mean), {:.0} (best run), {:.1} us per run",
        m.name,
        runs,
        m.duration_s,
        wall,
        runs as f64 * m.duration_s / wall,
        m.duration_s / best,
        wall / runs as f64 * 1e6
    );
}
