//! Fetch datasets: from collected episodes to GoFAR's arrays and their provenance, and the
//! replay check of `ssd data verify` for Fetch files.

use std::path::Path;

use ssd_data::{Attributes, DataError, FETCH_ACTION_DIM, FETCH_GOAL_DIM, FetchDataset};
use ssd_env::fetch::{FETCH_GENERATOR_VERSION, expert_name};
use ssd_env::{FetchCollectConfig, FetchEnv, FetchEpisodes, FetchPolicy, FetchTask, GoalEnv};

use super::MUJOCO_VERSION;
use crate::error::TrainError;

/// Turns collected episodes into GoFAR's arrays (no copies: the arrays move).
pub fn fetch_dataset(episodes: FetchEpisodes) -> FetchDataset {
    FetchDataset {
        n_episodes: episodes.n_episodes(),
        obs_per_episode: episodes.obs_per_episode,
        obs_dim: episodes.obs_dim(),
        o: episodes.o,
        ag: episodes.ag,
        g: episodes.g,
        u: episodes.u,
    }
}

/// The provenance attributes recorded in a generated Fetch file: generator, task, seed, sizes,
/// which episodes are random and which expert, the expert's name and the success rates measured
/// over this file's episodes of each policy.
pub fn fetch_attributes(config: &FetchCollectConfig, episodes: &FetchEpisodes) -> Attributes {
    let n = config.n_episodes;
    let n_random = n - config.n_expert();
    let rate = |policy| {
        episodes.success_rate(policy).map_or_else(|| "none".to_string(), |r| format!("{r:.4}"))
    };
    let expert = match config.task {
        FetchTask::Slide => format!(
            "{} (scripted; its aim and release picked per episode from 15 candidates by trial \
             in the simulator)",
            expert_name(config.task)
        ),
        task => format!("{} (scripted)", expert_name(task)),
    };
    [
        ("generator", FETCH_GENERATOR_VERSION.to_string()),
        ("generator_crate", format!("ssd-train {}", env!("CARGO_PKG_VERSION"))),
        ("mujoco_version", MUJOCO_VERSION.to_string()),
        ("env", config.task.name().to_string()),
        ("gym_id", config.task.gym_id().to_string()),
        (
            "procedure",
            "GoFAR offline data: uniform random episodes, then scripted-expert episodes"
                .to_string(),
        ),
        ("layout", "o [N,T,obs], ag [N,T,3], g [N,T-1,3], u [N,T-1,4]".to_string()),
        ("seed", config.seed.to_string()),
        ("episodes", n.to_string()),
        ("obs_per_episode", config.obs_per_episode.to_string()),
        ("expert_fraction", config.expert_fraction.to_string()),
        ("expert_action_noise", config.expert_noise.to_string()),
        ("random_episodes", format!("0..{n_random}")),
        ("expert_episodes", format!("{n_random}..{n}")),
        ("expert", expert),
        ("expert_success_rate", rate(FetchPolicy::Expert)),
        ("random_success_rate", rate(FetchPolicy::Random)),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect()
}

/// Guesses the task of a Fetch file: from its `env` attribute when we wrote it, else from the
/// file name (`fetch-push.hdf5`, `FetchPickAndPlace-v1_buffer.hdf5` and the like).
pub fn guess_fetch_task(path: &Path, attributes: &Attributes) -> Option<FetchTask> {
    if let Some(task) = attributes.get("env").and_then(|e| e.parse().ok()) {
        return Some(task);
    }
    let name: String = path
        .file_stem()?
        .to_string_lossy()
        .to_lowercase()
        .chars()
        .filter(|c| c.is_ascii_alphanumeric())
        .collect();
    [
        ("pickandplace", FetchTask::PickAndPlace),
        ("slide", FetchTask::Slide),
        ("push", FetchTask::Push),
        ("reach", FetchTask::Reach),
    ]
    .into_iter()
    .find(|(key, _)| name.contains(key))
    .map(|(_, task)| task)
}

/// What an observation dimension measures, for judging replay deviations by kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ObsGroup {
    /// Positions (grip site, object, relative, fingers) and the achieved goal, in metres.
    Position,
    /// The object's Euler angles, in radians, compared on the circle (a replay at `-pi + e`
    /// of a recording at `pi - e` deviates by `2e`, not `2 pi - 2e`).
    Angle,
    /// Velocities (times dt).
    Velocity,
}

impl ObsGroup {
    /// The groups, in the order of [`EpisodeDeviation::groups`].
    pub const ALL: [ObsGroup; 3] = [ObsGroup::Position, ObsGroup::Angle, ObsGroup::Velocity];

    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            ObsGroup::Position => "positions",
            ObsGroup::Angle => "angles",
            ObsGroup::Velocity => "velocities",
        }
    }

    /// The group of dimension `k` of `task`'s observation followed by its achieved goal
    /// (`k >= task.obs_dim()`: the achieved goal, a position); see [`FetchEnv`]'s layout.
    pub fn of(task: FetchTask, k: usize) -> ObsGroup {
        match (task.has_object(), k) {
            (true, 11..14) => ObsGroup::Angle,
            (true, 14..25) | (false, 5..10) => ObsGroup::Velocity,
            _ => ObsGroup::Position,
        }
    }

    /// `|replayed - recorded|` of a value of this group.
    pub fn deviation(self, replayed: f64, recorded: f64) -> f64 {
        let d = (replayed - recorded).abs();
        match self {
            ObsGroup::Angle => {
                let d = d % std::f64::consts::TAU;
                d.min(std::f64::consts::TAU - d)
            }
            _ => d,
        }
    }
}

/// Change of the object's initial x with which [`replay_fetch`] measures the simulator's own
/// spread: a few `f32` roundings of a position of ~1.3 m (the file's type), so of the order of
/// what separates two simulators' starts.
pub const SPREAD_PERTURBATION: f64 = 1e-6;

/// How well one recorded episode replays: the largest `|replayed - recorded|` over its
/// observations (every dimension) and achieved goals, the replayed values rounded to `f32` (the
/// file's type) first, so a file of our own generator replays to exactly 0; per group, and
/// beside it the simulator's own spread on that episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeDeviation {
    /// The episode.
    pub episode: usize,
    /// Deviation of the first observation (the reset state).
    pub initial: f64,
    /// Largest deviation over the episode's observations and achieved goals.
    pub max: f64,
    /// The observation index (0..T) of the largest deviation.
    pub worst_step: usize,
    /// The observation dimension of the largest deviation (`obs_dim + k` for achieved-goal
    /// component `k`).
    pub worst_dim: usize,
    /// Largest deviation per [`ObsGroup::ALL`].
    pub groups: [f64; 3],
    /// The simulator's own spread per group: the largest difference between the replay and a
    /// second replay with the object's initial x moved by [`SPREAD_PERTURBATION`] (0 for
    /// Reach, which has no object). Where contacts make the task chaotic (Slide), a recording
    /// by another simulator can differ as much, and no more is to be expected.
    pub spread: [f64; 3],
}

impl EpisodeDeviation {
    /// Whether every group replays within `tolerance` or within the simulator's own spread.
    pub fn within(&self, tolerance: f64) -> bool {
        (0..ObsGroup::ALL.len()).all(|g| self.group_within(g, tolerance))
    }

    /// Whether group `g` ([`ObsGroup::ALL`]) replays within `tolerance` or the spread (a NaN
    /// does not).
    pub fn group_within(&self, g: usize, tolerance: f64) -> bool {
        self.groups[g] <= tolerance.max(self.spread[g])
    }
}

/// Result of replaying a Fetch file through our simulator.
#[derive(Debug, Clone, PartialEq)]
pub struct FetchReplayReport {
    /// One entry per episode, in order.
    pub episodes: Vec<EpisodeDeviation>,
    /// Episodes whose recorded goal is not the same at every step (relabelled data): they are
    /// replayed with their first goal, which does not change the dynamics.
    pub changing_goals: usize,
}

impl FetchReplayReport {
    /// The episode with the largest deviation.
    pub fn worst(&self) -> Option<&EpisodeDeviation> {
        self.episodes.iter().max_by(|a, b| a.max.total_cmp(&b.max))
    }

    /// The largest deviation over all episodes.
    pub fn max_deviation(&self) -> f64 {
        self.worst().map_or(0.0, |e| e.max)
    }
}

/// Replays every episode of a Fetch file in `task`: resets the simulator to the episode's
/// recorded start ([`FetchEnv::reset_to`] with the object's xy from the first observation, dims
/// 3..5, and the first recorded goal), steps it with the recorded actions, and compares each
/// observation and achieved goal with the recorded ones (see [`EpisodeDeviation`]); then
/// replays it again from a start moved by [`SPREAD_PERTURBATION`] for the simulator's own
/// spread. Episodes are split over `threads` workers.
pub fn replay_fetch(
    data: &FetchDataset,
    task: FetchTask,
    path: &Path,
    threads: usize,
) -> Result<FetchReplayReport, TrainError> {
    let (n, t, d) = (data.n_episodes, data.obs_per_episode, data.obs_dim);
    if d != task.obs_dim() {
        return Err(DataError::Shape {
            path: path.into(),
            key: "o".into(),
            expected: format!("[N, T, {}] for {task}", task.obs_dim()),
            found: vec![n, t, d],
        }
        .into());
    }
    let goal_at = |ep: usize, s: usize| {
        let i = (ep * (t - 1) + s) * FETCH_GOAL_DIM;
        [data.g[i], data.g[i + 1], data.g[i + 2]]
    };
    let replay = |episodes: std::ops::Range<usize>| -> Result<Vec<EpisodeDeviation>, TrainError> {
        let mut env = FetchEnv::new(task)?;
        episodes.map(|ep| replay_episode(&mut env, data, task, ep, goal_at(ep, 0))).collect()
    };
    let per = n.div_ceil(threads.max(1)).max(1);
    let ranges: Vec<std::ops::Range<usize>> =
        (0..n).step_by(per).map(|s| s..(s + per).min(n)).collect();
    let results: Vec<Result<Vec<EpisodeDeviation>, TrainError>> = std::thread::scope(|s| {
        let handles: Vec<_> =
            ranges.iter().map(|r| s.spawn(|| replay(r.clone()))).collect::<Vec<_>>();
        handles.into_iter().map(|h| h.join().expect("replay worker panicked")).collect()
    });
    let mut episodes = Vec::with_capacity(n);
    for r in results {
        episodes.extend(r?);
    }
    let changing_goals =
        (0..n).filter(|&ep| (1..t - 1).any(|s| goal_at(ep, s) != goal_at(ep, 0))).count();
    Ok(FetchReplayReport { episodes, changing_goals })
}

/// One episode of [`replay_fetch`]: the replay against the recording, then the spread.
fn replay_episode(
    env: &mut FetchEnv,
    data: &FetchDataset,
    task: FetchTask,
    ep: usize,
    goal: [f32; 3],
) -> Result<EpisodeDeviation, TrainError> {
    let (t, d) = (data.obs_per_episode, data.obs_dim);
    let first = &data.o[ep * t * d..(ep * t + 1) * d];
    let object_xy = task.has_object().then(|| [first[3] as f64, first[4] as f64]);
    let goal = goal.map(f64::from);
    let actions = &data.u[ep * (t - 1) * FETCH_ACTION_DIM..(ep + 1) * (t - 1) * FETCH_ACTION_DIM];
    let replayed = open_loop(env, object_xy, goal, actions, t)?;
    let recorded: Vec<f64> = (0..t)
        .flat_map(|s| {
            let o = &data.o[(ep * t + s) * d..(ep * t + s + 1) * d];
            let ag = &data.ag[(ep * t + s) * 3..(ep * t + s + 1) * 3];
            o.iter().chain(ag).map(|&v| v as f64)
        })
        .collect();
    let mut dev = EpisodeDeviation {
        episode: ep,
        initial: 0.0,
        max: 0.0,
        worst_step: 0,
        worst_dim: 0,
        groups: [0.0; 3],
        spread: [0.0; 3],
    };
    let width = d + 3;
    for (i, (&r, &e)) in replayed.iter().zip(&recorded).enumerate() {
        let (s, k) = (i / width, i % width);
        let group = ObsGroup::of(task, k);
        let diff = group.deviation((r as f32) as f64, e);
        let g = &mut dev.groups[group as usize];
        *g = if diff.is_nan() || g.is_nan() { f64::NAN } else { g.max(diff) };
        if s == 0 {
            dev.initial = dev.initial.max(diff);
        }
        // A NaN from a diverging replay counts as the largest deviation.
        if diff > dev.max || diff.is_nan() {
            dev.max = diff;
            dev.worst_step = s;
            dev.worst_dim = k;
        }
    }
    if let Some([x, y]) = object_xy {
        let moved = open_loop(env, Some([x + SPREAD_PERTURBATION, y]), goal, actions, t)?;
        for (i, (&a, &b)) in moved.iter().zip(&replayed).enumerate() {
            let group = ObsGroup::of(task, i % width);
            let g = &mut dev.spread[group as usize];
            *g = g.max(group.deviation(a, b));
        }
    }
    Ok(dev)
}

/// The observations and achieved goals, step after step, of `env` reset to `object_xy` and
/// `goal` and driven by `actions`.
fn open_loop(
    env: &mut FetchEnv,
    object_xy: Option<[f64; 2]>,
    goal: [f64; 3],
    actions: &[f32],
    t: usize,
) -> Result<Vec<f64>, TrainError> {
    let mut obs = env.reset_to(object_xy, goal)?;
    let mut out = Vec::with_capacity(t * (obs.len() + 3));
    for s in 0..t {
        if s > 0 {
            let a = &actions[(s - 1) * FETCH_ACTION_DIM..s * FETCH_ACTION_DIM];
            let action: [f64; FETCH_ACTION_DIM] = std::array::from_fn(|k| a[k] as f64);
            obs = env.step(&action)?.observation;
        }
        out.extend_from_slice(&obs);
        out.extend_from_slice(&env.achieved_goal());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observation_groups_follow_the_layout_and_angles_wrap() {
        let push: Vec<ObsGroup> = (0..28).map(|k| ObsGroup::of(FetchTask::Push, k)).collect();
        assert!(push[..11].iter().all(|&g| g == ObsGroup::Position));
        assert!(push[11..14].iter().all(|&g| g == ObsGroup::Angle));
        assert!(push[14..25].iter().all(|&g| g == ObsGroup::Velocity));
        assert!(push[25..].iter().all(|&g| g == ObsGroup::Position), "the achieved goal");
        let reach: Vec<ObsGroup> = (0..13).map(|k| ObsGroup::of(FetchTask::Reach, k)).collect();
        assert!(reach[..5].iter().all(|&g| g == ObsGroup::Position));
        assert!(reach[5..10].iter().all(|&g| g == ObsGroup::Velocity));
        assert!(reach[10..].iter().all(|&g| g == ObsGroup::Position));
        let pi = std::f64::consts::PI;
        let wrapped = ObsGroup::Angle.deviation(pi - 1e-3, -pi + 1e-3);
        assert!((wrapped - 2e-3).abs() < 1e-12, "{wrapped}");
        assert!((ObsGroup::Position.deviation(pi - 1e-3, -pi + 1e-3) - 2.0 * pi).abs() < 1e-2);
        assert!((ObsGroup::Angle.deviation(0.1, 0.4) - 0.3).abs() < 1e-12);
        let dev = |groups, spread| EpisodeDeviation {
            episode: 0,
            initial: 0.0,
            max: 0.0,
            worst_step: 0,
            worst_dim: 0,
            groups,
            spread,
        };
        assert!(dev([1e-5, 0.0, 0.0], [0.0; 3]).within(1e-4));
        assert!(!dev([1e-3, 0.0, 0.0], [0.0; 3]).within(1e-4));
        assert!(dev([1e-3, 0.2, 0.0], [5e-3, 0.3, 0.0]).within(1e-4), "within the spread");
        assert!(!dev([f64::NAN, 0.0, 0.0], [1.0; 3]).within(1e-4));
    }

    #[test]
    fn tasks_are_guessed_from_attributes_then_names() {
        let none = Attributes::new();
        let guess = |name: &str| guess_fetch_task(Path::new(name), &none);
        assert_eq!(guess("data/fetch-push.hdf5"), Some(FetchTask::Push));
        assert_eq!(guess("FetchPickAndPlace-v1_buffer.hdf5"), Some(FetchTask::PickAndPlace));
        assert_eq!(guess("pick_and_place.hdf5"), Some(FetchTask::PickAndPlace));
        assert_eq!(guess("slide_random.h5"), Some(FetchTask::Slide));
        assert_eq!(guess("buffer.hdf5"), None);
        let attributes = Attributes::from([("env".to_string(), "fetch-reach".to_string())]);
        assert_eq!(
            guess_fetch_task(Path::new("fetch-push.hdf5"), &attributes),
            Some(FetchTask::Reach)
        );
    }
}
