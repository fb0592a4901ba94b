//! The `channel-sim` process: the simulated world, a transport around the pure
//! `World` (every simulated vehicle's dynamics and autopilot, driven by its agent's
//! latest setpoint and keeping it when the agent is silent, as a real autopilot does;
//! and the acoustic channel between the gateways). An external vehicle (`external =
//! true`: a real one, or another simulator's, behind its bridge) it moves not: it takes
//! where it is from its bridge's `nav`, and carries its sound from there. Each control tick, on the mission
//! clock or under `--lockstep` once the tick's inputs are in, it publishes every
//! `shoal/<id>/nav`, puts the gateways' frames on the water, delivers what has arrived,
//! publishes every frame event, and applies the setpoints.

use clap::Args;
use shoal_channel_sim::World;
use shoal_core::bus::{tick_of, Batch, RecordedMsg};
use shoal_core::record::event_json;
use shoal_core::state::Setpoint;
use shoal_core::topics::{self, AcousticMsg, NavMsg, SetpointMsg};

use super::{
    key_vehicle, load, open, sleep_until, subscribe_json, unix_now, until_stopped, Bus, Common,
    Failure, Inbox, LOCKSTEP_RESEND,
};
use crate::bus::{frame_of, rx_msg};

/// What `--help` says this process is.
pub const ABOUT: &str = "The simulated world: every vehicle's dynamics and autopilot (but an external vehicle's, which moves itself and reports where it is on its nav), and the acoustic channel between the gateways. Exit status: 0 at the end of the mission, 2 for bad input, 1 for other failures, 128+N on signal N.";

#[derive(Args, Debug, Clone)]
pub struct ChannelSimArgs {
    #[command(flatten)]
    pub common: Common,
}

pub fn interface() -> String {
    format!(
        "channel-sim\n\
         subscribes:\n  shoal/*/setpoint  {{t_s, heading_deg, speed_mps}}: each vehicle's autopilot command\n  \
         shoal/*/acoustic/tx  {{tick, items: [frame]}}: frames the gateways put on the water\n  \
         {}  {{tick}}: how far the recorder has recorded (--lockstep only)\n  \
         shoal/<id>/nav  {{t_s, e_m, n_m, ...}} of each external vehicle (`external = true`): where its bridge says it is, where its sound leaves from and arrives\n\
         publishes (every control period):\n  shoal/<id>/truth  {{t_s, e_m, n_m, heading_deg, speed_mps}}: where a vehicle whose navigation is not perfect truly is, before its nav (for the recorder only)\n  \
         shoal/<id>/nav  {{t_s, e_m, n_m, heading_deg, speed_mps[, sd_m]}} for every vehicle but the external ones: what its navigation reports, and the uncertainty it states (sd_m, unless perfect)\n  \
         shoal/<id>/acoustic/rx  {{tick, items: [frame]}}: frames delivered to each gateway after the channel's delay\n  \
         {}  {{tick, items: [event]}}: every frame event of the water (tx, and drops with their reason)\n",
        topics::RECORDED,
        topics::CHANNEL_EVENTS
    )
}

pub fn main(args: ChannelSimArgs) -> i32 {
    let iface = args.common.interface.then(interface);
    super::process_main("channel-sim", iface, run(args))
}

/// What the world published at the tick in progress, published again while an input is
/// late under --lockstep (whoever missed it gets it; whoever has it ignores it).
#[derive(Default)]
struct Outputs {
    /// Each vehicle's truth (those whose navigation is not perfect), then its `nav`.
    truth: Vec<(String, NavMsg)>,
    nav: Vec<(String, NavMsg)>,
    rx: Vec<(String, Batch<AcousticMsg>)>,
    events: Option<Batch<serde_json::Value>>,
}

impl Outputs {
    async fn publish(&self, bus: &Bus) {
        for (key, msg) in &self.truth {
            bus.put(key, msg).await;
        }
        for (key, msg) in &self.nav {
            bus.put(key, msg).await;
        }
        for (key, b) in &self.rx {
            bus.put(key, b).await;
        }
        if let Some(e) = &self.events {
            bus.put(topics::CHANNEL_EVENTS, e).await;
        }
    }
}

async fn run(args: ChannelSimArgs) -> Result<(), Failure> {
    let (lm, clock) = load(&args.common)?;
    let m = &lm.mission;
    let lockstep = args.common.lockstep;
    let n = m.vehicles.len();
    let external = m.external_ids();
    if lockstep && !external.is_empty() {
        return Err(Failure::BadInput(format!(
            "--lockstep: {}: {} external (vehicle.{}.external): an external vehicle keeps its own time, so the world runs on the clock",
            lm.path.display(),
            external.join(", "),
            external[0]
        )));
    }
    let bus = Bus {
        session: open(&args.common).await?,
        lockstep,
    };
    let cp = m.sim.control_period_s;

    let (sp_tx, mut setpoints) = Inbox::<SetpointMsg>::new(n);
    let mm = m.clone();
    subscribe_json(
        &bus.session,
        topics::ALL_SETPOINT,
        move |key, msg: SetpointMsg| {
            if let Some(i) = key_vehicle(key).and_then(|id| mm.vehicle_index(id)) {
                let _ = sp_tx.send((tick_of(msg.t_s, cp), i, msg));
            }
        },
    )
    .await?;
    let (tx_tx, mut frames) = Inbox::<Vec<AcousticMsg>>::new(n);
    let mm = m.clone();
    subscribe_json(
        &bus.session,
        topics::ALL_ACOUSTIC_TX,
        move |key, b: Batch<AcousticMsg>| {
            if let Some(i) = key_vehicle(key).and_then(|id| mm.vehicle_index(id)) {
                let _ = tx_tx.send((b.tick, i, b.items));
            }
        },
    )
    .await?;
    // Each external vehicle's newest nav, from its bridge: where the world takes it to be.
    let placed = std::sync::Arc::new(std::sync::Mutex::new(vec![None::<NavMsg>; n]));
    for (i, v) in m.vehicles.iter().enumerate().filter(|(_, v)| v.external) {
        let placed = placed.clone();
        subscribe_json(&bus.session, &topics::nav(&v.id), move |_, msg: NavMsg| {
            if msg.t_s.is_finite() && msg.e_m.is_finite() && msg.n_m.is_finite() {
                placed.lock().unwrap()[i] = Some(msg);
            }
        })
        .await?;
    }
    // Under --lockstep the recorder is part of the barrier: the world runs at most two
    // ticks ahead of what it has recorded.
    let (rec_tx, mut recorded) = tokio::sync::watch::channel(-1i64);
    if lockstep {
        subscribe_json(
            &bus.session,
            topics::RECORDED,
            move |_, msg: RecordedMsg| {
                rec_tx.send_if_modified(|v| {
                    let newer = msg.tick as i64 > *v;
                    *v = (*v).max(msg.tick as i64);
                    newer
                });
            },
        )
        .await?;
    }

    let mut world = World::new(m);
    let mut placed_yet = vec![false; n];
    let mut stale = vec![false; n];
    // The vehicles the world moves, whose nav it publishes (not the external ones).
    let simulated: Vec<usize> = (0..n).filter(|&i| !world.is_external(i)).collect();
    let ticks = m.control_ticks();
    let mut events = Vec::new();
    let mut navs = Vec::with_capacity(n);
    let mut arrived = Vec::new();
    // Which vehicles' autopilots are stopped on an expired setpoint (logged as it changes).
    let mut expired = vec![false; n];
    let everyone = vec![true; n];
    // The world starts at mission time 0 whenever it is started: it is the reference.
    let mut k = 0u64;
    let who = "channel-sim".to_string();
    let body = async {
        tracing::info!(
            "channel-sim: {n} vehicles, {ticks} ticks{}",
            if lockstep { " (lockstep)" } else { "" }
        );
        while k < ticks {
            let upto = if lockstep {
                // (Whoever the recorder waits for republishes on its own stall.)
                let _ = recorded.wait_for(|&r| r + 2 >= k as i64).await;
                k
            } else {
                sleep_until(&clock, m.tick_time(k)).await;
                // The physics never skips: after a late wake-up it steps every tick up to now.
                ((clock.mission_time(unix_now()) / cp).floor() as u64).min(ticks - 1)
            };
            while k <= upto {
                let t = m.tick_time(k);
                // Phase 1: navigation (an external vehicle's is its bridge's newest).
                // (Nothing to place, and no lock to take, in a world of its own vehicles.)
                if !external.is_empty() {
                    for (i, msg) in placed.lock().unwrap().iter().enumerate() {
                        if let Some(msg) = msg {
                            // A bridge that falls silent leaves its vehicle where it last
                            // said: the log says so, once per silence.
                            let old = t - msg.t_s > m.safety.setpoint_ttl_s;
                            if old != stale[i] {
                                stale[i] = old;
                                let id = &m.vehicles[i].id;
                                if old {
                                    tracing::warn!("channel-sim: external {id}'s nav is {:.1} s old at {t:.1} s: the water carries its sound from where it last said", t - msg.t_s);
                                } else {
                                    tracing::info!(
                                        "channel-sim: external {id} reports itself again at {t:.1} s"
                                    );
                                }
                            }
                            if !placed_yet[i] {
                                placed_yet[i] = true;
                                tracing::info!("channel-sim: external {} reports itself at ({:.1}, {:.1}) m at {t:.1} s: the water carries its sound from where its nav says", m.vehicles[i].id, msg.e_m, msg.n_m);
                            }
                            world.place(i, msg.to_nav());
                        }
                    }
                }
                world.nav(t, &mut navs);
                let mut out = Outputs {
                    truth: m
                        .vehicles
                        .iter()
                        .enumerate()
                        .filter_map(|(i, v)| {
                            let truth = world.truth(i)?;
                            Some((topics::truth(&v.id), world.truth_msg(truth)))
                        })
                        .collect(),
                    // An external vehicle's nav is its bridge's, not the world's.
                    nav: navs
                        .iter()
                        .zip(&m.vehicles)
                        .enumerate()
                        .filter(|(i, _)| !world.is_external(*i))
                        .map(|(i, (nv, v))| (topics::nav(&v.id), world.nav_msg(i, nv)))
                        .collect(),
                    ..Default::default()
                };
                // The truth first: the recorder has it when the navigation comes.
                for (key, msg) in &out.truth {
                    bus.put(key, msg).await;
                }
                for (&i, (key, msg)) in simulated.iter().zip(&out.nav) {
                    if msg.setpoint_expired != expired[i] {
                        expired[i] = msg.setpoint_expired;
                        let id = &m.vehicles[i].id;
                        if msg.setpoint_expired {
                            tracing::warn!("channel-sim: {id}'s track setpoint expired at {t:.1} s: its autopilot stops it");
                        } else {
                            tracing::info!("channel-sim: {id} has a setpoint again at {t:.1} s");
                        }
                    }
                    bus.put(key, msg).await;
                }
                // Phase 3 in: every gateway's frames of this tick, in mission order (real
                // time: what has come; the world puts each on the water at its stamp).
                let offered: Vec<(usize, AcousticMsg)> = if lockstep {
                    let got = loop {
                        let got = frames.wait(k, &everyone, LOCKSTEP_RESEND).await;
                        match got {
                            Some(v) => break v,
                            None => out.publish(&bus).await,
                        }
                    };
                    got.into_iter()
                        .enumerate()
                        .flat_map(|(i, v)| v.into_iter().flatten().map(move |f| (i, f)))
                        .collect()
                } else {
                    frames
                        .take_upto(k)
                        .into_iter()
                        .flat_map(|(_, i, v)| v.into_iter().map(move |f| (i, f)))
                        .collect()
                };
                for (i, f) in offered {
                    if let Some(frame) = frame_of(m, i, &f) {
                        world.transmit(frame);
                    }
                }
                // Phase 4: deliver.
                world.deliver(t, &mut arrived, &mut events);
                for (i, v) in m.vehicles.iter().enumerate() {
                    let items: Vec<AcousticMsg> = arrived
                        .iter()
                        .filter(|d| d.dst as usize == i)
                        .map(|d| rx_msg(m, d))
                        .collect();
                    if lockstep || !items.is_empty() {
                        let key = topics::acoustic_rx(&v.id);
                        let b = Batch::new(k, items);
                        bus.put(&key, &b).await;
                        out.rx.push((key, b));
                    }
                }
                if lockstep || !events.is_empty() {
                    let b = Batch::new(k, events.iter().map(|e| event_json(m, e)).collect());
                    bus.put(topics::CHANNEL_EVENTS, &b).await;
                    out.events = Some(b);
                }
                events.clear();
                // Phase 7 in: every agent's setpoint of this tick (real time: the newest
                // each has sent since; none from a silent agent, whose vehicle's
                // autopilot keeps its last setpoint until that expires).
                let ttl = m.safety.setpoint_ttl_s;
                let mut new_sp: Vec<Option<Setpoint>> = vec![None; n];
                if lockstep {
                    let got = loop {
                        let got = setpoints.wait(k, &everyone, LOCKSTEP_RESEND).await;
                        match got {
                            Some(v) => break v,
                            None => out.publish(&bus).await,
                        }
                    };
                    for (i, s) in got.into_iter().enumerate() {
                        new_sp[i] = s.map(|s| s.to_setpoint(ttl, navs[i].pos));
                    }
                } else {
                    for (_, i, s) in setpoints.take_upto(k) {
                        new_sp[i] = Some(s.to_setpoint(ttl, navs[i].pos));
                    }
                }
                // Phase 7: the dynamics to the next tick.
                world.set(t, &new_sp);
                k += 1;
            }
        }
        world.finish(&mut events);
        let b = Batch::new(ticks, events.iter().map(|e| event_json(m, e)).collect());
        bus.put(topics::CHANNEL_EVENTS, &b).await;
        tracing::info!("channel-sim: mission over");
        // Give the last messages time to leave before the session closes.
        tokio::time::sleep(std::time::Duration::from_millis(200)).await;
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
