//! Noise models and robust kernels, applied by the engine (never by the factors).
//!
//! A factor returns its raw residual `r` and Jacobians `J`. The engine whitens them with the
//! factor's [`NoiseModel`]: `e = W r`, `J_w = W J`, where `W` is the square-root information
//! matrix (`W^T W = Sigma^-1`): `1/sigma` for [`NoiseModel::Isotropic`], `diag(1/sigma_i)` for
//! [`NoiseModel::Diagonal`], any square `W` for [`NoiseModel::SqrtInformation`].
//!
//! A [`RobustKernel`] `rho(s)` of the squared whitened norm `s = |e|^2` changes the cost to
//! `0.5 rho(s)`. The engine applies it with the Triggs correction (as Ceres does): with
//! `rho'`, `rho''` at `s`, let `alpha` solve `0.5 alpha^2 - alpha - 2 s rho''/rho' / 2 = 0`
//! i.e. `alpha = 1 - sqrt(1 + 2 s rho''/rho')`, used only where `rho'' > 0` (Ceres' rule: where
//! `rho'' <= 0`, e.g. Huber beyond its scale where `1 + 2 s rho''/rho'` is exactly 0, `alpha = 0`,
//! since the full correction would divide by rounding noise); then
//! `e~ = sqrt(rho') / (1 - alpha) e` and `J~ = sqrt(rho') (I - alpha e e^T / s) J_w`, so that
//! `J~^T J~` and `J~^T e~` are the second-order-corrected Gauss-Newton blocks of `0.5 rho(s)`.
//! With `alpha = 0` this is the plain IRLS square-root weight `sqrt(rho')`.

use nalgebra::{DMatrix, DVector};

use crate::error::SolverError;

/// Whitening of a residual of known dimension.
#[derive(Clone, Debug, PartialEq)]
pub enum NoiseModel {
    /// The same standard deviation on every component.
    Isotropic {
        /// Residual dimension.
        dim: usize,
        /// Standard deviation.
        sigma: f64,
    },
    /// Independent standard deviations.
    Diagonal {
        /// `1 / sigma_i`.
        inv_sigmas: DVector<f64>,
    },
    /// A full square-root information matrix `W` (`W^T W` = information).
    SqrtInformation {
        /// `W`, usually upper triangular.
        w: DMatrix<f64>,
    },
}

impl NoiseModel {
    /// Isotropic noise of standard deviation `sigma` (> 0).
    pub fn isotropic(dim: usize, sigma: f64) -> Self {
        NoiseModel::Isotropic { dim, sigma }
    }
    /// Unit noise (whitening is the identity).
    pub fn unit(dim: usize) -> Self {
        NoiseModel::Isotropic { dim, sigma: 1.0 }
    }
    /// Diagonal noise from standard deviations.
    pub fn diagonal(sigmas: &[f64]) -> Self {
        NoiseModel::Diagonal {
            inv_sigmas: DVector::from_iterator(sigmas.len(), sigmas.iter().map(|s| 1.0 / s)),
        }
    }
    /// From a square-root information matrix.
    pub fn sqrt_information(w: DMatrix<f64>) -> Self {
        NoiseModel::SqrtInformation { w }
    }
    /// From an information matrix (symmetric positive definite): `W` is the upper Cholesky
    /// factor, `W^T W = info`.
    pub fn information(info: DMatrix<f64>) -> Result<Self, SolverError> {
        let n = info.nrows();
        let chol =
            nalgebra::linalg::Cholesky::new(info).ok_or(SolverError::NotPositiveDefinite {
                what: format!("{n}x{n} information matrix"),
            })?;
        Ok(NoiseModel::SqrtInformation {
            w: chol.l().transpose(),
        })
    }
    /// From a covariance matrix (symmetric positive definite).
    pub fn covariance(cov: DMatrix<f64>) -> Result<Self, SolverError> {
        let n = cov.nrows();
        let inv = cov.try_inverse().ok_or(SolverError::NotPositiveDefinite {
            what: format!("{n}x{n} covariance matrix"),
        })?;
        Self::information((&inv + inv.transpose()) * 0.5)
    }
    /// Residual dimension.
    pub fn dim(&self) -> usize {
        match self {
            NoiseModel::Isotropic { dim, .. } => *dim,
            NoiseModel::Diagonal { inv_sigmas } => inv_sigmas.len(),
            NoiseModel::SqrtInformation { w } => w.nrows(),
        }
    }
    /// Whiten a residual.
    pub fn whiten(&self, r: &mut DVector<f64>) {
        match self {
            NoiseModel::Isotropic { sigma, .. } => *r /= *sigma,
            NoiseModel::Diagonal { inv_sigmas } => r.component_mul_assign(inv_sigmas),
            NoiseModel::SqrtInformation { w } => {
                if is_upper(w) {
                    upper_mul_in_place(w, r.as_mut_slice(), 1);
                } else {
                    *r = w * &*r;
                }
            }
        }
    }
    /// Whiten a Jacobian block (rows = residual dimension).
    pub fn whiten_jacobian(&self, j: &mut DMatrix<f64>) {
        match self {
            NoiseModel::Isotropic { sigma, .. } => *j /= *sigma,
            NoiseModel::Diagonal { inv_sigmas } => {
                for mut c in j.column_iter_mut() {
                    c.component_mul_assign(inv_sigmas);
                }
            }
            NoiseModel::SqrtInformation { w } => {
                if is_upper(w) {
                    let cols = j.ncols();
                    upper_mul_in_place(w, j.as_mut_slice(), cols);
                } else {
                    *j = w * &*j;
                }
            }
        }
    }
}

fn is_upper(w: &DMatrix<f64>) -> bool {
    let n = w.nrows();
    (0..n).all(|c| (c + 1..n).all(|r| w[(r, c)] == 0.0))
}

/// `M <- W M` for upper-triangular `W` (n x n) and column-major `M` (n x cols), in place:
/// row `i` of the product only reads rows `k >= i`, which are still unmodified when rows are
/// computed top to bottom.
fn upper_mul_in_place(w: &DMatrix<f64>, m: &mut [f64], cols: usize) {
    let n = w.nrows();
    for c in 0..cols {
        let col = &mut m[c * n..(c + 1) * n];
        for i in 0..n {
            let mut acc = 0.0;
            for k in i..n {
                acc += w[(i, k)] * col[k];
            }
            col[i] = acc;
        }
    }
}

/// A robust loss `rho(s)` of the squared whitened residual norm `s`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RobustKernel {
    /// `rho(s) = s` for `s <= k^2`, `2 k sqrt(s) - k^2` beyond.
    Huber(f64),
    /// `rho(s) = k^2 ln(1 + s / k^2)`.
    Cauchy(f64),
}

impl RobustKernel {
    /// `(rho(s), rho'(s), rho''(s))`.
    pub fn evaluate(&self, s: f64) -> [f64; 3] {
        match *self {
            RobustKernel::Huber(k) => {
                let k2 = k * k;
                if s <= k2 {
                    [s, 1.0, 0.0]
                } else {
                    let r = s.sqrt();
                    [2.0 * k * r - k2, k / r, -0.5 * k / (s * r)]
                }
            }
            RobustKernel::Cauchy(k) => {
                let c2 = k * k;
                let inv = 1.0 / (1.0 + s / c2);
                [c2 * (s / c2).ln_1p(), inv, -inv * inv / c2]
            }
        }
    }

    /// Apply the Triggs correction in place to a whitened residual and its Jacobians; returns
    /// `rho(s)` (twice the cost contribution).
    pub fn correct(&self, e: &mut DVector<f64>, jacobians: &mut [DMatrix<f64>]) -> f64 {
        let s = e.norm_squared();
        let [rho, d1, d2] = self.evaluate(s);
        if s == 0.0 || d1 <= 0.0 {
            return rho;
        }
        let sqrt_d1 = d1.sqrt();
        // Ceres' rule: the second-order term is used only where rho'' > 0. Where rho'' <= 0
        // (Huber beyond its scale, Cauchy everywhere) the residual and Jacobians are only
        // rescaled by sqrt(rho'): for Huber `1 + 2 s rho''/rho'` is exactly 0 there, so the
        // full correction would divide by rounding noise.
        let alpha = if d2 <= 0.0 {
            0.0
        } else {
            1.0 - (1.0 + 2.0 * s * d2 / d1).sqrt()
        };
        for j in jacobians.iter_mut() {
            if alpha != 0.0 {
                // J <- sqrt(rho') (J - alpha/s e (e^T J))
                let et_j = e.transpose() * &*j;
                *j -= (alpha / s) * (&*e * et_j);
            }
            *j *= sqrt_d1;
        }
        *e *= sqrt_d1 / (1.0 - alpha);
        rho
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn correction_rescales_where_the_kernel_is_concave() {
        // Huber beyond its scale: rho'' < 0 and 1 + 2 s rho''/rho' = 0 up to rounding; the
        // residual and Jacobian must be the plain sqrt(rho') rescaling, bounded, for any s.
        let k = RobustKernel::Huber(1.0);
        for scale in [3.0, 7.3, 1e3] {
            let mut e = DVector::from_vec(vec![scale * 0.6, scale * 0.8]);
            let e0 = e.clone();
            let mut j = vec![DMatrix::<f64>::identity(2, 2)];
            k.correct(&mut e, &mut j);
            let w = k.evaluate(scale * scale)[1].sqrt();
            assert!((&e - &e0 * w).norm() < 1e-12 * e0.norm(), "{scale}");
            assert!((&j[0] - DMatrix::<f64>::identity(2, 2) * w).norm() < 1e-12);
        }
        // Inside the quadratic zone nothing changes.
        let mut e = DVector::from_vec(vec![0.3, -0.4]);
        let e0 = e.clone();
        let mut j = vec![DMatrix::<f64>::identity(2, 2)];
        k.correct(&mut e, &mut j);
        assert!((&e - &e0).norm() < 1e-15);
    }

    #[test]
    fn kernel_derivatives_match_finite_differences() {
        for k in [RobustKernel::Huber(1.3), RobustKernel::Cauchy(0.7)] {
            for s in [0.3, 1.0, 2.5, 10.0] {
                let h = 1e-6;
                let [_, d1, d2] = k.evaluate(s);
                let fd1 = (k.evaluate(s + h)[0] - k.evaluate(s - h)[0]) / (2.0 * h);
                let fd2 = (k.evaluate(s + h)[1] - k.evaluate(s - h)[1]) / (2.0 * h);
                assert!((d1 - fd1).abs() < 1e-6, "{k:?} {s}");
                assert!((d2 - fd2).abs() < 1e-6, "{k:?} {s}");
            }
        }
    }

    #[test]
    fn triggs_correction_preserves_gradient() {
        // Gradient of 0.5 rho(|e|^2) w.r.t. x is rho' J^T e; the corrected blocks must give it.
        let e0 = DVector::from_column_slice(&[1.5, -2.0]);
        let j0 = DMatrix::from_row_slice(2, 2, &[1.0, 0.5, -0.3, 2.0]);
        for k in [RobustKernel::Huber(1.0), RobustKernel::Cauchy(1.0)] {
            let (mut e, mut j) = (e0.clone(), vec![j0.clone()]);
            k.correct(&mut e, &mut j);
            let g = j[0].transpose() * &e;
            let [_, d1, _] = k.evaluate(e0.norm_squared());
            let g0 = j0.transpose() * &e0 * d1;
            assert!((g - g0).norm() < 1e-12, "{k:?}");
        }
    }

    #[test]
    fn information_whitening() {
        let info = DMatrix::from_row_slice(2, 2, &[4.0, 1.0, 1.0, 3.0]);
        let n = NoiseModel::information(info.clone()).unwrap();
        let mut r = DVector::from_column_slice(&[0.3, -0.7]);
        let q = (r.transpose() * &info * &r)[0];
        n.whiten(&mut r);
        assert!((r.norm_squared() - q).abs() < 1e-12);
        assert!(NoiseModel::information(DMatrix::from_row_slice(1, 1, &[-1.0])).is_err());
        let mut r = DVector::from_column_slice(&[1.0, 2.0]);
        NoiseModel::diagonal(&[0.5, 2.0]).whiten(&mut r);
        // In-place upper-triangular whitening equals the plain product, and a general W works.
        for w in [
            DMatrix::from_row_slice(3, 3, &[2.0, 1.0, -1.0, 0.0, 3.0, 0.5, 0.0, 0.0, 4.0]),
            DMatrix::from_row_slice(3, 3, &[2.0, 1.0, -1.0, 0.7, 3.0, 0.5, 0.0, 0.2, 4.0]),
        ] {
            let j0 = DMatrix::from_fn(3, 2, |r, c| (r * 2 + c) as f64 - 1.5);
            let mut j = j0.clone();
            NoiseModel::sqrt_information(w.clone()).whiten_jacobian(&mut j);
            assert!((j - &w * j0).amax() < 1e-14);
        }
        assert_eq!(r, DVector::from_column_slice(&[2.0, 1.0]));
    }
}
