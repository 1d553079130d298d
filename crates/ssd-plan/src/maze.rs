//! Batched evaluation on Maze2D (paper Section 4.1; the authors' controller).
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

use crate::error::PlanError;
use crate::follower::{Follower, goal_hold_action, waypoint_action};
use crate::planner::{Planner, sample_plans};
use crate::{episode_seed, mean_and_stderr};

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
    /// Seed of the episodes' starts and goals and of the sampling noise.
    pub seed: u64,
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

/// Per episode: its waypoints and how many of them it has followed.
type Plan = Option<(Vec<[f64; 4]>, usize)>;

/// Evaluates `planner` on `layout`, its plans followed by `follower`.
pub fn evaluate_maze2d(
    planner: &Planner,
    layout: MazeLayout,
    config: EvalConfig,
    follower: &Follower,
) -> Result<EvalReport, PlanError> {
    let started = std::time::Instant::now();
    let n = config.episodes;
    let mut envs = Vec::with_capacity(n);
    let mut goals = Vec::with_capacity(n);
    for i in 0..n {
        let mut env = Maze2dEnv::new(layout, config.task)?;
        env.reset(episode_seed(config.seed, i));
        goals.push(env.target());
        envs.push(env);
    }
    let mut plans: Vec<Plan> = vec![None; n];
    let mut returns = vec![0.0f64; n];
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let (mut planned, mut first_step) = (0, 0.0);
    for _ in 0..layout.max_episode_steps() {
        // Which episodes need a plan now: not holding the goal, and out of waypoints.
        let need: Vec<usize> = (0..n)
            .filter(|&i| {
                !within_goal(envs[i].xy(), goals[i])
                    && plans[i].as_ref().is_none_or(|(_, k)| *k >= config.replan_every)
            })
            .collect();
        if !need.is_empty() {
            let lengths =
                replan(planner, &need, (&envs, &goals), config.target_v, &mut rng, &mut plans)?;
            first_step = lengths.iter().fold(first_step, |sum, l| sum + l);
            planned += need.len();
        }
        let actions = follow(&envs, &goals, &mut plans, follower);
        for i in 0..n {
            returns[i] += envs[i].step(&actions[i])?.reward;
        }
    }
    let scores: Vec<f64> = returns.iter().map(|&r| layout.normalized_score(r)).collect();
    let (mean, stderr) = mean_and_stderr(&scores);
    let success = (0..n).filter(|&i| within_goal(envs[i].xy(), goals[i])).count();
    Ok(EvalReport {
        env: layout.name().to_string(),
        protocol: protocol_name(config.task),
        episodes: n,
        target_v: config.target_v,
        replan_every: config.replan_every,
        follower: follower.name(),
        candidates: planner.candidates(),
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

/// The name of a protocol in reports: `single-task` or `multi-task`.
pub fn protocol_name(task: MazeTask) -> &'static str {
    match task {
        MazeTask::SingleGoal => "single-task",
        MazeTask::MultiGoal => "multi-task",
    }
}

/// New plans for the episodes of `need`, from one batched call with `candidates` rows each;
/// returns the length of each new plan's first step.
fn replan(
    planner: &Planner,
    need: &[usize],
    (envs, goals): (&[Maze2dEnv], &[[f64; 2]]),
    target_v: f32,
    rng: &mut ChaCha8Rng,
    plans: &mut [Plan],
) -> Result<Vec<f64>, PlanError> {
    let (k, shape) = (planner.candidates(), planner.shape());
    let mut states = Vec::with_capacity(need.len() * k * shape.obs_dim);
    let mut goal_rows = Vec::with_capacity(need.len() * k * shape.goal_dim);
    for &i in need {
        let (xy, v) = (envs[i].xy(), envs[i].velocity());
        for _ in 0..k {
            states.extend([xy[0], xy[1], v[0], v[1]].map(|x| x as f32));
            goal_rows.extend(goals[i].map(|x| x as f32));
        }
    }
    let values = vec![target_v; need.len() * k];
    let x = planner.sample((&mut states, &mut goal_rows, &values), rng)?;
    let need_goals: Vec<Vec<f32>> =
        need.iter().map(|&i| goals[i].map(|v| v as f32).to_vec()).collect();
    let chosen = planner.choose(&x, &need_goals)?;
    let mut first_steps = Vec::with_capacity(need.len());
    for (&row, &i) in chosen.iter().zip(need) {
        let obs = planner.observations(&x, row);
        let (dx, dy) = (obs[shape.obs_dim] - obs[0], obs[shape.obs_dim + 1] - obs[1]);
        first_steps.push((dx as f64).hypot(dy as f64));
        let waypoints: Vec<[f64; 4]> = obs
            .chunks_exact(shape.obs_dim)
            .skip(1) // the first token is the inpainted current state
            .map(|o| [o[0] as f64, o[1] as f64, o[2] as f64, o[3] as f64])
            .collect();
        // `RUST_LOG=ssd_plan=trace` shows every 4th waypoint of every plan.
        tracing::trace!(
            episode = i,
            from = ?envs[i].xy(),
            plan = ?waypoints.iter().step_by(4).map(|w| [w[0], w[1]]).collect::<Vec<_>>(),
            "plan"
        );
        if row == chosen[0] {
            // `RUST_LOG=ssd_plan=debug` shows every 8th waypoint of one plan per call.
            let every_8th: Vec<[f64; 4]> = waypoints.iter().step_by(8).copied().collect();
            tracing::debug!(from = ?envs[i].xy(), goal = ?goals[i], ?every_8th, "plan");
        }
        plans[i] = Some((waypoints, 0));
    }
    Ok(first_steps)
}

/// This step's action of every episode: the goal hold within the goal, else the next waypoint
/// of its plan by `follower` (the inverse dynamics model in one batched call).
fn follow(
    envs: &[Maze2dEnv],
    goals: &[[f64; 2]],
    plans: &mut [Plan],
    follower: &Follower,
) -> Vec<[f64; 2]> {
    let n = envs.len();
    let mut actions = vec![[0.0f64; 2]; n];
    let (mut follow, mut states, mut targets) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..n {
        let (xy, vel) = (envs[i].xy(), envs[i].velocity());
        if within_goal(xy, goals[i]) {
            plans[i] = None;
            actions[i] = goal_hold_action(xy, vel, goals[i]);
            continue;
        }
        let (waypoints, k) = plans[i].as_mut().expect("planned before following");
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
    if let Follower::InverseDynamics(f) = follower
        && !follow.is_empty()
    {
        let a = f.actions(&states, &targets);
        for (row, &i) in follow.iter().enumerate() {
            actions[i] = [a[2 * row] as f64, a[2 * row + 1] as f64];
        }
    }
    actions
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

/// The first plan of each of `episodes` episodes of `task` (the starts and goals of
/// [`evaluate_maze2d`] with the same seed), sampled in one batched call at target value
/// `target_v`, one plan each and without data-parallel slices.
pub fn sample_first_plans(
    planner: &Planner,
    (layout, task): (MazeLayout, MazeTask),
    episodes: usize,
    target_v: f32,
    seed: u64,
) -> Result<Vec<SampledPlan>, PlanError> {
    let (mut states, mut goal_rows, mut starts, mut goals) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for i in 0..episodes {
        let mut env = Maze2dEnv::new(layout, task)?;
        env.reset(episode_seed(seed, i));
        let (xy, v, goal) = (env.xy(), env.velocity(), env.target());
        states.extend([xy[0], xy[1], v[0], v[1]].map(|x| x as f32));
        goal_rows.extend(goal.map(|x| x as f32));
        starts.push(xy);
        goals.push(goal);
    }
    let values = vec![target_v; episodes];
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (model, diffusion, normalizers) = planner.parts();
    let x = sample_plans(
        model,
        diffusion,
        normalizers,
        (&mut states, &mut goal_rows, &values),
        (&mut rng, 1),
    )?;
    let obs_dim = planner.shape().obs_dim;
    Ok((0..episodes)
        .map(|e| SampledPlan {
            start: starts[e],
            goal: goals[e],
            xy: planner
                .observations(&x, e)
                .chunks_exact(obs_dim)
                .map(|o| [o[0] as f64, o[1] as f64])
                .collect(),
        })
        .collect())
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
