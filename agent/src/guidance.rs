//! Guidance laws: the paper's line-of-sight laws (heading and speed setpoints from the
//! formation errors in the leader frame) and shoal's slot tracker ([`shoal_command`]).
//!
//! Compass form of eq. 6: `psi_d = theta - atan(ey / delta)`. The paper writes `+` with
//! angles counter-clockwise from east; with compass angles (clockwise from north) a
//! follower to starboard of its slot (`ey > 0`) must turn to port, hence the minus.

use shoal_core::geometry::{wrap_2pi, Point};
use shoal_core::mission::Guidance;

use crate::estimator::SlotEstimate;

/// The lookahead distance `delta` for the current errors.
pub fn lookahead(g: &Guidance, ex: f64, ey: f64) -> f64 {
    match *g {
        Guidance::Paper { lookahead_m, .. } => lookahead_m,
        // Section IV.C: delta = kc + ka * sgn(|ex| - |ey|). With sgn(0) = 0.
        Guidance::Shoal { .. } => 10.0,
        Guidance::PaperImproved { kc, ka, .. } => {
            let d = ex.abs() - ey.abs();
            let sgn = if d > 0.0 {
                1.0
            } else if d < 0.0 {
                -1.0
            } else {
                0.0
            };
            kc + ka * sgn
        }
    }
}

fn speed_gain(g: &Guidance) -> f64 {
    match *g {
        Guidance::Paper { speed_gain, .. } | Guidance::PaperImproved { speed_gain, .. } => {
            speed_gain
        }
        Guidance::Shoal { .. } => 3.0 / std::f64::consts::PI,
    }
}

/// Heading (compass radians, [0, 2 pi)) and speed (m/s, never negative) setpoints.
///
/// `theta` is the leader frame angle, `u_l` the leader's broadcast speed, `(ex, ey)` the
/// formation errors `Fx - Dx`, `Fy - Dy`. Eq. 6 (with the atan that the printed yaw
/// formula of section IV.C dropped) and eq. 7 with `chi = speed_gain * atan(ex)`.
pub fn command(g: &Guidance, theta: f64, u_l: f64, ex: f64, ey: f64) -> (f64, f64) {
    let delta = lookahead(g, ex, ey);
    let heading = wrap_2pi(theta - (ey / delta).atan());
    let speed = (u_l - speed_gain(g) * ex.atan()).max(0.0);
    (heading, speed)
}

/// shoal's law, the integral it keeps between steps.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ShoalIntegral(pub f64, pub f64);

/// shoal's law: the heading and speed through the water that make good the slot's own
/// ground velocity plus a correction `kp e + ki integral(e)` towards it (`e` the slot
/// less the vehicle's position; the correction at most `max_correction_mps`), the
/// estimated water `current` taken out. The speed is at most `speed_max`; the
/// integral grows only near the slot and while the speed is not saturated
/// (anti-windup), and its share is at most half the correction. Never commands way against the slot's motion: a
/// vehicle ahead of its slot slows down rather than turning back.
#[allow(clippy::too_many_arguments)]
pub fn shoal_command(
    (kp, ki, max_correction): (f64, f64, f64),
    slot: &SlotEstimate,
    pos: Point,
    current: (f64, f64),
    integral: &mut ShoalIntegral,
    dt: f64,
    speed_max: f64,
) -> (f64, f64) {
    let e = (slot.pos.e - pos.e, slot.pos.n - pos.n);
    let limit = |v: (f64, f64), m: f64| {
        let n = v.0.hypot(v.1);
        if n > m && n > 0.0 {
            (v.0 * m / n, v.1 * m / n)
        } else {
            v
        }
    };
    let i_share = if ki > 0.0 {
        limit((ki * integral.0, ki * integral.1), 0.5 * max_correction)
    } else {
        (0.0, 0.0)
    };
    let corr = limit((kp * e.0 + i_share.0, kp * e.1 + i_share.1), max_correction);
    let mut w = (
        slot.vel.0 + corr.0 - current.0,
        slot.vel.1 + corr.1 - current.1,
    );
    // Along the slot's direction of motion, never backwards.
    let (fs, fc) = slot.frame_angle.sin_cos();
    let along = w.0 * fs + w.1 * fc;
    if along < 0.0 {
        w = (w.0 - along * fs, w.1 - along * fc);
    }
    let speed = w.0.hypot(w.1);
    let heading = if speed > 1e-6 {
        wrap_2pi(w.0.atan2(w.1))
    } else {
        wrap_2pi(slot.frame_angle)
    };
    // Only near the slot (within a quarter of the largest correction): a large error
    // is the approach, and integrating it would overshoot.
    let near = kp * e.0.hypot(e.1) <= 0.25 * max_correction;
    if speed < speed_max && ki > 0.0 && near {
        integral.0 += e.0 * dt;
        integral.1 += e.1 * dt;
        // No more than what half the correction needs.
        let cap = 0.5 * max_correction / ki;
        *integral = {
            let (a, b) = limit((integral.0, integral.1), cap);
            ShoalIntegral(a, b)
        };
    }
    (heading, speed.min(speed_max))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    const PAPER: Guidance = Guidance::Paper {
        lookahead_m: 10.0,
        speed_gain: 3.0 / PI,
    };
    const IMPROVED: Guidance = Guidance::PaperImproved {
        kc: 15.0,
        ka: 5.0,
        speed_gain: 3.0 / PI,
    };

    #[test]
    fn follower_to_starboard_of_its_slot_turns_to_port() {
        // Frame north (0 rad). ey = +10 m (starboard of slot), delta 10: atan(1) = 45 deg.
        let (h, _) = command(&PAPER, 0.0, 1.5, 0.0, 10.0);
        assert!(
            (h.to_degrees() - 315.0).abs() < 1e-9,
            "heading {}",
            h.to_degrees()
        );
        // To port of its slot: turns to starboard.
        let (h, _) = command(&PAPER, 0.0, 1.5, 0.0, -10.0);
        assert!((h.to_degrees() - 45.0).abs() < 1e-9);
        // Eastbound frame: a follower south of its slot (starboard) heads north of east.
        let (h, _) = command(&PAPER, PI / 2.0, 1.5, 0.0, 5.0);
        assert!(h.to_degrees() < 90.0);
    }

    #[test]
    fn eq7_speed_slows_a_follower_ahead_and_never_reverses() {
        // ex = +1 m ahead of slot: u = 1.5 - (3/pi) * atan(1) = 1.5 - 0.75 = 0.75.
        let (_, u) = command(&PAPER, 0.0, 1.5, 1.0, 0.0);
        assert!((u - 0.75).abs() < 1e-12, "{u}");
        // Far behind: approaches u_l + 1.5.
        let (_, u) = command(&PAPER, 0.0, 1.5, -1e6, 0.0);
        assert!((u - 3.0).abs() < 1e-5);
        // Far ahead: u_l - 1.5 = 0, never negative.
        let (_, u) = command(&PAPER, 0.0, 1.0, 1e6, 0.0);
        assert_eq!(u, 0.0);
    }

    fn slot(e: f64, n: f64, heading_deg: f64, speed: f64) -> SlotEstimate {
        let h = heading_deg.to_radians();
        SlotEstimate {
            pos: Point::new(e, n),
            frame_angle: h,
            vel: (speed * h.sin(), speed * h.cos()),
            speed_mps: speed,
        }
    }

    const GAINS: (f64, f64, f64) = (0.1, 0.001, 1.0);

    #[test]
    fn shoal_law_on_its_slot_makes_good_the_slots_velocity_through_the_current() {
        let mut i = ShoalIntegral::default();
        // On the slot, northbound at 1.5 m/s, a 0.1 m/s set to the east: head a little
        // west of north, at the speed through the water that makes 1.5 m/s good.
        let (h, u) = shoal_command(
            GAINS,
            &slot(0.0, 0.0, 0.0, 1.5),
            Point::new(0.0, 0.0),
            (0.1, 0.0),
            &mut i,
            0.1,
            2.5,
        );
        assert!((u - 1.5f64.hypot(0.1)).abs() < 1e-9, "{u}");
        assert!(
            (h - (2.0 * PI - (0.1f64).atan2(1.5))).abs() < 1e-9,
            "{}",
            h.to_degrees()
        );
        // 10 m to port of the slot (west of it): turns to starboard, faster.
        let (h, u) = shoal_command(
            GAINS,
            &slot(0.0, 0.0, 0.0, 1.5),
            Point::new(-10.0, 0.0),
            (0.0, 0.0),
            &mut i,
            0.1,
            2.5,
        );
        assert!(h > 0.0 && h < PI / 2.0 && u > 1.5, "{} {u}", h.to_degrees());
    }

    #[test]
    fn shoal_law_slows_a_vehicle_ahead_of_its_slot_never_turns_it_back() {
        let mut i = ShoalIntegral::default();
        // 50 m ahead: the correction (at most 1 m/s) leaves 0.5 m/s forward.
        let (h, u) = shoal_command(
            GAINS,
            &slot(0.0, 0.0, 0.0, 1.5),
            Point::new(0.0, 50.0),
            (0.0, 0.0),
            &mut i,
            0.1,
            2.5,
        );
        assert!(h.abs() < 1e-9 && (u - 0.5).abs() < 1e-9, "{h} {u}");
        // Ahead of a slot that moves slower than the largest correction: it stops.
        let (_, u) = shoal_command(
            GAINS,
            &slot(0.0, 0.0, 0.0, 0.3),
            Point::new(0.0, 50.0),
            (0.0, 0.0),
            &mut i,
            0.1,
            2.5,
        );
        assert!(u.abs() < 1e-9, "{u}");
    }

    #[test]
    fn shoal_law_integral_removes_a_steady_error_and_is_bounded() {
        let mut i = ShoalIntegral::default();
        for _ in 0..100_000 {
            shoal_command(
                GAINS,
                &slot(0.0, 0.0, 0.0, 1.5),
                Point::new(-2.0, 0.0),
                (0.0, 0.0),
                &mut i,
                0.1,
                2.5,
            );
        }
        let far = ShoalIntegral::default();
        let mut j = far;
        shoal_command(
            GAINS,
            &slot(0.0, 0.0, 0.0, 1.5),
            Point::new(-30.0, 0.0),
            (0.0, 0.0),
            &mut j,
            0.1,
            2.5,
        );
        assert_eq!(j, far, "no integral on the approach");
        // Its share is capped at half the correction: 0.5 m/s.
        assert!((0.001 * i.0.hypot(i.1) - 0.5).abs() < 1e-9, "{i:?}");
    }

    #[test]
    fn improved_lookahead_switches_on_the_larger_error() {
        assert_eq!(lookahead(&IMPROVED, 10.0, 2.0), 20.0);
        assert_eq!(lookahead(&IMPROVED, -2.0, 10.0), 10.0);
        assert_eq!(lookahead(&IMPROVED, 3.0, -3.0), 15.0);
        assert_eq!(lookahead(&PAPER, 10.0, 2.0), 10.0);
        // Keeps the atan: ey = 10, |ex| < |ey| -> delta 10, 45 deg to port.
        let (h, _) = command(&IMPROVED, 0.0, 1.5, 0.0, 10.0);
        assert!((h.to_degrees() - 315.0).abs() < 1e-9);
    }
}
