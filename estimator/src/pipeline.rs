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
//! 2. The back-end estimates the body pose from the observations of tracks that already have a
//!    landmark ([`ground_pose_gn`]): the unknowns are the position and a yaw increment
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
use ftq_core::time::{Nanos, s_to_ns};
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
    /// Per-frame Gauss-Newton on position + yaw against the ground-plane landmarks.
    GroundPose,
    /// The ftq-factors keyframe sliding-window smoother (IMU, reprojection, range factors).
    Smoother,
}

/// VIO pipeline configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VioConfig {
    /// Pose back-end.
    pub backend: BackendKind,
    /// Configuration of the sliding-window smoother (`backend = "smoother"`): window, solver,
    /// every factor weight, `range_factor.enabled` for the range ablation.
    pub smoother: ftq_factors::smoother::SmootherConfig,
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
}

impl Default for VioConfig {
    fn default() -> Self {
        VioConfig {
            backend: BackendKind::GroundPose,
            smoother: ftq_factors::smoother::SmootherConfig::default(),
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
            max_range_age_s: 0.1,
            use_range: true,
            default_depth_m: 2.0,
            fast_threshold: 18,
            persistent_after: 3,
            klt_windows: vec![24, 16],
            klt_max_iters: 30,
            max_features: 100,
            redetect_below: 70,
        }
    }
}

impl VioConfig {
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
        if self.klt_windows.is_empty() || self.klt_windows.iter().any(|w| *w < 5 || *w > 64) {
            return Err(format!(
                "vio.klt_windows must be 1..=4 windows of 5..=64 px, got {:?}",
                self.klt_windows
            ));
        }
        if self.klt_windows.len() > 4 || self.klt_max_iters == 0 || self.max_features == 0 {
            return Err("vio.klt_windows (<= 4 levels), vio.klt_max_iters and vio.max_features must be >= 1".into());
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
    let r_wc = R_WB * ext.R_BC;
    let c = p + R_WB * ext.p_CinB;
    let l = r_wc.transpose() * (o.p_l - c);
    if l.z < 1e-3 || o.bearing.z < 1e-6 {
        return None;
    }
    let r = Vector2::new(
        l.x / l.z - o.bearing.x / o.bearing.z,
        l.y / l.z - o.bearing.y / o.bearing.z,
    );
    let iz = 1.0 / l.z;
    let proj = nalgebra::Matrix2x3::new(iz, 0.0, -l.x * iz * iz, 0.0, iz, -l.y * iz * iz);
    let dl_dp = -r_wc.transpose();
    let dl_dpsi = r_wc.transpose() * (-Vector3::z().cross(&(o.p_l - p)));
    let mut j = Matrix2x4::zeros();
    j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(proj * dl_dp));
    j.fixed_view_mut::<2, 1>(0, 3).copy_from(&(proj * dl_dpsi));
    Some((r, j))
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
        for o in obs {
            let Some((r, j)) = reprojection_residual(o, &p, &r_wb, ext) else {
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
    let errors = obs
        .iter()
        .map(|o| reprojection_residual(o, &p, &r_wb, ext).map_or(f64::INFINITY, |(r, _)| r.norm()))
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
    smoother: Option<ftq_factors::smoother::Smoother<ftq_core::camera::AnyCamera>>,
    /// IMU samples not yet given to the smoother (`backend = "smoother"` only).
    smoother_imu: Vec<ImuSample>,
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
    /// `d_ba` is the IMU lever arm (the smoother's body is the IMU).
    pub fn new(cfg: VioConfig, info: &CameraInfo, d_ba: Vector3<f64>) -> Result<Self, String> {
        cfg.validate()?;
        let defaults = TrackerParams::default();
        let tracker = TrackerParams {
            fast_threshold: cfg.fast_threshold,
            persistent_after: cfg.persistent_after,
            redetect_below: cfg.redetect_below,
            bucket: ftq_frontends::fast::BucketParams {
                max_features: cfg.max_features,
                ..defaults.bucket
            },
            klt: ftq_frontends::klt::WarpedParams {
                windows: cfg.klt_windows.clone(),
                max_level: cfg.klt_windows.len() - 1,
                max_iters: cfg.klt_max_iters,
                ..defaults.klt.clone()
            },
            ..defaults
        };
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
            smoother: None,
            smoother_imu: Vec::new(),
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

    /// Number of landmarks in the map.
    pub fn landmarks(&self) -> usize {
        self.landmarks.len()
    }

    fn reset(&mut self) {
        self.smoother = None;
        self.landmarks.clear();
        self.frontend.get().reset();
        self.failed = 0;
        self.initialized = false;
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
        let v_b = prior.q_WB.inverse_transform_vector(&prior.v_BinW);
        let input = FrontendInput {
            t_ns,
            image,
            events,
            imu: &self.imu,
            range_m: range,
            velocity_B: Some(v_b),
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
                Some(r) => {
                    triangulate_ground(&o.bearing, &r_wb, &p_tri, &self.ext, r).map(|l| l.p_LinW)
                }
                // No range (e.g. EuRoC): a point at the default depth along the ray.
                None => {
                    let c = p_tri + r_wb * self.ext.p_CinB;
                    let d = r_wb * self.ext.R_BC * o.bearing;
                    Some(c + d * (self.cfg.default_depth_m / d.norm().max(1e-9)))
                }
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
        use ftq_factors::smoother::{FrameInput, Smoother, ground_plane_initializer};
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
                self.cfg.smoother.clone(),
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
        let mut initializer = ground_plane_initializer(self.camera.clone(), ext_imu);
        let res = self
            .smoother
            .as_mut()
            .map(|sm| sm.add_frame(&input, &mut initializer));
        self.timings.smoother_s += lap.split();
        if let Some(Ok(est)) = &res {
            self.timings.smoother_prepare_s += est.time_prepare.as_secs_f64();
            self.timings.smoother_solve_s += est.time_solve.as_secs_f64();
            self.timings.smoother_post_s += est.time_post.as_secs_f64();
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
            out = self.frame(t_ns, None, evs, prior, lap);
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
