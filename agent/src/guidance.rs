//! The paper's line-of-sight guidance laws: heading and speed setpoints from the
//! formation errors in the leader frame.
//!
//! Compass form of eq. 6: `psi_d = theta - atan(ey / delta)`. The paper writes `+` with
//! angles counter-clockwise from east; with compass angles (clockwise from north) a
//! follower to starboard of its slot (`ey > 0`) must turn to port, hence the minus.

use shoal_core::geometry::wrap_2pi;
use shoal_core::mission::Guidance;

/// The lookahead distance `delta` for the current errors.
pub fn lookahead(g: &Guidance, ex: f64, ey: f64) -> f64 {
    match *g {
        Guidance::Paper { lookahead_m, .. } => lookahead_m,
        // Section IV.C: delta = kc + ka * sgn(|ex| - |ey|). With sgn(0) = 0.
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
