//! `shoal view`: the live monitor, a web page fed over a WebSocket.
//!
//! `shoal view MISSION (--connect ENDPOINT | --zenoh CONFIG) [--http ADDR]` subscribes
//! to a run's telemetry (every vehicle's `nav`, `formation`, gateway events and status,
//! and the simulated channel's events) and serves one page (embedded in the binary,
//! nothing fetched from elsewhere) that draws it as it comes. `shoal view RUN_DIR`
//! replays a run folder's `trace.csv` and `events.jsonl` at `--speed` mission seconds
//! per wall second. `shoal up --view` serves the same page on the run's own session.
//!
//! The shell only carries messages: what the page draws is what crossed the bus (the
//! agents' own estimates of their leaders and slots, their reported errors), turned
//! into the page's messages by [`Feed`], which is plain code with time passed in.

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::State;
use axum::response::{Html, IntoResponse};
use axum::routing::get;
use clap::Args;
use serde_json::{json, Value};
use shoal_core::mission::Role;
use shoal_core::topics;
use shoal_core::Mission;
use tokio::sync::broadcast;

use super::Failure;
use crate::link::load_mission;

/// The page: HTML, CSS and script in one file, compiled into the binary.
const PAGE: &str = include_str!("view.html");

/// The address the page is served on by default.
pub const DEFAULT_HTTP: &str = "127.0.0.1:8080";

#[derive(Args, Debug, Clone)]
pub struct ViewArgs {
    /// A run folder (`shoal sim`'s, `shoal up`'s, `shoal merge`'s): replay it. Or, with
    /// --connect or --zenoh, the run's mission file (TOML); without one, the mission the
    /// run's agents put on `shoal/*/mission` (waited for up to 30 s).
    pub source: Option<PathBuf>,
    /// Live: connect to this Zenoh endpoint as a client (`shoal up`'s printed endpoint,
    /// the shore router).
    #[arg(long, value_name = "ENDPOINT", conflicts_with = "zenoh")]
    pub connect: Option<String>,
    /// Live: a Zenoh JSON5 client config instead (TLS with the host's certificate).
    #[arg(long, value_name = "CONFIG")]
    pub zenoh: Option<PathBuf>,
    /// Where the page is served (HTTP, and the WebSocket at /ws). Keep it on loopback
    /// unless the network is yours: the page has no login.
    #[arg(long, default_value = DEFAULT_HTTP, value_name = "ADDR")]
    pub http: String,
    /// Replay: the run's mission file, to draw its plan too (default: the run folder's
    /// mission-as-run.toml if it has one, which `shoal sim --set` and `shoal record`
    /// write; else the vehicles of its trace.csv and the leaders of its summary.json).
    #[arg(long, value_name = "FILE")]
    pub mission: Option<PathBuf>,
    /// Replay: mission seconds per wall second.
    #[arg(long, default_value_t = 10.0, value_name = "X")]
    pub speed: f64,
}

/// Turns bus messages into the page's messages, keeping what a page that connects
/// later needs to draw the run so far (each vehicle's track at one point per mission
/// second, every link event) and thinning what goes live (a vehicle's navigation and
/// report at most every [`LIVE_EVERY`] of wall time, however high the warp or large the
/// fleet).
pub struct Feed {
    hello: Arc<str>,
    ids: Vec<String>,
    history: Vec<Arc<str>>,
    /// Per vehicle: the mission time of its last nav and report in the history, and
    /// the wall time of its last ones sent live.
    kept: Vec<[f64; 2]>,
    sent: Vec<[Option<Instant>; 2]>,
    /// Per vehicle: its newest nav and report not sent live (thinned), sent once
    /// [`LIVE_EVERY`] has passed ([`Feed::flush`]), so a page ends on the last one.
    held: Vec<[Option<Arc<str>>; 2]>,
    /// Event batches already taken, by key and tick (a lockstep process sends one again
    /// while an input is late), and how many events the history holds.
    seen: std::collections::BTreeSet<(String, u64)>,
    /// The newest events heard or lost (not transmissions: a page lists the past, it
    /// does not animate it), for pages that connect later.
    events: std::collections::VecDeque<Arc<str>>,
    /// Per vehicle: the newest truth heard (simulation only: `shoal/<id>/truth`), its
    /// time and position, which the vehicle's `nav` of the same tick is drawn against.
    truth: Vec<Option<(f64, f64, f64)>>,
}

/// How many of the newest events a page that connects later is sent.
pub const MAX_KEPT_EVENTS: usize = 2_000;

/// How often, at most, a vehicle's navigation (and its report) goes to the page live.
pub const LIVE_EVERY: Duration = Duration::from_millis(100);

/// What a page gets: the message, and whether it is sent live now.
pub struct Out {
    pub msg: Arc<str>,
    pub live: bool,
}

fn r3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

impl Feed {
    pub fn new(m: &Mission, mode: &str) -> Feed {
        let vehicles: Vec<Value> = m
            .vehicles
            .iter()
            .map(|v| match &v.role {
                Role::Leader(l) => json!({
                    "id": v.id, "role": "leader",
                    "waypoints": l.waypoints.iter().map(|p| [p.e, p.n]).collect::<Vec<_>>(),
                }),
                Role::Follower(f) => json!({
                    "id": v.id, "role": "follower", "leader": f.leader,
                    "offset": [f.offset.0, f.offset.1],
                }),
            })
            .collect();
        let hello = json!({
            "type": "hello",
            "mode": mode,
            "mission": m.name,
            "duration_s": m.duration_s,
            "control_period_s": m.sim.control_period_s,
            "vehicles": vehicles,
            "geofence": m.safety.geofence.as_ref().map(|g| g.iter().map(|p| [p.e, p.n]).collect::<Vec<_>>()),
        });
        Feed::of(hello, m.vehicles.iter().map(|v| v.id.clone()).collect())
    }

    fn of(hello: Value, ids: Vec<String>) -> Feed {
        let n = ids.len();
        Feed {
            hello: hello.to_string().into(),
            ids,
            history: Vec::new(),
            kept: vec![[f64::NEG_INFINITY; 2]; n],
            sent: vec![[None; 2]; n],
            held: vec![[None, None]; n],
            seen: Default::default(),
            events: Default::default(),
            truth: vec![None; n],
        }
    }

    /// A replay's feed without its mission file: the vehicles of `trace.csv`'s first
    /// tick, the leaders and duration of `summary.json` (no plan to draw).
    pub fn of_run(dir: &Path) -> anyhow::Result<Feed> {
        use std::io::BufRead;
        let sp = dir.join("summary.json");
        let summary: Value = serde_json::from_str(
            &std::fs::read_to_string(&sp)
                .with_context(|| format!("{}: cannot read", sp.display()))?,
        )
        .with_context(|| format!("{}: not JSON", sp.display()))?;
        let tp = dir.join("trace.csv");
        let f =
            std::fs::File::open(&tp).with_context(|| format!("{}: cannot read", tp.display()))?;
        let mut ids: Vec<String> = Vec::new();
        let mut first_t = None;
        for line in std::io::BufReader::new(f).lines().skip(1) {
            let line = line?;
            let mut cols = line.split(',');
            let (Some(t), Some(id)) = (cols.next(), cols.next()) else {
                continue;
            };
            if *first_t.get_or_insert_with(|| t.to_string()) != t {
                break;
            }
            ids.push(id.to_string());
        }
        let followers = &summary["followers"];
        let vehicles: Vec<Value> = ids
            .iter()
            .map(|id| match followers[id]["leader"].as_str() {
                Some(l) => json!({"id": id, "role": "follower", "leader": l}),
                None => json!({"id": id, "role": "leader"}),
            })
            .collect();
        let hello = json!({
            "type": "hello",
            "mode": "replay",
            "mission": summary["mission"],
            "duration_s": summary["duration_s"],
            "vehicles": vehicles,
        });
        Ok(Feed::of(hello, ids))
    }

    pub fn hello(&self) -> Arc<str> {
        self.hello.clone()
    }

    /// The history a page that connects now is sent after the hello: the tracks, then
    /// the newest events.
    pub fn history(&self) -> impl Iterator<Item = &Arc<str>> {
        self.history.iter().chain(&self.events)
    }

    fn index(&self, id: &str) -> Option<usize> {
        self.ids.iter().position(|v| v == id)
    }

    /// A vehicle's sample (`which` 0: nav, 1: report) at mission time `t`: kept in the
    /// history once a mission second, sent live once every [`LIVE_EVERY`].
    fn sample(&mut self, i: usize, which: usize, t: f64, msg: Value, now: Instant) -> Option<Out> {
        let msg: Arc<str> = msg.to_string().into();
        if t >= self.kept[i][which] + 1.0 || t < self.kept[i][which] {
            self.kept[i][which] = t;
            self.history.push(msg.clone());
        }
        let live = self.sent[i][which].is_none_or(|w| now.duration_since(w) >= LIVE_EVERY);
        if live {
            self.sent[i][which] = Some(now);
            self.held[i][which] = None;
        } else {
            self.held[i][which] = Some(msg.clone());
        }
        Some(Out { msg, live })
    }

    /// The samples held back by thinning whose [`LIVE_EVERY`] has passed at `now` (all
    /// of them with `all`, at the end of a replay): the newest of each vehicle.
    pub fn flush(&mut self, now: Instant, all: bool) -> Vec<Out> {
        let mut out = Vec::new();
        for (held, sent) in self.held.iter_mut().zip(&mut self.sent) {
            for which in 0..2 {
                let due = all || sent[which].is_none_or(|w| now.duration_since(w) >= LIVE_EVERY);
                if due {
                    if let Some(msg) = held[which].take() {
                        sent[which] = Some(now);
                        out.push(Out { msg, live: true });
                    }
                }
            }
        }
        out
    }

    /// A message from the bus (`key` and its JSON payload) at wall time `now`: what to
    /// send the pages, if anything.
    pub fn bus(&mut self, key: &str, v: &Value, now: Instant) -> Vec<Out> {
        let vehicle = super::key_vehicle(key).and_then(|id| self.index(id));
        let f = |k: &str| v.get(k).and_then(Value::as_f64);
        if key.ends_with("/truth") {
            if let (Some(i), Some(t), Some(e), Some(n)) = (vehicle, f("t_s"), f("e_m"), f("n_m")) {
                self.truth[i] = Some((t, e, n));
            }
            return vec![];
        }
        if key.ends_with("/nav") {
            let (Some(i), Some(t), Some(e), Some(n)) = (vehicle, f("t_s"), f("e_m"), f("n_m"))
            else {
                return vec![];
            };
            // Where the simulated world has the vehicle truly, with its navigation's
            // belief beside it (as the record keeps them); else where it says it is.
            let (pos, belief) = match (self.truth[i], f("sd_m")) {
                (Some((tt, te, tn)), Some(sd)) if (tt - t).abs() < 1e-6 => {
                    ((te, tn), json!([r3(e), r3(n), r3(sd)]))
                }
                _ => ((e, n), Value::Null),
            };
            let msg = json!({
                "type": "nav", "id": self.ids[i], "t": t, "e": r3(pos.0), "n": r3(pos.1),
                "heading": f("heading_deg"), "speed": f("speed_mps"),
                "autopilot": v.get("autopilot"), "belief": belief,
            });
            return self.sample(i, 0, t, msg, now).into_iter().collect();
        }
        if key.ends_with("/formation") {
            let (Some(i), Some(t)) = (vehicle, f("t_s")) else {
                return vec![];
            };
            let msg = json!({
                "type": "formation", "id": self.ids[i], "t": t,
                "ex": f("ex_m"), "ey": f("ey_m"), "age": f("estimate_age_s"),
                "sd": f("estimate_sd_m"), "lost": v.get("lost").and_then(Value::as_bool),
                "leader": [f("leader_e_m"), f("leader_n_m")],
                "slot": [f("slot_e_m"), f("slot_n_m")],
                "est": estimate(f("est_e_m"), f("est_n_m"), f("est_sd_m")),
            });
            let mut out: Vec<Out> = self.sample(i, 1, t, msg, now).into_iter().collect();
            // The ranges its step took, as the record's `range` events: every one is
            // sent (like a frame event, each is news of its own).
            let id = self.ids[i].clone();
            for r in v
                .get("ranges")
                .and_then(Value::as_array)
                .into_iter()
                .flatten()
            {
                let e = json!({
                    "event": "range", "t_s": t, "src": r.get("src"), "dst": id,
                    "seq": r.get("seq"), "kind": "state", "reason": r.get("use"),
                    "range_m": r.get("range_m"), "sd_m": r.get("sd_m"),
                });
                out.extend(self.event(&e));
            }
            return out;
        }
        if key.ends_with("/gateway/status") {
            let Some(i) = vehicle else { return vec![] };
            let msg = json!({
                "type": "status", "id": self.ids[i], "t": f("t_s"),
                "link": v.get("link"), "frames_in": v.get("frames_in"),
                "frames_out": v.get("frames_out"), "drops": v.get("drops"),
            });
            return vec![Out {
                msg: msg.to_string().into(),
                live: true,
            }];
        }
        if key == topics::CHANNEL_EVENTS || key.ends_with("/gateway/events") {
            let tick = v.get("tick").and_then(Value::as_u64);
            if let Some(tick) = tick {
                if !self.seen.insert((key.to_string(), tick)) {
                    return vec![];
                }
            }
            let items = v.get("items").and_then(Value::as_array);
            return items
                .into_iter()
                .flatten()
                .filter_map(|e| self.event(e))
                .collect();
        }
        vec![]
    }

    /// One `events.jsonl` object.
    pub fn event(&mut self, e: &Value) -> Option<Out> {
        let kind = e.get("event")?.as_str()?;
        // Only the mission's vehicles: anything else is not this run's.
        self.index(e.get("src")?.as_str()?)?;
        let msg = json!({
            "type": "event", "event": kind, "t": e.get("t_s")?, "src": e.get("src")?,
            "dst": e.get("dst"), "kind": e.get("kind"), "reason": e.get("reason"),
            "range_m": e.get("range_m"),
        });
        let msg: Arc<str> = msg.to_string().into();
        if kind != "tx" && kind != "sent" {
            if self.events.len() == MAX_KEPT_EVENTS {
                self.events.pop_front();
            }
            self.events.push_back(msg.clone());
        }
        Some(Out { msg, live: true })
    }

    /// One row of `trace.csv` (replay): the vehicle's nav and, for a follower, its
    /// (true) error and estimate age.
    pub fn trace_row(&mut self, header: &[&str], row: &[&str], now: Instant) -> Vec<Out> {
        let col = |name: &str| {
            header
                .iter()
                .position(|h| *h == name)
                .and_then(|c| row.get(c))
        };
        let num = |name: &str| col(name).and_then(|s| s.parse::<f64>().ok());
        let Some(i) = col("id").and_then(|id| self.index(id)) else {
            return vec![];
        };
        let (Some(t), Some(e), Some(n)) = (num("t_s"), num("e_m"), num("n_m")) else {
            return vec![];
        };
        let belief = match (num("nav_e_m"), num("nav_n_m"), num("nav_sd_m")) {
            (Some(be), Some(bn), Some(sd)) => json!([be, bn, sd]),
            _ => Value::Null,
        };
        let nav = json!({
            "type": "nav", "id": self.ids[i], "t": t, "e": e, "n": n,
            "heading": num("heading_deg"), "speed": num("speed_mps"), "belief": belief,
        });
        let mut out: Vec<Out> = self.sample(i, 0, t, nav, now).into_iter().collect();
        if num("ex_m").is_some() || num("estimate_age_s").is_some() {
            let rep = json!({
                "type": "formation", "id": self.ids[i], "t": t,
                "ex": num("ex_m"), "ey": num("ey_m"), "age": num("estimate_age_s"),
                "est": estimate(num("est_e_m"), num("est_n_m"), num("est_sd_m")),
            });
            out.extend(self.sample(i, 1, t, rep, now));
        }
        out
    }
}

/// A fused estimate of a vehicle's own position, `[e, n, sd]`, or null without one.
fn estimate(e: Option<f64>, n: Option<f64>, sd: Option<f64>) -> Value {
    match (e, n, sd) {
        (Some(e), Some(n), Some(sd)) => json!([r3(e), r3(n), r3(sd)]),
        _ => Value::Null,
    }
}

/// The feed and the pages listening to it.
#[derive(Clone)]
pub struct Hub {
    feed: Arc<Mutex<Feed>>,
    tx: broadcast::Sender<Arc<str>>,
}

impl Hub {
    pub fn new(feed: Feed) -> Hub {
        Hub {
            feed: Arc::new(Mutex::new(feed)),
            tx: broadcast::channel(4096).0,
        }
    }

    /// Applies `f` to the feed and sends what it gives live.
    pub fn with(&self, f: impl FnOnce(&mut Feed) -> Vec<Out>) {
        let mut g = self.feed.lock().unwrap();
        for o in f(&mut g) {
            if o.live {
                // No page listening is not an error.
                let _ = self.tx.send(o.msg);
            }
        }
    }

    /// Sends, every [`LIVE_EVERY`], what thinning held back (for as long as the process
    /// runs).
    pub fn start_flushing(&self) {
        let hub = self.clone();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(LIVE_EVERY);
            loop {
                tick.tick().await;
                hub.with(|f| f.flush(Instant::now(), false));
            }
        });
    }

    /// Subscribes to the run's telemetry on `session`.
    pub async fn subscribe(&self, session: &zenoh::Session) -> anyhow::Result<()> {
        for key in [
            // The truth before the nav of its tick (simulation only; nobody sends it on a
            // real trial).
            topics::ALL_TRUTH,
            topics::ALL_NAV,
            topics::ALL_FORMATION,
            topics::ALL_GATEWAY_STATUS,
            topics::ALL_GATEWAY_EVENTS,
            topics::CHANNEL_EVENTS,
        ] {
            let hub = self.clone();
            super::subscribe_json(session, key, move |key, v: Value| {
                hub.with(|f| f.bus(key, &v, Instant::now()));
            })
            .await?;
        }
        Ok(())
    }

    /// Serves the page on `addr` until the process ends; returns the bound address.
    pub async fn serve(&self, addr: &str) -> anyhow::Result<SocketAddr> {
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("{addr}: cannot listen there"))?;
        self.serve_on(listener)
    }

    /// Serves the page on a bound listener.
    pub fn serve_on(&self, listener: tokio::net::TcpListener) -> anyhow::Result<SocketAddr> {
        let bound = listener.local_addr()?;
        self.start_flushing();
        let app = axum::Router::new()
            .route("/", get(|| async { Html(PAGE) }))
            .route("/ws", get(ws))
            .with_state(self.clone());
        tokio::spawn(async move {
            if let Err(e) = axum::serve(listener, app).await {
                tracing::warn!("shoal view: the page's server stopped: {e}");
            }
        });
        Ok(bound)
    }
}

async fn ws(upgrade: WebSocketUpgrade, State(hub): State<Hub>) -> impl IntoResponse {
    upgrade.on_upgrade(move |socket| page(socket, hub))
}

/// One page: the hello, the history, a `live` marker (what follows is happening now),
/// then everything live. A page too slow to keep up misses messages (it is told how
/// many) rather than holding the run back; a page that closes ends its task at once.
async fn page(mut socket: WebSocket, hub: Hub) {
    let (first, mut rx) = {
        let g = hub.feed.lock().unwrap();
        let mut first = vec![g.hello()];
        first.extend(g.history().cloned());
        first.push(r#"{"type":"live"}"#.into());
        (first, hub.tx.subscribe())
    };
    for m in first {
        if socket.send(Message::Text(m.as_ref().into())).await.is_err() {
            return;
        }
    }
    loop {
        let m: Arc<str> = tokio::select! {
            got = rx.recv() => match got {
                Ok(m) => m,
                Err(broadcast::error::RecvError::Lagged(n)) => {
                    json!({"type": "lagged", "missed": n}).to_string().into()
                }
                Err(broadcast::error::RecvError::Closed) => return,
            },
            from_page = socket.recv() => match from_page {
                // The page sends nothing but closes and pings.
                Some(Ok(Message::Close(_))) | None | Some(Err(_)) => return,
                Some(Ok(_)) => continue,
            },
        };
        if socket.send(Message::Text(m.as_ref().into())).await.is_err() {
            return;
        }
    }
}

pub fn main(args: ViewArgs) -> i32 {
    super::init_tracing();
    match super::block_on(view(args)) {
        Ok(()) => 0,
        Err(f) => f.exit_code("shoal view"),
    }
}

async fn view(args: ViewArgs) -> Result<(), Failure> {
    // From the start: a page may be served the moment the address is printed.
    let mut stop: Stop = Box::pin(super::stop_signal(false));
    let live = args.connect.is_some() || args.zenoh.is_some();
    if let Some(dir) = args.source.as_ref().filter(|p| p.is_dir()) {
        if live {
            return Err(Failure::BadInput(format!(
                "{}: a run folder is replayed; --connect and --zenoh are for a live run",
                dir.display()
            )));
        }
        return replay(&args, dir, stop).await;
    }
    if !live {
        return Err(Failure::BadInput(match &args.source {
            Some(p) if !p.exists() => format!("{}: no such file or run folder", p.display()),
            Some(p) => format!(
                "{}: a mission is viewed live: give --connect ENDPOINT or --zenoh CONFIG (or a run folder to replay)",
                p.display()
            ),
            None => "give a run folder to replay, or --connect ENDPOINT or --zenoh CONFIG to view a run live".into(),
        }));
    }
    if args.speed != 10.0 {
        return Err(Failure::BadInput(
            "--speed: a replay's; a live run goes at its own warp".into(),
        ));
    }
    let given = match (&args.source, &args.mission) {
        (Some(_), Some(_)) => {
            return Err(Failure::BadInput(
                "give the mission once: as the first argument or with --mission".into(),
            ))
        }
        (Some(p), None) | (None, Some(p)) => Some(load_mission(p).map_err(Failure::BadInput)?),
        (None, None) => None,
    };
    let cfg = super::client_config(args.zenoh.as_deref(), args.connect.as_deref())?;
    // The address first: one it cannot serve on is bad input, found before anything.
    let listener = tokio::net::TcpListener::bind(&args.http)
        .await
        .map_err(|e| {
            Failure::BadInput(format!("--http: {}: cannot listen there: {e}", args.http))
        })?;
    let (session, lm) = super::session_and_mission(cfg, given, &mut stop).await?;
    let hub = Hub::new(Feed::new(&lm.mission, "live"));
    hub.subscribe(&session).await?;
    let bound = hub.serve_on(listener)?;
    println!("shoal view: {} live at http://{bound}/", lm.mission.name);
    let sig = stop.await;
    let _ = session.close().await;
    Err(Failure::Signal(sig))
}

/// The replay's feed: with its mission (`--mission`, else the folder's
/// `mission-as-run.toml`) the plan too, else what the run folder says.
fn replay_feed(args: &ViewArgs, dir: &Path) -> Result<Feed, Failure> {
    let p = args
        .mission
        .clone()
        .or_else(|| Some(dir.join(crate::output::MISSION_AS_RUN)).filter(|p| p.is_file()));
    match p {
        Some(p) => {
            let lm = load_mission(&p).map_err(Failure::BadInput)?;
            Ok(Feed::new(&lm.mission, "replay"))
        }
        None => {
            Feed::of_run(dir).map_err(|e| Failure::BadInput(format!("{e:#}: not a run folder")))
        }
    }
}

/// The process's stop signal, installed at its start (see `stop_signal`).
type Stop = std::pin::Pin<Box<dyn std::future::Future<Output = i32>>>;

async fn replay(args: &ViewArgs, dir: &Path, mut stop: Stop) -> Result<(), Failure> {
    if !args.speed.is_finite() || args.speed <= 0.0 {
        return Err(Failure::BadInput(format!(
            "--speed: must be a positive number, found {}",
            args.speed
        )));
    }
    let trace = dir.join("trace.csv");
    if !trace.is_file() {
        return Err(Failure::BadInput(format!(
            "{}: no trace.csv: not a run folder",
            dir.display()
        )));
    }
    let feed = replay_feed(args, dir)?;
    let events = dir.join("events.jsonl");
    let hub = Hub::new(feed);
    let bound = hub
        .serve(&args.http)
        .await
        .map_err(|e| Failure::BadInput(format!("--http: {e:#}")))?;
    println!(
        "shoal view: replaying {} at {}x at http://{bound}/",
        dir.display(),
        args.speed
    );
    let h = hub.clone();
    let speed = args.speed;
    // A thread of its own, not tokio's blocking pool: the process must not wait for
    // it to end when it is told to stop.
    let (done_tx, done) = tokio::sync::oneshot::channel();
    std::thread::Builder::new()
        .name("replay".into())
        .spawn(move || {
            let _ = done_tx.send(play(&h, &trace, &events, speed));
        })
        .map_err(|e| anyhow!("starting the replay: {e}"))?;
    tokio::select! {
        r = done => {
            r.map_err(|e| anyhow!("the replay: {e}"))??;
            tracing::info!("shoal view: the replay is at its end; the page keeps it");
            Err(Failure::Signal((&mut stop).await))
        }
        sig = &mut stop => Err(Failure::Signal(sig)),
    }
}

/// Plays the trace and the events (each line by line: a fleet's trace is hundreds of
/// MB) in mission order, `speed` mission seconds per wall second.
fn play(hub: &Hub, trace: &Path, events: &Path, speed: f64) -> anyhow::Result<()> {
    use std::io::BufRead;
    // No events.jsonl: a replay of the tracks alone.
    let events: Box<dyn Iterator<Item = Value>> = match std::fs::File::open(events) {
        Ok(f) => Box::new(
            std::io::BufReader::new(f)
                .lines()
                .map_while(Result::ok)
                .filter_map(|l| serde_json::from_str::<Value>(&l).ok()),
        ),
        Err(_) => Box::new(std::iter::empty()),
    };
    let f =
        std::fs::File::open(trace).with_context(|| format!("{}: cannot read", trace.display()))?;
    let mut lines = std::io::BufReader::new(f).lines();
    let header = lines.next().transpose()?.unwrap_or_default();
    let header: Vec<&str> = header.split(',').collect();
    let t_col = header.iter().position(|h| *h == "t_s").unwrap_or(0);
    let start = Instant::now();
    let mut ev = events.peekable();
    for line in lines {
        let line = line?;
        let row: Vec<&str> = line.split(',').collect();
        let Some(t) = row.get(t_col).and_then(|s| s.parse::<f64>().ok()) else {
            continue;
        };
        let due = start + Duration::from_secs_f64(t / speed);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        while let Some(e) = ev.next_if(|e| {
            e.get("t_s")
                .and_then(Value::as_f64)
                .is_some_and(|et| et <= t)
        }) {
            hub.with(|f| f.event(&e).into_iter().collect());
        }
        hub.with(|f| f.trace_row(&header, &row, Instant::now()));
    }
    for e in ev {
        hub.with(|f| f.event(&e).into_iter().collect());
    }
    // The end: every vehicle's last sample, whatever the thinning held back.
    hub.with(|f| f.flush(Instant::now(), true));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mission() -> Mission {
        Mission::parse(
            r#"
name = "t"
duration_s = 100.0
[[vehicle]]
id = "auv1"
role = "leader"
start = { e = 0.0, n = 0.0, heading_deg = 90.0 }
speed_mps = 1.5
waypoints = [[300.0, 0.0]]
[[vehicle]]
id = "auv2"
role = "follower"
leader = "auv1"
start = { e = -20.0, n = 0.0, heading_deg = 90.0 }
offset = { x = -20.0, y = 0.0 }
"#,
        )
        .unwrap()
    }

    #[test]
    fn the_feed_thins_what_goes_live_and_keeps_a_track_a_second() {
        let m = mission();
        let mut f = Feed::new(&m, "live");
        let hello: Value = serde_json::from_str(&f.hello()).unwrap();
        assert_eq!(hello["vehicles"][0]["waypoints"][0][0], 300.0);
        assert_eq!(hello["vehicles"][1]["leader"], "auv1");
        let t0 = Instant::now();
        let mut live = 0;
        // 50 navigation messages of 0.1 mission s each, 10 ms of wall time apart.
        for k in 0..50 {
            let nav = json!({"t_s": k as f64 * 0.1, "e_m": k as f64, "n_m": 0.0, "heading_deg": 90.0, "speed_mps": 1.5});
            let now = t0 + Duration::from_millis(10 * k);
            let out = f.bus("shoal/auv1/nav", &nav, now);
            assert_eq!(out.len(), 1);
            live += usize::from(out[0].live);
        }
        // Live once every 100 ms of wall time: at 0, 100, ..., 400 ms.
        assert_eq!(live, 5);
        // Kept once a mission second: at 0, 1, 2, 3, 4 s.
        assert_eq!(f.history().count(), 5);
        // Events heard or lost are kept and live (transmissions only live); a vehicle
        // the mission lacks is nothing.
        let ev = json!({"tick": 3, "items": [{"event": "rx", "t_s": 0.3, "src": "auv1", "dst": "auv2", "kind": "state"}]});
        let out = f.bus(topics::CHANNEL_EVENTS, &ev, t0);
        assert!(out.len() == 1 && out[0].live);
        assert_eq!(f.history().count(), 6);
        assert!(f
            .bus(
                "shoal/auv9/nav",
                &json!({"t_s": 1.0, "e_m": 0.0, "n_m": 0.0}),
                t0
            )
            .is_empty());
        // The same batch again (a lockstep process resends while an input is late) is
        // nothing; an event of a vehicle the mission lacks is nothing.
        assert!(f.bus(topics::CHANNEL_EVENTS, &ev, t0).is_empty());
        let stranger = json!({"tick": 4, "items": [{"event": "tx", "t_s": 0.4, "src": "auv9", "kind": "state"}]});
        assert!(f.bus(topics::CHANNEL_EVENTS, &stranger, t0).is_empty());
        assert_eq!(f.history().count(), 6);
        // The last navigation held back by thinning (4.9 s, at 490 ms) goes once its
        // 100 ms are up, and only then.
        let last = t0 + Duration::from_millis(490);
        assert!(f.flush(last, false).is_empty());
        let out = f.flush(last + LIVE_EVERY, false);
        assert_eq!(out.len(), 1);
        let v: Value = serde_json::from_str(&out[0].msg).unwrap();
        assert_eq!(v["t"].as_f64(), Some(4.9));
        assert!(f.flush(last + 2 * LIVE_EVERY, true).is_empty());
        // A report carries the agent's own estimates, as the page draws them.
        let rep = json!({"t_s": 1.0, "leader": "auv1", "ex_m": 0.5, "ey_m": -0.2, "estimate_age_s": 1.0,
            "lost": false, "leader_e_m": 10.0, "leader_n_m": 1.0, "slot_e_m": -10.0, "slot_n_m": 1.0});
        let out = f.bus("shoal/auv2/formation", &rep, t0);
        let v: Value = serde_json::from_str(&out[0].msg).unwrap();
        assert_eq!(
            (v["slot"][0].as_f64(), v["leader"][1].as_f64()),
            (Some(-10.0), Some(1.0))
        );
        assert!(v["est"].is_null(), "no fused estimate without ranging: {v}");
    }

    #[test]
    fn a_report_with_ranges_sends_the_fused_estimate_and_each_range_as_an_event() {
        let m = mission();
        let mut f = Feed::new(&m, "live");
        let t0 = Instant::now();
        let rep = json!({"t_s": 40.0, "leader": "auv1", "ex_m": 0.5, "ey_m": -0.2, "estimate_age_s": 1.0,
            "lost": false, "est_e_m": 12.3456, "est_n_m": -4.0, "est_sd_m": 2.5,
            "ranges": [
                {"src": "auv1", "seq": 7, "range_m": 20.25, "sd_m": 1.5, "use": "used"},
                {"src": "auv1", "seq": 8, "range_m": 61.0, "sd_m": 1.5, "use": "outlier"},
                {"src": "auv9", "seq": 1, "range_m": 5.0, "sd_m": 1.5, "use": "used"}]});
        let out = f.bus("shoal/auv2/formation", &rep, t0);
        let msgs: Vec<Value> = out
            .iter()
            .map(|o| serde_json::from_str(&o.msg).unwrap())
            .collect();
        // The report, then its two ranges from the mission's vehicles (not auv9's).
        assert_eq!(msgs.len(), 3, "{msgs:?}");
        assert_eq!(msgs[0]["est"], json!([12.346, -4.0, 2.5]));
        for (m, (range, reason)) in msgs[1..].iter().zip([(20.25, "used"), (61.0, "outlier")]) {
            assert_eq!(
                (&m["type"], &m["event"], &m["src"], &m["dst"]),
                (
                    &json!("event"),
                    &json!("range"),
                    &json!("auv1"),
                    &json!("auv2")
                )
            );
            assert_eq!(
                (m["range_m"].as_f64(), m["reason"].as_str()),
                (Some(range), Some(reason))
            );
            assert!(out.iter().all(|o| o.live));
        }
        // Kept for a page that connects later, like every frame event.
        assert_eq!(f.history().filter(|h| h.contains("\"range\"")).count(), 2);
    }

    #[test]
    fn a_trace_row_replays_as_navigation_and_a_report() {
        let m = mission();
        let mut f = Feed::new(&m, "replay");
        let header = [
            "t_s",
            "id",
            "e_m",
            "n_m",
            "heading_deg",
            "speed_mps",
            "ex_m",
            "ey_m",
            "estimate_age_s",
        ];
        let t0 = Instant::now();
        let leader = f.trace_row(
            &header,
            &["0.000", "auv1", "1.0", "2.0", "90.00", "1.500", "", "", ""],
            t0,
        );
        assert_eq!(leader.len(), 1);
        let follower = f.trace_row(
            &header,
            &[
                "0.000", "auv2", "-19.0", "0.5", "90.00", "1.500", "0.400", "-0.300", "2.0",
            ],
            t0,
        );
        assert_eq!(follower.len(), 2);
        let v: Value = serde_json::from_str(&follower[1].msg).unwrap();
        assert_eq!(
            (v["ex"].as_f64(), v["age"].as_f64()),
            (Some(0.4), Some(2.0))
        );
    }

    #[test]
    fn a_vehicle_is_drawn_where_it_truly_is_with_its_navigations_belief_beside_it() {
        let m = mission();
        let t0 = Instant::now();
        // Live: the world's truth, then the nav of the same tick with a stated spread.
        let mut f = Feed::new(&m, "live");
        let truth =
            json!({"t_s": 1.0, "e_m": 10.0, "n_m": 0.0, "heading_deg": 90.0, "speed_mps": 1.5});
        assert!(f.bus("shoal/auv2/truth", &truth, t0).is_empty());
        let nav = json!({"t_s": 1.0, "e_m": 13.0, "n_m": 4.0, "heading_deg": 91.0, "speed_mps": 1.5, "sd_m": 2.5});
        let out = f.bus("shoal/auv2/nav", &nav, t0);
        let v: Value = serde_json::from_str(&out[0].msg).unwrap();
        assert_eq!((v["e"].as_f64(), v["n"].as_f64()), (Some(10.0), Some(0.0)));
        assert_eq!(v["belief"], json!([13.0, 4.0, 2.5]));
        // A nav with no truth for its tick (a real trial) is where the vehicle is.
        let later = json!({"t_s": 1.1, "e_m": 13.1, "n_m": 4.0, "heading_deg": 91.0, "speed_mps": 1.5, "sd_m": 2.5});
        let out = f.bus("shoal/auv2/nav", &later, t0 + LIVE_EVERY);
        let v: Value = serde_json::from_str(&out[0].msg).unwrap();
        assert_eq!(
            (v["e"].as_f64(), v["belief"].clone()),
            (Some(13.1), Value::Null)
        );
        // Replay: the trace's truth and its navigation columns.
        let mut f = Feed::new(&m, "replay");
        let header = "t_s,id,e_m,n_m,heading_deg,speed_mps,ex_m,ey_m,estimate_age_s,nav_e_m,nav_n_m,nav_sd_m";
        let header: Vec<&str> = header.split(',').collect();
        let row = "0.000,auv1,1.0,2.0,90.00,1.500,,,,3.0,4.0,2.0";
        let out = f.trace_row(&header, &row.split(',').collect::<Vec<_>>(), t0);
        let v: Value = serde_json::from_str(&out[0].msg).unwrap();
        assert_eq!(
            (v["e"].as_f64(), v["belief"].clone()),
            (Some(1.0), json!([3.0, 4.0, 2.0]))
        );
    }
}
