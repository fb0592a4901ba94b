//! The lake-trial Zenoh configs spell the bus vocabulary out by hand (a router reads
//! only its JSON5 file); this checks that what they keep on a vehicle, and what they
//! let cross to other hosts, is exactly what `shoal_core::topics` says.

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

use serde_json::Value;
use shoal_core::topics;

/// The shore router joins the vehicles and the bench router serves one host: neither
/// has another host to keep keys from, so neither has access control.
const WITHOUT_ACCESS_CONTROL: [&str; 2] = ["shore", "bench"];

/// Every message kind that carries a key's data or asks for it: a vehicle-local key
/// must be denied all of them, or a subscription or a query would still leak it.
const DATA_MESSAGES: [&str; 6] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
];

struct Config {
    name: String,
    text: String,
    json: Value,
}

fn configs() -> Vec<Config> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/lake-trial");
    let mut out: Vec<Config> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json5"))
        .map(|p| {
            let text = std::fs::read_to_string(&p).unwrap();
            let json = json5::from_str(&text)
                .unwrap_or_else(|e| panic!("{}: not JSON5: {e}", p.display()));
            let name = p.file_stem().unwrap().to_string_lossy().into_owned();
            Config { name, text, json }
        })
        .collect();
    out.sort_by(|a, b| a.name.cmp(&b.name));
    assert!(out.len() >= 3, "the lake-trial configs are missing");
    out
}

fn strings(v: &Value, what: &str) -> BTreeSet<String> {
    v.as_array()
        .unwrap_or_else(|| panic!("{what} is not a list"))
        .iter()
        .map(|s| s.as_str().unwrap().to_string())
        .collect()
}

/// A rule's key expressions in wildcard form: a key written for the file's own
/// vehicle (`shoal/auv1/state` in auv1.json5) stands for that vehicle's instance.
fn wildcard_keys(rule: &Value, vehicle: &str, what: &str) -> BTreeSet<String> {
    strings(&rule["key_exprs"], what)
        .into_iter()
        .map(|k| {
            let own = format!("shoal/{vehicle}/");
            match k.strip_prefix(&own) {
                Some(rest) => format!("shoal/*/{rest}"),
                None => k,
            }
        })
        .collect()
}

fn set(keys: &[&str]) -> BTreeSet<String> {
    keys.iter().map(|k| k.to_string()).collect()
}

#[test]
fn vehicle_routers_keep_exactly_the_vehicle_local_keys() {
    let all = configs();
    let trial_ids: BTreeMap<&str, &str> = all
        .iter()
        .filter(|c| c.name != "bench")
        .map(|c| {
            let id = c.json["id"].as_str();
            (
                c.name.as_str(),
                id.unwrap_or_else(|| panic!("{}: no id", c.name)),
            )
        })
        .collect();
    let mut vehicles = 0;
    for c in &all {
        let f = &c.name;
        let acl = &c.json["access_control"];
        if WITHOUT_ACCESS_CONTROL.contains(&f.as_str()) {
            assert!(acl.is_null(), "{f}: unexpected access control");
            continue;
        }
        vehicles += 1;
        assert_eq!(acl["enabled"], true, "{f}");
        // Everything not denied crosses: that must be telemetry and nothing else,
        // which the rules below pin down; the comment names it for the reader.
        assert_eq!(acl["default_permission"], "allow", "{f}");
        let line = c.text.lines().find(|l| l.contains("default_permission"));
        let named: BTreeSet<String> = line
            .and_then(|l| l.split_once("// telemetry:"))
            .unwrap_or_else(|| panic!("{f}: default_permission names no telemetry"))
            .1
            .split(',')
            .map(|s| format!("shoal/*/{}", s.trim()))
            .collect();
        assert_eq!(named, set(&topics::TELEMETRY), "{f}: telemetry comment");

        let rules = acl["rules"].as_array().unwrap();
        let mut local = None;
        let mut inputs = None;
        for r in rules {
            let id = r["id"].as_str().unwrap();
            assert_eq!(r["permission"], "deny", "{f}/{id}");
            let flows = strings(&r["flows"], id);
            let keys = wildcard_keys(r, f, id);
            // Every key a rule names belongs to the vocabulary.
            for k in &keys {
                assert!(
                    topics::TELEMETRY
                        .iter()
                        .chain(&topics::VEHICLE_LOCAL)
                        .any(|p| topics::includes(p, k) || topics::includes(k, p)),
                    "{f}/{id}: {k} is no shoal key"
                );
            }
            if flows.contains("egress") {
                // Denied on the way out too: keys kept on the vehicle's host.
                assert_eq!(flows, set(&["egress", "ingress"]), "{f}/{id}");
                let msgs = strings(&r["messages"], id);
                assert!(set(&DATA_MESSAGES).is_subset(&msgs), "{f}/{id}: {msgs:?}");
                assert_eq!(keys, set(&topics::VEHICLE_LOCAL), "{f}/{id}");
                assert!(local.replace(id).is_none(), "{f}: two vehicle-local rules");
            } else {
                // Denied on the way in only: readable telemetry others must not write.
                assert_eq!(flows, set(&["ingress"]), "{f}/{id}");
                assert_eq!(strings(&r["messages"], id), set(&["put", "delete"]));
                assert_eq!(keys, set(&topics::VEHICLE_INPUTS), "{f}/{id}");
                assert!(inputs.replace(id).is_none(), "{f}: two input rules");
            }
        }
        let (local, inputs) = (local.expect(f), inputs.expect(f));

        // Both rules apply to every other host of the trial, by its router id.
        let others: BTreeSet<String> = trial_ids
            .iter()
            .filter(|(name, _)| *name != f)
            .map(|(_, id)| id.to_string())
            .collect();
        let subjects: BTreeMap<String, BTreeSet<String>> = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| {
                (
                    s["id"].as_str().unwrap().into(),
                    strings(&s["zids"], "zids"),
                )
            })
            .collect();
        let policies = acl["policies"].as_array().unwrap();
        assert_eq!(policies.len(), 1, "{f}");
        let p = &policies[0];
        assert_eq!(strings(&p["rules"], "rules"), set(&[local, inputs]), "{f}");
        let covered: BTreeSet<String> = strings(&p["subjects"], "subjects")
            .iter()
            .flat_map(|s| subjects[s].clone())
            .collect();
        assert_eq!(covered, others, "{f}: the other hosts");
    }
    assert!(vehicles >= 2, "no vehicle router found");
}
