//! # ftq-factors
//!
//! Factors of the VIO back-end on top of ftq-solver, and the sliding-window smoother.
//!
//! - [`imu`]: on-manifold IMU preintegration ([`imu::Preintegrated`]: one sample `(acc, gyro, dt)`
//!   at a time, GTSAM's default tangent scheme or Forster's manifold scheme, first-order bias
//!   Jacobians, covariance from continuous noise densities, `predict`), EuRoC-format prediction
//!   ([`imu::euroc`], what `ftq imu-predict` runs) and the [`ImuFactor`] (15-dim residual over
//!   pose/velocity/bias at i and j with the bias random walk; [`ImuSegment`] keeps the raw
//!   samples for re-integration);
//! - [`reprojection`]: [`ReprojectionFactor`] over (pose `T_WB`, world landmark) through `T_BC`,
//!   generic over `ftq_core::camera::Camera`, explicit behind-camera handling;
//! - [`range_height`]: [`RangeHeightFactor`], the third term of Sun et al. (2021) eq. (14);
//! - [`priors`]: [`PositionWorldYawFactor`] (fixation of the oldest frame), [`PositionYawFactor`]
//!   (its ZYX-yaw variant), [`GravityDirectionFactor`]
//!   (roll/pitch prior); generic priors are `ftq_solver::PriorFactor`;
//! - [`smoother`]: the keyframe fixed-lag smoother ([`smoother::Smoother`],
//!   [`smoother::SmootherConfig`]);
//! - [`synthetic`]: a spinning-hover scenario over a flat textured ground for tests and benches.
//!
//! Camera models live in `ftq_core::camera` (the simulator and front-ends need them without
//! this crate). Variables follow ftq-solver: poses `SE3` with `(R Exp(dR), p + R dp)`,
//! velocities `VectorN<3>`, biases `VectorN<6>` = `[b_a; b_g]`, landmarks `VectorN<3>`. Every
//! factor's Jacobians are checked against finite differences in the tests.

pub mod imu;
pub mod priors;
pub mod range_height;
pub mod reprojection;

pub use imu::factor::{ImuFactor, ImuInterval, ImuSegment, ReintegrationThresholds};
pub use priors::{GravityDirectionFactor, PositionWorldYawFactor, PositionYawFactor};
pub use range_height::{RangeHeightFactor, height_from_range};
pub use reprojection::ReprojectionFactor;
pub mod smoother;
pub mod synthetic;
