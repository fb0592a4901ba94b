//! What the world knows of time and sound that the vehicles do not, pure: each
//! vehicle's clock after synchronisation (an offset and a rate error drawn per vehicle,
//! `[clock]`), the water's true sound speed and the modems' true delay (`[channel]
//! sound_speed_error_mps`, `modem_delay_error_s`), and the receiving modem's timing of
//! a frame's arrival (`[channel.ranging]` jitter and multipath outliers).
//!
//! The world hands a frame to its receiver at the tick its reception ends at the
//! mission's sound speed, as before; only the time of arrival a receiver reads for its
//! range ([`Timing::time_of_arrival`]) carries these errors. (Their effect on when a
//! frame is heard, a few milliseconds against a control period of 100, is left out, so
//! they change no other figure.)

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;
use shoal_core::mission::{defaults::OUTLIER_MAX_M, Mission};
use shoal_core::seed::link_stream;

/// One vehicle's clock: it reads `t + offset_s + drift * t` at true mission time `t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clock {
    pub offset_s: f64,
    pub drift: f64,
}

impl Clock {
    /// What it reads at true time `t`.
    pub fn reads(&self, t: f64) -> f64 {
        t + self.offset_s + self.drift * t
    }

    /// The true time at which it reads `local`.
    pub fn true_time(&self, local: f64) -> f64 {
        (local - self.offset_s) / (1.0 + self.drift)
    }
}

/// The world's timing of the frames it carries.
#[derive(Debug, Clone)]
pub struct Timing {
    clocks: Vec<Clock>,
    /// The true sound speed and modem delay.
    sound_speed_mps: f64,
    modem_delay_s: f64,
    /// The mission's (what the airtime and the range are reckoned with).
    mission_sound_speed_mps: f64,
    jitter_sd_s: f64,
    outlier_rate: f64,
    /// The draws of every arrival, in the canonical order of deliveries.
    rng: Xoshiro256PlusPlus,
}

impl Timing {
    pub fn new(m: &Mission) -> Self {
        let clocks = m
            .vehicles
            .iter()
            .map(|v| {
                let mut rng = ChaCha8Rng::seed_from_u64(link_stream(m.seed, "clock", &v.id, &v.id));
                let (a, b): (f64, f64) = (rng.sample(StandardNormal), rng.sample(StandardNormal));
                Clock {
                    offset_s: a * m.clock.offset_sd_s,
                    drift: b * m.clock.drift_sd_ppm * 1e-6,
                }
            })
            .collect();
        let c = &m.channel;
        Timing {
            clocks,
            sound_speed_mps: c.sound_speed_mps + c.sound_speed_error_mps,
            modem_delay_s: c.modem_delay_s + c.modem_delay_error_s,
            mission_sound_speed_mps: c.sound_speed_mps,
            jitter_sd_s: c.ranging.jitter_sd_s,
            outlier_rate: c.ranging.outlier_rate,
            rng: Xoshiro256PlusPlus::seed_from_u64(link_stream(m.seed, "ranging", "", "")),
        }
    }

    /// When the receiver `dst` reads that the frame from `src` arrived: sent when
    /// `src`'s clock read `t_send_s` (its tick), across `slant_m` of water at the true
    /// sound speed, after the true modem delay and `airtime_s`, timed on `dst`'s clock
    /// with the modem's jitter, and too late by up to 50 m of sound for an outlier.
    pub fn time_of_arrival(
        &mut self,
        src: usize,
        dst: usize,
        t_send_s: f64,
        slant_m: f64,
        airtime_s: f64,
    ) -> f64 {
        let sent = self.clocks[src].true_time(t_send_s);
        let arrived = sent + slant_m / self.sound_speed_mps + self.modem_delay_s + airtime_s;
        let jitter: f64 = self.rng.sample(StandardNormal);
        let outlier = if self.rng.random::<f64>() < self.outlier_rate {
            self.rng.random::<f64>() * OUTLIER_MAX_M / self.mission_sound_speed_mps
        } else {
            0.0
        };
        self.clocks[dst].reads(arrived) + self.jitter_sd_s * jitter + outlier
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clock_reads_back_its_own_true_time() {
        let c = Clock {
            offset_s: 0.002,
            drift: 3e-6,
        };
        for t in [0.0, 1.0, 5400.0] {
            assert!((c.true_time(c.reads(t)) - t).abs() < 1e-12);
        }
        assert!((c.reads(1000.0) - 1000.005).abs() < 1e-12);
    }
}
