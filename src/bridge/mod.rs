//! `shoal bridge`: the shells between shoal's bus and a vehicle's own autopilot. Each
//! owns its socket and its timers; every decision (what `nav` says, what to post for a
//! setpoint, when a setpoint has expired) is `shoal_bridge`'s, pure.
//!
//! - `shoal bridge moos` ([`moos`]): a MOOS v10 client of the vehicle's MOOSDB, in
//!   place of (or beside) the vehicle's helm.

pub mod moos;

use clap::Subcommand;

/// The bridges.
#[derive(Subcommand, Debug, Clone)]
pub enum BridgeCommand {
    /// Bridge a vehicle's MOOSDB (MOOS-IvP: uSimMarine or a frontseat interface, and
    /// pMarinePID) to shoal's bus: NAV_* in as `nav`, setpoints out as DESIRED_*.
    Moos(moos::MoosArgs),
}

/// Runs a bridge; returns the exit status.
pub fn main(c: BridgeCommand) -> i32 {
    match c {
        BridgeCommand::Moos(a) => moos::main(a),
    }
}
