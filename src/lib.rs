//! The shoal shells: the `shoal` command line (sim, bench, up, and the runtime
//! processes), the Zenoh runtime, the lockstep simulator that
//! composes the agent, gateway and channel-sim cores, the mission and key loader, and
//! the run-folder writer.

pub mod bench;
pub mod bus;
pub mod cli;
pub mod error;
pub mod link;
pub mod output;
pub mod plots;
pub mod runtime;
pub mod sim;
