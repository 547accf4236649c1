//! Fast, accurate-enough scalar math for the per-pixel inner loops (f32).
//!
//! The standard `floorf`, `logf` and `expf` are library calls on the baseline x86-64 target;
//! these inline versions are smooth and monotonic, with errors far below what the pixel models
//! resolve (|ln error| < 2e-6, relative exp error < 2e-6 + 8e-8 |x|; both tested).

/// `floor(x)` as an integer, for |x| < 2^31.
#[inline(always)]
pub fn floor_i(x: f32) -> i32 {
    let i = x as i32;
    i - ((x < i as f32) as i32)
}

/// `x.round() as i64` (half away from zero) without the library call of the baseline target:
/// truncate, then compare the exact remainder with one half (exact for |x| < 2^52; larger or
/// non-finite values take the library path).
#[inline(always)]
pub fn round_i64(x: f64) -> i64 {
    if x.is_nan() || x.abs() >= 4.0e15 {
        return x.round() as i64;
    }
    let i = x as i64;
    let r = x - i as f64;
    i + (r >= 0.5) as i64 - (r <= -0.5) as i64
}

/// Natural logarithm of a positive, finite, normal `x`.
#[inline(always)]
pub fn ln(x: f32) -> f32 {
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 127;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    // Map m in [1, 2) to [sqrt(1/2), sqrt(2)) so that |t| <= 0.172.
    let (m, e) = if m > std::f32::consts::SQRT_2 {
        (m * 0.5, e + 1)
    } else {
        (m, e)
    };
    let t = (m - 1.0) / (m + 1.0);
    let t2 = t * t;
    let p = t * (2.0 + t2 * (2.0 / 3.0 + t2 * (2.0 / 5.0 + t2 * (2.0 / 7.0))));
    p + e as f32 * std::f32::consts::LN_2
}

/// `exp(x)` for `x <= 88`; returns 0 below -87.
#[inline(always)]
pub fn exp(x: f32) -> f32 {
    if x < -87.0 {
        return 0.0;
    }
    let y = x.min(88.0) * std::f32::consts::LOG2_E;
    let n = floor_i(y);
    let f = y - n as f32;
    // 2^f on [0, 1): degree-7 Taylor of e^(f ln 2), relative error < 2e-6.
    let z = f * std::f32::consts::LN_2;
    let p = 1.0
        + z * (1.0
            + z * (0.5
                + z * (1.0 / 6.0
                    + z * (1.0 / 24.0
                        + z * (1.0 / 120.0 + z * (1.0 / 720.0 + z * (1.0 / 5040.0)))))));
    p * f32::from_bits(((n + 127) as u32) << 23)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accuracy() {
        for k in -300..300 {
            let x = 1.07f32.powi(k) * 0.37;
            assert!((ln(x) - x.ln()).abs() < 2e-6, "ln {x}");
        }
        for k in -800..800 {
            let x = k as f32 * 0.1;
            if x <= 80.0 {
                let r = exp(x) / x.exp();
                // f32 rounding of x log2(e) alone gives |x| * 6e-8 of relative error.
                let tol = 2e-6 + 8e-8 * x.abs();
                assert!((r - 1.0).abs() < tol, "exp {x}: {r}");
            }
        }
        for x in [
            0.0,
            0.5,
            -0.5,
            1.5,
            2.5,
            -2.5,
            0.49999999999999994,
            -0.49999999999999994,
            7.3e14 + 0.5,
            1e17,
            -3e18,
            f64::NAN,
            f64::INFINITY,
            12345.678,
            -0.7,
        ] {
            assert_eq!(round_i64(x), x.round() as i64, "round {x}");
        }
        let mut z = 0.37f64;
        for _ in 0..10_000 {
            z = (z * 7.13 + 0.377).fract();
            let x = (z - 0.5) * 2e7;
            assert_eq!(round_i64(x), x.round() as i64, "round {x}");
        }
        assert_eq!(floor_i(-0.5), -1);
        assert_eq!(floor_i(2.0), 2);
        assert_eq!(floor_i(-3.0), -3);
        assert_eq!(floor_i(1.9), 1);
    }
}
