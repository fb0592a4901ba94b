//! The mission clock shared by every process of a run: a common epoch (the wall time
//! of mission time 0, in Unix seconds) and a warp factor. Pure: the shells read the
//! wall clock and pass it in.

/// Mission time `t` happens at wall time `epoch + t / warp`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionClock {
    pub epoch_unix_s: f64,
    pub warp: f64,
}

impl MissionClock {
    pub fn new(epoch_unix_s: f64, warp: f64) -> Self {
        Self { epoch_unix_s, warp }
    }

    /// Mission seconds at wall time `unix_s` (negative before the epoch).
    pub fn mission_time(&self, unix_s: f64) -> f64 {
        (unix_s - self.epoch_unix_s) * self.warp
    }

    /// Wall time (Unix seconds) of mission time `t_s`.
    pub fn wall_time(&self, t_s: f64) -> f64 {
        self.epoch_unix_s + t_s / self.warp
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warp_scales_elapsed_time() {
        let c = MissionClock::new(1000.0, 20.0);
        assert_eq!(c.mission_time(1021.0), 420.0);
        assert_eq!(c.wall_time(420.0), 1021.0);
        assert_eq!(c.mission_time(999.0), -20.0);
    }
}
