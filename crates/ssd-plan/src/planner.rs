//! The planner: sub-trajectories sampled by the diffusion model from the current state toward a
//! goal at a target value, and, with several candidates per episode, the one the critic values
//! most.

use rand_chacha::ChaCha8Rng;
use ssd_critic::Critic;
use ssd_data::{Normalizer, Normalizers};
use ssd_model::{ClassifierGuide, ConditionPromptedUnet, Conditions, Diffusion, TrajectoryShape};

use crate::error::PlanError;

/// What plans: a planning network (on a device without autodiff, usually the EMA weights), its
/// diffusion process and normalisers, and optionally a critic that picks the best of several
/// candidate plans or guides the sampling. Borrowed, so that a trainer evaluates its own networks
/// without copies.
#[derive(Clone, Copy)]
pub struct Planner<'a> {
    model: &'a ConditionPromptedUnet,
    diffusion: &'a Diffusion,
    normalizers: &'a Normalizers,
    critic: Option<&'a Critic>,
    candidates: usize,
    choice_step: Option<usize>,
    slices: usize,
    guide: Option<(ClassifierGuide, &'a Critic)>,
}

impl<'a> Planner<'a> {
    /// One plan per replanning (the paper), each batched call sampled at once.
    pub fn new(
        model: &'a ConditionPromptedUnet,
        diffusion: &'a Diffusion,
        normalizers: &'a Normalizers,
    ) -> Self {
        let (critic, guide) = (None, None);
        let (candidates, choice_step, slices) = (1, None, 1);
        Planner { model, diffusion, normalizers, critic, candidates, choice_step, slices, guide }
    }

    /// `candidates` plans per replanning, the episode following the one whose last step
    /// `(s_h, a_h)` the critic values most toward the goal (ours; 1 = the paper). More than
    /// one needs a critic.
    pub fn with_candidates(
        self,
        candidates: usize,
        critic: Option<&'a Critic>,
    ) -> Result<Self, PlanError> {
        let candidates = candidates.max(1);
        if candidates > 1 && critic.is_none() {
            return Err(PlanError::NeedsCritic { candidates });
        }
        Ok(Planner { critic, candidates, ..self })
    }

    /// The critic chooses among the candidates by its value of their step `step` (`0..=h`;
    /// `None` or beyond the plan: the last step `h`, where the goal is inpainted if the model
    /// inpaints one). Ours: where a plan is followed for `R` steps before the next, step `R` is
    /// the state it leaves the episode in.
    pub fn with_choice_step(self, step: Option<usize>) -> Self {
        Planner { choice_step: step, ..self }
    }

    /// Each batched sampling call cut into `slices` data-parallel slices (1: none).
    pub fn with_slices(self, slices: usize) -> Self {
        Planner { slices: slices.max(1), ..self }
    }

    /// Plans sampled with classifier guidance by `critic` (Diffuser-HER, Diffuser-AM): the guide
    /// function `J` of a plan is the sum over its tokens of `min(Q1, Q2)(s_t, a_t, g)` toward the
    /// episode's goal (ours: the SSD paper does not say how `J` is built from `Q`). A guided
    /// sampling call is not cut into slices.
    pub fn with_guide(self, guide: ClassifierGuide, critic: &'a Critic) -> Self {
        Planner { guide: Some((guide, critic)), ..self }
    }

    /// Plans sampled per replanning.
    pub fn candidates(&self) -> usize {
        self.candidates
    }

    /// The shape of a plan.
    pub fn shape(&self) -> TrajectoryShape {
        *self.diffusion.shape()
    }

    /// The planning network, its diffusion process and normalisers.
    pub fn parts(&self) -> (&'a ConditionPromptedUnet, &'a Diffusion, &'a Normalizers) {
        (self.model, self.diffusion, self.normalizers)
    }

    /// Plans `[B, h + 1, obs + act]` (normalised, row-major) for the raw `states` and `goals`
    /// rows (normalised in place) and target `values`, from one batched sampling call.
    pub fn sample(
        &self,
        (states, goals, values): (&mut [f32], &mut [f32], &[f32]),
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<f32>, PlanError> {
        if let Some(guide) = self.guide {
            return self.sample_guided((states, goals, values), rng, guide);
        }
        sample_plans(
            self.model,
            self.diffusion,
            self.normalizers,
            (states, goals, values),
            (rng, self.slices),
        )
    }

    /// [`Planner::sample`] guided by `critic`.
    fn sample_guided(
        &self,
        (states, goals, values): (&mut [f32], &mut [f32], &[f32]),
        rng: &mut ChaCha8Rng,
        (guide, critic): (ClassifierGuide, &Critic),
    ) -> Result<Vec<f32>, PlanError> {
        let raw_goals = goals.to_vec();
        self.normalizers.obs.normalize(states);
        self.normalizers.goal.normalize(goals);
        let device = model_device(self.model);
        let shape = self.shape();
        let conditions = Conditions::from_rows(states, goals, values, &shape, &device)?;
        let gradient = |x| guide_gradient(x, &raw_goals, (self.normalizers, &shape), critic);
        let x = self.diffusion.sample_guided(self.model, &conditions, rng, &guide, gradient)?;
        x.into_data().try_to_vec::<f32>().map_err(|e| PlanError::Tensor(format!("{e:?}")))
    }

    /// For each of `goals.len()` episodes whose `candidates` plans are consecutive rows of the
    /// sampled `x`, the row of the plan it follows: the first, or the one the critic values
    /// most at its last step.
    pub fn choose(&self, x: &[f32], goals: &[Vec<f32>]) -> Result<Vec<usize>, PlanError> {
        let k = self.candidates;
        match self.critic {
            Some(critic) if k > 1 => {
                let shape = self.shape();
                let step = self.choice_step.unwrap_or(shape.horizon).min(shape.horizon);
                choose_by_critic(x, goals, (k, step), self.normalizers, &shape, critic)
            }
            _ => Ok((0..goals.len()).map(|row| row * k).collect()),
        }
    }

    /// The observations of plan `row` of the sampled `x`, unnormalised: `h + 1` rows of
    /// `obs_dim`, the first the inpainted current state.
    pub fn observations(&self, x: &[f32], row: usize) -> Vec<f32> {
        let shape = self.shape();
        let (tokens, width) = (shape.tokens(), shape.token_dim());
        let mut obs: Vec<f32> = (0..tokens)
            .flat_map(|t| x[(row * tokens + t) * width..][..shape.obs_dim].to_vec())
            .collect();
        self.normalizers.obs.unnormalize(&mut obs);
        obs
    }

    /// The actions of plan `row` of the sampled `x`, unnormalised: `h + 1` rows of `act_dim`.
    pub fn actions(&self, x: &[f32], row: usize) -> Vec<f32> {
        let shape = self.shape();
        let (tokens, width) = (shape.tokens(), shape.token_dim());
        let mut actions: Vec<f32> = (0..tokens)
            .flat_map(|t| {
                x[(row * tokens + t) * width + shape.obs_dim..][..shape.action_dim].to_vec()
            })
            .collect();
        self.normalizers.act.unnormalize(&mut actions);
        actions
    }
}

/// [`Planner::sample`] without a planner: plans for raw `states` and `goals` (normalised in
/// place) at target `values`, one batched call cut into `slices` data-parallel slices. The
/// trainer samples the paper's `a' ~ pi_theta` with it.
pub fn sample_plans(
    model: &ConditionPromptedUnet,
    diffusion: &Diffusion,
    normalizers: &Normalizers,
    (states, goals, values): (&mut [f32], &mut [f32], &[f32]),
    (rng, slices): (&mut ChaCha8Rng, usize),
) -> Result<Vec<f32>, PlanError> {
    normalizers.obs.normalize(states);
    normalizers.goal.normalize(goals);
    let device = model_device(model);
    let conditions = Conditions::from_rows(states, goals, values, diffusion.shape(), &device)?;
    let x = diffusion.sample_sliced(model, &conditions, rng, slices)?;
    x.into_data().try_to_vec::<f32>().map_err(|e| PlanError::Tensor(format!("{e:?}")))
}

/// The gradient of the guide function `J(x) = sum_t min(Q1, Q2)(s_t, a_t, g)` at the normalised
/// plans `x` `[B, T, D]`, each plan toward its raw goal in `goals` (`[B, G]`), with respect to
/// the normalised entries.
fn guide_gradient(
    x: burn::tensor::Tensor<3>,
    goals: &[f32],
    (normalizers, shape): (&Normalizers, &TrajectoryShape),
    critic: &Critic,
) -> Result<burn::tensor::Tensor<3>, PlanError> {
    let (device, dims) = (x.device(), x.dims());
    let data =
        x.into_data().try_to_vec::<f32>().map_err(|e| PlanError::Tensor(format!("{e:?}")))?;
    let (tokens, width, obs_dim) = (shape.tokens(), shape.token_dim(), shape.obs_dim);
    let (mut s, mut a, mut g) = (Vec::new(), Vec::new(), Vec::new());
    for (row, token) in data.chunks_exact(width).enumerate() {
        s.extend_from_slice(&token[..obs_dim]);
        a.extend_from_slice(&token[obs_dim..]);
        g.extend_from_slice(&goals[row / tokens * shape.goal_dim..][..shape.goal_dim]);
    }
    normalizers.obs.unnormalize(&mut s);
    normalizers.act.unnormalize(&mut a);
    let ssd_critic::ValueGradient { states: ds, actions: da, .. } =
        critic.value_gradient(&s, &a, &g)?;
    // The raw entries are affine in the normalised ones: d raw / d normalised = 1 / scale.
    let slopes = |n: &Normalizer| -> Vec<f32> {
        n.coefficients().iter().map(|&(_, k, _)| if k > 0.0 { 1.0 / k } else { 0.0 }).collect()
    };
    let (obs_slope, act_slope) = (slopes(&normalizers.obs), slopes(&normalizers.act));
    let act_dim = width - obs_dim;
    let mut grad = Vec::with_capacity(data.len());
    for (ds, da) in ds.chunks_exact(obs_dim).zip(da.chunks_exact(act_dim)) {
        grad.extend(ds.iter().zip(&obs_slope).map(|(d, k)| d * k));
        grad.extend(da.iter().zip(&act_slope).map(|(d, k)| d * k));
    }
    let data = burn::tensor::TensorData::new(grad, dims);
    Ok(burn::tensor::Tensor::<3>::from_data(data, &device))
}

/// For each episode (whose `k` candidate plans are consecutive rows of the sampled, normalised
/// `x`, its raw goal in `goals`), the row of the candidate whose step `step` `(s_t, a_t)` has
/// the highest critic value toward the goal.
fn choose_by_critic(
    x: &[f32],
    goals: &[Vec<f32>],
    (k, step): (usize, usize),
    normalizers: &Normalizers,
    shape: &TrajectoryShape,
    critic: &Critic,
) -> Result<Vec<usize>, PlanError> {
    let (tokens, width, obs_dim) = (shape.tokens(), shape.token_dim(), shape.obs_dim);
    let rows = goals.len() * k;
    let (mut s, mut a, mut g) = (Vec::new(), Vec::new(), Vec::new());
    for row in 0..rows {
        let token = &x[(row * tokens + step) * width..][..width];
        s.extend_from_slice(&token[..obs_dim]);
        a.extend_from_slice(&token[obs_dim..]);
        g.extend_from_slice(&goals[row / k]);
    }
    normalizers.obs.unnormalize(&mut s);
    normalizers.act.unnormalize(&mut a);
    let q = critic.value(&s, &a, &g)?;
    Ok((0..goals.len())
        .map(|e| (e * k..(e + 1) * k).max_by(|&p, &r| q[p].total_cmp(&q[r])).expect("k >= 1"))
        .collect())
}

fn model_device(model: &ConditionPromptedUnet) -> burn::tensor::Device {
    use burn::module::Module;
    model.devices().into_iter().next().expect("a model lives on a device")
}

#[cfg(test)]
mod tests {
    use super::*;
    use ssd_critic::{CriticConfig, CriticDims};
    use ssd_data::Normalizer;

    /// A small random critic, Maze2D's plan shape with `horizon`, min-max normalisers on [-2, 2].
    fn fixture(horizon: usize) -> (Critic, TrajectoryShape, Normalizers) {
        let device = ssd_model::BackendKind::Flex.device().unwrap();
        let dims = CriticDims { state_dim: 4, action_dim: 2, goal_dim: 2 };
        let config = CriticConfig { hidden: vec![16], ..CriticConfig::default() };
        let critic = Critic::new(config, dims, 7, &device).unwrap();
        let shape = TrajectoryShape { obs_dim: 4, action_dim: 2, goal_dim: 2, horizon };
        let minmax = |dim: usize| Normalizer::MinMax { min: vec![-2.0; dim], max: vec![2.0; dim] };
        (critic, shape, Normalizers { obs: minmax(4), act: minmax(2), goal: minmax(2) })
    }

    #[test]
    fn the_critic_picks_the_best_step_t_of_each_episode_by_default_the_last() {
        let (critic, shape, n) = fixture(3);
        // Two episodes with three candidates each, in normalised units.
        let (k, tokens, width) = (3, shape.tokens(), shape.token_dim());
        let goals = vec![vec![1.0, 0.5], vec![-1.0, 1.5]];
        let x: Vec<f32> = (0..goals.len() * k * tokens * width)
            .map(|i| ((i * 37 % 19) as f32 / 9.5) - 1.0)
            .collect();
        // The best candidate by the values computed directly from the raw steps t.
        let best_at = |t: usize| -> Vec<usize> {
            let q: Vec<f32> = (0..goals.len() * k)
                .map(|row| {
                    let token = &x[(row * tokens + t) * width..][..width];
                    let (mut s, mut a) = (token[..4].to_vec(), token[4..].to_vec());
                    n.obs.unnormalize(&mut s);
                    n.act.unnormalize(&mut a);
                    critic.value(&s, &a, &goals[row / k]).unwrap()[0]
                })
                .collect();
            (0..goals.len())
                .map(|e| (e * k..(e + 1) * k).max_by(|&p, &r| q[p].total_cmp(&q[r])).unwrap())
                .collect()
        };
        let mut choices = Vec::new();
        for t in 0..tokens {
            let chosen = choose_by_critic(&x, &goals, (k, t), &n, &shape, &critic).unwrap();
            assert_eq!(chosen, best_at(t), "step {t}");
            choices.push(chosen);
        }
        assert!(choices.iter().any(|c| c != &choices[0]), "the steps choose differently");
        // The planner values the last step unless told otherwise.
        let device = ssd_model::BackendKind::Flex.device().unwrap();
        let model = ssd_model::UnetPreset::Tiny.config().init(&shape, &device).unwrap();
        let diffusion = Diffusion::new(ssd_model::DiffusionConfig::default(), shape).unwrap();
        let planner = Planner::new(&model, &diffusion, &n).with_candidates(k, Some(&critic));
        let planner = planner.unwrap();
        assert_eq!(planner.choose(&x, &goals).unwrap(), best_at(3));
        assert_eq!(planner.with_choice_step(Some(1)).choose(&x, &goals).unwrap(), best_at(1));
        assert_eq!(planner.with_choice_step(Some(9)).choose(&x, &goals).unwrap(), best_at(3));
    }

    #[test]
    fn the_guide_gradient_is_the_critics_in_normalised_units() {
        let (critic, shape, n) = fixture(2);
        let device = ssd_model::BackendKind::Flex.device().unwrap();
        let (tokens, width) = (shape.tokens(), shape.token_dim());
        let goals = vec![1.0, 0.5, -1.0, 1.5];
        let x: Vec<f32> =
            (0..2 * tokens * width).map(|i| ((i * 37 % 19) as f32 / 9.5) - 1.0).collect();
        let j = |x: &[f32]| -> f32 {
            (0..2 * tokens)
                .map(|row| {
                    let token = &x[row * width..][..width];
                    let (mut s, mut a) = (token[..4].to_vec(), token[4..].to_vec());
                    n.obs.unnormalize(&mut s);
                    n.act.unnormalize(&mut a);
                    let g = &goals[row / tokens * 2..][..2];
                    critic.value(&s, &a, g).unwrap()[0]
                })
                .sum()
        };
        let tensor = |x: &[f32]| {
            let data = burn::tensor::TensorData::new(x.to_vec(), [2, tokens, width]);
            burn::tensor::Tensor::<3>::from_data(data, &device)
        };
        let grad = guide_gradient(tensor(&x), &goals, (&n, &shape), &critic).unwrap();
        let grad = grad.into_data().try_to_vec::<f32>().unwrap();
        let eps = 1e-2;
        for i in [0, 5, 9, 17, 30, 35] {
            let mut moved = x.clone();
            moved[i] += eps;
            let fd = (j(&moved) - j(&x)) / eps;
            assert!((fd - grad[i]).abs() < 2e-2 + 0.1 * fd.abs(), "entry {i}: {fd} vs {}", grad[i]);
        }
    }
}
