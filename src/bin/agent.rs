//! `agent`: a thin wrapper over `shoal agent` (see `shoal::runtime::agent`).

use clap::Parser;

#[derive(Parser)]
#[command(name = "agent", version, about = shoal::runtime::agent::ABOUT)]
struct Cli {
    #[command(flatten)]
    args: shoal::runtime::agent::AgentArgs,
}

fn main() {
    std::process::exit(shoal::runtime::agent::main(Cli::parse().args));
}
