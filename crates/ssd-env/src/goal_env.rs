//! The goal-conditioned environment interface shared by Maze2D and Fetch.

use crate::error::EnvError;

/// Both environments take actions in `[-ACTION_BOUND, ACTION_BOUND]` per dimension (D4RL's and
/// gymnasium-robotics' action spaces; their data collectors clip to it).
pub const ACTION_BOUND: f64 = 1.0;

/// Sizes and limits of a goal-conditioned environment.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvSpec {
    /// Environment name, e.g. `maze2d-umaze`.
    pub name: String,
    /// Length of an observation.
    pub obs_dim: usize,
    /// Length of an action.
    pub action_dim: usize,
    /// Every action dimension lies in `[-action_bound, action_bound]`.
    pub action_bound: f64,
    /// Length of a goal (the image of the state-to-goal map psi).
    pub goal_dim: usize,
    /// Length of the simulator's qpos.
    pub nq: usize,
    /// Length of the simulator's qvel.
    pub nv: usize,
    /// Time limit of one evaluation episode.
    pub max_episode_steps: usize,
}

/// What one step returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    /// The observation after the step.
    pub observation: Vec<f64>,
    /// The environment's reward for the step.
    pub reward: f64,
    /// Whether the achieved goal is within the success threshold of the goal after the step.
    pub success: bool,
}

/// A goal-conditioned environment over a MuJoCo simulator.
///
/// All randomness comes from a generator seeded by [`GoalEnv::reset`]: the same seed and the same
/// actions give the same episode, bit for bit.
pub trait GoalEnv {
    /// Sizes and limits.
    fn spec(&self) -> &EnvSpec;

    /// Starts a new episode from a state (and, where the task says so, a goal) drawn with `seed`;
    /// returns the first observation.
    fn reset(&mut self, seed: u64) -> Vec<f64>;

    /// Applies `action` for one environment step.
    fn step(&mut self, action: &[f64]) -> Result<Transition, EnvError>;

    /// The current observation.
    fn observation(&self) -> Vec<f64>;

    /// The current goal.
    fn goal(&self) -> Vec<f64>;

    /// Replaces the goal.
    fn set_goal(&mut self, goal: &[f64]) -> Result<(), EnvError>;

    /// psi(s): the goal that the current state achieves.
    fn achieved_goal(&self) -> Vec<f64>;

    /// Whether the achieved goal is within the success threshold of the goal.
    fn is_success(&self) -> bool;

    /// The simulator's generalised positions.
    fn qpos(&self) -> Vec<f64>;

    /// The simulator's generalised velocities.
    fn qvel(&self) -> Vec<f64>;

    /// Sets the full simulator state, e.g. to replay recorded data.
    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError>;
}

/// Checks that `values` has length `expected` and is finite.
pub(crate) fn check_input(
    what: &'static str,
    values: &[f64],
    expected: usize,
) -> Result<(), EnvError> {
    if values.len() != expected {
        return Err(EnvError::Shape { what, expected, found: values.len() });
    }
    if values.iter().any(|v| !v.is_finite()) {
        return Err(EnvError::NonFinite { what, values: values.to_vec() });
    }
    Ok(())
}
