//! # ftq-sim
//!
//! The lab: a rigid-body quadrotor with rotor failure, IMU at a lever arm, range sensor, and frame
//! and event cameras rendered over a textured ground plane under a given illuminance (lux).
//!
//! - [`dynamics`]: the plant (paper eq. 1-2, motor lag, drag, damping, gyroscopic moment, RK4)
//!   and the relaxed-hover equilibrium used to calibrate the yaw damping;
//! - [`imu`]: eq. (15) at the lever arm with white noise, bias random walk and saturation;
//! - [`range`]: slant range along `-z_B` to the ground with noise, limits and dropouts;
//! - [`world`]: the Lambertian ground, its mip-mapped texture (procedural or PNG) and lighting;
//! - [`render`]: bearing tables, ray / ground intersection, pose history;
//! - [`batch`]: the cameras' pixel loops eight pixels at a time (AVX2 when available, identical
//!   results either way);
//! - [`frame_camera`]: exposure, gain, auto-exposure, motion blur, shot / read noise, 8 bits;
//! - [`event_camera`]: ESIM threshold crossings on a v2e photoreceptor with noise (the
//!   pixel update in `event_pixel`, eight pixels at a time; the input from a log-domain copy
//!   of the texture; events as packed keys ordered by the parallel bucket sort of `radix`);
//! - [`scenario`]: the TOML scenario; [`simulator`]: everything advanced by the closed loop;
//! - [`fidelity`]: the checks behind `ftq sim-check` (blur, sampling convergence, lux sweep,
//!   spin after failure);
//! - [`fastmath`]: inline `ln` / `exp` / `floor` for the pixel loops; [`normal`]: bulk
//!   Box-Muller normals for the frame camera's noise.
//!
//! Quick start (closed loop, the controller is yours):
//!
//! ```no_run
//! use ftq_sim::{Scenario, Simulator};
//! let sc = Scenario::from_file("scenario.toml").unwrap();
//! let mut sim = Simulator::new(&sc).unwrap();
//! let mut cmd = [sc.dynamics.vehicle.hover_thrust_per_rotor(); 4];
//! let mut t = 0;
//! while t < (sc.duration_s * 1e9) as i64 {
//!     t += 5_000_000;
//!     for msg in sim.step(&cmd, t).unwrap() {
//!         // feed the estimator; compute the next `cmd`
//!         let _ = (&msg, &mut cmd);
//!     }
//! }
//! ```

// Index loops over the four rotors / pixel arrays read like the math; nested `if let` / `if`
// keeps the physical conditions apart.
#![allow(clippy::needless_range_loop, clippy::collapsible_if)]

pub mod batch;
pub mod blur;
pub mod dynamics;
pub mod error;
pub mod event_camera;
mod event_pixel;
pub mod fastmath;
pub mod fidelity;
pub mod frame_camera;
pub mod imu;
pub mod normal;
mod radix;
pub mod range;
pub mod render;
pub mod scenario;
pub mod simulator;
pub mod world;

pub use dynamics::{DynamicsParams, Quadrotor, RelaxedHover, RigidBodyState, relaxed_hover};
pub use error::SimError;
pub use scenario::{CameraChoice, Scenario};
pub use simulator::{Simulator, to_streams};
