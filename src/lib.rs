//! The shoal shells: the `shoal` command line (sim, bench), the lockstep simulator that
//! composes the agent and channel-sim cores, and the run-folder writer.

pub mod cli;
pub mod output;
pub mod plots;
pub mod sim;
