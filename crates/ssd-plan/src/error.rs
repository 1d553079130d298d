//! The error type of `ssd-plan`.

use thiserror::Error;

/// Everything that can go wrong planning and evaluating.
#[derive(Debug, Error)]
pub enum PlanError {
    /// From an environment.
    #[error(transparent)]
    Env(#[from] ssd_env::EnvError),
    /// From the diffusion model.
    #[error(transparent)]
    Model(#[from] ssd_model::ModelError),
    /// From the critic.
    #[error(transparent)]
    Critic(#[from] ssd_critic::CriticError),
    /// Several plan candidates and no critic to choose among them.
    #[error("{candidates} plan candidates need a critic to choose among them")]
    NeedsCritic {
        /// Plans per replanning asked for.
        candidates: usize,
    },
    /// A model whose sizes do not fit the environment it is to plan in.
    #[error("the model's sizes ({model}) do not fit {env} ({expected})")]
    Sizes {
        /// The environment.
        env: String,
        /// The model's observation, action and goal sizes.
        model: String,
        /// The environment's.
        expected: String,
    },
    /// Settings with which the inverse dynamics model cannot be fitted.
    #[error(
        "eval.inverse_dynamics: cannot fit an inverse dynamics model: {transitions} transitions, \
         {steps} steps, batch {batch_size}"
    )]
    InverseDynamicsSettings {
        /// Consecutive-state pairs in the data.
        transitions: usize,
        /// Adam steps.
        steps: usize,
        /// Transitions per step.
        batch_size: usize,
    },
    /// A NaN or infinite loss while fitting.
    #[error("the {what} is {value}")]
    NonFinite {
        /// Which loss.
        what: &'static str,
        /// Its value.
        value: f32,
    },
    /// Sampled plans that could not be read back from the device.
    #[error("reading sampled plans: {0}")]
    Tensor(String),
}
