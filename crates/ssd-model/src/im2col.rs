//! The temporal convolution's im2col, `[B, L, w] -> [B, L, k w]`: each token beside its `k - 1`
//! neighbours (`k / 2` on each side, zeros past the ends), so that a convolution over the token
//! axis is one matrix product with a `[k w, w']` weight.
//!
//! burn's form composes it from tensor ops: two zero blocks concatenated around the input, `k`
//! narrowed views of that, concatenated along the channels. Its backward then runs `k` slice
//! assignments into fresh zero tensors, their sum, and the slices of both concatenations: about
//! `3 k` passes over the `[B, L, w]` activation, each with a new buffer. The fused form (flex)
//! copies each token once forward, and backward adds each of the `k` gradient blocks into its
//! source token once. Its forward is exact (copies); its backward adds the same `k` terms in
//! another order, so a run with it leaves the bit-identical path of one with burn's.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension, tensor::FloatTensor};
use burn::tensor::{DType, Tensor, TensorData};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use crate::KernelForm;
use ssd_kernels::on_flex;

/// `x [B, L, w] -> [B, L, kernel w]`: row `t` holds tokens `t - kernel / 2 ..= t + kernel / 2`
/// of `x` side by side, zeros where they fall outside `0..L` (an odd `kernel`).
pub fn temporal_im2col(x: Tensor<3>, kernel: usize, form: KernelForm) -> Tensor<3> {
    if form == KernelForm::Burn || !on_flex(&x.device()) || x.dtype() != DType::F32 {
        return composed_im2col(x, kernel);
    }
    Tensor::from_dispatch(<Dispatch as Im2colBackend>::fused_im2col(x.into_dispatch(), kernel))
}

/// burn's composition: zero padding, `kernel` narrowed views, one concatenation.
fn composed_im2col(x: Tensor<3>, kernel: usize) -> Tensor<3> {
    let [batch, len, width] = x.dims();
    let pad = kernel / 2;
    let zeros = Tensor::<3>::zeros([batch, pad, width], &x.device());
    let padded = Tensor::cat(vec![zeros.clone(), x, zeros], 1); // [B, L + 2 pad, w]
    let windows = (0..kernel).map(|k| padded.clone().narrow(1, k, len)).collect();
    Tensor::cat(windows, 2)
}

/// The fused im2col as a backend operation: flex copies each token once, autodiff records one
/// node whose backward is [`Im2colBackend::fused_im2col_backward`].
#[backend_extension(Flex, Autodiff)]
pub trait Im2colBackend: Backend {
    /// `[B, L, w] -> [B, L, kernel w]` (see [`temporal_im2col`]).
    fn fused_im2col(x: FloatTensor<Self>, kernel: usize) -> FloatTensor<Self>;

    /// The gradient of the input from that of the output, `[B, L, kernel w] -> [B, L, w]`.
    fn fused_im2col_backward(grad: FloatTensor<Self>, kernel: usize) -> FloatTensor<Self>;
}

/// `x` as a contiguous f32 slice with its three dimensions.
fn contiguous_f32(x: &FlexTensor) -> (FlexTensor, [usize; 3]) {
    let dims = x.layout().shape().to_vec();
    let dims: [usize; 3] = dims.try_into().expect("the temporal im2col takes [B, L, w]");
    let x = if x.layout().contiguous_offsets().is_some() { x.clone() } else { x.to_contiguous() };
    (x, dims)
}

/// Every tap of a sequence of `len` tokens under a `kernel`-wide window (padding `kernel / 2`)
/// that reads a token inside `0..len`: `(b, s)`, output block `b = t * kernel + j` (token `t`,
/// offset `j`) and its source token `s`. The forward copies along these pairs, the backward adds
/// back along them.
fn taps(len: usize, kernel: usize) -> impl Iterator<Item = (usize, usize)> {
    let pad = kernel / 2;
    (0..len * kernel).filter_map(move |b| {
        (b / kernel + b % kernel).checked_sub(pad).filter(|&s| s < len).map(|s| (b, s))
    })
}

impl Im2colBackend for Flex {
    fn fused_im2col(x: FlexTensor, kernel: usize) -> FlexTensor {
        let (x, [batch, len, width]) = contiguous_f32(&x);
        let src = x.as_slice::<f32>().expect("contiguous");
        let row = kernel * width;
        let mut out = vec![0f32; batch * len * row];
        if len * width > 0 {
            out.par_chunks_mut(len * row).zip(src.par_chunks(len * width)).for_each(|(o, s)| {
                for (b, s_t) in taps(len, kernel) {
                    o[b * width..][..width].copy_from_slice(&s[s_t * width..][..width]);
                }
            });
        }
        FlexTensor::from_data(TensorData::new(out, [batch, len, row]))
    }

    fn fused_im2col_backward(grad: FlexTensor, kernel: usize) -> FlexTensor {
        let (grad, [batch, len, row]) = contiguous_f32(&grad);
        let g = grad.as_slice::<f32>().expect("contiguous");
        let width = row / kernel;
        let mut out = vec![0f32; batch * len * width];
        if len * width > 0 {
            out.par_chunks_mut(len * width).zip(g.par_chunks(len * row)).for_each(|(o, g)| {
                for (b, s_t) in taps(len, kernel) {
                    let dst = &mut o[s_t * width..][..width];
                    dst.iter_mut().zip(&g[b * width..][..width]).for_each(|(d, v)| *d += v);
                }
            });
        }
        FlexTensor::from_data(TensorData::new(out, [batch, len, width]))
    }
}

/// The autodiff node of the fused im2col; its state is the kernel size.
#[derive(Debug)]
struct Im2colNode;

impl<B: Backend + Im2colBackend> Backward<B, 1> for Im2colNode {
    type State = usize;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [parent] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        if let Some(node) = parent {
            grads.register::<B>(node.id, B::fused_im2col_backward(grad, ops.state));
        }
    }
}

impl<B: Backend + Im2colBackend, C: CheckpointStrategy> Im2colBackend for Autodiff<B, C> {
    fn fused_im2col(x: FloatTensor<Self>, kernel: usize) -> FloatTensor<Self> {
        let node = x.node();
        let x = x.into_primitive();
        match Im2colNode.prepare::<C>([node]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(kernel, B::fused_im2col(x, kernel)),
            OpsKind::UnTracked(prep) => prep.finish(B::fused_im2col(x, kernel)),
        }
    }

    fn fused_im2col_backward(grad: FloatTensor<Self>, kernel: usize) -> FloatTensor<Self> {
        let inner = B::fused_im2col_backward(grad.into_primitive(), kernel);
        <Self as burn::backend::AutodiffBackend>::from_inner(inner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BackendKind;

    fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn the_fused_form_matches_burns_values_and_gradients() {
        let device = BackendKind::Flex.device().unwrap().autodiff();
        let (batch, len, width, kernel) = (3, 7, 4, 5);
        let n = batch * len * width;
        let values: Vec<f32> = (0..n).map(|i| ((i * 37) % 101) as f32 * 0.1 - 5.0).collect();
        let x = || {
            Tensor::<3>::from_data(TensorData::new(values.clone(), [batch, len, width]), &device)
        };
        let (ours_x, theirs_x) = (x().require_grad(), x().require_grad());
        let ours = temporal_im2col(ours_x.clone(), kernel, KernelForm::Fused);
        let theirs = temporal_im2col(theirs_x.clone(), kernel, KernelForm::Burn);
        assert_eq!(ours.dims(), [batch, len, kernel * width]);
        assert_eq!(to_vec(ours.clone().detach()), to_vec(theirs.clone().detach()));
        // Weighted, so that each output block's gradient differs.
        let m = n * kernel;
        let weights = Tensor::<3>::from_data(
            TensorData::new(
                (0..m).map(|i| 1.0 + (i % 11) as f32 * 0.25).collect(),
                [batch, len, kernel * width],
            ),
            &device,
        );
        let g_ours = (ours * weights.clone()).sum().backward();
        let g_theirs = (theirs * weights).sum().backward();
        let (a, b) =
            (to_vec(ours_x.grad(&g_ours).unwrap()), to_vec(theirs_x.grad(&g_theirs).unwrap()));
        for (i, (p, q)) in a.iter().zip(&b).enumerate() {
            assert!((p - q).abs() <= 1e-5 * (1.0 + q.abs()), "gradient at {i}: {p} vs {q}");
        }
    }

    #[test]
    fn the_fused_form_takes_strided_input_and_short_sequences() {
        let device = BackendKind::Flex.device().unwrap();
        // [B = 2, L = 3, w = 2] as a transposed view of [2, 2, 3].
        let x = Tensor::<3>::from_floats(
            [[[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]], [[7.0, 8.0, 9.0], [10.0, 11.0, 12.0]]],
            &device,
        )
        .swap_dims(1, 2);
        for kernel in [1, 3, 5, 7] {
            let fused = to_vec(temporal_im2col(x.clone(), kernel, KernelForm::Fused));
            let burns = to_vec(temporal_im2col(x.clone(), kernel, KernelForm::Burn));
            assert_eq!(fused, burns, "kernel {kernel}");
        }
    }
}
