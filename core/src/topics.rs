//! The Zenoh key expressions and their JSON payloads, written once. The payloads of
//! `nav`, `setpoint` and `formation` are fixed for outside scripts (docs/interface.md);
//! the others are shoal's own and documented in docs/runtime.md.
//!
//! Which keys may cross between hosts: only telemetry ([`TELEMETRY`]), and into a
//! vehicle the shore's one command, the abort ([`SHORE_COMMANDS`]). The state a follower
//! steers by (`state`, `received`), the simulated water (`acoustic/*`) and the abort key
//! stay on the vehicle's own host, as there is no IP link under water.

use serde::{Deserialize, Serialize};

use crate::fixed::round;
use crate::geometry::{deg_to_rad, rad_to_compass_deg, Point};
use crate::record::FrameKind;
use crate::state::{Nav, Setpoint, SetpointMode, SharedState};

// Every per-vehicle key is written once, as its wildcard form `shoal/*/...`: the
// functions fill in a vehicle id, the shells subscribe to the wildcard itself, and
// [`TELEMETRY`] / [`VEHICLE_LOCAL`] list these constants, so a key cannot drift
// between the code, the lists and the lake-trial access control.

/// Every vehicle's `nav`.
pub const ALL_NAV: &str = "shoal/*/nav";
/// Every simulated vehicle's `truth`.
pub const ALL_TRUTH: &str = "shoal/*/truth";
/// Every vehicle's `setpoint`.
pub const ALL_SETPOINT: &str = "shoal/*/setpoint";
/// Every vehicle's `formation`.
pub const ALL_FORMATION: &str = "shoal/*/formation";
/// Every vehicle's `state`.
pub const ALL_STATE: &str = "shoal/*/state";
/// Every vehicle's `received`.
pub const ALL_RECEIVED: &str = "shoal/*/received";
/// Every vehicle's `acoustic/tx`.
pub const ALL_ACOUSTIC_TX: &str = "shoal/*/acoustic/tx";
/// Every vehicle's `acoustic/rx`.
pub const ALL_ACOUSTIC_RX: &str = "shoal/*/acoustic/rx";
/// Everything on every vehicle's simulated water (`acoustic/tx`, `acoustic/rx`, and
/// any acoustic key added later, which then stays vehicle-local without a list edit).
pub const ALL_ACOUSTIC: &str = "shoal/*/acoustic/**";
/// Every vehicle's `gateway/status`.
pub const ALL_GATEWAY_STATUS: &str = "shoal/*/gateway/status";
/// Every vehicle's `gateway/events`.
pub const ALL_GATEWAY_EVENTS: &str = "shoal/*/gateway/events";
/// Every vehicle's `emu/command`.
pub const ALL_EMU_COMMAND: &str = "shoal/*/emu/command";
/// Every vehicle's `emu/status`.
pub const ALL_EMU_STATUS: &str = "shoal/*/emu/status";
/// Every vehicle's `abort`.
pub const ALL_ABORT: &str = "shoal/*/abort";
/// Every vehicle's `bridge/status`.
pub const ALL_BRIDGE_STATUS: &str = "shoal/*/bridge/status";
/// Every vehicle's `mission`.
pub const ALL_MISSION: &str = "shoal/*/mission";

/// The key of vehicle `id` from a wildcard form: its single `*` becomes the id.
fn of_vehicle(all: &str, id: &str) -> String {
    all.replacen('*', id, 1)
}

/// `shoal/<id>/nav`: the vehicle's navigation (simulated vehicle or autopilot bridge).
pub fn nav(id: &str) -> String {
    of_vehicle(ALL_NAV, id)
}
/// `shoal/<id>/truth`: where a simulated vehicle truly is (a [`NavMsg`]), from the
/// simulated world to the recorder only, for a vehicle whose navigation is not
/// `perfect`. Simulation only: no agent reads it, and a real trial has none.
pub fn truth(id: &str) -> String {
    of_vehicle(ALL_TRUTH, id)
}
/// `shoal/<id>/setpoint`: what the agent asks of the vehicle's autopilot.
pub fn setpoint(id: &str) -> String {
    of_vehicle(ALL_SETPOINT, id)
}
/// `shoal/<id>/formation`: a follower's own view of its error.
pub fn formation(id: &str) -> String {
    of_vehicle(ALL_FORMATION, id)
}
/// `shoal/<id>/state`: the agent's broadcast state, to its own gateway (vehicle-local).
pub fn state(id: &str) -> String {
    of_vehicle(ALL_STATE, id)
}
/// `shoal/<id>/received`: states the gateway accepted from the water, to its agent (vehicle-local).
pub fn received(id: &str) -> String {
    of_vehicle(ALL_RECEIVED, id)
}
/// `shoal/<id>/acoustic/tx`: frames the gateway puts on the simulated water.
pub fn acoustic_tx(id: &str) -> String {
    of_vehicle(ALL_ACOUSTIC_TX, id)
}
/// `shoal/<id>/acoustic/rx`: frames the simulated water delivers to this gateway.
pub fn acoustic_rx(id: &str) -> String {
    of_vehicle(ALL_ACOUSTIC_RX, id)
}
/// `shoal/<id>/gateway/status`: the gateway's link state and counters.
pub fn gateway_status(id: &str) -> String {
    of_vehicle(ALL_GATEWAY_STATUS, id)
}
/// Every how many control ticks a gateway puts its status (once a mission second):
/// at the ticks `k` that are multiples of it.
pub fn status_every(control_period_s: f64) -> u64 {
    (round(1.0 / control_period_s) as u64).max(1)
}
/// `shoal/<id>/gateway/events`: what the gateway did with each frame (rx or drop).
pub fn gateway_events(id: &str) -> String {
    of_vehicle(ALL_GATEWAY_EVENTS, id)
}
/// `shoal/<id>/emu/command`: `"vanish"` or `"appear"`, to the vehicle's uwm2000-emu.
pub fn emu_command(id: &str) -> String {
    of_vehicle(ALL_EMU_COMMAND, id)
}
/// `shoal/<id>/emu/status`: the uwm2000-emu's presence and byte counters.
pub fn emu_status(id: &str) -> String {
    of_vehicle(ALL_EMU_STATUS, id)
}

/// `shoal/<id>/bridge/status`: the autopilot bridge's health (connected, how old its
/// navigation and its setpoint are, what it executes), every mission second.
pub fn bridge_status(id: &str) -> String {
    of_vehicle(ALL_BRIDGE_STATUS, id)
}

/// `shoal/<id>/abort`: a put here asks the vehicle's gateway to abort the mission (its
/// agent takes `safety.on_end`, its modem sends an abort frame at its next transmit
/// opportunity). Vehicle-local; the shore's certificate may put it (see
/// [`SHORE_COMMANDS`]).
pub fn abort(id: &str) -> String {
    of_vehicle(ALL_ABORT, id)
}

/// `shoal/<id>/mission`: the mission file its agent runs ([`MissionMsg`]), put when the
/// agent starts and every few seconds, so that a recorder or a view that knows nothing
/// but an endpoint learns which mission it sees.
pub fn mission(id: &str) -> String {
    of_vehicle(ALL_MISSION, id)
}

/// The vehicle id in a `shoal/<id>/...` key; `None` for any other key (such as
/// [`CHANNEL_EVENTS`]), an empty id, or a wildcard in the id's place.
pub fn vehicle_of(key: &str) -> Option<&str> {
    let (id, _rest) = key.strip_prefix("shoal/")?.split_once('/')?;
    (!id.is_empty() && !id.contains('*')).then_some(id)
}

/// Frame events of the simulated water (tx, and losses in the channel).
pub const CHANNEL_EVENTS: &str = "shoal-sim/channel/events";
/// How far `shoal up --lockstep`'s recorder has every sample (its part of the barrier).
pub const RECORDED: &str = "shoal-sim/recorder/recorded";

/// Key expressions that may cross between hosts (shore, other vehicles).
pub const TELEMETRY: [&str; 9] = [
    ALL_NAV,
    ALL_SETPOINT,
    ALL_FORMATION,
    ALL_GATEWAY_STATUS,
    ALL_GATEWAY_EVENTS,
    ALL_EMU_COMMAND,
    ALL_EMU_STATUS,
    ALL_MISSION,
    ALL_BRIDGE_STATUS,
];
/// Key expressions that must never leave a vehicle's host.
pub const VEHICLE_LOCAL: [&str; 4] = [ALL_STATE, ALL_RECEIVED, ALL_ACOUSTIC, ALL_ABORT];
/// Key expressions of the simulated world alone, granted to no vehicle: where each
/// simulated vehicle truly is. A vehicle's router grants it to nobody (its agent must
/// never steer by the truth), and the fleet's routers carry it nowhere, so a multi-host
/// bench trial's shore records belief only; `shoal up` on one host records it.
pub const SIMULATION: [&str; 1] = [ALL_TRUTH];
/// The vehicle-local keys the shore may put (in only: nobody off the host reads them),
/// and the only thing off the host that may steer a vehicle: the abort.
pub const SHORE_COMMANDS: [&str; 1] = [ALL_ABORT];
/// Telemetry that only the vehicle's own host may write: another host may read a
/// vehicle's navigation and setpoint, but must not steer it or fake where it is.
pub const VEHICLE_INPUTS: [&str; 2] = [ALL_SETPOINT, ALL_NAV];

/// Whether key expression `pattern` matches every key that `key` matches, for the
/// `*` (one chunk) and `**` (any number of chunks) of Zenoh key expressions; a `*`
/// in `key` is matched only by a wildcard in `pattern`.
pub fn includes(pattern: &str, key: &str) -> bool {
    fn go(p: &[&str], k: &[&str]) -> bool {
        match (p.first(), k.first()) {
            (None, None) => true,
            (Some(&"**"), _) => go(&p[1..], k) || (!k.is_empty() && go(p, &k[1..])),
            (Some(&"*"), Some(&c)) => c != "**" && go(&p[1..], &k[1..]),
            (Some(a), Some(b)) => a == b && go(&p[1..], &k[1..]),
            _ => false,
        }
    }
    let p: Vec<&str> = pattern.split('/').collect();
    let k: Vec<&str> = key.split('/').collect();
    go(&p, &k)
}

fn r3(x: f64) -> f64 {
    round(x * 1e3) / 1e3
}

/// `shoal/<id>/nav`. The first five fields are the interface's; a frontseat may also
/// say what it is doing (`autopilot`: the mode it executes) and whether that is a
/// `stop` because its `track` setpoint expired (`setpoint_expired`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NavMsg {
    pub t_s: f64,
    pub e_m: f64,
    pub n_m: f64,
    pub heading_deg: f64,
    pub speed_mps: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub autopilot: Option<ModeName>,
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub setpoint_expired: bool,
    /// With the mission's `[origin]`: where `e_m`, `n_m` is on the globe (WGS84
    /// degrees, see `shoal_core::geodesy`); absent without one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lat_deg: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lon_deg: Option<f64>,
    /// The uncertainty the navigation states with the position: one axis's standard
    /// deviation (m); absent from a navigation that states none (a simulated `perfect`
    /// one, or a frontseat that does not say).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sd_m: Option<f64>,
    /// Depth (m); absent at the surface (a surface vehicle's, or one not yet dived).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_m: Option<f64>,
}

/// A depth as a message field: absent at the surface.
fn depth_field(depth_m: f64) -> Option<f64> {
    (depth_m != 0.0).then_some(depth_m)
}

impl NavMsg {
    /// `nav` with its latitude and longitude when there is an `origin`.
    pub fn located(nav: &Nav, origin: Option<&crate::geodesy::Origin>) -> NavMsg {
        let (lat_deg, lon_deg) = match origin.map(|o| o.to_lat_lon(nav.pos)) {
            Some((la, lo)) => (Some(la), Some(lo)),
            None => (None, None),
        };
        NavMsg {
            lat_deg,
            lon_deg,
            ..NavMsg::from(nav)
        }
    }
}

impl From<&Nav> for NavMsg {
    fn from(n: &Nav) -> Self {
        NavMsg {
            t_s: r3(n.t_s),
            e_m: n.pos.e,
            n_m: n.pos.n,
            heading_deg: rad_to_compass_deg(n.heading),
            speed_mps: n.speed_mps,
            autopilot: None,
            setpoint_expired: false,
            lat_deg: None,
            lon_deg: None,
            sd_m: None,
            depth_m: depth_field(n.depth_m),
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
            sd_m: self.sd_m.unwrap_or(0.0),
            depth_m: self.depth_m.unwrap_or(0.0),
        }
    }
}

/// `shoal/<id>/setpoint`. `t_s`, `heading_deg` and `speed_mps` are the interface's;
/// `mode` (default `track`), `valid_until_s` (a `track` setpoint's expiry, mission
/// seconds; without it the autopilot expires it `setpoint_ttl_s` after `t_s`) and the
/// point a `hold` loiters around are the frontseat contract of docs/runtime.md.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SetpointMsg {
    pub t_s: f64,
    pub heading_deg: f64,
    pub speed_mps: f64,
    #[serde(default)]
    pub mode: ModeName,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub valid_until_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_e_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hold_n_m: Option<f64>,
    /// The depth to hold (m); absent: the surface.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_m: Option<f64>,
}

/// A setpoint mode's name on the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ModeName {
    #[default]
    Track,
    Hold,
    Stop,
}

impl From<SetpointMode> for ModeName {
    fn from(m: SetpointMode) -> Self {
        match m {
            SetpointMode::Track => ModeName::Track,
            SetpointMode::Hold(_) => ModeName::Hold,
            SetpointMode::Stop => ModeName::Stop,
        }
    }
}

impl ModeName {
    /// What an autopilot executes of setpoint `s`: its mode, or `stop` once a `track`
    /// setpoint has `expired` (the frontseat, simulated or behind a bridge, stops).
    pub fn executing(s: &Setpoint, expired: bool) -> ModeName {
        if expired {
            ModeName::Stop
        } else {
            s.mode.into()
        }
    }
}

impl SetpointMsg {
    /// The setpoint as the autopilot takes it (the world applies exactly this). A
    /// `track` setpoint without `valid_until_s` expires `ttl_s` after it was sent; a
    /// `hold` without its point holds where it was sent from (`here`).
    pub fn to_setpoint(&self, ttl_s: f64, here: Point) -> Setpoint {
        let mode = match self.mode {
            ModeName::Track => SetpointMode::Track,
            ModeName::Stop => SetpointMode::Stop,
            ModeName::Hold => SetpointMode::Hold(match (self.hold_e_m, self.hold_n_m) {
                (Some(e), Some(n)) => Point::new(e, n),
                _ => here,
            }),
        };
        Setpoint {
            t_s: self.t_s,
            heading: deg_to_rad(self.heading_deg),
            speed_mps: self.speed_mps,
            mode,
            depth_m: self.depth_m.unwrap_or(0.0),
            valid_until_s: match mode {
                SetpointMode::Track => self.valid_until_s.unwrap_or(self.t_s + ttl_s),
                _ => f64::INFINITY,
            },
        }
    }
}

impl SetpointMsg {
    /// [`SetpointMsg::to_setpoint`] by an autopilot bridge that may not know where its
    /// vehicle is (`here`: `None`): a `hold` without its own point is then a `stop`, not
    /// a loiter around a point it made up.
    pub fn to_setpoint_or_stop(&self, ttl_s: f64, here: Option<Point>) -> Setpoint {
        let mut s = self.to_setpoint(ttl_s, here.unwrap_or(Point::new(0.0, 0.0)));
        let own_point = self.hold_e_m.is_some() && self.hold_n_m.is_some();
        if matches!(s.mode, SetpointMode::Hold(_)) && !own_point && here.is_none() {
            s.mode = SetpointMode::Stop;
        }
        s
    }
}

impl From<&Setpoint> for SetpointMsg {
    fn from(s: &Setpoint) -> Self {
        let (mode, hold) = match s.mode {
            SetpointMode::Hold(p) => (s.mode.into(), Some(p)),
            m => (m.into(), None),
        };
        SetpointMsg {
            t_s: r3(s.t_s),
            heading_deg: rad_to_compass_deg(s.heading),
            speed_mps: s.speed_mps,
            mode,
            valid_until_s: s.valid_until_s.is_finite().then_some(s.valid_until_s),
            hold_e_m: hold.map(|p| p.e),
            hold_n_m: hold.map(|p| p.n),
            depth_m: depth_field(s.depth_m),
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
    /// With the `mission` predictor: the standard deviation of its estimate of the top
    /// leader's progress along the path (m; it is lost above 25 m). Absent with the
    /// other predictors.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimate_sd_m: Option<f64>,
    /// No fix for longer than `leader_timeout_s`: holding heading at the mission speed.
    pub lost: bool,
    /// The follower's navigation feed has stood still for longer than the agent allows
    /// (`safety.setpoint_ttl_s`, at least 3 control periods): a fault (absent
    /// when false, so healthy reports are unchanged).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub nav_stale: bool,
    /// Received states the agent rejected so far (out of the time window or range;
    /// absent when none).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub rejected_states: u64,
    /// Where the agent estimates its leader is now, and the slot it steers for (metres
    /// east and north; absent with `ex_m` null): what a live view draws.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leader_e_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub leader_n_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slot_e_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slot_n_m: Option<f64>,
    /// With ranging: its own position as the ranges correct its navigation (what it
    /// steers by and broadcasts), and that estimate's uncertainty (one axis, m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub est_e_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub est_n_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub est_sd_m: Option<f64>,
    /// The ranges this step took, and what became of each (absent when none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub ranges: Vec<RangeMsg>,
}

/// A range an agent took with a state it heard (in `formation`'s `ranges`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RangeMsg {
    /// The state's sender and sequence number.
    pub src: String,
    pub seq: u32,
    /// The horizontal range (m; the slant range when the sender is nearly above or
    /// below) and the standard deviation stated for it.
    pub range_m: f64,
    pub sd_m: f64,
    /// `used`, `outlier` or `unusable`.
    #[serde(rename = "use")]
    pub used: crate::state::RangeUse,
}

/// `shoal/<id>/mission`: the mission's name and its file's text, byte for byte.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MissionMsg {
    pub name: String,
    pub toml: String,
}

/// The largest bus payload a process parses: every payload of `core::topics` is well under
/// a kilobyte, a `Batch` of a tick's frames a few; Zenoh itself would carry up to 1 GiB.
pub const MAX_PAYLOAD_BYTES: usize = 64 * 1024;

/// Parses a bus payload as `T`, or `None`: a payload over [`MAX_PAYLOAD_BYTES`] is
/// refused by its length, before any parsing, and one that is not UTF-8 JSON of `T`.
pub fn parse_payload<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Option<T> {
    if bytes.len() > MAX_PAYLOAD_BYTES {
        return None;
    }
    serde_json::from_slice(bytes).ok()
}

fn is_zero(n: &u64) -> bool {
    *n == 0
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
    /// Depth (m) and the sender's stated uncertainty (m): absent when 0 (the paper's
    /// frame carries neither).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sd_m: Option<f64>,
    /// On `received`: the slant range (m) its frame's travel time gave its receiver, and
    /// the deviation the gateway states for it (absent: no range).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub range_sd_m: Option<f64>,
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
            depth_m: depth_field(s.depth_m),
            sd_m: (s.sd_m != 0.0).then_some(s.sd_m),
            range_m: None,
            range_sd_m: None,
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
            depth_m: self.depth_m.unwrap_or(0.0),
            sd_m: self.sd_m.unwrap_or(0.0),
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
    /// `rx` from channel-sim: when the receiving modem times the frame's arrival, for
    /// its range (the simulated clocks', sound speed's and modem's errors in it);
    /// absent where it is `t_s`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub toa_s: Option<f64>,
}

/// `shoal/<id>/bridge/status`: an autopilot bridge's health, every mission second.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BridgeStatusMsg {
    pub t_s: f64,
    /// Whether it has its autopilot (a MOOSDB).
    pub connected: bool,
    /// Mission seconds since the newest navigation variable, and since the setpoint
    /// arrived; null before the first.
    pub nav_age_s: Option<f64>,
    pub setpoint_age_s: Option<f64>,
    /// What it executes: `track`, `hold`, `stop`, or null before a setpoint.
    pub mode: Option<ModeName>,
    /// Its `track` setpoint expired: it posts nothing, and the autopilot stops.
    pub expired: bool,
    /// `MOOS_MANUAL_OVERRIDE` as last seen (true: the operator has the helm).
    pub manual_override: Option<bool>,
    /// Other clients seen posting the helm's variables.
    pub other_helms: Vec<String>,
    /// A MAVLink autopilot's flight mode (`ALT_HOLD`, `GUIDED`, ...) and arming as its
    /// heartbeat says, whether its EKF has an absolute horizontal position, and why the
    /// bridge does not steer when it does not; absent from a MOOS bridge's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub autopilot_mode: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub armed: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ekf_position: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub not_steering: Option<String>,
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
    /// What the frames' times say of the clocks (the gateway's clock watch).
    #[serde(default)]
    pub clock: ClockStatusMsg,
}

/// `gateway/status`'s `clock`: over the last `window_s` mission seconds, the frames from
/// each other vehicle dropped for their time: as `replay`s stamped beyond
/// `link.clock_skew_s` ahead of this clock or older than `link.max_age_s` (tags valid,
/// newer than any frame taken), or as `future` (the link stamped them ahead). A source
/// with at least 3 such drops making more than half of its frames is suspect: the two
/// clocks look apart, and `hint` says which way.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ClockStatusMsg {
    /// Some source is suspect.
    pub suspect: bool,
    pub window_s: f64,
    /// Frames dropped for their time in the window, from every source.
    pub time_drops: u64,
    /// Each source with a frame dropped for its time in the window, by id.
    pub sources: std::collections::BTreeMap<String, ClockSourceMsg>,
    /// What the suspect sources' drops suggest, for a person (null when none is).
    pub hint: Option<String>,
}

/// One source of [`ClockStatusMsg`].
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ClockSourceMsg {
    pub suspect: bool,
    /// Its frames in the window, and how many of them were dropped for their time.
    pub frames: u64,
    pub time_drops: u64,
    /// The newest of those: its stamp minus this clock (s; negative when too old), and
    /// its drop reason (`replay` or `future`).
    pub offset_s: f64,
    pub reason: String,
}

/// A put on `shoal/<id>/abort`: any JSON object; both fields are optional and only
/// logged (the abort is the put itself). `shoal abort` sends `{"reason": "operator"}`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct AbortRequestMsg {
    /// Mission seconds, if the sender knows them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// What a gateway's agent is told of an abort: when the gateway took it and which
/// vehicle asked for it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AbortNoticeMsg {
    pub t_s: f64,
    pub origin: String,
}

/// `shoal/<id>/received`: the states the gateway accepted at a tick and, from the tick
/// it took an abort on, the abort (so a restarted agent learns it again).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReceivedMsg {
    pub tick: u64,
    pub items: Vec<StateMsg>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub abort: Option<AbortNoticeMsg>,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every key function of this module with its wildcard form. The source scan in
    /// `every_key_function_is_listed` keeps this table complete.
    type KeyFn = fn(&str) -> String;
    const KEYS: [(&str, KeyFn, &str); 15] = [
        ("nav", nav, ALL_NAV),
        ("truth", truth, ALL_TRUTH),
        ("setpoint", setpoint, ALL_SETPOINT),
        ("formation", formation, ALL_FORMATION),
        ("state", state, ALL_STATE),
        ("received", received, ALL_RECEIVED),
        ("acoustic_tx", acoustic_tx, ALL_ACOUSTIC_TX),
        ("acoustic_rx", acoustic_rx, ALL_ACOUSTIC_RX),
        ("gateway_status", gateway_status, ALL_GATEWAY_STATUS),
        ("gateway_events", gateway_events, ALL_GATEWAY_EVENTS),
        ("emu_command", emu_command, ALL_EMU_COMMAND),
        ("emu_status", emu_status, ALL_EMU_STATUS),
        ("bridge_status", bridge_status, ALL_BRIDGE_STATUS),
        ("abort", abort, ALL_ABORT),
        ("mission", mission, ALL_MISSION),
    ];

    #[test]
    fn every_key_function_is_listed() {
        let src = include_str!("topics.rs");
        let fns: Vec<&str> = src
            .lines()
            .filter_map(|l| l.strip_prefix("pub fn "))
            .filter(|l| l.ends_with("(id: &str) -> String {"))
            .map(|l| l.split('(').next().unwrap())
            .collect();
        let listed: Vec<&str> = KEYS.iter().map(|k| k.0).collect();
        assert_eq!(fns, listed);
    }

    #[test]
    fn key_functions_fill_in_the_wildcard() {
        assert_eq!(nav("auv2"), "shoal/auv2/nav");
        assert_eq!(acoustic_tx("auv1"), "shoal/auv1/acoustic/tx");
        assert_eq!(gateway_events("auv3"), "shoal/auv3/gateway/events");
        assert_eq!(emu_command("auv1"), "shoal/auv1/emu/command");
        for (name, f, all) in KEYS {
            assert_eq!(f("*"), all, "{name}");
            assert_eq!(all.matches('*').count(), 1, "{name}: one id slot");
            assert_eq!(vehicle_of(&f("auv7")), Some("auv7"), "{name}");
        }
    }

    #[test]
    fn every_key_is_in_exactly_one_list() {
        for (name, _, all) in KEYS {
            let tele = TELEMETRY.iter().filter(|p| includes(p, all)).count();
            let local = VEHICLE_LOCAL.iter().filter(|p| includes(p, all)).count();
            let sim = SIMULATION.iter().filter(|p| includes(p, all)).count();
            assert_eq!(tele + local + sim, 1, "{name}: {all}");
        }
        // Nor does either list name a key that no function makes.
        for p in TELEMETRY.iter().chain(&VEHICLE_LOCAL).chain(&SIMULATION) {
            assert!(KEYS.iter().any(|k| includes(p, k.2)), "{p} matches no key");
        }
        for p in VEHICLE_INPUTS {
            assert!(TELEMETRY.contains(&p), "{p}");
        }
        // What the shore may put stays on the vehicle: nobody off it reads it.
        for p in SHORE_COMMANDS {
            assert!(VEHICLE_LOCAL.contains(&p), "{p}");
        }
    }

    #[test]
    fn includes_follows_zenoh_wildcards() {
        assert!(includes("shoal/*/nav", "shoal/auv1/nav"));
        assert!(includes("shoal/*/nav", "shoal/*/nav"));
        assert!(!includes("shoal/auv1/nav", "shoal/*/nav"));
        assert!(!includes("shoal/*/nav", "shoal/auv1/nav/x"));
        assert!(!includes("shoal/*/nav", "shoal/**/nav"));
        assert!(includes("shoal/*/acoustic/**", "shoal/*/acoustic/tx"));
        assert!(includes("shoal/*/acoustic/**", "shoal/auv1/acoustic"));
        assert!(includes("shoal/**", "shoal/a/b/c"));
        assert!(!includes("shoal/*/acoustic/**", "shoal/*/state"));
        assert!(!includes("shoal/*/state", CHANNEL_EVENTS));
    }

    #[test]
    fn vehicle_of_reads_only_vehicle_keys() {
        assert_eq!(vehicle_of("shoal/auv1/gateway/events"), Some("auv1"));
        assert_eq!(vehicle_of(CHANNEL_EVENTS), None);
        assert_eq!(vehicle_of(ALL_NAV), None);
        assert_eq!(vehicle_of("shoal//nav"), None);
        assert_eq!(vehicle_of("shoal/auv1"), None);
        assert_eq!(vehicle_of("other/auv1/nav"), None);
    }

    #[test]
    fn outside_payloads_keep_their_field_names() {
        // Outside scripts parse these by name (docs/interface.md).
        let nav = serde_json::to_value(NavMsg {
            t_s: 1.0,
            e_m: 2.0,
            n_m: 3.0,
            heading_deg: 90.0,
            speed_mps: 1.5,
            autopilot: None,
            setpoint_expired: false,
            lat_deg: None,
            lon_deg: None,
            sd_m: None,
            depth_m: None,
        })
        .unwrap();
        let keys: Vec<&str> = nav
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        assert_eq!(keys.len(), 5);
        for k in ["t_s", "e_m", "n_m", "heading_deg", "speed_mps"] {
            assert!(keys.contains(&k), "{k}");
        }
        // A setpoint keeps the interface's three, and adds the frontseat contract.
        let sp = serde_json::to_value(SetpointMsg::from(&Setpoint {
            t_s: 2.0,
            heading: 1.0,
            speed_mps: 1.5,
            mode: SetpointMode::Track,
            valid_until_s: 7.0,
            depth_m: 0.0,
        }))
        .unwrap();
        for k in ["t_s", "heading_deg", "speed_mps"] {
            assert!(sp[k].is_number(), "{k}");
        }
        assert_eq!(
            (sp["mode"].as_str(), sp["valid_until_s"].as_f64()),
            (Some("track"), Some(7.0))
        );
        // An older client's setpoint, without the contract's fields: a track setpoint
        // that the autopilot expires setpoint_ttl_s after it was sent.
        let old: SetpointMsg =
            serde_json::from_str(r#"{"t_s": 10.0, "heading_deg": 90.0, "speed_mps": 1.0}"#)
                .unwrap();
        let s = old.to_setpoint(5.0, Point::new(0.0, 0.0));
        assert_eq!((s.mode, s.valid_until_s), (SetpointMode::Track, 15.0));
        // The size bound: 10 MB of valid JSON is refused unparsed, a small one parses.
        let huge = format!("{{\"pad\":\"{}\",\"t_s\":1.0,\"e_m\":0.0,\"n_m\":0.0,\"heading_deg\":0.0,\"speed_mps\":0.0}}", "x".repeat(10_000_000));
        assert!(parse_payload::<NavMsg>(huge.as_bytes()).is_none());
        let small = serde_json::to_vec(&nav).unwrap();
        assert!(parse_payload::<NavMsg>(&small).is_some());
        let f = serde_json::to_value(FormationMsg {
            t_s: 1.0,
            leader: "auv1".into(),
            ex_m: None,
            ey_m: Some(0.5),
            estimate_age_s: None,
            estimate_sd_m: None,
            lost: false,
            nav_stale: false,
            rejected_states: 0,
            leader_e_m: None,
            leader_n_m: None,
            slot_e_m: None,
            slot_n_m: None,
            est_e_m: None,
            est_n_m: None,
            est_sd_m: None,
            ranges: Vec::new(),
        })
        .unwrap();
        assert_eq!(f["leader"], "auv1");
        assert!(f["ex_m"].is_null() && f["estimate_age_s"].is_null());
        assert_eq!(f["ey_m"], 0.5);
        assert_eq!(f["lost"], false);
        // The fault fields appear only when there is a fault.
        assert!(f.get("nav_stale").is_none() && f.get("rejected_states").is_none());
        let mut faulty: FormationMsg = serde_json::from_value(f).unwrap();
        faulty.nav_stale = true;
        faulty.rejected_states = 2;
        let f = serde_json::to_value(&faulty).unwrap();
        assert_eq!(f["nav_stale"], true);
        assert_eq!(f["rejected_states"], 2);
    }
}
