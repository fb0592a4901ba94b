//! `channel-sim`: a thin wrapper over `shoal channel-sim` (see `shoal::runtime::channel_sim`).

use clap::Parser;

#[derive(Parser)]
#[command(name = "channel-sim", version, about = shoal::runtime::channel_sim::ABOUT)]
struct Cli {
    #[command(flatten)]
    args: shoal::runtime::channel_sim::ChannelSimArgs,
}

fn main() {
    std::process::exit(shoal::runtime::channel_sim::main(Cli::parse().args));
}
