//! Ranges from the frames heard: the world's channel carries each state frame from
//! where its sender truly was, and the receiving gateway node turns its time of arrival
//! into a range from its sender's TDMA slot, through the bus conversions `shoal sim`
//! and `shoal up` use. With perfect timing every range is the truth; with the default
//! errors they hold the spread the gateway states.

use std::path::Path;

use shoal::bus::{frame_of, heard_of, rx_msg, tx_msg};
use shoal::link::{codec_for, load_mission};
use shoal_channel_sim::World;
use shoal_core::state::{Nav, SharedState};
use shoal_gateway::{GatewayNode, Range};

/// Every range lake-asv's gateways take in its first 200 s (a GPS surface leader and
/// three compass AUVs at 5, 10 and 15 m, TDMA 20 s, 3 % bursty loss: ranges between
/// every depth, some frames lost), with the receiver, its depth, and the true slant and
/// horizontal distances at the send instant. No agent steers: the vehicles hold their
/// start, which is all a range needs. `edit` changes the mission first.
fn lake_ranges(edit: impl FnOnce(&mut shoal_core::Mission)) -> Vec<(usize, Range, f64, f64, f64)> {
    let loaded = load_mission(Path::new("configs/beyond-paper/lake-asv.toml")).unwrap();
    let mut mission = loaded.mission.clone();
    edit(&mut mission);
    let m = &mission;
    let (codec, _) = codec_for(&loaded, None, 0).unwrap();
    let n = m.vehicles.len();
    let mut world = World::new(m);
    let mut nodes: Vec<GatewayNode> = (0..n)
        .map(|i| GatewayNode::new(m, i, codec.clone()))
        .collect();
    let (mut navs, mut arrived, mut events) = (Vec::new(), Vec::new(), Vec::new());
    // Each vehicle's true position and depth at every tick, by tick.
    let mut truth: Vec<Vec<(shoal_core::Point, f64)>> = Vec::new();
    let mut ranges = Vec::new();
    let ticks = (200.0 / m.sim.control_period_s) as u64;
    for k in 0..ticks {
        let t = m.tick_time(k);
        world.nav(t, &mut navs);
        let now: Vec<Nav> = (0..n)
            .map(|i| *world.truth(i).unwrap_or(&navs[i]))
            .collect();
        truth.push(now.iter().map(|v| (v.pos, v.depth_m)).collect());
        for (i, node) in nodes.iter_mut().enumerate() {
            let v = &navs[i];
            let state = SharedState {
                src: i as u16,
                seq: k as u32,
                t_fix_s: t,
                pos: v.pos,
                heading: v.heading,
                speed_mps: v.speed_mps,
                frame_angle: v.heading,
                depth_m: v.depth_m,
                sd_m: v.sd_m,
            };
            if let Some(tx) = node.transmit(k, t, Some(state)) {
                world.transmit(frame_of(m, i, &tx_msg(m, i, t, &tx)).unwrap());
            }
        }
        world.deliver(t, &mut arrived, &mut events);
        for (i, node) in nodes.iter_mut().enumerate() {
            let heard = arrived
                .iter()
                .filter(|d| d.dst as usize == i)
                .filter_map(|d| heard_of(m, &rx_msg(m, d)));
            let out = node.hear(k, t, heard);
            ranges.extend(out.ranges.into_iter().map(|r| (i, r, navs[i].depth_m)));
        }
        world.set(t, &vec![None; n]);
    }
    ranges
        .into_iter()
        .map(|(dst, r, depth)| {
            let k = shoal_core::bus::tick_of(r.send_s, m.sim.control_period_s) as usize;
            let ((ps, zs), (pd, zd)) = (truth[k][r.src as usize], truth[k][dst]);
            (
                dst,
                r,
                depth,
                ps.distance(pd).hypot(zs - zd),
                ps.distance(pd),
            )
        })
        .collect()
}

#[test]
fn with_perfect_timing_every_tdma_state_gives_its_senders_true_slant_range() {
    // No clock, sound speed, modem delay or timing error: what is left is geometry.
    let ranges = lake_ranges(|m| {
        let c = &mut m.channel;
        (c.sound_speed_error_mps, c.modem_delay_error_s) = (0.0, 0.0);
        (c.ranging.jitter_sd_s, c.ranging.outlier_rate) = (0.0, 0.0);
        (m.clock.offset_sd_s, m.clock.drift_sd_ppm) = (0.0, 0.0);
    });
    let n = 4;
    // Ten periods of four slots, less what was lost: every directed link ranged.
    assert!(ranges.len() > 80, "{}", ranges.len());
    let mut links = std::collections::BTreeSet::new();
    for &(dst, r, depth, slant, horizontal) in &ranges {
        links.insert((r.src, dst));
        assert!((r.slant_m - slant).abs() < 1e-6, "{r:?}: true {slant} m");
        // The sender's depth as its frame carries it (to a tenth of a metre) moves the
        // horizontal range by that much at most, the depths' difference being far
        // less than the range.
        let h = r.horizontal_m(depth);
        assert!((h - horizontal).abs() < 0.1, "{r:?}: horizontal {h}");
    }
    assert_eq!(links.len(), n * (n - 1), "{links:?}");
}

#[test]
fn with_the_default_timing_errors_ranges_hold_their_stated_spread_and_outliers_run_long() {
    // 5 ms jitter, 1 ms clocks and modem delay, 1 ppm drift, a sound speed 3 m/s off,
    // and 5 % multipath outliers up to 50 m long.
    let ranges = lake_ranges(|_| {});
    let z: Vec<f64> = ranges
        .iter()
        .map(|(_, r, _, slant, _)| (r.slant_m - slant) / r.sd_m)
        .collect();
    let within = z.iter().filter(|z| z.abs() <= 2.0).count() as f64 / z.len() as f64;
    // Gaussian: 95 % within two deviations; the outliers take some of that.
    assert!(within > 0.85 && within < 0.99, "{within}: {z:?}");
    // Nothing much shorter than the truth (multipath only lengthens), some much longer.
    assert!(z.iter().all(|&z| z > -4.0), "{z:?}");
    assert!(z.iter().any(|&z| z > 4.0), "{z:?}");
    // The stated spread: about 8 m (the 5 ms jitter is 7.3 m of sound).
    assert!(ranges.iter().all(|(_, r, ..)| r.sd_m > 7.0 && r.sd_m < 9.0));
}

/// lake-asv's followers.
const LAKE_FOLLOWERS: [&str; 3] = ["auv2", "auv3", "auv4"];

/// The true heading-frame RMS errors of followers `ids` in a run's summary.
fn follower_rms(sum: &serde_json::Value, ids: &[&str]) -> Vec<f64> {
    ids.iter()
        .map(|id| {
            sum["followers"][id]["heading_frame"]["rms_error_m"]
                .as_f64()
                .unwrap()
        })
        .collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// `shoal sim` of `mission` once per `(name, sets)`, into `s`'s folder `name` with
/// those `--set`s, and each run's summary, in order.
fn sim_runs<const N: usize>(
    s: &crate::common::Scratch,
    mission: &str,
    runs: [(&str, &[&str]); N],
) -> [serde_json::Value; N] {
    runs.map(|(name, sets)| {
        crate::common::sim_set(mission, &s.path(name), sets);
        crate::common::summary(&s.path(name))
    })
}

#[test]
fn ranges_correct_the_followers_navigation_and_the_record_keeps_every_one() {
    let _g = crate::common::shared();
    let s = crate::common::Scratch::new("ranging-fused");
    let lake = "configs/beyond-paper/lake-asv.toml";
    // Two lanes and a half: the first turns make the compass bias visible.
    let [on, off] = sim_runs(
        &s,
        lake,
        [
            ("on", &["duration_s=1800.0"]),
            (
                "off",
                &["duration_s=1800.0", "channel.ranging.enabled=false"],
            ),
        ],
    );
    let (r_on, r_off) = (
        follower_rms(&on, &LAKE_FOLLOWERS),
        follower_rms(&off, &LAKE_FOLLOWERS),
    );
    // auv4 lies behind its GPS leader, whose ranges see its along-track error and,
    // past the turns, its compass bias.
    assert!(r_on[2] < 0.5 * r_off[2], "auv4 {r_on:?} against {r_off:?}");
    assert!(
        mean(&r_on) < 0.75 * mean(&r_off),
        "{r_on:?} against {r_off:?}"
    );
    for id in ["auv3", "auv4"] {
        let n = &on["navigation"][id];
        let (est, nav) = (
            n["est_rms_error_m"].as_f64().unwrap(),
            n["rms_error_m"].as_f64().unwrap(),
        );
        assert!(
            est < 0.5 * nav,
            "{id}: estimate {est} m, navigation {nav} m"
        );
    }
    // The GPS leader fuses nothing: no estimate of its own.
    assert!(on["navigation"]["asv1"].get("est_rms_error_m").is_none());
    // Every range is an event, and the summary counts them by link.
    let events = std::fs::read_to_string(s.path("on/events.jsonl")).unwrap();
    let mut counted = std::collections::BTreeMap::<String, [u64; 3]>::new();
    for line in events.lines().filter(|l| l.contains("\"event\":\"range\"")) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let key = format!(
            "{}->{}",
            v["src"].as_str().unwrap(),
            v["dst"].as_str().unwrap()
        );
        let at = ["used", "outlier", "unusable"]
            .iter()
            .position(|r| v["reason"] == *r)
            .unwrap();
        counted.entry(key).or_default()[at] += 1;
        assert!(
            v["range_m"].as_f64().unwrap() > 0.0 && v["sd_m"].as_f64().unwrap() > 1.0,
            "{v}"
        );
    }
    let ranges = on["ranges"].as_object().unwrap();
    assert_eq!(ranges.len(), counted.len(), "{ranges:?}");
    for (k, c) in &counted {
        let want: Vec<u64> = ["used", "outliers", "unusable"]
            .iter()
            .map(|f| ranges[k][f].as_u64().unwrap())
            .collect();
        assert_eq!(&want[..], &c[..], "{k}");
    }
    // From the GPS leader nearly every range is used, a few are multipath outliers; a
    // follower is no better a partner than another, so theirs are mostly unusable.
    let lead = &ranges["asv1->auv4"];
    assert!(lead["used"].as_u64().unwrap() > 60 && lead["outliers"].as_u64().unwrap() >= 1);
    assert!(ranges["auv2->auv3"]["used"].as_u64().unwrap() < 10);
    // The trace: the estimate's columns last, for the followers only.
    let trace = std::fs::read_to_string(s.path("on/trace.csv")).unwrap();
    assert!(trace
        .lines()
        .next()
        .unwrap()
        .ends_with(",nav_sd_m,est_e_m,est_n_m,est_sd_m"));
    let last_row = |id: &str| -> Vec<String> {
        let row = trace
            .lines()
            .rev()
            .find(|l| l.contains(&format!(",{id},")))
            .unwrap();
        row.split(',').map(str::to_string).collect()
    };
    assert!(last_row("asv1")[14..].iter().all(String::is_empty));
    assert!(last_row("auv4")[14..]
        .iter()
        .all(|x| x.parse::<f64>().is_ok()));
    // Without ranging: no estimate, no ranges.
    assert!(off.get("ranges").is_none());
    let header = std::fs::read_to_string(s.path("off/trace.csv")).unwrap();
    assert!(header.lines().next().unwrap().ends_with(",nav_sd_m"));
}

#[test]
fn a_weave_lets_the_ranges_see_across_their_line_of_sight() {
    // lake-asv's followers weave 10 m every 90 s. With a weave too small to turn the
    // line (1 cm), a range from the leader, whose frame turns with the follower, never
    // sees the compass bias or log scale error across it; with lake-asv's own, the
    // estimate and the formation are both truer, though the weave itself costs its
    // amplitude over the square root of two.
    let _g = crate::common::shared();
    let s = crate::common::Scratch::new("ranging-weave");
    let lake = "configs/beyond-paper/lake-asv.toml";
    let [weave, flat] = sim_runs(
        &s,
        lake,
        [
            ("weave", &["duration_s=1800.0"]),
            (
                "flat",
                &[
                    "duration_s=1800.0",
                    "vehicle.*.weave={amplitude_m=0.01,period_s=90.0}",
                ],
            ),
        ],
    );
    let (r_weave, r_flat) = (
        follower_rms(&weave, &LAKE_FOLLOWERS),
        follower_rms(&flat, &LAKE_FOLLOWERS),
    );
    assert!(
        mean(&r_weave) < 0.6 * mean(&r_flat),
        "{r_weave:?} against {r_flat:?}"
    );
    let est = |sum: &serde_json::Value| -> f64 {
        let v: Vec<f64> = LAKE_FOLLOWERS
            .iter()
            .map(|id| sum["navigation"][id]["est_rms_error_m"].as_f64().unwrap())
            .collect();
        mean(&v)
    };
    assert!(
        est(&weave) < 0.6 * est(&flat),
        "estimates {} against {} m",
        est(&weave),
        est(&flat)
    );
    // It weaves, and the other does not: auv4's true error to starboard (its offset is
    // straight astern, so the weave is across the track, to port first) holds a sine
    // of the weave's period and amplitude, which the drift hardly projects on over
    // twenty periods.
    let sine = |run: &str| -> f64 {
        let trace = std::fs::read_to_string(s.path(&format!("{run}/trace.csv"))).unwrap();
        let (mut sum, mut n) = (0.0, 0usize);
        for l in trace.lines().filter(|l| l.contains(",auv4,")) {
            let f: Vec<&str> = l.split(',').collect();
            let (Ok(t), Ok(ey)) = (f[0].parse::<f64>(), f[7].parse::<f64>()) else {
                continue;
            };
            sum += ey * (std::f64::consts::TAU * t / 90.0).sin();
            n += 1;
        }
        2.0 * sum / n as f64
    };
    let (a_weave, a_flat) = (sine("weave"), sine("flat"));
    assert!(a_weave < -7.0 && a_weave > -14.0, "{a_weave}");
    assert!(a_flat.abs() < 2.0, "{a_flat}");
}

#[test]
fn without_an_anchor_followers_correct_their_position_in_their_top_leaders_frame() {
    // chain-5: five compass vehicles, no GPS. Nothing knows where it truly is, but the
    // formation is held relative to its top leader, whose position as its own
    // navigation has it is exact in that frame: each follower ranges to it (and to the
    // others as they grow sure), and its estimate is judged in that frame.
    let _g = crate::common::shared();
    let s = crate::common::Scratch::new("ranging-frame");
    let chain = "configs/beyond-paper/chain-5.toml";
    let [on, off] = sim_runs(
        &s,
        chain,
        [("on", &[]), ("off", &["channel.ranging.enabled=false"])],
    );
    let ids = ["auv2", "auv3", "auv4", "auv5"];
    let (r_on, r_off) = (follower_rms(&on, &ids), follower_rms(&off, &ids));
    assert!(
        mean(&r_on) < 0.6 * mean(&r_off),
        "{r_on:?} against {r_off:?}"
    );
    // Every follower fuses and is judged in the frame, and states its uncertainty
    // about honestly there (seed 1: 0.69-0.99 of its samples within its 95 % radius);
    // the top leader is the frame and fuses nothing; its ranges are used.
    let within: Vec<f64> = ids
        .iter()
        .map(|id| {
            on["navigation"][id]["est_within_95_fraction"]
                .as_f64()
                .unwrap()
        })
        .collect();
    assert!(mean(&within) > 0.75, "{within:?}");
    assert!(on["navigation"]["auv1"].get("est_rms_error_m").is_none());
    let used = on["ranges"]["auv1->auv2"]["used"].as_u64().unwrap();
    assert!(used > 30, "{}", on["ranges"]);
    assert!(off.get("ranges").is_none());
}
