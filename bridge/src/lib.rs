//! The autopilot bridges' pure codecs, beside the gateway's: bytes in, values out, no
//! sockets and no clocks (time is passed in). The shells that drive them (`shoal bridge
//! moos`) own the sockets.
//!
//! - [`moos`]: MOOS v10's wire format (a MOOSDB's clients talk it over TCP): messages,
//!   the packets that carry them, the asynchronous handshake and its welcome, timing
//!   messages, and MOOS time against mission time.

pub mod moos;
