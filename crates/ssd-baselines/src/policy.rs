//! A deterministic goal-conditioned policy `pi(s, g)`: GoFAR's actor (`models.py`: `[s | g]` ->
//! 3 x 256 ReLU -> 4, tanh; Xavier-uniform weights, zero biases) with the running normalisers
//! it was trained with. As a [`PlanSource`] its plans are one action, so it runs in SSD's one
//! evaluation loop.

use std::borrow::Cow;

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssd_plan::{Plan, PlanError, PlanSource};

use crate::her::CLIP_OBS;
use crate::normalizer::RunningNormalizer;

/// The actor network.
#[derive(Module, Debug)]
pub struct Actor {
    layers: Vec<Linear>,
}

impl Actor {
    /// Layers of the given widths, Xavier-uniform weights (gain 1) drawn from `seed` and zero
    /// biases, so that a seed gives the same actor on every backend.
    pub fn new(widths: &[usize], seed: u64, device: &Device) -> Self {
        // Stream 7 of the seed: apart from the batches, which the sampler draws from stream 0.
        Actor { layers: xavier_layers(widths, seed, 7, device) }
    }

    /// `[B, obs + goal] -> [B, act]` in (-1, 1).
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        relu_mlp(&self.layers, x).tanh()
    }
}

/// Linear layers of the given widths with Xavier-uniform weights (gain 1) drawn from stream
/// `stream` of `seed`, and zero biases (GoFAR's `models.py` initialisation).
pub(crate) fn xavier_layers(
    widths: &[usize],
    seed: u64,
    stream: u64,
    device: &Device,
) -> Vec<Linear> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    widths
        .windows(2)
        .map(|w| {
            let (d_in, d_out) = (w[0], w[1]);
            let bound = (6.0 / (d_in + d_out) as f32).sqrt();
            let weight: Vec<f32> =
                (0..d_in * d_out).map(|_| rng.random_range(-bound..bound)).collect();
            let weight = TensorData::new(weight, [d_in, d_out]);
            Linear {
                weight: Param::from_tensor(Tensor::from_data(weight, device)),
                bias: Some(Param::from_tensor(Tensor::zeros([d_out], device))),
            }
        })
        .collect()
}

/// The layers in turn with ReLU between them, the last one linear.
pub(crate) fn relu_mlp(layers: &[Linear], mut x: Tensor<2>) -> Tensor<2> {
    let last = layers.len() - 1;
    for (i, layer) in layers.iter().enumerate() {
        x = layer.forward(x);
        if i < last {
            x = relu(x);
        }
    }
    x
}

/// A trained policy with its normalisers, ready to act.
#[derive(Debug, Clone)]
pub struct GoalPolicy {
    /// The actor, on a device without autodiff.
    pub actor: Actor,
    /// The observation normaliser.
    pub obs: RunningNormalizer,
    /// The goal normaliser.
    pub goal: RunningNormalizer,
    /// Observation size.
    pub obs_dim: usize,
    /// A goal that replaces every goal it is given, for a policy trained toward one goal only
    /// (IQL on D4RL's task): the policy then does not see the episode's goal.
    pub fixed_goal: Option<Vec<f32>>,
}

impl GoalPolicy {
    /// The actions `[n, 4]` of raw observation rows `[n, obs]` toward goal rows `[n, 3]`.
    pub fn act(&self, obs: &[f32], goals: &[f32]) -> Vec<f32> {
        let n = obs.len() / self.obs_dim.max(1);
        let clip = |x: &f32| x.clamp(-CLIP_OBS, CLIP_OBS);
        let goals: Cow<[f32]> = match &self.fixed_goal {
            Some(goal) => Cow::Owned(goal.repeat(n)),
            None => Cow::Borrowed(goals),
        };
        let (mut o, mut g): (Vec<f32>, Vec<f32>) =
            (obs.iter().map(clip).collect(), goals.iter().map(clip).collect());
        self.obs.normalize(&mut o);
        self.goal.normalize(&mut g);
        let gd = g.len() / n.max(1);
        let mut input = Vec::with_capacity(n * (self.obs_dim + gd));
        for i in 0..n {
            input.extend_from_slice(&o[i * self.obs_dim..(i + 1) * self.obs_dim]);
            input.extend_from_slice(&g[i * gd..(i + 1) * gd]);
        }
        let device = self.actor.devices().into_iter().next().expect("a module lives on a device");
        let x = Tensor::<2>::from_data(TensorData::new(input, [n, self.obs_dim + gd]), &device);
        self.actor.forward(x).into_data().try_to_vec::<f32>().expect("f32 actions")
    }
}

impl PlanSource for GoalPolicy {
    /// Each episode's plan is the policy's action (the target value is not a policy's input).
    fn plans(
        &self,
        states: &[Vec<f32>],
        goals: &[Vec<f32>],
        _target_v: f32,
        _rng: &mut ChaCha8Rng,
    ) -> Result<Vec<Plan>, PlanError> {
        if states.is_empty() {
            return Ok(Vec::new());
        }
        let actions = self.act(&states.concat(), &goals.concat());
        Ok(actions
            .chunks_exact(actions.len() / states.len())
            .map(|a| Plan { observations: Vec::new(), actions: a.to_vec() })
            .collect())
    }
}
