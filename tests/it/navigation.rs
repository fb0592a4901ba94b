//! Vehicles that do not know exactly where they are, in `shoal sim`: the world keeps the
//! truth, the agents get what their navigation reports, and the run's figures are
//! against the truth (`configs/navigation/mixed-3.toml`: a GPS leader, a compass
//! follower, a DVL follower, in a current only the GPS and the DVL see).

use std::fs;
use std::process::Command;

use crate::common::*;

const MIXED: &str = "configs/navigation/mixed-3.toml";

#[test]
fn a_run_reports_each_navigation_against_the_truth_and_its_figures_are_true() {
    let _g = shared();
    let s = Scratch::new("nav-mixed");
    sim_set(MIXED, &s.path("run"), &[]);
    let sum = summary(&s.path("run"));
    let nav = &sum["navigation"];
    let rms = |id: &str| nav[id]["rms_error_m"].as_f64().unwrap();
    let within = |id: &str| nav[id]["within_95_fraction"].as_f64().unwrap();
    // The GPS leader stays within a few metres (one run is a handful of independent
    // GPS errors: the pooled honesty of the stated spreads is the sweep's to judge).
    assert!(rms("asv1") < 5.0 && within("asv1") > 0.7, "{nav}");
    // The followers dead-reckon: a compass bias of a degree or two over 900 m, and for
    // auv2 the current it cannot see (0.05 m/s for 600 s is 30 m).
    assert!(rms("auv2") > 5.0 && rms("auv3") > 2.0, "{nav}");
    for id in ["asv1", "auv2", "auv3"] {
        assert!(within(id) > 0.0, "{id}: {nav}");
        assert!(nav[id]["median_sd_m"].as_f64().unwrap() > 0.0, "{nav}");
    }
    // Honest enough to mean something over a few runs. One run is one draw of each
    // vehicle's biases, and a dead-reckoning error grows with the distance: a vehicle
    // whose heading error lies outside its stated 95 % has nearly all its samples
    // outside (with an earlier noise stream the mission's own seed, 3, left auv3 0.44
    // of its samples within). So the pool of the mission's seed and the next three
    // (0.988 when last measured; 0.971 over seeds 1-20, `scripts/navigation-results.sh`).
    let all_within = |sum: &serde_json::Value| {
        ["asv1", "auv2", "auv3"].map(|id| {
            sum["navigation"][id]["within_95_fraction"]
                .as_f64()
                .unwrap()
        })
    };
    let mut pool = all_within(&sum).to_vec();
    for seed in 4..=6 {
        let dir = s.path(&format!("seed-{seed}"));
        sim_set(MIXED, &dir, &[&format!("seed={seed}")]);
        pool.extend(all_within(&summary(&dir)));
    }
    let pooled = pool.iter().sum::<f64>() / pool.len() as f64;
    assert!(pooled > 0.8, "{pool:?}");
    // What the followers believed of their errors: metres, where the truth is tens.
    let f = &sum["followers"]["auv2"];
    let (truth, believed) = (
        f["rms_error_m"].as_f64().unwrap(),
        f["belief"]["rms_error_m"].as_f64().unwrap(),
    );
    assert!(
        believed < 0.5 * truth,
        "believed {believed} m, true {truth} m"
    );
    // The trace keeps its columns as the truth and adds the navigation's.
    let trace = fs::read_to_string(s.path("run/trace.csv")).unwrap();
    let mut lines = trace.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t_s,id,e_m,n_m,heading_deg,speed_mps,ex_m,ey_m,estimate_age_s,nav_e_m,nav_n_m,nav_sd_m,est_e_m,est_n_m,est_sd_m"
    );
    let last: Vec<f64> = trace
        .lines()
        .rev()
        .find(|l| l.contains(",auv2,"))
        .unwrap()
        .split(',')
        .filter_map(|x| x.parse().ok())
        .collect();
    // t, e, n, heading, speed, ex, ey, age, nav e, nav n, sd: the truth and the belief
    // apart by about the final error the summary gives.
    let off = (last[1] - last[8]).hypot(last[2] - last[9]);
    let fin = nav["auv2"]["final_error_m"].as_f64().unwrap();
    assert!((off - fin).abs() < 0.01, "{off} against {fin}");

    // The same mission with perfect navigation: the formation is truer, and there is no
    // `navigation` section and no navigation columns.
    sim_set(
        MIXED,
        &s.path("perfect"),
        &[
            "navigation.kind=\"perfect\"",
            "vehicle.asv1.navigation.kind=\"perfect\"",
            "vehicle.auv3.navigation.kind=\"perfect\"",
        ],
    );
    let p = summary(&s.path("perfect"));
    assert!(p.get("navigation").is_none(), "{p}");
    assert!(p["followers"]["auv2"].get("belief").is_none(), "{p}");
    let true_rms = |v: &serde_json::Value| v["followers"]["auv2"]["rms_error_m"].as_f64().unwrap();
    assert!(
        true_rms(&sum) > true_rms(&p) + 1.0,
        "{} against {}",
        true_rms(&sum),
        true_rms(&p)
    );
    let header = fs::read_to_string(s.path("perfect/trace.csv")).unwrap();
    assert!(header.starts_with("t_s,id,e_m,n_m,heading_deg,speed_mps,ex_m,ey_m,estimate_age_s\n"));
}

#[test]
fn the_same_seed_gives_the_same_navigation_and_another_seed_another() {
    let _g = shared();
    let s = Scratch::new("nav-seed");
    sim_set(MIXED, &s.path("a"), &[]);
    sim_set(MIXED, &s.path("b"), &[]);
    sim_set(MIXED, &s.path("c"), &["seed=4"]);
    let read = |d: &str| fs::read(s.path(d).join("trace.csv")).unwrap();
    assert_eq!(read("a"), read("b"));
    assert_ne!(read("a"), read("c"));
}

#[test]
fn a_bad_navigation_field_is_named_and_nothing_runs() {
    let _g = shared();
    let s = Scratch::new("nav-bad");
    assert_refuses(
        "sim",
        MIXED,
        &s,
        &[
            (
                "navigation.kind=\"ins\"",
                "navigation.kind: unknown navigation kind \"ins\"",
            ),
            (
                "navigation.gps_tau_s=0.0",
                "navigation.gps_tau_s: must be positive",
            ),
            (
                "vehicle.auv2.navigation.heading_bias_sd_deg=-1.0",
                "heading_bias_sd_deg: must be zero or more",
            ),
            (
                "navigation.speed_scale_sd=0.9",
                "navigation.speed_scale_sd: must be at most 0.5",
            ),
        ],
    );
}

#[test]
fn shoal_check_warns_of_a_navigation_field_that_has_no_effect() {
    let _g = shared();
    let s = Scratch::new("nav-inert");
    let key = root().join("configs/keys/test.key");
    let text = fs::read_to_string(root().join(MIXED))
        .unwrap()
        .replace(
            "\"../keys/test.key\"",
            &format!("{:?}", key.display().to_string()),
        )
        .replace(
            "navigation = { kind = \"dvl\" }",
            "navigation = { kind = \"dvl\", speed_scale_sd = 0.1 }",
        );
    let file = s.path("inert.toml");
    fs::write(&file, text).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .arg("check")
        .arg(&file)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains(&format!(
            "warning: {}: vehicle[2].navigation.speed_scale_sd is set but has no effect with kind \"dvl\" (auv3)",
            file.display()
        )),
        "{err}"
    );
    // The committed mission itself sets nothing idle; that its separation is kept
    // between believed positions (its three vehicles are at the surface) it is told.
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["check", MIXED])
        .current_dir(root())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success() && !err.contains("no effect"), "{o:?}");
    assert!(
        err.contains("safety.min_separation_m (10 m) is kept between where the vehicles' navigation puts them: with navigation error (asv1 has \"gps\")"),
        "{err}"
    );
}
