//! `shoal bridge`: the shells between shoal's bus and a vehicle's own autopilot. Each
//! owns its socket and its timers; every decision (what `nav` says, what to post for a
//! setpoint, when a setpoint has expired) is `shoal_bridge`'s, pure.
//!
//! - `shoal bridge moos` ([`moos`]): a MOOS v10 client of the vehicle's MOOSDB, in
//!   place of (or beside) the vehicle's helm.
//! - `shoal bridge mavlink` ([`mavlink`]): a MAVLink companion of the vehicle's
//!   ArduPilot autopilot (ArduSub, ArduRover), over UDP or TCP.

pub mod mavlink;
pub mod moos;

use clap::Subcommand;

/// The bridges.
#[derive(Subcommand, Debug, Clone)]
pub enum BridgeCommand {
    /// Bridge a vehicle's MOOSDB (MOOS-IvP: uSimMarine or a frontseat interface, and
    /// pMarinePID) to shoal's bus: NAV_* in as `nav`, setpoints out as DESIRED_*.
    #[command(long_about = moos::ABOUT)]
    Moos(moos::MoosArgs),
    /// Bridge a vehicle's MAVLink autopilot (ArduSub on a BlueROV2, ArduRover on a
    /// boat) to shoal's bus: position, attitude and speed in as `nav`, setpoints out as
    /// attitude and thrust (alt-hold) or velocity (guided) targets.
    #[command(long_about = mavlink::ABOUT)]
    Mavlink(mavlink::MavlinkArgs),
}

/// Runs a bridge; returns the exit status.
pub fn main(c: BridgeCommand) -> i32 {
    match c {
        BridgeCommand::Moos(a) => moos::main(a),
        BridgeCommand::Mavlink(a) => mavlink::main(a),
    }
}
