//! `run.mcap`: a run's record as an MCAP file that Foxglove opens. It is fed by the
//! run's analysis, tick by tick (`core::analysis::TickSink`), so `shoal sim` and `shoal
//! up` write it with the same code from the same samples as `trace.csv`, and `shoal
//! sim`'s is deterministic like its other files.
//!
//! Channels (JSON messages, each with a JSON schema; log and publish times are mission
//! time, so a run starts at the Unix epoch in Foxglove's timeline):
//!
//! | topic | schema | what | when |
//! | --- | --- | --- | --- |
//! | `/shoal/<id>/nav` | `shoal.Nav` | the vehicle's `nav` payload (docs/interface.md) | every control tick |
//! | `/shoal/<id>/belief` | `shoal.Belief` | where the vehicle's navigation put it and the uncertainty it stated, beside the truth on `nav` (only for a vehicle whose navigation is not `perfect`) | every control tick |
//! | `/shoal/<id>/setpoint` | `shoal.Setpoint` | the setpoint its agent gave (the `setpoint` payload, docs/interface.md) | every control tick it came for |
//! | `/shoal/<id>/gateway_status` | `shoal.GatewayStatus` | its gateway's `gateway/status`: link up or down, frames in and out, frames dropped, the clock watch's verdict | every mission second it came for |
//! | `/shoal/<id>/formation_error` | `shoal.FormationError` | a follower's true error in its top leader's frame and its estimate age (`trace.csv`'s `ex_m`, `ey_m`, `estimate_age_s`), lost or not | every control tick |
//! | `/shoal/link` | `shoal.LinkEvent` | every line of `events.jsonl` | at its time |
//! | `/shoal/<id>/location` | `foxglove.LocationFix` | the vehicle on the globe (only with `[origin]`) | every second |
//! | `/shoal/scene` | `foxglove.SceneUpdate` | every vehicle (an arrow along its heading, and its name) and every follower's slot, in frame `enu` (x east, y north) | every second |
//! | `/shoal/exchanges` | `foxglove.SceneUpdate` | the acoustic exchanges: a line from sender to receiver per directed link with a frame received (green) or lost (red) in that second, each shown for 5 s | each second with one |

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use anyhow::{Context, Result};
use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};
use serde::Serialize;
use serde_json::ser::Formatter;
use shoal_core::analysis::TickSink;
use shoal_core::geodesy::Origin;
use shoal_core::mission::Role;
use shoal_core::record::{record_event_json, LinkEvent, LinkEventKind, Sample};
use shoal_core::state::Nav;
use shoal_core::topics::{ModeName, NavMsg, SetpointMsg};
use shoal_core::{Mission, Point};

/// The file's name in the run folder.
pub const RUN_MCAP: &str = "run.mcap";

/// The frame of the scene's positions: east, north, up from the mission's `(0, 0)`.
pub const SCENE_FRAME: &str = "enu";

const NAV_SCHEMA: &str = r#"{"title":"shoal.Nav","description":"A vehicle's navigation, as the nav key carries it","type":"object","properties":{"t_s":{"type":"number","description":"mission time (s)"},"e_m":{"type":"number","description":"east of the mission origin (m)"},"n_m":{"type":"number","description":"north of the mission origin (m)"},"heading_deg":{"type":"number","description":"compass heading (degrees)"},"speed_mps":{"type":"number","description":"speed through the water (m/s)"},"autopilot":{"type":"string","enum":["track","hold","stop"]},"setpoint_expired":{"type":"boolean"},"lat_deg":{"type":"number"},"lon_deg":{"type":"number"},"depth_m":{"type":"number","description":"depth below the surface (m); absent at the surface"}},"required":["t_s","e_m","n_m","heading_deg","speed_mps"]}"#;

const BELIEF_SCHEMA: &str = r#"{"title":"shoal.Belief","description":"Where a vehicle's navigation put it, and the uncertainty it stated (the nav topic has the truth)","type":"object","properties":{"t_s":{"type":"number","description":"mission time (s)"},"e_m":{"type":"number","description":"east of the mission origin (m)"},"n_m":{"type":"number","description":"north of the mission origin (m)"},"depth_m":{"type":"number","description":"depth below the surface (m); absent at the surface"},"sd_m":{"type":"number","description":"the stated uncertainty: one axis's standard deviation (m)"}},"required":["t_s","e_m","n_m","sd_m"]}"#;

const SETPOINT_SCHEMA: &str = r#"{"title":"shoal.Setpoint","description":"What a vehicle's agent asks of its autopilot, as the setpoint key carries it","type":"object","properties":{"t_s":{"type":"number","description":"mission time of the tick it was given at (s)"},"heading_deg":{"type":"number","description":"compass heading to steer (degrees)"},"speed_mps":{"type":"number","description":"speed through the water (m/s)"},"mode":{"type":"string","enum":["track","hold","stop"]},"valid_until_s":{"type":"number","description":"mission time after which the autopilot drops it"},"hold_e_m":{"type":"number","description":"where a hold loiters, east (m)"},"hold_n_m":{"type":"number","description":"where a hold loiters, north (m)"},"depth_m":{"type":"number","description":"the depth to hold (m); absent: the surface"}},"required":["t_s","heading_deg","speed_mps","mode"]}"#;

const GATEWAY_SCHEMA: &str = r#"{"title":"shoal.GatewayStatus","description":"A vehicle's gateway status (the gateway/status key, less its drops by reason, last error and clock detail)","type":"object","properties":{"t_s":{"type":"number"},"link":{"type":"string","enum":["up","down"],"description":"the modem's port, or the simulated water"},"frames_in":{"type":"integer","description":"frames heard from the link so far"},"frames_out":{"type":"integer","description":"frames handed to the link so far"},"dropped":{"type":"integer","description":"frames dropped so far, every reason"},"clock_suspect":{"type":"boolean","description":"some source's clock looks apart from this one"}},"required":["t_s","link","frames_in","frames_out","dropped","clock_suspect"]}"#;

const FORMATION_SCHEMA: &str = r#"{"title":"shoal.FormationError","description":"A follower's true error from its slot in its top leader's frame (trace.csv)","type":"object","properties":{"t_s":{"type":"number"},"ex_m":{"type":"number","description":"along the frame, positive ahead of the slot (m)"},"ey_m":{"type":"number","description":"across the frame, positive to starboard of the slot (m)"},"estimate_age_s":{"type":["number","null"],"description":"age of the leader state it steers by (s); null before the first"},"lost":{"type":"boolean"}},"required":["t_s","ex_m","ey_m","estimate_age_s","lost"]}"#;

const LINK_SCHEMA: &str = r#"{"title":"shoal.LinkEvent","description":"A frame event on a directed link, as a line of events.jsonl","type":"object","properties":{"t_s":{"type":"number"},"event":{"type":"string","enum":["tx","rx","drop","abort","clock-skew"]},"src":{"type":"string"},"dst":{"type":["string","null"]},"seq":{"type":"integer"},"bytes":{"type":"integer"},"kind":{"type":"string"},"reason":{"type":"string"},"offset_s":{"type":"number"}},"required":["t_s","event","src","dst","seq","bytes","kind"]}"#;

// Foxglove's well-known schemas, the parts of them shoal fills (the titles are what
// Foxglove's panels recognise).
const TIME: &str = r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#;
const VECTOR3: &str = r#"{"title":"foxglove.Vector3","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}},"required":["x","y","z"]}"#;
const QUATERNION: &str = r#"{"title":"foxglove.Quaternion","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}},"required":["x","y","z","w"]}"#;
const COLOR: &str = r#"{"title":"foxglove.Color","type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}},"required":["r","g","b","a"]}"#;
const POINT3: &str = r#"{"title":"foxglove.Point3","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}},"required":["x","y","z"]}"#;

fn location_schema() -> String {
    format!(
        r#"{{"title":"foxglove.LocationFix","description":"A navigation satellite fix for any Global Navigation Satellite System","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"latitude":{{"type":"number"}},"longitude":{{"type":"number"}},"altitude":{{"type":"number"}},"position_covariance":{{"type":"array","items":{{"type":"number"}},"minItems":9,"maxItems":9}},"position_covariance_type":{{"type":"integer","enum":[0,1,2,3]}},"heading":{{"type":"number"}},"color":{COLOR}}},"required":["timestamp","frame_id","latitude","longitude","altitude","position_covariance","position_covariance_type"]}}"#
    )
}

fn scene_schema() -> String {
    let pose = format!(
        r#"{{"title":"foxglove.Pose","type":"object","properties":{{"position":{VECTOR3},"orientation":{QUATERNION}}},"required":["position","orientation"]}}"#
    );
    let arrow = format!(
        r#"{{"title":"foxglove.ArrowPrimitive","type":"object","properties":{{"pose":{pose},"shaft_length":{{"type":"number"}},"shaft_diameter":{{"type":"number"}},"head_length":{{"type":"number"}},"head_diameter":{{"type":"number"}},"color":{COLOR}}},"required":["pose","shaft_length","shaft_diameter","head_length","head_diameter","color"]}}"#
    );
    let cube = format!(
        r#"{{"title":"foxglove.CubePrimitive","type":"object","properties":{{"pose":{pose},"size":{VECTOR3},"color":{COLOR}}},"required":["pose","size","color"]}}"#
    );
    let text = format!(
        r#"{{"title":"foxglove.TextPrimitive","type":"object","properties":{{"pose":{pose},"billboard":{{"type":"boolean"}},"font_size":{{"type":"number"}},"scale_invariant":{{"type":"boolean"}},"color":{COLOR},"text":{{"type":"string"}}}},"required":["pose","billboard","font_size","scale_invariant","color","text"]}}"#
    );
    let line = format!(
        r#"{{"title":"foxglove.LinePrimitive","type":"object","properties":{{"type":{{"type":"integer","enum":[0,1,2]}},"pose":{pose},"thickness":{{"type":"number"}},"scale_invariant":{{"type":"boolean"}},"points":{{"type":"array","items":{POINT3}}},"color":{COLOR},"colors":{{"type":"array","items":{COLOR}}},"indices":{{"type":"array","items":{{"type":"integer","minimum":0}}}}}},"required":["type","pose","thickness","scale_invariant","points","color","colors","indices"]}}"#
    );
    let entity = format!(
        r#"{{"title":"foxglove.SceneEntity","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"id":{{"type":"string"}},"lifetime":{TIME},"frame_locked":{{"type":"boolean"}},"arrows":{{"type":"array","items":{arrow}}},"cubes":{{"type":"array","items":{cube}}},"texts":{{"type":"array","items":{text}}},"lines":{{"type":"array","items":{line}}}}},"required":["timestamp","frame_id","id","lifetime","frame_locked"]}}"#
    );
    format!(
        r#"{{"title":"foxglove.SceneUpdate","description":"An update to the entities displayed in a 3D scene","type":"object","properties":{{"deletions":{{"type":"array","items":{{"type":"object"}}}},"entities":{{"type":"array","items":{entity}}}}},"required":["deletions","entities"]}}"#
    )
}

/// Nanoseconds of mission time `t_s` (never negative).
fn nanos(t_s: f64) -> u64 {
    shoal_core::fixed::round(t_s.max(0.0) * 1e9) as u64
}

/// `x` to the nearest `1 / per`.
fn round(x: f64, per: f64) -> f64 {
    shoal_core::fixed::round(x * per) / per
}

/// The quaternion of a rotation by `yaw` (radians, counter-clockwise from east) about up.
fn yaw(yaw: f64) -> Quaternion {
    let (s, c) = (yaw / 2.0).sin_cos();
    Quaternion {
        x: 0.0,
        y: 0.0,
        z: round(s, 1e4),
        w: round(c, 1e4),
    }
}

// Foxglove's messages, the fields shoal fills.
#[derive(Serialize, Clone, Copy)]
struct Time {
    sec: u64,
    nsec: u64,
}
#[derive(Serialize, Clone, Copy)]
struct Vector3 {
    x: f64,
    y: f64,
    z: f64,
}
#[derive(Serialize, Clone, Copy)]
struct Quaternion {
    x: f64,
    y: f64,
    z: f64,
    w: f64,
}
#[derive(Serialize, Clone, Copy)]
struct Color {
    r: f64,
    g: f64,
    b: f64,
    a: f64,
}
#[derive(Serialize, Clone, Copy)]
struct Pose {
    position: Vector3,
    orientation: Quaternion,
}
#[derive(Serialize)]
struct Arrow {
    pose: Pose,
    shaft_length: f64,
    shaft_diameter: f64,
    head_length: f64,
    head_diameter: f64,
    color: Color,
}
#[derive(Serialize)]
struct Cube {
    pose: Pose,
    size: Vector3,
    color: Color,
}
#[derive(Serialize)]
struct Text {
    pose: Pose,
    billboard: bool,
    font_size: f64,
    scale_invariant: bool,
    color: Color,
    text: String,
}
#[derive(Serialize, Clone, Copy)]
struct Point3 {
    x: f64,
    y: f64,
    z: f64,
}
#[derive(Serialize)]
struct Line {
    /// 2: a list of segments, each two points.
    #[serde(rename = "type")]
    kind: u8,
    pose: Pose,
    thickness: f64,
    scale_invariant: bool,
    points: Vec<Point3>,
    color: Color,
    colors: Vec<Color>,
    indices: Vec<u32>,
}
#[derive(Serialize)]
struct Entity {
    timestamp: Time,
    frame_id: &'static str,
    id: String,
    lifetime: Time,
    frame_locked: bool,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    arrows: Vec<Arrow>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    cubes: Vec<Cube>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    texts: Vec<Text>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    lines: Vec<Line>,
}
#[derive(Serialize)]
struct SceneUpdate {
    deletions: Vec<u8>,
    entities: Vec<Entity>,
}
#[derive(Serialize)]
struct LocationFix<'a> {
    timestamp: Time,
    frame_id: &'a str,
    latitude: f64,
    longitude: f64,
    altitude: f64,
    position_covariance: [f64; 9],
    position_covariance_type: u8,
    heading: f64,
}

fn stamp(t_s: f64) -> Time {
    let ns = nanos(t_s);
    Time {
        sec: ns / 1_000_000_000,
        nsec: ns % 1_000_000_000,
    }
}

fn color(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// A `/shoal/<id>/gateway_status` message.
#[derive(serde::Serialize)]
struct GatewayStatus {
    t_s: f64,
    link: &'static str,
    frames_in: u64,
    frames_out: u64,
    dropped: u64,
    clock_suspect: bool,
}

/// A `/shoal/<id>/formation_error` message.
#[derive(serde::Serialize)]
struct FormationError {
    t_s: f64,
    ex_m: f64,
    ey_m: f64,
    estimate_age_s: Option<f64>,
    lost: bool,
}

/// A JSON object written into a buffer field by field, byte for byte as serde_json
/// writes the same struct (its keys are plain names; its numbers go through serde_json's
/// own formatter). For the messages of every tick: a fleet's run writes millions.
struct Obj<'b> {
    buf: &'b mut Vec<u8>,
    first: bool,
}

impl<'b> Obj<'b> {
    fn new(buf: &'b mut Vec<u8>) -> Self {
        buf.clear();
        Obj::open(buf)
    }

    /// An object inside the one being written.
    fn open(buf: &'b mut Vec<u8>) -> Self {
        buf.push(b'{');
        Obj { buf, first: true }
    }

    fn u64(&mut self, k: &str, x: u64) {
        // Writing to a Vec cannot fail.
        let _ = serde_json::ser::CompactFormatter.write_u64(self.key(k), x);
    }

    fn str(&mut self, k: &str, x: &str) {
        let _ = serde_json::to_writer(&mut *self.key(k), x);
    }

    fn obj(&mut self, k: &str, f: impl FnOnce(&mut Obj)) {
        let mut o = Obj::open(self.key(k));
        f(&mut o);
        o.end();
    }

    fn list<T>(&mut self, k: &str, items: &[T], f: impl Fn(&mut Obj, &T)) {
        let b = self.key(k);
        b.push(b'[');
        for (i, it) in items.iter().enumerate() {
            if i > 0 {
                b.push(b',');
            }
            let mut o = Obj::open(b);
            f(&mut o, it);
            o.end();
        }
        b.push(b']');
    }

    /// A list it skips when empty, as serde's `skip_serializing_if = "Vec::is_empty"`.
    fn some_list<T>(&mut self, k: &str, items: &[T], f: impl Fn(&mut Obj, &T)) {
        if !items.is_empty() {
            self.list(k, items, f);
        }
    }

    fn time(&mut self, k: &str, t: Time) {
        self.obj(k, |o| {
            o.u64("sec", t.sec);
            o.u64("nsec", t.nsec);
        });
    }

    fn xyz(&mut self, k: &str, p: (f64, f64, f64)) {
        self.obj(k, |o| o.xyz_fields(p));
    }

    fn xyz_fields(&mut self, (x, y, z): (f64, f64, f64)) {
        self.f64("x", x);
        self.f64("y", y);
        self.f64("z", z);
    }

    fn color(&mut self, k: &str, c: Color) {
        self.obj(k, |o| o.color_fields(c));
    }

    fn color_fields(&mut self, c: Color) {
        self.f64("r", c.r);
        self.f64("g", c.g);
        self.f64("b", c.b);
        self.f64("a", c.a);
    }

    /// A list of integers.
    fn ints(&mut self, k: &str, items: impl Iterator<Item = u64>) {
        let b = self.key(k);
        b.push(b'[');
        for (i, x) in items.enumerate() {
            if i > 0 {
                b.push(b',');
            }
            let _ = serde_json::ser::CompactFormatter.write_u64(b, x);
        }
        b.push(b']');
    }

    fn pose(&mut self, k: &str, p: Pose) {
        self.obj(k, |o| {
            let v = p.position;
            o.xyz("position", (v.x, v.y, v.z));
            o.obj("orientation", |o| {
                let q = p.orientation;
                o.f64("x", q.x);
                o.f64("y", q.y);
                o.f64("z", q.z);
                o.f64("w", q.w);
            });
        });
    }

    fn key(&mut self, k: &str) -> &mut Vec<u8> {
        if !self.first {
            self.buf.push(b',');
        }
        self.first = false;
        self.buf.push(b'"');
        self.buf.extend_from_slice(k.as_bytes());
        self.buf.extend_from_slice(b"\":");
        self.buf
    }

    fn f64(&mut self, k: &str, x: f64) {
        let b = self.key(k);
        if x.is_finite() {
            // Writing to a Vec cannot fail.
            let _ = serde_json::ser::CompactFormatter.write_f64(b, x);
        } else {
            b.extend_from_slice(b"null");
        }
    }

    /// `null` for none, as serde writes an `Option` it does not skip.
    fn opt_f64(&mut self, k: &str, x: Option<f64>) {
        match x {
            Some(x) => self.f64(k, x),
            None => self.key(k).extend_from_slice(b"null"),
        }
    }

    /// Nothing for none, as serde writes an `Option` it skips when none.
    fn some_f64(&mut self, k: &str, x: Option<f64>) {
        if let Some(x) = x {
            self.f64(k, x);
        }
    }

    fn bool(&mut self, k: &str, x: bool) {
        let v: &[u8] = if x { b"true" } else { b"false" };
        self.key(k).extend_from_slice(v);
    }

    fn mode(&mut self, k: &str, m: ModeName) {
        let v: &[u8] = match m {
            ModeName::Track => b"\"track\"",
            ModeName::Hold => b"\"hold\"",
            ModeName::Stop => b"\"stop\"",
        };
        self.key(k).extend_from_slice(v);
    }

    fn end(self) {
        self.buf.push(b'}');
    }
}

/// `m` as serde_json writes it.
fn nav_json(buf: &mut Vec<u8>, m: &NavMsg) {
    let mut o = Obj::new(buf);
    o.f64("t_s", m.t_s);
    o.f64("e_m", m.e_m);
    o.f64("n_m", m.n_m);
    o.f64("heading_deg", m.heading_deg);
    o.f64("speed_mps", m.speed_mps);
    if let Some(a) = m.autopilot {
        o.mode("autopilot", a);
    }
    if m.setpoint_expired {
        o.bool("setpoint_expired", true);
    }
    o.some_f64("lat_deg", m.lat_deg);
    o.some_f64("lon_deg", m.lon_deg);
    o.some_f64("depth_m", m.depth_m);
    o.end();
}

/// `m` as serde_json writes it.
fn setpoint_json(buf: &mut Vec<u8>, m: &SetpointMsg) {
    let mut o = Obj::new(buf);
    o.f64("t_s", m.t_s);
    o.f64("heading_deg", m.heading_deg);
    o.f64("speed_mps", m.speed_mps);
    o.mode("mode", m.mode);
    o.some_f64("valid_until_s", m.valid_until_s);
    o.some_f64("hold_e_m", m.hold_e_m);
    o.some_f64("hold_n_m", m.hold_n_m);
    o.some_f64("depth_m", m.depth_m);
    o.end();
}

/// `u` as serde_json writes it (a fleet's scene is the record's largest message).
fn scene_json(buf: &mut Vec<u8>, u: &SceneUpdate) {
    let mut o = Obj::new(buf);
    o.ints("deletions", u.deletions.iter().map(|&d| u64::from(d)));
    o.list("entities", &u.entities, |o, e| {
        o.time("timestamp", e.timestamp);
        o.str("frame_id", e.frame_id);
        o.str("id", &e.id);
        o.time("lifetime", e.lifetime);
        o.bool("frame_locked", e.frame_locked);
        o.some_list("arrows", &e.arrows, |o, a| {
            o.pose("pose", a.pose);
            o.f64("shaft_length", a.shaft_length);
            o.f64("shaft_diameter", a.shaft_diameter);
            o.f64("head_length", a.head_length);
            o.f64("head_diameter", a.head_diameter);
            o.color("color", a.color);
        });
        o.some_list("cubes", &e.cubes, |o, c| {
            o.pose("pose", c.pose);
            o.xyz("size", (c.size.x, c.size.y, c.size.z));
            o.color("color", c.color);
        });
        o.some_list("texts", &e.texts, |o, t| {
            o.pose("pose", t.pose);
            o.bool("billboard", t.billboard);
            o.f64("font_size", t.font_size);
            o.bool("scale_invariant", t.scale_invariant);
            o.color("color", t.color);
            o.str("text", &t.text);
        });
        o.some_list("lines", &e.lines, |o, l| {
            o.u64("type", u64::from(l.kind));
            o.pose("pose", l.pose);
            o.f64("thickness", l.thickness);
            o.bool("scale_invariant", l.scale_invariant);
            o.list("points", &l.points, |o, p| o.xyz_fields((p.x, p.y, p.z)));
            o.color("color", l.color);
            o.list("colors", &l.colors, |o, &c| o.color_fields(c));
            o.ints("indices", l.indices.iter().map(|&k| u64::from(k)));
        });
    });
    o.end();
}

/// `m` as serde_json writes it.
fn formation_json(buf: &mut Vec<u8>, m: &FormationError) {
    let mut o = Obj::new(buf);
    o.f64("t_s", m.t_s);
    o.f64("ex_m", m.ex_m);
    o.f64("ey_m", m.ey_m);
    o.opt_f64("estimate_age_s", m.estimate_age_s);
    o.bool("lost", m.lost);
    o.end();
}

/// The MCAP record of one run (see the module's description).
pub struct McapLog<'a, W: Write + Seek> {
    w: Writer<W>,
    mission: &'a Mission,
    origin: Option<Origin>,
    nav: Vec<u16>,
    /// Per vehicle whose navigation is not `perfect`.
    belief: Vec<Option<u16>>,
    setpoint: Vec<u16>,
    gateway: Vec<u16>,
    formation: Vec<Option<u16>>,
    location: Option<Vec<u16>>,
    link: u16,
    scene: u16,
    exchanges: u16,
    /// Every vehicle's position at each scene update (`n` per update), and when: where
    /// the exchanges are drawn.
    track_t: Vec<f64>,
    track: Vec<Point>,
    /// A real-time run's events written as heard (by their order keys, with how many
    /// of each), so `finish` writes only the rest.
    streamed: BTreeMap<EventKey, u32>,
    /// The exchanges heard, by second, not drawn yet.
    open: BTreeMap<i64, BTreeMap<(u16, u16), LinkEvent>>,
    /// Seconds before this one are drawn.
    drawn_to: i64,
    /// A real-time run's record: a second's exchanges are drawn once the vehicles'
    /// track is this many mission seconds (the recorder's wait for a late sample) and
    /// one more past it, and a link heard later still gets an update of its own.
    live_lag_s: Option<f64>,
    /// The links drawn, by second (a real-time run's).
    drawn: std::collections::BTreeSet<(i64, u16, u16)>,
    /// Control ticks per second (the location and scene channels' period).
    per_second: u64,
    tick: u64,
    seq: u32,
    buf: Vec<u8>,
}

impl<'a> McapLog<'a, BufWriter<File>> {
    /// The record of a run of `mission`, written to `path`.
    pub fn create(path: &Path, mission: &'a Mission) -> Result<Self> {
        let f = File::create(path).with_context(|| format!("{}: cannot write", path.display()))?;
        McapLog::new(BufWriter::new(f), mission)
            .with_context(|| format!("{}: cannot write", path.display()))
    }
}

/// An event's place in the canonical order ([`LinkEvent::order_key`]).
type EventKey = (
    i64,
    u16,
    u16,
    shoal_core::record::FrameKind,
    u32,
    LinkEventKind,
    u32,
);

fn io(e: mcap::McapError) -> std::io::Error {
    match e {
        mcap::McapError::Io(e) => e,
        e => std::io::Error::other(e.to_string()),
    }
}

impl<'a, W: Write + Seek> McapLog<'a, W> {
    pub fn new(out: W, mission: &'a Mission) -> Result<Self> {
        let mut w = WriteOptions::new()
            .compression(Some(Compression::Lz4))
            .profile("")
            .create(out)?;
        let json_schema = |w: &mut Writer<W>, name: &str, text: &str| {
            w.add_schema(name, "jsonschema", text.as_bytes())
        };
        let nav_s = json_schema(&mut w, "shoal.Nav", NAV_SCHEMA)?;
        let imperfect = |v: &shoal_core::mission::Vehicle| {
            v.navigation.kind != shoal_core::mission::NavKind::Perfect
        };
        let belief_s = if mission.vehicles.iter().any(imperfect) {
            Some(json_schema(&mut w, "shoal.Belief", BELIEF_SCHEMA)?)
        } else {
            None
        };
        let form_s = json_schema(&mut w, "shoal.FormationError", FORMATION_SCHEMA)?;
        let setpoint_s = json_schema(&mut w, "shoal.Setpoint", SETPOINT_SCHEMA)?;
        let gateway_s = json_schema(&mut w, "shoal.GatewayStatus", GATEWAY_SCHEMA)?;
        let link_s = json_schema(&mut w, "shoal.LinkEvent", LINK_SCHEMA)?;
        let scene_s = json_schema(&mut w, "foxglove.SceneUpdate", &scene_schema())?;
        let none = BTreeMap::new();
        let mut nav = Vec::new();
        let mut belief = Vec::new();
        let mut setpoint = Vec::new();
        let mut gateway = Vec::new();
        let mut formation = Vec::new();
        for v in &mission.vehicles {
            nav.push(w.add_channel(nav_s, &format!("/shoal/{}/nav", v.id), "json", &none)?);
            belief.push(match belief_s {
                Some(s) if imperfect(v) => {
                    Some(w.add_channel(s, &format!("/shoal/{}/belief", v.id), "json", &none)?)
                }
                _ => None,
            });
            setpoint.push(w.add_channel(
                setpoint_s,
                &format!("/shoal/{}/setpoint", v.id),
                "json",
                &none,
            )?);
            gateway.push(w.add_channel(
                gateway_s,
                &format!("/shoal/{}/gateway_status", v.id),
                "json",
                &none,
            )?);
            formation.push(match v.role {
                Role::Follower(_) => Some(w.add_channel(
                    form_s,
                    &format!("/shoal/{}/formation_error", v.id),
                    "json",
                    &none,
                )?),
                Role::Leader(_) => None,
            });
        }
        let location = match mission.origin {
            Some(_) => {
                let s = json_schema(&mut w, "foxglove.LocationFix", &location_schema())?;
                let mut ids = Vec::new();
                for v in &mission.vehicles {
                    ids.push(w.add_channel(
                        s,
                        &format!("/shoal/{}/location", v.id),
                        "json",
                        &none,
                    )?);
                }
                Some(ids)
            }
            None => None,
        };
        let link = w.add_channel(link_s, "/shoal/link", "json", &none)?;
        let scene = w.add_channel(scene_s, "/shoal/scene", "json", &none)?;
        let exchanges = w.add_channel(scene_s, "/shoal/exchanges", "json", &none)?;
        let meta = BTreeMap::from([
            ("mission".to_string(), mission.name.clone()),
            ("seed".to_string(), mission.seed.to_string()),
            (
                "control_period_s".to_string(),
                mission.sim.control_period_s.to_string(),
            ),
        ]);
        w.write_metadata(&mcap::records::Metadata {
            name: "shoal".into(),
            metadata: meta,
        })?;
        Ok(McapLog {
            w,
            mission,
            origin: mission.origin,
            nav,
            setpoint,
            gateway,
            formation,
            belief,
            location,
            link,
            scene,
            exchanges,
            track_t: Vec::new(),
            track: Vec::new(),
            streamed: BTreeMap::new(),
            open: BTreeMap::new(),
            drawn_to: i64::MIN,
            live_lag_s: None,
            drawn: std::collections::BTreeSet::new(),
            per_second: shoal_core::fixed::round(1.0 / mission.sim.control_period_s).max(1.0)
                as u64,
            tick: 0,
            seq: 0,
            buf: Vec::with_capacity(512),
        })
    }

    /// The record of a real-time run, whose events come as heard (see
    /// [`TickSink::events`]) up to `lag_s` mission seconds after the samples of their
    /// time.
    pub fn live(mut self, lag_s: f64) -> Self {
        self.live_lag_s = Some(lag_s.max(0.0));
        self
    }

    fn put(&mut self, channel: u16, t_s: f64, v: &impl serde::Serialize) -> std::io::Result<()> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, v)?;
        self.put_buf(channel, t_s)
    }

    /// Writes the message in `buf`.
    fn put_buf(&mut self, channel: u16, t_s: f64) -> std::io::Result<()> {
        self.seq = self.seq.wrapping_add(1);
        let ns = nanos(t_s);
        self.w
            .write_to_known_channel(
                &MessageHeader {
                    channel_id: channel,
                    sequence: self.seq,
                    log_time: ns,
                    publish_time: ns,
                },
                &self.buf,
            )
            .map_err(io)
    }

    /// Event `e` on `/shoal/link`.
    fn put_event(&mut self, e: &LinkEvent) -> std::io::Result<()> {
        let v = record_event_json(self.mission, e);
        // At the microsecond events.jsonl gives (what `shoal up` has of it).
        self.put(self.link, shoal_core::fixed::round(e.t_s * 1e6) / 1e6, &v)
    }

    /// Keeps `e` for its second's exchanges if it is one: a frame received or lost
    /// between two vehicles of the mission (a forged frame may name another), the last
    /// of each directed link that second.
    fn exchange(&mut self, e: &LinkEvent) -> std::io::Result<()> {
        let n = self.mission.vehicles.len();
        let known = (e.src as usize) < n && (e.dst as usize) < n;
        if known && e.src != e.dst && matches!(e.kind, LinkEventKind::Rx | LinkEventKind::Drop(_)) {
            let t = shoal_core::fixed::round(e.t_s * 1e6) / 1e6;
            let second = t.floor() as i64;
            if second < self.drawn_to {
                // Heard after its second was drawn: its own update, once per link.
                if self.drawn.insert((second, e.src, e.dst)) {
                    let update = self.exchange_update(std::iter::once(e));
                    scene_json(&mut self.buf, &update);
                    self.put_buf(self.exchanges, t)?;
                }
                return Ok(());
            }
            let links = self.open.entry(second).or_default();
            let slot = links.entry((e.src, e.dst)).or_insert(*e);
            if e.t_s >= slot.t_s {
                *slot = *e;
            }
        }
        Ok(())
    }

    /// Draws the kept exchanges of every second before `upto`, each at its last event.
    fn draw_exchanges(&mut self, upto: i64) -> std::io::Result<()> {
        while let Some(entry) = self.open.first_entry() {
            if *entry.key() >= upto {
                break;
            }
            let (second, links) = entry.remove_entry();
            if self.live_lag_s.is_some() {
                self.drawn
                    .extend(links.keys().map(|&(src, dst)| (second, src, dst)));
            }
            let update = self.exchange_update(links.values());
            let t = links.values().map(|e| e.t_s).fold(0.0, f64::max);
            scene_json(&mut self.buf, &update);
            self.put_buf(self.exchanges, shoal_core::fixed::round(t * 1e6) / 1e6)?;
        }
        self.drawn_to = self.drawn_to.max(upto);
        Ok(())
    }

    /// Where vehicle `i` was at `t_s`, between the scene's updates.
    fn position(&self, i: usize, t_s: f64) -> Point {
        let n = self.mission.vehicles.len();
        if self.track_t.is_empty() {
            return Point::new(0.0, 0.0);
        }
        let k = self.track_t.partition_point(|&t| t <= t_s).max(1) - 1;
        let a = self.track[k * n + i];
        match self.track_t.get(k + 1) {
            Some(&t1) if t1 > self.track_t[k] => {
                let b = self.track[(k + 1) * n + i];
                let f = ((t_s - self.track_t[k]) / (t1 - self.track_t[k])).clamp(0.0, 1.0);
                Point::new(a.e + f * (b.e - a.e), a.n + f * (b.n - a.n))
            }
            _ => a,
        }
    }

    /// A scene update of one second's exchanges: a line per directed link, from the
    /// sender where it was to the receiver where it was at the event, green for a
    /// frame received and red for one lost, shown for 5 s.
    fn exchange_update<'e>(&self, events: impl Iterator<Item = &'e LinkEvent>) -> SceneUpdate {
        let ids = &self.mission.vehicles;
        let entities = events
            .map(|e| {
                let (src, dst) = (e.src as usize, e.dst as usize);
                // At the microsecond events.jsonl gives (what `shoal up` has of it).
                let t_s = shoal_core::fixed::round(e.t_s * 1e6) / 1e6;
                let at = |p: Point| Point3 {
                    x: round(p.e, 1e2),
                    y: round(p.n, 1e2),
                    z: 1.0,
                };
                let c = match e.kind {
                    LinkEventKind::Rx => color(0.2, 0.8, 0.3, 0.9),
                    _ => color(0.9, 0.2, 0.2, 0.9),
                };
                Entity {
                    timestamp: stamp(t_s),
                    frame_id: SCENE_FRAME,
                    id: format!("{}->{}", ids[src].id, ids[dst].id),
                    lifetime: Time { sec: 5, nsec: 0 },
                    frame_locked: false,
                    arrows: Vec::new(),
                    cubes: Vec::new(),
                    texts: Vec::new(),
                    lines: vec![Line {
                        kind: 2,
                        pose: Pose {
                            position: Vector3 {
                                x: 0.0,
                                y: 0.0,
                                z: 0.0,
                            },
                            orientation: yaw(0.0),
                        },
                        thickness: 2.0,
                        scale_invariant: true,
                        points: vec![at(self.position(src, t_s)), at(self.position(dst, t_s))],
                        color: c,
                        colors: Vec::new(),
                        indices: Vec::new(),
                    }],
                }
            })
            .collect();
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }

    fn scene(
        &self,
        t_s: f64,
        row: &[Sample],
        errors: &[Option<(f64, f64)>],
        slots: &[Option<Point>],
    ) -> SceneUpdate {
        let m = self.mission;
        let mut entities = Vec::with_capacity(2 * row.len());
        let forever = Time { sec: 0, nsec: 0 };
        let level = yaw(0.0);
        let entity = |id: String| Entity {
            timestamp: stamp(t_s),
            frame_id: SCENE_FRAME,
            id,
            lifetime: forever,
            frame_locked: false,
            arrows: Vec::new(),
            cubes: Vec::new(),
            texts: Vec::new(),
            lines: Vec::new(),
        };
        for (i, (v, s)) in m.vehicles.iter().zip(row).enumerate() {
            let leader = matches!(v.role, Role::Leader(_));
            let c = if s.lost {
                color(1.0, 0.55, 0.0, 1.0)
            } else if leader {
                color(0.85, 0.1, 0.1, 1.0)
            } else {
                color(0.1, 0.35, 0.9, 1.0)
            };
            let (e, n) = (round(s.pos.e, 1e2), round(s.pos.n, 1e2));
            let label = match errors[i] {
                Some((ex, ey)) => format!("{} {:.1} m", v.id, ex.hypot(ey)),
                None => v.id.clone(),
            };
            let mut vehicle = entity(v.id.clone());
            vehicle.arrows.push(Arrow {
                // A compass heading is clockwise from north; the scene's yaw is
                // counter-clockwise from east (x).
                pose: Pose {
                    position: Vector3 { x: e, y: n, z: 0.0 },
                    orientation: yaw(std::f64::consts::FRAC_PI_2 - s.heading),
                },
                shaft_length: 4.0,
                shaft_diameter: 1.0,
                head_length: 2.0,
                head_diameter: 2.0,
                color: c,
            });
            vehicle.texts.push(Text {
                pose: Pose {
                    position: Vector3 { x: e, y: n, z: 3.0 },
                    orientation: level,
                },
                billboard: true,
                font_size: 14.0,
                scale_invariant: true,
                color: color(1.0, 1.0, 1.0, 1.0),
                text: label,
            });
            entities.push(vehicle);
            if let Some(p) = slots[i] {
                let mut slot = entity(format!("{}/slot", v.id));
                slot.cubes.push(Cube {
                    pose: Pose {
                        position: Vector3 {
                            x: round(p.e, 1e2),
                            y: round(p.n, 1e2),
                            z: 0.0,
                        },
                        orientation: level,
                    },
                    size: Vector3 {
                        x: 2.0,
                        y: 2.0,
                        z: 2.0,
                    },
                    color: color(0.2, 0.8, 0.3, 0.5),
                });
                entities.push(slot);
            }
        }
        SceneUpdate {
            deletions: Vec::new(),
            entities,
        }
    }
}

impl<W: Write + Seek> TickSink for McapLog<'_, W> {
    fn tick(
        &mut self,
        t_s: f64,
        row: &[Sample],
        errors: &[Option<(f64, f64)>],
        slots: &[Option<Point>],
    ) -> std::io::Result<()> {
        for (i, s) in row.iter().enumerate() {
            let nav = Nav {
                t_s,
                pos: s.pos,
                heading: s.heading,
                speed_mps: s.speed_mps,
                sd_m: 0.0,
                depth_m: 0.0,
            };
            // To trace.csv's precision (and the globe's to a millimetre): the record's
            // numbers, not the float noise under them (which compresses badly).
            let full = NavMsg::located(&nav, self.origin.as_ref());
            let msg = NavMsg {
                t_s: round(t_s, 1e3),
                e_m: round(full.e_m, 1e3),
                n_m: round(full.n_m, 1e3),
                heading_deg: round(full.heading_deg, 1e2),
                speed_mps: round(full.speed_mps, 1e3),
                autopilot: s.autopilot,
                setpoint_expired: s.setpoint_expired,
                lat_deg: full.lat_deg.map(|x| round(x, 1e8)),
                lon_deg: full.lon_deg.map(|x| round(x, 1e8)),
                sd_m: None,
                depth_m: (s.depth_m != 0.0).then(|| round(s.depth_m, 1e3)),
            };
            nav_json(&mut self.buf, &msg);
            self.put_buf(self.nav[i], t_s)?;
            if let (Some(ch), Some(b)) = (self.belief[i], &s.belief) {
                let mut o = Obj::new(&mut self.buf);
                o.f64("t_s", round(t_s, 1e3));
                o.f64("e_m", round(b.pos.e, 1e3));
                o.f64("n_m", round(b.pos.n, 1e3));
                if b.depth_m != 0.0 {
                    o.f64("depth_m", round(b.depth_m, 1e3));
                }
                o.f64("sd_m", round(b.sd_m, 1e3));
                o.end();
                self.put_buf(ch, t_s)?;
            }
            if let Some(sp) = &s.setpoint {
                let r3 = |x: f64| round(x, 1e3);
                let v = SetpointMsg {
                    t_s: r3(sp.t_s),
                    heading_deg: round(sp.heading_deg, 1e2),
                    speed_mps: r3(sp.speed_mps),
                    mode: sp.mode,
                    valid_until_s: sp.valid_until_s.map(r3),
                    hold_e_m: sp.hold_e_m.map(r3),
                    hold_n_m: sp.hold_n_m.map(r3),
                    depth_m: sp.depth_m.map(r3),
                };
                setpoint_json(&mut self.buf, &v);
                self.put_buf(self.setpoint[i], t_s)?;
            }
            if let Some(l) = &s.link {
                let v = GatewayStatus {
                    t_s: round(l.t_s, 1e3),
                    link: if l.up { "up" } else { "down" },
                    frames_in: l.frames_in,
                    frames_out: l.frames_out,
                    dropped: l.dropped,
                    clock_suspect: l.clock_suspect,
                };
                self.put(self.gateway[i], t_s, &v)?;
            }
            if let (Some(ch), Some((ex, ey))) = (self.formation[i], errors[i]) {
                let v = FormationError {
                    t_s: round(t_s, 1e3),
                    ex_m: round(ex, 1e3),
                    ey_m: round(ey, 1e3),
                    estimate_age_s: s.estimate_age_s.map(|a| round(a, 1e3)),
                    lost: s.lost,
                };
                formation_json(&mut self.buf, &v);
                self.put_buf(ch, t_s)?;
            }
        }
        if self.tick.is_multiple_of(self.per_second) {
            if let (Some(ids), Some(o)) = (self.location.clone(), self.origin) {
                for (i, s) in row.iter().enumerate() {
                    let (lat, lon) = o.to_lat_lon(s.pos);
                    let v = LocationFix {
                        timestamp: stamp(t_s),
                        frame_id: &self.mission.vehicles[i].id,
                        latitude: round(lat, 1e8),
                        longitude: round(lon, 1e8),
                        altitude: 0.0,
                        position_covariance: [0.0; 9],
                        position_covariance_type: 0,
                        heading: round(s.heading, 1e4),
                    };
                    self.put(ids[i], t_s, &v)?;
                }
            }
            let scene = self.scene(t_s, row, errors, slots);
            scene_json(&mut self.buf, &scene);
            self.put_buf(self.scene, t_s)?;
            self.track_t.push(t_s);
            self.track.extend(row.iter().map(|s| s.pos));
            // A real-time run's exchanges, once no sample is waited for past them.
            if let (Some(lag), false) = (self.live_lag_s, self.open.is_empty()) {
                self.draw_exchanges((t_s - lag).floor() as i64 - 1)?;
            }
        }
        self.tick += 1;
        Ok(())
    }

    fn events(&mut self, events: &[LinkEvent]) -> std::io::Result<()> {
        for e in events {
            self.put_event(e)?;
            *self.streamed.entry(e.order_key()).or_default() += 1;
            self.exchange(e)?;
        }
        Ok(())
    }

    fn finish(&mut self, events: &[LinkEvent]) -> std::io::Result<()> {
        // Every event not written as heard (all of them, but in a real-time run), then
        // the exchanges, second by second (of the times events.jsonl gives): the last
        // event of each directed link that second, received or lost, each at its own
        // time.
        for e in events {
            if let Some(left) = self.streamed.get_mut(&e.order_key()).filter(|c| **c > 0) {
                *left -= 1;
                continue;
            }
            self.put_event(e)?;
            self.exchange(e)?;
        }
        self.draw_exchanges(i64::MAX)?;
        self.w.finish().map_err(io)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NUMBERS: [f64; 8] = [0.0, -0.0, 1.5, -273.125, 1e21, 1.0e-7, 123456.789, f64::NAN];

    fn text(f: impl Fn(&mut Vec<u8>)) -> String {
        let mut b = Vec::new();
        f(&mut b);
        String::from_utf8(b).unwrap()
    }

    #[test]
    fn a_scene_is_written_as_serde_writes_it() {
        let pose = |x: f64| Pose {
            position: Vector3 { x, y: -x, z: 0.5 },
            orientation: yaw(x),
        };
        let c = color(0.1, 0.2, 0.3, 1.0);
        let entity = |id: &str| Entity {
            timestamp: stamp(12.3456),
            frame_id: SCENE_FRAME,
            id: id.into(),
            lifetime: Time { sec: 5, nsec: 0 },
            frame_locked: id.len().is_multiple_of(2),
            arrows: Vec::new(),
            cubes: Vec::new(),
            texts: Vec::new(),
            lines: Vec::new(),
        };
        let mut full = entity("a \"quoted\" \\ name\n");
        full.arrows.push(Arrow {
            pose: pose(1.5),
            shaft_length: 4.0,
            shaft_diameter: 1.0,
            head_length: 2.0,
            head_diameter: f64::NAN,
            color: c,
        });
        full.cubes.push(Cube {
            pose: pose(-2.25),
            size: Vector3 {
                x: 2.0,
                y: 2.0,
                z: 2.0,
            },
            color: c,
        });
        for text in ["auv2 1.2 m", "é ✓"] {
            full.texts.push(Text {
                pose: pose(0.0),
                billboard: true,
                font_size: 14.0,
                scale_invariant: false,
                color: c,
                text: text.into(),
            });
        }
        for n in [0usize, 2] {
            full.lines.push(Line {
                kind: 2,
                pose: pose(3.0),
                thickness: 2.0,
                scale_invariant: true,
                points: (0..n)
                    .map(|k| Point3 {
                        x: k as f64,
                        y: 1e21,
                        z: -0.0,
                    })
                    .collect(),
                color: c,
                colors: vec![c; n],
                indices: (0..n as u32).collect(),
            });
        }
        for u in [
            SceneUpdate {
                deletions: Vec::new(),
                entities: Vec::new(),
            },
            SceneUpdate {
                deletions: vec![0, 7],
                entities: vec![entity("auv1"), full, entity("x")],
            },
        ] {
            let want = serde_json::to_string(&u).unwrap();
            assert_eq!(text(|b| scene_json(b, &u)), want);
        }
    }

    #[test]
    fn the_tick_messages_are_written_as_serde_writes_them() {
        let modes = [ModeName::Track, ModeName::Hold, ModeName::Stop];
        for (k, &x) in NUMBERS.iter().enumerate() {
            let some = |on: bool| on.then_some(x * 0.5);
            for flags in 0..16u8 {
                let on = |bit: u8| flags & (1 << bit) != 0;
                let nav = NavMsg {
                    t_s: x,
                    e_m: -x,
                    n_m: 2.0 * x,
                    heading_deg: x / 3.0,
                    speed_mps: 1.25,
                    autopilot: on(0).then_some(modes[k % 3]),
                    setpoint_expired: on(1),
                    lat_deg: some(on(2)),
                    lon_deg: some(on(3)),
                    sd_m: None,
                    depth_m: None,
                };
                let want = serde_json::to_string(&nav).unwrap();
                assert_eq!(text(|b| nav_json(b, &nav)), want);
                let sp = SetpointMsg {
                    t_s: x,
                    heading_deg: 359.99,
                    speed_mps: -x,
                    mode: modes[usize::from(flags) % 3],
                    valid_until_s: some(on(0)),
                    hold_e_m: some(on(1)),
                    hold_n_m: some(on(2)),
                    depth_m: None,
                };
                let want = serde_json::to_string(&sp).unwrap();
                assert_eq!(text(|b| setpoint_json(b, &sp)), want);
                let fe = FormationError {
                    t_s: x,
                    ex_m: x * 7.0,
                    ey_m: -0.001,
                    estimate_age_s: some(on(0)),
                    lost: on(1),
                };
                let want = serde_json::to_string(&fe).unwrap();
                assert_eq!(text(|b| formation_json(b, &fe)), want);
            }
        }
    }
}
