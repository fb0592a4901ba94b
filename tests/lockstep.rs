//! `shoal up --lockstep` from outside: real processes over a real Zenoh router, each
//! tick run once its inputs are in, must write `shoal sim`'s run folder byte for byte;
//! and a gateway killed mid-run is restarted, rejoins the barrier, and the run
//! completes. Loopback only, a fresh port per run, one run at a time.

use std::fs;
use std::fs::File;
use std::path::Path;
use std::process::{Child, Command};
use std::time::Duration;

mod common;
use common::*;
use nix::sys::signal::Signal;

const RUN_FILES: [&str; 4] = ["summary.json", "trace.csv", "events.jsonl", "run.mcap"];

fn up_lockstep(mission: &str, out: &Path, port: u16) -> Child {
    Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["up", mission, "--lockstep", "--out", out.to_str().unwrap()])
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
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    for (name, mission) in [
        ("fig2", "configs/paper/fig2-constrained.toml"),
        ("tdma3", "configs/tdma-3.toml"),
        ("chain5", "configs/chain-5.toml"),
    ] {
        let s = Scratch::new(&format!("lockstep-{name}"));
        sim(mission, &s.path("sim"));
        let port = free_port();
        let o = wait_up(
            up_lockstep(mission, &s.path("up"), port),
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
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let s = Scratch::new("lockstep-kill");
    let mission = "configs/tdma-3.toml";
    sim(mission, &s.path("sim"));
    let port = free_port();
    let child = up_lockstep(mission, &s.path("up"), port);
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
    let _g = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let s = Scratch::new("lockstep-abort");
    // The scenario to 400 s: the abort at 300 s and 100 s of holding (the whole 1200 s
    // is `shoal sim`'s test, tests/safety.rs).
    let mission = abort_scenario(&s.0, |t| {
        t.replace("duration_s = 1200.0", "duration_s = 400.0")
    });
    sim(&mission, &s.path("sim"));
    let port = free_port();
    let o = wait_up(
        up_lockstep(&mission, &s.path("up"), port),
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
