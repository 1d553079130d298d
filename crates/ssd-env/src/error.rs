//! The error type of `ssd-env`.

use thiserror::Error;

/// Everything that can go wrong in an environment.
#[derive(Debug, Error)]
pub enum EnvError {
    /// An environment name that is not one of ours.
    #[error("unknown environment {name:?}; known environments: {known}")]
    UnknownEnv {
        /// The name asked for.
        name: String,
        /// The names we know, comma separated.
        known: String,
    },
    /// A maze layout string that cannot be parsed.
    #[error("bad maze layout: {0}")]
    BadLayout(String),
    /// The Fetch models (gymnasium-robotics' XML, meshes and texture) are not where we look.
    #[error(
        "the Fetch models were not found: {reason}; run `cargo xtask setup`, which installs them \
         into .tools/ (cargo's config points SSD_FETCH_ASSETS there), or set SSD_FETCH_ASSETS to \
         the `envs/assets/fetch` folder of an unpacked gymnasium-robotics 1.4.2 wheel"
    )]
    FetchAssets {
        /// What is missing.
        reason: String,
    },
    /// MuJoCo refused the model we built.
    #[error("MuJoCo could not load the {env} model: {message}")]
    Model {
        /// Which environment.
        env: String,
        /// MuJoCo's message.
        message: String,
    },
    /// [`crate::FetchEnv::reset_to`] given an object position for Reach (which has no object), or
    /// none for a task with an object.
    #[error(
        "{env}: reset_to was {} an object position, but the task {} an object",
        if *object_given { "given" } else { "not given" },
        if *has_object { "has" } else { "has no" }
    )]
    ResetMismatch {
        /// Which environment.
        env: String,
        /// Whether the task has an object.
        has_object: bool,
        /// Whether an object position was given.
        object_given: bool,
    },
    /// Collection settings that cannot be used.
    #[error("bad collection settings: {message}")]
    Config {
        /// What is wrong.
        message: String,
    },
    /// An operation made for one task was given an environment of another.
    #[error("{what} needs a {expected} environment, got {found}")]
    WrongTask {
        /// The operation.
        what: &'static str,
        /// The task it needs.
        expected: &'static str,
        /// The task it got.
        found: &'static str,
    },
    /// An input slice of the wrong length.
    #[error("{what} has length {found}, expected {expected}")]
    Shape {
        /// What the slice is (e.g. "action").
        what: &'static str,
        /// The expected length.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// A NaN or infinite value where a finite one is needed.
    #[error("{what} contains a non-finite value: {values:?}")]
    NonFinite {
        /// What the values are (e.g. "action").
        what: &'static str,
        /// The offending values.
        values: Vec<f64>,
    },
}
