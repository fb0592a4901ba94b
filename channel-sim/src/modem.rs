//! The UWM2000 emulator's logic, pure (time passed in): a transparent pipe between a
//! serial port and the water, as LinkQuest describes the modem. Bytes from the host
//! arrive at the serial baud rate into a bounded buffer; once they stop arriving (an
//! idle gap) and the modem has woken up, it transmits everything buffered as one
//! acoustic packet, half-duplex (one packet at a time). Packets from the water go back
//! to the host at the baud rate, optionally with injected garbage bytes and bit flips.

use std::collections::VecDeque;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[derive(Debug, Clone, PartialEq)]
pub struct ModemConfig {
    /// Serial line rate (8N1: 10 bits per byte).
    pub baud: f64,
    /// From the first byte of a packet to the start of its transmission, at least.
    pub wake_latency_s: f64,
    /// Bytes the modem buffers; what arrives beyond is lost (the real one holds ~900 kB).
    pub buffer_bytes: usize,
    /// Serial idle time, in byte times, that ends a packet.
    pub gap_bytes: f64,
    /// Probability per byte sent to the host of inserting one random garbage byte.
    pub garbage_rate: f64,
    /// Probability per byte sent to the host of flipping one of its bits.
    pub flip_rate: f64,
}

impl Default for ModemConfig {
    fn default() -> Self {
        Self {
            baud: 9600.0,
            wake_latency_s: 0.05,
            buffer_bytes: 900_000,
            gap_bytes: 3.0,
            garbage_rate: 0.0,
            flip_rate: 0.0,
        }
    }
}

/// Counters of what the modem did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ModemCounters {
    pub bytes_from_host: u64,
    pub bytes_to_host: u64,
    pub packets_out: u64,
    pub packets_in: u64,
    pub overflow_bytes: u64,
    pub garbage_bytes: u64,
    pub flipped_bytes: u64,
}

#[derive(Debug, Clone)]
pub struct Modem {
    cfg: ModemConfig,
    rng: ChaCha8Rng,
    byte_s: f64,
    /// Host bytes with the time each finished arriving over the serial line.
    inbound: VecDeque<(f64, u8)>,
    /// When the serial line from the host is next free.
    in_free_at: f64,
    /// Bytes for the host with the time each is due on the serial line.
    outbound: VecDeque<(f64, u8)>,
    out_free_at: f64,
    /// The transducer is busy until then (half-duplex).
    busy_until: f64,
    pub counters: ModemCounters,
}

impl Modem {
    pub fn new(cfg: ModemConfig, seed: u64) -> Self {
        let byte_s = 10.0 / cfg.baud;
        Self {
            cfg,
            rng: ChaCha8Rng::seed_from_u64(seed),
            byte_s,
            inbound: VecDeque::new(),
            in_free_at: f64::NEG_INFINITY,
            outbound: VecDeque::new(),
            out_free_at: f64::NEG_INFINITY,
            busy_until: f64::NEG_INFINITY,
            counters: ModemCounters::default(),
        }
    }

    /// Bytes the host wrote, read at `now`: they cross the serial line one byte time
    /// each. Beyond the buffer they are lost.
    pub fn from_host(&mut self, now: f64, bytes: &[u8]) {
        let mut t = self.in_free_at.max(now);
        for &b in bytes {
            if self.inbound.len() >= self.cfg.buffer_bytes {
                self.counters.overflow_bytes += 1;
                continue;
            }
            t += self.byte_s;
            self.inbound.push_back((t, b));
            self.counters.bytes_from_host += 1;
        }
        self.in_free_at = t;
    }

    /// The packet to put on the water at `now`, if one is ready: the bytes that have
    /// arrived, once the line has been idle for the gap and the modem awake for its
    /// latency, and the transducer is free. `airtime` gives a packet's time on the water.
    pub fn poll_transmit(&mut self, now: f64, airtime: impl Fn(usize) -> f64) -> Option<Vec<u8>> {
        let &(first, _) = self.inbound.front()?;
        let arrived = self.inbound.iter().take_while(|(t, _)| *t <= now).count();
        if arrived == 0 || now < self.busy_until {
            return None;
        }
        let last = self.inbound[arrived - 1].0;
        let more_coming = arrived < self.inbound.len();
        let idle = now - last >= self.cfg.gap_bytes * self.byte_s;
        let awake = now - (first - self.byte_s) >= self.cfg.wake_latency_s;
        if more_coming || !idle || !awake {
            return None;
        }
        let packet: Vec<u8> = self.inbound.drain(..arrived).map(|(_, b)| b).collect();
        self.busy_until = now + airtime(packet.len());
        self.counters.packets_out += 1;
        Some(packet)
    }

    /// A packet received from the water at `now`: its bytes go to the host at the baud
    /// rate, with garbage and bit flips injected at the configured rates.
    pub fn from_water(&mut self, now: f64, bytes: &[u8]) {
        self.counters.packets_in += 1;
        let mut t = self.out_free_at.max(now);
        for &b in bytes {
            let mut b = b;
            if self.cfg.flip_rate > 0.0 && self.rng.random::<f64>() < self.cfg.flip_rate {
                b ^= 1 << self.rng.random_range(0..8);
                self.counters.flipped_bytes += 1;
            }
            t += self.byte_s;
            self.outbound.push_back((t, b));
            if self.cfg.garbage_rate > 0.0 && self.rng.random::<f64>() < self.cfg.garbage_rate {
                t += self.byte_s;
                self.outbound.push_back((t, self.rng.random()));
                self.counters.garbage_bytes += 1;
            }
        }
        self.out_free_at = t;
    }

    /// The bytes due on the host's serial line by `now`.
    pub fn to_host(&mut self, now: f64) -> Vec<u8> {
        let n = self.outbound.iter().take_while(|(t, _)| *t <= now).count();
        self.counters.bytes_to_host += n as u64;
        self.outbound.drain(..n).map(|(_, b)| b).collect()
    }

    /// Forgets everything in flight on the serial side (the port vanished).
    pub fn drop_serial(&mut self) {
        self.inbound.clear();
        self.outbound.clear();
        self.in_free_at = f64::NEG_INFINITY;
        self.out_free_at = f64::NEG_INFINITY;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn air(n: usize) -> f64 {
        0.1 + 8.0 * n as f64 / 6600.0
    }

    #[test]
    fn a_packet_leaves_after_the_serial_time_the_gap_and_the_wake_latency() {
        let mut m = Modem::new(ModemConfig::default(), 1);
        let frame: Vec<u8> = (1..=26).collect();
        m.from_host(10.0, &frame);
        // 26 bytes at 960 B/s take 27.1 ms; the gap is 3 byte times (3.1 ms), the wake
        // latency 50 ms from the first byte: the packet goes at 10.05 s.
        assert_eq!(m.poll_transmit(10.03, air), None);
        assert_eq!(m.poll_transmit(10.049, air), None);
        assert_eq!(m.poll_transmit(10.051, air), Some(frame.clone()));
        assert_eq!(m.poll_transmit(10.06, air), None);
        // Half-duplex: a second packet waits for the first one's airtime.
        m.from_host(10.06, &[7, 7]);
        assert_eq!(m.poll_transmit(10.12, air), None);
        assert_eq!(
            m.poll_transmit(10.051 + air(26) + 1e-6, air),
            Some(vec![7, 7])
        );
    }

    #[test]
    fn bytes_reach_the_host_at_the_baud_rate() {
        let mut m = Modem::new(ModemConfig::default(), 1);
        m.from_water(5.0, &[1, 2, 3]);
        assert_eq!(m.to_host(5.0), Vec::<u8>::new());
        assert_eq!(m.to_host(5.0021), vec![1, 2]);
        assert_eq!(m.to_host(6.0), vec![3]);
    }

    #[test]
    fn the_buffer_is_bounded() {
        let mut m = Modem::new(
            ModemConfig {
                buffer_bytes: 10,
                ..Default::default()
            },
            1,
        );
        m.from_host(0.0, &[1; 25]);
        assert_eq!(m.counters.overflow_bytes, 15);
        assert_eq!(m.poll_transmit(1.0, air).map(|p| p.len()), Some(10));
    }

    #[test]
    fn noise_is_injected_at_the_configured_rates() {
        let cfg = ModemConfig {
            garbage_rate: 0.01,
            flip_rate: 0.01,
            ..Default::default()
        };
        let mut m = Modem::new(cfg, 42);
        let bytes = vec![0x55u8; 100_000];
        m.from_water(0.0, &bytes);
        let out = m.to_host(1e9);
        let (g, f) = (m.counters.garbage_bytes, m.counters.flipped_bytes);
        // 1 % of 10^5: 1000 each, sd ~31.
        assert!(
            (850..1150).contains(&g) && (850..1150).contains(&f),
            "{g} {f}"
        );
        assert_eq!(out.len() as u64, 100_000 + g);
    }
}
