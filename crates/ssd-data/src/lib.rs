//! Offline datasets for SSD and the data side of its Algorithm 1.
//!
//! This crate is the storage side of the project: it knows HDF5 (through `hdf5-metno`, built
//! with a bundled, statically linked HDF5) and nothing of MuJoCo or burn. It provides
//!
//! - [`D4rlDataset`]: the arrays of a D4RL file in memory (contiguous `f32`/`bool` arrays), read
//!   from and written to the layout of the released files (keys, dtypes, gzip), with checks that
//!   name the file and key of the first problem ([`DataError`]); [`FetchDataset`], GoFAR's Fetch
//!   layout (`o`, `ag`, `g`, `u`) in HDF5;
//! - [`Segmentation`]: D4RL's timeouts, Diffuser's leave-goal-region rule or the SSD authors' rule,
//!   and [`fix_stale_observations`] for D4RL's stale rows;
//! - [`EpisodeStore`]: the rows of all episodes, contiguous, with episode ranges; [`GoalMap`] is
//!   psi, the state-to-goal map;
//! - [`Normalizer`]: per-dimension min-max (the paper's) or Gaussian, serialisable;
//! - [`WindowSampler`]: windows `s_{t:t+h} || a_{t:t+h}`, goal relabelling (half inside the window
//!   at a recorded step `k`, half from elsewhere) and padding after the goal, as plain [`Batch`]
//!   arrays, deterministic for a seed whatever the number of threads;
//! - [`list_entries`], [`read_attributes`] and [`column_stats`] for inspecting any file.
//!
//! Files written here are plain HDF5: `h5py.File(path)["observations"][:]` reads them.
//!
//! # Example
//!
//! ```
//! use ndarray::{Array1, Array2};
//! use ssd_data::{Attributes, D4rlDataset};
//!
//! let n = 3;
//! let data = D4rlDataset {
//!     observations: Array2::zeros((n, 4)),
//!     actions: Array2::zeros((n, 2)),
//!     rewards: Array1::from(vec![0.0, 0.0, 1.0]),
//!     terminals: Array1::from(vec![false; n]),
//!     timeouts: Array1::from(vec![false, true, false]),
//!     infos: [("goal".to_string(), Array2::ones((n, 2)))].into(),
//! };
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("tiny.hdf5");
//! data.write(&path, &Attributes::from([("generator".into(), "doc".into())]))?;
//!
//! let back = D4rlDataset::read(&path)?;
//! assert_eq!(back, data);
//! assert_eq!(back.timeout_segments(), vec![0..2, 2..3]);
//! assert_eq!(ssd_data::read_attributes(&path)?["generator"], "doc");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! Sampling windows with relabelled goals from a store of two episodes:
//!
//! ```
//! use ssd_data::{EpisodeStore, GoalMap, NOT_IN_WINDOW, SamplerConfig, WindowMode, WindowSampler};
//!
//! // 20 steps of a 4-dim observation (x, y, vx, vy) and a 2-dim action; episodes 0..12, 12..20.
//! let obs: Vec<f32> = (0..20).flat_map(|t| [t as f32, 0.0, 1.0, 0.0]).collect();
//! let act = vec![0.5; 40];
//! let store = EpisodeStore::new(4, 2, obs, act, vec![0..12, 12..20], GoalMap::maze2d(), "mem".as_ref())?;
//! let config = SamplerConfig {
//!     horizon: 4, batch_size: 32, in_window_prob: 0.5, pad_after_goal: true,
//!     windows: WindowMode::Inside, seed: 7, ..SamplerConfig::default()
//! };
//! let sampler = WindowSampler::new(&store, config)?;
//! let batch = sampler.sample(0);
//! assert_eq!(batch.observations.len(), 32 * 5 * 4);
//! for i in 0..32 {
//!     let t = batch.start_rows[i] as f32;
//!     let k = batch.goal_step[i];
//!     if k != NOT_IN_WINDOW {
//!         assert_eq!(batch.goals[2 * i], t + k as f32); // g' = psi(s_{t+k}) = x of step t+k
//!     }
//! }
//! assert_eq!(batch, sampler.sample(0)); // deterministic
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod d4rl;
mod episodes;
mod error;
mod fetch;
mod h5;
mod normalizer;
mod sampler;
mod segment;

pub use d4rl::{
    Attributes, ColumnStats, D4rlDataset, EntrySummary, INFOS, column_stats, list_entries,
    read_attributes,
};
pub use episodes::{EpisodeStore, GoalMap};
pub use error::{DataError, Result};
pub use fetch::{FETCH_ACTION_DIM, FETCH_GOAL_DIM, FetchDataset};
pub use h5::{CHUNK_ROWS, GZIP_LEVEL};
pub use normalizer::{Normalizer, NormalizerKind, Normalizers};
pub use sampler::{
    Batch, DiffusionGoals, FutureGoal, NOT_IN_WINDOW, SamplerConfig, SamplerError, WindowMode,
    WindowSampler,
};
pub use segment::{Segmentation, StaleObservations, fix_stale_observations};
