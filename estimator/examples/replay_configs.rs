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
use ftq_estimator::replay::{ReplayOptions, replay};
use ftq_estimator::{EstimatorConfig, build_estimator};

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
    let t0 = std::time::Instant::now();
    let log = ftq_data::read_mcap(&args[1], &Default::default())?;
    eprintln!("read {} in {:.1} s", args[1], t0.elapsed().as_secs_f64());
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    for path in configs {
        let mut cfg = if path == "-" {
            EstimatorConfig::default()
        } else {
            EstimatorConfig::from_toml_str(&std::fs::read_to_string(path)?)?
        };
        cfg.vio.frontend = frontend;
        if sim_range {
            cfg.height.p_rinb = ftq_sim::range::RangeParams::default().p_SinB;
        }
        let est = build_estimator(&cfg, &log.streams)?;
        let (rep, cpu) = pool.install(|| {
            let c0 = thread_cpu_s();
            let rep = replay(&log.streams, est, &ReplayOptions::default());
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
