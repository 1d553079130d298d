//! Sampling for Algorithm 1: sub-trajectory windows, goal relabelling (strategy G) and padding
//! after success.
//!
//! One sample is a sub-trajectory window `s_{t:t+h} || a_{t:t+h}` of `h + 1` steps inside an
//! episode, with a relabelled goal `g'`:
//!
//! - with probability `in_window_prob` (paper: 0.5), `g' = psi(s_{t+k})` for `k` uniform in
//!   `1..=h` (within the episode): the window reaches the goal at step `k`, and the critic's target
//!   is `gamma^(k-1)`. With `pad_after_goal`, steps after `t + k` are replaced by `s_{t+k}, a_{t+k}`
//!   (the sub-trajectory stays at the goal);
//! - otherwise `g' = psi(s_j)` for a row `j` drawn uniformly from the whole dataset outside the
//!   window (`k` recorded as [`NOT_IN_WINDOW`]): the critic bootstraps at `t + 1`. With
//!   [`SamplerConfig::future_goal_prob`] (ours, off by default), such a `j` comes instead from
//!   later in the same episode with that probability ([`FutureGoal`]).
//!
//! The diffusion model trains on the same batch as the critic (the paper), or, with
//! [`DiffusionGoals::LastAndDesired`] (the SSD authors' code), on a batch of its own from
//! [`WindowSampler::sample_diffusion`]: half its windows have the goal `psi(s_{t+h})`, their own
//! last step, half their episode's desired goal (Fetch: the recorded commanded goal `g`; Maze2D:
//! `psi` of the episode's last step, the goal its controller drove to under the authors'
//! segmentation).
//!
//! Every sample draws from its own generator, seeded by `(seed, batch index, row in batch)`, so a
//! batch is a pure function of those numbers: the same on every machine and for any number of
//! threads.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::episodes::EpisodeStore;

/// `goal_step` of a sample whose goal was drawn outside its window.
pub const NOT_IN_WINDOW: i32 = -1;

/// The batch numbers of [`WindowSampler::sample_diffusion`]'s own batches start here, far above
/// any iteration count (and below the trainer's extra critic batches at 2^48).
const DIFFUSION_BATCHES: u64 = 1 << 47;

/// Where windows may start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WindowMode {
    /// Whole windows inside an episode: `t` in `start..=end - (h + 1)` (episodes shorter than
    /// `h + 1` contribute none).
    #[default]
    Inside,
    /// Windows may start at any step of an episode; steps past its end repeat its last step
    /// (the shifted, end-padded windows of Diffuser-style loaders, which the SSD authors use).
    PadEnd,
}

/// Where a goal "from later in the episode" ([`SamplerConfig::future_goal_prob`]) lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FutureGoal {
    /// `psi(s_j)`, `j` uniform over the episode's steps after the window (HER's "future").
    #[default]
    Later,
    /// `psi` of the episode's last step: with the SSD authors' segmentation, where each segment
    /// ends at the goal its controller drove to, the dataset's desired goal of the window (the
    /// goal of the authors' second diffusion batch).
    EpisodeEnd,
}

/// Which goals the diffusion model trains on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DiffusionGoals {
    /// The critic's relabelled batch (the paper: both learners share `g'`).
    #[default]
    Relabelled,
    /// A batch of its own (the authors' code): even rows `psi(s_{t+h})`, the window's last
    /// step; odd rows the episode's desired goal: the commanded goal where the data record one
    /// ([`EpisodeStore::desired_goal`], Fetch's `g`; the goal does not count as reached in the
    /// window), else `psi` of the episode's last step (Maze2D: with the authors' segmentation,
    /// the goal its controller drove to). The authors feed each of the two halves as a full batch; here
    /// they share one, so an iteration costs the same as with the paper's goals.
    LastAndDesired,
    /// A batch of its own (ours): even rows an in-window goal `psi(s_{t+k})`, `k` uniform in
    /// `1..=h` with PAD after it (the paper's in-window rule, always applied), odd rows the
    /// episode's desired goal as in [`DiffusionGoals::LastAndDesired`]. Every window heads for
    /// its goal, as with the authors' goals, and goals less than a window ahead keep the share
    /// the paper's relabelling gives them, which the authors' batch (every goal `h` steps
    /// ahead or more) lacks.
    InWindowAndDesired,
    /// A batch of its own, every window's goal `psi(s_{t+h})`, its own last step (Diffuser,
    /// whose plans reach their goal by inpainting it at the last step).
    Last,
}

/// Settings of the sampler.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SamplerConfig {
    /// Planning horizon `h`: a window has `h + 1` steps (paper: 64 for Maze2D, 16 for Fetch).
    pub horizon: usize,
    /// Windows per batch (authors: 128 Maze2D, 256 Fetch).
    pub batch_size: usize,
    /// Probability of a goal from inside the window (paper: 0.5).
    pub in_window_prob: f64,
    /// Replace steps after an in-window goal by the goal step (Algorithm 1's PAD).
    pub pad_after_goal: bool,
    /// Where windows may start.
    pub windows: WindowMode,
    /// Seed of all sampling.
    pub seed: u64,
    /// Probability that a goal drawn outside the window comes from later in the same episode
    /// (where the window's trajectory is headed) instead of from the whole dataset (ours; the
    /// paper: 0). Only windows that end before their episode does can draw one.
    #[serde(default)]
    pub future_goal_prob: f64,
    /// Which later step such a goal is.
    #[serde(default)]
    pub future_goal: FutureGoal,
    /// Which goals the diffusion model trains on.
    #[serde(default)]
    pub diffusion_goals: DiffusionGoals,
}

impl Default for SamplerConfig {
    /// The paper's Maze2D settings: horizon 64, batch 128 (the authors'), goals in the window
    /// half of the time, PAD, whole windows, seed 0, no future goals.
    fn default() -> Self {
        SamplerConfig {
            horizon: 64,
            batch_size: 128,
            in_window_prob: 0.5,
            pad_after_goal: true,
            windows: WindowMode::Inside,
            seed: 0,
            future_goal_prob: 0.0,
            future_goal: FutureGoal::Later,
            diffusion_goals: DiffusionGoals::Relabelled,
        }
    }
}

/// A batch of windows as plain row-major arrays (the trainer turns them into tensors).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Batch {
    /// Windows in the batch.
    pub batch_size: usize,
    /// Steps per window (`h + 1`).
    pub steps: usize,
    /// `[batch, steps, obs_dim]` raw (unnormalised) observations.
    pub observations: Vec<f32>,
    /// `[batch, steps, act_dim]` raw actions.
    pub actions: Vec<f32>,
    /// `[batch, goal_dim]` relabelled goals `g'`.
    pub goals: Vec<f32>,
    /// `[batch]` the `k` with `g' = psi(s_{t+k})`, or [`NOT_IN_WINDOW`].
    pub goal_step: Vec<i32>,
    /// `[batch]` the dataset row of each window's first step `t`.
    pub start_rows: Vec<usize>,
}

/// Samples [`Batch`]es of windows from an [`EpisodeStore`].
#[derive(Debug, Clone)]
pub struct WindowSampler<'a> {
    store: &'a EpisodeStore,
    config: SamplerConfig,
    /// Per episode, cumulative number of window starts (for a uniform draw over windows).
    cum_windows: Vec<u64>,
    /// Per episode, cumulative number of rows (for a uniform draw over dataset rows).
    cum_rows: Vec<u64>,
}

/// Why a sampler cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SamplerError {
    /// No episode is long enough for one window.
    #[error("no episode has {needed} steps for a window of horizon {horizon} (longest: {longest})")]
    NoWindows {
        /// `h + 1`.
        needed: usize,
        /// `h`.
        horizon: usize,
        /// The longest episode.
        longest: usize,
    },
    /// A setting out of range.
    #[error("bad sampler setting: {0}")]
    Config(String),
}

impl<'a> WindowSampler<'a> {
    /// A sampler over `store`.
    pub fn new(store: &'a EpisodeStore, config: SamplerConfig) -> Result<Self, SamplerError> {
        if config.horizon == 0 || config.batch_size == 0 {
            return Err(SamplerError::Config("horizon and batch_size must be at least 1".into()));
        }
        for (name, p) in [
            ("in_window_prob", config.in_window_prob),
            ("future_goal_prob", config.future_goal_prob),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(SamplerError::Config(format!("{name} must be in [0, 1], got {p}")));
            }
        }
        let steps = config.horizon + 1;
        let (mut cum_windows, mut cum_rows) = (Vec::new(), Vec::new());
        let (mut w, mut r) = (0u64, 0u64);
        for e in store.episodes() {
            w += match config.windows {
                WindowMode::Inside => e.len().saturating_sub(steps - 1) as u64,
                WindowMode::PadEnd => e.len() as u64,
            };
            r += e.len() as u64;
            cum_windows.push(w);
            cum_rows.push(r);
        }
        if w == 0 {
            let longest = store.episodes().iter().map(|e| e.len()).max().unwrap_or(0);
            return Err(SamplerError::NoWindows {
                needed: steps,
                horizon: config.horizon,
                longest,
            });
        }
        Ok(WindowSampler { store, config, cum_windows, cum_rows })
    }

    /// The settings.
    pub fn config(&self) -> &SamplerConfig {
        &self.config
    }

    /// Number of distinct window starts.
    pub fn n_windows(&self) -> u64 {
        *self.cum_windows.last().expect("at least one episode")
    }

    /// Batch number `index` (a pure function of the seed and `index`).
    pub fn sample(&self, index: u64) -> Batch {
        let mut batch = Batch::default();
        self.sample_into(index, &mut batch);
        batch
    }

    /// [`WindowSampler::sample`] into an existing batch, reusing its allocations.
    pub fn sample_into(&self, index: u64, batch: &mut Batch) {
        self.sample_into_threads(index, batch, 1);
    }

    /// [`WindowSampler::sample_into`] with the windows split over `threads` threads. The result
    /// does not depend on `threads`.
    pub fn sample_into_threads(&self, index: u64, batch: &mut Batch, threads: usize) {
        self.fill_batch(index, batch, threads, GoalRule::Relabelled);
    }

    /// The diffusion model's batch of iteration `index`: [`WindowSampler::sample`]`(index)`
    /// with the paper's goals, or a batch of its own with [`DiffusionGoals::LastAndDesired`],
    /// [`DiffusionGoals::InWindowAndDesired`] or [`DiffusionGoals::Last`].
    pub fn sample_diffusion(&self, index: u64) -> Batch {
        let rule = match self.config.diffusion_goals {
            DiffusionGoals::Relabelled => return self.sample(index),
            DiffusionGoals::LastAndDesired => GoalRule::LastAndDesired,
            DiffusionGoals::InWindowAndDesired => GoalRule::InWindowAndDesired,
            DiffusionGoals::Last => GoalRule::Last,
        };
        let mut batch = Batch::default();
        self.fill_batch(DIFFUSION_BATCHES + index, &mut batch, 1, rule);
        batch
    }

    fn fill_batch(&self, index: u64, batch: &mut Batch, threads: usize, rule: GoalRule) {
        let (b, steps) = (self.config.batch_size, self.config.horizon + 1);
        let (od, ad, gd) =
            (self.store.obs_dim(), self.store.act_dim(), self.store.goal_map().goal_dim());
        batch.batch_size = b;
        batch.steps = steps;
        batch.observations.resize(b * steps * od, 0.0);
        batch.actions.resize(b * steps * ad, 0.0);
        batch.goals.resize(b * gd, 0.0);
        batch.goal_step.resize(b, NOT_IN_WINDOW);
        batch.start_rows.resize(b, 0);
        let per = b.div_ceil(threads.clamp(1, b));
        let fill = |first: usize,
                    obs: &mut [f32],
                    act: &mut [f32],
                    goals: &mut [f32],
                    ks: &mut [i32],
                    starts: &mut [usize]| {
            let rows = obs.chunks_exact_mut(steps * od).zip(act.chunks_exact_mut(steps * ad));
            let meta = goals.chunks_exact_mut(gd).zip(ks.iter_mut().zip(starts.iter_mut()));
            for (i, ((obs, act), (goal, (k, start)))) in rows.zip(meta).enumerate() {
                let mut rng = sample_rng(self.config.seed, index, (first + i) as u64);
                let rule = match rule {
                    GoalRule::LastAndDesired if (first + i) % 2 == 1 => GoalRule::Desired,
                    GoalRule::LastAndDesired => GoalRule::Last,
                    GoalRule::InWindowAndDesired if (first + i) % 2 == 1 => GoalRule::Desired,
                    GoalRule::InWindowAndDesired => GoalRule::InWindow,
                    other => other,
                };
                (*start, *k) = self.sample_one(&mut rng, obs, act, goal, rule);
            }
        };
        if per >= b {
            fill(
                0,
                &mut batch.observations,
                &mut batch.actions,
                &mut batch.goals,
                &mut batch.goal_step,
                &mut batch.start_rows,
            );
            return;
        }
        std::thread::scope(|scope| {
            let parts = batch
                .observations
                .chunks_mut(per * steps * od)
                .zip(batch.actions.chunks_mut(per * steps * ad))
                .zip(batch.goals.chunks_mut(per * gd))
                .zip(batch.goal_step.chunks_mut(per).zip(batch.start_rows.chunks_mut(per)));
            for (p, (((obs, act), goals), (ks, starts))) in parts.enumerate() {
                let fill = &fill;
                scope.spawn(move || fill(p * per, obs, act, goals, ks, starts));
            }
        });
    }

    /// Fills one window; returns its start row and goal step.
    fn sample_one(
        &self,
        rng: &mut ChaCha8Rng,
        obs: &mut [f32],
        act: &mut [f32],
        goal: &mut [f32],
        rule: GoalRule,
    ) -> (usize, i32) {
        let h = self.config.horizon;
        let (od, ad) = (self.store.obs_dim(), self.store.act_dim());
        let episodes = self.store.episodes();

        // The window: uniform over all window starts.
        let w = rng.random_range(0..self.n_windows());
        let e = self.cum_windows.partition_point(|&c| c <= w);
        let before = if e == 0 { 0 } else { self.cum_windows[e - 1] };
        let episode = &episodes[e];
        let t = episode.start + (w - before) as usize;
        let last = episode.end - 1;

        // The relabelled goal.
        let max_k = h.min(last - t);
        let recorded = self.store.desired_goal(e).filter(|_| rule == GoalRule::Desired);
        let k = match rule {
            GoalRule::Last => max_k,
            GoalRule::Desired if recorded.is_some() => 0,
            GoalRule::Desired if last - t <= h => last - t,
            GoalRule::Desired => 0,
            GoalRule::InWindow if max_k >= 1 => rng.random_range(1..=max_k),
            _ if max_k >= 1 && rng.random_bool(self.config.in_window_prob) => {
                rng.random_range(1..=max_k)
            }
            _ => 0,
        };
        if let Some(desired) = recorded {
            goal.copy_from_slice(desired);
        } else if matches!(rule, GoalRule::Last | GoalRule::Desired) {
            let row = if rule == GoalRule::Last { t + max_k } else { last };
            self.store.goal_map().apply(self.store.observation(row), goal);
        } else if k > 0 {
            self.store.goal_map().apply(self.store.observation(t + k), goal);
        } else {
            let j = self
                .future_row(rng, t + h, last)
                .unwrap_or_else(|| self.row_outside(rng, e, t, t + h));
            self.store.goal_map().apply(self.store.observation(j), goal);
        }

        // The steps, with PAD after the goal and the episode's end.
        let stop = if k > 0 && self.config.pad_after_goal { t + k } else { last };
        for s in 0..=h {
            let row = (t + s).min(stop);
            obs[s * od..(s + 1) * od].copy_from_slice(self.store.observation(row));
            act[s * ad..(s + 1) * ad].copy_from_slice(self.store.action(row));
        }
        (t, if k > 0 { k as i32 } else { NOT_IN_WINDOW })
    }

    /// With probability `future_goal_prob`, a row of the episode after the window's last row
    /// `end` (up to the episode's `last`); `None` otherwise, or when the window ends the
    /// episode. Draws nothing when the option is off, so the default keeps its numbers.
    fn future_row(&self, rng: &mut ChaCha8Rng, end: usize, last: usize) -> Option<usize> {
        let p = self.config.future_goal_prob;
        if p <= 0.0 || end >= last || !rng.random_bool(p) {
            return None;
        }
        Some(match self.config.future_goal {
            FutureGoal::Later => rng.random_range(end + 1..=last),
            FutureGoal::EpisodeEnd => last,
        })
    }

    /// A dataset row drawn uniformly outside rows `first..=last` of episode `e` (redrawn a few
    /// times if it lands inside; a dataset that is one window long keeps the last draw).
    fn row_outside(&self, rng: &mut ChaCha8Rng, e: usize, first: usize, last: usize) -> usize {
        let total = *self.cum_rows.last().expect("at least one episode");
        let mut row = 0;
        for _ in 0..16 {
            let r = rng.random_range(0..total);
            let ep = self.cum_rows.partition_point(|&c| c <= r);
            let before = if ep == 0 { 0 } else { self.cum_rows[ep - 1] };
            row = self.store.episodes()[ep].start + (r - before) as usize;
            if ep != e || row < first || row > last {
                break;
            }
        }
        row
    }
}

/// How one window's goal is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum GoalRule {
    /// Strategy G: in the window with `in_window_prob`, else outside it.
    Relabelled,
    /// The window's last step.
    Last,
    /// The episode's desired goal: its recorded one, else its last step.
    Desired,
    /// `Last` on even rows, `Desired` on odd ones.
    LastAndDesired,
    /// `psi(s_{t+k})`, `k` uniform in `1..=h`: always in the window.
    InWindow,
    /// `InWindow` on even rows, `Desired` on odd ones.
    InWindowAndDesired,
}

/// The generator of sample `row` of batch `batch` under `seed`.
fn sample_rng(seed: u64, batch: u64, row: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(batch);
    // 2^20 words per sample is far more than one sample draws.
    rng.set_word_pos((row as u128) << 20);
    rng
}
