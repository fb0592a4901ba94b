//! The receiving side of the link: integrity (through the codec) and replay protection
//! keyed to mission time, with every drop counted by reason.

use std::collections::BTreeMap;

use shoal_core::mission::Mission;
use shoal_core::record::DropReason;

use crate::codec::{Codec, DecodeError, Message};

#[derive(Debug, Clone)]
pub struct Receiver {
    codec: Codec,
    /// How many vehicles the mission has: an authenticated frame from any other id is
    /// dropped (`unknown-source`), never looked up.
    vehicles: usize,
    /// The receiving vehicle: its own id on a frame heard is a reflection or a forgery.
    me: Option<u16>,
    max_age_s: f64,
    clock_skew_s: f64,
    /// Last accepted time of fix of a state, and time sent of a request and of an
    /// abort, per source.
    last_state: Vec<Option<f64>>,
    last_request: Vec<Option<f64>>,
    last_abort: Vec<Option<f64>>,
    pub accepted: u64,
    pub drops: BTreeMap<DropReason, u64>,
}

impl Receiver {
    pub fn new(mission: &Mission, codec: Codec) -> Self {
        let n = shoal_core::mission::MAX_VEHICLES;
        Self {
            codec,
            vehicles: mission.vehicles.len(),
            me: None,
            max_age_s: mission.link.max_age_s,
            clock_skew_s: mission.link.clock_skew_s,
            last_state: vec![None; n],
            last_request: vec![None; n],
            last_abort: vec![None; n],
            accepted: 0,
            drops: BTreeMap::new(),
        }
    }

    /// The receiver of vehicle `me`, which drops frames claiming to come from itself.
    pub fn for_vehicle(mut self, me: u16) -> Self {
        self.me = Some(me);
        self
    }

    /// Counts a drop decided outside the frame checks (the node's `future` drops), so
    /// every drop of this receiver is in one table.
    pub fn count(&mut self, reason: DropReason) {
        *self.drops.entry(reason).or_default() += 1;
    }

    /// Accepts or drops the bytes of one frame received at mission time `now`.
    ///
    /// A frame is dropped, counted and never returned if its length or CRC is wrong, its
    /// tag fails, its source is not another vehicle of the mission (nor an abort's origin
    /// a vehicle of it), or its time (of fix for a state, of sending for a request or an
    /// abort: each kind has its own table) is not newer
    /// than the last accepted from that source, lies more than `clock_skew_s` in the
    /// future, or is older than `max_age_s`. The last-accepted table lives in memory only:
    /// a restarted gateway accepts the next fresh frame (the age bound still stops old
    /// replays).
    pub fn accept(&mut self, now: f64, bytes: &[u8]) -> Result<Message, DropReason> {
        self.judge(now, bytes).0
    }

    /// [`Receiver::accept`], and for a frame whose tag held from another vehicle of the
    /// mission, its source and how its time looked: what the clock watch counts.
    pub fn judge(
        &mut self,
        now: f64,
        bytes: &[u8],
    ) -> (Result<Message, DropReason>, Option<(u16, Timing)>) {
        let (r, timing) = match self.check(now, bytes) {
            Ok((m, src)) => (Ok(m), Some((src, Timing::Fine))),
            Err((reason, timing)) => (Err(reason), timing),
        };
        match r {
            Ok(_) => self.accepted += 1,
            Err(reason) => *self.drops.entry(reason).or_default() += 1,
        }
        (r, timing)
    }

    #[allow(clippy::type_complexity)]
    fn check(
        &mut self,
        now: f64,
        bytes: &[u8],
    ) -> Result<(Message, u16), (DropReason, Option<(u16, Timing)>)> {
        let msg = self.codec.decode(bytes).map_err(|e| {
            let r = match e {
                DecodeError::Crc => DropReason::Crc,
                DecodeError::Auth => DropReason::Auth,
                DecodeError::Length | DecodeError::Field => DropReason::Malformed,
            };
            (r, None)
        })?;
        let (src, t, table) = match &msg {
            Message::State(s) => (s.src, s.t_fix_s, &mut self.last_state),
            Message::Request { src, t_send_s, .. } => (*src, *t_send_s, &mut self.last_request),
            Message::Abort { src, t_send_s, .. } => (*src, *t_send_s, &mut self.last_abort),
        };
        // After the tag (a forged source is an `auth` drop) and before the replay table,
        // so a frame from nobody never claims a slot in it.
        if src as usize >= self.vehicles || Some(src) == self.me {
            return Err((DropReason::UnknownSource, None));
        }
        if let Message::Abort { origin, .. } = msg {
            if origin as usize >= self.vehicles {
                return Err((DropReason::UnknownSource, None));
            }
        }
        let last = &mut table[src as usize];
        // Quantised times: "newer" means at least one codec tick later.
        let stale = last.is_some_and(|l| t <= l + 1e-9);
        let future = t > now + self.clock_skew_s;
        let old = now - t > self.max_age_s;
        if stale || future || old {
            // A frame not newer than one already taken is a duplicate or a replay, whatever
            // its age: only a new frame outside the window says something of the clocks.
            let timing = if future {
                Timing::Ahead(t - now)
            } else if old && !stale {
                Timing::Old(t - now)
            } else {
                Timing::Fine
            };
            return Err((DropReason::Replay, Some((src, timing))));
        }
        *last = Some(t);
        Ok((msg, src))
    }
}

/// How an authenticated frame's time looked to its receiver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Timing {
    /// Within the window, or a duplicate of a frame already taken.
    Fine,
    /// Stamped this many seconds ahead of the receiver's clock, beyond `clock_skew_s`.
    Ahead(f64),
    /// Stamped this many seconds behind (negative), older than `max_age_s`.
    Old(f64),
}
