//! Quick timing of the event camera under a yaw spin (prints events/s and the real-time factor).
//! Args: yaw rate (rad/s, default 20), lux (500), contrast threshold (0.2; a large one gives a
//! run without crossings, the cost of the sampling alone), `max_px_per_sample` (1).
use ftq_core::camera::reference_event_camera;
use ftq_core::rng::Rng;
use ftq_sim::event_camera::{EventCamera, EventCameraParams};
use ftq_sim::render::{BodyPose, PoseHistory};
use ftq_sim::world::{Texture, World};
use nalgebra::{UnitQuaternion, Vector3};

fn main() {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().unwrap())
        .collect();
    let (rate, lux) = (
        args.first().copied().unwrap_or(20.0),
        args.get(1).copied().unwrap_or(500.0),
    );
    let thr = args.get(2).copied().unwrap_or(0.2);
    let params = EventCameraParams {
        threshold_on: thr,
        threshold_off: thr,
        threshold_sigma: 0.15 * thr,
        max_px_per_sample: args.get(3).copied().unwrap_or(1.0),
        ..Default::default()
    };
    let tex = Texture::procedural(1, 2048, 0.005, 0.16).unwrap();
    let world = World::new(tex, lux).unwrap();
    let mut cam = EventCamera::new(&reference_event_camera(), params, Rng::new(1)).unwrap();
    let mut h = PoseHistory::new(1_000_000_000);
    let ms = 200;
    for k in 0..=ms {
        h.push(BodyPose {
            t_ns: k * 1_000_000,
            p_BinW: Vector3::new(0.3, -0.2, 2.0),
            q_WB: UnitQuaternion::from_euler_angles(0.0, 0.0, rate * k as f64 * 1e-3),
        });
    }
    cam.advance(0, &h, &world).unwrap();
    let t = std::time::Instant::now();
    let cpu0 = cpu_s();
    let (mut n, mut s, mut noise, mut ms_px, mut raw) = (0, 0, 0, 0.0, 0);
    for k in 1..=(ms / 5) {
        n += cam.advance(k * 5_000_000, &h, &world).unwrap().len();
        s += cam.last_stats().samples;
        noise += cam.last_stats().noise_events;
        raw += cam.last_stats().signal_events + cam.last_stats().noise_events;
        ms_px += cam.last_stats().mean_samples;
    }
    let el = t.elapsed().as_secs_f64();
    let cpu = cpu_s() - cpu0;
    let sim = ms as f64 * 1e-3;
    println!(
        "spin {rate} rad/s, {lux} lux, threshold {thr}: {:.2} Mev/s sim ({:.2} M raw crossings/s), noise {:.3} Hz/px, {} samples (mean per pixel {:.0}), wall {:.3} s for {sim} s -> {:.3}x real time, {:.1} ns/px-sample (wall, all cores); CPU {:.2} s -> {:.3}x real time per core",
        n as f64 / sim / 1e6,
        raw as f64 / sim / 1e6,
        noise as f64 / sim / (346.0 * 260.0),
        s,
        ms_px,
        el,
        sim / el,
        el / (ms_px * 346.0 * 260.0) * 1e9,
        cpu,
        sim / cpu
    );
}

fn cpu_s() -> f64 {
    ftq_core::time::process_cpu_s()
}
