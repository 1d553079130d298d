//! The reproduction of the paper's tables: every run they need (experiment x training seed),
//! trained and evaluated locally or as Slurm job arrays, and the complete runs collected into
//! tables and figures. The one crate that joins training (`ssd-train`) and reporting
//! (`ssd-report`); it knows nothing of command lines (the `ssd` program's `reproduce-tables`
//! parses its flags into a [`Grid`] and calls in here).
//!
//! - [`Grid`] and [`RunSpec`]: the runs, their folders and configs; [`RunRecord`], what a
//!   complete run records (`reproduce.json`);
//! - [`reproduce`]: the whole reproduction, the pending runs launched and the complete ones
//!   collected;
//! - [`task::run_task`]: one run trained, evaluated (main, target-value sweep, one plan) and
//!   recorded, resumably;
//! - [`launch`]: the pending tasks as child processes ([`launch::run_local`]) or Slurm job
//!   arrays ([`launch::submit_slurm`]);
//! - [`collect::collect`]: the complete runs as the paper's tables and the figures;
//! - [`keep`]: the complete runs' small files kept beside the tables (committed with them) and
//!   restored on a fresh clone, so that the grid resumes where it stopped;
//! - [`diagnose`]: why a Maze2D run plans as it does (its critic's reach, its first plans).
//!
//! # Example
//!
//! The runs of a two-seed grid of the U-maze, and the config of one:
//!
//! ```
//! use std::path::Path;
//! use ssd_reproduce::{Grid, Method};
//!
//! let grid = Grid {
//!     profile: "smoke".into(),
//!     experiments: vec!["maze2d-umaze".into()],
//!     methods: vec![Method::Ssd],
//!     seeds: vec![0, 1],
//!     configs: Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs"),
//!     runs: "runs".into(),
//!     sets: vec![],
//!     sweep_episodes: None,
//!     sweep: false,
//! };
//! let runs = grid.runs()?;
//! assert_eq!(runs[1].dir, Path::new("runs/maze2d-umaze/smoke-seed1"));
//! assert_eq!(grid.config(&runs[1])?.train.seed, 1);
//! # Ok::<(), ssd_reproduce::ReproduceError>(())
//! ```
#![deny(missing_docs)]

pub mod collect;
pub mod diagnose;
mod error;
mod grid;
pub mod keep;
pub mod launch;
mod reproduce;
pub mod task;

pub use error::ReproduceError;
pub use grid::{
    EXPERIMENTS, Grid, Method, MetricValue, RunRecord, RunSpec, SweepPoint, fetch_point,
    learning_curve, maze_point, parse_seeds, seeds_flag, sweep_values,
};
pub use reproduce::{Launcher, Outcome, Reproduction, reproduce};
