//! `ssd baseline`: one of the paper's baselines trained and evaluated on our data, in SSD's
//! evaluation loop (`ssd-baselines`).

use std::path::PathBuf;
use std::process::ExitCode;

use ssd_baselines::train::run_fetch;
use ssd_baselines::{FetchConfig, FetchMethod};
use ssd_env::FetchTask;
use ssd_plan::FetchEvalConfig;

/// Flags of `ssd baseline`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The method, as GoFAR's framework runs it: `gcsl` (goal-conditioned supervised learning),
    /// `wgcsl` (GCSL weighted by a TD critic's advantage), `gofar` (occupancy matching with a
    /// discriminator's reward), `am` (Actionable Models: goal chaining, conservative term) or
    /// `ddpg` (offline DDPG + HER).
    pub method: FetchMethod,
    /// A Fetch task: fetch-reach, fetch-push, fetch-pick-and-place or fetch-slide.
    pub env: FetchTask,
    /// The dataset [default: data/<env>.hdf5, from `cargo xtask gen-data <env>`].
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Gradient updates [default: GoFAR's 40,000; the quick and the paper profile alike].
    #[arg(long)]
    pub updates: Option<usize>,
    /// Transitions per update [default: GoFAR's 512].
    #[arg(long)]
    pub batch_size: Option<usize>,
    /// Seed of the weights and batches (the training seed), and of the evaluation's episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Train and act on the first this many observation dims only [default: all, as GoFAR;
    /// SSD's Fetch configs keep 11].
    #[arg(long)]
    pub keep_obs_dims: Option<usize>,
    /// WGCSL: drop the `gamma^d` factor of its weights (the WGCSL authors' advice for random
    /// datasets of the harder tasks; GoFAR's code keeps it).
    #[arg(long)]
    pub no_discount_weights: bool,
    /// Evaluation episodes.
    #[arg(long, default_value_t = 50)]
    pub episodes: usize,
    /// Where to write the run's settings and evaluation as JSON.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let data = args.data.unwrap_or_else(|| crate::default_dataset_path(args.env.name()));
    if args.no_discount_weights && args.method != FetchMethod::Wgcsl {
        anyhow::bail!(
            "--no-discount-weights is a WGCSL setting; {} has no such weights",
            args.method
        );
    }
    let defaults = FetchConfig::of(args.method);
    let config = FetchConfig {
        updates: args.updates.unwrap_or(defaults.updates),
        batch_size: args.batch_size.unwrap_or(defaults.batch_size),
        seed: args.seed,
        keep_obs_dims: args.keep_obs_dims,
        discount_weights: !args.no_discount_weights,
        ..defaults
    };
    let eval = FetchEvalConfig {
        episodes: args.episodes,
        target_v: 1.0,
        replan_every: 1,
        seed: args.seed,
    };
    let bar = super::progress_bar(config.updates as u64, &format!("{} {}", args.method, args.env));
    let run = run_fetch(&data, args.env, (&config, eval), |u, loss| {
        bar.set_position(u as u64);
        if u % 500 == 0 {
            bar.set_message(format!("{} {}: loss {loss:.4}", args.method, args.env));
        }
    });
    bar.finish_and_clear();
    let run = run?;
    println!("{}", run.summary());
    println!("{}", run.agreement.summary());
    if let Some(out) = &args.out {
        std::fs::write(out, serde_json::to_string_pretty(&run)?)?;
        tracing::info!("wrote {}", out.display());
    }
    Ok(ExitCode::SUCCESS)
}
