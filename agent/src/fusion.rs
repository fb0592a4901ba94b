//! A vehicle's own position from its navigation and the ranges it hears, pure: an
//! extended Kalman filter (nalgebra) on its east and north.
//!
//! **Predict.** Between two navigation reports the estimate moves by the navigation's
//! own displacement (dead reckoning is good at that: its error is slow), and its
//! variance grows by what the navigation's stated variance grew by: without a range the
//! filter is the navigation, uncertainty included. A navigation that states less than
//! before (a GPS fix) resets the estimate to it.
//!
//! **Update.** A range `r` to a vehicle that said it was at `b` with a stated deviation
//! `s_b` is `|x - b|` plus noise: the line of sight's unit vector is the Jacobian, and
//! the innovation's variance adds the range's own variance and the sender's `s_b^2`
//! (isotropic, so all of it lies along the line). An innovation beyond `gate` deviations
//! is an outlier (multipath: a range too long by tens of metres) and changes nothing. A
//! range corrects only along its line of sight: one partner on a straight leg leaves the
//! cross-track error as it was, and the covariance says so.
//!
//! Not yet used by the agent: steering a follower of a tight formation by it ran away
//! once ranges carried the modem's jitter (a follower a few tens of metres from its
//! leader, its estimate about as uncertain across the line of sight, was pushed back by
//! each long range while it truly lay ahead, and sped up: the range cannot say on which
//! side the error lies). The [`NEAR_SPREADS`] rule stops that, and then leaves almost no
//! range in a formation that tight usable: the weave across the line of sight and a
//! wider formation's geometry are what it needs next.

use nalgebra::{Matrix2, Vector2};
use shoal_core::record::{radius_95, RADIUS_95_SD};
use shoal_core::Point;

/// A range is used only when it is at least this many times the larger axis of the
/// estimate's spread plus its partner's stated deviation.
pub const NEAR_SPREADS: f64 = 3.0;

/// What became of one range.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RangeUse {
    Used,
    /// Its innovation lay beyond the gate.
    Outlier,
    /// Before any navigation report, from where this vehicle already is, or too short
    /// for both positions' spread (see [`NEAR_SPREADS`]).
    Unusable,
}

/// The filter. It keeps the correction to its navigation (east, north) rather than the
/// position itself, so that until a range is used its estimate is the navigation's to
/// the bit.
#[derive(Debug, Clone)]
pub struct OwnFix {
    /// The correction (m east, north) and the estimate's covariance (m^2).
    delta: Vector2<f64>,
    p: Matrix2<f64>,
    /// The last navigation report: its position and stated deviation.
    last: Option<(Point, f64)>,
    /// An innovation beyond this many deviations is an outlier.
    gate: f64,
    /// Whether a range has been used since the last fix.
    corrected: bool,
}

impl OwnFix {
    /// A filter that rejects innovations beyond `gate` standard deviations.
    pub fn new(gate: f64) -> Self {
        OwnFix {
            delta: Vector2::zeros(),
            p: Matrix2::zeros(),
            last: None,
            gate,
            corrected: false,
        }
    }

    /// A navigation report: its position and its stated deviation (one axis, m).
    pub fn navigation(&mut self, pos: Point, sd_m: f64) {
        match self.last {
            Some((_, prev_sd)) if sd_m >= prev_sd => {
                self.p += Matrix2::identity() * (sd_m * sd_m - prev_sd * prev_sd);
            }
            // The first report, or a fix: the navigation knows better than before.
            _ => {
                self.delta = Vector2::zeros();
                self.p = Matrix2::identity() * (sd_m * sd_m);
                self.corrected = false;
            }
        }
        self.last = Some((pos, sd_m));
    }

    /// A range of `range_m` (standard deviation `range_sd_m`) to a vehicle that said it
    /// was at `at`, with its own stated deviation `at_sd_m`.
    pub fn range(&mut self, range_m: f64, range_sd_m: f64, at: Point, at_sd_m: f64) -> RangeUse {
        let Some((nav, _)) = self.last else {
            return RangeUse::Unusable;
        };
        let d = Vector2::new(nav.e, nav.n) + self.delta - Vector2::new(at.e, at.n);
        let dist = d.norm();
        if dist < 1e-6 || !range_m.is_finite() {
            return RangeUse::Unusable;
        }
        // A range shorter than a few times both positions' spread cannot say which way
        // the error lies (the line of sight itself is uncertain, and the estimate may
        // sit on the far side of its partner): its linearisation would push the
        // estimate further the wrong way, and a follower that steers by it runs away.
        if dist < NEAR_SPREADS * (self.axes_sd_m().0 + at_sd_m) {
            return RangeUse::Unusable;
        }
        let h = d / dist;
        // The range's own noise and the sender's stated error along the line of sight.
        let r = range_sd_m.powi(2) + at_sd_m.powi(2);
        let s = (h.transpose() * self.p * h)[(0, 0)] + r;
        let innovation = range_m - dist;
        if innovation * innovation > self.gate * self.gate * s {
            return RangeUse::Outlier;
        }
        let k = self.p * h / s;
        self.delta += k * innovation;
        // Joseph's form: symmetric and positive whatever the rounding.
        let a = Matrix2::identity() - k * h.transpose();
        self.p = a * self.p * a.transpose() + k * k.transpose() * r;
        self.corrected = true;
        RangeUse::Used
    }

    /// Whether a range has corrected the navigation since its last fix.
    pub fn corrected(&self) -> bool {
        self.corrected
    }

    /// Where a navigation report at `pos` puts the vehicle, corrected.
    pub fn at(&self, pos: Point) -> Point {
        Point::new(pos.e + self.delta.x, pos.n + self.delta.y)
    }

    /// The estimate at the last navigation report.
    pub fn pos(&self) -> Point {
        self.at(self.last.map_or(Point::new(0.0, 0.0), |(p, _)| p))
    }

    /// The estimate's standard deviations along its error ellipse's axes (m, larger
    /// first).
    pub fn axes_sd_m(&self) -> (f64, f64) {
        let (a, b, c) = (self.p[(0, 0)], self.p[(1, 1)], self.p[(0, 1)]);
        let mid = 0.5 * (a + b);
        let half = (0.25 * (a - b).powi(2) + c * c).sqrt();
        ((mid + half).max(0.0).sqrt(), (mid - half).max(0.0).sqrt())
    }

    /// Its uncertainty as one axis's deviation, as a navigation states it: the circle
    /// that holds 95 % of its ellipse, in [`RADIUS_95_SD`] deviations.
    pub fn sd_m(&self) -> f64 {
        let (a, b) = self.axes_sd_m();
        radius_95(a, b) / RADIUS_95_SD
    }

    /// The deviation along a unit direction (east, north).
    pub fn sd_along_m(&self, dir: (f64, f64)) -> f64 {
        let u = Vector2::new(dir.0, dir.1);
        (u.transpose() * self.p * u)[(0, 0)].max(0.0).sqrt()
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

    #[test]
    fn without_ranges_it_is_its_navigation() {
        let mut f = OwnFix::new(3.0);
        for k in 0..100 {
            let t = k as f64;
            f.navigation(Point::new(t * 1.5, 3.0 + t * 0.2), 2.0 + 0.05 * t);
        }
        let p = f.pos();
        assert!(
            (p.e - 148.5).abs() < 1e-9 && (p.n - 22.8).abs() < 1e-9,
            "{p:?}"
        );
        let (a, b) = f.axes_sd_m();
        assert!(
            (a - 6.95).abs() < 1e-9 && (b - 6.95).abs() < 1e-9,
            "{a} {b}"
        );
        // A fix resets it.
        f.navigation(Point::new(1.0, 2.0), 2.0);
        assert_eq!(f.pos(), Point::new(1.0, 2.0));
        assert!((f.axes_sd_m().0 - 2.0).abs() < 1e-12);
        assert_eq!(
            OwnFix::new(3.0).range(10.0, 1.0, Point::new(0.0, 0.0), 0.0),
            RangeUse::Unusable
        );
    }

    #[test]
    fn three_partners_around_it_find_where_it_truly_is() {
        // The navigation believes it 30 m east and 20 m north of the truth (0, 0), and
        // says 40 m; three partners at known points range to it to a metre.
        let mut f = OwnFix::new(3.0);
        f.navigation(Point::new(30.0, 20.0), 40.0);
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
    }

    #[test]
    fn one_partner_corrects_along_its_line_of_sight_only() {
        // A partner due east: the east error goes, the north error stays, and the
        // covariance says which is which.
        let mut f = OwnFix::new(3.0);
        f.navigation(Point::new(15.0, 25.0), 30.0);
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
    fn a_range_too_short_for_the_spread_is_not_used() {
        // 40 m to a partner, the estimate 15 m uncertain and the partner 2 m: under
        // three times the 17 m of spread, so the line of sight cannot be trusted.
        let mut f = OwnFix::new(3.0);
        f.navigation(Point::new(0.0, 0.0), 15.0);
        let at = Point::new(40.0, 0.0);
        assert_eq!(f.range(45.0, 1.0, at, 2.0), RangeUse::Unusable);
        assert!(!f.corrected());
        // Farther out it is.
        assert_eq!(
            f.range(65.0, 1.0, Point::new(60.0, 0.0), 2.0),
            RangeUse::Used
        );
        assert!(f.corrected());
    }

    #[test]
    fn a_multipath_range_is_rejected_and_changes_nothing() {
        let mut f = OwnFix::new(3.0);
        f.navigation(Point::new(0.0, 0.0), 2.0);
        let before = (f.pos(), f.axes_sd_m());
        // 50 m too long against a 2 m deviation and a 1 m range: 22 deviations out.
        assert_eq!(
            f.range(550.0, 1.0, Point::new(500.0, 0.0), 0.0),
            RangeUse::Outlier
        );
        assert_eq!((f.pos(), f.axes_sd_m()), before);
        assert_eq!(
            f.range(501.0, 1.0, Point::new(500.0, 0.0), 0.0),
            RangeUse::Used
        );
    }

    #[test]
    fn its_stated_spread_holds_its_error_over_many_runs() {
        // A vehicle dead-reckons east at 1.5 m/s with a random-walk error that its
        // navigation states, ranged every 20 s by a partner 600 m to its north whose own
        // position is off by what it states: the error lies within the covariance's
        // 95 % ellipse (chi-square, 2 degrees of freedom: 5.991) about 95 % of the time,
        // and the filter beats the navigation.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut inside, mut samples, mut est_sq, mut nav_sq) = (0, 0, 0.0, 0.0);
        for _ in 0..200 {
            let mut f = OwnFix::new(3.0);
            let (mut err_e, mut err_n, mut var) =
                (2.0 * normal(&mut rng), 2.0 * normal(&mut rng), 4.0);
            for k in 0..300 {
                let t = k as f64;
                let truth = Point::new(1.5 * t, 0.0);
                let q = 0.05f64;
                err_e += q.sqrt() * normal(&mut rng);
                err_n += q.sqrt() * normal(&mut rng);
                var += q;
                f.navigation(Point::new(truth.e + err_e, truth.n + err_n), var.sqrt());
                if k % 20 == 10 {
                    let at_sd = 3.0;
                    let at = Point::new(
                        truth.e + 300.0 + at_sd * normal(&mut rng),
                        600.0 + at_sd * normal(&mut rng),
                    );
                    let r =
                        truth.distance(Point::new(truth.e + 300.0, 600.0)) + 0.5 * normal(&mut rng);
                    f.range(r, 0.5, at, at_sd);
                }
                let e = f.pos().distance(truth);
                let p = f.pos();
                let d = Vector2::new(p.e - truth.e, p.n - truth.n);
                let nees = (d.transpose() * f.p.try_inverse().unwrap() * d)[(0, 0)];
                if nees <= 5.991 {
                    inside += 1;
                }
                samples += 1;
                est_sq += e * e;
                nav_sq += err_e * err_e + err_n * err_n;
            }
        }
        let within = inside as f64 / samples as f64;
        assert!(within > 0.93 && within < 0.97, "{within}");
        assert!(est_sq < 0.8 * nav_sq, "{est_sq} against {nav_sq}");
    }
}
