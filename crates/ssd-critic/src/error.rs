//! The error type of `ssd-critic`.

use thiserror::Error;

/// Everything that can go wrong building or training a critic.
#[derive(Debug, Error)]
pub enum CriticError {
    /// Options that cannot work.
    #[error("invalid critic config: {0}")]
    InvalidConfig(String),
    /// A batch whose arrays do not fit the critic or each other.
    #[error("critic batch: {0}")]
    Shape(String),
    /// A loss that is NaN or infinite: training stops before the weights are touched.
    #[error("critic loss is {value} at step {step}; the update was not applied")]
    NonFinite {
        /// The loss.
        value: f32,
        /// The update that produced it (counted from 1).
        step: usize,
    },
}
