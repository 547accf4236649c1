//! CPU time of the frame camera's renderer alone (no noise, no auto-exposure): `frames` renders
//! of a fixed exposure at a yaw rate over the default ground at 2 m, and the CPU per
//! pixel-sample. Args: yaw rate (rad/s, default 22), exposure (ms, default 2), frames (default
//! 100). Prints the CPU time, the blur samples and a hash of the last frame (bit-identity).
use ftq_core::camera::reference_frame_camera;
use ftq_core::rng::Rng;
use ftq_sim::frame_camera::{FrameCamera, FrameCameraParams};
use ftq_sim::render::{BodyPose, PoseHistory};
use ftq_sim::world::{TextureSpec, World};
use nalgebra::{UnitQuaternion, Vector3};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let arg = |i: usize, d: f64| args.get(i).map(|s| s.parse().expect("number")).unwrap_or(d);
    let (rate, exp_ms, frames) = (arg(0, 22.0), arg(1, 2.0), arg(2, 100.0) as usize);
    let world = World::new(TextureSpec::default().build().expect("texture"), 500.0).expect("world");
    let mut h = PoseHistory::new(1_000_000_000);
    for k in 0..=100 {
        let t = k as f64 * 1e-3;
        h.push(BodyPose {
            t_ns: k * 1_000_000,
            p_BinW: Vector3::new(0.3, -0.2, 2.0),
            q_WB: UnitQuaternion::from_euler_angles(0.02, -0.03, rate * t),
        });
    }
    let mut cam = FrameCamera::new(
        &reference_frame_camera(),
        FrameCameraParams::default(),
        Rng::new(1),
    )
    .expect("camera");
    let cpu0 = ftq_core::time::process_cpu_s();
    let (mut samples, mut hash) = (0.0, 0u64);
    for f in 0..frames {
        // Exposures ending between 20 and 100 ms (different orientations).
        let t_end = 20_000_000 + (f as i64 % 80) * 1_000_000;
        let (img, st) = cam
            .render_reflectance(t_end, exp_ms * 1e-3, &h, &world)
            .expect("render");
        samples += st.mean_samples * img.len() as f64;
        hash = img.iter().fold(0xcbf2_9ce4_8422_2325, |a, v| {
            (a ^ v.to_bits() as u64).wrapping_mul(0x100_0000_01b3)
        });
    }
    let cpu = ftq_core::time::process_cpu_s() - cpu0;
    println!(
        "{frames} frames, {rate} rad/s, {exp_ms} ms: CPU {cpu:.3} s, {:.2} ns per pixel-sample ({:.1} samples per pixel), last frame hash {hash:016x}",
        cpu * 1e9 / samples,
        samples / (frames as f64 * 90240.0)
    );
}
