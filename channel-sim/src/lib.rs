//! shoal-channel-sim: the simulated world. Vehicle dynamics with their autopilot (the
//! frontseat) and the acoustic channel between the modems. Pure: time is passed in,
//! nothing here does I/O.

pub mod channel;
pub mod modem;
pub mod navigation;
pub mod timing;
pub mod vehicle;
pub mod world;

pub use channel::{Channel, Delivery, Frame};
pub use navigation::Navigation;
pub use vehicle::Vehicle;
pub use world::World;
