//! Hand-written AVX2 kernels of the event frames, bit-identical to their scalar references
//! (the module tests compare both).
//!
//! Exactness: the same IEEE-754 `f32` operations in the same order per lane as the scalar
//! reference: the vote statistics use separate multiplies and adds and the same `f64` sums of
//! the lanes in the same order; the warp ([`footprints`], [`positions`]) uses fused
//! multiply-adds exactly where [`super::warp`] calls `f32::mul_add`.

use super::warp::{BLOCK, Block, BlockParams, Lens, Projector, RADIAL_TABLE, fisheye_factor_exact};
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

/// [`super::warp::footprints_scalar`] and [`super::warp::scatter_scalar`] in one loop, 16
/// events at a time (AVX2 + FMA; the same bits): the warp of two chunks of 8 (two independent
/// dependency chains the core can overlap) and the votes of the 16 events before them (loads
/// and stores beside the arithmetic), in event order.
///
/// # Safety
/// The CPU must support AVX2 and FMA (the caller checks it); `votes` must hold the
/// `lens.width x h` image, `h >= 2` (the clamped footprint indices then stay inside it).
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn footprints_and_votes(
    lens: &Lens,
    bp: &BlockParams,
    blk: &mut Block,
    votes: &mut [f32],
) {
    let n = blk.n;
    let mut k = 0;
    while k < n {
        // SAFETY: `k + 16 <= BLOCK` (BLOCK is a multiple of 16); AVX2 + FMA and `votes` by the
        // caller; the events `k - 16 .. k` have their footprints.
        unsafe {
            let a = warp8(lens, bp, blk, k);
            let b = warp8(lens, bp, blk, k + 8);
            footprint8(lens, blk, k, a);
            footprint8(lens, blk, k + 8, b);
            if k >= 16 {
                scatter_range(lens, blk, votes, k - 16, k);
            }
        }
        k += 16;
    }
    let done = k.saturating_sub(16);
    // SAFETY: as above; the events `done .. n` have their footprints.
    unsafe { scatter_range(lens, blk, votes, done, n) };
}

/// The footprints of lanes `k .. k + 8` from their warped pixels.
///
/// # Safety
/// `k + 8 <= BLOCK`; the CPU must support AVX2 and FMA (inlined into AVX2 + FMA callers).
#[inline(always)]
unsafe fn footprint8(lens: &Lens, blk: &mut Block, k: usize, (u, v, ok): (__m256, __m256, __m256)) {
    // SAFETY: by the caller.
    unsafe {
        let x = _mm256_and_ps(ok, u);
        let y = _mm256_and_ps(ok, v);
        let fx = _mm256_floor_ps(x);
        let fy = _mm256_floor_ps(y);
        let a = _mm256_sub_ps(x, fx);
        let b = _mm256_sub_ps(y, fy);
        let idx = _mm256_add_epi32(
            _mm256_mullo_epi32(
                _mm256_cvttps_epi32(fy),
                _mm256_set1_epi32(lens.width as i32),
            ),
            _mm256_cvttps_epi32(fx),
        );
        let idx = _mm256_min_epu32(idx, _mm256_set1_epi32(lens.max_idx as i32));
        let pol = _mm256_loadu_ps(blk.pol.as_ptr().add(k));
        let p = _mm256_and_ps(ok, pol);
        let pa = _mm256_mul_ps(p, a);
        let pb = _mm256_sub_ps(p, pa);
        let w0 = _mm256_fnmadd_ps(pb, b, pb);
        let w1 = _mm256_fnmadd_ps(pa, b, pa);
        let w2 = _mm256_mul_ps(pb, b);
        let w3 = _mm256_mul_ps(pa, b);
        _mm256_storeu_si256(blk.idx.as_mut_ptr().add(k) as *mut __m256i, idx);
        store_pairs(blk.w01.as_mut_ptr().add(k) as *mut f32, w0, w1);
        store_pairs(blk.w23.as_mut_ptr().add(k) as *mut f32, w2, w3);
    }
}

/// The warped pixels of the block's events into `u`, `v`, `ok` (AVX2 + FMA; the same bits as
/// [`super::warp::warp_lane`]).
///
/// # Safety
/// The CPU must support AVX2 and FMA (the caller checks it).
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn positions(
    lens: &Lens,
    bp: &BlockParams,
    blk: &Block,
    out: &mut [(f32, f32, bool); BLOCK],
) {
    let mut k = 0;
    while k < blk.n {
        // SAFETY: `k + 8 <= BLOCK`; AVX2 + FMA by the caller.
        let (u, v, ok) = unsafe { warp8(lens, bp, blk, k) };
        let (mut uu, mut vv, mut oo) = ([0.0f32; 8], [0.0f32; 8], [0.0f32; 8]);
        // SAFETY: each array holds 8 `f32`.
        unsafe {
            _mm256_storeu_ps(uu.as_mut_ptr(), u);
            _mm256_storeu_ps(vv.as_mut_ptr(), v);
            _mm256_storeu_ps(oo.as_mut_ptr(), ok);
        }
        for j in 0..8 {
            out[k + j] = (uu[j], vv[j], oo[j].to_bits() != 0);
        }
        k += 8;
    }
}

/// Pairs `(a_j, b_j)`, `j = 0..8`, to `dst[2 j], dst[2 j + 1]`.
///
/// # Safety
/// `dst` must be valid for 16 `f32` writes; AVX2.
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn store_pairs(dst: *mut f32, a: __m256, b: __m256) {
    let lo = _mm256_unpacklo_ps(a, b); // pairs 0 1 | 4 5
    let hi = _mm256_unpackhi_ps(a, b); // pairs 2 3 | 6 7
    // SAFETY: by the caller.
    unsafe {
        _mm256_storeu_ps(dst, _mm256_permute2f128_ps::<0x20>(lo, hi));
        _mm256_storeu_ps(dst.add(8), _mm256_permute2f128_ps::<0x31>(lo, hi));
    }
}

/// Lanes `k .. k + 8` of the block warped: `(u, v, valid mask)`.
///
/// # Safety
/// `k + 8 <= BLOCK`; the CPU must support AVX2 and FMA (inlined into AVX2 + FMA callers).
#[inline(always)]
unsafe fn warp8(lens: &Lens, bp: &BlockParams, blk: &Block, k: usize) -> (__m256, __m256, __m256) {
    debug_assert!(k + 8 <= BLOCK);
    // SAFETY: the CPU has AVX2 + FMA (by the caller, into which this inlines); lanes
    // `k .. k + 8` are inside the block's arrays; the gathers' indices are clamped.
    unsafe {
        let (r0, r1, dt) = {
            let p = blk.ray.as_ptr().add(k) as *const f32;
            (
                _mm256_loadu_ps(p),
                _mm256_loadu_ps(p.add(8)),
                _mm256_loadu_si256(blk.dt.as_ptr().add(k) as *const __m256i),
            )
        };
        // Deinterleave: shuffle gives (0 1 4 5 | 2 3 6 7), the 64-bit permute restores the order.
        let order = |q: __m256| {
            _mm256_castpd_ps(_mm256_permute4x64_pd::<0b11_01_10_00>(_mm256_castps_pd(q)))
        };
        let rx = order(_mm256_shuffle_ps::<0b10_00_10_00>(r0, r1));
        let ry = order(_mm256_shuffle_ps::<0b11_01_11_01>(r0, r1));
        let d = _mm256_cvtepi32_ps(dt);
        let s = _mm256_set1_ps;
        let row = |h: &[f32; 9], i: usize| {
            _mm256_fmadd_ps(s(h[i]), rx, _mm256_fmadd_ps(s(h[i + 1]), ry, s(h[i + 2])))
        };
        let (h0, h1) = (&bp.h0, &bp.h1);
        let x = _mm256_fmadd_ps(d, row(h1, 0), row(h0, 0));
        let y = _mm256_fmadd_ps(d, row(h1, 3), row(h0, 3));
        let z = _mm256_fmadd_ps(d, row(h1, 6), row(h0, 6));
        let zz = _mm256_mul_ps(z, z);
        let n2 = _mm256_fmadd_ps(x, x, _mm256_fmadd_ps(y, y, zz));
        let zero = _mm256_setzero_ps();
        let front = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GT_OQ>(z, zero),
            _mm256_cmp_ps::<_CMP_GT_OQ>(zz, _mm256_mul_ps(s(1e-12), n2)),
        );
        let iz = _mm256_div_ps(s(1.0), z);
        let mx = _mm256_and_ps(front, _mm256_mul_ps(x, iz));
        let my = _mm256_and_ps(front, _mm256_mul_ps(y, iz));
        let r2 = _mm256_fmadd_ps(mx, mx, _mm256_mul_ps(my, my));
        let (u, v, ok) = match &lens.proj {
            Projector::Radtan { k: c, r2_max } => {
                let [fx, fy, cx, cy, k1, k2, p1x2, p2x2, p1, p2] = c.map(|q| s(q));
                let dd = _mm256_fmadd_ps(r2, _mm256_fmadd_ps(k2, r2, k1), s(1.0));
                let mxy = _mm256_mul_ps(mx, my);
                let xd = _mm256_fmadd_ps(
                    mx,
                    dd,
                    _mm256_fmadd_ps(
                        p1x2,
                        mxy,
                        _mm256_mul_ps(p2, _mm256_fmadd_ps(_mm256_add_ps(mx, mx), mx, r2)),
                    ),
                );
                let yd = _mm256_fmadd_ps(
                    my,
                    dd,
                    _mm256_fmadd_ps(
                        p2x2,
                        mxy,
                        _mm256_mul_ps(p1, _mm256_fmadd_ps(_mm256_add_ps(my, my), my, r2)),
                    ),
                );
                let ok = _mm256_and_ps(front, _mm256_cmp_ps::<_CMP_LE_OQ>(r2, s(*r2_max)));
                (_mm256_fmadd_ps(fx, xd, cx), _mm256_fmadd_ps(fy, yd, cy), ok)
            }
            Projector::Equidistant {
                k: c,
                s_tab,
                inv_ds,
                table,
                theta_max,
                poly,
            } => {
                let [fx, fy, cx, cy] = c.map(|q| s(q));
                // min/max return the second operand for NaN, as `f32::min`/`max` return the number.
                let uu = _mm256_max_ps(
                    _mm256_min_ps(_mm256_mul_ps(r2, s(*inv_ds)), s((RADIAL_TABLE - 1) as f32)),
                    zero,
                );
                let jf = _mm256_floor_ps(uu);
                let j = _mm256_cvttps_epi32(jf);
                let t = _mm256_sub_ps(uu, jf);
                // 0 <= j <= RADIAL_TABLE - 1, so j and j + 1 index the table.
                let (g0, g1) = {
                    (
                        _mm256_i32gather_ps::<4>(table.as_ptr(), j),
                        _mm256_i32gather_ps::<4>(table.as_ptr().add(1), j),
                    )
                };
                let mut g = _mm256_fmadd_ps(t, _mm256_sub_ps(g1, g0), g0);
                let beyond = _mm256_and_ps(front, _mm256_cmp_ps::<_CMP_GE_OQ>(r2, s(*s_tab)));
                if _mm256_movemask_ps(beyond) != 0 {
                    let (mut ga, mut ra, mut ba) = ([0.0f32; 8], [0.0f32; 8], [0.0f32; 8]);
                    // Each array holds 8 `f32`.
                    _mm256_storeu_ps(ga.as_mut_ptr(), g);
                    _mm256_storeu_ps(ra.as_mut_ptr(), r2);
                    _mm256_storeu_ps(ba.as_mut_ptr(), beyond);
                    for l in 0..8 {
                        if ba[l].to_bits() != 0 {
                            ga[l] = fisheye_factor_exact(ra[l], *theta_max, poly);
                        }
                    }
                    g = _mm256_loadu_ps(ga.as_ptr());
                }
                (
                    _mm256_fmadd_ps(fx, _mm256_mul_ps(g, mx), cx),
                    _mm256_fmadd_ps(fy, _mm256_mul_ps(g, my), cy),
                    front,
                )
            }
        };
        let inside = _mm256_and_ps(
            _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_GE_OQ>(u, zero),
                _mm256_cmp_ps::<_CMP_GE_OQ>(v, zero),
            ),
            _mm256_and_ps(
                _mm256_cmp_ps::<_CMP_LT_OQ>(u, s(lens.wl)),
                _mm256_cmp_ps::<_CMP_LT_OQ>(v, s(lens.hl)),
            ),
        );
        (u, v, _mm256_and_ps(ok, inside))
    }
}

/// Votes of the events `from .. to` of the block ([`super::warp::scatter_scalar`]), the two
/// horizontal neighbours of a footprint row added as one 64-bit pair (the same additions per
/// pixel, in the same order).
///
/// # Safety
/// The CPU must support AVX2; `to <= blk.n`; every `blk.idx[k]` (`from <= k < to`) must satisfy
/// `idx + lens.width + 1 < votes.len()` (true for indices clamped to `lens.max_idx` when
/// `votes` holds the `w x h` image).
#[inline]
#[target_feature(enable = "avx2")]
unsafe fn scatter_range(lens: &Lens, blk: &Block, votes: &mut [f32], from: usize, to: usize) {
    let w = lens.width as usize;
    let base = votes.as_mut_ptr();
    for k in from..to {
        let i = blk.idx[k] as usize;
        debug_assert!(i + w + 1 < votes.len());
        // SAFETY: pixels i, i + 1, i + w, i + w + 1 are inside `votes` (by the caller); the
        // weight pairs are inside the block; unaligned 64-bit loads and stores.
        unsafe {
            let p0 = base.add(i) as *mut f64;
            let p1 = base.add(i + w) as *mut f64;
            let a = _mm_castpd_ps(_mm_load_sd(p0));
            let b = _mm_castpd_ps(_mm_load_sd(p1));
            let wa = _mm_castpd_ps(_mm_load_sd(blk.w01.as_ptr().add(k) as *const f64));
            let wb = _mm_castpd_ps(_mm_load_sd(blk.w23.as_ptr().add(k) as *const f64));
            _mm_store_sd(p0, _mm_castps_pd(_mm_add_ps(a, wa)));
            _mm_store_sd(p1, _mm_castps_pd(_mm_add_ps(b, wb)));
        }
    }
}

/// [`super::normalise_scalar`] 32 pixels at a time: `v k + 128` (fused, as the scalar code),
/// `min(., 255)`, conversion to integer in the default rounding mode (to nearest, ties to even,
/// as the `2^23` trick) and packing to bytes, whose saturation does the scalar `max(., 0)`
/// (negative integers, and the out-of-range indefinite integer, become 0).
///
/// # Safety
/// The CPU must support AVX2 and FMA (the caller checks it).
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn normalise(votes: &mut [f32], k: f32, clear: bool, out: &mut [u8]) {
    let n = votes.len().min(out.len());
    let (kv, c128, c255, zero) = (
        _mm256_set1_ps(k),
        _mm256_set1_ps(128.0),
        _mm256_set1_ps(255.0),
        _mm256_setzero_ps(),
    );
    // Byte groups of 4 after the packs: (0..4 of q0, q1, q2, q3, 4..8 of q0, q1, q2, q3).
    let order = _mm256_setr_epi32(0, 4, 1, 5, 2, 6, 3, 7);
    let mut i = 0;
    while i + 32 <= n {
        let mut q = [_mm256_setzero_si256(); 4];
        for (j, qj) in q.iter_mut().enumerate() {
            // SAFETY: pixels i .. i + 32 are inside both slices (i + 32 <= n).
            let p = unsafe { votes.as_mut_ptr().add(i + 8 * j) };
            // SAFETY: as above; unaligned load and store.
            let v = unsafe { _mm256_loadu_ps(p) };
            if clear {
                // SAFETY: as above.
                unsafe { _mm256_storeu_ps(p, zero) };
            }
            let t = _mm256_min_ps(_mm256_fmadd_ps(v, kv, c128), c255);
            *qj = _mm256_cvtps_epi32(t);
        }
        let b = _mm256_packus_epi16(
            _mm256_packs_epi32(q[0], q[1]),
            _mm256_packs_epi32(q[2], q[3]),
        );
        let b = _mm256_permutevar8x32_epi32(b, order);
        // SAFETY: bytes i .. i + 32 are inside `out`; unaligned store.
        unsafe { _mm256_storeu_si256(out.as_mut_ptr().add(i) as *mut __m256i, b) };
        i += 32;
    }
    super::normalise_scalar(&mut votes[i..n], k, clear, &mut out[i..n]);
}
