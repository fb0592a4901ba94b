//! The gateway step from outside: what `GatewayNode::hear` accepts from authenticated
//! frames (the committed test key is public, so a valid tag proves little), which drops
//! it counts, and that no field value of a well-tagged frame panics it.

use proptest::prelude::*;
use shoal_core::record::{AbortCause, DropReason, FrameKind, LinkEventKind};
use shoal_core::state::SharedState;
use shoal_core::{Mission, Point};
use shoal_gateway::node::{GatewayNode, Heard};
use shoal_gateway::{Codec, FleetKey, LinkKey};

/// Three vehicles; the gateway under test is auv2 (index 1).
const MISSION: &str = r#"
name = "t"
duration_s = 1000.0
[link]
max_age_s = 30.0
clock_skew_s = 1.0
[[vehicle]]
id = "auv1"
role = "leader"
start = { e = 0.0, n = 0.0, heading_deg = 0.0 }
speed_mps = 1.0
waypoints = [[0.0, 100.0]]
[[vehicle]]
id = "auv2"
role = "follower"
leader = "auv1"
start = { e = 0.0, n = 0.0, heading_deg = 0.0 }
offset = { x = 0.0, y = 0.0 }
[[vehicle]]
id = "auv3"
role = "follower"
leader = "auv2"
start = { e = 0.0, n = 0.0, heading_deg = 0.0 }
offset = { x = 0.0, y = 0.0 }
"#;
const ME: usize = 1;

fn codec() -> Codec {
    let fleet = FleetKey::parse(include_str!("../../configs/keys/test.key")).unwrap();
    // The mission's own kind of state frame, as its node decodes.
    let extended = Mission::parse(MISSION).unwrap().extended_frames();
    Codec::new(Some(LinkKey::derive(&fleet, MISSION, 0))).extended(extended)
}

fn node() -> GatewayNode {
    GatewayNode::new(&Mission::parse(MISSION).unwrap(), ME, codec())
}

fn state(src: u16, t_fix_s: f64) -> SharedState {
    SharedState {
        src,
        seq: 1,
        t_fix_s,
        pos: Point::new(10.0, 20.0),
        heading: 1.0,
        speed_mps: 1.5,
        frame_angle: 1.0,
        depth_m: 0.0,
        sd_m: 0.0,
    }
}

/// A serial modem's frame: the link says nothing of its sender.
fn heard(t_s: f64, bytes: Vec<u8>) -> Heard {
    Heard {
        t_s,
        src: None,
        kind: None,
        seq: 1,
        bytes,
        toa_s: None,
    }
}

#[test]
fn each_source_and_stamp_is_accepted_or_dropped_by_the_stated_rule() {
    // (claimed source, time of fix, heard at, now, expected drop or None for accepted)
    let cases: [(u16, f64, f64, f64, Option<DropReason>); 8] = [
        (0, 100.0, 100.2, 101.0, None),
        (2, 100.0, 100.2, 101.0, None),
        (
            ME as u16,
            100.0,
            100.2,
            101.0,
            Some(DropReason::UnknownSource),
        ),
        (3, 100.0, 100.2, 101.0, Some(DropReason::UnknownSource)),
        (31, 100.0, 100.2, 101.0, Some(DropReason::UnknownSource)),
        // Heard an hour ahead of this gateway's clock: dropped at once, not held.
        (0, 100.0, 3700.0, 101.0, Some(DropReason::Future)),
        (0, 100.0, f64::NAN, 101.0, Some(DropReason::Future)),
        // Stamped an hour ahead but heard now: the receiver's replay rule.
        (0, 3700.0, 100.2, 101.0, Some(DropReason::Replay)),
    ];
    for (src, t_fix, t_heard, now, want) in cases {
        let mut n = node();
        let out = n.hear(
            101,
            now,
            [heard(t_heard, codec().encode_state(&state(src, t_fix)))],
        );
        let what = format!("src {src}, fix {t_fix}, heard {t_heard}");
        assert_eq!(out.events.len(), 1, "{what}");
        match want {
            None => {
                assert_eq!(out.accepted.len(), 1, "{what}");
                assert_eq!(out.accepted[0].src, src, "{what}");
                assert_eq!(out.events[0].kind, LinkEventKind::Rx, "{what}");
            }
            Some(r) => {
                assert!(out.accepted.is_empty(), "{what}");
                assert_eq!(out.events[0].kind, LinkEventKind::Drop(r), "{what}");
                assert_eq!(n.drops().collect::<Vec<_>>(), vec![(r, 1)], "{what}");
                // A source outside the mission is logged against the receiver itself.
                let logged = if (src as usize) < 3 { src } else { ME as u16 };
                assert_eq!(out.events[0].src, logged, "{what}");
            }
        }
    }
}

#[test]
fn a_far_future_frame_neither_blocks_nor_waits_in_the_buffer() {
    let mut n = node();
    let c = codec();
    // The far-future frame first, then one genuine frame heard within the skew (waits
    // one tick), then one heard now.
    let out = n.hear(
        100,
        100.0,
        [
            heard(1e9, c.encode_state(&state(0, 99.0))),
            heard(100.5, c.encode_state(&state(2, 99.5))),
            heard(99.9, c.encode_state(&state(0, 99.8))),
        ],
    );
    assert_eq!(
        out.accepted.iter().map(|s| s.src).collect::<Vec<_>>(),
        vec![0]
    );
    assert_eq!(out.events[0].kind, LinkEventKind::Drop(DropReason::Future));
    let out = n.hear(101, 101.0, []);
    assert_eq!(
        out.accepted.iter().map(|s| s.src).collect::<Vec<_>>(),
        vec![2]
    );
    // Nothing else was held: a later tick hears nothing.
    assert!(n.hear(102, 102.0, []).events.is_empty());
}

/// Every gateway of `mission` for `ticks` ticks over a channel that hears every frame
/// one tick after it is sent (no loss): per tick and node, the frames sent, and the
/// gateways' outputs. `local` asks node `i` for an abort at tick `k` on its key.
type Run = (
    Vec<GatewayNode>,
    Vec<(u64, usize, FrameKind)>,
    Vec<Vec<Option<f64>>>,
);
fn run_gateways(mission: &Mission, ticks: u64, local: Option<(usize, u64)>) -> Run {
    let n = mission.vehicles.len();
    let c = codec();
    let mut nodes: Vec<GatewayNode> = (0..n)
        .map(|i| GatewayNode::new(mission, i, c.clone()))
        .collect();
    let mut sent = Vec::new();
    // Per tick, per node: the abort's time as `hear` reports it.
    let mut told = Vec::new();
    let mut in_flight: Vec<(usize, Heard)> = Vec::new();
    for k in 0..ticks {
        let t = k as f64 * 0.1;
        let mut tx = Vec::new();
        for (i, node) in nodes.iter_mut().enumerate() {
            if local == Some((i, k)) {
                assert!(node.request_abort(t, AbortCause::Local));
            }
            if let Some(f) = node.transmit(k, t, Some(state(i as u16, t))) {
                sent.push((k, i, f.kind));
                tx.push((i, f));
            }
        }
        let mut row = Vec::new();
        for (i, node) in nodes.iter_mut().enumerate() {
            let frames: Vec<Heard> = in_flight
                .iter()
                .filter(|(dst, _)| *dst == i)
                .map(|(_, h)| h.clone())
                .collect();
            let out = node.hear(k, t, frames);
            assert_eq!(
                out.events
                    .iter()
                    .filter(|e| matches!(e.kind, LinkEventKind::Abort(_)))
                    .count(),
                usize::from(out.abort.is_some_and(|a| (a.t_s - t).abs() < 1e-9)),
                "an abort event at the tick it is taken, and only then"
            );
            row.push(out.abort.map(|a| a.t_s));
        }
        told.push(row);
        in_flight.clear();
        for (src, f) in tx {
            for dst in (0..n).filter(|&d| d != src) {
                in_flight.push((
                    dst,
                    Heard {
                        t_s: t + 0.1,
                        src: Some(src as u16),
                        kind: Some(f.kind),
                        seq: f.seq,
                        bytes: f.bytes.clone(),
                        toa_s: None,
                    },
                ));
            }
        }
    }
    (nodes, sent, told)
}

#[test]
fn a_scheduled_abort_goes_in_the_next_slot_and_every_gateway_passes_it_on_once() {
    // TDMA, 20 s period, three vehicles: slots at 0, 6.6 and 13.3 s (ticks 0, 66, 133
    // of every 200). auv1's abort is due at 30 s, between its slots.
    let m = Mission::parse(&format!(
        "{MISSION}[safety]\n[[safety.abort]]\nat_s = 30.0\nfrom = \"auv1\"\n"
    ))
    .unwrap();
    let (nodes, sent, told) = run_gateways(&m, 1000, None);
    let aborts: Vec<(u64, usize)> = sent
        .iter()
        .filter(|s| s.2 == FrameKind::Abort)
        .map(|s| (s.0, s.1))
        .collect();
    // auv1 at its next slot (40 s), the others at theirs after hearing it: once each.
    assert_eq!(aborts, vec![(400, 0), (466, 1), (533, 2)]);
    // auv1's gateway took it at 30 s (its agent told at once), the others on hearing.
    assert_eq!(told[299], vec![None, None, None]);
    assert_eq!(told[300], vec![Some(30.0), None, None]);
    assert_eq!(told[401], vec![Some(30.0), Some(40.1), Some(40.1)]);
    assert_eq!(told[999], told[401], "reported at every tick after");
    let causes: Vec<_> = nodes.iter().map(|n| n.aborted().unwrap().cause).collect();
    assert_eq!(
        causes,
        vec![AbortCause::Scheduled, AbortCause::Heard, AbortCause::Heard]
    );
    assert!(nodes.iter().all(|n| n.aborted().unwrap().origin == 0));
    // The abort took one slot's place; states go on in the slots after it.
    assert!(sent.contains(&(600, 0, FrameKind::State)));
    assert!(!sent.contains(&(400, 0, FrameKind::State)));
    assert!(sent.contains(&(666, 1, FrameKind::State)));
}

#[test]
fn a_requested_abort_latches_and_a_later_one_changes_nothing() {
    let m = Mission::parse(MISSION).unwrap();
    let (mut nodes, sent, told) = run_gateways(&m, 500, Some((ME, 250)));
    let aborts: Vec<(u64, usize)> = sent
        .iter()
        .filter(|s| s.2 == FrameKind::Abort)
        .map(|s| (s.0, s.1))
        .collect();
    // auv2 in its next slot (46.6 s), then auv3 (53.3 s) and auv1 (60 s).
    assert_eq!(aborts, vec![(266, 1), (333, 2), (400, 0)]);
    assert_eq!(told[250][ME], Some(25.0));
    assert_eq!(nodes[ME].aborted().unwrap().cause, AbortCause::Local);
    assert!(!nodes[ME].request_abort(60.0, AbortCause::Local));
    assert!(
        !nodes[0].request_abort(60.0, AbortCause::Local),
        "heard first"
    );
    assert_eq!(nodes[0].aborted().unwrap().cause, AbortCause::Heard);
}

#[test]
fn with_poll_an_abort_takes_the_next_request_or_answer() {
    // auv2 polls auv1 at 0 s, auv3 polls auv2 at 10 s, in a 20 s period.
    let poll = MISSION.replace("[link]", "[mac]\nkind = \"poll\"\n[link]");
    let m = Mission::parse(&poll).unwrap();
    // The leader (no slot of its own) is asked at 25 s: it sends the abort in place of
    // the answer it owes to auv2's request of 40 s (heard at 40.1 s, answered at the
    // next transmit, 40.2 s). auv3 passes it on in place of its request to auv2 at
    // 50 s, so auv2 owes no answer then and passes it on in place of its own at 60 s.
    let (_, sent, _) = run_gateways(&m, 700, Some((0, 250)));
    let aborts: Vec<(u64, usize)> = sent
        .iter()
        .filter(|s| s.2 == FrameKind::Abort)
        .map(|s| (s.0, s.1))
        .collect();
    assert_eq!(aborts, vec![(402, 0), (500, 2), (600, 1)]);
    // In place of the answer, and of each follower's next request.
    assert!(
        sent.contains(&(202, 0, FrameKind::State)),
        "answers before it"
    );
    assert!(!sent.contains(&(402, 0, FrameKind::State)));
    assert!(!sent.contains(&(500, 2, FrameKind::Request)));
    assert!(!sent.contains(&(600, 1, FrameKind::Request)));
}

/// One state frame from auv1 per 20 s period, heard by auv2's gateway at `now`: its
/// time of fix `now - 0.5 + skew_s` (the sender's clock `skew_s` ahead of auv2's), heard
/// `link_ahead_s` ahead of auv2's clock by the link. Returns the `clock-skew` events of
/// each period.
fn periods(
    n: &mut GatewayNode,
    from: u64,
    count: u64,
    skew_s: f64,
    link_ahead_s: f64,
    heard_times: usize,
    lost: impl Fn(u64) -> bool,
) -> Vec<Vec<LinkEventKind>> {
    let c = codec();
    (from..from + count)
        .map(|p| {
            let now = p as f64 * 20.0 + 0.5;
            let tick = (now * 10.0).round() as u64;
            let bytes = c.encode_state(&state(0, now - 0.5 + skew_s));
            let frames = if lost(p) {
                vec![]
            } else {
                vec![heard(now + link_ahead_s, bytes); heard_times]
            };
            let mut out = n.hear(tick, now, frames).events;
            // A frame heard ahead is dropped at once (`future`): nothing waits.
            out.extend(n.hear(tick + 1, now + 0.1, []).events);
            out.into_iter()
                .map(|e| e.kind)
                .filter(|k| matches!(k, LinkEventKind::ClockSkew { .. }))
                .collect()
        })
        .collect()
}

#[test]
fn a_sender_whose_clock_runs_ahead_is_reported_once_per_episode() {
    let mut n = node();
    // auv1's clock 3.5 s ahead of auv2's (the skew allowance is 1 s): every frame is a
    // `replay`, stamped 3 s ahead once its 0.5 s in the water are counted. The third
    // in the window makes an episode; it is logged once.
    let ev = periods(&mut n, 1, 6, 3.5, 0.0, 1, |_| false);
    let skew = LinkEventKind::ClockSkew {
        reason: DropReason::Replay,
        offset_ms: 3000,
    };
    let want: Vec<Vec<LinkEventKind>> = (1..=6)
        .map(|p| if p == 3 { vec![skew] } else { vec![] })
        .collect();
    assert_eq!(ev, want);
    assert_eq!(n.drops().collect::<Vec<_>>(), vec![(DropReason::Replay, 6)]);
    let st = n.clock_status(120.5);
    assert!(st.suspect && st.window_s == 100.0, "{st:?}");
    let auv1 = &st.sources["auv1"];
    assert!(
        auv1.suspect && auv1.time_drops == 5 && auv1.frames == 5,
        "{st:?}"
    );
    assert_eq!((auv1.offset_s, auv1.reason.as_str()), (3.0, "replay"));
    let hint = st.hint.unwrap();
    assert!(
        hint.contains("3.0 s ahead") && hint.contains("this clock lags auv1's"),
        "{hint}"
    );
    // Resynchronised: frames are taken again, and once the window holds more good
    // frames than bad ones the episode is over.
    assert!(periods(&mut n, 7, 6, 0.0, 0.0, 1, |_| false)
        .concat()
        .is_empty());
    let st = n.clock_status(240.5);
    assert!(!st.suspect && st.hint.is_none(), "{st:?}");
    // A new skew is a new episode, logged again.
    let ev = periods(&mut n, 20, 4, 3.5, 0.0, 1, |_| false);
    assert_eq!(ev.concat(), vec![skew]);
}

#[test]
fn a_lagging_sender_and_a_link_stamping_ahead_are_reported_with_their_reason() {
    // auv1's clock 45 s behind (max_age_s is 30 s): its frames arrive too old.
    let mut n = node();
    let ev = periods(&mut n, 3, 3, -45.0, 0.0, 1, |_| false).concat();
    assert_eq!(
        ev,
        vec![LinkEventKind::ClockSkew {
            reason: DropReason::Replay,
            offset_ms: -45_500
        }]
    );
    let hint = n.clock_status(100.5).hint.unwrap();
    assert!(hint.contains("arrive 45.5 s old"), "{hint}");
    // The link (channel-sim's clock) stamps receptions 2 s ahead of this gateway's.
    let mut n = node();
    let ev = periods(&mut n, 3, 3, 0.0, 2.0, 1, |_| false).concat();
    assert_eq!(
        ev,
        vec![LinkEventKind::ClockSkew {
            reason: DropReason::Future,
            offset_ms: 2000
        }]
    );
    let st = n.clock_status(100.5);
    assert_eq!(st.sources["auv1"].reason, "future");
    assert!(st
        .hint
        .unwrap()
        .contains("the link stamps auv1's frames 2.0 s ahead"));
}

#[test]
fn loss_duplicates_and_skew_within_the_allowance_are_no_clock_trouble() {
    let quiet = |skew_s: f64, heard_times: usize, lost: fn(u64) -> bool| {
        let mut n = node();
        let ev = periods(&mut n, 1, 30, skew_s, 0.0, heard_times, lost).concat();
        (ev, n.clock_status(600.5), n.drops().collect::<Vec<_>>())
    };
    // Two frames in three lost in the water: they never reach the gateway.
    let (ev, st, drops) = quiet(0.0, 1, |p| p % 3 != 0);
    assert!(
        ev.is_empty() && !st.suspect && st.sources.is_empty(),
        "{st:?}"
    );
    assert!(drops.is_empty());
    // Every frame heard three times: two `replay` drops each, duplicates, not skew.
    let (ev, st, drops) = quiet(0.0, 3, |_| false);
    assert!(ev.is_empty() && !st.suspect && st.time_drops == 0, "{st:?}");
    assert_eq!(drops, vec![(DropReason::Replay, 60)]);
    // A clock 0.9 s ahead is within the 1 s allowance.
    let (ev, st, _) = quiet(0.9, 1, |_| false);
    assert!(ev.is_empty() && !st.suspect, "{st:?}");
    // Too far ahead, but the link loses three frames in four: at most two of them in
    // any window of five periods, below the three-drop minimum.
    let (ev, st, _) = quiet(3.0, 1, |p| p % 4 != 0);
    assert!(ev.is_empty() && !st.suspect, "{st:?}");
}

proptest! {
    /// Authenticated frames with every field value (any source id the wire carries, any
    /// time of fix, position, heading, speed, sequence number, any time heard): the step
    /// never panics, and every state it accepts is from another vehicle of the mission,
    /// with a time of fix within `[now - max_age_s, now + clock_skew_s]`, heard by
    /// `now`. Run 10^5 cases with
    /// `PROPTEST_CASES=100000 cargo test --release -p shoal-gateway --test node`.
    #[test]
    fn hear_accepts_only_mission_vehicles_within_the_time_window(
        frames in proptest::collection::vec(
            (0u16..32, 0u32..256, -10.0f64..200_000.0, -60_000.0f64..60_000.0,
             -60_000.0f64..60_000.0, -10.0f64..10.0, -1.0f64..20.0, -50.0f64..300.0),
            1..40),
        ticks in 1u64..8,
    ) {
        let c = codec();
        let mut n = node();
        let chunk = frames.len().div_ceil(ticks as usize);
        for (i, batch) in frames.chunks(chunk).enumerate() {
            let tick = i as u64 + 60;
            let now = tick as f64;
            let heard_frames = batch.iter().map(|&(src, seq, t_fix, e, no, h, u, t_heard)| {
                let s = SharedState {
                    src, seq, t_fix_s: t_fix, pos: Point::new(e, no), heading: h,
                    speed_mps: u, frame_angle: h, depth_m: 0.0, sd_m: 0.0,
                };
                heard(t_heard, c.encode_state(&s))
            });
            let out = n.hear(tick, now, heard_frames.collect::<Vec<_>>());
            for s in &out.accepted {
                prop_assert!(s.src == 0 || s.src == 2, "accepted from {}", s.src);
                prop_assert!(s.t_fix_s <= now + 1.0 + 1e-9);
                prop_assert!(now - s.t_fix_s <= 30.0 + 1e-9);
            }
        }
    }
}
