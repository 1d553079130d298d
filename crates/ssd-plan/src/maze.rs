//! Batched evaluation on Maze2D (paper Section 4.1; the authors' controller).
//!
//! Every episode of an evaluation steps in lockstep with the others. An episode without a plan
//! (at the start, or when it has followed `replan_every` waypoints) gets one from a single
//! batched sampling call for all such episodes: a plan of `h + 1` states with the current state
//! inpainted, conditioned on the goal and the target value `v`. The particle follows the plan's
//! waypoints `plan[1..]` with the authors' PD law `(wp_xy - xy) + (wp_vel - vel)`, or (the paper's
//! text) with the action `F(s, wp)` of an inverse dynamics model fitted on the dataset; once
//! within 0.5 of the goal it holds it with `10 (goal - xy) - vel` and stops planning. With
//! `replan_every` beyond the plan's waypoints it heads for the last one at rest until then: one
//! plan per episode is Diffuser's open loop.
//!
//! The score is D4RL's normalised return `100 (R - min) / (max - min)`, `R` the summed sparse
//! reward over the episode's `max_episode_steps`.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use ssd_env::{GoalEnv, Maze2dEnv, MazeLayout, MazeTask, within_goal};

use crate::error::PlanError;
use crate::follower::{Follower, goal_hold_action, waypoint_action};
use crate::lockstep::{self, Item, Plan, PlanSource, Protocol};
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
    /// Waypoints followed before replanning (the authors: h / 2). Beyond the plan's `h`
    /// waypoints the particle keeps heading for the last one at rest; the episode's length or
    /// more is one plan per episode (Diffuser's open loop).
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
    /// Each episode's start xy (after its reset).
    pub starts: Vec<[f64; 2]>,
    /// Each episode's goal xy.
    pub goals: Vec<[f64; 2]>,
    /// The first step at which each episode earned a reward (was within 0.5 of its goal),
    /// `None` where it never did: a score of D4RL's minimum means `None`.
    pub arrivals: Vec<Option<usize>>,
    /// Plans sampled (rows over all batched calls).
    pub plans: usize,
    /// Mean xy distance from the inpainted current state to the plan's next state, over all
    /// plans: a plan anchored to the state moves ~0.03 per step like the data; larger values
    /// mean plans that jump away from where the particle is.
    pub first_step: f64,
    /// Wall-clock seconds.
    pub seconds: f64,
}

/// Evaluates `planner` on `layout`, its plans followed by `follower`.
pub fn evaluate_maze2d(
    planner: &Planner,
    layout: MazeLayout,
    config: EvalConfig,
    follower: &Follower,
) -> Result<EvalReport, PlanError> {
    let source = (planner as &dyn PlanSource, planner.shape().obs_dim, planner.candidates());
    evaluate_maze2d_with(source, layout, config, follower)
}

/// [`evaluate_maze2d`] for any plan source: `(source, obs_dim, candidates)`, its plans'
/// observation dims and the candidates it chooses among (for the report). A policy's plans of
/// one action are followed by [`Follower::PlanActions`].
pub fn evaluate_maze2d_with(
    (source, obs_dim, candidates): (&dyn PlanSource, usize, usize),
    layout: MazeLayout,
    config: EvalConfig,
    follower: &Follower,
) -> Result<EvalReport, PlanError> {
    let started = std::time::Instant::now();
    let n = config.episodes;
    let mut envs = Vec::with_capacity(n);
    for i in 0..n {
        let mut env = Maze2dEnv::new(layout, config.task)?;
        env.reset(episode_seed(config.seed, i));
        envs.push(env);
    }
    let replan_every = config.replan_every.clamp(1, layout.max_episode_steps());
    let starts: Vec<[f64; 2]> = envs.iter().map(|e| e.xy()).collect();
    let goals: Vec<[f64; 2]> = envs.iter().map(|e| e.target()).collect();
    let mut protocol = Maze {
        follower,
        obs_dim,
        returns: vec![0.0; n],
        arrivals: vec![None; n],
        first_step: 0.0,
        replan_every,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let loop_settings = (layout.max_episode_steps(), replan_every, config.target_v);
    let planned = lockstep::run(&mut protocol, source, &mut envs, loop_settings, &mut rng)?;
    let scores: Vec<f64> = protocol.returns.iter().map(|&r| layout.normalized_score(r)).collect();
    let (mean, stderr) = mean_and_stderr(&scores);
    let success = envs.iter().filter(|e| protocol.at_goal(e)).count();
    Ok(EvalReport {
        env: layout.name().to_string(),
        protocol: protocol_name(config.task),
        episodes: n,
        target_v: config.target_v,
        replan_every: config.replan_every,
        follower: follower.name(),
        candidates,
        seed: config.seed,
        scores,
        mean,
        stderr,
        success: success as f64 / n as f64,
        starts,
        goals,
        arrivals: protocol.arrivals,
        plans: planned,
        first_step: protocol.first_step / planned.max(1) as f64,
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

/// Maze2D in the lockstep loop: plans are waypoints, followed by the follower; within 0.5 of
/// the goal the particle holds it; the return is the summed sparse reward.
struct Maze<'f> {
    follower: &'f Follower,
    /// The plans' observation dims.
    obs_dim: usize,
    returns: Vec<f64>,
    /// The first rewarded step of each episode.
    arrivals: Vec<Option<usize>>,
    /// Summed xy length of the plans' first steps.
    first_step: f64,
    /// Waypoints per plan: its own, then its last one at rest.
    replan_every: usize,
}

impl Protocol for Maze<'_> {
    type Env = Maze2dEnv;

    fn at_goal(&self, env: &Maze2dEnv) -> bool {
        within_goal(env.xy(), env.target())
    }

    fn condition(&self, env: &Maze2dEnv) -> (Vec<f32>, Vec<f32>) {
        let (xy, v) = (env.xy(), env.velocity());
        (
            [xy[0], xy[1], v[0], v[1]].map(|x| x as f32).to_vec(),
            env.target().map(|x| x as f32).to_vec(),
        )
    }

    fn items(&mut self, plan: &Plan, env: &Maze2dEnv, i: usize, first: bool) -> Vec<Item> {
        if let Follower::PlanActions = self.follower {
            // A policy's plan: its actions, executed as they are.
            return plan
                .actions
                .chunks_exact(2)
                .map(|a| [a[0] as f64, a[1] as f64, 0.0, 0.0])
                .collect();
        }
        let obs_dim = self.obs_dim;
        let obs = &plan.observations;
        let (dx, dy) = (obs[obs_dim] - obs[0], obs[obs_dim + 1] - obs[1]);
        self.first_step += (dx as f64).hypot(dy as f64);
        let mut waypoints: Vec<Item> = obs
            .chunks_exact(obs_dim)
            .skip(1) // the first token is the inpainted current state
            .map(|o| [o[0] as f64, o[1] as f64, o[2] as f64, o[3] as f64])
            .collect();
        if let Some(&[x, y, ..]) = waypoints.last() {
            // Past the plan's end: its last state, at rest (Diffuser's open loop).
            waypoints.resize(self.replan_every.max(waypoints.len()), [x, y, 0.0, 0.0]);
        }
        // `RUST_LOG=ssd_plan=trace` shows every 4th waypoint of every plan.
        tracing::trace!(
            episode = i,
            from = ?env.xy(),
            plan = ?waypoints.iter().step_by(4).map(|w| [w[0], w[1]]).collect::<Vec<_>>(),
            "plan"
        );
        if first {
            // `RUST_LOG=ssd_plan=debug` shows every 8th waypoint of one plan per call.
            let every_8th: Vec<Item> = waypoints.iter().step_by(8).copied().collect();
            tracing::debug!(from = ?env.xy(), goal = ?env.target(), ?every_8th, "plan");
        }
        waypoints
    }

    fn actions(&self, envs: &[Maze2dEnv], current: &[Option<Item>]) -> Vec<Vec<f64>> {
        let mut actions = vec![vec![0.0; 2]; envs.len()];
        let (mut follow, mut states, mut targets) = (Vec::new(), Vec::new(), Vec::new());
        for (i, (env, item)) in envs.iter().zip(current).enumerate() {
            let (xy, vel) = (env.xy(), env.velocity());
            match (item, self.follower) {
                (None, _) => actions[i] = goal_hold_action(xy, vel, env.target()).to_vec(),
                (Some(wp), Follower::Waypoint) => {
                    actions[i] = waypoint_action(xy, vel, *wp).to_vec()
                }
                (Some(a), Follower::PlanActions) => actions[i] = a[..2].to_vec(),
                (Some(wp), Follower::InverseDynamics(_)) => {
                    follow.push(i);
                    states.extend([xy[0], xy[1], vel[0], vel[1]].map(|x| x as f32));
                    targets.extend(wp.map(|x| x as f32));
                }
            }
        }
        if let Follower::InverseDynamics(f) = self.follower
            && !follow.is_empty()
        {
            let a = f.actions(&states, &targets);
            for (row, &i) in follow.iter().enumerate() {
                actions[i] = vec![a[2 * row] as f64, a[2 * row + 1] as f64];
            }
        }
        actions
    }

    fn record(&mut self, i: usize, t: usize, reward: f64) {
        self.returns[i] += reward;
        if reward > 0.0 && self.arrivals[i].is_none() {
            self.arrivals[i] = Some(t);
        }
    }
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
             score {:.1} ± {:.1} (s.e.), success {:.0}%, {} plans in {:.1} s (first step {:.3}); \
             {}",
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
            self.first_step,
            self.arrival_summary()
        )
    }

    /// How many episodes ever reached their goal, and the median step of their first arrival.
    pub fn arrival_summary(&self) -> String {
        let mut steps: Vec<usize> = self.arrivals.iter().flatten().copied().collect();
        steps.sort_unstable();
        match steps.get(steps.len() / 2) {
            Some(median) => {
                format!("{} of {} arrived, the median at step {median}", steps.len(), self.episodes)
            }
            None => format!("none of {} arrived", self.episodes),
        }
    }
}
