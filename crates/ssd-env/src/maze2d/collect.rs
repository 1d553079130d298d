//! D4RL's Maze2D dataset procedure (`scripts/generation/generate_maze2d_datasets.py`): one
//! continuous stream driven by the waypoint controller toward random navigation goals.

use rand_distr::{Distribution, Normal};

use super::controller::{ControllerConfig, WaypointController};
use super::env::{Maze2dEnv, MazeTask, within_goal};
use super::layout::MazeLayout;
use crate::error::EnvError;
use crate::goal_env::GoalEnv;
use crate::seed::rng_for;

/// Version of this generator, recorded in every file it writes. Bump it when the bytes a seed
/// produces change.
pub const GENERATOR_VERSION: &str = "ssd-env maze2d-collect 1";

/// Standard deviation of the action noise of D4RL's `--noisy` flag, which the released `-v1`
/// datasets used.
pub const D4RL_ACTION_NOISE: f64 = 0.5;

const CONTROLLER_STREAM: u64 = 2;
const NOISE_STREAM: u64 = 3;

/// What to generate.
#[derive(Debug, Clone, PartialEq)]
pub struct Maze2dCollectConfig {
    /// The maze.
    pub layout: MazeLayout,
    /// Number of recorded steps.
    pub n_samples: usize,
    /// Master seed: reset state, targets, waypoint jitter and action noise all derive from it.
    pub seed: u64,
    /// Standard deviation of Gaussian noise added to the controller's action before clipping;
    /// 0 disables it. Default [`D4RL_ACTION_NOISE`] (as the released `-v1` files).
    pub action_noise: f64,
    /// Steps after which a navigation goal times out (D4RL: the env's `max_episode_steps`).
    pub max_episode_steps: usize,
    /// The controller's settings.
    pub controller: ControllerConfig,
}

impl Maze2dCollectConfig {
    /// D4RL's settings for `layout`: the paper's dataset size, noisy actions, seed 0.
    pub fn d4rl(layout: MazeLayout) -> Self {
        Maze2dCollectConfig {
            layout,
            n_samples: layout.default_samples(),
            seed: 0,
            action_noise: D4RL_ACTION_NOISE,
            max_episode_steps: layout.max_episode_steps(),
            controller: ControllerConfig::default(),
        }
    }
}

/// The recorded stream, as flat row-major `f32` columns (the dtypes of the released files).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Maze2dStream {
    /// `[N, 4]` the observation the controller acted on. After a timeout the original script does
    /// not advance it, so the row after each timeout repeats the previous observation (the
    /// "stale observation" quirk) while `qpos`/`qvel` hold the true state.
    pub observations: Vec<f32>,
    /// `[N, 2]` the executed (noisy, clipped) action.
    pub actions: Vec<f32>,
    /// `[N]` sparse reward of `observations[t]` with respect to `goals[t]`.
    pub rewards: Vec<f32>,
    /// `[N]` true where the navigation goal was reached or timed out at this step.
    pub timeouts: Vec<bool>,
    /// `[N, 2]` the navigation target when the step was recorded.
    pub goals: Vec<f32>,
    /// `[N, 2]` simulator positions before the step.
    pub qpos: Vec<f32>,
    /// `[N, 2]` simulator velocities before the step.
    pub qvel: Vec<f32>,
}

impl Maze2dStream {
    /// Number of recorded steps.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether nothing was recorded.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    fn with_capacity(n: usize) -> Self {
        Maze2dStream {
            observations: Vec::with_capacity(4 * n),
            actions: Vec::with_capacity(2 * n),
            rewards: Vec::with_capacity(n),
            timeouts: Vec::with_capacity(n),
            goals: Vec::with_capacity(2 * n),
            qpos: Vec::with_capacity(2 * n),
            qvel: Vec::with_capacity(2 * n),
        }
    }
}

/// Runs D4RL's procedure. `progress` is called with the number of samples recorded so far, every
/// `progress_every` samples and at the end.
///
/// Per step: the controller's action for the recorded observation and the current target, plus
/// `N(0, noise^2)`, clipped to `[-1, 1]`; `done` when the controller reports the target reached
/// or `max_episode_steps` steps have passed since the last target; record; step the simulator.
/// On `done`, a new random target is drawn and the observation is *not* advanced (D4RL's quirk).
pub fn collect_maze2d(
    config: &Maze2dCollectConfig,
    progress_every: usize,
    mut progress: impl FnMut(usize),
) -> Result<Maze2dStream, EnvError> {
    let mut env = Maze2dEnv::new(config.layout, MazeTask::MultiGoal)?;
    let mut controller = WaypointController::new(config.layout.grid(), config.controller.clone());
    let mut controller_rng = rng_for(config.seed, CONTROLLER_STREAM);
    let mut noise_rng = rng_for(config.seed, NOISE_STREAM);
    let noise = (config.action_noise > 0.0)
        .then(|| Normal::new(0.0, config.action_noise).expect("positive finite std"));
    let every = progress_every.max(1);

    let mut out = Maze2dStream::with_capacity(config.n_samples);
    let first = env.reset(config.seed);
    let mut obs = [first[0], first[1], first[2], first[3]];
    let mut steps_since_goal = 0usize;
    for t in 0..config.n_samples {
        let target = env.target();
        let (mut action, mut done) =
            controller.action([obs[0], obs[1]], [obs[2], obs[3]], target, &mut controller_rng);
        if let Some(noise) = &noise {
            for a in &mut action {
                *a += noise.sample(&mut noise_rng);
            }
        }
        let action = [action[0].clamp(-1.0, 1.0), action[1].clamp(-1.0, 1.0)];
        if steps_since_goal >= config.max_episode_steps {
            done = true;
        }

        out.observations.extend(obs.iter().map(|&v| v as f32));
        out.actions.extend(action.iter().map(|&v| v as f32));
        let reward = within_goal([obs[0], obs[1]], target);
        out.rewards.push(if reward { 1.0 } else { 0.0 });
        out.timeouts.push(done);
        out.goals.extend(target.iter().map(|&v| v as f32));
        out.qpos.extend(env.xy().iter().map(|&v| v as f32));
        out.qvel.extend(env.velocity().iter().map(|&v| v as f32));

        env.step_xy(action);
        steps_since_goal += 1;
        if done {
            env.set_random_target();
            steps_since_goal = 0;
        } else {
            let (q, v) = (env.xy(), env.velocity());
            obs = [q[0], q[1], v[0], v[1]];
        }
        if (t + 1) % every == 0 {
            progress(t + 1);
        }
    }
    progress(config.n_samples);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small(seed: u64) -> Maze2dCollectConfig {
        Maze2dCollectConfig {
            n_samples: 3000,
            seed,
            ..Maze2dCollectConfig::d4rl(MazeLayout::Umaze)
        }
    }

    #[test]
    fn same_seed_same_stream_other_seed_other_stream() {
        let a = collect_maze2d(&small(1), 1000, |_| {}).unwrap();
        let b = collect_maze2d(&small(1), 1000, |_| {}).unwrap();
        let c = collect_maze2d(&small(2), 1000, |_| {}).unwrap();
        assert_eq!(a, b);
        assert_ne!(a.actions, c.actions);
        assert_eq!(a.len(), 3000);
        assert_eq!(a.observations.len(), 4 * 3000);
    }

    #[test]
    fn stale_observation_follows_each_timeout() {
        let s = collect_maze2d(&small(4), 1000, |_| {}).unwrap();
        let n_timeouts = s.timeouts.iter().filter(|&&d| d).count();
        assert!(n_timeouts >= 5, "only {n_timeouts} goals in 3000 steps");
        for t in 0..s.len() - 1 {
            let (row, next) =
                (&s.observations[4 * t..4 * t + 4], &s.observations[4 * t + 4..4 * t + 8]);
            let state_next =
                [s.qpos[2 * t + 2], s.qpos[2 * t + 3], s.qvel[2 * t + 2], s.qvel[2 * t + 3]];
            if s.timeouts[t] {
                assert_eq!(row, next, "row {} should repeat row {t}", t + 1);
            } else {
                assert_eq!(next, &state_next[..], "row {} should be the true state", t + 1);
            }
        }
    }

    #[test]
    fn progress_reaches_the_total() {
        let mut seen = Vec::new();
        collect_maze2d(&small(0), 1000, |n| seen.push(n)).unwrap();
        assert_eq!(seen, vec![1000, 2000, 3000, 3000]);
    }

    #[test]
    fn without_noise_goals_are_reached_before_the_time_limit() {
        let cfg = Maze2dCollectConfig { action_noise: 0.0, n_samples: 20_000, ..small(5) };
        let s = collect_maze2d(&cfg, 10_000, |_| {}).unwrap();
        let mut since = 0;
        let mut longest = 0;
        for &d in &s.timeouts {
            since += 1;
            if d {
                longest = longest.max(since);
                since = 0;
            }
        }
        assert!(longest < cfg.max_episode_steps, "a goal took {longest} steps");
    }
}
