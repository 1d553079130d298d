//! `ssd diagnose`: why a Maze2D run plans badly, measured: how far its critic's value reaches
//! (`run`), and the same for a critic trained alone under any settings (`critic-fit`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use ssd_env::{CellIdx, MazeGrid, MazeTask};
use ssd_report::figures::{MazeDrawing, ValueMap, maze_plans_figure, value_map_figure};
use ssd_train::config::{EnvKind, ExperimentConfig};
use ssd_train::diagnose::{
    CriticFit, GoalProfile, ValueProfile, check_plans, fit_critic, sample_states,
};
use ssd_train::eval::{load_planner, sample_first_plans};
use ssd_train::run::{RunDir, load_critic};

/// Steps the D4RL controller's data takes to cross one cell, about (it moves ~0.03 per step):
/// the reference curve `gamma^(STEPS_PER_CELL * d)` of the figures.
const STEPS_PER_CELL: f64 = 1.0 / 0.03;

/// Subcommands of `ssd diagnose`.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// A Maze2D run's newest checkpoint: its critic's value toward the maze's goal per cell and
    /// against the geodesic distance (a figure and a table), and toward every free cell
    /// (Spearman's rank correlation of value and distance, and how many cells the value keeps
    /// falling); then the first plans of both protocols' episodes: how many cross a wall and how
    /// many end nearer the goal (figures of a dozen). Written to <RUN>/diagnostics/.
    Run(RunArgs),
    /// Train a fresh critic alone (Algorithm 1's critic step on the experiment's sampler, no
    /// diffusion model; minutes, where a run takes tens) and profile its value every few updates:
    /// the experiment behind the critic's settings, e.g. `ssd diagnose critic-fit maze2d-large
    /// --set critic.gamma=0.99`.
    CriticFit(FitArgs),
}

/// Flags of `ssd diagnose run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The run folder, e.g. runs/maze2d-large/default.
    pub run: PathBuf,
    /// Dataset states sampled for the profile.
    #[arg(long, default_value_t = 20_000)]
    pub states: usize,
    /// Where to write (default: <RUN>/diagnostics).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Episodes whose first plans are checked against the walls, per protocol.
    #[arg(long, default_value_t = 50)]
    pub plans: usize,
    /// Target value of those plans (default: the config's `eval.target_v`), in (0, 1].
    #[arg(long, value_parser = super::target_value)]
    pub target_v: Option<f32>,
    /// Seed of those episodes and of the sampling noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A checkpoint of the run by name, e.g. `step-00010000` (default: the newest).
    #[arg(long)]
    pub checkpoint: Option<String>,
}

/// Flags of `ssd diagnose critic-fit`.
#[derive(Debug, clap::Args)]
pub struct FitArgs {
    /// Experiment name: a Maze2D config `configs/<name>.toml`.
    pub experiment: String,
    /// Use this config file instead of `configs/<experiment>.toml`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Apply the config's `[profiles.<name>]` overrides.
    #[arg(long)]
    pub profile: Option<String>,
    /// Override any field, e.g. `--set critic.tau=0.05` (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub sets: Vec<String>,
    /// Critic updates (default: the config's train.steps times critic.updates_per_step).
    #[arg(long)]
    pub updates: Option<usize>,
    /// Profile every this many updates.
    #[arg(long, default_value_t = 1000)]
    pub every: usize,
    /// Dataset states sampled for each profile.
    #[arg(long, default_value_t = 8_000)]
    pub states: usize,
    /// Where to write the final profile and figure (default: runs/<env>/critic-fit).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    match command {
        Command::Run(args) => diagnose_run(args),
        Command::CriticFit(args) => critic_fit(args),
    }
}

fn diagnose_run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let dir = RunDir::create(&args.run)?;
    let config_path = dir.config_path();
    let config = ExperimentConfig::load(&config_path)?;
    let grid = maze_grid(&config)?;
    let checkpoint = match &args.checkpoint {
        Some(name) => {
            let all = dir.checkpoints()?;
            all.iter()
                .find(|c| c.file_name().is_some_and(|n| n == name.as_str()))
                .cloned()
                .with_context(|| {
                    let names: Vec<String> = all
                        .iter()
                        .filter_map(|c| Some(c.file_name()?.to_string_lossy().into_owned()))
                        .collect();
                    format!(
                        "{} has no checkpoint {name}; it has: {}",
                        args.run.display(),
                        names.join(", ")
                    )
                })?
        }
        None => dir
            .latest_checkpoint()?
            .with_context(|| format!("{} has no checkpoint yet", args.run.display()))?,
    };
    let prepared = super::train::prepare_dataset(&config, &config_path)?;
    let shape = ssd_train::trainer::trajectory_shape(&config, &prepared);
    let device = ssd_model::BackendKind::Flex.device()?;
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
    let out = args.out.clone().unwrap_or_else(|| match &args.checkpoint {
        Some(name) => args.run.join("diagnostics").join(name),
        None => args.run.join("diagnostics"),
    });
    let title = format!("{}, {step}", config.env);
    report(&config, &grid, &profile, &title, &out)?;
    check_first_plans(&checkpoint, &config, &grid, &args, &title, &out)?;
    Ok(ExitCode::SUCCESS)
}

/// Samples the first plan of `args.plans` episodes per protocol, prints how many cross a wall
/// and how many end nearer the goal, and draws a dozen of each in `plans-<protocol>.png`.
fn check_first_plans(
    checkpoint: &Path,
    config: &ExperimentConfig,
    grid: &MazeGrid,
    args: &RunArgs,
    title: &str,
    out: &Path,
) -> anyhow::Result<()> {
    let (model, diffusion, normalizers, _) = load_planner(checkpoint, config)?;
    let layout = config.layout(checkpoint)?;
    let v = args.target_v.unwrap_or(config.eval.target_v);
    let mut checks = Vec::new();
    for (task, name) in [(MazeTask::SingleGoal, "single-task"), (MazeTask::MultiGoal, "multi-task")]
    {
        let planner = ssd_plan::Planner::new(&model, &diffusion, &normalizers);
        let plans = sample_first_plans(&planner, (layout, task), args.plans, v, args.seed)?;
        let check = check_plans(grid, &plans);
        println!(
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
            plans: plans.iter().take(12).cloned().map(ssd_train::eval::plan_path).collect(),
        };
        maze_plans_figure(&drawing, &out.join(format!("plans-{name}")))?;
        checks.push((name, check));
    }
    let json = out.join("plan-check.json");
    std::fs::write(&json, serde_json::to_string_pretty(&checks)?)
        .with_context(|| format!("writing {}", json.display()))?;
    Ok(())
}

fn critic_fit(args: FitArgs) -> anyhow::Result<ExitCode> {
    let (config, config_path) = super::train::resolve_experiment(
        &args.experiment,
        args.config.as_deref(),
        args.profile.as_deref(),
        &args.sets,
        None,
    )?;
    let grid = maze_grid(&config)?;
    let prepared = super::train::prepare_dataset(&config, &config_path)?;
    let updates = args.updates.unwrap_or(config.train.steps * config.critic.updates_per_step);
    let fit = CriticFit {
        grid: &grid,
        goal_cells: goal_cells(&grid),
        states: args.states,
        updates,
        every: args.every,
    };
    println!(
        "critic-only fit of {} ({} updates, batch {}, gamma {}, tau {} every {}, heads {:?})",
        config.env,
        updates,
        config.sampler.batch_size,
        config.critic.gamma,
        config.critic.tau,
        config.critic.target_every,
        config.critic.target_heads,
    );
    println!(
        "updates  td loss   Q mean  rank corr (all goals)  reach (all)  rank corr (G)  reach (G)    s"
    );
    let (_, profile) = fit_critic(&config, &prepared.store, &fit, |p| {
        println!(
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
    let out = args
        .out
        .unwrap_or_else(|| PathBuf::from("runs").join(config.env.name()).join("critic-fit"));
    report(
        &config,
        &grid,
        &profile,
        &format!("{}, critic alone, {updates} updates", config.env),
        &out,
    )?;
    Ok(ExitCode::SUCCESS)
}

/// The maze of a Maze2D config (the diagnostics are Maze2D's for now).
fn maze_grid(config: &ExperimentConfig) -> anyhow::Result<MazeGrid> {
    match config.env_kind() {
        EnvKind::Maze2d(layout) => Ok(layout.grid()),
        EnvKind::Fetch(task) => bail!(
            "ssd diagnose measures the critic against geodesic distances in a maze; {task} has no \
             maze (its diagnostics are not written yet)"
        ),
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
    grid: &MazeGrid,
    profile: &ValueProfile,
    title: &str,
    out: &Path,
) -> anyhow::Result<()> {
    let g = &profile.goals[0];
    println!(
        "value toward the goal cell {:?} (min(Q1, Q2) of dataset states and actions):",
        g.goal_cell
    );
    println!("distance (cells)  states  mean value  s.e.     gamma^({STEPS_PER_CELL:.0} d)");
    for b in &g.by_distance {
        let reference = config.critic.gamma.powf(STEPS_PER_CELL * b.distance as f64);
        println!(
            "{:16}  {:6}  {:10.4}  {:7.4}  {:10.4}",
            b.distance, b.count, b.mean, b.stderr, reference
        );
    }
    println!(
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
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let json = out.join("value-profile.json");
    std::fs::write(&json, serde_json::to_string_pretty(profile)?)
        .with_context(|| format!("writing {}", json.display()))?;
    let paths = value_map_figure(&value_map(config, grid, g, title), &out.join("value-map"))?;
    println!("wrote {}, {}", json.display(), paths[0].display());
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
