//! SSD's goal-conditioned critic `Q_phi(s, a, g)` with multi-step goal chaining (paper
//! Section 3.2, equation 5, Algorithm 1), on any burn backend.
//!
//! - [`TwinQ`]: two MLP heads over `[s | a | g]` (256 × 3 with Mish by default);
//! - [`Critic`]: Adam on the TD loss, target heads by Polyak averaging ([`soft_update`]), and
//!   [`Critic::value`], the conditioning value `min(Q1, Q2)(s_t, a_t, g')` of the diffusion model;
//! - [`target_value`]: the regression target: `gamma^(k-1)` for a goal `k` steps ahead in the
//!   window, otherwise `gamma * Q'(s_{t+1}, a', g')` (goal chaining), or by option the naive
//!   max over later steps that the paper rejects, or 0 (no chaining) for comparison;
//! - [`CriticConfig`]: the paper's values (gamma 0.98, lr 2e-4, tau 0.005 every 10 steps) and the
//!   authors' variants (dataset next actions, the conservative penalty) as named options.
//!
//! The critic knows nothing of MuJoCo, HDF5 or the diffusion model: batches arrive as host rows
//! ([`CriticBatch`]), with the next action `a'` already chosen by the caller.
//!
//! # Example
//!
//! Goal chaining in two steps: `s = 0` reaches `g = 1` in one step, and a goal outside the window
//! bootstraps from the next state.
//!
//! ```
//! use burn::tensor::Device;
//! use rand::SeedableRng;
//! use ssd_critic::{Critic, CriticBatch, CriticConfig, CriticDims, RelabelledGoal};
//!
//! let dims = CriticDims { state_dim: 1, action_dim: 1, goal_dim: 1 };
//! let config = CriticConfig { hidden: vec![32, 32], ..CriticConfig::default() };
//! let mut critic = Critic::new(config, dims, 0, &Device::flex())?;
//! let batch = CriticBatch {
//!     states: vec![0.0, 0.0],
//!     actions: vec![1.0, 1.0],
//!     goals: vec![1.0, 5.0],
//!     relabelled: vec![RelabelledGoal::InWindow { k: 1 }, RelabelledGoal::Outside],
//!     next_states: vec![1.0, 1.0],
//!     next_actions: vec![1.0, 1.0],
//!     ..CriticBatch::default()
//! };
//! let targets = critic.targets(&batch)?;
//! assert_eq!(targets[0], 1.0); // reached at the next state: gamma^0
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let metrics = critic.update(&batch, &mut rng)?;
//! assert!(metrics.td_loss.is_finite() && metrics.in_window == 0.5);
//! let v = critic.value(&[0.0], &[1.0], &[1.0])?; // the diffusion model's condition
//! assert_eq!(v.len(), 1);
//! # Ok::<(), ssd_critic::CriticError>(())
//! ```
#![deny(missing_docs)]

mod config;
mod critic;
mod error;
mod network;
mod target;

pub use config::{
    ConservativeConfig, CriticConfig, NextActionSource, TargetHeads, TargetKind, adam,
    check_adam_epsilon,
};
pub use critic::{
    Critic, CriticBatch, CriticDims, CriticMetrics, InputScaling, ValueGradient, soft_update,
};
pub use error::CriticError;
pub use network::{Mlp, QNetwork, TwinQ};
pub use target::{Bootstrap, RelabelledGoal, target_value};

/// The discount of the paper's implementation details (the authors' code uses 0.99).
pub const PAPER_GAMMA: f64 = 0.98;
