//! The step contract between the processes of a run: the phases of one control tick,
//! in their one fixed order, and the per-tick message that carries a step's list
//! outputs. `shoal sim` carries these messages over an in-memory bus and the runtime
//! over Zenoh; both convert through the same payload types of [`crate::topics`], so a
//! float cannot differ between them.
//!
//! One control tick `k` (mission time `t = k * control_period_s`):
//!
//! | phase | who | in | out |
//! | --- | --- | --- | --- |
//! | 1 nav | world | the vehicles' dynamics | each vehicle's `nav` at `t` |
//! | 2 broadcast | agent | `nav` | the state it would broadcast now (`state`) |
//! | 3 transmit | gateway | the agent's state, the tick | frames onto the water (`acoustic/tx`) |
//! | 4 deliver | world | frames transmitted at `t` | frames whose reception ended by `t` (`acoustic/rx`), channel events |
//! | 5 accept | gateway | frames heard | accepted states (`received`), its link events |
//! | 6 step | agent | `nav`, accepted states | `setpoint`, `formation` |
//! | 7 set | world | every setpoint of tick `k` | the dynamics advanced to tick `k + 1` |
//!
//! Phase 2 comes before 6 so a broadcast's time of fix is its tick (the state a
//! follower that leads sends is the reference it steered by at the tick before); phase
//! 4 delivers at the same tick what an ideal channel carries in zero time, so on an
//! ideal channel a follower steps with its leader's state of the same tick.

use serde::{Deserialize, Serialize};

use crate::fixed::round;
use crate::mission::{ChannelConfig, ChannelKind};

/// How long a frame of `bytes` bytes keeps its modem busy: its airtime on the acoustic
/// channel, nothing on an ideal one (which has no medium). The gateway (half-duplex
/// busy time) and the channel (reception windows) both ask here.
pub fn airtime_s(channel: &ChannelConfig, bytes: usize) -> f64 {
    match channel.kind {
        ChannelKind::Ideal => 0.0,
        ChannelKind::Acoustic => channel.airtime_s(bytes),
    }
}

/// The list output of one step at one tick (frames, accepted states, link events).
/// Under `--lockstep` it is sent every tick, empty or not, so that its receiver knows
/// the tick is complete; in real time it is sent only when it has items.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Batch<T> {
    pub tick: u64,
    pub items: Vec<T>,
}

impl<T> Batch<T> {
    pub fn new(tick: u64, items: Vec<T>) -> Self {
        Batch { tick, items }
    }
}

/// The control tick of mission time `t_s` (every message on the bus is stamped with the
/// time of its tick, so this recovers the tick exactly).
pub fn tick_of(t_s: f64, control_period_s: f64) -> u64 {
    round(t_s / control_period_s).max(0.0) as u64
}

/// What `shoal up --lockstep`'s recorder says on `topics::RECORDED`: it has every sample
/// up to tick `tick`. The world runs at most two ticks ahead of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct RecordedMsg {
    pub tick: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tick_of_a_tick_time_is_exact_over_a_long_mission() {
        let cp = 0.1;
        for k in [0u64, 1, 7, 4199, 1_669_999] {
            let t = k as f64 * cp;
            assert_eq!(tick_of(t, cp), k);
            // As a message carries it: rounded to the millisecond.
            assert_eq!(tick_of((t * 1e3).round() / 1e3, cp), k);
        }
    }

    #[test]
    fn a_batch_round_trips_through_json() {
        let b = Batch::new(42, vec![1.5f64, -0.1, 1e-300]);
        let s = serde_json::to_string(&b).unwrap();
        assert_eq!(serde_json::from_str::<Batch<f64>>(&s).unwrap(), b);
    }
}
