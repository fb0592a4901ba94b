//! Depth, in `shoal sim`: `configs/beyond-paper/lake-asv.toml` (a GPS surface leader,
//! compass AUVs at 5, 10 and 15 m). Followers hold their depth slots, frames carry
//! depth (the extended 25-byte state), separation is 3-D, and a depth that cannot be
//! flown is refused with its field named.

use std::fs;

use crate::common::*;

const LAKE: &str = "configs/beyond-paper/lake-asv.toml";

/// The lake mission shortened to two lanes, with perfect navigation and the vehicles
/// their model: what is left is the guidance, the depth loop and the separation.
const CALM: [&str; 5] = [
    "duration_s=1800.0",
    "navigation.kind=\"perfect\"",
    "vehicle.asv1.navigation={ kind = \"perfect\" }",
    "sim.model_mismatch=0.0",
    // No weave to speak of: lake-asv's makes its ranges see across their line, and a
    // perfect navigation needs none (a 1 cm weave turns nothing).
    "vehicle.*.weave={ amplitude_m = 0.01, period_s = 90.0 }",
];

#[test]
fn followers_hold_their_depth_slots_and_frames_carry_depth() {
    let _g = shared();
    let s = Scratch::new("depth-lake");
    sim_set(LAKE, &s.path("run"), &["duration_s=1800.0"]);
    let sum = summary(&s.path("run"));
    for (id, z) in [("auv2", 5.0), ("auv3", 10.0), ("auv4", 15.0)] {
        let d = &sum["followers"][id]["depth"];
        let worst = d["max_error_m"].as_f64().unwrap();
        assert!(
            worst <= 0.5,
            "{id} off its {z} m depth slot by {worst} m: {d}"
        );
        // The extended frame: the state's 23 bytes and two for depth and uncertainty.
        let link = &sum["links"][format!("asv1->{id}")];
        assert_eq!(link["frame_bytes"].as_u64(), Some(25), "{link}");
    }
    // The trace: the truth's columns, then depth, the navigation beside them and the
    // followers' estimates from the ranges.
    let trace = fs::read_to_string(s.path("run/trace.csv")).unwrap();
    let mut lines = trace.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t_s,id,e_m,n_m,heading_deg,speed_mps,ex_m,ey_m,estimate_age_s,depth_m,nav_e_m,nav_n_m,nav_depth_m,nav_sd_m,est_e_m,est_n_m,est_sd_m"
    );
    let last: Vec<&str> = trace.lines().rev().take(4).collect();
    for row in last {
        let f: Vec<&str> = row.split(',').collect();
        let want = match f[1] {
            "asv1" => 0.0,
            "auv2" => 5.0,
            "auv3" => 10.0,
            _ => 15.0,
        };
        let depth: f64 = f[9].parse().unwrap();
        assert!((depth - want).abs() < 0.5, "{row}");
        assert_eq!(
            f[9], f[12],
            "a pressure sensor: navigation depth is the truth's"
        );
    }
}

#[test]
fn two_vehicles_on_one_horizontal_slot_ten_metres_apart_in_depth_need_no_separation_manoeuvre() {
    let _g = shared();
    let s = Scratch::new("depth-stack");
    // auv3 on auv2's horizontal slot, 10 m deeper (auv4 is 42 m from both), starting
    // there.
    let stack = "vehicle.auv3.offset={ x = -30.0, y = -30.0, z = 15.0 }";
    let below = "vehicle.auv3.start={ e = -30.0, n = 30.0, heading_deg = 90.0, speed_mps = 1.5 }";
    let run = |name: &str, extra: &[&str]| {
        let mut sets = CALM.to_vec();
        sets.extend_from_slice(extra);
        sim_set(LAKE, &s.path(name), &sets);
        summary(&s.path(name))
    };
    let kept = run("kept", &[stack, below, "safety.min_separation_m=10.0"]);
    let off = run("off", &[stack, below, "safety.min_separation_m=0.0"]);
    // Separation keeping never bound: every figure is the one without it.
    assert_eq!(kept["followers"], off["followers"]);
    let min = kept["safety"]["min_distance_m"].as_f64().unwrap();
    assert!((9.5..10.5).contains(&min), "stacked 10 m apart: {min}");
    // On one depth, the same slot (auv3 coming from its own start, 60 m away) is kept
    // apart: separation moves them.
    let flat = "vehicle.auv3.offset={ x = -30.0, y = -30.0, z = 5.0 }";
    let same = run("same", &[flat, "safety.min_separation_m=10.0"]);
    let apart = run("apart", &[flat, "safety.min_separation_m=0.0"]);
    assert_ne!(same["followers"], apart["followers"]);
    let min = same["safety"]["min_distance_m"].as_f64().unwrap();
    assert!(min > 5.0, "one slot at one depth: kept {min} m apart");
}

#[test]
fn a_depth_that_cannot_be_flown_is_refused_with_its_field_named_and_nothing_runs() {
    let _g = shared();
    let s = Scratch::new("depth-bad");
    assert_refuses(
        "sim",
        LAKE,
        &s,
        &[
            (
                "vehicle.asv1.depth_m=-1.0",
                "vehicle.asv1.depth_m: must be zero or more, found -1",
            ),
            (
                "vehicle.auv2.offset={ x = -30.0, y = -30.0, z = -2.0 }",
                "vehicle.auv2.offset.z: puts auv2 2.0 m above the surface",
            ),
            (
                "vehicle.auv4.offset={ x = -60.0, y = 0.0, z = 150.0 }",
                "vehicle.auv4.offset.z: puts auv4 at 150 m, below its model.max_depth_m (100 m)",
            ),
            (
                "vehicle.auv2.model={ max_depth_m = 500.0 }",
                "vehicle.auv2.model.max_depth_m: at most 400 m (the frame codec's depth field)",
            ),
        ],
    );
}
