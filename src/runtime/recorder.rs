//! `shoal up`'s recorder shell: it subscribes to the run's telemetry (navigation,
//! setpoints, formation reports, gateway status, frame events) and feeds the pure
//! `core::recorder::Recorder`, the one `shoal sim` feeds, so both write their run
//! folder with the same code. Under
//! `--lockstep` it is part of the barrier: it says on `topics::RECORDED` how far it has
//! every sample, and the world never runs more than two ticks ahead of it. The record
//! streams into the run's `partial/` folder as it goes ([`Recorder::stream_into`]).

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

use std::path::Path;

use serde::Deserialize;
use shoal_core::bus::{tick_of, Batch, RecordedMsg};
use shoal_core::record::{parse_event, LinkEvent, Report, Sample};
use shoal_core::recorder;
use shoal_core::topics::{self, FormationMsg, GatewayStatusMsg, NavMsg, SetpointMsg};
use std::io::Write;

use anyhow::Context;
use shoal_core::Mission;

use super::{key_vehicle, subscribe_json, Bus};
use crate::output::{RunStream, Synced};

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
    /// The vehicles it takes (see [`RecordOptions::only`]).
    only: Option<Vec<usize>>,
    /// `telemetry.jsonl`, while it can be written.
    raw: Option<Synced>,
    /// How many messages it has taken.
    taken: u64,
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
    let evs = g.core.new_events();
    let st = g.stream.as_mut().expect("checked above");
    st.out.rows(rows);
    st.out.events(evs);
    st.out.flush();
    if let Some(raw) = g.raw.as_mut() {
        if let Err(e) = raw.flush() {
            tracing::warn!("telemetry.jsonl: {e}; the raw record stops here");
            g.raw = None;
        }
    }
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

/// Which of a run's telemetry a recorder takes: every vehicle's (the shore's, `shoal
/// up`'s), or only some vehicles' own (a recorder on a vehicle).
#[derive(Debug, Clone, Default)]
pub struct RecordOptions {
    /// The vehicles (indices) whose keys it takes; `None` for all, and then the
    /// simulated channel's events too.
    pub only: Option<Vec<usize>>,
    /// Where it appends every message it takes, as it takes it (`telemetry.jsonl`):
    /// what `shoal merge` joins.
    pub raw: Option<std::path::PathBuf>,
}

/// The keys a recorder subscribes to.
const RECORDED_KEYS: [&str; 7] = [
    topics::ALL_TRUTH,
    topics::ALL_NAV,
    topics::ALL_SETPOINT,
    topics::ALL_FORMATION,
    topics::ALL_GATEWAY_STATUS,
    topics::CHANNEL_EVENTS,
    topics::ALL_GATEWAY_EVENTS,
];

/// A line of `telemetry.jsonl`: a message's key and payload as they crossed the bus.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
pub struct RawLine {
    pub key: String,
    pub payload: serde_json::Value,
}

impl Rec {
    /// Takes one message of key `key`; returns whether it was the recorder's.
    fn take(&mut self, m: &Mission, key: &str, payload: serde_json::Value) -> bool {
        let vehicle = key_vehicle(key).and_then(|id| m.vehicle_index(id));
        let wanted = match (&self.only, vehicle) {
            (None, _) => true,
            (Some(only), Some(i)) => only.contains(&i),
            (Some(_), None) => false,
        };
        if !wanted {
            return false;
        }
        let taken = if key.ends_with("/truth") {
            match (vehicle, NavMsg::deserialize(&payload)) {
                (Some(i), Ok(msg)) => {
                    self.core.truth(i, &msg);
                    true
                }
                _ => false,
            }
        } else if key.ends_with("/nav") {
            match (vehicle, NavMsg::deserialize(&payload)) {
                (Some(i), Ok(msg)) => {
                    self.core.nav(i, &msg);
                    true
                }
                _ => false,
            }
        } else if key.ends_with("/setpoint") {
            match (vehicle, SetpointMsg::deserialize(&payload)) {
                (Some(i), Ok(msg)) => {
                    self.core.setpoint(i, &msg);
                    true
                }
                _ => false,
            }
        } else if key.ends_with("/gateway/status") {
            match (vehicle, GatewayStatusMsg::deserialize(&payload)) {
                (Some(i), Ok(msg)) => {
                    self.core.gateway_status(i, &msg);
                    true
                }
                _ => false,
            }
        } else if key.ends_with("/formation") {
            match (vehicle, FormationMsg::deserialize(&payload)) {
                (Some(i), Ok(msg)) => {
                    self.core.formation(m, i, &msg);
                    true
                }
                _ => false,
            }
        } else if key == topics::CHANNEL_EVENTS || key.ends_with("/gateway/events") {
            match Batch::<serde_json::Value>::deserialize(&payload) {
                Ok(batch) if self.seen.insert((key.to_string(), batch.tick)) => {
                    for v in &batch.items {
                        let Some(e) = parse_event(m, v) else {
                            continue;
                        };
                        if let Some(h) = v.get("handled_s").and_then(|x| x.as_f64()) {
                            self.overhead.push(h - e.t_s);
                        }
                        self.core.events([e]);
                    }
                    true
                }
                _ => false,
            }
        } else {
            false
        };
        if taken {
            self.taken += 1;
            announce_progress(self);
            if let Some(raw) = self.raw.as_mut() {
                let line = RawLine {
                    key: key.to_string(),
                    payload,
                };
                if let Err(e) = serde_json::to_writer(&mut *raw, &line)
                    .map_err(std::io::Error::from)
                    .and_then(|()| raw.write_all(b"\n"))
                {
                    tracing::warn!("telemetry.jsonl: {e}; the raw record stops here");
                    self.raw = None;
                }
            }
        }
        taken
    }
}

impl Recorder {
    pub async fn start(bus: &Bus, mission: &Mission) -> anyhow::Result<Recorder> {
        Self::start_with(bus, mission, RecordOptions::default()).await
    }

    /// A recorder of what `opts` says.
    pub async fn start_with(
        bus: &Bus,
        mission: &Mission,
        opts: RecordOptions,
    ) -> anyhow::Result<Recorder> {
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
        let raw = match &opts.raw {
            Some(p) => Some(Synced::create(p)?),
            None => None,
        };
        let rec = Recorder::offline(mission, opts.only, raw, announce);
        for key in RECORDED_KEYS {
            let r = rec.clone();
            subscribe_json(&bus.session, key, move |key, v: serde_json::Value| {
                r.inner.lock().unwrap().take(&r.mission, key, v);
            })
            .await?;
        }
        Ok(rec)
    }

    fn offline(
        mission: &Mission,
        only: Option<Vec<usize>>,
        raw: Option<Synced>,
        announce: Option<tokio::sync::mpsc::UnboundedSender<u64>>,
    ) -> Recorder {
        Recorder {
            inner: Arc::new(Mutex::new(Rec {
                core: recorder::Recorder::new(mission),
                seen: BTreeSet::new(),
                overhead: Vec::new(),
                announced: 0,
                announce,
                stream: None,
                only,
                raw,
                taken: 0,
            })),
            mission: Arc::new(mission.clone()),
        }
    }

    /// A recorder fed from `telemetry.jsonl` files (what [`RecordOptions::raw`] writes),
    /// one after another: `shoal merge`. A frame event in more than one (a gateway's,
    /// recorded on its vehicle and ashore) is taken once; a line cut short (the last of
    /// a record killed mid-write) or of another mission's vehicle is skipped. Returns
    /// the recorder and how many lines each file gave it.
    pub fn from_raw(
        mission: &Mission,
        files: &[std::path::PathBuf],
    ) -> anyhow::Result<(Recorder, Vec<usize>)> {
        let rec = Recorder::offline(mission, None, None, None);
        let mut counts = Vec::new();
        {
            let mut g = rec.inner.lock().unwrap();
            for f in files {
                use std::io::BufRead;
                let file = std::fs::File::open(f)
                    .with_context(|| format!("{}: cannot read", f.display()))?;
                let mut n = 0;
                // Line by line: a shore's record of a big fleet is hundreds of MB.
                for line in std::io::BufReader::new(file).lines() {
                    let line = line.with_context(|| format!("{}: cannot read", f.display()))?;
                    let Ok(l) = serde_json::from_str::<RawLine>(&line) else {
                        continue;
                    };
                    // A batch of events: the same batch from another record is the same
                    // events (`seen` keeps it once).
                    n += usize::from(g.take(mission, &l.key, l.payload));
                }
                counts.push(n);
            }
        }
        Ok((rec, counts))
    }

    /// How many messages it has taken so far.
    pub fn taken(&self) -> u64 {
        self.inner.lock().unwrap().taken
    }

    /// Every tick (filled where a sample is missing) and every event, of a recorder
    /// that was not streamed ([`Recorder::from_raw`]), and how many samples were
    /// missing.
    pub fn into_rows(&self) -> (shoal_core::record::RunLog, u64) {
        let g = self.inner.lock().unwrap();
        g.core.clone().into_log(&self.mission, true)
    }

    /// The newest mission time seen in the navigation.
    pub fn latest_t(&self) -> f64 {
        self.inner.lock().unwrap().core.latest_t()
    }

    /// Whether any truth (`shoal/<id>/truth`) came: without one, every position is the
    /// vehicles' own navigation.
    pub fn has_truth(&self) -> bool {
        self.inner.lock().unwrap().core.has_truth()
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
        let out = RunStream::start(dir, &self.mission, fill.then_some(lag_s))?;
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
