//! Pixel loops eight pixels at a time: the ray / ground intersection, the trilinear texture read
//! and (for the event camera) the log intensity and the photoreceptor's low-pass factors of eight
//! neighbouring pixels at one camera pose, repeated over a list of poses.
//!
//! The math is exactly that of [`crate::render::ground_hit`], [`crate::world::LodSampler`],
//! [`crate::fastmath::ln`] and the event camera's low-pass factors, written lane by lane with the
//! same f32 operations in the same order (no fused multiply-add), so every lane gives the value
//! the one-pixel code gives, bit for bit. Each kernel is compiled twice: for the baseline target
//! and, behind a run-time `is_x86_feature_detected!("avx2")`, with AVX2 enabled, where the
//! compiler turns the eight-lane loops into 256-bit vector code. Both builds give identical
//! results (tested), so the output of the cameras does not depend on the machine.
//!
//! Per lane, the pixel's level of detail is fixed for the whole batch (the cameras choose it
//! per pixel from one pose of the packet or exposure), so the two mip levels of its trilinear
//! filter, their scales and their offsets in the texture's single buffer are set up once
//! ([`Batch::set`]); the reads of a lane then only compute texel addresses inside those levels.
//! For a full run of eight pixels, [`blur_sum_lods`] and [`log_samples_lods`] do that set-up in
//! AVX2 registers (the level constants looked up from 16-entry tables by in-register permutes),
//! with the same values as `Batch::set`; [`log_samples_run`] also computes the run's levels of
//! detail there (the event camera's per-packet set-up in one kernel).
//! Addresses wrap with the power-of-two masks of the level, so they are always inside it.
//!
//! The event camera's AVX2 pose loop reads two poses per iteration, the two reads interleaved
//! stage by stage (`reflect2!`): one read is a long dependency chain (intersection, division,
//! texel addresses, scalar loads, blend), and two independent chains side by side let the core
//! overlap them. Where every lane of a sample is at the largest photoreceptor cut-off, its
//! low-pass factors are the interval's and are not stored ([`LogSample::all_fast`]).

use crate::fastmath;
use crate::render::RayPose;
use crate::world::Texture;

/// Pixels per batch.
pub const LANES: usize = 8;

/// Whether the AVX2 builds run: the CPU has AVX2 and the environment variable
/// `FTQ_SIM_SCALAR` is not set (it forces the baseline builds, to check that both agree).
#[inline]
pub fn use_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *ON.get_or_init(|| {
            std::arch::is_x86_feature_detected!("avx2")
                && std::env::var_os("FTQ_SIM_SCALAR").is_none()
        })
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// The texture in the form the batched reads use.
#[derive(Debug, Clone)]
pub struct TexView<'a> {
    data: &'a [f32],
    /// Per level: texels per metre, row stride, x mask, y mask, offset.
    levels: Vec<(f32, i32, i32, i32, i32)>,
    mean: f32,
    /// Level-0 texel size (m) as `Texture::lod` uses it.
    texel: f32,
    /// The coarsest level (the level of detail of rays that miss the ground).
    pub sky: f32,
    /// The level constants as tables of 16 entries (scale, width, x mask, y mask, offset), for
    /// the AVX2 batch set-up of [`blur_sum_lods`]; `None` for textures of more than 16 levels.
    tables: Option<LevelTables>,
}

/// Per-level constants, one array per constant, padded to 16 levels.
#[derive(Debug, Clone, Copy)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
struct LevelTables {
    s: [f32; 16],
    w: [i32; 16],
    wm: [i32; 16],
    hm: [i32; 16],
    off: [i32; 16],
}

impl<'a> TexView<'a> {
    /// The view of `tex`.
    pub fn new(tex: &'a Texture) -> Self {
        let (data, dims) = tex.raw_levels();
        let levels = dims
            .iter()
            .enumerate()
            .map(|(l, &(w, h, off))| {
                (
                    // Same expression as `LodSampler` (identical rounding).
                    1.0 / (1u32 << l) as f32 / tex.texel_m() as f32,
                    w as i32,
                    w as i32 - 1,
                    h as i32 - 1,
                    off as i32,
                )
            })
            .collect::<Vec<(f32, i32, i32, i32, i32)>>();
        let tables = (levels.len() <= 16).then(|| {
            let mut t = LevelTables {
                s: [0.0; 16],
                w: [0; 16],
                wm: [0; 16],
                hm: [0; 16],
                off: [0; 16],
            };
            for (l, &(s, w, wm, hm, off)) in levels.iter().enumerate() {
                (t.s[l], t.w[l], t.wm[l], t.hm[l], t.off[l]) = (s, w, wm, hm, off);
            }
            t
        });
        TexView {
            data,
            tables,
            levels,
            mean: tex.mean() as f32,
            texel: tex.texel_m() as f32,
            sky: (dims.len() - 1) as f32,
        }
    }
}

impl<'a> TexView<'a> {
    /// All levels' texels (one buffer), for the frame camera's blurred-tile kernel
    /// ([`crate::blur`]).
    pub(crate) fn texels(&self) -> &'a [f32] {
        self.data
    }

    /// Level `l`'s constants: texels per metre, row stride, x mask, y mask, offset.
    pub(crate) fn level(&self, l: usize) -> (f32, i32, i32, i32, i32) {
        self.levels[l.min(self.levels.len() - 1)]
    }

    /// Mean reflectance (what rays that miss the ground see).
    pub(crate) fn mean(&self) -> f32 {
        self.mean
    }
}

/// Eight pixels: bearings and the two mip levels of each one's trilinear filter.
#[derive(Debug, Clone, Copy, Default)]
pub struct Batch {
    bx: [f32; LANES],
    by: [f32; LANES],
    bz: [f32; LANES],
    s0: [f32; LANES],
    w0: [i32; LANES],
    wm0: [i32; LANES],
    hm0: [i32; LANES],
    off0: [i32; LANES],
    s1: [f32; LANES],
    w1: [i32; LANES],
    wm1: [i32; LANES],
    hm1: [i32; LANES],
    off1: [i32; LANES],
    f: [f32; LANES],
    coarse: [bool; LANES],
}

impl Batch {
    #[inline(always)]
    /// Lane `i`: bearing `b` (camera axes; `[0, 0, 0]` for a pixel that cannot be unprojected)
    /// read at level of detail `lod`. Unset lanes read nothing useful (they see the sky).
    pub fn set(&mut self, tex: &TexView, i: usize, b: &[f32; 3], lod: f32) {
        // The level choice of `Texture::sampler`.
        let n = tex.levels.len();
        let l0 = fastmath::floor_i(lod).max(0);
        let f = lod - l0 as f32;
        let l0 = (l0 as usize).min(n - 1);
        let coarse = !(f <= 1e-3 || l0 + 1 >= n);
        let l1 = (l0 + 1).min(n - 1);
        let (a, c) = (tex.levels[l0], tex.levels[l1]);
        self.bx[i] = b[0];
        self.by[i] = b[1];
        self.bz[i] = b[2];
        (
            self.s0[i],
            self.w0[i],
            self.wm0[i],
            self.hm0[i],
            self.off0[i],
        ) = a;
        (
            self.s1[i],
            self.w1[i],
            self.wm1[i],
            self.hm1[i],
            self.off1[i],
        ) = c;
        self.f[i] = f;
        self.coarse[i] = coarse;
    }
}

impl Batch {
    /// Lane `i` as [`Batch::set`], but read from the one mip level nearest to `lod` (bilinear,
    /// no blend of two levels: half the texel reads; see the event camera's docs for what it
    /// changes).
    #[inline(always)]
    pub fn set_nearest(&mut self, tex: &TexView, i: usize, b: &[f32; 3], lod: f32) {
        let l = fastmath::floor_i(lod + 0.5).max(0) as f32;
        self.set(tex, i, b, l);
    }
}

/// Level of detail of `Texture::lod` for a footprint (m), with the view's constants.
#[inline(always)]
fn lod_of(tex: &TexView, footprint_m: f32) -> f32 {
    (fastmath::ln((footprint_m / tex.texel).max(1.0)) * std::f32::consts::LOG2_E).min(tex.sky)
}

#[inline(always)]
fn lods_generic(tex: &TexView, b: &[[f32; 3]], angle: &[f32], pose: &RayPose) -> [f32; LANES] {
    let mut out = [tex.sky; LANES];
    for (o, (b, a)) in out.iter_mut().zip(b.iter().zip(angle)) {
        if let Some((_, _, t, cos)) = crate::render::ground_hit(b, pose) {
            *o = lod_of(tex, t * a / cos.sqrt());
        }
    }
    out
}

/// Level of detail of up to eight pixels (bearings `b`, angular sizes `angle`) at `pose`: the
/// cameras' footprint rule `Texture::lod(t alpha / sqrt(cos i))` of [`crate::render`], the
/// coarsest level for rays that miss the ground (and for lanes past `b.len()`).
pub fn lods(tex: &TexView, b: &[[f32; 3]], angle: &[f32], pose: &RayPose) -> [f32; LANES] {
    debug_assert!(b.len() <= LANES && angle.len() >= b.len());
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        // SAFETY: the CPU has AVX2.
        return unsafe { avx2::lods(tex, b, angle, pose) };
    }
    lods_generic(tex, b, angle, pose)
}

/// Bilinear read of one level (the math of `LevelRef::bilinear`).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn bilinear(data: &[f32], s: f32, w: i32, wm: i32, hm: i32, off: i32, x: f32, y: f32) -> f32 {
    let x = x * s - 0.5;
    let y = y * s - 0.5;
    let (xi, yi) = (fastmath::floor_i(x), fastmath::floor_i(y));
    let (fx, fy) = (x - xi as f32, y - yi as f32);
    let (xa, xb) = (xi & wm, xi.wrapping_add(1) & wm);
    let (ya, yb) = ((yi & hm) * w, (yi.wrapping_add(1) & hm) * w);
    let at = |k: i32| {
        let k = (off + k) as usize;
        debug_assert!(k < data.len());
        // SAFETY: `off` is a level's offset and `k - off = (y & hm) w + (x & wm)` is inside that
        // level (w = wm + 1 and h = hm + 1 are its dimensions), so `k < data.len()`.
        unsafe { *data.get_unchecked(k) }
    };
    let (a, b, c, e) = (at(ya + xa), at(ya + xb), at(yb + xa), at(yb + xb));
    let top = a + (b - a) * fx;
    let bot = c + (e - c) * fx;
    top + (bot - top) * fy
}

/// Reflectance of the eight lanes at `pose` (the math of `ground_hit` + `LodSampler::sample`;
/// rays that miss the ground see the mean).
#[inline(always)]
fn reflect(tex: &TexView, bt: &Batch, pose: &RayPose, out: &mut [f32; LANES]) {
    let (r, p) = (&pose.r, &pose.p);
    let above = p[2] <= 0.0;
    let d = tex.data;
    for i in 0..LANES {
        let (b0, b1, b2) = (bt.bx[i], bt.by[i], bt.bz[i]);
        let dz = r[6] * b0 + r[7] * b1 + r[8] * b2;
        let dx = r[0] * b0 + r[1] * b1 + r[2] * b2;
        let dy = r[3] * b0 + r[4] * b1 + r[5] * b2;
        let t = -p[2] / dz;
        let (hx, hy) = (p[0] + t * dx, p[1] + t * dy);
        let a = bilinear(
            d, bt.s0[i], bt.w0[i], bt.wm0[i], bt.hm0[i], bt.off0[i], hx, hy,
        );
        let v = if bt.coarse[i] {
            let c = bilinear(
                d, bt.s1[i], bt.w1[i], bt.wm1[i], bt.hm1[i], bt.off1[i], hx, hy,
            );
            a + (c - a) * bt.f[i]
        } else {
            a
        };
        out[i] = if dz >= -1e-4 || above { tex.mean } else { v };
    }
}

#[inline(always)]
fn blur_generic(tex: &TexView, bt: &Batch, poses: &[RayPose]) -> [f32; LANES] {
    let mut acc = [0f32; LANES];
    let mut v = [0f32; LANES];
    for p in poses {
        reflect(tex, bt, p, &mut v);
        for i in 0..LANES {
            acc[i] += v[i];
        }
    }
    acc
}

/// Sum over `poses` of the reflectance each lane sees (in pose order, as a one-pixel loop
/// `acc += sample` would add them).
pub fn blur_sum(tex: &TexView, bt: &Batch, poses: &[RayPose]) -> [f32; LANES] {
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        // SAFETY: the CPU has AVX2.
        return unsafe { avx2::blur(tex, bt, poses) };
    }
    blur_generic(tex, bt, poses)
}

/// [`blur_sum`] of the eight lanes that [`Batch::set`] would set from bearings `b` (all eight)
/// and levels of detail `lod`, with the batch set up in AVX2 registers (the same level choice,
/// the same constants, so the same sums bit for bit; tested).
pub fn blur_sum_lods(
    tex: &TexView,
    b: &[[f32; 3]; LANES],
    lod: &[f32; LANES],
    poses: &[RayPose],
) -> [f32; LANES] {
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        if let Some(t) = &tex.tables {
            // SAFETY: the CPU has AVX2.
            return unsafe { avx2::blur_lods(tex, t, b, lod, poses) };
        }
    }
    let mut bt = Batch::default();
    for l in 0..LANES {
        bt.set(tex, l, &b[l], lod[l]);
    }
    blur_sum(tex, &bt, poses)
}

/// One sample interval of the event camera: pose, length and the low-pass factors at the
/// largest cut-off.
#[derive(Debug, Clone, Copy)]
pub struct LogStep<'p> {
    pub pose: &'p RayPose,
    pub dt: f32,
    pub e_max: f32,
    pub g_max: f32,
}

/// Photoreceptor constants of [`log_samples`].
#[derive(Debug, Clone, Copy)]
pub struct Photoreceptor {
    /// Scene illuminance (lux) and dark current (lux).
    pub env: f32,
    pub dark: f32,
    /// Cut-off per lux (Hz / lux) and its maximum (Hz).
    pub k_bw: f32,
    pub f_max: f32,
    /// The texture holds log intensities `ln(rho E + I_dark)` already (a log-domain texture,
    /// [`crate::world::Texture::log_intensity`]): its bilinear read is `x` itself, no `ln` per
    /// sample, and `I = e^x` is evaluated only where the cut-off is below its maximum. Otherwise
    /// the texture holds reflectance and `x = ln(rho E + I_dark)` of the read.
    pub log_texels: bool,
}

impl Photoreceptor {
    /// The log intensity from which the cut-off `k_bw e^x` is at its maximum: `ln(f_max / k_bw)`.
    #[inline]
    pub fn x_fast(&self) -> f32 {
        (self.f_max / self.k_bw).ln()
    }
}

/// Per sample and lane: log intensity `x = ln I` and the low-pass factors `(E, G)` of the
/// interval ending at the sample. Where every lane is at the largest cut-off (`all_fast`, the
/// common case in bright light) the factors are the interval's `(e_max, g_max)` and `e`, `g`
/// are not written (read them through [`LogSample::eg`]).
#[derive(Debug, Clone, Copy, Default)]
pub struct LogSample {
    pub x: [f32; LANES],
    /// Only meaningful when `!all_fast` (stale otherwise: the buffer is reused across runs).
    pub(crate) e: [f32; LANES],
    pub(crate) g: [f32; LANES],
    pub all_fast: bool,
}

impl LogSample {
    /// Lane `l`'s `(E, G)`, given the interval's factors at the largest cut-off.
    #[inline(always)]
    pub fn eg(&self, l: usize, e_max: f32, g_max: f32) -> (f32, f32) {
        if self.all_fast {
            (e_max, g_max)
        } else {
            (self.e[l], self.g[l])
        }
    }
}

/// `(E, G) = (e^-a, (1 - e^-a) / a)` (the event camera's low-pass step factors).
#[inline(always)]
pub fn lowpass_factors(a: f32) -> (f32, f32) {
    let e = fastmath::exp(-a);
    let g = if a > 1e-4 {
        (1.0 - e) / a
    } else {
        1.0 - 0.5 * a
    };
    (e, g)
}

#[inline(always)]
fn log_generic(
    tex: &TexView,
    bt: &Batch,
    pr: &Photoreceptor,
    steps: &[LogStep],
    out: &mut [LogSample],
) {
    let two_pi = std::f32::consts::TAU;
    let x_fast = pr.x_fast();
    let mut refl = [0f32; LANES];
    let mut inten = [0f32; LANES];
    for (st, o) in steps.iter().zip(out.iter_mut()) {
        reflect(tex, bt, st.pose, &mut refl);
        let mut fast = [false; LANES];
        for i in 0..LANES {
            if pr.log_texels {
                o.x[i] = refl[i];
                fast[i] = refl[i] >= x_fast;
            } else {
                inten[i] = refl[i] * pr.env + pr.dark;
                o.x[i] = fastmath::ln(inten[i]);
                fast[i] = pr.k_bw * inten[i] >= pr.f_max;
            }
        }
        o.all_fast = !fast.contains(&false);
        if !o.all_fast {
            for i in 0..LANES {
                let inten = if pr.log_texels {
                    fastmath::exp(o.x[i])
                } else {
                    inten[i]
                };
                let fc = pr.k_bw * inten;
                let (e, g) = lowpass_factors(two_pi * fc * st.dt);
                let fast = fast[i];
                o.e[i] = if fast { st.e_max } else { e };
                o.g[i] = if fast { st.g_max } else { g };
            }
        }
    }
}

/// The event pixel's input over `steps` for the eight lanes: `out[k]` gets the photocurrent,
/// its log and the low-pass factors of step `k` (`out` at least as long as `steps`).
pub fn log_samples(
    tex: &TexView,
    bt: &Batch,
    pr: &Photoreceptor,
    steps: &[LogStep],
    out: &mut [LogSample],
) {
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        // SAFETY: the CPU has AVX2.
        return unsafe { avx2::log(tex, bt, pr, steps, out) };
    }
    log_generic(tex, bt, pr, steps, out)
}

/// [`log_samples`] of the eight lanes that [`Batch::set`] (or, with `nearest`,
/// [`Batch::set_nearest`]) would set from bearings `b` (all eight) and levels of detail `lod`,
/// with the batch set up in AVX2 registers (the same inputs bit for bit; tested).
pub fn log_samples_lods(
    tex: &TexView,
    b: &[[f32; 3]; LANES],
    lod: &[f32; LANES],
    nearest: bool,
    pr: &Photoreceptor,
    steps: &[LogStep],
    out: &mut [LogSample],
) {
    // `set_nearest`'s rounding to a whole level.
    let lod = if nearest {
        lod.map(|l| fastmath::floor_i(l + 0.5).max(0) as f32)
    } else {
        *lod
    };
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        if let Some(t) = &tex.tables {
            // SAFETY: the CPU has AVX2.
            return unsafe { avx2::log_lods(tex, t, b, &lod, pr, steps, out) };
        }
    }
    let mut bt = Batch::default();
    for l in 0..LANES {
        bt.set(tex, l, &b[l], lod[l]);
    }
    log_samples(tex, &bt, pr, steps, out)
}

/// Bearings and pixel angles of a full run of eight pixels, both as given and lane-major (the
/// event camera sets them once per camera).
#[derive(Debug, Clone, Copy, Default)]
pub struct RunGeom {
    pub b: [[f32; 3]; LANES],
    pub angle: [f32; LANES],
    pub bx: [f32; LANES],
    pub by: [f32; LANES],
    pub bz: [f32; LANES],
}

impl RunGeom {
    /// The run of bearings `b` and angles `angle`.
    pub fn new(b: &[[f32; 3]; LANES], angle: &[f32; LANES]) -> Self {
        RunGeom {
            b: *b,
            angle: *angle,
            bx: b.map(|v| v[0]),
            by: b.map(|v| v[1]),
            bz: b.map(|v| v[2]),
        }
    }
}

/// [`lods`] of a full run at `pose_lod`, then [`log_samples_lods`] (the same bits), in one
/// AVX2 function when the CPU has it: the levels, the nearest-level rounding and the batch set-up
/// stay in registers, and with `nearest` the second level's constants are not looked up (a
/// whole level never blends).
#[allow(clippy::too_many_arguments)]
pub fn log_samples_run(
    tex: &TexView,
    run: &RunGeom,
    pose_lod: &RayPose,
    nearest: bool,
    pr: &Photoreceptor,
    steps: &[LogStep],
    out: &mut [LogSample],
) {
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        if let Some(t) = &tex.tables {
            // SAFETY: the CPU has AVX2.
            return unsafe { avx2::log_run(tex, t, run, pose_lod, nearest, pr, steps, out) };
        }
    }
    let lod = lods(tex, &run.b, &run.angle, pose_lod);
    log_samples_lods(tex, &run.b, &lod, nearest, pr, steps, out)
}

/// `dst[i] = fastmath::ln(src[i] a + b)` (the same bits; eight at a time with AVX2): the
/// log-domain texture's texels.
pub fn ln_affine(src: &[f32], a: f32, b: f32, dst: &mut [f32]) {
    assert_eq!(src.len(), dst.len());
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if use_avx2() {
        // SAFETY: the CPU has AVX2.
        done = unsafe { avx2::ln_affine(src, a, b, dst) };
    }
    for (d, &s) in dst[done..].iter_mut().zip(&src[done..]) {
        *d = fastmath::ln(s * a + b);
    }
}

/// The same kernels in AVX2 intrinsics, operation for operation, and the lane load / store
/// helpers the other AVX2 kernels of the crate (`event_pixel`) share.
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2 {
    use super::*;
    use std::arch::x86_64::*;

    /// `fastmath::floor_i` for |x| < 2^31 (other lanes give some in-range garbage that the
    /// callers mask: sky rays).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn floor_i(x: __m256) -> __m256i {
        let i = _mm256_cvttps_epi32(x);
        let lt = _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(x, _mm256_cvtepi32_ps(i)));
        // `lt` is -1 where x < i: i - 1.
        _mm256_add_epi32(i, lt)
    }

    /// Eight f32 lanes from an array.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) fn ld(a: &[f32; LANES]) -> __m256 {
        // SAFETY: eight f32.
        unsafe { _mm256_loadu_ps(a.as_ptr()) }
    }

    /// Eight i32 lanes from an array.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) fn ldi(a: &[i32; LANES]) -> __m256i {
        // SAFETY: eight i32.
        unsafe { _mm256_loadu_si256(a.as_ptr() as *const __m256i) }
    }

    /// Eight f32 lanes into an array.
    #[inline]
    #[target_feature(enable = "avx2")]
    pub(crate) fn st(a: &mut [f32; LANES], v: __m256) {
        // SAFETY: eight f32.
        unsafe { _mm256_storeu_ps(a.as_mut_ptr(), v) }
    }

    /// Per-lane level constants of a batch.
    #[derive(Clone, Copy)]
    struct Level {
        s: __m256,
        w: __m256i,
        wm: __m256i,
        hm: __m256i,
        off: __m256i,
    }

    /// `data[idx]` per lane. Eight scalar loads: on the Zen 1 cores this was tuned on, the
    /// hardware gather instruction is slower than loads.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn gather(data: &[f32], idx: __m256i) -> __m256 {
        let mut k = [0i32; LANES];
        // SAFETY: eight i32.
        unsafe { _mm256_storeu_si256(k.as_mut_ptr() as *mut __m256i, idx) };
        // SAFETY: every index is `off + (y & hm) w + (x & wm)`, inside its level (see
        // `bilinear` above), so inside `data`.
        // (Indices are non-negative: `as u32` zero-extends for free, `as usize` from i32 would
        // sign-extend with one more instruction per lane.)
        let g = |i: usize| unsafe { *data.get_unchecked(k[i] as u32 as usize) };
        _mm256_set_ps(g(7), g(6), g(5), g(4), g(3), g(2), g(1), g(0))
    }

    /// `(data[idx], data[idx + 1])` per lane, one 64-bit load per lane; every `idx + 1` must be
    /// inside `data` (callers check that no lane is at its level's last column).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn pairs(data: &[f32], idx: __m256i) -> (__m256, __m256) {
        let mut k = [0i32; LANES];
        // SAFETY: eight i32.
        unsafe { _mm256_storeu_si256(k.as_mut_ptr() as *mut __m256i, idx) };
        // SAFETY: `k[i]` is a texel inside its level that is not at the end of its row (callers'
        // check), so `k[i] + 1` is the next texel of the same row, inside `data`.
        let q = |i: usize| unsafe {
            debug_assert!((k[i] as u32 as usize) + 1 < data.len());
            // `as u32`: see `gather`.
            // A volatile read keeps the index a scalar load from the stored vector: otherwise
            // it becomes a vector extract per lane, and the vector units are the busier ones
            // here (measured: `log_lanes`' share of the samples -6 %).
            let ki = std::ptr::read_volatile(&k[i]);
            std::ptr::read_unaligned(data.as_ptr().add(ki as u32 as usize) as *const i64)
        };
        // Lanes (0, 1, 4, 5) and (2, 3, 6, 7), so that one shuffle per output restores the order.
        let lo = _mm256_castsi256_ps(_mm256_set_epi64x(q(5), q(4), q(1), q(0)));
        let hi = _mm256_castsi256_ps(_mm256_set_epi64x(q(7), q(6), q(3), q(2)));
        (
            _mm256_shuffle_ps::<0b10_00_10_00>(lo, hi),
            _mm256_shuffle_ps::<0b11_01_11_01>(lo, hi),
        )
    }

    /// Bilinear read of one level (a macro so that it is always inlined into the AVX2
    /// functions: `#[inline(always)]` cannot be combined with `#[target_feature]`).
    macro_rules! bilinear {
        ($data:expr, $lv:expr, $x:expr, $y:expr) => {{
            let (data, lv, x, y): (&[f32], &Level, __m256, __m256) = ($data, $lv, $x, $y);
            let half = _mm256_set1_ps(0.5);
            let x = _mm256_sub_ps(_mm256_mul_ps(x, lv.s), half);
            let y = _mm256_sub_ps(_mm256_mul_ps(y, lv.s), half);
            let (xi, yi) = (floor_i(x), floor_i(y));
            let fx = _mm256_sub_ps(x, _mm256_cvtepi32_ps(xi));
            let fy = _mm256_sub_ps(y, _mm256_cvtepi32_ps(yi));
            let one = _mm256_set1_epi32(1);
            let xa = _mm256_and_si256(xi, lv.wm);
            let xb = _mm256_and_si256(_mm256_add_epi32(xi, one), lv.wm);
            let ya = _mm256_add_epi32(
                _mm256_mullo_epi32(_mm256_and_si256(yi, lv.hm), lv.w),
                lv.off,
            );
            let yb = _mm256_add_epi32(
                _mm256_mullo_epi32(_mm256_and_si256(_mm256_add_epi32(yi, one), lv.hm), lv.w),
                lv.off,
            );
            let at_edge = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(xa, lv.wm)));
            let (a, b, c, e) = if at_edge == 0 {
                // No lane at its level's last column: each row's two texels are adjacent.
                let (a, b) = pairs(data, _mm256_add_epi32(ya, xa));
                let (c, e) = pairs(data, _mm256_add_epi32(yb, xa));
                (a, b, c, e)
            } else {
                (
                    gather(data, _mm256_add_epi32(ya, xa)),
                    gather(data, _mm256_add_epi32(ya, xb)),
                    gather(data, _mm256_add_epi32(yb, xa)),
                    gather(data, _mm256_add_epi32(yb, xb)),
                )
            };
            let top = _mm256_add_ps(a, _mm256_mul_ps(_mm256_sub_ps(b, a), fx));
            let bot = _mm256_add_ps(c, _mm256_mul_ps(_mm256_sub_ps(e, c), fx));
            _mm256_add_ps(top, _mm256_mul_ps(_mm256_sub_ps(bot, top), fy))
        }};
    }

    /// The batch in registers.
    struct Lanes {
        bx: __m256,
        by: __m256,
        bz: __m256,
        l0: Level,
        l1: Level,
        f: __m256,
        coarse: __m256,
        /// Some lane blends two levels (otherwise the second level is not read).
        any_coarse: bool,
    }

    #[inline]
    #[target_feature(enable = "avx2")]
    fn lanes(bt: &Batch) -> Lanes {
        let mut c = [0f32; LANES];
        for i in 0..LANES {
            c[i] = if bt.coarse[i] {
                f32::from_bits(!0)
            } else {
                0.0
            };
        }
        Lanes {
            bx: ld(&bt.bx),
            by: ld(&bt.by),
            bz: ld(&bt.bz),
            l0: Level {
                s: ld(&bt.s0),
                w: ldi(&bt.w0),
                wm: ldi(&bt.wm0),
                hm: ldi(&bt.hm0),
                off: ldi(&bt.off0),
            },
            l1: Level {
                s: ld(&bt.s1),
                w: ldi(&bt.w1),
                wm: ldi(&bt.wm1),
                hm: ldi(&bt.hm1),
                off: ldi(&bt.off1),
            },
            f: ld(&bt.f),
            coarse: ld(&c),
            any_coarse: bt.coarse.iter().any(|&c| c),
        }
    }

    /// The lanes' ground hits `(hx, hy)` and ray `z` components at one pose (the first half of
    /// `reflect!`).
    macro_rules! hit {
        ($ln:expr, $pose:expr) => {{
            let (ln, pose): (&Lanes, &RayPose) = ($ln, $pose);
            let (r, p) = (&pose.r, &pose.p);
            let row = |a: f32, b: f32, c: f32| {
                let m = _mm256_add_ps(
                    _mm256_mul_ps(_mm256_set1_ps(a), ln.bx),
                    _mm256_mul_ps(_mm256_set1_ps(b), ln.by),
                );
                _mm256_add_ps(m, _mm256_mul_ps(_mm256_set1_ps(c), ln.bz))
            };
            let dz = row(r[6], r[7], r[8]);
            let dx = row(r[0], r[1], r[2]);
            let dy = row(r[3], r[4], r[5]);
            let t = _mm256_div_ps(_mm256_set1_ps(-p[2]), dz);
            let hx = _mm256_add_ps(_mm256_set1_ps(p[0]), _mm256_mul_ps(t, dx));
            let hy = _mm256_add_ps(_mm256_set1_ps(p[1]), _mm256_mul_ps(t, dy));
            (hx, hy, dz)
        }};
    }

    /// Reflectance of the lanes at one pose (a macro, so that it is inlined into the pose
    /// loops with the lane constants kept in registers where they fit).
    macro_rules! reflect {
        ($tex:expr, $ln:expr, $pose:expr) => {{
            let (tex, ln, pose): (&TexView, &Lanes, &RayPose) = ($tex, $ln, $pose);
            let (hx, hy, dz) = hit!(ln, pose);
            let a = bilinear!(tex.data, &ln.l0, hx, hy);
            let v = if ln.any_coarse {
                let c = bilinear!(tex.data, &ln.l1, hx, hy);
                let tri = _mm256_add_ps(a, _mm256_mul_ps(_mm256_sub_ps(c, a), ln.f));
                _mm256_blendv_ps(a, tri, ln.coarse)
            } else {
                a
            };
            let miss = _mm256_cmp_ps::<_CMP_GE_OQ>(dz, _mm256_set1_ps(-1e-4));
            let v = _mm256_blendv_ps(v, _mm256_set1_ps(tex.mean), miss);
            if pose.p[2] <= 0.0 {
                _mm256_set1_ps(tex.mean)
            } else {
                v
            }
        }};
    }

    /// `bilinear!` for two points per lane, `(xa, ya)` and `(xb, yb)`, at one level, the two
    /// reads interleaved stage by stage (each stage's two halves are independent, so the core
    /// overlaps their latencies); each result bit-identical to `bilinear!`'s.
    macro_rules! bilinear2 {
        ($data:expr, $lv:expr, $xa:expr, $ya:expr, $xb:expr, $yb:expr) => {{
            let (data, lv): (&[f32], &Level) = ($data, $lv);
            let half = _mm256_set1_ps(0.5);
            let one = _mm256_set1_epi32(1);
            let coords = |x: __m256, y: __m256| {
                let x = _mm256_sub_ps(_mm256_mul_ps(x, lv.s), half);
                let y = _mm256_sub_ps(_mm256_mul_ps(y, lv.s), half);
                (x, y)
            };
            let (xa, ya) = coords($xa, $ya);
            let (xb, yb) = coords($xb, $yb);
            let (xia, yia, xib, yib) = (floor_i(xa), floor_i(ya), floor_i(xb), floor_i(yb));
            let fxa = _mm256_sub_ps(xa, _mm256_cvtepi32_ps(xia));
            let fya = _mm256_sub_ps(ya, _mm256_cvtepi32_ps(yia));
            let fxb = _mm256_sub_ps(xb, _mm256_cvtepi32_ps(xib));
            let fyb = _mm256_sub_ps(yb, _mm256_cvtepi32_ps(yib));
            let rows = |yi: __m256i| {
                (
                    _mm256_add_epi32(
                        _mm256_mullo_epi32(_mm256_and_si256(yi, lv.hm), lv.w),
                        lv.off,
                    ),
                    _mm256_add_epi32(
                        _mm256_mullo_epi32(
                            _mm256_and_si256(_mm256_add_epi32(yi, one), lv.hm),
                            lv.w,
                        ),
                        lv.off,
                    ),
                )
            };
            let (xaa, xab) = (
                _mm256_and_si256(xia, lv.wm),
                _mm256_and_si256(_mm256_add_epi32(xia, one), lv.wm),
            );
            let (xba, xbb) = (
                _mm256_and_si256(xib, lv.wm),
                _mm256_and_si256(_mm256_add_epi32(xib, one), lv.wm),
            );
            let (ya0, ya1) = rows(yia);
            let (yb0, yb1) = rows(yib);
            let at_edge = _mm256_movemask_ps(_mm256_castsi256_ps(_mm256_or_si256(
                _mm256_cmpeq_epi32(xaa, lv.wm),
                _mm256_cmpeq_epi32(xba, lv.wm),
            )));
            let (qa, qb) = if at_edge == 0 {
                // No lane of either point at its level's last column: row pairs.
                let (a0, b0) = pairs(data, _mm256_add_epi32(ya0, xaa));
                let (a1, b1) = pairs(data, _mm256_add_epi32(yb0, xba));
                let (c0, e0) = pairs(data, _mm256_add_epi32(ya1, xaa));
                let (c1, e1) = pairs(data, _mm256_add_epi32(yb1, xba));
                ((a0, b0, c0, e0), (a1, b1, c1, e1))
            } else {
                (
                    (
                        gather(data, _mm256_add_epi32(ya0, xaa)),
                        gather(data, _mm256_add_epi32(ya0, xab)),
                        gather(data, _mm256_add_epi32(ya1, xaa)),
                        gather(data, _mm256_add_epi32(ya1, xab)),
                    ),
                    (
                        gather(data, _mm256_add_epi32(yb0, xba)),
                        gather(data, _mm256_add_epi32(yb0, xbb)),
                        gather(data, _mm256_add_epi32(yb1, xba)),
                        gather(data, _mm256_add_epi32(yb1, xbb)),
                    ),
                )
            };
            let lerp = |(a, b, c, e): (__m256, __m256, __m256, __m256), fx: __m256, fy: __m256| {
                let top = _mm256_add_ps(a, _mm256_mul_ps(_mm256_sub_ps(b, a), fx));
                let bot = _mm256_add_ps(c, _mm256_mul_ps(_mm256_sub_ps(e, c), fx));
                _mm256_add_ps(top, _mm256_mul_ps(_mm256_sub_ps(bot, top), fy))
            };
            (lerp(qa, fxa, fya), lerp(qb, fxb, fyb))
        }};
    }

    /// `reflect!` at two poses, interleaved (see `bilinear2!`); each result bit-identical to
    /// `reflect!`'s.
    macro_rules! reflect2 {
        ($tex:expr, $ln:expr, $pa:expr, $pb:expr) => {{
            let (tex, ln, pa, pb): (&TexView, &Lanes, &RayPose, &RayPose) = ($tex, $ln, $pa, $pb);
            let (hxa, hya, dza) = hit!(ln, pa);
            let (hxb, hyb, dzb) = hit!(ln, pb);
            let (a, b) = bilinear2!(tex.data, &ln.l0, hxa, hya, hxb, hyb);
            let (va, vb) = if ln.any_coarse {
                let (ca, cb) = bilinear2!(tex.data, &ln.l1, hxa, hya, hxb, hyb);
                let tri = |a: __m256, c: __m256| {
                    _mm256_blendv_ps(
                        a,
                        _mm256_add_ps(a, _mm256_mul_ps(_mm256_sub_ps(c, a), ln.f)),
                        ln.coarse,
                    )
                };
                (tri(a, ca), tri(b, cb))
            } else {
                (a, b)
            };
            let mean = _mm256_set1_ps(tex.mean);
            let fin = |v: __m256, dz: __m256, p: &RayPose| {
                let miss = _mm256_cmp_ps::<_CMP_GE_OQ>(dz, _mm256_set1_ps(-1e-4));
                let v = _mm256_blendv_ps(v, mean, miss);
                if p.p[2] <= 0.0 { mean } else { v }
            };
            (fin(va, dza, pa), fin(vb, dzb, pb))
        }};
    }

    /// `fastmath::ln` and the rule of `lod_of`, lane by lane.
    #[target_feature(enable = "avx2")]
    pub fn lods(tex: &TexView, b: &[[f32; 3]], angle: &[f32], pose: &RayPose) -> [f32; LANES] {
        let (mut bx, mut by, mut bz) = ([0f32; LANES], [0f32; LANES], [0f32; LANES]);
        let mut al = [0f32; LANES];
        for (i, (b, a)) in b.iter().zip(angle).enumerate() {
            (bx[i], by[i], bz[i]) = (b[0], b[1], b[2]);
            al[i] = *a;
        }
        let mut out = [0f32; LANES];
        st(
            &mut out,
            lods_v(tex, (ld(&bx), ld(&by), ld(&bz)), ld(&al), pose),
        );
        out
    }

    /// [`lods`] of lanes in registers.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn lods_v(
        tex: &TexView,
        (bx, by, bz): (__m256, __m256, __m256),
        al: __m256,
        pose: &RayPose,
    ) -> __m256 {
        let (r, p) = (&pose.r, &pose.p);
        let dz = _mm256_add_ps(
            _mm256_add_ps(
                _mm256_mul_ps(_mm256_set1_ps(r[6]), bx),
                _mm256_mul_ps(_mm256_set1_ps(r[7]), by),
            ),
            _mm256_mul_ps(_mm256_set1_ps(r[8]), bz),
        );
        let t = _mm256_div_ps(_mm256_set1_ps(-p[2]), dz);
        let cos = _mm256_xor_ps(dz, _mm256_set1_ps(-0.0));
        let fp = _mm256_div_ps(_mm256_mul_ps(t, al), _mm256_sqrt_ps(cos));
        let q = _mm256_max_ps(
            _mm256_div_ps(fp, _mm256_set1_ps(tex.texel)),
            _mm256_set1_ps(1.0),
        );
        let l = _mm256_min_ps(
            _mm256_mul_ps(ln8(q), _mm256_set1_ps(std::f32::consts::LOG2_E)),
            _mm256_set1_ps(tex.sky),
        );
        let miss = _mm256_cmp_ps::<_CMP_GE_OQ>(dz, _mm256_set1_ps(-1e-4));
        let l = _mm256_blendv_ps(l, _mm256_set1_ps(tex.sky), miss);
        if p[2] > 0.0 {
            l
        } else {
            _mm256_set1_ps(tex.sky)
        }
    }

    /// AVX2 build of `blur_generic`.
    #[target_feature(enable = "avx2")]
    pub fn blur(tex: &TexView, bt: &Batch, poses: &[RayPose]) -> [f32; LANES] {
        sum_over_poses(tex, &lanes(bt), poses)
    }

    /// The reflectance of each lane summed over `poses` (the blur's sample loop).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn sum_over_poses(tex: &TexView, ln: &Lanes, poses: &[RayPose]) -> [f32; LANES] {
        let mut acc = _mm256_setzero_ps();
        for p in poses {
            acc = _mm256_add_ps(acc, reflect!(tex, ln, p));
        }
        let mut out = [0f32; LANES];
        st(&mut out, acc);
        out
    }

    /// `table[idx]` per lane for a 16-entry table (two in-register permutes and a blend).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn lookup16(table: &[f32; 16], idx: __m256i) -> __m256 {
        // SAFETY: 16 f32 (two loads of eight).
        let (lo, hi) = unsafe {
            (
                _mm256_loadu_ps(table.as_ptr()),
                _mm256_loadu_ps(table.as_ptr().add(8)),
            )
        };
        let upper = _mm256_castsi256_ps(_mm256_cmpgt_epi32(idx, _mm256_set1_epi32(7)));
        _mm256_blendv_ps(
            _mm256_permutevar8x32_ps(lo, idx),
            _mm256_permutevar8x32_ps(hi, idx),
            upper,
        )
    }

    /// [`lookup16`] of an i32 table.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn lookup16i(table: &[i32; 16], idx: __m256i) -> __m256i {
        // SAFETY: `[i32; 16]` and `[f32; 16]` have the same size and alignment; the lanes are
        // moved as bits.
        let t: &[f32; 16] = unsafe { &*(table as *const [i32; 16] as *const [f32; 16]) };
        _mm256_castps_si256(lookup16(t, idx))
    }

    /// The constants of the levels `l` (per lane).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn level_of(t: &LevelTables, l: __m256i) -> Level {
        Level {
            s: lookup16(&t.s, l),
            w: lookup16i(&t.w, l),
            wm: lookup16i(&t.wm, l),
            hm: lookup16i(&t.hm, l),
            off: lookup16i(&t.off, l),
        }
    }

    /// The lanes that `Batch::set` would set from `b` and `lod`, `set`'s level choice in
    /// registers.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn lanes_from_lods(
        tex: &TexView,
        t: &LevelTables,
        b: &[[f32; 3]; LANES],
        lod: &[f32; LANES],
    ) -> Lanes {
        let (mut bx, mut by, mut bz) = ([0f32; LANES], [0f32; LANES], [0f32; LANES]);
        for (i, b) in b.iter().enumerate() {
            (bx[i], by[i], bz[i]) = (b[0], b[1], b[2]);
        }
        lanes_from_lods_v(tex, t, (ld(&bx), ld(&by), ld(&bz)), ld(lod), false)
    }

    /// [`lanes_from_lods`] of lanes in registers. `whole`: every `lod` is a whole number (the
    /// nearest-level rule), so no lane blends and the second level is not looked up (`l1` is
    /// then `l0`; `reflect!` reads it only where a lane blends).
    #[inline]
    #[target_feature(enable = "avx2")]
    fn lanes_from_lods_v(
        tex: &TexView,
        t: &LevelTables,
        (bx, by, bz): (__m256, __m256, __m256),
        lod: __m256,
        whole: bool,
    ) -> Lanes {
        let n = _mm256_set1_epi32(tex.levels.len() as i32);
        let one = _mm256_set1_epi32(1);
        // l0 = max(floor(lod), 0); f = lod - l0; l0 = min(l0, n - 1) (the order of `set`).
        let l0 = _mm256_max_epi32(floor_i(lod), _mm256_setzero_si256());
        let f = _mm256_sub_ps(lod, _mm256_cvtepi32_ps(l0));
        let nm1 = _mm256_sub_epi32(n, one);
        let l0 = _mm256_min_epi32(l0, nm1);
        // coarse = !(f <= 1e-3 || l0 + 1 >= n)
        let flat = _mm256_cmp_ps::<_CMP_LE_OQ>(f, _mm256_set1_ps(1e-3));
        let top = _mm256_castsi256_ps(_mm256_cmpgt_epi32(_mm256_add_epi32(l0, one), nm1));
        let coarse = _mm256_xor_ps(
            _mm256_or_ps(flat, top),
            _mm256_castsi256_ps(_mm256_set1_epi32(-1)),
        );
        let l1 = _mm256_min_epi32(_mm256_add_epi32(l0, one), nm1);
        let any_coarse = _mm256_movemask_ps(coarse) != 0;
        debug_assert!(!(whole && any_coarse));
        let l0 = level_of(t, l0);
        let l1 = if whole && !any_coarse {
            l0
        } else {
            level_of(t, l1)
        };
        Lanes {
            bx,
            by,
            bz,
            l0,
            l1,
            f,
            coarse,
            any_coarse,
        }
    }

    /// AVX2 build of [`super::log_samples_run`].
    #[target_feature(enable = "avx2")]
    #[allow(clippy::too_many_arguments)]
    pub(super) fn log_run(
        tex: &TexView,
        t: &LevelTables,
        run: &RunGeom,
        pose_lod: &RayPose,
        nearest: bool,
        pr: &Photoreceptor,
        steps: &[LogStep],
        out: &mut [LogSample],
    ) {
        let b = (ld(&run.bx), ld(&run.by), ld(&run.bz));
        let lod = lods_v(tex, b, ld(&run.angle), pose_lod);
        // `set_nearest`'s rounding to a whole level: max(floor(lod + 0.5), 0).
        let lod = if nearest {
            _mm256_cvtepi32_ps(_mm256_max_epi32(
                floor_i(_mm256_add_ps(lod, _mm256_set1_ps(0.5))),
                _mm256_setzero_si256(),
            ))
        } else {
            lod
        };
        log_lanes(
            tex,
            &lanes_from_lods_v(tex, t, b, lod, nearest),
            pr,
            steps,
            out,
        )
    }

    /// AVX2 build of [`super::blur_sum_lods`]: the lanes set up in registers, then the pose
    /// loop of `blur`.
    #[target_feature(enable = "avx2")]
    pub(super) fn blur_lods(
        tex: &TexView,
        t: &LevelTables,
        b: &[[f32; 3]; LANES],
        lod: &[f32; LANES],
        poses: &[RayPose],
    ) -> [f32; LANES] {
        sum_over_poses(tex, &lanes_from_lods(tex, t, b, lod), poses)
    }

    /// `fastmath::ln`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn ln8(x: __m256) -> __m256 {
        let bits = _mm256_castps_si256(x);
        let e = _mm256_sub_epi32(
            _mm256_and_si256(_mm256_srli_epi32::<23>(bits), _mm256_set1_epi32(0xff)),
            _mm256_set1_epi32(127),
        );
        let m = _mm256_castsi256_ps(_mm256_or_si256(
            _mm256_and_si256(bits, _mm256_set1_epi32(0x007f_ffff)),
            _mm256_set1_epi32(0x3f80_0000),
        ));
        let big = _mm256_cmp_ps::<_CMP_GT_OQ>(m, _mm256_set1_ps(std::f32::consts::SQRT_2));
        let m = _mm256_blendv_ps(m, _mm256_mul_ps(m, _mm256_set1_ps(0.5)), big);
        // `big` is -1 where m was halved: e + 1.
        let e = _mm256_sub_epi32(e, _mm256_castps_si256(big));
        let one = _mm256_set1_ps(1.0);
        let t = _mm256_div_ps(_mm256_sub_ps(m, one), _mm256_add_ps(m, one));
        let t2 = _mm256_mul_ps(t, t);
        let c = |v: f32| _mm256_set1_ps(v);
        let q = _mm256_add_ps(c(2.0 / 5.0), _mm256_mul_ps(t2, c(2.0 / 7.0)));
        let q = _mm256_add_ps(c(2.0 / 3.0), _mm256_mul_ps(t2, q));
        let q = _mm256_add_ps(c(2.0), _mm256_mul_ps(t2, q));
        let p = _mm256_mul_ps(t, q);
        _mm256_add_ps(
            p,
            _mm256_mul_ps(_mm256_cvtepi32_ps(e), c(std::f32::consts::LN_2)),
        )
    }

    /// [`super::ln_affine`] of the leading multiple of eight; returns how many were done.
    #[target_feature(enable = "avx2")]
    pub(super) fn ln_affine(src: &[f32], a: f32, b: f32, dst: &mut [f32]) -> usize {
        let (va, vb) = (_mm256_set1_ps(a), _mm256_set1_ps(b));
        let n = src.len() / LANES * LANES;
        for (d, s) in dst[..n]
            .chunks_exact_mut(LANES)
            .zip(src[..n].chunks_exact(LANES))
        {
            let d: &mut [f32; LANES] = d.try_into().expect("eight");
            let s: &[f32; LANES] = s.try_into().expect("eight");
            st(d, ln8(_mm256_add_ps(_mm256_mul_ps(ld(s), va), vb)));
        }
        n
    }

    /// `fastmath::exp`.
    #[inline]
    #[target_feature(enable = "avx2")]
    fn exp8(x: __m256) -> __m256 {
        let c = |v: f32| _mm256_set1_ps(v);
        let y = _mm256_mul_ps(_mm256_min_ps(x, c(88.0)), c(std::f32::consts::LOG2_E));
        let n = floor_i(y);
        let f = _mm256_sub_ps(y, _mm256_cvtepi32_ps(n));
        let z = _mm256_mul_ps(f, c(std::f32::consts::LN_2));
        let mut p = _mm256_add_ps(c(1.0 / 720.0), _mm256_mul_ps(z, c(1.0 / 5040.0)));
        for k in [1.0 / 120.0, 1.0 / 24.0, 1.0 / 6.0, 0.5, 1.0, 1.0] {
            p = _mm256_add_ps(c(k), _mm256_mul_ps(z, p));
        }
        let s = _mm256_castsi256_ps(_mm256_slli_epi32::<23>(_mm256_add_epi32(
            n,
            _mm256_set1_epi32(127),
        )));
        let v = _mm256_mul_ps(p, s);
        let under = _mm256_cmp_ps::<_CMP_LT_OQ>(x, c(-87.0));
        _mm256_andnot_ps(under, v)
    }

    /// AVX2 build of `log_generic`.
    #[target_feature(enable = "avx2")]
    pub fn log(
        tex: &TexView,
        bt: &Batch,
        pr: &Photoreceptor,
        steps: &[LogStep],
        out: &mut [LogSample],
    ) {
        log_lanes(tex, &lanes(bt), pr, steps, out)
    }

    /// AVX2 build of [`super::log_samples_lods`].
    #[target_feature(enable = "avx2")]
    pub(super) fn log_lods(
        tex: &TexView,
        t: &LevelTables,
        b: &[[f32; 3]; LANES],
        lod: &[f32; LANES],
        pr: &Photoreceptor,
        steps: &[LogStep],
        out: &mut [LogSample],
    ) {
        log_lanes(tex, &lanes_from_lods(tex, t, b, lod), pr, steps, out)
    }

    /// The pose loop of `log` for lanes in registers.
    #[target_feature(enable = "avx2")]
    fn log_lanes(
        tex: &TexView,
        ln: &Lanes,
        pr: &Photoreceptor,
        steps: &[LogStep],
        out: &mut [LogSample],
    ) {
        let (env, dark) = (_mm256_set1_ps(pr.env), _mm256_set1_ps(pr.dark));
        let (k_bw, f_max) = (_mm256_set1_ps(pr.k_bw), _mm256_set1_ps(pr.f_max));
        let x_fast = _mm256_set1_ps(pr.x_fast());
        let one = _mm256_set1_ps(1.0);
        let post = |s: &LogStep, o: &mut LogSample, refl: __m256| {
            let (inten, fast) = if pr.log_texels {
                st(&mut o.x, refl);
                (refl, _mm256_cmp_ps::<_CMP_GE_OQ>(refl, x_fast))
            } else {
                let inten = _mm256_add_ps(_mm256_mul_ps(refl, env), dark);
                st(&mut o.x, ln8(inten));
                let fc = _mm256_mul_ps(k_bw, inten);
                (inten, _mm256_cmp_ps::<_CMP_GE_OQ>(fc, f_max))
            };
            let (e_max, g_max) = (_mm256_set1_ps(s.e_max), _mm256_set1_ps(s.g_max));
            o.all_fast = _mm256_movemask_ps(fast) == 0xff;
            if !o.all_fast {
                // Log texels: `inten` holds `x`, the photocurrent is `e^x`.
                let inten = if pr.log_texels { exp8(inten) } else { inten };
                let fc = _mm256_mul_ps(k_bw, inten);
                let a = _mm256_mul_ps(
                    _mm256_mul_ps(_mm256_set1_ps(std::f32::consts::TAU), fc),
                    _mm256_set1_ps(s.dt),
                );
                let e = exp8(_mm256_xor_ps(a, _mm256_set1_ps(-0.0)));
                let g_big = _mm256_div_ps(_mm256_sub_ps(one, e), a);
                let g_small = _mm256_sub_ps(one, _mm256_mul_ps(_mm256_set1_ps(0.5), a));
                let big = _mm256_cmp_ps::<_CMP_GT_OQ>(a, _mm256_set1_ps(1e-4));
                let g = _mm256_blendv_ps(g_small, g_big, big);
                st(&mut o.e, _mm256_blendv_ps(e, e_max, fast));
                st(&mut o.g, _mm256_blendv_ps(g, g_max, fast));
            }
        };
        // Two samples at a time (their reads interleaved, `reflect2!`), then each sample's
        // photoreceptor factors.
        let n = steps.len().min(out.len());
        let mut k = 0;
        while k < n {
            let (r0, r1) = if k + 1 < n {
                reflect2!(tex, ln, steps[k].pose, steps[k + 1].pose)
            } else {
                (reflect!(tex, ln, steps[k].pose), _mm256_setzero_ps())
            };
            for (j, refl) in [r0, r1].into_iter().enumerate().take(n - k) {
                let (s, o) = (&steps[k + j], &mut out[k + j]);
                post(s, o, refl);
            }
            k += 2;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::ground_hit;
    use ftq_core::rng::Rng;

    #[test]
    fn ln_affine_is_fastmath_ln() {
        let mut r = Rng::new(8);
        let src: Vec<f32> = (0..1003).map(|_| r.uniform() as f32).collect();
        let mut dst = vec![0f32; src.len()];
        ln_affine(&src, 80.0, 0.01, &mut dst);
        for (s, d) in src.iter().zip(&dst) {
            assert_eq!(d.to_bits(), fastmath::ln(s * 80.0 + 0.01).to_bits());
        }
    }

    /// A texture, poses and eight (bearing, level of detail) lanes.
    type Case = (Texture, Vec<RayPose>, Vec<([f32; 3], f32)>);

    fn setup() -> Case {
        let tex = Texture::procedural(5, 256, 0.01, 0.16).unwrap();
        let mut rng = Rng::new(3);
        let mut poses = Vec::new();
        for k in 0..40 {
            let q = nalgebra::UnitQuaternion::from_euler_angles(
                rng.gauss(0.0, 0.3) + std::f64::consts::PI,
                rng.gauss(0.0, 0.3),
                rng.uniform() * std::f64::consts::TAU,
            );
            let m = q.to_rotation_matrix().into_inner();
            let mut r = [0f32; 9];
            for i in 0..9 {
                r[i] = m[(i / 3, i % 3)] as f32;
            }
            // Some poses below the ground (every ray misses).
            let z = if k % 13 == 5 {
                -0.1
            } else {
                0.5 + 3.0 * rng.uniform()
            };
            poses.push(RayPose {
                r,
                p: [
                    (2.56 * rng.uniform()) as f32,
                    (2.56 * rng.uniform()) as f32,
                    z as f32,
                ],
            });
        }
        let lanes = (0..LANES)
            .map(|i| {
                let v = nalgebra::Vector3::new(
                    rng.gauss(0.0, 0.8),
                    rng.gauss(0.0, 0.8),
                    if i == 3 { -0.2 } else { 1.0 },
                )
                .normalize();
                let b = if i == 6 {
                    [0.0; 3]
                } else {
                    [v.x as f32, v.y as f32, v.z as f32]
                };
                // Integer, tiny-fraction and top levels included.
                let lod = [0.0, 0.37, 1.0005, 2.5, 7.9, 8.0, 3.2, 1.999][i];
                (b, lod)
            })
            .collect();
        (tex, poses, lanes)
    }

    /// The fused run kernel gives the bits of `lods` + `log_samples_lods` (both level rules,
    /// both photoreceptor inputs, poses with and without ground).
    #[test]
    fn run_kernel_matches_lods_then_log_samples() {
        let (tex, poses, lanes) = setup();
        for log_texels in [false, true] {
            let view = TexView::new(&tex);
            let pr = Photoreceptor {
                env: 3.0,
                dark: 0.01,
                k_bw: 300.0,
                f_max: 600.0,
                log_texels,
            };
            let steps: Vec<LogStep> = poses
                .iter()
                .enumerate()
                .map(|(k, p)| LogStep {
                    pose: p,
                    dt: 1e-4 * (1 + k % 3) as f32,
                    e_max: 0.1,
                    g_max: 0.4,
                })
                .collect();
            let b8: [[f32; 3]; LANES] = std::array::from_fn(|i| lanes[i].0);
            let al: [f32; LANES] = std::array::from_fn(|i| 0.002 * (1 + i) as f32);
            let run = RunGeom::new(&b8, &al);
            for (pose_lod, nearest) in [(&poses[0], true), (&poses[5], true), (&poses[7], false)] {
                let lod = lods(&view, &b8, &al, pose_lod);
                let mut want = vec![LogSample::default(); steps.len()];
                let mut got = want.clone();
                log_samples_lods(&view, &b8, &lod, nearest, &pr, &steps, &mut want);
                log_samples_run(&view, &run, pose_lod, nearest, &pr, &steps, &mut got);
                for ((w, g), st) in want.iter().zip(&got).zip(&steps) {
                    assert_eq!(w.x.map(f32::to_bits), g.x.map(f32::to_bits));
                    assert_eq!(w.all_fast, g.all_fast);
                    for i in 0..LANES {
                        let (a, b) = (w.eg(i, st.e_max, st.g_max), g.eg(i, st.e_max, st.g_max));
                        assert_eq!(
                            (a.0.to_bits(), a.1.to_bits()),
                            (b.0.to_bits(), b.1.to_bits())
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn lanes_match_the_one_pixel_code_bit_for_bit() {
        let (tex, poses, lanes) = setup();
        let view = TexView::new(&tex);
        let mut bt = Batch::default();
        for (i, (b, lod)) in lanes.iter().enumerate() {
            bt.set(&view, i, b, *lod);
        }
        let one = |i: usize, p: &RayPose| {
            let (b, lod) = &lanes[i];
            match ground_hit(b, p) {
                Some((x, y, _, _)) => tex.sampler(*lod).sample(x, y),
                None => tex.mean() as f32,
            }
        };
        // Levels of detail as the cameras compute them, at every pose.
        for p in &poses {
            let bs: Vec<[f32; 3]> = lanes.iter().map(|l| l.0).collect();
            let al: Vec<f32> = (0..LANES).map(|i| 0.002 * (1 + i) as f32).collect();
            let want: Vec<u32> = (0..LANES)
                .map(|i| match ground_hit(&bs[i], p) {
                    Some((_, _, t, cos)) => tex.lod(t * al[i] / cos.sqrt()),
                    None => (tex.num_levels() - 1) as f32,
                })
                .map(f32::to_bits)
                .collect();
            for got in [lods_generic(&view, &bs, &al, p), lods(&view, &bs, &al, p)] {
                assert_eq!(got.map(f32::to_bits).to_vec(), want);
            }
            let l5 = lods(&view, &bs[..5], &al[..5], p);
            assert_eq!(
                l5[..5].iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                want[..5]
            );
            assert!(l5[5..].iter().all(|&v| v == view.sky));
        }
        let sums = [
            blur_generic(&view, &bt, &poses),
            blur_sum(&view, &bt, &poses),
        ];
        for i in 0..LANES {
            let mut acc = 0f32;
            for p in &poses {
                acc += one(i, p);
            }
            assert_eq!(acc.to_bits(), sums[0][i].to_bits(), "lane {i}");
            assert_eq!(acc.to_bits(), sums[1][i].to_bits(), "lane {i} (dispatched)");
        }
        // The batch set up in registers: the same sums, also for levels past the top and below 0.
        let b8: [[f32; 3]; LANES] = std::array::from_fn(|i| lanes[i].0);
        for lod in [
            std::array::from_fn(|i| lanes[i].1),
            [8.5, 9.7, -0.3, 0.001, 0.0011, 7.0, 7.5, 100.0],
        ] {
            let mut bt = Batch::default();
            for i in 0..LANES {
                bt.set(&view, i, &b8[i], lod[i]);
            }
            let want = blur_generic(&view, &bt, &poses).map(f32::to_bits);
            assert_eq!(
                blur_sum_lods(&view, &b8, &lod, &poses).map(f32::to_bits),
                want
            );
        }
        // Event-camera input, bright and dark (the cut-off below its maximum), from reflectance
        // and from log texels (the same texels read as log intensities: all below the fast
        // cut-off's `ln 10` at 300 Hz / lux, so every lane takes `e^x`; at 2222 Hz / lux the
        // fast cut-off starts at `x = 0.3`, inside the texels' range).
        for (env, log_texels, k_bw) in [
            (500.0, false, 300.0),
            (0.5, false, 300.0),
            (1.0, true, 300.0),
            (1.0, true, 2222.0),
        ] {
            let pr = Photoreceptor {
                env,
                dark: 0.01,
                k_bw,
                f_max: 3000.0,
                log_texels,
            };
            let steps: Vec<LogStep> = poses
                .iter()
                .enumerate()
                .map(|(k, p)| {
                    let dt = 1e-4 * (1 + k % 3) as f32;
                    let (e_max, g_max) = lowpass_factors(std::f32::consts::TAU * 3000.0 * dt);
                    LogStep {
                        pose: p,
                        dt,
                        e_max,
                        g_max,
                    }
                })
                .collect();
            let mut a = vec![LogSample::default(); steps.len()];
            let mut b = a.clone();
            log_generic(&view, &bt, &pr, &steps, &mut a);
            log_samples(&view, &bt, &pr, &steps, &mut b);
            // The batch set up in registers, with both level rules.
            let b8: [[f32; 3]; LANES] = std::array::from_fn(|i| lanes[i].0);
            let lod8: [f32; LANES] = std::array::from_fn(|i| lanes[i].1);
            for nearest in [false, true] {
                let mut bn = Batch::default();
                for i in 0..LANES {
                    if nearest {
                        bn.set_nearest(&view, i, &b8[i], lod8[i]);
                    } else {
                        bn.set(&view, i, &b8[i], lod8[i]);
                    }
                }
                let mut want = vec![LogSample::default(); steps.len()];
                let mut got = want.clone();
                log_generic(&view, &bn, &pr, &steps, &mut want);
                log_samples_lods(&view, &b8, &lod8, nearest, &pr, &steps, &mut got);
                for ((w, g), st) in want.iter().zip(&got).zip(&steps) {
                    assert_eq!(w.all_fast, g.all_fast);
                    let eg = |o: &LogSample| {
                        std::array::from_fn::<_, LANES, _>(|i| {
                            let (e, g) = o.eg(i, st.e_max, st.g_max);
                            (e.to_bits(), g.to_bits())
                        })
                    };
                    assert_eq!(w.x.map(f32::to_bits), g.x.map(f32::to_bits), "{nearest}");
                    assert_eq!(eg(w), eg(g), "{nearest}");
                }
            }
            for (k, st) in steps.iter().enumerate() {
                for i in 0..LANES {
                    let (x, inten) = if log_texels {
                        let x = one(i, st.pose);
                        (x, fastmath::exp(x))
                    } else {
                        let inten = one(i, st.pose) * env + 0.01;
                        (fastmath::ln(inten), inten)
                    };
                    let fast = if log_texels {
                        x >= pr.x_fast()
                    } else {
                        k_bw * inten >= 3000.0
                    };
                    let fc = k_bw * inten;
                    let (e, g) = if fast {
                        (st.e_max, st.g_max)
                    } else {
                        lowpass_factors(std::f32::consts::TAU * fc * st.dt)
                    };
                    for o in [&a[k], &b[k]] {
                        assert_eq!(o.x[i].to_bits(), x.to_bits());
                        let (oe, og) = o.eg(i, st.e_max, st.g_max);
                        assert_eq!((oe.to_bits(), og.to_bits()), (e.to_bits(), g.to_bits()));
                    }
                }
            }
        }
    }
}
