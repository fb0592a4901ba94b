//! `shoal sweep`: one mission run over the cross product of `--set` value lists and a
//! range of seeds, in parallel (rayon), with tables and a plot of the results.
//!
//! Every generated mission is validated before any run starts. Each run is `shoal
//! sim`'s (`sim::run`), and its metrics are read from the `summary.json` that
//! `core::record` writes for it (computed in memory, never re-derived here): every
//! number in `followers.<id>` (nested objects flattened with dots) and
//! `safety.min_distance_m`. Results are collected in the order of the runs, so the files
//! are the same byte for byte whatever the number of jobs.

use std::collections::{BTreeSet, HashSet};
use std::fs;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use rayon::prelude::*;
use shoal_core::analysis::Analysis;
use shoal_core::record::summary_json;

use crate::error::Failure;
use crate::link::{codec_for, LoadedMission};
use crate::output::sim_run_dir;
use crate::plots::{sweep_svg, SweepLine};
use crate::set::{split_values, Base, Set};
use crate::sim;

/// The files a sweep writes; a folder holding `sweep.json` is a sweep folder.
pub const SWEEP_FILES: [&str; 5] = [
    "sweep.json",
    "sweep.csv",
    "summary.csv",
    "summary.md",
    "sweep.svg",
];

/// The metrics `summary.csv`, `summary.md` and the plot summarise (those present).
pub const HEADLINE: [&str; 4] = [
    "rms_error_m",
    "max_error_m",
    "heading_frame.rms_error_m",
    // With navigation error: the same as the followers believed it.
    "belief.rms_error_m",
];

#[derive(Args, Debug)]
pub struct SweepArgs {
    /// The mission file (TOML).
    pub mission: PathBuf,
    /// A field and its values, KEY=V1,V2,... (repeatable; the sweep runs their cross
    /// product). Keys and values as for `shoal sim --set`; values are separated by the
    /// commas outside brackets, braces and quotes (`sim.current={e=0.1,n=0},{e=0,n=0.1}`).
    #[arg(long = "set", value_name = "KEY=V1,V2,...")]
    pub sets: Vec<String>,
    /// Seeds per combination: the mission's `seed` is set to BASE, BASE+1, ...
    #[arg(long, value_name = "N")]
    pub seeds: u64,
    /// The first seed.
    #[arg(long, default_value_t = 0, value_name = "BASE")]
    pub seed_base: u64,
    /// The sweep folder (default: runs/sweep-<mission name>/).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Runs at once (default: one per core).
    #[arg(long, short = 'j', value_name = "JOBS")]
    pub jobs: Option<usize>,
    /// Also write every run's folder, as `shoal sim` would, under DIR/runs/run-NNNN/
    /// (NNNN is the `run` column of sweep.csv).
    #[arg(long)]
    pub keep_runs: bool,
    /// The metric sweep.svg plots: one of rms_error_m (the default), max_error_m,
    /// heading_frame.rms_error_m, belief.rms_error_m.
    #[arg(long, value_name = "METRIC", default_value = "rms_error_m")]
    pub plot: String,
    /// Pool the followers in sweep.svg: a line per combination of the other keys, its
    /// mean and p5-p95 over every follower and seed (the tables stay per follower).
    #[arg(long)]
    pub pool_followers: bool,
    /// Print nothing but errors and warnings (and no progress bar).
    #[arg(long, short)]
    pub quiet: bool,
}

/// One swept field: its key and its values, in the order given.
struct Dim {
    key: String,
    values: Vec<Set>,
}

/// One run: its combination (an index into each dimension's values) and its seed.
struct Job {
    combo: usize,
    values: Vec<usize>,
    seed: u64,
    lm: LoadedMission,
    codec: shoal_gateway::Codec,
}

/// Metrics by their dotted names.
type Metrics = Vec<(String, f64)>;

/// What one run measured: per follower (id, leader, metrics) and the smallest distance.
struct Measured {
    followers: Vec<(String, String, Metrics)>,
    min_distance_m: Option<f64>,
}

fn bad(msg: impl Into<String>) -> Failure {
    Failure::BadInput(msg.into())
}

fn dims(sets: &[String]) -> Result<Vec<Dim>, Failure> {
    let mut out: Vec<Dim> = Vec::new();
    for arg in sets {
        let (key, list) = arg
            .split_once('=')
            .ok_or_else(|| bad(format!("--set {arg}: expected KEY=V1,V2,...")))?;
        let key = key.trim();
        if key == "seed" {
            return Err(bad(format!(
                "--set {arg}: a sweep sets the seed itself: use --seeds N and --seed-base BASE"
            )));
        }
        if out.iter().any(|d| d.key == key) {
            return Err(bad(format!(
                "--set {arg}: {key} is already swept; give all its values in one --set"
            )));
        }
        let mut values = Vec::new();
        for v in split_values(list) {
            if v.trim().is_empty() {
                return Err(bad(format!("--set {arg}: an empty value")));
            }
            values.push(Set::new(key, &v).map_err(Failure::BadInput)?);
        }
        out.push(Dim {
            key: key.to_string(),
            values,
        });
    }
    Ok(out)
}

/// Every combination, the first key's values varying slowest.
fn combos(dims: &[Dim]) -> Vec<Vec<usize>> {
    let mut all = vec![Vec::new()];
    for d in dims {
        all = all
            .into_iter()
            .flat_map(|c| {
                (0..d.values.len()).map(move |i| {
                    let mut c = c.clone();
                    c.push(i);
                    c
                })
            })
            .collect();
    }
    all
}

/// Checks, before anything starts, that `dir` may receive a sweep: absent, empty, or an
/// earlier sweep folder (one holding `sweep.json`).
fn check_sweep_dir(dir: &Path) -> Result<(), String> {
    if !dir.exists() {
        return Ok(());
    }
    if !dir.is_dir() {
        return Err(format!("{}: exists and is not a folder", dir.display()));
    }
    let empty = fs::read_dir(dir)
        .map_err(|e| format!("{}: cannot read: {e}", dir.display()))?
        .next()
        .is_none();
    if empty || dir.join("sweep.json").is_file() {
        return Ok(());
    }
    Err(format!(
        "{}: exists and is not a sweep folder (it holds no sweep.json); refusing to replace it",
        dir.display()
    ))
}

/// Removes an earlier sweep's files and `runs/` from `dir`, creating it if needed;
/// anything else in it stays.
fn clear_sweep_dir(dir: &Path) -> Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("{}: cannot create", dir.display()))?;
    for f in SWEEP_FILES {
        let p = dir.join(f);
        if p.exists() {
            fs::remove_file(&p).with_context(|| format!("{}: cannot remove", p.display()))?;
        }
    }
    let runs = dir.join("runs");
    if runs.is_dir() {
        fs::remove_dir_all(&runs).with_context(|| format!("{}: cannot remove", runs.display()))?;
    }
    Ok(())
}

/// Every number in `v`, at its dotted path.
fn flatten(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, f64)>) {
    match v {
        serde_json::Value::Number(n) => {
            if let Some(x) = n.as_f64() {
                out.push((prefix.to_string(), x));
            }
        }
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(&p, x, out);
            }
        }
        _ => {}
    }
}

/// Reads a run's metrics from its summary.json text.
fn measured(summary: &str) -> Measured {
    let s: serde_json::Value = serde_json::from_str(summary).expect("summary.json parses");
    let mut followers = Vec::new();
    if let Some(f) = s["followers"].as_object() {
        for (id, m) in f {
            let mut metrics = Vec::new();
            flatten("", m, &mut metrics);
            let leader = m["leader"].as_str().unwrap_or_default().to_string();
            followers.push((id.clone(), leader, metrics));
        }
    }
    Measured {
        followers,
        min_distance_m: s["safety"]["min_distance_m"].as_f64(),
    }
}

fn run_one(job: &Job, index: usize, runs_dir: Option<&Path>) -> Result<Measured> {
    let m = &job.lm.mission;
    let report = if let Some(runs) = runs_dir {
        let dir = runs.join(format!("run-{index:04}"));
        fs::create_dir_all(&dir).with_context(|| format!("{}: cannot create", dir.display()))?;
        sim_run_dir(&dir, m, &job.codec, Some(&job.lm.text))
            .with_context(|| format!("writing the run folder {}", dir.display()))?
    } else {
        // No trace and no plots kept: nothing of the run but its figures.
        sim::analyse(m, &job.codec, Analysis::new(m, None)?)?
    };
    Ok(measured(&summary_json(&report.summary)))
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// The p-quantile of sorted values, linear between the closest ranks (numpy's default).
fn quantile(sorted: &[f64], p: f64) -> f64 {
    let pos = p * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

/// Mean, p5 and p95.
fn stats(values: &mut [f64]) -> Option<(f64, f64, f64)> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    Some((mean, quantile(values, 0.05), quantile(values, 0.95)))
}

/// One summary row: a combination and a follower, with its headline statistics.
struct SummaryRow {
    combo: usize,
    follower: String,
    runs: usize,
    stats: Vec<Option<(f64, f64, f64)>>,
}

pub fn run(a: SweepArgs) -> Result<(), Failure> {
    let dims = dims(&a.sets)?;
    if !HEADLINE.contains(&a.plot.as_str()) {
        return Err(bad(format!(
            "--plot {}: expected one of {}",
            a.plot,
            HEADLINE.join(", ")
        )));
    }
    if a.seeds == 0 {
        return Err(bad("--seeds: must be at least 1"));
    }
    if a.seed_base
        .checked_add(a.seeds - 1)
        .and_then(|s| i64::try_from(s).ok())
        .is_none()
    {
        return Err(bad(
            "--seed-base, --seeds: the last seed must fit in a TOML integer",
        ));
    }
    let jobs = match a.jobs {
        Some(0) => return Err(bad("-j: must be at least 1")),
        Some(j) => j,
        None => std::thread::available_parallelism().map_or(1, |n| n.get()),
    };
    let base = Base::read(&a.mission).map_err(Failure::BadInput)?;
    let file = a.mission.display().to_string();
    let combos = combos(&dims);

    // Every mission, validated before anything starts; each distinct problem once.
    let mut errors: Vec<String> = Vec::new();
    let mut seen_err = HashSet::new();
    let mut warnings: Vec<String> = Vec::new();
    let mut seen_warn = HashSet::new();
    let mut all: Vec<Job> = Vec::new();
    for (ci, c) in combos.iter().enumerate() {
        let named: Vec<String> = dims
            .iter()
            .zip(c)
            .map(|(d, &i)| format!("{}={}", d.key, d.values[i].text))
            .collect();
        let label = format!("{file} [{}]", named.join(", "));
        for seed in a.seed_base..a.seed_base + a.seeds {
            let mut sets: Vec<Set> = dims
                .iter()
                .zip(c)
                .map(|(d, &i)| d.values[i].clone())
                .collect();
            sets.push(Set::integer("seed", seed as i64));
            let header = format!(
                "# The mission as run by shoal sweep: {file} with {} seed={seed}\n\
                 # (link.key_file is relative to that file's folder)\n",
                named.iter().map(|n| format!("{n},")).collect::<String>()
            );
            match base.with(&sets, &header, &label).and_then(|lm| {
                crate::link::in_process(&lm, "shoal sweep").map_err(|e| vec![e])?;
                Ok(lm)
            }) {
                Ok(lm) => match codec_for(&lm, None, 0) {
                    Ok((codec, warn)) => {
                        let w = crate::cli::warnings(&lm, warn, &codec);
                        for w in w {
                            if seen_warn.insert(w.clone()) {
                                warnings.push(w);
                            }
                        }
                        all.push(Job {
                            combo: ci,
                            values: c.clone(),
                            seed,
                            lm,
                            codec,
                        });
                    }
                    Err(e) => {
                        if seen_err.insert(e.clone()) {
                            errors.push(e);
                        }
                    }
                },
                Err(es) => {
                    for e in es {
                        if seen_err.insert(e.clone()) {
                            errors.push(e);
                        }
                    }
                }
            }
        }
    }
    if !errors.is_empty() {
        return Err(bad(errors.join("\nerror: ")));
    }
    let name = all[0].lm.mission.name.clone();
    let dir = a
        .out
        .clone()
        .unwrap_or_else(|| Path::new("runs").join(format!("sweep-{name}")));
    check_sweep_dir(&dir).map_err(Failure::BadInput)?;
    for w in &warnings {
        eprintln!("warning: {w}");
    }

    clear_sweep_dir(&dir)?;
    let runs_dir = a.keep_runs.then(|| dir.join("runs"));
    let bar = if !a.quiet && std::io::stderr().is_terminal() {
        let b = indicatif::ProgressBar::new(all.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{bar:40}] {pos}/{len} runs, {elapsed} (eta {eta})",
            )
            .expect("a valid template")
            .progress_chars("=> "),
        );
        b.set_prefix(format!("sweep {name}"));
        b
    } else {
        indicatif::ProgressBar::hidden()
    };
    let t0 = Instant::now();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .context("starting the sweep's threads")?;
    let results: Vec<Result<Measured>> = pool.install(|| {
        all.par_iter()
            .enumerate()
            .map(|(i, job)| {
                let r = run_one(job, i, runs_dir.as_deref());
                bar.inc(1);
                r
            })
            .collect()
    });
    bar.finish_and_clear();
    let results: Vec<Measured> = results.into_iter().collect::<Result<_>>()?;

    let write = |f: &str, text: String| -> Result<()> {
        let p = dir.join(f);
        fs::write(&p, text).with_context(|| format!("{}: cannot write", p.display()))
    };
    // sweep.csv: one row per run and follower, every metric any run has.
    let columns: BTreeSet<&str> = results
        .iter()
        .flat_map(|r| r.followers.iter())
        .flat_map(|(_, _, m)| m.iter().map(|(k, _)| k.as_str()))
        .collect();
    let mut csv = String::from("run,");
    for d in &dims {
        csv.push_str(&csv_field(&d.key));
        csv.push(',');
    }
    csv.push_str("seed,follower,leader");
    for c in &columns {
        csv.push(',');
        csv.push_str(&csv_field(c));
    }
    csv.push_str(",safety.min_distance_m\n");
    for (i, (job, r)) in all.iter().zip(&results).enumerate() {
        for (id, leader, metrics) in &r.followers {
            csv.push_str(&i.to_string());
            for (d, &v) in dims.iter().zip(&job.values) {
                csv.push(',');
                csv.push_str(&csv_field(&d.values[v].cell()));
            }
            csv.push_str(&format!(
                ",{},{},{}",
                job.seed,
                csv_field(id),
                csv_field(leader)
            ));
            for c in &columns {
                csv.push(',');
                if let Some((_, x)) = metrics.iter().find(|(k, _)| k == c) {
                    csv.push_str(&x.to_string());
                }
            }
            csv.push(',');
            if let Some(x) = r.min_distance_m {
                csv.push_str(&x.to_string());
            }
            csv.push('\n');
        }
    }

    // Per combination and follower: mean, p5 and p95 over the seeds.
    let headline: Vec<&str> = HEADLINE
        .iter()
        .copied()
        .filter(|h| columns.contains(h))
        .collect();
    let mut rows: Vec<SummaryRow> = Vec::new();
    for ci in 0..combos.len() {
        let runs: Vec<&Measured> = all
            .iter()
            .zip(&results)
            .filter(|(j, _)| j.combo == ci)
            .map(|(_, r)| r)
            .collect();
        let mut followers: Vec<&str> = Vec::new();
        for r in &runs {
            for (id, _, _) in &r.followers {
                if !followers.contains(&id.as_str()) {
                    followers.push(id);
                }
            }
        }
        for f in followers {
            let of = |h: &str| -> Vec<f64> {
                runs.iter()
                    .flat_map(|r| r.followers.iter().filter(|(id, _, _)| id == f))
                    .filter_map(|(_, _, m)| m.iter().find(|(k, _)| k == h).map(|(_, x)| *x))
                    .collect()
            };
            let with_f = runs
                .iter()
                .filter(|r| r.followers.iter().any(|(id, _, _)| id == f))
                .count();
            rows.push(SummaryRow {
                combo: ci,
                follower: f.to_string(),
                runs: with_f,
                stats: headline.iter().map(|h| stats(&mut of(h))).collect(),
            });
        }
    }
    let cells = |row: &SummaryRow| -> Vec<String> {
        dims.iter()
            .zip(&combos[row.combo])
            .map(|(d, &v)| d.values[v].cell())
            .collect()
    };
    let mut scsv = String::new();
    for d in &dims {
        scsv.push_str(&csv_field(&d.key));
        scsv.push(',');
    }
    scsv.push_str("follower,runs");
    for h in &headline {
        scsv.push_str(&format!(",{h}.mean,{h}.p5,{h}.p95"));
    }
    scsv.push('\n');
    let mut md = String::from("|");
    for d in &dims {
        md.push_str(&format!(" {} |", d.key));
    }
    md.push_str(" follower | runs |");
    for h in &headline {
        md.push_str(&format!(" {h} mean [p5, p95] |"));
    }
    md.push_str("\n|");
    for _ in 0..dims.len() + 2 + headline.len() {
        md.push_str(" --- |");
    }
    md.push('\n');
    for row in &rows {
        let vals = cells(row);
        for v in &vals {
            scsv.push_str(&csv_field(v));
            scsv.push(',');
        }
        scsv.push_str(&format!("{},{}", csv_field(&row.follower), row.runs));
        md.push('|');
        for v in &vals {
            md.push_str(&format!(" {} |", v.replace('|', "\\|")));
        }
        md.push_str(&format!(" {} | {} |", row.follower, row.runs));
        for s in &row.stats {
            match s {
                Some((mean, p5, p95)) => {
                    scsv.push_str(&format!(",{mean:.4},{p5:.4},{p95:.4}"));
                    md.push_str(&format!(" {mean:.3} [{p5:.3}, {p95:.3}] |"));
                }
                None => {
                    scsv.push_str(",,,");
                    md.push_str(" |");
                }
            }
        }
        scsv.push('\n');
        md.push('\n');
    }

    // The plot: the --plot metric against the first key, a line per value of the others
    // (and per follower when there are several, unless they are pooled).
    let several = !a.pool_followers
        && rows
            .iter()
            .map(|r| r.follower.as_str())
            .collect::<BTreeSet<_>>()
            .len()
            > 1;
    let first = dims.first();
    let x_labels: Vec<String> = match first {
        Some(d) => d.values.iter().map(Set::cell).collect(),
        None => vec![name.clone()],
    };
    let x_numeric: Option<Vec<f64>> = first.and_then(|d| {
        d.values
            .iter()
            .map(|v| {
                v.value
                    .as_float()
                    .or(v.value.as_integer().map(|i| i as f64))
            })
            .collect()
    });
    let label_of = |combo: usize, follower: &str| -> String {
        let mut label: Vec<String> = dims
            .iter()
            .zip(&combos[combo])
            .skip(1)
            // A key with one value is the same on every line.
            .filter(|(d, _)| d.values.len() > 1)
            .map(|(d, &v)| format!("{}={}", d.key, d.values[v].cell()))
            .collect();
        if several || (label.is_empty() && !a.pool_followers) {
            label.push(follower.to_string());
        }
        if label.is_empty() {
            label.push("every follower".to_string());
        }
        label.join(", ")
    };
    // (combination, label, statistics: mean, p5, p95) in row order.
    type Plotted = (usize, String, Option<(f64, f64, f64)>);
    let points: Vec<Plotted> = if a.pool_followers {
        (0..combos.len())
            .map(|ci| {
                let mut v: Vec<f64> = all
                    .iter()
                    .zip(&results)
                    .filter(|(j, _)| j.combo == ci)
                    .flat_map(|(_, r)| &r.followers)
                    .filter_map(|(_, _, m)| m.iter().find(|(k, _)| *k == a.plot).map(|(_, x)| *x))
                    .collect();
                (ci, label_of(ci, ""), stats(&mut v))
            })
            .collect()
    } else {
        let k = headline.iter().position(|h| *h == a.plot);
        rows.iter()
            .map(|row| {
                (
                    row.combo,
                    label_of(row.combo, &row.follower),
                    k.and_then(|k| row.stats[k]),
                )
            })
            .collect()
    };
    let mut lines: Vec<SweepLine> = Vec::new();
    for (combo, label, s) in points {
        let x = combos[combo].first().copied().unwrap_or(0);
        let Some(s) = s else { continue };
        match lines.iter_mut().find(|l| l.label == label) {
            Some(l) => l.points.push((x, s.0, s.1, s.2)),
            None => lines.push(SweepLine {
                label,
                points: vec![(x, s.0, s.1, s.2)],
            }),
        }
    }
    let title = format!(
        "{name}: {}, mean and p5-p95 over {} seed{}{}",
        a.plot,
        a.seeds,
        if a.seeds == 1 { "" } else { "s" },
        if a.pool_followers {
            " and every follower"
        } else {
            ""
        }
    );
    let x_desc = first.map_or(String::new(), |d| d.key.clone());

    let inputs = serde_json::json!({
        "command": "shoal sweep",
        "mission": file,
        "mission_name": name,
        "sets": dims.iter().map(|d| serde_json::json!({
            "key": d.key,
            "values": d.values.iter().map(|v| v.text.clone()).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
        "seeds": { "base": a.seed_base, "count": a.seeds },
        "runs": all.len(),
        "headline": headline,
        "keep_runs": a.keep_runs,
        "plot": { "metric": a.plot, "pool_followers": a.pool_followers },
    });
    let mut json = serde_json::to_string_pretty(&inputs).expect("serialises");
    json.push('\n');
    write("sweep.csv", csv)?;
    write("summary.csv", scsv)?;
    write("summary.md", md.clone())?;
    sweep_svg(
        &dir.join("sweep.svg"),
        &title,
        &x_desc,
        &x_labels,
        x_numeric.as_deref(),
        &lines,
    )?;
    // Last: a folder with sweep.json is a whole sweep.
    write("sweep.json", json)?;
    if !a.quiet {
        print!("{md}");
        println!(
            "{name}: {} runs ({} combination{} x {} seed{}) in {:.3} s on {jobs} thread{}; wrote {}",
            all.len(),
            combos.len(),
            if combos.len() == 1 { "" } else { "s" },
            a.seeds,
            if a.seeds == 1 { "" } else { "s" },
            t0.elapsed().as_secs_f64(),
            if jobs == 1 { "" } else { "s" },
            dir.display()
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_between_ranks() {
        let v = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 0.5), 3.0);
        assert!((quantile(&v, 0.05) - 1.2).abs() < 1e-12);
        assert!((quantile(&v, 0.95) - 4.8).abs() < 1e-12);
        assert_eq!(quantile(&[7.0], 0.95), 7.0);
        assert_eq!(stats(&mut [3.0, 1.0]), Some((2.0, 1.1, 2.9)));
    }

    #[test]
    fn combinations_vary_the_last_key_fastest() {
        let d = dims(&["a=1,2".into(), "b=x,y,z".into()]).unwrap();
        let c = combos(&d);
        assert_eq!(c.len(), 6);
        assert_eq!(c[0], [0, 0]);
        assert_eq!(c[1], [0, 1]);
        assert_eq!(c[3], [1, 0]);
        assert_eq!(combos(&[]), [Vec::<usize>::new()]);
        assert!(dims(&["seed=1,2".into()]).is_err());
        assert!(dims(&["a=1".into(), "a=2".into()]).is_err());
        assert!(dims(&["a=1,,2".into()]).is_err());
    }

    #[test]
    fn nested_metrics_are_flattened_with_dots() {
        let m = measured(
            r#"{"followers": {"auv2": {"leader": "auv1", "rms_error_m": 1.5,
                "heading_frame": {"rms_error_m": 2.5}}}, "safety": {"min_distance_m": null}}"#,
        );
        assert_eq!(m.followers[0].0, "auv2");
        assert_eq!(m.followers[0].1, "auv1");
        assert_eq!(
            m.followers[0].2,
            [
                ("heading_frame.rms_error_m".to_string(), 2.5),
                ("rms_error_m".to_string(), 1.5)
            ]
        );
        assert_eq!(m.min_distance_m, None);
    }
}
