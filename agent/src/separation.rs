//! Separation keeping: every vehicle keeps clear of the predicted positions of every
//! other vehicle it hears (not only its leader), with its own navigation, by bending
//! the heading and speed its guidance asked for. Pure: the states heard, the
//! navigation and `now` in, a heading and a speed out.
//!
//! **What it knows.** The newest state heard from each vehicle of the mission (one per
//! vehicle), forgotten once older than `link.max_age_s` (no older one is taken on
//! arrival either).
//!
//! **Where it thinks they are.** Every vehicle reads the same mission file, so it
//! predicts each neighbour as that neighbour's own guidance would move it: a top leader
//! along its waypoint plan from its last state (as the `plan` predictor does); a
//! follower towards its slot, the slot placed by the follower's own predictor on the
//! newest state of *its* leader (or on this vehicle's own navigation when it is that
//! leader), the error it had at its fix closing at its guidance's largest speed
//! correction (`speed_gain * pi / 2`, 1.5 m/s with the paper's gains). A follower whose
//! leader is not heard is dead-reckoned on its broadcast heading and speed.
//!
//! **The margin.** A prediction is uncertain, more so the older it is: the margin kept
//! from it is `min_separation_m + DR_UNCERTAINTY * speed * age`, the inflation capped at
//! `min_separation_m`, so an old estimate widens the berth to at most twice the
//! separation and never pushes a vehicle out of a formation laid out with room. A
//! vehicle may also have moved slower than predicted (a follower ahead of its slot
//! stops): the whole segment from where it was heard to where it is predicted is kept
//! clear too, as a vehicle that might be anywhere on it.
//!
//! **Its own uncertainty, and theirs.** Each vehicle's navigation states its
//! uncertainty, and states carry the sender's (the extended frame): the berth grows by
//! 1.96 times their combined standard deviation (the 95 % bound of the error along the
//! line between them), within the same cap of `min_separation_m` as the prediction's
//! inflation. Beyond that cap a formation laid out for the plan would be pushed apart
//! for an error nobody can see; cooperative ranging is what bounds it.
//!
//! **Depth.** Separation is a 3-D distance. A neighbour's depth is somewhere between
//! the depth it was heard at and the depth the mission has it hold (where its depth
//! loop takes it); a neighbour at least `min_separation_m` above or below at every such
//! depth is no limit at all, and a nearer one is kept at the horizontal distance that
//! makes the 3-D one `min_separation_m`, plus the whole inflation (for the prediction's
//! age and the stated uncertainties, which are horizontal).
//!
//! **Right of way.** The vehicle later in the mission's list gives way: it keeps the
//! margin above from the vehicles before it. The one before it stands on: it keeps only
//! `STAND_ON_FRACTION` of `min_separation_m` from vehicles after it, a last-moment
//! action. So a leader is not disturbed by its formation unless a follower is about to
//! hit it, and what a stand-on vehicle does is what the give-way vehicle predicts (its
//! guidance), not a manoeuvre of its own that no one can see for a whole period.
//!
//! **The correction** is a limit on how fast the vehicle may close on each predicted
//! neighbour: `push_mps * (d - margin) / band` at distance `d` (closer than the margin
//! the limit is negative: it must open the distance, at up to `push_mps`, the mission
//! speed of its formation). The band is the larger of `min_separation_m` and the way
//! the vehicle makes in `REACTION_S` at that speed: room to shed speed and turn, however
//! small the separation asked for. `min_separation_m = 0` turns the keeping off.
//! Guidance's velocity is changed by the least amount that meets every limit (two
//! passes over the neighbours), and the speed is limited along where the vehicle points
//! now as well, so one still turning away is not driven on towards the other. A limit
//! is continuous in the distance and in the velocity, so the correction blends in and
//! out without chattering; far away no limit binds and the heading and speed pass
//! through exactly as guidance gave them.

use shoal_core::geometry::{from_leader_frame, wrap_2pi};
use shoal_core::mission::{Guidance, Mission, PredictorKind, Role};
use shoal_core::state::{Nav, SharedState};
use shoal_core::Point;
use std::f64::consts::{FRAC_PI_2, PI};

use crate::predictor::{predict, LeaderPlan};

/// How far a prediction may be off, as a fraction of the distance it was reckoned
/// over: 0.1 is a heading error of about 6°, or a speed error of 10 %.
pub const DR_UNCERTAINTY: f64 = 0.1;

/// The time (s) a vehicle is given to react: the distance over which the closing limit
/// grows from zero (at the margin) to the mission speed is at least what it covers in
/// this time at that speed (9 m at 1.5 m/s): about its surge lag (5 s) and a 30° turn
/// (at 5 °/s). Larger separations get a band as wide as themselves.
pub const REACTION_S: f64 = 6.0;

/// What a stand-on vehicle keeps from those that give way to it, as a fraction of
/// `min_separation_m` (and of the band), without inflation.
pub const STAND_ON_FRACTION: f64 = 0.5;

/// How each vehicle of the mission moves, as every vehicle reads it from the file.
#[derive(Debug, Clone)]
enum Model {
    /// A top leader and its waypoint plan.
    Leader(LeaderPlan),
    Follower {
        leader: usize,
        offset: (f64, f64),
        predictor: PredictorKind,
        /// The largest speed correction of its guidance (m/s): how fast it closes on
        /// its slot.
        closing_mps: f64,
        /// Twice the offset's length (m): the farthest its frame's turning moves its
        /// slot.
        swing_m: f64,
    },
}

/// This vehicle now, as its separation keeping sees itself: its navigation and the
/// frame it broadcasts (where its own followers place their slots).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Own {
    pub pos: Point,
    /// m/s east, north.
    pub vel: (f64, f64),
    pub frame: f64,
}

impl Own {
    pub fn new(nav: &Nav, frame: f64) -> Own {
        Own {
            pos: nav.pos,
            vel: velocity(nav.heading, nav.speed_mps),
            frame,
        }
    }
}

/// One neighbour as predicted at some `now`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    pub src: u16,
    /// Where it is predicted to be.
    pub pos: Point,
    /// Its predicted velocity (m/s east, north).
    pub vel: (f64, f64),
    /// Where it was at its last state.
    pub heard_at: Point,
    /// The distance to keep from it (m).
    pub margin_m: f64,
    /// The distance over which the closing limit grows to the mission speed (m).
    pub band_m: f64,
}

/// The newest state heard from each other vehicle of the mission (at most one each),
/// and the separation kept from them.
#[derive(Debug, Clone)]
pub struct Separation {
    me: u16,
    min_m: f64,
    /// Indexed by vehicle; `None` for itself and for vehicles not heard yet.
    heard: Vec<Option<SharedState>>,
    models: Vec<Model>,
    /// A state older than this is forgotten (`link.max_age_s`).
    forget_after_s: f64,
    /// The speed at which it opens the distance from the closest neighbours.
    push_mps: f64,
    /// The closing limits of a step (kept to spare an allocation per step).
    limits: Vec<Limit>,
    /// This step's predictions from the agent's mission estimator, by vehicle (see
    /// [`Separation::set_predictions`]); where there is one, it replaces the model's.
    predictions: Vec<Option<(Point, (f64, f64))>>,
    /// The depth each vehicle holds (`Mission::depth`).
    depths: Vec<f64>,
    /// This vehicle's depth and stated uncertainty at the step being corrected.
    own_depth_m: f64,
    own_sd_m: f64,
}

/// The factor on a combined standard deviation for the 95 % bound of the error along
/// one line (the separation's direction).
pub const SD_95_1D: f64 = 1.96;

/// A closing limit: the direction away from its point, how fast that point may be
/// closed on, and the point's velocity.
type Limit = ((f64, f64), f64, (f64, f64));

fn velocity(heading: f64, speed: f64) -> (f64, f64) {
    (speed * heading.sin(), speed * heading.cos())
}

/// A follower heard at `heard` when its slot was at `slot_then`, predicted `age`
/// seconds on: at its slot `slot_now` (moving at `slot_vel`), still off it by the error
/// it had at its fix less what closing at `closing_mps` has taken off since. Its
/// position and velocity.
pub fn closing_on_slot(
    heard: Point,
    slot_then: Point,
    slot_now: Point,
    slot_vel: (f64, f64),
    closing_mps: f64,
    age: f64,
) -> (Point, (f64, f64)) {
    let (ee, en) = (heard.e - slot_then.e, heard.n - slot_then.n);
    let err = ee.hypot(en);
    let left = if err > 1e-9 {
        (1.0 - closing_mps * age / err).max(0.0)
    } else {
        0.0
    };
    let pos = Point::new(slot_now.e + ee * left, slot_now.n + en * left);
    let mut vel = slot_vel;
    if left > 0.0 {
        vel.0 -= closing_mps * ee / err;
        vel.1 -= closing_mps * en / err;
    }
    (pos, vel)
}

fn largest_correction(g: &Guidance) -> f64 {
    match *g {
        Guidance::Paper { speed_gain, .. } | Guidance::PaperImproved { speed_gain, .. } => {
            speed_gain * PI / 2.0
        }
        Guidance::Shoal {
            max_correction_mps, ..
        } => max_correction_mps,
    }
}

impl Separation {
    pub fn new(mission: &Mission, index: usize) -> Separation {
        let models = mission
            .vehicles
            .iter()
            .map(|v| match &v.role {
                Role::Leader(l) => Model::Leader(LeaderPlan {
                    spec: l.clone(),
                    start: v.start.pos,
                }),
                Role::Follower(f) => Model::Follower {
                    leader: f.leader_index,
                    offset: f.offset,
                    predictor: f.predictor,
                    closing_mps: largest_correction(&f.guidance),
                    swing_m: 2.0 * f.offset.0.hypot(f.offset.1),
                },
            })
            .collect();
        Separation {
            me: index as u16,
            min_m: mission.safety.min_separation_m,
            heard: vec![None; mission.vehicles.len()],
            models,
            forget_after_s: mission.link.max_age_s,
            push_mps: mission.top_leader_speed(index),
            limits: Vec::with_capacity(2 * mission.vehicles.len()),
            predictions: vec![None; mission.vehicles.len()],
            depths: (0..mission.vehicles.len())
                .map(|i| mission.depth(i))
                .collect(),
            own_depth_m: 0.0,
            own_sd_m: 0.0,
        }
    }

    /// How far above or below this vehicle the sender of `s` is at least: the nearest
    /// depth between where it was heard and the depth its mission has it hold.
    fn vertical_gap(&self, s: &SharedState) -> f64 {
        let target = self
            .depths
            .get(s.src as usize)
            .copied()
            .unwrap_or(s.depth_m);
        let (lo, hi) = (s.depth_m.min(target), s.depth_m.max(target));
        (lo - self.own_depth_m).max(self.own_depth_m - hi).max(0.0)
    }

    /// Keeps `s` if it is newer than the state held from its sender; its own states and
    /// senders outside the mission are ignored. Returns whether it was kept.
    pub fn hear(&mut self, s: &SharedState) -> bool {
        if s.src == self.me {
            return false;
        }
        let Some(slot) = self.heard.get_mut(s.src as usize) else {
            return false;
        };
        if slot.is_some_and(|h| s.t_fix_s <= h.t_fix_s) {
            return false;
        }
        *slot = Some(*s);
        true
    }

    /// The newest state held from vehicle `src`.
    pub fn latest(&self, src: usize) -> Option<&SharedState> {
        self.heard.get(src).and_then(Option::as_ref)
    }

    fn fresh(&self, src: usize, now: f64) -> Option<&SharedState> {
        self.latest(src)
            .filter(|s| now - s.t_fix_s <= self.forget_after_s)
    }

    /// Where a follower with `predictor` would place its leader `k` at time `t`, the
    /// frame there and the leader's velocity: this vehicle itself when it is `k`, else
    /// the newest state of `k` advanced by that predictor (run back along its heading
    /// for a time before that state). `None` when `k` is not heard.
    fn leader_at(
        &self,
        k: usize,
        predictor: PredictorKind,
        t: f64,
        now: f64,
        me: &Own,
    ) -> Option<(Point, f64, (f64, f64))> {
        if k == self.me as usize {
            let dt = t - now;
            return Some((
                Point::new(me.pos.e + me.vel.0 * dt, me.pos.n + me.vel.1 * dt),
                me.frame,
                me.vel,
            ));
        }
        let ks = self.fresh(k, now)?;
        let along_heading = velocity(ks.heading, ks.speed_mps);
        if t < ks.t_fix_s {
            let back = ks.pos.advance(ks.heading, ks.speed_mps * (t - ks.t_fix_s));
            return Some((back, ks.frame_angle, along_heading));
        }
        let plan = match &self.models[k] {
            Model::Leader(p) => Some(p),
            Model::Follower { .. } => None,
        };
        let est = predict(predictor, plan, ks, t);
        let vel = match (predictor, plan) {
            (PredictorKind::Hold, _) => (0.0, 0.0),
            (PredictorKind::Plan | PredictorKind::Mission, Some(_)) => {
                velocity(est.frame_angle, ks.speed_mps)
            }
            _ => along_heading,
        };
        Some((est.pos, est.frame_angle, vel))
    }

    /// Where the sender of `s` is predicted to be at `now`, and its velocity (see the
    /// module's description).
    pub fn predict(&self, s: &SharedState, now: f64, me: &Own) -> (Point, (f64, f64)) {
        let age = (now - s.t_fix_s).max(0.0);
        let dead_reckoned = (
            s.pos.advance(s.heading, s.speed_mps * age),
            velocity(s.heading, s.speed_mps),
        );
        match self.models.get(s.src as usize) {
            Some(Model::Leader(plan)) => {
                let est = predict(PredictorKind::Plan, Some(plan), s, now);
                (est.pos, velocity(est.frame_angle, s.speed_mps))
            }
            Some(&Model::Follower {
                leader,
                offset,
                predictor,
                closing_mps,
                ..
            }) => {
                let (Some(then), Some(at_now)) = (
                    self.leader_at(leader, predictor, s.t_fix_s, now, me),
                    self.leader_at(leader, predictor, now, now, me),
                ) else {
                    return dead_reckoned;
                };
                let slot = |(p, frame, _): (Point, f64, (f64, f64))| {
                    from_leader_frame(p, frame, offset.0, offset.1)
                };
                // The slot moves with its leader (a turning frame aside).
                closing_on_slot(s.pos, slot(then), slot(at_now), at_now.2, closing_mps, age)
            }
            None => dead_reckoned,
        }
    }

    /// The newest states held, for the agent to predict from.
    pub fn heard(&self) -> impl Iterator<Item = &SharedState> {
        self.heard.iter().flatten()
    }

    /// Sets this step's predictions of neighbours (position and velocity at `now`) from
    /// the agent's mission estimator; vehicles without one keep the model's prediction,
    /// and the margin from a predicted one does not grow with its state's age.
    pub fn set_predictions(&mut self, preds: impl Iterator<Item = (usize, Point, (f64, f64))>) {
        self.predictions.iter_mut().for_each(|p| *p = None);
        for (j, pos, vel) in preds {
            if let Some(p) = self.predictions.get_mut(j) {
                *p = Some((pos, vel));
            }
        }
    }

    /// The largest speed correction vehicle `j`'s law makes (0 for a leader).
    pub fn closing_mps(&self, j: usize) -> f64 {
        match self.models.get(j) {
            Some(Model::Follower { closing_mps, .. }) => *closing_mps,
            _ => 0.0,
        }
    }

    /// Every neighbour heard within `link.max_age_s`, predicted to `now`, with the
    /// margin this vehicle keeps from it.
    pub fn neighbours<'a>(&'a self, now: f64, me: &'a Own) -> impl Iterator<Item = Neighbour> + 'a {
        self.fresh_states(now)
            .map(move |s| self.neighbour(s, now, me))
    }

    fn fresh_states(&self, now: f64) -> impl Iterator<Item = &SharedState> + '_ {
        self.heard
            .iter()
            .flatten()
            .filter(move |s| now - s.t_fix_s <= self.forget_after_s)
    }

    fn band_m(&self) -> f64 {
        self.min_m.max(REACTION_S * self.push_mps)
    }

    /// The margin kept from the sender of `s` and its band, for a prediction `age`
    /// seconds old.
    fn margin_and_band(&self, s: &SharedState, age: f64) -> (f64, f64) {
        let band = self.band_m();
        let dz = self.vertical_gap(s);
        // The horizontal distance at which the 3-D one is `m`.
        let across = |m: f64| {
            if dz > 0.0 {
                (m * m - dz * dz).max(0.0).sqrt()
            } else {
                m
            }
        };
        if s.src > self.me {
            // It gives way: stand on, with a last-moment margin.
            (
                across(STAND_ON_FRACTION * self.min_m),
                STAND_ON_FRACTION * band,
            )
        } else {
            let uncertainty = if self.own_sd_m > 0.0 || s.sd_m > 0.0 {
                SD_95_1D * (self.own_sd_m * self.own_sd_m + s.sd_m * s.sd_m).sqrt()
            } else {
                0.0
            };
            let inflation = (DR_UNCERTAINTY * s.speed_mps * age + uncertainty).min(self.min_m);
            (across(self.min_m) + inflation, band)
        }
    }

    /// The sender of `s` predicted to `now`, with the margin kept from it.
    fn neighbour(&self, s: &SharedState, now: f64, me: &Own) -> Neighbour {
        let estimated = self.predictions[s.src as usize];
        let (pos, vel) = estimated.unwrap_or_else(|| self.predict(s, now, me));
        // Dead reckoning's uncertainty grows with the state's age; the mission
        // estimator's prediction follows the formation, and has none of it.
        let age = if estimated.is_some() {
            0.0
        } else {
            (now - s.t_fix_s).max(0.0)
        };
        let (margin_m, band_m) = self.margin_and_band(s, age);
        Neighbour {
            src: s.src,
            pos,
            vel,
            heard_at: s.pos,
            margin_m,
            band_m,
        }
    }

    /// Without predicting it: a speed (m/s) that the vehicle at `own` may move at
    /// without any closing limit from the sender of `s` binding, whatever the model's
    /// prediction of it at `now` turns out to be. `None` for a neighbour predicted by
    /// the mission estimator (no bound on it is known here). When that speed is
    /// clearly `skip_below` or more, `skip_below` itself (a bound the caller takes as
    /// it would the speed, without the hypotenuse to its sender).
    ///
    /// The model's prediction of a follower is its slot closed on at `closing_mps`: it
    /// is at most `(v + closing_mps) * age + 2 |offset|` from where it was heard, `v`
    /// the larger of its own speed and its leader's (the slot's leader moves along its
    /// plan or heading at that speed, its frame turns the offset at most half a circle),
    /// and moves at most at `v + closing_mps`; a top leader is at most `speed * age`
    /// from where it was heard. Every point that a limit is taken from (the prediction,
    /// or the segment back to where it was heard) is therefore at least `d` (below)
    /// away, and a limit binds at a velocity no faster than its closing allowance less
    /// the neighbour's speed.
    fn free_speed(
        &self,
        s: &SharedState,
        now: f64,
        own: Point,
        own_speed: f64,
        skip_below: f64,
    ) -> Option<f64> {
        if self.predictions[s.src as usize].is_some() {
            return None;
        }
        let elapsed = (now - s.t_fix_s).abs();
        let (speed_ub, reach) = match self.models.get(s.src as usize) {
            Some(&Model::Follower {
                leader,
                closing_mps,
                swing_m,
                ..
            }) => {
                let leader_speed = if leader == self.me as usize {
                    own_speed
                } else {
                    self.fresh(leader, now).map_or(0.0, |k| k.speed_mps)
                };
                let v = leader_speed.max(s.speed_mps) + closing_mps;
                (v, v * elapsed + swing_m)
            }
            _ => (s.speed_mps, s.speed_mps * elapsed),
        };
        let (margin, band) = self.margin_and_band(s, (now - s.t_fix_s).max(0.0));
        let push = self.push_mps;
        // The free speed below is `skip_below` at distance `clear`; a millionth beyond
        // it, past any rounding of the sum, it is more.
        if push > 0.0 && skip_below.is_finite() {
            let clear = reach + 1e-3 + margin + band * (skip_below + speed_ub) / push;
            if clear.is_finite() && own.beyond(s.pos, clear * (1.0 + 1e-6)) {
                return Some(skip_below);
            }
        }
        let d = own.distance(s.pos) - reach - 1e-3;
        let allowed = (push * (d - margin) / band).max(-push);
        Some(allowed - speed_ub)
    }

    /// Guidance's `heading` and `speed` for a vehicle whose navigation is `nav` and
    /// whose frame is `frame`, changed as little as keeps it clear of the neighbours
    /// predicted at `now` (see the module's description). Exactly as given when no
    /// closing limit binds.
    pub fn keep_clear(
        &mut self,
        now: f64,
        nav: &Nav,
        frame: f64,
        heading: f64,
        speed: f64,
    ) -> (f64, f64) {
        if self.min_m <= 0.0 {
            return (heading, speed);
        }
        (self.own_depth_m, self.own_sd_m) = (nav.depth_m, nav.sd_m);
        // Neighbours far enough that no limit of theirs can bind at a speed up to
        // `skip_below` are not predicted at all; should the correction reach that speed
        // after all, it is done again with every neighbour, so the result is exactly
        // what predicting them all gives.
        let skip_below = 2.0 * speed.max(self.push_mps) + 1.0;
        let (out, fastest, skipped) = self.correct(now, nav, frame, heading, speed, skip_below);
        if fastest < skipped {
            out
        } else {
            self.correct(now, nav, frame, heading, speed, f64::INFINITY)
                .0
        }
    }

    /// [`Separation::keep_clear`] with the neighbours whose free speed is at least
    /// `skip_below` left out: the corrected heading and speed, the fastest velocity it
    /// passed through, and the smallest free speed of those left out (infinite for none).
    fn correct(
        &mut self,
        now: f64,
        nav: &Nav,
        frame: f64,
        heading: f64,
        speed: f64,
        skip_below: f64,
    ) -> ((f64, f64), f64, f64) {
        let me = Own::new(nav, frame);
        let own = nav.pos;
        let mut limits = std::mem::take(&mut self.limits);
        limits.clear();
        // The direction away from a point, and how fast it may be closed on.
        let push = self.push_mps;
        let limit = |p: Point, vel: (f64, f64), margin: f64, band: f64| -> Limit {
            let (dx, dy) = (own.e - p.e, own.n - p.n);
            let d = dx.hypot(dy);
            let away = if d > 1e-9 {
                (dx / d, dy / d)
            } else {
                // On top of it: away to starboard of the course.
                let c = heading + FRAC_PI_2;
                (c.sin(), c.cos())
            };
            (away, (push * (d - margin) / band).max(-push), vel)
        };
        let mut skipped = f64::INFINITY;
        let own_speed = nav.speed_mps;
        for s in self.fresh_states(now) {
            if self.vertical_gap(s) >= self.min_m {
                // Above or below it by the separation, wherever its depth loop is.
                continue;
            }
            if let Some(free) = self.free_speed(s, now, own, own_speed, skip_below) {
                if free >= skip_below {
                    skipped = skipped.min(free);
                    continue;
                }
            }
            let nb = self.neighbour(s, now, &me);
            limits.push(limit(nb.pos, nb.vel, nb.margin_m, nb.band_m));
            // Anywhere from where it was heard to where it is predicted, standing.
            let (se, sn) = (nb.pos.e - nb.heard_at.e, nb.pos.n - nb.heard_at.n);
            let len2 = se * se + sn * sn;
            let u = if len2 > 1e-12 {
                (((own.e - nb.heard_at.e) * se + (own.n - nb.heard_at.n) * sn) / len2)
                    .clamp(0.0, 1.0)
            } else {
                0.0
            };
            let on_segment = Point::new(nb.heard_at.e + u * se, nb.heard_at.n + u * sn);
            limits.push(limit(on_segment, (0.0, 0.0), nb.margin_m, nb.band_m));
        }
        let (mut ve, mut vn) = velocity(heading, speed);
        let mut fastest = speed.abs();
        let mut bound = false;
        for _ in 0..2 {
            for &(a, allowed, vel) in &limits {
                let closing = -((ve - vel.0) * a.0 + (vn - vel.1) * a.1);
                if closing > allowed {
                    ve += (closing - allowed) * a.0;
                    vn += (closing - allowed) * a.1;
                    bound = true;
                    fastest = fastest.max(ve.hypot(vn));
                }
            }
        }
        let (h, mut u) = if bound {
            let u = ve.hypot(vn);
            let h = if u > 1e-9 {
                wrap_2pi(ve.atan2(vn))
            } else {
                heading
            };
            (h, u)
        } else {
            (heading, speed)
        };
        // Along where it points now: no faster than every limit allows.
        let now_dir = (nav.heading.sin(), nav.heading.cos());
        for &(a, allowed, vel) in &limits {
            let towards = -(now_dir.0 * a.0 + now_dir.1 * a.1);
            if towards > 1e-9 {
                let theirs = vel.0 * a.0 + vel.1 * a.1;
                let most = ((allowed - theirs) / towards).max(0.0);
                if u > most {
                    u = most;
                    bound = true;
                }
            }
        }
        self.limits = limits;
        let out = if bound { (h, u) } else { (heading, speed) };
        (out, fastest, skipped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MISSION: &str = r#"
name = "t"
duration_s = 100.0
[[vehicle]]
id = "auv1"
role = "leader"
start = { e = 0.0, n = 0.0, heading_deg = 90.0 }
speed_mps = 1.5
waypoints = [[1000.0, 0.0]]
turns = "waypoint"
frame = "paper"
[[vehicle]]
id = "auv2"
role = "follower"
leader = "auv1"
start = { e = -20.0, n = 30.0, heading_deg = 90.0 }
offset = { x = -20.0, y = -30.0 }
guidance = { law = "paper" }
predictor = "dead-reckoning"
[[vehicle]]
id = "auv3"
role = "follower"
leader = "auv1"
start = { e = -20.0, n = -30.0, heading_deg = 90.0 }
offset = { x = -20.0, y = 30.0 }
guidance = { law = "paper" }
predictor = "dead-reckoning"
"#;

    fn mission(extra: &str) -> Mission {
        Mission::parse(&format!("{MISSION}\n{extra}")).unwrap()
    }

    fn state(src: u16, t: f64, e: f64, n: f64, heading_deg: f64, speed: f64) -> SharedState {
        SharedState {
            src,
            seq: 0,
            t_fix_s: t,
            pos: Point::new(e, n),
            heading: heading_deg.to_radians(),
            speed_mps: speed,
            frame_angle: heading_deg.to_radians(),
            depth_m: 0.0,
            sd_m: 0.0,
        }
    }

    fn nav(t: f64, e: f64, n: f64, heading_deg: f64, speed: f64) -> Nav {
        Nav {
            t_s: t,
            pos: Point::new(e, n),
            heading: heading_deg.to_radians(),
            speed_mps: speed,
            sd_m: 0.0,
            depth_m: 0.0,
        }
    }

    const EAST: f64 = PI / 2.0;

    #[test]
    fn one_state_per_vehicle_newest_only_never_its_own() {
        let mut s = Separation::new(&mission(""), 1);
        assert!(s.hear(&state(0, 10.0, 0.0, 0.0, 90.0, 1.5)));
        assert!(!s.hear(&state(0, 10.0, 5.0, 0.0, 90.0, 1.5)), "not newer");
        assert!(!s.hear(&state(0, 9.0, 5.0, 0.0, 90.0, 1.5)), "older");
        assert!(s.hear(&state(0, 11.0, 1.5, 0.0, 90.0, 1.5)));
        assert!(s.hear(&state(2, 3.0, -20.0, -30.0, 90.0, 1.5)));
        assert!(!s.hear(&state(1, 12.0, 0.0, 0.0, 90.0, 1.5)), "its own");
        assert!(
            !s.hear(&state(7, 12.0, 0.0, 0.0, 90.0, 1.5)),
            "no such vehicle"
        );
        assert_eq!(s.heard.len(), 3);
        assert_eq!(s.latest(0).unwrap().t_fix_s, 11.0);
        // Forgotten after link.max_age_s (60 s).
        let me = Own::new(&nav(0.0, 0.0, 0.0, 90.0, 1.5), EAST);
        assert_eq!(s.neighbours(63.0, &me).count(), 2);
        assert_eq!(s.neighbours(64.0, &me).count(), 1);
        assert_eq!(s.neighbours(72.0, &me).count(), 0);
    }

    #[test]
    fn nobody_close_changes_nothing_not_a_bit() {
        let mut s = Separation::new(&mission(""), 1);
        s.hear(&state(0, 0.0, 0.0, 0.0, 90.0, 1.5));
        s.hear(&state(2, 0.0, -20.0, -30.0, 90.0, 1.5));
        for (h, u) in [(1.234_567_891, 1.5), (0.1, 3.0), (6.2, 0.0)] {
            let out = s.keep_clear(1.0, &nav(1.0, -20.0, 30.0, 90.0, 1.5), EAST, h, u);
            assert_eq!(out, (h, u));
        }
        // min_separation_m = 0: never acts, even on top of another.
        let mut s = Separation::new(&mission("[safety]\nmin_separation_m = 0.0"), 1);
        s.hear(&state(0, 0.0, 0.0, 0.0, 90.0, 1.5));
        let out = s.keep_clear(0.0, &nav(0.0, 0.5, 0.0, 90.0, 1.5), EAST, EAST, 1.5);
        assert_eq!(out, (EAST, 1.5));
    }

    #[test]
    fn the_margin_grows_with_the_estimate_age_up_to_twice_the_separation() {
        let mut s = Separation::new(&mission(""), 1);
        s.hear(&state(0, 0.0, 0.0, 0.0, 90.0, 1.5));
        let me = Own::new(&nav(0.0, -20.0, 30.0, 90.0, 1.5), EAST);
        let margin = |t: f64| s.neighbours(t, &me).next().unwrap().margin_m;
        assert_eq!(margin(0.0), 10.0);
        assert!((margin(20.0) - 13.0).abs() < 1e-9, "0.1 * 1.5 m/s * 20 s");
        assert_eq!(margin(59.0), 18.85);
        // A stand-on vehicle keeps half the separation from one that gives way to it.
        let mut l = Separation::new(&mission(""), 0);
        l.hear(&state(1, 0.0, -20.0, 30.0, 90.0, 1.5));
        let nb = l.neighbours(50.0, &me).next().unwrap();
        assert_eq!((nb.margin_m, nb.band_m), (5.0, 5.0));
    }

    #[test]
    fn a_neighbour_dead_ahead_slows_the_vehicle_one_abeam_turns_it_away() {
        // auv3 (gives way) 15 m behind a leader that has stopped dead ahead of it.
        let mut s = Separation::new(&mission(""), 2);
        s.hear(&state(0, 10.0, 100.0, 0.0, 90.0, 0.0));
        let (h, u) = s.keep_clear(10.0, &nav(10.0, 85.0, 0.0, 90.0, 1.5), EAST, EAST, 2.0);
        // 5 m outside the margin: it may close at 1.5 * 5 / 10 = 0.75 m/s.
        assert!((h - EAST).abs() < 1e-9, "{h}");
        assert!((u - 0.75).abs() < 1e-9, "{u}");
        // Inside the margin it does not go on towards it at all.
        let (_, u) = s.keep_clear(10.0, &nav(10.0, 92.0, 0.0, 90.0, 1.5), EAST, EAST, 2.0);
        assert_eq!(u, 0.0);
        // Passing 11 m north of it, just outside the margin, with it ahead to starboard:
        // it turns to port (away) and slows, never towards it.
        let (h, u) = s.keep_clear(10.0, &nav(10.0, 97.0, 11.0, 90.0, 1.5), EAST, EAST, 1.5);
        let turn = shoal_core::geometry::wrap_pi(h - EAST);
        assert!(turn < -0.05, "turns to port, away: {}", turn.to_degrees());
        assert!(u > 0.0 && u < 1.5, "{u}");
        // Inside the margin and pointing partly towards it: it stops while it turns.
        let (h, u) = s.keep_clear(10.0, &nav(10.0, 95.0, 8.0, 90.0, 1.5), EAST, EAST, 1.5);
        assert!(
            shoal_core::geometry::wrap_pi(h - EAST) < -0.1 && u == 0.0,
            "{h} {u}"
        );
    }

    #[test]
    fn neighbours_left_unpredicted_change_nothing_not_a_bit() {
        // A fleet of states around the vehicle, near and far, old and new, on every
        // heading: leaving out those that cannot bind gives exactly what predicting
        // them all does, near the threshold and well inside it.
        let text = (4..33).fold(MISSION.to_string(), |t, k| {
            t + &format!(
                "[[vehicle]]\nid = \"auv{k}\"\nrole = \"follower\"\nleader = \"auv{}\"\n\
                 start = {{ e = 0.0, n = 0.0, heading_deg = 90.0 }}\n\
                 offset = {{ x = -15.0, y = 15.0 }}\nguidance = {{ law = \"paper\" }}\n\
                 predictor = \"dead-reckoning\"\n",
                k - 1
            )
        });
        let m = Mission::parse(&text).unwrap();
        let mut seed = 7u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut skipped, mut bound, mut fast) = (0, 0, 0);
        for me in [0usize, 1, 17, 31] {
            let mut s = Separation::new(&m, me);
            for round in 0..40 {
                let now = 100.0 + round as f64;
                for src in 0..32u16 {
                    let r = 5.0 + 400.0 * next().powi(2);
                    let a = 2.0 * PI * next();
                    s.hear(&state(
                        src,
                        now - 60.0 * next(),
                        r * a.sin(),
                        r * a.cos(),
                        360.0 * next(),
                        2.5 * next(),
                    ));
                }
                let nv = nav(now, 0.0, 0.0, 360.0 * next(), 2.5 * next());
                // The bound itself: no point a limit is taken from is nearer than it
                // says, nor does the prediction move faster.
                let me_now = Own::new(&nv, EAST);
                let states: Vec<SharedState> = s.fresh_states(now).copied().collect();
                // Exactly, and as the step asks for it (a bound alone when it is more).
                let frees = |st: &SharedState| {
                    [f64::INFINITY, 2.0 * nv.speed_mps.max(s.push_mps) + 1.0]
                        .map(|skip| s.free_speed(st, now, nv.pos, nv.speed_mps, skip).unwrap())
                };
                for st in &states {
                    let [exact, free] = frees(st);
                    assert!(free <= exact, "{st:?}: {free} {exact}");
                    fast += usize::from(free < exact);
                    let nb = s.neighbour(st, now, &me_now);
                    let (se, sn) = (nb.pos.e - nb.heard_at.e, nb.pos.n - nb.heard_at.n);
                    let nearest = (0..=100)
                        .map(|k| {
                            let u = k as f64 / 100.0;
                            let p = Point::new(nb.heard_at.e + u * se, nb.heard_at.n + u * sn);
                            p.distance(nv.pos)
                        })
                        .fold(f64::INFINITY, f64::min);
                    let allowed =
                        (s.push_mps * (nearest - nb.margin_m) / nb.band_m).max(-s.push_mps);
                    let speed = nb.vel.0.hypot(nb.vel.1);
                    assert!(
                        allowed - speed >= exact - 1e-9,
                        "{st:?}: {allowed} {speed} {exact}"
                    );
                }
                let (h, u) = (2.0 * PI * next(), 2.5 * next());
                let got = s.keep_clear(now, &nv, EAST, h, u);
                let all = s.correct(now, &nv, EAST, h, u, f64::INFINITY).0;
                assert_eq!(got, all, "vehicle {me} round {round}");
                let (_, _, least) = s.correct(now, &nv, EAST, h, u, 2.0 * u.max(1.5) + 1.0);
                skipped += usize::from(least.is_finite());
                bound += usize::from(all != (h, u));
            }
        }
        assert!(
            skipped > 100 && bound > 20 && fast > 100,
            "{skipped} skipped, {bound} bound, {fast} left at a bound"
        );
    }

    #[test]
    fn a_position_that_is_not_a_number_leaves_no_neighbour_out() {
        // No distance to the leader: its limits bind (pointing to starboard, closing at
        // most at -push), as they do when every neighbour is predicted.
        let mut s = Separation::new(&mission(""), 1);
        s.hear(&state(0, 0.0, 0.0, 0.0, 90.0, 1.5));
        let nv = nav(1.0, f64::NAN, 5.0, 90.0, 1.5);
        let got = s.keep_clear(1.0, &nv, EAST, 1.0, 1.5);
        assert_eq!(got, s.correct(1.0, &nv, EAST, 1.0, 1.5, f64::INFINITY).0);
        assert_ne!(got, (1.0, 1.5));
    }

    #[test]
    fn a_stand_on_vehicle_acts_only_at_the_last_moment() {
        // The leader, with auv2 (gives way) 8 m ahead of it, stopped.
        let mut l = Separation::new(&mission(""), 0);
        l.hear(&state(1, 10.0, 108.0, 0.0, 90.0, 0.0));
        let mut at = |e: f64| l.keep_clear(10.0, &nav(10.0, e, 0.0, 90.0, 1.5), EAST, EAST, 1.5);
        // Half the separation (5 m) and half the band (5 m): it may close at its full
        // 1.5 m/s from 10 m out.
        assert_eq!(at(97.0), (EAST, 1.5), "11 m: as guidance said");
        assert!((at(100.0).1 - 0.9).abs() < 1e-9, "8 m: 1.5 * 3 / 5 m/s");
    }

    #[test]
    fn a_follower_is_predicted_to_close_on_its_slot_and_a_leader_to_keep_its_plan() {
        let mut s = Separation::new(&mission(""), 2);
        // The leader at (100, 0) at 10 s; auv2 heard at 10 s 30 m behind its slot.
        s.hear(&state(0, 10.0, 100.0, 0.0, 90.0, 1.5));
        let slot = Point::new(80.0, 30.0);
        s.hear(&state(1, 10.0, 50.0, 30.0, 90.0, 1.5));
        let me = Own::new(&nav(20.0, 0.0, -30.0, 90.0, 1.5), EAST);
        let (p, v) = s.predict(s.latest(1).unwrap(), 20.0, &me);
        // 10 s later the slot has moved 15 m east and the error closed by 15 m.
        assert!(
            (p.e - (slot.e + 15.0 - 15.0)).abs() < 1e-6 && (p.n - 30.0).abs() < 1e-6,
            "{p:?}"
        );
        assert!(
            (v.0 - 3.0).abs() < 1e-6,
            "formation speed plus its correction: {v:?}"
        );
        // 30 s on, it is in its slot.
        let (p, _) = s.predict(s.latest(1).unwrap(), 40.0, &me);
        assert!((p.e - (slot.e + 45.0)).abs() < 1e-6, "{p:?}");
        // The leader along its plan.
        let (p, v) = s.predict(s.latest(0).unwrap(), 30.0, &me);
        assert!(
            (p.e - 130.0).abs() < 1e-6 && (v.0 - 1.5).abs() < 1e-9,
            "{p:?} {v:?}"
        );
    }
}
