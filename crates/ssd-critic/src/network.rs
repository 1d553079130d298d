//! The Q heads: `Q(s, a, g) = MLP([s | a | g])`, Mish between layers, two of them (twin Q).

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssd_kernels::{KernelForm, mish};

/// A multilayer perceptron with Mish between its layers: the network of the Q heads, and of
/// the inverse dynamics model and the benchmarks. Its Mish is burn's composition unless
/// [`Mlp::with_mish`] chooses the fused form.
#[derive(Module, Debug)]
pub struct Mlp {
    layers: Vec<Linear>,
    #[module(skip)]
    mish: KernelForm,
}

impl Mlp {
    /// Layers of the given widths (`widths[0]` in, the last out) with weights and biases drawn
    /// from `seed` as `U(-1/sqrt(d_in), 1/sqrt(d_in))` (PyTorch's default), so that a seed gives
    /// the same network on every backend.
    pub fn seeded(widths: &[usize], seed: u64, device: &Device) -> Self {
        Self::seeded_stream(widths, seed, 0, device)
    }

    /// [`Mlp::seeded`] drawn from stream `stream` of `seed`'s generator (stream 0 is
    /// [`Mlp::seeded`]'s), for a caller whose other networks take other streams of one seed.
    pub fn seeded_stream(widths: &[usize], seed: u64, stream: u64, device: &Device) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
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
        Mlp { layers, mish: KernelForm::Burn }
    }

    /// Layers of the given widths with burn's own initialisation (for a caller that redraws the
    /// weights, e.g. with `ssd_model::reinitialize`).
    pub fn new(widths: &[usize], device: &Device) -> Self {
        let layers =
            widths.windows(2).map(|w| LinearConfig::new(w[0], w[1]).init(device)).collect();
        Mlp { layers, mish: KernelForm::Burn }
    }

    /// The same network computing its Mish in `form` (the weights untouched).
    pub fn with_mish(self, form: KernelForm) -> Self {
        Mlp { mish: form, ..self }
    }

    /// `x [B, widths[0]] -> [B, widths.last()]`.
    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        let last = self.layers.len() - 1;
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x); // [B, width]
            if i < last {
                x = mish(x, self.mish);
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

    /// Both heads computing their Mish in `form` (the weights untouched).
    pub fn with_mish(self, form: KernelForm) -> Self {
        TwinQ { q1: self.q1.with_mish(form), q2: self.q2.with_mish(form) }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn values(t: Tensor<2>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn the_fused_mish_gives_the_heads_burns_values_and_gradients() {
        let device = Device::flex().autodiff();
        let rows: Vec<f32> = (0..4 * 8).map(|i| ((i * 37 % 23) as f32 - 11.0) * 0.3).collect();
        let x = Tensor::<2>::from_data(TensorData::new(rows, [4, 8]), &device);
        let burns = TwinQ::new(8, &[32, 32], 7, &device);
        let fused = TwinQ::new(8, &[32, 32], 7, &device).with_mish(KernelForm::Fused);
        let (a, b) = (burns.min(x.clone()), fused.min(x));
        let (qa, qb) = (values(a.clone().detach()), values(b.clone().detach()));
        for (p, q) in qa.iter().zip(&qb) {
            assert!((p - q).abs() < 1e-5, "Q {p} vs {q}");
        }
        assert_ne!(qa, qb, "the fused kernel ran: it rounds differently from burn's");
        let (ga, gb) = (a.sum().backward(), b.sum().backward());
        let first = |heads: &TwinQ| heads.q1.layers()[0].weight.val();
        let (wa, wb) = (first(&burns).grad(&ga).unwrap(), first(&fused).grad(&gb).unwrap());
        let (wa, wb) = (values(wa), values(wb));
        assert!(wa.iter().any(|g| *g != 0.0), "the first layer has a gradient");
        for (p, q) in wa.iter().zip(&wb) {
            assert!((p - q).abs() < 1e-4 * (1.0 + q.abs()), "gradient {p} vs {q}");
        }
    }
}
