//! Medium access: which control ticks each vehicle may transmit at, on the shared
//! mission clock. `tdma` gives every vehicle a fixed slot in each period; `poll` is the
//! paper's scheme, where each follower asks its leader in its own slot and the leader
//! answers at once. An `ideal` channel has no medium: every vehicle sends every tick.

use shoal_core::mission::{ChannelKind, MacKind, Mission, Role};

/// A transmission the medium access allows now.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Due {
    /// Broadcast this vehicle's state. `slot` is the period index (the loss key).
    State { slot: u64 },
    /// Ask `target` (this follower's leader) for its state.
    Request { target: u16, slot: u64 },
}

#[derive(Debug, Clone, PartialEq)]
pub struct Mac {
    ideal: bool,
    period_ticks: u64,
    /// Per vehicle: its slot's offset in ticks within each period, if it has a slot.
    offsets: Vec<Option<u64>>,
    /// Per vehicle: the leader a follower polls (poll only).
    poll_target: Vec<Option<u16>>,
}

impl Mac {
    pub fn new(m: &Mission) -> Self {
        let n = m.vehicles.len();
        let period = m.channel.period_s;
        let to_ticks = |s: f64| (s / m.sim.control_period_s + 1e-9).floor() as u64;
        let mut offsets = vec![None; n];
        let mut poll_target = vec![None; n];
        match m.mac.kind {
            MacKind::Tdma => {
                for (i, v) in m.vehicles.iter().enumerate() {
                    let off = v.slot_offset_s.unwrap_or(i as f64 * period / n as f64);
                    offsets[i] = Some(to_ticks(off));
                }
            }
            MacKind::Poll => {
                let followers: Vec<usize> = (0..n).filter(|&i| !m.is_leader(i)).collect();
                for (j, &i) in followers.iter().enumerate() {
                    let v = &m.vehicles[i];
                    let off = v
                        .slot_offset_s
                        .unwrap_or(j as f64 * period / followers.len() as f64);
                    offsets[i] = Some(to_ticks(off));
                    if let Role::Follower(f) = &v.role {
                        poll_target[i] = Some(f.leader_index as u16);
                    }
                }
            }
        }
        Self {
            ideal: m.channel.kind == ChannelKind::Ideal,
            period_ticks: m.period_ticks(),
            offsets,
            poll_target,
        }
    }

    /// The period index of a tick: the loss key of a poll answer sent at it.
    pub fn slot_of(&self, tick: u64) -> u64 {
        if self.ideal {
            tick
        } else {
            tick / self.period_ticks
        }
    }

    /// Vehicle `i`'s slot offset in ticks, if it has one.
    pub fn offset_ticks(&self, i: usize) -> Option<u64> {
        self.offsets[i]
    }

    /// What vehicle `i` may start transmitting at control tick `tick` by its schedule
    /// (a poll answer is not scheduled: the node sends it when asked).
    pub fn due(&self, i: usize, tick: u64) -> Option<Due> {
        if self.ideal {
            return Some(Due::State { slot: tick });
        }
        let off = self.offsets[i]?;
        if tick < off || !(tick - off).is_multiple_of(self.period_ticks) {
            return None;
        }
        let slot = (tick - off) / self.period_ticks;
        Some(match self.poll_target[i] {
            Some(target) => Due::Request { target, slot },
            None => Due::State { slot },
        })
    }
}

/// Problems with a mission's slot plan that do not stop it from running (a plan with
/// overlapping slots is how one studies collisions): one line each.
pub fn slot_warnings(m: &Mission, state_bytes: usize, request_bytes: usize) -> Vec<String> {
    if m.channel.kind == ChannelKind::Ideal {
        return Vec::new();
    }
    let mac = Mac::new(m);
    let cp = m.sim.control_period_s;
    let period = mac.period_ticks as f64 * cp;
    let prop = m.channel.range_m / m.channel.sound_speed_mps + m.channel.modem_delay_s;
    // A slot must hold its exchange out to full range, plus the guard.
    let air_state = m.channel.airtime_s(state_bytes);
    let need = match m.mac.kind {
        MacKind::Tdma => air_state + prop,
        // Request out, one tick to turn round, answer back.
        MacKind::Poll => m.channel.airtime_s(request_bytes) + prop + cp + air_state + prop,
    } + m.mac.guard_s;
    let mut slots: Vec<(f64, &str)> = (0..m.vehicles.len())
        .filter_map(|i| mac.offsets[i].map(|o| (o as f64 * cp, m.vehicles[i].id.as_str())))
        .collect();
    slots.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut out = Vec::new();
    for (k, &(t, id)) in slots.iter().enumerate() {
        let (next_t, next_id) = slots
            .get(k + 1)
            .copied()
            .unwrap_or((slots[0].0 + period, slots[0].1));
        if slots.len() > 1 && next_t - t < need - 1e-9 {
            out.push(format!(
                "{} slot of {id} at {t:.2} s leaves {:.2} s before {next_id}'s at {:.2} s; \
                 its exchange needs {need:.2} s out to range_m with guard_s: frames may collide",
                m.mac.kind.name(),
                next_t - t,
                next_t % period
            ));
        }
    }
    if slots.len() == 1 && period < need {
        out.push(format!(
            "channel.period_s {period:.2} s is shorter than one exchange ({need:.2} s)"
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mission(extra: &str, n_followers: usize) -> Mission {
        let mut s = format!(
            "name = \"t\"\nduration_s = 100.0\n{extra}\n[[vehicle]]\nid = \"auv1\"\nrole = \"leader\"\n\
             start = {{ e = 0.0, n = 0.0, heading_deg = 0.0 }}\nspeed_mps = 1.0\nwaypoints = [[0.0, 100.0]]\n"
        );
        for k in 0..n_followers {
            s.push_str(&format!(
                "[[vehicle]]\nid = \"f{k}\"\nrole = \"follower\"\nleader = \"auv1\"\n\
                 start = {{ e = 0.0, n = 0.0, heading_deg = 0.0 }}\noffset = {{ x = 0.0, y = 0.0 }}\n"
            ));
        }
        Mission::parse(&s).unwrap()
    }

    #[test]
    fn tdma_default_slots_spread_vehicles_over_the_period() {
        let m = mission("", 2);
        let mac = Mac::new(&m);
        // 20 s period, 3 vehicles: offsets 0, 6.6, 13.3 s -> ticks 0, 66, 133.
        assert_eq!(
            (0..3).map(|i| mac.offset_ticks(i)).collect::<Vec<_>>(),
            vec![Some(0), Some(66), Some(133)]
        );
        assert_eq!(mac.due(1, 66), Some(Due::State { slot: 0 }));
        assert_eq!(mac.due(1, 266), Some(Due::State { slot: 1 }));
        assert_eq!(mac.due(1, 65), None);
        assert_eq!(mac.due(0, 200), Some(Due::State { slot: 1 }));
        assert!(slot_warnings(&m, 23, 14).is_empty());
    }

    #[test]
    fn poll_gives_followers_the_slots_and_leaders_none() {
        let m = mission("[mac]\nkind = \"poll\"", 2);
        let mac = Mac::new(&m);
        assert_eq!(mac.offset_ticks(0), None);
        assert_eq!(mac.due(1, 0), Some(Due::Request { target: 0, slot: 0 }));
        assert_eq!(mac.due(2, 100), Some(Due::Request { target: 0, slot: 0 }));
        assert_eq!(mac.due(0, 0), None);
        assert!(slot_warnings(&m, 23, 14).is_empty());
    }

    #[test]
    fn overlapping_slots_are_warned_about_not_refused() {
        let text = "name = \"t\"\nduration_s = 100.0\n[[vehicle]]\nid = \"a\"\nrole = \"leader\"\n\
            start = { e = 0.0, n = 0.0, heading_deg = 0.0 }\nspeed_mps = 1.0\nwaypoints = [[0.0, 100.0]]\nslot_offset_s = 0.0\n\
            [[vehicle]]\nid = \"b\"\nrole = \"follower\"\nleader = \"a\"\nslot_offset_s = 0.5\n\
            start = { e = 0.0, n = 0.0, heading_deg = 0.0 }\noffset = { x = 0.0, y = 0.0 }\n";
        let m = Mission::parse(text).unwrap();
        let w = slot_warnings(&m, 23, 14);
        assert_eq!(w.len(), 1, "{w:?}");
        assert!(
            w[0].contains("slot of a at 0.00 s leaves 0.50 s before b's"),
            "{w:?}"
        );
    }

    #[test]
    fn ideal_sends_every_tick() {
        let m = mission("[channel]\nkind = \"ideal\"", 1);
        let mac = Mac::new(&m);
        assert_eq!(mac.due(1, 7), Some(Due::State { slot: 7 }));
    }
}
