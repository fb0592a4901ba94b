//! The Agent state machine of one vehicle, leader or follower (a follower may lead
//! another follower). Feed it the states its gateway accepted with [`Agent::step`] (or
//! [`Agent::receive`]), step it with its navigation with [`Agent::step`], and ask it
//! for the state it broadcasts with [`Agent::broadcast`]. It keeps the newest state of
//! every vehicle it hears: its leader's to follow, everyone's to keep clear of
//! (`crate::separation`).

use shoal_core::geometry::{
    bearing, formation_error, from_leader_frame, inside_polygon, nearest_on_boundary,
};
use shoal_core::mission::SafetyAction;
use shoal_core::mission::{
    FollowerSpec, Frame, Guidance, Mission, PredictorKind, Role, Turns, Weave,
};
use shoal_core::path::{leader_path, Path};
use shoal_core::record::RADIUS_95_SD;
use shoal_core::state::{Nav, Setpoint, SetpointMode, SharedState};
use shoal_core::waypoint::WaypointTracker;
use shoal_core::Point;

use crate::estimator::{CurrentEstimate, MissionEstimator, SlotEstimate, LOST_SD_M};
use crate::fusion::{OwnFix, RangeUse};
use crate::guidance::{self, ShoalIntegral};
use crate::predictor::{predict, LeaderPlan};
use crate::progress::{Fix, Progress, RoleProgress};
use crate::separation::{closing_on_slot, Separation};

/// A follower's own view of its formation error (what `shoal/<id>/formation` carries).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FormationView {
    pub ex: f64,
    pub ey: f64,
    pub estimate_age_s: f64,
    /// Where it estimates its leader is now, and the slot it steers for.
    pub leader: Point,
    pub slot: Point,
}

/// What one control step produces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    pub setpoint: Setpoint,
    /// `None` for a top leader, and for a follower with no usable leader state (before
    /// its first fix, or lost after `leader_timeout_s`).
    pub formation: Option<FormationView>,
    /// A follower whose last fix is older than `leader_timeout_s`.
    pub lost: bool,
    /// Age of the leader state in use after this step (see [`Agent::estimate_age`]).
    pub estimate_age_s: Option<f64>,
    /// With the mission estimator: the standard deviation of its top leader's progress
    /// along the path after this step (m).
    pub estimate_sd_m: Option<f64>,
    /// The navigation feed has not moved on for [`NAV_STALE_PERIODS`] control periods
    /// (it stopped or froze): a fault, reported, and the vehicle is commanded to stop.
    pub nav_stale: bool,
    /// States rejected so far (see [`Agent::step`]), for the formation report.
    pub rejected_states: u64,
    /// The mission was aborted: the setpoint is `safety.on_end`, for good.
    pub aborted: bool,
    /// With ranging (see [`Agent::own_estimate`]): its own position as it steers by it,
    /// its navigation corrected by the ranges fused, and that estimate's uncertainty
    /// (one axis, m).
    pub own: Option<(Point, f64)>,
}

/// Navigation is stale when its feed has not moved on for at least this many control
/// periods of the agent's clock, and for at least `safety.setpoint_ttl_s` (see
/// [`nav_stale_after_s`]): the feed stopped or froze, and steering by it would steer by
/// where the vehicle was. (Judged by the feed's progress, not by its age on arrival: at a
/// high warp every message is a few ticks old, and that is latency, not a fault.)
pub const NAV_STALE_PERIODS: f64 = 3.0;

/// How long the navigation feed may stand still before it is stale: 3 control periods,
/// but no less than the setpoint's time to live (5 s by default). A real-time runtime
/// steps on the last navigation it has when none came, so a process that is late by a
/// few ticks (a loaded machine at a high warp, a bridge that hiccups) must not stop its
/// vehicle: the frontseat would drop the setpoint at that same time anyway; the agent
/// then commands the stop itself and says why.
pub fn nav_stale_after_s(mission: &Mission) -> f64 {
    (NAV_STALE_PERIODS * mission.sim.control_period_s).max(mission.safety.setpoint_ttl_s)
}

/// A leader on its planned path (`turns = "formation"`): how far along the path from its
/// progress it looks for its next position (m), how far ahead it takes the tangent (for
/// the autopilot's lag, m), and the line of sight's lookahead across it (m).
const PATH_WINDOW_M: f64 = 30.0;
/// A neighbour heard farther than this (m, plus twice the way it may have made since)
/// is left to the separation's own model: the estimator predicts only those near.
const NEIGHBOUR_RADIUS_M: f64 = 100.0;
const PATH_LEAD_M: f64 = 3.0;
const PATH_LOS_M: f64 = 10.0;

/// How far ahead along its commanded heading a vehicle looks for the geofence (m): at
/// 2.5 m/s and 5 °/s of turn, about the room it needs to turn back.
pub const FENCE_LOOKAHEAD_M: f64 = 30.0;

// One per vehicle, never in a collection that the size difference would bloat.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
enum Kind {
    Leader {
        tracker: WaypointTracker,
        speed_mps: f64,
        /// With `turns = "formation"` or `frame = "path"`: its planned path and its
        /// progress along it.
        path: Option<(Path, f64)>,
        /// Whether it steers along that path (`turns = "formation"`), not at its
        /// waypoints.
        on_path: bool,
        /// The frame it gives its followers.
        frame: Frame,
    },
    Follower {
        spec: FollowerSpec,
        /// The leader's waypoint plan, when it is a top leader (for the `plan` predictor).
        plan: Option<LeaderPlan>,
        /// The top leader's mission speed, used while no leader state is usable.
        top_speed: f64,
        /// Heading held while there is no usable leader state.
        hold_heading: Option<f64>,
        /// Where it was when it became lost (what `on_lost = "hold"` loiters around).
        lost_at: Option<Point>,
        /// The `mission` predictor's filter.
        estimator: Option<MissionEstimator>,
        /// The `shoal` law's integral, and the vehicle's top speed.
        integral: ShoalIntegral,
        speed_max: f64,
    },
}

#[derive(Debug, Clone)]
pub struct Agent {
    index: u16,
    kind: Kind,
    /// The newest state heard from every other vehicle (its leader's among them), and
    /// the separation kept from them.
    separation: Separation,
    /// Last commanded speed, broadcast as this vehicle's `u_l` to its own followers.
    commanded_speed: f64,
    /// Frame angle this vehicle broadcasts (its own course as a leader, the frame it
    /// follows as a follower).
    frame_angle: f64,
    /// A follower's formation reference from its last usable estimate: the frame's
    /// course and its leader's speed. A follower that leads broadcasts these as the
    /// motion to dead-reckon it by (see [`Agent::broadcast`]).
    reference: Option<(f64, f64)>,
    /// How long each `track` setpoint it sends stays valid (`safety.setpoint_ttl_s`).
    setpoint_ttl_s: f64,
    /// The depth it holds (`Mission::depth`).
    depth_m: f64,
    /// The newest navigation time seen, and when (its own clock) the feed last moved on.
    nav_newest_s: f64,
    nav_moved_at_s: f64,
    /// What it commands at mission end and on abort (`safety.on_end`).
    on_end: SafetyAction,
    /// What it does once lost (`safety.on_lost`).
    on_lost: SafetyAction,
    /// The operating area (`safety.geofence`) and its centroid, where a vehicle heads
    /// when its course would take it out.
    fence: Option<(Vec<Point>, Point)>,
    /// How far inside the fence a follower whose slot lies beyond it (or near its
    /// edge) holds instead: its turning radius at the formation's speed (m), to which
    /// each step adds the 95 % radius of the uncertainty its navigation states.
    fence_margin_m: f64,
    /// The time window a received state is checked against.
    max_age_s: f64,
    clock_skew_s: f64,
    /// See [`nav_stale_after_s`].
    nav_stale_after_s: f64,
    /// The water current, from its own navigation.
    current: CurrentEstimate,
    /// When it last stepped (for the `shoal` law's integral).
    last_step_s: Option<f64>,
    rejected_states: u64,
    /// Told of an abort ([`Agent::abort`]), and the `on_end` setpoint it took at its
    /// first step after that, which every later step repeats.
    abort_asked: bool,
    aborted: Option<Setpoint>,
    /// The neighbours' predictions of a step (kept: a fleet's step would allocate them).
    preds: Vec<(usize, Point, (f64, f64))>,
    /// Its own position from its navigation and the ranges it hears, for a vehicle whose
    /// agent fuses them ([`Mission::fuses_ranges`]: it dead-reckons, the frames give
    /// ranges, and the fleet has an anchor or it follows a top leader); and the ranges
    /// its gateway gave with this tick's states, fused at the next step.
    fix: Option<OwnFix>,
    /// In a fleet without an anchor, its top leader, whose navigation is its
    /// formation's frame ([`Mission::formation_frame`]).
    frame_of: Option<u16>,
    ranges: Vec<HeardRange>,
    /// What became of each range of the last step.
    fused: Vec<FusedRange>,
}

/// A range an agent took at a step, and what became of it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FusedRange {
    pub src: u16,
    pub seq: u32,
    /// The horizontal range (m; the slant range when the depths leave none) and the
    /// deviation stated for it.
    pub range_m: f64,
    pub sd_m: f64,
    pub used: RangeUse,
}

/// A range whose innovation lies beyond this many of its deviations is an outlier.
pub const RANGE_GATE_SD: f64 = 3.0;

/// The deviation a fusing follower gives the position its top leader states in a fleet
/// without an anchor (m): exact in the formation's frame but for the navigation's white
/// noise between its reports (`Mission::formation_frame`). chain-5's heading-frame
/// error, seeds 1-20, median / p90: 19.1 / 58.6 m at 0.3 m, 19.1 / 59.1 m at 1 m,
/// 20.7 / 77.1 m at 3 m.
pub const FRAME_SD_M: f64 = 1.0;

/// Fuses the range `r` that came with the state `s` into `fix`, for a vehicle at
/// `depth_m`: its horizontal share, and its deviation scaled as the slant's is.
fn fuse_range(fix: &mut OwnFix, r: &HeardRange, s: &SharedState, depth_m: f64) -> FusedRange {
    let dz = s.depth_m - depth_m;
    let h2 = r.slant_m * r.slant_m - dz * dz;
    let mut out = FusedRange {
        src: r.src,
        seq: r.seq,
        range_m: r.slant_m,
        sd_m: r.sd_m,
        used: RangeUse::Unusable,
    };
    // Nearly above or below: the horizontal range says nothing of the direction.
    if h2 > (0.5 * r.slant_m).powi(2) {
        let h = h2.sqrt();
        (out.range_m, out.sd_m) = (h, r.sd_m * r.slant_m / h);
        out.used = fix.range(out.range_m, out.sd_m, s.pos, s.sd_m);
    }
    out
}

/// A range its gateway measured from a state frame: the state's sender and sequence
/// number, the slant range (m) and its stated standard deviation (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeardRange {
    pub src: u16,
    pub seq: u32,
    pub slant_m: f64,
    pub sd_m: f64,
}

/// Whether a received state's values are ones the codec can carry: finite, positions
/// within the wire's range, speeds within `0..=MAX_SPEED_MPS`. Anything else did not come
/// through a genuine frame.
fn in_range(s: &SharedState) -> bool {
    use shoal_core::wire::{MAX_SPEED_MPS, POS_MAX, POS_RES_M};
    let max_coord = POS_MAX as f64 * POS_RES_M;
    [s.t_fix_s, s.heading, s.frame_angle]
        .iter()
        .all(|x| x.is_finite())
        && s.pos.e.abs() <= max_coord
        && s.pos.n.abs() <= max_coord
        && (0.0..=MAX_SPEED_MPS).contains(&s.speed_mps)
}

impl Agent {
    /// The agent of vehicle `index` at the start of the mission.
    pub fn new(mission: &Mission, index: usize) -> Agent {
        let v = &mission.vehicles[index];
        let frame_of = mission.formation_frame(index);
        let kind = match &v.role {
            Role::Leader(spec) => Kind::Leader {
                tracker: WaypointTracker::new(spec, v.start.pos),
                speed_mps: spec.speed_mps,
                path: (spec.turns == Turns::Formation || spec.frame == Frame::Path)
                    .then(|| (leader_path(mission, index).expect("a leader"), 0.0)),
                on_path: spec.turns == Turns::Formation,
                frame: spec.frame,
            },
            Role::Follower(spec) => Kind::Follower {
                spec: spec.clone(),
                plan: match &mission.vehicles[spec.leader_index].role {
                    Role::Leader(l) => Some(LeaderPlan {
                        spec: l.clone(),
                        start: mission.vehicles[spec.leader_index].start.pos,
                    }),
                    Role::Follower(_) => None,
                },
                top_speed: mission.top_leader_speed(index),
                hold_heading: None,
                lost_at: None,
                estimator: (spec.predictor == PredictorKind::Mission)
                    .then(|| MissionEstimator::new(mission, index)),
                integral: ShoalIntegral::default(),
                speed_max: v.model.speed_max_mps,
            },
        };
        let mut a = Agent {
            index: index as u16,
            kind,
            separation: Separation::new(mission, index),
            commanded_speed: mission.top_leader_speed(index),
            frame_angle: v.start.heading,
            reference: None,
            setpoint_ttl_s: mission.safety.setpoint_ttl_s,
            depth_m: mission.depth(index),
            nav_newest_s: f64::NEG_INFINITY,
            nav_moved_at_s: f64::NEG_INFINITY,
            on_end: mission.safety.on_end,
            on_lost: mission.safety.on_lost,
            fence: mission.safety.geofence.clone().map(|f| {
                let c = f.iter().fold(Point::new(0.0, 0.0), |a, p| {
                    Point::new(a.e + p.e / f.len() as f64, a.n + p.n / f.len() as f64)
                });
                (f, c)
            }),
            fence_margin_m: {
                let m = &v.model;
                mission.top_leader_speed(index) / (m.nomoto_k_per_s * m.rudder_max_deg.to_radians())
            },
            max_age_s: mission.link.max_age_s,
            clock_skew_s: mission.link.clock_skew_s,
            nav_stale_after_s: nav_stale_after_s(mission),
            current: CurrentEstimate::default(),
            last_step_s: None,
            rejected_states: 0,
            abort_asked: false,
            aborted: None,
            preds: Vec::new(),
            fix: mission.fuses_ranges(index).then(|| {
                if frame_of.is_some() {
                    OwnFix::in_formation_frame(&v.navigation, RANGE_GATE_SD)
                } else {
                    OwnFix::new(&v.navigation, RANGE_GATE_SD)
                }
            }),
            ranges: Vec::new(),
            fused: Vec::new(),
            frame_of: frame_of.map(|t| t as u16),
        };
        a.frame_angle = a.leader_frame(v.start.pos, v.start.heading, None);
        a
    }

    /// A leader's frame at `pos` heading `heading`: the bearing to its current waypoint
    /// (`paper`), its heading, or its planned path's tangent at its progress (`path`)
    /// (the last frame, for a follower). `taken` is the bearing to the waypoint when the
    /// caller has already taken it at `pos` (so it is taken once a step).
    fn leader_frame(&self, pos: Point, heading: f64, taken: Option<f64>) -> f64 {
        match &self.kind {
            Kind::Leader {
                frame: Frame::Path,
                path: Some((p, s)),
                ..
            } => p.at(*s).course,
            Kind::Leader {
                frame: Frame::Heading,
                ..
            } => heading,
            Kind::Leader { tracker, .. } => taken.unwrap_or_else(|| tracker.course(pos)),
            Kind::Follower { .. } => self.frame_angle,
        }
    }

    /// The agent of vehicle `index` built mid-mission at `now` from its navigation, so a
    /// restarted agent resumes. A leader picks its current waypoint as the end of the leg
    /// of its plan nearest to where it is (see [`WaypointTracker::resume`]); a follower
    /// starts without a leader state and holds its heading until the next fix. (Its
    /// broadcasts are numbered by their tick, so numbers keep increasing across a
    /// restart.)
    pub fn resume(mission: &Mission, index: usize, nav: &Nav) -> Agent {
        let mut a = Agent::new(mission, index);
        let v = &mission.vehicles[index];
        match (&mut a.kind, &v.role) {
            (Kind::Leader { tracker, path, .. }, Role::Leader(spec)) => {
                *tracker = WaypointTracker::resume(spec, v.start.pos, nav.pos);
                if let Some((p, s)) = path {
                    // Without its progress: the nearest point of the whole path.
                    *s = p.project(nav.pos, 0.0, f64::INFINITY).0;
                }
            }
            (
                Kind::Follower {
                    estimator: Some(e), ..
                },
                _,
            ) => {
                *e = MissionEstimator::resumed(mission, index, nav.t_s);
            }
            _ => {}
        }
        a.frame_angle = a.leader_frame(nav.pos, nav.heading, None);
        a
    }

    /// The agent of vehicle `index` resumed mid-mission from the progress it persisted
    /// (see [`crate::progress`]; the caller checks that the progress is of this run): a
    /// leader steers to the waypoint it was steering to, whichever leg is nearest (legs
    /// may cross); a follower takes back the last leader state it had and, if it was
    /// lost, the point it held around. Progress of the other role, of another plan or
    /// out of range is refused with the reason.
    pub fn resume_from(
        mission: &Mission,
        index: usize,
        nav: &Nav,
        progress: &Progress,
    ) -> Result<Agent, String> {
        let mut a = Agent::new(mission, index);
        let v = &mission.vehicles[index];
        match (&mut a.kind, &v.role, &progress.progress) {
            (
                Kind::Leader { tracker, .. },
                Role::Leader(spec),
                RoleProgress::Leader {
                    next_waypoint,
                    waypoints,
                },
            ) => {
                let len = spec.waypoints.len();
                if *waypoints != len {
                    return Err(format!(
                        "it is for a plan of {waypoints} waypoints; {}'s has {len}",
                        v.id
                    ));
                }
                *tracker =
                    WaypointTracker::at(spec, v.start.pos, *next_waypoint).ok_or_else(|| {
                        format!("waypoint {next_waypoint} is beyond the plan's {len}")
                    })?;
                tracker.update(nav.pos);
            }
            (
                Kind::Follower {
                    spec,
                    lost_at,
                    estimator,
                    ..
                },
                _,
                RoleProgress::Follower {
                    leader_fix,
                    lost_at: held,
                },
            ) => {
                if let Some(f) = leader_fix {
                    let s = f.to_state(spec.leader_index as u16);
                    if !in_range(&s) {
                        return Err("its leader state is out of the codec's range".into());
                    }
                    a.separation.hear(&s);
                    if let Some(e) = estimator {
                        *e = MissionEstimator::resumed(mission, index, nav.t_s);
                        e.fuse(&s, nav.t_s, &a.current);
                    }
                }
                if let Some([e, n]) = *held {
                    if !(e.is_finite() && n.is_finite()) {
                        return Err("its hold point is not finite".into());
                    }
                    *lost_at = Some(Point::new(e, n));
                }
            }
            (_, role, p) => {
                let theirs = match p {
                    RoleProgress::Leader { .. } => "a leader's",
                    RoleProgress::Follower { .. } => "a follower's",
                };
                let mine = match role {
                    Role::Leader(_) => "leader",
                    Role::Follower(_) => "follower",
                };
                return Err(format!("it is {theirs} progress, and {} is a {mine}", v.id));
            }
        }
        // A leader on a planned path picks up its progress on the leg it was on: between
        // the waypoint before and the one it was steering to.
        if let Kind::Leader {
            tracker,
            path: Some((p, s)),
            ..
        } = &mut a.kind
        {
            let ws = p.waypoint_s();
            let i = tracker.index();
            let from = if i == 0 { 0.0 } else { ws[i - 1] };
            let to = ws.get(i).copied().unwrap_or(p.end_s() + 1e5);
            *s = p
                .project(nav.pos, 0.5 * (from + to), 0.5 * (to - from) + 50.0)
                .0;
        }
        a.frame_angle = a.leader_frame(nav.pos, nav.heading, None);
        Ok(a)
    }

    /// What this agent would persist now (see [`crate::progress`]): a leader's waypoint,
    /// a follower's last leader state and hold point.
    pub fn progress(&self) -> RoleProgress {
        match &self.kind {
            Kind::Leader {
                path: Some((p, s)),
                on_path: true,
                tracker,
                ..
            } => RoleProgress::Leader {
                next_waypoint: p.next_waypoint(*s),
                waypoints: tracker.plan_len(),
            },
            Kind::Leader { tracker, .. } => RoleProgress::Leader {
                next_waypoint: tracker.index(),
                waypoints: tracker.plan_len(),
            },
            Kind::Follower { lost_at, .. } => RoleProgress::Follower {
                leader_fix: self.leader_state().as_ref().map(Fix::of),
                lost_at: lost_at.map(|p| [p.e, p.n]),
            },
        }
    }

    pub fn is_leader(&self) -> bool {
        matches!(self.kind, Kind::Leader { .. })
    }

    /// The mission is aborted (its gateway took an abort, phase 5): from its next step on
    /// the agent commands `safety.on_end` (`hold` where the vehicle is then, or `stop`)
    /// and keeps it for the rest of the mission, whatever it hears.
    pub fn abort(&mut self) {
        self.abort_asked = true;
    }

    /// Whether it has taken an abort.
    pub fn is_aborted(&self) -> bool {
        self.aborted.is_some()
    }

    /// Takes a state received from the acoustic link: the newest one of each other
    /// vehicle of the mission is kept (one per vehicle), its leader's to follow and
    /// everyone's to keep clear of. A state not newer than the one held from its sender,
    /// its own, or one from outside the mission is ignored. Returns whether the state
    /// was taken.
    pub fn receive(&mut self, state: SharedState) -> bool {
        let taken = self.separation.hear(&state);
        if let (
            true,
            Kind::Follower {
                estimator: Some(e), ..
            },
        ) = (taken, &mut self.kind)
        {
            // Fused at its time of fix (or at the filter's time, if that is later).
            let at = e.time().max(state.t_fix_s);
            e.predict(at, &self.current);
            e.fuse(&state, at, &self.current);
        }
        taken
    }

    /// Takes a range its gateway measured from the frame of a state it accepted this
    /// tick, for the next [`Agent::step`] to fuse with that state (ignored without
    /// ranging, see [`Agent::own_estimate`]).
    pub fn ranged(&mut self, r: HeardRange) {
        if self.fix.is_some() {
            self.ranges.push(r);
        }
    }

    /// With ranging: a navigation report corrected by the ranges fused so far, and the
    /// estimate's uncertainty (one axis, m). `None` without ranging (its position is its
    /// navigation's).
    pub fn own_estimate(&self, nav: &Nav) -> Option<(Point, f64)> {
        self.fix.as_ref().map(|f| f.correct(nav.pos, nav.sd_m))
    }

    /// The ranges its last step took, and what became of each.
    pub fn fused_ranges(&self) -> &[FusedRange] {
        &self.fused
    }

    /// The newest state held from its leader (a follower's).
    fn leader_state(&self) -> Option<SharedState> {
        match &self.kind {
            Kind::Follower { spec, .. } => self.separation.latest(spec.leader_index).copied(),
            Kind::Leader { .. } => None,
        }
    }

    /// Age of the leader state in use at `now`: `None` before the first fix and once it
    /// is older than `leader_timeout_s` (lost: no state is in use). Never negative. With
    /// the mission estimator: the age of the newest state it fused, `None` once lost
    /// (its progress's standard deviation above [`LOST_SD_M`]).
    pub fn estimate_age(&self, now: f64) -> Option<f64> {
        if let Kind::Follower {
            estimator: Some(e), ..
        } = &self.kind
        {
            let age = (now - e.last_fix_s?).max(0.0);
            return (e.progress().1 <= LOST_SD_M).then_some(age);
        }
        match (&self.kind, self.leader_state()) {
            (Kind::Follower { spec, .. }, Some(s)) => {
                let age = (now - s.t_fix_s).max(0.0);
                (age <= spec.leader_timeout_s).then_some(age)
            }
            _ => None,
        }
    }

    /// One control step at `now` (phase 6 of the tick): first the states its gateway
    /// accepted this tick, in their order, then the guidance with the vehicle's own
    /// navigation. A state stamped more than `link.clock_skew_s` ahead of `now` (it would
    /// make every genuine state look old), older than `link.max_age_s`, or with values
    /// out of the codec's range is rejected and counted, never taken.
    pub fn step(&mut self, now: f64, nav: &Nav, accepted: &[SharedState]) -> Output {
        let mut ranges = std::mem::take(&mut self.ranges);
        for s in accepted {
            let window = s.t_fix_s <= now + self.clock_skew_s && now - s.t_fix_s <= self.max_age_s;
            if window && in_range(s) {
                self.receive(*s);
            } else {
                self.rejected_states += 1;
                ranges.retain(|r| (r.src, r.seq) != (s.src, s.seq));
            }
        }
        // A NaN time of fix is stale too.
        if nav.t_s > self.nav_newest_s || self.nav_newest_s.is_nan() {
            (self.nav_newest_s, self.nav_moved_at_s) = (nav.t_s, now);
        }
        let nav_stale = nav.t_s.is_nan() || now - self.nav_moved_at_s > self.nav_stale_after_s;
        let on_lost = self.on_lost;
        let last = self.leader_state();
        // The current from its own navigation; everything else from its position as the
        // ranges correct it.
        self.current.update(nav);
        // What its position may be off by against the truth, for the fence: in its
        // formation's frame (no anchor) the fused deviation is relative to its top
        // leader, whose own drift it shares, so the navigation's own deviation (which
        // states an absolute error like the top leader's) keeps the margin.
        let raw_sd_m = nav.sd_m;
        let fused;
        let nav = match &mut self.fix {
            Some(fix) => {
                fix.navigation(nav.t_s, nav.pos, nav.sd_m);
                self.fused.clear();
                for r in &ranges {
                    // Its state, as this step took it (one rejected took its range along).
                    if let Some(s) = accepted.iter().find(|s| (s.src, s.seq) == (r.src, r.seq)) {
                        // Its formation's frame is exact in itself (see
                        // `Mission::formation_frame`), whatever it states of the truth.
                        let framed;
                        let s = match self.frame_of {
                            Some(top) if top == s.src => {
                                framed = SharedState {
                                    sd_m: FRAME_SD_M,
                                    ..*s
                                };
                                &framed
                            }
                            _ => s,
                        };
                        self.fused.push(fuse_range(fix, r, s, nav.depth_m));
                    }
                }
                fused = Nav {
                    pos: fix.at(nav.pos),
                    sd_m: fix.sd_m(),
                    ..*nav
                };
                &fused
            }
            None => nav,
        };
        let fence_sd_m = match self.frame_of {
            Some(_) => raw_sd_m.max(nav.sd_m),
            None => nav.sd_m,
        };
        ranges.clear();
        self.ranges = ranges;
        let current = self.current.clone();
        let dt = self.last_step_s.map_or(0.0, |t| (now - t).clamp(0.0, 1.0));
        self.last_step_s = Some(now);
        let me = self.index as usize;
        // A leader's bearing to its waypoint, when it steers by it (its frame, too, for
        // the `paper` frame: taken once).
        let mut to_waypoint = None;
        let (heading, speed, formation, lost, mode) = match &mut self.kind {
            Kind::Leader {
                tracker,
                speed_mps,
                path,
                on_path,
                ..
            } => {
                tracker.update(nav.pos);
                let along = path.as_mut().map(|(p, s)| {
                    let (ps, d) = p.project(nav.pos, *s, PATH_WINDOW_M);
                    *s = ps;
                    (&*p, ps, d)
                });
                let (h, u) = match along {
                    Some((p, ps, d)) if *on_path => {
                        // Line of sight on its planned path: the tangent a little ahead
                        // (for the autopilot's lag), less the cross-track error over
                        // 10 m, then crabbed into the current.
                        let c = p.at(ps + PATH_LEAD_M).course - (d / PATH_LOS_M).atan();
                        let u = *speed_mps * p.speed_factor(ps);
                        (current.crab_heading(c, u), u)
                    }
                    _ => {
                        let c = tracker.course(nav.pos);
                        to_waypoint = Some(c);
                        (c, *speed_mps)
                    }
                };
                (h, u, None, false, SetpointMode::Track)
            }
            Kind::Follower {
                spec,
                plan,
                top_speed,
                hold_heading,
                lost_at,
                estimator,
                integral,
                speed_max,
            } => {
                // The estimator, run on to now: a plan to steer by from the start.
                let estimate = estimator.as_mut().map(|e| {
                    e.predict(now, &current);
                    let (_, sd) = e.progress();
                    (
                        e.slot(spec.leader_index, &current),
                        e.slot(me, &current),
                        e.last_fix_s,
                        sd,
                    )
                });
                let newest = match &estimate {
                    Some((.., fix, _)) => *fix,
                    None => last.map(|s| s.t_fix_s),
                };
                let fresh = newest.filter(|t| now - t <= spec.leader_timeout_s);
                // Lost: with the mission estimator, once its progress is too uncertain
                // to hold a slot by (whatever the time since a state: the plan carries
                // it); otherwise after `leader_timeout_s` without a leader state.
                let lost = match &estimate {
                    Some((.., fix, sd)) => fix.is_some() && *sd > LOST_SD_M,
                    None => newest.is_some() && fresh.is_none(),
                };
                // A lost follower told to continue keeps steering by its estimate.
                let steering = !lost || on_lost == SafetyAction::Continue;
                if !lost {
                    *lost_at = None;
                }
                // Its leader's estimated state and its own slot.
                let target: Option<(SlotEstimate, SlotEstimate, f64)> = match estimate {
                    Some((leader, slot, fix, _)) if steering => {
                        // Before the first fix its estimate is the plan's from the start.
                        Some((leader, slot, (now - fix.unwrap_or(0.0)).max(0.0)))
                    }
                    Some(_) => None,
                    None => last
                        .filter(|_| fresh.is_some() || on_lost == SafetyAction::Continue)
                        .map(|s| {
                            let est = predict(spec.predictor, plan.as_ref(), &s, now);
                            let vel = (
                                est.speed_mps * est.frame_angle.sin(),
                                est.speed_mps * est.frame_angle.cos(),
                            );
                            let leader = SlotEstimate {
                                pos: est.pos,
                                frame_angle: est.frame_angle,
                                vel,
                                speed_mps: est.speed_mps,
                            };
                            let slot = SlotEstimate {
                                pos: from_leader_frame(
                                    est.pos,
                                    est.frame_angle,
                                    spec.offset.0,
                                    spec.offset.1,
                                ),
                                ..leader
                            };
                            (leader, slot, est.age_s)
                        }),
                };
                // A turn inside, and what its navigation may be off by.
                let fence = self.fence.as_ref().map(|(f, c)| {
                    (
                        f.as_slice(),
                        *c,
                        self.fence_margin_m + RADIUS_95_SD * fence_sd_m,
                    )
                });
                match target {
                    Some((leader, slot, age)) => {
                        *hold_heading = None;
                        // A slot beyond the fence (or nearer its edge than a turn) is
                        // steered for at the nearest point a turn inside, sliding along
                        // the edge as the formation goes on: never out and back.
                        // Its planned weave moves the slot it steers for, not the one
                        // its figures (and its own view of its error) are against.
                        let steer = spec
                            .weave
                            .map_or(spec.offset, |w| w.offset_at(spec.offset, now));
                        let slot = match spec.weave {
                            Some(w) => weave_slot(&slot, leader.frame_angle, spec.offset, w, now),
                            None => slot,
                        };
                        let slot = match fence {
                            Some((f, c, margin)) => slot_inside(f, c, &slot, margin),
                            None => slot,
                        };
                        let (ex, ey) =
                            formation_error(leader.pos, leader.frame_angle, spec.offset, nav.pos);
                        let (sx, sy) =
                            formation_error(leader.pos, leader.frame_angle, steer, nav.pos);
                        let (h, u) = match spec.guidance {
                            Guidance::Shoal {
                                kp,
                                ki,
                                max_correction_mps,
                            } => guidance::shoal_command(
                                (kp, ki, max_correction_mps),
                                &slot,
                                nav.pos,
                                current.c,
                                integral,
                                dt,
                                *speed_max,
                            ),
                            _ => guidance::command(
                                &spec.guidance,
                                leader.frame_angle,
                                leader.speed_mps,
                                sx,
                                sy,
                            ),
                        };
                        self.frame_angle = leader.frame_angle;
                        self.reference = Some((leader.frame_angle, leader.speed_mps));
                        let view = FormationView {
                            ex,
                            ey,
                            estimate_age_s: age,
                            leader: leader.pos,
                            slot: slot.pos,
                        };
                        (h, u, Some(view), lost, SetpointMode::Track)
                    }
                    None if lost => {
                        // Lost (no state for leader_timeout_s): `on_lost`, until a fix
                        // returns. It has no frame to give its own followers.
                        self.reference = None;
                        *integral = ShoalIntegral::default();
                        let mode = match on_lost {
                            SafetyAction::Stop => SetpointMode::Stop,
                            _ => SetpointMode::Hold(*lost_at.get_or_insert(nav.pos)),
                        };
                        (nav.heading, 0.0, None, true, mode)
                    }
                    None => {
                        // Before the first fix: hold the current heading at the top
                        // leader's mission speed until it comes.
                        self.reference = None;
                        let h = *hold_heading.get_or_insert(nav.heading);
                        (h, *top_speed, None, false, SetpointMode::Track)
                    }
                }
            }
        };
        // A leader's frame from where it now is along its plan.
        if self.is_leader() {
            self.frame_angle = self.leader_frame(nav.pos, nav.heading, to_waypoint);
        }
        // A vehicle whose own navigation has gone stale is stopped: nothing it would
        // steer by can be trusted.
        let mode = if nav_stale { SetpointMode::Stop } else { mode };
        // Its mission estimator predicts the neighbours of its formation for the
        // separation it keeps: at their slots, off them by what each was off when
        // heard, closing at its law's largest correction.
        if let (
            SetpointMode::Track,
            Kind::Follower {
                estimator: Some(e), ..
            },
        ) = (mode, &self.kind)
        {
            let sep = &self.separation;
            let mut preds = std::mem::take(&mut self.preds);
            preds.clear();
            preds.extend(
                sep.heard()
                    .filter(|st| e.has(st.src as usize))
                    .filter(|st| {
                        let age = (now - st.t_fix_s).max(0.0);
                        st.pos
                            .within(nav.pos, NEIGHBOUR_RADIUS_M + 2.0 * st.speed_mps * age)
                    })
                    .map(|st| {
                        let j = st.src as usize;
                        let age = (now - st.t_fix_s).max(0.0);
                        let (slot, then, vel) = e.slot_now_and_then(j, age, &current);
                        let (pos, vel) =
                            closing_on_slot(st.pos, then, slot, vel, sep.closing_mps(j), age);
                        (j, pos, vel)
                    }),
            );
            self.separation.set_predictions(preds.iter().copied());
            self.preds = preds;
        }
        // Clear of every vehicle it hears, then inside the fence (the fence wins).
        let (heading, speed) = match mode {
            SetpointMode::Track => {
                self.separation
                    .keep_clear(now, nav, self.frame_angle, heading, speed)
            }
            _ => (heading, speed),
        };
        let heading = self.keep_inside(nav, fence_sd_m, heading);
        let mut setpoint = Setpoint {
            t_s: now,
            heading,
            speed_mps: speed,
            mode,
            depth_m: self.depth_m,
            valid_until_s: match mode {
                SetpointMode::Track => now + self.setpoint_ttl_s,
                _ => f64::INFINITY,
            },
        };
        // Aborted: `on_end`, taken where the vehicle was at its first step after the
        // abort, overrides everything above for the rest of the mission (the formation
        // view and the lost state are still reported).
        if self.abort_asked && self.aborted.is_none() {
            self.aborted = Some(self.on_end_setpoint(now, nav));
        }
        if let Some(a) = self.aborted {
            setpoint = Setpoint { t_s: now, ..a };
        }
        self.commanded_speed = setpoint.speed_mps;
        Output {
            setpoint,
            formation,
            lost,
            estimate_age_s: self.estimate_age(now),
            estimate_sd_m: match &self.kind {
                Kind::Follower {
                    estimator: Some(e), ..
                } => Some(e.progress().1),
                _ => None,
            },
            nav_stale,
            rejected_states: self.rejected_states,
            aborted: self.aborted.is_some(),
            own: self.fix.is_some().then_some((nav.pos, nav.sd_m)),
        }
    }

    /// The heading to steer instead of `heading` so that the vehicle stays in its
    /// operating area: outside it (a current, a bad fix), or with the point
    /// `FENCE_LOOKAHEAD_M` ahead outside it, it heads for the fence's centroid (inward
    /// for a convex fence), its position off by a deviation of `sd_m` against the
    /// truth. Without a fence, `heading` as it is.
    fn keep_inside(&self, nav: &Nav, sd_m: f64, heading: f64) -> f64 {
        let Some((fence, centroid)) = &self.fence else {
            return heading;
        };
        let ahead = nav.pos.advance(heading, FENCE_LOOKAHEAD_M);
        // Inside with room for what its position may be off by, `sd_m` (the 2-D 95 %
        // radius of that deviation; none for a navigation that states none).
        let room = RADIUS_95_SD * sd_m;
        let inside = |p: Point| {
            inside_polygon(fence, p)
                && (room <= 0.0
                    || nearest_on_boundary(fence, p).is_some_and(|b| p.distance(b) >= room))
        };
        if inside(nav.pos) && inside(ahead) {
            heading
        } else {
            bearing(nav.pos, *centroid)
        }
    }

    /// The setpoint it leaves its vehicle with at the end of the mission, or when its
    /// process is told to stop: `safety.on_end`, to hold where the vehicle is or to stop
    /// (after an abort: the one it took then, holding where it was). Neither expires:
    /// the frontseat keeps it without the agent.
    pub fn end_setpoint(&self, now: f64, nav: &Nav) -> Setpoint {
        match self.aborted {
            Some(a) => Setpoint { t_s: now, ..a },
            None => self.on_end_setpoint(now, nav),
        }
    }

    fn on_end_setpoint(&self, now: f64, nav: &Nav) -> Setpoint {
        Setpoint {
            t_s: now,
            heading: nav.heading,
            speed_mps: 0.0,
            mode: match self.on_end {
                SafetyAction::Stop => SetpointMode::Stop,
                _ => SetpointMode::Hold(nav.pos),
            },
            // A hold keeps its depth; a stop surfaces.
            depth_m: self.depth_m,
            valid_until_s: f64::INFINITY,
        }
    }

    /// The state this vehicle would broadcast at control tick `tick` (time of fix
    /// `now`) from its navigation: phase 2 of the tick, before [`Agent::step`]. It
    /// changes nothing, so asking for it or not never changes the run. Its sequence
    /// number is the tick: one rule for both runtimes and across restarts.
    ///
    /// Its heading and speed are what its followers dead-reckon it by. A leader sends its
    /// own heading and commanded speed. A follower that follows sends the formation's
    /// motion: the frame course and its leader's speed, not its own heading and corrected
    /// speed, which are transients; dead-reckoning a correction for a whole period would
    /// overshoot, and the overshoot would grow down a chain. A follower without a usable
    /// leader state (before its first fix, or lost) has no frame to give and sends
    /// nothing: `None`.
    pub fn broadcast(&self, tick: u64, now: f64, nav: &Nav) -> Option<SharedState> {
        let fused;
        let nav = match self.own_estimate(nav) {
            Some((pos, sd_m)) => {
                fused = Nav { pos, sd_m, ..*nav };
                &fused
            }
            None => nav,
        };
        let frame_angle = match &self.kind {
            Kind::Leader {
                frame: Frame::Path,
                path: Some((p, s)),
                ..
            } => p.at(p.project(nav.pos, *s, PATH_WINDOW_M).0).course,
            Kind::Leader {
                frame: Frame::Heading,
                ..
            } => nav.heading,
            Kind::Leader { tracker, .. } => {
                // The waypoint it would switch to at this position, as `step` will.
                let mut t = tracker.clone();
                t.update(nav.pos);
                t.course(nav.pos)
            }
            Kind::Follower { .. } if self.reference.is_none() => return None,
            Kind::Follower { .. } => self.frame_angle,
        };
        Some(SharedState {
            src: self.index,
            seq: tick as u32,
            t_fix_s: now,
            pos: nav.pos,
            heading: self.reference.map_or(nav.heading, |r| r.0),
            speed_mps: self.reference.map_or(self.commanded_speed, |r| r.1),
            frame_angle,
            depth_m: nav.depth_m,
            sd_m: nav.sd_m,
        })
    }
}

/// The slot a follower with a planned weave `w` steers for at `now`: `slot` (its
/// planned `offset` in its leader's frame, whose angle is `frame_angle`) moved by the
/// weave, and the weave's own velocity added to the slot's, so the guidance feeds it
/// forward instead of lagging a moving target.
pub fn weave_slot(
    slot: &SlotEstimate,
    frame_angle: f64,
    offset: (f64, f64),
    w: Weave,
    now: f64,
) -> SlotEstimate {
    let o = Point::new(0.0, 0.0);
    let (x, y) = w.offset_at(offset, now);
    let d = from_leader_frame(o, frame_angle, x - offset.0, y - offset.1);
    let (vx, vy) = w.velocity_at(offset, now);
    let v = from_leader_frame(o, frame_angle, vx, vy);
    SlotEstimate {
        pos: Point::new(slot.pos.e + d.e, slot.pos.n + d.n),
        vel: (slot.vel.0 + v.e, slot.vel.1 + v.n),
        ..*slot
    }
}

/// The slot to steer for instead of `slot` so that it lies at least `margin` inside the
/// fence `fence` (whose corners' mean is `centroid`, as the agent keeps it): unchanged
/// when it already does; otherwise the nearest point of the fence's edge moved `margin`
/// inward, its velocity along that edge only (so a follower
/// whose slot runs outside holds the inside track beside it, and slides along with the
/// formation). For a convex fence the point is inside; near a reflex corner it may lie
/// nearer another edge, which the lookahead of `keep_inside` still guards.
pub fn slot_inside(
    fence: &[Point],
    centroid: Point,
    slot: &SlotEstimate,
    margin: f64,
) -> SlotEstimate {
    let Some(b) = nearest_on_boundary(fence, slot.pos) else {
        return *slot;
    };
    let inside = inside_polygon(fence, slot.pos);
    let d = slot.pos.distance(b);
    if inside && d >= margin {
        return *slot;
    }
    // The inward normal at the edge: from the slot to the edge when outside, from the
    // edge to the slot when inside; on the edge itself, towards the fence's middle.
    let (ne, nn) = if d > 1e-9 {
        let s = if inside { 1.0 } else { -1.0 };
        (s * (slot.pos.e - b.e) / d, s * (slot.pos.n - b.n) / d)
    } else {
        let l = b.distance(centroid).max(1e-9);
        ((centroid.e - b.e) / l, (centroid.n - b.n) / l)
    };
    let across = slot.vel.0 * ne + slot.vel.1 * nn;
    SlotEstimate {
        pos: Point::new(b.e + margin * ne, b.n + margin * nn),
        vel: (slot.vel.0 - across * ne, slot.vel.1 - across * nn),
        ..*slot
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_core::Point;

    use crate::fixtures::CHAIN_3 as MISSION;

    #[test]
    fn a_slot_beyond_the_fence_is_held_a_margin_inside_sliding_along_the_edge() {
        let fence = [
            Point::new(0.0, 0.0),
            Point::new(1000.0, 0.0),
            Point::new(1000.0, 500.0),
            Point::new(0.0, 500.0),
        ];
        let mid = Point::new(500.0, 250.0);
        let slot = |e, n, vel| SlotEstimate {
            pos: Point::new(e, n),
            frame_angle: 0.0,
            vel,
            speed_mps: 1.5,
        };
        // 30 m beyond the south edge, moving east and south: held 17 m inside, east only.
        let s = slot_inside(&fence, mid, &slot(400.0, -30.0, (1.5, -0.5)), 17.0);
        assert!(s.pos.distance(Point::new(400.0, 17.0)) < 1e-9, "{s:?}");
        assert!(
            (s.vel.0 - 1.5).abs() < 1e-12 && s.vel.1.abs() < 1e-12,
            "{s:?}"
        );
        // Inside but nearer the edge than the margin: pushed in to it.
        let s = slot_inside(&fence, mid, &slot(400.0, 5.0, (1.5, 0.0)), 17.0);
        assert!(s.pos.distance(Point::new(400.0, 17.0)) < 1e-9, "{s:?}");
        // Well inside: as it was.
        let inner = slot(400.0, 200.0, (1.5, -0.5));
        assert_eq!(slot_inside(&fence, mid, &inner, 17.0), inner);
        // Beyond a corner: held inside along the diagonal.
        let s = slot_inside(&fence, mid, &slot(-30.0, -40.0, (0.0, 0.0)), 10.0);
        assert!(inside_polygon(&fence, s.pos), "{s:?}");
    }

    fn nav(t: f64, e: f64, n: f64, heading_deg: f64) -> Nav {
        Nav {
            t_s: t,
            pos: Point::new(e, n),
            heading: heading_deg.to_radians(),
            speed_mps: 1.5,
            sd_m: 0.0,
            depth_m: 0.0,
        }
    }

    #[test]
    fn leader_steers_to_its_waypoints_and_broadcasts_its_frame() {
        let m = Mission::parse(MISSION).unwrap();
        let mut a = Agent::new(&m, 0);
        let out = a.step(0.0, &nav(0.0, 0.0, 0.0, 90.0), &[]);
        assert!((out.setpoint.heading.to_degrees() - 90.0).abs() < 1e-9);
        assert_eq!(out.setpoint.speed_mps, 1.5);
        assert!(out.formation.is_none());
        // Past the first waypoint: heads north, broadcasts a north frame.
        let s = a
            .broadcast(2000, 200.0, &nav(200.0, 297.0, 0.0, 90.0))
            .unwrap();
        assert!(s.frame_angle.abs() < 0.01);
        assert_eq!(
            (s.src, s.seq, s.t_fix_s, s.speed_mps),
            (0, 2000, 200.0, 1.5)
        );
    }

    #[test]
    fn follower_holds_heading_before_first_fix_then_follows() {
        let m = Mission::parse(MISSION).unwrap();
        let mut f = Agent::new(&m, 1);
        let out = f.step(0.0, &nav(0.0, -20.0, 30.0, 80.0), &[]);
        assert!((out.setpoint.heading.to_degrees() - 80.0).abs() < 1e-9);
        assert_eq!(out.setpoint.speed_mps, 1.5);
        assert!(out.formation.is_none() && !out.lost);

        let l = Agent::new(&m, 0);
        let s = l.broadcast(0, 0.0, &nav(0.0, 0.0, 0.0, 90.0)).unwrap();
        assert!(f.receive(s));
        // Exactly in its slot: no correction.
        let out = f.step(0.0, &nav(0.0, -20.0, 30.0, 90.0), &[]);
        let v = out.formation.unwrap();
        assert!(v.ex.abs() < 1e-9 && v.ey.abs() < 1e-9);
        assert!((out.setpoint.heading.to_degrees() - 90.0).abs() < 1e-9);
        assert!((out.setpoint.speed_mps - 1.5).abs() < 1e-12);
        // 10 s later, dead reckoning moves the slot 15 m east: the follower is behind.
        let out = f.step(10.0, &nav(10.0, -20.0, 30.0, 90.0), &[]);
        let v = out.formation.unwrap();
        assert!((v.ex + 15.0).abs() < 1e-9 && v.estimate_age_s == 10.0);
        assert!(out.setpoint.speed_mps > 1.5);
        // A stale state is not taken; another vehicle's is (to keep clear of), but the
        // formation stays on the leader's.
        assert!(!f.receive(s));
        let mut other = s;
        other.src = 2;
        other.t_fix_s = 5.0;
        assert!(f.receive(other));
        assert_eq!(f.estimate_age(10.0), Some(10.0));
    }

    #[test]
    fn states_out_of_the_time_window_or_range_are_rejected_and_counted() {
        // Defaults: max_age_s 60, clock_skew_s 1; the step is at t = 100.
        let m = Mission::parse(MISSION).unwrap();
        let l = Agent::new(&m, 0);
        let good = l.broadcast(99, 99.0, &nav(99.0, 10.0, 0.0, 90.0)).unwrap();
        let with = |f: fn(&mut SharedState)| {
            let mut s = good;
            f(&mut s);
            s
        };
        let cases: [(&str, SharedState, bool); 11] = [
            ("genuine", good, true),
            ("within the skew", with(|s| s.t_fix_s = 100.9), true),
            ("an hour ahead", with(|s| s.t_fix_s = 3700.0), false),
            ("older than max_age", with(|s| s.t_fix_s = 39.0), false),
            ("non-finite time", with(|s| s.t_fix_s = f64::NAN), false),
            (
                "non-finite heading",
                with(|s| s.heading = f64::INFINITY),
                false,
            ),
            (
                "non-finite frame",
                with(|s| s.frame_angle = f64::NAN),
                false,
            ),
            ("east beyond the wire", with(|s| s.pos.e = 60_000.0), false),
            (
                "north beyond the wire",
                with(|s| s.pos.n = -60_000.0),
                false,
            ),
            ("too fast", with(|s| s.speed_mps = 11.0), false),
            ("negative speed", with(|s| s.speed_mps = -0.5), false),
        ];
        for (what, st, taken) in cases {
            let mut f = Agent::new(&m, 1);
            let out = f.step(100.0, &nav(100.0, -20.0, 30.0, 90.0), &[st]);
            assert_eq!(out.formation.is_some(), taken, "{what}");
            assert_eq!(out.rejected_states, u64::from(!taken), "{what}");
        }
        // A future-stamped state does not lock out the genuine ones after it.
        let mut f = Agent::new(&m, 1);
        let far = with(|s| s.t_fix_s = 3700.0);
        let out = f.step(100.0, &nav(100.0, -20.0, 30.0, 90.0), &[far, good]);
        assert_eq!(out.rejected_states, 1);
        assert_eq!(out.estimate_age_s, Some(1.0));
    }

    #[test]
    fn a_navigation_feed_that_stops_moving_is_stale_however_late_it_runs() {
        let m = Mission::parse(MISSION).unwrap();
        let cp = m.sim.control_period_s;
        for i in 0..2 {
            // Five ticks behind but moving on every tick (a high warp's latency): fresh.
            let mut a = Agent::new(&m, i);
            for k in 0..20 {
                let now = 100.0 + k as f64 * cp;
                let out = a.step(now, &nav(now - 5.0 * cp, 0.0, 0.0, 90.0), &[]);
                assert!(!out.nav_stale, "vehicle {i}, tick {k}");
            }
            // Frozen at 101.9 s: stale once it has not moved for longer than the
            // threshold (the setpoint's 5 s here), not a few ticks late.
            let th = nav_stale_after_s(&m);
            assert_eq!(th, 5.0);
            let t_frozen = 100.0 + 19.0 * cp - 5.0 * cp;
            for k in 1..=55u32 {
                let now = 100.0 + (19 + k) as f64 * cp;
                let out = a.step(now, &nav(t_frozen, 0.0, 0.0, 90.0), &[]);
                if k <= 49 {
                    assert!(!out.nav_stale, "vehicle {i}, {k} ticks frozen");
                }
                if k >= 51 {
                    assert!(out.nav_stale, "vehicle {i}, {k} ticks frozen");
                }
            }
            // A NaN time is stale at once.
            let out = a.step(103.0, &nav(f64::NAN, 0.0, 0.0, 90.0), &[]);
            assert!(out.nav_stale);
        }
    }

    #[test]
    fn a_follower_that_leads_broadcasts_the_frame_it_follows() {
        let m = Mission::parse(MISSION).unwrap();
        let l = Agent::new(&m, 0);
        let mut f = Agent::new(&m, 1);
        let ls = l.broadcast(0, 0.0, &nav(0.0, 0.0, 0.0, 90.0)).unwrap();
        f.receive(ls);
        let out = f.step(0.0, &nav(0.0, -25.0, 30.0, 90.0), &[]);
        let fs = f.broadcast(0, 0.0, &nav(0.0, -25.0, 30.0, 90.0)).unwrap();
        assert_eq!(fs.src, 1);
        assert_eq!(fs.frame_angle, ls.frame_angle);
        // 5 m behind its slot it commands more speed, but broadcasts the formation's
        // motion: its leader's course and speed.
        assert!(out.setpoint.speed_mps > ls.speed_mps);
        assert_eq!((fs.heading, fs.speed_mps), (ls.frame_angle, ls.speed_mps));
        let mut g = Agent::new(&m, 2);
        assert!(g.receive(fs));
        let mut later = ls;
        later.t_fix_s = 5.0;
        assert!(g.receive(later), "kept, to keep clear of");
        assert_eq!(
            g.estimate_age(6.0),
            Some(6.0),
            "auv3 follows auv2, not auv1"
        );
    }

    /// auv3 (timeout 50 s) with a fix from auv2 at 0 s, stepped at 50 s (not lost)
    /// and at 50.1 s (lost) from (0, 0) heading 33°; then a fix at 51 s.
    fn lose_and_rejoin(on_lost: &str) -> (Output, Output, Output, Option<SharedState>) {
        let m = Mission::parse(&format!("{MISSION}\n[safety]\non_lost = \"{on_lost}\"\n")).unwrap();
        let mut f = Agent::new(&m, 2);
        let mut auv2 = Agent::new(&m, 1);
        // auv2 has no fix yet: it has no frame to give and sends nothing.
        assert_eq!(auv2.broadcast(0, 0.0, &nav(0.0, -20.0, 30.0, 90.0)), None);
        let ls = Agent::new(&m, 0)
            .broadcast(0, 0.0, &nav(0.0, 0.0, 0.0, 90.0))
            .unwrap();
        auv2.step(0.0, &nav(0.0, -20.0, 30.0, 90.0), &[ls]);
        let mut s = auv2
            .broadcast(0, 0.0, &nav(0.0, -20.0, 30.0, 90.0))
            .unwrap();
        let before = f.step(50.0, &nav(50.0, 0.0, 0.0, 33.0), &[s]);
        let lost = f.step(50.1, &nav(50.1, 0.0, 0.0, 33.0), &[]);
        let sent = f.broadcast(501, 50.1, &nav(50.1, 0.0, 0.0, 33.0));
        s.t_fix_s = 51.0;
        let back = f.step(51.0, &nav(51.0, 5.0, 5.0, 33.0), &[s]);
        (before, lost, back, sent)
    }

    #[test]
    fn a_lost_follower_takes_on_lost_and_rejoins_when_a_fix_returns() {
        for on_lost in ["hold", "stop", "continue"] {
            let (before, lost, back, sent) = lose_and_rejoin(on_lost);
            assert!(!before.lost && before.setpoint.mode == SetpointMode::Track);
            assert!(lost.lost, "{on_lost}: lost after leader_timeout_s");
            match on_lost {
                "hold" => {
                    assert_eq!(lost.setpoint.mode, SetpointMode::Hold(Point::new(0.0, 0.0)));
                    assert_eq!(
                        lost.setpoint.valid_until_s,
                        f64::INFINITY,
                        "hold never expires"
                    );
                }
                "stop" => assert_eq!(lost.setpoint.mode, SetpointMode::Stop),
                _ => {
                    // Keeps steering by its estimate, and keeps reporting it.
                    assert_eq!(lost.setpoint.mode, SetpointMode::Track);
                    assert!(lost.formation.is_some() && lost.setpoint.speed_mps > 0.0);
                }
            }
            if on_lost != "continue" {
                assert!(lost.formation.is_none(), "{on_lost}: no estimate in use");
                assert_eq!(
                    sent, None,
                    "a lost follower has no frame to give its followers"
                );
            }
            assert!(
                !back.lost && back.setpoint.mode == SetpointMode::Track,
                "{on_lost}: rejoined"
            );
            assert!(back.formation.is_some());
        }
    }

    #[test]
    fn guidance_never_steers_out_of_the_geofence_and_an_outsider_heads_back_in() {
        // A 200 m square around the leader's start; its centroid is (100, 0).
        let fence =
            "[safety]\ngeofence = [[0.0, -100.0], [200.0, -100.0], [200.0, 100.0], [0.0, 100.0]]\n";
        let m = Mission::parse(&format!(
            "{}\n{fence}",
            MISSION.replace(
                "[[300.0, 0.0], [300.0, 400.0]]",
                "[[150.0, 0.0], [150.0, 50.0]]"
            )
        ))
        .unwrap();
        let mut a = Agent::new(&m, 0);
        // In the middle, heading for its waypoint: as it was.
        let out = a.step(0.0, &nav(0.0, 100.0, 0.0, 90.0), &[]);
        assert!((out.setpoint.heading.to_degrees() - 90.0).abs() < 1e-6);
        // 10 m outside the west edge: back in, towards the centroid (east).
        let out = a.step(0.1, &nav(0.1, -10.0, 0.0, 270.0), &[]);
        assert!((out.setpoint.heading.to_degrees() - 90.0).abs() < 1e-6);
        // Inside, 20 m from the south edge, holding its southward heading before its
        // first fix: the point 30 m ahead is outside, so it turns for the centroid.
        let mut b = Agent::new(&m, 1);
        let out = b.step(0.0, &nav(0.0, 100.0, -80.0, 180.0), &[]);
        let h = out.setpoint.heading.to_degrees();
        assert!(
            !(1e-6..=359.999).contains(&h),
            "due north to (100, 0), got {h}"
        );
    }

    #[test]
    fn a_follower_keeps_clear_of_a_vehicle_that_is_not_its_leader() {
        // auv3 follows auv2; auv1 (not its leader) has stopped 12 m ahead of it.
        let m = Mission::parse(MISSION).unwrap();
        let at = nav(10.0, 88.0, 0.0, 90.0);
        let auv2 = SharedState {
            src: 1,
            seq: 100,
            t_fix_s: 10.0,
            pos: Point::new(108.0, 30.0),
            heading: 90f64.to_radians(),
            speed_mps: 1.5,
            frame_angle: 90f64.to_radians(),
            depth_m: 0.0,
            sd_m: 0.0,
        };
        let auv1 = SharedState {
            src: 0,
            pos: Point::new(100.0, 0.0),
            speed_mps: 0.0,
            ..auv2
        };
        let alone = Agent::new(&m, 2).step(10.0, &at, &[auv2]);
        let near = Agent::new(&m, 2).step(10.0, &at, &[auv2, auv1]);
        assert_eq!(near.formation, alone.formation, "it still follows auv2");
        assert!(
            near.setpoint.speed_mps < alone.setpoint.speed_mps,
            "{} < {}",
            near.setpoint.speed_mps,
            alone.setpoint.speed_mps
        );
        // 40 m away: not a bit of difference.
        let far = nav(10.0, 60.0, 0.0, 90.0);
        let alone = Agent::new(&m, 2).step(10.0, &far, &[auv2]);
        let near = Agent::new(&m, 2).step(10.0, &far, &[auv2, auv1]);
        assert_eq!(near.setpoint, alone.setpoint);
    }

    #[test]
    fn the_mission_estimators_uncertainty_is_reported_grows_without_fixes_and_shrinks_with_one() {
        let text = MISSION
            .replace("turns = \"waypoint\"\nframe = \"paper\"", "")
            .replace("predictor = \"dead-reckoning\"", "predictor = \"mission\"");
        let m = Mission::parse(&text).unwrap();
        let l = Agent::new(&m, 0);
        let mut f = Agent::new(&m, 1);
        let sd0 = f
            .step(0.0, &nav(0.0, -20.0, 30.0, 90.0), &[])
            .estimate_sd_m
            .expect("the mission estimator reports its uncertainty");
        let sd1 = f
            .step(100.0, &nav(100.0, 130.0, 30.0, 90.0), &[])
            .estimate_sd_m
            .unwrap();
        assert!(
            sd1 > sd0,
            "{sd1} after 100 s without a fix, {sd0} at the start"
        );
        let ls = l
            .broadcast(1000, 100.0, &nav(100.0, 150.0, 0.0, 90.0))
            .unwrap();
        let out = f.step(100.1, &nav(100.1, 130.1, 30.0, 90.0), &[ls]);
        let sd2 = out.estimate_sd_m.unwrap();
        assert!(
            sd2 < 0.5 * sd1 && sd2 < 1.5,
            "{sd2} after its leader's fix, {sd1} before"
        );
        // The other predictors have no such figure.
        let mut d = Agent::new(&Mission::parse(MISSION).unwrap(), 1);
        assert_eq!(
            d.step(0.0, &nav(0.0, -20.0, 30.0, 90.0), &[]).estimate_sd_m,
            None
        );
    }

    #[test]
    fn stale_navigation_stops_the_vehicle() {
        let m = Mission::parse(MISSION).unwrap();
        let mut a = Agent::new(&m, 0);
        let out = a.step(9.0, &nav(9.0, 0.0, 0.0, 90.0), &[]);
        assert_eq!(out.setpoint.mode, SetpointMode::Track);
        // The feed froze at 9 s: a second later still steering, six seconds later
        // stopped.
        let out = a.step(10.0, &nav(9.0, 0.0, 0.0, 90.0), &[]);
        assert!(!out.nav_stale);
        let out = a.step(15.0, &nav(9.0, 0.0, 0.0, 90.0), &[]);
        assert!(out.nav_stale);
        assert_eq!(out.setpoint.mode, SetpointMode::Stop);
        let out = a.step(15.1, &nav(15.1, 0.0, 0.0, 90.0), &[]);
        assert_eq!(out.setpoint.mode, SetpointMode::Track);
    }

    #[test]
    fn a_resumed_leader_picks_its_leg_from_where_it_is() {
        let m = Mission::parse(MISSION).unwrap();
        let mut a = Agent::resume(&m, 0, &nav(250.0, 301.0, 80.0, 0.0));
        let out = a.step(250.0, &nav(250.0, 301.0, 80.0, 0.0), &[]);
        assert!(
            out.setpoint.heading.to_degrees() > 359.0 || out.setpoint.heading.to_degrees() < 1.0
        );
        let s = a
            .broadcast(2500, 250.0, &nav(250.0, 301.0, 80.0, 0.0))
            .unwrap();
        assert_eq!(
            s.seq, 2500,
            "numbered by its tick, so it keeps increasing across a restart"
        );
    }

    #[test]
    fn an_abort_takes_on_end_where_the_vehicle_is_and_keeps_it() {
        for (on_end, want) in [("hold", "hold"), ("stop", "stop")] {
            let m =
                Mission::parse(&format!("{MISSION}\n[safety]\non_end = \"{on_end}\"\n")).unwrap();
            // A follower with a fresh leader state, steering in formation.
            let l = Agent::new(&m, 0);
            let mut f = Agent::new(&m, 1);
            let s = l.broadcast(0, 0.0, &nav(0.0, 0.0, 0.0, 90.0)).unwrap();
            let out = f.step(0.0, &nav(0.0, -25.0, 30.0, 90.0), &[s]);
            assert_eq!(
                (out.setpoint.mode, out.aborted),
                (SetpointMode::Track, false)
            );
            // Aborted: on_end from the next step, where it is then.
            f.abort();
            assert!(!f.is_aborted(), "taken at its next step");
            let out = f.step(0.1, &nav(0.1, -24.9, 30.0, 90.0), &[]);
            assert!(out.aborted && f.is_aborted());
            assert_eq!(out.setpoint.mode.name(), want);
            assert_eq!(out.setpoint.speed_mps, 0.0);
            assert_eq!(out.setpoint.valid_until_s, f64::INFINITY);
            if want == "hold" {
                assert_eq!(
                    out.setpoint.mode,
                    SetpointMode::Hold(Point::new(-24.9, 30.0))
                );
            }
            // Fresh leader states, a drift, a stale feed, the mission's end: on_end, at
            // the same point, whatever comes.
            let s2 = l.broadcast(500, 50.0, &nav(50.0, 75.0, 0.0, 90.0)).unwrap();
            for (t, e) in [(50.0, -10.0), (60.0, 5.0), (61.0, 5.0)] {
                let out = f.step(t, &nav(t.min(60.0), e, 40.0, 45.0), &[s2]);
                assert_eq!(out.setpoint.mode.name(), want, "at {t}");
                assert_eq!(out.setpoint.t_s, t);
                if want == "hold" {
                    assert_eq!(
                        out.setpoint.mode,
                        SetpointMode::Hold(Point::new(-24.9, 30.0))
                    );
                }
            }
            let end = f.end_setpoint(99.9, &nav(99.9, 5.0, 40.0, 45.0));
            assert_eq!(end.mode.name(), want);
            if want == "hold" {
                assert_eq!(end.mode, SetpointMode::Hold(Point::new(-24.9, 30.0)));
            }
        }
        // An aborted leader holds, and tells its followers it is not moving.
        let m = Mission::parse(MISSION).unwrap();
        let mut a = Agent::new(&m, 0);
        a.abort();
        let out = a.step(5.0, &nav(5.0, 7.5, 0.0, 90.0), &[]);
        assert_eq!(out.setpoint.mode, SetpointMode::Hold(Point::new(7.5, 0.0)));
        let s = a.broadcast(51, 5.1, &nav(5.1, 7.6, 0.0, 90.0)).unwrap();
        assert_eq!(s.speed_mps, 0.0);
    }
}
