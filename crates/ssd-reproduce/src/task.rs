//! One task of the grid: a run trained (resuming its last checkpoint), evaluated at the config's
//! target value, over the paper's target values and (where it evaluates otherwise than the
//! paper) by the paper's protocol, and recorded. Evaluations already on disk are reused where they were made as
//! the config makes them now, so a task can be run again after any failure, and a complete run
//! whose `[eval]` settings changed is evaluated again from its checkpoint, not retrained.

use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use ssd_baselines::checkpoint::FetchCheckpoints;
use ssd_baselines::iql::{IqlConfig, run_maze_iql};
use ssd_baselines::train::run_fetch;
use ssd_baselines::{FetchConfig, FetchMethod};
use ssd_env::MazeTask;
use ssd_plan::FetchEvalConfig;
use ssd_train::config::{EnvKind, EvalSection, ExperimentConfig};
use ssd_train::eval::{MazePlanner, evaluate_fetch_checkpoint, write_reports};
use ssd_train::experiment;
use ssd_train::progress::Progress;
use ssd_train::run::RunDir;

use crate::error::ReproduceError;
use crate::grid::{
    Grid, Method, RunRecord, RunSpec, SweepPoint, fetch_point, maze_point, sweep_values,
};

/// One evaluation's file: its metrics, the full reports and the evaluation settings it was
/// made with.
#[derive(serde::Serialize, serde::Deserialize)]
struct EvalFile {
    point: SweepPoint,
    reports: serde_json::Value,
    /// [`other_settings`] of the config it was made with (files from before it was recorded
    /// have none and are judged by their reports' [`Protocol`] alone).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    settings: Option<EvalSection>,
}

/// What each report of an evaluation names about how it was made; a file whose reports name
/// another protocol than the config's now is evaluated again.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
struct Protocol {
    episodes: usize,
    target_v: f32,
    replan_every: usize,
    candidates: usize,
    seed: u64,
}

impl Protocol {
    /// The protocol of `config`'s evaluation at `target_v` over `episodes`.
    fn of(config: &ExperimentConfig, target_v: f32, episodes: usize) -> Protocol {
        Protocol {
            episodes,
            target_v,
            replan_every: config.eval.replan_every(config.env_kind(), config.sampler.horizon),
            candidates: config.eval.plan_candidates.unwrap_or(1).max(1),
            seed: config.train.seed,
        }
    }

    fn matches(&self, report: &serde_json::Value) -> bool {
        serde_json::from_value::<Protocol>(report.clone()).is_ok_and(|r| {
            (r.target_v - self.target_v).abs() < 1e-6
                && Protocol { target_v: self.target_v, ..r } == *self
        })
    }
}

/// `config`'s evaluation settings beyond the [`Protocol`], those of training-time evaluations
/// (the learning curve, the evaluation at the end) and the data parallelism (the same plans up
/// to rounding): what else makes a grid's evaluation, e.g. the follower, the guide or the
/// critic heads.
fn other_settings(config: &ExperimentConfig) -> EvalSection {
    EvalSection {
        episodes: 0,
        target_v: 0.0,
        at_end: false,
        replan_every: None,
        every: 0,
        every_episodes: None,
        plan_candidates: None,
        data_parallel: 1,
        ..config.eval.clone()
    }
}

/// One evaluation a complete run holds: its file, the config it is made with and what that
/// makes of it.
struct Planned {
    path: std::path::PathBuf,
    config: ExperimentConfig,
    protocol: Protocol,
}

impl Planned {
    fn new(path: std::path::PathBuf, config: &ExperimentConfig, v: f32, episodes: usize) -> Self {
        Planned { path, protocol: Protocol::of(config, v, episodes), config: config.clone() }
    }

    /// Whether its file exists and was made as planned.
    fn is_current(&self) -> bool {
        let Ok(text) = std::fs::read_to_string(&self.path) else { return false };
        serde_json::from_str::<EvalFile>(&text).is_ok_and(|file| self.made(&file))
    }

    fn made(&self, file: &EvalFile) -> bool {
        let reports = file.reports.as_array().map(Vec::as_slice).unwrap_or_default();
        let settings = file.settings.as_ref().is_none_or(|s| *s == other_settings(&self.config));
        settings && !reports.is_empty() && reports.iter().all(|r| self.protocol.matches(r))
    }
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
    if let Some(record) = spec.record()? {
        if !done_with(grid, spec, &config, &record) {
            return evaluate_again(grid, spec, (&config, record), (holder, stop));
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
    let summary =
        experiment::train(&config, &prepared, (&run, true), stop, progress).map_err(training)?;
    drop(prepared);
    let train_seconds = started.elapsed().as_secs_f64() + trained_before(spec, &summary);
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
        one_plan: one_plan_point(grid, spec, &config, stop)?,
        train_seconds,
        eval_seconds: started.elapsed().as_secs_f64(),
    };
    write_reports(&spec.record_path(), &record)?;
    drop(writer);
    tracing::info!("{} is complete", spec.dir.display());
    Ok(())
}

/// A complete run whose evaluations were made otherwise than its config asks now (its
/// `[eval]` settings changed since, or it predates its one-plan evaluation): evaluated again
/// from its last checkpoint, where the evaluations already made as planned are reused; its
/// training and the record's training time are kept. A run trained with other settings than
/// the config's is an error: it needs new training, not new evaluations.
fn evaluate_again(
    grid: &Grid,
    spec: &RunSpec,
    (config, record): (&ExperimentConfig, RunRecord),
    (holder, stop): (&str, &AtomicBool),
) -> Result<(), ReproduceError> {
    let run = RunDir::create(&spec.dir)?;
    let writer = run.lock(holder)?;
    ensure_trained_with(spec, config)?;
    let started = Instant::now();
    let (main, sweep) = evaluate(grid, spec, (config, &run), stop)?;
    let one_plan = one_plan_point(grid, spec, config, stop)?;
    let eval_seconds = started.elapsed().as_secs_f64();
    let episodes = config.eval.episodes;
    let record = RunRecord { main, sweep, one_plan, episodes, eval_seconds, ..record };
    // The run's config names the settings its evaluations were made with (a kept copy too).
    let path = run.config_path();
    std::fs::write(&path, config.to_toml()).map_err(crate::error::io(&path))?;
    write_reports(&spec.record_path(), &record)?;
    drop(writer);
    tracing::info!("{} is complete (evaluated again, its training kept)", spec.dir.display());
    Ok(())
}

/// An error unless `spec`'s run was trained with `config` up to its evaluation settings,
/// naming the settings that differ.
fn ensure_trained_with(spec: &RunSpec, config: &ExperimentConfig) -> Result<(), ReproduceError> {
    let differences = training_differences(spec, config)?;
    if differences.is_empty() {
        return Ok(());
    }
    Err(ReproduceError::File {
        path: spec.dir.join("config.toml"),
        message: format!(
            "the run was trained with other settings than the grid's config now ({}); its \
             record is not tabulated. Move its folder away to train it anew, or restore the \
             settings it was trained with",
            differences.join(", ")
        ),
    })
}

/// A Fetch baseline's run: trained on the experiment's dataset with the profile's settings
/// ([`FetchConfig::for_profile`]), evaluated on the run's seed with the config's episodes, its
/// whole outcome written to `fetch-run.json` and its record; resumed from its last checkpoint
/// (`baseline/` in the run folder, every 2000 updates) when it was interrupted.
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
    // Resumable: an interrupted run goes on from its last checkpoint.
    let checkpoints = FetchCheckpoints { dir: spec.dir.join("baseline"), every: 2000 };
    let outcome = run_fetch(
        &config.dataset.path,
        task,
        (&settings, eval),
        Some(&checkpoints),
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
/// the config's episodes, its outcome written to `iql-run.json` and its record; redone from the
/// start when it was interrupted.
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

/// The evaluations `spec`'s complete run holds with `config`: the main one, the sweep over the
/// paper's target values (SSD's, with `grid.sweep`) and, where the config evaluates otherwise
/// than the paper (several plan candidates; on Fetch, replanning less often than every step),
/// the main one by the paper's protocol.
fn planned(
    grid: &Grid,
    spec: &RunSpec,
    config: &ExperimentConfig,
) -> (Planned, Vec<Planned>, Option<Planned>) {
    let (episodes, v) = (config.eval.episodes, config.eval.target_v);
    let main = Planned::new(spec.eval_path(None), config, v, episodes);
    let swept = grid.sweep && spec.method == Method::Ssd;
    let values = if swept { sweep_values(config.env_kind()) } else { Vec::new() };
    let n = grid.sweep_episodes.unwrap_or(episodes);
    let sweep = values.iter().map(|&v| Planned::new(spec.eval_path(Some(v)), config, v, n));
    let one_plan =
        paper_protocol(config).map(|paper| Planned::new(spec.one_plan_path(), &paper, v, episodes));
    (main, sweep.collect(), one_plan)
}

/// `config` evaluated by the paper's protocol: one plan per replanning and, on Fetch, a new
/// plan every step; `None` where `config` already evaluates so.
fn paper_protocol(config: &ExperimentConfig) -> Option<ExperimentConfig> {
    let mut paper = config.clone();
    paper.eval.plan_candidates = Some(1);
    if let EnvKind::Fetch(_) = config.env_kind() {
        paper.eval.replan_every = Some(1);
    }
    (Protocol::of(&paper, 0.0, 0) != Protocol::of(config, 0.0, 0)).then_some(paper)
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
    let (main, sweep, _) = planned(grid, spec, config);
    let planner = match config.env_kind() {
        EnvKind::Maze2d(_) => Some(MazePlanner::load(&checkpoint, config)?),
        EnvKind::Fetch(_) => None,
    };
    let eval = |p: &Planned| cached(p, stop, || evaluate_one(&checkpoint, p, planner.as_ref()));
    let main = eval(&main)?;
    let sweep = sweep.iter().map(eval).collect::<Result<_, _>>()?;
    if let Some(planner) = &planner {
        // Sampled plans for the figure: Multi2D starts and goals at the main target value.
        let seed = config.train.seed;
        let plans = planner.first_plans(MazeTask::MultiGoal, 6, config.eval.target_v, seed)?;
        write_reports(&spec.dir.join("eval").join("plans.json"), &plans)?;
    }
    Ok((main, sweep))
}

/// `planned`'s evaluation of `checkpoint`; Maze2D's by `planner` where it was loaded with the
/// same config.
fn evaluate_one(
    checkpoint: &Path,
    planned: &Planned,
    planner: Option<&MazePlanner>,
) -> Result<EvalFile, ReproduceError> {
    let (config, p) = (&planned.config, &planned.protocol);
    let (point, reports) = match config.env_kind() {
        EnvKind::Fetch(task) => {
            let (v, n) = (Some(p.target_v), p.episodes);
            let report = evaluate_fetch_checkpoint(checkpoint, config, task, n, v, None, p.seed)?;
            tracing::info!("{}", report.summary());
            (fetch_point(p.target_v, &report), json([&report]))
        }
        EnvKind::Maze2d(_) => {
            let loaded;
            let planner = match planner {
                Some(planner) => planner,
                None => {
                    loaded = MazePlanner::load(checkpoint, config)?;
                    &loaded
                }
            };
            let tasks = [MazeTask::SingleGoal, MazeTask::MultiGoal];
            let reports =
                planner.evaluate(&tasks, p.episodes, p.target_v, planner.replan_every, p.seed)?;
            for r in &reports {
                tracing::info!("{}", r.summary());
            }
            (maze_point(p.target_v, &reports), json(&reports))
        }
    };
    Ok(EvalFile { point, reports, settings: Some(other_settings(config)) })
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

/// Whether a run is complete: its record written, its network trained with the config's
/// settings now (a run whose profile changed since, beyond `[eval]` and `[resources]`, is an
/// error when its task runs: it needs training anew), with the one-plan evaluation where its
/// config needs one (SSD's, evaluating otherwise than the paper), and every evaluation it holds
/// made with the config's evaluation settings now (a record from before the one-plan
/// evaluation existed, or one whose `[eval]` settings changed since, gets them as a task).
pub fn is_done(grid: &Grid, spec: &RunSpec) -> Result<bool, ReproduceError> {
    Ok(done_record(grid, spec)?.is_some())
}

/// `spec`'s record where its run is [`is_done`]; `None` for a run without one or whose record
/// the grid would remake (trained or evaluated with other settings, or lacking its one-plan
/// evaluation), so that tables never mix a stale record with current ones.
pub fn done_record(grid: &Grid, spec: &RunSpec) -> Result<Option<RunRecord>, ReproduceError> {
    let Some(record) = spec.record()? else { return Ok(None) };
    let done = done_with(grid, spec, &grid.config(spec)?, &record);
    Ok(done.then_some(record))
}

/// The seconds of `spec`'s training before the call that `summary` ends (a resumed run's
/// earlier calls); 0, with a warning, where its checkpoint did not record them.
fn trained_before(spec: &RunSpec, summary: &ssd_train::trainer::TrainSummary) -> f64 {
    match summary.total_seconds {
        Some(total) => total - summary.seconds,
        None => {
            tracing::warn!(
                "{}: resumed from a checkpoint that did not record its training time; the \
                 record counts this call's only",
                spec.dir.display()
            );
            0.0
        }
    }
}

/// [`is_done`] for `record`, `config` being the one the grid resolves for `spec`.
fn done_with(grid: &Grid, spec: &RunSpec, config: &ExperimentConfig, record: &RunRecord) -> bool {
    let trained_as_config = training_differences(spec, config).is_ok_and(|d| d.is_empty());
    trained_as_config
        && one_plan_is_there(spec, config, record)
        && evaluations_are_current(grid, spec, config)
}

/// The settings (dotted keys) by which `spec`'s run was trained otherwise than `config` now,
/// read from the run's `config.toml`: a profile changed since the run was trained (beyond its
/// `[eval]` and `[resources]`). Empty for a run trained as `config` says, and for a baseline
/// trained in one go, which keeps no config of its own.
fn training_differences(
    spec: &RunSpec,
    config: &ExperimentConfig,
) -> Result<Vec<String>, ReproduceError> {
    let path = spec.dir.join("config.toml");
    if matches!(spec.method, Method::Iql | Method::Fetch(_)) && !path.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(&path).map_err(crate::error::io(&path))?;
    let saved = ExperimentConfig::parse(&text, &path)
        .map_err(|e| ReproduceError::File { path: path.clone(), message: e.to_string() })?;
    Ok(saved.training_differences(config))
}

/// Whether `record` completes `spec`'s run: it has the one-plan evaluation where the run's
/// config needs one.
pub fn record_is_complete(
    grid: &Grid,
    spec: &RunSpec,
    record: &RunRecord,
) -> Result<bool, ReproduceError> {
    Ok(one_plan_is_there(spec, &grid.config(spec)?, record))
}

/// Whether `record` has the one-plan evaluation where `config` needs one (SSD's, evaluating
/// otherwise than the paper).
fn one_plan_is_there(spec: &RunSpec, config: &ExperimentConfig, record: &RunRecord) -> bool {
    let ours = paper_protocol(config).is_some();
    record.one_plan.is_some() || !(ours && spec.method == Method::Ssd)
}

/// Whether every evaluation `spec`'s run holds is on disk as the config makes it now (the
/// baselines trained and evaluated in one go have none to check).
fn evaluations_are_current(grid: &Grid, spec: &RunSpec, config: &ExperimentConfig) -> bool {
    if matches!(spec.method, Method::Iql | Method::Fetch(_)) {
        return true;
    }
    let (main, sweep, one_plan) = planned(grid, spec, config);
    let sweep_current = sweep.iter().all(Planned::is_current);
    main.is_current() && sweep_current && one_plan.as_ref().is_none_or(Planned::is_current)
}

/// Where `config` evaluates otherwise than the paper ([`paper_protocol`]): its main evaluation
/// by the paper's protocol, on the newest checkpoint; `None` otherwise.
fn one_plan_point(
    grid: &Grid,
    spec: &RunSpec,
    config: &ExperimentConfig,
    stop: &AtomicBool,
) -> Result<Option<SweepPoint>, ReproduceError> {
    let (_, _, Some(one)) = planned(grid, spec, config) else { return Ok(None) };
    let checkpoint = latest_checkpoint(&RunDir::create(&spec.dir)?)?;
    cached(&one, stop, || evaluate_one(&checkpoint, &one, None)).map(Some)
}

/// The point in `planned`'s file if an earlier attempt made it as planned, else `make`'s,
/// written there (replacing a file made with other settings); after a stop request,
/// [`ReproduceError::Stopped`] instead of a new evaluation.
fn cached(
    planned: &Planned,
    stop: &AtomicBool,
    make: impl FnOnce() -> Result<EvalFile, ReproduceError>,
) -> Result<SweepPoint, ReproduceError> {
    let path = &planned.path;
    if let Ok(text) = std::fs::read_to_string(path)
        && let Ok(file) = serde_json::from_str::<EvalFile>(&text)
    {
        if planned.made(&file) {
            return Ok(file.point);
        }
        tracing::info!(
            "{}: made with other evaluation settings than the config's now; evaluating again",
            path.display()
        );
    }
    if stop.load(Ordering::SeqCst) {
        return Err(ReproduceError::Stopped { before: path.to_path_buf() });
    }
    let file = make()?;
    write_reports(path, &file)?;
    Ok(file.point)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The Push quick profile evaluated by the paper's protocol: one plan, every step.
    fn push() -> ExperimentConfig {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/fetch-push.toml");
        let mut config =
            ExperimentConfig::load(&path).unwrap().resolve(Some("quick"), &[], &path).unwrap();
        (config.eval.plan_candidates, config.eval.replan_every) = (None, Some(1));
        config
    }

    fn file(report: serde_json::Value, settings: Option<EvalSection>) -> EvalFile {
        let point = SweepPoint { target_v: 0.7, values: Vec::new() };
        EvalFile { point, reports: serde_json::json!([report]), settings }
    }

    #[test]
    fn an_evaluation_is_reused_only_where_it_was_made_as_the_config_makes_it_now() {
        let config = push();
        let planned = Planned::new("main.json".into(), &config, 0.7, 50);
        // As a report names it (an f32 target value read back as a double).
        let report = |candidates: usize, replan: usize| {
            serde_json::json!({ "env": "fetch-push", "episodes": 50, "target_v": 0.699999988079071,
                "replan_every": replan, "candidates": candidates, "seed": 0, "success": 0.4 })
        };
        // A file from before the settings were recorded: judged by its reports.
        assert!(planned.made(&file(report(1, 1), None)));
        assert!(!planned.made(&file(report(8, 1), None)), "other candidates");
        assert!(!planned.made(&file(report(1, 4), None)), "another replanning interval");
        assert!(!planned.made(&file(serde_json::json!({ "episodes": 50 }), None)), "no protocol");
        // Training-time evaluations and data parallelism do not make the grid's evaluation.
        let mut other = config.clone();
        (other.eval.every, other.eval.at_end, other.eval.data_parallel) = (500, true, 1);
        assert!(planned.made(&file(report(1, 1), Some(other_settings(&other)))));
        other.eval.plan_once = true;
        assert!(!planned.made(&file(report(1, 1), Some(other_settings(&other)))));
    }

    #[test]
    fn the_paper_protocol_is_one_plan_and_on_fetch_a_new_plan_every_step() {
        let mut config = push();
        assert!(paper_protocol(&config).is_none(), "one plan every step is the paper's");
        config.eval.replan_every = Some(4);
        let paper = paper_protocol(&config).expect("every 4 steps is ours");
        assert_eq!(Protocol::of(&paper, 0.7, 50).replan_every, 1);
        config.eval.plan_candidates = Some(8);
        let paper = Protocol::of(&paper_protocol(&config).unwrap(), 0.7, 50);
        assert_eq!((paper.candidates, paper.replan_every), (1, 1));
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/maze2d-umaze.toml");
        let mut maze = ExperimentConfig::load(&path).unwrap().resolve(None, &[], &path).unwrap();
        maze.eval.plan_candidates = Some(8);
        let paper = Protocol::of(&paper_protocol(&maze).unwrap(), 0.7, 50);
        assert_eq!(paper.candidates, 1);
        assert_eq!(paper.replan_every, Protocol::of(&maze, 0.7, 50).replan_every, "Maze2D's own");
    }

    #[test]
    fn a_file_made_otherwise_is_evaluated_again_and_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let config = push();
        let planned = Planned::new(dir.path().join("main.json"), &config, 0.7, 50);
        let stale = file(
            serde_json::json!({ "episodes": 20, "target_v": 0.7, "replan_every": 1,
            "candidates": 1, "seed": 0 }),
            None,
        );
        write_reports(&planned.path, &stale).unwrap();
        let (stop, made) = (AtomicBool::new(false), std::cell::Cell::new(0));
        let fresh = serde_json::json!({ "episodes": 50, "target_v": 0.7, "replan_every": 1,
            "candidates": 1, "seed": 0 });
        let make = || {
            made.set(made.get() + 1);
            Ok(file(fresh.clone(), Some(other_settings(&config))))
        };
        cached(&planned, &stop, make).unwrap();
        assert!(planned.is_current());
        cached(&planned, &stop, make).unwrap();
        assert_eq!(made.get(), 1, "made once, then reused");
        // A stop request keeps a stale file from being evaluated again.
        let other = Planned::new(planned.path.clone(), &config, 0.2, 50);
        stop.store(true, Ordering::SeqCst);
        let stopped = cached(&other, &stop, make);
        assert!(matches!(stopped, Err(ReproduceError::Stopped { .. })));
    }
}
