//! The autopilot bridges' pure codecs, beside the gateway's: bytes in, values out, no
//! sockets and no clocks (time is passed in). The shells that drive them (`shoal bridge
//! moos`) own the sockets.
//!
//! - [`moos`]: MOOS v10's wire format (a MOOSDB's clients talk it over TCP): messages,
//!   the packets that carry them, the asynchronous handshake and its welcome, timing
//!   messages, and MOOS time against mission time.
//! - [`moos_bridge`]: the MOOS bridge's decisions: `nav` from a MOOSDB's mail, the
//!   `DESIRED_*` it posts for a setpoint, another helm spotted, a `.moos` file checked.

pub mod moos;
pub mod moos_bridge;
