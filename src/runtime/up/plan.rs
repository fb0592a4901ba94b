//! The run plan of `shoal up`: which processes a run starts and with which arguments,
//! as a pure function of the checked options. Spawning them is `up`'s business.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The name of the process that is the simulated world: without it there is no run.
pub const WORLD: &str = "channel-sim";

/// How gateways reach the water.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkPlan {
    /// Straight to channel-sim over Zenoh.
    Sim,
    /// Each gateway on a serial port to its own emulated UWM2000.
    Emu {
        garbage_rate: f64,
        flip_rate: f64,
        /// Per vehicle id, its `AT:FOR` vanish windows, as given.
        vanish: BTreeMap<String, Vec<String>>,
    },
}

/// A vehicle's autopilot bridge (`shoal up --bridge ID=KIND:ADDR`): that vehicle is
/// external for the run, moved by its own autopilot, and the bridge connects the two.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgePlan {
    pub vehicle: String,
    pub kind: BridgeKind,
}

/// Which autopilot a bridge talks to, and where.
#[derive(Debug, Clone, PartialEq)]
pub enum BridgeKind {
    /// A MOOSDB (HOST:PORT).
    Moos(String),
    /// A MAVLink autopilot (the `mavlink` crate's address: `udpin:HOST:PORT`, ...).
    Mavlink(String),
}

/// The `--bridge` flag's parse: `ID=moos:HOST:PORT` or `ID=mavlink:ADDR` for a vehicle
/// of `ids`.
pub fn parse_bridge(spec: &str, ids: &[&str]) -> Result<BridgePlan, String> {
    let bad = |why: String| format!("--bridge {spec}: {why}");
    let (id, rest) = spec
        .split_once('=')
        .ok_or_else(|| bad("expected ID=moos:HOST:PORT or ID=mavlink:ADDR".into()))?;
    if !ids.contains(&id) {
        return Err(bad(format!(
            "no vehicle \"{id}\" (the mission has {})",
            ids.join(", ")
        )));
    }
    let (kind, addr) = rest.split_once(':').unwrap_or((rest, ""));
    match kind {
        "moos" => {
            shoal_bridge::moos::check_db_addr(addr).map_err(|e| bad(format!("the MOOSDB: {e}")))?;
            Ok(BridgePlan {
                vehicle: id.to_string(),
                kind: BridgeKind::Moos(addr.to_string()),
            })
        }
        "mavlink" => {
            shoal_bridge::mavlink_bridge::check_addr(addr)
                .map_err(|e| bad(format!("the autopilot: {e}")))?;
            Ok(BridgePlan {
                vehicle: id.to_string(),
                kind: BridgeKind::Mavlink(addr.to_string()),
            })
        }
        _ => Err(bad(format!(
            "\"{kind}\": expected moos:HOST:PORT or mavlink:ADDR"
        ))),
    }
}

/// The name prefix of a vehicle's bridge: it runs until it is stopped (a frontseat's
/// link does not end with the mission), so the run stops it at the end.
pub const BRIDGE: &str = "bridge-";

/// What the plan of a run depends on, already checked. One struct rather than
/// positional parameters so that a new flag is one new field.
#[derive(Debug, Clone)]
pub struct PlanOptions {
    /// The vehicle ids, in mission order.
    pub vehicles: Vec<String>,
    /// The mission file every process reads.
    pub mission_path: PathBuf,
    /// The Zenoh endpoint of `shoal up`'s router.
    pub endpoint: String,
    /// Wall time of mission time 0, Unix seconds.
    pub epoch: f64,
    pub warp: f64,
    /// The fleet key file, for the gateways (the only ones that encrypt).
    pub key: Option<PathBuf>,
    pub link: LinkPlan,
    /// Where each process's log (and the gateways' serial logs) go.
    pub logs: PathBuf,
    /// Where the emulators' stable serial paths go.
    pub ttys: PathBuf,
    /// The agents' state folder (their progress files), fresh for each run.
    pub state: PathBuf,
    /// Every process advances tick by tick on its inputs (`--lockstep`).
    pub lockstep: bool,
    /// Where each vehicle's own recorder writes (`--record-vehicles`): one `shoal
    /// record --vehicle ID` per vehicle into `<this>/ID/`; `None` for none.
    pub vehicle_records: Option<PathBuf>,
    /// The vehicles behind an autopilot bridge, each with its bridge process.
    pub bridges: Vec<BridgePlan>,
    /// The bridges take the helm (`--take-control`).
    pub take_control: bool,
}

/// The name prefix of a vehicle's recorder: its death does not stop the run, and it is
/// not restarted (its folder keeps what it recorded).
pub const RECORDER: &str = "record-";

/// One process of the run.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcSpec {
    /// Unique in the run: `channel-sim`, `gateway-ID`, `agent-ID`, `uwm2000-emu-ID`.
    pub name: String,
    /// The arguments to `shoal` (the first is the subcommand).
    pub args: Vec<String>,
    /// Its stdout and stderr.
    pub log: PathBuf,
}

/// The processes of a run, in start order: the world first, then per vehicle its
/// emulator (with `--link emu`), gateway and agent (and its bridge, its recorder).
pub fn plan(o: &PlanOptions) -> Vec<ProcSpec> {
    let spec = |name: String, args: Vec<String>| ProcSpec {
        log: o.logs.join(format!("{name}.log")),
        name,
        args,
    };
    let mut procs = vec![spec(WORLD.into(), common(o, WORLD, None))];
    for id in &o.vehicles {
        let mut g = common(o, "gateway", Some(id));
        match &o.link {
            LinkPlan::Sim => g.extend(["--link".into(), "sim".into()]),
            LinkPlan::Emu {
                garbage_rate,
                flip_rate,
                vanish,
            } => {
                let tty = o.ttys.join(format!("uwm2000-{id}"));
                let mut e = common(o, "uwm2000-emu", Some(id));
                e.extend(["--path".into(), path_arg(&tty)]);
                e.extend(["--garbage-rate".into(), garbage_rate.to_string()]);
                e.extend(["--flip-rate".into(), flip_rate.to_string()]);
                for w in vanish.get(id).into_iter().flatten() {
                    e.extend(["--vanish".into(), w.clone()]);
                }
                procs.push(spec(format!("uwm2000-emu-{id}"), e));
                g.extend(["--link".into(), format!("emu:{}", tty.display())]);
                g.extend([
                    "--serial-log".into(),
                    path_arg(&o.logs.join(format!("serial-{id}.log"))),
                ]);
            }
        }
        if let Some(k) = &o.key {
            g.extend(["--key".into(), path_arg(k)]);
        }
        procs.push(spec(format!("gateway-{id}"), g));
        let mut a = common(o, "agent", Some(id));
        a.extend(["--state-dir".into(), path_arg(&o.state)]);
        procs.push(spec(format!("agent-{id}"), a));
        if let Some(b) = o.bridges.iter().find(|b| &b.vehicle == id) {
            let mut args = vec!["bridge".to_string()];
            match &b.kind {
                BridgeKind::Moos(db) => {
                    args.extend(common(o, "moos", Some(id)));
                    args.extend(["--moosdb".into(), db.clone()]);
                }
                BridgeKind::Mavlink(addr) => {
                    // Its --connect is the autopilot's; the bus is --bus.
                    args.extend(common(o, "mavlink", Some(id)).into_iter().map(|a| {
                        if a == "--connect" {
                            "--bus".into()
                        } else {
                            a
                        }
                    }));
                    args.extend(["--connect".into(), addr.clone()]);
                }
            }
            if o.take_control {
                args.push("--take-control".into());
            }
            procs.push(spec(format!("{BRIDGE}{id}"), args));
        }
        if let Some(dir) = &o.vehicle_records {
            let r = vec![
                "record".into(),
                "--vehicle".into(),
                id.clone(),
                path_arg(&o.mission_path),
                "--connect".into(),
                o.endpoint.clone(),
                "--warp".into(),
                format!("{}", o.warp),
                "--idle-s".into(),
                "1".into(),
                "--out".into(),
                path_arg(&dir.join(id)),
            ];
            procs.push(spec(format!("{RECORDER}{id}"), r));
        }
    }
    procs
}

fn path_arg(p: &Path) -> String {
    p.display().to_string()
}

/// The flags every child takes. The vehicle comes first, so that
/// `pgrep -f "agent --vehicle auv2"` finds a child.
fn common(o: &PlanOptions, sub: &str, vehicle: Option<&str>) -> Vec<String> {
    let mut a = vec![sub.to_string()];
    if let Some(v) = vehicle {
        a.extend(["--vehicle".to_string(), v.to_string()]);
    }
    a.extend([
        "--mission".into(),
        path_arg(&o.mission_path),
        "--connect".into(),
        o.endpoint.clone(),
        "--epoch".into(),
        format!("{:.6}", o.epoch),
        "--warp".into(),
        format!("{}", o.warp),
        "--exit-with-parent".into(),
    ]);
    if o.lockstep {
        a.push("--lockstep".into());
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;

    fn options(link: LinkPlan, key: Option<&str>) -> PlanOptions {
        PlanOptions {
            vehicles: vec!["auv1".into(), "auv2".into()],
            mission_path: "m.toml".into(),
            endpoint: "tcp/127.0.0.1:7000".into(),
            epoch: 1000.5,
            warp: 4.0,
            key: key.map(PathBuf::from),
            link,
            logs: "run/logs".into(),
            ttys: "run/tty".into(),
            state: "run/state".into(),
            lockstep: false,
            vehicle_records: None,
            bridges: vec![],
            take_control: false,
        }
    }

    fn names(p: &[ProcSpec]) -> Vec<&str> {
        p.iter().map(|s| s.name.as_str()).collect()
    }

    fn find<'a>(p: &'a [ProcSpec], name: &str) -> &'a ProcSpec {
        p.iter().find(|s| s.name == name).expect(name)
    }

    /// The value after `flag`, if the flag is there.
    fn flag<'a>(s: &'a ProcSpec, flag: &str) -> Option<&'a str> {
        let i = s.args.iter().position(|a| a == flag)?;
        s.args.get(i + 1).map(String::as_str)
    }

    #[test]
    fn two_vehicles_over_sim_give_the_world_then_a_gateway_and_agent_each() {
        let p = plan(&options(LinkPlan::Sim, None));
        assert_eq!(
            names(&p),
            [
                "channel-sim",
                "gateway-auv1",
                "agent-auv1",
                "gateway-auv2",
                "agent-auv2"
            ]
        );
        let agent = find(&p, "agent-auv2");
        assert_eq!(&agent.args[..3], ["agent", "--vehicle", "auv2"]);
        assert_eq!(agent.log, Path::new("run/logs/agent-auv2.log"));
        for s in &p {
            assert_eq!(flag(s, "--mission"), Some("m.toml"), "{}", s.name);
            assert_eq!(flag(s, "--connect"), Some("tcp/127.0.0.1:7000"));
            assert_eq!(flag(s, "--epoch"), Some("1000.500000"));
            assert_eq!(flag(s, "--warp"), Some("4"));
            assert!(s.args.contains(&"--exit-with-parent".to_string()));
        }
        assert_eq!(find(&p, "channel-sim").args[0], "channel-sim");
        assert_eq!(flag(find(&p, "gateway-auv1"), "--link"), Some("sim"));
        assert_eq!(flag(find(&p, "gateway-auv1"), "--serial-log"), None);
        // Agents keep their progress in the run's state folder; nothing else has one.
        for s in &p {
            let want = s.name.starts_with("agent-").then_some("run/state");
            assert_eq!(flag(s, "--state-dir"), want, "{}", s.name);
        }
    }

    #[test]
    fn lockstep_goes_to_every_process_and_only_with_the_option() {
        let mut o = options(LinkPlan::Sim, None);
        let has = |p: &[ProcSpec]| {
            p.iter()
                .filter(|s| s.args.iter().any(|a| a == "--lockstep"))
                .count()
        };
        assert_eq!(has(&plan(&o)), 0);
        o.lockstep = true;
        assert_eq!(has(&plan(&o)), 5);
    }

    #[test]
    fn a_bridge_comes_after_its_vehicles_agent_with_the_common_flags_and_its_moosdb() {
        let mut o = options(LinkPlan::Sim, None);
        o.bridges = vec![
            BridgePlan {
                vehicle: "auv2".into(),
                kind: BridgeKind::Moos("127.0.0.1:9001".into()),
            },
            BridgePlan {
                vehicle: "auv1".into(),
                kind: BridgeKind::Mavlink("udpin:0.0.0.0:14551".into()),
            },
        ];
        let p = plan(&o);
        assert_eq!(
            names(&p),
            [
                "channel-sim",
                "gateway-auv1",
                "agent-auv1",
                "bridge-auv1",
                "gateway-auv2",
                "agent-auv2",
                "bridge-auv2"
            ]
        );
        let mav = find(&p, "bridge-auv1");
        assert_eq!(&mav.args[..4], ["bridge", "mavlink", "--vehicle", "auv1"]);
        assert_eq!(flag(mav, "--connect"), Some("udpin:0.0.0.0:14551"));
        assert_eq!(flag(mav, "--bus"), Some("tcp/127.0.0.1:7000"));
        let b = find(&p, "bridge-auv2");
        assert_eq!(&b.args[..4], ["bridge", "moos", "--vehicle", "auv2"]);
        assert_eq!(flag(b, "--moosdb"), Some("127.0.0.1:9001"));
        assert_eq!(flag(b, "--epoch"), Some("1000.500000"));
        assert!(!b.args.contains(&"--take-control".to_string()));
        o.take_control = true;
        assert!(find(&plan(&o), "bridge-auv2")
            .args
            .contains(&"--take-control".to_string()));
    }

    #[test]
    fn a_bridge_flag_names_a_vehicle_and_a_moosdb_and_refuses_anything_else() {
        let ids = ["auv1", "auv2"];
        assert_eq!(
            parse_bridge("auv2=moos:localhost:9000", &ids),
            Ok(BridgePlan {
                vehicle: "auv2".into(),
                kind: BridgeKind::Moos("localhost:9000".into())
            })
        );
        assert_eq!(
            parse_bridge("auv1=mavlink:udpin:0.0.0.0:14550", &ids),
            Ok(BridgePlan {
                vehicle: "auv1".into(),
                kind: BridgeKind::Mavlink("udpin:0.0.0.0:14550".into())
            })
        );
        for (spec, says) in [
            ("auv2", "expected ID=moos:HOST:PORT or ID=mavlink:ADDR"),
            (
                "auv9=moos:localhost:9000",
                "no vehicle \"auv9\" (the mission has auv1, auv2)",
            ),
            ("auv2=moos:localhost", "expected HOST:PORT"),
            ("auv2=moos:localhost:0", "expected HOST:PORT"),
            ("auv2=mavlink:serial:/dev/ttyACM0:115200", "mavlink-router"),
            (
                "auv2=ros:x",
                "\"ros\": expected moos:HOST:PORT or mavlink:ADDR",
            ),
        ] {
            let e = parse_bridge(spec, &ids).unwrap_err();
            assert!(e.starts_with(&format!("--bridge {spec}: ")), "{e}");
            assert!(e.contains(says), "{spec}: {e}");
        }
    }

    #[test]
    fn the_key_goes_to_gateways_only() {
        let p = plan(&options(LinkPlan::Sim, Some("fleet.key")));
        for s in &p {
            let want = s.name.starts_with("gateway-").then_some("fleet.key");
            assert_eq!(flag(s, "--key"), want, "{}", s.name);
        }
    }

    #[test]
    fn emu_adds_an_emulator_per_vehicle_and_points_its_gateway_at_it() {
        let vanish = BTreeMap::from([("auv2".to_string(), vec!["100:30".to_string()])]);
        let link = LinkPlan::Emu {
            garbage_rate: 0.01,
            flip_rate: 0.0,
            vanish,
        };
        let p = plan(&options(link, None));
        assert_eq!(
            names(&p),
            [
                "channel-sim",
                "uwm2000-emu-auv1",
                "gateway-auv1",
                "agent-auv1",
                "uwm2000-emu-auv2",
                "gateway-auv2",
                "agent-auv2"
            ]
        );
        let emu = find(&p, "uwm2000-emu-auv2");
        assert_eq!(&emu.args[..3], ["uwm2000-emu", "--vehicle", "auv2"]);
        assert_eq!(flag(emu, "--path"), Some("run/tty/uwm2000-auv2"));
        assert_eq!(flag(emu, "--garbage-rate"), Some("0.01"));
        assert_eq!(flag(emu, "--flip-rate"), Some("0"));
        assert_eq!(flag(emu, "--vanish"), Some("100:30"));
        assert_eq!(flag(find(&p, "uwm2000-emu-auv1"), "--vanish"), None);
        let g = find(&p, "gateway-auv2");
        assert_eq!(flag(g, "--link"), Some("emu:run/tty/uwm2000-auv2"));
        assert_eq!(flag(g, "--serial-log"), Some("run/logs/serial-auv2.log"));
    }
}
