//! The [`Controller`] trait every controller implements, and its input/output types.
//!
//! A controller maps a state estimate, a [`Reference`] and the time to four rotor thrusts. It
//! knows which rotor has failed (told by the scenario through [`Controller::set_failed_rotor`],
//! or found by its own detector when enabled) and never panics: on non-finite input or an
//! internal failure it returns its last safe command with [`ControlOutput::error`] set.

pub use crate::position::Reference;
use ftq_core::msg::StateEstimate;
use nalgebra::Vector3;

/// Why a step did not produce a fresh command (the output then holds the last safe command).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    #[error("controller: non-finite input in {0}")]
    NonFiniteInput(&'static str),
    #[error("controller: time went backwards ({prev_s} s -> {t_s} s)")]
    TimeWentBackwards { prev_s: f64, t_s: f64 },
    #[error("controller: rotor index {0} is not in 0..=3")]
    BadRotor(usize),
    #[error("controller: inner law failed: {0}")]
    Law(String),
    #[error("controller: allocation failed: {0}")]
    Allocation(#[from] crate::allocation::AllocationError),
    #[error("controller: computed a non-finite command")]
    NonFiniteOutput,
}

/// Which regime the controller is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// All four rotors, full attitude control with yaw.
    Nominal,
    /// Rotor `failed` is lost: reduced attitude, spinning, three-rotor allocation.
    FaultTolerant { failed: usize },
}

/// Internals of one step, for logging and plots.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[allow(non_snake_case)]
pub struct Diagnostics {
    /// Reference actually tracked (after the optional sigmoid filter).
    pub p_ref: Vector3<f64>,
    /// Desired acceleration (world).
    pub a_des: Vector3<f64>,
    /// Desired thrust direction (world).
    pub n_des_W: Vector3<f64>,
    /// Reduced attitude h (body); zero in nominal mode.
    pub h_B: Vector3<f64>,
    /// Primary axis (body); z in nominal mode.
    pub n_fix_B: Vector3<f64>,
    /// Desired `[T, tau_x, tau_y, tau_z]` (tau_z = 0 after a failure).
    pub wrench: [f64; 4],
    /// The position integral's contribution `ki int (p_ref - p) dt` to `a_des` (world, m/s^2);
    /// zero in nominal mode.
    pub position_integral: Vector3<f64>,
    /// The allocation hit a bound.
    pub saturated: bool,
    /// The QP failed and the clipped exact allocation was used.
    pub qp_fallback: bool,
}

/// The result of one controller step.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlOutput {
    /// Rotor thrust commands (N), rotor order of DESIGN.md; always finite and in bounds.
    pub thrust: [f64; 4],
    /// Regime of this step.
    pub mode: Mode,
    /// Set when the command is the held last safe command rather than a fresh one.
    pub error: Option<ControlError>,
    /// Internals (those of the last successful step when `error` is set).
    pub diagnostics: Diagnostics,
}

/// A controller: (state estimate, reference, time) -> rotor thrusts.
pub trait Controller: Send + std::fmt::Debug {
    /// Short name ("ndi", "lqr").
    fn name(&self) -> &'static str;

    /// One control step at time `t_s` (seconds, non-decreasing).
    fn update(
        &mut self,
        t_s: f64,
        estimate: &StateEstimate,
        reference: &Reference,
    ) -> ControlOutput;

    /// Declare rotor `rotor` failed from time `t_s` (the scenario's knowledge). Switches to the
    /// fault-tolerant mode; the primary-axis schedule counts from `t_s`.
    fn set_failed_rotor(&mut self, rotor: usize, t_s: f64) -> Result<(), ControlError>;

    /// The failed rotor the controller acts on (declared or detected).
    fn failed_rotor(&self) -> Option<usize>;

    /// The detector's finding, when detection is enabled and a failure was detected.
    fn detection(&self) -> Option<crate::detection::Detection>;

    /// Back to the initial state: nominal mode, integrators cleared, no failure.
    fn reset(&mut self);
}
