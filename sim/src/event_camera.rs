//! Event camera (DAVIS346-like, 346 x 260, 110 deg equidistant lens): ESIM-style contrast
//! threshold crossings on a v2e-style photoreceptor model.
//!
//! # Pixel model
//!
//! For each pixel the scene gives the camera-side illuminance `E = rho E_env` of its ground patch
//! (see [`crate::world`]). The photoreceptor current, in lux-equivalent units, is
//! `I = E + I_dark`, and the pixel's log-intensity input is `x = ln I`. Its output `y` follows `x`
//! through a first-order low-pass whose cut-off is proportional to the photocurrent
//! (Hu, Liu & Delbruck, "v2e", CVPRW 2021, Sec. 3; Lichtsteiner et al. 2008 for the physics):
//!
//! ```text
//! f_c = min(f_max, k_bw I),       dy/dt = 2 pi f_c (x - y)
//! ```
//!
//! Between two samples `x` is linear in time, and the low-pass is integrated exactly for that
//! ramp: with `a = 2 pi f_c dt`, `E = e^-a`, `y1 = x1 + (y0 - x0) E - (x1 - x0)(1 - E)/a`, so the
//! result does not depend on the sampling rate. An event of polarity ON (OFF) is emitted when
//! `y - y_ref` reaches `+C_on` (`-C_off`); the time of the crossing is found by linear
//! interpolation of `y` between the two samples (ESIM, Rebecq et al., CoRL 2018), and `y_ref`
//! moves by one threshold per event. `C_on`, `C_off` are drawn once per pixel from
//! `N(C, sigma_C^2)` (fixed-pattern threshold mismatch). After an event the pixel is held in
//! reset for the refractory period: crossings in that time are lost, the reference follows the
//! input and is released at the input's level at the end of the period. Noise (v2e): a leak current moves `y_ref` down at `leak_rate_hz * C_on` per second,
//! giving ON events at `leak_rate_hz` in a static pixel; shot-noise events are a Poisson process
//! of rate `R(I) = R_dark (1 + (F - 1) I / (I + I_half))`, i.e. `R_dark` in the dark falling to
//! `F R_dark` in bright light (v2e's intensity-dependent shot-noise rate with `F = 0.25`), each
//! a random-polarity event that also moves `y_ref` by one threshold. The AER readout carries at
//! most `max_event_rate_hz` (DAVIS346 data sheet: 12 Mev/s); beyond it events are lost (a
//! seeded, uniform thinning of the packet: every event is kept with probability `cap / n`,
//! the draws forked per tile, so they do not depend on the thread count).
//!
//! # Sampling
//!
//! The camera advances packet by packet. The probe pixels (a 7 x 5 grid including the corners)
//! give the largest image motion `D` over the packet, summed over the recorded trajectory, and
//! the *probe schedule* has `n = max(ceil(D / max_px_per_sample), ceil(span min_sample_rate_hz))`
//! uniform instants (at most `max_samples_per_packet`). The instants are taken from a global grid
//! of `GRID n` uniform instants (`GRID` = 16):
//!
//! - `sampling = "adaptive"` (default): the array is cut into `tile_px` x `tile_px` tiles; the
//!   motion `D_t` of each tile's four corners (pixel edges, same measure as the probes) gives its
//!   own stride: every `s_t`-th grid instant with `s_t = floor(GRID n max_px_per_sample / D_t)`
//!   (at most the minimum rate's stride), so no interval of the tile moves more than
//!   `max_px_per_sample` (the motion field of a ground plane is
//!   smooth, its magnitude largest at a tile's corners). Under a spin about the optical axis the
//!   motion grows with the radius and the array averages ~0.6 of the probe count;
//! - `sampling = "uniform"`: every pixel takes every `GRID`-th instant (the probe schedule; the
//!   reference the adaptive one is tested against).
//!
//! Between two samples a pixel's input is linear in time and everything above is exact for that
//! ramp: the low-pass, the crossing times, and the end of the refractory period, where the
//! reference is set to the interpolated level of that instant (so the event count does not
//! depend on where the samples fall: 1 px per sample is within ~1 % of 0.5 px on the default
//! scene at 20 rad/s, see `examples/sampling_check.rs` and the fidelity report).
//!
//! # Evaluation order
//!
//! Runs of eight pixels of a tile row go over all their samples of the packet together (their
//! texture footprints stay in cache): first the inputs `I`, `ln I` and the low-pass factors of
//! every sample ([`crate::batch`]), then the pixel updates (`event_pixel`), both eight lanes at
//! a time with AVX2 when the CPU has it and bit-identical to the one-pixel code otherwise
//! (`FTQ_SIM_SCALAR=1` forces the scalar builds). Tiles run in parallel (rayon); pixel `k` of a
//! tile draws its noise from its own stream, forked from the tile's random state at the packet
//! start, and the packet's events are sorted by `(t, y, x, polarity)`, so the output is
//! time-ordered and depends neither on the thread count nor on the evaluation order.

//! # Texture reads: one mip level per pixel and packet
//!
//! A pixel reads the ground texture bilinearly at the one mip level nearest to its level of
//! detail (set per packet from the packet's end pose, [`crate::batch::Batch::set_nearest`]),
//! unless `trilinear = true`, not the trilinear blend of the two nearest levels the frame
//! camera uses: half the texel reads (~12 % of the event camera's CPU time). The level is at most half a level finer or
//! coarser than the footprint. Measured against the trilinear reads (noise-free pixels, 20 rad/s,
//! 20 ms, `examples/sampling_check.rs`): +0.5 % events at 1 px per sample (377 769 -> 379 738),
//! +0.6 % at 0.5 px (373 949 -> 376 263), so the sampling convergence (1 px vs 0.5 px) is 0.92 %
//! (was 1.02 %); the static-scene noise rates of the illuminance table change within their
//! statistical spread (see the crate README). A pixel whose level of detail crosses a
//! half-integer between two packets switches level at once, a step of its input; the level of
//! detail moves with the height and the tilt only (a 0.5 m/s climb at 2 m moves it by ~0.002 per
//! 5 ms packet), so few pixels switch per packet.
//!
//! # Log-domain texture (`log_texture = true`, default)
//!
//! The illuminance `E_env` of a world is constant, so `x = ln(rho E_env + I_dark)` is a function
//! of the texel alone: the camera builds, once per texture and illuminance, a copy of the mip
//! pyramid whose texels are `ln(rho E_env + I_dark)` of the reflectance texels (the same f32
//! `ln` the per-sample path uses, [`crate::world::Texture::log_intensity`], ~10 ms) and reads
//! `x` from it with the same bilinear filter. No `ln` per sample; the photocurrent `I = e^x`
//! is needed only where the cut-off is below its maximum (`x < ln(f_max / k_bw)`, dark
//! patches) and for the shot-noise rate of a noise candidate. At texel centres `x` is the same
//! number as before; between them the pixel now interpolates the log intensity instead of
//! taking the `ln` of the interpolated reflectance (a geometric instead of an arithmetic blend
//! of neighbouring texels, which the mip level keeps at most about one pixel apart). The pixel
//! model above is unchanged: `x` is still the log of the photocurrent of the pixel's ground
//! patch, filtered at the pixel's footprint. Measured (noise-free, 20 rad/s, 20 ms,
//! `examples/sampling_check.rs 20 20 1` vs `... 0`): events +0.03 % at 1 px per sample (379 970
//! -> 380 095), +0.05 % at 0.5 px (376 450 -> 376 637); sampling convergence (1 px vs 0.5 px)
//! 0.92 % (was 0.93 %). `log_texture = false` keeps the `ln` of every reflectance read.
//!
//! # Constants (defaults)
//!
//! | constant | value | source |
//! | --- | --- | --- |
//! | `C_on`, `C_off` | 0.2 | v2e default thresholds (DAVIS346 nominal 0.2-0.3) |
//! | `sigma_C` | 0.03 | v2e default threshold mismatch |
//! | refractory | 0.5 ms | v2e default refractory period |
//! | `k_bw` | 300 Hz per lux | chosen so that `f_c` is ~300 Hz (v2e's default cut-off) at 1 camera-side lux and ~20 Hz at the paper's darkest 0.2 lux scene's dark patches |
//! | `f_max` | 3 kHz | DVS photoreceptor bandwidth in bright light (Lichtsteiner et al. 2008: ~3 kHz) |
//! | `I_dark` | 0.01 lux | dark current, lux equivalent (v2e's `eps` in `ln(I + eps)`) |
//! | leak | 0.1 Hz | v2e "noisy" preset leak rate |
//! | `R_dark` | 1 Hz per pixel | v2e-like dark shot-noise rate (DAVIS346 background activity in the dark is of this order) |
//! | `F`, `I_half` | 0.25, 10 lux | v2e's shot-noise intensity factor; intensity normalization at 10 camera-side lux |
//! | bus limit | 12 Mev/s | DAVIS346 data sheet |
//! | `max_px_per_sample` | 1 px | sampling convergence: halving it changes the event count by ~1 % |
//! | `min_sample_rate_hz` | 200 Hz | samples a static scene often enough for the noise and leak clocks |
//! | `tile_px` | 16 px | tile side of the adaptive schedule (22 x 17 tiles on the 346 x 260 array: fine enough to follow the radial growth of a spin's motion, coarse enough that the corner motions cost little) |
//! | `max_samples_per_packet` | 4000 | guard against absurd motion |
//! | `trilinear` | false | one mip level per pixel and packet (see above): +0.5 % events against the trilinear reads, ~12 % less CPU |
//! | `log_texture` | true | log-domain texture (see above): +0.03 % events against the `ln` of the reflectance reads, ~7 % less CPU |

use crate::batch::{
    Batch, LANES, LogSample, LogStep, Photoreceptor, RunGeom, TexView, lods, log_samples,
    log_samples_run, lowpass_factors,
};
use crate::error::{SimError, invalid, non_negative, positive};
use crate::event_pixel::{Interval, Pixel, PixelConsts, TileOut, run_lanes};
use crate::fastmath;
use crate::render::{BodyPose, CameraGeometry, PoseHistory, RayPose, TileGrid, ground_hit};
use crate::world::{Texture, World};
use ftq_core::msg::{CameraInfo, Event};
use ftq_core::rng::Rng;
use ftq_core::time::Nanos;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Event-camera parameters (see the module docs for every default's source).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EventCameraParams {
    /// Nominal ON threshold (log-intensity units).
    pub threshold_on: f64,
    /// Nominal OFF threshold.
    pub threshold_off: f64,
    /// Per-pixel threshold spread (standard deviation).
    pub threshold_sigma: f64,
    /// Refractory period (s).
    pub refractory_s: f64,
    /// Photoreceptor cut-off per lux of photocurrent (Hz / lux).
    pub cutoff_hz_per_lux: f64,
    /// Largest photoreceptor cut-off (Hz).
    pub cutoff_max_hz: f64,
    /// Dark current (lux equivalent).
    pub dark_current_lux: f64,
    /// Leak-event rate of a static pixel (Hz).
    pub leak_rate_hz: f64,
    /// Shot-noise event rate in the dark (Hz per pixel).
    pub shot_noise_rate_hz: f64,
    /// Factor of the shot-noise rate in bright light.
    pub shot_noise_bright_factor: f64,
    /// Photocurrent at which the shot-noise rate is half-way to its bright value (lux).
    pub shot_noise_half_lux: f64,
    /// Largest image motion between two samples (px).
    pub max_px_per_sample: f64,
    /// Smallest sampling rate (Hz).
    pub min_sample_rate_hz: f64,
    /// Upper limit of samples per packet (protects against absurd motion).
    pub max_samples_per_packet: usize,
    /// Readout limit (events per second); 0 disables it.
    pub max_event_rate_hz: f64,
    /// Sample schedule: per tile (`adaptive`, default) or one for the whole array (`uniform`).
    pub sampling: Sampling,
    /// Tile side (px) of the adaptive schedule.
    pub tile_px: usize,
    /// Blend the two nearest mip levels per pixel (trilinear, the frame camera's filter); the
    /// default reads the nearest level only (half the texel reads; see the module docs).
    pub trilinear: bool,
    /// Read the log intensity from a log-domain copy of the texture (`ln(rho E + I_dark)` per
    /// texel, built once per illuminance; default) instead of the `ln` of every reflectance
    /// read (see the module docs).
    pub log_texture: bool,
}

pub use crate::render::Sampling;

impl Default for EventCameraParams {
    fn default() -> Self {
        EventCameraParams {
            threshold_on: 0.2,
            threshold_off: 0.2,
            threshold_sigma: 0.03,
            refractory_s: 5e-4,
            cutoff_hz_per_lux: 300.0,
            cutoff_max_hz: 3000.0,
            dark_current_lux: 0.01,
            leak_rate_hz: 0.1,
            shot_noise_rate_hz: 1.0,
            shot_noise_bright_factor: 0.25,
            shot_noise_half_lux: 10.0,
            max_px_per_sample: 1.0,
            min_sample_rate_hz: 200.0,
            max_samples_per_packet: 4000,
            max_event_rate_hz: 12e6,
            sampling: Sampling::Adaptive,
            tile_px: 16,
            trilinear: false,
            log_texture: true,
        }
    }
}

impl EventCameraParams {
    /// A noise-free pixel (no leak, no shot noise, no threshold spread, no readout limit).
    pub fn noise_free() -> Self {
        EventCameraParams {
            threshold_sigma: 0.0,
            leak_rate_hz: 0.0,
            shot_noise_rate_hz: 0.0,
            max_event_rate_hz: 0.0,
            ..Default::default()
        }
    }

    /// Check every value; the error names the first impossible one.
    pub fn validate(&self) -> Result<(), SimError> {
        positive("event_camera.threshold_on", self.threshold_on)?;
        positive("event_camera.threshold_off", self.threshold_off)?;
        non_negative("event_camera.threshold_sigma", self.threshold_sigma)?;
        if self.threshold_sigma > 0.3 * self.threshold_on.min(self.threshold_off) {
            return Err(invalid(
                "event_camera.threshold_sigma",
                "must be below 30 % of the thresholds",
            ));
        }
        non_negative("event_camera.refractory_s", self.refractory_s)?;
        positive("event_camera.cutoff_hz_per_lux", self.cutoff_hz_per_lux)?;
        positive("event_camera.cutoff_max_hz", self.cutoff_max_hz)?;
        positive("event_camera.dark_current_lux", self.dark_current_lux)?;
        non_negative("event_camera.leak_rate_hz", self.leak_rate_hz)?;
        non_negative("event_camera.shot_noise_rate_hz", self.shot_noise_rate_hz)?;
        non_negative(
            "event_camera.shot_noise_bright_factor",
            self.shot_noise_bright_factor,
        )?;
        positive("event_camera.shot_noise_half_lux", self.shot_noise_half_lux)?;
        positive("event_camera.max_px_per_sample", self.max_px_per_sample)?;
        positive("event_camera.min_sample_rate_hz", self.min_sample_rate_hz)?;
        non_negative("event_camera.max_event_rate_hz", self.max_event_rate_hz)?;
        if !(1..=64).contains(&self.tile_px) {
            return Err(invalid("event_camera.tile_px", "must be in 1..=64"));
        }
        if self.max_samples_per_packet == 0 {
            return Err(invalid(
                "event_camera.max_samples_per_packet",
                "must be >= 1",
            ));
        }
        Ok(())
    }
}

/// Statistics of one packet.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PacketStats {
    /// Samples of the finest-sampled tile (the packet's global sample grid).
    pub samples: usize,
    /// Largest probe image motion over the packet (px).
    pub motion_px: f64,
    /// Events from threshold crossings of the signal.
    pub signal_events: usize,
    /// Shot-noise events.
    pub noise_events: usize,
    /// Events lost to the readout limit.
    pub dropped_events: usize,
    /// Samples per pixel averaged over the array (equal to `samples` with uniform sampling).
    pub mean_samples: f64,
}

/// A square block of pixels that shares one sample schedule per packet, with its pixels'
/// state and its own random stream (so the output does not depend on which thread runs it).
#[derive(Debug, Clone)]
struct Tile {
    x0: usize,
    y0: usize,
    w: usize,
    pixels: Vec<Pixel>,
    bearings: Vec<[f32; 3]>,
    angles: Vec<f32>,
    /// The full runs of eight pixels (row by row, left to right), lane-major.
    runs: Vec<RunGeom>,
    rng: Rng,
    /// The packet's events (a buffer kept from packet to packet).
    out: TileOut,
    /// Stride on the packet's global sample grid and largest corner motion (px), per packet.
    stride: usize,
    motion: f64,
}

/// The event camera.
#[derive(Debug, Clone)]
pub struct EventCamera {
    params: EventCameraParams,
    geom: CameraGeometry,
    tiles: Vec<Tile>,
    /// The tiling and its corner grid (image points at pixel edges) for the motion estimate.
    grid: TileGrid,
    drop_rng: Rng,
    /// Layout of the packed event records.
    key: crate::radix::EventKey,
    /// The log-domain texture (`log_texture`), with the texture and illuminance it is of.
    log_tex: Option<LogTexture>,
    /// Buffers of the packet sort.
    sort: crate::radix::SortScratch,
    /// Origin of the internal clock (ns) and the time of the last sample.
    origin_ns: Option<Nanos>,
    last_ns: Nanos,
    last_stats: PacketStats,
}

/// A log-domain texture and the reflectance texture and illuminance it was built from.
#[derive(Debug, Clone)]
struct LogTexture {
    of: Texture,
    env_bits: u32,
    tex: Texture,
}

/// Stride on a grid of `n` instants for a tile whose image motion over the packet is `motion`
/// px: the largest `s` with `s motion / n <= max_px` (the motion assumed uniform over the
/// packet, as for the probe schedule), at most `n / n_min` (the minimum sampling rate) and at
/// least `stride_lo` (the sample limit), within `1..=n`.
fn tile_stride(n: usize, motion: f64, max_px: f64, n_min: usize, stride_lo: usize) -> usize {
    let by_motion = if motion > 0.0 {
        (n as f64 * max_px / motion).floor().min(n as f64) as usize
    } else {
        n
    };
    by_motion.min(n / n_min.max(1)).max(stride_lo).clamp(1, n)
}

/// Subdivision of the probe schedule into the global grid the tiles pick their instants from.
const GRID: usize = 16;

/// Buckets of the packet sort per run of the parallel decode.
const DECODE_RUN: usize = 64;

impl EventCamera {
    /// A camera with calibration `info`, parameters and its own random stream.
    pub fn new(info: &CameraInfo, params: EventCameraParams, rng: Rng) -> Result<Self, SimError> {
        params.validate()?;
        let geom = CameraGeometry::new(info)?;
        let (w, h) = (geom.width(), geom.height());
        let mut thr = rng.fork(0);
        let mut pixels = vec![Pixel::default(); w * h];
        for p in pixels.iter_mut() {
            let s = params.threshold_sigma;
            p.c_on = thr
                .gauss(params.threshold_on, s)
                .max(0.3 * params.threshold_on) as f32;
            p.c_off = thr
                .gauss(params.threshold_off, s)
                .max(0.3 * params.threshold_off) as f32;
        }
        let grid = TileGrid::new(&geom, params.tile_px);
        let mut tiles = Vec::with_capacity(grid.len());
        for j in 0..grid.nty {
            for i in 0..grid.ntx {
                let (x0, y0, tw, th) = grid.rect(&geom, i, j);
                let mut t = Tile {
                    x0,
                    y0,
                    w: tw,
                    pixels: Vec::with_capacity(tw * th),
                    bearings: Vec::with_capacity(tw * th),
                    angles: Vec::with_capacity(tw * th),
                    runs: Vec::new(),
                    rng: rng.fork(1000 + tiles.len() as u64),
                    out: TileOut::default(),
                    stride: 1,
                    motion: 0.0,
                };
                for y in y0..y0 + th {
                    for x in x0..x0 + tw {
                        let k = y * w + x;
                        t.pixels.push(pixels[k]);
                        t.bearings.push(geom.bearings[k]);
                        t.angles.push(geom.pixel_angle[k]);
                    }
                }
                for r in 0..th {
                    for x in (0..tw).step_by(LANES).filter(|&x| x + LANES <= tw) {
                        let k = r * tw + x;
                        let b: &[[f32; 3]; LANES] =
                            t.bearings[k..k + LANES].try_into().expect("eight");
                        let a: &[f32; LANES] = t.angles[k..k + LANES].try_into().expect("eight");
                        t.runs.push(RunGeom::new(b, a));
                    }
                }
                tiles.push(t);
            }
        }
        Ok(EventCamera {
            drop_rng: rng.fork(1),
            key: crate::radix::EventKey::for_size(w, h),
            log_tex: None,
            sort: Default::default(),
            params,
            geom,
            tiles,
            grid,
            origin_ns: None,
            last_ns: 0,
            last_stats: PacketStats::default(),
        })
    }

    /// The parameters.
    pub fn params(&self) -> &EventCameraParams {
        &self.params
    }

    /// The calibration.
    pub fn info(&self) -> &CameraInfo {
        &self.geom.info
    }

    /// The geometry.
    pub fn geometry(&self) -> &CameraGeometry {
        &self.geom
    }

    /// Statistics of the last packet.
    pub fn last_stats(&self) -> PacketStats {
        self.last_stats
    }

    /// Time of the last sample, if started.
    pub fn last_t_ns(&self) -> Option<Nanos> {
        self.origin_ns.map(|_| self.last_ns)
    }

    /// The texture the pixels read: the world's reflectance, or (`log_texture`) its log-domain
    /// copy at the world's illuminance, built on first use and again only when the texture or
    /// the illuminance changes.
    fn input_texture(&mut self, world: &World) -> Texture {
        if !self.params.log_texture {
            return world.texture.clone();
        }
        let env = world.env_lux as f32;
        if let Some(l) = &self.log_tex {
            if l.env_bits == env.to_bits() && l.of.same_texels(&world.texture) {
                return l.tex.clone();
            }
        }
        let tex = world
            .texture
            .log_intensity(env, self.params.dark_current_lux as f32);
        self.log_tex = Some(LogTexture {
            of: world.texture.clone(),
            env_bits: env.to_bits(),
            tex: tex.clone(),
        });
        tex
    }

    /// First call: every pixel adapted to the scene at `pose` (no events).
    fn initialize(&mut self, pose: &BodyPose, world: &World, t_ns: Nanos) {
        let period = world.texture.period_m();
        let rp = self.geom.ray_pose(pose, period);
        let tex = &self.input_texture(world);
        let log_texels = self.params.log_texture;
        let (env, dark) = (world.env_lux as f32, self.params.dark_current_lux as f32);
        let w = self.geom.width();
        let ts = self.params.tile_px;
        let ntx = w.div_ceil(ts);
        let mut rng = self.drop_rng.fork(7);
        let rate = self.params.shot_noise_rate_hz;
        let trilinear = self.params.trilinear;
        // Row-major over the array, so the noise phases do not depend on the tiling.
        for y in 0..self.geom.height() {
            for x in 0..w {
                let tile = &mut self.tiles[(y / ts) * ntx + x / ts];
                let k = (y - tile.y0) * tile.w + (x - tile.x0);
                let b = &tile.bearings[k];
                let refl = match ground_hit(b, &rp) {
                    Some((hx, hy, t, cos)) => {
                        // The level(s) the packets read (`Batch::set` / `set_nearest`).
                        let lod = tex.lod(t * tile.angles[k] / cos.sqrt());
                        let lod = if trilinear {
                            lod
                        } else {
                            fastmath::floor_i(lod + 0.5).max(0) as f32
                        };
                        tex.sampler(lod).sample(hx, hy)
                    }
                    None => tex.mean() as f32,
                };
                let xl = if log_texels {
                    refl
                } else {
                    fastmath::ln(refl * env + dark)
                };
                let p = &mut tile.pixels[k];
                p.x = xl;
                p.y = xl;
                p.y_ref = xl;
                p.refractory_until = f64::MIN;
                p.next_noise = if rate > 0.0 {
                    -rng.uniform().max(1e-300).ln() / rate
                } else {
                    f64::INFINITY
                };
            }
        }
        self.origin_ns = Some(t_ns);
        self.last_ns = t_ns;
    }

    /// Advance to `t_ns`, returning the time-ordered events in `(last, t_ns]`. The first call
    /// only initializes every pixel at the scene seen at `t_ns` (no events). `history` must cover
    /// the interval.
    pub fn advance(
        &mut self,
        t_ns: Nanos,
        history: &PoseHistory,
        world: &World,
    ) -> Result<Vec<Event>, SimError> {
        let period = world.texture.period_m();
        let env = world.env_lux as f32;
        let Some(pose_end) = history.at(t_ns) else {
            return Err(SimError::BadTime(
                "no trajectory for the event camera".into(),
            ));
        };
        let Some(origin) = self.origin_ns else {
            self.initialize(&pose_end, world, t_ns);
            return Ok(Vec::new());
        };
        if t_ns < self.last_ns {
            return Err(SimError::BadTime(format!(
                "event camera asked to go back from {} ns to {t_ns} ns",
                self.last_ns
            )));
        }
        if t_ns == self.last_ns {
            return Ok(Vec::new());
        }
        let t0 = self.last_ns;
        let pose_start = history.at(t0).unwrap_or(pose_end);
        // Image motion over the packet, summed over the recorded poses inside it: at the probe
        // pixels (the global bound) and at every tile corner.
        let adaptive = self.params.sampling == Sampling::Adaptive;
        let mut segments = Vec::new();
        let mut prev = pose_start;
        for t in history.times_between(t0, t_ns).chain(std::iter::once(t_ns)) {
            let p = history.at(t).unwrap_or(pose_end);
            segments.push((prev, p));
            prev = p;
        }
        // The segments' corner motions in parallel, then summed in trajectory order (the same
        // sums as one accumulation segment after segment).
        let (geom, grid) = (&self.geom, &self.grid);
        let (motion, corner_motion) = rayon::join(
            || {
                segments
                    .iter()
                    .fold(0.0, |m, (a, b)| m + geom.probe_motion(a, b))
            },
            || {
                let mut acc = grid.corner_acc();
                if adaptive {
                    let parts: Vec<Vec<f64>> = segments
                        .par_iter()
                        .map(|(a, b)| {
                            let mut m = grid.corner_acc();
                            grid.accumulate_motion(geom, a, b, &mut m);
                            m
                        })
                        .collect();
                    for m in &parts {
                        for (a, v) in acc.iter_mut().zip(m) {
                            *a += v;
                        }
                    }
                }
                acc
            },
        );
        let span_s = (t_ns - t0) as f64 * 1e-9;
        let p = &self.params;
        let count = |m: f64| {
            ((m / p.max_px_per_sample).ceil() as usize)
                .max((span_s * p.min_sample_rate_hz).ceil() as usize)
                .clamp(1, p.max_samples_per_packet)
        };
        let n_probe = count(motion);
        // Global grid of `n = GRID n_probe` instants; the probe (uniform) schedule takes every
        // GRID-th, a tile every `stride`-th (`tile_stride` below: the longest stride whose
        // motion per sample stays within `max_px_per_sample`).
        let n = GRID * n_probe;
        let mut pixel_samples = 0usize;
        let tile_motion = if adaptive {
            self.grid.tile_max(&corner_motion)
        } else {
            Vec::new()
        };
        // A tile's stride: the most grid steps whose motion `stride D_t / n` stays within
        // `max_px_per_sample` (exact, no rounding of the tile's need to whole samples first),
        // at most the minimum rate's and at least the sample limit's.
        let n_min = count(0.0);
        let stride_lo = n.div_ceil(p.max_samples_per_packet).max(1);
        for (k, tile) in self.tiles.iter_mut().enumerate() {
            tile.stride = if adaptive {
                let m = tile_motion[k];
                tile.motion = m;
                tile_stride(n, m, p.max_px_per_sample, n_min, stride_lo)
            } else {
                GRID
            };
            pixel_samples += n.div_ceil(tile.stride) * tile.pixels.len();
        }
        // Global sample instants (ns) and poses (pose `k` is the end of global interval `k`).
        let times: Vec<Nanos> = (0..=n)
            .map(|k| t0 + (((t_ns - t0) as f64) * k as f64 / n as f64).round() as Nanos)
            .collect();
        let poses: Vec<RayPose> = times[1..]
            .iter()
            .map(|&t| {
                self.geom
                    .ray_pose(&history.at(t).unwrap_or(pose_end), period)
            })
            .collect();
        let pose_lod = self.geom.ray_pose(&pose_end, period);

        let tex = &self.input_texture(world);
        let params = &self.params;
        let origin_s = |t: Nanos| (t - origin) as f64 * 1e-9;
        let ts: Vec<f64> = times.iter().map(|&t| origin_s(t)).collect();
        let dark = params.dark_current_lux as f32;
        let two_pi = std::f32::consts::TAU;
        let (k_bw, f_max) = (params.cutoff_hz_per_lux as f32, params.cutoff_max_hz as f32);
        let leak = params.leak_rate_hz as f32;
        let refr = params.refractory_s;
        let r_dark = params.shot_noise_rate_hz;
        let (fac, half) = (params.shot_noise_bright_factor, params.shot_noise_half_lux);
        let view = TexView::new(tex);
        let trilinear = params.trilinear;
        // Event keys: times after one nanosecond before the packet start (every event is in
        // `[t0, t_ns]`; the slack covers the rounding of `ta`).
        let key_base = t0 - origin - 1;
        let t_key_max = t_ns - t0 + 2;
        if t_key_max > self.key.max_t() {
            return Err(SimError::BadTime(format!(
                "event packet of {} ns is too long for the event records (at most {} ns)",
                t_ns - t0,
                self.key.max_t() - 2
            )));
        }
        let consts = PixelConsts {
            key: self.key,
            key_base,
            refr,
            leak,
            r_dark,
            fac,
            half,
        };
        let photo = Photoreceptor {
            env,
            dark,
            k_bw,
            f_max,
            log_texels: params.log_texture,
        };

        self.tiles.par_iter_mut().for_each(|tile| {
            let out = &mut tile.out;
            out.events.clear();
            out.noise = 0;
            // The tile's sample schedule.
            let mut ivs = Vec::with_capacity(n.div_ceil(tile.stride));
            let mut ka = 0;
            while ka < n {
                let kb = (ka + tile.stride).min(n);
                let dt = (ts[kb] - ts[ka]) as f32;
                let (e_max, g_max) = lowpass_factors(two_pi * f_max * dt);
                ivs.push(Interval {
                    pose: kb - 1,
                    ta: ts[ka],
                    tb: ts[kb],
                    dt,
                    e_max,
                    g_max,
                });
                ka = kb;
            }
            let steps: Vec<LogStep> = ivs
                .iter()
                .map(|iv| LogStep {
                    pose: &poses[iv.pose],
                    dt: iv.dt,
                    e_max: iv.e_max,
                    g_max: iv.g_max,
                })
                .collect();
            let mut input = vec![LogSample::default(); steps.len()];
            let tw = tile.w;
            let rows = tile.pixels.len() / tw;
            // Runs of up to eight pixels of a tile row: their inputs over the packet in one
            // batch, then their crossings (pixel `k` of the tile draws its noise from
            // stream `k` of the tile's random state at the packet start).
            let mut full_runs = tile.runs.iter();
            for (r, x0) in (0..rows).flat_map(|r| (0..tw).step_by(LANES).map(move |x| (r, x))) {
                let nl = (tw - x0).min(LANES);
                let k0 = r * tw + x0;
                if nl == LANES {
                    // A full run: levels and batch set up in registers.
                    let run = full_runs.next().expect("a full run");
                    log_samples_run(
                        &view, run, &pose_lod, !trilinear, &photo, &steps, &mut input,
                    );
                } else {
                    let (bs, als) = (&tile.bearings[k0..k0 + nl], &tile.angles[k0..k0 + nl]);
                    let lod = lods(&view, bs, als, &pose_lod);
                    let mut bt = Batch::default();
                    for l in 0..nl {
                        if trilinear {
                            bt.set(&view, l, &bs[l], lod[l]);
                        } else {
                            bt.set_nearest(&view, l, &bs[l], lod[l]);
                        }
                    }
                    log_samples(&view, &bt, &photo, &steps, &mut input);
                }
                run_lanes(
                    &mut tile.pixels[k0..k0 + nl],
                    &ivs,
                    &input,
                    &consts,
                    &tile.rng,
                    k0 as u64,
                    out,
                    (tile.x0 + x0) as u16,
                    (tile.y0 + r) as u16,
                );
            }
            tile.rng.next_u64();
        });

        let total: usize = self.tiles.iter().map(|t| t.out.events.len()).sum();
        let noise: usize = self.tiles.iter().map(|t| t.out.noise).sum();
        // Readout limit: each event is kept with probability `cap / total`, independently, so
        // the thinning can come before the ordering (fewer keys to sort): tile `i` draws from
        // stream `i` forked from the camera's drop stream (independent of the thread count).
        let cap = if self.params.max_event_rate_hz > 0.0 {
            (self.params.max_event_rate_hz * span_s).floor() as usize
        } else {
            usize::MAX
        };
        if total > cap {
            let keep = cap as f64 / total as f64;
            let drop_base = self.drop_rng.clone();
            self.drop_rng.next_u64();
            // `uniform() < keep` without a branch per event: `uniform()` is `(u >> 11) 2^-53`,
            // so it is below `keep` exactly when `u >> 11` is below `ceil(keep 2^53)`; every key
            // is written and the count advances only for the kept ones.
            let limit = (keep * (1u64 << 53) as f64).ceil() as u64;
            self.tiles.par_iter_mut().enumerate().for_each(|(i, t)| {
                let mut rng = drop_base.fork(i as u64);
                let ks = &mut t.out.events;
                let mut j = 0;
                for i in 0..ks.len() {
                    ks[j] = ks[i];
                    j += ((rng.next_u64() >> 11) < limit) as usize;
                }
                ks.truncate(j);
            });
        }
        // Time order; ties by pixel and polarity, so the order is a function of the events
        // alone (not of the tiling or the thread count): a parallel bucket sort of the keys
        // (its buffers and the tiles' kept from packet to packet).
        let parts: Vec<&[u64]> = self.tiles.iter().map(|t| t.out.events.as_slice()).collect();
        crate::radix::sort_parts(&parts, self.key.bits(t_key_max), &mut self.sort);
        drop(parts);
        let (keys, start) = (&self.sort.keys, &self.sort.start);
        let kept = keys.len();
        // Decoded in parallel, runs of DECODE_RUN buckets into their parts of the output.
        let (key, base) = (self.key, origin + key_base);
        let mut events: Vec<Event> = Vec::with_capacity(kept);
        let mut slots: Vec<(&mut [std::mem::MaybeUninit<Event>], &[u64])> =
            Vec::with_capacity(start.len().div_ceil(DECODE_RUN));
        let mut free = &mut events.spare_capacity_mut()[..kept];
        for r in (0..start.len() - 1).step_by(DECODE_RUN) {
            let (a, b) = (start[r], start[(r + DECODE_RUN).min(start.len() - 1)]);
            let (head, tail) = free.split_at_mut(b - a);
            slots.push((head, &keys[a..b]));
            free = tail;
        }
        slots.par_iter_mut().for_each(|(dst, ks)| {
            for (d, &k) in dst.iter_mut().zip(ks.iter()) {
                d.write(key.unpack(k, base));
            }
        });
        drop(slots);
        // SAFETY: the slots tile the first `kept` elements (the bucket starts run from 0 to
        // `kept`), and each slot was written in full (one event per key of its buckets).
        unsafe { events.set_len(kept) };
        let dropped = total - kept;
        let (w, h) = (self.geom.width(), self.geom.height());
        self.last_ns = t_ns;
        self.last_stats = PacketStats {
            samples: n_probe,
            motion_px: motion,
            signal_events: total - noise,
            noise_events: noise,
            dropped_events: dropped,
            mean_samples: pixel_samples as f64 / (w * h) as f64,
        };
        Ok(events)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::BodyPose;
    use crate::world::Texture;
    use ftq_core::camera::reference_event_camera;
    use nalgebra::{UnitQuaternion, Vector3};

    fn spin_history(yaw_rate: f64, until_ms: i64) -> PoseHistory {
        let mut h = PoseHistory::new(10_000_000_000);
        for k in 0..=until_ms {
            let t = k as f64 * 1e-3;
            h.push(BodyPose {
                t_ns: k * 1_000_000,
                p_BinW: Vector3::new(0.3, -0.2, 2.0),
                q_WB: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rate * t),
            });
        }
        h
    }

    fn run(params: EventCameraParams, lux: f64, yaw_rate: f64, ms: i64) -> (Vec<Event>, usize) {
        let tex = Texture::procedural(4, 1024, 0.005, 0.16).unwrap();
        let world = World::new(tex, lux).unwrap();
        let mut cam = EventCamera::new(&reference_event_camera(), params, Rng::new(9)).unwrap();
        let h = spin_history(yaw_rate, ms);
        cam.advance(0, &h, &world).unwrap();
        let mut all = Vec::new();
        let mut samples = 0;
        for k in 1..=(ms / 5) {
            let ev = cam.advance(k * 5_000_000, &h, &world).unwrap();
            samples += cam.last_stats().samples;
            all.extend(ev);
        }
        (all, samples)
    }

    #[test]
    fn events_are_time_ordered_and_deterministic() {
        let (a, _) = run(EventCameraParams::default(), 500.0, 5.0, 20);
        let (b, _) = run(EventCameraParams::default(), 500.0, 5.0, 20);
        assert!(a.len() > 1000, "{}", a.len());
        assert_eq!(a, b);
        assert!(a.windows(2).all(|w| w[0].t_ns <= w[1].t_ns));
        assert!(a.iter().all(|e| e.t_ns > 0 && e.t_ns <= 20_000_000));
    }

    #[test]
    fn events_do_not_depend_on_the_thread_count() {
        let on = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| run(EventCameraParams::default(), 50.0, 8.0, 15).0)
        };
        let one = on(1);
        assert!(one.len() > 1000, "{}", one.len());
        assert_eq!(one, on(3));
    }

    #[test]
    fn readout_thinning_does_not_depend_on_the_thread_count() {
        let on = |threads| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| run(EventCameraParams::default(), 500.0, 20.0, 10).0)
        };
        let one = on(1);
        // 10 ms at the 12 Mev/s limit: 120 000 events are left of the raw crossings.
        let cap = 12e6 * 10e-3;
        assert!(
            (one.len() as f64 - cap).abs() < 0.01 * cap,
            "{} events after the readout",
            one.len()
        );
        assert_eq!(one, on(3));
    }

    #[test]
    fn event_count_is_converged_in_the_sampling_rate() {
        let base = EventCameraParams::noise_free();
        let fine = EventCameraParams {
            max_px_per_sample: base.max_px_per_sample / 2.0,
            ..base.clone()
        };
        let (a, sa) = run(base, 500.0, 10.0, 20);
        let (b, sb) = run(fine, 500.0, 10.0, 20);
        assert!(sb >= 2 * sa - 4, "{sa} {sb}");
        let rel = (a.len() as f64 - b.len() as f64).abs() / b.len() as f64;
        assert!(rel < 0.05, "{} vs {} events ({rel})", a.len(), b.len());
    }

    #[test]
    fn adaptive_schedule_matches_the_uniform_one() {
        let uniform = EventCameraParams {
            sampling: Sampling::Uniform,
            ..EventCameraParams::noise_free()
        };
        let (a, sa) = run(EventCameraParams::noise_free(), 500.0, 10.0, 20);
        let (u, su) = run(uniform, 500.0, 10.0, 20);
        assert_eq!(sa, su, "same probe schedule");
        let rel = (a.len() as f64 - u.len() as f64).abs() / u.len() as f64;
        assert!(
            rel < 0.03,
            "{} adaptive vs {} uniform events ({rel})",
            a.len(),
            u.len()
        );
        // Per pixel, the adaptive schedule is never coarser than the uniform one where it matters:
        // the corner pixels (fastest) see as many events either way.
        let corner = |ev: &[Event]| ev.iter().filter(|e| e.x < 16 && e.y < 16).count() as f64;
        let rc = (corner(&a) - corner(&u)).abs() / corner(&u).max(1.0);
        assert!(rc < 0.05, "corner tile {} vs {}", corner(&a), corner(&u));
    }

    #[test]
    fn nearest_mip_level_stays_close_to_the_trilinear_reads() {
        let tri = EventCameraParams {
            trilinear: true,
            ..EventCameraParams::noise_free()
        };
        let (a, _) = run(EventCameraParams::noise_free(), 500.0, 20.0, 10);
        let (b, _) = run(tri, 500.0, 20.0, 10);
        assert_ne!(a, b, "the option changes the reads");
        let rel = (a.len() as f64 - b.len() as f64).abs() / b.len() as f64;
        assert!(
            rel < 0.02,
            "{} nearest vs {} trilinear ({rel})",
            a.len(),
            b.len()
        );
    }

    #[test]
    fn log_texture_stays_close_to_the_ln_of_the_reflectance_reads() {
        let linear = EventCameraParams {
            log_texture: false,
            ..EventCameraParams::noise_free()
        };
        let (a, _) = run(EventCameraParams::noise_free(), 500.0, 20.0, 10);
        let (b, _) = run(linear, 500.0, 20.0, 10);
        assert_ne!(a, b, "the option changes the input");
        let rel = (a.len() as f64 - b.len() as f64).abs() / b.len() as f64;
        assert!(rel < 0.01, "{} log vs {} linear ({rel})", a.len(), b.len());
        // In the dark the cut-off is below its maximum (the `e^x` path) and noise is on.
        let dark_lin = EventCameraParams {
            log_texture: false,
            ..Default::default()
        };
        let (c, _) = run(EventCameraParams::default(), 1.0, 20.0, 10);
        let (d, _) = run(dark_lin, 1.0, 20.0, 10);
        let rel = (c.len() as f64 - d.len() as f64).abs() / d.len() as f64;
        assert!(
            rel < 0.02,
            "{} log vs {} linear at 1 lux ({rel})",
            c.len(),
            d.len()
        );
    }

    #[test]
    fn sampling_is_a_config_key() {
        let p: EventCameraParams = toml::from_str("sampling = \"uniform\"").unwrap();
        assert_eq!(p.sampling, Sampling::Uniform);
        assert!(toml::from_str::<EventCameraParams>("sampling = \"fast\"").is_err());
        let bad = EventCameraParams {
            tile_px: 0,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().to_string().contains("tile_px"));
    }

    #[test]
    fn adaptive_schedule_samples_the_centre_less() {
        let params = EventCameraParams::noise_free();
        let tex = Texture::procedural(4, 256, 0.02, 0.16).unwrap();
        let world = World::new(tex, 500.0).unwrap();
        let mut cam = EventCamera::new(&reference_event_camera(), params, Rng::new(9)).unwrap();
        let h = spin_history(20.0, 10);
        cam.advance(0, &h, &world).unwrap();
        cam.advance(5_000_000, &h, &world).unwrap();
        let s = cam.last_stats();
        // Motion grows with the radius: on average well under the fastest pixel's count, but
        // every tile at least as fine as its own corners' motion requires.
        assert!(s.mean_samples < 0.8 * s.samples as f64, "{s:?}");
        assert!(s.mean_samples > 0.2 * s.samples as f64, "{s:?}");
        let mut slowest = f64::INFINITY;
        for t in &cam.tiles {
            let samples = (GRID * s.samples).div_ceil(t.stride);
            assert!(
                samples as f64 * cam.params.max_px_per_sample >= t.motion,
                "tile at ({}, {}): {samples} samples for {} px",
                t.x0,
                t.y0,
                t.motion
            );
            slowest = slowest.min(t.motion);
        }
        assert!(slowest < 0.3 * s.motion_px, "{slowest} vs {}", s.motion_px);
    }

    #[test]
    fn tile_stride_is_the_exact_motion_bound() {
        // The old rule (the tile's need rounded up to whole samples first) for comparison.
        let old = |n: usize, m: f64, n_min: usize| n / ((m.ceil() as usize).max(n_min).max(1));
        let mut r = Rng::new(3);
        for _ in 0..2000 {
            let n_probe = 1 + (r.uniform() * 40.0) as usize;
            let n = GRID * n_probe;
            let m = r.uniform() * n_probe as f64;
            let n_min = 1 + (r.uniform() * 2.0) as usize;
            let s = tile_stride(n, m, 1.0, n_min, 1);
            // Every interval moves at most 1 px, the stride is as long as that allows (or the
            // minimum rate's), and never shorter than the old rule's.
            assert!(s as f64 * m / n as f64 <= 1.0 + 1e-12, "{n} {m} {s}");
            assert!(
                (s + 1) as f64 * m / n as f64 > 1.0 || s == n / n_min || s == n,
                "{n} {m} {s}"
            );
            assert!(s >= old(n, m, n_min), "{n} {m} {s} vs {}", old(n, m, n_min));
            assert!((1..=n).contains(&s));
        }
        // The sample limit: at most `max_samples` samples even for absurd motion.
        assert_eq!(tile_stride(800, 1e9, 1.0, 1, 2), 2);
        assert_eq!(tile_stride(800, 0.0, 1.0, 1, 1), 800);
    }

    #[test]
    fn static_scene_gives_only_noise_and_more_in_the_dark() {
        let (bright, _) = run(EventCameraParams::default(), 500.0, 0.0, 200);
        let (dark, _) = run(EventCameraParams::default(), 1.0, 0.0, 200);
        let px = 346.0 * 260.0 * 0.2;
        let (rb, rd) = (bright.len() as f64 / px, dark.len() as f64 / px);
        assert!(rb > 0.1 && rb < 1.0, "bright noise {rb} Hz/px");
        assert!(rd > rb, "dark {rd} vs bright {rb}");
        let (quiet, _) = run(EventCameraParams::noise_free(), 500.0, 0.0, 100);
        assert!(quiet.is_empty(), "{}", quiet.len());
    }
}
