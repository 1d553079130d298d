//! An experiment from its name to a trained and evaluated run folder: the config resolved (file,
//! profile, overrides), the dataset made when absent and prepared, Algorithm 1 run into the
//! folder (resumably, stoppable between iterations), and the end-of-training evaluation written.
//! `ssd train` and every task of the reproduction grid go through here.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};

use ssd_data::{D4rlDataset, FetchDataset};
use ssd_env::FetchCollectConfig;

use crate::config::{EnvKind, ExperimentConfig};
use crate::datasets::{
    PreparedData, generate_fetch, generate_maze2d, prepare_data, prepare_fetch_data,
};
use crate::error::TrainError;
use crate::eval::{Reports, evaluate_run_checkpoint, write_reports};
use crate::progress::Progress;
use crate::run::RunDir;
use crate::trainer::TrainSummary;

/// The resolved config of `experiment` (`configs/<experiment>.toml` or `config_file`), with its
/// profile and `--set` overrides applied; a backend this build cannot run is an error here,
/// before any dataset work. Returns the config and its file.
pub fn resolve(
    experiment: &str,
    config_file: Option<&Path>,
    profile: Option<&str>,
    sets: &[String],
) -> Result<(ExperimentConfig, PathBuf), TrainError> {
    let config_path = config_file
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("configs").join(format!("{experiment}.toml")));
    if !config_path.exists() {
        let known = known_experiments(config_path.parent().unwrap_or(Path::new(".")));
        return Err(TrainError::UnknownExperiment {
            experiment: experiment.to_string(),
            path: config_path,
            known: if known.is_empty() {
                "none (is this the project folder?)".into()
            } else {
                known.join(", ")
            },
        });
    }
    let config = ExperimentConfig::load(&config_path)?.resolve(profile, sets, &config_path)?;
    config.train.backend.device()?;
    Ok((config, config_path))
}

/// The experiment names of the configs in `dir`, sorted.
fn known_experiments(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.strip_suffix(".toml").map(str::to_string))
        .collect();
    names.sort();
    names
}

/// The training data of `config`: its dataset file, generated first when absent (D4RL's
/// procedure for Maze2D, GoFAR's for Fetch, on all cores), read and prepared.
pub fn prepare_dataset(
    config: &ExperimentConfig,
    config_path: &Path,
    progress: &dyn Progress,
) -> Result<PreparedData, TrainError> {
    let env = config.env_kind();
    let path = &config.dataset.path;
    if !path.exists() {
        match env {
            EnvKind::Maze2d(layout) => {
                tracing::info!(
                    "dataset {} is absent: generating it by the D4RL procedure",
                    path.display()
                );
                generate_maze2d(&config.collect_config(layout)?, path, progress)?;
            }
            EnvKind::Fetch(task) => {
                tracing::info!(
                    "dataset {} is absent: generating it by GoFAR's procedure",
                    path.display()
                );
                let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
                let collect = config.fetch_collect_config(task, config_path)?;
                generate_fetch(&FetchCollectConfig { threads, ..collect }, path, progress)?;
            }
        }
    }
    check_provenance(config, config_path)?;
    let unusable = |source: ssd_data::DataError| TrainError::UnusableDataset {
        config: config_path.to_path_buf(),
        source,
    };
    let prepared = match env {
        EnvKind::Maze2d(_) => {
            let data = D4rlDataset::read(path).map_err(unusable)?;
            tracing::info!("dataset {} is present: {} rows", path.display(), data.len());
            prepare_data(config, data, path)?
        }
        EnvKind::Fetch(task) => {
            let data = FetchDataset::read(path).map_err(unusable)?;
            tracing::info!("dataset {} is present: {} episodes", path.display(), data.n_episodes);
            prepare_fetch_data(config, &data, task, path)?
        }
    };
    log_prepared(config, &prepared);
    Ok(prepared)
}

/// A dataset file we generated against what `config` would generate: one made with another
/// seed, size, noise or expert share is an error (its provenance names the difference), not data
/// trained on silently. Files without our provenance (D4RL's, GoFAR's) are taken as they are.
fn check_provenance(config: &ExperimentConfig, config_path: &Path) -> Result<(), TrainError> {
    let path = &config.dataset.path;
    let attributes = ssd_data::read_attributes(path)?;
    if !attributes.contains_key("generator") {
        return Ok(());
    }
    let expected: Vec<(&str, String)> = match config.env_kind() {
        EnvKind::Maze2d(layout) => match config.collect_config(layout) {
            Ok(c) => vec![
                ("env", layout.name().to_string()),
                ("seed", c.seed.to_string()),
                ("samples", c.n_samples.to_string()),
                ("action_noise", c.action_noise.to_string()),
            ],
            Err(_) => return Ok(()), // the config names no generation settings to compare
        },
        EnvKind::Fetch(task) => match config.fetch_collect_config(task, config_path) {
            Ok(c) => vec![
                ("env", task.name().to_string()),
                ("seed", c.seed.to_string()),
                ("episodes", c.n_episodes.to_string()),
                ("expert_fraction", c.expert_fraction.to_string()),
            ],
            Err(_) => return Ok(()),
        },
    };
    for (key, wanted) in expected {
        if let Some(found) = attributes.get(key).filter(|found| **found != wanted) {
            let config = config_path.display();
            let difference = format!("{key} = {found}, but {config} asks for {key} = {wanted}");
            return Err(TrainError::Provenance { path: path.clone(), difference });
        }
    }
    Ok(())
}

fn log_prepared(config: &ExperimentConfig, prepared: &PreparedData) {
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
}

/// Trains `config` on `prepared` in `run` (Algorithm 1, [`crate::trainer::train`]), from
/// scratch or (with `resume`) from its last checkpoint; the caller holds the run folder's lock
/// ([`RunDir::lock`]). Setting `stop` (a SIGTERM handler, say) checkpoints the current
/// iteration and ends the training with [`TrainError::Stopped`].
pub fn train(
    config: &ExperimentConfig,
    prepared: &PreparedData,
    (run, resume): (&RunDir, bool),
    stop: &AtomicBool,
    progress: &dyn Progress,
) -> Result<TrainSummary, TrainError> {
    let done = match run.latest_checkpoint()? {
        Some(latest) if resume => crate::run::checkpoint_step(&latest).unwrap_or(0),
        _ => 0,
    };
    progress.begin("train", config.train.steps as u64, done as u64);
    let summary = crate::trainer::train(config, prepared, run, resume, |m| {
        let note = m.step.is_multiple_of(config.train.log_every).then(|| {
            format!(
                "train: diffusion {:.4} critic {:.4} Q {:.3}",
                m.diffusion_loss, m.critic_loss, m.q_mean
            )
        });
        progress.advance(m.step as u64, note);
        if stop.load(Ordering::SeqCst) {
            std::ops::ControlFlow::Break(())
        } else {
            std::ops::ControlFlow::Continue(())
        }
    });
    progress.end();
    let summary = summary?;
    if summary.stopped {
        return Err(TrainError::Stopped {
            step: summary.steps,
            steps: config.train.steps,
            run: run.root().to_path_buf(),
        });
    }
    Ok(summary)
}

/// The evaluation `config` asks for when training ends (`eval.at_end`): both Maze2D protocols
/// or the Fetch task on the run's newest checkpoint, `eval.episodes` each on the training seed,
/// written to the checkpoint's `eval.json`. `None` when the config asks for none.
pub fn evaluate_at_end(
    config: &ExperimentConfig,
    run: &RunDir,
) -> Result<Option<Reports>, TrainError> {
    let Some(checkpoint) = run.latest_checkpoint()?.filter(|_| config.eval.at_end) else {
        return Ok(None);
    };
    let (episodes, seed) = (config.eval.episodes, config.train.seed);
    let reports = evaluate_run_checkpoint(&checkpoint, config, &[], episodes, (None, None), seed)?;
    write_reports(&checkpoint.join("eval.json"), &reports)?;
    tracing::info!("wrote {}", checkpoint.join("eval.json").display());
    Ok(Some(reports))
}
