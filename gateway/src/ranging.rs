//! Ranges from the frames heard, pure: a state frame's one-way travel time is a range
//! to its sender, when the receiver knows the instant the frame left.
//!
//! **The send instant.** With TDMA a gateway sends its state at its slot's first tick
//! (`shoal sim`, `shoal up` and the serial gateway run the same [`crate::GatewayNode`],
//! which transmits at the tick its schedule names), so the receiver takes the sender's
//! latest slot start from which the frame could have arrived: its slots are a period
//! apart (20 s and more) and sound crosses the channel's whole `range_m` in a few
//! seconds, so one start fits. A frame the sender had to hold back (its modem still
//! busy with an abort frame) left later than its slot start, and its range reads long
//! by the wait. A poll answer leaves at the leader's first tick after the request
//! ended, a turnaround that varies by up to a control period (150 m of sound at 0.1 s),
//! so poll frames give no range; nor does an ideal channel, which has no travel time.
//!
//! **The range.** The arrival (the end of the reception, as the link stamps it) minus
//! the send instant, minus the mission's `modem_delay_s` and the frame's airtime, times
//! the mission's `sound_speed_mps`: the slant range between where the sender was when
//! it sent and where the receiver was when it heard (sound takes about a second to
//! cross 1.5 km, in which a vehicle moves a metre or two). [`Range::horizontal_m`]
//! takes both depths off it.

use shoal_core::bus::airtime_s;
use shoal_core::mission::Mission;

use crate::mac::Mac;

/// One range: to vehicle `src` (its index), from the frame it sent at `send_s` (mission
/// time).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Range {
    pub src: u16,
    /// The sequence number of the state it came with.
    pub seq: u32,
    pub send_s: f64,
    /// The slant range (m) and the standard deviation the ranger states for it.
    pub slant_m: f64,
    pub sd_m: f64,
    /// The sender's depth, as its state says (m).
    pub src_depth_m: f64,
}

impl Range {
    /// The horizontal range for a receiver at `depth_m` (0 when the slant range is
    /// shorter than the depths' difference: the sender right above or below).
    pub fn horizontal_m(&self, depth_m: f64) -> f64 {
        let dz = self.src_depth_m - depth_m;
        (self.slant_m * self.slant_m - dz * dz).max(0.0).sqrt()
    }
}

/// What a receiver needs of the mission to turn a state frame's arrival into a range.
#[derive(Debug, Clone, PartialEq)]
pub struct Ranger {
    /// Per vehicle: its slot's offset in ticks within each period, if it has one.
    offsets: Vec<Option<u64>>,
    period_ticks: u64,
    control_period_s: f64,
    sound_speed_mps: f64,
    modem_delay_s: f64,
    /// A state frame's airtime (s).
    airtime_s: f64,
    /// The longest travel time the channel carries (s): `range_m` at the sound speed.
    max_travel_s: f64,
    /// The stated deviation's timing share (s^2 of variance: the modems' jitter and
    /// delay error, both clocks' offsets), the clocks' drift (s per s, both), and the
    /// sound speed's relative error.
    timing_var_s2: f64,
    drift_sd: f64,
    sound_rel_sd: f64,
}

impl Ranger {
    /// The ranger of a mission whose frames give ranges (an acoustic TDMA channel), for
    /// state frames of `state_bytes` bytes; `None` for any other.
    pub fn new(m: &Mission, state_bytes: usize) -> Option<Self> {
        if !m.gives_ranges() {
            return None;
        }
        let (c, clock) = (&m.channel, &m.clock);
        let mac = Mac::new(m);
        Some(Ranger {
            offsets: (0..m.vehicles.len()).map(|i| mac.offset_ticks(i)).collect(),
            period_ticks: m.period_ticks(),
            control_period_s: m.sim.control_period_s,
            sound_speed_mps: m.channel.sound_speed_mps,
            modem_delay_s: m.channel.modem_delay_s,
            airtime_s: airtime_s(&m.channel, state_bytes),
            max_travel_s: m.channel.range_m / m.channel.sound_speed_mps,
            timing_var_s2: m.range_timing_var_s2(),
            drift_sd: std::f64::consts::SQRT_2 * clock.drift_sd_ppm * 1e-6,
            sound_rel_sd: c.sound_speed_error_mps.abs() / c.sound_speed_mps,
        })
    }

    /// When the state frame from vehicle `src` that ended arriving at `arrival_s` left:
    /// the start of `src`'s latest slot from which sound could have brought it by then,
    /// within the channel's range (`None`: no slot fits, or `src` has none).
    pub fn send_instant(&self, src: usize, arrival_s: f64) -> Option<f64> {
        let off = (*self.offsets.get(src)?)? as f64;
        let cp = self.control_period_s;
        let latest = arrival_s - self.airtime_s - self.modem_delay_s;
        let k = ((latest / cp - off) / self.period_ticks as f64 + 1e-9).floor();
        if k < 0.0 {
            return None;
        }
        let send = (off + k * self.period_ticks as f64) * cp;
        (send >= latest - self.max_travel_s - 1e-9).then_some(send)
    }

    /// The range to `src` of its state frame (its sender at `src_depth_m`) that ended
    /// arriving at `arrival_s`, if its send instant is known.
    pub fn range(&self, src: u16, seq: u32, arrival_s: f64, src_depth_m: f64) -> Option<Range> {
        let send_s = self.send_instant(src as usize, arrival_s)?;
        let travel = arrival_s - send_s - self.modem_delay_s - self.airtime_s;
        let slant_m = travel.max(0.0) * self.sound_speed_mps;
        Some(Range {
            src,
            seq,
            send_s,
            slant_m,
            sd_m: self.sd_m(slant_m, arrival_s),
            src_depth_m,
        })
    }

    /// The standard deviation it states for a slant range of `slant_m` heard at mission
    /// time `t_s`: the timing's share (the modems' jitter and delay error, both clocks'
    /// offsets and their drift since synchronisation at time 0) times the sound speed,
    /// and the sound speed's relative error times the range. Multipath outliers are not
    /// in it: the fusion's gate is for them.
    pub fn sd_m(&self, slant_m: f64, t_s: f64) -> f64 {
        let timing = (self.timing_var_s2 + (self.drift_sd * t_s).powi(2)).sqrt();
        (timing * self.sound_speed_mps).hypot(self.sound_rel_sd * slant_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mission(mac: &str, channel: &str) -> Mission {
        Mission::parse(&mission_text(mac, channel)).unwrap()
    }

    fn mission_text(mac: &str, channel: &str) -> String {
        format!(
            r#"
name = "t"
duration_s = 1000.0
[channel]
{channel}
period_s = 20.0
sound_speed_mps = 1500.0
sound_speed_error_mps = 3.0
modem_delay_s = 0.3
[mac]
kind = "{mac}"
[[vehicle]]
id = "auv1"
role = "leader"
start = {{ e = 0.0, n = 0.0, heading_deg = 0.0 }}
speed_mps = 1.0
waypoints = [[0.0, 100.0]]
[[vehicle]]
id = "auv2"
role = "follower"
leader = "auv1"
start = {{ e = 0.0, n = -20.0, heading_deg = 0.0 }}
offset = {{ x = -20.0, y = 0.0 }}
"#
        )
    }

    #[test]
    fn a_tdma_frame_gives_its_travel_time_times_the_sound_speed() {
        let m = mission("tdma", "");
        let r = Ranger::new(&m, 23).unwrap();
        let air = airtime_s(&m.channel, 23);
        // auv2's slot starts 10 s into each 20 s period; its frame of the period from
        // 40 s crosses 1200 m (0.8 s) and the modems' 0.3 s.
        let arrival = 50.0 + 0.3 + 1200.0 / 1500.0 + air;
        let got = r.range(1, 7, arrival, 10.0).unwrap();
        assert_eq!(got.send_s, 50.0);
        assert!((got.slant_m - 1200.0).abs() < 1e-6, "{got:?}");
        // Both at 10 m: the slant range is the horizontal one; one at the surface takes
        // the 10 m of depth off by Pythagoras.
        assert!((got.horizontal_m(10.0) - 1200.0).abs() < 1e-6);
        let h = got.horizontal_m(0.0);
        assert!((h - (1200.0f64.powi(2) - 100.0).sqrt()).abs() < 1e-6, "{h}");
        // The leader's slot starts each period.
        let lead = r.range(0, 8, 60.0 + 0.3 + 0.1 + air, 0.0).unwrap();
        assert_eq!(lead.send_s, 60.0);
        assert!((lead.slant_m - 150.0).abs() < 1e-6);
    }

    #[test]
    fn a_frame_no_slot_of_its_sender_explains_gives_none() {
        let m = mission("tdma", "");
        let r = Ranger::new(&m, 23).unwrap();
        let air = airtime_s(&m.channel, 23);
        // 8 s after auv2's slot start: farther than the channel's range (1.2 km, 0.8 s).
        assert_eq!(r.send_instant(1, 58.0 + 0.3 + air), None);
        // Before auv2's first slot, and from no vehicle of the mission.
        assert_eq!(r.send_instant(1, 5.0), None);
        assert_eq!(r.send_instant(7, 51.0), None);
        // Out at the very edge of the range still fits.
        let edge = 50.0 + 0.3 + m.channel.range_m / 1500.0 + air;
        assert_eq!(r.send_instant(1, edge), Some(50.0));
    }

    #[test]
    fn poll_ideal_and_disabled_channels_give_no_ranges() {
        assert!(Ranger::new(&mission("poll", ""), 23).is_none());
        assert!(Ranger::new(&mission("tdma", "kind = \"ideal\""), 23).is_none());
        let off = Mission::parse(&format!(
            "{}\n[channel.ranging]\nenabled = false\n",
            mission_text("tdma", "")
        ))
        .unwrap();
        assert!(Ranger::new(&off, 23).is_none());
    }

    #[test]
    fn the_stated_spread_adds_timing_drift_and_sound_speed() {
        // The defaults: 5 ms jitter, 1 ms modem delay error, 1 ms clocks (two), 1 ppm
        // drift (two), a sound speed 3 m/s off 1500.
        let r = Ranger::new(&mission("tdma", ""), 23).unwrap();
        let timing = (0.005f64.powi(2) + 0.001f64.powi(2) + 2.0 * 0.001f64.powi(2)).sqrt();
        assert!((r.sd_m(0.0, 0.0) - 1500.0 * timing).abs() < 1e-9);
        // 1000 m: 2 m of sound speed error beside it.
        let at = r.sd_m(1000.0, 0.0);
        assert!((at - (1500.0 * timing).hypot(2.0)).abs() < 1e-9, "{at}");
        // Drift: after 5400 s both clocks are off by 5.4 ms each (one deviation).
        let late = r.sd_m(0.0, 5400.0);
        let drift = std::f64::consts::SQRT_2 * 5400.0e-6;
        assert!((late - 1500.0 * (timing.powi(2) + drift.powi(2)).sqrt()).abs() < 1e-9);
    }
}
