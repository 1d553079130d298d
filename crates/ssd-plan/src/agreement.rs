//! How a plan source acts where acting well matters: the scripted expert (the one that made the
//! datasets' expert episodes) drives Fetch episodes, and at each of its steps the source is
//! asked for a plan from the same state and goal. The cosine between the plan's first
//! movement (the action's xyz) and the expert's says whether the source's first actions point
//! where a competent policy's do, step by step through reaching, pushing or lifting; a source
//! whose episodes fail at random-action level while its cosine is near 0 is not steering.

use rand::SeedableRng;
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
    /// Steps compared over all episodes.
    pub compared: usize,
    /// The expert's own success on these episodes.
    pub expert_success: f64,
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
             later {:.2}), length ratio {:.2}",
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
            self.length_ratio
        )
    }
}

/// Runs `config.episodes` episodes of `task` driven by the scripted expert, from the starts and
/// goals that [`crate::evaluate_fetch_with`] uses for `config.seed`, and asks `source` for a plan
/// (on the first `obs_dim` observation dims, at `config.target_v`) at every step before the goal
/// is reached; compares each plan's first movement with the expert's.
pub fn expert_agreement(
    source: &dyn PlanSource,
    obs_dim: usize,
    task: FetchTask,
    config: FetchEvalConfig,
) -> Result<AgreementReport, PlanError> {
    let n = config.episodes;
    let (mut envs, mut experts, mut obs) = (Vec::new(), Vec::new(), Vec::new());
    for i in 0..n {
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
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut per_episode = vec![Vec::new(); n];
    let (mut by_step, mut ratios) = (Vec::with_capacity(MAX_EPISODE_STEPS), Vec::new());
    for _ in 0..MAX_EPISODE_STEPS {
        let goals: Vec<[f64; 3]> = envs.iter().map(|e| e.target()).collect();
        let actions: Vec<[f64; 4]> =
            (0..n).map(|i| experts[i].action(&obs[i], &goals[i])).collect();
        let open: Vec<usize> = (0..n)
            .filter(|&i| goal_distance(&envs[i].achieved_goal(), &goals[i]) > 0.05)
            .filter(|&i| norm(&actions[i][..3]) > LEAST_MOVEMENT)
            .collect();
        let states: Vec<Vec<f32>> =
            open.iter().map(|&i| obs[i][..obs_dim].iter().map(|&x| x as f32).collect()).collect();
        let goal_rows: Vec<Vec<f32>> =
            open.iter().map(|&i| goals[i].map(|x| x as f32).to_vec()).collect();
        let plans = source.plans(&states, &goal_rows, config.target_v, &mut rng)?;
        let mut step = Vec::with_capacity(open.len());
        for (&i, plan) in open.iter().zip(&plans) {
            let planned: Vec<f64> = plan.actions[..3].iter().map(|&a| a as f64).collect();
            let expert = &actions[i][..3];
            let cos = dot(&planned, expert) / (norm(&planned).max(1e-9) * norm(expert));
            ratios.push(norm(&planned) / norm(expert));
            per_episode[i].push(cos);
            step.push(cos);
        }
        by_step.push((!step.is_empty()).then(|| step.iter().sum::<f64>() / step.len() as f64));
        for i in 0..n {
            obs[i] = envs[i].step(&actions[i])?.observation;
        }
    }
    let means: Vec<f64> = per_episode
        .iter()
        .filter(|c| !c.is_empty())
        .map(|c| c.iter().sum::<f64>() / c.len() as f64)
        .collect();
    let compared = per_episode.iter().map(Vec::len).sum();
    let all: f64 = per_episode.iter().flatten().sum();
    let (_, cosine_stderr) = mean_and_stderr(&means);
    let successes: Vec<f64> = envs.iter().map(|e| f64::from(u8::from(e.is_success()))).collect();
    Ok(AgreementReport {
        env: task.name().to_string(),
        episodes: n,
        target_v: config.target_v,
        seed: config.seed,
        cosine: all / (compared as f64).max(1.0),
        cosine_stderr,
        cosine_by_step: by_step,
        length_ratio: ratios.iter().sum::<f64>() / ratios.len().max(1) as f64,
        compared,
        expert_success: mean_and_stderr(&successes).0,
    })
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}
