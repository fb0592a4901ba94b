//! shoal-agent: the backseat driver. Guidance laws, leader predictors and the [`Agent`]
//! state machine: navigation and received states in, setpoints and a broadcast state
//! out, with time passed in. No I/O, no async runtime, nothing of the simulated world.

pub mod agent;
pub mod estimator;
#[cfg(test)]
mod fixtures;
pub mod fusion;
pub mod guidance;
pub mod predictor;
pub mod progress;
pub mod separation;

pub use agent::{Agent, FormationView, FusedRange, HeardRange, Output};
pub use progress::{Progress, ProgressKeeper, RoleProgress, RunStamp, StartKind, Started};
