//! The world step, pure: every simulated vehicle (its dynamics and autopilot) and the
//! water between the modems. Its phases of a control tick are [`World::nav`] (each
//! vehicle's navigation), [`World::transmit`] and [`World::deliver`] (frames on and
//! off the water) and [`World::set`] (the setpoints of the tick, then the dynamics to
//! the next tick). `shoal sim` and the `channel-sim` process drive the same world.

use shoal_core::geodesy::Origin;
use shoal_core::mission::Mission;
use shoal_core::record::LinkEvent;
use shoal_core::state::{Nav, Setpoint, SetpointMode};
use shoal_core::topics::{ModeName, NavMsg};
use shoal_core::Point;

use crate::channel::{Channel, Delivery, Frame};
use crate::vehicle::Vehicle;

#[derive(Debug, Clone)]
pub struct World {
    vehicles: Vec<Vehicle>,
    channel: Channel,
    /// Where each vehicle was at the last [`World::nav`]: where frames leave from.
    positions: Vec<Point>,
    steps: u64,
    current: (f64, f64),
    duration_s: f64,
    /// Frames offered but not yet on the water: each goes on at its own stamp.
    offered: Vec<Frame>,
    /// The mission's `[origin]`: navigation then also says where it is on the globe.
    origin: Option<Origin>,
}

/// Frames offered ahead of their stamp wait at most this many (a real-time run's
/// clocks differ by a tick or two; more is a fault, and the earliest offered goes).
const MAX_OFFERED: usize = 256;

impl World {
    pub fn new(m: &Mission) -> Self {
        World {
            vehicles: m
                .vehicles
                .iter()
                .map(|v| Vehicle::new(&v.model, &v.start, m.sim.dt_s))
                .collect(),
            channel: Channel::new(m),
            positions: m.vehicles.iter().map(|v| v.start.pos).collect(),
            steps: m.steps_per_control(),
            current: m.sim.current,
            duration_s: m.duration_s,
            offered: Vec::new(),
            origin: m.origin,
        }
    }

    /// Phase 1: every vehicle's navigation at mission time `t` (in mission order).
    pub fn nav(&mut self, t: f64, out: &mut Vec<Nav>) {
        out.clear();
        out.extend(self.vehicles.iter().map(|v| v.nav(t)));
        for (p, n) in self.positions.iter_mut().zip(out.iter()) {
            *p = n.pos;
        }
    }

    /// Phase 3 (the world's side): a frame a gateway transmits. It goes on the water at
    /// its stamp (at once, in both runtimes' lockstep; a real-time gateway's clock may
    /// run a little ahead of the world's), from where its sender is then.
    pub fn transmit(&mut self, frame: Frame) {
        if self.offered.len() == MAX_OFFERED {
            self.offered.remove(0);
        }
        self.offered.push(frame);
    }

    /// Phase 4: the frames offered with a stamp up to `t` go on the water, in stamp
    /// order, then the frames whose reception ended by `t` come off it, in arrival
    /// order. The water logs each `tx` and every loss.
    pub fn deliver(&mut self, t: f64, out: &mut Vec<Delivery>, events: &mut Vec<LinkEvent>) {
        if !self.offered.is_empty() {
            self.offered
                .sort_by(|a, b| a.t_send_s.total_cmp(&b.t_send_s));
            let later = self.offered.iter().position(|f| f.t_send_s > t + 1e-9);
            let due: Vec<Frame> = self
                .offered
                .drain(..later.unwrap_or(self.offered.len()))
                .collect();
            for f in due {
                self.channel.transmit(f, &self.positions, events);
            }
        }
        out.clear();
        self.channel.deliver_until(t, out, events);
    }

    /// Vehicle `i`'s navigation as its frontseat publishes it: with the mode it
    /// executes and whether it stopped on an expired setpoint.
    pub fn nav_msg(&self, i: usize, nav: &Nav) -> NavMsg {
        let (mode, expired) = self.vehicles[i].autopilot();
        NavMsg {
            autopilot: Some(match mode {
                SetpointMode::Track => ModeName::Track,
                SetpointMode::Hold(_) => ModeName::Hold,
                SetpointMode::Stop => ModeName::Stop,
            }),
            setpoint_expired: expired,
            ..NavMsg::located(nav, self.origin.as_ref())
        }
    }

    /// Phase 7 at mission time `t`: each vehicle's new setpoint goes to its autopilot
    /// (`None`: none came; the autopilot keeps its last one, as a real one does when its
    /// backseat is silent, a `track` one until it expires), the frontseats decide what
    /// they do by themselves (see `Vehicle::frontseat`), then the dynamics advance one
    /// control period.
    pub fn set(&mut self, t: f64, setpoints: &[Option<Setpoint>]) {
        for (v, s) in self.vehicles.iter_mut().zip(setpoints) {
            if let Some(s) = s {
                v.apply(s);
            }
        }
        for v in self.vehicles.iter_mut() {
            v.frontseat(t);
        }
        for _ in 0..self.steps {
            for v in self.vehicles.iter_mut() {
                v.step(self.current);
            }
        }
    }

    /// The end of the mission: frames still in the water are lost `in-flight`.
    pub fn finish(&mut self, events: &mut Vec<LinkEvent>) {
        self.channel.finish(self.duration_s, events);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_core::Point;

    fn mission(origin: &str) -> Mission {
        Mission::parse(&format!(
            r#"
name = "t"
duration_s = 100.0
{origin}
[[vehicle]]
id = "auv1"
role = "leader"
start = {{ e = 0.0, n = 0.0, heading_deg = 90.0 }}
speed_mps = 1.5
waypoints = [[10000.0, 0.0]]
"#
        ))
        .unwrap()
    }

    #[test]
    fn navigation_says_where_it_is_on_the_globe_to_a_centimetre_over_10_km() {
        let m = mission("[origin]\nlat_deg = 46.5\nlon_deg = 6.63");
        let origin = m.origin.unwrap();
        let world = World::new(&m);
        for k in 0..=100 {
            let a = k as f64 * 0.37;
            let d = 100.0 * k as f64;
            let nav = Nav {
                t_s: k as f64,
                pos: Point::new(d * a.sin(), d * a.cos()),
                heading: 0.0,
                speed_mps: 1.5,
            };
            let msg = world.nav_msg(0, &nav);
            // As the bus carries it: JSON.
            let json = serde_json::to_string(&msg).unwrap();
            let back: NavMsg = serde_json::from_str(&json).unwrap();
            let (lat, lon) = (back.lat_deg.unwrap(), back.lon_deg.unwrap());
            let q = origin.to_local(lat, lon);
            let local = Point::new(back.e_m, back.n_m);
            assert!(
                q.distance(local) < 0.01,
                "{d} m out: {local:?} against {q:?}"
            );
        }
        // Without an origin the payload is as it was: no latitude, no longitude.
        let plain = World::new(&mission("")).nav_msg(
            0,
            &Nav {
                t_s: 0.0,
                pos: Point::new(5.0, 5.0),
                heading: 0.0,
                speed_mps: 1.0,
            },
        );
        let v = serde_json::to_value(plain).unwrap();
        assert!(
            v.get("lat_deg").is_none() && v.get("lon_deg").is_none(),
            "{v}"
        );
    }
}
