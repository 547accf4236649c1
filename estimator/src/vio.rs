//! The visual-odometry interface of the estimator.
//!
//! The fusion ([`crate::Estimator`]) needs from vision only a camera-rate pose of the body in the
//! estimator's world frame: position for the horizontal Kalman filter, yaw for the complementary
//! filter. [`VisualOdometry`] is that contract; the pipeline front-end -> tracks -> range
//! triangulation -> sliding-window smoother implements it, and so can any other source of poses
//! (an external VIO, a motion-capture replay, a test oracle).
//!
//! A VIO is handed the fused 200 Hz estimate at each frame (`prior`): it uses it to seed its
//! world frame when it (re-)initializes, so that a re-initialization after a tracking loss
//! continues in the same world frame instead of jumping.

use ftq_core::msg::{EventPacket, Image, ImuSample, RangeSample, StateEstimate};
use ftq_core::time::Nanos;
use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// A camera-rate pose from visual odometry (body = c.g. frame, world = estimator's world).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[allow(non_snake_case)]
pub struct VioPose {
    pub t_ns: Nanos,
    pub p_BinW: Vector3<f64>,
    pub q_WB: UnitQuaternion<f64>,
    /// Standard deviation of the horizontal position (m), when the VIO knows it.
    pub sigma_p: Option<f64>,
    /// Number of landmarks / tracks that supported the pose.
    pub support: usize,
}

/// What the VIO produced for one camera input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VioOutput {
    /// A new pose.
    Pose(VioPose),
    /// Still initializing (not enough tracks or frames yet).
    Initializing,
    /// Tracking was lost at this input; the VIO resets itself and re-initializes.
    Lost,
    /// The input was not used (e.g. events accumulate until a frame is complete).
    Pending,
}

/// Per-stage wall-clock times of a VIO (s, cumulative since construction; see
/// [`crate::timing`]). Every stage is timed by one monotonic clock read at its boundaries, so
/// the stages add up to the VIO's share of the wall time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct VioTimings {
    /// The front-end (ftq-frontends): undistortion, event-frame construction, pyramid, FAST,
    /// KLT, RANSAC.
    pub frontend_s: f64,
    /// Input buffering on the VIO side: IMU samples and event packets kept for the next frame
    /// (for events: locating the frame boundaries and keeping the newest events).
    pub input_s: f64,
    /// Track bookkeeping: observation -> landmark association, outlier and map pruning,
    /// conversion of observations for the back-end.
    pub bookkeeping_s: f64,
    /// Range triangulation of new persistent tracks.
    pub triangulation_s: f64,
    /// The pose back-end: the per-frame Gauss-Newton (`ground_pose`) or the sliding-window
    /// smoother's whole update (`smoother`; split below).
    pub smoother_s: f64,
    /// Of `smoother_s` (`smoother` back-end): IMU preintegration, keyframe decision, landmark
    /// initialization and window maintenance.
    pub smoother_prepare_s: f64,
    /// Of `smoother_s`: problem construction and the dogleg iterations.
    pub smoother_solve_s: f64,
    /// Of `smoother_s`: culling of bad observations after the solve.
    pub smoother_post_s: f64,
    /// Frame times processed (frames, or event frames).
    pub frames: u64,
    /// What the smoother back-end did (`backend = "smoother"`; zero otherwise).
    pub smoother_work: SmootherWork,
}

/// Size of the smoother's problems and the split of its solve time, summed over its updates
/// (divide by [`SmootherWork::updates`] for means; see [`SmootherWork::mean`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SmootherWork {
    /// Smoother updates (frames given to the smoother that it solved).
    pub updates: u64,
    /// Frames the smoother added without a window solve (`vio.smoother.solve = "keyframes"`):
    /// their pose came from the motion-only solve against the smoother's landmarks.
    pub unsolved: u64,
    /// Of those, keyframes.
    pub keyframes: u64,
    /// Frames in the window, landmarks in the optimization, reprojection and range residuals,
    /// dogleg iterations (sums over the updates).
    pub window_frames: u64,
    pub landmarks: u64,
    pub reprojection_factors: u64,
    pub range_factors: u64,
    pub iterations: u64,
    /// Fast back-end split of the solve (s): residuals + Jacobians + accumulation, landmark
    /// elimination, Cholesky of the reduced system + back-substitution, dogleg step, trial
    /// costs.
    pub linearize_s: f64,
    pub schur_s: f64,
    pub factorize_s: f64,
    pub dogleg_s: f64,
    pub cost_s: f64,
}

impl SmootherWork {
    /// `sum / updates` (0 without updates).
    pub fn mean(&self, sum: f64) -> f64 {
        if self.updates == 0 {
            0.0
        } else {
            sum / self.updates as f64
        }
    }
}

impl VioTimings {
    /// Sum of the top-level stages (front-end, input, bookkeeping, triangulation, back-end).
    pub fn total_s(&self) -> f64 {
        self.frontend_s + self.input_s + self.bookkeeping_s + self.triangulation_s + self.smoother_s
    }
}

/// A source of camera-rate poses fed by the sensor streams.
pub trait VisualOdometry: Send {
    /// Name for reports.
    fn name(&self) -> &str;
    /// An IMU sample (for preintegration and the front-end's gyro prediction).
    fn push_imu(&mut self, imu: &ImuSample);
    /// A range reading (for range triangulation and the range factor).
    fn push_range(&mut self, range: &RangeSample);
    /// A frame; `prior` is the fused estimate at (about) the frame's time.
    fn push_image(&mut self, image: &Image, prior: &StateEstimate) -> VioOutput;
    /// A packet of events; `prior` as for frames.
    fn push_events(&mut self, events: &EventPacket, prior: &StateEstimate) -> VioOutput;
    /// Stage timings so far.
    fn timings(&self) -> VioTimings {
        VioTimings::default()
    }
}
