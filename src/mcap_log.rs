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
//! | `/shoal/<id>/formation_error` | `shoal.FormationError` | a follower's true error in its top leader's frame and its estimate age (`trace.csv`'s `ex_m`, `ey_m`, `estimate_age_s`), lost or not | every control tick |
//! | `/shoal/link` | `shoal.LinkEvent` | every line of `events.jsonl` | at its time |
//! | `/shoal/<id>/location` | `foxglove.LocationFix` | the vehicle on the globe (only with `[origin]`) | every second |
//! | `/shoal/scene` | `foxglove.SceneUpdate` | every vehicle (an arrow along its heading, and its name) and every follower's slot, in frame `enu` (x east, y north) | every second |

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

use anyhow::{Context, Result};
use mcap::records::MessageHeader;
use mcap::{Compression, WriteOptions, Writer};
use serde::Serialize;
use shoal_core::analysis::TickSink;
use shoal_core::geodesy::Origin;
use shoal_core::mission::Role;
use shoal_core::record::{record_event_json, LinkEvent, Sample};
use shoal_core::state::Nav;
use shoal_core::topics::NavMsg;
use shoal_core::{Mission, Point};

/// The file's name in the run folder.
pub const RUN_MCAP: &str = "run.mcap";

/// The frame of the scene's positions: east, north, up from the mission's `(0, 0)`.
pub const SCENE_FRAME: &str = "enu";

const NAV_SCHEMA: &str = r#"{"title":"shoal.Nav","description":"A vehicle's navigation, as the nav key carries it","type":"object","properties":{"t_s":{"type":"number","description":"mission time (s)"},"e_m":{"type":"number","description":"east of the mission origin (m)"},"n_m":{"type":"number","description":"north of the mission origin (m)"},"heading_deg":{"type":"number","description":"compass heading (degrees)"},"speed_mps":{"type":"number","description":"speed through the water (m/s)"},"autopilot":{"type":"string","enum":["track","hold","stop"]},"setpoint_expired":{"type":"boolean"},"lat_deg":{"type":"number"},"lon_deg":{"type":"number"}},"required":["t_s","e_m","n_m","heading_deg","speed_mps"]}"#;

const FORMATION_SCHEMA: &str = r#"{"title":"shoal.FormationError","description":"A follower's true error from its slot in its top leader's frame (trace.csv)","type":"object","properties":{"t_s":{"type":"number"},"ex_m":{"type":"number","description":"along the frame, positive ahead of the slot (m)"},"ey_m":{"type":"number","description":"across the frame, positive to starboard of the slot (m)"},"estimate_age_s":{"type":["number","null"],"description":"age of the leader state it steers by (s); null before the first"},"lost":{"type":"boolean"}},"required":["t_s","ex_m","ey_m","estimate_age_s","lost"]}"#;

const LINK_SCHEMA: &str = r#"{"title":"shoal.LinkEvent","description":"A frame event on a directed link, as a line of events.jsonl","type":"object","properties":{"t_s":{"type":"number"},"event":{"type":"string","enum":["tx","rx","drop","abort","clock-skew"]},"src":{"type":"string"},"dst":{"type":["string","null"]},"seq":{"type":"integer"},"bytes":{"type":"integer"},"kind":{"type":"string"},"reason":{"type":"string"},"offset_s":{"type":"number"}},"required":["t_s","event","src","dst","seq","bytes","kind"]}"#;

// Foxglove's well-known schemas, the parts of them shoal fills (the titles are what
// Foxglove's panels recognise).
const TIME: &str = r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#;
const VECTOR3: &str = r#"{"title":"foxglove.Vector3","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}},"required":["x","y","z"]}"#;
const QUATERNION: &str = r#"{"title":"foxglove.Quaternion","type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"},"w":{"type":"number"}},"required":["x","y","z","w"]}"#;
const COLOR: &str = r#"{"title":"foxglove.Color","type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}},"required":["r","g","b","a"]}"#;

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
    let entity = format!(
        r#"{{"title":"foxglove.SceneEntity","type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"id":{{"type":"string"}},"lifetime":{TIME},"frame_locked":{{"type":"boolean"}},"arrows":{{"type":"array","items":{arrow}}},"cubes":{{"type":"array","items":{cube}}},"texts":{{"type":"array","items":{text}}}}},"required":["timestamp","frame_id","id","lifetime","frame_locked"]}}"#
    );
    format!(
        r#"{{"title":"foxglove.SceneUpdate","description":"An update to the entities displayed in a 3D scene","type":"object","properties":{{"deletions":{{"type":"array","items":{{"type":"object"}}}},"entities":{{"type":"array","items":{entity}}}}},"required":["deletions","entities"]}}"#
    )
}

/// Nanoseconds of mission time `t_s` (never negative).
fn nanos(t_s: f64) -> u64 {
    (t_s.max(0.0) * 1e9).round() as u64
}

/// `x` to the nearest `1 / per`.
fn round(x: f64, per: f64) -> f64 {
    (x * per).round() / per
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

/// A `/shoal/<id>/formation_error` message.
#[derive(serde::Serialize)]
struct FormationError {
    t_s: f64,
    ex_m: f64,
    ey_m: f64,
    estimate_age_s: Option<f64>,
    lost: bool,
}

/// The MCAP record of one run (see the module's description).
pub struct McapLog<'a, W: Write + Seek> {
    w: Writer<W>,
    mission: &'a Mission,
    origin: Option<Origin>,
    nav: Vec<u16>,
    formation: Vec<Option<u16>>,
    location: Option<Vec<u16>>,
    link: u16,
    scene: u16,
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
        let form_s = json_schema(&mut w, "shoal.FormationError", FORMATION_SCHEMA)?;
        let link_s = json_schema(&mut w, "shoal.LinkEvent", LINK_SCHEMA)?;
        let scene_s = json_schema(&mut w, "foxglove.SceneUpdate", &scene_schema())?;
        let none = BTreeMap::new();
        let mut nav = Vec::new();
        let mut formation = Vec::new();
        for v in &mission.vehicles {
            nav.push(w.add_channel(nav_s, &format!("/shoal/{}/nav", v.id), "json", &none)?);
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
            formation,
            location,
            link,
            scene,
            per_second: (1.0 / mission.sim.control_period_s).round().max(1.0) as u64,
            tick: 0,
            seq: 0,
            buf: Vec::with_capacity(512),
        })
    }

    fn put(&mut self, channel: u16, t_s: f64, v: &impl serde::Serialize) -> std::io::Result<()> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, v)?;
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
            };
            self.put(self.nav[i], t_s, &msg)?;
            if let (Some(ch), Some((ex, ey))) = (self.formation[i], errors[i]) {
                let v = FormationError {
                    t_s: round(t_s, 1e3),
                    ex_m: round(ex, 1e3),
                    ey_m: round(ey, 1e3),
                    estimate_age_s: s.estimate_age_s.map(|a| round(a, 1e3)),
                    lost: s.lost,
                };
                self.put(ch, t_s, &v)?;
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
            self.put(self.scene, t_s, &scene)?;
        }
        self.tick += 1;
        Ok(())
    }

    fn finish(&mut self, events: &[LinkEvent]) -> std::io::Result<()> {
        for e in events {
            let v = record_event_json(self.mission, e);
            // At the microsecond events.jsonl gives (what `shoal up` has of it).
            self.put(self.link, (e.t_s * 1e6).round() / 1e6, &v)?;
        }
        self.w.finish().map_err(io)?;
        Ok(())
    }
}
