//! The run record: what a run logs (true navigation, estimate ages, link events), and
//! the metrics, trace and summary computed from it. `shoal sim` and the multi-process
//! runtime both fill a [`RunLog`] and hand it here, so their run folders agree.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::analysis::{Analysis, FleetErrors};
use crate::fixed::round;
use crate::geometry::{rad_to_compass_deg, Point};
use crate::mission::{ChannelKind, MacKind, Mission, Role};
use crate::topics::{GatewayStatusMsg, ModeName, SetpointMsg};

/// One vehicle at one control tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Where the vehicle truly was: the simulated world's truth when it sent one
    /// (`shoal/<id>/truth`), else its navigation (a `perfect` one, or a real trial's,
    /// which has no truth).
    pub pos: Point,
    /// Its depth (m), from the same source as `pos`.
    pub depth_m: f64,
    /// What its navigation believed, when that is not `pos`: the position it reported
    /// and the uncertainty it stated with it (`None` for a `perfect` navigation).
    pub belief: Option<Belief>,
    /// A follower's errors `(ex, ey)` as its agent believed them (its formation
    /// report; `None` without a report or a leader state).
    pub believed_error: Option<(f64, f64)>,
    /// With ranging, a follower's own position as its agent estimated it from its
    /// navigation and the ranges it heard, and the uncertainty it stated (its formation
    /// report; `None` without ranging or a report).
    pub estimate: Option<Belief>,
    /// Compass radians.
    pub heading: f64,
    pub speed_mps: f64,
    /// Age of the leader state the vehicle's agent is using (followers; `None` before
    /// the first fix and for the top leader).
    pub estimate_age_s: Option<f64>,
    /// The follower's agent reports it lost (no state from its leader for
    /// `leader_timeout_s`).
    pub lost: bool,
    /// Its autopilot is stopped because its `track` setpoint expired.
    pub setpoint_expired: bool,
    /// The follower's agent finds its own navigation stale (the feed stopped moving).
    pub nav_stale: bool,
    /// Received states the follower's agent has rejected so far (out of the time
    /// window or range): a running count.
    pub rejected_states: u64,
    /// What its autopilot executes, as its frontseat reports it in `nav` (`None`: the
    /// frontseat does not say).
    pub autopilot: Option<ModeName>,
    /// The setpoint its agent gave at this tick, as the `setpoint` key carried it
    /// (`None`: none came for it).
    pub setpoint: Option<SetpointMsg>,
    /// Its gateway's status at this tick (once a mission second; `None` at the other
    /// ticks and when none came).
    pub link: Option<LinkStatus>,
}

/// A vehicle's navigation as it believed it: the position it reported, and the
/// uncertainty it stated (one axis's standard deviation, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Belief {
    pub pos: Point,
    pub sd_m: f64,
    pub depth_m: f64,
}

/// A gateway's status as a run's record keeps it: `gateway/status` less its drop
/// counts by reason (`events.jsonl` has every drop), its last error and its clock
/// detail.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkStatus {
    pub t_s: f64,
    /// Its link (the modem's port, or the simulated water) is up.
    pub up: bool,
    pub frames_in: u64,
    pub frames_out: u64,
    /// Frames it dropped so far, all reasons.
    pub dropped: u64,
    /// Its clock watch finds some source's clock apart from its own.
    pub clock_suspect: bool,
}

impl From<&GatewayStatusMsg> for LinkStatus {
    fn from(m: &GatewayStatusMsg) -> Self {
        LinkStatus {
            t_s: m.t_s,
            up: m.link == "up",
            frames_in: m.frames_in,
            frames_out: m.frames_out,
            dropped: m.drops.values().sum(),
            clock_suspect: m.clock.suspect,
        }
    }
}

/// Why a frame did not reach an agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum DropReason {
    /// The receiver is beyond `range_m` of the sender.
    Range,
    /// Another reception overlapped it at the receiver.
    Collision,
    /// The receiver was transmitting while it arrived.
    HalfDuplex,
    /// Lost in a Gilbert-Elliott burst.
    Burst,
    /// Sent inside a scripted outage.
    Outage,
    /// Its CRC failed (bit errors on the way).
    Crc,
    /// Its authentication tag failed (wrong key, another mission or run, forgery).
    Auth,
    /// Its time of fix was not newer than the last accepted from its source, more than
    /// `link.clock_skew_s` in the future, or older than `link.max_age_s`.
    Replay,
    /// Its CRC held but its length or fields were not a valid frame.
    Malformed,
    /// Still travelling through the water when the mission ended.
    InFlight,
    /// Its tag held but its source is not a vehicle of the mission, or is the receiver
    /// itself (the committed test key is public, so a valid tag proves little).
    UnknownSource,
    /// Heard stamped more than `link.clock_skew_s` ahead of the receiver's clock: dropped,
    /// never held, so one far-future frame cannot block or fill the receive buffer.
    Future,
}

impl DropReason {
    pub const ALL: [DropReason; 12] = [
        DropReason::Range,
        DropReason::Collision,
        DropReason::HalfDuplex,
        DropReason::Burst,
        DropReason::Outage,
        DropReason::Crc,
        DropReason::Auth,
        DropReason::Replay,
        DropReason::Malformed,
        DropReason::InFlight,
        DropReason::UnknownSource,
        DropReason::Future,
    ];

    /// A receiving gateway's own refusal of a frame the water delivered (its checks of
    /// the bytes, tag, source and time), as opposed to the water losing it: what the
    /// run record counts as a fault of the input (`summary.json` `faults`).
    pub fn is_rejection(self) -> bool {
        matches!(
            self,
            DropReason::Crc
                | DropReason::Auth
                | DropReason::Replay
                | DropReason::Malformed
                | DropReason::UnknownSource
                | DropReason::Future
        )
    }

    pub fn name(self) -> &'static str {
        match self {
            DropReason::Range => "range",
            DropReason::Collision => "collision",
            DropReason::HalfDuplex => "half-duplex",
            DropReason::Burst => "burst",
            DropReason::Outage => "outage",
            DropReason::Crc => "crc",
            DropReason::Auth => "auth",
            DropReason::Replay => "replay",
            DropReason::Malformed => "malformed",
            DropReason::InFlight => "in-flight",
            DropReason::UnknownSource => "unknown-source",
            DropReason::Future => "future",
        }
    }
}

/// What a frame carries (`"state"`, `"request"` or `"abort"` on the bus and in
/// `events.jsonl`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FrameKind {
    /// A vehicle's state: what followers steer by (counted in `links`).
    State,
    /// A poll request from a follower to its leader.
    Request,
    /// A mission abort: every vehicle that accepts one takes `safety.on_end`, and its
    /// gateway passes it on once.
    Abort,
}

impl FrameKind {
    pub fn name(self) -> &'static str {
        match self {
            FrameKind::State => "state",
            FrameKind::Request => "request",
            FrameKind::Abort => "abort",
        }
    }
}

/// How a vehicle's gateway learnt of an abort (the `reason` of an `abort` event).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum AbortCause {
    /// A put on the vehicle's `shoal/<id>/abort` (an operator, `shoal abort`).
    Local,
    /// The mission's `[[safety.abort]]` schedule, for this vehicle at this time.
    Scheduled,
    /// An abort frame from another vehicle, accepted (tag, replay window).
    Heard,
}

impl AbortCause {
    pub const ALL: [AbortCause; 3] = [AbortCause::Local, AbortCause::Scheduled, AbortCause::Heard];

    pub fn name(self) -> &'static str {
        match self {
            AbortCause::Local => "local",
            AbortCause::Scheduled => "scheduled",
            AbortCause::Heard => "heard",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum LinkEventKind {
    /// A frame left `src`, as the water records it (once per transmission; `dst` =
    /// `src` for a broadcast, the polled leader for a request).
    Tx,
    Rx,
    Drop(DropReason),
    /// Not a frame: vehicle `dst`'s gateway took an abort that vehicle `src` asked for
    /// (`src == dst` where it was asked), and its agent takes `safety.on_end` at this
    /// tick. Logged once per vehicle; `seq` is the abort frame's when heard (else 0),
    /// `bytes` 0.
    Abort(AbortCause),
    /// The receiving gateway's clock watch: frames from `src` have been dropped for
    /// their time (`Replay` outside the time window, or `Future`) so often that the two
    /// clocks look apart. Logged once per episode, at the frame that began it, with
    /// that frame's stamp minus the receiver's clock (`offset_ms`; negative: too old).
    ClockSkew {
        reason: DropReason,
        offset_ms: i64,
    },
    /// `src`'s gateway handed this frame to its link (the modem, or the simulated
    /// water): its own record of what it sent, with the fields of the frame's `Tx`
    /// (`dst == src` for a broadcast). `Tx` is the water's record of the same frame
    /// leaving; a record without the water's (a vehicle's own, a real lake) counts what
    /// was sent from these.
    Sent,
    /// Not a frame: vehicle `dst`'s agent took a range to `src` from the state `seq` it
    /// heard, at its step of `t_s`: the horizontal range and its stated deviation (cm)
    /// and what became of it. `bytes` 0.
    Range {
        used: crate::state::RangeUse,
        range_cm: u32,
        sd_cm: u32,
    },
}

/// A frame event on a directed link (`Tx` is logged once per transmission, with
/// `dst == src` for a broadcast and the polled leader for a request; `Rx` means handed
/// to the receiving agent; `Drop` gives the reason), a vehicle taking an abort
/// (`Abort`), or the receiver's report on the clocks at a frame dropped for its time
/// (`ClockSkew`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinkEvent {
    pub t_s: f64,
    pub src: u16,
    pub dst: u16,
    pub seq: u32,
    pub bytes: u32,
    pub frame: FrameKind,
    pub kind: LinkEventKind,
}

impl LinkEvent {
    /// The key of the canonical total order of a run's events: time (to the
    /// microsecond that `events.jsonl` prints), then sender, receiver, frame kind,
    /// sequence number and what happened. Both runtimes sort by it, so the order of
    /// `events.jsonl` never depends on which process reported an event first.
    pub fn order_key(&self) -> (i64, u16, u16, FrameKind, u32, LinkEventKind, u32) {
        (
            round(self.t_s * 1e6) as i64,
            self.src,
            self.dst,
            self.frame,
            self.seq,
            self.kind,
            self.bytes,
        )
    }
}

/// A gateway's own `sent` events are its record of the frames it handed to its link;
/// the water's `tx` records the same frames leaving. A run's record keeps one event per
/// transmission: the water's `tx` where it has them for that sender and frame kind (a
/// simulated run, a record of one ashore), else the gateway's `sent`, which the record's
/// files show as `tx` ([`record_event_json`]) and the link counts count as sent (a
/// vehicle's own record, a trial on real modems). (By sender and frame kind, not frame
/// by frame: over a serial modem the water's `tx` is of the modem's packet, numbered by
/// the modem; a record with the water's events for part of the run only counts the
/// frames of that part.)
pub fn resolve_sent(events: &mut Vec<LinkEvent>) {
    let water: std::collections::BTreeSet<(u16, FrameKind)> = events
        .iter()
        .filter(|e| e.kind == LinkEventKind::Tx)
        .map(|e| (e.src, e.frame))
        .collect();
    events.retain(|e| e.kind != LinkEventKind::Sent || !water.contains(&(e.src, e.frame)));
}

/// Sorts `events` into their canonical order (see [`LinkEvent::order_key`]).
pub fn sort_events(events: &mut [LinkEvent]) {
    events.sort_by_key(LinkEvent::order_key);
}

/// Everything a run records. `samples` holds, for each control tick `k` in `0..N`,
/// one sample per vehicle in mission order (so `samples[k * n + i]`).
#[derive(Debug, Clone, Default)]
pub struct RunLog {
    pub vehicles: usize,
    pub samples: Vec<Sample>,
    pub events: Vec<LinkEvent>,
}

impl RunLog {
    pub fn new(vehicles: usize) -> Self {
        Self {
            vehicles,
            samples: Vec::new(),
            events: Vec::new(),
        }
    }

    pub fn sample(&self, tick: usize, vehicle: usize) -> &Sample {
        &self.samples[tick * self.vehicles + vehicle]
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FollowerMetrics {
    pub leader: String,
    pub rms_ex_m: f64,
    pub rms_ey_m: f64,
    pub rms_error_m: f64,
    pub max_error_m: f64,
    pub p95_error_m: f64,
    pub final_error_m: f64,
    /// The same errors with the slot in its own leader's true heading frame (the
    /// offset rotated by the heading the leader's navigation reports), not the paper's
    /// frame: what an observer of the formation sees, and what does not jump at a
    /// waypoint switch.
    pub heading_frame: FrameMetrics,
    /// The same errors as the follower believed them (its navigation against its
    /// estimate of its leader, from its formation reports): present when some vehicle's
    /// navigation is not `perfect`, where they are not the truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub belief: Option<FrameMetrics>,
    /// Its depth against the depth its slot is at (`Mission::depth`), after
    /// `settle_s`: present when the mission has depth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth: Option<DepthMetrics>,
}

/// A follower's depth error (true depth less its slot's), after `settle_s`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DepthMetrics {
    pub rms_error_m: f64,
    pub max_error_m: f64,
}

/// A follower's errors against one definition of its slot, after `settle_s`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameMetrics {
    pub rms_ex_m: f64,
    pub rms_ey_m: f64,
    pub rms_error_m: f64,
    pub max_error_m: f64,
    pub p95_error_m: f64,
    pub final_error_m: f64,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct LinkCount {
    pub sent: u64,
    pub delivered: u64,
    pub lost: u64,
    /// The state frame's size as the codec emits it (before any serial framing).
    pub frame_bytes: u64,
    /// Lost state frames by reason.
    pub drops: BTreeMap<&'static str, u64>,
    /// With `poll` medium access: the follower's requests to its leader on the way back
    /// (a lost request means no answer, so no state frame, is sent).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub requests: Option<FrameCount>,
}

/// Frames of one kind on one directed link.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct FrameCount {
    pub sent: u64,
    pub delivered: u64,
    pub lost: u64,
    pub drops: BTreeMap<&'static str, u64>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    pub mission: String,
    pub seed: u64,
    pub duration_s: f64,
    pub followers: BTreeMap<String, FollowerMetrics>,
    pub links: BTreeMap<String, LinkCount>,
    /// The run was interrupted: this summary is of its record up to then (`shoal up`'s
    /// `partial/summary.json`). Absent for a complete run.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub partial: bool,
    /// Processes that died and were restarted (`shoal up` only), by name.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub restarts: BTreeMap<String, u32>,
    /// How the multi-process run went (`shoal up` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub runtime: Option<RuntimeStats>,
    pub safety: SafetySummary,
    /// Every vehicle: the faulty inputs its processes refused or noticed.
    pub faults: BTreeMap<String, VehicleFaults>,
    /// Every vehicle whose navigation is not `perfect`: how far its navigation was from
    /// the truth, and how honest the uncertainty it stated was. Absent when every
    /// vehicle's navigation is perfect.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub navigation: BTreeMap<String, NavigationMetrics>,
    /// Every directed link that gave its receiver's agent ranges, by `"src->dst"`:
    /// what became of them. Absent without ranges.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub ranges: BTreeMap<String, RangeCount>,
}

/// `summary.json`'s `ranges."src->dst"`: the ranges `dst`'s agent took from `src`'s
/// states: fused, rejected as outliers, or unusable (see `shoal_agent::fusion`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct RangeCount {
    pub used: u64,
    pub outliers: u64,
    pub unusable: u64,
}

/// Every range event's link, counted (see [`RangeCount`]).
pub(crate) fn account_ranges(
    mission: &Mission,
    events: &[LinkEvent],
) -> BTreeMap<String, RangeCount> {
    let mut out = BTreeMap::new();
    for e in events {
        let LinkEventKind::Range { used, .. } = e.kind else {
            continue;
        };
        let key = format!(
            "{}->{}",
            mission.vehicles[e.src as usize].id, mission.vehicles[e.dst as usize].id
        );
        let c: &mut RangeCount = out.entry(key).or_default();
        match used {
            crate::state::RangeUse::Used => c.used += 1,
            crate::state::RangeUse::Outlier => c.outliers += 1,
            crate::state::RangeUse::Unusable => c.unusable += 1,
        }
    }
    out
}

/// `summary.json`'s `navigation.<id>`: the horizontal distance between where the
/// vehicle's navigation put it and where it truly was, over every sample (`settle_s`
/// not applied), and the share of samples whose error lay within 2.45 times the
/// standard deviation it stated (the radius that holds 95 % of a circular 2-D normal
/// error: an honest navigation scores about 0.95).
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct NavigationMetrics {
    pub rms_error_m: f64,
    pub max_error_m: f64,
    pub final_error_m: f64,
    pub within_95_fraction: f64,
    /// The median of the standard deviations it stated (m).
    pub median_sd_m: f64,
    /// With ranging, the same of its agent's estimate of its own position (the
    /// navigation corrected by the ranges; a follower's, from its formation reports).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub est_rms_error_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub est_max_error_m: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub est_within_95_fraction: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub est_median_sd_m: Option<f64>,
}

/// The 2-D 95 % radius in standard deviations of one axis: sqrt(-2 ln 0.05).
pub const RADIUS_95_SD: f64 = 2.4477;

/// The radius that holds 95 % of a 2-D normal error whose axes have standard
/// deviations `a` and `b` ([`RADIUS_95_SD`] times `a` when they are equal, 1.96 times
/// the larger as the other goes to 0). The probability within `r` is the mean over an
/// angle p of 1 - exp(-r^2 / (2 (a^2 cos^2 p + b^2 sin^2 p))) (the polar integral
/// with the bearing scaled by the axes, smooth and periodic even for a line, so 32
/// points give it to 1e-5 of the larger axis); the radius is found by bisection.
pub fn radius_95(a: f64, b: f64) -> f64 {
    let (a, b) = (a.abs().max(b.abs()), a.abs().min(b.abs()));
    if a == 0.0 {
        return 0.0;
    }
    const N: usize = 32;
    let v: [f64; N] = std::array::from_fn(|k| {
        let p = (k as f64 + 0.5) * std::f64::consts::TAU / N as f64;
        (a * p.cos()).powi(2) + (b * p.sin()).powi(2)
    });
    let within = |r: f64| {
        v.iter()
            .map(|v| 1.0 - (-r * r / (2.0 * v)).exp())
            .sum::<f64>()
            / N as f64
    };
    let (mut lo, mut hi) = (1.95 * a, RADIUS_95_SD * a);
    for _ in 0..32 {
        let mid = 0.5 * (lo + hi);
        if within(mid) < 0.95 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// [`radius_95`] from a table of it over the axes' ratio (129 points, linear between
/// them: within 1e-4 of the larger axis), for a filter that states its spread at every
/// step: [`radius_95`] takes about a thousand exponentials.
pub fn radius_95_fast(a: f64, b: f64) -> f64 {
    const POINTS: usize = 129;
    static TABLE: std::sync::OnceLock<[f64; POINTS]> = std::sync::OnceLock::new();
    let (a, b) = (a.abs().max(b.abs()), a.abs().min(b.abs()));
    if a == 0.0 {
        return 0.0;
    }
    let t = TABLE
        .get_or_init(|| std::array::from_fn(|k| radius_95(1.0, k as f64 / (POINTS - 1) as f64)));
    let x = b / a * (POINTS - 1) as f64;
    let i = (x as usize).min(POINTS - 2);
    let f = x - i as f64;
    a * (t[i] + f * (t[i + 1] - t[i]))
}

/// `summary.json`'s `faults` of one vehicle: frames its gateway refused, by reason
/// (every reason of [`DropReason::is_rejection`], zero or not), states its agent
/// rejected, and the mission seconds its agent found its own navigation stale. (A
/// leader sends no formation report, so its agent's two counts stay 0.)
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct VehicleFaults {
    pub rejected_frames: BTreeMap<&'static str, u64>,
    pub rejected_states: u64,
    pub nav_stale_s: f64,
}

/// `summary.json`'s `safety`: what the envelope saw over the whole run (`settle_s` not
/// applied), from the true positions.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct SafetySummary {
    /// The smallest true distance between any two vehicles, when, and which two
    /// (`null` with a single vehicle).
    pub min_distance_m: Option<f64>,
    pub min_distance_pair: Option<[String; 2]>,
    pub min_distance_t_s: Option<f64>,
    /// Vehicle-seconds outside the geofence, and the farthest any was outside (m).
    pub geofence_outside_s: f64,
    pub geofence_max_outside_m: f64,
    /// Every follower: how long and how many times it was lost.
    pub lost: BTreeMap<String, LostCount>,
    /// The first abort of the run: the mission time at which the first vehicle's
    /// gateway took one (a put on its `abort` key, or its `[[safety.abort]]` time, at
    /// the first control tick at or after it) and that vehicle's agent took `on_end`
    /// (`null`: none). Its modem sends the frame at its next transmit opportunity.
    pub aborted_at_s: Option<f64>,
    /// After an abort, every vehicle: the mission time from which its autopilot, as
    /// its frontseat reports in `nav`, executed `safety.on_end` without a break to the
    /// end of the run (`null`: it never did). Empty (and absent) without an abort.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub on_end_s: BTreeMap<String, Option<f64>>,
    /// Every follower: how many times its autopilot dropped an expired setpoint.
    pub expired_setpoints: BTreeMap<String, u64>,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct LostCount {
    pub seconds: f64,
    pub episodes: u64,
}

/// The run's safety figures (see [`SafetySummary`]).
pub fn safety(mission: &Mission, log: &RunLog) -> SafetySummary {
    analyse(mission, log).summary.safety
}

/// Figures of a multi-process run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RuntimeStats {
    pub warp: f64,
    /// The link's overhead beyond the channel model's own delay (propagation and
    /// airtime): from the end of a reception in the model to its handling by the
    /// receiving gateway, in wall milliseconds. It includes the tick quantisation.
    pub link_overhead_p50_ms: f64,
    pub link_overhead_p99_ms: f64,
    pub link_overhead_samples: u64,
    /// Control ticks with no navigation sample recorded (filled from the previous one).
    pub missing_samples: u64,
}

/// One follower's true errors and desired positions over time.
#[derive(Debug, Clone, Default)]
pub struct FollowerSeries {
    pub vehicle: usize,
    pub t_s: Vec<f64>,
    pub ex: Vec<f64>,
    pub ey: Vec<f64>,
    pub desired: Vec<Point>,
}

/// What a run folder is made of.
#[derive(Debug, Clone)]
pub struct Report {
    pub summary: Summary,
    /// Every follower's errors over time, for a run of at most
    /// [`crate::analysis::MAX_NAMED`] followers (their desired positions too with at
    /// most that many vehicles); none for a fleet.
    pub series: Vec<FollowerSeries>,
    /// A fleet's errors at each instant (more than `MAX_NAMED` followers).
    pub fleet: Option<FleetErrors>,
    /// Every vehicle's true track, `(e, n)` per tick.
    pub tracks: Vec<Vec<(f64, f64)>>,
}

pub(crate) fn round4(x: f64) -> f64 {
    round(x * 1e4) / 1e4
}

/// Computes every follower's true errors (against the true state of its leader, in the
/// true frame of the top leader's `frame`: its true bearing to its current waypoint,
/// its true heading, or its planned path's tangent where it is along it; and in its
/// leader's true heading frame) and the summary, from a whole log (see
/// [`crate::analysis::Analysis`], which does it tick by tick).
pub fn analyse(mission: &Mission, log: &RunLog) -> Report {
    analyse_writing(mission, log, None).expect("no trace to write")
}

/// [`analyse`], writing `trace.csv` to `trace` as it goes.
pub fn analyse_writing<'a>(
    mission: &'a Mission,
    log: &RunLog,
    trace: Option<Box<dyn std::io::Write + 'a>>,
) -> std::io::Result<Report> {
    let mut a = Analysis::new(mission, trace)?;
    for row in log.samples.chunks(log.vehicles.max(1)) {
        a.push(row)?;
    }
    a.finish(&log.events)
}

/// Every follower's link from its leader (and with acoustic `poll` its requests back),
/// by `"leader->follower"`.
pub(crate) fn account_links(
    mission: &Mission,
    events: &[LinkEvent],
) -> BTreeMap<String, LinkCount> {
    let mut links = BTreeMap::new();
    for (i, v) in mission.vehicles.iter().enumerate() {
        let Role::Follower(f) = &v.role else { continue };
        let mut link = count_link(events, f.leader_index as u16, i as u16);
        if mission.mac.kind == MacKind::Poll && mission.channel.kind == ChannelKind::Acoustic {
            link.requests = Some(count_requests(events, i as u16, f.leader_index as u16));
        }
        links.insert(format!("{}->{}", f.leader, v.id), link);
    }
    links
}

/// State frames on the directed link `src -> dst`: every transmission of `src` counts
/// as sent; each is either delivered to `dst` or lost, so `delivered + lost = sent`.
fn count_link(events: &[LinkEvent], src: u16, dst: u16) -> LinkCount {
    let mut c = LinkCount::default();
    let mut from_gateway = false;
    for e in events
        .iter()
        .filter(|e| e.src == src && e.frame == FrameKind::State)
    {
        match e.kind {
            LinkEventKind::Tx | LinkEventKind::Sent => {
                from_gateway |= e.kind == LinkEventKind::Sent;
                c.sent += 1;
                // On a serial link the water carries the framed bytes; the codec's own
                // size is what the receiving gateway decoded, so that wins below.
                if c.frame_bytes == 0 {
                    c.frame_bytes = e.bytes as u64;
                }
            }
            LinkEventKind::Rx if e.dst == dst => {
                c.delivered += 1;
                c.frame_bytes = e.bytes as u64;
            }
            LinkEventKind::Drop(r) if e.dst == dst => {
                c.lost += 1;
                *c.drops.entry(r.name()).or_default() += 1;
            }
            _ => {}
        }
    }
    account_unseen(
        from_gateway,
        &mut c.sent,
        c.delivered,
        &mut c.lost,
        &mut c.drops,
    );
    c
}

/// Frames with no outcome at the receiver: over a serial modem, a frame garbled on the
/// serial line (or sent while its port was gone) never reaches the gateway as a frame,
/// so nothing can name it. They are lost with reason `serial`, so that
/// `delivered + lost = sent` holds on every link.
/// In a record without the water's events (`from_gateway`: the transmissions are the
/// senders' own `sent`), a frame with no outcome at its receiver was lost somewhere
/// on the way that no record saw (the water: outage, range, collision, burst; or a
/// serial line): reason `unheard`.
fn account_unseen(
    from_gateway: bool,
    sent: &mut u64,
    delivered: u64,
    lost: &mut u64,
    drops: &mut BTreeMap<&'static str, u64>,
) {
    if delivered + *lost < *sent {
        let n = *sent - delivered - *lost;
        *lost += n;
        let reason = if from_gateway { UNHEARD } else { SERIAL_LOSS };
        *drops.entry(reason).or_default() += n;
    }
}

/// The drop reason of a frame that vanished on a serial line (see `account_unseen`).
pub const SERIAL_LOSS: &str = "serial";

/// The drop reason of a frame that only its sender's record has, and no receiver
/// (see `account_unseen`).
pub const UNHEARD: &str = "unheard";

/// Poll requests from `src` to the leader `dst` it asks.
fn count_requests(events: &[LinkEvent], src: u16, dst: u16) -> FrameCount {
    let mut c = FrameCount::default();
    let mut from_gateway = false;
    for e in events
        .iter()
        .filter(|e| e.src == src && e.dst == dst && e.frame == FrameKind::Request)
    {
        match e.kind {
            LinkEventKind::Tx => c.sent += 1,
            LinkEventKind::Sent => {
                from_gateway = true;
                c.sent += 1;
            }
            LinkEventKind::Rx => c.delivered += 1,
            LinkEventKind::Drop(r) => {
                c.lost += 1;
                *c.drops.entry(r.name()).or_default() += 1;
            }
            LinkEventKind::Abort(_) | LinkEventKind::ClockSkew { .. } => {}
            LinkEventKind::Range { .. } => {}
        }
    }
    account_unseen(
        from_gateway,
        &mut c.sent,
        c.delivered,
        &mut c.lost,
        &mut c.drops,
    );
    c
}

/// A compass heading in degrees rounded to 0.01, in [0, 360) after the rounding too.
pub(crate) fn heading_2dp(h: f64) -> f64 {
    let d = round(rad_to_compass_deg(h) * 100.0) / 100.0;
    if d >= 360.0 {
        0.0
    } else {
        d
    }
}

/// One frame event as the JSON object of `events.jsonl` (and of the runtime's event
/// keys): `dst` is null on a broadcast's `tx`; a poll request's `tx` names the leader.
pub fn event_json(mission: &Mission, e: &LinkEvent) -> serde_json::Value {
    let id = |i: u16| mission.vehicles[i as usize].id.as_str();
    let (event, reason) = match e.kind {
        LinkEventKind::Tx => ("tx", None),
        LinkEventKind::Sent => ("sent", None),
        LinkEventKind::Rx => ("rx", None),
        LinkEventKind::Drop(r) => ("drop", Some(r.name())),
        LinkEventKind::Abort(c) => ("abort", Some(c.name())),
        LinkEventKind::ClockSkew { reason, .. } => ("clock-skew", Some(reason.name())),
        LinkEventKind::Range { used, .. } => ("range", Some(used.name())),
    };
    let dst = match e.kind {
        LinkEventKind::Tx | LinkEventKind::Sent if e.dst == e.src => None,
        _ => Some(id(e.dst)),
    };
    let mut obj = serde_json::json!({
        "t_s": round(e.t_s * 1e6) / 1e6,
        "event": event,
        "src": id(e.src),
        "dst": dst,
        "seq": e.seq,
        "bytes": e.bytes,
        "kind": e.frame.name(),
    });
    if let Some(r) = reason {
        obj["reason"] = r.into();
    }
    if let LinkEventKind::ClockSkew { offset_ms, .. } = e.kind {
        obj["offset_s"] = (offset_ms as f64 / 1e3).into();
    }
    if let LinkEventKind::Range {
        range_cm, sd_cm, ..
    } = e.kind
    {
        obj["range_m"] = (range_cm as f64 / 100.0).into();
        obj["sd_m"] = (sd_cm as f64 / 100.0).into();
    }
    obj
}

/// The ranges of vehicle `dst`'s `formation` report of `t_s`, as its run's record keeps
/// them (one from a sender the mission does not have is left out).
pub fn range_events(
    m: &Mission,
    dst: usize,
    t_s: f64,
    ranges: &[crate::topics::RangeMsg],
) -> Vec<LinkEvent> {
    ranges
        .iter()
        .filter_map(|r| {
            let src = m.vehicle_index(&r.src)? as u16;
            Some(range_event(
                t_s, src, dst as u16, r.seq, r.range_m, r.sd_m, r.used,
            ))
        })
        .collect()
}

/// A range an agent took, as its run's record keeps it (see [`LinkEventKind::Range`]).
pub fn range_event(
    t_s: f64,
    src: u16,
    dst: u16,
    seq: u32,
    range_m: f64,
    sd_m: f64,
    used: crate::state::RangeUse,
) -> LinkEvent {
    let cm = |x: f64| round(x.clamp(0.0, 4e7) * 100.0) as u32;
    LinkEvent {
        t_s,
        src,
        dst,
        seq,
        bytes: 0,
        frame: FrameKind::State,
        kind: LinkEventKind::Range {
            used,
            range_cm: cm(range_m),
            sd_cm: cm(sd_m),
        },
    }
}

/// One event as a run's record writes it (`events.jsonl`, `run.mcap`): a gateway's own
/// `sent` that stands for the frame's transmission ([`resolve_sent`]) is its `tx`.
pub fn record_event_json(mission: &Mission, e: &LinkEvent) -> serde_json::Value {
    let mut v = event_json(mission, e);
    if e.kind == LinkEventKind::Sent {
        v["event"] = "tx".into();
    }
    v
}

/// The inverse of [`event_json`]; `None` for an object that is not one.
pub fn parse_event(mission: &Mission, v: &serde_json::Value) -> Option<LinkEvent> {
    let idx = |k: &str| -> Option<u16> {
        let id = v.get(k)?.as_str()?;
        mission.vehicle_index(id).map(|i| i as u16)
    };
    let src = idx("src")?;
    let reason = || {
        let r = v.get("reason")?.as_str()?;
        DropReason::ALL.iter().copied().find(|d| d.name() == r)
    };
    let kind = match v.get("event")?.as_str()? {
        "tx" => LinkEventKind::Tx,
        "sent" => LinkEventKind::Sent,
        "rx" => LinkEventKind::Rx,
        "drop" => LinkEventKind::Drop(reason()?),
        "abort" => {
            let r = v.get("reason")?.as_str()?;
            LinkEventKind::Abort(*AbortCause::ALL.iter().find(|c| c.name() == r)?)
        }
        "clock-skew" => LinkEventKind::ClockSkew {
            reason: reason()?,
            offset_ms: round(v.get("offset_s")?.as_f64()? * 1e3) as i64,
        },
        "range" => {
            let r = v.get("reason")?.as_str()?;
            LinkEventKind::Range {
                used: *crate::state::RangeUse::ALL.iter().find(|u| u.name() == r)?,
                range_cm: round(v.get("range_m")?.as_f64()? * 100.0) as u32,
                sd_cm: round(v.get("sd_m")?.as_f64()? * 100.0) as u32,
            }
        }
        _ => return None,
    };
    Some(LinkEvent {
        t_s: v.get("t_s")?.as_f64()?,
        src,
        dst: idx("dst").unwrap_or(src),
        seq: v.get("seq")?.as_u64()? as u32,
        bytes: v.get("bytes")?.as_u64()? as u32,
        frame: FrameKind::deserialize(v.get("kind")?).ok()?,
        kind,
    })
}

/// The run's `events.jsonl`: one JSON object per line for every frame event (and every
/// vehicle's `abort` and every clock report), in the order they happened.
pub fn events_jsonl(mission: &Mission, events: &[LinkEvent]) -> String {
    let mut out = String::with_capacity(events.len() * 96);
    for e in events {
        out.push_str(&record_event_json(mission, e).to_string());
        out.push('\n');
    }
    out
}

/// The summary as pretty JSON with a trailing newline.
pub fn summary_json(summary: &Summary) -> String {
    let mut s = serde_json::to_string_pretty(summary).expect("summary serialises");
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn the_95_radius_of_an_ellipse_runs_from_the_1d_to_the_circles() {
        // A circle: sqrt(-2 ln 0.05) = 2.4477 standard deviations.
        assert!((radius_95(1.0, 1.0) - 2.4477).abs() < 1e-3);
        // A line: the 1-D normal's 1.960.
        assert!((radius_95(1.0, 0.0) - 1.960).abs() < 2e-3);
        assert!((radius_95(0.0, 3.0) - 3.0 * 1.960).abs() < 6e-3);
        // In between, and the same whichever axis is the larger; a Monte Carlo of
        // (0.036, 0.01), a DVL's heading and scale spreads, holds 95 % within it.
        let r = radius_95(0.036, 0.01);
        assert_eq!(r, radius_95(0.01, 0.036));
        assert!(r > 1.96 * 0.036 && r < 2.4477 * 0.036, "{r}");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let normal =
            |r: &mut rand_chacha::ChaCha8Rng| -> f64 { r.sample(rand_distr::StandardNormal) };
        let n = 200_000;
        let inside = (0..n)
            .filter(|_| {
                let (x, y) = (0.036 * normal(&mut rng), 0.01 * normal(&mut rng));
                x.hypot(y) <= r
            })
            .count();
        let f = inside as f64 / n as f64;
        assert!((f - 0.95).abs() < 0.002, "{f}");
        // The table's: within 1e-4 of the larger axis everywhere, exact at its points.
        for k in 0..=1000 {
            let b = k as f64 / 1000.0;
            let (fast, slow) = (radius_95_fast(3.0, 3.0 * b), radius_95(3.0, 3.0 * b));
            assert!((fast - slow).abs() < 3e-4, "{b}: {fast} against {slow}");
        }
        assert_eq!(radius_95_fast(0.0, 0.0), 0.0);
        assert_eq!(radius_95_fast(2.0, 1.0), radius_95_fast(1.0, 2.0));
    }

    #[test]
    fn a_gateways_sent_events_stand_for_the_water_only_where_it_has_none() {
        let ev = |src: u16, frame: FrameKind, kind: LinkEventKind| LinkEvent {
            t_s: 1.0,
            src,
            dst: src,
            seq: 7,
            bytes: 23,
            frame,
            kind,
        };
        use FrameKind::{Request, State};
        use LinkEventKind::{Rx, Sent, Tx};
        let mut events = vec![
            // Vehicle 0's states went on the water: its own record of them goes.
            ev(0, State, Tx),
            ev(0, State, Sent),
            // Nothing of the water for its requests, nor for vehicle 1: theirs stay, as tx.
            ev(0, Request, Sent),
            ev(1, State, Sent),
            ev(1, State, Rx),
        ];
        resolve_sent(&mut events);
        assert_eq!(
            events,
            vec![
                ev(0, State, Tx),
                ev(0, Request, Sent),
                ev(1, State, Sent),
                ev(1, State, Rx)
            ]
        );
        // The record's files show the one that stands as a tx.
        let m = Mission::parse(crate::mission::EXAMPLE).unwrap();
        assert_eq!(record_event_json(&m, &events[1])["event"], "tx");
        assert_eq!(event_json(&m, &events[1])["event"], "sent");
        // Counted as sent; one heard, one that no record saw arrive: `unheard`.
        let mut e2 = ev(1, State, Sent);
        e2.seq = 8;
        let mut rx = ev(1, State, Rx);
        rx.dst = 0;
        let c = count_link(&[ev(1, State, Sent), rx, e2], 1, 0);
        assert_eq!((c.sent, c.delivered, c.lost), (2, 1, 1));
        assert_eq!(c.drops.get(UNHEARD), Some(&1));
    }

    #[test]
    fn events_round_trip_through_json() {
        let m = Mission::parse(crate::mission::EXAMPLE).unwrap();
        for e in [
            LinkEvent {
                t_s: 1.25,
                src: 0,
                dst: 0,
                seq: 3,
                bytes: 23,
                frame: FrameKind::State,
                kind: LinkEventKind::Tx,
            },
            LinkEvent {
                t_s: 2.5,
                src: 1,
                dst: 0,
                seq: 4,
                bytes: 14,
                frame: FrameKind::Request,
                kind: LinkEventKind::Tx,
            },
            LinkEvent {
                t_s: 3.0,
                src: 0,
                dst: 1,
                seq: 3,
                bytes: 23,
                frame: FrameKind::State,
                kind: LinkEventKind::Drop(DropReason::HalfDuplex),
            },
            LinkEvent {
                t_s: 3.5,
                src: 0,
                dst: 1,
                seq: 3,
                bytes: 23,
                frame: FrameKind::State,
                kind: LinkEventKind::Rx,
            },
            LinkEvent {
                t_s: 4.0,
                src: 1,
                dst: 1,
                seq: 40,
                bytes: 14,
                frame: FrameKind::Abort,
                kind: LinkEventKind::Tx,
            },
            LinkEvent {
                t_s: 4.2,
                src: 1,
                dst: 0,
                seq: 40,
                bytes: 0,
                frame: FrameKind::Abort,
                kind: LinkEventKind::Abort(AbortCause::Heard),
            },
            LinkEvent {
                t_s: 60.2,
                src: 0,
                dst: 1,
                seq: 600,
                bytes: 23,
                frame: FrameKind::State,
                kind: LinkEventKind::ClockSkew {
                    reason: DropReason::Replay,
                    offset_ms: -3250,
                },
            },
        ] {
            let v = event_json(&m, &e);
            assert_eq!(parse_event(&m, &v), Some(e), "{v}");
        }
        assert_eq!(
            event_json(
                &m,
                &LinkEvent {
                    t_s: 0.0,
                    src: 0,
                    dst: 0,
                    seq: 0,
                    bytes: 1,
                    frame: FrameKind::State,
                    kind: LinkEventKind::Tx
                }
            )["dst"],
            serde_json::Value::Null
        );
    }

    #[test]
    fn the_first_abort_and_each_vehicles_on_end_come_from_the_log() {
        let m = Mission::parse(crate::mission::EXAMPLE).unwrap();
        let cp = m.sim.control_period_s;
        let sample = |mode| Sample {
            pos: Point::new(0.0, 0.0),
            depth_m: 0.0,
            belief: None,
            believed_error: None,
            estimate: None,
            heading: 0.0,
            speed_mps: 0.0,
            estimate_age_s: None,
            lost: false,
            setpoint_expired: false,
            autopilot: Some(mode),
            nav_stale: false,
            rejected_states: 0,
            setpoint: None,
            link: None,
        };
        // Ten ticks; vehicle 0 takes the abort at tick 3 and holds from tick 4 on;
        // vehicle 1 takes it at tick 5 but holds only from tick 8 (a lost spell before
        // that does not count: it held at 6, tracked at 7).
        let mut log = RunLog::new(2);
        for k in 0..10 {
            log.samples.push(sample(if k >= 4 {
                ModeName::Hold
            } else {
                ModeName::Track
            }));
            log.samples.push(sample(match k {
                6 | 8.. => ModeName::Hold,
                _ => ModeName::Track,
            }));
        }
        let abort = |k: u64, dst: u16, cause| LinkEvent {
            t_s: m.tick_time(k),
            src: 0,
            dst,
            seq: 0,
            bytes: 0,
            frame: FrameKind::Abort,
            kind: LinkEventKind::Abort(cause),
        };
        let s = safety(&m, &log);
        assert_eq!((s.aborted_at_s, s.on_end_s.len()), (None, 0), "no abort");
        log.events = vec![
            abort(5, 1, AbortCause::Heard),
            abort(3, 0, AbortCause::Local),
        ];
        let s = safety(&m, &log);
        assert_eq!(s.aborted_at_s, Some(round4(3.0 * cp)));
        assert_eq!(s.on_end_s["auv1"], Some(round4(4.0 * cp)));
        assert_eq!(s.on_end_s["auv2"], Some(round4(8.0 * cp)));
        // One that never takes it has no time; nor one not in on_end at the end.
        log.events.truncate(1);
        log.samples[2 * 9 + 1] = sample(ModeName::Track);
        let s = safety(&m, &log);
        assert_eq!((s.on_end_s["auv1"], s.on_end_s["auv2"]), (None, None));
        assert_eq!(s.aborted_at_s, Some(round4(5.0 * cp)));
    }
}
