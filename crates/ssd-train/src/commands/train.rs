//! `ssd train`: prepare an experiment (config, dataset) and train SSD on it.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use ssd_data::{D4rlDataset, FetchDataset};
use ssd_env::FetchCollectConfig;
use ssd_train::config::{EnvKind, ExperimentConfig};
use ssd_train::datasets::{prepare_data, prepare_fetch_data};
use ssd_train::run::RunDir;

use super::gen_data::{generate, generate_fetch};

/// Flags of `ssd train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Experiment name: a file `configs/<name>.toml` (maze2d-umaze, maze2d-medium,
    /// maze2d-large, fetch-reach, fetch-push, fetch-pick-and-place, fetch-slide).
    pub experiment: String,
    /// Use this config file instead of `configs/<experiment>.toml`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Apply the config's `[profiles.<name>]` overrides (the file as written is the quick
    /// profile; `paper` is the paper's model size and iterations, meant for a GPU).
    #[arg(long)]
    pub profile: Option<String>,
    /// Override any field, e.g. `--set train.steps=2000 --set model.preset=tiny` (applied after
    /// the profile; repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub sets: Vec<String>,
    /// The burn backend, short for `--set train.backend=NAME`: `flex` (CPU, the default),
    /// `ndarray` (CPU) or `wgpu` (GPU; build with `cargo build --release -p ssd-train
    /// --features wgpu`).
    #[arg(long, value_name = "NAME")]
    pub backend: Option<String>,
    /// Run name: the run folder is `<runs>/<env>/<name>/` (letters, digits, `.`, `_` and `-`;
    /// no path).
    #[arg(long, default_value = "default", value_parser = run_name)]
    pub name: String,
    /// Folder of the run folders.
    #[arg(long, default_value = "runs")]
    pub runs: PathBuf,
    /// Continue the run from its last checkpoint (with the same config).
    #[arg(long)]
    pub resume: bool,
    /// Only prepare the dataset, do not train.
    #[arg(long)]
    pub prepare_only: bool,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let (config, config_path) = resolve_experiment(
        &args.experiment,
        args.config.as_deref(),
        args.profile.as_deref(),
        &args.sets,
        args.backend.as_deref(),
    )?;
    let path = &config.dataset.path;
    let prepared = prepare_dataset(&config, &config_path)?;
    if args.prepare_only {
        println!("{}: the dataset is ready at {}", args.experiment, path.display());
        return Ok(ExitCode::SUCCESS);
    }

    let run = RunDir::create(args.runs.join(config.env.name()).join(&args.name))?;
    let command_line: Vec<String> = std::env::args().collect();
    let _writer = run.lock(&command_line.join(" "))?;
    let bar = super::progress_bar(config.train.steps as u64, "train");
    if args.resume
        && let Some(latest) = run.latest_checkpoint()?
    {
        let step = latest.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        bar.set_position(step.trim_start_matches("step-").parse().unwrap_or(0));
    }
    let terminated = sigterm::catch();
    let summary = ssd_train::trainer::train(&config, &prepared, &run, args.resume, |m| {
        bar.set_position(m.step as u64);
        if m.step.is_multiple_of(config.train.log_every) {
            bar.set_message(format!(
                "train: diffusion {:.4} critic {:.4} Q {:.3}",
                m.diffusion_loss, m.critic_loss, m.q_mean
            ));
        }
        if terminated.load(std::sync::atomic::Ordering::SeqCst) {
            std::ops::ControlFlow::Break(())
        } else {
            std::ops::ControlFlow::Continue(())
        }
    });
    sigterm::release();
    bar.finish_and_clear();
    let summary = summary?;
    if summary.stopped {
        anyhow::bail!(
            "stopped by SIGTERM after iteration {} of {}, its checkpoint written in {}; continue \
             the run with --resume",
            summary.steps,
            config.train.steps,
            run.root().display()
        );
    }
    println!(
        "{}: {} iterations in {} ({} new in {:.1} s, {:.2} it/s); last: {}",
        args.experiment,
        summary.steps,
        run.root().display(),
        summary.new_steps,
        summary.seconds,
        summary.new_steps as f64 / summary.seconds.max(1e-9),
        summary.last.map(|m| serde_json::to_string(&m).unwrap_or_default()).unwrap_or_default(),
    );
    if config.eval.at_end
        && let Some(checkpoint) = run.latest_checkpoint()?
    {
        let (episodes, seed) = (config.eval.episodes, config.train.seed);
        let reports = ssd_train::eval::evaluate_run_checkpoint(
            &checkpoint,
            &config,
            &[],
            episodes,
            (None, None),
            seed,
        )?;
        for line in reports.summaries() {
            println!("{line}");
        }
        ssd_train::eval::write_reports(&checkpoint.join("eval.json"), &reports)?;
        tracing::info!("wrote {}", checkpoint.join("eval.json").display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The resolved config of `experiment` (`configs/<experiment>.toml` or `config_file`), with its
/// profile, `--set` overrides and backend applied; a backend this build cannot run is an error
/// here, before any dataset work. Returns the config and its file.
pub fn resolve_experiment(
    experiment: &str,
    config_file: Option<&std::path::Path>,
    profile: Option<&str>,
    sets: &[String],
    backend: Option<&str>,
) -> anyhow::Result<(ExperimentConfig, PathBuf)> {
    let config_path = config_file
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("configs").join(format!("{experiment}.toml")));
    if !config_path.exists() {
        let known = known_experiments();
        anyhow::bail!(
            "no config {} for experiment {:?}; known experiments: {}",
            config_path.display(),
            experiment,
            if known.is_empty() {
                "none (is this the project folder?)".into()
            } else {
                known.join(", ")
            }
        );
    }
    let mut sets = sets.to_vec();
    sets.extend(backend.iter().map(|b| format!("train.backend={b}")));
    let config = ExperimentConfig::load(&config_path)?.resolve(profile, &sets, &config_path)?;
    config.train.backend.device()?;
    Ok((config, config_path))
}

/// The training data of `config`: its dataset file, generated first when absent (D4RL's
/// procedure for Maze2D, GoFAR's for Fetch), read and prepared.
pub fn prepare_dataset(
    config: &ExperimentConfig,
    config_path: &std::path::Path,
) -> anyhow::Result<ssd_train::datasets::PreparedData> {
    let env = config.env_kind();
    let path = &config.dataset.path;
    if !path.exists() {
        match env {
            EnvKind::Maze2d(layout) => {
                tracing::info!(
                    "dataset {} is absent: generating it by the D4RL procedure",
                    path.display()
                );
                generate(&config.collect_config(layout)?, path)?;
            }
            EnvKind::Fetch(task) => {
                tracing::info!(
                    "dataset {} is absent: generating it by GoFAR's procedure",
                    path.display()
                );
                let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
                let collect = config.fetch_collect_config(task, config_path)?;
                generate_fetch(&FetchCollectConfig { threads, ..collect }, path)?;
            }
        }
    }
    let unusable = || {
        format!("the dataset of {} is unusable; delete it to regenerate it", config_path.display())
    };
    let prepared = match env {
        EnvKind::Maze2d(_) => {
            let data = D4rlDataset::read(path).with_context(unusable)?;
            tracing::info!("dataset {} is present: {} rows", path.display(), data.len());
            prepare_data(config, data, path)?
        }
        EnvKind::Fetch(task) => {
            let data = FetchDataset::read(path).with_context(unusable)?;
            tracing::info!("dataset {} is present: {} episodes", path.display(), data.n_episodes);
            prepare_fetch_data(config, &data, task, path)?
        }
    };
    let cut = match &config.dataset.segmentation {
        Some(segmentation) => format!("{segmentation:?}"),
        None => "one per recorded episode".into(),
    };
    tracing::info!(
        "episodes ({cut}): {} of {}..{} steps (mean {:.1}, {} observation dims); {} windows of \
         {} steps; {} stale rows repaired",
        prepared.store.episodes().len(),
        prepared.lengths.0,
        prepared.lengths.2,
        prepared.lengths.1,
        prepared.store.obs_dim(),
        prepared.n_windows,
        config.sampler.horizon + 1,
        prepared.repaired,
    );
    Ok(prepared)
}

/// SIGTERM (what Slurm and most schedulers send before they preempt or cancel a job) during
/// training: a flag the training loop checks after each iteration, checkpointing and stopping.
mod sigterm {
    use std::sync::atomic::{AtomicBool, Ordering};

    static TERMINATED: AtomicBool = AtomicBool::new(false);

    extern "C" fn on_signal(_: libc::c_int) {
        // A store to an atomic is async-signal-safe.
        TERMINATED.store(true, Ordering::SeqCst);
    }

    /// Catches SIGTERM from now on; the flag it sets.
    pub fn catch() -> &'static AtomicBool {
        // SAFETY: the handler only stores to an atomic.
        unsafe { libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t) };
        &TERMINATED
    }

    /// SIGTERM ends the program again (after training: evaluations are not resumable).
    pub fn release() {
        // SAFETY: installs the default disposition.
        unsafe { libc::signal(libc::SIGTERM, libc::SIG_DFL) };
    }
}

/// A run name that stays inside the runs folder: a plain name, not a path.
fn run_name(s: &str) -> Result<String, String> {
    let plain = s.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c));
    if s.is_empty() || !plain || s.starts_with('.') {
        return Err(format!(
            "{s:?} is not a run name: use letters, digits, '.', '_' and '-', not starting with \
             '.' (the run folder is <runs>/<env>/<name>/)"
        ));
    }
    Ok(s.to_string())
}

fn known_experiments() -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir("configs")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.strip_suffix(".toml").map(str::to_string))
        .collect();
    names.sort();
    names
}
