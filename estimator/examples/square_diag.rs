//! Replay the first seconds of one MCAP log through the estimator with several configurations
//! (the log is read once), and print per configuration the ATE (position + yaw aligned), the
//! Sim(3) scale error `|s - 1|`, the unaligned error, the tracking losses, the smoother's mean
//! work per update, and the unaligned position error every `--every` seconds (where a run goes
//! wrong); `--dump PREFIX` writes `PREFIX.<config index>.txt` with one line per 200 Hz estimate:
//! `t_ns`, estimated position, true position, true roll / pitch / yaw (rad):
//!
//! ```text
//! cargo run --release -p ftq-estimator --example square_diag -- LOG.mcap frames|events SECONDS [--sim-range] [--every S] [--dump PREFIX] CONFIG.toml|-...
//! ```
//!
//! `-` is the default configuration; `--sim-range` sets `height.p_rinb` to ftq-sim's range
//! sensor position (the logs do not carry it). One JSON line per configuration on stdout.
use ftq_estimator::build_estimator;
use ftq_estimator::replay::{ReplayOptions, gt_at, replay};

mod common;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 5 {
        return Err(
            "usage: square_diag LOG.mcap frames|events SECONDS [--sim-range] [--every S] [--dump PREFIX] CONFIG..."
                .into(),
        );
    }
    let frontend = args[2].parse()?;
    let duration: f64 = args[3].parse()?;
    let mut sim_range = false;
    let mut every = 0.0;
    let mut dump: Option<String> = None;
    let mut configs = Vec::new();
    let mut it = args[4..].iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--sim-range" => sim_range = true,
            "--every" => every = it.next().ok_or("--every needs a value")?.parse()?,
            "--dump" => dump = Some(it.next().ok_or("--dump needs a prefix")?.clone()),
            _ => configs.push(a.clone()),
        }
    }
    let streams = common::read_log(&args[1])?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build()?;
    for path in &configs {
        let cfg = common::config(path, frontend, sim_range)?;
        let est = build_estimator(&cfg, &streams)?;
        let opts = ReplayOptions {
            duration_s: Some(duration),
            ..ReplayOptions::default()
        };
        let rep = pool.install(|| replay(&streams, est, &opts))?;
        let (mut pe, mut pt) = (Vec::new(), Vec::new());
        let mut series = Vec::new();
        let t_first = rep.trajectory.first().map_or(0, |s| s.t_ns);
        let mut next = 0.0;
        for s in rep.trajectory.iter().step_by(10) {
            if let Some((p, _)) = gt_at(&streams.ground_truth, s.t_ns) {
                pe.push(s.p_BinW);
                pt.push(p);
                let t = (s.t_ns - t_first) as f64 * 1e-9;
                if every > 0.0 && t >= next {
                    let e = s.p_BinW - p;
                    series.push(format!("{t:.0}s:{:.2},{:.2},{:.2}", e.x, e.y, e.z));
                    next += every;
                }
            }
        }
        if let Some(dump) = &dump {
            let mut text = String::new();
            for s in &rep.trajectory {
                if let Some((p, q)) = gt_at(&streams.ground_truth, s.t_ns) {
                    let (r, pi, y) = q.euler_angles();
                    text += &format!(
                        "{} {} {} {} {} {} {} {r} {pi} {y}\n",
                        s.t_ns, s.p_BinW.x, s.p_BinW.y, s.p_BinW.z, p.x, p.y, p.z
                    );
                }
            }
            std::fs::write(
                format!(
                    "{dump}.{}.txt",
                    configs.iter().position(|c| c == path).unwrap_or(0)
                ),
                text,
            )?;
        }
        let scale = ftq_data::metrics::align::umeyama(&pe, &pt, true)
            .map(|a| (a.scale - 1.0).abs())
            .unwrap_or(f64::NAN);
        let w = rep.timing.vio.smoother_work;
        let t = rep.timing;
        eprintln!("\n== {path}\n{t}");
        if !series.is_empty() {
            eprintln!("error (est - truth, unaligned): {}", series.join(" "));
        }
        println!(
            "{}",
            serde_json::json!({
                "config": path,
                "ate_m": rep.score.map(|s| s.ate_m),
                "unaligned_m": rep.score.map(|s| s.ate_unaligned_m),
                "yaw_err_deg": rep.score.map(|s| s.yaw_err_deg),
                "scale_error": scale,
                "vio_poses": rep.stats.vio_poses,
                "frames": t.vio.frames,
                "tracking_losses": rep.stats.tracking_losses,
                "wall_s": t.wall_s,
                "mean_window_frames": w.mean(w.window_frames as f64),
                "mean_landmarks": w.mean(w.landmarks as f64),
                "mean_reprojection": w.mean(w.reprojection_factors as f64),
                "keyframe_fraction": w.mean(w.keyframes as f64),
                "backend_ms_per_frame": 1e3 * t.vio.smoother_s / t.vio.frames.max(1) as f64,
                "frontend_ms_per_frame": 1e3 * t.vio.frontend_s / t.vio.frames.max(1) as f64,
            })
        );
    }
    Ok(())
}
