//! `bridge`: a thin wrapper over `shoal bridge` (see `shoal::bridge`).

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "bridge",
    version,
    about = "Bridge a vehicle's own autopilot to shoal's bus: `bridge moos` for a MOOSDB (MOOS-IvP), `bridge mavlink` for an ArduPilot autopilot (ArduSub, ArduRover)."
)]
struct Cli {
    #[command(subcommand)]
    command: shoal::bridge::BridgeCommand,
}

fn main() {
    std::process::exit(shoal::bridge::main(Cli::parse().command));
}
