//! The error type of `ssd-model`.

use thiserror::Error;

/// Everything that can go wrong building or running a model.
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
}
