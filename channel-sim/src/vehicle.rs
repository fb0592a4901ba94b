//! The vehicle model and its autopilot (the frontseat): 3-DOF horizontal kinematics,
//! a first-order Nomoto yaw response to a limited rudder, a PID on the wrapped heading
//! error driving the rudder, a first-order surge lag towards the commanded speed, an
//! optional uniform water current, and a first-order depth response with a limited
//! vertical speed (decoupled from the horizontal motion, as a small AUV's depth loop
//! on its elevators nearly is).

use shoal_core::geometry::{wrap_2pi, wrap_pi};
use shoal_core::mission::{Start, VehicleModel};
use shoal_core::state::{Nav, Setpoint, SetpointMode};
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
    depth: f64,
    cmd_depth: f64,
    depth_decay: f64,
    integral: f64,
    cmd_heading: f64,
    cmd_speed: f64,
    /// What the autopilot executes, and until when a `track` setpoint holds.
    mode: SetpointMode,
    valid_until_s: f64,
    /// It stopped because its `track` setpoint expired (until a new setpoint comes).
    expired: bool,
}

pub use shoal_core::state::{HOLD_RADIUS_M, HOLD_SPEED_MPS};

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
            depth: 0.0,
            cmd_depth: 0.0,
            depth_decay: (-dt / model.depth_tau_s).exp(),
            integral: 0.0,
            cmd_heading: wrap_2pi(start.heading),
            cmd_speed: speed,
            // Until its agent's first setpoint: its start heading and speed.
            mode: SetpointMode::Track,
            valid_until_s: f64::INFINITY,
            expired: false,
        }
    }

    /// This vehicle starting at `depth_m` and holding it until commanded otherwise:
    /// shoal's run begins after the dive.
    pub fn at_depth(mut self, depth_m: f64) -> Self {
        self.depth = depth_m;
        self.cmd_depth = depth_m;
        self
    }

    /// A new setpoint from the backseat. Kept until the next one, as a real autopilot
    /// keeps its last setpoint when the backseat falls silent; a `track` setpoint only
    /// until its `valid_until_s`.
    pub fn apply(&mut self, sp: &Setpoint) {
        self.mode = sp.mode;
        self.valid_until_s = sp.valid_until_s;
        self.expired = false;
        self.cmd_depth = match sp.mode {
            SetpointMode::Stop => 0.0,
            _ => sp.depth_m.clamp(0.0, self.m.max_depth_m),
        };
        if sp.mode == SetpointMode::Track {
            self.command(sp.heading, sp.speed_mps);
        }
    }

    /// The frontseat's own decisions at mission time `t`, before the dynamics run: an
    /// expired `track` setpoint becomes `stop`; `hold` steers back to its point when it
    /// drifts out of `HOLD_RADIUS_M`; `stop` is zero thrust. Returns whether a setpoint
    /// expired now.
    pub fn frontseat(&mut self, t: f64) -> bool {
        let mut expired_now = false;
        if self.mode == SetpointMode::Track && t > self.valid_until_s + 1e-9 {
            self.mode = SetpointMode::Stop;
            self.expired = true;
            expired_now = true;
        }
        match self.mode {
            SetpointMode::Track => {}
            SetpointMode::Stop => {
                self.cmd_heading = self.heading;
                self.cmd_speed = 0.0;
                // Zero thrust: it rises to the surface.
                self.cmd_depth = 0.0;
            }
            SetpointMode::Hold(p) => {
                let (heading, speed) =
                    shoal_core::state::hold_command(self.pos, p, self.m.speed_max_mps);
                if let Some(h) = heading {
                    self.cmd_heading = h;
                }
                self.cmd_speed = speed;
            }
        }
        expired_now
    }

    /// What the autopilot executes, and whether it is stopped by an expiry.
    pub fn autopilot(&self) -> (SetpointMode, bool) {
        (self.mode, self.expired)
    }

    /// New autopilot setpoints (compass radians, m/s). Kept until the next command, as
    /// a real autopilot keeps its last setpoint when the backseat falls silent.
    pub fn command(&mut self, heading: f64, speed_mps: f64) {
        self.cmd_heading = wrap_2pi(heading);
        self.cmd_speed = speed_mps.clamp(0.0, self.m.speed_max_mps);
    }

    /// Advances the vehicle by one `dt` in a current of `(east, north)` m/s, and returns
    /// how far it moved through the water (m east, north).
    pub fn step(&mut self, current: (f64, f64)) -> (f64, f64) {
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
        let water = (u * s * dt, u * c * dt);
        self.pos = Point::new(
            self.pos.e + (u * s + current.0) * dt,
            self.pos.n + (u * c + current.1) * dt,
        );
        // Depth: first order towards the command, the vertical speed limited.
        let z_next = self.cmd_depth + (self.depth - self.cmd_depth) * self.depth_decay;
        let w = self.m.max_vertical_speed_mps * dt;
        self.depth = (self.depth + (z_next - self.depth).clamp(-w, w)).max(0.0);
        water
    }

    pub fn nav(&self, t_s: f64) -> Nav {
        Nav {
            t_s,
            pos: self.pos,
            heading: self.heading,
            speed_mps: self.speed,
            sd_m: 0.0,
            depth_m: self.depth,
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

    /// Runs the frontseat and the dynamics for `secs` from mission time `t0`, one
    /// control period (0.1 s) at a time; returns whether a setpoint expired meanwhile.
    fn run(v: &mut Vehicle, t0: f64, secs: f64) -> bool {
        let mut expired = false;
        for k in 0..(secs * 10.0).round() as u64 {
            expired |= v.frontseat(t0 + k as f64 * 0.1);
            for _ in 0..2 {
                v.step((0.0, 0.0));
            }
        }
        expired
    }

    fn track(t_s: f64, valid_until_s: f64) -> Setpoint {
        Setpoint {
            t_s,
            heading: 90f64.to_radians(),
            speed_mps: 1.5,
            mode: SetpointMode::Track,
            depth_m: 0.0,
            valid_until_s,
        }
    }

    #[test]
    fn an_expired_track_setpoint_becomes_stop_and_a_new_one_resumes() {
        let mut v = Vehicle::new(&VehicleModel::default(), &start(90.0, 1.5), 0.05);
        v.apply(&track(0.0, 5.0));
        assert!(!run(&mut v, 0.0, 5.0), "valid until 5 s");
        assert_eq!(v.autopilot(), (SetpointMode::Track, false));
        assert!(run(&mut v, 5.0, 30.0), "expired just after 5 s");
        assert_eq!(v.autopilot(), (SetpointMode::Stop, true));
        assert!(v.nav(35.0).speed_mps < 0.01, "zero thrust: it has stopped");
        v.apply(&track(35.0, 40.0));
        assert_eq!(v.autopilot(), (SetpointMode::Track, false));
    }

    #[test]
    fn hold_loiters_near_its_point_and_never_expires() {
        let mut v = Vehicle::new(&VehicleModel::default(), &start(90.0, 1.5), 0.05);
        let p = Point::new(30.0, 0.0);
        v.apply(&Setpoint {
            mode: SetpointMode::Hold(p),
            valid_until_s: f64::INFINITY,
            ..track(0.0, 0.0)
        });
        assert!(!run(&mut v, 0.0, 600.0));
        // It coasts past, turns back, and stays around the point.
        let mut worst: f64 = 0.0;
        for k in 0..600 {
            run(&mut v, 600.0 + k as f64, 1.0);
            worst = worst.max(v.pos().distance(p));
        }
        assert!(
            worst < 2.0 * HOLD_RADIUS_M,
            "drifted {worst} m from its hold point"
        );
        assert_eq!(v.autopilot().0, SetpointMode::Hold(p));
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
    fn depth_follows_a_first_order_response_at_a_limited_vertical_speed_and_stop_surfaces() {
        let m = VehicleModel::default();
        let mut v = Vehicle::new(&m, &start(90.0, 1.5), 0.05);
        v.apply(&Setpoint {
            depth_m: 10.0,
            ..track(0.0, f64::INFINITY)
        });
        // 10 m at 0.5 m/s: the rate limit holds it for most of the way.
        run(&mut v, 0.0, 10.0);
        let z = v.nav(10.0).depth_m;
        assert!(
            (z - 5.0).abs() < 1e-6,
            "rate-limited dive: {z} m after 10 s"
        );
        run(&mut v, 10.0, 60.0);
        assert!((v.nav(70.0).depth_m - 10.0).abs() < 0.01, "settled");
        v.apply(&Setpoint {
            mode: SetpointMode::Stop,
            depth_m: 10.0,
            ..track(70.0, f64::INFINITY)
        });
        run(&mut v, 70.0, 60.0);
        assert!(v.nav(130.0).depth_m < 0.01, "a stop surfaces");
        // Never below its rating, never above the surface.
        v.apply(&Setpoint {
            depth_m: 500.0,
            ..track(130.0, f64::INFINITY)
        });
        run(&mut v, 130.0, 600.0);
        assert!((v.nav(730.0).depth_m - m.max_depth_m).abs() < 0.01);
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
