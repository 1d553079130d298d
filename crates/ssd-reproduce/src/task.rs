//! One task of the grid: a run trained (resuming its last checkpoint), evaluated at the config's
//! target value, over the paper's target values and (where it plans with several candidates)
//! with one plan, and recorded. Evaluations already on disk are reused, so a task can be run
//! again after any failure.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use ssd_baselines::iql::{IqlConfig, run_maze_iql};
use ssd_baselines::train::run_fetch;
use ssd_baselines::{FetchConfig, FetchMethod};
use ssd_env::MazeTask;
use ssd_plan::FetchEvalConfig;
use ssd_train::config::{EnvKind, ExperimentConfig};
use ssd_train::eval::{MazePlanner, evaluate_fetch_checkpoint, write_reports};
use ssd_train::experiment;
use ssd_train::progress::Progress;
use ssd_train::run::RunDir;

use crate::error::ReproduceError;
use crate::grid::{
    Grid, Method, RunRecord, RunSpec, SweepPoint, fetch_point, maze_point, sweep_values,
};

/// One evaluation's file: its metrics and the full reports.
#[derive(serde::Serialize, serde::Deserialize)]
struct EvalFile {
    point: SweepPoint,
    reports: serde_json::Value,
}

/// Generates the datasets `pending` runs need and lack (before any task starts, so that
/// parallel tasks never write the same file).
pub fn prepare_datasets(
    grid: &Grid,
    pending: &[RunSpec],
    progress: &dyn Progress,
) -> Result<(), ReproduceError> {
    let mut done = std::collections::BTreeSet::new();
    for spec in pending {
        if !done.insert(spec.experiment.clone()) {
            continue;
        }
        let config = grid.config(spec)?;
        if !config.dataset.path.exists() {
            tracing::info!("reproduce-tables: generating {}", config.dataset.path.display());
            experiment::prepare_dataset(&config, &spec.config_path, progress)?;
        }
    }
    Ok(())
}

/// [`run_task`] for run `index` of the grid (a Slurm array task's index).
pub fn run_task_at(
    grid: &Grid,
    index: usize,
    (holder, stop): (&str, &AtomicBool),
    progress: &dyn Progress,
) -> Result<(), ReproduceError> {
    let runs = grid.runs()?;
    let spec = runs.get(index).ok_or_else(|| ReproduceError::NoSuchTask {
        index,
        runs: runs.len(),
        grid: grid.describe(),
    })?;
    run_task(grid, spec, (holder, stop), progress)
}

/// Trains `spec`'s run (resuming it), evaluates it and writes its record. `stop` checkpoints
/// and stops the training between iterations, or the evaluations between two of them (those
/// done are kept and reused when the task runs again); `holder` names this process in the run folder's lock.
/// A complete run is left as it is.
pub fn run_task(
    grid: &Grid,
    spec: &RunSpec,
    (holder, stop): (&str, &AtomicBool),
    progress: &dyn Progress,
) -> Result<(), ReproduceError> {
    let config = grid.config(spec)?;
    if let Some(mut record) = spec.record()? {
        // A record from before the one-plan evaluation existed gets it now.
        if record.one_plan.is_none()
            && spec.method == Method::Ssd
            && let Some(point) = one_plan_point(spec, &config, stop)?
        {
            record.one_plan = Some(point);
            write_reports(&spec.record_path(), &record)?;
        }
        tracing::info!("{} is complete", spec.dir.display());
        return Ok(());
    }
    match spec.method {
        Method::Fetch(method) => {
            return run_fetch_task(grid, spec, (method, &config), holder, progress);
        }
        Method::Iql => return run_iql_task(grid, spec, &config, holder, progress),
        Method::Ssd | Method::Diffuser | Method::DiffuserHer | Method::DiffuserAm | Method::Dd => {}
    }
    let started = Instant::now();
    let training =
        |source| ReproduceError::Training { run: spec.dir.clone(), source: Box::new(source) };
    let prepared =
        experiment::prepare_dataset(&config, &spec.config_path, progress).map_err(training)?;
    let run = RunDir::create(&spec.dir)?;
    let writer = run.lock(holder)?;
    experiment::train(&config, &prepared, (&run, true), stop, progress).map_err(training)?;
    drop(prepared);
    let train_seconds = started.elapsed().as_secs_f64();
    let started = Instant::now();
    let (main, sweep) = evaluate(grid, spec, (&config, &run), stop)?;
    let record = RunRecord {
        experiment: spec.experiment.clone(),
        method: spec.method.name().into(),
        seed: spec.seed,
        profile: grid.profile.clone(),
        steps: config.train.steps,
        main,
        episodes: config.eval.episodes,
        sweep,
        one_plan: one_plan_point(spec, &config, stop)?,
        train_seconds,
        eval_seconds: started.elapsed().as_secs_f64(),
    };
    write_reports(&spec.record_path(), &record)?;
    drop(writer);
    tracing::info!("{} is complete", spec.dir.display());
    Ok(())
}

/// A Fetch baseline's run: trained on the experiment's dataset with the profile's settings
/// ([`FetchConfig::for_profile`]), evaluated on the run's seed with the config's episodes, its
/// whole outcome written to `fetch-run.json` and its record; redone from the start when it was
/// interrupted (minutes of work, not resumable).
fn run_fetch_task(
    grid: &Grid,
    spec: &RunSpec,
    (method, config): (FetchMethod, &ExperimentConfig),
    holder: &str,
    progress: &dyn Progress,
) -> Result<(), ReproduceError> {
    let EnvKind::Fetch(task) = config.env else {
        unreachable!("the grid runs Fetch methods on Fetch experiments only")
    };
    let baseline = |source| ReproduceError::Baseline { run: spec.dir.clone(), source };
    let run = RunDir::create(&spec.dir)?;
    let writer = run.lock(holder)?;
    let settings =
        FetchConfig { seed: spec.seed, ..FetchConfig::for_profile(method, &grid.profile) };
    let episodes = config.eval.episodes;
    let eval = FetchEvalConfig { episodes, target_v: 1.0, replan_every: 1, seed: spec.seed };
    let started = Instant::now();
    let what = format!("{method} {} seed {}", spec.experiment, spec.seed);
    let outcome = run_fetch(
        &config.dataset.path,
        task,
        (&settings, eval),
        on_updates(progress, &what, settings.updates),
    );
    progress.end();
    let outcome = outcome.map_err(baseline)?;
    tracing::info!("{}", outcome.summary());
    write_reports(&spec.dir.join("fetch-run.json"), &outcome)?;
    let seconds = (outcome.train_seconds, started.elapsed().as_secs_f64() - outcome.train_seconds);
    let main = fetch_point(1.0, &outcome.eval);
    write_one_shot_record(grid, spec, (settings.updates, main, episodes), seconds)?;
    drop(writer);
    Ok(())
}

/// IQL's run on a Maze2D experiment: trained on the experiment's episodes with the profile's
/// settings ([`IqlConfig::for_profile`]), evaluated under both protocols on the run's seed with
/// the config's episodes, its outcome written to `iql-run.json` and its record; like a Fetch
/// baseline's, redone from the start when it was interrupted.
fn run_iql_task(
    grid: &Grid,
    spec: &RunSpec,
    config: &ExperimentConfig,
    holder: &str,
    progress: &dyn Progress,
) -> Result<(), ReproduceError> {
    let EnvKind::Maze2d(layout) = config.env else {
        unreachable!("the grid runs IQL on Maze2D experiments only")
    };
    let baseline = |source| ReproduceError::Baseline { run: spec.dir.clone(), source };
    let training =
        |source| ReproduceError::Training { run: spec.dir.clone(), source: Box::new(source) };
    let prepared =
        experiment::prepare_dataset(config, &spec.config_path, progress).map_err(training)?;
    let run = RunDir::create(&spec.dir)?;
    let writer = run.lock(holder)?;
    let settings = IqlConfig { seed: spec.seed, ..IqlConfig::for_profile(&grid.profile) };
    let episodes = config.eval.episodes;
    let started = Instant::now();
    let what = format!("iql {} seed {}", spec.experiment, spec.seed);
    let updates = on_updates(progress, &what, settings.updates);
    let outcome = run_maze_iql(&prepared.store, layout, (&settings, episodes, spec.seed), updates);
    progress.end();
    let outcome = outcome.map_err(baseline)?;
    for r in &outcome.reports {
        tracing::info!("iql: {}", r.summary());
    }
    write_reports(&spec.dir.join("iql-run.json"), &outcome)?;
    let seconds = (outcome.train_seconds, started.elapsed().as_secs_f64() - outcome.train_seconds);
    let main = maze_point(1.0, &outcome.reports);
    write_one_shot_record(grid, spec, (settings.updates, main, episodes), seconds)?;
    drop(writer);
    Ok(())
}

/// Begins `progress` over `n` updates of `what`; the callback that advances it every 100.
fn on_updates<'p>(progress: &'p dyn Progress, what: &str, n: usize) -> impl FnMut(usize, f32) + 'p {
    progress.begin(what, n as u64, 0);
    move |u, _| {
        if u % 100 == 0 {
            progress.advance(u as u64, None);
        }
    }
}

/// The record of a baseline run trained and evaluated in one go: `(steps, main, episodes)` and
/// its `(training, evaluation)` seconds; no target-value sweep.
fn write_one_shot_record(
    grid: &Grid,
    spec: &RunSpec,
    (steps, main, episodes): (usize, SweepPoint, usize),
    (train_seconds, eval_seconds): (f64, f64),
) -> Result<(), ReproduceError> {
    let record = RunRecord {
        experiment: spec.experiment.clone(),
        method: spec.method.name().into(),
        seed: spec.seed,
        profile: grid.profile.clone(),
        steps,
        main,
        episodes,
        sweep: Vec::new(),
        one_plan: None,
        train_seconds,
        eval_seconds,
    };
    write_reports(&spec.record_path(), &record)?;
    tracing::info!("{} is complete", spec.dir.display());
    Ok(())
}

/// The run's main evaluation and its sweep over the paper's target values (none without
/// `grid.sweep`, nor for a baseline, which has no target value); Maze2D also keeps a few
/// sampled plans for the figure.
fn evaluate(
    grid: &Grid,
    spec: &RunSpec,
    (config, run): (&ExperimentConfig, &RunDir),
    stop: &AtomicBool,
) -> Result<(SweepPoint, Vec<SweepPoint>), ReproduceError> {
    let checkpoint = latest_checkpoint(run)?;
    let (episodes, seed) = (config.eval.episodes, config.train.seed);
    let sweep_episodes = grid.sweep_episodes.unwrap_or(episodes);
    let env = config.env_kind();
    let swept = grid.sweep && spec.method == Method::Ssd;
    let values = if swept { sweep_values(env) } else { Vec::new() };
    let planner = match env {
        EnvKind::Maze2d(_) => Some(MazePlanner::load(&checkpoint, config)?),
        EnvKind::Fetch(_) => None,
    };
    let eval = |v: Option<f32>, n: usize| -> Result<SweepPoint, ReproduceError> {
        cached(&spec.eval_path(v), stop, || {
            let target_v = v.unwrap_or(config.eval.target_v);
            match (env, &planner) {
                (EnvKind::Fetch(task), _) => {
                    let report = evaluate_fetch_checkpoint(
                        &checkpoint,
                        config,
                        task,
                        n,
                        Some(target_v),
                        None,
                        seed,
                    )?;
                    tracing::info!("{}", report.summary());
                    Ok(EvalFile { point: fetch_point(target_v, &report), reports: json([&report]) })
                }
                (EnvKind::Maze2d(_), planner) => {
                    let planner = planner.as_ref().expect("loaded for Maze2D");
                    let tasks = [MazeTask::SingleGoal, MazeTask::MultiGoal];
                    let reports =
                        planner.evaluate(&tasks, n, target_v, planner.replan_every, seed)?;
                    for r in &reports {
                        tracing::info!("{}", r.summary());
                    }
                    Ok(EvalFile { point: maze_point(target_v, &reports), reports: json(&reports) })
                }
            }
        })
    };
    let main = eval(None, episodes)?;
    let sweep = values.iter().map(|&v| eval(Some(v), sweep_episodes)).collect::<Result<_, _>>()?;
    if let Some(planner) = &planner {
        // Sampled plans for the figure: Multi2D starts and goals at the main target value.
        let plans = planner.first_plans(MazeTask::MultiGoal, 6, config.eval.target_v, seed)?;
        write_reports(&spec.dir.join("eval").join("plans.json"), &plans)?;
    }
    Ok((main, sweep))
}

fn json(reports: impl serde::Serialize) -> serde_json::Value {
    serde_json::to_value(reports).expect("reports serialise")
}

fn latest_checkpoint(run: &RunDir) -> Result<std::path::PathBuf, ReproduceError> {
    run.latest_checkpoint()?.ok_or_else(|| ReproduceError::File {
        path: run.root().to_path_buf(),
        message: "has no complete checkpoint".into(),
    })
}

/// Whether a run is complete: its record written, with the one-plan evaluation where its
/// config needs one (SSD's, planning with several candidates; records from before that
/// evaluation existed get it as a task).
pub fn is_done(grid: &Grid, spec: &RunSpec) -> Result<bool, ReproduceError> {
    match spec.record()? {
        Some(record) => record_is_complete(grid, spec, &record),
        None => Ok(false),
    }
}

/// Whether `record` completes `spec`'s run: it has the one-plan evaluation where the run's
/// config needs one.
pub fn record_is_complete(
    grid: &Grid,
    spec: &RunSpec,
    record: &RunRecord,
) -> Result<bool, ReproduceError> {
    let config = grid.config(spec)?;
    let several = config.eval.plan_candidates.unwrap_or(1) > 1;
    let planner = spec.method == Method::Ssd;
    Ok(record.one_plan.is_some() || !(several && planner))
}

/// Where `config` plans with several candidates: its main evaluation with one plan per
/// replanning (the paper's protocol), on the newest checkpoint; `None` otherwise.
fn one_plan_point(
    spec: &RunSpec,
    config: &ExperimentConfig,
    stop: &AtomicBool,
) -> Result<Option<SweepPoint>, ReproduceError> {
    if config.eval.plan_candidates.unwrap_or(1) <= 1 {
        return Ok(None);
    }
    let checkpoint = latest_checkpoint(&RunDir::create(&spec.dir)?)?;
    let mut one = config.clone();
    one.eval.plan_candidates = Some(1);
    let (v, seed, episodes) = (config.eval.target_v, config.train.seed, config.eval.episodes);
    cached(&spec.one_plan_path(), stop, || match config.env_kind() {
        EnvKind::Maze2d(_) => {
            let planner = MazePlanner::load(&checkpoint, &one)?;
            let tasks = [MazeTask::SingleGoal, MazeTask::MultiGoal];
            let reports = planner.evaluate(&tasks, episodes, v, planner.replan_every, seed)?;
            for r in &reports {
                tracing::info!("one plan: {}", r.summary());
            }
            Ok(EvalFile { point: maze_point(v, &reports), reports: json(&reports) })
        }
        EnvKind::Fetch(task) => {
            let report =
                evaluate_fetch_checkpoint(&checkpoint, &one, task, episodes, Some(v), None, seed)?;
            tracing::info!("one plan: {}", report.summary());
            Ok(EvalFile { point: fetch_point(v, &report), reports: json([&report]) })
        }
    })
    .map(Some)
}

/// The point in `path` if an earlier attempt wrote it, else `make`'s, written there; after a
/// stop request, [`ReproduceError::Stopped`] instead of a new evaluation.
fn cached(
    path: &Path,
    stop: &AtomicBool,
    make: impl FnOnce() -> Result<EvalFile, ReproduceError>,
) -> Result<SweepPoint, ReproduceError> {
    if let Ok(text) = std::fs::read_to_string(path)
        && let Ok(file) = serde_json::from_str::<EvalFile>(&text)
    {
        return Ok(file.point);
    }
    if stop.load(Ordering::SeqCst) {
        return Err(ReproduceError::Stopped { before: path.to_path_buf() });
    }
    let file = make()?;
    write_reports(path, &file)?;
    Ok(file.point)
}
