//! `shoal abort --connect ENDPOINT --vehicle ID`: the operator's abort, over IP. A Zenoh
//! client puts on `shoal/<ID>/abort` (what the vehicle's gateway and agent subscribe
//! to), once a subscriber of that key is reachable, and exits. The vehicle's agent then
//! takes `safety.on_end` and its gateway sends an abort frame at its next transmit
//! opportunity, which every gateway that accepts it passes on once. From the shore it
//! goes through the shore router (`--connect tcp/127.0.0.1:7447` on the shore host),
//! whose access control lets the shore put exactly this key on the vehicles; or straight
//! to a vehicle's router with the shore's certificate (`--zenoh`, a TLS client config).
//!
//! Exit status: 0 once the put is done (a subscriber matched it), 1 if no session or
//! no subscriber within `--timeout-s`, 2 for bad input.

use std::time::Duration;

use anyhow::anyhow;
use clap::Args;
use shoal_core::topics::{self, AbortRequestMsg};

use super::{zenoh_config, Failure};

/// What `--help` says this command is.
pub const ABOUT: &str = "Abort the mission on a vehicle that has an IP link: puts on shoal/<ID>/abort, so the vehicle takes safety.on_end and its modem sends an abort frame that every vehicle passes on once. Exit status: 0 when the put is done, 1 if it cannot reach a subscriber of the key within --timeout-s, 2 for bad input.";

#[derive(Args, Debug, Clone)]
#[command(group(clap::ArgGroup::new("session").required(true).args(["connect", "zenoh"])))]
pub struct AbortArgs {
    /// Connect to this Zenoh endpoint as a client: `shoal up`'s `--listen` endpoint, the
    /// shore router on its host (tcp/127.0.0.1:7447), or a vehicle router.
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Option<String>,
    /// A Zenoh JSON5 client config instead (a TLS link with the shore's certificate).
    /// Multicast scouting is turned off whatever the file says.
    #[arg(long, value_name = "CONFIG")]
    pub zenoh: Option<std::path::PathBuf>,
    /// The vehicle to abort (its `id` in the mission).
    #[arg(long, value_name = "ID")]
    pub vehicle: String,
    /// Why (logged by the vehicle's gateway).
    #[arg(long, default_value = "operator", value_name = "TEXT")]
    pub reason: String,
    /// Wall seconds to wait for the session and for a subscriber of the key.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub timeout_s: f64,
}

pub fn main(args: AbortArgs) -> i32 {
    super::init_tracing();
    match super::block_on(run(args)) {
        Ok(()) => 0,
        Err(f) => f.exit_code("shoal abort"),
    }
}

/// Whether `id` can be one chunk of a key expression (`shoal/<id>/abort`): the mission
/// ids are letters, digits, '_' and '-'.
fn valid_id(id: &str) -> bool {
    !id.is_empty()
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

async fn run(args: AbortArgs) -> Result<(), Failure> {
    if !valid_id(&args.vehicle) {
        return Err(Failure::BadInput(format!(
            "--vehicle: \"{}\": a vehicle id is letters, digits, '_' or '-'",
            args.vehicle
        )));
    }
    if !args.timeout_s.is_finite() || args.timeout_s <= 0.0 {
        return Err(Failure::BadInput(format!(
            "--timeout-s: must be a positive number of seconds, found {}",
            args.timeout_s
        )));
    }
    let mut cfg = zenoh_config(args.zenoh.as_deref(), args.connect.as_deref()).map_err(|e| {
        Failure::BadInput(match &args.connect {
            Some(c) => format!(
                "--connect: \"{c}\": not a Zenoh endpoint (such as tcp/127.0.0.1:7447): {e:#}"
            ),
            None => format!("--zenoh: {e:#}"),
        })
    })?;
    if args.zenoh.is_none() {
        // A client that gives up on its endpoint within the timeout.
        let ms = (args.timeout_s * 1e3).round() as u64;
        super::set(&mut cfg, "connect/timeout_ms", &ms.to_string())
            .map_err(|e| Failure::BadInput(format!("{e:#}")))?;
    }
    let key = topics::abort(&args.vehicle);
    let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(args.timeout_s);
    let session = tokio::time::timeout_at(deadline, zenoh::open(cfg))
        .await
        .map_err(|_| anyhow!("no Zenoh session within {} s", args.timeout_s))?
        .map_err(|e| anyhow!("opening the Zenoh session: {e}"))?;
    let publisher = session
        .declare_publisher(key.clone())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .await
        .map_err(|e| anyhow!("declaring a publisher on {key}: {e}"))?;
    // Only a put that some subscriber (the vehicle's gateway, its agent) will get is an
    // abort sent: wait until one is reachable.
    loop {
        let matching = publisher
            .matching_status()
            .await
            .map_err(|e| anyhow!("{key}: {e}"))?
            .matching();
        if matching {
            break;
        }
        if tokio::time::Instant::now() >= deadline {
            let _ = session.close().await;
            return Err(Failure::Other(anyhow!(
                "nobody subscribes to {key} within {} s: is the vehicle's gateway running, \
                 and may this identity put the key?",
                args.timeout_s
            )));
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let payload = serde_json::to_string(&AbortRequestMsg {
        t_s: None,
        reason: Some(args.reason.clone()),
    })
    .expect("payload serialises");
    publisher
        .put(payload)
        .await
        .map_err(|e| anyhow!("putting {key}: {e}"))?;
    // Closing flushes what is queued before the session goes.
    let _ = publisher.undeclare().await;
    let _ = session.close().await;
    println!("shoal abort: put {key}");
    Ok(())
}
