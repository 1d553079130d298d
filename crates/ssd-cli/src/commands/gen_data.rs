//! `ssd gen-data`: a Maze2D dataset by the D4RL procedure, or a Fetch dataset by GoFAR's.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::bail;
use ssd_env::fetch::GOFAR_EXPERT_FRACTION;
use ssd_env::{FetchCollectConfig, FetchTask, Maze2dCollectConfig, MazeLayout};
use ssd_train::config::EnvKind;
use ssd_train::datasets::{generate_fetch, generate_maze2d};

/// Flags of `ssd gen-data`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Environment: maze2d-umaze, maze2d-medium, maze2d-large, fetch-reach, fetch-push,
    /// fetch-slide or fetch-pick-and-place.
    pub env: EnvKind,
    /// Master seed (Maze2D: reset, targets, waypoint jitter and action noise; Fetch: every
    /// episode's seed).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output file [default: data/<env>.hdf5].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Overwrite an existing output file.
    #[arg(long)]
    pub force: bool,
    /// Maze2D: steps to record [default: 1M umaze, 2M medium, 4M large].
    #[arg(long)]
    pub samples: Option<usize>,
    /// Maze2D: standard deviation of Gaussian action noise; 0 turns it off [default: 0.5,
    /// D4RL's `--noisy`, with which the released -v1 files were made].
    #[arg(long)]
    pub noise: Option<f64>,
    /// Fetch: episodes of 50 observations and 49 actions [default: 20000, the paper's 1M
    /// transitions].
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Fetch: fraction of scripted-expert episodes; the rest are uniform random [default: 0.1,
    /// GoFAR's 90% random + 10% expert; Reach 0, random only].
    #[arg(long)]
    pub expert_fraction: Option<f64>,
    /// Fetch: standard deviation of Gaussian noise on each of the expert's actions, before
    /// they are clipped to [-1, 1] (ours, a diagnostic: the scripted expert stands exactly
    /// still at the goal and often acts at the bounds) [default: 0, none].
    #[arg(long)]
    pub expert_noise: Option<f64>,
    /// Fetch: worker threads [default: all cores]; the data do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let env = args.env;
    let maze = [("--samples", args.samples.is_some()), ("--noise", args.noise.is_some())];
    let fetch = [
        ("--episodes", args.episodes.is_some()),
        ("--expert-fraction", args.expert_fraction.is_some()),
        ("--expert-noise", args.expert_noise.is_some()),
        ("--threads", args.threads.is_some()),
    ];
    let (others, family, takes) = match env {
        EnvKind::Maze2d(_) => (&fetch[..], "Fetch", "--samples and --noise"),
        EnvKind::Fetch(_) => (&maze[..], "Maze2D", "--episodes and --expert-fraction"),
    };
    if let Some((flag, _)) = others.iter().find(|(_, given)| *given) {
        bail!("{flag} is a {family} option; {env} takes {takes}");
    }
    let out = args.out.clone().unwrap_or_else(|| crate::default_dataset_path(env.name()));
    if out.exists() && !args.force {
        bail!("{} exists; pass --force to overwrite it", out.display());
    }
    let bars = super::Bars::default();
    match env {
        EnvKind::Maze2d(layout) => generate_maze2d(&maze_config(layout, &args)?, &out, &bars)?,
        EnvKind::Fetch(task) => generate_fetch(&fetch_config(task, &args)?, &out, &bars)?,
    }
    Ok(ExitCode::SUCCESS)
}

/// The Maze2D collection settings from the flags: D4RL's, with the flags' changes.
fn maze_config(layout: MazeLayout, args: &Args) -> anyhow::Result<Maze2dCollectConfig> {
    let noise = args.noise.unwrap_or(ssd_env::maze2d::D4RL_ACTION_NOISE);
    if !(noise >= 0.0 && noise.is_finite()) {
        bail!("--noise must be a finite number >= 0, got {noise}");
    }
    if args.samples == Some(0) {
        bail!("--samples must be at least 1");
    }
    Ok(Maze2dCollectConfig {
        n_samples: args.samples.unwrap_or(layout.default_samples()),
        seed: args.seed,
        action_noise: noise,
        ..Maze2dCollectConfig::d4rl(layout)
    })
}

/// The Fetch collection settings from the flags: GoFAR's, with the flags' changes.
fn fetch_config(task: FetchTask, args: &Args) -> anyhow::Result<FetchCollectConfig> {
    let gofar = FetchCollectConfig::gofar(task);
    let expert_fraction = args.expert_fraction.unwrap_or(gofar.expert_fraction);
    if !(0.0..=1.0).contains(&expert_fraction) {
        bail!("--expert-fraction must be in [0, 1], got {expert_fraction}");
    }
    if !task.has_object() && args.expert_fraction.is_none() {
        tracing::info!(
            "{task}: random episodes only, as in GoFAR (--expert-fraction {GOFAR_EXPERT_FRACTION} \
             adds expert ones)"
        );
    }
    if args.episodes == Some(0) || args.threads == Some(0) {
        bail!("--episodes and --threads must be at least 1");
    }
    let expert_noise = args.expert_noise.unwrap_or(gofar.expert_noise);
    if !(expert_noise >= 0.0 && expert_noise.is_finite()) {
        bail!("--expert-noise must be a finite number >= 0, got {expert_noise}");
    }
    Ok(FetchCollectConfig {
        n_episodes: args.episodes.unwrap_or(gofar.n_episodes),
        seed: args.seed,
        expert_fraction,
        expert_noise,
        threads: args
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        ..gofar
    })
}
