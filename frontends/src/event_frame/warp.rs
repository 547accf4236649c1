//! The fast per-event warp of the event frames: per-block homography, `f32` projection and
//! bilinear footprint, in a scalar reference form (this module) and an AVX2 + FMA form
//! ([`super::avx2`]) that gives the same bits.
//!
//! # Math
//!
//! An event's bearing is `r = (rx, ry, 1)` (tabulated per pixel, `pi^-1` divided by its `z`), its
//! point on the plane at depth `Z` is `X = Z r`, and its point at `t_ref` is
//! `X' = R(t) X + v (t - t_ref) = Z H(t) r` with the homography
//!
//! ```text
//! H(t) = R(t) + (v / Z) (t - t_ref) e3^T ,   R(t) = Exp(omega (t - t_ref)).
//! ```
//!
//! `Z` drops out of the projection, so only `H(t) r` is formed. Within a block of events around
//! its middle time `t_b` (`t = t_b + d`), `H` is taken to first order in `d`:
//!
//! ```text
//! H(t_b + d) ~ H0 + d H1,  H0 = R_b + (v / Z) (t_b - t_ref) e3^T,  H1 = R_b [omega]x + (v / Z) e3^T
//! ```
//!
//! with `R_b = Exp(omega (t_b - t_ref))` exact (`f64`) per block. The translation part is exact
//! (linear in `t`); the rotation part drops `R_b (Exp(omega d) - I - d [omega]x)`, whose norm is
//! at most `theta^2 / 2` for `theta = |omega d|` (the series' remaining terms). Blocks are cut so
//! that `theta <=` [`BLOCK_HALF_ANGLE`] `= 2e-3` rad: the dropped rotation is at most `2e-6` rad.
//! A small rotation moves a pinhole image point by at most `f (1 + |m|^2)` px per rad (`m` the
//! normalised point), an equidistant one by at most `f theta / sin theta` (`theta` the incidence
//! angle): for the reference radtan camera (`f = 241`, `|m|^2 <= 1.8` in the corners) at most
//! `1.4e-3` px, for the fisheye (`f = 180`, `theta <= 69` deg) at most `5e-4` px.
//! `d` is the integer nanosecond offset (exact in `f32`: blocks span less than `2^24` ns) and
//! `H1` is per nanosecond.
//!
//! Per event (`f32`, every `a * b + c` a fused multiply-add):
//!
//! ```text
//! (x, y, z) = H0 r + d (H1 r)
//! front     = z > 0  and  z^2 > 1e-12 (x^2 + y^2 + z^2)        (the models' "in front" test)
//! m         = (x, y) / z  (0 when not in front),  s = |m|^2
//! radtan:     u = fx (m_x (1 + k1 s + k2 s^2) + 2 p1 m_x m_y + p2 (s + 2 m_x^2)) + cx  (and v),
//!             valid when s <= s_max of the model
//! fisheye:    u = fx g(s) m_x + cx,  g(s) = theta_d(atan sqrt s) / sqrt s tabulated in s
//!             (linear interpolation, `RADIAL_TABLE` intervals up to the image corners; beyond:
//!             the exact `f64` factor, NaN past the model's largest angle)
//! inside    = 0 <= u < w - 1  and  0 <= v < h - 1                (NaN fails)
//! ```
//!
//! The bilinear footprint of a valid event at `(u, v)` with polarity `p = +-1` is the pixel
//! index `i = floor(v) w + floor(u)` and the weights, with `a = u - floor u`, `b = v - floor v`,
//! `(pb - pb b, pa - pa b, pb b, pa b)` for `pa = p a`, `pb = p - pa` onto pixels
//! `(i, i + 1, i + w, i + w + 1)`; an invalid event gets index 0 and zero weights.
//!
//! # Exactness of the two builds
//!
//! The scalar code spells every fused multiply-add as [`f32::mul_add`] (correctly rounded, as
//! the `vfmadd` instructions), the division, `floor`, `min`/`max` (NaN: the second operand,
//! as `vminps`) and conversions are the same IEEE operations, so both builds give identical
//! bits (test `warp_kernels_agree`).

use ftq_core::camera::AnyCamera;
use ftq_core::so3;
use nalgebra::{Matrix3, Vector3};

/// Events per block.
pub(super) const BLOCK: usize = 512;
/// Largest rotation (rad) between an event and its block's middle time.
pub(super) const BLOCK_HALF_ANGLE: f64 = 2e-3;
/// Longest block (ns): offsets from the middle stay below `2^23` ns, exact in `f32`.
pub(super) const MAX_BLOCK_SPAN_NS: i64 = 1 << 24;
/// Intervals of the equidistant radial table.
pub(super) const RADIAL_TABLE: usize = 2048;

/// Per-block constants of the warp (row-major `3 x 3` matrices).
#[derive(Debug, Clone, Copy)]
pub(super) struct BlockParams {
    /// `H0` (see the module docs).
    pub h0: [f32; 9],
    /// `H1` per nanosecond.
    pub h1: [f32; 9],
}

impl BlockParams {
    /// The homography terms of a block with middle time `t_b - t_ref = tb_s` seconds, for the
    /// angular rate `omega` and `v / Z` (`vz`).
    pub fn new(omega: &Vector3<f64>, vz: &Vector3<f64>, tb_s: f64) -> Self {
        let rb = so3::exp(&(omega * tb_s));
        let e3t = Vector3::z().transpose();
        let h0 = rb + vz * tb_s * e3t;
        let h1 = (rb * so3::hat(omega) + vz * e3t) * 1e-9;
        let f =
            |q: &Matrix3<f64>| -> [f32; 9] { std::array::from_fn(|i| q[(i / 3, i % 3)] as f32) };
        BlockParams {
            h0: f(&h0),
            h1: f(&h1),
        }
    }
}

/// Fixed (per builder) constants of the warp: image bounds and the lens.
#[derive(Debug, Clone)]
pub(super) struct Lens {
    /// Image width (pixels) for the footprint index.
    pub width: u32,
    /// Largest footprint index, `(h - 2) w + w - 2` (the footprint's last pixel is the image's).
    pub max_idx: u32,
    /// `w - 1`, `h - 1`: the bilinear-voting region is `[0, w-1) x [0, h-1)`.
    pub wl: f32,
    pub hl: f32,
    pub proj: Projector,
}

impl Lens {
    pub fn new(cam: &AnyCamera, width: usize, height: usize) -> Self {
        Lens {
            width: width as u32,
            max_idx: (height.saturating_sub(2) * width + width.saturating_sub(2)) as u32,
            wl: width.saturating_sub(1) as f32,
            hl: height.saturating_sub(1) as f32,
            proj: Projector::new(cam),
        }
    }
}

/// Fast `f32` projection of the normalised coordinates (see the module docs).
#[derive(Debug, Clone)]
pub(super) enum Projector {
    Radtan {
        /// `fx, fy, cx, cy, k1, k2, 2 p1, 2 p2, p1, p2`.
        k: [f32; 10],
        r2_max: f32,
    },
    Equidistant {
        /// `fx, fy, cx, cy`.
        k: [f32; 4],
        /// Table range in `s = |m|^2` and its inverse step.
        s_tab: f32,
        inv_ds: f32,
        /// `g(s_j)`, `j = 0 ..= RADIAL_TABLE`.
        table: Box<[f32; RADIAL_TABLE + 1]>,
        theta_max: f64,
        poly: [f64; 4],
    },
}

impl Projector {
    fn new(cam: &AnyCamera) -> Self {
        match cam {
            AnyCamera::PinholeRadtan(c) => Projector::Radtan {
                k: [
                    c.fx,
                    c.fy,
                    c.cx,
                    c.cy,
                    c.k1,
                    c.k2,
                    2.0 * c.p1,
                    2.0 * c.p2,
                    c.p1,
                    c.p2,
                ]
                .map(|v| v as f32),
                r2_max: c.max_radius2().min(f32::MAX as f64) as f32,
            },
            AnyCamera::Equidistant(c) => {
                // Largest distorted radius inside the image (the corners, one pixel out).
                let (w, h) = (c.width as f64, c.height as f64);
                let rho = [(-1.0, -1.0), (w, -1.0), (-1.0, h), (w, h)]
                    .iter()
                    .map(|&(u, v)| ((u - c.cx) / c.fx).hypot((v - c.cy) / c.fy))
                    .fold(0.0f64, f64::max);
                // theta_d is increasing below max_theta: bisect theta_d(theta) = rho.
                let (mut lo, mut hi) = (0.0f64, c.max_theta());
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if c.theta_d(mid).0 < rho {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                let theta = hi.min(85f64.to_radians());
                let s_tab = theta.tan().powi(2);
                let ds = s_tab / RADIAL_TABLE as f64;
                let table = Box::new(std::array::from_fn(|i| {
                    let r = (ds * i as f64).sqrt();
                    if r < 1e-12 {
                        1.0
                    } else {
                        (c.theta_d(r.atan()).0 / r) as f32
                    }
                }));
                Projector::Equidistant {
                    k: [c.fx, c.fy, c.cx, c.cy].map(|v| v as f32),
                    s_tab: s_tab as f32,
                    inv_ds: (1.0 / ds) as f32,
                    table,
                    theta_max: c.max_theta(),
                    poly: c.k,
                }
            }
        }
    }
}

/// The exact equidistant factor `g(s)` in `f64` for `s` beyond the table (NaN where the model
/// rejects the angle); shared by both builds.
#[inline(never)]
pub(super) fn fisheye_factor_exact(r2: f32, theta_max: f64, poly: &[f64; 4]) -> f32 {
    let r = (r2 as f64).sqrt();
    let th = r.atan();
    if th < theta_max {
        let t2 = th * th;
        let pl = 1.0 + t2 * (poly[0] + t2 * (poly[1] + t2 * (poly[2] + t2 * poly[3])));
        (th * pl / r) as f32
    } else {
        f32::NAN
    }
}

/// Structure-of-arrays scratch of one block of events.
#[derive(Debug, Clone)]
pub(super) struct Block {
    /// Events in the block (`<= BLOCK`); lanes past it hold stale finite values.
    pub n: usize,
    /// Bearing `(x/z, y/z)` of the event pixel (NaN where unprojection fails).
    pub ray: [[f32; 2]; BLOCK],
    /// Time from the block's middle (ns).
    pub dt: [i32; BLOCK],
    /// Polarity `+-1`.
    pub pol: [f32; BLOCK],
    /// Footprint: first pixel and weights of pixels `(i, i + 1)`, `(i + w, i + w + 1)`.
    pub idx: [u32; BLOCK],
    pub w01: [[f32; 2]; BLOCK],
    pub w23: [[f32; 2]; BLOCK],
}

impl Block {
    pub fn new() -> Box<Self> {
        Box::new(Block {
            n: 0,
            ray: [[0.0; 2]; BLOCK],
            dt: [0; BLOCK],
            pol: [0.0; BLOCK],
            idx: [0; BLOCK],
            w01: [[0.0; 2]; BLOCK],
            w23: [[0.0; 2]; BLOCK],
        })
    }
}

/// Warped pixel of lane `k` of `blk`: `(u, v, valid)`.
#[inline(always)]
pub(super) fn warp_lane(lens: &Lens, bp: &BlockParams, blk: &Block, k: usize) -> (f32, f32, bool) {
    let [rx, ry] = blk.ray[k];
    let d = blk.dt[k] as f32;
    let (h0, h1) = (&bp.h0, &bp.h1);
    let row = |h: &[f32; 9], i: usize| h[i].mul_add(rx, h[i + 1].mul_add(ry, h[i + 2]));
    let x = d.mul_add(row(h1, 0), row(h0, 0));
    let y = d.mul_add(row(h1, 3), row(h0, 3));
    let z = d.mul_add(row(h1, 6), row(h0, 6));
    let s = x.mul_add(x, y.mul_add(y, z * z));
    let front = (z > 0.0) & (z * z > 1e-12 * s);
    let iz = 1.0 / z;
    let (mx, my) = if front { (x * iz, y * iz) } else { (0.0, 0.0) };
    let r2 = mx.mul_add(mx, my * my);
    let (u, v, ok) = match &lens.proj {
        Projector::Radtan { k, r2_max } => {
            let [fx, fy, cx, cy, k1, k2, p1x2, p2x2, p1, p2] = *k;
            let dd = r2.mul_add(k2.mul_add(r2, k1), 1.0);
            let mxy = mx * my;
            let xd = mx.mul_add(dd, p1x2.mul_add(mxy, p2 * (mx + mx).mul_add(mx, r2)));
            let yd = my.mul_add(dd, p2x2.mul_add(mxy, p1 * (my + my).mul_add(my, r2)));
            (
                fx.mul_add(xd, cx),
                fy.mul_add(yd, cy),
                front & (r2 <= *r2_max),
            )
        }
        Projector::Equidistant {
            k,
            s_tab,
            inv_ds,
            table,
            theta_max,
            poly,
        } => {
            let [fx, fy, cx, cy] = *k;
            let uu = (r2 * inv_ds).min((RADIAL_TABLE - 1) as f32).max(0.0);
            let jf = uu.floor();
            let j = jf as usize;
            let t = uu - jf;
            let mut g = t.mul_add(table[j + 1] - table[j], table[j]);
            if front & (r2 >= *s_tab) {
                g = fisheye_factor_exact(r2, *theta_max, poly);
            }
            (fx.mul_add(g * mx, cx), fy.mul_add(g * my, cy), front)
        }
    };
    let inside = (u >= 0.0) & (v >= 0.0) & (u < lens.wl) & (v < lens.hl);
    (u, v, ok & inside)
}

/// Bilinear footprint of lane `k` from its warped pixel (see the module docs).
#[inline(always)]
pub(super) fn footprint_lane(lens: &Lens, blk: &mut Block, k: usize, u: f32, v: f32, ok: bool) {
    let (x, y) = if ok { (u, v) } else { (0.0, 0.0) };
    let (fx, fy) = (x.floor(), y.floor());
    let (a, b) = (x - fx, y - fy);
    blk.idx[k] = ((fy as u32) * lens.width + fx as u32).min(lens.max_idx);
    let p = if ok { blk.pol[k] } else { 0.0 };
    let pa = p * a;
    let pb = p - pa;
    blk.w01[k] = [(-pb).mul_add(b, pb), (-pa).mul_add(b, pa)];
    blk.w23[k] = [pb * b, pa * b];
}

/// Scalar reference: the footprints of the block's events.
pub(super) fn footprints_scalar(lens: &Lens, bp: &BlockParams, blk: &mut Block) {
    for k in 0..blk.n {
        let (u, v, ok) = warp_lane(lens, bp, blk, k);
        footprint_lane(lens, blk, k, u, v, ok);
    }
}

/// Scalar reference: add the block's footprints to the votes (row-major, `lens.width` wide).
pub(super) fn scatter_scalar(lens: &Lens, blk: &Block, votes: &mut [f32]) {
    let w = lens.width as usize;
    for k in 0..blk.n {
        let i = blk.idx[k] as usize;
        votes[i] += blk.w01[k][0];
        votes[i + 1] += blk.w01[k][1];
        votes[i + w] += blk.w23[k][0];
        votes[i + w + 1] += blk.w23[k][1];
    }
}
