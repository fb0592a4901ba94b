//! Waypoint tracking for a leader: which waypoint it steers to, when it is reached, and
//! the frame angle (the bearing to the current waypoint, eq. 1). The agent steers by it
//! and the run record uses the same code to find the true frame.

use crate::geometry::{bearing, Point};
use crate::mission::LeaderSpec;

#[derive(Debug, Clone, PartialEq)]
pub struct WaypointTracker {
    waypoints: Vec<Point>,
    radius: f64,
    /// Index of the current waypoint; `waypoints.len()` once the last one is reached.
    index: usize,
    /// The final leg's course, held after the last waypoint.
    final_course: f64,
}

impl WaypointTracker {
    /// A tracker for a leader that starts at `start` (its mission start position).
    pub fn new(spec: &LeaderSpec, start: Point) -> Self {
        // The final leg's course: from the last point before the final waypoint that is
        // not on top of it (a repeated waypoint would give no direction at all).
        let last = spec.waypoints[spec.waypoints.len() - 1];
        let from = std::iter::once(start)
            .chain(spec.waypoints.iter().copied())
            .rev()
            .find(|p| p.distance(last) > 1e-6)
            .unwrap_or(start);
        let final_course = bearing(from, last);
        Self {
            waypoints: spec.waypoints.clone(),
            radius: spec.arrival_radius_m,
            index: 0,
            final_course,
        }
    }

    /// A tracker for a leader found at `pos` mid-mission (a restarted agent): the current
    /// waypoint is the end of the leg nearest to `pos`, the legs being start -> wp0,
    /// wp0 -> wp1, ...; on a tie the earlier leg wins. Then waypoints already within the
    /// arrival radius are passed as usual.
    pub fn resume(spec: &LeaderSpec, start: Point, pos: Point) -> Self {
        let mut t = Self::new(spec, start);
        let mut best = (f64::INFINITY, 0, 0.0);
        let mut from = start;
        for (i, &to) in spec.waypoints.iter().enumerate() {
            let (d, along) = distance_to_segment(pos, from, to);
            if d < best.0 - 1e-9 {
                best = (d, i, along);
            }
            from = to;
        }
        t.index = best.1;
        // Past the end of the final leg: the plan is done, hold its course.
        if best.1 + 1 == spec.waypoints.len() && best.2 >= 1.0 {
            t.index = spec.waypoints.len();
        }
        t.update(pos);
        t
    }

    /// A tracker for a leader that was steering to waypoint `index` (its plan's length
    /// once the plan is done): what a restarted agent resumes from when it persisted its
    /// progress. `None` for an index beyond the plan.
    pub fn at(spec: &LeaderSpec, start: Point, index: usize) -> Option<Self> {
        let mut t = Self::new(spec, start);
        (index <= t.waypoints.len()).then(|| {
            t.index = index;
            t
        })
    }

    /// How many waypoints the plan has.
    pub fn plan_len(&self) -> usize {
        self.waypoints.len()
    }

    /// Passes every waypoint within the arrival radius of `pos`.
    pub fn update(&mut self, pos: Point) {
        while self.index < self.waypoints.len()
            && pos.distance(self.waypoints[self.index]) <= self.radius
        {
            self.index += 1;
        }
    }

    pub fn current(&self) -> Option<Point> {
        self.waypoints.get(self.index).copied()
    }

    pub fn index(&self) -> usize {
        self.index
    }

    /// The frame angle and the leader's course: bearing to the current waypoint, or the
    /// final leg's course once the plan is done.
    pub fn course(&self, pos: Point) -> f64 {
        match self.current() {
            Some(wp) => bearing(pos, wp),
            None => self.final_course,
        }
    }
}

/// Distance from `p` to the segment `a`-`b`, and where along it `p` projects (0 at `a`,
/// 1 at `b`, beyond 1 past `b`).
fn distance_to_segment(p: Point, a: Point, b: Point) -> (f64, f64) {
    let (ax, ay) = (b.e - a.e, b.n - a.n);
    let len2 = ax * ax + ay * ay;
    if len2 == 0.0 {
        return (p.distance(a), 1.0);
    }
    let along = ((p.e - a.e) * ax + (p.n - a.n) * ay) / len2;
    let s = along.clamp(0.0, 1.0);
    (p.distance(Point::new(a.e + s * ax, a.n + s * ay)), along)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> LeaderSpec {
        LeaderSpec {
            speed_mps: 1.5,
            waypoints: vec![Point::new(300.0, 0.0), Point::new(300.0, 400.0)],
            arrival_radius_m: 5.0,
            turns: crate::mission::Turns::Waypoint,
            frame: crate::mission::Frame::Paper,
            depth_m: 0.0,
        }
    }

    #[test]
    fn advances_within_radius_and_holds_final_course() {
        let mut t = WaypointTracker::new(&spec(), Point::new(0.0, 0.0));
        assert_eq!(t.index(), 0);
        assert!((t.course(Point::new(0.0, 0.0)).to_degrees() - 90.0).abs() < 1e-9);
        t.update(Point::new(296.0, 0.0));
        assert_eq!(t.index(), 1);
        assert!(t.course(Point::new(296.0, 0.0)).to_degrees().abs() < 1.0);
        t.update(Point::new(300.0, 396.0));
        assert_eq!(t.current(), None);
        // Final leg is northbound: the course stays north wherever the leader drifts.
        assert!(t.course(Point::new(500.0, 900.0)).abs() < 1e-9);
    }

    #[test]
    fn resume_picks_the_nearest_leg() {
        let s = spec();
        let o = Point::new(0.0, 0.0);
        assert_eq!(
            WaypointTracker::resume(&s, o, Point::new(150.0, 3.0)).index(),
            0
        );
        assert_eq!(
            WaypointTracker::resume(&s, o, Point::new(302.0, 150.0)).index(),
            1
        );
        // Inside the first waypoint's radius: it is passed.
        assert_eq!(
            WaypointTracker::resume(&s, o, Point::new(298.0, 1.0)).index(),
            1
        );
        assert_eq!(
            WaypointTracker::resume(&s, o, Point::new(300.0, 399.0)).index(),
            2
        );
        assert_eq!(
            WaypointTracker::resume(&s, o, o),
            WaypointTracker::new(&s, o)
        );
        // Beyond the end of the plan: done, holding the final course (north), not
        // turning back to the last waypoint.
        let past = WaypointTracker::resume(&s, o, Point::new(300.0, 600.0));
        assert_eq!(past.current(), None);
        assert!(past.course(Point::new(300.0, 600.0)).abs() < 1e-9);
    }

    #[test]
    fn a_repeated_final_waypoint_keeps_the_leg_course() {
        let s = LeaderSpec {
            speed_mps: 1.0,
            waypoints: vec![Point::new(100.0, 0.0), Point::new(100.0, 0.0)],
            arrival_radius_m: 5.0,
            turns: crate::mission::Turns::Waypoint,
            frame: crate::mission::Frame::Paper,
            depth_m: 0.0,
        };
        let mut t = WaypointTracker::new(&s, Point::new(0.0, 0.0));
        t.update(Point::new(100.0, 0.0));
        assert!((t.course(Point::new(100.0, 0.0)).to_degrees() - 90.0).abs() < 1e-9);
    }
}
