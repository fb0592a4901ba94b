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

/// The wait before another attempt at a lost link (a serial port, a MOOSDB, an
/// autopilot): `first_s`, doubling after each failure up to `max_s`, and `first_s`
/// again once the link is back. Every shell that retries a link waits by it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Backoff {
    first_s: f64,
    max_s: f64,
    next_s: f64,
}

impl Backoff {
    pub fn new(first_s: f64, max_s: f64) -> Self {
        Backoff {
            first_s,
            max_s,
            next_s: first_s,
        }
    }

    /// The wait after a failure (seconds); the one after the next failure doubles.
    pub fn fail(&mut self) -> f64 {
        let wait = self.next_s;
        self.next_s = (self.next_s * 2.0).min(self.max_s);
        wait
    }

    /// The wait the next failure would give, without failing.
    pub fn peek(&self) -> f64 {
        self.next_s
    }

    /// The link is back: the next failure waits `first_s` again.
    pub fn reset(&mut self) {
        self.next_s = self.first_s;
    }

    /// The wait after losing a link that was up for `up_s` seconds: a link that stayed
    /// up [`FORGIVEN_AFTER_S`] is forgiven its earlier failures (the wait starts at
    /// `first_s` again); one that failed at once (a peer that takes the connection and
    /// drops it) is not, so it is not hammered every `first_s`.
    pub fn lost(&mut self, up_s: f64) -> f64 {
        if up_s > FORGIVEN_AFTER_S {
            self.reset();
        }
        self.fail()
    }
}

/// A link up this long (s) was a good one: [`Backoff::lost`] forgives it.
pub const FORGIVEN_AFTER_S: f64 = 3.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_doubles_to_its_bound_and_starts_again_once_reset() {
        let mut b = Backoff::new(1.0, 30.0);
        let waits: Vec<f64> = (0..7).map(|_| b.fail()).collect();
        assert_eq!(waits, [1.0, 2.0, 4.0, 8.0, 16.0, 30.0, 30.0]);
        b.reset();
        assert_eq!((b.peek(), b.fail(), b.peek()), (1.0, 1.0, 2.0));
        // Lost at once: still doubling; lost after a good spell: from the start.
        assert_eq!(b.lost(0.5), 2.0);
        assert_eq!(b.lost(1.0), 4.0);
        assert_eq!((b.lost(10.0), b.peek()), (1.0, 2.0));
    }

    #[test]
    fn warp_scales_elapsed_time() {
        let c = MissionClock::new(1000.0, 20.0);
        assert_eq!(c.mission_time(1021.0), 420.0);
        assert_eq!(c.wall_time(420.0), 1021.0);
        assert_eq!(c.mission_time(999.0), -20.0);
    }
}
