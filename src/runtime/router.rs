//! `shoal router`: a standalone Zenoh router (no zenohd to install) for multi-host
//! runs. On a vehicle host it is the local bus that the agent and gateway connect to,
//! and its access control keeps the vehicle-local keys off the IP link; on the shore
//! station it joins the vehicles' routers for telemetry.

use std::path::PathBuf;

use anyhow::anyhow;
use clap::Args;

use super::{stop_signal, zenoh_config, Failure};

/// What `--help` says this process is.
pub const ABOUT: &str = "A standalone Zenoh router for multi-host runs, configured by a Zenoh JSON5 file (endpoints, id, access control). Multicast scouting is turned off. Runs until SIGINT or SIGTERM.";

#[derive(Args, Debug, Clone)]
pub struct RouterArgs {
    /// The Zenoh JSON5 config (see configs/lake-trial/).
    #[arg(long, value_name = "CONFIG")]
    pub zenoh: PathBuf,
    /// Print what this process publishes and subscribes to, and exit.
    #[arg(long)]
    pub interface: bool,
}

pub fn main(args: RouterArgs) -> i32 {
    super::init_tracing();
    if args.interface {
        println!("router\npublishes: nothing of its own\nsubscribes: nothing of its own\nroutes: every key its access control allows");
        return 0;
    }
    let r = super::block_on(async {
        let cfg = zenoh_config(Some(&args.zenoh), None)
            .map_err(|e| Failure::BadInput(format!("{e:#}")))?;
        let session = zenoh::open(cfg)
            .await
            .map_err(|e| anyhow!("starting the router from {}: {e}", args.zenoh.display()))?;
        println!(
            "shoal router {}: running (config {})",
            session.zid(),
            args.zenoh.display()
        );
        let sig = stop_signal(false).await;
        let _ = session.close().await;
        Err::<(), _>(Failure::Signal(sig))
    });
    match r {
        Ok(()) => 0,
        Err(Failure::Signal(2 | 15)) => 0,
        Err(f) => f.exit_code("router"),
    }
}
