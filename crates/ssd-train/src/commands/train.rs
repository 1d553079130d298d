//! `ssd train`: prepare an experiment (config, dataset) and train SSD on it.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use ssd_data::D4rlDataset;
use ssd_train::config::ExperimentConfig;
use ssd_train::datasets::prepare_data;

use super::gen_data::generate;

/// Flags of `ssd train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Experiment name: a file `configs/<name>.toml` (e.g. maze2d-umaze).
    pub experiment: String,
    /// Use this config file instead of `configs/<experiment>.toml`.
    #[arg(long)]
    pub config: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let config_path = args
        .config
        .unwrap_or_else(|| PathBuf::from("configs").join(format!("{}.toml", args.experiment)));
    if !config_path.exists() {
        let known = known_experiments();
        anyhow::bail!(
            "no config {} for experiment {:?}; known experiments: {}",
            config_path.display(),
            args.experiment,
            if known.is_empty() {
                "none (is this the project folder?)".into()
            } else {
                known.join(", ")
            }
        );
    }
    let config = ExperimentConfig::load(&config_path)?;
    let layout = config.layout(&config_path)?;
    let path = &config.dataset.path;
    if !path.exists() {
        tracing::info!("dataset {} is absent: generating it by the D4RL procedure", path.display());
        generate(&config.collect_config(layout), path)?;
    }
    let data = D4rlDataset::read(path).with_context(|| {
        format!("the dataset of {} is unusable; delete it to regenerate it", config_path.display())
    })?;
    tracing::info!("dataset {} is present: {} rows", path.display(), data.len());
    let prepared = prepare_data(&config, data, path)?;
    tracing::info!(
        "episodes ({:?}): {} of {}..{} steps (mean {:.1}); {} windows of {} steps; {} stale rows repaired",
        config.dataset.segmentation,
        prepared.store.episodes().len(),
        prepared.lengths.0,
        prepared.lengths.2,
        prepared.lengths.1,
        prepared.n_windows,
        config.sampler.horizon + 1,
        prepared.repaired,
    );
    println!(
        "{}: the dataset is ready at {}. Training is not available yet: the SSD trainer \
         (issue \"ssd-train: Algorithm 1 end to end\") has not landed.",
        args.experiment,
        path.display()
    );
    Ok(ExitCode::SUCCESS)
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
