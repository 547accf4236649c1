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
/// `i = origin + fy * stride + fx`: `i >= 0`, `i + stride + 1 < img.len()` and
/// `i + stride + 1 < deriv.len()`; `img.len() < 2^31`. (It reads 2 bytes at `i` and at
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
    let lo_lim = _mm256_set1_epi32(-32767);
    let hi_lim = _mm256_set1_epi32(32767);
    let m8 = _mm256_set1_epi32(0xff);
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
        let (oma, omb) = (_mm256_sub_ps(one, a), _mm256_sub_ps(one, b));
        let w00 = _mm256_mul_ps(oma, omb);
        let w01 = _mm256_mul_ps(a, omb);
        let w10 = _mm256_mul_ps(oma, b);
        let w11 = _mm256_mul_ps(a, b);
        // The 2 x 2 neighbourhoods by scalar loads (cheaper than gathers here): per lane the
        // byte pair at i and at i + stride, the derivative pairs (i, i + 1) and one row down.
        let mut lane = [0i32; 8];
        // SAFETY: 8 i32 into an 8-element array.
        unsafe { _mm256_storeu_si256(lane.as_mut_ptr() as *mut __m256i, idx) };
        let (mut q0, mut q1) = ([0u16; 8], [0u16; 8]);
        let (mut e0, mut e1) = ([0u64; 8], [0u64; 8]);
        for l in 0..8 {
            let i = lane[l] as usize;
            // SAFETY: the caller guarantees i + stride + 1 < img.len() and
            // i + stride + 1 < deriv.len() (unaligned reads of 2 bytes and 2 pairs).
            unsafe {
                q0[l] = (img.as_ptr().add(i) as *const u16).read_unaligned();
                q1[l] = (img.as_ptr().add(i + stride) as *const u16).read_unaligned();
                e0[l] = (deriv.as_ptr().add(i) as *const u64).read_unaligned();
                e1[l] = (deriv.as_ptr().add(i + stride) as *const u64).read_unaligned();
            }
        }
        // SAFETY: reads of the local arrays above (16 bytes each, 64 bytes for e0, e1).
        let (g0, g1, a0, a1, b0, b1) = unsafe {
            (
                _mm256_cvtepu16_epi32(_mm_loadu_si128(q0.as_ptr() as *const __m128i)),
                _mm256_cvtepu16_epi32(_mm_loadu_si128(q1.as_ptr() as *const __m128i)),
                _mm256_loadu_si256(e0.as_ptr() as *const __m256i),
                _mm256_loadu_si256(e0.as_ptr().add(4) as *const __m256i),
                _mm256_loadu_si256(e1.as_ptr() as *const __m256i),
                _mm256_loadu_si256(e1.as_ptr().add(4) as *const __m256i),
            )
        };
        // (pair at i, pair at i + 1) per lane -> the pairs at i of lanes 0..8, and at i + 1.
        let split = |a: __m256i, b: __m256i| -> (__m256i, __m256i) {
            let (fa, fb) = (_mm256_castsi256_ps(a), _mm256_castsi256_ps(b));
            // Lanes (0, 1, 4, 5 | 2, 3, 6, 7); the 64-bit permute restores 0..8.
            let even = _mm256_castps_si256(_mm256_shuffle_ps::<0b10_00_10_00>(fa, fb));
            let odd = _mm256_castps_si256(_mm256_shuffle_ps::<0b11_01_11_01>(fa, fb));
            (
                _mm256_permute4x64_epi64::<0b11_01_10_00>(even),
                _mm256_permute4x64_epi64::<0b11_01_10_00>(odd),
            )
        };
        let ((d00, d01), (d10, d11)) = (split(a0, a1), split(b0, b1));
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

/// Broadcast the `i16` pair `(lo, hi)` to every 32-bit lane (the operand of `madd` against
/// interleaved `(p[x], p[x + 1])`).
#[inline]
#[target_feature(enable = "avx2")]
fn pair(lo: i32, hi: i32) -> __m256i {
    _mm256_set1_epi32(((hi as u32) << 16 | (lo as u32 & 0xffff)) as i32)
}

/// `J` of 16 window columns starting at `p0` (rows `p0` and `p1`), OpenCV's fixed-point
/// bilinear interpolation with 5 fractional bits, as 16 `i16` in column order.
///
/// # Safety
/// 17 bytes readable at `p0` and at `p1`.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn interp16(p0: *const u8, p1: *const u8, w01: __m256i, w23: __m256i) -> __m256i {
    // SAFETY: the caller guarantees 17 readable bytes at p0 and p1.
    let (a0, a1, b0, b1) = unsafe {
        (
            _mm256_cvtepu8_epi16(_mm_loadu_si128(p0 as *const __m128i)),
            _mm256_cvtepu8_epi16(_mm_loadu_si128(p0.add(1) as *const __m128i)),
            _mm256_cvtepu8_epi16(_mm_loadu_si128(p1 as *const __m128i)),
            _mm256_cvtepu8_epi16(_mm_loadu_si128(p1.add(1) as *const __m128i)),
        )
    };
    let round = _mm256_set1_epi32(1 << (super::W_BITS - 5 - 1));
    // unpacklo/hi interleave within 128-bit lanes (columns 0-3 | 8-11 and 4-7 | 12-15);
    // packs_epi32 undoes exactly that split, so the result is in column order.
    let lo = _mm256_add_epi32(
        _mm256_madd_epi16(_mm256_unpacklo_epi16(a0, a1), w01),
        _mm256_madd_epi16(_mm256_unpacklo_epi16(b0, b1), w23),
    );
    let hi = _mm256_add_epi32(
        _mm256_madd_epi16(_mm256_unpackhi_epi16(a0, a1), w01),
        _mm256_madd_epi16(_mm256_unpackhi_epi16(b0, b1), w23),
    );
    let sh = |v: __m256i| _mm256_srai_epi32::<{ super::W_BITS - 5 }>(_mm256_add_epi32(v, round));
    _mm256_packs_epi32(sh(lo), sh(hi))
}

/// The 8-column form of [`interp16`] (9 bytes readable at `p0` and `p1`).
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn interp8(p0: *const u8, p1: *const u8, w01: __m256i, w23: __m256i) -> __m128i {
    // SAFETY: the caller guarantees 9 readable bytes at p0 and p1.
    let (a0, a1, b0, b1) = unsafe {
        (
            _mm_cvtepu8_epi16(_mm_loadl_epi64(p0 as *const __m128i)),
            _mm_cvtepu8_epi16(_mm_loadl_epi64(p0.add(1) as *const __m128i)),
            _mm_cvtepu8_epi16(_mm_loadl_epi64(p1 as *const __m128i)),
            _mm_cvtepu8_epi16(_mm_loadl_epi64(p1.add(1) as *const __m128i)),
        )
    };
    let (w01, w23) = (_mm256_castsi256_si128(w01), _mm256_castsi256_si128(w23));
    let round = _mm_set1_epi32(1 << (super::W_BITS - 5 - 1));
    let lo = _mm_add_epi32(
        _mm_madd_epi16(_mm_unpacklo_epi16(a0, a1), w01),
        _mm_madd_epi16(_mm_unpacklo_epi16(b0, b1), w23),
    );
    let hi = _mm_add_epi32(
        _mm_madd_epi16(_mm_unpackhi_epi16(a0, a1), w01),
        _mm_madd_epi16(_mm_unpackhi_epi16(b0, b1), w23),
    );
    let sh = |v: __m128i| _mm_srai_epi32::<{ super::W_BITS - 5 }>(_mm_add_epi32(v, round));
    _mm_packs_epi32(sh(lo), sh(hi))
}

/// Add the `i32` lanes of `v` to the `i64` accumulator `acc`.
#[inline]
#[target_feature(enable = "avx2")]
fn widen_add(acc: __m256i, v: __m256i) -> __m256i {
    let lo = _mm256_cvtepi32_epi64(_mm256_castsi256_si128(v));
    let hi = _mm256_cvtepi32_epi64(_mm256_extracti128_si256::<1>(v));
    _mm256_add_epi64(acc, _mm256_add_epi64(lo, hi))
}

/// `sum (J - I) * (Ix, Iy)` over the window whose top-left sample is `img[base]` (the scalar
/// `super::residual_impl`), with the template `iv, dx, dy` (row-major, `win` per row).
///
/// Exactness: `|J - I| <= 8161` and `|Ix|, |Iy| <= 32767`, so a lane of 8 products stays below
/// `2^31`; the `i32` lanes are flushed into `i64` before they hold more than 8.
///
/// # Safety
/// `base + win * stride + win < img.len()` (the window and one more row and column) and
/// `iv, dx, dy` hold `win * win` values.
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn residual(
    img: &[u8],
    base: usize,
    stride: usize,
    win: usize,
    w: (i32, i32, i32, i32),
    iv: &[i16],
    dx: &[i16],
    dy: &[i16],
) -> (i64, i64) {
    debug_assert!(base + win * stride + win < img.len() && iv.len() >= win * win);
    let (w01, w23) = (pair(w.0, w.1), pair(w.2, w.3));
    let (mut acc1, mut acc2) = (_mm256_setzero_si256(), _mm256_setzero_si256());
    let (mut t1, mut t2) = (0i64, 0i64);
    let p = img.as_ptr();
    for y in 0..win {
        // SAFETY: rows y and y + 1 of the window, columns 0..=win, are inside img.
        let (r0, r1) = unsafe { (p.add(base + y * stride), p.add(base + (y + 1) * stride)) };
        let k = y * win;
        let (mut s1, mut s2) = (_mm256_setzero_si256(), _mm256_setzero_si256());
        let mut products = 0;
        let mut x = 0;
        while x + 16 <= win {
            if products + 2 > 8 {
                acc1 = widen_add(acc1, s1);
                acc2 = widen_add(acc2, s2);
                (s1, s2, products) = (_mm256_setzero_si256(), _mm256_setzero_si256(), 0);
            }
            // SAFETY: x + 16 <= win: 17 bytes of each row, 16 template values.
            unsafe {
                let j = interp16(r0.add(x), r1.add(x), w01, w23);
                let d = _mm256_sub_epi16(j, _mm256_loadu_si256(iv.as_ptr().add(k + x) as _));
                s1 = _mm256_add_epi32(
                    s1,
                    _mm256_madd_epi16(d, _mm256_loadu_si256(dx.as_ptr().add(k + x) as _)),
                );
                s2 = _mm256_add_epi32(
                    s2,
                    _mm256_madd_epi16(d, _mm256_loadu_si256(dy.as_ptr().add(k + x) as _)),
                );
            }
            products += 2;
            x += 16;
        }
        if x + 8 <= win {
            if products + 2 > 8 {
                acc1 = widen_add(acc1, s1);
                acc2 = widen_add(acc2, s2);
                (s1, s2) = (_mm256_setzero_si256(), _mm256_setzero_si256());
            }
            // SAFETY: x + 8 <= win: 9 bytes of each row, 8 template values.
            unsafe {
                let j = interp8(r0.add(x), r1.add(x), w01, w23);
                let d = _mm_sub_epi16(j, _mm_loadu_si128(iv.as_ptr().add(k + x) as _));
                let m1 = _mm_madd_epi16(d, _mm_loadu_si128(dx.as_ptr().add(k + x) as _));
                let m2 = _mm_madd_epi16(d, _mm_loadu_si128(dy.as_ptr().add(k + x) as _));
                s1 = _mm256_add_epi32(s1, _mm256_zextsi128_si256(m1));
                s2 = _mm256_add_epi32(s2, _mm256_zextsi128_si256(m2));
            }
            x += 8;
        }
        acc1 = widen_add(acc1, s1);
        acc2 = widen_add(acc2, s2);
        // Scalar tail (win not a multiple of 8).
        // SAFETY: columns x..=win of rows y, y + 1 are inside img (see above).
        let (q0, q1) = unsafe {
            (
                std::slice::from_raw_parts(r0, win + 1),
                std::slice::from_raw_parts(r1, win + 1),
            )
        };
        for c in x..win {
            let jv = (q0[c] as i32 * w.0
                + q0[c + 1] as i32 * w.1
                + q1[c] as i32 * w.2
                + q1[c + 1] as i32 * w.3
                + (1 << (super::W_BITS - 5 - 1)))
                >> (super::W_BITS - 5);
            let diff = (jv - iv[k + c] as i32) as i64;
            t1 += diff * dx[k + c] as i64;
            t2 += diff * dy[k + c] as i64;
        }
    }
    (hsum_i64(acc1) + t1, hsum_i64(acc2) + t2)
}

/// `sum |J - I|` over the window (the final residual of `super::solve_level`); same layout and
/// safety contract as [`residual`].
#[target_feature(enable = "avx2")]
pub(super) unsafe fn abs_err(
    img: &[u8],
    base: usize,
    stride: usize,
    win: usize,
    w: (i32, i32, i32, i32),
    iv: &[i16],
) -> i64 {
    debug_assert!(base + win * stride + win < img.len() && iv.len() >= win * win);
    let (w01, w23) = (pair(w.0, w.1), pair(w.2, w.3));
    let ones = _mm256_set1_epi16(1);
    // |J - I| <= 8161 per column: an i32 lane of a 64 x 64 window stays far below 2^31.
    let mut acc = _mm256_setzero_si256();
    let mut tail = 0i64;
    let p = img.as_ptr();
    for y in 0..win {
        // SAFETY: as in `residual`.
        let (r0, r1) = unsafe { (p.add(base + y * stride), p.add(base + (y + 1) * stride)) };
        let k = y * win;
        let mut x = 0;
        while x + 16 <= win {
            // SAFETY: as in `residual`.
            unsafe {
                let j = interp16(r0.add(x), r1.add(x), w01, w23);
                let d = _mm256_sub_epi16(j, _mm256_loadu_si256(iv.as_ptr().add(k + x) as _));
                acc = _mm256_add_epi32(acc, _mm256_madd_epi16(_mm256_abs_epi16(d), ones));
            }
            x += 16;
        }
        if x + 8 <= win {
            // SAFETY: as in `residual`.
            unsafe {
                let j = interp8(r0.add(x), r1.add(x), w01, w23);
                let d = _mm_sub_epi16(j, _mm_loadu_si128(iv.as_ptr().add(k + x) as _));
                let m = _mm_madd_epi16(_mm_abs_epi16(d), _mm256_castsi256_si128(ones));
                acc = _mm256_add_epi32(acc, _mm256_zextsi128_si256(m));
            }
            x += 8;
        }
        // SAFETY: as in `residual`.
        let (q0, q1) = unsafe {
            (
                std::slice::from_raw_parts(r0, win + 1),
                std::slice::from_raw_parts(r1, win + 1),
            )
        };
        for c in x..win {
            let jv = (q0[c] as i32 * w.0
                + q0[c + 1] as i32 * w.1
                + q1[c] as i32 * w.2
                + q1[c + 1] as i32 * w.3
                + (1 << (super::W_BITS - 5 - 1)))
                >> (super::W_BITS - 5);
            tail += (jv - iv[k + c] as i32).abs() as i64;
        }
    }
    hsum_i64(widen_add(_mm256_setzero_si256(), acc)) + tail
}

/// Fixed-point bilinear interpolation of 16 consecutive `i16` of an interleaved `(Ix, Iy)`
/// row (`q0`, `q1`: entries `j` and `j + 2` are neighbouring pixels), OpenCV's derivative
/// rounding `(.. + 2^13) >> 14`, in entry order.
///
/// # Safety
/// 18 `i16` readable at `q0` and `q1`.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn interp_deriv16(q0: *const i16, q1: *const i16, w01: __m256i, w23: __m256i) -> __m256i {
    // SAFETY: the caller guarantees 18 readable values at q0 and q1.
    let (a0, a1, b0, b1) = unsafe {
        (
            _mm256_loadu_si256(q0 as *const __m256i),
            _mm256_loadu_si256(q0.add(2) as *const __m256i),
            _mm256_loadu_si256(q1 as *const __m256i),
            _mm256_loadu_si256(q1.add(2) as *const __m256i),
        )
    };
    let round = _mm256_set1_epi32(1 << (super::W_BITS - 1));
    let lo = _mm256_add_epi32(
        _mm256_madd_epi16(_mm256_unpacklo_epi16(a0, a1), w01),
        _mm256_madd_epi16(_mm256_unpacklo_epi16(b0, b1), w23),
    );
    let hi = _mm256_add_epi32(
        _mm256_madd_epi16(_mm256_unpackhi_epi16(a0, a1), w01),
        _mm256_madd_epi16(_mm256_unpackhi_epi16(b0, b1), w23),
    );
    let sh = |v: __m256i| _mm256_srai_epi32::<{ super::W_BITS }>(_mm256_add_epi32(v, round));
    _mm256_packs_epi32(sh(lo), sh(hi))
}

/// Split 16 interleaved `(Ix, Iy)` values of 8 pixels into `Ix` (low half) and `Iy` (high
/// half), both in pixel order.
#[inline]
#[target_feature(enable = "avx2")]
fn deinterleave(v: __m256i) -> __m256i {
    // Per 128-bit lane: the four x values, then the four y values.
    let m = _mm256_setr_epi8(
        0, 1, 4, 5, 8, 9, 12, 13, 2, 3, 6, 7, 10, 11, 14, 15, //
        0, 1, 4, 5, 8, 9, 12, 13, 2, 3, 6, 7, 10, 11, 14, 15,
    );
    let g = _mm256_shuffle_epi8(v, m);
    // 64-bit quarters (x0-3, y0-3, x4-7, y4-7) -> (x0-3, x4-7, y0-3, y4-7).
    _mm256_permute4x64_epi64::<0b11_01_10_00>(g)
}

/// The first `n` columns (`n` a multiple of 8) of one row of OpenCV's fixed-point template
/// (`super::template_fixed_impl`): intensity with 5 fractional bits from image rows `r0, r1`
/// and the interpolated derivatives from the interleaved derivative rows `d0, d1`; returns
/// the row's `(sum Ix^2, sum Ix Iy, sum Iy^2)`.
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2")]
pub(super) fn fixed_row(
    r0: &[u8],
    r1: &[u8],
    d0: &[i16],
    d1: &[i16],
    n: usize,
    w: (i32, i32, i32, i32),
    iv: &mut [i16],
    dx: &mut [i16],
    dy: &mut [i16],
) -> (i64, i64, i64) {
    assert!(n.is_multiple_of(8) && r0.len() > n && r1.len() > n);
    assert!(d0.len() >= 2 * n + 2 && d1.len() >= 2 * n + 2);
    assert!(iv.len() >= n && dx.len() >= n && dy.len() >= n);
    let (w01, w23) = (pair(w.0, w.1), pair(w.2, w.3));
    // |Ix|, |Iy| <= 4080: a lane of <= 16 products stays below 2^31 (rows of <= 64 px).
    let (mut s11, mut s12, mut s22) = (
        _mm256_setzero_si256(),
        _mm256_setzero_si256(),
        _mm256_setzero_si256(),
    );
    let mut x = 0;
    while x < n {
        // SAFETY (all pointer reads and writes below): x + 8 <= n, and the asserted lengths
        // cover 9 bytes of r0, r1 from x, 18 values of d0, d1 from 2x and 8 outputs.
        let (ival, g) = unsafe {
            let ival = if x + 16 <= n {
                let j = interp16(r0.as_ptr().add(x), r1.as_ptr().add(x), w01, w23);
                _mm256_storeu_si256(iv.as_mut_ptr().add(x) as *mut __m256i, j);
                16
            } else {
                let j = interp8(r0.as_ptr().add(x), r1.as_ptr().add(x), w01, w23);
                _mm_storeu_si128(iv.as_mut_ptr().add(x) as *mut __m128i, j);
                8
            };
            let g = deinterleave(interp_deriv16(
                d0.as_ptr().add(2 * x),
                d1.as_ptr().add(2 * x),
                w01,
                w23,
            ));
            (ival, g)
        };
        let mut step = |g: __m256i, at: usize| {
            let (gx, gy) = (_mm256_castsi256_si128(g), _mm256_extracti128_si256::<1>(g));
            // SAFETY: at + 8 <= n <= dx.len(), dy.len().
            unsafe {
                _mm_storeu_si128(dx.as_mut_ptr().add(at) as *mut __m128i, gx);
                _mm_storeu_si128(dy.as_mut_ptr().add(at) as *mut __m128i, gy);
            }
            s11 = _mm256_add_epi32(s11, _mm256_zextsi128_si256(_mm_madd_epi16(gx, gx)));
            s12 = _mm256_add_epi32(s12, _mm256_zextsi128_si256(_mm_madd_epi16(gx, gy)));
            s22 = _mm256_add_epi32(s22, _mm256_zextsi128_si256(_mm_madd_epi16(gy, gy)));
        };
        step(g, x);
        if ival == 16 {
            // SAFETY: x + 16 <= n: 18 values of d0, d1 from 2 (x + 8).
            let g2 = unsafe {
                deinterleave(interp_deriv16(
                    d0.as_ptr().add(2 * x + 16),
                    d1.as_ptr().add(2 * x + 16),
                    w01,
                    w23,
                ))
            };
            step(g2, x + 8);
        }
        x += ival;
    }
    let z = _mm256_setzero_si256();
    (
        hsum_i64(widen_add(z, s11)),
        hsum_i64(widen_add(z, s12)),
        hsum_i64(widen_add(z, s22)),
    )
}

/// Transpose 8 x 8 `f32` (`c[j]` lane `i` -> result `i` lane `j`).
#[inline]
#[target_feature(enable = "avx2")]
fn transpose8(c: [__m256; 8]) -> [__m256; 8] {
    let t0 = _mm256_unpacklo_ps(c[0], c[1]);
    let t1 = _mm256_unpackhi_ps(c[0], c[1]);
    let t2 = _mm256_unpacklo_ps(c[2], c[3]);
    let t3 = _mm256_unpackhi_ps(c[2], c[3]);
    let t4 = _mm256_unpacklo_ps(c[4], c[5]);
    let t5 = _mm256_unpackhi_ps(c[4], c[5]);
    let t6 = _mm256_unpacklo_ps(c[6], c[7]);
    let t7 = _mm256_unpackhi_ps(c[6], c[7]);
    let u0 = _mm256_shuffle_ps::<0x44>(t0, t2);
    let u1 = _mm256_shuffle_ps::<0xEE>(t0, t2);
    let u2 = _mm256_shuffle_ps::<0x44>(t1, t3);
    let u3 = _mm256_shuffle_ps::<0xEE>(t1, t3);
    let u4 = _mm256_shuffle_ps::<0x44>(t4, t6);
    let u5 = _mm256_shuffle_ps::<0xEE>(t4, t6);
    let u6 = _mm256_shuffle_ps::<0x44>(t5, t7);
    let u7 = _mm256_shuffle_ps::<0xEE>(t5, t7);
    [
        _mm256_permute2f128_ps::<0x20>(u0, u4),
        _mm256_permute2f128_ps::<0x20>(u1, u5),
        _mm256_permute2f128_ps::<0x20>(u2, u6),
        _mm256_permute2f128_ps::<0x20>(u3, u7),
        _mm256_permute2f128_ps::<0x31>(u0, u4),
        _mm256_permute2f128_ps::<0x31>(u1, u5),
        _mm256_permute2f128_ps::<0x31>(u2, u6),
        _mm256_permute2f128_ps::<0x31>(u3, u7),
    ]
}

/// Sample positions of `rows` template rows of `win` columns, row-major into `out`: row `r`
/// starts at `start[r]` and each next column adds `step` once (the scalar code's chain
/// `s <- s + step`, evaluated for 8 rows at a time in the lanes of one register, then
/// transposed; the values are the same). Rows past the last multiple of 8 are left to the
/// caller; returns how many rows were written.
#[target_feature(enable = "avx2")]
pub(super) fn positions(start: &[f32], step: f32, win: usize, out: &mut [f32]) -> usize {
    let rows = start.len() / 8 * 8;
    assert!(out.len() >= start.len() * win);
    let vstep = _mm256_set1_ps(step);
    for g in (0..rows).step_by(8) {
        // SAFETY: g + 8 <= rows <= start.len().
        let mut v = unsafe { _mm256_loadu_ps(start.as_ptr().add(g)) };
        let mut c = 0;
        while c < win {
            let mut cols = [_mm256_setzero_ps(); 8];
            for col in cols.iter_mut() {
                *col = v;
                v = _mm256_add_ps(v, vstep);
            }
            let t = transpose8(cols);
            let n = (win - c).min(8);
            for (r, row) in t.iter().enumerate() {
                let o = (g + r) * win + c;
                if n == 8 {
                    // SAFETY: o + 8 <= (g + r + 1) * win <= out.len().
                    unsafe { _mm256_storeu_ps(out.as_mut_ptr().add(o), *row) };
                } else {
                    let mut tmp = [0.0f32; 8];
                    // SAFETY: 8 floats into an 8-element array.
                    unsafe { _mm256_storeu_ps(tmp.as_mut_ptr(), *row) };
                    out[o..o + n].copy_from_slice(&tmp[..n]);
                }
            }
            c += 8;
        }
    }
    rows
}
