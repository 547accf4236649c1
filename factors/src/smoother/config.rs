//! The smoother's configuration: every weight and option in one serde struct, so that an
//! ablation is a config change (`range_factor.enabled = false`). Unknown keys are errors; missing
//! keys take the documented defaults.

use serde::{Deserialize, Serialize};

use crate::imu::PreintegrationParams;
use crate::imu::factor::ReintegrationThresholds;

use super::window::SmootherError;

/// Top-level smoother configuration (TOML / JSON via serde).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SmootherConfig {
    pub window: WindowConfig,
    pub keyframe: KeyframeConfig,
    pub solver: SolverConfig,
    pub imu: ImuConfig,
    pub reprojection: ReprojectionConfig,
    pub range_factor: RangeFactorConfig,
    pub fixation: FixationConfig,
    pub attitude_prior: AttitudePriorConfig,
    pub initial_prior: InitialPriorConfig,
    pub landmarks: LandmarkConfig,
    /// What happens to the oldest keyframe's state when it leaves the window. Default `drop`
    /// (the paper).
    pub marginalization: Marginalization,
    /// When the window is optimized. Default `every_frame`.
    pub solve: SolveSchedule,
    /// With `solve = "keyframes"`: at most this many frames in a row are left unsolved; the
    /// next one is solved even when it is not a keyframe. Default 4 (at least every 5th frame).
    pub max_unsolved_frames: usize,
    /// With `solve = "keyframes"`: a keyframe fewer than this many frames after the last solve
    /// is not solved at once; the solve waits until this many frames have passed (then the
    /// pending keyframe is solved with the frames since). Bounds the solve rate, e.g. 3 = at most
    /// every 3rd frame (16.7 Hz at 50 Hz). Default 1 (every keyframe is solved). At least 1,
    /// and with `solve = "keyframes"` at most `max_unsolved_frames + 1` (solves are never
    /// further apart than that; [`SmootherConfig::validate`]).
    pub min_solve_interval_frames: usize,
}

impl Default for SmootherConfig {
    fn default() -> Self {
        SmootherConfig {
            window: WindowConfig::default(),
            keyframe: KeyframeConfig::default(),
            solver: SolverConfig::default(),
            imu: ImuConfig::default(),
            reprojection: ReprojectionConfig::default(),
            range_factor: RangeFactorConfig::default(),
            fixation: FixationConfig::default(),
            attitude_prior: AttitudePriorConfig::default(),
            initial_prior: InitialPriorConfig::default(),
            landmarks: LandmarkConfig::default(),
            marginalization: Marginalization::default(),
            solve: SolveSchedule::default(),
            max_unsolved_frames: 4,
            min_solve_interval_frames: 1,
        }
    }
}

impl SmootherConfig {
    /// Check the values ([`Smoother::new`](super::Smoother::new) calls this; callers that load
    /// a configuration call it to report a bad one at load time). The error is a
    /// [`SmootherError::Config`] whose message starts with the offending key's path
    /// (`window.keyframes`, `min_solve_interval_frames`, ...).
    ///
    /// Besides the ranges of single keys, with `solve = "keyframes"` two combinations that
    /// would silently change the schedule are rejected:
    /// - `min_solve_interval_frames > max_unsolved_frames + 1`: after `max_unsolved_frames`
    ///   unsolved frames the next frame is solved anyway, so solves are never further apart than
    ///   `max_unsolved_frames + 1` frames and a longer interval has no effect;
    /// - `0 < landmarks.max_solved < keyframe.min_tracked`: a frame is left unsolved only when
    ///   it observes at least `keyframe.min_tracked` solved landmarks, and at most
    ///   `landmarks.max_solved` are solved, so every frame would be solved.
    pub fn validate(&self) -> Result<(), SmootherError> {
        let err = |m: String| Err(SmootherError::Config(m));
        if self.window.keyframes < 2 {
            return err(format!(
                "window.keyframes = {} must be at least 2",
                self.window.keyframes
            ));
        }
        if self.solver.max_iterations == 0 {
            return err("solver.max_iterations must be positive".into());
        }
        if self.min_solve_interval_frames == 0 {
            return err("min_solve_interval_frames must be at least 1".into());
        }
        let ft = self.solver.function_tolerance;
        if !(ft.is_finite() && ft >= 0.0) {
            return err(format!(
                "solver.function_tolerance = {ft} must be finite and >= 0"
            ));
        }
        for (name, v) in [
            ("reprojection.sigma_px", self.reprojection.sigma_px),
            ("range_factor.sqrt_info", self.range_factor.sqrt_info),
            ("fixation.sigma_position_m", self.fixation.sigma_position_m),
            ("fixation.sigma_yaw_rad", self.fixation.sigma_yaw_rad),
            ("attitude_prior.sigma_rad", self.attitude_prior.sigma_rad),
            (
                "initial_prior.sigma_rotation_rad",
                self.initial_prior.sigma_rotation_rad,
            ),
            (
                "initial_prior.sigma_position_m",
                self.initial_prior.sigma_position_m,
            ),
            (
                "initial_prior.sigma_velocity",
                self.initial_prior.sigma_velocity,
            ),
            (
                "initial_prior.sigma_acc_bias",
                self.initial_prior.sigma_acc_bias,
            ),
            (
                "initial_prior.sigma_gyro_bias",
                self.initial_prior.sigma_gyro_bias,
            ),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return err(format!("{name} = {v} must be positive"));
            }
        }
        if self.solve == SolveSchedule::Keyframes {
            if self.min_solve_interval_frames > self.max_unsolved_frames.saturating_add(1) {
                return err(format!(
                    "min_solve_interval_frames = {} must be at most max_unsolved_frames + 1 = {} \
                     with solve = \"keyframes\" (a frame is solved anyway after \
                     max_unsolved_frames unsolved frames, so a longer interval has no effect)",
                    self.min_solve_interval_frames,
                    self.max_unsolved_frames.saturating_add(1)
                ));
            }
            let (cap, min) = (self.landmarks.max_solved, self.keyframe.min_tracked);
            if cap > 0 && cap < min {
                return err(format!(
                    "landmarks.max_solved = {cap} must be 0 (all) or at least \
                     keyframe.min_tracked = {min} with solve = \"keyframes\" (a frame that \
                     observes fewer than keyframe.min_tracked solved landmarks is always solved, \
                     so every frame would be)"
                ));
            }
        }
        Ok(())
    }
}

/// Which frames trigger a window optimization.
///
/// A solve costs the window size x iterations x residuals (~1 ms for 10 keyframes and ~700
/// reprojection residuals); a non-keyframe adds little information that the next keyframe's
/// solve would not also use (it stays in the window as a recent frame and is refined then).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SolveSchedule {
    /// Optimize the window at every frame.
    #[default]
    EveryFrame,
    /// Optimize only when the new frame is a keyframe, when
    /// [`SmootherConfig::max_unsolved_frames`] frames in a row were left unsolved, or when the
    /// new frame observes fewer than [`KeyframeConfig::min_tracked`] landmarks of the last
    /// solve (after the start or a loss, before the window has solved landmarks). An unsolved
    /// frame is still added to the window (landmarks initialized, IMU segment kept); its
    /// estimate is the IMU prediction from the previous frame ([`FrameEstimate::solved`](super::FrameEstimate::solved) is
    /// false), which the caller may refine by a motion-only solve against
    /// [`Smoother::solved_landmarks`](super::Smoother::solved_landmarks).
    Keyframes,
}

/// Window size.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindowConfig {
    /// Keyframes kept (K). Default 10.
    pub keyframes: usize,
    /// Newest non-keyframes kept besides the keyframes. Default 3.
    pub recent_frames: usize,
}

impl Default for WindowConfig {
    fn default() -> Self {
        WindowConfig {
            keyframes: 10,
            recent_frames: 3,
        }
    }
}

/// Keyframe selection: a new frame becomes a keyframe when any criterion holds (compared with
/// the newest keyframe).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct KeyframeConfig {
    /// Mean rotation-compensated parallax of the common tracks (rad). Default 0.03 (about 7 px
    /// at the frame camera's focal length).
    pub min_parallax_rad: f64,
    /// Fewer common tracks than this. Default 20.
    pub min_tracked: usize,
    /// Fewer common tracks than this fraction of the keyframe's. Default 0.5.
    pub min_tracked_fraction: f64,
    /// Time since the keyframe (s). Default 0.5.
    pub max_interval_s: f64,
}

impl Default for KeyframeConfig {
    fn default() -> Self {
        KeyframeConfig {
            min_parallax_rad: 0.03,
            min_tracked: 20,
            min_tracked_fraction: 0.5,
            max_interval_s: 0.5,
        }
    }
}

/// Nonlinear optimizer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Optimizer {
    #[default]
    Dogleg,
    LevenbergMarquardt,
    GaussNewton,
}

/// Linear solver.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LinearSolver {
    /// Schur complement on the landmarks.
    #[default]
    Schur,
    /// Sparse Cholesky of the full system.
    SparseCholesky,
    /// Dense Cholesky.
    Dense,
}

/// Which implementation solves the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Backend {
    /// The window-specialised dogleg + Schur solver of [`super::fast`] (same cost and steps as
    /// the generic path; used when the optimizer is dogleg, the linear solver Schur and the
    /// fixation not `hold_pose`).
    #[default]
    Fast,
    /// A factor graph solved by `ftq_solver::optimize` (any optimizer / linear solver).
    Generic,
}

/// Solve at every frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SolverConfig {
    /// Default fast.
    pub backend: Backend,
    /// Default dogleg.
    pub optimizer: Optimizer,
    /// Default Schur complement on landmarks.
    pub linear_solver: LinearSolver,
    /// Iteration budget per frame. Default 3.
    pub max_iterations: usize,
    /// Initial trust radius (dogleg Delta, LM mu). Default 1.0 (the estimate is predicted
    /// well by the IMU, so steps are small).
    pub initial_trust_radius: f64,
    /// Stop after an accepted step that decreased the cost by at most this fraction of it (the
    /// remaining iterations would gain little). Default 1e-8 (`ftq_solver`'s default).
    pub function_tolerance: f64,
}

impl Default for SolverConfig {
    fn default() -> Self {
        SolverConfig {
            backend: Backend::Fast,
            optimizer: Optimizer::Dogleg,
            linear_solver: LinearSolver::Schur,
            max_iterations: 3,
            initial_trust_radius: 1.0,
            function_tolerance: 1e-8,
        }
    }
}

/// IMU model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct ImuConfig {
    /// Gravity, noise densities, integration scheme (defaults: EuRoC ADIS16448 densities,
    /// GTSAM's tangent scheme).
    pub preintegration: PreintegrationParams,
    /// Re-integrate a segment when its start bias moved further than this from the
    /// linearization bias (defaults 0.05 m/s^2, 0.005 rad/s).
    pub reintegration: ReintegrationThresholds,
}

/// Robust kernel of the reprojection residuals.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Kernel {
    #[default]
    Huber,
    Cauchy,
    None,
}

/// Reprojection factors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReprojectionConfig {
    /// Pixel standard deviation. Default 1.0.
    pub sigma_px: f64,
    /// Default Huber.
    pub kernel: Kernel,
    /// Kernel scale in pixels. Default 1.0.
    pub kernel_scale_px: f64,
    /// Residual (px per component) while a point is behind the camera. Default 100.
    pub behind_penalty_px: f64,
}

impl Default for ReprojectionConfig {
    fn default() -> Self {
        ReprojectionConfig {
            sigma_px: 1.0,
            kernel: Kernel::Huber,
            kernel_scale_px: 1.0,
            behind_penalty_px: crate::reprojection::DEFAULT_BEHIND_PENALTY_PX,
        }
    }
}

/// The range-height factor of the paper's eq. (14).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RangeFactorConfig {
    /// Default true (the paper uses it); set false for the ablation.
    pub enabled: bool,
    /// Sqrt-information weight w (1/m). Default 10 (paper).
    pub sqrt_info: f64,
    /// Readings outside [min, max] are ignored (m). Defaults 0.1 and 14 (TeraRanger One).
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// At most this many landmarks per frame get a range factor (0 = all). Default 0.
    pub max_landmarks_per_frame: usize,
    /// Range sensor position in the body (m). Default 0 (body origin).
    pub offset_in_body: [f64; 3],
}

impl Default for RangeFactorConfig {
    fn default() -> Self {
        RangeFactorConfig {
            enabled: true,
            sqrt_info: 10.0,
            min_range_m: 0.1,
            max_range_m: 14.0,
            max_landmarks_per_frame: 0,
            offset_in_body: [0.0; 3],
        }
    }
}

/// Gauge fixation of the oldest frame (drop mode; with marginalization the prior carries it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum FixationMode {
    /// Soft position + rotation-about-world-z factor at the oldest frame's estimate
    /// ([`crate::PositionWorldYawFactor`]: the paper's position + yaw gauge, with the tilt left
    /// free in the world frame, so that tilt corrections of the oldest frame do not rotate the
    /// window in yaw; see [`crate::priors`]).
    #[default]
    PositionWorldYaw,
    /// Soft position + ZYX-yaw factor at the oldest frame's estimate
    /// ([`crate::PositionYawFactor`]; the default before: on a tilted spinning vehicle every
    /// tilt correction of the oldest frame becomes a yaw step of the window).
    PositionYaw,
    /// Hold the oldest pose constant (position, yaw, roll and pitch).
    HoldPose,
    /// No fixation.
    None,
}

/// Fixation weights.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FixationConfig {
    /// Default position_world_yaw.
    pub mode: FixationMode,
    /// Sigma of the position fixation (m). Default 1e-3.
    pub sigma_position_m: f64,
    /// Sigma of the yaw fixation (rad). Default 1e-3.
    pub sigma_yaw_rad: f64,
    /// Weak prior on the oldest frame's bias at its estimate (sigmas, m/s^2 and rad/s); 0 turns
    /// it off. Defaults 0.1 and 0.01.
    pub bias_sigma_acc: f64,
    pub bias_sigma_gyro: f64,
}

impl Default for FixationConfig {
    fn default() -> Self {
        FixationConfig {
            mode: FixationMode::PositionWorldYaw,
            sigma_position_m: 1e-3,
            sigma_yaw_rad: 1e-3,
            bias_sigma_acc: 0.1,
            bias_sigma_gyro: 0.01,
        }
    }
}

/// Roll/pitch prior from the attitude filter on every frame that gives one.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AttitudePriorConfig {
    /// Default false (the paper uses roll/pitch only inside the range factor).
    pub enabled: bool,
    /// Sigma on the up direction (rad). Default 0.02.
    pub sigma_rad: f64,
}

impl Default for AttitudePriorConfig {
    fn default() -> Self {
        AttitudePriorConfig {
            enabled: false,
            sigma_rad: 0.02,
        }
    }
}

/// Priors on the very first frame (its initial state).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct InitialPriorConfig {
    /// Defaults: rotation 0.01 rad, position 0.01 m, velocity 0.1 m/s, biases 0.1 m/s^2 and
    /// 0.01 rad/s.
    pub sigma_rotation_rad: f64,
    pub sigma_position_m: f64,
    pub sigma_velocity: f64,
    pub sigma_acc_bias: f64,
    pub sigma_gyro_bias: f64,
}

impl Default for InitialPriorConfig {
    fn default() -> Self {
        InitialPriorConfig {
            sigma_rotation_rad: 0.01,
            sigma_position_m: 0.01,
            sigma_velocity: 0.1,
            sigma_acc_bias: 0.1,
            sigma_gyro_bias: 0.01,
        }
    }
}

/// Landmark handling.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LandmarkConfig {
    /// Observations in the window before a landmark enters the optimization. Default 2.
    pub min_observations: usize,
    /// Weak prior at the landmark's initial guess (m); regularizes landmarks seen with little
    /// parallax. 0 turns it off. Default 2.0.
    pub prior_sigma_m: f64,
    /// After a solve, observations with a larger reprojection error (px) are removed. Default 10.
    pub max_reprojection_error_px: f64,
    /// At most this many landmarks enter one optimization (0 = all). Chosen are first those
    /// the newest frame observes (the pose the caller uses), then those with the most window
    /// observations (longest tracks: the best-conditioned points and the ones tying the most
    /// frames together), ties by track id; the others keep their
    /// positions and are not used by [`crate::smoother::Smoother::solved_landmarks`] until a
    /// later solve takes them. The linearization, Schur elimination and trial costs scale with
    /// the observations of the chosen landmarks. Default 0. With `solve = "keyframes"` it must
    /// be 0 or at least [`KeyframeConfig::min_tracked`] ([`SmootherConfig::validate`]): a
    /// smaller cap would leave every frame with too few solved landmarks to skip its solve.
    pub max_solved: usize,
}

impl Default for LandmarkConfig {
    fn default() -> Self {
        LandmarkConfig {
            min_observations: 2,
            prior_sigma_m: 2.0,
            max_reprojection_error_px: 10.0,
            max_solved: 0,
        }
    }
}

/// States leaving the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Marginalization {
    /// Drop them (paper); the new oldest frame is fixed by [`FixationConfig`].
    #[default]
    Drop,
    /// Marginalize the oldest state's pose, velocity and bias into a Gaussian prior on the next
    /// state (Schur complement of its IMU factor and priors; its visual factors are dropped so
    /// that landmarks stay independent for the Schur solver).
    Schur,
}
