//! SSD's composition crate: it joins `ssd-env` (physics), `ssd-data` (storage), `ssd-model`
//! (the diffusion model), `ssd-critic` (the critic) and `ssd-plan` (the planner and its
//! evaluations) into the trainer, experiment configs and run folders. It knows nothing of
//! command lines or terminals (the `ssd` program of `ssd-cli` calls in here) nor of tables and
//! figures (`ssd-reproduce`).
//!
//! - [`experiment`], an experiment from its name to a trained, evaluated run folder: config
//!   resolved, dataset made or read, training, end evaluation ([`progress::Progress`] reports
//!   long work);
//! - [`algorithm::Ssd`], Algorithm 1 of the paper, one iteration per
//!   [`algorithm::Ssd::train_step`]; [`trainer::train`], the outer loop; [`run::RunDir`], run
//!   folders and checkpoints;
//! - [`config::ExperimentConfig`], the TOML experiment configs of `configs/`, with profiles and
//!   `--set` overrides;
//! - [`datasets::maze2d_dataset`], from a collected stream to D4RL's arrays, and
//!   [`datasets::maze2d_attributes`], the provenance written beside them;
//! - [`datasets::replay_maze2d`], the replay check of `ssd data verify`;
//! - [`eval`], a checkpoint folder loaded into a planner and evaluated;
//! - [`diagnose`], how far a critic's value reaches toward a goal in a maze (`ssd diagnose`);
//! - [`datasets::fetch_dataset`] and [`datasets::fetch_attributes`], the same for Fetch episodes
//!   in GoFAR's layout, and [`datasets::replay_fetch`], their replay check.
//!
//! # Example
//!
//! Generate a small U-maze dataset and replay it through the simulator:
//!
//! ```
//! use ssd_env::{Maze2dCollectConfig, MazeLayout, collect_maze2d};
//! use ssd_train::datasets::{maze2d_dataset, replay_maze2d};
//!
//! let config = Maze2dCollectConfig { n_samples: 2_000, ..Maze2dCollectConfig::d4rl(MazeLayout::Umaze) };
//! let data = maze2d_dataset(collect_maze2d(&config, 1_000, |_| {})?);
//! let report = replay_maze2d(&data, MazeLayout::Umaze, "memory".as_ref(), 1)?;
//! assert!(report.max_one_step() < 1e-5);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod algorithm;
pub mod config;
pub mod datasets;
pub mod diagnose;
mod error;
pub mod eval;
pub mod experiment;
pub mod progress;
pub mod run;
pub mod trainer;

pub use error::TrainError;
