//! `shoal bridge mavlink --mission FILE --vehicle ID --connect ADDR`: one vehicle's
//! MAVLink autopilot (ArduSub, ArduRover) on shoal's bus. The shell: the MAVLink
//! connection (the `mavlink` crate's UDP or TCP transport), the Zenoh session, the
//! timers. What it makes of the autopilot's messages and what it sends is
//! `shoal_bridge::mavlink_bridge`'s.
//!
//! It runs until it is stopped (SIGINT, SIGTERM), as the MOOS bridge does; stopped
//! while it steers, it first sends the core's neutral command. A TCP link that is
//! refused, lost, or does not take a send within a second is retried with a backoff of
//! 1 s doubling to 30 s (forgiven only a link that stayed up 3 s), said in the log each
//! time; connecting runs in a task of its own, so the status goes on meanwhile. An
//! autopilot that falls silent (no heartbeat for 3 s, on either transport) is one it
//! does not steer. Meanwhile nothing is sent but its own heartbeat, so the autopilot's
//! own time-outs stop the vehicle, and a setpoint that expired meanwhile is never sent
//! once the link is back.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Args;
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{AsyncMavConnection, MavHeader, MavlinkVersion};
use shoal_bridge::mavlink_bridge::{
    check_addr, companion_heartbeat, MavBridge, MavConfig, SteerMode, ThrustTable,
    DEFAULT_THRUST_TABLE, NEUTRAL_S,
};
use shoal_core::time::Backoff;
use shoal_core::topics::{self, SetpointMsg};
use tokio::sync::mpsc;

use crate::runtime::{
    load, open, put_json, subscribe_channel, unix_now, until_stopped, vehicle_index, Common,
    Failure,
};

/// What `--help` says this process is.
pub const ABOUT: &str = "Bridge a vehicle's MAVLink autopilot (ArduSub on a BlueROV2, ArduRover on a boat) to shoal's bus: GLOBAL_POSITION_INT, ATTITUDE and VFR_HUD in as shoal/<ID>/nav in the mission's metres; while the agent's track setpoint is valid and the autopilot is armed in the bridge's mode, every control period: in alt-hold SET_ATTITUDE_TARGET, MANUAL_CONTROL (and a depth target), in guided SET_POSITION_TARGET_LOCAL_NED; nothing once it has expired, so the autopilot's own time-outs stop the vehicle. Never arms, disarms or changes mode unless --take-control. Exit status: 2 for bad input, 1 for other failures, 128+N on signal N.";

#[derive(Args, Debug, Clone)]
pub struct MavlinkArgs {
    /// The mission file (TOML); it needs an [origin].
    #[arg(long, value_name = "FILE")]
    pub mission: PathBuf,
    /// The vehicle this autopilot is.
    #[arg(long, value_name = "ID")]
    pub vehicle: String,
    /// The autopilot's MAVLink address: udpin:ADDR:PORT (listen: ArduSub's and
    /// mavlink-router's usual), udpout:HOST:PORT, tcpout:HOST:PORT (ArduPilot SITL's
    /// tcp:5760) or tcpin:ADDR:PORT. A serial autopilot goes through mavlink-router.
    #[arg(long, value_name = "ADDR")]
    pub connect: String,
    /// How it steers: `alt-hold` (ArduSub ALT_HOLD: attitude target, MANUAL_CONTROL
    /// thrust, depth target) or `guided` (ArduSub or ArduRover GUIDED: velocity and yaw;
    /// needs a position estimate). Default: alt-hold for a vehicle that dives, guided
    /// for one at the surface.
    #[arg(long, value_name = "MODE", value_parser = ["alt-hold", "guided"])]
    pub mode: Option<String>,
    /// Speed (m/s) to MANUAL_CONTROL's forward axis (per mille), in alt-hold:
    /// SPEED:THRUST,... from speed 0, linear between points (docs/bridges.md says how to
    /// calibrate it).
    #[arg(long, value_name = "TABLE", default_value = DEFAULT_THRUST_TABLE)]
    pub thrust_table: String,
    /// Its MAVLink system id. ArduSub takes MANUAL_CONTROL only from its ground
    /// station's (SYSID_MYGCS, 255 by default): in alt-hold this must be that id, and no
    /// joystick may send from it meanwhile.
    #[arg(long, default_value_t = 255, value_name = "N")]
    pub sysid: u8,
    /// Its MAVLink component id (191: an onboard computer).
    #[arg(long, default_value_t = 191, value_name = "N")]
    pub compid: u8,
    /// Set the autopilot's mode to the bridge's and arm it (asked every 2 s until both
    /// hold). Without it the mode and arming stay the operator's.
    #[arg(long)]
    pub take_control: bool,
    /// A Zenoh JSON5 config file for the bus (a fleet's ID-bridge.json5).
    #[arg(long, value_name = "CONFIG", conflicts_with = "bus")]
    pub zenoh: Option<PathBuf>,
    /// Connect to the bus as a client of this Zenoh endpoint (default: a peer of
    /// tcp/127.0.0.1:7447).
    #[arg(long, value_name = "ENDPOINT")]
    pub bus: Option<String>,
    /// Wall time of mission time 0, in Unix seconds (default: now).
    #[arg(long, value_name = "UNIX_S")]
    pub epoch: Option<f64>,
    /// Time acceleration: mission seconds per wall second (ArduPilot SITL's --speedup).
    #[arg(long, default_value_t = 1.0, value_name = "W")]
    pub warp: f64,
    /// Print the keys and messages it takes and gives, and exit.
    #[arg(long)]
    pub interface: bool,
    #[arg(long, hide = true)]
    pub exit_with_parent: bool,
}

impl MavlinkArgs {
    fn common(&self) -> Common {
        Common {
            mission: self.mission.clone(),
            zenoh: self.zenoh.clone(),
            connect: self.bus.clone(),
            epoch: self.epoch,
            warp: self.warp,
            interface: self.interface,
            lockstep: false,
            exit_with_parent: self.exit_with_parent,
        }
    }
}

pub fn interface(id: &str) -> String {
    format!(
        "bridge mavlink {id}\n\
         subscribes:\n  {}  {{t_s, heading_deg, speed_mps, mode, valid_until_s, hold_e_m, hold_n_m, depth_m}}: the agent's setpoint\n  \
         MAVLink: HEARTBEAT (the autopilot's mode and arming), GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD, EKF_STATUS_REPORT, GPS_GLOBAL_ORIGIN\n\
         publishes:\n  {}  {{t_s, e_m, n_m, heading_deg, speed_mps, lat_deg, lon_deg, depth_m, autopilot, setpoint_expired}} every control period, once the autopilot has given position, attitude and speed\n  \
         {}  {{t_s, connected, nav_age_s, setpoint_age_s, mode, expired, autopilot_mode, armed, ekf_position, not_steering}} every mission second\n  \
         MAVLink: HEARTBEAT (a companion computer) at 1 Hz; on hearing the autopilot, COMMAND_LONG SET_MESSAGE_INTERVAL (the messages above) and REQUEST_MESSAGE (the EKF origin); every control period while a track setpoint is valid and the autopilot is armed in the bridge's mode: alt-hold SET_ATTITUDE_TARGET, MANUAL_CONTROL (and SET_POSITION_TARGET_GLOBAL_INT for depth), guided SET_POSITION_TARGET_LOCAL_NED (SET_POSITION_TARGET_GLOBAL_INT for a hold); with --take-control COMMAND_LONG DO_SET_MODE and COMPONENT_ARM_DISARM\n",
        topics::setpoint(id),
        topics::nav(id),
        topics::bridge_status(id),
    )
}

pub fn main(args: MavlinkArgs) -> i32 {
    let iface = args.interface.then(|| interface(&args.vehicle));
    crate::runtime::process_main("bridge mavlink", iface, run(args))
}

/// The longest wait between two attempts at a TCP autopilot (s).
const MAX_BACKOFF_S: f64 = 30.0;
/// How long a connection attempt may take (but a `tcpin:`'s, which waits for its peer).
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);
/// How long a send may take before the link counts as lost.
const SEND_TIMEOUT: Duration = Duration::from_secs(1);

/// What the connection's tasks hand the loop.
enum Heard {
    Connected(Result<Conn, String>),
    Msg(MavHeader, Box<MavMessage>),
    Lost(String),
}

type Conn = Arc<mavlink::AsyncConnection<MavMessage>>;

async fn run(args: MavlinkArgs) -> Result<(), Failure> {
    let common = args.common();
    let (lm, clock) = load(&common)?;
    let m = &lm.mission;
    let me = vehicle_index(m, &lm.path, &args.vehicle)?;
    let origin = m.origin.ok_or_else(|| {
        Failure::BadInput(format!(
            "{}: [origin]: needed by the MAVLink bridge (positions come from latitude and longitude)",
            lm.path.display()
        ))
    })?;
    check_addr(&args.connect).map_err(|e| Failure::BadInput(format!("--connect: {e}")))?;
    let thrust = ThrustTable::parse(&args.thrust_table)
        .map_err(|e| Failure::BadInput(format!("--thrust-table: {e}")))?;
    let dives = m.depth(me) != 0.0;
    let mode = match args.mode.as_deref() {
        Some(s) => SteerMode::parse(s).map_err(|e| Failure::BadInput(format!("--mode: {e}")))?,
        None => SteerMode::default_for(dives),
    };
    let v = &m.vehicles[me];
    if mode == SteerMode::AltHold && thrust.top_speed() < v.model.speed_max_mps {
        tracing::warn!(
            "bridge mavlink {}: --thrust-table reaches {} m/s, below the vehicle's speed_max_mps ({} m/s): faster setpoints get the table's last thrust",
            args.vehicle,
            thrust.top_speed(),
            v.model.speed_max_mps
        );
    }
    let id = args.vehicle.clone();
    let mut core = MavBridge::new(MavConfig {
        origin,
        setpoint_ttl_s: m.safety.setpoint_ttl_s,
        depth_control: dives,
        speed_max_mps: v.model.speed_max_mps,
        mode,
        thrust,
        take_control: args.take_control,
        max_vertical_speed_mps: v.model.max_vertical_speed_mps,
    });
    let session = open(&common).await.map_err(Failure::Other)?;
    let mut setpoints = subscribe_channel::<SetpointMsg>(&session, &topics::setpoint(&id))
        .await
        .map_err(Failure::Other)?;
    let addr = args.connect.clone();
    tracing::info!(
        "bridge mavlink {id}: autopilot at {addr}, mode {}, as system {} component {}; nav on {}",
        mode.name(),
        args.sysid,
        args.compid,
        topics::nav(&id)
    );
    let header = MavHeader {
        system_id: args.sysid as u32,
        component_id: args.compid,
        sequence: 0,
    };
    let started = Instant::now();
    let boot_ms = move || started.elapsed().as_millis() as u32;

    // What a stop (SIGTERM) sends: the core's neutral command for the state it is in,
    // on the link as it is, refreshed every control period.
    let farewell_state: Arc<std::sync::Mutex<(Option<Conn>, Vec<MavMessage>)>> = Arc::default();
    let farewell = {
        let state = farewell_state.clone();
        let id = id.clone();
        async move {
            let (conn, msgs) = state.lock().unwrap().clone();
            if let (Some(c), false) = (conn, msgs.is_empty()) {
                tracing::info!("bridge mavlink {id}: stopping: a neutral command to the autopilot");
                for _ in 0..3 {
                    for m in &msgs {
                        let _ = tokio::time::timeout(SEND_TIMEOUT, c.send(&header, m)).await;
                    }
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
            }
        }
    };

    let body = async {
        let period = Duration::from_secs_f64(m.sim.control_period_s / clock.warp);
        let mut control = tokio::time::interval(period);
        control.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mission_second = Duration::from_secs_f64(1.0 / clock.warp);
        let mut status = tokio::time::interval(mission_second);
        status.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        // Once a mission second: an autopilot's heartbeat failsafe counts in its own
        // (simulated, under SITL's --speedup) seconds.
        let mut beat = tokio::time::interval(mission_second);
        beat.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let mut conn: Option<Conn> = None;
        let mut connecting = false;
        let mut up_since = Instant::now();
        let (mail_tx, mut heard) = mpsc::unbounded_channel::<Heard>();
        let mut backoff = Backoff::new(1.0, MAX_BACKOFF_S);
        let mut retry_at = tokio::time::Instant::now();
        // A lost link: nothing is sent until it is back; a link that failed at once
        // is not forgiven its backoff.
        let lose = |why: String,
                    conn: &mut Option<Conn>,
                    backoff: &mut Backoff,
                    up_since: Instant,
                    retry_at: &mut tokio::time::Instant| {
            let wait = backoff.lost(up_since.elapsed().as_secs_f64());
            tracing::warn!("bridge mavlink {id}: lost the link to {addr}: {why}; retrying in {wait:.0} s (nothing is sent meanwhile)");
            *conn = None;
            *retry_at = tokio::time::Instant::now() + Duration::from_secs_f64(wait);
        };
        loop {
            tokio::select! {
                _ = tokio::time::sleep_until(retry_at), if conn.is_none() && !connecting => {
                    // In a task of its own: a TCP connect may wait minutes, a tcpin for
                    // its peer, and the loop keeps publishing its status meanwhile.
                    connecting = true;
                    let tx = mail_tx.clone();
                    let a = addr.clone();
                    tokio::spawn(async move {
                        let attempt = mavlink::connect_async::<MavMessage>(&a);
                        let r = if a.starts_with("tcpin:") {
                            attempt.await.map_err(|e| e.to_string())
                        } else {
                            match tokio::time::timeout(CONNECT_TIMEOUT, attempt).await {
                                Ok(r) => r.map_err(|e| e.to_string()),
                                Err(_) => Err(format!("no connection within {} s", CONNECT_TIMEOUT.as_secs())),
                            }
                        };
                        let _ = tx.send(Heard::Connected(r.map(|mut c| {
                            c.set_protocol_version(MavlinkVersion::V2);
                            c.set_allow_recv_any_version(true);
                            Arc::new(c)
                        })));
                    });
                }
                Some(h) = heard.recv() => match h {
                    Heard::Connected(Ok(c)) => {
                        connecting = false;
                        tracing::info!("bridge mavlink {id}: link to {addr} open");
                        up_since = Instant::now();
                        let rx = c.clone();
                        let tx = mail_tx.clone();
                        tokio::spawn(async move {
                            loop {
                                match rx.recv().await {
                                    Ok((h, msg)) => {
                                        if tx.send(Heard::Msg(h, Box::new(msg))).is_err() {
                                            return;
                                        }
                                    }
                                    // A message of another dialect, or a bad checksum: skip.
                                    Err(MessageReadError::Parse(_)) => {}
                                    Err(e) => {
                                        let _ = tx.send(Heard::Lost(e.to_string()));
                                        return;
                                    }
                                }
                            }
                        });
                        conn = Some(c);
                    }
                    Heard::Connected(Err(e)) => {
                        connecting = false;
                        let wait = backoff.fail();
                        tracing::warn!("bridge mavlink {id}: cannot reach the autopilot at {addr}: {e}; retrying in {wait:.0} s (nothing is sent meanwhile)");
                        retry_at = tokio::time::Instant::now() + Duration::from_secs_f64(wait);
                    }
                    Heard::Msg(hdr, msg) => {
                        let t = clock.mission_time(unix_now());
                        if let Some(note) = core.mail(&hdr, &msg, t) {
                            tracing::info!("bridge mavlink {id}: {note}");
                        }
                    }
                    Heard::Lost(why) => lose(why, &mut conn, &mut backoff, up_since, &mut retry_at),
                },
                Some(sp) = setpoints.recv() => core.setpoint(&sp, clock.mission_time(unix_now())),
                _ = control.tick() => {
                    let t = clock.mission_time(unix_now());
                    let was_expired = core.expired();
                    let (out, note) = core.control(t, boot_ms());
                    if let Some(note) = note {
                        tracing::warn!("bridge mavlink {id}: {note}");
                    }
                    if core.expired() && !was_expired {
                        tracing::warn!("bridge mavlink {id}: the track setpoint expired at {t:.1} s: a neutral command for {NEUTRAL_S} s, then nothing, so the autopilot's own time-outs hold the vehicle stopped");
                    }
                    if let Some(c) = conn.clone() {
                        for msg in &out {
                            // Never late: a send that cannot go out within its time is a
                            // lost link, not a queue of stale targets.
                            match tokio::time::timeout(SEND_TIMEOUT, c.send(&header, msg)).await {
                                Ok(Ok(_)) => {}
                                Ok(Err(e)) => {
                                    lose(format!("sending: {e}"), &mut conn, &mut backoff, up_since, &mut retry_at);
                                    break;
                                }
                                Err(_) => {
                                    lose("a send did not go out within 1 s".into(), &mut conn, &mut backoff, up_since, &mut retry_at);
                                    break;
                                }
                            }
                        }
                    }
                    *farewell_state.lock().unwrap() = (conn.clone(), core.shutdown(t, boot_ms()));
                    if let Some(nav) = core.fresh_nav() {
                        put_json(&session, &topics::nav(&id), &nav).await;
                    }
                }
                _ = beat.tick() => {
                    if let Some(c) = &conn {
                        let _ = tokio::time::timeout(SEND_TIMEOUT, c.send(&header, &companion_heartbeat())).await;
                    }
                }
                _ = status.tick() => {
                    let t = clock.mission_time(unix_now());
                    put_json(&session, &topics::bridge_status(&id), &core.status(t, conn.is_some())).await;
                }
            }
        }
    };
    until_stopped(
        "bridge mavlink",
        &session,
        args.exit_with_parent,
        body,
        farewell,
    )
    .await
}
