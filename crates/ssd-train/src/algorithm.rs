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
//!
//! Each iteration has a critic half (sample, critic step, the diffusion batch's values) and a
//! diffusion half (diffusion step, EMA). The critic half of iteration `i + 1` needs the critic of
//! iteration `i` and nothing of its diffusion half (unless `a' ~ pi_theta`), so by default it runs
//! on a thread of its own beside that diffusion half ([`Ssd::train_step`],
//! `train.critic_ahead`): the same numbers, bit for bit, in less time.

use burn::optim::{AdamConfig, ModuleOptimizer};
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
    /// The next iteration's critic half, where it ran ahead (never saved: a resumed run
    /// computes it again, to the same numbers).
    ahead: Option<CriticAhead>,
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
            model_optim: AdamConfig::new().init(),
            ema,
            critic,
            step: 0,
            diffusion: Diffusion::new(config.diffusion.clone(), shape)?,
            normalizers,
            config: config.clone(),
            device: device.clone(),
            ahead: None,
        })
    }

    /// The experiment this run trains.
    pub fn config(&self) -> &ExperimentConfig {
        &self.config
    }

    /// One iteration of Algorithm 1 on the sampler's batch number `self.step`.
    pub fn train_step(&mut self, sampler: &WindowSampler) -> Result<StepMetrics, TrainError> {
        let step = self.step + 1;

        // Sample x_{t:t+h} and g', train the critic on y(x, g'), and value the diffusion
        // model's batch: the iteration's critic half, done ahead during the previous
        // iteration's diffusion step where it could be (the same numbers).
        let phase = match self.ahead.take() {
            Some(Ok(phase)) if phase.step == step && phase.from == self.critic.steps() => phase,
            Some(Err(e)) => return Err(e),
            _ => {
                let policy = self.policy();
                critic_half(self.critic.clone(), &self.config, sampler, step, policy.as_ref())?
            }
        };
        let CriticHalf { critic: updated, metrics, batch, value, mut rng, .. } = phase;
        self.critic = updated;

        // Train the diffusion model on x conditioned on (g', Q(s_t, a_t, g')), then the EMA of
        // its weights; beside it, where that needs nothing of this step, the next critic half.
        let diffusion_loss = if self.runs_ahead() {
            let (critic, config) = (self.critic.clone(), self.config.clone());
            let (loss, next) = std::thread::scope(|s| {
                let next = s.spawn(move || critic_half(critic, &config, sampler, step + 1, None));
                let loss = self.diffusion_step(&batch, &value, &mut rng, step);
                (loss, next.join().expect("the critic half does not panic"))
            });
            self.ahead = Some(next);
            loss?
        } else {
            self.diffusion_step(&batch, &value, &mut rng, step)?
        };
        self.step = step;
        Ok(step_metrics(step, diffusion_loss, metrics, &value))
    }

    /// Whether the next iteration's critic half may run beside this one's diffusion step: it
    /// trains a critic (not Diffuser) whose target takes the dataset's next action, not the
    /// model's, and `train.critic_ahead` allows it.
    fn runs_ahead(&self) -> bool {
        let critic = &self.config.critic;
        self.config.train.critic_ahead
            && critic.updates_per_step > 0
            && critic.next_action == NextActionSource::Dataset
    }

    /// The planning network that samples `a' ~ pi_theta` for the critic's target, where the
    /// config asks for it (`critic.next_action = "policy"`).
    fn policy(&self) -> Option<Policy<'_>> {
        (self.config.critic.next_action == NextActionSource::Policy).then(|| Policy {
            model: self.ema.model(),
            diffusion: &self.diffusion,
            normalizers: &self.normalizers,
            target_v: self.config.eval.target_v,
            data_parallel: self.config.train.data_parallel,
        })
    }

    /// The diffusion step on `batch` conditioned on `value`, then the EMA; its loss.
    fn diffusion_step(
        &mut self,
        batch: &Batch,
        value: &[f32],
        rng: &mut ChaCha8Rng,
        step: usize,
    ) -> Result<f32, TrainError> {
        let train_device = self.device.clone().autodiff();
        let (x0, conditions) = diffusion_inputs(batch, value, &self.normalizers, &train_device)?;
        let (diffusion_loss, grads) = self.diffusion.loss_and_grads(
            &self.model,
            x0,
            &conditions,
            rng,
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
        self.ema.update(step, &self.model);
        Ok(diffusion_loss)
    }
}

/// The critic half of iteration `step` of Algorithm 1, done: the critic after its update(s)
/// and what they measured, the diffusion model's batch and its conditioning values, and the
/// iteration's random stream where the critic left it.
struct CriticHalf {
    /// The iteration (counted from 1).
    step: usize,
    /// The critic's update count it started from.
    from: usize,
    critic: Critic,
    metrics: CriticMetrics,
    batch: Batch,
    value: Vec<f32>,
    rng: ChaCha8Rng,
}

/// What an iteration's critic half hands on, or why it failed (surfaced at that iteration).
type CriticAhead = Result<CriticHalf, TrainError>;

/// Iteration `step`'s critic half from `critic`: the critic's update(s) on the sampler's
/// batch (with `critic.updates_per_step = n`, first `n - 1` updates on batches of their own;
/// with `a' ~ pi_theta` from `policy` where the config asks), then the diffusion model's batch
/// (the critic's, the paper's; or one of its own with the authors' goals) and its values.
fn critic_half(
    mut critic: Critic,
    config: &ExperimentConfig,
    sampler: &WindowSampler,
    step: usize,
    policy: Option<&Policy<'_>>,
) -> Result<CriticHalf, TrainError> {
    let mut rng = ChaCha8Rng::seed_from_u64(config.train.seed);
    rng.set_stream(step as u64);
    let from = critic.steps();
    let batch = sampler.sample(step as u64 - 1);
    let n = config.critic.updates_per_step;
    for index in critic_batch_indices(step - 1, n).take(n.saturating_sub(1)) {
        critic_step(&mut critic, &sampler.sample(index), policy, &mut rng, step)?;
    }
    let metrics = match n {
        0 => CriticMetrics::default(),
        _ => critic_step(&mut critic, &batch, policy, &mut rng, step)?,
    };
    let batch = match sampler.config().diffusion_goals {
        DiffusionGoals::Relabelled => batch,
        DiffusionGoals::LastAndDesired
        | DiffusionGoals::InWindowAndDesired
        | DiffusionGoals::Last => sampler.sample_diffusion(step as u64 - 1),
    };
    // Without a critic (diffusion.prompts = "none", checked) the model takes no value.
    let value = match n {
        0 => vec![0.0; batch.batch_size],
        _ => condition_values(&critic, config.train.condition_value, &batch)?,
    };
    Ok(CriticHalf { step, from, critic, metrics, batch, value, rng })
}

/// The value each window of `batch` conditions the diffusion model on: `min(Q1, Q2)` at its
/// goal, of the step(s) `which` names.
fn condition_values(
    critic: &Critic,
    which: ConditionValue,
    batch: &Batch,
) -> Result<Vec<f32>, TrainError> {
    let (s, a) = match which {
        ConditionValue::FirstStep => first_steps(batch),
        ConditionValue::LastStep => last_steps(batch),
        ConditionValue::WindowMean => {
            let goal_dim = batch.goals.len() / batch.batch_size.max(1);
            let goals: Vec<f32> = batch
                .goals
                .chunks_exact(goal_dim.max(1))
                .flat_map(|g| std::iter::repeat_n(g, batch.steps).flatten().copied())
                .collect();
            let q = critic.value(&batch.observations, &batch.actions, &goals)?;
            let steps = batch.steps as f32;
            return Ok(q
                .chunks_exact(batch.steps)
                .map(|w| w.iter().sum::<f32>() / steps)
                .collect());
        }
    };
    Ok(critic.value(&s, &a, &batch.goals)?)
}

/// One critic update on `batch`, with a' ~ pi_theta at s_{t+1} where `policy` is given.
fn critic_step(
    critic: &mut Critic,
    batch: &Batch,
    policy: Option<&Policy<'_>>,
    rng: &mut ChaCha8Rng,
    step: usize,
) -> Result<CriticMetrics, TrainError> {
    let mut critic_in = critic_batch(batch);
    if let Some(policy) = policy {
        critic_in.next_actions = policy.actions(&critic_in.next_states, &critic_in.goals, rng)?;
    }
    let metrics = critic.update(&critic_in, rng)?;
    if !metrics.td_loss.is_finite() {
        return Err(TrainError::NonFinite { what: "critic loss", value: metrics.td_loss, step });
    }
    Ok(metrics)
}

/// `pi_theta`, the planning network (the EMA), as the critic's target samples it.
struct Policy<'a> {
    model: &'a ConditionPromptedUnet,
    diffusion: &'a Diffusion,
    normalizers: &'a Normalizers,
    target_v: f32,
    data_parallel: usize,
}

impl Policy<'_> {
    /// `a' ~ pi_theta(. | s_{t+1}, g')` for the goal-chaining target (`critic.next_action =
    /// "policy"`, the paper's Algorithm 1): the first action of a plan that the planning
    /// network samples from each raw next state toward its raw relabelled goal. The paper does
    /// not say which value conditions `pi_theta` there; this uses the evaluation's target value
    /// `eval.target_v`, the one the planner acts with. One full sampling chain per iteration.
    fn actions(
        &self,
        next_states: &[f32],
        goals: &[f32],
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<f32>, TrainError> {
        let shape = *self.diffusion.shape();
        let rows = next_states.len() / shape.obs_dim.max(1);
        let values = vec![self.target_v; rows];
        let (mut states, mut goals) = (next_states.to_vec(), goals.to_vec());
        let x = ssd_plan::sample_plans(
            self.model,
            self.diffusion,
            self.normalizers,
            (&mut states, &mut goals, &values),
            (rng, self.data_parallel),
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
