//! The frame camera's blurred-tile kernel: eight pixels of a tile row summed over the exposure's
//! poses, all eight read bilinearly from one mip level (the tile's level, see
//! [`crate::frame_camera`]).
//!
//! The math is that of [`crate::batch::blur_sum`] for eight lanes set up at one whole level
//! (`Batch::set(.., level as f32)`: no blend of two levels): per pose `R_WC`, camera centre `p`
//! and lane bearing `b`, the ray `d = R_WC b` meets the ground at `h = p + t d`, `t = -p_z / d_z`
//! (rays with `d_z >= -1e-4`, and every ray of a camera at or below the ground, see the mean);
//! the level's texel coordinates `u = h s - 1/2` give the four texels of the bilinear read and
//! its weights; the lanes' reads are added in pose order. Here the intersection and the texel
//! scale are one homography per pose and level ([`LevelPose`]): `u = (A . b) / (C . b)`, so a
//! sample costs three dot products, one division and two products (`blur_sum`: three dot
//! products, the division, then `p + t d` and `h s - 1/2`). The texel coordinates differ from
//! `blur_sum`'s by rounding only (a few 1e-4 texel at most; tested: the sums agree to 2e-4 per
//! sample); the blurred frames' bits changed with it (`examples/event_hash.rs`), the blur
//! check did not beyond the printed digits (see the README). AVX2 and baseline builds give the
//! same bits (no fused multiply-add; tested). Where the time goes in a spin frame (~80 % of its
//! CPU is this loop, six samples per pixel on average), the schedule:
//!
//! - one level for all lanes, so its constants are scalars: the row offset `(y & hm) w` is a
//!   shift by `log2 w` (the level's power-of-two width) instead of a 32-bit multiply;
//! - the bottom row of the 2 x 2 texels is `w` texels after the top row except on the level's
//!   last row, so one index per lane serves both rows (two 64-bit loads of adjacent texel pairs
//!   per lane); lanes on the last row or column (wrap-around) take the four-index path, out of
//!   line;
//! - `floor` by the rounding instruction (`u - floor(u)` without a conversion back);
//! - the bearings from a table of lane arrays ([`BearingLanes`]): three loads per run of eight
//!   pixels instead of a transposition.
//!
//! Tried without a measurable change (`examples/frame_speed.rs`, the kernel is not limited by
//! one chain's latency): two poses per step (both poses' addresses, then both poses' loads) and
//! all of a run's addresses staged on the stack before its texel loads.

use crate::batch::{LANES, TexView};
use crate::render::RayPose;

/// A camera's bearing table as three arrays (x, y, z components, pixel order), padded with
/// [`LANES`] zero bearings so that a run of eight lanes can start at any pixel.
#[derive(Debug, Clone)]
pub struct BearingLanes {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
}

impl BearingLanes {
    /// The table of bearings `b` (one per pixel).
    pub fn new(b: &[[f32; 3]]) -> Self {
        let pad = |i: usize| {
            b.iter()
                .map(|v| v[i])
                .chain(std::iter::repeat_n(0.0, LANES))
                .collect()
        };
        BearingLanes {
            x: pad(0),
            y: pad(1),
            z: pad(2),
        }
    }

    /// Pixels `k..k + LANES` (zero bearings past the end of the table).
    ///
    /// # Panics
    /// If `k` is past the end of the table.
    pub fn run(&self, k: usize) -> [&[f32; LANES]; 3] {
        fn r(v: &[f32], k: usize) -> &[f32; LANES] {
            v[k..k + LANES].try_into().expect("eight lanes")
        }
        [r(&self.x, k), r(&self.y, k), r(&self.z, k)]
    }
}

/// One pose's ray / ground intersection for one mip level, as a homography of the bearing:
/// the level's texel coordinates of the ground point seen along bearing `b` are
/// `u = (A . b) / (C . b)`, `v = (B . b) / (C . b)`, with `C` the third row of `R_WC` (so `C . b
/// = d_z`), `A = (s p_x - 1/2) C - s p_z R_0`, `B = (s p_y - 1/2) C - s p_z R_1` (`R_0`, `R_1`
/// the first two rows, `s` the level's texels per metre): `u = s (p_x + t d_x) - 1/2` with `t =
/// -p_z / d_z` multiplied out. Built in f64 from the f32 pose, rounded once.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LevelPose {
    a: [f32; 3],
    b: [f32; 3],
    c: [f32; 3],
    /// The camera is above the ground (otherwise every ray sees the mean).
    above: bool,
}

impl LevelPose {
    /// `pose` for mip level `level` of `tex` (clamped to the coarsest).
    pub fn new(tex: &TexView, pose: &RayPose, level: usize) -> Self {
        let s = tex.level(level).0 as f64;
        let (r, p) = (pose.r.map(f64::from), pose.p.map(f64::from));
        let row = |i: usize| [r[3 * i], r[3 * i + 1], r[3 * i + 2]];
        let c = row(2);
        let h = |q: f64, ri: [f64; 3]| -> [f32; 3] {
            std::array::from_fn(|k| ((s * q - 0.5) * c[k] - s * p[2] * ri[k]) as f32)
        };
        LevelPose {
            a: h(p[0], row(0)),
            b: h(p[1], row(1)),
            c: c.map(|v| v as f32),
            above: p[2] > 0.0,
        }
    }
}

/// Sum over `poses` (homographies of one level, [`LevelPose`]) of the reflectance that each
/// of the eight lanes of bearings `b` (x, y and z components) sees, read bilinearly from mip
/// level `level` (clamped to the coarsest); rays with `d_z >= -1e-4` and cameras not above the
/// ground see the mean. The AVX2 and the baseline builds give the same bits (tested); against
/// [`crate::batch::blur_sum`] of `Batch::set(.., level as f32)` (the intersection `p + t d`
/// first, then the texel coordinates) the texel coordinates differ by rounding only (tested).
pub fn blur_sum_level(
    tex: &TexView,
    b: [&[f32; LANES]; 3],
    level: usize,
    poses: &[LevelPose],
) -> [f32; LANES] {
    #[cfg(target_arch = "x86_64")]
    if crate::batch::use_avx2() {
        // SAFETY: the CPU has AVX2.
        return unsafe { avx2::blur_level(tex, b, level, poses) };
    }
    blur_level_generic(tex, b, level, poses)
}

/// `out[i] = inv * sum` of [`blur_sum_level`] for pixel `k + i` of the table `lanes`, over a
/// row of pixels (`out.len()` of them; runs of eight share the set-up of the level and the
/// call): the same bits as [`blur_sum_level`] run by run.
pub fn blur_row_level(
    tex: &TexView,
    lanes: &BearingLanes,
    k: usize,
    out: &mut [f32],
    level: usize,
    poses: &[LevelPose],
    inv: f32,
) {
    #[cfg(target_arch = "x86_64")]
    if crate::batch::use_avx2() {
        // SAFETY: the CPU has AVX2.
        return unsafe { avx2::blur_row(tex, lanes, k, out, level, poses, inv) };
    }
    for (r, o) in out.chunks_mut(LANES).enumerate() {
        let acc = blur_level_generic(tex, lanes.run(k + r * LANES), level, poses);
        for (o, a) in o.iter_mut().zip(acc) {
            *o = a * inv;
        }
    }
}

/// The baseline build of [`blur_sum_level`]: the same f32 operations lane by lane.
fn blur_level_generic(
    tex: &TexView,
    b: [&[f32; LANES]; 3],
    level: usize,
    poses: &[LevelPose],
) -> [f32; LANES] {
    let (_, w, wm, hm, off) = tex.level(level);
    let data = tex.texels();
    let at = |k: i32| {
        debug_assert!((k as usize) < data.len());
        // SAFETY: `k = off + (y & hm) w + (x & wm)` is a texel of the level, inside `data`.
        unsafe { *data.get_unchecked(k as usize) }
    };
    let mut acc = [0f32; LANES];
    for p in poses {
        for i in 0..LANES {
            let (x, y, z) = (b[0][i], b[1][i], b[2][i]);
            let dot = |r: &[f32; 3]| (r[0] * x + r[1] * y) + r[2] * z;
            let dz = dot(&p.c);
            let inv = 1.0 / dz;
            let (u, v) = (dot(&p.a) * inv, dot(&p.b) * inv);
            let (ui, vi) = (crate::fastmath::floor_i(u), crate::fastmath::floor_i(v));
            let (fx, fy) = (u - ui as f32, v - vi as f32);
            let (xa, xb) = (ui & wm, ui.wrapping_add(1) & wm);
            let (ya, yb) = ((vi & hm) * w + off, (vi.wrapping_add(1) & hm) * w + off);
            let (ta, tb, tc, te) = (at(ya + xa), at(ya + xb), at(yb + xa), at(yb + xb));
            let top = ta + (tb - ta) * fx;
            let bot = tc + (te - tc) * fx;
            let val = top + (bot - top) * fy;
            acc[i] += if dz >= -1e-4 || !p.above {
                tex.mean()
            } else {
                val
            };
        }
    }
    acc
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::*;
    use std::arch::x86_64::*;

    /// The lanes' bearings and the level's constants, in registers.
    struct Consts<'a> {
        data: &'a [f32],
        bx: __m256,
        by: __m256,
        bz: __m256,
        wm: __m256i,
        hm: __m256i,
        off: __m256i,
        /// `log2 w` as a shift count.
        lw: __m128i,
        /// Row stride (texels).
        w: usize,
        mean: __m256,
    }

    /// One pose's texel addresses and weights.
    struct Addr {
        /// Top-left texel per lane (`off + (y & hm) w + (x & wm)`).
        idx: __m256i,
        xi: __m256i,
        yi: __m256i,
        fx: __m256,
        fy: __m256,
        /// Some lane is on the level's last row or column.
        edge: bool,
        /// Lanes that see the mean (ray misses the ground, or camera not above it).
        miss: __m256,
    }

    /// Ray / ground intersection and the bilinear read's addresses and weights at `pose`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn addr(c: &Consts, pose: &LevelPose) -> Addr {
        let dot = |r: &[f32; 3]| {
            let m = _mm256_add_ps(
                _mm256_mul_ps(_mm256_set1_ps(r[0]), c.bx),
                _mm256_mul_ps(_mm256_set1_ps(r[1]), c.by),
            );
            _mm256_add_ps(m, _mm256_mul_ps(_mm256_set1_ps(r[2]), c.bz))
        };
        let dz = dot(&pose.c);
        let inv = _mm256_div_ps(_mm256_set1_ps(1.0), dz);
        let x = _mm256_mul_ps(dot(&pose.a), inv);
        let y = _mm256_mul_ps(dot(&pose.b), inv);
        // `floor_i` and `u - floor_i(u)` of the baseline build: the same values for |u| < 2^31
        // (every ray that meets the ground below ~10 km of altitude), fewer operations.
        let (xf, yf) = (_mm256_floor_ps(x), _mm256_floor_ps(y));
        let (xi, yi) = (_mm256_cvttps_epi32(xf), _mm256_cvttps_epi32(yf));
        let fx = _mm256_sub_ps(x, xf);
        let fy = _mm256_sub_ps(y, yf);
        let xa = _mm256_and_si256(xi, c.wm);
        let ym = _mm256_and_si256(yi, c.hm);
        let idx = _mm256_add_epi32(_mm256_add_epi32(_mm256_sll_epi32(ym, c.lw), c.off), xa);
        let edge = _mm256_or_si256(_mm256_cmpeq_epi32(xa, c.wm), _mm256_cmpeq_epi32(ym, c.hm));
        let miss = _mm256_cmp_ps::<_CMP_GE_OQ>(dz, _mm256_set1_ps(-1e-4));
        let miss = if !pose.above {
            _mm256_castsi256_ps(_mm256_set1_epi32(-1))
        } else {
            miss
        };
        Addr {
            idx,
            xi,
            yi,
            fx,
            fy,
            edge: _mm256_movemask_ps(_mm256_castsi256_ps(edge)) != 0,
            miss,
        }
    }

    /// `data[idx]` per lane (eight scalar loads: faster than the gather instruction on the Zen
    /// cores this was tuned on).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn gather(data: &[f32], idx: __m256i) -> __m256 {
        let mut k = [0i32; LANES];
        // SAFETY: eight i32.
        unsafe { _mm256_storeu_si256(k.as_mut_ptr() as *mut __m256i, idx) };
        // SAFETY: every index is `off + (y & hm) w + (x & wm)`, inside its level.
        let g = |i: usize| unsafe { *data.get_unchecked(k[i] as usize) };
        _mm256_set_ps(g(7), g(6), g(5), g(4), g(3), g(2), g(1), g(0))
    }

    /// [`texels`] when some lane is on the level's last row or column: four indices per lane
    /// with the wrap-around (out of line, so that the common path stays small and inlined).
    #[cold]
    #[inline(never)]
    #[target_feature(enable = "avx2")]
    fn texels_edge(c: &Consts, a: &Addr) -> [__m256; 4] {
        let one = _mm256_set1_epi32(1);
        let xa = _mm256_and_si256(a.xi, c.wm);
        let xb = _mm256_and_si256(_mm256_add_epi32(a.xi, one), c.wm);
        let rows =
            |y: __m256i| _mm256_add_epi32(_mm256_sll_epi32(_mm256_and_si256(y, c.hm), c.lw), c.off);
        let (ya, yb) = (rows(a.yi), rows(_mm256_add_epi32(a.yi, one)));
        [
            gather(c.data, _mm256_add_epi32(ya, xa)),
            gather(c.data, _mm256_add_epi32(ya, xb)),
            gather(c.data, _mm256_add_epi32(yb, xa)),
            gather(c.data, _mm256_add_epi32(yb, xb)),
        ]
    }

    /// The four texels `(a, b, c, e)` (top-left, top-right, bottom-left, bottom-right) per lane
    /// from the top-left indices `k`, none on its level's last row or column.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn texels(c: &Consts, k: &[i32; LANES]) -> (__m256, __m256, __m256, __m256) {
        let base = c.data.as_ptr();
        // SAFETY: no lane is on its level's last row or column (the callers' `edge` check), so
        // with the level's offset `off`, `k = off + y w + x` with `y < h - 1`, `x < w - 1`:
        // `k`, `k + 1`, `k + w` and `k + w + 1` are texels of the level, inside `data`.
        let q = |i: usize, d: usize| unsafe {
            debug_assert!(k[i] as usize + d + 1 < c.data.len());
            std::ptr::read_unaligned(base.add(k[i] as usize + d) as *const i64)
        };
        // Lanes (0, 1, 4, 5) and (2, 3, 6, 7), so that one shuffle per output restores the order.
        let pair = |d: usize| {
            let lo = _mm256_castsi256_ps(_mm256_set_epi64x(q(5, d), q(4, d), q(1, d), q(0, d)));
            let hi = _mm256_castsi256_ps(_mm256_set_epi64x(q(7, d), q(6, d), q(3, d), q(2, d)));
            (
                _mm256_shuffle_ps::<0b10_00_10_00>(lo, hi),
                _mm256_shuffle_ps::<0b11_01_11_01>(lo, hi),
            )
        };
        let (ta, tb) = pair(0);
        let (tc, te) = pair(c.w);
        (ta, tb, tc, te)
    }

    /// The bilinear blend of the texels with weights `fx`, `fy`; the mean where `miss`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn blend(
        c: &Consts,
        (ta, tb, tc, te): (__m256, __m256, __m256, __m256),
        fx: __m256,
        fy: __m256,
        miss: __m256,
    ) -> __m256 {
        let top = _mm256_add_ps(ta, _mm256_mul_ps(_mm256_sub_ps(tb, ta), fx));
        let bot = _mm256_add_ps(tc, _mm256_mul_ps(_mm256_sub_ps(te, tc), fx));
        let v = _mm256_add_ps(top, _mm256_mul_ps(_mm256_sub_ps(bot, top), fy));
        _mm256_blendv_ps(v, c.mean, miss)
    }

    /// The bilinear read at `a` when some lane is on its level's edge.
    #[inline(never)]
    #[target_feature(enable = "avx2")]
    fn read_edge(c: &Consts, a: &Addr) -> __m256 {
        let [ta, tb, tc, te] = texels_edge(c, a);
        blend(c, (ta, tb, tc, te), a.fx, a.fy, a.miss)
    }

    /// AVX2 build of [`super::blur_sum_level`].
    #[target_feature(enable = "avx2")]
    pub(super) fn blur_level(
        tex: &TexView,
        b: [&[f32; LANES]; 3],
        level: usize,
        poses: &[LevelPose],
    ) -> [f32; LANES] {
        let mut c = consts(tex, level);
        let mut out = [0f32; LANES];
        crate::batch::avx2::st(&mut out, sum_poses(&mut c, b, poses));
        out
    }

    /// AVX2 build of [`super::blur_row_level`].
    #[target_feature(enable = "avx2")]
    pub(super) fn blur_row(
        tex: &TexView,
        lanes: &BearingLanes,
        k: usize,
        out: &mut [f32],
        level: usize,
        poses: &[LevelPose],
        inv: f32,
    ) {
        let mut c = consts(tex, level);
        let vinv = _mm256_set1_ps(inv);
        for (r, o) in out.chunks_mut(LANES).enumerate() {
            let v = _mm256_mul_ps(sum_poses(&mut c, lanes.run(k + r * LANES), poses), vinv);
            if let Ok(o) = <&mut [f32; LANES]>::try_from(&mut *o) {
                crate::batch::avx2::st(o, v);
            } else {
                let mut t = [0f32; LANES];
                crate::batch::avx2::st(&mut t, v);
                o.copy_from_slice(&t[..o.len()]);
            }
        }
    }

    /// The level's constants (bearings zero until [`sum_poses`] sets them).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn consts<'a>(tex: &TexView<'a>, level: usize) -> Consts<'a> {
        let (_, w, wm, hm, off) = tex.level(level);
        debug_assert!(w > 0 && (w as u32).is_power_of_two());
        Consts {
            data: tex.texels(),
            bx: _mm256_setzero_ps(),
            by: _mm256_setzero_ps(),
            bz: _mm256_setzero_ps(),
            wm: _mm256_set1_epi32(wm),
            hm: _mm256_set1_epi32(hm),
            off: _mm256_set1_epi32(off),
            lw: _mm_cvtsi32_si128(w.trailing_zeros() as i32),
            w: w as usize,
            mean: _mm256_set1_ps(tex.mean()),
        }
    }

    /// The sum over `poses` of the lanes of bearings `b`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn sum_poses(c: &mut Consts, b: [&[f32; LANES]; 3], poses: &[LevelPose]) -> __m256 {
        let ld = crate::batch::avx2::ld;
        (c.bx, c.by, c.bz) = (ld(b[0]), ld(b[1]), ld(b[2]));
        let c = &*c;
        let mut acc = _mm256_setzero_ps();
        for p in poses {
            let a = addr(c, p);
            let v = if a.edge {
                read_edge(c, &a)
            } else {
                let mut k = [0i32; LANES];
                // SAFETY: eight i32.
                unsafe { _mm256_storeu_si256(k.as_mut_ptr() as *mut __m256i, a.idx) };
                blend(c, texels(c, &k), a.fx, a.fy, a.miss)
            };
            acc = _mm256_add_ps(acc, v);
        }
        acc
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::batch::{Batch, blur_sum};
    use crate::world::Texture;
    use ftq_core::rng::Rng;

    #[test]
    fn one_level_kernel_is_the_bilinear_blur() {
        // A small texture (64^2 texels at level 0, so that many reads wrap around the last row
        // and column), poses above and below the ground, rays that miss, partial runs.
        let tex = Texture::procedural(5, 64, 0.01, 0.16).unwrap();
        let view = TexView::new(&tex);
        let mut rng = Rng::new(11);
        let poses: Vec<RayPose> = (0..41)
            .map(|k| {
                let q = nalgebra::UnitQuaternion::from_euler_angles(
                    rng.gauss(0.0, 0.4) + std::f64::consts::PI,
                    rng.gauss(0.0, 0.4),
                    rng.uniform() * std::f64::consts::TAU,
                );
                let m = q.to_rotation_matrix().into_inner();
                let r = std::array::from_fn(|i| m[(i / 3, i % 3)] as f32);
                let z = if k % 11 == 4 {
                    -0.2
                } else {
                    0.3 + 3.0 * rng.uniform()
                };
                RayPose {
                    r,
                    p: [
                        (0.64 * rng.uniform()) as f32,
                        (0.64 * rng.uniform()) as f32,
                        z as f32,
                    ],
                }
            })
            .collect();
        let bearings: Vec<[f32; 3]> = (0..LANES)
            .map(|i| {
                if i == 5 {
                    return [0.0; 3];
                }
                let v = nalgebra::Vector3::new(
                    rng.gauss(0.0, 0.7),
                    rng.gauss(0.0, 0.7),
                    if i == 2 { -0.3 } else { 1.0 },
                )
                .normalize();
                [v.x as f32, v.y as f32, v.z as f32]
            })
            .collect();
        let (mut edge_reads, mut max_diff) = (0, 0f32);
        for level in 0..tex.num_levels() + 1 {
            for n in [LANES, 5, 1] {
                // `n` bearings, zero bearings after them (the table's padding).
                let mut b = bearings.clone();
                b[n..].fill([0.0; 3]);
                let lanes = BearingLanes::new(&b);
                let lp: Vec<LevelPose> = poses
                    .iter()
                    .map(|p| LevelPose::new(&view, p, level))
                    .collect();
                for np in [0, 1, 2, 7, poses.len()] {
                    let mut bt = Batch::default();
                    for (i, b) in b.iter().enumerate() {
                        bt.set(&view, i, b, level as f32);
                    }
                    let want = blur_sum(&view, &bt, &poses[..np]);
                    let got = blur_sum_level(&view, lanes.run(0), level, &lp[..np]);
                    let generic = blur_level_generic(&view, lanes.run(0), level, &lp[..np]);
                    assert_eq!(
                        got.map(f32::to_bits),
                        generic.map(f32::to_bits),
                        "AVX2 and baseline: level {level}, {n} lanes, {np} poses"
                    );
                    // The homography and `p + t d` round differently: the sums agree to a
                    // small fraction of the texture's contrast per sample.
                    for i in 0..LANES {
                        let d = (got[i] - want[i]).abs();
                        assert!(
                            d <= 2e-4 * np as f32,
                            "level {level}, {n} lanes, {np} poses, lane {i}: {} vs {}",
                            got[i],
                            want[i]
                        );
                        max_diff = max_diff.max(d / np.max(1) as f32);
                    }
                }
                // Rows of runs: the same bits as run by run, scaled.
                let row_lanes = BearingLanes::new(&[bearings.clone(), bearings.clone()].concat());
                for len in [16, 13, 8, 3] {
                    let mut row = vec![0f32; len];
                    blur_row_level(&view, &row_lanes, 0, &mut row, level, &lp, 0.25);
                    for (i, v) in row.iter().enumerate() {
                        let run =
                            blur_sum_level(&view, row_lanes.run(i / LANES * LANES), level, &lp);
                        assert_eq!(v.to_bits(), (run[i % LANES] * 0.25).to_bits(), "{len} {i}");
                    }
                }
                let pad_pose = [LevelPose::new(&view, &poses[0], level)];
                // A run that starts in the padding sees zero bearings (the mean).
                let pad = blur_sum_level(&view, lanes.run(LANES), level, &pad_pose);
                assert!(pad.iter().all(|&v| v == view.mean()), "{pad:?}");
            }
            // Count the reads on a last row / column of the level (the wrap-around path).
            let (s, w, _, h, _) = view.level(level);
            for p in &poses {
                for b in &bearings {
                    if let Some((x, y, _, _)) = crate::render::ground_hit(b, p) {
                        let xi = crate::fastmath::floor_i(x * s - 0.5) & (w - 1);
                        let yi = crate::fastmath::floor_i(y * s - 0.5) & h;
                        edge_reads += (xi == w - 1 || yi == h) as usize;
                    }
                }
            }
        }
        assert!(edge_reads > 20, "{edge_reads} reads on a level's edge");
        // Not bit for bit: the two computations do differ somewhere.
        assert!(max_diff > 0.0);
    }
}
