//! The world: a Lambertian ground plane `z = 0` with a reflectance texture, lit by a uniform
//! scene illuminance `E_env` (lux).
//!
//! # Radiometry
//!
//! A Lambertian patch of reflectance `rho` under illuminance `E_env` has luminance
//! `L = rho E_env / pi` (cd/m^2). A lux meter at the camera looking down at a ground of uniform
//! reflectance `rho` that fills its hemisphere reads `E_cam = pi L = rho E_env`; we call
//! `rho(x) E_env` the *camera-side illuminance* of the ground point `x`, and the sensors' radiometric
//! constants are expressed per camera-side lux (see [`crate::frame_camera`], [`crate::event_camera`]).
//! Paper Table I lists environment lux (500/100/50/10/1) and camera-side lux (71.5/18/7.3/2.3/0.2):
//! their ratio is the ground's mean reflectance as seen by the meter, 0.14..0.23 (0.16 on average
//! over the three bright rows). The default texture has mean reflectance 0.16, so
//! `E_env = 500 lux` gives 80 camera-side lux.
//!
//! # Texture and anti-aliasing
//!
//! The texture is a periodic grid of linear reflectances (texel size `texel_m`, wrapping in x and
//! y so the vehicle can fly anywhere) with a full mip pyramid (2x2 box filter per level, the area
//! average a pixel integrates). [`Texture::sample`] does trilinear filtering at the level whose
//! texel matches the pixel's ground footprint, so texture detail finer than a pixel is averaged
//! rather than aliased into spurious corners or events.
//!
//! The procedural texture ([`Texture::procedural`]) is log-normal reflectance from multi-octave
//! periodic value noise with a `1/f` amplitude spectrum (natural-image statistics, octaves from
//! 2.5 m down to 2 cm) plus sharp-edged patches (tiles / prints at ~0.3 m scale): RMS log-contrast
//! about 0.5, reflectance clamped to 0.03..0.85. It is built from tables: each lattice's hash
//! values once, each grid column's lattice indices and smoothstep weight once (`GridNoise`), rows in
//! parallel, the exponentials of the mean fit in parallel with the sums in texel order; the texels
//! are the same bits as the pointwise definition (tested). Procedural textures are cached per spec
//! in the process ([`TextureSpec::build`]).

use crate::error::{SimError, invalid, positive};
use serde::{Deserialize, Serialize};
use std::sync::{Arc, Mutex};

/// A mip-mapped, periodic reflectance texture.
#[derive(Debug, Clone)]
pub struct Texture {
    /// Texel size of level 0 (m).
    texel_m: f64,
    /// Levels: (width, height, offset into `data`), level 0 first; every dimension is a power
    /// of two.
    levels: Vec<(usize, usize, usize)>,
    /// Texels of every level, row-major, level after level (one buffer, so that batched reads
    /// of different levels share one base address, see [`crate::batch`]); shared, so that a
    /// clone (and a texture from the build cache, [`TextureSpec::build`]) costs no copy.
    data: Arc<[f32]>,
    mean: f64,
}

/// How the ground texture is made.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TextureSpec {
    /// Procedural texture with its own seed, `size` texels square (power of two).
    Procedural {
        seed: u64,
        size: usize,
        texel_m: f64,
        mean_reflectance: f64,
    },
    /// A grayscale PNG (sRGB decoded to linear), scaled to `mean_reflectance`.
    Png {
        path: String,
        texel_m: f64,
        mean_reflectance: f64,
    },
}

impl Default for TextureSpec {
    fn default() -> Self {
        TextureSpec::Procedural {
            seed: 1,
            size: 2048,
            texel_m: 0.005,
            mean_reflectance: 0.16,
        }
    }
}

/// How many procedural textures [`TextureSpec::build`] keeps (the oldest is dropped first; the
/// default 2048^2 texture with its mip chain is 22 MB).
pub const TEXTURE_CACHE_LEN: usize = 4;

/// Procedural textures built in this process, oldest first.
static TEXTURE_CACHE: Mutex<Vec<(TextureSpec, Texture)>> = Mutex::new(Vec::new());

impl TextureSpec {
    /// Build the texture. Procedural textures are a pure function of their spec, so the last
    /// few built in this process are kept ([`TEXTURE_CACHE_LEN`]) and a simulator built with the
    /// same spec again (a sweep's next cell, a test's next flight) shares the texels instead of
    /// rebuilding them. A PNG is read from its file every time (the file may change).
    pub fn build(&self) -> Result<Texture, SimError> {
        match self {
            TextureSpec::Procedural {
                seed,
                size,
                texel_m,
                mean_reflectance,
            } => {
                let cache = TEXTURE_CACHE.lock().ok();
                if let Some(t) = cache
                    .as_ref()
                    .and_then(|c| c.iter().find(|(s, _)| s == self).map(|(_, t)| t.clone()))
                {
                    return Ok(t);
                }
                // Build outside the lock: other threads' simulators are not held up by it.
                drop(cache);
                let t = Texture::procedural(*seed, *size, *texel_m, *mean_reflectance)?;
                if let Ok(mut c) = TEXTURE_CACHE.lock() {
                    if !c.iter().any(|(s, _)| s == self) {
                        if c.len() >= TEXTURE_CACHE_LEN {
                            c.remove(0);
                        }
                        c.push((self.clone(), t.clone()));
                    }
                }
                Ok(t)
            }
            TextureSpec::Png {
                path,
                texel_m,
                mean_reflectance,
            } => Texture::from_png(path, *texel_m, *mean_reflectance),
        }
    }
}

/// Lattice value in [-1, 1): a SplitMix64-style finalizer of (seed, octave, x, y). This is a
/// deterministic hash (the texture is a function of its seed), not a random stream.
fn hash2(seed: u64, oct: u64, x: u64, y: u64) -> f64 {
    let mut z = seed
        .wrapping_add(oct.wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add(x.wrapping_mul(0xD1B5_4A32_D192_ED03))
        .wrapping_add(y.wrapping_mul(0x8CB9_2BA7_2F3D_8DD7));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 * (2.0 / (1u64 << 53) as f64) - 1.0
}

/// Periodic value noise on a lattice of `cells x cells` over the unit torus, C1 (smoothstep):
/// the definition that [`GridNoise`] tabulates (kept for its test).
#[cfg(test)]
fn value_noise(seed: u64, oct: u64, cells: usize, u: f64, v: f64) -> f64 {
    let x = u * cells as f64;
    let y = v * cells as f64;
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (s(fx), s(fy));
    let c = cells as i64;
    let w = |i: i64| (i.rem_euclid(c)) as u64;
    let (i0, j0) = (x0 as i64, y0 as i64);
    let a = hash2(seed, oct, w(i0), w(j0));
    let b = hash2(seed, oct, w(i0 + 1), w(j0));
    let cc = hash2(seed, oct, w(i0), w(j0 + 1));
    let d = hash2(seed, oct, w(i0 + 1), w(j0 + 1));
    let top = a + (b - a) * sx;
    let bot = cc + (d - cc) * sx;
    top + (bot - top) * sy
}

/// Periodic value noise (a `cells x cells` lattice of [`hash2`] values over the unit torus,
/// bilinear with smoothstep weights `s(t) = t^2 (3 - 2 t)`, so C1) evaluated at the texel centres
/// `u = (x + 0.5) / size` of a `size x size` grid. The lattice values are hashed once into a table
/// and each column's (and row's) two lattice indices and weight computed once; a row is then
/// evaluated cell by cell (the cell's lattice values read once), the same f64 operations in the
/// same order as the pointwise definition (bit-identical; tested).
struct GridNoise {
    cells: usize,
    /// `hash2(seed, oct, i, j)` at `[j * cells + i]`.
    table: Vec<f64>,
    /// Per grid index: lattice indices `i0`, `i0 + 1` (wrapped) and the smoothstep weight.
    axis: Vec<(usize, usize, f64)>,
    /// The smoothstep weights of `axis` alone, and the runs of grid indices that share one
    /// lattice cell: `(start, end, i0, i1)`.
    weights: Vec<f64>,
    runs: Vec<(usize, usize, usize, usize)>,
}

impl GridNoise {
    fn new(seed: u64, oct: u64, cells: usize, size: usize) -> Self {
        let mut table = Vec::with_capacity(cells * cells);
        for j in 0..cells as u64 {
            for i in 0..cells as u64 {
                table.push(hash2(seed, oct, i, j));
            }
        }
        let c = cells as i64;
        let axis = (0..size)
            .map(|k| {
                let u = (k as f64 + 0.5) / size as f64;
                let x = u * cells as f64;
                let x0 = x.floor();
                let f = x - x0;
                let sx = f * f * (3.0 - 2.0 * f);
                let i0 = x0 as i64;
                (
                    i0.rem_euclid(c) as usize,
                    (i0 + 1).rem_euclid(c) as usize,
                    sx,
                )
            })
            .collect::<Vec<_>>();
        let weights = axis.iter().map(|a| a.2).collect();
        let mut runs: Vec<(usize, usize, usize, usize)> = Vec::new();
        for (k, &(i0, i1, _)) in axis.iter().enumerate() {
            match runs.last_mut() {
                Some(r) if r.2 == i0 && r.1 == k => r.1 = k + 1,
                _ => runs.push((k, k + 1, i0, i1)),
            }
        }
        GridNoise {
            cells,
            table,
            axis,
            weights,
            runs,
        }
    }

    /// The noise along grid row `y`.
    fn row(&self, y: usize) -> GridRow<'_> {
        let (j0, j1, sy) = self.axis[y];
        let c = self.cells;
        GridRow {
            r0: &self.table[j0 * c..(j0 + 1) * c],
            r1: &self.table[j1 * c..(j1 + 1) * c],
            sy,
            grid: self,
        }
    }
}

/// One grid row of a [`GridNoise`]: its two lattice rows and weight.
struct GridRow<'a> {
    r0: &'a [f64],
    r1: &'a [f64],
    sy: f64,
    grid: &'a GridNoise,
}

impl GridRow<'_> {
    /// `f(&mut out[x], noise(x, y))` along the row, cell by cell: a cell's four lattice values
    /// and their differences `b - a`, `d - c` are read once, the loop over its texels is
    /// straight-line arithmetic (vectorized).
    #[inline(always)]
    fn apply(&self, out: &mut [f64], f: impl Fn(&mut f64, f64)) {
        let sy = self.sy;
        for &(s, e, i0, i1) in &self.grid.runs {
            let (a, c) = (self.r0[i0], self.r1[i0]);
            let (da, dc) = (self.r0[i1] - a, self.r1[i1] - c);
            for (o, &sx) in out[s..e].iter_mut().zip(&self.grid.weights[s..e]) {
                let top = a + da * sx;
                let bot = c + dc * sx;
                f(o, top + (bot - top) * sy);
            }
        }
    }
}

impl Texture {
    /// A texture from linear reflectances (row-major `width x height`, both powers of two).
    pub fn from_reflectance(
        width: usize,
        height: usize,
        data: Vec<f32>,
        texel_m: f64,
    ) -> Result<Self, SimError> {
        positive("texture.texel_m", texel_m)?;
        if !(width.is_power_of_two() && height.is_power_of_two()) || data.len() != width * height {
            return Err(invalid(
                "texture.size",
                format!(
                    "{width}x{height} with {} texels: dimensions must be powers of two",
                    data.len()
                ),
            ));
        }
        if data
            .iter()
            .any(|r| !(r.is_finite() && *r >= 0.0 && *r <= 1.0))
        {
            return Err(invalid(
                "texture.reflectance",
                "every texel must be in 0..=1",
            ));
        }
        let mean = data.iter().map(|&r| r as f64).sum::<f64>() / data.len() as f64;
        let mut pyramid = vec![(width, height, data)];
        loop {
            let (w, h, d) = pyramid.last().unwrap();
            if *w == 1 && *h == 1 {
                break;
            }
            let (nw, nh) = ((*w / 2).max(1), (*h / 2).max(1));
            let mut nd = vec![0f32; nw * nh];
            for y in 0..nh {
                for x in 0..nw {
                    // Powers of two: `& (n - 1)` is the wrap `% n`.
                    let (x0, y0) = ((2 * x) & (w - 1), (2 * y) & (h - 1));
                    let (x1, y1) = ((2 * x + 1) & (w - 1), (2 * y + 1) & (h - 1));
                    nd[y * nw + x] =
                        0.25 * (d[y0 * w + x0] + d[y0 * w + x1] + d[y1 * w + x0] + d[y1 * w + x1]);
                }
            }
            pyramid.push((nw, nh, nd));
        }
        let mut levels = Vec::with_capacity(pyramid.len());
        let mut all = Vec::with_capacity(pyramid.iter().map(|l| l.2.len()).sum());
        for (w, h, d) in pyramid {
            levels.push((w, h, all.len()));
            all.extend_from_slice(&d);
        }
        Ok(Texture {
            texel_m,
            levels,
            data: all.into(),
            mean,
        })
    }

    /// The procedural ground texture (module docs), `size x size` texels of `texel_m` metres.
    pub fn procedural(
        seed: u64,
        size: usize,
        texel_m: f64,
        mean_reflectance: f64,
    ) -> Result<Self, SimError> {
        if !(size.is_power_of_two() && (64..=8192).contains(&size)) {
            return Err(invalid(
                "texture.size",
                format!("must be a power of two in 64..=8192, got {size}"),
            ));
        }
        positive("texture.texel_m", texel_m)?;
        if !(mean_reflectance > 0.0 && mean_reflectance < 0.8) {
            return Err(invalid(
                "texture.mean_reflectance",
                format!("must be in (0, 0.8), got {mean_reflectance}"),
            ));
        }
        let extent = size as f64 * texel_m;
        // Octave lattices: cell sizes from ~2.5 m down to ~2 cm (at least 2 texels).
        let mut octaves = Vec::new();
        let mut cells = ((extent / 2.5).round() as usize).max(1);
        while extent / (cells as f64) >= (0.02f64).max(2.0 * texel_m) {
            octaves.push(cells);
            cells *= 2;
        }
        let patch_cells = ((extent / 0.3).round() as usize).max(1);
        // Every lattice (the 1/f octaves, then the two patch lattices) tabulated on the texel grid.
        let mut lattices: Vec<GridNoise> = octaves
            .iter()
            .enumerate()
            .map(|(k, &c)| GridNoise::new(seed, k as u64, c, size))
            .collect();
        lattices.push(GridNoise::new(seed, 1000, patch_cells, size));
        lattices.push(GridNoise::new(seed, 1001, 2 * patch_cells, size));
        let n_oct = octaves.len();
        // 1/f amplitude: each octave (twice the frequency) 0.72 of the previous one's amplitude
        // (a little more than 1/sqrt(2), so the energy per octave falls slowly: pink-ish).
        let mut amp = Vec::with_capacity(n_oct);
        let mut norm = 0.0;
        let mut a = 1.0;
        for _ in 0..n_oct {
            amp.push(a);
            norm += a * a;
            a *= 0.72;
        }
        let norm_sqrt = f64::sqrt(norm).max(1e-12);
        let mut data = vec![0f32; size * size];
        {
            use rayon::prelude::*;
            data.par_chunks_mut(size).enumerate().for_each(|(y, row)| {
                // The octaves summed in order (n = 0 + a_0 v_0 + a_1 v_1 + ...), the two patch
                // lattices m = v_1000 + 0.5 v_1001, a row at a time.
                let (mut n, mut m) = (vec![0f64; size], vec![0f64; size]);
                for (g, &a) in lattices[..n_oct].iter().zip(&amp) {
                    g.row(y).apply(&mut n, |o, v| *o += a * v);
                }
                lattices[n_oct].row(y).apply(&mut m, |o, v| *o = v);
                lattices[n_oct + 1]
                    .row(y)
                    .apply(&mut m, |o, v| *o += 0.5 * v);
                for ((out, &n), &m) in row.iter_mut().zip(&n).zip(&m) {
                    let n = n / norm_sqrt;
                    // Sharp-edged patches: a threshold of mid-scale noise, with an edge one
                    // texel wide (resolved by the mip pyramid).
                    let patch = (m * 40.0).tanh();
                    *out = (1.1 * n + 0.45 * patch) as f32;
                }
            });
        }
        // Log-normal reflectance with the requested mean (iterate the offset, clamp physical).
        let mut offset = mean_reflectance.ln();
        // Fixed-point iteration on a 1/7 subsample (the field is smooth at that scale), then
        // on every texel once (the clamp makes the mean a non-linear function of the offset).
        // The exponentials are taken in parallel; the sum runs in texel order.
        const BLOCK: usize = 1 << 18;
        let mut refl = vec![0f64; BLOCK];
        for stride in [7, 7, 7, 7, 7, 7, 1, 1] {
            use rayon::prelude::*;
            let n = data.len().div_ceil(stride);
            let (mut s, off) = (0.0, offset);
            for start in (0..n).step_by(BLOCK) {
                let len = BLOCK.min(n - start);
                refl[..len]
                    .par_chunks_mut(4096)
                    .enumerate()
                    .for_each(|(c, out)| {
                        let first = start + c * 4096;
                        for (i, r) in out.iter_mut().enumerate() {
                            *r = (off + data[(first + i) * stride] as f64)
                                .exp()
                                .clamp(0.03, 0.85);
                        }
                    });
                s = refl[..len].iter().fold(s, |s, &r| s + r);
            }
            offset += (mean_reflectance / (s / n as f64)).ln();
        }
        {
            use rayon::prelude::*;
            data.par_chunks_mut(4096).for_each(|c| {
                for l in c {
                    *l = ((offset + *l as f64).exp().clamp(0.03, 0.85)) as f32;
                }
            });
        }
        Self::from_reflectance(size, size, data, texel_m)
    }

    /// A texture from a grayscale PNG: sRGB values decoded to linear, scaled so that the mean is
    /// `mean_reflectance` (clamped to 1), resampled to power-of-two dimensions.
    pub fn from_png(path: &str, texel_m: f64, mean_reflectance: f64) -> Result<Self, SimError> {
        if !(mean_reflectance > 0.0 && mean_reflectance <= 1.0) {
            return Err(invalid(
                "texture.mean_reflectance",
                format!("must be in (0, 1], got {mean_reflectance}"),
            ));
        }
        let img = image::open(path).map_err(|e| SimError::Texture {
            path: path.to_string(),
            reason: e.to_string(),
        })?;
        let g = img.to_luma8();
        let (w, h) = (g.width() as usize, g.height() as usize);
        if w < 2 || h < 2 {
            return Err(SimError::Texture {
                path: path.to_string(),
                reason: format!("image is {w}x{h}, need at least 2x2"),
            });
        }
        let (nw, nh) = (w.next_power_of_two(), h.next_power_of_two());
        let g = image::imageops::resize(
            &g,
            nw as u32,
            nh as u32,
            image::imageops::FilterType::Triangle,
        );
        let srgb = |v: u8| {
            let c = v as f64 / 255.0;
            if c <= 0.04045 {
                c / 12.92
            } else {
                ((c + 0.055) / 1.055).powf(2.4)
            }
        };
        let lin: Vec<f64> = g.pixels().map(|p| srgb(p.0[0])).collect();
        let m = lin.iter().sum::<f64>() / lin.len() as f64;
        if m <= 0.0 {
            return Err(SimError::Texture {
                path: path.to_string(),
                reason: "image is black".into(),
            });
        }
        let s = mean_reflectance / m;
        let data = lin.iter().map(|&v| (v * s).min(1.0) as f32).collect();
        Self::from_reflectance(nw, nh, data, texel_m)
    }

    /// Texel size of level 0 (m).
    pub fn texel_m(&self) -> f64 {
        self.texel_m
    }

    /// Mean reflectance.
    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// Number of mip levels.
    pub fn num_levels(&self) -> usize {
        self.levels.len()
    }

    /// Size (width, height) of level 0 in texels.
    pub fn size(&self) -> (usize, usize) {
        (self.levels[0].0, self.levels[0].1)
    }

    /// Level `l`: width, height and texels.
    #[inline]
    fn level(&self, l: usize) -> (usize, usize, &[f32]) {
        let (w, h, off) = self.levels[l];
        (w, h, &self.data[off..off + w * h])
    }

    /// Every level's texels in one buffer and `(width, height, offset)` of each level.
    pub fn raw_levels(&self) -> (&[f32], &[(usize, usize, usize)]) {
        (&self.data, &self.levels)
    }

    /// Bilinear lookup at level `l` and texel coordinates of level 0 `(tx, ty)` (wrapping).
    #[inline]
    pub fn bilinear(&self, l: usize, tx: f32, ty: f32) -> f32 {
        let (w, h, d) = &self.level(l);
        let s = 1.0 / (1u32 << l) as f32;
        let x = tx * s - 0.5;
        let y = ty * s - 0.5;
        let (xi, yi) = (crate::fastmath::floor_i(x), crate::fastmath::floor_i(y));
        let (fx, fy) = (x - xi as f32, y - yi as f32);
        let (wm, hm) = (*w as i32 - 1, *h as i32 - 1);
        let (xa, xb) = ((xi & wm) as usize, ((xi + 1) & wm) as usize);
        let (ya, yb) = ((yi & hm) as usize, ((yi + 1) & hm) as usize);
        let a = d[ya * w + xa];
        let b = d[ya * w + xb];
        let c = d[yb * w + xa];
        let e = d[yb * w + xb];
        let top = a + (b - a) * fx;
        let bot = c + (e - c) * fx;
        top + (bot - top) * fy
    }

    /// Level of detail (fractional mip level) for a ground footprint of `footprint_m` metres.
    #[inline]
    pub fn lod(&self, footprint_m: f32) -> f32 {
        let max = (self.levels.len() - 1) as f32;
        (crate::fastmath::ln((footprint_m / self.texel_m as f32).max(1.0))
            * std::f32::consts::LOG2_E)
            .min(max)
    }

    /// Trilinear sample of the reflectance at world point `(x, y)` (m) at level of detail `lod`.
    #[inline]
    pub fn sample_lod(&self, x: f32, y: f32, lod: f32) -> f32 {
        let inv = 1.0 / self.texel_m as f32;
        let (tx, ty) = (x * inv, y * inv);
        let l0 = crate::fastmath::floor_i(lod).max(0);
        let f = lod - l0 as f32;
        let l0 = l0 as usize;
        let a = self.bilinear(l0, tx, ty);
        if f <= 1e-3 || l0 + 1 >= self.levels.len() {
            return a;
        }
        let b = self.bilinear(l0 + 1, tx, ty);
        a + (b - a) * f
    }

    /// The trilinear filter of [`Texture::sample_lod`] at a fixed level of detail, with the level
    /// lookups hoisted (for inner loops that read many points at one `lod`).
    #[inline]
    pub fn sampler(&self, lod: f32) -> LodSampler<'_> {
        let l0 = crate::fastmath::floor_i(lod).max(0);
        let f = lod - l0 as f32;
        let l0 = (l0 as usize).min(self.levels.len() - 1);
        let level = |l: usize| {
            let (w, h, d) = &self.level(l);
            LevelRef {
                data: d,
                w: *w,
                wm: *w as i32 - 1,
                hm: *h as i32 - 1,
                s: 1.0 / (1u32 << l) as f32 / self.texel_m as f32,
            }
        };
        let fine = level(l0);
        let coarse = if f <= 1e-3 || l0 + 1 >= self.levels.len() {
            None
        } else {
            Some(level(l0 + 1))
        };
        LodSampler { fine, coarse, f }
    }

    /// Trilinear sample of the reflectance at `(x, y)` for a footprint of `footprint_m`.
    #[inline]
    pub fn sample(&self, x: f64, y: f64, footprint_m: f64) -> f32 {
        // Wrap in f64 first so that f32 keeps texel precision far from the origin.
        let period_x = self.levels[0].0 as f64 * self.texel_m;
        let period_y = self.levels[0].1 as f64 * self.texel_m;
        let xw = x.rem_euclid(period_x) as f32;
        let yw = y.rem_euclid(period_y) as f32;
        self.sample_lod(xw, yw, self.lod(footprint_m as f32))
    }

    /// The log-domain texture of a constant illuminance: every texel of every level is
    /// `ln(rho E + I_dark)` of this texture's `rho` (with [`crate::fastmath::ln`], the f32 steps
    /// of the event camera's input), the mean `ln(rho_mean E + I_dark)`. Reading it bilinearly
    /// interpolates the log intensity between texel centres (where it equals the reflectance
    /// read's `ln`) instead of taking the `ln` of the interpolated reflectance; see
    /// [`crate::event_camera`] for what this changes.
    pub fn log_intensity(&self, env_lux: f32, dark_lux: f32) -> Texture {
        use rayon::prelude::*;
        let ln = |r: f32| crate::fastmath::ln(r * env_lux + dark_lux);
        let mut data = vec![0f32; self.data.len()];
        data.par_chunks_mut(1 << 16)
            .zip(self.data.par_chunks(1 << 16))
            .for_each(|(d, s)| crate::batch::ln_affine(s, env_lux, dark_lux, d));
        Texture {
            texel_m: self.texel_m,
            levels: self.levels.clone(),
            data: data.into(),
            mean: ln(self.mean as f32) as f64,
        }
    }

    /// Whether `other` shares this texture's texels (a clone or the same cached build).
    pub fn same_texels(&self, other: &Texture) -> bool {
        Arc::ptr_eq(&self.data, &other.data)
    }

    /// Periods of the texture in x and y (m).
    pub fn period_m(&self) -> (f64, f64) {
        (
            self.levels[0].0 as f64 * self.texel_m,
            self.levels[0].1 as f64 * self.texel_m,
        )
    }
}

/// One mip level, ready for bilinear reads in world metres.
#[derive(Debug, Clone, Copy)]
struct LevelRef<'a> {
    data: &'a [f32],
    w: usize,
    wm: i32,
    hm: i32,
    /// Texels of this level per metre.
    s: f32,
}

impl LevelRef<'_> {
    #[inline(always)]
    fn bilinear(&self, x: f32, y: f32) -> f32 {
        let x = x * self.s - 0.5;
        let y = y * self.s - 0.5;
        let (xi, yi) = (crate::fastmath::floor_i(x), crate::fastmath::floor_i(y));
        let (fx, fy) = (x - xi as f32, y - yi as f32);
        let (xa, xb) = ((xi & self.wm) as usize, ((xi + 1) & self.wm) as usize);
        let (ya, yb) = (
            (yi & self.hm) as usize * self.w,
            ((yi + 1) & self.hm) as usize * self.w,
        );
        let d = self.data;
        let (a, b, c, e) = (d[ya + xa], d[ya + xb], d[yb + xa], d[yb + xb]);
        let top = a + (b - a) * fx;
        let bot = c + (e - c) * fx;
        top + (bot - top) * fy
    }
}

/// Trilinear texture reads at one level of detail ([`Texture::sampler`]).
#[derive(Debug, Clone, Copy)]
pub struct LodSampler<'a> {
    fine: LevelRef<'a>,
    coarse: Option<LevelRef<'a>>,
    f: f32,
}

impl LodSampler<'_> {
    /// Reflectance at world point `(x, y)` (m, wrapped into the period as for
    /// [`Texture::sample_lod`]).
    #[inline(always)]
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let a = self.fine.bilinear(x, y);
        match &self.coarse {
            Some(c) => a + (c.bilinear(x, y) - a) * self.f,
            None => a,
        }
    }
}

/// Scene lighting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Lighting {
    /// Scene (environment) illuminance on the ground (lux).
    pub env_lux: f64,
}

impl Default for Lighting {
    fn default() -> Self {
        Lighting { env_lux: 500.0 }
    }
}

/// The ground plane with its texture and lighting.
#[derive(Debug, Clone)]
pub struct World {
    pub texture: Texture,
    pub env_lux: f64,
}

impl World {
    /// A world; the illuminance must be finite and > 0.
    pub fn new(texture: Texture, env_lux: f64) -> Result<Self, SimError> {
        positive("lighting.env_lux", env_lux)?;
        Ok(World { texture, env_lux })
    }

    /// Mean camera-side illuminance `rho_mean E_env` (lux), what a downward lux meter reads.
    pub fn camera_side_lux(&self) -> f64 {
        self.texture.mean() * self.env_lux
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn procedural_texture_has_mean_and_contrast() {
        let t = Texture::procedural(3, 256, 0.02, 0.16).unwrap();
        assert!((t.mean() - 0.16).abs() < 2e-3, "{}", t.mean());
        let d = t.level(0).2;
        let lm = d.iter().map(|&r| (r as f64).ln()).sum::<f64>() / d.len() as f64;
        let lv = d
            .iter()
            .map(|&r| ((r as f64).ln() - lm).powi(2))
            .sum::<f64>()
            / d.len() as f64;
        let rms = lv.sqrt();
        assert!((0.3..0.9).contains(&rms), "rms log contrast {rms}");
        assert_eq!(t.num_levels(), 9);
        // Top level is the mean.
        assert!((t.level(8).2[0] as f64 - t.mean()).abs() < 1e-4);
    }

    #[test]
    fn grid_noise_is_the_pointwise_value_noise() {
        for (cells, size) in [(4, 64), (34, 256), (68, 256), (3, 100), (128, 256)] {
            let g = GridNoise::new(11, 5, cells, size);
            let mut got = vec![f64::NAN; size];
            for y in 0..size {
                g.row(y).apply(&mut got, |o, v| *o = v);
                let v = (y as f64 + 0.5) / size as f64;
                for (x, got) in got.iter().enumerate() {
                    let u = (x as f64 + 0.5) / size as f64;
                    let want = value_noise(11, 5, cells, u, v);
                    assert_eq!(got.to_bits(), want.to_bits(), "{cells} {size} {x} {y}");
                }
            }
        }
    }

    /// FNV-1a of every level's layout and texels and of the mean.
    fn fingerprint(t: &Texture) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut put = |b: &[u8]| {
            for &x in b {
                h = (h ^ x as u64).wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        for &(w, hh, off) in &t.levels {
            put(&(w as u64).to_le_bytes());
            put(&(hh as u64).to_le_bytes());
            put(&(off as u64).to_le_bytes());
        }
        for v in t.data.iter() {
            put(&v.to_bits().to_le_bytes());
        }
        put(&t.mean.to_bits().to_le_bytes());
        h
    }

    #[test]
    fn procedural_texture_is_bit_identical_to_the_pointwise_build() {
        // Hash of the texture as built texel by texel from `value_noise` (before the tabulated
        // build; `examples/texture_build.rs` prints the same hash).
        let t = Texture::procedural(3, 256, 0.02, 0.3).unwrap();
        assert_eq!(fingerprint(&t), 0x5e93_a11b_ce31_5f34);
    }

    #[test]
    fn procedural_textures_come_from_the_cache() {
        let spec = TextureSpec::Procedural {
            seed: 12,
            size: 128,
            texel_m: 0.01,
            mean_reflectance: 0.2,
        };
        let a = spec.build().unwrap();
        let b = spec.build().unwrap();
        assert!(Arc::ptr_eq(&a.data, &b.data));
        let fresh = Texture::procedural(12, 128, 0.01, 0.2).unwrap();
        assert_eq!(fingerprint(&a), fingerprint(&fresh));
        let other = TextureSpec::Procedural {
            seed: 13,
            size: 128,
            texel_m: 0.01,
            mean_reflectance: 0.2,
        }
        .build()
        .unwrap();
        assert!(!Arc::ptr_eq(&a.data, &other.data));
        assert_ne!(fingerprint(&a), fingerprint(&other));
        // Bad specs are still errors (and are not cached).
        let bad = TextureSpec::Procedural {
            seed: 12,
            size: 100,
            texel_m: 0.01,
            mean_reflectance: 0.2,
        };
        assert!(bad.build().is_err());
        assert!(bad.build().is_err());
    }

    #[test]
    fn mip_filtering_removes_fine_detail() {
        // Checkerboard of 1-texel squares: at a 4-texel footprint it must read flat grey.
        let n = 64;
        let data: Vec<f32> = (0..n * n)
            .map(|i| if (i % n + i / n) % 2 == 0 { 0.1 } else { 0.5 })
            .collect();
        let t = Texture::from_reflectance(n, n, data, 0.01).unwrap();
        for k in 0..50 {
            let x = 0.0137 * k as f64;
            let v = t.sample(x, 0.3 * x, 0.04);
            assert!((v - 0.3).abs() < 1e-4, "{v}");
        }
        // At footprint one texel it resolves the pattern.
        let v0 = t.sample(0.005, 0.005, 0.01);
        assert!((v0 - 0.1).abs() < 1e-5, "{v0}");
        // Wrapping.
        assert!((t.sample(0.005 + 0.64 * 3.0, 0.005 - 0.64, 0.01) - v0).abs() < 1e-4);
    }

    #[test]
    fn bad_textures_are_errors() {
        assert!(Texture::procedural(1, 100, 0.01, 0.16).is_err());
        assert!(Texture::from_reflectance(4, 4, vec![2.0; 16], 0.01).is_err());
        let e = Texture::from_png("/nonexistent.png", 0.01, 0.2).unwrap_err();
        assert!(e.to_string().contains("nonexistent"));
        assert!(
            World::new(
                Texture::from_reflectance(1, 1, vec![0.2], 0.01).unwrap(),
                -1.0
            )
            .is_err()
        );
    }
}
