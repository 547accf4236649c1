//! A digest of what the front-ends compute on a fixed input, to check that a speed change
//! leaves the results bit-identical: `cargo run --release -p ftq-frontends --example digest`.
//!
//! Inputs (deterministic): a EuRoC V1_01 image reduced to 376 x 240 and rotated by 0.35 rad
//! per frame about its centre (the in-plane part of a 17.5 rad/s spin at 50 Hz), fed to
//! [`FeatureTracker`] with that rotation as the gyro seed (warped KLT, forward-backward check,
//! RANSAC, re-detection); FAST on every frame; the OpenCV-compatible KLT between the first two
//! frames; motion-compensated event frames of seeded random events on both reference cameras.
//! Prints one FNV-1a hash per part.

use ftq_core::camera::{AnyCamera, reference_event_camera, reference_frame_camera};
use ftq_core::msg::Event;
use ftq_core::rng::Rng;
use ftq_frontends::GrayImage;
use ftq_frontends::event_frame::{EventFrameBuilder, WindowMotion};
use ftq_frontends::fast::detect;
use ftq_frontends::klt::{LkParams, track};
use ftq_frontends::pyramid::{KltPyramid, pyr_down};
use ftq_frontends::tracker::{FeatureTracker, TrackerParams};
use nalgebra::{Matrix3, Vector3};

struct Fnv(u64);

impl Fnv {
    fn eat(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }
    fn u64(&mut self, v: u64) {
        self.eat(&v.to_le_bytes());
    }
}

fn fnv() -> Fnv {
    Fnv(0xcbf2_9ce4_8422_2325)
}

fn main() {
    let dir = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/data/kimera_vio_euroc/MicroEurocDataset_V1_01/mav0/cam0/data"
    );
    let img = pyr_down(&GrayImage::load(format!("{dir}/1403715275212143104.png")).expect("image"));
    let info = reference_frame_camera();
    let cam = AnyCamera::from_info(&info).expect("camera");
    // Rotation about the optical axis, centred near the principal point.
    let (cx, cy) = (192.0, 125.0);
    let step = 0.35;
    let frames: Vec<GrayImage> = (0..12)
        .map(|k| img.rotated_about(step * k as f64, cx, cy))
        .collect();

    let mut h = fnv();
    for f in &frames {
        for c in detect(f, 18, true) {
            h.u64(((c.x as u64) << 40) | ((c.y as u64) << 20) | c.score as u64);
        }
    }
    println!("fast        {:016x}", h.0);

    let mut h = fnv();
    let mut tr = FeatureTracker::new(cam, TrackerParams::default()).expect("tracker");
    // Image rotation by +step about the optical axis: camera turned by -step about z.
    let r = Matrix3::new(
        step.cos(),
        -step.sin(),
        0.0,
        step.sin(),
        step.cos(),
        0.0,
        0.0,
        0.0,
        1.0,
    );
    let mut tracked = 0;
    for (k, f) in frames.iter().enumerate() {
        let o = tr
            .process(f, k as i64 * 20_000_000, (k > 0).then_some(&r))
            .expect("frame");
        for ob in &o.observations {
            h.u64(ob.track_id);
            h.u64(ob.px.x.to_bits());
            h.u64(ob.px.y.to_bits());
            h.u64(ob.length as u64);
        }
        tracked += o.stats.attempted - o.stats.lost_klt - o.stats.lost_fb - o.stats.lost_ransac;
    }
    println!("tracker     {:016x} ({tracked} tracks kept)", h.0);

    let mut h = fnv();
    let (p0, p1) = (
        KltPyramid::new(&frames[0], 3, 21, true),
        KltPyramid::new(&img.rotated_about(0.05, cx, cy), 3, 21, true),
    );
    let pts: Vec<[f32; 2]> = detect(&frames[0], 18, true)
        .iter()
        .map(|c| [c.x as f32, c.y as f32])
        .collect();
    for r in track(&p0, &p1, &pts, None, &LkParams::default()) {
        h.u64(r.pos[0].to_bits() as u64 | (r.pos[1].to_bits() as u64) << 32);
        h.u64(r.ok as u64 | (r.err.to_bits() as u64) << 1);
    }
    println!("klt_opencv  {:016x} ({} points)", h.0, pts.len());

    let mut h = fnv();
    for info in [reference_event_camera(), reference_frame_camera()] {
        let mut b = EventFrameBuilder::new(AnyCamera::from_info(&info).expect("camera"));
        let mut rng = Rng::new(4);
        for k in 0..4 {
            let ev: Vec<Event> = (0..15000)
                .map(|i| Event {
                    t_ns: i * 333,
                    x: rng.below(info.width as u64) as u16,
                    y: rng.below(info.height as u64) as u16,
                    polarity: rng.chance(0.5),
                })
                .collect();
            let m = WindowMotion {
                omega_c: Vector3::new(0.3, -0.2, 20.0 + k as f64),
                velocity_c: Some(Vector3::new(0.5, 0.1, 0.0)),
                depth_m: 1.5,
            };
            let f = b
                .build(&ev, 5_000_000, (k != 3).then_some(&m))
                .expect("event frame");
            h.eat(f.image.data());
            h.u64(f.variance.to_bits());
        }
    }
    println!("event_frame {:016x}", h.0);
}
