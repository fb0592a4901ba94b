//! The acoustic channel: it carries opaque byte frames from a sender to every other
//! modem, each directed link losing or delivering on its own. Delivery delay is
//! distance / sound speed + the modem delay; nothing is received beyond range; frames
//! sent inside an outage are lost; the rest are lost in Gilbert-Elliott bursts drawn
//! from a seeded stream per directed link, keyed by slot index. The `ideal` kind
//! delivers everything at once.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use shoal_core::mission::{ChannelConfig, ChannelKind, Mission};
use shoal_core::record::{DropReason, LinkEvent, LinkEventKind};
use shoal_core::seed::link_stream;
use shoal_core::Point;

/// A frame on the water.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub src: u16,
    pub seq: u32,
    pub t_send_s: f64,
    /// The sender's slot index: with the link, the key of the loss draw.
    pub slot: u64,
    pub bytes: Vec<u8>,
}

/// A frame arriving at `dst`.
#[derive(Debug, Clone, PartialEq)]
pub struct Delivery {
    pub dst: u16,
    pub t_arrive_s: f64,
    pub frame: Frame,
}

/// Gilbert-Elliott burst loss on one directed link: a two-state Markov chain over the
/// sender's slots, losing every frame sent in the bad state. Stationary loss
/// `p / (p + r)`, mean burst `1 / r`.
#[derive(Debug, Clone)]
pub struct BurstLoss {
    rng: ChaCha8Rng,
    p_good_to_bad: f64,
    p_bad_to_good: f64,
    bad: bool,
    /// The slot the chain state belongs to (`None` before the first).
    slot: Option<u64>,
}

impl BurstLoss {
    pub fn new(loss_rate: f64, mean_burst: f64, stream_seed: u64) -> Self {
        let r = 1.0 / mean_burst;
        let p = if loss_rate > 0.0 {
            (r * loss_rate / (1.0 - loss_rate)).min(1.0)
        } else {
            0.0
        };
        Self {
            rng: ChaCha8Rng::seed_from_u64(stream_seed),
            p_good_to_bad: p,
            p_bad_to_good: r,
            bad: false,
            slot: None,
        }
    }

    /// Whether a frame in `slot` is lost. Slots are visited in increasing order; the
    /// chain takes one step (one draw) per slot index, skipped slots included, so the
    /// outcome of a slot does not depend on which earlier slots carried frames.
    pub fn lost(&mut self, slot: u64) -> bool {
        if self.p_good_to_bad == 0.0 {
            return false;
        }
        loop {
            match self.slot {
                Some(s) if s >= slot => return self.bad,
                Some(s) => {
                    let u: f64 = self.rng.random();
                    self.bad = if self.bad {
                        u >= self.p_bad_to_good
                    } else {
                        u < self.p_good_to_bad
                    };
                    self.slot = Some(s + 1);
                }
                None => {
                    // Start from the stationary distribution.
                    let u: f64 = self.rng.random();
                    let pi_bad = self.p_good_to_bad / (self.p_good_to_bad + self.p_bad_to_good);
                    self.bad = u < pi_bad;
                    self.slot = Some(0);
                }
            }
        }
    }
}

#[derive(Debug, Clone)]
pub struct Channel {
    cfg: ChannelConfig,
    n: usize,
    /// `links[src * n + dst]`.
    links: Vec<BurstLoss>,
    in_flight: Vec<Delivery>,
}

impl Channel {
    pub fn new(mission: &Mission) -> Self {
        let n = mission.vehicles.len();
        let mut links = Vec::with_capacity(n * n);
        for s in &mission.vehicles {
            for d in &mission.vehicles {
                links.push(BurstLoss::new(
                    mission.channel.loss_rate,
                    mission.channel.mean_burst,
                    link_stream(mission.seed, "loss", &s.id, &d.id),
                ));
            }
        }
        Self {
            cfg: mission.channel.clone(),
            n,
            links,
            in_flight: Vec::new(),
        }
    }

    /// Puts `frame` on the water from `positions[frame.src]` to every other vehicle,
    /// logging the transmission and each link's loss (`events`).
    pub fn transmit(&mut self, frame: Frame, positions: &[Point], events: &mut Vec<LinkEvent>) {
        let src = frame.src as usize;
        let ev = |dst: usize, kind| LinkEvent {
            t_s: frame.t_send_s,
            src: frame.src,
            dst: dst as u16,
            seq: frame.seq,
            bytes: frame.bytes.len() as u32,
            kind,
        };
        events.push(ev(src, LinkEventKind::Tx));
        let ideal = self.cfg.kind == ChannelKind::Ideal;
        let outage = !ideal && self.cfg.outages.iter().any(|o| o.covers(frame.t_send_s));
        for dst in (0..self.n).filter(|&d| d != src) {
            let dist = positions[src].distance(positions[dst]);
            let reason = if ideal {
                None
            } else {
                // Draw for every slot, outage or not, so the link's stream stays keyed
                // by slot index.
                let burst = self.links[src * self.n + dst].lost(frame.slot);
                if outage {
                    Some(DropReason::Outage)
                } else if dist > self.cfg.range_m {
                    Some(DropReason::Range)
                } else if burst {
                    Some(DropReason::Burst)
                } else {
                    None
                }
            };
            match reason {
                Some(r) => events.push(ev(dst, LinkEventKind::Drop(r))),
                None => {
                    let delay = if ideal {
                        0.0
                    } else {
                        dist / self.cfg.sound_speed_mps + self.cfg.modem_delay_s
                    };
                    self.in_flight.push(Delivery {
                        dst: dst as u16,
                        t_arrive_s: frame.t_send_s + delay,
                        frame: frame.clone(),
                    });
                }
            }
        }
    }

    /// Moves every frame that has arrived by `now` into `out`, in arrival order, logging
    /// each reception.
    pub fn deliver_until(
        &mut self,
        now: f64,
        out: &mut Vec<Delivery>,
        events: &mut Vec<LinkEvent>,
    ) {
        if self.in_flight.is_empty() {
            return;
        }
        let start = out.len();
        let mut i = 0;
        while i < self.in_flight.len() {
            if self.in_flight[i].t_arrive_s <= now + 1e-9 {
                out.push(self.in_flight.swap_remove(i));
            } else {
                i += 1;
            }
        }
        out[start..].sort_by(|a, b| {
            a.t_arrive_s
                .total_cmp(&b.t_arrive_s)
                .then(a.dst.cmp(&b.dst))
                .then(a.frame.src.cmp(&b.frame.src))
        });
        for d in &out[start..] {
            events.push(LinkEvent {
                t_s: d.t_arrive_s,
                src: d.frame.src,
                dst: d.dst,
                seq: d.frame.seq,
                bytes: d.frame.bytes.len() as u32,
                kind: LinkEventKind::Rx,
            });
        }
    }

    /// Ends the run: frames still in the water are logged as lost `in-flight`.
    pub fn finish(&mut self, events: &mut Vec<LinkEvent>) {
        self.in_flight.sort_by(|a, b| {
            a.t_arrive_s
                .total_cmp(&b.t_arrive_s)
                .then(a.dst.cmp(&b.dst))
        });
        for d in self.in_flight.drain(..) {
            events.push(LinkEvent {
                t_s: d.frame.t_send_s,
                src: d.frame.src,
                dst: d.dst,
                seq: d.frame.seq,
                bytes: d.frame.bytes.len() as u32,
                kind: LinkEventKind::Drop(DropReason::InFlight),
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mission(channel: &str, third: bool) -> Mission {
        let mut s = format!(
            "name = \"t\"\nduration_s = 100.0\nseed = 7\n[channel]\n{channel}\n\
             [[vehicle]]\nid = \"a\"\nrole = \"leader\"\nstart = {{ e = 0.0, n = 0.0, heading_deg = 0.0 }}\n\
             speed_mps = 1.0\nwaypoints = [[0.0, 100.0]]\n\
             [[vehicle]]\nid = \"b\"\nrole = \"follower\"\nleader = \"a\"\n\
             start = {{ e = 0.0, n = 0.0, heading_deg = 0.0 }}\noffset = {{ x = 0.0, y = 0.0 }}\n"
        );
        if third {
            s.push_str(
                "[[vehicle]]\nid = \"c\"\nrole = \"follower\"\nleader = \"a\"\n\
                 start = { e = 0.0, n = 0.0, heading_deg = 0.0 }\noffset = { x = 0.0, y = 0.0 }\n",
            );
        }
        Mission::parse(&s).unwrap()
    }

    fn frame(slot: u64, t: f64) -> Frame {
        Frame {
            src: 0,
            seq: slot as u32,
            t_send_s: t,
            slot,
            bytes: vec![1, 2, 3],
        }
    }

    #[test]
    fn delay_is_distance_over_sound_speed_plus_modem_delay() {
        let m = mission(
            "loss_rate = 0.0\nsound_speed_mps = 1500.0\nmodem_delay_s = 0.5",
            false,
        );
        let mut c = Channel::new(&m);
        let mut ev = Vec::new();
        let pos = [Point::new(0.0, 0.0), Point::new(0.0, 750.0)];
        c.transmit(frame(0, 10.0), &pos, &mut ev);
        let mut out = Vec::new();
        c.deliver_until(10.99, &mut out, &mut ev);
        assert!(out.is_empty());
        c.deliver_until(11.0, &mut out, &mut ev);
        assert_eq!(out.len(), 1);
        assert!((out[0].t_arrive_s - 11.0).abs() < 1e-12);
        assert_eq!(out[0].frame.bytes, vec![1, 2, 3]);
        assert_eq!(ev.iter().filter(|e| e.kind == LinkEventKind::Rx).count(), 1);
    }

    #[test]
    fn range_and_outage_drop_with_their_reason() {
        let m = mission(
            "loss_rate = 0.0\nrange_m = 100.0\n[[channel.outage]]\nfrom_s = 60.0\nto_s = 100.0",
            false,
        );
        let mut c = Channel::new(&m);
        let mut ev = Vec::new();
        c.transmit(
            frame(0, 0.0),
            &[Point::new(0.0, 0.0), Point::new(0.0, 101.0)],
            &mut ev,
        );
        let near = [Point::new(0.0, 0.0), Point::new(0.0, 10.0)];
        c.transmit(frame(3, 60.0), &near, &mut ev);
        c.transmit(frame(5, 100.0), &near, &mut ev);
        let drops: Vec<_> = ev
            .iter()
            .filter_map(|e| match e.kind {
                LinkEventKind::Drop(r) => Some(r),
                _ => None,
            })
            .collect();
        assert_eq!(drops, vec![DropReason::Range, DropReason::Outage]);
        let mut out = Vec::new();
        c.deliver_until(1000.0, &mut out, &mut ev);
        assert_eq!(out.len(), 1, "the frame at to_s is outside [from_s, to_s)");
    }

    #[test]
    fn ideal_delivers_everything_at_once_even_in_an_outage() {
        let m = mission(
            "kind = \"ideal\"\nloss_rate = 0.5\n[[channel.outage]]\nfrom_s = 0.0\nto_s = 100.0",
            false,
        );
        let mut c = Channel::new(&m);
        let mut ev = Vec::new();
        let mut out = Vec::new();
        for k in 0..100 {
            c.transmit(
                frame(k, k as f64),
                &[Point::new(0.0, 0.0), Point::new(0.0, 1000.0)],
                &mut ev,
            );
            c.deliver_until(k as f64, &mut out, &mut ev);
        }
        assert_eq!(out.len(), 100);
    }

    #[test]
    fn gilbert_elliott_matches_loss_rate_and_mean_burst() {
        // 10^5 slots at L = 0.03, B = 3. The loss rate's standard error with bursts is
        // about sqrt(L (1 - L) / N * (1 + 2 * (1 - p - r) / (p + r))) ~ 0.0014; allow 4
        // sigma. Bursts: ~1000 of them, mean 3 with sd ~2.4, so se ~0.08; allow 0.3.
        let mut g = BurstLoss::new(0.03, 3.0, 12345);
        let n = 100_000u64;
        let (mut lost, mut bursts, mut run) = (0u64, 0u64, 0u64);
        for s in 0..n {
            if g.lost(s) {
                lost += 1;
                run += 1;
            } else if run > 0 {
                bursts += 1;
                run = 0;
            }
        }
        if run > 0 {
            bursts += 1;
        }
        let rate = lost as f64 / n as f64;
        let mean_burst = lost as f64 / bursts as f64;
        assert!((rate - 0.03).abs() < 0.006, "loss rate {rate}");
        assert!((mean_burst - 3.0).abs() < 0.3, "mean burst {mean_burst}");
    }

    #[test]
    fn draws_are_keyed_by_slot_and_link_not_by_other_vehicles() {
        let cfg = "loss_rate = 0.3\nmean_burst = 2.0";
        let outcomes = |third: bool, slots: &[u64]| -> Vec<bool> {
            let m = mission(cfg, third);
            let mut c = Channel::new(&m);
            let mut ev = Vec::new();
            let pos = vec![Point::new(0.0, 0.0); m.vehicles.len()];
            for &s in slots {
                c.transmit(frame(s, s as f64), &pos, &mut ev);
            }
            ev.iter()
                .filter(|e| e.dst == 1 && e.kind != LinkEventKind::Tx)
                .map(|e| matches!(e.kind, LinkEventKind::Drop(_)))
                .collect::<Vec<_>>()
                .into_iter()
                .chain(std::iter::once(false))
                .collect()
        };
        let all: Vec<u64> = (0..200).collect();
        assert_eq!(
            outcomes(false, &all),
            outcomes(true, &all),
            "adding a vehicle changes nothing on a->b"
        );
        // Skipping slots does not shift later draws.
        let mut c1 = BurstLoss::new(0.3, 2.0, 9);
        let mut c2 = BurstLoss::new(0.3, 2.0, 9);
        let full: Vec<bool> = (0..100).map(|s| c1.lost(s)).collect();
        let sparse: Vec<bool> = (0..100).step_by(7).map(|s| c2.lost(s)).collect();
        let expect: Vec<bool> = (0..100).step_by(7).map(|s| full[s as usize]).collect();
        assert_eq!(sparse, expect);
    }

    #[test]
    fn frames_in_the_water_at_the_end_are_counted_lost() {
        let m = mission("loss_rate = 0.0", false);
        let mut c = Channel::new(&m);
        let mut ev = Vec::new();
        c.transmit(
            frame(0, 0.0),
            &[Point::new(0.0, 0.0), Point::new(0.0, 1000.0)],
            &mut ev,
        );
        c.finish(&mut ev);
        assert_eq!(
            ev.last().unwrap().kind,
            LinkEventKind::Drop(DropReason::InFlight)
        );
    }
}
