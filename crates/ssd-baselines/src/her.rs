//! The transitions of GoFAR's Fetch framework (`her_modules/her.py`, `replay_buffer.py`): a
//! batch of `(o_t, g, a_t)` with the episode uniform and `t` uniform over its actions; with
//! probability `future_p` the goal is relabelled to an achieved goal uniform over the episode's
//! later steps `ag[t+1..T]`, otherwise it is the episode's commanded goal `g_t`. The reward is
//! gym's `compute_reward`: `-1` unless `||ag[t+1] - g|| <= 0.05`.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssd_data::{FETCH_ACTION_DIM, FETCH_GOAL_DIM, FetchDataset};

use crate::error::BaselineError;

/// GoFAR's clip of raw observations and goals.
pub const CLIP_OBS: f32 = 200.0;

/// Fetch's success threshold on the achieved goal's distance to the goal (gym's 0.05).
pub const SUCCESS_DISTANCE: f32 = 0.05;

/// One sampled batch, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Transitions {
    /// Observations `[B, obs]` (the kept dims), clipped to +-200.
    pub obs: Vec<f32>,
    /// Goals `[B, 3]` (relabelled or commanded), clipped to +-200.
    pub goals: Vec<f32>,
    /// Actions `[B, 4]`.
    pub actions: Vec<f32>,
    /// The next observations `[B, obs]`, clipped as `obs`.
    pub next_obs: Vec<f32>,
    /// GoFAR's rewards `[B]`: 0 where the next achieved goal is within 0.05 of the goal, else -1.
    pub rewards: Vec<f32>,
    /// The achieved goals at `t`, `[B, 3]`, clipped as the goals (GoFAR's discriminator's
    /// negatives).
    pub achieved: Vec<f32>,
    /// The achieved goals at `t + 1`, `[B, 3]`, unclipped (the rewards' input).
    pub next_achieved: Vec<f32>,
    /// The first observation of each row's episode, `[B, obs]`, clipped as `obs` (GoFAR's
    /// initial-state term).
    pub first_obs: Vec<f32>,
    /// The relabelling offset `d` of each row (`k - t - 1` for the goal `ag[k]`; 0 where the goal
    /// is the commanded one).
    pub offsets: Vec<usize>,
    /// The goals `[B, 3]` before [`Transitions::chain_goals`] permuted them (`None` for a batch
    /// it never touched).
    pub unchained_goals: Option<Vec<f32>>,
    /// Whether each row's episode is in the file's last tenth: its expert episodes in GoFAR's
    /// mix and in ours (`gen-data` writes the random ones first); for diagnostics only.
    pub last_tenth: Vec<bool>,
}

/// Gym's `compute_reward`: `0` where `achieved` is within [`SUCCESS_DISTANCE`] of `goal`, else `-1`.
pub fn reward(achieved: &[f32], goal: &[f32]) -> f32 {
    let dist = achieved.iter().zip(goal).map(|(a, b)| (a - b) * (a - b)).sum::<f32>().sqrt();
    if dist > SUCCESS_DISTANCE { -1.0 } else { 0.0 }
}

impl Transitions {
    /// Actionable Models' goal chaining: the goals of the second half of the rows permuted
    /// among themselves (each row a goal drawn from another trajectory), their rewards and
    /// offsets recomputed for the new goals; the goals before are kept in `unchained_goals`.
    pub fn chain_goals(&mut self, rng: &mut impl rand::Rng) {
        let b = self.rewards.len();
        let half: Vec<usize> = (b / 2..b).collect();
        let mut order = half.clone();
        rand::seq::SliceRandom::shuffle(order.as_mut_slice(), rng);
        let old = self.goals.clone();
        for (&row, &from) in half.iter().zip(&order) {
            let g = &old[from * FETCH_GOAL_DIM..(from + 1) * FETCH_GOAL_DIM];
            self.goals[row * FETCH_GOAL_DIM..(row + 1) * FETCH_GOAL_DIM].copy_from_slice(g);
            let ag = &self.next_achieved[row * FETCH_GOAL_DIM..(row + 1) * FETCH_GOAL_DIM];
            self.rewards[row] = reward(ag, g);
            self.offsets[row] = 0;
        }
        self.unchained_goals = Some(old);
    }
}

/// Samples [`Transitions`] from a Fetch dataset.
#[derive(Debug)]
pub struct HerSampler<'a> {
    data: &'a FetchDataset,
    future_p: f64,
    rng: ChaCha8Rng,
    keep: usize,
}

impl<'a> HerSampler<'a> {
    /// A sampler of `data` relabelling with probability `future_p`, seeded by `seed`.
    pub fn new(data: &'a FetchDataset, future_p: f64, seed: u64) -> Result<Self, BaselineError> {
        if data.n_episodes == 0 || data.obs_per_episode < 2 {
            return Err(BaselineError::Settings(format!(
                "a Fetch dataset of {} episodes of {} observations has no transitions",
                data.n_episodes, data.obs_per_episode
            )));
        }
        if !(0.0..=1.0).contains(&future_p) {
            return Err(BaselineError::Settings(format!(
                "the relabelling probability must be in [0, 1], got {future_p}"
            )));
        }
        let keep = data.obs_dim;
        Ok(HerSampler { data, future_p, rng: ChaCha8Rng::seed_from_u64(seed), keep })
    }

    /// Its random stream (its position is part of a checkpoint).
    pub(crate) fn rng_mut(&mut self) -> &mut ChaCha8Rng {
        &mut self.rng
    }

    /// The same sampler giving the first `keep` observation dims only (at most all of them).
    pub fn keep_obs_dims(self, keep: usize) -> Self {
        HerSampler { keep: keep.min(self.data.obs_dim), ..self }
    }

    /// The observation size of the batches.
    pub fn obs_dim(&self) -> usize {
        self.keep
    }

    /// A batch of `batch` transitions.
    pub fn sample(&mut self, batch: usize) -> Transitions {
        let d = self.data;
        let (t_obs, od) = (d.obs_per_episode, d.obs_dim);
        let steps = t_obs - 1;
        let mut out = Transitions {
            obs: Vec::with_capacity(batch * self.keep),
            goals: Vec::with_capacity(batch * FETCH_GOAL_DIM),
            actions: Vec::with_capacity(batch * FETCH_ACTION_DIM),
            next_obs: Vec::with_capacity(batch * self.keep),
            rewards: Vec::with_capacity(batch),
            achieved: Vec::with_capacity(batch * FETCH_GOAL_DIM),
            next_achieved: Vec::with_capacity(batch * FETCH_GOAL_DIM),
            first_obs: Vec::with_capacity(batch * self.keep),
            offsets: Vec::with_capacity(batch),
            unchained_goals: None,
            last_tenth: Vec::with_capacity(batch),
        };
        let last_tenth = d.n_episodes - d.n_episodes / 10;
        for _ in 0..batch {
            let ep = self.rng.random_range(0..d.n_episodes);
            out.last_tenth.push(ep >= last_tenth);
            let t = self.rng.random_range(0..steps);
            let o = &d.o[(ep * t_obs + t) * od..][..self.keep];
            out.obs.extend(o.iter().map(|x| x.clamp(-CLIP_OBS, CLIP_OBS)));
            let next = &d.o[(ep * t_obs + t + 1) * od..][..self.keep];
            out.next_obs.extend(next.iter().map(|x| x.clamp(-CLIP_OBS, CLIP_OBS)));
            let first = &d.o[ep * t_obs * od..][..self.keep];
            out.first_obs.extend(first.iter().map(|x| x.clamp(-CLIP_OBS, CLIP_OBS)));
            let ag = &d.ag[(ep * t_obs + t) * FETCH_GOAL_DIM..][..FETCH_GOAL_DIM];
            out.achieved.extend(ag.iter().map(|x| x.clamp(-CLIP_OBS, CLIP_OBS)));
            out.actions
                .extend_from_slice(&d.u[(ep * steps + t) * FETCH_ACTION_DIM..][..FETCH_ACTION_DIM]);
            let u: f64 = self.rng.random();
            let g = if u < self.future_p {
                // GoFAR: future_offset = floor(U * (T - t)), the goal ag[t + 1 + offset].
                let span = steps - t;
                let offset = ((self.rng.random::<f64>() * span as f64) as usize).min(span - 1);
                out.offsets.push(offset);
                &d.ag[(ep * t_obs + t + 1 + offset) * FETCH_GOAL_DIM..][..FETCH_GOAL_DIM]
            } else {
                out.offsets.push(0);
                &d.g[(ep * steps + t) * FETCH_GOAL_DIM..][..FETCH_GOAL_DIM]
            };
            out.goals.extend(g.iter().map(|x| x.clamp(-CLIP_OBS, CLIP_OBS)));
            let ag_next = &d.ag[(ep * t_obs + t + 1) * FETCH_GOAL_DIM..][..FETCH_GOAL_DIM];
            out.rewards.push(reward(ag_next, g));
            out.next_achieved.extend_from_slice(ag_next);
        }
        out
    }
}
