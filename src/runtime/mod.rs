//! The multi-process runtime's shells: the `agent`, `gateway` and `channel-sim`
//! processes and `shoal up`, over Zenoh. Each process parses its flags, loads the
//! mission, opens a Zenoh session and drives the same pure cores as `shoal sim` on the
//! shared mission clock. Every timestamp on the bus is in mission seconds.

pub mod agent;
pub mod channel_sim;
pub mod emu;
pub mod gateway;
pub mod recorder;
pub mod router;
pub mod serial;
pub mod up;

use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use anyhow::{anyhow, Context, Result};
use clap::Args;
use shoal_core::time::MissionClock;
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
        Some(f) => zenoh::Config::from_file(f)
            .map_err(|e| anyhow!("{e}"))
            .with_context(|| format!("{}: not a usable Zenoh config", f.display()))?,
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
pub async fn stop_signal(exit_with_parent: bool) -> i32 {
    use tokio::signal::unix::{signal, SignalKind};
    let mut int = signal(SignalKind::interrupt()).expect("SIGINT handler");
    let mut term = signal(SignalKind::terminate()).expect("SIGTERM handler");
    let parent = std::os::unix::process::parent_id();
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
            let parsed = s
                .payload()
                .try_to_string()
                .ok()
                .and_then(|t| serde_json::from_str::<T>(&t).ok());
            match parsed {
                Some(v) => f(s.key_expr().as_str(), v),
                None => tracing::debug!("{}: not the expected JSON payload", s.key_expr()),
            }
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

/// The vehicle id in a `shoal/<id>/...` key.
pub fn key_vehicle(key: &str) -> Option<&str> {
    key.split('/').nth(1)
}
