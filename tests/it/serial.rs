//! The UWM2000 serial link from outside: `shoal up --link emu` runs every gateway on a
//! pseudo-terminal to an emulated modem (no hardware), and the gateway binary's
//! serial flags. Frame-level checks of the framer are property tests in
//! gateway/tests/codec.rs.

use std::process::Command;
use std::time::Duration;

use crate::common::*;

fn drops(link: &serde_json::Value) -> u64 {
    link["drops"]
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum()
}

#[test]
fn the_dry_run_over_emulated_modems_matches_shoal_sim() {
    let _g = exclusive();
    let s = Scratch::new("emu");
    let mission = "configs/paper/fig2-constrained.toml";
    sim(mission, &s.path("sim"));
    let port = free_port();
    // Warp 5, not the other emu tests' 10: this one compares with shoal sim, and the
    // paper law's error doubles when one fix is missed. At warp 10 on two loaded cores
    // a wall stall of a few hundred ms put a poll answer on the water while the next
    // request arrived (half-duplex, both lost), one run in a few.
    let o = wait_up(
        up_with(mission, &s.path("up"), port, "5", &["--link", "emu"]),
        &s.path("up"),
        Duration::from_secs(240),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (up_sum, sim_sum) = (summary(&s.path("up")), summary(&s.path("sim")));
    let (a, b) = (rms(&up_sum, "auv2"), rms(&sim_sum, "auv2"));
    assert!(
        (a - b).abs() <= (0.2 * b).max(1.0),
        "--link emu rms {a} against shoal sim {b}; link {} against {}; runtime {}",
        up_sum["links"],
        sim_sum["links"],
        up_sum["runtime"]
    );
    // The codec's frame size, and the raw serial log of both directions.
    let sum = up_sum;
    assert_eq!(sum["links"]["auv1->auv2"]["frame_bytes"].as_u64(), Some(23));
    let log = std::fs::read_to_string(s.path("up/logs/serial-auv2.log")).unwrap();
    assert!(
        log.lines().any(|l| l.contains(" tx 00")) && log.lines().any(|l| l.contains(" rx ")),
        "{log}"
    );
    assert_no_process_left(port);
}

#[test]
fn garbage_and_bit_flips_are_dropped_and_counted_and_the_run_completes() {
    let _g = exclusive();
    let s = Scratch::new("noise");
    let port = free_port();
    let o = wait_up(
        up_with(
            "configs/paper/fig2-constrained.toml",
            &s.path("up"),
            port,
            "10",
            &[
                "--link",
                "emu",
                "--emu-garbage-rate",
                "0.01",
                "--emu-flip-rate",
                "0.01",
            ],
        ),
        &s.path("up"),
        Duration::from_secs(150),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sum = summary(&s.path("up"));
    let link = &sum["links"]["auv1->auv2"];
    let requests = &link["requests"];
    let (sent, delivered, lost) = (
        link["sent"].as_u64().unwrap(),
        link["delivered"].as_u64().unwrap(),
        link["lost"].as_u64().unwrap(),
    );
    assert_eq!(delivered + lost, sent, "{link}");
    assert_eq!(drops(link), lost, "{link}");
    // Integrity failures are dropped with their reason: some frames of ~26 serial bytes
    // take a flip or a garbage byte at 1 % each.
    let events = std::fs::read_to_string(s.path("up/events.jsonl")).unwrap();
    let integrity = events
        .lines()
        .filter(|l| l.contains("\"reason\":\"crc\"") || l.contains("\"reason\":\"malformed\""))
        .count();
    let serial_lost = link["drops"]["serial"].as_u64().unwrap_or(0)
        + requests["drops"]["serial"].as_u64().unwrap_or(0);
    assert!(
        integrity + serial_lost as usize > 0,
        "no corruption seen: {link}"
    );
    // Nothing corrupted was acted on: the follower still holds its slot.
    assert!(
        sum["followers"]["auv2"]["final_error_m"].as_f64().unwrap() < 3.0,
        "{sum}"
    );
    assert_no_process_left(port);
}

#[test]
fn a_vanishing_port_takes_the_link_down_and_up_without_a_restart() {
    let _g = exclusive();
    let s = Scratch::new("vanish");
    let port = free_port();
    let child = up_with(
        "configs/paper/fig2-constrained.toml",
        &s.path("up"),
        port,
        "10",
        // To 250 s: up, down from 100 s to 130 s, and up again well before the end.
        &[
            "--link",
            "emu",
            "--emu-vanish",
            "auv2:100:30",
            "--set",
            "duration_s=250",
        ],
    );
    // Watch the gateway's status key, as a shore station would.
    let states: Vec<String> = runtime().block_on(async {
        let session = client(port).await;
        let sub = session
            .declare_subscriber("shoal/auv2/gateway/status")
            .await
            .unwrap();
        let mut seen = Vec::new();
        while let Ok(Ok(sample)) =
            tokio::time::timeout(Duration::from_secs(15), sub.recv_async()).await
        {
            let v: serde_json::Value =
                serde_json::from_str(&sample.payload().try_to_string().unwrap()).unwrap();
            let link = v["link"].as_str().unwrap().to_string();
            if seen.last() != Some(&link) {
                seen.push(link);
            }
            if v["t_s"].as_f64().unwrap() > 200.0 {
                break;
            }
        }
        session.close().await.unwrap();
        seen
    });
    let o = wait_up(child, &s.path("up"), Duration::from_secs(150));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // Up (maybe after a moment down at the start, before the emulator's port appears),
    // then down while the port is gone, then up again.
    let compact: Vec<&str> = states
        .iter()
        .map(String::as_str)
        .skip_while(|s| *s == "down")
        .collect();
    assert_eq!(compact, vec!["up", "down", "up"], "{states:?}");
    let sum = summary(&s.path("up"));
    assert!(
        sum.get("restarts").is_none(),
        "the gateway recovered by itself: {sum}"
    );
    let log = std::fs::read_to_string(s.path("up/logs/gateway-auv2.log")).unwrap();
    assert!(
        log.contains("retrying") && log.matches("open at 9600 baud").count() >= 2,
        "{log}"
    );
    assert_no_process_left(port);
}

#[test]
fn serial_flags_are_checked_before_anything_starts() {
    let _g = shared();
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_gateway"))
            .args([
                "--mission",
                "configs/paper/fig2-constrained.toml",
                "--vehicle",
                "auv2",
            ])
            .args(args)
            .current_dir(root())
            .output()
            .unwrap()
    };
    for bad in ["serial:", "serial:/dev/ttyS0,fast", "usb:/dev/x"] {
        let o = run(&["--link", bad]);
        assert_eq!(o.status.code(), Some(2), "{bad}");
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("--link"),
            "{bad}"
        );
    }
    let o = run(&["--link", "serial:/dev/ttyS0", "--warp", "10"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("a real modem works in real time"));
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args([
            "up",
            "configs/paper/fig2-constrained.toml",
            "--emu-vanish",
            "auv2:100:30",
        ])
        .current_dir(root())
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2), "--emu-vanish needs --link emu");
}

#[test]
fn a_real_modem_refuses_a_missing_public_or_readable_key() {
    let _g = shared();
    use std::os::unix::fs::PermissionsExt;
    let s = Scratch::new("modem-key");
    let mission = std::fs::read_to_string(root().join("configs/paper/fig2-constrained.toml"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with("key_file"))
        .collect::<Vec<_>>()
        .join("\n");
    let keyless = s.path("keyless.toml");
    std::fs::write(&keyless, mission).unwrap();
    let key = |name: &str, text: &str, mode: u32| {
        let p = s.path(name);
        std::fs::write(&p, text).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
        p.to_str().unwrap().to_string()
    };
    // The test key copied and made private is still the test key.
    let test = key(
        "copy.key",
        &std::fs::read_to_string(root().join("configs/keys/test.key")).unwrap(),
        0o600,
    );
    let open_key = key("open.key", &"3c".repeat(32), 0o644);
    let private = key("fleet.key", &"3c".repeat(32), 0o600);
    let gateway = |key: Option<&str>| {
        let mut c = Command::new(env!("CARGO_BIN_EXE_gateway"));
        c.args(["--mission", keyless.to_str().unwrap(), "--vehicle", "auv2"])
            .args(["--link", "serial:/dev/shoal-no-such-modem"])
            .args(["--connect", &format!("tcp/127.0.0.1:{}", free_port())])
            .current_dir(root())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::piped());
        if let Some(k) = key {
            c.args(["--key", k]);
        }
        c.spawn().unwrap()
    };
    for (key, reason) in [
        (None, "a real modem needs a fleet key"),
        (Some(test.as_str()), "committed test key"),
        (
            Some(open_key.as_str()),
            "readable by group or others (mode 644)",
        ),
    ] {
        let o = gateway(key).wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{key:?}: {err}");
        assert!(err.contains(reason), "{key:?}: {err}");
    }
    // A private key of its own gets past the check to the next step, opening the Zenoh
    // session, which fails (no router listens): exit 1, not 2.
    let o = gateway(Some(&private)).wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("opening the Zenoh session"), "{err}");
    assert!(!err.contains("--link serial:"), "{err}");
}
