//! The run folder: `summary.json`, `trace.csv`, `events.jsonl`, `run.mcap`, `trajectory.svg` and `errors.svg`,
//! written from a run's record by the same code for `shoal sim` and `shoal up`.

use std::fs;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use shoal_core::analysis::Analysis;
use shoal_core::fixed::round;
use shoal_core::mission::Role;
use shoal_core::record::{
    events_jsonl, summary_json, FrameKind, LinkEvent, LinkEventKind, Report, Sample,
};
use shoal_core::Mission;
use shoal_gateway::Codec;

use crate::mcap_log::{McapLog, RUN_MCAP};
use crate::plots::{
    errors_svg_shaded, fleet_errors_svg, trajectory_svg_marked, ErrorSeries, Marks, Track,
};

/// The files a run writes; a folder holding one of them may be replaced by a new run.
pub const RUN_FILES: [&str; 6] = [
    "summary.json",
    "trace.csv",
    "events.jsonl",
    crate::mcap_log::RUN_MCAP,
    "trajectory.svg",
    "errors.svg",
];

/// The mission as run, written into the run folder by `shoal sim --set` (and `shoal
/// sweep --keep-runs`): the file with the sets applied, byte for byte the text that was
/// run. An earlier run's copy is removed with the other run files.
pub const MISSION_AS_RUN: &str = "mission-as-run.toml";

/// What else a run folder may hold, replaced with it: the mission as run, and a
/// recorder's raw telemetry (`shoal record`).
pub const EXTRA_FILES: [&str; 2] = [MISSION_AS_RUN, "telemetry.jsonl"];

/// The run folder for `mission`: `--out` if given, else `runs/<name>/`.
pub fn run_dir(mission: &Mission, out: Option<&Path>) -> PathBuf {
    out.map(Path::to_path_buf)
        .unwrap_or_else(|| Path::new("runs").join(&mission.name))
}

/// Checks, before anything starts, that `dir` may receive a run: it is absent, empty,
/// or an earlier run folder. Refusing anything else keeps a mistyped `--out` from
/// wiping an unrelated folder.
pub fn check_run_dir(dir: &Path) -> Result<()> {
    if !dir.exists() {
        return Ok(());
    }
    if !dir.is_dir() {
        bail!("{}: exists and is not a folder", dir.display());
    }
    let mut entries =
        fs::read_dir(dir).with_context(|| format!("{}: cannot read", dir.display()))?;
    let empty = entries.next().is_none();
    // `logs/` marks a `shoal up` run that ended before it wrote its files, `partial/` a
    // `shoal sim` run that was interrupted.
    if empty
        || dir.join("logs").is_dir()
        || dir.join(PARTIAL).is_dir()
        || RUN_FILES.iter().any(|f| dir.join(f).exists())
    {
        return Ok(());
    }
    bail!(
        "{}: exists and is not a run folder (it holds none of {}); refusing to replace it",
        dir.display(),
        RUN_FILES.join(", ")
    )
}

/// Where a `shoal sim` run writes while it runs, inside its run folder.
pub const PARTIAL: &str = "partial";

/// Replaces the run folder in `dir` with a `shoal sim` run of `mission` (and, when
/// given, `mission-as-run.toml` holding `as_run`). The run writes into `dir/partial/` as
/// it runs (the trace row by row, never whole in memory) and its files take the place
/// of the earlier run's only once it is complete: an interrupted run leaves the earlier
/// run untouched and its own record up to the interruption in `partial/`. Returns the
/// report.
pub fn sim_run_dir(
    dir: &Path,
    mission: &Mission,
    codec: &Codec,
    as_run: Option<&str>,
) -> Result<Report> {
    let partial = fresh_partial(dir)?;
    if let Some(text) = as_run {
        let p = partial.join(MISSION_AS_RUN);
        fs::write(&p, text).with_context(|| format!("{}: cannot write", p.display()))?;
    }
    let (trace, p) = open_trace(&partial)?;
    let mcap = McapLog::create(&partial.join(RUN_MCAP), mission)?;
    let analysis = Analysis::new(mission, Some(trace))
        .with_context(|| format!("{}: cannot write", p.display()))?
        .with_sink(Box::new(mcap));
    let mut events = Vec::new();
    let report = crate::sim::analyse_keeping(mission, codec, analysis, &mut events)
        .with_context(|| format!("{}: cannot write", p.display()))?;
    write_run_files(&partial, mission, &events, &report)?;
    promote(dir, &partial)?;
    Ok(report)
}

/// A new, empty `dir/partial/` (an interrupted run's there before goes).
pub fn fresh_partial(dir: &Path) -> Result<PathBuf> {
    let partial = dir.join(PARTIAL);
    if partial.exists() {
        fs::remove_dir_all(&partial)
            .with_context(|| format!("{}: cannot remove", partial.display()))?;
    }
    fs::create_dir_all(&partial)
        .with_context(|| format!("{}: cannot create", partial.display()))?;
    Ok(partial)
}

/// A complete run in `partial` takes the place of the earlier run in `dir`: the earlier
/// run's files go (see [`clear_run_dir`]), this run's files and its `logs/`, `tty/`,
/// `state/` and `vehicles/` move in, and `partial` goes.
pub fn promote(dir: &Path, partial: &Path) -> Result<()> {
    clear_run_dir(dir)?;
    let subs = ["logs", "tty", "state", "vehicles"];
    for f in RUN_FILES.iter().chain(&EXTRA_FILES).chain(&subs) {
        let from = partial.join(f);
        if from.exists() {
            let to = dir.join(f);
            fs::rename(&from, &to)
                .with_context(|| format!("{}: cannot move to {}", from.display(), to.display()))?;
        }
    }
    fs::remove_dir_all(partial).with_context(|| format!("{}: cannot remove", partial.display()))
}

/// A file written as a run goes: buffered, and on each flush also synced to the disk if
/// the last sync is older than [`SYNC_EVERY`], so a crash of the machine loses at most
/// that much of it.
pub struct Synced {
    w: BufWriter<fs::File>,
    last: std::time::Instant,
}

/// How often a streamed record is synced to the disk.
pub const SYNC_EVERY: std::time::Duration = std::time::Duration::from_secs(5);

impl Synced {
    pub fn create(p: &Path) -> Result<Synced> {
        let f = fs::File::create(p).with_context(|| format!("{}: cannot write", p.display()))?;
        Ok(Synced {
            w: BufWriter::new(f),
            last: std::time::Instant::now(),
        })
    }
}

impl Write for Synced {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.w.write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.w.flush()?;
        if self.last.elapsed() >= SYNC_EVERY {
            self.w.get_ref().sync_data()?;
            self.last = std::time::Instant::now();
        }
        Ok(())
    }
}

/// A run's record written as it goes, on a thread of its own that owns the analysis:
/// `trace.csv` and `run.mcap` from each tick's samples, `events.jsonl` from the events
/// in the order they come (rewritten in canonical order by [`write_run_files`] at the
/// end). `shoal up` streams its run into `partial/` this way, so a run killed however
/// leaves its record up to its last flush.
pub struct RunStream {
    tx: std::sync::mpsc::Sender<StreamMsg>,
    handle: std::thread::JoinHandle<Result<Report>>,
}

enum StreamMsg {
    /// Whole ticks, a sample per vehicle each.
    Rows(Vec<Sample>),
    Events(Vec<LinkEvent>),
    Flush,
    /// Every event of the run, for the report.
    Finish(Vec<LinkEvent>),
}

impl RunStream {
    /// With `live` (a real-time run's record, whose samples are waited for that many
    /// mission seconds), `run.mcap` takes the link events as they come, so a record cut
    /// off has them; otherwise (lockstep, a merge) at the end, as `shoal sim` writes
    /// them, so the file is `shoal sim`'s byte for byte.
    pub fn start(dir: &Path, mission: &Mission, live: Option<f64>) -> Result<RunStream> {
        let (tx, rx) = std::sync::mpsc::channel::<StreamMsg>();
        let m = mission.clone();
        let trace_p = dir.join("trace.csv");
        let events_p = dir.join("events.jsonl");
        let mcap_p = dir.join(RUN_MCAP);
        // Open everything here, so a folder that cannot be written fails the start.
        let trace = Synced::create(&trace_p)?;
        let mut events = Synced::create(&events_p)?;
        let mcap = std::fs::File::create(&mcap_p)
            .with_context(|| format!("{}: cannot write", mcap_p.display()))?;
        let handle = std::thread::Builder::new()
            .name("run-record".into())
            .spawn(move || -> Result<Report> {
                let n = m.vehicles.len();
                let mut mcap = McapLog::new(BufWriter::new(mcap), &m)?;
                if let Some(lag) = live {
                    mcap = mcap.live(lag);
                }
                let mut a = Analysis::new(&m, Some(Box::new(trace)))
                    .with_context(|| format!("{}: cannot write", trace_p.display()))?
                    .with_sink(Box::new(mcap));
                let io = |e: std::io::Error, p: &Path| anyhow::anyhow!("{}: {e}", p.display());
                for msg in rx {
                    match msg {
                        StreamMsg::Rows(rows) => {
                            for row in rows.chunks(n) {
                                a.push(row).map_err(|e| io(e, &trace_p))?;
                            }
                        }
                        StreamMsg::Events(evs) => {
                            if live.is_some() {
                                a.events(&evs).map_err(|e| io(e, &mcap_p))?;
                            }
                            for e in &evs {
                                writeln!(
                                    events,
                                    "{}",
                                    shoal_core::record::record_event_json(&m, e)
                                )
                                .map_err(|e| io(e, &events_p))?;
                            }
                        }
                        StreamMsg::Flush => {
                            a.flush().map_err(|e| io(e, &trace_p))?;
                            events.flush().map_err(|e| io(e, &events_p))?;
                        }
                        StreamMsg::Finish(all) => {
                            events.flush().map_err(|e| io(e, &events_p))?;
                            return a.finish(&all).map_err(|e| io(e, &trace_p));
                        }
                    }
                }
                anyhow::bail!("the run's record was dropped before its end")
            })
            .context("starting the run's record")?;
        Ok(RunStream { tx, handle })
    }

    /// Whole ticks' samples, in order.
    pub fn rows(&self, rows: Vec<Sample>) {
        if !rows.is_empty() {
            let _ = self.tx.send(StreamMsg::Rows(rows));
        }
    }

    pub fn events(&self, evs: Vec<LinkEvent>) {
        if !evs.is_empty() {
            let _ = self.tx.send(StreamMsg::Events(evs));
        }
    }

    /// Puts what has come so far into the files (and on the disk, every [`SYNC_EVERY`]).
    pub fn flush(&self) {
        let _ = self.tx.send(StreamMsg::Flush);
    }

    /// The run's report, once every tick has been handed on; `events` are all of them.
    pub fn finish(self, events: Vec<LinkEvent>) -> Result<Report> {
        let _ = self.tx.send(StreamMsg::Finish(events));
        drop(self.tx);
        match self.handle.join() {
            Ok(r) => r,
            Err(_) => anyhow::bail!("the run's record panicked"),
        }
    }
}

fn open_trace(dir: &Path) -> Result<(Box<dyn Write>, PathBuf)> {
    let p = dir.join("trace.csv");
    let f = fs::File::create(&p).with_context(|| format!("{}: cannot write", p.display()))?;
    Ok((Box::new(BufWriter::new(f)), p))
}

/// Makes `dir` ready for a new run: removes the files an earlier run wrote there (the
/// run files, `mission-as-run.toml`, `logs/`, `tty/`, `state/` and `vehicles/`), creating `dir` if needed. Anything else in it is left
/// alone: a mistyped `--out` must never wipe unrelated work.
pub fn clear_run_dir(dir: &Path) -> Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    for f in RUN_FILES.iter().chain(&EXTRA_FILES) {
        let p = dir.join(f);
        if p.exists() {
            fs::remove_file(&p).with_context(|| format!("{}: cannot remove", p.display()))?;
        }
    }
    for sub in ["logs", "tty", "state", "vehicles"] {
        let p = dir.join(sub);
        if p.is_dir() {
            fs::remove_dir_all(&p).with_context(|| format!("{}: cannot remove", p.display()))?;
        }
    }
    Ok(())
}

/// Writes the run's files but `trace.csv` (written as the run was analysed) into `dir`
/// (which exists), leaving anything else there.
pub fn write_run_files(
    dir: &Path,
    mission: &Mission,
    events: &[LinkEvent],
    report: &Report,
) -> Result<()> {
    let write = |name: &str, text: String| {
        let p = dir.join(name);
        fs::write(&p, text).with_context(|| format!("{}: cannot write", p.display()))
    };
    write("summary.json", summary_json(&report.summary))?;
    write("events.jsonl", events_jsonl(mission, events))?;

    let mut tracks: Vec<Track> = mission
        .vehicles
        .iter()
        .zip(&report.tracks)
        .map(|(v, points)| Track {
            id: v.id.clone(),
            points: points.into(),
            desired: Vec::new(),
        })
        .collect();
    let mut errors = Vec::new();
    for s in &report.series {
        tracks[s.vehicle].desired = s.desired.iter().map(|p| (p.e, p.n)).collect();
        errors.push(ErrorSeries {
            id: mission.vehicles[s.vehicle].id.clone(),
            t: s.t_s.clone(),
            ex: s.ex.clone(),
            ey: s.ey.clone(),
        });
    }
    let title = format!("{} (seed {})", mission.name, mission.seed);
    let marks = plot_marks(mission, events, &report.tracks);
    trajectory_svg_marked(&dir.join("trajectory.svg"), &title, &tracks, &marks)?;
    let windows = &marks.outage_windows;
    match &report.fleet {
        Some(f) => fleet_errors_svg(&dir.join("errors.svg"), &title, f, windows)?,
        None => errors_svg_shaded(&dir.join("errors.svg"), &title, &errors, windows)?,
    }
    Ok(())
}

/// What the plots mark besides the tracks: every leader's waypoints, the scripted
/// outages (their windows; and the stretch of each follower's track while its
/// leader's link is out), and where each follower was when a state from its leader
/// reached it (`tracks` holds a position per control tick).
pub fn plot_marks(mission: &Mission, events: &[LinkEvent], tracks: &[Vec<(f64, f64)>]) -> Marks {
    let cp = mission.sim.control_period_s;
    let at = |track: &Vec<(f64, f64)>, t: f64| {
        let k = round(t / cp).max(0.0) as usize;
        track.get(k.min(track.len().saturating_sub(1))).copied()
    };
    let mut marks = Marks::default();
    for v in &mission.vehicles {
        if let Role::Leader(l) = &v.role {
            marks
                .waypoints
                .extend(l.waypoints.iter().map(|p| (p.e, p.n)));
        }
    }
    let mut windows: Vec<(f64, f64)> = mission
        .channel
        .outages
        .iter()
        .map(|o| (o.from_s, o.to_s))
        .collect();
    windows.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    windows.dedup();
    marks.outage_windows = windows;
    for (i, (v, track)) in mission.vehicles.iter().zip(tracks).enumerate() {
        let mut stretches = Vec::new();
        let mut fixes = Vec::new();
        if let Role::Follower(f) = &v.role {
            let l = f.leader_index;
            for o in &mission.channel.outages {
                if o.link.is_none_or(|link| link == (l, i)) {
                    let (a, b) = (
                        (o.from_s / cp).ceil() as usize,
                        (o.to_s / cp).ceil() as usize,
                    );
                    let b = b.min(track.len());
                    if a < b {
                        stretches.push(track[a..b].to_vec());
                    }
                }
            }
            fixes = events
                .iter()
                .filter(|e| {
                    e.kind == LinkEventKind::Rx
                        && e.frame == FrameKind::State
                        && e.dst as usize == i
                        && e.src as usize == l
                })
                .filter_map(|e| at(track, e.t_s))
                .collect();
        }
        marks.outage_stretches.push(stretches);
        marks.fixes.push(fixes);
    }
    marks
}

/// The follower table printed after a run.
pub fn metrics_table(mission: &Mission, report: &Report) -> String {
    let mut out = format!(
        "{:<10} {:<8} {:>9} {:>9} {:>12} {:>12} {:>12} {:>14}\n",
        "follower",
        "leader",
        "rms_ex_m",
        "rms_ey_m",
        "rms_error_m",
        "max_error_m",
        "p95_error_m",
        "final_error_m"
    );
    for v in &mission.vehicles {
        let Role::Follower(_) = v.role else { continue };
        let m = &report.summary.followers[&v.id];
        out.push_str(&format!(
            "{:<10} {:<8} {:>9.3} {:>9.3} {:>12.3} {:>12.3} {:>12.3} {:>14.3}\n",
            v.id,
            m.leader,
            m.rms_ex_m,
            m.rms_ey_m,
            m.rms_error_m,
            m.max_error_m,
            m.p95_error_m,
            m.final_error_m
        ));
    }
    for (name, l) in &report.summary.links {
        let drops = |d: &std::collections::BTreeMap<&str, u64>| {
            if d.is_empty() {
                String::new()
            } else {
                let parts: Vec<String> = d.iter().map(|(r, n)| format!("{r} {n}")).collect();
                format!(" ({})", parts.join(", "))
            }
        };
        out.push_str(&format!(
            "link {name}: {} state frames of {} bytes sent, {} delivered, {} lost{}",
            l.sent,
            l.frame_bytes,
            l.delivered,
            l.lost,
            drops(&l.drops)
        ));
        if let Some(r) = &l.requests {
            out.push_str(&format!(
                "; poll requests: {} sent, {} delivered, {} lost{}",
                r.sent,
                r.delivered,
                r.lost,
                drops(&r.drops)
            ));
        }
        out.push('\n');
    }
    out
}
