//! The `channel-sim` process: the simulated world. Every simulated vehicle's dynamics
//! and autopilot (driven by its agent's latest setpoint, kept when the agent is silent,
//! as a real autopilot keeps it) publishing `shoal/<id>/nav`, and the acoustic channel
//! between the gateways, from the true positions, publishing every frame event.

use std::sync::{Arc, Mutex};

use clap::Args;
use shoal_channel_sim::{Channel, Frame, Vehicle};
use shoal_core::record::{event_json, FrameKind, LinkEvent};
use shoal_core::topics::{self, AcousticMsg, NavMsg, SetpointMsg};
use shoal_core::Point;
use tokio::sync::mpsc;

use super::{key_vehicle, subscribe_json};
use super::{load, open, put_json, sleep_until, stop_signal, unix_now, Common, Failure};

/// What `--help` says this process is.
pub const ABOUT: &str = "The simulated world: every vehicle's dynamics and autopilot, and the acoustic channel between the gateways. Exit status: 0 at the end of the mission, 2 for bad input, 1 for other failures, 128+N on signal N.";

#[derive(Args, Debug, Clone)]
pub struct ChannelSimArgs {
    #[command(flatten)]
    pub common: Common,
}

pub fn interface() -> String {
    format!(
        "channel-sim\n\
         subscribes:\n  shoal/*/setpoint  {{t_s, heading_deg, speed_mps}}: each vehicle's autopilot command\n  \
         shoal/*/acoustic/tx  frames the gateways put on the water\n\
         publishes (every control period):\n  shoal/<id>/nav  {{t_s, e_m, n_m, heading_deg, speed_mps}} for every vehicle\n  \
         shoal/<id>/acoustic/rx  frames delivered to each gateway after the channel's delay\n  \
         {}  every frame event of the water (tx, and drops with their reason), JSON array per tick\n",
        topics::CHANNEL_EVENTS
    )
}

pub fn main(args: ChannelSimArgs) -> i32 {
    let iface = args.common.interface.then(interface);
    super::process_main("channel-sim", iface, run(args))
}

/// Publishes the frame events logged since the last call, as one JSON array.
async fn publish_events(
    session: &zenoh::Session,
    m: &shoal_core::Mission,
    events: &mut Vec<LinkEvent>,
) {
    if events.is_empty() {
        return;
    }
    let batch: Vec<serde_json::Value> = events.iter().map(|e| event_json(m, e)).collect();
    put_json(session, topics::CHANNEL_EVENTS, &batch).await;
    events.clear();
}

async fn run(args: ChannelSimArgs) -> Result<(), Failure> {
    let (lm, clock) = load(&args.common)?;
    let m = &lm.mission;
    let n = m.vehicles.len();
    let ids: Vec<String> = m.vehicles.iter().map(|v| v.id.clone()).collect();
    let session = open(&args.common).await?;

    let setpoints: Arc<Mutex<Vec<Option<SetpointMsg>>>> = Arc::new(Mutex::new(vec![None; n]));
    let sp = setpoints.clone();
    let sp_ids = ids.clone();
    subscribe_json(
        &session,
        "shoal/*/setpoint",
        move |key, msg: SetpointMsg| {
            if let Some(i) = key_vehicle(key).and_then(|id| sp_ids.iter().position(|x| x == id)) {
                sp.lock().unwrap()[i] = Some(msg);
            }
        },
    )
    .await?;
    let (tx_in, mut frames) = mpsc::unbounded_channel::<(usize, AcousticMsg)>();
    let tx_ids = ids.clone();
    subscribe_json(
        &session,
        "shoal/*/acoustic/tx",
        move |key, msg: AcousticMsg| {
            if let Some(i) = key_vehicle(key).and_then(|id| tx_ids.iter().position(|x| x == id)) {
                let _ = tx_in.send((i, msg));
            }
        },
    )
    .await?;

    let mut vehicles: Vec<Vehicle> = m
        .vehicles
        .iter()
        .map(|v| Vehicle::new(&v.model, &v.start, m.sim.dt_s))
        .collect();
    let mut channel = Channel::new(m);
    let cp = m.sim.control_period_s;
    let ticks = m.control_ticks();
    let steps = m.steps_per_control();
    let mut events = Vec::new();
    let mut arrived = Vec::new();
    let mut early: std::collections::VecDeque<(usize, AcousticMsg)> = Default::default();
    let mut positions: Vec<Point> = vec![Point::default(); n];
    // The world starts at mission time 0 whenever it is started: it is the reference.
    let mut k = 0u64;
    let stop = stop_signal(args.common.exit_with_parent);
    tokio::pin!(stop);
    tracing::info!("channel-sim: {n} vehicles, {} ticks", ticks);
    while k < ticks {
        tokio::select! {
            _ = sleep_until(&clock, m.tick_time(k)) => {}
            sig = &mut stop => {
                tracing::info!("channel-sim: stopping on signal {sig}");
                let _ = session.close().await;
                return Err(Failure::Signal(sig));
            }
        }
        // The physics never skips: after a late wake-up it steps every tick up to now.
        let now_k = ((clock.mission_time(unix_now()) / cp).floor() as u64).min(ticks - 1);
        while k <= now_k {
            let t = m.tick_time(k);
            for (i, v) in vehicles.iter().enumerate() {
                let nav = v.nav(t);
                positions[i] = nav.pos;
                put_json(&session, &topics::nav(&ids[i]), &NavMsg::from(&nav)).await;
            }
            // A frame goes on the water at its own stamp: one stamped after this tick
            // waits for its tick (as the gateway's clock may run ahead of this one).
            while let Ok(item) = frames.try_recv() {
                early.push_back(item);
            }
            early
                .make_contiguous()
                .sort_by(|a, b| a.1.t_s.total_cmp(&b.1.t_s));
            while early.front().is_some_and(|(_, f)| f.t_s <= t + 1e-9) {
                let (src, f) = early.pop_front().expect("checked");
                let Ok(bytes) = hex::decode(&f.hex) else {
                    continue;
                };
                let frame = Frame {
                    src: src as u16,
                    dst: f
                        .dst
                        .as_ref()
                        .and_then(|d| ids.iter().position(|x| x == d))
                        .map(|d| d as u16),
                    kind: if f.kind == "request" {
                        FrameKind::Request
                    } else {
                        FrameKind::State
                    },
                    seq: f.seq,
                    t_send_s: f.t_s,
                    slot: f.slot,
                    bytes,
                };
                channel.transmit(frame, &positions, &mut events);
            }
            arrived.clear();
            channel.deliver_until(t, &mut arrived, &mut events);
            for d in &arrived {
                let msg = AcousticMsg {
                    t_s: d.t_arrive_s,
                    src: ids[d.frame.src as usize].clone(),
                    dst: Some(ids[d.dst as usize].clone()),
                    kind: d.frame.kind.name().into(),
                    seq: d.frame.seq,
                    slot: d.frame.slot,
                    hex: hex::encode(&d.frame.bytes),
                };
                put_json(&session, &topics::acoustic_rx(&ids[d.dst as usize]), &msg).await;
            }
            publish_events(&session, m, &mut events).await;
            {
                let sp = setpoints.lock().unwrap();
                for (i, v) in vehicles.iter_mut().enumerate() {
                    if let Some(s) = &sp[i] {
                        v.command(s.heading_deg.to_radians(), s.speed_mps);
                    }
                }
            }
            for _ in 0..steps {
                for v in vehicles.iter_mut() {
                    v.step(m.sim.current);
                }
            }
            k += 1;
        }
    }
    channel.finish(m.duration_s, &mut events);
    publish_events(&session, m, &mut events).await;
    tracing::info!("channel-sim: mission over");
    // Give the last messages time to leave before the session closes.
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    let _ = session.close().await;
    Ok(())
}
