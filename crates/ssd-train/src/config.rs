//! Experiment configurations: one TOML file per environment under `configs/`.
//!
//! Unknown keys are errors (with their line and column), so a typo never silently falls back to
//! a default.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use ssd_data::{NormalizerKind, SamplerConfig, Segmentation, StaleObservations};
use ssd_env::{Maze2dCollectConfig, MazeLayout};

use crate::error::TrainError;

/// A whole experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Environment name, e.g. `maze2d-umaze`.
    pub env: String,
    /// The offline dataset.
    pub dataset: DatasetConfig,
    /// Windows, goal relabelling and padding for Algorithm 1.
    pub sampler: SamplerConfig,
}

/// Where the dataset lives and how to generate it when it is absent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    /// HDF5 file, relative to the project folder.
    pub path: PathBuf,
    /// Steps to generate (D4RL/paper: umaze 1M, medium 2M, large 4M).
    pub samples: usize,
    /// Generator seed.
    pub seed: u64,
    /// Standard deviation of the generator's action noise (D4RL `-v1`: 0.5; 0 = none).
    pub action_noise: f64,
    /// How the stream is cut into episodes.
    pub segmentation: Segmentation,
    /// What to do with D4RL's stale rows after each timeout.
    pub stale_observations: StaleObservations,
    /// Normaliser of the diffusion model's inputs (paper: min-max to [-1, 1]).
    pub normalizer: NormalizerKind,
}

impl ExperimentConfig {
    /// Reads and checks a config file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, TrainError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| TrainError::Config {
            path: path.into(),
            message: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, path)
    }

    /// Parses config text; `path` is only used in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, TrainError> {
        let config: ExperimentConfig = toml::from_str(text)
            .map_err(|e| TrainError::Config { path: path.into(), message: e.to_string() })?;
        config.layout(path)?;
        if !(config.dataset.action_noise >= 0.0 && config.dataset.action_noise.is_finite()) {
            return Err(TrainError::Config {
                path: path.into(),
                message: format!(
                    "dataset.action_noise must be a finite number >= 0, got {}",
                    config.dataset.action_noise
                ),
            });
        }
        if config.dataset.samples == 0 {
            return Err(TrainError::Config {
                path: path.into(),
                message: "dataset.samples must be at least 1".into(),
            });
        }
        Ok(config)
    }

    /// The Maze2D layout named by `env`.
    pub fn layout(&self, path: &Path) -> Result<MazeLayout, TrainError> {
        self.env.parse().map_err(|e: ssd_env::EnvError| TrainError::Config {
            path: path.into(),
            message: format!("env: {e}"),
        })
    }

    /// The generator settings for the dataset.
    pub fn collect_config(&self, layout: MazeLayout) -> Maze2dCollectConfig {
        Maze2dCollectConfig {
            n_samples: self.dataset.samples,
            seed: self.dataset.seed,
            action_noise: self.dataset.action_noise,
            ..Maze2dCollectConfig::d4rl(layout)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
env = "maze2d-umaze"
[dataset]
path = "data/maze2d-umaze.hdf5"
samples = 1000
seed = 0
action_noise = 0.5
segmentation = { rule = "ssd-authors", radius = 0.5, max_len = 250 }
stale_observations = "repair"
normalizer = "min-max"
[sampler]
horizon = 64
batch_size = 128
in_window_prob = 0.5
pad_after_goal = true
windows = "inside"
seed = 0
"#;

    #[test]
    fn parses_the_good_config() {
        let c = ExperimentConfig::parse(GOOD, Path::new("x.toml")).unwrap();
        assert_eq!(c.layout(Path::new("x.toml")).unwrap(), MazeLayout::Umaze);
        assert_eq!(c.collect_config(MazeLayout::Umaze).n_samples, 1000);
        assert_eq!(c.dataset.segmentation, Segmentation::ssd_authors_maze2d(300));
        assert_eq!(c.sampler.horizon, 64);
    }

    #[test]
    fn the_shipped_configs_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            ExperimentConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
            n += 1;
        }
        assert_eq!(n, 3);
    }

    #[test]
    fn unknown_segmentation_rule_is_named() {
        let bad = GOOD.replace("ssd-authors", "ssd-author");
        let err = ExperimentConfig::parse(&bad, Path::new("x.toml")).unwrap_err().to_string();
        assert!(err.contains("ssd-author") && err.contains("line 8"), "{err}");
    }

    #[test]
    fn unknown_key_names_key_and_line() {
        let bad = GOOD.replace("seed = 0", "sead = 0");
        let err =
            ExperimentConfig::parse(&bad, Path::new("configs/x.toml")).unwrap_err().to_string();
        assert!(err.contains("configs/x.toml"), "{err}");
        assert!(err.contains("sead"), "{err}");
        assert!(err.contains("line 6"), "{err}");
    }

    #[test]
    fn unknown_env_lists_known_ones() {
        let bad = GOOD.replace("maze2d-umaze\"", "maze2d-tiny\"");
        let err = ExperimentConfig::parse(&bad, Path::new("x.toml")).unwrap_err().to_string();
        assert!(err.contains("maze2d-tiny") && err.contains("maze2d-large"), "{err}");
    }

    #[test]
    fn negative_noise_is_rejected() {
        let bad = GOOD.replace("0.5", "-1.0");
        assert!(ExperimentConfig::parse(&bad, Path::new("x.toml")).is_err());
    }
}
