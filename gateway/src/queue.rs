//! The send queue: it keeps only the newest state, and never hands out a stale one, so
//! a modem never becomes a queue of old positions.

use shoal_core::state::SharedState;

#[derive(Debug, Clone, Default)]
pub struct SendQueue {
    newest: Option<SharedState>,
}

impl SendQueue {
    /// Offers a state; it replaces the held one only if its time of fix is newer.
    pub fn offer(&mut self, s: SharedState) {
        if self.newest.is_none_or(|n| s.t_fix_s > n.t_fix_s) {
            self.newest = Some(s);
        }
    }

    /// Takes the newest state if it is at most `max_age_s` old at `now`; a stale state is
    /// discarded, never transmitted. Either way the queue is empty afterwards.
    pub fn take(&mut self, now: f64, max_age_s: f64) -> Option<SharedState> {
        self.newest.take().filter(|s| now - s.t_fix_s <= max_age_s)
    }

    pub fn is_empty(&self) -> bool {
        self.newest.is_none()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_core::Point;

    fn s(t: f64) -> SharedState {
        SharedState {
            src: 0,
            seq: t as u32,
            t_fix_s: t,
            pos: Point::new(0.0, 0.0),
            heading: 0.0,
            speed_mps: 1.0,
            frame_angle: 0.0,
            depth_m: 0.0,
            sd_m: 0.0,
        }
    }

    #[test]
    fn keeps_only_the_newest_and_never_a_stale_one() {
        let mut q = SendQueue::default();
        q.offer(s(1.0));
        q.offer(s(3.0));
        q.offer(s(2.0));
        assert_eq!(q.take(3.5, 10.0).map(|x| x.t_fix_s), Some(3.0));
        assert!(q.is_empty());
        q.offer(s(4.0));
        assert_eq!(q.take(20.0, 10.0), None, "16 s old: stale");
        assert!(q.is_empty());
    }
}
