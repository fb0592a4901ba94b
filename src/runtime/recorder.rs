//! `shoal up`'s recorder: it listens to the run's telemetry (navigation, formation,
//! frame events) and builds the same `RunLog` that `shoal sim` fills, so both write
//! their run folder with the same code.

use std::sync::{Arc, Mutex};

use shoal_core::record::{parse_event, LinkEvent, RunLog, Sample};
use shoal_core::topics::{self, FormationMsg, NavMsg};
use shoal_core::{Mission, Point};

use super::subscribe_json;

#[derive(Default)]
struct Rec {
    nav: Vec<Option<NavMsg>>,
    ages: Vec<Option<(f64, Option<f64>)>>,
    events: Vec<LinkEvent>,
    /// Mission seconds from the end of a reception to its handling by the gateway.
    overhead: Vec<f64>,
    latest_t: f64,
}

#[derive(Clone)]
pub struct Recorder {
    inner: Arc<Mutex<Rec>>,
    mission: Arc<Mission>,
}

fn id_index(m: &Mission, key: &str) -> Option<usize> {
    super::key_vehicle(key).and_then(|id| m.vehicle_index(id))
}

impl Recorder {
    pub async fn start(session: &zenoh::Session, mission: &Mission) -> anyhow::Result<Recorder> {
        let n = mission.vehicles.len();
        let ticks = mission.control_ticks() as usize;
        let rec = Recorder {
            inner: Arc::new(Mutex::new(Rec {
                nav: vec![None; ticks * n],
                ages: vec![None; ticks * n],
                ..Default::default()
            })),
            mission: Arc::new(mission.clone()),
        };
        let cp = mission.sim.control_period_s;
        let tick_of = move |t: f64| (t / cp).round() as usize;

        let r = rec.clone();
        subscribe_json(session, "shoal/*/nav", move |key, msg: NavMsg| {
            let Some(i) = id_index(&r.mission, key) else {
                return;
            };
            let k = tick_of(msg.t_s);
            let mut g = r.inner.lock().unwrap();
            if k < ticks {
                g.nav[k * n + i] = Some(msg);
            }
            g.latest_t = g.latest_t.max(msg.t_s);
        })
        .await?;
        let r = rec.clone();
        subscribe_json(
            session,
            "shoal/*/formation",
            move |key, msg: FormationMsg| {
                let Some(i) = id_index(&r.mission, key) else {
                    return;
                };
                let k = tick_of(msg.t_s);
                if k < ticks {
                    r.inner.lock().unwrap().ages[k * n + i] = Some((msg.t_s, msg.estimate_age_s));
                }
            },
        )
        .await?;
        let r = rec.clone();
        subscribe_json(
            session,
            topics::CHANNEL_EVENTS,
            move |_, batch: Vec<serde_json::Value>| {
                let evs: Vec<LinkEvent> = batch
                    .iter()
                    .filter_map(|v| parse_event(&r.mission, v))
                    .collect();
                r.inner.lock().unwrap().events.extend(evs);
            },
        )
        .await?;
        let r = rec.clone();
        subscribe_json(
            session,
            "shoal/*/gateway/events",
            move |_, v: serde_json::Value| {
                let Some(e) = parse_event(&r.mission, &v) else {
                    return;
                };
                let handled = v.get("handled_s").and_then(|x| x.as_f64());
                let mut g = r.inner.lock().unwrap();
                if let Some(h) = handled {
                    g.overhead.push(h - e.t_s);
                }
                g.events.push(e);
            },
        )
        .await?;
        Ok(rec)
    }

    /// The newest mission time seen in the navigation.
    pub fn latest_t(&self) -> f64 {
        self.inner.lock().unwrap().latest_t
    }

    /// The run's log, with ticks that have no sample filled from the previous one.
    /// Also returns how many were filled and the link overheads (mission seconds).
    pub fn into_log(&self) -> (RunLog, u64, Vec<f64>) {
        let m = &self.mission;
        let n = m.vehicles.len();
        let ticks = m.control_ticks() as usize;
        let g = self.inner.lock().unwrap();
        let mut log = RunLog::new(n);
        log.samples.reserve(ticks * n);
        let mut missing = 0u64;
        let mut prev: Vec<Sample> = m
            .vehicles
            .iter()
            .map(|v| Sample {
                pos: v.start.pos,
                heading: v.start.heading,
                speed_mps: v.start.speed_mps,
                estimate_age_s: None,
            })
            .collect();
        let mut prev_age: Vec<Option<(f64, Option<f64>)>> = vec![None; n];
        for k in 0..ticks {
            let t = m.tick_time(k as u64);
            for i in 0..n {
                let mut s = match g.nav[k * n + i] {
                    Some(nv) => Sample {
                        pos: Point::new(nv.e_m, nv.n_m),
                        heading: nv.heading_deg.to_radians(),
                        speed_mps: nv.speed_mps,
                        estimate_age_s: None,
                    },
                    None => {
                        missing += 1;
                        prev[i]
                    }
                };
                if let Some(a) = g.ages[k * n + i] {
                    prev_age[i] = Some(a);
                }
                // An age published at an earlier tick grows with the time since.
                s.estimate_age_s = prev_age[i].and_then(|(ta, age)| age.map(|a| a + (t - ta)));
                prev[i] = s;
                log.samples.push(s);
            }
        }
        log.events = g.events.clone();
        log.events.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        (log, missing, g.overhead.clone())
    }
}
