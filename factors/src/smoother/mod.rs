//! The keyframe fixed-lag smoother of the VIO back-end (Sun et al. 2021, Sec. IV).
//!
//! # Window
//!
//! The window holds up to `K` keyframes ([`WindowConfig::keyframes`], default 10) plus the
//! newest non-keyframes ([`WindowConfig::recent_frames`], default 3). Each frame carries a pose
//! `x` ([`ftq_solver::SE3`], `T_WB`), a velocity `v` and an IMU bias `b = [b_a; b_g]`; consecutive
//! frames are tied by an [`crate::ImuFactor`] (with the bias random walk). Landmarks `l` (world
//! points, keyed by track id) are shared across the window; each observation is a
//! [`crate::ReprojectionFactor`] (Huber, 1 px by default), and each observation from a frame with
//! a valid range reading also gets a [`crate::RangeHeightFactor`] (`w = 10`), the third term of
//! the paper's cost (14).
//!
//! A new frame is a keyframe when the mean rotation-compensated parallax of the tracks it
//! shares with the newest keyframe exceeds [`KeyframeConfig::min_parallax_rad`], when too few
//! tracks are shared, or when [`KeyframeConfig::max_interval_s`] has passed. When there are more
//! than `recent_frames` non-keyframes, the oldest one is removed and its IMU samples are
//! appended to the previous frame's segment (re-integrated at that frame's bias). When there are
//! more than `K` keyframes the oldest frame leaves:
//! - [`Marginalization::Drop`] (default, the paper): its factors are dropped; the new oldest
//!   frame's position and its rotation about world z are fixed at their current estimates
//!   ([`FixationConfig`], [`crate::PositionWorldYawFactor`]; tilt free, so that the window's
//!   tilt corrections of that frame do not rotate the window in yaw, as fixing its ZYX yaw did
//!   on a tilted spinning body) with a weak prior on its bias;
//! - [`Marginalization::Schur`]: its pose, velocity and bias are marginalized out of its priors
//!   and its IMU factor into a Gaussian prior on the next frame ([`marginal`]); its visual
//!   factors are dropped so that landmarks stay independent for the Schur solver.
//!
//! # Solve
//!
//! At every frame the state is predicted by the IMU (each interval between two IMU samples
//! integrated with their mean, the trapezoidal rule: holding a sample over its interval delays
//! the rate by half a sample, see `window::imu_segment`), new tracks get an initial point from the
//! caller's initializer (e.g. [`ground_plane_initializer`]), segments whose start bias moved far
//! are re-integrated, and the window is optimized with the iteration budget of
//! [`SolverConfig`] (default dogleg, 3 iterations, Schur complement on landmarks); with
//! [`SolveSchedule::Keyframes`] ([`SmootherConfig::solve`]) only at keyframes (and at least every
//! `max_unsolved_frames + 1`-th frame), the frames in between keeping their IMU prediction
//! ([`FrameEstimate::solved`] false) for the caller to refine by a motion-only solve against
//! [`Smoother::solved_landmarks`]; [`SmootherConfig::min_solve_interval_frames`] defers a
//! keyframe's solve until that many frames have passed since the previous one (a bound on the
//! solve rate). [`LandmarkConfig::max_solved`] caps the landmarks of one optimization (the newest
//! frame's first, then the longest tracks), [`SolverConfig::function_tolerance`] stops the
//! dogleg after a step that decreased the cost by less than that fraction. Landmarks
//! enter the optimization once seen in [`LandmarkConfig::min_observations`] frames; after the
//! solve, observations behind the camera or with large reprojection errors are removed.
//!
//! # Use
//!
//! ```no_run
//! # use std::sync::Arc;
//! # use ftq_core::camera::*;
//! # use ftq_factors::smoother::*;
//! # use ftq_factors::imu::{NavState, ImuBias};
//! # fn demo(initial: NavState, frames: Vec<(i64, Vec<ftq_core::msg::ImuSample>, Vec<(u64, nalgebra::Vector2<f64>)>, Option<f64>)>) -> Result<(), SmootherError> {
//! let info = reference_frame_camera();
//! let camera = Arc::new(AnyCamera::from_info(&info).unwrap());
//! let ext = Extrinsic::from_info(&info).unwrap();
//! let mut smoother = Smoother::new(SmootherConfig::default(), camera.clone(), ext, initial, ImuBias::default())?;
//! let mut init = ground_plane_initializer(camera, ext);
//! for (t_ns, imu, obs, range) in &frames {
//!     let est = smoother.add_frame(
//!         &FrameInput { t_ns: *t_ns, imu, observations: obs, range_m: *range, roll_pitch: None },
//!         &mut init,
//!     )?;
//!     println!("{:?}", est.state.p_BinW);
//! }
//! # Ok(()) }
//! ```

pub mod config;
pub mod fast;
pub mod marginal;
mod reduced;
mod window;

#[cfg(test)]
mod tests;

use std::sync::Arc;

use ftq_core::camera::{Camera, Extrinsic};
use nalgebra::Vector3;

pub use config::*;
pub use window::{FrameEstimate, FrameInput, LandmarkRequest, Smoother, SmootherError};

/// A landmark initializer intersecting the pixel's ray with the ground plane below the body at
/// the measured height (`z = p_z - h`), the range-based triangulation of the paper for a flat
/// ground. Returns `None` without a range reading or when the ray does not hit the plane.
pub fn ground_plane_initializer<C: Camera + 'static>(
    camera: Arc<C>,
    extrinsic: Extrinsic,
) -> impl FnMut(&LandmarkRequest) -> Option<Vector3<f64>> {
    move |req: &LandmarkRequest| {
        let h = req.height_m?;
        let b_c = camera.unproject(&req.pixel)?;
        let r = req.state.R_WB;
        let d = r * extrinsic.R_BC * b_c;
        let o = req.state.p_BinW + r * extrinsic.p_CinB;
        let ground_z = req.state.p_BinW.z - h;
        if d.z.abs() < 1e-9 {
            return None;
        }
        let s = (ground_z - o.z) / d.z;
        (s > 0.0).then(|| o + s * d)
    }
}
