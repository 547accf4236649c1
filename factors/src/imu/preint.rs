//! On-manifold IMU preintegration (Forster, Carlone, Dellaert, Scaramuzza, TRO 2017), with the
//! exact conventions of GTSAM's `PreintegratedImuMeasurements`.
//!
//! # What is integrated
//!
//! Between two states `i` and `j` the IMU samples `(a~_k, w~_k, dt_k)` (specific force and angular
//! rate in body axes, each held constant over its `dt_k`) are integrated relative to the body
//! frame at `i`, after subtracting the linearization bias `b^ = (b^_a, b^_g)`:
//! `a_k = a~_k - b^_a`, `w_k = w~_k - b^_g`. The result is the preintegrated measurement
//! `(Delta R_ij, Delta p_ij, Delta v_ij)` over `Delta t_ij = sum dt_k`, which is independent of
//! the states, so that
//! ```text
//! R_j = R_i Delta R_ij
//! p_j = p_i + v_i Dt + 1/2 g Dt^2 + R_i Delta p_ij
//! v_j = v_i + g Dt + R_i Delta v_ij            (g = (0, 0, -9.81))
//! ```
//! ([`Preintegrated::predict`]). The 9-vector ordering is GTSAM's: rotation, position, velocity.
//!
//! # Two integration schemes (one sample at a time, the caller chooses the sample values)
//!
//! [`Scheme::Tangent`] (the default) is GTSAM 4's default (`GTSAM_TANGENT_PREINTEGRATION=ON`,
//! `TangentPreintegration`): the state is `(theta, p, v)` with `Delta R = Exp(theta)`, and one
//! sample updates it as
//! ```text
//! R = Exp(theta),   a_W = R a
//! theta <- theta + J_r^-1(theta) w dt
//! p     <- p + v dt + 1/2 a_W dt^2
//! v     <- v + a_W dt
//! ```
//! [`Scheme::Manifold`] is Forster et al.'s scheme (GTSAM's `ManifoldPreintegration`, built with
//! `GTSAM_TANGENT_PREINTEGRATION=OFF`, whose `NavState::update` is the same): exact integration of
//! the rotation under constant `w`, the others with the rotation at the start of the interval:
//! ```text
//! p <- p + v dt + 1/2 Delta R a dt^2,   v <- v + Delta R a dt,   Delta R <- Delta R Exp(w dt)
//! ```
//! The two agree to first order in `dt`; they differ at `O(|w|^2 dt)` per unit time when the
//! rotation axis changes. Both are fed one sample at a time through [`Preintegrated::integrate`],
//! so the caller decides what value to hold over each interval (zero-order hold of the sample at
//! the interval's start, midpoint average, ...).
//!
//! # Bias Jacobians and first-order bias correction
//!
//! Each sample gives the linearized update `x+ = A x + B da + C dw` of the 9-vector `x` (in the
//! scheme's own coordinates: `theta` for Tangent, the right perturbation `dphi` of `Delta R` for
//! Manifold). The bias Jacobians follow `H_a <- A H_a - B`, `H_g <- A H_g - C`. For a new bias
//! `b = b^ + db` the corrected measurement is, to first order,
//! - Tangent (GTSAM `biasCorrectedDelta`): `theta + H_theta db`, `Delta p + H_p db`, `Delta v + H_v db`;
//! - Manifold (Forster eq. 44): `Delta R Exp(dR/dbg dbg)`, `Delta p + H_p db`, `Delta v + H_v db`.
//!
//! Tangent, with `R = Exp(theta)`, `a_W = R a`:
//! ```text
//! A = [ I + d(J_r^-1(theta) w)/dtheta dt   0   0
//!       -R [a]x J_r(theta) dt^2/2          I   I dt
//!       -R [a]x J_r(theta) dt              0   I ]
//! B = [ 0 ; R dt^2/2 ; R dt ]        C = [ J_r^-1(theta) dt ; 0 ; 0 ]
//! ```
//! Manifold (Forster eq. 59 and 63, with `Delta R` the value before the update):
//! ```text
//! A = [ Exp(w dt)^T               0   0
//!       -Delta R [a]x dt^2/2      I   I dt
//!       -Delta R [a]x dt          0   I ]
//! B = [ 0 ; Delta R dt^2/2 ; Delta R dt ]   C = [ J_r(w dt) dt ; 0 ; 0 ]
//! ```
//!
//! # Covariance
//!
//! From continuous-time white-noise densities `sigma_a` (m/s^2/sqrt(Hz)) and `sigma_g`
//! (rad/s/sqrt(Hz)) the discrete per-sample variances are `sigma^2 / dt`, and
//! `Sigma <- A Sigma A^T + B (sigma_a^2/dt) B^T + C (sigma_g^2/dt) C^T`, plus GTSAM's optional
//! integration noise `sigma_i^2 dt` on the position block. [`Preintegrated::covariance`] is in
//! the scheme's coordinates (as GTSAM's `preintMeasCov`); [`Preintegrated::covariance_manifold`]
//! is in the right-perturbation coordinates of `Delta R` (what the IMU factor's residual uses).

use ftq_core::so3;
use nalgebra::{Matrix3, SMatrix, UnitQuaternion, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// 9x9 matrix (rotation, position, velocity).
pub type Matrix9 = SMatrix<f64, 9, 9>;
/// 9x3 matrix.
pub type Matrix9x3 = SMatrix<f64, 9, 3>;
/// 3x6 matrix.
pub type Matrix3x6 = SMatrix<f64, 3, 6>;

/// World gravity `(0, 0, -9.81)` m/s^2 (DESIGN.md).
pub fn gravity() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -ftq_core::vehicle::G0)
}

/// Continuous-time IMU noise densities (the Kalibr / EuRoC `sensor.yaml` convention).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImuNoise {
    /// Gyroscope white noise (rad/s/sqrt(Hz)). Default 1.6968e-4 (EuRoC ADIS16448).
    pub gyro_noise_density: f64,
    /// Accelerometer white noise (m/s^2/sqrt(Hz)). Default 2.0e-3 (EuRoC ADIS16448).
    pub acc_noise_density: f64,
    /// Gyroscope bias random walk (rad/s^2/sqrt(Hz)). Default 1.9393e-5 (EuRoC ADIS16448).
    pub gyro_random_walk: f64,
    /// Accelerometer bias random walk (m/s^3/sqrt(Hz)). Default 3.0e-3 (EuRoC ADIS16448).
    pub acc_random_walk: f64,
    /// GTSAM's `integrationCovariance` as a standard deviation (m/s/sqrt(Hz)) on the position
    /// block, added as `sigma^2 dt` per sample. Default 0.
    pub integration_sigma: f64,
}

impl Default for ImuNoise {
    fn default() -> Self {
        ImuNoise {
            gyro_noise_density: 1.6968e-4,
            acc_noise_density: 2.0e-3,
            gyro_random_walk: 1.9393e-5,
            acc_random_walk: 3.0e-3,
            integration_sigma: 0.0,
        }
    }
}

/// IMU biases, subtracted from the raw measurements.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuBias {
    /// Accelerometer bias (m/s^2).
    pub acc: Vector3<f64>,
    /// Gyroscope bias (rad/s).
    pub gyro: Vector3<f64>,
}

impl ImuBias {
    /// A bias from its parts.
    pub fn new(acc: Vector3<f64>, gyro: Vector3<f64>) -> Self {
        ImuBias { acc, gyro }
    }
    /// As a 6-vector `[acc; gyro]` (GTSAM's `ConstantBias::vector()` order).
    pub fn to_vector(&self) -> Vector6<f64> {
        Vector6::new(
            self.acc.x,
            self.acc.y,
            self.acc.z,
            self.gyro.x,
            self.gyro.y,
            self.gyro.z,
        )
    }
    /// From a 6-vector `[acc; gyro]`.
    pub fn from_vector(v: &Vector6<f64>) -> Self {
        ImuBias {
            acc: Vector3::new(v[0], v[1], v[2]),
            gyro: Vector3::new(v[3], v[4], v[5]),
        }
    }
}

/// Navigation state of the body (the IMU): attitude, position and velocity in the world.
#[allow(non_snake_case)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavState {
    /// Rotation taking body vectors into the world.
    pub R_WB: Matrix3<f64>,
    /// Body (IMU) origin in the world (m).
    pub p_BinW: Vector3<f64>,
    /// Body velocity in world coordinates (m/s).
    pub v_BinW: Vector3<f64>,
}

impl NavState {
    /// A state from a unit quaternion `q_WB`.
    #[allow(non_snake_case)]
    pub fn from_quaternion(
        q_WB: &UnitQuaternion<f64>,
        p_BinW: Vector3<f64>,
        v_BinW: Vector3<f64>,
    ) -> Self {
        NavState {
            R_WB: q_WB.to_rotation_matrix().into_inner(),
            p_BinW,
            v_BinW,
        }
    }
    /// The attitude as a unit quaternion.
    pub fn q_wb(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_matrix(&self.R_WB)
    }
}

/// The integration rule of one sample (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scheme {
    /// GTSAM 4's default `TangentPreintegration`.
    #[default]
    Tangent,
    /// Forster et al. / GTSAM's `ManifoldPreintegration` (exact rotation under constant rate).
    Manifold,
}

/// Parameters of a preintegration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PreintegrationParams {
    /// Gravity in the world (m/s^2). Default `(0, 0, -9.81)`.
    pub gravity: Vector3<f64>,
    /// Noise densities.
    pub noise: ImuNoise,
    /// Integration rule. Default [`Scheme::Tangent`] (GTSAM's default).
    pub scheme: Scheme,
}

impl Default for PreintegrationParams {
    fn default() -> Self {
        PreintegrationParams {
            gravity: gravity(),
            noise: ImuNoise::default(),
            scheme: Scheme::Tangent,
        }
    }
}

/// A sample the preintegration refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PreintError {
    #[error("IMU sample has non-positive or non-finite dt = {dt} s")]
    BadDt { dt: f64 },
    #[error("IMU sample is not finite (acc {acc:?}, gyro {gyro:?})")]
    NonFinite { acc: [f64; 3], gyro: [f64; 3] },
}

/// The preintegrated measurement corrected to a bias `b` (first order) and its Jacobians
/// with respect to `b` (`[acc; gyro]` order).
#[allow(non_snake_case)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasCorrected {
    /// Corrected `Delta R_ij`.
    pub delta_R: Matrix3<f64>,
    /// Corrected `Delta p_ij`.
    pub delta_p: Vector3<f64>,
    /// Corrected `Delta v_ij`.
    pub delta_v: Vector3<f64>,
    /// `K` with `Delta R(b + e) = Delta R(b) Exp(K e)` to first order.
    pub dR_db: Matrix3x6,
    /// `d Delta p / d b`.
    pub dp_db: Matrix3x6,
    /// `d Delta v / d b`.
    pub dv_db: Matrix3x6,
}

/// Preintegrated IMU measurements between two states (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Preintegrated {
    params: PreintegrationParams,
    bias_hat: ImuBias,
    dt_sum: f64,
    /// Tangent scheme: `theta` with `Delta R = Exp(theta)`; unused by the manifold scheme.
    theta: Vector3<f64>,
    delta_r: Matrix3<f64>,
    delta_p: Vector3<f64>,
    delta_v: Vector3<f64>,
    h_acc: Matrix9x3,
    h_gyro: Matrix9x3,
    cov: Matrix9,
    n: usize,
}

/// Rodrigues' `Exp(theta) = I + A [theta]x + B [theta]x^2` with `A = sin t / t`,
/// `B = 2 sin^2(t/2) / t^2` (no `1 - cos t` cancellation near multiples of 2 pi).
pub fn exp_rodrigues(theta: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = theta.norm_squared();
    let w = so3::hat(theta);
    let (a, b) = if t2 < 1e-6 {
        (1.0 - t2 / 6.0, 0.5 - t2 / 24.0)
    } else {
        let t = t2.sqrt();
        let h = (0.5 * t).sin();
        (t.sin() / t, 2.0 * h * h / t2)
    };
    Matrix3::identity() + a * w + b * w * w
}

/// `J_r(theta) = I - B [theta]x + C [theta]x^2` with `B = 2 sin^2(t/2) / t^2`,
/// `C = (1 - sin t / t) / t^2` (the same function as `so3::right_jacobian`, without the
/// `1 - cos t` cancellation near multiples of 2 pi, the poles of `J_r^-1`).
pub fn right_jacobian(theta: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = theta.norm_squared();
    let w = so3::hat(theta);
    let (b, c) = if t2 < 1e-6 {
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t = t2.sqrt();
        let h = (0.5 * t).sin();
        (2.0 * h * h / t2, (1.0 - t.sin() / t) / t2)
    };
    Matrix3::identity() - b * w + c * w * w
}

/// `J_r^-1(theta) = I + [theta]x / 2 + D [theta]x^2` with `D = (1 - A / (2 B)) / t^2`,
/// `A = sin t / t`, `B = 2 sin^2(t/2) / t^2` (`t = |theta|`): the same function as
/// `so3::right_jacobian_inv`, written without `1 + cos t`, which cancels near odd multiples of
/// pi (the tangent scheme's theta grows past them when the body spins), so that the rounding
/// stays relative there (series below t = 1e-3).
pub fn right_jacobian_inv(theta: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = theta.norm_squared();
    let w = so3::hat(theta);
    let d = if t2 < 1e-6 {
        1.0 / 12.0 + t2 / 720.0
    } else {
        let t = t2.sqrt();
        let a = t.sin() / t;
        let h = (0.5 * t).sin();
        let b = 2.0 * h * h / t2;
        (1.0 - a / (2.0 * b)) / t2
    };
    Matrix3::identity() + 0.5 * w + d * w * w
}

/// `d (J_r(theta) c) / d theta` (3x3), exact, with series near `theta = 0`.
pub fn d_right_jacobian_times(theta: &Vector3<f64>, c: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = theta.norm_squared();
    let t = t2.sqrt();
    // J_r = I - B(t) [theta]x + C(t) [theta]x^2; bp = B'(t)/t, cp = C'(t)/t.
    let (b, c_, bp, cp) = if t < 0.1 {
        let t4 = t2 * t2;
        let t6 = t4 * t2;
        let t8 = t4 * t4;
        (
            0.5 - t2 / 24.0 + t4 / 720.0 - t6 / 40320.0 + t8 / 3628800.0,
            1.0 / 6.0 - t2 / 120.0 + t4 / 5040.0 - t6 / 362880.0 + t8 / 39916800.0,
            -1.0 / 12.0 + t2 / 180.0 - t4 / 6720.0 + t6 / 453600.0 - t8 / 47900160.0,
            -1.0 / 60.0 + t2 / 1260.0 - t4 / 60480.0 + t6 / 4989600.0 - t8 / 622702080.0,
        )
    } else {
        let (s, co) = t.sin_cos();
        let omc = 2.0 * (0.5 * t).sin().powi(2);
        let b = omc / t2;
        let c_ = (t - s) / (t2 * t);
        let db = s / t2 - 2.0 * omc / (t2 * t);
        let dc = omc / (t2 * t) - 3.0 * (t - s) / (t2 * t2);
        let _ = co;
        (b, c_, db / t, dc / t)
    };
    let tc = theta.cross(c);
    let ttc = theta.cross(&tc);
    b * so3::hat(c) - c_ * (so3::hat(theta) * so3::hat(c) + so3::hat(&tc))
        + (-tc * bp + ttc * cp) * theta.transpose()
}

impl Preintegrated {
    /// An empty preintegration linearized at bias `bias_hat`.
    pub fn new(params: PreintegrationParams, bias_hat: ImuBias) -> Self {
        Preintegrated {
            params,
            bias_hat,
            dt_sum: 0.0,
            theta: Vector3::zeros(),
            delta_r: Matrix3::identity(),
            delta_p: Vector3::zeros(),
            delta_v: Vector3::zeros(),
            h_acc: Matrix9x3::zeros(),
            h_gyro: Matrix9x3::zeros(),
            cov: Matrix9::zeros(),
            n: 0,
        }
    }

    /// Clear the integration and re-linearize at `bias_hat`.
    pub fn reset(&mut self, bias_hat: ImuBias) {
        *self = Preintegrated::new(self.params, bias_hat);
    }

    /// The parameters.
    pub fn params(&self) -> &PreintegrationParams {
        &self.params
    }
    /// The linearization bias.
    pub fn bias_hat(&self) -> &ImuBias {
        &self.bias_hat
    }
    /// `Delta t_ij` (s).
    pub fn dt(&self) -> f64 {
        self.dt_sum
    }
    /// Number of integrated samples.
    pub fn len(&self) -> usize {
        self.n
    }
    /// Whether nothing was integrated yet.
    pub fn is_empty(&self) -> bool {
        self.n == 0
    }
    /// `Delta R_ij` at the linearization bias.
    #[allow(non_snake_case)]
    pub fn delta_R(&self) -> &Matrix3<f64> {
        &self.delta_r
    }
    /// `Delta p_ij` at the linearization bias.
    pub fn delta_p(&self) -> &Vector3<f64> {
        &self.delta_p
    }
    /// `Delta v_ij` at the linearization bias.
    pub fn delta_v(&self) -> &Vector3<f64> {
        &self.delta_v
    }
    /// The 9-vector of the scheme: `(theta, p, v)` for Tangent (GTSAM's `preintegrated()`),
    /// `(Log Delta R, p, v)` for Manifold.
    pub fn vector(&self) -> SMatrix<f64, 9, 1> {
        let rot = match self.params.scheme {
            Scheme::Tangent => self.theta,
            Scheme::Manifold => so3::log(&self.delta_r),
        };
        let mut x = SMatrix::<f64, 9, 1>::zeros();
        x.fixed_rows_mut::<3>(0).copy_from(&rot);
        x.fixed_rows_mut::<3>(3).copy_from(&self.delta_p);
        x.fixed_rows_mut::<3>(6).copy_from(&self.delta_v);
        x
    }
    /// `d x / d b_a` (9x3) in the scheme's coordinates (GTSAM's `preintegrated_H_biasAcc`).
    pub fn h_bias_acc(&self) -> &Matrix9x3 {
        &self.h_acc
    }
    /// `d x / d b_g` (9x3) in the scheme's coordinates (GTSAM's `preintegrated_H_biasOmega`).
    pub fn h_bias_gyro(&self) -> &Matrix9x3 {
        &self.h_gyro
    }
    /// Covariance of the 9-vector in the scheme's coordinates (GTSAM's `preintMeasCov`).
    pub fn covariance(&self) -> &Matrix9 {
        &self.cov
    }
    /// Covariance in the right-perturbation coordinates of `Delta R` (rotation, position,
    /// velocity): the covariance of the IMU factor's residual.
    pub fn covariance_manifold(&self) -> Matrix9 {
        match self.params.scheme {
            Scheme::Manifold => self.cov,
            Scheme::Tangent => {
                let mut t = Matrix9::identity();
                t.fixed_view_mut::<3, 3>(0, 0)
                    .copy_from(&right_jacobian(&self.theta));
                t * self.cov * t.transpose()
            }
        }
    }

    /// Integrate one sample: raw specific force `acc` (m/s^2) and angular rate `gyro` (rad/s),
    /// both in body axes, held constant for `dt` seconds.
    pub fn integrate(
        &mut self,
        acc: &Vector3<f64>,
        gyro: &Vector3<f64>,
        dt: f64,
    ) -> Result<(), PreintError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(PreintError::BadDt { dt });
        }
        if !(acc.iter().chain(gyro.iter()).all(|v| v.is_finite())) {
            return Err(PreintError::NonFinite {
                acc: [acc.x, acc.y, acc.z],
                gyro: [gyro.x, gyro.y, gyro.z],
            });
        }
        let a = acc - self.bias_hat.acc;
        let w = gyro - self.bias_hat.gyro;
        let dt22 = 0.5 * dt * dt;
        let mut am = Matrix9::identity();
        let mut bm = Matrix9x3::zeros();
        let mut cm = Matrix9x3::zeros();
        match self.params.scheme {
            Scheme::Tangent => {
                let r = self.delta_r; // = Exp(theta)
                let jr = right_jacobian(&self.theta);
                let jr_inv = right_jacobian_inv(&self.theta);
                let w_t = jr_inv * w;
                let a_w = r * a;
                // d(J_r^-1 w)/dtheta = -J_r^-1 d(J_r c)/dtheta at c = J_r^-1 w.
                let h_wt = -jr_inv * d_right_jacobian_times(&self.theta, &w_t);
                let a_h_theta = -r * so3::hat(&a) * jr;
                am.fixed_view_mut::<3, 3>(0, 0)
                    .copy_from(&(Matrix3::identity() + h_wt * dt));
                am.fixed_view_mut::<3, 3>(3, 0)
                    .copy_from(&(a_h_theta * dt22));
                am.fixed_view_mut::<3, 3>(3, 6)
                    .copy_from(&(Matrix3::identity() * dt));
                am.fixed_view_mut::<3, 3>(6, 0).copy_from(&(a_h_theta * dt));
                bm.fixed_view_mut::<3, 3>(3, 0).copy_from(&(r * dt22));
                bm.fixed_view_mut::<3, 3>(6, 0).copy_from(&(r * dt));
                cm.fixed_view_mut::<3, 3>(0, 0).copy_from(&(jr_inv * dt));
                self.theta += w_t * dt;
                self.delta_p += self.delta_v * dt + a_w * dt22;
                self.delta_v += a_w * dt;
                self.delta_r = exp_rodrigues(&self.theta);
            }
            Scheme::Manifold => {
                let r = self.delta_r;
                let wdt = w * dt;
                let incr = so3::exp(&wdt);
                let ra_hat = r * so3::hat(&a);
                am.fixed_view_mut::<3, 3>(0, 0).copy_from(&incr.transpose());
                am.fixed_view_mut::<3, 3>(3, 0).copy_from(&(-ra_hat * dt22));
                am.fixed_view_mut::<3, 3>(3, 6)
                    .copy_from(&(Matrix3::identity() * dt));
                am.fixed_view_mut::<3, 3>(6, 0).copy_from(&(-ra_hat * dt));
                bm.fixed_view_mut::<3, 3>(3, 0).copy_from(&(r * dt22));
                bm.fixed_view_mut::<3, 3>(6, 0).copy_from(&(r * dt));
                cm.fixed_view_mut::<3, 3>(0, 0)
                    .copy_from(&(so3::right_jacobian(&wdt) * dt));
                let a_w = r * a;
                self.delta_p += self.delta_v * dt + a_w * dt22;
                self.delta_v += a_w * dt;
                self.delta_r = so3::normalize(&(r * incr));
            }
        }
        self.h_acc = am * self.h_acc - bm;
        self.h_gyro = am * self.h_gyro - cm;
        let na = self.params.noise.acc_noise_density.powi(2) / dt;
        let ng = self.params.noise.gyro_noise_density.powi(2) / dt;
        self.cov =
            am * self.cov * am.transpose() + bm * bm.transpose() * na + cm * cm.transpose() * ng;
        let ni = self.params.noise.integration_sigma.powi(2) * dt;
        for k in 3..6 {
            self.cov[(k, k)] += ni;
        }
        self.dt_sum += dt;
        self.n += 1;
        Ok(())
    }

    /// The measurement corrected to bias `b` to first order, with its bias Jacobians.
    pub fn bias_corrected(&self, b: &ImuBias) -> BiasCorrected {
        let da = b.acc - self.bias_hat.acc;
        let dg = b.gyro - self.bias_hat.gyro;
        let rows = |m: &Matrix9x3, r: usize| m.fixed_view::<3, 3>(r, 0).into_owned();
        let join = |a: Matrix3<f64>, g: Matrix3<f64>| {
            let mut m = Matrix3x6::zeros();
            m.fixed_view_mut::<3, 3>(0, 0).copy_from(&a);
            m.fixed_view_mut::<3, 3>(0, 3).copy_from(&g);
            m
        };
        let dp_db = join(rows(&self.h_acc, 3), rows(&self.h_gyro, 3));
        let dv_db = join(rows(&self.h_acc, 6), rows(&self.h_gyro, 6));
        let (delta_r, dr_db) = match self.params.scheme {
            Scheme::Tangent => {
                let th = self.theta + rows(&self.h_acc, 0) * da + rows(&self.h_gyro, 0) * dg;
                let jr = right_jacobian(&th);
                (
                    exp_rodrigues(&th),
                    join(jr * rows(&self.h_acc, 0), jr * rows(&self.h_gyro, 0)),
                )
            }
            Scheme::Manifold => {
                let phi = rows(&self.h_gyro, 0) * dg;
                let jr = so3::right_jacobian(&phi);
                (
                    self.delta_r * so3::exp(&phi),
                    join(Matrix3::zeros(), jr * rows(&self.h_gyro, 0)),
                )
            }
        };
        BiasCorrected {
            delta_R: delta_r,
            delta_p: self.delta_p + dp_db * (b.to_vector() - self.bias_hat.to_vector()),
            delta_v: self.delta_v + dv_db * (b.to_vector() - self.bias_hat.to_vector()),
            dR_db: dr_db,
            dp_db,
            dv_db,
        }
    }

    /// Predict the state at `j` from the state at `i` and the bias `b` (first-order corrected):
    /// `R_j = R_i Delta R`, `p_j = p_i + v_i Dt + g Dt^2/2 + R_i Delta p`, `v_j = v_i + g Dt + R_i Delta v`.
    pub fn predict(&self, state_i: &NavState, b: &ImuBias) -> NavState {
        let c = self.bias_corrected(b);
        let t = self.dt_sum;
        let g = self.params.gravity;
        let ri = state_i.R_WB;
        NavState {
            R_WB: so3::normalize(&(ri * c.delta_R)),
            p_BinW: state_i.p_BinW + state_i.v_BinW * t + 0.5 * g * t * t + ri * c.delta_p,
            v_BinW: state_i.v_BinW + g * t + ri * c.delta_v,
        }
    }
}
