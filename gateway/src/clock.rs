//! The clock watch: what the times of the frames a gateway hears say of the clocks.
//! Frames lost in the water never reach it, and frames that fail their CRC or tag say
//! nothing of their sender; but a frame whose tag held, newer than any taken from its
//! source, dropped because its time lies outside the window (a `replay` stamped beyond
//! `link.clock_skew_s` ahead, or older than `link.max_age_s`), or heard stamped ahead
//! by the link (`future`), says that two clocks disagree. When most of a source's
//! frames over the last [`WINDOW_PERIODS`] periods are such drops (at least
//! [`MIN_DROPS`]), the source is suspect: an episode begins, logged once as a
//! `clock-skew` event, and `gateway/status` says so until it ends. Pure and driven by
//! [`crate::GatewayNode::hear`] on every tick, so both runtimes log the same episodes.

use std::collections::VecDeque;

use shoal_core::mission::Mission;
use shoal_core::record::DropReason;
use shoal_core::topics::{ClockSourceMsg, ClockStatusMsg};

use crate::receiver::Timing;

/// The window the watch looks back over, in broadcast periods (`channel.period_s`).
pub const WINDOW_PERIODS: f64 = 5.0;

/// A source is suspect with at least this many frames dropped for their time in the
/// window, and only when they are more than half of its frames there.
pub const MIN_DROPS: usize = 3;

/// How one frame's time looked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Seen {
    /// Taken, or a duplicate of one taken: its time said nothing wrong.
    Fine,
    /// Dropped for its time: its stamp minus this clock (s), and the drop reason.
    Apart { offset_s: f64, reason: DropReason },
}

impl Seen {
    /// What the receiver's judgement of an authenticated frame says.
    pub fn of(t: Timing) -> Seen {
        match t {
            Timing::Fine => Seen::Fine,
            Timing::Ahead(o) | Timing::Old(o) => Seen::Apart {
                offset_s: o,
                reason: DropReason::Replay,
            },
        }
    }
}

#[derive(Debug, Clone, Default)]
struct Source {
    /// Frames judged within the window: when (this clock), and how.
    recent: VecDeque<(f64, Seen)>,
    /// In an episode (suspect, and logged).
    episode: bool,
}

impl Source {
    fn suspect(&self) -> bool {
        suspect(drops(self.recent.iter()), self.recent.len())
    }
}

/// How many of `frames` were dropped for their time.
fn drops<'a>(frames: impl Iterator<Item = &'a (f64, Seen)>) -> usize {
    frames
        .filter(|(_, s)| matches!(s, Seen::Apart { .. }))
        .count()
}

/// Whether a source with `drops` of its `frames` in the window dropped for their time
/// is suspect.
fn suspect(drops: usize, frames: usize) -> bool {
    drops >= MIN_DROPS && 2 * drops > frames
}

/// The offset and reason of the newest frame of `frames` dropped for its time.
fn newest_apart<'a>(
    frames: impl DoubleEndedIterator<Item = &'a (f64, Seen)>,
) -> Option<(f64, DropReason)> {
    frames.rev().find_map(|(_, s)| match *s {
        Seen::Apart { offset_s, reason } => Some((offset_s, reason)),
        Seen::Fine => None,
    })
}

#[derive(Debug, Clone)]
pub struct ClockWatch {
    ids: Vec<String>,
    window_s: f64,
    clock_skew_s: f64,
    max_age_s: f64,
    sources: Vec<Source>,
}

impl ClockWatch {
    pub fn new(mission: &Mission) -> ClockWatch {
        ClockWatch {
            ids: mission.vehicles.iter().map(|v| v.id.clone()).collect(),
            window_s: WINDOW_PERIODS * mission.channel.period_s,
            clock_skew_s: mission.link.clock_skew_s,
            max_age_s: mission.link.max_age_s,
            sources: vec![Source::default(); mission.vehicles.len()],
        }
    }

    /// Forgets what is older than the window at `now`, and ends the episodes that no
    /// longer hold. Called at every tick.
    pub fn tick(&mut self, now: f64) {
        let from = now - self.window_s;
        for s in &mut self.sources {
            while s.recent.front().is_some_and(|(t, _)| *t <= from) {
                s.recent.pop_front();
            }
            if s.episode && !s.suspect() {
                s.episode = false;
            }
        }
    }

    /// One frame from `src` judged at `now`. Returns the report that begins an episode
    /// (the drop reason and the frame's offset in ms) when this frame makes the source
    /// suspect, once per episode.
    pub fn observe(&mut self, now: f64, src: u16, seen: Seen) -> Option<(DropReason, i64)> {
        let s = self.sources.get_mut(src as usize)?;
        s.recent.push_back((now, seen));
        match seen {
            Seen::Apart { offset_s, reason } if !s.episode && s.suspect() => {
                s.episode = true;
                Some((reason, (offset_s * 1e3).round() as i64))
            }
            _ => None,
        }
    }

    /// What `gateway/status` says of the clocks at `now` (changes nothing).
    pub fn status(&self, now: f64) -> ClockStatusMsg {
        let from = now - self.window_s;
        let mut out = ClockStatusMsg {
            window_s: self.window_s,
            ..Default::default()
        };
        let mut hints = Vec::new();
        for (i, s) in self.sources.iter().enumerate() {
            // The source's frames within the window (counted where they lie: this is
            // asked of every source of every vehicle every second).
            let window = s.recent.iter().filter(|(t, _)| *t > from);
            let Some((offset_s, reason)) = newest_apart(window.clone()) else {
                continue;
            };
            let (frames, drops) = (window.clone().count(), drops(window));
            let suspect = suspect(drops, frames);
            let id = &self.ids[i];
            if suspect {
                hints.push(self.hint(id, offset_s, reason));
            }
            out.suspect |= suspect;
            out.time_drops += drops as u64;
            out.sources.insert(
                id.clone(),
                ClockSourceMsg {
                    suspect,
                    frames: frames as u64,
                    time_drops: drops as u64,
                    offset_s: (offset_s * 1e3).round() / 1e3,
                    reason: reason.name().to_string(),
                },
            );
        }
        out.hint = (!hints.is_empty()).then(|| hints.join("; "));
        out
    }

    fn hint(&self, id: &str, offset_s: f64, reason: DropReason) -> String {
        let fix = "synchronise the clocks (docs/lake-trial.md, section 4)";
        match reason {
            DropReason::Future => format!(
                "the link stamps {id}'s frames {offset_s:.1} s ahead of this clock: the host \
                 that stamps receptions (channel-sim's) runs ahead of this one; {fix}"
            ),
            _ if offset_s > 0.0 => format!(
                "{id}'s frames are stamped {offset_s:.1} s ahead of this clock (link.clock_skew_s \
                 allows {}): this clock lags {id}'s, or {id}'s runs ahead; {fix}",
                self.clock_skew_s
            ),
            _ => format!(
                "{id}'s frames arrive {:.1} s old (link.max_age_s allows {}): this clock runs \
                 ahead of {id}'s, or {id}'s lags; {fix}",
                -offset_s, self.max_age_s
            ),
        }
    }
}
