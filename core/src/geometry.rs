//! Geometry and angle conventions, written once: compass degrees at the edges, compass
//! radians inside, the paper's leader frame (eq. 1-3), angle wrapping.
//!
//! Inside shoal every heading and bearing is a *compass angle in radians*: 0 = north,
//! increasing clockwise (the NED convention of Fossen's guidance texts). Positions are
//! local metres east/north of the mission origin. Files and the wire carry compass
//! degrees; convert with [`deg_to_rad`] / [`rad_to_compass_deg`] at the edges only.
//!
//! The paper measures `theta` counter-clockwise from east. Its eq. 2-3 in compass terms
//! give `Fx` along the leader's frame direction and `Fy` to starboard (right of it), so
//! eq. 6 `theta + atan(ey / delta)` becomes `bearing - atan(ey / delta)`: a follower to
//! starboard of its slot (`ey > 0`) turns to port.

use std::f64::consts::{PI, TAU};

/// A point in local metres: east, north.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Point {
    pub e: f64,
    pub n: f64,
}

impl Point {
    pub const fn new(e: f64, n: f64) -> Self {
        Self { e, n }
    }

    pub fn distance(self, other: Point) -> f64 {
        (other.e - self.e).hypot(other.n - self.n)
    }

    /// Exactly `self.distance(other) <= r`, without the hypotenuse unless the two are
    /// within a billionth of `r` (a fleet asks this of every pair at every tick).
    pub fn within(self, other: Point, r: f64) -> bool {
        let (dx, dy) = (other.e - self.e, other.n - self.n);
        let (d2, r2) = (dx * dx + dy * dy, r * r);
        if r >= 0.0 && r.is_finite() {
            if d2 < r2 * (1.0 - 1e-9) {
                return true;
            }
            if d2 > r2 * (1.0 + 1e-9) {
                return false;
            }
        }
        self.distance(other) <= r
    }

    /// Exactly `self.distance(other) > r`: [`Point::within`]'s negation where the
    /// distance and `r` are numbers, and false where either is not.
    pub fn beyond(self, other: Point, r: f64) -> bool {
        let (dx, dy) = (other.e - self.e, other.n - self.n);
        if r.is_nan() || dx.is_nan() || dy.is_nan() {
            return self.distance(other) > r;
        }
        !self.within(other, r)
    }

    /// The key of the first of `points` nearest to `self`: exactly the one comparing
    /// their [`Point::distance`]s picks (the first of the smallest), without a
    /// hypotenuse unless the nearest two are within a billionth of each other (or the
    /// distances are tiny, huge or not finite). `None` when there are none, or when no
    /// distance is finite.
    pub fn nearest<K: Copy>(self, points: impl Iterator<Item = (K, Point)> + Clone) -> Option<K> {
        // The smallest squared distance and its key, and the smallest of the others.
        let mut best: Option<(f64, K)> = None;
        let mut second = f64::INFINITY;
        for (k, q) in points.clone() {
            let (dx, dy) = (q.e - self.e, q.n - self.n);
            let d2 = dx * dx + dy * dy;
            match best {
                Some((b, _)) if d2.partial_cmp(&b) != Some(std::cmp::Ordering::Less) => {
                    second = second.min(d2)
                }
                _ => {
                    if let Some((b, _)) = best {
                        second = second.min(b);
                    }
                    best = Some((d2, k));
                }
            }
        }
        let (b, k) = best?;
        // Squares within a few units of the last place of the exact ones, a hypotenuse
        // within one: a billionth apart, the two orders agree.
        if b > 1e-200 && b < 1e200 && second > b * (1.0 + 1e-9) {
            return Some(k);
        }
        let mut best = (f64::INFINITY, None);
        for (k, q) in points {
            let d = self.distance(q);
            if d < best.0 {
                best = (d, Some(k));
            }
        }
        best.1
    }

    /// The point `dist` metres from `self` along compass angle `course` (radians).
    pub fn advance(self, course: f64, dist: f64) -> Point {
        Point::new(self.e + dist * course.sin(), self.n + dist * course.cos())
    }
}

/// Exactly `a.rem_euclid(TAU)`, without its floating remainder for an angle within a
/// turn of `[0, TAU)` (most of them): there `a`, `a + TAU` or `a - TAU` is the remainder,
/// the last exactly (Sterbenz).
fn rem_tau(a: f64) -> f64 {
    if (0.0..TAU).contains(&a) {
        a
    } else if a > -TAU && a < 0.0 {
        a + TAU
    } else if (TAU..2.0 * TAU).contains(&a) {
        a - TAU
    } else {
        a.rem_euclid(TAU)
    }
}

/// Wraps an angle to (-pi, pi].
/// Whether `p` is inside the polygon `poly` (even-odd rule; a point on an edge may go
/// either way).
pub fn inside_polygon(poly: &[Point], p: Point) -> bool {
    let mut inside = false;
    let mut j = poly.len().wrapping_sub(1);
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[j]);
        if (a.n > p.n) != (b.n > p.n) && p.e < (b.e - a.e) * (p.n - a.n) / (b.n - a.n) + a.e {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// How far `p` is outside the polygon `poly`: 0 inside, else the distance to its
/// nearest edge.
pub fn outside_distance(poly: &[Point], p: Point) -> f64 {
    if poly.len() < 3 || inside_polygon(poly, p) {
        return 0.0;
    }
    nearest_on_boundary(poly, p).map_or(0.0, |b| p.distance(b))
}

/// The point of the polygon's edges nearest `p` (the first of equals; `None` for a
/// polygon of fewer than 3 corners).
pub fn nearest_on_boundary(poly: &[Point], p: Point) -> Option<Point> {
    if poly.len() < 3 {
        return None;
    }
    let mut best: Option<(f64, Point)> = None;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        let (dx, dy) = (b.e - a.e, b.n - a.n);
        let len2 = dx * dx + dy * dy;
        let u = if len2 > 0.0 {
            (((p.e - a.e) * dx + (p.n - a.n) * dy) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let q = Point::new(a.e + u * dx, a.n + u * dy);
        let d = p.distance(q);
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, q));
        }
    }
    best.map(|(_, q)| q)
}

pub fn wrap_pi(a: f64) -> f64 {
    let w = rem_tau(a);
    if w > PI {
        w - TAU
    } else {
        w
    }
}

/// Wraps an angle to [0, 2 pi).
pub fn wrap_2pi(a: f64) -> f64 {
    let w = rem_tau(a);
    // rem_euclid can return TAU itself for tiny negative inputs.
    if w >= TAU {
        0.0
    } else {
        w
    }
}

pub fn deg_to_rad(d: f64) -> f64 {
    d.to_radians()
}

/// Compass degrees in [0, 360) from compass radians.
pub fn rad_to_compass_deg(a: f64) -> f64 {
    let d = wrap_2pi(a).to_degrees();
    if d >= 360.0 {
        0.0
    } else {
        d
    }
}

/// Compass bearing (radians) from `from` to `to`: eq. 1 of the paper, written with
/// `atan2` so a northbound leg (`Me == Le`) is no division by zero.
pub fn bearing(from: Point, to: Point) -> f64 {
    wrap_2pi((to.e - from.e).atan2(to.n - from.n))
}

/// The follower's position in the leader frame (eq. 2-3): origin at the leader, x along
/// the frame angle `theta` (compass radians), y to starboard. Returns `(Fx, Fy)`.
pub fn to_leader_frame(leader: Point, theta: f64, p: Point) -> (f64, f64) {
    let de = p.e - leader.e;
    let dn = p.n - leader.n;
    let (s, c) = theta.sin_cos();
    (de * s + dn * c, de * c - dn * s)
}

/// The inverse of [`to_leader_frame`]: the earth point at frame coordinates `(x, y)`.
pub fn from_leader_frame(leader: Point, theta: f64, x: f64, y: f64) -> Point {
    let (s, c) = theta.sin_cos();
    Point::new(leader.e + x * s + y * c, leader.n + x * c - y * s)
}

/// Formation errors `(ex, ey) = (Fx - Dx, Fy - Dy)` of a follower at `p`.
pub fn formation_error(leader: Point, theta: f64, offset: (f64, f64), p: Point) -> (f64, f64) {
    let (fx, fy) = to_leader_frame(leader, theta, p);
    (fx - offset.0, fy - offset.1)
}

#[cfg(test)]
mod tests {
    use super::*;

    proptest::proptest! {
        #[test]
        fn within_is_exactly_the_distance_compared(
            scale_exp in -3i32..6,
            c in proptest::array::uniform4(-0.5f64..0.5),
            any_r in 0.0f64..1.0,
        ) {
            let scale = 10f64.powi(scale_exp);
            let a = Point::new(c[0] * scale, c[1] * scale);
            let b = Point::new(c[2] * scale, c[3] * scale);
            let d = a.distance(b);
            // At the distance itself, a hair either side of it, and anywhere.
            for r in [d, d * (1.0 + 1e-16), d * (1.0 - 1e-16), any_r * scale, -1.0, 0.0] {
                proptest::prop_assert_eq!(a.within(b, r), d <= r, "{:?} {:?} {}", a, b, r);
                proptest::prop_assert_eq!(a.beyond(b, r), d > r, "{:?} {:?} {}", a, b, r);
            }
        }
    }

    /// The first of the smallest distances, as a loop over hypotenuses finds it.
    fn nearest_by_hypot(p: Point, pts: &[Point]) -> Option<usize> {
        let mut best = (f64::INFINITY, None);
        for (i, q) in pts.iter().enumerate() {
            let d = p.distance(*q);
            if d < best.0 {
                best = (d, Some(i));
            }
        }
        best.1
    }

    proptest::proptest! {
        #[test]
        fn nearest_is_exactly_the_first_of_the_smallest_distances(
            scale_exp in -3i32..6,
            p in proptest::array::uniform2(-0.5f64..0.5),
            pts in proptest::collection::vec(proptest::array::uniform2(-0.5f64..0.5), 0..40),
            // Copies of earlier points and points at nearly their distance: ties and
            // near-ties, where the squares could order them otherwise.
            copies in proptest::collection::vec((0usize..40, 0usize..4), 0..8),
        ) {
            let scale = 10f64.powi(scale_exp);
            let p = Point::new(p[0] * scale, p[1] * scale);
            let mut pts: Vec<Point> =
                pts.iter().map(|c| Point::new(c[0] * scale, c[1] * scale)).collect();
            for (i, how) in copies {
                if let Some(&q) = pts.get(i) {
                    let f = [1.0, 1.0 - f64::EPSILON / 2.0, 1.0 + f64::EPSILON, 1.0 - 1e-13][how];
                    pts.push(Point::new(p.e + (q.e - p.e) * f, p.n + (q.n - p.n) * f));
                }
            }
            let got = p.nearest(pts.iter().copied().enumerate());
            proptest::prop_assert_eq!(got, nearest_by_hypot(p, &pts), "{:?} {:?}", p, pts);
        }
    }

    proptest::proptest! {
        #[test]
        fn rem_tau_is_exactly_rem_euclid(turns in -4.0f64..4.0, bits in proptest::num::f64::ANY) {
            for a in [turns * TAU, bits] {
                proptest::prop_assert_eq!(rem_tau(a).to_bits(), a.rem_euclid(TAU).to_bits(), "{}", a);
            }
        }
    }

    #[test]
    fn rem_tau_at_the_edges_of_its_shortcuts() {
        let up = |x: f64| f64::from_bits(x.to_bits() + 1);
        let down = |x: f64| f64::from_bits(x.to_bits() - 1);
        let mut edges = vec![
            0.0,
            -0.0,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -1e-300,
        ];
        for t in [TAU, -TAU, 2.0 * TAU, -2.0 * TAU] {
            edges.extend([t, up(t), down(t)]);
        }
        for a in edges {
            assert_eq!(rem_tau(a).to_bits(), a.rem_euclid(TAU).to_bits(), "{a}");
        }
    }

    #[test]
    fn nearest_handles_ties_tiny_huge_and_non_finite() {
        let o = Point::new(0.0, 0.0);
        let near = |pts: &[Point]| o.nearest(pts.iter().copied().enumerate());
        assert_eq!(near(&[]), None);
        // An exact tie goes to the first; a point on top of `o` wins.
        assert_eq!(near(&[Point::new(3.0, 4.0), Point::new(4.0, 3.0)]), Some(0));
        assert_eq!(near(&[Point::new(1.0, 0.0), o]), Some(1));
        for pts in [
            [Point::new(2e-200, 0.0), Point::new(1e-200, 0.0)],
            [Point::new(2e200, 0.0), Point::new(1e200, 1e200)],
            [Point::new(f64::NAN, 0.0), Point::new(5.0, 5.0)],
            [Point::new(f64::INFINITY, 0.0), Point::new(5.0, 5.0)],
        ] {
            assert_eq!(near(&pts), nearest_by_hypot(o, &pts), "{pts:?}");
        }
        assert_eq!(near(&[Point::new(f64::NAN, 0.0)]), None);
    }

    #[test]
    fn within_handles_huge_tiny_and_non_finite() {
        let o = Point::new(0.0, 0.0);
        assert!(!o.within(Point::new(1e200, 1e200), 1e10));
        assert!(o.within(Point::new(1e-200, 0.0), 1e-200));
        assert!(!o.within(Point::new(f64::NAN, 0.0), 1.0));
        assert!(o.within(Point::new(3.0, 4.0), f64::INFINITY));
        // Beyond is the distance compared, not "not within": false without a distance.
        let nan = Point::new(f64::NAN, 0.0);
        for (p, r) in [
            (nan, 1.0),
            (Point::new(f64::NAN, f64::INFINITY), 1.0),
            (Point::new(3.0, 4.0), f64::NAN),
            (Point::new(1e200, 1e200), 1e10),
            (Point::new(3.0, 4.0), f64::INFINITY),
        ] {
            assert_eq!(o.beyond(p, r), o.distance(p) > r, "{p:?} {r}");
        }
        assert!(!o.beyond(nan, 1.0) && !o.within(nan, 1.0));
    }

    const EPS: f64 = 1e-9;

    /// The paper's eq. 2-3 with `theta_math` counter-clockwise from east, as printed.
    fn paper_eq(leader: Point, theta_math: f64, p: Point) -> (f64, f64) {
        let (de, dn) = (p.e - leader.e, p.n - leader.n);
        (
            de * theta_math.cos() + dn * theta_math.sin(),
            de * theta_math.sin() - dn * theta_math.cos(),
        )
    }

    #[test]
    fn eq1_bearing_uses_atan2_on_every_quadrant_and_northbound_leg() {
        let o = Point::new(0.0, 0.0);
        assert!((bearing(o, Point::new(0.0, 100.0)) - 0.0).abs() < EPS);
        assert!((bearing(o, Point::new(100.0, 0.0)) - PI / 2.0).abs() < EPS);
        assert!((bearing(o, Point::new(0.0, -100.0)) - PI).abs() < EPS);
        assert!((bearing(o, Point::new(-100.0, 0.0)) - 3.0 * PI / 2.0).abs() < EPS);
        // Me == Le: eq. 1 as printed would divide by zero.
        let b = bearing(Point::new(300.0, 0.0), Point::new(300.0, 400.0));
        assert!(b.is_finite() && b.abs() < EPS);
    }

    #[test]
    fn eq2_eq3_worked_numbers_match_the_paper_printed_form() {
        // Leader at (10, 20) heading east to M = (110, 20): theta_math = 0, compass 90 deg.
        let l = Point::new(10.0, 20.0);
        let m = Point::new(110.0, 20.0);
        let theta = bearing(l, m);
        assert!((rad_to_compass_deg(theta) - 90.0).abs() < EPS);
        // Follower 20 m behind and 30 m to the north: port of an eastbound leader.
        let f = Point::new(-10.0, 50.0);
        let (fx, fy) = to_leader_frame(l, theta, f);
        assert!((fx - -20.0).abs() < EPS, "Fx = {fx}");
        assert!((fy - -30.0).abs() < EPS, "Fy = {fy} (port is negative)");
        let (px, py) = paper_eq(l, 0.0, f);
        assert!((fx - px).abs() < EPS && (fy - py).abs() < EPS);

        // A leg at 30 deg math (60 deg compass): same numbers as the printed equations.
        let theta_math = 30f64.to_radians();
        let f = Point::new(37.0, -4.0);
        let (fx, fy) = to_leader_frame(l, deg_to_rad(60.0), f);
        let (px, py) = paper_eq(l, theta_math, f);
        assert!((fx - px).abs() < 1e-9 && (fy - py).abs() < 1e-9);
        // Worked by hand: de = 27, dn = -24; Fx = 27 cos30 - 24 sin30 = 11.3827,
        // Fy = 27 sin30 + 24 cos30 = 34.2846.
        assert!((fx - 11.382686).abs() < 1e-6, "Fx = {fx}");
        assert!((fy - 34.284610).abs() < 1e-6, "Fy = {fy}");
    }

    #[test]
    fn fy_is_positive_to_starboard() {
        // Northbound leader: starboard is east.
        let l = Point::new(0.0, 0.0);
        let (_, fy) = to_leader_frame(l, 0.0, Point::new(5.0, 0.0));
        assert!(fy > 0.0);
        // Eastbound leader: starboard is south.
        let (_, fy) = to_leader_frame(l, PI / 2.0, Point::new(0.0, -5.0));
        assert!(fy > 0.0);
    }

    #[test]
    fn frame_round_trip_and_formation_error() {
        let l = Point::new(-3.0, 8.0);
        for deg in [0.0, 45.0, 90.0, 181.0, 300.0] {
            let th = deg_to_rad(deg);
            let p = from_leader_frame(l, th, -20.0, -30.0);
            let (x, y) = to_leader_frame(l, th, p);
            assert!((x + 20.0).abs() < EPS && (y + 30.0).abs() < EPS);
            let (ex, ey) = formation_error(l, th, (-20.0, -30.0), p);
            assert!(ex.abs() < EPS && ey.abs() < EPS);
        }
    }

    #[test]
    fn wrapping() {
        assert!((wrap_pi(3.0 * PI / 2.0) + PI / 2.0).abs() < EPS);
        assert!((wrap_pi(-3.0 * PI / 2.0) - PI / 2.0).abs() < EPS);
        assert!((wrap_pi(PI) - PI).abs() < EPS);
        assert!((wrap_2pi(-0.1) - (TAU - 0.1)).abs() < EPS);
        assert_eq!(rad_to_compass_deg(TAU), 0.0);
        assert!((rad_to_compass_deg(-PI / 2.0) - 270.0).abs() < EPS);
        assert!(rad_to_compass_deg(-1e-18) < 360.0);
    }

    #[test]
    fn advance_moves_along_compass_course() {
        let p = Point::new(0.0, 0.0).advance(PI / 2.0, 10.0);
        assert!((p.e - 10.0).abs() < EPS && p.n.abs() < EPS);
    }
}
