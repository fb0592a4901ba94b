//! The acoustic channel: it carries opaque byte frames from a sender to every other
//! modem, each directed link losing or delivering on its own.
//!
//! A frame takes `preamble + bits / bit rate` on the water and reaches a receiver after
//! distance / sound speed + the modem delay. Nothing is received beyond range; frames
//! sent inside an outage are lost; a modem that is transmitting hears nothing
//! (half-duplex); receptions that overlap at a receiver are both lost (collision); the
//! rest are lost in Gilbert-Elliott bursts drawn from a seeded stream per directed link,
//! keyed by slot index, and may take bit errors. The `ideal` kind delivers everything at
//! once.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use shoal_core::mission::{ChannelConfig, ChannelKind, Mission};
use shoal_core::record::{DropReason, FrameKind, LinkEvent, LinkEventKind};
use shoal_core::seed::link_stream;
use shoal_core::Point;

/// A frame on the water.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub src: u16,
    /// The vehicle a request is for (`None` for a broadcast state).
    pub dst: Option<u16>,
    pub kind: FrameKind,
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
    /// The slant range the frame crossed (m; 0 on an ideal channel).
    pub slant_m: f64,
    /// When the receiver reads that it arrived, for its range: `t_arrive_s` here; the
    /// world's [`crate::timing::Timing`] adds what the vehicles cannot know.
    pub toa_s: f64,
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

/// One frame arriving at one receiver, decided when its reception ends.
#[derive(Debug, Clone)]
struct Reception {
    dst: u16,
    start: f64,
    end: f64,
    slant_m: f64,
    burst: bool,
    collided: bool,
    frame: Frame,
}

#[derive(Debug, Clone)]
pub struct Channel {
    cfg: ChannelConfig,
    ideal: bool,
    n: usize,
    /// `links[src * n + dst]`: burst loss, and the bit-error stream.
    links: Vec<BurstLoss>,
    bit_seeds: Vec<u64>,
    receptions: Vec<Reception>,
    /// Recent transmissions `(src, start, end)`, for half-duplex checks.
    transmissions: Vec<(u16, f64, f64)>,
}

impl Channel {
    pub fn new(mission: &Mission) -> Self {
        let n = mission.vehicles.len();
        let mut links = Vec::with_capacity(n * n);
        let mut bit_seeds = Vec::with_capacity(n * n);
        for s in &mission.vehicles {
            for d in &mission.vehicles {
                links.push(BurstLoss::new(
                    mission.channel.loss_rate,
                    mission.channel.mean_burst,
                    link_stream(mission.seed, "loss", &s.id, &d.id),
                ));
                bit_seeds.push(link_stream(mission.seed, "bit-errors", &s.id, &d.id));
            }
        }
        Self {
            cfg: mission.channel.clone(),
            ideal: mission.channel.kind == ChannelKind::Ideal,
            n,
            links,
            bit_seeds,
            receptions: Vec::new(),
            transmissions: Vec::new(),
        }
    }

    /// Time on the water of a frame of `bytes` bytes (0 on an ideal channel).
    pub fn airtime_s(&self, bytes: usize) -> f64 {
        shoal_core::bus::airtime_s(&self.cfg, bytes)
    }

    /// Puts `frame` on the water from `positions[frame.src]` (at `depths[frame.src]`)
    /// towards every other vehicle: sound travels the slant range between them.
    /// Logs the transmission, and the losses known at once (`range`, `outage`); the
    /// rest is decided when each reception ends ([`Channel::deliver_until`]).
    pub fn transmit(
        &mut self,
        frame: Frame,
        positions: &[Point],
        depths: &[f64],
        events: &mut Vec<LinkEvent>,
    ) {
        let src = frame.src as usize;
        let t = frame.t_send_s;
        let air = self.airtime_s(frame.bytes.len());
        events.push(event(
            &frame,
            t,
            frame.dst.unwrap_or(frame.src),
            LinkEventKind::Tx,
        ));
        self.transmissions.push((frame.src, t, t + air));
        for dst in (0..self.n).filter(|&d| d != src) {
            if self.ideal {
                self.receptions.push(Reception {
                    dst: dst as u16,
                    start: t,
                    end: t,
                    slant_m: 0.0,
                    burst: false,
                    collided: false,
                    frame: frame.clone(),
                });
                continue;
            }
            // Draw for every slot whatever else happens, so the link's stream stays keyed
            // by slot index.
            let burst = self.links[src * self.n + dst].lost(frame.slot);
            let (h, dz) = (
                positions[src].distance(positions[dst]),
                depths[src] - depths[dst],
            );
            // The slant range (a hypotenuse only where the depths differ: it is costly).
            let dist = if dz == 0.0 { h } else { h.hypot(dz) };
            let drop = if self.cfg.outages.iter().any(|o| o.covers(t, src, dst)) {
                Some(DropReason::Outage)
            } else if dist > self.cfg.range_m {
                Some(DropReason::Range)
            } else {
                None
            };
            if let Some(r) = drop {
                events.push(event(&frame, t, dst as u16, LinkEventKind::Drop(r)));
                continue;
            }
            let start = t + dist / self.cfg.sound_speed_mps + self.cfg.modem_delay_s;
            let end = start + air;
            // Receptions that overlap at a receiver are both lost.
            let mut collided = false;
            for r in self.receptions.iter_mut().filter(|r| r.dst as usize == dst) {
                if r.start < end && start < r.end {
                    r.collided = true;
                    collided = true;
                }
            }
            self.receptions.push(Reception {
                dst: dst as u16,
                start,
                end,
                slant_m: dist,
                burst,
                collided,
                frame: frame.clone(),
            });
        }
    }

    /// Decides every reception that has ended by `now`: a receiver that was transmitting
    /// meanwhile hears nothing (`half-duplex`), overlapping receptions are lost
    /// (`collision`), then the link's burst loss; the rest go into `out`, in arrival
    /// order, with bit errors applied. Deliveries are not logged here: the receiving
    /// gateway logs `rx` or its own drop reason.
    pub fn deliver_until(
        &mut self,
        now: f64,
        out: &mut Vec<Delivery>,
        events: &mut Vec<LinkEvent>,
    ) {
        if self.receptions.is_empty() {
            return;
        }
        let mut done = Vec::new();
        let mut i = 0;
        while i < self.receptions.len() {
            if self.receptions[i].end <= now + 1e-9 {
                done.push(self.receptions.swap_remove(i));
            } else {
                i += 1;
            }
        }
        done.sort_by(|a, b| {
            a.end
                .total_cmp(&b.end)
                .then(a.dst.cmp(&b.dst))
                .then(a.frame.src.cmp(&b.frame.src))
        });
        for mut r in done {
            let half_duplex = self
                .transmissions
                .iter()
                .any(|&(s, ts, te)| s == r.dst && ts < r.end && te > r.start && !self.ideal);
            let reason = if half_duplex {
                Some(DropReason::HalfDuplex)
            } else if r.collided {
                Some(DropReason::Collision)
            } else if r.burst {
                Some(DropReason::Burst)
            } else {
                None
            };
            match reason {
                Some(reason) => {
                    events.push(event(&r.frame, r.end, r.dst, LinkEventKind::Drop(reason)))
                }
                None => {
                    if self.cfg.bit_error_rate > 0.0 && !self.ideal {
                        // Keyed by link, frame kind and slot, like the loss draws, so which
                        // earlier frames were delivered does not change this one's bits.
                        let base = self.bit_seeds[r.frame.src as usize * self.n + r.dst as usize];
                        let key = base
                            ^ r.frame
                                .slot
                                .wrapping_add(1)
                                .wrapping_mul(0x9e37_79b9_7f4a_7c15)
                            ^ ((r.frame.kind == FrameKind::Request) as u64) << 63;
                        let rng = &mut ChaCha8Rng::seed_from_u64(key);
                        for byte in r.frame.bytes.iter_mut() {
                            for bit in 0..8 {
                                if rng.random::<f64>() < self.cfg.bit_error_rate {
                                    *byte ^= 1 << bit;
                                }
                            }
                        }
                    }
                    out.push(Delivery {
                        dst: r.dst,
                        t_arrive_s: r.end,
                        frame: r.frame,
                        slant_m: r.slant_m,
                        toa_s: r.end,
                    });
                }
            }
        }
        // Forget transmissions that can no longer overlap a pending reception.
        let horizon = self.receptions.iter().map(|r| r.start).fold(now, f64::min);
        self.transmissions.retain(|&(_, _, te)| te >= horizon);
    }

    /// Ends the run at mission time `end`: frames still in the water are logged there as
    /// lost `in-flight`.
    pub fn finish(&mut self, end: f64, events: &mut Vec<LinkEvent>) {
        self.receptions
            .sort_by(|a, b| a.end.total_cmp(&b.end).then(a.dst.cmp(&b.dst)));
        for r in self.receptions.drain(..) {
            events.push(event(
                &r.frame,
                end,
                r.dst,
                LinkEventKind::Drop(DropReason::InFlight),
            ));
        }
    }
}

fn event(f: &Frame, t_s: f64, dst: u16, kind: LinkEventKind) -> LinkEvent {
    LinkEvent {
        t_s,
        src: f.src,
        dst,
        seq: f.seq,
        bytes: f.bytes.len() as u32,
        frame: f.kind,
        kind,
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

    fn frame_from(src: u16, slot: u64, t: f64) -> Frame {
        Frame {
            src,
            dst: None,
            kind: FrameKind::State,
            seq: slot as u32,
            t_send_s: t,
            slot,
            bytes: vec![0xA5; 23],
        }
    }

    fn frame(slot: u64, t: f64) -> Frame {
        frame_from(0, slot, t)
    }

    fn drops(ev: &[LinkEvent]) -> Vec<(u16, DropReason)> {
        ev.iter()
            .filter_map(|e| match e.kind {
                LinkEventKind::Drop(r) => Some((e.dst, r)),
                _ => None,
            })
            .collect()
    }

    #[test]
    fn delay_is_propagation_plus_modem_delay_plus_airtime() {
        let m = mission(
            "loss_rate = 0.0\nsound_speed_mps = 1500.0\nmodem_delay_s = 0.5\npreamble_s = 0.1\nbit_rate_bps = 1840.0",
            false,
        );
        let mut c = Channel::new(&m);
        // 23 bytes = 184 bits at 1840 bit/s = 0.1 s, plus the 0.1 s preamble.
        assert!((c.airtime_s(23) - 0.2).abs() < 1e-12);
        let mut ev = Vec::new();
        let pos = [Point::new(0.0, 0.0), Point::new(0.0, 750.0)];
        c.transmit(frame(0, 10.0), &pos, &vec![0.0; pos.len()], &mut ev);
        let mut out = Vec::new();
        c.deliver_until(11.19, &mut out, &mut ev);
        assert!(out.is_empty());
        c.deliver_until(11.2, &mut out, &mut ev);
        assert_eq!(out.len(), 1);
        assert!((out[0].t_arrive_s - 11.2).abs() < 1e-12);
        assert_eq!(out[0].frame.bytes, vec![0xA5; 23]);
        assert_eq!(ev.len(), 1, "only the tx is logged by the channel");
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
            &[0.0; 3],
            &mut ev,
        );
        let near = [Point::new(0.0, 0.0), Point::new(0.0, 10.0)];
        c.transmit(frame(3, 60.0), &near, &[0.0; 2], &mut ev);
        c.transmit(frame(5, 100.0), &near, &[0.0; 2], &mut ev);
        let mut out = Vec::new();
        c.deliver_until(1000.0, &mut out, &mut ev);
        assert_eq!(
            drops(&ev),
            vec![(1, DropReason::Range), (1, DropReason::Outage)]
        );
        assert_eq!(out.len(), 1, "the frame at to_s is outside [from_s, to_s)");
    }

    #[test]
    fn an_outage_on_one_link_spares_the_others() {
        let m = {
            let mut m = mission(
                "loss_rate = 0.0\n[[channel.outage]]\nfrom_s = 0.0\nto_s = 50.0\nlink = \"a->c\"",
                true,
            );
            m.channel.outages[0].link = Some((0, 2));
            m
        };
        let mut c = Channel::new(&m);
        let mut ev = Vec::new();
        c.transmit(
            frame(0, 0.0),
            &[Point::new(0.0, 0.0); 3],
            &[0.0; 3],
            &mut ev,
        );
        let mut out = Vec::new();
        c.deliver_until(10.0, &mut out, &mut ev);
        assert_eq!(drops(&ev), vec![(2, DropReason::Outage)]);
        assert_eq!(out.iter().map(|d| d.dst).collect::<Vec<_>>(), vec![1]);
    }

    #[test]
    fn overlapping_receptions_collide_and_both_are_lost() {
        let m = mission("loss_rate = 0.0", true);
        let mut c = Channel::new(&m);
        let mut ev = Vec::new();
        // a and b transmit 0.1 s apart; c, 150 m from both, hears both at once.
        let pos = [
            Point::new(0.0, 0.0),
            Point::new(0.0, 300.0),
            Point::new(0.0, 150.0),
        ];
        c.transmit(frame_from(0, 0, 10.0), &pos, &vec![0.0; pos.len()], &mut ev);
        c.transmit(frame_from(1, 0, 10.1), &pos, &vec![0.0; pos.len()], &mut ev);
        let mut out = Vec::new();
        c.deliver_until(20.0, &mut out, &mut ev);
        let at_c: Vec<_> = drops(&ev).into_iter().filter(|d| d.0 == 2).collect();
        assert_eq!(
            at_c,
            vec![(2, DropReason::Collision), (2, DropReason::Collision)]
        );
        // a's frame reaches b at 10.20 s while b transmits (10.1-10.23 s): half-duplex.
        // b's reaches a at 10.30 s, after a's own frame ended at 10.13 s: heard.
        assert_eq!(
            drops(&ev).iter().filter(|d| d.0 == 1).collect::<Vec<_>>(),
            vec![&(1, DropReason::HalfDuplex)]
        );
        assert_eq!(
            out.iter().map(|d| (d.frame.src, d.dst)).collect::<Vec<_>>(),
            vec![(1, 0)]
        );
    }

    #[test]
    fn a_transmitting_modem_hears_nothing() {
        let m = mission("loss_rate = 0.0", false);
        let mut c = Channel::new(&m);
        let mut ev = Vec::new();
        let pos = [Point::new(0.0, 0.0), Point::new(0.0, 1000.0)];
        // a's frame reaches b from 0.68 to 0.81 s; b transmits from 0.7 s.
        c.transmit(frame_from(0, 0, 0.0), &pos, &vec![0.0; pos.len()], &mut ev);
        c.transmit(frame_from(1, 0, 0.7), &pos, &vec![0.0; pos.len()], &mut ev);
        let mut out = Vec::new();
        c.deliver_until(10.0, &mut out, &mut ev);
        assert_eq!(drops(&ev), vec![(1, DropReason::HalfDuplex)]);
        assert_eq!(
            out.iter().map(|d| d.dst).collect::<Vec<_>>(),
            vec![0],
            "a had finished: it hears b"
        );
        // Well apart, both arrive.
        c.transmit(frame_from(0, 1, 20.0), &pos, &vec![0.0; pos.len()], &mut ev);
        c.transmit(frame_from(1, 1, 30.0), &pos, &vec![0.0; pos.len()], &mut ev);
        c.deliver_until(40.0, &mut out, &mut ev);
        assert_eq!(out.len(), 3);
    }

    #[test]
    fn bit_errors_flip_bits_of_delivered_frames() {
        let m = mission("loss_rate = 0.0\nbit_error_rate = 0.01", false);
        let mut c = Channel::new(&m);
        let mut ev = Vec::new();
        let mut out = Vec::new();
        let pos = [Point::new(0.0, 0.0), Point::new(0.0, 10.0)];
        for k in 0..200 {
            c.transmit(
                frame(k, k as f64 * 20.0),
                &pos,
                &vec![0.0; pos.len()],
                &mut ev,
            );
            c.deliver_until(k as f64 * 20.0 + 10.0, &mut out, &mut ev);
        }
        let flipped: u32 = out
            .iter()
            .map(|d| {
                d.frame
                    .bytes
                    .iter()
                    .map(|b| (b ^ 0xA5).count_ones())
                    .sum::<u32>()
            })
            .sum();
        // 200 frames x 184 bits x 0.01 = 368 expected; sd ~19.
        assert!((280..460).contains(&flipped), "{flipped} bits flipped");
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
                &[Point::new(0.0, 0.0), Point::new(0.0, 5000.0)],
                &[0.0; 3],
                &mut ev,
            );
            c.deliver_until(k as f64, &mut out, &mut ev);
        }
        assert_eq!(out.len(), 100);
    }

    #[test]
    fn gilbert_elliott_matches_loss_rate_and_mean_burst() {
        // 10^5 slots at L = 0.03, B = 3. With bursts the loss rate's standard error is
        // about sqrt(L (1 - L) / N * (1 + rho) / (1 - rho)) with rho = 1 - p - r ~ 0.656:
        // ~0.0012; allow 5 sigma (0.006). Bursts: ~1000 of them, geometric with mean 3
        // and sd ~2.45, so the mean's se is ~0.08; allow 0.3 (about 4 sigma).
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
    fn burst_losses_are_logged_as_burst() {
        let m = mission("loss_rate = 0.5\nmean_burst = 4.0", false);
        let mut c = Channel::new(&m);
        let mut ev = Vec::new();
        let mut out = Vec::new();
        let pos = [Point::new(0.0, 0.0), Point::new(0.0, 10.0)];
        for k in 0..100 {
            c.transmit(
                frame(k, k as f64 * 20.0),
                &pos,
                &vec![0.0; pos.len()],
                &mut ev,
            );
            c.deliver_until(k as f64 * 20.0 + 10.0, &mut out, &mut ev);
        }
        let d = drops(&ev);
        assert!(d.iter().all(|x| x.1 == DropReason::Burst));
        assert_eq!(d.len() + out.len(), 100);
        assert!((30..70).contains(&d.len()), "{}", d.len());
    }

    #[test]
    fn draws_are_keyed_by_slot_and_link_not_by_other_vehicles() {
        let cfg = "loss_rate = 0.3\nmean_burst = 2.0";
        let outcomes = |third: bool| -> Vec<bool> {
            let m = mission(cfg, third);
            let mut c = Channel::new(&m);
            let mut ev = Vec::new();
            let mut out = Vec::new();
            let pos = vec![Point::new(0.0, 0.0); m.vehicles.len()];
            let mut got = Vec::new();
            for s in 0..200u64 {
                c.transmit(
                    frame(s, s as f64 * 20.0),
                    &pos,
                    &vec![0.0; pos.len()],
                    &mut ev,
                );
                out.clear();
                c.deliver_until(s as f64 * 20.0 + 1.0, &mut out, &mut ev);
                got.push(out.iter().any(|d| d.dst == 1));
            }
            got
        };
        assert_eq!(
            outcomes(false),
            outcomes(true),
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
            &[0.0; 3],
            &mut ev,
        );
        c.finish(100.0, &mut ev);
        assert_eq!(
            ev.last().unwrap().kind,
            LinkEventKind::Drop(DropReason::InFlight)
        );
    }
}
