//! Helpers shared by the integration tests that run the real binaries.
#![allow(dead_code)]

use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Runs tests that start a whole system one at a time (they share two cores).
pub static SERIAL: Mutex<()> = Mutex::new(());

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

/// `shoal sim MISSION -q --out OUT`, which must succeed: the reference a runtime run is
/// compared with.
pub fn sim(mission: &str, out: &Path) {
    let st = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["sim", mission, "-q", "--out"])
        .arg(out)
        .current_dir(root())
        .status()
        .unwrap();
    assert!(st.success(), "shoal sim {mission}");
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
