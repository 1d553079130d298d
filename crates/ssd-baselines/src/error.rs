//! The error type of `ssd-baselines`.

use thiserror::Error;

/// Everything that can go wrong training or evaluating a baseline.
#[derive(Debug, Error)]
pub enum BaselineError {
    /// From planning or evaluating (the evaluation loop, the environment).
    #[error(transparent)]
    Plan(#[from] ssd_plan::PlanError),
    /// From the burn backend.
    #[error(transparent)]
    Model(#[from] ssd_model::ModelError),
    /// Settings outside their range, or data a method cannot use.
    #[error("{0}")]
    Settings(String),
    /// A checkpoint file that could not be written or read.
    #[error("{}: {message}", path.display())]
    Checkpoint {
        /// The file or folder.
        path: std::path::PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A NaN or infinite loss.
    #[error("the {what} is {value} at update {step}")]
    NonFinite {
        /// Which loss.
        what: &'static str,
        /// Its value.
        value: f32,
        /// The update.
        step: usize,
    },
}
