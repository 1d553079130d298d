//! The Fetch robotics tasks of gymnasium-robotics 1.4.2 (Reach, Push, Slide, PickAndPlace) on
//! MuJoCo, with the package's own models.
//!
//! Facts from gymnasium-robotics (`envs/robot_env.py`, `envs/fetch/*.py`,
//! `utils/mujoco_utils.py`, `utils/rotations.py`): the set-up, reset, goal sampling, step,
//! observation, reward and success rules are reproduced as the `-v4` environments define them.
//! The models (XML, meshes, texture) are not part of this repository: `cargo xtask setup`
//! unpacks them from the pinned wheel into `.tools/`, and [`fetch_assets_dir`] finds them
//! through `SSD_FETCH_ASSETS`.
//!
//! Beside the environment ([`FetchEnv`]): scripted experts ([`FetchExpert`]) and the collector
//! of offline data in GoFAR's protocol ([`collect_fetch`]).

mod collect;
mod env;
mod expert;
mod task;

pub use collect::{
    FETCH_GENERATOR_VERSION, FetchCollectConfig, FetchEpisodes, FetchPolicy, GOFAR_EPISODES,
    GOFAR_EXPERT_FRACTION, GOFAR_OBS_PER_EPISODE, collect_fetch, episode_seed,
};
pub use env::{FETCH_ASSETS_ENV, FetchEnv, fetch_assets_dir, mat2euler};
pub use expert::{
    EXPERT_GAIN, FetchExpert, SLIDE_DECELERATION, SlidePlan, SlideStrike, expert_name,
    plan_slide_strike,
};
pub use task::{
    ACTION_DIM, ACTION_SCALE, DISTANCE_THRESHOLD, FetchTask, GOAL_DIM, GRIPPER_ROTATION,
    GRIPPER_TARGET_OFFSET, MAX_EPISODE_STEPS, MAX_TARGET_HEIGHT, MIN_OBJECT_DISTANCE, N_SUBSTEPS,
    OBJECT_OBS_DIM, REACH_OBS_DIM, SETUP_BLOCKS, TARGET_IN_AIR_PROBABILITY, compute_reward,
    goal_distance, is_success,
};
