//! Run folders: `runs/<env>/<name>/` with the resolved config, metrics as JSON lines, and
//! checkpoints that resume a run exactly.
//!
//! ```text
//! runs/maze2d-umaze/default/
//!   writer.lock                 who trains into the folder now (see [`RunDir::lock`])
//!   config.toml                 the resolved config (profile and --set applied)
//!   metrics.jsonl               one JSON object per logged iteration
//!   checkpoints/step-00001000/  one folder per checkpoint, complete once state.json exists
//!     model.bpk  model-optim.bpk  ema.bpk  critic.bpk  critic-target.bpk  critic-optim.bpk
//!     ema.safetensors           the planning network with its normalisers (for users)
//!     state.json                iteration, normalisers, format
//! ```
//!
//! A checkpoint is written into a `.tmp-` folder and renamed into place, so a crash leaves the
//! previous checkpoint intact. Training weights use burn's burnpack format, which keeps the
//! parameter ids the optimiser states are keyed by; `ema.safetensors` is the portable export.

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};
use ssd_critic::{Critic, CriticDims, TwinQ};
use ssd_data::Normalizer;
use ssd_model::Ema;
use ssd_model::checkpoint::{load_pack, save_pack};

use crate::algorithm::{Normalizers, Ssd};
use crate::config::ExperimentConfig;
use crate::error::TrainError;

/// The value of `format` in `state.json`.
pub const CHECKPOINT_FORMAT: &str = "ssd-train-checkpoint/1";

/// What `state.json` of a checkpoint holds.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointState {
    /// [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// Iterations done.
    pub step: usize,
    /// Critic updates done (its target-network clock).
    pub critic_steps: usize,
    /// Observation normaliser.
    pub obs_normalizer: Normalizer,
    /// Action normaliser.
    pub act_normalizer: Normalizer,
    /// Goal normaliser.
    pub goal_normalizer: Normalizer,
    /// Wall-clock seconds of the iterations up to this checkpoint, summed over every resume
    /// (`None`: written before this was recorded, or resumed from such a checkpoint).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_seconds: Option<f64>,
}

impl CheckpointState {
    /// Reads and checks `state.json` of the checkpoint folder `dir`.
    pub fn read(dir: &Path) -> Result<Self, TrainError> {
        let path = dir.join("state.json");
        let text = std::fs::read_to_string(&path).map_err(|e| {
            run_error(&path, format!("not a complete checkpoint (cannot read state.json: {e})"))
        })?;
        let state: CheckpointState = serde_json::from_str(&text)
            .map_err(|e| run_error(&path, format!("corrupt state.json: {e}")))?;
        if state.format != CHECKPOINT_FORMAT {
            return Err(run_error(
                &path,
                format!("format {:?}, this program reads {CHECKPOINT_FORMAT:?}", state.format),
            ));
        }
        Ok(state)
    }

    /// The normalisers the checkpoint was trained with.
    pub fn into_normalizers(self) -> Normalizers {
        Normalizers {
            obs: self.obs_normalizer,
            act: self.act_normalizer,
            goal: self.goal_normalizer,
        }
    }
}

/// A run's folder.
#[derive(Debug, Clone)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The folder `root`, created if needed.
    pub fn create(root: impl Into<PathBuf>) -> Result<Self, TrainError> {
        let root = root.into();
        std::fs::create_dir_all(root.join("checkpoints")).map_err(|e| run_error(&root, e))?;
        Ok(RunDir { root })
    }

    /// The one writer's right to the folder, for as long as the returned [`RunLock`] lives: an
    /// exclusive lock on `writer.lock`, which names `holder` (who is asking, such as the
    /// command line). A second caller gets [`TrainError::RunInUse`] naming the holder. The
    /// operating system drops the lock when its process ends, however it ends, so the file a
    /// killed run leaves behind does not block a `--resume`.
    pub fn lock(&self, holder: &str) -> Result<RunLock, TrainError> {
        use std::io::{Read, Seek, Write};
        let path = self.root.join("writer.lock");
        let mut file = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| run_error(&path, e))?;
        match file.try_lock() {
            Ok(()) => {
                let line = format!("pid {} on {}: {holder}\n", std::process::id(), host_name());
                file.set_len(0)
                    .and_then(|()| file.rewind())
                    .and_then(|()| file.write_all(line.as_bytes()))
                    .and_then(|()| file.sync_data())
                    .map_err(|e| run_error(&path, e))?;
                Ok(RunLock { _file: file })
            }
            Err(std::fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                let since = std::fs::metadata(&path)
                    .and_then(|m| m.modified())
                    .ok()
                    .and_then(|t| t.elapsed().ok())
                    .map_or(String::new(), |d| format!(" for {} s", d.as_secs()));
                Err(TrainError::RunInUse {
                    path: self.root.clone(),
                    holder: format!("{}{since}", holder.trim()),
                })
            }
            Err(std::fs::TryLockError::Error(e)) => Err(run_error(&path, e)),
        }
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `config.toml`.
    pub fn config_path(&self) -> PathBuf {
        self.root.join("config.toml")
    }

    /// `metrics.jsonl`.
    pub fn metrics_path(&self) -> PathBuf {
        self.root.join("metrics.jsonl")
    }

    /// Complete checkpoints, oldest first.
    pub fn checkpoints(&self) -> Result<Vec<PathBuf>, TrainError> {
        let dir = self.root.join("checkpoints");
        let mut found: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(|e| run_error(&dir, e))?
            .flatten()
            .map(|e| e.path())
            .filter(|p| {
                p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("step-"))
                    && p.join("state.json").exists()
            })
            .collect();
        found.sort();
        Ok(found)
    }

    /// The newest complete checkpoint.
    pub fn latest_checkpoint(&self) -> Result<Option<PathBuf>, TrainError> {
        Ok(self.checkpoints()?.pop())
    }

    /// Deletes all but the newest `keep` complete checkpoints.
    pub fn prune_checkpoints(&self, keep: usize) -> Result<(), TrainError> {
        let all = self.checkpoints()?;
        for old in &all[..all.len().saturating_sub(keep)] {
            std::fs::remove_dir_all(old).map_err(|e| run_error(old, e))?;
        }
        Ok(())
    }

    /// Writes a checkpoint of `ssd` at its current iteration, `train_seconds` its iterations'
    /// wall-clock time over every resume (where known); returns its folder.
    pub fn save_checkpoint(
        &self,
        ssd: &Ssd,
        train_seconds: Option<f64>,
    ) -> Result<PathBuf, TrainError> {
        let name = format!("step-{:08}", ssd.step);
        let dir = self.root.join("checkpoints");
        let tmp = dir.join(format!(".tmp-{name}"));
        let done = dir.join(&name);
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(|e| run_error(&tmp, e))?;
        }
        std::fs::create_dir_all(&tmp).map_err(|e| run_error(&tmp, e))?;

        save_pack(&ssd.model, &tmp.join("model.bpk"))?;
        save_pack(ssd.ema.model(), &tmp.join("ema.bpk"))?;
        save_pack(ssd.critic.online(), &tmp.join("critic.bpk"))?;
        save_pack(ssd.critic.target(), &tmp.join("critic-target.bpk"))?;
        let optim = |o: &burn::optim::ModuleOptimizer, file: &str| {
            let path = tmp.join(file);
            o.save(&path).map_err(|e| run_error(&path, e))
        };
        optim(&ssd.model_optim, "model-optim.bpk")?;
        optim(ssd.critic.optimizer(), "critic-optim.bpk")?;

        let n = &ssd.normalizers;
        let mut meta = ssd_model::checkpoint::Metadata::new();
        meta.insert("ssd.normalizer.obs".into(), n.obs.to_json());
        meta.insert("ssd.normalizer.act".into(), n.act.to_json());
        meta.insert("ssd.normalizer.goal".into(), n.goal.to_json());
        meta.insert("ssd.step".into(), ssd.step.to_string());
        ssd.ema.model().save(&tmp.join("ema.safetensors"), &meta)?;

        let state = CheckpointState {
            format: CHECKPOINT_FORMAT.into(),
            step: ssd.step,
            critic_steps: ssd.critic.steps(),
            obs_normalizer: n.obs.clone(),
            act_normalizer: n.act.clone(),
            goal_normalizer: n.goal.clone(),
            train_seconds,
        };
        let state_path = tmp.join("state.json");
        let json = serde_json::to_string_pretty(&state).expect("plain data serialises");
        std::fs::write(&state_path, json).map_err(|e| run_error(&state_path, e))?;

        if done.exists() {
            std::fs::remove_dir_all(&done).map_err(|e| run_error(&done, e))?;
        }
        std::fs::rename(&tmp, &done).map_err(|e| run_error(&done, e))?;
        Ok(done)
    }
}

/// The iteration of a checkpoint folder, from its name (`step-00001000` → 1000).
pub fn checkpoint_step(checkpoint: &Path) -> Option<usize> {
    checkpoint.file_name()?.to_str()?.strip_prefix("step-")?.parse().ok()
}

/// Rebuilds the learners of `config` from the checkpoint folder `dir`, on `device`.
pub fn load_checkpoint(
    dir: &Path,
    config: &ExperimentConfig,
    shape: ssd_model::TrajectoryShape,
    device: &Device,
) -> Result<Ssd, TrainError> {
    let state = CheckpointState::read(dir)?;
    let critic_steps = state.critic_steps;
    let step = state.step;
    let normalizers = state.into_normalizers();
    let mut ssd = Ssd::new(config, shape, normalizers, device)?;
    load_pack(&mut ssd.model, &dir.join("model.bpk"))?;
    let mut ema_model = ssd.model.valid();
    load_pack(&mut ema_model, &dir.join("ema.bpk"))?;
    ssd.ema = Ema::from_model(config.ema, ema_model);
    let optim = |file: &str, epsilon: Option<f64>| {
        let path = dir.join(file);
        ssd_critic::adam(epsilon).load(&path).map_err(|e| run_error(&path, e))
    };
    ssd.model_optim = optim("model-optim.bpk", config.train.adam_epsilon)?;

    let dims = critic_dims(shape);
    let online = load_online_heads(&dir.join("critic.bpk"), config, dims, device)?;
    let mut target = TwinQ::new(critic_input(dims), &config.critic.hidden, 0, device);
    load_pack(&mut target, &dir.join("critic-target.bpk"))?;
    ssd.critic = Critic::from_parts(
        config.critic.clone(),
        dims,
        device,
        online,
        Some(target),
        Some(optim("critic-optim.bpk", config.critic.adam_epsilon)?),
        critic_steps,
    );
    crate::algorithm::scale_critic_inputs(&mut ssd.critic, &ssd.normalizers)?;
    ssd.step = step;
    Ok(ssd)
}

/// Writes the online heads of `critic` to `path` in the layout of a checkpoint's `critic.bpk`
/// (e.g. a critic fitted alone, to plan a run's checkpoint with: see [`load_critic`]).
pub fn save_critic_heads(critic: &Critic, path: &Path) -> Result<(), TrainError> {
    Ok(save_pack(critic.online(), path)?)
}

/// The critic of the checkpoint folder `dir`, its online heads only (no target heads or
/// optimiser state: for planning, e.g. choosing among candidate plans).
pub fn load_critic(
    dir: &Path,
    config: &ExperimentConfig,
    shape: ssd_model::TrajectoryShape,
    device: &Device,
) -> Result<Critic, TrainError> {
    let dims = critic_dims(shape);
    let heads = config.eval.critic_heads.clone().unwrap_or_else(|| dir.join("critic.bpk"));
    let online = load_online_heads(&heads, config, dims, device)?;
    let mut critic = Critic::from_parts(config.critic.clone(), dims, device, online, None, None, 0);
    if config.critic.normalize_inputs {
        crate::algorithm::scale_critic_inputs(
            &mut critic,
            &CheckpointState::read(dir)?.into_normalizers(),
        )?;
    }
    Ok(critic)
}

fn critic_dims(shape: ssd_model::TrajectoryShape) -> CriticDims {
    CriticDims { state_dim: shape.obs_dim, action_dim: shape.action_dim, goal_dim: shape.goal_dim }
}

fn critic_input(d: CriticDims) -> usize {
    d.state_dim + d.action_dim + d.goal_dim
}

/// The online heads in `file` (a checkpoint's `critic.bpk`), on the autodiff twin of `device`
/// (where [`Critic::from_parts`] wants them).
fn load_online_heads(
    file: &Path,
    config: &ExperimentConfig,
    dims: CriticDims,
    device: &Device,
) -> Result<TwinQ, TrainError> {
    let mut online =
        TwinQ::new(critic_input(dims), &config.critic.hidden, 0, &device.clone().autodiff());
    load_pack(&mut online, file)?;
    Ok(online)
}

/// The right to write a run folder ([`RunDir::lock`]); dropping it lets the next writer in.
#[derive(Debug)]
pub struct RunLock {
    _file: std::fs::File,
}

/// This machine's name, for a lock's holder line (`?` where the system does not say).
fn host_name() -> String {
    std::env::var("HOSTNAME")
        .ok()
        .or_else(|| std::fs::read_to_string("/proc/sys/kernel/hostname").ok())
        .map_or_else(|| "?".into(), |h| h.trim().to_string())
}

fn run_error(path: &Path, e: impl std::fmt::Display) -> TrainError {
    TrainError::Run { path: path.to_path_buf(), message: e.to_string() }
}
