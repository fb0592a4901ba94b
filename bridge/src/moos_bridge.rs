//! The MOOS bridge's decisions, pure: what it makes of a MOOSDB's mail (the vehicle's
//! `nav`), what it posts for a setpoint at each control period, what it warns of, and
//! what its status says. The shell (`shoal bridge moos`) only carries bytes and messages
//! and passes the time in.
//!
//! **In.** `<P>_LAT`, `<P>_LONG` (the position: MOOS's own `<P>_X`, `<P>_Y` are on its
//! grid, UTM by default, about 1.7° off true east-north at Lake Geneva, so they are not
//! used), `<P>_HEADING` (compass degrees), `<P>_SPEED` (m/s: uSimMarine's and most
//! frontseats' speed through the water; `<P>_SPEED_OVER_GROUND` is not used, as shoal's
//! `speed_mps` is the speed log's) and `<P>_DEPTH` (m), `P` the prefix (`NAV`). Times
//! are MOOS times: Unix time times `MOOSTimeWarp`; mission time is MOOS time minus the
//! epoch times the warp.
//!
//! **Out.** While a `track` setpoint is valid, `DESIRED_HEADING` and `DESIRED_SPEED`
//! (and `DESIRED_DEPTH` with depth control) every control period; after it expires,
//! nothing: pMarinePID's own `tardy_helm_threshold` then stops the vehicle
//! (`PID_STALE`). `stop` posts zero speed (and the surface); `hold` steers back to its
//! point as shoal's simulated frontseat does ([`shoal_core::state::hold_command`]).
//!
//! **Never two helms.** It subscribes to the `DESIRED_*` it posts and warns, once per
//! source, of any other client posting them. It posts `MOOS_MANUAL_OVERRIDE = false`
//! only when told to take control.

use std::collections::BTreeSet;

use shoal_core::geodesy::Origin;
use shoal_core::geometry::rad_to_compass_deg;
use shoal_core::state::{hold_command, Setpoint, SetpointMode};
use shoal_core::topics::{BridgeStatusMsg, ModeName, NavMsg, SetpointMsg, StateMsg};
use shoal_core::Point;

use crate::moos::{data, kind, mission_time_s, Msg, Poster};
use crate::FreshNav;

/// The keys it posts as the vehicle's helm.
pub const DESIRED: [&str; 3] = ["DESIRED_HEADING", "DESIRED_SPEED", "DESIRED_DEPTH"];
/// The key that hands the helm to (false) or takes it from (true) the backseat.
pub const OVERRIDE: &str = "MOOS_MANUAL_OVERRIDE";

/// What the bridge is for one vehicle.
#[derive(Debug, Clone)]
pub struct BridgeConfig {
    /// The navigation variables' prefix (`NAV`).
    pub prefix: String,
    /// The mission's `[origin]`.
    pub origin: Origin,
    /// The mission's epoch (Unix s) and the MOOS community's time warp.
    pub epoch_s: f64,
    pub warp: f64,
    /// `safety.setpoint_ttl_s`: a `track` setpoint without `valid_until_s` holds so long.
    pub setpoint_ttl_s: f64,
    /// Whether it posts `DESIRED_DEPTH` (false for a surface vehicle: pMarinePID with
    /// `depth_control = false`).
    pub depth_control: bool,
    /// The vehicle's top speed (m/s): what `hold` may command at most.
    pub speed_max_mps: f64,
    /// Whether it posts `MOOS_MANUAL_OVERRIDE = false` on connecting (`--take-control`).
    pub take_control: bool,
}

/// One navigation variable's newest value and its mission time.
type Sample = Option<(f64, f64)>;

/// The bridge's state.
#[derive(Debug, Clone)]
pub struct MoosBridge {
    cfg: BridgeConfig,
    lat: Sample,
    lon: Sample,
    heading: Sample,
    speed: Sample,
    depth: Sample,
    setpoint: Option<(Setpoint, f64)>,
    expired: bool,
    warned: BTreeSet<String>,
    manual_override: Option<bool>,
    /// Its own client name (its posts come back to it under it).
    name: String,
    /// The last `nav` it gave out ([`MoosBridge::fresh_nav`]).
    nav_given: FreshNav,
}

impl MoosBridge {
    pub fn new(cfg: BridgeConfig, client_name: &str) -> Self {
        MoosBridge {
            cfg,
            lat: None,
            lon: None,
            heading: None,
            speed: None,
            depth: None,
            setpoint: None,
            expired: false,
            warned: BTreeSet::new(),
            manual_override: None,
            name: client_name.to_string(),
            nav_given: FreshNav::default(),
        }
    }

    fn key(&self, what: &str) -> String {
        format!("{}_{what}", self.cfg.prefix)
    }

    /// Every variable it subscribes to: the navigation, and the helm's (to see another).
    pub fn subscriptions(&self) -> Vec<String> {
        let mut keys: Vec<String> = ["LAT", "LONG", "HEADING", "SPEED", "DEPTH"]
            .iter()
            .map(|w| self.key(w))
            .collect();
        keys.extend(DESIRED.iter().map(|s| s.to_string()));
        keys.push(OVERRIDE.to_string());
        keys
    }

    /// What it posts on connecting: its subscriptions and, with `--take-control`, the
    /// helm handed to the backseat.
    pub fn on_connect(&self, poster: &mut Poster, moos_time: f64) -> Vec<Msg> {
        let mut out: Vec<Msg> = self
            .subscriptions()
            .iter()
            .map(|k| poster.register(k, 0.0, moos_time))
            .collect();
        if self.cfg.take_control {
            out.push(poster.notify_text(OVERRIDE, "false", moos_time));
        }
        out
    }

    /// The MOOS time of mission time `t_s` (what its posts are stamped with).
    pub fn moos_time(&self, t_s: f64) -> f64 {
        t_s + self.cfg.epoch_s * self.cfg.warp
    }

    /// One message of its mail; returns a warning for the log, if it is worth one.
    pub fn mail(&mut self, m: &Msg) -> Option<String> {
        if m.kind != kind::NOTIFY {
            return None;
        }
        let t = mission_time_s(m.time, self.cfg.epoch_s, self.cfg.warp);
        if DESIRED.contains(&m.key.as_str()) {
            if m.src != self.name && self.warned.insert(m.src.clone()) {
                return Some(format!(
                    "{} posts {} too: two clients must never both steer the vehicle (stop its helm, or feed a pHelmIvP behaviour instead of running this bridge)",
                    m.src, m.key
                ));
            }
            return None;
        }
        if m.key == OVERRIDE {
            let v = match (m.data_type, m.text()) {
                (data::STRING, Some(s)) => Some(s.trim().eq_ignore_ascii_case("true")),
                (data::DOUBLE, _) => Some(m.val != 0.0),
                _ => None,
            };
            if v.is_some() && v != self.manual_override {
                self.manual_override = v;
                return Some(format!(
                    "{OVERRIDE} is {}: {}",
                    v == Some(true),
                    if v == Some(true) {
                        "the operator has the helm, pMarinePID ignores the bridge's setpoints"
                    } else {
                        "the helm is the backseat's"
                    }
                ));
            }
            return None;
        }
        let slot = match m
            .key
            .strip_prefix(&self.cfg.prefix)
            .and_then(|k| k.strip_prefix('_'))
        {
            Some("LAT") => &mut self.lat,
            Some("LONG") => &mut self.lon,
            Some("HEADING") => &mut self.heading,
            Some("SPEED") => &mut self.speed,
            Some("DEPTH") => &mut self.depth,
            _ => return None,
        };
        let Some(x) = m.number() else {
            return Some(format!("{} from {} is not a number: ignored", m.key, m.src));
        };
        *slot = Some((x, t));
        None
    }

    /// The newest time of its navigation and the position it gives, once it has all of
    /// position, heading and speed.
    fn fix(&self) -> Option<(f64, Point, f64, f64)> {
        let (lat, tl) = self.lat?;
        let (lon, tn) = self.lon?;
        let (hdg, th) = self.heading?;
        let (spd, ts) = self.speed?;
        let t = tl.max(tn).max(th).max(ts);
        Some((t, self.cfg.origin.to_local(lat, lon), hdg, spd))
    }

    /// The vehicle's `nav` as of its newest navigation variable, once it has position,
    /// heading and speed; `None` before.
    pub fn nav(&self) -> Option<NavMsg> {
        let (t, p, hdg, spd) = self.fix()?;
        Some(NavMsg {
            t_s: t,
            e_m: p.e,
            n_m: p.n,
            heading_deg: hdg.rem_euclid(360.0),
            speed_mps: spd,
            autopilot: self.nav_mode(),
            setpoint_expired: self.expired,
            lat_deg: self.lat.map(|(v, _)| v),
            lon_deg: self.lon.map(|(v, _)| v),
            sd_m: None,
            depth_m: self.depth.map(|(d, _)| d).filter(|&d| d != 0.0),
        })
    }

    /// Its `nav` when a navigation variable newer than the last `nav` it gave out has
    /// come (what it publishes each control period), else `None`: a frontseat that
    /// falls silent shows as navigation that does not move on.
    pub fn fresh_nav(&mut self) -> Option<NavMsg> {
        let nav = self.nav();
        self.nav_given.take(nav)
    }

    /// Whether its `track` setpoint has expired (it then posts nothing).
    pub fn expired(&self) -> bool {
        self.expired
    }

    /// A setpoint from the agent, arrived at mission time `t_s`.
    pub fn setpoint(&mut self, msg: &SetpointMsg, t_s: f64) {
        let here = self.fix().map(|(_, p, _, _)| p);
        self.setpoint = Some((msg.to_setpoint_or_stop(self.cfg.setpoint_ttl_s, here), t_s));
        self.expired = false;
    }

    /// What it posts at a control period of mission time `t_s`.
    pub fn control(&mut self, t_s: f64, poster: &mut Poster) -> Vec<Msg> {
        let Some((sp, _)) = self.setpoint else {
            return vec![];
        };
        let now_heading = self.heading.map(|(h, _)| h);
        let (heading_deg, speed, depth) = match sp.mode {
            SetpointMode::Track => {
                if t_s > sp.valid_until_s + 1e-9 {
                    self.expired = true;
                    return vec![];
                }
                (
                    Some(rad_to_compass_deg(sp.heading)),
                    sp.speed_mps,
                    sp.depth_m,
                )
            }
            SetpointMode::Stop => (now_heading, 0.0, 0.0),
            SetpointMode::Hold(p) => match self.fix() {
                Some((_, pos, _, _)) => {
                    let (h, v) = hold_command(pos, p, self.cfg.speed_max_mps);
                    (h.map(rad_to_compass_deg).or(now_heading), v, sp.depth_m)
                }
                // Nowhere to hold from: no thrust until the navigation says where it is.
                None => (now_heading, 0.0, sp.depth_m),
            },
        };
        let time = self.moos_time(t_s);
        let mut out = Vec::with_capacity(3);
        if let Some(h) = heading_deg {
            out.push(poster.notify(DESIRED[0], h, time));
        }
        out.push(poster.notify(DESIRED[1], speed, time));
        if self.cfg.depth_control {
            out.push(poster.notify(DESIRED[2], depth, time));
        }
        out
    }

    /// Its status at mission time `t_s` (`connected`: whether the shell has the
    /// MOOSDB).
    pub fn status(&self, t_s: f64, connected: bool) -> BridgeStatusMsg {
        let newest = [self.lat, self.lon, self.heading, self.speed, self.depth]
            .iter()
            .flatten()
            .map(|(_, t)| *t)
            .fold(None, |a: Option<f64>, t| Some(a.map_or(t, |a| a.max(t))));
        BridgeStatusMsg {
            t_s: (t_s * 1000.0).round() / 1000.0,
            connected,
            nav_age_s: newest.map(|t| t_s - t),
            setpoint_age_s: self.setpoint.as_ref().map(|(_, at)| t_s - at),
            mode: self.nav_mode(),
            expired: self.expired,
            manual_override: self.manual_override,
            other_helms: self.warned.iter().cloned().collect(),
            autopilot_mode: None,
            armed: None,
            ekf_position: None,
            not_steering: None,
        }
    }

    /// The `NODE_REPORT`s of the states its vehicle's gateway accepted (the vehicles its
    /// agent hears), so pMarineViewer draws the formation as the vehicle knows it.
    pub fn heard(&self, states: &[StateMsg], poster: &mut Poster) -> Vec<Msg> {
        states
            .iter()
            .map(|st| {
                let time = self.moos_time(st.t_fix_s);
                poster.notify_text("NODE_REPORT", &node_report(st, self.cfg.origin, time), time)
            })
            .collect()
    }

    fn nav_mode(&self) -> Option<ModeName> {
        self.setpoint
            .as_ref()
            .map(|(s, _)| ModeName::executing(s, self.expired))
    }
}

/// What a `.moos` file says that the bridge must agree with.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct MoosFile {
    pub lat_origin: Option<f64>,
    pub long_origin: Option<f64>,
    pub time_warp: Option<f64>,
    pub community: Option<String>,
}

/// The global `LatOrigin`, `LongOrigin`, `MOOSTimeWarp` and `Community` of a `.moos`
/// file's text (names as MOOS reads them, case-insensitive; `//` comments).
pub fn read_moos_file(text: &str) -> Result<MoosFile, String> {
    let mut f = MoosFile::default();
    let mut depth = 0usize;
    for (i, line) in text.lines().enumerate() {
        let line = line.split("//").next().unwrap_or("").trim();
        if line.starts_with('{') {
            depth += 1;
            continue;
        }
        if line.starts_with('}') {
            depth = depth.saturating_sub(1);
            continue;
        }
        if depth > 0 {
            continue;
        }
        let Some((k, v)) = line.split_once('=') else {
            continue;
        };
        let (k, v) = (k.trim(), v.trim());
        let num = || {
            v.parse::<f64>()
                .map_err(|_| format!("line {}: {k} = {v}: not a number", i + 1))
        };
        match k.to_ascii_lowercase().as_str() {
            "latorigin" => f.lat_origin = Some(num()?),
            "longorigin" => f.long_origin = Some(num()?),
            "moostimewarp" => f.time_warp = Some(num()?),
            "community" => f.community = Some(v.to_string()),
            _ => {}
        }
    }
    Ok(f)
}

/// How far apart (m) two origins may be and still be the same: a survey's rounding.
pub const ORIGIN_TOLERANCE_M: f64 = 1.0;

/// Whether a `.moos` file agrees with the mission's `[origin]` and the bridge's warp;
/// every disagreement, named.
pub fn check_moos_file(f: &MoosFile, origin: Origin, warp: f64) -> Vec<String> {
    let mut errs = Vec::new();
    match (f.lat_origin, f.long_origin) {
        (Some(lat), Some(lon)) => {
            let d = origin.to_local(lat, lon).distance(Point::new(0.0, 0.0));
            if d > ORIGIN_TOLERANCE_M {
                errs.push(format!(
                    "LatOrigin {lat}, LongOrigin {lon} are {d:.1} m from the mission's [origin] ({}, {}): NAV_X and NAV_Y, and every behaviour's points, would be on another grid",
                    origin.lat_deg, origin.lon_deg
                ));
            }
        }
        _ => errs.push("LatOrigin and LongOrigin: not set (MOOS-IvP's geodesy needs both)".into()),
    }
    let theirs = f.time_warp.unwrap_or(1.0);
    if (theirs - warp).abs() > 1e-9 {
        errs.push(format!(
            "MOOSTimeWarp {theirs} differs from --warp {warp}: mission time would run at another rate than the community's"
        ));
    }
    errs
}

/// A `NODE_REPORT` for pMarineViewer of a vehicle heard: `NAME`, `X`, `Y` (local
/// metres), `LAT`, `LON`, `SPD`, `HDG`, `DEP`, `TIME` (MOOS time of its fix) and
/// `TYPE`.
pub fn node_report(st: &StateMsg, origin: Origin, moos_time: f64) -> String {
    let (lat, lon) = origin.to_lat_lon(Point::new(st.e_m, st.n_m));
    let depth = st.depth_m.unwrap_or(0.0);
    format!(
        "NAME={},X={:.2},Y={:.2},LAT={lat:.7},LON={lon:.7},SPD={:.2},HDG={:.1},DEP={depth:.1},TIME={moos_time:.3},TYPE={}",
        st.src,
        st.e_m,
        st.n_m,
        st.speed_mps,
        st.heading_deg,
        if depth > 0.0 { "UUV" } else { "KAYAK" }
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPOCH: f64 = 1_766_390_400.0;
    const ORIGIN: Origin = Origin {
        lat_deg: 46.45,
        lon_deg: 6.59,
    };

    fn bridge(depth_control: bool, take_control: bool) -> MoosBridge {
        MoosBridge::new(
            BridgeConfig {
                prefix: "NAV".into(),
                origin: ORIGIN,
                epoch_s: EPOCH,
                warp: 10.0,
                setpoint_ttl_s: 2.0,
                depth_control,
                speed_max_mps: 2.0,
                take_control,
            },
            "shoal_bridge_auv2",
        )
    }

    /// A NAV_* notification from uSimMarine at mission time `t`.
    fn nav(key: &str, v: f64, t: f64) -> Msg {
        Msg {
            src: "uSimMarineV22".into(),
            ..Msg::double(kind::NOTIFY, key, v, t + EPOCH * 10.0)
        }
    }

    fn feed(b: &mut MoosBridge, p: Point, hdg: f64, spd: f64, t: f64) {
        let (lat, lon) = ORIGIN.to_lat_lon(p);
        for (k, v) in [
            ("NAV_LAT", lat),
            ("NAV_LONG", lon),
            ("NAV_HEADING", hdg),
            ("NAV_SPEED", spd),
            ("NAV_DEPTH", 5.0),
        ] {
            assert_eq!(b.mail(&nav(k, v, t)), None);
        }
    }

    fn track(t: f64, heading: f64, speed: f64) -> SetpointMsg {
        SetpointMsg {
            t_s: t,
            heading_deg: heading,
            speed_mps: speed,
            mode: ModeName::Track,
            valid_until_s: None,
            hold_e_m: None,
            hold_n_m: None,
            depth_m: Some(5.0),
        }
    }

    fn posted(msgs: &[Msg]) -> Vec<(String, f64)> {
        msgs.iter().map(|m| (m.key.clone(), m.val)).collect()
    }

    #[test]
    fn it_subscribes_to_the_navigation_and_the_helm_and_takes_control_only_when_told() {
        let b = bridge(true, false);
        let mut p = Poster::new("shoal_bridge_auv2");
        let regs = b.on_connect(&mut p, 0.0);
        let keys: Vec<&str> = regs.iter().map(|m| m.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "NAV_LAT",
                "NAV_LONG",
                "NAV_HEADING",
                "NAV_SPEED",
                "NAV_DEPTH",
                "DESIRED_HEADING",
                "DESIRED_SPEED",
                "DESIRED_DEPTH",
                "MOOS_MANUAL_OVERRIDE"
            ]
        );
        assert!(regs.iter().all(|m| m.kind == kind::REGISTER));
        let taking = bridge(true, true).on_connect(&mut p, 0.0);
        let last = taking.last().unwrap();
        assert_eq!(
            (last.key.as_str(), last.text()),
            ("MOOS_MANUAL_OVERRIDE", Some("false"))
        );
    }

    #[test]
    fn nav_comes_from_lat_long_in_mission_metres_and_mission_time() {
        let mut b = bridge(true, false);
        assert!(b.nav().is_none());
        feed(&mut b, Point::new(120.0, -35.0), 271.0, 1.4, 42.5);
        let n = b.nav().unwrap();
        assert_eq!(n.t_s, 42.5);
        assert!(
            (n.e_m - 120.0).abs() < 1e-6 && (n.n_m + 35.0).abs() < 1e-6,
            "{n:?}"
        );
        assert_eq!(
            (n.heading_deg, n.speed_mps, n.depth_m),
            (271.0, 1.4, Some(5.0))
        );
        assert_eq!((n.autopilot, n.setpoint_expired), (None, false));
        assert!(n.lat_deg.is_some() && n.lon_deg.is_some());
        // NAV_X is MOOS's grid: not taken.
        assert_eq!(b.mail(&nav("NAV_X", 999.0, 43.0)), None);
        assert_eq!(b.nav().unwrap().e_m, n.e_m);
    }

    #[test]
    fn a_track_setpoint_is_posted_every_period_until_it_expires_then_nothing() {
        let mut b = bridge(true, false);
        let mut p = Poster::new("shoal_bridge_auv2");
        feed(&mut b, Point::new(0.0, 0.0), 90.0, 1.5, 10.0);
        assert!(
            b.control(10.0, &mut p).is_empty(),
            "no setpoint yet: nothing"
        );
        b.setpoint(&track(10.0, 95.0, 1.5), 10.0);
        let out = b.control(10.1, &mut p);
        assert_eq!(
            posted(&out),
            [
                ("DESIRED_HEADING".into(), 95.0),
                ("DESIRED_SPEED".into(), 1.5),
                ("DESIRED_DEPTH".into(), 5.0)
            ]
        );
        assert!(out
            .iter()
            .all(|m| m.src == "shoal_bridge_auv2" && m.time == 10.1 + EPOCH * 10.0));
        assert_eq!(b.nav().unwrap().autopilot, Some(ModeName::Track));
        // Valid to t + ttl (12 s); after it, nothing, and nav says it is stopped by expiry.
        assert_eq!(b.control(12.0, &mut p).len(), 3);
        assert!(b.control(12.1, &mut p).is_empty());
        let n = b.nav().unwrap();
        assert_eq!(
            (n.autopilot, n.setpoint_expired),
            (Some(ModeName::Stop), true)
        );
        assert!(b.status(12.1, true).expired);
        // A new setpoint: posted again.
        b.setpoint(&track(13.0, 80.0, 1.2), 13.0);
        assert_eq!(b.control(13.1, &mut p).len(), 3);
        assert!(!b.nav().unwrap().setpoint_expired);
        // A surface vehicle's pMarinePID has no depth control: no DESIRED_DEPTH.
        let mut asv = bridge(false, false);
        asv.setpoint(&track(1.0, 10.0, 1.0), 1.0);
        assert_eq!(asv.control(1.0, &mut p).len(), 2);
    }

    #[test]
    fn stop_posts_zero_speed_and_hold_steers_back_to_its_point() {
        let mut b = bridge(true, false);
        let mut p = Poster::new("shoal_bridge_auv2");
        feed(&mut b, Point::new(0.0, 0.0), 45.0, 1.0, 5.0);
        b.setpoint(
            &SetpointMsg {
                mode: ModeName::Stop,
                ..track(5.0, 0.0, 1.5)
            },
            5.0,
        );
        assert_eq!(
            posted(&b.control(100.0, &mut p)),
            [
                ("DESIRED_HEADING".into(), 45.0),
                ("DESIRED_SPEED".into(), 0.0),
                ("DESIRED_DEPTH".into(), 0.0)
            ],
            "stop never expires"
        );
        // Hold 50 m north: back north at the hold speed; within 10 m, no thrust.
        let hold = SetpointMsg {
            mode: ModeName::Hold,
            hold_e_m: Some(0.0),
            hold_n_m: Some(50.0),
            ..track(6.0, 0.0, 1.5)
        };
        b.setpoint(&hold, 6.0);
        let out = posted(&b.control(200.0, &mut p));
        assert!(
            (out[0].1 - 0.0).abs() < 1e-6 || (out[0].1 - 360.0).abs() < 1e-6,
            "{out:?}"
        );
        assert_eq!(
            out[1],
            ("DESIRED_SPEED".into(), shoal_core::state::HOLD_SPEED_MPS)
        );
        feed(&mut b, Point::new(0.0, 45.0), 0.0, 1.0, 201.0);
        assert_eq!(
            posted(&b.control(201.0, &mut p))[1],
            ("DESIRED_SPEED".into(), 0.0)
        );
        assert_eq!(b.nav().unwrap().autopilot, Some(ModeName::Hold));
    }

    #[test]
    fn another_helm_is_warned_of_once_and_the_override_is_followed() {
        let mut b = bridge(true, false);
        let own = Msg {
            src: "shoal_bridge_auv2".into(),
            ..Msg::double(kind::NOTIFY, "DESIRED_SPEED", 1.0, 0.0)
        };
        assert_eq!(b.mail(&own), None, "its own posts come back: no warning");
        let helm = Msg {
            src: "pHelmIvP".into(),
            ..Msg::double(kind::NOTIFY, "DESIRED_HEADING", 10.0, 0.0)
        };
        let w = b.mail(&helm).unwrap();
        assert!(
            w.starts_with("pHelmIvP posts DESIRED_HEADING too: two clients must never both steer"),
            "{w}"
        );
        assert_eq!(b.mail(&helm), None, "once per source");
        assert_eq!(b.status(0.0, true).other_helms, ["pHelmIvP"]);
        let on = Msg {
            src: "pMarineViewer".into(),
            ..Msg::string(kind::NOTIFY, OVERRIDE, "true", 0.0)
        };
        assert!(b.mail(&on).unwrap().contains("the operator has the helm"));
        assert_eq!(b.status(0.0, true).manual_override, Some(true));
        assert_eq!(b.mail(&on), None, "said once per change");
        let text = Msg {
            src: "x".into(),
            ..Msg::string(kind::NOTIFY, "NAV_SPEED", "fast", 0.0)
        };
        assert_eq!(
            b.mail(&text).unwrap(),
            "NAV_SPEED from x is not a number: ignored"
        );
    }

    #[test]
    fn its_state_reports_the_ages_of_nav_and_setpoint() {
        let mut b = bridge(true, false);
        assert_eq!(b.status(1.0, true).nav_age_s, None);
        feed(&mut b, Point::new(0.0, 0.0), 0.0, 1.0, 10.0);
        b.setpoint(&track(10.5, 0.0, 1.0), 10.5);
        let s = b.status(11.0, true);
        assert_eq!(
            (s.nav_age_s, s.setpoint_age_s, s.mode),
            (Some(1.0), Some(0.5), Some(ModeName::Track))
        );
    }

    #[test]
    fn a_moos_file_must_agree_with_the_origin_and_the_warp() {
        let text = "// a mission\nServerHost = localhost\nServerPort = 9001\nCommunity = auv2\nMOOSTimeWarp = 10\nLatOrigin = 46.45\nLongOrigin = 6.59\n\nProcessConfig = uSimMarineV22\n{\n  LatOrigin = 0\n}\n";
        let f = read_moos_file(text).unwrap();
        assert_eq!(
            f,
            MoosFile {
                lat_origin: Some(46.45),
                long_origin: Some(6.59),
                time_warp: Some(10.0),
                community: Some("auv2".into())
            }
        );
        assert!(check_moos_file(&f, ORIGIN, 10.0).is_empty());
        let errs = check_moos_file(
            &f,
            Origin {
                lat_deg: 46.451,
                lon_deg: 6.59,
            },
            1.0,
        );
        assert_eq!(errs.len(), 2, "{errs:?}");
        assert!(
            errs[0].starts_with("LatOrigin 46.45, LongOrigin 6.59 are 111.")
                && errs[0].contains("from the mission's [origin]"),
            "{}",
            errs[0]
        );
        assert_eq!(errs[1], "MOOSTimeWarp 10 differs from --warp 1: mission time would run at another rate than the community's");
        assert_eq!(
            read_moos_file("LatOrigin = north").unwrap_err(),
            "line 1: LatOrigin = north: not a number"
        );
    }

    #[test]
    fn a_node_report_names_each_vehicle_heard_where_it_said_it_was() {
        let st = StateMsg {
            src: "auv1".into(),
            seq: 3,
            t_fix_s: 40.0,
            e_m: 12.5,
            n_m: -3.0,
            heading_deg: 90.0,
            speed_mps: 1.5,
            frame_deg: 90.0,
            depth_m: Some(5.0),
            sd_m: None,
            range_m: None,
            range_sd_m: None,
        };
        let b = bridge(true, false);
        let mut p = Poster::new("shoal_bridge_auv2");
        let out = b.heard(std::slice::from_ref(&st), &mut p);
        assert_eq!(out.len(), 1);
        let m = &out[0];
        assert_eq!(
            (m.key.as_str(), m.time),
            ("NODE_REPORT", 40.0 + EPOCH * 10.0)
        );
        let r = m.text().unwrap();
        assert!(
            r.starts_with("NAME=auv1,X=12.50,Y=-3.00,LAT=46.44997"),
            "{r}"
        );
        assert!(
            r.ends_with(",SPD=1.50,HDG=90.0,DEP=5.0,TIME=17663904040.000,TYPE=UUV"),
            "{r}"
        );
        let surface = StateMsg {
            depth_m: None,
            ..st
        };
        assert!(node_report(&surface, ORIGIN, 0.0).ends_with("TYPE=KAYAK"));
    }
}
