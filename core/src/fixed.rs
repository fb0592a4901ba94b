//! Decimal text of a float to a fixed number of decimals, as `format!("{x:.N}")` writes it,
//! for the trace's millions of numbers.
//!
//! The standard formatter finds the exact decimal expansion of every number; most are
//! nowhere near a rounding tie, and for those the scaled product rounded to an integer
//! gives the same digits at a tenth of the cost. Near a tie, for large numbers and for
//! non-finite ones, the standard formatter writes them.

use std::io::Write;

const POW10: [u64; 4] = [1, 10, 100, 1000];

/// Appends `x` with `decimals` (at most 3 on the fast path) decimals to `out`, byte for
/// byte as `write!(out, "{x:.decimals$}")` would.
pub fn push_fixed(out: &mut Vec<u8>, x: f64, decimals: usize) {
    if let Some(&p) = POW10.get(decimals) {
        let scaled = x.abs() * p as f64;
        // Below 2^32 the product is within 2^-21 of the exact one, so away from a tie
        // (by 10^-6) both round to the same integer.
        if scaled < 4_294_967_296.0 {
            let floor = scaled.floor();
            let frac = scaled - floor;
            if (frac - 0.5).abs() > 1e-6 {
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

#[cfg(test)]
mod tests {
    use super::*;

    fn fixed(x: f64, d: usize) -> String {
        let mut v = Vec::new();
        push_fixed(&mut v, x, d);
        String::from_utf8(v).unwrap()
    }

    #[test]
    fn writes_what_the_standard_formatter_writes() {
        let mut special = vec![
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
            1e300,
            -1e300,
            f64::MIN_POSITIVE,
            f64::EPSILON,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
        ];
        // Ties and near-ties at every scale, and a spread of ordinary numbers.
        for k in -3000i64..3000 {
            let t = k as f64 / 2000.0;
            special.extend([t, t + 1e-12, t - 1e-12, t * 1234.5, t * 1e6 + 0.0005]);
        }
        let mut seed = 12345u64;
        for n in 0..50_000 {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = (seed >> 11) as f64 / (1u64 << 53) as f64;
            let e = ((seed >> 3) % 14) as i32 - 4;
            special.push((u - 0.5) * 10f64.powi(e));
            if n % 50 == 0 {
                // Any bits at all: most are huge or tiny (the slow formatter's own case).
                special.push(f64::from_bits(seed));
            }
        }
        for &x in &special {
            for d in 0..5 {
                assert_eq!(fixed(x, d), format!("{x:.d$}"), "{x:e} to {d} decimals");
            }
        }
    }
}
