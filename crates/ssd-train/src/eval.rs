//! Planning and batched evaluation on Maze2D (paper Section 4.1; the authors' controller), and
//! on Fetch in the [`fetch`] submodule.
//!
//! Every episode of an evaluation steps in lockstep with the others. An episode without a plan
//! (at the start, or when it has followed `replan_every` waypoints) gets one from a single
//! batched sampling call for all such episodes: a plan of `h + 1` states with the current state
//! inpainted, conditioned on the goal and the target value `v`. The particle follows the plan's
//! waypoints `plan[1..]` with the authors' PD law `(wp_xy - xy) + (wp_vel - vel)`, or (the paper's
//! text) with the action `F(s, wp)` of an inverse dynamics model fitted on the dataset; once
//! within 0.5 of the goal it holds it with `10 (goal - xy) - vel` and stops planning.
//!
//! The score is D4RL's normalised return `100 (R - min) / (max - min)`, `R` the summed sparse
//! reward over the episode's `max_episode_steps`.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use ssd_env::{GoalEnv, Maze2dEnv, MazeLayout, MazeTask, within_goal};
use ssd_model::{ConditionPromptedUnet, Conditions, Diffusion};

use crate::algorithm::Normalizers;
use crate::config::{EnvKind, ExperimentConfig, FollowerKind};
use crate::datasets::PreparedData;
use crate::error::TrainError;
use crate::inverse::InverseDynamics;
use crate::run::CheckpointState;

pub mod fetch;

pub use fetch::{FetchEvalConfig, FetchEvalReport, evaluate_fetch};

/// How a plan's waypoints become actions.
#[derive(Debug, Clone)]
pub enum Follower {
    /// The authors' PD law, [`waypoint_action`].
    Waypoint,
    /// The paper's inverse dynamics model `a = F(s, wp)`.
    InverseDynamics(Box<InverseDynamics>),
}

impl Follower {
    /// The follower `config.eval.follower` names; an inverse dynamics model is fitted on
    /// `prepared` (the config's dataset is read and prepared when it is None).
    pub fn from_config(
        config: &ExperimentConfig,
        prepared: Option<&PreparedData>,
        device: &burn::tensor::Device,
    ) -> Result<Self, TrainError> {
        match config.eval.follower {
            FollowerKind::Waypoint => Ok(Follower::Waypoint),
            FollowerKind::PlanActions => Err(TrainError::Config {
                path: config.dataset.path.clone(),
                message: "Maze2D plans are followed by \"waypoint\" or \"inverse-dynamics\"".into(),
            }),
            FollowerKind::InverseDynamics => {
                let owned;
                let prepared = match prepared {
                    Some(p) => p,
                    None => {
                        owned = crate::datasets::load_prepared(config, &config.dataset.path)?;
                        &owned
                    }
                };
                let started = std::time::Instant::now();
                let f = InverseDynamics::fit(
                    &prepared.store,
                    &prepared.obs_normalizer,
                    &config.eval.inverse_dynamics,
                    config.train.seed,
                    device,
                )?;
                tracing::info!(
                    "inverse dynamics model fitted in {:.1} s (last batch MSE {:.4})",
                    started.elapsed().as_secs_f64(),
                    f.final_loss
                );
                Ok(Follower::InverseDynamics(Box::new(f)))
            }
        }
    }

    /// The name used in configs and reports.
    pub fn name(&self) -> &'static str {
        match self {
            Follower::Waypoint => "waypoint",
            Follower::InverseDynamics(_) => "inverse-dynamics",
        }
    }
}

/// The authors' plan follower: `(wp_xy - xy) + (wp_vel - vel)` toward the waypoint
/// `wp = [x, y, vx, vy]`.
pub fn waypoint_action(xy: [f64; 2], vel: [f64; 2], wp: [f64; 4]) -> [f64; 2] {
    [(wp[0] - xy[0]) + (wp[2] - vel[0]), (wp[1] - xy[1]) + (wp[3] - vel[1])]
}

/// The authors' goal hold: `10 (goal - xy) - vel`.
pub fn goal_hold_action(xy: [f64; 2], vel: [f64; 2], goal: [f64; 2]) -> [f64; 2] {
    [10.0 * (goal[0] - xy[0]) - vel[0], 10.0 * (goal[1] - xy[1]) - vel[1]]
}

/// How to plan and how many episodes to run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalConfig {
    /// Episodes (all in one lockstep batch).
    pub episodes: usize,
    /// The target value `v` the plans are conditioned on (paper: umaze 0.2, medium 0.05,
    /// large 0.1).
    pub target_v: f32,
    /// Waypoints followed before replanning (the authors: h / 2).
    pub replan_every: usize,
    /// Single-task (the fixed G goal) or Multi2D (a random goal per episode).
    pub task: MazeTask,
    /// Plans sampled per replanning; with more than 1, the episode follows the one whose last
    /// step the critic values most, `min(Q1, Q2)(s_h, a_h, g)` (ours; 1 = the paper).
    pub candidates: usize,
    /// Seed of the episodes' starts and goals and of the sampling noise.
    pub seed: u64,
    /// Data-parallel slices of each batched sampling call (`eval.data_parallel`; 1: none).
    pub slices: usize,
}

/// The outcome of an evaluation.
#[derive(Debug, Clone, Serialize)]
pub struct EvalReport {
    /// The environment.
    pub env: String,
    /// `single-task` or `multi-task`.
    pub protocol: &'static str,
    /// Episodes.
    pub episodes: usize,
    /// The target value of the plans.
    pub target_v: f32,
    /// Waypoints followed before replanning.
    pub replan_every: usize,
    /// How the waypoints were followed: `waypoint` or `inverse-dynamics`.
    pub follower: &'static str,
    /// Plans sampled per replanning, the critic choosing among them (1: the paper).
    pub candidates: usize,
    /// The evaluation seed.
    pub seed: u64,
    /// Normalised score of each episode.
    pub scores: Vec<f64>,
    /// Their mean.
    pub mean: f64,
    /// Standard error of the mean.
    pub stderr: f64,
    /// Share of episodes that were within 0.5 of the goal at their last step.
    pub success: f64,
    /// Plans sampled (rows over all batched calls).
    pub plans: usize,
    /// Mean xy distance from the inpainted current state to the plan's next state, over all
    /// plans: a plan anchored to the state moves ~0.03 per step like the data; larger values
    /// mean plans that jump away from where the particle is.
    pub first_step: f64,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// Evaluates the planning network `model` (on a device without autodiff) on `layout`.
///
/// `critic` ranks the candidate plans when `config.candidates > 1` (an error without one).
pub fn evaluate_maze2d(
    model: &ConditionPromptedUnet,
    diffusion: &Diffusion,
    normalizers: &Normalizers,
    layout: MazeLayout,
    config: EvalConfig,
    follower: &Follower,
    critic: Option<&ssd_critic::Critic>,
) -> Result<EvalReport, TrainError> {
    let k = config.candidates.max(1);
    if k > 1 && critic.is_none() {
        return Err(TrainError::Run {
            path: layout.name().into(),
            message: format!("{k} plan candidates need a critic to choose among them"),
        });
    }
    let started = std::time::Instant::now();
    let n = config.episodes;
    let shape = *diffusion.shape();
    let mut envs = Vec::with_capacity(n);
    let mut goals = Vec::with_capacity(n);
    for i in 0..n {
        let mut env = Maze2dEnv::new(layout, config.task)?;
        env.reset(config.seed.wrapping_mul(1_000_003).wrapping_add(i as u64));
        goals.push(env.target());
        envs.push(env);
    }
    let mut plans: Vec<Option<(Vec<[f64; 4]>, usize)>> = vec![None; n];
    let mut returns = vec![0.0f64; n];
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut planned = 0;
    let mut first_step = 0.0;
    let steps = layout.max_episode_steps();
    for _ in 0..steps {
        // Which episodes need a plan now: not holding the goal, and out of waypoints.
        let need: Vec<usize> = (0..n)
            .filter(|&i| {
                !within_goal(envs[i].xy(), goals[i])
                    && plans[i].as_ref().is_none_or(|(_, k)| *k >= config.replan_every)
            })
            .collect();
        if !need.is_empty() {
            // `k` rows per episode that needs a plan: its candidates.
            let mut states = Vec::with_capacity(need.len() * k * shape.obs_dim);
            let mut goal_rows = Vec::with_capacity(need.len() * k * shape.goal_dim);
            for &i in &need {
                let (xy, v) = (envs[i].xy(), envs[i].velocity());
                for _ in 0..k {
                    states.extend([xy[0], xy[1], v[0], v[1]].map(|x| x as f32));
                    goal_rows.extend(goals[i].map(|x| x as f32));
                }
            }
            let values = vec![config.target_v; need.len() * k];
            let x = sample_plans(
                model,
                diffusion,
                normalizers,
                (&mut states, &mut goal_rows, &values),
                (&mut rng, config.slices),
            )?;
            let chosen = match critic {
                Some(critic) if k > 1 => {
                    choose_by_critic(&x, &need, k, &goals, normalizers, &shape, critic)?
                }
                _ => (0..need.len()).map(|row| row * k).collect(),
            };
            planned += need.len();
            for (&row, &i) in chosen.iter().zip(&need) {
                let obs = plan_observations(&x, row, &shape, normalizers);
                first_step += ((obs[shape.obs_dim] - obs[0]) as f64)
                    .hypot((obs[shape.obs_dim + 1] - obs[1]) as f64);
                let waypoints: Vec<[f64; 4]> = obs
                    .chunks_exact(shape.obs_dim)
                    .skip(1) // the first token is the inpainted current state
                    .map(|o| [o[0] as f64, o[1] as f64, o[2] as f64, o[3] as f64])
                    .collect();
                // `RUST_LOG=ssd_train=trace` shows every 4th waypoint of every plan.
                tracing::trace!(
                    episode = i,
                    from = ?envs[i].xy(),
                    plan = ?waypoints.iter().step_by(4).map(|w| [w[0], w[1]]).collect::<Vec<_>>(),
                    "plan"
                );
                if row == chosen[0] {
                    // `RUST_LOG=ssd_train=debug` shows every 8th waypoint of one plan per call.
                    let every_8th: Vec<[f64; 4]> = waypoints.iter().step_by(8).copied().collect();
                    tracing::debug!(from = ?envs[i].xy(), goal = ?goals[i], ?every_8th, "plan");
                }
                plans[i] = Some((waypoints, 0));
            }
        }
        let mut actions = vec![[0.0f64; 2]; n];
        let (mut follow, mut states, mut targets) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..n {
            let (xy, vel) = (envs[i].xy(), envs[i].velocity());
            if within_goal(xy, goals[i]) {
                plans[i] = None;
                actions[i] = goal_hold_action(xy, vel, goals[i]);
            } else {
                let (waypoints, k) = plans[i].as_mut().expect("planned above");
                let wp = waypoints[(*k).min(waypoints.len() - 1)];
                *k += 1;
                match follower {
                    Follower::Waypoint => actions[i] = waypoint_action(xy, vel, wp),
                    Follower::InverseDynamics(_) => {
                        follow.push(i);
                        states.extend([xy[0], xy[1], vel[0], vel[1]].map(|x| x as f32));
                        targets.extend(wp.map(|x| x as f32));
                    }
                }
            }
        }
        if let Follower::InverseDynamics(f) = follower
            && !follow.is_empty()
        {
            let a = f.actions(&states, &targets);
            for (row, &i) in follow.iter().enumerate() {
                actions[i] = [a[2 * row] as f64, a[2 * row + 1] as f64];
            }
        }
        for i in 0..n {
            returns[i] += envs[i].step(&actions[i])?.reward;
        }
    }
    let scores: Vec<f64> = returns.iter().map(|&r| layout.normalized_score(r)).collect();
    let (mean, stderr) = mean_and_stderr(&scores);
    let success = (0..n).filter(|&i| within_goal(envs[i].xy(), goals[i])).count();
    Ok(EvalReport {
        env: layout.name().to_string(),
        protocol: match config.task {
            MazeTask::SingleGoal => "single-task",
            MazeTask::MultiGoal => "multi-task",
        },
        episodes: n,
        target_v: config.target_v,
        replan_every: config.replan_every,
        follower: follower.name(),
        candidates: k,
        seed: config.seed,
        scores,
        mean,
        stderr,
        success: success as f64 / n as f64,
        plans: planned,
        first_step: first_step / planned.max(1) as f64,
        seconds: started.elapsed().as_secs_f64(),
    })
}

/// One plan sampled from an episode's start toward its goal, in world xy: for drawing.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct SampledPlan {
    /// The episode's start.
    pub start: [f64; 2],
    /// Its goal.
    pub goal: [f64; 2],
    /// The plan's xy, from the inpainted start to its last step.
    pub xy: Vec<[f64; 2]>,
}

impl From<SampledPlan> for ssd_report::PlanPath {
    fn from(p: SampledPlan) -> Self {
        ssd_report::PlanPath { start: p.start, goal: p.goal, xy: p.xy }
    }
}

/// The first plan of each of `episodes` episodes of `task` (the starts and goals of
/// [`evaluate_maze2d`] with the same seed), sampled in one batched call at target value
/// `target_v`.
pub fn sample_first_plans(
    model: &ConditionPromptedUnet,
    diffusion: &Diffusion,
    normalizers: &Normalizers,
    (layout, task): (MazeLayout, MazeTask),
    episodes: usize,
    target_v: f32,
    seed: u64,
) -> Result<Vec<SampledPlan>, TrainError> {
    let shape = *diffusion.shape();
    let (mut states, mut goal_rows, mut starts, mut goals) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for i in 0..episodes {
        let mut env = Maze2dEnv::new(layout, task)?;
        env.reset(seed.wrapping_mul(1_000_003).wrapping_add(i as u64));
        let (xy, v, goal) = (env.xy(), env.velocity(), env.target());
        states.extend([xy[0], xy[1], v[0], v[1]].map(|x| x as f32));
        goal_rows.extend(goal.map(|x| x as f32));
        starts.push(xy);
        goals.push(goal);
    }
    let values = vec![target_v; episodes];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x = sample_plans(
        model,
        diffusion,
        normalizers,
        (&mut states, &mut goal_rows, &values),
        (&mut rng, 1),
    )?;
    Ok((0..episodes)
        .map(|e| {
            let obs = plan_observations(&x, e, &shape, normalizers);
            SampledPlan {
                start: starts[e],
                goal: goals[e],
                xy: obs.chunks_exact(shape.obs_dim).map(|o| [o[0] as f64, o[1] as f64]).collect(),
            }
        })
        .collect())
}

/// The observations of plan `row` of the sampled, normalised `x`, unnormalised: `h + 1` rows of
/// `obs_dim`, the first the inpainted current state.
fn plan_observations(
    x: &[f32],
    row: usize,
    shape: &ssd_model::TrajectoryShape,
    normalizers: &Normalizers,
) -> Vec<f32> {
    let (tokens, width) = (shape.tokens(), shape.token_dim());
    let mut obs: Vec<f32> = (0..tokens)
        .flat_map(|t| x[(row * tokens + t) * width..][..shape.obs_dim].to_vec())
        .collect();
    normalizers.obs.unnormalize(&mut obs);
    obs
}

/// Mean and standard error of the mean (`s / sqrt(n)`, `s` with `n - 1`).
pub fn mean_and_stderr(values: &[f64]) -> (f64, f64) {
    let n = values.len().max(1) as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    (mean, (var / n).sqrt())
}

/// Plans `[B, h + 1, obs + act]` (normalised, row-major) for the raw `states` and `goals` rows
/// (normalised in place) and target `values`, from one batched sampling call cut into `slices`
/// data-parallel slices.
pub(crate) fn sample_plans(
    model: &ConditionPromptedUnet,
    diffusion: &Diffusion,
    normalizers: &Normalizers,
    (states, goals, values): (&mut [f32], &mut [f32], &[f32]),
    (rng, slices): (&mut ChaCha8Rng, usize),
) -> Result<Vec<f32>, TrainError> {
    normalizers.obs.normalize(states);
    normalizers.goal.normalize(goals);
    let device = model_device(model);
    let conditions = Conditions::from_rows(states, goals, values, diffusion.shape(), &device)?;
    let x = diffusion.sample_sliced(model, &conditions, rng, slices)?;
    x.into_data()
        .try_to_vec::<f32>()
        .map_err(|e| TrainError::Run { path: "plan".into(), message: format!("{e:?}") })
}

/// For each episode of `need` (whose `k` candidate plans are consecutive rows of the sampled,
/// normalised `x`), the row of the candidate whose last step `(s_h, a_h)` has the highest
/// critic value toward the episode's goal.
fn choose_by_critic(
    x: &[f32],
    need: &[usize],
    k: usize,
    goals: &[[f64; 2]],
    normalizers: &Normalizers,
    shape: &ssd_model::TrajectoryShape,
    critic: &ssd_critic::Critic,
) -> Result<Vec<usize>, TrainError> {
    let (tokens, width, obs_dim) = (shape.tokens(), shape.token_dim(), shape.obs_dim);
    let rows = need.len() * k;
    let (mut s, mut a, mut g) = (Vec::new(), Vec::new(), Vec::new());
    for row in 0..rows {
        let last = &x[(row * tokens + tokens - 1) * width..][..width];
        s.extend_from_slice(&last[..obs_dim]);
        a.extend_from_slice(&last[obs_dim..]);
        g.extend(goals[need[row / k]].map(|v| v as f32));
    }
    normalizers.obs.unnormalize(&mut s);
    normalizers.act.unnormalize(&mut a);
    let q = critic.value(&s, &a, &g)?;
    Ok((0..need.len())
        .map(|e| (e * k..(e + 1) * k).max_by(|&p, &r| q[p].total_cmp(&q[r])).expect("k >= 1"))
        .collect())
}

fn model_device(model: &ConditionPromptedUnet) -> burn::tensor::Device {
    use burn::module::Module;
    model.devices().into_iter().next().expect("a model lives on a device")
}

/// A Maze2D checkpoint ready to plan: its planning network (EMA weights), diffusion process,
/// normalisers, plan follower and, for plan candidates, its critic. Loading it once serves any
/// number of evaluations (e.g. a target-value sweep).
pub struct MazePlanner {
    model: ConditionPromptedUnet,
    diffusion: Diffusion,
    normalizers: Normalizers,
    follower: Follower,
    critic: Option<ssd_critic::Critic>,
    layout: MazeLayout,
    candidates: usize,
    slices: usize,
    /// The config's waypoints per plan (`eval.replan_every`, by default h / 2).
    pub replan_every: usize,
}

impl MazePlanner {
    /// Loads the checkpoint folder `checkpoint` of a run of `config` and fits the config's
    /// follower.
    pub fn load(
        checkpoint: &std::path::Path,
        config: &ExperimentConfig,
    ) -> Result<Self, TrainError> {
        let layout = config.layout(checkpoint)?;
        let (model, diffusion, normalizers, device) = load_planner(checkpoint, config)?;
        let shape = model.shape();
        let follower = Follower::from_config(config, None, &device)?;
        let candidates = config.eval.plan_candidates.unwrap_or(1).max(1);
        let critic = if candidates > 1 {
            Some(crate::run::load_critic(checkpoint, config, shape, &device)?)
        } else {
            None
        };
        let replan_every = config.eval.replan_every(EnvKind::Maze2d(layout), shape.horizon);
        Ok(MazePlanner {
            model,
            diffusion,
            normalizers,
            follower,
            critic,
            layout,
            candidates,
            slices: config.eval.data_parallel,
            replan_every,
        })
    }

    /// Evaluates under each of `tasks` with `episodes` episodes at target value `target_v`,
    /// following `replan_every` waypoints per plan.
    pub fn evaluate(
        &self,
        tasks: &[MazeTask],
        episodes: usize,
        target_v: f32,
        replan_every: usize,
        seed: u64,
    ) -> Result<Vec<EvalReport>, TrainError> {
        tasks
            .iter()
            .map(|&task| {
                let eval = EvalConfig {
                    episodes,
                    target_v,
                    replan_every: replan_every.max(1),
                    task,
                    seed,
                    candidates: self.candidates,
                    slices: self.slices,
                };
                evaluate_maze2d(
                    &self.model,
                    &self.diffusion,
                    &self.normalizers,
                    self.layout,
                    eval,
                    &self.follower,
                    self.critic.as_ref(),
                )
            })
            .collect()
    }

    /// The first plan of each of `episodes` episodes of `task` ([`sample_first_plans`]).
    pub fn first_plans(
        &self,
        task: MazeTask,
        episodes: usize,
        target_v: f32,
        seed: u64,
    ) -> Result<Vec<SampledPlan>, TrainError> {
        sample_first_plans(
            &self.model,
            &self.diffusion,
            &self.normalizers,
            (self.layout, task),
            episodes,
            target_v,
            seed,
        )
    }
}

/// Evaluates the planning network of the checkpoint folder `checkpoint` of a run of `config`
/// under each of `tasks`, with `episodes` episodes, the target value `target_v` (None: the
/// config's) and `replan_every` (None: the config's `eval.replan_every`, by default h / 2).
/// [`write_reports`] saves the reports.
pub fn evaluate_checkpoint(
    checkpoint: &std::path::Path,
    config: &ExperimentConfig,
    tasks: &[MazeTask],
    episodes: usize,
    target_v: Option<f32>,
    replan_every: Option<usize>,
    seed: u64,
) -> Result<Vec<EvalReport>, TrainError> {
    let planner = MazePlanner::load(checkpoint, config)?;
    planner.evaluate(
        tasks,
        episodes,
        target_v.unwrap_or(config.eval.target_v),
        replan_every.unwrap_or(planner.replan_every),
        seed,
    )
}

/// Writes evaluation reports as pretty JSON to `path` atomically (a temporary file renamed into
/// place), creating its folder.
pub fn write_reports(path: &std::path::Path, reports: &impl Serialize) -> Result<(), TrainError> {
    let error = |e: std::io::Error| TrainError::Run { path: path.into(), message: e.to_string() };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(error)?;
    }
    let json = serde_json::to_string_pretty(reports).expect("plain data serialises");
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, json).map_err(error)?;
    std::fs::rename(&tmp, path).map_err(error)
}

/// The planning network of the checkpoint folder `checkpoint` (its EMA weights), its diffusion
/// process and normalisers, on the device of `config.train.backend`.
pub fn load_planner(
    checkpoint: &std::path::Path,
    config: &ExperimentConfig,
) -> Result<(ConditionPromptedUnet, Diffusion, Normalizers, burn::tensor::Device), TrainError> {
    let normalizers = CheckpointState::read(checkpoint)?.into_normalizers();
    let backend: ssd_model::BackendKind = config.train.backend.parse()?;
    let device = backend.device()?;
    let (model, _) = ConditionPromptedUnet::load(&checkpoint.join("ema.safetensors"), &device)?;
    let diffusion = Diffusion::new(config.diffusion.clone(), model.shape())?;
    Ok((model, diffusion, normalizers, device))
}

/// Evaluates the planning network of the checkpoint folder `checkpoint` of a Fetch run of
/// `config` on `task`, with `episodes` episodes, the target value `target_v` (None: the
/// config's) and `replan_every` (None: the config's, by default 1). [`write_reports`] saves the
/// report.
pub fn evaluate_fetch_checkpoint(
    checkpoint: &std::path::Path,
    config: &ExperimentConfig,
    task: ssd_env::FetchTask,
    episodes: usize,
    target_v: Option<f32>,
    replan_every: Option<usize>,
    seed: u64,
) -> Result<FetchEvalReport, TrainError> {
    let (model, diffusion, normalizers, _) = load_planner(checkpoint, config)?;
    let horizon = model.shape().horizon;
    let eval = FetchEvalConfig {
        episodes,
        target_v: target_v.unwrap_or(config.eval.target_v),
        replan_every: replan_every
            .unwrap_or(config.eval.replan_every(EnvKind::Fetch(task), horizon))
            .max(1),
        seed,
        slices: config.eval.data_parallel,
    };
    evaluate_fetch(&model, &diffusion, &normalizers, task, eval)
}

impl EvalReport {
    /// One line for people.
    pub fn summary(&self) -> String {
        let chosen = if self.candidates > 1 {
            format!(", the critic's best of {}", self.candidates)
        } else {
            String::new()
        };
        format!(
            "{} {} ({} episodes, v = {}, {} follower, replanning every {}{chosen}): normalised \
             score {:.1} ± {:.1} (s.e.), success {:.0}%, {} plans in {:.1} s (first step {:.3})",
            self.env,
            self.protocol,
            self.episodes,
            self.target_v,
            self.follower,
            self.replan_every,
            self.mean,
            self.stderr,
            100.0 * self.success,
            self.plans,
            self.seconds,
            self.first_step
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ssd_critic::{Critic, CriticConfig, CriticDims};
    use ssd_data::Normalizer;

    #[test]
    fn the_critic_picks_the_best_last_step_of_each_episode() {
        let device = ssd_model::BackendKind::Flex.device().unwrap();
        let dims = CriticDims { state_dim: 4, action_dim: 2, goal_dim: 2 };
        let config = CriticConfig { hidden: vec![16], ..CriticConfig::default() };
        let critic = Critic::new(config, dims, 7, &device).unwrap();
        let shape =
            ssd_model::TrajectoryShape { obs_dim: 4, action_dim: 2, goal_dim: 2, horizon: 3 };
        let minmax = |dim: usize| Normalizer::MinMax { min: vec![-2.0; dim], max: vec![2.0; dim] };
        let n = Normalizers { obs: minmax(4), act: minmax(2), goal: minmax(2) };
        // Two episodes (0 and 2 of three) with three candidates each, in normalised units.
        let (need, k, tokens, width) = (vec![0, 2], 3, shape.tokens(), shape.token_dim());
        let x: Vec<f32> = (0..need.len() * k * tokens * width)
            .map(|i| ((i * 37 % 19) as f32 / 9.5) - 1.0)
            .collect();
        let goals = [[1.0, 0.5], [0.0, 0.0], [-1.0, 1.5]];
        let chosen = choose_by_critic(&x, &need, k, &goals, &n, &shape, &critic).unwrap();
        // The same values computed directly from the raw last steps.
        let q: Vec<f32> = (0..need.len() * k)
            .map(|row| {
                let last = &x[(row * tokens + tokens - 1) * width..][..width];
                let (mut s, mut a) = (last[..4].to_vec(), last[4..].to_vec());
                n.obs.unnormalize(&mut s);
                n.act.unnormalize(&mut a);
                let g = goals[need[row / k]].map(|v| v as f32);
                critic.value(&s, &a, &g).unwrap()[0]
            })
            .collect();
        for (e, &row) in chosen.iter().enumerate() {
            assert!((e * k..(e + 1) * k).contains(&row), "{chosen:?}");
            assert!((e * k..(e + 1) * k).all(|r| q[r] <= q[row]), "{q:?} {chosen:?}");
        }
        // Each episode's choice is the argmax of its own candidates' values.
        let best: Vec<usize> = (0..need.len())
            .map(|e| (e * k..(e + 1) * k).max_by(|&p, &r| q[p].total_cmp(&q[r])).unwrap())
            .collect();
        assert_eq!(chosen, best);
    }
}
