//! SSD's planner and its evaluations (paper Sections 4.1 and 4.2).
//!
//! - [`Planner`]: sub-trajectories sampled by the diffusion model from the current state (its
//!   first token inpainted) toward a goal at a target value `v`, in one batched call for many
//!   episodes; with several candidates per episode, the one whose last step the critic values
//!   most (ours; the paper samples one);
//! - [`PlanSource`]: where the one evaluation loop's plans come from (the [`Planner`]; a
//!   baseline's policy the same way, a [`Plan`] of one action);
//! - [`Follower`]: how a Maze2D plan's waypoints become actions: the authors' PD law
//!   ([`waypoint_action`]) or the paper's inverse dynamics model ([`InverseDynamics`]);
//! - [`evaluate_maze2d`]: the batched Maze2D protocols (single-task and Multi2D), D4RL's
//!   normalised score; [`sample_first_plans`] for drawing;
//! - [`fetch::evaluate_fetch`]: the batched Fetch protocol (a plan every step, its first action
//!   executed), success, discounted return and final distance;
//! - [`expert_agreement`]: a diagnostic: the scripted expert drives Fetch episodes and each
//!   step's first planned movement is compared with the expert's.
//!
//! The planner knows nothing of run folders, config files or HDF5: it borrows networks and
//! normalisers that the caller made or loaded, and evaluations return plain reports.
//!
//! # Example
//!
//! An untrained tiny planner on maze2d-umaze for two episodes, its waypoints followed by the
//! authors' PD law:
//!
//! ```
//! use ssd_data::{Normalizer, Normalizers};
//! use ssd_env::{MazeLayout, MazeTask};
//! use ssd_model::{BackendKind, Diffusion, DiffusionConfig, TrajectoryShape, UnetPreset};
//! use ssd_plan::{EvalConfig, Follower, Planner, evaluate_maze2d};
//!
//! let shape = TrajectoryShape { obs_dim: 4, action_dim: 2, goal_dim: 2, horizon: 8 };
//! let device = BackendKind::Flex.device()?;
//! let model = UnetPreset::Tiny.config().init(&shape, &device)?;
//! let diffusion = Diffusion::new(DiffusionConfig { n_timesteps: 3, ..Default::default() }, shape)?;
//! let box_of = |lo: f32, hi: f32, d: usize| Normalizer::MinMax { min: vec![lo; d], max: vec![hi; d] };
//! let normalizers = Normalizers { obs: box_of(0.0, 4.0, 4), act: box_of(-1.0, 1.0, 2), goal: box_of(0.0, 4.0, 2) };
//! let planner = Planner::new(&model, &diffusion, &normalizers);
//! let config = EvalConfig { episodes: 2, target_v: 0.2, replan_every: 4, task: MazeTask::MultiGoal, seed: 0 };
//! let report = evaluate_maze2d(&planner, MazeLayout::Umaze, config, &Follower::Waypoint)?;
//! assert_eq!(report.scores.len(), 2);
//! assert!(report.plans >= 2 && report.protocol == "multi-task");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod agreement;
mod error;
pub mod fetch;
mod follower;
mod inverse;
mod lockstep;
mod maze;
mod planner;

pub use agreement::{AgreementReport, expert_agreement};
pub use error::PlanError;
pub use fetch::{FetchEvalConfig, FetchEvalReport, evaluate_fetch, evaluate_fetch_with};
pub use follower::{Follower, goal_hold_action, waypoint_action};
pub use inverse::{InverseDynamics, InverseDynamicsConfig};
pub use lockstep::{Plan, PlanSource};
pub use maze::{
    EvalConfig, EvalReport, SampledPlan, evaluate_maze2d, evaluate_maze2d_with, protocol_name,
    sample_first_plans,
};
pub use planner::{Planner, sample_plans};

/// The seed of episode `i` of an evaluation seeded by `seed`: its start, goal and simulator
/// noise (every evaluation and every figure of the same seed sees the same episodes).
pub fn episode_seed(seed: u64, i: usize) -> u64 {
    seed.wrapping_mul(1_000_003).wrapping_add(i as u64)
}

/// Mean and standard error of the mean (`s / sqrt(n)`, `s` with `n - 1`).
pub fn mean_and_stderr(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, (var / n).sqrt())
}
