//! A run's analysis tick by tick: every follower's true errors, the safety and fault
//! figures and what the plots draw, accumulated as the samples come, with `trace.csv`
//! written row by row. A run therefore never holds its whole trace: `shoal sim` feeds
//! it each tick as the tick completes, and a recorded run ([`crate::record::RunLog`])
//! is fed from its log by the same code, so both write the same files.

use std::collections::BTreeMap;
use std::io::Write;

use crate::fixed::push_fixed;
use crate::geometry::{formation_error, from_leader_frame, outside_distance, Point};
use crate::mission::{Frame, Mission, NavKind, Role, SafetyAction};
use crate::path::{leader_path, Path};
use crate::record::{
    account_links, heading_2dp, round4, DropReason, FollowerMetrics, FollowerSeries, FrameMetrics,
    LinkEvent, LinkEventKind, LostCount, Report, SafetySummary, Sample, Summary, VehicleFaults,
};
use crate::topics::ModeName;
use crate::waypoint::WaypointTracker;

/// Above this many followers (vehicles, for the trajectory) a run's plots draw the fleet,
/// not each one: its errors as the median and worst at each instant, its tracks without
/// their desired ones. Their series are then not kept.
pub const MAX_NAMED: usize = 10;

/// The fleet's errors at each instant, for a run of more than [`MAX_NAMED`] followers:
/// the median and the worst (largest in magnitude, with its sign) of `ex` and of `ey`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FleetErrors {
    pub followers: usize,
    pub t_s: Vec<f64>,
    pub ex_median: Vec<f64>,
    pub ex_worst: Vec<f64>,
    pub ey_median: Vec<f64>,
    pub ey_worst: Vec<f64>,
}

/// The median and the worst (largest in magnitude, keeping its sign) of the finite
/// values of `at` (sorted in place); NaN for none.
pub fn median_and_worst(at: &mut Vec<f64>) -> (f64, f64) {
    at.retain(|x| x.is_finite());
    at.sort_by(f64::total_cmp);
    (
        at.get(at.len() / 2).copied().unwrap_or(f64::NAN),
        at.iter()
            .copied()
            .max_by(|a, b| a.abs().total_cmp(&b.abs()))
            .unwrap_or(f64::NAN),
    )
}

/// Where else a run's record goes as it is analysed (`run.mcap`): each tick's samples
/// with every follower's error and slot in its top leader's frame (`None` for a
/// leader), exactly as `trace.csv` has them, then the run's events.
pub trait TickSink {
    fn tick(
        &mut self,
        t_s: f64,
        row: &[Sample],
        errors: &[Option<(f64, f64)>],
        slots: &[Option<Point>],
    ) -> std::io::Result<()>;
    /// Events as a real-time run's record hears them, before `finish` has them all (in
    /// the order heard, `Sent` left out): a sink may write them now, so that a record
    /// cut off by a kill has them too. By default they wait for `finish`.
    fn events(&mut self, _events: &[LinkEvent]) -> std::io::Result<()> {
        Ok(())
    }
    fn finish(&mut self, events: &[LinkEvent]) -> std::io::Result<()>;
}

/// How a top leader's true frame is taken from its true track.
enum FrameState {
    Path { path: Path, s: f64 },
    Heading,
    Paper(WaypointTracker),
}

impl FrameState {
    fn angle(&mut self, s: &Sample) -> f64 {
        match self {
            FrameState::Path { path, s: along } => {
                // The planned path's tangent at its progress (the bearing to a waypoint
                // its arcs pass wide of would never switch).
                *along = path.project(s.pos, *along, 30.0).0;
                path.at(*along).course
            }
            FrameState::Heading => s.heading,
            FrameState::Paper(tr) => {
                tr.update(s.pos);
                tr.course(s.pos)
            }
        }
    }
}

/// One definition of a follower's slot: its errors' sums after `settle_s`, every error
/// then (for the max and p95), and the last one.
#[derive(Default)]
struct Acc {
    sx: f64,
    sy: f64,
    errs: Vec<f64>,
    last: Option<(f64, f64)>,
}

impl Acc {
    fn push(&mut self, settled: bool, ex: f64, ey: f64) {
        if settled {
            self.sx += ex * ex;
            self.sy += ey * ey;
            self.errs.push(ex.hypot(ey));
        }
        self.last = Some((ex, ey));
    }

    /// RMS (per axis and of the distance), max, nearest-rank p95 and final error over
    /// the ticks at or after `settle_s`; the final one is the last tick's.
    fn metrics(mut self) -> FrameMetrics {
        let c = self.errs.len().max(1) as f64;
        self.errs.sort_by(f64::total_cmp);
        let errs = &self.errs;
        let p95 = if errs.is_empty() {
            0.0
        } else {
            // Nearest-rank percentile.
            errs[((0.95 * errs.len() as f64).ceil() as usize).clamp(1, errs.len()) - 1]
        };
        FrameMetrics {
            rms_ex_m: round4((self.sx / c).sqrt()),
            rms_ey_m: round4((self.sy / c).sqrt()),
            rms_error_m: round4(((self.sx + self.sy) / c).sqrt()),
            max_error_m: round4(errs.last().copied().unwrap_or(0.0)),
            p95_error_m: round4(p95),
            final_error_m: round4(self.last.map_or(0.0, |(x, y)| x.hypot(y))),
        }
    }
}

struct Follower {
    vehicle: usize,
    leader: usize,
    top: usize,
    offset: (f64, f64),
    paper: Acc,
    heading: Acc,
    /// Its errors as it believed them (with navigation error only).
    belief: Option<Acc>,
    /// With depth: the depth its slot is at, and the squares' sum, count and largest
    /// error after `settle_s`.
    depth: Option<(f64, f64, u64, f64)>,
    /// Kept for the plots of a run of at most [`MAX_NAMED`] followers.
    series: Option<FollowerSeries>,
    lost: LostCount,
    was_lost: bool,
    expired: u64,
    was_expired: bool,
}

/// The analysis of one run, fed a tick at a time (see the module's description).
pub struct Analysis<'a> {
    mission: &'a Mission,
    n: usize,
    ticks: usize,
    settle_s: f64,
    frames: Vec<Option<FrameState>>,
    /// The top leaders' frame angles at the current tick.
    angle: Vec<f64>,
    followers: Vec<Follower>,
    fleet: Option<FleetErrors>,
    scratch: Vec<f64>,
    /// This tick's errors in the top leader's frame, per vehicle (kept: every tick).
    errors: Vec<Option<(f64, f64)>>,
    /// The closest two so far: distance, the pair and the tick.
    best: Option<(f64, usize, usize, usize)>,
    fence_outside_s: f64,
    fence_max_outside_m: f64,
    on_end: ModeName,
    /// Per vehicle: the last tick whose autopilot was not in `on_end`.
    off_end: Vec<Option<usize>>,
    stale: Vec<u64>,
    rejected: Vec<u64>,
    tracks: Vec<Vec<(f64, f64)>>,
    trace: Option<Box<dyn Write + 'a>>,
    /// A trace row being written.
    line: Vec<u8>,
    sink: Option<Box<dyn TickSink + 'a>>,
    /// This tick's slots in the top leader's frame, per vehicle (kept for the sink).
    slots: Vec<Option<Point>>,
    /// Per vehicle whose navigation is not perfect: its errors against the truth; and
    /// per vehicle whose agent fuses ranges, its estimate's.
    nav: Vec<Option<NavAcc>>,
    est: Vec<Option<NavAcc>>,
    /// Per vehicle, the top leader whose navigation is its frame
    /// (`Mission::formation_frame`).
    est_frame: Vec<Option<usize>>,
    /// Some vehicle flies below the surface (`Mission::has_depth`).
    has_depth: bool,
}

/// A navigation's errors against the truth, accumulated (every sample with a belief).
#[derive(Debug, Default)]
struct NavAcc {
    sum_sq: f64,
    max: f64,
    last: f64,
    n: u64,
    within: u64,
    /// Every stated standard deviation, for their median (f32: the mm is plenty).
    sds: Vec<f32>,
}

impl NavAcc {
    fn push(&mut self, truth: Point, b: &crate::record::Belief) {
        let e = truth.distance(b.pos);
        self.sum_sq += e * e;
        self.max = self.max.max(e);
        self.last = e;
        self.n += 1;
        self.within += u64::from(e <= crate::record::RADIUS_95_SD * b.sd_m);
        self.sds.push(b.sd_m as f32);
    }

    fn metrics(mut self) -> crate::record::NavigationMetrics {
        let n = self.n.max(1) as f64;
        self.sds.sort_by(f32::total_cmp);
        let median = match self.sds.len() {
            0 => 0.0,
            l if l % 2 == 1 => self.sds[l / 2] as f64,
            l => 0.5 * (self.sds[l / 2 - 1] as f64 + self.sds[l / 2] as f64),
        };
        crate::record::NavigationMetrics {
            rms_error_m: round4((self.sum_sq / n).sqrt()),
            max_error_m: round4(self.max),
            final_error_m: round4(self.last),
            within_95_fraction: round4(self.within as f64 / n),
            median_sd_m: round4(median),
            ..Default::default()
        }
    }
}

impl<'a> Analysis<'a> {
    /// The analysis of a run of `mission`; with `trace`, `trace.csv` goes there as the
    /// ticks come (its header at once).
    pub fn new(mission: &'a Mission, trace: Option<Box<dyn Write + 'a>>) -> std::io::Result<Self> {
        let n = mission.vehicles.len();
        let frames = mission
            .vehicles
            .iter()
            .enumerate()
            .map(|(i, v)| match &v.role {
                Role::Leader(spec) => Some(match spec.frame {
                    Frame::Path => FrameState::Path {
                        path: leader_path(mission, i).expect("a leader"),
                        s: 0.0,
                    },
                    Frame::Heading => FrameState::Heading,
                    Frame::Paper => FrameState::Paper(WaypointTracker::new(spec, v.start.pos)),
                }),
                Role::Follower(_) => None,
            })
            .collect();
        let count = mission
            .vehicles
            .iter()
            .filter(|v| matches!(v.role, Role::Follower(_)))
            .count();
        let named = count <= MAX_NAMED;
        let beliefs = mission
            .vehicles
            .iter()
            .any(|v| v.navigation.kind != NavKind::Perfect);
        let mut followers = Vec::new();
        for (i, v) in mission.vehicles.iter().enumerate() {
            let Role::Follower(f) = &v.role else { continue };
            followers.push(Follower {
                vehicle: i,
                leader: f.leader_index,
                top: mission.top_leader(i),
                offset: f.offset,
                paper: Acc::default(),
                heading: Acc::default(),
                belief: beliefs.then(Acc::default),
                depth: mission.has_depth().then(|| (mission.depth(i), 0.0, 0, 0.0)),
                series: named.then(|| FollowerSeries {
                    vehicle: i,
                    ..Default::default()
                }),
                lost: LostCount::default(),
                was_lost: false,
                expired: 0,
                was_expired: false,
            });
        }
        let nav: Vec<Option<NavAcc>> = mission
            .vehicles
            .iter()
            .map(|v| (v.navigation.kind != NavKind::Perfect).then(NavAcc::default))
            .collect();
        let est: Vec<Option<NavAcc>> = (0..n)
            .map(|i| mission.fuses_ranges(i).then(NavAcc::default))
            .collect();
        let mut trace = trace;
        if let Some(w) = trace.as_mut() {
            w.write_all(b"t_s,id,e_m,n_m,heading_deg,speed_mps,ex_m,ey_m,estimate_age_s")?;
            // A mission at the surface with perfect navigation throughout keeps the
            // paper's columns.
            let depth = mission.has_depth();
            if depth {
                w.write_all(b",depth_m")?;
            }
            if nav.iter().any(Option::is_some) {
                w.write_all(if depth {
                    b",nav_e_m,nav_n_m,nav_depth_m,nav_sd_m".as_slice()
                } else {
                    b",nav_e_m,nav_n_m,nav_sd_m".as_slice()
                })?;
            }
            if est.iter().any(Option::is_some) {
                w.write_all(b",est_e_m,est_n_m,est_sd_m")?;
            }
            w.write_all(b"\n")?;
        }
        Ok(Analysis {
            mission,
            n,
            ticks: 0,
            settle_s: mission.metrics.settle_s,
            frames,
            angle: vec![0.0; n],
            followers,
            fleet: (!named).then(|| FleetErrors {
                followers: count,
                ..Default::default()
            }),
            scratch: Vec::with_capacity(count),
            errors: vec![None; n],
            best: None,
            fence_outside_s: 0.0,
            fence_max_outside_m: 0.0,
            on_end: match mission.safety.on_end {
                SafetyAction::Stop => ModeName::Stop,
                _ => ModeName::Hold,
            },
            off_end: vec![None; n],
            stale: vec![0; n],
            rejected: vec![0; n],
            // A position per control tick: reserved at once, never grown by copying.
            tracks: (0..n)
                .map(|_| Vec::with_capacity(mission.control_ticks() as usize + 1))
                .collect(),
            trace,
            line: Vec::with_capacity(128),
            sink: None,
            slots: vec![None; n],
            nav,
            est,
            est_frame: (0..n).map(|i| mission.formation_frame(i)).collect(),
            has_depth: mission.has_depth(),
        })
    }

    /// This analysis, handing each tick (and at the end the events) to `sink` too.
    pub fn with_sink(mut self, sink: Box<dyn TickSink + 'a>) -> Self {
        self.sink = Some(sink);
        self
    }

    /// The next tick's samples, one per vehicle in mission order.
    pub fn push(&mut self, row: &[Sample]) -> std::io::Result<()> {
        assert_eq!(row.len(), self.n, "a sample per vehicle");
        let m = self.mission;
        let k = self.ticks;
        let t = m.tick_time(k as u64);
        let settled = t + 1e-9 >= self.settle_s;
        let desired = self.n <= MAX_NAMED;
        let slots = self.sink.is_some();
        for (i, f) in self.frames.iter_mut().enumerate() {
            if let Some(f) = f {
                self.angle[i] = f.angle(&row[i]);
            }
        }
        for f in &mut self.followers {
            let th = self.angle[f.top];
            let l = &row[f.leader];
            let me = &row[f.vehicle];
            let (hx, hy) = formation_error(l.pos, l.heading, f.offset, me.pos);
            f.heading.push(settled, hx, hy);
            let (ex, ey) = formation_error(l.pos, th, f.offset, me.pos);
            f.paper.push(settled, ex, ey);
            self.errors[f.vehicle] = Some((ex, ey));
            if let (Some(acc), Some((bx, by))) = (f.belief.as_mut(), me.believed_error) {
                acc.push(settled, bx, by);
            }
            if let (Some((slot, sum2, count, worst)), true) = (f.depth.as_mut(), settled) {
                let e = me.depth_m - *slot;
                *sum2 += e * e;
                *count += 1;
                *worst = worst.max(e.abs());
            }
            if slots {
                self.slots[f.vehicle] = Some(from_leader_frame(l.pos, th, f.offset.0, f.offset.1));
            }
            if let Some(s) = f.series.as_mut() {
                s.t_s.push(t);
                s.ex.push(ex);
                s.ey.push(ey);
                if desired {
                    s.desired
                        .push(from_leader_frame(l.pos, th, f.offset.0, f.offset.1));
                }
            }
            if me.lost {
                f.lost.seconds += m.sim.control_period_s;
                f.lost.episodes += u64::from(!f.was_lost);
            }
            f.expired += u64::from(me.setpoint_expired && !f.was_expired);
            (f.was_lost, f.was_expired) = (me.lost, me.setpoint_expired);
        }
        if let Some(fleet) = self.fleet.as_mut() {
            fleet.t_s.push(t);
            for axis in 0..2 {
                self.scratch.clear();
                self.scratch.extend(
                    self.followers
                        .iter()
                        .filter_map(|f| self.errors[f.vehicle])
                        .map(|(x, y)| if axis == 0 { x } else { y }),
                );
                let (md, w) = median_and_worst(&mut self.scratch);
                if axis == 0 {
                    fleet.ex_median.push(md);
                    fleet.ex_worst.push(w);
                } else {
                    fleet.ey_median.push(md);
                    fleet.ey_worst.push(w);
                }
            }
        }
        // Safety: the closest two, the fence; faults; the tracks.
        let fence = m.safety.geofence.as_deref();
        for a in 0..self.n {
            let pa = row[a].pos;
            for (b, sb) in row.iter().enumerate().skip(a + 1) {
                // Only a pair that may be the closest needs its distance.
                if self.best.is_some_and(|(bd, ..)| !pa.within(sb.pos, bd)) {
                    continue;
                }
                // In 3-D: the horizontal distance is never more.
                let (h, dz) = (pa.distance(sb.pos), row[a].depth_m - sb.depth_m);
                let d = if dz == 0.0 { h } else { h.hypot(dz) };
                if self.best.is_none_or(|(bd, ..)| d < bd) {
                    self.best = Some((d, a, b, k));
                }
            }
            if let Some(poly) = fence {
                let out_m = outside_distance(poly, pa);
                if out_m > 0.0 {
                    self.fence_outside_s += m.sim.control_period_s;
                    self.fence_max_outside_m = self.fence_max_outside_m.max(out_m);
                }
            }
            let s = &row[a];
            if s.autopilot != Some(self.on_end) {
                self.off_end[a] = Some(k);
            }
            self.stale[a] += u64::from(s.nav_stale);
            self.rejected[a] = self.rejected[a].max(s.rejected_states);
            self.tracks[a].push((s.pos.e, s.pos.n));
            if let (Some(acc), Some(b)) = (self.nav[a].as_mut(), s.belief.as_ref()) {
                acc.push(s.pos, b);
                // Judged only beside a truth, as the navigation is; in a fleet without
                // an anchor, in the formation's frame (`Mission::formation_frame`):
                // the truth moved by the top leader's navigation error.
                let truth = match self.est_frame[a] {
                    Some(top) => row[top].belief.as_ref().map(|tb| {
                        let t = &row[top].pos;
                        Point::new(s.pos.e + tb.pos.e - t.e, s.pos.n + tb.pos.n - t.n)
                    }),
                    None => Some(s.pos),
                };
                if let (Some(acc), Some(e), Some(truth)) =
                    (self.est[a].as_mut(), s.estimate.as_ref(), truth)
                {
                    acc.push(truth, e);
                }
            }
        }
        let beliefs = self.nav.iter().any(Option::is_some);
        let estimates = self.est.iter().any(Option::is_some);
        let depth = self.has_depth;
        if let Some(w) = self.trace.as_mut() {
            let b = &mut self.line;
            for (i, v) in m.vehicles.iter().enumerate() {
                let s = &row[i];
                b.clear();
                push_fixed(b, t, 3);
                b.push(b',');
                b.extend_from_slice(v.id.as_bytes());
                for (x, decimals) in [
                    (s.pos.e, 3),
                    (s.pos.n, 3),
                    (heading_2dp(s.heading), 2),
                    (s.speed_mps, 3),
                ] {
                    b.push(b',');
                    push_fixed(b, x, decimals);
                }
                b.push(b',');
                match self.errors[i] {
                    Some((ex, ey)) => {
                        push_fixed(b, ex, 3);
                        b.push(b',');
                        push_fixed(b, ey, 3);
                        b.push(b',');
                        if let Some(a) = s.estimate_age_s {
                            push_fixed(b, a, 3);
                        }
                    }
                    _ => b.extend_from_slice(b",,"),
                }
                if depth {
                    b.push(b',');
                    push_fixed(b, s.depth_m, 3);
                }
                if beliefs {
                    match &s.belief {
                        Some(n) => {
                            for (x, decimals) in [(n.pos.e, 3), (n.pos.n, 3)] {
                                b.push(b',');
                                push_fixed(b, x, decimals);
                            }
                            if depth {
                                b.push(b',');
                                push_fixed(b, n.depth_m, 3);
                            }
                            b.push(b',');
                            push_fixed(b, n.sd_m, 3);
                        }
                        None if depth => b.extend_from_slice(b",,,,"),
                        None => b.extend_from_slice(b",,,"),
                    }
                }
                if estimates {
                    match &s.estimate {
                        Some(e) => {
                            for x in [e.pos.e, e.pos.n, e.sd_m] {
                                b.push(b',');
                                push_fixed(b, x, 3);
                            }
                        }
                        None => b.extend_from_slice(b",,,"),
                    }
                }
                b.push(b'\n');
                w.write_all(b)?;
            }
        }
        if let Some(sink) = self.sink.as_mut() {
            sink.tick(t, row, &self.errors, &self.slots)?;
        }
        self.ticks += 1;
        Ok(())
    }

    /// Events heard so far, for the sink (see [`TickSink::events`]).
    pub fn events(&mut self, events: &[LinkEvent]) -> std::io::Result<()> {
        match self.sink.as_mut() {
            Some(sink) => sink.events(events),
            None => Ok(()),
        }
    }

    /// Puts the trace so far into its file.
    pub fn flush(&mut self) -> std::io::Result<()> {
        match self.trace.as_mut() {
            Some(w) => w.flush(),
            None => Ok(()),
        }
    }

    /// The run's report, with its frame events (any order: they are only counted);
    /// the trace is flushed.
    pub fn finish(mut self, events: &[LinkEvent]) -> std::io::Result<Report> {
        if let Some(w) = self.trace.as_mut() {
            w.flush()?;
        }
        if let Some(sink) = self.sink.as_mut() {
            sink.finish(events)?;
        }
        let m = self.mission;
        let cp = m.sim.control_period_s;
        let mut followers = BTreeMap::new();
        let mut series = Vec::new();
        let mut safety = SafetySummary::default();
        for f in self.followers {
            let v = &m.vehicles[f.vehicle];
            let leader = m.vehicles[f.leader].id.clone();
            let paper = f.paper.metrics();
            followers.insert(
                v.id.clone(),
                FollowerMetrics {
                    leader,
                    rms_ex_m: paper.rms_ex_m,
                    rms_ey_m: paper.rms_ey_m,
                    rms_error_m: paper.rms_error_m,
                    max_error_m: paper.max_error_m,
                    p95_error_m: paper.p95_error_m,
                    final_error_m: paper.final_error_m,
                    heading_frame: f.heading.metrics(),
                    belief: f.belief.map(Acc::metrics),
                    depth: f
                        .depth
                        .map(|(_, sum2, count, worst)| crate::record::DepthMetrics {
                            rms_error_m: round4((sum2 / count.max(1) as f64).sqrt()),
                            max_error_m: round4(worst),
                        }),
                },
            );
            let mut lost = f.lost;
            lost.seconds = round4(lost.seconds);
            safety.lost.insert(v.id.clone(), lost);
            safety.expired_setpoints.insert(v.id.clone(), f.expired);
            series.extend(f.series);
        }
        if let Some((d, a, b, k)) = self.best {
            safety.min_distance_m = Some(round4(d));
            safety.min_distance_pair = Some([m.vehicles[a].id.clone(), m.vehicles[b].id.clone()]);
            safety.min_distance_t_s = Some(round4(m.tick_time(k as u64)));
        }
        safety.geofence_outside_s = round4(self.fence_outside_s);
        safety.geofence_max_outside_m = round4(self.fence_max_outside_m);
        let took = |i: usize| {
            events
                .iter()
                .filter(|e| matches!(e.kind, LinkEventKind::Abort(_)) && e.dst as usize == i)
                .map(|e| e.t_s)
                .min_by(f64::total_cmp)
        };
        safety.aborted_at_s = (0..self.n)
            .filter_map(took)
            .min_by(f64::total_cmp)
            .map(round4);
        if safety.aborted_at_s.is_some() {
            for (i, v) in m.vehicles.iter().enumerate() {
                // The first tick from which every sample to the end is in `on_end`, at
                // or after the vehicle took the abort.
                let since = took(i).and_then(|t0| {
                    let after_break = self.off_end[i].map_or(0, |b| b + 1);
                    let after_abort = (0..self.ticks)
                        .find(|&k| m.tick_time(k as u64) + 1e-9 >= t0)
                        .unwrap_or(self.ticks);
                    let first = after_break.max(after_abort);
                    (first < self.ticks).then(|| m.tick_time(first as u64))
                });
                safety.on_end_s.insert(v.id.clone(), since.map(round4));
            }
        }
        let mut faults: Vec<VehicleFaults> = (0..self.n)
            .map(|i| VehicleFaults {
                rejected_frames: DropReason::ALL
                    .iter()
                    .filter(|r| r.is_rejection())
                    .map(|r| (r.name(), 0))
                    .collect(),
                rejected_states: self.rejected[i],
                nav_stale_s: round4(self.stale[i] as f64 * cp),
            })
            .collect();
        for e in events {
            if let LinkEventKind::Drop(r) = e.kind {
                if let (true, Some(f)) = (r.is_rejection(), faults.get_mut(e.dst as usize)) {
                    *f.rejected_frames.entry(r.name()).or_default() += 1;
                }
            }
        }
        Ok(Report {
            summary: Summary {
                mission: m.name.clone(),
                seed: m.seed,
                duration_s: m.duration_s,
                followers,
                links: account_links(m, events),
                partial: false,
                restarts: BTreeMap::new(),
                runtime: None,
                safety,
                faults: m
                    .vehicles
                    .iter()
                    .map(|v| v.id.clone())
                    .zip(faults)
                    .collect(),
                navigation: m
                    .vehicles
                    .iter()
                    .zip(self.nav)
                    .zip(self.est)
                    .filter_map(|((v, acc), est)| {
                        // None without a truth to judge it by (a real trial's record).
                        let mut metrics = acc.filter(|a| a.n > 0)?.metrics();
                        if let Some(e) = est.filter(|a| a.n > 0).map(NavAcc::metrics) {
                            metrics.est_rms_error_m = Some(e.rms_error_m);
                            metrics.est_max_error_m = Some(e.max_error_m);
                            metrics.est_within_95_fraction = Some(e.within_95_fraction);
                            metrics.est_median_sd_m = Some(e.median_sd_m);
                        }
                        Some((v.id.clone(), metrics))
                    })
                    .collect(),
                ranges: crate::record::account_ranges(m, events),
            },
            series,
            fleet: self.fleet,
            tracks: self.tracks,
        })
    }
}
