//! [`EpisodeStore`]: the training data as contiguous arrays with episode offsets.

use std::ops::Range;
use std::path::Path;

use ndarray::Array2;
use serde::{Deserialize, Serialize};

use crate::d4rl::D4rlDataset;
use crate::error::{DataError, Result};
use crate::fetch::{FETCH_ACTION_DIM, FETCH_GOAL_DIM, FetchDataset};
use crate::segment::{Segmentation, StaleObservations, fix_stale_observations};

/// psi, the state-to-goal map: the goal a state achieves is a fixed subset of its observation.
///
/// Maze2D: xy = dims `[0, 1]`; Fetch object tasks: the object position, dims `[3, 4, 5]`; Fetch
/// Reach: the gripper position, dims `[0, 1, 2]`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct GoalMap {
    /// Observation dimensions that make up the goal, in order.
    pub dims: Vec<usize>,
}

impl GoalMap {
    /// Maze2D: the particle's xy.
    pub fn maze2d() -> Self {
        GoalMap { dims: vec![0, 1] }
    }

    /// Fetch Push, Slide, PickAndPlace: the object position (observation dims 3..6).
    pub fn fetch_object() -> Self {
        GoalMap { dims: vec![3, 4, 5] }
    }

    /// Fetch Reach: the gripper position (observation dims 0..3).
    pub fn fetch_gripper() -> Self {
        GoalMap { dims: vec![0, 1, 2] }
    }

    /// A Fetch task's: the object position for the object tasks, else the gripper's.
    pub fn fetch(has_object: bool) -> Self {
        if has_object { GoalMap::fetch_object() } else { GoalMap::fetch_gripper() }
    }

    /// Goal size.
    pub fn goal_dim(&self) -> usize {
        self.dims.len()
    }

    /// Writes psi(`obs`) into `out`.
    pub fn apply(&self, obs: &[f32], out: &mut [f32]) {
        for (o, &d) in out.iter_mut().zip(&self.dims) {
            *o = obs[d];
        }
    }
}

/// Observations and actions of every step, row-major and contiguous, with the episodes as
/// row ranges. 4M Maze2D steps take 96 MB; building a store moves the arrays, it does not copy.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeStore {
    obs_dim: usize,
    act_dim: usize,
    observations: Vec<f32>,
    actions: Vec<f32>,
    episodes: Vec<Range<usize>>,
    goal_map: GoalMap,
    /// Per episode, the goal the data's controller was commanded toward (Fetch's `g`), where
    /// the data record one: `[n_episodes, goal_dim]`.
    desired_goals: Option<Vec<f32>>,
}

impl EpisodeStore {
    /// A store over `observations` `[N, obs_dim]` and `actions` `[N, act_dim]` (row-major) with
    /// `episodes` as increasing, disjoint, non-empty row ranges (rows outside every episode are
    /// never sampled). `source` names the data in errors.
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        observations: Vec<f32>,
        actions: Vec<f32>,
        episodes: Vec<Range<usize>>,
        goal_map: GoalMap,
        source: &Path,
    ) -> Result<Self> {
        let n = observations.len() / obs_dim.max(1);
        let shape_err = |key: &str, expected: String, found: usize| DataError::Shape {
            path: source.into(),
            key: key.into(),
            expected,
            found: vec![found],
        };
        if obs_dim == 0 || observations.len() != n * obs_dim {
            return Err(shape_err(
                "observations",
                format!("a multiple of obs_dim {obs_dim}"),
                observations.len(),
            ));
        }
        if actions.len() != n * act_dim {
            return Err(shape_err("actions", format!("{n} x {act_dim} values"), actions.len()));
        }
        if let Some(&d) = goal_map.dims.iter().find(|&&d| d >= obs_dim) {
            return Err(shape_err(
                "observations",
                format!("more than {d} columns for the goal map"),
                obs_dim,
            ));
        }
        let mut prev_end = 0;
        for e in &episodes {
            if e.start < prev_end || e.start >= e.end || e.end > n {
                return Err(DataError::Shape {
                    path: source.into(),
                    key: "episodes".into(),
                    expected: format!("increasing, disjoint, non-empty ranges within 0..{n}"),
                    found: vec![e.start, e.end],
                });
            }
            prev_end = e.end;
        }
        if episodes.is_empty() {
            return Err(DataError::Empty { path: source.into() });
        }
        Ok(EpisodeStore {
            obs_dim,
            act_dim,
            observations,
            actions,
            episodes,
            goal_map,
            desired_goals: None,
        })
    }

    /// A store from a D4RL file's arrays: stale rows handled by `stale`, episodes cut by
    /// `segmentation`, goals by psi = xy (Maze2D).
    pub fn from_d4rl(
        mut data: D4rlDataset,
        segmentation: &Segmentation,
        stale: StaleObservations,
        source: &Path,
    ) -> Result<Self> {
        fix_stale_observations(&mut data, stale, source)?;
        let episodes = segmentation.episodes(&data);
        let (obs_dim, act_dim) = (data.observations.ncols(), data.actions.ncols());
        EpisodeStore::new(
            obs_dim,
            act_dim,
            into_row_major(data.observations),
            into_row_major(data.actions),
            episodes,
            GoalMap::maze2d(),
            source,
        )
    }

    /// A store from Fetch episodes: each episode's first `T - 1` observations paired with its
    /// `T - 1` actions (the final observation has no action and is left out), keeping the first
    /// `keep_obs_dims` observation dims when given (the SSD authors keep 11 for object tasks).
    pub fn from_fetch(
        data: &FetchDataset,
        keep_obs_dims: Option<usize>,
        goal_map: GoalMap,
        source: &Path,
    ) -> Result<Self> {
        let (t, d) = (data.obs_per_episode, data.obs_dim);
        let keep = keep_obs_dims.unwrap_or(d);
        if keep == 0 || keep > d {
            return Err(DataError::Shape {
                path: source.into(),
                key: "o".into(),
                expected: format!("at least {keep} observation dims"),
                found: vec![data.n_episodes, t, d],
            });
        }
        let steps = t - 1;
        let mut observations = Vec::with_capacity(data.n_episodes * steps * keep);
        for ep in 0..data.n_episodes {
            for s in 0..steps {
                let row = (ep * t + s) * d;
                observations.extend_from_slice(&data.o[row..row + keep]);
            }
        }
        let episodes = (0..data.n_episodes).map(|e| e * steps..(e + 1) * steps).collect();
        // Each episode's commanded goal: `g` of its first step (GoFAR holds it for the episode).
        let desired: Vec<f32> = (0..data.n_episodes)
            .flat_map(|e| data.g[e * steps * FETCH_GOAL_DIM..][..FETCH_GOAL_DIM].to_vec())
            .collect();
        let store = EpisodeStore::new(
            keep,
            FETCH_ACTION_DIM,
            observations,
            data.u.clone(),
            episodes,
            goal_map,
            source,
        )?;
        Ok(EpisodeStore { desired_goals: Some(desired), ..store })
    }

    /// Observation size.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action size.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The state-to-goal map.
    pub fn goal_map(&self) -> &GoalMap {
        &self.goal_map
    }

    /// The goal episode `e`'s controller was commanded toward, where the data record one
    /// (Fetch's `g`; Maze2D's files do not, per episode).
    pub fn desired_goal(&self, e: usize) -> Option<&[f32]> {
        let d = self.goal_map.goal_dim();
        self.desired_goals.as_ref().map(|g| &g[e * d..(e + 1) * d])
    }

    /// Episodes as row ranges.
    pub fn episodes(&self) -> &[Range<usize>] {
        &self.episodes
    }

    /// Rows in the underlying arrays (including rows outside every episode, if any).
    pub fn n_rows(&self) -> usize {
        self.observations.len() / self.obs_dim
    }

    /// Observation of `row`.
    pub fn observation(&self, row: usize) -> &[f32] {
        &self.observations[row * self.obs_dim..(row + 1) * self.obs_dim]
    }

    /// Action of `row`.
    pub fn action(&self, row: usize) -> &[f32] {
        &self.actions[row * self.act_dim..(row + 1) * self.act_dim]
    }

    /// All observations, row-major `[n_rows, obs_dim]` (e.g. to fit a normaliser).
    pub fn observations(&self) -> &[f32] {
        &self.observations
    }

    /// All actions, row-major `[n_rows, act_dim]`.
    pub fn actions(&self) -> &[f32] {
        &self.actions
    }

    /// Episode lengths: `(min, mean, max)`.
    pub fn length_stats(&self) -> (usize, f64, usize) {
        let lens = self.episodes.iter().map(|e| e.len());
        let (min, max) = lens.clone().fold((usize::MAX, 0), |(a, b), l| (a.min(l), b.max(l)));
        let total: usize = lens.sum();
        (min, total as f64 / self.episodes.len() as f64, max)
    }
}

/// The row-major elements of `array`, moved out (no copy) when it is in standard layout.
fn into_row_major(array: Array2<f32>) -> Vec<f32> {
    if !array.is_standard_layout() {
        return array.iter().copied().collect();
    }
    let len = array.len();
    let (v, offset) = array.into_raw_vec_and_offset();
    match offset.unwrap_or(0) {
        0 if v.len() == len => v,
        off => v[off..off + len].to_vec(),
    }
}
