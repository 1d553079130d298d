//! The DDPM of the paper (Section 2, equation 2; Ho et al. 2020): cosine noise schedule, epsilon
//! prediction, a weighted L2 loss, conditioning by inpainting, and ancestral sampling.
//!
//! Randomness (diffusion steps, noise) is drawn on the host from a caller-supplied generator, so a
//! seed gives the same numbers on every backend and thread count.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::error::ModelError;
use crate::unet::{ConditionPromptedUnet, TrajectoryShape};

/// Which time steps the action weight applies to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActionWeightSteps {
    /// Only the first step's action (Diffuser's intent, which the SSD authors inherit; the default).
    #[default]
    First,
    /// Every step's action.
    All,
}

/// The diffusion process and its loss and sampling options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiffusionConfig {
    /// Diffusion steps `N` (paper: 50).
    pub n_timesteps: usize,
    /// Loss weight of the action dimensions (paper: 1 for Maze2D, 10 for Fetch).
    pub action_weight: f32,
    /// Which steps' actions get `action_weight`.
    #[serde(default)]
    pub action_weight_steps: ActionWeightSteps,
    /// Leave the inpainted entries out of the loss (ours; the authors' code, like Diffuser, asks
    /// the network to predict noise that inpainting removed from its input).
    pub mask_inpainted_loss: bool,
    /// Also inpaint the goal into the last token's observation, at these observation dimensions
    /// starting from this offset (the authors' variant: `Some(0)` for Maze2D's xy); `None`
    /// inpaints only the first state (the paper).
    pub goal_inpaint_offset: Option<usize>,
    /// Scale of the initial noise `x_N` when sampling (DDPM: 1; authors: 0.5).
    pub init_noise_scale: f32,
    /// Scale of the noise added at each reverse step (DDPM: 1; authors: 0.5).
    pub step_noise_scale: f32,
    /// Clip the predicted `x_0` to [-1, 1] at each reverse step (the data is min-max normalised).
    pub clip_denoised: bool,
    /// What the network predicts: the noise (`epsilon`, the paper and the authors' code) or the
    /// clean trajectory (`sample`, Diffuser's Maze2D setting).
    #[serde(default)]
    pub prediction: Prediction,
    /// What the network's prompt tokens carry: the goal and the target value (SSD), or nothing
    /// (`none`: an unconditional model, the goal reaching the plan only by inpainting; Diffuser).
    #[serde(default)]
    pub prompts: Prompts,
    /// Classifier-free guidance (Ho and Salimans 2022; Decision Diffuser): in training the
    /// prompts of each row are zeroed with probability `drop_prob`; in sampling the network's
    /// output is `out_u + weight (out_c - out_u)`, `out_u` with zeroed prompts. `None`: plain
    /// conditioning (SSD).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guidance: Option<Guidance>,
}

/// Classifier-free guidance's two numbers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Guidance {
    /// Probability that a training row's prompts are zeroed (DD: 0.25).
    pub drop_prob: f32,
    /// Guidance weight `w` of the sampling (DD: 1.2; 1 is the conditional model alone).
    pub weight: f32,
}

/// Classifier guidance (Diffuser's guided reverse step, the SSD paper's guidance equation;
/// Diffuser-HER and Diffuser-AM): before each reverse step `n >= stop_below`, `steps` times
/// `x_n += scale * Sigma_n * grad J(x_n)`, the plan re-inpainted after each, `Sigma_n` the
/// posterior variance (or 1 without `scale_by_variance`) and `J` the caller's guide function.
/// The defaults are Diffuser's (`config/locomotion.py`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ClassifierGuide {
    /// Step size of each gradient step (Diffuser: 0.1).
    pub scale: f64,
    /// Gradient steps per reverse step (Diffuser: 2).
    pub steps: usize,
    /// No guidance at the diffusion steps below this (Diffuser's `t_stopgrad`: 2).
    pub stop_below: usize,
    /// Multiply the gradient by the posterior variance (Diffuser: true).
    pub scale_by_variance: bool,
}

impl Default for ClassifierGuide {
    fn default() -> Self {
        ClassifierGuide { scale: 0.1, steps: 2, stop_below: 2, scale_by_variance: true }
    }
}

/// What the prompt tokens of the Condition-Prompted-Unet carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Prompts {
    /// The goal and the target value (the paper).
    #[default]
    GoalAndValue,
    /// Zeros in their place, whatever the conditions say: the model is unconditional and sees
    /// the goal only where it is inpainted (Diffuser, Janner et al. 2022).
    None,
    /// The goal, and zeros for the value (ours, an ablation): a goal-conditioned behaviour
    /// model with no value to select by, the diffusion counterpart of GCSL.
    Goal,
}

/// The network's regression target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Prediction {
    /// The noise `epsilon` added to `x_0` (Ho et al. 2020).
    #[default]
    Epsilon,
    /// The clean trajectory `x_0` itself.
    Sample,
}

impl Default for DiffusionConfig {
    fn default() -> Self {
        DiffusionConfig {
            n_timesteps: 50,
            action_weight: 1.0,
            action_weight_steps: ActionWeightSteps::First,
            mask_inpainted_loss: true,
            goal_inpaint_offset: None,
            init_noise_scale: 1.0,
            step_noise_scale: 1.0,
            clip_denoised: true,
            prediction: Prediction::Epsilon,
            prompts: Prompts::GoalAndValue,
            guidance: None,
        }
    }
}

/// What a plan is conditioned on: the current state (inpainted at the first token), the goal
/// and the target value (the prompt tokens). All normalised like the trajectories.
#[derive(Debug, Clone)]
pub struct Conditions {
    /// Current states `[B, obs_dim]`.
    pub state: Tensor<2>,
    /// Goals `[B, goal_dim]`.
    pub goal: Tensor<2>,
    /// Target values `[B, 1]` (the critic's `Q(s_t, a_t, g)` in training, `v` when planning).
    pub value: Tensor<2>,
}

impl Conditions {
    /// Rows `start .. start + len` of every condition.
    pub fn rows(&self, start: usize, len: usize) -> Conditions {
        let rows = |t: &Tensor<2>| t.clone().narrow(0, start, len);
        Conditions { state: rows(&self.state), goal: rows(&self.goal), value: rows(&self.value) }
    }

    /// Builds conditions from host rows: `states` is `B * obs_dim` long, `goals` `B * goal_dim`,
    /// `values` `B`.
    pub fn from_rows(
        states: &[f32],
        goals: &[f32],
        values: &[f32],
        shape: &TrajectoryShape,
        device: &Device,
    ) -> Result<Self, ModelError> {
        let batch = values.len();
        if states.len() != batch * shape.obs_dim || goals.len() != batch * shape.goal_dim {
            return Err(ModelError::Shape(format!(
                "conditions for {batch} rows need {} state and {} goal numbers, got {} and {}",
                batch * shape.obs_dim,
                batch * shape.goal_dim,
                states.len(),
                goals.len()
            )));
        }
        let tensor = |data: &[f32], width: usize| {
            Tensor::<2>::from_data(TensorData::new(data.to_vec(), [batch, width]), device)
        };
        Ok(Conditions {
            state: tensor(states, shape.obs_dim),
            goal: tensor(goals, shape.goal_dim),
            value: tensor(values, 1),
        })
    }

    fn batch(&self) -> usize {
        self.state.dims()[0]
    }
}

/// The noise schedule's per-step constants, computed in f64 and stored as f32.
#[derive(Debug, Clone)]
pub struct NoiseSchedule {
    /// `beta_n`.
    pub betas: Vec<f64>,
    /// `alpha_bar_n = prod_{i <= n} (1 - beta_i)`.
    pub alphas_cumprod: Vec<f64>,
    posterior_variance: Vec<f64>,
    posterior_mean_coef1: Vec<f64>,
    posterior_mean_coef2: Vec<f64>,
}

impl NoiseSchedule {
    /// The cosine schedule of Nichol and Dhariwal (s = 0.008, betas clipped to 0.999):
    /// `alpha_bar(n) = f(n) / f(0)`, `f(n) = cos^2(((n / N) + s) / (1 + s) * pi / 2)`.
    pub fn cosine(n_timesteps: usize) -> Self {
        let s = 0.008;
        let f = |n: usize| {
            let x = (n as f64 / n_timesteps as f64 + s) / (1.0 + s) * std::f64::consts::FRAC_PI_2;
            x.cos().powi(2)
        };
        let betas: Vec<f64> =
            (0..n_timesteps).map(|n| (1.0 - f(n + 1) / f(n)).clamp(0.0, 0.999)).collect();
        Self::from_betas(betas)
    }

    fn from_betas(betas: Vec<f64>) -> Self {
        let mut alphas_cumprod = Vec::with_capacity(betas.len());
        let mut product = 1.0;
        for beta in &betas {
            product *= 1.0 - beta;
            alphas_cumprod.push(product);
        }
        let prev = |n: usize| if n == 0 { 1.0 } else { alphas_cumprod[n - 1] };
        let n = betas.len();
        let posterior_variance =
            (0..n).map(|i| betas[i] * (1.0 - prev(i)) / (1.0 - alphas_cumprod[i])).collect();
        let posterior_mean_coef1 =
            (0..n).map(|i| betas[i] * prev(i).sqrt() / (1.0 - alphas_cumprod[i])).collect();
        let posterior_mean_coef2 = (0..n)
            .map(|i| (1.0 - prev(i)) * (1.0 - betas[i]).sqrt() / (1.0 - alphas_cumprod[i]))
            .collect();
        NoiseSchedule {
            betas,
            alphas_cumprod,
            posterior_variance,
            posterior_mean_coef1,
            posterior_mean_coef2,
        }
    }

    /// Number of diffusion steps.
    pub fn len(&self) -> usize {
        self.betas.len()
    }

    /// Whether the schedule has no steps.
    pub fn is_empty(&self) -> bool {
        self.betas.is_empty()
    }
}

/// The DDPM over trajectories of one [`TrajectoryShape`].
#[derive(Debug, Clone)]
pub struct Diffusion {
    config: DiffusionConfig,
    shape: TrajectoryShape,
    schedule: NoiseSchedule,
    /// Per-entry loss weights `[T * D]`.
    loss_weights: Vec<f32>,
}

impl Diffusion {
    /// Builds the process, checking the options against the shape.
    pub fn new(config: DiffusionConfig, shape: TrajectoryShape) -> Result<Self, ModelError> {
        if config.n_timesteps == 0 {
            return Err(ModelError::InvalidConfig("diffusion.n_timesteps must be positive".into()));
        }
        if let Some(offset) = config.goal_inpaint_offset
            && offset + shape.goal_dim > shape.obs_dim
        {
            return Err(ModelError::InvalidConfig(format!(
                "diffusion.goal_inpaint_offset {offset} + goal_dim {} exceeds obs_dim {}",
                shape.goal_dim, shape.obs_dim
            )));
        }
        for (name, v) in [
            ("action_weight", config.action_weight),
            ("init_noise_scale", config.init_noise_scale),
            ("step_noise_scale", config.step_noise_scale),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ModelError::InvalidConfig(format!(
                    "diffusion.{name} must be finite and >= 0, got {v}"
                )));
            }
        }
        if let Some(g) = config.guidance {
            if config.prompts == Prompts::None {
                return Err(ModelError::InvalidConfig(
                    "diffusion.guidance needs prompts to guide by (diffusion.prompts = \"none\")"
                        .into(),
                ));
            }
            if !((0.0..1.0).contains(&g.drop_prob) && g.weight.is_finite() && g.weight >= 0.0) {
                return Err(ModelError::InvalidConfig(format!(
                    "diffusion.guidance needs drop_prob in [0, 1) and a finite weight >= 0, got \
                     {} and {}",
                    g.drop_prob, g.weight
                )));
            }
        }
        let loss_weights = loss_weights(&config, &shape);
        Ok(Diffusion {
            schedule: NoiseSchedule::cosine(config.n_timesteps),
            config,
            shape,
            loss_weights,
        })
    }

    /// The options.
    pub fn config(&self) -> &DiffusionConfig {
        &self.config
    }

    /// The trajectory shape.
    pub fn shape(&self) -> &TrajectoryShape {
        &self.shape
    }

    /// The noise schedule.
    pub fn schedule(&self) -> &NoiseSchedule {
        &self.schedule
    }

    /// The per-entry loss weights, `[h + 1, obs + act]` row-major.
    pub fn loss_weights(&self) -> &[f32] {
        &self.loss_weights
    }

    /// Sets the conditioned entries of `x [B, T, D]`: the first token's state, and the last
    /// token's goal dimensions when goal inpainting is on. The entries equal the conditions
    /// exactly.
    pub fn inpaint(&self, x: Tensor<3>, conditions: &Conditions) -> Tensor<3> {
        let [batch, tokens, _] = x.dims();
        let obs = self.shape.obs_dim;
        let mut x = x.slice_assign(
            [0..batch, 0..1, 0..obs],
            conditions.state.clone().unsqueeze_dim::<3>(1), // [B, 1, obs]
        );
        if let Some(offset) = self.config.goal_inpaint_offset {
            let goal = self.shape.goal_dim;
            x = x.slice_assign(
                [0..batch, tokens - 1..tokens, offset..offset + goal],
                conditions.goal.clone().unsqueeze_dim::<3>(1), // [B, 1, goal]
            );
        }
        x
    }

    /// The denoising loss for a batch of clean trajectories `x0 [B, T, D]` (normalised):
    /// `n ~ U{0..N-1}`, `eps ~ N(0, I)`, `x_n = sqrt(abar_n) x0 + sqrt(1 - abar_n) eps`,
    /// inpainted; loss = mean of `w * (eps_theta(x_n, n, g, v) - eps)^2`. Returns a scalar `[1]`.
    pub fn loss<R: Rng + ?Sized>(
        &self,
        model: &ConditionPromptedUnet,
        x0: Tensor<3>,
        conditions: &Conditions,
        rng: &mut R,
    ) -> Result<Tensor<1>, ModelError> {
        let [batch, tokens, width] = x0.dims();
        self.check_batch(batch, tokens, width, conditions)?;
        let (steps, noise) = self.draw_noise(rng, [batch, tokens, width], &x0.device());
        let keep = self.draw_keep(rng, batch, &x0.device());
        Ok(self.loss_given(model, x0, conditions, (&steps, noise), keep))
    }

    /// [`Diffusion::loss`] and the gradients of `model`'s parameters, with the batch cut into
    /// `shards` slices whose forward and backward passes run at once, each on its own thread
    /// with its share of rayon's threads (data parallelism over the cores: burn's CPU ops alone
    /// keep only part of the cores busy). The randomness is drawn for the whole batch first,
    /// exactly as [`Diffusion::loss`] draws it, and each slice's loss is weighted by its share of
    /// the rows, so the loss and gradients are the whole batch's up to rounding (not bit for
    /// bit: the sums run in another order). `shards = 1` is one ordinary pass. Returns the loss
    /// value and the gradients.
    pub fn loss_and_grads<R: Rng + ?Sized>(
        &self,
        model: &ConditionPromptedUnet,
        x0: Tensor<3>,
        conditions: &Conditions,
        rng: &mut R,
        shards: usize,
    ) -> Result<(f32, GradientsParams), ModelError> {
        let [batch, tokens, width] = x0.dims();
        self.check_batch(batch, tokens, width, conditions)?;
        let (steps, noise) = self.draw_noise(rng, [batch, tokens, width], &x0.device());
        let keep = self.draw_keep(rng, batch, &x0.device());
        let shards = shards.clamp(1, batch.max(1));
        if shards == 1 {
            let loss = self.loss_given(model, x0, conditions, (&steps, noise), keep);
            let value = loss.clone().detach().into_scalar::<f32>();
            return Ok((value, GradientsParams::from_grads(loss.backward(), model)));
        }
        let results = in_slices(batch, shards, |start, len| {
            let conditions = conditions.rows(start, len);
            // Each slice's graph gets its own leaves (the same parameters and ids): burn's
            // autodiff consumes a graph's leaves in its backward pass, so graphs running at once
            // must not share them.
            let model = model.clone().fork(&x0.device());
            let loss = self
                .loss_given(
                    &model,
                    x0.clone().narrow(0, start, len),
                    &conditions,
                    (&steps[start..start + len], noise.clone().narrow(0, start, len)),
                    keep.as_ref().map(|k| k.clone().narrow(0, start, len)),
                )
                .mul_scalar(len as f64 / batch as f64);
            let value = loss.clone().detach().into_scalar::<f32>();
            (value, GradientsParams::from_grads(loss.backward(), &model))
        })?;
        let mut total = 0.0;
        let mut sum: Option<GradientsParams> = None;
        for (value, grads) in results {
            total += value;
            sum = Some(match sum {
                None => grads,
                Some(mut acc) => {
                    model.visit(&mut AddGrads { into: &mut acc, from: grads });
                    acc
                }
            });
        }
        Ok((total, sum.expect("at least one shard")))
    }

    /// Per-row diffusion steps `n ~ U{0..N-1}` and `eps ~ N(0, I)` for a batch of `shape`, in
    /// that order from `rng`.
    fn draw_noise<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        [batch, tokens, width]: [usize; 3],
        device: &Device,
    ) -> (Vec<usize>, Tensor<3>) {
        let n_steps = self.schedule.len();
        let steps: Vec<usize> = (0..batch).map(|_| rng.random_range(0..n_steps)).collect();
        let noise = normal_tensor(rng, [batch, tokens, width], device); // [B, T, D]
        (steps, noise)
    }

    /// With guidance, each row's prompt mask `[B, 1]` (1 kept, 0 dropped), drawn after the
    /// noise; `None` without (nothing drawn).
    fn draw_keep<R: Rng + ?Sized>(
        &self,
        rng: &mut R,
        batch: usize,
        device: &Device,
    ) -> Option<Tensor<2>> {
        let g = self.config.guidance?;
        let keep: Vec<f32> =
            (0..batch).map(|_| if rng.random::<f32>() < g.drop_prob { 0.0 } else { 1.0 }).collect();
        Some(Tensor::<2>::from_data(TensorData::new(keep, [batch, 1]), device))
    }

    /// The loss of [`Diffusion::loss`] for given diffusion steps and noise, the prompts of the
    /// rows `keep` zeroes dropped.
    fn loss_given(
        &self,
        model: &ConditionPromptedUnet,
        x0: Tensor<3>,
        conditions: &Conditions,
        (steps, noise): (&[usize], Tensor<3>),
        keep: Option<Tensor<2>>,
    ) -> Tensor<1> {
        let [batch, tokens, width] = x0.dims();
        let device = x0.device();
        let column = |f: &dyn Fn(usize) -> f64| {
            let values: Vec<f32> = steps.iter().map(|&n| f(n) as f32).collect();
            Tensor::<3>::from_data(TensorData::new(values, [batch, 1, 1]), &device)
        };
        let abar = &self.schedule.alphas_cumprod;
        let signal = column(&|n| abar[n].sqrt()); // [B, 1, 1]
        let noise_scale = column(&|n| (1.0 - abar[n]).sqrt()); // [B, 1, 1]

        let x_noisy = x0.clone() * signal + noise.clone() * noise_scale; // [B, T, D]
        let x_noisy = self.inpaint(x_noisy, conditions);
        let timesteps = step_tensor(steps, &device); // [B]
        let (mut goal, mut value) = self.prompts(conditions);
        if let Some(keep) = keep {
            (goal, value) = (goal * keep.clone(), value * keep);
        }
        let predicted = model.forward(x_noisy, timesteps, goal, value);

        let weights = Tensor::<3>::from_data(
            TensorData::new(self.loss_weights.clone(), [1, tokens, width]),
            &device,
        ); // [1, T, D]
        let target = match self.config.prediction {
            Prediction::Epsilon => noise,
            Prediction::Sample => x0,
        };
        ((predicted - target).powi_scalar(2) * weights).mean()
    }

    /// Samples `B` plans `[B, T, D]` by ancestral DDPM (`B` = rows of `conditions`), inpainting
    /// the conditions before the first and after every reverse step. Call it with a model on a
    /// device without autodiff (e.g. the EMA model, or `model.valid()`).
    pub fn sample<R: Rng + ?Sized>(
        &self,
        model: &ConditionPromptedUnet,
        conditions: &Conditions,
        rng: &mut R,
    ) -> Result<Tensor<3>, ModelError> {
        self.sample_shifted(model, conditions, rng, |x, _| Ok(x))
    }

    /// [`Diffusion::sample`] with classifier guidance: `gradient(x_n)` is `grad J` at the
    /// normalised plans `x_n` `[B, T, D]`, the same shape. The noise is drawn as by
    /// [`Diffusion::sample`], so without a gradient (`scale = 0`) the plans are its plans.
    pub fn sample_guided<R: Rng + ?Sized, E: From<ModelError>>(
        &self,
        model: &ConditionPromptedUnet,
        conditions: &Conditions,
        rng: &mut R,
        guide: &ClassifierGuide,
        mut gradient: impl FnMut(Tensor<3>) -> Result<Tensor<3>, E>,
    ) -> Result<Tensor<3>, E> {
        let shift = |mut x: Tensor<3>, n: usize| {
            if n < guide.stop_below {
                return Ok(x);
            }
            let variance =
                if guide.scale_by_variance { self.schedule.posterior_variance[n] } else { 1.0 };
            for _ in 0..guide.steps {
                let grad = gradient(x.clone())?;
                x = self.inpaint(x + grad.mul_scalar(guide.scale * variance), conditions);
            }
            Ok(x)
        };
        self.sample_shifted(model, conditions, rng, shift)
    }

    /// The reverse chain from fresh noise with `shift` before each step.
    fn sample_shifted<R: Rng + ?Sized, E: From<ModelError>>(
        &self,
        model: &ConditionPromptedUnet,
        conditions: &Conditions,
        rng: &mut R,
        shift: impl FnMut(Tensor<3>, usize) -> Result<Tensor<3>, E>,
    ) -> Result<Tensor<3>, E> {
        let batch = conditions.batch();
        let (tokens, width) = (self.shape.tokens(), self.shape.token_dim());
        self.check_batch(batch, tokens, width, conditions)?;
        let device = conditions.state.device();
        let init = normal_tensor(rng, [batch, tokens, width], &device);
        let noise = |_| normal_tensor(rng, [batch, tokens, width], &device);
        self.sample_from(model, conditions, init, noise, shift)
    }

    /// [`Diffusion::sample`] with the batch cut into `slices` slices that are sampled at once,
    /// each on its own thread with its share of rayon's threads (data parallelism over the
    /// cores). The noise is drawn for the whole batch first, in [`Diffusion::sample`]'s order,
    /// so the plans are the same as one call's up to rounding. `slices = 1` is [`Diffusion::sample`].
    pub fn sample_sliced<R: Rng + ?Sized>(
        &self,
        model: &ConditionPromptedUnet,
        conditions: &Conditions,
        rng: &mut R,
        slices: usize,
    ) -> Result<Tensor<3>, ModelError> {
        let batch = conditions.batch();
        let slices = slices.clamp(1, batch.max(1));
        if slices == 1 {
            return self.sample(model, conditions, rng);
        }
        let (tokens, width) = (self.shape.tokens(), self.shape.token_dim());
        self.check_batch(batch, tokens, width, conditions)?;
        let device = conditions.state.device();
        let shape = [batch, tokens, width];
        let init = normal_tensor(rng, shape, &device);
        // Reverse steps N-1 .. 1 draw noise, in this order.
        let noises: Vec<Tensor<3>> =
            (1..self.schedule.len()).map(|_| normal_tensor(rng, shape, &device)).collect();
        let parts = in_slices(batch, slices, |start, len| {
            let mut noise = noises.iter();
            unguided(self.sample_from(
                model,
                &conditions.rows(start, len),
                init.clone().narrow(0, start, len),
                |_| noise.next().expect("one noise per reverse step").clone().narrow(0, start, len),
                |x, _| Ok(x),
            ))
        })?;
        Ok(Tensor::cat(parts, 0))
    }

    /// The reverse chain from `init` (unscaled standard noise), calling `noise(n)` for the
    /// standard noise of each reverse step `n > 0` and `shift(x_n, n)` before each (classifier
    /// guidance; the identity without).
    fn sample_from<E>(
        &self,
        model: &ConditionPromptedUnet,
        conditions: &Conditions,
        init: Tensor<3>,
        mut noise: impl FnMut(usize) -> Tensor<3>,
        mut shift: impl FnMut(Tensor<3>, usize) -> Result<Tensor<3>, E>,
    ) -> Result<Tensor<3>, E> {
        let batch = conditions.batch();
        let device = conditions.state.device();
        let s = &self.schedule;
        let mut x = init.mul_scalar(self.config.init_noise_scale);
        x = self.inpaint(x, conditions);
        for n in (0..s.len()).rev() {
            x = shift(x, n)?;
            let timesteps = step_tensor(&vec![n; batch], &device);
            let (goal, value) = self.prompts(conditions);
            let mut out = model.forward(x.clone(), timesteps.clone(), goal.clone(), value.clone());
            if let Some(g) = self.config.guidance {
                let free =
                    model.forward(x.clone(), timesteps, goal.zeros_like(), value.zeros_like());
                out = free.clone() + (out - free).mul_scalar(g.weight);
            }
            let mut x0 = match self.config.prediction {
                Prediction::Epsilon => {
                    // x0 = sqrt(1 / abar) x - sqrt(1 / abar - 1) eps
                    let abar = s.alphas_cumprod[n];
                    x.clone().mul_scalar((1.0 / abar).sqrt())
                        - out.mul_scalar((1.0 / abar - 1.0).sqrt())
                }
                Prediction::Sample => out,
            };
            if self.config.clip_denoised {
                x0 = x0.clamp(-1.0, 1.0);
            }
            let mean =
                x0.mul_scalar(s.posterior_mean_coef1[n]) + x.mul_scalar(s.posterior_mean_coef2[n]);
            x = if n > 0 {
                let std =
                    s.posterior_variance[n].max(1e-20).sqrt() * self.config.step_noise_scale as f64;
                mean + noise(n).mul_scalar(std)
            } else {
                mean
            };
            x = self.inpaint(x, conditions);
        }
        Ok(x)
    }

    /// The goal and value prompts the network sees: the conditions', or zeros of their shape
    /// where [`Prompts`] leaves them out.
    fn prompts(&self, conditions: &Conditions) -> (Tensor<2>, Tensor<2>) {
        let (goal, value) = (conditions.goal.clone(), conditions.value.clone());
        match self.config.prompts {
            Prompts::GoalAndValue => (goal, value),
            Prompts::None => (goal.zeros_like(), value.zeros_like()),
            Prompts::Goal => (goal, value.zeros_like()),
        }
    }

    fn check_batch(
        &self,
        batch: usize,
        tokens: usize,
        width: usize,
        conditions: &Conditions,
    ) -> Result<(), ModelError> {
        let s = &self.shape;
        let expected = [
            ("trajectories", vec![batch, tokens, width], vec![batch, s.tokens(), s.token_dim()]),
            ("state", conditions.state.dims().to_vec(), vec![batch, s.obs_dim]),
            ("goal", conditions.goal.dims().to_vec(), vec![batch, s.goal_dim]),
            ("value", conditions.value.dims().to_vec(), vec![batch, 1]),
        ];
        for (what, got, want) in expected {
            if got != want {
                return Err(ModelError::Shape(format!(
                    "{what} tensor has shape {got:?}, the model expects {want:?}"
                )));
            }
        }
        Ok(())
    }
}

/// The plans of a reverse chain whose `shift` cannot fail.
fn unguided(x: Result<Tensor<3>, std::convert::Infallible>) -> Tensor<3> {
    match x {
        Ok(x) => x,
        Err(never) => match never {},
    }
}

fn loss_weights(config: &DiffusionConfig, shape: &TrajectoryShape) -> Vec<f32> {
    let (tokens, width, obs) = (shape.tokens(), shape.token_dim(), shape.obs_dim);
    let mut w = vec![1.0f32; tokens * width];
    let action_steps = match config.action_weight_steps {
        ActionWeightSteps::First => 1,
        ActionWeightSteps::All => tokens,
    };
    for t in 0..action_steps {
        for d in obs..width {
            w[t * width + d] = config.action_weight;
        }
    }
    if config.mask_inpainted_loss {
        w[..obs].fill(0.0);
        if let Some(offset) = config.goal_inpaint_offset {
            for d in offset..offset + shape.goal_dim {
                w[(tokens - 1) * width + d] = 0.0;
            }
        }
    }
    w
}

/// `f(start, len)` for `slices` consecutive row ranges of a batch of `batch` rows, run at once,
/// each on its own thread inside a rayon pool of its share of the current pool's threads (so
/// that burn's parallel ops in one slice do not take the others' cores); results in row order.
/// The pools live for the process ([`slice_pools`]): a slice's thread keeps its allocator
/// heap and gemm's packing buffers warm from one call to the next.
fn in_slices<T: Send>(
    batch: usize,
    slices: usize,
    f: impl Fn(usize, usize) -> T + Sync,
) -> Result<Vec<T>, ModelError> {
    let threads = (rayon::current_num_threads() / slices).max(1);
    let pools = slice_pools(slices, threads)?;
    Ok(std::thread::scope(|scope| {
        let handles: Vec<_> = pools
            .iter()
            .enumerate()
            .map(|(k, pool)| {
                let (start, end) = (k * batch / slices, (k + 1) * batch / slices);
                let f = &f;
                scope.spawn(move || pool.install(|| f(start, end - start)))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic)))
            .collect()
    }))
}

/// `slices` rayon pools of `threads` threads each, built on first use and kept for the
/// process (one set per `(slices, threads)`): building them anew for every training step
/// started cold threads each time. Callers that share a set at once queue on its threads.
fn slice_pools(slices: usize, threads: usize) -> Result<Arc<Vec<rayon::ThreadPool>>, ModelError> {
    type Pools = HashMap<(usize, usize), Arc<Vec<rayon::ThreadPool>>>;
    static POOLS: OnceLock<Mutex<Pools>> = OnceLock::new();
    let mut pools = POOLS.get_or_init(Mutex::default).lock().unwrap_or_else(|e| e.into_inner());
    if let Some(set) = pools.get(&(slices, threads)) {
        return Ok(set.clone());
    }
    let set = (0..slices)
        .map(|_| rayon::ThreadPoolBuilder::new().num_threads(threads).build())
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| ModelError::InvalidConfig(format!("a data-parallel slice's threads: {e}")))?;
    let set = Arc::new(set);
    pools.insert((slices, threads), set.clone());
    Ok(set)
}

/// Adds the gradients `from` into `into`, parameter by parameter.
struct AddGrads<'a> {
    into: &'a mut GradientsParams,
    from: GradientsParams,
}

impl ModuleVisitor for AddGrads<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        let id = param.id;
        match (self.into.remove::<D>(id), self.from.remove::<D>(id)) {
            (Some(a), Some(b)) => self.into.register(id, a + b),
            (Some(g), None) | (None, Some(g)) => self.into.register(id, g),
            (None, None) => {}
        }
    }
}

fn normal_tensor<R: Rng + ?Sized>(rng: &mut R, shape: [usize; 3], device: &Device) -> Tensor<3> {
    let n = shape.iter().product();
    let values: Vec<f32> = (0..n).map(|_| rng.sample(StandardNormal)).collect();
    Tensor::from_data(TensorData::new(values, shape), device)
}

fn step_tensor(steps: &[usize], device: &Device) -> Tensor<1> {
    let values: Vec<f32> = steps.iter().map(|&n| n as f32).collect();
    Tensor::from_data(TensorData::new(values, [steps.len()]), device)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape() -> TrajectoryShape {
        TrajectoryShape { obs_dim: 4, action_dim: 2, goal_dim: 2, horizon: 3 }
    }

    #[test]
    fn the_cosine_schedule_goes_from_signal_to_noise() {
        let s = NoiseSchedule::cosine(50);
        assert_eq!(s.len(), 50);
        // abar_0 = f(1)/f(0) is close to 1, abar_{N-1} = f(N)/f(0) = cos^2(pi/2) = 0 (beta clipped).
        assert!(s.alphas_cumprod[0] > 0.998, "{}", s.alphas_cumprod[0]);
        assert!(s.alphas_cumprod[49] < 1e-3, "{}", s.alphas_cumprod[49]);
        assert!(s.betas.windows(2).all(|w| w[0] <= w[1]), "betas increase");
        assert!(s.betas.iter().all(|&b| b > 0.0 && b <= 0.999));
        // The posterior at n = 0 has no variance: x_{-1} is x0 itself.
        assert_eq!(s.posterior_variance[0], 0.0);
        assert!((s.posterior_mean_coef1[0] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn loss_weights_put_the_action_weight_on_actions() {
        let config = DiffusionConfig { action_weight: 10.0, ..Default::default() };
        let w = loss_weights(&config, &shape());
        // Token 0: the state is inpainted (weight 0), the action gets 10.
        assert_eq!(&w[0..6], &[0.0, 0.0, 0.0, 0.0, 10.0, 10.0]);
        // Token 1 onwards: 1 everywhere (first-step weighting).
        assert!(w[6..].iter().all(|&v| v == 1.0));

        let config = DiffusionConfig {
            action_weight: 10.0,
            action_weight_steps: ActionWeightSteps::All,
            mask_inpainted_loss: false,
            goal_inpaint_offset: Some(0),
            ..Default::default()
        };
        let w = loss_weights(&config, &shape());
        assert_eq!(&w[0..6], &[1.0, 1.0, 1.0, 1.0, 10.0, 10.0]);
        assert_eq!(&w[18..24], &[1.0, 1.0, 1.0, 1.0, 10.0, 10.0]);
    }

    #[test]
    fn bad_options_are_named() {
        let config = DiffusionConfig { goal_inpaint_offset: Some(3), ..Default::default() };
        let err = Diffusion::new(config, shape()).unwrap_err().to_string();
        assert!(err.contains("goal_inpaint_offset 3"), "{err}");
        let config = DiffusionConfig { step_noise_scale: f32::NAN, ..Default::default() };
        let err = Diffusion::new(config, shape()).unwrap_err().to_string();
        assert!(err.contains("step_noise_scale"), "{err}");
    }
}
