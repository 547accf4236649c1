//! What the frame camera's nearest-level reads in blurred tiles (`blur_trilinear = false`, the
//! default) change against the trilinear reads (`blur_trilinear = true`, the renderer before):
//! the blur check (`omega R T` within 10 %) for both, and on 22 rad/s yaw frames at 2 m over the
//! default texture (exposures 2 / 5 / 11 ms at 500 / 200 / 91 lux, where auto-exposure picks them, noise on, the same random draws) the mean
//! absolute difference of the reflectance and of the DN, the mean DN of both and the per-pixel
//! blur samples.
//!
//! Run: `cargo run --release -p ftq-sim --example blur_filter_check`.
use ftq_core::camera::reference_frame_camera;
use ftq_core::rng::Rng;
use ftq_sim::fidelity::{blur_check_with, default_texture, yaw_history};
use ftq_sim::frame_camera::{FrameCamera, FrameCameraParams};
use ftq_sim::world::World;
use nalgebra::Vector3;

fn main() {
    let tri = FrameCameraParams {
        blur_trilinear: true,
        ..Default::default()
    };
    let near = FrameCameraParams::default();
    println!("blur check: omega (rad/s), T (ms), measured / expected - 1: trilinear, nearest");
    for (omega, t) in [(20.0, 0.011), (10.0, 0.008), (22.0, 0.002)] {
        let a = blur_check_with(&tri, omega, t, 0.5).expect("blur check");
        let b = blur_check_with(&near, omega, t, 0.5).expect("blur check");
        println!(
            "  {omega} {:.0}: {:+.2} %, {:+.2} % (samples {}, motion {:.1} px)",
            t * 1e3,
            100.0 * (a.measured_m / a.expected_m - 1.0),
            100.0 * (b.measured_m / b.expected_m - 1.0),
            b.samples,
            b.motion_px
        );
    }
    let tex = default_texture().expect("texture");
    let h = yaw_history(Vector3::new(0.3, -0.2, 2.0), 22.0, 100);
    println!(
        "22 rad/s frames: T (ms), mean |d refl| / mean refl, mean |d DN|, mean DN tri / near, mean samples"
    );
    for t in [0.002, 0.005, 0.011] {
        // The illuminance at which this exposure is auto-exposure's choice (mean ~100 DN).
        let world = World::new(tex.clone(), 500.0 * 0.002 / t).expect("world");
        let run = |p: &FrameCameraParams| {
            let p = FrameCameraParams {
                auto_exposure: false,
                fixed_exposure_s: t,
                ..p.clone()
            };
            let mut cam = FrameCamera::new(&reference_frame_camera(), p, Rng::new(7)).expect("cam");
            let (r, s) = cam
                .render_reflectance(60_000_000, t, &h, &world)
                .expect("render");
            let mut cam2 = cam.clone();
            let img = cam2.capture(60_000_000, &h, &world).expect("capture");
            (r, img.data, s)
        };
        let (ra, da, _) = run(&tri);
        let (rb, db, sb) = run(&near);
        let n = ra.len() as f64;
        let mean_r = ra.iter().map(|&v| v as f64).sum::<f64>() / n;
        let mad_r = ra
            .iter()
            .zip(&rb)
            .map(|(a, b)| (a - b).abs() as f64)
            .sum::<f64>()
            / n;
        let mad_dn = da
            .iter()
            .zip(&db)
            .map(|(&a, &b)| (a as f64 - b as f64).abs())
            .sum::<f64>()
            / n;
        let mean = |d: &[u8]| d.iter().map(|&v| v as f64).sum::<f64>() / n;
        println!(
            "  {:.0}: {:.4} ({:.2} %), {:.3} DN, {:.2} / {:.2}, {:.2}",
            t * 1e3,
            mad_r / mean_r,
            100.0 * mad_r / mean_r,
            mad_dn,
            mean(&da),
            mean(&db),
            sb.mean_samples
        );
    }
}
