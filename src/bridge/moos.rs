//! `shoal bridge moos --mission FILE --vehicle ID --moosdb HOST:PORT [--moos-file FILE]`:
//! one vehicle's MOOSDB on shoal's bus. The shell: a TCP socket to the MOOSDB (the
//! v10 handshake, packets both ways, a timing message every wall second), the Zenoh
//! session, the timers. What it makes of the mail and what it posts is
//! `shoal_bridge::moos_bridge`'s.
//!
//! It runs until it is stopped (SIGINT, SIGTERM), not to the mission's end: after the
//! end the agent leaves the vehicle on `safety.on_end`, and a `hold` is the bridge's to
//! steer for as long as the vehicle is in the water, as a frontseat would.
//!
//! A lost MOOSDB (refused, closed, silent) is retried with a backoff of 1 s doubling to
//! 30 s (forgiven only a link that stayed up 3 s), said in the log each time; meanwhile nothing is posted and the status says
//! `connected: false`, and once back its subscriptions are made again. A MOOSDB that
//! refuses the client's name (another client has it) is bad input: exit 2.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::anyhow;
use clap::Args;
use shoal_bridge::moos::{self, decode_packet, encode_packet, packet_len, Msg, Poster};
use shoal_bridge::moos_bridge::{check_moos_file, read_moos_file, BridgeConfig, MoosBridge};
use shoal_core::topics::{self, ReceivedMsg, SetpointMsg};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::sync::mpsc;

use crate::runtime::{
    load, open, put_json, subscribe_channel, unix_now, until_stopped, vehicle_index, Common,
    Failure,
};

/// What `--help` says this process is.
pub const ABOUT: &str = "Bridge a vehicle's MOOSDB (MOOS-IvP) to shoal's bus: subscribes to NAV_LAT, NAV_LONG, NAV_HEADING, NAV_SPEED, NAV_DEPTH and publishes them as shoal/<ID>/nav in the mission's metres and time; posts DESIRED_HEADING, DESIRED_SPEED (and DESIRED_DEPTH) every control period while the agent's track setpoint is valid, and nothing once it has expired, so pMarinePID's own staleness stops the vehicle. Never takes the helm unless --take-control. Exit status: 2 for bad input (a refused client name included), 1 for other failures, 128+N on signal N.";

#[derive(Args, Debug, Clone)]
pub struct MoosArgs {
    #[command(flatten)]
    pub common: Common,
    /// The vehicle this MOOS community is.
    #[arg(long, value_name = "ID")]
    pub vehicle: String,
    /// The vehicle's MOOSDB.
    #[arg(long, value_name = "HOST:PORT")]
    pub moosdb: String,
    /// The community's .moos file: its LatOrigin/LongOrigin must be the mission's
    /// [origin] (within 1 m) and its MOOSTimeWarp the bridge's --warp.
    #[arg(long, value_name = "FILE")]
    pub moos_file: Option<PathBuf>,
    /// The navigation variables' prefix.
    #[arg(long, default_value = "NAV", value_name = "PREFIX")]
    pub prefix: String,
    /// Its client name on the MOOSDB (default shoal_bridge_<ID>).
    #[arg(long, value_name = "NAME")]
    pub name: Option<String>,
    /// Post MOOS_MANUAL_OVERRIDE=false on connecting, handing the helm to shoal. Without
    /// it the override stays the operator's.
    #[arg(long)]
    pub take_control: bool,
}

pub fn interface(id: &str) -> String {
    format!(
        "bridge moos {id}\n\
         subscribes:\n  {}  {{t_s, heading_deg, speed_mps, mode, valid_until_s, hold_e_m, hold_n_m, depth_m}}: the agent's setpoint\n  \
         {}  {{tick, items: [state]}}: the states its gateway accepted (each posted as a NODE_REPORT)\n  \
         MOOSDB: NAV_LAT, NAV_LONG, NAV_HEADING, NAV_SPEED, NAV_DEPTH (the prefix is --prefix); DESIRED_HEADING, DESIRED_SPEED, DESIRED_DEPTH (to spot another helm); MOOS_MANUAL_OVERRIDE\n\
         publishes:\n  {}  {{t_s, e_m, n_m, heading_deg, speed_mps, lat_deg, lon_deg, depth_m, autopilot, setpoint_expired}} every control period, once the MOOSDB has given position, heading and speed\n  \
         {}  {{t_s, connected, nav_age_s, setpoint_age_s, mode, expired, manual_override, other_helms}} every mission second\n  \
         MOOSDB: DESIRED_HEADING, DESIRED_SPEED (and DESIRED_DEPTH with depth) every control period while a track setpoint is valid; MOOS_MANUAL_OVERRIDE=false with --take-control; a NODE_REPORT per state heard\n",
        topics::setpoint(id),
        topics::received(id),
        topics::nav(id),
        topics::bridge_status(id),
    )
}

pub fn main(args: MoosArgs) -> i32 {
    let iface = args.common.interface.then(|| interface(&args.vehicle));
    crate::runtime::process_main("bridge moos", iface, run(args))
}

/// The longest wait between two attempts to reach the MOOSDB (s).
const MAX_BACKOFF_S: f64 = 30.0;
/// How long a handshake may take (s).
const HANDSHAKE_S: u64 = 5;

/// What the socket's reader hands the loop.
enum Heard {
    Mail(Vec<Msg>),
    Lost(String),
}

async fn run(args: MoosArgs) -> Result<(), Failure> {
    let (lm, clock) = load(&args.common)?;
    let m = &lm.mission;
    let me = vehicle_index(m, &lm.path, &args.vehicle)?;
    if args.common.lockstep {
        return Err(Failure::BadInput(
            "--lockstep: a MOOS community keeps its own time; a bridge runs in real time".into(),
        ));
    }
    let origin = m.origin.ok_or_else(|| {
        Failure::BadInput(format!(
            "{}: [origin]: needed by the MOOS bridge (positions come from NAV_LAT and NAV_LONG)",
            lm.path.display()
        ))
    })?;
    moos::check_db_addr(&args.moosdb).map_err(|e| Failure::BadInput(format!("--moosdb: {e}")))?;
    let addr = args.moosdb.clone();
    if args.prefix.is_empty()
        || !args
            .prefix
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_')
    {
        return Err(Failure::BadInput(format!(
            "--prefix: \"{}\": letters, digits and '_'",
            args.prefix
        )));
    }
    if let Some(f) = &args.moos_file {
        let text = std::fs::read_to_string(f)
            .map_err(|e| Failure::BadInput(format!("--moos-file: {}: {e}", f.display())))?;
        let mf = read_moos_file(&text)
            .map_err(|e| Failure::BadInput(format!("--moos-file: {}: {e}", f.display())))?;
        let errs = check_moos_file(&mf, origin, args.common.warp);
        if !errs.is_empty() {
            return Err(Failure::BadInput(format!(
                "--moos-file: {}: {}",
                f.display(),
                errs.join("; ")
            )));
        }
    }
    let id = args.vehicle.clone();
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| format!("shoal_bridge_{id}"));
    let v = &m.vehicles[me];
    let mut core = MoosBridge::new(
        BridgeConfig {
            prefix: args.prefix.clone(),
            origin,
            epoch_s: clock.epoch_unix_s,
            warp: clock.warp,
            setpoint_ttl_s: m.safety.setpoint_ttl_s,
            depth_control: m.depth(me) != 0.0,
            speed_max_mps: v.model.speed_max_mps,
            take_control: args.take_control,
        },
        &name,
    );

    let session = open(&args.common).await.map_err(Failure::Other)?;
    let mut setpoints = subscribe_channel::<SetpointMsg>(&session, &topics::setpoint(&id))
        .await
        .map_err(Failure::Other)?;
    // The states its gateway accepted: the vehicles its agent hears, for NODE_REPORTs.
    let mut heard_states = subscribe_channel::<ReceivedMsg>(&session, &topics::received(&id))
        .await
        .map_err(Failure::Other)?;
    tracing::info!(
        "bridge moos {id}: MOOSDB at {addr} as \"{name}\"; nav on {}",
        topics::nav(&id)
    );

    let body = async {
        let period = Duration::from_secs_f64(m.sim.control_period_s / clock.warp);
        let mut control = tokio::time::interval(period);
        control.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut status = tokio::time::interval(Duration::from_secs_f64(1.0 / clock.warp));
        status.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut timing = tokio::time::interval(Duration::from_millis(900));
        let mut poster = Poster::new(&name);
        let mut writer: Option<tokio::net::tcp::OwnedWriteHalf> = None;
        let (mail_tx, mut heard) = mpsc::unbounded_channel::<Heard>();
        let mut backoff = shoal_core::time::Backoff::new(1.0, MAX_BACKOFF_S);
        // A MOOSDB that takes the client and drops it at once is not forgiven its
        // backoff (`Backoff::lost`).
        let mut up_since = std::time::Instant::now();
        let mut retry_at = tokio::time::Instant::now();
        loop {
            let now_t = clock.mission_time(unix_now());
            tokio::select! {
                _ = tokio::time::sleep_until(retry_at), if writer.is_none() => {
                    match connect(&addr, &name, core.moos_time(clock.mission_time(unix_now()))).await {
                        Ok((stream, w)) => {
                            tracing::info!(
                                "bridge moos {id}: connected to {addr} (community \"{}\"{})",
                                w.community,
                                if w.asynchronous { "" } else { ", a DB without v10's asynchronous support" }
                            );
                            up_since = std::time::Instant::now();
                            let (mut rd, mut wr) = stream.into_split();
                            let hello = core.on_connect(&mut poster, core.moos_time(clock.mission_time(unix_now())));
                            if let Err(e) = wr.write_all(&encode_packet(&hello)).await {
                                tracing::warn!("bridge moos {id}: lost {addr} subscribing: {e}");
                                retry_at = tokio::time::Instant::now() + Duration::from_secs_f64(backoff.fail());
                                continue;
                            }
                            writer = Some(wr);
                            let tx = mail_tx.clone();
                            tokio::spawn(async move {
                                let why = loop {
                                    match read_packet(&mut rd).await {
                                        Ok(msgs) => {
                                            if tx.send(Heard::Mail(msgs)).is_err() {
                                                return;
                                            }
                                        }
                                        Err(e) => break e,
                                    }
                                };
                                let _ = tx.send(Heard::Lost(why));
                            });
                        }
                        Err(ConnectError::Refused(why)) => {
                            return Err(Failure::BadInput(format!(
                                "--moosdb {addr}: the MOOSDB refused \"{name}\": {why} (another client has the name? give --name)"
                            )));
                        }
                        Err(ConnectError::Other(e)) => {
                            let wait = backoff.fail();
                            tracing::warn!("bridge moos {id}: cannot reach the MOOSDB at {addr}: {e}; retrying in {wait:.0} s");
                            retry_at = tokio::time::Instant::now() + Duration::from_secs_f64(wait);
                        }
                    }
                }
                Some(h) = heard.recv() => match h {
                    Heard::Mail(msgs) => {
                        for msg in &msgs {
                            if let Some(w) = core.mail(msg) {
                                tracing::warn!("bridge moos {id}: {w}");
                            }
                        }
                    }
                    Heard::Lost(why) => {
                        let wait = backoff.lost(up_since.elapsed().as_secs_f64());
                        tracing::warn!("bridge moos {id}: lost the MOOSDB at {addr}: {why}; retrying in {wait:.0} s (nothing is posted meanwhile)");
                        writer = None;
                        retry_at = tokio::time::Instant::now() + Duration::from_secs_f64(wait);
                    }
                },
                Some(sp) = setpoints.recv() => core.setpoint(&sp, now_t),
                Some(r) = heard_states.recv() => {
                    if let (Some(w), false) = (writer.as_mut(), r.items.is_empty()) {
                        let reports = core.heard(&r.items, &mut poster);
                        if let Err(e) = w.write_all(&encode_packet(&reports)).await {
                            tracing::warn!("bridge moos {id}: writing to the MOOSDB: {e}");
                        }
                    }
                }
                _ = control.tick() => {
                    let t = clock.mission_time(unix_now());
                    let was_expired = core.expired();
                    let posts = core.control(t, &mut poster);
                    if core.expired() && !was_expired {
                        tracing::warn!("bridge moos {id}: the track setpoint expired at {t:.1} s: posting nothing, so pMarinePID goes PID_STALE and stops the vehicle (redeploy once shoal's agent is back)");
                    }
                    if let (Some(w), false) = (writer.as_mut(), posts.is_empty()) {
                        if let Err(e) = w.write_all(&encode_packet(&posts)).await {
                            tracing::warn!("bridge moos {id}: writing to the MOOSDB: {e}");
                        }
                    }
                    if let Some(nav) = core.fresh_nav() {
                        put_json(&session, &topics::nav(&id), &nav).await;
                    }
                }
                _ = timing.tick(), if writer.is_some() => {
                    let local = core.moos_time(clock.mission_time(unix_now()));
                    if let Some(w) = writer.as_mut() {
                        let _ = w.write_all(&encode_packet(&[poster.timing(local)])).await;
                    }
                }
                _ = status.tick() => {
                    let t = clock.mission_time(unix_now());
                    let msg = core.status(t, writer.is_some());
                    put_json(&session, &topics::bridge_status(&id), &msg).await;
                }
            }
        }
    };
    until_stopped(
        "bridge moos",
        &session,
        args.common.exit_with_parent,
        body,
        async {},
    )
    .await
}

enum ConnectError {
    Refused(String),
    Other(anyhow::Error),
}

/// Connects, shakes hands as `name` at MOOS time `moos_time`, and returns the stream
/// and the DB's welcome.
async fn connect(
    addr: &str,
    name: &str,
    moos_time: f64,
) -> Result<(TcpStream, moos::Welcome), ConnectError> {
    let other = |e: anyhow::Error| ConnectError::Other(e);
    let timeout = Duration::from_secs(HANDSHAKE_S);
    let mut stream = tokio::time::timeout(timeout, TcpStream::connect(addr))
        .await
        .map_err(|_| other(anyhow!("no connection within {HANDSHAKE_S} s")))?
        .map_err(|e| other(anyhow!("{e}")))?;
    let _ = stream.set_nodelay(true);
    stream
        .write_all(&moos::handshake(name, moos_time))
        .await
        .map_err(|e| other(anyhow!("sending the handshake: {e}")))?;
    let reply = tokio::time::timeout(timeout, read_packet(&mut stream))
        .await
        .map_err(|_| other(anyhow!("no welcome within {HANDSHAKE_S} s")))?
        .map_err(|e| other(anyhow!("{e}")))?;
    match moos::welcome(&reply) {
        Ok(w) => Ok((stream, w)),
        Err(moos::MoosError::Refused(why)) => Err(ConnectError::Refused(why)),
        Err(e) => Err(other(anyhow!("{e}"))),
    }
}

/// Reads one whole packet from the socket and decodes it.
async fn read_packet<R: AsyncReadExt + Unpin>(r: &mut R) -> Result<Vec<Msg>, String> {
    let mut buf = vec![0u8; 4];
    r.read_exact(&mut buf)
        .await
        .map_err(|e| format!("reading: {e}"))?;
    let len = packet_len(&buf)
        .map_err(|e| e.to_string())?
        .expect("4 bytes are there");
    buf.resize(len, 0);
    r.read_exact(&mut buf[4..])
        .await
        .map_err(|e| format!("reading: {e}"))?;
    decode_packet(&buf).map_err(|e| e.to_string())
}
