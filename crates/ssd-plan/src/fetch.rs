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
        format!(
            "{} ({} episodes, v = {}, replanning every {}): success {:.2} ± {:.2}, discounted \
             return {:.2} ± {:.2}, final distance {:.3} ± {:.3} (s.e.); {} plans in {:.1} s",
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

/// Evaluates `planner` on `task`, one plan per replanning. The model's observation size may be
/// smaller than the task's: plans see the first `obs_dim` dims.
pub fn evaluate_fetch(
    planner: &Planner,
    task: FetchTask,
    config: FetchEvalConfig,
) -> Result<FetchEvalReport, PlanError> {
    let started = std::time::Instant::now();
    let n = config.episodes;
    let shape = planner.shape();
    let (obs_dim, act_dim) = (shape.obs_dim, shape.action_dim);
    if obs_dim > task.obs_dim() || act_dim != 4 || shape.goal_dim != 3 {
        return Err(PlanError::Sizes {
            env: task.name().into(),
            model: format!("obs {obs_dim}, action {act_dim}, goal {}", shape.goal_dim),
            expected: format!("obs {}, action 4, goal 3", task.obs_dim()),
        });
    }
    let mut envs = Vec::with_capacity(n);
    for i in 0..n {
        let mut env = FetchEnv::new(task)?;
        env.reset(episode_seed(config.seed, i));
        envs.push(env);
    }
    let at_goal = |env: &FetchEnv| goal_distance(&env.achieved_goal(), &env.target()) <= 0.05;
    // Per episode: the current plan's actions and how many of them were executed.
    let mut plans: Vec<Option<(Vec<[f64; 4]>, usize)>> = vec![None; n];
    let mut returns = vec![0.0f64; n];
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut planned = 0;
    let mut discount = 1.0;
    for _ in 0..MAX_EPISODE_STEPS {
        let need: Vec<usize> = (0..n)
            .filter(|&i| {
                !at_goal(&envs[i])
                    && plans[i].as_ref().is_none_or(|(a, k)| *k >= config.replan_every.min(a.len()))
            })
            .collect();
        if !need.is_empty() {
            let mut states = Vec::with_capacity(need.len() * obs_dim);
            let mut goals = Vec::with_capacity(need.len() * 3);
            for &i in &need {
                let obs = envs[i].observation();
                states.extend(obs[..obs_dim].iter().map(|&x| x as f32));
                goals.extend(envs[i].target().map(|x| x as f32));
            }
            let values = vec![config.target_v; need.len()];
            let x = planner.sample((&mut states[..], &mut goals[..], &values[..]), &mut rng)?;
            planned += need.len();
            for (row, &i) in need.iter().enumerate() {
                let actions = planner.actions(&x, row);
                let actions: Vec<[f64; 4]> = actions
                    .chunks_exact(4)
                    .map(|a| [a[0], a[1], a[2], a[3]].map(|v| (v as f64).clamp(-1.0, 1.0)))
                    .collect();
                tracing::trace!(episode = i, first = ?actions[0], "plan");
                plans[i] = Some((actions, 0));
            }
        }
        for i in 0..n {
            let action = if at_goal(&envs[i]) {
                plans[i] = None;
                HOLD_ACTION
            } else {
                let (actions, k) = plans[i].as_mut().expect("planned above");
                let a = actions[(*k).min(actions.len() - 1)];
                *k += 1;
                a
            };
            let t = envs[i].step(&action)?;
            returns[i] += discount * (t.reward + 1.0);
        }
        discount *= FETCH_RETURN_DISCOUNT;
    }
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
