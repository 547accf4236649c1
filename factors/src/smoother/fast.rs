//! The smoother's fast backend: Powell's dogleg with the Schur complement on landmarks,
//! specialised to the window's structure, with fixed-size blocks and reused buffers.
//!
//! It solves the same problem as the generic path (the factor graph handed to
//! `ftq_solver::optimize`), with the same cost, whitening and the same dogleg decisions and
//! stopping rules (`ftq_solver::SolverOptions` defaults), so both give the same steps to
//! rounding (tested in `smoother::tests`) — except for residuals in a robust kernel's region of
//! negative curvature (Huber beyond its scale, Cauchy), where this backend only rescales by
//! `sqrt(rho')` (see `robustify`) while `ftq_solver::RobustKernel::correct` applies the Triggs
//! correction, which is singular for Huber there.
//!
//! # Layout
//!
//! The frame block has 15 tangent dimensions per frame, `[dR, dp, v, b]`, `nf = 15 N`.
//! - IMU factors (frame `k` to `k + 1`) are evaluated with fixed-size math
//!   (`imu_residual`, 15x30 Jacobian), whitened by the segment's cached 15x15 square-root
//!   information `W`, and `J^T J` is scattered into the two diagonal and one sub-diagonal 15x15
//!   blocks of the frame Hessian `A` (dense, lower triangle, column-major, `nf x nf`). `W` is
//!   block diagonal, `diag(W_9, w_b)` (preintegration block, bias random walk), so only the 9
//!   preintegration rows are dense (`W_9 J_9`, 9x24); the 6 bias rows add `w_b^2` terms (a
//!   general `W` takes the full 15x30 path);
//! - the other frame-only factors (priors, fixation, attitude and marginal priors; one to three
//!   per window) are linearized through the [`ftq_solver::Factor`] trait;
//! - landmark factors are grouped by landmark: each landmark has a list of links (frame,
//!   optional pixel, optional range height), ordered by frame. A link's reprojection residual
//!   (2x6 pose and 2x3 landmark Jacobians) and range residual (1x6, 1x3) give a 6x6 pose block of
//!   `A`, a 6x3 block `B` (pose rows only) and a 3x3 contribution to the landmark block `C_l`.
//!
//! # One linear solve
//!
//! With `g = J^T e`, the Gauss-Newton step solves `H h = -g` by eliminating the landmarks:
//! `S = A - sum_l B_l C_l^-1 B_l^T` is accumulated landmark by landmark into a dense copy of `A`
//! (`T_a = B_a C_l^-1`, `S_ab -= T_a B_b^T` for the link pairs `a <= b`, lower triangle),
//! `r = -g_f + sum_l B_l C_l^-1 g_l`; `S` is factorized exploiting its structure (dense
//! poses, block-tridiagonal velocity/bias chain; private module `smoother::reduced`; a quarter
//! of the flops of a dense Cholesky; a dense faer Cholesky when a frame-only factor couples
//! frames further apart) and `h_f = S^-1 r`, then `h_l = C_l^-1 (-g_l - B_l^T h_f)`. The Cauchy step is
//! `h_sd = -(|g|^2 / g^T H g) g` with `g^T H g = g_f^T A g_f + sum_l (g_l^T C_l g_l + 2 sum_a
//! g_fa^T B_a g_l)`; the dogleg step is the usual combination clipped to the trust radius
//! `Delta`, accepted when the gain ratio exceeds 1e-3 (`Delta <- max(Delta, 3|h|)` above 0.75,
//! `Delta <- Delta / 2` below 0.25). Every trial counts as one iteration of the budget. After the
//! last accepted step no re-linearization is done (its result would not be used).
//!
//! The trial cost records each observation's pixel error; when the last step was accepted these
//! are the errors at the solution, and the smoother's culling uses them instead of projecting
//! again (`FastSolution::pixel_errors`).
//!
//! Every buffer lives in a [`FastWorkspace`] that the smoother keeps across updates, so an
//! update allocates almost nothing (the frame-only trait factors allocate their small
//! Jacobians).

use std::time::{Duration, Instant};

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::{Conj, MatMut, MatRef, Par};
use ftq_core::camera::{Camera, Extrinsic};
use ftq_solver::{KeyId, RobustKernel, SE3, Values, Variable, VectorN};
use nalgebra::{Matrix3, SMatrix, Vector2, Vector3};

use super::reduced::ReducedCholesky;
use super::window::NoisyFactor;
use crate::imu::Preintegrated;
use crate::imu::factor::imu_residual;
use crate::range_height::range_height_jacobians;
use crate::reprojection::reprojection_jacobians;

type M6x3 = SMatrix<f64, 6, 3>;
type M6 = SMatrix<f64, 6, 6>;
type V6 = SMatrix<f64, 6, 1>;
type M15 = SMatrix<f64, 15, 15>;
type M9 = SMatrix<f64, 9, 9>;
type M15x6 = SMatrix<f64, 15, 6>;
type V15 = SMatrix<f64, 15, 1>;

/// Stopping rules of `ftq_solver::SolverOptions::default()` (the generic path's; the function
/// tolerance is [`FastProblem::function_tolerance`]).
const GRADIENT_TOLERANCE: f64 = 1e-10;
const STEP_TOLERANCE: f64 = 1e-10;

/// An IMU factor between frame `frame` and frame `frame + 1`.
pub(super) struct ImuTerm<'a> {
    pub frame: usize,
    pub pim: &'a Preintegrated,
    /// Upper-triangular square-root information of the 15-dim residual.
    pub sqrt_info: M15,
    /// `sqrt_info` split as `diag(W_9, w_b)` when it is block diagonal (the preintegration's
    /// 9x9 block and the bias random walk's diagonal, as [`crate::ImuFactor::covariance`] builds
    /// it): then only the 9 preintegration rows have dense Jacobians.
    split: Option<(M9, [f64; 6])>,
}

impl<'a> ImuTerm<'a> {
    pub fn new(frame: usize, pim: &'a Preintegrated, sqrt_info: M15) -> Self {
        let w = &sqrt_info;
        // upper-triangular: only W[0..9, 9..15] and the bias block's off-diagonal can break it
        let block_diagonal = (9..15).all(|c| (0..c).all(|r| w[(r, c)] == 0.0));
        let split = block_diagonal.then(|| {
            (
                w.fixed_view::<9, 9>(0, 0).into_owned(),
                std::array::from_fn(|k| w[(9 + k, 9 + k)]),
            )
        });
        ImuTerm {
            frame,
            pim,
            sqrt_info,
            split,
        }
    }

    /// The unwhitened residual `r` at `st` and, with `jac`, its six Jacobian blocks (pose_i,
    /// v_i, b_i, pose_j, v_j, b_j; see [`IMU_BLOCKS`]).
    fn raw_residual(&self, st: &State, jac: bool) -> (V15, Option<[M15x6; 6]>) {
        let (i, k) = (self.frame, self.frame + 1);
        imu_residual(
            self.pim,
            [&st.poses[i], &st.poses[k]],
            [&st.vels[i], &st.vels[k]],
            [&st.biases[i], &st.biases[k]],
            jac,
        )
    }

    /// The whitened residual `e = W r` at `st` (the cost's term is `|e|^2`).
    fn whitened_residual(&self, st: &State) -> V15 {
        let (mut e, _) = self.raw_residual(st, false);
        mul_upper_in_place(&self.sqrt_info, &mut e);
        e
    }

    /// Linearizes the factor at `st`: adds the lower triangle of `J^T J` to the 30x30 block of
    /// `a` (`nf x nf`, column-major) at the factor's two frames, `J^T e` to `g` and `|e|^2` to
    /// `cost`, for the whitened `e = W r`, `J = W dr/dx`.
    ///
    /// With a block-diagonal `W = diag(W_9, w_b)` only the 9 preintegration rows
    /// `W_9 J_9` (columns pose_i, v_i, b_i, pose_j, v_j) are dense; the 6 bias random-walk rows
    /// `e_b = w_b (b_j - b_i)` have `d e_b / d b_i = -w_b`, `d e_b / d b_j = +w_b` and add
    /// `w_b^2` terms directly (the same sums as the general path without its zero terms).
    fn accumulate(&self, st: &State, a: &mut [f64], g: &mut [f64], nf: usize, cost: &mut f64) {
        let (r, js) = self.raw_residual(st, true);
        let js = js.expect("imu_residual returns the Jacobians when asked");
        let o = 15 * self.frame;
        let Some((w9, wb)) = &self.split else {
            let (mut e, mut j) = (r, stack_imu_jacobian::<15, 30>(&js));
            mul_upper_in_place(&self.sqrt_info, &mut e);
            mul_upper_in_place(&self.sqrt_info, &mut j);
            *cost += e.norm_squared();
            add_normal_equations(&j, &e, a, g, nf, o);
            return;
        };
        let mut e9 = r.fixed_rows::<9>(0).into_owned();
        let mut j9 = stack_imu_jacobian::<9, 24>(&js);
        mul_upper_in_place(w9, &mut e9);
        mul_upper_in_place(w9, &mut j9);
        let eb: [f64; 6] = std::array::from_fn(|q| wb[q] * r[9 + q]);
        *cost += e9.norm_squared() + eb.iter().map(|v| v * v).sum::<f64>();
        add_normal_equations(&j9, &e9, a, g, nf, o);
        // bias rows: columns 9.. (b_i) and 24.. (b_j)
        for q in 0..6 {
            let w2 = wb[q] * wb[q];
            let (ci, cj) = (o + 9 + q, o + 24 + q);
            a[ci * nf + ci] += w2;
            a[cj * nf + cj] += w2;
            a[ci * nf + cj] -= w2;
            g[ci] -= wb[q] * eb[q];
            g[cj] += wb[q] * eb[q];
        }
    }
}

/// The window problem for the fast backend.
pub(super) struct FastProblem<'a, C: Camera> {
    /// Keys of each frame's pose, velocity and bias (for the frame-only trait factors).
    pub frame_keys: Vec<[KeyId; 3]>,
    pub poses: Vec<SE3>,
    pub vels: Vec<Vector3<f64>>,
    pub biases: Vec<VectorN<6>>,
    /// Frame-only factors other than the IMU factors.
    pub frame_factors: Vec<NoisyFactor>,
    pub imu: Vec<ImuTerm<'a>>,
    pub landmarks: Vec<Vector3<f64>>,
    /// Landmark prior centre and sigma (None: no prior).
    pub landmark_prior: Option<(Vec<Vector3<f64>>, f64)>,
    /// (frame, landmark, pixel), each (frame, landmark) pair at most once.
    pub obs: Vec<(usize, usize, Vector2<f64>)>,
    /// (frame, landmark, height).
    pub ranges: Vec<(usize, usize, f64)>,
    pub camera: &'a C,
    pub extrinsic: Extrinsic,
    pub sigma_px: f64,
    pub kernel: Option<RobustKernel>,
    pub behind_penalty_px: f64,
    pub range_sigma: f64,
    pub range_offset: Vector3<f64>,
    pub max_iterations: usize,
    pub initial_trust_radius: f64,
    /// Stop after an accepted step with a relative cost decrease at most this.
    pub function_tolerance: f64,
}

/// The result of a fast solve.
pub(super) struct FastSolution {
    pub poses: Vec<SE3>,
    pub vels: Vec<Vector3<f64>>,
    pub biases: Vec<VectorN<6>>,
    pub landmarks: Vec<Vector3<f64>>,
    /// Pixel error `|pi(p_C) - z|` of each [`FastProblem::obs`] at the solution (infinite when
    /// it cannot be projected), when the solve evaluated it there (its last step was accepted).
    pub pixel_errors: Option<Vec<f64>>,
    pub summary: FastSummary,
}

/// Report of a fast solve.
#[derive(Debug, Clone, Default)]
pub struct FastSummary {
    pub initial_cost: f64,
    pub final_cost: f64,
    pub iterations: usize,
    pub accepted_steps: usize,
    /// Residuals, Jacobians and their accumulation into `A`, `B`, `C`, `g`.
    pub time_linearize: Duration,
    /// The landmark elimination `S = A - B C^-1 B^T` and its right-hand side.
    pub time_schur: Duration,
    /// Dense Cholesky of `S`, the triangular solves and the landmark back-substitution.
    pub time_factorize: Duration,
    /// Cauchy point, dogleg combination, model decrease.
    pub time_dogleg: Duration,
    /// Cost of the trial states.
    pub time_cost: Duration,
    pub time_total: Duration,
    /// Size of the reduced (frame) system.
    pub reduced_dim: usize,
}

/// One (landmark, frame) pair: the frame, the pixel (reprojection factor) and the height
/// (range factor), each optional.
#[derive(Debug, Clone, Copy)]
struct Link {
    frame: usize,
    pixel: Option<Vector2<f64>>,
    /// Index of the pixel in [`FastProblem::obs`].
    obs: usize,
    height: Option<f64>,
}

/// The optimization variables.
#[derive(Debug, Clone, Default)]
struct State {
    poses: Vec<SE3>,
    vels: Vec<Vector3<f64>>,
    biases: Vec<VectorN<6>>,
    landmarks: Vec<Vector3<f64>>,
}

/// Buffers of the fast backend, reused across iterations and updates.
#[derive(Debug, Clone, Default)]
pub struct FastWorkspace {
    nf: usize,
    /// Frame Hessian `A` (lower triangle, column-major nf x nf).
    a: Vec<f64>,
    /// Reduced system `S`, then its Cholesky factor (lower triangle).
    s: Vec<f64>,
    gf: Vec<f64>,
    /// Right-hand side, then the Gauss-Newton frame step.
    hf_gn: Vec<f64>,
    hf: Vec<f64>,
    sdf: Vec<f64>,
    /// Column `c` of `A` has non-zeros in rows `c..col_end[c]` only.
    col_end: Vec<usize>,
    c: Vec<Matrix3<f64>>,
    cinv: Vec<Matrix3<f64>>,
    gl: Vec<Vector3<f64>>,
    hl_gn: Vec<Vector3<f64>>,
    hl: Vec<Vector3<f64>>,
    sdl: Vec<Vector3<f64>>,
    /// `B` per link.
    b: Vec<M6x3>,
    /// Links of landmark `l`: `links[link_start[l]..link_start[l + 1]]`.
    link_start: Vec<usize>,
    links: Vec<Link>,
    state: State,
    trial: State,
    /// Pixel errors per observation at `state` and at `trial` (see [`FastSolution`]).
    px_err: Vec<f64>,
    trial_px_err: Vec<f64>,
    /// Whether every frame-only factor stays within two consecutive frames, so that the reduced
    /// system has the structure [`super::reduced`] exploits.
    banded: bool,
    chol: ReducedCholesky,
}

/// Robust kernel on a whitened residual `e` (dim R) with Jacobian rows `j` (R x K), in place;
/// returns rho(|e|^2).
///
/// With `s = |e|^2` and the kernel's derivatives `rho'`, `rho''`: when `rho'' > 0` the
/// Triggs correction `J <- sqrt(rho') (I - alpha e e^T / s) J`, `e <- sqrt(rho') e / (1 - alpha)`,
/// `alpha = 1 - sqrt(1 + 2 s rho'' / rho')`, makes `J^T J` and `J^T e` the Hessian and gradient of
/// rho to second order; when `rho'' <= 0` (Huber's linear region, Cauchy everywhere) the
/// correction would lower the curvature, down to a rank-deficient `J` (Huber: `alpha = 1`
/// exactly, `e` scaled by `1 / 0`, decided by rounding), so the residual and Jacobian are only
/// scaled by `sqrt(rho')` (iteratively reweighted least squares), Ceres' rule.
fn robustify<const R: usize, const K: usize>(
    kernel: Option<RobustKernel>,
    e: &mut SMatrix<f64, R, 1>,
    j: Option<&mut SMatrix<f64, R, K>>,
) -> f64 {
    let s = e.norm_squared();
    let Some(k) = kernel else { return s };
    let [rho, d1, d2] = k.evaluate(s);
    if s == 0.0 || d1 <= 0.0 {
        return rho;
    }
    let sqrt_d1 = d1.sqrt();
    let alpha = if d2 > 0.0 {
        1.0 - (1.0 + 2.0 * s * d2 / d1).sqrt()
    } else {
        0.0
    };
    if let Some(j) = j {
        if alpha != 0.0 {
            let etj = e.transpose() * *j;
            *j -= (alpha / s) * (*e * etj);
        }
        *j *= sqrt_d1;
    }
    *e *= sqrt_d1 / (1.0 - alpha);
    rho
}

/// `M[r0..r0 + 6, c0..c0 + 6] -= x y^T` for 6x3 blocks `x`, `y` (one Schur update), without a
/// temporary.
#[inline(always)]
fn sub_outer_6x3(m: &mut [f64], nf: usize, r0: usize, c0: usize, x: &M6x3, y: &M6x3) {
    let xs = x.as_slice();
    for c in 0..6 {
        let col: &mut [f64; 6] = (&mut m[(c0 + c) * nf + r0..(c0 + c) * nf + r0 + 6])
            .try_into()
            .expect("6 rows");
        let (y0, y1, y2) = (y[(c, 0)], y[(c, 1)], y[(c, 2)]);
        for r in 0..6 {
            col[r] -= xs[r] * y0 + xs[6 + r] * y1 + xs[12 + r] * y2;
        }
    }
}

/// `M[o..o + 6, o..o + 6] += blk` (a diagonal block; its upper part is written but not read).
#[inline(always)]
fn add_lower_6x6(m: &mut [f64], nf: usize, o: usize, blk: &M6) {
    for (c, src) in blk.as_slice().chunks_exact(6).enumerate() {
        let col = &mut m[(o + c) * nf + o..(o + c) * nf + o + 6];
        for (v, b) in col.iter_mut().zip(src) {
            *v += b;
        }
    }
}

/// The lower triangle of `M[o..o + 6, o..o + 6] -= x y^T` (a diagonal block of the Schur
/// update, `x y^T` symmetric).
#[inline(always)]
fn sub_outer_6x3_lower(m: &mut [f64], nf: usize, o: usize, x: &M6x3, y: &M6x3) {
    let xs = x.as_slice();
    for c in 0..6 {
        let col = &mut m[(o + c) * nf + o..(o + c) * nf + o + 6];
        let (y0, y1, y2) = (y[(c, 0)], y[(c, 1)], y[(c, 2)]);
        for r in c..6 {
            col[r] -= xs[r] * y0 + xs[6 + r] * y1 + xs[12 + r] * y2;
        }
    }
}

/// `x^T M x` for a symmetric column-major matrix of which only the lower triangle is read, and
/// in column `c` only the rows `c..col_end[c]` (the rest are zero).
fn sym_lower_quad(m: &[f64], nf: usize, col_end: &[usize], x: &[f64]) -> f64 {
    let mut q = 0.0;
    for c in 0..nf {
        let col = &m[c * nf + c..c * nf + col_end[c]];
        let xs = &x[c..col_end[c]];
        let off: f64 = col[1..].iter().zip(&xs[1..]).map(|(a, b)| a * b).sum();
        q += x[c] * (col[0] * x[c] + 2.0 * off);
    }
    q
}

/// Where the blocks of [`imu_residual`]'s Jacobian go in an IMU factor's 30 columns
/// `[pose_i, v_i, b_i, pose_j, v_j, b_j]` (the tangent layout `[dR, dp, v, b]` of two
/// consecutive frames): (first column, width). The velocity blocks are 15x6 with their 3
/// columns first.
const IMU_BLOCKS: [(usize, usize); 6] = [(0, 6), (6, 3), (9, 6), (15, 6), (21, 3), (24, 6)];

/// The first `R` rows of the IMU Jacobian blocks `js`, placed at [`IMU_BLOCKS`] in an `R x C`
/// matrix; a block that does not fit in `C` columns is left out (`C = 24` drops `b_j`, on which
/// the 9 preintegration rows do not depend).
fn stack_imu_jacobian<const R: usize, const C: usize>(js: &[M15x6; 6]) -> SMatrix<f64, R, C> {
    let mut j = SMatrix::<f64, R, C>::zeros();
    for (blk, &(c0, w)) in js.iter().zip(&IMU_BLOCKS) {
        if c0 + w <= C {
            j.view_mut((0, c0), (R, w))
                .copy_from(&blk.view((0, 0), (R, w)));
        }
    }
    j
}

/// `m <- W m` for an upper-triangular `W`, in place (the whitening of a residual or a
/// Jacobian by a square-root information). Row `r` of `W m` is
/// `sum_{q >= r} W[r, q] m[q]`, summed in increasing `q` (the dense product's order without its
/// zero terms): it reads rows `r..` of `m` only, so filling the rows top-down overwrites nothing
/// still needed.
fn mul_upper_in_place<const R: usize, const C: usize>(
    w: &SMatrix<f64, R, R>,
    m: &mut SMatrix<f64, R, C>,
) {
    for c in 0..C {
        let mut col = m.column_mut(c);
        for r in 0..R {
            let mut acc = 0.0;
            for q in r..R {
                acc += w[(r, q)] * col[q];
            }
            col[r] = acc;
        }
    }
}

/// Adds the lower triangle of `J^T J` (`C x C`, dot products of the columns of `J`) to `a`
/// (`nf x nf`, column-major) at rows and columns `o..o + C`, and `J^T e` to `g[o..o + C]`.
fn add_normal_equations<const R: usize, const C: usize>(
    j: &SMatrix<f64, R, C>,
    e: &SMatrix<f64, R, 1>,
    a: &mut [f64],
    g: &mut [f64],
    nf: usize,
    o: usize,
) {
    for c in 0..C {
        let jc = j.column(c);
        let col = &mut a[(o + c) * nf + o..(o + c) * nf + o + C];
        for (r, v) in col.iter_mut().enumerate().skip(c) {
            *v += j.column(r).dot(&jc);
        }
        g[o + c] += jc.dot(e);
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn dot3(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x.dot(y)).sum()
}

fn pose_part(v: &[f64], f: usize) -> V6 {
    V6::from_column_slice(&v[15 * f..15 * f + 6])
}

impl<C: Camera> FastProblem<'_, C> {
    /// Column offset of a frame key in the frame block.
    fn offset_of(&self, key: KeyId) -> Option<usize> {
        for (f, k) in self.frame_keys.iter().enumerate() {
            for (slot, off) in [(0usize, 0usize), (1, 6), (2, 9)] {
                if k[slot] == key {
                    return Some(15 * f + off);
                }
            }
        }
        None
    }

    /// Values holding only the keys of the frame-only trait factors.
    fn frame_values(&self, st: &State) -> Values {
        let mut v = Values::new();
        for (fac, _) in &self.frame_factors {
            for key in fac.keys() {
                for (f, k) in self.frame_keys.iter().enumerate() {
                    if k[0] == *key {
                        v.insert_dyn(*key, Box::new(st.poses[f]));
                    } else if k[1] == *key {
                        v.insert_dyn(*key, Box::new(st.vels[f]));
                    } else if k[2] == *key {
                        v.insert_dyn(*key, Box::new(st.biases[f]));
                    }
                }
            }
        }
        v
    }

    /// Group the observations and range readings by landmark (links ordered by frame).
    fn build_links(&self, ws: &mut FastWorkspace) {
        let nl = self.landmarks.len();
        let mut count = vec![0usize; nl + 1];
        for (_, li, _) in &self.obs {
            count[*li + 1] += 1;
        }
        for (_, li, _) in &self.ranges {
            count[*li + 1] += 1;
        }
        for l in 0..nl {
            count[l + 1] += count[l];
        }
        // upper bound of links per landmark; compacted below
        let mut fill = count.clone();
        let mut tmp: Vec<Option<Link>> = vec![None; count[nl]];
        let mut put =
            |li: usize, frame: usize, px: Option<(usize, Vector2<f64>)>, h: Option<f64>| {
                let (s, e) = (count[li], fill[li]);
                // the pixels come first and name each (frame, landmark) pair at most once, so only a
                // range reading looks for its pair's link
                if h.is_some()
                    && let Some(link) = tmp[s..e].iter_mut().flatten().find(|l| l.frame == frame)
                {
                    link.height = h;
                    return;
                }
                tmp[e] = Some(Link {
                    frame,
                    pixel: px.map(|p| p.1),
                    obs: px.map_or(usize::MAX, |p| p.0),
                    height: h,
                });
                fill[li] += 1;
            };
        for (k, (fi, li, px)) in self.obs.iter().enumerate() {
            put(*li, *fi, Some((k, *px)), None);
        }
        for (fi, li, h) in &self.ranges {
            put(*li, *fi, None, Some(*h));
        }
        ws.links.clear();
        ws.link_start.clear();
        for l in 0..nl {
            ws.link_start.push(ws.links.len());
            let group = &mut tmp[count[l]..fill[l]];
            group.sort_by_key(|x| x.map_or(usize::MAX, |x| x.frame));
            ws.links.extend(group.iter().flatten());
        }
        ws.link_start.push(ws.links.len());
    }

    /// Whitened, robustified reprojection residual; with the Jacobians (pose 2x6 | landmark
    /// 2x3) when `jac`.
    #[inline]
    fn reproj(
        &self,
        pose: &SE3,
        l: &Vector3<f64>,
        z: &Vector2<f64>,
        jac: bool,
    ) -> (f64, Vector2<f64>, SMatrix<f64, 2, 9>) {
        let w = 1.0 / self.sigma_px;
        let mut j = SMatrix::<f64, 2, 9>::zeros();
        if !jac {
            let pc = self
                .extrinsic
                .body_to_camera(&(pose.r.transpose() * (l - pose.p)));
            let mut e = match self.camera.project(&pc) {
                Some(px) => (px - z) * w,
                None => Vector2::repeat(self.behind_penalty_px * w),
            };
            let rho = robustify::<2, 9>(self.kernel, &mut e, None);
            return (rho, e, j);
        }
        match reprojection_jacobians(self.camera, &self.extrinsic, pose, l, z) {
            Some((r, jt, jl)) => {
                let mut e = r * w;
                j.fixed_view_mut::<2, 6>(0, 0).copy_from(&(jt * w));
                j.fixed_view_mut::<2, 3>(0, 6).copy_from(&(jl * w));
                let rho = robustify(self.kernel, &mut e, Some(&mut j));
                (rho, e, j)
            }
            None => {
                let mut e = Vector2::repeat(self.behind_penalty_px * w);
                let rho = robustify::<2, 9>(self.kernel, &mut e, None);
                (rho, e, j)
            }
        }
    }

    /// Total cost `1/2 sum rho` at `st`; None when not finite. `px_err[k]` receives the pixel
    /// error `|pi(p_C) - z|` of observation `k` (infinite when it cannot be projected).
    fn cost(&self, st: &State, ws: &FastWorkspace, px_err: &mut [f64]) -> Option<f64> {
        let mut c = 0.0;
        if !self.frame_factors.is_empty() {
            let values = self.frame_values(st);
            for (f, noise) in &self.frame_factors {
                let mut r = f.residual(&values);
                noise.whiten(&mut r);
                c += r.norm_squared();
            }
        }
        for t in &self.imu {
            c += t.whitened_residual(st).norm_squared();
        }
        let prior = self.landmark_prior.as_ref();
        for (li, l) in st.landmarks.iter().enumerate() {
            if let Some((centres, sigma)) = prior {
                c += ((l - centres[li]) / *sigma).norm_squared();
            }
            for link in &ws.links[ws.link_start[li]..ws.link_start[li + 1]] {
                let pose = &st.poses[link.frame];
                if let Some(z) = &link.pixel {
                    let pc = self
                        .extrinsic
                        .body_to_camera(&(pose.r.transpose() * (l - pose.p)));
                    let w = 1.0 / self.sigma_px;
                    let mut e = match self.camera.project(&pc) {
                        Some(px) => {
                            let d = px - z;
                            px_err[link.obs] = d.norm();
                            d * w
                        }
                        None => {
                            px_err[link.obs] = f64::INFINITY;
                            Vector2::repeat(self.behind_penalty_px * w)
                        }
                    };
                    c += robustify::<2, 9>(self.kernel, &mut e, None);
                }
                if let Some(h) = link.height {
                    let (r, _, _) = range_height_jacobians(pose, l, h, &self.range_offset);
                    c += (r / self.range_sigma).powi(2);
                }
            }
        }
        let c = 0.5 * c;
        c.is_finite().then_some(c)
    }

    /// Linearize at `ws.state`: fills `A`, `g`, `B`, `C`; returns the cost.
    fn linearize(&self, ws: &mut FastWorkspace) -> f64 {
        let nf = ws.nf;
        // only the lower triangle of A is used (and the full diagonal 15x15 blocks are written)
        for c in 0..nf {
            ws.a[c * nf + c / 15 * 15..(c + 1) * nf].fill(0.0);
        }
        ws.gf.iter_mut().for_each(|v| *v = 0.0);
        // every frame's own 15x15 block, widened by the factors below
        for (c, e) in ws.col_end.iter_mut().enumerate() {
            *e = (c / 15 + 1) * 15;
        }
        let st = &ws.state;
        let mut cost = 0.0;
        // frame-only trait factors
        if !self.frame_factors.is_empty() {
            let values = self.frame_values(st);
            for (f, noise) in &self.frame_factors {
                let (mut r, mut js) = f.linearize(&values);
                noise.whiten(&mut r);
                cost += r.norm_squared();
                for j in js.iter_mut() {
                    noise.whiten_jacobian(j);
                }
                let offs: Vec<usize> = f
                    .keys()
                    .iter()
                    .map(|k| self.offset_of(*k).expect("frame-only factor"))
                    .collect();
                for (a, ja) in js.iter().enumerate() {
                    let grad = ja.transpose() * &r;
                    for (i, g) in grad.iter().enumerate() {
                        ws.gf[offs[a] + i] += g;
                    }
                    for (b, jb) in js.iter().enumerate() {
                        let blk = ja.transpose() * jb;
                        for c in 0..jb.ncols() {
                            for r in 0..ja.ncols() {
                                let (row, col) = (offs[a] + r, offs[b] + c);
                                if row >= col {
                                    ws.a[col * nf + row] += blk[(r, c)];
                                    ws.col_end[col] = ws.col_end[col].max(row + 1);
                                }
                            }
                        }
                    }
                }
            }
        }
        // IMU factors: frames i and i + 1 are contiguous (30 columns)
        for t in &self.imu {
            let o = 15 * t.frame;
            t.accumulate(st, &mut ws.a, &mut ws.gf, nf, &mut cost);
            for e in &mut ws.col_end[o..o + 30] {
                *e = (*e).max(o + 30);
            }
        }
        // landmarks
        let prior = self.landmark_prior.as_ref();
        for li in 0..st.landmarks.len() {
            let l = &st.landmarks[li];
            let mut cl = Matrix3::<f64>::zeros();
            let mut gl = Vector3::<f64>::zeros();
            if let Some((centres, sigma)) = prior {
                let w = 1.0 / sigma;
                let e = (l - centres[li]) * w;
                cost += e.norm_squared();
                cl += Matrix3::identity() * (w * w);
                gl += e * w;
            }
            for k in ws.link_start[li]..ws.link_start[li + 1] {
                let link = ws.links[k];
                let pose = &st.poses[link.frame];
                let mut hpp = M6::zeros();
                let mut b = M6x3::zeros();
                let mut gp = V6::zeros();
                if let Some(z) = &link.pixel {
                    let (rho, e, j) = self.reproj(pose, l, z, true);
                    cost += rho;
                    let jp = j.fixed_view::<2, 6>(0, 0);
                    let jl = j.fixed_view::<2, 3>(0, 6);
                    hpp += jp.transpose() * jp;
                    b += jp.transpose() * jl;
                    cl += jl.transpose() * jl;
                    gp += jp.transpose() * e;
                    gl += jl.transpose() * e;
                }
                if let Some(h) = link.height {
                    let (r, jt, jlr) = range_height_jacobians(pose, l, h, &self.range_offset);
                    let w = 1.0 / self.range_sigma;
                    let e = r * w;
                    cost += e * e;
                    let jp = V6::from_column_slice(&jt) * w;
                    let jl = Vector3::from_column_slice(&jlr) * w;
                    hpp += jp * jp.transpose();
                    b += jp * jl.transpose();
                    cl += jl * jl.transpose();
                    gp += jp * e;
                    gl += jl * e;
                }
                let o = 15 * link.frame;
                add_lower_6x6(&mut ws.a, nf, o, &hpp);
                for (q, v) in gp.iter().enumerate() {
                    ws.gf[o + q] += v;
                }
                ws.b[k] = b;
            }
            ws.c[li] = cl;
            ws.gl[li] = gl;
        }
        0.5 * cost
    }

    /// `S = A - sum B C^-1 B^T` into `ws.s`, the right-hand side into `ws.hf_gn`, `C^-1` into
    /// `ws.cinv`; false when a landmark block is singular.
    fn schur(&self, ws: &mut FastWorkspace) -> bool {
        let nf = ws.nf;
        for c in 0..nf {
            let r0 = c * nf + c / 15 * 15;
            ws.s[r0..(c + 1) * nf].copy_from_slice(&ws.a[r0..(c + 1) * nf]);
        }
        for (r, g) in ws.hf_gn.iter_mut().zip(&ws.gf) {
            *r = -g;
        }
        let mut ok = true;
        for li in 0..ws.c.len() {
            let Some(ci) = ws.c[li].try_inverse() else {
                ok = false;
                ws.cinv[li] = Matrix3::zeros();
                continue;
            };
            ws.cinv[li] = ci;
            let (s0, s1) = (ws.link_start[li], ws.link_start[li + 1]);
            for a in s0..s1 {
                let fa = ws.links[a].frame;
                let ta = ws.b[a] * ci;
                let r = ta * ws.gl[li];
                for q in 0..6 {
                    ws.hf_gn[15 * fa + q] += r[q];
                }
                // diagonal block (lower triangle)
                sub_outer_6x3_lower(&mut ws.s, nf, 15 * fa, &ws.b[a], &ta);
                for b in a + 1..s1 {
                    let fb = ws.links[b].frame;
                    // links are ordered by frame: fb > fa, the block (fb, fa) is in the lower part
                    sub_outer_6x3(&mut ws.s, nf, 15 * fb, 15 * fa, &ws.b[b], &ta);
                }
            }
        }
        ok
    }

    /// Cholesky of `S` and the Gauss-Newton step into `ws.hf_gn`, `ws.hl_gn`; false when `S` is
    /// not positive definite.
    fn factorize_and_solve(&self, ws: &mut FastWorkspace) -> bool {
        let nf = ws.nf;
        if ws.banded {
            if !ws.chol.factor(&ws.s, nf) {
                return false;
            }
            ws.chol.solve(&mut ws.hf_gn);
            return self.back_substitute(ws);
        }
        let req = llt::factor::cholesky_in_place_scratch::<f64>(nf, Par::Seq, Default::default());
        let mut mem = MemBuffer::new(req);
        let stack = MemStack::new(&mut mem);
        let s = MatMut::from_column_major_slice_mut(&mut ws.s, nf, nf);
        if llt::factor::cholesky_in_place(
            s,
            Default::default(),
            Par::Seq,
            stack,
            Default::default(),
        )
        .is_err()
        {
            return false;
        }
        let l = MatRef::from_column_major_slice(&ws.s, nf, nf);
        let rhs = MatMut::from_column_major_slice_mut(&mut ws.hf_gn, nf, 1);
        llt::solve::solve_in_place_with_conj(l, Conj::No, rhs, Par::Seq, stack);
        self.back_substitute(ws)
    }

    /// The landmark steps from the frame step `ws.hf_gn`; false when it is not finite.
    fn back_substitute(&self, ws: &mut FastWorkspace) -> bool {
        if !ws.hf_gn.iter().all(|v| v.is_finite()) {
            return false;
        }
        for li in 0..ws.c.len() {
            let mut r = -ws.gl[li];
            for k in ws.link_start[li]..ws.link_start[li + 1] {
                r -= ws.b[k].transpose() * pose_part(&ws.hf_gn, ws.links[k].frame);
            }
            ws.hl_gn[li] = ws.cinv[li] * r;
        }
        true
    }

    /// `x^T H x` for a vector split into frame and landmark parts.
    fn quad(&self, ws: &FastWorkspace, xf: &[f64], xl: &[Vector3<f64>]) -> f64 {
        let mut q = sym_lower_quad(&ws.a, ws.nf, &ws.col_end, xf);
        for (li, x) in xl.iter().enumerate() {
            q += x.dot(&(ws.c[li] * x));
            for k in ws.link_start[li]..ws.link_start[li + 1] {
                q += 2.0 * pose_part(xf, ws.links[k].frame).dot(&(ws.b[k] * x));
            }
        }
        q
    }

    fn retract(st: &State, hf: &[f64], hl: &[Vector3<f64>], out: &mut State) {
        out.poses.clear();
        out.poses.extend(
            st.poses
                .iter()
                .enumerate()
                .map(|(f, p)| p.retract(&hf[15 * f..15 * f + 6])),
        );
        out.vels.clear();
        out.vels.extend(
            st.vels
                .iter()
                .enumerate()
                .map(|(f, v)| v + Vector3::from_column_slice(&hf[15 * f + 6..15 * f + 9])),
        );
        out.biases.clear();
        out.biases.extend(
            st.biases
                .iter()
                .enumerate()
                .map(|(f, b)| b + VectorN::<6>::from_column_slice(&hf[15 * f + 9..15 * f + 15])),
        );
        out.landmarks.clear();
        out.landmarks
            .extend(st.landmarks.iter().zip(hl).map(|(l, d)| l + d));
    }

    fn prepare(&self, ws: &mut FastWorkspace) {
        let nf = 15 * self.poses.len();
        let nl = self.landmarks.len();
        ws.nf = nf;
        ws.a.resize(nf * nf, 0.0);
        ws.s.resize(nf * nf, 0.0);
        for v in [&mut ws.gf, &mut ws.hf_gn, &mut ws.hf, &mut ws.sdf] {
            v.resize(nf, 0.0);
        }
        ws.col_end.resize(nf, 0);
        ws.c.resize(nl, Matrix3::zeros());
        ws.cinv.resize(nl, Matrix3::zeros());
        for v in [&mut ws.gl, &mut ws.hl_gn, &mut ws.hl, &mut ws.sdl] {
            v.resize(nl, Vector3::zeros());
        }
        self.build_links(ws);
        ws.banded = self.frame_factors.iter().all(|(f, _)| {
            let frames = f
                .keys()
                .iter()
                .filter_map(|k| self.offset_of(*k).map(|o| o / 15));
            let (lo, hi) = frames.fold((usize::MAX, 0), |(lo, hi), f| (lo.min(f), hi.max(f)));
            hi <= lo.saturating_add(1)
        });
        ws.b.resize(ws.links.len(), M6x3::zeros());
        let st = &mut ws.state;
        st.poses.clear();
        st.poses.extend_from_slice(&self.poses);
        st.vels.clear();
        st.vels.extend_from_slice(&self.vels);
        st.biases.clear();
        st.biases.extend_from_slice(&self.biases);
        st.landmarks.clear();
        st.landmarks.extend_from_slice(&self.landmarks);
    }

    /// Run the dogleg.
    pub fn solve(self, ws: &mut FastWorkspace) -> FastSolution {
        let t0 = Instant::now();
        self.prepare(ws);
        let mut sum = FastSummary {
            reduced_dim: ws.nf,
            ..Default::default()
        };
        let tl = Instant::now();
        let mut cost = self.linearize(ws);
        sum.time_linearize += tl.elapsed();
        sum.initial_cost = cost;
        let mut radius = self.initial_trust_radius;
        // Gauss-Newton step of the current linearization: None = not computed yet
        let mut gn: Option<bool> = None;
        // whether ws.px_err holds the pixel errors at ws.state (computed by an accepted trial)
        let mut px_err_valid = false;
        while sum.iterations < self.max_iterations {
            let gmax = ws
                .gf
                .iter()
                .map(|v| v.abs())
                .chain(ws.gl.iter().map(|v| v.amax()))
                .fold(0.0f64, f64::max);
            if gmax <= GRADIENT_TOLERANCE {
                break;
            }
            sum.iterations += 1;
            if gn.is_none() {
                let ts = Instant::now();
                let ok = self.schur(ws);
                sum.time_schur += ts.elapsed();
                let tf = Instant::now();
                gn = Some(ok && self.factorize_and_solve(ws));
                sum.time_factorize += tf.elapsed();
            }
            let td = Instant::now();
            // Cauchy point
            let gg = dot(&ws.gf, &ws.gf) + dot3(&ws.gl, &ws.gl);
            let (gf, gl) = (std::mem::take(&mut ws.gf), std::mem::take(&mut ws.gl));
            let ghg = self.quad(ws, &gf, &gl);
            let alpha = if ghg > 0.0 {
                gg / ghg
            } else {
                radius / gg.sqrt()
            };
            for (s, g) in ws.sdf.iter_mut().zip(&gf) {
                *s = -alpha * g;
            }
            for (s, g) in ws.sdl.iter_mut().zip(&gl) {
                *s = -alpha * g;
            }
            let sd_norm = (dot(&ws.sdf, &ws.sdf) + dot3(&ws.sdl, &ws.sdl)).sqrt();
            let gn_ok = gn == Some(true);
            let gn_norm = if gn_ok {
                (dot(&ws.hf_gn, &ws.hf_gn) + dot3(&ws.hl_gn, &ws.hl_gn)).sqrt()
            } else {
                f64::INFINITY
            };
            if gn_ok && gn_norm <= radius {
                ws.hf.copy_from_slice(&ws.hf_gn);
                ws.hl.copy_from_slice(&ws.hl_gn);
            } else if sd_norm >= radius {
                let k = radius / sd_norm;
                for (h, s) in ws.hf.iter_mut().zip(&ws.sdf) {
                    *h = k * s;
                }
                for (h, s) in ws.hl.iter_mut().zip(&ws.sdl) {
                    *h = k * s;
                }
            } else if gn_ok {
                // sd + beta (gn - sd), |.| = radius
                let mut a = 0.0;
                let mut b = 0.0;
                for (x, y) in ws.hf_gn.iter().zip(&ws.sdf) {
                    a += (x - y) * (x - y);
                    b += y * (x - y);
                }
                for (x, y) in ws.hl_gn.iter().zip(&ws.sdl) {
                    a += (x - y).norm_squared();
                    b += y.dot(&(x - y));
                }
                b *= 2.0;
                let c = sd_norm * sd_norm - radius * radius;
                let beta = (-b + (b * b - 4.0 * a * c).max(0.0).sqrt()) / (2.0 * a);
                for ((h, x), y) in ws.hf.iter_mut().zip(&ws.sdf).zip(&ws.hf_gn) {
                    *h = x + beta * (y - x);
                }
                for ((h, x), y) in ws.hl.iter_mut().zip(&ws.sdl).zip(&ws.hl_gn) {
                    *h = x + beta * (y - x);
                }
            } else {
                ws.hf.copy_from_slice(&ws.sdf);
                ws.hl.copy_from_slice(&ws.sdl);
            }
            let step = (dot(&ws.hf, &ws.hf) + dot3(&ws.hl, &ws.hl)).sqrt();
            if step <= STEP_TOLERANCE {
                ws.gf = gf;
                ws.gl = gl;
                sum.time_dogleg += td.elapsed();
                break;
            }
            let (hf, hl) = (std::mem::take(&mut ws.hf), std::mem::take(&mut ws.hl));
            let model_decrease = -(dot(&gf, &hf) + dot3(&gl, &hl) + 0.5 * self.quad(ws, &hf, &hl));
            ws.gf = gf;
            ws.gl = gl;
            sum.time_dogleg += td.elapsed();
            let tc = Instant::now();
            let mut trial = std::mem::take(&mut ws.trial);
            Self::retract(&ws.state, &hf, &hl, &mut trial);
            ws.hf = hf;
            ws.hl = hl;
            let mut err = std::mem::take(&mut ws.trial_px_err);
            err.resize(self.obs.len(), f64::INFINITY);
            let new_cost = self.cost(&trial, ws, &mut err);
            ws.trial_px_err = err;
            sum.time_cost += tc.elapsed();
            let ratio = new_cost.map_or(f64::NEG_INFINITY, |nc| (cost - nc) / model_decrease);
            let accept = new_cost.is_some() && model_decrease > 0.0 && ratio > 1e-3;
            if ratio > 0.75 {
                radius = radius.max(3.0 * step);
            } else if ratio < 0.25 {
                radius *= 0.5;
            }
            if !accept {
                ws.trial = trial;
                if radius < 1e-32 {
                    break;
                }
                continue;
            }
            let nc = new_cost.expect("accepted");
            sum.accepted_steps += 1;
            std::mem::swap(&mut ws.state, &mut trial);
            ws.trial = trial;
            std::mem::swap(&mut ws.px_err, &mut ws.trial_px_err);
            px_err_valid = true;
            let old = cost;
            cost = nc;
            gn = None;
            if (old - nc).abs() <= self.function_tolerance * old {
                break;
            }
            if sum.iterations < self.max_iterations {
                let tl = Instant::now();
                cost = self.linearize(ws);
                sum.time_linearize += tl.elapsed();
            }
        }
        sum.final_cost = cost;
        sum.time_total = t0.elapsed();
        let st = &ws.state;
        FastSolution {
            poses: st.poses.clone(),
            vels: st.vels.clone(),
            biases: st.biases.clone(),
            landmarks: st.landmarks.clone(),
            pixel_errors: px_err_valid.then(|| ws.px_err.clone()),
            summary: sum,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ImuFactor;
    use crate::imu::{ImuBias, PreintegrationParams};
    use ftq_core::camera::AnyCamera;
    use ftq_core::rng::Rng;

    /// A 0.3 s preintegration with a biased, noisy spin, and a random two-frame state near it.
    fn imu_fixture(seed: u64) -> (Preintegrated, State) {
        let mut rng = Rng::new(seed);
        let mut pim = Preintegrated::new(
            PreintegrationParams::default(),
            ImuBias::new(rng.normal3(0.1), rng.normal3(0.01)),
        );
        for k in 0..60 {
            let t = k as f64 * 0.005;
            let acc = Vector3::new(0.5 * t.sin(), -0.3, 9.81) + rng.normal3(0.3);
            let gyro = Vector3::new(0.2, -0.4 * t.cos(), 1.5) + rng.normal3(0.2);
            pim.integrate(&acc, &gyro, 0.005).unwrap();
        }
        let st = State {
            poses: (0..2)
                .map(|_| SE3::new(ftq_core::so3::exp(&rng.normal3(1.0)), rng.normal3(2.0)))
                .collect(),
            vels: (0..2).map(|_| rng.normal3(1.0)).collect(),
            biases: (0..2)
                .map(|_| VectorN::<6>::from_fn(|_, _| 0.05 * rng.normal()))
                .collect(),
            landmarks: Vec::new(),
        };
        (pim, st)
    }

    #[test]
    fn upper_triangular_product_matches_dense() {
        let mut rng = Rng::new(3);
        let w = SMatrix::<f64, 9, 9>::from_fn(|r, c| if r <= c { rng.normal() } else { 0.0 });
        let m = SMatrix::<f64, 9, 4>::from_fn(|_, _| rng.normal());
        let mut x = m;
        mul_upper_in_place(&w, &mut x);
        assert!((x - w * m).amax() < 1e-13);
    }

    /// The stacked, whitened 15x30 IMU Jacobian against central differences of the whitened
    /// residual through the backend's own retraction (checks the column layout).
    #[test]
    fn imu_jacobian_matches_finite_differences() {
        let (pim, st) = imu_fixture(5);
        let t = ImuTerm::new(0, &pim, ImuFactor::sqrt_information(&pim).unwrap());
        let (_, js) = t.raw_residual(&st, true);
        let mut j = stack_imu_jacobian::<15, 30>(&js.unwrap());
        mul_upper_in_place(&t.sqrt_info, &mut j);
        let (eps, mut out) = (1e-6, State::default());
        let mut worst = 0.0f64;
        for c in 0..30 {
            let mut h = vec![0.0; 30];
            h[c] = eps;
            FastProblem::<AnyCamera>::retract(&st, &h, &[], &mut out);
            let plus = t.whitened_residual(&out);
            h[c] = -eps;
            FastProblem::<AnyCamera>::retract(&st, &h, &[], &mut out);
            let minus = t.whitened_residual(&out);
            let fd = (plus - minus) / (2.0 * eps);
            let scale = 1.0 + j.column(c).amax();
            worst = worst.max((fd - j.column(c)).amax() / scale);
        }
        assert!(worst < 1e-5, "worst relative column error {worst}");
    }

    /// The block-diagonal shortcut and the general 15x30 path give the same `A`, `g` and cost.
    #[test]
    fn imu_block_diagonal_path_matches_general_path() {
        for seed in [1, 2] {
            let (pim, st) = imu_fixture(seed);
            let split = ImuTerm::new(0, &pim, ImuFactor::sqrt_information(&pim).unwrap());
            assert!(split.split.is_some());
            let general = ImuTerm {
                split: None,
                ..ImuTerm::new(0, &pim, split.sqrt_info)
            };
            let nf = 30;
            let run = |t: &ImuTerm<'_>| {
                let (mut a, mut g, mut cost) = (vec![0.0; nf * nf], vec![0.0; nf], 0.0);
                t.accumulate(&st, &mut a, &mut g, nf, &mut cost);
                (a, g, cost)
            };
            let (a1, g1, c1) = run(&split);
            let (a2, g2, c2) = run(&general);
            let amax = a2.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let gmax = g2.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for c in 0..nf {
                for r in c..nf {
                    let (x, y) = (a1[c * nf + r], a2[c * nf + r]);
                    assert!((x - y).abs() <= 1e-12 * amax, "A[{r},{c}]: {x} vs {y}");
                }
                assert!((g1[c] - g2[c]).abs() <= 1e-12 * gmax, "g[{c}]");
            }
            assert!(c1 > 0.0 && (c1 - c2).abs() <= 1e-12 * c2, "{c1} vs {c2}");
            let e = general.whitened_residual(&st);
            assert!((c2 - e.norm_squared()).abs() <= 1e-12 * c2);
        }
    }

    #[test]
    fn symmetric_lower_quadratic_form_matches_dense() {
        let n = 30;
        // banded: |i - j| < 15
        let full = nalgebra::DMatrix::<f64>::from_fn(n, n, |i, j| {
            let (a, b) = (i.max(j) as f64, i.min(j) as f64);
            if i.abs_diff(j) < 15 {
                1.0 / (1.0 + a + 2.0 * b) + if i == j { 2.0 } else { 0.0 }
            } else {
                0.0
            }
        });
        // lower triangle only, garbage above
        let mut m = vec![0.0; n * n];
        for c in 0..n {
            for r in 0..n {
                m[c * n + r] = if r >= c { full[(r, c)] } else { 1e9 };
            }
        }
        let col_end: Vec<usize> = (0..n).map(|c| (c + 15).min(n)).collect();
        let x: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
        let xv = nalgebra::DVector::from_column_slice(&x);
        let want = xv.dot(&(&full * &xv));
        assert!((sym_lower_quad(&m, n, &col_end, &x) - want).abs() < 1e-12);
    }

    #[test]
    fn schur_outer_update_matches_dense() {
        let n = 12;
        let x = M6x3::from_fn(|i, j| (i as f64 + 0.3 * j as f64).cos());
        let y = M6x3::from_fn(|i, j| (0.5 * i as f64 - j as f64).sin());
        let mut m = vec![1.0; n * n];
        sub_outer_6x3(&mut m, n, 6, 0, &x, &y);
        let want = x * y.transpose();
        for c in 0..n {
            for r in 0..n {
                let expect = if (6..12).contains(&r) && c < 6 {
                    1.0 - want[(r - 6, c)]
                } else {
                    1.0
                };
                assert!((m[c * n + r] - expect).abs() < 1e-14);
            }
        }
    }
}
