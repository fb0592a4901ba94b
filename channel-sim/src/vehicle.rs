//! The vehicle model and its autopilot (the frontseat): 3-DOF horizontal kinematics,
//! a first-order Nomoto yaw response to a limited rudder, a PID on the wrapped heading
//! error driving the rudder, a first-order surge lag towards the commanded speed, and
//! an optional uniform water current.

use shoal_core::geometry::{wrap_2pi, wrap_pi};
use shoal_core::mission::{Start, VehicleModel};
use shoal_core::state::Nav;
use shoal_core::Point;

#[derive(Debug, Clone)]
pub struct Vehicle {
    m: VehicleModel,
    dt: f64,
    rudder_max: f64,
    /// exp(-dt / T) and exp(-dt / tau): the exact discrete first-order responses.
    yaw_decay: f64,
    surge_decay: f64,
    pos: Point,
    heading: f64,
    yaw_rate: f64,
    speed: f64,
    integral: f64,
    cmd_heading: f64,
    cmd_speed: f64,
}

impl Vehicle {
    /// A vehicle at its start, stepping by `dt` seconds, holding its start heading and
    /// speed until it is commanded otherwise.
    pub fn new(model: &VehicleModel, start: &Start, dt: f64) -> Self {
        let speed = start.speed_mps.clamp(0.0, model.speed_max_mps);
        Self {
            m: model.clone(),
            dt,
            rudder_max: model.rudder_max_deg.to_radians(),
            yaw_decay: (-dt / model.nomoto_t_s).exp(),
            surge_decay: (-dt / model.surge_tau_s).exp(),
            pos: start.pos,
            heading: wrap_2pi(start.heading),
            yaw_rate: 0.0,
            speed,
            integral: 0.0,
            cmd_heading: wrap_2pi(start.heading),
            cmd_speed: speed,
        }
    }

    /// New autopilot setpoints (compass radians, m/s). Kept until the next command, as
    /// a real autopilot keeps its last setpoint when the backseat falls silent.
    pub fn command(&mut self, heading: f64, speed_mps: f64) {
        self.cmd_heading = wrap_2pi(heading);
        self.cmd_speed = speed_mps.clamp(0.0, self.m.speed_max_mps);
    }

    /// Advances the vehicle by one `dt` in a current of `(east, north)` m/s.
    pub fn step(&mut self, current: (f64, f64)) {
        let dt = self.dt;
        // Heading PID on the wrapped error, derivative on the measured yaw rate.
        let err = wrap_pi(self.cmd_heading - self.heading);
        let unsat = self.m.heading_kp * err + self.m.heading_ki * self.integral
            - self.m.heading_kd * self.yaw_rate;
        let rudder = unsat.clamp(-self.rudder_max, self.rudder_max);
        // Anti-windup: integrate only while the rudder is not saturated.
        if unsat == rudder {
            self.integral += err * dt;
        }
        // Nomoto: T r' + r = K delta, exact for a rudder held over the step.
        let r_ss = self.m.nomoto_k_per_s * rudder;
        let r_next = r_ss + (self.yaw_rate - r_ss) * self.yaw_decay;
        self.heading = wrap_2pi(self.heading + 0.5 * (self.yaw_rate + r_next) * dt);
        self.yaw_rate = r_next;
        // Surge lag.
        let u_next = self.cmd_speed + (self.speed - self.cmd_speed) * self.surge_decay;
        let u = 0.5 * (self.speed + u_next);
        self.speed = u_next;
        let (s, c) = self.heading.sin_cos();
        self.pos = Point::new(
            self.pos.e + (u * s + current.0) * dt,
            self.pos.n + (u * c + current.1) * dt,
        );
    }

    pub fn nav(&self, t_s: f64) -> Nav {
        Nav {
            t_s,
            pos: self.pos,
            heading: self.heading,
            speed_mps: self.speed,
        }
    }

    pub fn pos(&self) -> Point {
        self.pos
    }

    pub fn yaw_rate(&self) -> f64 {
        self.yaw_rate
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn start(heading_deg: f64, speed: f64) -> Start {
        Start {
            pos: Point::new(0.0, 0.0),
            heading: heading_deg.to_radians(),
            speed_mps: speed,
        }
    }

    #[test]
    fn goes_straight_at_its_speed() {
        let mut v = Vehicle::new(&VehicleModel::default(), &start(90.0, 1.5), 0.05);
        for _ in 0..200 {
            v.step((0.0, 0.0));
        }
        let p = v.pos();
        assert!((p.e - 15.0).abs() < 1e-9 && p.n.abs() < 1e-9, "{p:?}");
    }

    #[test]
    fn turn_rate_is_bounded_by_the_rudder() {
        let m = VehicleModel::default();
        let mut v = Vehicle::new(&m, &start(0.0, 1.5), 0.05);
        v.command(180f64.to_radians(), 1.5);
        let mut max_rate: f64 = 0.0;
        for _ in 0..2000 {
            v.step((0.0, 0.0));
            max_rate = max_rate.max(v.yaw_rate().abs());
        }
        let bound = m.nomoto_k_per_s * m.rudder_max_deg.to_radians();
        assert!(max_rate <= bound + 1e-12, "{max_rate} > {bound}");
        assert!(
            max_rate > 0.95 * bound,
            "saturates in a large turn: {max_rate}"
        );
        let h = v.nav(0.0).heading.to_degrees();
        assert!(
            (h - 180.0).abs() < 0.5,
            "settles on the commanded heading: {h}"
        );
    }

    #[test]
    fn takes_the_short_way_round() {
        let mut v = Vehicle::new(&VehicleModel::default(), &start(350.0, 1.0), 0.05);
        v.command(10f64.to_radians(), 1.0);
        v.step((0.0, 0.0));
        v.step((0.0, 0.0));
        assert!(v.yaw_rate() > 0.0, "turns clockwise through north");
    }

    #[test]
    fn surge_follows_a_first_order_lag_within_limits() {
        let m = VehicleModel::default();
        let mut v = Vehicle::new(&m, &start(0.0, 0.0), 0.05);
        v.command(0.0, 9.0);
        // After one time constant (5 s): 63 % of the way to the 2.5 m/s limit.
        for _ in 0..100 {
            v.step((0.0, 0.0));
        }
        let u = v.nav(5.0).speed_mps;
        assert!((u - 2.5 * (1.0 - (-1f64).exp())).abs() < 1e-9, "{u}");
        v.command(0.0, -3.0);
        for _ in 0..2000 {
            v.step((0.0, 0.0));
        }
        assert!(v.nav(0.0).speed_mps >= 0.0);
    }

    #[test]
    fn current_drifts_the_vehicle() {
        let mut v = Vehicle::new(&VehicleModel::default(), &start(0.0, 0.0), 0.05);
        for _ in 0..20 {
            v.step((0.1, 0.0));
        }
        assert!((v.pos().e - 0.1).abs() < 1e-9);
    }
}
