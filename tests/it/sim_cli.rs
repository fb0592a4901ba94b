//! `shoal sim` from outside: the real binary on the paper's missions and on bad input.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use crate::common::{shared, PAPERS_WORLD};

fn shoal(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("shoal runs")
}

/// A fresh scratch folder for one test, removed when dropped.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!("shoal-test-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&p);
        fs::create_dir_all(&p).unwrap();
        Scratch(p)
    }
    fn path(&self, rel: &str) -> PathBuf {
        self.0.join(rel)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = fs::remove_dir_all(&self.0);
    }
}

fn sim(mission: &str, out: &Path) -> serde_json::Value {
    sim_in(mission, out, &[])
}

/// [`sim`] with `--set` for each of `sets`.
fn sim_in(mission: &str, out: &Path, sets: &[&str]) -> serde_json::Value {
    let mut args = vec!["sim", mission, "--out", out.to_str().unwrap(), "--quiet"];
    args.extend(sets.iter().flat_map(|s| ["--set", s]));
    let o = shoal(&args);
    assert!(
        o.status.success(),
        "{mission}: {:?}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_str(&fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

fn follower(summary: &serde_json::Value, id: &str, key: &str) -> f64 {
    summary["followers"][id][key]
        .as_f64()
        .unwrap_or_else(|| panic!("followers.{id}.{key} in {summary}"))
}

#[test]
fn every_paper_config_writes_the_four_files_with_the_interface_fields() {
    let _g = shared();
    let s = Scratch::new("paper");
    let mut configs: Vec<_> =
        fs::read_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|x| x == "toml"))
            .collect();
    configs.sort();
    assert_eq!(configs.len(), 5, "{configs:?}");
    for cfg in configs {
        let stem = cfg.file_stem().unwrap().to_str().unwrap().to_string();
        let out = s.path(&stem);
        let summary = sim(cfg.to_str().unwrap(), &out);
        for f in [
            "summary.json",
            "trace.csv",
            "events.jsonl",
            "trajectory.svg",
            "errors.svg",
        ] {
            assert!(out.join(f).is_file(), "{stem}: {f}");
        }
        // Every line of events.jsonl is an object with the interface's fields.
        let events = fs::read_to_string(out.join("events.jsonl")).unwrap();
        let mut tx = 0;
        for line in events.lines() {
            let e: serde_json::Value = serde_json::from_str(line).unwrap();
            for key in ["t_s", "event", "src", "dst", "seq", "bytes"] {
                assert!(e.get(key).is_some(), "{stem}: {key} in {line}");
            }
            match e["event"].as_str().unwrap() {
                "tx" => tx += 1,
                "rx" => assert!(e.get("reason").is_none()),
                "drop" => assert!(e["reason"].is_string(), "{line}"),
                other => panic!("{stem}: event {other}"),
            }
        }
        assert!(tx > 0, "{stem}: no transmissions");
        for key in ["mission", "seed", "duration_s", "followers", "links"] {
            assert!(summary.get(key).is_some(), "{stem}: summary.{key}");
        }
        let m = &summary["followers"]["auv2"];
        assert_eq!(m["leader"], "auv1");
        for key in [
            "rms_ex_m",
            "rms_ey_m",
            "rms_error_m",
            "max_error_m",
            "p95_error_m",
            "final_error_m",
        ] {
            assert!(m[key].as_f64().is_some_and(f64::is_finite), "{stem}: {key}");
        }
        let l = &summary["links"]["auv1->auv2"];
        let (sent, delivered, lost) = (
            l["sent"].as_u64().unwrap(),
            l["delivered"].as_u64().unwrap(),
            l["lost"].as_u64().unwrap(),
        );
        assert_eq!(delivered + lost, sent, "{stem}: {l}");
        let drops: u64 = l["drops"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert_eq!(drops, lost, "{stem}: drops by reason add up to lost");
        // The paper missions carry the test key: the tagged state frame is 23 bytes.
        assert_eq!(l["frame_bytes"].as_u64(), Some(23), "{stem}: {l}");
        let trace = fs::read_to_string(out.join("trace.csv")).unwrap();
        let mut lines = trace.lines();
        assert_eq!(
            lines.next(),
            Some("t_s,id,e_m,n_m,heading_deg,speed_mps,ex_m,ey_m,estimate_age_s")
        );
        let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
        let duration = summary["duration_s"].as_f64().unwrap();
        assert_eq!(rows.len(), 2 * (duration / 0.1).round() as usize, "{stem}");
        for r in &rows {
            assert_eq!(r.len(), 9);
            let h: f64 = r[4].parse().unwrap();
            assert!((0.0..360.0).contains(&h), "{stem}: heading {h}");
            if r[1] == "auv1" {
                assert_eq!(&r[6..], &["", "", ""], "top leader has no errors");
            }
        }
        let svg = fs::read_to_string(out.join("trajectory.svg")).unwrap();
        assert!(svg.contains("<svg") && svg.contains("east (m)") && svg.contains("north (m)"));
    }
}

#[test]
fn paper_fig2_reproduces_the_shape_of_the_result() {
    let _g = shared();
    let s = Scratch::new("fig2");
    let ideal = sim("configs/paper/fig2-ideal.toml", &s.path("ideal"));
    let constrained = sim(
        "configs/paper/fig2-constrained.toml",
        &s.path("constrained"),
    );
    assert!(follower(&ideal, "auv2", "final_error_m") < 0.5, "{ideal}");
    assert!(
        follower(&constrained, "auv2", "final_error_m") < 2.0,
        "{constrained}"
    );
    assert!(
        follower(&constrained, "auv2", "rms_error_m") > follower(&ideal, "auv2", "rms_error_m"),
        "constraints hurt"
    );
    // The paper's windows, with poll: the requests of 60 and 80 s and of 200, 220 and
    // 240 s are lost in the outages, so the leader answers 16 of 21.
    let l = &constrained["links"]["auv1->auv2"];
    assert_eq!(
        (l["sent"].as_u64(), l["lost"].as_u64()),
        (Some(16), Some(0)),
        "{l}"
    );
    let r = &l["requests"];
    assert_eq!(
        (r["sent"].as_u64(), r["lost"].as_u64()),
        (Some(21), Some(5)),
        "{l}"
    );
    assert_eq!(r["drops"]["outage"].as_u64(), Some(5), "{l}");
    assert_eq!(ideal["links"]["auv1->auv2"]["lost"].as_u64(), Some(0));
    // The 180 s fix is the one in use until 260 s: constrained ages reach 80 s. With an
    // ideal channel every age is 0.
    let trace = fs::read_to_string(s.path("constrained/trace.csv")).unwrap();
    let max_age = trace
        .lines()
        .skip(1)
        .filter_map(|l| l.rsplit(',').next().and_then(|a| a.parse::<f64>().ok()))
        .fold(0.0, f64::max);
    assert!((max_age - 80.0).abs() < 0.2, "max estimate age {max_age}");
    let ideal_trace = fs::read_to_string(s.path("ideal/trace.csv")).unwrap();
    assert!(ideal_trace
        .lines()
        .skip(1)
        .filter(|l| l.contains(",auv2,"))
        .all(|l| l.ends_with(",0.000")));
}

#[test]
fn two_runs_are_byte_identical() {
    let _g = shared();
    let s = Scratch::new("det");
    for cfg in [
        "configs/paper/fig2-constrained.toml",
        "configs/paper/lake.toml",
    ] {
        sim(cfg, &s.path("a"));
        sim(cfg, &s.path("b"));
        for f in [
            "summary.json",
            "trace.csv",
            "events.jsonl",
            "trajectory.svg",
            "errors.svg",
        ] {
            assert_eq!(
                fs::read(s.path("a").join(f)).unwrap(),
                fs::read(s.path("b").join(f)).unwrap(),
                "{cfg}: {f}"
            );
        }
    }
}

#[test]
fn invalid_missions_exit_2_name_the_field_and_touch_nothing() {
    let _g = shared();
    let s = Scratch::new("bad");
    let good = fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper/fig2-constrained.toml"),
    )
    .unwrap();
    let cases = [
        ("unknown-leader", good.replace("leader = \"auv1\"", "leader = \"auv9\""), "vehicle[1].leader: no vehicle \"auv9\""),
        (
            "cycle",
            good.replace("leader = \"auv1\"", "leader = \"auv3\"")
                + "\n[[vehicle]]\nid = \"auv3\"\nrole = \"follower\"\nleader = \"auv2\"\nstart = { e = 0.0, n = 0.0, heading_deg = 0.0 }\noffset = { x = 1.0, y = 1.0 }\n",
            "vehicle[1].leader: leader cycle: auv2 -> auv3 -> auv2",
        ),
        ("negative-period", good.replace("period_s = 20.0", "period_s = -20.0"), "channel.period_s: must be positive"),
        // A shape error: its line and column come between the file and the field.
        ("misspelt", good.replace("arrival_radius_m", "arival_radius_m"), ":46:1: vehicle[0].arival_radius_m: unknown key"),
    ];
    // An existing run folder must be left untouched by a bad run.
    let existing = s.path("existing");
    sim("configs/paper/fig2-constrained.toml", &existing);
    let before = fs::read(existing.join("summary.json")).unwrap();
    for (name, text, expected) in cases {
        let file = s.path(&format!("{name}.toml"));
        fs::write(&file, &text).unwrap();
        for out in [s.path(&format!("{name}-out")), existing.clone()] {
            let o = shoal(&[
                "sim",
                file.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
            ]);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{name}: {err}");
            assert!(
                err.contains(&format!("{}: {expected}", file.display()))
                    || err.contains(&format!("{}{expected}", file.display())),
                "{name}: {err}"
            );
            assert!(o.stdout.is_empty());
        }
        assert!(
            !s.path(&format!("{name}-out")).exists(),
            "{name}: no run folder"
        );
        assert_eq!(fs::read(existing.join("summary.json")).unwrap(), before);
    }
    let o = shoal(&["sim", "no/such/mission.toml"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no/such/mission.toml: cannot read"));
    let o = shoal(&["sim", "configs/paper/fig2-ideal.toml", "--bogus"]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_folder_that_is_not_a_run_folder_is_not_replaced() {
    let _g = shared();
    let s = Scratch::new("notrun");
    let dir = s.path("mine");
    fs::create_dir_all(&dir).unwrap();
    fs::write(dir.join("thesis.tex"), "keep me").unwrap();
    let o = shoal(&[
        "sim",
        "configs/paper/fig2-ideal.toml",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(
        fs::read_to_string(dir.join("thesis.tex")).unwrap(),
        "keep me"
    );
    // A previous run folder is replaced: its run files and logs go, anything else stays.
    let run = s.path("run");
    sim("configs/paper/fig2-ideal.toml", &run);
    fs::create_dir_all(run.join("logs")).unwrap();
    fs::write(run.join("logs/agent-auv1.log"), "old").unwrap();
    fs::write(run.join("notes.txt"), "mine").unwrap();
    fs::write(run.join("summary.json"), "stale").unwrap();
    sim("configs/paper/fig2-ideal.toml", &run);
    assert!(!run.join("logs").exists());
    assert_eq!(fs::read_to_string(run.join("notes.txt")).unwrap(), "mine");
    assert!(fs::read_to_string(run.join("summary.json"))
        .unwrap()
        .contains("paper-fig2-ideal"));
}

#[test]
fn the_example_is_a_runnable_mission() {
    let _g = shared();
    let s = Scratch::new("example");
    let o = shoal(&["--example"]);
    assert!(o.status.success());
    let file = s.path("example.toml");
    fs::write(&file, &o.stdout).unwrap();
    sim(file.to_str().unwrap(), &s.path("out"));
}

/// README's paper table must be what the current code produces (regenerate it with
/// scripts/paper-results.sh when behaviour changes).
#[test]
fn readme_paper_table_matches_the_current_code() {
    let _g = shared();
    let s = Scratch::new("readme");
    let readme =
        fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let mut checked = 0;
    for cfg in [
        "fig2-ideal",
        "fig2-constrained",
        "fig6-original",
        "fig6-improved",
        "lake",
    ] {
        let summary = sim(&format!("configs/paper/{cfg}.toml"), &s.path(cfg));
        let m = &summary["followers"]["auv2"];
        let l = &summary["links"]["auv1->auv2"];
        let f = |k: &str| format!("{:.3}", m[k].as_f64().unwrap());
        let requests = match l.get("requests") {
            Some(r) => format!("{}/{}/{}", r["sent"], r["delivered"], r["lost"]),
            None => "-".to_string(),
        };
        let expected = format!(
            "| {} | {} | {} | {} | {} | {} | {}/{}/{} | {requests} |",
            f("rms_ex_m"),
            f("rms_ey_m"),
            f("rms_error_m"),
            f("max_error_m"),
            f("p95_error_m"),
            f("final_error_m"),
            l["sent"],
            l["delivered"],
            l["lost"]
        );
        let row = readme
            .lines()
            .find(|r| r.starts_with(&format!("| {cfg} ")))
            .unwrap_or_else(|| panic!("README has no row for {cfg}"));
        assert!(
            row.ends_with(&expected),
            "README row for {cfg}:\n{row}\nthe code gives:\n{expected}"
        );
        checked += 1;
    }
    assert_eq!(checked, 5);
}

fn events(dir: &Path) -> Vec<serde_json::Value> {
    fs::read_to_string(dir.join("events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn count(events: &[serde_json::Value], event: &str, reason: Option<&str>) -> usize {
    events
        .iter()
        .filter(|e| e["event"] == event && reason.is_none_or(|r| e["reason"] == r))
        .count()
}

#[test]
fn tdma_slots_do_not_collide_and_overlapping_slots_do() {
    let _g = shared();
    let s = Scratch::new("tdma");
    let good = sim("configs/tdma-3.toml", &s.path("good"));
    let ev = events(&s.path("good"));
    assert_eq!(count(&ev, "drop", Some("collision")), 0);
    assert_eq!(count(&ev, "drop", Some("half-duplex")), 0);
    // 30 slots of 20 s per vehicle, each heard by the two others.
    assert_eq!(count(&ev, "tx", None), 90);
    for l in ["auv1->auv2", "auv2->auv3"] {
        assert_eq!(good["links"][l]["sent"].as_u64(), Some(30), "{l}");
        assert!(good["links"][l]["drops"].get("collision").is_none());
    }
    assert!(follower(&good, "auv3", "final_error_m") < 2.0, "{good}");

    let o = shoal(&[
        "sim",
        "configs/tdma-3-overlap.toml",
        "--out",
        s.path("bad").to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains(
            "warning: configs/tdma-3-overlap.toml: tdma slot of auv1 at 0.00 s leaves 0.10 s"
        ),
        "{err}"
    );
    let ev = events(&s.path("bad"));
    // The figures README quotes for this mission (a deterministic run).
    assert_eq!(
        count(&ev, "drop", Some("collision")),
        50,
        "overlapping slots collide"
    );
    // auv2 loses its leader four times between collisions and holds where it is
    // (safety.on_lost), which moves the later geometry: 46 half-duplex losses.
    assert_eq!(count(&ev, "drop", Some("half-duplex")), 46);
    // events.jsonl is in time order.
    let times: Vec<f64> = ev.iter().map(|e| e["t_s"].as_f64().unwrap()).collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]));
}

#[test]
fn corrupted_frames_are_dropped_as_crc_and_never_reach_the_agent() {
    let _g = shared();
    let s = Scratch::new("crc");
    let text =
        fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tdma-3.toml"))
            .unwrap()
            .replace(
                "mean_burst = 3.0",
                "mean_burst = 3.0\nbit_error_rate = 0.002",
            )
            .replace(
                "keys/test.key",
                &format!("{}/configs/keys/test.key", env!("CARGO_MANIFEST_DIR")),
            );
    let file = s.path("ber.toml");
    fs::write(&file, text).unwrap();
    let summary = sim(file.to_str().unwrap(), &s.path("out"));
    let ev = events(&s.path("out"));
    // ~37 % of 23-byte frames take a bit error at 0.2 %; each is a crc drop, not an rx.
    let crc = count(&ev, "drop", Some("crc"));
    let rx = count(&ev, "rx", None);
    assert!(crc > 20 && rx > crc, "crc {crc}, rx {rx}");
    let l = &summary["links"]["auv1->auv2"];
    assert_eq!(
        l["delivered"].as_u64().unwrap() + l["lost"].as_u64().unwrap(),
        l["sent"].as_u64().unwrap()
    );
    assert!(l["drops"]["crc"].as_u64().unwrap() > 0, "{l}");
}

#[test]
fn a_bad_key_file_is_bad_input() {
    let _g = shared();
    let s = Scratch::new("key");
    let key = s.path("short.key");
    fs::write(&key, "0011").unwrap();
    let out = s.path("out");
    let o = shoal(&[
        "sim",
        "configs/tdma-3.toml",
        "--key",
        key.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("configs/tdma-3.toml: --key:") && err.contains("at least 16"),
        "{err}"
    );
    assert!(!out.exists());
    let o = shoal(&[
        "sim",
        "configs/tdma-3.toml",
        "--key",
        "no/such.key",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(!out.exists());
}

#[test]
fn a_mission_without_a_key_runs_untagged_and_says_so() {
    let _g = shared();
    let s = Scratch::new("nokey");
    let text =
        fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/tdma-3.toml"))
            .unwrap()
            .replace("key_file = \"keys/test.key\"", "");
    let file = s.path("nokey.toml");
    fs::write(&file, text).unwrap();
    let o = shoal(&[
        "sim",
        file.to_str().unwrap(),
        "--out",
        s.path("out").to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("frames carry no authentication tag"));
    let summary: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(s.path("out/summary.json")).unwrap()).unwrap();
    assert_eq!(
        summary["links"]["auv1->auv2"]["frame_bytes"].as_u64(),
        Some(17)
    );
}

/// Beyond the paper: the `plan` predictor under the same constraints comes within a
/// few metres of the ideal channel, where dead reckoning is four times worse.
#[test]
fn the_plan_predictor_beats_dead_reckoning_under_the_papers_constraints() {
    let _g = shared();
    let s = Scratch::new("plan");
    // Guidance compared in the paper's world, as the paper's own configs are.
    let plan = sim_in(
        "configs/beyond-paper/fig2-plan.toml",
        &s.path("plan"),
        &PAPERS_WORLD,
    );
    let dr = sim("configs/paper/fig2-constrained.toml", &s.path("dr"));
    let ideal = sim("configs/paper/fig2-ideal.toml", &s.path("ideal"));
    let (p, d, i) = (
        follower(&plan, "auv2", "rms_error_m"),
        follower(&dr, "auv2", "rms_error_m"),
        follower(&ideal, "auv2", "rms_error_m"),
    );
    assert!(p < d / 3.0, "plan {p} against dead reckoning {d}");
    assert!(p < i + 2.0, "plan {p} against the ideal channel {i}");
    assert!(follower(&plan, "auv2", "final_error_m") < 0.5);
}

#[test]
fn set_changes_the_mission_and_the_run_folder_records_it() {
    let _g = shared();
    let s = Scratch::new("set");
    let cfg = "configs/paper/fig2-constrained.toml";
    let plain = sim(cfg, &s.path("plain"));
    assert!(!s.path("plain/mission-as-run.toml").exists());
    let out = s.path("set");
    let o = shoal(&[
        "sim",
        cfg,
        "--set",
        "channel.loss_rate=0.3",
        "--set",
        "channel.mean_burst=3",
        "--set",
        "vehicle.auv2.predictor=plan",
        "--out",
        out.to_str().unwrap(),
        "-q",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let set: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_ne!(
        follower(&set, "auv2", "rms_error_m"),
        follower(&plain, "auv2", "rms_error_m")
    );
    // Frames were lost to bursts, which the file alone never loses.
    assert!(
        set["links"]["auv1->auv2"]["drops"]["burst"]
            .as_u64()
            .unwrap()
            > 0
    );
    // The mission as run: the file with the sets, comments kept, and it is valid.
    let run = fs::read_to_string(out.join("mission-as-run.toml")).unwrap();
    assert!(
        run.starts_with("# The mission as run by shoal sim: "),
        "{run}"
    );
    assert!(run.contains("--set channel.loss_rate=0.3"), "{run}");
    assert!(run.contains("loss_rate = 0.3"), "{run}");
    assert!(run.contains("predictor = \"plan\""), "{run}");
    assert!(run.contains("# the paper's D"), "{run}");
    assert!(shoal_core::Mission::parse(&run).is_ok());
    // A later run without --set leaves no stale copy behind.
    sim(cfg, &out);
    assert!(!out.join("mission-as-run.toml").exists());
}

#[test]
fn a_bad_set_exits_2_names_the_set_and_writes_nothing() {
    let _g = shared();
    let s = Scratch::new("badset");
    let cfg = "configs/paper/fig2-constrained.toml";
    for (set, expected) in [
        (
            "channel.loss_rate=2",
            "--set channel.loss_rate=2: channel.loss_rate: ",
        ),
        (
            "vehicle.auv9.predictor=plan",
            "--set vehicle.auv9.predictor=plan: vehicle.auv9: no vehicle",
        ),
        (
            "chanel.loss_rate=0.1",
            "--set chanel.loss_rate=0.1: chanel: unknown key",
        ),
        (
            "channel.loss_rate",
            "--set channel.loss_rate: expected KEY=VALUE",
        ),
    ] {
        let out = s.path("out");
        let o = shoal(&["sim", cfg, "--set", set, "--out", out.to_str().unwrap()]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{set}: {err}");
        assert!(
            err.contains(&format!("{cfg}: {expected}")) || err.contains(expected),
            "{set}: {err}"
        );
        assert!(o.stdout.is_empty());
        assert!(!out.exists(), "{set}: no run folder");
    }
}

#[test]
fn bench_fleet_prints_two_eight_and_all_vehicles_with_and_without_the_run_folder() {
    let _g = shared();
    let o = shoal(&[
        "bench",
        "--fleet",
        "--seconds",
        "0.01",
        "--fleet-duration-s",
        "20",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    let lines: Vec<&str> = text.lines().filter(|l| l.starts_with("fleet")).collect();
    assert_eq!(lines.len(), 6, "{text}");
    for (line, (n, written)) in lines.iter().zip([
        (2, false),
        (2, true),
        (8, false),
        (8, true),
        (32, false),
        (32, true),
    ]) {
        assert!(
            line.contains(&format!("{n:>2} vehicles, 20 s of survey-32")),
            "{line}"
        );
        assert_eq!(line.contains("run folder written"), written, "{line}");
        assert!(line.contains("simulated s per wall s"), "{line}");
    }
    // Its scratch folder is gone.
    let left = fs::read_dir(std::env::temp_dir())
        .unwrap()
        .filter_map(|e| e.ok())
        .any(|e| e.file_name().to_string_lossy().starts_with("shoal-bench-"));
    assert!(!left, "a shoal-bench- folder is left in the temp folder");
    let bad = shoal(&["bench", "--fleet", "--fleet-duration-s=0"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--fleet-duration-s"));
}

/// A mission with an `[origin]` and its plan and geofence in latitude and longitude
/// runs like any other: the formation holds inside the fence.
#[test]
fn a_mission_given_in_latitude_and_longitude_runs() {
    let _g = shared();
    let s = Scratch::new("latlon");
    let file = "configs/geo/lake-latlon.toml";
    let text = fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join(file)).unwrap();
    assert!(text.contains("[origin]") && text.contains("{ lat_deg = 46.4900, lon_deg = 6.6640 }"));
    // Positions on the globe, in the paper's world (the formation's figures under
    // navigation error are README "Navigation error"'s).
    let sum = sim_in(file, &s.path("run"), &PAPERS_WORLD);
    for id in ["auv2", "auv3"] {
        let hf = sum["followers"][id]["heading_frame"]["rms_error_m"]
            .as_f64()
            .unwrap();
        assert!(hf < 1.0, "{id}: {hf} m");
    }
    let safety = &sum["safety"];
    assert_eq!(safety["geofence_outside_s"].as_f64(), Some(0.0), "{safety}");
    assert!(
        safety["min_distance_m"].as_f64().unwrap() >= 10.0,
        "{safety}"
    );
    // The leader flew the whole plan: its last leg runs west along 46.49 N, and at the
    // end it is past the last waypoint (the origin's longitude) on that line.
    let trace = fs::read_to_string(s.path("run/trace.csv")).unwrap();
    let last: Vec<f64> = trace
        .lines()
        .rfind(|l| l.split(',').nth(1) == Some("auv1"))
        .unwrap()
        .split(',')
        .skip(2)
        .take(2)
        .map(|x| x.parse().unwrap())
        .collect();
    let origin = shoal_core::geodesy::Origin {
        lat_deg: 46.5,
        lon_deg: 6.63,
    };
    let end = origin.to_local(46.49, 6.63);
    assert!(
        last[0] < end.e && (last[1] - end.n).abs() < 30.0,
        "auv1 ends at {last:?}, the plan's last waypoint is {end:?}"
    );
}

/// A run writes into `DIR/partial/` as it runs: killed mid-run, it leaves the earlier
/// run in `DIR` untouched and its own trace up to the kill in `partial/`; the next
/// complete run replaces both.
#[test]
fn an_interrupted_run_leaves_the_earlier_run_untouched_and_its_record_in_partial() {
    let _g = shared();
    let s = Scratch::new("partial");
    let out = s.path("run");
    sim("configs/paper/fig2-constrained.toml", &out);
    let files = [
        "summary.json",
        "trace.csv",
        "events.jsonl",
        "trajectory.svg",
        "errors.svg",
    ];
    let before: Vec<Vec<u8>> = files
        .iter()
        .map(|f| fs::read(out.join(f)).unwrap())
        .collect();
    assert!(!out.join("partial").exists());
    // The 90-minute survey takes minutes in a debug build: killed once its partial trace
    // has a few hundred ticks.
    let mut child = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["sim", "configs/survey-32.toml", "--quiet", "--out"])
        .arg(&out)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .spawn()
        .unwrap();
    let partial = out.join("partial/trace.csv");
    let t0 = std::time::Instant::now();
    let rows = loop {
        let n = fs::read_to_string(&partial).map_or(0, |t| t.lines().count());
        if n > 32 * 300 || t0.elapsed().as_secs() > 120 {
            break n;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    child.kill().unwrap();
    let status = child.wait().unwrap();
    assert!(
        !status.success(),
        "the survey finished before it was killed"
    );
    assert!(
        rows > 32 * 300,
        "{rows} rows in the partial trace after 120 s"
    );
    for (f, b) in files.iter().zip(&before) {
        assert_eq!(&fs::read(out.join(f)).unwrap(), b, "{f} changed");
    }
    // The partial trace: the header (the survey's navigation is compass: its columns
    // too; its followers fuse ranges in their formation's frame: the estimate's), then
    // every vehicle's rows tick by tick from 0.
    let trace = fs::read_to_string(&partial).unwrap();
    let mut lines = trace.lines();
    assert_eq!(
        lines.next(),
        Some("t_s,id,e_m,n_m,heading_deg,speed_mps,ex_m,ey_m,estimate_age_s,nav_e_m,nav_n_m,nav_sd_m,est_e_m,est_n_m,est_sd_m")
    );
    let first: Vec<&str> = lines.clone().take(32).collect();
    assert!(first.iter().all(|l| l.starts_with("0.000,")), "{first:?}");
    let t300 = lines.nth(32 * 299).unwrap();
    assert!(t300.starts_with("29.900,auv1,"), "{t300}");
    // A directory holding only an interrupted run's record is a run folder, and the next
    // complete run takes its place.
    for f in files {
        fs::remove_file(out.join(f)).unwrap();
    }
    let sum = sim("configs/paper/fig2-constrained.toml", &out);
    assert_eq!(sum["mission"], "paper-fig2-constrained");
    assert!(!out.join("partial").exists());
    assert_eq!(fs::read(out.join("trace.csv")).unwrap(), before[1]);
}

/// `shoal bench` times real work: the last timed run of each mission, analysed, has the
/// figures `shoal sim` writes for the same mission.
#[test]
fn a_bench_runs_the_mission_shoal_sim_runs() {
    let _g = shared();
    let s = Scratch::new("bench-metrics");
    for mission in [
        "configs/paper/fig2-constrained.toml",
        "configs/beyond-paper/fig2-constrained.toml",
    ] {
        let out = s.0.join(mission.replace('/', "-"));
        let sum = sim(mission, &out);
        let o = shoal(&["bench", mission, "--seconds", "0.1"]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stdout);
        let line = text
            .lines()
            .find(|l| l.contains(": auv2 rms_error_m "))
            .unwrap_or_else(|| panic!("{mission}: no metrics in\n{text}"));
        let f = &sum["followers"]["auv2"];
        for key in ["rms_error_m", "max_error_m", "final_error_m"] {
            let got: f64 = line
                .split(&format!("{key} "))
                .nth(1)
                .and_then(|r| r.split([',', ' ']).next())
                .and_then(|x| x.parse().ok())
                .unwrap_or_else(|| panic!("{mission}: no {key} in {line}"));
            assert_eq!(Some(got), f[key].as_f64(), "{mission}: {key}: {line}");
        }
    }
}
