//! The error type of `ssd-data`: every variant names the file, and the key where there is one.

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong reading, checking or writing a dataset.
#[derive(Debug, Error)]
pub enum DataError {
    /// The file does not exist.
    #[error("{path}: no such file")]
    NotFound {
        /// The file.
        path: PathBuf,
    },
    /// The file exists but is not an HDF5 file (no HDF5 signature).
    #[error("{path}: not an HDF5 file (no HDF5 signature at the start)")]
    NotHdf5 {
        /// The file.
        path: PathBuf,
    },
    /// HDF5 could not open the file although it has an HDF5 signature (truncated or damaged).
    #[error("{path}: the HDF5 file is damaged or truncated: {message}")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// HDF5's message.
        message: String,
    },
    /// Another process holds the file open under HDF5's file lock (a writer, or a reader while
    /// this one writes).
    #[error(
        "{path}: the file is locked by another process that has it open (HDF5 file locking): \
         wait for it or close it; on a filesystem without locks, set \
         HDF5_USE_FILE_LOCKING=FALSE ({message})"
    )]
    Locked {
        /// The file.
        path: PathBuf,
        /// HDF5's message.
        message: String,
    },
    /// A key the layout requires is absent.
    #[error("{path}: missing key '{key}'")]
    MissingKey {
        /// The file.
        path: PathBuf,
        /// The absent key, e.g. `infos/qpos`.
        key: String,
    },
    /// A dataset of the wrong shape.
    #[error("{path}: key '{key}' has shape {found:?}, expected {expected}")]
    Shape {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
        /// What was expected, e.g. `[N, 4] with N = 1000`.
        expected: String,
        /// The shape found.
        found: Vec<usize>,
    },
    /// A dataset of the wrong element type.
    #[error("{path}: key '{key}' has dtype {found}, expected {expected}")]
    Dtype {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
        /// The kind of type expected.
        expected: &'static str,
        /// The type found.
        found: String,
    },
    /// A NaN or infinite value.
    #[error("{path}: key '{key}' holds a non-finite value at row {row}")]
    NonFinite {
        /// The file.
        path: PathBuf,
        /// The key.
        key: String,
        /// The first offending row.
        row: usize,
    },
    /// A dataset with no rows.
    #[error("{path}: the dataset has no rows")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// HDF5 failed reading or writing a key (e.g. a chunk of a truncated file).
    #[error("{path}: HDF5 failed on key '{key}': {message}")]
    Hdf5 {
        /// The file.
        path: PathBuf,
        /// The key ("/" for the file itself).
        key: String,
        /// HDF5's message.
        message: String,
    },
    /// An operating-system error on the file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = DataError> = std::result::Result<T, E>;
