//! The recorder: it takes a run's telemetry as it crosses the bus (each vehicle's
//! `nav`, each follower's `formation`, frame events) and builds the [`RunLog`] that
//! `core::record` turns into the run folder. `shoal sim` feeds it from its in-memory
//! bus, `shoal up` from Zenoh: one recorder, so their run folders agree.

use crate::bus::tick_of;
use crate::mission::{Mission, Role};
use crate::record::{sort_events, LinkEvent, RunLog, Sample};
use crate::topics::{FormationMsg, NavMsg};

/// What a recorder has of one vehicle at one tick.
#[derive(Debug, Clone, Copy, Default)]
struct Slot {
    nav: Option<Sample>,
    /// `Some(age)` once the follower's formation report of this tick arrived.
    age: Option<Option<f64>>,
    lost: bool,
}

#[derive(Debug, Clone)]
pub struct Recorder {
    n: usize,
    ticks: usize,
    control_period_s: f64,
    /// Whether vehicle `i` reports a formation (every follower).
    reports: Vec<bool>,
    slots: Vec<Slot>,
    events: Vec<LinkEvent>,
    latest_t: f64,
    /// Ticks `0..complete` have every vehicle's nav and every follower's report.
    complete: usize,
}

impl Recorder {
    pub fn new(m: &Mission) -> Self {
        let n = m.vehicles.len();
        let ticks = m.control_ticks() as usize;
        Recorder {
            n,
            ticks,
            control_period_s: m.sim.control_period_s,
            reports: m
                .vehicles
                .iter()
                .map(|v| matches!(v.role, Role::Follower(_)))
                .collect(),
            slots: vec![Slot::default(); ticks * n],
            events: Vec::new(),
            latest_t: f64::NEG_INFINITY,
            complete: 0,
        }
    }

    fn slot(&mut self, t_s: f64, i: usize) -> Option<&mut Slot> {
        let k = tick_of(t_s, self.control_period_s) as usize;
        (k < self.ticks && i < self.n).then(|| &mut self.slots[k * self.n + i])
    }

    /// Vehicle `i`'s navigation (a message outside the mission's ticks is ignored).
    pub fn nav(&mut self, i: usize, msg: &NavMsg) {
        let nav = msg.to_nav();
        if let Some(s) = self.slot(msg.t_s, i) {
            s.nav = Some(Sample {
                pos: nav.pos,
                heading: nav.heading,
                speed_mps: nav.speed_mps,
                estimate_age_s: None,
                lost: false,
                setpoint_expired: msg.setpoint_expired,
                autopilot: msg.autopilot,
            });
            self.latest_t = self.latest_t.max(msg.t_s);
        }
        self.advance();
    }

    /// Follower `i`'s formation report.
    pub fn formation(&mut self, i: usize, msg: &FormationMsg) {
        self.report(i, msg.t_s, msg.estimate_age_s, msg.lost);
    }

    /// Follower `i`'s estimate age and whether it is lost, as its formation report of
    /// mission time `t_s` gives them.
    pub fn report(&mut self, i: usize, t_s: f64, estimate_age_s: Option<f64>, lost: bool) {
        if let Some(s) = self.slot(t_s, i) {
            s.age = Some(estimate_age_s);
            s.lost = lost;
        }
        self.advance();
    }

    /// Frame events (any order: the log is sorted canonically at the end).
    pub fn events(&mut self, evs: impl IntoIterator<Item = LinkEvent>) {
        self.events.extend(evs);
    }

    fn advance(&mut self) {
        while self.complete < self.ticks {
            let row = &self.slots[self.complete * self.n..(self.complete + 1) * self.n];
            let done = row
                .iter()
                .zip(&self.reports)
                .all(|(s, &rep)| s.nav.is_some() && (!rep || s.age.is_some()));
            if !done {
                break;
            }
            self.complete += 1;
        }
    }

    /// How many ticks, from the start, have every sample (what `--lockstep` waits for).
    pub fn complete_ticks(&self) -> usize {
        self.complete
    }

    /// The newest mission time seen in the navigation.
    pub fn latest_t(&self) -> f64 {
        self.latest_t
    }

    /// The run's log. With `fill`, a tick with no navigation of a vehicle repeats its
    /// previous sample (its start before the first) and an age reported at an earlier
    /// tick grows with the time since: what a real-time run does with a late message.
    /// Without it (`shoal sim`, `--lockstep`) every sample must be there. Returns the
    /// log and how many samples were missing.
    pub fn into_log(self, m: &Mission, fill: bool) -> (RunLog, u64) {
        let n = self.n;
        let mut log = RunLog::new(n);
        log.samples.reserve(self.ticks * n);
        let mut missing = 0u64;
        let mut prev: Vec<Sample> = m
            .vehicles
            .iter()
            .map(|v| Sample {
                pos: v.start.pos,
                heading: v.start.heading,
                speed_mps: v.start.speed_mps,
                estimate_age_s: None,
                lost: false,
                setpoint_expired: false,
                autopilot: None,
            })
            .collect();
        let mut prev_age: Vec<Option<(f64, Option<f64>)>> = vec![None; n];
        for k in 0..self.ticks {
            let t = m.tick_time(k as u64);
            for i in 0..n {
                let slot = self.slots[k * n + i];
                let mut s = match slot.nav {
                    Some(s) => s,
                    None => {
                        missing += 1;
                        prev[i]
                    }
                };
                s.lost = slot.lost || (fill && slot.age.is_none() && prev[i].lost);
                s.estimate_age_s = match slot.age {
                    Some(age) => {
                        prev_age[i] = Some((t, age));
                        age
                    }
                    None if fill => prev_age[i].and_then(|(ta, a)| a.map(|a| a + (t - ta))),
                    None => None,
                };
                prev[i] = s;
                log.samples.push(s);
            }
        }
        log.events = self.events;
        sort_events(&mut log.events);
        (log, missing)
    }
}
