//! Experiment configurations: one TOML file per environment under `configs/`.
//!
//! Unknown keys are errors (with their line and column), so a typo never silently falls back to
//! a default.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use ssd_critic::CriticConfig;
use ssd_data::{NormalizerKind, SamplerConfig, Segmentation, StaleObservations};
use ssd_env::{Maze2dCollectConfig, MazeLayout};
use ssd_model::{DiffusionConfig, EmaConfig, PositionalEmbedding, UnetConfig, UnetPreset};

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
    /// The diffusion model's network.
    #[serde(default)]
    pub model: ModelConfig,
    /// The diffusion process.
    #[serde(default)]
    pub diffusion: DiffusionConfig,
    /// The moving average of the diffusion weights.
    #[serde(default)]
    pub ema: EmaConfig,
    /// The critic.
    #[serde(default)]
    pub critic: CriticConfig,
    /// The training loop.
    #[serde(default)]
    pub train: TrainConfig,
    /// Planning and evaluation.
    #[serde(default)]
    pub eval: EvalSection,
    /// Named sets of overrides (`[profiles.paper]`, ...), applied by [`ExperimentConfig::resolve`];
    /// not part of a resolved config.
    #[serde(default, skip_serializing)]
    pub profiles: std::collections::BTreeMap<String, toml::Table>,
}

/// The Condition-Prompted-Unet: a preset, optionally with some widths changed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelConfig {
    /// `tiny`, `small` (CPU) or `paper` (the authors' widths, for a GPU).
    pub preset: UnetPreset,
    /// Overrides the preset's base width.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dim: Option<usize>,
    /// Overrides the preset's width multipliers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dim_mults: Option<Vec<usize>>,
    /// Overrides the preset's attention heads.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heads: Option<usize>,
    /// Overrides the preset's transformer layers per stage.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<usize>,
    /// Overrides the preset's feed-forward multiplier.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ff_mult: Option<usize>,
    /// Overrides the preset's positional embedding.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub positional: Option<PositionalEmbedding>,
    /// Overrides the preset's residual temporal blocks per stage.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conv_blocks: Option<usize>,
    /// Overrides the preset's temporal convolution kernel size.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conv_kernel: Option<usize>,
}

impl Default for ModelConfig {
    fn default() -> Self {
        ModelConfig {
            preset: UnetPreset::Small,
            dim: None,
            dim_mults: None,
            heads: None,
            depth: None,
            ff_mult: None,
            positional: None,
            conv_blocks: None,
            conv_kernel: None,
        }
    }
}

impl ModelConfig {
    /// The preset with the overrides applied.
    pub fn unet_config(&self) -> Result<UnetConfig, ssd_model::ModelError> {
        let mut c = self.preset.config();
        c.dim = self.dim.unwrap_or(c.dim);
        c.dim_mults = self.dim_mults.clone().unwrap_or(c.dim_mults);
        c.heads = self.heads.unwrap_or(c.heads);
        c.depth = self.depth.unwrap_or(c.depth);
        c.ff_mult = self.ff_mult.unwrap_or(c.ff_mult);
        c.positional = self.positional.unwrap_or(c.positional);
        c.conv_blocks = self.conv_blocks.unwrap_or(c.conv_blocks);
        c.conv_kernel = self.conv_kernel.unwrap_or(c.conv_kernel);
        Ok(c)
    }
}

/// Planning and evaluation (Maze2D: both protocols at the end of training).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalSection {
    /// Episodes per protocol (the issue's bar: at least 50).
    pub episodes: usize,
    /// The target value `v` of the plans (paper: umaze 0.2, medium 0.05, large 0.1).
    pub target_v: f32,
    /// Evaluate when training ends.
    pub at_end: bool,
    /// Waypoints followed before replanning; unset: h / 2 (the authors' code).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub replan_every: Option<usize>,
    /// Also evaluate both protocols every this many iterations during training, with the EMA
    /// network, into `metrics.jsonl` (0 = never).
    #[serde(default)]
    pub every: usize,
    /// How plans become actions: `waypoint` (the authors' PD controller) or `inverse-dynamics`
    /// (the paper's `F(s_t, s_(t+1))`, fitted on the dataset before evaluating).
    #[serde(default)]
    pub follower: FollowerKind,
    /// How the inverse dynamics model is fitted (used by `follower = "inverse-dynamics"`).
    #[serde(default)]
    pub inverse_dynamics: crate::inverse::InverseDynamicsConfig,
}

/// How a plan's waypoints become actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FollowerKind {
    /// The authors' waypoint PD controller.
    #[default]
    Waypoint,
    /// An inverse dynamics model fitted on the dataset (the paper).
    InverseDynamics,
}

impl EvalSection {
    /// Waypoints followed before replanning with plans of horizon `horizon`: `replan_every`,
    /// or `horizon / 2` when it is unset.
    pub fn replan_every(&self, horizon: usize) -> usize {
        self.replan_every.unwrap_or(horizon / 2).max(1)
    }
}

impl Default for EvalSection {
    fn default() -> Self {
        EvalSection {
            episodes: 50,
            target_v: 0.2,
            at_end: true,
            replan_every: None,
            every: 0,
            follower: FollowerKind::Waypoint,
            inverse_dynamics: Default::default(),
        }
    }
}

/// The training loop of Algorithm 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// Iterations `K` (paper: 1M for Maze2D, 2M for Fetch).
    pub steps: usize,
    /// Adam learning rate of the diffusion model (paper: 2e-4).
    pub learning_rate: f64,
    /// Seed of the weights and of every iteration's noise.
    pub seed: u64,
    /// `flex` (CPU, default), `ndarray` or `wgpu`.
    pub backend: String,
    /// Write a metrics line every this many iterations.
    pub log_every: usize,
    /// Write a checkpoint every this many iterations (and at the end).
    pub checkpoint_every: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            steps: 1_000_000,
            learning_rate: 2e-4,
            seed: 0,
            backend: "flex".into(),
            log_every: 100,
            checkpoint_every: 10_000,
        }
    }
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

/// Merges `overrides` into `base`: tables recursively, anything else replaced.
fn merge(base: &mut toml::Table, overrides: &toml::Table) {
    for (key, value) in overrides {
        match (base.get_mut(key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(key.clone(), value.clone());
            }
        }
    }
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

    /// Applies the profile `profile` (none: the file as written, which is the `quick` profile
    /// of the shipped configs) and then each `section.key=value` of `sets` (the value in TOML
    /// syntax; a bare word is taken as a string). Returns the resolved config, whose
    /// [`ExperimentConfig::to_toml`] is what a run saves.
    pub fn resolve(
        &self,
        profile: Option<&str>,
        sets: &[String],
        path: &Path,
    ) -> Result<Self, TrainError> {
        let error = |message: String| TrainError::Config { path: path.into(), message };
        let mut table = toml::Table::try_from(self).map_err(|e| error(e.to_string()))?;
        if let Some(name) = profile {
            let overrides = self.profiles.get(name).ok_or_else(|| {
                let known: Vec<&str> = self.profiles.keys().map(String::as_str).collect();
                error(format!("no profile {name:?}; this config has: {}", known.join(", ")))
            })?;
            merge(&mut table, overrides);
        }
        for set in sets {
            let (key, value) = set
                .split_once('=')
                .ok_or_else(|| error(format!("--set {set:?}: expected section.key=value")))?;
            let value: toml::Value = toml::from_str::<toml::Table>(&format!("v = {value}"))
                .map(|mut t| t.remove("v").expect("parsed"))
                .unwrap_or_else(|_| toml::Value::String(value.to_string()));
            let mut overrides = toml::Table::new();
            let parts: Vec<&str> = key.trim().split('.').collect();
            let mut node = &mut overrides;
            for part in &parts[..parts.len() - 1] {
                node = node
                    .entry(part.to_string())
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()))
                    .as_table_mut()
                    .expect("just inserted a table");
            }
            node.insert(parts[parts.len() - 1].to_string(), value);
            merge(&mut table, &overrides);
        }
        let text = toml::to_string(&table).map_err(|e| error(e.to_string()))?;
        let what = match profile {
            Some(p) => format!("{} (profile {p}, with --set)", path.display()),
            None => format!("{} (with --set)", path.display()),
        };
        let mut resolved = Self::parse(&text, Path::new(&what))?;
        resolved.profiles = self.profiles.clone();
        Ok(resolved)
    }

    /// The config as TOML (without its profiles), as saved beside a run.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("configs serialise")
    }

    /// Parses config text; `path` is only used in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, TrainError> {
        let config: ExperimentConfig = toml::from_str(text)
            .map_err(|e| TrainError::Config { path: path.into(), message: e.to_string() })?;
        config.check(path)?;
        Ok(config)
    }

    fn check(&self, path: &Path) -> Result<(), TrainError> {
        let config = self;
        let bad = |message: String| Err(TrainError::Config { path: path.into(), message });
        if let Err(e) = config.model.unet_config().and_then(|u| {
            let shape = ssd_model::TrajectoryShape {
                obs_dim: 4,
                action_dim: 2,
                goal_dim: 2,
                horizon: config.sampler.horizon,
            };
            u.validate(&shape)
        }) {
            return bad(format!("model: {e}"));
        }
        if let Err(e) = config.critic.validate() {
            return bad(format!("critic: {e}"));
        }
        if config.critic.next_action == ssd_critic::NextActionSource::Policy {
            return bad(
                "critic.next_action = \"policy\" is not implemented yet; use \"dataset\"".into()
            );
        }
        if ssd_model::BackendKind::from_str(&config.train.backend).is_err() {
            return bad(format!(
                "train.backend {:?}: known backends are flex, ndarray, wgpu",
                config.train.backend
            ));
        }
        if config.train.steps == 0
            || config.train.log_every == 0
            || config.train.checkpoint_every == 0
        {
            return bad("train.steps, log_every and checkpoint_every must be positive".into());
        }
        if let Some(r) = config.eval.replan_every
            && !(1..=config.sampler.horizon).contains(&r)
        {
            return bad(format!(
                "eval.replan_every must be in 1..={} (the plan's waypoints), got {r}",
                config.sampler.horizon
            ));
        }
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
        Ok(())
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
            let c = ExperimentConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
            let layout = c.layout(&path).unwrap();
            for profile in ["quick", "paper"] {
                c.resolve(Some(profile), &[], &path).unwrap_or_else(|e| panic!("{e}"));
            }
            // The paper profile plans with the paper's v; a quick profile may pick another from
            // the paper's target-value ablation range.
            let paper = c.resolve(Some("paper"), &[], &path).unwrap();
            let name = path.display();
            assert_eq!(paper.eval.target_v, crate::eval::paper_target_v(layout), "{name}");
            assert!((0.0125..=0.8).contains(&c.eval.target_v), "{name}");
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
