//! The multi-process runtime from outside: the real `shoal` binary (`shoal up`, its
//! children, `shoal router`) on loopback, multicast scouting off, a fresh port per run.
//! Runs one at a time (they share two cores) and checks that no process is left.

use std::fs;
use std::process::Command;
use std::time::{Duration, Instant};

use std::os::unix::process::ExitStatusExt;

use crate::common::*;
use nix::sys::signal::Signal;

#[test]
fn up_reproduces_shoal_sim_and_serves_telemetry_to_an_outside_client() {
    let _g = exclusive();
    let s = Scratch::new("fig2");
    let mission = "configs/paper/fig2-constrained.toml";
    sim(mission, &s.path("sim"));
    let port = free_port();
    let child = up(mission, &s.path("up"), port, "20");

    // A plain Zenoh client, knowing nothing of shoal, reads auv2's navigation JSON.
    let navs: Vec<serde_json::Value> = runtime().block_on(async {
        let session = client(port).await;
        let sub = session.declare_subscriber("shoal/auv2/nav").await.unwrap();
        let status = session
            .declare_subscriber("shoal/auv2/gateway/status")
            .await
            .unwrap();
        let mut got = Vec::new();
        while got.len() < 20 {
            let sample = tokio::time::timeout(Duration::from_secs(20), sub.recv_async())
                .await
                .expect("nav within 20 s")
                .unwrap();
            got.push(serde_json::from_str(&sample.payload().try_to_string().unwrap()).unwrap());
        }
        // The gateway's status says what its frames' times say of the clocks: one
        // clock on one host, nothing wrong.
        let sample = tokio::time::timeout(Duration::from_secs(20), status.recv_async())
            .await
            .expect("gateway status within 20 s")
            .unwrap();
        let st: serde_json::Value =
            serde_json::from_str(&sample.payload().try_to_string().unwrap()).unwrap();
        assert_eq!(st["clock"]["suspect"], false, "{st}");
        assert_eq!(st["clock"]["window_s"], 100.0, "{st}");
        assert!(st["clock"]["hint"].is_null(), "{st}");
        session.close().await.unwrap();
        got
    });
    for n in &navs {
        for key in ["t_s", "e_m", "n_m", "heading_deg", "speed_mps"] {
            assert!(n[key].is_number(), "{key} in {n}");
        }
    }

    let o = wait_up(child, &s.path("up"), Duration::from_secs(120));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{:?}\n{stdout}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        stdout.contains(&format!("zenoh router listening on tcp/127.0.0.1:{port}")),
        "{stdout}"
    );
    for f in [
        "summary.json",
        "trace.csv",
        "events.jsonl",
        "run.mcap",
        "trajectory.svg",
        "errors.svg",
    ] {
        assert!(s.path("up").join(f).is_file(), "{f}");
    }
    // Its MCAP record, read with Foxglove's reader, agrees with its trace and events.
    assert_mcap_matches_run(&s.path("up"), false, false);
    for p in [
        "channel-sim",
        "gateway-auv1",
        "gateway-auv2",
        "agent-auv1",
        "agent-auv2",
    ] {
        assert!(s.path(&format!("up/logs/{p}.log")).is_file(), "{p}.log");
    }
    let (a, b) = (
        rms(&summary(&s.path("up")), "auv2"),
        rms(&summary(&s.path("sim")), "auv2"),
    );
    // The same tick as shoal sim's, taken a tick late where a message is late: 1.5 %
    // apart at worst in README's three release runs; 5 % here, on a loaded debug build.
    assert!(
        (a - b).abs() <= (0.05 * b).max(0.5),
        "shoal up rms {a} against shoal sim {b}"
    );
    assert_no_process_left(port);
}

#[test]
fn a_chain_of_five_holds_its_formation_over_zenoh() {
    let _g = exclusive();
    let s = Scratch::new("chain");
    // To 600 s: the first lane, the turn south and the chain settled on the second
    // (every follower within 0.1 m in shoal sim); the whole 1200 s is `shoal sim`'s.
    let sets = ["--set", "duration_s=600"];
    sim_set("configs/chain-5.toml", &s.path("sim"), &["duration_s=600"]);
    let port = free_port();
    // Warp 10: eleven processes of a debug build on two cores.
    let o = wait_up(
        up_with("configs/chain-5.toml", &s.path("up"), port, "10", &sets),
        &s.path("up"),
        Duration::from_secs(300),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (up_sum, sim_sum) = (summary(&s.path("up")), summary(&s.path("sim")));
    for id in ["auv2", "auv3", "auv4", "auv5"] {
        let f = up_sum["followers"][id]["final_error_m"].as_f64().unwrap();
        assert!(f < 3.0, "{id}: final error {f} m");
        // The same tick as shoal sim's, taken late where a message is late. Lateness
        // adds up down the chain: in a CI run of this debug build at warp 20 on two
        // loaded cores (link overhead p50 43 ms, p99 281 ms of wall time) the fourth
        // follower was 5.2 % off, the first 5.8 % (0.3 m). Warp 10 halves that in
        // mission time; 10 % leaves room for a loaded machine.
        let (a, b) = (rms(&up_sum, id), rms(&sim_sum, id));
        assert!(
            (a - b).abs() <= (0.10 * b).max(0.5),
            "{id}: up {a} against sim {b}; runtime {}",
            up_sum["runtime"]
        );
    }
    assert_no_process_left(port);
}

/// The operator's abort over IP, in real time: `shoal abort` puts on auv1's key in the
/// middle of the run; auv1 holds, its modem sends the abort, every gateway passes it on
/// once, and every vehicle holds within two channel periods of the first. The abort's
/// time depends on the wall clock; what follows it is asserted from the run record.
#[test]
fn shoal_abort_over_ip_puts_a_chain_of_five_in_on_end_within_two_periods() {
    let _g = exclusive();
    let s = Scratch::new("abort-ip");
    // The abort scenario without its schedule: the abort comes from the operator. To
    // 500 s: the abort comes after 200 s, and two periods after it are 40 s.
    let mission = abort_scenario(&s.0, |t| {
        let cut = t.find("[[safety.abort]]").unwrap();
        let rest = &t[cut..];
        let end = rest.find("[link]").unwrap();
        format!("{}{}", &t[..cut], &rest[end..])
            .replace("duration_s = 1200.0", "duration_s = 500.0")
    });
    assert!(!fs::read_to_string(&mission)
        .unwrap()
        .contains("[[safety.abort]]"));
    let port = free_port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let child = up(&mission, &s.path("up"), port, "20");
    let shoal_abort = |vehicle: &str, timeout: &str| {
        Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args(["abort", "--connect", &ep, "--vehicle", vehicle])
            .args(["--timeout-s", timeout])
            .output()
            .unwrap()
    };
    // Into the mission (auv1's navigation past 200 s), then the abort.
    runtime().block_on(async {
        let session = client(port).await;
        let sub = session.declare_subscriber("shoal/auv1/nav").await.unwrap();
        loop {
            let sample = tokio::time::timeout(Duration::from_secs(60), sub.recv_async())
                .await
                .expect("nav within 60 s")
                .unwrap();
            let n: serde_json::Value =
                serde_json::from_str(&sample.payload().try_to_string().unwrap()).unwrap();
            if n["t_s"].as_f64().unwrap() >= 200.0 {
                break;
            }
        }
        session.close().await.unwrap();
    });
    // Nobody subscribes to a vehicle the run does not have: exit 1, nothing put.
    let o = shoal_abort("auv9", "2");
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    assert!(String::from_utf8_lossy(&o.stderr).contains("nobody subscribes to shoal/auv9/abort"));
    let o = shoal_abort("auv1", "10");
    assert!(o.status.success(), "{o:?}");
    assert!(String::from_utf8_lossy(&o.stdout).contains("put shoal/auv1/abort"));

    let o = wait_up(child, &s.path("up"), Duration::from_secs(180));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sf = summary(&s.path("up"))["safety"].clone();
    let t0 = sf["aborted_at_s"]
        .as_f64()
        .unwrap_or_else(|| panic!("{sf}"));
    assert!((200.0..460.0).contains(&t0), "{sf}");
    let bar = t0 + 2.0 * 20.0;
    let events: Vec<serde_json::Value> = fs::read_to_string(s.path("up/events.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    for id in ["auv1", "auv2", "auv3", "auv4", "auv5"] {
        let took: Vec<&serde_json::Value> = events
            .iter()
            .filter(|e| e["event"] == "abort" && e["dst"] == id)
            .collect();
        assert_eq!(took.len(), 1, "{id}: {took:?}");
        assert_eq!(took[0]["src"], "auv1");
        let want = if id == "auv1" { "local" } else { "heard" };
        assert_eq!(took[0]["reason"], want, "{id}");
        let sent = events
            .iter()
            .filter(|e| e["event"] == "tx" && e["kind"] == "abort" && e["src"] == id)
            .count();
        assert_eq!(sent, 1, "{id} sent {sent} abort frames");
        let t = sf["on_end_s"][id].as_f64().unwrap_or(f64::NAN);
        assert!((t0..=bar).contains(&t), "{id} in on_end from {t}: {sf}");
    }
    assert_no_process_left(port);
}

#[test]
fn shoal_abort_refuses_bad_input_and_fails_without_a_router() {
    let _g = shared();
    let abort = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_shoal"))
            .arg("abort")
            .args(args)
            .output()
            .unwrap()
    };
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    for (args, flag) in [
        (
            vec!["--connect", ep.as_str(), "--vehicle", "auv1/x"],
            "--vehicle",
        ),
        (
            vec!["--connect", ep.as_str(), "--vehicle", "*"],
            "--vehicle",
        ),
        (
            vec!["--connect", "nowhere", "--vehicle", "auv1"],
            "--connect",
        ),
        (
            vec![
                "--connect",
                ep.as_str(),
                "--vehicle",
                "auv1",
                "--timeout-s",
                "0",
            ],
            "--timeout-s",
        ),
        (
            vec!["--zenoh", "/nonexistent.json5", "--vehicle", "auv1"],
            "--zenoh",
        ),
        (vec!["--vehicle", "auv1"], "--connect"),
    ] {
        let o = abort(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {o:?}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains(flag),
            "{args:?}: {o:?}"
        );
    }
    // Nothing listens there: no session within the timeout, nothing put.
    let o = abort(&["--connect", &ep, "--vehicle", "auv1", "--timeout-s", "1"]);
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    assert!(String::from_utf8_lossy(&o.stdout).is_empty(), "{o:?}");
}

#[test]
fn a_recorder_refuses_an_empty_or_bad_epoch_before_it_touches_anything() {
    let _g = shared();
    let s = Scratch::new("record-epoch");
    let records = s.path("records");
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    let mission = "configs/paper/fig2-constrained.toml";
    for (extra, want) in [
        // What a recorder unit runs with SHOAL_EPOCH unset in mission.env.
        (
            vec!["--epoch", ""],
            "--epoch: empty (a unit's SHOAL_EPOCH not set",
        ),
        (
            vec!["--epoch", "soon"],
            "--epoch: expected Unix seconds, found \"soon\"",
        ),
        (vec!["--epoch", "1e400"], "--epoch: expected Unix seconds"),
        (vec![], "--epoch"),
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args(["record", mission, "--vehicle", "auv1", "--connect", &ep])
            .args(&extra)
            .arg("--records")
            .arg(&records)
            .current_dir(root())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(want), "{extra:?}: {err}");
        assert!(!records.exists(), "{extra:?}: made {}", records.display());
    }
}

#[test]
fn a_hung_agents_vehicle_stops_when_its_last_setpoint_expires() {
    let _g = exclusive();
    let s = Scratch::new("hungagent");
    let port = free_port();
    // To 600 s (30 s of wall time): the hang at about 80 s, and the chain settled
    // again on its second lane by the end.
    let child = up_with(
        "configs/chain-5.toml",
        &s.path("up"),
        port,
        "20",
        &["--set", "duration_s=600"],
    );
    let pid = wait_for_pid(port, "agent --vehicle auv3 ", Duration::from_secs(10));
    // About 80 s into the mission the agent hangs for 2 s of wall time, 40 mission
    // seconds: its last track setpoint (valid 5 s) expires and the frontseat stops the
    // vehicle by itself.
    std::thread::sleep(Duration::from_secs(6));
    kill(pid, Signal::SIGSTOP);
    std::thread::sleep(Duration::from_secs(2));
    kill(pid, Signal::SIGCONT);
    let o = wait_up(child, &s.path("up"), Duration::from_secs(180));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sum = summary(&s.path("up"));
    assert!(
        sum.get("restarts").is_none(),
        "a hung process is not a dead one: {sum}"
    );
    // Its frontseat stopped it once (the run record says so), and nobody else's.
    let expired = &sum["safety"]["expired_setpoints"];
    assert_eq!(expired["auv3"].as_u64(), Some(1), "{sum}");
    for id in ["auv2", "auv4", "auv5"] {
        assert_eq!(expired[id].as_u64(), Some(0), "{id}: {sum}");
    }
    let trace = fs::read_to_string(s.path("up/trace.csv")).unwrap();
    let slowest = trace
        .lines()
        .filter(|l| l.contains(",auv3,"))
        .filter_map(|l| l.split(',').nth(5)?.parse::<f64>().ok())
        .fold(f64::INFINITY, f64::min);
    assert!(
        slowest < 0.5,
        "auv3 never slowed down: {slowest} m/s at least"
    );
    // Woken, the agent took its vehicle back into the formation.
    let f = sum["followers"]["auv3"]["final_error_m"].as_f64().unwrap();
    assert!(f < 3.0, "auv3 final error {f} m");
    assert_no_process_left(port);
}

#[test]
fn a_killed_gateway_is_restarted_and_the_run_completes() {
    let _g = exclusive();
    let s = Scratch::new("killgw");
    let port = free_port();
    let child = up(
        "configs/paper/fig2-constrained.toml",
        &s.path("up"),
        port,
        "20",
    );
    let pid = wait_for_pid(port, "gateway --vehicle auv2 ", Duration::from_secs(10));
    std::thread::sleep(Duration::from_secs(5)); // about 100 s of mission time
    kill(pid, Signal::SIGKILL);
    let o = wait_up(child, &s.path("up"), Duration::from_secs(120));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sum = summary(&s.path("up"));
    assert_eq!(sum["restarts"]["gateway-auv2"].as_u64(), Some(1), "{sum}");
    // The agent kept steering on its predictor and the formation is kept.
    assert!(
        sum["followers"]["auv2"]["final_error_m"].as_f64().unwrap() < 2.0,
        "{sum}"
    );
    let agent_log = fs::read_to_string(s.path("up/logs/agent-auv2.log")).unwrap();
    assert!(
        agent_log.contains("mission over"),
        "the agent was never restarted: {agent_log}"
    );
    assert!(!agent_log.contains("resuming"), "{agent_log}");
    assert_no_process_left(port);
}

#[test]
fn a_second_death_stops_the_run_and_names_the_child() {
    let _g = exclusive();
    let s = Scratch::new("twice");
    let port = free_port();
    let child = up(
        "configs/paper/fig2-constrained.toml",
        &s.path("up"),
        port,
        "5",
    );
    let first = wait_for_pid(port, "agent --vehicle auv1 ", Duration::from_secs(10));
    // Past the start (mission time 0 is 2 s after the spawn; an agent that first hears
    // its navigation in the mission's first second starts afresh): about 10 s in.
    std::thread::sleep(Duration::from_secs(4));
    kill(first, Signal::SIGKILL);
    let t0 = Instant::now();
    let second = loop {
        if let Some(&p) = run_pids(port, "agent --vehicle auv1 ")
            .iter()
            .find(|&&p| p != first)
        {
            break p;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "agent-auv1 was not restarted"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    // Wait until the restarted agent has resumed (it logs so), however loaded the machine.
    // (A run works in its folder's partial/ until it is complete.)
    let log = s.path("up/partial/logs/agent-auv1.log");
    let t0 = Instant::now();
    while !fs::read_to_string(&log)
        .unwrap_or_default()
        .contains("resuming mid-mission")
    {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "the restarted agent never resumed"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    kill(second, Signal::SIGKILL);
    let o = wait_up(child, &s.path("up"), Duration::from_secs(30));
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("agent-auv1 died a second time"), "{err}");
    assert!(err.contains("last lines of"), "{err}");
    assert!(
        err.contains("resuming mid-mission"),
        "the restarted agent's log lines: {err}"
    );
    assert_no_process_left(port);
}

/// The leader of `configs/safety/lawnmower-crossing.toml` runs home down its first
/// lane's water the other way; its agent is killed there. By geometry a restarted agent
/// would take the first lane (the nearest leg, north) and survey again; from its
/// persisted progress it goes on home to (0, 0).
#[test]
fn a_restarted_leader_on_crossing_legs_resumes_the_leg_it_was_on() {
    use shoal_core::mission::Role;
    use shoal_core::waypoint::WaypointTracker;
    let _g = exclusive();
    let s = Scratch::new("lawnmower");
    let mission = "configs/safety/lawnmower-crossing.toml";
    let port = free_port();
    let child = up(mission, &s.path("up"), port, "20");
    // Kill the leader's agent once its navigation shows it on the run home: after the
    // survey, by the first lane, south of n = 85.
    runtime().block_on(async {
        let session = client(port).await;
        let sub = session.declare_subscriber("shoal/auv1/nav").await.unwrap();
        let mut last = serde_json::Value::Null;
        loop {
            let sample = tokio::time::timeout(Duration::from_secs(20), sub.recv_async())
                .await
                .unwrap_or_else(|_| panic!("the leader never ran home; last nav {last}"))
                .unwrap();
            last = serde_json::from_str(&sample.payload().try_to_string().unwrap()).unwrap();
            let (t, e, north) = (
                last["t_s"].as_f64().unwrap(),
                last["e_m"].as_f64().unwrap(),
                last["n_m"].as_f64().unwrap(),
            );
            if t > 300.0 && e.abs() < 10.0 && north < 85.0 {
                kill(
                    wait_for_pid(port, "agent --vehicle auv1 ", Duration::from_secs(5)),
                    Signal::SIGKILL,
                );
                break;
            }
        }
        session.close().await.unwrap();
    });
    let o = wait_up(child, &s.path("up"), Duration::from_secs(120));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sum = summary(&s.path("up"));
    assert_eq!(sum["restarts"]["agent-auv1"].as_u64(), Some(1), "{sum}");
    // When it resumed, and from what (its log says; a start slowed past the mission's
    // first second by a loaded machine is a resume from geometry, at the start).
    let log = fs::read_to_string(s.path("up/logs/agent-auv1.log")).unwrap();
    let line = log
        .lines()
        .find(|l| l.contains("resuming mid-mission at") && l.contains("persisted progress"))
        .unwrap_or_else(|| panic!("never resumed from its progress: {log}"));
    assert!(line.contains("(steering to waypoint 7 of 7"), "{line}");
    let t_resume: f64 = line
        .split("resuming mid-mission at ")
        .nth(1)
        .and_then(|r| r.split(" s ").next())
        .and_then(|x| x.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    // The leader's track from the run record.
    let trace = fs::read_to_string(s.path("up/trace.csv")).unwrap();
    let track: Vec<(f64, f64, f64)> = trace
        .lines()
        .filter(|l| l.contains(",auv1,"))
        .map(|l| {
            let f: Vec<f64> = l
                .split(',')
                .enumerate()
                .filter(|(i, _)| [0, 2, 3].contains(i))
                .map(|(_, x)| x.parse().unwrap())
                .collect();
            (f[0], f[1], f[2])
        })
        .collect();
    let after: Vec<_> = track.iter().filter(|p| p.0 >= t_resume - 1e-6).collect();
    let &&(_, e0, n0) = after.first().expect("samples after the restart");
    // Resumed on the run home, where the nearest leg is the first lane's (north).
    assert!(
        e0.abs() < 12.0 && (10.0..90.0).contains(&n0),
        "resumed at ({e0}, {n0})"
    );
    let m = shoal_core::Mission::parse(&fs::read_to_string(root().join(mission)).unwrap()).unwrap();
    let Role::Leader(plan) = &m.vehicles[0].role else {
        panic!("auv1 leads")
    };
    let nearest = WaypointTracker::resume(
        plan,
        m.vehicles[0].start.pos,
        shoal_core::Point::new(e0, n0),
    );
    assert_eq!(
        nearest.index(),
        0,
        "geometry would take the first lane here"
    );
    // It went on south, never back up the first lane, and reached home.
    let north_most = after.iter().map(|p| p.2).fold(f64::NEG_INFINITY, f64::max);
    assert!(
        north_most < n0 + 5.0,
        "turned back north to {north_most} m from {n0} m"
    );
    let home = after
        .iter()
        .map(|p| p.1.hypot(p.2))
        .fold(f64::INFINITY, f64::min);
    assert!(home < 6.0, "closest to the last waypoint (0, 0): {home} m");
    eprintln!(
        "resumed at {t_resume} s at ({e0:.1}, {n0:.1}); northmost after {north_most:.1} m; \
         closest to (0, 0) {home:.2} m; safety {}",
        sum["safety"]
    );
    assert_no_process_left(port);
}

#[test]
fn sigint_stops_every_process_and_exits_130() {
    let _g = exclusive();
    let s = Scratch::new("sigint");
    let port = free_port();
    let child = up(
        "configs/paper/fig2-constrained.toml",
        &s.path("up"),
        port,
        "5",
    );
    wait_for_pid(port, "channel-sim ", Duration::from_secs(10));
    std::thread::sleep(Duration::from_secs(2));
    kill(child.id() as i32, Signal::SIGINT);
    let o = wait_up(child, &s.path("up"), Duration::from_secs(30));
    assert_eq!(
        o.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_no_process_left(port);
    // What it recorded is in partial/, its summary marked as such; nothing in the run
    // folder itself.
    let sum = summary(&s.path("up/partial"));
    assert_eq!(sum["partial"], true, "{sum}");
    assert!(s.path("up/partial/trace.csv").is_file());
    assert!(!s.path("up/summary.json").exists());
}

/// Rows of a streamed file that were written whole (a killed writer may have left the
/// last one unfinished).
fn whole_lines(text: &str) -> Vec<&str> {
    let mut lines: Vec<&str> = text.split_inclusive('\n').collect();
    if lines.last().is_some_and(|l| !l.ends_with('\n')) {
        lines.pop();
    }
    lines
        .into_iter()
        .map(|l| l.trim_end_matches('\n'))
        .collect()
}

#[test]
fn a_killed_shoal_up_leaves_its_record_so_far_and_the_earlier_run_untouched() {
    let _g = exclusive();
    let s = Scratch::new("sigkill");
    let mission = "configs/paper/fig2-constrained.toml";
    let out = s.path("up");
    // An earlier, complete run in the same folder.
    sim(mission, &out);
    let files = [
        "summary.json",
        "trace.csv",
        "events.jsonl",
        "run.mcap",
        "errors.svg",
    ];
    let before: Vec<Vec<u8>> = files
        .iter()
        .map(|f| fs::read(out.join(f)).unwrap())
        .collect();
    let port = free_port();
    let child = up(mission, &out, port, "20");
    wait_for_pid(port, "channel-sim ", Duration::from_secs(10));
    // Mission time 0 is 2 s after the children start; half of its 420 s at warp 20 is
    // 10.5 s later.
    std::thread::sleep(Duration::from_millis(12_500));
    kill(child.id() as i32, Signal::SIGKILL);
    let o = wait_up(child, &out, Duration::from_secs(10));
    assert_eq!(o.status.signal(), Some(9));
    // Its children go by themselves.
    assert_no_process_left(port);
    for (f, b) in files.iter().zip(&before) {
        assert!(
            &fs::read(out.join(f)).unwrap() == b,
            "{f}: the earlier run's was changed"
        );
    }
    // At least the first 40 % of the mission in the trace, every row whole but maybe
    // the last, and in the events (the exchange every 20 s: the last at most a period
    // before that).
    let trace = fs::read_to_string(out.join("partial/trace.csv")).unwrap();
    let rows = whole_lines(&trace);
    assert!(rows[0].starts_with("t_s,id,"), "{}", rows[0]);
    let last_t: f64 = rows
        .last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(last_t >= 0.4 * 420.0, "the trace ends at {last_t} s");
    for r in &rows[1..] {
        assert_eq!(r.split(',').count(), 9, "{r}");
    }
    let events = fs::read_to_string(out.join("partial/events.jsonl")).unwrap();
    let last_event = whole_lines(&events)
        .iter()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["t_s"]
                .as_f64()
                .unwrap()
        })
        .fold(0.0, f64::max);
    assert!(
        last_event >= 0.4 * 420.0 - 20.0,
        "the events end at {last_event} s"
    );
    // And run.mcap has them too, written as they were heard: the link events and the
    // exchanges drawn (up to the last chunk the kill let out).
    let bytes = fs::read(out.join("partial/run.mcap")).unwrap();
    let mut topics = std::collections::BTreeMap::<String, usize>::new();
    let stream =
        mcap::MessageStream::new_with_options(&bytes, mcap::read::Options::IgnoreEndMagic.into())
            .unwrap();
    for m in stream {
        // The chunk the kill cut short ends it.
        let Ok(m) = m else { break };
        *topics.entry(m.channel.topic.clone()).or_default() += 1;
    }
    for topic in ["/shoal/auv2/nav", "/shoal/link", "/shoal/exchanges"] {
        assert!(topics.get(topic) > Some(&0), "no {topic} in {topics:?}");
    }
    assert!(out.join("partial/logs/agent-auv2.log").is_file());
}

#[test]
fn up_rejects_bad_input_before_starting_anything() {
    let _g = exclusive();
    let s = Scratch::new("upbad");
    let out = s.path("out");
    for args in [
        vec!["up", "no/such.toml", "--out", out.to_str().unwrap()],
        vec![
            "up",
            "configs/chain-5.toml",
            "--warp",
            "0",
            "--out",
            out.to_str().unwrap(),
        ],
        vec![
            "up",
            "configs/chain-5.toml",
            "--listen",
            "127.0.0.1:1",
            "--out",
            out.to_str().unwrap(),
        ],
    ] {
        let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args(&args)
            .current_dir(root())
            .output()
            .unwrap();
        assert_eq!(
            o.status.code(),
            Some(2),
            "{args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(!out.exists());
    }
    // A set is checked as `shoal sim --set` checks it, the field it wrote named.
    assert_refuses(
        "up",
        "configs/chain-5.toml",
        &s,
        &[
        (
            "duration_s=200",
            "configs/chain-5.toml with --set duration_s=200: metrics.settle_s: must be less than duration_s",
        ),
        (
            "vehicle.auv9.speed_mps=2",
            "--set vehicle.auv9.speed_mps=2",
        ),
        ("duration_s", "--set duration_s: expected KEY=VALUE"),
        ],
    );
    for bin in [env!("CARGO_BIN_EXE_agent"), env!("CARGO_BIN_EXE_gateway")] {
        let o = Command::new(bin)
            .args(["--mission", "configs/chain-5.toml", "--vehicle", "auv9"])
            .current_dir(root())
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&o.stderr).contains("no vehicle \"auv9\""));
    }
    // A state folder that is a file, or no folder at all.
    for dir in ["Cargo.toml", ""] {
        let o = Command::new(env!("CARGO_BIN_EXE_agent"))
            .args(["--mission", "configs/chain-5.toml", "--vehicle", "auv1"])
            .args(["--state-dir", dir])
            .current_dir(root())
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "--state-dir {dir:?}");
        assert!(String::from_utf8_lossy(&o.stderr).contains("--state-dir"));
    }
    let o = Command::new(env!("CARGO_BIN_EXE_gateway"))
        .args([
            "--mission",
            "configs/chain-5.toml",
            "--vehicle",
            "auv1",
            "--link",
            "carrier-pigeon",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn every_binary_has_help_version_and_interface() {
    let _g = shared();
    for (bin, args) in [
        (
            env!("CARGO_BIN_EXE_agent"),
            vec![
                "--mission",
                "configs/chain-5.toml",
                "--vehicle",
                "auv2",
                "--interface",
            ],
        ),
        (
            env!("CARGO_BIN_EXE_gateway"),
            vec![
                "--mission",
                "configs/chain-5.toml",
                "--vehicle",
                "auv2",
                "--interface",
            ],
        ),
        (
            env!("CARGO_BIN_EXE_channel-sim"),
            vec!["--mission", "configs/chain-5.toml", "--interface"],
        ),
        (
            env!("CARGO_BIN_EXE_uwm2000-emu"),
            vec![
                "--mission",
                "configs/chain-5.toml",
                "--vehicle",
                "auv2",
                "--path",
                "/tmp/x",
                "--interface",
            ],
        ),
    ] {
        let o = Command::new(bin)
            .args(&args)
            .current_dir(root())
            .output()
            .unwrap();
        assert!(o.status.success());
        let out = String::from_utf8_lossy(&o.stdout);
        assert!(
            out.contains("subscribes:") && out.contains("publishes"),
            "{out}"
        );
        for flag in ["--help", "--version"] {
            let o = Command::new(bin).arg(flag).output().unwrap();
            assert!(o.status.success() && !o.stdout.is_empty(), "{bin} {flag}");
        }
    }
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["router", "--help"])
        .output()
        .unwrap();
    assert!(o.status.success() && String::from_utf8_lossy(&o.stdout).contains("--zenoh"));
    let o = Command::new(env!("CARGO_BIN_EXE_agent"))
        .args([
            "--mission",
            "configs/chain-5.toml",
            "--vehicle",
            "auv2",
            "--interface",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("shoal/auv2/setpoint"));
}

/// A process this test started, killed and reaped however the test ends.
struct Reaped(std::process::Child);
impl Drop for Reaped {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// `shoal router` on a generated config moved onto this run's ports.
fn router_on(dir: &std::path::Path, host: &str, moves: &[(String, String)]) -> Reaped {
    let mut cfg = fs::read_to_string(dir.join(format!("{host}.json5"))).unwrap();
    for (from, to) in moves {
        assert!(cfg.contains(from.as_str()), "{host}.json5 has no {from}");
        cfg = cfg.replace(from.as_str(), to);
    }
    let file = dir.join(format!("{host}-run.json5"));
    fs::write(&file, cfg).unwrap();
    let log = dir.join(format!("{host}-run.log"));
    Reaped(
        Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args(["router", "--zenoh", file.to_str().unwrap()])
            .stdout(fs::File::create(&log).unwrap())
            .stderr(fs::File::create(log.with_extension("err")).unwrap())
            .spawn()
            .unwrap(),
    )
}

fn wait_listening(addr: &str) {
    let t0 = Instant::now();
    while std::net::TcpStream::connect(addr).is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "nothing listens on {addr}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// A TLS client of `tls/ADDR` showing fleet certificate `cert` (None: no certificate).
async fn tls_client(
    dir: &std::path::Path,
    ep: &str,
    cert: Option<&str>,
) -> zenoh::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"{ep}\"]"))
        .unwrap();
    c.insert_json5("connect/timeout_ms", "3000").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    let path = |f: &str| format!("\"{}\"", dir.join(f).display());
    c.insert_json5("transport/link/tls/root_ca_certificate", &path("ca.pem"))
        .unwrap();
    if let Some(n) = cert {
        // Zenoh presents a client certificate only with mTLS on the connecting side too.
        c.insert_json5("transport/link/tls/enable_mtls", "true")
            .unwrap();
        c.insert_json5(
            "transport/link/tls/connect_certificate",
            &path(&format!("{n}.pem")),
        )
        .unwrap();
        c.insert_json5(
            "transport/link/tls/connect_private_key",
            &path(&format!("{n}.key")),
        )
        .unwrap();
    }
    zenoh::open(c).await
}

/// Every sample a subscriber holds now, as (key, payload).
fn drain(
    s: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
) -> Vec<(String, String)> {
    let mut out = Vec::new();
    while let Ok(Some(x)) = s.try_recv() {
        let p = x
            .payload()
            .try_to_string()
            .map(|c| c.into_owned())
            .unwrap_or_default();
        out.push((x.key_expr().as_str().to_string(), p));
    }
    out
}

/// A fleet from `shoal fleet init` on loopback addresses: the vehicle router admits the
/// shore's certificate to its telemetry and to putting an abort only, keeps state,
/// received and acoustic on the vehicle, lets nobody off it steer it otherwise, and
/// refuses plain TCP and certificate-less TLS on its external endpoint. Positive
/// controls first, so an absence means a denial.
#[test]
fn lake_trial_access_control_keeps_state_off_the_ip_link() {
    let _g = exclusive();
    let s = Scratch::new("lake-acl");
    let dir = s.path("fleet");
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["fleet", "init", dir.to_str().unwrap()])
        .args(["--vehicle", "auv1=127.0.0.11", "--shore", "127.0.0.12"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The generated files use fixed ports; this run gets its own.
    let (local, tls, shore_local) = (free_port(), free_port(), free_port());
    let local_ep = format!("tcp/127.0.0.1:{local}");
    let tls_ep = format!("tls/127.0.0.11:{tls}");
    // (QUIC is UDP: the TCP port just taken is as good as any.)
    let quic_ep = format!("quic/127.0.0.11:{tls}");
    let _vehicle = router_on(
        &dir,
        "auv1",
        &[
            ("tcp/127.0.0.1:7447".into(), local_ep.clone()),
            ("tls/127.0.0.11:7447".into(), tls_ep.clone()),
            ("quic/127.0.0.11:7447".into(), quic_ep.clone()),
        ],
    );
    wait_listening(&format!("127.0.0.1:{local}"));
    wait_listening(&format!("127.0.0.11:{tls}"));
    let _shore_router = router_on(
        &dir,
        "shore",
        &[
            (
                "tcp/127.0.0.1:7447".into(),
                format!("tcp/127.0.0.1:{shore_local}"),
            ),
            ("quic/127.0.0.11:7447".into(), quic_ep.clone()),
        ],
    );
    wait_listening(&format!("127.0.0.1:{shore_local}"));

    runtime().block_on(async {
        // No TLS, or TLS without a fleet certificate: no session at all.
        let mut plain = zenoh::Config::default();
        plain.insert_json5("mode", "\"client\"").unwrap();
        plain
            .insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.11:{tls}\"]"))
            .unwrap();
        plain.insert_json5("connect/timeout_ms", "3000").unwrap();
        plain
            .insert_json5("scouting/multicast/enabled", "false")
            .unwrap();
        assert!(zenoh::open(plain).await.is_err(), "plain TCP got in");
        assert!(
            tls_client(&dir, &tls_ep, None).await.is_err(),
            "TLS without a client certificate got in"
        );

        let onboard = client(local).await;
        let onboard2 = client(local).await;
        let shore = tls_client(&dir, &tls_ep, Some("shore")).await.unwrap();
        let shore_tool = client(shore_local).await;

        let vehicle_keys = [
            "shoal/auv1/setpoint",
            "shoal/auv1/nav",
            "shoal/auv1/state",
            "shoal/auv1/received",
            "shoal/auv1/acoustic/rx",
        ];
        let mut on_vehicle = Vec::new();
        for k in vehicle_keys {
            on_vehicle.push(onboard2.declare_subscriber(k).await.unwrap());
        }
        let shore_nav = shore.declare_subscriber("shoal/auv1/nav").await.unwrap();
        let shore_state = shore.declare_subscriber("shoal/auv1/state").await.unwrap();
        let shore_received = shore
            .declare_subscriber("shoal/auv1/received")
            .await
            .unwrap();
        let tool_nav = shore_tool
            .declare_subscriber("shoal/auv1/nav")
            .await
            .unwrap();

        // Positive controls: on the vehicle every key flows between its processes, and
        // the shore's certificate (directly, and through the shore router) reads nav.
        let t0 = Instant::now();
        let (mut local_ok, mut shore_ok, mut tool_ok) = (false, false, false);
        while !(local_ok && shore_ok && tool_ok) {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "no route: on board {local_ok}, shore {shore_ok}, shore router {tool_ok}"
            );
            for k in vehicle_keys {
                onboard.put(k, "{\"t_s\":1}").await.unwrap();
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
            local_ok |= on_vehicle.iter().all(|s| !drain(s).is_empty());
            shore_ok |= !drain(&shore_nav).is_empty();
            tool_ok |= !drain(&tool_nav).is_empty();
        }
        // The shore's subscriptions to state and received were refused: the vehicle
        // put them all along and none arrived.
        assert_eq!(drain(&shore_state), vec![], "the shore read state");
        assert_eq!(drain(&shore_received), vec![], "the shore read received");

        // The shore tries to steer the vehicle and to forge its states.
        for s in &on_vehicle {
            drain(s);
        }
        for _ in 0..5 {
            for k in vehicle_keys {
                shore.put(k, "forged").await.unwrap();
                shore_tool.put(k, "forged").await.unwrap();
            }
            onboard.put("shoal/auv1/state", "{}").await.unwrap();
            onboard.put("shoal/auv1/received", "{}").await.unwrap();
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        tokio::time::sleep(Duration::from_millis(1000)).await;
        for (k, s) in vehicle_keys.iter().zip(&on_vehicle) {
            let forged: Vec<_> = drain(s).into_iter().filter(|x| x.1 == "forged").collect();
            assert_eq!(forged, vec![], "the shore put {k} on the vehicle");
        }
        // (The shore session hears its own puts; the vehicle's never reach it.)
        let from_vehicle = |s| -> Vec<(String, String)> {
            drain(s).into_iter().filter(|x| x.1 != "forged").collect()
        };
        assert_eq!(from_vehicle(&shore_state), vec![], "the shore read state");
        assert_eq!(
            from_vehicle(&shore_received),
            vec![],
            "the shore read received"
        );

        // The one thing the shore may put: an abort. Its certificate, straight to the
        // vehicle, and `shoal abort` on the shore host through the shore router; the
        // vehicle's own abort puts never reach the shore.
        let abort_sub = onboard2.declare_subscriber("shoal/auv1/abort").await.unwrap();
        let shore_abort = shore.declare_subscriber("shoal/auv1/abort").await.unwrap();
        let t0 = Instant::now();
        loop {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "the shore's abort never reached the vehicle"
            );
            shore.put("shoal/auv1/abort", "{\"reason\":\"cert\"}").await.unwrap();
            tokio::time::sleep(Duration::from_millis(200)).await;
            if drain(&abort_sub).iter().any(|x| x.1.contains("cert")) {
                break;
            }
        }
        let shore_ep = format!("tcp/127.0.0.1:{shore_local}");
        let o = tokio::process::Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args(["abort", "--connect", &shore_ep, "--vehicle", "auv1"])
            .output()
            .await
            .unwrap();
        assert!(o.status.success(), "{o:?}");
        // With the shore's certificate in a client config of its own, straight to the
        // vehicle's router.
        let client_cfg = dir.join("shore-client.json5");
        fs::write(
            &client_cfg,
            format!(
                "{{ mode: \"client\", connect: {{ endpoints: [\"{tls_ep}\"], timeout_ms: 5000 }},\n\
                 transport: {{ link: {{ tls: {{ root_ca_certificate: \"ca.pem\", enable_mtls: true,\n\
                 connect_certificate: \"shore.pem\", connect_private_key: \"shore.key\" }} }} }} }}\n"
            ),
        )
        .unwrap();
        let o = tokio::process::Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args(["abort", "--zenoh", client_cfg.to_str().unwrap()])
            .args(["--vehicle", "auv1", "--reason", "direct"])
            .output()
            .await
            .unwrap();
        assert!(o.status.success(), "{o:?}");
        tokio::time::sleep(Duration::from_millis(500)).await;
        let got: Vec<String> = drain(&abort_sub).into_iter().map(|x| x.1).collect();
        assert!(
            got.iter().any(|p| p.contains("\"operator\"")),
            "shoal abort via the shore router: {got:?}"
        );
        assert!(
            got.iter().any(|p| p.contains("\"direct\"")),
            "shoal abort with the shore's certificate: {got:?}"
        );
        drain(&shore_abort);
        for _ in 0..5 {
            onboard.put("shoal/auv1/abort", "onboard").await.unwrap();
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
        assert!(
            drain(&abort_sub).iter().any(|x| x.1 == "onboard"),
            "on board, the key flows"
        );
        let leaked: Vec<_> = drain(&shore_abort)
            .into_iter()
            .filter(|x| x.1 == "onboard")
            .collect();
        assert_eq!(leaked, vec![], "the shore read the vehicle's abort key");

        for z in [onboard, onboard2, shore, shore_tool] {
            z.close().await.unwrap();
        }
    });
}

/// With `--water`, the vehicle router lets the water host's certificate be the simulated
/// world, and nothing more: it puts nav and acoustic/rx and reads setpoint and
/// acoustic/tx, but cannot read state or formation nor put setpoint or received.
#[test]
fn a_water_host_drives_the_simulated_world_and_nothing_else() {
    let _g = exclusive();
    let s = Scratch::new("water-acl");
    let dir = s.path("fleet");
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["fleet", "init", dir.to_str().unwrap()])
        .args(["--vehicle", "auv1=127.0.0.11", "--shore", "127.0.0.12"])
        .args(["--water", "127.0.0.13"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (local, tls) = (free_port(), free_port());
    let tls_ep = format!("tls/127.0.0.11:{tls}");
    let _vehicle = router_on(
        &dir,
        "auv1",
        &[
            (
                "tcp/127.0.0.1:7447".into(),
                format!("tcp/127.0.0.1:{local}"),
            ),
            ("tls/127.0.0.11:7447".into(), tls_ep.clone()),
            (
                "quic/127.0.0.11:7447".into(),
                format!("quic/127.0.0.11:{tls}"),
            ),
        ],
    );
    wait_listening(&format!("127.0.0.1:{local}"));
    wait_listening(&format!("127.0.0.11:{tls}"));
    runtime().block_on(async {
        let onboard = client(local).await;
        let water = tls_client(&dir, &tls_ep, Some("water")).await.unwrap();
        let sub = |z: &zenoh::Session, k: &'static str| {
            let z = z.clone();
            async move { z.declare_subscriber(k).await.unwrap() }
        };
        let v_nav = sub(&onboard, "shoal/auv1/nav").await;
        let v_rx = sub(&onboard, "shoal/auv1/acoustic/rx").await;
        let v_setpoint = sub(&onboard, "shoal/auv1/setpoint").await;
        let v_received = sub(&onboard, "shoal/auv1/received").await;
        let w_setpoint = sub(&water, "shoal/auv1/setpoint").await;
        let w_tx = sub(&water, "shoal/auv1/acoustic/tx").await;
        let w_state = sub(&water, "shoal/auv1/state").await;
        let w_formation = sub(&water, "shoal/auv1/formation").await;

        // Positive controls: the world's four flows all work.
        let t0 = Instant::now();
        let mut seen = [false; 4];
        while !seen.iter().all(|x| *x) {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "world flows: {seen:?}"
            );
            water.put("shoal/auv1/nav", "world").await.unwrap();
            water.put("shoal/auv1/acoustic/rx", "world").await.unwrap();
            for k in ["setpoint", "acoustic/tx", "state", "formation"] {
                onboard
                    .put(format!("shoal/auv1/{k}"), "vehicle")
                    .await
                    .unwrap();
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
            let world = |s| drain(s).iter().any(|x| x.1 == "world");
            let vehicle = |s| drain(s).iter().any(|x| x.1 == "vehicle");
            seen[0] |= world(&v_nav);
            seen[1] |= world(&v_rx);
            seen[2] |= vehicle(&w_setpoint);
            seen[3] |= vehicle(&w_tx);
        }
        let vehicle = |s| -> Vec<(String, String)> {
            drain(s).into_iter().filter(|x| x.1 == "vehicle").collect()
        };
        assert_eq!(vehicle(&w_state), vec![], "the water read state");
        assert_eq!(vehicle(&w_formation), vec![], "the water read formation");
        for _ in 0..5 {
            water.put("shoal/auv1/setpoint", "forged").await.unwrap();
            water.put("shoal/auv1/received", "forged").await.unwrap();
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        tokio::time::sleep(Duration::from_millis(1000)).await;
        for (k, s) in [("setpoint", &v_setpoint), ("received", &v_received)] {
            let forged: Vec<_> = drain(s).into_iter().filter(|x| x.1 == "forged").collect();
            assert_eq!(forged, vec![], "the water put {k} on the vehicle");
        }
        onboard.close().await.unwrap();
        water.close().await.unwrap();
    });
}

#[test]
fn the_run_stops_when_the_world_dies() {
    let _g = exclusive();
    let s = Scratch::new("world");
    let port = free_port();
    let child = up(
        "configs/paper/fig2-constrained.toml",
        &s.path("up"),
        port,
        "5",
    );
    let pid = wait_for_pid(port, "channel-sim ", Duration::from_secs(10));
    std::thread::sleep(Duration::from_secs(2));
    kill(pid, Signal::SIGKILL);
    let o = wait_up(child, &s.path("up"), Duration::from_secs(30));
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("channel-sim (the simulated world) died"),
        "{err}"
    );
    assert!(
        run_pids(port, "channel-sim ").is_empty(),
        "channel-sim is not restarted"
    );
    assert_no_process_left(port);
}

/// Forged and faulty inputs under `shoal up`, each from a client on the run's router (a
/// process on the vehicle, or anything that got past its access control): a frame with a
/// valid tag and a source the mission does not have, a frame stamped an hour ahead, one
/// heard an hour ahead, a state an hour ahead handed straight to an agent, 10 MB
/// payloads, and a navigation feed that stops. Every process runs on (no restart, the
/// run completes) and each is counted in `summary.json`'s `faults`.
#[test]
fn forged_and_faulty_inputs_are_counted_and_every_process_runs_on() {
    use shoal_core::bus::Batch;
    use shoal_core::geometry::Point;
    use shoal_core::record::FrameKind;
    use shoal_core::state::SharedState;
    use shoal_core::topics::{AcousticMsg, StateMsg};
    use shoal_gateway::{Codec, FleetKey, LinkKey};

    let _g = exclusive();
    let s = Scratch::new("faults");
    let mission = "configs/tdma-3.toml";
    let warp = 20.0;
    let port = free_port();
    let child = up(mission, &s.path("up"), port, "20");
    let gw = wait_for_pid(port, "gateway --vehicle auv2 ", Duration::from_secs(10));
    let cmdline = fs::read(format!("/proc/{gw}/cmdline")).unwrap();
    let args: Vec<String> = String::from_utf8_lossy(&cmdline)
        .split('\0')
        .map(String::from)
        .collect();
    let epoch: f64 = args[args.iter().position(|a| a == "--epoch").unwrap() + 1]
        .parse()
        .unwrap();
    // The run's own link key: the committed test key, this mission, this epoch.
    let fleet = FleetKey::parse(&fs::read_to_string(root().join("configs/keys/test.key")).unwrap())
        .unwrap();
    let text = fs::read_to_string(root().join(mission)).unwrap();
    let codec = Codec::new(Some(LinkKey::derive(&fleet, &text, epoch.floor() as u64)));
    let now = || {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_secs_f64();
        (wall - epoch) * warp
    };
    let state = |src: u16, t_fix_s: f64| SharedState {
        src,
        seq: 1,
        t_fix_s,
        pos: Point::new(0.0, 0.0),
        heading: 0.0,
        speed_mps: 1.5,
        frame_angle: 0.0,
        depth_m: 0.0,
        sd_m: 0.0,
    };
    runtime().block_on(async {
        let z = client(port).await;
        // Between TDMA slots (deliveries near 0, 6.7 and 13.3 s of each 20 s), so the
        // world has no batch of its own at that tick.
        while !(100.0..300.0).contains(&now()) || !(3.0..5.0).contains(&(now() % 20.0)) {
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let k = (now() / 0.1).round() as u64 + 5;
        let t = k as f64 * 0.1;
        let heard = |t_s: f64, s: &SharedState| AcousticMsg {
            t_s,
            src: "auv1".into(),
            dst: Some("auv2".into()),
            kind: FrameKind::State,
            seq: s.seq,
            slot: 0,
            hex: hex::encode(codec.encode_state(s)),
            toa_s: None,
        };
        let water = Batch::new(
            k,
            vec![
                heard(t, &state(7, t)),
                heard(t, &state(0, t + 3600.0)),
                heard(t + 3600.0, &state(0, t)),
            ],
        );
        z.put(
            "shoal/auv2/acoustic/rx",
            serde_json::to_string(&water).unwrap(),
        )
        .await
        .unwrap();
        let received = Batch::new(k, vec![StateMsg::new(&state(0, t + 3600.0), "auv1")]);
        z.put(
            "shoal/auv2/received",
            serde_json::to_string(&received).unwrap(),
        )
        .await
        .unwrap();
        let big = vec![b' '; 10 << 20];
        for key in [
            "shoal/auv2/nav",
            "shoal/auv2/received",
            "shoal/auv2/acoustic/rx",
        ] {
            // The router refuses it (over 1 MiB), and were it delivered the process
            // would skip it unread (over 64 KiB).
            let _ = z.put(key, big.clone()).await;
        }
        z.close().await.unwrap();
    });
    // The world hangs for one wall second (20 mission seconds): every agent's
    // navigation stops moving.
    let world = wait_for_pid(port, "channel-sim", Duration::from_secs(5));
    kill(world, Signal::SIGSTOP);
    std::thread::sleep(Duration::from_secs(1));
    kill(world, Signal::SIGCONT);

    let o = wait_up(child, &s.path("up"), Duration::from_secs(180));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sum = summary(&s.path("up"));
    assert!(sum.get("restarts").is_none(), "a process died: {sum}");
    let f = &sum["faults"]["auv2"];
    let frames = &f["rejected_frames"];
    assert_eq!(frames["unknown-source"], 1, "{f}");
    assert_eq!(frames["future"], 1, "{f}");
    assert!(frames["replay"].as_u64().unwrap() >= 1, "{f}");
    assert_eq!(f["rejected_states"], 1, "{f}");
    for id in ["auv2", "auv3"] {
        let stale = sum["faults"][id]["nav_stale_s"].as_f64().unwrap();
        assert!(stale > 0.0, "{id}: {}", sum["faults"]);
    }
    // Nothing else was refused anywhere.
    let auv3 = &sum["faults"]["auv3"]["rejected_frames"];
    assert_eq!(auv3["unknown-source"], 0, "{auv3}");
    assert_eq!(auv3["future"], 0, "{auv3}");
    // The events say what was dropped, and why.
    let events = fs::read_to_string(s.path("up/events.jsonl")).unwrap();
    for reason in ["unknown-source", "future"] {
        assert!(
            events.contains(&format!("\"reason\":\"{reason}\"")),
            "{reason}"
        );
    }
    assert_no_process_left(port);
}

#[test]
fn the_vehicles_own_records_merge_into_the_runs_metrics() {
    let _g = exclusive();
    let s = Scratch::new("merge");
    let mission = "configs/paper/fig2-constrained.toml";
    let port = free_port();
    let o = wait_up(
        up_with(mission, &s.path("up"), port, "20", &["--record-vehicles"]),
        &s.path("up"),
        Duration::from_secs(120),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_no_process_left(port);
    // Each vehicle's recorder kept its own side: its telemetry, and a run folder.
    for id in ["auv1", "auv2"] {
        let v = s.path(&format!("up/vehicles/{id}"));
        let raw = fs::read_to_string(v.join("telemetry.jsonl")).unwrap();
        assert!(
            raw.lines().count() > 4000,
            "{id}: {} lines",
            raw.lines().count()
        );
        assert!(
            raw.lines().all(|l| l.contains(&format!("\"shoal/{id}/"))),
            "{id}'s recorder took another vehicle's keys"
        );
        assert!(v.join("summary.json").is_file());
    }
    // Merged as the interface writes it, `shoal merge DIR...`: the mission is the one
    // the records kept (mission-as-run.toml).
    assert_eq!(
        fs::read_to_string(s.path("up/vehicles/auv1/mission-as-run.toml")).unwrap(),
        fs::read_to_string(root().join(mission)).unwrap()
    );
    let merged = s.path("merged");
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_shoal"))
        .arg("merge")
        .arg(s.path("up/vehicles/auv1"))
        .arg(s.path("up/vehicles/auv2"))
        .arg("--out")
        .arg(&merged)
        .current_dir(root())
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&st.stderr);
    assert!(st.status.success(), "{said}");
    // Navigation is perfect here, so the world sent no truth, and merge says whose
    // positions it has.
    assert!(said.contains("no truth in these records"), "{said}");
    let (a, b) = (summary(&merged), summary(&s.path("up")));
    for key in ["rms_error_m", "max_error_m", "final_error_m"] {
        let (x, y) = (
            a["followers"]["auv2"][key].as_f64().unwrap(),
            b["followers"]["auv2"][key].as_f64().unwrap(),
        );
        assert!(
            (x - y).abs() <= 1e-3 * y.abs().max(1.0),
            "{key}: merged {x}, run {y}"
        );
    }
    let rows = |d: &std::path::Path| {
        fs::read_to_string(d.join("trace.csv"))
            .unwrap()
            .lines()
            .count()
    };
    assert_eq!(rows(&merged), rows(&s.path("up")));
    // The frames each vehicle sent, from its own gateway's record: the counts the
    // water gave the run.
    for link in ["sent", "delivered"] {
        assert_eq!(
            a["links"]["auv1->auv2"][link], b["links"]["auv1->auv2"][link],
            "{link}: {} against {}",
            a["links"], b["links"]
        );
    }
    assert_eq!(
        a["links"]["auv1->auv2"]["requests"]["sent"],
        b["links"]["auv1->auv2"]["requests"]["sent"]
    );
    assert!(merged.join("run.mcap").is_file() && merged.join("trajectory.svg").is_file());
    // A folder without a record is bad input, and nothing is written.
    fs::create_dir_all(s.path("nothing-here")).unwrap();
    let merge_nothing = |mission: Option<&str>| {
        std::process::Command::new(env!("CARGO_BIN_EXE_shoal"))
            .arg("merge")
            .args(mission)
            .arg(s.path("nothing-here"))
            .arg("--out")
            .arg(s.path("merged2"))
            .current_dir(root())
            .output()
            .unwrap()
    };
    let st = merge_nothing(Some(mission));
    assert_eq!(st.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&st.stderr).contains("telemetry.jsonl"));
    assert!(!s.path("merged2").exists());
    // Without a mission file, a folder that kept none is bad input too.
    let st = merge_nothing(None);
    assert_eq!(st.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&st.stderr).contains("no mission file given"));
    assert!(!s.path("merged2").exists());
    // A path that is not there (a mistyped mission) is named as such.
    let st = std::process::Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["merge", "configs/no-such-mission.toml"])
        .arg(s.path("up/vehicles/auv1"))
        .current_dir(root())
        .output()
        .unwrap();
    assert_eq!(st.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&st.stderr)
        .contains("configs/no-such-mission.toml: no such file or folder"));
}

#[test]
fn a_shore_recorder_stopped_mid_run_keeps_its_record_so_far() {
    let _g = exclusive();
    let s = Scratch::new("record-stop");
    let mission = "configs/paper/fig2-constrained.toml";
    let port = free_port();
    let child = up(mission, &s.path("up"), port, "5");
    wait_for_pid(port, "channel-sim ", Duration::from_secs(10));
    let out = s.path("shore");
    // As the interface writes it: no mission file, the one the run's agents put.
    let rec = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["record", "--warp", "5", "--connect"])
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg("--out")
        .arg(&out)
        .current_dir(root())
        .stdout(fs::File::create(s.path("shore.stdout")).unwrap())
        .stderr(fs::File::create(s.path("shore.stderr")).unwrap())
        .spawn()
        .unwrap();
    std::thread::sleep(Duration::from_secs(8));
    kill(rec.id() as i32, Signal::SIGINT);
    let o = wait_up(rec, &s.path("shore"), Duration::from_secs(20));
    assert_eq!(
        o.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let sum = summary(&out.join("partial"));
    assert_eq!(sum["partial"], true, "{sum}");
    let raw = fs::read_to_string(out.join("partial/telemetry.jsonl")).unwrap();
    // Both vehicles' navigation, and the channel's events, as they came.
    for key in ["shoal/auv1/nav", "shoal/auv2/nav", "shoal/auv2/formation"] {
        assert!(raw.contains(&format!("\"key\":\"{key}\"")), "{key}");
    }
    assert!(!out.join("summary.json").exists(), "nothing promoted");
    // The mission it heard, kept for `shoal merge` and `shoal view`.
    assert_eq!(
        fs::read_to_string(out.join("partial/mission-as-run.toml")).unwrap(),
        fs::read_to_string(root().join(mission)).unwrap()
    );
    kill(child.id() as i32, Signal::SIGINT);
    let _ = wait_up(child, &s.path("up"), Duration::from_secs(30));
    assert_no_process_left(port);
}
