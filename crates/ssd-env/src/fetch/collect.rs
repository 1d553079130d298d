//! Offline Fetch data in GoFAR's protocol: episodes of a uniform random policy and of a scripted
//! expert ([`FetchExpert`]), mixed 90% random / 10% expert (Reach: random only), recorded as
//! GoFAR's buffers hold them (`o`, `ag`, `g`, `u`).
//!
//! Every episode has its own seed ([`episode_seed`]), from which the object position, the goal
//! and the random actions are drawn, so the data do not depend on how the episodes are split over
//! threads. The recorded values are exactly those the simulator used: the object position, goal
//! and actions are rounded to `f32` (the file's type) before the episode is run, so replaying a
//! file from its recorded start with its recorded actions reproduces its observations bit for
//! bit ([`FetchEnv::reset_to`]).

use std::sync::atomic::{AtomicUsize, Ordering};

use rand::{Rng, RngExt};
use rand_distr::Normal;

use super::env::FetchEnv;
use super::expert::{FetchExpert, plan_slide_strike};
use super::task::{ACTION_DIM, FetchTask, GOAL_DIM, MAX_EPISODE_STEPS};
use crate::error::EnvError;
use crate::goal_env::GoalEnv;
use crate::seed::{EnvRng, rng_for};

/// Version of this generator, recorded in every file it writes. Bump it when the bytes a seed
/// produces change.
pub const FETCH_GENERATOR_VERSION: &str = "ssd-env fetch-collect 1";

/// Observations per episode in GoFAR's buffers (`T`; an episode has `T - 1` actions).
pub const GOFAR_OBS_PER_EPISODE: usize = 50;

/// Episodes of the paper's datasets: 1M transitions in episodes of 50.
pub const GOFAR_EPISODES: usize = 20_000;

/// Fraction of expert episodes in the paper's mix for the tasks with an object (900K random +
/// 100K expert transitions).
pub const GOFAR_EXPERT_FRACTION: f64 = 0.1;

/// The stream of an episode seed from which the episode seeds are read (see [`episode_seed`]).
const EPISODE_SEED_STREAM: u64 = 4;
/// The stream of a random episode's actions, of that episode's seed.
const ACTION_STREAM: u64 = 5;

/// Which policy drove an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FetchPolicy {
    /// Uniform random actions in `[-1, 1]^4`.
    Random,
    /// The task's [`FetchExpert`].
    Expert,
}

impl FetchPolicy {
    /// `random` or `expert`.
    pub fn name(self) -> &'static str {
        match self {
            FetchPolicy::Random => "random",
            FetchPolicy::Expert => "expert",
        }
    }
}

/// What to collect.
#[derive(Debug, Clone, PartialEq)]
pub struct FetchCollectConfig {
    /// The task.
    pub task: FetchTask,
    /// Number of episodes `N`.
    pub n_episodes: usize,
    /// Observations per episode `T` (actions: `T - 1`), at least 2 and at most 51 (the task's
    /// 50-step limit). GoFAR: 50.
    pub obs_per_episode: usize,
    /// Master seed: every episode's seed derives from it.
    pub seed: u64,
    /// Fraction of expert episodes, in `[0, 1]`; the first `N - round(N * fraction)` episodes are
    /// random and the rest expert (GoFAR concatenates its two buffers the same way).
    pub expert_fraction: f64,
    /// Standard deviation of Gaussian noise added to each of the expert's actions before they
    /// are clipped to `[-1, 1]` (0: none, GoFAR's protocol with our scripted expert; ours, a
    /// diagnostic: the scripted expert's actions are exactly still at the goal and often at
    /// the bounds, where GoFAR's trained expert's are neither).
    pub expert_noise: f64,
    /// Worker threads (at least 1); the data do not depend on it.
    pub threads: usize,
}

impl FetchCollectConfig {
    /// The paper's dataset for `task`: 20,000 episodes of 50 observations, seed 0, 10% expert
    /// episodes (Reach: none), one thread.
    pub fn gofar(task: FetchTask) -> Self {
        FetchCollectConfig {
            task,
            n_episodes: GOFAR_EPISODES,
            obs_per_episode: GOFAR_OBS_PER_EPISODE,
            seed: 0,
            expert_fraction: if task.has_object() { GOFAR_EXPERT_FRACTION } else { 0.0 },
            expert_noise: 0.0,
            threads: 1,
        }
    }

    /// Number of expert episodes: `round(N * expert_fraction)`.
    pub fn n_expert(&self) -> usize {
        ((self.n_episodes as f64 * self.expert_fraction).round() as usize).min(self.n_episodes)
    }

    /// The policy of episode `episode`: random for the first `N - n_expert`, then expert.
    pub fn policy(&self, episode: usize) -> FetchPolicy {
        if episode < self.n_episodes - self.n_expert() {
            FetchPolicy::Random
        } else {
            FetchPolicy::Expert
        }
    }

    /// Checks the sizes and the fraction.
    pub fn validate(&self) -> Result<(), EnvError> {
        let bad = |message: String| Err(EnvError::Config { message });
        if self.n_episodes == 0 {
            return bad("the number of episodes must be at least 1".into());
        }
        if !(2..=MAX_EPISODE_STEPS + 1).contains(&self.obs_per_episode) {
            return bad(format!(
                "observations per episode must be in 2..={}, got {}",
                MAX_EPISODE_STEPS + 1,
                self.obs_per_episode
            ));
        }
        if !(0.0..=1.0).contains(&self.expert_fraction) {
            return bad(format!(
                "the expert fraction must be in [0, 1], got {}",
                self.expert_fraction
            ));
        }
        if !(self.expert_noise >= 0.0 && self.expert_noise.is_finite()) {
            return bad(format!(
                "the expert's action noise must be finite and >= 0, got {}",
                self.expert_noise
            ));
        }
        if self.threads == 0 {
            return bad("the number of threads must be at least 1".into());
        }
        Ok(())
    }
}

/// The seed of episode `episode` of master seed `seed`: word `episode` of stream 4 of `seed`'s
/// generator (random access, so any thread can compute any episode's seed).
pub fn episode_seed(seed: u64, episode: usize) -> u64 {
    let mut rng = rng_for(seed, EPISODE_SEED_STREAM);
    rng.set_word_pos(2 * episode as u128);
    rng.next_u64()
}

/// Collected episodes in GoFAR's layout, as flat row-major `f32` arrays (`N` episodes of `T`
/// observations).
#[derive(Debug, Clone, PartialEq)]
pub struct FetchEpisodes {
    /// The task.
    pub task: FetchTask,
    /// Observations per episode `T`.
    pub obs_per_episode: usize,
    /// `[N, T, obs_dim]` observations.
    pub o: Vec<f32>,
    /// `[N, T, 3]` achieved goals (the object's position; the grip site's for Reach).
    pub ag: Vec<f32>,
    /// `[N, T - 1, 3]` the goal, the same at every step of an episode.
    pub g: Vec<f32>,
    /// `[N, T - 1, 4]` the actions taken.
    pub u: Vec<f32>,
    /// `[N]` the policy of each episode.
    pub policies: Vec<FetchPolicy>,
    /// `[N]` whether each episode ends in success (its last achieved goal within 0.05 of the
    /// goal).
    pub successes: Vec<bool>,
}

impl FetchEpisodes {
    /// Number of episodes `N`.
    pub fn n_episodes(&self) -> usize {
        self.policies.len()
    }

    /// Observation size.
    pub fn obs_dim(&self) -> usize {
        self.task.obs_dim()
    }

    /// Fraction of `policy`'s episodes that end in success; `None` when it has none.
    pub fn success_rate(&self, policy: FetchPolicy) -> Option<f64> {
        let outcomes: Vec<bool> = self
            .policies
            .iter()
            .zip(&self.successes)
            .filter(|(p, _)| **p == policy)
            .map(|(_, s)| *s)
            .collect();
        (!outcomes.is_empty())
            .then(|| outcomes.iter().filter(|&&s| s).count() as f64 / outcomes.len() as f64)
    }

    fn with_capacity(task: FetchTask, n: usize, t: usize) -> Self {
        FetchEpisodes {
            task,
            obs_per_episode: t,
            o: Vec::with_capacity(n * t * task.obs_dim()),
            ag: Vec::with_capacity(n * t * GOAL_DIM),
            g: Vec::with_capacity(n * (t - 1) * GOAL_DIM),
            u: Vec::with_capacity(n * (t - 1) * ACTION_DIM),
            policies: Vec::with_capacity(n),
            successes: Vec::with_capacity(n),
        }
    }

    fn append(&mut self, mut other: FetchEpisodes) {
        self.o.append(&mut other.o);
        self.ag.append(&mut other.ag);
        self.g.append(&mut other.g);
        self.u.append(&mut other.u);
        self.policies.append(&mut other.policies);
        self.successes.append(&mut other.successes);
    }
}

/// Collects `config.n_episodes` episodes over `config.threads` threads. `progress` is called
/// with the number of episodes finished so far (from the worker threads, after every episode).
/// Fails on bad settings ([`EnvError::Config`]) or when the models cannot be loaded.
///
/// Episode `i` (seed `s = episode_seed(config.seed, i)`): [`GoalEnv::reset`] with `s` draws the
/// object position and goal as gymnasium-robotics does; both are rounded to `f32` and the
/// episode starts from them ([`FetchEnv::reset_to`]). Then `T - 1` times: record the observation
/// and achieved goal, pick an action (uniform in `[-1, 1]^4` from stream 5 of `s`, or the
/// expert's, plus `N(0, expert_noise^2)` per dimension from stream 5 when the noise is on),
/// clip it to `[-1, 1]`, round it to `f32`, record it and step. The last observation is recorded after the
/// last step. Slide's expert first picks its strike for the episode ([`plan_slide_strike`]).
pub fn collect_fetch(
    config: &FetchCollectConfig,
    progress: impl Fn(usize) + Sync,
) -> Result<FetchEpisodes, EnvError> {
    config.validate()?;
    let n = config.n_episodes;
    let t = config.obs_per_episode;
    // Workers take the next episode as they finish one (expert episodes cost more than random
    // ones), and keep each episode apart with its index; they are put in order at the end.
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let worker = || -> Result<Vec<(usize, FetchEpisodes)>, EnvError> {
        let mut env = FetchEnv::new(config.task)?;
        let mut out = Vec::new();
        loop {
            let episode = next.fetch_add(1, Ordering::Relaxed);
            if episode >= n {
                return Ok(out);
            }
            let mut record = FetchEpisodes::with_capacity(config.task, 1, t);
            run_episode(&mut env, config, episode, &mut record)?;
            out.push((episode, record));
            progress(done.fetch_add(1, Ordering::Relaxed) + 1);
        }
    };
    let threads = config.threads.min(n);
    let results: Vec<Result<Vec<(usize, FetchEpisodes)>, EnvError>> = if threads == 1 {
        vec![worker()]
    } else {
        std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads).map(|_| scope.spawn(worker)).collect();
            handles.into_iter().map(|h| h.join().expect("a collection worker panicked")).collect()
        })
    };
    let mut records = Vec::with_capacity(n);
    for part in results {
        records.extend(part?);
    }
    records.sort_unstable_by_key(|(episode, _)| *episode);
    let mut all = FetchEpisodes::with_capacity(config.task, n, t);
    for (_, record) in records {
        all.append(record);
    }
    Ok(all)
}

/// Runs and records episode `episode` of `config` into `out`.
fn run_episode(
    env: &mut FetchEnv,
    config: &FetchCollectConfig,
    episode: usize,
    out: &mut FetchEpisodes,
) -> Result<(), EnvError> {
    let seed = episode_seed(config.seed, episode);
    let policy = config.policy(episode);
    env.reset(seed);
    let object_xy = env.object_pos().map(|p| [round_f32(p[0]), round_f32(p[1])]);
    let goal = env.target().map(round_f32);

    let mut expert = FetchExpert::new(config.task);
    if policy == FetchPolicy::Expert && config.task == FetchTask::Slide {
        let xy = object_xy.expect("Slide has an object");
        let plan = plan_slide_strike(env, xy, goal, config.obs_per_episode - 1)?;
        expert.set_slide_strike(plan.strike);
    }
    let mut actions: EnvRng = rng_for(seed, ACTION_STREAM);
    let mut obs = env.reset_to(object_xy, goal)?;
    let goal_f32 = goal.map(|v| v as f32);
    for _ in 0..config.obs_per_episode - 1 {
        out.o.extend(obs.iter().map(|&v| v as f32));
        out.ag.extend(env.achieved_goal().iter().map(|&v| v as f32));
        out.g.extend_from_slice(&goal_f32);
        let action = match policy {
            FetchPolicy::Random => [(); ACTION_DIM].map(|_| actions.random_range(-1.0..=1.0)),
            FetchPolicy::Expert if config.expert_noise > 0.0 => {
                // The random policy's stream, which expert episodes leave unused otherwise.
                let noise = Normal::new(0.0, config.expert_noise).expect("checked finite, >= 0");
                expert.action(&obs, &goal).map(|a| a + actions.sample(noise))
            }
            FetchPolicy::Expert => expert.action(&obs, &goal),
        };
        let action = action.map(|a| round_f32(a.clamp(-1.0, 1.0)));
        out.u.extend(action.iter().map(|&v| v as f32));
        obs = env.step(&action)?.observation;
    }
    out.o.extend(obs.iter().map(|&v| v as f32));
    out.ag.extend(env.achieved_goal().iter().map(|&v| v as f32));
    out.policies.push(policy);
    out.successes.push(env.is_success());
    Ok(())
}

/// `v` rounded to the nearest `f32`, as an `f64`.
fn round_f32(v: f64) -> f64 {
    v as f32 as f64
}
