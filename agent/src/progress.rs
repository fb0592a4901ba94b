//! What an agent persists so that a restarted process resumes where it was, and how a
//! starting agent decides between a fresh start, its persisted progress and (only as a
//! fallback) geometry. Pure: the shell reads the bytes of the progress file before the
//! agent starts, hands them to [`ProgressKeeper::start`], and writes whatever
//! [`ProgressKeeper::changed`] returns.
//!
//! What is kept is small, and only what a restart would otherwise get wrong:
//!
//! - a leader: the waypoint it steers to (`next_waypoint`; the plan's length once it has
//!   passed the last one) and the plan's length. From geometry alone a restarted leader
//!   would pick the leg nearest to it, which is the wrong one where legs cross or
//!   overlap (a lawnmower survey with a transit back across its lanes);
//! - a follower: the last leader state it steers by (`leader_fix`) and, while lost, the
//!   point it holds around (`lost_at`). Without them a follower restarted while lost
//!   would take itself for one waiting for its first fix and drive off on its heading
//!   at mission speed instead of holding; with them it goes on predicting (or stays
//!   lost and holds) until the next fix.
//!
//! Everything else (the guidance's reference, the navigation watchdog) is rebuilt
//! within a control period. The file is stamped with the run it belongs to: the SHA-256
//! of the mission file's text (the same hash the link key is derived from), the vehicle
//! and the run's epoch. A file of another run, or one that does not parse, is ignored
//! with a note, never trusted.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use shoal_core::mission::Mission;
use shoal_core::state::{Nav, SharedState};
use shoal_core::Point;

use crate::agent::Agent;

/// The progress file's format; a file of another format is ignored.
pub const FORMAT: u32 = 1;

/// An agent whose first navigation is earlier than this mission time, and that has no
/// progress of its own run, is starting the mission (a real-time start may miss a tick
/// or two). Later, it was restarted and lost its progress: it resumes from geometry.
pub const FRESH_START_S: f64 = 1.0;

/// What identifies the run a progress file belongs to.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunStamp {
    /// SHA-256 of the mission file's text, in hex.
    pub mission_sha256: String,
    /// The vehicle's id.
    pub vehicle: String,
    /// The run's epoch: Unix seconds of mission time 0, whole (0 under `--lockstep`).
    pub epoch_s: u64,
}

impl RunStamp {
    pub fn new(mission_text: &str, vehicle: &str, epoch_s: u64) -> RunStamp {
        RunStamp {
            mission_sha256: hex_digest(mission_text.as_bytes()),
            vehicle: vehicle.to_string(),
            epoch_s,
        }
    }
}

fn hex_digest(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// A leader state as a follower keeps it (angles in compass radians, bit for bit).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Fix {
    pub seq: u32,
    pub t_fix_s: f64,
    pub e_m: f64,
    pub n_m: f64,
    pub heading_rad: f64,
    pub speed_mps: f64,
    pub frame_rad: f64,
    /// Absent (0) in a progress file of the paper's frame.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub depth_m: f64,
    #[serde(default, skip_serializing_if = "is_zero")]
    pub sd_m: f64,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

impl Fix {
    pub fn of(s: &SharedState) -> Fix {
        Fix {
            seq: s.seq,
            t_fix_s: s.t_fix_s,
            e_m: s.pos.e,
            n_m: s.pos.n,
            heading_rad: s.heading,
            speed_mps: s.speed_mps,
            frame_rad: s.frame_angle,
            depth_m: s.depth_m,
            sd_m: s.sd_m,
        }
    }

    pub fn to_state(&self, src: u16) -> SharedState {
        SharedState {
            src,
            seq: self.seq,
            t_fix_s: self.t_fix_s,
            pos: Point::new(self.e_m, self.n_m),
            heading: self.heading_rad,
            speed_mps: self.speed_mps,
            frame_angle: self.frame_rad,
            depth_m: self.depth_m,
            sd_m: self.sd_m,
        }
    }
}

/// What an agent's role keeps (see the module's documentation).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "role", rename_all = "lowercase", deny_unknown_fields)]
pub enum RoleProgress {
    Leader {
        /// The waypoint it steers to; `waypoints` once the last one is passed (it then
        /// holds the final leg's course).
        next_waypoint: usize,
        /// How many waypoints its plan has.
        waypoints: usize,
    },
    Follower {
        /// The leader state it steers by; `None` before its first fix.
        leader_fix: Option<Fix>,
        /// While lost: the point it holds around (metres east, north).
        lost_at: Option<[f64; 2]>,
    },
}

impl std::fmt::Display for RoleProgress {
    /// For the logs: "steering to waypoint 6 of 7", "leader fix of 580.0 s, holding
    /// around (40.0, 30.0)".
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RoleProgress::Leader {
                next_waypoint,
                waypoints,
            } if next_waypoint >= waypoints => {
                write!(f, "past its last waypoint, holding the final course")
            }
            RoleProgress::Leader {
                next_waypoint,
                waypoints,
            } => write!(
                f,
                "steering to waypoint {} of {waypoints}",
                next_waypoint + 1
            ),
            RoleProgress::Follower {
                leader_fix,
                lost_at,
            } => {
                match leader_fix {
                    Some(fix) => write!(f, "leader fix of {:.1} s", fix.t_fix_s)?,
                    None => write!(f, "no leader fix yet")?,
                }
                match lost_at {
                    Some([e, n]) => write!(f, ", holding around ({e:.1}, {n:.1})"),
                    None => Ok(()),
                }
            }
        }
    }
}

/// The progress file: an agent's progress, stamped with its run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Progress {
    pub format: u32,
    pub run: RunStamp,
    /// Mission time of the step that made this progress.
    pub t_s: f64,
    pub progress: RoleProgress,
}

impl Progress {
    /// The file's bytes: pretty JSON with a trailing newline (a person may read it).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut s = serde_json::to_string_pretty(self).expect("progress serialises");
        s.push('\n');
        s.into_bytes()
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<Progress, String> {
        serde_json::from_slice(bytes).map_err(|e| format!("not a progress file: {e}"))
    }
}

/// How an agent started.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StartKind {
    /// At the start of the mission, with no progress of this run.
    Fresh,
    /// Mid-mission, from the progress it persisted.
    Persisted,
    /// Mid-mission without usable progress: from where its vehicle is (a leader takes
    /// the leg nearest to it, which can be the wrong one where legs cross). A fallback.
    Geometry,
}

/// An agent as it starts, how, and what to tell the operator about it.
#[derive(Debug, Clone)]
pub struct Started {
    pub agent: Agent,
    pub kind: StartKind,
    /// Why a progress file was ignored, or that the agent resumes from geometry: worth
    /// a warning. `None` for a fresh start with no file, and for a resume from progress.
    pub note: Option<String>,
}

/// Decides how an agent starts and what it must persist. One per agent process.
#[derive(Debug, Clone)]
pub struct ProgressKeeper {
    run: RunStamp,
    /// What the progress file holds (as written or as resumed from).
    kept: Option<RoleProgress>,
}

impl ProgressKeeper {
    pub fn new(run: RunStamp) -> ProgressKeeper {
        ProgressKeeper { run, kept: None }
    }

    /// The progress file's name in the state folder.
    pub fn file_name(vehicle: &str) -> String {
        format!("{vehicle}.progress.json")
    }

    /// The agent of vehicle `index` at its first control tick, at `now`, from its
    /// navigation and the bytes of its progress file (`None`: no file). Progress of
    /// this run wins whenever it is there: the agent resumes from it. Without usable
    /// progress, before [`FRESH_START_S`] the mission starts afresh, and later the agent
    /// falls back to geometry ([`Agent::resume`]).
    pub fn start(
        &mut self,
        mission: &Mission,
        index: usize,
        now: f64,
        nav: &Nav,
        saved: Option<&[u8]>,
    ) -> Started {
        let ignored = match saved.map(|b| self.check(mission, now, b)) {
            None => None,
            Some(Ok(p)) => match Agent::resume_from(mission, index, nav, &p) {
                Ok(agent) => {
                    self.kept = Some(p.progress);
                    return Started {
                        agent,
                        kind: StartKind::Persisted,
                        note: None,
                    };
                }
                Err(e) => Some(e),
            },
            Some(Err(e)) => Some(e),
        };
        let ignored = ignored.map(|e| format!("progress file ignored: {e}"));
        if now < FRESH_START_S {
            return Started {
                agent: Agent::new(mission, index),
                kind: StartKind::Fresh,
                note: ignored,
            };
        }
        let why = ignored.unwrap_or_else(|| "no progress file".to_string());
        Started {
            agent: Agent::resume(mission, index, nav),
            kind: StartKind::Geometry,
            note: Some(format!(
                "{why}; falling back to geometry (a leader takes the leg of its plan nearest \
                 to it, which is wrong where legs cross)"
            )),
        }
    }

    /// Whether `bytes` are progress of this run, made no later than `now` (a control
    /// period of slack): the progress, or why not.
    fn check(&self, mission: &Mission, now: f64, bytes: &[u8]) -> Result<Progress, String> {
        let p = Progress::from_bytes(bytes)?;
        if p.format != FORMAT {
            return Err(format!("format {} (this agent writes {FORMAT})", p.format));
        }
        let (want, got) = (&self.run, &p.run);
        if got.vehicle != want.vehicle {
            return Err(format!(
                "it is vehicle {}'s, not {}'s",
                got.vehicle, want.vehicle
            ));
        }
        if got.mission_sha256 != want.mission_sha256 {
            return Err(format!(
                "it is for another mission file (SHA-256 {}, this one's is {})",
                got.mission_sha256, want.mission_sha256
            ));
        }
        if got.epoch_s != want.epoch_s {
            return Err(format!(
                "it is for another run (epoch {}, this run's is {})",
                got.epoch_s, want.epoch_s
            ));
        }
        if !p.t_s.is_finite() || p.t_s > now + mission.sim.control_period_s {
            return Err(format!(
                "it was made at mission time {} s, after now ({now:.1} s)",
                p.t_s
            ));
        }
        Ok(p)
    }

    /// The bytes to write to the progress file after a step at `now`, when the agent's
    /// progress differs from what the file holds (and `None` when it does not).
    pub fn changed(&mut self, agent: &Agent, now: f64) -> Option<Vec<u8>> {
        let progress = agent.progress();
        if self.kept.as_ref() == Some(&progress) {
            return None;
        }
        self.kept = Some(progress.clone());
        Some(
            Progress {
                format: FORMAT,
                run: self.run.clone(),
                t_s: now,
                progress,
            }
            .to_bytes(),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_core::mission::Role;

    const MISSION: &str = r#"
name = "t"
duration_s = 1000.0
[[vehicle]]
id = "auv1"
role = "leader"
start = { e = 0.0, n = 0.0, heading_deg = 90.0 }
speed_mps = 1.5
waypoints = [[300.0, 0.0], [300.0, 400.0]]
turns = "waypoint"
frame = "paper"
[[vehicle]]
id = "auv2"
role = "follower"
leader = "auv1"
start = { e = -20.0, n = 30.0, heading_deg = 90.0 }
offset = { x = -20.0, y = -30.0 }
guidance = { law = "paper" }
predictor = "dead-reckoning"
leader_timeout_s = 50.0
"#;

    fn nav(t: f64, e: f64, n: f64, hdg_deg: f64) -> Nav {
        Nav {
            t_s: t,
            pos: Point::new(e, n),
            heading: hdg_deg.to_radians(),
            speed_mps: 1.5,
            sd_m: 0.0,
            depth_m: 0.0,
        }
    }

    fn keeper(vehicle: &str, epoch: u64) -> ProgressKeeper {
        ProgressKeeper::new(RunStamp::new(MISSION, vehicle, epoch))
    }

    #[test]
    fn a_fresh_start_writes_its_progress_and_writes_again_only_on_a_change() {
        let m = Mission::parse(MISSION).unwrap();
        let mut k = keeper("auv1", 1000);
        let mut s = k.start(&m, 0, 0.0, &nav(0.0, 0.0, 0.0, 90.0), None);
        assert_eq!((s.kind, s.note.clone()), (StartKind::Fresh, None));
        s.agent.step(0.0, &nav(0.0, 0.0, 0.0, 90.0), &[]);
        let first = k
            .changed(&s.agent, 0.0)
            .expect("the first progress is written");
        let p = Progress::from_bytes(&first).unwrap();
        assert_eq!(
            p.progress,
            RoleProgress::Leader {
                next_waypoint: 0,
                waypoints: 2
            }
        );
        assert_eq!(p.run.epoch_s, 1000);
        s.agent.step(0.1, &nav(0.1, 0.2, 0.0, 90.0), &[]);
        assert_eq!(k.changed(&s.agent, 0.1), None, "nothing changed");
        // At the first waypoint: the next one is 1.
        s.agent.step(200.0, &nav(200.0, 297.0, 0.0, 90.0), &[]);
        let p = Progress::from_bytes(&k.changed(&s.agent, 200.0).unwrap()).unwrap();
        assert_eq!(
            (p.t_s, p.progress),
            (
                200.0,
                RoleProgress::Leader {
                    next_waypoint: 1,
                    waypoints: 2
                }
            )
        );
    }

    #[test]
    fn progress_of_this_run_wins_and_anything_else_is_ignored_with_a_note() {
        let m = Mission::parse(MISSION).unwrap();
        // A leader done with its plan, then driven back near its first leg.
        let mut a = Agent::new(&m, 0);
        a.step(200.0, &nav(200.0, 298.0, 0.0, 90.0), &[]);
        a.step(300.0, &nav(300.0, 300.0, 398.0, 0.0), &[]);
        let bytes = keeper("auv1", 1000).changed(&a, 300.0).unwrap();
        let here = nav(400.0, 150.0, 2.0, 0.0);
        let mut fresh = keeper("auv1", 1000);
        let s = fresh.start(&m, 0, 400.0, &here, Some(&bytes));
        assert_eq!((s.kind, s.note), (StartKind::Persisted, None));
        assert_eq!(
            s.agent.progress(),
            RoleProgress::Leader {
                next_waypoint: 2,
                waypoints: 2
            }
        );
        assert_eq!(
            fresh.changed(&s.agent, 400.0),
            None,
            "the file already holds it"
        );
        // The same bytes for another run, vehicle or mission, from the future, or
        // garbage: ignored, and mid-mission the agent falls back to geometry (the
        // first leg, nearest).
        let other_mission = ProgressKeeper::new(RunStamp::new("name = \"x\"", "auv1", 1000));
        let cases: [(ProgressKeeper, &[u8], &str); 5] = [
            (keeper("auv1", 1001), &bytes, "another run"),
            (keeper("auv2", 1000), &bytes, "vehicle auv1's"),
            (other_mission, &bytes, "another mission file"),
            (
                keeper("auv1", 1000),
                b"{\"format\": 1",
                "not a progress file",
            ),
            (keeper("auv1", 1000), b"", "not a progress file"),
        ];
        for (mut k, b, why) in cases {
            let index = if k.run.vehicle == "auv2" { 1 } else { 0 };
            let s = k.start(&m, index, 400.0, &here, Some(b));
            assert_eq!(s.kind, StartKind::Geometry, "{why}");
            let note = s.note.unwrap();
            assert!(note.contains(why) && note.contains("geometry"), "{note}");
        }
        let s = keeper("auv1", 1000).start(&m, 0, 250.0, &here, Some(&bytes));
        assert_eq!(s.kind, StartKind::Geometry);
        assert!(s.note.unwrap().contains("after now"));
        // At the start, an ignored file is a fresh start with a note; no file, none.
        let s = keeper("auv1", 1001).start(&m, 0, 0.2, &here, Some(&bytes));
        assert_eq!(s.kind, StartKind::Fresh);
        assert!(s.note.unwrap().contains("another run"));
        let s = keeper("auv1", 1000).start(&m, 0, 400.0, &here, None);
        assert_eq!(s.kind, StartKind::Geometry);
        assert!(s.note.unwrap().starts_with("no progress file"));
    }

    #[test]
    fn progress_of_another_role_or_plan_is_refused() {
        let m = Mission::parse(MISSION).unwrap();
        let run = RunStamp::new(MISSION, "auv1", 0);
        let file = |progress| Progress {
            format: FORMAT,
            run: run.clone(),
            t_s: 10.0,
            progress,
        };
        let here = nav(20.0, 100.0, 0.0, 90.0);
        for (p, why) in [
            (
                RoleProgress::Follower {
                    leader_fix: None,
                    lost_at: None,
                },
                "a follower's",
            ),
            (
                RoleProgress::Leader {
                    next_waypoint: 1,
                    waypoints: 3,
                },
                "3 waypoints",
            ),
            (
                RoleProgress::Leader {
                    next_waypoint: 3,
                    waypoints: 2,
                },
                "beyond",
            ),
        ] {
            let e = Agent::resume_from(&m, 0, &here, &file(p)).unwrap_err();
            assert!(e.contains(why), "{e}");
        }
        let wrong_format = Progress {
            format: 2,
            ..file(RoleProgress::Leader {
                next_waypoint: 1,
                waypoints: 2,
            })
        };
        let s = ProgressKeeper::new(run).start(&m, 0, 20.0, &here, Some(&wrong_format.to_bytes()));
        assert!(s.note.unwrap().contains("format 2"));
    }

    #[test]
    fn a_follower_restarted_while_lost_holds_where_it_was_instead_of_driving_off() {
        let m = Mission::parse(MISSION).unwrap();
        let leader = Agent::new(&m, 0);
        let fix = leader.broadcast(0, 0.0, &nav(0.0, 0.0, 0.0, 90.0)).unwrap();
        let mut f = Agent::new(&m, 1);
        f.step(0.0, &nav(0.0, -20.0, 30.0, 90.0), &[fix]);
        // Lost at 60 s (timeout 50 s) where it is, at (40, 30).
        let lost = f.step(60.0, &nav(60.0, 40.0, 30.0, 90.0), &[]);
        assert!(lost.lost);
        let mut k = keeper("auv2", 5);
        let bytes = k.changed(&f, 60.0).unwrap();
        assert_eq!(
            Progress::from_bytes(&bytes).unwrap().progress,
            RoleProgress::Follower {
                leader_fix: Some(Fix::of(&fix)),
                lost_at: Some([40.0, 30.0]),
            }
        );
        // Restarted at 80 s, 10 m on: from its progress it is still lost and holds at
        // (40, 30); from geometry it would wait for a first fix, driving on.
        let here = nav(80.0, 50.0, 30.0, 90.0);
        let mut resumed = keeper("auv2", 5).start(&m, 1, 80.0, &here, Some(&bytes));
        assert_eq!(resumed.kind, StartKind::Persisted);
        let out = resumed.agent.step(80.0, &here, &[]);
        assert!(out.lost);
        assert_eq!(
            out.setpoint.mode,
            shoal_core::state::SetpointMode::Hold(Point::new(40.0, 30.0))
        );
        let out = keeper("auv2", 5)
            .start(&m, 1, 80.0, &here, None)
            .agent
            .step(80.0, &here, &[]);
        assert!(!out.lost && out.setpoint.speed_mps > 1.0);
    }

    /// The lawnmower of `configs/safety/lawnmower-crossing.toml`: its transit back
    /// (waypoint 5, towards (0, 110)) crosses the second lane (towards (80, 0),
    /// waypoint 2) at (80, 130), and its run home (waypoint 6, towards (0, 0)) goes over
    /// the first lane (towards (0, 150), waypoint 0) the other way.
    #[test]
    fn a_leader_restarted_where_its_legs_cross_resumes_its_own_leg_not_the_nearest() {
        let text = include_str!("../../configs/safety/lawnmower-crossing.toml");
        let m = Mission::parse(text).unwrap();
        // (where, heading, the waypoint it steers to, the one of the leg nearest to it)
        let cases = [
            ((80.0, 130.0), 256.0, 5, 2),
            // Where `shoal sim` has it, 7 m off the nominal transit, by the lane.
            ((80.1, 137.3), 251.0, 5, 2),
            ((-3.1, 79.3), 177.0, 6, 0),
        ];
        let Role::Leader(plan) = &m.vehicles[0].role else {
            panic!("auv1 leads")
        };
        let course_to = |here: &Nav, wp: usize| {
            shoal_core::geometry::bearing(here.pos, plan.waypoints[wp]).to_degrees()
        };
        for ((e, n), hdg, right, nearest) in cases {
            let here = nav(600.0, e, n, hdg);
            let leg = |a: &Agent| match a.progress() {
                RoleProgress::Leader { next_waypoint, .. } => next_waypoint,
                p => panic!("{p:?}"),
            };
            let course = |a: &mut Agent| a.step(600.0, &here, &[]).setpoint.heading.to_degrees();
            let mut by_geometry = Agent::resume(&m, 0, &here);
            assert_eq!(leg(&by_geometry), nearest, "geometry at ({e}, {n})");
            let c = course(&mut by_geometry);
            assert!(
                (c - course_to(&here, nearest)).abs() < 1e-9,
                "geometry at ({e}, {n}): {c}"
            );
            // Persisted on the leg it was on: resumed there.
            let run = RunStamp::new(text, "auv1", 7);
            let bytes = Progress {
                format: FORMAT,
                run: run.clone(),
                t_s: 590.0,
                progress: RoleProgress::Leader {
                    next_waypoint: right,
                    waypoints: 7,
                },
            }
            .to_bytes();
            let mut s = ProgressKeeper::new(run).start(&m, 0, 600.0, &here, Some(&bytes));
            assert_eq!(s.kind, StartKind::Persisted);
            assert_eq!(leg(&s.agent), right, "from progress at ({e}, {n})");
            let c = course(&mut s.agent);
            assert!(
                (c - course_to(&here, right)).abs() < 1e-9,
                "from progress at ({e}, {n}): {c}"
            );
            // The two legs head well apart: the nearest one is the wrong way.
            let apart = (course_to(&here, right) - course_to(&here, nearest)).rem_euclid(360.0);
            assert!((60.0..=300.0).contains(&apart), "{apart}");
        }
    }
}
