//! `shoal view` and `shoal up --view`: the page, its WebSocket feed, a replay, and the
//! live view in a real browser (headless Chromium, driven over its DevTools protocol).

use std::fs;
use std::io::{Read, Write};
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;
use futures_util::{SinkExt, StreamExt};
use serde_json::{json, Value};
use tokio_tungstenite::tungstenite::Message;

/// An HTTP GET on loopback: the status line's code and the body (read to its
/// Content-Length: Chromium's DevTools server keeps the connection open).
fn get(addr: &str, path: &str) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut raw = Vec::new();
    let mut buf = [0u8; 8192];
    loop {
        let head_end = raw.windows(4).position(|w| w == b"\r\n\r\n");
        if let Some(h) = head_end {
            let head = String::from_utf8_lossy(&raw[..h]).to_ascii_lowercase();
            let len = head
                .lines()
                .find_map(|l| l.strip_prefix("content-length:"))
                .and_then(|v| v.trim().parse::<usize>().ok());
            if len.is_some_and(|n| raw.len() >= h + 4 + n) {
                break;
            }
        }
        match s.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => raw.extend_from_slice(&buf[..n]),
            Err(e) => panic!("GET http://{addr}{path}: {e}"),
        }
    }
    let out = String::from_utf8_lossy(&raw).into_owned();
    let code = out
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = out.split_once("\r\n\r\n").map(|x| x.1).unwrap_or("");
    (code, body.to_string())
}

/// Waits for a line with `pattern` and a URL in a file a child writes (its stdout),
/// returning the URL.
fn wait_url(file: &Path, pattern: &str, limit: Duration) -> String {
    let t0 = Instant::now();
    loop {
        let text = fs::read_to_string(file).unwrap_or_default();
        if let Some(l) = text
            .lines()
            .filter(|l| l.contains(pattern))
            .find_map(|l| l.split_once("http://").map(|x| x.1))
        {
            return format!("http://{}", l.trim());
        }
        assert!(
            t0.elapsed() < limit,
            "no \"{pattern}\" in {}: {text}",
            file.display()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// `http://ADDR/` to `ADDR`.
fn host_of(url: &str) -> String {
    url.trim_start_matches("http://")
        .trim_end_matches('/')
        .to_string()
}

/// A `shoal view` child: stopped with SIGINT by [`Kid::stop`], killed if a failing
/// test drops it first (a view runs until it is told to stop).
struct Kid(Option<Child>);

impl Kid {
    fn stop(&mut self) -> std::process::ExitStatus {
        let mut c = self.0.take().expect("running");
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(c.id() as i32),
            nix::sys::signal::Signal::SIGINT,
        )
        .unwrap();
        let t0 = Instant::now();
        loop {
            if let Some(st) = c.try_wait().unwrap() {
                return st;
            }
            if t0.elapsed() > Duration::from_secs(10) {
                let _ = c.kill();
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Kid {
    fn drop(&mut self) {
        if let Some(c) = &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

#[test]
fn a_replay_serves_the_page_and_feeds_the_run_over_its_websocket() {
    let _g = shared();
    let s = Scratch::new("view-replay");
    let mission = "configs/paper/fig2-constrained.toml";
    sim(mission, &s.path("run"));
    let out = s.path("view.stdout");
    let child = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["view"])
        .arg(s.path("run"))
        .args([
            "--mission",
            mission,
            "--http",
            "127.0.0.1:0",
            "--speed",
            "200",
        ])
        .current_dir(root())
        .stdout(fs::File::create(&out).unwrap())
        .stderr(fs::File::create(s.path("view.stderr")).unwrap())
        .spawn()
        .unwrap();
    let mut child = Kid(Some(child));
    let url = wait_url(&out, "replaying", Duration::from_secs(30));
    let addr = host_of(&url);
    // The page itself, with its script, from the binary.
    let (code, body) = get(&addr, "/");
    assert_eq!(code, 200);
    assert!(body.contains("<canvas id=\"map\">") && body.contains("window.shoalView"));
    // Nothing fetched from elsewhere: no script, style or image source, no link.
    for outside in ["http://", "https://", " src=", "<link", "url(", "import "] {
        assert!(!body.contains(outside), "the page has {outside}");
    }
    // The feed: the hello with the mission, then both vehicles' navigation and the
    // follower's reports from trace.csv, and the link's events.
    let got = runtime().block_on(async {
        let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
            .await
            .unwrap();
        let mut got: Vec<Value> = Vec::new();
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(20) {
            let Ok(Some(Ok(Message::Text(t)))) =
                tokio::time::timeout(Duration::from_secs(5), ws.next()).await
            else {
                break;
            };
            got.push(serde_json::from_str(&t).unwrap());
            let last_t = got
                .iter()
                .filter(|m| m["type"] == "nav")
                .filter_map(|m| m["t"].as_f64())
                .fold(0.0, f64::max);
            if last_t >= 100.0 {
                break;
            }
        }
        got
    });
    assert_eq!(got[0]["type"], "hello");
    assert_eq!(got[0]["mission"], "paper-fig2-constrained");
    assert_eq!(got[0]["mode"], "replay");
    assert_eq!(got[0]["vehicles"][0]["waypoints"][1], json!([300.0, 400.0]));
    let of = |ty: &str, id: &str| {
        got.iter()
            .filter(|m| m["type"] == ty && (m["id"] == id || m["src"] == id))
            .count()
    };
    assert!(of("nav", "auv1") > 10 && of("nav", "auv2") > 10, "{got:?}");
    assert!(of("formation", "auv2") > 10);
    assert!(of("event", "auv1") + of("event", "auv2") > 0);
    // The replayed positions are trace.csv's.
    let trace = fs::read_to_string(s.path("run/trace.csv")).unwrap();
    let nav = got
        .iter()
        .find(|m| m["type"] == "nav" && m["id"] == "auv2")
        .unwrap();
    let row = format!(
        "{:.3},auv2,{:.3},{:.3}",
        nav["t"].as_f64().unwrap(),
        nav["e"].as_f64().unwrap(),
        nav["n"].as_f64().unwrap()
    );
    assert!(trace.contains(&row), "{row}");
    assert_eq!(child.stop().code(), Some(130));
    // Without its mission file (a shoal sim run holds none): the vehicles of its trace
    // and the leaders of its summary, no plan.
    let child = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["view"])
        .arg(s.path("run"))
        .args(["--http", "127.0.0.1:0"])
        .current_dir(root())
        .stdout(fs::File::create(s.path("view2.stdout")).unwrap())
        .stderr(fs::File::create(s.path("view2.stderr")).unwrap())
        .spawn()
        .unwrap();
    let mut child = Kid(Some(child));
    let addr = host_of(&wait_url(
        &s.path("view2.stdout"),
        "replaying",
        Duration::from_secs(30),
    ));
    let hello = runtime().block_on(async {
        let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{addr}/ws"))
            .await
            .unwrap();
        match ws.next().await {
            Some(Ok(Message::Text(t))) => serde_json::from_str::<Value>(&t).unwrap(),
            other => panic!("{other:?}"),
        }
    });
    assert_eq!(hello["mission"], "paper-fig2-constrained");
    assert_eq!(
        hello["vehicles"],
        json!([{"id": "auv1", "role": "leader"}, {"id": "auv2", "role": "follower", "leader": "auv1"}])
    );
    assert_eq!(child.stop().code(), Some(130));
}

#[test]
fn bad_input_to_shoal_view_is_exit_2_and_says_what_was_wrong() {
    let _g = shared();
    let s = Scratch::new("view-bad");
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_shoal"))
            .arg("view")
            .args(args)
            .current_dir(root())
            .output()
            .unwrap()
    };
    fs::create_dir_all(s.path("empty")).unwrap();
    let empty = s.path("empty");
    let cases: [(Vec<&str>, &str); 6] = [
        // Nothing to view.
        (vec![], "give a run folder"),
        // A mission without a session.
        (vec!["configs/chain-5.toml"], "give --connect"),
        (vec!["no-such-run"], "no such file or run folder"),
        // A folder that is not a run's.
        (vec![empty.to_str().unwrap()], "no trace.csv"),
        // A run folder and a session at once.
        (
            vec![empty.to_str().unwrap(), "--connect", "tcp/127.0.0.1:1"],
            "a run folder is replayed",
        ),
        // An address it cannot serve on.
        (
            // (An address of no interface here: the test network's, unassigned.)
            vec!["--connect", "tcp/127.0.0.1:1", "--http", "192.0.2.1:8080"],
            "cannot listen there",
        ),
    ];
    for (args, want) in cases {
        let o = run(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
    }
}

/// Chromium from the system's packages: found on PATH, else installed with apt-get
/// (as root, as CI runs). Panics, saying why, when neither works.
fn chromium() -> PathBuf {
    let find = || {
        ["chromium", "chromium-browser", "google-chrome"]
            .iter()
            .find_map(|n| {
                let o = Command::new("sh")
                    .args(["-c", &format!("command -v {n}")])
                    .output()
                    .ok()?;
                let p = String::from_utf8_lossy(&o.stdout).trim().to_string();
                (o.status.success() && !p.is_empty()).then(|| PathBuf::from(p))
            })
    };
    if let Some(p) = find() {
        return p;
    }
    let root = Command::new("id")
        .arg("-u")
        .output()
        .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
    assert!(
        root,
        "this test needs Chromium: install Debian's `chromium` (apt-get install chromium), or run the tests as root so that it installs it"
    );
    for args in [
        vec!["update", "-qq"],
        vec![
            "install",
            "-y",
            "-qq",
            "--no-install-recommends",
            "chromium",
        ],
    ] {
        let st = Command::new("apt-get")
            .args(&args)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .stdout(Stdio::null())
            .status()
            .expect("apt-get: cannot run it to install chromium");
        assert!(
            st.success(),
            "apt-get {args:?} failed: cannot install chromium"
        );
    }
    find().expect("apt-get installed chromium but it is not on PATH")
}

/// Chromium and every process it started (its own process group), killed when dropped,
/// a failing test included.
struct Browser(Child);

impl Drop for Browser {
    fn drop(&mut self) {
        let pg = nix::unistd::Pid::from_raw(-(self.0.id() as i32));
        let _ = nix::sys::signal::kill(pg, nix::sys::signal::Signal::SIGKILL);
        let _ = self.0.wait();
    }
}

/// A DevTools session with one page.
struct Cdp {
    ws: tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
    next: u64,
}

impl Cdp {
    async fn call(&mut self, method: &str, params: Value) -> Value {
        self.next += 1;
        let id = self.next;
        let msg = json!({"id": id, "method": method, "params": params}).to_string();
        self.ws.send(Message::Text(msg.into())).await.unwrap();
        loop {
            let m = tokio::time::timeout(Duration::from_secs(30), self.ws.next())
                .await
                .unwrap_or_else(|_| panic!("{method}: no answer from Chromium"))
                .expect("Chromium closed its DevTools socket")
                .unwrap();
            if let Message::Text(t) = m {
                let v: Value = serde_json::from_str(&t).unwrap();
                if v["id"] == id {
                    assert!(v.get("error").is_none(), "{method}: {v}");
                    return v["result"].clone();
                }
            }
        }
    }

    /// The page's own account of what it shows (`window.shoalView.snapshot()`).
    async fn snapshot(&mut self) -> Value {
        let r = self
            .call(
                "Runtime.evaluate",
                json!({"expression": "JSON.stringify(window.shoalView ? window.shoalView.snapshot() : null)", "returnByValue": true}),
            )
            .await;
        serde_json::from_str(r["result"]["value"].as_str().unwrap_or("null")).unwrap()
    }
}

#[test]
fn shoal_up_view_shows_a_chain_of_five_live_in_headless_chromium() {
    let _g = exclusive();
    let browser = chromium();
    let s = Scratch::new("view-live");
    let port = free_port();
    // chain-5 with shoal's methods in the paper's world (every vehicle knows where it
    // is and flies its model), to 700 s: the first lane, the turn south, and the chain
    // settled on its second lane when the picture is taken. In shoal sim every follower
    // is within 6.4 m of its slot from settle_s (200 s) on seeds 1-12 (6.31-6.34 m at
    // most), within 0.07 m at the end.
    // The paper's own chain-5 is no test of the page: its dead-reckoning followers can
    // overrun a leader that waits at the turn (seeds 4 and 7 of it in shoal sim have
    // auv5 93-112 m off its slot after the turn, and a real-time run that started with
    // a stall did the same).
    let up = up_with(
        "configs/beyond-paper/chain-5.toml",
        &s.path("up"),
        port,
        "20",
        &[
            "--view",
            "--view-http",
            "127.0.0.1:0",
            "--set",
            "duration_s=700",
            "--set",
            "navigation.kind=perfect",
            "--set",
            "sim.model_mismatch=0",
        ],
    );
    let url = wait_url(
        &s.path("up.stdout"),
        "live view at ",
        Duration::from_secs(60),
    );
    let (code, _) = get(&host_of(&url), "/");
    assert_eq!(code, 200);
    // And `shoal view --connect` from outside, knowing only the endpoint: it learns the
    // mission from the agents and feeds its page the same run.
    let outside = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args([
            "view",
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--http",
            "127.0.0.1:0",
        ])
        .current_dir(root())
        .stdout(fs::File::create(s.path("outside.stdout")).unwrap())
        .stderr(fs::File::create(s.path("outside.stderr")).unwrap())
        .spawn()
        .unwrap();
    let mut outside = Kid(Some(outside));
    let outside_addr = host_of(&wait_url(
        &s.path("outside.stdout"),
        "live at",
        Duration::from_secs(40),
    ));
    let (hello, nav) = runtime().block_on(async {
        let (mut ws, _) = tokio_tungstenite::connect_async(format!("ws://{outside_addr}/ws"))
            .await
            .unwrap();
        let mut hello = Value::Null;
        loop {
            let m = tokio::time::timeout(Duration::from_secs(20), ws.next())
                .await
                .expect("a message within 20 s");
            let Some(Ok(Message::Text(t))) = m else {
                panic!("{m:?}")
            };
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["type"] == "hello" {
                hello = v;
            } else if v["type"] == "nav" {
                break (hello, v);
            }
        }
    });
    assert_eq!(hello["mission"], "beyond-chain-5");
    assert!(nav["e"].is_number(), "{nav}");
    assert_eq!(outside.stop().code(), Some(130));
    let devtools = free_port();
    let profile = s.path("chromium-profile");
    fs::create_dir_all(&profile).unwrap();
    use std::os::unix::process::CommandExt;
    let chrome = Command::new(&browser)
        .args([
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--no-first-run",
            "--window-size=1400,860",
        ])
        .arg(format!("--remote-debugging-port={devtools}"))
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(&url)
        // Its own temporary folders in the scratch folder too, removed with it (a
        // killed Chromium cannot remove them itself).
        .env("TMPDIR", &profile)
        .stdout(fs::File::create(s.path("chromium.log")).unwrap())
        .stderr(Stdio::from(
            fs::File::create(s.path("chromium.err")).unwrap(),
        ))
        .process_group(0)
        .spawn()
        .unwrap();
    let chrome = Browser(chrome);
    // The page's DevTools socket, once Chromium lists it.
    let t0 = Instant::now();
    let page_ws = loop {
        if let Ok(s) = TcpStream::connect(format!("127.0.0.1:{devtools}")) {
            drop(s);
            let (_, body) = get(&format!("127.0.0.1:{devtools}"), "/json/list");
            let list: Value = serde_json::from_str(&body).unwrap_or(Value::Null);
            if let Some(ws) = list.as_array().into_iter().flatten().find_map(|t| {
                (t["type"] == "page" && t["url"].as_str().is_some_and(|u| u.starts_with(&url)))
                    .then(|| t["webSocketDebuggerUrl"].as_str().map(String::from))
                    .flatten()
            }) {
                break ws;
            }
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "Chromium lists no page of {url}: {}",
            fs::read_to_string(s.path("chromium.err")).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    let (first, second, late, png) = runtime().block_on(async {
        let (ws, _) = tokio_tungstenite::connect_async(page_ws.as_str())
            .await
            .unwrap();
        let mut cdp = Cdp { ws, next: 0 };
        // Every vehicle drawn, at a position, in the page's vehicle table.
        let t0 = Instant::now();
        let first = loop {
            let snap = cdp.snapshot().await;
            let placed = snap["vehicles"]
                .as_object()
                .map_or(0, |v| v.values().filter(|x| x["e"].is_number()).count());
            if placed == 5 && snap["frames"].as_u64() > Some(0) {
                break snap;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(40),
                "the page shows {snap}"
            );
            tokio::time::sleep(Duration::from_millis(250)).await;
        };
        tokio::time::sleep(Duration::from_secs(4)).await;
        let second = cdp.snapshot().await;
        // The picture for docs/ once the chain has turned and settled on its second lane.
        let t0 = Instant::now();
        let late = loop {
            let snap = cdp.snapshot().await;
            if snap["t"].as_f64().unwrap_or(0.0) >= 640.0 || t0.elapsed() > Duration::from_secs(60)
            {
                break snap;
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
        };
        // Zoomed to the fleet, as an operator watching the turn would have it.
        cdp.call(
            "Runtime.evaluate",
            json!({"expression": "document.getElementById('follow').click(); true"}),
        )
        .await;
        tokio::time::sleep(Duration::from_millis(600)).await;
        let shot = cdp
            .call("Page.captureScreenshot", json!({"format": "png"}))
            .await;
        use base64::Engine;
        let png = base64::engine::general_purpose::STANDARD
            .decode(shot["data"].as_str().unwrap())
            .unwrap();
        (first, second, late, png)
    });
    drop(chrome);
    // What the page says it shows: the mission, its five vehicles in the table, and
    // every one moved on in those four wall seconds (80 mission seconds at warp 20).
    assert_eq!(second["mission"], "beyond-chain-5", "{second}");
    assert_eq!(second["rows"], 5, "{second}");
    assert!(second["connected"].as_bool().unwrap(), "{second}");
    assert!(
        second["t"].as_f64() > first["t"].as_f64(),
        "{first} {second}"
    );
    assert!(
        second["clock"].as_str().unwrap().starts_with("t = "),
        "{second}"
    );
    for id in ["auv1", "auv2", "auv3", "auv4", "auv5"] {
        let (a, b) = (&first["vehicles"][id], &second["vehicles"][id]);
        let moved = (b["e"].as_f64().unwrap() - a["e"].as_f64().unwrap())
            .hypot(b["n"].as_f64().unwrap() - a["n"].as_f64().unwrap());
        assert!(moved > 10.0, "{id} moved {moved} m: {a} then {b}");
        assert!(
            b["points"].as_u64() > a["points"].as_u64(),
            "{id}: its track grows"
        );
    }
    // Well after the turn every follower is drawn with the slot its agent steers for and
    // under way (a stalled run once drew them stopped), and the page is on the live feed.
    assert!(late["t"].as_f64() >= Some(640.0), "{late}");
    assert_eq!(late["live"], true, "{late}");
    for id in ["auv2", "auv3", "auv4", "auv5"] {
        let v = &late["vehicles"][id];
        assert_eq!(v["slot"], true, "{id}: {late}");
        assert!(
            v["speed"].as_f64() > Some(1.0),
            "{id} is not under way: {v}"
        );
        // And holding it: the page's distance from the vehicle to that slot (shoal sim:
        // under 0.1 m from 600 s). The page draws the newest navigation and the newest
        // report, each sent at most ten times a wall second (every 2 mission seconds at
        // warp 20), so they may be of different times, and the slot moves on at the
        // formation's 1.5 m/s in between. This is a debug build in real time beside a
        // browser on two cores: its followers were 0.4-2.0 m off in three runs by hand
        // and 2.1 m in a fresh-clone CI run (late messages move them a little), where
        // one that lost its slot was 47-138 m off.
        // 3 m tells the two apart.
        let (off, t, slot_t) = (
            v["slot_off_m"].as_f64().unwrap(),
            v["t"].as_f64().unwrap(),
            v["slot_t"].as_f64().unwrap(),
        );
        let allowed = 3.0 + 1.6 * (t - slot_t).abs();
        assert!(
            off < allowed,
            "{id} is {off} m off its slot (allowed {allowed} m): {v}"
        );
    }
    assert!(
        png.starts_with(b"\x89PNG") && png.len() > 10_000,
        "{} bytes",
        png.len()
    );
    fs::write(s.path("view.png"), &png).unwrap();
    // scripts/view-screenshot.sh keeps it for docs/.
    if let Ok(p) = std::env::var("SHOAL_VIEW_SCREENSHOT") {
        fs::write(p, &png).unwrap();
    }
    let o = wait_up(up, &s.path("up"), Duration::from_secs(240));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_no_process_left(port);
}
