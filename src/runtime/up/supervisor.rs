//! The supervision policy of `shoal up`, as a pure state machine: fed what happened to
//! the children, it says what to do. A dead agent, gateway or emulator is restarted
//! once; a second death, or the world (channel-sim) dying, stops the run; a child that
//! exits 0 has finished and is left alone; once the mission is over, vehicle
//! processes may end as they like, but the world must still end cleanly.

use std::collections::BTreeMap;
use std::process::ExitStatus;

use super::plan::{RECORDER, WORLD};

/// Wall seconds to wait for the children to end on their own after the mission.
pub const GRACE_S: f64 = 5.0;

/// What happened.
#[derive(Debug, Clone, Copy)]
pub enum Event<'a> {
    /// Child `name` exited with `status` at mission time `t` (fed once per exit).
    Exited {
        name: &'a str,
        status: ExitStatus,
        t: f64,
    },
    /// The mission is over (by its clock or its deadline); `wall_s` is now on any
    /// fixed wall clock. Repeats are harmless.
    MissionOver { wall_s: f64 },
    /// A periodic check, after this round's exits: `running` children are left.
    Poll { running: usize, wall_s: f64 },
    /// `shoal up` got signal N (SIGINT, SIGTERM).
    Signal(i32),
}

/// What to do about it.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    KeepGoing,
    /// Start child `name` again with its arguments; `reason` is for the log.
    Restart {
        name: String,
        reason: String,
    },
    /// Stop every child and fail: `message` says which child died how (the caller
    /// adds the tail of `name`'s log).
    Fail {
        name: String,
        message: String,
    },
    /// Stop every child and end the run normally. `late`: some children were still
    /// running `GRACE_S` after the mission, and are stopped rather than awaited.
    Finish {
        late: bool,
    },
    /// Stop every child and exit 128 + N.
    Interrupt(i32),
}

/// The supervisor's memory: who was restarted, and when the mission ended.
#[derive(Debug, Default)]
pub struct Supervisor {
    restarts: BTreeMap<String, u32>,
    mission_over_at: Option<f64>,
}

impl Supervisor {
    pub fn new() -> Self {
        Self::default()
    }

    /// The children restarted so far, with their count (for the run's summary).
    pub fn restarts(&self) -> &BTreeMap<String, u32> {
        &self.restarts
    }

    pub fn on(&mut self, event: Event) -> Action {
        match event {
            Event::Signal(n) => Action::Interrupt(n),
            Event::MissionOver { wall_s } => {
                self.mission_over_at.get_or_insert(wall_s);
                Action::KeepGoing
            }
            Event::Poll { running, wall_s } => match self.mission_over_at {
                _ if running == 0 => Action::Finish { late: false },
                // Children end on their own at the end of the mission; do not wait forever.
                Some(at) if wall_s - at > GRACE_S => Action::Finish { late: true },
                _ => Action::KeepGoing,
            },
            Event::Exited { name, status, t } => self.exited(name, status, t),
        }
    }

    fn exited(&mut self, name: &str, status: ExitStatus, t: f64) -> Action {
        let over = self.mission_over_at.is_some();
        // Exit 0 is a child that finished its mission: never restart it. After the
        // mission, a vehicle process's exit status no longer matters.
        if status.success() || (over && name != WORLD) {
            return Action::KeepGoing;
        }
        // A vehicle's recorder: what it recorded stays in its folder; the run goes on.
        if name.starts_with(RECORDER) {
            tracing::warn!(
                "{name} died ({status}) at mission time {t:.1} s; its record so far is kept"
            );
            return Action::KeepGoing;
        }
        if name == WORLD {
            return Action::Fail {
                name: name.into(),
                message: format!(
                    "{WORLD} (the simulated world) died ({status}) at mission time {t:.1} s; the run stops."
                ),
            };
        }
        let n = self.restarts.entry(name.to_string()).or_insert(0);
        if *n == 0 {
            *n = 1;
            Action::Restart {
                name: name.into(),
                reason: format!(
                    "{name} died ({status}) at mission time {t:.1} s; restarting it once"
                ),
            }
        } else {
            Action::Fail {
                name: name.into(),
                message: format!(
                    "{name} died a second time ({status}) at mission time {t:.1} s; the run stops."
                ),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;

    /// A wait(2) status: killed by SIGKILL, or exited with code 1 or 0.
    const KILLED: i32 = 9;
    const EXIT_1: i32 = 1 << 8;
    const EXIT_0: i32 = 0;

    fn exited(s: &mut Supervisor, name: &str, raw: i32, t: f64) -> Action {
        s.on(Event::Exited {
            name,
            status: ExitStatus::from_raw(raw),
            t,
        })
    }

    #[test]
    fn a_dead_vehicle_process_is_restarted_once_then_stops_the_run_naming_it() {
        let mut s = Supervisor::new();
        match exited(&mut s, "gateway-auv2", KILLED, 12.34) {
            Action::Restart { name, reason } => {
                assert_eq!(name, "gateway-auv2");
                assert!(reason.contains("at mission time 12.3 s"), "{reason}");
            }
            a => panic!("{a:?}"),
        }
        assert_eq!(s.restarts().get("gateway-auv2"), Some(&1));
        // Another child's first death is its own.
        assert!(matches!(
            exited(&mut s, "agent-auv1", EXIT_1, 13.0),
            Action::Restart { .. }
        ));
        match exited(&mut s, "gateway-auv2", EXIT_1, 20.0) {
            Action::Fail { name, message } => {
                assert_eq!(name, "gateway-auv2");
                assert!(
                    message.starts_with("gateway-auv2 died a second time (exit status: 1)"),
                    "{message}"
                );
            }
            a => panic!("{a:?}"),
        }
    }

    #[test]
    fn the_world_dying_before_the_end_stops_the_run_at_once() {
        let mut s = Supervisor::new();
        match exited(&mut s, WORLD, KILLED, 3.0) {
            Action::Fail { name, message } => {
                assert_eq!(name, WORLD);
                assert!(
                    message.contains("channel-sim (the simulated world) died"),
                    "{message}"
                );
            }
            a => panic!("{a:?}"),
        }
        assert!(s.restarts().is_empty());
    }

    #[test]
    fn a_child_that_exits_0_is_never_restarted() {
        let mut s = Supervisor::new();
        for name in ["agent-auv1", "gateway-auv1", WORLD] {
            assert_eq!(exited(&mut s, name, EXIT_0, 5.0), Action::KeepGoing);
        }
        assert!(s.restarts().is_empty());
    }

    #[test]
    fn after_the_mission_vehicle_exits_are_ignored_but_the_world_must_end_cleanly() {
        let mut s = Supervisor::new();
        assert_eq!(
            s.on(Event::MissionOver { wall_s: 100.0 }),
            Action::KeepGoing
        );
        assert_eq!(
            exited(&mut s, "agent-auv1", KILLED, 60.0),
            Action::KeepGoing
        );
        assert_eq!(
            exited(&mut s, "agent-auv1", EXIT_1, 60.0),
            Action::KeepGoing
        );
        assert!(s.restarts().is_empty());
        assert!(matches!(
            exited(&mut s, WORLD, EXIT_1, 60.0),
            Action::Fail { .. }
        ));
    }

    #[test]
    fn the_run_finishes_when_all_are_done_or_the_grace_period_is_over() {
        let mut s = Supervisor::new();
        // Before the mission is over, running children are simply awaited.
        let poll = |running, wall_s| Event::Poll { running, wall_s };
        assert_eq!(s.on(poll(3, 1e6)), Action::KeepGoing);
        assert_eq!(s.on(poll(0, 1.0)), Action::Finish { late: false });
        s.on(Event::MissionOver { wall_s: 100.0 });
        // A repeat does not move the end of the mission.
        s.on(Event::MissionOver { wall_s: 104.0 });
        assert_eq!(s.on(poll(2, 104.9)), Action::KeepGoing);
        assert_eq!(s.on(poll(2, 105.1)), Action::Finish { late: true });
        assert_eq!(s.on(poll(0, 105.1)), Action::Finish { late: false });
    }

    #[test]
    fn a_signal_stops_the_run_with_its_number() {
        let mut s = Supervisor::new();
        assert_eq!(s.on(Event::Signal(2)), Action::Interrupt(2));
        assert_eq!(s.on(Event::Signal(15)), Action::Interrupt(15));
    }
}
