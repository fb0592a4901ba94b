//! shoal-core: the mission file (schema, defaults, validation), geometry and angle
//! conventions, vehicle states and messages, waypoint tracking, and the run record
//! (metrics, trace and summary) shared by `shoal sim` and the multi-process runtime.

pub mod analysis;
pub mod bus;
pub mod fixed;
pub mod geodesy;
pub mod geometry;
pub mod mission;
pub mod path;
pub mod record;
pub mod recorder;
pub mod seed;
pub mod state;
pub mod time;
mod toml_read;
pub mod topics;
pub mod waypoint;
pub mod wire;

pub use geometry::Point;
pub use mission::{Mission, MissionError};
pub use toml_read::{FieldError, Location};
