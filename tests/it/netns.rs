//! The multi-host trial in network namespaces: every host of a fleet that `shoal fleet
//! init --water` made runs in its own namespace (two vehicles, the shore, the water
//! standing in for the lake, and an attacker), on one Ethernet bridge with addresses
//! in 192.0.2.0/24, each host running its generated router config and the commands of
//! its generated systemd units. A whole mission runs; the shore's link goes down for
//! part of it (the dive) while the formation carries on through the water; an attacker
//! tries four credentials. Each vehicle records its own side and the shore what reaches
//! it; merged after the trial, the records hold every vehicle's samples for the whole
//! mission, the dive included. Needs root (CI runs as root). Where network namespaces are
//! unavailable the test fails loudly, unless SHOAL_SKIP_NETNS=1 says to skip it.
//!
//! By hand: `cargo test --test netns -- --nocapture` as root; the host logs are kept in
//! the directory the test prints when it fails.

use std::collections::BTreeSet;
use std::fs;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::common::{exclusive, Scratch};
use serde_json::Value;

const SHOAL: &str = env!("CARGO_BIN_EXE_shoal");
const OPT_OUT: &str = "SHOAL_SKIP_NETNS";
const WARP: f64 = 10.0;
const DURATION_S: f64 = 400.0;
/// The dive: the shore's link is down over these mission times.
const DIVE: (f64, f64) = (60.0, 200.0);
const PERIOD_S: f64 = 20.0;

/// The hosts: name, address, and the units whose commands it runs (after its router).
const HOSTS: [(&str, &str, &[&str]); 5] = [
    ("auv1", "192.0.2.11", &["gateway", "agent"]),
    ("auv2", "192.0.2.12", &["gateway", "agent"]),
    ("shore", "192.0.2.1", &[]),
    ("water", "192.0.2.5", &["channel-sim"]),
    ("attacker", "192.0.2.66", &[]),
];

const MISSION: &str = r#"name = "netns-trial"
duration_s = 400.0
seed = 7

[metrics]
settle_s = 60.0

[channel]
kind = "acoustic"
period_s = 20.0
loss_rate = 0.0

[mac]
kind = "tdma"
guard_s = 0.5

[[vehicle]]
id = "auv1"
role = "leader"
start = { e = 0.0, n = 0.0, heading_deg = 90.0, speed_mps = 1.5 }
speed_mps = 1.5
waypoints = [[400.0, 0.0], [400.0, 400.0]]
turns = "waypoint"
frame = "paper"

[[vehicle]]
id = "auv2"
role = "follower"
leader = "auv1"
start = { e = -20.0, n = 30.0, heading_deg = 90.0, speed_mps = 1.5 }
offset = { x = -20.0, y = -30.0 }
guidance = { law = "paper", lookahead_m = 10.0 }
predictor = "dead-reckoning"
"#;

/// The namespaces, bridge and processes of one trial; dropping it kills every process
/// and deletes every namespace (with them their veth ends and the bridge).
struct Net {
    prefix: String,
    namespaces: Vec<String>,
    procs: Vec<(String, Child)>,
    logs: PathBuf,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let o = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("running `ip`: {e}"))?;
    if o.status.success() {
        Ok(())
    } else {
        Err(format!(
            "`ip {}`: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim()
        ))
    }
}

impl Net {
    fn new(logs: PathBuf) -> Result<Net, String> {
        let mut net = Net {
            prefix: format!("shoal{}", std::process::id()),
            namespaces: Vec::new(),
            procs: Vec::new(),
            logs,
        };
        let lan = net.ns("lan");
        ip(&["netns", "add", &lan])?;
        net.namespaces.push(lan.clone());
        ip(&["-n", &lan, "link", "add", "br0", "type", "bridge"])?;
        ip(&["-n", &lan, "link", "set", "br0", "up"])?;
        Ok(net)
    }

    fn ns(&self, host: &str) -> String {
        format!("{}-{host}", self.prefix)
    }

    /// A host: its namespace with loopback up and `eth0` at `addr`, whose peer is on
    /// the bridge (as `v<i>` inside the bridge's namespace).
    fn host(&mut self, i: usize, host: &str, addr: &str) -> Result<(), String> {
        let ns = self.ns(host);
        ip(&["netns", "add", &ns])?;
        self.namespaces.push(ns.clone());
        let peer = format!("v{}x{i}", std::process::id() % 100000);
        ip(&[
            "link", "add", &peer, "type", "veth", "peer", "name", "eth0", "netns", &ns,
        ])?;
        let lan = self.ns("lan");
        ip(&["link", "set", &peer, "netns", &lan])?;
        ip(&["-n", &lan, "link", "set", &peer, "master", "br0", "up"])?;
        ip(&[
            "-n",
            &ns,
            "addr",
            "add",
            &format!("{addr}/24"),
            "dev",
            "eth0",
        ])?;
        ip(&["-n", &ns, "link", "set", "eth0", "up"])?;
        ip(&["-n", &ns, "link", "set", "lo", "up"])?;
        Ok(())
    }

    /// The host's `eth0` up or down (the dive takes the shore's down).
    fn link(&self, host: &str, up: bool) {
        let state = if up { "up" } else { "down" };
        ip(&["-n", &self.ns(host), "link", "set", "eth0", state]).unwrap();
    }

    fn command(&self, host: &str, args: &[String]) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.ns(host)]).args(args);
        c
    }

    /// Starts `args` in `host`'s namespace, output to `logs/NAME.log`.
    fn spawn(&mut self, host: &str, name: &str, args: &[String]) {
        let log = self.logs.join(format!("{name}.log"));
        let child = self
            .command(host, args)
            .stdout(fs::File::create(&log).unwrap())
            .stderr(fs::File::create(log.with_extension("err")).unwrap())
            .spawn()
            .unwrap();
        self.procs.push((name.to_string(), child));
    }

    /// `shoal ARGS` in `host`'s namespace, waited for.
    fn shoal(&self, host: &str, args: &[&str]) -> Output {
        let mut all = vec![SHOAL.to_string()];
        all.extend(args.iter().map(|s| s.to_string()));
        self.command(host, &all).output().unwrap()
    }

    fn proc(&mut self, name: &str) -> &mut Child {
        &mut self
            .procs
            .iter_mut()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no process {name}"))
            .1
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        for (_, c) in &mut self.procs {
            let _ = c.kill();
            let _ = c.wait();
        }
        for ns in self.namespaces.iter().rev() {
            let _ = ip(&["netns", "del", ns]);
        }
    }
}

/// `shoal bus listen` in a namespace; each line it prints is kept with its arrival time.
struct Listener {
    lines: Arc<Mutex<Vec<(Instant, Value)>>>,
    /// Where the lines go when the test ends, for a failure's post-mortem.
    dump: PathBuf,
}

impl Drop for Listener {
    fn drop(&mut self) {
        let text: String = self
            .snapshot()
            .iter()
            .map(|(_, v)| format!("{v}\n"))
            .collect();
        let _ = fs::write(&self.dump, text);
    }
}

impl Listener {
    fn start(net: &mut Net, host: &str, name: &str, connect: &[&str], keys: &[&str]) -> Self {
        let mut args = vec![SHOAL.to_string(), "bus".into(), "listen".into()];
        args.extend(connect.iter().map(|s| s.to_string()));
        args.extend(["--timeout-s".to_string(), "20".to_string()]);
        args.extend(keys.iter().map(|s| s.to_string()));
        let log = net.logs.join(format!("{name}.err"));
        let mut child = net
            .command(host, &args)
            .stdout(Stdio::piped())
            .stderr(fs::File::create(log).unwrap())
            .spawn()
            .unwrap();
        let out = child.stdout.take().unwrap();
        let lines = Arc::new(Mutex::new(Vec::new()));
        let keep = lines.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                let v: Value = serde_json::from_str(&line).expect("a JSON line");
                keep.lock().unwrap().push((Instant::now(), v));
            }
        });
        net.procs.push((name.to_string(), child));
        Listener {
            lines,
            dump: net.logs.join(format!("{name}.jsonl")),
        }
    }

    fn snapshot(&self) -> Vec<(Instant, Value)> {
        self.lines.lock().unwrap().clone()
    }

    /// The payloads on `key`.
    fn on(&self, key: &str) -> Vec<Value> {
        self.snapshot()
            .into_iter()
            .filter(|(_, v)| v["key"] == key)
            .map(|(_, v)| v["payload"].clone())
            .collect()
    }

    /// Waits until a sample satisfies `f`; false after `limit`.
    fn wait(&self, limit: Duration, f: impl Fn(&Value) -> bool) -> bool {
        let t0 = Instant::now();
        while t0.elapsed() < limit {
            if self.snapshot().iter().any(|(_, v)| f(v)) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        false
    }
}

/// The command of a generated systemd unit, made to run here: the fleet folder for
/// /etc/shoal, the logs folder for /var/log/shoal (and its `state/` for /var/lib/shoal),
/// this build for /usr/local/bin/shoal, the trial's epoch and warp.
fn unit_command(fleet: &Path, logs: &Path, unit: &str, epoch: f64) -> Vec<String> {
    let text = fs::read_to_string(fleet.join(unit)).unwrap();
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("ExecStart="))
        .unwrap_or_else(|| panic!("{unit}: no ExecStart"));
    let mut args: Vec<String> = line
        .split_whitespace()
        .map(|w| {
            w.replace("/usr/local/bin/shoal", SHOAL)
                .replace("/etc/shoal/", &format!("{}/", fleet.display()))
                .replace("/var/log/shoal/", &format!("{}/", logs.display()))
                .replace("/var/lib/shoal", &logs.join("state").display().to_string())
                .replace("${SHOAL_EPOCH}", &format!("{epoch:.3}"))
        })
        .collect();
    if !unit.ends_with("-router.service") {
        args.extend(["--warp".into(), WARP.to_string()]);
    }
    args
}

/// A client config (TLS to `ep`, trusting `ca`, showing `cert`/`key` if given), written
/// as `NAME.json5` beside the files it names.
fn tls_client(
    dir: &Path,
    name: &str,
    ep: &str,
    ca: &Path,
    cert: Option<(&Path, &Path)>,
) -> PathBuf {
    let mut tls = format!("root_ca_certificate: {:?},", ca.display().to_string());
    if let Some((c, k)) = cert {
        tls += &format!(
            " enable_mtls: true, connect_certificate: {:?}, connect_private_key: {:?},",
            c.display().to_string(),
            k.display().to_string()
        );
    }
    let file = dir.join(format!("{name}.json5"));
    fs::write(
        &file,
        format!(
            "{{ mode: \"client\", connect: {{ endpoints: [\"{ep}\"] }},\n  \
             transport: {{ link: {{ tls: {{ {tls} }} }} }} }}\n"
        ),
    )
    .unwrap();
    file
}

fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

/// Sleeps until mission time `t` of a run started at `epoch` with [`WARP`].
fn until_mission(epoch: f64, t: f64) {
    let wait = epoch + t / WARP - unix_now();
    if wait > 0.0 {
        std::thread::sleep(Duration::from_secs_f64(wait));
    }
}

fn available() -> Result<(), String> {
    let probe = format!("shoal{}-probe", std::process::id());
    ip(&["netns", "add", &probe])?;
    ip(&["netns", "del", &probe])
}

fn fleet_init(dir: &Path, hosts: &[&str]) {
    let o = Command::new(SHOAL)
        .args(["fleet", "init", dir.to_str().unwrap()])
        .args(hosts)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn a_fleet_in_network_namespaces_dives_and_keeps_attackers_out() {
    let _g = exclusive();
    if let Err(why) = available() {
        if std::env::var(OPT_OUT).as_deref() == Ok("1") {
            eprintln!(
                "!!! SKIPPED: network namespaces are unavailable ({why}); {OPT_OUT}=1 is set"
            );
            return;
        }
        panic!(
            "network namespaces are unavailable ({why}): run as root on Linux with `ip` \
             (iproute2), or set {OPT_OUT}=1 to skip this test knowingly"
        );
    }
    let scratch = Scratch::new("netns");
    let fleet = scratch.path("fleet");
    let logs = scratch.path("logs");
    fs::create_dir_all(&logs).unwrap();
    fleet_init(
        &fleet,
        &[
            "--vehicle",
            "auv1=192.0.2.11",
            "--vehicle",
            "auv2=192.0.2.12",
            "--shore",
            "192.0.2.1",
            "--water",
            "192.0.2.5",
        ],
    );
    fs::write(fleet.join("mission.toml"), MISSION).unwrap();
    // The attacker's own CA: a well-formed certificate that the fleet never signed.
    let rogue = scratch.path("rogue");
    fleet_init(
        &rogue,
        &["--vehicle", "auv1=192.0.2.11", "--shore", "192.0.2.66"],
    );

    let mut net = Net::new(logs.clone()).unwrap();
    for (i, (host, addr, _)) in HOSTS.iter().enumerate() {
        net.host(i, host, addr).unwrap();
    }
    let epoch = unix_now() + 5.0;
    for (host, _, _) in HOSTS {
        if host == "attacker" {
            continue;
        }
        let router = unit_command(&fleet, &logs, &format!("{host}-router.service"), epoch);
        net.spawn(host, &format!("{host}-router"), &router);
    }
    // The units start after their router (systemd's After=); here: once each says so.
    for (host, _, _) in HOSTS.iter().filter(|h| h.0 != "attacker") {
        let log = logs.join(format!("{host}-router.log"));
        let t0 = Instant::now();
        while !fs::read_to_string(&log)
            .unwrap_or_default()
            .contains("running")
        {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "{host}'s router did not start; logs in {}",
                logs.display()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    let local = ["--connect", "tcp/127.0.0.1:7447"];
    let shore = Listener::start(
        &mut net,
        "shore",
        "shore-listen",
        &local,
        &["shoal/*/nav", "shoal/*/formation", "shoal/*/gateway/status"],
    );
    let on_auv1 = Listener::start(
        &mut net,
        "auv1",
        "auv1-listen",
        &local,
        &[
            "shoal/auv1/setpoint",
            "shoal/auv1/nav",
            "shoal/auv1/state",
            "shoal/auv1/received",
        ],
    );
    let on_auv2 = Listener::start(
        &mut net,
        "auv2",
        "auv2-listen",
        &local,
        &["shoal/auv2/gateway/events", "shoal/auv2/formation"],
    );
    // The records: each vehicle keeps its own side on board (its generated recorder
    // unit, with the mission file), and the shore records what reaches it, knowing
    // only its router (the mission comes from the agents, on shoal/*/mission).
    let records = scratch.path("records");
    let vehicle_record = |id: &str| {
        logs.join("state")
            .join("records")
            .join(format!("{id}-{epoch:.3}"))
    };
    let warp = WARP.to_string();
    let record = |first: &[&str], out: &Path| -> Vec<String> {
        [SHOAL, "record"]
            .iter()
            .chain(first)
            .chain(&local)
            .chain(&[
                "--warp",
                &warp,
                "--idle-s",
                "3",
                "--out",
                out.to_str().unwrap(),
            ])
            .map(|s| s.to_string())
            .collect()
    };
    for id in ["auv1", "auv2"] {
        let mut cmd = unit_command(&fleet, &logs, &format!("{id}-recorder.service"), epoch);
        cmd.extend(["--idle-s".into(), "3".into()]);
        net.spawn(id, &format!("{id}-record"), &cmd);
    }
    let shore_out = records.join("shore");
    net.spawn("shore", "shore-record", &record(&[], &shore_out));
    for (host, _, units) in HOSTS {
        for unit in units {
            let cmd = unit_command(&fleet, &logs, &format!("{host}-{unit}.service"), epoch);
            net.spawn(host, &format!("{host}-{unit}"), &cmd);
        }
    }
    let running = [
        "auv1-gateway",
        "auv1-agent",
        "auv2-gateway",
        "auv2-agent",
        "water-channel-sim",
    ];

    // Telemetry reaches the shore over TLS before the dive.
    assert!(
        shore.wait(Duration::from_secs(30), |v| v["key"]
            == "shoal/auv2/formation"
            && v["payload"]["estimate_age_s"].is_number()),
        "the shore saw no formation report with a fix; logs in {}",
        logs.display()
    );

    // The dive: the shore loses its link; the vehicles keep only the water.
    until_mission(epoch, DIVE.0);
    net.link("shore", false);
    let down = Instant::now();
    until_mission(epoch, DIVE.1);
    let up = Instant::now();
    net.link("shore", true);
    assert!(
        shore.wait(Duration::from_secs(30), |v| v["key"]
            == "shoal/auv2/formation"
            && v["payload"]["t_s"].as_f64().is_some_and(|t| t > DIVE.1)),
        "telemetry did not resume after the dive; logs in {}",
        logs.display()
    );
    eprintln!(
        "telemetry resumed {:.1} s after the link came back",
        up.elapsed().as_secs_f64()
    );
    let during: Vec<_> = shore
        .snapshot()
        .into_iter()
        .filter(|(at, _)| *at > down + Duration::from_secs(2) && *at < up)
        .collect();
    assert_eq!(
        during.len(),
        0,
        "the shore heard the vehicles while its link was down"
    );
    // Through the water alone, auv2 heard auv1 every period of the dive...
    // (Gateways publish each tick's events as one batch, `{"tick", "items"}`.)
    let rx_in_dive = on_auv2
        .on("shoal/auv2/gateway/events")
        .into_iter()
        .flat_map(|b| b["items"].as_array().cloned().unwrap_or_default())
        .filter(|e| {
            e["event"] == "rx"
                && e["src"] == "auv1"
                && e["t_s"].as_f64().is_some_and(|t| t > DIVE.0 && t < DIVE.1)
        })
        .count();
    let periods = ((DIVE.1 - DIVE.0) / PERIOD_S).floor() as usize;
    assert!(
        rx_in_dive >= periods,
        "auv2 received {rx_in_dive} states from auv1 during the dive"
    );
    // ... and steered by fresh fixes all through it (its own reports, on board).
    let in_dive: Vec<Value> = on_auv2
        .on("shoal/auv2/formation")
        .into_iter()
        .filter(|f| {
            f["t_s"]
                .as_f64()
                .is_some_and(|t| t > DIVE.0 + PERIOD_S + 5.0 && t < DIVE.1)
        })
        .collect();
    assert!(
        in_dive.len() > 100,
        "{} formation reports on board during the dive",
        in_dive.len()
    );
    for f in &in_dive {
        // (A period and its slack: a loaded machine delays a real-time tick or two.)
        let age = f["estimate_age_s"].as_f64().expect("a fix");
        assert!(age < 2.0 * PERIOD_S, "{f}");
        assert_eq!(f["lost"], false, "{f}");
    }
    // The attacker. (a) TLS with no certificate, (b) a certificate of another CA,
    // (c) plain TCP: no session at all.
    let attacker_dir = scratch.path("attacker");
    fs::create_dir_all(&attacker_dir).unwrap();
    let ca = fleet.join("ca.pem");
    let setpoint = r#"{"t_s":1.0,"heading_deg":0.0,"speed_mps":2.5,"forged":true}"#;
    let mut cases = Vec::new();
    for proto in ["quic", "tls"] {
        let ep = format!("{proto}/192.0.2.11:7447");
        let no_cert = tls_client(&attacker_dir, &format!("{proto}-no-cert"), &ep, &ca, None);
        let other_ca = tls_client(
            &attacker_dir,
            &format!("{proto}-other-ca"),
            &ep,
            &ca,
            Some((&rogue.join("shore.pem"), &rogue.join("shore.key"))),
        );
        let path = |p: PathBuf| p.to_string_lossy().into_owned();
        cases.push((format!("{proto}, no certificate"), "--zenoh", path(no_cert)));
        cases.push((format!("{proto}, another CA"), "--zenoh", path(other_ca)));
    }
    cases.push((
        "plain TCP".into(),
        "--connect",
        "tcp/192.0.2.11:7447".into(),
    ));
    // (Each attempt in its own thread: a refusal may take its whole timeout.)
    let refused: Vec<(String, Output)> = std::thread::scope(|sc| {
        let net = &net;
        let tries: Vec<_> = cases
            .iter()
            .map(|(case, flag, to)| {
                sc.spawn(move || {
                    let o = net.shoal(
                        "attacker",
                        &[
                            "bus",
                            "put",
                            "--timeout-s",
                            "3",
                            flag,
                            to,
                            "shoal/auv1/setpoint",
                            setpoint,
                        ],
                    );
                    (case.clone(), o)
                })
            })
            .collect();
        tries.into_iter().map(|t| t.join().unwrap()).collect()
    });
    for (case, o) in &refused {
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{case}: {err}");
        assert!(err.contains("no session"), "{case}: {err}");
    }
    let stolen = tls_client(
        &attacker_dir,
        "shore-cert",
        "quic/192.0.2.11:7447",
        &ca,
        Some((&fleet.join("shore.pem"), &fleet.join("shore.key"))),
    );
    // (d) The shore's own certificate gets a session, and it may read telemetry, but
    // none of its puts reaches the vehicle and it reads neither state nor received.
    let stolen_s = stolen.to_str().unwrap().to_string();
    let spy = Listener::start(
        &mut net,
        "attacker",
        "attacker-listen",
        &["--zenoh", &stolen_s],
        &["shoal/auv1/nav", "shoal/auv1/state", "shoal/auv1/received"],
    );
    assert!(
        spy.wait(Duration::from_secs(20), |v| v["key"] == "shoal/auv1/nav"),
        "the shore's certificate cannot read telemetry (the positive control)"
    );
    let forged_keys = ["setpoint", "nav", "state", "received"];
    // Every forged put, and the positive controls made on the vehicle, at once.
    std::thread::scope(|sc| {
        let net = &net;
        let mut puts = Vec::new();
        for k in forged_keys {
            let key = format!("shoal/auv1/{k}");
            let stolen_s = stolen_s.as_str();
            puts.push(sc.spawn(move || {
                let forged = net.shoal(
                    "attacker",
                    &[
                        "bus", "put", "--zenoh", stolen_s, "--repeat", "5", &key, setpoint,
                    ],
                );
                let control = net.shoal(
                    "auv1",
                    &[
                        "bus",
                        "put",
                        "--connect",
                        "tcp/127.0.0.1:7447",
                        "--repeat",
                        "5",
                        &key,
                        r#"{"control":true}"#,
                    ],
                );
                (key, forged, control)
            }));
        }
        for p in puts {
            let (key, forged, control) = p.join().unwrap();
            for o in [forged, control] {
                assert!(
                    o.status.success(),
                    "{key}: {}",
                    String::from_utf8_lossy(&o.stderr)
                );
            }
        }
    });
    // A 10 MB payload on the vehicle: the router refuses it, everything keeps running.
    let big = attacker_dir.join("big.json");
    fs::write(&big, vec![b' '; 10 << 20]).unwrap();
    let o = net.shoal(
        "auv1",
        &[
            "bus",
            "put",
            "--connect",
            "tcp/127.0.0.1:7447",
            "--payload-file",
            big.to_str().unwrap(),
            "shoal/auv1/nav",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::thread::sleep(Duration::from_secs(2));
    for k in forged_keys {
        let key = format!("shoal/auv1/{k}");
        let got = on_auv1.on(&key);
        assert!(
            got.iter().any(|p| p["control"] == true),
            "the vehicle did not see its own put on {key}"
        );
        assert!(
            !got.iter().any(|p| p["forged"] == true),
            "the shore's certificate put {key} on the vehicle"
        );
    }
    assert!(
        !on_auv1
            .snapshot()
            .iter()
            .any(|(_, v)| v["bytes"].as_u64() > Some(1 << 20)),
        "a 10 MB payload crossed the vehicle's router"
    );
    let spied: BTreeSet<String> = spy
        .snapshot()
        .iter()
        .map(|(_, v)| v["key"].as_str().unwrap().to_string())
        .collect();
    assert_eq!(
        spied,
        BTreeSet::from(["shoal/auv1/nav".to_string()]),
        "the shore's certificate read more than telemetry"
    );
    let mission_left_s = epoch + DURATION_S / WARP - unix_now();
    eprintln!("attacks done with {mission_left_s:.1} s of the mission left");
    for name in running.iter().filter(|_| mission_left_s > 1.0) {
        assert!(
            net.proc(name).try_wait().unwrap().is_none(),
            "{name} died during the trial; logs in {}",
            logs.display()
        );
    }

    // The mission runs to completion: every process ends by itself, successfully.
    let limit =
        Instant::now() + Duration::from_secs_f64(epoch + DURATION_S / WARP - unix_now() + 30.0);
    for name in running {
        let status = loop {
            if let Some(s) = net.proc(name).try_wait().unwrap() {
                break s;
            }
            assert!(
                Instant::now() < limit,
                "{name} did not end with the mission; logs in {}",
                logs.display()
            );
            std::thread::sleep(Duration::from_millis(200));
        };
        assert!(
            status.success(),
            "{name}: {status}; logs in {}",
            logs.display()
        );
    }
    let last_nav = |id: &str| {
        shore
            .on(&format!("shoal/{id}/nav"))
            .iter()
            .filter_map(|n| n["t_s"].as_f64())
            .fold(0.0, f64::max)
    };
    for id in ["auv1", "auv2"] {
        assert!(
            last_nav(id) > DURATION_S - 2.0,
            "{id}: the shore's last nav is at {} s",
            last_nav(id)
        );
    }
    let last = shore.on("shoal/auv2/formation").last().cloned().unwrap();
    let err = last["ex_m"]
        .as_f64()
        .unwrap()
        .hypot(last["ey_m"].as_f64().unwrap());
    assert!(err < 15.0, "auv2 ended {err:.1} m from its slot: {last}");

    // The records. Each vehicle's is complete: the dive did not touch it.
    let ended = |net: &mut Net, name: &str| {
        let t0 = Instant::now();
        loop {
            if let Some(s) = net.proc(name).try_wait().unwrap() {
                break s;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(60),
                "{name} did not end; logs in {}",
                logs.display()
            );
            std::thread::sleep(Duration::from_millis(200));
        }
    };
    for id in ["auv1", "auv2"] {
        let st = ended(&mut net, &format!("{id}-record"));
        assert!(
            st.success(),
            "{id}-record: {st}; logs in {}",
            logs.display()
        );
        assert!(vehicle_record(id).join("telemetry.jsonl").is_file(), "{id}");
    }
    // The shore's lacks the dive: more than 10 % of the samples, so it ends with exit
    // 1 and leaves its record in partial/.
    let st = ended(&mut net, "shore-record");
    assert_eq!(
        st.code(),
        Some(1),
        "shore-record; logs in {}",
        logs.display()
    );
    let shore_raw = fs::read_to_string(records.join("shore/partial/telemetry.jsonl")).unwrap();
    let shore_navs_in_dive = shore_raw
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| {
            v["key"] == "shoal/auv1/nav"
                && v["payload"]["t_s"]
                    .as_f64()
                    .is_some_and(|t| t > DIVE.0 + 10.0 && t < DIVE.1 - 10.0)
        })
        .count();
    assert_eq!(shore_navs_in_dive, 0, "the shore recorded the dive");
    // Merged after the trial (the mission is the one the records kept): every
    // vehicle's samples for the whole mission.
    let merged = scratch.path("merged");
    let o = Command::new(SHOAL)
        .arg("merge")
        .args([
            vehicle_record("auv1"),
            vehicle_record("auv2"),
            shore_out.clone(),
        ])
        .arg("--out")
        .arg(&merged)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(!err.contains("in none of the records"), "{err}");
    let ticks = (DURATION_S / 0.1).round() as usize;
    let trace = fs::read_to_string(merged.join("trace.csv")).unwrap();
    assert_eq!(trace.lines().count(), 1 + 2 * ticks, "merged trace rows");
    let in_dive = trace
        .lines()
        .filter(|l| {
            l.split(',')
                .next()
                .and_then(|t| t.parse::<f64>().ok())
                .is_some_and(|t| t > DIVE.0 && t < DIVE.1)
        })
        .count();
    assert!(
        in_dive >= 2 * ((DIVE.1 - DIVE.0) / 0.1) as usize - 2,
        "{in_dive} rows in the dive"
    );
    let sum: Value =
        serde_json::from_str(&fs::read_to_string(merged.join("summary.json")).unwrap()).unwrap();
    assert_eq!(sum["partial"], Value::Null, "{sum}");
    assert!(sum["followers"]["auv2"]["rms_error_m"].is_number(), "{sum}");
    // Each vehicle's side of the link, from its own gateway's record (the shore never
    // sees the simulated water): what auv1 sent, and what auv2 heard of it.
    let link = &sum["links"]["auv1->auv2"];
    let (sent, delivered) = (
        link["sent"].as_u64().unwrap(),
        link["delivered"].as_u64().unwrap(),
    );
    let all_periods = (DURATION_S / PERIOD_S) as u64;
    assert!(
        sent >= all_periods - 1 && delivered >= all_periods - 2,
        "{link}"
    );
}

/// A vehicle's autopilot bridge connects with a credential of its own (`shoal fleet
/// init --bridge moos`): TLS to its router on loopback with the bridge's certificate,
/// granted its vehicle's `nav` and `bridge/status` out and `setpoint` and `received`
/// in, and nothing else. In one namespace: what the bridge's credential puts reaches
/// the vehicle's own processes (on loopback TCP) only on its two keys, and of what they
/// put, it is sent only its two.
#[test]
fn a_bridge_credential_is_granted_its_vehicles_nav_and_setpoint_and_nothing_else() {
    let _g = exclusive();
    if let Err(why) = available() {
        if std::env::var(OPT_OUT).as_deref() == Ok("1") {
            eprintln!(
                "!!! SKIPPED: network namespaces are unavailable ({why}); {OPT_OUT}=1 is set"
            );
            return;
        }
        panic!("network namespaces are unavailable ({why}): run as root, or set {OPT_OUT}=1 to skip this test knowingly");
    }
    let scratch = Scratch::new("netns-bridge");
    let fleet = scratch.path("fleet");
    let logs = scratch.path("logs");
    fs::create_dir_all(&logs).unwrap();
    fleet_init(
        &fleet,
        &[
            "--vehicle",
            "auv2=192.0.2.12",
            "--shore",
            "192.0.2.1",
            "--bridge",
            "moos",
        ],
    );
    let mut net = Net::new(logs.clone()).unwrap();
    net.host(0, "auv2", "192.0.2.12").unwrap();
    let router = unit_command(&fleet, &logs, "auv2-router.service", unix_now());
    net.spawn("auv2", "auv2-router", &router);
    let log = logs.join("auv2-router.log");
    let t0 = Instant::now();
    while !fs::read_to_string(&log)
        .unwrap_or_default()
        .contains("running")
    {
        assert!(t0.elapsed() < Duration::from_secs(20), "no router");
        std::thread::sleep(Duration::from_millis(100));
    }
    // The bridge's flags as its unit gives them.
    let unit = fs::read_to_string(fleet.join("auv2-bridge.service")).unwrap();
    assert!(
        unit.contains("--zenoh /etc/shoal/auv2-bridge.json5"),
        "{unit}"
    );
    let bridge_cfg = fleet.join("auv2-bridge.json5").display().to_string();
    let local = ["--connect", "tcp/127.0.0.1:7447"];
    let keys = [
        "shoal/auv2/nav",
        "shoal/auv2/bridge/status",
        "shoal/auv2/setpoint",
        "shoal/auv2/received",
        "shoal/auv2/state",
        "shoal/auv2/acoustic/tx",
        "shoal/auv2/abort",
        "shoal/auv2/formation",
        "shoal/auv1/nav",
    ];
    // Each key subscribed to by name, as the agent and the bridge do (a router grants
    // a subscription only within the keys granted); on board, nav and bridge/status
    // by wildcard, as a recorder does, with no agent to subscribe by name.
    let mut board_keys: Vec<&str> = keys[2..].to_vec();
    board_keys.extend(["shoal/*/nav", "shoal/*/bridge/status"]);
    let on_board = Listener::start(&mut net, "auv2", "on-board", &local, &board_keys);
    let bridge = Listener::start(
        &mut net,
        "auv2",
        "bridge-listen",
        &["--zenoh", &bridge_cfg],
        &keys,
    );
    // Both sessions open (each listener says so on stderr).
    for name in ["on-board", "bridge-listen"] {
        let t0 = Instant::now();
        while !fs::read_to_string(logs.join(format!("{name}.err")))
            .unwrap_or_default()
            .contains("listening as")
        {
            assert!(
                t0.elapsed() < Duration::from_secs(20),
                "{name}: no session: {}",
                fs::read_to_string(logs.join(format!("{name}.err"))).unwrap_or_default()
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    std::thread::sleep(Duration::from_secs(1));
    std::thread::scope(|sc| {
        let net = &net;
        let bridge_cfg = bridge_cfg.as_str();
        let mut puts = Vec::new();
        for key in keys {
            puts.push(sc.spawn(move || {
                let from_bridge = net.shoal(
                    "auv2",
                    &[
                        "bus",
                        "put",
                        "--zenoh",
                        bridge_cfg,
                        "--repeat",
                        "5",
                        key,
                        r#"{"from":"bridge"}"#,
                    ],
                );
                let on_board = net.shoal(
                    "auv2",
                    &[
                        "bus",
                        "put",
                        "--connect",
                        "tcp/127.0.0.1:7447",
                        "--repeat",
                        "5",
                        key,
                        r#"{"from":"on-board"}"#,
                    ],
                );
                (key, from_bridge, on_board)
            }));
        }
        for p in puts {
            let (key, a, b) = p.join().unwrap();
            for o in [a, b] {
                assert!(
                    o.status.success(),
                    "{key}: {}",
                    String::from_utf8_lossy(&o.stderr)
                );
            }
        }
    });
    std::thread::sleep(Duration::from_secs(2));
    let heard = |l: &Listener, from: &str| -> BTreeSet<String> {
        l.snapshot()
            .iter()
            .filter(|(_, v)| v["payload"]["from"] == from)
            .map(|(_, v)| v["key"].as_str().unwrap().to_string())
            .collect()
    };
    let set = |ks: &[&str]| -> BTreeSet<String> { ks.iter().map(|k| k.to_string()).collect() };
    // Of the bridge's puts, the vehicle has only its nav and its health.
    assert_eq!(
        heard(&on_board, "bridge"),
        set(&["shoal/auv2/bridge/status", "shoal/auv2/nav"])
    );
    // Of the vehicle's, the bridge gets only its setpoints and the states heard (and
    // the positive control: the on-board listener has every key).
    assert_eq!(heard(&on_board, "on-board"), set(&keys));
    assert_eq!(
        heard(&bridge, "on-board"),
        set(&["shoal/auv2/received", "shoal/auv2/setpoint"])
    );
}
