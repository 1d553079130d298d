//! `ssd gen-data`: a Maze2D dataset by the D4RL procedure, or a Fetch dataset by GoFAR's.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use ssd_env::fetch::GOFAR_EXPERT_FRACTION;
use ssd_env::{
    FetchCollectConfig, FetchPolicy, FetchTask, Maze2dCollectConfig, MazeLayout, collect_fetch,
    collect_maze2d,
};
use ssd_train::datasets::{fetch_attributes, fetch_dataset, maze2d_attributes, maze2d_dataset};

use super::progress_bar;

/// Flags of `ssd gen-data`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Environment: maze2d-umaze, maze2d-medium, maze2d-large, fetch-reach, fetch-push,
    /// fetch-slide or fetch-pick-and-place.
    pub env: String,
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
    /// Fetch: worker threads [default: all cores]; the data do not depend on it.
    #[arg(long)]
    pub threads: Option<usize>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let out_for =
        |name: &str| args.out.clone().unwrap_or_else(|| crate::default_dataset_path(name));
    if let Ok(task) = args.env.parse::<FetchTask>() {
        for (flag, given) in
            [("--samples", args.samples.is_some()), ("--noise", args.noise.is_some())]
        {
            if given {
                bail!("{flag} is a Maze2D option; {task} takes --episodes and --expert-fraction");
            }
        }
        let config = fetch_config(task, &args)?;
        let out = out_for(task.name());
        check_out(&out, args.force)?;
        generate_fetch(&config, &out)?;
        return Ok(ExitCode::SUCCESS);
    }
    let layout: MazeLayout = args.env.parse().map_err(|_| {
        let known: Vec<&str> = MazeLayout::ALL
            .iter()
            .map(|l| l.name())
            .chain(FetchTask::ALL.iter().map(|t| t.name()))
            .collect();
        anyhow::anyhow!(
            "unknown environment {:?}; known environments: {}",
            args.env,
            known.join(", ")
        )
    })?;
    for (flag, given) in [
        ("--episodes", args.episodes.is_some()),
        ("--expert-fraction", args.expert_fraction.is_some()),
        ("--threads", args.threads.is_some()),
    ] {
        if given {
            bail!("{flag} is a Fetch option; {layout} takes --samples and --noise");
        }
    }
    let noise = args.noise.unwrap_or(ssd_env::maze2d::D4RL_ACTION_NOISE);
    if !(noise >= 0.0 && noise.is_finite()) {
        bail!("--noise must be a finite number >= 0, got {noise}");
    }
    let config = Maze2dCollectConfig {
        n_samples: args.samples.unwrap_or(layout.default_samples()),
        seed: args.seed,
        action_noise: noise,
        ..Maze2dCollectConfig::d4rl(layout)
    };
    if config.n_samples == 0 {
        bail!("--samples must be at least 1");
    }
    let out = out_for(layout.name());
    check_out(&out, args.force)?;
    generate(&config, &out)?;
    Ok(ExitCode::SUCCESS)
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
    let config = FetchCollectConfig {
        n_episodes: args.episodes.unwrap_or(gofar.n_episodes),
        seed: args.seed,
        expert_fraction,
        threads: args
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        ..gofar
    };
    if config.n_episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    if config.threads == 0 {
        bail!("--threads must be at least 1");
    }
    Ok(config)
}

fn check_out(out: &Path, force: bool) -> anyhow::Result<()> {
    if out.exists() && !force {
        bail!("{} exists; pass --force to overwrite it", out.display());
    }
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    Ok(())
}

/// Generates and writes one Maze2D dataset, with a progress bar and a closing log line.
pub fn generate(config: &Maze2dCollectConfig, out: &Path) -> anyhow::Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let bar = progress_bar(config.n_samples as u64, &format!("{} samples", config.layout));
    let start = Instant::now();
    let stream = collect_maze2d(config, 10_000, |n| bar.set_position(n as u64))?;
    bar.finish_and_clear();
    let collected = start.elapsed().as_secs_f64();
    let goals = stream.timeouts.iter().filter(|&&d| d).count();
    let data = maze2d_dataset(stream);
    let write_start = Instant::now();
    data.write(out, &maze2d_attributes(config))?;
    tracing::info!(
        "wrote {} ({} samples, {} navigation goals, seed {}, noise {}): collected at {:.0} samples/s in \
         {:.1} s, written in {:.1} s",
        out.display(),
        config.n_samples,
        goals,
        config.seed,
        config.action_noise,
        config.n_samples as f64 / collected,
        collected,
        write_start.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Generates and writes one Fetch dataset, with a progress bar and a closing log line.
pub fn generate_fetch(config: &FetchCollectConfig, out: &Path) -> anyhow::Result<()> {
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let bar = progress_bar(config.n_episodes as u64, &format!("{} episodes", config.task));
    let start = Instant::now();
    let episodes = collect_fetch(config, |_| bar.inc(1))?;
    bar.finish_and_clear();
    let collected = start.elapsed().as_secs_f64();
    let attributes = fetch_attributes(config, &episodes);
    let rate = |policy| episodes.success_rate(policy).map_or("-".into(), |r| format!("{r:.3}"));
    let (random, expert) = (rate(FetchPolicy::Random), rate(FetchPolicy::Expert));
    let data = fetch_dataset(episodes);
    let write_start = Instant::now();
    data.write(out, &attributes)?;
    tracing::info!(
        "wrote {} ({} episodes of {} observations, {} expert, seed {}; success: random {random}, \
         expert {expert}): collected at {:.0} episodes/s in {:.1} s on {} threads, written in {:.1} s",
        out.display(),
        config.n_episodes,
        config.obs_per_episode,
        config.n_expert(),
        config.seed,
        config.n_episodes as f64 / collected,
        collected,
        config.threads,
        write_start.elapsed().as_secs_f64()
    );
    Ok(())
}
