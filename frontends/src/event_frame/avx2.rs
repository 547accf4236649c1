//! Hand-written AVX2 kernels of the event frames, bit-identical to the scalar code of
//! [`super`] (the module tests compare both).
//!
//! Exactness: the same IEEE-754 `f32` operations in the same order per lane as the scalar
//! reference (separate multiplies and adds, no fused multiply-add), and the same `f64` sums
//! of the lanes in the same order.

use std::arch::x86_64::*;

/// [`super::vote_stats_scalar`] with the eight accumulator lanes in `ymm` registers.
///
/// # Safety
/// The CPU must support AVX2 (the caller checks it).
#[target_feature(enable = "avx2")]
pub(super) unsafe fn vote_stats(votes: &[f32]) -> (f64, f64, f64) {
    let (mut s1, mut s2, mut n) = (0.0f64, 0.0f64, 0.0f64);
    let one = _mm256_set1_ps(1.0);
    let zero = _mm256_setzero_ps();
    for block in votes.chunks(super::STATS_BLOCK) {
        let (mut a1, mut a2, mut an) = (zero, zero, zero);
        let mut it = block.chunks_exact(8);
        for l in &mut it {
            // SAFETY: `l` holds 8 `f32`; unaligned load.
            let v = unsafe { _mm256_loadu_ps(l.as_ptr()) };
            a1 = _mm256_add_ps(a1, v);
            a2 = _mm256_add_ps(a2, _mm256_mul_ps(v, v));
            // `v != 0.0` (true for NaN, as in Rust): not-equal, unordered.
            let nz = _mm256_cmp_ps::<_CMP_NEQ_UQ>(v, zero);
            an = _mm256_add_ps(an, _mm256_and_ps(nz, one));
        }
        let (mut b1, mut b2, mut bn) = ([0.0f32; 8], [0.0f32; 8], [0.0f32; 8]);
        // SAFETY: each array holds 8 `f32`; unaligned stores.
        unsafe {
            _mm256_storeu_ps(b1.as_mut_ptr(), a1);
            _mm256_storeu_ps(b2.as_mut_ptr(), a2);
            _mm256_storeu_ps(bn.as_mut_ptr(), an);
        }
        super::stats_tail(it.remainder(), &mut b1, &mut b2, &mut bn);
        s1 += super::lane_sum(&b1);
        s2 += super::lane_sum(&b2);
        n += super::lane_sum(&bn);
    }
    (s1, s2, n)
}
