//! shoal-gateway: the acoustic link layer, pure. The bit-packed authenticated frame
//! codec, keys, replay protection, medium access (poll, TDMA), the newest-only send
//! queue, and [`GatewayNode`], which composes them for one vehicle and carries the
//! mission abort. `shoal sim` and the
//! multi-process gateway drive the same node.

pub mod clock;
pub mod codec;
pub mod framer;
pub mod key;
pub mod mac;
pub mod node;
pub mod queue;
pub mod ranging;
pub mod receiver;

pub use codec::{Codec, DecodeError, Message};
pub use key::{check_modem_key, FleetKey, KeyError, LinkKey, ModemKeyError};
pub use mac::{Due, Mac};
pub use node::{AbortNotice, GatewayNode, Heard, HeardOutput, SerialHealth, TxFrame};
pub use queue::SendQueue;
pub use ranging::{Range, Ranger};
pub use receiver::Receiver;
