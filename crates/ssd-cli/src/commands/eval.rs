//! `ssd eval`: plan with a run's newest checkpoint and report D4RL's normalised score (Maze2D)
//! or success, discounted return and final distance (Fetch).

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use ssd_env::MazeTask;
use ssd_train::config::{EnvKind, ExperimentConfig};
use ssd_train::eval::{evaluate_run_checkpoint, write_reports};
use ssd_train::run::RunDir;

/// Flags of `ssd eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A run folder, e.g. `runs/maze2d-umaze/default`.
    pub run: PathBuf,
    /// Episodes per protocol (all planned in lockstep batches; default: the config's
    /// `eval.episodes`).
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Target value v of the plans (default: the config's `eval.target_v`; the paper's:
    /// umaze 0.2, medium 0.05, large 0.1, Reach 1.0, PickAndPlace 0.2, Push 0.025, Slide 0.05).
    /// In (0, 1].
    #[arg(long, value_parser = super::target_value)]
    pub target_v: Option<f32>,
    /// Only the Multi2D protocol (a random goal per episode).
    #[arg(long, conflicts_with = "single")]
    pub multi: bool,
    /// Only the single-task protocol (the fixed goal).
    #[arg(long)]
    pub single: bool,
    /// Steps of a plan followed before replanning (default: the config's `eval.replan_every`;
    /// when unset h / 2 for Maze2D, the authors', and 1 for Fetch, the paper's)
    #[arg(long)]
    pub replan_every: Option<usize>,
    /// Override fields of the run's config for this evaluation, e.g.
    /// `--set diffusion.step_noise_scale=0.5` (repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub sets: Vec<String>,
    /// The burn backend to plan on, short for `--set train.backend=NAME` (`flex`, `ndarray`,
    /// `wgpu`, `cuda`).
    #[arg(long, value_name = "NAME")]
    pub backend: Option<String>,
    /// Seed of the episodes and of the sampling noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Where to write the reports as JSON (default: `eval.json` in the checkpoint folder, which
    /// replaces the one written when training ended).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let run = RunDir::create(&args.run)?;
    let mut sets = args.sets.clone();
    sets.extend(args.backend.iter().map(|b| format!("train.backend={b}")));
    let config =
        ExperimentConfig::load(run.config_path())?.resolve(None, &sets, &run.config_path())?;
    let checkpoint = run
        .latest_checkpoint()?
        .with_context(|| format!("{} has no complete checkpoint", args.run.display()))?;
    println!("{}", checkpoint.display());
    let episodes = args.episodes.unwrap_or(config.eval.episodes);
    let out = args.out.clone().unwrap_or_else(|| checkpoint.join("eval.json"));
    if let EnvKind::Fetch(task) = config.env_kind()
        && (args.multi || args.single)
    {
        anyhow::bail!("--single and --multi are the Maze2D protocols; {task} has one");
    }
    let tasks: &[MazeTask] = match (args.single, args.multi) {
        (false, true) => &[MazeTask::MultiGoal],
        (true, false) => &[MazeTask::SingleGoal],
        _ => &[],
    };
    let reports = evaluate_run_checkpoint(
        &checkpoint,
        &config,
        tasks,
        episodes,
        (args.target_v, args.replan_every),
        args.seed,
    )?;
    for line in reports.summaries() {
        println!("{line}");
    }
    write_reports(&out, &reports)?;
    tracing::info!("wrote {}", out.display());
    Ok(ExitCode::SUCCESS)
}
