//! The illuminance table of the fidelity report without the CLI: per environment illuminance,
//! the frame camera's auto-exposure, gain, mean DN and SNR in hover, and the event rate under a
//! 20 rad/s yaw and the noise rate of a static scene. Args: spin span (ms, default 20), static
//! span (ms, default 200).
//!
//! Run: `cargo run --release -p ftq-sim --example lux_table`.
use ftq_sim::fidelity::{default_texture, lux_row};

fn main() {
    let args: Vec<i64> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("ms"))
        .collect();
    let ms = args.first().copied().unwrap_or(20);
    let noise_ms = args.get(1).copied().unwrap_or(200);
    let tex = default_texture().expect("texture");
    println!("{}", ftq_sim::fidelity::LuxRow::MARKDOWN_HEADER);
    for lux in [500.0, 100.0, 50.0, 10.0, 1.0] {
        let r = lux_row(&tex, lux, 20.0, ms, noise_ms).expect("row");
        println!("{}", r.markdown_row());
    }
}
