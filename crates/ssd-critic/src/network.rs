//! The Q heads: `Q(s, a, g) = MLP([s | a | g])`, Mish between layers, two of them (twin Q).

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::mish;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A multilayer perceptron with Mish between its layers: the network of the Q heads, and of
/// the inverse dynamics model and the benchmarks.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
}

impl Mlp {
    /// Layers of the given widths (`widths[0]` in, the last out) with weights and biases drawn
    /// from `seed` as `U(-1/sqrt(d_in), 1/sqrt(d_in))` (PyTorch's default), so that a seed gives
    /// the same network on every backend.
    pub fn seeded(widths: &[usize], seed: u64, device: &Device) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let layers = widths
            .windows(2)
            .map(|w| {
                let (d_in, d_out) = (w[0], w[1]);
                let bound = 1.0 / (d_in as f32).sqrt();
                let mut draw = |n: usize| -> Vec<f32> {
                    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
                };
                let weight = TensorData::new(draw(d_in * d_out), [d_in, d_out]);
                let bias = TensorData::new(draw(d_out), [d_out]);
                Linear {
                    weight: Param::from_tensor(Tensor::from_data(weight, device)),
                    bias: Some(Param::from_tensor(Tensor::from_data(bias, device))),
                }
            })
            .collect();
        Mlp { layers }
    }

    /// Layers of the given widths with burn's own initialisation (for a caller that redraws the
    /// weights, e.g. with `ssd_model::reinitialize`).
    pub fn new(widths: &[usize], device: &Device) -> Self {
        let layers =
            widths.windows(2).map(|w| LinearConfig::new(w[0], w[1]).init(device)).collect();
        Mlp { layers }
    }

    /// `x [B, widths[0]] -> [B, widths.last()]`.
    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x); // [B, width]
            if i < last {
                x = mish(x);
            }
        }
        x
    }

    /// The layers, input first.
    pub fn layers(&self) -> &[Linear] {
        &self.layers
    }
}

/// One Q head: `[s | a | g] -> hidden... -> 1`.
pub type QNetwork = Mlp;

/// The widths of a Q head over inputs of width `input`.
fn q_widths(input: usize, hidden: &[usize]) -> Vec<usize> {
    std::iter::once(input).chain(hidden.iter().copied()).chain([1]).collect()
}

/// Two independently initialised Q heads.
#[derive(Module, Debug)]
pub struct TwinQ {
    /// The first head.
    pub q1: QNetwork,
    /// The second head.
    pub q2: QNetwork,
}

impl TwinQ {
    /// Both heads over inputs of width `input` (heads seeded `seed` and `seed + 1`).
    pub fn new(input: usize, hidden: &[usize], seed: u64, device: &Device) -> Self {
        TwinQ {
            q1: Mlp::seeded(&q_widths(input, hidden), seed, device),
            q2: Mlp::seeded(&q_widths(input, hidden), seed.wrapping_add(1), device),
        }
    }

    /// `(Q1, Q2)` of `[s | a | g]` rows `[B, S + A + G]`, each `[B, 1]`.
    pub fn forward(&self, x: Tensor<2>) -> (Tensor<2>, Tensor<2>) {
        (self.q1.forward(x.clone()), self.q2.forward(x))
    }

    /// `min(Q1, Q2)`, `[B, 1]`.
    pub fn min(&self, x: Tensor<2>) -> Tensor<2> {
        let (q1, q2) = self.forward(x);
        q1.min_pair(q2)
    }
}
