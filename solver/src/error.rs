//! Error type of the solver.

use crate::key::KeyId;

/// Errors of problem set-up and solving.
#[derive(Debug, thiserror::Error)]
pub enum SolverError {
    /// A factor refers to a key that has no value.
    #[error("factor {factor} refers to key {key}, which has no value")]
    MissingValue {
        /// Factor index in the graph.
        factor: usize,
        /// The key.
        key: KeyId,
    },
    /// A factor lists the same key twice.
    #[error("factor {factor} lists key {key} twice")]
    DuplicateKey {
        /// Factor index.
        factor: usize,
        /// The key.
        key: KeyId,
    },
    /// Sizes of a factor, its noise model or its Jacobians disagree.
    #[error("factor {factor}: {what}")]
    DimensionMismatch {
        /// Factor index.
        factor: usize,
        /// Description.
        what: String,
    },
    /// A matrix that must be positive definite is not.
    #[error("{what} is not positive definite")]
    NotPositiveDefinite {
        /// Which matrix.
        what: String,
    },
    /// The Schur complement solver needs the eliminated variables to be connected only to
    /// non-eliminated ones.
    #[error("Schur complement: eliminated variables {a} and {b} share a factor")]
    SchurStructure {
        /// First key.
        a: KeyId,
        /// Second key.
        b: KeyId,
    },
    /// A malformed input file (g2o, NIST StRD), with file name and 1-based line.
    #[error("{file}:{line}: {msg}")]
    Parse {
        /// File name.
        file: String,
        /// 1-based line number (0 when not tied to a line).
        line: usize,
        /// What is wrong.
        msg: String,
    },
    /// An I/O error reading a file.
    #[error("{file}: {source}")]
    Io {
        /// File name.
        file: String,
        /// The error.
        source: std::io::Error,
    },
    /// A residual or Jacobian is not finite.
    #[error("factor {factor} returned a non-finite residual or Jacobian")]
    NonFinite {
        /// Factor index.
        factor: usize,
    },
    /// Failure inside the linear algebra backend.
    #[error("linear solver: {0}")]
    Linear(String),
}

/// The text of the file at `path` and its display name (for error messages); a read error is
/// [`SolverError::Io`] naming the file.
pub(crate) fn read_text_file(path: &std::path::Path) -> Result<(String, String), SolverError> {
    let name = path.display().to_string();
    match std::fs::read_to_string(path) {
        Ok(text) => Ok((text, name)),
        Err(source) => Err(SolverError::Io { file: name, source }),
    }
}
