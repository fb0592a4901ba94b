//! Helpers shared by the integration tests that run the real binaries.
#![allow(dead_code)]

use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::sync::{Mutex, RwLock, RwLockReadGuard, RwLockWriteGuard};
use std::time::{Duration, Instant};

/// Which tests may run together in the one test crate: a test that starts a whole system
/// on the mission clock (real-time processes, a browser, namespaces) runs alone,
/// [`exclusive`]; every other test takes [`shared`], so the simulations, sweeps and
/// `--lockstep` runs (which wait for their inputs, never for the clock) that run beside
/// each other never load the two cores under a real-time run.
static SERIAL: RwLock<()> = RwLock::new(());

/// The guard of a test that starts a whole system: no other test runs meanwhile.
pub fn exclusive() -> RwLockWriteGuard<'static, ()> {
    SERIAL.write().unwrap_or_else(|e| e.into_inner())
}

/// The guard of every other test: they run beside each other, never beside an
/// [`exclusive`] one.
pub fn shared() -> RwLockReadGuard<'static, ()> {
    SERIAL.read().unwrap_or_else(|e| e.into_inner())
}

/// `f` on every item, on one thread per core (each typically waits on a `shoal sim`
/// child), in no particular order; a panic in any fails the caller.
pub fn in_parallel<T: Send>(items: Vec<T>, f: impl Fn(T) + Sync) {
    let queue = Mutex::new(items.into_iter());
    let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
    std::thread::scope(|scope| {
        for _ in 0..cores {
            scope.spawn(|| loop {
                let next = queue.lock().unwrap_or_else(|e| e.into_inner()).next();
                match next {
                    Some(item) => f(item),
                    None => break,
                }
            });
        }
    });
}

pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

pub struct Scratch(pub PathBuf);
impl Scratch {
    pub fn new(name: &str) -> Self {
        let p = std::env::temp_dir().join(format!("shoal-it-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&p);
        fs::create_dir_all(&p).unwrap();
        Scratch(p)
    }
    pub fn path(&self, rel: &str) -> PathBuf {
        self.0.join(rel)
    }
}
impl Drop for Scratch {
    /// Removes the folder, except after a failure: its logs are what explains it.
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("kept {} for the failure's logs", self.0.display());
        } else {
            let _ = fs::remove_dir_all(&self.0);
        }
    }
}

/// `--set`s that put a mission that takes shoal's defaults (compass navigation, a 10 %
/// model mismatch) in the paper's world: every vehicle knows where it is and is its
/// model. Guidance is compared there (README "Beyond the paper").
pub const PAPERS_WORLD: [&str; 3] = [
    "navigation.kind=\"perfect\"",
    "vehicle.*.navigation.kind=\"perfect\"",
    "sim.model_mismatch=0.0",
];

/// `shoal COMMAND MISSION --set SET` (`sim` or `up`) for each `(SET, WANT)` of
/// `cases`: each must exit 2 with WANT in its message and make no run folder.
pub fn assert_refuses(command: &str, mission: &str, s: &Scratch, cases: &[(&str, &str)]) {
    for (set, want) in cases {
        let out = s.path("never");
        let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args([command, mission, "--set", set, "--out"])
            .arg(&out)
            .current_dir(root())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{set}: {err}");
        assert!(err.contains(want), "{set}: {err}");
        assert!(!out.exists(), "{set}: a run folder was made");
    }
}

/// `shoal sim MISSION -q --out OUT`, which must succeed: the reference a runtime run is
/// compared with.
pub fn sim(mission: &str, out: &Path) {
    sim_set(mission, out, &[]);
}

/// [`sim`] with `--set KEY=VALUE` for each of `sets`.
pub fn sim_set(mission: &str, out: &Path, sets: &[&str]) {
    let mut c = Command::new(env!("CARGO_BIN_EXE_shoal"));
    c.args(["sim", mission, "-q", "--out"]).arg(out);
    for s in sets {
        c.args(["--set", s]);
    }
    let o = c.current_dir(root()).output().unwrap();
    assert!(
        o.status.success(),
        "shoal sim {mission} {sets:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `shoal up` on a fresh port, not waited for.
pub fn up(mission: &str, out: &Path, port: u16, warp: &str) -> Child {
    up_with(mission, out, port, warp, &[])
}

/// `shoal up` on a fresh port with extra flags, not waited for.
pub fn up_with(mission: &str, out: &Path, port: u16, warp: &str, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args([
            "up",
            mission,
            "--warp",
            warp,
            "--out",
            out.to_str().unwrap(),
        ])
        .args(["--listen", &format!("tcp/127.0.0.1:{port}")])
        .args(extra)
        .current_dir(root())
        // Files, not pipes: an undrained pipe would block a chatty run.
        .stdout(File::create(out.with_extension("stdout")).unwrap())
        .stderr(File::create(out.with_extension("stderr")).unwrap())
        .spawn()
        .unwrap()
}

/// A Zenoh client session to a run's router (multicast scouting off).
pub async fn client(port: u16) -> zenoh::Session {
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", "\"client\"").unwrap();
    c.insert_json5("connect/endpoints", &format!("[\"tcp/127.0.0.1:{port}\"]"))
        .unwrap();
    c.insert_json5("connect/timeout_ms", "10000").unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    zenoh::open(c).await.unwrap()
}

pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

/// Waits for a `shoal up` child started by [`up_with`] for the run folder `out`, killing
/// it after `limit` (a guard against a hung run, not a speed assertion); its output is
/// read back from the files it wrote.
pub fn wait_up(mut c: Child, out: &Path, limit: Duration) -> Output {
    let t0 = Instant::now();
    while c.try_wait().unwrap().is_none() {
        if t0.elapsed() > limit {
            let _ = c.kill();
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let status = c.wait().unwrap();
    Output {
        status,
        stdout: fs::read(out.with_extension("stdout")).unwrap_or_default(),
        stderr: fs::read(out.with_extension("stderr")).unwrap_or_default(),
    }
}

/// Pids of the processes of the run on `port` whose command line contains `pattern`
/// (its children carry `--connect` to that port), read from /proc.
pub fn run_pids(port: u16, pattern: &str) -> Vec<i32> {
    let connect = format!("--connect tcp/127.0.0.1:{port} ");
    let mut pids = Vec::new();
    for entry in fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(raw) = fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let cmd = String::from_utf8_lossy(&raw).replace('\0', " ");
        if cmd.contains(&connect) && cmd.contains(pattern) {
            pids.push(pid);
        }
    }
    pids
}

pub fn kill(pid: i32, sig: nix::sys::signal::Signal) {
    // A pid this test found; if it has exited since, kill(2) fails harmlessly.
    let _ = nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), sig);
}

pub fn wait_for_pid(port: u16, pattern: &str, limit: Duration) -> i32 {
    let t0 = Instant::now();
    loop {
        if let Some(&p) = run_pids(port, pattern).first() {
            return p;
        }
        assert!(t0.elapsed() < limit, "no process matching {pattern}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

pub fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

pub fn rms(s: &serde_json::Value, id: &str) -> f64 {
    s["followers"][id]["rms_error_m"].as_f64().unwrap()
}

pub fn assert_no_process_left(port: u16) {
    // Children exit within moments of their parent; give them a little time.
    let t0 = Instant::now();
    while !run_pids(port, "").is_empty() && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(
        run_pids(port, ""),
        Vec::<i32>::new(),
        "processes of the run left behind"
    );
}

/// A copy of `configs/safety/abort-chain-5.toml` in `dir` (the committed test key named
/// by its absolute path), changed by `edit`.
pub fn abort_scenario(dir: &Path, edit: impl Fn(String) -> String) -> String {
    let text = fs::read_to_string(root().join("configs/safety/abort-chain-5.toml")).unwrap();
    let key = root().join("configs/keys/test.key");
    let text = text.replace(
        "\"../keys/test.key\"",
        &format!("{:?}", key.display().to_string()),
    );
    let file = dir.join("abort.toml");
    fs::write(&file, edit(text)).unwrap();
    file.to_str().unwrap().to_string()
}

/// A Python with the `mcap` package (Foxglove's own reader, independent of the Rust
/// crate that writes `run.mcap`): a virtual environment under the target folder, made
/// once with `pip install mcap` (and `python3` itself installed with apt-get when it is
/// missing and we are root). Panics, loudly, when none can be had.
pub fn python_with_mcap() -> PathBuf {
    static VENV: Mutex<Option<PathBuf>> = Mutex::new(None);
    let mut held = VENV.lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = held.as_ref() {
        return p.clone();
    }
    let venv = Path::new(env!("CARGO_TARGET_TMPDIR")).join("mcap-venv");
    let py = venv.join("bin/python");
    let has_mcap = |py: &Path| {
        Command::new(py)
            .args(["-c", "import mcap.reader"])
            .status()
            .is_ok_and(|s| s.success())
    };
    if !has_mcap(&py) {
        let venv_ok = |venv: &Path| {
            Command::new("python3")
                .args(["-m", "venv", "--clear"])
                .arg(venv)
                .status()
                .is_ok_and(|s| s.success())
        };
        if !venv_ok(&venv) {
            // No python3, or no venv module (Debian splits it out).
            let st = Command::new("apt-get")
                .args(["install", "-y", "-qq", "python3", "python3-venv"])
                .status();
            if !st.is_ok_and(|s| s.success()) {
                let _ = Command::new("apt-get").args(["update", "-qq"]).status();
                let _ = Command::new("apt-get")
                    .args(["install", "-y", "-qq", "python3", "python3-venv"])
                    .status();
            }
            assert!(
                venv_ok(&venv),
                "cannot make a Python virtual environment at {} (python3 with venv is \
                 needed to read run.mcap with the independent reader)",
                venv.display()
            );
        }
        let o = Command::new(&py)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
                "mcap",
            ])
            .output()
            .unwrap();
        assert!(
            o.status.success() && has_mcap(&py),
            "pip install mcap failed:\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    *held = Some(py.clone());
    py
}

/// What Foxglove's Python reader finds in `run.mcap` of run folder `dir`: per topic, its
/// schema name and encoding, its message encoding, its message count, the sum of
/// `e_m` and of `n_m` over its messages (nav topics), and whether every message is
/// JSON; whether the file has its summary section (a complete file), and whether every
/// chunk with messages has its message indexes (Foxglove's indexed reader finds a chunk's messages of
/// a topic through them). Chunk CRCs are checked as the file is read.
pub fn read_mcap(dir: &Path) -> serde_json::Value {
    const SCRIPT: &str = r#"
import json, sys
from mcap.reader import make_reader
topics = {}
with open(sys.argv[1], "rb") as f:
    r = make_reader(f, validate_crcs=True)
    summary = r.get_summary()
    complete = summary is not None
    # The first chunk holds the schemas and channels only (no message, times 0).
    indexed = complete and any(c.message_index_offsets for c in summary.chunk_indexes) and all(
        c.message_index_offsets or c.message_end_time == 0 for c in summary.chunk_indexes)
    for schema, channel, message in r.iter_messages(log_time_order=False):
        t = topics.setdefault(channel.topic, {
            "schema": schema.name if schema else None,
            "schema_encoding": schema.encoding if schema else None,
            "schema_is_json": True,
            "encoding": channel.message_encoding,
            "count": 0, "e_sum": 0.0, "n_sum": 0.0, "json": True,
            "entities": 0, "lines": 0,
        })
        if schema is not None:
            try:
                json.loads(schema.data)
            except ValueError:
                t["schema_is_json"] = False
        t["count"] += 1
        try:
            m = json.loads(message.data)
        except ValueError:
            t["json"] = False
            continue
        if "e_m" in m:
            t["e_sum"] += m["e_m"]
            t["n_sum"] += m["n_m"]
        for e in m.get("entities", []):
            t["entities"] += 1
            t["lines"] += sum(len(l["points"]) == 2 for l in e.get("lines", []))
print(json.dumps({"complete": complete, "indexed": indexed, "topics": topics}))
"#;
    let o = Command::new(python_with_mcap())
        .args(["-c", SCRIPT])
        .arg(dir.join("run.mcap"))
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "the mcap reader failed on {}:\n{}",
        dir.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).unwrap()
}

/// Checks run folder `dir`'s `run.mcap` against its `trace.csv` and `events.jsonl`
/// with the independent reader: a nav message per trace row of each vehicle (and the
/// same positions), a formation error per follower row, a link message per event, and
/// with an origin a location fix per vehicle and second, as the scene has, and a line
/// per directed link and second with a frame received or lost on the exchanges.
/// A setpoint per trace row of each vehicle and a gateway status per second with
/// `all_setpoints` (`shoal sim`, a lockstep run; a real-time run may also draw a late
/// link in an update of its own), at least 90 % of them otherwise (a
/// real-time run's ticks that were filled for lack of a late message have none).
pub fn assert_mcap_matches_run(dir: &Path, has_origin: bool, all_setpoints: bool) {
    let r = read_mcap(dir);
    assert_eq!(r["complete"], true, "{}: no summary section", dir.display());
    assert_eq!(
        r["indexed"],
        true,
        "{}: a chunk without message indexes",
        dir.display()
    );
    let topics = r["topics"].as_object().unwrap();
    let topic = |name: &str| {
        topics
            .get(name)
            .unwrap_or_else(|| panic!("{}: no {name} in run.mcap", dir.display()))
    };
    let trace = fs::read_to_string(dir.join("trace.csv")).unwrap();
    let mut rows: std::collections::BTreeMap<String, (u64, u64, f64, f64)> = Default::default();
    let mut times = std::collections::BTreeSet::new();
    for line in trace.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let r = rows.entry(f[1].to_string()).or_default();
        r.0 += 1;
        r.1 += u64::from(!f[6].is_empty());
        r.2 += f[2].parse::<f64>().unwrap();
        r.3 += f[3].parse::<f64>().unwrap();
        times.insert(f[0].to_string());
    }
    assert!(!rows.is_empty());
    for t in topics.values() {
        assert_eq!(t["encoding"], "json", "{t}");
        assert_eq!(t["schema_encoding"], "jsonschema", "{t}");
        assert_eq!(t["schema_is_json"], true, "{t}");
        assert_eq!(t["json"], true, "{t}");
    }
    let seconds = times.iter().filter(|t| t.ends_with(".000")).count() as u64;
    for (id, (n, errors, e, nn)) in &rows {
        let nav = topic(&format!("/shoal/{id}/nav"));
        assert_eq!(nav["schema"], "shoal.Nav");
        assert_eq!(nav["count"], *n, "{id}: nav messages against trace rows");
        // Each number is to the millimetre in both.
        let slack = 0.0011 * *n as f64;
        assert!(
            (nav["e_sum"].as_f64().unwrap() - e).abs() < slack,
            "{id}: e_m"
        );
        assert!(
            (nav["n_sum"].as_f64().unwrap() - nn).abs() < slack,
            "{id}: n_m"
        );
        let sp = topic(&format!("/shoal/{id}/setpoint"));
        assert_eq!(sp["schema"], "shoal.Setpoint");
        let got = sp["count"].as_u64().unwrap();
        if all_setpoints {
            assert_eq!(got, *n, "{id}: setpoints against trace rows");
        } else {
            assert!(
                got <= *n && 10 * got >= 9 * *n,
                "{id}: {got} setpoints, {n} rows"
            );
        }
        // The gateway's status once a second (trace rows at whole seconds).
        let gs = topic(&format!("/shoal/{id}/gateway_status"));
        assert_eq!(gs["schema"], "shoal.GatewayStatus");
        let got = gs["count"].as_u64().unwrap();
        if all_setpoints {
            assert_eq!(got, seconds, "{id}: a gateway status per second");
        } else {
            assert!(
                got <= seconds && 10 * got >= 9 * seconds,
                "{id}: {got} statuses"
            );
        }
        let fe = topics.get(&format!("/shoal/{id}/formation_error"));
        if *errors > 0 {
            let fe = fe.unwrap();
            assert_eq!(fe["schema"], "shoal.FormationError");
            assert_eq!(
                fe["count"], *errors,
                "{id}: formation errors against trace rows"
            );
        } else {
            assert!(fe.is_none(), "{id} is a leader");
        }
        let loc = topics.get(&format!("/shoal/{id}/location"));
        if has_origin {
            let loc = loc.unwrap();
            assert_eq!(loc["schema"], "foxglove.LocationFix");
            assert_eq!(loc["count"], seconds, "{id}: a fix per second");
        } else {
            assert!(loc.is_none(), "no origin, no location");
        }
    }
    // Where each navigation put its vehicle, beside the truth: a message per trace row
    // with a navigation (a vehicle whose navigation is not perfect).
    let header: Vec<&str> = trace.lines().next().unwrap().split(',').collect();
    if let Some(col) = header.iter().position(|c| *c == "nav_e_m") {
        let mut beliefs: std::collections::BTreeMap<&str, (u64, f64)> = Default::default();
        for line in trace.lines().skip(1) {
            let f: Vec<&str> = line.split(',').collect();
            if !f[col].is_empty() {
                let b = beliefs.entry(f[1]).or_default();
                b.0 += 1;
                b.1 += f[col].parse::<f64>().unwrap();
            }
        }
        assert!(
            !beliefs.is_empty(),
            "{}: no navigation in the trace",
            dir.display()
        );
        for (id, (n, e)) in beliefs {
            let b = topic(&format!("/shoal/{id}/belief"));
            assert_eq!(b["schema"], "shoal.Belief");
            assert_eq!(b["count"], n, "{id}: beliefs against trace rows");
            assert!(
                (b["e_sum"].as_f64().unwrap() - e).abs() < 0.0011 * n as f64,
                "{id}"
            );
        }
    }
    let events = fs::read_to_string(dir.join("events.jsonl")).unwrap();
    let link = topic("/shoal/link");
    assert_eq!(link["schema"], "shoal.LinkEvent");
    assert_eq!(
        link["count"],
        events.lines().count() as u64,
        "a link message per event"
    );
    let scene = topic("/shoal/scene");
    assert_eq!(scene["schema"], "foxglove.SceneUpdate");
    assert_eq!(scene["count"], seconds);
    // The exchanges: an update per second with a frame received or lost between two
    // vehicles, a line per directed link in it.
    let mut seconds = std::collections::BTreeSet::new();
    let mut links = std::collections::BTreeSet::new();
    for line in events.lines() {
        let e: serde_json::Value = serde_json::from_str(line).unwrap();
        let (Some(src), Some(dst)) = (e["src"].as_str(), e["dst"].as_str()) else {
            continue;
        };
        let frame = e["event"] == "rx" || e["event"] == "drop";
        if frame && src != dst && rows.contains_key(src) && rows.contains_key(dst) {
            let sec = e["t_s"].as_f64().unwrap().floor() as i64;
            seconds.insert(sec);
            links.insert((sec, src.to_string(), dst.to_string()));
        }
    }
    assert!(!links.is_empty(), "{}: no exchange", dir.display());
    let ex = topic("/shoal/exchanges");
    assert_eq!(ex["schema"], "foxglove.SceneUpdate");
    // A real-time run draws a second once no sample of it is waited for, and a link
    // heard later still in an update of its own.
    let updates = ex["count"].as_u64().unwrap();
    if all_setpoints {
        assert_eq!(
            updates,
            seconds.len() as u64,
            "an update per second with exchanges"
        );
    } else {
        assert!(
            updates >= seconds.len() as u64,
            "{updates} updates for {} seconds with exchanges",
            seconds.len()
        );
    }
    assert_eq!(
        ex["entities"],
        links.len() as u64,
        "a line per link and second"
    );
    assert_eq!(ex["lines"], links.len() as u64);
}
