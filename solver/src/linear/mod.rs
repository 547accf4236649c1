//! Linear solvers for the (damped) normal equations `(H + diag(shift)) x = rhs`.
//!
//! All solvers share the [`LinearSolver`] trait and read `H` in the block-sparse layout of
//! [`structure::BlockStructure`] (upper triangle, CSC):
//!
//! - [`dense::DenseCholesky`]: dense `LL^T` (nalgebra); for small problems and as a reference;
//! - [`sparse::SparseCholesky`]: faer's sparse `LL^T` with an AMD fill-reducing ordering; the
//!   symbolic analysis (ordering, elimination tree, supernodes) is done once in
//!   [`LinearSolver::analyze`] and reused by every numeric factorization;
//! - [`schur::SchurComplement`]: eliminates a chosen class of variables (landmarks, the last
//!   blocks of the ordering, which must not share factors with each other) block by block,
//!   solves the reduced system with the sparse Cholesky, and back-substitutes.

pub mod dense;
pub mod schur;
pub mod sparse;
pub mod structure;

use crate::error::SolverError;
pub use structure::BlockStructure;

/// Which linear solver the optimizer uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LinearSolverKind {
    /// Dense Cholesky.
    Dense,
    /// Sparse Cholesky with AMD ordering (default).
    SparseCholesky,
    /// Schur complement eliminating every variable whose key symbol is `eliminate` first.
    Schur {
        /// Key symbol of the eliminated class (e.g. `'l'` for landmarks).
        eliminate: char,
    },
}

/// A solver of `(H + diag(shift)) x = rhs` for a fixed structure.
pub trait LinearSolver: Send {
    /// Symbolic analysis, once per structure.
    fn analyze(&mut self, s: &BlockStructure) -> Result<(), SolverError>;
    /// Numeric factorization and solve. `h` holds the values of the upper triangle in the
    /// layout of `s`; `shift` (length `s.n`) is added to the diagonal when given.
    fn solve(
        &mut self,
        s: &BlockStructure,
        h: &[f64],
        shift: Option<&[f64]>,
        rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), SolverError>;
}

/// Build the solver of a kind; `num_eliminated` is the number of trailing blocks eliminated by
/// the Schur complement (ignored by the other kinds).
pub fn make_solver(kind: LinearSolverKind, num_eliminated: usize) -> Box<dyn LinearSolver> {
    match kind {
        LinearSolverKind::Dense => Box::new(dense::DenseCholesky),
        LinearSolverKind::SparseCholesky => Box::new(sparse::SparseCholesky::default()),
        LinearSolverKind::Schur { .. } => Box::new(schur::SchurComplement::new(num_eliminated)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    /// Every solver kind (landmarks `'l'` eliminated by the Schur complement).
    const ALL_KINDS: [LinearSolverKind; 3] = [
        LinearSolverKind::Dense,
        LinearSolverKind::SparseCholesky,
        LinearSolverKind::Schur { eliminate: 'l' },
    ];

    /// A random SPD block system with cameras (6-dim) and landmarks (3-dim) where landmarks
    /// only connect to cameras, solved by all three solvers.
    #[test]
    fn all_solvers_agree() {
        let mut rng = ftq_core::rng::Rng::new(7);
        let dims = vec![6, 6, 6, 3, 3, 3, 3];
        let pairs = [
            (0, 1),
            (1, 2),
            (0, 3),
            (1, 3),
            (1, 4),
            (2, 4),
            (0, 5),
            (2, 6),
            (1, 6),
        ];
        let s = BlockStructure::new(dims.clone(), pairs);
        // H = A^T A + I restricted to the pattern: build from random "factors".
        let mut h = vec![0.0; s.nnz()];
        let mut push = |a: usize, b: usize, rng: &mut ftq_core::rng::Rng| {
            let ja = DMatrix::from_fn(4, dims[a], |_, _| rng.normal());
            let jb = DMatrix::from_fn(4, dims[b], |_, _| rng.normal());
            let blocks = [(a, &ja), (b, &jb)];
            for (x, jx) in blocks {
                for (y, jy) in blocks {
                    if x <= y {
                        let m = jx.transpose() * jy;
                        let sl = s.slot(x, y).unwrap();
                        s.add_block(&mut h, sl, |r, k| m[(r, k)]);
                    }
                }
            }
        };
        for &(a, b) in &pairs {
            push(a, b, &mut rng);
            push(a, b, &mut rng);
        }
        let rhs: Vec<f64> = (0..s.n).map(|_| rng.normal()).collect();
        let shift: Vec<f64> = (0..s.n).map(|i| 0.1 + 0.01 * i as f64).collect();
        let dense = s.to_dense(&h) + DMatrix::from_diagonal(&DVector::from_column_slice(&shift));
        let reference = dense
            .clone()
            .lu()
            .solve(&DVector::from_column_slice(&rhs))
            .unwrap();
        for kind in ALL_KINDS {
            let mut solver = make_solver(kind, 4);
            solver.analyze(&s).unwrap();
            for _ in 0..2 {
                let mut x = vec![0.0; s.n];
                solver.solve(&s, &h, Some(&shift), &rhs, &mut x).unwrap();
                let err = (DVector::from_column_slice(&x) - &reference).amax();
                assert!(err < 1e-9, "{kind:?}: {err}");
            }
        }
        // Not positive definite: an error, not a panic.
        let neg: Vec<f64> = shift.iter().map(|_| -1e3).collect();
        for kind in ALL_KINDS {
            let mut solver = make_solver(kind, 4);
            solver.analyze(&s).unwrap();
            let mut x = vec![0.0; s.n];
            assert!(
                solver.solve(&s, &h, Some(&neg), &rhs, &mut x).is_err(),
                "{kind:?}"
            );
        }
    }
}
