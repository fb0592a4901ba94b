//! The frame codec and receiver from outside: round trips within each field's stated
//! resolution, arbitrary bytes never panic, and every integrity and replay drop.

use proptest::prelude::*;
use shoal_core::record::DropReason;
use shoal_core::state::SharedState;
use shoal_core::{Mission, Point};
use shoal_gateway::codec::{ANGLE_RES_RAD, POS_RES_M, SPEED_RES_MPS, TIME_RES_S};
use shoal_gateway::{Codec, FleetKey, LinkKey, Message, Receiver};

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
"#;

fn key(mission: &str, epoch: u64) -> LinkKey {
    let fleet = FleetKey::parse(include_str!("../../configs/keys/test.key")).unwrap();
    LinkKey::derive(&fleet, mission, epoch)
}

fn codec() -> Codec {
    Codec::new(Some(key(MISSION, 0)))
}

fn state(t: f64) -> SharedState {
    SharedState {
        src: 0,
        seq: 1,
        t_fix_s: t,
        pos: Point::new(123.45, -67.89),
        heading: 1.0,
        speed_mps: 1.5,
        frame_angle: 1.2,
        depth_m: 0.0,
        sd_m: 0.0,
    }
}

fn ang_diff(a: f64, b: f64) -> f64 {
    shoal_core::geometry::wrap_pi(a - b).abs()
}

#[test]
fn state_frame_is_at_most_24_bytes_with_its_tag() {
    assert_eq!(codec().encode_state(&state(20.0)).len(), 23);
    assert_eq!(codec().state_len(), 23);
    assert_eq!(Codec::new(None).encode_state(&state(20.0)).len(), 17);
    assert_eq!(codec().encode_request(1, 0, 3, 20.0).len(), 14);
    assert_eq!(codec().encode_abort(1, 0, 3, 20.0).len(), 14);
    assert_eq!(codec().abort_len(), 14);
    assert_eq!(Codec::new(None).encode_abort(1, 0, 3, 20.0).len(), 8);
}

#[test]
fn the_extended_state_carries_depth_and_uncertainty_in_two_bytes_more_and_only_its_own_kind_decodes(
) {
    let ext = codec().extended(true);
    let s = SharedState {
        depth_m: 15.04,
        sd_m: 3.26,
        ..state(20.0)
    };
    let bytes = ext.encode_state(&s);
    assert_eq!((bytes.len(), ext.state_len()), (25, 25));
    assert_eq!(Codec::new(None).extended(true).encode_state(&s).len(), 19);
    assert_eq!(bytes[0] >> 5, 3, "type 3: the extended state");
    let Ok(Message::State(d)) = ext.decode(&bytes) else {
        panic!("decodes")
    };
    assert!(
        (d.depth_m - 15.0).abs() < 1e-9 && (d.sd_m - 3.3).abs() < 1e-9,
        "{d:?}"
    );
    assert_eq!((d.pos, d.t_fix_s), (Point::new(123.5, -67.9), 20.0));
    // A stated uncertainty beyond the field saturates; a depth too (validation keeps
    // missions within 400 m).
    let far = ext.encode_state(&SharedState {
        sd_m: 500.0,
        depth_m: 900.0,
        ..s
    });
    let Ok(Message::State(d)) = ext.decode(&far) else {
        panic!("decodes")
    };
    assert!((d.sd_m - 102.3).abs() < 1e-9 && (d.depth_m - 409.5).abs() < 1e-9);
    // Each mission's codec takes only its own kind of state: the other is malformed.
    assert!(codec().decode(&bytes).is_err());
    assert!(ext.decode(&codec().encode_state(&s)).is_err());
}

proptest! {
    #[test]
    fn state_round_trips_within_resolution(
        src in 0u16..32, seq in any::<u32>(), t in 0.0f64..167_000.0,
        e in -52_000.0f64..52_000.0, n in -52_000.0f64..52_000.0,
        heading in -10.0f64..10.0, speed in 0.0f64..10.0, frame in -10.0f64..10.0,
        keyed in any::<bool>(),
    ) {
        let c = if keyed { codec() } else { Codec::new(None) };
        let s = SharedState { src, seq, t_fix_s: t, pos: Point::new(e, n), heading, speed_mps: speed, frame_angle: frame, depth_m: 0.0, sd_m: 0.0, };
        let Ok(Message::State(d)) = c.decode(&c.encode_state(&s)) else { panic!("decodes") };
        prop_assert_eq!(d.src, src);
        prop_assert_eq!(d.seq, seq & 0xff);
        prop_assert!((d.t_fix_s - t).abs() <= TIME_RES_S / 2.0 + 1e-9);
        prop_assert!((d.pos.e - e).abs() <= POS_RES_M / 2.0 + 1e-9);
        prop_assert!((d.pos.n - n).abs() <= POS_RES_M / 2.0 + 1e-9);
        prop_assert!(ang_diff(d.heading, heading) <= ANGLE_RES_RAD / 2.0 + 1e-9);
        prop_assert!((d.speed_mps - speed).abs() <= SPEED_RES_MPS / 2.0 + 1e-9);
        prop_assert!(ang_diff(d.frame_angle, frame) <= ANGLE_RES_RAD / 2.0 + 1e-9);
    }

    #[test]
    fn request_round_trips(src in 0u16..32, target in 0u16..32, seq in any::<u32>(), t in 0.0f64..167_000.0) {
        let c = codec();
        let Ok(Message::Request { src: s, target: g, seq: q, t_send_s }) = c.decode(&c.encode_request(src, target, seq, t)) else { panic!() };
        prop_assert_eq!((s, g, q), (src, target, seq & 0xff));
        prop_assert!((t_send_s - t).abs() <= TIME_RES_S / 2.0 + 1e-9);
    }

    #[test]
    fn abort_round_trips(src in 0u16..32, origin in 0u16..32, seq in any::<u32>(), t in 0.0f64..167_000.0, keyed in any::<bool>()) {
        let c = if keyed { codec() } else { Codec::new(None) };
        let Ok(Message::Abort { src: s, origin: o, seq: q, t_send_s }) = c.decode(&c.encode_abort(src, origin, seq, t)) else { panic!("decodes as an abort") };
        prop_assert_eq!((s, o, q), (src, origin, seq & 0xff));
        prop_assert!((t_send_s - t).abs() <= TIME_RES_S / 2.0 + 1e-9);
    }

    /// One flipped bit anywhere in an abort is never accepted (it would stop a fleet).
    #[test]
    fn any_single_bit_flip_of_an_abort_is_dropped(bit in 0usize..(14 * 8)) {
        let c = codec();
        let mut b = c.encode_abort(1, 0, 7, 20.0);
        b[bit / 8] ^= 1 << (bit % 8);
        prop_assert!(c.decode(&b).is_err());
    }

    /// Arbitrary bytes never panic the decoder or the receiver. Run 10^6 cases with
    /// `PROPTEST_CASES=1000000 cargo test --release -p shoal-gateway --test codec random_bytes`.
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..40), keyed in any::<bool>()) {
        let c = if keyed { codec() } else { Codec::new(None) };
        let _ = c.decode(&bytes);
        let m = Mission::parse(MISSION).unwrap();
        let _ = Receiver::new(&m, c).accept(10.0, &bytes);
    }

    /// Frames of a valid length with valid CRCs but random bodies (state and request
    /// sizes) never panic either: random bytes almost never pass the CRC, so this is
    /// what reaches the field parser.
    #[test]
    fn random_bodies_with_valid_crc_never_panic(body in proptest::collection::vec(any::<u8>(), 15..=15), short in any::<bool>()) {
        let mut b = if short { body[..6].to_vec() } else { body.clone() };
        let crc = crc::Crc::<u16>::new(&crc::CRC_16_IBM_SDLC).checksum(&b);
        b.extend_from_slice(&crc.to_be_bytes());
        let _ = Codec::new(None).decode(&b);
    }

    /// Valid frames from any source, in any order, at any receive time: the receiver
    /// never panics, and what it accepts from each source has strictly increasing times
    /// of fix within the age bounds (the replay rules hold whatever arrives).
    #[test]
    fn the_replay_rules_hold_for_any_arrival_order(
        frames in proptest::collection::vec((0u16..3, 0.0f64..200.0, 0.0f64..200.0), 1..60),
    ) {
        let c = codec();
        let mut r = receiver();
        let mut last = [f64::NEG_INFINITY; 3];
        for (src, t_fix, now) in frames {
            let mut st = state(t_fix);
            st.src = src;
            if let Ok(Message::State(d)) = r.accept(now, &c.encode_state(&st)) {
                prop_assert!(d.t_fix_s > last[src as usize]);
                prop_assert!(d.t_fix_s <= now + 1.0 + 1e-9 && now - d.t_fix_s <= 30.0 + 1e-9);
                last[src as usize] = d.t_fix_s;
            }
        }
    }

    /// One flipped bit anywhere is never accepted as a state.
    #[test]
    fn any_single_bit_flip_is_dropped(bit in 0usize..(23 * 8)) {
        let c = codec();
        let mut b = c.encode_state(&state(20.0));
        b[bit / 8] ^= 1 << (bit % 8);
        prop_assert!(c.decode(&b).is_err());
    }
}

fn receiver() -> Receiver {
    Receiver::new(&Mission::parse(MISSION).unwrap(), codec())
}

#[test]
fn each_integrity_and_replay_reason_is_produced_exactly() {
    let c = codec();
    let good = c.encode_state(&state(20.0));

    // crc: one flipped bit.
    let mut r = receiver();
    let mut flipped = good.clone();
    flipped[4] ^= 0x08;
    assert_eq!(r.accept(20.5, &flipped), Err(DropReason::Crc));

    // auth: the same state under a wrong key, another mission, another run's epoch.
    for other in [
        Codec::new(Some(LinkKey::derive(
            &FleetKey::parse(&"ab".repeat(32)).unwrap(),
            MISSION,
            0,
        ))),
        Codec::new(Some(key(&MISSION.replace("1000.0", "1001.0"), 0))),
        Codec::new(Some(key(MISSION, 1))),
    ] {
        let mut r = receiver();
        assert_eq!(
            r.accept(20.5, &other.encode_state(&state(20.0))),
            Err(DropReason::Auth)
        );
        assert_eq!(r.drops.get(&DropReason::Auth), Some(&1));
        assert_eq!(r.accepted, 0);
    }
    // An untagged frame where tags are expected has the wrong length.
    assert_eq!(
        receiver().accept(20.5, &Codec::new(None).encode_state(&state(20.0))),
        Err(DropReason::Malformed)
    );

    // replay: the same frame twice, an older one, one from the future, one too old.
    let mut r = receiver();
    assert!(matches!(r.accept(20.5, &good), Ok(Message::State(_))));
    assert_eq!(
        r.accept(20.6, &good),
        Err(DropReason::Replay),
        "same frame again"
    );
    assert_eq!(
        r.accept(21.0, &c.encode_state(&state(10.0))),
        Err(DropReason::Replay),
        "older"
    );
    assert_eq!(
        r.accept(21.0, &c.encode_state(&state(30.0))),
        Err(DropReason::Replay),
        "future"
    );
    assert_eq!(
        r.accept(61.0, &c.encode_state(&state(30.5))),
        Err(DropReason::Replay),
        "older than max_age_s"
    );
    assert!(matches!(
        r.accept(31.0, &c.encode_state(&state(30.5))),
        Ok(Message::State(_))
    ));
    assert_eq!(r.drops.get(&DropReason::Replay), Some(&4));
    assert_eq!(r.accepted, 2);

    // A restarted receiver is not locked out by what it accepted before.
    let mut fresh = receiver();
    assert!(fresh.accept(41.0, &c.encode_state(&state(40.0))).is_ok());
}

#[test]
fn aborts_are_authenticated_and_replay_checked_in_their_own_table() {
    let c = codec();
    let abort = c.encode_abort(1, 0, 5, 300.0);
    let mut r = receiver();
    // A request sent at the same time by the same vehicle does not shadow it.
    assert!(matches!(
        r.accept(300.1, &c.encode_request(1, 0, 4, 300.0)),
        Ok(Message::Request { .. })
    ));
    assert_eq!(
        r.accept(300.2, &abort),
        Ok(Message::Abort {
            src: 1,
            origin: 0,
            seq: 5,
            t_send_s: 300.0
        })
    );
    // The same abort again, an older one, one from the future, one too old: replays.
    assert_eq!(r.accept(300.3, &abort), Err(DropReason::Replay));
    assert_eq!(
        r.accept(301.0, &c.encode_abort(1, 0, 6, 299.0)),
        Err(DropReason::Replay)
    );
    assert_eq!(
        r.accept(301.0, &c.encode_abort(1, 0, 6, 302.5)),
        Err(DropReason::Replay)
    );
    assert_eq!(
        receiver().accept(340.0, &c.encode_abort(1, 0, 6, 305.0)),
        Err(DropReason::Replay),
        "older than max_age_s (30 s)"
    );
    // Under another key it is forged; from or for a vehicle the mission lacks, nobody's.
    let other = Codec::new(Some(key(MISSION, 1)));
    assert_eq!(
        receiver().accept(300.2, &other.encode_abort(1, 0, 5, 300.0)),
        Err(DropReason::Auth)
    );
    assert_eq!(
        receiver().accept(300.2, &c.encode_abort(2, 0, 5, 300.0)),
        Err(DropReason::UnknownSource)
    );
    assert_eq!(
        receiver().accept(300.2, &c.encode_abort(1, 9, 5, 300.0)),
        Err(DropReason::UnknownSource)
    );
    // A newer abort from the same sender is fresh.
    assert!(matches!(
        r.accept(310.0, &c.encode_abort(1, 0, 9, 309.0)),
        Ok(Message::Abort { .. })
    ));
}

#[test]
fn peek_reads_the_clear_header() {
    use shoal_core::record::FrameKind;
    let c = codec();
    let mut st = state(1.0);
    st.src = 17;
    assert_eq!(
        shoal_gateway::codec::peek(&c.encode_state(&st)),
        Some((FrameKind::State, 17, None))
    );
    assert_eq!(
        shoal_gateway::codec::peek(&c.encode_request(3, 29, 1, 2.0)),
        Some((FrameKind::Request, 3, Some(29)))
    );
    assert_eq!(
        shoal_gateway::codec::peek(&c.encode_abort(4, 2, 1, 2.0)),
        Some((FrameKind::Abort, 4, None))
    );
    assert_eq!(shoal_gateway::codec::peek(&[]), None);
    assert_eq!(shoal_gateway::codec::peek(&[0xff]), None);
}

#[test]
fn key_files_are_checked() {
    assert!(FleetKey::parse("# comment only\n").is_err());
    assert!(FleetKey::parse("zz").is_err());
    assert!(FleetKey::parse("00112233").is_err(), "too short");
    assert!(FleetKey::parse("00112233445566778899aabbccddeeff # ok\n").is_ok());
}

/// 10^5 random frames in every run; set SHOAL_FUZZ_CASES for a longer one (README).
#[test]
fn many_random_frames_never_panic() {
    let cases: u64 = std::env::var("SHOAL_FUZZ_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(100_000);
    let c = codec();
    let mut r = receiver();
    let mut x: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut next = || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        x
    };
    let good = c.encode_state(&state(20.0));
    let mut accepted = 0;
    for i in 0..cases {
        let len = (next() % 30) as usize;
        let mut b: Vec<u8> = (0..len).map(|_| next() as u8).collect();
        if i % 2 == 0 {
            // Mutations of a valid frame: one to four bit flips.
            b = good.clone();
            for _ in 0..1 + next() % 4 {
                let k = (next() as usize) % b.len();
                b[k] ^= 1 << (next() % 8);
            }
        }
        if b == good {
            continue; // two flips of the same bit undo each other
        }
        if r.accept(20.5, &b).is_ok() {
            accepted += 1;
        }
    }
    assert_eq!(accepted, 0, "no corrupted or random frame is ever accepted");
}

mod framer {
    use proptest::prelude::*;
    use shoal_gateway::framer::{encode, Deframer};

    proptest! {
        /// Arbitrary byte streams never panic the deframer.
        #[test]
        fn arbitrary_streams_never_panic(chunks in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..300), 0..8)) {
            let mut d = Deframer::default();
            for c in &chunks {
                let _ = d.push(c);
            }
        }

        /// Every intact frame (its bytes and both delimiters unmodified) is recovered, in
        /// order, whatever garbage (zero bytes included) lies between frames and wherever
        /// the stream is split: a frame's leading delimiter ends any garbage before it.
        #[test]
        fn every_intact_frame_is_recovered(
            frames in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 1..60), 1..8),
            garbage in proptest::collection::vec(proptest::collection::vec(any::<u8>(), 0..40), 8),
            splits in proptest::collection::vec(0usize..2000, 0..6),
        ) {
            let mut stream = Vec::new();
            for (f, g) in frames.iter().zip(garbage.iter()) {
                stream.extend_from_slice(g);
                stream.extend(encode(f));
            }
            let mut cuts: Vec<usize> = splits.iter().map(|s| s % (stream.len() + 1)).collect();
            cuts.sort();
            let mut d = Deframer::default();
            let mut got = Vec::new();
            let mut at = 0;
            for c in cuts.into_iter().chain(std::iter::once(stream.len())) {
                got.extend(d.push(&stream[at..c]));
                at = c;
            }
            // Garbage may decode into extra frames of its own; the intact frames must all
            // be there, in order.
            let mut it = got.iter();
            for f in &frames {
                prop_assert!(it.any(|g| g == f), "frame {:?} lost from {:?}", f, got);
            }
        }
    }
}

/// The mission limits in `shoal_core::wire` are what the codec can carry: a mission at
/// every limit at once round-trips within resolution, nothing saturates.
#[test]
fn mission_limits_fit_the_codec_fields() {
    use shoal_core::mission::{MAX_COORD_M, MAX_DURATION_S, MAX_SPEED_MPS, MAX_VEHICLES};
    use shoal_core::wire;
    let last = (MAX_VEHICLES - 1) as u16;
    assert!(u32::from(last) <= wire::ID_MAX);
    for c in [codec(), Codec::new(None)] {
        for (e, n) in [(MAX_COORD_M, -MAX_COORD_M), (-MAX_COORD_M, MAX_COORD_M)] {
            let s = SharedState {
                src: last,
                seq: 255,
                t_fix_s: MAX_DURATION_S,
                pos: Point::new(e, n),
                heading: 6.0,
                speed_mps: MAX_SPEED_MPS,
                frame_angle: 0.5,
                depth_m: 0.0,
                sd_m: 0.0,
            };
            let bytes = c.encode_state(&s);
            assert_eq!(bytes.len(), c.state_len());
            let Ok(Message::State(d)) = c.decode(&bytes) else {
                panic!("decodes")
            };
            assert_eq!(d.src, last, "the last vehicle's index fits the id field");
            assert!((d.t_fix_s - MAX_DURATION_S).abs() <= TIME_RES_S / 2.0 + 1e-9);
            assert!((d.pos.e - e).abs() <= POS_RES_M / 2.0 + 1e-9, "{}", d.pos.e);
            assert!((d.pos.n - n).abs() <= POS_RES_M / 2.0 + 1e-9, "{}", d.pos.n);
            assert!((d.speed_mps - MAX_SPEED_MPS).abs() <= SPEED_RES_MPS / 2.0 + 1e-9);
        }
        let Ok(Message::Request { src, target, .. }) =
            c.decode(&c.encode_request(last, last, 7, MAX_DURATION_S))
        else {
            panic!("decodes")
        };
        assert_eq!((src, target), (last, last));
        // One step past a limit does saturate, so the limits are not arbitrary: the
        // field really ends just above them.
        let over = SharedState {
            src: last + 1,
            ..state(0.0)
        };
        let Ok(Message::State(d)) = c.decode(&c.encode_state(&over)) else {
            panic!("decodes")
        };
        assert_eq!(d.src, last, "an id past the field saturates");
    }
    let far = SharedState {
        pos: Point::new(wire::POS_MAX as f64 * POS_RES_M + 100.0, 0.0),
        ..state(0.0)
    };
    let Ok(Message::State(d)) = codec().decode(&codec().encode_state(&far)) else {
        panic!("decodes")
    };
    assert!((d.pos.e - wire::POS_MAX as f64 * POS_RES_M).abs() < 1e-6);
    assert!(
        MAX_COORD_M < d.pos.e,
        "MAX_COORD_M is below the saturation point"
    );
}
