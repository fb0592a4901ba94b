//! The broadcast schedule: which control ticks a vehicle transmits at, and the slot
//! index of each transmission (the loss key). Once per period for every vehicle; the
//! link layer's medium access replaces it with staggered slots.

use shoal_core::mission::{ChannelKind, Mission};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Schedule {
    period_ticks: u64,
}

impl Schedule {
    /// Once per `channel.period_s` (rounded down to whole control ticks), or every
    /// control tick on an ideal channel.
    pub fn new(mission: &Mission) -> Self {
        let period_ticks = match mission.channel.kind {
            ChannelKind::Ideal => 1,
            ChannelKind::Acoustic => mission.period_ticks(),
        };
        Self { period_ticks }
    }

    /// The slot index if vehicle `_vehicle` transmits at control tick `tick`.
    pub fn slot_at(&self, _vehicle: usize, tick: u64) -> Option<u64> {
        tick.is_multiple_of(self.period_ticks)
            .then_some(tick / self.period_ticks)
    }
}
