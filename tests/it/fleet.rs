//! `shoal fleet init` from outside: what it writes, with which modes, and that bad input
//! exits 2 naming the flag and writes nothing.

use std::fs;
use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::process::{Command, Output};

use crate::common::*;

fn init(dir: &Path, extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["fleet", "init", dir.to_str().unwrap()])
        .args(extra)
        .output()
        .unwrap()
}

const FLEET: [&str; 6] = [
    "--vehicle",
    "auv1=192.0.2.11",
    "--vehicle",
    "auv2=192.0.2.12",
    "--shore",
    "192.0.2.1",
];

fn mode(p: &Path) -> u32 {
    fs::metadata(p).unwrap().permissions().mode() & 0o777
}

#[test]
fn init_writes_every_host_with_secrets_readable_by_the_owner_only() {
    let _g = shared();
    let s = Scratch::new("fleet-init");
    let dir = s.path("fleet");
    let o = init(&dir, &FLEET);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut names: Vec<String> = fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    let mut want: Vec<String> = [
        "ca.pem",
        "fleet.json",
        "fleet.key",
        "shore.json5",
        "shore.key",
        "shore.pem",
        "shore-router.service",
    ]
    .map(String::from)
    .to_vec();
    for v in ["auv1", "auv2"] {
        for f in [
            ".json5",
            ".key",
            ".pem",
            "-router.service",
            "-agent.service",
            "-gateway.service",
            "-recorder.service",
        ] {
            want.push(format!("{v}{f}"));
        }
    }
    want.sort();
    assert_eq!(names, want);
    for n in &names {
        let secret = n.ends_with(".key");
        let m = mode(&dir.join(n));
        assert_eq!(m & 0o077 == 0, secret, "{n}: mode {m:o}");
    }
    assert_eq!(mode(&dir) & 0o077, 0, "the folder holds secrets");
    // The fleet key has configs/keys/test.key's format: comments, then 64 hex digits.
    let key = fs::read_to_string(dir.join("fleet.key")).unwrap();
    let hex: Vec<&str> = key.lines().filter(|l| !l.starts_with('#')).collect();
    assert_eq!(hex.len(), 1);
    assert_eq!(hex[0].len(), 64);
    assert!(hex[0].chars().all(|c| c.is_ascii_hexdigit()));
    let gw = fs::read_to_string(dir.join("auv2-gateway.service")).unwrap();
    for part in [
        "Restart=on-failure",
        "--vehicle auv2",
        "--link serial:/dev/ttyUSB0",
        "--connect tcp/127.0.0.1:7447",
    ] {
        assert!(gw.contains(part), "{part}: {gw}");
    }
    let cert = fs::read_to_string(dir.join("auv1.pem")).unwrap();
    assert!(cert.starts_with("-----BEGIN CERTIFICATE-----"));

    // An earlier fleet folder is replaced: new credentials, same file set.
    let ca = fs::read_to_string(dir.join("ca.pem")).unwrap();
    let o = init(&dir, &FLEET);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_ne!(fs::read_to_string(dir.join("ca.pem")).unwrap(), ca);
    assert_ne!(fs::read_to_string(dir.join("fleet.key")).unwrap(), key);
    assert_eq!(mode(&dir.join("fleet.key")), 0o600);
}

#[test]
fn bad_input_exits_2_naming_the_flag_and_writes_nothing() {
    let _g = shared();
    let s = Scratch::new("fleet-bad");
    let cases: [(&[&str], &str); 7] = [
        (&["--vehicle", "auv1", "--shore", "192.0.2.1"], "--vehicle"),
        (
            &["--vehicle", "auv1=192.0.2.256", "--shore", "192.0.2.1"],
            "--vehicle",
        ),
        (
            &["--vehicle", "auv1=192.0.2.11", "--shore", "shore"],
            "--shore",
        ),
        (
            &[
                "--vehicle",
                "auv1=192.0.2.11",
                "--shore",
                "192.0.2.1",
                "--water",
                "192.0.2",
            ],
            "--water",
        ),
        (
            &[
                "--vehicle",
                "auv1=192.0.2.11",
                "--vehicle",
                "auv1=192.0.2.12",
                "--shore",
                "192.0.2.1",
            ],
            "--vehicle",
        ),
        (
            &["--vehicle", "a*=192.0.2.11", "--shore", "192.0.2.1"],
            "--vehicle",
        ),
        (&["--shore", "192.0.2.1"], "--vehicle"),
    ];
    for (i, (args, flag)) in cases.iter().enumerate() {
        let dir = s.path(&format!("f{i}"));
        let o = init(&dir, args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(flag), "{args:?}: {err}");
        assert!(!dir.exists(), "{args:?} wrote {}", dir.display());
    }
    // A folder with other things in it is not the fleet's to overwrite.
    let dir = s.path("busy");
    fs::create_dir_all(&dir).unwrap();
    fs::write(dir.join("notes.txt"), "mine").unwrap();
    let o = init(&dir, &FLEET);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("DIR"));
    assert_eq!(fs::read_dir(&dir).unwrap().count(), 1);
}

#[test]
fn help_names_every_flag() {
    let _g = shared();
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["fleet", "init", "--help"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let h = String::from_utf8_lossy(&o.stdout);
    for f in [
        "--vehicle <ID=ADDR>",
        "--shore <ADDR>",
        "--water <ADDR>",
        "0600",
        "<DIR>",
    ] {
        assert!(h.contains(f), "{f}: {h}");
    }
}
