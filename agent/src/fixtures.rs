//! Test missions shared by the crate's unit tests.

/// A leader east 300 m then north, a follower 20 m behind and 30 m to port of it, and a
/// second follower the same behind the first (with a 50 s leader timeout).
pub(crate) const CHAIN_3: &str = r#"
name = "t"
duration_s = 100.0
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
[[vehicle]]
id = "auv3"
role = "follower"
leader = "auv2"
start = { e = -40.0, n = 60.0, heading_deg = 90.0 }
offset = { x = -20.0, y = -30.0 }
guidance = { law = "paper" }
predictor = "dead-reckoning"
leader_timeout_s = 50.0
"#;
