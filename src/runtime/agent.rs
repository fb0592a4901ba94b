//! The `agent` process: one vehicle's formation controller (the backseat). It reads
//! `shoal/<id>/nav`, steps the pure `Agent` every control period on the mission
//! clock, publishes `setpoint` and `formation`, hands its broadcast state to its
//! gateway on `shoal/<id>/state` and takes accepted states from `shoal/<id>/received`.
//! Started mid-mission (a restart), it resumes from where its vehicle is.

use std::sync::{Arc, Mutex};

use clap::Args;
use shoal_agent::Agent;
use shoal_core::mission::Role;
use shoal_core::state::{Nav, SharedState};
use shoal_core::topics::{self, FormationMsg, NavMsg, SetpointMsg, StateMsg};
use tokio::sync::mpsc;

use super::subscribe_json;
use super::{
    load, open, put_json, sleep_until, stop_signal, unix_now, vehicle_index, Common, Failure,
};

/// What `--help` says this process is.
pub const ABOUT: &str = "One vehicle's formation controller (the backseat): navigation in, heading and speed setpoints out, leader states through its gateway. Exit status: 0 at the end of the mission, 2 for bad input, 1 for other failures, 128+N on signal N.";

#[derive(Args, Debug, Clone)]
pub struct AgentArgs {
    #[command(flatten)]
    pub common: Common,
    /// The vehicle this agent controls (its `id` in the mission).
    #[arg(long, value_name = "ID")]
    pub vehicle: String,
}

pub fn interface(id: &str) -> String {
    format!(
        "agent {id}\n\
         subscribes:\n  {}  nav JSON {{t_s, e_m, n_m, heading_deg, speed_mps}} (vehicle or channel-sim)\n  \
         {}  accepted leader states from its gateway (JSON)\n\
         publishes (every control period):\n  {}  {{t_s, heading_deg, speed_mps}} for the autopilot\n  \
         {}  {{t_s, leader, ex_m, ey_m, estimate_age_s, lost}} (followers)\n  \
         {}  its broadcast state, to its gateway (JSON)\n",
        topics::nav(id),
        topics::received(id),
        topics::setpoint(id),
        topics::formation(id),
        topics::state(id),
    )
}

pub fn main(args: AgentArgs) -> i32 {
    let iface = args.common.interface.then(|| interface(&args.vehicle));
    super::process_main("agent", iface, run(args))
}

async fn run(args: AgentArgs) -> Result<(), Failure> {
    let (lm, clock) = load(&args.common)?;
    let m = &lm.mission;
    let me = vehicle_index(m, &lm.path, &args.vehicle)?;
    let id = args.vehicle.clone();
    let session = open(&args.common).await?;

    let nav: Arc<Mutex<Option<Nav>>> = Arc::default();
    let nav_in = nav.clone();
    subscribe_json(&session, &topics::nav(&id), move |_, n: NavMsg| {
        *nav_in.lock().unwrap() = Some(n.to_nav());
    })
    .await?;
    let (tx, mut rx) = mpsc::unbounded_channel::<SharedState>();
    let ids: Vec<String> = m.vehicles.iter().map(|v| v.id.clone()).collect();
    subscribe_json(&session, &topics::received(&id), move |_, msg: StateMsg| {
        if let Some(src) = ids.iter().position(|i| *i == msg.src) {
            let _ = tx.send(msg.to_state(src as u16));
        }
    })
    .await?;

    let leader_id = match &m.vehicles[me].role {
        Role::Follower(f) => Some(f.leader.clone()),
        Role::Leader(_) => None,
    };
    let cp = m.sim.control_period_s;
    let ticks = m.control_ticks();
    let mut agent: Option<Agent> = None;
    let mut k = (clock.mission_time(unix_now()) / cp).ceil().max(0.0) as u64;
    let stop = stop_signal(args.common.exit_with_parent);
    tokio::pin!(stop);
    tracing::info!(
        "agent {id}: started at mission time {:.1} s",
        m.tick_time(k)
    );
    let mut waited = false;
    while k < ticks {
        tokio::select! {
            _ = sleep_until(&clock, m.tick_time(k)) => {}
            sig = &mut stop => {
                tracing::info!("agent {id}: stopping on signal {sig}");
                let _ = session.close().await;
                return Err(Failure::Signal(sig));
            }
        }
        // Advance by elapsed mission time: a late wake-up skips to the current tick
        // (the agent acts on the newest navigation, never on a backlog).
        let now_k = (clock.mission_time(unix_now()) / cp).floor() as u64;
        if now_k > k {
            k = now_k.min(ticks - 1);
        }
        let t = m.tick_time(k);
        let Some(n) = *nav.lock().unwrap() else {
            if !waited {
                tracing::info!("agent {id}: waiting for {}", topics::nav(&id));
                waited = true;
            }
            k += 1;
            continue;
        };
        let a = agent.get_or_insert_with(|| {
            if t <= cp {
                Agent::new(m, me)
            } else {
                tracing::info!(
                    "agent {id}: resuming mid-mission at {t:.1} s from ({:.1}, {:.1})",
                    n.pos.e,
                    n.pos.n
                );
                Agent::resume(m, me, t, &n)
            }
        });
        while let Ok(s) = rx.try_recv() {
            a.receive(s);
        }
        let out = a.step(t, &n);
        put_json(
            &session,
            &topics::setpoint(&id),
            &SetpointMsg::from(&out.setpoint),
        )
        .await;
        if let Some(leader) = &leader_id {
            let f = FormationMsg {
                t_s: (t * 1e3).round() / 1e3,
                leader: leader.clone(),
                ex_m: out.formation.map(|v| v.ex),
                ey_m: out.formation.map(|v| v.ey),
                estimate_age_s: a.estimate_age(t),
                lost: out.lost,
            };
            put_json(&session, &topics::formation(&id), &f).await;
        }
        if let Some(state) = a.broadcast(t, &n) {
            put_json(&session, &topics::state(&id), &StateMsg::new(&state, &id)).await;
        }
        k += 1;
    }
    tracing::info!("agent {id}: mission over");
    let _ = session.close().await;
    Ok(())
}
