//! `shoal sim`'s engine: the whole mission in one process, in lockstep, deterministic
//! for the seed. It composes the agent cores, one gateway node per vehicle (codec,
//! medium access, send queue, replay protection), the channel and the vehicle models;
//! the multi-process runtime drives the same cores over Zenoh.

use shoal_agent::Agent;
use shoal_channel_sim::{Channel, Frame, Vehicle};
use shoal_core::record::{FrameKind, LinkEvent, LinkEventKind, RunLog, Sample};
use shoal_core::state::Nav;
use shoal_core::{Mission, Point};
use shoal_gateway::{Codec, Due, GatewayNode, Inbound};

/// Runs `mission` to its end with frames encoded by `codec`, and returns what it recorded.
///
/// Each control tick `k` (time `t = k * control_period_s`):
/// 1. every vehicle's navigation at `t` is read;
/// 2. each gateway whose medium access allows it transmits: a state (the agent's
///    broadcast, time of fix `t`, through the send queue and the codec) or a poll request;
/// 3. receptions that have ended by `t` are decided by the channel; each surviving frame
///    goes through its receiver's gateway (CRC, tag, replay) and, if accepted, to its agent;
/// 4. every agent steps and its setpoint goes to its vehicle's autopilot;
/// 5. the tick is recorded, and the dynamics advance to the next tick.
///
/// The mission covers `[0, duration_s)`: ticks `0..N` with `N = duration_s /
/// control_period_s`, so a 420 s mission broadcasting every 20 s sends 21 states and its
/// last sample is at 419.9 s.
pub fn run(mission: &Mission, codec: &Codec) -> RunLog {
    let n = mission.vehicles.len();
    let mut agents: Vec<Agent> = (0..n).map(|i| Agent::new(mission, i)).collect();
    let mut nodes: Vec<GatewayNode> = (0..n)
        .map(|i| GatewayNode::new(mission, i, codec.clone()))
        .collect();
    let mut vehicles: Vec<Vehicle> = mission
        .vehicles
        .iter()
        .map(|v| Vehicle::new(&v.model, &v.start, mission.sim.dt_s))
        .collect();
    let mut channel = Channel::new(mission);
    let steps = mission.steps_per_control();
    let ticks = mission.control_ticks();
    let current = mission.sim.current;

    let mut log = RunLog::new(n);
    log.samples.reserve(ticks as usize * n);
    let mut navs: Vec<Nav> = Vec::with_capacity(n);
    let mut positions: Vec<Point> = Vec::with_capacity(n);
    let mut arrived = Vec::new();

    for k in 0..ticks {
        let t = mission.tick_time(k);
        navs.clear();
        navs.extend(vehicles.iter().map(|v| v.nav(t)));
        positions.clear();
        positions.extend(navs.iter().map(|nv| nv.pos));

        for i in 0..n {
            let Some(due) = nodes[i].due(k, t) else {
                continue;
            };
            let (kind, dst, slot, seq, bytes) = match due {
                Due::State { slot } => {
                    if let Some(s) = agents[i].broadcast(t, &navs[i]) {
                        nodes[i].queue.offer(s);
                    }
                    let Some((s, bytes)) = nodes[i].state_frame(t) else {
                        continue;
                    };
                    (FrameKind::State, None, slot, s.seq, bytes)
                }
                Due::Request { target, slot } => {
                    let (seq, bytes) = nodes[i].request_frame(target, t);
                    (FrameKind::Request, Some(target), slot, seq, bytes)
                }
            };
            let frame = Frame {
                src: i as u16,
                dst,
                kind,
                seq,
                t_send_s: t,
                slot,
                bytes,
            };
            channel.transmit(frame, &positions, &mut log.events);
        }

        arrived.clear();
        channel.deliver_until(t, &mut arrived, &mut log.events);
        for d in &arrived {
            let dst = d.dst as usize;
            let result = nodes[dst].on_frame(k, t, &d.frame.bytes);
            let kind = match result {
                Ok(Inbound::State(s)) => {
                    agents[dst].receive(s);
                    LinkEventKind::Rx
                }
                Ok(Inbound::Request { .. }) => LinkEventKind::Rx,
                Err(reason) => LinkEventKind::Drop(reason),
            };
            log.events.push(LinkEvent {
                t_s: d.t_arrive_s,
                src: d.frame.src,
                dst: d.dst,
                seq: d.frame.seq,
                bytes: d.frame.bytes.len() as u32,
                frame: d.frame.kind,
                kind,
            });
        }

        for (i, agent) in agents.iter_mut().enumerate() {
            let out = agent.step(t, &navs[i]);
            vehicles[i].command(out.setpoint.heading, out.setpoint.speed_mps);
        }
        for (i, nv) in navs.iter().enumerate() {
            log.samples.push(Sample {
                pos: nv.pos,
                heading: nv.heading,
                speed_mps: nv.speed_mps,
                estimate_age_s: agents[i].estimate_age(t),
            });
        }
        for _ in 0..steps {
            for v in vehicles.iter_mut() {
                v.step(current);
            }
        }
    }
    channel.finish(mission.duration_s, &mut log.events);
    // Receptions are logged when decided (at their end), after the same tick's
    // transmissions: order the log by time, keeping same-time events as they came.
    log.events.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    log
}
