//! Decimal text of a float to a fixed number of decimals, as `format!("{x:.N}")` writes it,
//! for the trace's millions of numbers, and [`round`], `f64::round` without its call.
//!
//! The standard formatter finds the exact decimal expansion of every number; the scaled
//! product rounded to an integer gives the same digits at a tenth of the cost, but for
//! an exact tie (which it leaves to the standard formatter's rounding), for large
//! numbers and for non-finite ones.

use std::io::Write;

const POW10: [u64; 4] = [1, 10, 100, 1000];

/// Appends `x` with `decimals` (at most 3 on the fast path) decimals to `out`, byte for
/// byte as `write!(out, "{x:.decimals$}")` would.
pub fn push_fixed(out: &mut Vec<u8>, x: f64, decimals: usize) {
    if let Some(&p) = POW10.get(decimals) {
        let scaled = x.abs() * p as f64;
        // Below 2^52 every tie k + 1/2 is a double, and rounding to the nearest double
        // keeps order: the product lands on the same side of a tie as the exact one, or
        // on the tie itself.
        if scaled < 4_503_599_627_370_496.0 {
            let floor = scaled.floor();
            let frac = scaled - floor;
            if frac != 0.5 {
                let q = floor as u64 + u64::from(frac > 0.5);
                if x.is_sign_negative() {
                    out.push(b'-');
                }
                let mut b = itoa::Buffer::new();
                out.extend_from_slice(b.format(q / p).as_bytes());
                if decimals > 0 {
                    out.push(b'.');
                    let r = q % p;
                    let digits = b.format(r).as_bytes();
                    out.extend(std::iter::repeat_n(b'0', decimals - digits.len()));
                    out.extend_from_slice(digits);
                }
                return;
            }
        }
    }
    // Writing to a Vec cannot fail.
    let _ = write!(out, "{x:.decimals$}");
}

/// Exactly `x.round()` (half away from zero, the sign of zero kept), at a few
/// instructions where `f64::round` is a call into the maths library (x86-64's baseline
/// has no rounding instruction): every message's times, a tick's lookup and the
/// navigation's stated spread round several times a vehicle and tick.
///
/// Below 2^52, adding the largest double under one half (with `x`'s sign) moves every
/// fraction of one half or more past the next integer and none under it (a tie of the
/// sum rounds to the even neighbour, which is that integer), and the cast truncates;
/// from 2^52 on every double is an integer (and infinity is itself, a NaN a NaN).
#[inline]
pub fn round(x: f64) -> f64 {
    const NEAR_HALF: f64 = 0.499_999_999_999_999_94;
    if x.abs() < 4_503_599_627_370_496.0 {
        ((x + NEAR_HALF.copysign(x)) as i64 as f64).copysign(x)
    } else {
        x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn fixed(x: f64, d: usize) -> String {
        let mut v = Vec::new();
        push_fixed(&mut v, x, d);
        String::from_utf8(v).unwrap()
    }

    fn agrees(x: f64) {
        for d in 0..5 {
            assert_eq!(fixed(x, d), format!("{x:.d$}"), "{x:e} to {d} decimals");
        }
    }

    #[test]
    fn writes_what_the_standard_formatter_writes_at_ties_and_edges() {
        for x in [
            0.0,
            -0.0,
            0.0005,
            -0.0005,
            1.0005,
            2.675,
            0.125,
            0.375,
            -0.125,
            1e-9,
            -1e-9,
            0.9995,
            999.9995,
            4_294_967.295_5,
            4_294_967_296.0,
            4_503_599_627_370_495.5,
            4_503_599_627_370_496.0,
            1e300,
            -1e300,
            f64::MIN_POSITIVE,
            f64::EPSILON,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
        ] {
            agrees(x);
        }
        // Ties and near-ties at every scale.
        for k in -3000i64..3000 {
            let t = k as f64 / 2000.0;
            for x in [t, t + 1e-12, t - 1e-12, t * 1234.5, t * 1e6 + 0.0005] {
                agrees(x);
            }
        }
    }

    fn rounds_as_std(x: f64) {
        // A NaN stays a NaN (std quiets a signalling one's bits).
        if x.is_nan() {
            assert!(round(x).is_nan());
            return;
        }
        assert_eq!(round(x).to_bits(), x.round().to_bits(), "{x:e}");
    }

    #[test]
    fn rounds_exactly_as_std_at_ties_and_edges() {
        let up = |x: f64| f64::from_bits(x.to_bits() + 1);
        let down = |x: f64| f64::from_bits(x.to_bits() - 1);
        let mut xs = vec![
            0.0,
            f64::NAN,
            f64::INFINITY,
            f64::MAX,
            f64::MIN_POSITIVE,
            0.499_999_999_999_999_94,
            4_503_599_627_370_496.0,
            2_251_799_813_685_248.0,
        ];
        for k in 0..4000 {
            let h = k as f64 * 0.5;
            xs.extend([h, up(h), h * 1e3 + 0.5, 2f64.powi(k % 60) + 0.5]);
            if h > 0.0 {
                xs.push(down(h));
            }
        }
        for x in xs.clone() {
            xs.extend([up(x), down(x.max(f64::MIN_POSITIVE))]);
        }
        for x in xs {
            rounds_as_std(x);
            rounds_as_std(-x);
        }
    }

    proptest! {
        #[test]
        fn rounds_exactly_as_std(m in -1.0f64..1.0, e in -20i32..60, bits in any::<u64>()) {
            rounds_as_std(m * 2f64.powi(e));
            rounds_as_std(f64::from_bits(bits));
        }

        #[test]
        fn writes_what_the_standard_formatter_writes(
            m in -0.5f64..0.5,
            e in -4i32..10,
            bits in any::<u64>(),
        ) {
            // Ordinary numbers at every scale the trace has, and any bits at all
            // (mostly huge or tiny: the standard formatter's own case).
            agrees(m * 10f64.powi(e));
            agrees(f64::from_bits(bits));
        }
    }
}
