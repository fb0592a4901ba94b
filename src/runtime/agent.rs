//! The `agent` process: one vehicle's formation controller (the backseat), a transport
//! around the pure `Agent`. Each control tick (on the mission clock, or under
//! `--lockstep` when the tick's inputs are in) it reads `shoal/<id>/nav`, hands the
//! state it would broadcast to its gateway on `shoal/<id>/state`, takes the states its
//! gateway accepted from `shoal/<id>/received`, steps, and publishes `formation` and
//! `setpoint`. It keeps its progress (which waypoint, which leader fix) in its state
//! folder, so a restarted agent resumes from it; what to trust is
//! `shoal_agent::ProgressKeeper`'s decision, the shell only reads and writes the bytes.
//! An abort (its gateway says so in `received`, or a put on `shoal/<id>/abort`, which
//! it also hears so that its vehicle stops even without a gateway) makes it command
//! `safety.on_end` from that step to the end.

use clap::Args;
use shoal_agent::{Agent, HeardRange, ProgressKeeper, RunStamp, StartKind};
use shoal_core::bus::{tick_of, Batch};
use shoal_core::mission::Role;
use shoal_core::state::{Nav, SharedState};
use shoal_core::topics::{self, FormationMsg, NavMsg, ReceivedMsg, SetpointMsg, StateMsg};

use super::state_dir::StateDir;
use super::{
    load, open, sleep_until, subscribe_abort, subscribe_json, unix_now, until_stopped,
    vehicle_index, Bus, Common, Failure, Inbox, LOCKSTEP_RESEND,
};
use crate::bus::{range_msgs, state_msg, state_of};

/// What `--help` says this process is.
pub const ABOUT: &str = "One vehicle's formation controller (the backseat): navigation in, heading and speed setpoints out, leader states through its gateway. It keeps its progress in --state-dir, so a restarted agent resumes the leg it was on. Exit status: 0 at the end of the mission, 2 for bad input, 1 for other failures, 128+N on signal N.";

#[derive(Args, Debug, Clone)]
pub struct AgentArgs {
    #[command(flatten)]
    pub common: Common,
    /// The vehicle this agent controls (its `id` in the mission).
    #[arg(long, value_name = "ID")]
    pub vehicle: String,
    /// Where it keeps its progress (DIR/ID.progress.json: which waypoint a leader steers
    /// to, a follower's last leader fix), written crash-safe on every change and read at
    /// start, so that a restarted agent resumes the leg it was on. Created if missing.
    /// Default: $STATE_DIRECTORY (systemd's StateDirectory=), else $XDG_STATE_HOME/shoal,
    /// else ~/.local/state/shoal.
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<std::path::PathBuf>,
}

pub fn interface(id: &str) -> String {
    format!(
        "agent {id}\n\
         subscribes:\n  {}  nav JSON {{t_s, e_m, n_m, heading_deg, speed_mps}} (vehicle or channel-sim)\n  \
         {}  {{tick, items: [state], abort}}: the states its gateway accepted at a tick, and the abort once taken\n  \
         {}  any put: abort (it takes safety.on_end), as its gateway does\n\
         publishes (every control period):\n  {}  {{t_s, heading_deg, speed_mps}} for the autopilot\n  \
         {}  {{t_s, leader, ex_m, ey_m, estimate_age_s, estimate_sd_m, lost}} (followers; estimate_sd_m with the mission predictor)\n  \
         {}  {{tick, items: [state]}}: the state it would broadcast now, to its gateway\n",
        topics::nav(id),
        topics::received(id),
        topics::abort(id),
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
    let lockstep = args.common.lockstep;
    let store = StateDir::open(args.state_dir.as_deref(), &id)?;
    // The run this agent belongs to: the mission file, the vehicle and the epoch (a
    // lockstep run has no wall-clock epoch, as the gateway's link key).
    let epoch_s = if lockstep {
        0
    } else {
        clock.epoch_unix_s.floor() as u64
    };
    let mut keeper = ProgressKeeper::new(RunStamp::new(&lm.text, &id, epoch_s));
    let saved = store.read();
    let progress_file = store.path().to_path_buf();
    let writer = store.writer(format!("agent {id}"));
    let bus = Bus {
        session: open(&args.common).await?,
        lockstep,
    };
    let cp = m.sim.control_period_s;

    // Inputs, each stamped with its tick: this vehicle's navigation, and the states its
    // gateway accepted (one batch per tick under --lockstep).
    let (nav_tx, mut navs) = Inbox::<Nav>::new(1);
    subscribe_json(&bus.session, &topics::nav(&id), move |_, n: NavMsg| {
        let _ = nav_tx.send((tick_of(n.t_s, cp), 0, n.to_nav()));
    })
    .await?;
    // (With them, whether its gateway has taken an abort.)
    // (And the ranges their frames gave.)
    type Received = (Vec<SharedState>, Vec<HeardRange>, bool);
    let (rx_tx, mut received) = Inbox::<Received>::new(1);
    let mm = m.clone();
    subscribe_json(
        &bus.session,
        &topics::received(&id),
        move |_, b: ReceivedMsg| {
            let (mut states, mut ranges) = (Vec::new(), Vec::new());
            for msg in &b.items {
                let Some(s) = state_of(&mm, msg) else {
                    continue;
                };
                if let (Some(slant_m), Some(sd_m)) = (msg.range_m, msg.range_sd_m) {
                    ranges.push(HeardRange {
                        src: s.src,
                        seq: s.seq,
                        slant_m,
                        sd_m,
                    });
                }
                states.push(s);
            }
            let _ = rx_tx.send((b.tick, 0, (states, ranges, b.abort.is_some())));
        },
    )
    .await?;
    // An abort put on its key: taken at the step in progress.
    let local_abort = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = local_abort.clone();
    subscribe_abort(&bus.session, &id, move |_| {
        flag.store(true, std::sync::atomic::Ordering::SeqCst);
    })
    .await?;

    // Which mission this is, for whoever connects knowing only an endpoint (a
    // recorder, a view): now and every few seconds, as a late subscriber needs it.
    {
        let b = bus.clone();
        let key = topics::mission(&id);
        let msg = topics::MissionMsg {
            name: m.name.clone(),
            toml: lm.text.clone(),
        };
        tokio::spawn(async move {
            let started = std::time::Instant::now();
            loop {
                super::put_json(&b.session, &key, &msg).await;
                tokio::time::sleep(super::mission_every(started.elapsed())).await;
            }
        });
    }
    let leader_id = match &m.vehicles[me].role {
        Role::Follower(f) => Some(f.leader.clone()),
        Role::Leader(_) => None,
    };
    let ticks = m.control_ticks();
    let mut agent: Option<Agent> = None;
    let mut k = if lockstep {
        0
    } else {
        (clock.mission_time(unix_now()) / cp).ceil().max(0.0) as u64
    };
    let who = format!("agent {id}");
    // What it leaves its vehicle with when it goes: `safety.on_end` where it last was.
    let end_sp = std::cell::RefCell::new(None::<shoal_core::state::Setpoint>);
    let body = async {
        tracing::info!(
            "agent {id}: started at mission time {:.1} s{}",
            m.tick_time(k),
            if lockstep { " (lockstep)" } else { "" }
        );
        let one = [true];
        let mut waited = false;
        // The outputs of the tick in progress, published again while an input is late.
        let mut last_state: Option<Batch<StateMsg>> = None;
        let mut last_out: Option<(SetpointMsg, Option<FormationMsg>)> = None;
        let mut last_nav = None;
        let mut nav_was_stale = false;
        while k < ticks {
            // Phase 1 in: the navigation of tick k.
            let nav = if lockstep {
                let got = navs.wait(k, &one, LOCKSTEP_RESEND).await;
                match got {
                    Some(mut v) => v[0].take().expect("complete"),
                    None => {
                        // A restarted agent joins at the tick the world is at.
                        if agent.is_none() {
                            k = k.max(navs.latest().unwrap_or(0));
                        }
                        resend(&bus, &id, &last_state, &last_out).await;
                        continue;
                    }
                }
            } else {
                sleep_until(&clock, m.tick_time(k)).await;
                // A late wake-up skips to the current tick: the agent acts on the newest
                // navigation, never on a backlog.
                let now_k = (clock.mission_time(unix_now()) / cp).floor() as u64;
                if now_k > k {
                    k = now_k.min(ticks - 1);
                }
                // No navigation this tick: the last one again (the step judges a feed
                // that stopped moving stale, reports it and stops the vehicle); none yet:
                // wait for it.
                match navs.take_upto(k).pop().map(|(_, _, n)| n).or(last_nav) {
                    Some(n) => n,
                    None => {
                        if !waited {
                            tracing::info!("agent {id}: waiting for {}", topics::nav(&id));
                            waited = true;
                        }
                        k += 1;
                        continue;
                    }
                }
            };
            last_nav = Some(nav);
            let t = m.tick_time(k);
            let a = match &mut agent {
                Some(a) => a,
                None => {
                    let s = keeper.start(m, me, t, &nav, saved.as_deref());
                    let at = format!("{t:.1} s");
                    match s.kind {
                        StartKind::Fresh => {
                            tracing::info!("agent {id}: starting the mission at {at}")
                        }
                        StartKind::Persisted => tracing::info!(
                            "agent {id}: resuming mid-mission at {at} from its persisted progress ({}; {})",
                            s.agent.progress(),
                            progress_file.display()
                        ),
                        StartKind::Geometry => tracing::warn!(
                            "agent {id}: resuming mid-mission at {at} from where its vehicle is, ({:.1}, {:.1})",
                            nav.pos.e,
                            nav.pos.n
                        ),
                    }
                    if let Some(note) = &s.note {
                        tracing::warn!("agent {id}: {}: {note}", progress_file.display());
                    }
                    agent.insert(s.agent)
                }
            };
            // Phase 2: the state its gateway sends if its slot is now.
            let state = Batch::new(
                k,
                a.broadcast(k, t, &nav)
                    .map(|s| state_msg(m, &s))
                    .into_iter()
                    .collect(),
            );
            if lockstep || !state.items.is_empty() {
                bus.put(&topics::state(&id), &state).await;
            }
            last_state = Some(state);
            // Phase 6 in: the states its gateway accepted at tick k, and its abort.
            let (accepted, ranges, gateway_aborted): Received = if lockstep {
                loop {
                    let got = received.wait(k, &one, LOCKSTEP_RESEND).await;
                    match got {
                        Some(mut v) => break v[0].take().expect("complete"),
                        None => resend(&bus, &id, &last_state, &last_out).await,
                    }
                }
            } else {
                let (mut states, mut ranges, mut aborted) = (Vec::new(), Vec::new(), false);
                for (_, _, (v, r, ab)) in received.take_upto(k) {
                    states.extend(v);
                    ranges.extend(r);
                    aborted |= ab;
                }
                (states, ranges, aborted)
            };
            for r in ranges {
                a.ranged(r);
            }
            let asked = local_abort.load(std::sync::atomic::Ordering::SeqCst);
            if (gateway_aborted || asked) && !a.is_aborted() {
                tracing::warn!(
                    "agent {id}: mission aborted ({}) at {t:.1} s; commanding safety.on_end ({}) to the end",
                    if gateway_aborted { "its gateway took an abort" } else { "put on its abort key" },
                    m.safety.on_end.name()
                );
                a.abort();
            }
            // Phase 6: the step.
            let out = a.step(t, &nav, &accepted);
            if out.nav_stale != nav_was_stale {
                nav_was_stale = out.nav_stale;
                if out.nav_stale {
                    tracing::warn!(
                        "agent {id}: its navigation is stale at {t:.1} s (the newest is of {:.1} s); commanding stop until it moves on",
                        nav.t_s
                    );
                } else {
                    tracing::info!("agent {id}: its navigation moves on again at {t:.1} s");
                }
            }
            // Its progress, on every change (written by a thread of its own).
            if let Some(bytes) = keeper.changed(a, t) {
                writer.put(bytes);
            }
            let formation = leader_id.as_ref().map(|leader| FormationMsg {
                t_s: (t * 1e3).round() / 1e3,
                leader: leader.clone(),
                ex_m: out.formation.map(|v| v.ex),
                ey_m: out.formation.map(|v| v.ey),
                estimate_age_s: out.estimate_age_s,
                estimate_sd_m: out.estimate_sd_m.map(|sd| (sd * 1e3).round() / 1e3),
                lost: out.lost,
                nav_stale: out.nav_stale,
                rejected_states: out.rejected_states,
                leader_e_m: out.formation.map(|v| mm3(v.leader.e)),
                leader_n_m: out.formation.map(|v| mm3(v.leader.n)),
                slot_e_m: out.formation.map(|v| mm3(v.slot.e)),
                slot_n_m: out.formation.map(|v| mm3(v.slot.n)),
                est_e_m: out.own.map(|(p, _)| p.e),
                est_n_m: out.own.map(|(p, _)| p.n),
                est_sd_m: out.own.map(|(_, sd)| sd),
                ranges: range_msgs(m, a.fused_ranges()),
            });
            // The report first: under --lockstep the world waits for the setpoint, and the
            // recorder for the report, so both are in before the next tick.
            if let Some(f) = &formation {
                bus.put(&topics::formation(&id), f).await;
            }
            let sp = SetpointMsg::from(&out.setpoint);
            bus.put(&topics::setpoint(&id), &sp).await;
            *end_sp.borrow_mut() = Some(a.end_setpoint(t, &nav));
            last_out = Some((sp, formation));
            k += 1;
        }
        // The mission is over: the vehicle holds (or stops) by itself from here.
        let end = *end_sp.borrow();
        if let Some(sp) = end {
            tracing::info!(
                "agent {id}: mission over; leaving the vehicle on {}",
                sp.mode.name()
            );
            bus.put(&topics::setpoint(&id), &SetpointMsg::from(&sp))
                .await;
        } else {
            tracing::info!("agent {id}: mission over");
        }
        writer.finish();
        let _ = bus.session.close().await;
        Ok(())
    };
    // Told to stop: leave the vehicle with its end setpoint, which its frontseat keeps
    // without the agent (a track setpoint would expire and stop it anyway).
    let farewell = async {
        let end = *end_sp.borrow();
        if let Some(sp) = end {
            tracing::info!("agent {id}: leaving the vehicle on {}", sp.mode.name());
            bus.put(&topics::setpoint(&id), &SetpointMsg::from(&sp))
                .await;
        }
    };
    until_stopped(
        &who,
        &bus.session,
        args.common.exit_with_parent,
        body,
        farewell,
    )
    .await
}

/// A position to the millimetre, as the bus carries it.
fn mm3(x: f64) -> f64 {
    (x * 1e3).round() / 1e3
}

/// Publishes the outputs of the tick in progress again (under --lockstep, when an input
/// is late: whoever missed them gets them; whoever has them ignores them).
async fn resend(
    bus: &Bus,
    id: &str,
    state: &Option<Batch<StateMsg>>,
    out: &Option<(SetpointMsg, Option<FormationMsg>)>,
) {
    if let Some(s) = state {
        bus.put(&topics::state(id), s).await;
    }
    if let Some((sp, f)) = out {
        if let Some(f) = f {
            bus.put(&topics::formation(id), f).await;
        }
        bus.put(&topics::setpoint(id), sp).await;
    }
}
