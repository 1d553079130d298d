//! The error type of `ssd-train`.

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong composing environments, data and training.
#[derive(Debug, Error)]
pub enum TrainError {
    /// From an environment.
    #[error(transparent)]
    Env(#[from] ssd_env::EnvError),
    /// From a dataset.
    #[error(transparent)]
    Data(#[from] ssd_data::DataError),
    /// A configuration file that cannot be read or does not parse.
    #[error("{path}: {message}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong (with line and column where the parser knows them).
        message: String,
    },
}
