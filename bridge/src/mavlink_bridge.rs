//! The MAVLink bridge's decisions, pure: what it makes of an ArduPilot autopilot's
//! messages (the vehicle's `nav`, its mode, arming and EKF health), what it sends for a
//! setpoint at each control period, and what its status says. Messages are the
//! `mavlink` crate's (ArduPilot's dialect, which holds the common set); the shell
//! (`shoal bridge mavlink`) owns the connection and passes the time in.
//!
//! **In.** `GLOBAL_POSITION_INT` (latitude and longitude into the mission's metres with
//! its `[origin]`; depth is minus `relative_alt`), `ATTITUDE` (yaw: the compass
//! heading), `VFR_HUD` (`groundspeed`: speed over ground, what ArduPilot's EKF has; it
//! has no speed through the water), `EKF_STATUS_REPORT` (whether it has an absolute
//! horizontal position), `GPS_GLOBAL_ORIGIN` (the EKF origin, checked against
//! `[origin]`) and the autopilot's `HEARTBEAT` (its mode and arming).
//!
//! **Out**, every control period while a `track` setpoint is valid, and only while the
//! autopilot is armed in the configured mode:
//! - `alt-hold` (ArduSub `ALT_HOLD`): the heading by `SET_ATTITUDE_TARGET` (ArduSub holds
//!   one for 5 s), the speed by `MANUAL_CONTROL`'s forward axis from a speed-to-thrust
//!   table (its loss is ArduSub's pilot-input failsafe, `FS_PILOT_INPUT`, after
//!   `FS_PILOT_TIMEOUT`, 3 s by default), and with depth control the depth by
//!   `SET_POSITION_TARGET_GLOBAL_INT`;
//! - `guided` (ArduSub or ArduRover `GUIDED`): a velocity by
//!   `SET_POSITION_TARGET_LOCAL_NED` (ArduPilot zeroes a velocity target after 3 s and
//!   an attitude after 1 s): north, east and down, the down one steering the depth with
//!   depth control (ArduPilot takes a target's position or velocity group only whole, so
//!   depth cannot ride as a `z` beside a velocity); the heading as its yaw on ArduSub,
//!   and on ArduRover the velocity's own direction (a rover given a yaw with a velocity
//!   pointing the other way reverses); never without an absolute position estimate.
//!
//! When a `track` setpoint expires it sends a neutral command (zero thrust, or zero
//! velocity) for [`NEUTRAL_S`], so that no autopilot keeps the last thrust until its
//! own failsafe (ArduSub holds `MANUAL_CONTROL`'s last value until `FS_PILOT_TIMEOUT`,
//! and forever without the failsafe), then nothing. `stop`: zero thrust (alt-hold) or
//! zero velocity (guided), and the surface with depth control; `hold`: alt-hold steers
//! back to the point as shoal's simulated frontseat does
//! ([`shoal_core::state::hold_command`]), guided sends the point itself
//! (`SET_POSITION_TARGET_GLOBAL_INT`, position whole, which ArduPilot holds).
//!
//! **Its position** is the autopilot's only while the EKF says it has an absolute
//! horizontal position (`GLOBAL_POSITION_INT` is sent without one, stale or at 0, 0):
//! without it there is no `nav`, and a hold gets no thrust. It steers the first
//! autopilot it hears, and warns of any other.
//!
//! It never arms, disarms or changes mode unless told to take control, and then only
//! until the autopilot is first armed in the bridge's mode, only while a track setpoint
//! is valid, and never out of ArduSub's SURFACE (a failsafe's). An operator who disarms
//! or switches mode afterwards keeps the vehicle.

use std::fmt;

use mavlink::dialects::ardupilotmega::{
    AttitudeTargetTypemask, EkfStatusFlags, MavAutopilot, MavCmd, MavFrame, MavMessage,
    MavModeFlag, MavState, MavType, PositionTargetTypemask, COMMAND_LONG_DATA, HEARTBEAT_DATA,
    MANUAL_CONTROL_DATA, SET_ATTITUDE_TARGET_DATA, SET_POSITION_TARGET_GLOBAL_INT_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use mavlink::MavHeader;
use shoal_core::geodesy::Origin;
use shoal_core::geometry::rad_to_compass_deg;
use shoal_core::state::{hold_command, Setpoint, SetpointMode};
use shoal_core::topics::{BridgeStatusMsg, ModeName, NavMsg, SetpointMsg};
use shoal_core::Point;

use crate::FreshNav;

/// How the bridge steers the autopilot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SteerMode {
    /// ArduSub `ALT_HOLD`: attitude target, `MANUAL_CONTROL` thrust, depth target.
    AltHold,
    /// ArduSub or ArduRover `GUIDED`: velocity and yaw targets.
    Guided,
}

impl SteerMode {
    /// Without `--mode`: `alt-hold` for a vehicle that dives (ArduSub's usual pilot
    /// mode, which needs no position estimate), `guided` for one at the surface (a boat).
    pub fn default_for(dives: bool) -> SteerMode {
        if dives {
            SteerMode::AltHold
        } else {
            SteerMode::Guided
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            SteerMode::AltHold => "alt-hold",
            SteerMode::Guided => "guided",
        }
    }

    pub fn parse(s: &str) -> Result<SteerMode, String> {
        match s {
            "alt-hold" => Ok(SteerMode::AltHold),
            "guided" => Ok(SteerMode::Guided),
            _ => Err(format!("\"{s}\": expected alt-hold or guided")),
        }
    }
}

/// What kind of vehicle the autopilot says it is (its heartbeat's `type`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame {
    /// ArduSub.
    Sub,
    /// ArduRover, a rover or a boat.
    Rover,
    Other,
}

impl Frame {
    fn of(t: MavType) -> Frame {
        match t {
            MavType::MAV_TYPE_SUBMARINE => Frame::Sub,
            MavType::MAV_TYPE_GROUND_ROVER | MavType::MAV_TYPE_SURFACE_BOAT => Frame::Rover,
            _ => Frame::Other,
        }
    }

    /// The custom mode number of `mode` on this firmware, if it has it.
    pub fn custom_mode(self, mode: SteerMode) -> Option<u32> {
        match (self, mode) {
            (Frame::Sub, SteerMode::AltHold) => Some(2),
            (Frame::Sub, SteerMode::Guided) => Some(4),
            (Frame::Rover, SteerMode::Guided) => Some(15),
            _ => None,
        }
    }

    /// A custom mode's name on this firmware (for the log and the status).
    pub fn mode_name(self, custom: u32) -> String {
        let name = match (self, custom) {
            (Frame::Sub, 0) => "STABILIZE",
            (Frame::Sub, 1) => "ACRO",
            (Frame::Sub, 2) => "ALT_HOLD",
            (Frame::Sub, 3) => "AUTO",
            (Frame::Sub, 4) => "GUIDED",
            (Frame::Sub, 7) => "CIRCLE",
            (Frame::Sub, 9) => "SURFACE",
            (Frame::Sub, 16) => "POSHOLD",
            (Frame::Sub, 19) => "MANUAL",
            (Frame::Rover, 0) => "MANUAL",
            (Frame::Rover, 4) => "HOLD",
            (Frame::Rover, 10) => "AUTO",
            (Frame::Rover, 11) => "RTL",
            (Frame::Rover, 15) => "GUIDED",
            _ => return format!("mode {custom}"),
        };
        name.to_string()
    }
}

/// Speed (m/s) to `MANUAL_CONTROL`'s forward axis (per mille of full thrust, 0..1000):
/// points in increasing speed, linear between them, clamped at the ends.
#[derive(Debug, Clone, PartialEq)]
pub struct ThrustTable(Vec<(f64, f64)>);

/// A starting point for a BlueROV2 (heavy or not) to calibrate on the bench: about
/// 1 m/s at 80 % thrust. docs/bridges.md says how to measure one's own.
pub const DEFAULT_THRUST_TABLE: &str = "0:0,0.25:150,0.5:320,0.75:550,1.0:800";

impl ThrustTable {
    /// `SPEED:THRUST,...`, speeds increasing from 0, thrusts in 0..=1000 and not
    /// decreasing.
    pub fn parse(s: &str) -> Result<ThrustTable, String> {
        let mut pts = Vec::new();
        for part in s.split(',') {
            let (v, t) = part
                .split_once(':')
                .ok_or_else(|| format!("\"{part}\": expected SPEED:THRUST"))?;
            let v: f64 = v
                .trim()
                .parse()
                .map_err(|_| format!("\"{part}\": the speed is not a number"))?;
            let t: f64 = t
                .trim()
                .parse()
                .map_err(|_| format!("\"{part}\": the thrust is not a number"))?;
            if !v.is_finite() || !(0.0..=1000.0).contains(&t) {
                return Err(format!(
                    "\"{part}\": expected a speed in m/s and a thrust in 0..1000"
                ));
            }
            pts.push((v, t));
        }
        if pts.first().map(|p| p.0) != Some(0.0) {
            return Err("the first point must be speed 0".into());
        }
        if pts.windows(2).any(|w| w[1].0 <= w[0].0 || w[1].1 < w[0].1) {
            return Err("speeds must increase and thrusts must not decrease".into());
        }
        if pts.len() < 2 {
            return Err("at least two points".into());
        }
        Ok(ThrustTable(pts))
    }

    /// The forward axis for `speed_mps`.
    pub fn thrust(&self, speed_mps: f64) -> i16 {
        let p = &self.0;
        let v = speed_mps.max(0.0);
        let t = match p.iter().position(|&(s, _)| s >= v) {
            None => p[p.len() - 1].1,
            Some(0) => p[0].1,
            Some(i) => {
                let ((s0, t0), (s1, t1)) = (p[i - 1], p[i]);
                t0 + (t1 - t0) * (v - s0) / (s1 - s0)
            }
        };
        t.round() as i16
    }

    /// The top speed it has a thrust for.
    pub fn top_speed(&self) -> f64 {
        self.0[self.0.len() - 1].0
    }
}

/// What the bridge is for one vehicle.
#[derive(Debug, Clone)]
pub struct MavConfig {
    pub origin: Origin,
    /// `safety.setpoint_ttl_s`: a `track` setpoint without `valid_until_s` holds so long.
    pub setpoint_ttl_s: f64,
    /// Whether it commands depth (false for a boat, or a vehicle at the surface).
    pub depth_control: bool,
    /// The vehicle's top speed (m/s): what `hold` may command at most.
    pub speed_max_mps: f64,
    pub mode: SteerMode,
    pub thrust: ThrustTable,
    /// Whether it sets the mode and arms (`--take-control`).
    pub take_control: bool,
    /// The vehicle's `max_vertical_speed_mps`: guided depth's vertical velocity bound.
    pub max_vertical_speed_mps: f64,
}

/// Why the bridge does not steer, when it does not.
#[derive(Debug, Clone, PartialEq)]
pub enum Blocked {
    /// No autopilot heartbeat yet (or none for a while).
    NoAutopilot,
    /// The firmware has no such mode (alt-hold on a rover).
    NoSuchMode(String),
    /// The autopilot is in another mode: the operator's.
    OtherMode(String),
    Disarmed,
    /// Guided without an absolute horizontal position estimate.
    NoPosition,
}

impl fmt::Display for Blocked {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Blocked::NoAutopilot => write!(f, "no autopilot heartbeat"),
            Blocked::NoSuchMode(m) => write!(f, "the autopilot has no {m} mode"),
            Blocked::OtherMode(m) => write!(f, "the autopilot is in {m}, not the bridge's mode"),
            Blocked::Disarmed => write!(f, "the autopilot is disarmed"),
            Blocked::NoPosition => write!(
                f,
                "the EKF has no absolute horizontal position: GUIDED cannot be steered"
            ),
        }
    }
}

/// A heartbeat older than this (mission s) is an autopilot gone.
pub const HEARTBEAT_TIMEOUT_S: f64 = 3.0;
/// How long after a track setpoint's expiry it sends a neutral command (mission s).
pub const NEUTRAL_S: f64 = 1.0;
/// A position older than this (mission s) while the heartbeat is fresh: the telemetry
/// is asked for again (an autopilot that rebooted forgets the rates it was given).
pub const TELEMETRY_STALE_S: f64 = 3.0;
/// Guided depth: the vertical velocity per metre of depth error (1/s).
pub const DEPTH_GAIN_PER_S: f64 = 0.5;
/// ArduSub's SURFACE mode (its failsafes' way up): never taken out of it.
const SUB_SURFACE: u32 = 9;
/// An EKF origin further than this from `[origin]` (m) is warned of.
pub const ORIGIN_TOLERANCE_M: f64 = 1.0;
/// `MANUAL_CONTROL`'s vertical axis at rest (ArduSub: 0..1000, 500 holds the depth).
pub const Z_NEUTRAL: i16 = 500;

/// The autopilot's heartbeat as last heard.
#[derive(Debug, Clone, Copy)]
struct Beat {
    t: f64,
    frame: Frame,
    custom_mode: u32,
    armed: bool,
}

/// The bridge's state.
#[derive(Debug, Clone)]
pub struct MavBridge {
    cfg: MavConfig,
    /// The autopilot's system and component ids (from its heartbeat; a system id
    /// over 255 is MAVLink 2's, which no ArduPilot uses).
    target: Option<(u8, u8)>,
    beat: Option<Beat>,
    /// Latitude, longitude (degrees), depth (m) and when.
    pos: Option<(f64, f64, f64, f64)>,
    /// Yaw (compass radians) and when.
    yaw: Option<(f64, f64)>,
    /// Speed over ground (m/s) and when.
    speed: Option<(f64, f64)>,
    ekf_position: Option<bool>,
    /// The EKF origin's distance from `[origin]` (m), once told.
    origin_off_m: Option<f64>,
    setpoint: Option<(Setpoint, f64)>,
    expired: bool,
    nav_given: FreshNav,
    /// The last reason it did not steer (for the log, once per change).
    blocked: Option<Blocked>,
    /// When it last asked for the mode and arming (with take_control).
    asked_t: f64,
    /// The autopilot has been armed in the bridge's mode once: take_control is done.
    took_control: bool,
    /// After an expiry: the neutral command is sent until then.
    neutral_until: f64,
    /// When it last asked for the telemetry (`NEG_INFINITY`: to ask at once).
    requested_t: f64,
    /// Other autopilots' system ids, warned of once each.
    others: std::collections::BTreeSet<u32>,
}

impl MavBridge {
    pub fn new(cfg: MavConfig) -> Self {
        MavBridge {
            cfg,
            target: None,
            beat: None,
            pos: None,
            yaw: None,
            speed: None,
            ekf_position: None,
            origin_off_m: None,
            setpoint: None,
            expired: false,
            nav_given: FreshNav::default(),
            blocked: Some(Blocked::NoAutopilot),
            asked_t: f64::NEG_INFINITY,
            took_control: false,
            neutral_until: f64::NEG_INFINITY,
            requested_t: f64::NEG_INFINITY,
            others: std::collections::BTreeSet::new(),
        }
    }

    /// One message from `header`'s system, arrived at mission time `t_s`; returns a
    /// line for the log when it is worth one.
    pub fn mail(&mut self, header: &MavHeader, msg: &MavMessage, t_s: f64) -> Option<String> {
        if let MavMessage::HEARTBEAT(h) = msg {
            // Only an autopilot's: a ground station's or another companion's is not it.
            if h.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID
                || matches!(
                    h.mavtype,
                    MavType::MAV_TYPE_GCS | MavType::MAV_TYPE_ONBOARD_CONTROLLER
                )
            {
                return None;
            }
            let Ok(sys) = u8::try_from(header.system_id) else {
                return None;
            };
            // The first autopilot heard is the one it steers.
            if let Some((mine, _)) = self.target {
                if mine != sys {
                    return self.others.insert(header.system_id).then(|| {
                        format!(
                            "another autopilot (system {sys}) is on the link: ignored, the bridge steers system {mine}"
                        )
                    });
                }
            }
            let first = self.target.is_none();
            self.target = Some((sys, header.component_id));
            let beat = Beat {
                t: t_s,
                frame: Frame::of(h.mavtype),
                custom_mode: h.custom_mode,
                armed: h
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
            };
            let was = self.beat.replace(beat);
            if first {
                return Some(format!(
                    "autopilot: system {} component {} ({:?}), {}, {}",
                    header.system_id,
                    header.component_id,
                    h.mavtype,
                    beat.frame.mode_name(beat.custom_mode),
                    if beat.armed { "armed" } else { "disarmed" }
                ));
            }
            if let Some(w) = was {
                if w.custom_mode != beat.custom_mode || w.armed != beat.armed {
                    return Some(format!(
                        "autopilot now {}, {}",
                        beat.frame.mode_name(beat.custom_mode),
                        if beat.armed { "armed" } else { "disarmed" }
                    ));
                }
            }
            return None;
        }
        // Only the autopilot's own messages describe the vehicle.
        if self.target.map(|(s, _)| s as u32) != Some(header.system_id) {
            return None;
        }
        match msg {
            MavMessage::GLOBAL_POSITION_INT(p) => {
                let depth = if self.frame() == Frame::Sub {
                    (-(p.relative_alt as f64) / 1000.0).max(0.0)
                } else {
                    0.0
                };
                self.pos = Some((p.lat as f64 * 1e-7, p.lon as f64 * 1e-7, depth, t_s));
            }
            MavMessage::ATTITUDE(a) => {
                self.yaw = Some(((a.yaw as f64).rem_euclid(std::f64::consts::TAU), t_s));
            }
            MavMessage::VFR_HUD(v) => self.speed = Some((v.groundspeed as f64, t_s)),
            MavMessage::EKF_STATUS_REPORT(e) => {
                let ok = e.flags.contains(EkfStatusFlags::EKF_POS_HORIZ_ABS);
                if self.ekf_position != Some(ok) {
                    self.ekf_position = Some(ok);
                    return Some(format!(
                        "EKF: {}",
                        if ok {
                            "absolute horizontal position"
                        } else {
                            "no absolute horizontal position"
                        }
                    ));
                }
            }
            MavMessage::GPS_GLOBAL_ORIGIN(o) => {
                let p = self
                    .cfg
                    .origin
                    .to_local(o.latitude as f64 * 1e-7, o.longitude as f64 * 1e-7);
                let off = p.distance(Point::new(0.0, 0.0));
                let first = self.origin_off_m.is_none();
                self.origin_off_m = Some(off);
                if off > ORIGIN_TOLERANCE_M && first {
                    return Some(format!(
                        "the EKF origin is {off:.0} m from the mission's [origin]: positions still come from latitude and longitude, but the autopilot's local frame is not the mission's (set the EKF origin to [origin])"
                    ));
                }
            }
            _ => {}
        }
        None
    }

    fn frame(&self) -> Frame {
        self.beat.map_or(Frame::Other, |b| b.frame)
    }

    /// Where the autopilot is, when its EKF has an absolute horizontal position (a
    /// `GLOBAL_POSITION_INT` without one is stale, or at 0, 0): local metres, depth and
    /// the position's time.
    fn position(&self) -> Option<(Point, f64, f64)> {
        let (lat, lon, depth, t) = self.pos?;
        if self.ekf_position != Some(true) || (lat == 0.0 && lon == 0.0) {
            return None;
        }
        Some((self.cfg.origin.to_local(lat, lon), depth, t))
    }

    /// The vehicle's `nav` as of its newest position (stamped with the position's
    /// time, so a position that stops coming shows as navigation that does not move
    /// on), once it has a position the EKF stands by, yaw and speed; `None` before.
    pub fn nav(&self) -> Option<NavMsg> {
        let (p, depth, tp) = self.position()?;
        let (lat, lon, _, _) = self.pos?;
        let (yaw, _) = self.yaw?;
        let (spd, _) = self.speed?;
        Some(NavMsg {
            t_s: tp,
            e_m: p.e,
            n_m: p.n,
            heading_deg: rad_to_compass_deg(yaw),
            speed_mps: spd,
            autopilot: self.nav_mode(),
            setpoint_expired: self.expired,
            lat_deg: Some(lat),
            lon_deg: Some(lon),
            sd_m: None,
            depth_m: (depth != 0.0).then_some(depth),
        })
    }

    /// Its `nav` when a message newer than the last `nav` it gave out has come.
    pub fn fresh_nav(&mut self) -> Option<NavMsg> {
        let nav = self.nav();
        self.nav_given.take(nav)
    }

    pub fn expired(&self) -> bool {
        self.expired
    }

    /// A setpoint from the agent, arrived at mission time `t_s`.
    pub fn setpoint(&mut self, msg: &SetpointMsg, t_s: f64) {
        let here = self.position().map(|(p, _, _)| p);
        self.setpoint = Some((msg.to_setpoint_or_stop(self.cfg.setpoint_ttl_s, here), t_s));
        self.expired = false;
        self.neutral_until = f64::NEG_INFINITY;
    }

    /// Why it would not steer now, at mission time `t_s` (`None`: it steers).
    pub fn blocked(&self, t_s: f64) -> Option<Blocked> {
        let Some(b) = self.beat.filter(|b| t_s - b.t <= HEARTBEAT_TIMEOUT_S) else {
            return Some(Blocked::NoAutopilot);
        };
        let Some(want) = b.frame.custom_mode(self.cfg.mode) else {
            return Some(Blocked::NoSuchMode(
                match self.cfg.mode {
                    SteerMode::AltHold => "ALT_HOLD",
                    SteerMode::Guided => "GUIDED",
                }
                .into(),
            ));
        };
        if b.custom_mode != want {
            return Some(Blocked::OtherMode(b.frame.mode_name(b.custom_mode)));
        }
        if !b.armed {
            return Some(Blocked::Disarmed);
        }
        if self.cfg.mode == SteerMode::Guided && self.ekf_position != Some(true) {
            return Some(Blocked::NoPosition);
        }
        None
    }

    /// What it sends at a control period of mission time `t_s` (`boot_ms`: the
    /// targets' time stamp, the bridge's own milliseconds), and a line for the log when
    /// whether it steers has changed.
    pub fn control(&mut self, t_s: f64, boot_ms: u32) -> (Vec<MavMessage>, Option<String>) {
        let mut out = self.requests(t_s);
        let blocked = self.blocked(t_s);
        let mut note = None;
        if blocked != self.blocked {
            note = Some(match &blocked {
                Some(b) => format!("not steering: {b}"),
                None => "steering: the autopilot is armed in the bridge's mode".to_string(),
            });
            self.blocked = blocked.clone();
        }
        if self.cfg.take_control {
            out.extend(self.take_control(t_s));
        }
        let Some((sp, _)) = self.setpoint else {
            return (out, note);
        };
        if sp.mode == SetpointMode::Track && t_s > sp.valid_until_s + 1e-9 {
            if !self.expired {
                self.expired = true;
                self.neutral_until = t_s + NEUTRAL_S;
            }
            // A neutral command for a moment, then nothing: no stale thrust lingers.
            if blocked.is_none() && t_s <= self.neutral_until + 1e-9 {
                out.extend(self.neutral(boot_ms));
            }
            return (out, note);
        }
        if blocked.is_some() {
            return (out, note);
        }
        let (sys, comp) = self.target.expect("an autopilot, as it steers");
        let here = self.position();
        let now_yaw = self.yaw.map(|(y, _)| y);
        let depth = |d: f64| self.cfg.depth_control.then_some(d);
        match (self.cfg.mode, sp.mode) {
            (SteerMode::AltHold, mode) => {
                let (heading, speed, z) = match mode {
                    SetpointMode::Track => (Some(sp.heading), sp.speed_mps, depth(sp.depth_m)),
                    SetpointMode::Stop => (now_yaw, 0.0, depth(0.0)),
                    SetpointMode::Hold(p) => match here {
                        Some((pos, _, _)) => {
                            let (h, v) = hold_command(pos, p, self.cfg.speed_max_mps);
                            (h.or(now_yaw), v, depth(sp.depth_m))
                        }
                        // Nowhere to hold from: no thrust until the EKF knows again.
                        None => (now_yaw, 0.0, depth(sp.depth_m)),
                    },
                };
                if let Some(h) = heading {
                    out.push(attitude_target(boot_ms, h, sys, comp));
                }
                out.push(manual_control(self.cfg.thrust.thrust(speed), sys));
                if let Some(d) = z {
                    out.push(depth_target(boot_ms, d, sys, comp));
                }
            }
            (SteerMode::Guided, SetpointMode::Hold(p)) => {
                let (lat, lon) = self.cfg.origin.to_lat_lon(p);
                let d = depth(sp.depth_m).unwrap_or(0.0);
                out.push(position_target(boot_ms, lat, lon, d, sys, comp));
            }
            (SteerMode::Guided, mode) => {
                let (heading, speed, z) = match mode {
                    SetpointMode::Track => (Some(sp.heading), sp.speed_mps, depth(sp.depth_m)),
                    _ => (now_yaw, 0.0, depth(0.0)),
                };
                let vd = match (z, here) {
                    (Some(want), Some((_, d, _))) => self.depth_rate(want, d),
                    _ => 0.0,
                };
                // A rover is given no yaw: its velocity's direction is its heading.
                let yaw = heading.filter(|_| self.frame() != Frame::Rover);
                let h = heading.unwrap_or(0.0);
                let (vn, ve) = (speed * h.cos(), speed * h.sin());
                out.push(velocity_target(boot_ms, vn, ve, vd, yaw, sys, comp));
            }
        }
        (out, note)
    }

    /// Guided depth: the vertical velocity (down positive) towards depth `want` from
    /// `now`, bounded by the vehicle's vertical speed.
    fn depth_rate(&self, want: f64, now: f64) -> f64 {
        let v = self.cfg.max_vertical_speed_mps;
        (DEPTH_GAIN_PER_S * (want - now)).clamp(-v, v)
    }

    /// The neutral command of its mode: zero thrust at rest vertically (alt-hold), or
    /// zero velocity (guided).
    fn neutral(&self, boot_ms: u32) -> Vec<MavMessage> {
        let Some((sys, comp)) = self.target else {
            return vec![];
        };
        match self.cfg.mode {
            SteerMode::AltHold => vec![manual_control(0, sys)],
            SteerMode::Guided => vec![velocity_target(boot_ms, 0.0, 0.0, 0.0, None, sys, comp)],
        }
    }

    /// What to send as it is stopped (SIGTERM) while it steers: the neutral command, so
    /// the autopilot does not keep the last thrust; nothing when it does not steer.
    pub fn shutdown(&self, t_s: f64, boot_ms: u32) -> Vec<MavMessage> {
        let steering = self.blocked(t_s).is_none()
            && self.setpoint.is_some_and(|(sp, _)| {
                sp.mode != SetpointMode::Track || !self.expired || t_s <= self.neutral_until
            });
        if steering {
            self.neutral(boot_ms)
        } else {
            vec![]
        }
    }

    /// The telemetry requests, when they are due: on first hearing the autopilot, when
    /// it comes back after falling silent, and every 5 s while its position is stale
    /// although its heartbeat is not.
    fn requests(&mut self, t_s: f64) -> Vec<MavMessage> {
        let fresh = self.beat.is_some_and(|b| t_s - b.t <= HEARTBEAT_TIMEOUT_S);
        if !fresh {
            self.requested_t = f64::NEG_INFINITY;
            return vec![];
        }
        let stale = self.pos.is_none_or(|p| t_s - p.3 > TELEMETRY_STALE_S);
        if self.requested_t == f64::NEG_INFINITY || (stale && t_s - self.requested_t >= 5.0) {
            self.requested_t = t_s;
            return self.on_autopilot();
        }
        vec![]
    }

    /// With `take_control`: ask for the configured mode and arming, every 2 s, until
    /// the autopilot is first armed in it, and only while a track setpoint is valid;
    /// never out of ArduSub's SURFACE, and never again once it held (an operator who
    /// disarms or switches mode then keeps the vehicle).
    fn take_control(&mut self, t_s: f64) -> Vec<MavMessage> {
        let (Some(b), Some((sys, comp))) = (self.beat, self.target) else {
            return vec![];
        };
        let Some(want) = b.frame.custom_mode(self.cfg.mode) else {
            return vec![];
        };
        if self.took_control || (b.custom_mode == want && b.armed) {
            self.took_control = true;
            return vec![];
        }
        let wanted = self
            .setpoint
            .is_some_and(|(sp, _)| sp.mode == SetpointMode::Track && t_s <= sp.valid_until_s);
        let surfacing = b.frame == Frame::Sub && b.custom_mode == SUB_SURFACE;
        if !wanted || surfacing || t_s - self.asked_t < 2.0 {
            return vec![];
        }
        let mut out = Vec::new();
        if b.custom_mode != want {
            out.push(command(
                MavCmd::MAV_CMD_DO_SET_MODE,
                [
                    MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
                    want as f32,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                    0.0,
                ],
                sys,
                comp,
            ));
        }
        if !b.armed {
            out.push(command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                sys,
                comp,
            ));
        }
        self.asked_t = t_s;
        out
    }

    /// What it asks of the autopilot once it has heard it: the messages it reads at
    /// 10 Hz (EKF status at 1 Hz) and the EKF origin. Telemetry only: no mode, no arming.
    pub fn on_autopilot(&self) -> Vec<MavMessage> {
        let Some((sys, comp)) = self.target else {
            return vec![];
        };
        let interval = |id: u32, us: f32| {
            command(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [id as f32, us, 0.0, 0.0, 0.0, 0.0, 0.0],
                sys,
                comp,
            )
        };
        vec![
            interval(33, 100_000.0),
            interval(30, 100_000.0),
            interval(74, 100_000.0),
            interval(193, 1_000_000.0),
            command(
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                [49.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                sys,
                comp,
            ),
        ]
    }

    /// Whether it has heard an autopilot.
    pub fn has_autopilot(&self) -> bool {
        self.target.is_some()
    }

    /// Its status at mission time `t_s` (`connected`: the autopilot's heartbeat is
    /// fresh and the shell has its link).
    pub fn status(&self, t_s: f64, link: bool) -> BridgeStatusMsg {
        let newest = [
            self.pos.map(|p| p.3),
            self.yaw.map(|y| y.1),
            self.speed.map(|s| s.1),
        ]
        .into_iter()
        .flatten()
        .fold(None, |a: Option<f64>, t| Some(a.map_or(t, |a| a.max(t))));
        let fresh = self.beat.is_some_and(|b| t_s - b.t <= HEARTBEAT_TIMEOUT_S);
        BridgeStatusMsg {
            t_s: (t_s * 1000.0).round() / 1000.0,
            connected: link && fresh,
            nav_age_s: newest.map(|t| t_s - t),
            setpoint_age_s: self.setpoint.as_ref().map(|(_, at)| t_s - at),
            mode: self.nav_mode(),
            expired: self.expired,
            manual_override: None,
            other_helms: vec![],
            autopilot_mode: self.beat.map(|b| b.frame.mode_name(b.custom_mode)),
            armed: self.beat.map(|b| b.armed),
            ekf_position: self.ekf_position,
            not_steering: self.blocked(t_s).map(|b| b.to_string()),
        }
    }

    fn nav_mode(&self) -> Option<ModeName> {
        self.setpoint
            .as_ref()
            .map(|(s, _)| ModeName::executing(s, self.expired))
    }
}

/// An ArduPilot autopilot's heartbeat as the bridge reads it: its vehicle type, custom
/// mode and arming (what the scripted autopilots of the tests send).
pub fn ardupilot_heartbeat(mavtype: MavType, custom_mode: u32, armed: bool) -> MavMessage {
    let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
    if armed {
        base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode,
        mavtype,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// The bridge's own heartbeat (1 Hz): a companion computer, no autopilot of its own.
pub fn companion_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn command(cmd: MavCmd, p: [f32; 7], sys: u8, comp: u8) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command: cmd,
        target_system: sys,
        target_component: comp,
        confirmation: 0,
    })
}

/// The quaternion (w, x, y, z) of level attitude at compass heading `h` (rad): NED yaw.
pub fn yaw_quaternion(h: f64) -> [f32; 4] {
    let (s, c) = (h / 2.0).sin_cos();
    [c as f32, 0.0, 0.0, s as f32]
}

/// ArduSub's pilot input: forward axis `x` (per mille), the rest at rest (z = 500
/// holds the depth).
fn manual_control(x: i16, sys: u8) -> MavMessage {
    MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x,
        y: 0,
        z: Z_NEUTRAL,
        r: 0,
        buttons: 0,
        target: sys,
    })
}

fn attitude_target(boot_ms: u32, heading: f64, sys: u8, comp: u8) -> MavMessage {
    MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        time_boot_ms: boot_ms,
        q: yaw_quaternion(heading),
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: 0.0,
        thrust: 0.0,
        target_system: sys,
        target_component: comp,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE,
    })
}

/// Every field of a position target but those named ignored.
fn ignore_all_but(keep: PositionTargetTypemask) -> PositionTargetTypemask {
    (PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
        - keep
}

/// ArduSub's depth target: only `alt` (minus the depth, above home).
fn depth_target(boot_ms: u32, depth_m: f64, sys: u8, comp: u8) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        time_boot_ms: boot_ms,
        alt: -depth_m as f32,
        type_mask: ignore_all_but(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE),
        target_system: sys,
        target_component: comp,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        ..SET_POSITION_TARGET_GLOBAL_INT_DATA::DEFAULT
    })
}

/// A position to hold (guided): latitude, longitude and depth, the position group
/// whole (ArduPilot drops a target whose position group is partly ignored; a rover
/// ignores the altitude).
fn position_target(
    boot_ms: u32,
    lat: f64,
    lon: f64,
    depth_m: f64,
    sys: u8,
    comp: u8,
) -> MavMessage {
    let keep = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE;
    MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        time_boot_ms: boot_ms,
        lat_int: (lat * 1e7).round() as i32,
        lon_int: (lon * 1e7).round() as i32,
        alt: -depth_m as f32,
        type_mask: ignore_all_but(keep),
        target_system: sys,
        target_component: comp,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
        ..SET_POSITION_TARGET_GLOBAL_INT_DATA::DEFAULT
    })
}

/// A velocity north, east and down (m/s), the velocity group whole, with `yaw`
/// (compass rad) or none (yaw ignored).
fn velocity_target(
    boot_ms: u32,
    vn: f64,
    ve: f64,
    vd: f64,
    yaw: Option<f64>,
    sys: u8,
    comp: u8,
) -> MavMessage {
    let mut keep = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE;
    if yaw.is_some() {
        keep |= PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE;
    }
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: boot_ms,
        vx: vn as f32,
        vy: ve as f32,
        vz: vd as f32,
        yaw: yaw.unwrap_or(0.0) as f32,
        type_mask: ignore_all_but(keep),
        target_system: sys,
        target_component: comp,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
        ..SET_POSITION_TARGET_LOCAL_NED_DATA::DEFAULT
    })
}

/// A MAVLink address the bridge's transports speak (`udpin:`, `udpout:`, `udpbcast:`,
/// `tcpin:`, `tcpout:` and HOST:PORT), checked before anything starts.
pub fn check_addr(addr: &str) -> Result<(), String> {
    let (proto, rest) = addr.split_once(':').unwrap_or((addr, ""));
    if !matches!(proto, "udpin" | "udpout" | "udpbcast" | "tcpin" | "tcpout") {
        return Err(format!(
            "\"{addr}\": expected udpin:, udpout:, udpbcast:, tcpin: or tcpout: and HOST:PORT (a serial autopilot goes through mavlink-router)"
        ));
    }
    match rest.rsplit_once(':') {
        Some((host, port)) if !host.is_empty() && port.parse::<u16>().is_ok_and(|p| p > 0) => {
            Ok(())
        }
        _ => Err(format!("\"{addr}\": expected {proto}:HOST:PORT")),
    }
}

/// MAVLink 2 bytes of `msg` from `header`'s system (for the tests and the shell's log).
pub fn encode(header: MavHeader, msg: &MavMessage) -> Vec<u8> {
    let mut buf = Vec::new();
    mavlink::write_v2_msg(&mut buf, header, msg).expect("writing to a Vec");
    buf
}

/// The MAVLink 2 messages in `bytes`, each with its header (garbage between them is
/// skipped, as on a serial line; a bad checksum drops the message).
pub fn decode_all(bytes: &[u8]) -> Vec<(MavHeader, MavMessage)> {
    let mut r = mavlink::MavlinkReader::new(bytes);
    let mut out = Vec::new();
    while let Ok(m) = r.read_message::<MavMessage>(mavlink::MavlinkVersion::V2) {
        out.push(m);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        ATTITUDE_DATA, EKF_STATUS_REPORT_DATA, GLOBAL_POSITION_INT_DATA, GPS_GLOBAL_ORIGIN_DATA,
        VFR_HUD_DATA,
    };

    const ORIGIN: Origin = Origin {
        lat_deg: 46.50,
        lon_deg: 6.63,
    };

    fn cfg(mode: SteerMode, depth: bool) -> MavConfig {
        MavConfig {
            origin: ORIGIN,
            setpoint_ttl_s: 5.0,
            depth_control: depth,
            speed_max_mps: 1.0,
            mode,
            thrust: ThrustTable::parse(DEFAULT_THRUST_TABLE).unwrap(),
            take_control: false,
            max_vertical_speed_mps: 0.5,
        }
    }

    fn hdr(sys: u32, comp: u8) -> MavHeader {
        MavHeader {
            system_id: sys,
            component_id: comp,
            sequence: 7,
        }
    }

    fn autopilot_beat(mavtype: MavType, custom_mode: u32, armed: bool) -> MavMessage {
        ardupilot_heartbeat(mavtype, custom_mode, armed)
    }

    /// The submarine autopilot's (system 1) heartbeat in custom mode `mode`, heard by
    /// `b` at `t`: what `b` makes of it.
    fn sub_beat(b: &mut MavBridge, mode: u32, armed: bool, t: f64) -> Option<String> {
        b.mail(
            &hdr(1, 1),
            &autopilot_beat(MavType::MAV_TYPE_SUBMARINE, mode, armed),
            t,
        )
    }

    /// A sub at local (e, n), `depth` m down, heading `hdg_deg`, at 0.8 m/s, at `t`.
    fn feed_nav(b: &mut MavBridge, e: f64, n: f64, depth: f64, hdg_deg: f64, t: f64) {
        let (lat, lon) = ORIGIN.to_lat_lon(Point::new(e, n));
        let h = hdr(1, 1);
        b.mail(
            &h,
            &MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                lat: (lat * 1e7).round() as i32,
                lon: (lon * 1e7).round() as i32,
                relative_alt: (-depth * 1000.0) as i32,
                ..GLOBAL_POSITION_INT_DATA::DEFAULT
            }),
            t,
        );
        b.mail(
            &h,
            &MavMessage::ATTITUDE(ATTITUDE_DATA {
                yaw: (if hdg_deg > 180.0 {
                    hdg_deg - 360.0
                } else {
                    hdg_deg
                })
                .to_radians() as f32,
                ..ATTITUDE_DATA::DEFAULT
            }),
            t,
        );
        b.mail(
            &h,
            &MavMessage::VFR_HUD(VFR_HUD_DATA {
                groundspeed: 0.8,
                ..VFR_HUD_DATA::DEFAULT
            }),
            t,
        );
    }

    fn ekf(b: &mut MavBridge, ok: bool, t: f64) -> Option<String> {
        b.mail(
            &hdr(1, 1),
            &MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA {
                flags: if ok {
                    EkfStatusFlags::EKF_ATTITUDE | EkfStatusFlags::EKF_POS_HORIZ_ABS
                } else {
                    EkfStatusFlags::EKF_ATTITUDE
                },
                ..EKF_STATUS_REPORT_DATA::DEFAULT
            }),
            t,
        )
    }

    fn track(t: f64, heading_deg: f64, speed: f64, depth: f64) -> SetpointMsg {
        serde_json::from_value(serde_json::json!({"t_s": t, "heading_deg": heading_deg,
            "speed_mps": speed, "mode": "track", "valid_until_s": t + 2.0, "depth_m": depth}))
        .unwrap()
    }

    #[test]
    fn nav_comes_from_latitude_longitude_yaw_and_ground_speed_of_the_autopilot_only() {
        let mut b = MavBridge::new(cfg(SteerMode::AltHold, true));
        // Before a heartbeat, nothing is the vehicle's (a GCS's heartbeat is not it).
        feed_nav(&mut b, 10.0, 20.0, 3.0, 90.0, 1.0);
        assert!(b.nav().is_none());
        let gcs = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..HEARTBEAT_DATA::DEFAULT
        });
        assert!(b.mail(&hdr(255, 190), &gcs, 1.0).is_none());
        let note = sub_beat(&mut b, 2, true, 1.0);
        assert!(note.unwrap().contains("ALT_HOLD, armed"));
        feed_nav(&mut b, 120.0, -35.0, 4.5, 270.0, 2.0);
        // No position until the EKF stands by one.
        assert!(b.nav().is_none());
        ekf(&mut b, true, 2.0);
        // Another system's position is ignored.
        b.mail(
            &hdr(2, 1),
            &MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA::DEFAULT),
            2.5,
        );
        let n = b.fresh_nav().unwrap();
        assert!(
            (n.e_m - 120.0).abs() < 0.02 && (n.n_m + 35.0).abs() < 0.02,
            "{n:?}"
        );
        assert!((n.heading_deg - 270.0).abs() < 1e-3, "{n:?}");
        assert!((n.speed_mps - 0.8).abs() < 1e-6);
        assert_eq!(n.depth_m, Some(4.5));
        assert_eq!(n.t_s, 2.0);
        // Nothing new: no fresh nav; fresh attitude with the same position is no fresher.
        assert!(b.fresh_nav().is_none());
        b.mail(
            &hdr(1, 1),
            &MavMessage::ATTITUDE(ATTITUDE_DATA::DEFAULT),
            3.0,
        );
        assert!(
            b.fresh_nav().is_none(),
            "a stalled position is not a fresh nav"
        );
        // The EKF loses its position: no nav at all.
        ekf(&mut b, false, 3.0);
        assert!(b.nav().is_none());
    }

    #[test]
    fn alt_hold_sends_attitude_thrust_and_depth_while_valid_and_nothing_after() {
        let mut b = MavBridge::new(cfg(SteerMode::AltHold, true));
        sub_beat(&mut b, 2, true, 0.0);
        feed_nav(&mut b, 0.0, 0.0, 2.0, 0.0, 0.0);
        ekf(&mut b, true, 0.0);
        b.setpoint(&track(0.0, 90.0, 0.5, 5.0), 0.0);
        let (out, note) = ctl(&mut b, 0.5, 500);
        assert_eq!(
            note.as_deref(),
            Some("steering: the autopilot is armed in the bridge's mode")
        );
        assert_eq!(out.len(), 3, "{out:?}");
        let MavMessage::SET_ATTITUDE_TARGET(a) = &out[0] else {
            panic!("{out:?}")
        };
        assert_eq!(
            (a.target_system, a.target_component, a.time_boot_ms),
            (1, 1, 500)
        );
        let yaw = 2.0 * (a.q[3] as f64).atan2(a.q[0] as f64);
        assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-6, "{a:?}");
        assert!(a
            .type_mask
            .contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE));
        let MavMessage::MANUAL_CONTROL(m) = &out[1] else {
            panic!("{out:?}")
        };
        assert_eq!((m.x, m.y, m.z, m.r, m.target), (320, 0, 500, 0, 1));
        let MavMessage::SET_POSITION_TARGET_GLOBAL_INT(d) = &out[2] else {
            panic!("{out:?}")
        };
        assert_eq!(d.alt, -5.0);
        assert!(!d
            .type_mask
            .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE));
        assert!(d
            .type_mask
            .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE));
        // Past valid_until_s (2.0): a neutral command for a second, then nothing; the
        // nav says it expired.
        sub_beat(&mut b, 2, true, 2.0);
        let (out, _) = ctl(&mut b, 2.05, 2050);
        assert!(
            matches!(out.as_slice(), [MavMessage::MANUAL_CONTROL(m)] if m.x == 0 && m.z == 500),
            "{out:?}"
        );
        assert!(b.expired());
        assert!(b.nav().unwrap().setpoint_expired);
        let (out, _) = ctl(&mut b, 3.0, 3000);
        assert_eq!(out.len(), 1, "{out:?}");
        let (out, _) = ctl(&mut b, 3.1, 3100);
        assert!(out.is_empty(), "{out:?}");
        // A stop: zero thrust, the present heading, the surface.
        let stop: SetpointMsg = serde_json::from_value(
            serde_json::json!({"t_s": 2.1, "heading_deg": 0.0, "speed_mps": 0.0, "mode": "stop"}),
        )
        .unwrap();
        b.setpoint(&stop, 2.1);
        let (out, _) = ctl(&mut b, 2.2, 2200);
        let MavMessage::MANUAL_CONTROL(m) = &out[1] else {
            panic!("{out:?}")
        };
        assert_eq!(m.x, 0);
        let MavMessage::SET_POSITION_TARGET_GLOBAL_INT(d) = &out[2] else {
            panic!("{out:?}")
        };
        assert_eq!(d.alt, 0.0);
    }

    #[test]
    fn it_steers_only_an_armed_autopilot_in_its_mode_and_guided_only_with_a_position() {
        let mut b = MavBridge::new(cfg(SteerMode::Guided, false));
        b.setpoint(&track(0.0, 45.0, 1.0, 0.0), 0.0);
        assert_eq!(ctl(&mut b, 0.1, 100).0, vec![]);
        assert_eq!(b.blocked(0.1), Some(Blocked::NoAutopilot));
        // The operator's MANUAL: hands off.
        sub_beat(&mut b, 19, true, 0.2);
        feed_nav(&mut b, 0.0, 0.0, 0.0, 45.0, 0.2);
        let (out, note) = ctl(&mut b, 0.3, 300);
        assert!(out.is_empty());
        assert_eq!(
            note.as_deref(),
            Some("not steering: the autopilot is in MANUAL, not the bridge's mode")
        );
        sub_beat(&mut b, 4, false, 0.4);
        assert_eq!(b.blocked(0.4), Some(Blocked::Disarmed));
        sub_beat(&mut b, 4, true, 0.5);
        assert_eq!(b.blocked(0.5), Some(Blocked::NoPosition));
        assert!(ctl(&mut b, 0.5, 500).0.is_empty());
        assert!(ekf(&mut b, true, 0.6)
            .unwrap()
            .contains("absolute horizontal position"));
        let (out, _) = ctl(&mut b, 0.7, 700);
        let [MavMessage::SET_POSITION_TARGET_LOCAL_NED(v)] = out.as_slice() else {
            panic!("{out:?}")
        };
        let s = std::f64::consts::FRAC_1_SQRT_2 as f32;
        assert!((v.vx - s).abs() < 1e-6 && (v.vy - s).abs() < 1e-6, "{v:?}");
        assert!((v.yaw - std::f32::consts::FRAC_PI_4).abs() < 1e-6);
        assert_eq!(v.coordinate_frame, MavFrame::MAV_FRAME_LOCAL_NED);
        let keep = PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE;
        assert_eq!(v.type_mask & keep, PositionTargetTypemask::empty());
        assert!(v
            .type_mask
            .contains(PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE));
        // The EKF loses its position: nothing again.
        ekf(&mut b, false, 0.8);
        assert!(ctl(&mut b, 0.8, 800).0.is_empty());
        // A silent autopilot is gone after 3 s.
        ekf(&mut b, true, 0.9);
        assert_eq!(b.blocked(3.6), Some(Blocked::NoAutopilot));
        // A rover has no ALT_HOLD.
        let mut r = MavBridge::new(cfg(SteerMode::AltHold, false));
        r.mail(
            &hdr(1, 1),
            &autopilot_beat(MavType::MAV_TYPE_SURFACE_BOAT, 15, true),
            0.0,
        );
        assert_eq!(r.blocked(0.0), Some(Blocked::NoSuchMode("ALT_HOLD".into())));
    }

    #[test]
    fn guided_hold_sends_the_point_and_alt_hold_steers_back_to_it() {
        let hold: SetpointMsg =
            serde_json::from_value(serde_json::json!({"t_s": 0.0, "heading_deg": 0.0,
            "speed_mps": 0.0, "mode": "hold", "hold_e_m": 50.0, "hold_n_m": 0.0}))
            .unwrap();
        let mut g = MavBridge::new(cfg(SteerMode::Guided, false));
        sub_beat(&mut g, 4, true, 0.0);
        ekf(&mut g, true, 0.0);
        feed_nav(&mut g, 0.0, 0.0, 0.0, 0.0, 0.0);
        g.setpoint(&hold, 0.0);
        // Holds never expire.
        let (out, _) = ctl(&mut g, 100.0 - 0.1, 0);
        assert!(out.is_empty(), "the heartbeat is 100 s old: {out:?}");
        sub_beat(&mut g, 4, true, 100.0);
        let (out, _) = ctl(&mut g, 100.0, 0);
        let [MavMessage::SET_POSITION_TARGET_GLOBAL_INT(p)] = out.as_slice() else {
            panic!("{out:?}")
        };
        let back = ORIGIN.to_local(p.lat_int as f64 * 1e-7, p.lon_int as f64 * 1e-7);
        assert!(
            (back.e - 50.0).abs() < 0.02 && back.n.abs() < 0.02,
            "{back:?}"
        );
        let mut a = MavBridge::new(cfg(SteerMode::AltHold, false));
        sub_beat(&mut a, 2, true, 0.0);
        feed_nav(&mut a, 0.0, 0.0, 0.0, 0.0, 0.0);
        ekf(&mut a, true, 0.0);
        a.setpoint(&hold, 0.0);
        let (out, _) = ctl(&mut a, 0.1, 100);
        let MavMessage::SET_ATTITUDE_TARGET(t) = &out[0] else {
            panic!("{out:?}")
        };
        let yaw = 2.0 * (t.q[3] as f64).atan2(t.q[0] as f64);
        assert!(
            (yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-6,
            "east, back to the point"
        );
        let MavMessage::MANUAL_CONTROL(m) = &out[1] else {
            panic!("{out:?}")
        };
        assert!(m.x > 0);
    }

    /// [`MavBridge::control`] without the telemetry requests (their own test has them).
    fn ctl(b: &mut MavBridge, t: f64, ms: u32) -> (Vec<MavMessage>, Option<String>) {
        let (out, note) = b.control(t, ms);
        let out = out
            .into_iter()
            .filter(|m| {
                !matches!(m, MavMessage::COMMAND_LONG(c) if matches!(c.command,
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL | MavCmd::MAV_CMD_REQUEST_MESSAGE))
            })
            .collect();
        (out, note)
    }

    fn commands(out: &[MavMessage]) -> Vec<(MavCmd, f32, f32)> {
        out.iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_LONG(c)
                    if c.command != MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL
                        && c.command != MavCmd::MAV_CMD_REQUEST_MESSAGE =>
                {
                    Some((c.command, c.param1, c.param2))
                }
                _ => None,
            })
            .collect()
    }

    #[test]
    fn take_control_asks_once_while_a_setpoint_is_valid_and_never_again_once_it_held() {
        let mut c = cfg(SteerMode::AltHold, false);
        c.take_control = true;
        let mut b = MavBridge::new(c.clone());
        sub_beat(&mut b, 19, false, 0.0);
        // No setpoint: nothing asked.
        assert_eq!(commands(&b.control(0.0, 0).0), vec![]);
        b.setpoint(&track(0.0, 90.0, 0.5, 0.0), 0.0);
        assert_eq!(
            commands(&b.control(0.1, 0).0),
            [
                (MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 2.0),
                (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)
            ]
        );
        assert_eq!(commands(&b.control(1.0, 0).0), vec![]);
        sub_beat(&mut b, 2, false, 1.5);
        assert_eq!(
            commands(&b.control(2.1, 0).0),
            vec![],
            "the setpoint expired at 2.0: not asked"
        );
        b.setpoint(&track(2.2, 90.0, 0.5, 0.0), 2.2);
        assert_eq!(
            commands(&b.control(2.3, 0).0),
            [(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)]
        );
        sub_beat(&mut b, 2, true, 3.0);
        assert_eq!(commands(&b.control(3.1, 0).0), vec![]);
        // The operator disarms and takes MANUAL: the bridge leaves it so.
        sub_beat(&mut b, 19, false, 4.0);
        b.setpoint(&track(4.0, 90.0, 0.5, 0.0), 4.0);
        for t in [4.1, 5.0, 6.5] {
            assert_eq!(commands(&b.control(t, 0).0), vec![], "at {t}");
        }
        // A failsafe's SURFACE is never left.
        let mut s = MavBridge::new(c);
        sub_beat(&mut s, 9, true, 0.0);
        s.setpoint(&track(0.0, 90.0, 0.5, 0.0), 0.0);
        assert_eq!(commands(&s.control(0.1, 0).0), vec![]);
        // Without the flag it never asks.
        let mut quiet = MavBridge::new(cfg(SteerMode::AltHold, false));
        sub_beat(&mut quiet, 19, false, 0.0);
        quiet.setpoint(&track(0.0, 90.0, 0.5, 0.0), 0.0);
        assert_eq!(commands(&quiet.control(0.1, 0).0), vec![]);
    }

    /// Whether ArduPilot acts on a position target: its handlers take the position
    /// group (x, y, z) and the velocity group (vx, vy, vz) each as ignored when any bit
    /// of it is set, and drop a target with both ignored.
    fn ardupilot_acts_on(mask: PositionTargetTypemask) -> bool {
        use PositionTargetTypemask as M;
        let pos = M::POSITION_TARGET_TYPEMASK_X_IGNORE
            | M::POSITION_TARGET_TYPEMASK_Y_IGNORE
            | M::POSITION_TARGET_TYPEMASK_Z_IGNORE;
        let vel = M::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | M::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | M::POSITION_TARGET_TYPEMASK_VZ_IGNORE;
        let whole = |g: M| mask.intersection(g).is_empty() || mask.contains(g);
        whole(pos) && whole(vel) && !(mask.contains(pos) && mask.contains(vel))
    }

    #[test]
    fn every_guided_target_is_one_ardupilot_acts_on_and_a_rover_gets_no_yaw() {
        let southwest = track(0.0, 225.0, 1.0, 6.0);
        let hold: SetpointMsg =
            serde_json::from_value(serde_json::json!({"t_s": 0.0, "heading_deg": 0.0,
            "speed_mps": 0.0, "mode": "hold", "hold_e_m": 5.0, "hold_n_m": 5.0}))
            .unwrap();
        let stop: SetpointMsg = serde_json::from_value(
            serde_json::json!({"t_s": 0.0, "heading_deg": 0.0, "speed_mps": 0.0, "mode": "stop"}),
        )
        .unwrap();
        for (mavtype, mode) in [
            (MavType::MAV_TYPE_SUBMARINE, 4),
            (MavType::MAV_TYPE_SURFACE_BOAT, 15),
        ] {
            for depth in [false, true] {
                for sp in [&southwest, &hold, &stop] {
                    let mut b = MavBridge::new(cfg(SteerMode::Guided, depth));
                    b.mail(&hdr(1, 1), &autopilot_beat(mavtype, mode, true), 0.0);
                    ekf(&mut b, true, 0.0);
                    feed_nav(&mut b, 0.0, 0.0, 2.0, 0.0, 0.0);
                    b.setpoint(sp, 0.0);
                    let (out, _) = ctl(&mut b, 0.1, 100);
                    let targets: Vec<&MavMessage> = out
                        .iter()
                        .filter(|m| !matches!(m, MavMessage::COMMAND_LONG(_)))
                        .collect();
                    assert_eq!(targets.len(), 1, "{mavtype:?} {depth} {sp:?}: {out:?}");
                    let mask = match targets[0] {
                        MavMessage::SET_POSITION_TARGET_LOCAL_NED(v) => {
                            if mavtype == MavType::MAV_TYPE_SURFACE_BOAT {
                                assert!(v.type_mask.contains(
                                    PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE
                                ));
                            }
                            if sp.mode == ModeName::Track {
                                // South-west: north and east both negative, the speed's.
                                assert!(v.vx < -0.7 && v.vy < -0.7, "{v:?}");
                                if depth {
                                    // 2 m down, 6 m wanted: down at the vertical bound.
                                    assert_eq!(v.vz, 0.5);
                                }
                            }
                            v.type_mask
                        }
                        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(p) => p.type_mask,
                        m => panic!("{m:?}"),
                    };
                    assert!(
                        ardupilot_acts_on(mask),
                        "{mavtype:?} {depth} {sp:?}: {mask:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn it_steers_the_first_autopilot_and_asks_for_telemetry_again_when_it_comes_back() {
        let mut b = MavBridge::new(cfg(SteerMode::AltHold, false));
        sub_beat(&mut b, 2, true, 0.0);
        let w = b.mail(
            &hdr(7, 1),
            &autopilot_beat(MavType::MAV_TYPE_SUBMARINE, 19, false),
            0.1,
        );
        assert!(w.unwrap().contains("another autopilot (system 7)"));
        assert!(b
            .mail(
                &hdr(7, 1),
                &autopilot_beat(MavType::MAV_TYPE_SUBMARINE, 19, false),
                0.2
            )
            .is_none());
        assert_eq!(
            b.status(0.2, true).autopilot_mode.as_deref(),
            Some("ALT_HOLD")
        );
        let asks = |out: &[MavMessage]| {
            out.iter()
                .filter(|m| matches!(m, MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL))
                .count()
        };
        assert_eq!(asks(&b.control(0.3, 0).0), 4);
        feed_nav(&mut b, 0.0, 0.0, 0.0, 0.0, 0.3);
        assert_eq!(asks(&b.control(1.0, 0).0), 0);
        // Silent, then back (a reboot): asked again at once.
        assert_eq!(asks(&b.control(4.0, 0).0), 0);
        sub_beat(&mut b, 2, true, 10.0);
        assert_eq!(asks(&b.control(10.1, 0).0), 4);
        // Its heartbeat but no position: asked every 5 s.
        sub_beat(&mut b, 2, true, 15.0);
        assert_eq!(asks(&b.control(15.1, 0).0), 4);
        assert_eq!(asks(&b.control(16.0, 0).0), 0);
    }

    #[test]
    fn a_hold_without_a_point_or_a_position_is_a_stop_and_shutdown_sends_neutral() {
        let bare_hold: SetpointMsg = serde_json::from_value(
            serde_json::json!({"t_s": 0.0, "heading_deg": 0.0, "speed_mps": 0.0, "mode": "hold"}),
        )
        .unwrap();
        let mut g = MavBridge::new(cfg(SteerMode::Guided, false));
        sub_beat(&mut g, 4, true, 0.0);
        g.setpoint(&bare_hold, 0.0);
        assert_eq!(g.nav_mode(), Some(ModeName::Stop));
        // Steering (armed in its mode, EKF good): SIGTERM sends the neutral command.
        ekf(&mut g, true, 0.0);
        let out = g.shutdown(0.5, 500);
        assert!(
            matches!(out.as_slice(), [MavMessage::SET_POSITION_TARGET_LOCAL_NED(v)] if v.vx == 0.0 && v.vy == 0.0 && v.vz == 0.0),
            "{out:?}"
        );
        // Not steering (disarmed): nothing.
        sub_beat(&mut g, 4, false, 1.0);
        assert!(g.shutdown(1.0, 1000).is_empty());
    }

    #[test]
    fn an_ekf_origin_off_the_missions_is_warned_of_once() {
        let mut b = MavBridge::new(cfg(SteerMode::Guided, false));
        sub_beat(&mut b, 4, true, 0.0);
        let o = |lat: f64| {
            MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                latitude: (lat * 1e7).round() as i32,
                longitude: 66_300_000,
                altitude: 0,
            })
        };
        assert!(b.mail(&hdr(1, 1), &o(46.5), 0.0).is_none());
        let mut far = MavBridge::new(cfg(SteerMode::Guided, false));
        sub_beat(&mut far, 4, true, 0.0);
        let w = far.mail(&hdr(1, 1), &o(46.501), 0.0).unwrap();
        assert!(
            w.starts_with("the EKF origin is 111 m from the mission's [origin]"),
            "{w}"
        );
        assert!(far.mail(&hdr(1, 1), &o(46.501), 1.0).is_none());
    }

    #[test]
    fn the_thrust_table_interpolates_clamps_and_refuses_nonsense() {
        let t = ThrustTable::parse(DEFAULT_THRUST_TABLE).unwrap();
        assert_eq!(
            (t.thrust(0.0), t.thrust(0.5), t.thrust(0.625), t.thrust(3.0)),
            (0, 320, 435, 800)
        );
        assert_eq!(t.thrust(-1.0), 0);
        assert_eq!(t.top_speed(), 1.0);
        for bad in [
            "",
            "0:0",
            "0.1:0,1:500",
            "0:0,1:1200",
            "0:0,1:500,0.5:600",
            "0:0,1:x",
            "0:0,1:500,2:400",
        ] {
            assert!(ThrustTable::parse(bad).is_err(), "{bad}");
        }
    }

    /// The messages the bridge sends, with distinctive values, as it builds them.
    fn sent() -> Vec<(MavHeader, MavMessage)> {
        let h = MavHeader {
            system_id: 255,
            component_id: 191,
            sequence: 42,
        };
        vec![
            (h, companion_heartbeat()),
            (h, attitude_target(123_456, 2.5, 1, 1)),
            (
                h,
                MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                    x: 437,
                    y: 0,
                    z: Z_NEUTRAL,
                    r: 0,
                    buttons: 0,
                    target: 1,
                }),
            ),
            (h, depth_target(2000, 7.25, 1, 1)),
            (h, position_target(3000, 46.5012345, 6.6312345, 3.5, 1, 1)),
            (
                h,
                velocity_target(
                    4000,
                    0.75 * 4f64.cos(),
                    0.75 * 4f64.sin(),
                    0.25,
                    Some(4.0),
                    1,
                    1,
                ),
            ),
            (
                h,
                command(
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                    [33.0, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    1,
                    1,
                ),
            ),
            (
                h,
                command(
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    [1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    1,
                    1,
                ),
            ),
        ]
    }

    /// pymavlink (PyPI, ArduPilot's own Python implementation) against the crate, both
    /// ways, for every message the bridge sends and reads: what one writes the other
    /// reads field for field, and re-packed it gives the same bytes.
    #[test]
    fn pymavlink_reads_what_we_send_and_we_read_what_it_writes_byte_for_byte() {
        let path = crate::pytest::python_with(
            "pymavlink==2.4.50",
            "pymavlink.dialects.v20.ardupilotmega",
            true,
        );
        let ours: Vec<String> = sent()
            .iter()
            .map(|(h, m)| hex::encode(encode(*h, m)))
            .collect();
        let script = r#"
import json, sys
from pymavlink.dialects.v20 import ardupilotmega as m
inp = json.load(sys.stdin)
out = {"read": [], "written": []}
for hx in inp:
    mav = m.MAVLink(None)
    mav.robust_parsing = False
    msgs = mav.parse_buffer(bytes.fromhex(hx))
    assert msgs and len(msgs) == 1, hx
    msg = msgs[0]
    w = m.MAVLink(None, srcSystem=msg.get_srcSystem(), srcComponent=msg.get_srcComponent())
    w.seq = msg.get_seq()
    d = msg.to_dict()
    out["read"].append({"type": msg.get_type(), "fields": d, "repacked": msg.pack(w).hex()})
w = m.MAVLink(None, srcSystem=1, srcComponent=1)
def put(msg):
    w.seq = 9
    out["written"].append(msg.pack(w).hex())
put(w.heartbeat_encode(m.MAV_TYPE_SUBMARINE, m.MAV_AUTOPILOT_ARDUPILOTMEGA, m.MAV_MODE_FLAG_SAFETY_ARMED | m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2, m.MAV_STATE_ACTIVE, 3))
put(w.global_position_int_encode(123456, 465012345, 66312345, -4500, -4500, 12, -34, 5, 27000))
put(w.attitude_encode(123456, 0.01, -0.02, -1.5, 0.1, 0.2, 0.3))
put(w.vfr_hud_encode(0.0, 0.75, 274, 55, -4.5, 0.0))
put(w.ekf_status_report_encode(m.EKF_ATTITUDE | m.EKF_POS_HORIZ_ABS, 0.1, 0.2, 0.3, 0.4, 0.0))
put(w.gps_global_origin_encode(465000000, 66300000, 372000))
json.dump(out, sys.stdout)
"#;
        let mut cmd = std::process::Command::new("python3");
        cmd.args(["-c", script])
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped());
        if let Some(p) = &path {
            cmd.env("PYTHONPATH", p);
        }
        let mut child = cmd.spawn().unwrap();
        use std::io::Write;
        child
            .stdin
            .take()
            .unwrap()
            .write_all(serde_json::to_string(&ours).unwrap().as_bytes())
            .unwrap();
        let o = child.wait_with_output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        // Ours, read by pymavlink: the same bytes when it packs what it read.
        let read = v["read"].as_array().unwrap();
        for ((r, hx), (_, m)) in read.iter().zip(&ours).zip(sent()) {
            assert_eq!(r["repacked"].as_str().unwrap(), hx, "{:?} vs {r}", m);
        }
        let f = |i: usize, k: &str| read[i]["fields"][k].as_f64().unwrap();
        assert_eq!(read[0]["type"], "HEARTBEAT");
        assert_eq!((f(0, "type"), f(0, "autopilot")), (18.0, 8.0));
        assert_eq!(read[1]["type"], "SET_ATTITUDE_TARGET");
        let q: Vec<f64> = read[1]["fields"]["q"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert!((2.0 * q[3].atan2(q[0]) - 2.5).abs() < 1e-6, "{q:?}");
        assert_eq!((f(1, "time_boot_ms"), f(1, "type_mask")), (123456.0, 71.0));
        assert_eq!(read[2]["type"], "MANUAL_CONTROL");
        assert_eq!((f(2, "x"), f(2, "z"), f(2, "target")), (437.0, 500.0, 1.0));
        assert_eq!(read[3]["type"], "SET_POSITION_TARGET_GLOBAL_INT");
        assert_eq!((f(3, "alt"), f(3, "coordinate_frame")), (-7.25, 3.0));
        assert_eq!(f(3, "type_mask"), 0b0000_1101_1111_1011 as f64);
        assert_eq!(
            (f(4, "lat_int"), f(4, "lon_int"), f(4, "alt")),
            (465012345.0, 66312345.0, -3.5)
        );
        assert_eq!(read[5]["type"], "SET_POSITION_TARGET_LOCAL_NED");
        assert!(
            (f(5, "vx") - 0.75 * 4f64.cos()).abs() < 1e-6
                && (f(5, "vy") - 0.75 * 4f64.sin()).abs() < 1e-6
        );
        assert_eq!((f(5, "vz"), f(5, "coordinate_frame")), (0.25, 1.0));
        assert_eq!((f(4, "type_mask"), f(5, "type_mask")), (3576.0, 2503.0));
        assert_eq!(read[6]["type"], "COMMAND_LONG");
        assert_eq!(
            (f(6, "command"), f(6, "param1"), f(6, "param2")),
            (511.0, 33.0, 100000.0)
        );
        assert_eq!((f(7, "command"), f(7, "param2")), (176.0, 2.0));
        // Theirs, read by us, then written again by us: the same bytes.
        let theirs: Vec<Vec<u8>> = v["written"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| hex::decode(x.as_str().unwrap()).unwrap())
            .collect();
        let got: Vec<(MavHeader, MavMessage)> = theirs.iter().flat_map(|b| decode_all(b)).collect();
        assert_eq!(got.len(), 6, "{got:?}");
        for ((h, m), b) in got.iter().zip(&theirs) {
            assert_eq!(&encode(*h, m), b, "{m:?}");
            assert_eq!((h.system_id, h.component_id, h.sequence), (1, 1, 9));
        }
        let mut bridge = MavBridge::new(cfg(SteerMode::AltHold, true));
        for (h, m) in &got {
            bridge.mail(h, m, 10.0);
        }
        let nav = bridge.nav().unwrap();
        let want = ORIGIN.to_local(46.5012345, 6.6312345);
        assert!(
            (nav.e_m - want.e).abs() < 1e-6 && (nav.n_m - want.n).abs() < 1e-6,
            "{nav:?}"
        );
        assert_eq!(nav.depth_m, Some(4.5));
        assert!(
            (nav.heading_deg - (360.0 - 1.5f64.to_degrees())).abs() < 1e-4,
            "{nav:?}"
        );
        assert_eq!(nav.speed_mps, 0.75);
        let st = bridge.status(10.0, true);
        assert_eq!(st.autopilot_mode.as_deref(), Some("ALT_HOLD"));
        assert_eq!((st.armed, st.ekf_position), (Some(true), Some(true)));
        // The EKF origin pymavlink wrote is the mission's: no warning in the log.
        let mut again = MavBridge::new(cfg(SteerMode::AltHold, true));
        let notes: Vec<String> = got
            .iter()
            .filter_map(|(h, m)| again.mail(h, m, 10.0))
            .collect();
        assert!(!notes.iter().any(|n| n.contains("EKF origin")), "{notes:?}");
    }

    #[test]
    fn only_udp_and_tcp_addresses_with_a_port_pass() {
        for ok in [
            "udpin:0.0.0.0:14550",
            "udpout:192.168.2.1:14550",
            "tcpout:127.0.0.1:5760",
            "tcpin:0.0.0.0:5760",
        ] {
            assert_eq!(check_addr(ok), Ok(()), "{ok}");
        }
        for bad in [
            "serial:/dev/ttyACM0:115200",
            "udp:1.2.3.4:5",
            "udpin:0.0.0.0",
            "tcpout::5760",
            "tcpout:host:0",
            "14550",
        ] {
            assert!(check_addr(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn garbage_and_a_bad_checksum_are_skipped_never_a_panic() {
        let (h, m) = &sent()[2];
        let good = encode(*h, m);
        let mut bytes = vec![0x00, 0xfd, 0x13, 0x37];
        bytes.extend(&good);
        let mut bad = good.clone();
        let last = bad.len() - 1;
        bad[last] ^= 0xff;
        bytes.extend(&bad);
        bytes.extend(&good);
        let got = decode_all(&bytes);
        assert_eq!(got.len(), 2, "{got:?}");
        assert!(got.iter().all(|(_, x)| x == m));
        for n in 0..good.len() {
            let _ = decode_all(&good[..n]);
        }
    }
}
