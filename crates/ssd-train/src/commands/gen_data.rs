//! `ssd gen-data`: a Maze2D dataset by the D4RL procedure.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, bail};
use ssd_env::{Maze2dCollectConfig, MazeLayout, collect_maze2d};
use ssd_train::datasets::{maze2d_attributes, maze2d_dataset};

use super::progress_bar;

/// Flags of `ssd gen-data`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Environment: maze2d-umaze, maze2d-medium or maze2d-large.
    pub env: String,
    /// Steps to record [default: 1M umaze, 2M medium, 4M large].
    #[arg(long)]
    pub samples: Option<usize>,
    /// Master seed of reset, targets, waypoint jitter and action noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Standard deviation of Gaussian action noise; 0 turns it off. The default, 0.5, is D4RL's
    /// `--noisy`, with which the released -v1 files were made.
    #[arg(long, default_value_t = ssd_env::maze2d::D4RL_ACTION_NOISE)]
    pub noise: f64,
    /// Output file [default: data/<env>.hdf5].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Overwrite an existing output file.
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let layout: MazeLayout = args.env.parse()?;
    if !(args.noise >= 0.0 && args.noise.is_finite()) {
        bail!("--noise must be a finite number >= 0, got {}", args.noise);
    }
    let config = Maze2dCollectConfig {
        n_samples: args.samples.unwrap_or(layout.default_samples()),
        seed: args.seed,
        action_noise: args.noise,
        ..Maze2dCollectConfig::d4rl(layout)
    };
    if config.n_samples == 0 {
        bail!("--samples must be at least 1");
    }
    let out = args.out.unwrap_or_else(|| crate::default_dataset_path(layout.name()));
    if out.exists() && !args.force {
        bail!("{} exists; pass --force to overwrite it", out.display());
    }
    generate(&config, &out)?;
    Ok(ExitCode::SUCCESS)
}

/// Generates and writes one dataset, with a progress bar and a closing log line.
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
