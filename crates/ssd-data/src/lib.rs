//! Offline datasets for SSD, starting with D4RL's HDF5 layout.
//!
//! This crate is the storage side of the project: it knows HDF5 (through `hdf5-metno`, built
//! with a bundled, statically linked HDF5) and nothing of MuJoCo or burn. It provides
//!
//! - [`D4rlDataset`]: the arrays of a D4RL file in memory (contiguous `f32`/`bool` arrays), read
//!   from and written to the layout of the released files (keys, dtypes, gzip), with checks that
//!   name the file and key of the first problem ([`DataError`]);
//! - [`list_entries`], [`read_attributes`] and [`column_stats`] for inspecting any file;
//! - [`D4rlDataset::timeout_segments`], the stream split at D4RL's timeout flags.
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
pub use normalizer::{Normalizer, NormalizerKind};
pub use sampler::{Batch, NOT_IN_WINDOW, SamplerConfig, SamplerError, WindowMode, WindowSampler};
pub use segment::{Segmentation, StaleObservations, fix_stale_observations};
