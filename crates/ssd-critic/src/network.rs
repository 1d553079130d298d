//! The Q heads: `Q(s, a, g) = MLP([s | a | g])`, Mish between layers, two of them (twin Q).

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::activation::mish;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One Q head: `[s | a | g] -> hidden... -> 1`.
#[derive(Module, Debug)]
pub struct QNetwork {
    layers: Vec<Linear>,
}

impl QNetwork {
    /// A head with input width `input`, the given hidden widths, and weights drawn from `seed`
    /// (`U(-1/sqrt(d_in), 1/sqrt(d_in))` for weights and biases, PyTorch's default), so a seed
    /// gives the same head on every backend.
    pub fn new(input: usize, hidden: &[usize], seed: u64, device: &Device) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut sizes = vec![input];
        sizes.extend_from_slice(hidden);
        sizes.push(1);
        let layers = sizes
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
        QNetwork { layers }
    }

    /// `x [B, S + A + G] -> [B, 1]`.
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
            q1: QNetwork::new(input, hidden, seed, device),
            q2: QNetwork::new(input, hidden, seed.wrapping_add(1), device),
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
