//! The shoal shells: the `shoal` command line (sim, bench, up, fleet, and the runtime
//! processes), the fleet generator, the Zenoh runtime, the lockstep simulator that
//! composes the agent, gateway and channel-sim cores, the mission and key loader, and
//! the run-folder writer and its MCAP record.

pub mod bench;
pub mod bridge;
pub mod bus;
pub mod cli;
pub mod error;
pub mod fleet;
pub mod link;
pub mod mcap_log;
pub mod output;
pub mod plots;
pub mod runtime;
pub mod set;
pub mod sim;
pub mod sweep;
