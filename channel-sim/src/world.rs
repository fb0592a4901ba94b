//! The world step, pure: every simulated vehicle (its dynamics and autopilot) and the
//! water between the modems. Its phases of a control tick are [`World::nav`] (each
//! vehicle's navigation), [`World::transmit`] and [`World::deliver`] (frames on and
//! off the water) and [`World::set`] (the setpoints of the tick, then the dynamics to
//! the next tick). `shoal sim` and the `channel-sim` process drive the same world.
//!
//! The world keeps each vehicle's true state; what it hands the agents on `nav` is what
//! the vehicle's navigation system reports (`crate::navigation`), and the water carries
//! sound between the true positions. A frontseat steers by its own compass: a `track`
//! heading is held as the compass reads it, so a compass bias turns the true track.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shoal_core::fixed::round;
use shoal_core::geodesy::Origin;
use shoal_core::mission::{Mission, VehicleModel};
use shoal_core::record::LinkEvent;
use shoal_core::seed::link_stream;
use shoal_core::state::{Nav, Setpoint, SetpointMode};
use shoal_core::topics::NavMsg;
use shoal_core::Point;

use crate::channel::{Channel, Delivery, Frame};
use crate::navigation::Navigation;
use crate::timing::Timing;
use crate::vehicle::Vehicle;

#[derive(Debug, Clone)]
pub struct World {
    vehicles: Vec<Vehicle>,
    /// Each vehicle's navigation system.
    navigation: Vec<Navigation>,
    channel: Channel,
    /// Where each vehicle truly was at the last [`World::nav`], and at what depth: where
    /// frames leave from.
    positions: Vec<Point>,
    depths: Vec<f64>,
    /// Each vehicle's true navigation at the last [`World::nav`].
    truth: Vec<Nav>,
    steps: u64,
    sim: shoal_core::mission::SimConfig,
    duration_s: f64,
    /// Frames offered but not yet on the water: each goes on at its own stamp.
    offered: Vec<Frame>,
    /// The mission's `[origin]`: navigation then also says where it is on the globe.
    origin: Option<Origin>,
    /// The clocks, the true sound speed and the modems' timing (only where frames give
    /// ranges).
    timing: Option<Timing>,
    /// Per vehicle: `Some` for an external one (`external = true`), its newest `nav` as
    /// [`World::place`] gave it (`None` inside before the first: where it starts).
    external: Vec<Option<Option<Nav>>>,
}

/// Frames offered ahead of their stamp wait at most this many (a real-time run's
/// clocks differ by a tick or two; more is a fault, and the earliest offered goes).
const MAX_OFFERED: usize = 256;

/// Vehicle `v`'s true model: its mission model with `[sim] model_mismatch` applied, a
/// seeded factor in `[1 - m, 1 + m]` for each of Nomoto K and T, the surge lag and the
/// top speed (its agent keeps the mission's model). Exactly the model when m is 0.
pub fn true_model(m: &Mission, v: &shoal_core::mission::Vehicle) -> VehicleModel {
    let mm = m.sim.model_mismatch;
    let mut model = v.model.clone();
    if mm > 0.0 {
        let mut rng =
            ChaCha8Rng::seed_from_u64(link_stream(m.seed, "model-mismatch", &v.id, &v.id));
        let mut factor = || 1.0 + mm * (2.0 * rng.random::<f64>() - 1.0);
        model.nomoto_k_per_s *= factor();
        model.nomoto_t_s *= factor();
        model.surge_tau_s *= factor();
        model.speed_max_mps *= factor();
    }
    model
}

impl World {
    pub fn new(m: &Mission) -> Self {
        World {
            vehicles: m
                .vehicles
                .iter()
                .enumerate()
                .map(|(i, v)| {
                    Vehicle::new(&true_model(m, v), &v.start, m.sim.dt_s).at_depth(m.depth(i))
                })
                .collect(),
            navigation: m
                .vehicles
                .iter()
                .map(|v| {
                    Navigation::new(
                        &v.navigation,
                        m.seed,
                        &v.id,
                        v.start.pos,
                        v.start.heading,
                        m.sim.control_period_s,
                    )
                })
                .collect(),
            channel: Channel::new(m),
            positions: m.vehicles.iter().map(|v| v.start.pos).collect(),
            depths: (0..m.vehicles.len()).map(|i| m.depth(i)).collect(),
            truth: Vec::with_capacity(m.vehicles.len()),
            steps: m.steps_per_control(),
            sim: m.sim.clone(),
            duration_s: m.duration_s,
            offered: Vec::new(),
            origin: m.origin,
            timing: m.gives_ranges().then(|| Timing::new(m)),
            external: m
                .vehicles
                .iter()
                .map(|v| v.external.then_some(None))
                .collect(),
        }
    }

    /// Where external vehicle `i` is, as its own navigation (its bridge's `nav`) says:
    /// the world moves it not, and takes this as its true state from the next
    /// [`World::nav`] on (until the next). Ignored for a vehicle the world moves.
    pub fn place(&mut self, i: usize, nav: Nav) {
        if let Some(slot) = self.external.get_mut(i).and_then(Option::as_mut) {
            *slot = Some(nav);
        }
    }

    /// Whether vehicle `i` is external: the world neither moves it nor reports its
    /// navigation (its bridge does).
    pub fn is_external(&self, i: usize) -> bool {
        self.external[i].is_some()
    }

    /// Phase 1: every vehicle's navigation at mission time `t` (in mission order), as
    /// its navigation system reports it; [`World::truth`] has where it truly is.
    /// An external vehicle's is its newest placed `nav` (where it starts, before one).
    pub fn nav(&mut self, t: f64, out: &mut Vec<Nav>) {
        self.truth.clear();
        self.truth.extend(
            self.vehicles
                .iter()
                .zip(&self.external)
                .map(|(v, x)| match x {
                    Some(Some(placed)) => *placed,
                    _ => v.nav(t),
                }),
        );
        for ((p, z), n) in self
            .positions
            .iter_mut()
            .zip(self.depths.iter_mut())
            .zip(self.truth.iter())
        {
            *p = n.pos;
            *z = n.depth_m;
        }
        out.clear();
        out.extend(
            self.navigation
                .iter()
                .zip(&self.truth)
                .zip(&self.external)
                .map(|((nv, truth), x)| match x {
                    Some(_) => *truth,
                    None => nv.report(truth),
                }),
        );
    }

    /// Vehicle `i`'s true navigation at the last [`World::nav`], for the recorder (on
    /// `shoal/<id>/truth`); `None` when its navigation is `perfect` (its `nav` is the
    /// truth) and for an external vehicle (the world knows no better than its `nav`).
    pub fn truth(&self, i: usize) -> Option<&Nav> {
        (!self.navigation[i].is_perfect() && !self.is_external(i)).then(|| &self.truth[i])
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
                self.channel
                    .transmit(f, &self.positions, &self.depths, events);
            }
        }
        out.clear();
        self.channel.deliver_until(t, out, events);
        if let Some(timing) = &mut self.timing {
            for d in out.iter_mut() {
                let air = self.channel.airtime_s(d.frame.bytes.len());
                d.toa_s = timing.time_of_arrival(
                    d.frame.src as usize,
                    d.dst as usize,
                    d.frame.t_send_s,
                    d.slant_m,
                    air,
                );
            }
        }
    }

    /// Vehicle `i`'s navigation as its frontseat publishes it: with the mode it
    /// executes and whether it stopped on an expired setpoint. `nav` is its navigation's
    /// report ([`World::nav`]), whose stated uncertainty it carries.
    pub fn nav_msg(&self, i: usize, nav: &Nav) -> NavMsg {
        let (mode, expired) = self.vehicles[i].autopilot();
        let navigation = &self.navigation[i];
        NavMsg {
            autopilot: Some(mode.into()),
            setpoint_expired: expired,
            sd_m: (!navigation.is_perfect()).then(|| round(nav.sd_m * 1e3) / 1e3),
            ..NavMsg::located(nav, self.origin.as_ref())
        }
    }

    /// Vehicle `i`'s navigation system.
    pub fn navigation(&self, i: usize) -> &Navigation {
        &self.navigation[i]
    }

    /// Vehicle `i`'s true navigation as the recorder takes it on `shoal/<id>/truth`.
    pub fn truth_msg(&self, nav: &Nav) -> NavMsg {
        NavMsg::located(nav, self.origin.as_ref())
    }

    /// Phase 7 at mission time `t`: each vehicle's new setpoint goes to its autopilot
    /// (headings and hold points as its own navigation reads them)
    /// (`None`: none came; the autopilot keeps its last one, as a real one does when its
    /// backseat is silent, a `track` one until it expires), the frontseats decide what
    /// they do by themselves (see `Vehicle::frontseat`), then the dynamics advance one
    /// control period.
    pub fn set(&mut self, t: f64, setpoints: &[Option<Setpoint>]) {
        for (((v, s), nv), x) in self
            .vehicles
            .iter_mut()
            .zip(setpoints)
            .zip(&self.navigation)
            .zip(&self.external)
        {
            if let (Some(s), None) = (s, x) {
                // Its autopilot holds the heading as its compass reads it, and a hold
                // point where its navigation puts it.
                let mode = match s.mode {
                    SetpointMode::Hold(p) => SetpointMode::Hold(nv.to_true(p, v.pos())),
                    m => m,
                };
                v.apply(&Setpoint {
                    heading: s.heading - nv.heading_error(),
                    mode,
                    ..*s
                });
            }
        }
        for (v, _) in self
            .vehicles
            .iter_mut()
            .zip(&self.external)
            .filter(|(_, x)| x.is_none())
        {
            v.frontseat(t);
        }
        // Fixed for the run: asked once a control period, not at every vehicle's step.
        let uniform = self.sim.uniform_current();
        // Each vehicle by itself (none moves another): its dynamics over the period,
        // then its navigation's sample of what it made through the water and over
        // ground.
        let sim = &self.sim;
        let current = |p: Point| {
            if uniform {
                sim.current
            } else {
                sim.current_at(p)
            }
        };
        for ((v, nv), _) in self
            .vehicles
            .iter_mut()
            .zip(self.navigation.iter_mut())
            .zip(&self.external)
            .filter(|(_, x)| x.is_none())
        {
            if nv.is_perfect() {
                for _ in 0..self.steps {
                    v.step(current(v.pos()));
                }
                continue;
            }
            let start = v.pos();
            let mut water = (0.0, 0.0);
            for _ in 0..self.steps {
                let w = v.step(current(v.pos()));
                water = (water.0 + w.0, water.1 + w.1);
            }
            let after = v.nav(0.0);
            let ground = (after.pos.e - start.e, after.pos.n - start.n);
            nv.step(after.heading, water, ground, after.pos);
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

    /// One vehicle driven east at 1.5 m/s for `secs` with navigation `nav` (a TOML inline
    /// table's fields), seed `seed`: every tick's (true position, belief, stated sd),
    /// and the world.
    fn drive(nav: &str, seed: u64, secs: f64) -> (Vec<(Point, Point, f64)>, World) {
        drive_in(nav, seed, secs, (0.0, 0.0))
    }

    /// [`drive`] in a current of `(east, north)` m/s.
    fn drive_in(
        nav: &str,
        seed: u64,
        secs: f64,
        current: (f64, f64),
    ) -> (Vec<(Point, Point, f64)>, World) {
        drive_sim(
            nav,
            seed,
            secs,
            &format!("current = {{ e = {}, n = {} }}", current.0, current.1),
        )
    }

    /// [`drive`] with `sim` as the `[sim]` table's fields (the vehicle its model).
    fn drive_sim(nav: &str, seed: u64, secs: f64, sim: &str) -> (Vec<(Point, Point, f64)>, World) {
        let m = Mission::parse(&format!(
            r#"
name = "t"
duration_s = {secs}
seed = {seed}
[sim]
model_mismatch = 0.0
{sim}
[[vehicle]]
id = "auv1"
role = "leader"
start = {{ e = 0.0, n = 0.0, heading_deg = 90.0, speed_mps = 1.5 }}
speed_mps = 1.5
waypoints = [[10000.0, 0.0]]
navigation = {{ {nav} }}
"#
        ))
        .unwrap();
        let mut world = World::new(&m);
        let mut navs = Vec::new();
        let mut out = Vec::new();
        for k in 0..m.control_ticks() {
            let t = m.tick_time(k);
            world.nav(t, &mut navs);
            // The world's own truth (its `truth` key is only for imperfect navigation).
            let truth = world.positions[0];
            out.push((truth, navs[0].pos, world.navigation(0).sd_m()));
            let sp = Setpoint {
                t_s: t,
                heading: 90f64.to_radians(),
                speed_mps: 1.5,
                mode: SetpointMode::Track,
                valid_until_s: t + 5.0,
                depth_m: 0.0,
            };
            world.set(t, &[Some(sp)]);
        }
        (out, world)
    }

    #[test]
    fn an_external_vehicle_is_where_its_nav_says_moved_by_nothing_and_carries_sound_from_there() {
        let m = Mission::parse(
            r#"
name = "t"
duration_s = 100.0
[channel]
kind = "acoustic"
loss_rate = 0.0
[[vehicle]]
id = "auv1"
role = "leader"
start = { e = 0.0, n = 0.0, heading_deg = 90.0, speed_mps = 1.5 }
speed_mps = 1.5
waypoints = [[10000.0, 0.0]]
[[vehicle]]
id = "auv2"
role = "follower"
external = true
leader = "auv1"
offset = { x = -50.0, y = 0.0 }
start = { e = -50.0, n = 0.0, heading_deg = 90.0, speed_mps = 1.5 }
navigation = { kind = "compass" }
"#,
        )
        .unwrap();
        let mut world = World::new(&m);
        assert!(world.is_external(1) && !world.is_external(0));
        let mut navs = Vec::new();
        let track = |t: f64| Setpoint {
            t_s: t,
            heading: 90f64.to_radians(),
            speed_mps: 1.5,
            mode: SetpointMode::Track,
            valid_until_s: t + 5.0,
            depth_m: 0.0,
        };
        // Before its first nav it is where it starts.
        world.nav(0.0, &mut navs);
        assert_eq!(navs[1].pos, Point::new(-50.0, 0.0));
        world.set(0.0, &[Some(track(0.0)), Some(track(0.0))]);
        let placed = Nav {
            t_s: 1.0,
            pos: Point::new(0.0, 400.0),
            heading: 0.3,
            speed_mps: 0.7,
            sd_m: 2.0,
            depth_m: 0.0,
        };
        world.place(1, placed);
        world.nav(1.0, &mut navs);
        // Its nav is what its bridge said, not the world's report of a compass, and
        // the world has no truth of it to publish.
        assert_eq!(navs[1], placed);
        assert!(world.truth(1).is_none());
        assert!(
            world.positions[0].e > 0.1,
            "the simulated leader moves: {:?}",
            world.positions[0]
        );
        // A frame from the leader crosses the distance to where the nav put it.
        world.transmit(Frame {
            src: 0,
            dst: None,
            kind: shoal_core::record::FrameKind::State,
            seq: 1,
            t_send_s: 1.0,
            slot: 0,
            bytes: vec![0; 8],
        });
        let (mut out, mut events) = (Vec::new(), Vec::new());
        let mut heard = None;
        for k in 1..200 {
            let t = 1.0 + k as f64 * 0.1;
            world.deliver(t, &mut out, &mut events);
            if let Some(d) = out.iter().find(|d| d.dst == 1) {
                heard = Some(d.slant_m);
                break;
            }
        }
        let slant =
            heard.unwrap_or_else(|| panic!("the frame reached the external vehicle: {events:?}"));
        let want = world.positions[0].distance(placed.pos);
        assert!((slant - want).abs() < 1.0, "slant {slant} m, want {want} m");
        // Setpoints move the simulated vehicle only.
        for k in 1..50 {
            let t = k as f64;
            world.set(t, &[Some(track(t)), Some(track(t))]);
        }
        world.nav(50.0, &mut navs);
        assert_eq!(navs[1], placed);
    }

    /// Only the named errors: every other spread 0.
    const QUIET: &str = "start_fix_sd_m = 0.0, heading_bias_sd_deg = 0.0, heading_drift_sd_deg = 0.0, heading_noise_sd_deg = 0.0, speed_scale_sd = 0.0, speed_noise_sd_mps = 0.0, dvl_noise_sd_mps = 0.0, dvl_scale_sd = 0.0";

    fn only(kind: &str, errors: &str) -> String {
        let mut fields: Vec<String> = QUIET
            .split(", ")
            .filter(|f| !errors.contains(f.split(" =").next().unwrap()))
            .map(String::from)
            .collect();
        fields.push(format!("kind = \"{kind}\""));
        if !errors.is_empty() {
            fields.push(errors.to_string());
        }
        fields.join(", ")
    }

    fn run_m(track: &[(Point, Point, f64)]) -> f64 {
        track.windows(2).map(|w| w[0].0.distance(w[1].0)).sum()
    }

    #[test]
    fn a_heading_bias_alone_drifts_sin_b_of_the_distance_run() {
        for seed in 1..=4 {
            let (track, world) = drive(&only("compass", "heading_bias_sd_deg = 2.0"), seed, 1000.0);
            let b = world.navigation(0).heading_bias();
            let (truth, belief, _) = *track.last().unwrap();
            let want = b.abs().sin() * run_m(&track);
            let got = truth.distance(belief);
            assert!(
                b.abs() > 1e-3,
                "seed {seed}: a bias of {b} rad tests nothing"
            );
            assert!(
                (got - want).abs() <= 0.05 * want,
                "seed {seed}: {got:.2} m off, sin(b) d = {want:.2} m"
            );
            // The vehicle flies off its believed course, which is the commanded one.
            assert!(
                belief.n.abs() < 0.5,
                "seed {seed}: it believes it is at {belief:?}"
            );
        }
    }

    #[test]
    fn a_speed_scale_error_alone_drifts_s_of_the_distance_run() {
        for seed in 1..=4 {
            let (track, world) = drive(&only("compass", "speed_scale_sd = 0.05"), seed, 1000.0);
            let s = world.navigation(0).speed_scale();
            let (truth, belief, _) = *track.last().unwrap();
            let want = s.abs() * run_m(&track);
            let got = truth.distance(belief);
            assert!(
                s.abs() > 1e-3,
                "seed {seed}: a scale error of {s} tests nothing"
            );
            assert!(
                (got - want).abs() <= 0.05 * want,
                "seed {seed}: {got:.2} m off, s d = {want:.2} m"
            );
        }
    }

    #[test]
    fn a_current_that_grows_across_the_area_drifts_a_vehicle_by_where_it_is() {
        // The north current grows by 0.1 m/s per km east; eastbound at 1.5 m/s for
        // 1000 s, the drift north is 0.1 * 1.5 * t^2 / 2000 = 75 m.
        let (track, _) = drive_sim(
            "kind = \"perfect\"",
            1,
            1000.0,
            "current_gradient = { dn_de = 0.1 }",
        );
        let (truth, _, _) = *track.last().unwrap();
        assert!((truth.n - 75.0).abs() < 0.05 * 75.0, "{truth:?}");
        let (uniform, _) = drive_sim("kind = \"perfect\"", 1, 1000.0, "");
        assert!(uniform.last().unwrap().0.n.abs() < 1e-6);
    }

    #[test]
    fn an_unsensed_current_drifts_a_compass_navigation_and_not_a_dvl() {
        let with_current = |kind: &str| {
            let (track, _) = drive_in(&only(kind, ""), 1, 1000.0, (0.0, 0.1));
            let (truth, belief, _) = *track.last().unwrap();
            truth.distance(belief)
        };
        // 0.1 m/s for 1000 s: 100 m unseen by the compass, none by the DVL.
        assert!((with_current("compass") - 100.0).abs() < 1.0);
        assert!(with_current("dvl") < 0.01);
    }

    #[test]
    fn a_gps_navigation_stays_within_three_sd_and_says_so() {
        let mut within = 0;
        let mut all = 0;
        for seed in 1..=5 {
            let (track, _) = drive("kind = \"gps\"", seed, 1200.0);
            for (truth, belief, sd) in &track[10..] {
                all += 1;
                within += usize::from(truth.distance(*belief) <= 3.0 * 2.0);
                // Its stated spread is a fix's and a second's dead reckoning at most.
                assert!(*sd >= 2.0 && *sd < 2.2, "{sd}");
            }
        }
        // A 2-D normal error of 2 m per axis lies within 6 m 98.9 % of the time.
        let f = within as f64 / all as f64;
        assert!(f > 0.97, "{f}");
    }

    #[test]
    fn a_model_mismatch_draws_each_vehicles_own_factors_within_its_bounds() {
        let text = |m: f64| {
            format!(
                "name = \"t\"\nduration_s = 100.0\n[sim]\nmodel_mismatch = {m}\n\
                 [[vehicle]]\nid = \"a\"\nrole = \"leader\"\nstart = {{ e = 0.0, n = 0.0, heading_deg = 0.0 }}\n\
                 speed_mps = 1.0\nwaypoints = [[0.0, 100.0]]\n\
                 [[vehicle]]\nid = \"b\"\nrole = \"leader\"\nstart = {{ e = 50.0, n = 0.0, heading_deg = 0.0 }}\n\
                 speed_mps = 1.0\nwaypoints = [[50.0, 100.0]]\n"
            )
        };
        let m = Mission::parse(&text(0.1)).unwrap();
        let nominal = VehicleModel::default();
        let factors = |v: &VehicleModel| {
            [
                v.nomoto_k_per_s / nominal.nomoto_k_per_s,
                v.nomoto_t_s / nominal.nomoto_t_s,
                v.surge_tau_s / nominal.surge_tau_s,
                v.speed_max_mps / nominal.speed_max_mps,
            ]
        };
        let (a, b) = (
            factors(&true_model(&m, &m.vehicles[0])),
            factors(&true_model(&m, &m.vehicles[1])),
        );
        for f in a.iter().chain(&b) {
            assert!((0.9..=1.1).contains(f) && *f != 1.0, "{f}");
        }
        assert_ne!(a, b, "each vehicle draws its own");
        // The agents keep the mission's model; none at all without a mismatch.
        assert_eq!(m.vehicles[0].model, nominal);
        let m0 = Mission::parse(&text(0.0)).unwrap();
        assert_eq!(true_model(&m0, &m0.vehicles[0]), nominal);
    }

    #[test]
    fn perfect_navigation_is_the_truth_and_states_no_uncertainty() {
        let (track, world) = drive("kind = \"perfect\"", 1, 100.0);
        assert!(world.truth(0).is_none());
        for (truth, belief, sd) in track {
            assert_eq!((truth, sd), (belief, 0.0));
        }
    }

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
                sd_m: 0.0,
                depth_m: 0.0,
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
                sd_m: 0.0,
                depth_m: 0.0,
            },
        );
        let v = serde_json::to_value(plain).unwrap();
        assert!(
            v.get("lat_deg").is_none() && v.get("lon_deg").is_none(),
            "{v}"
        );
    }
}
