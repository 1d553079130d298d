//! Planning and batched evaluation on Fetch (paper Section 4.2 and its appendix).
//!
//! Every episode steps in lockstep with the others. An episode that needs a plan (by default
//! every step, the paper's) gets one from a single batched sampling call for all such episodes:
//! `h + 1` tokens with the current state inpainted (its first `obs_dim` dims, the ones the model
//! was trained on), conditioned on the goal and the target value `v`. The episode executes the
//! plan's actions from the first; once `||ag - g|| <= 0.05` it outputs `[0, 0, 0, -1]` (holds
//! still) and plans no more while it stays there.
//!
//! Metrics as the paper defines them: success at the last step, the discounted return
//! `sum_t 0.98^t (r_t + 1)` with the sparse reward `r_t` in {-1, 0} of step `t`, and the final
//! distance `||ag - g||` of the last state.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use ssd_env::fetch::{MAX_EPISODE_STEPS, goal_distance};
use ssd_env::{FetchEnv, FetchTask, GoalEnv};

use crate::error::PlanError;
use crate::lockstep::{self, Item, Plan, PlanSource, Protocol};
use crate::planner::Planner;
use crate::{episode_seed, mean_and_stderr};

/// Discount of the paper's Fetch return.
pub const FETCH_RETURN_DISCOUNT: f64 = 0.98;

/// What an episode does once its goal is reached: nothing, with the gripper closing.
pub const HOLD_ACTION: [f64; 4] = [0.0, 0.0, 0.0, -1.0];

/// How to plan and how many episodes to run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FetchEvalConfig {
    /// Episodes (all in one lockstep batch).
    pub episodes: usize,
    /// The target value `v` of the plans (paper: Reach 1.0, PickAndPlace 0.2, Push 0.025,
    /// Slide 0.05).
    pub target_v: f32,
    /// Actions of a plan executed before replanning (the paper: 1).
    pub replan_every: usize,
    /// Seed of the episodes' starts and goals and of the sampling noise.
    pub seed: u64,
}

/// The outcome of a Fetch evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct FetchEvalReport {
    /// The task, e.g. `fetch-push`.
    pub env: String,
    /// Episodes.
    pub episodes: usize,
    /// The target value of the plans.
    pub target_v: f32,
    /// Actions of a plan executed before replanning.
    pub replan_every: usize,
    /// Plans sampled per replanning, the critic choosing among them (1: the paper's protocol).
    pub candidates: usize,
    /// The evaluation seed.
    pub seed: u64,
    /// Share of episodes whose achieved goal is within 0.05 of the goal at the last step.
    pub success: f64,
    /// Its standard error.
    pub success_stderr: f64,
    /// Mean discounted return `sum_t 0.98^t (r_t + 1)`.
    pub discounted_return: f64,
    /// Its standard error.
    pub return_stderr: f64,
    /// Mean final distance `||ag - g||`.
    pub final_distance: f64,
    /// Its standard error.
    pub distance_stderr: f64,
    /// Discounted return of each episode.
    pub returns: Vec<f64>,
    /// Final distance of each episode.
    pub final_distances: Vec<f64>,
    /// Plans sampled (rows over all batched calls).
    pub plans: usize,
    /// Wall-clock seconds.
    pub seconds: f64,
}

impl FetchEvalReport {
    /// One line for people.
    pub fn summary(&self) -> String {
        let chosen = if self.candidates > 1 {
            format!(", the critic's best of {}", self.candidates)
        } else {
            String::new()
        };
        format!(
            "{} ({} episodes, v = {}, replanning every {}{chosen}): success {:.2} ± {:.2}, \
             discounted return {:.2} ± {:.2}, final distance {:.3} ± {:.3} (s.e.); {} plans in \
             {:.1} s",
            self.env,
            self.episodes,
            self.target_v,
            self.replan_every,
            self.success,
            self.success_stderr,
            self.discounted_return,
            self.return_stderr,
            self.final_distance,
            self.distance_stderr,
            self.plans,
            self.seconds
        )
    }
}

/// Evaluates `planner` on `task` (with the planner's candidates, the critic choosing among
/// them). The model's observation size may be smaller than the task's: plans see the first
/// `obs_dim` dims.
pub fn evaluate_fetch(
    planner: &Planner,
    task: FetchTask,
    config: FetchEvalConfig,
) -> Result<FetchEvalReport, PlanError> {
    let shape = planner.shape();
    let (obs_dim, act_dim) = (shape.obs_dim, shape.action_dim);
    if obs_dim > task.obs_dim() || act_dim != 4 || shape.goal_dim != 3 {
        return Err(PlanError::Sizes {
            env: task.name().into(),
            model: format!("obs {obs_dim}, action {act_dim}, goal {}", shape.goal_dim),
            expected: format!("obs {}, action 4, goal 3", task.obs_dim()),
        });
    }
    let report = evaluate_fetch_with(planner, obs_dim, task, config)?;
    Ok(FetchEvalReport { candidates: planner.candidates(), ..report })
}

/// Evaluates any [`PlanSource`] on `task` by the same protocol as [`evaluate_fetch`]: its plans
/// are conditioned on the first `obs_dim` observation dims and the goal, and their actions
/// (4 each) are executed from the first.
/// The report counts one plan per replanning (a source's choice among its own candidates is
/// its own).
pub fn evaluate_fetch_with(
    source: &dyn PlanSource,
    obs_dim: usize,
    task: FetchTask,
    config: FetchEvalConfig,
) -> Result<FetchEvalReport, PlanError> {
    let started = std::time::Instant::now();
    let n = config.episodes;
    let mut envs = Vec::with_capacity(n);
    for i in 0..n {
        let mut env = FetchEnv::new(task)?;
        env.reset(episode_seed(config.seed, i));
        envs.push(env);
    }
    let mut discounts = vec![1.0f64; MAX_EPISODE_STEPS];
    for t in 1..MAX_EPISODE_STEPS {
        discounts[t] = discounts[t - 1] * FETCH_RETURN_DISCOUNT;
    }
    let mut protocol = Fetch { obs_dim, discounts, returns: vec![0.0; n] };
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let loop_settings = (MAX_EPISODE_STEPS, config.replan_every, config.target_v);
    let planned = lockstep::run(&mut protocol, source, &mut envs, loop_settings, &mut rng)?;
    let returns = protocol.returns;
    let successes: Vec<f64> = envs.iter().map(|e| f64::from(u8::from(e.is_success()))).collect();
    let distances: Vec<f64> =
        envs.iter().map(|e| goal_distance(&e.achieved_goal(), &e.target())).collect();
    let (success, success_stderr) = mean_and_stderr(&successes);
    let (discounted_return, return_stderr) = mean_and_stderr(&returns);
    let (final_distance, distance_stderr) = mean_and_stderr(&distances);
    Ok(FetchEvalReport {
        env: task.name().to_string(),
        episodes: n,
        target_v: config.target_v,
        replan_every: config.replan_every,
        candidates: 1,
        seed: config.seed,
        success,
        success_stderr,
        discounted_return,
        return_stderr,
        final_distance,
        distance_stderr,
        returns,
        final_distances: distances,
        plans: planned,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// Fetch in the lockstep loop: plans are actions, executed from the first; at the goal the arm
/// holds still; the return is `sum_t 0.98^t (r_t + 1)`.
struct Fetch {
    /// The observation dims the model plans with.
    obs_dim: usize,
    /// `0.98^t`, by repeated multiplication.
    discounts: Vec<f64>,
    returns: Vec<f64>,
}

impl Protocol for Fetch {
    type Env = FetchEnv;

    fn at_goal(&self, env: &FetchEnv) -> bool {
        goal_distance(&env.achieved_goal(), &env.target()) <= 0.05
    }

    fn condition(&self, env: &FetchEnv) -> (Vec<f32>, Vec<f32>) {
        let obs = env.observation();
        let state = obs[..self.obs_dim].iter().map(|&x| x as f32).collect();
        (state, env.target().map(|x| x as f32).to_vec())
    }

    fn items(&mut self, plan: &Plan, _env: &FetchEnv, i: usize, _first: bool) -> Vec<Item> {
        let actions: Vec<Item> = plan
            .actions
            .chunks_exact(4)
            .map(|a| [a[0], a[1], a[2], a[3]].map(|v| (v as f64).clamp(-1.0, 1.0)))
            .collect();
        tracing::trace!(episode = i, first = ?actions[0], "plan");
        actions
    }

    fn actions(&self, _envs: &[FetchEnv], current: &[Option<Item>]) -> Vec<Vec<f64>> {
        current.iter().map(|item| item.unwrap_or(HOLD_ACTION).to_vec()).collect()
    }

    fn record(&mut self, i: usize, t: usize, reward: f64) {
        self.returns[i] += self.discounts[t] * (reward + 1.0);
    }
}
