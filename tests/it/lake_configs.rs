//! The routers' access control, as `shoal fleet init` writes it (the committed
//! configs/lake-trial/ and a fresh fleet with a water host), checked against
//! `shoal_core::topics`: what each identity may do is exactly what the trust model
//! says, key by key, so neither the generator nor the key lists can drift from it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::process::Command;

use serde_json::Value;
use shoal_core::topics::{self, ALL_ABORT, ALL_ACOUSTIC, ALL_NAV, ALL_SETPOINT};

use crate::common::*;

/// Every message kind that carries a key's data or asks for it.
const DATA_MESSAGES: [&str; 6] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
];

/// (flow, message, key expression) an identity is granted.
type Grants = BTreeSet<(String, String, String)>;

fn grants<S: AsRef<str>>(flows: &[S], messages: &[S], keys: &[S]) -> Grants {
    let mut g = Grants::new();
    for f in flows {
        for m in messages {
            for k in keys {
                let own = |s: &S| s.as_ref().to_string();
                g.insert((own(f), own(m), own(k)));
            }
        }
    }
    g
}

fn strings(v: &Value, what: &str) -> Vec<String> {
    v.as_array()
        .unwrap_or_else(|| panic!("{what} is not a list"))
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect()
}

fn read(dir: &Path, name: &str) -> Value {
    let p = dir.join(name);
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    json5::from_str(&text).unwrap_or_else(|e| panic!("{}: not JSON5: {e}", p.display()))
}

/// A router config's grants per subject id, and its subjects.
struct Acl {
    by_subject: BTreeMap<String, Grants>,
    subjects: BTreeMap<String, Value>,
}

fn acl(c: &Value, f: &str) -> Acl {
    let acl = &c["access_control"];
    assert_eq!(acl["enabled"], true, "{f}");
    // Whatever is not granted below is refused: the attacker of the issue connected
    // with an id nobody named and got everything.
    assert_eq!(acl["default_permission"], "deny", "{f}");
    let rules: BTreeMap<String, &Value> = acl["rules"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["id"].as_str().unwrap().to_string(), r))
        .collect();
    let subjects: BTreeMap<String, Value> = acl["subjects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| (s["id"].as_str().unwrap().to_string(), s.clone()))
        .collect();
    let mut by_subject: BTreeMap<String, Grants> = BTreeMap::new();
    for p in acl["policies"].as_array().unwrap() {
        for s in strings(&p["subjects"], "subjects") {
            assert!(subjects.contains_key(&s), "{f}: no subject {s}");
            for r in strings(&p["rules"], "rules") {
                let r = rules[&r];
                assert_eq!(
                    r["permission"], "allow",
                    "{f}: deny-by-default has no deny rules"
                );
                let flows = strings(&r["flows"], "flows");
                let msgs = strings(&r["messages"], "messages");
                let keys = strings(&r["key_exprs"], "key_exprs");
                by_subject
                    .entry(s.clone())
                    .or_default()
                    .extend(grants(&flows, &msgs, &keys));
            }
        }
    }
    Acl {
        by_subject,
        subjects,
    }
}

fn telemetry_and_local() -> Vec<&'static str> {
    topics::TELEMETRY
        .iter()
        .chain(&topics::VEHICLE_LOCAL)
        .copied()
        .collect()
}

/// A subject of this host's own processes: plain TCP on loopback, nothing else.
fn assert_local(s: &Value, f: &str) {
    assert_eq!(s["interfaces"], serde_json::json!(["lo"]), "{f}");
    assert_eq!(s["link_protocols"], serde_json::json!(["tcp"]), "{f}");
    assert!(s["cert_common_names"].is_null(), "{f}");
}

/// A subject named by fleet certificate, over QUIC or TLS only.
fn assert_cert(s: &Value, names: &[&str], f: &str) {
    let mut got = strings(&s["cert_common_names"], "cert_common_names");
    got.sort();
    let mut want: Vec<String> = names.iter().map(|n| n.to_string()).collect();
    want.sort();
    assert_eq!(got, want, "{f}");
    assert_eq!(
        s["link_protocols"],
        serde_json::json!(["quic", "tls"]),
        "{f}"
    );
    assert!(
        s["interfaces"].is_null(),
        "{f}: a certificate, wherever it comes from"
    );
}

fn assert_tls(c: &Value, host: &str, f: &str) {
    let tls = &c["transport"]["link"]["tls"];
    assert_eq!(tls["root_ca_certificate"], "ca.pem", "{f}");
    for k in ["listen_certificate", "connect_certificate"] {
        assert_eq!(tls[k], format!("{host}.pem"), "{f}: {k}");
    }
    for k in ["listen_private_key", "connect_private_key"] {
        assert_eq!(tls[k], format!("{host}.key"), "{f}: {k}");
    }
    assert_eq!(tls["enable_mtls"], true, "{f}");
    assert_eq!(tls["verify_name_on_connect"], true, "{f}");
    let max = c["transport"]["link"]["rx"]["max_message_size"]
        .as_u64()
        .unwrap_or_else(|| panic!("{f}: no max_message_size"));
    assert!((64 * 1024..=16 << 20).contains(&max), "{f}: {max}");
    assert_eq!(c["scouting"]["multicast"]["enabled"], false, "{f}");
    assert_eq!(c["scouting"]["gossip"]["enabled"], false, "{f}");
    assert_eq!(c["mode"], "router", "{f}");
}

/// Checks a fleet folder's every router; returns how many vehicles it has.
fn check_fleet(dir: &Path) -> usize {
    let manifest = read(dir, "fleet.json");
    let hosts: Vec<(String, String, String)> = manifest["hosts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| {
            (
                h["name"].as_str().unwrap().into(),
                h["addr"].as_str().unwrap().into(),
                h["role"].as_str().unwrap().into(),
            )
        })
        .collect();
    let vehicles: Vec<&str> = hosts
        .iter()
        .filter(|h| h.2 == "vehicle")
        .map(|h| h.0.as_str())
        .collect();
    let water = hosts.iter().any(|h| h.2 == "water");
    for (name, addr, role) in &hosts {
        let f = format!("{}/{name}.json5", dir.display());
        let c = read(dir, &format!("{name}.json5"));
        assert_tls(&c, name, &f);
        let a = acl(&c, &f);
        assert_local(&a.subjects["local"], &f);
        let listen = strings(&c["listen"]["endpoints"], "listen");
        // Plain TCP only where nothing but this host can reach it.
        for ep in &listen {
            assert!(
                ep.starts_with("tcp/127.0.0.1:")
                    || ep.starts_with("tls/")
                    || ep.starts_with("quic/"),
                "{f}: {ep}"
            );
        }
        if role == "vehicle" {
            for proto in ["quic", "tls"] {
                assert!(
                    listen.contains(&format!("{proto}/{addr}:7447")),
                    "{f}: {listen:?}"
                );
            }
            // Local processes: what a vehicle needs, every shoal key, both ways.
            assert_eq!(
                a.by_subject["local"],
                grants(
                    &["ingress", "egress"],
                    &DATA_MESSAGES,
                    &telemetry_and_local()
                ),
                "{f}"
            );
            // The shore: subscribe to telemetry and be sent it, and put an abort (the
            // router declares its subscriber of the key to the shore, so the put is
            // routed here). Nothing else: no put of setpoint or nav, nothing of state,
            // received or acoustic.
            assert_cert(&a.subjects["shore"], &["shore"], &f);
            let mut shore = grants(&["ingress"], &["declare_subscriber"], &topics::TELEMETRY);
            shore.extend(grants(&["egress"], &["put"], &topics::TELEMETRY));
            shore.extend(grants(&["ingress"], &["put"], &[ALL_ABORT]));
            shore.extend(grants(&["egress"], &["declare_subscriber"], &[ALL_ABORT]));
            assert_eq!(a.by_subject["shore"], shore, "{f}");
            // The water host: exactly the simulated world's keys.
            let mut world = Grants::new();
            if water {
                assert_cert(&a.subjects["water"], &["water"], &f);
                world.extend(grants(
                    &["ingress"],
                    &["put", "delete"],
                    &[ALL_NAV, ALL_ACOUSTIC],
                ));
                world.extend(grants(
                    &["ingress"],
                    &["declare_subscriber"],
                    &[ALL_SETPOINT, ALL_ACOUSTIC],
                ));
                world.extend(grants(&["egress"], &["put"], &[ALL_SETPOINT, ALL_ACOUSTIC]));
                world.extend(grants(
                    &["egress"],
                    &["declare_subscriber"],
                    &[ALL_NAV, ALL_ACOUSTIC],
                ));
                assert_eq!(a.by_subject["water"], world, "{f}");
            }
            let expected: BTreeSet<&str> = if water {
                ["local", "shore", "water"].into()
            } else {
                ["local", "shore"].into()
            };
            assert_eq!(
                a.by_subject
                    .keys()
                    .map(|s| s.as_str())
                    .collect::<BTreeSet<_>>(),
                expected,
                "{f}"
            );
            // The same from the lists' side: off the vehicle, nobody writes its inputs
            // (but the simulated world its nav) nor touches a vehicle-local key (but
            // the simulated world the acoustic ones, and the shore puts its commands,
            // which nobody off the vehicle may read).
            for (s, g) in a.by_subject.iter().filter(|(s, _)| *s != "local") {
                for (flow, msg, key) in g {
                    let local = topics::VEHICLE_LOCAL
                        .iter()
                        .any(|p| topics::includes(p, key) || topics::includes(key, p));
                    let command = s == "shore"
                        && topics::SHORE_COMMANDS.contains(&key.as_str())
                        && ((flow == "ingress" && msg == "put")
                            || (flow == "egress" && msg == "declare_subscriber"));
                    assert!(
                        !local || command || (s == "water" && key == ALL_ACOUSTIC),
                        "{f}: {s} {flow} {msg} {key}"
                    );
                    let input = flow == "ingress"
                        && (msg == "put" || msg == "delete")
                        && topics::VEHICLE_INPUTS.contains(&key.as_str());
                    assert!(
                        !input || (s == "water" && key == ALL_NAV),
                        "{f}: {s} {msg} {key}"
                    );
                }
            }
        } else {
            assert_eq!(listen, vec!["tcp/127.0.0.1:7447".to_string()], "{f}");
            let mut connect = strings(&c["connect"]["endpoints"], "connect");
            connect.sort();
            let mut want: Vec<String> = hosts
                .iter()
                .filter(|h| h.2 == "vehicle")
                .map(|h| format!("quic/{}:7447", h.1))
                .collect();
            want.sort();
            assert_eq!(connect, want, "{f}");
            assert_cert(&a.subjects["vehicles"], &vehicles, &f);
            // The shore sends the vehicles an abort (a put, never a delete) and nothing
            // else; the water host drives the simulated world.
            let (from, to, to_msgs): (Vec<&str>, Vec<&str>, &[&str]) = match role.as_str() {
                "shore" => (topics::TELEMETRY.to_vec(), vec![ALL_ABORT], &["put"]),
                "water" => (
                    vec![ALL_SETPOINT, ALL_ACOUSTIC],
                    vec![ALL_NAV, ALL_ACOUSTIC],
                    &["put", "delete"],
                ),
                r => panic!("{f}: role {r}"),
            };
            let mut g = grants(&["ingress"], &["put"], &from);
            g.extend(grants(&["egress"], &["declare_subscriber"], &from));
            g.extend(grants(&["egress"], to_msgs, &to));
            if role == "shore" {
                // Tools on the shore host: telemetry, and the abort they put.
                let mut keys = topics::TELEMETRY.to_vec();
                keys.extend(topics::SHORE_COMMANDS);
                assert_eq!(
                    a.by_subject["local"],
                    grants(&["ingress", "egress"], &DATA_MESSAGES, &keys),
                    "{f}"
                );
            }
            g.extend(grants(&["ingress"], &["declare_subscriber"], &to));
            assert_eq!(a.by_subject["vehicles"], g, "{f}");
        }
    }
    if !water {
        // Without --water no such identity exists in any file.
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.file_name().unwrap() == "README.md" {
                continue;
            }
            let text = std::fs::read_to_string(&p).unwrap();
            assert!(!text.contains("\"water\""), "{}", p.display());
            assert!(!p.to_string_lossy().contains("water"), "{}", p.display());
        }
    }
    vehicles.len()
}

#[test]
fn the_committed_lake_trial_fleet_grants_what_the_trust_model_says() {
    let _g = shared();
    let dir = root().join("configs/lake-trial");
    assert_eq!(check_fleet(&dir), 2);
    let readme = std::fs::read_to_string(dir.join("README.md")).unwrap();
    assert!(readme.contains("TEST credentials"), "README must say so");
}

#[test]
fn a_fleet_with_a_water_host_grants_it_the_simulated_world_only() {
    let _g = shared();
    let s = Scratch::new("fleet-water");
    let dir = s.path("fleet");
    let o = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["fleet", "init", dir.to_str().unwrap()])
        .args([
            "--vehicle",
            "auv1=192.0.2.11",
            "--vehicle",
            "auv2=192.0.2.12",
        ])
        .args(["--vehicle", "auv3=192.0.2.13"])
        .args(["--shore", "192.0.2.1", "--water", "192.0.2.5"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(check_fleet(&dir), 3);
}
