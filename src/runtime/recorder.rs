//! `shoal up`'s recorder shell: it subscribes to the run's telemetry (navigation,
//! formation reports, frame events) and feeds the pure `core::recorder::Recorder`, the
//! one `shoal sim` feeds, so both write their run folder with the same code. Under
//! `--lockstep` it is part of the barrier: it says on `topics::RECORDED` how far it has
//! every sample, and the world never runs more than two ticks ahead of it. The record
//! streams into the run's `partial/` folder as it goes ([`Recorder::stream_into`]).

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

use std::path::Path;

use shoal_core::bus::{tick_of, Batch, RecordedMsg};
use shoal_core::record::{parse_event, LinkEvent, Report, Sample};
use shoal_core::recorder;
use shoal_core::topics::{self, FormationMsg, NavMsg};
use shoal_core::Mission;

use super::{key_vehicle, subscribe_json, Bus};
use crate::output::RunStream;

struct Rec {
    core: recorder::Recorder,
    /// Event batches already taken, by key and tick (a lockstep process may send one
    /// again).
    seen: BTreeSet<(String, u64)>,
    /// Mission seconds from the end of a reception to its handling by the gateway.
    overhead: Vec<f64>,
    /// What it last said on `topics::RECORDED`, and where it says it (a task that puts).
    announced: usize,
    announce: Option<tokio::sync::mpsc::UnboundedSender<u64>>,
    /// Where the run's record streams to, once [`Recorder::stream_into`] is called.
    stream: Option<Stream>,
}

struct Stream {
    out: RunStream,
    /// A real-time run fills a sample that has not come `lag_s` mission seconds after
    /// the newest; a lockstep run waits for every one.
    fill: bool,
    lag_s: f64,
    rows: Vec<Sample>,
}

/// How often the record is handed on to its files (wall time).
const STREAM_EVERY: std::time::Duration = std::time::Duration::from_millis(250);

/// Hands every settled tick and the new events on to the stream.
fn pump(g: &mut Rec, m: &Mission) {
    let Some(st) = g.stream.as_mut() else { return };
    let latest = g.core.latest_t();
    let before = if latest.is_finite() {
        let t = latest - st.lag_s;
        if t < 0.0 {
            0
        } else {
            tick_of(t, m.sim.control_period_s) as usize
        }
    } else {
        0
    };
    let mut rows = std::mem::take(&mut st.rows);
    rows.clear();
    g.core
        .drain_settled(m, before, st.fill, |row| rows.extend_from_slice(row));
    let evs = g.core.new_events().to_vec();
    let st = g.stream.as_mut().expect("checked above");
    st.out.rows(rows);
    st.out.events(evs);
    st.out.flush();
}

#[derive(Clone)]
pub struct Recorder {
    inner: Arc<Mutex<Rec>>,
    mission: Arc<Mission>,
}

/// Under --lockstep, says how far every sample is in.
fn announce_progress(g: &mut Rec) {
    let done = g.core.complete_ticks();
    if done == g.announced {
        return;
    }
    g.announced = done;
    if let Some(tx) = &g.announce {
        let _ = tx.send(done as u64 - 1);
    }
}

impl Recorder {
    pub async fn start(bus: &Bus, mission: &Mission) -> anyhow::Result<Recorder> {
        // Subscriber callbacks run on Zenoh's threads: they hand the tick to a task of
        // ours, which puts it.
        let announce = bus.lockstep.then(|| {
            let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<u64>();
            let b = bus.clone();
            tokio::spawn(async move {
                while let Some(tick) = rx.recv().await {
                    b.put(topics::RECORDED, &RecordedMsg { tick }).await;
                }
            });
            tx
        });
        let rec = Recorder {
            inner: Arc::new(Mutex::new(Rec {
                core: recorder::Recorder::new(mission),
                seen: BTreeSet::new(),
                overhead: Vec::new(),
                announced: 0,
                announce,
                stream: None,
            })),
            mission: Arc::new(mission.clone()),
        };
        let index = |m: &Mission, key: &str| key_vehicle(key).and_then(|id| m.vehicle_index(id));

        let r = rec.clone();
        subscribe_json(&bus.session, topics::ALL_NAV, move |key, msg: NavMsg| {
            if let Some(i) = index(&r.mission, key) {
                let mut g = r.inner.lock().unwrap();
                g.core.nav(i, &msg);
                announce_progress(&mut g);
            }
        })
        .await?;
        let r = rec.clone();
        subscribe_json(
            &bus.session,
            topics::ALL_FORMATION,
            move |key, msg: FormationMsg| {
                if let Some(i) = index(&r.mission, key) {
                    let mut g = r.inner.lock().unwrap();
                    g.core.formation(i, &msg);
                    announce_progress(&mut g);
                }
            },
        )
        .await?;
        for key in [topics::CHANNEL_EVENTS, topics::ALL_GATEWAY_EVENTS] {
            let r = rec.clone();
            subscribe_json(
                &bus.session,
                key,
                move |key, batch: Batch<serde_json::Value>| {
                    let mut g = r.inner.lock().unwrap();
                    if !g.seen.insert((key.to_string(), batch.tick)) {
                        return;
                    }
                    for v in &batch.items {
                        let Some(e) = parse_event(&r.mission, v) else {
                            continue;
                        };
                        if let Some(h) = v.get("handled_s").and_then(|x| x.as_f64()) {
                            g.overhead.push(h - e.t_s);
                        }
                        g.core.events([e]);
                    }
                },
            )
            .await?;
        }
        Ok(rec)
    }

    /// The newest mission time seen in the navigation.
    pub fn latest_t(&self) -> f64 {
        self.inner.lock().unwrap().core.latest_t()
    }

    /// How many ticks, from the start, have every sample.
    pub fn complete_ticks(&self) -> usize {
        self.inner.lock().unwrap().core.complete_ticks()
    }

    /// Streams the run's record into `dir` from now on (see [`RunStream`]), every
    /// [`STREAM_EVERY`]: with `fill` (real time) a tick is handed on once complete or
    /// `lag_s` mission seconds older than the newest navigation, whichever is first;
    /// without, once complete.
    pub fn stream_into(&self, dir: &Path, fill: bool, lag_s: f64) -> anyhow::Result<()> {
        let out = RunStream::start(dir, &self.mission)?;
        self.inner.lock().unwrap().stream = Some(Stream {
            out,
            fill,
            lag_s,
            rows: Vec::new(),
        });
        let r = self.clone();
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(STREAM_EVERY).await;
                let mut g = r.inner.lock().unwrap();
                if g.stream.is_none() {
                    break;
                }
                pump(&mut g, &r.mission);
            }
        });
        Ok(())
    }

    /// Ends the stream: the ticks not handed on yet go (filled, in a real-time run), and
    /// the record's files are complete. Returns the report, how many samples were
    /// missing, the link overheads (mission seconds) and every event in canonical
    /// order.
    pub fn finish(&self) -> anyhow::Result<(Report, u64, Vec<f64>, Vec<LinkEvent>)> {
        let (st, log, missing, overhead) = {
            let mut g = self.inner.lock().unwrap();
            pump(&mut g, &self.mission);
            let st = g
                .stream
                .take()
                .ok_or_else(|| anyhow::anyhow!("the run's record was not started"))?;
            let (log, missing) = g.core.clone().into_log(&self.mission, st.fill);
            (st, log, missing, g.overhead.clone())
        };
        st.out.rows(log.samples);
        let report = st.out.finish(log.events.clone())?;
        Ok((report, missing, overhead, log.events))
    }
}
