//! The paper's baselines in the same framework as SSD: the same datasets, simulator and one
//! evaluation loop (`ssd_plan`'s, through [`ssd_plan::PlanSource`]), so that a baseline differs
//! from SSD only where its paper does. Each method is one file that reads like its update rule.
//!
//! Fetch, as GoFAR's framework runs them ([`FetchMethod`], [`FetchConfig::of`] its settings,
//! [`train::run_fetch`] a run):
//! - `gcsl`: GCSL (hindsight relabelling to future achieved goals, the actor regressed onto the
//!   data's actions);
//! - `wgcsl`: WGCSL (the same regression weighted by a TD critic's advantage and the offset);
//! - `gofar`: GoFAR (no relabelling; a discriminator's reward, a value on the chi-square dual,
//!   the regression weighted by `max(0, e + 1)`; [`nets::Discriminator`]);
//! - `am`: Actionable Models, offline (a TD critic with goal chaining, GoFAR's conservative term
//!   as an option, the actor ascending it);
//! - `ddpg`: offline DDPG with HER relabelling (the actor ascends a TD critic);
//! - [`checkpoint`]: resumable training ([`checkpoint::FetchCheckpoints`]);
//! - [`her`]: GoFAR's transition sampler; [`normalizer`]: its running normaliser;
//! - [`policy`]: its actor and a trained [`policy::GoalPolicy`], a plan source of one-action
//!   plans; [`nets`]: the critic `QNet` and GoFAR's discriminator.
//!
//! Maze2D:
//! - [`diffuser`]: Diffuser, as the `--set` overrides that turn SSD's experiment into it (no
//!   prompts, no critic, the goal inpainted, one plan per episode); `ssd baseline diffuser
//!   maze2d-umaze` trains and evaluates it through SSD's own pipeline;
//! - [`dd`]: Decision Diffuser as the SSD authors run it (classifier-free guidance on the goal
//!   and the window's mean value, one plan per episode), the same way: `ssd baseline dd`.
//!
//! - [`iql`]: goal-conditioned IQL, its policy evaluated in the same loop (`ssd baseline iql`).
//!
//! - [`diffuser::guided_overrides`]: Diffuser-HER and Diffuser-AM (Diffuser guided by a Q
//!   trained beside it with HER or with AM's goal chaining).
//!
//! # Example
//!
//! WGCSL on a synthetic Fetch dataset whose actions point from the gripper to the goal, then
//! evaluated on FetchReach in the evaluation loop:
//!
//! ```
//! use ssd_baselines::{FetchConfig, FetchMethod, train::train_fetch};
//! use ssd_data::FetchDataset;
//! use ssd_env::FetchTask;
//! use ssd_plan::{FetchEvalConfig, evaluate_fetch_with};
//!
//! let (n, t, od) = (8, 5, 10);
//! let o: Vec<f32> = (0..n * t * od).map(|i| (i % 7) as f32 * 0.1).collect();
//! let ag: Vec<f32> = (0..n * t * 3).map(|i| (i % 5) as f32 * 0.1).collect();
//! let data = FetchDataset {
//!     n_episodes: n, obs_per_episode: t, obs_dim: od, o, ag,
//!     g: vec![0.5; n * (t - 1) * 3], u: vec![0.1; n * (t - 1) * 4],
//! };
//! let config = FetchConfig {
//!     updates: 20, batch_size: 16, hidden: vec![32], ..FetchConfig::of(FetchMethod::Wgcsl)
//! };
//! let device = ssd_model::BackendKind::Flex.device()?;
//! let policy = train_fetch(&data, &config, &device, |_, _| {})?;
//! let eval = FetchEvalConfig { episodes: 2, target_v: 1.0, replan_every: 1, seed: 0 };
//! let report = evaluate_fetch_with(&policy, od, FetchTask::Reach, eval)?;
//! assert_eq!(report.episodes, 2);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

mod am;
pub mod checkpoint;
mod config;
pub mod dd;
mod ddpg;
pub mod diffuser;
mod error;
mod gcsl;
mod gofar;
pub mod her;
pub mod iql;
pub mod learner;
pub mod nets;
pub mod normalizer;
pub mod policy;
pub mod train;
mod wgcsl;

pub use config::{AmChaining, DiscriminatorInit, FetchConfig, FetchMethod, WgcslAdvantage};
pub use error::BaselineError;
