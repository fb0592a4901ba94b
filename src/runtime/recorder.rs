//! `shoal up`'s recorder shell: it subscribes to the run's telemetry (navigation,
//! formation reports, frame events) and feeds the pure `core::recorder::Recorder`, the
//! one `shoal sim` feeds, so both write their run folder with the same code. Under
//! `--lockstep` it is part of the barrier: it says on `topics::RECORDED` how far it has
//! every sample, and the world never runs more than two ticks ahead of it.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

use shoal_core::bus::{Batch, RecordedMsg};
use shoal_core::record::{parse_event, RunLog};
use shoal_core::recorder;
use shoal_core::topics::{self, FormationMsg, NavMsg};
use shoal_core::Mission;

use super::{key_vehicle, subscribe_json, Bus};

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

    /// The run's log (with `fill`, a late or lost sample repeats the previous one), how
    /// many samples were missing, and the link overheads (mission seconds).
    pub fn into_log(&self, fill: bool) -> (RunLog, u64, Vec<f64>) {
        let g = self.inner.lock().unwrap();
        let (log, missing) = g.core.clone().into_log(&self.mission, fill);
        (log, missing, g.overhead.clone())
    }
}
