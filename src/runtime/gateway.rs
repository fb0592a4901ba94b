//! The `gateway` process: one vehicle's link layer between its agent and the water.
//! It runs the pure `GatewayNode` (medium access, newest-only queue, codec, replay
//! protection) on every control tick of the mission clock. The link driver is a pair
//! of channels (frames out, frames in): `sim` bridges them to channel-sim over Zenoh;
//! a serial UWM2000 driver plugs into the same pair.

use std::collections::BTreeMap;

use anyhow::anyhow;
use clap::Args;
use shoal_core::record::{event_json, FrameKind, LinkEvent, LinkEventKind};
use shoal_core::state::SharedState;
use shoal_core::topics::{self, AcousticMsg, GatewayStatusMsg, StateMsg};
use shoal_gateway::{Due, GatewayNode, Inbound};
use std::time::Duration;
use tokio::sync::mpsc;

use super::serial::{self, LinkSpec};
use super::subscribe_json;
use super::{
    load, open, put_json, sleep_until, stop_signal, unix_now, vehicle_index, Common, Failure,
};
use crate::link::codec_for;

/// What `--help` says this process is.
pub const ABOUT: &str = "One vehicle's acoustic link layer: medium access, authenticated frames and replay protection between its agent and the water: channel-sim over Zenoh (`--link sim`), a UWM2000 on a serial port (`--link serial:PATH`) or an emulated one (`--link emu:PATH`). Exit status: 0 at the end of the mission, 2 for bad input, 1 for other failures, 128+N on signal N.";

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
         subscribes:\n  {}  the agent's broadcast state (JSON)\n  {}  frames from the simulated water (JSON, hex bytes)\n\
         publishes:\n  {}  frames for the simulated water when medium access allows (JSON, hex bytes)\n  \
         {}  accepted states, to the agent (JSON)\n  {}  one event per frame: rx or drop with its reason (JSON)\n  \
         {}  {{t_s, link, frames_in, frames_out, drops, last_error}} every mission second\n",
        topics::state(id),
        topics::acoustic_rx(id),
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

/// The link driver's boundary: frames to send, and frames received with their time.
pub struct LinkDriver {
    pub outgoing: mpsc::UnboundedSender<AcousticMsg>,
    pub incoming: mpsc::UnboundedReceiver<AcousticMsg>,
}

async fn sim_link(session: &zenoh::Session, id: &str) -> Result<LinkDriver, Failure> {
    let (in_tx, incoming) = mpsc::unbounded_channel();
    subscribe_json(
        session,
        &topics::acoustic_rx(id),
        move |_, m: AcousticMsg| {
            let _ = in_tx.send(m);
        },
    )
    .await?;
    let (outgoing, mut out_rx) = mpsc::unbounded_channel::<AcousticMsg>();
    let s = session.clone();
    let key = topics::acoustic_tx(id);
    tokio::spawn(async move {
        while let Some(m) = out_rx.recv().await {
            put_json(&s, &key, &m).await;
        }
    });
    Ok(LinkDriver { outgoing, incoming })
}

async fn run(args: GatewayArgs) -> Result<(), Failure> {
    let (lm, clock) = load(&args.common)?;
    let spec = LinkSpec::parse(&args.link).map_err(Failure::BadInput)?;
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
    }
    let m = &lm.mission;
    let me = vehicle_index(m, &lm.path, &args.vehicle)?;
    let id = args.vehicle.clone();
    let epoch_s = clock.epoch_unix_s.floor() as u64;
    let (codec, warning) =
        codec_for(&lm, args.key.as_deref(), epoch_s).map_err(Failure::BadInput)?;
    if let Some(w) = warning {
        tracing::warn!("{w}");
    }
    let session = open(&args.common).await?;
    let ids: Vec<String> = m.vehicles.iter().map(|v| v.id.clone()).collect();

    let (state_tx, mut states) = mpsc::unbounded_channel::<SharedState>();
    subscribe_json(&session, &topics::state(&id), move |_, msg: StateMsg| {
        let _ = state_tx.send(msg.to_state(me as u16));
    })
    .await?;
    let (mut link, serial_state) = match &spec {
        LinkSpec::Sim => (sim_link(&session, &id).await?, None),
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
            (d, Some((st, *baud)))
        }
    };
    // What one slot carries on a serial link: its share of the period at the slower of
    // the serial line (8N1) and the acoustic payload rate.
    let slot_capacity = serial_state.as_ref().map(|(_, baud)| {
        let mac = shoal_gateway::Mac::new(m);
        let slots = (0..m.vehicles.len())
            .filter(|&i| mac.offset_ticks(i).is_some())
            .count()
            .max(1);
        let rate = (*baud as f64 / 10.0).min(m.channel.bit_rate_bps / 8.0);
        (m.channel.period_s / slots as f64 * rate) as usize
    });
    let mut oversize = 0u64;

    let mut node = GatewayNode::new(m, me, codec);
    let cp = m.sim.control_period_s;
    let ticks = m.control_ticks();
    let status_every = ((1.0 / cp).round() as u64).max(1);
    let (mut frames_in, mut frames_out) = (0u64, 0u64);
    let mut early_states: Vec<SharedState> = Vec::new();
    let mut early_frames: std::collections::VecDeque<AcousticMsg> = Default::default();
    let mut k = (clock.mission_time(unix_now()) / cp).ceil().max(0.0) as u64;
    let stop = stop_signal(args.common.exit_with_parent);
    tokio::pin!(stop);
    tracing::info!(
        "gateway {id}: link {}, started at mission time {:.1} s",
        args.link,
        m.tick_time(k)
    );
    while k < ticks {
        tokio::select! {
            _ = sleep_until(&clock, m.tick_time(k)) => {}
            sig = &mut stop => {
                tracing::info!("gateway {id}: stopping on signal {sig}");
                let _ = session.close().await;
                return Err(Failure::Signal(sig));
            }
        }
        // Medium access counts whole ticks: after a late wake-up every tick up to now is
        // run in order (quickly), so no slot is skipped.
        let now_k = ((clock.mission_time(unix_now()) / cp).floor() as u64).min(ticks - 1);
        while k <= now_k {
            let t = m.tick_time(k);
            // The agent's states up to this tick (a state stamped later waits for its
            // tick, as in shoal sim, where a tick's broadcast is its time of fix).
            while let Ok(st) = states.try_recv() {
                early_states.push(st);
            }
            // At a live state slot, give the agent a moment to publish this tick's
            // state: its time of fix is then the slot's scheduled time.
            if k == now_k
                && matches!(node.peek_due(k), Some(Due::State { .. }))
                && !early_states.iter().any(|st| st.t_fix_s >= t - 1e-9)
            {
                let wait = Duration::from_secs_f64(cp / clock.warp / 2.0);
                if let Ok(Some(st)) = tokio::time::timeout(wait, states.recv()).await {
                    early_states.push(st);
                }
                while let Ok(st) = states.try_recv() {
                    early_states.push(st);
                }
            }
            early_states.retain(|st| {
                if st.t_fix_s <= t + 1e-9 {
                    node.queue.offer(*st);
                    false
                } else {
                    true
                }
            });
            if let Some(due) = node.due(k, t) {
                let out = match due {
                    Due::State { slot } => node.state_frame(t).map(|(s, b)| AcousticMsg {
                        t_s: t,
                        src: id.clone(),
                        dst: None,
                        kind: "state".into(),
                        seq: s.seq,
                        slot,
                        hex: hex::encode(b),
                    }),
                    Due::Request { target, slot } => {
                        let (seq, b) = node.request_frame(target, t);
                        Some(AcousticMsg {
                            t_s: t,
                            src: id.clone(),
                            dst: Some(ids[target as usize].clone()),
                            kind: "request".into(),
                            seq,
                            slot,
                            hex: hex::encode(b),
                        })
                    }
                };
                let fits = |msg: &AcousticMsg| {
                    slot_capacity.is_none_or(|cap| {
                        shoal_gateway::framer::encoded_len(msg.hex.len() / 2) <= cap
                    })
                };
                match out {
                    Some(msg) if !fits(&msg) => {
                        oversize += 1;
                        tracing::warn!(
                            "gateway {id}: a {}-byte frame does not fit its slot; not sent",
                            msg.hex.len() / 2
                        );
                    }
                    Some(msg) => {
                        frames_out += 1;
                        let _ = link.outgoing.send(msg);
                    }
                    None => tracing::debug!(
                        "gateway {id}: slot at {t:.1} s with no fresh state to send"
                    ),
                }
            }
            // Frames whose reception ends by this tick, in order; later ones wait.
            while let Ok(f) = link.incoming.try_recv() {
                early_frames.push_back(f);
            }
            while early_frames.front().is_some_and(|f| f.t_s <= t + 1e-9) {
                let f = early_frames.pop_front().expect("checked");
                frames_in += 1;
                let Ok(bytes) = hex::decode(&f.hex) else {
                    continue;
                };
                // A serial modem does not say who sent a frame: its clear header does
                // (for the event log only; acting on it waits for the tag check).
                let src = ids
                    .iter()
                    .position(|i| *i == f.src)
                    .map(|i| i as u16)
                    .or_else(|| {
                        shoal_gateway::codec::peek(&bytes)
                            .map(|p| p.1)
                            .filter(|&s| (s as usize) < ids.len())
                    })
                    .unwrap_or(me as u16);
                let result = node.on_frame(k, t, &bytes);
                let kind = match result {
                    Ok(Inbound::State(s)) => {
                        let src_id = &ids[s.src as usize];
                        put_json(&session, &topics::received(&id), &StateMsg::new(&s, src_id))
                            .await;
                        LinkEventKind::Rx
                    }
                    Ok(Inbound::Request { .. }) => LinkEventKind::Rx,
                    Err(r) => {
                        tracing::debug!(
                            "gateway {id}: dropped a frame from {}: {}",
                            f.src,
                            r.name()
                        );
                        LinkEventKind::Drop(r)
                    }
                };
                let ev = LinkEvent {
                    t_s: f.t_s,
                    src,
                    dst: me as u16,
                    seq: f.seq,
                    bytes: bytes.len() as u32,
                    frame: if f.kind == "request" {
                        FrameKind::Request
                    } else {
                        FrameKind::State
                    },
                    kind,
                };
                let mut ev = event_json(m, &ev);
                // When the gateway handled it, for the link-overhead figures.
                ev["handled_s"] = ((clock.mission_time(unix_now()) * 1e6).round() / 1e6).into();
                put_json(&session, &topics::gateway_events(&id), &ev).await;
            }
            if k.is_multiple_of(status_every) {
                let mut drops: BTreeMap<String, u64> = node
                    .receiver()
                    .drops
                    .iter()
                    .map(|(r, n)| (r.name().to_string(), *n))
                    .collect();
                let (up, last_error) = match &serial_state {
                    None => (true, None),
                    Some((st, _)) => {
                        let s = st.lock().unwrap();
                        drops.insert("serial-garbage".into(), s.garbage);
                        drops.insert("unsent".into(), s.unsent);
                        (s.up, s.last_error.clone())
                    }
                };
                if oversize > 0 {
                    drops.insert("oversize".into(), oversize);
                }
                let status = GatewayStatusMsg {
                    t_s: t,
                    link: if up { "up" } else { "down" }.into(),
                    frames_in,
                    frames_out,
                    drops,
                    last_error,
                };
                put_json(&session, &topics::gateway_status(&id), &status).await;
            }
            k += 1;
        }
    }
    tracing::info!("gateway {id}: mission over; {frames_out} frames out, {frames_in} in");
    let _ = session.close().await;
    Ok(())
}
