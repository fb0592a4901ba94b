//! The integration tests, one crate: each module runs the real `shoal` binary (and the
//! others it spawns) from outside. One crate links once, where a file per test crate
//! linked shoal and Zenoh a dozen times. Tests that start a whole system take
//! `common::exclusive`, so they run one at a time on two cores; the rest take
//! `common::shared` and run beside each other, never beside a whole system.

mod common;

mod beyond_paper;
mod bridge;
mod check;
mod depth;
mod fleet;
mod lake_configs;
mod lockstep;
mod mcap;
mod navigation;
mod netns;
mod ranging;
mod runtime;
mod safety;
mod serial;
mod sim_cli;
mod sweep;
mod view;
