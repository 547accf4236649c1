//! Hand-written AVX2 kernels of the KLT tracker, bit-identical to the scalar code of
//! [`super`] (the module tests compare both on random inputs).
//!
//! Exactness: every kernel performs the same IEEE-754 `f32` operations in the same order as
//! its scalar counterpart (separate multiplies and adds, no fused multiply-add), and integer
//! sums are exact, so the lane order of the accumulation does not matter. `floor` of a value
//! `|v| < 2^31` equals the scalar `ifloor`, which is all the kernels need (the callers keep
//! every sample position inside the padded image).

use std::arch::x86_64::*;

/// Sum of the four `i64` lanes.
#[inline]
#[target_feature(enable = "avx2")]
fn hsum_i64(v: __m256i) -> i64 {
    let lo = _mm256_castsi256_si128(v);
    let hi = _mm256_extracti128_si256::<1>(v);
    let s = _mm_add_epi64(lo, hi);
    _mm_cvtsi128_si64(s) + _mm_extract_epi64::<1>(s)
}

/// The eight `i32` lanes of `v` as eight `i16` (saturating; the callers' values fit).
#[inline]
#[target_feature(enable = "avx2")]
fn pack8(v: __m256i) -> __m128i {
    _mm_packs_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256::<1>(v))
}

/// `a += pairwise products of the i16 lanes of x and y`, widened to `i64`.
/// Each pair sum fits `i32`: `2 * 32767^2 < 2^31`.
#[inline]
#[target_feature(enable = "avx2")]
fn madd_acc(acc: __m256i, x: __m128i, y: __m128i) -> __m256i {
    _mm256_add_epi64(acc, _mm256_cvtepi32_epi64(_mm_madd_epi16(x, y)))
}

/// One row of the warped template (`super::template_warped`) for the sample positions
/// `xs[k], ys[k]` (`xs.len()` a multiple of 8, at most `iv.len()`), writing intensity x 32 and
/// the mapped derivatives; returns the row's `(sum ix^2, sum ix iy, sum iy^2)`.
///
/// # Safety
/// For every `k`, with `fx = floor(xs[k])`, `fy = floor(ys[k])` and
/// `i = origin + fy * stride + fx`: `i >= 0`, `i + stride + 3 < img.len()` and
/// `i + stride + 1 < deriv.len()`; `img.len() < 2^31`. (Gathers read 4 bytes at `i` and at
/// `i + stride`, and the derivative pairs at `i, i + 1, i + stride, i + stride + 1`.)
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn warped_row(
    img: &[u8],
    deriv: &[[i16; 2]],
    origin: isize,
    stride: usize,
    xs: &[f32],
    ys: &[f32],
    at: [[f32; 2]; 2],
    iv: &mut [i16],
    dx: &mut [i16],
    dy: &mut [i16],
) -> (i64, i64, i64) {
    let n = xs.len();
    debug_assert!(n.is_multiple_of(8) && ys.len() == n && iv.len() >= n);
    debug_assert!(dx.len() >= n && dy.len() >= n && img.len() < (1 << 31));
    let one = _mm256_set1_ps(1.0);
    let half = _mm256_set1_ps(0.5);
    let c32 = _mm256_set1_ps(32.0);
    let (t00, t01) = (_mm256_set1_ps(at[0][0]), _mm256_set1_ps(at[0][1]));
    let (t10, t11) = (_mm256_set1_ps(at[1][0]), _mm256_set1_ps(at[1][1]));
    let vstride = _mm256_set1_epi32(stride as i32);
    let vorigin = _mm256_set1_epi32(origin as i32);
    let one_i = _mm256_set1_epi32(1);
    let lo_lim = _mm256_set1_epi32(-32767);
    let hi_lim = _mm256_set1_epi32(32767);
    let m8 = _mm256_set1_epi32(0xff);
    let pimg = img.as_ptr() as *const i32;
    let pder = deriv.as_ptr() as *const i32;
    let (mut s11, mut s12, mut s22) = (
        _mm256_setzero_si256(),
        _mm256_setzero_si256(),
        _mm256_setzero_si256(),
    );
    let mut k = 0;
    while k < n {
        // SAFETY: k + 8 <= n <= xs.len() = ys.len().
        let (sx, sy) = unsafe {
            (
                _mm256_loadu_ps(xs.as_ptr().add(k)),
                _mm256_loadu_ps(ys.as_ptr().add(k)),
            )
        };
        let (fx, fy) = (_mm256_floor_ps(sx), _mm256_floor_ps(sy));
        let (a, b) = (_mm256_sub_ps(sx, fx), _mm256_sub_ps(sy, fy));
        let idx = _mm256_add_epi32(
            vorigin,
            _mm256_add_epi32(
                _mm256_mullo_epi32(_mm256_cvttps_epi32(fy), vstride),
                _mm256_cvttps_epi32(fx),
            ),
        );
        let idx_s = _mm256_add_epi32(idx, vstride);
        let (oma, omb) = (_mm256_sub_ps(one, a), _mm256_sub_ps(one, b));
        let w00 = _mm256_mul_ps(oma, omb);
        let w01 = _mm256_mul_ps(a, omb);
        let w10 = _mm256_mul_ps(oma, b);
        let w11 = _mm256_mul_ps(a, b);
        // SAFETY: the caller guarantees the gathered bytes and pairs are inside the buffers.
        let (g0, g1, d00, d01, d10, d11) = unsafe {
            (
                _mm256_i32gather_epi32::<1>(pimg, idx),
                _mm256_i32gather_epi32::<1>(pimg, idx_s),
                _mm256_i32gather_epi32::<4>(pder, idx),
                _mm256_i32gather_epi32::<4>(pder, _mm256_add_epi32(idx, one_i)),
                _mm256_i32gather_epi32::<4>(pder, idx_s),
                _mm256_i32gather_epi32::<4>(pder, _mm256_add_epi32(idx_s, one_i)),
            )
        };
        let byte = |g: __m256i, sh: i32| -> __m256 {
            let v = if sh == 0 {
                g
            } else {
                _mm256_srli_epi32::<8>(g)
            };
            _mm256_cvtepi32_ps(_mm256_and_si256(v, m8))
        };
        let (p00, p01, p10, p11) = (byte(g0, 0), byte(g0, 8), byte(g1, 0), byte(g1, 8));
        let bil = |v00: __m256, v01: __m256, v10: __m256, v11: __m256| -> __m256 {
            _mm256_add_ps(
                _mm256_add_ps(
                    _mm256_add_ps(_mm256_mul_ps(w00, v00), _mm256_mul_ps(w01, v01)),
                    _mm256_mul_ps(w10, v10),
                ),
                _mm256_mul_ps(w11, v11),
            )
        };
        let v = bil(p00, p01, p10, p11);
        // Little-endian `[i16; 2]`: the low half is the x derivative.
        let lo16 =
            |d: __m256i| _mm256_cvtepi32_ps(_mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(d)));
        let hi16 = |d: __m256i| _mm256_cvtepi32_ps(_mm256_srai_epi32::<16>(d));
        let gx = bil(lo16(d00), lo16(d01), lo16(d10), lo16(d11));
        let gy = bil(hi16(d00), hi16(d01), hi16(d10), hi16(d11));
        let map = |c0: __m256, c1: __m256| -> __m256i {
            let t = _mm256_add_ps(
                _mm256_add_ps(_mm256_mul_ps(c0, gx), _mm256_mul_ps(c1, gy)),
                half,
            );
            let i = _mm256_cvttps_epi32(_mm256_floor_ps(t));
            _mm256_min_epi32(_mm256_max_epi32(i, lo_lim), hi_lim)
        };
        let ix = pack8(map(t00, t01));
        let iy = pack8(map(t10, t11));
        let ival = pack8(_mm256_cvttps_epi32(_mm256_add_ps(
            _mm256_mul_ps(v, c32),
            half,
        )));
        // SAFETY: k + 8 <= n <= the lengths of iv, dx, dy.
        unsafe {
            _mm_storeu_si128(iv.as_mut_ptr().add(k) as *mut __m128i, ival);
            _mm_storeu_si128(dx.as_mut_ptr().add(k) as *mut __m128i, ix);
            _mm_storeu_si128(dy.as_mut_ptr().add(k) as *mut __m128i, iy);
        }
        s11 = madd_acc(s11, ix, ix);
        s12 = madd_acc(s12, ix, iy);
        s22 = madd_acc(s22, iy, iy);
        k += 8;
    }
    (hsum_i64(s11), hsum_i64(s12), hsum_i64(s22))
}
