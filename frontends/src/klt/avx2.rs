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

/// The whole warped patch (`super::patch_sample` for every `(r, c)`, `r, c < p`, `p >= 8`,
/// row-major into `out[..p * p]`): the fixed-point position of `(r, c)` is
/// `origin + r row_step + c col_step`. Eight consecutive samples of the row-major patch per
/// step (a step may wrap to the next row); when `p^2` is not a multiple of 8 the last step
/// overlaps the one before (the same values are written twice).
///
/// Per step: the buffer index `X + Y stride` by one `madd` of the packed integer parts
/// `(X, Y)` with `(1, stride)`; the weight pairs `((128 - a)(128 - b), a (128 - b))` and
/// `((128 - a) b, a b)` by 16-bit multiplies of `(128 - a, a)` with `(128 - b, 128 - b)` and
/// `(b, b)`; the 2 x 2 pixels by one gather from the row pairs `pairs` (`pairs[2 i]`,
/// `pairs[2 i + 1]` = `img[i]`, `img[i + stride]`) or, without them, by two gathers of 4 bytes
/// at the index and one row down (the low two of each lane used); a byte shuffle widens them;
/// the interpolation by two `madd`.
///
/// # Safety
/// For every sample, with `X = x >> 16`, `Y = y >> 16`: `0 <= x, y < 2^31`,
/// `X, Y, stride < 2^15` and `Y stride + X + stride + 3 < img.len()`; `pairs`, when given,
/// holds `2 img.len()` bytes.
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2")]
pub(super) unsafe fn patch(
    img: &[u8],
    pairs: Option<&[u8]>,
    stride: usize,
    origin: [i32; 2],
    row_step: [i32; 2],
    col_step: [i32; 2],
    p: usize,
    out: &mut [i16],
) {
    let n = p * p;
    assert!(p >= 8 && out.len() >= n && stride < (1 << 15));
    const SH: i32 = (super::POS_BITS - super::FRAC_BITS) as i32;
    // Positions and columns of the 8 samples from flat index k0.
    let lanes_at = |k0: usize| {
        let (mut x, mut y, mut c) = ([0i32; 8], [0i32; 8], [0i32; 8]);
        let (mut r, mut cl) = ((k0 / p) as i32, (k0 % p) as i32);
        for l in 0..8 {
            x[l] = origin[0] + r * row_step[0] + cl * col_step[0];
            y[l] = origin[1] + r * row_step[1] + cl * col_step[1];
            c[l] = cl;
            cl += 1;
            if cl == p as i32 {
                (r, cl) = (r + 1, 0);
            }
        }
        // SAFETY: 8 i32 from each 8-element array.
        unsafe {
            (
                _mm256_loadu_si256(x.as_ptr() as *const __m256i),
                _mm256_loadu_si256(y.as_ptr() as *const __m256i),
                _mm256_loadu_si256(c.as_ptr() as *const __m256i),
            )
        }
    };
    let (mut x, mut y, mut col) = lanes_at(0);
    // Moving 8 samples on: 8 columns, or 8 - p columns and one row when the lane wraps.
    let eight = _mm256_set1_epi32(8);
    let last_col = _mm256_set1_epi32(p as i32 - 1);
    let vp = _mm256_set1_epi32(p as i32);
    let adv = |s: [i32; 2], i: usize| _mm256_set1_epi32(8 * s[i]);
    let wrap = |i: usize| _mm256_set1_epi32(row_step[i] - p as i32 * col_step[i]);
    let (adv_x, adv_y, wrap_x, wrap_y) = (adv(col_step, 0), adv(col_step, 1), wrap(0), wrap(1));
    let vstride = pair(1, stride as i32);
    let mask = _mm256_set1_epi32((1 << super::FRAC_BITS) - 1);
    let one = _mm256_set1_epi32(1 << super::FRAC_BITS);
    let one2 = pair(1 << super::FRAC_BITS, 1 << super::FRAC_BITS);
    let round = _mm256_set1_epi32(1 << (2 * super::FRAC_BITS - 5 - 1));
    // Bytes (p00, p01, p10, p11) of each lane (two gathers from the image) or
    // (p00, p10, p01, p11) (one gather from the row pairs) -> i16 pairs (p00, p01), (p10, p11).
    let spread = |b: [i8; 2]| {
        let mut m = [-128i8; 32];
        for l in 0..8 {
            (m[4 * l], m[4 * l + 2]) = (b[0] + 4 * (l as i8 % 4), b[1] + 4 * (l as i8 % 4));
        }
        // SAFETY: 32 bytes of the local array.
        unsafe { _mm256_loadu_si256(m.as_ptr() as *const __m256i) }
    };
    let (top, bottom) = match pairs {
        Some(_) => (spread([0, 2]), spread([1, 3])),
        None => (spread([0, 1]), spread([2, 3])),
    };
    debug_assert!(pairs.is_none_or(|q| q.len() >= 2 * img.len()));
    let base = img.as_ptr();
    let mut k = 0;
    loop {
        let xy = _mm256_blend_epi16::<0b1010_1010>(_mm256_srli_epi32::<16>(x), y);
        let idx = _mm256_madd_epi16(xy, vstride);
        let a = _mm256_and_si256(_mm256_srli_epi32::<SH>(x), mask);
        let b = _mm256_and_si256(_mm256_srli_epi32::<SH>(y), mask);
        // (128 - a, a) and (b, b) in the 16-bit halves of each lane.
        let pa = _mm256_add_epi32(_mm256_sub_epi32(_mm256_slli_epi32::<16>(a), a), one);
        let bb = _mm256_or_si256(b, _mm256_slli_epi32::<16>(b));
        let w_top = _mm256_mullo_epi16(pa, _mm256_sub_epi16(one2, bb));
        let w_bottom = _mm256_mullo_epi16(pa, bb);
        // SAFETY: the caller guarantees 4 readable bytes at i and at i + stride per lane, and
        // at 2 i of the row pairs (2 i + 3 < 2 img.len() <= pairs.len()).
        let g = unsafe {
            match pairs {
                Some(q) => _mm256_i32gather_epi32::<2>(q.as_ptr() as *const i32, idx),
                None => {
                    let t = _mm256_i32gather_epi32::<1>(base as *const i32, idx);
                    let b = _mm256_i32gather_epi32::<1>(base.add(stride) as *const i32, idx);
                    _mm256_blend_epi16::<0b1010_1010>(t, _mm256_slli_epi32::<16>(b))
                }
            }
        };
        let v = _mm256_add_epi32(
            _mm256_madd_epi16(_mm256_shuffle_epi8(g, top), w_top),
            _mm256_madd_epi16(_mm256_shuffle_epi8(g, bottom), w_bottom),
        );
        let v =
            _mm256_srai_epi32::<{ 2 * super::FRAC_BITS as i32 - 5 }>(_mm256_add_epi32(v, round));
        // SAFETY: k + 8 <= n <= out.len().
        unsafe { _mm_storeu_si128(out.as_mut_ptr().add(k) as *mut __m128i, pack8(v)) };
        if k + 8 >= n {
            break;
        }
        k += 8;
        if k + 8 > n {
            k = n - 8;
            (x, y, col) = lanes_at(k);
            continue;
        }
        col = _mm256_add_epi32(col, eight);
        let m = _mm256_cmpgt_epi32(col, last_col);
        col = _mm256_sub_epi32(col, _mm256_and_si256(m, vp));
        x = _mm256_add_epi32(x, _mm256_add_epi32(adv_x, _mm256_and_si256(m, wrap_x)));
        y = _mm256_add_epi32(y, _mm256_add_epi32(adv_y, _mm256_and_si256(m, wrap_y)));
    }
}

/// The warped patch when the grid is the identity (`row_step = (0, 2^16)`,
/// `col_step = (2^16, 0)`): every sample has the same fractions, so each patch row is the
/// 16- and 8-column fixed-point interpolation of two contiguous image rows with the weights
/// `w` of `super::patch_sample` (the same values); rows that are not a multiple of 8 end with
/// a group overlapping the one before. Row `r` starts at byte `first + r stride`.
///
/// # Safety
/// `first + (p - 1 + 1) stride + p < img.len()` (the patch and one more row and column).
#[target_feature(enable = "avx2")]
pub(super) unsafe fn patch_identity(
    img: &[u8],
    stride: usize,
    first: usize,
    w: (i32, i32, i32, i32),
    p: usize,
    out: &mut [i16],
) {
    assert!(p >= 8 && out.len() >= p * p);
    debug_assert!(first + p * stride + p < img.len());
    let (w01, w23) = (pair(w.0, w.1), pair(w.2, w.3));
    let base = img.as_ptr();
    for r in 0..p {
        // SAFETY: rows r and r + 1 of the patch, columns 0..=p, are inside img (caller).
        let (r0, r1) = unsafe {
            (
                base.add(first + r * stride),
                base.add(first + (r + 1) * stride),
            )
        };
        let o = out[r * p..(r + 1) * p].as_mut_ptr();
        let mut c = 0;
        // SAFETY (both loops): c + 16 <= p (or c + 8 <= p) columns plus one are readable,
        // and as many outputs fit the row.
        while c + 16 <= p {
            unsafe {
                let v = interp16(r0.add(c), r1.add(c), w01, w23);
                _mm256_storeu_si256(o.add(c) as *mut __m256i, v);
            }
            c += 16;
        }
        while c < p {
            let c0 = c.min(p - 8);
            unsafe {
                let v = interp8(r0.add(c0), r1.add(c0), w01, w23);
                _mm_storeu_si128(o.add(c0) as *mut __m128i, v);
            }
            c = c0 + 8;
        }
    }
}

/// `3 s + 10 m` of 16 `i16` lanes (`s, m` in column order), `+ 16 >> 5`, as 16 `i16` in column
/// order (exact in `i32`; `|3 s + 10 m| <= 16 x 8160`).
#[inline]
#[target_feature(enable = "avx2")]
fn scharr_combine16(s: __m256i, m: __m256i) -> __m256i {
    let w = pair(3, 10);
    let r = _mm256_set1_epi32(16);
    let lo = _mm256_srai_epi32::<5>(_mm256_add_epi32(
        _mm256_madd_epi16(_mm256_unpacklo_epi16(s, m), w),
        r,
    ));
    let hi = _mm256_srai_epi32::<5>(_mm256_add_epi32(
        _mm256_madd_epi16(_mm256_unpackhi_epi16(s, m), w),
        r,
    ));
    _mm256_packs_epi32(lo, hi)
}

/// The 8-column form of [`scharr_combine16`].
#[inline]
#[target_feature(enable = "avx2")]
fn scharr_combine8(s: __m128i, m: __m128i) -> __m128i {
    let w = _mm256_castsi256_si128(pair(3, 10));
    let r = _mm_set1_epi32(16);
    let lo = _mm_srai_epi32::<5>(_mm_add_epi32(
        _mm_madd_epi16(_mm_unpacklo_epi16(s, m), w),
        r,
    ));
    let hi = _mm_srai_epi32::<5>(_mm_add_epi32(
        _mm_madd_epi16(_mm_unpackhi_epi16(s, m), w),
        r,
    ));
    _mm_packs_epi32(lo, hi)
}

/// Columns `0..n` (`n` a multiple of 8) of template row `y` from the bordered patch (`p`
/// columns, `super::patch_scharr`): the intensity at patch pixel `(y + 1, x + 1)` and its
/// Scharr derivatives; returns the row's `(sum Ix^2, sum Ix Iy, sum Iy^2)`.
#[allow(clippy::too_many_arguments)]
#[target_feature(enable = "avx2")]
pub(super) fn patch_scharr_row(
    patch: &[i16],
    p: usize,
    y: usize,
    n: usize,
    iv: &mut [i16],
    dx: &mut [i16],
    dy: &mut [i16],
) -> (i64, i64, i64) {
    assert!(n.is_multiple_of(8) && n + 2 <= p && (y + 3) * p <= patch.len());
    assert!(iv.len() >= n && dx.len() >= n && dy.len() >= n);
    let (r0, r1, r2) = (
        &patch[y * p..],
        &patch[(y + 1) * p..],
        &patch[(y + 2) * p..],
    );
    // |Ix|, |Iy| <= 4080: each 16 columns add one pair sum (< 2^25) to a lane, which is
    // flushed into i64 every 64 columns.
    let (mut s11, mut s12, mut s22) = (
        _mm256_setzero_si256(),
        _mm256_setzero_si256(),
        _mm256_setzero_si256(),
    );
    let z = _mm256_setzero_si256();
    let (mut t11, mut t12, mut t22) = (z, z, z);
    let mut x = 0;
    while x + 16 <= n {
        // SAFETY: x + 18 <= n + 2 <= p: 16 values at offsets 0, 1, 2 of each row.
        let (ix, iy, c) = unsafe {
            let ld = |r: &[i16], o: usize| _mm256_loadu_si256(r.as_ptr().add(x + o) as _);
            let (a0, a1, a2) = (ld(r0, 0), ld(r0, 1), ld(r0, 2));
            let (b0, b1, b2) = (ld(r1, 0), ld(r1, 1), ld(r1, 2));
            let (c0, c1, c2) = (ld(r2, 0), ld(r2, 1), ld(r2, 2));
            let sx = _mm256_add_epi16(_mm256_sub_epi16(a2, a0), _mm256_sub_epi16(c2, c0));
            let sy = _mm256_add_epi16(_mm256_sub_epi16(c0, a0), _mm256_sub_epi16(c2, a2));
            (
                scharr_combine16(sx, _mm256_sub_epi16(b2, b0)),
                scharr_combine16(sy, _mm256_sub_epi16(c1, a1)),
                b1,
            )
        };
        // SAFETY: x + 16 <= n <= the output lengths.
        unsafe {
            _mm256_storeu_si256(iv.as_mut_ptr().add(x) as *mut __m256i, c);
            _mm256_storeu_si256(dx.as_mut_ptr().add(x) as *mut __m256i, ix);
            _mm256_storeu_si256(dy.as_mut_ptr().add(x) as *mut __m256i, iy);
        }
        s11 = _mm256_add_epi32(s11, _mm256_madd_epi16(ix, ix));
        s12 = _mm256_add_epi32(s12, _mm256_madd_epi16(ix, iy));
        s22 = _mm256_add_epi32(s22, _mm256_madd_epi16(iy, iy));
        x += 16;
        if x % 64 == 0 {
            (t11, t12, t22) = (
                widen_add(t11, s11),
                widen_add(t12, s12),
                widen_add(t22, s22),
            );
            (s11, s12, s22) = (z, z, z);
        }
    }
    if x + 8 <= n {
        // SAFETY: x + 10 <= n + 2 <= p: 8 values at offsets 0, 1, 2 of each row.
        let (ix, iy, c) = unsafe {
            let ld = |r: &[i16], o: usize| _mm_loadu_si128(r.as_ptr().add(x + o) as _);
            let (a0, a1, a2) = (ld(r0, 0), ld(r0, 1), ld(r0, 2));
            let (b0, b1, b2) = (ld(r1, 0), ld(r1, 1), ld(r1, 2));
            let (c0, c1, c2) = (ld(r2, 0), ld(r2, 1), ld(r2, 2));
            let sx = _mm_add_epi16(_mm_sub_epi16(a2, a0), _mm_sub_epi16(c2, c0));
            let sy = _mm_add_epi16(_mm_sub_epi16(c0, a0), _mm_sub_epi16(c2, a2));
            (
                scharr_combine8(sx, _mm_sub_epi16(b2, b0)),
                scharr_combine8(sy, _mm_sub_epi16(c1, a1)),
                b1,
            )
        };
        // SAFETY: x + 8 <= n <= the output lengths.
        unsafe {
            _mm_storeu_si128(iv.as_mut_ptr().add(x) as *mut __m128i, c);
            _mm_storeu_si128(dx.as_mut_ptr().add(x) as *mut __m128i, ix);
            _mm_storeu_si128(dy.as_mut_ptr().add(x) as *mut __m128i, iy);
        }
        s11 = _mm256_add_epi32(s11, _mm256_zextsi128_si256(_mm_madd_epi16(ix, ix)));
        s12 = _mm256_add_epi32(s12, _mm256_zextsi128_si256(_mm_madd_epi16(ix, iy)));
        s22 = _mm256_add_epi32(s22, _mm256_zextsi128_si256(_mm_madd_epi16(iy, iy)));
    }
    (
        hsum_i64(widen_add(t11, s11)),
        hsum_i64(widen_add(t12, s12)),
        hsum_i64(widen_add(t22, s22)),
    )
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
