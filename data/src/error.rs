//! Error types of ftq-data.

use crate::cdr::CdrError;
use std::path::PathBuf;
use thiserror::Error;

/// Errors of the MCAP writer and reader.
#[derive(Debug, Error)]
pub enum LogError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("mcap: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("{0}")]
    Cdr(#[from] CdrError),
    #[error("message at t = {t_ns} ns: MCAP log times must not be negative")]
    NegativeTime { t_ns: i64 },
    #[error("not an MCAP file (bad magic bytes {0:02x?})")]
    NotMcap(Vec<u8>),
    #[error("log already finished")]
    Finished,
    #[error("{what} is not finite")]
    NonFinite { what: &'static str },
}

/// Errors of the dataset and trajectory-file readers.
#[derive(Debug, Error)]
pub enum DatasetError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {msg}")]
    Parse {
        path: PathBuf,
        line: usize,
        msg: String,
    },
    #[error("{path}: {msg}")]
    Invalid { path: PathBuf, msg: String },
    #[error("{path}: image: {msg}")]
    Image { path: PathBuf, msg: String },
    #[error("{0}")]
    Log(#[from] LogError),
}

pub(crate) fn io_err(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> DatasetError + '_ {
    move |source| DatasetError::Io {
        path: path.to_path_buf(),
        source,
    }
}
