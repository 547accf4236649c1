//! Trajectory metrics that agree with evo 1.38 and rpg_trajectory_evaluation.
//!
//! - [`associate`]: pairing poses by time stamp (evo's nearest-neighbour association, or
//!   rpg_trajectory_evaluation's greedy one-to-one matching);
//! - [`align`]: alignment of the estimate to the reference: none, SE(3) and Sim(3) (Umeyama 1991),
//!   position + yaw (4-DoF);
//! - [`stats`]: rmse, mean, median, std (population), min, max;
//! - [`ape`]: absolute trajectory error (translation, rotation angle);
//! - [`rpe`]: relative pose error per frame delta or travelled distance (evo), and relative error
//!   over sub-trajectory lengths (rpg_trajectory_evaluation);
//! - [`scale`]: the local metric scale (Sim(3) over short windows, blind to slow yaw drift);
//! - [`evaluate`]: the whole evaluation behind `ftq eval`.

pub mod align;
pub mod ape;
pub mod associate;
pub mod rpe;
pub mod scale;
pub mod stats;

pub use align::{AlignMethod, Alignment, align};
pub use associate::{AssocMethod, associate};
pub use scale::{LocalScale, LocalScaleOptions, local_scale};
pub use stats::Stats;

use crate::traj_files::Trajectory;
use serde::Serialize;
use thiserror::Error;

/// Problems of an evaluation.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum MetricsError {
    #[error(
        "no matching time stamps within {max_diff} s ({ref_len} reference, {est_len} estimated poses)"
    )]
    NoMatches {
        max_diff: f64,
        ref_len: usize,
        est_len: usize,
    },
    #[error("alignment needs at least {need} matched poses, got {got}")]
    TooFewPoses { need: usize, got: usize },
    #[error("degenerate point set: Umeyama alignment is not possible (rank of the covariance < 2)")]
    Degenerate,
    #[error("trajectories differ in length ({0} vs {1}) and cannot be paired by index")]
    LengthMismatch(usize, usize),
    #[error("{0}")]
    Empty(String),
}

/// Options of [`evaluate`].
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    pub assoc: AssocMethod,
    /// Largest time difference of an associated pair (s).
    pub max_diff: f64,
    pub align: AlignMethod,
    /// Pair poses by index instead of time (KITTI).
    pub by_index: bool,
    /// RPE step.
    pub rpe_delta: f64,
    pub rpe_unit: rpe::DeltaUnit,
    /// Sub-trajectory lengths (m) for the rpg relative error; empty: 10..50 % of the reference
    /// length (rpg's default).
    pub sub_trajectory_lengths: Vec<f64>,
}

impl Default for EvalOptions {
    fn default() -> Self {
        Self {
            assoc: AssocMethod::Nearest,
            max_diff: 0.01,
            align: AlignMethod::None,
            by_index: false,
            rpe_delta: 1.0,
            rpe_unit: rpe::DeltaUnit::Frames,
            sub_trajectory_lengths: Vec::new(),
        }
    }
}

/// Result of [`evaluate`] (the JSON of `ftq eval --json`).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalResult {
    pub matches: usize,
    pub align: String,
    /// Alignment scale (1 unless Sim(3)).
    pub scale: f64,
    pub ate_trans: Stats,
    pub ate_rot_deg: Stats,
    pub rpe: rpe::RpeResult,
    pub rpe_sub_trajectories: Vec<rpe::SubTrajectoryError>,
}

/// Associate, align, and compute ATE, RPE and the sub-trajectory relative errors.
///
/// The full reference (not only the matched poses) sets the default sub-trajectory lengths, as
/// in rpg_trajectory_evaluation.
pub fn evaluate(
    reference: &Trajectory,
    estimate: &Trajectory,
    o: &EvalOptions,
) -> Result<EvalResult, MetricsError> {
    let (r, e) = if o.by_index {
        if reference.len() != estimate.len() {
            return Err(MetricsError::LengthMismatch(
                reference.len(),
                estimate.len(),
            ));
        }
        (reference.clone(), estimate.clone())
    } else {
        let (ir, ie) = associate(&reference.t, &estimate.t, o.max_diff, o.assoc);
        if ir.is_empty() {
            return Err(MetricsError::NoMatches {
                max_diff: o.max_diff,
                ref_len: reference.len(),
                est_len: estimate.len(),
            });
        }
        (reference.select(&ir), estimate.select(&ie))
    };
    if r.is_empty() {
        return Err(MetricsError::Empty("empty trajectories".into()));
    }
    let al = align(&r, &e, o.align)?;
    let e_al = al.apply(&e);
    let ate_trans = Stats::of(&ape::translation_errors(&r, &e_al));
    let ate_rot_deg = Stats::of(&ape::rotation_errors_deg(&r, &e_al));
    let rpe = rpe::rpe(&r, &e_al, o.rpe_delta, o.rpe_unit)?;
    let lengths = if o.sub_trajectory_lengths.is_empty() {
        rpe::default_sub_trajectory_lengths(reference.length())
    } else {
        o.sub_trajectory_lengths.clone()
    };
    let subs = lengths
        .iter()
        .filter_map(|&d| rpe::sub_trajectory_error(&r, &e, al.scale, d))
        .collect();
    Ok(EvalResult {
        matches: r.len(),
        align: o.align.name().into(),
        scale: al.scale,
        ate_trans,
        ate_rot_deg,
        rpe,
        rpe_sub_trajectories: subs,
    })
}
