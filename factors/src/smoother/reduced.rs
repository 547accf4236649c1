//! Structured Cholesky factorization of the fast backend's reduced (frame) system.
//!
//! After the landmarks are eliminated, the reduced system `S` (`nf = 15 N`, frame `k` at
//! columns `15 k .. 15 k + 15` as `[dR, dp | v, b]`) is dense only in its pose part: landmarks
//! couple every pair of poses, but velocities and biases (`vb_k`, 9 dims) are only coupled by
//! the IMU factors between consecutive frames. Ordered as `[vb_0 .. vb_{N-1} | pose_0 ..
//! pose_{N-1}]`,
//! ```text
//! S = [ V   Q^T ]    V: block tridiagonal (9x9 blocks V_kk, V_k,k-1)
//!     [ Q   P   ]    Q^T: block (vb_k, pose_j) non-zero only for |j - k| <= 1; P: dense 6N x 6N
//! ```
//! and the Cholesky factor is `L = [L_V 0; W^T L_P]` with
//! - `L_V` block lower bidiagonal: `E_k = V_k,k-1 D_{k-1}^-T`, `D_k D_k^T = V_kk - E_k E_k^T`;
//! - `W = L_V^-1 Q^T` by block forward substitution, `W_k = D_k^-1 (Q^T_k - E_k W_{k-1})`; row
//!   block `k` of `W` is non-zero only in pose columns `j <= k + 1`;
//! - `L_P L_P^T = P - W^T W`, accumulated as one rank-9 update per row block of `W` restricted
//!   to its non-zero columns, then a dense Cholesky (faer, sequential).
//!
//! This costs about a quarter of the flops of a dense Cholesky of `S` (for `N = 10`: about 160k
//! multiply-adds instead of 560k) and gives the same factorization in exact arithmetic. `S` is
//! positive definite if and only if every `D_k` and `L_P` exist, so failures are reported as for
//! the dense factorization. The solve `S x = r` is `L_V y_v = r_v`,
//! `x_p = (L_P L_P^T)^-1 (r_p - W^T y_v)`, `L_V^T x_v = y_v - W x_p`.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt;
use faer::linalg::matmul::triangular::{BlockStructure, matmul};
use faer::{Accum, Conj, MatMut, MatRef, Par};
use nalgebra::{Cholesky, SMatrix};

type M9 = SMatrix<f64, 9, 9>;
type M9x6 = SMatrix<f64, 9, 6>;
type V9 = SMatrix<f64, 9, 1>;
type V6 = SMatrix<f64, 6, 1>;

/// Factor of the reduced system and its buffers (reused across factorizations).
#[derive(Debug, Clone, Default)]
pub(super) struct ReducedCholesky {
    n: usize,
    /// Lower Cholesky factors `D_k` of the velocity-bias chain (upper part not read).
    d: Vec<M9>,
    /// Sub-diagonal blocks `E_k` (index 0 unused).
    e: Vec<M9>,
    /// `W` by row blocks: block `k` (9 x 6N, column-major) at `9 * 6N * k`.
    w: Vec<f64>,
    /// `P - W^T W`, then its Cholesky factor `L_P` (6N x 6N, column-major, lower).
    p: Vec<f64>,
    /// faer scratch, for the pose dimension it was sized for.
    mem: Scratch,
    yv: Vec<V9>,
    xp: Vec<f64>,
}

/// faer scratch memory for a pose dimension; a clone starts empty (it is re-created on use).
#[derive(Default)]
struct Scratch(Option<(usize, MemBuffer)>);

impl Clone for Scratch {
    fn clone(&self) -> Self {
        Scratch(None)
    }
}

impl std::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Scratch({:?})", self.0.as_ref().map(|m| m.0))
    }
}

/// Block `(r0.., c0..)` of a column-major `nf x nf` matrix.
#[inline(always)]
fn block<const R: usize, const C: usize>(
    s: &[f64],
    nf: usize,
    r0: usize,
    c0: usize,
) -> SMatrix<f64, R, C> {
    SMatrix::from_fn(|r, c| s[(c0 + c) * nf + r0 + r])
}

impl ReducedCholesky {
    /// Number of pose columns of `W`'s row block `k` that can be non-zero.
    fn width(&self, k: usize) -> usize {
        6 * (k + 2).min(self.n)
    }

    /// Factorize `S` (lower triangle of the column-major `nf x nf` matrix `s`, `nf = 15 N`);
    /// false when `S` is not positive definite.
    pub fn factor(&mut self, s: &[f64], nf: usize) -> bool {
        let n = nf / 15;
        self.n = n;
        let (nv, np) = (9 * n, 6 * n);
        self.d.resize(n, M9::zeros());
        self.e.resize(n, M9::zeros());
        self.w.clear();
        self.w.resize(nv * np, 0.0);
        self.p.resize(np * np, 0.0);
        // pose block P (lower triangle)
        for j in 0..n {
            for c in 0..6 {
                let col = &mut self.p[(6 * j + c) * np..(6 * j + c + 1) * np];
                for i in j..n {
                    let src = &s[(15 * j + c) * nf + 15 * i..(15 * j + c) * nf + 15 * i + 6];
                    col[6 * i..6 * i + 6].copy_from_slice(src);
                }
            }
        }
        for k in 0..n {
            let o = 15 * k + 6;
            // V_kk from its lower triangle
            let mut vkk = M9::from_fn(|r, c| {
                let (r, c) = (r.max(c), r.min(c));
                s[(o + c) * nf + o + r]
            });
            if k > 0 {
                // E_k^T = D_{k-1}^-1 V_k,k-1^T
                let mut et = block::<9, 9>(s, nf, o, o - 15).transpose();
                if !self.d[k - 1].solve_lower_triangular_mut(&mut et) {
                    return false;
                }
                let ek = et.transpose();
                vkk -= ek * et;
                self.e[k] = ek;
            }
            let Some(ch) = Cholesky::new(vkk) else {
                return false;
            };
            let dk = ch.unpack_dirty();
            // row block k of W: D_k^-1 (Q^T_k - E_k W_{k-1}), on its pose columns < width(k)
            let (m, mp) = (self.width(k), self.width(k.max(1) - 1));
            let (done, rest) = self.w.split_at_mut(9 * np * k);
            let x = &mut rest[..9 * m];
            for j in k.saturating_sub(1)..m / 6 {
                let blk: M9x6 = if j <= k {
                    block::<9, 6>(s, nf, o, 15 * j)
                } else {
                    block::<6, 9>(s, nf, 15 * j, o).transpose()
                };
                x[54 * j..54 * j + 54].copy_from_slice(blk.as_slice());
            }
            let mut xm = MatMut::from_column_major_slice_mut(x, 9, m);
            if k > 0 {
                let wprev =
                    MatRef::from_column_major_slice(&done[9 * np * (k - 1)..][..9 * mp], 9, mp);
                let ek = MatRef::from_column_major_slice(self.e[k].as_slice(), 9, 9);
                faer::linalg::matmul::matmul(
                    xm.as_mut().submatrix_mut(0, 0, 9, mp),
                    Accum::Add,
                    ek,
                    wprev,
                    -1.0,
                    Par::Seq,
                );
            }
            faer::linalg::triangular_solve::solve_lower_triangular_in_place(
                MatRef::from_column_major_slice(dk.as_slice(), 9, 9),
                xm,
                Par::Seq,
            );
            self.d[k] = dk;
        }
        // P - W^T W, one rank-9 update per row block on its non-zero columns
        for k in 0..n {
            let m = self.width(k);
            let wk = MatRef::from_column_major_slice(&self.w[9 * np * k..][..9 * m], 9, m);
            let dst =
                MatMut::from_column_major_slice_mut(&mut self.p, np, np).submatrix_mut(0, 0, m, m);
            matmul(
                dst,
                BlockStructure::TriangularLower,
                Accum::Add,
                wk.transpose(),
                BlockStructure::Rectangular,
                wk,
                BlockStructure::Rectangular,
                -1.0,
                Par::Seq,
            );
        }
        let mut mem = match self.mem.0.take() {
            Some((d, m)) if d == np => m,
            _ => MemBuffer::new(
                llt::factor::cholesky_in_place_scratch::<f64>(np, Par::Seq, Default::default())
                    .or(llt::solve::solve_in_place_scratch::<f64>(np, 1, Par::Seq)),
            ),
        };
        let ok = llt::factor::cholesky_in_place(
            MatMut::from_column_major_slice_mut(&mut self.p, np, np),
            Default::default(),
            Par::Seq,
            MemStack::new(&mut mem),
            Default::default(),
        )
        .is_ok();
        self.mem.0 = Some((np, mem));
        ok
    }

    /// Solve `S x = r` in place (`r` in the interleaved frame layout) with the last factor.
    pub fn solve(&mut self, r: &mut [f64]) {
        let n = self.n;
        let np = 6 * n;
        // L_V y_v = r_v
        self.yv.resize(n, V9::zeros());
        for k in 0..n {
            let mut y = V9::from_column_slice(&r[15 * k + 6..15 * k + 15]);
            if k > 0 {
                y -= self.e[k] * self.yv[k - 1];
            }
            self.d[k].solve_lower_triangular_mut(&mut y);
            self.yv[k] = y;
        }
        // x_p = P'^-1 (r_p - W^T y_v); row block k of W reaches pose columns < width(k)
        self.xp.resize(np, 0.0);
        for j in 0..n {
            let mut t = V6::from_column_slice(&r[15 * j..15 * j + 6]);
            for k in j.saturating_sub(1)..n {
                let wkj = M9x6::from_column_slice(&self.w[9 * np * k + 54 * j..][..54]);
                t -= wkj.transpose() * self.yv[k];
            }
            self.xp[6 * j..6 * j + 6].copy_from_slice(t.as_slice());
        }
        let (d, mut mem) = self.mem.0.take().expect("factorized");
        llt::solve::solve_in_place_with_conj(
            MatRef::from_column_major_slice(&self.p, np, np),
            Conj::No,
            MatMut::from_column_major_slice_mut(&mut self.xp, np, 1),
            Par::Seq,
            MemStack::new(&mut mem),
        );
        self.mem.0 = Some((d, mem));
        // L_V^T x_v = y_v - W x_p, backwards
        let mut next = V9::zeros();
        for k in (0..n).rev() {
            let mut z = self.yv[k];
            for j in 0..(k + 2).min(n) {
                let wkj = M9x6::from_column_slice(&self.w[9 * np * k + 54 * j..][..54]);
                z -= wkj * V6::from_column_slice(&self.xp[6 * j..6 * j + 6]);
            }
            if k + 1 < n {
                z -= self.e[k + 1].transpose() * next;
            }
            self.d[k].tr_solve_lower_triangular_mut(&mut z);
            next = z;
            r[15 * k + 6..15 * k + 15].copy_from_slice(z.as_slice());
        }
        for j in 0..n {
            r[15 * j..15 * j + 6].copy_from_slice(&self.xp[6 * j..6 * j + 6]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// A random SPD matrix with the window's structure: dense poses, tridiagonal vb chain.
    fn structured(n: usize, seed: u64) -> DMatrix<f64> {
        let mut rng = ftq_core::rng::Rng::new(seed);
        let nf = 15 * n;
        let mut j = DMatrix::<f64>::zeros(0, nf);
        let mut push = |cols: &[usize], rng: &mut ftq_core::rng::Rng| {
            let rows = cols.len();
            let mut blk = DMatrix::<f64>::zeros(rows, nf);
            for r in 0..rows {
                for &c in cols {
                    blk[(r, c)] = rng.normal();
                }
            }
            let old = j.nrows();
            j = j.clone().resize_vertically(old + rows, 0.0);
            j.view_mut((old, 0), (rows, nf)).copy_from(&blk);
        };
        for k in 0..n.saturating_sub(1) {
            let cols: Vec<usize> = (15 * k..15 * k + 30).collect();
            push(&cols, &mut rng);
        }
        for k in 0..n {
            let cols: Vec<usize> = (15 * k..15 * k + 15).collect();
            push(&cols, &mut rng);
        }
        // landmark-like terms: all poses
        let poses: Vec<usize> = (0..n).flat_map(|k| 15 * k..15 * k + 6).collect();
        push(&poses, &mut rng);
        j.transpose() * &j + DMatrix::identity(nf, nf) * 1e-3
    }

    #[test]
    fn structured_cholesky_solves_like_dense() {
        for n in [1, 2, 3, 10] {
            let s = structured(n, 7 + n as u64);
            let nf = 15 * n;
            // lower triangle only, garbage above
            let mut buf = vec![0.0; nf * nf];
            for c in 0..nf {
                for r in 0..nf {
                    buf[c * nf + r] = if r >= c { s[(r, c)] } else { 1e30 };
                }
            }
            let mut ch = ReducedCholesky::default();
            assert!(ch.factor(&buf, nf));
            let rhs: Vec<f64> = (0..nf).map(|i| (i as f64 * 0.37).sin()).collect();
            let mut x = rhs.clone();
            ch.solve(&mut x);
            let want = s
                .clone()
                .cholesky()
                .unwrap()
                .solve(&nalgebra::DVector::from_vec(rhs));
            let err = (nalgebra::DVector::from_vec(x) - &want).amax() / want.amax();
            assert!(err < 1e-10, "n = {n}: {err}");
        }
    }

    #[test]
    fn not_positive_definite_is_reported() {
        let n = 3;
        let nf = 15 * n;
        let mut s = structured(n, 3);
        for &i in &[20usize, 40] {
            s[(i, i)] = -1.0;
        }
        let buf: Vec<f64> = s.as_slice().to_vec();
        assert!(!ReducedCholesky::default().factor(&buf, nf));
    }
}
