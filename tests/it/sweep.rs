//! `shoal sweep` from outside: the real binary on a small sweep of the paper's mission,
//! its files, their independence of the number of jobs, and bad input.

use std::fs;
use std::path::Path;
use std::process::{Command, Output};

use crate::common::{root, shared, Scratch};

const MISSION: &str = "configs/paper/fig2-constrained.toml";

fn shoal(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(args)
        .current_dir(root())
        .output()
        .expect("shoal runs")
}

/// 2 loss rates x 2 periods x 2 seeds of a 300 s fig2-constrained without its outages
/// (so the losses are what the follower suffers), into `out` with `extra` flags.
fn small_sweep(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "sweep",
        MISSION,
        "--set",
        "channel.loss_rate=0,0.3",
        "--set",
        "channel.period_s=10,20",
        "--set",
        "channel.mean_burst=3",
        "--set",
        "duration_s=300",
        "--set",
        "channel.outage=[]",
        "--seeds",
        "2",
        "-q",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = shoal(&args);
    assert!(
        o.status.success(),
        "{:?}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// A CSV without quoted fields, as rows of named cells.
fn csv(path: &Path) -> Vec<Vec<(String, String)>> {
    let text = fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            assert_eq!(cells.len(), header.len(), "{l}");
            header
                .iter()
                .cloned()
                .zip(cells.iter().map(|c| c.to_string()))
                .collect()
        })
        .collect()
}

fn cell<'a>(row: &'a [(String, String)], name: &str) -> &'a str {
    &row.iter()
        .find(|(k, _)| k == name)
        .unwrap_or_else(|| panic!("no column {name} in {row:?}"))
        .1
}

fn num(row: &[(String, String)], name: &str) -> f64 {
    cell(row, name).parse().unwrap()
}

#[test]
fn a_small_sweep_writes_a_row_per_run_and_follower_and_loss_hurts() {
    let _g = shared();
    let s = Scratch::new("sweep-small");
    let out = s.path("sweep");
    let o = small_sweep(&out, &[]);
    assert!(o.stdout.is_empty(), "-q prints nothing");
    for f in [
        "sweep.csv",
        "summary.csv",
        "summary.md",
        "sweep.svg",
        "sweep.json",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    assert!(
        !out.join("runs").exists(),
        "no run folders without --keep-runs"
    );

    // 4 combinations x 2 seeds x 1 follower, in run order: the first key slowest.
    let rows = csv(&out.join("sweep.csv"));
    assert_eq!(rows.len(), 8);
    let header: Vec<&str> = rows[0].iter().map(|(k, _)| k.as_str()).collect();
    assert_eq!(
        header[..8],
        [
            "run",
            "channel.loss_rate",
            "channel.period_s",
            "channel.mean_burst",
            "duration_s",
            "channel.outage",
            "seed",
            "follower"
        ]
    );
    for m in ["rms_error_m", "max_error_m", "p95_error_m", "final_error_m"] {
        assert!(header.contains(&m), "{m} in {header:?}");
    }
    assert_eq!(*header.last().unwrap(), "safety.min_distance_m");
    let loss_seed: Vec<(&str, &str, &str)> = rows
        .iter()
        .map(|r| {
            (
                cell(r, "channel.loss_rate"),
                cell(r, "channel.period_s"),
                cell(r, "seed"),
            )
        })
        .collect();
    assert_eq!(
        loss_seed[..4],
        [
            ("0", "10", "0"),
            ("0", "10", "1"),
            ("0", "20", "0"),
            ("0", "20", "1")
        ]
    );
    assert!(rows.iter().all(|r| cell(r, "follower") == "auv2"));
    assert!(rows.iter().all(|r| num(r, "safety.min_distance_m") > 0.0));

    // Losing 30 % of the frames makes the follower worse on average.
    let mean = |loss: &str| {
        let v: Vec<f64> = rows
            .iter()
            .filter(|r| cell(r, "channel.loss_rate") == loss)
            .map(|r| num(r, "rms_error_m"))
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    assert!(
        mean("0.3") > mean("0") + 1.0,
        "{} vs {}",
        mean("0.3"),
        mean("0")
    );
    // Without loss the seed changes nothing; with it, it does.
    assert_eq!(cell(&rows[0], "rms_error_m"), cell(&rows[1], "rms_error_m"));
    assert_ne!(cell(&rows[4], "rms_error_m"), cell(&rows[5], "rms_error_m"));

    // summary.csv: per combination, the mean of the seeds' rms_error_m, between p5 and p95.
    let summary = csv(&out.join("summary.csv"));
    assert_eq!(summary.len(), 4);
    for (k, srow) in summary.iter().enumerate() {
        assert_eq!(cell(srow, "runs"), "2");
        let (a, b) = (
            num(&rows[2 * k], "rms_error_m"),
            num(&rows[2 * k + 1], "rms_error_m"),
        );
        assert!((num(srow, "rms_error_m.mean") - (a + b) / 2.0).abs() < 1e-3);
        let (p5, p95) = (num(srow, "rms_error_m.p5"), num(srow, "rms_error_m.p95"));
        assert!(p5 <= num(srow, "rms_error_m.mean") && num(srow, "rms_error_m.mean") <= p95);
        assert!(p5 >= a.min(b) - 1e-3 && p95 <= a.max(b) + 1e-3);
    }
    let md = fs::read_to_string(out.join("summary.md")).unwrap();
    assert_eq!(md.lines().count(), 2 + 4, "{md}");
    assert!(md.contains("| channel.loss_rate |"), "{md}");

    let svg = fs::read_to_string(out.join("sweep.svg")).unwrap();
    assert!(svg.starts_with("<svg"));
    assert!(svg.contains("channel.period_s=10") && svg.contains("channel.period_s=20"));

    // sweep.json says what made the folder.
    let j: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(j["mission"], MISSION);
    assert_eq!(j["seeds"]["count"], 2);
    assert_eq!(j["seeds"]["base"], 0);
    assert_eq!(j["runs"], 8);
    assert_eq!(j["sets"][0]["key"], "channel.loss_rate");
    assert_eq!(j["sets"][0]["values"], serde_json::json!(["0", "0.3"]));
}

#[test]
fn the_files_are_the_same_whatever_the_number_of_jobs() {
    let _g = shared();
    let s = Scratch::new("sweep-jobs");
    small_sweep(&s.path("j1"), &["-j", "1"]);
    small_sweep(&s.path("j2"), &["-j", "2"]);
    for f in [
        "sweep.csv",
        "summary.csv",
        "summary.md",
        "sweep.svg",
        "sweep.json",
    ] {
        assert_eq!(
            fs::read(s.path("j1").join(f)).unwrap(),
            fs::read(s.path("j2").join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn a_kept_run_is_shoal_sims_run_of_the_same_mission() {
    let _g = shared();
    let s = Scratch::new("sweep-keep");
    let out = s.path("sweep");
    let o = shoal(&[
        "sweep",
        MISSION,
        "--set",
        "channel.loss_rate=0.3",
        "--set",
        "channel.mean_burst=3",
        "--seeds",
        "2",
        "--seed-base",
        "5",
        "--keep-runs",
        "-q",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = csv(&out.join("sweep.csv"));
    assert_eq!(
        rows.iter().map(|r| cell(r, "seed")).collect::<Vec<_>>(),
        ["5", "6"]
    );
    let kept = out.join("runs/run-0001");
    let mission = fs::read_to_string(kept.join("mission-as-run.toml")).unwrap();
    assert!(mission.contains("seed = 6"), "{mission}");
    assert!(mission.contains("loss_rate = 0.3"), "{mission}");
    // The same mission through `shoal sim --set` gives the same summary.json.
    let sim = s.path("sim");
    let o = shoal(&[
        "sim",
        MISSION,
        "--set",
        "channel.loss_rate=0.3",
        "--set",
        "channel.mean_burst=3",
        "--set",
        "seed=6",
        "-q",
        "--out",
        sim.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(
        fs::read(kept.join("summary.json")).unwrap(),
        fs::read(sim.join("summary.json")).unwrap()
    );
    let s_json: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(sim.join("summary.json")).unwrap()).unwrap();
    assert_eq!(
        s_json["followers"]["auv2"]["rms_error_m"].as_f64().unwrap(),
        num(&rows[1], "rms_error_m")
    );
}

#[test]
fn values_split_at_top_level_commas_only() {
    let _g = shared();
    let s = Scratch::new("sweep-commas");
    let out = s.path("sweep");
    let o = shoal(&[
        "sweep",
        MISSION,
        "--set",
        "sim.current={e=0.1,n=0.0},{e=0.0,n=0.1}",
        "--set",
        "vehicle.auv2.predictor=hold,plan",
        "--set",
        "duration_s=120",
        "--seeds",
        "1",
        "-q",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = fs::read_to_string(out.join("sweep.csv")).unwrap();
    // 2 currents x 2 predictors; a value holding commas is quoted.
    assert_eq!(text.lines().count(), 1 + 4, "{text}");
    assert!(
        text.lines()
            .nth(1)
            .unwrap()
            .starts_with("0,\"{e=0.1,n=0.0}\",hold,120,0,auv2,"),
        "{text}"
    );
}

#[test]
fn bad_sets_exit_2_name_the_set_and_the_field_and_write_nothing() {
    let _g = shared();
    let s = Scratch::new("sweep-bad");
    let cases: [(&[&str], &str); 5] = [
        (
            &["channel.loss_rate=0,2"],
            "--set channel.loss_rate=2: channel.loss_rate: ",
        ),
        (
            &["channel.los_rate=0,0.1"],
            "--set channel.los_rate=0: channel.los_rate: unknown key",
        ),
        (
            &["vehicle.auv9.predictor=plan"],
            "--set vehicle.auv9.predictor=plan: vehicle.auv9: no vehicle with id \"auv9\"",
        ),
        (
            &["vehicle.auv2.predictor=hold,plann"],
            "--set vehicle.auv2.predictor=plann: vehicle.auv2.predictor: unknown predictor",
        ),
        (
            &["seed=1,2"],
            "--set seed=1,2: a sweep sets the seed itself",
        ),
    ];
    for (i, (sets, expected)) in cases.iter().enumerate() {
        let out = s.path(&format!("out{i}"));
        let mut args = vec![
            "sweep",
            MISSION,
            "--seeds",
            "2",
            "--out",
            out.to_str().unwrap(),
        ];
        for set in *sets {
            args.extend(["--set", set]);
        }
        let o = shoal(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{sets:?}: {err}");
        assert!(err.contains(expected), "{sets:?}: {err}");
        assert!(o.stdout.is_empty());
        assert!(!out.exists(), "{sets:?}: nothing written");
    }
    // The same problem in several combinations is reported once.
    let o = shoal(&[
        "sweep",
        MISSION,
        "--set",
        "channel.loss_rate=2",
        "--set",
        "channel.period_s=10,20,40",
        "--seeds",
        "3",
        "--out",
        s.path("once").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.matches("channel.loss_rate: ").count(), 1, "{err}");
    let o = shoal(&["sweep", MISSION, "--seeds", "0"]);
    assert_eq!(o.status.code(), Some(2));

    // A folder that is not a sweep folder is refused and left alone.
    let mine = s.path("mine");
    fs::create_dir_all(&mine).unwrap();
    fs::write(mine.join("thesis.tex"), "keep me").unwrap();
    let o = shoal(&[
        "sweep",
        MISSION,
        "--seeds",
        "1",
        "-q",
        "--out",
        mine.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a sweep folder"));
    assert_eq!(fs::read_dir(&mine).unwrap().count(), 1);
    // An earlier sweep folder is replaced: its files and runs go, anything else stays.
    let old = s.path("old");
    let keep = [
        "sweep",
        MISSION,
        "--seeds",
        "2",
        "-q",
        "--keep-runs",
        "--out",
    ];
    let o = shoal(&[&keep[..], &[old.to_str().unwrap()]].concat());
    assert!(o.status.success());
    assert!(old.join("runs/run-0001/summary.json").is_file());
    fs::write(old.join("notes.txt"), "mine").unwrap();
    let o = shoal(&[
        "sweep",
        MISSION,
        "--seeds",
        "1",
        "-q",
        "--out",
        old.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    assert!(!old.join("runs").exists());
    assert_eq!(fs::read_to_string(old.join("notes.txt")).unwrap(), "mine");
    assert_eq!(
        fs::read_to_string(old.join("sweep.csv"))
            .unwrap()
            .lines()
            .count(),
        2
    );
}

#[test]
fn readme_sweep_table_matches_the_current_code() {
    let _g = shared();
    let s = Scratch::new("sweep-readme");
    let readme = fs::read_to_string(root().join("README.md")).unwrap();
    let command = "shoal sweep configs/paper/fig2-constrained.toml --set channel.loss_rate=0,0.1,0.3 --set channel.mean_burst=3 --seeds 20";
    assert!(
        readme.contains(&format!("`{command}`")),
        "README names the command"
    );
    let out = s.path("sweep");
    let mut args: Vec<&str> = command.split(' ').skip(1).collect();
    args.extend(["-q", "--out", out.to_str().unwrap()]);
    let o = shoal(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = fs::read_to_string(out.join("summary.md")).unwrap();
    for line in md.lines() {
        assert!(readme.contains(line), "README lacks {line}");
    }
}

#[test]
fn a_pooled_plot_draws_a_line_per_combination_over_every_follower() {
    let _g = shared();
    let s = Scratch::new("sweep-pooled");
    let out = s.path("sweep");
    let o = shoal(&[
        "sweep",
        "configs/beyond-paper/lake-asv.toml",
        "--set",
        "channel.ranging.jitter_sd_s=0.0003,0.02",
        "--set",
        "vehicle.*.predictor=dead-reckoning,mission",
        "--set",
        "duration_s=400",
        "--seeds",
        "2",
        "--plot",
        "heading_frame.rms_error_m",
        "--pool-followers",
        "-q",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The tables stay per follower: 4 combinations x 3 followers.
    assert_eq!(csv(&out.join("summary.csv")).len(), 12);
    let svg = fs::read_to_string(out.join("sweep.svg")).unwrap();
    assert!(
        svg.contains(
            "lake-asv: heading_frame.rms_error_m, mean and p5-p95 over 2 seeds and every follower"
        ),
        "{svg}"
    );
    // A line per predictor, none per follower.
    for label in [
        "vehicle.*.predictor=dead-reckoning",
        "vehicle.*.predictor=mission",
    ] {
        assert!(svg.contains(label), "{label}");
    }
    for id in ["auv2", "auv3", "auv4"] {
        assert!(!svg.contains(id), "{id} has a line of its own");
    }
    let j: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(
        j["plot"],
        serde_json::json!({"metric": "heading_frame.rms_error_m", "pool_followers": true})
    );

    // A metric the plot cannot draw is bad input, before any run.
    let bad = s.path("bad");
    let o = shoal(&[
        "sweep",
        MISSION,
        "--seeds",
        "1",
        "--plot",
        "rms_ex_m",
        "-q",
        "--out",
        bad.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--plot rms_ex_m: expected one of rms_error_m, max_error_m, heading_frame.rms_error_m, belief.rms_error_m"),
        "{err}"
    );
    assert!(!bad.exists());
}
