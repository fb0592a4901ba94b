//! The mission's types: what a parsed, validated mission file is. Every field here is
//! read in `parse.rs`, defaulted in `defaults.rs` and checked against other fields in
//! `validate.rs`; the enums' names in files are their `NAMES` tables, nowhere else.

use crate::geometry::Point;

/// The names an enum has in mission files. Parsing, `name()`, the error listing the
/// choices and the test that the example shows every choice all read this one table,
/// so a new variant is named in exactly one place.
#[derive(Debug)]
pub struct NameTable<T: 'static> {
    /// What the field is called in error messages ("unknown {what} ...").
    pub what: &'static str,
    pub names: &'static [(&'static str, T)],
}

impl<T: Copy + PartialEq> NameTable<T> {
    pub fn name(&self, v: T) -> &'static str {
        self.names
            .iter()
            .find(|(_, x)| *x == v)
            .map(|(n, _)| *n)
            .expect("every variant is in its name table")
    }

    pub fn parse(&self, name: &str) -> Option<T> {
        self.names.iter().find(|(n, _)| *n == name).map(|(_, v)| *v)
    }

    /// `"a"`, `"a" or "b"`, `"a", "b" or "c"`.
    pub fn choices(&self) -> String {
        let quoted: Vec<String> = self.names.iter().map(|(n, _)| format!("\"{n}\"")).collect();
        match quoted.split_last() {
            Some((last, [])) => last.clone(),
            Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
            None => String::new(),
        }
    }

    /// The error for a name not in the table.
    pub fn unknown(&self, found: &str) -> String {
        format!(
            "unknown {} \"{found}\" (expected {})",
            self.what,
            self.choices()
        )
    }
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
    pub safety: SafetyConfig,
    pub clock: ClockConfig,
    pub vehicles: Vec<Vehicle>,
    /// `[origin]`: where `(0, 0)` is on the globe, when the mission says.
    pub origin: Option<crate::geodesy::Origin>,
}

/// What a vehicle does when the formation cannot be kept (`on_lost`, `on_end`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafetyAction {
    /// Loiter around where it is (the frontseat keeps it there by itself).
    Hold,
    /// Zero thrust: at sea the vehicle surfaces.
    Stop,
    /// Keep steering by its estimate (`on_lost` only).
    Continue,
}

impl SafetyAction {
    pub const NAMES: NameTable<SafetyAction> = NameTable {
        what: "safety action",
        names: &[
            ("hold", SafetyAction::Hold),
            ("stop", SafetyAction::Stop),
            ("continue", SafetyAction::Continue),
        ],
    };

    pub fn name(self) -> &'static str {
        Self::NAMES.name(self)
    }
}

/// A scheduled abort (for tests and drills): the modem of vehicle `from` sends it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Abort {
    pub at_s: f64,
    pub from: usize,
}

/// `[safety]`: the envelope every vehicle keeps.
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyConfig {
    /// The operating area, a polygon in metres east/north (`None`: no fence).
    pub geofence: Option<Vec<Point>>,
    /// No two vehicles closer than this: every agent keeps clear of the vehicles it
    /// hears by it (`shoal_agent::separation`); 0 turns the keeping off.
    pub min_separation_m: f64,
    /// Mission seconds a `track` setpoint is valid for; an autopilot drops an older one.
    pub setpoint_ttl_s: f64,
    pub on_lost: SafetyAction,
    /// At mission end and on abort (`hold` or `stop`).
    pub on_end: SafetyAction,
    pub aborts: Vec<Abort>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MacKind {
    /// Fixed slots per vehicle in a cycle of `channel.period_s`.
    Tdma,
    /// The paper's scheme: each follower, in its slot, asks its leader, who answers with its state.
    Poll,
}

impl MacKind {
    pub const NAMES: NameTable<MacKind> = NameTable {
        what: "medium access",
        names: &[("tdma", MacKind::Tdma), ("poll", MacKind::Poll)],
    };

    pub fn name(&self) -> &'static str {
        Self::NAMES.name(*self)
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

/// What a vehicle's navigation system is (`navigation.kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NavKind {
    /// It knows its true position, heading and speed (the paper's world).
    Perfect,
    /// Dead reckoning from a compass and a speed log through the water: a heading bias,
    /// drift and noise, a speed scale error and noise; the current is not sensed.
    Compass,
    /// Dead reckoning from a compass and a Doppler velocity log: velocity over ground
    /// (the current is sensed), with the compass's heading errors.
    Dvl,
    /// A surface vehicle with GPS: a fix every `gps_period_s` with Gauss-Markov error,
    /// dead reckoning by compass between fixes.
    Gps,
}

impl NavKind {
    pub const NAMES: NameTable<NavKind> = NameTable {
        what: "navigation kind",
        names: &[
            ("perfect", NavKind::Perfect),
            ("compass", NavKind::Compass),
            ("dvl", NavKind::Dvl),
            ("gps", NavKind::Gps),
        ],
    };

    pub fn name(&self) -> &'static str {
        Self::NAMES.name(*self)
    }
}

/// `[navigation]`, and per vehicle `navigation = { ... }` over it: a simulated vehicle's
/// navigation system, what it gets wrong and the uncertainty it states. Standard
/// deviations of one axis; every draw comes from the mission seed, per vehicle and
/// purpose (`channel-sim`'s `navigation`).
#[derive(Debug, Clone, PartialEq)]
pub struct NavigationConfig {
    pub kind: NavKind,
    /// The fix it starts from (every kind but `perfect`), m.
    pub start_fix_sd_m: f64,
    /// A constant heading bias drawn per vehicle, degrees.
    pub heading_bias_sd_deg: f64,
    /// A slow first-order Gauss-Markov heading drift: its steady spread (degrees) and
    /// time constant (s).
    pub heading_drift_sd_deg: f64,
    pub heading_drift_tau_s: f64,
    /// White heading noise per sample, degrees.
    pub heading_noise_sd_deg: f64,
    /// A speed log's scale error drawn per vehicle (a fraction), and white noise (m/s).
    pub speed_scale_sd: f64,
    pub speed_noise_sd_mps: f64,
    /// The current a `compass` navigation (and `gps` between its fixes) cannot see, as
    /// its stated uncertainty assumes it (m/s per axis).
    pub current_sd_mps: f64,
    /// A DVL's white noise (m/s) and scale error (a fraction, drawn per vehicle).
    pub dvl_noise_sd_mps: f64,
    pub dvl_scale_sd: f64,
    /// GPS: the fix error's spread (m) and time constant (s), and the time between
    /// fixes (s).
    pub gps_sd_m: f64,
    pub gps_tau_s: f64,
    pub gps_period_s: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub dt_s: f64,
    pub control_period_s: f64,
    /// The water current at the origin (m/s east, m/s north)...
    pub current: (f64, f64),
    /// ...and how it changes across the area, in m/s per km: `[[de_de, de_dn], [dn_de,
    /// dn_dn]]` (the east component per km east and per km north, then the north one's);
    /// zero (a uniform current) by default. See [`SimConfig::current_at`].
    pub current_gradient: [[f64; 2]; 2],
    /// Each simulated vehicle's true Nomoto K and T, surge lag and top speed are its
    /// model's times a seeded factor in `[1 - m, 1 + m]`; its agent keeps the nominal
    /// model. 0: every vehicle is its model.
    pub model_mismatch: f64,
}

impl SimConfig {
    /// The current (m/s east, north) at `p`: `current` plus the gradient times where `p`
    /// is (km east and north of the origin).
    pub fn current_at(&self, p: Point) -> (f64, f64) {
        let [[ee, en], [ne, nn]] = self.current_gradient;
        let (e, n) = (p.e / 1000.0, p.n / 1000.0);
        (
            self.current.0 + ee * e + en * n,
            self.current.1 + ne * e + nn * n,
        )
    }

    /// Whether the current is the same everywhere.
    pub fn uniform_current(&self) -> bool {
        self.current_gradient == [[0.0; 2]; 2]
    }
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

impl ChannelKind {
    pub const NAMES: NameTable<ChannelKind> = NameTable {
        what: "channel kind",
        names: &[
            ("acoustic", ChannelKind::Acoustic),
            ("ideal", ChannelKind::Ideal),
        ],
    };

    pub fn name(&self) -> &'static str {
        Self::NAMES.name(*self)
    }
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
    /// What the world knows and the vehicles do not: the true sound speed is
    /// `sound_speed_mps` plus this (m/s), the true modem delay `modem_delay_s` plus
    /// this (s). Only the ranges feel them (see `ranging`).
    pub sound_speed_error_mps: f64,
    pub modem_delay_error_s: f64,
    pub ranging: RangingConfig,
}

/// `[channel.ranging]`: ranges from the travel time of every state frame heard.
#[derive(Debug, Clone, PartialEq)]
pub struct RangingConfig {
    pub enabled: bool,
    /// The modem's timing jitter on a frame's time of arrival (s, one deviation).
    pub jitter_sd_s: f64,
    /// The share of ranges that multipath makes too long (by up to `OUTLIER_MAX_M`).
    pub outlier_rate: f64,
}

/// `[clock]`: each vehicle's clock after synchronisation before the dive.
#[derive(Debug, Clone, PartialEq)]
pub struct ClockConfig {
    /// The offset drawn per vehicle (s, one deviation).
    pub offset_sd_s: f64,
    /// The rate error drawn per vehicle (parts per million, one deviation).
    pub drift_sd_ppm: f64,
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
    /// The deepest the vehicle may go (m): no depth slot below it is accepted.
    pub max_depth_m: f64,
    /// Its depth response: first order with this time constant (s), its vertical speed
    /// limited to `max_vertical_speed_mps`.
    pub depth_tau_s: f64,
    pub max_vertical_speed_mps: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Vehicle {
    pub id: String,
    pub start: Start,
    pub model: VehicleModel,
    pub role: Role,
    /// Medium-access slot offset within each period (default: spread evenly).
    pub slot_offset_s: Option<f64>,
    /// Its navigation system in simulation (the mission's `[navigation]` with the
    /// vehicle's own `navigation` fields over it).
    pub navigation: NavigationConfig,
    /// Its motion and navigation are its own (a real vehicle, or another simulator's,
    /// behind an autopilot bridge): the world moves it not and takes where it is from
    /// its `nav`. Only the multi-process runtime runs such a mission.
    pub external: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub enum Role {
    Leader(LeaderSpec),
    Follower(FollowerSpec),
}

/// A vehicle's role without its settings: what `role` names in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RoleKind {
    Leader,
    Follower,
}

impl RoleKind {
    pub const NAMES: NameTable<RoleKind> = NameTable {
        what: "role",
        names: &[
            ("leader", RoleKind::Leader),
            ("follower", RoleKind::Follower),
        ],
    };

    pub fn name(&self) -> &'static str {
        Self::NAMES.name(*self)
    }
}

impl Role {
    pub fn kind(&self) -> RoleKind {
        match self {
            Role::Leader(_) => RoleKind::Leader,
            Role::Follower(_) => RoleKind::Follower,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct LeaderSpec {
    pub speed_mps: f64,
    pub waypoints: Vec<Point>,
    pub arrival_radius_m: f64,
    /// How it turns at a waypoint.
    pub turns: Turns,
    /// The frame its followers' offsets are in.
    pub frame: Frame,
    /// The depth it holds (m; 0, the surface, by default).
    pub depth_m: f64,
}

/// The frame a leader gives its followers' offsets (`frame` in the file): the x axis of
/// the offset `{ x, y }` points along this course.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame {
    /// The paper's: the bearing from the leader to its current waypoint (it leaps at a
    /// waypoint switch).
    Paper,
    /// The leader's own heading.
    Heading,
    /// The tangent of the leader's planned path (arcs included,
    /// `shoal_core::path::leader_path`) where it is along it.
    Path,
}

impl Frame {
    pub const NAMES: NameTable<Frame> = NameTable {
        what: "frame",
        names: &[
            ("paper", Frame::Paper),
            ("heading", Frame::Heading),
            ("path", Frame::Path),
        ],
    };

    pub fn name(&self) -> &'static str {
        Self::NAMES.name(*self)
    }
}

/// How a top leader turns at its waypoints (`turns` in the file).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Turns {
    /// The paper's: steer straight at each waypoint, take the next one within the
    /// arrival radius, and turn as fast as the vehicle does.
    Waypoint,
    /// shoal's: follow the plan with an arc at every waypoint, each wide enough that
    /// every slot of its formation stays within its vehicle's speed and turn rate
    /// (`shoal_core::path::formation_radius`).
    Formation,
}

impl Turns {
    pub const NAMES: NameTable<Turns> = NameTable {
        what: "turns",
        names: &[
            ("waypoint", Turns::Waypoint),
            ("formation", Turns::Formation),
        ],
    };

    pub fn name(&self) -> &'static str {
        Self::NAMES.name(*self)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct FollowerSpec {
    pub leader: String,
    /// Index of the leader in `Mission::vehicles`.
    pub leader_index: usize,
    /// The paper's D: x ahead, y to starboard, metres.
    pub offset: (f64, f64),
    /// The slot's depth below its leader's (m; negative is shallower).
    pub offset_z: f64,
    pub guidance: Guidance,
    pub predictor: PredictorKind,
    pub leader_timeout_s: f64,
    /// Its planned weave across its line of sight to its leader, if any.
    pub weave: Option<Weave>,
}

/// A follower's planned weave (`[[vehicle]] weave`): its slot moved to and fro along the
/// circle around its leader, `amplitude_m * sin(2 pi t / period_s)` at mission time
/// `t`, at right angles to its offset in the leader's frame. A range from a leader
/// whose frame turns with it sees only the follower's error along their line of sight,
/// and a compass bias or speed-log scale error across that line never shows (it turns
/// with the vehicle, as the line does): the weave turns the line within the vehicle's
/// own frame, so ranges see both components. It costs about `amplitude_m / sqrt(2)` of
/// formation error (RMS), which the figures count: they are against the slot as
/// planned, without the weave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Weave {
    pub amplitude_m: f64,
    pub period_s: f64,
}

impl Weave {
    /// The slot's offset (x ahead, y to starboard) at mission time `t_s` for the
    /// planned `offset`: moved at right angles to it (to starboard of a slot ahead; to
    /// starboard for a slot at the leader itself).
    pub fn offset_at(&self, offset: (f64, f64), t_s: f64) -> (f64, f64) {
        let (ux, uy) = Self::across(offset);
        let w = self.amplitude_m * (self.omega() * t_s).sin();
        (offset.0 + ux * w, offset.1 + uy * w)
    }

    /// How fast [`Weave::offset_at`] moves at `t_s`, in the leader's frame (m/s ahead,
    /// to starboard): what the guidance feeds forward.
    pub fn velocity_at(&self, offset: (f64, f64), t_s: f64) -> (f64, f64) {
        let (ux, uy) = Self::across(offset);
        let w = self.amplitude_m * self.omega() * (self.omega() * t_s).cos();
        (ux * w, uy * w)
    }

    fn omega(&self) -> f64 {
        std::f64::consts::TAU / self.period_s
    }

    /// The unit vector at right angles to `offset`, a quarter turn clockwise.
    fn across((x, y): (f64, f64)) -> (f64, f64) {
        let r = x.hypot(y);
        if r > 1e-9 {
            (-y / r, x / r)
        } else {
            (0.0, 1.0)
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Guidance {
    /// Eq. 6-7: constant lookahead.
    Paper { lookahead_m: f64, speed_gain: f64 },
    /// Section IV.C: lookahead `kc + ka * sgn(|ex| - |ey|)`.
    PaperImproved { kc: f64, ka: f64, speed_gain: f64 },
    /// shoal's: track the slot as a moving point, its velocity fed forward, a
    /// proportional and integral correction on the position error (`kp` 1/s, `ki`
    /// 1/s^2, the correction at most `max_correction_mps`), the water current estimated
    /// from the vehicle's own navigation taken out.
    Shoal {
        kp: f64,
        ki: f64,
        max_correction_mps: f64,
    },
}

/// A guidance law without its gains: what `guidance.law` names in the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Law {
    Paper,
    PaperImproved,
    Shoal,
}

impl Law {
    pub const NAMES: NameTable<Law> = NameTable {
        what: "law",
        names: &[
            ("paper", Law::Paper),
            ("paper-improved", Law::PaperImproved),
            ("shoal", Law::Shoal),
        ],
    };

    pub fn name(&self) -> &'static str {
        Self::NAMES.name(*self)
    }
}

impl Guidance {
    pub fn law(&self) -> Law {
        match self {
            Guidance::Paper { .. } => Law::Paper,
            Guidance::PaperImproved { .. } => Law::PaperImproved,
            Guidance::Shoal { .. } => Law::Shoal,
        }
    }

    pub fn name(&self) -> &'static str {
        self.law().name()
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
    /// shoal's estimator: the top leader's progress along its planned path (arcs
    /// included) and speed, a Kalman filter fed by every state heard from its
    /// formation (each vehicle's slot is known from the mission), the formation frame
    /// the path's tangent at that progress. At any depth, and before the first fix.
    Mission,
}

impl PredictorKind {
    pub const NAMES: NameTable<PredictorKind> = NameTable {
        what: "predictor",
        names: &[
            ("hold", PredictorKind::Hold),
            ("dead-reckoning", PredictorKind::DeadReckoning),
            ("plan", PredictorKind::Plan),
            ("mission", PredictorKind::Mission),
        ],
    };

    pub fn name(&self) -> &'static str {
        Self::NAMES.name(*self)
    }
}

impl Mission {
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

    /// Vehicle `i`'s slot relative to its top leader: the offsets down its chain added
    /// up, in one frame (`(0, 0)` for a top leader).
    pub fn chain_offset(&self, mut i: usize) -> (f64, f64) {
        let (mut x, mut y) = (0.0, 0.0);
        while let Role::Follower(f) = &self.vehicles[i].role {
            x += f.offset.0;
            y += f.offset.1;
            i = f.leader_index;
        }
        (x, y)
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

    /// The ids of the vehicles marked `external` (their motion and navigation their
    /// own), in mission order.
    pub fn external_ids(&self) -> Vec<&str> {
        self.vehicles
            .iter()
            .filter(|v| v.external)
            .map(|v| v.id.as_str())
            .collect()
    }

    /// Each vehicle's slot relative to its top leader, (x ahead, y to starboard) in the
    /// frame a whole chain shares: the offsets summed down the chain.
    pub fn slot_offset(&self, mut i: usize) -> (f64, f64) {
        let (mut x, mut y) = (0.0, 0.0);
        while let Role::Follower(f) = &self.vehicles[i].role {
            x += f.offset.0;
            y += f.offset.1;
            i = f.leader_index;
        }
        (x, y)
    }

    /// With navigation error, the agents keep `safety.min_separation_m` between where
    /// their navigation puts them, and their true distance may be less by their errors
    /// together; vehicles that far apart in depth are kept apart by depth alone (a
    /// pressure sensor does not drift). The warning, when two vehicles of which one has
    /// navigation error are closer than that in depth.
    pub fn believed_separation_warning(&self) -> Option<String> {
        let min = self.safety.min_separation_m;
        let n = self.vehicles.len();
        let imperfect = |i: usize| self.vehicles[i].navigation.kind != NavKind::Perfect;
        if min <= 0.0 {
            return None;
        }
        let (a, b) = (0..n)
            .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
            .find(|&(a, b)| {
                (imperfect(a) || imperfect(b)) && (self.depth(a) - self.depth(b)).abs() < min
            })?;
        let who = if imperfect(a) { a } else { b };
        Some(format!(
            "safety.min_separation_m ({min} m) is kept between where the vehicles' navigation puts them: with navigation error ({} has \"{}\") their true distance may be less by their navigation errors together; vehicles at least {min} m apart in depth are kept apart by depth alone ({} and {} are {} m apart)",
            self.vehicles[who].id,
            self.vehicles[who].navigation.kind.name(),
            self.vehicles[a].id,
            self.vehicles[b].id,
            (self.depth(a) - self.depth(b)).abs()
        ))
    }

    /// The depth vehicle `i` holds (m): its top leader's `depth_m` plus the `z` offsets
    /// down its chain. Every vehicle reads it from the mission, so it commands the same
    /// depth whatever the link does.
    pub fn depth(&self, mut i: usize) -> f64 {
        let mut z = 0.0;
        loop {
            match &self.vehicles[i].role {
                Role::Follower(f) => {
                    z += f.offset_z;
                    i = f.leader_index;
                }
                Role::Leader(l) => return z + l.depth_m,
            }
        }
    }

    /// Whether any vehicle flies below the surface: then the world, the trace and the
    /// frames carry depth.
    pub fn has_depth(&self) -> bool {
        (0..self.vehicles.len()).any(|i| self.depth(i) != 0.0)
    }

    /// Whether its state frames give ranges to their senders: an acoustic TDMA channel
    /// with `[channel.ranging] enabled` (a poll answer leaves at no fixed instant; an
    /// ideal channel has no travel time).
    pub fn gives_ranges(&self) -> bool {
        self.channel.kind == ChannelKind::Acoustic
            && self.mac.kind == MacKind::Tdma
            && self.channel.ranging.enabled
    }

    /// The variance (s^2) a range's travel time has from its timing alone, whatever its
    /// length and age: the modems' jitter and delay error and both clocks' offsets. The
    /// gateway states a range's deviation from it (`shoal_gateway::ranging`), and the
    /// ranging warnings judge the spacing by it.
    pub fn range_timing_var_s2(&self) -> f64 {
        let c = &self.channel;
        c.ranging.jitter_sd_s.powi(2)
            + c.modem_delay_error_s.powi(2)
            + 2.0 * self.clock.offset_sd_s.powi(2)
    }

    /// Whether vehicle `i`'s position is its own navigation's, independent of every
    /// other vehicle's: a GPS or a `perfect` navigation (see [`Mission::fuses_ranges`]).
    pub fn is_anchor(&self, i: usize) -> bool {
        matches!(
            self.vehicles[i].navigation.kind,
            NavKind::Gps | NavKind::Perfect
        )
    }

    /// Whether vehicle `i`'s agent corrects its navigation by the ranges it hears: on a
    /// mission whose frames give ranges, a vehicle that dead-reckons (`compass` or
    /// `dvl`; a GPS fixes itself and a `perfect` navigation knows), either in a fleet
    /// with an anchor ([`Mission::is_anchor`]), against the truth, or as a follower in
    /// a fleet without one, in its formation's frame ([`Mission::formation_frame`]).
    pub fn fuses_ranges(&self, i: usize) -> bool {
        self.gives_ranges()
            && matches!(
                self.vehicles[i].navigation.kind,
                NavKind::Compass | NavKind::Dvl
            )
            && (self.has_anchor() || self.formation_frame(i).is_some())
    }

    /// Whether any vehicle knows where it truly is (a GPS or `perfect` navigation).
    pub fn has_anchor(&self) -> bool {
        (0..self.vehicles.len()).any(|j| self.is_anchor(j))
    }

    /// In a fleet without an anchor, the vehicle whose navigation is follower `i`'s
    /// frame: its top leader. Nothing absolute is there to correct by, and vehicles
    /// that dead-reckon and correct each other as if it were would only come to share
    /// their errors and grow sure of them together (survey-32's all-compass fleet, so
    /// fused at c20fe4c, held only 0.76 of its estimates within their 95 % radius).
    /// But a formation is held relative to its top leader, whose position as its own
    /// navigation has it is exact in that frame: the frame drifts with the top
    /// leader's navigation (and with the water, which carries every vehicle alike),
    /// and each follower corrects its position in it. Its estimate is then of where it
    /// is relative to that frame, and the record judges it so. `None` for a leader and in
    /// a fleet with an anchor.
    pub fn formation_frame(&self, i: usize) -> Option<usize> {
        if self.has_anchor() || !matches!(self.vehicles[i].role, Role::Follower(_)) {
            return None;
        }
        let top = self.top_leader(i);
        (top != i).then_some(top)
    }

    /// Whether state frames carry depth and the sender's stated uncertainty (the
    /// extended state frame): with depth, or with any navigation but `perfect`. The
    /// paper's world keeps its 23-byte frame.
    pub fn extended_frames(&self) -> bool {
        self.has_depth()
            || self
                .vehicles
                .iter()
                .any(|v| v.navigation.kind != NavKind::Perfect)
    }

    /// A warning for each vehicle that fuses ranges whose ranges' timing deviation (the
    /// modems' jitter and delay error and both clocks' offsets, at the sound speed) is
    /// more than half its planned horizontal distance to the nearest anchor it ranges to
    /// (or, without one, to its top leader, its formation's frame): on lake-asv, ranges that uncertain made the fused formation worse than none.
    pub fn ranging_warnings(&self) -> Vec<String> {
        let c = &self.channel;
        let sd = self.range_timing_var_s2().sqrt() * c.sound_speed_mps;
        let n = self.vehicles.len();
        let mut out = Vec::new();
        for i in (0..n).filter(|&i| self.fuses_ranges(i)) {
            let pi = self.slot_offset(i);
            let nearest = (0..n)
                .filter(|&j| {
                    j != i
                        && (self.is_anchor(j) || self.formation_frame(i) == Some(j))
                        && self.top_leader(j) == self.top_leader(i)
                })
                .map(|j| {
                    let pj = self.slot_offset(j);
                    (pi.0 - pj.0).hypot(pi.1 - pj.1)
                })
                .min_by(f64::total_cmp);
            if let Some(d) = nearest.filter(|&d| sd > 0.5 * d) {
                out.push(format!(
                    "{}: its ranges' deviation ({sd:.1} m, from channel.ranging.jitter_sd_s {} s and the clocks) is more than half its planned {d:.1} m to the nearest anchor: ranges that uncertain can make its fused position worse than none (README, \"What moves it\"); calibrate the modems or set channel.ranging.enabled = false",
                    self.vehicles[i].id, c.ranging.jitter_sd_s
                ));
            }
        }
        out
    }

    /// Pairs of vehicles of one formation whose slots are closer than
    /// `safety.min_separation_m` (a warning: the agents keep them apart, but the plan
    /// asks for the impossible); and, with navigation error, that separation is kept
    /// between believed positions unless depth keeps the vehicles apart
    /// ([`Mission::believed_separation_warning`]).
    pub fn separation_warnings(&self) -> Vec<String> {
        let n = self.vehicles.len();
        let mut out: Vec<String> = self.believed_separation_warning().into_iter().collect();
        for a in 0..n {
            for b in a + 1..n {
                if self.top_leader(a) != self.top_leader(b) {
                    continue;
                }
                let (pa, pb) = (self.slot_offset(a), self.slot_offset(b));
                let dz = self.depth(a) - self.depth(b);
                let d = (pa.0 - pb.0).hypot(pa.1 - pb.1).hypot(dz);
                if d < self.safety.min_separation_m {
                    out.push(format!(
                        "the slots of {} and {} are {d:.1} m apart, closer than safety.min_separation_m ({} m)",
                        self.vehicles[a].id, self.vehicles[b].id, self.safety.min_separation_m
                    ));
                }
            }
        }
        out
    }
}
