//! The `gateway` process: one vehicle's link layer between its agent and the water, a
//! transport around the pure `GatewayNode` (medium access, newest-only queue, slot
//! capacity, codec, replay protection), run every control tick of the mission clock or,
//! under `--lockstep`, when the tick's inputs are in. The water is channel-sim over
//! Zenoh (`--link sim`) or a serial modem's driver thread (`--link serial:`/`emu:`).

use std::time::Duration;

use anyhow::anyhow;
use clap::Args;
use shoal_core::bus::{tick_of, Batch};
use shoal_core::record::{event_json, AbortCause, LinkEventKind};
use shoal_core::state::SharedState;
use shoal_core::topics::{self, AcousticMsg, GatewayStatusMsg, NavMsg, ReceivedMsg, StateMsg};
use shoal_gateway::node::STATE_WAIT_PERIODS;
use shoal_gateway::{GatewayNode, SerialHealth};

use super::serial::{self, LinkDriver, LinkSpec};
use super::{
    load, open, sleep_until, subscribe_abort, subscribe_json, unix_now, until_stopped,
    vehicle_index, Bus, Common, Failure, Inbox, LOCKSTEP_RESEND,
};
use crate::bus::{abort_msg, heard_of, received_items, state_of, tx_msg};
use crate::link::{check_real_modem_key, codec_for};

/// What `--help` says this process is.
pub const ABOUT: &str = "One vehicle's acoustic link layer: medium access, authenticated frames and replay protection (frames dropped for their time are reported on its status as clock trouble) between its agent and the water: channel-sim over Zenoh (`--link sim`), a UWM2000 on a serial port (`--link serial:PATH`) or an emulated one (`--link emu:PATH`). Exit status: 0 at the end of the mission, 2 for bad input, 1 for other failures, 128+N on signal N.";

#[derive(Args, Debug, Clone)]
pub struct GatewayArgs {
    #[command(flatten)]
    pub common: Common,
    /// The vehicle whose gateway this is.
    #[arg(long, value_name = "ID")]
    pub vehicle: String,
    /// The link: `sim` (to channel-sim over Zenoh), `serial:PATH[,BAUD]` (a UWM2000 on
    /// a serial port, 9600 8N1 by default, real time only: --warp 1), or
    /// `emu:PATH[,BAUD]` (a serial port to uwm2000-emu, which follows the mission clock).
    #[arg(long, value_name = "LINK", default_value = "sim")]
    pub link: String,
    /// Log every serial byte, timestamped in mission seconds, in hex, both directions.
    #[arg(long, value_name = "FILE")]
    pub serial_log: Option<std::path::PathBuf>,
    /// The fleet key file (hex); overrides the mission's link.key_file.
    #[arg(long, value_name = "FILE")]
    pub key: Option<std::path::PathBuf>,
}

pub fn interface(id: &str) -> String {
    format!(
        "gateway {id}\n\
         subscribes:\n  {}  {{tick, items: [state]}}: the agent's state to broadcast\n  {}  {{tick, items: [frame]}}: frames from the simulated water (hex bytes)\n  \
         {}  the vehicle's navigation (only to find the tick when it joins a --lockstep run late)\n  \
         {}  any put: abort the mission (its agent takes safety.on_end; its modem sends an abort frame at its next transmit opportunity)\n\
         publishes:\n  {}  {{tick, items: [frame]}}: frames for the simulated water when medium access allows\n  \
         {}  {{tick, items: [state], abort}}: accepted states, and the abort once taken, to the agent\n  {}  {{tick, items: [event]}}: rx or drop, with its reason, per frame heard; sent per frame it hands to its link; abort when it takes one\n  \
         {}  {{t_s, link, frames_in, frames_out, drops, last_error, clock}} every mission second\n",
        topics::state(id),
        topics::acoustic_rx(id),
        topics::nav(id),
        topics::abort(id),
        topics::acoustic_tx(id),
        topics::received(id),
        topics::gateway_events(id),
        topics::gateway_status(id),
    )
}

pub fn main(args: GatewayArgs) -> i32 {
    let iface = args.common.interface.then(|| interface(&args.vehicle));
    super::process_main("gateway", iface, run(args))
}

/// Where frames go and come from.
enum Water {
    /// channel-sim, over Zenoh: frames heard arrive per tick.
    Sim(Inbox<Vec<AcousticMsg>>),
    /// A serial modem's driver thread.
    Serial(LinkDriver),
}

async fn run(args: GatewayArgs) -> Result<(), Failure> {
    let (lm, clock) = load(&args.common)?;
    let spec = LinkSpec::parse(&args.link).map_err(Failure::BadInput)?;
    let lockstep = args.common.lockstep;
    if let Some(log) = &args.serial_log {
        if spec == LinkSpec::Sim {
            return Err(Failure::BadInput(
                "--serial-log: only with a serial link (serial:PATH or emu:PATH)".into(),
            ));
        }
        std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
            .map_err(|e| Failure::BadInput(format!("--serial-log: {}: {e}", log.display())))?;
    }
    if lockstep && spec != LinkSpec::Sim {
        return Err(Failure::BadInput(format!(
            "--link {}: --lockstep needs --link sim (a modem keeps its own time)",
            args.link
        )));
    }
    if let LinkSpec::Serial {
        emulated: false, ..
    } = spec
    {
        if args.common.warp != 1.0 {
            return Err(Failure::BadInput(format!(
                "--warp {}: a real modem works in real time; --link serial needs --warp 1 (use --link emu:PATH for uwm2000-emu)",
                args.common.warp
            )));
        }
        // On the water anyone in range can transmit: refuse a key that protects nothing.
        check_real_modem_key(&lm, args.key.as_deref()).map_err(Failure::BadInput)?;
    }
    let m = &lm.mission;
    let me = vehicle_index(m, &lm.path, &args.vehicle)?;
    let id = args.vehicle.clone();
    // The run's epoch keys the frames' tags; a lockstep run has no wall-clock epoch
    // and keys them as `shoal sim` does.
    let epoch_s = if lockstep {
        0
    } else {
        clock.epoch_unix_s.floor() as u64
    };
    let (codec, warning) =
        codec_for(&lm, args.key.as_deref(), epoch_s).map_err(Failure::BadInput)?;
    if let Some(w) = warning {
        tracing::warn!("{w}");
    }
    let bus = Bus {
        session: open(&args.common).await?,
        lockstep,
    };
    let cp = m.sim.control_period_s;

    // The agent's state, by tick.
    let (st_tx, mut states) = Inbox::<Option<SharedState>>::new(1);
    let mm = m.clone();
    subscribe_json(
        &bus.session,
        &topics::state(&id),
        move |_, b: Batch<StateMsg>| {
            let s = b.items.first().and_then(|s| state_of(&mm, s));
            let _ = st_tx.send((b.tick, 0, s));
        },
    )
    .await?;
    // The vehicle's navigation, only for the tick a late joiner starts at.
    let (nav_tx, mut navs) = Inbox::<()>::new(1);
    if lockstep {
        subscribe_json(&bus.session, &topics::nav(&id), move |_, n: NavMsg| {
            // Once joined the inbox is gone and the send fails: none is kept.
            let _ = nav_tx.send((tick_of(n.t_s, cp), 0, ()));
        })
        .await?;
    }
    // Abort requests (a put on its abort key), taken at the next tick before it transmits.
    let (abort_tx, mut abort_rx) = tokio::sync::mpsc::unbounded_channel();
    subscribe_abort(&bus.session, &id, move |msg| {
        let _ = abort_tx.send(msg);
    })
    .await?;
    let mut node = GatewayNode::new(m, me, codec);
    let (mut water, serial_state) = match &spec {
        LinkSpec::Sim => {
            let (tx, inbox) = Inbox::<Vec<AcousticMsg>>::new(1);
            subscribe_json(
                &bus.session,
                &topics::acoustic_rx(&id),
                move |_, b: Batch<AcousticMsg>| {
                    let _ = tx.send((b.tick, 0, b.items));
                },
            )
            .await?;
            (Water::Sim(inbox), None)
        }
        LinkSpec::Serial {
            path,
            baud,
            emulated,
        } => {
            let (d, st) = serial::spawn(
                path.clone(),
                *baud,
                *emulated,
                clock,
                args.serial_log.clone(),
            )
            .map_err(|e| anyhow!("starting the serial link: {e}"))?;
            node = node.on_serial(m, *baud);
            (Water::Serial(d), Some(st))
        }
    };

    let ticks = m.control_ticks();
    let status_every = topics::status_every(cp);
    let mut crash_at: Option<u64> = std::env::var(CRASH_AFTER_TICK).ok().and_then(|v| {
        let (who, k) = v.split_once(':')?;
        // Past tick 0: a restart that joins at tick 0 could not tell it already fired.
        (who == id)
            .then(|| k.parse().ok())
            .flatten()
            .filter(|&k| k > 0)
    });
    let (mut frames_in, mut frames_out) = (0u64, 0u64);
    let mut k = if lockstep {
        0
    } else {
        (clock.mission_time(unix_now()) / cp).ceil().max(0.0) as u64
    };
    let who = format!("gateway {id}");
    let body = async {
        tracing::info!(
            "gateway {id}: link {}, started at mission time {:.1} s{}",
            args.link,
            m.tick_time(k),
            if lockstep { " (lockstep)" } else { "" }
        );
        let one = [true];
        let mut newest_state: Option<SharedState> = None;
        // The outputs of the tick in progress, published again while an input is late.
        let mut last_tx: Option<Batch<AcousticMsg>> = None;
        let mut last_rx: Option<TickOut> = None;
        if lockstep {
            // Join at the tick the world is at (0 at the start; later when restarted): the
            // world publishes its navigation at the start of each tick, and again while it
            // waits.
            k = loop {
                if let Some(j) = navs.latest() {
                    break j;
                }
                tokio::time::sleep(Duration::from_millis(5)).await;
            };
            if k > 0 {
                tracing::info!("gateway {id}: joining the lockstep run at tick {k}");
                // The drill is for the gateway that started the run only.
                crash_at = None;
            }
            drop(navs);
        }
        while k < ticks {
            // Real time: every tick up to now runs in order (quickly after a late wake-up),
            // so medium access skips no slot. Lockstep: one tick at a time.
            let upto = if lockstep {
                k
            } else {
                sleep_until(&clock, m.tick_time(k)).await;
                ((clock.mission_time(unix_now()) / cp).floor() as u64).min(ticks - 1)
            };
            while k <= upto {
                let t = m.tick_time(k);
                // Phase 3 in: the agent's state of this tick, when a state frame goes out.
                let state = if lockstep {
                    if node.wants_state(k) {
                        let got = states.wait(k, &one, LOCKSTEP_RESEND).await;
                        match got {
                            Some(mut v) => v[0].take().flatten(),
                            None => {
                                resend(&bus, &id, &last_tx, &last_rx).await;
                                continue;
                            }
                        }
                    } else {
                        None
                    }
                } else {
                    let deadline = tokio::time::Instant::now()
                        + Duration::from_secs_f64(cp * STATE_WAIT_PERIODS / clock.warp);
                    loop {
                        for (_, _, s) in states.take_upto(k) {
                            newest_state = s.or(newest_state);
                        }
                        let fresh = newest_state.is_some_and(|s| s.t_fix_s >= t - 1e-9);
                        // At a live slot, give the agent a moment to publish this tick's
                        // state, so its time of fix is the slot's scheduled time.
                        if fresh
                            || k < upto
                            || !node.wants_state(k)
                            || !states.arrival(deadline).await
                        {
                            break;
                        }
                    }
                    newest_state
                };
                // Phase 3: an abort asked for on its key, then transmit.
                while let Ok(req) = abort_rx.try_recv() {
                    let reason = req.reason.as_deref().unwrap_or("none given");
                    if node.request_abort(t, AbortCause::Local) {
                        tracing::warn!(
                            "gateway {id}: abort requested on {} (reason: {reason}) at {t:.1} s; sending it at the next transmit opportunity",
                            topics::abort(&id)
                        );
                    } else {
                        tracing::info!("gateway {id}: abort requested again (reason: {reason}); already aborted");
                    }
                }
                let tx: Vec<AcousticMsg> = node
                    .transmit(k, t, state)
                    .map(|f| tx_msg(m, me, t, &f))
                    .into_iter()
                    .collect();
                frames_out += tx.len() as u64;
                match &water {
                    Water::Sim(_) => {
                        let b = Batch::new(k, tx);
                        if lockstep || !b.items.is_empty() {
                            bus.put(&topics::acoustic_tx(&id), &b).await;
                        }
                        last_tx = Some(b);
                    }
                    Water::Serial(d) => {
                        for f in tx {
                            let _ = d.outgoing.send(f);
                        }
                    }
                }
                // Phase 5 in: the frames heard by this tick.
                let heard: Vec<AcousticMsg> = match &mut water {
                    Water::Sim(inbox) if lockstep => loop {
                        let got = inbox.wait(k, &one, LOCKSTEP_RESEND).await;
                        match got {
                            Some(mut v) => break v[0].take().expect("complete"),
                            None => resend(&bus, &id, &last_tx, &last_rx).await,
                        }
                    },
                    Water::Sim(inbox) => inbox
                        .take_upto(k)
                        .into_iter()
                        .flat_map(|(_, _, v)| v)
                        .collect(),
                    Water::Serial(d) => std::iter::from_fn(|| d.incoming.try_recv().ok()).collect(),
                };
                frames_in += heard.len() as u64;
                // Phase 5: accept.
                let out = node.hear(k, t, heard.iter().filter_map(|f| heard_of(m, f)));
                let handled_s = (clock.mission_time(unix_now()) * 1e6).round() / 1e6;
                let events: Vec<serde_json::Value> = out
                    .events
                    .iter()
                    .map(|e| {
                        let mut v = event_json(m, e);
                        let report = matches!(e.kind, LinkEventKind::ClockSkew { .. });
                        if report {
                            // Once per episode: the clocks look apart.
                            let hint = node.clock_status(t).hint.unwrap_or_default();
                            tracing::warn!(
                                "gateway {id}: frames from {} dropped for their time: {hint}",
                                m.vehicles[e.src as usize].id
                            );
                        } else if !lockstep
                            && matches!(e.kind, LinkEventKind::Rx | LinkEventKind::Drop(_))
                        {
                            // When the gateway handled a frame it heard, for the
                            // link-overhead figures.
                            v["handled_s"] = handled_s.into();
                        }
                        v
                    })
                    .collect();
                if let Some(a) = out.abort.filter(|a| a.t_s == t) {
                    if a.cause == AbortCause::Heard {
                        tracing::warn!(
                            "gateway {id}: abort heard (asked for on {}) at {t:.1} s; passing it on at the next transmit opportunity",
                            m.vehicles[a.origin as usize].id
                        );
                    } else if a.cause == AbortCause::Scheduled {
                        tracing::warn!("gateway {id}: scheduled abort (safety.abort) at {t:.1} s");
                    }
                }
                let rx = ReceivedMsg {
                    tick: k,
                    items: received_items(m, &out),
                    abort: out.abort.map(|a| abort_msg(m, &a)),
                };
                let ev = Batch::new(k, events);
                let status = k.is_multiple_of(status_every).then(|| {
                    let serial = serial_state.as_ref().map(|st| {
                        let s = st.lock().unwrap();
                        SerialHealth {
                            up: s.up,
                            last_error: s.last_error.clone(),
                            unsent: s.unsent,
                            garbage: s.garbage,
                        }
                    });
                    node.status(t, frames_in, frames_out, serial.as_ref())
                });
                // `received` last: it releases the tick (the agent steps on it, the
                // world moves on once the agent's setpoint is in, and a gateway
                // restarted after that joins at the next tick), so whatever else of
                // this tick the barrier waits for (the recorder: the events and, once a
                // mission second, the status) is already out, in order on the same
                // session, when it goes. With the status after it, a gateway killed
                // between the two left the recorder waiting for a status that nobody
                // would ever send, and the run stuck one tick behind its restart.
                let out = TickOut { rx, ev, status };
                out.publish(&bus, &id, lockstep, crash_at == Some(k)).await;
                last_rx = Some(out);
                k += 1;
            }
        }
        tracing::info!("gateway {id}: mission over; {frames_out} frames out, {frames_in} in");
        let _ = bus.session.close().await;
        Ok(())
    };
    until_stopped(
        &who,
        &bus.session,
        args.common.exit_with_parent,
        body,
        async {},
    )
    .await
}

/// A fault drill for tests, `ID:TICK`: vehicle ID's gateway aborts right after it has
/// published the outputs of tick TICK (`received` last). `shoal up` hands its environment to the restarted
/// gateway too, which joins at the next tick and so never reaches it again.
pub const CRASH_AFTER_TICK: &str = "SHOAL_GATEWAY_CRASH_AFTER_TICK";

/// What the gateway publishes at the end of a tick (phase 5), kept to be published
/// again while an input of the next is late under --lockstep.
struct TickOut {
    rx: ReceivedMsg,
    ev: Batch<serde_json::Value>,
    /// Once a mission second.
    status: Option<GatewayStatusMsg>,
}

impl TickOut {
    /// The events, the status, then `received`, which releases the tick: see the loop.
    /// Real time publishes only what carries something. With `crash` (the fault drill
    /// of [`CRASH_AFTER_TICK`]) the process aborts the moment `received` is out, so the
    /// drill catches anything of the tick put after it.
    async fn publish(&self, bus: &Bus, id: &str, lockstep: bool, crash: bool) {
        if lockstep || !self.ev.items.is_empty() {
            bus.put(&topics::gateway_events(id), &self.ev).await;
        }
        if let Some(st) = &self.status {
            bus.put(&topics::gateway_status(id), st).await;
        }
        if lockstep || !self.rx.items.is_empty() || self.rx.abort.is_some() {
            bus.put(&topics::received(id), &self.rx).await;
            if crash {
                // Right after `received`: whatever of the tick would be put after it
                // is never sent. The pause lets the puts leave the socket (an abort
                // would drop them) and the world move on to the next tick.
                tracing::warn!(
                    "gateway {id}: {CRASH_AFTER_TICK}={id}:{}: aborting",
                    self.rx.tick
                );
                tokio::time::sleep(Duration::from_millis(300)).await;
                std::process::abort();
            }
        }
    }
}

/// Publishes the outputs of the tick in progress again (under --lockstep, when an input
/// is late: whoever missed them gets them; whoever has them ignores them).
async fn resend(bus: &Bus, id: &str, tx: &Option<Batch<AcousticMsg>>, rx: &Option<TickOut>) {
    if let Some(b) = tx {
        bus.put(&topics::acoustic_tx(id), b).await;
    }
    if let Some(out) = rx {
        out.publish(bus, id, true, false).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_core::Point;
    use shoal_gateway::node::Heard;
    use shoal_gateway::Codec;

    const MISSION: &str = r#"
name = "t"
duration_s = 1000.0
[[vehicle]]
id = "auv1"
role = "leader"
start = { e = 0.0, n = 0.0, heading_deg = 0.0 }
speed_mps = 1.0
waypoints = [[0.0, 100.0]]
[[vehicle]]
id = "auv2"
role = "follower"
leader = "auv1"
start = { e = 0.0, n = 0.0, heading_deg = 0.0 }
offset = { x = -20.0, y = 0.0 }
"#;

    #[test]
    fn the_status_payload_says_what_the_frames_times_say_of_the_clocks() {
        let m = shoal_core::Mission::parse(MISSION).unwrap();
        let mut node = GatewayNode::new(&m, 1, Codec::new(None));
        let json =
            |node: &GatewayNode, t: f64| serde_json::to_value(node.status(t, 0, 0, None)).unwrap();
        let quiet = json(&node, 0.0);
        assert_eq!(
            quiet["clock"],
            serde_json::json!({"suspect": false, "window_s": 100.0, "time_drops": 0,
                               "sources": {}, "hint": null})
        );
        // auv1's states stamped 5 s ahead of this gateway's clock, one per period.
        for p in 1..=4u64 {
            let now = p as f64 * 20.0;
            let s = SharedState {
                src: 0,
                seq: p as u32,
                t_fix_s: now + 5.0,
                pos: Point::new(0.0, 0.0),
                heading: 0.0,
                speed_mps: 1.0,
                frame_angle: 0.0,
                depth_m: 0.0,
                sd_m: 0.0,
            };
            let heard = Heard {
                t_s: now,
                src: Some(0),
                kind: None,
                seq: p as u32,
                bytes: Codec::new(None)
                    .extended(m.extended_frames())
                    .encode_state(&s),
                toa_s: None,
            };
            node.hear(p * 200, now, [heard]);
        }
        let v = json(&node, 80.0);
        let c = &v["clock"];
        assert_eq!(c["suspect"], true, "{v}");
        assert_eq!(c["time_drops"], 4);
        assert_eq!(
            c["sources"]["auv1"],
            serde_json::json!({"suspect": true, "frames": 4, "time_drops": 4,
                               "offset_s": 5.0, "reason": "replay"})
        );
        let hint = c["hint"].as_str().unwrap();
        assert!(
            hint.starts_with("auv1's frames are stamped 5.0 s ahead"),
            "{hint}"
        );
        assert_eq!(v["drops"]["replay"], 4);
    }
}
