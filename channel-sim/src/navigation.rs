//! A simulated vehicle's navigation system, pure: what it reports of where it is, and
//! the uncertainty it states, from the vehicle's true motion and seeded errors. The
//! world hands the agents this, never the truth (`[navigation]` in the mission file).
//!
//! - `perfect`: the truth, uncertainty 0.
//! - `compass`: dead reckoning through the water from a compass (a bias drawn per
//!   vehicle, a first-order Gauss-Markov drift, white noise) and a speed log (a scale
//!   error drawn per vehicle, white noise). The current is not sensed: the vehicle
//!   believes it moves as it steers.
//! - `dvl`: the same compass, and velocity over ground from a DVL (a scale error drawn
//!   per vehicle, white noise): the current is sensed.
//! - `gps`: a fix every `gps_period_s`, the truth off by a 2-D first-order Gauss-Markov
//!   error; dead reckoning by compass between fixes.
//!
//! Every kind but `perfect` starts from a fix off by `start_fix_sd_m`, and samples its
//! sensors once a control period (a navigation system's 10 Hz): the compass, and the
//! displacement the vehicle made through the water (over ground, with a DVL) since the
//! last sample, turned by the compass's error and scaled by the log's (the compass's
//! slow drift, whose time constant is minutes, takes its innovation once a second). The
//! stated uncertainty is one axis's standard deviation: the fix's, growing with the
//! distance run since and, for `compass` and for `gps` between fixes, with the time
//! since (by `current_sd_mps`, the current it cannot see); a GPS fix resets it. The
//! distance's share is the circle that holds 95 % of the error ellipse the heading
//! spread (across the track) and the scale spread (along it) make
//! ([`shoal_core::record::radius_95`]), stated as one axis: a DVL's error lies almost
//! all across its track.
//! Each vehicle's draws come from its own streams of the mission seed
//! (`core::seed::link_stream`, keyed by its id), so runs reproduce exactly.

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rand_xoshiro::Xoshiro256PlusPlus;
use shoal_core::geometry::wrap_2pi;
use shoal_core::mission::{NavKind, NavigationConfig};
use shoal_core::record::{radius_95, RADIUS_95_SD};
use shoal_core::seed::link_stream;
use shoal_core::state::Nav;
use shoal_core::Point;

/// One vehicle's navigation system.
#[derive(Debug, Clone)]
pub struct Navigation {
    kind: NavKind,
    /// The draws of each step (noise, drift, GPS error): xoshiro256++, a fifth of
    /// ChaCha8's cost a draw, for a stream no one needs to be unpredictable.
    rng: Xoshiro256PlusPlus,
    /// Where it believes it is.
    pos: Point,
    /// Per vehicle, drawn once: heading bias (rad), speed log and DVL scale errors.
    bias: f64,
    speed_scale: f64,
    dvl_scale: f64,
    /// The heading drift now (rad), its decay per update and the innovation's spread;
    /// it is updated once every `drift_every` steps (a second: the drift's time
    /// constant is minutes) and `drift_in` steps remain to the next update.
    drift: f64,
    drift_decay: f64,
    drift_sd: f64,
    drift_every: u32,
    drift_in: u32,
    /// The heading and the speed through the water measured at the last step.
    heading: f64,
    speed_mps: f64,
    noise_heading: f64,
    noise_speed: f64,
    noise_dvl: f64,
    /// The GPS error now (m, east and north), its decay per fix and innovation spread.
    gps_err: (f64, f64),
    gps_decay: f64,
    gps_sd: f64,
    gps_period_s: f64,
    /// A fix's stated spread (the error's steady one).
    gps_fix_sd: f64,
    next_fix_s: f64,
    /// The stated uncertainty: the last fix's spread, and the distance run (m) and time
    /// (s) since it.
    fix_sd: f64,
    run_m: f64,
    since_s: f64,
    /// Spread per metre run, and of the unseen current per second.
    per_m: f64,
    per_s: f64,
    dt: f64,
    t_s: f64,
}

/// A standard normal draw (the ziggurat: one 64-bit draw and no logarithm or cosine
/// but in its rare tail, where Box-Muller took both every time).
fn normal(rng: &mut impl RngCore) -> f64 {
    rng.sample(StandardNormal)
}

/// `x.sin_cos()` for the small angle a compass is off by, without the maths library's
/// range reduction: the Taylor series to the 11th and 10th powers, within 1e-14 of it
/// below a quarter radian (14°; the library's beyond).
fn sin_cos_small(x: f64) -> (f64, f64) {
    if x.abs() >= 0.25 {
        return x.sin_cos();
    }
    let x2 = x * x;
    let s = x
        * (1.0
            - x2 / 6.0
                * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0 * (1.0 - x2 / 110.0)))));
    let c = 1.0
        - x2 / 2.0 * (1.0 - x2 / 12.0 * (1.0 - x2 / 30.0 * (1.0 - x2 / 56.0 * (1.0 - x2 / 90.0))));
    (s, c)
}

impl Navigation {
    /// Vehicle `id`'s navigation, starting at true position `start` with true heading
    /// `heading` at mission time 0, sampling its sensors every `dt` seconds (the
    /// control period: a navigation system's 10 Hz).
    pub fn new(
        cfg: &NavigationConfig,
        seed: u64,
        id: &str,
        start: Point,
        heading: f64,
        dt: f64,
    ) -> Self {
        let mut once = ChaCha8Rng::seed_from_u64(link_stream(seed, "nav-errors", id, id));
        let rng = Xoshiro256PlusPlus::seed_from_u64(link_stream(seed, "nav-noise", id, id));
        let perfect = cfg.kind == NavKind::Perfect;
        // Drawn in one fixed order whatever the kind, so a kind's draws do not depend
        // on which others exist.
        let fix = (normal(&mut once), normal(&mut once));
        let bias = normal(&mut once) * cfg.heading_bias_sd_deg.to_radians();
        let speed_scale = normal(&mut once) * cfg.speed_scale_sd;
        let dvl_scale = normal(&mut once) * cfg.dvl_scale_sd;
        let drift = normal(&mut once) * cfg.heading_drift_sd_deg.to_radians();
        let gps0 = (normal(&mut once), normal(&mut once));
        let fix_sd = if perfect { 0.0 } else { cfg.start_fix_sd_m };
        let pos = Point::new(start.e + fix.0 * fix_sd, start.n + fix.1 * fix_sd);
        // The drift changes once a second (at least once a step).
        let drift_every = (1.0 / dt).round().max(1.0) as u32;
        let drift_decay = (-dt * drift_every as f64 / cfg.heading_drift_tau_s).exp();
        let drift_sd_rad = cfg.heading_drift_sd_deg.to_radians();
        let gps_decay = (-cfg.gps_period_s / cfg.gps_tau_s).exp();
        // Spread per metre run: the heading's (bias and drift) across the track, the
        // scale error's along it. Stated as one axis of a circle, the circle whose 95 %
        // radius is that ellipse's (a DVL's error lies almost all across its track: a
        // circle of the two spreads' mean square would hold only about 88 % of it).
        let heading_sd = cfg.heading_bias_sd_deg.to_radians().hypot(drift_sd_rad);
        let scale_sd = match cfg.kind {
            NavKind::Dvl => cfg.dvl_scale_sd,
            _ => cfg.speed_scale_sd,
        };
        let per_m = if perfect {
            0.0
        } else {
            radius_95(heading_sd, scale_sd) / RADIUS_95_SD
        };
        let per_s = match cfg.kind {
            NavKind::Compass | NavKind::Gps => cfg.current_sd_mps,
            NavKind::Dvl | NavKind::Perfect => 0.0,
        };
        Navigation {
            kind: cfg.kind,
            rng,
            pos,
            bias,
            speed_scale,
            dvl_scale,
            drift,
            drift_decay,
            drift_sd: drift_sd_rad * (1.0 - drift_decay * drift_decay).sqrt(),
            drift_every,
            drift_in: drift_every,
            heading: wrap_2pi(heading + bias + drift),
            speed_mps: 0.0,
            noise_heading: cfg.heading_noise_sd_deg.to_radians(),
            noise_speed: cfg.speed_noise_sd_mps,
            noise_dvl: cfg.dvl_noise_sd_mps,
            gps_err: (gps0.0 * cfg.gps_sd_m, gps0.1 * cfg.gps_sd_m),
            gps_decay,
            gps_sd: cfg.gps_sd_m * (1.0 - gps_decay * gps_decay).sqrt(),
            gps_period_s: cfg.gps_period_s,
            gps_fix_sd: cfg.gps_sd_m,
            next_fix_s: 0.0,
            fix_sd,
            run_m: 0.0,
            since_s: 0.0,
            per_m,
            per_s,
            dt,
            t_s: 0.0,
        }
    }

    pub fn is_perfect(&self) -> bool {
        self.kind == NavKind::Perfect
    }

    /// One sample of its sensors, a control period (`dt`) after the last: the vehicle
    /// moved by `water` through the water and by `ground` over ground (m east, north)
    /// and now truly heads `heading` (compass radians) at `truth`. The navigation
    /// integrates what it measured of that motion: the displacement through the water
    /// (or, with a DVL, over ground) turned by the compass's error now and scaled by
    /// its log's (or DVL's) error, with the sensors' white noise.
    pub fn step(&mut self, heading: f64, water: (f64, f64), ground: (f64, f64), truth: Point) {
        self.t_s += self.dt;
        if self.kind == NavKind::Perfect {
            self.pos = truth;
            self.heading = heading;
            return;
        }
        let dt = self.dt;
        let rng = &mut self.rng;
        self.drift_in -= 1;
        if self.drift_in == 0 {
            self.drift = self.drift * self.drift_decay + self.drift_sd * normal(rng);
            self.drift_in = self.drift_every;
        }
        let err = self.bias + self.drift + self.noise_heading * normal(rng);
        self.heading = wrap_2pi(heading + err);
        // A bearing turned by the compass's error (clockwise by `err`).
        let (s, c) = sin_cos_small(err);
        let turn = |d: (f64, f64)| (d.0 * c + d.1 * s, d.1 * c - d.0 * s);
        let through = (water.0 * water.0 + water.1 * water.1).sqrt();
        // What it measured: the displacement, the scale error of the speed it reports,
        // and the distance.
        let (d, scale, run) = match self.kind {
            NavKind::Dvl => {
                let k = 1.0 + self.dvl_scale;
                let g = turn(ground);
                let d = (
                    k * g.0 + self.noise_dvl * dt * normal(rng),
                    k * g.1 + self.noise_dvl * dt * normal(rng),
                );
                (d, self.dvl_scale, (d.0 * d.0 + d.1 * d.1).sqrt())
            }
            _ => {
                // The log's distance, along the way the vehicle went as the compass
                // has it (a vehicle that did not move logs nothing).
                let logged =
                    through * (1.0 + self.speed_scale) + self.noise_speed * dt * normal(rng);
                let w = turn(water);
                let f = if through > 0.0 { logged / through } else { 0.0 };
                // A turn keeps a length: the distance is the log's.
                ((w.0 * f, w.1 * f), self.speed_scale, (through * f).abs())
            }
        };
        self.speed_mps = through / dt * (1.0 + scale);
        self.pos = Point::new(self.pos.e + d.0, self.pos.n + d.1);
        self.run_m += run;
        self.since_s += dt;
        if self.kind == NavKind::Gps && self.t_s + 1e-9 >= self.next_fix_s {
            let rng = &mut self.rng;
            self.gps_err = (
                self.gps_err.0 * self.gps_decay + self.gps_sd * normal(rng),
                self.gps_err.1 * self.gps_decay + self.gps_sd * normal(rng),
            );
            self.pos = Point::new(truth.e + self.gps_err.0, truth.n + self.gps_err.1);
            self.next_fix_s += self.gps_period_s;
            self.fix_sd = self.gps_fix_sd;
            self.run_m = 0.0;
            self.since_s = 0.0;
        }
    }

    /// The compass's slow error now (bias and drift, rad): the frontseat holds the
    /// heading as the compass reads it, so the vehicle truly steers this much to port
    /// of what it was asked. 0 for `perfect`.
    pub fn heading_error(&self) -> f64 {
        if self.kind == NavKind::Perfect {
            0.0
        } else {
            self.bias + self.drift
        }
    }

    /// Where point `p` of its navigation's frame truly is, for a vehicle truly at
    /// `truth`: its navigation's error now taken off.
    pub fn to_true(&self, p: Point, truth: Point) -> Point {
        if self.kind == NavKind::Perfect {
            return p;
        }
        Point::new(p.e - (self.pos.e - truth.e), p.n - (self.pos.n - truth.n))
    }

    /// The heading bias drawn for this vehicle (rad; what a test of the error model
    /// compares with).
    pub fn heading_bias(&self) -> f64 {
        self.bias
    }

    /// The speed log's (or the DVL's) scale error drawn for this vehicle.
    pub fn speed_scale(&self) -> f64 {
        match self.kind {
            NavKind::Dvl => self.dvl_scale,
            _ => self.speed_scale,
        }
    }

    /// The stated uncertainty now: one axis's standard deviation (m).
    pub fn sd_m(&self) -> f64 {
        (self.fix_sd.powi(2)
            + (self.per_m * self.run_m).powi(2)
            + (self.per_s * self.since_s).powi(2))
        .sqrt()
    }

    /// What it reports at mission time `t_s` of a vehicle whose true navigation is
    /// `truth`: its position, its heading as the compass reads it and the speed through
    /// the water as its log (or DVL) reads it; the truth itself when `perfect`.
    pub fn report(&self, truth: &Nav) -> Nav {
        if self.kind == NavKind::Perfect || self.t_s == 0.0 {
            // Before its first step a vehicle is where it starts, off by its fix.
            let mut n = *truth;
            if self.kind != NavKind::Perfect {
                n.pos = self.pos;
                n.heading = self.heading;
                n.sd_m = self.sd_m();
            }
            return n;
        }
        Nav {
            t_s: truth.t_s,
            pos: self.pos,
            heading: self.heading,
            speed_mps: self.speed_mps,
            sd_m: self.sd_m(),
            // A pressure sensor: centimetres, far below what matters here.
            depth_m: truth.depth_m,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_small_angle_sine_and_cosine_are_the_librarys() {
        for k in -3000..=3000 {
            let x = k as f64 * 1e-4;
            let (s, c) = sin_cos_small(x);
            assert!(
                (s - x.sin()).abs() < 1e-14 && (c - x.cos()).abs() < 1e-14,
                "{x}"
            );
        }
        assert_eq!(sin_cos_small(1.0), 1.0f64.sin_cos());
    }
}
