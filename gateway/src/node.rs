//! One vehicle's gateway, pure: medium access, the send queue, the codec and the
//! receiver, with the modem's half-duplex busy time. `shoal sim` runs one per vehicle in
//! its loop; the `gateway` process will run the same node between Zenoh and its link.

use std::collections::VecDeque;

use shoal_core::mission::{ChannelKind, Mission};
use shoal_core::record::DropReason;
use shoal_core::state::SharedState;

use crate::codec::{Codec, Message};
use crate::mac::{Due, Mac};
use crate::queue::SendQueue;
use crate::receiver::Receiver;

/// A frame accepted from the water.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Inbound {
    /// A vehicle's state, for the agent (it keeps the states of its own leader).
    State(SharedState),
    /// A poll request; `for_me` if this vehicle is the leader asked.
    Request { src: u16, for_me: bool },
}

#[derive(Debug, Clone)]
pub struct GatewayNode {
    me: u16,
    mac: Mac,
    codec: Codec,
    receiver: Receiver,
    pub queue: SendQueue,
    max_age_s: f64,
    /// Transmissions allowed but not yet made (the modem was busy).
    pending: VecDeque<Due>,
    /// The modem is transmitting until then (half-duplex: one frame at a time).
    busy_until: f64,
    request_seq: u32,
    state_airtime_s: f64,
    request_airtime_s: f64,
}

impl GatewayNode {
    pub fn new(mission: &Mission, me: usize, codec: Codec) -> Self {
        // An ideal channel has no medium: frames take no time on it.
        let air = |bytes| match mission.channel.kind {
            ChannelKind::Ideal => 0.0,
            ChannelKind::Acoustic => mission.channel.airtime_s(bytes),
        };
        let state_airtime_s = air(codec.state_len());
        let request_airtime_s = air(codec.request_len());
        Self {
            me: me as u16,
            mac: Mac::new(mission),
            receiver: Receiver::new(mission, codec.clone()),
            codec,
            queue: SendQueue::default(),
            max_age_s: mission.link.max_age_s,
            pending: VecDeque::new(),
            busy_until: f64::NEG_INFINITY,
            request_seq: 0,
            state_airtime_s,
            request_airtime_s,
        }
    }

    pub fn receiver(&self) -> &Receiver {
        &self.receiver
    }

    /// What this vehicle transmits at control tick `tick` (time `now`), if anything: its
    /// scheduled slot or a poll answer it owes, once its modem is free. A poll answer
    /// goes before the vehicle's own request.
    pub fn due(&mut self, tick: u64, now: f64) -> Option<Due> {
        if let Some(d) = self.mac.due(self.me as usize, tick) {
            self.pending.push_back(d);
        }
        if now + 1e-9 < self.busy_until {
            return None;
        }
        let d = self.pending.pop_front()?;
        self.busy_until = now
            + match d {
                Due::State { .. } => self.state_airtime_s,
                Due::Request { .. } => self.request_airtime_s,
            };
        Some(d)
    }

    /// What [`GatewayNode::due`] would start at `tick` by the schedule or a pending poll
    /// answer, without taking it (the modem may still be busy then).
    pub fn peek_due(&self, tick: u64) -> Option<Due> {
        self.pending
            .front()
            .copied()
            .or_else(|| self.mac.due(self.me as usize, tick))
    }

    /// The state frame to send now: the newest queued state, if it is not stale.
    pub fn state_frame(&mut self, now: f64) -> Option<(SharedState, Vec<u8>)> {
        let s = self.queue.take(now, self.max_age_s)?;
        Some((s, self.codec.encode_state(&s)))
    }

    /// A poll request to `target`, stamped `now`.
    pub fn request_frame(&mut self, target: u16, now: f64) -> (u32, Vec<u8>) {
        self.request_seq = self.request_seq.wrapping_add(1);
        let b = self
            .codec
            .encode_request(self.me, target, self.request_seq, now);
        (self.request_seq, b)
    }

    /// Takes the bytes of a frame received at `now`. A request for this vehicle queues
    /// its answer (a state frame, slot = the current period).
    pub fn on_frame(&mut self, tick: u64, now: f64, bytes: &[u8]) -> Result<Inbound, DropReason> {
        match self.receiver.accept(now, bytes)? {
            Message::State(s) => Ok(Inbound::State(s)),
            Message::Request { src, target, .. } => {
                let for_me = target == self.me;
                if for_me {
                    let slot = self.mac.slot_of(tick);
                    self.pending.push_front(Due::State { slot });
                }
                Ok(Inbound::Request { src, for_me })
            }
        }
    }
}
