//! The safety envelope from outside, in `shoal sim`: the `[safety]` section is read and
//! checked, and `summary.json`'s `safety` object reports what the run did (the true
//! distances between vehicles, the time outside the geofence, lost followers, expired
//! setpoints, the abort); a scheduled abort stops a chain of five, and separation
//! keeping holds every committed mission to its `min_separation_m`.

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use shoal_core::Mission;

use crate::common::*;

fn shoal(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(args)
        .current_dir(root())
        .output()
        .unwrap()
}

/// fig2-constrained's two vehicles with a `[safety]` section instead of its own (which
/// turns separation keeping off, as the paper has none).
fn mission(safety: &str) -> String {
    let base = fs::read_to_string(root().join("configs/paper/fig2-constrained.toml")).unwrap();
    let (from, to) = (
        base.find("[safety]").unwrap(),
        base.find("min_separation_m = 0.0\n").unwrap() + "min_separation_m = 0.0\n".len(),
    );
    let base = format!("{}{}", &base[..from], &base[to..]);
    // The key file is relative to the mission file: point at the committed one.
    let key = root().join("configs/keys/test.key");
    let base = base.replace(
        "\"../keys/test.key\"",
        &format!("{:?}", key.display().to_string()),
    );
    format!("{base}\n[safety]\n{safety}\n")
}

#[test]
fn the_summary_reports_distances_fence_time_lost_followers_and_expiries() {
    let _g = shared();
    let s = Scratch::new("safety-summary");
    let file = s.path("m.toml");
    // A fence that the follower starts 10 m outside of (it starts at (-40, 0)).
    fs::write(
        &file,
        mission("geofence = [[-30.0, -50.0], [400.0, -50.0], [400.0, 500.0], [-30.0, 500.0]]"),
    )
    .unwrap();
    let out = s.path("run");
    let o = shoal(&[
        "sim",
        file.to_str().unwrap(),
        "-q",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sum = summary(&out);
    let sf = &sum["safety"];
    assert_eq!(sf["min_distance_pair"], serde_json::json!(["auv1", "auv2"]));
    let d = sf["min_distance_m"].as_f64().unwrap();
    // The follower comes closest to its leader in the turn, separation keeping (the
    // default 10 m here) or not.
    assert!(d > 0.0 && d < 20.0, "{sf}");
    let t = sf["min_distance_t_s"].as_f64().unwrap();
    assert!((190.0..260.0).contains(&t), "closest in the turn: {sf}");
    let outside = sf["geofence_outside_s"].as_f64().unwrap();
    let worst = sf["geofence_max_outside_m"].as_f64().unwrap();
    assert!(outside > 0.5 && outside < 60.0, "{sf}");
    assert!((9.0..=10.5).contains(&worst), "it started 10 m out: {sf}");
    assert_eq!(
        sf["lost"]["auv2"],
        serde_json::json!({"seconds": 0.0, "episodes": 0})
    );
    assert_eq!(sf["expired_setpoints"]["auv2"], 0);
    assert!(sf["aborted_at_s"].is_null());
}

#[test]
fn a_waypoint_outside_the_fence_is_refused_and_bad_safety_fields_are_named() {
    let _g = shared();
    let s = Scratch::new("safety-bad");
    let file = s.path("m.toml");
    let out = s.path("run");
    for (safety, wants) in [
        (
            // The leader's first waypoint, (300, 0), is east of this fence.
            "geofence = [[-100.0, -100.0], [200.0, -100.0], [200.0, 500.0], [-100.0, 500.0]]",
            &["vehicle[0].waypoints[0]: (300, 0) is outside safety.geofence"][..],
        ),
        (
            "on_end = \"continue\"\nsetpoint_ttl_s = -1.0\ngeofence = [[0.0, 0.0], [1.0, 1.0]]\n\
             [[safety.abort]]\nat_s = 10.0\nfrom = \"auv9\"\n\
             [[safety.abort]]\nat_s = 420.0\nfrom = \"auv1\"",
            &[
                "safety.on_end: expected \"hold\" or \"stop\"",
                "safety.setpoint_ttl_s: must be positive",
                "safety.geofence: a polygon needs at least 3 corners",
                "safety.abort[0].from: no vehicle \"auv9\"",
                "safety.abort[1].at_s: must be less than duration_s (420), found 420",
            ][..],
        ),
    ] {
        fs::write(&file, mission(safety)).unwrap();
        let o = shoal(&[
            "sim",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2));
        let err = String::from_utf8_lossy(&o.stderr);
        for want in wants {
            assert!(err.contains(want), "{want} in:\n{err}");
        }
        assert!(!out.exists(), "bad input creates no run folder");
    }
}

#[test]
fn slots_closer_than_the_separation_are_warned_about() {
    let _g = shared();
    let s = Scratch::new("safety-slots");
    let file = s.path("m.toml");
    fs::write(&file, mission("min_separation_m = 40.0")).unwrap();
    let o = shoal(&["check", file.to_str().unwrap()]);
    assert!(o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    // D = (-20, -30): the follower's slot is 36.1 m from its leader.
    assert!(
        err.contains("the slots of auv1 and auv2 are 36.1 m apart, closer than safety.min_separation_m (40 m)"),
        "{err}"
    );
}

#[test]
fn a_follower_lost_for_200_s_in_a_turn_holds_inside_the_fence_and_rejoins() {
    let _g = shared();
    let s = Scratch::new("safety-lost");
    let out = s.path("run");
    let o = shoal(&[
        "sim",
        "configs/safety/lost-in-turn.toml",
        "-q",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sum = summary(&out);
    let sf = &sum["safety"];
    // The last fix before the outage is from 80 s: lost from 140 s until the fix at
    // 300 s, once.
    assert_eq!(sf["lost"]["auv2"]["episodes"], 1, "{sf}");
    let lost = sf["lost"]["auv2"]["seconds"].as_f64().unwrap();
    assert!((150.0..170.0).contains(&lost), "{sf}");
    assert_eq!(sf["geofence_outside_s"], 0.0, "{sf}");
    let min_sep = min_separation("configs/safety/lost-in-turn.toml");
    assert_eq!(min_sep, 10.0);
    assert!(sf["min_distance_m"].as_f64().unwrap() >= min_sep, "{sf}");
    // It held: it moved little while lost, and it is back in its slot at the end.
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let at = |t: &str| -> (f64, f64) {
        let row = trace
            .lines()
            .find(|l| l.starts_with(&format!("{t},auv2,")))
            .unwrap();
        let f: Vec<&str> = row.split(',').collect();
        (f[2].parse().unwrap(), f[3].parse().unwrap())
    };
    let (a, b) = (at("150.000"), at("290.000"));
    assert!(
        (a.0 - b.0).hypot(a.1 - b.1) < 30.0,
        "held near {a:?}, was at {b:?}"
    );
    assert!(sum["followers"]["auv2"]["final_error_m"].as_f64().unwrap() < 2.0);
}

/// The events of `events.jsonl`, as JSON objects.
fn events(dir: &std::path::Path) -> Vec<serde_json::Value> {
    fs::read_to_string(dir.join("events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

#[test]
fn an_abort_at_300_s_puts_every_vehicle_of_a_chain_of_five_in_on_end_within_two_periods() {
    let _g = shared();
    let s = Scratch::new("safety-abort");
    let out = s.path("run");
    let file = "configs/safety/abort-chain-5.toml";
    let o = shoal(&["sim", file, "-q", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let m = shoal_core::Mission::parse(&fs::read_to_string(root().join(file)).unwrap()).unwrap();
    let period = m.channel.period_s;
    let ids: Vec<&str> = m.vehicles.iter().map(|v| v.id.as_str()).collect();
    assert_eq!((ids.len(), m.safety.aborts[0].at_s), (5, 300.0));
    let bar = 300.0 + 2.0 * period;
    let ev = events(&out);

    // Every vehicle's gateway took it once, auv1's from the schedule at 300 s, the
    // others from the water, all within two periods.
    for id in &ids {
        let took: Vec<&serde_json::Value> = ev
            .iter()
            .filter(|e| e["event"] == "abort" && e["dst"] == *id)
            .collect();
        assert_eq!(took.len(), 1, "{id}: {took:?}");
        let t = took[0]["t_s"].as_f64().unwrap();
        assert!((300.0..=bar).contains(&t), "{id} took it at {t}");
        assert_eq!(took[0]["src"], "auv1", "asked for on auv1");
        let want = if *id == "auv1" { "scheduled" } else { "heard" };
        assert_eq!(took[0]["reason"], want, "{id}");
    }
    // Each gateway sent one abort frame, no more: the relay ends.
    for id in &ids {
        let sent: Vec<f64> = ev
            .iter()
            .filter(|e| e["event"] == "tx" && e["kind"] == "abort" && e["src"] == *id)
            .map(|e| e["t_s"].as_f64().unwrap())
            .collect();
        assert_eq!(sent.len(), 1, "{id}: {sent:?}");
        assert!(sent[0] <= bar, "{id} sent it at {}", sent[0]);
    }
    // They are frames like any other in the log: heard (rx) down the chain.
    assert!(ev
        .iter()
        .any(|e| e["event"] == "rx" && e["kind"] == "abort" && e["dst"] == "auv5"));

    // The run record: the first abort, and when each autopilot took on_end for good.
    let sum = summary(&out);
    let sf = &sum["safety"];
    assert_eq!(sf["aborted_at_s"], 300.0, "{sf}");
    for id in &ids {
        let t = sf["on_end_s"][id]
            .as_f64()
            .unwrap_or_else(|| panic!("{id} never stayed in on_end: {sf}"));
        assert!((300.0..=bar).contains(&t), "{id} in on_end from {t}");
    }
    // And they stayed there: each holds within reach of where it was, at rest, to
    // the end (its frontseat loiters within 10 m of its point).
    let trace = fs::read_to_string(out.join("trace.csv")).unwrap();
    for id in &ids {
        let from = sf["on_end_s"][id].as_f64().unwrap();
        let rows: Vec<(f64, f64, f64, f64)> = trace
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect::<Vec<_>>())
            .filter(|f| f[1] == *id)
            .map(|f| {
                let x = |i: usize| f[i].parse::<f64>().unwrap();
                (x(0), x(2), x(3), x(5))
            })
            .filter(|r| r.0 >= from)
            .collect();
        let (e0, n0) = (rows[0].1, rows[0].2);
        let drift = rows
            .iter()
            .map(|r| (r.1 - e0).hypot(r.2 - n0))
            .fold(0.0, f64::max);
        assert!(drift < 15.0, "{id} moved {drift} m while holding");
        let last = rows.last().unwrap();
        assert!(
            last.0 > 1199.0 && last.3 < 0.05,
            "{id} at the end: {last:?}"
        );
    }
}

/// `safety.min_separation_m` of a mission file, as shoal reads it.
fn min_separation(file: &str) -> f64 {
    let text = fs::read_to_string(root().join(file)).unwrap();
    Mission::parse(&text)
        .unwrap_or_else(|e| panic!("{file}: {e}"))
        .safety
        .min_separation_m
}

/// The smallest true distance between two vehicles over a `shoal sim` run of `mission`
/// with `--set` each of `sets`.
fn min_distance(mission: &Path, out: &Path, sets: &[&str]) -> f64 {
    let mut args = vec![
        "sim",
        mission.to_str().unwrap(),
        "-q",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend(sets.iter().flat_map(|s| ["--set", s]));
    let o = shoal(&args);
    assert!(
        o.status.success(),
        "{}: {}",
        mission.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    summary(out)["safety"]["min_distance_m"].as_f64().unwrap()
}

fn missions(dir: &Path, found: &mut Vec<PathBuf>) {
    for e in fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            missions(&p, found);
        } else if p.extension().is_some_and(|x| x == "toml") {
            found.push(p);
        }
    }
}

#[test]
fn every_committed_mission_keeps_its_min_separation() {
    let _g = shared();
    let s = Scratch::new("safety-every");
    let mut files = Vec::new();
    missions(&root().join("configs"), &mut files);
    files.sort();
    assert!(files.len() >= 12, "{files:?}");
    // One `shoal sim` per core at a time: this test is often the only one running.
    let jobs: Vec<(usize, &PathBuf)> = files.iter().enumerate().collect();
    in_parallel(jobs, |(i, file)| {
        let rel = file.strip_prefix(root()).unwrap().to_str().unwrap();
        let min_sep = min_separation(rel);
        if min_sep <= 0.0 {
            // It asks for no separation (and says why in its comments).
            return;
        }
        let text = fs::read_to_string(file).unwrap();
        let warned = Mission::parse(&text).unwrap().believed_separation_warning();
        if warned.is_none() {
            // Perfect navigation, or vehicles kept apart by depth: by the truth.
            let d = min_distance(file, &s.path(&format!("run{i}")), &[]);
            assert!(
                d >= min_sep,
                "{rel}: two vehicles came within {d} m, closer than its min_separation_m ({min_sep} m)"
            );
        } else {
            // With navigation error separation is kept between believed positions, and
            // `shoal check` says so: the keeping itself is judged in the paper's world.
            let d = min_distance(file, &s.path(&format!("run{i}")), &PAPERS_WORLD);
            assert!(
                d >= min_sep,
                "{rel} in the paper's world: two vehicles came within {d} m, closer than its min_separation_m ({min_sep} m)"
            );
        }
    });
}

#[test]
fn the_lawnmower_with_crossing_legs_runs_home_inside_its_fence() {
    let _g = shared();
    // The scenario the restart test (tests/runtime.rs) kills the leader in: without a
    // restart its leader surveys, transits back across the lanes, and ends at home.
    let s = Scratch::new("safety-lawnmower");
    let out = s.path("run");
    let o = shoal(&[
        "sim",
        "configs/safety/lawnmower-crossing.toml",
        "-q",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sum = summary(&out);
    let sf = &sum["safety"];
    assert_eq!(sf["geofence_outside_s"], 0.0, "{sf}");
    assert!(sf["min_distance_m"].as_f64().unwrap() >= 10.0, "{sf}");
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let home = trace
        .lines()
        .filter(|l| l.contains(",auv1,"))
        .map(|l| {
            let f: Vec<f64> = l
                .split(',')
                .skip(2)
                .take(2)
                .map(|x| x.parse().unwrap())
                .collect();
            f[0].hypot(f[1])
        })
        .skip(100) // it starts there
        .fold(f64::INFINITY, f64::min);
    assert!(home < 1.0, "closest to home after the start: {home} m");
    assert!(sum["followers"]["auv2"]["final_error_m"].as_f64().unwrap() < 2.0);
}

#[test]
fn two_followers_given_the_same_slot_are_kept_apart() {
    let _g = shared();
    let s = Scratch::new("safety-same-slot");
    let file = "configs/safety/same-slot.toml";
    let min_sep = min_separation(file);
    assert_eq!(min_sep, 10.0);
    let kept = min_distance(&root().join(file), &s.path("kept"), &[]);
    assert!(kept >= min_sep / 2.0, "kept {kept} m apart");
    // The same mission with separation keeping off: they meet in the slot.
    let key = root().join("configs/keys/test.key");
    let off = fs::read_to_string(root().join(file))
        .unwrap()
        .replace("min_separation_m = 10.0", "min_separation_m = 0.0")
        .replace(
            "\"../keys/test.key\"",
            &format!("{:?}", key.display().to_string()),
        );
    assert!(off.contains("min_separation_m = 0.0"));
    fs::write(s.path("off.toml"), off).unwrap();
    let apart = min_distance(&s.path("off.toml"), &s.path("off"), &[]);
    assert!(
        apart < min_sep / 2.0,
        "without keeping they come within {apart} m (kept: {kept} m)"
    );
}

#[test]
fn a_follower_whose_slot_lies_outside_the_fence_holds_a_turn_inside_it() {
    let _g = shared();
    let s = Scratch::new("safety-slot-outside");
    let out = s.path("run");
    sim("configs/safety/slot-outside-fence.toml", &out);
    let sf = &summary(&out)["safety"];
    // Never out by the truth (it went 42 m out before), and it holds the inside track:
    // its slot is 30 m beyond the edge, and it keeps a turn (17 m) inside it.
    assert_eq!(sf["geofence_outside_s"], 0.0, "{sf}");
    let trace = fs::read_to_string(out.join("trace.csv")).unwrap();
    let souths: Vec<f64> = trace
        .lines()
        .filter(|l| l.contains(",auv2,"))
        .filter_map(|l| l.split(',').nth(3)?.parse().ok())
        .skip(3000)
        .collect();
    let (lo, hi) = souths
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &n| {
            (a.min(n), b.max(n))
        });
    assert!(
        lo > -50.0 && hi < -25.0,
        "auv2 between {lo} and {hi} m north"
    );
}

#[test]
fn every_safety_mission_stays_inside_its_fence_by_the_truth_with_compass_navigation() {
    let _g = shared();
    let s = Scratch::new("safety-compass");
    let mut files = Vec::new();
    missions(&root().join("configs/safety"), &mut files);
    files.sort();
    for (i, file) in files.iter().enumerate() {
        let rel = file.strip_prefix(root()).unwrap().to_str().unwrap();
        let seeds: &[&str] = if rel.ends_with("slot-outside-fence.toml") {
            // Its navigation drifts 20-40 m over the leg, seed by seed.
            &["seed=1", "seed=2", "seed=3"]
        } else {
            &["seed=1"]
        };
        for seed in seeds {
            let out = s.path(&format!("run{i}-{seed}"));
            sim_set(rel, &out, &["navigation.kind=\"compass\"", seed]);
            let sum = summary(&out);
            let out_m = sum["safety"]["geofence_max_outside_m"].as_f64().unwrap();
            assert!(out_m <= 5.0, "{rel} {seed}: {out_m} m outside by the truth");
            assert!(
                sum["navigation"].as_object().is_some_and(|n| !n.is_empty()),
                "{rel}"
            );
        }
    }
}
