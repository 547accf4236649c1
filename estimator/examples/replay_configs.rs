//! Replay one MCAP log through the estimator with several configurations (the log is read
//! once), single thread, and print per configuration the scores, the on-CPU time of the
//! replaying thread and the per-stage table of [`ftq_estimator::StageTimes`]:
//!
//! ```text
//! cargo run --release -p ftq-estimator --example replay_configs -- LOG.mcap frames|events [--sim-range] CONFIG.toml|-...
//! ```
//!
//! `-` is the default configuration. `--sim-range` sets `height.p_rinb` to the range-sensor
//! position of ftq-sim's default `RangeParams` (the position the simulated logs were recorded
//! with; the logs do not carry it). Every configuration gets `vio.frontend` from the second
//! argument. One JSON line per configuration goes to stdout, the stage tables to stderr.
use ftq_estimator::build_estimator;
use ftq_estimator::replay::{ReplayOptions, replay};

mod common;

/// On-CPU time of the calling thread (Linux schedstat, s).
fn thread_cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: f64 = s.split_whitespace().next()?.parse().ok()?;
    Some(ns * 1e-9)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 4 {
        return Err("usage: replay_configs LOG.mcap frames|events [--sim-range] CONFIG...".into());
    }
    let frontend = args[2].parse()?;
    let sim_range = args.iter().any(|a| a == "--sim-range");
    let configs: Vec<&String> = args[3..].iter().filter(|a| *a != "--sim-range").collect();
    let streams = common::read_log(&args[1])?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    for path in configs {
        let cfg = common::config(path, frontend, sim_range)?;
        let est = build_estimator(&cfg, &streams)?;
        let (rep, cpu) = pool.install(|| {
            let c0 = thread_cpu_s();
            let rep = replay(&streams, est, &ReplayOptions::default());
            (rep, thread_cpu_s().zip(c0).map(|(b, a)| b - a))
        });
        let rep = rep?;
        let t = rep.timing;
        eprintln!("\n== {path}\n{t}");
        println!(
            "{}",
            serde_json::json!({
                "config": path, "score": rep.score, "vio_poses": rep.stats.vio_poses,
                "tracking_losses": rep.stats.tracking_losses, "wall_s": t.wall_s, "cpu_s": cpu,
                "realtime_cpu": cpu.map(|c| t.sim_s / c),
                "backend_ms_per_frame": 1e3 * t.vio.smoother_s / t.vio.frames.max(1) as f64,
                "frontend_ms_per_frame": 1e3 * t.vio.frontend_s / t.vio.frames.max(1) as f64,
            })
        );
    }
    Ok(())
}
