//! Fingerprints of short event streams and rendered frames, to check that a change of the pixel
//! loops leaves the output bit-identical: prints an FNV-1a hash of every event `(t, x, y, p)` and
//! of the frame camera's reflectance image and captured 8-bit frames for a few fixed cases (bright / dark spin, a static
//! dark scene with noise, a packet whose start precedes the recorded trajectory).
//!
//! Run: `cargo run --release -p ftq-sim --example event_hash`.
use ftq_core::camera::{reference_event_camera, reference_frame_camera};
use ftq_core::msg::Event;
use ftq_core::rng::Rng;
use ftq_sim::event_camera::{EventCamera, EventCameraParams};
use ftq_sim::frame_camera::{FrameCamera, FrameCameraParams};
use ftq_sim::render::{BodyPose, PoseHistory};
use ftq_sim::world::{Texture, World};
use nalgebra::{UnitQuaternion, Vector3};

struct Fnv(u64);

impl Fnv {
    fn new() -> Self {
        Fnv(0xcbf2_9ce4_8422_2325)
    }
    fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 = (self.0 ^ x as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    fn event(&mut self, e: &Event) {
        self.bytes(&e.t_ns.to_le_bytes());
        self.bytes(&e.x.to_le_bytes());
        self.bytes(&e.y.to_le_bytes());
        self.bytes(&[e.polarity as u8]);
    }
}

/// Poses every ms from `from_ms` to `until_ms` of a yaw spin with a slight tilt and drift.
fn history(rate: f64, from_ms: i64, until_ms: i64) -> PoseHistory {
    let mut h = PoseHistory::new(10_000_000_000);
    for k in from_ms..=until_ms {
        let t = k as f64 * 1e-3;
        h.push(BodyPose {
            t_ns: k * 1_000_000,
            p_BinW: Vector3::new(0.3 + 0.2 * t, -0.2, 2.0 - 0.1 * t),
            q_WB: UnitQuaternion::from_euler_angles(0.12, -0.05, rate * t),
        });
    }
    h
}

fn events(name: &str, params: EventCameraParams, lux: f64, h: &PoseHistory, ms: i64) {
    let tex = Texture::procedural(4, 1024, 0.005, 0.16).unwrap();
    let world = World::new(tex, lux).unwrap();
    let mut cam = EventCamera::new(&reference_event_camera(), params, Rng::new(9)).unwrap();
    cam.advance(0, h, &world).unwrap();
    let mut f = Fnv::new();
    let mut n = 0;
    for k in 1..=(ms / 5) {
        for e in cam.advance(k * 5_000_000, h, &world).unwrap() {
            f.event(&e);
            n += 1;
        }
    }
    println!("{name}: {n} events, hash {:016x}", f.0);
}

fn main() {
    events(
        "spin 20 rad/s 500 lux",
        EventCameraParams::default(),
        500.0,
        &history(20.0, 0, 30),
        30,
    );
    events(
        "spin 20 rad/s 1 lux",
        EventCameraParams::default(),
        1.0,
        &history(20.0, 0, 30),
        30,
    );
    events(
        "static 1 lux noise",
        EventCameraParams::default(),
        1.0,
        &history(0.0, 0, 100),
        100,
    );
    events(
        "spin 10 rad/s, trajectory from 3 ms",
        EventCameraParams::noise_free(),
        500.0,
        &history(10.0, 3, 30),
        30,
    );
    let tex = Texture::procedural(2, 1024, 0.005, 0.16).unwrap();
    let world = World::new(tex, 500.0).unwrap();
    let mut cam = FrameCamera::new(
        &reference_frame_camera(),
        FrameCameraParams::default(),
        Rng::new(1),
    )
    .unwrap();
    let h = history(20.0, 0, 60);
    for (t_ms, exp) in [(20, 0.011), (45, 0.002)] {
        let (img, s) = cam
            .render_reflectance(t_ms * 1_000_000, exp, &h, &world)
            .unwrap();
        let mut f = Fnv::new();
        for v in &img {
            f.bytes(&v.to_le_bytes());
        }
        println!(
            "frame at {t_ms} ms, {exp} s: {} blur samples, hash {:016x}",
            s.blur_samples, f.0
        );
    }
    // Captured 8-bit frames (noise, auto-exposure) in bright light and in the dark, where the
    // dim pixels take the exact Poisson path.
    for lux in [500.0, 1.0] {
        let tex = Texture::procedural(2, 1024, 0.005, 0.16).unwrap();
        let world = World::new(tex, lux).unwrap();
        let mut cam = FrameCamera::new(
            &reference_frame_camera(),
            FrameCameraParams::default(),
            Rng::new(1),
        )
        .unwrap();
        let mut f = Fnv::new();
        for t_ms in [20, 40, 60] {
            let img = cam.capture(t_ms * 1_000_000, &h, &world).unwrap();
            f.bytes(&img.data);
        }
        println!("captured frames at {lux} lux: hash {:016x}", f.0);
    }
}
