//! `shoal up`: the whole system as separate processes on this host. It runs an
//! embedded Zenoh router, spawns `channel-sim` and one `gateway` and one `agent` per
//! vehicle (its own executable, so it works straight after `cargo run`), shows
//! progress, restarts a dead agent or gateway once, records the telemetry, and writes
//! the same run folder as `shoal sim` plus `logs/<process>.log`. Which processes run
//! is `plan`; what to do when one dies is `supervisor`; this module does the I/O:
//! spawning, polling, signals, the progress bar and the run folder.

pub mod plan;
pub mod supervisor;

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::{BufRead, BufReader, IsTerminal};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use clap::Args;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use shoal_core::record::RuntimeStats;
use shoal_core::Mission;

use self::plan::{plan, LinkPlan, PlanOptions};
use self::supervisor::{Action, Event, Supervisor};
use super::recorder::Recorder;
use super::{set, unix_now, Failure};
use crate::link::{codec_for, key_path};
use crate::output::{
    check_run_dir, fresh_partial, metrics_table, promote, run_dir, write_run_files, MISSION_AS_RUN,
};

#[derive(Args, Debug, Clone)]
pub struct UpArgs {
    /// The mission file (TOML).
    pub mission: PathBuf,
    /// Change a field of the mission before it is validated (repeatable, applied in
    /// order; keys and values as for `shoal sim --set`). Every process then reads the
    /// mission as run, from DIR/mission-as-run.toml.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Time acceleration: mission seconds per wall second.
    #[arg(long, default_value_t = 1.0, value_name = "W")]
    pub warp: f64,
    /// The run folder to write (default: runs/<mission name>/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Where the embedded Zenoh router listens (default: a free loopback TCP port).
    /// Outside clients connect here to read telemetry.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Option<String>,
    /// The fleet key file (hex), passed to every gateway.
    #[arg(long, value_name = "FILE")]
    pub key: Option<PathBuf>,
    /// How gateways reach the water: `sim` (straight to channel-sim over Zenoh) or
    /// `emu` (each on a serial port to its own emulated UWM2000: the lake trial's dry run).
    #[arg(long, default_value = "sim", value_parser = ["sim", "emu"])]
    pub link: String,
    /// With --link emu: probability per byte from a modem to its gateway of a garbage byte.
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub emu_garbage_rate: f64,
    /// With --link emu: probability per byte from a modem to its gateway of a bit flip.
    #[arg(long, default_value_t = 0.0, value_name = "P")]
    pub emu_flip_rate: f64,
    /// With --link emu: vehicle ID's emulated port vanishes at mission time AT for FOR
    /// seconds (repeatable), e.g. --emu-vanish auv2:100:30.
    #[arg(long, value_name = "ID:AT:FOR")]
    pub emu_vanish: Vec<String>,
    /// Advance the mission one tick at a time, each once every process has delivered
    /// its outputs for it (and the recorder has its samples), as fast as they can: the
    /// run folder is then `shoal sim`'s, byte for byte. Not with --warp or --link emu.
    #[arg(long, conflicts_with = "warp")]
    pub lockstep: bool,
    /// Also run, per vehicle, its own recorder (`shoal record --vehicle ID`, into
    /// DIR/vehicles/ID/): that vehicle's side of the run, as a recorder on the vehicle
    /// keeps it; `shoal merge` joins them. Not with --lockstep.
    #[arg(long, conflicts_with = "lockstep")]
    pub record_vehicles: bool,
    /// Serve the live view of the run (`shoal view`'s page) on --view-http and print
    /// its address.
    #[arg(long)]
    pub view: bool,
    /// Vehicle ID is external for this run, whatever the mission says: moved by its own
    /// autopilot behind a bridge that `shoal up` starts (repeatable, one per vehicle):
    /// `ID=moos:HOST:PORT` for its MOOSDB (MOOS-IvP), `ID=mavlink:ADDR` for its ArduPilot
    /// autopilot (`shoal bridge mavlink --connect ADDR`, its default mode). The world then
    /// moves it not and carries its sound from where its `nav` says. Not with --lockstep.
    #[arg(long = "bridge", value_name = "ID=moos:HOST:PORT|ID=mavlink:ADDR")]
    pub bridges: Vec<String>,
    /// With --bridge: each bridge takes the helm (a MOOS bridge posts
    /// MOOS_MANUAL_OVERRIDE=false; a MAVLink bridge sets its mode and arms); without it
    /// the helm, the mode and the arming stay the operator's.
    #[arg(long, requires = "bridges")]
    pub take_control: bool,
    /// Where --view serves its page (ADDR:PORT; port 0 for a free one).
    #[arg(long, default_value = crate::runtime::view::DEFAULT_HTTP, value_name = "ADDR", requires = "view")]
    pub view_http: String,
}

/// One child process of the run.
struct Proc {
    name: String,
    args: Vec<String>,
    child: Child,
    log: PathBuf,
    /// Its exit has been handed to the supervisor (until it is restarted).
    reported: bool,
}

/// Under --lockstep, a run in which no tick completes for this long is stuck.
const LOCKSTEP_STALL: Duration = Duration::from_secs(60);

fn free_loopback_port() -> anyhow::Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0").context("finding a free loopback port")?;
    Ok(l.local_addr()?.port())
}

fn spawn(exe: &Path, args: &[String], log: &Path) -> anyhow::Result<Child> {
    let f = File::options()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("{}: cannot open", log.display()))?;
    use std::os::unix::process::CommandExt;
    let mut cmd = Command::new(exe);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(f.try_clone()?)
        .stderr(f)
        // Its own process group: a terminal's Ctrl-C reaches `shoal up` alone, which
        // then stops every child in order.
        .process_group(0);
    // No child outlives `shoal up`, however it dies: the kernel sends the child SIGTERM
    // when its parent goes. Elsewhere the children's --exit-with-parent does it, later.
    #[cfg(target_os = "linux")]
    // SAFETY: the closure runs in the forked child before exec, where only
    // async-signal-safe calls are sound; it makes one prctl(2) call and allocates nothing.
    unsafe {
        cmd.pre_exec(|| {
            nix::sys::prctl::set_pdeathsig(Signal::SIGTERM)?;
            Ok(())
        });
    }
    cmd.spawn()
        .with_context(|| format!("starting {}", exe.display()))
}

/// The children of a run; dropping it stops any that are still running, on every way
/// out of `run`.
struct Children(Vec<Proc>);

impl Drop for Children {
    fn drop(&mut self) {
        stop_all(&mut self.0, Duration::from_secs(3));
    }
}

fn terminate(child: &Child) {
    // Only called on a child not yet reaped, so its pid is still its own; if it has
    // just exited, kill(2) fails harmlessly and the caller reaps it.
    let _ = kill(Pid::from_raw(child.id() as i32), Signal::SIGTERM);
}

/// Asks every child to stop (SIGTERM), then kills what is left after `grace`.
fn stop_all(procs: &mut [Proc], grace: Duration) {
    for p in procs.iter_mut() {
        if matches!(p.child.try_wait(), Ok(None)) {
            terminate(&p.child);
        }
    }
    let t0 = Instant::now();
    while t0.elapsed() < grace
        && procs
            .iter_mut()
            .any(|p| matches!(p.child.try_wait(), Ok(None)))
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    for p in procs.iter_mut() {
        if matches!(p.child.try_wait(), Ok(None)) {
            let _ = p.child.kill();
        }
        let _ = p.child.wait();
    }
}

fn last_lines(path: &Path, n: usize) -> String {
    let Ok(f) = File::open(path) else {
        return String::new();
    };
    let lines: Vec<String> = BufReader::new(f).lines().map_while(Result::ok).collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

pub fn main(args: UpArgs) -> i32 {
    super::init_tracing();
    match super::block_on(run(args)) {
        Ok(()) => 0,
        Err(f) => f.exit_code("shoal up"),
    }
}

/// How long (wall seconds) a real-time run's record waits for a late sample before it
/// fills it with the vehicle's previous one and hands the tick on.
pub const LAG_WALL_S: f64 = 1.0;

/// An interrupted run's record: what `partial/` holds, completed where this process
/// still can (the ticks not handed on yet, `events.jsonl` in canonical order, the plots)
/// with `summary.json` marked `"partial": true`.
fn keep_partial(recorder: &Recorder, m: &Mission, work: &Path) {
    match recorder.finish() {
        Ok((report, _, _, events)) => write_partial(work, m, &events, report),
        Err(e) => tracing::warn!(
            "the run's record in {} is incomplete: {e:#}",
            work.display()
        ),
    }
}

fn write_partial(
    work: &Path,
    m: &Mission,
    events: &[shoal_core::record::LinkEvent],
    mut report: shoal_core::record::Report,
) {
    report.summary.partial = true;
    match write_run_files(work, m, events, &report) {
        Ok(()) => eprintln!("shoal up: the run's record so far is in {}", work.display()),
        Err(e) => tracing::warn!("writing the partial record in {}: {e:#}", work.display()),
    }
}

fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

async fn run(args: UpArgs) -> Result<(), Failure> {
    // Bad input first: nothing starts on any of these.
    if !args.warp.is_finite() || args.warp <= 0.0 {
        return Err(Failure::BadInput(format!(
            "--warp: must be a positive number, found {}",
            args.warp
        )));
    }
    // A bridged vehicle is external for the run: a set of the mission, so that every
    // process reads it so from the mission as run.
    let given = crate::set::load_with_sets(&args.mission, &args.sets, "shoal up")
        .map_err(Failure::BadInput)?;
    let bridges = {
        let ids: Vec<&str> = given
            .mission
            .vehicles
            .iter()
            .map(|v| v.id.as_str())
            .collect();
        let mut out: Vec<plan::BridgePlan> = Vec::new();
        for spec in &args.bridges {
            let b = plan::parse_bridge(spec, &ids).map_err(Failure::BadInput)?;
            if out.iter().any(|o| o.vehicle == b.vehicle) {
                return Err(Failure::BadInput(format!(
                    "--bridge {spec}: {} has a bridge already",
                    b.vehicle
                )));
            }
            out.push(b);
        }
        out
    };
    if args.lockstep && !bridges.is_empty() {
        return Err(Failure::BadInput(
            "--lockstep: not with --bridge (an external vehicle keeps its own time)".into(),
        ));
    }
    let mut sets = args.sets.clone();
    sets.extend(
        bridges
            .iter()
            .map(|b| format!("vehicle.{}.external=true", b.vehicle)),
    );
    let lm = if bridges.is_empty() {
        given
    } else {
        crate::set::load_with_sets(&args.mission, &sets, "shoal up").map_err(Failure::BadInput)?
    };
    let m: &Mission = &lm.mission;
    if let (Some(b), None) = (bridges.first(), m.origin) {
        return Err(Failure::BadInput(format!(
            "--bridge {}: {}: [origin]: needed by a bridge (an autopilot's position is latitude and longitude)",
            b.vehicle,
            args.mission.display()
        )));
    }
    if args.lockstep && !m.external_ids().is_empty() {
        return Err(Failure::BadInput(format!(
            "--lockstep: {}: {} external: an external vehicle keeps its own time",
            lm.path.display(),
            m.external_ids().join(", ")
        )));
    }
    codec_for(&lm, args.key.as_deref(), 0).map_err(Failure::BadInput)?;
    if let Some(l) = &args.listen {
        if !l.starts_with("tcp/") {
            return Err(Failure::BadInput(format!(
                "--listen: \"{l}\": expected a Zenoh TCP endpoint such as tcp/127.0.0.1:7447"
            )));
        }
    }
    let emu = args.link == "emu";
    if emu && args.lockstep {
        return Err(Failure::BadInput(
            "--lockstep: not with --link emu (an emulated modem keeps its own time)".into(),
        ));
    }
    for (name, p) in [
        ("--emu-garbage-rate", args.emu_garbage_rate),
        ("--emu-flip-rate", args.emu_flip_rate),
    ] {
        if !(0.0..=1.0).contains(&p) {
            return Err(Failure::BadInput(format!(
                "{name}: expected a probability, found {p}"
            )));
        }
        if p > 0.0 && !emu {
            return Err(Failure::BadInput(format!("{name}: only with --link emu")));
        }
    }
    let mut vanish: BTreeMap<String, Vec<String>> = BTreeMap::new();
    for v in &args.emu_vanish {
        let parts: Vec<&str> = v.splitn(2, ':').collect();
        let ok = parts.len() == 2
            && m.vehicle_index(parts[0]).is_some()
            && super::emu::parse_vanish(parts[1]).is_some();
        if !ok || !emu {
            return Err(Failure::BadInput(format!(
                "--emu-vanish: \"{v}\": expected ID:AT:FOR with a vehicle of the mission and mission seconds, with --link emu"
            )));
        }
        vanish
            .entry(parts[0].to_string())
            .or_default()
            .push(parts[1].to_string());
    }
    let link = if emu {
        LinkPlan::Emu {
            garbage_rate: args.emu_garbage_rate,
            flip_rate: args.emu_flip_rate,
            vanish,
        }
    } else {
        LinkPlan::Sim
    };
    let dir = run_dir(m, args.out.as_deref());
    check_run_dir(&dir).map_err(|e| Failure::BadInput(format!("{e:#}")))?;
    let exe = std::env::current_exe().map_err(|e| anyhow!("finding my own executable: {e}"))?;

    let endpoint = match &args.listen {
        Some(l) => l.clone(),
        None => format!("tcp/127.0.0.1:{}", free_loopback_port()?),
    };
    let mut cfg = zenoh::Config::default();
    set(&mut cfg, "mode", "\"router\"")?;
    set(&mut cfg, "listen/endpoints", &format!("[\"{endpoint}\"]"))?;
    set(&mut cfg, "connect/endpoints", "[]")?;
    set(&mut cfg, "scouting/multicast/enabled", "false")?;
    // As on a fleet's routers: no peer makes this one buffer more than a MiB.
    set(
        &mut cfg,
        "transport/link/rx/max_message_size",
        &crate::fleet::MAX_MESSAGE_SIZE.to_string(),
    )?;
    let session = zenoh::open(cfg)
        .await
        .map_err(|e| anyhow!("starting the Zenoh router on {endpoint}: {e}"))?;
    let bus = super::Bus {
        session: session.clone(),
        lockstep: args.lockstep,
    };
    println!("shoal up: zenoh router listening on {endpoint}");
    // Before anything is written: an address it cannot serve on is bad input.
    if args.view {
        let hub = crate::runtime::view::Hub::new(crate::runtime::view::Feed::new(m, "live"));
        let bound = hub
            .serve(&args.view_http)
            .await
            .map_err(|e| Failure::BadInput(format!("--view-http: {e:#}")))?;
        hub.subscribe(&session).await?;
        println!("shoal up: live view at http://{bound}/");
    }

    // The run works in `partial/`; the earlier run in `dir` stays until this one is
    // complete.
    let work = fresh_partial(&dir)?;
    let logs = work.join("logs");
    fs::create_dir_all(&logs).with_context(|| format!("{}: cannot create", logs.display()))?;
    let recorder = Recorder::start(&bus, m).await?;
    recorder.stream_into(&work, !args.lockstep, LAG_WALL_S * args.warp)?;

    // Mission time 0 comes a moment after the children start, so all are connected.
    // Two seconds of wall time for 3N+1 processes to start and connect on two cores.
    let epoch = unix_now() + 2.0;
    let ttys = work.join("tty");
    if emu {
        fs::create_dir_all(&ttys).with_context(|| format!("{}: cannot create", ttys.display()))?;
    }
    // The agents' progress files: a restarted agent resumes from its own.
    let state = work.join("state");
    fs::create_dir_all(&state).with_context(|| format!("{}: cannot create", state.display()))?;
    // With a set, every process reads the mission as run; the key stays the one the
    // mission file names (relative to that file), unless --key names another.
    let (mission_path, key) = if sets.is_empty() {
        (lm.path.clone(), args.key.clone())
    } else {
        let p = work.join(MISSION_AS_RUN);
        fs::write(&p, &lm.text).with_context(|| format!("{}: cannot write", p.display()))?;
        (p, key_path(&lm, args.key.as_deref()))
    };
    let specs = plan(&PlanOptions {
        vehicles: m.vehicles.iter().map(|v| v.id.clone()).collect(),
        mission_path,
        endpoint: endpoint.clone(),
        epoch,
        warp: args.warp,
        key,
        link,
        logs: logs.clone(),
        ttys: ttys.clone(),
        state,
        lockstep: args.lockstep,
        vehicle_records: args.record_vehicles.then(|| work.join("vehicles")),
        bridges,
        take_control: args.take_control,
    });
    let mut children = Children(Vec::new());
    let procs = &mut children.0;
    for s in specs {
        let child = spawn(&exe, &s.args, &s.log)?;
        procs.push(Proc {
            name: s.name,
            args: s.args,
            child,
            log: s.log,
            reported: false,
        });
    }
    tracing::info!(
        "started {} processes; logs in {}",
        procs.len(),
        logs.display()
    );

    let bar = if std::io::stderr().is_terminal() {
        let b = indicatif::ProgressBar::new(m.duration_s.round() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{msg} [{bar:40}] {pos}/{len} mission s ({elapsed})",
            )
            .expect("progress template")
            .progress_chars("=> "),
        );
        b.set_message(m.name.clone());
        Some(b)
    } else {
        None
    };

    use tokio::signal::unix::{signal as unix_signal, SignalKind};
    let mut sigint = unix_signal(SignalKind::interrupt()).map_err(|e| anyhow!("{e}"))?;
    let mut sigterm = unix_signal(SignalKind::terminate()).map_err(|e| anyhow!("{e}"))?;
    let end_t = m.tick_time(m.control_ticks().saturating_sub(1));
    let mut sup = Supervisor::new();
    let mut progress = (0usize, Instant::now());
    // This loop only applies what the supervisor decides.
    let end = loop {
        let signal = tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(50)) => None,
            _ = sigint.recv() => Some(2),
            _ = sigterm.recv() => Some(15),
        };
        if let Some(n) = signal {
            break sup.on(Event::Signal(n));
        }
        let t = recorder.latest_t();
        if let Some(b) = &bar {
            b.set_position(t.max(0.0).round() as u64);
        }
        let wall_s = unix_now();
        let done = recorder.complete_ticks();
        if done != progress.0 {
            progress = (done, Instant::now());
        }
        let over = if args.lockstep {
            // A lockstep run ends when its last tick is recorded, however long it takes,
            // and is stuck when no tick completes for a long while.
            if progress.1.elapsed() > LOCKSTEP_STALL {
                break Action::Fail {
                    name: plan::WORLD.to_string(),
                    message: format!(
                        "--lockstep: no tick completed for {} s (stuck at mission time {:.1} s); the run stops",
                        LOCKSTEP_STALL.as_secs(),
                        m.tick_time(done as u64)
                    ),
                };
            }
            done as u64 >= m.control_ticks()
        } else {
            t >= end_t - 1e-6 || wall_s > epoch + (m.duration_s + 5.0) / args.warp
        };
        if over {
            sup.on(Event::MissionOver { wall_s });
        }
        let mut stop = None;
        for p in procs.iter_mut().filter(|p| !p.reported) {
            let status = match p.child.try_wait() {
                Ok(None) => continue,
                Ok(Some(s)) => s,
                Err(e) => return Err(Failure::Other(anyhow!("watching {}: {e}", p.name))),
            };
            p.reported = true;
            match sup.on(Event::Exited {
                name: &p.name,
                status,
                t,
            }) {
                Action::KeepGoing => {}
                Action::Restart { reason, .. } => {
                    tracing::warn!("{reason}");
                    p.child = spawn(&exe, &p.args, &p.log)?;
                    p.reported = false;
                }
                a => {
                    stop = Some(a);
                    break;
                }
            }
        }
        if let Some(a) = stop {
            break a;
        }
        // A bridge runs until it is stopped: the run does not wait for it.
        let running = procs
            .iter()
            .filter(|p| !p.reported && !p.name.starts_with(plan::BRIDGE))
            .count();
        match sup.on(Event::Poll { running, wall_s }) {
            Action::KeepGoing => {}
            a => break a,
        }
    };
    match end {
        Action::Finish { late } => {
            if late {
                tracing::warn!(
                    "processes still running {} s after the mission ended; stopping them",
                    supervisor::GRACE_S
                );
            }
            // (The bridges, at least. A stopped MOOS bridge posts nothing, and pMarinePID
            // goes PID_STALE; a stopped MAVLink bridge sends its neutral command: either
            // way the vehicle is left stopped, not on a hold the bridge was steering.)
            stop_all(procs, Duration::from_secs(2));
        }
        failed => {
            if let Some(b) = &bar {
                b.abandon();
            }
            let failure = match failed {
                Action::Interrupt(n) => {
                    if n == 2 {
                        eprintln!("shoal up: interrupted; stopping every process");
                    }
                    Failure::Signal(n)
                }
                Action::Fail { name, message } => {
                    let log = procs
                        .iter()
                        .find(|p| p.name == name)
                        .map(|p| p.log.clone())
                        .unwrap_or_default();
                    let tail = last_lines(&log, 10);
                    Failure::Other(anyhow!(
                        "{message}\nlast lines of {}:\n{tail}",
                        log.display()
                    ))
                }
                other => Failure::Other(anyhow!("the supervisor ended the run with {other:?}")),
            };
            stop_all(procs, Duration::from_secs(3));
            let _ = session.close().await;
            keep_partial(&recorder, m, &work);
            return Err(failure);
        }
    }
    let restarts = sup.restarts().clone();
    if let Some(b) = &bar {
        b.finish();
    }
    // Let the last telemetry arrive.
    tokio::time::sleep(Duration::from_millis(300)).await;
    let (mut report, missing, mut overhead, events) = recorder.finish()?;
    let _ = session.close().await;
    let _ = fs::remove_dir_all(&ttys);
    let expected = m.control_ticks() * m.vehicles.len() as u64;
    if args.lockstep && missing > 0 {
        write_partial(&work, m, &events, report);
        return Err(Failure::Other(anyhow!(
            "--lockstep: the recorder is missing {missing} of {expected} navigation samples; see {}",
            logs.display()
        )));
    }
    if missing * 10 > expected {
        write_partial(&work, m, &events, report);
        return Err(Failure::Other(anyhow!(
            "the recorder missed {missing} of {expected} navigation samples (more than 10 %): \
             the run is not trustworthy; see {}",
            logs.display()
        )));
    }
    overhead.sort_by(f64::total_cmp);
    // A lockstep run is `shoal sim`'s run: what only a real-time run has (its timing,
    // its restarts) is not in its record; the restarts are still printed.
    if !args.lockstep {
        report.summary.restarts = restarts.clone();
        report.summary.runtime = Some(RuntimeStats {
            warp: args.warp,
            link_overhead_p50_ms: (percentile(&overhead, 0.5) / args.warp * 1e3 * 100.0).round()
                / 100.0,
            link_overhead_p99_ms: (percentile(&overhead, 0.99) / args.warp * 1e3 * 100.0).round()
                / 100.0,
            link_overhead_samples: overhead.len() as u64,
            missing_samples: missing,
        });
    }
    write_run_files(&work, m, &events, &report)
        .with_context(|| format!("writing the run folder {}", work.display()))?;
    promote(&dir, &work).with_context(|| format!("completing the run folder {}", dir.display()))?;
    print!("{}", metrics_table(m, &report));
    if !restarts.is_empty() {
        println!("restarted: {restarts:?}");
    }
    println!("{}: wrote {}", m.name, dir.display());
    Ok(())
}
