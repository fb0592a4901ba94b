//! `gateway`: a thin wrapper over `shoal gateway` (see `shoal::runtime::gateway`).

use clap::Parser;

#[derive(Parser)]
#[command(name = "gateway", version, about = shoal::runtime::gateway::ABOUT)]
struct Cli {
    #[command(flatten)]
    args: shoal::runtime::gateway::GatewayArgs,
}

fn main() {
    std::process::exit(shoal::runtime::gateway::main(Cli::parse().args));
}
