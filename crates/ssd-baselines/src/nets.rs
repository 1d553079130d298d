//! The networks of the Fetch baselines besides the actor ([`crate::policy::Actor`]): GoFAR's
//! critic `Q(s, a, g)` (`models.py`: `[s | g | a]` -> 3 x 256 ReLU -> 1), which also serves as
//! its value `V(s, g)` without the action, and GoFAR's discriminator.

use burn::module::Module;
use burn::nn::Linear;
use burn::optim::ModuleOptimizer;
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use ssd_data::FETCH_GOAL_DIM;
use ssd_kernels::KernelForm;

use crate::config::DiscriminatorInit;
use crate::policy::{relu_mlp, xavier_layers};

/// The critic network `Q(s, a, g)`.
#[derive(Module, Debug)]
pub struct QNet {
    layers: Vec<Linear>,
}

impl QNet {
    /// Layers of the given widths (input `obs + goal + act`, output 1), Xavier-uniform weights
    /// from stream 8 of `seed` (the actor's is 7), zero biases.
    pub fn new(widths: &[usize], seed: u64, device: &Device) -> Self {
        QNet { layers: xavier_layers(widths, seed, 8, device) }
    }

    /// `Q` of `[B, obs + goal]` inputs and `[B, act]` actions: `[B, 1]`, unbounded.
    pub fn forward(&self, x: Tensor<2>, actions: Tensor<2>) -> Tensor<2> {
        self.forward_input(Tensor::cat(vec![x, actions], 1))
    }

    /// The network of its whole input row (GoFAR's value `V(s, g)` is one without actions).
    pub fn forward_input(&self, x: Tensor<2>) -> Tensor<2> {
        relu_mlp(&self.layers, x)
    }
}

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

    /// Layers of the given widths drawn as `init` says from stream 9 of `seed`: Xavier's, or
    /// PyTorch's default (weights and biases `U(-1/sqrt(d_in), 1/sqrt(d_in))`) as
    /// [`ssd_critic::Mlp::seeded_stream`] draws it.
    pub fn with_init(
        widths: &[usize],
        init: DiscriminatorInit,
        seed: u64,
        device: &Device,
    ) -> Self {
        match init {
            DiscriminatorInit::Xavier => Discriminator::new(widths, seed, device),
            DiscriminatorInit::Torch => {
                let layers =
                    ssd_critic::Mlp::seeded_stream(widths, seed, 9, device).layers().to_vec();
                Discriminator { layers }
            }
        }
    }

    /// The logits `[B, 1]` of `[B, 2 * goal]` rows, and the hidden activations.
    fn forward_with_hidden(&self, mut x: Tensor<2>) -> (Tensor<2>, Vec<Tensor<2>>) {
        let last = self.layers.len() - 1;
        let mut hidden = Vec::with_capacity(last);
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i < last {
                // The fused tanh: libm's scalar tanhf was 39% of GoFAR's training samples.
                x = ssd_kernels::tanh(x, KernelForm::Fused);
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
pub(crate) struct GofarNets {
    pub value: QNet,
    pub value_target: QNet,
    pub discriminator: Discriminator,
    pub value_optim: ModuleOptimizer,
    pub disc_optim: ModuleOptimizer,
    pub rng: ChaCha8Rng,
}

impl GofarNets {
    /// Fresh networks for inputs of `od` observation dims, as wide as `config.hidden`, with its
    /// seed and optimiser, on `device`.
    pub fn new(config: &crate::config::FetchConfig, od: usize, device: &Device) -> Self {
        let (hidden, seed) = (&config.hidden, config.seed);
        let widths = |d_in: usize| -> Vec<usize> {
            std::iter::once(d_in).chain(hidden.iter().copied()).chain([1]).collect()
        };
        let value = QNet::new(&widths(od + FETCH_GOAL_DIM), seed, device);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(10);
        GofarNets {
            value_target: value.valid(),
            value,
            discriminator: Discriminator::with_init(
                &widths(2 * FETCH_GOAL_DIM),
                config.discriminator_init,
                seed,
                device,
            ),
            value_optim: config.adam(),
            disc_optim: config.adam(),
            rng,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    #[test]
    fn the_torch_init_draws_weights_and_biases_within_one_over_root_fan_in() {
        let device = ssd_model::BackendKind::Flex.device().unwrap();
        let widths = [6, 256, 256, 1];
        let torch = Discriminator::with_init(&widths, DiscriminatorInit::Torch, 3, &device);
        let xavier = Discriminator::with_init(&widths, DiscriminatorInit::Xavier, 3, &device);
        let values = |t: Tensor<1>| t.into_data().try_to_vec::<f32>().unwrap();
        for (i, (t, x)) in torch.layers.iter().zip(&xavier.layers).enumerate() {
            let bound = 1.0 / (widths[i] as f32).sqrt();
            let w = values(t.weight.val().flatten(0, 1));
            let b = values(t.bias.as_ref().unwrap().val());
            let largest = w.iter().chain(&b).fold(0.0f32, |m, v| m.max(v.abs()));
            assert!(largest <= bound && largest > 0.9 * bound, "layer {i}: {largest} vs {bound}");
            assert!(b.iter().all(|v| *v != 0.0), "layer {i}: biases drawn");
            let xb = values(x.bias.as_ref().unwrap().val());
            assert!(xb.iter().all(|v| *v == 0.0), "layer {i}: Xavier's biases are zero");
        }
    }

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
