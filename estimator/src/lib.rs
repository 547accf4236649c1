//! # ftq-estimator
//!
//! The onboard state estimator of Sun et al. (RA-L 2021, Fig. 2): standard and
//! rotation-corrected complementary filters for attitude, Kalman filters for height and
//! horizontal position/velocity, and the visual odometry interface fed by the front-end and the
//! sliding-window smoother, producing the 200 Hz estimate the controller uses.
//!
//! - [`lever_arm`]: the accelerometer model of eq. (15) and its inversion;
//! - [`cf`]: complementary filters (standard / rotation-corrected, eq. 15-16), VIO yaw fusion;
//! - [`kf`]: height (range) and horizontal (VIO) Kalman filters with Mahalanobis gating;
//! - [`dba`]: least-squares calibration of the IMU displacement `d_ba` from a log;
//! - [`vio`]: the visual-odometry contract ([`vio::VisualOdometry`]);
//! - [`pipeline`]: the VIO pipeline's configuration;
//! - [`estimator`]: [`Estimator`], the fusion with `push(&SensorMsg)` / `estimate_at(t)`;
//! - [`replay`]: run the estimator open loop over a recorded [`ftq_core::msg::Streams`] and
//!   score it against ground truth;
//! - [`timing`]: per-stage wall-clock times ([`StageTimes`]) and the real-time factor;
//! - [`config`]: [`EstimatorConfig`], the one serde configuration (unknown keys rejected).

pub mod cf;
pub mod config;
pub mod dba;
pub mod error;
pub mod estimator;
mod event_window;
pub mod kf;
pub mod lever_arm;
pub mod pipeline;
pub mod replay;
pub mod timing;
pub mod vio;

pub use cf::{CfConfig, CfMode, ComplementaryFilter};
pub use config::{EstimatorConfig, FrontendKind};
pub use dba::{DbaConfig, DbaEstimate, calibrate_dba};
pub use error::EstimatorError;
pub use estimator::{Estimator, EstimatorStats};
pub use timing::StageTimes;
pub use vio::{VioOutput, VioPose, VisualOdometry};

/// Build the estimator a configuration asks for, for the sensors of `streams`: with the VIO
/// pipeline on the frame camera (`vio.frontend = "frames"`) or the event camera (`"events"`)
/// when `vio.enabled`, without vision otherwise; the range sensor at the log's `body -> range`
/// mount (`streams.range_mount`) unless the configuration sets `height.p_rinb`
/// ([`EstimatorConfig::with_range_mount`]). Errors name what is missing.
pub fn build_estimator(
    cfg: &EstimatorConfig,
    streams: &ftq_core::msg::Streams,
) -> Result<Estimator, EstimatorError> {
    build_estimator_for(
        &cfg.with_range_mount(streams.range_mount),
        streams.camera.as_ref(),
        streams.event_camera.as_ref(),
    )
}

/// As [`build_estimator`], from the camera calibrations alone (what the closed loop has).
pub fn build_estimator_for(
    cfg: &EstimatorConfig,
    camera: Option<&ftq_core::msg::CameraInfo>,
    event_camera: Option<&ftq_core::msg::CameraInfo>,
) -> Result<Estimator, EstimatorError> {
    let est = Estimator::new(cfg.clone())?;
    if !cfg.vio.enabled {
        return Ok(est);
    }
    let (info, what) = match cfg.vio.frontend {
        FrontendKind::Frames => (camera, "frame camera"),
        FrontendKind::Events => (event_camera, "event camera"),
    };
    let info = info.ok_or_else(|| {
        EstimatorError::Vio(format!(
            "the log has no {what} calibration; choose the other front-end or set vio.enabled = false"
        ))
    })?;
    let vio = pipeline::VioPipeline::new(
        cfg.vio.clone(),
        info,
        nalgebra::Vector3::from(cfg.d_ba),
        nalgebra::Vector3::from(cfg.height.p_rinb),
    )
    .map_err(EstimatorError::Vio)?;
    Ok(est.with_vio(Box::new(vio)))
}
