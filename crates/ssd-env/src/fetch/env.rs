//! The Fetch environment (gymnasium-robotics 1.4.2 `MujocoFetchEnv`) on MuJoCo.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use mujoco_rs::prelude::*;
use rand::RngExt;

use super::task::{
    ACTION_DIM, ACTION_SCALE, FetchTask, GOAL_DIM, GRIPPER_ROTATION, GRIPPER_TARGET_OFFSET,
    MAX_EPISODE_STEPS, MAX_TARGET_HEIGHT, MIN_OBJECT_DISTANCE, N_SUBSTEPS, SETUP_BLOCKS,
    TARGET_IN_AIR_PROBABILITY, compute_reward, is_success,
};
use crate::error::EnvError;
use crate::goal_env::{EnvSpec, GoalEnv, Transition, check_input};
use crate::seed::{EnvRng, rng_for};

/// The environment variable that names the folder with the Fetch models (`reach.xml`,
/// `push.xml`, `slide.xml`, `pick_and_place.xml`, `shared.xml`, `robot.xml`, with the meshes in
/// `../stls/fetch` and the texture in `../textures`). `cargo xtask setup` installs them and
/// `.cargo/config.toml` sets the variable.
pub const FETCH_ASSETS_ENV: &str = "SSD_FETCH_ASSETS";

/// The value of [`FETCH_ASSETS_ENV`] when this crate was compiled (cargo's `[env]` sets it for
/// builds in this workspace): the fallback for binaries started outside cargo and xtask.
const FETCH_ASSETS_AT_BUILD: Option<&str> = option_env!("SSD_FETCH_ASSETS");

/// The random stream of an environment's own draws (object positions and goals).
const ENV_STREAM: u64 = 1;

/// The folder with the Fetch models: `$SSD_FETCH_ASSETS` at run time, else its value when this
/// crate was built. Fails with [`EnvError::FetchAssets`] (which says to run `cargo xtask setup`)
/// when neither is set or the folder lacks the models.
pub fn fetch_assets_dir() -> Result<PathBuf, EnvError> {
    let dir = match std::env::var_os(FETCH_ASSETS_ENV) {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => match FETCH_ASSETS_AT_BUILD {
            Some(dir) if !dir.is_empty() => PathBuf::from(dir),
            _ => {
                return Err(EnvError::FetchAssets {
                    reason: format!("{FETCH_ASSETS_ENV} is not set"),
                });
            }
        },
    };
    check_assets_dir(&dir)?;
    Ok(dir)
}

/// Checks that `dir` holds all four task models and the two files they include.
fn check_assets_dir(dir: &Path) -> Result<(), EnvError> {
    let files = FetchTask::ALL.map(FetchTask::xml_file);
    for file in files.iter().chain(&["shared.xml", "robot.xml"]) {
        if !dir.join(file).is_file() {
            return Err(EnvError::FetchAssets {
                reason: format!("{} has no {file}", dir.display()),
            });
        }
    }
    Ok(())
}

/// `mat2euler` of gymnasium-robotics' `rotations`: Euler angles `[x, y, z]` of a row-major
/// rotation matrix (MuJoCo's `xmat`), with the same branch for near-singular matrices.
pub fn mat2euler(mat: &[f64; 9]) -> [f64; 3] {
    let m = |i: usize, j: usize| mat[3 * i + j];
    let eps4 = f64::EPSILON * 4.0;
    let cy = (m(2, 2) * m(2, 2) + m(1, 2) * m(1, 2)).sqrt();
    let y = -(-m(0, 2)).atan2(cy);
    if cy > eps4 {
        [-m(1, 2).atan2(m(2, 2)), y, -m(0, 1).atan2(m(0, 0))]
    } else {
        [0.0, y, -(-m(1, 0)).atan2(m(1, 1))]
    }
}

/// `mj_resetData`, then `time`, `qpos` and `qvel` (no forward).
fn restore(data: &mut MjData<Arc<MjModel>>, time: f64, qpos: &[f64], qvel: &[f64]) {
    data.reset();
    data.set_time(time);
    data.qpos_mut().copy_from_slice(qpos);
    data.qvel_mut().copy_from_slice(qvel);
}

/// Indices into the model that the environment uses.
#[derive(Debug, Clone)]
struct Ids {
    /// Site `robot0:grip` (between the fingers).
    grip_site: usize,
    /// Body `robot0:gripper_link` (welded to the mocap body).
    gripper_body: usize,
    /// Mocap index of body `robot0:mocap`.
    mocap: usize,
    /// qpos address of `object0:joint` and site `object0`, for tasks with an object.
    object: Option<(usize, usize)>,
    /// qpos addresses of the right and left finger joints.
    finger_qpos: [usize; 2],
    /// qvel addresses of the right and left finger joints.
    finger_dof: [usize; 2],
    /// Per gripper actuator (at most two, in model order): the qpos address of its joint when it
    /// has a bias (a position actuator: ctrl = qpos + action), `None` for a motor (ctrl = action).
    actuators: Vec<Option<usize>>,
}

impl Ids {
    fn find(model: &MjModel, task: FetchTask) -> Result<Ids, EnvError> {
        let missing = |kind: &str, name: &str| EnvError::Model {
            env: task.name().to_string(),
            message: format!("the model has no {kind} {name:?}"),
        };
        let id = |kind: MjtObjBase, what: &str, name: &str| {
            model.name_to_id(kind, name).ok_or_else(|| missing(what, name))
        };
        let joint = |name: &str| id(MjtObjBase::mjOBJ_JOINT, "joint", name);
        let qpos_adr = |j: usize| model.jnt_qposadr()[j] as usize;
        let dof_adr = |j: usize| model.jnt_dofadr()[j] as usize;

        let mocap_body = id(MjtObjBase::mjOBJ_BODY, "body", "robot0:mocap")?;
        let mocap = usize::try_from(model.body_mocapid()[mocap_body])
            .map_err(|_| missing("mocap body", "robot0:mocap"))?;
        let right = joint("robot0:r_gripper_finger_joint")?;
        let left = joint("robot0:l_gripper_finger_joint")?;
        let object = if task.has_object() {
            Some((
                qpos_adr(joint("object0:joint")?),
                id(MjtObjBase::mjOBJ_SITE, "site", "object0")?,
            ))
        } else {
            None
        };
        let nu = model.ffi().nu as usize;
        let actuators = (0..nu.min(2))
            .map(|i| {
                if model.actuator_biastype()[i] == MjtBias::mjBIAS_NONE {
                    None
                } else {
                    Some(qpos_adr(model.actuator_trnid()[i][0] as usize))
                }
            })
            .collect();
        Ok(Ids {
            grip_site: id(MjtObjBase::mjOBJ_SITE, "site", "robot0:grip")?,
            gripper_body: id(MjtObjBase::mjOBJ_BODY, "body", "robot0:gripper_link")?,
            mocap,
            object,
            finger_qpos: [qpos_adr(right), qpos_adr(left)],
            finger_dof: [dof_adr(right), dof_adr(left)],
            actuators,
        })
    }
}

/// A Fetch robotics task of gymnasium-robotics 1.4.2 (`FetchReach-v4`, `FetchPush-v4`,
/// `FetchSlide-v4`, `FetchPickAndPlace-v4`) on MuJoCo 3.17.0, with the package's own models.
///
/// A 7-DoF arm whose gripper is welded to a mocap body: an action `[dx, dy, dz, g]` in
/// `[-1, 1]^4` moves the mocap target by `0.05 * [dx, dy, dz]` from the gripper's current pose
/// (orientation fixed) and, in PickAndPlace, drives the fingers to `qpos + g`; in the other
/// tasks the fingers are held closed. One step is 20 MuJoCo steps of 0.002 s; episodes last 50
/// steps and never terminate. The goal is a position: the object's ([`FetchEnv::object_pos`]),
/// or the grip site's ([`FetchEnv::gripper_pos`]) for Reach, within 0.05 of the target for a
/// success; the sparse reward is `-1` outside and `0` inside.
///
/// The observation (25 numbers; Reach 10) is gymnasium-robotics':
///
/// | range | content |
/// |---|---|
/// | 0..3 | grip site position |
/// | 3..6 | object position |
/// | 6..9 | object position relative to the grip site |
/// | 9..11 | finger joint positions (right, left) |
/// | 11..14 | object orientation (`mat2euler` of the site frame) |
/// | 14..17 | object linear velocity relative to the grip site, times dt (0.04 s) |
/// | 17..20 | object angular velocity, times dt |
/// | 20..23 | grip site linear velocity, times dt |
/// | 23..25 | finger joint velocities, times dt |
///
/// Reach drops the object parts: grip position, finger positions, grip velocity, finger
/// velocities. Velocities are site Jacobians (`mj_jacSite`) times `qvel`.
///
/// Building an environment loads the model from the assets folder ([`fetch_assets_dir`]) and
/// runs the package's set-up (the arm settles for 200 MuJoCo steps); [`GoalEnv::reset`] then
/// restores that state, places the object and draws the goal with the crate's generator, so the
/// same seed and actions give the same episode bit for bit.
///
/// ```
/// use ssd_env::{FetchEnv, FetchTask, GoalEnv};
///
/// let mut env = FetchEnv::new(FetchTask::Push)?;
/// let obs = env.reset(0);
/// assert_eq!(obs.len(), 25);
/// assert_eq!(env.achieved_goal(), env.object_pos().unwrap().to_vec());
/// let before = env.gripper_pos();
/// for _ in 0..5 {
///     env.step(&[0.0, 0.0, 1.0, 0.0])?; // up
/// }
/// assert!(env.gripper_pos()[2] > before[2] + 0.05);
/// assert_eq!(env.finger_qpos(), [0.0, 0.0]); // Push blocks the gripper
/// # Ok::<(), ssd_env::EnvError>(())
/// ```
pub struct FetchEnv {
    task: FetchTask,
    spec: EnvSpec,
    data: MjData<Arc<MjModel>>,
    ids: Ids,
    /// `n_substeps * timestep`, the time of one environment step.
    dt: f64,
    initial_time: f64,
    initial_qpos: Vec<f64>,
    initial_qvel: Vec<f64>,
    initial_gripper_xpos: [f64; 3],
    height_offset: Option<f64>,
    goal: [f64; 3],
    rng: EnvRng,
}

impl FetchEnv {
    /// Loads `task`'s model from [`fetch_assets_dir`] and runs the set-up; see
    /// [`FetchEnv::with_assets`].
    pub fn new(task: FetchTask) -> Result<Self, EnvError> {
        Self::with_assets(task, &fetch_assets_dir()?)
    }

    /// Loads `task`'s model from the folder `assets` (which holds `push.xml` etc., see
    /// [`FETCH_ASSETS_ENV`]) and runs gymnasium-robotics' set-up: set the task's initial qpos,
    /// reset the mocap weld, move the mocap target above the table (grip site +
    /// [`GRIPPER_TARGET_OFFSET`] + the task's extra height, orientation [`GRIPPER_ROTATION`]),
    /// run 10 x 20 MuJoCo steps, and record the initial gripper position, the object's height
    /// and the state that [`GoalEnv::reset`] restores. The environment is left in that state
    /// with goal `[0, 0, 0]` until the first reset.
    ///
    /// (Longer than a screen on purpose: it is gymnasium-robotics' `_env_setup` in its order,
    /// one step after another, so that it can be read against theirs line by line.)
    pub fn with_assets(task: FetchTask, assets: &Path) -> Result<Self, EnvError> {
        check_assets_dir(assets)?;
        let path = assets.join(task.xml_file());
        let model_error =
            |message: String| EnvError::Model { env: task.name().to_string(), message };
        let mut model = MjModel::from_xml(&path)
            .map_err(|e| model_error(format!("{}: {e}", path.display())))?;
        let ids = Ids::find(&model, task)?;

        // `reset_mocap_welds`: the welds hold the body exactly at the mocap pose. Done on the
        // model before the data exist; nothing reads `eq_data` before the first forward.
        if model.ffi().nmocap > 0 {
            let welds: Vec<usize> = (0..model.ffi().neq as usize)
                .filter(|&i| model.eq_type()[i] == MjtEq::mjEQ_WELD)
                .collect();
            // SAFETY: rewriting the numeric data of weld constraints (anchor and relative pose)
            // changes no size or address table.
            let eq_data = unsafe { model.eq_data_mut() };
            for i in welds {
                eq_data[i][..7].copy_from_slice(&[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
            }
        }
        let model = Arc::new(model);
        let dt = N_SUBSTEPS as f64 * model.opt().timestep;
        let mut data = MjData::new(model);

        for (name, values) in task.initial_qpos() {
            let joint =
                data.model().name_to_id(MjtObjBase::mjOBJ_JOINT, name).ok_or_else(|| {
                    model_error(format!("the model has no joint {name:?} of the initial qpos"))
                })?;
            let adr = data.model().jnt_qposadr()[joint] as usize;
            data.qpos_mut()[adr..adr + values.len()].copy_from_slice(values);
        }
        // `reset_mocap_welds` ends with a forward, and `_env_setup` runs another.
        data.forward();
        data.forward();

        let grip = data.site_xpos()[ids.grip_site];
        let extra = [0.0, 0.0, task.gripper_extra_height()];
        let mut target = [0.0; 3];
        for k in 0..3 {
            target[k] = (GRIPPER_TARGET_OFFSET[k] + extra[k]) + grip[k];
        }
        data.mocap_pos_mut()[ids.mocap] = target;
        data.mocap_quat_mut()[ids.mocap] = GRIPPER_ROTATION;
        for _ in 0..SETUP_BLOCKS * N_SUBSTEPS {
            data.step();
        }

        let initial_gripper_xpos = data.site_xpos()[ids.grip_site];
        let height_offset = ids.object.map(|(_, site)| data.site_xpos()[site][2]);
        tracing::debug!(
            task = task.name(),
            model = %path.display(),
            ?initial_gripper_xpos,
            ?height_offset,
            "Fetch set-up done"
        );
        let spec = EnvSpec {
            name: task.name().to_string(),
            obs_dim: task.obs_dim(),
            action_dim: ACTION_DIM,
            action_bound: crate::ACTION_BOUND,
            goal_dim: GOAL_DIM,
            nq: data.model().ffi().nq as usize,
            nv: data.model().ffi().nv as usize,
            max_episode_steps: MAX_EPISODE_STEPS,
        };
        Ok(FetchEnv {
            task,
            spec,
            ids,
            dt,
            initial_time: data.time(),
            initial_qpos: data.qpos().to_vec(),
            initial_qvel: data.qvel().to_vec(),
            data,
            initial_gripper_xpos,
            height_offset,
            goal: [0.0; 3],
            rng: rng_for(0, ENV_STREAM),
        })
    }

    /// The task.
    pub fn task(&self) -> FetchTask {
        self.task
    }

    /// The time of one environment step: 20 x 0.002 s.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The grip site's position after set-up (`initial_gripper_xpos`): the centre of the object
    /// placement and goal distributions.
    pub fn initial_gripper_xpos(&self) -> [f64; 3] {
        self.initial_gripper_xpos
    }

    /// The object's height after set-up (`height_offset`): the z of targets on the table.
    /// `None` for Reach.
    pub fn height_offset(&self) -> Option<f64> {
        self.height_offset
    }

    /// The simulator's qpos after set-up, which [`GoalEnv::reset`] restores before placing the
    /// object.
    pub fn initial_qpos(&self) -> &[f64] {
        &self.initial_qpos
    }

    /// The simulator's qvel after set-up, which [`GoalEnv::reset`] restores.
    pub fn initial_qvel(&self) -> &[f64] {
        &self.initial_qvel
    }

    /// The grip site's position (observation 0..3; the achieved goal of Reach).
    pub fn gripper_pos(&self) -> [f64; 3] {
        self.data.site_xpos()[self.ids.grip_site]
    }

    /// The object site's position (observation 3..6; the achieved goal), `None` for Reach.
    pub fn object_pos(&self) -> Option<[f64; 3]> {
        self.ids.object.map(|(_, site)| self.data.site_xpos()[site])
    }

    /// The finger joint positions, right then left (the observation's gripper state).
    pub fn finger_qpos(&self) -> [f64; 2] {
        let q = self.data.qpos();
        self.ids.finger_qpos.map(|adr| q[adr])
    }

    /// The current goal.
    pub fn target(&self) -> [f64; 3] {
        self.goal
    }

    /// The simulation time.
    pub fn time(&self) -> f64 {
        self.data.time()
    }

    /// Draws a goal as gymnasium-robotics' `_sample_goal` does, from the environment's generator
    /// (seeded by [`GoalEnv::reset`]), without setting it. Reach:
    /// `initial_gripper_xpos + U(-r, r)^3`. With an object: the same plus the task's target
    /// offset, then z set to the object's initial height, and for in-air tasks, with probability
    /// 1/2, raised by `U(0, 0.45)`.
    pub fn sample_goal(&mut self) -> [f64; 3] {
        let range = self.task.target_range();
        let mut goal = self.initial_gripper_xpos;
        let offset: [f64; 3] = [
            self.rng.random_range(-range..range),
            self.rng.random_range(-range..range),
            self.rng.random_range(-range..range),
        ];
        for k in 0..3 {
            goal[k] += offset[k];
        }
        if let Some(height) = self.height_offset {
            let target_offset = self.task.target_offset();
            for k in 0..3 {
                goal[k] += target_offset[k];
            }
            goal[2] = height;
            if self.task.target_in_the_air() && self.rng.random::<f64>() < TARGET_IN_AIR_PROBABILITY
            {
                goal[2] += self.rng.random_range(0.0..MAX_TARGET_HEIGHT);
            }
        }
        goal
    }

    /// Sets the goal.
    pub fn set_target(&mut self, goal: [f64; 3]) {
        self.goal = goal;
    }

    /// Starts an episode from a given object position and goal instead of drawn ones: what
    /// [`GoalEnv::reset`] does (`mj_resetData`, restore the set-up state, place the object's xy,
    /// forward) with `object_xy` for the draw of the object position and `goal` for the draw of
    /// the goal. Returns the first observation. The environment's generator is left as it is.
    ///
    /// This is how a recorded episode is replayed: the first observation of a Fetch episode
    /// holds the object's position (dims 3..5 are its xy, since the object site sits at the
    /// body's origin) and the goal is recorded beside it, so `reset_to` with those values and
    /// the recorded actions reproduces the episode. `object_xy` must be `Some` for the tasks
    /// with an object and `None` for Reach ([`EnvError::ResetMismatch`] otherwise); non-finite
    /// values are [`EnvError::NonFinite`].
    ///
    /// ```
    /// use ssd_env::{FetchEnv, FetchTask, GoalEnv};
    ///
    /// let mut env = FetchEnv::new(FetchTask::Push)?;
    /// let first = env.reset(3);
    /// let (object, goal) = (env.object_pos().unwrap(), env.target());
    /// env.step(&[0.5, 0.0, 0.0, 0.0])?;
    /// // Back to the same start, without the seed.
    /// let again = env.reset_to(Some([object[0], object[1]]), goal)?;
    /// assert_eq!(again, first);
    /// # Ok::<(), ssd_env::EnvError>(())
    /// ```
    pub fn reset_to(
        &mut self,
        object_xy: Option<[f64; 2]>,
        goal: [f64; 3],
    ) -> Result<Vec<f64>, EnvError> {
        check_input("goal", &goal, GOAL_DIM)?;
        let placement = match (self.ids.object, object_xy) {
            (Some((adr, _)), Some(xy)) => {
                check_input("object position", &xy, 2)?;
                Some((adr, xy))
            }
            (None, None) => None,
            (object, given) => {
                return Err(EnvError::ResetMismatch {
                    env: self.task.name().to_string(),
                    has_object: object.is_some(),
                    object_given: given.is_some(),
                });
            }
        };
        restore(&mut self.data, self.initial_time, &self.initial_qpos, &self.initial_qvel);
        if let Some((adr, xy)) = placement {
            self.data.qpos_mut()[adr..adr + 2].copy_from_slice(&xy);
        }
        self.data.forward();
        self.goal = goal;
        Ok(self.observation())
    }

    /// The physics of one environment step alone: `action`'s mocap target and controls (clipped
    /// to ±1), then [`N_SUBSTEPS`] bare `mj_step`s; no finger reset and forward for the blocked
    /// grippers, no observation, no reward. The bound that benchmarks compare [`GoalEnv::step`]
    /// with, on the same actions.
    pub fn physics_step(&mut self, action: [f64; 4]) {
        self.set_action(action.map(|a| a.clamp(-1.0, 1.0)));
        for _ in 0..N_SUBSTEPS {
            self.data.step();
        }
    }

    /// `_set_action`: the mocap target and, with actuators, the finger controls.
    fn set_action(&mut self, action: [f64; 4]) {
        let pos = [action[0] * ACTION_SCALE, action[1] * ACTION_SCALE, action[2] * ACTION_SCALE];
        let grip = if self.task.block_gripper() { 0.0 } else { action[3] };
        // `ctrl_set_action`.
        for (i, joint) in self.ids.actuators.iter().enumerate() {
            let value = match joint {
                Some(adr) => self.data.qpos()[*adr] + grip,
                None => grip,
            };
            self.data.ctrl_mut()[i] = value;
        }
        // `mocap_set_action`: the mocap goes to the gripper's current pose plus the deltas (the
        // orientation delta is added to the quaternion; MuJoCo normalises it).
        let xpos = self.data.xpos()[self.ids.gripper_body];
        let xquat = self.data.xquat()[self.ids.gripper_body];
        let mut mocap_pos = [0.0; 3];
        for k in 0..3 {
            mocap_pos[k] = xpos[k] + pos[k];
        }
        let mut mocap_quat = [0.0; 4];
        for k in 0..4 {
            mocap_quat[k] = xquat[k] + GRIPPER_ROTATION[k];
        }
        self.data.mocap_pos_mut()[self.ids.mocap] = mocap_pos;
        self.data.mocap_quat_mut()[self.ids.mocap] = mocap_quat;
    }

    /// `J qvel dt` for the translational and rotational Jacobians of `site`.
    fn site_velocity(&self, site: usize, rotational: bool) -> ([f64; 3], [f64; 3]) {
        let nv = self.spec.nv;
        let (jacp, jacr) = self.data.jac_site(true, rotational, site);
        let qvel = self.data.qvel();
        let product = |jac: &[f64]| {
            let mut v = [0.0; 3];
            for (k, row) in jac.chunks_exact(nv).enumerate() {
                v[k] = row.iter().zip(qvel).map(|(j, q)| j * q).sum::<f64>() * self.dt;
            }
            v
        };
        (product(&jacp), if rotational { product(&jacr) } else { [0.0; 3] })
    }
}

impl GoalEnv for FetchEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// gymnasium-robotics' reset: `mj_resetData`, restore the set-up state, place the object at
    /// the initial gripper xy plus `U(-obj_range, obj_range)^2` (drawn again while within 0.1
    /// of the gripper), forward, and draw the goal ([`FetchEnv::sample_goal`]).
    fn reset(&mut self, seed: u64) -> Vec<f64> {
        self.rng = rng_for(seed, ENV_STREAM);
        restore(&mut self.data, self.initial_time, &self.initial_qpos, &self.initial_qvel);
        if let Some((adr, _)) = self.ids.object {
            let range = self.task.obj_range();
            let base = self.initial_gripper_xpos;
            let xy = loop {
                let xy = [
                    base[0] + self.rng.random_range(-range..range),
                    base[1] + self.rng.random_range(-range..range),
                ];
                let (dx, dy) = (xy[0] - base[0], xy[1] - base[1]);
                if (dx * dx + dy * dy).sqrt() >= MIN_OBJECT_DISTANCE {
                    break xy;
                }
            };
            self.data.qpos_mut()[adr..adr + 2].copy_from_slice(&xy);
        }
        self.data.forward();
        self.goal = self.sample_goal();
        self.observation()
    }

    /// Clips the action to `[-1, 1]`, sets the mocap target and finger controls, runs 20 MuJoCo
    /// steps, and, where the gripper is blocked, zeroes the finger positions and runs forward.
    fn step(&mut self, action: &[f64]) -> Result<Transition, EnvError> {
        check_input("action", action, ACTION_DIM)?;
        let a = [0, 1, 2, 3].map(|k| action[k].clamp(-1.0, 1.0));
        self.set_action(a);
        for _ in 0..N_SUBSTEPS {
            self.data.step();
        }
        // `_step_callback`.
        if self.task.block_gripper() {
            for adr in self.ids.finger_qpos {
                self.data.qpos_mut()[adr] = 0.0;
            }
            self.data.forward();
        }
        let achieved = self.achieved_goal();
        Ok(Transition {
            observation: self.observation(),
            reward: compute_reward(&achieved, &self.goal),
            success: is_success(&achieved, &self.goal),
        })
    }

    fn observation(&self) -> Vec<f64> {
        let grip_pos = self.gripper_pos();
        let (grip_velp, _) = self.site_velocity(self.ids.grip_site, false);
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        let gripper_state = self.ids.finger_qpos.map(|adr| qpos[adr]);
        let gripper_vel = self.ids.finger_dof.map(|adr| qvel[adr] * self.dt);
        let mut obs = Vec::with_capacity(self.spec.obs_dim);
        obs.extend_from_slice(&grip_pos);
        match self.ids.object {
            Some((_, site)) => {
                let object_pos = self.data.site_xpos()[site];
                let object_rot = mat2euler(&self.data.site_xmat()[site]);
                let (mut object_velp, object_velr) = self.site_velocity(site, true);
                let mut object_rel_pos = [0.0; 3];
                for k in 0..3 {
                    object_rel_pos[k] = object_pos[k] - grip_pos[k];
                    object_velp[k] -= grip_velp[k];
                }
                obs.extend_from_slice(&object_pos);
                obs.extend_from_slice(&object_rel_pos);
                obs.extend_from_slice(&gripper_state);
                obs.extend_from_slice(&object_rot);
                obs.extend_from_slice(&object_velp);
                obs.extend_from_slice(&object_velr);
            }
            None => obs.extend_from_slice(&gripper_state),
        }
        obs.extend_from_slice(&grip_velp);
        obs.extend_from_slice(&gripper_vel);
        obs
    }

    fn goal(&self) -> Vec<f64> {
        self.goal.to_vec()
    }

    fn set_goal(&mut self, goal: &[f64]) -> Result<(), EnvError> {
        check_input("goal", goal, GOAL_DIM)?;
        self.goal = [goal[0], goal[1], goal[2]];
        Ok(())
    }

    /// The object's position, or the grip site's for Reach.
    fn achieved_goal(&self) -> Vec<f64> {
        self.object_pos().unwrap_or_else(|| self.gripper_pos()).to_vec()
    }

    fn is_success(&self) -> bool {
        is_success(&self.achieved_goal(), &self.goal)
    }

    fn qpos(&self) -> Vec<f64> {
        self.data.qpos().to_vec()
    }

    fn qvel(&self) -> Vec<f64> {
        self.data.qvel().to_vec()
    }

    /// Restores a state as [`GoalEnv::reset`] does (`mj_resetData`, the set-up time, then
    /// `qpos` and `qvel`, forward), so a state recorded right after a reset replays that reset
    /// exactly. Mid-episode states lose MuJoCo's solver warm start, the mocap target and the
    /// finger controls, which the next step sets again.
    fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) -> Result<(), EnvError> {
        check_input("qpos", qpos, self.spec.nq)?;
        check_input("qvel", qvel, self.spec.nv)?;
        restore(&mut self.data, self.initial_time, qpos, qvel);
        self.data.forward();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mat2euler_of_identity_and_a_yaw() {
        let identity = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        assert_eq!(mat2euler(&identity), [0.0, 0.0, 0.0]);
        // A rotation about z by a: xmat = [[c, -s, 0], [s, c, 0], [0, 0, 1]];
        // gymnasium-robotics' convention gives z = -atan2(-s, c) = a.
        let a = 0.3_f64;
        let (s, c) = a.sin_cos();
        let e = mat2euler(&[c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0]);
        assert!(e[0].abs() < 1e-15 && e[1].abs() < 1e-15 && (e[2] - a).abs() < 1e-15, "{e:?}");
    }

    /// Rotation matrices at and near gimbal lock (pitch +-pi/2, where gymnasium-robotics takes
    /// its other branch) and yaws of pi whose sign rests on a signed zero, with the angles
    /// gymnasium-robotics' `rotations.mat2euler` gives for them (its formulas evaluated in
    /// Python's float64; the matrices from its `euler2mat`).
    #[test]
    fn mat2euler_follows_gymnasium_robotics_near_gimbal_lock() {
        let pi = std::f64::consts::PI;
        #[rustfmt::skip]
        let cases: [([f64; 9], [f64; 3]); 8] = [
            // euler2mat([0.3, pi/2, 0.2]): the lock branch, x folded into z.
            ([6.001176987522884e-17, -1.216498800234592e-17, 1.0, 0.479425538604203,
              0.8775825618903728, -1.809539375855869e-17, -0.8775825618903728,
              0.479425538604203, 5.849748867581718e-17], [0.0, pi / 2.0, 0.5]),
            // euler2mat([0.3, pi/2 - 1e-9, 0.2]): just outside the lock.
            ([9.800667189440837e-10, -1.9866935939802336e-10, 1.0, 0.479425538604203,
              0.8775825618903728, -2.9552024920818483e-10, -0.8775825618903728,
              0.479425538604203, 9.553366266679902e-10], [0.3, 1.5707963257948965, 0.2]),
            // euler2mat([0.3, -pi/2, -0.7]).
            ([4.683307682554046e-17, 3.944695643148745e-17, -1.0, -0.8414709848078965,
              0.5403023058681398, -1.809539375855869e-17, 0.5403023058681398,
              0.8414709848078965, 5.849748867581718e-17], [0.0, -pi / 2.0, -1.0]),
            // euler2mat([pi, 0, 0]) and euler2mat([0, 0, pi]).
            ([1.0, -0.0, 0.0, 0.0, -1.0, -1.2246467991473532e-16, 0.0, 1.2246467991473532e-16,
              -1.0], [pi, 0.0, 0.0]),
            ([-1.0, -1.2246467991473532e-16, 0.0, 1.2246467991473532e-16, -1.0, -0.0, 0.0, 0.0,
              1.0], [0.0, 0.0, pi]),
            // euler2mat([1, 1.5707963, 2]).
            ([-1.1150611449467495e-08, -2.436453051682678e-08, 0.9999999999999997,
              0.1411200080598674, -0.9899924966004453, -2.2547128017229786e-08,
              0.9899924966004454, 0.14112000805986713, 1.4477344410389314e-08],
             [0.9999999999999999, pi / 2.0 - 2.679_489_66e-8, 2.0]),
            // A yaw of pi: the sign of a zero entry picks -pi or pi, as in numpy's arctan2.
            ([-1.0, 0.0, 0.0, -0.0, -1.0, 0.0, 0.0, 0.0, 1.0], [-0.0, 0.0, -pi]),
            ([-1.0, -0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0], [-0.0, 0.0, pi]),
        ];
        for (mat, want) in cases {
            let got = mat2euler(&mat);
            for k in 0..3 {
                assert!((got[k] - want[k]).abs() < 1e-12, "{mat:?}: {got:?} against {want:?}");
            }
        }
    }

    #[test]
    fn missing_assets_say_to_run_setup() {
        let err = FetchEnv::with_assets(FetchTask::Push, Path::new("/nonexistent")).err().unwrap();
        assert!(matches!(err, EnvError::FetchAssets { .. }));
        assert!(err.to_string().contains("cargo xtask setup"), "{err}");
    }
}
