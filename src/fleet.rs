//! `shoal fleet init`: a fleet's credentials and configuration in one folder. A fleet CA,
//! one certificate and key per host (CN = host name, IP SAN = its address), the acoustic
//! fleet key, each host's Zenoh router config (QUIC or TLS with client certificates off the
//! host, access control that denies by default and grants by certificate name and by
//! interface) and a systemd unit per process.
//!
//! Split as the rest of the shells are: [`parse`] checks the flags, [`generate`] makes
//! the credentials (the only randomness), [`files`] says which files hold what (pure),
//! and [`write`] puts them on disk, secrets created with mode 0600.

use std::collections::BTreeSet;
use std::io::Write;
use std::net::IpAddr;
use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
use std::path::{Path, PathBuf};

use anyhow::{anyhow, Context};
use clap::{Args, Subcommand};
use shoal_core::topics::{self, ALL_ACOUSTIC, ALL_NAV, ALL_SETPOINT};

use crate::error::Failure;

/// The port every router listens on (QUIC and TLS on the host's address, TCP on loopback).
pub const PORT: u16 = 7447;
/// Where a vehicle's router also listens for its autopilot bridge: TLS on loopback,
/// so that the bridge shows a certificate of its own (its grants are a few keys, not
/// the host's every key) and reaches its router whatever the vehicle's network does.
pub const BRIDGE_PORT: u16 = PORT + 1;
/// Where the units expect the host's files (copied there from the fleet folder).
pub const INSTALL_DIR: &str = "/etc/shoal";
/// The largest message a router reassembles. Every shoal payload is a few hundred bytes;
/// Zenoh's default (1 GiB) would let any peer make a router buffer that much.
pub const MAX_MESSAGE_SIZE: u64 = 1 << 20;
/// The manifest that marks a folder as a fleet folder (so `init` may replace it).
pub const MANIFEST: &str = "fleet.json";
/// The interface local processes reach their router on (plain TCP, loopback only).
const LOOPBACK_INTERFACE: &str = "lo";

/// Every message kind that carries a key's data or asks for it.
pub const DATA_MESSAGES: [&str; 6] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
];
/// What the simulated world (channel-sim on the water host) gives a vehicle: its
/// navigation and the frames the water delivers.
pub const WORLD_TO_VEHICLE: [&str; 2] = [ALL_NAV, ALL_ACOUSTIC];
/// What the simulated world takes from a vehicle: its setpoint and the frames it sends.
pub const VEHICLE_TO_WORLD: [&str; 2] = [ALL_SETPOINT, ALL_ACOUSTIC];

#[derive(Subcommand, Debug)]
pub enum FleetCommand {
    /// Generate a fleet: CA, per-host certificates and keys, fleet key, Zenoh router
    /// configs and systemd units, in DIR.
    ///
    /// Writes ca.pem (the fleet CA's certificate; its key is not kept: re-run init to
    /// add a host), HOST.pem and HOST.key (CN = HOST, IP SAN = its address), fleet.key
    /// (the acoustic tag key), HOST.json5 (the host's router: QUIC and TLS with client
    /// certificates on its address, plain TCP on loopback only, access control that
    /// denies by default), HOST-PROCESS.service (systemd units, restarted on failure)
    /// and fleet.json (the hosts). With --bridge also, per vehicle, ID-bridge.pem
    /// and ID-bridge.key (CN = ID-bridge) and ID-bridge.json5 (the bridge's client
    /// config: TLS to its router on loopback), granted only its vehicle's nav and
    /// bridge/status out and setpoint and received in. Private keys and fleet.key are created with mode
    /// 0600. Paths inside a HOST.json5 are relative to it. DIR must be absent, empty
    /// or an earlier fleet folder (whose files are replaced). Bad input exits 2 and
    /// writes nothing.
    Init(InitArgs),
}

#[derive(Args, Debug, Clone)]
pub struct InitArgs {
    /// The fleet folder to write.
    pub dir: PathBuf,
    /// A vehicle host, as ID=ADDR (its mission id and IP address); repeat per vehicle.
    #[arg(long = "vehicle", value_name = "ID=ADDR", required = true)]
    pub vehicles: Vec<String>,
    /// The shore station's IP address (it reads telemetry and may put an abort,
    /// nothing else).
    #[arg(long, value_name = "ADDR")]
    pub shore: String,
    /// The IP address of a host running channel-sim in place of the lake, for bench and
    /// network-namespace trials only: the vehicles grant it what the simulated world
    /// needs (put nav, read setpoint, acoustic keys) and their gateways use `--link sim`.
    #[arg(long, value_name = "ADDR")]
    pub water: Option<String>,
    /// Also write a unit per vehicle for its autopilot bridge, and the bridge's own
    /// credential: `moos` (`shoal bridge moos`, to the vehicle's MOOSDB at --moosdb) or
    /// `mavlink` (`shoal bridge mavlink`, to its ArduPilot autopilot at --autopilot).
    #[arg(long, value_name = "KIND")]
    pub bridge: Option<String>,
    /// With --bridge moos: every vehicle's MOOSDB, as the vehicle host sees it.
    #[arg(long, value_name = "HOST:PORT", default_value = "localhost:9000")]
    pub moosdb: String,
    /// With --bridge mavlink: every vehicle's autopilot as the vehicle host reaches it
    /// (a mavlink-router endpoint: BlueOS's, say, sending to 127.0.0.1:14551).
    #[arg(long, value_name = "ADDR", default_value = "udpin:127.0.0.1:14551")]
    pub autopilot: String,
}

/// A fleet's autopilot bridges (`--bridge`), one per vehicle, and where each reaches
/// its autopilot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FleetBridge {
    /// Its MOOSDB (HOST:PORT).
    Moos(String),
    /// Its MAVLink autopilot (`udpin:HOST:PORT`, ...).
    Mavlink(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Vehicle,
    Shore,
    Water,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Host {
    pub name: String,
    pub addr: IpAddr,
    pub role: Role,
}

/// The hosts of a fleet, checked: unique names and addresses, vehicles first.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Fleet {
    pub hosts: Vec<Host>,
    /// With `--bridge`: the vehicles' autopilot bridges, for their units.
    pub bridge: Option<FleetBridge>,
}

impl Fleet {
    pub fn vehicles(&self) -> impl Iterator<Item = &Host> {
        self.hosts.iter().filter(|h| h.role == Role::Vehicle)
    }
    pub fn water(&self) -> Option<&Host> {
        self.hosts.iter().find(|h| h.role == Role::Water)
    }
}

/// A host's certificate and private key (PEM).
#[derive(Debug, Clone)]
pub struct HostCredentials {
    pub cert_pem: String,
    pub key_pem: String,
}

/// Everything random about a fleet.
#[derive(Debug, Clone)]
pub struct Credentials {
    pub ca_pem: String,
    /// In the order of [`Fleet::hosts`].
    pub hosts: Vec<HostCredentials>,
    /// Each vehicle's autopilot bridge's (with `--bridge`), in the order of
    /// [`Fleet::hosts`]: `None` for a host without one.
    pub bridges: Vec<Option<HostCredentials>>,
    pub fleet_key: [u8; 32],
}

/// One file of the fleet folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FleetFile {
    pub name: String,
    pub contents: String,
    /// Created with mode 0600 (private keys, the fleet key).
    pub secret: bool,
}

fn bad(flag: &str, msg: String) -> Failure {
    Failure::BadInput(format!("{flag}: {msg}"))
}

fn parse_addr(flag: &str, s: &str) -> Result<IpAddr, Failure> {
    s.parse::<IpAddr>()
        .map_err(|_| bad(flag, format!("\"{s}\" is not an IP address")))
}

/// Checks the flags: every problem is bad input naming its flag.
pub fn parse(args: &InitArgs) -> Result<Fleet, Failure> {
    let mut hosts = Vec::new();
    for v in &args.vehicles {
        let (id, addr) = v
            .split_once('=')
            .ok_or_else(|| bad("--vehicle", format!("\"{v}\" is not ID=ADDR")))?;
        let ok = !id.is_empty()
            && id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
        if !ok {
            // The id is a key chunk (shoal/ID/...), a certificate name and a file name.
            return Err(bad(
                "--vehicle",
                format!("\"{v}\": the id must be letters, digits, '-' or '_'"),
            ));
        }
        hosts.push(Host {
            name: id.to_string(),
            addr: parse_addr("--vehicle", addr)?,
            role: Role::Vehicle,
        });
    }
    hosts.push(Host {
        name: "shore".into(),
        addr: parse_addr("--shore", &args.shore)?,
        role: Role::Shore,
    });
    if let Some(w) = &args.water {
        hosts.push(Host {
            name: "water".into(),
            addr: parse_addr("--water", w)?,
            role: Role::Water,
        });
    }
    let mut names = BTreeSet::new();
    let mut addrs = BTreeSet::new();
    for h in &hosts {
        let flag = match h.role {
            Role::Vehicle => "--vehicle",
            Role::Shore => "--shore",
            Role::Water => "--water",
        };
        // Certificate names are the access control's subjects: two hosts with one name
        // would hold each other's rights.
        if !names.insert(h.name.clone()) {
            return Err(bad(flag, format!("duplicate host name \"{}\"", h.name)));
        }
        if !addrs.insert(h.addr) {
            return Err(bad(flag, format!("duplicate address {}", h.addr)));
        }
    }
    let bridge = match args.bridge.as_deref() {
        None => None,
        Some("moos") => {
            shoal_bridge::moos::check_db_addr(&args.moosdb).map_err(|e| bad("--moosdb", e))?;
            Some(FleetBridge::Moos(args.moosdb.clone()))
        }
        Some("mavlink") => {
            shoal_bridge::mavlink_bridge::check_addr(&args.autopilot)
                .map_err(|e| bad("--autopilot", e))?;
            Some(FleetBridge::Mavlink(args.autopilot.clone()))
        }
        Some(other) => {
            return Err(bad(
                "--bridge",
                format!("\"{other}\": expected moos or mavlink"),
            ))
        }
    };
    Ok(Fleet { hosts, bridge })
}

/// Whether `dir` may be written: absent, empty, or an earlier fleet folder. Returns the
/// files of the earlier fleet (to replace).
pub fn check_dir(dir: &Path) -> Result<Vec<String>, Failure> {
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(bad("DIR", format!("{}: {e}", dir.display()))),
    };
    let count = entries.count();
    if count == 0 {
        return Ok(Vec::new());
    }
    let manifest = dir.join(MANIFEST);
    let earlier = std::fs::read_to_string(&manifest)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .filter(|v| v["generated_by"] == "shoal fleet init");
    match earlier {
        Some(v) => Ok(v["files"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|f| f.as_str())
                    // Only plain names: a manifest must not make init delete elsewhere.
                    .filter(|f| !f.contains('/') && !f.starts_with('.'))
                    .map(String::from)
                    .collect()
            })
            .unwrap_or_default()),
        None => Err(bad(
            "DIR",
            format!(
                "{} is not empty and not an earlier fleet folder (no {MANIFEST})",
                dir.display()
            ),
        )),
    }
}

/// The fleet's credentials: a CA, a certificate per host signed by it, a fleet key.
pub fn generate(fleet: &Fleet) -> anyhow::Result<Credentials> {
    use rcgen::{
        BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer,
        KeyPair, KeyUsagePurpose, SanType,
    };
    // Valid from the start of this year for three years: a trial season and then some,
    // without certificates that outlive the people who know where their keys went.
    let year = 1970 + (crate::runtime::unix_now() / 31_556_952.0) as i32;
    let (from, to) = (
        rcgen::date_time_ymd(year, 1, 1),
        rcgen::date_time_ymd(year + 3, 1, 1),
    );

    let ca_key = KeyPair::generate().context("generating the CA key")?;
    let mut ca = CertificateParams::default();
    ca.distinguished_name = rcgen::DistinguishedName::new();
    ca.distinguished_name
        .push(DnType::CommonName, "shoal fleet CA");
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
    ca.not_before = from;
    ca.not_after = to;
    let ca_cert = ca.self_signed(&ca_key).context("signing the CA")?;
    let issuer = Issuer::new(ca, ca_key);

    let mut hosts = Vec::new();
    for h in &fleet.hosts {
        let key = KeyPair::generate().context("generating a host key")?;
        let mut p = CertificateParams::default();
        p.distinguished_name = rcgen::DistinguishedName::new();
        // The access control's subject: Zenoh reads the peer certificate's CN.
        p.distinguished_name
            .push(DnType::CommonName, h.name.clone());
        // What a connecting router checks against the address it dialled.
        p.subject_alt_names = vec![SanType::IpAddress(h.addr)];
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        // Every router both listens (server) and connects or is connected to (client).
        p.extended_key_usages = vec![
            ExtendedKeyUsagePurpose::ServerAuth,
            ExtendedKeyUsagePurpose::ClientAuth,
        ];
        p.not_before = from;
        p.not_after = to;
        let cert = p
            .signed_by(&key, &issuer)
            .with_context(|| format!("signing the certificate of {}", h.name))?;
        hosts.push(HostCredentials {
            cert_pem: cert.pem(),
            key_pem: key.serialize_pem(),
        });
    }
    // A bridge's own certificate: a client only, named for its vehicle, so that its
    // router grants it its few keys and nothing else.
    let mut bridges = Vec::new();
    for h in &fleet.hosts {
        if fleet.bridge.is_none() || h.role != Role::Vehicle {
            bridges.push(None);
            continue;
        }
        let key = KeyPair::generate().context("generating a bridge key")?;
        let mut p = CertificateParams::default();
        p.distinguished_name = rcgen::DistinguishedName::new();
        p.distinguished_name
            .push(DnType::CommonName, bridge_name(&h.name));
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ClientAuth];
        p.not_before = from;
        p.not_after = to;
        let cert = p
            .signed_by(&key, &issuer)
            .with_context(|| format!("signing the certificate of {}'s bridge", h.name))?;
        bridges.push(Some(HostCredentials {
            cert_pem: cert.pem(),
            key_pem: key.serialize_pem(),
        }));
    }
    let mut fleet_key = [0u8; 32];
    getrandom::fill(&mut fleet_key).map_err(|e| anyhow!("the OS RNG: {e}"))?;
    Ok(Credentials {
        ca_pem: ca_cert.pem(),
        hosts,
        bridges,
        fleet_key,
    })
}

/// The certificate name (and file stem) of vehicle `host`'s autopilot bridge.
pub fn bridge_name(host: &str) -> String {
    format!("{host}-bridge")
}

/// The keys vehicle `host`'s bridge puts (its navigation, its health) and takes (its
/// agent's setpoints, the states its gateway accepted, for NODE_REPORTs).
fn bridge_keys(host: &str) -> ([String; 2], [String; 2]) {
    (
        [topics::nav(host), topics::bridge_status(host)],
        [topics::setpoint(host), topics::received(host)],
    )
}

/// The client config of vehicle `h`'s bridge: TLS to its router on loopback, with the
/// bridge's own certificate.
fn bridge_config(h: &Host) -> String {
    let b = bridge_name(&h.name);
    format!(
        "// Zenoh client config of {n}'s autopilot bridge, generated by `shoal fleet init`.\n\
         // Run on {n}: shoal bridge moos|mavlink ... --zenoh {b}.json5 (the files it names are beside it).\n\
         // TLS to the router on loopback with the bridge's own certificate: the router grants\n\
         // it {n}'s nav and bridge/status out and its setpoint and received in, nothing else.\n{{\n  mode: \"client\",\n\
         \x20 connect: {{ endpoints: [\"tls/127.0.0.1:{BRIDGE_PORT}\"] }},\n\
         \x20 listen: {{ endpoints: [] }},\n{SCOUTING}\
         \x20 transport: {{\n    link: {{\n      tls: {{\n\
         \x20       root_ca_certificate: \"ca.pem\",\n\
         \x20       enable_mtls: true,\n\
         \x20       connect_certificate: \"{b}.pem\",\n\
         \x20       connect_private_key: \"{b}.key\",\n\
         \x20       // The router's certificate names its address, not 127.0.0.1; the chain to\n\
         \x20       // the fleet CA is still checked, and nothing off this host listens here.\n\
         \x20       verify_name_on_connect: false,\n\
         \x20     }},\n    }},\n  }},\n}}\n",
        n = h.name,
    )
}

fn list(keys: &[&str]) -> String {
    let quoted: Vec<String> = keys.iter().map(|k| format!("\"{k}\"")).collect();
    format!("[{}]", quoted.join(", "))
}

fn endpoint(proto: &str, addr: IpAddr) -> String {
    match addr {
        IpAddr::V4(a) => format!("{proto}/{a}:{PORT}"),
        IpAddr::V6(a) => format!("{proto}/[{a}]:{PORT}"),
    }
}

/// One access-control rule (allow) in JSON5.
fn rule(id: &str, flows: &[&str], messages: &[&str], keys: &[&str]) -> String {
    format!(
        "      {{ id: \"{id}\", permission: \"allow\", flows: {}, messages: {}, key_exprs: {} }},\n",
        list(flows),
        list(messages),
        list(keys)
    )
}

/// A subject named by certificate: only QUIC and TLS links carry one.
fn cert_subject(id: &str, names: &[&str]) -> String {
    format!(
        "      {{ id: \"{id}\", cert_common_names: {}, link_protocols: [\"quic\", \"tls\"] }},\n",
        list(names)
    )
}

fn local_subject() -> String {
    // Plain TCP is listened to on 127.0.0.1 only, so a TCP link on `lo` is this host's
    // own process; a TLS link may arrive on `lo` too (a loopback trial), hence both.
    format!(
        "      {{ id: \"local\", interfaces: [\"{LOOPBACK_INTERFACE}\"], link_protocols: [\"tcp\"] }},\n"
    )
}

fn policy(id: &str, rules: &[&str], subjects: &[&str]) -> String {
    format!(
        "      {{ id: \"{id}\", rules: {}, subjects: {} }},\n",
        list(rules),
        list(subjects)
    )
}

fn tls_block(h: &Host) -> String {
    let n = &h.name;
    format!(
        r#"  transport: {{
    link: {{
      tls: {{
        // The fleet CA is the only root: a certificate from anywhere else is refused.
        root_ca_certificate: "ca.pem",
        listen_certificate: "{n}.pem",
        listen_private_key: "{n}.key",
        // Clients must show a fleet certificate: its CN is who they are to the ACL.
        enable_mtls: true,
        connect_certificate: "{n}.pem",
        connect_private_key: "{n}.key",
        // A router dialling a host checks that the certificate names that address.
        verify_name_on_connect: true,
        close_link_on_expiration: true,
      }},
      rx: {{ max_message_size: {MAX_MESSAGE_SIZE} }},
    }},
  }},
"#
    )
}

const SCOUTING: &str =
    "  scouting: { multicast: { enabled: false }, gossip: { enabled: false } },\n";

fn local_keys() -> Vec<&'static str> {
    topics::TELEMETRY
        .iter()
        .chain(&topics::VEHICLE_LOCAL)
        .copied()
        .collect()
}

fn vehicle_config(fleet: &Fleet, h: &Host) -> String {
    let n = &h.name;
    let water = fleet.water();
    let mut s = format!(
        "// Zenoh router of vehicle {n} ({addr}), generated by `shoal fleet init`.\n\
         // Run on {n}: shoal router --zenoh {n}.json5 (the files it names are beside it).\n\
         // The agent and the gateway connect on loopback: --connect tcp/127.0.0.1:{PORT}.\n\
         // Off the host only QUIC or TLS with a fleet certificate gets in (other hosts'\n\
         // routers dial QUIC: Zenoh's TLS link drops links busy both ways);\n\
         // the access control denies whatever it does not grant, and grants by\n\
         // certificate name (shore{w}) or, for this host's own processes, by plain TCP\n\
         // on loopback.\n{{\n  mode: \"router\",\n\
         \x20 listen: {{ endpoints: [\"tcp/127.0.0.1:{PORT}\", \"{quic}\", \"{tls}\"{bridge}] }},\n\
         \x20 connect: {{ endpoints: [] }}, // the shore connects here, not the reverse\n",
        addr = h.addr,
        tls = endpoint("tls", h.addr),
        quic = endpoint("quic", h.addr),
        w = if water.is_some() { ", water" } else { "" },
        // The bridge's own way in (its certificate, its few keys).
        bridge = if fleet.bridge.is_some() {
            format!(", \"tls/127.0.0.1:{BRIDGE_PORT}\"")
        } else {
            String::new()
        },
    );
    s += SCOUTING;
    s += &tls_block(h);
    s += "  access_control: {\n    enabled: true,\n    default_permission: \"deny\",\n    rules: [\n";
    // This host's processes: every shoal key, both ways (the state, received and
    // acoustic keys stay here because no other subject is granted them).
    s += &rule(
        "on_board",
        &["ingress", "egress"],
        &DATA_MESSAGES,
        &local_keys(),
    );
    // The shore subscribes to telemetry and is sent it; the one thing it may put is an
    // abort (`shoal abort`), which this router declares to it so that the put is routed
    // here. Nothing else that steers: no setpoint, no nav.
    s += &rule(
        "telemetry_subscribe",
        &["ingress"],
        &["declare_subscriber"],
        &topics::TELEMETRY,
    );
    s += &rule("telemetry_out", &["egress"], &["put"], &topics::TELEMETRY);
    s += &rule("abort_in", &["ingress"], &["put"], &topics::SHORE_COMMANDS);
    s += &rule(
        "abort_declare",
        &["egress"],
        &["declare_subscriber"],
        &topics::SHORE_COMMANDS,
    );
    if water.is_some() {
        // Bench and namespace trials: the simulated world drives the vehicle.
        s += &rule(
            "world_in",
            &["ingress"],
            &["put", "delete"],
            &WORLD_TO_VEHICLE,
        );
        s += &rule(
            "world_subscribe",
            &["ingress"],
            &["declare_subscriber"],
            &VEHICLE_TO_WORLD,
        );
        s += &rule("world_out", &["egress"], &["put"], &VEHICLE_TO_WORLD);
        s += &rule(
            "world_declare",
            &["egress"],
            &["declare_subscriber"],
            &WORLD_TO_VEHICLE,
        );
    }
    let bridged = fleet.bridge.is_some();
    if bridged {
        // The autopilot bridge puts the vehicle's navigation and its own health, and
        // takes the agent's setpoints and the states heard; the router declares its
        // interest in what the bridge puts, so that those puts are routed.
        let (out_keys, in_keys) = bridge_keys(n);
        let out_keys: Vec<&str> = out_keys.iter().map(String::as_str).collect();
        let in_keys: Vec<&str> = in_keys.iter().map(String::as_str).collect();
        s += &rule("bridge_puts", &["ingress"], &["put"], &out_keys);
        // (Any vehicle's: a recorder subscribes to shoal/*/nav. A declaration is only
        // interest; what the bridge may put is the rule above.)
        s += &rule(
            "bridge_put_declare",
            &["egress"],
            &["declare_subscriber"],
            &[topics::ALL_NAV, topics::ALL_BRIDGE_STATUS],
        );
        s += &rule(
            "bridge_subscribes",
            &["ingress"],
            &["declare_subscriber"],
            &in_keys,
        );
        s += &rule("bridge_gets", &["egress"], &["put"], &in_keys);
    }
    s += "    ],\n    subjects: [\n";
    s += &local_subject();
    s += &cert_subject("shore", &["shore"]);
    if water.is_some() {
        s += &cert_subject("water", &["water"]);
    }
    if bridged {
        s += &format!(
            "      {{ id: \"bridge\", cert_common_names: [\"{}\"], link_protocols: [\"tls\"] }},\n",
            bridge_name(n)
        );
    }
    s += "    ],\n    policies: [\n";
    s += &policy("on_board", &["on_board"], &["local"]);
    s += &policy(
        "shore_reads_telemetry_and_may_abort",
        &[
            "telemetry_subscribe",
            "telemetry_out",
            "abort_in",
            "abort_declare",
        ],
        &["shore"],
    );
    if water.is_some() {
        s += &policy(
            "water_is_the_world",
            &["world_in", "world_subscribe", "world_out", "world_declare"],
            &["water"],
        );
    }
    if bridged {
        s += &policy(
            "bridge_steers_its_vehicle_only",
            &[
                "bridge_puts",
                "bridge_put_declare",
                "bridge_subscribes",
                "bridge_gets",
            ],
            &["bridge"],
        );
    }
    s += "    ],\n  },\n}\n";
    s
}

/// The shore's and the water's routers: loopback for the host's tools, QUIC out to
/// every vehicle, and access control that takes from the vehicles only what this host
/// is for.
fn outward_config(fleet: &Fleet, h: &Host) -> String {
    let n = &h.name;
    let vehicles: Vec<&str> = fleet.vehicles().map(|v| v.name.as_str()).collect();
    // QUIC, not TLS: Zenoh 1.10's TLS link reads and writes one rustls connection from
    // two tasks at once, and a link busy both ways fails every second or so ("handshake
    // not complete"); QUIC (TLS 1.3 inside, the same certificates) has no such fault.
    let connect: Vec<String> = fleet.vehicles().map(|v| endpoint("quic", v.addr)).collect();
    let connect: Vec<&str> = connect.iter().map(String::as_str).collect();
    let (what, local, from_vehicles, to_vehicles, to_messages) = match h.role {
        Role::Shore => (
            "the shore station: it reads the vehicles' telemetry and may abort them; \
             tools on this host subscribe on loopback to telemetry keys (shoal/*/nav, \
             ...) and `shoal abort --connect tcp/127.0.0.1:7447` puts shoal/<id>/abort",
            {
                let mut k = topics::TELEMETRY.to_vec();
                k.extend(topics::SHORE_COMMANDS);
                k
            },
            topics::TELEMETRY.to_vec(),
            topics::SHORE_COMMANDS.to_vec(),
            &["put"][..],
        ),
        _ => (
            "the water host (bench and namespace trials only): channel-sim runs the \
             simulated world for the vehicles",
            {
                let mut k = VEHICLE_TO_WORLD.to_vec();
                k.extend(WORLD_TO_VEHICLE);
                k.push(topics::CHANNEL_EVENTS);
                k.sort();
                k.dedup();
                k
            },
            VEHICLE_TO_WORLD.to_vec(),
            WORLD_TO_VEHICLE.to_vec(),
            &["put", "delete"][..],
        ),
    };
    let mut s = format!(
        "// Zenoh router of {n} ({addr}), generated by `shoal fleet init`: {what}.\n\
         // Run on {n}: shoal router --zenoh {n}.json5 (the files it names are beside it).\n\
         // Local processes connect on loopback: --connect tcp/127.0.0.1:{PORT}.\n{{\n  mode: \"router\",\n\
         \x20 listen: {{ endpoints: [\"tcp/127.0.0.1:{PORT}\"] }},\n\
         \x20 connect: {{\n    endpoints: {},\n    timeout_ms: -1, // keep trying: vehicles come and go with the surface link\n  }},\n",
        list(&connect),
        addr = h.addr,
    );
    s += SCOUTING;
    s += &tls_block(h);
    s += "  access_control: {\n    enabled: true,\n    default_permission: \"deny\",\n    rules: [\n";
    s += &rule("on_host", &["ingress", "egress"], &DATA_MESSAGES, &local);
    s += &rule("from_vehicles", &["ingress"], &["put"], &from_vehicles);
    s += &rule(
        "subscribe_vehicles",
        &["egress"],
        &["declare_subscriber"],
        &from_vehicles,
    );
    let mut vehicle_rules = vec!["from_vehicles", "subscribe_vehicles"];
    if !to_vehicles.is_empty() {
        s += &rule("to_vehicles", &["egress"], to_messages, &to_vehicles);
        s += &rule(
            "vehicles_subscribe",
            &["ingress"],
            &["declare_subscriber"],
            &to_vehicles,
        );
        vehicle_rules.extend(["to_vehicles", "vehicles_subscribe"]);
    }
    s += "    ],\n    subjects: [\n";
    s += &local_subject();
    s += &cert_subject("vehicles", &vehicles);
    s += "    ],\n    policies: [\n";
    s += &policy("on_host", &["on_host"], &["local"]);
    s += &policy("vehicles", &vehicle_rules, &["vehicles"]);
    s += "    ],\n  },\n}\n";
    s
}

fn unit(host: &str, process: &str, description: &str, exec: &str, extra: &str) -> FleetFile {
    let after = if process == "router" {
        "network-online.target".to_string()
    } else {
        format!("{host}-router.service")
    };
    let contents = format!(
        "# {host}: {description} (generated by `shoal fleet init`).\n\
         # Install on {host}: the host's files in {INSTALL_DIR}/ (owned by user shoal, keys 0600),\n\
         # this unit in /etc/systemd/system/, then `systemctl enable --now {host}-{process}`.\n\
         [Unit]\nDescription=shoal {process} ({host})\nAfter={after}\nWants={after}\n\n\
         [Service]\n{extra}ExecStart={exec}\n\
         # A crash (or a bind before the address is up) is retried, not left down.\n\
         Restart=on-failure\nRestartSec=2\nUser=shoal\nNoNewPrivileges=yes\n\
         ProtectSystem=strict\nProtectHome=yes\nPrivateTmp=yes\n\n\
         [Install]\nWantedBy=multi-user.target\n"
    );
    FleetFile {
        name: format!("{host}-{process}.service"),
        contents,
        secret: false,
    }
}

fn units(fleet: &Fleet, h: &Host) -> Vec<FleetFile> {
    let n = &h.name;
    let shoal = "/usr/local/bin/shoal";
    let d = INSTALL_DIR;
    let local = format!("tcp/127.0.0.1:{PORT}");
    // The mission and its epoch are the trial's, not the fleet's: the operator writes
    // them (SHOAL_EPOCH=Unix seconds in mission.env) on every host alike.
    let env = format!("EnvironmentFile={d}/mission.env\n");
    let mut out = vec![unit(
        n,
        "router",
        "the host's Zenoh router",
        &format!("{shoal} router --zenoh {d}/{n}.json5"),
        "",
    )];
    match h.role {
        Role::Vehicle => {
            out.push(unit(
                n,
                "agent",
                "the formation controller",
                &format!(
                    "{shoal} agent --mission {d}/mission.toml --vehicle {n} --connect {local} --epoch ${{SHOAL_EPOCH}} --state-dir /var/lib/shoal"
                ),
                // Its progress (which waypoint, which leader fix), so that a restart
                // (Restart=on-failure, or a reboot) resumes the leg it was on: systemd
                // creates /var/lib/shoal for user shoal, writable under ProtectSystem.
                &format!("{env}StateDirectory=shoal\n"),
            ));
            // With a water host the frames cross the simulated water over Zenoh;
            // otherwise they go through the modem on the serial port.
            // (A serial log only exists with a serial link: the gateway refuses
            // `--serial-log` with `--link sim`.)
            let link = if fleet.water().is_some() {
                "sim".to_string()
            } else {
                format!("serial:/dev/ttyUSB0 --serial-log /var/log/shoal/serial-{n}.log")
            };
            out.push(unit(
                n,
                "gateway",
                "the acoustic link layer",
                &format!(
                    "{shoal} gateway --mission {d}/mission.toml --vehicle {n} --link {link} --key {d}/fleet.key --connect {local} --epoch ${{SHOAL_EPOCH}}"
                ),
                &format!("{env}SupplementaryGroups=dialout\nLogsDirectory=shoal\n"),
            ));
            // Under water the shore hears nothing: the vehicle keeps its own record of
            // each trial (a folder per epoch, named for the vehicle so that the folders
            // copied ashore do not collide), for `shoal merge`. A restart mid-trial
            // keeps what it had as `partial-N/`; a stop (SIGTERM) leaves `partial/`.
            out.push(unit(
                n,
                "recorder",
                "the vehicle's own record of the trial",
                &format!(
                    "{shoal} record {d}/mission.toml --vehicle {n} --connect {local} --epoch ${{SHOAL_EPOCH}} --records /var/lib/shoal/records"
                ),
                &format!("{env}StateDirectory=shoal\nSuccessExitStatus=130 143\n"),
            ));
            // The vehicle's own autopilot, where the fleet has one: its MOOSDB's
            // navigation in as nav, the agent's setpoints out (docs/bridges.md).
            let b = bridge_name(n);
            match &fleet.bridge {
                Some(FleetBridge::Moos(db)) => out.push(unit(
                    n,
                    "bridge",
                    "the autopilot bridge to the vehicle's MOOSDB",
                    &format!(
                        "{shoal} bridge moos --mission {d}/mission.toml --vehicle {n} --moosdb {db} --zenoh {d}/{b}.json5 --epoch ${{SHOAL_EPOCH}}"
                    ),
                    &env,
                )),
                Some(FleetBridge::Mavlink(addr)) => out.push(unit(
                    n,
                    "bridge",
                    "the autopilot bridge to the vehicle's MAVLink autopilot",
                    &format!(
                        "{shoal} bridge mavlink --mission {d}/mission.toml --vehicle {n} --connect {addr} --zenoh {d}/{b}.json5 --epoch ${{SHOAL_EPOCH}}"
                    ),
                    &env,
                )),
                None => {}
            }
        }
        Role::Water => out.push(unit(
            n,
            "channel-sim",
            "the simulated world in place of the lake",
            &format!(
                "{shoal} channel-sim --mission {d}/mission.toml --connect {local} --epoch ${{SHOAL_EPOCH}}"
            ),
            &env,
        )),
        Role::Shore => {}
    }
    out
}

/// The fleet folder's files and their contents (pure: the credentials are given).
pub fn files(fleet: &Fleet, creds: &Credentials) -> Vec<FleetFile> {
    let mut out = vec![FleetFile {
        name: "ca.pem".into(),
        contents: creds.ca_pem.clone(),
        secret: false,
    }];
    out.push(FleetFile {
        name: "fleet.key".into(),
        contents: format!(
            "# shoal fleet key, generated by `shoal fleet init`: the acoustic frames' tag key.\n\
             # SECRET: every vehicle (--key) and nowhere else; keep it out of any repository.\n{}\n",
            hex::encode(creds.fleet_key)
        ),
        secret: true,
    });
    for (h, c) in fleet.hosts.iter().zip(&creds.hosts) {
        out.push(FleetFile {
            name: format!("{}.pem", h.name),
            contents: c.cert_pem.clone(),
            secret: false,
        });
        out.push(FleetFile {
            name: format!("{}.key", h.name),
            contents: c.key_pem.clone(),
            secret: true,
        });
        let config = match h.role {
            Role::Vehicle => vehicle_config(fleet, h),
            _ => outward_config(fleet, h),
        };
        out.push(FleetFile {
            name: format!("{}.json5", h.name),
            contents: config,
            secret: false,
        });
        out.extend(units(fleet, h));
    }
    for (h, c) in fleet.hosts.iter().zip(&creds.bridges) {
        let Some(c) = c else { continue };
        let b = bridge_name(&h.name);
        out.push(FleetFile {
            name: format!("{b}.pem"),
            contents: c.cert_pem.clone(),
            secret: false,
        });
        out.push(FleetFile {
            name: format!("{b}.key"),
            contents: c.key_pem.clone(),
            secret: true,
        });
        out.push(FleetFile {
            name: format!("{b}.json5"),
            contents: bridge_config(h),
            secret: false,
        });
    }
    let hosts: Vec<serde_json::Value> = fleet
        .hosts
        .iter()
        .map(|h| {
            serde_json::json!({
                "name": h.name,
                "addr": h.addr.to_string(),
                "role": format!("{:?}", h.role).to_lowercase(),
            })
        })
        .collect();
    let mut names: Vec<String> = out.iter().map(|f| f.name.clone()).collect();
    names.push(MANIFEST.into());
    let manifest = serde_json::json!({
        "generated_by": "shoal fleet init",
        "hosts": hosts,
        "files": names,
    });
    out.push(FleetFile {
        name: MANIFEST.into(),
        contents: format!("{}\n", serde_json::to_string_pretty(&manifest).unwrap()),
        secret: false,
    });
    out
}

/// Writes the files into `dir` (created 0700), after removing an earlier fleet's files.
/// Secrets are created with mode 0600 from the start, never widened and narrowed.
pub fn write(dir: &Path, earlier: &[String], files: &[FleetFile]) -> anyhow::Result<()> {
    std::fs::DirBuilder::new()
        .recursive(true)
        .mode(0o700)
        .create(dir)
        .with_context(|| format!("creating {}", dir.display()))?;
    for f in earlier {
        match std::fs::remove_file(dir.join(f)) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(e).with_context(|| format!("removing {}", dir.join(f).display()))
            }
            _ => {}
        }
    }
    for f in files {
        let path = dir.join(&f.name);
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(if f.secret { 0o600 } else { 0o644 })
            .open(&path)
            .with_context(|| format!("creating {}", path.display()))?;
        file.write_all(f.contents.as_bytes())
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// `shoal fleet ...`.
pub fn run(cmd: FleetCommand) -> Result<(), Failure> {
    match cmd {
        FleetCommand::Init(args) => {
            let fleet = parse(&args)?;
            let earlier = check_dir(&args.dir)?;
            let creds = generate(&fleet)?;
            let files = files(&fleet, &creds);
            write(&args.dir, &earlier, &files)?;
            for f in &files {
                println!("{}", args.dir.join(&f.name).display());
            }
            Ok(())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(vehicles: &[&str], shore: &str, water: Option<&str>) -> InitArgs {
        InitArgs {
            dir: PathBuf::from("/nonexistent"),
            vehicles: vehicles.iter().map(|s| s.to_string()).collect(),
            shore: shore.into(),
            water: water.map(String::from),
            bridge: None,
            moosdb: "localhost:9000".into(),
            autopilot: "udpin:127.0.0.1:14551".into(),
        }
    }

    #[test]
    fn a_fleet_with_moos_bridges_gets_a_bridge_unit_per_vehicle() {
        let mut a = args(&["auv1=192.0.2.11", "auv2=192.0.2.12"], "192.0.2.1", None);
        assert!(parse(&a).unwrap().bridge.is_none());
        a.bridge = Some("moos".into());
        a.moosdb = "127.0.0.1:9001".into();
        let f = parse(&a).unwrap();
        let out = files(&f, &fake_creds(&f));
        let unit = out
            .iter()
            .find(|u| u.name == "auv2-bridge.service")
            .unwrap();
        assert!(
            unit.contents.contains("ExecStart=/usr/local/bin/shoal bridge moos --mission /etc/shoal/mission.toml --vehicle auv2 --moosdb 127.0.0.1:9001 --zenoh /etc/shoal/auv2-bridge.json5 --epoch ${SHOAL_EPOCH}\n"),
            "{}",
            unit.contents
        );
        // Its own credential: a certificate, a secret key and a client config, per vehicle.
        for name in ["auv2-bridge.pem", "auv2-bridge.key", "auv2-bridge.json5"] {
            let f = out.iter().find(|f| f.name == name).expect(name);
            assert_eq!(f.secret, name.ends_with(".key"), "{name}");
        }
        let client = json5_value(
            &out.iter()
                .find(|f| f.name == "auv2-bridge.json5")
                .unwrap()
                .contents,
        );
        assert_eq!(client["mode"], "client");
        assert_eq!(client["connect"]["endpoints"][0], "tls/127.0.0.1:7448");
        assert_eq!(
            client["transport"]["link"]["tls"]["connect_certificate"],
            "auv2-bridge.pem"
        );
        // Its router listens for it on loopback TLS and grants it its vehicle's four keys.
        let router = json5_value(
            &out.iter()
                .find(|f| f.name == "auv2.json5")
                .unwrap()
                .contents,
        );
        assert!(router["listen"]["endpoints"]
            .as_array()
            .unwrap()
            .contains(&serde_json::json!("tls/127.0.0.1:7448")));
        let acl = &router["access_control"];
        let subject = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["id"] == "bridge")
            .unwrap();
        assert_eq!(
            subject["cert_common_names"],
            serde_json::json!(["auv2-bridge"])
        );
        assert_eq!(subject["link_protocols"], serde_json::json!(["tls"]));
        let policy = acl["policies"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["subjects"] == serde_json::json!(["bridge"]))
            .unwrap();
        let mut granted: Vec<(String, String, String)> = Vec::new();
        for id in policy["rules"].as_array().unwrap() {
            let r = acl["rules"]
                .as_array()
                .unwrap()
                .iter()
                .find(|r| &r["id"] == id)
                .unwrap();
            assert_eq!(r["permission"], "allow");
            for flow in r["flows"].as_array().unwrap() {
                for msg in r["messages"].as_array().unwrap() {
                    for key in r["key_exprs"].as_array().unwrap() {
                        granted.push((
                            flow.as_str().unwrap().into(),
                            msg.as_str().unwrap().into(),
                            key.as_str().unwrap().into(),
                        ));
                    }
                }
            }
        }
        granted.sort();
        let want = |f: &str, m: &str, k: &str| (f.to_string(), m.to_string(), k.to_string());
        assert_eq!(
            granted,
            [
                want("egress", "declare_subscriber", "shoal/*/bridge/status"),
                want("egress", "declare_subscriber", "shoal/*/nav"),
                want("egress", "put", "shoal/auv2/received"),
                want("egress", "put", "shoal/auv2/setpoint"),
                want("ingress", "declare_subscriber", "shoal/auv2/received"),
                want("ingress", "declare_subscriber", "shoal/auv2/setpoint"),
                want("ingress", "put", "shoal/auv2/bridge/status"),
                want("ingress", "put", "shoal/auv2/nav"),
            ]
        );
        // Without --bridge: no bridge listener, subject or files.
        let plain = files(
            &parse(&args(&["auv1=192.0.2.11"], "192.0.2.1", None)).unwrap(),
            &fake_creds(&parse(&args(&["auv1=192.0.2.11"], "192.0.2.1", None)).unwrap()),
        );
        assert!(!plain.iter().any(|f| f.name.contains("-bridge")));
        assert!(!plain
            .iter()
            .find(|f| f.name == "auv1.json5")
            .unwrap()
            .contents
            .contains("7448"));
        assert!(unit
            .contents
            .contains("EnvironmentFile=/etc/shoal/mission.env"));
        assert!(out.iter().any(|u| u.name == "auv1-bridge.service"));
        assert!(!out.iter().any(|u| u.name == "shore-bridge.service"));
        for (kind, db, flag) in [
            ("ros", "localhost:9000", "--bridge"),
            ("moos", "localhost", "--moosdb"),
        ] {
            a.bridge = Some(kind.into());
            a.moosdb = db.into();
            assert_eq!(flag_of(parse(&a)), flag, "{kind} {db}");
        }
        // A MAVLink fleet: the same credential, the autopilot's address in the unit.
        a.bridge = Some("mavlink".into());
        a.autopilot = "serial:/dev/ttyACM0:115200".into();
        assert_eq!(flag_of(parse(&a)), "--autopilot");
        a.autopilot = "udpin:127.0.0.1:14551".into();
        let f = parse(&a).unwrap();
        let out = files(&f, &fake_creds(&f));
        let unit = out
            .iter()
            .find(|u| u.name == "auv2-bridge.service")
            .unwrap();
        assert!(
            unit.contents.contains("ExecStart=/usr/local/bin/shoal bridge mavlink --mission /etc/shoal/mission.toml --vehicle auv2 --connect udpin:127.0.0.1:14551 --zenoh /etc/shoal/auv2-bridge.json5 --epoch ${SHOAL_EPOCH}\n"),
            "{}",
            unit.contents
        );
        assert!(out.iter().any(|f| f.name == "auv2-bridge.key" && f.secret));
    }

    fn fake_creds(f: &Fleet) -> Credentials {
        Credentials {
            ca_pem: "CA".into(),
            hosts: f
                .hosts
                .iter()
                .map(|h| HostCredentials {
                    cert_pem: format!("CERT {}", h.name),
                    key_pem: format!("KEY {}", h.name),
                })
                .collect(),
            bridges: f
                .hosts
                .iter()
                .map(|h| {
                    (f.bridge.is_some() && h.role == Role::Vehicle).then(|| HostCredentials {
                        cert_pem: format!("CERT {}-bridge", h.name),
                        key_pem: format!("KEY {}-bridge", h.name),
                    })
                })
                .collect(),
            fleet_key: [7; 32],
        }
    }

    fn flag_of(r: Result<Fleet, Failure>) -> String {
        match r {
            Err(Failure::BadInput(m)) => m.split(':').next().unwrap().to_string(),
            other => panic!("expected bad input, got {other:?}"),
        }
    }

    #[test]
    fn bad_flags_are_named() {
        let a = |v: &[&str], s, w| flag_of(parse(&args(v, s, w)));
        assert_eq!(a(&["auv1"], "192.0.2.1", None), "--vehicle");
        assert_eq!(a(&["auv1=192.0.2.300"], "192.0.2.1", None), "--vehicle");
        assert_eq!(a(&["a/b=192.0.2.3"], "192.0.2.1", None), "--vehicle");
        assert_eq!(a(&["=192.0.2.3"], "192.0.2.1", None), "--vehicle");
        assert_eq!(a(&["auv1=192.0.2.11"], "shore", None), "--shore");
        assert_eq!(a(&["auv1=192.0.2.11"], "192.0.2.1", Some("x")), "--water");
        assert_eq!(
            a(&["auv1=192.0.2.11", "auv1=192.0.2.12"], "192.0.2.1", None),
            "--vehicle"
        );
        assert_eq!(a(&["shore=192.0.2.11"], "192.0.2.1", None), "--shore");
        assert_eq!(a(&["auv1=192.0.2.1"], "192.0.2.1", None), "--shore");
    }

    #[test]
    fn every_host_gets_its_files_and_only_secrets_are_secret() {
        let f = parse(&args(
            &["auv1=192.0.2.11", "auv2=192.0.2.12"],
            "192.0.2.1",
            Some("192.0.2.5"),
        ))
        .unwrap();
        let out = files(&f, &fake_creds(&f));
        let names: BTreeSet<&str> = out.iter().map(|f| f.name.as_str()).collect();
        for n in [
            "ca.pem",
            "fleet.key",
            "fleet.json",
            "auv1.json5",
            "auv1.pem",
            "auv1.key",
            "auv1-router.service",
            "auv1-agent.service",
            "auv1-gateway.service",
            "auv1-recorder.service",
            "auv2.json5",
            "shore.json5",
            "shore.key",
            "shore-router.service",
            "water.json5",
            "water-router.service",
            "water-channel-sim.service",
        ] {
            assert!(names.contains(n), "{n} missing from {names:?}");
        }
        assert!(!names.contains("shore-agent.service"));
        let secret: BTreeSet<&str> = out
            .iter()
            .filter(|f| f.secret)
            .map(|f| f.name.as_str())
            .collect();
        assert_eq!(
            secret,
            BTreeSet::from([
                "fleet.key",
                "auv1.key",
                "auv2.key",
                "shore.key",
                "water.key"
            ])
        );
        let key = out.iter().find(|f| f.name == "fleet.key").unwrap();
        let hex_line = key.contents.lines().find(|l| !l.starts_with('#')).unwrap();
        assert_eq!(hex::decode(hex_line).unwrap(), vec![7u8; 32]);
        for u in out.iter().filter(|f| f.name.ends_with(".service")) {
            assert!(u.contents.contains("\nRestart=on-failure\n"), "{}", u.name);
        }
    }

    #[test]
    fn configs_are_zenoh_configs_with_quic_and_tls_outside_and_tcp_on_loopback() {
        let f = parse(&args(&["auv1=192.0.2.11"], "192.0.2.1", None)).unwrap();
        let out = files(&f, &fake_creds(&f));
        let get = |n: &str| out.iter().find(|f| f.name == n).unwrap().contents.clone();
        let v: serde_json::Value = json5_value(&get("auv1.json5"));
        assert_eq!(v["mode"], "router");
        assert_eq!(
            v["listen"]["endpoints"],
            serde_json::json!([
                "tcp/127.0.0.1:7447",
                "quic/192.0.2.11:7447",
                "tls/192.0.2.11:7447"
            ])
        );
        assert_eq!(v["access_control"]["default_permission"], "deny");
        assert_eq!(v["transport"]["link"]["tls"]["enable_mtls"], true);
        let shore: serde_json::Value = json5_value(&get("shore.json5"));
        assert_eq!(
            shore["connect"]["endpoints"],
            serde_json::json!(["quic/192.0.2.11:7447"])
        );
        // Zenoh itself accepts them (every key exists, every value has its type).
        for n in ["auv1.json5", "shore.json5"] {
            zenoh::Config::from_json5(&get(n)).unwrap_or_else(|e| panic!("{n}: {e}"));
        }
        // Without --water no water identity exists anywhere.
        assert!(out.iter().all(|f| !f.contents.contains("water")));
        let agent = get("auv1-agent.service");
        assert!(agent.contains("\nStateDirectory=shoal\n"), "{agent}");
        assert!(agent.contains(" --state-dir /var/lib/shoal\n"), "{agent}");
        let gw = get("auv1-gateway.service");
        assert!(gw.contains("--link serial:/dev/ttyUSB0"), "{gw}");
        assert!(gw.contains("--connect tcp/127.0.0.1:7447"), "{gw}");
        let rec = get("auv1-recorder.service");
        for part in [
            "\nExecStart=/usr/local/bin/shoal record /etc/shoal/mission.toml --vehicle auv1 \
             --connect tcp/127.0.0.1:7447 --epoch ${SHOAL_EPOCH} --records /var/lib/shoal/records\n",
            "\nEnvironmentFile=/etc/shoal/mission.env\n",
            "\nStateDirectory=shoal\n",
            "\nSuccessExitStatus=130 143\n",
            "\nAfter=auv1-router.service\n",
        ] {
            assert!(rec.contains(part), "{part}: {rec}");
        }
        assert!(!out.iter().any(|f| f.name == "shore-recorder.service"));
    }

    fn json5_value(s: &str) -> serde_json::Value {
        // Zenoh parses the JSON5; for the test's own reading, its config gives JSON back.
        let c = zenoh::Config::from_json5(s).unwrap();
        let mut v = serde_json::Map::new();
        for k in ["mode", "listen", "connect", "access_control", "transport"] {
            v.insert(
                k.into(),
                serde_json::from_str(&c.get_json(k).unwrap()).unwrap(),
            );
        }
        serde_json::Value::Object(v)
    }

    #[test]
    fn generated_certificates_are_pem_for_every_host() {
        let f = parse(&args(&["auv1=192.0.2.11"], "192.0.2.1", None)).unwrap();
        let c = generate(&f).unwrap();
        assert!(c.ca_pem.starts_with("-----BEGIN CERTIFICATE-----"));
        assert_eq!(c.hosts.len(), 2);
        for h in &c.hosts {
            assert!(h.cert_pem.starts_with("-----BEGIN CERTIFICATE-----"));
            assert!(h.key_pem.starts_with("-----BEGIN PRIVATE KEY-----"));
        }
        assert_ne!(c.fleet_key, [0; 32]);
        assert_ne!(c.fleet_key, generate(&f).unwrap().fleet_key);
    }
}
