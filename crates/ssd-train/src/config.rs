//! Experiment configurations: one TOML file per environment under `configs/`.
//!
//! Unknown keys are errors (with their line and column), so a typo never silently falls back to
//! a default.

use std::path::{Path, PathBuf};
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use ssd_critic::CriticConfig;
use ssd_data::{NormalizerKind, SamplerConfig, Segmentation, StaleObservations};
use ssd_env::{FetchCollectConfig, FetchTask, Maze2dCollectConfig, MazeLayout};
use ssd_model::{DiffusionConfig, EmaConfig, PositionalEmbedding, UnetConfig, UnetPreset};

use crate::error::TrainError;

/// A whole experiment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExperimentConfig {
    /// The environment, e.g. `maze2d-umaze`.
    pub env: EnvKind,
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
    /// What one run asks a cluster scheduler for (`reproduce-tables --launcher slurm`).
    #[serde(default)]
    pub resources: ResourcesConfig,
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
    /// Which Mish the network computes: `"burn"` (burn's composition; unset) or `"fused"` (one
    /// pass forward and backward on flex, the same function rounded differently: faster, but a
    /// run leaves the bit-identical path of one with burn's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mish: Option<ssd_model::KernelForm>,
    /// Which exact GELU the transformer layers compute: `"burn"` (burn's; unset) or `"fused"`
    /// (one pass forward and backward on flex, the same function within 1e-6, rounded
    /// differently).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gelu: Option<ssd_model::KernelForm>,
    /// Which im2col the temporal convolutions compute: `"burn"` (burn's composition; unset) or
    /// `"fused"` (one pass forward and backward on flex: the same values forward, the gradient's
    /// terms summed in another order, so a run leaves the bit-identical path of one with burn's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub im2col: Option<ssd_model::KernelForm>,
    /// Which self-attention the transformer layers compute: `"burn"` (burn's attention op on
    /// permuted views; unset) or `"fused"` (one pass per row forward and backward on flex, the
    /// same function rounded differently).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attention: Option<ssd_model::KernelForm>,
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
            mish: None,
            gelu: None,
            im2col: None,
            attention: None,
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
        c.mish = self.mish.unwrap_or(c.mish);
        c.gelu = self.gelu.unwrap_or(c.gelu);
        c.im2col = self.im2col.unwrap_or(c.im2col);
        c.attention = self.attention.unwrap_or(c.attention);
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
    /// Waypoints (Maze2D) or actions (Fetch) followed before replanning; unset: h / 2 for Maze2D
    /// (the authors' code), 1 for Fetch (the paper: a new plan every step).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub replan_every: Option<usize>,
    /// Also evaluate both protocols every this many iterations during training, with the EMA
    /// network, into `metrics.jsonl` (0 = never).
    #[serde(default)]
    pub every: usize,
    /// Episodes per protocol of those evaluations during training (unset: `episodes`); a
    /// learning curve of fewer episodes costs less of the run's budget.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub every_episodes: Option<usize>,
    /// How plans become actions. Maze2D: `waypoint` (the authors' PD controller) or
    /// `inverse-dynamics` (the paper's `F(s_t, s_(t+1))`, fitted on the dataset before
    /// evaluating); Fetch: `plan-actions` (the plan's own actions, the paper's).
    #[serde(default)]
    pub follower: FollowerKind,
    /// Plans sampled per replanning, the episode following the one whose last step the critic
    /// values most toward the goal (ours, not in the paper; unset or 1: one plan, the paper).
    /// Maze2D and Fetch.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plan_candidates: Option<usize>,
    /// The plan step `t` (`0..=h`) whose `(s_t, a_t)` the critic values to choose among the
    /// candidates (ours); unset: the last step `h`, where a model inpainting the goal has put
    /// it. Setting it to `replan_every` values the state each plan leaves the episode in.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub candidate_step: Option<usize>,
    /// Maze2D: classifier guidance of the sampling by the critic (Diffuser-HER, Diffuser-AM:
    /// `{ scale = 0.1, steps = 2, stop_below = 2 }`, Diffuser's); unset: none (SSD, Diffuser).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guide: Option<ssd_model::ClassifierGuide>,
    /// How the inverse dynamics model is fitted (used by `follower = "inverse-dynamics"`).
    #[serde(default)]
    pub inverse_dynamics: ssd_plan::InverseDynamicsConfig,
    /// Slices of each batched sampling call that are sampled at once, each on its own share of
    /// the cores (data parallelism; 1: one call). The plans are the same up to rounding.
    #[serde(default = "one")]
    pub data_parallel: usize,
    /// Maze2D: one plan per episode, made at its start; after the plan's last waypoint the
    /// particle keeps heading for it at rest (Diffuser's open-loop protocol). Off: replan every
    /// `replan_every` waypoints (SSD).
    #[serde(default)]
    pub plan_once: bool,
    /// Choose candidates (and, on Maze2D, guide) by the critic heads in this file instead of the
    /// checkpoint's `critic.bpk`, e.g. a critic fitted alone under other settings by `ssd
    /// diagnose critic-fit` (its `critic.bpk`; the same `critic.hidden`, and the
    /// `critic.normalize_inputs` it was fitted with). Unset: the run's own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub critic_heads: Option<std::path::PathBuf>,
    /// The sampler's noise scales in every evaluation, the initial `x_N`'s and each reverse
    /// step's alike, in place of `diffusion.init_noise_scale` and `step_noise_scale` (ours; a
    /// setting of the plans, not of the weights, so that a grid's runs are evaluated again
    /// with it rather than trained again). Unset: the diffusion section's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise_scale: Option<f32>,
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
    /// The plan's own actions, from its first (Fetch; the paper executes the first action of a
    /// plan made every step).
    PlanActions,
}

impl EvalSection {
    /// Steps of a plan followed before replanning, with plans of horizon `horizon` in `env`:
    /// `replan_every`, or when it is unset `horizon / 2` for Maze2D and 1 for Fetch; with
    /// `plan_once`, the episode's length.
    pub fn replan_every(&self, env: EnvKind, horizon: usize) -> usize {
        let default = match env {
            EnvKind::Maze2d(layout) if self.plan_once => layout.max_episode_steps(),
            EnvKind::Maze2d(_) => horizon / 2,
            EnvKind::Fetch(_) => 1,
        };
        self.replan_every.unwrap_or(default).max(1)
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
            every_episodes: None,
            follower: FollowerKind::Waypoint,
            plan_candidates: None,
            candidate_step: None,
            guide: None,
            inverse_dynamics: Default::default(),
            data_parallel: 1,
            plan_once: false,
            critic_heads: None,
            noise_scale: None,
        }
    }
}

/// What one run (training, then its evaluations) asks a cluster scheduler for: the resources
/// of its Slurm array task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ResourcesConfig {
    /// CPU cores (`--cpus-per-task`; also the run's thread count).
    pub cpus: usize,
    /// Memory in GiB (`--mem`).
    pub memory_gb: usize,
    /// Wall-clock limit in minutes (`--time`).
    pub time_minutes: usize,
    /// GPUs (`--gres=gpu:N`; 0: none).
    pub gpus: usize,
}

impl Default for ResourcesConfig {
    fn default() -> Self {
        ResourcesConfig { cpus: 2, memory_gb: 8, time_minutes: 240, gpus: 0 }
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
    /// `flex` (CPU, default), `ndarray`, `wgpu` or `cuda` (the last two need their features).
    pub backend: ssd_model::BackendKind,
    /// Write a metrics line every this many iterations.
    pub log_every: usize,
    /// Write a checkpoint every this many iterations (and at the end).
    pub checkpoint_every: usize,
    /// Slices of each diffusion batch whose forward and backward passes run at once, each on
    /// its own share of the cores (data parallelism; 1: one pass over the whole batch). The
    /// loss and gradients are the whole batch's up to rounding, so a run is reproducible for a
    /// given value but not bit for bit across values.
    #[serde(default = "one")]
    pub data_parallel: usize,
    /// Which steps of a window the diffusion model's value condition is the critic's value of:
    /// the first (the paper's `Q(s_t, a_t, g')`), the last (ours) or all of them, averaged (DD).
    #[serde(default)]
    pub condition_value: ConditionValue,
    /// After this many iterations the diffusion model trains at `late_learning_rate` instead of
    /// `learning_rate` (a step decay; unset: one rate throughout, the paper's). A step, not a
    /// curve over `steps`, so that a run resumed with more iterations repeats an uninterrupted
    /// one, and a run without the decay, resumed from its checkpoint at `decay_at` with it,
    /// repeats one trained with it from the start.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub decay_at: Option<usize>,
    /// The learning rate after `decay_at` iterations (set both or neither).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub late_learning_rate: Option<f64>,
    /// Adam's epsilon for the diffusion model (unset: burn's default, 1e-5, that of every run
    /// before this setting; the authors' PyTorch Adam: 1e-8). The critic's is
    /// `critic.adam_epsilon`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adam_epsilon: Option<f64>,
}

impl TrainConfig {
    /// The diffusion model's learning rate at iteration `step` (counted from 1).
    pub fn learning_rate_at(&self, step: usize) -> f64 {
        match (self.decay_at, self.late_learning_rate) {
            (Some(at), Some(late)) if step > at => late,
            _ => self.learning_rate,
        }
    }

    /// The learning rates are positive and finite, and the decay is set whole or not at all.
    fn check_rates(&self) -> Result<(), String> {
        let good = |r: f64| r > 0.0 && r.is_finite();
        ssd_critic::check_adam_epsilon(self.adam_epsilon).map_err(|e| format!("train.{e}"))?;
        if !good(self.learning_rate) {
            return Err(format!(
                "train.learning_rate must be positive, got {}",
                self.learning_rate
            ));
        }
        match (self.decay_at, self.late_learning_rate) {
            (None, None) => Ok(()),
            (Some(at), Some(late)) if at >= 1 && good(late) => Ok(()),
            (Some(_), Some(late)) if !good(late) => {
                Err(format!("train.late_learning_rate must be positive, got {late}"))
            }
            (Some(_), Some(_)) => Err("train.decay_at must be at least 1".into()),
            _ => {
                Err("train.decay_at and train.late_learning_rate go together: set both or neither"
                    .into())
            }
        }
    }
}

/// The state-action pair of a training window whose value `min(Q1, Q2)(s, a, g')` conditions
/// the diffusion model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ConditionValue {
    /// `(s_t, a_t)`, the paper's. For a long task it is about `V(s_t, g')`, a function of what
    /// the model already sees (`ssd diagnose fetch`: the expert's first action and a random one
    /// are valued alike), so it says little about the window's behaviour.
    #[default]
    FirstStep,
    /// `(s_{t+h}, a_{t+h})`, where the window's behaviour has taken it (ours).
    LastStep,
    /// The mean over the window's steps of the value of each `(s_i, a_i)` (the SSD authors'
    /// Decision Diffuser baseline).
    WindowMean,
}

fn one() -> usize {
    1
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            steps: 1_000_000,
            learning_rate: 2e-4,
            seed: 0,
            backend: ssd_model::BackendKind::Flex,
            log_every: 100,
            checkpoint_every: 10_000,
            data_parallel: 1,
            condition_value: ConditionValue::FirstStep,
            decay_at: None,
            late_learning_rate: None,
            adam_epsilon: None,
        }
    }
}

/// Where the dataset lives and how to generate it when it is absent. Maze2D experiments set
/// `samples`, `action_noise`, `segmentation` and `stale_observations`; Fetch experiments set
/// `episodes` and `expert_fraction` (and optionally `keep_obs_dims`); the config check rejects the
/// other environment's fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    /// HDF5 file, relative to the project folder.
    pub path: PathBuf,
    /// Generator seed.
    pub seed: u64,
    /// Normaliser of the diffusion model's inputs (paper: min-max to [-1, 1]).
    pub normalizer: NormalizerKind,
    /// Maze2D: steps to generate (D4RL/paper: umaze 1M, medium 2M, large 4M).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub samples: Option<usize>,
    /// Maze2D: standard deviation of the generator's action noise (D4RL `-v1`: 0.5; 0 = none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub action_noise: Option<f64>,
    /// Maze2D: how the stream is cut into episodes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub segmentation: Option<Segmentation>,
    /// Maze2D: what to do with D4RL's stale rows after each timeout.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stale_observations: Option<StaleObservations>,
    /// Fetch: episodes of 50 observations to generate (the paper: 20,000, 1M transitions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub episodes: Option<usize>,
    /// Fetch: fraction of scripted-expert episodes (GoFAR: 0.1; Reach: 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub expert_fraction: Option<f64>,
    /// Fetch: train on the first this many observation dims only (the SSD authors keep 11 for
    /// the object tasks: gripper and object positions, their difference, the fingers); unset:
    /// all of them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_obs_dims: Option<usize>,
}

/// The Maze2D fields of [`DatasetConfig`], all present.
#[derive(Debug, Clone, PartialEq)]
pub struct Maze2dDatasetConfig {
    /// Steps to generate.
    pub samples: usize,
    /// Standard deviation of the generator's action noise.
    pub action_noise: f64,
    /// How the stream is cut into episodes.
    pub segmentation: Segmentation,
    /// What to do with D4RL's stale rows.
    pub stale_observations: StaleObservations,
}

/// The environment an experiment names (in configs by its name, e.g. `"maze2d-umaze"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "String", into = "String")]
pub enum EnvKind {
    /// A D4RL Maze2D maze.
    Maze2d(MazeLayout),
    /// A Fetch task.
    Fetch(FetchTask),
}

impl EnvKind {
    /// Every environment, Maze2D first.
    pub fn all() -> Vec<EnvKind> {
        MazeLayout::ALL
            .into_iter()
            .map(EnvKind::Maze2d)
            .chain(FetchTask::ALL.into_iter().map(EnvKind::Fetch))
            .collect()
    }

    /// The name configs use, e.g. `maze2d-umaze` or `fetch-push`.
    pub fn name(self) -> &'static str {
        match self {
            EnvKind::Maze2d(layout) => layout.name(),
            EnvKind::Fetch(task) => task.name(),
        }
    }
}

impl std::fmt::Display for EnvKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for EnvKind {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if let Ok(layout) = s.parse::<MazeLayout>() {
            return Ok(EnvKind::Maze2d(layout));
        }
        if let Ok(task) = s.parse::<FetchTask>() {
            return Ok(EnvKind::Fetch(task));
        }
        let known: Vec<&str> = EnvKind::all().into_iter().map(EnvKind::name).collect();
        Err(format!("unknown environment {s:?}; known environments: {}", known.join(", ")))
    }
}

impl TryFrom<String> for EnvKind {
    type Error = String;

    fn try_from(s: String) -> Result<Self, Self::Error> {
        s.parse()
    }
}

impl From<EnvKind> for String {
    fn from(env: EnvKind) -> String {
        env.name().to_string()
    }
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

    /// The settings by which a run trained with `self` differs from one trained with `other`,
    /// as dotted keys (`critic.normalize_inputs`): every setting but the evaluation's and the
    /// scheduler's (`[eval]`, `[resources]`), which never touch the trained weights. Empty
    /// when the two train alike.
    pub fn training_differences(&self, other: &ExperimentConfig) -> Vec<String> {
        let table = |config: &ExperimentConfig| {
            let mut table = toml::Table::try_from(config).expect("configs serialise");
            table.remove("eval");
            table.remove("resources");
            table
        };
        let mut keys = Vec::new();
        differing_keys("", &table(self), &table(other), &mut keys);
        keys
    }

    /// Parses config text; `path` is only used in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, TrainError> {
        let config: ExperimentConfig = toml::from_str(text)
            .map_err(|e| TrainError::Config { path: path.into(), message: e.to_string() })?;
        config.check(path)?;
        Ok(config)
    }

    fn check(&self, path: &Path) -> Result<(), TrainError> {
        self.check_learning(path)?;
        self.check_critic_use(path)?;
        self.check_dataset_keys(path)?;
        match self.env_kind() {
            EnvKind::Maze2d(_) => self.check_maze2d(path),
            EnvKind::Fetch(task) => self.check_fetch(task, path),
        }
    }

    /// The networks', training's and evaluation's settings, whatever the environment.
    fn check_learning(&self, path: &Path) -> Result<(), TrainError> {
        let config = self;
        let bad = |message: String| Err(TrainError::Config { path: path.into(), message });
        if let Err(e) = config.model.unet_config().and_then(|u| {
            // Sizes only need to be positive here; the data fix them.
            let shape = ssd_model::TrajectoryShape {
                obs_dim: 1,
                action_dim: 1,
                goal_dim: 1,
                horizon: config.sampler.horizon,
            };
            u.validate(&shape)
        }) {
            return bad(format!("model: {e}"));
        }
        if let Err(e) = config.critic.validate() {
            return bad(format!("critic: {e}"));
        }
        if config.critic.chain_steps > config.sampler.horizon {
            return bad(format!(
                "critic.chain_steps = {} reaches past the window's last step: it must be at most \
                 sampler.horizon = {}",
                config.critic.chain_steps, config.sampler.horizon
            ));
        }
        if config.train.steps == 0
            || config.train.log_every == 0
            || config.train.checkpoint_every == 0
        {
            return bad("train.steps, log_every and checkpoint_every must be positive".into());
        }
        if let Err(message) = config.train.check_rates() {
            return bad(message);
        }
        if let Some(scale) = config.eval.noise_scale
            && !(scale.is_finite() && scale >= 0.0)
        {
            return bad(format!("eval.noise_scale must be a finite number >= 0, got {scale}"));
        }
        if config.train.data_parallel == 0 || config.eval.data_parallel == 0 {
            return bad(
                "train.data_parallel and eval.data_parallel must be at least 1 (1: no data \
                 parallelism)"
                    .into(),
            );
        }
        if !(config.eval.target_v > 0.0 && config.eval.target_v <= 1.0) {
            return bad(format!(
                "eval.target_v must be in (0, 1] (a discounted goal-reaching value), got {}",
                config.eval.target_v
            ));
        }
        if config.eval.episodes == 0 || config.eval.every_episodes == Some(0) {
            return bad("eval.episodes and eval.every_episodes must be at least 1".into());
        }
        if let Some(heads) = &config.eval.critic_heads
            && !heads.is_file()
        {
            return bad(format!(
                "eval.critic_heads = {} is not a file (a critic.bpk, e.g. from `ssd diagnose \
                 critic-fit`)",
                heads.display()
            ));
        }
        if let Some(t) = config.eval.candidate_step
            && t > config.sampler.horizon
        {
            return bad(format!(
                "eval.candidate_step = {t} is beyond the plan: its steps are 0..={} \
                 (sampler.horizon)",
                config.sampler.horizon
            ));
        }
        if let Some(r) = config.eval.replan_every
            && !(1..=config.sampler.horizon).contains(&r)
        {
            return bad(format!(
                "eval.replan_every must be in 1..={} (the plan's waypoints), got {r}",
                config.sampler.horizon
            ));
        }
        Ok(())
    }

    /// An untrained critic (`critic.updates_per_step = 0`) is used nowhere: not as the model's
    /// value prompt, not to choose among plans.
    fn check_critic_use(&self, path: &Path) -> Result<(), TrainError> {
        let bad =
            |message: &str| Err(TrainError::Config { path: path.into(), message: message.into() });
        if self.critic.updates_per_step > 0 {
            return Ok(());
        }
        if self.diffusion.prompts == ssd_model::Prompts::GoalAndValue {
            return bad(
                "critic.updates_per_step = 0 trains no critic, whose value the model's prompt \
                 needs: set diffusion.prompts = \"none\" (an unconditional model, Diffuser) or \
                 \"goal\" (no value prompt), or train the critic",
            );
        }
        if self.eval.plan_candidates.is_some_and(|k| k > 1) {
            return bad("eval.plan_candidates > 1 chooses among plans by the critic, which \
                 critic.updates_per_step = 0 leaves untrained");
        }
        if self.eval.guide.is_some() {
            return bad("eval.guide guides the sampling by the critic, which \
                 critic.updates_per_step = 0 leaves untrained");
        }
        Ok(())
    }

    /// The dataset keys of the experiment's family given, and none of the other's.
    fn check_dataset_keys(&self, path: &Path) -> Result<(), TrainError> {
        let config = self;
        let bad = |message: String| Err(TrainError::Config { path: path.into(), message });
        let env = config.env_kind();
        let d = &config.dataset;
        type Given<'a> = &'a [(&'a str, bool)];
        let (maze, fetch): (Given, Given) = (
            &[
                ("samples", d.samples.is_some()),
                ("action_noise", d.action_noise.is_some()),
                ("segmentation", d.segmentation.is_some()),
                ("stale_observations", d.stale_observations.is_some()),
            ],
            &[
                ("episodes", d.episodes.is_some()),
                ("expert_fraction", d.expert_fraction.is_some()),
                ("keep_obs_dims", d.keep_obs_dims.is_some()),
            ],
        );
        let (own, other, optional) = match env {
            EnvKind::Maze2d(_) => (maze, fetch, &[][..]),
            EnvKind::Fetch(_) => (fetch, maze, &["keep_obs_dims"][..]),
        };
        if let Some((key, _)) = other.iter().find(|(_, given)| *given) {
            return bad(format!("dataset.{key} is not a setting of {env} datasets"));
        }
        if let Some((key, _)) = own.iter().find(|(k, given)| !given && !optional.contains(k)) {
            return bad(format!("dataset.{key} is missing (needed for {env})"));
        }
        Ok(())
    }

    /// A Maze2D experiment's dataset and evaluation settings.
    fn check_maze2d(&self, path: &Path) -> Result<(), TrainError> {
        let (config, env) = (self, self.env_kind());
        let bad = |message: String| Err(TrainError::Config { path: path.into(), message });
        let m = config.maze2d_dataset(path)?;
        if !(m.action_noise >= 0.0 && m.action_noise.is_finite()) {
            return bad(format!(
                "dataset.action_noise must be a finite number >= 0, got {}",
                m.action_noise
            ));
        }
        if m.samples == 0 {
            return bad("dataset.samples must be at least 1".into());
        }
        if config.eval.plan_candidates == Some(0) {
            return bad("eval.plan_candidates must be at least 1".into());
        }
        if let Some(g) = config.eval.guide
            && !(g.scale.is_finite() && g.scale >= 0.0 && g.steps >= 1)
        {
            return bad(format!(
                "eval.guide needs a finite scale >= 0 and steps >= 1, got scale {} and steps {}",
                g.scale, g.steps
            ));
        }
        if config.eval.follower == FollowerKind::PlanActions {
            return bad(format!(
                "eval.follower = \"plan-actions\" is for Fetch; {env} plans are followed by \
                 \"waypoint\" or \"inverse-dynamics\""
            ));
        }
        if config.eval.plan_once && config.eval.replan_every.is_some() {
            return bad(
                "eval.replan_every has no use with eval.plan_once (one plan per episode)".into()
            );
        }
        Ok(())
    }

    /// A Fetch experiment's dataset and evaluation settings.
    fn check_fetch(&self, task: FetchTask, path: &Path) -> Result<(), TrainError> {
        let (config, env, d) = (self, self.env_kind(), &self.dataset);
        let bad = |message: String| Err(TrainError::Config { path: path.into(), message });
        if config.eval.plan_once || config.eval.guide.is_some() {
            return bad(format!(
                "eval.plan_once and eval.guide are Maze2D options; {env} follows the plans it \
                 makes every eval.replan_every steps"
            ));
        }
        let c = config.fetch_collect_config(task, path)?;
        if let Err(e) = c.validate() {
            return bad(format!("dataset: {e}"));
        }
        let goal = ssd_data::GoalMap::fetch(task.has_object()).dims;
        let least = goal.iter().max().map_or(1, |d| d + 1);
        if let Some(keep) = d.keep_obs_dims
            && !(least..=task.obs_dim()).contains(&keep)
        {
            return bad(format!(
                "dataset.keep_obs_dims must be in {least}..={} for {task} (the goal's \
                 dims {goal:?} must be kept), got {keep}",
                task.obs_dim(),
            ));
        }
        if config.eval.follower != FollowerKind::PlanActions {
            return bad(format!(
                "{env} executes the plans' own actions: set eval.follower = \
                 \"plan-actions\""
            ));
        }
        Ok(())
    }

    /// The environment named by `env`.
    pub fn env_kind(&self) -> EnvKind {
        self.env
    }

    /// The Maze2D dataset settings (an error for a Fetch experiment).
    pub fn maze2d_dataset(&self, path: &Path) -> Result<Maze2dDatasetConfig, TrainError> {
        let d = &self.dataset;
        let missing = |key: &str| TrainError::Config {
            path: path.into(),
            message: format!("dataset.{key} is missing (needed for {})", self.env),
        };
        Ok(Maze2dDatasetConfig {
            samples: d.samples.ok_or_else(|| missing("samples"))?,
            action_noise: d.action_noise.ok_or_else(|| missing("action_noise"))?,
            segmentation: d.segmentation.clone().ok_or_else(|| missing("segmentation"))?,
            stale_observations: d
                .stale_observations
                .ok_or_else(|| missing("stale_observations"))?,
        })
    }

    /// The generator settings of a Fetch experiment's dataset (one thread; the data do not
    /// depend on it).
    pub fn fetch_collect_config(
        &self,
        task: FetchTask,
        path: &Path,
    ) -> Result<FetchCollectConfig, TrainError> {
        let d = &self.dataset;
        let missing = |key: &str| TrainError::Config {
            path: path.into(),
            message: format!("dataset.{key} is missing (needed for {})", self.env),
        };
        Ok(FetchCollectConfig {
            n_episodes: d.episodes.ok_or_else(|| missing("episodes"))?,
            seed: d.seed,
            expert_fraction: d.expert_fraction.ok_or_else(|| missing("expert_fraction"))?,
            ..FetchCollectConfig::gofar(task)
        })
    }

    /// The Maze2D layout named by `env` (an error for a Fetch experiment).
    pub fn layout(&self, path: &Path) -> Result<MazeLayout, TrainError> {
        match self.env_kind() {
            EnvKind::Maze2d(layout) => Ok(layout),
            EnvKind::Fetch(task) => Err(TrainError::Config {
                path: path.into(),
                message: format!("env: {task} is not a Maze2D environment"),
            }),
        }
    }

    /// The generator settings for a Maze2D experiment's dataset.
    pub fn collect_config(&self, layout: MazeLayout) -> Result<Maze2dCollectConfig, TrainError> {
        let m = self.maze2d_dataset(Path::new("config"))?;
        Ok(Maze2dCollectConfig {
            n_samples: m.samples,
            seed: self.dataset.seed,
            action_noise: m.action_noise,
            ..Maze2dCollectConfig::d4rl(layout)
        })
    }
}

/// The dotted keys under `prefix` whose values differ between `a` and `b` (present in one only
/// included), in order.
fn differing_keys(prefix: &str, a: &toml::Table, b: &toml::Table, keys: &mut Vec<String>) {
    let mut names: Vec<&String> = a.keys().chain(b.keys()).collect();
    names.sort();
    names.dedup();
    for name in names {
        let key = if prefix.is_empty() { name.clone() } else { format!("{prefix}.{name}") };
        match (a.get(name), b.get(name)) {
            (Some(toml::Value::Table(x)), Some(toml::Value::Table(y))) => {
                differing_keys(&key, x, y, keys)
            }
            (x, y) if x == y => {}
            _ => keys.push(key),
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
        assert_eq!(c.collect_config(MazeLayout::Umaze).unwrap().n_samples, 1000);
        assert_eq!(c.dataset.segmentation, Some(Segmentation::ssd_authors_maze2d(300)));
        assert_eq!(c.sampler.horizon, 64);
    }

    #[test]
    fn the_shipped_configs_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            let c = ExperimentConfig::load(&path).unwrap_or_else(|e| panic!("{e}"));
            for profile in ["quick", "paper", "smoke"] {
                c.resolve(Some(profile), &[], &path).unwrap_or_else(|e| panic!("{e}"));
            }
            // A quick profile may pick any v in (0, 1], the widest of the paper's target-value
            // ablations (Fetch's); the paper profile's is checked against the paper by
            // ssd-reproduce.
            assert!(c.eval.target_v > 0.0 && c.eval.target_v <= 1.0, "{}", path.display());
            n += 1;
        }
        assert_eq!(n, 7);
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

    const FETCH: &str = r#"
env = "fetch-push"
[dataset]
path = "data/fetch-push.hdf5"
seed = 0
normalizer = "min-max"
episodes = 100
expert_fraction = 0.1
keep_obs_dims = 11
[sampler]
horizon = 16
batch_size = 32
in_window_prob = 0.5
pad_after_goal = true
windows = "inside"
seed = 0
[eval]
episodes = 10
target_v = 0.025
at_end = true
follower = "plan-actions"
"#;

    #[test]
    fn fetch_configs_take_fetch_dataset_fields_only() {
        let path = Path::new("f.toml");
        let c = ExperimentConfig::parse(FETCH, path).unwrap();
        assert_eq!(c.env_kind(), EnvKind::Fetch(FetchTask::Push));
        assert_eq!(c.fetch_collect_config(FetchTask::Push, path).unwrap().n_episodes, 100);
        assert_eq!(c.eval.replan_every(c.env_kind(), 16), 1);
        assert!(c.layout(path).unwrap_err().to_string().contains("not a Maze2D"));
        let err = |text: &str| ExperimentConfig::parse(text, path).unwrap_err().to_string();
        let e = err(&FETCH.replace("seed = 0\nnormalizer", "seed = 0\nsamples = 5\nnormalizer"));
        assert!(e.contains("dataset.samples is not a setting of fetch-push"), "{e}");
        let e = err(&FETCH.replace("episodes = 100\n", ""));
        assert!(e.contains("dataset.episodes is missing"), "{e}");
        let e = err(&FETCH.replace("keep_obs_dims = 11", "keep_obs_dims = 5"));
        assert!(e.contains("keep_obs_dims must be in 6..=25"), "{e}");
        let e = err(&FETCH.replace("plan-actions", "waypoint"));
        assert!(e.contains("plan-actions"), "{e}");
        let e = err(&GOOD.replace("samples = 1000\n", "samples = 1000\nepisodes = 3\n"));
        assert!(e.contains("dataset.episodes is not a setting of maze2d-umaze"), "{e}");
    }

    #[test]
    fn target_values_and_episodes_out_of_range_are_rejected() {
        let path = Path::new("x.toml");
        let c = ExperimentConfig::parse(GOOD, path).unwrap();
        for (set, says) in [
            ("eval.target_v=-1", "eval.target_v must be in (0, 1]"),
            ("eval.target_v=0", "eval.target_v must be in (0, 1]"),
            ("eval.target_v=1.5", "eval.target_v must be in (0, 1]"),
            ("eval.target_v=nan", "eval.target_v must be in (0, 1]"),
            ("eval.episodes=0", "eval.episodes and eval.every_episodes"),
            ("eval.every_episodes=0", "eval.episodes and eval.every_episodes"),
            ("critic.chain_steps=0", "chain_steps must be at least 1"),
            ("critic.chain_steps=999", "it must be at most sampler.horizon"),
            ("eval.candidate_step=999", "eval.candidate_step = 999 is beyond the plan"),
            (
                "eval.critic_heads=no/such/critic.bpk",
                "eval.critic_heads = no/such/critic.bpk is not",
            ),
            ("train.learning_rate=0", "train.learning_rate must be positive"),
            ("train.decay_at=100", "set both or neither"),
            ("train.late_learning_rate=1e-4", "set both or neither"),
            ("train.adam_epsilon=0", "train.adam_epsilon must be in (0, 1)"),
            ("critic.adam_epsilon=1", "adam_epsilon must be in (0, 1)"),
        ] {
            let e = c.resolve(None, &[set.to_string()], path).unwrap_err().to_string();
            assert!(e.contains(says), "{set}: {e}");
        }
        let ok = c.resolve(None, &["eval.every_episodes=10".into()], path).unwrap();
        assert_eq!(ok.eval.every_episodes, Some(10));
        let h = c.sampler.horizon;
        let ok = c.resolve(None, &[format!("eval.candidate_step={h}")], path).unwrap();
        assert_eq!(ok.eval.candidate_step, Some(h), "the last step is a step of the plan");
    }

    #[test]
    fn the_kernel_forms_reach_the_network_and_bad_forms_are_named() {
        let path = Path::new("x.toml");
        let c = ExperimentConfig::parse(GOOD, path).unwrap();
        assert_eq!(c.model.unet_config().unwrap().mish, ssd_model::KernelForm::Burn);
        let fused = c.resolve(None, &["model.mish=fused".into()], path).unwrap();
        assert_eq!(fused.model.unet_config().unwrap().mish, ssd_model::KernelForm::Fused);
        let e = c.resolve(None, &["model.mish=fast".into()], path).unwrap_err().to_string();
        assert!(e.contains("fast") && e.contains("fused"), "{e}");
        let sets = ["model.im2col=\"fused\"".into(), "model.attention=\"fused\"".into()];
        let unet = c.resolve(None, &sets, path).unwrap().model.unet_config().unwrap();
        assert_eq!(
            (unet.im2col, unet.attention),
            (ssd_model::KernelForm::Fused, ssd_model::KernelForm::Fused)
        );
        assert_eq!(unet.mish, ssd_model::KernelForm::Burn);
        let e = c.resolve(None, &["model.attention=fast".into()], path).unwrap_err().to_string();
        assert!(e.contains("fast") && e.contains("fused"), "{e}");
        let sets = ["model.gelu=fused".into(), "critic.mish=fused".into()];
        let both = c.resolve(None, &sets, path).unwrap();
        assert_eq!(both.model.unet_config().unwrap().gelu, ssd_model::KernelForm::Fused);
        assert_eq!(both.critic.mish, ssd_model::KernelForm::Fused);
        assert_eq!(c.critic.mish, ssd_model::KernelForm::Burn, "burn's unless a config says");
        assert!(!c.to_toml().contains("mish"), "the defaults are not written out");
        let e = c.resolve(None, &["critic.mish=fast".into()], path).unwrap_err().to_string();
        assert!(e.contains("fast") && e.contains("fused"), "{e}");
    }

    #[test]
    fn the_learning_rate_steps_down_after_decay_at() {
        let path = Path::new("x.toml");
        let c = ExperimentConfig::parse(GOOD, path).unwrap();
        assert_eq!(c.train.learning_rate_at(1), c.train.learning_rate);
        let sets = ["train.decay_at=100".to_string(), "train.late_learning_rate=1e-5".to_string()];
        let d = c.resolve(None, &sets, path).unwrap();
        assert_eq!(d.train.learning_rate_at(100), c.train.learning_rate);
        assert_eq!(d.train.learning_rate_at(101), 1e-5);
        assert_eq!(d.train.learning_rate_at(5000), 1e-5);
        let e = c.resolve(None, &["train.decay_at=0".into(), sets[1].clone()], path).unwrap_err();
        assert!(e.to_string().contains("decay_at must be at least 1"), "{e}");
    }

    #[test]
    fn negative_noise_is_rejected() {
        let bad = GOOD.replace("0.5", "-1.0");
        assert!(ExperimentConfig::parse(&bad, Path::new("x.toml")).is_err());
        let c = ExperimentConfig::parse(GOOD, Path::new("x.toml")).unwrap();
        for scale in ["-0.1", "nan"] {
            let sets = [format!("eval.noise_scale={scale}")];
            let err = c.resolve(None, &sets, Path::new("x.toml")).unwrap_err().to_string();
            assert!(err.contains("eval.noise_scale must be"), "{scale}: {err}");
        }
        let sets = ["eval.noise_scale=0.2".to_string()];
        assert_eq!(
            c.resolve(None, &sets, Path::new("x.toml")).unwrap().eval.noise_scale,
            Some(0.2)
        );
    }

    #[test]
    fn training_differences_name_the_settings_that_touch_the_weights() {
        let path = Path::new("x.toml");
        let c = ExperimentConfig::parse(GOOD, path).unwrap();
        assert!(c.training_differences(&c).is_empty());
        let eval_only = ["eval.episodes=7".into(), "resources.cpus=9".into()];
        let e = c.resolve(None, &eval_only, path).unwrap();
        assert!(c.training_differences(&e).is_empty(), "{:?}", c.training_differences(&e));
        let sets = ["critic.normalize_inputs=true".into(), "train.steps=123".into()];
        let t = c.resolve(None, &sets, path).unwrap();
        assert_eq!(c.training_differences(&t), ["critic.normalize_inputs", "train.steps"]);
    }
}
