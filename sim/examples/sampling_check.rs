//! Event counts of the default texture under a yaw spin for the uniform and adaptive schedules
//! at `max_px_per_sample` 4, 2, 1 and 0.5 (noise-free pixels): the sampling convergence behind
//! the fidelity report. Args: yaw rate (rad/s, default 20), span (ms, default 20), log-domain
//! texture (1, default) or the `ln` of the reflectance reads (0).
use ftq_sim::event_camera::{EventCameraParams, Sampling};
use ftq_sim::fidelity::{default_texture, event_run};

fn main() {
    let args: Vec<f64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("number"))
        .collect();
    let rate = args.first().copied().unwrap_or(20.0);
    let ms = args.get(1).copied().unwrap_or(20.0) as i64;
    let log_texture = args.get(2).is_none_or(|&v| v != 0.0);
    let tex = default_texture().expect("texture");
    println!("| schedule | max px/sample | samples (probe) | events |\n| --- | --- | --- | --- |");
    for sampling in [Sampling::Uniform, Sampling::Adaptive] {
        for px in [4.0, 2.0, 1.0, 0.5] {
            let p = EventCameraParams {
                sampling,
                max_px_per_sample: px,
                log_texture,
                ..EventCameraParams::noise_free()
            };
            let r = event_run(&tex, p, 500.0, rate, ms).expect("run");
            println!("| {sampling:?} | {px} | {} | {} |", r.samples, r.events);
        }
    }
}
