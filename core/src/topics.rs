//! The Zenoh key expressions and their JSON payloads, written once. The payloads of
//! INTERFACE.md's keys (`nav`, `setpoint`, `formation`) are fixed; the others are
//! shoal's own and documented in docs/runtime.md.
//!
//! Which keys may cross between hosts: only telemetry ([`TELEMETRY`]). The state a
//! follower steers by (`state`, `received`) and the simulated water (`acoustic/*`) stay
//! on the vehicle's own host, as there is no IP link under water.

use serde::{Deserialize, Serialize};

use crate::geometry::{deg_to_rad, rad_to_compass_deg, Point};
use crate::record::FrameKind;
use crate::state::{Nav, Setpoint, SharedState};

/// `shoal/<id>/nav`: the vehicle's navigation (simulated vehicle or autopilot bridge).
pub fn nav(id: &str) -> String {
    format!("shoal/{id}/nav")
}
/// `shoal/<id>/setpoint`: what the agent asks of the vehicle's autopilot.
pub fn setpoint(id: &str) -> String {
    format!("shoal/{id}/setpoint")
}
/// `shoal/<id>/formation`: a follower's own view of its error.
pub fn formation(id: &str) -> String {
    format!("shoal/{id}/formation")
}
/// `shoal/<id>/state`: the agent's broadcast state, to its own gateway (vehicle-local).
pub fn state(id: &str) -> String {
    format!("shoal/{id}/state")
}
/// `shoal/<id>/received`: states the gateway accepted from the water, to its agent (vehicle-local).
pub fn received(id: &str) -> String {
    format!("shoal/{id}/received")
}
/// `shoal/<id>/acoustic/tx`: frames the gateway puts on the simulated water.
pub fn acoustic_tx(id: &str) -> String {
    format!("shoal/{id}/acoustic/tx")
}
/// `shoal/<id>/acoustic/rx`: frames the simulated water delivers to this gateway.
pub fn acoustic_rx(id: &str) -> String {
    format!("shoal/{id}/acoustic/rx")
}
/// `shoal/<id>/gateway/status`: the gateway's link state and counters.
pub fn gateway_status(id: &str) -> String {
    format!("shoal/{id}/gateway/status")
}
/// `shoal/<id>/gateway/events`: what the gateway did with each frame (rx or drop).
pub fn gateway_events(id: &str) -> String {
    format!("shoal/{id}/gateway/events")
}
/// Frame events of the simulated water (tx, and losses in the channel).
pub const CHANNEL_EVENTS: &str = "shoal-sim/channel/events";

/// Key expressions that may cross between hosts (shore, other vehicles).
pub const TELEMETRY: [&str; 5] = [
    "shoal/*/nav",
    "shoal/*/setpoint",
    "shoal/*/formation",
    "shoal/*/gateway/status",
    "shoal/*/gateway/events",
];
/// Key expressions that must never leave a vehicle's host.
pub const VEHICLE_LOCAL: [&str; 3] = ["shoal/*/state", "shoal/*/received", "shoal/*/acoustic/**"];

fn r3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NavMsg {
    pub t_s: f64,
    pub e_m: f64,
    pub n_m: f64,
    pub heading_deg: f64,
    pub speed_mps: f64,
}

impl From<&Nav> for NavMsg {
    fn from(n: &Nav) -> Self {
        NavMsg {
            t_s: r3(n.t_s),
            e_m: n.pos.e,
            n_m: n.pos.n,
            heading_deg: rad_to_compass_deg(n.heading),
            speed_mps: n.speed_mps,
        }
    }
}

impl NavMsg {
    pub fn to_nav(&self) -> Nav {
        Nav {
            t_s: self.t_s,
            pos: Point::new(self.e_m, self.n_m),
            heading: deg_to_rad(self.heading_deg),
            speed_mps: self.speed_mps,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SetpointMsg {
    pub t_s: f64,
    pub heading_deg: f64,
    pub speed_mps: f64,
}

impl SetpointMsg {
    /// The setpoint as the autopilot takes it (the world applies exactly this).
    pub fn to_setpoint(&self) -> Setpoint {
        Setpoint {
            t_s: self.t_s,
            heading: deg_to_rad(self.heading_deg),
            speed_mps: self.speed_mps,
        }
    }
}

impl From<&Setpoint> for SetpointMsg {
    fn from(s: &Setpoint) -> Self {
        SetpointMsg {
            t_s: r3(s.t_s),
            heading_deg: rad_to_compass_deg(s.heading),
            speed_mps: s.speed_mps,
        }
    }
}

/// `ex_m`, `ey_m` and `estimate_age_s` are null while the follower has no usable
/// leader state (before its first fix, or `lost`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FormationMsg {
    pub t_s: f64,
    pub leader: String,
    pub ex_m: Option<f64>,
    pub ey_m: Option<f64>,
    pub estimate_age_s: Option<f64>,
    /// No fix for longer than `leader_timeout_s`: holding heading at the mission speed.
    pub lost: bool,
}

/// A vehicle state as JSON (agent to gateway, gateway to agent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateMsg {
    pub src: String,
    pub seq: u32,
    pub t_fix_s: f64,
    pub e_m: f64,
    pub n_m: f64,
    pub heading_deg: f64,
    pub speed_mps: f64,
    pub frame_deg: f64,
}

impl StateMsg {
    pub fn new(s: &SharedState, src: &str) -> Self {
        StateMsg {
            src: src.to_string(),
            seq: s.seq,
            t_fix_s: s.t_fix_s,
            e_m: s.pos.e,
            n_m: s.pos.n,
            heading_deg: s.heading.to_degrees(),
            speed_mps: s.speed_mps,
            frame_deg: s.frame_angle.to_degrees(),
        }
    }

    pub fn to_state(&self, src: u16) -> SharedState {
        SharedState {
            src,
            seq: self.seq,
            t_fix_s: self.t_fix_s,
            pos: Point::new(self.e_m, self.n_m),
            heading: deg_to_rad(self.heading_deg),
            speed_mps: self.speed_mps,
            frame_angle: deg_to_rad(self.frame_deg),
        }
    }
}

/// A frame on the simulated water, gateway to channel-sim (`tx`) or back (`rx`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AcousticMsg {
    /// Send time (`tx`) or end of reception (`rx`), mission seconds.
    pub t_s: f64,
    pub src: String,
    /// The polled leader of a request; null for a broadcast state.
    pub dst: Option<String>,
    pub kind: FrameKind,
    pub seq: u32,
    /// The sender's slot index (the loss key).
    pub slot: u64,
    /// The frame's bytes, in hex.
    pub hex: String,
}

/// `shoal/<id>/gateway/status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GatewayStatusMsg {
    pub t_s: f64,
    /// "up" or "down".
    pub link: String,
    pub frames_in: u64,
    pub frames_out: u64,
    pub drops: std::collections::BTreeMap<String, u64>,
    pub last_error: Option<String>,
}
