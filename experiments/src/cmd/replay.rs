//! `ftq replay LOG [--frontend frames|events] [--config FILE] [--out est.tum] [--json]`: run the
//! onboard estimator open loop over a recorded log and score it against the log's ground truth
//! (ATE after position + yaw alignment, via `ftq_data::metrics`). LOG is an ftq MCAP file, an
//! EuRoC folder (frames + IMU, no range), or a `Streams` JSON file.

use anyhow::{Context, Result, bail};
use clap::Args;
use ftq_core::msg::Streams;
use ftq_data::metrics::align::umeyama;
use ftq_data::metrics::{
    AlignMethod, AssocMethod, EvalOptions, LocalScaleOptions, associate, evaluate, local_scale,
};
use ftq_data::traj_files::Trajectory;
use ftq_estimator::replay::{ReplayOptions, replay};
use ftq_estimator::{EstimatorConfig, FrontendKind};
use std::path::{Path, PathBuf};

/// Replay a log through the estimator and report its accuracy.
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// Log: an ftq MCAP file, an EuRoC folder, or a Streams JSON file.
    pub log: PathBuf,
    /// Visual front-end (overrides the config's `vio.frontend`).
    #[arg(long)]
    pub frontend: Option<FrontendKind>,
    /// Estimator configuration (TOML or JSON; unknown keys are errors).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Write the 200 Hz estimate as a TUM trajectory.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Replay only the first SECONDS of the log.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Do not initialize the estimator from the first ground-truth pose.
    #[arg(long)]
    pub no_gt_init: bool,
    /// Print one JSON object (ate_m, local_scale, sim3_scale, yaw_err_deg, frames, tracking_losses, wall_s, ...).
    #[arg(long)]
    pub json: bool,
}

/// Load a recording: a directory is an EuRoC folder, `.json` a serialized `Streams`, anything
/// else an ftq MCAP log (a truncated log is read up to the damage, with a warning).
pub fn load_log(path: &Path) -> Result<Streams> {
    if path.is_dir() {
        return ftq_data::datasets::read_euroc(path, &Default::default())
            .with_context(|| format!("reading EuRoC folder {}", path.display()));
    }
    if !path.exists() {
        bail!("log {} does not exist", path.display());
    }
    if path.extension().is_some_and(|e| e == "json") {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let s: Streams = serde_json::from_str(&text)
            .with_context(|| format!("parsing {} as a Streams JSON", path.display()))?;
        s.validate()
            .with_context(|| format!("validating {}", path.display()))?;
        return Ok(s);
    }
    let log = ftq_data::read_mcap(path, &Default::default())
        .with_context(|| format!("reading MCAP log {}", path.display()))?;
    if log.report.end != ftq_data::LogEnd::Complete {
        eprintln!("warning: {}: {}", path.display(), log.report.end);
    }
    for issue in log.report.issues.iter().take(5) {
        eprintln!("warning: {}: {issue}", path.display());
    }
    Ok(log.streams)
}

/// An estimator configuration file (TOML, or JSON by its extension). Whether it sets the range
/// mount `height.p_rinb` is recorded in the configuration (`height.p_rinb_set`):
/// `ftq_estimator::build_estimator` then keeps it instead of the log's mount.
pub fn load_config(path: &Path) -> Result<EstimatorConfig> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let cfg = if path.extension().is_some_and(|e| e == "json") {
        EstimatorConfig::from_json_str(&text)
    } else {
        EstimatorConfig::from_toml_str(&text)
    }
    .with_context(|| format!("estimator config {}", path.display()))?;
    Ok(cfg)
}

pub fn run(a: ReplayArgs) -> Result<()> {
    let mut cfg = match &a.config {
        Some(p) => load_config(p)?,
        None => EstimatorConfig::default(),
    };
    if let Some(f) = a.frontend {
        cfg.vio.frontend = f;
    }
    let streams = load_log(&a.log)?;
    // the range mount: the log's, unless the config file sets it (in build_estimator)
    let est = ftq_estimator::build_estimator(&cfg, &streams)
        .with_context(|| format!("ftq replay {}: building the estimator", a.log.display()))?;
    let opts = ReplayOptions {
        init_from_ground_truth: !a.no_gt_init,
        duration_s: a.duration,
        ..ReplayOptions::default()
    };
    let rep =
        replay(&streams, est, &opts).with_context(|| format!("ftq replay {}", a.log.display()))?;
    let mut est_traj = Trajectory::default();
    for s in &rep.trajectory {
        est_traj.push(ftq_core::time::ns_to_s(s.t_ns), s.p_BinW, s.q_WB);
    }
    if let Some(out) = &a.out {
        std::fs::write(out, est_traj.to_tum_string())
            .with_context(|| format!("writing {}", out.display()))?;
    }
    let gt = Trajectory::from_ground_truth(&streams);
    let eval = if gt.is_empty() {
        None
    } else {
        let o = EvalOptions {
            align: AlignMethod::PosYaw,
            max_diff: 0.01,
            ..EvalOptions::default()
        };
        match evaluate(&gt, &est_traj, &o) {
            Ok(e) => Some(e),
            Err(e) => {
                eprintln!("warning: no ATE: {e}");
                None
            }
        }
    };
    let ate = eval.as_ref().map(|e| e.ate_trans.rmse);
    // The scale of one Sim(3) alignment over the whole log (as evo reports it; slow yaw drift
    // reads as scale here), and the local metric scale (median Sim(3) scale over 10 s windows),
    // both on the pairs `evaluate` associates (nearest stamp within 10 ms).
    let (ir, ie) = associate(&gt.t, &est_traj.t, 0.01, AssocMethod::Nearest);
    let (r, e) = (gt.select(&ir), est_traj.select(&ie));
    let sim3_scale = umeyama(&e.p, &r.p, true).ok().map(|a| a.scale);
    let local = local_scale(&r.t, &e.p, &r.p, &LocalScaleOptions::default()).ok();
    let score = rep.score;
    let vt = rep.vio_timings.unwrap_or_default();
    let out = serde_json::json!({
        "ate_m": ate,
        "sim3_scale": sim3_scale,
        "local_scale": local.map(|l| l.median),
        "yaw_err_deg": score.map(|s| s.yaw_err_deg),
        "yaw_err_max_deg": score.map(|s| s.yaw_err_max_deg),
        "tilt_err_deg": score.map(|s| s.tilt_err_deg),
        // Frame times the VIO processed: camera images, or event frames on the event front-end.
        "frames": rep.vio_timings.map_or(rep.stats.frames, |t| t.frames),
        "images": rep.stats.frames,
        "event_packets": rep.stats.event_packets,
        "vio_poses": rep.stats.vio_poses,
        "tracking_losses": rep.stats.tracking_losses,
        "ranges_rejected": rep.stats.ranges_rejected,
        "wall_s": rep.wall_s,
        "duration_s": rep.duration_s,
        "realtime_factor": rep.duration_s / rep.wall_s.max(1e-9),
        "filters_s": rep.stats.filters_s,
        "vio_s": rep.stats.vio_s,
        "frontend_s": vt.frontend_s,
        "triangulation_s": vt.triangulation_s,
        "smoother_s": vt.smoother_s,
    });
    if a.json {
        println!("{out}");
    } else {
        match ate {
            Some(x) => println!("ATE (position + yaw aligned): {x:.4} m"),
            None => println!("no ground truth in the log: no ATE"),
        }
        if let Some(l) = local {
            println!(
                "local scale (median Sim(3) over {} 10 s windows): {:.4} ({:+.2} %)",
                l.windows,
                l.median,
                100.0 * (l.median - 1.0)
            );
        }
        if let Some(k) = sim3_scale {
            println!("whole-log Sim(3) scale (slow yaw drift reads as scale): {k:.4}");
        }
        if let Some(s) = score {
            println!(
                "yaw error: rms {:.2} deg, max {:.2} deg; tilt error rms {:.2} deg",
                s.yaw_err_deg, s.yaw_err_max_deg, s.tilt_err_deg
            );
        }
        println!(
            "{} frames, {} event packets, {} VIO poses, {} tracking losses; {:.2} s wall for {:.2} s of log ({:.1}x real time)",
            rep.stats.frames,
            rep.stats.event_packets,
            rep.stats.vio_poses,
            rep.stats.tracking_losses,
            rep.wall_s,
            rep.duration_s,
            rep.duration_s / rep.wall_s.max(1e-9)
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn write(name: &str, text: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("ftq-replay-cfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    #[test]
    fn the_logs_range_mount_is_used_unless_the_config_file_sets_it() {
        let log = Some(Vector3::new(0.0, 0.0, -0.03));
        let cfg = load_config(&write("plain.toml", "[vio]\n")).unwrap();
        assert_eq!(cfg.with_range_mount(log).height.p_rinb, [0.0, 0.0, -0.03]);
        for (name, text) in [
            ("mount.toml", "[height]\np_rinb = [0.0, 0.0, -0.05]\n"),
            ("mount.json", r#"{"height": {"p_rinb": [0.0, 0.0, -0.05]}}"#),
        ] {
            let cfg = load_config(&write(name, text)).unwrap();
            assert_eq!(cfg.with_range_mount(log).height.p_rinb, [0.0, 0.0, -0.05]);
        }
    }
}
