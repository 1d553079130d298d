//! The four Fetch tasks and their constants (gymnasium-robotics 1.4.2, the `-v4` environments).

use std::fmt;
use std::str::FromStr;

use crate::error::EnvError;

/// Distance between achieved goal and goal below which an episode counts a success
/// (`distance_threshold`).
pub const DISTANCE_THRESHOLD: f64 = 0.05;
/// Scale of the position part of an action: a unit action moves the mocap target by 5 cm.
pub const ACTION_SCALE: f64 = 0.05;
/// MuJoCo steps per environment step (`n_substeps`).
pub const N_SUBSTEPS: usize = 20;
/// Length of an action: end-effector position delta (3) and gripper (1).
pub const ACTION_DIM: usize = 4;
/// Length of a goal (a position).
pub const GOAL_DIM: usize = 3;
/// Steps of one episode (the registered `max_episode_steps`); the tasks never terminate.
pub const MAX_EPISODE_STEPS: usize = 50;
/// Offset from the grip site (in the initial pose) to where set-up moves the mocap target,
/// before the task's [`FetchTask::gripper_extra_height`] is added to z.
pub const GRIPPER_TARGET_OFFSET: [f64; 3] = [-0.498, 0.005, -0.431];
/// The fixed end-effector orientation (a quaternion, w first): the set-up's mocap orientation,
/// and the delta added to the gripper's orientation at every step.
pub const GRIPPER_ROTATION: [f64; 4] = [1.0, 0.0, 1.0, 0.0];
/// Set-up: environment-step-sized blocks of [`N_SUBSTEPS`] MuJoCo steps that let the arm settle.
pub const SETUP_BLOCKS: usize = 10;
/// An object is placed at least this far (in xy) from the initial gripper position.
pub const MIN_OBJECT_DISTANCE: f64 = 0.1;
/// Upper end of the extra height `U(0, 0.45)` of an in-air target.
pub const MAX_TARGET_HEIGHT: f64 = 0.45;
/// Probability that an in-air task draws its target above the table.
pub const TARGET_IN_AIR_PROBABILITY: f64 = 0.5;
/// Length of an observation of a task with an object.
pub const OBJECT_OBS_DIM: usize = 25;
/// Length of an observation of Reach (no object).
pub const REACH_OBS_DIM: usize = 10;

/// One of the four Fetch robotics tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FetchTask {
    /// `fetch-reach`: move the gripper to a target in the air (no object, gripper blocked).
    Reach,
    /// `fetch-push`: push a block to a target on the table (gripper blocked).
    Push,
    /// `fetch-slide`: slide a puck to a target on the table beyond reach (gripper blocked).
    Slide,
    /// `fetch-pick-and-place`: move a block to a target on the table or in the air (gripper free,
    /// position-actuated fingers).
    PickAndPlace,
}

impl FetchTask {
    /// All tasks.
    pub const ALL: [FetchTask; 4] =
        [FetchTask::Reach, FetchTask::Push, FetchTask::Slide, FetchTask::PickAndPlace];

    /// Our name of the task, e.g. `fetch-push`.
    pub fn name(self) -> &'static str {
        match self {
            FetchTask::Reach => "fetch-reach",
            FetchTask::Push => "fetch-push",
            FetchTask::Slide => "fetch-slide",
            FetchTask::PickAndPlace => "fetch-pick-and-place",
        }
    }

    /// The gymnasium-robotics id of the environment we reproduce, e.g. `FetchPush-v4`.
    pub fn gym_id(self) -> &'static str {
        match self {
            FetchTask::Reach => "FetchReach-v4",
            FetchTask::Push => "FetchPush-v4",
            FetchTask::Slide => "FetchSlide-v4",
            FetchTask::PickAndPlace => "FetchPickAndPlace-v4",
        }
    }

    /// The model file in the assets folder, e.g. `push.xml`.
    pub fn xml_file(self) -> &'static str {
        match self {
            FetchTask::Reach => "reach.xml",
            FetchTask::Push => "push.xml",
            FetchTask::Slide => "slide.xml",
            FetchTask::PickAndPlace => "pick_and_place.xml",
        }
    }

    /// Whether the task has an object (`object0`): all but Reach.
    pub fn has_object(self) -> bool {
        self != FetchTask::Reach
    }

    /// Whether the gripper is blocked (fingers held closed at qpos 0): all but PickAndPlace.
    pub fn block_gripper(self) -> bool {
        self != FetchTask::PickAndPlace
    }

    /// Extra height of the set-up's gripper target above the table (`gripper_extra_height`).
    pub fn gripper_extra_height(self) -> f64 {
        match self {
            FetchTask::Reach | FetchTask::PickAndPlace => 0.2,
            FetchTask::Push => 0.0,
            FetchTask::Slide => -0.02,
        }
    }

    /// Whether half of the targets are drawn in the air (`target_in_the_air`): Reach and
    /// PickAndPlace. (Reach's targets are always a cube around the gripper; the flag only
    /// matters for tasks with an object.)
    pub fn target_in_the_air(self) -> bool {
        matches!(self, FetchTask::Reach | FetchTask::PickAndPlace)
    }

    /// Offset added to a target of a task with an object (`target_offset`): Slide's targets lie
    /// 0.4 further along x.
    pub fn target_offset(self) -> [f64; 3] {
        match self {
            FetchTask::Slide => [0.4, 0.0, 0.0],
            _ => [0.0; 3],
        }
    }

    /// Half-width of the uniform xy offset of the object from the initial gripper position
    /// (`obj_range`).
    pub fn obj_range(self) -> f64 {
        match self {
            FetchTask::Slide => 0.1,
            _ => 0.15,
        }
    }

    /// Half-width of the uniform offset of a target from the initial gripper position
    /// (`target_range`).
    pub fn target_range(self) -> f64 {
        match self {
            FetchTask::Slide => 0.3,
            _ => 0.15,
        }
    }

    /// The joint values set before the arm settles (`initial_qpos`), as (joint name, qpos).
    pub fn initial_qpos(self) -> &'static [(&'static str, &'static [f64])] {
        const OBJECT_TABLE: [f64; 7] = [1.25, 0.53, 0.4, 1.0, 0.0, 0.0, 0.0];
        match self {
            FetchTask::Reach => &[
                ("robot0:slide0", &[0.4049]),
                ("robot0:slide1", &[0.48]),
                ("robot0:slide2", &[0.0]),
            ],
            FetchTask::Push | FetchTask::PickAndPlace => &[
                ("robot0:slide0", &[0.405]),
                ("robot0:slide1", &[0.48]),
                ("robot0:slide2", &[0.0]),
                ("object0:joint", &OBJECT_TABLE),
            ],
            FetchTask::Slide => &[
                ("robot0:slide0", &[0.05]),
                ("robot0:slide1", &[0.48]),
                ("robot0:slide2", &[0.0]),
                ("object0:joint", &[1.7, 1.1, 0.41, 1.0, 0.0, 0.0, 0.0]),
            ],
        }
    }

    /// Length of an observation: 25 with an object, 10 for Reach.
    pub fn obs_dim(self) -> usize {
        if self.has_object() { OBJECT_OBS_DIM } else { REACH_OBS_DIM }
    }
}

impl fmt::Display for FetchTask {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for FetchTask {
    type Err = EnvError;

    /// Accepts our names (`fetch-push`), the bare task (`push`, `pick-and-place`) and the
    /// gymnasium-robotics ids with or without the version (`FetchPush-v4`, `FetchPush`).
    fn from_str(s: &str) -> Result<Self, EnvError> {
        let bare = s.strip_suffix("-v4").unwrap_or(s);
        let bare = bare.strip_prefix("fetch-").unwrap_or(bare);
        match bare {
            "reach" | "FetchReach" => Ok(FetchTask::Reach),
            "push" | "FetchPush" => Ok(FetchTask::Push),
            "slide" | "FetchSlide" => Ok(FetchTask::Slide),
            "pick-and-place" | "FetchPickAndPlace" => Ok(FetchTask::PickAndPlace),
            _ => Err(EnvError::UnknownEnv {
                name: s.to_string(),
                known: FetchTask::ALL.iter().map(|t| t.name()).collect::<Vec<_>>().join(", "),
            }),
        }
    }
}

/// Euclidean distance between two goals (`goal_distance`).
pub fn goal_distance(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum::<f64>().sqrt()
}

/// The sparse reward of achieving `achieved` when the goal is `goal`: `-1` if their distance
/// exceeds [`DISTANCE_THRESHOLD`], else `0` (`compute_reward` with `reward_type="sparse"`).
pub fn compute_reward(achieved: &[f64], goal: &[f64]) -> f64 {
    if goal_distance(achieved, goal) > DISTANCE_THRESHOLD { -1.0 } else { 0.0 }
}

/// Whether `achieved` is a success for `goal`: distance below [`DISTANCE_THRESHOLD`]
/// (`_is_success`).
pub fn is_success(achieved: &[f64], goal: &[f64]) -> bool {
    goal_distance(achieved, goal) < DISTANCE_THRESHOLD
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for task in FetchTask::ALL {
            assert_eq!(task.name().parse::<FetchTask>().unwrap(), task);
            assert_eq!(task.gym_id().parse::<FetchTask>().unwrap(), task);
        }
        assert_eq!("pick-and-place".parse::<FetchTask>().unwrap(), FetchTask::PickAndPlace);
        assert!(matches!("fetch-stack".parse::<FetchTask>(), Err(EnvError::UnknownEnv { .. })));
    }

    #[test]
    fn reward_and_success_at_the_threshold() {
        let g = [0.0, 0.0, 0.0];
        assert_eq!(compute_reward(&[0.04, 0.0, 0.0], &g), 0.0);
        assert_eq!(compute_reward(&[0.06, 0.0, 0.0], &g), -1.0);
        assert!(is_success(&[0.0, 0.049, 0.0], &g));
        assert!(!is_success(&[0.0, 0.0, 0.051], &g));
    }
}
