//! `shoal bench`: figures for README, printed, never asserted. The simulator's speed,
//! the codec's cost per frame, and the channel model's event rate, each on one core.

use std::hint::black_box;
use std::time::Instant;

use shoal_channel_sim::{Channel, Frame};
use shoal_core::record::FrameKind;
use shoal_core::state::SharedState;
use shoal_core::{Mission, Point};
use shoal_gateway::Codec;

use crate::output::sim_run_dir;
use crate::sim;
use shoal_core::analysis::Analysis;

/// Repeats `f` for at least `seconds` (and 3 times); returns (calls, wall seconds, best).
fn repeat(seconds: f64, mut f: impl FnMut()) -> (u64, f64, f64) {
    f();
    let t0 = Instant::now();
    let (mut calls, mut best) = (0u64, f64::INFINITY);
    while calls < 3 || t0.elapsed().as_secs_f64() < seconds {
        let t = Instant::now();
        f();
        best = best.min(t.elapsed().as_secs_f64());
        calls += 1;
    }
    (calls, t0.elapsed().as_secs_f64(), best)
}

pub fn all(m: &Mission, codec: &Codec, seconds: f64) {
    let mut last = None;
    let (runs, wall, best) = repeat(seconds, || {
        last = Some(black_box(sim::run(m, codec)));
    });
    println!(
        "sim     {}: {runs} runs of {} s in {wall:.3} s: {:.0} simulated s per wall s (mean), {:.0} (best run), {:.1} us per run",
        m.name,
        m.duration_s,
        runs as f64 * m.duration_s / wall,
        m.duration_s / best,
        wall / runs as f64 * 1e6
    );
    // What the last timed run produced, analysed as `shoal sim` analyses its run: the
    // same figures as its summary.json, so the bench cannot have skipped any work.
    if let Some(log) = last {
        let report = Analysis::new(m, None).and_then(|mut a| {
            for row in log.samples.chunks(log.vehicles) {
                a.push(row)?;
            }
            a.finish(&log.events)
        });
        if let Ok(r) = report {
            for (id, f) in &r.summary.followers {
                println!(
                    "sim     {}: {id} rms_error_m {}, max_error_m {}, final_error_m {} (the last run's, as its summary.json has them)",
                    m.name, f.rms_error_m, f.max_error_m, f.final_error_m
                );
            }
        }
    }

    let state = SharedState {
        src: 1,
        seq: 7,
        t_fix_s: 1234.56,
        pos: Point::new(-321.4, 987.6),
        heading: 1.2,
        speed_mps: 1.5,
        frame_angle: 1.1,
        depth_m: 0.0,
        sd_m: 0.0,
    };
    const BATCH: u64 = 10_000;
    let (n, wall, _) = repeat(seconds / 2.0, || {
        for k in 0..BATCH {
            let mut s = state;
            s.seq = k as u32;
            black_box(codec.encode_state(black_box(&s)));
        }
    });
    let enc_ns = wall / (n * BATCH) as f64 * 1e9;
    let frame = codec.encode_state(&state);
    let (n, wall, _) = repeat(seconds / 2.0, || {
        for _ in 0..BATCH {
            black_box(codec.decode(black_box(&frame)).ok());
        }
    });
    let dec_ns = wall / (n * BATCH) as f64 * 1e9;
    // The same state as a JSON object with the interface's names, at the codec's
    // resolutions (what a naive text link would send).
    let json = serde_json::json!({
        "src": "auv2", "seq": state.seq, "t_fix_s": 1234.56, "e_m": -321.4, "n_m": 987.6,
        "heading_deg": 68.75, "speed_mps": 1.5, "frame_deg": 63.03,
    })
    .to_string();
    println!(
        "codec   {}-byte state frame ({}): {enc_ns:.0} ns per encode, {dec_ns:.0} ns per decode (CRC, tag check and fields); the same state as JSON: {} bytes, untagged",
        frame.len(),
        if codec.has_key() { "tagged" } else { "untagged" },
        json.len()
    );

    // The channel alone: every vehicle of the mission transmits in turn, 1 s apart, and
    // every reception is decided. Events = transmissions + per-receiver outcomes.
    let positions: Vec<Point> = (0..m.vehicles.len())
        .map(|i| Point::new(40.0 * i as f64, 0.0))
        .collect();
    let depths = vec![0.0; positions.len()];
    let mut events = Vec::new();
    let mut out = Vec::new();
    let mut total_events = 0u64;
    let (_, wall, _) = repeat(seconds, || {
        let mut ch = Channel::new(m);
        for k in 0..10_000u64 {
            let src = (k % m.vehicles.len() as u64) as u16;
            let t = k as f64;
            ch.transmit(
                Frame {
                    src,
                    dst: None,
                    kind: FrameKind::State,
                    seq: k as u32,
                    t_send_s: t,
                    slot: k,
                    bytes: frame.clone(),
                },
                &positions,
                &depths,
                &mut events,
            );
            ch.deliver_until(t + 0.5, &mut out, &mut events);
        }
        total_events += (events.len() + out.len()) as u64;
        events.clear();
        out.clear();
    });
    println!(
        "channel {} vehicles: {:.0} events per s ({} events in {wall:.3} s)",
        m.vehicles.len(),
        total_events as f64 / wall,
        total_events
    );
}

/// The peak resident memory of this process so far (kB), from `/proc/self/status`.
fn peak_rss_kb() -> Option<u64> {
    std::fs::read_to_string("/proc/self/status")
        .ok()?
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()
}

/// `shoal bench --fleet`: the simulator's speed on the first 2, 8 and all vehicles of
/// `m` (a fleet mission whose vehicles lead only vehicles listed after them), for
/// `duration_s` of mission each, without and with writing the run folder (into a
/// scratch folder, removed after).
pub fn fleet(m: &Mission, codec: &Codec, seconds: f64, duration_s: f64) -> anyhow::Result<()> {
    let scratch = std::env::temp_dir().join(format!("shoal-bench-{}", std::process::id()));
    let mut sizes: Vec<usize> = [2, 8, m.vehicles.len()]
        .into_iter()
        .filter(|&n| n <= m.vehicles.len())
        .collect();
    sizes.dedup();
    for n in sizes {
        let mut fleet = m.clone();
        fleet.vehicles.truncate(n);
        fleet.duration_s = duration_s.min(m.duration_s);
        for write in [false, true] {
            let mut failed = None;
            let (runs, wall, best) = repeat(seconds, || {
                let done = if write {
                    sim_run_dir(&scratch, &fleet, codec, None)
                } else {
                    Analysis::new(&fleet, None)
                        .and_then(|a| sim::analyse(&fleet, codec, a))
                        .map_err(anyhow::Error::from)
                };
                match done {
                    Ok(report) => {
                        black_box(report);
                    }
                    Err(e) => failed = Some(e),
                }
            });
            if let Some(e) = failed {
                let _ = std::fs::remove_dir_all(&scratch);
                return Err(e);
            }
            println!(
                "fleet   {n:>2} vehicles, {} s of {}{}: {runs} runs in {wall:.2} s: {:.0} simulated s per wall s (mean), {:.0} (best run); peak RSS so far {} MB",
                fleet.duration_s,
                m.name,
                if write { ", run folder written" } else { "" },
                runs as f64 * fleet.duration_s / wall,
                fleet.duration_s / best,
                peak_rss_kb().map_or("?".into(), |k| format!("{:.0}", k as f64 / 1024.0)),
            );
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(())
}
