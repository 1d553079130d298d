//! Evaluating a run's checkpoints: a checkpoint folder loaded into a [`ssd_plan::Planner`] with
//! the config's follower and critic, the planner's batched evaluations (in `ssd-plan`), and
//! reports written into the run folder.

use serde::Serialize;
use ssd_env::{MazeLayout, MazeTask};
use ssd_model::{ConditionPromptedUnet, Diffusion};
use ssd_plan::{InverseDynamics, Planner};

pub use ssd_plan::{
    EvalConfig, EvalReport, FetchEvalConfig, FetchEvalReport, Follower, SampledPlan,
    evaluate_fetch, evaluate_maze2d, mean_and_stderr, sample_first_plans, waypoint_action,
};

use crate::algorithm::Normalizers;
use crate::config::{EnvKind, ExperimentConfig, FollowerKind};
use crate::datasets::PreparedData;
use crate::error::TrainError;
use crate::run::CheckpointState;

/// The follower `config.eval.follower` names; an inverse dynamics model is fitted on `prepared`
/// (the config's dataset is read and prepared when it is None).
pub fn follower_from_config(
    config: &ExperimentConfig,
    prepared: Option<&PreparedData>,
    device: &burn::tensor::Device,
) -> Result<Follower, TrainError> {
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
    candidate_step: Option<usize>,
    slices: usize,
    guide: Option<ssd_model::ClassifierGuide>,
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
        let follower = follower_from_config(config, None, &device)?;
        let candidates = config.eval.plan_candidates.unwrap_or(1).max(1);
        let guide = config.eval.guide;
        let critic = (candidates > 1 || guide.is_some())
            .then(|| crate::run::load_critic(checkpoint, config, shape, &device))
            .transpose()?;
        let replan_every = config.eval.replan_every(EnvKind::Maze2d(layout), shape.horizon);
        Ok(MazePlanner {
            model,
            diffusion,
            normalizers,
            follower,
            critic,
            layout,
            candidates,
            candidate_step: config.eval.candidate_step,
            slices: config.eval.data_parallel,
            guide,
            replan_every,
        })
    }

    /// The checkpoint's planner, with its candidates, data-parallel slices and guide.
    pub fn planner(&self) -> Result<Planner<'_>, TrainError> {
        let planner = Planner::new(&self.model, &self.diffusion, &self.normalizers)
            .with_candidates(self.candidates, self.critic.as_ref())?
            .with_choice_step(self.candidate_step)
            .with_slices(self.slices);
        Ok(self.guided(planner))
    }

    /// `planner` with the config's guide, if it has one.
    fn guided<'p>(&'p self, planner: Planner<'p>) -> Planner<'p> {
        match (self.guide, &self.critic) {
            (Some(guide), Some(critic)) => planner.with_guide(guide, critic),
            _ => planner,
        }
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
        let planner = self.planner()?;
        tasks
            .iter()
            .map(|&task| {
                let replan_every = replan_every.max(1);
                let eval = EvalConfig { episodes, target_v, replan_every, task, seed };
                Ok(evaluate_maze2d(&planner, self.layout, eval, &self.follower)?)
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
        let planner = self.guided(Planner::new(&self.model, &self.diffusion, &self.normalizers));
        Ok(sample_first_plans(&planner, (self.layout, task), episodes, target_v, seed)?)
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
    let device = config.train.backend.device()?;
    let (model, _) = ConditionPromptedUnet::load(&checkpoint.join("ema.safetensors"), &device)?;
    let sampling = match config.eval.noise_scale {
        Some(scale) => ssd_model::DiffusionConfig {
            init_noise_scale: scale,
            step_noise_scale: scale,
            ..config.diffusion.clone()
        },
        None => config.diffusion.clone(),
    };
    let diffusion = Diffusion::new(sampling, model.shape())?;
    Ok((model, diffusion, normalizers, device))
}

/// Evaluates the planning network of the checkpoint folder `checkpoint` of a Fetch run of
/// `config` on `task`, with `episodes` episodes, the target value `target_v` (None: the
/// config's) and `replan_every` (None: the config's, by default 1), choosing among the
/// config's `eval.plan_candidates` by its critic. [`write_reports`] saves the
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
    let (model, diffusion, normalizers, device) = load_planner(checkpoint, config)?;
    let horizon = model.shape().horizon;
    let candidates = config.eval.plan_candidates.unwrap_or(1).max(1);
    let critic = (candidates > 1)
        .then(|| crate::run::load_critic(checkpoint, config, model.shape(), &device))
        .transpose()?;
    let eval = FetchEvalConfig {
        episodes,
        target_v: target_v.unwrap_or(config.eval.target_v),
        replan_every: replan_every
            .unwrap_or(config.eval.replan_every(EnvKind::Fetch(task), horizon))
            .max(1),
        seed,
    };
    let planner = Planner::new(&model, &diffusion, &normalizers)
        .with_candidates(candidates, critic.as_ref())?
        .with_choice_step(config.eval.candidate_step)
        .with_slices(config.eval.data_parallel);
    Ok(evaluate_fetch(&planner, task, eval)?)
}

/// The reports of one evaluation of a checkpoint: Maze2D's protocols or Fetch's task.
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum Reports {
    /// One report per Maze2D protocol evaluated.
    Maze(Vec<EvalReport>),
    /// The Fetch task's report (written as a one-element list, like the Maze2D ones).
    Fetch([FetchEvalReport; 1]),
}

impl Reports {
    /// One line per report, for people.
    pub fn summaries(&self) -> Vec<String> {
        match self {
            Reports::Maze(reports) => reports.iter().map(EvalReport::summary).collect(),
            Reports::Fetch([report]) => vec![report.summary()],
        }
    }
}

/// Evaluates the checkpoint folder `checkpoint` of a run of `config` under its environment's
/// protocols (Maze2D: `tasks`, both when empty; Fetch: its task, where `tasks` must be empty),
/// `episodes` episodes each, at `target_v` and `replan_every` (None: the config's), seeded by
/// `seed`. [`write_reports`] saves the result.
pub fn evaluate_run_checkpoint(
    checkpoint: &std::path::Path,
    config: &ExperimentConfig,
    tasks: &[MazeTask],
    episodes: usize,
    (target_v, replan_every): (Option<f32>, Option<usize>),
    seed: u64,
) -> Result<Reports, TrainError> {
    match config.env_kind() {
        EnvKind::Maze2d(_) => {
            let both = [MazeTask::SingleGoal, MazeTask::MultiGoal];
            let tasks = if tasks.is_empty() { &both[..] } else { tasks };
            let reports = evaluate_checkpoint(
                checkpoint,
                config,
                tasks,
                episodes,
                target_v,
                replan_every,
                seed,
            )?;
            Ok(Reports::Maze(reports))
        }
        EnvKind::Fetch(task) if tasks.is_empty() => {
            let report = evaluate_fetch_checkpoint(
                checkpoint,
                config,
                task,
                episodes,
                target_v,
                replan_every,
                seed,
            )?;
            Ok(Reports::Fetch([report]))
        }
        EnvKind::Fetch(task) => Err(TrainError::Config {
            path: checkpoint.into(),
            message: format!("single-task and Multi2D are the Maze2D protocols; {task} has one"),
        }),
    }
}
