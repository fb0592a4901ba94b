//! The recorder: it takes a run's telemetry as it crosses the bus (each vehicle's
//! `nav` and `setpoint`, each follower's `formation`, frame events) and makes each
//! tick's samples,
//! which `core::analysis` turns into the run folder. `shoal sim` feeds it from its
//! in-memory bus and takes every tick as it completes ([`Recorder::drain_complete`]);
//! `shoal up` feeds it from Zenoh and takes each tick once it is complete or, in real
//! time, once it is old enough that a late message is given up on
//! ([`Recorder::drain_settled`]), and the rest at the end ([`Recorder::into_log`]). One
//! recorder, so their run folders agree.

use std::collections::VecDeque;

use crate::bus::tick_of;
use crate::geometry::Point;
use crate::mission::{Mission, Role};
#[cfg(test)]
use crate::record::DropReason;
use crate::record::{sort_events, Belief, LinkEvent, RunLog, Sample};
use crate::topics::{FormationMsg, GatewayStatusMsg, NavMsg, SetpointMsg};

/// What a recorder has of one vehicle at one tick: the sample as far as it came (its
/// navigation, its agent's setpoint and its gateway's status, each there once it came,
/// and the follower's report in `estimate_age_s`, `lost`, `nav_stale` and
/// `rejected_states`), and whether the navigation and the report did. One per vehicle
/// and tick not yet handed on ([`Recorder::drain_complete`]); a `shoal up` run keeps
/// them all until [`Recorder::into_log`], so it is kept small.
#[derive(Debug, Clone, Copy)]
struct Slot {
    s: Sample,
    has_nav: bool,
    /// The world's truth of this tick came: `s.pos` is it, the navigation `s.belief`.
    has_truth: bool,
    /// The follower's formation report of this tick arrived.
    reported: bool,
}

const EMPTY: Slot = Slot {
    s: Sample {
        pos: crate::geometry::Point { e: 0.0, n: 0.0 },
        depth_m: 0.0,
        belief: None,
        believed_error: None,
        estimate: None,
        heading: 0.0,
        speed_mps: 0.0,
        estimate_age_s: None,
        lost: false,
        setpoint_expired: false,
        nav_stale: false,
        rejected_states: 0,
        autopilot: None,
        setpoint: None,
        link: None,
    },
    has_nav: false,
    has_truth: false,
    reported: false,
};

/// What a follower's formation report tells the recorder (beyond its errors, which the
/// recorder computes from the true positions itself).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Report {
    pub estimate_age_s: Option<f64>,
    pub lost: bool,
    pub nav_stale: bool,
    pub rejected_states: u64,
    /// Its errors `(ex, ey)` as it believes them (its navigation against its estimate
    /// of its leader), when it has a leader state.
    pub error: Option<(f64, f64)>,
    /// With ranging: its own position as its agent estimates it, and that estimate's
    /// uncertainty (one axis, m).
    pub own: Option<(Point, f64)>,
}

#[derive(Debug, Clone)]
pub struct Recorder {
    n: usize,
    ticks: usize,
    control_period_s: f64,
    /// Gateways put their status at the ticks that are multiples of this.
    status_every: usize,
    /// Whether vehicle `i` reports a formation (every follower).
    reports: Vec<bool>,
    /// The slots of ticks `base..`, tick by tick, vehicle by vehicle: a tick's row is
    /// made when its first message comes, and [`Recorder::drain_complete`] hands
    /// complete rows on and drops them.
    slots: VecDeque<Slot>,
    base: usize,
    rows: Rows,
    events: Vec<LinkEvent>,
    /// How many of `events` [`Recorder::new_events`] has handed on.
    events_taken: usize,
    latest_t: f64,
    /// Ticks `0..complete` have every vehicle's nav and every follower's report. It is
    /// brought up to date when asked for ([`Recorder::complete_ticks`], a drain), not at
    /// every message.
    complete: usize,
    /// A truth came (`shoal/<id>/truth`).
    truth: bool,
}

impl Recorder {
    pub fn new(m: &Mission) -> Self {
        let n = m.vehicles.len();
        let ticks = m.control_ticks() as usize;
        Recorder {
            n,
            ticks,
            control_period_s: m.sim.control_period_s,
            status_every: crate::topics::status_every(m.sim.control_period_s) as usize,
            reports: m
                .vehicles
                .iter()
                .map(|v| matches!(v.role, Role::Follower(_)))
                .collect(),
            slots: VecDeque::new(),
            base: 0,
            rows: Rows::new(m),
            events: Vec::new(),
            events_taken: 0,
            latest_t: f64::NEG_INFINITY,
            complete: 0,
            truth: false,
        }
    }

    fn slot(&mut self, t_s: f64, i: usize) -> Option<&mut Slot> {
        // A time before the mission (or not a number) is no tick: `tick_of` would
        // clamp it onto tick 0 and overwrite the start.
        if t_s.is_nan() || t_s <= -0.5 * self.control_period_s {
            return None;
        }
        let k = tick_of(t_s, self.control_period_s) as usize;
        // A tick already handed on (a message too late even for a real-time run) or
        // past the mission is no slot either.
        if k < self.base || k >= self.ticks || i >= self.n {
            return None;
        }
        let at = (k - self.base) * self.n + i;
        if at >= self.slots.len() {
            self.slots.resize((k - self.base + 1) * self.n, EMPTY);
        }
        Some(&mut self.slots[at])
    }

    /// Vehicle `i`'s navigation (a message outside the mission's ticks is ignored).
    /// With a stated uncertainty it is also the vehicle's belief; without a truth for
    /// its tick it is where the vehicle is taken to be.
    pub fn nav(&mut self, i: usize, msg: &NavMsg) {
        let nav = msg.to_nav();
        if let Some(slot) = self.slot(msg.t_s, i) {
            let s = &mut slot.s;
            s.belief = msg.sd_m.map(|sd_m| Belief {
                pos: nav.pos,
                sd_m,
                depth_m: nav.depth_m,
            });
            if !slot.has_truth {
                s.pos = nav.pos;
                s.depth_m = nav.depth_m;
                s.heading = nav.heading;
                s.speed_mps = nav.speed_mps;
            }
            s.setpoint_expired = msg.setpoint_expired;
            s.autopilot = msg.autopilot;
            slot.has_nav = true;
            self.latest_t = self.latest_t.max(msg.t_s);
        }
    }

    /// Vehicle `i`'s true navigation (`shoal/<id>/truth`, the simulated world's): where
    /// the run's figures take it to be. The world puts it before the vehicle's `nav`,
    /// so a tick with its navigation has its truth (when the vehicle has one).
    pub fn truth(&mut self, i: usize, msg: &NavMsg) {
        let nav = msg.to_nav();
        if let Some(slot) = self.slot(msg.t_s, i) {
            let s = &mut slot.s;
            s.pos = nav.pos;
            s.depth_m = nav.depth_m;
            s.heading = nav.heading;
            s.speed_mps = nav.speed_mps;
            slot.has_truth = true;
        }
        self.truth = true;
    }

    /// Whether any truth came: without one (a real trial), the run's positions and
    /// errors are the vehicles' own navigation.
    pub fn has_truth(&self) -> bool {
        self.truth
    }

    /// Vehicle `i`'s setpoint, as its agent gave it at tick `msg.t_s`: the first of a
    /// tick (an agent puts one per tick; one it puts again, or the setpoint it leaves
    /// the vehicle on when the mission ends, is not that tick's).
    pub fn setpoint(&mut self, i: usize, msg: &SetpointMsg) {
        if let Some(slot) = self.slot(msg.t_s, i) {
            if slot.s.setpoint.is_none() {
                slot.s.setpoint = Some(*msg);
            }
        }
    }

    /// Vehicle `i`'s gateway status (the first for its tick).
    pub fn gateway_status(&mut self, i: usize, msg: &GatewayStatusMsg) {
        if let Some(slot) = self.slot(msg.t_s, i) {
            if slot.s.link.is_none() {
                slot.s.link = Some(msg.into());
            }
        }
    }

    /// Follower `i`'s formation report: its ranges as events (once: a report put again
    /// for its tick adds none), then the report.
    pub fn formation(&mut self, m: &Mission, i: usize, msg: &FormationMsg) {
        if !msg.ranges.is_empty() && self.slot(msg.t_s, i).is_some_and(|s| !s.reported) {
            self.events
                .extend(crate::record::range_events(m, i, msg.t_s, &msg.ranges));
        }
        self.report(
            i,
            msg.t_s,
            Report {
                estimate_age_s: msg.estimate_age_s,
                lost: msg.lost,
                nav_stale: msg.nav_stale,
                rejected_states: msg.rejected_states,
                error: msg.ex_m.zip(msg.ey_m),
                own: match (msg.est_e_m, msg.est_n_m, msg.est_sd_m) {
                    (Some(e), Some(n), Some(sd)) => Some((Point::new(e, n), sd)),
                    _ => None,
                },
            },
        );
    }

    /// Follower `i`'s formation report of mission time `t_s`.
    pub fn report(&mut self, i: usize, t_s: f64, r: Report) {
        if let Some(slot) = self.slot(t_s, i) {
            let s = &mut slot.s;
            s.estimate_age_s = r.estimate_age_s;
            s.lost = r.lost;
            s.nav_stale = r.nav_stale;
            s.rejected_states = r.rejected_states;
            s.believed_error = r.error;
            s.estimate = r.own.map(|(pos, sd_m)| Belief {
                pos,
                sd_m,
                depth_m: s.depth_m,
            });
            slot.reported = true;
        }
    }

    /// Frame events (any order: the log is sorted canonically at the end).
    pub fn events(&mut self, evs: impl IntoIterator<Item = LinkEvent>) {
        self.events.extend(evs);
    }

    fn advance(&mut self) {
        while self.complete < self.ticks {
            let from = (self.complete - self.base) * self.n;
            if from + self.n > self.slots.len() {
                break;
            }
            let status_due = self.complete.is_multiple_of(self.status_every);
            let done = (0..self.n).all(|i| {
                let s = &self.slots[from + i];
                s.has_nav
                    && s.s.setpoint.is_some()
                    && (!self.reports[i] || s.reported)
                    // The gateway's status is due once a mission second.
                    && (!status_due || s.s.link.is_some())
            });
            if !done {
                break;
            }
            self.complete += 1;
        }
    }

    /// How many ticks, from the start, have every sample: every vehicle's navigation and
    /// setpoint, every follower's report, and once a mission second every gateway's
    /// status (what `--lockstep` waits for).
    pub fn complete_ticks(&mut self) -> usize {
        self.advance();
        self.complete
    }

    /// The newest mission time seen in the navigation.
    pub fn latest_t(&self) -> f64 {
        self.latest_t
    }

    /// Hands every complete tick not handed on yet, in order, to `f` (a sample per
    /// vehicle, as [`Recorder::into_log`] would make them without `fill`) and forgets
    /// it: `shoal sim` streams its run this way. [`Recorder::into_log`] then holds the
    /// ticks after them only.
    pub fn drain_complete(&mut self, m: &Mission, f: impl FnMut(&[Sample])) {
        self.drain_settled(m, 0, false, f);
    }

    /// [`Recorder::drain_complete`], and with `fill` also every tick before `before`
    /// that is still incomplete, filled as [`Recorder::into_log`] fills (a sample that
    /// comes for it later is ignored): how `shoal up` streams a real-time run, whose
    /// late or lost messages must not hold its record back.
    pub fn drain_settled(
        &mut self,
        m: &Mission,
        before: usize,
        fill: bool,
        mut f: impl FnMut(&[Sample]),
    ) {
        self.advance();
        let n = self.n;
        let upto = if fill {
            self.complete.max(before.min(self.ticks))
        } else {
            self.complete
        };
        if self.slots.len() < (upto.max(self.base) - self.base) * n {
            self.slots.resize((upto - self.base) * n, EMPTY);
        }
        while self.base < upto {
            for (i, slot) in self.slots.range(..n).enumerate() {
                self.rows.update(m, self.base, i, slot, fill);
            }
            self.slots.drain(..n);
            f(&self.rows.prev);
            self.base += 1;
        }
        if self.complete < self.base {
            self.complete = self.base;
            self.advance();
        }
    }

    /// The events received since the last call (in the order they came), but the
    /// gateways' own `sent` events: which of those the record keeps is known only at
    /// its end ([`crate::record::resolve_sent`]).
    pub fn new_events(&mut self) -> Vec<LinkEvent> {
        let from = self.events_taken.min(self.events.len());
        self.events_taken = self.events.len();
        self.events[from..]
            .iter()
            .filter(|e| e.kind != crate::record::LinkEventKind::Sent)
            .copied()
            .collect()
    }

    /// The run's log. With `fill`, a tick with no navigation of a vehicle repeats its
    /// previous sample (its start before the first) and an age reported at an earlier
    /// tick grows with the time since: what a real-time run does with a late message.
    /// Without it (`shoal sim`, `--lockstep`) every sample must be there. Returns the
    /// log and how many samples were missing (an external vehicle's never are: it
    /// reports at its autopilot's rate, and a tick between repeats its last report).
    pub fn into_log(mut self, m: &Mission, fill: bool) -> (RunLog, u64) {
        let n = self.n;
        let mut log = RunLog::new(n);
        log.samples.reserve((self.ticks - self.base) * n);
        self.slots.resize((self.ticks - self.base) * n, EMPTY);
        for (j, slot) in self.slots.iter().enumerate() {
            let (k, i) = (self.base + j / n, j % n);
            log.samples.push(*self.rows.update(m, k, i, slot, fill));
        }
        let missing = self.rows.missing;
        log.events = self.events;
        crate::record::resolve_sent(&mut log.events);
        sort_events(&mut log.events);
        (log, missing)
    }
}

/// What turns a tick's slots into samples needs of the ticks before it: each vehicle's
/// previous sample (repeated for a tick without navigation, its start before the
/// first) and when its age was last reported.
#[derive(Debug, Clone)]
struct Rows {
    prev: Vec<Sample>,
    prev_age: Vec<Option<(f64, Option<f64>)>>,
    missing: u64,
}

impl Rows {
    fn new(m: &Mission) -> Rows {
        Rows {
            prev: m
                .vehicles
                .iter()
                .enumerate()
                .map(|(i, v)| Sample {
                    pos: v.start.pos,
                    depth_m: m.depth(i),
                    heading: v.start.heading,
                    speed_mps: v.start.speed_mps,
                    ..EMPTY.s
                })
                .collect(),
            prev_age: vec![None; m.vehicles.len()],
            missing: 0,
        }
    }

    /// Vehicle `i`'s sample at tick `k` from its slot (see [`Recorder::into_log`]),
    /// made in place of its previous one (which it repeats for a tick without
    /// navigation): `prev` is then the tick's row.
    fn update(&mut self, m: &Mission, k: usize, i: usize, slot: &Slot, fill: bool) -> &Sample {
        let t = m.tick_time(k as u64);
        let s = &mut self.prev[i];
        let (prev_lost, prev_stale, prev_rejected) = (s.lost, s.nav_stale, s.rejected_states);
        if slot.has_nav {
            *s = slot.s;
        } else if !m.vehicles[i].external {
            // (An external vehicle reports at its own autopilot's rate, often below the
            // control rate: its tick without a report repeats what it last said.)
            self.missing += 1;
        }
        // A belief only beside a truth: without one (a real trial, or a truth that
        // never came) the position is the navigation itself, and no error can be told.
        if !slot.has_truth {
            s.belief = None;
        }
        // This tick's setpoint and status or none: neither is ever repeated.
        s.setpoint = slot.s.setpoint;
        s.link = slot.s.link;
        let reported = slot.reported;
        s.lost = slot.s.lost || (fill && !reported && prev_lost);
        s.nav_stale = slot.s.nav_stale || (fill && !reported && prev_stale);
        // A running count: a tick without a report keeps the last one.
        s.rejected_states = if reported {
            slot.s.rejected_states
        } else {
            prev_rejected
        };
        (s.believed_error, s.estimate) = if reported {
            (slot.s.believed_error, slot.s.estimate)
        } else {
            (None, None)
        };
        s.estimate_age_s = if reported {
            self.prev_age[i] = Some((t, slot.s.estimate_age_s));
            slot.s.estimate_age_s
        } else if fill {
            self.prev_age[i].and_then(|(ta, a)| a.map(|a| a + (t - ta)))
        } else {
            None
        };
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::record::{analyse, LinkEventKind};

    const MISSION: &str = r#"
name = "t"
duration_s = 1.0
[metrics]
settle_s = 0.0
[[vehicle]]
id = "a"
role = "leader"
start = { e = 0.0, n = 0.0, heading_deg = 90.0 }
speed_mps = 1.0
waypoints = [[100.0, 0.0]]
[[vehicle]]
id = "b"
role = "follower"
leader = "a"
start = { e = -10.0, n = 0.0, heading_deg = 90.0 }
offset = { x = -10.0, y = 0.0 }
"#;

    fn nav(t_s: f64, e_m: f64) -> NavMsg {
        NavMsg {
            t_s,
            e_m,
            n_m: 0.0,
            heading_deg: 90.0,
            speed_mps: 1.0,
            autopilot: None,
            setpoint_expired: false,
            lat_deg: None,
            lon_deg: None,
            sd_m: None,
            depth_m: None,
        }
    }

    fn setpoint(t_s: f64) -> SetpointMsg {
        SetpointMsg {
            t_s,
            heading_deg: 90.0,
            speed_mps: 1.0,
            mode: crate::topics::ModeName::Track,
            valid_until_s: None,
            hold_e_m: None,
            hold_n_m: None,
            depth_m: None,
        }
    }

    fn status(t_s: f64, frames_in: u64) -> GatewayStatusMsg {
        GatewayStatusMsg {
            t_s,
            link: "up".into(),
            frames_in,
            frames_out: 0,
            drops: [("crc".to_string(), 2), ("replay".to_string(), 1)].into(),
            last_error: None,
            clock: Default::default(),
        }
    }

    #[test]
    fn faults_reach_the_summary_and_times_before_the_mission_are_no_tick() {
        let m = Mission::parse(MISSION).unwrap();
        let mut rec = Recorder::new(&m);
        for k in 0..m.control_ticks() {
            let t = m.tick_time(k);
            rec.nav(0, &nav(t, t));
            rec.nav(1, &nav(t, t - 10.0));
            rec.setpoint(0, &setpoint(t));
            rec.setpoint(1, &setpoint(t));
            if k == 0 {
                // Due once a second (ten ticks): at tick 0 of this 1 s mission.
                assert_eq!(rec.complete_ticks(), 0);
                rec.gateway_status(0, &status(t, 0));
                rec.gateway_status(1, &status(t, 4));
            }
            let r = Report {
                estimate_age_s: None,
                lost: false,
                nav_stale: (3..6).contains(&k),
                rejected_states: k.min(2),
                error: None,
                own: None,
            };
            rec.report(1, t, r);
        }
        // Stamped before the mission, or not a number: not tick 0.
        rec.nav(0, &nav(-30.0, 999.0));
        rec.nav(0, &nav(f64::NAN, 999.0));
        let ev = |kind| LinkEvent {
            t_s: 0.5,
            src: 0,
            dst: 1,
            seq: 1,
            bytes: 23,
            frame: crate::record::FrameKind::State,
            kind,
        };
        rec.events([
            ev(LinkEventKind::Drop(DropReason::UnknownSource)),
            ev(LinkEventKind::Drop(DropReason::Replay)),
            // The water losing a frame is no fault of the receiver's input.
            ev(LinkEventKind::Drop(DropReason::Burst)),
        ]);
        assert_eq!(rec.complete_ticks(), m.control_ticks() as usize);
        let (log, missing) = rec.into_log(&m, false);
        assert_eq!(missing, 0);
        assert_eq!(log.sample(0, 0).pos.e, 0.0, "tick 0 kept its own nav");
        assert_eq!(log.sample(3, 1).setpoint, Some(setpoint(m.tick_time(3))));
        let link = log.sample(0, 1).link.expect("tick 0 has the status");
        assert!(
            link.up && link.frames_in == 4 && link.dropped == 3,
            "{link:?}"
        );
        assert_eq!(log.sample(1, 1).link, None, "only once a second");
        let f = &analyse(&m, &log).summary.faults;
        assert_eq!(f["b"].rejected_states, 2);
        assert!((f["b"].nav_stale_s - 0.3).abs() < 1e-9, "{:?}", f["b"]);
        assert_eq!(f["b"].rejected_frames["unknown-source"], 1);
        assert_eq!(f["b"].rejected_frames["replay"], 1);
        assert!(!f["b"].rejected_frames.contains_key("burst"));
        assert_eq!(f["a"].rejected_frames.values().sum::<u64>(), 0);
        assert_eq!(f["a"].nav_stale_s, 0.0);
    }

    #[test]
    fn the_truth_is_the_position_and_a_belief_is_kept_only_beside_it() {
        let m = Mission::parse(MISSION).unwrap();
        let mut rec = Recorder::new(&m);
        let believed = |t, e| NavMsg {
            sd_m: Some(2.0),
            ..nav(t, e)
        };
        for k in 0..2 {
            let t = m.tick_time(k);
            // Vehicle a: its truth (then its navigation, 3 m off); b: a navigation
            // that states an uncertainty, and no truth (a real trial's).
            if k == 1 {
                rec.truth(0, &nav(t, 100.0));
            }
            rec.nav(0, &believed(t, 103.0));
            rec.nav(1, &believed(t, 50.0));
            for i in 0..2 {
                rec.setpoint(i, &setpoint(t));
                rec.gateway_status(i, &status(t, 0));
            }
            rec.report(1, t, Report::default());
        }
        let mut rows = Vec::new();
        rec.drain_complete(&m, |r| rows.push(r.to_vec()));
        assert_eq!(rows.len(), 2);
        // Tick 0 had no truth: the navigation is the position, and no belief is told.
        assert_eq!((rows[0][0].pos.e, rows[0][0].belief), (103.0, None));
        // Tick 1: the truth is the position, the navigation its belief.
        assert_eq!(rows[1][0].pos.e, 100.0);
        assert_eq!(
            rows[1][0].belief.map(|b| (b.pos.e, b.sd_m)),
            Some((103.0, 2.0))
        );
        assert_eq!((rows[1][1].pos.e, rows[1][1].belief), (50.0, None));
        assert!(rec.has_truth());
    }

    #[test]
    fn a_stream_settles_late_ticks_by_filling_and_the_log_holds_the_rest() {
        let m = Mission::parse(MISSION).unwrap();
        let mut rec = Recorder::new(&m);
        // Ticks 0..6: the leader's nav every tick, the follower's only at 0 and 4.
        for k in 0..6 {
            let t = m.tick_time(k);
            rec.nav(0, &nav(t, t));
            rec.setpoint(0, &setpoint(t));
            if k == 0 {
                rec.gateway_status(0, &status(t, 0));
                rec.gateway_status(1, &status(t, 0));
            }
            if k == 0 || k == 4 {
                rec.nav(1, &nav(t, t - 10.0 + 0.5));
                rec.report(1, t, Report::default());
            }
            // The follower's setpoints come but at tick 4: it is not complete.
            if k != 4 {
                rec.setpoint(1, &setpoint(t));
            }
        }
        assert_eq!(rec.complete_ticks(), 1);
        let mut rows = Vec::new();
        // Without fill only the complete tick goes.
        rec.drain_settled(&m, 4, false, |r| rows.push(r.to_vec()));
        assert_eq!(rows.len(), 1);
        // With fill every tick before 4: the follower's last sample repeats.
        rec.drain_settled(&m, 4, true, |r| rows.push(r.to_vec()));
        assert_eq!(rows.len(), 4);
        assert_eq!(rows[3][1].pos.e, -9.5, "tick 0's position, repeated");
        assert_eq!(rows[3][0].pos.e, m.tick_time(3));
        // Tick 4 waits for its setpoint, then is complete (a second one for a tick is
        // not its own); a late message for a settled tick changes nothing.
        assert_eq!(rec.complete_ticks(), 4);
        rec.setpoint(1, &setpoint(m.tick_time(4)));
        let mut again = setpoint(m.tick_time(4));
        again.mode = crate::topics::ModeName::Hold;
        rec.setpoint(1, &again);
        assert_eq!(rec.complete_ticks(), 5);
        rec.nav(1, &nav(m.tick_time(2), 123.0));
        rec.drain_settled(&m, 0, true, |r| rows.push(r.to_vec()));
        assert_eq!(rows.len(), 5);
        assert_eq!(rows[4][1].pos.e, m.tick_time(4) - 9.5);
        // Filled ticks repeat the position, never a setpoint: ticks 1-3 had theirs.
        assert!(rows[..5].iter().all(|r| r[1].setpoint.is_some()));
        assert_eq!(rows[4][1].setpoint, Some(setpoint(m.tick_time(4))));
        let (log, missing) = rec.into_log(&m, true);
        assert_eq!(log.samples.len(), (m.control_ticks() as usize - 5) * 2);
        // Tick 5 has both setpoints; the ticks after it, filled, have none.
        assert!(log.samples[..2].iter().all(|s| s.setpoint.is_some()));
        assert!(log.samples[2..].iter().all(|s| s.setpoint.is_none()));
        // Ticks 1, 2, 3 of the follower, and from 5 on the follower and then both.
        let after = m.control_ticks() - 5;
        assert_eq!(missing, 3 + after + (after - 1));
        // The events: each handed on once.
        let ev = LinkEvent {
            t_s: 0.2,
            src: 0,
            dst: 1,
            seq: 1,
            bytes: 23,
            frame: crate::record::FrameKind::State,
            kind: LinkEventKind::Rx,
        };
        let mut r2 = Recorder::new(&m);
        r2.events([ev]);
        assert_eq!(r2.new_events().len(), 1);
        assert_eq!(r2.new_events().len(), 0);
        r2.events([ev, ev]);
        assert_eq!(r2.new_events().len(), 2);
    }
}
