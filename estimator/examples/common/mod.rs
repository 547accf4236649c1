//! What the estimator's diagnostic examples share: reading the log and building each run's
//! configuration.

use ftq_core::msg::Streams;
use ftq_estimator::{EstimatorConfig, FrontendKind};
use std::error::Error;

/// Read an MCAP log (once per example run), saying on stderr how long it took.
#[allow(dead_code)] // not every example that includes this module reads through it
pub fn read_log(path: &str) -> Result<Streams, Box<dyn Error>> {
    let t0 = std::time::Instant::now();
    let log = ftq_data::read_mcap(path, &Default::default())?;
    eprintln!("read {path} in {:.1} s", t0.elapsed().as_secs_f64());
    Ok(log.streams)
}

/// The configuration of one run: `-` is the default configuration, anything else a TOML file;
/// `vio.frontend` from the command line; with `sim_range`, `height.p_rinb` is ftq-sim's default
/// range-sensor position (for logs recorded before the mount was logged).
pub fn config(
    path: &str,
    frontend: FrontendKind,
    sim_range: bool,
) -> Result<EstimatorConfig, Box<dyn Error>> {
    let mut cfg = if path == "-" {
        EstimatorConfig::default()
    } else {
        EstimatorConfig::from_toml_str(&std::fs::read_to_string(path)?)?
    };
    cfg.vio.frontend = frontend;
    if sim_range {
        cfg.height.p_rinb = ftq_sim::range::RangeParams::default().p_SinB;
    }
    Ok(cfg)
}

/// The VIO pipeline of one run on the log `s`, on the camera of `cfg.vio.frontend` (an error when
/// the log has no such camera), for examples that wrap it to record what it outputs.
#[allow(dead_code)] // not every example that includes this module wraps the pipeline
pub fn vio_pipeline(
    cfg: &EstimatorConfig,
    s: &Streams,
) -> Result<ftq_estimator::pipeline::VioPipeline, Box<dyn Error>> {
    let info = match cfg.vio.frontend {
        FrontendKind::Frames => s.camera.as_ref(),
        FrontendKind::Events => s.event_camera.as_ref(),
    }
    .ok_or("the log has no camera for this front-end")?;
    Ok(ftq_estimator::pipeline::VioPipeline::new(
        cfg.vio.clone(),
        info,
        cfg.d_ba.into(),
        cfg.height.p_rinb.into(),
    )?)
}
