//! Algorithm 1 of the paper (SSD, training), one iteration per [`Ssd::train_step`].
//!
//! ```text
//! for i in 1..K:
//!     x_{t:t+h}, g' ~ D, G                  sample a sub-trajectory and its relabelled goal
//!     critic step on y(x, g')               gamma^(k-1) in the window, else gamma Q(s_{t+1}, a', g'),
//!                                           a' = a_{t+1} (authors) or a' ~ pi_theta (paper)
//!     if g' = psi(s_{t+k}): PAD after t+k   the sub-trajectory stays at the goal
//!     diffusion step on x, conditioned on (g', Q(s_t, a_t, g'))
//!                                           (authors: x, g' of a batch of their own,
//!                                           sampler.diffusion_goals = "last-and-desired";
//!                                           Diffuser: no critic, no prompts, goal inpainted)
//!     EMA of the diffusion weights
//! ```
//!
//! The sampler (`ssd-data`) does the first line and PAD; [`critic_batch`] and
//! [`diffusion_inputs`] turn a batch into each learner's inputs; the learners themselves are
//! `ssd-critic` and `ssd-model`. Each iteration draws its randomness from a ChaCha8 stream keyed
//! by (seed, iteration), so a run resumed at iteration `i` continues exactly as an uninterrupted
//! one.

use burn::optim::ModuleOptimizer;
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use ssd_critic::{
    Critic, CriticBatch, CriticDims, CriticMetrics, NextActionSource, RelabelledGoal,
};
use ssd_data::{Batch, DiffusionGoals, WindowSampler};
use ssd_model::{ConditionPromptedUnet, Conditions, Diffusion, Ema, TrajectoryShape, reinitialize};

use crate::config::{ConditionValue, ExperimentConfig};
use crate::error::TrainError;

/// Sampler batch numbers of the extra critic batches (`critic.updates_per_step > 1`) start
/// here, far above any iteration count, so they never repeat an iteration's batch.
const EXTRA_CRITIC_BATCHES: u64 = 1 << 48;

/// The sampler batch numbers of iteration `step`'s (counted from 0) critic updates with
/// `critic.updates_per_step = n`: `n - 1` extra batches, then the iteration's own batch `step`
/// (the one the diffusion step also trains on).
pub fn critic_batch_indices(step: usize, n: usize) -> impl Iterator<Item = u64> {
    let extras = (1..n).map(move |extra| EXTRA_CRITIC_BATCHES + (step * n + extra) as u64);
    extras.chain(std::iter::once(step as u64))
}

/// The normalisers of the diffusion model's inputs (the critic sees raw values).
pub use ssd_data::Normalizers;

/// What one iteration measured.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepMetrics {
    /// Iteration number, counted from 1.
    pub step: usize,
    /// The diffusion model's weighted epsilon loss.
    pub diffusion_loss: f32,
    /// The critic's TD loss.
    pub critic_loss: f32,
    /// The critic's conservative penalty (0 when off).
    pub critic_penalty: f32,
    /// Mean `Q1(s_t, a_t, g')` before the critic step.
    pub q_mean: f32,
    /// Mean critic target.
    pub target_mean: f32,
    /// Mean conditioning value `min(Q1, Q2)(s_t, a_t, g')` given to the diffusion model.
    pub value_mean: f32,
    /// Share of in-window goals in the batch.
    pub in_window: f32,
}

/// The learners of Algorithm 1 and their optimisers: everything a checkpoint holds.
pub struct Ssd {
    /// The denoiser, on the autodiff device.
    pub model: ConditionPromptedUnet,
    /// Its Adam state.
    pub model_optim: ModuleOptimizer,
    /// The moving average used for planning.
    pub ema: Ema<ConditionPromptedUnet>,
    /// The critic (online and target heads, its Adam state).
    pub critic: Critic,
    /// Iterations done.
    pub step: usize,
    /// The diffusion process.
    pub diffusion: Diffusion,
    /// Normalisers of the model's inputs.
    pub normalizers: Normalizers,
    config: ExperimentConfig,
    device: Device,
}

impl Ssd {
    /// Fresh learners for `config`, seeded by `config.train.seed`, on `device` (without
    /// autodiff; training uses its autodiff twin).
    pub fn new(
        config: &ExperimentConfig,
        shape: TrajectoryShape,
        normalizers: Normalizers,
        device: &Device,
    ) -> Result<Self, TrainError> {
        let seed = config.train.seed;
        let unet = config.model.unet_config()?;
        let model = reinitialize(unet.init(&shape, &device.clone().autodiff())?, seed);
        let dims = CriticDims {
            state_dim: shape.obs_dim,
            action_dim: shape.action_dim,
            goal_dim: shape.goal_dim,
        };
        let mut critic = Critic::new(config.critic.clone(), dims, seed.wrapping_add(1), device)?;
        scale_critic_inputs(&mut critic, &normalizers)?;
        let ema = Ema::new(config.ema, &model);
        Ok(Ssd {
            model,
            model_optim: ssd_critic::adam(config.train.adam_epsilon),
            ema,
            critic,
            step: 0,
            diffusion: Diffusion::new(config.diffusion.clone(), shape)?,
            normalizers,
            config: config.clone(),
            device: device.clone(),
        })
    }

    /// The experiment this run trains.
    pub fn config(&self) -> &ExperimentConfig {
        &self.config
    }

    /// One iteration of Algorithm 1 on the sampler's batch number `self.step`.
    pub fn train_step(&mut self, sampler: &WindowSampler) -> Result<StepMetrics, TrainError> {
        let step = self.step + 1;
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.train.seed);
        rng.set_stream(step as u64);

        // Sample sub-trajectories x_{t:t+h} and relabelled goals g' (PAD applied by the sampler).
        let batch = sampler.sample(self.step as u64);

        // Train the critic on y(x, g'), with a' ~ pi_theta at s_{t+1} where the config asks;
        // with critic.updates_per_step = n, first n - 1 updates on batches of their own.
        // critic.updates_per_step = 0 trains no critic (Diffuser).
        let n = self.config.critic.updates_per_step;
        for index in critic_batch_indices(self.step, n).take(n.saturating_sub(1)) {
            self.critic_step(&sampler.sample(index), &mut rng, step)?;
        }
        let critic = match n {
            0 => CriticMetrics::default(),
            _ => self.critic_step(&batch, &mut rng, step)?,
        };

        // Train the diffusion model on x conditioned on (g', Q(s_t, a_t, g')): the critic's
        // batch (the paper), or one of its own with the authors' goals.
        let own;
        let batch = match sampler.config().diffusion_goals {
            DiffusionGoals::Relabelled => &batch,
            DiffusionGoals::LastAndDesired
            | DiffusionGoals::InWindowAndDesired
            | DiffusionGoals::Last => {
                own = sampler.sample_diffusion(self.step as u64);
                &own
            }
        };
        // Without a critic (diffusion.prompts = "none", checked) the model takes no value.
        let value = match n {
            0 => vec![0.0; batch.batch_size],
            _ => self.condition_values(batch)?,
        };
        let train_device = self.device.clone().autodiff();
        let (x0, conditions) = diffusion_inputs(batch, &value, &self.normalizers, &train_device)?;
        let (diffusion_loss, grads) = self.diffusion.loss_and_grads(
            &self.model,
            x0,
            &conditions,
            &mut rng,
            self.config.train.data_parallel,
        )?;
        if !diffusion_loss.is_finite() {
            return Err(TrainError::NonFinite {
                what: "diffusion loss",
                value: diffusion_loss,
                step,
            });
        }
        let model = self.model.clone();
        self.model = self.model_optim.step(self.config.train.learning_rate_at(step), model, grads);

        // EMA of the diffusion weights.
        self.ema.update(step, &self.model);
        self.step = step;
        Ok(step_metrics(step, diffusion_loss, critic, &value))
    }

    /// The value each window of `batch` conditions the diffusion model on: `min(Q1, Q2)` at its
    /// goal, of the step(s) `train.condition_value` names.
    fn condition_values(&self, batch: &Batch) -> Result<Vec<f32>, TrainError> {
        let (s, a) = match self.config.train.condition_value {
            ConditionValue::FirstStep => first_steps(batch),
            ConditionValue::LastStep => last_steps(batch),
            ConditionValue::WindowMean => {
                let goal_dim = batch.goals.len() / batch.batch_size.max(1);
                let goals: Vec<f32> = batch
                    .goals
                    .chunks_exact(goal_dim.max(1))
                    .flat_map(|g| std::iter::repeat_n(g, batch.steps).flatten().copied())
                    .collect();
                let q = self.critic.value(&batch.observations, &batch.actions, &goals)?;
                let steps = batch.steps as f32;
                return Ok(q
                    .chunks_exact(batch.steps)
                    .map(|w| w.iter().sum::<f32>() / steps)
                    .collect());
            }
        };
        Ok(self.critic.value(&s, &a, &batch.goals)?)
    }

    /// One critic update on `batch`, with a' ~ pi_theta at s_{t+1} where the config asks.
    fn critic_step(
        &mut self,
        batch: &Batch,
        rng: &mut ChaCha8Rng,
        step: usize,
    ) -> Result<CriticMetrics, TrainError> {
        let mut critic_in = critic_batch(batch);
        if self.config.critic.next_action == NextActionSource::Policy {
            critic_in.next_actions =
                self.policy_actions(&critic_in.next_states, &critic_in.goals, rng)?;
        }
        let critic = self.critic.update(&critic_in, rng)?;
        if !critic.td_loss.is_finite() {
            return Err(TrainError::NonFinite { what: "critic loss", value: critic.td_loss, step });
        }
        Ok(critic)
    }

    /// `a' ~ pi_theta(. | s_{t+1}, g')` for the goal-chaining target (`critic.next_action =
    /// "policy"`, the paper's Algorithm 1): the first action of a plan that the planning network
    /// (the EMA) samples from each raw next state toward its raw relabelled goal. The paper does
    /// not say which value conditions `pi_theta` there; this uses the evaluation's target value
    /// `eval.target_v`, the one the planner acts with. One full sampling chain per iteration.
    fn policy_actions(
        &self,
        next_states: &[f32],
        goals: &[f32],
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<f32>, TrainError> {
        let shape = *self.diffusion.shape();
        let rows = next_states.len() / shape.obs_dim.max(1);
        let values = vec![self.config.eval.target_v; rows];
        let (mut states, mut goals) = (next_states.to_vec(), goals.to_vec());
        let x = ssd_plan::sample_plans(
            self.ema.model(),
            &self.diffusion,
            &self.normalizers,
            (&mut states, &mut goals, &values),
            (rng, self.config.train.data_parallel),
        )?;
        let (tokens, width) = (shape.tokens(), shape.token_dim());
        let mut actions: Vec<f32> = (0..rows)
            .flat_map(|r| x[r * tokens * width + shape.obs_dim..][..shape.action_dim].to_vec())
            .collect();
        self.normalizers.act.unnormalize(&mut actions);
        Ok(actions)
    }
}

fn step_metrics(step: usize, diffusion_loss: f32, c: CriticMetrics, value: &[f32]) -> StepMetrics {
    StepMetrics {
        step,
        diffusion_loss,
        critic_loss: c.td_loss,
        critic_penalty: c.penalty,
        q_mean: c.q_mean,
        target_mean: c.target_mean,
        value_mean: value.iter().sum::<f32>() / value.len().max(1) as f32,
        in_window: c.in_window,
    }
}

/// `(s_t, a_t)` of every window, row-major.
fn first_steps(batch: &Batch) -> (Vec<f32>, Vec<f32>) {
    let (obs, act) = dims(batch);
    let (mut s, mut a) = (Vec::new(), Vec::new());
    for b in 0..batch.batch_size {
        let row = b * batch.steps;
        s.extend_from_slice(&batch.observations[row * obs..(row + 1) * obs]);
        a.extend_from_slice(&batch.actions[row * act..(row + 1) * act]);
    }
    (s, a)
}

fn last_steps(batch: &Batch) -> (Vec<f32>, Vec<f32>) {
    let (obs, act) = dims(batch);
    let (mut s, mut a) = (Vec::new(), Vec::new());
    for b in 0..batch.batch_size {
        let row = b * batch.steps + batch.steps - 1;
        s.extend_from_slice(&batch.observations[row * obs..(row + 1) * obs]);
        a.extend_from_slice(&batch.actions[row * act..(row + 1) * act]);
    }
    (s, a)
}

fn dims(batch: &Batch) -> (usize, usize) {
    let rows = (batch.batch_size * batch.steps).max(1);
    (batch.observations.len() / rows, batch.actions.len() / rows)
}

/// The critic's view of a batch, in raw units: `(s_t, a_t, g')`, where the goal lies, and
/// `(s_{t+1}, a_{t+1})` for the goal-chaining target (the dataset's next action; with
/// `critic.next_action = "policy"`, [`Ssd::train_step`] replaces it by the model's). The naive max-over-k
/// target also gets `s_{t+1..=t+h}` and their actions.
pub fn critic_batch(batch: &Batch) -> CriticBatch {
    let (obs, act) = dims(batch);
    let (states, actions) = first_steps(batch);
    let mut b = CriticBatch {
        states,
        actions,
        goals: batch.goals.clone(),
        relabelled: batch.goal_step.iter().map(|&k| RelabelledGoal::from_goal_step(k)).collect(),
        ..CriticBatch::default()
    };
    for w in 0..batch.batch_size {
        let first = w * batch.steps;
        let next = first + 1;
        b.next_states.extend_from_slice(&batch.observations[next * obs..(next + 1) * obs]);
        b.next_actions.extend_from_slice(&batch.actions[next * act..(next + 1) * act]);
        let end = first + batch.steps;
        b.later_states.extend_from_slice(&batch.observations[next * obs..end * obs]);
        b.later_actions.extend_from_slice(&batch.actions[next * act..end * act]);
    }
    b
}

/// The diffusion model's inputs: normalised `[obs | act]` windows `[B, h + 1, obs + act]` and
/// the conditions (normalised first state and goal, the critic's value).
pub fn diffusion_inputs(
    batch: &Batch,
    value: &[f32],
    n: &Normalizers,
    device: &Device,
) -> Result<(Tensor<3>, Conditions), TrainError> {
    let (obs, act) = dims(batch);
    let rows = batch.batch_size * batch.steps;
    let (mut o, mut a) = (batch.observations.clone(), batch.actions.clone());
    n.obs.normalize(&mut o);
    n.act.normalize(&mut a);
    let mut x = Vec::with_capacity(rows * (obs + act));
    for r in 0..rows {
        x.extend_from_slice(&o[r * obs..(r + 1) * obs]);
        x.extend_from_slice(&a[r * act..(r + 1) * act]);
    }
    let mut goals = batch.goals.clone();
    n.goal.normalize(&mut goals);
    let first: Vec<f32> =
        (0..batch.batch_size).flat_map(|b| o[b * batch.steps * obs..][..obs].to_vec()).collect();
    let b = batch.batch_size;
    let x0 = Tensor::<3>::from_data(TensorData::new(x, [b, batch.steps, obs + act]), device);
    let tensor = |v: Vec<f32>, w: usize| Tensor::<2>::from_data(TensorData::new(v, [b, w]), device);
    let goal_dim = goals.len() / b.max(1);
    Ok((
        x0,
        Conditions {
            state: tensor(first, obs),
            goal: tensor(goals, goal_dim),
            value: tensor(value.to_vec(), 1),
        },
    ))
}

/// Hands the critic the dataset's normalisers as its input scaling where its config asks for
/// it (`critic.normalize_inputs`); a no-op otherwise.
pub fn scale_critic_inputs(
    critic: &mut Critic,
    normalizers: &Normalizers,
) -> Result<(), TrainError> {
    if !critic.config().normalize_inputs {
        return Ok(());
    }
    let columns = [&normalizers.obs, &normalizers.act, &normalizers.goal]
        .iter()
        .flat_map(|n| n.coefficients())
        .collect();
    Ok(critic.set_input_scaling(ssd_critic::InputScaling { columns })?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_value_condition_reads_the_first_or_the_last_step_of_each_window() {
        // Two windows of three steps, observation i * 10 + t (one dim), action -(i * 10 + t).
        let observations: Vec<f32> =
            (0..2).flat_map(|i| (0..3).map(move |t| (i * 10 + t) as f32)).collect();
        let actions = observations.iter().map(|x| -x).collect();
        let batch = Batch { batch_size: 2, steps: 3, observations, actions, ..Batch::default() };
        assert_eq!(first_steps(&batch), (vec![0.0, 10.0], vec![-0.0, -10.0]));
        assert_eq!(last_steps(&batch), (vec![2.0, 12.0], vec![-2.0, -12.0]));
    }
}
