//! Motion-compensated event frames (Sun et al. 2021, eq. 11-12).
//!
//! A frame is built from the last `N` events `e_k = (x_k, t_k, p_k)` (`N` = 15000 in bright
//! light, 6000 in the dark, or adaptive). Each event is warped to the reference time `t_ref`:
//!
//! ```text
//! X_k  = Z * b_k / b_k.z                       (b_k = pi^-1(x_k), plane at depth Z = range)
//! X'_k = R(t_k) X_k + v (t_k - t_ref)          (in the camera frame at t_ref)
//! x'_k = pi(X'_k)
//! ```
//!
//! where `R(t_k) = R_{C(t_ref) C(t_k)} = Exp(omega_C (t_k - t_ref))` is the gyro rotation over
//! the window interpolated linearly in time (constant rate `omega_C = R_BC^T omega_B`, the
//! window's mean body rate), `Z` the depth from the range sensor and `v` an optional camera
//! velocity (translation is only compensated when it is given; pure rotation does not depend on
//! `Z`). The frame is the polarity-weighted sum of bilinear votes,
//! `E(x) = sum_k p_k max(0, 1-|x-x'_k|) max(0, 1-|y-y'_k|)` with `p_k = +-1`, then normalised to
//! 8 bit: `I = round(clamp(128 + 127 E / (3 sigma), 0, 255))` (ties to even) with `sigma` the
//! RMS of `E` over pixels that received votes. Without compensation every event votes at its
//! own pixel.
//!
//! Speed (the events are processed in time-ordered blocks of at most 256, structure of arrays,
//! with an AVX2 build of the block loops when the CPU has it):
//! - bearings come from a per-pixel table (`(x/z, y/z)` of `pi^-1`; unprojection is iterative);
//! - per block one rotation `R_b = Exp(omega (t_b - t_ref))` at the block's middle time; an
//!   event at `t = t_b + d` uses `R_b (I + d [omega]x + d^2 [omega]x^2 / 2)`, and blocks are cut
//!   so that `|omega d| <= 5e-3`, which bounds the truncation by `(5e-3)^3 / 6 = 2e-8` rad;
//! - projection is analytic in `f32` (radtan polynomial; for the equidistant fisheye the radial
//!   factor `theta_d(atan r) / r` is tabulated in `r^2` and interpolated linearly), see
//!   `Projector`;
//! - bilinear votes into an `f32` buffer; the statistics take one pass over it (in `f32`
//!   lanes, summed in `f64` per 256 pixels; a hand-written AVX2 kernel, module `avx2`, since
//!   the compiler kept that loop scalar), then one pass normalises.
//!
//! The fast warp agrees with the `f64` reference to about `1e-4` px (test
//! `fast_warp_matches_exact_warp`, bound `0.01` px, at 20 and 60 rad/s).
//!
//! [`EventFrameBuilder::warp_exact`] is the `f64` reference warp of one event (per-event `Exp`,
//! iterative unprojection, exact projection); a test bounds the fast path against it.
//!
//! The *sharpness* of a frame is the variance of `E` over the image ([`EventFrame::variance`]),
//! the objective of contrast maximisation (Gallego et al. 2018): motion blur spreads votes and
//! lowers it.

use crate::error::FrontendError;
use crate::image::GrayImage;
use ftq_core::camera::{AnyCamera, Camera};
use ftq_core::msg::Event;
use ftq_core::so3;
use ftq_core::time::{Nanos, ns_to_s};
use nalgebra::{Vector2, Vector3};

#[cfg(target_arch = "x86_64")]
mod avx2;

/// Camera motion over an event window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowMotion {
    /// Angular rate in camera axes (rad/s).
    pub omega_c: Vector3<f64>,
    /// Camera velocity in camera axes at `t_ref` (m/s); `None` = rotation-only compensation.
    pub velocity_c: Option<Vector3<f64>>,
    /// Scene depth along the optical axis (m), from the range sensor.
    pub depth_m: f64,
}

impl WindowMotion {
    /// No motion (no compensation).
    pub fn none() -> Self {
        WindowMotion {
            omega_c: Vector3::zeros(),
            velocity_c: None,
            depth_m: 1.0,
        }
    }
}

/// A normalised event frame (the raw votes stay in the builder when it keeps them:
/// [`EventFrameBuilder::keep_votes`]).
#[derive(Debug, Clone)]
pub struct EventFrame {
    pub t_ns: Nanos,
    pub image: GrayImage,
    /// Events used.
    pub events: usize,
    /// Variance of the polarity-weighted votes over the whole image (sharpness).
    pub variance: f64,
}

impl EventFrame {
    /// Variance of the votes over the whole image (sharpness).
    pub fn variance(&self) -> f64 {
        self.variance
    }
}

/// Builds event frames for one camera (holds the bearing table and buffers).
#[derive(Debug, Clone)]
pub struct EventFrameBuilder {
    cam: AnyCamera,
    width: usize,
    height: usize,
    /// Unit bearing per pixel divided by its z (`(x/z, y/z)`), NaN where unprojection fails.
    rays: Vec<[f32; 2]>,
    proj: Projector,
    /// Vote buffer: all zero between builds unless `keep_votes` (the normalisation pass clears
    /// it while it reads it).
    votes: Vec<f32>,
    /// Keep the votes of the last frame readable ([`EventFrameBuilder::votes`]).
    keep_votes: bool,
    /// The vote buffer may hold non-zero values (kept votes, or an interrupted build).
    dirty: bool,
}

impl EventFrameBuilder {
    /// A builder for `cam` (precomputes the per-pixel bearing table).
    pub fn new(cam: AnyCamera) -> Self {
        let (w, h) = (cam.width() as usize, cam.height() as usize);
        let mut rays = Vec::with_capacity(w * h);
        for y in 0..h {
            for x in 0..w {
                rays.push(match cam.unproject(&Vector2::new(x as f64, y as f64)) {
                    Some(b) if b.z > 1e-6 => [(b.x / b.z) as f32, (b.y / b.z) as f32],
                    _ => [f32::NAN, f32::NAN],
                });
            }
        }
        EventFrameBuilder {
            cam,
            width: w,
            height: h,
            rays,
            proj: Projector::new(&cam),
            votes: vec![0.0; w * h],
            keep_votes: false,
            dirty: false,
        }
    }

    /// Keep the raw votes of each built frame readable through [`EventFrameBuilder::votes`]
    /// (default off: the normalisation pass then zeroes the buffer as it reads it, which saves
    /// a separate clearing pass over it; the frames are the same either way).
    pub fn keep_votes(&mut self, keep: bool) {
        self.keep_votes = keep;
    }

    /// The camera.
    pub fn camera(&self) -> &AnyCamera {
        &self.cam
    }

    /// Polarity-weighted votes of the last built frame, row-major, when the builder keeps them
    /// ([`EventFrameBuilder::keep_votes`]; all zero otherwise).
    pub fn votes(&self) -> &[f32] {
        &self.votes
    }

    /// Build the frame of `events` (time-ordered, inside the sensor) warped to `t_ref` with
    /// `motion` (`None` = no compensation).
    pub fn build(
        &mut self,
        events: &[Event],
        t_ref: Nanos,
        motion: Option<&WindowMotion>,
    ) -> Result<EventFrame, FrontendError> {
        let (w, h) = (self.width, self.height);
        // One branch-free pass; the error search only runs when something is wrong.
        let mut bad = false;
        let mut prev = events.first().map_or(0, |e| e.t_ns);
        for e in events {
            bad |= (e.x as usize >= w) | (e.y as usize >= h) | (e.t_ns < prev);
            prev = e.t_ns;
        }
        if bad {
            if let Some(e) = events
                .iter()
                .find(|e| e.x as usize >= w || e.y as usize >= h)
            {
                return Err(FrontendError::BadParameter {
                    name: "events",
                    why: format!("event at ({}, {}) outside the {w}x{h} sensor", e.x, e.y),
                });
            }
            if let Some(k) = events.windows(2).position(|p| p[1].t_ns < p[0].t_ns) {
                return Err(FrontendError::OutOfOrder {
                    why: format!(
                        "event {} at {} ns after {} ns",
                        k + 1,
                        events[k + 1].t_ns,
                        events[k].t_ns
                    ),
                });
            }
        }
        if let Some(m) = motion
            && !events.is_empty()
            && !(m.depth_m.is_finite() && m.depth_m > 0.0)
        {
            return Err(FrontendError::BadParameter {
                name: "depth_m",
                why: format!("scene depth must be positive, got {}", m.depth_m),
            });
        }
        if self.dirty {
            self.votes.fill(0.0);
        }
        self.dirty = true;
        match motion {
            Some(m) if !events.is_empty() => self.vote_warped(events, t_ref, m),
            _ => {
                for e in events {
                    self.votes[e.y as usize * w + e.x as usize] +=
                        if e.polarity { 1.0 } else { -1.0 };
                }
            }
        }
        let frame = self.finish(t_ref, events.len());
        self.dirty = self.keep_votes;
        Ok(frame)
    }

    /// Warp every event to `t_ref` with the fast path, one block of at most [`BLOCK`] events at a
    /// time; `sink` gets each block with its warped pixels (`Block::px`, `Block::py`, valid where
    /// `Block::ok != 0`).
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // index loops over the lanes vectorise
    fn warp_blocks(
        &self,
        events: &[Event],
        t_ref: Nanos,
        m: &WindowMotion,
        sink: &mut impl BlockSink,
    ) {
        let w = self.width;
        let (wl, hl) = ((self.width - 1) as f32, (self.height - 1) as f32);
        let z = m.depth_m;
        let wn = m.omega_c.norm();
        // Longest block (ns): the camera turns by at most 2 BLOCK_HALF_ANGLE within a block.
        let max_span = if wn > 0.0 {
            (2.0 * BLOCK_HALF_ANGLE / wn * 1e9).min(1e15) as i64
        } else {
            i64::MAX
        };
        let vel = m
            .velocity_c
            .map_or([0.0f32; 3], |v| [v.x as f32, v.y as f32, v.z as f32]);
        let what = so3::hat(&m.omega_c);
        let w2 = what * what * 0.5;
        let mut blk = Block::new();
        let mut start = 0;
        while start < events.len() {
            let t_s = events[start].t_ns;
            // The block ends before the first event later than `t_s + max_span` (the times are
            // ordered: a binary search) or after `BLOCK` events.
            let lim = (start + BLOCK).min(events.len());
            let t_max = t_s.saturating_add(max_span);
            let end = start + 1 + events[start + 1..lim].partition_point(|e| e.t_ns <= t_max);
            let evs = &events[start..end];
            let t_b = t_s + (evs[evs.len() - 1].t_ns - t_s) / 2;
            // R(t) = R_b Exp(omega d) ~ R_b (I + d W + d^2 W^2 / 2), d = t - t_b, |omega d| <= 5e-3;
            // the depth z folds into the matrices (X = z (rx, ry, 1)).
            let rb = so3::exp(&(m.omega_c * ns_to_s(t_b - t_ref)));
            let (p0, p1, p2) = (rb * z, rb * what * z, rb * w2 * z);
            let mat = |q: &nalgebra::Matrix3<f64>| -> [f32; 9] {
                std::array::from_fn(|i| q[(i / 3, i % 3)] as f32)
            };
            let (p0, p1, p2) = (mat(&p0), mat(&p1), mat(&p2));
            blk.n = evs.len();
            for (k, e) in evs.iter().enumerate() {
                // NaN bearings (no unprojection) make the point NaN, which fails `front` below.
                let ray = self.rays[e.y as usize * w + e.x as usize];
                blk.rx[k] = ray[0];
                blk.ry[k] = ray[1];
                blk.d[k] = ns_to_s(e.t_ns - t_b) as f32;
                blk.tr[k] = ns_to_s(e.t_ns - t_ref) as f32;
                blk.pol[k] = if e.polarity { 1.0 } else { -1.0 };
            }
            // Rotation, translation and the model-independent part of the projection (all lanes;
            // lanes past `n` hold stale but finite values and are ignored).
            {
                let Block {
                    rx,
                    ry,
                    d,
                    tr,
                    px,
                    py,
                    r2,
                    ok,
                    ..
                } = &mut blk;
                for k in 0..BLOCK {
                    let (a, b, dk) = (rx[k], ry[k], d[k]);
                    let row = |i: usize| {
                        let r0 = p0[i] * a + p0[i + 1] * b + p0[i + 2];
                        let r1 = p1[i] * a + p1[i + 1] * b + p1[i + 2];
                        let r2 = p2[i] * a + p2[i + 1] * b + p2[i + 2];
                        r0 + dk * (r1 + dk * r2)
                    };
                    let t = tr[k];
                    let x = row(0) + vel[0] * t;
                    let y = row(3) + vel[1] * t;
                    let zz = row(6) + vel[2] * t;
                    // The models' "in front" test z > 1e-6 |p| (branch-free: `&`, selects).
                    let front = (zz > 0.0) & (zz * zz > 1e-12 * (x * x + y * y + zz * zz));
                    let iz = 1.0 / zz;
                    let mx = if front { x * iz } else { 0.0 };
                    let my = if front { y * iz } else { 0.0 };
                    px[k] = mx;
                    py[k] = my;
                    r2[k] = mx * mx + my * my;
                    ok[k] = if front { 1.0 } else { 0.0 };
                }
            }
            self.proj.finish(&mut blk);
            for k in 0..BLOCK {
                let (x, y) = (blk.px[k], blk.py[k]);
                // `>=` also rejects NaN.
                let inside = (x >= 0.0) & (y >= 0.0) & (x < wl) & (y < hl);
                blk.ok[k] = if inside { blk.ok[k] } else { 0.0 };
            }
            sink.block(evs, &blk);
            start = end;
        }
    }

    /// The warped pixel of every event (fast path; `None` when it leaves the camera's domain or
    /// the image's bilinear-voting region `[0, w-1) x [0, h-1)`), for tests and diagnostics.
    pub fn warp_positions(
        &self,
        events: &[Event],
        t_ref: Nanos,
        motion: &WindowMotion,
    ) -> Vec<Option<[f32; 2]>> {
        struct Collect(Vec<Option<[f32; 2]>>);
        impl BlockSink for Collect {
            fn block(&mut self, evs: &[Event], b: &Block) {
                self.0
                    .extend((0..evs.len()).map(|k| (b.ok[k] != 0.0).then_some([b.px[k], b.py[k]])));
            }
        }
        let mut out = Collect(Vec::with_capacity(events.len()));
        self.warp_blocks(events, t_ref, motion, &mut out);
        out.0
    }

    /// The reference warp of one event in `f64`, straight from the model: `Exp` of the rotation
    /// at the event's own time, the camera's iterative unprojection and exact projection.
    pub fn warp_exact(&self, e: &Event, t_ref: Nanos, m: &WindowMotion) -> Option<[f64; 2]> {
        let b = self.cam.unproject(&Vector2::new(e.x as f64, e.y as f64))?;
        if b.z <= 1e-6 {
            return None;
        }
        let dt = ns_to_s(e.t_ns - t_ref);
        let x = b * (m.depth_m / b.z);
        let mut xr = so3::exp(&(m.omega_c * dt)) * x;
        if let Some(v) = m.velocity_c {
            xr += v * dt;
        }
        self.cam.project(&xr).map(|p| [p.x, p.y])
    }

    /// Warp and vote, with an AVX2 build of the block loops when the CPU has it (same
    /// arithmetic: Rust never fuses multiply-adds, so both builds give identical votes).
    fn vote_warped(&mut self, events: &[Event], t_ref: Nanos, m: &WindowMotion) {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked above); the function is plain safe Rust.
                return unsafe { self.vote_warped_avx2(events, t_ref, m) };
            }
        }
        self.vote_warped_impl(events, t_ref, m)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn vote_warped_avx2(&mut self, events: &[Event], t_ref: Nanos, m: &WindowMotion) {
        self.vote_warped_impl(events, t_ref, m)
    }

    #[inline(always)]
    fn vote_warped_impl(&mut self, events: &[Event], t_ref: Nanos, m: &WindowMotion) {
        let mut voter = Voter {
            w: self.width,
            votes: std::mem::take(&mut self.votes),
            idx: [0; BLOCK],
            wt: [[0.0; BLOCK]; 4],
        };
        self.warp_blocks(events, t_ref, m, &mut voter);
        self.votes = voter.votes;
    }

    /// Statistics (one pass, `f32` lanes summed into `f64` per block of 256 pixels) and 8-bit
    /// normalisation; AVX2 build when the CPU has it (identical results).
    fn finish(&mut self, t_ns: Nanos, events: usize) -> EventFrame {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2 (checked above); the function is plain safe Rust.
                return unsafe { self.finish_avx2(t_ns, events) };
            }
        }
        self.finish_impl(t_ns, events)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn finish_avx2(&mut self, t_ns: Nanos, events: usize) -> EventFrame {
        self.finish_impl(t_ns, events)
    }

    #[inline(always)]
    #[allow(clippy::manual_clamp)] // max/min map NaN to 0 (clamp would keep it)
    #[allow(clippy::needless_range_loop)] // index loops over the lanes vectorise
    fn finish_impl(&mut self, t_ns: Nanos, events: usize) -> EventFrame {
        let (s1, s2, n) = vote_stats(&self.votes);
        let total = self.votes.len() as f64;
        let variance = s2 / total - (s1 / total).powi(2);
        let sigma = if n > 0.0 { (s2 / n).sqrt() as f32 } else { 1.0 };
        let k = 127.0 / (3.0 * sigma.max(1e-6));
        // Round to nearest (ties to even) by the 2^23 trick, vectorisable unlike `as u8`.
        let px = |v: f32| round_u8((128.0 + v * k).max(0.0).min(255.0));
        let data: Vec<u8> = if self.keep_votes {
            self.votes.iter().map(|&v| px(v)).collect()
        } else {
            // Normalise and clear in the same pass (the lines are in cache once).
            self.votes
                .iter_mut()
                .map(|v| {
                    let d = px(*v);
                    *v = 0.0;
                    d
                })
                .collect()
        };
        EventFrame {
            t_ns,
            image: GrayImage::new(self.width, self.height, data).expect("sensor size"),
            events,
            variance,
        }
    }
}

/// Events per block of the fast warp.
const BLOCK: usize = 256;
/// Largest rotation (rad) between an event and its block's reference time: the second-order
/// expansion of `Exp(omega d)` then errs by at most `(5e-3)^3 / 6 = 2e-8` rad.
const BLOCK_HALF_ANGLE: f64 = 5e-3;
/// `2^23`: adding it rounds an `f32` in `[0, 2^22)` to an integer held in the low mantissa bits.
const MAGIC: f32 = 8_388_608.0;

/// Pixels per block of the vote statistics (summed in `f32` lanes, then into `f64`).
const STATS_BLOCK: usize = 256;

/// `(sum v, sum v^2, #{v != 0})` over the votes: per block of [`STATS_BLOCK`] pixels, 8 `f32`
/// lanes (pixel `8 i + j` into lane `j`, a block's tail of fewer than 8 into lane 0), the lanes
/// summed into `f64` in order per block. AVX2 kernel when the CPU has it (identical sums).
fn vote_stats(votes: &[f32]) -> (f64, f64, f64) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked above).
            return unsafe { avx2::vote_stats(votes) };
        }
    }
    vote_stats_scalar(votes)
}

/// The scalar reference of [`vote_stats`].
#[allow(clippy::needless_range_loop)] // index loops over the lanes
fn vote_stats_scalar(votes: &[f32]) -> (f64, f64, f64) {
    let (mut s1, mut s2, mut n) = (0.0f64, 0.0f64, 0.0f64);
    for block in votes.chunks(STATS_BLOCK) {
        let (mut a1, mut a2, mut an) = ([0.0f32; 8], [0.0f32; 8], [0.0f32; 8]);
        let mut it = block.chunks_exact(8);
        for l in &mut it {
            for j in 0..8 {
                let v = l[j];
                a1[j] += v;
                a2[j] += v * v;
                an[j] += if v != 0.0 { 1.0 } else { 0.0 };
            }
        }
        stats_tail(it.remainder(), &mut a1, &mut a2, &mut an);
        s1 += lane_sum(&a1);
        s2 += lane_sum(&a2);
        n += lane_sum(&an);
    }
    (s1, s2, n)
}

/// A block's last (fewer than 8) pixels into lane 0.
#[inline(always)]
fn stats_tail(rest: &[f32], a1: &mut [f32; 8], a2: &mut [f32; 8], an: &mut [f32; 8]) {
    for &v in rest {
        a1[0] += v;
        a2[0] += v * v;
        an[0] += if v != 0.0 { 1.0 } else { 0.0 };
    }
}

/// The 8 lanes summed in `f64`, in lane order.
#[inline(always)]
fn lane_sum(a: &[f32; 8]) -> f64 {
    a.iter().map(|&v| v as f64).sum::<f64>()
}

/// `floor(v)` for `0 <= v < 2^22` without the (scalar, saturating) float-to-int cast.
#[inline(always)]
fn floor_small(v: f32) -> f32 {
    let r = (v + MAGIC) - MAGIC;
    if r > v { r - 1.0 } else { r }
}

/// The integer value of an integral `f32` in `[0, 2^22)`.
#[inline(always)]
fn int_small(v: f32) -> u32 {
    (v + MAGIC).to_bits() & 0x7F_FFFF
}

/// Receiver of the warped blocks of `EventFrameBuilder::warp_blocks`.
trait BlockSink {
    fn block(&mut self, evs: &[Event], blk: &Block);
}

/// Bilinear voting of warped blocks into the vote buffer.
struct Voter {
    w: usize,
    votes: Vec<f32>,
    idx: [u32; BLOCK],
    wt: [[f32; BLOCK]; 4],
}

impl BlockSink for Voter {
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // index loops over the lanes vectorise
    fn block(&mut self, evs: &[Event], blk: &Block) {
        let w = self.w;
        // Bilinear footprint (vectorisable): floor by the 2^23 rounding trick (exact for
        // 0 <= v < 2^22; invalid lanes are zeroed first), weights times the polarity, 0 for
        // invalid events, which then add nothing to pixel 0.
        for k in 0..BLOCK {
            let ok = blk.ok[k] != 0.0;
            let (x, y) = if ok {
                (blk.px[k], blk.py[k])
            } else {
                (0.0, 0.0)
            };
            let (fx, fy) = (floor_small(x), floor_small(y));
            let (a, b) = (x - fx, y - fy);
            self.idx[k] = int_small(fy) * w as u32 + int_small(fx);
            let p = if ok { blk.pol[k] } else { 0.0 };
            let (pa, pb) = (p * a, p - p * a);
            self.wt[0][k] = pb - pb * b;
            self.wt[1][k] = pa - pa * b;
            self.wt[2][k] = pb * b;
            self.wt[3][k] = pa * b;
        }
        let votes = &mut self.votes;
        let [w0, w1, w2, w3] = &self.wt;
        for k in 0..evs.len() {
            let i = self.idx[k] as usize;
            votes[i] += w0[k];
            votes[i + 1] += w1[k];
            votes[i + w] += w2[k];
            votes[i + w + 1] += w3[k];
        }
    }
}

/// `v` in `[0, 255]` rounded to the nearest integer (ties to even).
#[inline(always)]
fn round_u8(v: f32) -> u8 {
    ((v + MAGIC).to_bits() & 0xFF) as u8
}

/// Structure-of-arrays scratch of one block of events (see `EventFrameBuilder::warp_blocks`).
#[derive(Debug, Clone)]
struct Block {
    n: usize,
    /// Bearing `(x/z, y/z)` of the event pixel.
    rx: [f32; BLOCK],
    ry: [f32; BLOCK],
    /// Time from the block's reference time and from `t_ref` (s).
    d: [f32; BLOCK],
    tr: [f32; BLOCK],
    /// Polarity `+-1`.
    pol: [f32; BLOCK],
    /// Normalised then (after `Projector::finish`) pixel coordinates, `r^2` of the former.
    px: [f32; BLOCK],
    py: [f32; BLOCK],
    r2: [f32; BLOCK],
    /// 1 for a valid event, 0 otherwise.
    ok: [f32; BLOCK],
}

impl Block {
    fn new() -> Self {
        Block {
            n: 0,
            rx: [0.0; BLOCK],
            ry: [0.0; BLOCK],
            d: [0.0; BLOCK],
            tr: [0.0; BLOCK],
            pol: [0.0; BLOCK],
            px: [0.0; BLOCK],
            py: [0.0; BLOCK],
            r2: [0.0; BLOCK],
            ok: [0.0; BLOCK],
        }
    }
}
/// Intervals of the equidistant radial table.
const RADIAL_TABLE: usize = 2048;

/// Fast `f32` projection of a camera-frame point.
///
/// - Radial-tangential pinhole: the model polynomial directly.
/// - Equidistant fisheye: `m = g(s) (x, y) / z` with `s = (x^2 + y^2) / z^2` and
///   `g(s) = theta_d(atan(sqrt s)) / sqrt s` (`g(0) = 1`), tabulated on `[0, s_tab]` and
///   interpolated linearly (`g` is smooth in `s`; the error is below `1e-3` px, tested). `s_tab`
///   covers the image corners; farther points use the exact `f64` projection.
#[derive(Debug, Clone)]
enum Projector {
    Radtan {
        k: [f32; 8],
        r2_max: f32,
    },
    Equidistant {
        k: [f32; 4],
        s_tab: f32,
        inv_ds: f32,
        table: Box<[f32; RADIAL_TABLE + 1]>,
        theta_max: f64,
        poly: [f64; 4],
    },
}

impl Projector {
    fn new(cam: &AnyCamera) -> Self {
        match cam {
            AnyCamera::PinholeRadtan(c) => Projector::Radtan {
                k: [c.fx, c.fy, c.cx, c.cy, c.k1, c.k2, c.p1, c.p2].map(|v| v as f32),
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

    /// Turn the normalised coordinates of a block into pixels (distortion, intrinsics);
    /// clears `ok` where the model rejects the point.
    #[inline(always)]
    #[allow(clippy::needless_range_loop)] // index loops over the lanes vectorise
    fn finish(&self, blk: &mut Block) {
        match self {
            Projector::Radtan { k, r2_max } => {
                let [fx, fy, cx, cy, k1, k2, p1, p2] = *k;
                for i in 0..BLOCK {
                    let (mx, my, r2) = (blk.px[i], blk.py[i], blk.r2[i]);
                    let d = 1.0 + r2 * (k1 + k2 * r2);
                    let xd = mx * d + 2.0 * p1 * mx * my + p2 * (r2 + 2.0 * mx * mx);
                    let yd = my * d + p1 * (r2 + 2.0 * my * my) + 2.0 * p2 * mx * my;
                    blk.px[i] = fx * xd + cx;
                    blk.py[i] = fy * yd + cy;
                    blk.ok[i] = if r2 <= *r2_max { blk.ok[i] } else { 0.0 };
                }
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
                // Table lookup on every lane (vectorisable gather: the index is clamped into
                // the table), then the exact factor for the rare points beyond the table.
                let mut g = [0.0f32; BLOCK];
                let umax = (RADIAL_TABLE - 1) as f32;
                for i in 0..BLOCK {
                    // `min` maps NaN to the bound; 0 <= u <= RADIAL_TABLE - 1.
                    let u = (blk.r2[i] * inv_ds).min(umax).max(0.0);
                    let j = int_small(floor_small(u)) as usize;
                    let j = j.min(RADIAL_TABLE - 1);
                    let t = u - j as f32;
                    g[i] = table[j] + t * (table[j + 1] - table[j]);
                }
                for i in 0..blk.n {
                    let r2 = blk.r2[i];
                    if r2 < *s_tab {
                        continue;
                    }
                    // Beyond the table (outside the image unless the lens sees past 85 deg):
                    // the exact factor, NaN where the model rejects the angle.
                    let r = (r2 as f64).sqrt();
                    let th = r.atan();
                    g[i] = if th < *theta_max {
                        let t2 = th * th;
                        let pl =
                            1.0 + t2 * (poly[0] + t2 * (poly[1] + t2 * (poly[2] + t2 * poly[3])));
                        (th * pl / r) as f32
                    } else {
                        f32::NAN
                    };
                }
                for i in 0..BLOCK {
                    blk.px[i] = fx * g[i] * blk.px[i] + cx;
                    blk.py[i] = fy * g[i] * blk.py[i] + cy;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ftq_core::camera::reference_frame_camera;

    #[test]
    fn rejects_bad_events_and_votes_polarity() {
        let cam = AnyCamera::from_info(&reference_frame_camera()).unwrap();
        let mut b = EventFrameBuilder::new(cam);
        b.keep_votes(true);
        let ev = |t, x, y, p| Event {
            t_ns: t,
            x,
            y,
            polarity: p,
        };
        let f = b
            .build(
                &[
                    ev(0, 10, 10, true),
                    ev(1, 10, 10, true),
                    ev(2, 20, 5, false),
                ],
                2,
                None,
            )
            .unwrap();
        assert_eq!(b.votes()[10 * 376 + 10], 2.0);
        assert_eq!(b.votes()[5 * 376 + 20], -1.0);
        assert!(f.image.get(10, 10) > 128 && f.image.get(20, 5) < 128 && f.image.get(0, 0) == 128);
        assert!(b.build(&[ev(0, 400, 10, true)], 0, None).is_err());
        assert!(
            b.build(&[ev(5, 1, 1, true), ev(4, 1, 1, true)], 5, None)
                .is_err()
        );
        // Zero motion warps every event onto its own pixel (up to the bearing round trip).
        let m = WindowMotion {
            omega_c: Vector3::zeros(),
            velocity_c: None,
            depth_m: 2.0,
        };
        let g = b.build(&[ev(0, 100, 50, true)], 0, Some(&m)).unwrap();
        assert!((b.votes()[50 * 376 + 100] - 1.0).abs() < 1e-3);
        assert!(g.variance() > 0.0);
    }

    /// The fast warp (rotation nodes, bearing table, `f32` projection) against the `f64`
    /// reference at 20 rad/s (and a hard 60 rad/s, 20 ms window), on both reference cameras.
    #[test]
    fn fast_warp_matches_exact_warp() {
        use ftq_core::camera::reference_event_camera;
        use ftq_core::rng::Rng;
        for info in [reference_event_camera(), reference_frame_camera()] {
            let cam = AnyCamera::from_info(&info).unwrap();
            let b = EventFrameBuilder::new(cam);
            for (omega, vel, span_ns) in [
                (
                    Vector3::new(0.3, -0.2, 20.0),
                    Some(Vector3::new(0.5, 0.1, 0.0)),
                    5_000_000,
                ),
                (Vector3::new(12.0, -8.0, 4.0), None, 5_000_000),
                (
                    Vector3::new(30.0, 40.0, -30.0),
                    Some(Vector3::new(-1.0, 2.0, 0.5)),
                    20_000_000,
                ),
            ] {
                let m = WindowMotion {
                    omega_c: omega,
                    velocity_c: vel,
                    depth_m: 1.5,
                };
                let mut rng = Rng::new(3);
                let n = 4000;
                let ev: Vec<Event> = (0..n)
                    .map(|i| Event {
                        t_ns: (i as i64 * span_ns) / n as i64,
                        x: rng.below(info.width as u64) as u16,
                        y: rng.below(info.height as u64) as u16,
                        polarity: rng.chance(0.5),
                    })
                    .collect();
                let t_ref = span_ns;
                let fast = b.warp_positions(&ev, t_ref, &m);
                let (mut worst, mut both) = (0.0f64, 0);
                for (e, f) in ev.iter().zip(&fast) {
                    let exact = b.warp_exact(e, t_ref, &m);
                    // Inside the voting region both must agree on existence and position.
                    let inside = |p: [f64; 2]| {
                        p[0] >= 0.01
                            && p[1] >= 0.01
                            && p[0] < info.width as f64 - 1.01
                            && p[1] < info.height as f64 - 1.01
                    };
                    match (exact, f) {
                        (Some(x), Some(f)) => {
                            worst = worst.max((x[0] - f[0] as f64).hypot(x[1] - f[1] as f64));
                            both += 1;
                        }
                        (Some(x), None) => assert!(!inside(x), "fast path lost {e:?}"),
                        (None, Some(f)) => {
                            assert!(!inside([f[0] as f64, f[1] as f64]), "extra {e:?}")
                        }
                        (None, None) => {}
                    }
                }
                assert!(both > n / 4, "{both} events inside");
                eprintln!(
                    "{:?} omega {omega:?}: worst warp error {worst:.2e} px",
                    info.model
                );
                assert!(
                    worst < 0.01,
                    "{:?} omega {omega:?}: worst {worst} px",
                    info.model
                );
            }
        }
    }

    /// The AVX2 statistics kernel gives the scalar reference's sums bit for bit (sizes with
    /// and without partial blocks and lane tails; sparse, negative and zero votes).
    #[test]
    fn vote_stats_kernels_agree() {
        let mut rng = ftq_core::rng::Rng::new(5);
        for len in [0usize, 5, 8, 255, 256, 263, 89960, 90240] {
            let v: Vec<f32> = (0..len)
                .map(|_| {
                    if rng.chance(0.6) {
                        0.0
                    } else {
                        (rng.uniform() * 6.0 - 3.0) as f32
                    }
                })
                .collect();
            let s = vote_stats_scalar(&v);
            let f = vote_stats(&v);
            assert_eq!(
                (s.0.to_bits(), s.1.to_bits(), s.2.to_bits()),
                (f.0.to_bits(), f.1.to_bits(), f.2.to_bits()),
                "len {len}"
            );
            let nz = v.iter().filter(|&&x| x != 0.0).count();
            assert_eq!(s.2, nz as f64);
        }
    }

    /// Clearing the votes in the normalisation pass gives the same frames as keeping them
    /// (and clearing before the next build), also after a rejected build.
    #[test]
    fn consumed_and_kept_votes_give_the_same_frames() {
        let cam = AnyCamera::from_info(&reference_frame_camera()).unwrap();
        let (mut a, mut b) = (EventFrameBuilder::new(cam), EventFrameBuilder::new(cam));
        b.keep_votes(true);
        let mut rng = ftq_core::rng::Rng::new(9);
        let m = WindowMotion {
            omega_c: Vector3::new(0.2, -0.1, 20.0),
            velocity_c: Some(Vector3::new(0.3, 0.0, 0.1)),
            depth_m: 1.5,
        };
        for round in 0..4 {
            let ev: Vec<Event> = (0..3000)
                .map(|i| Event {
                    t_ns: i * 1000,
                    x: rng.below(376) as u16,
                    y: rng.below(240) as u16,
                    polarity: rng.chance(0.5),
                })
                .collect();
            let motion = (round % 2 == 0).then_some(&m);
            let (fa, fb) = (
                a.build(&ev, 3_000_000, motion).unwrap(),
                b.build(&ev, 3_000_000, motion).unwrap(),
            );
            assert_eq!(fa.image, fb.image);
            assert_eq!(fa.variance.to_bits(), fb.variance.to_bits());
            assert!(a.votes().iter().all(|&v| v == 0.0));
            assert!(b.votes().iter().any(|&v| v != 0.0));
            let bad = [Event {
                t_ns: 0,
                x: 999,
                y: 0,
                polarity: true,
            }];
            assert!(a.build(&bad, 0, None).is_err() && b.build(&bad, 0, None).is_err());
        }
    }
}
