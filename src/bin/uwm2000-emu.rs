//! `uwm2000-emu`: a thin wrapper over `shoal uwm2000-emu` (see `shoal::runtime::emu`).

use clap::Parser;

#[derive(Parser)]
#[command(name = "uwm2000-emu", version, about = shoal::runtime::emu::ABOUT)]
struct Cli {
    #[command(flatten)]
    args: shoal::runtime::emu::EmuArgs,
}

fn main() {
    std::process::exit(shoal::runtime::emu::main(Cli::parse().args));
}
