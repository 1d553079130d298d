//! GoFAR (Ma et al. 2022, goal-conditioned f-advantage regression) as its authors' framework
//! runs it (`gofar_agent.py`, `discriminator.py`, method `gofar`, chi-square): no hindsight
//! relabelling (`p = 0`), and
//!
//! - a discriminator `D(x, g)` (`[x | g]` -> 3 x 256 tanh -> 1 logit, Adam 5e-4) telling goals
//!   `(g, g)` from achieved goals `(ag_t, g)`: binary cross-entropy plus
//!   `0.01 (||grad_x D(x_mix)|| - 1)^2`, `x_mix` a random mix of the two; `target_every` steps on
//!   batches of their own at the start of each cycle;
//! - its logit as the reward `r(ag_t, g)`, and a value `V(s, g)` trained on the chi-square dual,
//!   `e = r + gamma V'(s', g) - V(s, g)`, `L_V = (1 - gamma) mean V(s_0, g) + mean (e + 1)^2`,
//!   `s_0` the first state of the row's episode;
//! - the regression weighted by `w = max(0, e + 1)`: `L_pi = mean(w (pi(s, g) - a)^2)`; the
//!   actor's step, then the value's.

use burn::module::Module;
use burn::nn::Linear;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::activation::{relu, softplus};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssd_data::FETCH_GOAL_DIM;

use crate::error::BaselineError;
use crate::learner::{Batch, Learner, Losses, QNet};
use crate::policy::xavier_layers;

/// The discriminator network: tanh hidden layers, one logit.
#[derive(Module, Debug)]
pub struct Discriminator {
    layers: Vec<Linear>,
}

impl Discriminator {
    /// Layers of the given widths (input `2 * goal`), Xavier-uniform weights from stream 9 of
    /// `seed`, zero biases.
    pub fn new(widths: &[usize], seed: u64, device: &Device) -> Self {
        Discriminator { layers: xavier_layers(widths, seed, 9, device) }
    }

    /// The logits `[B, 1]` of `[B, 2 * goal]` rows, and the hidden activations.
    fn forward_with_hidden(&self, mut x: Tensor<2>) -> (Tensor<2>, Vec<Tensor<2>>) {
        let last = self.layers.len() - 1;
        let mut hidden = Vec::with_capacity(last);
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i < last {
                x = x.tanh();
                hidden.push(x.clone());
            }
        }
        (x, hidden)
    }

    /// The logits `[B, 1]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.forward_with_hidden(x).0
    }

    /// `grad_x D(x)` `[B, 2 * goal]`, written out by the chain rule (so that it stays
    /// differentiable in the weights without a second backward pass):
    /// `W_1 diag(1 - h_1^2) W_2 ... diag(1 - h_n^2) w_out`.
    pub fn input_gradient(&self, x: Tensor<2>) -> Tensor<2> {
        let (logits, hidden) = self.forward_with_hidden(x);
        let rows = logits.dims()[0];
        let out = self.layers.last().expect("at least one layer").weight.val(); // [d, 1]
        let mut g = out.transpose().expand([rows, hidden.last().map_or(0, |h| h.dims()[1])]);
        for (i, h) in hidden.iter().enumerate().rev() {
            g = g * (h.clone().powi_scalar(2).neg().add_scalar(1.0));
            g = g.matmul(self.layers[i].weight.val().transpose());
        }
        g
    }
}

/// GoFAR's networks besides the actor: the value, its target, the discriminator.
pub(crate) struct Nets {
    pub value: QNet,
    pub value_target: QNet,
    pub discriminator: Discriminator,
    value_optim: ModuleOptimizer,
    disc_optim: ModuleOptimizer,
    rng: ChaCha8Rng,
}

impl Nets {
    /// Fresh networks for inputs of `od` observation dims, `hidden` wide, on `device`.
    pub fn new(od: usize, hidden: &[usize], seed: u64, device: &Device) -> Self {
        let widths = |d_in: usize| -> Vec<usize> {
            std::iter::once(d_in).chain(hidden.iter().copied()).chain([1]).collect()
        };
        let value = QNet::new(&widths(od + FETCH_GOAL_DIM), seed, device);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(10);
        Nets {
            value_target: value.valid(),
            value,
            discriminator: Discriminator::new(&widths(2 * FETCH_GOAL_DIM), seed, device),
            value_optim: AdamConfig::new().init(),
            disc_optim: AdamConfig::new().init(),
            rng,
        }
    }
}

/// One discriminator step on `b`: goals `(g, g)` against achieved goals `(ag_t, g)`.
pub(crate) fn discriminator_step(l: &mut Learner, b: &Batch) -> Result<f32, BaselineError> {
    let (lr, weight) = (l.config.discriminator_lr, l.config.gradient_penalty);
    let nets = l.gofar.as_mut().expect("GoFAR's networks");
    let (positives, negatives) = (b.goal_goal.clone(), b.achieved_goal.clone());
    let rows = positives.dims()[0];
    let alpha: Vec<f32> = (0..rows).map(|_| nets.rng.random_range(0.0..1.0)).collect();
    let device = positives.device();
    let alpha = Tensor::<2>::from_data(TensorData::new(alpha, [rows, 1]), &device)
        .expand([rows, 2 * FETCH_GOAL_DIM]);
    let mix = positives.clone() * alpha.clone() + negatives.clone() * alpha.neg().add_scalar(1.0);
    let d = &nets.discriminator;
    let bce = softplus(d.forward(positives).neg(), 1.0).mean()
        + softplus(d.forward(negatives), 1.0).mean();
    let norm = d.input_gradient(mix).powi_scalar(2).sum_dim(1).sqrt();
    let loss = bce + norm.sub_scalar(1.0).powi_scalar(2).mean().mul_scalar(weight);
    let value = loss.clone().detach().into_scalar::<f32>();
    if !value.is_finite() {
        return Err(BaselineError::NonFinite { what: "GoFAR discriminator loss", value, step: 0 });
    }
    let grads = GradientsParams::from_grads(loss.backward(), &nets.discriminator);
    nets.discriminator = nets.disc_optim.step(lr, nets.discriminator.clone(), grads);
    Ok(value)
}

pub(crate) fn update(l: &mut Learner, b: &Batch) -> Result<Losses, BaselineError> {
    let gamma = l.config.gamma;
    let nets = l.gofar.as_ref().expect("GoFAR's networks");
    let reward = nets.discriminator.forward(b.achieved_goal.clone()).detach();
    let next = nets.value_target.forward_input(b.x_next.clone());
    let next = Tensor::<2>::from_data(next.into_data(), &reward.device());
    let e = reward + next.mul_scalar(gamma) - nets.value.forward_input(b.x.clone());
    let initial = nets.value.forward_input(b.x_first.clone()).mean().mul_scalar(1.0 - gamma);
    let value_loss = initial + e.clone().add_scalar(1.0).powi_scalar(2).mean();
    let weight = relu(e.detach().add_scalar(1.0));
    let error = (l.actor.forward(b.x.clone()) - b.actions.clone()).powi_scalar(2).mean_dim(1);
    let actor = l.actor_step((error * weight).mean(), "GoFAR actor loss")?;
    let lr = l.config.critic_lr;
    let value = value_loss.clone().detach().into_scalar::<f32>();
    if !value.is_finite() {
        return Err(BaselineError::NonFinite { what: "GoFAR value loss", value, step: 0 });
    }
    let nets = l.gofar.as_mut().expect("GoFAR's networks");
    let grads = GradientsParams::from_grads(value_loss.backward(), &nets.value);
    nets.value = nets.value_optim.step(lr, nets.value.clone(), grads);
    Ok(Losses { actor, critic: Some(value) })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_input_gradient_is_that_of_finite_differences() {
        let device = ssd_model::BackendKind::Flex.device().unwrap();
        let d = Discriminator::new(&[6, 16, 16, 1], 3, &device);
        let x: Vec<f32> = (0..12).map(|i| (i as f32 * 0.37).sin()).collect();
        let at = |x: &[f32]| {
            let t = Tensor::<2>::from_data(TensorData::new(x.to_vec(), [2, 6]), &device);
            d.forward(t).into_data().try_to_vec::<f32>().unwrap()
        };
        let t = Tensor::<2>::from_data(TensorData::new(x.clone(), [2, 6]), &device);
        let grad = d.input_gradient(t).into_data().try_to_vec::<f32>().unwrap();
        let eps = 1e-2;
        for j in 0..12 {
            let (mut up, mut down) = (x.clone(), x.clone());
            up[j] += eps;
            down[j] -= eps;
            let fd = (at(&up)[j / 6] - at(&down)[j / 6]) / (2.0 * eps);
            assert!((fd - grad[j]).abs() < 1e-3, "dim {j}: {fd} against {}", grad[j]);
        }
    }
}
