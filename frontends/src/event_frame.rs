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
//! Speed (the events are processed in time-ordered blocks of at most 512, structure of arrays;
//! module `warp` has the math and the scalar reference, module `avx2` the kernels used when the
//! CPU has AVX2 + FMA, bit-identical to the reference):
//! - bearings come from a per-pixel table (`(x/z, y/z)` of `pi^-1`; unprojection is iterative);
//! - the plane at depth `Z` makes the warp a homography of the bearing,
//!   `X' ~ H(t) b`, `H(t) = R(t) + (v / Z) (t - t_ref) e3^T`; per block one exact
//!   `R_b = Exp(omega (t_b - t_ref))` at the block's middle time `t_b`, and an event at
//!   `t = t_b + d` (integer ns) uses the first-order `H0 + d H1` (`H1 = R_b [omega]x + (v/Z) e3^T`):
//!   15 fused multiply-adds per event (the former second-order expansion took 27 multiply-adds
//!   and two `f64` time conversions);
//! - **approximation and its bound**: the translation part is exact; the rotation drops
//!   `R_b (Exp(omega d) - I - d [omega]x)`, at most `theta^2 / 2` for `theta = |omega d|`, and
//!   blocks are cut so that `theta <= 2e-3` rad: at most `2e-6` rad, at most `1.4e-3` px for
//!   the cameras here (see module `warp`). With the `f32`
//!   arithmetic the fast warp agrees with the `f64` reference ([`EventFrameBuilder::warp_exact`],
//!   per-event `Exp`) to a median of `5e-5` px and at most `4e-4` px on the benchmark's events,
//!   the unit tests' (20 and 60 rad/s) and the real `ecd_slider_depth` events (tests
//!   `fast_warp_matches_exact_warp`, `warp_error_on_bench_and_real_events`, bound `0.01` px);
//! - projection is analytic in `f32` (radtan polynomial; for the equidistant fisheye the radial
//!   factor `theta_d(atan r) / r` is tabulated in `r^2` and interpolated linearly, two gathers);
//! - bilinear votes into an `f32` buffer, the two pixels of each footprint row added as one
//!   64-bit pair; the statistics take one pass over it (in `f32` lanes, summed in `f64` per 256
//!   pixels), then one pass normalises to bytes and clears the buffer (both AVX2 kernels);
//! - polarities become `+-1` by a sign-bit flip: the compiler had made the `if` a branch,
//!   mispredicted on half of the events.
//!
//! [`EventFrameBuilder::warp_exact`] is the `f64` reference warp of one event (per-event `Exp`,
//! iterative unprojection, exact projection).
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
mod warp;

use warp::{BLOCK, Block, BlockParams, Lens};

/// The CPU runs the AVX2 + FMA kernels.
fn simd_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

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
    /// Image bounds and the fast projection.
    lens: Lens,
    /// Scratch of one block of events.
    blk: Box<Block>,
    /// Use the AVX2 + FMA kernels (the CPU has them).
    simd: bool,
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
            lens: Lens::new(&cam, w, h),
            blk: Block::new(),
            simd: simd_available(),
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
        // One branch-free pass (largest coordinates, order); the error search only runs when
        // something is wrong.
        let (mut x_max, mut y_max, mut ordered) = (0u16, 0u16, true);
        let mut prev = events.first().map_or(0, |e| e.t_ns);
        for e in events {
            x_max = x_max.max(e.x);
            y_max = y_max.max(e.y);
            ordered &= e.t_ns >= prev;
            prev = e.t_ns;
        }
        if x_max as usize >= w || y_max as usize >= h || !ordered {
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
            // No event can land inside a sensor narrower than 2 pixels (bilinear region empty).
            Some(m) if !events.is_empty() && w >= 2 && h >= 2 => self.vote_warped(events, t_ref, m),
            Some(_) => {}
            _ => {
                for e in events {
                    self.votes[e.y as usize * w + e.x as usize] += polarity_sign(e.polarity);
                }
            }
        }
        let frame = self.finish(t_ref, events.len());
        self.dirty = self.keep_votes;
        Ok(frame)
    }

    /// The warped pixel of every event (fast path; `None` when it leaves the camera's domain or
    /// the image's bilinear-voting region `[0, w-1) x [0, h-1)`), for tests and diagnostics.
    pub fn warp_positions(
        &self,
        events: &[Event],
        t_ref: Nanos,
        motion: &WindowMotion,
    ) -> Vec<Option<[f32; 2]>> {
        self.warp_positions_with(events, t_ref, motion, self.simd)
    }

    /// [`EventFrameBuilder::warp_positions`] with the AVX2 kernel (`simd`, when the CPU has it)
    /// or the scalar reference.
    fn warp_positions_with(
        &self,
        events: &[Event],
        t_ref: Nanos,
        motion: &WindowMotion,
        simd: bool,
    ) -> Vec<Option<[f32; 2]>> {
        let mut out = Vec::with_capacity(events.len());
        let mut blk = Block::new();
        let mut lanes = [(0.0f32, 0.0f32, false); BLOCK];
        let lens = &self.lens;
        for_each_block(
            &self.rays,
            self.width,
            events,
            t_ref,
            motion,
            &mut blk,
            |bp, blk| {
                #[cfg(target_arch = "x86_64")]
                if simd {
                    // SAFETY: `simd` is only set when the CPU has AVX2 and FMA.
                    unsafe { avx2::positions(lens, bp, blk, &mut lanes) };
                    out.extend(
                        lanes[..blk.n]
                            .iter()
                            .map(|&(u, v, ok)| ok.then_some([u, v])),
                    );
                    return;
                }
                let _ = simd;
                out.extend((0..blk.n).map(|k| {
                    let (u, v, ok) = warp::warp_lane(lens, bp, blk, k);
                    ok.then_some([u, v])
                }));
            },
        );
        out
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

    /// Warp and vote: per block the footprints (AVX2 + FMA kernel when the CPU has them, else
    /// the scalar reference; the same bits) and their addition to the votes.
    fn vote_warped(&mut self, events: &[Event], t_ref: Nanos, m: &WindowMotion) {
        let simd = self.simd;
        let lens = &self.lens;
        let votes = &mut self.votes;
        for_each_block(
            &self.rays,
            self.width,
            events,
            t_ref,
            m,
            &mut self.blk,
            |bp, blk| {
                #[cfg(target_arch = "x86_64")]
                if simd {
                    // SAFETY: `simd` is only set when the CPU has AVX2 and FMA; the footprint
                    // indices are clamped to `lens.max_idx`, so the four pixels of each lie in
                    // the `w x h` vote buffer.
                    unsafe { avx2::footprints_and_votes(lens, bp, blk, votes) };
                    return;
                }
                let _ = simd;
                warp::footprints_scalar(lens, bp, blk);
                warp::scatter_scalar(lens, blk, votes);
            },
        );
    }

    /// Statistics (one pass, `f32` lanes summed into `f64` per block of 256 pixels) and 8-bit
    /// normalisation (clearing the votes unless they are kept); AVX2 kernels when the CPU has
    /// them (identical results).
    fn finish(&mut self, t_ns: Nanos, events: usize) -> EventFrame {
        let (s1, s2, n) = vote_stats(&self.votes);
        let total = self.votes.len() as f64;
        let variance = s2 / total - (s1 / total).powi(2);
        let sigma = if n > 0.0 { (s2 / n).sqrt() as f32 } else { 1.0 };
        let k = 127.0 / (3.0 * sigma.max(1e-6));
        let mut data = vec![0u8; self.votes.len()];
        normalise(&mut self.votes, k, !self.keep_votes, &mut data);
        EventFrame {
            t_ns,
            image: GrayImage::new(self.width, self.height, data).expect("sensor size"),
            events,
            variance,
        }
    }
}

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

/// Cut `events` into blocks (at most [`BLOCK`] events, rotation within
/// [`warp::BLOCK_HALF_ANGLE`] of the middle, shorter than [`warp::MAX_BLOCK_SPAN_NS`]), fill the
/// block's arrays (bearing, time from the middle, polarity) and hand each to `f` with its
/// homography terms.
fn for_each_block(
    rays: &[[f32; 2]],
    width: usize,
    events: &[Event],
    t_ref: Nanos,
    m: &WindowMotion,
    blk: &mut Block,
    mut f: impl FnMut(&BlockParams, &mut Block),
) {
    let wn = m.omega_c.norm();
    // Longest block (ns): the camera turns by at most 2 BLOCK_HALF_ANGLE within a block.
    let max_span = if wn > 0.0 {
        (2.0 * warp::BLOCK_HALF_ANGLE / wn * 1e9).min(warp::MAX_BLOCK_SPAN_NS as f64) as i64
    } else {
        warp::MAX_BLOCK_SPAN_NS
    };
    let vz = m.velocity_c.map_or(Vector3::zeros(), |v| v / m.depth_m);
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
        let bp = BlockParams::new(&m.omega_c, &vz, ns_to_s(t_b - t_ref));
        blk.n = evs.len();
        let lanes = blk.ray.iter_mut().zip(&mut blk.dt).zip(&mut blk.pol);
        for (e, ((ray, dt), pol)) in evs.iter().zip(lanes) {
            // NaN bearings (no unprojection) make the point NaN, which fails the front test.
            *ray = rays[e.y as usize * width + e.x as usize];
            // |t - t_b| <= MAX_BLOCK_SPAN_NS / 2: fits, and is exact in f32.
            *dt = (e.t_ns - t_b) as i32;
            *pol = polarity_sign(e.polarity);
        }
        f(&bp, blk);
        start = end;
    }
}

/// `out[i] = round(clamp(128 + k votes[i], 0, 255))` (ties to even), zeroing the votes when
/// `clear` (the lines are in cache once); AVX2 + FMA kernel when the CPU has it (identical
/// bytes).
fn normalise(votes: &mut [f32], k: f32, clear: bool, out: &mut [u8]) {
    #[cfg(target_arch = "x86_64")]
    {
        if simd_available() {
            // SAFETY: the CPU supports AVX2 and FMA (checked above).
            return unsafe { avx2::normalise(votes, k, clear, out) };
        }
    }
    normalise_scalar(votes, k, clear, out)
}

/// The scalar reference of [`normalise`].
fn normalise_scalar(votes: &mut [f32], k: f32, clear: bool, out: &mut [u8]) {
    for (v, o) in votes.iter_mut().zip(out.iter_mut()) {
        *o = normalise_px(*v, k);
        if clear {
            *v = 0.0;
        }
    }
}

/// One pixel of [`normalise`]: `v k + 128` fused, `min(., 255)` then `max(., 0)` (NaN: 255, as
/// the kernel), round to nearest (ties to even) by the `2^23` trick.
#[inline(always)]
#[allow(clippy::manual_clamp)] // min/max map NaN to 255 as the kernel (clamp would keep it)
fn normalise_px(v: f32, k: f32) -> u8 {
    round_u8(v.mul_add(k, 128.0).min(255.0).max(0.0))
}

/// `+1.0` for ON, `-1.0` for OFF events, by flipping the sign bit of `-1.0` (the compiler
/// turned the `if` into a branch, mispredicted on half of the random polarities).
#[inline(always)]
fn polarity_sign(on: bool) -> f32 {
    f32::from_bits(0xBF80_0000 ^ ((on as u32) << 31))
}

/// `v` in `[0, 255]` rounded to the nearest integer (ties to even).
#[inline(always)]
fn round_u8(v: f32) -> u8 {
    ((v + MAGIC).to_bits() & 0xFF) as u8
}

/// The real-data fixture shared with the integration tests.
#[cfg(test)]
#[path = "../tests/common/ecd.rs"]
mod ecd_fixture;

#[cfg(test)]
mod tests {
    use super::ecd_fixture as ecd;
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
                let mut errs = Vec::with_capacity(n);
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
                            let e = (x[0] - f[0] as f64).hypot(x[1] - f[1] as f64);
                            worst = worst.max(e);
                            errs.push(e);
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
                errs.sort_by(f64::total_cmp);
                eprintln!(
                    "{:?} omega {omega:?}: warp error median {:.2e} px, worst {worst:.2e} px",
                    info.model,
                    errs[errs.len() / 2]
                );
                assert!(
                    worst < 0.01,
                    "{:?} omega {omega:?}: worst {worst} px",
                    info.model
                );
            }
        }
    }

    /// `(median, max)` distance (px) between the fast and the `f64` reference warp over the
    /// events both place inside the image (at least a quarter of them).
    fn warp_error(
        b: &EventFrameBuilder,
        ev: &[Event],
        t_ref: Nanos,
        m: &WindowMotion,
    ) -> (f64, f64) {
        let fast = b.warp_positions(ev, t_ref, m);
        let mut errs: Vec<f64> = ev
            .iter()
            .zip(&fast)
            .filter_map(|(e, f)| {
                let x = b.warp_exact(e, t_ref, m)?;
                let f = (*f)?;
                Some((x[0] - f[0] as f64).hypot(x[1] - f[1] as f64))
            })
            .collect();
        assert!(
            errs.len() > ev.len() / 4,
            "{} of {} inside",
            errs.len(),
            ev.len()
        );
        errs.sort_by(f64::total_cmp);
        (errs[errs.len() / 2], errs[errs.len() - 1])
    }

    /// The warp error on the benchmark's events (15000 uniformly random events over 5 ms at
    /// 20 rad/s, `benches/event_frame.rs`) and on the real `ecd_slider_depth` events (the
    /// DAVIS240 calibration, the slider's translation as in `tests/real_data.rs`, and the same
    /// with a 20 rad/s rotation added).
    #[test]
    fn warp_error_on_bench_and_real_events() {
        use ftq_core::camera::reference_event_camera;
        let bench_motion = WindowMotion {
            omega_c: Vector3::new(0.3, -0.2, 20.0),
            velocity_c: Some(Vector3::new(0.5, 0.1, 0.0)),
            depth_m: 1.5,
        };
        for info in [reference_event_camera(), reference_frame_camera()] {
            let b = EventFrameBuilder::new(AnyCamera::from_info(&info).unwrap());
            let mut rng = ftq_core::rng::Rng::new(1);
            let n = 15000;
            let ev: Vec<Event> = (0..n)
                .map(|i| Event {
                    t_ns: (i as i64 * 5_000_000) / n as i64,
                    x: rng.below(info.width as u64) as u16,
                    y: rng.below(info.height as u64) as u16,
                    polarity: rng.chance(0.5),
                })
                .collect();
            let (med, max) = warp_error(&b, &ev, 5_000_000, &bench_motion);
            eprintln!(
                "bench events, {:?}: median {med:.2e} px, max {max:.2e} px",
                info.model
            );
            assert!(max < 0.01);
        }
        let ev = ecd::events();
        let cam = ecd::davis240();
        let b = EventFrameBuilder::new(cam);
        let slider = WindowMotion {
            omega_c: Vector3::zeros(),
            velocity_c: Some(Vector3::new(0.317, 0.0, 0.0)),
            depth_m: 1.0,
        };
        let spinning = WindowMotion {
            omega_c: Vector3::new(0.5, -1.0, 20.0),
            ..slider
        };
        for (name, m) in [("slider", slider), ("slider + 20 rad/s", spinning)] {
            let (mut med, mut max) = (0.0f64, 0.0f64);
            for end in (15000..=50000).step_by(5000) {
                let win = &ev[end - 15000..end];
                let (a, b) = warp_error(&b, win, win[win.len() - 1].t_ns, &m);
                med = med.max(a);
                max = max.max(b);
            }
            eprintln!("ecd_slider_depth, {name}: median <= {med:.2e} px, max {max:.2e} px");
            assert!(max < 0.01);
        }
    }

    /// The AVX2 + FMA warp kernel gives the scalar reference's positions and votes bit for bit
    /// (both cameras, slow and fast rotation, events off the image and past the fisheye table).
    #[test]
    fn warp_kernels_agree() {
        use ftq_core::camera::reference_event_camera;
        if !simd_available() {
            eprintln!("no AVX2 + FMA: only the scalar kernel runs here");
            return;
        }
        for info in [reference_event_camera(), reference_frame_camera()] {
            let cam = AnyCamera::from_info(&info).unwrap();
            let (mut a, mut b) = (EventFrameBuilder::new(cam), EventFrameBuilder::new(cam));
            b.simd = false;
            a.keep_votes(true);
            b.keep_votes(true);
            let mut rng = ftq_core::rng::Rng::new(11);
            for (omega, vel, span_ns, n) in [
                (
                    Vector3::new(0.3, -0.2, 20.0),
                    Some(Vector3::new(0.5, 0.1, 0.0)),
                    5_000_000,
                    15000,
                ),
                (Vector3::new(30.0, 40.0, -30.0), None, 20_000_000, 3001),
                (
                    Vector3::new(0.0, 0.0, 0.0),
                    Some(Vector3::new(0.0, 0.0, 2.0)),
                    1_000_000,
                    77,
                ),
            ] {
                let m = WindowMotion {
                    omega_c: omega,
                    velocity_c: vel,
                    depth_m: 1.5,
                };
                let ev: Vec<Event> = (0..n)
                    .map(|i| Event {
                        t_ns: (i as i64 * span_ns) / n as i64,
                        x: rng.below(info.width as u64) as u16,
                        y: rng.below(info.height as u64) as u16,
                        polarity: rng.chance(0.5),
                    })
                    .collect();
                let (pa, pb) = (
                    a.warp_positions_with(&ev, span_ns, &m, true),
                    a.warp_positions_with(&ev, span_ns, &m, false),
                );
                let bits = |p: &Option<[f32; 2]>| p.map(|q| q.map(f32::to_bits));
                assert!(pa.iter().zip(&pb).all(|(x, y)| bits(x) == bits(y)));
                let inside = pa.iter().filter(|p| p.is_some()).count();
                assert!(inside > n / 4 && inside < n, "{inside} of {n} inside");
                let (fa, fb) = (
                    a.build(&ev, span_ns, Some(&m)).unwrap(),
                    b.build(&ev, span_ns, Some(&m)).unwrap(),
                );
                assert!(
                    a.votes()
                        .iter()
                        .zip(b.votes())
                        .all(|(x, y)| x.to_bits() == y.to_bits())
                );
                assert_eq!(fa.image, fb.image);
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

    /// The AVX2 normalisation gives the scalar reference's bytes (saturation at both ends,
    /// ties, lengths with and without a tail) and clears the votes alike.
    #[test]
    fn normalise_kernels_agree() {
        let mut rng = ftq_core::rng::Rng::new(6);
        for len in [0usize, 7, 32, 33, 89960, 90240] {
            let v: Vec<f32> = (0..len)
                .map(|i| match i % 5 {
                    0 => 0.0,
                    1 => (rng.uniform() * 40.0 - 20.0) as f32,
                    2 => 0.5 + (rng.below(7) as f32 - 3.0),
                    _ => (rng.uniform() * 4.0 - 2.0) as f32,
                })
                .collect();
            for clear in [false, true] {
                let (mut va, mut vb) = (v.clone(), v.clone());
                let (mut oa, mut ob) = (vec![0u8; len], vec![0u8; len]);
                normalise(&mut va, 21.0, clear, &mut oa);
                normalise_scalar(&mut vb, 21.0, clear, &mut ob);
                assert_eq!(oa, ob, "len {len}");
                assert!(va.iter().zip(&vb).all(|(x, y)| x.to_bits() == y.to_bits()));
                assert_eq!(
                    va.iter().all(|&x| x == 0.0),
                    clear || v.iter().all(|&x| x == 0.0)
                );
            }
            // Spot values: 128 + 0.5 k rounds to even.
            let mut w = vec![0.5f32 / 21.0, -1e9, 1e9, 0.0];
            let mut o = vec![0u8; 4];
            normalise_scalar(&mut w, 21.0, false, &mut o);
            assert_eq!(o, [128, 0, 255, 128]);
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
