//! Leader predictors: the follower's estimate of its leader's state between the rare
//! acoustic updates.

use shoal_core::mission::PredictorKind;
use shoal_core::state::SharedState;
use shoal_core::Point;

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
/// broadcast heading at the broadcast speed for the state's age. A state from the
/// future (clock skew between vehicles) is used with age 0 rather than run backwards.
pub fn predict(kind: PredictorKind, s: &SharedState, now: f64) -> Estimate {
    let age = (now - s.t_fix_s).max(0.0);
    let pos = match kind {
        PredictorKind::Hold => s.pos,
        PredictorKind::DeadReckoning => s.pos.advance(s.heading, s.speed_mps * age),
    };
    Estimate {
        pos,
        frame_angle: s.frame_angle,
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
        }
    }

    #[test]
    fn hold_keeps_the_last_state() {
        let e = predict(PredictorKind::Hold, &state(), 50.0);
        assert_eq!(e.pos, Point::new(60.0, 0.0));
        assert_eq!(e.age_s, 10.0);
    }

    #[test]
    fn dead_reckoning_advances_along_the_broadcast_heading() {
        let e = predict(PredictorKind::DeadReckoning, &state(), 50.0);
        assert!(
            (e.pos.e - 75.0).abs() < 1e-9 && e.pos.n.abs() < 1e-9,
            "{:?}",
            e.pos
        );
        assert_eq!(e.frame_angle, PI / 2.0);
        assert_eq!(e.speed_mps, 1.5);
        // Not backwards for a state stamped in the future.
        let e = predict(PredictorKind::DeadReckoning, &state(), 39.0);
        assert_eq!(e.pos, Point::new(60.0, 0.0));
    }
}
