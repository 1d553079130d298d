//! Why a Maze2D run plans as it does, measured: how far its critic's value reaches toward a goal
//! (per maze cell and against the geodesic distance), whether its first plans cross walls, and
//! the same value profile for a critic trained alone under any settings; and whether a Fetch
//! run's first actions point where the scripted expert's do. The measurements are
//! `ssd_train::diagnose`'s and `ssd_plan`'s; this module draws and writes them.

use std::path::{Path, PathBuf};

use ssd_env::{CellIdx, MazeGrid, MazeTask};
use ssd_report::figures::{MazeDrawing, ValueMap, maze_plans_figure, value_map_figure};
use ssd_train::TrainError;
use ssd_train::config::{EnvKind, ExperimentConfig};
use ssd_train::diagnose::{
    CriticFit, GoalProfile, ValueProfile, check_plans, fit_critic, sample_states,
    train_critic_alone,
};
use ssd_train::eval::{load_planner, sample_first_plans};
use ssd_train::experiment;
use ssd_train::run::{RunDir, load_critic};

use crate::collect::plan_path;
use crate::error::{ReproduceError, io};

/// One line of text to `out`.
macro_rules! say {
    ($out:expr, $($arg:tt)*) => {
        $out(format!($($arg)*))
    };
}

/// Steps the D4RL controller's data takes to cross one cell, about (it moves ~0.03 per step):
/// the reference curve `gamma^(STEPS_PER_CELL * d)` of the figures.
const STEPS_PER_CELL: f64 = 1.0 / 0.03;

/// What [`diagnose_run`] measures of a run.
#[derive(Debug, Clone)]
pub struct RunDiagnosis {
    /// The run folder, e.g. `runs/maze2d-large/default`.
    pub run: PathBuf,
    /// Dataset states sampled for the value profile.
    pub states: usize,
    /// Where to write (`None`: `<run>/diagnostics`, or `<run>/diagnostics/<checkpoint>`).
    pub out: Option<PathBuf>,
    /// Episodes whose first plans are checked against the walls, per protocol.
    pub plans: usize,
    /// Target value of those plans (`None`: the config's `eval.target_v`).
    pub target_v: Option<f32>,
    /// Seed of those episodes and of the sampling noise.
    pub seed: u64,
    /// A checkpoint of the run by name, e.g. `step-00010000` (`None`: the newest).
    pub checkpoint: Option<String>,
}

/// A Maze2D run's newest (or named) checkpoint: its critic's value toward the maze's goal per
/// cell and against the geodesic distance, and toward every free cell; then the first plans of
/// both protocols' episodes checked against the walls. Figures and JSON go to the output
/// folder; the summary lines to `out`.
pub fn diagnose_run(
    args: &RunDiagnosis,
    out: &mut dyn FnMut(String),
) -> Result<(), ReproduceError> {
    let dir = RunDir::create(&args.run)?;
    let config_path = dir.config_path();
    let config = ExperimentConfig::load(&config_path)?;
    let grid = maze_grid(&config)?;
    let checkpoint = find_checkpoint(&dir, &args.run, args.checkpoint.as_deref())?;
    let prepared = experiment::prepare_dataset(&config, &config_path, &())?;
    let shape = ssd_train::trainer::trajectory_shape(&config, &prepared);
    let device = ssd_model::BackendKind::Flex.device().map_err(TrainError::from)?;
    let critic = load_critic(&checkpoint, &config, shape, &device)?;
    let sampled = sample_states(&prepared.store, &grid, args.states, config.sampler.seed);
    let goals = goal_cells(&grid);
    let profile = ssd_train::diagnose::value_profile(
        &critic,
        &grid,
        (&sampled.0, &sampled.1, &sampled.2),
        &goals,
    )?;
    let step = checkpoint.file_name().and_then(|n| n.to_str()).unwrap_or("checkpoint");
    let folder = args.out.clone().unwrap_or_else(|| match &args.checkpoint {
        Some(name) => args.run.join("diagnostics").join(name),
        None => args.run.join("diagnostics"),
    });
    let title = format!("{}, {step}", config.env);
    report(&config, (&grid, &profile), (&title, &folder), out)?;
    check_first_plans(&checkpoint, &config, &grid, args, (&title, &folder), out)?;
    Ok(())
}

/// The run's checkpoint folder called `name`, or its newest (`None`).
fn find_checkpoint(
    dir: &RunDir,
    run: &Path,
    name: Option<&str>,
) -> Result<PathBuf, ReproduceError> {
    let Some(name) = name else {
        return dir.latest_checkpoint()?.ok_or_else(|| ReproduceError::File {
            path: run.to_path_buf(),
            message: "has no checkpoint yet".into(),
        });
    };
    let all = dir.checkpoints()?;
    all.iter().find(|c| c.file_name().is_some_and(|n| n == name)).cloned().ok_or_else(|| {
        let names: Vec<String> = all
            .iter()
            .filter_map(|c| Some(c.file_name()?.to_string_lossy().into_owned()))
            .collect();
        ReproduceError::File {
            path: run.to_path_buf(),
            message: format!("has no checkpoint {name}; it has: {}", names.join(", ")),
        }
    })
}

/// What [`diagnose_fetch_run`] measures of a Fetch run.
#[derive(Debug, Clone)]
pub struct FetchDiagnosis {
    /// The run folder, e.g. `runs/fetch-push/default`.
    pub run: PathBuf,
    /// A checkpoint of the run by name (`None`: the newest).
    pub checkpoint: Option<String>,
    /// The target values to plan at (empty: the config's `eval.target_v`).
    pub target_values: Vec<f32>,
    /// Expert episodes per target value.
    pub episodes: usize,
    /// Plans sampled per step and episode (more than 1: their average is compared too).
    pub samples: usize,
    /// Seed of the episodes and of the sampling noise.
    pub seed: u64,
    /// Where to write (`None`: `<run>/diagnostics`).
    pub out: Option<PathBuf>,
}

/// A Fetch run's newest (or named) checkpoint planning along the scripted expert's episodes
/// ([`ssd_plan::expert_agreement`]), at each target value: whether its first actions point where
/// the expert's do. One line per value to `out`; the reports to `agreement.json`.
pub fn diagnose_fetch_run(
    args: &FetchDiagnosis,
    out: &mut dyn FnMut(String),
) -> Result<Vec<ssd_plan::AgreementReport>, ReproduceError> {
    let dir = RunDir::create(&args.run)?;
    let config = ExperimentConfig::load(dir.config_path())?;
    let EnvKind::Fetch(task) = config.env_kind() else {
        return Err(ReproduceError::File {
            path: args.run.clone(),
            message: format!("is a {} run; `diagnose fetch` reads Fetch runs", config.env),
        });
    };
    let checkpoint = find_checkpoint(&dir, &args.run, args.checkpoint.as_deref())?;
    let (model, diffusion, normalizers, _) = load_planner(&checkpoint, &config)?;
    let planner = ssd_plan::Planner::new(&model, &diffusion, &normalizers)
        .with_slices(config.eval.data_parallel);
    let obs_dim = model.shape().obs_dim;
    let device = ssd_model::BackendKind::Flex.device().map_err(TrainError::from)?;
    let critic = load_critic(&checkpoint, &config, model.shape(), &device)?;
    let values = if args.target_values.is_empty() {
        vec![config.eval.target_v]
    } else {
        args.target_values.clone()
    };
    let mut reports = Vec::new();
    for &target_v in &values {
        let eval = ssd_plan::FetchEvalConfig {
            episodes: args.episodes,
            target_v,
            replan_every: 1,
            seed: args.seed,
        };
        let report = ssd_plan::expert_agreement(
            &planner,
            Some(&critic),
            obs_dim,
            task,
            (eval, args.samples),
        )
        .map_err(TrainError::from)?;
        out(report.summary());
        if target_v == values[0] {
            for b in &report.critic_reach {
                say!(
                    out,
                    "  the critic's value of the expert's actions {}-{} steps before success: {:.3} \
                     (a random action's: {:.3}; earned gamma^(n-1): {:.3}; {} steps)",
                    b.first,
                    b.last,
                    b.critic,
                    b.random_action,
                    b.earned,
                    b.steps
                );
            }
        }
        reports.push(report);
    }
    let folder = args.out.clone().unwrap_or_else(|| args.run.join("diagnostics"));
    std::fs::create_dir_all(&folder).map_err(io(&folder))?;
    let json = folder.join("agreement.json");
    std::fs::write(&json, pretty(&reports)).map_err(io(&json))?;
    Ok(reports)
}

/// Samples the first plan of `args.plans` episodes per protocol, prints how many cross a wall
/// and how many end nearer the goal, and draws a dozen of each in `plans-<protocol>.png`.
fn check_first_plans(
    checkpoint: &Path,
    config: &ExperimentConfig,
    grid: &MazeGrid,
    args: &RunDiagnosis,
    (title, folder): (&str, &Path),
    out: &mut dyn FnMut(String),
) -> Result<(), ReproduceError> {
    let (model, diffusion, normalizers, _) = load_planner(checkpoint, config)?;
    let layout = config.layout(checkpoint)?;
    let v = args.target_v.unwrap_or(config.eval.target_v);
    let mut checks = Vec::new();
    for (task, name) in [(MazeTask::SingleGoal, "single-task"), (MazeTask::MultiGoal, "multi-task")]
    {
        let planner = ssd_plan::Planner::new(&model, &diffusion, &normalizers);
        let plans = sample_first_plans(&planner, (layout, task), args.plans, v, args.seed)
            .map_err(TrainError::from)?;
        let check = check_plans(grid, &plans);
        say!(
            out,
            "{name} first plans (v = {v}, {} episodes, seed {}): {:.0}% cross a wall, {:.0}% end \
             nearer the goal (mean geodesic distance {:.1} -> {:.1} cells)",
            check.plans,
            args.seed,
            100.0 * check.cross_wall,
            100.0 * check.nearer_goal,
            check.mean_distance.0,
            check.mean_distance.1
        );
        let drawing = MazeDrawing {
            name: format!("{title}, {name} first plans, v = {v}"),
            walls: grid.wall_mask(),
            plans: plans.iter().take(12).cloned().map(plan_path).collect(),
        };
        maze_plans_figure(&drawing, &folder.join(format!("plans-{name}")))?;
        checks.push((name, check));
    }
    let json = folder.join("plan-check.json");
    std::fs::write(&json, pretty(&checks)).map_err(io(&json))?;
    Ok(())
}

fn pretty(value: &impl serde::Serialize) -> String {
    serde_json::to_string_pretty(value).expect("plain data serialises")
}

/// What [`critic_fit`] trains and measures.
#[derive(Debug, Clone)]
pub struct CriticFitOptions {
    /// Critic updates (`None`: the config's `train.steps` times `critic.updates_per_step`).
    pub updates: Option<usize>,
    /// Profile every this many updates.
    pub every: usize,
    /// Dataset states sampled for each profile.
    pub states: usize,
    /// Where to write the final profile and figure (`None`: `runs/<env>/critic-fit`).
    pub out: Option<PathBuf>,
}

/// Trains a fresh critic alone (Algorithm 1's critic step on the experiment's sampler, no
/// diffusion model) and writes its online heads to `<out>/critic.bpk`, for `ssd eval RUN --set
/// eval.critic_heads=...` to choose a run's plan candidates by. On Maze2D it profiles the value
/// every few updates, a line each to `out`, and writes the final profile's table, JSON and
/// figure as [`diagnose_run`]'s; on Fetch (no maze to profile) a line of its TD loss and mean Q
/// every few updates, and the lines to `fit.json`.
pub fn critic_fit(
    (config, config_path): (&ExperimentConfig, &Path),
    args: &CriticFitOptions,
    out: &mut dyn FnMut(String),
) -> Result<(), ReproduceError> {
    let prepared = experiment::prepare_dataset(config, config_path, &())?;
    let updates = args.updates.unwrap_or(config.train.steps * config.critic.updates_per_step);
    say!(
        out,
        "critic-only fit of {} ({} updates, batch {}, gamma {}, tau {} every {}, heads {:?}, \
         inputs {})",
        config.env,
        updates,
        config.sampler.batch_size,
        config.critic.gamma,
        config.critic.tau,
        config.critic.target_every,
        config.critic.target_heads,
        if config.critic.normalize_inputs { "normalised" } else { "raw" },
    );
    let folder = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(config.env.name()).join("critic-fit"));
    let heads = folder.join("critic.bpk");
    match config.env_kind() {
        EnvKind::Maze2d(_) => maze_critic_fit(config, &prepared, (updates, args), &folder, out)?,
        EnvKind::Fetch(_) => fetch_critic_fit(config, &prepared, (updates, args), &folder, out)?,
    }
    let scaling = match config.critic.normalize_inputs {
        true => " --set critic.normalize_inputs=true",
        false => "",
    };
    say!(
        out,
        "wrote {0} (the online heads, as a checkpoint's critic.bpk: `ssd eval RUN --set \
         eval.critic_heads={0}{scaling}` chooses a run's plan candidates by this critic)",
        heads.display()
    );
    Ok(())
}

/// [`critic_fit`] on Maze2D: the value profile toward the maze's cells as it trains; the heads
/// to `<folder>/critic.bpk`.
fn maze_critic_fit(
    config: &ExperimentConfig,
    prepared: &ssd_train::datasets::PreparedData,
    (updates, args): (usize, &CriticFitOptions),
    folder: &Path,
    out: &mut dyn FnMut(String),
) -> Result<(), ReproduceError> {
    let grid = maze_grid(config)?;
    let fit = CriticFit {
        grid: &grid,
        goal_cells: goal_cells(&grid),
        states: args.states,
        updates,
        every: args.every,
    };
    say!(
        out,
        "updates  td loss   Q mean  rank corr (all goals)  reach (all)  rank corr (G)  reach (G)    s"
    );
    let (critic, profile) = fit_critic(config, prepared, &fit, |p| {
        say!(
            out,
            "{:7}  {:7.5}  {:7.4}  {:21.3}  {:11.2}  {:13.3}  {:>4}/{:<4}  {:5.0}",
            p.updates,
            p.td_loss,
            p.q_mean,
            p.mean_rank_correlation,
            p.mean_reach_fraction,
            p.goal_rank_correlation,
            p.goal_reach.0,
            p.goal_reach.1,
            p.seconds
        );
    })?;
    let title = format!("{}, critic alone, {updates} updates", config.env);
    report(config, (&grid, &profile), (&title, folder), out)?;
    Ok(ssd_train::run::save_critic_heads(&critic, &folder.join("critic.bpk"))?)
}

/// [`critic_fit`] on Fetch: its TD loss and mean Q as it trains, in `fit.json` too; the heads
/// to `<folder>/critic.bpk`.
fn fetch_critic_fit(
    config: &ExperimentConfig,
    prepared: &ssd_train::datasets::PreparedData,
    (updates, args): (usize, &CriticFitOptions),
    folder: &Path,
    out: &mut dyn FnMut(String),
) -> Result<(), ReproduceError> {
    say!(out, "updates  td loss   Q mean      s");
    let mut points = Vec::new();
    let critic = train_critic_alone(config, prepared, (updates, args.every), |_, p| {
        say!(out, "{:7}  {:7.5}  {:7.4}  {:5.0}", p.updates, p.td_loss, p.q_mean, p.seconds);
        points.push(p.clone());
        Ok(())
    })?;
    std::fs::create_dir_all(folder).map_err(io(folder))?;
    let json = folder.join("fit.json");
    std::fs::write(&json, pretty(&points)).map_err(io(&json))?;
    Ok(ssd_train::run::save_critic_heads(&critic, &folder.join("critic.bpk"))?)
}

/// The maze of a Maze2D config (the diagnostics are Maze2D's for now).
fn maze_grid(config: &ExperimentConfig) -> Result<MazeGrid, ReproduceError> {
    match config.env_kind() {
        EnvKind::Maze2d(layout) => Ok(layout.grid()),
        EnvKind::Fetch(task) => Err(ReproduceError::NoMaze { env: task.name().to_string() }),
    }
}

/// Every free cell as a goal, the maze's `G` cell first.
fn goal_cells(grid: &MazeGrid) -> Vec<CellIdx> {
    let g = grid.goal_cell().expect("the D4RL layouts have a goal cell");
    std::iter::once(g).chain(grid.free_cells().into_iter().filter(|&c| c != g)).collect()
}

/// Prints the `G` goal's table and the summary, and writes `value-profile.json` and the figure.
fn report(
    config: &ExperimentConfig,
    (grid, profile): (&MazeGrid, &ValueProfile),
    (title, folder): (&str, &Path),
    out: &mut dyn FnMut(String),
) -> Result<(), ReproduceError> {
    let g = &profile.goals[0];
    say!(
        out,
        "value toward the goal cell {:?} (min(Q1, Q2) of dataset states and actions):",
        g.goal_cell
    );
    say!(out, "distance (cells)  states  mean value  s.e.     gamma^({STEPS_PER_CELL:.0} d)");
    for b in &g.by_distance {
        let reference = config.critic.gamma.powf(STEPS_PER_CELL * b.distance as f64);
        say!(
            out,
            "{:16}  {:6}  {:10.4}  {:7.4}  {:10.4}",
            b.distance,
            b.count,
            b.mean,
            b.stderr,
            reference
        );
    }
    say!(
        out,
        "goal {:?}: rank correlation of value and distance {:.3}, the value falls for {} of {} \
         cells; over all {} free cells as goals: rank correlation {:.3}, falls for {:.0}% of the \
         way",
        g.goal_cell,
        g.rank_correlation,
        g.reach,
        g.max_distance,
        profile.goals.len(),
        profile.mean_rank_correlation,
        100.0 * profile.mean_reach_fraction
    );
    std::fs::create_dir_all(folder).map_err(io(folder))?;
    let json = folder.join("value-profile.json");
    std::fs::write(&json, pretty(profile)).map_err(io(&json))?;
    let paths = value_map_figure(&value_map(config, grid, g, title), &folder.join("value-map"))?;
    say!(out, "wrote {}, {}", json.display(), paths[0].display());
    Ok(())
}

fn value_map(config: &ExperimentConfig, grid: &MazeGrid, g: &GoalProfile, title: &str) -> ValueMap {
    let walls = grid.wall_mask();
    let gamma = config.critic.gamma;
    ValueMap {
        name: format!("{title}: value toward {:?}", g.goal_cell),
        walls,
        cells: g.cells.iter().map(|c| (c.cell.0, c.cell.1, c.mean)).collect(),
        goal: g.goal_cell,
        by_distance: g.by_distance.iter().map(|b| (b.distance, b.mean, b.stderr)).collect(),
        reference: (0..=g.max_distance)
            .map(|d| (d, gamma.powf(STEPS_PER_CELL * d as f64)))
            .collect(),
        reference_label: format!("{gamma}^({STEPS_PER_CELL:.0} d)"),
    }
}
