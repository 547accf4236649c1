//! The VIO pipeline: front-end (frames or events) -> persistent tracks -> range triangulation on
//! the ground plane -> pose back-end, one camera-rate pose per frame.
//!
//! # Data flow per frame time
//!
//! 1. The front-end ([`ftq_frontends::frontend::Frontend`]; frames: every image; events: an
//!    event frame every `1 / event_frame_rate_hz` of event time from the newest
//!    `events_per_frame` events, found by bisection in the packet and read in place) gets the
//!    IMU samples since the previous call and the latest range, and returns tracked features
//!    with stable ids.
//! 2. The back-end (`vio.backend`): the default `smoother` adds the frame to the ftq-factors
//!    sliding window ([`default_smoother_config`]: solved at keyframes, at most at 5 Hz) and
//!    gives the frames between solves the motion-only pose below against its solved
//!    landmarks; `ground_pose` estimates every frame's body pose from the observations of
//!    tracks that already have a landmark ([`ground_pose_gn`]): the unknowns are the position and a yaw increment
//!    `x = (p_BinW, d_psi)`, roll and pitch are those of the fused prior (the complementary
//!    filter's, good to ~1 deg), so `R_WB = Exp(d_psi e_z) R_prior`. The residual of landmark `L`
//!    seen along the unit bearing `b` is the normalized-plane reprojection error
//!
//!    ```text
//!    l_C = R_WC^T (p_L - c),  c = p + R_WB p_CinB,  R_WC = R_WB R_BC
//!    r   = (l_x / l_z - b_x / b_z,  l_y / l_z - b_y / b_z)
//!    dr/dp     = P(l_C) (-R_WC^T)
//!    dr/dd_psi = P(l_C) R_WC^T (-e_z x (p_L - p))
//!    P(l)      = [1/l_z 0 -l_x/l_z^2; 0 1/l_z -l_y/l_z^2]
//!    ```
//!
//!    solved by Gauss-Newton with Huber weights and a weak prior towards the fused prediction;
//!    observations whose final error exceeds `outlier_px` lose their landmark.
//! 3. Persistent tracks (seen `persistent_after` frames) without a landmark are triangulated on
//!    the ground plane from the range ([`ftq_frontends::triangulation::triangulate_ground`],
//!    paper eq. 13) with the frame's pose.
//!
//! # Range-sensor lever arm
//!
//! The range sensor sits at `p_rinb` from the c.g. (`height.p_rinb`, body axes; ftq-sim's
//! default is 3 cm below) and measures the slant range `r` along `-z_B` from there, so the
//! ground is at `z_g = p_z + (R_WB p_rinb)_z - r R_33`. The `ground_pose` triangulation hands
//! ftq-frontends the equivalent range from the c.g. ([`range_from_body_origin`]). The smoother's
//! body is the IMU (at `d_ba`), so its range factor (`p_z + (R o)_z - h - l_z`, ftq-factors) and
//! its landmark initializer ([`ground_initializer`]) get the lever arm `o = p_rinb - d_ba`
//! ([`range_offset_in_imu`]; [`VioPipeline::smoother_config`] shows it). The lever arm comes
//! from the vehicle only: `vio.smoother.range_factor.offset_in_body` must be left unset.
//!
//! # Event frames and the fused velocity
//!
//! The event front-end keeps the newest `events_per_frame` events, whatever their age, and
//! warps them to the frame time with the gyro rate and, when it is given a velocity, the
//! translation flow `v (t - t_e) / Z`. With a velocity error `dv` the features of a window of
//! mean event age `tau` appear shifted by `dv tau / Z`; when `dv` changes, the back-end sees
//! the shift move and takes it for motion of the camera, which the fusion turns into more
//! velocity error: a loop with time constant ~`tau`. While the vehicle is slow (on the ground,
//! hovering before the failure) events are sparse and `tau` is long (15 000 events span
//! ~0.3 s at ~1000 events per 20 ms); the smoother back-end, which has no map to anchor it,
//! then drifted at up to 1.4 m/s (closed-loop square log, events: ATE 0.55 m, scale error
//! 16 %). When the vehicle moves fast, events are dense (15 000 in ~1.3 ms while spinning) and
//! the translation blur that compensation would remove is below 0.1 px. So by default
//! (`event_velocity_compensation = false`) the front-end compensates rotation only.
//!
//! A frame with fewer than `min_inliers` supported observations gives no pose; after
//! `max_failed_frames` such frames the pipeline reports [`VioOutput::Lost`], drops its landmarks
//! and front-end tracks, and re-initializes from the fused prior (so the world frame continues).
//! Nothing here panics on bad input: a front-end error is a failed frame.
//!
//! Every stage is timed ([`VioPipeline::timing`], [`crate::timing`]); per-frame buffers are
//! reused, so a warm pipeline allocates only what the front-end and the smoother allocate.
//!
//! The sliding-window factor-graph smoother of ftq-factors replaces step 2 when it is available;
//! this per-frame back-end is its fast, always-available counterpart (no IMU factors: the IMU
//! enters through the fused prior).

use crate::config::FrontendKind;
use crate::event_window::EventWindow;
use crate::timing::Lap;
use crate::vio::{VioOutput, VioPose, VioTimings, VisualOdometry};
use ftq_core::camera::Extrinsic;
use ftq_core::msg::{CameraInfo, Event, EventPacket, Image, ImuSample, RangeSample, StateEstimate};
use ftq_core::time::{Nanos, ns_to_s, s_to_ns};
use ftq_frontends::frontend::{
    EventCount, EventFrontend, EventFrontendParams, FrameFrontend, Frontend, FrontendInput,
};
use ftq_frontends::tracker::{FrameObservations, TrackerParams};
use ftq_frontends::triangulation::triangulate_ground;
use nalgebra::{Matrix2x4, Matrix3, Matrix4, UnitQuaternion, Vector2, Vector3, Vector4};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Which pose back-end the pipeline runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BackendKind {
    /// Per-frame Gauss-Newton on position + yaw against the ground-plane landmarks (the
    /// default until 2026-12-14; cheaper, less accurate on the square logs).
    GroundPose,
    /// The ftq-factors keyframe sliding-window smoother (IMU, reprojection, range factors),
    /// solved at 5 Hz with motion-only poses in between ([`default_smoother_config`]). The
    /// default.
    Smoother,
}

/// The pose the `smoother` back-end reports for a frame it adds without a window solve
/// (`vio.smoother.solve = "keyframes"`, non-keyframes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum UnsolvedPose {
    /// Motion-only Gauss-Newton (the `ground_pose` solve: position + yaw, Huber, outliers
    /// removed) against the smoother's solved landmarks, seeded from the smoother's IMU
    /// prediction of the frame (its roll / pitch and world, so that pose and map agree).
    #[default]
    MotionOnly,
    /// The smoother's IMU prediction from the previous frame, unchanged (no vision; needs
    /// `vio.min_inliers` observations of solved landmarks to count as tracked).
    Prediction,
}

/// VIO pipeline configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VioConfig {
    /// Pose back-end. Default `smoother`.
    pub backend: BackendKind,
    /// Configuration of the sliding-window smoother (`backend = "smoother"`): window, solver,
    /// every factor weight, `range_factor.enabled` for the range ablation. Keys left out take
    /// the estimator's defaults ([`default_smoother_config`]), not ftq-factors' own.
    #[serde(deserialize_with = "smoother_over_defaults")]
    pub smoother: ftq_factors::smoother::SmootherConfig,
    /// With `backend = "smoother"` and `vio.smoother.solve = "keyframes"`: the pose of a frame
    /// the smoother adds without solving its window. Default `motion_only`.
    pub unsolved_pose: UnsolvedPose,
    /// Run the VIO at all (off: attitude from the CF, height from range, horizontal dead
    /// reckoning only).
    pub enabled: bool,
    /// Frame or event front-end.
    pub frontend: FrontendKind,
    /// Consecutive frames without a pose after which tracking is declared lost.
    pub max_failed_frames: u32,
    /// Fewest supported observations for a pose.
    pub min_inliers: usize,
    /// Reprojection error (px, converted to the normalized plane with the camera's focal
    /// length) beyond which an observation is an outlier and loses its landmark.
    pub outlier_px: f64,
    /// Huber threshold of the reprojection residual (px).
    pub huber_px: f64,
    /// Prior standard deviations of the pose towards the fused prediction (m, rad).
    pub prior_sigma_p_m: f64,
    pub prior_sigma_yaw_rad: f64,
    /// Gauss-Newton iterations.
    pub iterations: usize,
    /// Landmarks kept at most (oldest unobserved dropped first).
    pub max_landmarks: usize,
    /// Event frames per second of event time (event front-end).
    pub event_frame_rate_hz: f64,
    /// Events per event frame (paper: 15000 bright, 6000 dark).
    pub events_per_frame: usize,
    /// Give the event front-end the fused body velocity for the translation part of the
    /// motion compensation of event frames. Default false: the compensation is then rotation
    /// only (module docs, "Event frames and the fused velocity"): a velocity error `dv`
    /// shifts the features of a window of mean event age `tau` by `dv tau / Z`, which the
    /// back-end reads as motion and feeds back into the fused velocity, an unstable loop when
    /// events are sparse (hovering or on the ground: 15000 events span 0.3 s).
    pub event_velocity_compensation: bool,
    /// Range readings older than this are not used for triangulation (s).
    pub max_range_age_s: f64,
    /// Use the range for triangulation (the range factor of the paper's back-end).
    pub use_range: bool,
    /// Depth (m) along the ray at which a landmark is placed when there is no range (no-range
    /// logs such as EuRoC; the pose back-end then gives a VO of unknown scale).
    pub default_depth_m: f64,
    /// FAST threshold of the tracker.
    pub fast_threshold: u8,
    /// Track length after which a track is persistent.
    pub persistent_after: u32,
    /// KLT window per pyramid level (px, level 0 first; paper: 24, 16).
    pub klt_windows: Vec<usize>,
    /// KLT iterations per level.
    pub klt_max_iters: usize,
    /// Feature cap of the detector (paper: 100).
    pub max_features: usize,
    /// Re-detect when fewer tracks survive.
    pub redetect_below: usize,
    /// Start each track's KLT search at its gyro prediction plus its residual flow of the
    /// last frame (new tracks: the median of the others'); `false`: at the gyro prediction
    /// alone (ftq-frontends `TrackerParams::flow_prior`). Default true.
    pub flow_prior: bool,
    /// A track whose previous search ended within this distance (px) of its seed is tracked on
    /// pyramid level 0 only (again on all levels when that fails or ends more than twice this
    /// far from the seed); 0 turns it off: every track on all levels (ftq-frontends
    /// `TrackerParams::coarse_on_demand_px`). Default 1.0.
    pub coarse_on_demand_px: f64,
    /// A persistent track whose forward result lies within this distance (px) of its seed is
    /// kept without the forward-backward check; 0 turns it off: every track is checked
    /// (ftq-frontends `TrackerParams::fb_skip_below_px`). Default 0.3.
    pub fb_skip_below_px: f64,
}

impl Default for VioConfig {
    fn default() -> Self {
        VioConfig {
            backend: BackendKind::Smoother,
            smoother: default_smoother_config(),
            unsolved_pose: UnsolvedPose::MotionOnly,
            enabled: true,
            frontend: FrontendKind::Frames,
            max_failed_frames: 5,
            min_inliers: 8,
            outlier_px: 3.0,
            huber_px: 1.5,
            prior_sigma_p_m: 0.5,
            prior_sigma_yaw_rad: 0.3,
            iterations: 5,
            max_landmarks: 400,
            event_frame_rate_hz: 50.0,
            events_per_frame: 15000,
            event_velocity_compensation: false,
            max_range_age_s: 0.1,
            use_range: true,
            default_depth_m: 2.0,
            fast_threshold: 18,
            persistent_after: 3,
            klt_windows: vec![24, 16],
            klt_max_iters: 30,
            max_features: 100,
            redetect_below: 70,
            flow_prior: true,
            coarse_on_demand_px: 1.0,
            fb_skip_below_px: 0.3,
        }
    }
}

/// The smoother settings of the estimator: ftq-factors' defaults (the paper's window of 10
/// keyframes, dogleg with the Schur complement, range weight 10) except for what they cost per
/// frame, chosen on the 30 s spinning-hover replays (estimator README, "Smoother cost"):
/// - `solver.max_iterations = 2` (ftq-factors: 3): the window is warm-started from the previous
///   solve and the IMU prediction and every state is refined at each of the ~11 frames it
///   spends in the window, so the third step did not lower the ATE (one step did on the frame
///   logs, but not on the event log);
/// - `window.recent_frames = 1` (3): one non-keyframe besides the keyframes (the newest frame);
/// - `range_factor.max_landmarks_per_frame = 10` (all, ~75): a frame's one range reading enters
///   as 10 range-height residuals instead of one per observed landmark: the same height
///   constraint, counted fewer times (lower ATE on both frame logs);
/// - `solve = "keyframes"` (`every_frame`): the window is solved only when the new frame is a
///   keyframe (38 % of the frames on the square logs) or after 4 unsolved frames; the frames
///   in between get the motion-only pose of [`UnsolvedPose`] (`vio.unsolved_pose`). On the
///   four square logs and the 30 s spinning hover this was as accurate or more (ATE 0.061 /
///   0.086 / 0.038 / 0.039 / 0.0088 m against 0.061 / 0.090 / 0.055 / 0.055 / 0.0122 m) at
///   0.3-0.46 instead of 1.0-1.35 ms on-CPU per frame (estimator README, "Solving at
///   keyframes");
/// - `min_solve_interval_frames = 10`, `max_unsolved_frames = 9` (1 and 4): with these two
///   defaults the window is solved at every 10th frame (5 Hz at 50 Hz), keyframe or not: a
///   keyframe waits until 10 frames have passed since the last solve, and the 10th frame is
///   solved anyway after 9 unsolved ones. The one exception is the rescue: a frame that sees
///   fewer than `keyframe.min_tracked` solved landmarks (after the start or a loss) is solved
///   at once. Keyframe selection still decides which frames stay in the window. The
///   motion-only poses in between carry the trajectory. (`SmootherConfig::validate` rejects
///   `min_solve_interval_frames > max_unsolved_frames + 1`, which could never act.) On the
///   two frame square logs and the 30 s frame hover: ATE 0.0589 / 0.0773 / 0.0079 m against
///   0.0598 / 0.0846 / 0.0081 m with every keyframe solved, back-end on-CPU 0.13-0.16 instead
///   of 0.36-0.41 ms per frame (estimator README, "Solving at 5 Hz").
pub fn default_smoother_config() -> ftq_factors::smoother::SmootherConfig {
    let mut c = ftq_factors::smoother::SmootherConfig {
        solve: ftq_factors::smoother::SolveSchedule::Keyframes,
        min_solve_interval_frames: 10,
        max_unsolved_frames: 9,
        ..Default::default()
    };
    c.solver.max_iterations = 2;
    c.window.recent_frames = 1;
    c.range_factor.max_landmarks_per_frame = 10;
    c
}

/// Deserialize `vio.smoother` over [`default_smoother_config`]: the given keys replace the
/// defaults' (tables merged key by key), unknown keys stay errors.
fn smoother_over_defaults<'de, D>(d: D) -> Result<ftq_factors::smoother::SmootherConfig, D::Error>
where
    D: serde::Deserializer<'de>,
{
    use serde::de::Error;
    fn merge(base: &mut serde_json::Value, over: serde_json::Value) {
        match (base, over) {
            (serde_json::Value::Object(b), serde_json::Value::Object(o)) => {
                for (k, v) in o {
                    match b.get_mut(&k) {
                        Some(bv) => merge(bv, v),
                        None => {
                            b.insert(k, v);
                        }
                    }
                }
            }
            (b, o) => *b = o,
        }
    }
    let given = serde_json::Value::deserialize(d)?;
    let mut base = serde_json::to_value(default_smoother_config()).map_err(D::Error::custom)?;
    merge(&mut base, given);
    serde_json::from_value(base).map_err(|e| D::Error::custom(format!("vio.smoother: {e}")))
}

impl VioConfig {
    /// The front-end tracker's settings: ftq-frontends' defaults with this section's tracker
    /// keys (`fast_threshold`, `persistent_after`, `redetect_below`, `max_features`,
    /// `klt_windows`, `klt_max_iters`, `flow_prior`, `coarse_on_demand_px`,
    /// `fb_skip_below_px`; a distance of 0 is `None`, off). Meaningful after [`Self::validate`].
    pub fn tracker_params(&self) -> TrackerParams {
        let defaults = TrackerParams::default();
        let off_at_zero = |v: f64| (v != 0.0).then_some(v);
        TrackerParams {
            fast_threshold: self.fast_threshold,
            persistent_after: self.persistent_after,
            redetect_below: self.redetect_below,
            bucket: ftq_frontends::fast::BucketParams {
                max_features: self.max_features,
                ..defaults.bucket
            },
            klt: ftq_frontends::klt::WarpedParams {
                windows: self.klt_windows.clone(),
                max_level: self.klt_windows.len().saturating_sub(1),
                max_iters: self.klt_max_iters,
                ..defaults.klt.clone()
            },
            flow_prior: self.flow_prior,
            coarse_on_demand_px: off_at_zero(self.coarse_on_demand_px),
            fb_skip_below_px: off_at_zero(self.fb_skip_below_px),
            ..defaults
        }
    }

    /// Check the values.
    pub fn validate(&self) -> Result<(), String> {
        if self.max_failed_frames == 0 {
            return Err("vio.max_failed_frames must be >= 1".into());
        }
        if self.min_inliers < 3 {
            return Err("vio.min_inliers must be >= 3 (4 unknowns with the prior)".into());
        }
        let pos = [
            ("vio.outlier_px", self.outlier_px),
            ("vio.huber_px", self.huber_px),
            ("vio.prior_sigma_p_m", self.prior_sigma_p_m),
            ("vio.prior_sigma_yaw_rad", self.prior_sigma_yaw_rad),
            ("vio.event_frame_rate_hz", self.event_frame_rate_hz),
            ("vio.max_range_age_s", self.max_range_age_s),
            ("vio.default_depth_m", self.default_depth_m),
        ];
        for (n, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{n} must be finite and > 0, got {v}"));
            }
        }
        for (n, v) in [
            ("vio.coarse_on_demand_px", self.coarse_on_demand_px),
            ("vio.fb_skip_below_px", self.fb_skip_below_px),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{n} must be finite and >= 0 (0: off), got {v}"));
            }
        }
        if self.klt_windows.is_empty() || self.klt_windows.iter().any(|w| *w < 5 || *w > 64) {
            return Err(format!(
                "vio.klt_windows must be 1..=4 windows of 5..=64 px, got {:?}",
                self.klt_windows
            ));
        }
        if self.klt_windows.len() > 4 || self.klt_max_iters == 0 || self.max_features == 0 {
            return Err("vio.klt_windows (<= 4 levels), vio.klt_max_iters and vio.max_features must be >= 1".into());
        }
        // the smoother is built lazily at the first frame: a bad table must fail here, at load
        self.smoother.validate().map_err(|e| match e {
            ftq_factors::smoother::SmootherError::Config(m) => format!("vio.smoother.{m}"),
            e => format!("vio.smoother: {e}"),
        })?;
        if self.smoother.range_factor.offset_in_body != [0.0; 3] {
            return Err(format!(
                "vio.smoother.range_factor.offset_in_body is derived from the vehicle (height.p_rinb - d_ba); \
                 leave it unset and set height.p_rinb instead (got {:?})",
                self.smoother.range_factor.offset_in_body
            ));
        }
        if self.events_per_frame == 0 || self.iterations == 0 || self.max_landmarks == 0 {
            return Err(
                "vio.events_per_frame, vio.iterations and vio.max_landmarks must be >= 1".into(),
            );
        }
        Ok(())
    }
}

/// One landmark on the ground.
#[derive(Debug, Clone, Copy)]
struct Landmark {
    p: Vector3<f64>,
    last_seen: u64,
}

/// One bearing-landmark pair for the pose solve.
#[derive(Debug, Clone, Copy)]
pub struct PoseObs {
    pub p_l: Vector3<f64>,
    pub bearing: Vector3<f64>,
}

/// Residual (normalized plane) and its 2x4 Jacobian w.r.t. `(p, d_psi)` at `d_psi = 0`.
#[allow(non_snake_case)]
pub fn reprojection_residual(
    o: &PoseObs,
    p: &Vector3<f64>,
    R_WB: &Matrix3<f64>,
    ext: &Extrinsic,
) -> Option<(Vector2<f64>, Matrix2x4<f64>)> {
    PoseFrame::new(p, R_WB, ext).residual(o)
}

/// The per-pose part of [`reprojection_residual`], computed once per Gauss-Newton iteration:
/// `R_WC^T` and the camera centre `c`.
struct PoseFrame {
    p: Vector3<f64>,
    r_cw: Matrix3<f64>,
    c: Vector3<f64>,
}

impl PoseFrame {
    #[allow(non_snake_case)]
    fn new(p: &Vector3<f64>, R_WB: &Matrix3<f64>, ext: &Extrinsic) -> Self {
        PoseFrame {
            p: *p,
            r_cw: (R_WB * ext.R_BC).transpose(),
            c: p + R_WB * ext.p_CinB,
        }
    }

    /// The residual without its Jacobian (`None` behind the camera).
    fn error(&self, o: &PoseObs) -> Option<Vector2<f64>> {
        let l = self.r_cw * (o.p_l - self.c);
        if l.z < 1e-3 || o.bearing.z < 1e-6 {
            return None;
        }
        Some(Vector2::new(
            l.x / l.z - o.bearing.x / o.bearing.z,
            l.y / l.z - o.bearing.y / o.bearing.z,
        ))
    }

    fn residual(&self, o: &PoseObs) -> Option<(Vector2<f64>, Matrix2x4<f64>)> {
        let l = self.r_cw * (o.p_l - self.c);
        if l.z < 1e-3 || o.bearing.z < 1e-6 {
            return None;
        }
        let r = Vector2::new(
            l.x / l.z - o.bearing.x / o.bearing.z,
            l.y / l.z - o.bearing.y / o.bearing.z,
        );
        let iz = 1.0 / l.z;
        let proj = nalgebra::Matrix2x3::new(iz, 0.0, -l.x * iz * iz, 0.0, iz, -l.y * iz * iz);
        let dl_dp = -self.r_cw;
        let dl_dpsi = self.r_cw * (-Vector3::z().cross(&(o.p_l - self.p)));
        let mut j = Matrix2x4::zeros();
        j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(proj * dl_dp));
        j.fixed_view_mut::<2, 1>(0, 3).copy_from(&(proj * dl_dpsi));
        Some((r, j))
    }
}

/// Result of [`ground_pose_gn`].
#[derive(Debug, Clone)]
pub struct PoseSolution {
    pub p: Vector3<f64>,
    pub q: UnitQuaternion<f64>,
    /// Final per-observation reprojection error (normalized plane; `INFINITY` when behind).
    pub errors: Vec<f64>,
}

/// Gauss-Newton on `(p, yaw)` with Huber weights `huber` (normalized units) and a prior
/// `(sigma_p, sigma_yaw)` towards `(p0, q0)` (see the module docs).
#[allow(clippy::too_many_arguments)]
pub fn ground_pose_gn(
    obs: &[PoseObs],
    p0: &Vector3<f64>,
    q0: &UnitQuaternion<f64>,
    ext: &Extrinsic,
    huber: f64,
    sigma_p: f64,
    sigma_yaw: f64,
    iterations: usize,
) -> PoseSolution {
    let mut p = *p0;
    let mut r_wb = q0.to_rotation_matrix().into_inner();
    let r_prior = r_wb;
    let sigma_px = huber; // residual scale: the Huber threshold is ~1.5 sigma
    let w_obs = 1.0 / (sigma_px * sigma_px);
    for _ in 0..iterations {
        let mut h = Matrix4::<f64>::zeros();
        let mut g = Vector4::<f64>::zeros();
        let frame = PoseFrame::new(&p, &r_wb, ext);
        for o in obs {
            let Some((r, j)) = frame.residual(o) else {
                continue;
            };
            let n = r.norm();
            let w = if n <= huber { 1.0 } else { huber / n };
            h += j.transpose() * j * (w * w_obs);
            g += j.transpose() * r * (w * w_obs);
        }
        // Prior on position and on the yaw offset from the prediction.
        let dp = p - p0;
        let dyaw = yaw_between(&r_prior, &r_wb);
        let (wp, wy) = (1.0 / (sigma_p * sigma_p), 1.0 / (sigma_yaw * sigma_yaw));
        for k in 0..3 {
            h[(k, k)] += wp;
            g[k] += wp * dp[k];
        }
        h[(3, 3)] += wy;
        g[3] += wy * dyaw;
        let Some(step) = h.cholesky().map(|c| c.solve(&(-g))) else {
            break;
        };
        p += step.fixed_rows::<3>(0);
        r_wb = ftq_core::so3::exp(&Vector3::new(0.0, 0.0, step[3])) * r_wb;
        if step.norm() < 1e-9 {
            break;
        }
    }
    let frame = PoseFrame::new(&p, &r_wb, ext);
    let errors = obs
        .iter()
        .map(|o| frame.error(o).map_or(f64::INFINITY, |r| r.norm()))
        .collect();
    PoseSolution {
        p,
        q: UnitQuaternion::from_matrix(&r_wb),
        errors,
    }
}

/// Rotation about the world vertical taking `a` to `b` (assuming they differ only by one).
fn yaw_between(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
    let d = b * a.transpose();
    d[(1, 0)].atan2(d[(0, 0)])
}

/// The range factor's lever arm in the smoother's body frame. The smoother's body is the IMU
/// point, `p_IMU = p_cg + R_WB d_ba`, and the range sensor sits at `p_cg + R_WB p_rinb`, so
/// relative to the IMU (body axes) the sensor is at `p_rinb - d_ba`.
pub fn range_offset_in_imu(p_rinb: &Vector3<f64>, d_ba: &Vector3<f64>) -> Vector3<f64> {
    p_rinb - d_ba
}

/// The slant range `r0` a sensor at the body origin would measure to the ground plane that a
/// sensor at `p_rinb` (body axes) measures at slant range `r`, both along `-z_B`: the plane
/// is at `z_g = p_z + (R_WB p_rinb)_z - r R_33`, so `r0 = r - (R_WB p_rinb)_z / R_33`. `None`
/// when the beam does not point down or `r0` is not positive.
#[allow(non_snake_case)]
pub fn range_from_body_origin(r: f64, R_WB: &Matrix3<f64>, p_rinb: &Vector3<f64>) -> Option<f64> {
    let r33 = R_WB[(2, 2)];
    if !(r33 > 1e-6 && r.is_finite()) {
        return None;
    }
    let r0 = r - (R_WB * p_rinb).z / r33;
    (r0 > 0.0).then_some(r0)
}

/// The fused estimate `prior` moved to `t_ns` with its velocity and body rate (constant over
/// the step, at most 0.1 s): the extrapolation of [`crate::Estimator::estimate_at`] too.
pub fn prior_at(prior: &StateEstimate, t_ns: Nanos) -> StateEstimate {
    let dt = ns_to_s(t_ns - prior.t_ns).clamp(-0.1, 0.1);
    StateEstimate {
        t_ns,
        p_BinW: prior.p_BinW + prior.v_BinW * dt,
        q_WB: prior.q_WB * UnitQuaternion::from_scaled_axis(prior.omega_B * dt),
        v_BinW: prior.v_BinW,
        omega_B: prior.omega_B,
    }
}

/// The point at distance `depth` (m) from the camera centre along the camera-frame ray `b_c`
/// of a body at `(R_WB, p_BinW)`: with `c = p + R_WB p_CinB` and `d = R_WB R_BC b_c`,
/// `c + d depth / |d|` (a landmark's start without a range reading, `vio.default_depth_m`;
/// both back-ends use it).
fn point_at_depth(
    r_wb: &Matrix3<f64>,
    p_binw: &Vector3<f64>,
    ext: &Extrinsic,
    b_c: &Vector3<f64>,
    depth: f64,
) -> Vector3<f64> {
    let c = p_binw + r_wb * ext.p_CinB;
    let d = r_wb * ext.R_BC * b_c;
    c + d * (depth / d.norm().max(1e-9))
}

/// Landmark initializer of the smoother: the pixel's ray from the camera meets the ground
/// plane below the range sensor. With the smoother's (IMU) body state `(R, p)`, the sensor at
/// `s = p + R o` (`o`: [`range_offset_in_imu`]) and the sensor's height `h = r cos(theta)
/// cos(phi)` above the ground, the plane is `z_g = s_z - h`; the camera centre is
/// `c = p + R p_CinB`, the ray `d = R R_BC b_C`, and the landmark `c + lambda d` with
/// `lambda = (z_g - c_z) / d_z > 0`.
///
/// Without a height (no range reading) the track waits for a frame with one, unless
/// `default_depth_m` is given (`vio.use_range = false`: the smoother never gets a range): then
/// the landmark starts at that distance along the ray, `c + d default_depth_m / |d|`, as in the
/// `ground_pose` back-end; the IMU (and the landmark prior at that guess) then carry the scale.
pub fn ground_initializer<'a, C: ftq_core::camera::Camera>(
    camera: &'a C,
    ext: &'a Extrinsic,
    offset: &'a Vector3<f64>,
    default_depth_m: Option<f64>,
) -> impl FnMut(&ftq_factors::smoother::LandmarkRequest) -> Option<Vector3<f64>> + 'a {
    move |req| {
        let b_c = camera.unproject(&req.pixel)?;
        let r = &req.state.R_WB;
        let p = &req.state.p_BinW;
        let Some(h) = req.height_m else {
            return Some(point_at_depth(r, p, ext, &b_c, default_depth_m?));
        };
        let z_g = p.z + (r * offset).z - h;
        let c = p + r * ext.p_CinB;
        let d = r * ext.R_BC * b_c;
        if d.z > -1e-9 {
            return None;
        }
        let lambda = (z_g - c.z) / d.z;
        (lambda > 0.0 && lambda.is_finite()).then(|| c + d * lambda)
    }
}

enum AnyFrontend {
    Frames(Box<FrameFrontend>),
    Events(Box<EventFrontend>),
}

impl AnyFrontend {
    fn get(&mut self) -> &mut dyn Frontend {
        match self {
            AnyFrontend::Frames(f) => f.as_mut(),
            AnyFrontend::Events(f) => f.as_mut(),
        }
    }
}

/// The VIO pipeline (module docs).
pub struct VioPipeline {
    cfg: VioConfig,
    frontend: AnyFrontend,
    ext: Extrinsic,
    /// Focal length (px) converting pixel thresholds to the normalized plane.
    focal_px: f64,
    /// IMU samples since the last frame (for the front-end's gyro prediction).
    imu: Vec<ImuSample>,
    /// Cuts event packets into event frames.
    event_window: EventWindow,
    range: Option<(Nanos, f64)>,
    landmarks: HashMap<u64, Landmark>,
    frame_index: u64,
    failed: u32,
    initialized: bool,
    timings: VioTimings,
    camera: std::sync::Arc<ftq_core::camera::AnyCamera>,
    d_ba: Vector3<f64>,
    /// Range-sensor position in the c.g. body frame (`height.p_rinb`).
    p_rinb: Vector3<f64>,
    /// The smoother's configuration with the range factor's lever arm set
    /// (`offset_in_body = p_rinb - d_ba`, the sensor in the smoother's IMU body frame).
    smoother_cfg: ftq_factors::smoother::SmootherConfig,
    smoother: Option<ftq_factors::smoother::Smoother<ftq_core::camera::AnyCamera>>,
    /// IMU samples not yet given to the smoother (`backend = "smoother"` only).
    smoother_imu: Vec<ImuSample>,
    /// The smoother's IMU bias at its newest frame (`backend = "smoother"`, after a solve).
    smoother_bias: Option<ftq_factors::imu::ImuBias>,
    /// Reused per-frame buffers.
    scratch: Scratch,
}

/// Buffers reused from frame to frame (no per-frame allocation once warm).
#[derive(Default)]
struct Scratch {
    with_lm: Vec<(u64, PoseObs)>,
    pose_obs: Vec<PoseObs>,
    inliers: Vec<PoseObs>,
    pixels: Vec<(u64, Vector2<f64>)>,
    imu: Vec<ImuSample>,
    prune: Vec<(u64, u64)>,
}

impl VioPipeline {
    /// A pipeline for the camera `info` (the frame camera, or the event camera for events).
    /// `d_ba` is the IMU lever arm (the smoother's body is the IMU) and `p_rinb` the range
    /// sensor's position, both from the c.g. in body axes (`EstimatorConfig::d_ba`,
    /// `height.p_rinb`): the range factor's lever arm in the smoother's IMU body frame is
    /// `p_rinb - d_ba` ([`range_offset_in_imu`]).
    pub fn new(
        cfg: VioConfig,
        info: &CameraInfo,
        d_ba: Vector3<f64>,
        p_rinb: Vector3<f64>,
    ) -> Result<Self, String> {
        cfg.validate()?;
        if !(d_ba.iter().chain(p_rinb.iter()).all(|v| v.is_finite())) {
            return Err(format!(
                "d_ba {d_ba:?} and the range sensor position {p_rinb:?} must be finite"
            ));
        }
        let mut smoother_cfg = cfg.smoother.clone();
        smoother_cfg.range_factor.offset_in_body = range_offset_in_imu(&p_rinb, &d_ba).into();
        let tracker = cfg.tracker_params();
        let frontend = match cfg.frontend {
            FrontendKind::Frames => AnyFrontend::Frames(Box::new(
                FrameFrontend::new(info, tracker).map_err(|e| e.to_string())?,
            )),
            FrontendKind::Events => AnyFrontend::Events(Box::new(
                EventFrontend::new(
                    info,
                    EventFrontendParams {
                        count: EventCount::Fixed(cfg.events_per_frame),
                        default_depth_m: cfg.default_depth_m,
                        tracker,
                        ..EventFrontendParams::default()
                    },
                )
                .map_err(|e| e.to_string())?,
            )),
        };
        let ext = Extrinsic::from_info(info).map_err(|e| e.to_string())?;
        let focal_px = match &info.model {
            ftq_core::msg::CameraModel::PinholeRadtan { fx, fy, .. }
            | ftq_core::msg::CameraModel::Equidistant { fx, fy, .. } => 0.5 * (fx + fy),
        };
        if !(focal_px.is_finite() && focal_px > 0.0) {
            return Err(format!("camera focal length must be > 0, got {focal_px}"));
        }
        let camera = std::sync::Arc::new(
            ftq_core::camera::AnyCamera::from_info(info).map_err(|e| e.to_string())?,
        );
        let event_window =
            EventWindow::new(cfg.events_per_frame, s_to_ns(1.0 / cfg.event_frame_rate_hz));
        Ok(VioPipeline {
            cfg,
            frontend,
            ext,
            focal_px,
            camera,
            d_ba,
            p_rinb,
            smoother_cfg,
            smoother: None,
            smoother_imu: Vec::new(),
            smoother_bias: None,
            imu: Vec::new(),
            event_window,
            range: None,
            landmarks: HashMap::new(),
            frame_index: 0,
            failed: 0,
            initialized: false,
            timings: VioTimings::default(),
            scratch: Scratch::default(),
        })
    }

    /// Per-stage wall-clock times so far (see [`crate::timing`]).
    pub fn timing(&self) -> VioTimings {
        self.timings
    }

    /// The smoother configuration the back-end runs with (`vio.smoother` with the range
    /// factor's lever arm set from the vehicle).
    pub fn smoother_config(&self) -> &ftq_factors::smoother::SmootherConfig {
        &self.smoother_cfg
    }

    /// The smoother's window (`backend = "smoother"`): per frame, oldest first, its time, IMU
    /// state (the smoother's body is the IMU), bias and whether it is a keyframe; None before
    /// the first frame after a (re-)initialization.
    pub fn smoother_window(
        &self,
    ) -> Option<
        Vec<(
            Nanos,
            ftq_factors::imu::NavState,
            ftq_factors::imu::ImuBias,
            bool,
        )>,
    > {
        self.smoother.as_ref().map(|s| s.window_states())
    }

    /// The smoother's gyro-bias estimate at its newest frame (rad/s, IMU axes), when the
    /// smoother back-end has solved a frame since the last (re-)initialization.
    pub fn smoother_gyro_bias(&self) -> Option<Vector3<f64>> {
        self.smoother_bias.map(|b| b.gyro)
    }

    /// Number of landmarks in the map.
    pub fn landmarks(&self) -> usize {
        self.landmarks.len()
    }

    fn reset(&mut self) {
        self.smoother = None;
        self.smoother_bias = None;
        self.landmarks.clear();
        self.frontend.get().reset();
        self.failed = 0;
        self.initialized = false;
    }

    /// The body velocity (body axes) handed to the front-end for event motion compensation:
    /// the fused estimate's when `event_velocity_compensation` is on, none otherwise.
    pub fn frontend_velocity(&self, prior: &StateEstimate) -> Option<Vector3<f64>> {
        self.cfg
            .event_velocity_compensation
            .then(|| prior.q_WB.inverse_transform_vector(&prior.v_BinW))
    }

    fn range_at(&self, t_ns: Nanos) -> Option<f64> {
        if !self.cfg.use_range {
            return None;
        }
        let (tr, r) = self.range?;
        let age = (t_ns - tr).abs() as f64 * 1e-9;
        (age <= self.cfg.max_range_age_s).then_some(r)
    }

    /// Run the front-end and the back-end for one frame time. `events` are the newest events
    /// before the frame time (event front-end); `lap` runs since the caller's stage ended.
    fn frame(
        &mut self,
        t_ns: Nanos,
        image: Option<&Image>,
        events: &[Event],
        prior: &StateEstimate,
        mut lap: Lap,
    ) -> VioOutput {
        let range = self.range_at(t_ns);
        let input = FrontendInput {
            t_ns,
            image,
            events,
            imu: &self.imu,
            range_m: range,
            velocity_B: self.frontend_velocity(prior),
        };
        let res = self.frontend.get().process(input);
        self.imu.clear();
        self.timings.frontend_s += lap.split();
        self.timings.frames += 1;
        self.frame_index += 1;
        let obs = match res {
            Ok(o) => o,
            Err(_) => return self.fail(),
        };
        let mut sc = std::mem::take(&mut self.scratch);
        let out = match self.cfg.backend {
            BackendKind::GroundPose => self.backend(&obs, range, prior, &mut lap, &mut sc),
            BackendKind::Smoother => self.smoother_backend(&obs, range, prior, &mut lap, &mut sc),
        };
        self.scratch = sc;
        out
    }

    fn fail(&mut self) -> VioOutput {
        self.failed += 1;
        if self.failed >= self.cfg.max_failed_frames {
            let was = self.initialized;
            self.reset();
            if was {
                return VioOutput::Lost;
            }
        }
        if self.initialized {
            VioOutput::Lost
        } else {
            VioOutput::Initializing
        }
    }

    /// The `ground_pose` back-end (module docs, steps 2 and 3).
    fn backend(
        &mut self,
        obs: &FrameObservations,
        range: Option<f64>,
        prior: &StateEstimate,
        lap: &mut Lap,
        sc: &mut Scratch,
    ) -> VioOutput {
        sc.with_lm.clear();
        sc.with_lm.extend(obs.observations.iter().filter_map(|o| {
            self.landmarks.get(&o.track_id).map(|l| {
                (
                    o.track_id,
                    PoseObs {
                        p_l: l.p,
                        bearing: o.bearing,
                    },
                )
            })
        }));
        let f = self.focal_px;
        let mut pose = None;
        if sc.with_lm.len() >= self.cfg.min_inliers {
            sc.pose_obs.clear();
            sc.pose_obs.extend(sc.with_lm.iter().map(|(_, o)| *o));
            self.timings.bookkeeping_s += lap.split();
            let po = &sc.pose_obs;
            let mut sol = ground_pose_gn(
                po,
                &prior.p_BinW,
                &prior.q_WB,
                &self.ext,
                self.cfg.huber_px / f,
                self.cfg.prior_sigma_p_m,
                self.cfg.prior_sigma_yaw_rad,
                self.cfg.iterations,
            );
            let thr = self.cfg.outlier_px / f;
            sc.inliers.clear();
            sc.inliers.extend(
                po.iter()
                    .zip(&sol.errors)
                    .filter(|(_, e)| **e <= thr)
                    .map(|(o, _)| *o),
            );
            if sc.inliers.len() < po.len() && sc.inliers.len() >= self.cfg.min_inliers {
                // Re-solve on the inliers; the outliers keep an infinite error.
                let sol2 = ground_pose_gn(
                    &sc.inliers,
                    &sol.p,
                    &sol.q,
                    &self.ext,
                    self.cfg.huber_px / f,
                    self.cfg.prior_sigma_p_m,
                    self.cfg.prior_sigma_yaw_rad,
                    self.cfg.iterations,
                );
                let mut k = 0;
                for e in sol.errors.iter_mut() {
                    if *e <= thr {
                        *e = sol2.errors[k];
                        k += 1;
                    } else {
                        *e = f64::INFINITY;
                    }
                }
                sol.p = sol2.p;
                sol.q = sol2.q;
            }
            self.timings.smoother_s += lap.split();
            let mut support = 0;
            for ((id, _), e) in sc.with_lm.iter().zip(&sol.errors) {
                if *e > thr {
                    self.landmarks.remove(id);
                } else {
                    support += 1;
                    if let Some(l) = self.landmarks.get_mut(id) {
                        l.last_seen = self.frame_index;
                    }
                }
            }
            if support >= self.cfg.min_inliers {
                pose = Some((sol.p, sol.q, support));
            }
        }
        self.timings.bookkeeping_s += lap.split();

        // Triangulate new persistent tracks from this frame's pose (or the prior when the map is
        // being (re-)initialized).
        let init = !self.initialized;
        let (p_tri, q_tri) = match (&pose, init) {
            (Some((p, q, _)), _) => (*p, *q),
            (None, true) => (prior.p_BinW, prior.q_WB),
            (None, false) => return self.fail(),
        };
        let r_wb = q_tri.to_rotation_matrix().into_inner();
        let mut added = 0;
        for o in &obs.observations {
            if !o.persistent || self.landmarks.contains_key(&o.track_id) {
                continue;
            }
            let p_l = match range {
                // Range: intersect the ray with the ground plane (paper eq. 13).
                Some(r) => range_from_body_origin(r, &r_wb, &self.p_rinb).and_then(|r0| {
                    triangulate_ground(&o.bearing, &r_wb, &p_tri, &self.ext, r0).map(|l| l.p_LinW)
                }),
                // No range (e.g. EuRoC): a point at the default depth along the ray.
                None => Some(point_at_depth(
                    &r_wb,
                    &p_tri,
                    &self.ext,
                    &o.bearing,
                    self.cfg.default_depth_m,
                )),
            };
            if let Some(p) = p_l {
                self.landmarks.insert(
                    o.track_id,
                    Landmark {
                        p,
                        last_seen: self.frame_index,
                    },
                );
                added += 1;
            }
        }
        self.timings.triangulation_s += lap.split();
        if self.landmarks.len() > self.cfg.max_landmarks {
            // Drop the `excess` least recently seen (ties by id): a selection, not a sort.
            let excess = self.landmarks.len() - self.cfg.max_landmarks;
            sc.prune.clear();
            sc.prune
                .extend(self.landmarks.iter().map(|(k, l)| (l.last_seen, *k)));
            sc.prune.select_nth_unstable(excess - 1);
            for (_, k) in &sc.prune[..excess] {
                self.landmarks.remove(k);
            }
        }
        self.timings.bookkeeping_s += lap.split();

        match pose {
            Some((p, q, support)) => {
                self.failed = 0;
                self.initialized = true;
                VioOutput::Pose(VioPose {
                    t_ns: obs.t_ns,
                    p_BinW: p,
                    q_WB: q,
                    sigma_p: None,
                    support,
                })
            }
            None if init => {
                if added >= self.cfg.min_inliers {
                    // Map seeded at the prior: tracking from the next frame on.
                    self.initialized = true;
                    self.failed = 0;
                }
                VioOutput::Initializing
            }
            None => self.fail(),
        }
    }
}

impl VioPipeline {
    /// The sliding-window smoother back-end. Its body frame is the IMU: states are converted
    /// with the lever arm, `p_IMU = p_cg + R d_ba`, `v_IMU = v_cg + R (w x d_ba)`, and the camera
    /// extrinsic becomes `p_CinIMU = p_CinB - d_ba`. It gets the IMU samples up to the frame
    /// time; later ones (an event frame inside a packet) wait for the next frame.
    fn smoother_backend(
        &mut self,
        obs: &FrameObservations,
        range: Option<f64>,
        prior: &StateEstimate,
        lap: &mut Lap,
        sc: &mut Scratch,
    ) -> VioOutput {
        use ftq_factors::imu::{ImuBias, NavState};
        use ftq_factors::smoother::{FrameInput, Smoother};
        let r = prior.q_WB.to_rotation_matrix().into_inner();
        let ext_imu = Extrinsic {
            R_BC: self.ext.R_BC,
            p_CinB: self.ext.p_CinB - self.d_ba,
        };
        let cut = self.smoother_imu.partition_point(|s| s.t_ns <= obs.t_ns);
        sc.imu.clear();
        sc.imu.extend(self.smoother_imu.drain(..cut));
        sc.pixels.clear();
        sc.pixels
            .extend(obs.observations.iter().map(|o| (o.track_id, o.px)));
        let (roll, pitch, _) = prior.q_WB.euler_angles();
        self.timings.bookkeeping_s += lap.split();
        if self.smoother.is_none() {
            let init = NavState {
                R_WB: r,
                p_BinW: prior.p_BinW + r * self.d_ba,
                v_BinW: prior.v_BinW + r * prior.omega_B.cross(&self.d_ba),
            };
            match Smoother::new(
                self.smoother_cfg.clone(),
                self.camera.clone(),
                ext_imu,
                init,
                ImuBias::default(),
            ) {
                Ok(sm) => self.smoother = Some(sm),
                Err(_) => {
                    self.timings.smoother_s += lap.split();
                    return self.fail();
                }
            }
        }
        let input = FrameInput {
            t_ns: obs.t_ns,
            imu: &sc.imu,
            observations: &sc.pixels,
            range_m: if self.cfg.use_range { range } else { None },
            roll_pitch: Some((roll, pitch)),
        };
        let offset = Vector3::from(self.smoother_cfg.range_factor.offset_in_body);
        let camera = self.camera.clone();
        let no_range_depth = (!self.cfg.use_range).then_some(self.cfg.default_depth_m);
        let mut initializer =
            ground_initializer(camera.as_ref(), &ext_imu, &offset, no_range_depth);
        let res = self
            .smoother
            .as_mut()
            .map(|sm| sm.add_frame(&input, &mut initializer));
        self.timings.smoother_s += lap.split();
        if let Some(Ok(est)) = &res
            && !est.solved
        {
            self.timings.smoother_prepare_s += est.time_prepare.as_secs_f64();
            self.timings.smoother_work.unsolved += 1;
            let st = est.state;
            let pred = StateEstimate {
                p_BinW: st.p_BinW - st.R_WB * self.d_ba,
                q_WB: UnitQuaternion::from_matrix(&st.R_WB),
                ..*prior
            };
            let out = match self.cfg.unsolved_pose {
                UnsolvedPose::MotionOnly => self.motion_only_pose(obs, &pred, sc),
                UnsolvedPose::Prediction => {
                    (est.landmarks >= self.cfg.min_inliers).then_some(VioPose {
                        t_ns: obs.t_ns,
                        p_BinW: pred.p_BinW,
                        q_WB: pred.q_WB,
                        sigma_p: None,
                        support: est.landmarks,
                    })
                }
            };
            self.timings.smoother_s += lap.split();
            return match out {
                Some(pose) => {
                    self.failed = 0;
                    self.initialized = true;
                    VioOutput::Pose(pose)
                }
                None => self.fail(),
            };
        }
        if let Some(Ok(est)) = &res {
            self.smoother_bias = Some(est.bias);
            self.timings.smoother_prepare_s += est.time_prepare.as_secs_f64();
            self.timings.smoother_solve_s += est.time_solve.as_secs_f64();
            self.timings.smoother_post_s += est.time_post.as_secs_f64();
            let w = &mut self.timings.smoother_work;
            w.updates += 1;
            w.keyframes += u64::from(est.keyframe);
            w.window_frames += est.frames as u64;
            w.landmarks += est.landmarks as u64;
            w.reprojection_factors += est.reprojection_factors as u64;
            w.range_factors += est.range_factors as u64;
            if let Some(s) = &est.summary {
                w.iterations += s.iterations as u64;
            }
            if let Some(f) = &est.fast_summary {
                w.linearize_s += f.time_linearize.as_secs_f64();
                w.schur_s += f.time_schur.as_secs_f64();
                w.factorize_s += f.time_factorize.as_secs_f64();
                w.dogleg_s += f.time_dogleg.as_secs_f64();
                w.cost_s += f.time_cost.as_secs_f64();
            }
        }
        match res {
            Some(Ok(est)) if est.reprojection_factors >= self.cfg.min_inliers => {
                let st = est.state;
                let ok = st
                    .p_BinW
                    .iter()
                    .chain(st.v_BinW.iter())
                    .all(|v| v.is_finite());
                if !ok {
                    return self.fail();
                }
                self.failed = 0;
                self.initialized = true;
                let q = UnitQuaternion::from_matrix(&st.R_WB);
                VioOutput::Pose(VioPose {
                    t_ns: obs.t_ns,
                    p_BinW: st.p_BinW - st.R_WB * self.d_ba,
                    q_WB: q,
                    sigma_p: None,
                    support: est.landmarks,
                })
            }
            Some(Ok(_)) if !self.initialized => VioOutput::Initializing,
            _ => self.fail(),
        }
    }
}

impl VioPipeline {
    /// The pose of a frame the smoother did not solve (`vio.smoother.solve = "keyframes"`):
    /// the `ground_pose` Gauss-Newton (position + yaw, roll / pitch of the seed, Huber, prior
    /// towards the seed) against the smoother's solved landmarks, seeded from the fused
    /// prediction, then re-solved on the inliers (reprojection error <= `vio.outlier_px`).
    /// The smoother's window is left as it is: the frame stays there with its IMU prediction
    /// and is refined by the next window solve. None with fewer than `vio.min_inliers`
    /// supporting observations.
    fn motion_only_pose(
        &self,
        obs: &FrameObservations,
        prior: &StateEstimate,
        sc: &mut Scratch,
    ) -> Option<VioPose> {
        let sm = self.smoother.as_ref()?;
        let solved: HashMap<u64, Vector3<f64>> =
            sm.solved_landmarks().map(|(id, p)| (id, *p)).collect();
        sc.pose_obs.clear();
        sc.pose_obs.extend(obs.observations.iter().filter_map(|o| {
            solved.get(&o.track_id).map(|p| PoseObs {
                p_l: *p,
                bearing: o.bearing,
            })
        }));
        if sc.pose_obs.len() < self.cfg.min_inliers {
            return None;
        }
        let f = self.focal_px;
        let thr = self.cfg.outlier_px / f;
        let solve = |po: &[PoseObs], p: &Vector3<f64>, q: &UnitQuaternion<f64>| {
            ground_pose_gn(
                po,
                p,
                q,
                &self.ext,
                self.cfg.huber_px / f,
                self.cfg.prior_sigma_p_m,
                self.cfg.prior_sigma_yaw_rad,
                self.cfg.iterations,
            )
        };
        let mut sol = solve(&sc.pose_obs, &prior.p_BinW, &prior.q_WB);
        sc.inliers.clear();
        sc.inliers.extend(
            sc.pose_obs
                .iter()
                .zip(&sol.errors)
                .filter(|(_, e)| **e <= thr)
                .map(|(o, _)| *o),
        );
        let support = sc.inliers.len();
        if support < self.cfg.min_inliers {
            return None;
        }
        if support < sc.pose_obs.len() {
            sol = solve(&sc.inliers, &sol.p, &sol.q);
        }
        let ok = sol.p.iter().all(|v| v.is_finite());
        ok.then_some(VioPose {
            t_ns: obs.t_ns,
            p_BinW: sol.p,
            q_WB: sol.q,
            sigma_p: None,
            support,
        })
    }
}

impl VisualOdometry for VioPipeline {
    fn name(&self) -> &str {
        match self.cfg.frontend {
            FrontendKind::Frames => "vio-frames",
            FrontendKind::Events => "vio-events",
        }
    }

    fn push_imu(&mut self, imu: &ImuSample) {
        let mut lap = Lap::start();
        if self.imu.last().is_none_or(|l| imu.t_ns > l.t_ns) {
            self.imu.push(*imu);
            if self.cfg.backend == BackendKind::Smoother {
                self.smoother_imu.push(*imu);
            }
        }
        if self.smoother_imu.len() > 4000 {
            self.smoother_imu.drain(..2000);
        }
        if self.imu.len() > 4000 {
            self.imu.drain(..2000);
        }
        self.timings.input_s += lap.split();
    }

    fn push_range(&mut self, range: &RangeSample) {
        if let Some(r) = range.range_m.filter(|r| r.is_finite() && *r > 0.0) {
            self.range = Some((range.t_ns, r));
        }
    }

    fn push_image(&mut self, image: &Image, prior: &StateEstimate) -> VioOutput {
        if self.cfg.frontend != FrontendKind::Frames {
            return VioOutput::Pending;
        }
        self.frame(image.t_ns, Some(image), &[], prior, Lap::start())
    }

    /// An event frame is due every `1 / event_frame_rate_hz` of event time, built from the
    /// newest `events_per_frame` events before that time; only those are looked at and
    /// copied (bisection for the frame boundaries, the newest events read in place).
    fn push_events(&mut self, events: &EventPacket, prior: &StateEstimate) -> VioOutput {
        if self.cfg.frontend != FrontendKind::Events {
            return VioOutput::Pending;
        }
        let mut lap = Lap::start();
        let mut window = std::mem::take(&mut self.event_window);
        let mut out = VioOutput::Pending;
        window.feed(&events.events, |t_ns, evs| {
            self.timings.input_s += lap.split();
            // The prior is the fused estimate at the packet's time; the event frame is up to
            // a packet earlier (5 ms: 6 deg of yaw at 21 rad/s, which the back-end's yaw prior
            // and a re-initialized map would keep).
            let at_frame = prior_at(prior, t_ns);
            out = self.frame(t_ns, None, evs, &at_frame, lap);
            lap = Lap::start();
        });
        self.event_window = window;
        self.timings.input_s += lap.split();
        out
    }

    fn timings(&self) -> VioTimings {
        self.timings
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ext() -> Extrinsic {
        Extrinsic {
            R_BC: Matrix3::new(0.0, -1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, -1.0),
            p_CinB: Vector3::new(-0.0062, -0.0712, -0.0515),
        }
    }

    #[test]
    fn reprojection_jacobian_matches_finite_differences() {
        let e = ext();
        let q = UnitQuaternion::from_euler_angles(0.1, -0.05, 0.7);
        let r = q.to_rotation_matrix().into_inner();
        let p = Vector3::new(0.3, -0.2, 2.0);
        let o = PoseObs {
            p_l: Vector3::new(0.8, 0.1, 0.0),
            bearing: Vector3::new(0.1, -0.2, 1.0).normalize(),
        };
        let (r0, j) = reprojection_residual(&o, &p, &r, &e).unwrap();
        let h = 1e-6;
        for k in 0..4 {
            let (pp, rr) = if k < 3 {
                let mut pp = p;
                pp[k] += h;
                (pp, r)
            } else {
                (p, ftq_core::so3::exp(&Vector3::new(0.0, 0.0, h)) * r)
            };
            let (r1, _) = reprojection_residual(&o, &pp, &rr, &e).unwrap();
            let fd = (r1 - r0) / h;
            assert!(
                (fd - j.column(k)).norm() < 1e-5,
                "col {k}: {fd:?} vs {:?}",
                j.column(k)
            );
        }
    }

    /// A tilted vehicle over the ground `z = 0` with the range sensor off the c.g.: the slant
    /// range of ftq-sim's sensor model, turned into a height by roll / pitch as the smoother
    /// does, zeroes the range-height residual of a ground landmark only with the lever arm the
    /// pipeline sets (`p_rinb - d_ba` from the IMU body); the old offset 0 leaves centimetres.
    /// The smoother's landmark initializer and the `ground_pose` triangulation put a landmark
    /// seen in the image on the ground plane.
    #[test]
    fn range_lever_arm_from_the_vehicle() {
        use ftq_factors::range_height::{height_from_range, range_height_jacobians};
        use ftq_factors::smoother::LandmarkRequest;
        use ftq_solver::SE3;
        let info = ftq_core::camera::reference_frame_camera();
        let d_ba = Vector3::from(ftq_core::vehicle::VehicleParams::default().d_ba);
        let p_rinb = Vector3::new(0.04, -0.02, -0.03);
        let cfg = VioConfig {
            backend: BackendKind::Smoother,
            ..VioConfig::default()
        };
        let vio = VioPipeline::new(cfg.clone(), &info, d_ba, p_rinb).unwrap();
        let o = Vector3::from(vio.smoother_config().range_factor.offset_in_body);
        assert_eq!(o, p_rinb - d_ba);
        let q = UnitQuaternion::from_euler_angles(0.2, -0.15, 0.9);
        let r = q.to_rotation_matrix().into_inner();
        let p_cg = Vector3::new(0.3, -0.2, 2.0);
        let p_imu = p_cg + r * d_ba;
        let (rho, _) = ftq_sim::range::slant_range(&p_cg, &q, &p_rinb).unwrap();
        let (roll, pitch, _) = q.euler_angles();
        let h = height_from_range(rho, roll, pitch);
        let pose = SE3::new(r, p_imu);
        let l = Vector3::new(0.7, 0.1, 0.0);
        let (res, _, _) = range_height_jacobians(&pose, &l, h, &o);
        assert!(res.abs() < 1e-12, "residual {res} with the lever arm");
        let (res0, _, _) = range_height_jacobians(&pose, &l, h, &Vector3::zeros());
        assert!(res0.abs() > 0.01, "residual {res0} with offset 0");

        // The smoother's initializer, from a pixel of a ground point.
        let cam = ftq_core::camera::AnyCamera::from_info(&info).unwrap();
        let ext = Extrinsic::from_info(&info).unwrap();
        let ext_imu = Extrinsic {
            R_BC: ext.R_BC,
            p_CinB: ext.p_CinB - d_ba,
        };
        let c = p_cg + r * ext.p_CinB;
        let l_true = c + Vector3::new(0.4, -0.3, -c.z);
        let pc = ext.body_to_camera(&(r.transpose() * (l_true - p_cg)));
        let px = ftq_core::camera::Camera::project(&cam, &pc).unwrap();
        let req = LandmarkRequest {
            track_id: 1,
            pixel: px,
            state: ftq_factors::imu::NavState {
                R_WB: r,
                p_BinW: p_imu,
                v_BinW: Vector3::zeros(),
            },
            height_m: Some(h),
        };
        let mut init = ground_initializer(&cam, &ext_imu, &o, None);
        let l_est = init(&req).unwrap();
        assert!((l_est - l_true).norm() < 1e-6, "{l_est:?} vs {l_true:?}");
        let zero = Vector3::zeros();
        let mut init0 = ground_initializer(&cam, &ext_imu, &zero, None);
        assert!((init0(&req).unwrap() - l_true).norm() > 0.01);
        // without a height: no landmark, unless a default depth is given (vio.use_range =
        // false), then one on the same ray at that distance from the camera
        let no_h = LandmarkRequest {
            height_m: None,
            ..req
        };
        assert!(init(&no_h).is_none());
        let mut init_d = ground_initializer(&cam, &ext_imu, &o, Some(2.0));
        let l_d = init_d(&no_h).unwrap();
        assert!(((l_d - c).norm() - 2.0).abs() < 1e-9, "{l_d:?}");
        let (u, v) = ((l_d - c).normalize(), (l_true - c).normalize());
        assert!(u.dot(&v) > 1.0 - 1e-12, "{u:?} vs {v:?}");
        assert!((init_d(&req).unwrap() - l_true).norm() < 1e-6);

        // ground_pose: the equivalent range from the c.g. for the frontends' triangulation.
        let b = pc.normalize();
        let r0 = range_from_body_origin(rho, &r, &p_rinb).unwrap();
        let tri = triangulate_ground(&b, &r, &p_cg, &ext, r0).unwrap();
        assert!((tri.p_LinW - l_true).norm() < 1e-9, "{:?}", tri.p_LinW);
        let tri_old = triangulate_ground(&b, &r, &p_cg, &ext, rho).unwrap();
        assert!((tri_old.p_LinW - l_true).norm() > 0.01);

        // The lever arm is the vehicle's, not a free config value.
        let mut bad = cfg;
        bad.smoother.range_factor.offset_in_body = [0.0, 0.0, 0.1];
        let e = VioPipeline::new(bad, &info, d_ba, p_rinb).err().unwrap();
        assert!(e.contains("offset_in_body"), "{e}");
    }

    /// The event front-end gets no velocity by default (rotation-only compensation, module
    /// docs); with `event_velocity_compensation` it gets the fused velocity in body axes.
    #[test]
    fn event_front_end_velocity_only_when_asked() {
        let info = ftq_core::camera::reference_event_camera();
        let d_ba = Vector3::from(ftq_core::vehicle::VehicleParams::default().d_ba);
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 1.2);
        let prior = StateEstimate {
            t_ns: 0,
            p_BinW: Vector3::new(0.0, 0.0, 2.0),
            q_WB: q,
            v_BinW: Vector3::new(0.4, -0.3, 0.1),
            omega_B: Vector3::zeros(),
        };
        let cfg = VioConfig {
            frontend: FrontendKind::Events,
            ..VioConfig::default()
        };
        assert!(!cfg.event_velocity_compensation);
        let vio = VioPipeline::new(cfg.clone(), &info, d_ba, Vector3::zeros()).unwrap();
        assert_eq!(vio.frontend_velocity(&prior), None);
        let on = VioConfig {
            event_velocity_compensation: true,
            ..cfg
        };
        let vio = VioPipeline::new(on, &info, d_ba, Vector3::zeros()).unwrap();
        let v_b = vio.frontend_velocity(&prior).unwrap();
        assert!((q * v_b - prior.v_BinW).norm() < 1e-12, "{v_b:?}");
    }

    /// An event frame's prior is the packet-time estimate moved back to the frame time.
    #[test]
    fn prior_moved_to_the_frame_time() {
        let prior = StateEstimate {
            t_ns: 1_005_000_000,
            p_BinW: Vector3::new(1.0, 2.0, 2.0),
            q_WB: UnitQuaternion::from_euler_angles(0.1, -0.05, 0.4),
            v_BinW: Vector3::new(0.5, -0.2, 0.1),
            omega_B: Vector3::new(0.3, -0.2, -21.0),
        };
        let at = prior_at(&prior, 1_000_000_000);
        assert_eq!(at.t_ns, 1_000_000_000);
        assert!((at.p_BinW - (prior.p_BinW - prior.v_BinW * 0.005)).norm() < 1e-12);
        let back = at.q_WB * UnitQuaternion::from_scaled_axis(prior.omega_B * 0.005);
        assert!(back.angle_to(&prior.q_WB) < 1e-12);
        let dyaw = crate::cf::wrap_pi(crate::cf::yaw_of(&at.q_WB) - crate::cf::yaw_of(&prior.q_WB));
        assert!((dyaw - 21.0 * 0.005).abs() < 0.01, "{dyaw}");
    }

    #[test]
    fn pose_from_ground_landmarks() {
        let e = ext();
        let q_true = UnitQuaternion::from_euler_angles(0.12, -0.08, 1.3);
        let p_true = Vector3::new(0.5, -0.3, 2.0);
        let r = q_true.to_rotation_matrix().into_inner();
        let r_wc = r * e.R_BC;
        let c = p_true + r * e.p_CinB;
        let mut obs = vec![];
        for i in 0..30 {
            let a = i as f64 * 0.7;
            let pl = Vector3::new(
                c.x + 1.2 * a.cos() * (i as f64 / 30.0),
                c.y + 0.9 * a.sin(),
                0.0,
            );
            let b = (r_wc.transpose() * (pl - c)).normalize();
            obs.push(PoseObs {
                p_l: pl,
                bearing: b,
            });
        }
        // An outlier.
        obs[3].p_l += Vector3::new(0.5, 0.0, 0.0);
        let q0 = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1) * q_true;
        let p0 = p_true + Vector3::new(0.2, -0.15, 0.1);
        let sol = ground_pose_gn(&obs, &p0, &q0, &e, 1.5 / 241.0, 10.0, 10.0, 10);
        assert!((sol.p - p_true).norm() < 5e-3, "{:?}", sol.p);
        assert!(sol.q.angle_to(&q_true) < 2e-3);
        assert!(sol.errors[3] > 3.0 / 241.0);
    }
}
