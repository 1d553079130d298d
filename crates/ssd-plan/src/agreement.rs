//! How a plan source acts where acting well matters: the scripted expert (the one that made the
//! datasets' expert episodes) drives Fetch episodes, and at each of its steps the source is
//! asked for a plan from the same state and goal. The cosine between the plan's first
//! movement (the action's xyz) and the expert's says whether the source's first actions point
//! where a competent policy's do, step by step through reaching, pushing or lifting; a source
//! whose episodes fail at random-action level while its cosine is near 0 is not steering.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use ssd_env::fetch::{MAX_EPISODE_STEPS, goal_distance, plan_slide_strike};
use ssd_env::{FetchEnv, FetchExpert, FetchTask, GoalEnv};

use crate::error::PlanError;
use crate::fetch::FetchEvalConfig;
use crate::lockstep::PlanSource;
use crate::{episode_seed, mean_and_stderr};

/// Expert movements shorter than this (xyz norm) are left out of the cosines: the expert is
/// standing still (or only working its fingers) there.
const LEAST_MOVEMENT: f64 = 1e-3;

/// The agreement of a source's first actions with the expert's, along the expert's episodes.
#[derive(Debug, Clone, Serialize)]
pub struct AgreementReport {
    /// The task, e.g. `fetch-push`.
    pub env: String,
    /// Episodes.
    pub episodes: usize,
    /// The target value of the plans.
    pub target_v: f32,
    /// The episodes' seed (the evaluation's starts and goals).
    pub seed: u64,
    /// Mean cosine of the first planned movement with the expert's, over every step compared.
    pub cosine: f64,
    /// Its standard error (over the episodes' means).
    pub cosine_stderr: f64,
    /// The mean cosine at each step (`None` where no episode was compared).
    pub cosine_by_step: Vec<Option<f64>>,
    /// Mean ratio of the planned movement's length to the expert's.
    pub length_ratio: f64,
    /// Plans sampled per step and episode (each compared on its own above).
    pub samples: usize,
    /// Over the first 10 steps: the mean cosine of the planned movement with the direction from
    /// the achieved goal to the goal (the push's direction; for Reach, the expert's own) ...
    pub early_toward_goal: f64,
    /// ... and with the direction from the gripper to the object (`None` for Reach).
    pub early_toward_object: Option<f64>,
    /// With a critic: its value of the expert's actions against the discounted value they
    /// earned, by the steps the expert still needed.
    pub critic_reach: Vec<ReachBucket>,
    /// With several samples: the mean cosine of their *average* first movement with the
    /// expert's (near 1 where `cosine` is low: the plans scatter around the expert's action).
    pub mean_action_cosine: Option<f64>,
    /// Steps compared over all episodes.
    pub compared: usize,
    /// The expert's own success on these episodes.
    pub expert_success: f64,
}

/// The critic's value of the expert's actions `n` steps before success, `n` in `first..=last`.
#[derive(Debug, Clone, Serialize)]
pub struct ReachBucket {
    /// Fewest steps to success in the bucket.
    pub first: usize,
    /// Most steps to success in the bucket.
    pub last: usize,
    /// Steps in the bucket.
    pub steps: usize,
    /// Mean `min(Q1, Q2)(s, a_expert, g)`.
    pub critic: f64,
    /// Mean `min(Q1, Q2)(s, a, g)` of a uniform random action `a` at the same states.
    pub random_action: f64,
    /// Mean `gamma^(n - 1)`, the value the critic is trained toward.
    pub earned: f64,
}

impl AgreementReport {
    /// One line for people.
    pub fn summary(&self) -> String {
        let early = self.cosine_by_step.iter().take(10).flatten().copied().collect::<Vec<_>>();
        let late = self.cosine_by_step.iter().skip(10).flatten().copied().collect::<Vec<_>>();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        format!(
            "{} ({} expert episodes, v = {}, seed {}, expert success {:.2}): first planned \
             movement against the expert's: cosine {:.2} ± {:.2} over {} steps (steps 0-9 {:.2}, \
             later {:.2}), length ratio {:.2}; steps 0-9 against the push's direction {:.2}{}{}",
            self.env,
            self.episodes,
            self.target_v,
            self.seed,
            self.expert_success,
            self.cosine,
            self.cosine_stderr,
            self.compared,
            mean(&early),
            mean(&late),
            self.length_ratio,
            self.early_toward_goal,
            self.early_toward_object
                .map_or(String::new(), |c| format!(", toward the object {c:.2}")),
            self.mean_action_cosine.map_or(String::new(), |c| format!(
                "; the average of {} plans' first movements: cosine {c:.2}",
                self.samples
            ))
        )
    }
}

/// Runs `config.episodes` episodes of `task` driven by the scripted expert, from the starts and
/// goals that [`crate::evaluate_fetch_with`] uses for `config.seed`, and asks `source` for a plan
/// (on the first `obs_dim` observation dims, at `config.target_v`) at every step before the goal
/// is reached; compares each plan's first movement with the expert's. With `samples > 1`, that
/// many plans per step and episode, each compared, and their average compared too.
pub fn expert_agreement(
    source: &dyn PlanSource,
    critic: Option<&ssd_critic::Critic>,
    obs_dim: usize,
    task: FetchTask,
    (config, samples): (FetchEvalConfig, usize),
) -> Result<AgreementReport, PlanError> {
    let samples = samples.max(1);
    let n = config.episodes;
    let (mut envs, mut experts, mut obs) = expert_episodes(task, config)?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut action_rng = ChaCha8Rng::seed_from_u64(config.seed);
    action_rng.set_stream(5);
    let mut tally = Tally::new(n, samples);
    for t in 0..MAX_EPISODE_STEPS {
        let goals: Vec<[f64; 3]> = envs.iter().map(|e| e.target()).collect();
        let actions: Vec<[f64; 4]> =
            (0..n).map(|i| experts[i].action(&obs[i], &goals[i])).collect();
        let open: Vec<usize> = (0..n)
            .filter(|&i| goal_distance(&envs[i].achieved_goal(), &goals[i]) > 0.05)
            .filter(|&i| norm(&actions[i][..3]) > LEAST_MOVEMENT)
            .collect();
        let state = |i: usize| obs[i][..obs_dim].iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let rows: Vec<usize> = open.iter().flat_map(|&i| std::iter::repeat_n(i, samples)).collect();
        let states: Vec<Vec<f32>> = rows.iter().map(|&i| state(i)).collect();
        let goal_rows: Vec<Vec<f32>> =
            rows.iter().map(|&i| goals[i].map(|x| x as f32).to_vec()).collect();
        let plans = source.plans(&states, &goal_rows, config.target_v, &mut rng)?;
        if let Some(critic) = critic {
            let s: Vec<f32> = open.iter().flat_map(|&i| state(i)).collect();
            let a: Vec<f32> = open.iter().flat_map(|&i| actions[i].map(|x| x as f32)).collect();
            let g: Vec<f32> = open.iter().flat_map(|&i| goals[i].map(|x| x as f32)).collect();
            let q = critic.value(&s, &a, &g)?;
            // The same states and goals with a uniform random action instead: how much the
            // critic's value (the model's condition) says about the action itself.
            let random: Vec<f32> =
                (0..a.len()).map(|_| action_rng.random_range(-1.0..=1.0)).collect();
            let q_random = critic.value(&s, &random, &g)?;
            for ((&i, q), r) in open.iter().zip(q).zip(q_random) {
                tally.valued[i].push((t, q as f64, r as f64));
            }
        }
        let mut step = Vec::with_capacity(open.len());
        for (&i, plans) in open.iter().zip(plans.chunks(samples)) {
            let ag = envs[i].achieved_goal();
            let to_goal: Vec<f64> = (0..3).map(|j| goals[i][j] - ag[j]).collect();
            let grip = envs[i].gripper_pos();
            let to_object: Vec<f64> = (0..3).map(|j| ag[j] - grip[j]).collect();
            let directions = (&actions[i][..3], &to_goal[..], &to_object[..]);
            step.extend(tally.record(i, t, plans, directions));
        }
        tally
            .by_step
            .push((!step.is_empty()).then(|| step.iter().sum::<f64>() / step.len() as f64));
        for i in 0..n {
            obs[i] = envs[i].step(&actions[i])?.observation;
            if tally.succeeded[i].is_none() && envs[i].is_success() {
                tally.succeeded[i] = Some(t);
            }
        }
    }
    let gamma = critic.map_or(0.98, |c| c.config().gamma);
    let successes: Vec<f64> = envs.iter().map(|e| f64::from(u8::from(e.is_success()))).collect();
    Ok(tally.report(task, config, gamma, mean_and_stderr(&successes).0))
}

/// Environments, their experts and their current observations.
type Episodes = (Vec<FetchEnv>, Vec<FetchExpert>, Vec<Vec<f64>>);

/// The episodes of `config` (the evaluation's starts and goals) with their experts, and their
/// first observations; Slide's expert gets its strike planned first, as for the datasets.
fn expert_episodes(task: FetchTask, config: FetchEvalConfig) -> Result<Episodes, PlanError> {
    let (mut envs, mut experts, mut obs) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..config.episodes {
        let mut env = FetchEnv::new(task)?;
        env.reset(episode_seed(config.seed, i));
        let mut expert = FetchExpert::new(task);
        let object_xy = env.object_pos().map(|p| [p[0], p[1]]);
        let goal = env.target();
        if let (FetchTask::Slide, Some(xy)) = (task, object_xy) {
            expert
                .set_slide_strike(plan_slide_strike(&mut env, xy, goal, MAX_EPISODE_STEPS)?.strike);
        }
        obs.push(env.reset_to(object_xy, goal)?);
        envs.push(env);
        experts.push(expert);
    }
    Ok((envs, experts, obs))
}

/// What [`expert_agreement`] gathers step by step.
struct Tally {
    samples: usize,
    per_episode: Vec<Vec<f64>>,
    by_step: Vec<Option<f64>>,
    ratios: Vec<f64>,
    mean_cosines: Vec<f64>,
    toward_goal: Vec<f64>,
    toward_object: Vec<f64>,
    /// Per episode: the critic's value of each compared step, and the step it succeeded at.
    valued: Vec<Vec<(usize, f64, f64)>>,
    succeeded: Vec<Option<usize>>,
}

impl Tally {
    fn new(n: usize, samples: usize) -> Self {
        Tally {
            samples,
            per_episode: vec![Vec::new(); n],
            by_step: Vec::with_capacity(MAX_EPISODE_STEPS),
            ratios: Vec::new(),
            mean_cosines: Vec::new(),
            toward_goal: Vec::new(),
            toward_object: Vec::new(),
            valued: vec![Vec::new(); n],
            succeeded: vec![None; n],
        }
    }

    /// Episode `i`'s plans at step `t` against the expert's movement, the direction from the
    /// achieved goal to the goal and the one from the gripper to the object; returns the
    /// plans' cosines with the expert's movement.
    fn record(
        &mut self,
        i: usize,
        t: usize,
        plans: &[crate::lockstep::Plan],
        (expert, to_goal, to_object): (&[f64], &[f64], &[f64]),
    ) -> Vec<f64> {
        let cosine = |v: &[f64], d: &[f64]| dot(v, d) / (norm(v).max(1e-9) * norm(d));
        let mut average = [0.0f64; 3];
        let mut cosines = Vec::with_capacity(plans.len());
        for plan in plans {
            let planned: Vec<f64> = plan.actions[..3].iter().map(|&a| a as f64).collect();
            if t < 10 {
                self.toward_goal.push(cosine(&planned, to_goal));
                if norm(to_object) > 1e-6 {
                    self.toward_object.push(cosine(&planned, to_object));
                }
            }
            (0..3).for_each(|j| average[j] += planned[j] / self.samples as f64);
            self.ratios.push(norm(&planned) / norm(expert));
            cosines.push(cosine(&planned, expert));
        }
        self.per_episode[i].extend(&cosines);
        self.mean_cosines.push(cosine(&average, expert));
        cosines
    }

    fn report(
        self,
        task: FetchTask,
        config: FetchEvalConfig,
        gamma: f64,
        expert_success: f64,
    ) -> AgreementReport {
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
        let means: Vec<f64> =
            self.per_episode.iter().filter(|c| !c.is_empty()).map(|c| mean(c)).collect();
        let compared = self.per_episode.iter().map(Vec::len).sum();
        let all: f64 = self.per_episode.iter().flatten().sum();
        AgreementReport {
            env: task.name().to_string(),
            episodes: config.episodes,
            target_v: config.target_v,
            seed: config.seed,
            cosine: all / (compared as f64).max(1.0),
            cosine_stderr: mean_and_stderr(&means).1,
            length_ratio: mean(&self.ratios),
            samples: self.samples,
            critic_reach: reach_buckets(&self.valued, &self.succeeded, gamma),
            early_toward_goal: mean(&self.toward_goal),
            early_toward_object: (!self.toward_object.is_empty())
                .then(|| mean(&self.toward_object)),
            mean_action_cosine: (self.samples > 1).then(|| mean(&self.mean_cosines)),
            cosine_by_step: self.by_step,
            compared,
            expert_success,
        }
    }
}

/// The critic's values grouped by the steps the expert still needed (`succeeded[i]` the step
/// whose action reached the goal): `n = success - t + 1` actions, earning `gamma^(n - 1)`.
fn reach_buckets(
    valued: &[Vec<(usize, f64, f64)>],
    succeeded: &[Option<usize>],
    gamma: f64,
) -> Vec<ReachBucket> {
    let bounds = [(1, 5), (6, 10), (11, 15), (16, 20), (21, 30), (31, 50)];
    bounds
        .iter()
        .filter_map(|&(first, last)| {
            let rows: Vec<(f64, f64, f64)> = valued
                .iter()
                .zip(succeeded)
                .filter_map(|(v, s)| Some((v, (*s)?)))
                .flat_map(|(v, s)| {
                    v.iter()
                        .filter(move |(t, ..)| *t <= s)
                        .map(move |(t, q, r)| (s - t + 1, *q, *r))
                })
                .filter(|(steps, ..)| (first..=last).contains(steps))
                .map(|(steps, q, r)| (q, r, gamma.powi(steps as i32 - 1)))
                .collect();
            let mean = |f: fn(&(f64, f64, f64)) -> f64| {
                rows.iter().map(f).sum::<f64>() / rows.len() as f64
            };
            (!rows.is_empty()).then(|| ReachBucket {
                first,
                last,
                steps: rows.len(),
                critic: mean(|r| r.0),
                random_action: mean(|r| r.1),
                earned: mean(|r| r.2),
            })
        })
        .collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}
