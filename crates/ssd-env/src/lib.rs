//! Goal-conditioned MuJoCo environments for SSD and the collectors that make their datasets.
//!
//! This crate is the physics side of the project: it knows MuJoCo (through `mujoco-rs`, which
//! binds MuJoCo 3.17.0) and nothing of HDF5 or burn. It provides
//!
//! - [`GoalEnv`], the interface every environment implements: seeded reset, step, observation,
//!   goal, achieved goal, success, and the full simulator state for replaying recorded data;
//! - [`Maze2dEnv`], D4RL's Maze2D point mass in the three layouts of [`MazeLayout`], with D4RL's
//!   model options, step, reward, reset and target rules;
//! - [`WaypointController`] and [`GridPlanner`], D4RL's data-collection controller;
//! - [`collect_maze2d`], D4RL's dataset procedure, returning a [`Maze2dStream`] of plain arrays;
//! - [`FetchEnv`], gymnasium-robotics' Fetch arm in the four tasks of [`FetchTask`] (Reach, Push,
//!   Slide, PickAndPlace), on the package's own models, with its set-up, reset, goal, step,
//!   observation and reward rules (module [`fetch`] has the task constants), and
//!   [`FetchEnv::reset_to`] to start an episode from a recorded object position and goal;
//! - [`FetchExpert`], scripted experts for the four tasks, and [`collect_fetch`], GoFAR's offline
//!   data procedure (random and expert episodes, mixed), returning [`FetchEpisodes`] of plain
//!   arrays.
//!
//! # Example
//!
//! Drive the particle to the goal of the U-maze with D4RL's controller:
//!
//! ```
//! use ssd_env::{ControllerConfig, GoalEnv, Maze2dEnv, MazeLayout, MazeTask, WaypointController};
//!
//! let mut env = Maze2dEnv::new(MazeLayout::Umaze, MazeTask::SingleGoal)?;
//! let mut controller = WaypointController::new(MazeLayout::Umaze.grid(), ControllerConfig::default());
//! let mut rng = ssd_env::rng_for(0, 0);
//! env.reset(0);
//! let mut steps = 0;
//! while !env.is_success() {
//!     let (action, _) = controller.action(env.xy(), env.velocity(), env.target(), &mut rng);
//!     env.step(&action)?;
//!     steps += 1;
//! }
//! assert!(steps < env.spec().max_episode_steps);
//! # Ok::<(), ssd_env::EnvError>(())
//! ```
//!
//! # Set-up
//!
//! `mujoco-rs` links MuJoCo 3.17.0 dynamically from `MUJOCO_DYNAMIC_LINK_DIR`; in this workspace
//! `cargo xtask setup` installs it and `.cargo/config.toml` points there. This crate's build
//! script copies the library next to the build outputs so that `cargo test` and `cargo run`
//! find it at run time.
//!
//! The Fetch models (gymnasium-robotics 1.4.2's `envs/assets/fetch/*.xml` with their meshes and
//! texture) are not in the repository either: `cargo xtask setup` unpacks them from the pinned
//! PyPI wheel into `.tools/gymnasium-robotics-1.4.2/assets/`, and `.cargo/config.toml` points
//! `SSD_FETCH_ASSETS` at the `fetch` folder there. [`fetch_assets_dir`] reads the variable at
//! run time, falling back to its value at build time; without either, [`FetchEnv::new`] fails
//! with [`EnvError::FetchAssets`].
#![deny(missing_docs)]

mod error;
pub mod fetch;
mod goal_env;
pub mod maze2d;
mod seed;

pub use error::EnvError;
pub use fetch::{
    FetchCollectConfig, FetchEnv, FetchEpisodes, FetchExpert, FetchPolicy, FetchTask,
    collect_fetch, fetch_assets_dir,
};
pub use goal_env::{ACTION_BOUND, EnvSpec, GoalEnv, Transition};
pub use maze2d::{
    CellIdx, ControllerConfig, GridPlanner, Maze2dCollectConfig, Maze2dEnv, Maze2dStream, MazeGrid,
    MazeLayout, MazeTask, WaypointController, collect_maze2d, within_goal,
};
pub use seed::{EnvRng, rng_for};
