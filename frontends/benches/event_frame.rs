//! Event-frame speed: 15000 events over 5 ms at 20 rad/s on the two reference cameras.
//!
//! - `compensated`: the motion-compensated frame (`EventFrameBuilder::build` with a motion),
//!   events spread uniformly over the sensor (every bearing read and vote a cache miss);
//! - `compensated_patch`: the same events folded into a 64 x 64 patch at the image centre
//!   (bearings and votes hot in cache), the same-run baseline that shows how much of
//!   `compensated` is memory traffic;
//! - `plain`: no compensation (each event votes at its own pixel), the baseline of the warp;
//! - `warp_positions`: the warp alone (no voting, no normalisation; collects a `Vec`);
//! - `empty`: no events: the statistics and normalisation passes over the vote buffer alone.
//!
//! 2026-12-14, 2 loaded cores (load 5-8), fastest of 100: compensated radtan 195 us, fisheye
//! 221 us (before the homography warp, same run of `benches/frontends.rs`: 304 / 324 us); plain
//! 82 us (114 us).

use ftq_core::camera::{AnyCamera, reference_event_camera, reference_frame_camera};
use ftq_core::msg::CameraInfo;
use ftq_core::msg::Event;
use ftq_core::rng::Rng;
use ftq_frontends::event_frame::{EventFrameBuilder, WindowMotion};
use nalgebra::Vector3;

fn main() {
    divan::main();
}

const CAMERAS: [&str; 2] = ["event_camera_fisheye", "frame_camera_radtan"];

fn camera(which: &str) -> CameraInfo {
    if which == "event_camera_fisheye" {
        reference_event_camera()
    } else {
        reference_frame_camera()
    }
}

/// 15000 uniformly random events over 5 ms.
fn random_events(w: u16, h: u16, n: usize) -> Vec<Event> {
    let mut rng = Rng::new(1);
    (0..n)
        .map(|i| Event {
            t_ns: (i as i64 * 5_000_000) / n as i64,
            x: rng.below(w as u64) as u16,
            y: rng.below(h as u64) as u16,
            polarity: rng.chance(0.5),
        })
        .collect()
}

fn motion() -> WindowMotion {
    WindowMotion {
        omega_c: Vector3::new(0.3, -0.2, 20.0),
        velocity_c: Some(Vector3::new(0.5, 0.1, 0.0)),
        depth_m: 1.5,
    }
}

fn setup(which: &str, patch: bool) -> (EventFrameBuilder, Vec<Event>) {
    let info = camera(which);
    let (w, h) = (info.width as u16, info.height as u16);
    let mut ev = random_events(w, h, 15000);
    if patch {
        for e in &mut ev {
            e.x = w / 2 - 32 + e.x % 64;
            e.y = h / 2 - 32 + e.y % 64;
        }
    }
    (
        EventFrameBuilder::new(AnyCamera::from_info(&info).unwrap()),
        ev,
    )
}

/// The motion-compensated frame of `setup(which, patch)`'s events.
fn bench_compensated(b: divan::Bencher, which: &str, patch: bool) {
    let (mut builder, ev) = setup(which, patch);
    let m = motion();
    b.bench_local(|| {
        builder
            .build(divan::black_box(&ev), 5_000_000, Some(&m))
            .unwrap()
            .events
    });
}

#[divan::bench(args = CAMERAS)]
fn compensated(b: divan::Bencher, which: &str) {
    bench_compensated(b, which, false);
}

#[divan::bench(args = CAMERAS)]
fn compensated_patch(b: divan::Bencher, which: &str) {
    bench_compensated(b, which, true);
}

#[divan::bench(args = CAMERAS)]
fn plain(b: divan::Bencher, which: &str) {
    let (mut builder, ev) = setup(which, false);
    b.bench_local(|| {
        builder
            .build(divan::black_box(&ev), 5_000_000, None)
            .unwrap()
            .events
    });
}

#[divan::bench(args = CAMERAS)]
fn warp_positions(b: divan::Bencher, which: &str) {
    let (builder, ev) = setup(which, false);
    let m = motion();
    b.bench_local(|| {
        builder
            .warp_positions(divan::black_box(&ev), 5_000_000, &m)
            .len()
    });
}

#[divan::bench(args = CAMERAS)]
fn empty(b: divan::Bencher, which: &str) {
    let (mut builder, _) = setup(which, false);
    b.bench_local(|| {
        builder
            .build(divan::black_box(&[]), 5_000_000, None)
            .unwrap()
            .events
    });
}
