//! shoal's own methods against the paper's, in `shoal sim`, on the missions of
//! `configs/beyond-paper/` (arcs for the formation, the `mission` estimator, the
//! `shoal` law): the heading-frame errors of `summary.json` (the slot in its own
//! leader's true heading frame, after `settle_s`), in the paper's world (every vehicle
//! knows where it is and is its model: `common::PAPERS_WORLD`).

use std::fs;
use std::process::Command;

use crate::common::*;

/// `summary.json`'s followers of a `shoal sim` run of `mission`.
fn followers(s: &Scratch, mission: &str) -> serde_json::Value {
    let out = s.path(&mission.replace('/', "-"));
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["sim", mission, "-q", "--out", out.to_str().unwrap()])
        .args(PAPERS_WORLD.iter().flat_map(|s| ["--set", s]))
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    summary(&out)["followers"].clone()
}

fn hf(f: &serde_json::Value, id: &str, key: &str) -> f64 {
    f[id]["heading_frame"][key].as_f64().unwrap()
}

#[test]
fn fig2_with_shoals_methods_holds_metres_where_the_paper_law_is_off_by_tens() {
    let _g = shared();
    let s = Scratch::new("beyond-fig2");
    let shoal = followers(&s, "configs/beyond-paper/fig2-constrained.toml");
    let paper = followers(&s, "configs/paper/fig2-constrained.toml");
    let (rms, max) = (
        hf(&shoal, "auv2", "rms_error_m"),
        hf(&shoal, "auv2", "max_error_m"),
    );
    assert!(rms <= 3.0 && max <= 12.0, "shoal: rms {rms} m, max {max} m");
    let paper_rms = hf(&paper, "auv2", "rms_error_m");
    assert!(
        paper_rms > 10.0 * rms,
        "paper {paper_rms} m against {rms} m"
    );
    let ideal = followers(&s, "configs/beyond-paper/fig2-ideal.toml");
    let rms = hf(&ideal, "auv2", "rms_error_m");
    assert!(rms <= 2.0, "ideal channel: rms {rms} m");
}

#[test]
fn a_steady_cross_current_leaves_no_steady_error() {
    let _g = shared();
    let s = Scratch::new("beyond-current");
    let file = "configs/beyond-paper/cross-current.toml";
    // The mission's current is a cross current on its northbound leg.
    let m = shoal_core::Mission::parse(&fs::read_to_string(root().join(file)).unwrap()).unwrap();
    assert_eq!(m.sim.current, (0.1, 0.0));
    let f = followers(&s, file);
    for axis in ["rms_ex_m", "rms_ey_m"] {
        let e = hf(&f, "auv2", axis);
        assert!(e <= 0.5, "{axis}: {e} m");
    }
    // The paper's law on the same mission settles off its slot.
    let paper = fs::read_to_string(root().join(file))
        .unwrap()
        .replace(
            "offset = { x = -20.0, y = -30.0 }",
            "offset = { x = -20.0, y = -30.0 }\nguidance = { law = \"paper\" }\npredictor = \"dead-reckoning\"",
        )
        .replace(
            "waypoints = [[0.0, 3000.0]]",
            "waypoints = [[0.0, 3000.0]]\nturns = \"waypoint\"\nframe = \"paper\"",
        )
        .replace(
            "\"../keys/test.key\"",
            &format!(
                "{:?}",
                root().join("configs/keys/test.key").display().to_string()
            ),
        );
    assert!(paper.contains("law = \"paper\""));
    fs::write(s.path("paper.toml"), paper).unwrap();
    let p = followers(&s, s.path("paper.toml").to_str().unwrap());
    assert!(hf(&p, "auv2", "rms_ey_m") > 0.5, "{p}");
}

#[test]
fn chain_5_with_shoals_methods_does_not_grow_with_depth() {
    let _g = shared();
    let s = Scratch::new("beyond-chain5");
    let f = followers(&s, "configs/beyond-paper/chain-5.toml");
    let ids = ["auv2", "auv3", "auv4", "auv5"];
    for id in ids {
        let rms = hf(&f, id, "rms_error_m");
        assert!(rms <= 3.0, "{id}: rms {rms} m");
    }
    // Each slot is its offset in its leader's heading frame, computed once for the
    // formation, and the leader turns with smooth curvature: the error does not grow
    // down the chain (README: 0.05 m at the first and at the fourth).
    let first = hf(&f, "auv2", "rms_error_m");
    for id in &ids[1..] {
        let rms = hf(&f, id, "rms_error_m");
        assert!(
            rms <= 1.5 * first,
            "{id}: rms {rms} m, the first's {first} m"
        );
    }
    // The paper's law on chain-5 grows to 13 m at the fourth; shoal's stays within a
    // few metres at every depth.
    let paper = followers(&s, "configs/chain-5.toml");
    let fourth = hf(&f, "auv5", "rms_error_m");
    let paper_fourth = hf(&paper, "auv5", "rms_error_m");
    assert!(
        4.0 * fourth <= paper_fourth,
        "fourth {fourth} m, paper's {paper_fourth} m"
    );
}

#[test]
fn the_first_lane_and_turn_of_the_32_vehicle_survey_hold_metres() {
    let _g = shared();
    // The first 1500 s (the first lane and the turn onto the cross leg) of the V of 32:
    // the whole 90 minutes takes too long in a debug build (README has its figures).
    let s = Scratch::new("beyond-survey");
    let out = s.path("run");
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args([
            "sim",
            "configs/survey-32.toml",
            "--set",
            "duration_s=1500",
            "-q",
            "--out",
            out.to_str().unwrap(),
        ])
        .args(PAPERS_WORLD.iter().flat_map(|s| ["--set", s]))
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sum = summary(&out);
    let f = sum["followers"].as_object().unwrap();
    assert_eq!(f.len(), 31);
    for (id, m) in f {
        let (rms, max) = (
            m["heading_frame"]["rms_error_m"].as_f64().unwrap(),
            m["heading_frame"]["max_error_m"].as_f64().unwrap(),
        );
        assert!(rms <= 5.0 && max <= 25.0, "{id}: rms {rms} m, max {max} m");
        // What the shape computed down each chain gives (README: 1.2 m and 1.9 m at
        // worst in these 1500 s).
        assert!(rms <= 2.0 && max <= 5.0, "{id}: rms {rms} m, max {max} m");
    }
    let sf = &sum["safety"];
    assert!(sf["min_distance_m"].as_f64().unwrap() >= 10.0, "{sf}");
    for (id, l) in sf["lost"].as_object().unwrap() {
        assert_eq!(l["episodes"], 0, "{id} was lost");
    }
}
