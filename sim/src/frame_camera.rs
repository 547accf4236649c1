//! Global-shutter frame camera (DESIGN.md calibration, 376 x 240, 50 Hz default).
//!
//! # Image formation
//!
//! Frame `k` is triggered at `t_k = k / rate`; its exposure is the window `[t_k - T, t_k]` and the
//! image is stamped at mid-exposure `t_k - T/2` (it is delivered at `t_k`). The reflectance seen by
//! each pixel is averaged over `N` instants at the middles of `N` equal parts of the window
//! (motion blur by temporal supersampling: a box filter over the exposure), with
//! `N = ceil(D * samples_per_px)` where `D` is the image motion over the window, so there is at
//! least one sample per pixel of motion, clamped to `1..=max_blur_samples`:
//!
//! - `sampling = "adaptive"` (default): the image is cut into `tile_px` x `tile_px` tiles (16 px)
//!   and `D` is the largest motion of each tile's four corners (pixel edges; the motion field of
//!   the ground plane is smooth, largest at a tile's corners), capped at the probes' count; under
//!   a spin about the optical axis the image averages ~0.55 of the fastest count;
//! - `sampling = "uniform"`: `D` is the largest motion of the probe pixels (7 x 5 grid with the
//!   corners) for the whole image (the reference).
//!
//! Each instant is rendered by ray / ground intersection through the bearing table
//! ([`crate::render`]) with a mip-mapped texture read at the pixel's mid-exposure footprint:
//! trilinear (the two nearest levels blended) in tiles of one sample; in tiles of two or more
//! samples bilinear from one level for the whole tile, the level nearest to the finest level of
//! detail of the tile's four corner pixels and its centre (`Batch::set_nearest`'s rounding; the
//! level of detail changes by a few hundredths of a level across a 16 px tile at 2 m, so this
//! is within about half a level of every pixel's footprint; `blur_trilinear = true` blends per
//! pixel there too). A blurred tile averages at least one sample per pixel of motion, which
//! hides the level step; half the texel reads and no per-pixel level of detail. Measured
//! against the trilinear reads
//! (`examples/blur_filter_check.rs`, 22 rad/s yaw at 2 m, exposures 2 / 5 / 11 ms at the
//! illuminances whose auto-exposure picks them): mean absolute reflectance difference 0.19 /
//! 0.13 / 0.09 % of the mean, 0.17 / 0.12 / 0.09 DN (same noise draws), mean DN 102.96 ->
//! 102.94; blur check +1.16 % (20 rad/s, 11 ms; trilinear +1.15 %), +1.96 % (10 rad/s, 8 ms;
//! +2.45 %), +3.96 % (22 rad/s, 2 ms; +5.50 %). Static and hover frames are unchanged bit for
//! bit (tested), so are the illuminance table's exposure, gain, mean DN and SNR. Runs of eight
//! pixels of a tile row go through all their instants together
//! ([`crate::batch`], vectorized, the same sums as one pixel at a time); in blurred tiles
//! through [`crate::blur`], whose poses are homographies of the tile's level (the same
//! intersection and texel coordinates up to f32 rounding).
//!
//! # Radiometry and noise
//!
//! With camera-side illuminance `E = rho E_env` of the pixel's ground patch (see
//! [`crate::world`]) the sensor-plane illuminance is `E tau / (4 N_f^2)` (Lambertian scene, lens
//! of f-number `N_f` and transmittance `tau`), so the mean photo-electron count is
//!
//! ```text
//! n_e = K E T,    K = tau / (4 N_f^2) * A_pix * Phi_lm * QE      [e- / (lux s)]
//! ```
//!
//! with pixel area `A_pix` and `Phi_lm` photons per second per lumen. Defaults: f/2.0,
//! tau 0.9, a 2x2-binned 6 um pixel (12 um, the 376 x 240 mode of an MT9V034-class 752 x 480
//! sensor), QE 0.5, and `Phi_lm = 1.0e16` photons/(s lm) for white LED light (luminous efficacy
//! of radiation ~300 lm/W, mean photon energy ~2.3 eV): `K = 40 500 e-/(lux s)`. The count is
//! drawn from a Poisson law (photon shot noise), read noise (electrons, before the gain) is added,
//! the analogue gain `G = 10^(dB/20)` (0..12 dB) amplifies, ADC noise (DN) is added, and the value
//! `DN = G n * 255 / n_fs` is rounded (half up) and clipped to 8 bits. Above 30 e- the Poisson
//! law is normal to within what 8 bits resolve, so shot, read and ADC noise are one normal draw
//! of the summed variance, taken from the row's bulk Box-Muller normals ([`crate::normal`]);
//! dimmer pixels draw the Poisson count, the read noise and the ADC noise separately.
//!
//! **Radiometric calibration.** The one free constant is the full-scale charge `n_fs` (electrons
//! at DN 255 and 0 dB). Auto-exposure drives the mean image level to `ae_target_dn` = 100, so at
//! a steady state `K E_cam T G * 255 / n_fs = 100` and `T = 100 n_fs / (255 K E_cam G)`. Requiring
//! Table I's 2 ms at the paper's camera-side 71.5 lux gives `n_fs = 255 K * 71.5 * 0.002 / 100 =
//! 14 770 e-` (a realistic full well for this pixel). The same constant then gives 7.9 ms at
//! 18.0 lux and, at 7.3 lux, 19.6 ms which the 12 ms cap turns into 12 ms at +4.3 dB gain; at
//! 2.3 and 0.2 lux the exposure stays at 12 ms with the gain at its 12 dB limit and the image
//! gets dark and noisy. Nothing in the code looks at the illuminance value: only the physics
//! above and the auto-exposure policy below.
//!
//! # Auto-exposure
//!
//! After each frame, with `m` the mean DN and `P = T G` the exposure product:
//! `P <- P (target / m)^ae_damping` (in log space; `m` floored at 1 DN), then `T = clamp(P,
//! T_min, T_max)` and `G = clamp(P / T, 1, G_max)`: exposure first, gain only once the exposure
//! is capped (the usual machine-vision AE policy).

use crate::batch::{Batch, LANES, TexView, blur_sum, blur_sum_lods, lods};
use crate::blur::{BearingLanes, LevelPose, blur_row_level};
use crate::error::{SimError, invalid, non_negative, positive};
use crate::fastmath::floor_i;
use crate::normal::fill_normals;
use crate::render::{CameraGeometry, PoseHistory, RayPose, Sampling, TileGrid};
use crate::world::World;
use ftq_core::msg::{CameraInfo, Image};
use ftq_core::rng::Rng;
use ftq_core::time::Nanos;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Frame-camera parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FrameCameraParams {
    /// Frame rate (Hz).
    pub rate_hz: f64,
    /// Lens f-number.
    pub f_number: f64,
    /// Lens transmittance.
    pub lens_transmittance: f64,
    /// Pixel pitch (m), after binning.
    pub pixel_pitch_m: f64,
    /// Quantum efficiency (broadband).
    pub quantum_efficiency: f64,
    /// Photons per second per lumen of the illuminant.
    pub photons_per_lumen_s: f64,
    /// Full-scale charge at 0 dB (electrons at DN 255): the calibrated radiometric constant.
    pub full_scale_e: f64,
    /// Read noise before the gain (electrons RMS).
    pub read_noise_e: f64,
    /// ADC noise after the gain (DN RMS).
    pub adc_noise_dn: f64,
    /// Longest exposure (s): the paper's cap of 12 ms.
    pub exposure_max_s: f64,
    /// Shortest exposure (s).
    pub exposure_min_s: f64,
    /// Largest analogue gain (dB).
    pub gain_max_db: f64,
    /// Auto-exposure on; when off, `fixed_exposure_s` and `fixed_gain_db` are used.
    pub auto_exposure: bool,
    /// Target mean image level of the auto-exposure (DN).
    pub ae_target_dn: f64,
    /// Auto-exposure step in log space per frame (0..=1; 1 = jump to the target).
    pub ae_damping: f64,
    /// Exposure at start (and always when auto-exposure is off) (s).
    pub fixed_exposure_s: f64,
    /// Gain at start (and always when auto-exposure is off) (dB).
    pub fixed_gain_db: f64,
    /// Temporal samples per pixel of image motion over the exposure (>= 1).
    pub samples_per_px: f64,
    /// Upper limit of temporal samples per frame.
    pub max_blur_samples: usize,
    /// Blur samples per tile from its own motion (`adaptive`, default) or the probes' for the
    /// whole image (`uniform`).
    pub sampling: Sampling,
    /// Tile side (px) of the adaptive blur sampling.
    pub tile_px: usize,
    /// Blend the two nearest mip levels (trilinear) per pixel in blurred tiles too; the default
    /// reads one level per tile in tiles of two or more blur samples (half the texel reads;
    /// tiles of one sample, e.g. the whole hover frame, are trilinear either way; see the
    /// module docs).
    pub blur_trilinear: bool,
}

impl Default for FrameCameraParams {
    fn default() -> Self {
        FrameCameraParams {
            rate_hz: 50.0,
            f_number: 2.0,
            lens_transmittance: 0.9,
            pixel_pitch_m: 12e-6,
            quantum_efficiency: 0.5,
            photons_per_lumen_s: 1.0e16,
            full_scale_e: 14_770.0,
            read_noise_e: 12.0,
            adc_noise_dn: 0.3,
            exposure_max_s: 0.012,
            exposure_min_s: 2e-5,
            gain_max_db: 12.0,
            auto_exposure: true,
            ae_target_dn: 100.0,
            ae_damping: 0.7,
            fixed_exposure_s: 0.005,
            fixed_gain_db: 0.0,
            samples_per_px: 1.0,
            max_blur_samples: 256,
            sampling: Sampling::Adaptive,
            tile_px: 16,
            blur_trilinear: false,
        }
    }
}

impl FrameCameraParams {
    /// Electrons per (camera-side lux x second), `K` of the module docs.
    pub fn electrons_per_lux_s(&self) -> f64 {
        self.lens_transmittance / (4.0 * self.f_number * self.f_number)
            * self.pixel_pitch_m
            * self.pixel_pitch_m
            * self.photons_per_lumen_s
            * self.quantum_efficiency
    }

    /// Steady-state auto-exposure `(T, gain_db)` for a mean camera-side illuminance `lux`
    /// (the closed form of the policy's fixed point; used by reports and tests).
    pub fn steady_exposure(&self, lux: f64) -> (f64, f64) {
        let p = self.ae_target_dn * self.full_scale_e / (255.0 * self.electrons_per_lux_s() * lux);
        let t = p.clamp(self.exposure_min_s, self.exposure_max_s);
        let g = (p / t).clamp(1.0, 10f64.powf(self.gain_max_db / 20.0));
        (t, 20.0 * g.log10())
    }

    /// Check every value; the error names the first impossible one.
    pub fn validate(&self) -> Result<(), SimError> {
        positive("frame_camera.rate_hz", self.rate_hz)?;
        positive("frame_camera.f_number", self.f_number)?;
        positive("frame_camera.pixel_pitch_m", self.pixel_pitch_m)?;
        positive("frame_camera.photons_per_lumen_s", self.photons_per_lumen_s)?;
        positive("frame_camera.full_scale_e", self.full_scale_e)?;
        non_negative("frame_camera.read_noise_e", self.read_noise_e)?;
        non_negative("frame_camera.adc_noise_dn", self.adc_noise_dn)?;
        non_negative("frame_camera.gain_max_db", self.gain_max_db)?;
        non_negative("frame_camera.fixed_gain_db", self.fixed_gain_db)?;
        positive("frame_camera.ae_target_dn", self.ae_target_dn)?;
        positive("frame_camera.exposure_min_s", self.exposure_min_s)?;
        positive("frame_camera.fixed_exposure_s", self.fixed_exposure_s)?;
        for (name, v) in [
            ("frame_camera.lens_transmittance", self.lens_transmittance),
            ("frame_camera.quantum_efficiency", self.quantum_efficiency),
            ("frame_camera.ae_damping", self.ae_damping),
        ] {
            if !(v > 0.0 && v <= 1.0) {
                return Err(invalid(name, format!("must be in (0, 1], got {v}")));
            }
        }
        if !(self.exposure_max_s >= self.exposure_min_s && self.exposure_max_s.is_finite()) {
            return Err(invalid(
                "frame_camera.exposure_max_s",
                "must be finite and >= exposure_min_s",
            ));
        }
        if self.exposure_max_s >= 1.0 / self.rate_hz {
            return Err(invalid(
                "frame_camera.exposure_max_s",
                "must be shorter than the frame period",
            ));
        }
        if self.fixed_exposure_s > self.exposure_max_s {
            return Err(invalid(
                "frame_camera.fixed_exposure_s",
                "must not exceed exposure_max_s",
            ));
        }
        if !(self.samples_per_px >= 1.0 && self.samples_per_px.is_finite()) {
            return Err(invalid("frame_camera.samples_per_px", "must be >= 1"));
        }
        if !(1..=64).contains(&self.tile_px) {
            return Err(invalid("frame_camera.tile_px", "must be in 1..=64"));
        }
        if self.max_blur_samples == 0 {
            return Err(invalid("frame_camera.max_blur_samples", "must be >= 1"));
        }
        Ok(())
    }
}

/// Statistics of one rendered frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameStats {
    /// Temporal samples of the fastest part of the image (the probes' count).
    pub blur_samples: usize,
    /// Temporal samples per pixel averaged over the image (equal to `blur_samples` when uniform).
    pub mean_samples: f64,
    /// Largest probe image motion over the exposure (px).
    pub motion_px: f64,
    /// Mean DN.
    pub mean_dn: f64,
}

/// A frame camera with its auto-exposure state and random stream.
#[derive(Debug, Clone)]
pub struct FrameCamera {
    params: FrameCameraParams,
    geom: CameraGeometry,
    rng: Rng,
    exposure_s: f64,
    gain_db: f64,
    frame_index: u64,
    tiles: TileGrid,
    /// The bearing table as lane arrays, for the blurred tiles' kernel.
    bearing_lanes: BearingLanes,
    last_stats: Option<FrameStats>,
}

impl FrameCamera {
    /// A camera with calibration `info`, parameters and its own random stream.
    pub fn new(info: &CameraInfo, params: FrameCameraParams, rng: Rng) -> Result<Self, SimError> {
        params.validate()?;
        let geom = CameraGeometry::new(info)?;
        Ok(FrameCamera {
            tiles: TileGrid::new(&geom, params.tile_px),
            bearing_lanes: BearingLanes::new(&geom.bearings),
            exposure_s: params.fixed_exposure_s,
            gain_db: params.fixed_gain_db.min(params.gain_max_db),
            params,
            geom,
            rng,
            frame_index: 0,
            last_stats: None,
        })
    }

    /// The parameters.
    pub fn params(&self) -> &FrameCameraParams {
        &self.params
    }

    /// The calibration.
    pub fn info(&self) -> &CameraInfo {
        &self.geom.info
    }

    /// The geometry (bearing table).
    pub fn geometry(&self) -> &CameraGeometry {
        &self.geom
    }

    /// Exposure (s) and gain (dB) the next frame will use.
    pub fn exposure(&self) -> (f64, f64) {
        (self.exposure_s, self.gain_db)
    }

    /// Statistics of the last frame.
    pub fn last_stats(&self) -> Option<FrameStats> {
        self.last_stats
    }

    /// Mean reflectance image (no noise) over the exposure window ending at `t_end_ns`, and the
    /// number of blur samples; `history` must cover the window.
    pub fn render_reflectance(
        &mut self,
        t_end_ns: Nanos,
        exposure_s: f64,
        history: &PoseHistory,
        world: &World,
    ) -> Result<(Vec<f32>, FrameStats), SimError> {
        let t0 = t_end_ns - (exposure_s * 1e9).round() as Nanos;
        let (Some(pa), Some(pb)) = (history.at(t0), history.at(t_end_ns)) else {
            return Err(SimError::BadTime("no trajectory to render a frame".into()));
        };
        // Image motion over the window, summed over the recorded poses inside it.
        let mut motion = 0.0;
        let mut prev = pa;
        for t in history
            .times_between(t0, t_end_ns)
            .chain(std::iter::once(t_end_ns))
        {
            let p = history.at(t).unwrap_or(pb);
            motion += self.geom.probe_motion(&prev, &p);
            prev = p;
        }
        let count = |m: f64| {
            ((m * self.params.samples_per_px).ceil() as usize)
                .clamp(1, self.params.max_blur_samples)
        };
        let n = count(motion);
        // Samples per tile: its own corners' motion (adaptive) or the probes' (uniform).
        let needs: Vec<usize> = match self.params.sampling {
            Sampling::Adaptive => self
                .tiles
                .tile_motion(&self.geom, history, t0, t_end_ns)
                .into_iter()
                .map(|m| count(m).min(n))
                .collect(),
            Sampling::Uniform => vec![n; self.tiles.ntx * self.tiles.nty],
        };
        // Poses of every distinct count, `k`-th of `m` at the middle of the `k`-th of `m` equal
        // parts of the window (box filter over the exposure).
        let period = world.texture.period_m();
        let mut pose_sets: Vec<Vec<RayPose>> = vec![Vec::new(); n + 1];
        for &m in &needs {
            if pose_sets[m].is_empty() {
                pose_sets[m] = (0..m)
                    .map(|k| {
                        let t = t0
                            + (((k as f64 + 0.5) / m as f64) * (t_end_ns - t0) as f64).round()
                                as Nanos;
                        self.geom.ray_pose(&history.at(t).unwrap_or(pb), period)
                    })
                    .collect();
            }
        }
        let mid = history.at((t0 + t_end_ns) / 2).unwrap_or(pb);
        let pose_lod = self.geom.ray_pose(&mid, period);
        let w = self.geom.width();
        let mut out = vec![0f32; w * self.geom.height()];
        let geom = &self.geom;
        let tex = &world.texture;
        let grid = &self.tiles;
        let view = TexView::new(tex);
        let ts = grid.tile_px;
        let blur_trilinear = self.params.blur_trilinear;
        let blanes = &self.bearing_lanes;
        // Blurred tiles read one mip level (unless `blur_trilinear`): the nearest to the finest
        // level of detail of the tile's four corner pixels and its centre.
        let tile_levels: Vec<Option<usize>> = (0..grid.nty)
            .flat_map(|j| (0..grid.ntx).map(move |i| (i, j)))
            .map(|(i, j)| {
                let nearest = needs[j * grid.ntx + i] >= 2 && !blur_trilinear;
                nearest.then(|| {
                    let (x0, y0, tw, th) = grid.rect(geom, i, j);
                    let (xe, ye) = (x0 + tw - 1, y0 + th - 1);
                    let ks = [
                        y0 * w + x0,
                        y0 * w + xe,
                        ye * w + x0,
                        ye * w + xe,
                        (y0 + th / 2) * w + x0 + tw / 2,
                    ];
                    let b = ks.map(|k| geom.bearings[k]);
                    let a = ks.map(|k| geom.pixel_angle[k]);
                    let l = lods(&view, &b, &a, &pose_lod);
                    let finest = l[..ks.len()].iter().copied().fold(f32::INFINITY, f32::min);
                    (floor_i(finest + 0.5).max(0) as usize).min(tex.num_levels() - 1)
                })
            })
            .collect();
        // The poses of each (sample count, level) of the blurred tiles as level homographies.
        let slot = |m: usize, level: usize| level * (n + 1) + m;
        let mut level_poses: Vec<Vec<LevelPose>> = vec![Vec::new(); (n + 1) * tex.num_levels()];
        for (&m, l) in needs.iter().zip(&tile_levels) {
            if let Some(l) = *l {
                if level_poses[slot(m, l)].is_empty() {
                    level_poses[slot(m, l)] = pose_sets[m]
                        .iter()
                        .map(|p| LevelPose::new(&view, p, l))
                        .collect();
                }
            }
        }
        out.par_chunks_mut(ts * w)
            .enumerate()
            .for_each(|(j, rows)| {
                for i in 0..grid.ntx {
                    let (x0, y0, tw, th) = grid.rect(geom, i, j);
                    let m = needs[j * grid.ntx + i];
                    let poses = &pose_sets[m];
                    let inv = 1.0 / poses.len() as f32;
                    let tile_level = tile_levels[j * grid.ntx + i];
                    if let Some(level) = tile_level {
                        // One level for the whole tile: the one-level kernel (`crate::blur`).
                        let lp = &level_poses[slot(m, level)];
                        for y in y0..y0 + th {
                            let o = (y - y0) * w + x0;
                            let row = &mut rows[o..o + tw];
                            blur_row_level(&view, blanes, y * w + x0, row, level, lp, inv);
                        }
                        continue;
                    }
                    for y in y0..y0 + th {
                        // The levels of detail of the tile's row first (independent runs of
                        // divisions, which the core overlaps), then runs of up to eight pixels
                        // that share the poses.
                        let mut row_lod = [[0f32; LANES]; 64usize.div_ceil(LANES)];
                        for (r, x) in row_lod.iter_mut().zip((x0..x0 + tw).step_by(LANES)) {
                            let nl = (x0 + tw - x).min(LANES);
                            let k = y * w + x;
                            *r = lods(
                                &view,
                                &geom.bearings[k..k + nl],
                                &geom.pixel_angle[k..k + nl],
                                &pose_lod,
                            );
                        }
                        let mut x = x0;
                        while x < x0 + tw {
                            let nl = (x0 + tw - x).min(LANES);
                            let k = y * w + x;
                            let bs = &geom.bearings[k..k + nl];
                            let lod = &row_lod[(x - x0) / LANES];
                            let acc = if let Ok(b8) = <&[[f32; 3]; LANES]>::try_from(bs) {
                                // A full run: the batch is set up in registers.
                                blur_sum_lods(&view, b8, lod, poses)
                            } else {
                                let mut bt = Batch::default();
                                for l in 0..nl {
                                    bt.set(&view, l, &bs[l], lod[l]);
                                }
                                blur_sum(&view, &bt, poses)
                            };
                            for l in 0..nl {
                                rows[(y - y0) * w + x + l] = acc[l] * inv;
                            }
                            x += nl;
                        }
                    }
                }
            });
        let pixel_samples: usize = (0..self.tiles.nty)
            .flat_map(|j| (0..self.tiles.ntx).map(move |i| (i, j)))
            .map(|(i, j)| {
                let (_, _, tw, th) = self.tiles.rect(&self.geom, i, j);
                needs[j * self.tiles.ntx + i] * tw * th
            })
            .sum();
        Ok((
            out,
            FrameStats {
                blur_samples: n,
                mean_samples: pixel_samples as f64 / (w * self.geom.height()) as f64,
                motion_px: motion,
                mean_dn: 0.0,
            },
        ))
    }

    /// Capture the frame whose exposure ends at `t_end_ns` (the trigger time), then update the
    /// auto-exposure for the next frame.
    pub fn capture(
        &mut self,
        t_end_ns: Nanos,
        history: &PoseHistory,
        world: &World,
    ) -> Result<Image, SimError> {
        let (t_exp, gain_db) = (self.exposure_s, self.gain_db);
        let (refl, mut stats) = self.render_reflectance(t_end_ns, t_exp, history, world)?;
        let p = &self.params;
        let e_per_refl = p.electrons_per_lux_s() * world.env_lux * t_exp;
        let g = 10f64.powf(gain_db / 20.0);
        let dn_per_e = (g * 255.0 / p.full_scale_e) as f32;
        let (rn, adc) = (p.read_noise_e, p.adc_noise_dn as f32);
        let w = self.geom.width();
        let frame_rng = self.rng.fork(self.frame_index);
        let mut data = vec![0u8; refl.len()];
        data.par_chunks_mut(w)
            .zip(refl.par_chunks(w))
            .enumerate()
            .for_each(|(y, (row, rrow))| {
                let mut rng = frame_rng.fork(y as u64);
                // The row's normal draws first (bulk Box-Muller, `crate::normal`), then the
                // draws of the dim pixels' exact path from the same stream.
                let mut z = vec![0f32; row.len()];
                fill_normals(&mut rng, &mut z);
                let d = dn_per_e;
                let (var_e, var_adc) = ((rn * rn) as f32, adc * adc);
                let e_per = e_per_refl as f32;
                let to_u8 = |dn: f32| ((dn + 0.5) as i32).clamp(0, 255) as u8;
                // Every pixel by the bright-pixel law first (`bright_row`, vectorized), then the
                // few dim pixels again by their exact draws, in row order.
                bright_row(row, rrow, &z, e_per, d, var_e, var_adc);
                for (o, &r) in row.iter_mut().zip(rrow) {
                    let mean_e = r * e_per;
                    if mean_e < 30.0 {
                        let e = rng.poisson(mean_e as f64) as f64 + rng.gauss(0.0, rn);
                        *o = to_u8(e as f32 * d + adc * rng.normal() as f32);
                    }
                }
            });
        self.frame_index += 1;
        // An integer sum (exact, so the same value as the f64 sum; it vectorizes).
        let mean = data.iter().map(|&v| v as u64).sum::<u64>() as f64 / data.len() as f64;
        stats.mean_dn = mean;
        self.last_stats = Some(stats);
        if p.auto_exposure {
            self.update_exposure(mean);
        }
        Ok(Image {
            t_ns: t_end_ns - (t_exp * 0.5e9).round() as Nanos,
            width: self.geom.info.width,
            height: self.geom.info.height,
            data,
            exposure_s: t_exp,
            gain_db,
        })
    }

    fn update_exposure(&mut self, mean_dn: f64) {
        let p = &self.params;
        let prod = self.exposure_s * 10f64.powf(self.gain_db / 20.0);
        let ratio = (p.ae_target_dn / mean_dn.max(1.0)).powf(p.ae_damping);
        let prod = prod * ratio;
        let t = prod.clamp(p.exposure_min_s, p.exposure_max_s);
        let g = (prod / t).clamp(1.0, 10f64.powf(p.gain_max_db / 20.0));
        self.exposure_s = t;
        self.gain_db = 20.0 * g.log10();
    }
}

/// The bright-pixel law of [`FrameCamera::capture`] over a row: shot (Poisson, normal above
/// 30 e- as in `Rng::poisson`), read and ADC noise as one normal draw `zn` of the summed
/// variance, `DN = mean_e d + sqrt(d^2 (mean_e + var_e) + var_adc) zn`, rounded half up and
/// clipped to 8 bits. Compiled for AVX2 too (the same f32 operations, no fused multiply-add,
/// so the same bytes).
fn bright_row(
    row: &mut [u8],
    refl: &[f32],
    z: &[f32],
    e_per: f32,
    d: f32,
    var_e: f32,
    var_adc: f32,
) {
    #[cfg(target_arch = "x86_64")]
    if crate::batch::use_avx2() {
        // SAFETY: the CPU has AVX2.
        return unsafe { bright_row_avx2(row, refl, z, e_per, d, var_e, var_adc) };
    }
    bright_row_body(row, refl, z, e_per, d, var_e, var_adc);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn bright_row_avx2(
    row: &mut [u8],
    refl: &[f32],
    z: &[f32],
    e_per: f32,
    d: f32,
    var_e: f32,
    var_adc: f32,
) {
    bright_row_body(row, refl, z, e_per, d, var_e, var_adc);
}

#[inline(always)]
// `max` / `min` rather than `clamp`: `clamp` keeps a NaN, which the conversion must not see.
#[allow(clippy::manual_clamp)]
fn bright_row_body(
    row: &mut [u8],
    refl: &[f32],
    z: &[f32],
    e_per: f32,
    d: f32,
    var_e: f32,
    var_adc: f32,
) {
    for ((o, &r), &zn) in row.iter_mut().zip(refl).zip(z) {
        let mean_e = r * e_per;
        let var = d * d * (mean_e + var_e) + var_adc;
        // `((dn + 0.5) as i32).clamp(0, 255)` for every input (NaN gives 0 both ways), with
        // the clamp first so the conversion vectorizes.
        let x = (mean_e * d + var.sqrt() * zn + 0.5).max(0.0).min(255.0);
        // SAFETY: x is in [0, 255] (max / min return the non-NaN operand).
        *o = unsafe { x.to_int_unchecked::<i32>() } as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::BodyPose;
    use crate::world::Texture;
    use ftq_core::camera::reference_frame_camera;
    use nalgebra::{UnitQuaternion, Vector3};

    /// Mean absolute difference of two renders and the mean of the reference `r`.
    fn mean_abs_diff(a: &[f32], r: &[f32]) -> (f64, f64) {
        let n = r.len() as f64;
        let mean = r.iter().map(|&v| v as f64).sum::<f64>() / n;
        let mad = a
            .iter()
            .zip(r)
            .map(|(x, y)| (x - y).abs() as f64)
            .sum::<f64>()
            / n;
        (mad, mean)
    }

    fn hover_history(yaw_rate: f64) -> PoseHistory {
        let mut h = PoseHistory::new(1_000_000_000);
        for k in 0..=100 {
            let t = k as f64 * 1e-3;
            h.push(BodyPose {
                t_ns: k * 1_000_000,
                p_BinW: Vector3::new(0.3, -0.2, 2.0),
                q_WB: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rate * t),
            });
        }
        h
    }

    #[test]
    fn adaptive_blur_matches_the_uniform_one() {
        let tex = Texture::procedural(2, 512, 0.01, 0.16).unwrap();
        let world = World::new(tex, 500.0).unwrap();
        let h = hover_history(20.0);
        let render = |sampling| {
            let p = FrameCameraParams {
                sampling,
                ..Default::default()
            };
            let mut cam = FrameCamera::new(&reference_frame_camera(), p, Rng::new(1)).unwrap();
            cam.render_reflectance(60_000_000, 0.010, &h, &world)
                .unwrap()
        };
        let (a, sa) = render(Sampling::Adaptive);
        let (u, su) = render(Sampling::Uniform);
        assert_eq!(sa.blur_samples, su.blur_samples);
        assert!(sa.mean_samples < 0.8 * su.mean_samples, "{sa:?} {su:?}");
        let (mad, mean) = mean_abs_diff(&a, &u);
        assert!(mad < 0.02 * mean, "mean |diff| {mad} vs mean {mean}");
        // The blur is real: the blurred image differs from a static one far more.
        let (st, _) = {
            let mut cam = FrameCamera::new(
                &reference_frame_camera(),
                FrameCameraParams::default(),
                Rng::new(1),
            )
            .unwrap();
            cam.render_reflectance(60_000_000, 0.010, &hover_history(0.0), &world)
                .unwrap()
        };
        let mad_static = st
            .iter()
            .zip(&u)
            .map(|(x, y)| (x - y).abs() as f64)
            .sum::<f64>()
            / u.len() as f64;
        assert!(mad_static > 5.0 * mad, "{mad_static} vs {mad}");
    }

    #[test]
    fn bright_row_is_the_rounded_clipped_law() {
        // Against `((dn + 0.5) as i32).clamp(0, 255)` over dark, mid, saturated, negative,
        // huge and NaN inputs (NaN gives 0).
        let mut rng = Rng::new(3);
        let n = 1000;
        let mut refl: Vec<f32> = (0..n).map(|k| (k as f32 - 100.0) * 0.002).collect();
        refl[7] = f32::NAN;
        refl[8] = 1e30;
        let mut z = vec![0f32; n];
        fill_normals(&mut rng, &mut z);
        let (e_per, d, var_e, var_adc) = (300.0, 0.1, 144.0, 0.09);
        let mut got = vec![0u8; n];
        bright_row(&mut got, &refl, &z, e_per, d, var_e, var_adc);
        let mut base = vec![0u8; n];
        bright_row_body(&mut base, &refl, &z, e_per, d, var_e, var_adc);
        assert_eq!(got, base, "AVX2 and baseline builds");
        for k in 0..n {
            let m = refl[k] * e_per;
            let dn = m * d + (d * d * (m + var_e) + var_adc).sqrt() * z[k];
            assert_eq!(got[k], ((dn + 0.5) as i32).clamp(0, 255) as u8, "{k}");
        }
        assert!(got.contains(&0) && got.contains(&255) && got.iter().any(|&v| v > 0 && v < 255));
    }

    #[test]
    fn nearest_level_blur_stays_close_to_the_trilinear_one() {
        let tex = Texture::procedural(2, 512, 0.01, 0.16).unwrap();
        let world = World::new(tex, 500.0).unwrap();
        let render = |blur_trilinear, yaw_rate| {
            let p = FrameCameraParams {
                blur_trilinear,
                ..Default::default()
            };
            let mut cam = FrameCamera::new(&reference_frame_camera(), p, Rng::new(1)).unwrap();
            cam.render_reflectance(60_000_000, 0.004, &hover_history(yaw_rate), &world)
                .unwrap()
                .0
        };
        let (a, b) = (render(false, 22.0), render(true, 22.0));
        assert_ne!(a, b, "the option changes the blurred reads");
        let (mad, mean) = mean_abs_diff(&a, &b);
        assert!(mad < 0.005 * mean, "mean |diff| {mad} vs mean {mean}");
        // Unblurred frames (one sample everywhere) are trilinear either way.
        assert_eq!(render(false, 0.0), render(true, 0.0));
    }

    #[test]
    fn auto_exposure_reproduces_table_one() {
        let p = FrameCameraParams::default();
        let (t1, _) = p.steady_exposure(71.5);
        let (t2, _) = p.steady_exposure(18.0);
        let (t3, g3) = p.steady_exposure(7.3);
        assert!((t1 - 0.002).abs() < 1e-4, "{t1}");
        assert!((t2 - 0.008).abs() < 4e-4, "{t2}");
        assert!(
            (t3 - 0.012).abs() < 1e-9 && g3 > 0.0 && g3 < 12.0,
            "{t3} {g3}"
        );
        // The closed-loop policy converges to the same exposure on rendered images.
        let tex = Texture::procedural(2, 512, 0.01, 0.16).unwrap();
        let world = World::new(tex, 71.5 / 0.16).unwrap();
        let mut cam = FrameCamera::new(&reference_frame_camera(), p, Rng::new(1)).unwrap();
        let h = hover_history(0.0);
        for _ in 0..25 {
            cam.capture(50_000_000, &h, &world).unwrap();
        }
        let (t, g) = cam.exposure();
        // The camera sees a patch of the texture, whose mean differs a little from the global one.
        assert!((t / 0.002 - 1.0).abs() < 0.25 && g == 0.0, "{t} {g}");
    }
}
