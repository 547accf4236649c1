//! Standard normal draws in bulk for the frame camera's per-pixel noise (f32, seeded).
//!
//! Box-Muller over pairs: one 64-bit output of the seeded generator gives two 24-bit uniforms
//! `u1 in (0, 1]` and `u2 in [0, 1)`, and
//!
//! ```text
//! z1 = sqrt(-2 ln u1) cos(2 pi u2),   z2 = sqrt(-2 ln u1) sin(2 pi u2)
//! ```
//!
//! are two independent N(0, 1) draws (Box & Muller 1958). `ln` is [`crate::fastmath::ln`];
//! `cos` / `sin` are evaluated on a quarter turn by Taylor polynomials (degree 10 / 11, error
//! below 1e-6) and put in the right quadrant by symmetry. The 24-bit `u1` truncates the tails
//! at `sqrt(48 ln 2) = 5.77` standard deviations (probability 8e-9 per draw), far beyond what an
//! 8-bit image resolves. The loop over the pairs has no branches and no calls, so the compiler
//! vectorizes it (compiled for the baseline target and, when the CPU has it, for AVX2: the same
//! operations, identical results); [`ftq_core::rng::Rng::normal`] (f64, two library calls per pair) stays the
//! generator everywhere else.

use crate::fastmath;
use ftq_core::rng::Rng;

/// `(cos 2 pi u, sin 2 pi u)` for `u` in `[0, 1)`.
#[inline(always)]
fn cos_sin_turn(u: f32) -> (f32, f32) {
    // Quadrant q and the angle inside it, a = 2 pi (u - q / 4) in [0, pi / 2).
    let q4 = u * 4.0;
    let q = q4 as i32; // u >= 0: truncation is the floor
    let a = (q4 - q as f32) * std::f32::consts::FRAC_PI_2;
    let a2 = a * a;
    let c = 1.0
        + a2 * (-1.0 / 2.0
            + a2 * (1.0 / 24.0
                + a2 * (-1.0 / 720.0 + a2 * (1.0 / 40_320.0 + a2 * (-1.0 / 3_628_800.0)))));
    let s = a
        * (1.0
            + a2 * (-1.0 / 6.0
                + a2 * (1.0 / 120.0
                    + a2 * (-1.0 / 5040.0 + a2 * (1.0 / 362_880.0 + a2 * (-1.0 / 39_916_800.0))))));
    // Rotate by q quarter turns, (c, s) -> (-s, c) per turn: swap on odd q, then the signs
    // (cos < 0 in quadrants 1, 2; sin < 0 in 2, 3), branch-free so that the loop vectorizes.
    let odd = q & 1 != 0;
    let (x, y) = if odd { (s, c) } else { (c, s) };
    let neg_x = (((q + 1) & 2) as u32) << 30;
    let neg_y = ((q & 2) as u32) << 30;
    (
        f32::from_bits(x.to_bits() ^ neg_x),
        f32::from_bits(y.to_bits() ^ neg_y),
    )
}

/// Pairs of normals from pairs of 24-bit integers (`hi + 1` gives `u1`, `lo` gives `u2`).
#[inline(always)]
fn kernel(hi: &[i32], lo: &[i32], z: &mut [f32]) {
    const SCALE: f32 = 1.0 / (1u32 << 24) as f32;
    for ((z, &h), &l) in z.chunks_exact_mut(2).zip(hi).zip(lo) {
        let u1 = (h + 1) as f32 * SCALE;
        let u2 = l as f32 * SCALE;
        let rad = (-2.0 * fastmath::ln(u1)).max(0.0).sqrt();
        let (c, s) = cos_sin_turn(u2);
        z[0] = rad * c;
        z[1] = rad * s;
    }
}

/// [`kernel`] compiled with AVX2 (the same IEEE operations, no fused multiply-add: identical
/// results).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn kernel_avx2(hi: &[i32], lo: &[i32], z: &mut [f32]) {
    kernel(hi, lo, z)
}

/// Fill `out` with independent N(0, 1) draws from `rng` (one 64-bit output per pair; an odd
/// length uses the first value of a last pair).
pub fn fill_normals(rng: &mut Rng, out: &mut [f32]) {
    const PAIRS: usize = 64;
    let (mut hi, mut lo) = ([0i32; PAIRS], [0i32; PAIRS]);
    let mut z = [0f32; 2 * PAIRS];
    for chunk in out.chunks_mut(2 * PAIRS) {
        let pairs = chunk.len().div_ceil(2);
        for k in 0..pairs {
            // u1 in (0, 1] from the high 24 bits, u2 in [0, 1) from the next 24.
            let r = rng.next_u64();
            hi[k] = (r >> 40) as i32;
            lo[k] = ((r >> 16) & 0x00ff_ffff) as i32;
        }
        #[cfg(target_arch = "x86_64")]
        if crate::batch::use_avx2() {
            // SAFETY: the CPU has AVX2.
            unsafe { kernel_avx2(&hi[..pairs], &lo[..pairs], &mut z) };
            chunk.copy_from_slice(&z[..chunk.len()]);
            continue;
        }
        kernel(&hi[..pairs], &lo[..pairs], &mut z);
        chunk.copy_from_slice(&z[..chunk.len()]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cos_sin_are_accurate_on_the_whole_turn() {
        for k in 0..4096 {
            let u = k as f32 / 4096.0;
            let (c, s) = cos_sin_turn(u);
            let a = std::f64::consts::TAU * u as f64;
            assert!((c as f64 - a.cos()).abs() < 2e-6, "cos at {u}");
            assert!((s as f64 - a.sin()).abs() < 2e-6, "sin at {u}");
        }
    }

    #[test]
    fn draws_have_normal_moments_and_are_seeded() {
        let n = 400_001;
        let mut z = vec![0f32; n];
        fill_normals(&mut Rng::new(3), &mut z);
        let mut again = vec![0f32; n];
        fill_normals(&mut Rng::new(3), &mut again);
        assert_eq!(z, again);
        let m = z.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
        let var = z.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / n as f64;
        let k4 = z.iter().map(|&v| (v as f64 - m).powi(4)).sum::<f64>() / n as f64 / (var * var);
        // Standard errors: mean 1.6e-3, variance 2.2e-3, kurtosis 7.7e-3.
        assert!(m.abs() < 8e-3, "mean {m}");
        assert!((var - 1.0).abs() < 1.1e-2, "variance {var}");
        assert!((k4 - 3.0).abs() < 4e-2, "kurtosis {k4}");
        // Tail mass beyond 2 and 3 sigma (4.55 % and 0.27 %), and the pairs are uncorrelated.
        let frac = |t: f32| z.iter().filter(|v| v.abs() > t).count() as f64 / n as f64;
        assert!((frac(2.0) - 0.0455).abs() < 1.5e-3, "{}", frac(2.0));
        assert!((frac(3.0) - 0.0027).abs() < 4e-4, "{}", frac(3.0));
        let c = z.chunks_exact(2).map(|p| (p[0] * p[1]) as f64).sum::<f64>() / (n / 2) as f64;
        assert!(c.abs() < 1e-2, "pair correlation {c}");
    }
}
