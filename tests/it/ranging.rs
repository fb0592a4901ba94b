//! Ranges from the frames heard: the world's channel carries each state frame from
//! where its sender truly was, and the receiving gateway node turns its arrival into a
//! range from its sender's TDMA slot, through the bus conversions `shoal sim` and
//! `shoal up` use. Every range agrees with the truth.

use std::path::Path;

use shoal::bus::{frame_of, heard_of, rx_msg, tx_msg};
use shoal::link::{codec_for, load_mission};
use shoal_channel_sim::World;
use shoal_core::state::{Nav, SharedState};
use shoal_gateway::GatewayNode;

#[test]
fn every_tdma_state_heard_gives_its_senders_true_slant_range() {
    // A GPS surface leader and three compass AUVs at 5, 10 and 15 m, TDMA 20 s, 3 %
    // bursty loss: ranges between every depth, some frames lost. No agent steers: the
    // vehicles hold their start, which is all a range needs.
    let loaded = load_mission(Path::new("configs/beyond-paper/lake-asv.toml")).unwrap();
    let m = &loaded.mission;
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
    // Ten periods of four slots, less what was lost: every directed link ranged.
    assert!(ranges.len() > 80, "{}", ranges.len());
    let mut links = std::collections::BTreeSet::new();
    for &(dst, r, depth) in &ranges {
        links.insert((r.src, dst));
        let k = shoal_core::bus::tick_of(r.send_s, m.sim.control_period_s) as usize;
        let ((ps, zs), (pd, zd)) = (truth[k][r.src as usize], truth[k][dst]);
        let slant = ps.distance(pd).hypot(zs - zd);
        assert!((r.slant_m - slant).abs() < 1e-6, "{r:?}: true {slant} m");
        // The sender's depth as its frame carries it (to a tenth of a metre) moves the
        // horizontal range by that much at most, the depths' difference being far
        // less than the range.
        let h = r.horizontal_m(depth);
        assert!((h - ps.distance(pd)).abs() < 0.1, "{r:?}: horizontal {h}");
    }
    assert_eq!(links.len(), n * (n - 1), "{links:?}");
}
