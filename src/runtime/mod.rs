//! The multi-process runtime's shells: the `agent`, `gateway` and `channel-sim`
//! processes, `shoal up` and `shoal abort`, over Zenoh. Each process parses its flags, loads the
//! mission, opens a Zenoh session and drives the same pure cores as `shoal sim` on the
//! shared mission clock. Every timestamp on the bus is in mission seconds.

pub mod abort;
pub mod agent;
pub mod bus_tool;
pub mod channel_sim;
pub mod emu;
pub mod gateway;
pub mod record;
pub mod recorder;
pub mod router;
pub mod serial;
pub mod state_dir;
pub mod up;
pub mod view;

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{anyhow, Context, Result};
use clap::Args;
use shoal_core::time::MissionClock;
use shoal_core::topics;
use shoal_core::Mission;

use crate::link::{load_mission, LoadedMission};

/// Flags every runtime process takes.
#[derive(Args, Debug, Clone)]
pub struct Common {
    /// The mission file (TOML); every process of a run reads the same file.
    #[arg(long, value_name = "FILE")]
    pub mission: PathBuf,
    /// A Zenoh JSON5 config file (endpoints, mode, access control) for multi-host runs.
    /// Multicast scouting is turned off whatever the file says.
    #[arg(long, value_name = "CONFIG")]
    pub zenoh: Option<PathBuf>,
    /// Connect to this Zenoh endpoint as a client (what `shoal up` passes its children).
    /// Without --zenoh or --connect: a peer that connects to tcp/127.0.0.1:7447.
    #[arg(long, value_name = "ENDPOINT", conflicts_with = "zenoh")]
    pub connect: Option<String>,
    /// Wall time of mission time 0, in Unix seconds (default: now). Every process of a
    /// run must be given the same epoch.
    #[arg(long, value_name = "UNIX_S")]
    pub epoch: Option<f64>,
    /// Time acceleration: mission seconds per wall second.
    #[arg(long, default_value_t = 1.0, value_name = "W")]
    pub warp: f64,
    /// Print the keys this process publishes and subscribes to, and exit.
    #[arg(long)]
    pub interface: bool,
    /// Advance mission tick k only once every input of tick k has arrived, instead of
    /// on the clock (`shoal up --lockstep`): the run is then `shoal sim`'s, byte for
    /// byte. Every process of the run must be given it; --epoch and --warp are ignored.
    #[arg(long)]
    pub lockstep: bool,
    /// Exit when the parent process goes away (set by `shoal up`, so no child outlives it).
    #[arg(long, hide = true)]
    pub exit_with_parent: bool,
}

pub use crate::error::Failure;

pub fn unix_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Checks the common flags and loads the mission: bad input is reported before
/// anything starts.
pub fn load(common: &Common) -> Result<(LoadedMission, MissionClock), Failure> {
    if !common.warp.is_finite() || common.warp <= 0.0 {
        return Err(Failure::BadInput(format!(
            "--warp: must be a positive number, found {}",
            common.warp
        )));
    }
    if let Some(e) = common.epoch {
        if !e.is_finite() || e < 0.0 {
            return Err(Failure::BadInput(format!(
                "--epoch: expected Unix seconds, found {e}"
            )));
        }
    }
    let lm = load_mission(&common.mission).map_err(Failure::BadInput)?;
    if let Some(z) = &common.zenoh {
        zenoh_config(Some(z), None).map_err(|e| Failure::BadInput(format!("{e:#}")))?;
    }
    let clock = MissionClock::new(common.epoch.unwrap_or_else(unix_now), common.warp);
    Ok((lm, clock))
}

/// The vehicle index of `--vehicle ID`, or bad input naming the choices.
pub fn vehicle_index(m: &Mission, file: &Path, id: &str) -> Result<usize, Failure> {
    m.vehicle_index(id).ok_or_else(|| {
        let ids: Vec<&str> = m.vehicles.iter().map(|v| v.id.as_str()).collect();
        Failure::BadInput(format!(
            "--vehicle: {}: no vehicle \"{id}\" (the mission has {})",
            file.display(),
            ids.join(", ")
        ))
    })
}

/// The Zenoh configuration of a process: the file given, a client of `connect`, or a
/// peer of tcp/127.0.0.1:7447 that listens nowhere. Multicast scouting is always off.
pub fn zenoh_config(file: Option<&Path>, connect: Option<&str>) -> Result<zenoh::Config> {
    let mut c = match file {
        Some(f) => {
            let mut c = zenoh::Config::from_file(f)
                .map_err(|e| anyhow!("{e}"))
                .with_context(|| format!("{}: not a usable Zenoh config", f.display()))?;
            tls_paths_beside(&mut c, f)?;
            c
        }
        None => {
            let mut c = zenoh::Config::default();
            let (mode, ep) = match connect {
                Some(ep) => ("client", ep.to_string()),
                None => ("peer", "tcp/127.0.0.1:7447".to_string()),
            };
            set(&mut c, "mode", &format!("\"{mode}\""))?;
            set(&mut c, "connect/endpoints", &format!("[\"{ep}\"]"))?;
            set(&mut c, "listen/endpoints", "[]")?;
            c
        }
    };
    set(&mut c, "scouting/multicast/enabled", "false")?;
    Ok(c)
}

/// The certificate and key paths of a config's TLS section.
pub const TLS_PATH_KEYS: [&str; 5] = [
    "transport/link/tls/root_ca_certificate",
    "transport/link/tls/listen_certificate",
    "transport/link/tls/listen_private_key",
    "transport/link/tls/connect_certificate",
    "transport/link/tls/connect_private_key",
];

/// Makes the relative TLS paths of the config read from `file` relative to that file
/// (Zenoh would take them relative to the working directory), so a fleet folder from
/// `shoal fleet init` works wherever it is copied and whatever directory a unit starts in.
fn tls_paths_beside(c: &mut zenoh::Config, file: &Path) -> Result<()> {
    let dir = file.parent().unwrap_or(Path::new("."));
    for key in TLS_PATH_KEYS {
        let Ok(json) = c.get_json(key) else { continue };
        let Ok(Some(p)) = serde_json::from_str::<Option<String>>(&json) else {
            continue;
        };
        if Path::new(&p).is_relative() {
            let abs = dir.join(&p);
            let value = serde_json::to_string(&abs.to_string_lossy())?;
            set(c, key, &value)?;
        }
    }
    Ok(())
}

pub fn set(c: &mut zenoh::Config, key: &str, json5: &str) -> Result<()> {
    c.insert_json5(key, json5)
        .map_err(|e| anyhow!("zenoh config {key} = {json5}: {e}"))
}

pub async fn open(common: &Common) -> Result<zenoh::Session> {
    let cfg = zenoh_config(common.zenoh.as_deref(), common.connect.as_deref())?;
    zenoh::open(cfg)
        .await
        .map_err(|e| anyhow!("opening the Zenoh session: {e}"))
}

/// Sleeps until mission time `t` on `clock` (returns at once if it has passed).
pub async fn sleep_until(clock: &MissionClock, t: f64) {
    let wait = clock.wall_time(t) - unix_now();
    if wait > 0.0 {
        tokio::time::sleep(Duration::from_secs_f64(wait)).await;
    }
}

/// Resolves when the process should stop: SIGINT, SIGTERM, or (with
/// `--exit-with-parent`) the parent process gone. Returns the signal number (0 for a
/// vanished parent).
///
/// The handlers are installed when this is called, not when it is first awaited, so a
/// signal that comes between the two is not lost (nor kills the process unhandled).
pub fn stop_signal(exit_with_parent: bool) -> impl std::future::Future<Output = i32> {
    use tokio::signal::unix::{signal, SignalKind};
    let mut int = signal(SignalKind::interrupt()).expect("SIGINT handler");
    let mut term = signal(SignalKind::terminate()).expect("SIGTERM handler");
    let parent = std::os::unix::process::parent_id();
    async move {
        let orphaned = async move {
            loop {
                tokio::time::sleep(Duration::from_millis(200)).await;
                if exit_with_parent && std::os::unix::process::parent_id() != parent {
                    return;
                }
            }
        };
        tokio::select! {
            _ = int.recv() => 2,
            _ = term.recv() => 15,
            _ = orphaned => 0,
        }
    }
}

/// Runs a process's body until it ends or the process is told to stop (see
/// [`stop_signal`]); on a signal `farewell` runs (what the process must say before it
/// goes), then the session is closed and the failure says which signal.
pub async fn until_stopped(
    who: &str,
    session: &zenoh::Session,
    exit_with_parent: bool,
    body: impl std::future::Future<Output = Result<(), Failure>>,
    farewell: impl std::future::Future<Output = ()>,
) -> Result<(), Failure> {
    tokio::select! {
        r = body => r,
        sig = stop_signal(exit_with_parent) => {
            tracing::info!("{who}: stopping on signal {sig}");
            farewell.await;
            let _ = session.close().await;
            Err(Failure::Signal(sig))
        }
    }
}

/// Sets up `tracing` for a process: RUST_LOG filters (default info), to stderr.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    use std::io::IsTerminal;
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

/// Runs an async process body on a multi-thread tokio runtime (Zenoh needs one).
pub fn block_on<F: std::future::Future<Output = Result<(), Failure>>>(f: F) -> Result<(), Failure> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| Failure::Other(anyhow!("starting the async runtime: {e}")))?
        .block_on(f)
}

/// Publishes JSON on a key, logging (not failing) on error: a lost telemetry message
/// must not stop a vehicle.
pub async fn put_json<T: serde::Serialize>(s: &zenoh::Session, key: &str, v: &T) {
    let payload = serde_json::to_string(v).expect("payload serialises");
    if let Err(e) = s.put(key, payload).await {
        tracing::warn!("publishing {key}: {e}");
    }
}

/// A process's side of the bus: its session, and how it publishes. Under `--lockstep`
/// every put blocks rather than drops when the network is congested (a lost message
/// would stall the barrier) and is sent at once rather than batched (each waits on the
/// previous one).
#[derive(Clone)]
pub struct Bus {
    pub session: zenoh::Session,
    pub lockstep: bool,
}

impl Bus {
    pub async fn put<T: serde::Serialize>(&self, key: &str, v: &T) {
        if !self.lockstep {
            return put_json(&self.session, key, v).await;
        }
        let payload = serde_json::to_string(v).expect("payload serialises");
        let put = self
            .session
            .put(key, payload)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .express(true);
        if let Err(e) = put.await {
            tracing::warn!("publishing {key}: {e}");
        }
    }
}

/// How long a lockstep process waits for an input before it publishes its latest
/// outputs again: a process that was restarted, or subscribed late, missed them, and
/// every receiver ignores a message it already has.
pub const LOCKSTEP_RESEND: Duration = Duration::from_millis(500);

/// How many ticks an [`Inbox`] holds at most (a lockstep run needs 2 or 3; real time
/// only the few that arrived early).
pub const MAX_HELD_TICKS: usize = 256;

/// Tick-stamped messages of one kind from `senders` senders (vehicle indices), as a
/// lockstep barrier takes them: the first message of each sender for each tick is
/// kept, repeats and messages of ticks already done are ignored.
pub struct Inbox<T> {
    rx: tokio::sync::mpsc::UnboundedReceiver<(u64, usize, T)>,
    held: std::collections::BTreeMap<u64, Vec<Option<T>>>,
    senders: usize,
    /// Ticks below this one are done.
    floor: u64,
    /// The tick last asked for (by `wait` or `take_upto`).
    cursor: u64,
}

/// What feeds an [`Inbox`]: `(tick, sender, message)`.
pub type InboxTx<T> = tokio::sync::mpsc::UnboundedSender<(u64, usize, T)>;

impl<T> Inbox<T> {
    pub fn new(senders: usize) -> (InboxTx<T>, Inbox<T>) {
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
        let inbox = Inbox {
            rx,
            held: Default::default(),
            senders,
            floor: 0,
            cursor: 0,
        };
        (tx, inbox)
    }

    fn hold(&mut self, (k, i, v): (u64, usize, T)) {
        if k < self.floor || i >= self.senders {
            return;
        }
        let row = self
            .held
            .entry(k)
            .or_insert_with(|| (0..self.senders).map(|_| None).collect());
        if row[i].is_none() {
            row[i] = Some(v);
        }
        // Bounded: past the limit the tick farthest from the one asked for last goes:
        // the oldest when a consumer that waits only now and then fell behind (those are
        // obsolete), the newest under a flood of far-future ticks (which so evicts
        // itself, never the ticks due next).
        if self.held.len() > MAX_HELD_TICKS {
            let (first, last) = (self.held.keys().next(), self.held.keys().next_back());
            if let (Some(&first), Some(&last)) = (first, last) {
                if self.cursor.saturating_sub(first) > last.saturating_sub(self.cursor) {
                    self.held.pop_first();
                } else {
                    self.held.pop_last();
                }
            }
        }
    }

    fn complete(&self, k: u64, need: &[bool]) -> bool {
        self.held
            .get(&k)
            .is_some_and(|row| row.iter().zip(need).all(|(v, &n)| !n || v.is_some()))
    }

    /// Waits until every sender in `need` has sent its message of tick `k`, and returns
    /// them (by sender); ticks up to `k` are then done. `None` after `stall` without
    /// completing (the caller publishes its outputs again and waits on), or when the
    /// channel has closed.
    pub async fn wait(&mut self, k: u64, need: &[bool], stall: Duration) -> Option<Vec<Option<T>>> {
        self.cursor = k;
        let deadline = tokio::time::Instant::now() + stall;
        while !self.complete(k, need) {
            match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Ok(Some(item)) => self.hold(item),
                Ok(None) | Err(_) => return None,
            }
        }
        Some(self.finish(k))
    }

    /// The newest tick anything has arrived for (a process that joins a lockstep run
    /// late starts there).
    pub fn latest(&mut self) -> Option<u64> {
        while let Ok(item) = self.rx.try_recv() {
            self.hold(item);
        }
        self.held.keys().next_back().copied()
    }

    /// Waits until something new arrives or `deadline` passes (real time); returns
    /// whether something came.
    pub async fn arrival(&mut self, deadline: tokio::time::Instant) -> bool {
        match tokio::time::timeout_at(deadline, self.rx.recv()).await {
            Ok(Some(item)) => {
                self.hold(item);
                true
            }
            _ => false,
        }
    }

    /// Takes everything that has arrived for ticks up to `k`, oldest first (real time:
    /// a message that comes after its tick is taken at the next call, never dropped).
    pub fn take_upto(&mut self, k: u64) -> Vec<(u64, usize, T)> {
        self.cursor = k;
        while let Ok(item) = self.rx.try_recv() {
            self.hold(item);
        }
        let later = self.held.split_off(&(k + 1));
        let done = std::mem::replace(&mut self.held, later);
        done.into_iter()
            .flat_map(|(t, row)| {
                row.into_iter()
                    .enumerate()
                    .filter_map(move |(i, v)| v.map(|v| (t, i, v)))
            })
            .collect()
    }

    fn finish(&mut self, k: u64) -> Vec<Option<T>> {
        let row = self
            .held
            .remove(&k)
            .unwrap_or_else(|| (0..self.senders).map(|_| None).collect());
        self.held = self.held.split_off(&(k + 1));
        self.floor = self.floor.max(k + 1);
        row
    }
}

/// [`subscribe_json`] into a channel: each payload of `key` that parses, in order, for
/// a loop that `select!`s on it.
pub async fn subscribe_channel<T>(
    session: &zenoh::Session,
    key: &str,
) -> Result<tokio::sync::mpsc::UnboundedReceiver<T>>
where
    T: serde::de::DeserializeOwned + Send + 'static,
{
    let (tx, rx) = tokio::sync::mpsc::unbounded_channel();
    subscribe_json(session, key, move |_, v: T| {
        let _ = tx.send(v);
    })
    .await?;
    Ok(rx)
}

/// Subscribes to `key` for the rest of the session, handing each sample's key and its
/// JSON payload, parsed as `T`, to `f`. Payloads that are not a `T` are skipped (and
/// logged at debug level): a stray message must not stop a process.
pub async fn subscribe_json<T, F>(session: &zenoh::Session, key: &str, f: F) -> Result<()>
where
    T: serde::de::DeserializeOwned,
    F: Fn(&str, T) + Send + Sync + 'static,
{
    session
        .declare_subscriber(key)
        .callback(move |s| {
            // The size bound first, so a huge payload is never copied or parsed.
            if s.payload().len() > topics::MAX_PAYLOAD_BYTES {
                tracing::debug!(
                    "{}: payload of {} bytes skipped",
                    s.key_expr(),
                    s.payload().len()
                );
                return;
            }
            match topics::parse_payload::<T>(&s.payload().to_bytes()) {
                Some(v) => f(s.key_expr().as_str(), v),
                None => tracing::debug!("{}: not the expected JSON payload", s.key_expr()),
            }
        })
        .background()
        .await
        .map_err(|e| anyhow!("subscribing to {key}: {e}"))
}

/// How often an agent puts its mission on `shoal/<id>/mission` (wall time), `up` after
/// it started: every 3 s for the first minute, when recorders and views are being
/// started beside it, then every 10 s (32 vehicles' 6 kB survey then costs the shore
/// link 20 kB/s, half their navigation's).
pub fn mission_every(up: Duration) -> Duration {
    if up < Duration::from_secs(60) {
        Duration::from_secs(3)
    } else {
        Duration::from_secs(10)
    }
}

/// How long a recorder or view given no mission file waits to hear one.
pub const MISSION_WAIT: Duration = Duration::from_secs(30);

/// The mission a run's agents put on `shoal/*/mission`, for a process given only an
/// endpoint: the first that parses, named by the key it came on. Exit 1 (not bad input:
/// the command line was fine) when none comes within [`MISSION_WAIT`].
pub async fn heard_mission(
    session: &zenoh::Session,
) -> Result<crate::link::LoadedMission, Failure> {
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    let sub = session
        .declare_subscriber(topics::ALL_MISSION)
        .callback(move |s| {
            if s.payload().len() > topics::MAX_PAYLOAD_BYTES {
                tracing::warn!(
                    "{}: a mission of {} bytes, over the {} a payload may have: skipped",
                    s.key_expr(),
                    s.payload().len(),
                    topics::MAX_PAYLOAD_BYTES
                );
            } else if let Some(m) =
                topics::parse_payload::<topics::MissionMsg>(&s.payload().to_bytes())
            {
                let _ = tx.send((s.key_expr().to_string(), m));
            }
        })
        .await
        .map_err(|e| anyhow!("subscribing to {}: {e}", topics::ALL_MISSION))?;
    let deadline = tokio::time::Instant::now() + MISSION_WAIT;
    let got = loop {
        match tokio::time::timeout_at(deadline, rx.recv()).await {
            Ok(Some((key, msg))) => match shoal_core::Mission::parse(&msg.toml) {
                Ok(mission) => {
                    break crate::link::LoadedMission {
                        path: PathBuf::from(key),
                        text: msg.toml,
                        mission,
                    }
                }
                Err(e) => tracing::warn!("{key}: not a mission shoal can run: {}", e.with_file(&key)),
            },
            _ => {
                return Err(Failure::Other(anyhow!(
                    "no mission heard on {} within {} s (is a run's agent reachable from here?): give the mission file",
                    topics::ALL_MISSION,
                    MISSION_WAIT.as_secs()
                )))
            }
        }
    };
    let _ = sub.undeclare().await;
    tracing::info!(
        "mission {} heard on {}",
        got.mission.name,
        got.path.display()
    );
    Ok(got)
}

/// A client's Zenoh config from `--zenoh` or `--connect`; a bad one is bad input, named
/// by its flag.
pub fn client_config(
    zenoh: Option<&Path>,
    connect: Option<&str>,
) -> Result<zenoh::Config, Failure> {
    zenoh_config(zenoh, connect).map_err(|e| {
        Failure::BadInput(match connect {
            Some(c) => format!("--connect: \"{c}\": not a Zenoh endpoint: {e:#}"),
            None => format!("{e:#}"),
        })
    })
}

/// Opens the session, then takes the mission: `given`, else the one the run's agents put
/// ([`heard_mission`]). Told to stop meanwhile (`stop`, installed by the caller before
/// anything else), it returns the signal: nothing was recorded or served yet.
pub async fn session_and_mission(
    cfg: zenoh::Config,
    given: Option<crate::link::LoadedMission>,
    stop: &mut (impl std::future::Future<Output = i32> + Unpin),
) -> Result<(zenoh::Session, crate::link::LoadedMission), Failure> {
    let session = tokio::select! {
        s = zenoh::open(cfg) => s.map_err(|e| anyhow!("opening the Zenoh session: {e}"))?,
        sig = &mut *stop => return Err(Failure::Signal(sig)),
    };
    let lm = match given {
        Some(lm) => lm,
        None => tokio::select! {
            lm = heard_mission(&session) => lm?,
            sig = &mut *stop => return Err(Failure::Signal(sig)),
        },
    };
    Ok((session, lm))
}

/// Subscribes to a vehicle's `shoal/<id>/abort` for the rest of the session: every put
/// is an abort request, whatever its payload (a malformed one must not keep a vehicle
/// from stopping); `f` gets the payload as `AbortRequestMsg` when it is one (for the
/// log), else the default. Deletes are ignored.
pub async fn subscribe_abort<F>(session: &zenoh::Session, id: &str, f: F) -> Result<()>
where
    F: Fn(topics::AbortRequestMsg) + Send + Sync + 'static,
{
    let key = topics::abort(id);
    session
        .declare_subscriber(&key)
        .callback(move |s| {
            if s.kind() != zenoh::sample::SampleKind::Put {
                return;
            }
            let msg = if s.payload().len() > topics::MAX_PAYLOAD_BYTES {
                None
            } else {
                topics::parse_payload::<topics::AbortRequestMsg>(&s.payload().to_bytes())
            };
            f(msg.unwrap_or_default())
        })
        .background()
        .await
        .map_err(|e| anyhow!("subscribing to {key}: {e}"))
}

/// The `main` of a runtime process: tracing, `--interface`, the async body, the exit
/// status.
pub fn process_main(
    program: &str,
    interface: Option<String>,
    body: impl std::future::Future<Output = Result<(), Failure>>,
) -> i32 {
    init_tracing();
    if let Some(text) = interface {
        print!("{text}");
        return 0;
    }
    match block_on(body) {
        Ok(()) => 0,
        Err(f) => f.exit_code(program),
    }
}

/// The vehicle id in a `shoal/<id>/...` key (the bus vocabulary's own reading).
pub use shoal_core::topics::vehicle_of as key_vehicle;

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn a_lockstep_inbox_completes_a_tick_from_every_sender_once() {
        let (tx, mut inbox) = Inbox::<&str>::new(2);
        let need = [true, true];
        tx.send((0, 1, "b0")).unwrap();
        tx.send((1, 0, "a1-early")).unwrap();
        tx.send((0, 0, "a0")).unwrap();
        tx.send((0, 0, "a0-again")).unwrap();
        let got = inbox.wait(0, &need, Duration::from_millis(50)).await;
        assert_eq!(
            got,
            Some(vec![Some("a0"), Some("b0")]),
            "first of each, repeats ignored"
        );
        // A repeat of a done tick is ignored; tick 1 lacks sender 1: no completion.
        tx.send((0, 1, "b0-again")).unwrap();
        assert_eq!(inbox.wait(1, &need, Duration::from_millis(50)).await, None);
        tx.send((1, 1, "b1")).unwrap();
        let got = inbox.wait(1, &need, Duration::from_millis(50)).await;
        assert_eq!(got, Some(vec![Some("a1-early"), Some("b1")]));
        // Only some senders needed.
        tx.send((2, 0, "a2")).unwrap();
        let got = inbox
            .wait(2, &[true, false], Duration::from_millis(50))
            .await;
        assert_eq!(got, Some(vec![Some("a2"), None]));
    }

    #[tokio::test]
    async fn an_inbox_holds_a_bounded_number_of_ticks_and_keeps_the_ones_due_first() {
        let (tx, mut inbox) = Inbox::<u64>::new(1);
        for k in (1_000_000..1_000_000 + 10 * MAX_HELD_TICKS as u64).rev() {
            tx.send((k, 0, k)).unwrap();
        }
        tx.send((5, 0, 5)).unwrap();
        assert_eq!(inbox.take_upto(4), vec![]);
        assert_eq!(inbox.held.len(), MAX_HELD_TICKS);
        // The tick due next survived the flood; the farthest ticks went first.
        assert_eq!(inbox.take_upto(5), vec![(5, 0, 5)]);
        assert_eq!(inbox.latest(), Some(1_000_000 + MAX_HELD_TICKS as u64 - 2));
    }

    #[tokio::test]
    async fn an_inbox_that_fell_behind_drops_its_oldest_ticks_not_the_one_it_waits_for() {
        // A gateway waits for its agent's state only when a frame goes out; meanwhile
        // the agent's per-tick batches pile up.
        let (tx, mut inbox) = Inbox::<u64>::new(1);
        for k in 0..1000 {
            tx.send((k, 0, k)).unwrap();
        }
        let got = inbox.wait(999, &[true], Duration::from_millis(50)).await;
        assert_eq!(got, Some(vec![Some(999)]));
        // And while it waits, a resend of the tick it waits for is never the one evicted.
        for k in 1000..1400 {
            tx.send((k, 0, k)).unwrap();
        }
        let got = inbox.wait(1399, &[true], Duration::from_millis(50)).await;
        assert_eq!(got, Some(vec![Some(1399)]));
    }

    #[tokio::test]
    async fn a_real_time_inbox_keeps_a_message_that_comes_after_its_tick() {
        let (tx, mut inbox) = Inbox::<u32>::new(1);
        tx.send((3, 0, 3)).unwrap();
        tx.send((5, 0, 5)).unwrap();
        assert_eq!(inbox.take_upto(4), vec![(3, 0, 3)]);
        // Late for tick 4: taken at the next call, not dropped.
        tx.send((4, 0, 4)).unwrap();
        assert_eq!(inbox.take_upto(5), vec![(4, 0, 4), (5, 0, 5)]);
        assert_eq!(inbox.latest(), None);
        tx.send((9, 0, 9)).unwrap();
        assert_eq!(inbox.latest(), Some(9));
    }
}
