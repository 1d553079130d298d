//! The Maze2D point-mass environment (D4RL `MazeEnv`) on MuJoCo.

use std::sync::Arc;

use mujoco_rs::prelude::*;
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

use super::layout::{CellIdx, MazeGrid, MazeLayout};
use crate::error::EnvError;
use crate::goal_env::{EnvSpec, GoalEnv, Transition, check_input};
use crate::seed::{EnvRng, rng_for};

/// Distance to the target within which the sparse reward is 1 (and the episode counts a success).
pub const GOAL_RADIUS: f64 = 0.5;

/// Length of a Maze2D observation: the particle's position and velocity `(x, y, vx, vy)`.
pub const OBS_DIM: usize = 4;

/// Length of a Maze2D action: the force on the particle `(fx, fy)`, each in
/// `[-ACTION_BOUND, ACTION_BOUND]` ([`crate::ACTION_BOUND`]).
pub const ACTION_DIM: usize = 2;
/// D4RL clips each velocity component to this magnitude before every step.
pub const MAX_VELOCITY: f64 = 5.0;
/// Uniform jitter (half-width) added to a cell index by `reset` and `set_target`.
pub const CELL_JITTER: f64 = 0.1;
/// Standard deviation of the initial velocity.
pub const INIT_VEL_STD: f64 = 0.1;

/// Which target the environment keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MazeTask {
    /// The single-task "Maze2D" protocol: the target is the `G` cell, exactly.
    #[default]
    SingleGoal,
    /// The "Multi2D" protocol: after every reset the target is drawn at random
    /// (a free cell plus uniform jitter), as D4RL's `set_target()` does.
    MultiGoal,
}

/// The random stream of an environment's own draws (reset states and random targets).
const ENV_STREAM: u64 = 1;

/// A D4RL Maze2D environment: a point mass with two slide joints and two motors, in a maze of
/// box walls; observation `qpos ++ qvel` (4 numbers), action in `[-1, 1]^2`, goal = target xy.
///
/// ```
/// use ssd_env::{GoalEnv, Maze2dEnv, MazeLayout, MazeTask};
///
/// let mut env = Maze2dEnv::new(MazeLayout::Umaze, MazeTask::SingleGoal)?;
/// let obs = env.reset(0);
/// assert_eq!(obs.len(), 4);
/// assert_eq!(env.goal(), vec![1.0, 1.0]); // the G cell of U_MAZE
/// let step = env.step(&[1.0, 0.0])?;
/// assert!(step.observation[2] > obs[2]); // pushed along +x
/// # Ok::<(), ssd_env::EnvError>(())
/// ```
pub struct Maze2dEnv {
    layout: MazeLayout,
    grid: MazeGrid,
    free_cells: Vec<CellIdx>,
    task: MazeTask,
    spec: EnvSpec,
    data: MjData<Arc<MjModel>>,
    target: [f64; 2],
    rng: EnvRng,
}

impl Maze2dEnv {
    /// Builds the MuJoCo model of `layout`; the state is MuJoCo's default (qpos = qvel = 0) and
    /// the target the `G` cell until [`GoalEnv::reset`] is called.
    pub fn new(layout: MazeLayout, task: MazeTask) -> Result<Self, EnvError> {
        let grid = layout.grid();
        let model = MjModel::from_xml_string(&grid.mjcf()).map_err(|e| EnvError::Model {
            env: layout.name().to_string(),
            message: e.to_string(),
        })?;
        let model = Arc::new(model);
        let data = MjData::new(model);
        let goal = grid.goal_cell().expect("built-in layouts have a goal cell");
        let spec = EnvSpec {
            name: layout.name().to_string(),
            obs_dim: OBS_DIM,
            action_dim: ACTION_DIM,
            action_bound: crate::ACTION_BOUND,
            goal_dim: 2,
            nq: 2,
            nv: 2,
            max_episode_steps: layout.max_episode_steps(),
        };
        Ok(Maze2dEnv {
            layout,
            free_cells: grid.free_cells(),
            grid,
            task,
            spec,
            data,
            target: [goal.0 as f64, goal.1 as f64],
            rng: rng_for(0, ENV_STREAM),
        })
    }

    /// The layout.
    pub fn layout(&self) -> MazeLayout {
        self.layout
    }

    /// The parsed grid.
    pub fn grid(&self) -> &MazeGrid {
        &self.grid
    }

    /// The task protocol.
    pub fn task(&self) -> MazeTask {
        self.task
    }

    /// The particle position (qpos).
    pub fn xy(&self) -> [f64; 2] {
        let q = self.data.qpos();
        [q[0], q[1]]
    }

    /// The particle velocity (qvel).
    pub fn velocity(&self) -> [f64; 2] {
        let v = self.data.qvel();
        [v[0], v[1]]
    }

    /// The target position.
    pub fn target(&self) -> [f64; 2] {
        self.target
    }

    /// Sets the target to `xy`.
    pub fn set_target_xy(&mut self, xy: [f64; 2]) {
        self.target = xy;
    }

    /// D4RL's `set_target()`: a uniformly chosen free cell plus `U(-0.1, 0.1)^2`, drawn from the
    /// environment's generator. Returns the new target.
    pub fn set_random_target(&mut self) -> [f64; 2] {
        self.target = self.random_cell_point();
        self.target
    }

    /// Sets the simulator to `qpos`, `qvel` (clears MuJoCo's warm start and time first).
    pub fn set_state_xy(&mut self, qpos: [f64; 2], qvel: [f64; 2]) {
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(&qpos);
        self.data.qvel_mut().copy_from_slice(&qvel);
    }

    /// D4RL's step: clip the action to `[-1, 1]`, clip the velocity to `[-5, 5]`, one MuJoCo step
    /// of 0.01 s. Returns the sparse reward of the new state. Non-finite actions are the caller's
    /// responsibility here; [`GoalEnv::step`] checks them.
    pub fn step_xy(&mut self, action: [f64; 2]) -> f64 {
        for v in self.data.qvel_mut() {
            *v = v.clamp(-MAX_VELOCITY, MAX_VELOCITY);
        }
        let ctrl = self.data.ctrl_mut();
        ctrl[0] = action[0].clamp(-1.0, 1.0);
        ctrl[1] = action[1].clamp(-1.0, 1.0);
        self.data.step();
        self.reward()
    }

    /// One bare MuJoCo step with the current controls: no clipping, no reward. The physics bound
    /// that benchmarks compare [`Maze2dEnv::step_xy`] and the collectors with.
    pub fn physics_step(&mut self) {
        self.data.step();
    }

    /// The sparse reward of the current state: 1 within [`GOAL_RADIUS`] of the target, else 0.
    pub fn reward(&self) -> f64 {
        if within_goal(self.xy(), self.target) { 1.0 } else { 0.0 }
    }

    fn random_cell_point(&mut self) -> [f64; 2] {
        let (i, j) = self.free_cells[self.rng.random_range(0..self.free_cells.len())];
        [
            i as f64 + self.rng.random_range(-CELL_JITTER..CELL_JITTER),
            j as f64 + self.rng.random_range(-CELL_JITTER..CELL_JITTER),
        ]
    }
}

/// Whether `xy` is within [`GOAL_RADIUS`] of `target` (D4RL's sparse-reward test).
pub fn within_goal(xy: [f64; 2], target: [f64; 2]) -> bool {
    let (dx, dy) = (xy[0] - target[0], xy[1] - target[1]);
    (dx * dx + dy * dy).sqrt() <= GOAL_RADIUS
}

impl GoalEnv for Maze2dEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// D4RL's reset: a uniformly chosen free cell (goal cell included) plus `U(-0.1, 0.1)^2`,
    /// velocity `N(0, 0.1^2)`; a random target for [`MazeTask::MultiGoal`], the `G` cell for
    /// [`MazeTask::SingleGoal`].
    fn reset(&mut self, seed: u64) -> Vec<f64> {
        self.rng = rng_for(seed, ENV_STREAM);
        let qpos = self.random_cell_point();
        let mut qvel = [0.0; 2];
        for v in &mut qvel {
            let z: f64 = StandardNormal.sample(&mut self.rng);
            *v = INIT_VEL_STD * z;
        }
        self.set_state_xy(qpos, qvel);
        match self.task {
            MazeTask::SingleGoal => {
                let (i, j) = self.grid.goal_cell().expect("built-in layouts have a goal cell");
                self.target = [i as f64, j as f64];
            }
            MazeTask::MultiGoal => {
                self.set_random_target();
            }
        }
        self.observation()
    }

    fn step(&mut self, action: &[f64]) -> Result<Transition, EnvError> {
        check_input("action", action, 2)?;
        let reward = self.step_xy([action[0], action[1]]);
        Ok(Transition { observation: self.observation(), reward, success: reward > 0.0 })
    }

    fn observation(&self) -> Vec<f64> {
        let (q, v) = (self.xy(), self.velocity());
        vec![q[0], q[1], v[0], v[1]]
    }

    fn goal(&self) -> Vec<f64> {
        self.target.to_vec()
    }

    fn set_goal(&mut self, goal: &[f64]) -> Result<(), EnvError> {
        check_input("goal", goal, 2)?;
        self.target = [goal[0], goal[1]];
        Ok(())
    }

    fn achieved_goal(&self) -> Vec<f64> {
        self.xy().to_vec()
    }

    fn is_success(&self) -> bool {
        within_goal(self.xy(), self.target)
    }

    fn qpos(&self) -> Vec<f64> {
        self.xy().to_vec()
    }

    fn qvel(&self) -> Vec<f64> {
        self.velocity().to_vec()
    }

    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError> {
        check_input("qpos", qpos, 2)?;
        check_input("qvel", qvel, 2)?;
        self.set_state_xy([qpos[0], qpos[1]], [qvel[0], qvel[1]]);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn model_matches_d4rl_options() {
        let env = Maze2dEnv::new(MazeLayout::Umaze, MazeTask::SingleGoal).unwrap();
        let model = env.data.model();
        let opt = model.opt();
        assert_eq!(opt.timestep, 0.01);
        assert_eq!(opt.iterations, 20);
        assert_eq!(opt.gravity, [0.0, 0.0, 0.0]);
        assert_eq!(model.ffi().nq, 2);
        assert_eq!(model.ffi().nu, 2);
        // Particle mass from its sphere: 4/3 pi 0.1^3 * 1000 = 4.18879 kg.
        let mass = model.body_mass()[1];
        assert!((mass - 4.18879).abs() < 1e-4, "mass {mass}");
    }

    #[test]
    fn reset_is_deterministic_and_inside_a_free_cell() {
        let mut env = Maze2dEnv::new(MazeLayout::Medium, MazeTask::MultiGoal).unwrap();
        let a = env.reset(7);
        let ta = env.target();
        let b = env.reset(7);
        assert_eq!(a, b);
        assert_eq!(ta, env.target());
        let c = env.reset(8);
        assert_ne!(a, c);
        for seed in 0..200 {
            let obs = env.reset(seed);
            let (i, j) = (obs[0].round() as i64, obs[1].round() as i64);
            assert!(env.grid().is_free(i, j), "reset into a wall at {obs:?}");
            assert!((obs[0] - i as f64).abs() <= CELL_JITTER);
            let t = env.target();
            assert!(env.grid().is_free(t[0].round() as i64, t[1].round() as i64));
        }
    }

    #[test]
    fn step_clips_action_and_velocity() {
        let mut env = Maze2dEnv::new(MazeLayout::Large, MazeTask::SingleGoal).unwrap();
        // Cell (3, 1) has free cells (3, 2..6) to its right: room to accelerate along y.
        env.set_state_xy([3.0, 1.0], [0.0, 9.0]);
        env.step_xy([0.0, 100.0]);
        let v = env.velocity()[1];
        // Clipped to 5 before the step, then at most one step of full force (gear 100 / 4.19 kg
        // * 0.01 s = 0.24) minus damping.
        assert!(v <= MAX_VELOCITY + 0.25 && v > MAX_VELOCITY, "v = {v}");
    }

    #[test]
    fn goal_env_rejects_bad_actions() {
        let mut env = Maze2dEnv::new(MazeLayout::Umaze, MazeTask::SingleGoal).unwrap();
        env.reset(0);
        assert!(matches!(env.step(&[0.0]), Err(EnvError::Shape { .. })));
        assert!(matches!(env.step(&[f64::NAN, 0.0]), Err(EnvError::NonFinite { .. })));
    }
}
