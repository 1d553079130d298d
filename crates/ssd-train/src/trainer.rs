//! The outer training loop: sample, update, log; every N iterations checkpoint.

use std::io::Write;
use std::time::Instant;

use ssd_data::WindowSampler;
use ssd_model::TrajectoryShape;

use crate::algorithm::{Ssd, StepMetrics};
use crate::config::ExperimentConfig;
use crate::datasets::PreparedData;
use crate::error::TrainError;
use crate::run::{CheckpointState, RunDir, load_checkpoint};

/// Checkpoints kept in a run folder (the newest ones).
pub const KEEP_CHECKPOINTS: usize = 3;

/// How a training run ended.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// Iterations done in total (including those before a resume).
    pub steps: usize,
    /// Iterations done by this call.
    pub new_steps: usize,
    /// Wall-clock seconds of this call's iterations.
    pub seconds: f64,
    /// Wall-clock seconds of all the run's iterations, over every resume (`None` where the
    /// checkpoint it resumed from did not record them).
    pub total_seconds: Option<f64>,
    /// The last metrics.
    pub last: Option<StepMetrics>,
    /// Whether `on_step` stopped the run before `config.train.steps` (after a checkpoint of the
    /// last iteration, which `--resume` continues).
    pub stopped: bool,
}

impl TrainSummary {
    /// The summary in a line, for the run folder `run`: iterations, speed, last metrics.
    pub fn line(&self, run: &std::path::Path) -> String {
        let last = self.last.as_ref().and_then(|m| serde_json::to_string(m).ok());
        format!(
            "{} iterations in {} ({} new in {:.1} s, {:.2} it/s); last: {}",
            self.steps,
            run.display(),
            self.new_steps,
            self.seconds,
            self.new_steps as f64 / self.seconds.max(1e-9),
            last.unwrap_or_default(),
        )
    }
}

/// The shape of the trajectories of `prepared` under `config`.
pub fn trajectory_shape(config: &ExperimentConfig, prepared: &PreparedData) -> TrajectoryShape {
    TrajectoryShape {
        obs_dim: prepared.store.obs_dim(),
        action_dim: prepared.store.act_dim(),
        goal_dim: prepared.store.goal_map().goal_dim(),
        horizon: config.sampler.horizon,
    }
}

/// Trains `config` on `prepared` in `run`, from scratch or (with `resume`) from the run's last
/// checkpoint, up to `config.train.steps` iterations. `on_step` sees every iteration's metrics
/// (for a progress bar); when it breaks, the run checkpoints that iteration and stops (a
/// preempted job's SIGTERM). A metrics line per `log_every` iterations goes to `metrics.jsonl`,
/// a checkpoint per `checkpoint_every` and one at the end.
pub fn train(
    config: &ExperimentConfig,
    prepared: &PreparedData,
    run: &RunDir,
    resume: bool,
    mut on_step: impl FnMut(&StepMetrics) -> std::ops::ControlFlow<()>,
) -> Result<TrainSummary, TrainError> {
    let device = config.train.backend.device()?;
    let sampler = WindowSampler::new(&prepared.store, config.sampler.clone()).map_err(|e| {
        TrainError::Run { path: run.root().to_path_buf(), message: format!("sampler: {e}") }
    })?;
    // The training time before this call: that of the checkpoint it resumes from.
    let before = match run.latest_checkpoint()? {
        Some(dir) if resume => CheckpointState::read(&dir)?.train_seconds,
        _ => Some(0.0),
    };
    let mut ssd = start_or_resume(config, prepared, run, resume, &device)?;
    let mut metrics = MetricsLog::open(run, resume.then_some(ssd.step))?;
    let (start_step, started) = (ssd.step, Instant::now());
    let (mut last, mut follower, mut stopped) = (None, None, false);
    while ssd.step < config.train.steps {
        let m = ssd.train_step(&sampler)?;
        let stop = on_step(&m).is_break();
        if m.step.is_multiple_of(config.train.log_every) {
            // The mean rate since this call began (a resumed run: since its resume).
            let rate = (m.step - start_step) as f64 / started.elapsed().as_secs_f64().max(1e-9);
            metrics.write(serde_json::json!({ "metrics": m, "steps_per_s": rate }))?;
        }
        if config.eval.every > 0 && m.step.is_multiple_of(config.eval.every) {
            let env = config.env_kind();
            if follower.is_none() && matches!(env, crate::config::EnvKind::Maze2d(_)) {
                follower =
                    Some(crate::eval::follower_from_config(config, Some(prepared), &device)?);
            }
            let reports = evaluate_during_training(&ssd, config, env, follower.as_ref())?;
            for (summary, _) in &reports {
                tracing::info!("iteration {}: {summary}", m.step);
            }
            let reports: Vec<serde_json::Value> = reports.into_iter().map(|(_, r)| r).collect();
            metrics.write(serde_json::json!({ "eval": { "step": m.step, "reports": reports } }))?;
        }
        let end = m.step == config.train.steps;
        if m.step.is_multiple_of(config.train.checkpoint_every) || end || stop {
            // Metrics up to here are on disk before the checkpoint that covers them.
            metrics.flush();
            let seconds = before.map(|b| b + started.elapsed().as_secs_f64());
            run.save_checkpoint(&ssd, seconds)?;
            run.prune_checkpoints(KEEP_CHECKPOINTS)?;
        }
        last = Some(m);
        if stop && !end {
            stopped = true;
            break;
        }
    }
    let (steps, seconds) = (ssd.step, started.elapsed().as_secs_f64());
    let total_seconds = before.map(|b| b + seconds);
    let new_steps = steps - start_step;
    Ok(TrainSummary { steps, new_steps, seconds, total_seconds, last, stopped })
}

/// A fresh [`Ssd`] for a run without checkpoints, or (with `resume`) the run's last checkpoint
/// when the run was started with the same config up to its number of iterations and its
/// evaluation settings; the config is saved into the run either way.
fn start_or_resume(
    config: &ExperimentConfig,
    prepared: &PreparedData,
    run: &RunDir,
    resume: bool,
    device: &burn::tensor::Device,
) -> Result<Ssd, TrainError> {
    let shape = trajectory_shape(config, prepared);
    let saved_config = run.config_path();
    let save_config = || {
        std::fs::write(&saved_config, config.to_toml())
            .map_err(|e| TrainError::Run { path: saved_config.clone(), message: e.to_string() })
    };
    match (resume, run.latest_checkpoint()?) {
        (true, Some(dir)) => {
            // Only the number of iterations and the settings that never touch the trained
            // weights (evaluation, a cluster's resources) may change on resume.
            let saved = std::fs::read_to_string(&saved_config).unwrap_or_default();
            let differences = match ExperimentConfig::parse(&saved, &saved_config) {
                Ok(mut saved) => {
                    saved.train.steps = config.train.steps;
                    saved.training_differences(config)
                }
                Err(e) => vec![format!("its config.toml does not parse: {e}")],
            };
            if !differences.is_empty() {
                return Err(TrainError::Run {
                    path: saved_config,
                    message: format!(
                        "the run was started with another config ({}); resume with the same \
                         profile and --set flags, or start a new run with --name",
                        differences.join(", ")
                    ),
                });
            }
            tracing::info!("resuming from {}", dir.display());
            save_config()?;
            load_checkpoint(&dir, config, shape, device)
        }
        (false, Some(dir)) => Err(TrainError::Run {
            path: run.root().to_path_buf(),
            message: format!(
                "the run already has checkpoints (latest {}); pass --resume to continue it, or \
                 --name for a new run",
                dir.display()
            ),
        }),
        (_, None) => {
            save_config()?;
            if run.metrics_path().exists() {
                std::fs::remove_file(run.metrics_path()).ok(); // from a run that never checkpointed
            }
            Ssd::new(config, shape, prepared.normalizers(), device)
        }
    }
}

/// A run's `metrics.jsonl`, appended to one JSON line at a time.
struct MetricsLog {
    path: std::path::PathBuf,
    file: std::fs::File,
}

impl MetricsLog {
    /// Opens the run's metrics file for appending, first dropping the lines after iteration
    /// `resumed_at` (a resumed run's file then reads as an uninterrupted one's).
    fn open(run: &RunDir, resumed_at: Option<usize>) -> Result<Self, TrainError> {
        let path = run.metrics_path();
        if let Some(step) = resumed_at {
            keep_metrics_up_to(&path, step)?;
        }
        let file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| TrainError::Run { path: path.clone(), message: e.to_string() })?;
        Ok(MetricsLog { path, file })
    }

    fn write(&mut self, line: serde_json::Value) -> Result<(), TrainError> {
        writeln!(self.file, "{line}")
            .map_err(|e| TrainError::Run { path: self.path.clone(), message: e.to_string() })
    }

    fn flush(&mut self) {
        self.file.flush().ok();
    }
}

/// The evaluation of the end of training on the EMA network (Maze2D: both protocols; Fetch:
/// the task), as (summary line, JSON report) pairs.
fn evaluate_during_training(
    ssd: &Ssd,
    config: &ExperimentConfig,
    env: crate::config::EnvKind,
    follower: Option<&crate::eval::Follower>,
) -> Result<Vec<(String, serde_json::Value)>, TrainError> {
    use crate::config::EnvKind;
    let shape = *ssd.diffusion.shape();
    let replan_every = config.eval.replan_every(env, shape.horizon);
    let candidates = config.eval.plan_candidates.unwrap_or(1);
    let planner = ssd_plan::Planner::new(ssd.ema.model(), &ssd.diffusion, &ssd.normalizers)
        .with_slices(config.eval.data_parallel)
        .with_candidates(candidates, Some(&ssd.critic))?
        .with_choice_step(config.eval.candidate_step);
    match env {
        EnvKind::Maze2d(layout) => {
            let follower = follower.expect("a follower is fitted for Maze2D");
            let planner = match config.eval.guide {
                Some(guide) => planner.with_guide(guide, &ssd.critic),
                None => planner,
            };
            [ssd_env::MazeTask::SingleGoal, ssd_env::MazeTask::MultiGoal]
                .into_iter()
                .map(|task| {
                    let eval = crate::eval::EvalConfig {
                        episodes: config.eval.every_episodes.unwrap_or(config.eval.episodes),
                        target_v: config.eval.target_v,
                        replan_every,
                        task,
                        seed: config.train.seed,
                    };
                    let r = crate::eval::evaluate_maze2d(&planner, layout, eval, follower)?;
                    Ok((r.summary(), to_json(&r)))
                })
                .collect()
        }
        EnvKind::Fetch(task) => {
            let eval = crate::eval::FetchEvalConfig {
                episodes: config.eval.every_episodes.unwrap_or(config.eval.episodes),
                target_v: config.eval.target_v,
                replan_every,
                seed: config.train.seed,
            };
            let r = crate::eval::evaluate_fetch(&planner, task, eval)?;
            Ok(vec![(r.summary(), to_json(&r))])
        }
    }
}

fn to_json(report: &impl serde::Serialize) -> serde_json::Value {
    serde_json::to_value(report).expect("plain data serialises")
}

/// Drops the metrics lines of iterations after `step` (logged after the checkpoint a run resumes
/// from), so a resumed run's file reads as an uninterrupted one's.
fn keep_metrics_up_to(path: &std::path::Path, step: usize) -> Result<(), TrainError> {
    let Ok(text) = std::fs::read_to_string(path) else { return Ok(()) };
    let kept: String = text
        .lines()
        .filter(|line| {
            serde_json::from_str::<serde_json::Value>(line)
                .ok()
                .and_then(|v| v["metrics"]["step"].as_u64().or(v["eval"]["step"].as_u64()))
                .is_some_and(|s| s as usize <= step)
        })
        .map(|line| format!("{line}\n"))
        .collect();
    let tmp = path.with_extension("jsonl.tmp");
    std::fs::write(&tmp, kept)
        .and_then(|_| std::fs::rename(&tmp, path))
        .map_err(|e| TrainError::Run { path: path.to_path_buf(), message: e.to_string() })
}
