//! Vehicle states and the messages between the parts: navigation, setpoints, and the
//! state a vehicle broadcasts to its followers. Angles are compass radians inside.

use crate::geometry::Point;

/// A vehicle's navigation solution at `t_s` (from the simulated world or an autopilot).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nav {
    pub t_s: f64,
    pub pos: Point,
    /// Compass radians.
    pub heading: f64,
    /// Surge speed through the water (m/s).
    pub speed_mps: f64,
}

/// What the agent asks of its vehicle's autopilot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    pub t_s: f64,
    /// Compass radians.
    pub heading: f64,
    pub speed_mps: f64,
}

/// The state a vehicle broadcasts: what a follower needs to place its slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SharedState {
    /// Index of the sender in the mission's vehicle list.
    pub src: u16,
    pub seq: u32,
    /// Time of fix: the mission time at which the state was true.
    pub t_fix_s: f64,
    pub pos: Point,
    /// Compass radians.
    pub heading: f64,
    /// Commanded speed (the `u_l` of eq. 7 for its followers).
    pub speed_mps: f64,
    /// The leader-frame angle (compass radians) that its followers place their slots in.
    pub frame_angle: f64,
}

impl SharedState {
    /// Size of [`SharedState::to_plain_bytes`].
    pub const PLAIN_LEN: usize = 2 + 4 + 8 * 6;

    /// A plain little-endian encoding of every field at full precision. The simulator
    /// carries these bytes through the channel until the link layer's codec replaces it.
    pub fn to_plain_bytes(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(Self::PLAIN_LEN);
        b.extend_from_slice(&self.src.to_le_bytes());
        b.extend_from_slice(&self.seq.to_le_bytes());
        for x in [
            self.t_fix_s,
            self.pos.e,
            self.pos.n,
            self.heading,
            self.speed_mps,
            self.frame_angle,
        ] {
            b.extend_from_slice(&x.to_le_bytes());
        }
        b
    }

    /// The inverse of [`SharedState::to_plain_bytes`]; `None` if the length is wrong.
    pub fn from_plain_bytes(b: &[u8]) -> Option<SharedState> {
        if b.len() != Self::PLAIN_LEN {
            return None;
        }
        let f = |i: usize| f64::from_le_bytes(b[6 + 8 * i..14 + 8 * i].try_into().unwrap());
        Some(SharedState {
            src: u16::from_le_bytes([b[0], b[1]]),
            seq: u32::from_le_bytes(b[2..6].try_into().unwrap()),
            t_fix_s: f(0),
            pos: Point::new(f(1), f(2)),
            heading: f(3),
            speed_mps: f(4),
            frame_angle: f(5),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_bytes_round_trip() {
        let s = SharedState {
            src: 3,
            seq: 77,
            t_fix_s: 20.0,
            pos: Point::new(-1.5, 2.25),
            heading: 1.0,
            speed_mps: 1.5,
            frame_angle: 0.5,
        };
        let b = s.to_plain_bytes();
        assert_eq!(b.len(), SharedState::PLAIN_LEN);
        assert_eq!(SharedState::from_plain_bytes(&b), Some(s));
        assert_eq!(SharedState::from_plain_bytes(&b[1..]), None);
    }
}
