//! The `shoal` command line: argument parsing, exit statuses and dispatch. Bad input
//! (unreadable or invalid mission or key file, bad flag, unusable run or fleet folder) exits 2
//! having started nothing; any other failure exits 1.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::{Parser, Subcommand};
use shoal_core::mission::EXAMPLE;

use crate::error::Failure;
use crate::link::{codec_for, load_mission};
use crate::output::{check_run_dir, metrics_table, run_dir, sim_run_dir};
use crate::{bench, sweep};

#[derive(Parser, Debug)]
#[command(
    name = "shoal",
    version,
    about = "Leader-follower AUV formation control over slow, lossy acoustic links",
    long_about = "Leader-follower AUV formation control over slow, lossy acoustic links.\n\n\
        A mission file (TOML) describes the whole run: vehicles, their roles, guidance laws and \
        predictors, the acoustic channel, medium access and link keys. `shoal --example` prints \
        one with every field and its default.\n\n\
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
    /// Writes summary.json, trace.csv, events.jsonl, run.mcap, trajectory.svg and errors.svg into
    /// DIR (default runs/<name>/) and prints each follower's metrics. An existing DIR is
    /// replaced only if it is empty or an earlier run folder. Warnings (no key, a slot
    /// plan whose slots may overlap) go to stderr.
    ///
    /// `--set KEY=VALUE` changes the mission before it is validated: KEY is a dotted
    /// path (`channel.loss_rate`, `sim.current`, `metrics.settle_s`), `vehicle.ID.KEY`
    /// for the vehicle whose id is ID, `vehicle.*.KEY` for every vehicle that takes KEY;
    /// VALUE is a TOML value, or else a string (`vehicle.auv2.predictor=plan`). With a
    /// set, the run folder also holds mission-as-run.toml, the mission as run.
    Sim {
        /// The mission file (TOML).
        mission: PathBuf,
        /// Change a field of the mission before it is validated (repeatable, applied in
        /// order).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// The run folder to write (default: runs/<mission name>/).
        #[arg(long, value_name = "DIR")]
        out: Option<PathBuf>,
        /// The fleet key file (hex); overrides the mission's link.key_file.
        #[arg(long, value_name = "FILE")]
        key: Option<PathBuf>,
        /// Print nothing but errors and warnings.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Run a mission over the cross product of field values and seeds, in parallel.
    ///
    /// `--set KEY=V1,V2,...` (repeatable; keys and values as for `shoal sim --set`)
    /// times seeds BASE..BASE+N: every mission is validated before any run starts, then
    /// the runs go on JOBS threads, with a progress bar on stderr when it is a terminal.
    /// DIR (default runs/sweep-<name>/; replaced only if empty or an earlier sweep
    /// folder) receives sweep.csv (a row per run and follower: the keys, seed,
    /// follower, leader, every number of summary.json's followers.<id>, nested objects
    /// flattened with dots, and safety.min_distance_m), summary.csv and summary.md (per
    /// combination and follower: mean, p5 and p95 over the seeds of rms_error_m,
    /// max_error_m and heading_frame.rms_error_m when present), sweep.svg (rms_error_m
    /// against the first key, a line per value of the others) and sweep.json (the
    /// inputs). The files are the same whatever JOBS is.
    Sweep(sweep::SweepArgs),
    /// Validate mission files without running anything.
    ///
    /// Reads each MISSION as `shoal sim` would: the TOML, every field, the cross-vehicle
    /// rules and the key file named by link.key_file. Prints `FILE: ok` on stdout for each
    /// good file; every error of every bad file goes to stderr, syntax, type and
    /// unknown-key errors as `FILE:LINE:COLUMN: FIELD: what was wrong`, others as
    /// `FILE: FIELD: what was wrong`. Warnings (no key, slots that may overlap) go to
    /// stderr as `warning:` lines and do not fail the check. Exit status: 0 if every
    /// file is good, 2 otherwise.
    Check {
        /// The mission files (TOML) to check.
        #[arg(required = true, value_name = "MISSION")]
        missions: Vec<PathBuf>,
    },
    /// Measure, on one core and without file output: the simulator (simulated seconds
    /// per wall second), the frame codec (ns per encode and per decode) and the channel
    /// model (events per second).
    Bench {
        /// The mission to run.
        /// (default configs/paper/fig2-constrained.toml, with --fleet configs/survey-32.toml)
        mission: Option<PathBuf>,
        /// Wall seconds to spend on each measurement.
        #[arg(long, default_value_t = 2.0, value_name = "S")]
        seconds: f64,
        /// Instead: the simulator's speed and memory on the first 2, 8 and all vehicles
        /// of MISSION (default configs/survey-32.toml), without and with writing the
        /// run folder.
        #[arg(long)]
        fleet: bool,
        /// With --fleet: mission seconds per run.
        #[arg(long, default_value_t = 900.0, value_name = "S")]
        fleet_duration_s: f64,
    },
    /// Run the whole system as separate processes over Zenoh: an embedded router,
    /// channel-sim, and one gateway and one agent per vehicle. Writes the run folder of
    /// `shoal sim` plus logs/<process>.log. Ctrl-C stops every process and exits 130.
    Up(crate::runtime::up::UpArgs),
    /// One vehicle's formation controller (the same as the `agent` binary).
    Agent(crate::runtime::agent::AgentArgs),
    /// One vehicle's link layer (the same as the `gateway` binary).
    Gateway(crate::runtime::gateway::GatewayArgs),
    /// The simulated world: vehicle dynamics and the water (the same as the
    /// `channel-sim` binary).
    #[command(name = "channel-sim")]
    ChannelSim(crate::runtime::channel_sim::ChannelSimArgs),
    /// A standalone Zenoh router for multi-host runs (vehicle hosts, shore station).
    Router(crate::runtime::router::RouterArgs),
    /// A fleet's credentials and configuration: `shoal fleet init DIR --vehicle
    /// ID=ADDR... --shore ADDR [--water ADDR] [--bridge moos [--moosdb HOST:PORT]]`
    /// writes a fleet CA, a certificate and key per host, the acoustic fleet key, every
    /// host's Zenoh router config (TLS with client certificates between hosts, access
    /// control by certificate name) and a systemd unit per process (with --bridge moos,
    /// the vehicles' MOOS bridges too).
    Fleet {
        #[command(subcommand)]
        command: crate::fleet::FleetCommand,
    },
    /// A bare Zenoh client: `shoal bus listen KEYEXPR...` prints what reaches a host,
    /// `shoal bus put KEY PAYLOAD` publishes; both exit 1 when no session can be opened
    /// (a refused certificate), so they check a host's access control from outside.
    Bus {
        #[command(subcommand)]
        command: crate::runtime::bus_tool::BusCommand,
    },
    /// Abort the mission on a vehicle with an IP link: puts on shoal/ID/abort.
    ///
    /// The vehicle's agent takes safety.on_end (hold or stop) for the rest of the
    /// mission and its gateway sends an abort frame at its next transmit opportunity;
    /// every gateway that accepts one passes it on once, and every agent that learns of
    /// it takes on_end. Waits (up to --timeout-s) until a subscriber of the key is
    /// reachable, puts once and exits. Exit status: 0 when the put is done, 1 if no
    /// session or no subscriber within the timeout, 2 for bad input.
    Abort(crate::runtime::abort::AbortArgs),
    /// Record what reaches this host of a run, into a run folder.
    ///
    /// Subscribes to every vehicle's nav, formation and gateway events and the simulated
    /// channel's events (with --vehicle, only those vehicles' own: a recorder on a
    /// vehicle), and keeps them as shoal up's recorder does: streamed into DIR/partial/
    /// (default runs/<name>-record/), with telemetry.jsonl (every message as it came,
    /// what shoal merge joins), and moved into DIR once the mission's last tick is in
    /// and --idle-s seconds pass without a message. SIGINT or SIGTERM leaves the record
    /// so far in DIR/partial/ with summary.json marked partial (exit 130 or 143).
    Record(crate::runtime::record::RecordArgs),
    /// Join the records of one run (shore and vehicles) into one run folder.
    ///
    /// Reads each DIR's telemetry.jsonl (or DIR/partial/telemetry.jsonl) and writes the
    /// run folder (default runs/<name>-merged/) of every sample any of them has, each
    /// frame event once, with the usual files, metrics and plots.
    Merge(crate::runtime::record::MergeArgs),
    /// Watch a run live in the browser, or replay a run folder.
    ///
    /// With --connect ENDPOINT (or --zenoh CONFIG), and the run's mission file (else the
    /// mission its agents put on shoal/ID/mission): subscribes to the run's navigation,
    /// formation reports, gateway events and status and serves a page
    /// at http://ADDR/ (--http, default 127.0.0.1:8080; everything embedded, nothing
    /// fetched from elsewhere) that draws the map with every vehicle, its track, its
    /// slot and its leader as its agent estimates them, the acoustic exchanges as they
    /// happen (and losses), each follower's error and estimate age, each gateway's link
    /// and the mission clock. With a run folder: replays its trace.csv and events.jsonl
    /// at --speed mission seconds per wall second. Runs until SIGINT or SIGTERM (exit
    /// 130 or 143); exit 2 for bad input.
    View(crate::runtime::view::ViewArgs),
    /// A UWM2000 modem emulated on a pseudo-terminal (the same as the `uwm2000-emu`
    /// binary).
    #[command(name = "uwm2000-emu")]
    Uwm2000Emu(crate::runtime::emu::EmuArgs),
    /// Bridge a vehicle's own autopilot to shoal's bus (the same as the `bridge`
    /// binary): `shoal bridge moos` for a MOOSDB (MOOS-IvP), `shoal bridge mavlink` for
    /// an ArduPilot autopilot (ArduSub, ArduRover).
    Bridge {
        #[command(subcommand)]
        command: crate::bridge::BridgeCommand,
    },
}

/// What is worth a warning in a valid mission: no key, a slot plan whose slots may
/// overlap, slots closer than the minimum separation, ranges too uncertain for the
/// spacing, a field set that has no effect.
pub(crate) fn warnings(
    lm: &crate::link::LoadedMission,
    key_warning: Option<String>,
    codec: &shoal_gateway::Codec,
) -> Vec<String> {
    let m = &lm.mission;
    let file = lm.path.display();
    let plan = shoal_gateway::mac::slot_warnings(m, codec.state_len(), codec.request_len());
    key_warning
        .into_iter()
        .chain(
            plan.into_iter()
                .chain(m.separation_warnings())
                .chain(m.ranging_warnings())
                .chain(shoal_core::mission::inert_fields(&lm.text, m))
                .map(|w| format!("{file}: {w}")),
        )
        .collect()
}

/// Runs the command line; returns the process exit status.
pub fn main() -> i32 {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        // clap exits 0 for --help/--version and 2 for usage errors.
        Err(e) => e.exit(),
    };
    match cli.command {
        Some(Command::Up(a)) => return crate::runtime::up::main(a),
        Some(Command::Agent(a)) => return crate::runtime::agent::main(a),
        Some(Command::Gateway(a)) => return crate::runtime::gateway::main(a),
        Some(Command::ChannelSim(a)) => return crate::runtime::channel_sim::main(a),
        Some(Command::Router(a)) => return crate::runtime::router::main(a),
        Some(Command::Uwm2000Emu(a)) => return crate::runtime::emu::main(a),
        Some(Command::Bridge { command }) => return crate::bridge::main(command),
        Some(Command::Bus { command }) => return crate::runtime::bus_tool::main(command),
        Some(Command::Abort(a)) => return crate::runtime::abort::main(a),
        Some(Command::Record(a)) => return crate::runtime::record::record_main(a),
        Some(Command::Merge(a)) => return crate::runtime::record::merge_main(a),
        Some(Command::View(a)) => return crate::runtime::view::main(a),
        _ => {}
    }
    match run(cli) {
        Ok(()) => 0,
        Err(f) => f.exit_code_bare(),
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
            sets,
            out,
            key,
            quiet,
        }) => {
            let lm = crate::set::load_with_sets(&mission, &sets, "shoal sim")
                .map_err(Failure::BadInput)?;
            crate::link::in_process(&lm, "shoal sim").map_err(Failure::BadInput)?;
            let m = &lm.mission;
            let (codec, key_warning) =
                codec_for(&lm, key.as_deref(), 0).map_err(Failure::BadInput)?;
            let dir = run_dir(m, out.as_deref());
            check_run_dir(&dir).map_err(|e| Failure::BadInput(format!("{e:#}")))?;
            for w in warnings(&lm, key_warning, &codec) {
                eprintln!("warning: {w}");
            }
            let t0 = Instant::now();
            let as_run = (!sets.is_empty()).then_some(lm.text.as_str());
            let report = sim_run_dir(&dir, m, &codec, as_run)
                .with_context(|| format!("writing the run folder {}", dir.display()))?;
            if !quiet {
                print!("{}", metrics_table(m, &report));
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
        Some(Command::Check { missions }) => {
            let bad = missions.iter().filter(|m| !check(m)).count();
            if bad == 0 {
                Ok(())
            } else {
                // Every error is already printed, each with its file.
                Err(Failure::Reported)
            }
        }
        Some(Command::Fleet { command }) => crate::fleet::run(command),
        Some(Command::Sweep(a)) => sweep::run(a),
        Some(Command::Bench {
            mission,
            seconds,
            fleet,
            fleet_duration_s,
        }) => {
            let mission = mission.unwrap_or_else(|| {
                PathBuf::from(if fleet {
                    "configs/survey-32.toml"
                } else {
                    "configs/paper/fig2-constrained.toml"
                })
            });
            let lm = load_mission(&mission).map_err(Failure::BadInput)?;
            crate::link::in_process(&lm, "shoal bench").map_err(Failure::BadInput)?;
            for (flag, v) in [
                ("--seconds", seconds),
                ("--fleet-duration-s", fleet_duration_s),
            ] {
                if !v.is_finite() || v <= 0.0 {
                    return Err(Failure::BadInput(format!(
                        "{flag}: must be positive, found {v}"
                    )));
                }
            }
            let (codec, _) = codec_for(&lm, None, 0).map_err(Failure::BadInput)?;
            if fleet {
                bench::fleet(&lm.mission, &codec, seconds, fleet_duration_s)
                    .map_err(Failure::Other)?;
            } else {
                bench::all(&lm.mission, &codec, seconds);
            }
            Ok(())
        }
        Some(
            Command::Up(_)
            | Command::Agent(_)
            | Command::Gateway(_)
            | Command::ChannelSim(_)
            | Command::Router(_)
            | Command::Bus { .. }
            | Command::Abort(_)
            | Command::Record(_)
            | Command::Merge(_)
            | Command::View(_)
            | Command::Uwm2000Emu(_)
            | Command::Bridge { .. },
        ) => {
            unreachable!("dispatched in main")
        }
    }
}

/// `shoal check` on one file: prints its errors and warnings, or `FILE: ok`; true if ok.
fn check(mission: &std::path::Path) -> bool {
    let lm = match load_mission(mission) {
        Ok(lm) => lm,
        Err(msg) => {
            for line in msg.lines() {
                eprintln!("error: {line}");
            }
            return false;
        }
    };
    let (codec, key_warning) = match codec_for(&lm, None, 0) {
        Ok(c) => c,
        Err(msg) => {
            eprintln!("error: {msg}");
            return false;
        }
    };
    for w in warnings(&lm, key_warning, &codec) {
        eprintln!("warning: {w}");
    }
    println!("{}: ok", mission.display());
    true
}
