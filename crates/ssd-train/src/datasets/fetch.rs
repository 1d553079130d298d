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

/// How well one recorded episode replays: the largest `|replayed - recorded|` over its
/// observations (every dimension) and achieved goals, the replayed values rounded to `f32` (the
/// file's type) first, so a file of our own generator replays to exactly 0.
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
/// observation and achieved goal with the recorded ones (see [`EpisodeDeviation`]). Episodes are
/// split over `threads` workers.
///
/// Fails with [`DataError::Shape`] when the observation size is not the task's.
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
        let mut out = Vec::with_capacity(episodes.len());
        for ep in episodes {
            let obs_at = |s: usize| &data.o[(ep * t + s) * d..(ep * t + s + 1) * d];
            let ag_at = |s: usize| &data.ag[(ep * t + s) * 3..(ep * t + s + 1) * 3];
            let first = obs_at(0);
            let object_xy = task.has_object().then(|| [first[3] as f64, first[4] as f64]);
            let goal = goal_at(ep, 0).map(f64::from);
            let mut obs = env.reset_to(object_xy, goal)?;
            let mut dev = EpisodeDeviation {
                episode: ep,
                initial: 0.0,
                max: 0.0,
                worst_step: 0,
                worst_dim: 0,
            };
            for s in 0..t {
                if s > 0 {
                    let i = (ep * (t - 1) + s - 1) * FETCH_ACTION_DIM;
                    let action: [f64; FETCH_ACTION_DIM] =
                        std::array::from_fn(|k| data.u[i + k] as f64);
                    obs = env.step(&action)?.observation;
                }
                let achieved = env.achieved_goal();
                let replayed = obs.iter().chain(&achieved);
                let recorded = obs_at(s).iter().chain(ag_at(s));
                for (k, (&r, &e)) in replayed.zip(recorded).enumerate() {
                    let diff = ((r as f32) as f64 - e as f64).abs();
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
            }
            out.push(dev);
        }
        Ok(out)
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

#[cfg(test)]
mod tests {
    use super::*;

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
