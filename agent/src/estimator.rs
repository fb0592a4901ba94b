//! shoal's estimation: the water current from a vehicle's own navigation, and the
//! `mission` predictor, a Kalman filter on the top leader's progress along its planned
//! path fed by every state heard from the formation.
//!
//! Every vehicle knows the mission: the top leader's plan (so its path, arcs included,
//! [`shoal_core::path::leader_path`]) and every offset down every chain, so the slot of
//! any vehicle `j` at the top leader's progress `s` is known:
//! `N_j(s) = P(s) + d n(s) + R(phi(s)) O_j`, where `P` is the path, `n` its starboard
//! normal, `d` the formation's offset across it, `O_j` the chain's offsets added up and
//! `phi` the formation frame: the path's tangent, turned by the crab angle that the
//! current asks of a vehicle holding that course. A state from `j` at `p_j` is then a
//! measurement of `s`; the filter's state is `s` and a bias `b` on the progress rate
//! `u cos(crab) + c . T(s) + b` (the leader's speed through the water and the current
//! along the path). The current is the world's secret: each vehicle estimates it from
//! its own navigation (ground track minus its way through the water).

use nalgebra::{Matrix2, RowVector2, Vector2};
use std::cell::Cell;
use std::sync::{Arc, Mutex, Weak};

use shoal_core::geometry::Point;
use shoal_core::mission::{Mission, Role};
use shoal_core::path::{leader_path, Path};
use shoal_core::state::{Nav, SharedState};

/// How fast the current estimate follows its measurements (s).
const CURRENT_TAU_S: f64 = 30.0;

/// The water current seen from a vehicle's own navigation: the ground velocity from
/// consecutive positions minus its way through the water (heading and speed), low-pass
/// filtered.
#[derive(Debug, Clone, PartialEq)]
pub struct CurrentEstimate {
    /// The last navigation, with the sine and cosine of its heading (each is taken
    /// once: the next update needs them again).
    last: Option<(Nav, (f64, f64))>,
    /// (m/s east, m/s north).
    pub c: (f64, f64),
}

impl Default for CurrentEstimate {
    fn default() -> Self {
        Self {
            last: None,
            c: (0.0, 0.0),
        }
    }
}

impl CurrentEstimate {
    pub fn update(&mut self, nav: &Nav) {
        let mut sc1 = None;
        if let Some((l, (s0, c0))) = self.last {
            let dt = nav.t_s - l.t_s;
            if dt > 1e-6 && dt < 5.0 {
                let (s1, c1) = *sc1.get_or_insert_with(|| nav.heading.sin_cos());
                let u = 0.5 * (l.speed_mps + nav.speed_mps);
                let w = (0.5 * u * (s0 + s1), 0.5 * u * (c0 + c1));
                let g = ((nav.pos.e - l.pos.e) / dt, (nav.pos.n - l.pos.n) / dt);
                let a = (dt / CURRENT_TAU_S).min(1.0);
                self.c.0 += a * (g.0 - w.0 - self.c.0);
                self.c.1 += a * (g.1 - w.1 - self.c.1);
            }
        }
        if self.last.is_none_or(|(l, _)| nav.t_s > l.t_s) {
            self.last = Some((*nav, sc1.unwrap_or_else(|| nav.heading.sin_cos())));
        }
    }

    /// Along and across (to starboard) compass `course`.
    pub fn along_across(&self, course: f64) -> (f64, f64) {
        let (s, c) = course.sin_cos();
        (self.c.0 * s + self.c.1 * c, self.c.0 * c - self.c.1 * s)
    }

    /// The heading that makes good `course` at `speed` through the water: turned into
    /// the current by the crab angle (none when the current is too strong to hold it).
    pub fn crab_heading(&self, course: f64, speed: f64) -> f64 {
        let (_, across) = self.along_across(course);
        if speed <= 1e-6 || across.abs() >= speed {
            return course;
        }
        course - (across / speed).asin()
    }
}

/// One vehicle's estimate of where a moving point of the formation is: position, the
/// frame angle there, its ground velocity, and the progress rate it comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotEstimate {
    pub pos: Point,
    pub frame_angle: f64,
    pub vel: (f64, f64),
    /// The formation's speed along the path (m/s).
    pub speed_mps: f64,
}

/// A follower steering by this estimator is lost (and takes `safety.on_lost`) once the
/// standard deviation of its leader's progress passes this (m): with the process noise
/// below, after about 250 s without a state from anyone of its formation.
pub const LOST_SD_M: f64 = 25.0;

/// Measurement noise of a position heard (m): the top leader is on its path; a
/// follower may be well off its slot, and every follower that lags pulls the estimate
/// back, so the followers of a large formation must not outweigh its leader: their
/// states count for little, and only when the innovation is within `GATE` deviations.
const SIGMA_LEADER_M: f64 = 1.0;
const SIGMA_FOLLOWER_M: f64 = 25.0;
const GATE: f64 = 3.0;
/// Process noise: how fast the progress-rate bias may wander (m^2/s^3).
const Q_RATE: f64 = 1e-4;
/// The formation's offset across the path follows the top leader's states by this much.
const CROSS_GAIN: f64 = 0.3;

/// Sampling step of the formation's slot curves along the top leader's path (m).
const SHAPE_STEP_M: f64 = 1.0;
/// A slot's heading is the direction of the chord of its curve over this much either
/// side (m): the curve of a slot deep in a chain bends sharply where the path's
/// curvature changes, which no vehicle follows exactly.
const HEADING_CHORD_M: f64 = 25.0;
/// How far past the end of the path the curves are sampled (m); beyond, where the path
/// is the final leg's straight line on, every curve goes on along it (a leader holds
/// its final course, so its followers must too).
const SHAPE_MARGIN_M: f64 = 500.0;

/// The formation's shape along its top leader's path, in still water and on the path
/// (`d = 0`): for every vehicle `j` of the formation and every progress `s` (sampled
/// every [`SHAPE_STEP_M`]), where its slot is and how it heads. Down a chain each slot
/// is its offset in its leader's heading frame, as the formation's metric and an
/// observer define it, and that heading is where the leader's own slot moves (the
/// chord of its curve): a slot abreast and behind swings out as its leader enters a
/// turn, and one deeper swings with it. The effect of a current (each vehicle crabbed
/// into it, turning every offset after it) is linear in the current and kept as two
/// more curves, so a slot under any current estimate costs one lookup. Built once per
/// mission and shared (the estimators of every follower of `shoal sim` use one).
struct Shape {
    top: usize,
    /// Per vehicle (`None`: not of this formation): `[e, n, cos h, sin h, Ae, An, Be,
    /// Bn]` at `s = i * SHAPE_STEP_M`.
    curves: Vec<Option<Vec<[f64; 8]>>>,
    /// The east and north components of the path's course past its samples.
    tail: (f64, f64),
}

impl std::fmt::Debug for Shape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Shape")
            .field("top", &self.top)
            .field(
                "vehicles",
                &self.curves.iter().filter(|c| c.is_some()).count(),
            )
            .finish()
    }
}

impl Shape {
    fn new(mission: &Mission, top: usize, path: &Path) -> Shape {
        let n = ((path.end_s() + SHAPE_MARGIN_M) / SHAPE_STEP_M).ceil() as usize + 1;
        let mut curves: Vec<Option<Vec<[f64; 8]>>> = vec![None; mission.vehicles.len()];
        curves[top] = Some(
            (0..n)
                .map(|i| {
                    let pp = path.at(i as f64 * SHAPE_STEP_M);
                    let (sn, cs) = pp.course.sin_cos();
                    [pp.pos.e, pp.pos.n, cs, sn, 0.0, 0.0, 0.0, 0.0]
                })
                .collect(),
        );
        // Leaders before followers: each vehicle's curve from its leader's.
        let mut left: Vec<usize> = (0..mission.vehicles.len())
            .filter(|&j| j != top && mission.top_leader(j) == top)
            .collect();
        while !left.is_empty() {
            let before = left.len();
            left.retain(|&j| {
                let Role::Follower(f) = &mission.vehicles[j].role else {
                    return false;
                };
                let Some(lc) = curves[f.leader_index].as_ref() else {
                    return true;
                };
                let (x, y) = f.offset;
                let mut c: Vec<[f64; 8]> = lc
                    .iter()
                    .map(|l| {
                        let (cs, sn) = (l[2], l[3]);
                        // The offset in the leader's frame, and its turn (d/dh).
                        let d = (x * sn + y * cs, x * cs - y * sn);
                        let jd = (d.1, -d.0);
                        [
                            l[0] + d.0,
                            l[1] + d.1,
                            cs,
                            sn,
                            l[4] + cs * jd.0,
                            l[5] + cs * jd.1,
                            l[6] + sn * jd.0,
                            l[7] + sn * jd.1,
                        ]
                    })
                    .collect();
                // Its heading: the chord of its own curve over `HEADING_CHORD_M` of its
                // own way either side (its leader's where the curve holds still: past
                // the path's end, or before its start).
                let pos: Vec<(f64, f64)> = c.iter().map(|q| (q[0], q[1])).collect();
                let mut way = Vec::with_capacity(n);
                let mut acc = 0.0;
                for i in 0..n {
                    if i > 0 {
                        acc += (pos[i].0 - pos[i - 1].0).hypot(pos[i].1 - pos[i - 1].1);
                    }
                    way.push(acc);
                }
                let (mut a, mut b) = (0, 0);
                for (i, q) in c.iter_mut().enumerate() {
                    while way[i] - way[a] > HEADING_CHORD_M {
                        a += 1;
                    }
                    b = b.max(i);
                    while b + 1 < n && way[b] - way[i] < HEADING_CHORD_M {
                        b += 1;
                    }
                    let (de, dn) = (pos[b].0 - pos[a].0, pos[b].1 - pos[a].1);
                    let len = de.hypot(dn);
                    if len > 1e-6 {
                        (q[2], q[3]) = (dn / len, de / len);
                    }
                }
                curves[j] = Some(c);
                false
            });
            assert!(
                left.len() < before,
                "a chain that does not end at its top leader"
            );
        }
        let tail = path.at((n - 1) as f64 * SHAPE_STEP_M).course.sin_cos();
        Shape { top, curves, tail }
    }

    /// The shape's point of vehicle `j` at progress `s` (linear between samples,
    /// clamped to the curve's start, and past its end on along the path's course).
    fn at(&self, j: usize, s: f64) -> [f64; 8] {
        let c = self.curves[j].as_ref().expect("a vehicle of the formation");
        let end = (c.len() - 1) as f64 * SHAPE_STEP_M;
        if s > end {
            let mut q = c[c.len() - 1];
            q[0] += (s - end) * self.tail.0;
            q[1] += (s - end) * self.tail.1;
            return q;
        }
        let x = (s / SHAPE_STEP_M).clamp(0.0, (c.len() - 1) as f64);
        let i = (x as usize).min(c.len() - 2);
        let f = x - i as f64;
        let (a, b) = (&c[i], &c[i + 1]);
        std::array::from_fn(|k| a[k] + f * (b[k] - a[k]))
    }

    /// The shape of mission `mission`'s formation under `top`, built once and shared
    /// while anyone holds it.
    fn shared(mission: &Mission, top: usize, path: &Path) -> Arc<Shape> {
        type Memo = Vec<(Mission, Weak<Shape>)>;
        static MEMO: Mutex<Memo> = Mutex::new(Vec::new());
        let mut memo = MEMO.lock().unwrap_or_else(|e| e.into_inner());
        memo.retain(|(_, w)| w.strong_count() > 0);
        if let Some(s) = memo
            .iter()
            .filter(|(m, _)| m == mission)
            .filter_map(|(_, w)| w.upgrade())
            .find(|s| s.top == top)
        {
            return s;
        }
        let s = Arc::new(Shape::new(mission, top, path));
        memo.push((mission.clone(), Arc::downgrade(&s)));
        s
    }
}

#[derive(Debug, Clone)]
pub struct MissionEstimator {
    path: Path,
    top: usize,
    /// The formation's shape along the path.
    shape: Arc<Shape>,
    /// The top leader's mission speed.
    speed: f64,
    /// `(s, b)` at time `t`, and its covariance.
    x: Vector2<f64>,
    p: Matrix2<f64>,
    t: f64,
    /// The formation's offset across the path, to starboard (m).
    d: f64,
    /// The time of the newest state fused.
    pub last_fix_s: Option<f64>,
    /// The path at the progress last asked for, and at the two either side of it that
    /// a slot's velocity takes (every slot asked for at a step shares them).
    here: Cell<[Option<PathAt>; 3]>,
}

/// The path at progress `s` under current `c`, as the slots need it: the sine and
/// cosine of its course and the formation's speed through the water there.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PathAt {
    s: f64,
    c: (f64, f64),
    sn: f64,
    cs: f64,
    u: f64,
}

impl MissionEstimator {
    /// The estimator of vehicle `me` (a follower) at the start of the mission: its top
    /// leader at its start, at its mission speed.
    pub fn new(mission: &Mission, me: usize) -> MissionEstimator {
        let top = mission.top_leader(me);
        let path = leader_path(mission, top).expect("a top leader has a path");
        let speed = match &mission.vehicles[top].role {
            Role::Leader(l) => l.speed_mps,
            Role::Follower(_) => unreachable!("top_leader returns a leader"),
        };
        let shape = Shape::shared(mission, top, &path);
        MissionEstimator {
            path,
            top,
            shape,
            speed,
            x: Vector2::new(0.0, 0.0),
            p: Matrix2::new(25.0, 0.0, 0.0, 0.04),
            t: 0.0,
            d: 0.0,
            last_fix_s: None,
            here: Cell::new([None; 3]),
        }
    }

    /// The estimator of a follower restarted mid-mission at `now`, before any state:
    /// the top leader where its plan says it would be at its mission speed, with an
    /// uncertainty that covers most of a lost leg (the first fix corrects it).
    pub fn resumed(mission: &Mission, me: usize, now: f64) -> MissionEstimator {
        let mut e = Self::new(mission, me);
        e.x = Vector2::new(e.speed * now.max(0.0), 0.0);
        e.p = Matrix2::new(200.0f64.powi(2), 0.0, 0.0, 0.04);
        e.t = now;
        e
    }

    /// The time the filter has been run on to.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// The progress along the path (m) and its standard deviation.
    pub fn progress(&self) -> (f64, f64) {
        (self.x[0], self.p[(0, 0)].max(0.0).sqrt())
    }

    /// What a slot needs of the path at `s` (see [`PathAt`]), kept for the progress
    /// of the step: every slot asked for at it shares one.
    fn path_at(&self, s: f64, current: &CurrentEstimate) -> PathAt {
        self.path_at_kept(0, s, current)
    }

    /// [`MissionEstimator::path_at`], kept in place `k` of three.
    fn path_at_kept(&self, k: usize, s: f64, current: &CurrentEstimate) -> PathAt {
        let mut here = self.here.get();
        if let Some(pa) = here[k].filter(|pa| pa.s == s && pa.c == current.c) {
            return pa;
        }
        let pa = self.path_at_once(s, current);
        here[k] = Some(pa);
        self.here.set(here);
        pa
    }

    fn path_at_once(&self, s: f64, current: &CurrentEstimate) -> PathAt {
        let (course, factor) = self.path.course_and_speed(s);
        let (sn, cs) = course.sin_cos();
        PathAt {
            s,
            c: current.c,
            sn,
            cs,
            u: self.speed * factor,
        }
    }

    /// The progress rate at `s` without the bias: the speed along the path of a vehicle
    /// holding it through the current.
    fn nominal_rate(&self, s: f64, current: &CurrentEstimate) -> f64 {
        let pa = self.path_at(s, current);
        let (c, u) = (current.c, pa.u);
        let (along, across) = (c.0 * pa.sn + c.1 * pa.cs, c.0 * pa.cs - c.1 * pa.sn);
        let cross = (across / u).clamp(-1.0, 1.0);
        (u * (1.0 - cross * cross).sqrt() + along).max(0.0)
    }

    /// The slot of vehicle `j` when the top leader is at progress `s`, and its heading
    /// there: the formation's [`Shape`] moved `d` across the path and turned by the
    /// current (each vehicle heads into it by its crab angle, which turns the offsets
    /// of every vehicle after it).
    fn slot_at(&self, j: usize, s: f64, current: &CurrentEstimate) -> (Point, f64) {
        let q = self.shape.at(j, s);
        let pa = self.path_at(s, current);
        let u = pa.u.max(1e-3);
        let h = q[3].atan2(q[2]);
        (self.slot_pos(&q, &pa, current), current.crab_heading(h, u))
    }

    /// [`MissionEstimator::slot_at`]'s position alone, at a progress other than the
    /// step's (whose path is not kept).
    fn slot_pos_at(&self, j: usize, s: f64, current: &CurrentEstimate) -> Point {
        let pa = self.path_at_once(s, current);
        self.slot_pos(&self.shape.at(j, s), &pa, current)
    }

    /// [`MissionEstimator::slot_pos_at`] with the path kept in place `k` (see
    /// [`MissionEstimator::path_at_kept`]): for the progress either side of the step's.
    fn slot_pos_kept(&self, k: usize, j: usize, s: f64, current: &CurrentEstimate) -> Point {
        let pa = self.path_at_kept(k, s, current);
        self.slot_pos(&self.shape.at(j, s), &pa, current)
    }

    fn slot_pos(&self, q: &[f64; 8], pa: &PathAt, current: &CurrentEstimate) -> Point {
        let u = pa.u.max(1e-3);
        let (ce, cn) = (current.c.0 / u, current.c.1 / u);
        Point::new(
            q[0] + self.d * pa.cs - (ce * q[4] - cn * q[6]),
            q[1] - self.d * pa.sn - (ce * q[5] - cn * q[7]),
        )
    }

    /// Whether vehicle `j` is of this formation.
    pub fn has(&self, j: usize) -> bool {
        self.shape.curves.get(j).is_some_and(Option::is_some)
    }

    /// Where vehicle `j`'s slot is now (after [`MissionEstimator::predict`]) and was
    /// `age` seconds ago (along the path, at the progress rate now), and its velocity.
    pub fn slot_now_and_then(
        &self,
        j: usize,
        age: f64,
        current: &CurrentEstimate,
    ) -> (Point, Point, (f64, f64)) {
        let s = self.x[0];
        let rate = (self.nominal_rate(s, current) + self.x[1]).max(0.0);
        let (now, h) = self.slot_at(j, s, current);
        let then = self.slot_pos_at(j, s - rate * age, current);
        (now, then, (rate * h.sin(), rate * h.cos()))
    }

    /// Runs the filter on to `now`.
    pub fn predict(&mut self, now: f64, current: &CurrentEstimate) {
        let dt = now - self.t;
        if dt <= 0.0 {
            return;
        }
        let rate = self.nominal_rate(self.x[0], current) + self.x[1];
        self.x[0] += rate.max(0.0) * dt;
        let f = Matrix2::new(1.0, dt, 0.0, 1.0);
        let q = Q_RATE * Matrix2::new(dt.powi(3) / 3.0, dt.powi(2) / 2.0, dt.powi(2) / 2.0, dt);
        self.p = f * self.p * f.transpose() + q;
        self.t = now;
    }

    /// Fuses a state heard from vehicle `s.src` (the filter already run on to `now`):
    /// its position, less its slot in the formation, is where the top leader's path
    /// point was at its time of fix. States from outside the formation are ignored.
    /// Returns whether it was fused.
    pub fn fuse(&mut self, st: &SharedState, now: f64, current: &CurrentEstimate) -> bool {
        let j = st.src as usize;
        if !self.has(j) {
            return false;
        }
        let age = (now - st.t_fix_s).max(0.0);
        let rate = self.nominal_rate(self.x[0], current) + self.x[1];
        let sd = self.p[(0, 0)].max(0.0).sqrt();
        let window = 30.0 + 4.0 * sd;
        // Where along the path `j` was at its fix: fixed-point on the slot's rotation.
        let mut s = self.x[0] - rate * age;
        let mut cross = 0.0;
        for _ in 0..3 {
            // The path point that puts j's slot on j: p_j less the slot's place
            // relative to its path point.
            let pp = self.path.at(s).pos;
            let (slot, _) = self.slot_at(j, s, current);
            let q = Point::new(st.pos.e - (slot.e - pp.e), st.pos.n - (slot.n - pp.n));
            (s, cross) = self.path.project(q, s, window);
        }
        let z = s + rate * age;
        let sigma = if j == self.top {
            SIGMA_LEADER_M
        } else {
            SIGMA_FOLLOWER_M
        };
        let h = RowVector2::new(1.0, 0.0);
        let innovation = z - self.x[0];
        let s_var = (h * self.p * h.transpose())[(0, 0)] + sigma * sigma;
        if j != self.top && innovation.abs() > GATE * s_var.sqrt() {
            return false;
        }
        let k = self.p * h.transpose() / s_var;
        self.x += k * innovation;
        self.p = (Matrix2::identity() - k * h) * self.p;
        if j == self.top {
            self.d += CROSS_GAIN * (cross - self.d);
        }
        self.last_fix_s = Some(self.last_fix_s.map_or(st.t_fix_s, |t| t.max(st.t_fix_s)));
        true
    }

    /// Where vehicle `j`'s slot is now (after [`MissionEstimator::predict`]), with the
    /// frame there and its ground velocity.
    pub fn slot(&self, j: usize, current: &CurrentEstimate) -> SlotEstimate {
        let s = self.x[0];
        let rate = (self.nominal_rate(s, current) + self.x[1]).max(0.0);
        let h = 0.5;
        let (a, b) = (
            self.slot_pos_kept(1, j, s - h, current),
            self.slot_pos_kept(2, j, s + h, current),
        );
        let ds = if s - h < 0.0 { s + h } else { 2.0 * h };
        let (pos, frame_angle) = self.slot_at(j, s, current);
        SlotEstimate {
            pos,
            frame_angle,
            vel: ((b.e - a.e) / ds * rate, (b.n - a.n) / ds * rate),
            speed_mps: rate,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_core::geometry::wrap_pi;

    /// The crate's chain of three, its leader turning on formation arcs and both
    /// followers on the mission estimator.
    fn mission() -> Mission {
        let text = crate::fixtures::CHAIN_3
            .replace("duration_s = 100.0", "duration_s = 600.0")
            .replace(
                "turns = \"waypoint\"\nframe = \"paper\"",
                "turns = \"formation\"",
            )
            .replace("predictor = \"dead-reckoning\"", "predictor = \"mission\"")
            // A first leg long enough for the smooth turn to start well after 100 m.
            .replace(
                "[[300.0, 0.0], [300.0, 400.0]]",
                "[[1000.0, 0.0], [1000.0, 400.0]]",
            );
        assert_eq!(text.matches("predictor = \"mission\"").count(), 2);
        assert!(text.contains("[1000.0, 400.0]"));
        Mission::parse(&text).unwrap()
    }

    fn state(src: u16, t: f64, p: Point) -> SharedState {
        SharedState {
            src,
            seq: 0,
            t_fix_s: t,
            pos: p,
            heading: 0.0,
            speed_mps: 1.5,
            frame_angle: 0.0,
            depth_m: 0.0,
            sd_m: 0.0,
        }
    }

    #[test]
    fn the_current_is_ground_track_less_way_through_the_water() {
        let mut c = CurrentEstimate::default();
        // Heading north at 1.5 m/s, set 0.1 m/s east and 0.05 m/s south.
        for k in 0..3000 {
            let t = k as f64 * 0.1;
            c.update(&Nav {
                t_s: t,
                pos: Point::new(0.1 * t, (1.5 - 0.05) * t),
                heading: 0.0,
                speed_mps: 1.5,
                sd_m: 0.0,
                depth_m: 0.0,
            });
        }
        assert!(
            (c.c.0 - 0.1).abs() < 1e-3 && (c.c.1 + 0.05).abs() < 1e-3,
            "{:?}",
            c.c
        );
        // Making good north against a set to the east: head a little west of north.
        let h = c.crab_heading(0.0, 1.5);
        assert!((wrap_pi(h) + (0.1f64 / 1.5).asin()).abs() < 1e-3, "{h}");
    }

    #[test]
    fn a_state_from_any_depth_corrects_the_progress_and_the_slots_follow() {
        let m = mission();
        let cur = CurrentEstimate::default();
        let mut e = MissionEstimator::new(&m, 2);
        // 60 s in, the filter alone thinks the leader is 90 m along (on the first leg).
        e.predict(60.0, &cur);
        assert!((e.progress().0 - 90.0).abs() < 1e-9);
        // auv2 (the first follower) reports from 10 m further on: its slot is 20 m
        // behind and 30 m to port (north) of the leader.
        let heard = state(1, 60.0, Point::new(100.0 - 20.0, 30.0));
        let before = e.progress().1;
        assert!(e.fuse(&heard, 60.0, &cur));
        let (s, sd) = e.progress();
        // A follower's state counts for little (it may be off its slot), but counts.
        assert!(s > 90.0 && s < 95.0, "{s}");
        assert!(sd < before, "{sd} {before}");
        // The top leader's own fix is trusted more.
        e.fuse(&state(0, 60.0, Point::new(100.0, 0.0)), 60.0, &cur);
        assert!((e.progress().0 - 100.0).abs() < 1.5, "{:?}", e.progress());
        // auv3's slot: 40 m behind, 60 m to port of the leader's path point.
        let s3 = e.slot(2, &cur);
        let s0 = e.slot(0, &cur);
        assert!((s3.pos.e - (s0.pos.e - 40.0)).abs() < 1e-6, "{s3:?} {s0:?}");
        assert!((s3.pos.n - (s0.pos.n + 60.0)).abs() < 1e-6);
        // Moving east with the formation, a little faster: the fixes said it was ahead.
        assert!(
            s3.vel.1.abs() < 1e-3 && (1.5..1.7).contains(&s3.vel.0),
            "{s3:?}"
        );
        // A state from outside the formation is not fused.
        assert!(!e.fuse(&state(7, 100.0, Point::new(0.0, 0.0)), 100.0, &cur));
    }

    #[test]
    fn in_a_turn_each_slot_is_its_offset_in_its_leaders_heading_frame() {
        let m = mission();
        let cur = CurrentEstimate::default();
        let mut e = MissionEstimator::new(&m, 2);
        // The middle of the arc at the first waypoint, well inside it.
        e.x[0] = e.path.waypoint_s()[0];
        assert!(e.path.at(e.x[0]).curvature.abs() > 1e-3);
        let slots: Vec<SlotEstimate> = (0..3).map(|j| e.slot(j, &cur)).collect();
        for k in 1..3 {
            let (l, f) = (&slots[k - 1], &slots[k]);
            let want = shoal_core::geometry::from_leader_frame(l.pos, l.frame_angle, -20.0, -30.0);
            assert!(f.pos.distance(want) < 0.05, "{k}: {f:?} against {want:?}");
            // Each heads where its slot moves.
            let course = f.vel.0.atan2(f.vel.1);
            assert!(wrap_pi(course - f.frame_angle).abs() < 0.01, "{k}: {f:?}");
        }
        // The formation turns as one: deeper slots head further round (to port of the
        // leader here, whose turn is to port).
        assert!(wrap_pi(slots[2].frame_angle - slots[0].frame_angle).abs() > 0.01);
    }

    #[test]
    fn past_the_end_of_the_plan_the_slots_go_on_with_their_leader() {
        // The final leg runs north to (1000, 400); a leader holds that course past it,
        // beyond the sampled shape (500 m) too, and each slot stays its offset.
        let m = mission();
        let cur = CurrentEstimate::default();
        let mut e = MissionEstimator::new(&m, 2);
        for far in [100.0, 499.0, 800.0, 3000.0] {
            e.x[0] = e.path.end_s() + far;
            let top = e.slot(0, &cur);
            assert!(
                (top.pos.n - (400.0 + far)).abs() < 1e-6 && (top.pos.e - 1000.0).abs() < 1e-6,
                "{far}: {top:?}"
            );
            let slots: Vec<SlotEstimate> = (0..3).map(|j| e.slot(j, &cur)).collect();
            for k in 1..3 {
                let (l, f) = (&slots[k - 1], &slots[k]);
                let want =
                    shoal_core::geometry::from_leader_frame(l.pos, l.frame_angle, -20.0, -30.0);
                assert!(
                    f.pos.distance(want) < 1e-6,
                    "{far} {k}: {f:?} against {want:?}"
                );
                assert!(f.vel.0.abs() < 1e-6 && f.vel.1 > 1.0, "{far} {k}: {f:?}");
            }
        }
    }

    #[test]
    fn through_the_turn_the_slot_swings_with_the_path_without_a_jump() {
        let m = mission();
        let cur = CurrentEstimate::default();
        let mut e = MissionEstimator::new(&m, 1);
        let mut prev = e.slot(1, &cur).pos;
        let mut turned = 0.0f64;
        for k in 1..10_000 {
            e.predict(k as f64 * 0.1, &cur);
            turned = turned.max(e.path.at(e.x[0]).curvature.abs());
            let q = e.slot(1, &cur);
            // Never faster than the outer slot may go (with its margin), never a leap.
            let step = q.pos.distance(prev);
            assert!(step <= 0.1 * 2.25 + 1e-6, "at {k}: {step}");
            prev = q.pos;
        }
        assert!(turned > 1e-3, "the leader's progress went through the turn");
    }
}
