//! `shoal sim`'s engine: the whole mission in one process, in lockstep, deterministic
//! for the seed. It composes the agent cores, the channel and the vehicle models; the
//! multi-process runtime drives the same cores over Zenoh.

use shoal_agent::Agent;
use shoal_channel_sim::schedule::Schedule;
use shoal_channel_sim::{Channel, Frame, Vehicle};
use shoal_core::record::{RunLog, Sample};
use shoal_core::state::{Nav, SharedState};
use shoal_core::{Mission, Point};

/// Runs `mission` to its end and returns what it recorded.
///
/// Each control tick `k` (time `t = k * control_period_s`):
/// 1. every vehicle's navigation at `t` is read;
/// 2. vehicles scheduled at `k` broadcast their state (time of fix `t`) into the channel;
/// 3. frames that have arrived by `t` are handed to their agents;
/// 4. every agent steps and its setpoint goes to its vehicle's autopilot;
/// 5. the tick is recorded, and the dynamics advance to the next tick.
///
/// The mission covers `[0, duration_s)`: ticks `0..N` with `N = duration_s /
/// control_period_s`, so a 420 s mission broadcasting every 20 s sends 21 states and its
/// last sample is at 419.9 s.
pub fn run(mission: &Mission) -> RunLog {
    let n = mission.vehicles.len();
    let mut agents: Vec<Agent> = (0..n).map(|i| Agent::new(mission, i)).collect();
    let mut vehicles: Vec<Vehicle> = mission
        .vehicles
        .iter()
        .map(|v| Vehicle::new(&v.model, &v.start, mission.sim.dt_s))
        .collect();
    let mut channel = Channel::new(mission);
    let schedule = Schedule::new(mission);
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
        {
            positions.clear();
            positions.extend(navs.iter().map(|nv| nv.pos));
            for (i, agent) in agents.iter_mut().enumerate() {
                if let Some(slot) = schedule.slot_at(i, k) {
                    let state = agent.broadcast(t, &navs[i]);
                    let frame = Frame {
                        src: i as u16,
                        seq: state.seq,
                        t_send_s: t,
                        slot,
                        bytes: state.to_plain_bytes(),
                    };
                    channel.transmit(frame, &positions, &mut log.events);
                }
            }
            arrived.clear();
            channel.deliver_until(t, &mut arrived, &mut log.events);
            for d in &arrived {
                if let Some(s) = SharedState::from_plain_bytes(&d.frame.bytes) {
                    agents[d.dst as usize].receive(s);
                }
            }
            for (i, agent) in agents.iter_mut().enumerate() {
                let out = agent.step(t, &navs[i]);
                vehicles[i].command(out.setpoint.heading, out.setpoint.speed_mps);
            }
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
    channel.finish(&mut log.events);
    log
}
