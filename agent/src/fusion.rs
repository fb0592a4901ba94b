//! A vehicle's own position from its dead reckoning and the ranges it hears, pure: an
//! error-state extended Kalman filter (nalgebra) on what its navigation gets wrong.
//!
//! **The state.** The correction to the navigation's position (east, north: the truth
//! minus the navigation) and the errors that make it grow: the compass's heading bias
//! (rad), the speed log's scale error (a fraction) and, for a `compass` navigation, the
//! current it cannot see (m/s east, north). Between two navigation reports the
//! correction grows by what those errors make of the displacement the navigation
//! reported: a scale error along it, a heading bias across it, the current with the
//! time. So a range that finds the correction also finds its cause, and a bias seen
//! across one leg corrects the next leg's cross-track drift before any range sees it.
//! The errors' spreads and the heading drift's time constant are the mission's
//! `[navigation]` for the vehicle: its sensors' specifications, not its draws.
//!
//! **Update.** A range `r` to a vehicle that said it was at `b` with a stated deviation
//! `s_b` is `|x - b|` plus noise: the line of sight's unit vector is the Jacobian, and
//! the innovation's variance adds the range's own variance and the sender's `s_b^2`
//! (isotropic, so all of it lies along the line). An innovation beyond `gate` deviations
//! is an outlier (multipath: a range too long by tens of metres) and changes nothing. A
//! range corrects only along its line of sight: one partner on a straight leg leaves the
//! cross-track error as it was, and the covariance says so.
//!
//! **What it refuses.** A range to a partner whose stated deviation is not well below
//! this vehicle's own along the line of sight (see [`PARTNER_RATIO`]): two vehicles
//! that correct each other from estimates that already share their errors would grow
//! confident together and slide around their one good partner; a vehicle with a GPS
//! (or corrected by many) is a good partner, one that dead-reckons as badly is not.
//!
//! **Its two guards.** A spread across the line of sight that is large against the
//! range makes the line's direction uncertain, and the range longer than the linear
//! model thinks (an offset `p` across a line of length `d` adds about `p^2 / 2d`): that
//! share joins the range's variance, so a range in poor geometry moves the estimate
//! little. And three outliers in a row ([`OUTLIER_RUN`]) mean the estimate, not the
//! water, is wrong: a filter that had grown sure of a wrong position would otherwise
//! reject every true range after it; it starts again from the navigation, whose
//! stated uncertainty is honest.
//!
//! Until a range is used the estimate is the navigation's, to the bit, with the
//! navigation's stated uncertainty. Which vehicles run the filter at all is
//! `Mission::fuses_ranges`: those that dead-reckon, in a fleet with a GPS or `perfect`
//! vehicle to range to, where the filter corrects against the truth ([`OwnFix::new`]);
//! or followers in a fleet without one, where it corrects in the formation's frame, its
//! top leader's navigation ([`OwnFix::in_formation_frame`]; the agent gives that
//! leader's stated position the deviation `FRAME_SD_M`).

use nalgebra::{SMatrix, SVector};
use shoal_core::mission::{NavKind, NavigationConfig};
use shoal_core::record::{radius_95_fast, RADIUS_95_SD};
use shoal_core::Point;

/// A range is used only when its partner's stated deviation is at most this fraction of
/// the estimate's own along the line of sight.
pub const PARTNER_RATIO: f64 = 0.5;

/// This many outliers in a row restart the filter from the navigation (one range in
/// twenty is multipath at most; three in a row is the estimate gone wrong).
pub const OUTLIER_RUN: u32 = 3;

pub use shoal_core::state::RangeUse;

/// The heading bias and scale error wander by their spread in this time (s).
const WANDER_S: f64 = 1800.0;

const N: usize = 7;
type Mat = SMatrix<f64, N, N>;
type Vec7 = SVector<f64, N>;

/// The filter.
#[derive(Debug, Clone)]
pub struct OwnFix {
    /// The state: correction (m east, north), heading bias (rad), scale error, current
    /// (m/s east, north); and its covariance.
    x: Vec7,
    p: Mat,
    /// The last navigation report: when, its position and its stated deviation.
    last: Option<(f64, Point, f64)>,
    /// An innovation beyond this many deviations is an outlier.
    gate: f64,
    /// Whether a range has been used.
    corrected: bool,
    /// Outliers in a row.
    outlier_run: u32,
    /// The model: the start fix's spread (m), the heading bias's spread (rad), the
    /// drift's (rad) and its time constant (s), the scale's spread, the current's
    /// spread (m/s; 0 when the navigation sees it) and how fast it changes (m^2/s^3),
    /// and the position's white noise per metre run (m^2/m).
    start_sd: f64,
    heading_sd: f64,
    drift_sd: f64,
    drift_tau_s: f64,
    /// The drift's decay over the last interval, and that interval (s).
    drift_decay: f64,
    drift_dt: f64,
    scale_sd: f64,
    current_sd: f64,
    current_q: f64,
    walk_per_m: f64,
}

impl OwnFix {
    /// The filter of a vehicle whose navigation `nav` describes (a `compass` or `dvl`
    /// one: a GPS fixes itself and a `perfect` one knows), rejecting innovations beyond
    /// `gate` standard deviations.
    pub fn new(nav: &NavigationConfig, gate: f64) -> Self {
        let drift = nav.heading_drift_sd_deg.to_radians();
        let scale_sd = match nav.kind {
            NavKind::Dvl => nav.dvl_scale_sd,
            _ => nav.speed_scale_sd,
        };
        let current_sd = match nav.kind {
            NavKind::Compass | NavKind::Gps => nav.current_sd_mps,
            NavKind::Dvl | NavKind::Perfect => 0.0,
        };
        let mut f = OwnFix {
            x: Vec7::zeros(),
            p: Mat::zeros(),
            last: None,
            gate,
            corrected: false,
            outlier_run: 0,
            start_sd: nav.start_fix_sd_m,
            heading_sd: nav.heading_bias_sd_deg.to_radians(),
            drift_sd: drift,
            drift_tau_s: nav.heading_drift_tau_s.max(1.0),
            drift_decay: 1.0,
            drift_dt: 0.0,
            scale_sd,
            current_sd,
            // The current changes over the area and the hours: by its spread in an hour.
            current_q: current_sd * current_sd / 3600.0,
            // The heading noise across each metre and the speed noise along it, as a
            // random walk (small: the sensors' white noise averages fast).
            walk_per_m: (nav.heading_noise_sd_deg.to_radians().powi(2)
                + (nav.speed_noise_sd_mps / 1.5).powi(2))
                * 0.1,
        };
        f.reset();
        f
    }

    /// The filter of a follower in a fleet without an anchor, correcting its position in
    /// its formation's frame, its top leader's navigation
    /// (`shoal_core::mission::Mission::formation_frame`): what it corrects is its own
    /// navigation's error less the top leader's, which flies the same headings at the
    /// same speed, so the heading bias, scale error and drift are the differences of
    /// two vehicles' (their spreads times the square root of two), and the current,
    /// which carries both alike and which neither sees, is no error in that frame.
    pub fn in_formation_frame(nav: &NavigationConfig, gate: f64) -> Self {
        let mut f = Self::new(nav, gate);
        let r2 = std::f64::consts::SQRT_2;
        f.heading_sd *= r2;
        f.drift_sd *= r2;
        f.scale_sd *= r2;
        f.walk_per_m *= 2.0;
        f.current_sd = 0.0;
        f.current_q = 0.0;
        f.reset();
        f
    }

    /// From the navigation as it is now: its position, its stated deviation, the errors'
    /// priors.
    fn restart(&mut self) {
        let sd = self.last.map_or(self.start_sd, |(_, _, sd)| sd);
        self.reset_to(sd);
    }

    fn reset(&mut self) {
        self.reset_to(self.start_sd);
    }

    fn reset_to(&mut self, sd: f64) {
        self.x = Vec7::zeros();
        self.outlier_run = 0;
        let d = [
            sd * sd,
            sd * sd,
            self.heading_sd.powi(2),
            self.scale_sd.powi(2),
            self.current_sd.powi(2),
            self.current_sd.powi(2),
            self.drift_sd.powi(2),
        ];
        self.p = Mat::from_diagonal(&Vec7::from_row_slice(&d));
        self.corrected = false;
    }

    /// A navigation report at mission time `t_s`: its position and its stated deviation
    /// (one axis, m). A report that states less than the one before (a fix) starts the
    /// filter again from it.
    pub fn navigation(&mut self, t_s: f64, pos: Point, sd_m: f64) {
        match self.last {
            Some((t0, p0, prev_sd)) if sd_m >= prev_sd => {
                let dt = (t_s - t0).max(0.0);
                let (de, dn) = (pos.e - p0.e, pos.n - p0.n);
                // The correction grows by -s d - b perp(d) + c dt, where d is the
                // displacement the navigation reported and perp(d) = (dn, -de) is it
                // turned a right angle clockwise (what a heading bias does to it).
                let mut f = Mat::identity();
                f[(0, 2)] = -dn;
                f[(1, 2)] = de;
                f[(0, 3)] = -de;
                f[(1, 3)] = -dn;
                f[(0, 4)] = dt;
                f[(1, 5)] = dt;
                f[(0, 6)] = -dn;
                f[(1, 6)] = de;
                if dt != self.drift_dt {
                    self.drift_dt = dt;
                    self.drift_decay = (-dt / self.drift_tau_s).exp();
                }
                f[(6, 6)] = self.drift_decay;
                self.x = f * self.x;
                self.p = f * self.p * f.transpose();
                let walk = self.walk_per_m * de.hypot(dn);
                self.p[(0, 0)] += walk;
                self.p[(1, 1)] += walk;
                self.p[(6, 6)] += self.drift_sd.powi(2) * (1.0 - self.drift_decay.powi(2));
                // The bias and scale are not quite constant either (temperature, trim,
                // the magnetic field over the area): they wander by their spread in
                // half an hour. Without it the filter grew surer of them than the
                // water allows (0.84 of its samples within its 95 % radius on
                // lake-asv, 0.90 with it).
                self.p[(2, 2)] += self.heading_sd.powi(2) * dt / WANDER_S;
                self.p[(3, 3)] += self.scale_sd.powi(2) * dt / WANDER_S;
                self.p[(4, 4)] += self.current_q * dt;
                self.p[(5, 5)] += self.current_q * dt;
            }
            Some(_) => self.reset(),
            None => {}
        }
        self.last = Some((t_s, pos, sd_m));
    }

    /// A range of `range_m` (standard deviation `range_sd_m`) to a vehicle that said it
    /// was at `at`, with its own stated deviation `at_sd_m`.
    pub fn range(&mut self, range_m: f64, range_sd_m: f64, at: Point, at_sd_m: f64) -> RangeUse {
        let Some((_, nav, _)) = self.last else {
            return RangeUse::Unusable;
        };
        let here = self.at(nav);
        let (de, dn) = (here.e - at.e, here.n - at.n);
        let dist = de.hypot(dn);
        if dist < 1e-6 || !range_m.is_finite() {
            return RangeUse::Unusable;
        }
        let u = (de / dist, dn / dist);
        // A partner no better than itself (see [`PARTNER_RATIO`]).
        if at_sd_m > PARTNER_RATIO * self.sd_along_m(u) {
            return RangeUse::Unusable;
        }
        let mut h = SMatrix::<f64, 1, N>::zeros();
        h[0] = u.0;
        h[1] = u.1;
        // The range's own noise, the sender's stated error along the line of sight, and
        // what the spread across it makes of the range (see the module's description).
        let across = self.sd_along_m((-u.1, u.0)).powi(2) + at_sd_m.powi(2);
        let r = range_sd_m.powi(2) + at_sd_m.powi(2) + 0.5 * (across / dist).powi(2);
        let ph = self.p * h.transpose();
        let s = (h * ph)[(0, 0)] + r;
        let innovation = range_m - dist;
        if innovation * innovation > self.gate * self.gate * s {
            self.outlier_run += 1;
            if self.outlier_run < OUTLIER_RUN {
                return RangeUse::Outlier;
            }
            // Ranges that keep disagreeing say the estimate is wrong, not the water:
            // start again from the navigation, which states its own error honestly.
            self.restart();
            return self.range(range_m, range_sd_m, at, at_sd_m);
        }
        self.outlier_run = 0;
        let k = ph / s;
        self.x += k * innovation;
        // Joseph's form: symmetric and positive whatever the rounding.
        let a = Mat::identity() - k * h;
        self.p = a * self.p * a.transpose() + k * k.transpose() * r;
        self.corrected = true;
        RangeUse::Used
    }

    /// Whether a range has corrected the navigation.
    pub fn corrected(&self) -> bool {
        self.corrected
    }

    /// Where a navigation report at `pos` puts the vehicle, corrected.
    pub fn at(&self, pos: Point) -> Point {
        if !self.corrected {
            return pos;
        }
        Point::new(pos.e + self.x[0], pos.n + self.x[1])
    }

    /// The estimate at the last navigation report.
    pub fn pos(&self) -> Point {
        self.at(self.last.map_or(Point::new(0.0, 0.0), |(_, p, _)| p))
    }

    /// A navigation report at `pos` stating `sd_m`, corrected, and the estimate's
    /// uncertainty stated as one axis (see [`OwnFix::sd_m`]), without taking the report
    /// (so as of the last one): the navigation itself until a range is used.
    pub fn correct(&self, pos: Point, sd_m: f64) -> (Point, f64) {
        if !self.corrected {
            return (pos, sd_m);
        }
        (self.at(pos), self.sd_m())
    }

    /// The estimated heading bias (rad) and scale error.
    pub fn errors(&self) -> (f64, f64) {
        (self.x[2], self.x[3])
    }

    /// The position estimate's standard deviations along its error ellipse's axes (m,
    /// larger first).
    pub fn axes_sd_m(&self) -> (f64, f64) {
        let (a, b, c) = (self.p[(0, 0)], self.p[(1, 1)], self.p[(0, 1)]);
        let mid = 0.5 * (a + b);
        let half = (0.25 * (a - b).powi(2) + c * c).sqrt();
        ((mid + half).max(0.0).sqrt(), (mid - half).max(0.0).sqrt())
    }

    /// Its uncertainty as one axis's deviation, as a navigation states it: the circle
    /// that holds 95 % of its ellipse (from a table: see
    /// [`shoal_core::record::radius_95_fast`]), in [`RADIUS_95_SD`] deviations; the
    /// navigation's own until a range is used.
    pub fn sd_m(&self) -> f64 {
        if !self.corrected {
            return self.last.map_or(0.0, |(_, _, sd)| sd);
        }
        let (a, b) = self.axes_sd_m();
        radius_95_fast(a, b) / RADIUS_95_SD
    }

    /// The position's deviation along a unit direction (east, north).
    pub fn sd_along_m(&self, dir: (f64, f64)) -> f64 {
        let (a, b, c) = (self.p[(0, 0)], self.p[(1, 1)], self.p[(0, 1)]);
        (dir.0 * dir.0 * a + dir.1 * dir.1 * b + 2.0 * dir.0 * dir.1 * c)
            .max(0.0)
            .sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    fn normal(rng: &mut ChaCha8Rng) -> f64 {
        StandardNormal.sample(rng)
    }

    fn compass(start_fix_sd_m: f64) -> NavigationConfig {
        NavigationConfig {
            kind: NavKind::Compass,
            start_fix_sd_m,
            ..Default::default()
        }
    }

    /// A vehicle that dead-reckons with a heading bias `bias` (rad) and a scale error
    /// `scale`, no current, no noise: its navigation from its true displacements.
    struct Reckoner {
        truth: Point,
        nav: Point,
        bias: f64,
        scale: f64,
        sd: f64,
    }

    impl Reckoner {
        /// One second at 1.5 m/s on compass heading `heading` (rad).
        fn second(&mut self, heading: f64) {
            let (e, n) = (1.5 * heading.sin(), 1.5 * heading.cos());
            self.truth = Point::new(self.truth.e + e, self.truth.n + n);
            // The compass reads `heading + bias`, the log `1 + scale` times the speed.
            let h = heading + self.bias;
            let l = 1.5 * (1.0 + self.scale);
            self.nav = Point::new(self.nav.e + l * h.sin(), self.nav.n + l * h.cos());
            self.sd += 0.05 * 1.5;
        }
    }

    #[test]
    fn without_ranges_it_is_its_navigation() {
        let mut f = OwnFix::new(&compass(2.0), 3.0);
        assert_eq!(
            f.range(10.0, 1.0, Point::new(0.0, 0.0), 0.0),
            RangeUse::Unusable,
            "before any navigation"
        );
        for k in 0..100 {
            let t = k as f64;
            f.navigation(t, Point::new(t * 1.5, 3.0 + t * 0.2), 2.0 + 0.05 * t);
        }
        assert_eq!(f.pos(), Point::new(99.0 * 1.5, 3.0 + 99.0 * 0.2));
        assert_eq!(f.sd_m(), 2.0 + 0.05 * 99.0);
        let at = Point::new(7.0, 8.0);
        assert_eq!(f.correct(at, 9.0), (at, 9.0));
        assert!(!f.corrected());
    }

    #[test]
    fn in_its_formations_frame_it_doubts_two_vehicles_errors_and_no_current() {
        let cfg = compass(2.0);
        let (abs, rel) = (
            OwnFix::new(&cfg, 3.0),
            OwnFix::in_formation_frame(&cfg, 3.0),
        );
        // The heading bias, the scale and the drift: the difference of two vehicles'.
        for i in [2, 3, 6] {
            assert!((rel.p[(i, i)] - 2.0 * abs.p[(i, i)]).abs() < 1e-15, "{i}");
        }
        // The water carries both alike.
        assert!(abs.p[(4, 4)] > 0.0 && rel.p[(4, 4)] == 0.0 && rel.p[(5, 5)] == 0.0);
        // Its start is its own.
        assert_eq!(rel.p[(0, 0)], abs.p[(0, 0)]);
    }

    #[test]
    fn three_partners_around_it_find_where_it_truly_is() {
        // The navigation believes it 30 m east and 20 m north of the truth (0, 0), and
        // says 40 m; three partners at known points range to it to a metre.
        let mut f = OwnFix::new(&compass(40.0), 3.0);
        f.navigation(0.0, Point::new(30.0, 20.0), 40.0);
        let partners: [(f64, f64); 3] = [(500.0, 0.0), (-300.0, 400.0), (-200.0, -450.0)];
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..10 {
            for &(e, n) in &partners {
                let r = f64::hypot(e, n) + normal(&mut rng);
                assert_eq!(f.range(r, 1.0, Point::new(e, n), 0.0), RangeUse::Used);
            }
        }
        let p = f.pos();
        assert!(p.e.hypot(p.n) < 1.0, "{p:?}");
        let (a, b) = f.axes_sd_m();
        assert!(a < 0.6 && b > 0.1, "{a} {b}");
        assert!(f.sd_m() < 1.0 && f.corrected());
    }

    #[test]
    fn one_partner_corrects_along_its_line_of_sight_only() {
        // A partner due east: the east error goes, the north error stays, and the
        // covariance says which is which.
        let mut f = OwnFix::new(&compass(30.0), 3.0);
        f.navigation(0.0, Point::new(15.0, 25.0), 30.0);
        for _ in 0..20 {
            f.range(800.0, 1.0, Point::new(800.0, 0.0), 0.0);
        }
        let p = f.pos();
        assert!(p.e.abs() < 1.0, "{p:?}");
        assert!((p.n - 25.0).abs() < 1.0, "{p:?}");
        let (large, small) = f.axes_sd_m();
        assert!(small < 0.5 && large > 25.0, "{large} {small}");
        assert!(f.sd_along_m((0.0, 1.0)) > 25.0);
    }

    #[test]
    fn a_partner_no_better_than_itself_is_not_used() {
        let mut f = OwnFix::new(&compass(10.0), 3.0);
        f.navigation(0.0, Point::new(0.0, 0.0), 10.0);
        // Its partner states 6 m against its own 10 m along the line: over half.
        assert_eq!(
            f.range(500.0, 1.0, Point::new(500.0, 0.0), 6.0),
            RangeUse::Unusable
        );
        assert!(!f.corrected());
        assert_eq!(
            f.range(500.0, 1.0, Point::new(500.0, 0.0), 4.0),
            RangeUse::Used
        );
    }

    #[test]
    fn a_multipath_range_is_rejected_and_changes_nothing() {
        let mut f = OwnFix::new(&compass(2.0), 3.0);
        f.navigation(0.0, Point::new(0.0, 0.0), 2.0);
        assert_eq!(
            f.range(501.0, 1.0, Point::new(500.0, 0.0), 0.0),
            RangeUse::Used
        );
        let before = (f.pos(), f.axes_sd_m());
        // 50 m too long against about 2 m of spread: far beyond the gate.
        assert_eq!(
            f.range(550.0, 1.0, Point::new(500.0, 0.0), 0.0),
            RangeUse::Outlier
        );
        assert_eq!((f.pos(), f.axes_sd_m()), before);
        assert_eq!(
            f.range(500.5, 1.0, Point::new(500.0, 0.0), 0.0),
            RangeUse::Used
        );
    }

    #[test]
    fn ranges_that_keep_disagreeing_restart_it_from_the_navigation() {
        // It believes itself within 2 m, but it is truly 60 m east of its navigation
        // (which says so: 40 m stated): two outliers, then the third restarts it from
        // the navigation, whose spread takes the range.
        let mut f = OwnFix::new(&compass(2.0), 3.0);
        f.navigation(0.0, Point::new(0.0, 0.0), 40.0);
        let at = Point::new(500.0, 0.0);
        assert_eq!(f.range(440.0, 1.0, at, 0.0), RangeUse::Outlier);
        assert_eq!(f.range(440.0, 1.0, at, 0.0), RangeUse::Outlier);
        assert_eq!(f.range(440.0, 1.0, at, 0.0), RangeUse::Used);
        assert!((f.pos().e - 60.0).abs() < 2.0, "{:?}", f.pos());
    }

    #[test]
    fn a_bias_seen_on_one_leg_corrects_the_next() {
        // A 3 degree heading bias and a 4 % scale error. A beacon far to the north sees
        // the east leg's along-track error and, after the turn north, the cross-track
        // drift of the first leg: the filter learns the bias and scale, and on a third,
        // westward leg without any range its error stays a fraction of the
        // navigation's.
        let mut v = Reckoner {
            truth: Point::new(0.0, 0.0),
            nav: Point::new(0.0, 0.0),
            bias: 3f64.to_radians(),
            scale: 0.04,
            sd: 2.0,
        };
        let mut f = OwnFix::new(&compass(2.0), 3.0);
        let beacon = Point::new(400.0, 3000.0);
        let east = Point::new(3000.0, 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut t = 0.0;
        f.navigation(t, v.nav, v.sd);
        for leg in [90f64, 0.0] {
            for k in 0..600 {
                v.second(leg.to_radians());
                t += 1.0;
                f.navigation(t, v.nav, v.sd);
                if k % 10 == 0 {
                    for b in [beacon, east] {
                        let r = v.truth.distance(b) + 2.0 * normal(&mut rng);
                        f.range(r, 2.0, b, 1.0);
                    }
                }
            }
        }
        let (bias, scale) = f.errors();
        assert!(
            (bias.to_degrees().abs() - 3.0).abs() < 0.5,
            "bias {}",
            bias.to_degrees()
        );
        assert!((scale.abs() - 0.04).abs() < 0.01, "scale {scale}");
        let start = (f.pos().distance(v.truth), v.nav.distance(v.truth));
        for _ in 0..600 {
            v.second(270f64.to_radians());
            t += 1.0;
            f.navigation(t, v.nav, v.sd);
        }
        let grew_est = f.pos().distance(v.truth) - start.0;
        let grew_nav = v.nav.distance(v.truth) - start.1;
        assert!(
            grew_est.abs() < 0.2 * grew_nav.abs(),
            "{grew_est} against {grew_nav}"
        );
    }

    #[test]
    fn its_stated_spread_holds_its_error_over_many_runs() {
        // Vehicles whose heading bias and scale error are drawn from the priors it
        // assumes, on a square, ranged every 20 s by a partner whose own position is
        // off by what it states: the error lies within the covariance's 95 % ellipse
        // (chi-square, 2 degrees of freedom: 5.991) about 95 % of the time, and the
        // filter beats the navigation.
        let cfg = NavigationConfig {
            heading_drift_sd_deg: 0.0,
            current_sd_mps: 0.0,
            ..compass(2.0)
        };
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut inside, mut samples, mut est_sq, mut nav_sq) = (0, 0, 0.0, 0.0);
        for _ in 0..100 {
            let mut v = Reckoner {
                truth: Point::new(0.0, 0.0),
                nav: Point::new(2.0 * normal(&mut rng), 2.0 * normal(&mut rng)),
                bias: cfg.heading_bias_sd_deg.to_radians() * normal(&mut rng),
                scale: cfg.speed_scale_sd * normal(&mut rng),
                sd: 2.0,
            };
            let mut f = OwnFix::new(&cfg, 3.0);
            f.navigation(0.0, v.nav, v.sd);
            for k in 0..1200 {
                v.second(((k / 300) as f64 * 90.0 + 90.0).to_radians());
                f.navigation(k as f64 + 1.0, v.nav, v.sd);
                if k % 20 == 10 {
                    let at_sd = 3.0;
                    let p = Point::new(v.truth.e + 300.0, v.truth.n + 600.0);
                    let at = Point::new(
                        p.e + at_sd * normal(&mut rng),
                        p.n + at_sd * normal(&mut rng),
                    );
                    let r = v.truth.distance(p) + 0.5 * normal(&mut rng);
                    f.range(r, 0.5, at, at_sd);
                }
                if f.corrected() {
                    let p = f.pos();
                    let d = nalgebra::Vector2::new(p.e - v.truth.e, p.n - v.truth.n);
                    let cov = f.p.fixed_view::<2, 2>(0, 0).into_owned();
                    let nees = (d.transpose() * cov.try_inverse().unwrap() * d)[(0, 0)];
                    inside += u32::from(nees <= 5.991);
                    samples += 1;
                    est_sq += d.norm_squared();
                    nav_sq += v.nav.distance(v.truth).powi(2);
                }
            }
        }
        let within = inside as f64 / samples as f64;
        assert!(within > 0.9 && within < 0.99, "{within}");
        assert!(est_sq < 0.5 * nav_sq, "{est_sq} against {nav_sq}");
    }
}
