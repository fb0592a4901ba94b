//! A top leader's planned path with turns: its waypoint plan from its start position,
//! with a circular arc or a smooth turn (curvature ramped up and down, see
//! [`Path::with_ramps`]) at every interior waypoint, parametrised by arc length `s`.
//!
//! A leader with `turns = "formation"` follows it (see `shoal_agent::path`), every
//! follower predicts its formation along it (the `mission` predictor), and the run
//! record takes its tangent as the formation frame. After the final waypoint the path
//! goes on along the final leg's course, as a leader holds it.

use crate::geometry::{bearing, wrap_2pi, wrap_pi, Point};
use crate::mission::{Mission, Role, Turns};

/// Beyond the final waypoint the path goes on this far (m): further than any mission.
const TAIL_M: f64 = 1.0e7;

/// Shorter ramps than this make a circular arc instead (m).
const MIN_RAMP_M: f64 = 1.0;

/// Spacing of a smooth turn's tabulated points (m).
const KNOT_M: f64 = 0.5;

/// The smooth step of a smooth turn's curvature: 0 at 0, 1 at 1, its first three
/// derivatives 0 at both ends.
fn step7(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * x * (35.0 + x * (-84.0 + x * (70.0 - 20.0 * x)))
}

/// The integral of [`step7`] from 0 to `x` (1/2 at 1).
fn step7_integral(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * x * x * x * (7.0 + x * (-14.0 + x * (10.0 - 2.5 * x)))
}

/// A smooth turn's curvature share (0 to 1) and turned angle over its peak curvature
/// (m) at `u` along it.
fn smooth_profile(ramp: f64, hold: f64, u: f64) -> (f64, f64) {
    if ramp <= 0.0 {
        return (1.0, u.clamp(0.0, hold));
    }
    if u < ramp {
        (step7(u / ramp), ramp * step7_integral(u / ramp))
    } else if u < ramp + hold {
        (1.0, 0.5 * ramp + (u - ramp))
    } else {
        let x = ((u - ramp - hold) / ramp).min(1.0);
        (
            step7(1.0 - x),
            0.5 * ramp + hold + ramp * (0.5 - step7_integral(1.0 - x)),
        )
    }
}

/// A smooth turn by `turn` (radians, unsigned) whose curvature peaks at no more than
/// `1 / radius`, with ramps of `ramp_per_radius * radius`: `(kappa, ramp, hold)`.
fn smooth_turn(radius: f64, turn: f64, ramp_per_radius: f64) -> (f64, f64, f64) {
    let ramp = ramp_per_radius * radius;
    if turn >= ramp_per_radius {
        (1.0 / radius, ramp, (turn - ramp_per_radius) * radius)
    } else {
        // Turned angle = kappa * (ramp + hold).
        (turn / ramp, ramp, 0.0)
    }
}

/// How far before the corner a smooth turn by `turn` (unsigned) starts, and after it
/// ends: it is symmetric, so the two are equal.
fn smooth_tangent(kappa: f64, ramp: f64, hold: f64, turn: f64) -> f64 {
    // 400 steps: within millimetres of the tabulated turn.
    let len = 2.0 * ramp + hold;
    let du = len / 400.0;
    let mut end = Point::new(0.0, 0.0);
    let heading = |u: f64| kappa * smooth_profile(ramp, hold, u).1;
    for i in 0..400 {
        let u = i as f64 * du;
        end = end.advance(
            heading(u + 0.5 * du),
            chord(du, heading(u + du) - heading(u)),
        );
    }
    // Heading north and turning to starboard: ahead is n, to starboard e. The corner
    // is on the first leg at `t`, where the final leg through `end` (heading `turn`)
    // crosses it.
    end.n - end.e / turn.tan()
}

/// The chord of a piece of curve `len` long that turns by `turned` (radians): exact for
/// a circular arc, within micrometres for a smooth turn's half-metre steps.
fn chord(len: f64, turned: f64) -> f64 {
    let h = 0.5 * turned;
    if h.abs() < 1e-6 {
        len * (1.0 - h * h / 6.0)
    } else {
        len * h.sin() / h
    }
}

/// The points every [`KNOT_M`] of a smooth turn from `a` (and its end as the last).
fn smooth_table(a: Point, course: f64, side: f64, kappa: f64, ramp: f64, hold: f64) -> Vec<Point> {
    let len = 2.0 * ramp + hold;
    let n = (len / KNOT_M).ceil().max(1.0) as usize;
    let heading = |u: f64| course + side * kappa * smooth_profile(ramp, hold, u).1;
    let mut pts = Vec::with_capacity(n + 1);
    let mut q = a;
    pts.push(q);
    for i in 0..n {
        let (u0, u1) = (i as f64 * KNOT_M, ((i + 1) as f64 * KNOT_M).min(len));
        q = q.advance(
            heading(0.5 * (u0 + u1)),
            chord(u1 - u0, heading(u1) - heading(u0)),
        );
        pts.push(q);
    }
    pts
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Seg {
    /// A turn starting along compass `course`, whose curvature rises smoothly from 0
    /// to `kappa` (1/m) over `ramp`, holds for `hold` and falls back to 0 over `ramp`,
    /// to starboard when `side` is 1 and to port when -1; its points every [`KNOT_M`]
    /// (from where it starts) are `Path::tables[table]`.
    Smooth {
        course: f64,
        side: f64,
        kappa: f64,
        ramp: f64,
        hold: f64,
        table: usize,
    },
    /// From `a` along compass `course`.
    Line { a: Point, course: f64 },
    /// Around `center` at `radius`, starting at compass bearing `a0` from the centre,
    /// turning by `sweep` (radians, positive clockwise: a turn to starboard).
    Arc {
        center: Point,
        radius: f64,
        a0: f64,
        sweep: f64,
    },
}

/// One piece of the path: where it starts along the path and how long it is.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Piece {
    s0: f64,
    len: f64,
    seg: Seg,
    /// The share of the leader's mission speed it makes along this piece (1 but on an
    /// arc that had to be tighter than its formation needs; see [`leader_path`]).
    speed: f64,
}

/// A point of the path, its tangent (compass radians) and its signed curvature (1/m,
/// positive turning to starboard).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    pub pos: Point,
    pub course: f64,
    pub curvature: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Path {
    pieces: Vec<Piece>,
    /// The tabulated points of each smooth turn.
    tables: Vec<Vec<Point>>,
    /// Along the path, where each waypoint is passed: the middle of its arc (or the
    /// waypoint itself without one).
    waypoint_s: Vec<f64>,
    /// Where the final waypoint is.
    end_s: f64,
}

impl Path {
    /// The path from `start` through `waypoints`, with an arc of radius `radius(i, turn)`
    /// at interior waypoint `i` (`turn`: its signed turn angle, positive to starboard).
    /// An arc that does not fit in half of each adjacent leg (all of the first leg and
    /// of the final one) is shrunk until it does. Repeated points are skipped.
    pub fn new(start: Point, waypoints: &[Point], radius: impl Fn(usize, f64) -> f64) -> Path {
        Path::with_ramps(start, waypoints, radius, 0.0)
    }

    /// As [`Path::new`], but with `ramp_per_radius > 0` each turn is smooth: its
    /// curvature rises from 0 to at most `1 / radius` over `ramp_per_radius * radius` of
    /// the path (a 7th-order smooth step: curvature and its first three derivatives are
    /// continuous), holds, and falls back as smoothly, so that no vehicle down a chain is
    /// asked to change its heading or turn rate at once. A turn smaller than
    /// `ramp_per_radius` radians has no hold and a gentler peak. A turn that does not fit
    /// its legs is scaled down (tighter peak) until it does.
    pub fn with_ramps(
        start: Point,
        waypoints: &[Point],
        radius: impl Fn(usize, f64) -> f64,
        ramp_per_radius: f64,
    ) -> Path {
        // The plan's distinct points, each with the waypoint index it came from.
        let mut pts: Vec<(Point, Option<usize>)> = vec![(start, None)];
        for (i, &w) in waypoints.iter().enumerate() {
            if pts.last().unwrap().0.distance(w) > 1e-6 {
                pts.push((w, Some(i)));
            } else if let Some(last) = pts.last_mut() {
                last.1 = Some(i);
            }
        }
        let mut pieces = Vec::new();
        let mut tables = Vec::new();
        let mut waypoint_s = vec![0.0; waypoints.len()];
        let mut s = 0.0;
        let push = |pieces: &mut Vec<Piece>, s: &mut f64, len: f64, seg: Seg| {
            if len > 1e-9 {
                pieces.push(Piece {
                    s0: *s,
                    len,
                    seg,
                    speed: 1.0,
                });
                *s += len;
            }
        };
        if pts.len() == 1 {
            // Every waypoint on the start: stay there, facing north.
            waypoint_s.iter_mut().for_each(|w| *w = 0.0);
            let course = 0.0;
            push(&mut pieces, &mut s, TAIL_M, Seg::Line { a: start, course });
            return Path {
                pieces,
                tables,
                waypoint_s,
                end_s: 0.0,
            };
        }
        let legs = pts.len() - 1;
        let course: Vec<f64> = (0..legs).map(|i| bearing(pts[i].0, pts[i + 1].0)).collect();
        let length: Vec<f64> = (0..legs).map(|i| pts[i].0.distance(pts[i + 1].0)).collect();
        // The tangent length and radius of the arc at each interior point 1..legs.
        let mut arc = vec![(0.0, 0.0, 0.0); pts.len()];
        // With ramps, each turn's peak curvature, ramp and hold lengths.
        let mut smooth: Vec<Option<(f64, f64, f64)>> = vec![None; pts.len()];
        for k in 1..legs {
            let turn = wrap_pi(course[k] - course[k - 1]);
            let half = (turn.abs() / 2.0).tan();
            if turn.abs() < 1e-9 || half <= 0.0 {
                continue;
            }
            let wp = pts[k].1.unwrap_or(0);
            let r = radius(wp, turn).max(0.0);
            let (room_in, room_out) = (
                if k == 1 {
                    length[0]
                } else {
                    length[k - 1] / 2.0
                },
                if k + 1 == legs {
                    length[k]
                } else {
                    length[k] / 2.0
                },
            );
            if ramp_per_radius > 0.0 && r > 0.0 && turn.abs() < 0.95 * std::f64::consts::PI {
                // The longest ramps up to `ramp_per_radius` with which the turn fits its
                // legs at peak curvature `1 / r`; none (a circular arc, below) if even
                // that does not fit.
                let room = room_in.min(room_out);
                let tangent = |rho: f64| {
                    let (kappa, ramp, hold) = smooth_turn(r, turn.abs(), rho);
                    smooth_tangent(kappa, ramp, hold, turn.abs())
                };
                let mut rho = ramp_per_radius;
                if tangent(rho) > room {
                    let (mut lo, mut hi) = (0.0, rho);
                    for _ in 0..20 {
                        let mid = 0.5 * (lo + hi);
                        if tangent(mid) > room {
                            hi = mid;
                        } else {
                            lo = mid;
                        }
                    }
                    rho = lo;
                }
                if rho * r >= MIN_RAMP_M {
                    let (kappa, ramp, hold) = smooth_turn(r, turn.abs(), rho);
                    smooth[k] = Some((kappa, ramp, hold));
                    arc[k] = (tangent(rho), r, turn);
                    continue;
                }
            }
            let t = (r * half).min(room_in).min(room_out);
            arc[k] = (t, t / half, turn);
        }
        let mut from = pts[0].0;
        for k in 0..legs {
            let to = pts[k + 1].0;
            let c = course[k];
            let end = if k + 1 < legs {
                to.advance(c + std::f64::consts::PI, arc[k + 1].0)
            } else {
                to
            };
            push(
                &mut pieces,
                &mut s,
                from.distance(end),
                Seg::Line { a: from, course: c },
            );
            if let Some(wp) = pts[k + 1].1 {
                waypoint_s[wp] = s;
            }
            if let (true, Some((kappa, ramp, hold))) = (k + 1 < legs, smooth[k + 1]) {
                let turn = arc[k + 1].2;
                let side = turn.signum();
                let table = smooth_table(end, c, side, kappa, ramp, hold);
                let len = 2.0 * ramp + hold;
                if let Some(wp) = pts[k + 1].1 {
                    waypoint_s[wp] = s + len / 2.0;
                }
                from = *table.last().expect("a table has its end");
                push(
                    &mut pieces,
                    &mut s,
                    len,
                    Seg::Smooth {
                        course: c,
                        side,
                        kappa,
                        ramp,
                        hold,
                        table: tables.len(),
                    },
                );
                tables.push(table);
            } else if k + 1 < legs && arc[k + 1].0 > 0.0 {
                let (t, r, turn) = arc[k + 1];
                let side = if turn > 0.0 { 1.0 } else { -1.0 };
                let center = end.advance(c + side * std::f64::consts::FRAC_PI_2, r);
                let a0 = bearing(center, end);
                let len = r * turn.abs();
                if let Some(wp) = pts[k + 1].1 {
                    waypoint_s[wp] = s + len / 2.0;
                }
                push(
                    &mut pieces,
                    &mut s,
                    len,
                    Seg::Arc {
                        center,
                        radius: r,
                        a0,
                        sweep: turn,
                    },
                );
                from = to.advance(course[k + 1], t);
            } else {
                from = to;
            }
        }
        let end_s = s;
        // Waypoints repeated before the first distinct one sit at the start.
        push(
            &mut pieces,
            &mut s,
            TAIL_M,
            Seg::Line {
                a: pts[legs].0,
                course: course[legs - 1],
            },
        );
        Path {
            pieces,
            tables,
            waypoint_s,
            end_s,
        }
    }

    /// Where the final waypoint is along the path (m).
    pub fn end_s(&self) -> f64 {
        self.end_s
    }

    /// Along the path, where waypoint `i` is passed.
    pub fn waypoint_s(&self) -> &[f64] {
        &self.waypoint_s
    }

    /// The waypoint a leader at `s` steers towards: the first not yet passed (the plan's
    /// length once all are).
    pub fn next_waypoint(&self, s: f64) -> usize {
        self.waypoint_s.partition_point(|&w| w <= s)
    }

    /// The share of the mission speed a leader makes at `s` (see [`leader_path`]).
    pub fn speed_factor(&self, s: f64) -> f64 {
        self.piece(s.max(0.0)).speed
    }

    /// Sets each arc's speed share from its radius and signed turn.
    fn set_arc_speeds(&mut self, f: impl Fn(f64, f64) -> f64) {
        for p in &mut self.pieces {
            match p.seg {
                Seg::Arc { radius, sweep, .. } => p.speed = f(radius, sweep).clamp(0.05, 1.0),
                Seg::Smooth { side, kappa, .. } => p.speed = f(1.0 / kappa, side).clamp(0.05, 1.0),
                Seg::Line { .. } => {}
            }
        }
    }

    fn piece(&self, s: f64) -> &Piece {
        let i = self.pieces.partition_point(|p| p.s0 <= s).max(1) - 1;
        &self.pieces[i]
    }

    /// Whether the path is one straight line from `a` to `b` (clamped to the start).
    pub fn straight(&self, a: f64, b: f64) -> bool {
        let p = self.piece(a.max(0.0));
        matches!(p.seg, Seg::Line { .. }) && b <= p.s0 + p.len
    }

    /// The course at `s` and the speed share there: exactly [`Path::at`]'s course and
    /// [`Path::speed_factor`], without the position's trigonometry.
    pub fn course_and_speed(&self, s: f64) -> (f64, f64) {
        let s = s.max(0.0);
        let p = self.piece(s);
        let course = match p.seg {
            Seg::Line { course, .. } => course,
            Seg::Arc {
                radius, a0, sweep, ..
            } => {
                let u = (s - p.s0).min(p.len);
                let side = sweep.signum();
                let ang = a0 + side * u / radius;
                wrap_2pi(ang + side * std::f64::consts::FRAC_PI_2)
            }
            Seg::Smooth {
                course,
                side,
                kappa,
                ramp,
                hold,
                ..
            } => {
                let u = (s - p.s0).min(p.len);
                wrap_2pi(course + side * kappa * smooth_profile(ramp, hold, u).1)
            }
        };
        (course, p.speed)
    }

    /// The point at `s` (clamped to the start before 0).
    pub fn at(&self, s: f64) -> PathPoint {
        let s = s.max(0.0);
        let p = self.piece(s);
        let u = (s - p.s0).min(p.len);
        match p.seg {
            Seg::Line { a, course } => PathPoint {
                pos: a.advance(course, u),
                course,
                curvature: 0.0,
            },
            Seg::Arc {
                center,
                radius,
                a0,
                sweep,
            } => {
                let side = sweep.signum();
                let ang = a0 + side * u / radius;
                PathPoint {
                    pos: center.advance(ang, radius),
                    course: wrap_2pi(ang + side * std::f64::consts::FRAC_PI_2),
                    curvature: side / radius,
                }
            }
            Seg::Smooth {
                course,
                side,
                kappa,
                ramp,
                hold,
                table,
            } => {
                let tb = &self.tables[table];
                // From the knot before u, along the heading halfway to it.
                let i = ((u / KNOT_M) as usize).min(tb.len() - 2);
                let du = u - i as f64 * KNOT_M;
                let heading = |u: f64| course + side * kappa * smooth_profile(ramp, hold, u).1;
                let (share, turned) = smooth_profile(ramp, hold, u);
                let here = course + side * kappa * turned;
                PathPoint {
                    pos: tb[i].advance(heading(u - 0.5 * du), chord(du, here - heading(u - du))),
                    course: wrap_2pi(course + side * kappa * turned),
                    curvature: side * kappa * share,
                }
            }
        }
    }

    /// The point of the path nearest to `p` among those within `window` of `near` along
    /// it, as `(s, d)`: `d` is how far `p` is to starboard of the path there.
    pub fn project(&self, p: Point, near: f64, window: f64) -> (f64, f64) {
        let (lo, hi) = ((near - window).max(0.0), near + window);
        let mut best = (f64::INFINITY, near.clamp(lo, hi));
        for pc in &self.pieces {
            if pc.s0 > hi || pc.s0 + pc.len < lo {
                continue;
            }
            let (u0, u1) = ((lo - pc.s0).max(0.0), (hi - pc.s0).min(pc.len));
            let u = match pc.seg {
                Seg::Line { a, course } => {
                    let (sn, cs) = course.sin_cos();
                    ((p.e - a.e) * sn + (p.n - a.n) * cs).clamp(u0, u1)
                }
                Seg::Arc {
                    center,
                    radius,
                    a0,
                    sweep,
                } => {
                    let side = sweep.signum();
                    // The angle travelled from the arc's start to p's bearing, in the
                    // arc's sense, taken from the middle of the arc so either side of it
                    // clamps to the nearer end.
                    let mid = a0 + sweep / 2.0;
                    let from_mid = side * wrap_pi(bearing(center, p) - mid);
                    ((sweep.abs() / 2.0 + from_mid) * radius).clamp(u0, u1)
                }
                Seg::Smooth { table, .. } => {
                    // The nearest of at most 33 of its points in the window, then
                    // along the tangent until the foot of the perpendicular.
                    let tb = &self.tables[table];
                    let last = tb.len() - 2;
                    let (i0, i1) = (
                        ((u0 / KNOT_M) as usize).min(last),
                        ((u1 / KNOT_M).ceil() as usize).min(last),
                    );
                    let stride = ((i1 - i0) / 32).max(1);
                    let mut next = Some(i0);
                    let knots = std::iter::from_fn(move || {
                        let i = next?;
                        next = (i != i1).then(|| (i + stride).min(i1));
                        Some((i, tb[i]))
                    });
                    let nearest = p.nearest(knots).unwrap_or(i0);
                    let mut u = (nearest as f64 * KNOT_M).clamp(u0, u1);
                    for _ in 0..6 {
                        let q = self.at(pc.s0 + u);
                        let (sn, cs) = q.course.sin_cos();
                        let step = (p.e - q.pos.e) * sn + (p.n - q.pos.n) * cs;
                        u = (u + step).clamp(u0, u1);
                        if step.abs() < 1e-6 {
                            break;
                        }
                    }
                    u
                }
            };
            let q = self.at(pc.s0 + u).pos;
            let d = q.distance(p);
            if d < best.0 - 1e-9 {
                best = (d, pc.s0 + u);
            }
        }
        let pp = self.at(best.1);
        let (sn, cs) = pp.course.sin_cos();
        // Starboard of a course c is c + 90 degrees: (cos c, -sin c) in (e, n).
        let d = (p.e - pp.pos.e) * cs - (p.n - pp.pos.n) * sn;
        (best.1, d)
    }
}

/// The smallest turn radius at which every slot of a formation stays within its
/// vehicle's limits while the leader turns by `turn` (signed, positive to starboard) at
/// `speed_mps`: each slot `(x ahead, y to starboard)` of the rigid formation moves on its
/// own circle at `speed * r / R`, which must stay under `speed_limit` (the slowest top
/// speed of the formation, with a margin the caller gives); an inner slot must stay at
/// least half the radius from the centre across the turn (so it keeps way and turns no
/// tighter than the leader does); and the turn rate `speed / R`
/// under `rate_limit` (rad/s). `turn = 0` needs no arc: 0.
pub fn formation_radius(
    slots: &[(f64, f64)],
    speed_mps: f64,
    speed_limit: f64,
    rate_limit: f64,
    turn: f64,
) -> f64 {
    if turn.abs() < 1e-9 || speed_mps <= 0.0 {
        return 0.0;
    }
    let side = turn.signum();
    let fits = |r: f64| {
        speed_mps / r <= rate_limit
            && slots.iter().all(|&(x, y)| {
                // The slot's distance from the turn's centre (at `side * r` to
                // starboard of the leader).
                let lateral = r - side * y;
                let rs = lateral.hypot(x);
                speed_mps * rs / r <= speed_limit && lateral / r >= 0.5
            })
    };
    // The smallest fitting radius, to the metre, by doubling then bisecting.
    let mut hi: f64 = (speed_mps / rate_limit).max(1.0);
    while !fits(hi) {
        hi *= 2.0;
        if hi > 1e6 {
            return hi;
        }
    }
    let mut lo = 0.0;
    while hi - lo > 0.5 {
        let mid = 0.5 * (lo + hi);
        if fits(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

/// Of the top speed, and of the turn rate, that a formation turn may use: room left for
/// correcting errors.
pub const SPEED_MARGIN: f64 = 0.9;
pub const RATE_MARGIN: f64 = 0.8;

/// A formation turn's curvature ramps, in radii of its formation (see
/// [`Path::with_ramps`]): a right angle is then one smooth bump of curvature, peaking
/// at about half the formation's limit, six radii long. Each vehicle down a chain turns
/// with a derivative more of its leader's heading, so a chain is only as smooth as its
/// top leader's curvature: with circular arcs chain-5's fourth follower had 5.5 times
/// the first one's error, and with these ramps about as much as the first (README).
pub const RAMP_PER_RADIUS: f64 = 3.0;

/// The planned path of top leader `top` as every vehicle of the mission computes it.
/// With `turns = "formation"` each turn is smooth (ramps of [`RAMP_PER_RADIUS`]), its
/// curvature never beyond [`formation_radius`] for the slots of every vehicle it leads
/// (directly or down a chain), and a circular arc of that radius where its legs leave
/// no room for ramps; with the paper's turns the arcs have
/// the leader's own tightest radius (speed over its top turn rate, `K * rudder_max`),
/// which is about the track it makes when it turns at a waypoint. `None` for a follower.
pub fn leader_path(mission: &Mission, top: usize) -> Option<Path> {
    let v = &mission.vehicles[top];
    let Role::Leader(spec) = &v.role else {
        return None;
    };
    let members: Vec<usize> = (0..mission.vehicles.len())
        .filter(|&j| mission.top_leader(j) == top)
        .collect();
    let rate = |j: usize| {
        let m = &mission.vehicles[j].model;
        m.nomoto_k_per_s * m.rudder_max_deg.to_radians()
    };
    let own = spec.speed_mps / rate(top);
    let slots: Vec<(f64, f64)> = members
        .iter()
        .filter(|&&j| j != top)
        .map(|&j| mission.chain_offset(j))
        .collect();
    let speed_limit = SPEED_MARGIN
        * members
            .iter()
            .map(|&j| mission.vehicles[j].model.speed_max_mps)
            .fold(f64::INFINITY, f64::min);
    let rate_limit = RATE_MARGIN
        * members
            .iter()
            .map(|&j| rate(j))
            .fold(f64::INFINITY, f64::min);
    let turns = spec.turns;
    let speed = spec.speed_mps;
    let ramp = match turns {
        Turns::Waypoint => 0.0,
        Turns::Formation => RAMP_PER_RADIUS,
    };
    let mut path = Path::with_ramps(
        v.start.pos,
        &spec.waypoints,
        |_, turn| match turns {
            Turns::Waypoint => own,
            Turns::Formation => {
                formation_radius(&slots, speed, speed_limit, rate_limit, turn).max(own)
            }
        },
        ramp,
    );
    if turns == Turns::Formation {
        // An arc its legs left too little room for: the leader slows down on it, so that
        // the fastest slot and the turn rate stay within the limits at that radius.
        path.set_arc_speeds(|r, turn| {
            let side = turn.signum();
            let fastest = slots
                .iter()
                .map(|&(x, y)| (r - side * y).hypot(x) / r)
                .fold(1.0, f64::max);
            (speed_limit / (speed * fastest)).min(rate_limit * r / speed)
        });
    }
    Some(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn close(a: Point, b: Point) -> bool {
        a.distance(b) < 1e-6
    }

    #[test]
    fn a_right_angle_gets_a_quarter_circle_and_the_path_is_smooth() {
        // East 300 m, then north: a left turn of 90 degrees with a 60 m arc.
        let p = Path::new(
            Point::new(0.0, 0.0),
            &[Point::new(300.0, 0.0), Point::new(300.0, 400.0)],
            |_, _| 60.0,
        );
        let a = p.at(240.0);
        assert!(close(a.pos, Point::new(240.0, 0.0)), "{a:?}");
        assert!((a.course - FRAC_PI_2).abs() < 1e-9);
        // The arc: 60 * pi / 2 long, ending at (300, 60) heading north.
        let arc = 60.0 * FRAC_PI_2;
        let b = p.at(240.0 + arc);
        assert!(close(b.pos, Point::new(300.0, 60.0)), "{b:?}");
        assert!(b.course.abs() < 1e-9 || (b.course - 2.0 * std::f64::consts::PI).abs() < 1e-9);
        let m = p.at(240.0 + arc / 2.0);
        assert!(
            (m.curvature + 1.0 / 60.0).abs() < 1e-12,
            "a left turn: {m:?}"
        );
        // The waypoint is passed mid-arc, 0.414 R from the corner.
        assert!((p.waypoint_s()[0] - (240.0 + arc / 2.0)).abs() < 1e-9);
        assert!((m.pos.distance(Point::new(300.0, 0.0)) - 60.0 * (2f64.sqrt() - 1.0)).abs() < 1e-9);
        // No jump anywhere: consecutive points 1 m apart along it are 1 m apart or less.
        let mut prev = p.at(0.0);
        for k in 1..800 {
            let q = p.at(k as f64);
            assert!(q.pos.distance(prev.pos) <= 1.0 + 1e-9);
            assert!(wrap_pi(q.course - prev.course).abs() < 1.0 / 60.0 + 1e-9);
            prev = q;
        }
        // The final waypoint, then straight on north.
        assert!((p.end_s() - (240.0 + arc + 340.0)).abs() < 1e-9);
        assert!(close(p.at(p.end_s() + 100.0).pos, Point::new(300.0, 500.0)));
        assert_eq!(p.next_waypoint(100.0), 0);
        assert_eq!(p.next_waypoint(p.end_s() + 1.0), 2);
    }

    #[test]
    fn the_course_alone_is_exactly_the_points_course() {
        let p = Path::new(
            Point::new(0.0, 0.0),
            &[
                Point::new(300.0, 0.0),
                Point::new(300.0, 400.0),
                Point::new(0.0, 380.0),
            ],
            |_, _| 60.0,
        );
        for k in -10..12_000 {
            let s = k as f64 * 0.1;
            assert_eq!(
                p.course_and_speed(s),
                (p.at(s).course, p.speed_factor(s)),
                "{s}"
            );
        }
    }

    #[test]
    fn projection_finds_progress_and_side_near_the_guess() {
        let p = Path::new(
            Point::new(0.0, 0.0),
            &[Point::new(300.0, 0.0), Point::new(300.0, 400.0)],
            |_, _| 60.0,
        );
        // 5 m south of the first leg (starboard of an eastbound course).
        let (s, d) = p.project(Point::new(100.0, -5.0), 90.0, 50.0);
        assert!(
            (s - 100.0).abs() < 1e-9 && (d - 5.0).abs() < 1e-9,
            "{s} {d}"
        );
        // Inside the arc, towards its centre (300 - 60, 60): to port.
        let m = p.at(240.0 + 60.0 * FRAC_PI_2 / 2.0);
        let inside = Point::new(m.pos.e - 3.0, m.pos.n + 3.0);
        let (s, d) = p.project(inside, 280.0, 100.0);
        assert!((s - (240.0 + 30.0 * FRAC_PI_2)).abs() < 1e-6, "{s}");
        assert!((d + 18f64.sqrt()).abs() < 1e-6, "{d}");
        // A lawnmower's lanes pass close: the window picks the lane near the guess.
        let lm = Path::new(
            Point::new(0.0, 0.0),
            &[
                Point::new(0.0, 500.0),
                Point::new(20.0, 500.0),
                Point::new(20.0, 0.0),
            ],
            |_, _| 5.0,
        );
        let (s, _) = lm.project(Point::new(10.0, 250.0), 250.0, 100.0);
        assert!((s - 250.0).abs() < 1.0, "first lane: {s}");
        let (s, _) = lm.project(Point::new(10.0, 250.0), 780.0, 100.0);
        assert!(s > 700.0, "second lane: {s}");
    }

    /// A right angle east then north, with ramps of `rho` radii of 60 m.
    fn smooth_corner(rho: f64) -> Path {
        Path::with_ramps(
            Point::new(0.0, 0.0),
            &[Point::new(600.0, 0.0), Point::new(600.0, 800.0)],
            |_, _| 60.0,
            rho,
        )
    }

    #[test]
    fn a_smooth_turn_joins_both_legs_with_continuous_curvature() {
        for rho in [0.5, 1.0, 3.0] {
            let p = smooth_corner(rho);
            let mid = p.waypoint_s()[0];
            // It starts on the first leg and ends on the second, heading north.
            let (mut prev, mut peak) = (p.at(0.0), 0.0f64);
            let mut k = 1;
            while (k as f64) * 0.25 < p.end_s() {
                let q = p.at(k as f64 * 0.25);
                // No jump in position, course or curvature (a left turn: negative).
                assert!(
                    q.pos.distance(prev.pos) <= 0.25 + 1e-9,
                    "{rho}: {q:?} {prev:?}"
                );
                assert!(wrap_pi(q.course - prev.course).abs() <= 0.25 / 60.0 + 1e-9);
                // The smooth step's slope is at most 35/16.
                let dk = 0.25 * 35.0 / 16.0 / (60.0 * rho * 60.0);
                assert!(
                    (q.curvature - prev.curvature).abs() <= dk,
                    "{rho}: {q:?} {prev:?}"
                );
                assert!(q.curvature <= 1e-12 && q.curvature >= -1.0 / 60.0 - 1e-12);
                assert_eq!(p.course_and_speed(k as f64 * 0.25).0, q.course);
                peak = peak.max(-q.curvature);
                prev = q;
                k += 1;
            }
            assert!(peak > 0.5 / 60.0, "{rho}: peak {peak}");
            let end = p.at(p.end_s());
            assert!(close(end.pos, Point::new(600.0, 800.0)), "{rho}: {end:?}");
            assert!(end.course.abs() < 1e-9 || (end.course - 2.0 * PI).abs() < 1e-9);
            assert_eq!(end.curvature, 0.0);
            // Symmetric about the corner's bisector: its middle is on it.
            let m = p.at(mid).pos;
            assert!(((600.0 - m.e) - m.n).abs() < 1e-3, "{rho}: {m:?}");
            // Ramps as long as asked: the curvature rises over rho radii.
            let start = p.pieces[1].s0;
            assert!(p.at(start + 0.5 * rho * 60.0).curvature < 0.0);
            assert!(p.at(start - 0.5).curvature == 0.0);
        }
    }

    #[test]
    fn a_smooth_turn_projects_onto_itself() {
        let p = smooth_corner(3.0);
        let start = p.pieces[1].s0;
        for u in [1.0, 40.0, 150.0, 300.0] {
            let q = p.at(start + u);
            let (sn, cs) = q.course.sin_cos();
            // 4 m to port of the turn (to the inside of this left turn).
            let off = Point::new(q.pos.e - 4.0 * cs, q.pos.n + 4.0 * sn);
            let (s, d) = p.project(off, start + u + 20.0, 60.0);
            assert!((s - (start + u)).abs() < 1e-3, "{u}: {s}");
            assert!((d + 4.0).abs() < 1e-3, "{u}: {d}");
        }
    }

    #[test]
    fn ramps_shrink_where_the_legs_leave_no_room_and_vanish_where_even_an_arc_does_not_fit() {
        // A 200 m leg leaves 100 m to each of its turns: too little for three radii of
        // ramps at 60 m, enough for shorter ones at the same peak.
        let p = Path::with_ramps(
            Point::new(0.0, 0.0),
            &[
                Point::new(0.0, 500.0),
                Point::new(200.0, 500.0),
                Point::new(200.0, 0.0),
            ],
            |_, _| 60.0,
            3.0,
        );
        let peak = (0..4000)
            .map(|k| p.at(k as f64 * 0.25).curvature)
            .fold(0.0, f64::max);
        assert!((peak - 1.0 / 60.0).abs() < 1e-9, "{peak}");
        // A cross leg of 40 m: no room for ramps; the arc shrinks as before.
        let p = Path::with_ramps(
            Point::new(0.0, 0.0),
            &[
                Point::new(0.0, 100.0),
                Point::new(40.0, 100.0),
                Point::new(40.0, 0.0),
            ],
            |_, _| 500.0,
            3.0,
        );
        let q = p.at(p.waypoint_s()[0]);
        assert!((q.curvature - 1.0 / 20.0).abs() < 1e-9, "{q:?}");
    }

    #[test]
    fn an_arc_too_big_for_its_legs_shrinks_to_fit() {
        // Legs of 100 m with a 90-degree turn at each end of a 40 m cross leg: the arc
        // radius is limited to 20 m (half the cross leg) whatever is asked.
        let p = Path::new(
            Point::new(0.0, 0.0),
            &[
                Point::new(0.0, 100.0),
                Point::new(40.0, 100.0),
                Point::new(40.0, 0.0),
            ],
            |_, _| 500.0,
        );
        let q = p.at(p.waypoint_s()[0]);
        assert!((q.curvature - 1.0 / 20.0).abs() < 1e-9, "{q:?}");
    }

    #[test]
    fn the_formation_radius_keeps_outer_slots_under_top_speed_and_inner_ones_moving() {
        let rate = 5f64.to_radians() * 0.8;
        // The paper's slot: 20 m behind, 30 m to port; a left turn puts it inside.
        let r = formation_radius(&[(-20.0, -30.0)], 1.5, 2.25, rate, -FRAC_PI_2);
        assert!((60.0..66.0).contains(&r), "{r}");
        // A right turn puts it outside: the outer slot's speed bounds it.
        let r = formation_radius(&[(-20.0, -30.0)], 1.5, 2.25, rate, FRAC_PI_2);
        let lateral = r + 30.0;
        assert!(1.5 * lateral.hypot(20.0) / r <= 2.25 + 1e-9);
        // No slots: only the turn rate.
        let r = formation_radius(&[], 1.5, 2.25, rate, 1.0);
        assert!((r - 1.5 / rate).abs() < 0.5);
        assert_eq!(formation_radius(&[(0.0, 50.0)], 1.5, 2.25, rate, 0.0), 0.0);
    }
}
