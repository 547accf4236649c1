//! Pyramidal Lucas-Kanade feature tracking.
//!
//! ## OpenCV-compatible tracker ([`track`])
//! A re-implementation of OpenCV's `calcOpticalFlowPyrLK` (Bouguet's pyramidal LK) from its
//! documented behaviour, with the same fixed-point arithmetic so that results agree to a small
//! fraction of a pixel:
//!
//! - pyramid levels `0..=maxLevel` ([`KltPyramid`]); tracking runs from the coarsest level down,
//!   the estimate of level `l+1` times 2 seeds level `l`;
//! - per point and level, the template window `W x W` centred at `u = p / 2^l` (its corner at
//!   `u - (W-1)/2`) is sampled bilinearly from the previous image with 14-bit fixed-point weights
//!   `w00 = round((1-a)(1-b) 2^14)`, `w01 = round(a(1-b) 2^14)`, `w10 = round((1-a) b 2^14)`,
//!   `w11 = 2^14 - w00 - w01 - w10` (intensities kept with 5 fractional bits, `(.. + 2^8) >> 9`,
//!   derivatives rounded to integers, `(.. + 2^13) >> 14`), using the Scharr derivatives of the
//!   previous image;
//! - spatial gradient matrix `G = sum [Ix^2, IxIy; IxIy, Iy^2] / 2^20`; the point fails
//!   (status 0) when `lambda_min(G) / W^2 < minEigThreshold` or `det G < FLT_EPSILON`;
//! - iterations `v <- v + G^-1 b` with `b = -sum (J(v + x) - I(x)) [Ix, Iy] / 2^20`, stopping
//!   after `maxCount` steps, when `|delta|^2 <= eps^2`, or when two consecutive steps cancel
//!   (`|delta_k + delta_{k-1}| < 0.01` per axis, then the point is moved back by half a step);
//! - a point fails when its window leaves the padded image (corner outside `[-W, n)`).
//!
//! All point arithmetic is `f32` as in OpenCV; sums are exact (integers).
//!
//! ## Gyro-aided tracker ([`track_warped`])
//! For fast rotation the template is also warped by a known 2x2 local affine map `A` (from the
//! gyro-predicted rotation, see [`crate::predict`]): it solves `J(v + A x) ~ I(u + x)` for the
//! translation `v` only, with `A` fixed. The Gauss-Newton step uses the template gradient mapped
//! into the new image, `g = A^-T grad I` (inverse-compositional style: `G` is computed once per
//! level). Each pyramid level may use its own window size (the paper: 24 px and 16 px patches
//! on 2 levels).
//!
//! The warped template (`template_warped`) resamples only intensities: the window plus a 1 px
//! border, `(W + 2)^2` samples at `u + A^-1 d`, by fixed-point bilinear interpolation
//! (positions stepped in 16.16 fixed point from one rounded origin and two rounded steps,
//! fractions rounded to 1/128 px, weights `(128 - a)(128 - b)`, `a (128 - b)`, `(128 - a) b`,
//! `a b` summing to `2^14`, intensity x 32 rounded as `(sum + 2^8) >> 9`). Its gradients are
//! the Scharr derivatives of that warped patch, `(3 (dt + db) + 10 dm + 16) >> 5` on the
//! intensities x 32: the gradient of `T(d) = I(u + A^-1 d)` is `A^-T grad I` (chain rule), so
//! the mapped gradient comes out directly and the previous image's derivatives are not read.
//! Until 2026-12-14 the template interpolated the previous image's intensities and Scharr
//! derivatives in `f32` at each of the `W^2` samples and mapped the derivatives by `A^-T`
//! (3 interpolations and a 2 x 2 product per sample instead of one integer interpolation);
//! the change moves tracked points by a median 0.002 px on the bench's rotated EuRoC frame
//! (median error against the true rotation 0.0167 px, was 0.0153; test
//! `warped_patch_template_tracks_like_the_gradient_warp`).
//!
//! ## Speed
//! On x86_64 CPUs with AVX2, hand-written kernels (module `avx2`) build the templates (fixed
//! point: `madd` on 16 columns; warped: the patch 8 samples per step with two gathers and
//! two `madd`, then its Scharr derivatives 16 columns per step) and evaluate the
//! per-iteration residual and the final error (`madd` of the interpolated differences with the
//! gradients). They perform the same integer and `f32` operations as the scalar code, so the
//! results are bit-identical (tests compare both paths, and `examples/digest.rs` hashes the
//! tracker output).
//!
//! The warped template build dominated gyro-aided tracking: bench
//! `klt_100_warped_rot25deg_templates` (no iterations) took ~650 us of the ~915 us of
//! `klt_100_warped_rot25deg` on the AMD EPYC (Zen 1) CI host with the gradient-warping
//! template (168 instructions per 8 samples by `llvm-mca`; six bit-identical variants were no
//! faster). The warped patch takes ~345 us of ~640 us (with the row pairs of
//! [`KltPyramid::new_warped`]; ~430 us with two gathers per 8 samples from a pyramid without
//! them). On Zen 1 the patch's 2 x 2 pixel reads cost the same by two gathers or by 16 scalar
//! loads; gathers are kept (fewer instructions, faster on later CPUs). See the crate's
//! README.md for the figures.

use crate::pyramid::{KltLevel, KltPyramid, Padded};

#[cfg(target_arch = "x86_64")]
mod avx2;

/// Whether the hand-written AVX2 kernels may run (cached by the standard library).
#[inline]
fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Parameters of the OpenCV-compatible tracker (OpenCV's defaults in [`Default`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LkParams {
    /// Window size `W` (pixels, > 2).
    pub window: usize,
    /// Coarsest level (`maxLevel`), 0 = no pyramid.
    pub max_level: usize,
    /// Iteration cap per level (`criteria.maxCount`, clamped to 0..=100).
    pub max_iters: usize,
    /// Step-size threshold in pixels (`criteria.epsilon`, clamped to 0..=10).
    pub epsilon: f64,
    /// `minEigThreshold`.
    pub min_eig_threshold: f32,
}

impl Default for LkParams {
    fn default() -> Self {
        LkParams {
            window: 21,
            max_level: 3,
            max_iters: 30,
            epsilon: 0.01,
            min_eig_threshold: 1e-4,
        }
    }
}

/// Result of tracking one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LkResult {
    /// Tracked position in the next image (level-0 pixels).
    pub pos: [f32; 2],
    /// Whether tracking succeeded.
    pub ok: bool,
    /// Mean absolute intensity residual over the window at the final position (OpenCV `err`);
    /// 0 when the point failed early.
    pub err: f32,
}

const W_BITS: i32 = 14;
const FLT_SCALE: f32 = 1.0 / (1 << 20) as f32;

/// `floor(v) as i32` without the libm call (`f32::floor` is not inlined on baseline x86_64):
/// truncate, then step down for negative non-integers. Identical results, NaN included (0).
#[inline(always)]
fn ifloor(v: f32) -> i32 {
    let i = v as i32;
    i.saturating_sub(((i as f32) > v) as i32)
}

/// Fixed-point bilinear weights `(w00, w01, w10, w11)` of fractional offsets `(a, b)`.
#[inline]
fn weights(a: f32, b: f32) -> (i32, i32, i32, i32) {
    let s = (1 << W_BITS) as f32;
    let w00 = ((1.0 - a) * (1.0 - b) * s).round_ties_even() as i32;
    let w01 = (a * (1.0 - b) * s).round_ties_even() as i32;
    let w10 = ((1.0 - a) * b * s).round_ties_even() as i32;
    (w00, w01, w10, (1 << W_BITS) - w00 - w01 - w10)
}

/// Whether a window with top-left corner `(ix, iy)` lies in the readable region of a level.
#[inline]
fn window_ok(ix: i32, iy: i32, w: usize, h: usize, win: usize) -> bool {
    let win = win as i32;
    !(ix < -win || ix >= w as i32 || iy < -win || iy >= h as i32)
}

/// Track `prev_pts` from `prev` into `next` like OpenCV's `calcOpticalFlowPyrLK`. `prev` needs
/// derivatives. `init` (OpenCV's `OPTFLOW_USE_INITIAL_FLOW`) gives starting positions in the
/// next image; without it the search starts at the previous position.
pub fn track(
    prev: &KltPyramid,
    next: &KltPyramid,
    prev_pts: &[[f32; 2]],
    init: Option<&[[f32; 2]]>,
    params: &LkParams,
) -> Vec<LkResult> {
    track_with(prev, next, prev_pts, init, params, true)
}

/// [`track`] with the AVX2 kernels allowed (`simd`) or not (identical results).
pub(crate) fn track_with(
    prev: &KltPyramid,
    next: &KltPyramid,
    prev_pts: &[[f32; 2]],
    init: Option<&[[f32; 2]]>,
    params: &LkParams,
    simd: bool,
) -> Vec<LkResult> {
    let win = params.window.clamp(3, prev.pad.min(next.pad));
    let max_level = params.max_level.min(prev.max_level()).min(next.max_level());
    let max_iters = params.max_iters.min(100);
    let eps = params.epsilon.clamp(0.0, 10.0);
    let eps2 = eps * eps;
    let mut out: Vec<LkResult> = prev_pts
        .iter()
        .map(|_| LkResult {
            pos: [0.0; 2],
            ok: true,
            err: 0.0,
        })
        .collect();
    let mut scratch = Scratch::new(win);
    for level in (0..=max_level).rev() {
        let (pl, nl) = (&prev.levels[level], &next.levels[level]);
        let scale = 1.0f32 / (1u32 << level) as f32;
        for (i, p) in prev_pts.iter().enumerate() {
            let prev_pt = [p[0] * scale, p[1] * scale];
            let start = if level == max_level {
                match init {
                    Some(v) => [v[i][0] * scale, v[i][1] * scale],
                    None => prev_pt,
                }
            } else {
                [out[i].pos[0] * 2.0, out[i].pos[1] * 2.0]
            };
            out[i].pos = start;
            track_level(
                pl,
                nl,
                prev_pt,
                &mut out[i],
                level,
                win,
                max_iters,
                eps2,
                params.min_eig_threshold,
                &mut scratch,
                simd,
            );
        }
    }
    out
}

/// Template of one point on one level: intensities with 5 fractional bits and Scharr
/// derivatives (32 x gradient), `win x win`, row-major.
struct Scratch {
    ival: Vec<i16>,
    dx: Vec<i16>,
    dy: Vec<i16>,
    /// One row of interpolated, still interleaved `(Ix, Iy)`.
    row: Vec<i32>,
    /// The warped template's intensities with a 1 px border, `(win + 2)^2`, row-major.
    patch: Vec<i16>,
}

impl Scratch {
    fn new(win: usize) -> Self {
        Scratch {
            ival: vec![0; win * win],
            dx: vec![0; win * win],
            dy: vec![0; win * win],
            row: vec![0; 2 * win],
            patch: vec![0; (win + 2) * (win + 2)],
        }
    }
}

/// `sum_x (J(x) - I(x)) * (Ix, Iy)` over one window row, with `J` sampled by fixed-point
/// bilinear weights from rows `r0, r1` (length `n + 1`). Exact: `|J - I| <= 8161` and
/// `|Ix|, |Iy| <= 32767` (the warped template clamps there), so partial sums of 8 columns fit
/// `i32`, which lets the compiler vectorise the loop.
#[inline(always)]
fn row_residual(
    r0: &[u8],
    r1: &[u8],
    iv: &[i16],
    dx: &[i16],
    dy: &[i16],
    w: (i32, i32, i32, i32),
) -> (i64, i64) {
    let n = iv.len();
    let (r0a, r0b, r1a, r1b) = (&r0[..n], &r0[1..n + 1], &r1[..n], &r1[1..n + 1]);
    let (dx, dy) = (&dx[..n], &dy[..n]);
    let (mut s1, mut s2) = (0i64, 0i64);
    let mut c = 0;
    while c < n {
        let e = (c + 8).min(n);
        let (mut a, mut b) = (0i32, 0i32);
        for x in c..e {
            let jv = (r0a[x] as i32 * w.0
                + r0b[x] as i32 * w.1
                + r1a[x] as i32 * w.2
                + r1b[x] as i32 * w.3
                + (1 << (W_BITS - 5 - 1)))
                >> (W_BITS - 5);
            let diff = jv - iv[x] as i32;
            a += diff * dx[x] as i32;
            b += diff * dy[x] as i32;
        }
        s1 += a as i64;
        s2 += b as i64;
        c = e;
    }
    (s1, s2)
}

/// The residual sums of one iteration (scalar reference).
#[inline(always)]
fn residual_impl(
    img_j: &Padded<u8>,
    inx: i32,
    iny: i32,
    win: usize,
    w: (i32, i32, i32, i32),
    s: &Scratch,
) -> (i64, i64) {
    let sj = img_j.stride;
    let (mut b1, mut b2) = (0i64, 0i64);
    for y in 0..win {
        let base = img_j.index(inx as isize, iny as isize + y as isize);
        let r0 = &img_j.data[base..base + win + 1];
        let r1 = &img_j.data[base + sj..base + sj + win + 1];
        let k = y * win..(y + 1) * win;
        let (a, b) = row_residual(r0, r1, &s.ival[k.clone()], &s.dx[k.clone()], &s.dy[k], w);
        b1 += a;
        b2 += b;
    }
    (b1, b2)
}

/// The residual sums of one iteration for the window with top-left corner `(inx, iny)` (inside
/// the padded image), with the AVX2 kernel when allowed and available (identical sums).
#[inline]
fn residual(
    img_j: &Padded<u8>,
    inx: i32,
    iny: i32,
    win: usize,
    w: (i32, i32, i32, i32),
    s: &Scratch,
    simd: bool,
) -> (i64, i64) {
    #[cfg(target_arch = "x86_64")]
    if simd && has_avx2() {
        let base = img_j.index(inx as isize, iny as isize);
        let n = win * win;
        assert!(base + win * img_j.stride + win < img_j.data.len() && s.ival.len() >= n);
        // SAFETY: AVX2 is present; the window plus one row and column is inside the buffer
        // (asserted) and the template holds win * win values.
        return unsafe {
            avx2::residual(
                &img_j.data,
                base,
                img_j.stride,
                win,
                w,
                &s.ival[..n],
                &s.dx[..n],
                &s.dy[..n],
            )
        };
    }
    let _ = simd;
    residual_impl(img_j, inx, iny, win, w, s)
}

/// `sum |J - I|` over the window with top-left corner `(ifx, ify)` (OpenCV's `err` times
/// `32 win^2`), exact; AVX2 kernel when allowed and available.
fn abs_err(
    img_j: &Padded<u8>,
    ifx: i32,
    ify: i32,
    win: usize,
    w: (i32, i32, i32, i32),
    s: &Scratch,
    simd: bool,
) -> i64 {
    let sj = img_j.stride;
    #[cfg(target_arch = "x86_64")]
    if simd && has_avx2() {
        let base = img_j.index(ifx as isize, ify as isize);
        let n = win * win;
        assert!(base + win * sj + win < img_j.data.len() && s.ival.len() >= n);
        // SAFETY: as in `residual`.
        return unsafe { avx2::abs_err(&img_j.data, base, sj, win, w, &s.ival[..n]) };
    }
    let _ = simd;
    let (w00, w01, w10, w11) = w;
    let mut e = 0i64;
    for y in 0..win {
        let base = img_j.index(ifx as isize, ify as isize + y as isize);
        let r0 = &img_j.data[base..base + win + 1];
        let r1 = &img_j.data[base + sj..base + sj + win + 1];
        let iv = &s.ival[y * win..(y + 1) * win];
        let mut row_e = 0i32;
        for x in 0..win {
            let jv = (r0[x] as i32 * w00
                + r0[x + 1] as i32 * w01
                + r1[x] as i32 * w10
                + r1[x + 1] as i32 * w11
                + (1 << (W_BITS - 5 - 1)))
                >> (W_BITS - 5);
            row_e += (jv - iv[x] as i32).abs();
        }
        e += row_e as i64;
    }
    e
}

/// Sample the template window with corner `(ipx + a, ipy + b)` with OpenCV's fixed-point
/// bilinear weights and return `(A11, A12, A22)` (exact integer sums). With `simd` and AVX2
/// the whole multiples of 8 columns of every row go through [`avx2::fixed_row`] (identical
/// values), the rest through the scalar loop.
#[allow(clippy::too_many_arguments)]
fn template_fixed(
    prev: &KltLevel,
    ipx: i32,
    ipy: i32,
    a: f32,
    b: f32,
    win: usize,
    s: &mut Scratch,
    simd: bool,
) -> (i64, i64, i64) {
    let img_i: &Padded<u8> = &prev.img;
    let deriv = prev
        .deriv
        .as_ref()
        .expect("the previous pyramid of a tracking step needs derivatives");
    let w = weights(a, b);
    let (si, sd) = (img_i.stride, deriv.stride);
    let simd_cols = if simd && has_avx2() { win / 8 * 8 } else { 0 };
    let (mut a11, mut a12, mut a22) = (0i64, 0i64, 0i64);
    for y in 0..win {
        let base = img_i.index(ipx as isize, ipy as isize + y as isize);
        let dbase = deriv.index(ipx as isize, ipy as isize + y as isize);
        let r0 = &img_i.data[base..base + win + 1];
        let r1 = &img_i.data[base + si..base + si + win + 1];
        let d0 = deriv.data[dbase..dbase + win + 1].as_flattened();
        let d1 = deriv.data[dbase + sd..dbase + sd + win + 1].as_flattened();
        let k = y * win..(y + 1) * win;
        let (iv, dxv, dyv) = (&mut s.ival[k.clone()], &mut s.dx[k.clone()], &mut s.dy[k]);
        #[cfg(target_arch = "x86_64")]
        if simd_cols > 0 {
            // SAFETY: AVX2 is present (`has_avx2`); the kernel itself is safe to call then.
            let r = unsafe { avx2::fixed_row(r0, r1, d0, d1, simd_cols, w, iv, dxv, dyv) };
            a11 += r.0;
            a12 += r.1;
            a22 += r.2;
        }
        let r = fixed_row_scalar(r0, r1, d0, d1, simd_cols, w, iv, dxv, dyv, &mut s.row);
        a11 += r.0;
        a12 += r.1;
        a22 += r.2;
    }
    (a11, a12, a22)
}

/// Columns `x0..` of one row of the fixed-point template (scalar reference of
/// [`avx2::fixed_row`]): `r0, r1` image rows and `d0, d1` interleaved derivative rows from the
/// window's left edge, `iv, dxv, dyv` the template row; `row` is scratch.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn fixed_row_scalar(
    r0: &[u8],
    r1: &[u8],
    d0: &[i16],
    d1: &[i16],
    x0: usize,
    (w00, w01, w10, w11): (i32, i32, i32, i32),
    iv: &mut [i16],
    dxv: &mut [i16],
    dyv: &mut [i16],
    row: &mut [i32],
) -> (i64, i64, i64) {
    let win = iv.len();
    for x in x0..win {
        iv[x] = ((r0[x] as i32 * w00
            + r0[x + 1] as i32 * w01
            + r1[x] as i32 * w10
            + r1[x + 1] as i32 * w11
            + (1 << (W_BITS - 5 - 1)))
            >> (W_BITS - 5)) as i16;
    }
    // The derivatives on the interleaved `(Ix, Iy)` buffer: entry `j` and `j + 2` are the
    // same component of neighbouring pixels, so one contiguous loop does both.
    for j in 2 * x0..2 * win {
        row[j] = (d0[j] as i32 * w00
            + d0[j + 2] as i32 * w01
            + d1[j] as i32 * w10
            + d1[j + 2] as i32 * w11
            + (1 << (W_BITS - 1)))
            >> W_BITS;
    }
    let (mut s11, mut s12, mut s22) = (0i32, 0i32, 0i32);
    for x in x0..win {
        let (ix, iy) = (row[2 * x], row[2 * x + 1]);
        dxv[x] = ix as i16;
        dyv[x] = iy as i16;
        // |ix|, |iy| <= 4080, so a row of <= 64 products fits in i32.
        s11 += ix * ix;
        s12 += ix * iy;
        s22 += iy * iy;
    }
    (s11 as i64, s12 as i64, s22 as i64)
}

/// Fractional bits of the warped template's sample positions (fixed point).
const POS_BITS: u32 = 16;
/// Fractional bits of each axis of the warped template's bilinear weights (1/128 px).
const FRAC_BITS: u32 = 7;

/// The fixed-point sample grid of a warped template with its 1 px border: sample `(r, c)`
/// (`r, c < win + 2`) lies at `origin + r row_step + c col_step` (each `[x, y]`, divided by
/// `2^16`) in coordinates of the padded buffer (pixel `(0, 0)` is the buffer's first byte).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct WarpGrid {
    origin: [i64; 2],
    row_step: [i64; 2],
    col_step: [i64; 2],
    /// Every position fits the AVX2 kernel's `i32` arithmetic (buffer coordinates < 2^15)
    /// and its 4-byte reads stay inside the buffer.
    simd_ok: bool,
}

impl WarpGrid {
    /// Fixed-point position of patch sample `(r, c)`.
    #[inline(always)]
    fn at(&self, r: usize, c: usize) -> (i64, i64) {
        let (r, c) = (r as i64, c as i64);
        (
            self.origin[0] + r * self.row_step[0] + c * self.col_step[0],
            self.origin[1] + r * self.row_step[1] + c * self.col_step[1],
        )
    }
}

/// The sample grid of the warped template around `u` (level pixels) for `a_inv = A^-1`, after
/// checking that every bilinear read of the grid (the 2 x 2 pixels at the floor of each
/// position) lies inside the padded image. `None` when it does not or an input is not finite.
///
/// Rounding: the grid's first sample is `round(2^16 p) + 2^8` and its steps `round(2^16 A^-1 e)`
/// (computed in `f64`). The `+ 2^8` makes the later truncation to 1/128 px a rounding to the
/// nearest 1/128 px; stepping adds at most `(win + 1) 2^-16` px of error across the patch.
fn warp_grid(img: &Padded<u8>, u: [f32; 2], a_inv: [[f32; 2]; 2], win: usize) -> Option<WarpGrid> {
    let m = a_inv.map(|r| r.map(|v| v as f64));
    let (ux, uy) = (u[0] as f64 + img.pad as f64, u[1] as f64 + img.pad as f64);
    let finite = ux.abs() < 1e6 && uy.abs() < 1e6 && m.iter().flatten().all(|v| v.abs() < 1e3);
    if !finite {
        // Also false for NaN.
        return None;
    }
    let sc = (1u64 << POS_BITS) as f64;
    let bias = 1i64 << (POS_BITS - FRAC_BITS - 1);
    // `f64::round` is a libm call on baseline x86_64: round half away from zero by hand.
    let fix = |v: f64| {
        let t = v * sc;
        (t.abs() + 0.5) as i64 * if t < 0.0 { -1 } else { 1 }
    };
    let half = (win as f64 - 1.0) * 0.5 + 1.0;
    let g = WarpGrid {
        origin: [
            fix(ux - (m[0][0] + m[0][1]) * half) + bias,
            fix(uy - (m[1][0] + m[1][1]) * half) + bias,
        ],
        row_step: [fix(m[0][1]), fix(m[1][1])],
        col_step: [fix(m[0][0]), fix(m[1][0])],
        simd_ok: false,
    };
    // Linear in r and c: every coordinate's extremes are at the corners.
    let p1 = win + 1;
    let corners = [g.at(0, 0), g.at(0, p1), g.at(p1, 0), g.at(p1, p1)];
    let (xa, xb) = (
        corners.iter().map(|c| c.0).min()?,
        corners.iter().map(|c| c.0).max()?,
    );
    let (ya, yb) = (
        corners.iter().map(|c| c.1).min()?,
        corners.iter().map(|c| c.1).max()?,
    );
    let (pw, ph) = (
        img.stride as i64,
        img.data.len() as i64 / img.stride.max(1) as i64,
    );
    let (fxa, fxb, fya, fyb) = (
        xa >> POS_BITS,
        xb >> POS_BITS,
        ya >> POS_BITS,
        yb >> POS_BITS,
    );
    if fxa < 0 || fya < 0 || fxb + 1 >= pw || fyb + 1 >= ph {
        return None;
    }
    let last_read = (fyb + 1) * pw + fxb + 3;
    Some(WarpGrid {
        simd_ok: pw < (1 << 15) && ph < (1 << 15) && last_read < img.data.len() as i64,
        ..g
    })
}

/// One sample of the warped patch at fixed-point buffer position `(x, y)`: bilinear with the
/// position rounded to 1/128 px, per-axis fractions `a, b` in 1/128, weights
/// `(128 - a)(128 - b), a (128 - b), (128 - a) b, a b` (sum `2^14`), intensity x 32 rounded:
/// `(sum + 2^8) >> 9`. The same integer operations as [`avx2::patch_row`].
#[inline(always)]
fn patch_sample(img: &[u8], stride: usize, x: i64, y: i64) -> i16 {
    let (fx, fy) = ((x >> POS_BITS) as usize, (y >> POS_BITS) as usize);
    let sh = POS_BITS - FRAC_BITS;
    let mask = (1 << FRAC_BITS) - 1;
    let (a, b) = (((x >> sh) & mask) as i32, ((y >> sh) & mask) as i32);
    let (ia, ib) = ((1 << FRAC_BITS) - a, (1 << FRAC_BITS) - b);
    let i = fy * stride + fx;
    ((img[i] as i32 * ia * ib
        + img[i + 1] as i32 * a * ib
        + img[i + stride] as i32 * ia * b
        + img[i + stride + 1] as i32 * a * b
        + (1 << (2 * FRAC_BITS - 5 - 1)))
        >> (2 * FRAC_BITS - 5)) as i16
}

/// Scharr derivatives `(Ix, Iy)` (32 x gradient) at patch pixel `(y + 1, x + 1)` of a patch
/// of intensities x 32 with `p` columns: `(3 (dt + db) + 10 dm + 16) >> 5` with `dt, dm, db`
/// the central differences (2 px apart) of the rows above, at and below (and the transposed
/// form for `Iy`). The same integer operations as [`avx2::patch_scharr_row`].
#[inline(always)]
fn patch_scharr(patch: &[i16], p: usize, y: usize, x: usize) -> (i32, i32) {
    let at = |r: usize, c: usize| patch[r * p + c] as i32;
    let ix = (3 * ((at(y, x + 2) - at(y, x)) + (at(y + 2, x + 2) - at(y + 2, x)))
        + 10 * (at(y + 1, x + 2) - at(y + 1, x))
        + 16)
        >> 5;
    let iy = (3 * ((at(y + 2, x) - at(y, x)) + (at(y + 2, x + 2) - at(y, x + 2)))
        + 10 * (at(y + 2, x + 1) - at(y, x + 1))
        + 16)
        >> 5;
    (ix, iy)
}

/// Template of the gyro-aided tracker: the previous image resampled at `u + A^-1 d` for the
/// window offsets `d` of the *next* image, so that the translation-only solver sees a template
/// aligned with the next image. Values use OpenCV's fixed-point scales (intensity x 32, Scharr
/// derivative = 32 x gradient).
///
/// Only intensities are resampled: the `(win + 2)^2` patch including a 1 px border, by
/// fixed-point bilinear interpolation ([`patch_sample`]: positions stepped in 16.16 fixed
/// point, fractions rounded to 1/128 px, 14-bit weights). The gradients are the Scharr
/// derivatives of that warped patch ([`patch_scharr`]): by the chain rule the gradient of
/// `T(d) = I(u + A^-1 d)` is `A^-T grad I`, the mapped gradient the solver needs, so the
/// previous image's derivatives are not read. (Before 2026-12-14 the Scharr derivatives of the
/// previous image were interpolated in `f32` and mapped by `A^-T`: 3 bilinear interpolations
/// and a 2 x 2 product per sample instead of 1; the Scharr smoothing now acts across the
/// warped rather than the image axes.) `None` when the warped patch leaves the padded image.
fn template_warped(
    prev: &KltLevel,
    u: [f32; 2],
    a_inv: [[f32; 2]; 2],
    win: usize,
    s: &mut Scratch,
    simd: bool,
) -> Option<(i64, i64, i64)> {
    let img = &prev.img;
    let p = win + 2;
    let g = warp_grid(img, u, a_inv, win)?;
    let simd = simd && has_avx2() && g.simd_ok;
    #[cfg(target_arch = "x86_64")]
    if simd && p >= 8 && g.row_step == [0, 1 << POS_BITS] && g.col_step == [1 << POS_BITS, 0] {
        // The identity (a seed without rotation): one set of weights for the whole patch.
        let (x, y) = (g.origin[0], g.origin[1]);
        let sh = POS_BITS - FRAC_BITS;
        let mask = (1 << FRAC_BITS) - 1;
        let (a, b) = (((x >> sh) & mask) as i32, ((y >> sh) & mask) as i32);
        let (ia, ib) = ((1 << FRAC_BITS) - a, (1 << FRAC_BITS) - b);
        let first = (y >> POS_BITS) as usize * img.stride + (x >> POS_BITS) as usize;
        // SAFETY: AVX2 is present; `warp_grid` checked that the patch and one more row and
        // column lie inside the padded image.
        unsafe {
            avx2::patch_identity(
                &img.data,
                img.stride,
                first,
                (ia * ib, a * ib, ia * b, a * b),
                p,
                &mut s.patch,
            )
        };
        return Some(template_from_patch(win, s, simd));
    }
    #[cfg(target_arch = "x86_64")]
    if simd && p >= 8 {
        let n32 = |v: [i64; 2]| [v[0] as i32, v[1] as i32];
        // SAFETY: AVX2 is present; `warp_grid` checked every read of the grid against the
        // padded image and that positions fit i32 (`simd_ok`).
        unsafe {
            avx2::patch(
                &img.data,
                prev.pairs
                    .as_deref()
                    .filter(|q| q.len() >= 2 * img.data.len()),
                img.stride,
                n32(g.origin),
                n32(g.row_step),
                n32(g.col_step),
                p,
                &mut s.patch,
            )
        };
        return Some(template_from_patch(win, s, simd));
    }
    for r in 0..p {
        for c in 0..p {
            let (x, y) = g.at(r, c);
            s.patch[r * p + c] = patch_sample(&img.data, img.stride, x, y);
        }
    }
    Some(template_from_patch(win, s, simd))
}

/// The template (intensities, Scharr derivatives) and `(sum Ix^2, sum Ix Iy, sum Iy^2)` from
/// the bordered patch in `s.patch`; AVX2 for whole multiples of 8 columns when `simd`.
fn template_from_patch(win: usize, s: &mut Scratch, simd: bool) -> (i64, i64, i64) {
    let p = win + 2;
    let (mut a11, mut a12, mut a22) = (0i64, 0i64, 0i64);
    for y in 0..win {
        let k = y * win;
        let mut done = 0;
        #[cfg(target_arch = "x86_64")]
        if simd && win >= 8 {
            done = win / 8 * 8;
            // SAFETY: AVX2 is present (the caller checked `has_avx2`).
            let r = unsafe {
                avx2::patch_scharr_row(
                    &s.patch,
                    p,
                    y,
                    done,
                    &mut s.ival[k..k + done],
                    &mut s.dx[k..k + done],
                    &mut s.dy[k..k + done],
                )
            };
            a11 += r.0;
            a12 += r.1;
            a22 += r.2;
        }
        let _ = simd;
        let (mut r11, mut r12, mut r22) = (0i64, 0i64, 0i64);
        for x in done..win {
            let (ix, iy) = patch_scharr(&s.patch, p, y, x);
            s.ival[k + x] = s.patch[(y + 1) * p + x + 1];
            s.dx[k + x] = ix as i16;
            s.dy[k + x] = iy as i16;
            r11 += (ix * ix) as i64;
            r12 += (ix * iy) as i64;
            r22 += (iy * iy) as i64;
        }
        a11 += r11;
        a12 += r12;
        a22 += r22;
    }
    (a11, a12, a22)
}

/// Solver settings shared by both trackers.
#[derive(Debug, Clone, Copy)]
struct Solve {
    /// Use the AVX2 kernels when the CPU has them.
    simd: bool,
    level: usize,
    win: usize,
    max_iters: usize,
    eps2: f64,
    min_eig: f32,
    /// Compute the final error `LkResult::err` on level 0 (else it stays 0).
    final_error: bool,
}

/// The Lucas-Kanade iterations on one level given a template (OpenCV's loop): updates
/// `res.pos` (window centre, level pixels) and `res.ok`.
fn solve_level(next: &KltLevel, g: (i64, i64, i64), res: &mut LkResult, cfg: Solve, s: &Scratch) {
    let Solve {
        simd,
        level,
        win,
        max_iters,
        eps2,
        min_eig,
        final_error,
    } = cfg;
    let img_j: &Padded<u8> = &next.img;
    let half = (win as f32 - 1.0) * 0.5;
    let a11 = g.0 as f32 * FLT_SCALE;
    let a12 = g.1 as f32 * FLT_SCALE;
    let a22 = g.2 as f32 * FLT_SCALE;
    let det = a11 * a22 - a12 * a12;
    let min_eig_val =
        (a22 + a11 - ((a11 - a22) * (a11 - a22) + 4.0 * a12 * a12).sqrt()) / (2 * win * win) as f32;
    if min_eig_val < min_eig || det < f32::EPSILON {
        if level == 0 {
            res.ok = false;
        }
        return;
    }
    let dinv = 1.0 / det;
    let mut nx = res.pos[0] - half;
    let mut ny = res.pos[1] - half;
    let mut prev_delta = [0.0f32; 2];
    for j in 0..max_iters {
        let (inx, iny) = (ifloor(nx), ifloor(ny));
        if !window_ok(inx, iny, img_j.width, img_j.height, win) {
            if level == 0 {
                res.ok = false;
            }
            break;
        }
        let (b1, b2) = residual(
            img_j,
            inx,
            iny,
            win,
            weights(nx - inx as f32, ny - iny as f32),
            s,
            simd,
        );
        let b1 = b1 as f32 * FLT_SCALE;
        let b2 = b2 as f32 * FLT_SCALE;
        let dx = (a12 * b2 - a22 * b1) * dinv;
        let dy = (a12 * b1 - a11 * b2) * dinv;
        nx += dx;
        ny += dy;
        res.pos = [nx + half, ny + half];
        if (dx as f64) * (dx as f64) + (dy as f64) * (dy as f64) <= eps2 {
            break;
        }
        if j > 0
            && (((dx + prev_delta[0]).abs()) as f64) < 0.01
            && (((dy + prev_delta[1]).abs()) as f64) < 0.01
        {
            res.pos[0] -= dx * 0.5;
            res.pos[1] -= dy * 0.5;
            break;
        }
        prev_delta = [dx, dy];
    }
    if res.ok && level == 0 {
        // Final residual (OpenCV computes it whenever `err` is requested, and fails points whose
        // final window left the image).
        let fx = res.pos[0] - half;
        let fy = res.pos[1] - half;
        let (ifx, ify) = (ifloor(fx), ifloor(fy));
        if !window_ok(ifx, ify, img_j.width, img_j.height, win) {
            res.ok = false;
            return;
        }
        if !final_error {
            return;
        }
        // Exact integer sum (OpenCV accumulates the same terms in f32).
        let e = abs_err(
            img_j,
            ifx,
            ify,
            win,
            weights(fx - ifx as f32, fy - ify as f32),
            s,
            simd,
        );
        res.err = e as f32 / (32 * win * win) as f32;
    }
}

/// One level of [`track`] for one point (OpenCV's `LKTrackerInvoker`).
#[allow(clippy::too_many_arguments)]
fn track_level(
    prev: &KltLevel,
    next: &KltLevel,
    prev_pt: [f32; 2],
    res: &mut LkResult,
    level: usize,
    win: usize,
    max_iters: usize,
    eps2: f64,
    min_eig: f32,
    s: &mut Scratch,
    simd: bool,
) {
    let half = (win as f32 - 1.0) * 0.5;
    let px = prev_pt[0] - half;
    let py = prev_pt[1] - half;
    let (ipx, ipy) = (ifloor(px), ifloor(py));
    let (w, h) = (prev.img.width, prev.img.height);
    if !window_ok(ipx, ipy, w, h, win) {
        if level == 0 {
            res.ok = false;
            res.err = 0.0;
        }
        return;
    }
    let g = template_fixed(
        prev,
        ipx,
        ipy,
        px - ipx as f32,
        py - ipy as f32,
        win,
        s,
        simd,
    );
    solve_level(
        next,
        g,
        res,
        Solve {
            simd,
            level,
            win,
            max_iters,
            eps2,
            min_eig,
            final_error: true,
        },
        s,
    );
}

/// Parameters of the gyro-aided tracker [`track_warped`].
#[derive(Debug, Clone, PartialEq)]
pub struct WarpedParams {
    /// Window size per level, level 0 first; the last entry is used for deeper levels.
    pub windows: Vec<usize>,
    /// Coarsest level.
    pub max_level: usize,
    pub max_iters: usize,
    pub epsilon: f64,
    pub min_eig_threshold: f32,
    /// Compute [`LkResult::err`] (OpenCV's mean absolute residual, one more pass over the
    /// level-0 window); `false` leaves it 0 (the final window check still runs).
    pub final_error: bool,
    /// Step-size threshold on the levels above 0 (their pixels); `None`: `epsilon`. A coarse
    /// level only seeds the next one, which refines it, so it need not converge as tightly.
    pub coarse_epsilon: Option<f64>,
}

impl Default for WarpedParams {
    /// The paper's front-end: 2 levels (0 and 1) with 24 px and 16 px patches.
    fn default() -> Self {
        WarpedParams {
            windows: vec![24, 16],
            max_level: 1,
            max_iters: 30,
            epsilon: 0.01,
            min_eig_threshold: 1e-4,
            final_error: true,
            coarse_epsilon: None,
        }
    }
}

impl WarpedParams {
    /// Window on `level`.
    pub fn window(&self, level: usize) -> usize {
        *self
            .windows
            .get(level)
            .or(self.windows.last())
            .unwrap_or(&21)
    }
    /// Largest window over the levels (the pyramid padding needed).
    pub fn max_window(&self) -> usize {
        (0..=self.max_level)
            .map(|l| self.window(l))
            .max()
            .unwrap_or(21)
    }
}

/// A point to track with its prediction: previous position, predicted position in the next
/// image and the predicted local affine map `A = d(next pixel)/d(prev pixel)` (row-major).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Seed {
    pub prev: [f32; 2],
    pub predicted: [f32; 2],
    pub affine: [[f32; 2]; 2],
}

/// Gyro-aided pyramidal tracking (see the module docs): per level, the template is the previous
/// image warped by the predicted affine map, then the OpenCV iterations solve for the
/// translation. With `A = I`, the same window on every level and a `prev` pyramid with
/// derivatives it is [`track`] with an initial flow (OpenCV's fixed-point template). The
/// warped template does not read derivatives, so `prev` may be built without them (then the
/// warped patch also serves seeds with `A = I`).
pub fn track_warped(
    prev: &KltPyramid,
    next: &KltPyramid,
    seeds: &[Seed],
    params: &WarpedParams,
) -> Vec<LkResult> {
    track_warped_with(prev, next, seeds, params, true)
}

/// [`track_warped`], with the AVX2 kernels allowed (`simd`, when the CPU has AVX2) or not
/// (the scalar reference; the results are identical).
pub(crate) fn track_warped_with(
    prev: &KltPyramid,
    next: &KltPyramid,
    seeds: &[Seed],
    params: &WarpedParams,
    simd: bool,
) -> Vec<LkResult> {
    track_warped_impl(prev, next, seeds, params, simd, template_warped)
}

/// The warped template builder of [`track_warped_impl`] (a test swaps in the one of before
/// 2026-12-14 to measure the change).
type WarpedTemplate =
    fn(&KltLevel, [f32; 2], [[f32; 2]; 2], usize, &mut Scratch, bool) -> Option<(i64, i64, i64)>;

/// [`track_warped_with`] with the warped template built by `template`.
fn track_warped_impl(
    prev: &KltPyramid,
    next: &KltPyramid,
    seeds: &[Seed],
    params: &WarpedParams,
    simd: bool,
    template: WarpedTemplate,
) -> Vec<LkResult> {
    let max_level = params.max_level.min(prev.max_level()).min(next.max_level());
    let wmax = params.max_window().min(prev.pad).min(next.pad).max(3);
    let mut s = Scratch::new(wmax);
    let eps = params.epsilon.clamp(0.0, 10.0);
    let coarse_eps = params
        .coarse_epsilon
        .unwrap_or(params.epsilon)
        .clamp(0.0, 10.0);
    let mut out = Vec::with_capacity(seeds.len());
    for seed in seeds {
        let a = seed.affine;
        let det = a[0][0] * a[1][1] - a[0][1] * a[1][0];
        let mut res = LkResult {
            pos: [0.0; 2],
            ok: det.is_finite() && det.abs() > 1e-3,
            err: 0.0,
        };
        if !res.ok {
            out.push(res);
            continue;
        }
        let a_inv = [
            [a[1][1] / det, -a[0][1] / det],
            [-a[1][0] / det, a[0][0] / det],
        ];
        // Below 1e-4 the warp moves window corners by < 0.002 px: use the exact OpenCV path.
        let identity = (a[0][0] - 1.0).abs() < 1e-4
            && (a[1][1] - 1.0).abs() < 1e-4
            && a[0][1].abs() < 1e-4
            && a[1][0].abs() < 1e-4;
        for level in (0..=max_level).rev() {
            let win = params.window(level).clamp(3, wmax);
            let scale = 1.0f32 / (1u32 << level) as f32;
            let u = [seed.prev[0] * scale, seed.prev[1] * scale];
            res.pos = if level == max_level {
                [seed.predicted[0] * scale, seed.predicted[1] * scale]
            } else {
                [res.pos[0] * 2.0, res.pos[1] * 2.0]
            };
            let (pl, nl) = (&prev.levels[level], &next.levels[level]);
            let g = if identity && pl.deriv.is_some() {
                // OpenCV's exact fixed-point template (it reads the previous image's
                // derivatives; without them the warped patch serves for A = I too).
                let half = (win as f32 - 1.0) * 0.5;
                let (px, py) = (u[0] - half, u[1] - half);
                let (ipx, ipy) = (ifloor(px), ifloor(py));
                window_ok(ipx, ipy, pl.img.width, pl.img.height, win).then(|| {
                    template_fixed(
                        pl,
                        ipx,
                        ipy,
                        px - ipx as f32,
                        py - ipy as f32,
                        win,
                        &mut s,
                        simd,
                    )
                })
            } else if identity {
                // Exactly the identity: the patch's fast path for one set of weights.
                template(pl, u, [[1.0, 0.0], [0.0, 1.0]], win, &mut s, simd)
            } else {
                template(pl, u, a_inv, win, &mut s, simd)
            };
            let Some(g) = g else {
                res.ok = false;
                break;
            };
            solve_level(
                nl,
                g,
                &mut res,
                Solve {
                    simd,
                    level,
                    win,
                    max_iters: params.max_iters.min(100),
                    eps2: if level > 0 {
                        coarse_eps * coarse_eps
                    } else {
                        eps * eps
                    },
                    min_eig: params.min_eig_threshold,
                    final_error: params.final_error,
                },
                &s,
            );
            if !res.ok {
                break;
            }
        }
        out.push(res);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::GrayImage;

    /// A smooth random texture (sum of a few sinusoids).
    fn texture(w: usize, h: usize, shift: (f64, f64), rot: f64) -> GrayImage {
        let (c, s) = (rot.cos(), rot.sin());
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        GrayImage::from_fn(w, h, |x, y| {
            // Inverse map: next pixel -> texture coordinates.
            let (dx, dy) = (x as f64 - cx - shift.0, y as f64 - cy - shift.1);
            let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
            let f = 128.0
                + 40.0 * (u * 0.21 + v * 0.05).sin()
                + 35.0 * (u * 0.07 - v * 0.23).cos()
                + 25.0 * ((u * 0.13 + v * 0.17).sin() * (v * 0.11).cos());
            f.clamp(0.0, 255.0).round() as u8
        })
    }

    #[test]
    fn recovers_a_known_shift() {
        let i0 = texture(160, 120, (0.0, 0.0), 0.0);
        let i1 = texture(160, 120, (3.4, -2.2), 0.0);
        let p0 = KltPyramid::new(&i0, 2, 21, true);
        let p1 = KltPyramid::new(&i1, 2, 21, true);
        let pts: Vec<[f32; 2]> = (0..5)
            .flat_map(|i| (0..4).map(move |j| [40.0 + 20.0 * i as f32, 30.0 + 20.0 * j as f32]))
            .collect();
        let r = track(&p0, &p1, &pts, None, &LkParams::default());
        for (p, r) in pts.iter().zip(&r) {
            assert!(r.ok);
            assert!(
                (r.pos[0] - p[0] - 3.4).abs() < 0.1 && (r.pos[1] - p[1] + 2.2).abs() < 0.1,
                "{p:?} -> {:?}",
                r.pos
            );
        }
        // Flat image: no gradient, every point fails the eigenvalue test.
        let flat = KltPyramid::new(&GrayImage::filled(160, 120, 50), 2, 21, true);
        assert!(
            track(&flat, &flat, &pts, None, &LkParams::default())
                .iter()
                .all(|r| !r.ok)
        );
    }

    #[test]
    fn warped_tracker_handles_rotation() {
        let rot = 0.35f64; // 20 degrees in-plane
        let i0 = texture(200, 160, (0.0, 0.0), 0.0);
        let i1 = texture(200, 160, (0.0, 0.0), rot);
        let p0 = KltPyramid::new(&i0, 1, 24, true);
        let p1 = KltPyramid::new(&i1, 1, 24, true);
        let (c, s) = (rot.cos() as f32, rot.sin() as f32);
        let mut seeds = vec![];
        let mut truth = vec![];
        for i in 0..4 {
            for j in 0..3 {
                let p = [60.0 + 25.0 * i as f32, 50.0 + 25.0 * j as f32];
                let (dx, dy) = (p[0] - 100.0, p[1] - 80.0);
                let q = [100.0 + c * dx - s * dy, 80.0 + s * dx + c * dy];
                truth.push(q);
                // Predicted position off by ~1.5 px; affine = the rotation.
                seeds.push(Seed {
                    prev: p,
                    predicted: [q[0] + 1.2, q[1] - 0.9],
                    affine: [[c, -s], [s, c]],
                });
            }
        }
        let r = track_warped(&p0, &p1, &seeds, &WarpedParams::default());
        for (r, q) in r.iter().zip(&truth) {
            assert!(r.ok);
            let e = ((r.pos[0] - q[0]).powi(2) + (r.pos[1] - q[1]).powi(2)).sqrt();
            assert!(e < 0.15, "error {e}");
        }
    }

    /// Random affine maps around rotations, shears and scalings (some near the image border);
    /// every third one is the identity (the fixed-point template path).
    fn random_seeds(n: usize, w: f32, h: f32, seed: u64) -> Vec<Seed> {
        let mut rng = ftq_core::rng::Rng::new(seed);
        (0..n)
            .map(|i| {
                let ang = rng.uniform_range(-0.8, 0.8) as f32;
                let sc = rng.uniform_range(0.8, 1.25) as f32;
                let sh = rng.uniform_range(-0.2, 0.2) as f32;
                let (c, s) = (ang.cos() * sc, ang.sin() * sc);
                let p = [
                    rng.uniform_range(-10.0, w as f64 + 10.0) as f32,
                    rng.uniform_range(-10.0, h as f64 + 10.0) as f32,
                ];
                Seed {
                    prev: p,
                    predicted: [
                        p[0] + rng.uniform_range(-3.0, 3.0) as f32,
                        p[1] + rng.uniform_range(-3.0, 3.0) as f32,
                    ],
                    affine: if i % 3 == 0 {
                        [[1.0, 0.0], [0.0, 1.0]]
                    } else {
                        [[c, -s + sh], [s, c]]
                    },
                }
            })
            .collect()
    }

    #[test]
    fn avx2_templates_equal_scalar_templates() {
        let i0 = texture(200, 160, (0.0, 0.0), 0.0);
        // With and without the row pairs (one or two gathers per 8 samples).
        let pyramids = [
            KltPyramid::new(&i0, 1, 24, true),
            KltPyramid::new_warped(&i0, 1, 24),
        ];
        let mut rng = ftq_core::rng::Rng::new(3);
        for (win, p0) in [3usize, 8, 12, 16, 17, 24]
            .into_iter()
            .flat_map(|w| pyramids.iter().map(move |p| (w, p)))
        {
            let (mut a, mut b) = (Scratch::new(win), Scratch::new(win));
            for level in 0..2 {
                let pl = &p0.levels[level];
                for k in 0..200 {
                    let ang = rng.uniform_range(-1.0, 1.0) as f32;
                    let (c, s) = (ang.cos(), ang.sin());
                    // Every fourth the identity (the patch's one-weight path).
                    let a_inv = if k % 4 == 0 {
                        [[1.0, 0.0], [0.0, 1.0]]
                    } else {
                        [[c, s + 0.1], [-s, c * 1.1]]
                    };
                    let u = [
                        rng.uniform_range(-30.0, 230.0) as f32,
                        rng.uniform_range(-30.0, 190.0) as f32,
                    ];
                    let ga = template_warped(pl, u, a_inv, win, &mut a, true);
                    let gb = template_warped(pl, u, a_inv, win, &mut b, false);
                    assert_eq!(ga, gb, "win {win} u {u:?}");
                    if ga.is_some() {
                        let n = win * win;
                        assert_eq!(a.ival[..n], b.ival[..n]);
                        assert_eq!(a.dx[..n], b.dx[..n]);
                        assert_eq!(a.dy[..n], b.dy[..n]);
                    }
                }
            }
        }
    }

    /// The warped template of before 2026-12-14 (scalar): the previous image's intensities and
    /// Scharr derivatives interpolated bilinearly in `f32` at each sample, the derivatives
    /// mapped by `A^-T` and rounded.
    fn template_gradient_warp(
        prev: &KltLevel,
        u: [f32; 2],
        a_inv: [[f32; 2]; 2],
        win: usize,
        s: &mut Scratch,
        _simd: bool,
    ) -> Option<(i64, i64, i64)> {
        let (img, deriv) = (&prev.img, prev.deriv.as_ref().expect("derivatives"));
        let half = (win as f32 - 1.0) * 0.5;
        let pad = img.pad as f32;
        for (cx, cy) in [(-half, -half), (half, -half), (-half, half), (half, half)] {
            let sx = u[0] + a_inv[0][0] * cx + a_inv[0][1] * cy;
            let sy = u[1] + a_inv[1][0] * cx + a_inv[1][1] * cy;
            let ok = sx.floor() >= -pad
                && sy.floor() >= -pad
                && sx.floor() + 1.0 < img.width as f32 + pad
                && sy.floor() + 1.0 < img.height as f32 + pad;
            if !ok {
                return None;
            }
        }
        let at = [[a_inv[0][0], a_inv[1][0]], [a_inv[0][1], a_inv[1][1]]];
        let (mut a11, mut a12, mut a22) = (0i64, 0i64, 0i64);
        let stride = img.stride;
        for y in 0..win {
            let dy = y as f32 - half;
            let mut sx = u[0] - a_inv[0][0] * half + a_inv[0][1] * dy;
            let mut sy = u[1] - a_inv[1][0] * half + a_inv[1][1] * dy;
            for x in 0..win {
                let (fx, fy) = (sx.floor(), sy.floor());
                let (a, b) = (sx - fx, sy - fy);
                let i = img.index(fx as isize, fy as isize);
                let w = [(1.0 - a) * (1.0 - b), a * (1.0 - b), (1.0 - a) * b, a * b];
                let nb = [i, i + 1, i + stride, i + stride + 1];
                let bil = |f: &dyn Fn(usize) -> f32| (0..4).map(|k| w[k] * f(nb[k])).sum::<f32>();
                let v = bil(&|j| img.data[j] as f32);
                let gx = bil(&|j| deriv.data[j][0] as f32);
                let gy = bil(&|j| deriv.data[j][1] as f32);
                let ix = (at[0][0] * gx + at[0][1] * gy + 0.5).floor() as i32;
                let iy = (at[1][0] * gx + at[1][1] * gy + 0.5).floor() as i32;
                let k = y * win + x;
                s.ival[k] = (v * 32.0 + 0.5) as i16;
                (s.dx[k], s.dy[k]) = (ix as i16, iy as i16);
                a11 += (ix * ix) as i64;
                a12 += (ix * iy) as i64;
                a22 += (iy * iy) as i64;
                sx += a_inv[0][0];
                sy += a_inv[1][0];
            }
        }
        Some((a11, a12, a22))
    }

    /// The warped-patch template against the one of before 2026-12-14 on the bench's data
    /// (`klt_100_warped_rot25deg`: a EuRoC V1_01 frame at 376 x 240 and the same frame
    /// rotated by 25 deg about its centre, 100 FAST features, seeds predicted by the rotation
    /// 1 px off): both track to within a small fraction of a pixel of each other and of the
    /// true rotation.
    #[test]
    fn warped_patch_template_tracks_like_the_gradient_warp() {
        let dir = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../shared/data/kimera_vio_euroc/MicroEurocDataset_V1_01/mav0/cam0/data"
        );
        let i0 = crate::pyramid::pyr_down(
            &GrayImage::load(format!("{dir}/1403715275212143104.png")).unwrap(),
        );
        let angle = 25f64.to_radians();
        let (cx, cy) = (
            (i0.width() as f32 - 1.0) / 2.0,
            (i0.height() as f32 - 1.0) / 2.0,
        );
        let i1 = i0.rotated_about(angle, cx as f64, cy as f64);
        let (c, s) = (angle.cos() as f32, angle.sin() as f32);
        let corners = crate::fast::detect(&i0, 18, true);
        let bp = crate::fast::BucketParams::default();
        let pts = crate::fast::select_bucketed(&corners, i0.width(), i0.height(), &[], &bp);
        let (mut seeds, mut truth) = (vec![], vec![]);
        for p in &pts {
            let (dx, dy) = (p.x as f32 - cx, p.y as f32 - cy);
            let q = [cx + c * dx - s * dy, cy + s * dx + c * dy];
            truth.push(q);
            seeds.push(Seed {
                prev: [p.x as f32, p.y as f32],
                predicted: [q[0] + 0.8, q[1] - 0.6],
                affine: [[c, -s], [s, c]],
            });
        }
        let (p0, p1) = (
            KltPyramid::new(&i0, 1, 24, true),
            KltPyramid::new(&i1, 1, 24, true),
        );
        let params = WarpedParams::default();
        let new = track_warped_impl(&p0, &p1, &seeds, &params, true, template_warped);
        let old = track_warped_impl(&p0, &p1, &seeds, &params, true, template_gradient_warp);
        let med = |mut v: Vec<f32>| {
            v.sort_by(f32::total_cmp);
            v[v.len() / 2]
        };
        let dist =
            |a: [f32; 2], b: [f32; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        let both: Vec<usize> = (0..seeds.len())
            .filter(|&i| new[i].ok && old[i].ok)
            .collect();
        let change = med(both.iter().map(|&i| dist(new[i].pos, old[i].pos)).collect());
        let err_new = med(both.iter().map(|&i| dist(new[i].pos, truth[i])).collect());
        let err_old = med(both.iter().map(|&i| dist(old[i].pos, truth[i])).collect());
        let ok = |r: &[LkResult]| r.iter().filter(|r| r.ok).count();
        eprintln!(
            "rot25deg: tracked new {} / old {} of {}; median |new - old| {change:.4} px; \
             median error vs the rotation: new {err_new:.4} px, old {err_old:.4} px",
            ok(&new),
            ok(&old),
            seeds.len()
        );
        assert!(both.len() >= 80 && ok(&new) + 2 >= ok(&old));
        assert!(change < 0.05, "median change {change}");
        assert!(err_new < err_old + 0.02, "{err_new} vs {err_old}");
    }

    #[test]
    fn avx2_tracking_equals_scalar_tracking() {
        let i0 = texture(200, 160, (0.0, 0.0), 0.0);
        let i1 = texture(200, 160, (1.5, -0.7), 0.3);
        // Without derivatives, the identity seeds take the warped patch's identity path.
        let p0s = [
            KltPyramid::new(&i0, 1, 24, true),
            KltPyramid::new(&i0, 1, 24, false),
            KltPyramid::new_warped(&i0, 1, 24),
        ];
        let p1 = KltPyramid::new(&i1, 1, 24, true);
        let seeds = random_seeds(300, 200.0, 160.0, 11);
        for params in [
            WarpedParams::default(),
            WarpedParams {
                windows: vec![12, 8],
                max_iters: 8,
                ..WarpedParams::default()
            },
            WarpedParams {
                windows: vec![13, 9],
                ..WarpedParams::default()
            },
        ] {
            for p0 in &p0s {
                let a = track_warped_with(p0, &p1, &seeds, &params, true);
                let b = track_warped_with(p0, &p1, &seeds, &params, false);
                assert!(a.iter().filter(|r| r.ok).count() > 100);
                assert_eq!(a, b);
            }
        }
    }

    #[test]
    fn final_error_off_keeps_positions_and_status() {
        let i0 = texture(200, 160, (0.0, 0.0), 0.0);
        let i1 = texture(200, 160, (1.5, -0.7), 0.3);
        let p0 = KltPyramid::new_warped(&i0, 1, 24);
        let p1 = KltPyramid::new(&i1, 1, 24, false);
        let seeds = random_seeds(300, 200.0, 160.0, 13);
        let on = track_warped(&p0, &p1, &seeds, &WarpedParams::default());
        let params = WarpedParams {
            final_error: false,
            ..WarpedParams::default()
        };
        let off = track_warped(&p0, &p1, &seeds, &params);
        assert!(on.iter().filter(|r| r.ok && r.err > 0.0).count() > 100);
        for (a, b) in on.iter().zip(&off) {
            assert_eq!((a.pos, a.ok, 0.0), (b.pos, b.ok, b.err));
        }
    }

    #[test]
    fn coarse_epsilon_only_loosens_the_coarse_levels() {
        let i0 = texture(200, 160, (0.0, 0.0), 0.0);
        let i1 = texture(200, 160, (1.5, -0.7), 0.3);
        let p0 = KltPyramid::new_warped(&i0, 1, 24);
        let p1 = KltPyramid::new(&i1, 1, 24, false);
        let seeds = random_seeds(300, 200.0, 160.0, 14);
        let run = |c: Option<f64>| {
            let params = WarpedParams {
                coarse_epsilon: c,
                ..WarpedParams::default()
            };
            track_warped(&p0, &p1, &seeds, &params)
        };
        let (none, same, loose) = (run(None), run(Some(0.01)), run(Some(0.05)));
        assert_eq!(none, same);
        assert_ne!(none, loose);
        let mut d: Vec<f32> = none
            .iter()
            .zip(&loose)
            .filter(|(a, b)| a.ok && b.ok)
            .map(|(a, b)| (a.pos[0] - b.pos[0]).hypot(a.pos[1] - b.pos[1]))
            .collect();
        assert!(d.len() > 100);
        d.sort_by(f32::total_cmp);
        assert!(d[d.len() / 2] < 0.01, "median change {}", d[d.len() / 2]);
    }

    #[test]
    fn avx2_opencv_tracker_equals_scalar() {
        let i0 = texture(200, 160, (0.0, 0.0), 0.0);
        let i1 = texture(200, 160, (2.3, -1.1), 0.05);
        let p0 = KltPyramid::new(&i0, 2, 31, true);
        let p1 = KltPyramid::new(&i1, 2, 31, true);
        let pts: Vec<[f32; 2]> = random_seeds(300, 200.0, 160.0, 12)
            .iter()
            .map(|s| s.prev)
            .collect();
        // 16 + 8 columns, 16, 8 + 5 scalar, 3 scalar, 31 = 16 + 8 + 7.
        for window in [24, 16, 13, 3, 31] {
            let params = LkParams {
                window,
                max_level: 2,
                ..LkParams::default()
            };
            let a = track_with(&p0, &p1, &pts, None, &params, true);
            let b = track_with(&p0, &p1, &pts, None, &params, false);
            assert!(a.iter().filter(|r| r.ok).count() > 100, "window {window}");
            assert_eq!(a, b, "window {window}");
        }
    }
}
