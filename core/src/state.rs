//! Vehicle states and the messages between the parts: navigation, setpoints, and the
//! state a vehicle broadcasts to its followers. Angles are compass radians inside.

use crate::geometry::Point;

/// What an agent made of one range: fused, rejected as an outlier, or not usable (see
/// `shoal_agent::fusion`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum RangeUse {
    Used,
    /// Its innovation lay beyond the gate.
    Outlier,
    /// Before any navigation report, from where this vehicle already is, from a partner
    /// no better than itself, or with the sender nearly above or below.
    Unusable,
}

impl RangeUse {
    pub const ALL: [RangeUse; 3] = [RangeUse::Used, RangeUse::Outlier, RangeUse::Unusable];

    pub fn name(self) -> &'static str {
        match self {
            RangeUse::Used => "used",
            RangeUse::Outlier => "outlier",
            RangeUse::Unusable => "unusable",
        }
    }
}

/// A vehicle's navigation solution at `t_s` (from the simulated world or an autopilot).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nav {
    pub t_s: f64,
    pub pos: Point,
    /// Compass radians.
    pub heading: f64,
    /// Surge speed through the water (m/s).
    pub speed_mps: f64,
    /// The uncertainty the navigation states with the position: one axis's standard
    /// deviation (m); 0 for one that states none (`nav`'s `sd_m` absent).
    pub sd_m: f64,
    /// Depth below the surface (m; 0 at the surface, `nav`'s `depth_m` absent).
    pub depth_m: f64,
}

/// What a setpoint asks the autopilot to do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SetpointMode {
    /// Steer `heading` at `speed_mps` until `valid_until_s`; an autopilot drops an older
    /// track setpoint and stops.
    Track,
    /// Loiter around this point, by itself, until told otherwise (it does not expire).
    Hold(Point),
    /// Zero thrust: the vehicle rises to the surface; it does not expire.
    Stop,
}

/// A holding autopilot loiters within this radius of its point (m)...
pub const HOLD_RADIUS_M: f64 = 10.0;
/// ...and goes back to it at this speed (m/s, or the vehicle's top speed if less).
pub const HOLD_SPEED_MPS: f64 = 1.0;

/// What a holding autopilot at `pos` commands to loiter around `point`: the compass
/// heading (rad) back to it and [`HOLD_SPEED_MPS`] (at most `speed_max_mps`) once it has
/// drifted beyond [`HOLD_RADIUS_M`], else no thrust (`None` heading: keep the present
/// one). The simulated frontseat and the autopilot bridges decide it here, once.
pub fn hold_command(pos: Point, point: Point, speed_max_mps: f64) -> (Option<f64>, f64) {
    if pos.distance(point) > HOLD_RADIUS_M {
        (
            Some(crate::geometry::bearing(pos, point)),
            HOLD_SPEED_MPS.min(speed_max_mps),
        )
    } else {
        (None, 0.0)
    }
}

impl SetpointMode {
    pub fn name(self) -> &'static str {
        match self {
            SetpointMode::Track => "track",
            SetpointMode::Hold(_) => "hold",
            SetpointMode::Stop => "stop",
        }
    }
}

/// What the agent asks of its vehicle's autopilot (the frontseat).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    pub t_s: f64,
    /// Compass radians (for `Track`).
    pub heading: f64,
    pub speed_mps: f64,
    pub mode: SetpointMode,
    /// The depth to hold (m; for `Track` and `Hold`: a `Stop` surfaces).
    pub depth_m: f64,
    /// Mission time after which a `Track` setpoint is dropped (infinite for the others).
    pub valid_until_s: f64,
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
    /// Its depth (m) and the uncertainty its navigation stated (one axis's standard
    /// deviation, m): both 0 in the paper's frame, which carries neither.
    pub depth_m: f64,
    pub sd_m: f64,
}
