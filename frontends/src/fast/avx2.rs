//! AVX2 segment test of FAST-9 on 32 pixels at a time (the same corner set as the scalar
//! `super::test_pixel`; the module tests compare both).
//!
//! For the 32 pixels `p` of a row chunk, the 16 circle pixels are 16 unaligned loads at fixed
//! offsets. `bright_k = I(x_k) > sat(I(p) + t)` and `dark_k = I(x_k) < sat(I(p) - t)` as byte
//! masks (unsigned compares via the sign-flip trick); the arc test ANDs cyclically shifted
//! masks (arcs of 2, 4, 8, then 8 + 1 = 9) and ORs the 16 arc starts. A chunk whose four
//! quadruple conditions (the quick test of `super::strong_quick_row`) fail in every lane is
//! skipped after those.

use std::arch::x86_64::*;

/// Arc-of-9 mask over the 16 cyclic circle masks `m`.
#[inline]
#[target_feature(enable = "avx2")]
fn arc9(m: &[__m256i; 16]) -> __m256i {
    let a: [__m256i; 16] = std::array::from_fn(|k| _mm256_and_si256(m[k], m[(k + 1) & 15]));
    let c: [__m256i; 16] = std::array::from_fn(|k| _mm256_and_si256(a[k], a[(k + 2) & 15]));
    let mut out = _mm256_setzero_si256();
    for k in 0..16 {
        let e = _mm256_and_si256(c[k], c[(k + 4) & 15]);
        out = _mm256_or_si256(out, _mm256_and_si256(e, m[(k + 8) & 15]));
    }
    out
}

/// Largest minimum over the 16 cyclic arcs of 9 of the byte lanes of `m`.
#[inline]
#[target_feature(enable = "avx2")]
fn max_min_arc9(m: &[__m256i; 16]) -> __m256i {
    let a: [__m256i; 16] = std::array::from_fn(|k| _mm256_min_epu8(m[k], m[(k + 1) & 15]));
    let c: [__m256i; 16] = std::array::from_fn(|k| _mm256_min_epu8(a[k], a[(k + 2) & 15]));
    let mut out = _mm256_setzero_si256();
    for k in 0..16 {
        let e = _mm256_min_epu8(c[k], c[(k + 4) & 15]);
        out = _mm256_max_epu8(out, _mm256_min_epu8(e, m[(k + 8) & 15]));
    }
    out
}

/// Bit `i` set when the pixel at buffer index `i0 + i` passes the full segment test for
/// `threshold` (`off`: the circle offsets for the image's stride, each `|o| <= 3 + 3 stride`).
/// When any pixel does, `scores` (32 bytes) receives the OpenCV score of every corner lane and
/// 0 elsewhere; otherwise it is left alone (the caller's map is zeroed).
///
/// Score: with `d_k = I(p) - I(x_k)`, `max(t, max_arcs min d, max_arcs min (-d)) - 1`
/// (`super::corner_score`). Since `t >= 0`, the arc minima may be taken of the saturated
/// differences `max(d, 0) = subs_epu8(I(p), I(x_k))` and `max(-d, 0)`, all in `u8`.
///
/// # Safety
/// Every circle pixel of the 32 pixels is inside `data`: `i0 >= 3 + 3 stride` and
/// `i0 + 3 + 3 stride + 32 <= data.len()`.
#[target_feature(enable = "avx2")]
pub(super) unsafe fn segment_test32(
    data: &[u8],
    i0: usize,
    off: &[isize; 16],
    threshold: u8,
    scores: &mut [u8; 32],
) -> u32 {
    let flip = _mm256_set1_epi8(-128);
    let t = _mm256_set1_epi8(threshold as i8);
    let base = data.as_ptr();
    // SAFETY: the caller guarantees the 32 centre pixels and their circles are inside data.
    let ld =
        |o: isize| unsafe { _mm256_loadu_si256(base.offset(i0 as isize + o) as *const __m256i) };
    let raw: [__m256i; 16] = std::array::from_fn(|k| ld(off[k]));
    let v = ld(0);
    let hi = _mm256_xor_si256(_mm256_adds_epu8(v, t), flip);
    let lo = _mm256_xor_si256(_mm256_subs_epu8(v, t), flip);
    let p: [__m256i; 16] = std::array::from_fn(|k| _mm256_xor_si256(raw[k], flip));
    let b: [__m256i; 16] = std::array::from_fn(|k| _mm256_cmpgt_epi8(p[k], hi));
    let d: [__m256i; 16] = std::array::from_fn(|k| _mm256_cmpgt_epi8(lo, p[k]));
    // Quick necessary condition first: (f_j | f_{j+8}) & (f_{j+4} | f_{j+12}) for j = 0..4.
    let quick = |f: &[__m256i; 16]| {
        let mut q = _mm256_set1_epi8(-1);
        for j in 0..4 {
            let u = _mm256_and_si256(
                _mm256_or_si256(f[j], f[j + 8]),
                _mm256_or_si256(f[j + 4], f[j + 12]),
            );
            q = _mm256_and_si256(q, u);
        }
        q
    };
    let (qb, qd) = (quick(&b), quick(&d));
    let mb = _mm256_movemask_epi8(qb) as u32;
    let md = _mm256_movemask_epi8(qd) as u32;
    let mut corner = _mm256_setzero_si256();
    if mb != 0 {
        corner = arc9(&b);
    }
    if md != 0 {
        corner = _mm256_or_si256(corner, arc9(&d));
    }
    let out = _mm256_movemask_epi8(corner) as u32;
    if out != 0 {
        let sb: [__m256i; 16] = std::array::from_fn(|k| _mm256_subs_epu8(raw[k], v));
        let sd: [__m256i; 16] = std::array::from_fn(|k| _mm256_subs_epu8(v, raw[k]));
        let best = _mm256_max_epu8(_mm256_max_epu8(max_min_arc9(&sb), max_min_arc9(&sd)), t);
        let score = _mm256_subs_epu8(best, _mm256_set1_epi8(1));
        // SAFETY: scores is 32 bytes.
        unsafe {
            _mm256_storeu_si256(
                scores.as_mut_ptr() as *mut __m256i,
                _mm256_and_si256(score, corner),
            )
        };
    }
    out
}
