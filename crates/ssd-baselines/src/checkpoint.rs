//! Checkpoints of a Fetch baseline's training: everything an update reads (the networks, their
//! optimisers' state, the normalisers' sums, the random streams' positions), written atomically
//! into one folder, so that a resumed run goes on bit for bit where it stopped, and a finished
//! one gives its policy back without training again.

use std::path::{Path, PathBuf};

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::FetchConfig;
use crate::error::BaselineError;
use crate::normalizer::RunningNormalizer;

/// The format of `state.json`; a checkpoint of another format is an error, not a guess.
const FORMAT: &str = "ssd-baselines-fetch-1";

/// Where a Fetch baseline's training keeps its checkpoint, and how often it writes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FetchCheckpoints {
    /// The folder (`checkpoint/` inside it holds the last checkpoint; `writer.lock` makes one
    /// writer per folder).
    pub dir: PathBuf,
    /// Updates between checkpoints (the last update always writes one).
    pub every: usize,
}

/// A random stream's position: its seed, stream and word.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct RngState {
    seed: [u8; 32],
    stream: u64,
    /// The word position, as a decimal string (JSON numbers stop at 2^53).
    word_pos: String,
}

impl RngState {
    pub fn of(rng: &ChaCha8Rng) -> Self {
        RngState {
            seed: rng.get_seed(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    pub fn restore(&self) -> Result<ChaCha8Rng, BaselineError> {
        use rand::SeedableRng;
        let pos = self.word_pos.parse::<u128>().map_err(|e| bad_state(&e.to_string()))?;
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(pos);
        Ok(rng)
    }
}

/// What `state.json` holds besides the networks.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct TrainState {
    format: String,
    /// The settings that wrote it (a resume must match them, but for `updates`).
    pub config: FetchConfig,
    /// Updates done.
    pub update: usize,
    /// Seconds of training over every resume.
    pub train_seconds: f64,
    /// The actor's loss at the last update.
    pub loss: f32,
    pub obs_norm: RunningNormalizer,
    pub goal_norm: RunningNormalizer,
    pub sampler: RngState,
    pub chain: RngState,
}

impl TrainState {
    /// The state after `update` updates.
    pub fn new(
        config: &FetchConfig,
        (update, train_seconds, loss): (usize, f64, f32),
        (obs_norm, goal_norm): (&RunningNormalizer, &RunningNormalizer),
        (sampler, chain): (&ChaCha8Rng, &ChaCha8Rng),
    ) -> Self {
        TrainState {
            format: FORMAT.into(),
            config: config.clone(),
            update,
            train_seconds,
            loss,
            obs_norm: obs_norm.clone(),
            goal_norm: goal_norm.clone(),
            sampler: RngState::of(sampler),
            chain: RngState::of(chain),
        }
    }
}

fn bad_state(why: &str) -> BaselineError {
    BaselineError::Settings(format!("a damaged Fetch baseline checkpoint: {why}"))
}

/// A checkpoint file's error, named by its path.
pub(crate) fn io_error(path: &Path, e: impl std::fmt::Display) -> BaselineError {
    BaselineError::Checkpoint { path: path.to_path_buf(), message: e.to_string() }
}

/// The right to write a checkpoint folder; dropping it lets the next writer in.
#[derive(Debug)]
pub struct WriterLock {
    _file: std::fs::File,
}

impl FetchCheckpoints {
    /// Takes the folder's writer lock (creating the folder), or says who holds it.
    pub fn lock(&self) -> Result<WriterLock, BaselineError> {
        std::fs::create_dir_all(&self.dir).map_err(|e| io_error(&self.dir, e))?;
        let path = self.dir.join("writer.lock");
        let file = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
            .map_err(|e| io_error(&path, e))?;
        file.try_lock().map_err(|_| {
            BaselineError::Settings(format!(
                "{} is being written by another process; one writer per checkpoint folder",
                self.dir.display()
            ))
        })?;
        Ok(WriterLock { _file: file })
    }

    /// The folder of the last checkpoint.
    pub(crate) fn checkpoint(&self) -> PathBuf {
        self.dir.join("checkpoint")
    }

    /// The state of the folder's checkpoint, if it has one, checked against `config`: the same
    /// settings but for `updates`, and no more updates done than `config` asks for.
    pub(crate) fn read_state(
        &self,
        config: &FetchConfig,
    ) -> Result<Option<TrainState>, BaselineError> {
        // A writer killed between its two renames left the previous checkpoint aside.
        let (done, old) = (self.checkpoint(), self.dir.join(".checkpoint-old"));
        if !done.exists() && old.exists() {
            std::fs::rename(&old, &done).map_err(|e| io_error(&old, e))?;
        }
        let path = done.join("state.json");
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path).map_err(|e| io_error(&path, e))?;
        let state: TrainState = serde_json::from_str(&text).map_err(|e| io_error(&path, e))?;
        if state.format != FORMAT {
            return Err(bad_state(&format!("format {:?}, expected {FORMAT:?}", state.format)));
        }
        let theirs = FetchConfig { updates: config.updates, ..state.config.clone() };
        if &theirs != config {
            return Err(BaselineError::Settings(format!(
                "the checkpoint in {} was written with other settings ({}); resume with the \
                 same ones or use another folder",
                self.dir.display(),
                serde_json::to_string(&state.config).unwrap_or_default()
            )));
        }
        if state.update > config.updates {
            return Err(BaselineError::Settings(format!(
                "the checkpoint in {} has {} updates done, more than the {} asked for",
                self.dir.display(),
                state.update,
                config.updates
            )));
        }
        Ok(Some(state))
    }

    /// Writes `state` and, by `networks` (given the folder), the networks as the folder's
    /// checkpoint (into a temporary folder first, then renamed over the old one).
    pub(crate) fn write(
        &self,
        state: &TrainState,
        networks: impl FnOnce(&Path) -> Result<(), BaselineError>,
    ) -> Result<(), BaselineError> {
        let tmp = self.dir.join(".checkpoint-tmp");
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(|e| io_error(&tmp, e))?;
        }
        std::fs::create_dir_all(&tmp).map_err(|e| io_error(&tmp, e))?;
        networks(&tmp)?;
        let path = tmp.join("state.json");
        let json = serde_json::to_string_pretty(state).expect("plain data serialises");
        std::fs::write(&path, json).map_err(|e| io_error(&path, e))?;
        let done = self.checkpoint();
        let old = self.dir.join(".checkpoint-old");
        if done.exists() {
            if old.exists() {
                std::fs::remove_dir_all(&old).map_err(|e| io_error(&old, e))?;
            }
            std::fs::rename(&done, &old).map_err(|e| io_error(&done, e))?;
        }
        std::fs::rename(&tmp, &done).map_err(|e| io_error(&done, e))?;
        if old.exists() {
            std::fs::remove_dir_all(&old).map_err(|e| io_error(&old, e))?;
        }
        Ok(())
    }
}
