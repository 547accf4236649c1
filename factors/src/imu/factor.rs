//! The IMU factor over `(pose_i, vel_i, bias_i, pose_j, vel_j, bias_j)` with the bias random
//! walk (GTSAM's `CombinedImuFactor` structure, Forster et al.'s residuals).
//!
//! Variables: poses [`SE3`] `T_WB = (R, p)` with tangent `(dR, dp)` (`R Exp(dR)`, `p + R dp`),
//! velocities `v_BinW` ([`VectorN<3>`]), biases `[b_a; b_g]` ([`VectorN<6>`]). With the
//! preintegrated measurement corrected to `b_i` (first order, [`Preintegrated::bias_corrected`]):
//! ```text
//! r_R = Log( DR(b_i)^T R_i^T R_j )
//! r_p = R_i^T (p_j - p_i - v_i T - g T^2 / 2) - Dp(b_i)
//! r_v = R_i^T (v_j - v_i - g T) - Dv(b_i)
//! r_b = b_j - b_i
//! ```
//! stacked as `[r_R, r_p, r_v, r_b]` (15). Analytic Jacobians, with `E = DR^T R_i^T R_j`,
//! `J = J_r^-1(r_R)` and `DR(b + e) = DR(b) Exp(K e)`:
//! ```text
//! dr_R/ddR_i = -J R_j^T R_i      dr_R/ddR_j = J       dr_R/db_i = -J E^T K
//! dr_p/ddR_i = [R_i^T d_p]x      dr_p/ddp_i = -I      dr_p/ddp_j = R_i^T R_j
//! dr_p/dv_i  = -R_i^T T          dr_p/db_i  = -dDp/db
//! dr_v/ddR_i = [R_i^T d_v]x      dr_v/dv_i  = -R_i^T  dr_v/dv_j = R_i^T   dr_v/db_i = -dDv/db
//! dr_b/db_i  = -I                dr_b/db_j  = I
//! ```
//! The noise ([`ImuFactor::noise_model`]) is the preintegration covariance (right-perturbation
//! coordinates) with the random walk `diag(sigma_ba^2, sigma_bg^2) T` on `r_b`.
//!
//! Re-integration: the first-order bias correction is accurate near the linearization bias
//! `b^`; [`needs_reintegration`] tells when `b_i` moved beyond the thresholds and
//! [`ImuSegment::reintegrate`] re-runs the stored samples at the new bias (the smoother does this
//! between solves).

use std::sync::{Arc, OnceLock};

use ftq_core::so3;
use ftq_solver::factor::value;
use ftq_solver::{Factor, KeyId, Linearization, NoiseModel, SE3, SolverError, Values, VectorN};
use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, Vector3};

use super::preint::{ImuBias, PreintError, Preintegrated, PreintegrationParams};

/// One zero-order-held IMU interval: raw specific force, raw angular rate, duration (s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuInterval {
    pub acc: Vector3<f64>,
    pub gyro: Vector3<f64>,
    pub dt: f64,
}

/// The raw intervals between two states and their preintegration.
#[derive(Debug, Clone, PartialEq)]
pub struct ImuSegment {
    intervals: Vec<ImuInterval>,
    pim: Preintegrated,
    /// [`ImuFactor::sqrt_information`] of `pim`, computed on first use (None: not positive
    /// definite); cleared whenever the preintegration changes.
    sqrt_info: OnceLock<Option<SMatrix<f64, 15, 15>>>,
}

impl ImuSegment {
    /// Empty segment linearized at `bias_hat`.
    pub fn new(params: PreintegrationParams, bias_hat: ImuBias) -> Self {
        ImuSegment {
            intervals: Vec::new(),
            pim: Preintegrated::new(params, bias_hat),
            sqrt_info: OnceLock::new(),
        }
    }
    /// Append one interval (integrated immediately).
    pub fn push(&mut self, iv: ImuInterval) -> Result<(), PreintError> {
        self.pim.integrate(&iv.acc, &iv.gyro, iv.dt)?;
        self.sqrt_info = OnceLock::new();
        self.intervals.push(iv);
        Ok(())
    }
    /// Append all intervals of `other` (e.g. when the state between two segments is removed).
    pub fn append(&mut self, other: &ImuSegment) -> Result<(), PreintError> {
        for iv in &other.intervals {
            self.push(*iv)?;
        }
        Ok(())
    }
    /// Re-integrate every interval at a new linearization bias.
    pub fn reintegrate(&mut self, bias_hat: ImuBias) {
        self.sqrt_info = OnceLock::new();
        self.pim.reset(bias_hat);
        for iv in &self.intervals {
            // intervals were validated when pushed
            let _ = self.pim.integrate(&iv.acc, &iv.gyro, iv.dt);
        }
    }
    /// The preintegration.
    pub fn preintegrated(&self) -> &Preintegrated {
        &self.pim
    }
    /// The raw intervals.
    pub fn intervals(&self) -> &[ImuInterval] {
        &self.intervals
    }
    /// [`ImuFactor::sqrt_information`] of the preintegration, cached until the segment changes.
    pub fn sqrt_information(&self) -> Result<SMatrix<f64, 15, 15>, SolverError> {
        match self
            .sqrt_info
            .get_or_init(|| ImuFactor::sqrt_information(&self.pim).ok())
        {
            Some(w) => Ok(*w),
            None => ImuFactor::sqrt_information(&self.pim),
        }
    }
}

/// Re-integration thresholds on `|b_i - b^|` (per part, Euclidean norm).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReintegrationThresholds {
    /// Accelerometer bias change (m/s^2). Default 0.05.
    pub acc: f64,
    /// Gyroscope bias change (rad/s). Default 0.005.
    pub gyro: f64,
}

impl Default for ReintegrationThresholds {
    fn default() -> Self {
        ReintegrationThresholds {
            acc: 0.05,
            gyro: 0.005,
        }
    }
}

/// Whether `bias` moved far enough from the segment's linearization bias to re-integrate.
pub fn needs_reintegration(seg: &ImuSegment, bias: &ImuBias, th: &ReintegrationThresholds) -> bool {
    let b0 = seg.preintegrated().bias_hat();
    (bias.acc - b0.acc).norm() > th.acc || (bias.gyro - b0.gyro).norm() > th.gyro
}

/// The IMU factor (see the module docs). Keys: pose_i, vel_i, bias_i, pose_j, vel_j, bias_j.
#[derive(Debug, Clone)]
pub struct ImuFactor {
    keys: [KeyId; 6],
    pim: Arc<Preintegrated>,
}

impl ImuFactor {
    /// A factor from a preintegration between states `i` and `j`.
    pub fn new(
        pose_i: impl Into<KeyId>,
        vel_i: impl Into<KeyId>,
        bias_i: impl Into<KeyId>,
        pose_j: impl Into<KeyId>,
        vel_j: impl Into<KeyId>,
        bias_j: impl Into<KeyId>,
        pim: Arc<Preintegrated>,
    ) -> Self {
        ImuFactor {
            keys: [
                pose_i.into(),
                vel_i.into(),
                bias_i.into(),
                pose_j.into(),
                vel_j.into(),
                bias_j.into(),
            ],
            pim,
        }
    }

    /// The preintegration.
    pub fn preintegrated(&self) -> &Preintegrated {
        &self.pim
    }

    /// The 15x15 covariance: preintegration (right-perturbation coordinates) and bias random walk.
    pub fn covariance(pim: &Preintegrated) -> SMatrix<f64, 15, 15> {
        let mut c = SMatrix::<f64, 15, 15>::zeros();
        c.fixed_view_mut::<9, 9>(0, 0)
            .copy_from(&pim.covariance_manifold());
        let n = pim.params().noise;
        let t = pim.dt();
        for k in 0..3 {
            c[(9 + k, 9 + k)] = n.acc_random_walk.powi(2) * t;
            c[(12 + k, 12 + k)] = n.gyro_random_walk.powi(2) * t;
        }
        c
    }

    /// The noise model of [`ImuFactor::covariance`]; errors when it is not positive definite
    /// (an empty preintegration, or zero noise densities).
    pub fn noise_model(pim: &Preintegrated) -> Result<NoiseModel, SolverError> {
        let c = Self::covariance(pim);
        NoiseModel::covariance(DMatrix::from_column_slice(15, 15, c.as_slice()))
    }

    /// The upper-triangular square-root information `W` (`W^T W = covariance^-1`) of
    /// [`ImuFactor::covariance`], fixed-size: the matrix of the `SqrtInformation` of
    /// [`ImuFactor::noise_model`] (symmetrized inverse, then Cholesky). The covariance is block
    /// diagonal (the 9x9 preintegration block, the diagonal bias random walk), so `W` is too:
    /// the 9x9 block is inverted and factorized on its own and the bias part is
    /// `1 / sigma` per axis.
    pub fn sqrt_information(pim: &Preintegrated) -> Result<SMatrix<f64, 15, 15>, SolverError> {
        let not_pd = || SolverError::NotPositiveDefinite {
            what: "15x15 IMU covariance".into(),
        };
        let c = Self::covariance(pim);
        let inv9 = c
            .fixed_view::<9, 9>(0, 0)
            .into_owned()
            .try_inverse()
            .ok_or_else(not_pd)?;
        let chol = nalgebra::Cholesky::new((inv9 + inv9.transpose()) * 0.5).ok_or_else(not_pd)?;
        let mut w = SMatrix::<f64, 15, 15>::zeros();
        w.fixed_view_mut::<9, 9>(0, 0)
            .copy_from(&chol.l().transpose());
        for k in 9..15 {
            let v = c[(k, k)];
            if !(v.is_finite() && v > 0.0) {
                return Err(not_pd());
            }
            w[(k, k)] = (1.0 / v).sqrt();
        }
        Ok(w)
    }

    /// Residual and the Jacobian blocks as fixed-size matrices.
    #[allow(clippy::type_complexity)]
    fn evaluate(
        &self,
        values: &Values,
        with_jac: bool,
    ) -> (SMatrix<f64, 15, 1>, Option<[SMatrix<f64, 15, 6>; 6]>) {
        let ti: &SE3 = value(values, self.keys[0]);
        let vi: &VectorN<3> = value(values, self.keys[1]);
        let bi: &VectorN<6> = value(values, self.keys[2]);
        let tj: &SE3 = value(values, self.keys[3]);
        let vj: &VectorN<3> = value(values, self.keys[4]);
        let bj: &VectorN<6> = value(values, self.keys[5]);
        imu_residual(&self.pim, [ti, tj], [vi, vj], [bi, bj], with_jac)
    }
}

/// The IMU factor's residual (see the module docs) at poses, velocities and biases of `i` and
/// `j`, with the Jacobian blocks `[pose_i, vel_i, bias_i, pose_j, vel_j, bias_j]` (15x6 each;
/// only the first 3 columns of the velocity blocks are used) when `with_jac`.
#[allow(clippy::type_complexity)]
pub(crate) fn imu_residual(
    pim: &Preintegrated,
    [ti, tj]: [&SE3; 2],
    [vi, vj]: [&Vector3<f64>; 2],
    [bi, bj]: [&VectorN<6>; 2],
    with_jac: bool,
) -> (SMatrix<f64, 15, 1>, Option<[SMatrix<f64, 15, 6>; 6]>) {
    let bias = ImuBias::from_vector(bi);
    let c = pim.bias_corrected(&bias);
    let t = pim.dt();
    let g = pim.params().gravity;
    let rit = ti.r.transpose();
    let e = c.delta_R.transpose() * rit * tj.r;
    let r_r = ftq_solver::manifold::rot_log(&e);
    let d_p = tj.p - ti.p - vi * t - 0.5 * g * t * t;
    let d_v = vj - vi - g * t;
    let q_p = rit * d_p;
    let q_v = rit * d_v;
    let mut r = SMatrix::<f64, 15, 1>::zeros();
    r.fixed_rows_mut::<3>(0).copy_from(&r_r);
    r.fixed_rows_mut::<3>(3).copy_from(&(q_p - c.delta_p));
    r.fixed_rows_mut::<3>(6).copy_from(&(q_v - c.delta_v));
    r.fixed_rows_mut::<6>(9).copy_from(&(bj - bi));
    if !with_jac {
        return (r, None);
    }
    let jinv = so3::right_jacobian_inv(&r_r);
    let mut j = [SMatrix::<f64, 15, 6>::zeros(); 6];
    // pose_i (dR, dp)
    j[0].fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(-jinv * tj.r.transpose() * ti.r));
    j[0].fixed_view_mut::<3, 3>(3, 0).copy_from(&so3::hat(&q_p));
    j[0].fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(-Matrix3::identity()));
    j[0].fixed_view_mut::<3, 3>(6, 0).copy_from(&so3::hat(&q_v));
    // vel_i (only the first 3 columns are used)
    j[1].fixed_view_mut::<3, 3>(3, 0).copy_from(&(-rit * t));
    j[1].fixed_view_mut::<3, 3>(6, 0).copy_from(&(-rit));
    // bias_i
    j[2].fixed_view_mut::<3, 6>(0, 0)
        .copy_from(&(-jinv * e.transpose() * c.dR_db));
    j[2].fixed_view_mut::<3, 6>(3, 0).copy_from(&(-c.dp_db));
    j[2].fixed_view_mut::<3, 6>(6, 0).copy_from(&(-c.dv_db));
    for k in 0..6 {
        j[2][(9 + k, k)] = -1.0;
        j[5][(9 + k, k)] = 1.0;
    }
    // pose_j
    j[3].fixed_view_mut::<3, 3>(0, 0).copy_from(&jinv);
    j[3].fixed_view_mut::<3, 3>(3, 3).copy_from(&(rit * tj.r));
    // vel_j
    j[4].fixed_view_mut::<3, 3>(6, 0).copy_from(&rit);
    (r, Some(j))
}

fn to_dmat<const C: usize>(m: &SMatrix<f64, 15, 6>) -> DMatrix<f64> {
    DMatrix::from_fn(15, C, |i, k| m[(i, k)])
}

impl Factor for ImuFactor {
    fn keys(&self) -> &[KeyId] {
        &self.keys
    }
    fn dim(&self) -> usize {
        15
    }
    fn linearize(&self, values: &Values) -> Linearization {
        let (r, j) = self.evaluate(values, true);
        let j = j.expect("jacobians requested");
        (
            DVector::from_column_slice(r.as_slice()),
            vec![
                to_dmat::<6>(&j[0]),
                to_dmat::<3>(&j[1]),
                to_dmat::<6>(&j[2]),
                to_dmat::<6>(&j[3]),
                to_dmat::<3>(&j[4]),
                to_dmat::<6>(&j[5]),
            ],
        )
    }
    fn residual(&self, values: &Values) -> DVector<f64> {
        DVector::from_column_slice(self.evaluate(values, false).0.as_slice())
    }
}
