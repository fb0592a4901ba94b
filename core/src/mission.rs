//! The mission file: schema, defaults (written once, here), parsing from a string and
//! validation of the whole file, every bad field reported with its path.

use std::collections::HashMap;
use std::fmt;

use crate::geometry::{deg_to_rad, Point};
use crate::toml_read::{join, value_f64, Errors, FieldError, Obj};

/// Defaults for every optional field. `shoal --example` prints them (see [`EXAMPLE`]).
pub mod defaults {
    pub const SEED: u64 = 1;
    pub const DT_S: f64 = 0.05;
    pub const CONTROL_PERIOD_S: f64 = 0.1;
    pub const SETTLE_S: f64 = 60.0;
    /// The paper's UWM2000 exchange period.
    pub const PERIOD_S: f64 = 20.0;
    /// Fresh water at 15 °C; the default sound speed comes from it (Marczak).
    pub const WATER_TEMP_C: f64 = 15.0;
    pub const MODEM_DELAY_S: f64 = 0.0;
    pub const RANGE_M: f64 = 1200.0;
    /// The paper's measured ~3 % loss, in bursts.
    pub const LOSS_RATE: f64 = 0.03;
    pub const MEAN_BURST: f64 = 3.0;
    pub const ARRIVAL_RADIUS_M: f64 = 5.0;
    pub const START_SPEED_MPS: f64 = 0.0;
    pub const LAW: &str = "paper";
    pub const LOOKAHEAD_M: f64 = 10.0;
    /// The paper's `chi = (3 / pi) atan(.)`.
    pub const SPEED_GAIN: f64 = 3.0 / std::f64::consts::PI;
    pub const KC: f64 = 15.0;
    pub const KA: f64 = 5.0;
    pub const PREDICTOR: &str = "dead-reckoning";
    pub const LEADER_TIMEOUT_S: f64 = 120.0;
    /// The UWM2000's payload rate (Table I of the paper).
    pub const BIT_RATE_BPS: f64 = 6600.0;
    /// Acquisition preamble before every frame (an assumption; LinkQuest does not publish it).
    pub const PREAMBLE_S: f64 = 0.1;
    pub const BIT_ERROR_RATE: f64 = 0.0;
    pub const MAC: &str = "tdma";
    pub const GUARD_S: f64 = 0.5;
    /// Frames whose time of fix is older than this are replays.
    pub const MAX_AGE_S: f64 = 60.0;
    /// Frames stamped further than this in the future are replays (clock skew allowance).
    pub const CLOCK_SKEW_S: f64 = 1.0;
    // Vehicle model (frontseat) defaults.
    pub const NOMOTO_T_S: f64 = 1.0;
    pub const NOMOTO_K_PER_S: f64 = 0.25;
    pub const RUDDER_MAX_DEG: f64 = 20.0;
    pub const SURGE_TAU_S: f64 = 5.0;
    pub const SPEED_MAX_MPS: f64 = 2.5;
    pub const HEADING_KP: f64 = 2.0;
    pub const HEADING_KI: f64 = 0.02;
    pub const HEADING_KD: f64 = 1.0;
}

/// A complete mission file with every default filled in, as `shoal --example` prints it.
pub const EXAMPLE: &str = include_str!("example.toml");

/// Sound speed in fresh water (m/s) at temperature `t_c` (°C), Marczak (1997).
pub fn marczak_sound_speed(t_c: f64) -> f64 {
    1.402385e3 + 5.038813 * t_c - 5.799136e-2 * t_c.powi(2) + 3.287156e-4 * t_c.powi(3)
        - 1.398845e-6 * t_c.powi(4)
        + 2.787860e-9 * t_c.powi(5)
}

#[derive(Debug, Clone, PartialEq)]
pub struct Mission {
    pub name: String,
    pub duration_s: f64,
    pub seed: u64,
    pub sim: SimConfig,
    pub metrics: MetricsConfig,
    pub channel: ChannelConfig,
    pub mac: MacConfig,
    pub link: LinkConfig,
    pub vehicles: Vec<Vehicle>,
}

// The limits the frame codec imposes, defined with its field widths in `wire`.
pub use crate::wire::{MAX_COORD_M, MAX_DURATION_S, MAX_SPEED_MPS, MAX_VEHICLES, TIME_RES_S};
/// Dynamics steps a run may take (bounds memory and time).
pub const MAX_STEPS: f64 = 1e8;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MacKind {
    /// Fixed slots per vehicle in a cycle of `channel.period_s`.
    Tdma,
    /// The paper's scheme: each follower, in its slot, asks its leader, who answers with its state.
    Poll,
}

impl MacKind {
    pub fn name(&self) -> &'static str {
        match self {
            MacKind::Tdma => "tdma",
            MacKind::Poll => "poll",
        }
    }
}

/// Medium access: who transmits when, in a cycle of `channel.period_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct MacConfig {
    pub kind: MacKind,
    /// Silence kept between the end of one slot's reception and the next slot.
    pub guard_s: f64,
}

/// The link layer's integrity and replay settings.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkConfig {
    /// The fleet key file, relative to the mission file's folder. `None`: no tags.
    pub key_file: Option<String>,
    pub max_age_s: f64,
    pub clock_skew_s: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub dt_s: f64,
    pub control_period_s: f64,
    /// Uniform water current (m/s east, m/s north).
    pub current: (f64, f64),
}

#[derive(Debug, Clone, PartialEq)]
pub struct MetricsConfig {
    pub settle_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChannelKind {
    Acoustic,
    /// Every control period, zero delay, no loss: the "no communication constraint" case.
    Ideal,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ChannelConfig {
    pub kind: ChannelKind,
    pub period_s: f64,
    pub water_temp_c: f64,
    pub sound_speed_mps: f64,
    pub modem_delay_s: f64,
    pub range_m: f64,
    pub loss_rate: f64,
    pub mean_burst: f64,
    pub bit_rate_bps: f64,
    pub preamble_s: f64,
    /// Probability that each bit of a received frame is flipped.
    pub bit_error_rate: f64,
    pub outages: Vec<Outage>,
}

impl ChannelConfig {
    /// Time on the water of a frame of `bytes` bytes.
    pub fn airtime_s(&self, bytes: usize) -> f64 {
        self.preamble_s + (8 * bytes) as f64 / self.bit_rate_bps
    }
}

/// Every transmission that starts inside `[from_s, to_s)` is lost: on one directed
/// link if `link` is set (`"src->dst"`), else on all.
#[derive(Debug, Clone, PartialEq)]
pub struct Outage {
    pub from_s: f64,
    pub to_s: f64,
    /// `(src, dst)` vehicle indices.
    pub link: Option<(usize, usize)>,
}

impl Outage {
    pub fn covers(&self, t_s: f64, src: usize, dst: usize) -> bool {
        t_s >= self.from_s && t_s < self.to_s && self.link.is_none_or(|l| l == (src, dst))
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Start {
    pub pos: Point,
    /// Compass radians.
    pub heading: f64,
    pub speed_mps: f64,
}

/// The frontseat: the vehicle's dynamics and its heading/speed autopilot.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleModel {
    pub nomoto_t_s: f64,
    pub nomoto_k_per_s: f64,
    pub rudder_max_deg: f64,
    pub surge_tau_s: f64,
    pub speed_max_mps: f64,
    pub heading_kp: f64,
    pub heading_ki: f64,
    pub heading_kd: f64,
}

impl Default for VehicleModel {
    fn default() -> Self {
        use defaults::*;
        Self {
            nomoto_t_s: NOMOTO_T_S,
            nomoto_k_per_s: NOMOTO_K_PER_S,
            rudder_max_deg: RUDDER_MAX_DEG,
            surge_tau_s: SURGE_TAU_S,
            speed_max_mps: SPEED_MAX_MPS,
            heading_kp: HEADING_KP,
            heading_ki: HEADING_KI,
            heading_kd: HEADING_KD,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    pub id: String,
    pub start: Start,
    pub model: VehicleModel,
    pub role: Role,
    /// Medium-access slot offset within each period (default: spread evenly).
    pub slot_offset_s: Option<f64>,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Role {
    Leader(LeaderSpec),
    Follower(FollowerSpec),
}

#[derive(Debug, Clone, PartialEq)]
pub struct LeaderSpec {
    pub speed_mps: f64,
    pub waypoints: Vec<Point>,
    pub arrival_radius_m: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct FollowerSpec {
    pub leader: String,
    /// Index of the leader in `Mission::vehicles`.
    pub leader_index: usize,
    /// The paper's D: x ahead, y to starboard, metres.
    pub offset: (f64, f64),
    pub guidance: Guidance,
    pub predictor: PredictorKind,
    pub leader_timeout_s: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Guidance {
    /// Eq. 6-7: constant lookahead.
    Paper { lookahead_m: f64, speed_gain: f64 },
    /// Section IV.C: lookahead `kc + ka * sgn(|ex| - |ey|)`.
    PaperImproved { kc: f64, ka: f64, speed_gain: f64 },
}

impl Guidance {
    pub fn name(&self) -> &'static str {
        match self {
            Guidance::Paper { .. } => "paper",
            Guidance::PaperImproved { .. } => "paper-improved",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PredictorKind {
    Hold,
    DeadReckoning,
    /// shoal's own: advance the leader along its waypoint plan (every vehicle reads the
    /// same mission file), so a follower anticipates its leader's turns between fixes.
    /// Only for a follower of a top leader.
    Plan,
}

impl PredictorKind {
    pub fn name(&self) -> &'static str {
        match self {
            PredictorKind::Hold => "hold",
            PredictorKind::DeadReckoning => "dead-reckoning",
            PredictorKind::Plan => "plan",
        }
    }
}

/// Every problem found in a mission file.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct MissionError {
    pub errors: Vec<FieldError>,
}

impl fmt::Display for MissionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.errors.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl MissionError {
    /// The message with every line prefixed by the file name, as the CLI prints it.
    pub fn with_file(&self, file: &str) -> String {
        self.errors
            .iter()
            .map(|e| format!("{file}: {e}"))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

fn valid_id(id: &str) -> bool {
    !id.is_empty()
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

impl Mission {
    /// Parses and validates a mission from TOML text.
    pub fn parse(text: &str) -> Result<Mission, MissionError> {
        let table: toml::Table = toml::from_str(text).map_err(|e| MissionError {
            errors: vec![FieldError {
                path: String::new(),
                message: format!("not valid TOML: {}", e.to_string().trim()),
            }],
        })?;
        let mut errs = Errors::default();
        let m = read_mission(&Obj::new("", &table), &mut errs);
        match m {
            Some(m) if errs.0.is_empty() => Ok(m),
            _ => Err(MissionError { errors: errs.0 }),
        }
    }

    pub fn vehicle_index(&self, id: &str) -> Option<usize> {
        self.vehicles.iter().position(|v| v.id == id)
    }

    /// The index of the top leader of vehicle `i` (itself for a leader).
    pub fn top_leader(&self, mut i: usize) -> usize {
        // Validation guarantees the chain ends at a leader without cycles.
        while let Role::Follower(f) = &self.vehicles[i].role {
            i = f.leader_index;
        }
        i
    }

    /// The mission speed of the top leader of vehicle `i`.
    pub fn top_leader_speed(&self, i: usize) -> f64 {
        match &self.vehicles[self.top_leader(i)].role {
            Role::Leader(l) => l.speed_mps,
            Role::Follower(_) => unreachable!("top_leader returns a leader"),
        }
    }

    /// Dynamics steps per control period.
    pub fn steps_per_control(&self) -> u64 {
        (self.sim.control_period_s / self.sim.dt_s).round() as u64
    }

    /// Control ticks in the mission: it covers `[0, duration_s)`, sampled at ticks `0..this`.
    pub fn control_ticks(&self) -> u64 {
        (self.duration_s / self.sim.control_period_s + 1e-9).floor() as u64
    }

    /// The broadcast period in whole control ticks (rounded down, at least 1).
    pub fn period_ticks(&self) -> u64 {
        ((self.channel.period_s / self.sim.control_period_s + 1e-9).floor() as u64).max(1)
    }

    /// Mission time of control tick `k`, computed from the integer count so it never drifts.
    pub fn tick_time(&self, k: u64) -> f64 {
        k as f64 * self.sim.control_period_s
    }

    pub fn is_leader(&self, i: usize) -> bool {
        matches!(self.vehicles[i].role, Role::Leader(_))
    }
}

fn positive(path: String, v: Option<f64>, errs: &mut Errors) -> Option<f64> {
    match v {
        Some(x) if x > 0.0 => Some(x),
        Some(x) => {
            errs.push(path, format!("must be positive, found {x}"));
            None
        }
        None => None,
    }
}

fn non_negative(path: String, v: Option<f64>, errs: &mut Errors) -> Option<f64> {
    match v {
        Some(x) if x >= 0.0 => Some(x),
        Some(x) => {
            errs.push(path, format!("must be zero or more, found {x}"));
            None
        }
        None => None,
    }
}

fn read_mission(o: &Obj, errs: &mut Errors) -> Option<Mission> {
    o.allow_only(
        &[
            "name",
            "duration_s",
            "seed",
            "sim",
            "metrics",
            "channel",
            "mac",
            "link",
            "vehicle",
        ],
        errs,
    );
    let name = o.req_str("name", errs).map(str::to_string);
    if let Some(n) = &name {
        let ok = n
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c));
        if n.is_empty() || n.len() > 100 || !ok || n == "." || n == ".." {
            errs.push(
                "name",
                format!("\"{n}\" must be 1 to 100 letters, digits, '_', '-' or '.' (it names the run folder)"),
            );
        }
    }
    let duration_s = positive("duration_s".into(), o.req_f64("duration_s", errs), errs);
    let seed = o.u64("seed", errs).unwrap_or(defaults::SEED);
    let sim = read_sim(o, errs);
    let metrics = read_metrics(o, errs);
    if let Some(d) = duration_s {
        if d > MAX_DURATION_S {
            errs.push(
                "duration_s",
                format!("at most {MAX_DURATION_S} s (the frame codec's time of fix), found {d}"),
            );
        }
    }
    let (mut channel, outage_links) = match read_channel(o, errs) {
        Some((c, l)) => (Some(c), l),
        None => (None, Vec::new()),
    };
    let mac = read_mac(o, errs);
    let link = read_link(o, errs);
    if let (Some(d), Some(sim)) = (duration_s, &sim) {
        let cp = sim.control_period_s;
        if cp < TIME_RES_S - 1e-12 {
            errs.push(
                "sim.control_period_s",
                format!("at least {TIME_RES_S} s (the frame codec's time resolution), found {cp}"),
            );
        } else if cp > d {
            errs.push(
                "sim.control_period_s",
                format!("must not exceed duration_s ({d}), found {cp}"),
            );
        } else if d / sim.dt_s > MAX_STEPS {
            errs.push(
                "sim.dt_s",
                format!(
                    "duration_s / dt_s is {:.0} steps; at most {MAX_STEPS:.0}",
                    d / sim.dt_s
                ),
            );
        }
        if let Some(mt) = &metrics {
            if mt.settle_s >= d {
                errs.push(
                    "metrics.settle_s",
                    format!(
                        "must be less than duration_s ({d}), found {}: no sample would count",
                        mt.settle_s
                    ),
                );
            }
        }
        if let Some(c) = &channel {
            if c.kind == ChannelKind::Acoustic {
                let ratio = c.period_s / cp;
                if (ratio - ratio.round()).abs() > 1e-6 || ratio < 1.0 - 1e-9 {
                    errs.push(
                        "channel.period_s",
                        format!(
                            "must be a whole multiple of sim.control_period_s ({cp}), found {}",
                            c.period_s
                        ),
                    );
                }
            }
        }
    }

    if !o.has("vehicle") {
        errs.push("vehicle", "missing (expected at least one [[vehicle]])");
    }
    let vobjs = o.tables("vehicle", errs);
    if o.has("vehicle") && vobjs.is_empty() && errs.0.is_empty() {
        errs.push("vehicle", "expected at least one [[vehicle]]");
    }
    if vobjs.len() > MAX_VEHICLES {
        errs.push(
            "vehicle",
            format!(
                "at most {MAX_VEHICLES} vehicles (5-bit source ids on the wire), found {}",
                vobjs.len()
            ),
        );
    }
    let mut vehicles = Vec::new();
    let mut raw_leaders: Vec<Option<String>> = Vec::new();
    let mut ok_vehicles = true;
    for v in &vobjs {
        let (veh, leader) = read_vehicle(v, errs);
        raw_leaders.push(leader);
        match veh {
            Some(veh) => vehicles.push(veh),
            None => ok_vehicles = false,
        }
    }

    // Cross-vehicle checks: ids unique, leaders exist, no cycles.
    let mut seen: HashMap<&str, usize> = HashMap::new();
    for (i, v) in vobjs.iter().enumerate() {
        if let Some(id) = v.table.get("id").and_then(|x| x.as_str()) {
            if let Some(first) = seen.insert(id, i) {
                errs.push(
                    v.at("id"),
                    format!("duplicate id \"{id}\" (also vehicle[{first}])"),
                );
            }
        }
    }
    let ids: Vec<Option<&str>> = vobjs
        .iter()
        .map(|v| v.table.get("id").and_then(|x| x.as_str()))
        .collect();
    let mut leader_of: Vec<Option<usize>> = vec![None; vobjs.len()];
    for (i, l) in raw_leaders.iter().enumerate() {
        if let Some(l) = l {
            match ids.iter().position(|id| *id == Some(l.as_str())) {
                Some(j) if j == i => {
                    errs.push(vobjs[i].at("leader"), "a vehicle cannot lead itself")
                }
                Some(j) => leader_of[i] = Some(j),
                None => errs.push(vobjs[i].at("leader"), format!("no vehicle \"{l}\"")),
            }
        }
    }
    for start in 0..vobjs.len() {
        let mut seen = vec![false; vobjs.len()];
        let mut i = start;
        while let Some(j) = leader_of[i] {
            if seen[i] {
                // Report the cycle once, at its lowest index.
                let mut cyc = vec![i];
                let mut k = leader_of[i].unwrap();
                while k != i {
                    cyc.push(k);
                    k = leader_of[k].unwrap();
                }
                if cyc.iter().min() == Some(&start) {
                    let names: Vec<String> = cyc
                        .iter()
                        .map(|&k| ids[k].unwrap_or("?").to_string())
                        .collect();
                    errs.push(
                        vobjs[start].at("leader"),
                        format!("leader cycle: {} -> {}", names.join(" -> "), names[0]),
                    );
                }
                break;
            }
            seen[i] = true;
            i = j;
        }
    }

    // The plan predictor follows a waypoint plan: only a top leader has one.
    for (i, v) in vobjs.iter().enumerate() {
        if v.table.get("predictor").and_then(|p| p.as_str()) == Some("plan") {
            if let Some(j) = leader_of[i] {
                if leader_of[j].is_some() {
                    errs.push(
                        v.at("predictor"),
                        format!(
                            "\"plan\" follows a leader's waypoint plan, and {} is a follower; use \"dead-reckoning\"",
                            ids[j].unwrap_or("?")
                        ),
                    );
                }
            }
        }
    }
    // Outages on one link name two vehicles.
    if let Some(c) = channel.as_mut() {
        let find = |id: &str| ids.iter().position(|x| *x == Some(id));
        for (oi, src, dst) in &outage_links {
            let path = format!("channel.outage[{oi}].link");
            match (find(src), find(dst)) {
                (Some(a), Some(b)) if a != b => c.outages[*oi].link = Some((a, b)),
                (Some(_), Some(_)) => errs.push(path, "a link joins two different vehicles"),
                (a, _) => errs.push(
                    path,
                    format!("no vehicle \"{}\"", if a.is_none() { src } else { dst }),
                ),
            }
        }
        for v in &vobjs {
            if let Some(off) = v.table.get("slot_offset_s").and_then(value_f64) {
                if !(0.0..c.period_s).contains(&off) {
                    errs.push(
                        v.at("slot_offset_s"),
                        format!(
                            "expected 0 <= slot_offset_s < channel.period_s ({}), found {off}",
                            c.period_s
                        ),
                    );
                }
            }
        }
    }
    if let Some(mac) = &mac {
        if mac.kind == MacKind::Poll {
            for (i, v) in vobjs.iter().enumerate() {
                if v.has("slot_offset_s")
                    && raw_leaders[i].is_none()
                    && v.table.get("role").and_then(|r| r.as_str()) == Some("leader")
                {
                    errs.push(
                        v.at("slot_offset_s"),
                        "with mac.kind = \"poll\" a leader has no slot: it answers when asked",
                    );
                }
            }
        }
    }
    if !errs.0.is_empty() || !ok_vehicles {
        return None;
    }
    for (i, v) in vehicles.iter_mut().enumerate() {
        if let Role::Follower(f) = &mut v.role {
            f.leader_index = leader_of[i].expect("checked above");
        }
    }
    Some(Mission {
        name: name?,
        duration_s: duration_s?,
        seed,
        sim: sim?,
        metrics: metrics?,
        channel: channel?,
        mac: mac?,
        link: link?,
        vehicles,
    })
}

fn read_mac(o: &Obj, errs: &mut Errors) -> Option<MacConfig> {
    let empty = toml::Table::new();
    let m = match o.table("mac", errs) {
        Some(m) => m,
        None if o.has("mac") => return None,
        None => Obj::new("mac", &empty),
    };
    m.allow_only(&["kind", "guard_s"], errs);
    let kind = match m.str("kind", errs).unwrap_or(defaults::MAC) {
        "tdma" => Some(MacKind::Tdma),
        "poll" => Some(MacKind::Poll),
        other => {
            errs.push(
                m.at("kind"),
                format!("unknown medium access \"{other}\" (expected \"tdma\" or \"poll\")"),
            );
            None
        }
    };
    let guard = non_negative(
        m.at("guard_s"),
        m.f64("guard_s", errs).or(Some(defaults::GUARD_S)),
        errs,
    );
    Some(MacConfig {
        kind: kind?,
        guard_s: guard?,
    })
}

fn read_link(o: &Obj, errs: &mut Errors) -> Option<LinkConfig> {
    let empty = toml::Table::new();
    let l = match o.table("link", errs) {
        Some(l) => l,
        None if o.has("link") => return None,
        None => Obj::new("link", &empty),
    };
    l.allow_only(&["key_file", "max_age_s", "clock_skew_s"], errs);
    let key_file = l.str("key_file", errs).map(str::to_string);
    if key_file.as_deref() == Some("") {
        errs.push(
            l.at("key_file"),
            "expected a file name, found an empty string",
        );
    }
    let max_age = positive(
        l.at("max_age_s"),
        l.f64("max_age_s", errs).or(Some(defaults::MAX_AGE_S)),
        errs,
    );
    let skew = non_negative(
        l.at("clock_skew_s"),
        l.f64("clock_skew_s", errs).or(Some(defaults::CLOCK_SKEW_S)),
        errs,
    );
    Some(LinkConfig {
        key_file,
        max_age_s: max_age?,
        clock_skew_s: skew?,
    })
}

fn read_sim(o: &Obj, errs: &mut Errors) -> Option<SimConfig> {
    let Some(s) = o.table("sim", errs) else {
        if o.has("sim") {
            return None;
        }
        return Some(SimConfig {
            dt_s: defaults::DT_S,
            control_period_s: defaults::CONTROL_PERIOD_S,
            current: (0.0, 0.0),
        });
    };
    s.allow_only(&["dt_s", "control_period_s", "current"], errs);
    let dt = positive(
        s.at("dt_s"),
        s.f64("dt_s", errs).or(Some(defaults::DT_S)),
        errs,
    );
    let cp = positive(
        s.at("control_period_s"),
        s.f64("control_period_s", errs)
            .or(Some(defaults::CONTROL_PERIOD_S)),
        errs,
    );
    if let (Some(dt), Some(cp)) = (dt, cp) {
        let ratio = cp / dt;
        if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-6 {
            errs.push(
                s.at("control_period_s"),
                format!("must be a whole multiple of sim.dt_s ({dt}), found {cp}"),
            );
        }
    }
    let current = match s.table("current", errs) {
        Some(c) => {
            c.allow_only(&["e", "n"], errs);
            (
                c.f64("e", errs).unwrap_or(0.0),
                c.f64("n", errs).unwrap_or(0.0),
            )
        }
        None => (0.0, 0.0),
    };
    Some(SimConfig {
        dt_s: dt?,
        control_period_s: cp?,
        current,
    })
}

fn read_metrics(o: &Obj, errs: &mut Errors) -> Option<MetricsConfig> {
    let Some(m) = o.table("metrics", errs) else {
        return (!o.has("metrics")).then_some(MetricsConfig {
            settle_s: defaults::SETTLE_S,
        });
    };
    m.allow_only(&["settle_s"], errs);
    let settle = non_negative(
        m.at("settle_s"),
        m.f64("settle_s", errs).or(Some(defaults::SETTLE_S)),
        errs,
    );
    Some(MetricsConfig { settle_s: settle? })
}

/// The channel, and the outages restricted to one link as `(outage index, src, dst)`.
type OutageLinks = Vec<(usize, String, String)>;

fn read_channel(o: &Obj, errs: &mut Errors) -> Option<(ChannelConfig, OutageLinks)> {
    let empty = toml::Table::new();
    let c = match o.table("channel", errs) {
        Some(c) => c,
        None if o.has("channel") => return None,
        None => Obj::new("channel", &empty),
    };
    let before = errs.0.len();
    c.allow_only(
        &[
            "kind",
            "period_s",
            "water_temp_c",
            "sound_speed_mps",
            "modem_delay_s",
            "range_m",
            "loss_rate",
            "mean_burst",
            "bit_rate_bps",
            "preamble_s",
            "bit_error_rate",
            "outage",
        ],
        errs,
    );
    let kind = match c.str("kind", errs).unwrap_or("acoustic") {
        "acoustic" => Some(ChannelKind::Acoustic),
        "ideal" => Some(ChannelKind::Ideal),
        other => {
            errs.push(
                c.at("kind"),
                format!("unknown channel kind \"{other}\" (expected \"acoustic\" or \"ideal\")"),
            );
            None
        }
    };
    let period = positive(
        c.at("period_s"),
        c.f64("period_s", errs).or(Some(defaults::PERIOD_S)),
        errs,
    );
    let temp = c
        .f64("water_temp_c", errs)
        .unwrap_or(defaults::WATER_TEMP_C);
    // The range matters only where the sound speed comes from the temperature.
    if !c.has("sound_speed_mps") && !(0.0..=40.0).contains(&temp) {
        errs.push(
            c.at("water_temp_c"),
            format!("expected 0 to 40 °C (Marczak's range), found {temp}"),
        );
    }
    let sound = positive(
        c.at("sound_speed_mps"),
        c.f64("sound_speed_mps", errs)
            .or(Some(marczak_sound_speed(temp))),
        errs,
    );
    let modem_delay = non_negative(
        c.at("modem_delay_s"),
        c.f64("modem_delay_s", errs)
            .or(Some(defaults::MODEM_DELAY_S)),
        errs,
    );
    let range = positive(
        c.at("range_m"),
        c.f64("range_m", errs).or(Some(defaults::RANGE_M)),
        errs,
    );
    let loss = c.f64("loss_rate", errs).unwrap_or(defaults::LOSS_RATE);
    let burst = c.f64("mean_burst", errs).unwrap_or(defaults::MEAN_BURST);
    let mut loss_ok = true;
    if !(0.0..1.0).contains(&loss) {
        errs.push(
            c.at("loss_rate"),
            format!("expected 0 <= loss_rate < 1, found {loss}"),
        );
        loss_ok = false;
    }
    if burst < 1.0 {
        errs.push(
            c.at("mean_burst"),
            format!("expected at least 1 frame, found {burst}"),
        );
        loss_ok = false;
    }
    // Gilbert-Elliott with a lossy bad state: mean loss p/(p+r), mean burst 1/r, so the
    // good->bad probability p = r L / (1 - L) must not exceed 1.
    if loss_ok && loss > 0.0 {
        let p = loss / ((1.0 - loss) * burst);
        if p > 1.0 {
            errs.push(
                c.at("mean_burst"),
                format!(
                    "loss_rate {loss} needs bursts of at least {:.3} frames on average \
                     (mean burst B and loss L need L / (1 - L) <= B), found {burst}",
                    loss / (1.0 - loss)
                ),
            );
        }
    }
    let bit_rate = positive(
        c.at("bit_rate_bps"),
        c.f64("bit_rate_bps", errs).or(Some(defaults::BIT_RATE_BPS)),
        errs,
    );
    let preamble = non_negative(
        c.at("preamble_s"),
        c.f64("preamble_s", errs).or(Some(defaults::PREAMBLE_S)),
        errs,
    );
    let ber = c
        .f64("bit_error_rate", errs)
        .unwrap_or(defaults::BIT_ERROR_RATE);
    if !(0.0..=0.5).contains(&ber) {
        errs.push(
            c.at("bit_error_rate"),
            format!("expected 0 to 0.5, found {ber}"),
        );
    }
    let mut outages = Vec::new();
    let mut outage_links = Vec::new();
    for (oi, t) in c.tables("outage", errs).into_iter().enumerate() {
        t.allow_only(&["from_s", "to_s", "link"], errs);
        if let Some(l) = t.str("link", errs) {
            match l.split_once("->") {
                Some((a, b)) if !a.trim().is_empty() && !b.trim().is_empty() => {
                    outage_links.push((oi, a.trim().to_string(), b.trim().to_string()))
                }
                _ => errs.push(
                    t.at("link"),
                    format!("expected \"src->dst\", found \"{l}\""),
                ),
            }
        }
        let from = non_negative(t.at("from_s"), t.req_f64("from_s", errs), errs);
        let to = t.req_f64("to_s", errs);
        if let (Some(from), Some(to)) = (from, to) {
            if to <= from {
                errs.push(
                    t.at("to_s"),
                    format!("must be after from_s ({from}), found {to}"),
                );
            } else {
                outages.push(Outage {
                    from_s: from,
                    to_s: to,
                    link: None,
                });
            }
        }
    }
    if errs.0.len() > before {
        return None;
    }
    Some((
        ChannelConfig {
            kind: kind?,
            period_s: period?,
            water_temp_c: temp,
            sound_speed_mps: sound?,
            modem_delay_s: modem_delay?,
            range_m: range?,
            loss_rate: loss,
            mean_burst: burst,
            bit_rate_bps: bit_rate?,
            preamble_s: preamble?,
            bit_error_rate: ber,
            outages,
        },
        outage_links,
    ))
}

fn read_point(v: &toml::Value, path: &str, errs: &mut Errors) -> Option<Point> {
    match v.as_array().map(|a| a.as_slice()) {
        Some([e, n]) => match (value_f64(e), value_f64(n)) {
            (Some(e), Some(n)) if e.is_finite() && n.is_finite() => Some(Point::new(e, n)),
            _ => {
                errs.push(path, "expected [east, north] as two numbers");
                None
            }
        },
        _ => {
            errs.push(path, "expected [east, north] as two numbers");
            None
        }
    }
}

/// Reads one vehicle; also returns its raw `leader` field for the cross-vehicle checks.
fn read_vehicle(v: &Obj, errs: &mut Errors) -> (Option<Vehicle>, Option<String>) {
    let before = errs.0.len();
    let id = v.req_str("id", errs).map(str::to_string);
    if let Some(id) = &id {
        if !valid_id(id) {
            errs.push(
                v.at("id"),
                format!("\"{id}\" must be letters, digits, '_' or '-'"),
            );
        }
    }
    let role = v.req_str("role", errs);
    let common = ["id", "role", "start", "model", "slot_offset_s"];
    let leader_keys = ["speed_mps", "waypoints", "arrival_radius_m"];
    let follower_keys = [
        "leader",
        "offset",
        "guidance",
        "predictor",
        "leader_timeout_s",
    ];
    let allowed: Vec<&str> = match role {
        Some("leader") => common.iter().chain(leader_keys.iter()).copied().collect(),
        Some("follower") => common.iter().chain(follower_keys.iter()).copied().collect(),
        _ => common
            .iter()
            .chain(leader_keys.iter())
            .chain(follower_keys.iter())
            .copied()
            .collect(),
    };
    for key in v.table.keys() {
        if !allowed.contains(&key.as_str()) {
            let msg = match role {
                Some("leader") if follower_keys.contains(&key.as_str()) => {
                    "only a follower has this field (this vehicle's role is \"leader\")".into()
                }
                Some("follower") if leader_keys.contains(&key.as_str()) => {
                    "only a leader has this field (this vehicle's role is \"follower\")".into()
                }
                _ => format!("unknown key (expected one of: {})", allowed.join(", ")),
            };
            errs.push(v.at(key), msg);
        }
    }

    let start = v.req_table("start", errs).and_then(|s| {
        s.allow_only(&["e", "n", "heading_deg", "speed_mps"], errs);
        let e = s.req_f64("e", errs);
        let n = s.req_f64("n", errs);
        let h = s.req_f64("heading_deg", errs);
        let sp = non_negative(
            s.at("speed_mps"),
            s.f64("speed_mps", errs).or(Some(defaults::START_SPEED_MPS)),
            errs,
        );
        Some(Start {
            pos: Point::new(e?, n?),
            heading: deg_to_rad(h?),
            speed_mps: sp?,
        })
    });
    if let Some(s) = &start {
        if s.pos.e.abs() > MAX_COORD_M || s.pos.n.abs() > MAX_COORD_M {
            errs.push(
                v.at("start"),
                format!("within {MAX_COORD_M} m of the origin (the frame codec's range)"),
            );
        }
    }
    let model = read_model(v, errs);
    let slot_offset_s = v.f64("slot_offset_s", errs);

    let mut raw_leader = None;
    let role = match role {
        Some("leader") => {
            let speed = positive(v.at("speed_mps"), v.req_f64("speed_mps", errs), errs);
            let radius = positive(
                v.at("arrival_radius_m"),
                v.f64("arrival_radius_m", errs)
                    .or(Some(defaults::ARRIVAL_RADIUS_M)),
                errs,
            );
            let mut wps = Vec::new();
            if !v.has("waypoints") {
                errs.push(
                    v.at("waypoints"),
                    "missing: a leader needs at least one waypoint",
                );
            } else if let Some(a) = v.array("waypoints", errs) {
                if a.is_empty() {
                    errs.push(v.at("waypoints"), "a leader needs at least one waypoint");
                }
                for (i, p) in a.iter().enumerate() {
                    let path = format!("{}[{i}]", v.at("waypoints"));
                    if let Some(p) = read_point(p, &path, errs) {
                        if p.e.abs() > MAX_COORD_M || p.n.abs() > MAX_COORD_M {
                            errs.push(
                                path,
                                format!("within {MAX_COORD_M} m of the origin (the frame codec's range)"),
                            );
                        }
                        wps.push(p);
                    }
                }
            }
            if let (Some(speed), Some(m)) = (speed, &model) {
                if speed > m.speed_max_mps {
                    errs.push(
                        v.at("speed_mps"),
                        format!(
                            "{speed} m/s is above the vehicle's top speed model.speed_max_mps ({})",
                            m.speed_max_mps
                        ),
                    );
                }
            }
            Some(Role::Leader(LeaderSpec {
                speed_mps: speed.unwrap_or(0.0),
                waypoints: wps,
                arrival_radius_m: radius.unwrap_or(0.0),
            }))
        }
        Some("follower") => {
            raw_leader = if v.has("leader") {
                v.str("leader", errs).map(str::to_string)
            } else {
                errs.push(v.at("leader"), "missing: a follower needs a leader");
                None
            };
            let offset = v.req_table("offset", errs).and_then(|o| {
                o.allow_only(&["x", "y"], errs);
                Some((o.req_f64("x", errs)?, o.req_f64("y", errs)?))
            });
            let guidance = read_guidance(v, errs);
            let predictor = match v.str("predictor", errs).unwrap_or(defaults::PREDICTOR) {
                "hold" => Some(PredictorKind::Hold),
                "dead-reckoning" => Some(PredictorKind::DeadReckoning),
                "plan" => Some(PredictorKind::Plan),
                other => {
                    errs.push(
                        v.at("predictor"),
                        format!(
                            "unknown predictor \"{other}\" (expected \"hold\", \"dead-reckoning\" or \"plan\")"
                        ),
                    );
                    None
                }
            };
            let timeout = positive(
                v.at("leader_timeout_s"),
                v.f64("leader_timeout_s", errs)
                    .or(Some(defaults::LEADER_TIMEOUT_S)),
                errs,
            );
            Some(Role::Follower(FollowerSpec {
                leader: raw_leader.clone().unwrap_or_default(),
                leader_index: usize::MAX,
                offset: offset.unwrap_or_default(),
                guidance: guidance.unwrap_or(Guidance::Paper {
                    lookahead_m: 1.0,
                    speed_gain: 0.0,
                }),
                predictor: predictor.unwrap_or(PredictorKind::Hold),
                leader_timeout_s: timeout.unwrap_or(1.0),
            }))
        }
        Some(other) => {
            errs.push(
                v.at("role"),
                format!("unknown role \"{other}\" (expected \"leader\" or \"follower\")"),
            );
            None
        }
        None => None,
    };
    if errs.0.len() > before {
        return (None, raw_leader);
    }
    (
        Some(Vehicle {
            id: id.unwrap_or_default(),
            start: start.expect("no errors"),
            model: model.expect("no errors"),
            role: role.expect("no errors"),
            slot_offset_s,
        }),
        raw_leader,
    )
}

fn read_guidance(v: &Obj, errs: &mut Errors) -> Option<Guidance> {
    let empty = toml::Table::new();
    let g = match v.table("guidance", errs) {
        Some(g) => g,
        None if v.has("guidance") => return None,
        None => Obj::new(join(&v.path, "guidance"), &empty),
    };
    let law = g.str("law", errs).unwrap_or(defaults::LAW);
    let gain = non_negative(
        g.at("speed_gain"),
        g.f64("speed_gain", errs).or(Some(defaults::SPEED_GAIN)),
        errs,
    );
    match law {
        "paper" => {
            g.allow_only(&["law", "lookahead_m", "speed_gain"], errs);
            let la = positive(
                g.at("lookahead_m"),
                g.f64("lookahead_m", errs).or(Some(defaults::LOOKAHEAD_M)),
                errs,
            );
            Some(Guidance::Paper {
                lookahead_m: la?,
                speed_gain: gain?,
            })
        }
        "paper-improved" => {
            g.allow_only(&["law", "kc", "ka", "speed_gain"], errs);
            let kc = g.f64("kc", errs).unwrap_or(defaults::KC);
            let ka = non_negative(g.at("ka"), g.f64("ka", errs).or(Some(defaults::KA)), errs);
            if let Some(ka) = ka {
                if kc - ka <= 0.0 {
                    errs.push(
                        g.at("kc"),
                        format!("kc - ka must be positive (the lookahead kc - ka is used when |ex| < |ey|), found kc = {kc}, ka = {ka}"),
                    );
                    return None;
                }
            }
            Some(Guidance::PaperImproved {
                kc,
                ka: ka?,
                speed_gain: gain?,
            })
        }
        other => {
            errs.push(
                g.at("law"),
                format!("unknown law \"{other}\" (expected \"paper\" or \"paper-improved\")"),
            );
            None
        }
    }
}

fn read_model(v: &Obj, errs: &mut Errors) -> Option<VehicleModel> {
    let d = VehicleModel::default();
    let Some(m) = v.table("model", errs) else {
        return (!v.has("model")).then_some(d);
    };
    m.allow_only(
        &[
            "nomoto_t_s",
            "nomoto_k_per_s",
            "rudder_max_deg",
            "surge_tau_s",
            "speed_max_mps",
            "heading_kp",
            "heading_ki",
            "heading_kd",
        ],
        errs,
    );
    let pos = |key: &str, dv: f64, errs: &mut Errors| {
        positive(m.at(key), m.f64(key, errs).or(Some(dv)), errs)
    };
    let nn = |key: &str, dv: f64, errs: &mut Errors| {
        non_negative(m.at(key), m.f64(key, errs).or(Some(dv)), errs)
    };
    Some(VehicleModel {
        nomoto_t_s: pos("nomoto_t_s", d.nomoto_t_s, errs)?,
        nomoto_k_per_s: pos("nomoto_k_per_s", d.nomoto_k_per_s, errs)?,
        rudder_max_deg: pos("rudder_max_deg", d.rudder_max_deg, errs)?,
        surge_tau_s: pos("surge_tau_s", d.surge_tau_s, errs)?,
        speed_max_mps: match pos("speed_max_mps", d.speed_max_mps, errs)? {
            v if v > MAX_SPEED_MPS => {
                errs.push(
                    m.at("speed_max_mps"),
                    format!(
                        "at most {MAX_SPEED_MPS} m/s (the frame codec's speed field), found {v}"
                    ),
                );
                return None;
            }
            v => v,
        },
        heading_kp: pos("heading_kp", d.heading_kp, errs)?,
        heading_ki: nn("heading_ki", d.heading_ki, errs)?,
        heading_kd: nn("heading_kd", d.heading_kd, errs)?,
    })
}
