//! `shoal sim`: the whole mission in one process, deterministic for the seed. It is
//! wiring only: the world, one gateway node and one agent per vehicle, stepped through
//! the phases of `core::bus` over an in-memory bus that carries the same messages, with
//! the same conversions, as the runtime's Zenoh keys; the recorder is the runtime's.

use shoal_agent::{Agent, HeardRange};
use shoal_channel_sim::{Delivery, World};
use shoal_core::analysis::Analysis;
use shoal_core::mission::Role;
use shoal_core::record::{LinkEvent, RunLog, Sample};
use shoal_core::recorder::{Recorder, Report};
use shoal_core::state::{Nav, SharedState};
use shoal_core::topics::{NavMsg, SetpointMsg};
use shoal_core::Mission;
use shoal_gateway::{Codec, GatewayNode};

use crate::bus::{frame_of, heard_of, range_msgs, rx_msg, state_msg, state_of, tx_msg};

/// Runs `mission` to its end with frames encoded by `codec`, and returns what it
/// recorded. The mission covers `[0, duration_s)`: ticks `0..N` with
/// `N = duration_s / control_period_s`, so a 420 s mission broadcasting every 20 s sends
/// 21 states and its last sample is at 419.9 s.
pub fn run(mission: &Mission, codec: &Codec) -> RunLog {
    let mut samples = Vec::with_capacity(mission.control_ticks() as usize * mission.vehicles.len());
    let events = run_with(mission, codec, |row| samples.extend_from_slice(row));
    RunLog {
        vehicles: mission.vehicles.len(),
        samples,
        events,
    }
}

/// Runs `mission` through `analysis` (which writes the trace as it goes when it has
/// one) and returns the report: the whole run is never in memory.
pub fn analyse(
    mission: &Mission,
    codec: &Codec,
    analysis: Analysis,
) -> std::io::Result<shoal_core::record::Report> {
    analyse_keeping(mission, codec, analysis, &mut Vec::new())
}

/// [`analyse`], keeping the run's frame events (in their canonical order) in `events`.
pub fn analyse_keeping(
    mission: &Mission,
    codec: &Codec,
    mut analysis: Analysis,
    events: &mut Vec<LinkEvent>,
) -> std::io::Result<shoal_core::record::Report> {
    let mut failed = None;
    *events = run_with(mission, codec, |row| {
        if failed.is_none() {
            failed = analysis.push(row).err();
        }
    });
    match failed {
        Some(e) => Err(e),
        None => analysis.finish(events),
    }
}

/// Runs `mission` to its end, handing each tick's samples (one per vehicle) to `tick`
/// as the tick completes, and returns the frame events in their canonical order.
pub fn run_with(
    mission: &Mission,
    codec: &Codec,
    mut tick: impl FnMut(&[Sample]),
) -> Vec<LinkEvent> {
    let m = mission;
    let n = m.vehicles.len();
    let mut agents: Vec<Agent> = (0..n).map(|i| Agent::new(m, i)).collect();
    let mut nodes: Vec<GatewayNode> = (0..n)
        .map(|i| GatewayNode::new(m, i, codec.clone()))
        .collect();
    let follower: Vec<bool> = m
        .vehicles
        .iter()
        .map(|v| matches!(v.role, Role::Follower(_)))
        .collect();
    let mut world = World::new(m);
    let mut rec = Recorder::new(m);
    let mut events = Vec::new();
    let mut navs: Vec<Nav> = Vec::with_capacity(n);
    let mut seen: Vec<Nav> = Vec::with_capacity(n);
    let mut arrived: Vec<Delivery> = Vec::new();
    let mut accepted: Vec<Vec<SharedState>> = vec![Vec::new(); n];
    let mut setpoints = vec![None; n];
    let ttl = m.safety.setpoint_ttl_s;
    // What each gateway handed to the water and heard from it, for its status.
    let (mut frames_out, mut frames_in) = (vec![0u64; n], vec![0u64; n]);
    let status_every = shoal_core::topics::status_every(m.sim.control_period_s);

    for k in 0..m.control_ticks() {
        let t = m.tick_time(k);
        // 1 nav: what each agent and the recorder read from `nav`.
        world.nav(t, &mut navs);
        seen.clear();
        for (i, nv) in navs.iter().enumerate() {
            // Its truth first (a vehicle whose navigation is not perfect), as the world
            // process puts it (but for the latitude and longitude, which the recorder
            // does not read).
            if let Some(truth) = world.truth(i) {
                rec.truth(i, &NavMsg::from(truth));
            }
            let msg = world.nav_msg(i, nv);
            rec.nav(i, &msg);
            seen.push(msg.to_nav());
        }
        // 2 broadcast and 3 transmit. An agent's broadcast changes nothing, so it is
        // asked for only when its gateway will send it.
        for i in 0..n {
            let state = nodes[i]
                .wants_state(k)
                .then(|| agents[i].broadcast(k, t, &seen[i]))
                .flatten()
                .and_then(|s| state_of(m, &state_msg(m, &s)));
            if let Some(tx) = nodes[i].transmit(k, t, state) {
                frames_out[i] += 1;
                if let Some(f) = frame_of(m, i, &tx_msg(m, i, t, &tx)) {
                    world.transmit(f);
                }
            }
        }
        // 4 deliver and 5 accept.
        world.deliver(t, &mut arrived, &mut events);
        for (i, node) in nodes.iter_mut().enumerate() {
            let mine = arrived.iter().filter(|d| d.dst as usize == i);
            frames_in[i] += mine.clone().count() as u64;
            let heard = mine.filter_map(|d| heard_of(m, &rx_msg(m, d)));
            let out = node.hear(k, t, heard);
            events.extend(out.events);
            // The abort the gateway took, if any: its agent takes `on_end` at this step.
            if out.abort.is_some() {
                agents[i].abort();
            }
            for r in &out.ranges {
                agents[i].ranged(HeardRange {
                    src: r.src,
                    seq: r.seq,
                    slant_m: r.slant_m,
                    sd_m: r.sd_m,
                });
            }
            accepted[i].clear();
            accepted[i].extend(
                out.accepted
                    .iter()
                    .filter_map(|s| state_of(m, &state_msg(m, s))),
            );
            // Its status once a mission second, as the gateway process puts it.
            if k.is_multiple_of(status_every) {
                rec.gateway_status(i, &node.status(t, frames_in[i], frames_out[i], None));
            }
        }
        // 6 step and 7 set.
        for i in 0..n {
            let out = agents[i].step(t, &seen[i], &accepted[i]);
            if !agents[i].fused_ranges().is_empty() {
                let msgs = range_msgs(m, agents[i].fused_ranges());
                events.extend(shoal_core::record::range_events(m, i, t, &msgs));
            }
            let sp = SetpointMsg::from(&out.setpoint);
            rec.setpoint(i, &sp);
            // A hold without its point holds where its navigation is (the world
            // takes hold points as the frontseat's navigation gives them).
            setpoints[i] = Some(sp.to_setpoint(ttl, navs[i].pos));
            if follower[i] {
                rec.report(
                    i,
                    t,
                    Report {
                        estimate_age_s: out.estimate_age_s,
                        lost: out.lost,
                        nav_stale: out.nav_stale,
                        rejected_states: out.rejected_states,
                        error: out.formation.map(|v| (v.ex, v.ey)),
                        own: out.own,
                    },
                );
            }
        }
        world.set(t, &setpoints);
        rec.drain_complete(m, &mut tick);
    }
    world.finish(&mut events);
    rec.events(events);
    let (log, _) = rec.into_log(m, false);
    debug_assert!(log.samples.is_empty(), "every tick was handed on");
    log.events
}
