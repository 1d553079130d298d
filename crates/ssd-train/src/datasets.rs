//! Datasets for training: generating them with `ssd-env`'s collectors, storing them with
//! `ssd-data`, and checking recorded data against our simulator by replay. Maze2D here; Fetch
//! ([`fetch_dataset`], [`fetch_attributes`], [`replay_fetch`]) in the `fetch` submodule.

use std::path::Path;

use ndarray::{Array1, Array2};
use ssd_data::{
    Attributes, D4rlDataset, DataError, EpisodeStore, FetchDataset, GoalMap, Normalizer,
    WindowSampler, fix_stale_observations,
};
use ssd_env::maze2d::GENERATOR_VERSION;
use ssd_env::{
    FetchTask, GoalEnv, Maze2dCollectConfig, Maze2dEnv, Maze2dStream, MazeLayout, MazeTask,
};

use crate::config::{EnvKind, ExperimentConfig};
use crate::error::TrainError;

mod fetch;
mod files;
mod generate;

pub use fetch::{
    EpisodeDeviation, FetchReplayReport, ObsGroup, SPREAD_PERTURBATION, fetch_attributes,
    fetch_dataset, guess_fetch_task, replay_fetch,
};
pub use files::{Verdict, VerifyOptions, inspect_file, verify_file};
pub use generate::{generate_fetch, generate_maze2d};

/// The MuJoCo version our simulator runs (fixed by `mujoco-rs` 7.0.0).
pub const MUJOCO_VERSION: &str = "3.17.0";

/// Turns a collected stream into D4RL's arrays (no copies: the columns move into the arrays).
pub fn maze2d_dataset(stream: Maze2dStream) -> D4rlDataset {
    let n = stream.len();
    let two = |v: Vec<f32>| Array2::from_shape_vec((n, 2), v).expect("collector writes [N, 2]");
    D4rlDataset {
        observations: Array2::from_shape_vec((n, 4), stream.observations)
            .expect("collector writes [N, 4]"),
        actions: two(stream.actions),
        rewards: Array1::from(stream.rewards),
        terminals: Array1::from(vec![false; n]),
        timeouts: Array1::from(stream.timeouts),
        infos: [
            ("goal".to_string(), two(stream.goals)),
            ("qpos".to_string(), two(stream.qpos)),
            ("qvel".to_string(), two(stream.qvel)),
        ]
        .into(),
    }
}

/// The provenance attributes recorded in a generated Maze2D file.
pub fn maze2d_attributes(config: &Maze2dCollectConfig) -> Attributes {
    let c = &config.controller;
    [
        ("generator", GENERATOR_VERSION.to_string()),
        ("generator_crate", format!("ssd-train {}", env!("CARGO_PKG_VERSION"))),
        ("mujoco_version", MUJOCO_VERSION.to_string()),
        ("env", config.layout.name().to_string()),
        ("procedure", "D4RL generate_maze2d_datasets.py".to_string()),
        ("seed", config.seed.to_string()),
        ("samples", config.n_samples.to_string()),
        ("action_noise", config.action_noise.to_string()),
        ("max_episode_steps", config.max_episode_steps.to_string()),
        (
            "controller",
            format!(
                "p_gain={} d_gain={} solve_thresh={} vel_thresh={} q_iterations={} discount={} \
             max_route={} waypoint_jitter={}",
                c.p_gain,
                c.d_gain,
                c.solve_thresh,
                c.vel_thresh,
                c.q_iterations,
                c.discount,
                c.max_route,
                c.waypoint_jitter
            ),
        ),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// Largest |replayed - recorded| over some steps, for positions and velocities.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StateDeviation {
    /// Over qpos entries.
    pub qpos: f64,
    /// Over qvel entries.
    pub qvel: f64,
}

impl StateDeviation {
    /// The larger of the two.
    pub fn max(&self) -> f64 {
        self.qpos.max(self.qvel)
    }

    fn update(&mut self, q: [f64; 2], v: [f64; 2], rq: [f64; 2], rv: [f64; 2]) {
        for k in 0..2 {
            self.qpos = self.qpos.max((q[k] - rq[k]).abs());
            self.qvel = self.qvel.max((v[k] - rv[k]).abs());
        }
    }
}

/// How well one segment replays.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentDeviation {
    /// First row of the segment.
    pub start: usize,
    /// Number of rows.
    pub len: usize,
    /// One-step replay: the simulator set to the recorded state of each row, stepped with its
    /// action, compared with the next row. This measures the dynamics alone.
    pub one_step: StateDeviation,
    /// Open-loop replay: the simulator set once to the segment's first recorded state, then
    /// driven by the recorded actions. Includes the growth of f32 rounding of the stored states
    /// along the segment (amplified by wall contacts).
    pub open_loop: StateDeviation,
}

/// Result of replaying a Maze2D file through our simulator.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayReport {
    /// One entry per timeout segment, in order.
    pub segments: Vec<SegmentDeviation>,
    /// Rows whose observation differs from `qpos ++ qvel` (D4RL's stale rows after a timeout).
    pub obs_state_mismatches: usize,
    /// Of those, rows right after a timeout (the documented quirk).
    pub stale_after_timeout: usize,
}

impl ReplayReport {
    /// The largest one-step deviation over all segments.
    pub fn max_one_step(&self) -> f64 {
        self.segments.iter().map(|s| s.one_step.max()).fold(0.0, f64::max)
    }

    /// The largest open-loop deviation over all segments.
    pub fn max_open_loop(&self) -> f64 {
        self.segments.iter().map(|s| s.open_loop.max()).fold(0.0, f64::max)
    }
}

/// Replays a Maze2D dataset segment by segment (split at timeouts), both one step at a time
/// and open loop (see [`SegmentDeviation`]). Recorded states are `infos/qpos`, `infos/qvel`. The
/// stream is continuous across timeouts, so the last step of a segment is compared with the first
/// row of the next. Segments are split over `threads` workers.
pub fn replay_maze2d(
    data: &D4rlDataset,
    layout: MazeLayout,
    path: &Path,
    threads: usize,
) -> Result<ReplayReport, TrainError> {
    let qpos = data.info("qpos", path)?;
    let qvel = data.info("qvel", path)?;
    for (key, arr) in [("infos/qpos", qpos), ("infos/qvel", qvel), ("actions", &data.actions)] {
        if arr.ncols() != 2 {
            return Err(DataError::Shape {
                path: path.into(),
                key: key.into(),
                expected: "[N, 2] for Maze2D".into(),
                found: arr.shape().to_vec(),
            }
            .into());
        }
    }
    let segments = data.timeout_segments();
    let n = data.len();
    let row = |a: &Array2<f32>, t: usize| [a[[t, 0]] as f64, a[[t, 1]] as f64];
    let replay = |segs: &[std::ops::Range<usize>]| -> Result<Vec<SegmentDeviation>, TrainError> {
        let mut open_loop = Maze2dEnv::new(layout, MazeTask::SingleGoal)?;
        let mut one_step = Maze2dEnv::new(layout, MazeTask::SingleGoal)?;
        let mut out = Vec::with_capacity(segs.len());
        for seg in segs {
            open_loop.set_state(&row(qpos, seg.start), &row(qvel, seg.start))?;
            let mut dev = SegmentDeviation {
                start: seg.start,
                len: seg.len(),
                one_step: StateDeviation::default(),
                open_loop: StateDeviation::default(),
            };
            for t in seg.clone().filter(|&t| t + 1 < n) {
                let (rq, rv) = (row(qpos, t + 1), row(qvel, t + 1));
                let action = row(&data.actions, t);
                open_loop.step_xy(action);
                dev.open_loop.update(open_loop.xy(), open_loop.velocity(), rq, rv);
                one_step.set_state(&row(qpos, t), &row(qvel, t))?;
                one_step.step_xy(action);
                dev.one_step.update(one_step.xy(), one_step.velocity(), rq, rv);
            }
            out.push(dev);
        }
        Ok(out)
    };
    let per = segments.len().div_ceil(threads.max(1)).max(1);
    let results: Vec<Result<Vec<SegmentDeviation>, TrainError>> = std::thread::scope(|s| {
        let handles: Vec<_> = segments.chunks(per).map(|chunk| s.spawn(|| replay(chunk))).collect();
        handles.into_iter().map(|h| h.join().expect("replay worker panicked")).collect()
    });
    let mut all = Vec::with_capacity(segments.len());
    for r in results {
        all.extend(r?);
    }

    let (mut mismatches, mut stale) = (0, 0);
    if data.observations.ncols() == 4 {
        for t in 0..n {
            let o = data.observations.row(t);
            let state = [qpos[[t, 0]], qpos[[t, 1]], qvel[[t, 0]], qvel[[t, 1]]];
            if o.iter().zip(state).any(|(&a, b)| a != b) {
                mismatches += 1;
                if t > 0 && data.timeouts[t - 1] {
                    stale += 1;
                }
            }
        }
    }
    Ok(ReplayReport { segments: all, obs_state_mismatches: mismatches, stale_after_timeout: stale })
}

/// Guesses the Maze2D layout of a file: from its `env` attribute when we wrote it, else from the
/// file name (`maze2d-umaze-v1.hdf5` and the like).
pub fn guess_layout(path: &Path, attributes: &Attributes) -> Option<MazeLayout> {
    if let Some(layout) = attributes.get("env").and_then(|e| e.parse().ok()) {
        return Some(layout);
    }
    let name = path.file_stem()?.to_string_lossy().to_lowercase();
    MazeLayout::ALL.into_iter().find(|l| name.contains(&l.name()["maze2d-".len()..]))
}

/// The training data of an experiment: episodes, normalisers and the window count.
#[derive(Debug)]
pub struct PreparedData {
    /// Episodes cut by the config's segmentation rule.
    pub store: EpisodeStore,
    /// Normaliser of observations, fitted on every row.
    pub obs_normalizer: Normalizer,
    /// Normaliser of actions, fitted on every row.
    pub act_normalizer: Normalizer,
    /// Stale rows rewritten from `infos/qpos ++ infos/qvel`.
    pub repaired: usize,
    /// Episode length `(min, mean, max)`.
    pub lengths: (usize, f64, usize),
    /// Distinct windows the sampler can draw.
    pub n_windows: u64,
}

impl PreparedData {
    /// The normalisers of the diffusion model's inputs; the goal's is the observation
    /// normaliser restricted to the goal dimensions.
    pub fn normalizers(&self) -> ssd_data::Normalizers {
        ssd_data::Normalizers::new(
            self.obs_normalizer.clone(),
            self.act_normalizer.clone(),
            self.store.goal_map(),
        )
    }
}

/// From a D4RL file's arrays to the training data of a Maze2D `config`: stale rows,
/// segmentation, normalisers, and a check that the sampler has windows to draw.
pub fn prepare_data(
    config: &ExperimentConfig,
    mut data: D4rlDataset,
    path: &Path,
) -> Result<PreparedData, TrainError> {
    let maze = config.maze2d_dataset(path)?;
    let spaces = Spaces::of(config.env_kind());
    spaces.check(path, data.observations.ncols(), data.actions.ncols(), data.actions.as_slice())?;
    let repaired = fix_stale_observations(&mut data, maze.stale_observations, path)?;
    let store = EpisodeStore::from_d4rl(
        data,
        &maze.segmentation,
        ssd_data::StaleObservations::Keep, // already handled above
        path,
    )?;
    finish_prepared(config, store, repaired, path, &format!("segmentation {:?}", maze.segmentation))
}

/// From a Fetch file's episodes to the training data of a Fetch `config`: each episode's 49
/// (observation, action) steps, the first `dataset.keep_obs_dims` observation dims, goals by
/// `GoalMap::fetch`, normalisers, and a check that the sampler has windows to draw.
pub fn prepare_fetch_data(
    config: &ExperimentConfig,
    data: &FetchDataset,
    task: FetchTask,
    path: &Path,
) -> Result<PreparedData, TrainError> {
    // The layout fixes the action length (FetchDataset::read checks `u` against it).
    let spaces = Spaces::of(EnvKind::Fetch(task));
    spaces.check(path, data.obs_dim, ssd_data::FETCH_ACTION_DIM, Some(data.u.as_slice()))?;
    let store = EpisodeStore::from_fetch(
        data,
        config.dataset.keep_obs_dims,
        GoalMap::fetch(task.has_object()),
        path,
    )?;
    let what = format!("{} episodes of {} steps", data.n_episodes, data.obs_per_episode - 1);
    finish_prepared(config, store, 0, path, &what)
}

/// Reads the dataset of `config` (D4RL layout for Maze2D, GoFAR's for Fetch) and prepares it.
pub fn load_prepared(config: &ExperimentConfig, path: &Path) -> Result<PreparedData, TrainError> {
    match config.env_kind() {
        EnvKind::Maze2d(_) => prepare_data(config, D4rlDataset::read(path)?, path),
        EnvKind::Fetch(task) => prepare_fetch_data(config, &FetchDataset::read(path)?, task, path),
    }
}

/// What a training dataset must fit: the lengths of the environment's observations and
/// actions and the bound of its action space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spaces {
    /// The environment.
    pub env: EnvKind,
    /// Length of an observation.
    pub obs_dim: usize,
    /// Length of an action.
    pub action_dim: usize,
    /// Every action dimension lies in `[-action_bound, action_bound]`.
    pub action_bound: f32,
}

impl Spaces {
    /// The spaces of `env` (Maze2D's and Fetch's constants in `ssd-env`).
    pub fn of(env: EnvKind) -> Spaces {
        let (obs_dim, action_dim) = match env {
            EnvKind::Maze2d(_) => (ssd_env::maze2d::OBS_DIM, ssd_env::maze2d::ACTION_DIM),
            EnvKind::Fetch(task) => (task.obs_dim(), ssd_env::fetch::ACTION_DIM),
        };
        Spaces { env, obs_dim, action_dim, action_bound: ssd_env::ACTION_BOUND as f32 }
    }

    /// Checks a dataset's observation and action lengths and its actions (row-major, when
    /// given) against the spaces; the error says what does not fit and where.
    pub fn check(
        &self,
        path: &Path,
        obs_cols: usize,
        action_cols: usize,
        actions: Option<&[f32]>,
    ) -> Result<(), TrainError> {
        let misfit = |message: String| {
            Err(TrainError::Spaces { path: path.into(), env: self.env.name().into(), message })
        };
        if obs_cols != self.obs_dim {
            return misfit(format!(
                "observations have {obs_cols} dims, the environment's {}",
                self.obs_dim
            ));
        }
        if action_cols != self.action_dim {
            return misfit(format!(
                "actions have {action_cols} dims, the environment's {}",
                self.action_dim
            ));
        }
        let bound = self.action_bound * (1.0 + 1e-6);
        let actions = actions.unwrap_or_default();
        let fits = |a: &f32| a.abs() <= bound; // false for NaN
        let outside = actions.iter().filter(|a| !fits(a)).count();
        if let Some(i) = actions.iter().position(|a| !fits(a)) {
            let b = self.action_bound;
            return misfit(format!(
                "{outside} of {} action values lie outside the action space [-{b}, {b}], the \
                 first at row {} dim {} ({}); rescale or clip the actions",
                actions.len(),
                i / self.action_dim,
                i % self.action_dim,
                actions[i]
            ));
        }
        Ok(())
    }
}

fn finish_prepared(
    config: &ExperimentConfig,
    store: EpisodeStore,
    repaired: usize,
    path: &Path,
    what: &str,
) -> Result<PreparedData, TrainError> {
    let kind = config.dataset.normalizer;
    let obs_normalizer = Normalizer::fit(kind, store.observations(), store.obs_dim());
    let act_normalizer = Normalizer::fit(kind, store.actions(), store.act_dim());
    let n_windows = WindowSampler::new(&store, config.sampler.clone())
        .map_err(|e| TrainError::Config {
            path: path.into(),
            message: format!("sampler: {e} ({what})"),
        })?
        .n_windows();
    let lengths = store.length_stats();
    Ok(PreparedData { store, obs_normalizer, act_normalizer, repaired, lengths, n_windows })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(env: EnvKind, obs: usize, act: usize, actions: &[f32]) -> String {
        match Spaces::of(env).check(Path::new("d.hdf5"), obs, act, Some(actions)) {
            Ok(()) => "fits".into(),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn datasets_must_fit_the_environments_spaces() {
        let maze = EnvKind::Maze2d(MazeLayout::Umaze);
        assert_eq!(check(maze, 4, 2, &[0.5, -1.0, 1.0, 0.0]), "fits");
        let e = check(maze, 5, 2, &[]);
        assert!(e.contains("d.hdf5 does not fit maze2d-umaze") && e.contains("5 dims"), "{e}");
        let e = check(maze, 4, 3, &[]);
        assert!(e.contains("actions have 3 dims, the environment's 2"), "{e}");
        let e = check(maze, 4, 2, &[0.5, 1e6, -2.0, 0.0]);
        assert!(e.contains("2 of 4 action values") && e.contains("row 0 dim 1 (1000000)"), "{e}");
        let e = check(maze, 4, 2, &[0.5, 0.0, f32::NAN, 0.0]);
        assert!(e.contains("row 1 dim 0 (NaN)"), "{e}");
        let push = EnvKind::Fetch(FetchTask::Push);
        assert_eq!(check(push, 25, 4, &[1.0, -1.0, 0.0, 0.3]), "fits");
        let e = check(push, 10, 4, &[]);
        assert!(e.contains("fetch-push") && e.contains("observations have 10 dims"), "{e}");
        let e = check(push, 25, 4, &[0.0, 0.0, 0.0, 1.5]);
        assert!(e.contains("[-1, 1]") && e.contains("row 0 dim 3"), "{e}");
    }
}
