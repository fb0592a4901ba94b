//! `shoal bridge moos` against a scripted MOOSDB: a test thread that speaks MOOS v10
//! with shoal's own codec (a script, not MOOS: the codec itself is cross-tested with
//! pymoos2 in `bridge/src/moos.rs`). It checks the sequence: the handshake, the
//! subscriptions, NAV_* in as `nav`, DESIRED_* out while a setpoint is valid and none
//! after, another helm warned of, a lost MOOSDB retried, a refused name, bad input.

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use shoal_bridge::moos::{decode_packet, encode_packet, kind, packet_len, Msg};
use shoal_core::geodesy::Origin;
use shoal_core::Point;

use crate::common::{
    client, exclusive, free_port, root, runtime, shared, summary, wait_up, Scratch,
};

const MISSION: &str = "configs/geo/lake-latlon.toml";
const ORIGIN: Origin = Origin {
    lat_deg: 46.50,
    lon_deg: 6.63,
};

fn unix_now() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64()
}

fn read_packet(s: &mut TcpStream) -> std::io::Result<Vec<Msg>> {
    let mut buf = vec![0u8; 4];
    s.read_exact(&mut buf)?;
    let len = packet_len(&buf).unwrap().unwrap();
    buf.resize(len, 0);
    s.read_exact(&mut buf[4..])?;
    Ok(decode_packet(&buf).unwrap())
}

/// Accepts one client and shakes hands: its protocol string and name, then a welcome
/// (or, with `refuse`, a poison). Returns the stream and the client's name.
fn accept(l: &TcpListener, refuse: bool) -> (TcpStream, String) {
    // Never forever: a bridge that does not come is a failure, not a hang.
    l.set_nonblocking(true).unwrap();
    let t0 = Instant::now();
    let mut s = loop {
        match l.accept() {
            Ok((s, _)) => break s,
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                assert!(
                    t0.elapsed() < Duration::from_secs(30),
                    "no bridge connected"
                );
                std::thread::sleep(Duration::from_millis(20));
            }
            Err(e) => panic!("{e}"),
        }
    };
    s.set_nonblocking(false).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let mut proto = [0u8; 32];
    s.read_exact(&mut proto).unwrap();
    assert_eq!(&proto[..23], b"ELKS CAN'T DANCE 2/8/10");
    let hello = read_packet(&mut s).unwrap();
    assert_eq!(
        (hello[0].kind, hello[0].key.as_str()),
        (kind::DATA, "asynchronous")
    );
    let name = hello[0].text().unwrap().to_string();
    let reply = if refuse {
        Msg::string(kind::POISON, "", "client name already in use", 0.0)
    } else {
        // As a real MOOSDB welcomes (bridge/testdata/moosdb/welcome.bin): a double (the
        // client's skew) that carries "asynchronous" as its string too.
        Msg {
            community: "auv2".into(),
            src_aux: "hostname=test".into(),
            sval: b"asynchronous".to_vec(),
            ..Msg::double(kind::WELCOME, "", 0.0, unix_now())
        }
    };
    s.write_all(&encode_packet(&[reply])).unwrap();
    (s, name)
}

/// One message of the client's mail, with the wall time it came.
type Mail = (Instant, Msg);
/// The client's mail, as it comes.
type Log = Arc<Mutex<Vec<Mail>>>;

fn collect(mut s: TcpStream, log: Log) {
    std::thread::spawn(move || {
        while let Ok(msgs) = read_packet(&mut s) {
            let now = Instant::now();
            log.lock()
                .unwrap()
                .extend(msgs.into_iter().map(|m| (now, m)));
        }
    });
}

/// NAV_* of a vehicle at `p` (local metres), as uSimMarine posts them, now.
fn nav_mail(p: Point, heading: f64) -> Vec<Msg> {
    let (lat, lon) = ORIGIN.to_lat_lon(p);
    let t = unix_now();
    [
        ("NAV_LAT", lat),
        ("NAV_LONG", lon),
        ("NAV_HEADING", heading),
        ("NAV_SPEED", 1.5),
        ("NAV_DEPTH", 0.0),
    ]
    .iter()
    .map(|(k, v)| Msg {
        src: "uSimMarineV22".into(),
        ..Msg::double(kind::NOTIFY, k, *v, t)
    })
    .collect()
}

struct Kid(Child);
impl Drop for Kid {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn router(s: &Scratch, port: u16) -> Kid {
    let cfg = s.path("router.json5");
    std::fs::write(
        &cfg,
        format!(
            "{{ mode: \"router\", listen: {{ endpoints: [\"tcp/127.0.0.1:{port}\"] }}, scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }} }}"
        ),
    )
    .unwrap();
    let kid = Kid(Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["router", "--zenoh", cfg.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap());
    // Listening before any bridge connects (a bridge without its router exits).
    let t0 = Instant::now();
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no router on {port}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    kid
}

fn bridge(s: &Scratch, port: u16, db: u16, epoch: f64, extra: &[&str]) -> Kid {
    Kid(Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args(["moos", "--mission", MISSION, "--vehicle", "auv2"])
        .args(["--moosdb", &format!("127.0.0.1:{db}")])
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .args(["--epoch", &epoch.to_string()])
        .args(extra)
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(s.path("bridge.stderr")).unwrap())
        .spawn()
        .unwrap())
}

#[test]
fn a_scripted_moosdb_gets_desired_while_the_setpoint_holds_and_nav_comes_back() {
    let _g = shared();
    let s = Scratch::new("bridge-moos");
    let port = free_port();
    let _router = router(&s, port);
    let db = TcpListener::bind("127.0.0.1:0").unwrap();
    let db_port = db.local_addr().unwrap().port();
    let epoch = unix_now();
    let mut kid = bridge(&s, port, db_port, epoch, &[]);

    // The handshake and the subscriptions.
    let (mut conn, name) = accept(&db, false);
    assert_eq!(name, "shoal_bridge_auv2");
    let log: Log = Arc::default();
    collect(conn.try_clone().unwrap(), log.clone());
    let wait_for = |what: &str, f: &dyn Fn(&[Mail]) -> bool| {
        let t0 = Instant::now();
        while !f(&log.lock().unwrap()) {
            assert!(t0.elapsed() < Duration::from_secs(20), "no {what}");
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    wait_for("subscriptions", &|l| {
        l.iter().filter(|(_, m)| m.kind == kind::REGISTER).count() >= 9
    });
    let regs: Vec<String> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, m)| m.kind == kind::REGISTER)
        .map(|(_, m)| m.key.clone())
        .collect();
    for k in [
        "NAV_LAT",
        "NAV_LONG",
        "NAV_HEADING",
        "NAV_SPEED",
        "NAV_DEPTH",
        "DESIRED_HEADING",
        "MOOS_MANUAL_OVERRIDE",
    ] {
        assert!(regs.contains(&k.to_string()), "{k} in {regs:?}");
    }
    assert!(
        !log.lock()
            .unwrap()
            .iter()
            .any(|(_, m)| m.key == "MOOS_MANUAL_OVERRIDE" && m.kind == kind::NOTIFY),
        "the override is the operator's without --take-control"
    );

    // Navigation in, as nav in the mission's metres; a setpoint out, as DESIRED_*.
    let rt = runtime();
    let (nav, status) = rt.block_on(async {
        let z = client(port).await;
        let navs = z.declare_subscriber("shoal/auv2/nav").await.unwrap();
        let stats = z.declare_subscriber("shoal/auv2/bridge/status").await.unwrap();
        let here = Point::new(250.0, -120.0);
        let mut nav = None;
        let t0 = Instant::now();
        while nav.is_none() {
            assert!(t0.elapsed() < Duration::from_secs(20), "no nav");
            conn.write_all(&encode_packet(&nav_mail(here, 93.0))).unwrap();
            if let Ok(Ok(smp)) = tokio::time::timeout(Duration::from_millis(300), navs.recv_async()).await {
                nav = Some(serde_json::from_slice::<serde_json::Value>(&smp.payload().to_bytes()).unwrap());
            }
        }
        let status = loop {
            let smp = tokio::time::timeout(Duration::from_secs(5), stats.recv_async()).await.unwrap().unwrap();
            let v: serde_json::Value = serde_json::from_slice(&smp.payload().to_bytes()).unwrap();
            if v["nav_age_s"].is_number() {
                break v;
            }
        };
        // A track setpoint valid for 1.5 mission seconds from now (warp 1).
        let t = unix_now() - epoch;
        let sp = serde_json::json!({"t_s": t, "heading_deg": 120.0, "speed_mps": 1.2, "mode": "track", "valid_until_s": t + 1.5});
        z.put("shoal/auv2/setpoint", sp.to_string()).await.unwrap();
        // A state its gateway accepted from auv1: a NODE_REPORT for pMarineViewer.
        let heard = serde_json::json!({"tick": 1, "items": [{"src": "auv1", "seq": 4, "t_fix_s": t, "e_m": 300.0,
            "n_m": -100.0, "heading_deg": 90.0, "speed_mps": 1.5, "frame_deg": 90.0}]});
        z.put("shoal/auv2/received", heard.to_string()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(3000)).await;
        // Another helm posts DESIRED_HEADING: the bridge warns of it.
        let helm = Msg { src: "pHelmIvP".into(), ..Msg::double(kind::NOTIFY, "DESIRED_HEADING", 10.0, unix_now()) };
        conn.write_all(&encode_packet(&[helm])).unwrap();
        tokio::time::sleep(Duration::from_millis(500)).await;
        let _ = z.close().await;
        (nav.unwrap(), status)
    });
    assert!((nav["e_m"].as_f64().unwrap() - 250.0).abs() < 0.01, "{nav}");
    assert!((nav["n_m"].as_f64().unwrap() + 120.0).abs() < 0.01, "{nav}");
    assert_eq!(
        (nav["heading_deg"].as_f64(), nav["speed_mps"].as_f64()),
        (Some(93.0), Some(1.5))
    );
    assert!(nav["t_s"].as_f64().unwrap() >= 0.0, "{nav}");
    assert_eq!(status["connected"], true, "{status}");
    let posts: Vec<Mail> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, m)| {
            m.kind == kind::NOTIFY && m.key.starts_with("DESIRED_") && m.src == "shoal_bridge_auv2"
        })
        .cloned()
        .collect();
    let headings: Vec<&Mail> = posts
        .iter()
        .filter(|(_, m)| m.key == "DESIRED_HEADING")
        .collect();
    // At 10 Hz for about 1.5 s: a dozen or so, every one the setpoint's; none of depth
    // (lake-latlon's vehicles are at the surface).
    assert!(
        headings.len() >= 8,
        "{} DESIRED_HEADING posts",
        headings.len()
    );
    let vals: Vec<f64> = headings.iter().map(|(_, m)| m.val).collect();
    assert!(vals.iter().all(|v| (v - 120.0).abs() < 1e-9), "{vals:?}");
    assert!(posts
        .iter()
        .any(|(_, m)| m.key == "DESIRED_SPEED" && m.val == 1.2));
    assert!(!posts.iter().any(|(_, m)| m.key == "DESIRED_DEPTH"));
    // Then nothing: the last post came well before the end (the setpoint expired).
    let span = headings.last().unwrap().0 - headings[0].0;
    assert!(span < Duration::from_millis(2200), "posted for {span:?}");
    let reports: Vec<String> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, m)| m.key == "NODE_REPORT")
        .filter_map(|(_, m)| m.text().map(String::from))
        .collect();
    assert_eq!(reports.len(), 1, "{reports:?}");
    assert!(
        reports[0].starts_with("NAME=auv1,X=300.00,Y=-100.00,"),
        "{}",
        reports[0]
    );
    assert!(
        reports[0].contains(",SPD=1.50,HDG=90.0,DEP=0.0,") && reports[0].ends_with("TYPE=KAYAK"),
        "{}",
        reports[0]
    );
    let err = std::fs::read_to_string(s.path("bridge.stderr")).unwrap();
    assert!(err.contains("the track setpoint expired at"), "{err}");
    assert!(
        err.contains("pHelmIvP posts DESIRED_HEADING too: two clients must never both steer"),
        "{err}"
    );

    // The MOOSDB goes away: the bridge says so and comes back, subscribing again.
    conn.shutdown(std::net::Shutdown::Both).unwrap();
    drop(conn);
    let (conn2, _) = accept(&db, false);
    let log2: Log = Arc::default();
    collect(conn2, log2.clone());
    let t0 = Instant::now();
    while log2
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, m)| m.kind == kind::REGISTER)
        .count()
        < 9
    {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no subscriptions after the reconnection"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let err = std::fs::read_to_string(s.path("bridge.stderr")).unwrap();
    assert!(err.contains("lost the MOOSDB at 127.0.0.1:"), "{err}");
    assert!(
        kid.0.try_wait().unwrap().is_none(),
        "it does not exit on a lost MOOSDB"
    );
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(kid.0.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    assert_eq!(kid.0.wait().unwrap().code(), Some(143));
}

#[test]
fn a_refused_name_and_bad_input_exit_2_and_say_why() {
    let _g = shared();
    let s = Scratch::new("bridge-moos-bad");
    let port = free_port();
    let _router = router(&s, port);
    let db = TcpListener::bind("127.0.0.1:0").unwrap();
    let db_port = db.local_addr().unwrap().port();
    let mut kid = bridge(&s, port, db_port, unix_now(), &[]);
    let _conn = accept(&db, true);
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = kid.0.try_wait().unwrap() {
            break st;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "still running after a refusal"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert_eq!(status.code(), Some(2));
    let err = std::fs::read_to_string(s.path("bridge.stderr")).unwrap();
    assert!(
        err.contains("the MOOSDB refused \"shoal_bridge_auv2\": client name already in use"),
        "{err}"
    );

    // --interface says what it publishes and subscribes to, and starts nothing.
    let o = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args([
            "moos",
            "--mission",
            MISSION,
            "--vehicle",
            "auv2",
            "--moosdb",
            "localhost:9000",
            "--interface",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for k in [
        "subscribes:",
        "shoal/auv2/setpoint",
        "publishes:",
        "shoal/auv2/nav",
        "shoal/auv2/bridge/status",
        "DESIRED_HEADING",
    ] {
        assert!(text.contains(k), "{k}: {text}");
    }

    let moos_file = s.path("auv2.moos");
    std::fs::write(
        &moos_file,
        "Community = auv2\nMOOSTimeWarp = 10\nLatOrigin = 46.5\nLongOrigin = 6.64\n",
    )
    .unwrap();
    let cases: [(&[&str], &str); 5] = [
        (
            &[
                "--mission",
                MISSION,
                "--vehicle",
                "auv2",
                "--moosdb",
                "localhost",
            ],
            "--moosdb: \"localhost\": expected HOST:PORT",
        ),
        (
            &[
                "--mission",
                MISSION,
                "--vehicle",
                "auv9",
                "--moosdb",
                "localhost:9000",
            ],
            "no vehicle \"auv9\"",
        ),
        (
            &[
                "--mission",
                "configs/paper/fig2-constrained.toml",
                "--vehicle",
                "auv2",
                "--moosdb",
                "localhost:9000",
            ],
            "[origin]: needed by the MOOS bridge",
        ),
        (
            &[
                "--mission",
                MISSION,
                "--vehicle",
                "auv2",
                "--moosdb",
                "localhost:9000",
                "--moos-file",
                moos_file.to_str().unwrap(),
            ],
            "from the mission's [origin]",
        ),
        (
            &[
                "--mission",
                MISSION,
                "--vehicle",
                "auv2",
                "--moosdb",
                "localhost:9000",
                "--moos-file",
                moos_file.to_str().unwrap(),
            ],
            "MOOSTimeWarp 10 differs from --warp 1",
        ),
    ];
    for (args, needle) in cases {
        let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args(["bridge", "moos"])
            .args(args)
            .current_dir(root())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
}

/// Against a real MOOSDB, where one is installed: `SHOAL_MOOS_BIN=DIR` names a folder
/// holding `MOOSDB` (built by hand from MOOS-IvP's or core-moos's public sources;
/// nothing of it is in this repository). A client of the test's own posts NAV_* through
/// the DB and reads back what the bridge posts; a second bridge of the same name is
/// refused by the DB itself. Without the variable it says so and checks nothing.
#[test]
fn against_a_real_moosdb_where_one_is_installed() {
    let Some(dir) = std::env::var_os("SHOAL_MOOS_BIN") else {
        eprintln!("skipped: SHOAL_MOOS_BIN is not set (a folder with MOOSDB, built from MOOS-IvP's public sources: docs/bridges.md)");
        return;
    };
    let _g = shared();
    let s = Scratch::new("bridge-moosdb");
    let port = free_port();
    let _router = router(&s, port);
    let db_port = free_port();
    let _db = Kid(Command::new(std::path::Path::new(&dir).join("MOOSDB"))
        .args([
            format!("--moos_port={db_port}"),
            "--moos_community=auv2".into(),
        ])
        .stdout(std::fs::File::create(s.path("moosdb.log")).unwrap())
        .stderr(Stdio::null())
        .spawn()
        .expect("SHOAL_MOOS_BIN/MOOSDB runs"));
    let t0 = Instant::now();
    let mut nav = loop {
        if let Ok(c) = TcpStream::connect(("127.0.0.1", db_port)) {
            break c;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no MOOSDB on {db_port}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    // The test's own client: what uSimMarine would be.
    nav.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    nav.write_all(&shoal_bridge::moos::handshake("nav_source", unix_now()))
        .unwrap();
    let w = shoal_bridge::moos::welcome(&read_packet(&mut nav).unwrap()).unwrap();
    assert_eq!((w.community.as_str(), w.asynchronous), ("auv2", true));
    let mut poster = shoal_bridge::moos::Poster::new("nav_source");
    let regs: Vec<Msg> = ["DESIRED_HEADING", "DESIRED_SPEED"]
        .iter()
        .map(|k| poster.register(k, 0.0, unix_now()))
        .collect();
    nav.write_all(&encode_packet(&regs)).unwrap();
    let log: Log = Arc::default();
    collect(nav.try_clone().unwrap(), log.clone());

    let epoch = unix_now();
    let _bridge = bridge(&s, port, db_port, epoch, &[]);
    let rt = runtime();
    let got = rt.block_on(async {
        let z = client(port).await;
        let navs = z.declare_subscriber("shoal/auv2/nav").await.unwrap();
        let here = Point::new(-80.0, 40.0);
        let mut got = None;
        let t0 = Instant::now();
        while got.is_none() {
            assert!(t0.elapsed() < Duration::from_secs(30), "no nav through the MOOSDB");
            let mail: Vec<Msg> = nav_mail(here, 10.0)
                .into_iter()
                .map(|m| poster.notify(&m.key, m.val, m.time))
                .collect();
            nav.write_all(&encode_packet(&mail)).unwrap();
            if let Ok(Ok(smp)) = tokio::time::timeout(Duration::from_millis(300), navs.recv_async()).await {
                got = Some(serde_json::from_slice::<serde_json::Value>(&smp.payload().to_bytes()).unwrap());
            }
        }
        let t = unix_now() - epoch;
        let sp = serde_json::json!({"t_s": t, "heading_deg": 200.0, "speed_mps": 1.1, "valid_until_s": t + 1.0});
        z.put("shoal/auv2/setpoint", sp.to_string()).await.unwrap();
        tokio::time::sleep(Duration::from_millis(2500)).await;
        let _ = z.close().await;
        got.unwrap()
    });
    assert!((got["e_m"].as_f64().unwrap() + 80.0).abs() < 0.01, "{got}");
    assert!((got["n_m"].as_f64().unwrap() - 40.0).abs() < 0.01, "{got}");
    let headings: Vec<f64> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, m)| {
            m.kind == kind::NOTIFY && m.key == "DESIRED_HEADING" && m.src == "shoal_bridge_auv2"
        })
        .map(|(_, m)| m.val)
        .collect();
    assert!(headings.len() >= 5, "{headings:?}");
    assert!(
        headings.iter().all(|h| (h - 200.0).abs() < 1e-9),
        "{headings:?}"
    );

    // A second bridge of the same name: the MOOSDB itself refuses it.
    let o = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args(["moos", "--mission", MISSION, "--vehicle", "auv2"])
        .args(["--moosdb", &format!("127.0.0.1:{db_port}")])
        .args(["--connect", &format!("tcp/127.0.0.1:{port}")])
        .current_dir(root())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("already exists"), "{err}");
}

/// The `.moos` file of one simulated MOOS-IvP vehicle at lake-latlon's origin: MOOSDB on
/// `port`, uSimMarineV22 (alpha's model) and pMarinePIDV22 (alpha's gains, no depth
/// control, helm and nav thresholds 2 s) at `warp`.
fn moos_file(port: u16, warp: f64) -> String {
    community_file(port, warp, "auv2", (46.50, 6.63), (0.0, 0.0, 0.0))
}

/// [`moos_file`] for community `name` at origin `(lat, lon)`, its vehicle starting at
/// `(x, y, heading)` on MOOS's grid.
fn community_file(
    port: u16,
    warp: f64,
    name: &str,
    origin: (f64, f64),
    start: (f64, f64, f64),
) -> String {
    format!(
        "ServerHost = localhost\nServerPort = {port}\nCommunity = {name}\nMOOSTimeWarp = {warp}\n\
         LatOrigin = {}\nLongOrigin = {}\n\n\
         ProcessConfig = uSimMarineV22\n{{\n  AppTick = 10\n  CommsTick = 10\n  start_pos = x={}, y={}, heading={}, speed=0\n  prefix = NAV\n  turn_rate = 95\n  thrust_map = 0:0, 20:1, 40:2, 60:3, 80:4, 100:5\n  turn_spd_loss = 0.4\n}}\n\n\
         ProcessConfig = pMarinePIDV22\n{{\n  AppTick = 20\n  CommsTick = 20\n  depth_control = false\n  active_start = true\n  tardy_helm_threshold = 2.0\n  tardy_nav_threshold = 2.0\n  \
         yaw_pid_kp = 0.9\n  yaw_pid_kd = 0.3\n  yaw_pid_ki = 0.3\n  yaw_pid_integral_limit = 0.07\n  speed_pid_kp = 1.0\n  speed_pid_kd = 0.0\n  speed_pid_ki = 0.0\n  speed_pid_integral_limit = 0.07\n  maxrudder = 100\n  maxthrust = 100\n  speed_factor = 20\n}}\n",
        origin.0, origin.1, start.0, start.1, start.2
    )
}

/// The folder `SHOAL_MOOS_BIN` names, when it has MOOSDB, uSimMarineV22 and
/// pMarinePIDV22; else `None`, having said why the caller skips.
fn moos_ivp_bin() -> Option<std::path::PathBuf> {
    let Some(dir) = std::env::var_os("SHOAL_MOOS_BIN") else {
        eprintln!("skipped: SHOAL_MOOS_BIN is not set (a folder with MOOSDB, uSimMarineV22 and pMarinePIDV22, built from MOOS-IvP's public sources: docs/bridges.md)");
        return None;
    };
    let dir = std::path::PathBuf::from(dir);
    if !["MOOSDB", "uSimMarineV22", "pMarinePIDV22"]
        .iter()
        .all(|a| dir.join(a).is_file())
    {
        eprintln!(
            "skipped: SHOAL_MOOS_BIN={} has no MOOSDB, uSimMarineV22 and pMarinePIDV22",
            dir.display()
        );
        return None;
    }
    Some(dir)
}

/// One MOOS community from `bin`: its MOOSDB on `port` (waited for), then uSimMarineV22
/// and pMarinePIDV22, all reading `file`, logging into `s` under `name`. Each is given
/// its name as the second argument: run by its path, an application would take the
/// path as its name and miss its ProcessConfig block.
fn community(
    bin: &std::path::Path,
    s: &Scratch,
    name: &str,
    file: &std::path::Path,
    port: u16,
) -> Vec<Kid> {
    let app = |exe: &str| {
        Kid(Command::new(bin.join(exe))
            .args([file.to_str().unwrap(), exe])
            .stdout(std::fs::File::create(s.path(&format!("{name}-{exe}.log"))).unwrap())
            .stderr(Stdio::null())
            .spawn()
            .unwrap())
    };
    let db = app("MOOSDB");
    let t0 = Instant::now();
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no MOOSDB on {port}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    vec![db, app("uSimMarineV22"), app("pMarinePIDV22")]
}

/// Against MOOS-IvP itself, where it is installed: `SHOAL_MOOS_BIN=DIR` holding
/// `MOOSDB`, `uSimMarineV22` and `pMarinePIDV22` (built by hand from moos-ivp's public
/// sources; nothing of it is in this repository). One vehicle: the bridge, with
/// --take-control, steers uSimMarine through pMarinePID by the setpoints the test puts
/// (as an agent would), and once they stop, the last expires, the bridge posts nothing,
/// and pMarinePID declares PID_STALE and the vehicle slows to a stop. Without the
/// variable (or without the two applications in DIR) it says so and checks nothing.
#[test]
fn against_moos_ivp_usimmarine_and_pmarinepid_where_installed() {
    let Some(dir) = moos_ivp_bin() else {
        return;
    };
    let _g = shared();
    let s = Scratch::new("bridge-moos-ivp");
    let port = free_port();
    let _router = router(&s, port);
    let db_port = free_port();
    let warp = 10.0;
    let file = s.path("auv2.moos");
    std::fs::write(&file, moos_file(db_port, warp)).unwrap();
    let _community = community(&dir, &s, "auv2", &file, db_port);
    let mut watch = TcpStream::connect(("127.0.0.1", db_port)).unwrap();
    // The test's own client watches what the vehicle does.
    watch
        .set_read_timeout(Some(Duration::from_secs(30)))
        .unwrap();
    watch
        .write_all(&shoal_bridge::moos::handshake(
            "shoal_test_watch",
            unix_now() * warp,
        ))
        .unwrap();
    shoal_bridge::moos::welcome(&read_packet(&mut watch).unwrap()).unwrap();
    let mut poster = shoal_bridge::moos::Poster::new("shoal_test_watch");
    let regs: Vec<Msg> = [
        "PID_STALE",
        "NAV_SPEED",
        "NAV_HEADING",
        "NAV_X",
        "NAV_Y",
        "DESIRED_THRUST",
    ]
    .iter()
    .map(|k| poster.register(k, 0.0, unix_now() * warp))
    .collect();
    watch.write_all(&encode_packet(&regs)).unwrap();
    let log: Log = Arc::default();
    collect(watch.try_clone().unwrap(), log.clone());
    // A client that says nothing is dropped by the MOOSDB as lazy: a timing message
    // every half second, as an asynchronous client sends.
    let mut ticker = watch.try_clone().unwrap();
    std::thread::spawn(move || {
        let p = shoal_bridge::moos::Poster::new("shoal_test_watch");
        while ticker
            .write_all(&encode_packet(&[p.timing(unix_now() * warp)]))
            .is_ok()
        {
            std::thread::sleep(Duration::from_millis(500));
        }
    });

    let epoch = unix_now();
    let warp_s = warp.to_string();
    let _bridge = bridge(
        &s,
        port,
        db_port,
        epoch,
        &[
            "--warp",
            &warp_s,
            "--moos-file",
            file.to_str().unwrap(),
            "--take-control",
        ],
    );
    let rt = runtime();
    let navs: Arc<Mutex<Vec<serde_json::Value>>> = Arc::default();
    let steered = rt.block_on(async {
        let z = client(port).await;
        let seen = navs.clone();
        let _sub = z
            .declare_subscriber("shoal/auv2/nav")
            .callback(move |smp| {
                if let Ok(v) = serde_json::from_slice(&smp.payload().to_bytes()) {
                    seen.lock().unwrap().push(v);
                }
            })
            .await
            .unwrap();
        // Setpoints as an agent sends them, 6 wall s (60 mission s): east at 1.5 m/s.
        let t_end = Instant::now() + Duration::from_secs(6);
        while Instant::now() < t_end {
            let t = (unix_now() - epoch) * warp;
            let sp = serde_json::json!({"t_s": t, "heading_deg": 90.0, "speed_mps": 1.5, "valid_until_s": t + 3.0});
            z.put("shoal/auv2/setpoint", sp.to_string()).await.unwrap();
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let steered = navs.lock().unwrap().last().cloned().expect("nav from the bridge");
        // Then silence: the setpoint expires, and pMarinePID's staleness stops the vehicle.
        tokio::time::sleep(Duration::from_secs(5)).await;
        let _ = z.close().await;
        steered
    });
    let navs = navs.lock().unwrap().clone();
    let heading = steered["heading_deg"].as_f64().unwrap();
    let speed = steered["speed_mps"].as_f64().unwrap();
    assert!(
        (heading - 90.0).abs() < 10.0,
        "steered to {heading}°: {steered}"
    );
    assert!(
        (speed - 1.5).abs() < 0.4,
        "steered at {speed} m/s: {steered}"
    );
    let last = navs.last().unwrap();
    assert!(
        last["speed_mps"].as_f64().unwrap() < 0.3,
        "still under way after the expiry: {last}"
    );
    assert_eq!(last["setpoint_expired"], true, "{last}");
    let stale: Vec<String> = log
        .lock()
        .unwrap()
        .iter()
        .filter(|(_, m)| m.key == "PID_STALE")
        .filter_map(|(_, m)| m.text().map(String::from))
        .collect();
    assert!(
        stale
            .iter()
            .any(|s| s.starts_with("Stale DesHdg") || s.starts_with("Stale DesSpd")),
        "no PID_STALE: {stale:?}"
    );
    // Where MOOS's own grid (NAV_X, NAV_Y) and shoal's metres from NAV_LAT/NAV_LONG put
    // the vehicle, for the record (docs/bridges.md).
    let newest = |k: &str| {
        log.lock()
            .unwrap()
            .iter()
            .rev()
            .find(|(_, m)| m.key == k)
            .map(|(_, m)| m.val)
            .unwrap()
    };
    eprintln!(
        "moos-ivp: steered {heading:.1}° at {speed:.2} m/s; at the end nav ({:.2}, {:.2}) m, NAV_X/NAV_Y ({:.2}, {:.2}) m; PID_STALE: {:?}",
        last["e_m"].as_f64().unwrap(),
        last["n_m"].as_f64().unwrap(),
        newest("NAV_X"),
        newest("NAV_Y"),
        stale.first()
    );
}

/// A scripted frontseat behind a scripted MOOSDB (a script, not an autopilot): a
/// kinematic vehicle that turns towards `DESIRED_HEADING` at up to 20°/s and takes
/// `DESIRED_SPEED` with a 2 s lag, stops when they are 2 s old (as pMarinePID's
/// staleness would), and posts NAV_* every 50 wall ms at MOOS time (Unix time times
/// `warp`). It runs until the bridge hangs up, and returns the DESIRED_HEADING posts it
/// took.
fn scripted_frontseat(
    l: TcpListener,
    start: Point,
    heading_deg: f64,
    warp: f64,
) -> std::thread::JoinHandle<usize> {
    std::thread::spawn(move || {
        let (mut conn, _) = accept(&l, false);
        conn.set_read_timeout(Some(Duration::from_millis(5)))
            .unwrap();
        let (mut p, mut hdg, mut spd) = (start, heading_deg, 0.0f64);
        let (mut want_hdg, mut want_spd, mut heard_t) = (heading_deg, 0.0, f64::NEG_INFINITY);
        let mut posts = 0;
        let mut last = Instant::now();
        let mut pending: Vec<u8> = Vec::new();
        loop {
            // Mail from the bridge (whole packets only).
            let mut buf = [0u8; 4096];
            match conn.read(&mut buf) {
                Ok(0) => return posts,
                Ok(n) => pending.extend_from_slice(&buf[..n]),
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(_) => return posts,
            }
            while let Ok(Some(len)) = packet_len(&pending) {
                if pending.len() < len {
                    break;
                }
                let packet: Vec<u8> = pending.drain(..len).collect();
                for m in decode_packet(&packet).unwrap() {
                    if m.kind != kind::NOTIFY {
                        continue;
                    }
                    match m.key.as_str() {
                        "DESIRED_HEADING" => {
                            want_hdg = m.val;
                            heard_t = unix_now() * warp;
                            posts += 1;
                        }
                        "DESIRED_SPEED" => want_spd = m.val,
                        _ => {}
                    }
                }
            }
            let dt_wall = last.elapsed().as_secs_f64();
            if dt_wall < 0.05 {
                continue;
            }
            last = Instant::now();
            let dt = dt_wall * warp;
            let now = unix_now() * warp;
            let (goal_hdg, goal_spd) = if now - heard_t > 2.0 {
                (hdg, 0.0)
            } else {
                (want_hdg, want_spd)
            };
            let turn = ((goal_hdg - hdg + 540.0) % 360.0) - 180.0;
            hdg = (hdg + turn.clamp(-20.0 * dt, 20.0 * dt) + 360.0) % 360.0;
            spd += (goal_spd - spd) * (dt / 2.0).min(1.0);
            let h = hdg.to_radians();
            p = Point::new(p.e + spd * h.sin() * dt, p.n + spd * h.cos() * dt);
            let mut mail = nav_mail(p, hdg);
            for m in &mut mail {
                m.time = now;
                if m.key == "NAV_SPEED" {
                    m.val = spd;
                }
            }
            if conn.write_all(&encode_packet(&mail)).is_err() {
                return posts;
            }
        }
    })
}

/// `shoal up --bridge BRIDGE` on beyond-paper fig2-constrained to 150 s at warp 10, at
/// the test origin, every vehicle knowing where it is (as the scripts do: the error is
/// the formation's alone), with `extra` flags; waits for it and asserts that it
/// succeeded.
fn up_bridged(out: &std::path::Path, bridge: &str, extra: &[&str]) {
    let mut args = vec![
        "--set",
        "duration_s=150",
        "--set",
        "navigation.kind=perfect",
        "--set",
        "origin.lat_deg=46.5",
        "--set",
        "origin.lon_deg=6.63",
        "--bridge",
        bridge,
    ];
    args.extend(extra);
    let up = crate::common::up_with(
        "configs/beyond-paper/fig2-constrained.toml",
        out,
        free_port(),
        "10",
        &args,
    );
    let o = wait_up(up, out, Duration::from_secs(120));
    assert!(
        o.status.success(),
        "{}: {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
}

/// `shoal up --bridge`: fig2-constrained (shoal's methods) at the test origin with its
/// follower behind a bridge to a scripted frontseat. The world moves auv2 not: it is
/// where the script's NAV_LAT/NAV_LONG put it, its sound leaves from there, and the
/// agent steers it through the bridge, holding its slot; the run folder is written as
/// for any run, and the bridge is stopped at the end.
#[test]
fn shoal_up_bridge_runs_a_formation_whose_follower_is_an_external_vehicle() {
    let _g = shared();
    let s = Scratch::new("up-bridge");
    let db = TcpListener::bind("127.0.0.1:0").unwrap();
    let db_addr = format!("127.0.0.1:{}", db.local_addr().unwrap().port());
    let warp = 10.0;
    // auv2's start in the mission: 40 m west of the leader, heading east.
    let front = scripted_frontseat(db, Point::new(-40.0, 0.0), 90.0, warp);
    let out = s.path("up");
    up_bridged(
        &out,
        &format!("auv2=moos:{db_addr}"),
        &["--record-vehicles"],
    );
    let posts = front.join().unwrap();
    // The agent steered it: the bridge posted every control period of the run (150
    // mission s at 10 Hz is 1,500; the script reads at its own pace).
    assert!(posts > 500, "{posts} DESIRED_HEADING posts");
    // The mission as run says so; the world took it from its nav.
    let as_run = std::fs::read_to_string(out.join("mission-as-run.toml")).unwrap();
    assert!(as_run.contains("external"), "{as_run}");
    let world = std::fs::read_to_string(out.join("logs/channel-sim.log")).unwrap();
    assert!(world.contains("external auv2 reports itself at"), "{world}");
    let bridge_log = std::fs::read_to_string(out.join("logs/bridge-auv2.log")).unwrap();
    assert!(
        bridge_log.contains("connected to 127.0.0.1:"),
        "{bridge_log}"
    );
    // The follower moved with its leader and held its slot after settle_s: the script
    // is not the mission's model (shoal sim: 0.27 m; a run here 0.37 m).
    let sum = summary(&out);
    let f = &sum["followers"]["auv2"];
    let rms = f["heading_frame"]["rms_error_m"].as_f64().unwrap();
    eprintln!("up --bridge: auv2 (scripted frontseat) heading-frame rms {rms:.2} m: {f}");
    assert!(rms < 2.0, "{f}");
    let trace = std::fs::read_to_string(out.join("trace.csv")).unwrap();
    let last_e: f64 = trace
        .lines()
        .rev()
        .find(|l| l.split(',').nth(1) == Some("auv2"))
        .and_then(|l| l.split(',').nth(2))
        .unwrap()
        .parse()
        .unwrap();
    assert!(last_e > 100.0, "auv2 ended at e = {last_e} m");
    // Each vehicle's own record merges as for any run (the external one's recorder has
    // its bridge's nav), to the run's figures.
    let merged = s.path("merged");
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .arg("merge")
        .arg(out.join("vehicles/auv1"))
        .arg(out.join("vehicles/auv2"))
        .arg("--out")
        .arg(&merged)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let merged_rms = summary(&merged)["followers"]["auv2"]["heading_frame"]["rms_error_m"]
        .as_f64()
        .unwrap();
    assert!(
        (merged_rms - rms).abs() < 0.05 * rms.max(1.0),
        "merged {merged_rms} m, run {rms} m"
    );
}

/// `shoal up --bridge` refuses what it cannot run, with exit 2, before anything starts;
/// `shoal sim` refuses a mission with an external vehicle, which it cannot simulate.
#[test]
fn a_bridge_up_refuses_bad_input_and_sim_refuses_an_external_vehicle() {
    let s = Scratch::new("up-bridge-bad");
    let fig2 = "configs/beyond-paper/fig2-constrained.toml";
    let origin = [
        "--set",
        "origin.lat_deg=46.5",
        "--set",
        "origin.lon_deg=6.63",
    ];
    for (extra, says) in [
        (
            vec!["--bridge", "auv9=moos:127.0.0.1:9000"],
            "--bridge auv9=moos:127.0.0.1:9000: no vehicle \"auv9\"",
        ),
        (
            vec!["--bridge", "auv2=mavlink:serial:/dev/ttyACM0:115200"],
            "a serial autopilot goes through mavlink-router",
        ),
        (
            vec!["--bridge", "auv2=moos:127.0.0.1"],
            "expected HOST:PORT",
        ),
        (
            vec![
                "--bridge",
                "auv2=moos:127.0.0.1:9000",
                "--bridge",
                "auv2=moos:127.0.0.1:9001",
            ],
            "auv2 has a bridge already",
        ),
        (
            vec!["--bridge", "auv2=moos:127.0.0.1:9000", "--lockstep"],
            "--lockstep: not with --bridge",
        ),
    ] {
        let out = s.path("up");
        let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args(["up", fig2, "--out", out.to_str().unwrap()])
            .args(origin)
            .args(&extra)
            .current_dir(root())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{extra:?}: {err}");
        assert!(err.contains(says), "{extra:?}: {err}");
        assert!(!out.exists(), "{extra:?}: a run folder was made");
    }
    // Without [origin]: a MOOS vehicle's position is latitude and longitude.
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["up", fig2, "--bridge", "auv2=moos:127.0.0.1:9000"])
        .current_dir(root())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("[origin]: needed by a bridge"), "{err}");
    // shoal sim (and sweep, bench) cannot move an external vehicle.
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["sim", fig2, "--set", "vehicle.auv2.external=true"])
        .args(["--out", s.path("sim").to_str().unwrap()])
        .current_dir(root())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("vehicle.auv2.external: auv2 external") && err.contains("shoal up"),
        "{err}"
    );
}

/// The vehicle model fitted to uSimMarineV22 steered by pMarinePIDV22 with
/// [`community_file`]'s settings, from their equations at 1.5 m/s (docs/bridges.md
/// derives it): `--set`s for every vehicle.
const USIMMARINE_MODEL: [&str; 8] = [
    "vehicle.*.model.nomoto_k_per_s=0.855",
    "vehicle.*.model.nomoto_t_s=0.1",
    "vehicle.*.model.rudder_max_deg=20",
    "vehicle.*.model.heading_kp=0.18",
    "vehicle.*.model.heading_kd=0.06",
    "vehicle.*.model.heading_ki=0.0",
    "vehicle.*.model.surge_tau_s=0.1",
    "vehicle.*.model.speed_max_mps=5.0",
];

/// A formation of MOOS vehicles, where MOOS-IvP is installed (`SHOAL_MOOS_BIN`): each
/// vehicle of `mission` its own MOOS community (MOOSDB, uSimMarineV22, pMarinePIDV22 at
/// `MOOSTimeWarp` 10) behind `shoal up --bridge`, the water channel-sim's. Returns the
/// follower's heading-frame RMS error from the run, and `shoal sim`'s of the same
/// mission with the vehicle model fitted to uSimMarine's.
fn moos_formation(mission: &str, tag: &str) -> Option<(f64, f64)> {
    let dir = moos_ivp_bin()?;
    let s = Scratch::new(tag);
    let warp = 10.0;
    // On UTM's central meridian (9° E), where MOOS's grid is true east-north, so that
    // uSimMarine's start_pos is the mission's start.
    let origin = (46.5, 9.0);
    let starts = [("auv1", 0.0, 0.0), ("auv2", -40.0, 0.0)];
    let mut kids = Vec::new();
    let mut flags: Vec<String> = Vec::new();
    for (id, x, y) in starts {
        let port = free_port();
        let file = s.path(&format!("{id}.moos"));
        std::fs::write(&file, community_file(port, warp, id, origin, (x, y, 90.0))).unwrap();
        kids.extend(community(&dir, &s, id, &file, port));
        flags.extend(["--bridge".into(), format!("{id}=moos:127.0.0.1:{port}")]);
    }
    // What both runs share: the origin, every vehicle knowing where it is (as
    // uSimMarine's do) and starting at rest (as uSimMarine's do).
    let mut sets: Vec<String> = vec![
        "origin.lat_deg=46.5".into(),
        "origin.lon_deg=9.0".into(),
        "navigation.kind=perfect".into(),
        "vehicle.*.start.speed_mps=0".into(),
    ];
    sets.extend(USIMMARINE_MODEL.iter().map(|m| m.to_string()));
    let set_args: Vec<String> = sets
        .iter()
        .flat_map(|s| ["--set".to_string(), s.clone()])
        .collect();
    let out = s.path("up");
    let mut args: Vec<&str> = set_args.iter().map(String::as_str).collect();
    args.extend(flags.iter().map(String::as_str));
    args.push("--take-control");
    let up = crate::common::up_with(mission, &out, free_port(), "10", &args);
    let o = wait_up(up, &out, Duration::from_secs(180));
    assert!(
        o.status.success(),
        "{}: {}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    drop(kids);
    let rms = |dir: &std::path::Path| {
        summary(dir)["followers"]["auv2"]["heading_frame"]["rms_error_m"]
            .as_f64()
            .unwrap()
    };
    let sim_out = s.path("sim");
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args([
            "sim",
            mission,
            "--quiet",
            "--out",
            sim_out.to_str().unwrap(),
        ])
        .args(&set_args)
        .current_dir(root())
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    Some((rms(&out), rms(&sim_out)))
}

/// fig2-constrained, the paper's and shoal's, with MOOS-IvP vehicles: the follower's
/// error within 20 % or 2 m (the larger) of shoal sim's on the fitted model.
#[test]
fn a_formation_of_moos_ivp_vehicles_where_installed_is_within_20_percent_of_shoal_sim() {
    let _g = exclusive();
    for (mission, tag) in [
        ("configs/paper/fig2-constrained.toml", "moos-fig2-paper"),
        (
            "configs/beyond-paper/fig2-constrained.toml",
            "moos-fig2-beyond",
        ),
    ] {
        let Some((moos, sim)) = moos_formation(mission, tag) else {
            return;
        };
        eprintln!("moos-ivp formation: {mission}: auv2 heading-frame rms {moos:.2} m with MOOS-IvP vehicles, {sim:.2} m in shoal sim");
        let tol = (0.2 * sim).max(2.0);
        assert!(
            (moos - sim).abs() <= tol,
            "{mission}: {moos:.2} m with MOOS-IvP, {sim:.2} m in shoal sim (tolerance {tol:.2} m)"
        );
    }
}

mod mavlink_peer {
    //! `shoal bridge mavlink` against a **scripted** ArduSub: a test thread that speaks
    //! MAVLink 2 over UDP with the `mavlink` crate (a script, not an autopilot: the
    //! messages themselves are cross-tested with pymavlink in
    //! `bridge/src/mavlink_bridge.rs`). It checks the sequence: the companion heartbeat,
    //! the telemetry requests, nav in, nothing while the autopilot is not armed in
    //! ALT_HOLD, attitude and thrust targets while the setpoint is valid and none after,
    //! a refused TCP link retried.

    use super::*;
    use mavlink::dialects::ardupilotmega::{
        MavCmd, MavMessage, MavType, ATTITUDE_DATA, GLOBAL_POSITION_INT_DATA, VFR_HUD_DATA,
    };
    use mavlink::MavHeader;
    use shoal_bridge::mavlink_bridge::{ardupilot_heartbeat, decode_all, encode};
    use std::net::UdpSocket;

    fn mav_bridge(s: &Scratch, port: u16, connect: &str, epoch: f64, extra: &[&str]) -> Kid {
        Kid(Command::new(env!("CARGO_BIN_EXE_bridge"))
            .args(["mavlink", "--mission", MISSION, "--vehicle", "auv2"])
            .args(["--connect", connect])
            .args(["--bus", &format!("tcp/127.0.0.1:{port}")])
            .args(["--epoch", &epoch.to_string()])
            .args(extra)
            .current_dir(root())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(s.path("bridge.stderr")).unwrap())
            .spawn()
            .unwrap())
    }

    fn beat(custom_mode: u32, armed: bool) -> MavMessage {
        ardupilot_heartbeat(MavType::MAV_TYPE_SUBMARINE, custom_mode, armed)
    }

    /// The telemetry of a sub at local `p`, heading east at 0.5 m/s, 2 m down, its EKF
    /// with an absolute position.
    fn telemetry(p: Point) -> Vec<MavMessage> {
        let (lat, lon) = ORIGIN.to_lat_lon(p);
        vec![
            MavMessage::EKF_STATUS_REPORT(
                mavlink::dialects::ardupilotmega::EKF_STATUS_REPORT_DATA {
                    flags: mavlink::dialects::ardupilotmega::EkfStatusFlags::EKF_POS_HORIZ_ABS,
                    ..mavlink::dialects::ardupilotmega::EKF_STATUS_REPORT_DATA::DEFAULT
                },
            ),
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                lat: (lat * 1e7).round() as i32,
                lon: (lon * 1e7).round() as i32,
                relative_alt: -2000,
                ..GLOBAL_POSITION_INT_DATA::DEFAULT
            }),
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                yaw: std::f32::consts::FRAC_PI_2,
                ..ATTITUDE_DATA::DEFAULT
            }),
            MavMessage::VFR_HUD(VFR_HUD_DATA {
                groundspeed: 0.5,
                ..VFR_HUD_DATA::DEFAULT
            }),
        ]
    }

    /// What the scripted autopilot got, with when.
    type Got = Arc<Mutex<Vec<(Instant, MavHeader, MavMessage)>>>;

    #[test]
    fn a_scripted_ardusub_is_steered_only_armed_in_alt_hold_and_only_while_the_setpoint_holds() {
        let _g = shared();
        let s = Scratch::new("bridge-mavlink");
        let port = free_port();
        let _router = router(&s, port);
        let bridge_port = free_port();
        let epoch = unix_now();
        let mut kid = mav_bridge(
            &s,
            port,
            &format!("udpin:127.0.0.1:{bridge_port}"),
            epoch,
            // (lake-latlon's vehicles are at the surface: guided by default.)
            &["--mode", "alt-hold"],
        );
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let got: Got = Arc::default();
        // The autopilot's mode: MANUAL (19) disarmed, then ALT_HOLD (2) armed.
        let mode = Arc::new(Mutex::new((19u32, false)));
        let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let script = {
            let (got, mode, stop) = (got.clone(), mode.clone(), stop.clone());
            std::thread::spawn(move || {
                let to = format!("127.0.0.1:{bridge_port}");
                let hdr = MavHeader {
                    system_id: 1,
                    component_id: 1,
                    sequence: 0,
                };
                let mut last = Instant::now() - Duration::from_secs(1);
                let mut buf = [0u8; 2048];
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    if last.elapsed() > Duration::from_millis(100) {
                        last = Instant::now();
                        let (m, armed) = *mode.lock().unwrap();
                        let mut out = vec![beat(m, armed)];
                        out.extend(telemetry(Point::new(80.0, -40.0)));
                        for msg in out {
                            let _ = sock.send_to(&encode(hdr, &msg), &to);
                        }
                    }
                    if let Ok((n, _)) = sock.recv_from(&mut buf) {
                        let now = Instant::now();
                        got.lock()
                            .unwrap()
                            .extend(decode_all(&buf[..n]).into_iter().map(|(h, m)| (now, h, m)));
                    }
                }
            })
        };
        let count = |f: &dyn Fn(&MavMessage) -> bool| {
            got.lock().unwrap().iter().filter(|(_, _, m)| f(m)).count()
        };
        let wait = |what: &str, f: &dyn Fn() -> bool| {
            let t0 = Instant::now();
            while !f() {
                assert!(t0.elapsed() < Duration::from_secs(20), "no {what}");
                std::thread::sleep(Duration::from_millis(50));
            }
        };
        // Its heartbeat (a companion, as system 255 component 191) and its requests.
        wait("companion heartbeat", &|| {
            count(
                &|m| matches!(m, MavMessage::HEARTBEAT(h) if h.mavtype == MavType::MAV_TYPE_ONBOARD_CONTROLLER),
            ) >= 1
        });
        wait("telemetry requests", &|| {
            count(
                &|m| matches!(m, MavMessage::COMMAND_LONG(c) if c.command == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL),
            ) >= 4
        });
        assert!(got
            .lock()
            .unwrap()
            .iter()
            .all(|(_, h, _)| (h.system_id, h.component_id) == (255, 191)));
        let rt = runtime();
        let (nav, blocked) = rt.block_on(async {
            let z = client(port).await;
            let navs = z.declare_subscriber("shoal/auv2/nav").await.unwrap();
            let stats = z.declare_subscriber("shoal/auv2/bridge/status").await.unwrap();
            let nav: serde_json::Value = {
                let smp = tokio::time::timeout(Duration::from_secs(10), navs.recv_async())
                    .await
                    .expect("a nav")
                    .unwrap();
                serde_json::from_slice(&smp.payload().to_bytes()).unwrap()
            };
            // Setpoints while the autopilot is the operator's (MANUAL, disarmed).
            let put_sp = |heading: f64, valid_s: f64| {
                let t = unix_now() - epoch;
                serde_json::json!({"t_s": t, "heading_deg": heading, "speed_mps": 0.5, "mode": "track", "valid_until_s": t + valid_s}).to_string()
            };
            // (Its own heading, 200°, which no target may carry.)
            let first_put = tokio::time::Instant::now();
            z.put("shoal/auv2/setpoint", put_sp(200.0, 1.0)).await.unwrap();
            tokio::time::sleep(Duration::from_millis(700)).await;
            let blocked = loop {
                let smp = tokio::time::timeout(Duration::from_secs(5), stats.recv_async())
                    .await
                    .unwrap()
                    .unwrap();
                let v: serde_json::Value = serde_json::from_slice(&smp.payload().to_bytes()).unwrap();
                if v["not_steering"].is_string() && v["setpoint_age_s"].is_number() {
                    break v;
                }
            };
            // Now armed in ALT_HOLD, once that setpoint has expired (however slow the
            // machine, none of it is steered): a setpoint valid for 1.5 s, then silence.
            tokio::time::sleep_until(first_put + Duration::from_millis(1500)).await;
            *mode.lock().unwrap() = (2, true);
            tokio::time::sleep(Duration::from_millis(400)).await;
            z.put("shoal/auv2/setpoint", put_sp(120.0, 1.5)).await.unwrap();
            tokio::time::sleep(Duration::from_millis(3000)).await;
            let _ = z.close().await;
            (nav, blocked)
        });
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        script.join().unwrap();
        let e = nav["e_m"].as_f64().unwrap();
        let n = nav["n_m"].as_f64().unwrap();
        assert!((e - 80.0).abs() < 0.02 && (n + 40.0).abs() < 0.02, "{nav}");
        // (f32 yaw: 90° within its precision.)
        assert!(
            (nav["heading_deg"].as_f64().unwrap() - 90.0).abs() < 1e-4,
            "{nav}"
        );
        assert_eq!(
            (nav["speed_mps"].as_f64(), nav["depth_m"].as_f64()),
            (Some(0.5), Some(2.0)),
            "{nav}"
        );
        assert_eq!(blocked["autopilot_mode"], "MANUAL", "{blocked}");
        assert_eq!(blocked["armed"], false, "{blocked}");
        let log = got.lock().unwrap().clone();
        let thrusts: Vec<(Instant, i16)> = log
            .iter()
            .filter_map(|(t, _, m)| match m {
                MavMessage::MANUAL_CONTROL(c) => Some((*t, c.x)),
                _ => None,
            })
            .collect();
        // At 10 Hz for 1.5 s (the first setpoint, made while MANUAL, gave none): every
        // one the thrust table's for 0.5 m/s; then a neutral command (x = 0) for about a
        // second of the expiry, and nothing after.
        let steering: Vec<Instant> = thrusts
            .iter()
            .filter(|(_, x)| *x != 0)
            .map(|(t, _)| *t)
            .collect();
        assert!(steering.len() >= 8, "{} MANUAL_CONTROL", steering.len());
        assert!(
            thrusts.iter().all(|(_, x)| *x == 320 || *x == 0),
            "{thrusts:?}"
        );
        let span = *steering.last().unwrap() - steering[0];
        assert!(span < Duration::from_millis(1800), "thrust for {span:?}");
        let neutral: Vec<Instant> = thrusts
            .iter()
            .filter(|(t, x)| *x == 0 && *t > *steering.last().unwrap())
            .map(|(t, _)| *t)
            .collect();
        assert!(neutral.len() >= 5, "{} neutral commands", neutral.len());
        let tail = *neutral.last().unwrap() - *steering.last().unwrap();
        assert!(tail < Duration::from_millis(1500), "neutral for {tail:?}");
        // (The first setpoint's expiry may fall after the switch to ALT_HOLD: its
        // neutral command then comes before the steering, never inside it.)
        assert!(
            thrusts
                .iter()
                .all(|(t, x)| *x != 0 || *t <= steering[0] || *t >= *steering.last().unwrap()),
            "a neutral command while steering: {thrusts:?}"
        );
        let yaws: Vec<f64> = log
            .iter()
            .filter_map(|(_, _, m)| match m {
                MavMessage::SET_ATTITUDE_TARGET(a) => {
                    Some((2.0 * (a.q[3] as f64).atan2(a.q[0] as f64)).to_degrees())
                }
                _ => None,
            })
            .collect();
        assert!(
            yaws.len() >= 8 && yaws.iter().all(|y| (y - 120.0).abs() < 1e-3),
            "{yaws:?} (200°: steered while the autopilot was the operator's)"
        );
        // The mode and arming stay the operator's; the surface vehicle gets no depth.
        assert!(!log
            .iter()
            .any(|(_, _, m)| matches!(m, MavMessage::SET_POSITION_TARGET_GLOBAL_INT(_))));
        assert!(!log.iter().any(|(_, _, m)| matches!(m, MavMessage::COMMAND_LONG(c)
            if matches!(c.command, MavCmd::MAV_CMD_DO_SET_MODE | MavCmd::MAV_CMD_COMPONENT_ARM_DISARM))));
        let beats = log
            .iter()
            .filter(|(_, _, m)| matches!(m, MavMessage::HEARTBEAT(_)))
            .count();
        assert!((3..=12).contains(&beats), "{beats} heartbeats");
        let err = std::fs::read_to_string(s.path("bridge.stderr")).unwrap();
        assert!(
            err.contains("not steering: the autopilot is in MANUAL"),
            "{err}"
        );
        assert!(
            err.contains("steering: the autopilot is armed in the bridge's mode"),
            "{err}"
        );
        assert!(err.contains("the track setpoint expired at"), "{err}");
        nix::sys::signal::kill(
            nix::unistd::Pid::from_raw(kid.0.id() as i32),
            nix::sys::signal::Signal::SIGTERM,
        )
        .unwrap();
        assert_eq!(kid.0.wait().unwrap().code(), Some(143));
    }

    #[test]
    fn a_refused_tcp_autopilot_is_retried_until_it_listens() {
        let _g = shared();
        let s = Scratch::new("bridge-mavlink-tcp");
        let port = free_port();
        let _router = router(&s, port);
        let ap = free_port();
        let mut kid = mav_bridge(&s, port, &format!("tcpout:127.0.0.1:{ap}"), unix_now(), &[]);
        let t0 = Instant::now();
        while !std::fs::read_to_string(s.path("bridge.stderr"))
            .unwrap_or_default()
            .contains("cannot reach the autopilot at tcpout:127.0.0.1:")
        {
            assert!(t0.elapsed() < Duration::from_secs(20), "no retry logged");
            std::thread::sleep(Duration::from_millis(50));
        }
        assert!(kid.0.try_wait().unwrap().is_none(), "it does not exit");
        // The autopilot comes up: the bridge connects and sends its heartbeat.
        let l = TcpListener::bind(("127.0.0.1", ap)).unwrap();
        l.set_nonblocking(true).unwrap();
        let mut conn = loop {
            match l.accept() {
                Ok((c, _)) => break c,
                Err(_) => {
                    assert!(t0.elapsed() < Duration::from_secs(40), "no reconnection");
                    std::thread::sleep(Duration::from_millis(50));
                }
            }
        };
        conn.set_nonblocking(false).unwrap();
        conn.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let mut buf = vec![0u8; 512];
        let mut seen = Vec::new();
        let t1 = Instant::now();
        while !decode_all(&seen)
            .iter()
            .any(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
        {
            assert!(
                t1.elapsed() < Duration::from_secs(5),
                "no heartbeat over TCP"
            );
            if let Ok(n) = conn.read(&mut buf) {
                seen.extend_from_slice(&buf[..n]);
            }
        }
        let err = std::fs::read_to_string(s.path("bridge.stderr")).unwrap();
        assert!(err.contains("link to tcpout:127.0.0.1:"), "{err}");
    }
}

/// A scripted ArduRover boat (a script, not an autopilot) on UDP: heartbeats as
/// armed in GUIDED with an EKF position, telemetry every 50 wall ms at `warp`; it takes
/// `SET_POSITION_TARGET_LOCAL_NED` velocities with a 1 s lag and stops a target older
/// than 3 s, as ArduPilot does. It sends to the bridge at `to` and runs until `stop`;
/// returns the velocity targets it took.
fn scripted_boat(
    to: String,
    start: Point,
    warp: f64,
    stop: Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<usize> {
    use mavlink::dialects::ardupilotmega::{
        EkfStatusFlags, MavMessage, MavType, ATTITUDE_DATA, EKF_STATUS_REPORT_DATA,
        GLOBAL_POSITION_INT_DATA, VFR_HUD_DATA,
    };
    use shoal_bridge::mavlink_bridge::{ardupilot_heartbeat, decode_all, encode};
    std::thread::spawn(move || {
        let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(5)))
            .unwrap();
        let hdr = mavlink::MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        let (mut p, mut v, mut heading) = (start, (0.0f64, 0.0f64), std::f64::consts::FRAC_PI_2);
        let (mut want, mut heard) = ((0.0f64, 0.0f64), f64::NEG_INFINITY);
        let mut taken = 0;
        let mut last = Instant::now();
        let mut buf = [0u8; 2048];
        while !stop.load(std::sync::atomic::Ordering::Relaxed) {
            if let Ok((n, _)) = sock.recv_from(&mut buf) {
                for (_, m) in decode_all(&buf[..n]) {
                    if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) = m {
                        // NED: x north, y east.
                        want = (t.vy as f64, t.vx as f64);
                        heard = unix_now() * warp;
                        taken += 1;
                    }
                }
            }
            let dt_wall = last.elapsed().as_secs_f64();
            if dt_wall < 0.05 {
                continue;
            }
            last = Instant::now();
            let dt = dt_wall * warp;
            let goal = if unix_now() * warp - heard > 3.0 {
                (0.0, 0.0)
            } else {
                want
            };
            let k = (dt / 1.0).min(1.0);
            v = (v.0 + (goal.0 - v.0) * k, v.1 + (goal.1 - v.1) * k);
            p = Point::new(p.e + v.0 * dt, p.n + v.1 * dt);
            let speed = v.0.hypot(v.1);
            if speed > 0.05 {
                heading = v.0.atan2(v.1);
            }
            let (lat, lon) = ORIGIN.to_lat_lon(p);
            let msgs = [
                ardupilot_heartbeat(MavType::MAV_TYPE_SURFACE_BOAT, 15, true),
                MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA {
                    flags: EkfStatusFlags::EKF_ATTITUDE | EkfStatusFlags::EKF_POS_HORIZ_ABS,
                    ..EKF_STATUS_REPORT_DATA::DEFAULT
                }),
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    lat: (lat * 1e7).round() as i32,
                    lon: (lon * 1e7).round() as i32,
                    ..GLOBAL_POSITION_INT_DATA::DEFAULT
                }),
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    yaw: heading as f32,
                    ..ATTITUDE_DATA::DEFAULT
                }),
                MavMessage::VFR_HUD(VFR_HUD_DATA {
                    groundspeed: speed as f32,
                    ..VFR_HUD_DATA::DEFAULT
                }),
            ];
            for m in msgs {
                let _ = sock.send_to(&encode(hdr, &m), &to);
            }
        }
        taken
    })
}

/// `shoal up --bridge ID=mavlink:ADDR`: fig2-constrained (shoal's methods, every vehicle
/// knowing where it is) with its follower a scripted boat behind the MAVLink bridge in
/// guided: the world takes the boat's position from its nav, the agent steers it by
/// velocity targets, and it holds its slot.
#[test]
fn shoal_up_bridge_mavlink_runs_a_formation_whose_follower_is_a_scripted_boat() {
    let _g = shared();
    let s = Scratch::new("up-bridge-mavlink");
    let bridge_port = free_port();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let boat = scripted_boat(
        format!("127.0.0.1:{bridge_port}"),
        Point::new(-40.0, 0.0),
        10.0,
        stop.clone(),
    );
    let out = s.path("up");
    // (The boat stops whether the run succeeded or not.)
    let ran = std::panic::catch_unwind(|| {
        up_bridged(
            &out,
            &format!("auv2=mavlink:udpin:127.0.0.1:{bridge_port}"),
            &[],
        )
    });
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let taken = boat.join().unwrap();
    if let Err(e) = ran {
        std::panic::resume_unwind(e);
    }
    assert!(taken > 500, "{taken} velocity targets");
    let log = std::fs::read_to_string(out.join("logs/bridge-auv2.log")).unwrap();
    assert!(
        log.contains("steering: the autopilot is armed in the bridge's mode"),
        "{log}"
    );
    let sum = summary(&out);
    let f = &sum["followers"]["auv2"];
    let rms = f["heading_frame"]["rms_error_m"].as_f64().unwrap();
    eprintln!(
        "up --bridge mavlink: auv2 (scripted boat, guided) heading-frame rms {rms:.2} m: {f}"
    );
    assert!(rms < 2.0, "{f}");
}
