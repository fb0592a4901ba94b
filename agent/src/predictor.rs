//! Leader predictors: the follower's estimate of its leader's state between the rare
//! acoustic updates.

use shoal_core::mission::{LeaderSpec, PredictorKind};
use shoal_core::state::SharedState;
use shoal_core::waypoint::WaypointTracker;
use shoal_core::Point;

/// A top leader's waypoint plan, as every vehicle reads it from the mission file.
#[derive(Debug, Clone, PartialEq)]
pub struct LeaderPlan {
    pub spec: LeaderSpec,
    pub start: Point,
}

impl LeaderPlan {
    /// Where a leader at `from` gets to along its plan after `dist` metres, and its
    /// frame angle there. It steers straight at each waypoint, passes it within the
    /// arrival radius, and holds the final course after the last one.
    pub fn advance(&self, from: Point, dist: f64) -> (Point, f64) {
        let mut t = WaypointTracker::resume(&self.spec, self.start, from);
        let (mut p, mut left) = (from, dist.max(0.0));
        while left > 1e-9 {
            match t.current() {
                Some(wp) => {
                    // Reaching the arrival circle passes the waypoint.
                    let d = (p.distance(wp) - self.spec.arrival_radius_m).max(0.0);
                    let c = t.course(p);
                    if left < d {
                        p = p.advance(c, left);
                        left = 0.0;
                    } else {
                        p = p.advance(c, d);
                        left -= d;
                        t.update(p);
                        if t.current() == Some(wp) {
                            // Numerically short of the circle: step onto the waypoint.
                            t.update(wp);
                        }
                    }
                }
                None => {
                    p = p.advance(t.course(p), left);
                    left = 0.0;
                }
            }
        }
        (p, t.course(p))
    }
}

/// The estimated leader state at some `now`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub pos: Point,
    pub frame_angle: f64,
    pub speed_mps: f64,
    /// `now - t_fix` of the state it comes from.
    pub age_s: f64,
}

/// Predicts the leader's state at `now` from its last received state.
///
/// `hold` uses the state as it is; `dead-reckoning` advances its position along the
/// broadcast heading at the broadcast speed for the state's age; `plan` advances it
/// along the leader's waypoint plan at the broadcast speed, turning where the leader
/// will turn, with the frame angle the leader will have there (it falls back to
/// dead reckoning without a plan). A state from the future (clock skew between
/// vehicles) is used with age 0 rather than run backwards.
pub fn predict(
    kind: PredictorKind,
    plan: Option<&LeaderPlan>,
    s: &SharedState,
    now: f64,
) -> Estimate {
    let age = (now - s.t_fix_s).max(0.0);
    let (pos, frame_angle) = match (kind, plan) {
        (PredictorKind::Hold, _) => (s.pos, s.frame_angle),
        // (The `mission` predictor is the agent's estimator; asked of here, for a
        // neighbour's prediction, it is the plan's.)
        (PredictorKind::Plan | PredictorKind::Mission, Some(plan)) => {
            plan.advance(s.pos, s.speed_mps * age)
        }
        (PredictorKind::DeadReckoning | PredictorKind::Plan | PredictorKind::Mission, _) => {
            (s.pos.advance(s.heading, s.speed_mps * age), s.frame_angle)
        }
    };
    Estimate {
        pos,
        frame_angle,
        speed_mps: s.speed_mps,
        age_s: age,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn state() -> SharedState {
        SharedState {
            src: 0,
            seq: 3,
            t_fix_s: 40.0,
            pos: Point::new(60.0, 0.0),
            heading: PI / 2.0,
            speed_mps: 1.5,
            frame_angle: PI / 2.0,
            depth_m: 0.0,
            sd_m: 0.0,
        }
    }

    #[test]
    fn hold_keeps_the_last_state() {
        let e = predict(PredictorKind::Hold, None, &state(), 50.0);
        assert_eq!(e.pos, Point::new(60.0, 0.0));
        assert_eq!(e.age_s, 10.0);
    }

    #[test]
    fn dead_reckoning_advances_along_the_broadcast_heading() {
        let e = predict(PredictorKind::DeadReckoning, None, &state(), 50.0);
        assert!(
            (e.pos.e - 75.0).abs() < 1e-9 && e.pos.n.abs() < 1e-9,
            "{:?}",
            e.pos
        );
        assert_eq!(e.frame_angle, PI / 2.0);
        assert_eq!(e.speed_mps, 1.5);
        // Not backwards for a state stamped in the future.
        let e = predict(PredictorKind::DeadReckoning, None, &state(), 39.0);
        assert_eq!(e.pos, Point::new(60.0, 0.0));
    }

    #[test]
    fn plan_turns_where_the_leader_turns() {
        let plan = LeaderPlan {
            spec: LeaderSpec {
                speed_mps: 1.5,
                waypoints: vec![Point::new(300.0, 0.0), Point::new(300.0, 400.0)],
                arrival_radius_m: 5.0,
                turns: shoal_core::mission::Turns::Waypoint,
                frame: shoal_core::mission::Frame::Paper,
                depth_m: 0.0,
            },
            start: Point::new(0.0, 0.0),
        };
        let mut s = state();
        s.pos = Point::new(270.0, 0.0);
        // 20 s at 1.5 m/s = 30 m: 25 m to the arrival circle at (295, 0), then 5 m
        // towards (300, 400), 0.7 degrees east of north.
        let e = predict(PredictorKind::Plan, Some(&plan), &s, 60.0);
        assert!(
            (e.pos.e - 295.0625).abs() < 1e-3 && (e.pos.n - 4.9996).abs() < 1e-3,
            "{:?}",
            e.pos
        );
        assert!(
            e.frame_angle.to_degrees() < 1.0,
            "frame now north: {}",
            e.frame_angle.to_degrees()
        );
        // Past the plan: the final course holds.
        let (p, c) = plan.advance(Point::new(300.0, 390.0), 100.0);
        assert!((p.n - 490.0).abs() < 1e-6 && c.abs() < 1e-9, "{p:?}");
        // Without a plan it is dead reckoning.
        assert_eq!(
            predict(PredictorKind::Plan, None, &s, 60.0).pos,
            predict(PredictorKind::DeadReckoning, None, &s, 60.0).pos
        );
    }
}
