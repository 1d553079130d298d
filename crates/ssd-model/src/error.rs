//! The error type of `ssd-model`.

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong building, running, saving or loading a model.
#[derive(Debug, Error)]
pub enum ModelError {
    /// A backend name we do not know.
    #[error("unknown backend {name:?}; known backends: {known}")]
    UnknownBackend {
        /// The name asked for.
        name: String,
        /// The names we know.
        known: String,
    },
    /// A backend this build does not include.
    #[error("the {backend} backend is not compiled in; rebuild with `--features {feature}`")]
    BackendNotCompiled {
        /// The backend asked for.
        backend: &'static str,
        /// The cargo feature that adds it.
        feature: &'static str,
    },
    /// Model or diffusion options that cannot work.
    #[error("invalid model config: {0}")]
    InvalidConfig(String),
    /// Tensors of the wrong shape for the model.
    #[error("shape mismatch: {0}")]
    Shape(String),
    /// A checkpoint that cannot be written or read, or does not fit the model.
    #[error("checkpoint {}: {message}", path.display())]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}
