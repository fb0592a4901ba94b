//! `shoal record` and `shoal merge`: a run's record kept wherever its telemetry reaches,
//! and the records of one run joined after it.
//!
//! `shoal record [MISSION] (--connect ENDPOINT | --zenoh CONFIG) [--out DIR] [--warp W]
//! [--vehicle ID]...` (without MISSION: the one the run's agents put on
//! `shoal/*/mission`) subscribes to the run's telemetry (every vehicle's `nav`,
//! `formation` and gateway events, and the simulated channel's events; with `--vehicle`
//! only those vehicles' own) and keeps it as `shoal up`'s recorder does, with the same
//! code: streamed into `DIR/partial/` (with `telemetry.jsonl`, every message as it
//! came), moved into `DIR` once the mission's last tick is in and `--idle-s` wall
//! seconds have passed without a message, or at SIGINT/SIGTERM left in `partial/` with
//! `summary.json` marked partial. On the shore it records what crosses the IP link; on
//! a vehicle (`--vehicle` its own id, connected to its own router) it records that
//! vehicle's side of everything, which no dive interrupts.
//!
//! `shoal merge [MISSION] DIR... [--out DIR]` (without MISSION: the
//! `mission-as-run.toml` a record holds) joins the `telemetry.jsonl` of the records
//! given (each DIR a record folder, or its `partial/`) into one run folder: every
//! sample any of them has, every frame event once.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use clap::Args;
use shoal_core::Mission;

use super::recorder::{RecordOptions, Recorder};
use super::Failure;
use crate::link::load_mission;
use crate::output::{
    check_run_dir, fresh_partial, metrics_table, promote, run_dir, write_run_files, RunStream,
    MISSION_AS_RUN, PARTIAL,
};

/// The raw record's file name in a record folder.
pub const TELEMETRY: &str = crate::output::EXTRA_FILES[1];

#[derive(Args, Debug, Clone)]
#[command(group(clap::ArgGroup::new("session").required(true).args(["connect", "zenoh"])))]
pub struct RecordArgs {
    /// The mission file (TOML) of the run. Without it, the mission the run's agents put
    /// on `shoal/*/mission` (waited for up to 30 s).
    pub mission: Option<PathBuf>,
    /// Connect to this Zenoh endpoint as a client: `shoal up`'s `--listen` endpoint, the
    /// shore router on its host, or a vehicle's own router.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Option<String>,
    /// A Zenoh JSON5 client config instead (a TLS link with the host's certificate).
    /// Multicast scouting is turned off whatever the file says.
    #[arg(long, value_name = "CONFIG")]
    pub zenoh: Option<PathBuf>,
    /// The record folder to write (default: runs/<mission name>-record/).
    #[arg(long, value_name = "DIR", conflicts_with = "records")]
    pub out: Option<PathBuf>,
    /// The run's epoch (Unix seconds of mission time 0), as its agents and gateways are
    /// given it: with --records it names the record folder, one per trial.
    #[arg(long, value_name = "UNIX_S")]
    pub epoch: Option<String>,
    /// Write the record into DIR/<ID>-<EPOCH>/ (with one --vehicle; otherwise
    /// DIR/<mission name>-<EPOCH>/): a vehicle's recorder names each trial's folder
    /// itself. Needs --epoch.
    #[arg(long, value_name = "DIR", requires = "epoch")]
    pub records: Option<PathBuf>,
    /// The run's time acceleration (mission seconds per wall second): a sample more than
    /// a wall second late is given up on.
    #[arg(long, default_value_t = 1.0, value_name = "W")]
    pub warp: f64,
    /// Record only this vehicle's own telemetry (repeatable): a recorder on a vehicle.
    #[arg(long, value_name = "ID")]
    pub vehicle: Vec<String>,
    /// Once the mission's last tick is in, end after this many wall seconds without a
    /// message.
    #[arg(long, default_value_t = 5.0, value_name = "S")]
    pub idle_s: f64,
}

#[derive(Args, Debug, Clone)]
pub struct MergeArgs {
    /// The mission file (TOML) of the run, if the first is a file; then the record
    /// folders to join (each a `shoal record` folder, or its `partial/`), at least one.
    /// Without a mission file, the `mission-as-run.toml` a record holds.
    #[arg(required = true, value_name = "[MISSION] DIR")]
    pub paths: Vec<PathBuf>,
    /// The run folder to write (default: runs/<mission name>-merged/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

pub fn record_main(args: RecordArgs) -> i32 {
    super::init_tracing();
    match super::block_on(record(args)) {
        Ok(()) => 0,
        Err(f) => f.exit_code("shoal record"),
    }
}

pub fn merge_main(args: MergeArgs) -> i32 {
    match merge(args) {
        Ok(()) => 0,
        Err(f) => f.exit_code_bare(),
    }
}

/// A trial's record folder in `parent`: `<ID>-<EPOCH>` for the recorder of one vehicle
/// (so that the folders copied ashore from every vehicle do not collide), else
/// `<mission name>-<EPOCH>`, the epoch as it was given.
fn record_folder(parent: &Path, m: &Mission, vehicles: &[String], epoch: &str) -> PathBuf {
    let who = match vehicles {
        [one] => one.as_str(),
        _ => m.name.as_str(),
    };
    parent.join(format!("{who}-{epoch}"))
}

fn default_dir(m: &Mission, out: Option<&Path>, suffix: &str) -> PathBuf {
    match out {
        Some(o) => o.to_path_buf(),
        None => run_dir(m, None).with_file_name(format!("{}-{suffix}", m.name)),
    }
}

async fn record(args: RecordArgs) -> Result<(), Failure> {
    if !args.warp.is_finite() || args.warp <= 0.0 {
        return Err(Failure::BadInput(format!(
            "--warp: must be a positive number, found {}",
            args.warp
        )));
    }
    if let Some(e) = &args.epoch {
        // A unit whose SHOAL_EPOCH is unset passes an empty one: say so, before anything.
        let ok = e.parse::<f64>().is_ok_and(|x| x.is_finite() && x >= 0.0);
        if e.trim().is_empty() {
            return Err(Failure::BadInput(
                "--epoch: empty (a unit's SHOAL_EPOCH not set in mission.env?): expected the run's Unix seconds".into(),
            ));
        } else if !ok {
            return Err(Failure::BadInput(format!(
                "--epoch: expected Unix seconds, found \"{e}\""
            )));
        }
    }
    if !args.idle_s.is_finite() || args.idle_s < 0.0 {
        return Err(Failure::BadInput(format!(
            "--idle-s: must be a number of seconds, found {}",
            args.idle_s
        )));
    }
    let stop = super::stop_signal(false);
    tokio::pin!(stop);
    let given = match &args.mission {
        Some(p) => Some(load_mission(p).map_err(Failure::BadInput)?),
        None => None,
    };
    if let Some(out) = &args.out {
        check_run_dir(out).map_err(|e| Failure::BadInput(format!("{e:#}")))?;
    }
    let cfg = super::client_config(args.zenoh.as_deref(), args.connect.as_deref())?;
    // (Told to stop before it has a session and a mission: nothing is touched.)
    let (session, lm) = super::session_and_mission(cfg, given, &mut stop).await?;
    let m: &Mission = &lm.mission;
    let only = if args.vehicle.is_empty() {
        None
    } else {
        let mut only = Vec::new();
        for id in &args.vehicle {
            only.push(super::vehicle_index(m, &lm.path, id)?);
        }
        Some(only)
    };
    let dir = match &args.records {
        Some(parent) => record_folder(
            parent,
            m,
            &args.vehicle,
            args.epoch.as_deref().unwrap_or("0"),
        ),
        None => default_dir(m, args.out.as_deref(), "record"),
    };
    check_run_dir(&dir).map_err(|e| Failure::BadInput(format!("{e:#}")))?;
    keep_earlier_partial(&dir)?;
    let work = fresh_partial(&dir)?;
    // The mission it recorded, so that `shoal merge` and `shoal view` need no other.
    let as_run = work.join(MISSION_AS_RUN);
    std::fs::write(&as_run, &lm.text)
        .with_context(|| format!("{}: cannot write", as_run.display()))?;
    let bus = super::Bus {
        session: session.clone(),
        lockstep: false,
    };
    let opts = RecordOptions {
        only: only.clone(),
        raw: Some(work.join(TELEMETRY)),
    };
    let recorder = Recorder::start_with(&bus, m, opts).await?;
    recorder.stream_into(&work, true, super::up::LAG_WALL_S * args.warp)?;
    tracing::info!(
        "recording {} into {}{}",
        m.name,
        work.display(),
        match &only {
            Some(_) => format!(" (vehicles {})", args.vehicle.join(", ")),
            None => String::new(),
        }
    );
    // Done once the mission's last tick is in and nothing has come for --idle-s.
    let last_t = m.tick_time(m.control_ticks().saturating_sub(1));
    let idle = Duration::from_secs_f64(args.idle_s);
    let done = async {
        let (mut seen, mut since) = (recorder.taken(), Instant::now());
        loop {
            tokio::time::sleep(Duration::from_millis(200)).await;
            let now = recorder.taken();
            if now != seen {
                (seen, since) = (now, Instant::now());
            } else if recorder.latest_t() >= last_t - 1e-9 && since.elapsed() >= idle {
                return;
            }
        }
    };
    let stopped = tokio::select! {
        _ = done => None,
        sig = &mut stop => Some(sig),
    };
    let _ = session.close().await;
    let (mut report, missing, _, events) = recorder.finish()?;
    let expected = m.control_ticks() * only.as_ref().map_or(m.vehicles.len(), Vec::len) as u64;
    if let Some(sig) = stopped {
        report.summary.partial = true;
        write_run_files(&work, m, &events, &report)?;
        eprintln!(
            "shoal record: stopped; the record so far is in {}",
            work.display()
        );
        return Err(Failure::Signal(sig));
    }
    // A vehicle's own record has no other vehicle's samples: its run folder is only
    // what it is, and `shoal merge` makes the run's.
    if only.is_none() && missing * 10 > expected {
        report.summary.partial = true;
        write_run_files(&work, m, &events, &report)?;
        return Err(Failure::Other(anyhow!(
            "the record missed {missing} of {expected} navigation samples (more than 10 %); \
             what it has is in {}",
            work.display()
        )));
    }
    write_run_files(&work, m, &events, &report)?;
    promote(&dir, &work)?;
    if only.is_none() {
        print!("{}", metrics_table(m, &report));
    }
    println!("{}: recorded into {}", m.name, dir.display());
    Ok(())
}

/// A recorder restarted into its folder (a crash, a reboot mid-trial) must not lose what
/// it recorded before: an earlier `partial/` with a raw record moves to the first free
/// `partial-N/`, which `shoal merge` takes like any record folder.
fn keep_earlier_partial(dir: &Path) -> anyhow::Result<()> {
    let earlier = dir.join(PARTIAL);
    if !earlier.join(TELEMETRY).is_file() {
        return Ok(());
    }
    let kept = (1..)
        .map(|n| dir.join(format!("{PARTIAL}-{n}")))
        .find(|p| !p.exists())
        .expect("a free name");
    std::fs::rename(&earlier, &kept).with_context(|| {
        format!(
            "{}: cannot keep it as {}",
            earlier.display(),
            kept.display()
        )
    })?;
    tracing::warn!(
        "{}: an earlier record was interrupted here; kept as {} (give it to shoal merge)",
        earlier.display(),
        kept.display()
    );
    Ok(())
}

/// The raw records of `dir`'s `partial-N/` folders ([`keep_earlier_partial`]), by N.
fn earlier_partials(dir: &Path) -> Vec<PathBuf> {
    let mut found: Vec<(u32, PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            let n = name.strip_prefix(&format!("{PARTIAL}-"))?.parse().ok()?;
            let raw = e.path().join(TELEMETRY);
            raw.is_file().then_some((n, raw))
        })
        .collect();
    found.sort();
    found.into_iter().map(|(_, p)| p).collect()
}

fn merge(args: MergeArgs) -> Result<(), Failure> {
    if let Some(p) = args.paths.iter().find(|p| !p.exists()) {
        return Err(Failure::BadInput(format!(
            "{}: no such file or folder",
            p.display()
        )));
    }
    let (mission, records) = match args.paths.split_first() {
        Some((first, rest)) if first.is_file() => (Some(first.clone()), rest.to_vec()),
        _ => (None, args.paths.clone()),
    };
    if records.is_empty() {
        return Err(Failure::BadInput(
            "no record folder given: shoal merge [MISSION] DIR...".into(),
        ));
    }
    // The missions the records kept (`shoal record` writes it beside its telemetry):
    // records of one run keep the same.
    let kept: Vec<PathBuf> = records
        .iter()
        .flat_map(|d| [d.join(MISSION_AS_RUN), d.join(PARTIAL).join(MISSION_AS_RUN)])
        .filter(|f| f.is_file())
        .collect();
    if mission.is_none() {
        let texts: Vec<String> = kept
            .iter()
            .map(|f| std::fs::read_to_string(f).unwrap_or_default())
            .collect();
        if let Some(i) = texts.iter().position(|t| *t != texts[0]) {
            return Err(Failure::BadInput(format!(
                "{} and {} are different missions: these are not the records of one run (give the mission file first to merge them anyway)",
                kept[0].display(),
                kept[i].display()
            )));
        }
    }
    let mission = match mission {
        Some(m) => m,
        None => kept.first().cloned().ok_or_else(|| {
            Failure::BadInput(format!(
                "no mission file given and no {MISSION_AS_RUN} in {}: give the mission file first",
                records
                    .iter()
                    .map(|d| d.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?,
    };
    let lm = load_mission(&mission).map_err(Failure::BadInput)?;
    let m: &Mission = &lm.mission;
    let mut files = Vec::new();
    for d in &records {
        // A complete record, else the one its run left in partial/.
        let f = [d.join(TELEMETRY), d.join(PARTIAL).join(TELEMETRY)]
            .into_iter()
            .find(|f| f.is_file())
            .ok_or_else(|| {
                Failure::BadInput(format!(
                    "{}: no {TELEMETRY} (nor {PARTIAL}/{TELEMETRY}): not a record folder",
                    d.display()
                ))
            })?;
        files.push(f);
        // And what a recorder restarted into this folder kept of its earlier start.
        files.extend(earlier_partials(d));
    }
    let dir = default_dir(m, args.out.as_deref(), "merged");
    check_run_dir(&dir).map_err(|e| Failure::BadInput(format!("{e:#}")))?;
    let (recorder, counts) = Recorder::from_raw(m, &files)?;
    for (f, n) in files.iter().zip(&counts) {
        eprintln!("shoal merge: {}: {n} messages", f.display());
    }
    let work = fresh_partial(&dir)?;
    // Only a simulated world sends the truth; a real trial's records have none.
    if !recorder.has_truth() {
        eprintln!(
            "shoal merge: no truth in these records: every position and error below is the vehicles' own navigation (on a real trial their belief, not where they truly were)"
        );
    }
    let (log, missing) = recorder.into_rows();
    // The mission, kept with the run (`shoal view` draws its plan from it).
    let as_run = work.join(MISSION_AS_RUN);
    std::fs::write(&as_run, &lm.text)
        .with_context(|| format!("{}: cannot write", as_run.display()))?;
    let out = RunStream::start(&work, m, None)?;
    out.rows(log.samples);
    let report = out
        .finish(log.events.clone())
        .with_context(|| format!("writing {}", work.display()))?;
    write_run_files(&work, m, &log.events, &report)?;
    promote(&dir, &work)?;
    print!("{}", metrics_table(m, &report));
    if missing > 0 {
        eprintln!(
            "shoal merge: {missing} of {} navigation samples are in none of the records (each repeats its vehicle's previous)",
            m.control_ticks() * m.vehicles.len() as u64
        );
    }
    println!(
        "{}: merged {} records into {}",
        m.name,
        files.len(),
        dir.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_recorder_restarted_into_its_folder_keeps_the_earlier_record() {
        let d = std::env::temp_dir().join(format!("shoal-keep-partial-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        let raw = |p: &Path| p.join(TELEMETRY);
        for (n, line) in [(1, "first\n"), (2, "second\n")] {
            std::fs::create_dir_all(d.join(PARTIAL)).unwrap();
            std::fs::write(raw(&d.join(PARTIAL)), line).unwrap();
            keep_earlier_partial(&d).unwrap();
            assert!(!d.join(PARTIAL).exists());
            let kept = d.join(format!("{PARTIAL}-{n}"));
            assert_eq!(std::fs::read_to_string(raw(&kept)).unwrap(), line);
        }
        // shoal merge takes both, in order.
        assert_eq!(
            earlier_partials(&d),
            vec![
                raw(&d.join(format!("{PARTIAL}-1"))),
                raw(&d.join(format!("{PARTIAL}-2")))
            ]
        );
        // A partial/ without a raw record (a run's, not a recorder's) is left as it is.
        std::fs::create_dir_all(d.join(PARTIAL)).unwrap();
        keep_earlier_partial(&d).unwrap();
        assert!(d.join(PARTIAL).is_dir() && !d.join(format!("{PARTIAL}-3")).exists());
        std::fs::remove_dir_all(&d).unwrap();
    }
}
