//! `shoal up --lockstep` from outside: real processes over a real Zenoh router, each
//! tick run once its inputs are in, must write `shoal sim`'s run folder byte for byte;
//! and a gateway killed mid-run is restarted, rejoins the barrier, and the run
//! completes. Loopback only, a fresh port per run. A lockstep run keeps no wall clock
//! (each tick waits for its inputs however long they take), so these tests run beside
//! the simulations ([`shared`]), never beside a real-time run.

use std::fs;
use std::fs::File;
use std::path::Path;
use std::process::{Child, Command};
use std::time::Duration;

use crate::common::*;
use nix::sys::signal::Signal;

const RUN_FILES: [&str; 4] = ["summary.json", "trace.csv", "events.jsonl", "run.mcap"];

/// A mission to 250 s (2,500 ticks), which `--set` gives `shoal sim` and `shoal up`
/// alike: tdma-3's slot plan twelve times over (and its status tick 2310, which the
/// race drill below kills at), chain-5's first lane and 50 s after its `settle_s` (its
/// whole 1200 s is 12,000 ticks of eleven processes), the paper's approach and first
/// polls. What these tests check is the runtime's plumbing (every message of every
/// tick, a restart, an abort), which a longer run repeats; `shoal sim`'s tests run the
/// missions whole.
const SHORT: &[&str] = &["duration_s=250"];

fn up_lockstep(mission: &str, out: &Path, port: u16, sets: &[&str]) -> Child {
    up_lockstep_with(mission, out, port, sets, &[])
}

fn up_lockstep_with(
    mission: &str,
    out: &Path,
    port: u16,
    sets: &[&str],
    env: &[(&str, &str)],
) -> Child {
    Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["up", mission, "--lockstep", "--out", out.to_str().unwrap()])
        .args(sets.iter().flat_map(|s| ["--set", s]))
        .envs(env.iter().copied())
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
        .current_dir(root())
        .stdout(File::create(out.with_extension("stdout")).unwrap())
        .stderr(File::create(out.with_extension("stderr")).unwrap())
        .spawn()
        .unwrap()
}

fn same_files(a: &Path, b: &Path) -> Vec<&'static str> {
    RUN_FILES
        .into_iter()
        .filter(|f| fs::read(a.join(f)).unwrap() != fs::read(b.join(f)).unwrap())
        .collect()
}

#[test]
fn lockstep_runs_write_shoal_sims_run_folder_byte_for_byte() {
    let _g = shared();
    // Each to [`SHORT`].
    for (name, mission, sets) in [
        ("fig2", "configs/paper/fig2-constrained.toml", SHORT),
        ("tdma3", "configs/tdma-3.toml", SHORT),
        ("chain5", "configs/chain-5.toml", SHORT),
        // Navigation error: the world's truth on its own key, before each nav.
        ("mixed3", "configs/navigation/mixed-3.toml", SHORT),
    ] {
        let s = Scratch::new(&format!("lockstep-{name}"));
        sim_set(mission, &s.path("sim"), sets);
        let port = free_port();
        let o = wait_up(
            up_lockstep(mission, &s.path("up"), port, sets),
            &s.path("up"),
            Duration::from_secs(900),
        );
        assert!(
            o.status.success(),
            "{mission}: {:?}\n{}",
            o.status,
            String::from_utf8_lossy(&o.stderr)
        );
        assert_eq!(
            same_files(&s.path("up"), &s.path("sim")),
            Vec::<&str>::new(),
            "{mission}: these files differ from shoal sim's"
        );
        let sum = summary(&s.path("up"));
        assert!(sum.get("runtime").is_none() && sum.get("restarts").is_none());
        assert_no_process_left(port);
    }
}

#[test]
fn a_gateway_killed_under_lockstep_is_restarted_and_the_run_completes() {
    let _g = shared();
    let s = Scratch::new("lockstep-kill");
    let mission = "configs/tdma-3.toml";
    // To 400 s: the kill below, 8 s in, lands about half way (6,000 of 8,000 ticks).
    let sets = &["duration_s=400"];
    sim_set(mission, &s.path("sim"), sets);
    let port = free_port();
    let child = up_lockstep(mission, &s.path("up"), port, sets);
    let pid = wait_for_pid(port, "gateway --vehicle auv2 ", Duration::from_secs(20));
    // Into the run: the agent has stepped a few hundred ticks.
    let log = s.path("up/logs/agent-auv2.log");
    std::thread::sleep(Duration::from_secs(8));
    kill(pid, Signal::SIGKILL);
    let o = wait_up(child, &s.path("up"), Duration::from_secs(600));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{:?}\n{stdout}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("restarted"), "{stdout}");
    let gw = fs::read_to_string(s.path("up/logs/gateway-auv2.log")).unwrap();
    assert!(gw.contains("joining the lockstep run at tick"), "{gw}");
    assert!(fs::read_to_string(&log).unwrap().contains("mission over"));
    // Every sample is there, and the formation held (the restarted gateway forgot only
    // its replay table: the next fresh frame is accepted).
    let sim_trace = fs::read_to_string(s.path("sim/trace.csv")).unwrap();
    let up_trace = fs::read_to_string(s.path("up/trace.csv")).unwrap();
    assert_eq!(up_trace.lines().count(), sim_trace.lines().count());
    let (a, b) = (
        rms(&summary(&s.path("up")), "auv2"),
        rms(&summary(&s.path("sim")), "auv2"),
    );
    assert!((a - b).abs() <= 0.05 * b.max(1.0), "up {a} against sim {b}");
    assert_no_process_left(port);
}

#[test]
fn a_scheduled_abort_under_lockstep_writes_shoal_sims_run_folder_byte_for_byte() {
    let _g = shared();
    let s = Scratch::new("lockstep-abort");
    // The scenario to 400 s: the abort at 300 s and 100 s of holding (the whole 1200 s
    // is `shoal sim`'s test, tests/safety.rs).
    let mission = abort_scenario(&s.0, |t| {
        t.replace("duration_s = 1200.0", "duration_s = 400.0")
    });
    sim(&mission, &s.path("sim"));
    let port = free_port();
    let o = wait_up(
        up_lockstep(&mission, &s.path("up"), port, &[]),
        &s.path("up"),
        Duration::from_secs(900),
    );
    assert!(
        o.status.success(),
        "{:?}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(
        same_files(&s.path("up"), &s.path("sim")),
        Vec::<&str>::new(),
        "these files differ from shoal sim's"
    );
    // And the run did abort: every vehicle in on_end within two periods.
    let sf = &summary(&s.path("up"))["safety"];
    assert_eq!(sf["aborted_at_s"], 300.0, "{sf}");
    for id in ["auv1", "auv2", "auv3", "auv4", "auv5"] {
        let t = sf["on_end_s"][id].as_f64().unwrap_or(f64::NAN);
        assert!((300.0..=340.0).contains(&t), "{id}: {sf}");
    }
    let gw = fs::read_to_string(s.path("up/logs/gateway-auv3.log")).unwrap();
    assert!(gw.contains("abort heard (asked for on auv1)"), "{gw}");
    assert_no_process_left(port);
}

/// The race itself, without luck: auv2's gateway dies the instant it has released
/// tick 2310 (a status tick: the gateway's status is due once a mission second), its
/// restart joins at tick 2311 (or 2310, if the world is still there), and the run must
/// complete. With the status put after
/// `received`, the recorder waited for auv2's status of 2310 forever and the world
/// two ticks later ("no tick completed", stuck at 231.0 s).
#[test]
fn a_gateway_dead_right_after_releasing_a_status_tick_rejoins_without_stalling_the_run() {
    let _g = shared();
    let s = Scratch::new("lockstep-race");
    let mission = "configs/tdma-3.toml";
    sim_set(mission, &s.path("sim"), SHORT);
    let port = free_port();
    let child = up_lockstep_with(
        mission,
        &s.path("up"),
        port,
        SHORT,
        &[("SHOAL_GATEWAY_CRASH_AFTER_TICK", "auv2:2310")],
    );
    let o = wait_up(child, &s.path("up"), Duration::from_secs(600));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{:?}\n{stdout}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(stdout.contains("\"gateway-auv2\": 1"), "{stdout}");
    let gw = fs::read_to_string(s.path("up/logs/gateway-auv2.log")).unwrap();
    assert!(gw.contains("auv2:2310: aborting"), "{gw}");
    // At 2311 when the world had moved on (the case that stalled), at 2310 again when
    // the restart was quicker than auv2's agent.
    assert!(
        gw.contains("joining the lockstep run at tick 2311")
            || gw.contains("joining the lockstep run at tick 2310"),
        "{gw}"
    );
    let rows = |d: &str| fs::read_to_string(s.path(d)).unwrap().lines().count();
    assert_eq!(rows("up/trace.csv"), rows("sim/trace.csv"));
    assert_no_process_left(port);
}

/// A tiny xorshift, so the moments of a stress run are drawn from a seed the test prints.
struct Draw(u64);
impl Draw {
    fn below(&mut self, n: u64) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0 % n
    }
}

/// Busy threads on every core until dropped: the machine is loaded, as CI's is when
/// the lockstep race showed.
struct Load(
    std::sync::Arc<std::sync::atomic::AtomicBool>,
    Vec<std::thread::JoinHandle<()>>,
);
impl Load {
    fn start() -> Load {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        let threads = (0..cores)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 1u64;
                    while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                        for _ in 0..10_000 {
                            x = std::hint::black_box(
                                x.wrapping_mul(6364136223846793005).wrapping_add(1),
                            );
                        }
                    }
                })
            })
            .collect();
        Load(stop, threads)
    }
}
impl Drop for Load {
    fn drop(&mut self) {
        self.0.store(true, std::sync::atomic::Ordering::Relaxed);
        for t in self.1.drain(..) {
            let _ = t.join();
        }
    }
}

/// The restart stress: in each run every agent and every gateway of tdma-3 is killed
/// once, each at its own random tick, while busy threads load every core; the
/// supervisor restarts each, it rejoins the barrier, and the run must complete with
/// every sample. `SHOAL_STRESS_RUNS` runs (1 by default: CI's short version;
/// `SHOAL_STRESS_RUNS=50 cargo test --test it stress` is the long one, README
/// "Tests"), `SHOAL_STRESS_SEED` draws the ticks. A gateway killed between its
/// `received` and its status once left the recorder waiting for that status forever.
#[test]
fn restart_stress_every_agent_and_gateway_killed_at_random_ticks_under_load_every_run_completes() {
    let _g = shared();
    let var = |name: &str, default: u64| {
        std::env::var(name)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    let (runs, seed) = (var("SHOAL_STRESS_RUNS", 1), var("SHOAL_STRESS_SEED", 24));
    let s = Scratch::new("lockstep-stress");
    let mission = "configs/tdma-3.toml";
    sim_set(mission, &s.path("sim"), SHORT);
    let trace = fs::read_to_string(s.path("sim/trace.csv")).unwrap();
    let (rows, bytes) = (trace.lines().count(), trace.len() as u64);
    let victims: Vec<String> = ["auv1", "auv2", "auv3"]
        .iter()
        .flat_map(|v| {
            [
                format!("agent --vehicle {v} "),
                format!("gateway --vehicle {v} "),
            ]
        })
        .collect();
    for run in 0..runs {
        let mut draw = Draw(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(run) | 1);
        // Each victim's moment, as how far the trace the run streams into its
        // `partial/` has come (its rows are ticks): anywhere from 2 % to 80 % of it.
        let mut plan: Vec<(u64, &str)> = victims
            .iter()
            .map(|v| (bytes / 50 + draw.below(bytes * 78 / 100), v.as_str()))
            .collect();
        plan.sort();
        eprintln!("stress run {run} (seed {seed}): kills at trace bytes {plan:?} of {bytes}");
        let out = s.path(&format!("up-{run}"));
        let load = Load::start();
        let port = free_port();
        let child = up_lockstep(mission, &out, port, SHORT);
        let partial = out.join("partial/trace.csv");
        let mut killed = Vec::new();
        for (at, v) in &plan {
            // Polled: the stream is buffered, so a kill lands within a few ticks of its
            // row; a run that stalls fails below (the wait has its own limit).
            let t0 = std::time::Instant::now();
            while fs::metadata(&partial).map_or(0, |m| m.len()) < *at
                && t0.elapsed() < Duration::from_secs(300)
            {
                std::thread::sleep(Duration::from_millis(10));
            }
            // Each victim is in the plan once, so each is killed once (a second death
            // would stop the run, by the supervisor's policy).
            if let Some(&pid) = run_pids(port, v).first() {
                kill(pid, Signal::SIGKILL);
                killed.push(
                    v.split(" --vehicle ")
                        .collect::<Vec<_>>()
                        .join("-")
                        .trim()
                        .to_string(),
                );
            }
        }
        let o = wait_up(child, &out, Duration::from_secs(900));
        drop(load);
        let stdout = String::from_utf8_lossy(&o.stdout);
        assert!(
            o.status.success(),
            "stress run {run} (seed {seed}, {plan:?}): {:?}\n{stdout}\n{}",
            o.status,
            String::from_utf8_lossy(&o.stderr)
        );
        let trace = fs::read_to_string(out.join("trace.csv")).unwrap();
        assert_eq!(
            trace.lines().count(),
            rows,
            "stress run {run}: samples missing"
        );
        // Every process killed was restarted once (`shoal up` says whom).
        let said = stdout
            .lines()
            .find_map(|l| l.strip_prefix("restarted: "))
            .unwrap_or_default();
        killed.sort();
        for k in &killed {
            assert!(
                said.contains(&format!("\"{k}\": 1")),
                "stress run {run}: {k} not restarted: {said}"
            );
        }
        assert_eq!(killed.len(), victims.len(), "stress run {run}: {killed:?}");
        assert_no_process_left(port);
        let _ = fs::remove_dir_all(&out);
    }
}
