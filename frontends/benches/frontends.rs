//! Front-end speed on the paper's frame size (376 x 240) and event-frame size.
//!
//! Frames: two consecutive EuRoC V1_01 images reduced to 376 x 240 with `pyr_down`.
//! - `fast_376x240`: FAST-9, threshold 18, with NMS;
//! - `pyramid_376x240`: padded 2-level pyramid with Scharr derivatives, freshly allocated;
//! - `pyramid_376x240_rebuild`: the same into the buffers of an older pyramid;
//! - `pyramid_376x240_rebuild_warped`: what the tracker builds once per frame: the padded
//!   levels and their row pairs (no derivatives), in reused buffers;
//! - `klt_100_opencv` / `klt_100_warped`: 100 features, 2 levels, one direction;
//! - `frame_fast_klt_100`: what one frame costs: pyramid (rebuilt in reused buffers) + FAST +
//!   100-feature KLT;
//! - `tracker_frame`: the whole `FeatureTracker::process` (pyramid, KLT forward and backward,
//!   RANSAC, bookkeeping, re-detection when needed).
//! - `tracker_spin_22rad_s`: `FeatureTracker::process` as the estimator drives it on a spinning
//!   flight: frame `k` is the first rotated by `0.44 k` rad about the principal point (22 rad/s
//!   at 50 Hz) and the gyro seed carries that rotation, so every track takes the warped path,
//!   forward and backward; the tracker is reset after 16 frames (1 in 16 iterations only
//!   detects). Arguments: the default backward pass (`from_start`) and the one before
//!   2026-12-13 (`independent`, the baseline of the same run).
//! - `klt_100_warped_rot25deg`: what the estimator's spinning flights cost: the second frame is
//!   the first rotated by 25 deg about its centre (22 rad/s at 50 Hz), seeds carry that rotation
//!   as their affine map (the warped template path, not the identity shortcut) and a
//!   prediction 1 px off; the first frame's pyramid is built as the tracker builds it
//!   (`KltPyramid::new_warped`).
//! - `klt_100_warped_rot25deg_templates`: the same without iterations (the template build's
//!   share), with all seeds on one feature (`same`, cache-hot) as the baseline of `spread`.
//!
//! Event frames have their own bench, `benches/event_frame.rs`.

use ftq_core::camera::{AnyCamera, reference_frame_camera};
use ftq_frontends::GrayImage;
use ftq_frontends::fast::{BucketParams, detect, select_bucketed};
use ftq_frontends::klt::{LkParams, Seed, WarpedParams, track, track_warped};
use ftq_frontends::pyramid::{KltPyramid, pyr_down};
use ftq_frontends::tracker::{BackwardPass, FeatureTracker, TrackerParams};
use nalgebra::Matrix3;

fn main() {
    divan::main();
}

const DIR: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../shared/data/kimera_vio_euroc/MicroEurocDataset_V1_01/mav0/cam0/data"
);

fn frames() -> (GrayImage, GrayImage) {
    let a = GrayImage::load(format!("{DIR}/1403715275212143104.png")).unwrap();
    let b = GrayImage::load(format!("{DIR}/1403715275262142976.png")).unwrap();
    (pyr_down(&a), pyr_down(&b))
}

fn features(img: &GrayImage) -> Vec<[f32; 2]> {
    let c = detect(img, 18, true);
    select_bucketed(&c, img.width(), img.height(), &[], &BucketParams::default())
        .iter()
        .map(|c| [c.x as f32, c.y as f32])
        .collect()
}

/// Baseline for ratios: one pass summing the 376 x 240 pixels (memory-bound reference).
#[divan::bench]
fn baseline_sum_376x240(b: divan::Bencher) {
    let (img, _) = frames();
    b.bench(|| {
        divan::black_box(&img)
            .data()
            .iter()
            .map(|&v| v as u32)
            .sum::<u32>()
    });
}

#[divan::bench]
fn fast_376x240(b: divan::Bencher) {
    let (img, _) = frames();
    b.bench(|| detect(divan::black_box(&img), 18, true).len());
}

#[divan::bench]
fn pyramid_376x240(b: divan::Bencher) {
    let (img, _) = frames();
    b.bench(|| {
        KltPyramid::new(divan::black_box(&img), 1, 24, true)
            .levels
            .len()
    });
}

/// What the tracker does once per frame: rebuild the pyramid in the buffers of an older one.
#[divan::bench]
fn pyramid_376x240_rebuild(b: divan::Bencher) {
    let (img, other) = frames();
    let mut p = KltPyramid::new(&other, 1, 24, true);
    b.bench_local(|| {
        p.rebuild(divan::black_box(&img), 1, 24, true);
        p.levels.len()
    });
}

/// The tracker's pyramid: [`KltPyramid::rebuild_warped`] (row pairs instead of derivatives).
#[divan::bench]
fn pyramid_376x240_rebuild_warped(b: divan::Bencher) {
    let (img, other) = frames();
    let mut p = KltPyramid::new_warped(&other, 1, 24);
    b.bench_local(|| {
        p.rebuild_warped(divan::black_box(&img), 1, 24);
        p.levels.len()
    });
}

#[divan::bench]
fn klt_100_opencv(b: divan::Bencher) {
    let (i0, i1) = frames();
    let pts = features(&i0);
    assert_eq!(pts.len(), 100);
    let (p0, p1) = (
        KltPyramid::new(&i0, 1, 24, true),
        KltPyramid::new(&i1, 1, 24, true),
    );
    let params = LkParams {
        window: 24,
        max_level: 1,
        ..Default::default()
    };
    b.bench(|| track(&p0, &p1, divan::black_box(&pts), None, &params).len());
}

fn seeds(pts: &[[f32; 2]]) -> Vec<Seed> {
    pts.iter()
        .map(|p| Seed {
            prev: *p,
            predicted: *p,
            affine: [[1.0, 0.0], [0.0, 1.0]],
        })
        .collect()
}

#[divan::bench]
fn klt_100_warped(b: divan::Bencher) {
    let (i0, i1) = frames();
    let s = seeds(&features(&i0));
    let (p0, p1) = (
        KltPyramid::new(&i0, 1, 24, true),
        KltPyramid::new(&i1, 1, 24, true),
    );
    let params = WarpedParams::default();
    b.bench(|| track_warped(&p0, &p1, divan::black_box(&s), &params).len());
}

/// The spin between two frames: frame 0 and frame 0 rotated by 25 deg about the image centre,
/// their pyramids, and a seed per point of `pick(features)`, predicted by that rotation with a
/// (0.8, -0.6) px error left to converge from.
fn rotated_25deg(
    pick: impl FnOnce(Vec<[f32; 2]>) -> Vec<[f32; 2]>,
) -> (KltPyramid, KltPyramid, Vec<Seed>) {
    let (i0, _) = frames();
    let angle = 25f64.to_radians();
    let i1 = i0.rotated_about(
        angle,
        (i0.width() as f64 - 1.0) / 2.0,
        (i0.height() as f64 - 1.0) / 2.0,
    );
    let (w, h) = (i0.width() as f32, i0.height() as f32);
    let (cx, cy) = ((w - 1.0) / 2.0, (h - 1.0) / 2.0);
    let (c, s) = (angle.cos() as f32, angle.sin() as f32);
    let seeds: Vec<Seed> = pick(features(&i0))
        .into_iter()
        .map(|p| {
            let (dx, dy) = (p[0] - cx, p[1] - cy);
            Seed {
                prev: p,
                predicted: [cx + c * dx - s * dy + 0.8, cy + s * dx + c * dy - 0.6],
                affine: [[c, -s], [s, c]],
            }
        })
        .collect();
    // The template pyramid as the tracker builds it (row pairs, no derivatives).
    (
        KltPyramid::new_warped(&i0, 1, 24),
        KltPyramid::new(&i1, 1, 24, true),
        seeds,
    )
}

#[divan::bench]
fn klt_100_warped_rot25deg(b: divan::Bencher) {
    let (p0, p1, seeds) = rotated_25deg(|f| f);
    let params = WarpedParams::default();
    b.bench(|| track_warped(&p0, &p1, divan::black_box(&seeds), &params).len());
}

#[divan::bench]
fn frame_fast_klt_100(b: divan::Bencher) {
    let (i0, i1) = frames();
    let s = seeds(&features(&i0));
    let p0 = KltPyramid::new_warped(&i0, 1, 24);
    let params = WarpedParams::default();
    // The pyramid of the new frame reuses the buffers of the frame before the previous one,
    // as in `FeatureTracker::process` (row pairs, no derivatives).
    let mut p1 = KltPyramid::new_warped(&i0, 1, 24);
    b.bench_local(|| {
        p1.rebuild_warped(divan::black_box(&i1), 1, 24);
        let c = detect(&i1, 18, true).len();
        track_warped(&p0, &p1, &s, &params).len() + c
    });
}

#[divan::bench]
fn tracker_frame(b: divan::Bencher) {
    let (i0, i1) = frames();
    let cam = AnyCamera::from_info(&reference_frame_camera()).unwrap();
    let mut tr = FeatureTracker::new(cam, TrackerParams::default()).unwrap();
    let mut t = 0i64;
    tr.process(&i0, t, None).unwrap();
    let mut k = 0;
    b.bench_local(|| {
        k += 1;
        t += 20_000_000;
        let img = if k % 2 == 0 { &i0 } else { &i1 };
        tr.process(img, t, None).unwrap().observations.len()
    });
}

#[divan::bench(args = ["from_start", "independent"])]
fn tracker_spin_22rad_s(b: divan::Bencher, backward: &str) {
    let (i0, _) = frames();
    let step = 0.44f64;
    let (cx, cy) = (192.09, 124.72);
    let imgs: Vec<GrayImage> = (0..16)
        .map(|k| i0.rotated_about(step * k as f64, cx, cy))
        .collect();
    // Image rotation by +step about the optical axis: the camera turned by -step about z.
    let (c, s) = (step.cos(), step.sin());
    let r = Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0);
    let cam = AnyCamera::from_info(&reference_frame_camera()).unwrap();
    let params = TrackerParams {
        backward: if backward == "independent" {
            BackwardPass::Independent
        } else {
            BackwardPass::default()
        },
        ..TrackerParams::default()
    };
    let mut tr = FeatureTracker::new(cam, params).unwrap();
    let (mut k, mut t) = (0usize, 0i64);
    b.bench_local(|| {
        if k % imgs.len() == 0 {
            tr.reset();
        }
        let seed = (k % imgs.len() != 0).then_some(&r);
        let o = tr.process(&imgs[k % imgs.len()], t, seed).unwrap();
        k += 1;
        t += 20_000_000;
        o.observations.len()
    });
}

/// `klt_100_warped_rot25deg` with no iterations (`max_iters = 0`): the warped templates of both
/// levels, the eigenvalue test and level 0's final error, i.e. what the template build costs
/// out of the whole. `same` puts all 100 seeds on one feature (every read hot in L1), the
/// baseline for `spread` (the real features): equal times mean the build is not memory-bound.
#[divan::bench(args = ["spread", "same"])]
fn klt_100_warped_rot25deg_templates(b: divan::Bencher, which: &str) {
    let (p0, p1, seeds) = rotated_25deg(|f| {
        if which == "same" {
            vec![f[7]; f.len()]
        } else {
            f
        }
    });
    let params = WarpedParams {
        max_iters: 0,
        ..WarpedParams::default()
    };
    b.bench(|| track_warped(&p0, &p1, divan::black_box(&seeds), &params).len());
}
