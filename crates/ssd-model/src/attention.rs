//! Multi-head self-attention from a fused `[B, L, 3w]` projection (query, key and value side by
//! side, `heads` heads of `w / heads` channels each) to the `[B, L, w]` context, with scale
//! `1 / sqrt(w / heads)`.
//!
//! burn's form reshapes and permutes the projection into `[B, heads, L, w / heads]` queries,
//! keys and values, runs burn's attention op and permutes the context back. Under autodiff that
//! op is a composition (a transposed key, two matrix products, the scale, a max, an exponential,
//! a sum and a division, each with its backward), whose element-wise passes run over the
//! `[B, heads, L, L]` scores: at the small network's first stage 8 times the size of the
//! activation. The fused form (flex) computes each head's scores and softmax for blocks of 8
//! query rows at once (a row per vector lane, so that the softmax's max and sum over a row run
//! in all eight lanes together instead of one element at a time), then the context in one pass
//! per row, keeps the softmax for the backward, and computes the backward in one pass per
//! row as well (`dV = P^T dO`, `dS = P (dO V^T - rowsum(P dO V^T))`, `dQ = s dS K`,
//! `dK = s dS^T Q`), reading the projection and writing its gradient in their `[B, L, 3w]` layout
//! with no permuted copies. The same function, rounded differently.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension, tensor::FloatTensor};
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{DType, Tensor, TensorData};
use burn_flex::FlexTensor;
use rayon::prelude::*;

use crate::KernelForm;
use ssd_kernels::{exp_f32, on_flex};

/// Self-attention of `qkv [B, L, 3w]` (queries, keys, values along the channels) with `heads`
/// heads, `-> [B, L, w]` (heads side by side along the channels).
pub fn multi_head_attention(qkv: Tensor<3>, heads: usize, form: KernelForm) -> Tensor<3> {
    if form == KernelForm::Burn || !on_flex(&qkv.device()) || qkv.dtype() != DType::F32 {
        return composed_attention(qkv, heads);
    }
    let out = <Dispatch as AttentionBackend>::fused_attention(qkv.into_dispatch(), heads);
    Tensor::from_dispatch(out)
}

/// burn's form: permuted views, burn's attention op, the context permuted back.
fn composed_attention(qkv: Tensor<3>, heads: usize) -> Tensor<3> {
    let [batch, len, width3] = qkv.dims();
    let (width, head_dim) = (width3 / 3, width3 / 3 / heads);
    let qkv = qkv.reshape([batch, len, 3, heads, head_dim]).permute([2, 0, 3, 1, 4]); // [3, B, heads, L, hd]
    let q = qkv.clone().narrow(0, 0, 1).squeeze_dim::<4>(0); // [B, heads, L, hd]
    let k = qkv.clone().narrow(0, 1, 1).squeeze_dim::<4>(0);
    let v = qkv.narrow(0, 2, 1).squeeze_dim::<4>(0);
    let context = attention(q, k, v, None, None, AttentionModuleOptions::default()); // [B, heads, L, hd]
    context.swap_dims(1, 2).reshape([batch, len, width])
}

/// The fused attention as a backend operation (see the module docs).
#[backend_extension(Flex, Autodiff)]
pub trait AttentionBackend: Backend {
    /// `qkv [B, L, 3w] -> [B, L, w]` with `heads` heads.
    fn fused_attention(qkv: FloatTensor<Self>, heads: usize) -> FloatTensor<Self>;

    /// The softmax of the scaled scores, `qkv [B, L, 3w] -> [B, heads, L, L]`.
    fn fused_attention_softmax(qkv: FloatTensor<Self>, heads: usize) -> FloatTensor<Self>;

    /// The context `[B, L, w]` from the softmax and the values in `qkv`.
    fn fused_attention_context(
        qkv: FloatTensor<Self>,
        softmax: FloatTensor<Self>,
        heads: usize,
    ) -> FloatTensor<Self>;

    /// The gradient of `qkv` from the context's, `grad [B, L, w] -> [B, L, 3w]`.
    fn fused_attention_backward(
        qkv: FloatTensor<Self>,
        softmax: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        heads: usize,
    ) -> FloatTensor<Self>;
}

/// A contiguous copy of `x` where it is not contiguous already.
fn contiguous(x: FlexTensor) -> FlexTensor {
    if x.layout().contiguous_offsets().is_some() { x } else { x.to_contiguous() }
}

/// Rows of one register block: one AVX2 vector of f32.
const LANES: usize = 8;

/// One value per row of a block of [`LANES`] query rows.
type Lanes = [f32; LANES];

/// `f` lane by lane.
fn lanes(f: impl Fn(usize) -> f32) -> Lanes {
    std::array::from_fn(f)
}

/// The geometry of one batch row's heads: the `[L, 3w]` projection block, `heads` heads of
/// `dim` channels, scale `1 / sqrt(dim)`.
#[derive(Clone, Copy)]
struct Heads {
    len: usize,
    width: usize,
    heads: usize,
    dim: usize,
    scale: f32,
}

impl Heads {
    fn of(qkv: &FlexTensor, heads: usize) -> (usize, Self) {
        let dims = qkv.layout().shape().to_vec();
        let [batch, len, width3]: [usize; 3] =
            dims.try_into().expect("the fused attention takes [B, L, 3w]");
        let width = width3 / 3;
        let dim = width / heads;
        (batch, Heads { len, width, heads, dim, scale: 1.0 / (dim as f32).sqrt() })
    }

    /// Channels of head `h`'s query (`part` 0), key (1) or value (2) of token `i`.
    fn at(&self, part: usize, h: usize, i: usize) -> std::ops::Range<usize> {
        let at = i * 3 * self.width + part * self.width + h * self.dim;
        at..at + self.dim
    }

    /// Channels of head `h` of token `i` in the `[L, w]` context.
    fn out(&self, h: usize, i: usize) -> std::ops::Range<usize> {
        let at = i * self.width + h * self.dim;
        at..at + self.dim
    }

    fn p_row(&self, h: usize, i: usize) -> std::ops::Range<usize> {
        let at = (h * self.len + i) * self.len;
        at..at + self.len
    }

    /// The context `[L, w]` of one batch row from its softmax.
    fn context(&self, qkv: &[f32], p: &[f32], out: &mut [f32]) {
        let (len, padded) = (self.len, self.padded());
        let mut vt = vec![0f32; self.dim * padded];
        for h in 0..self.heads {
            self.transpose(|j| &qkv[self.at(2, h, j)], 1.0, &mut vt);
            for i in 0..len {
                let prow = &p[self.p_row(h, i)];
                for (k, o) in out[self.out(h, i)].iter_mut().enumerate() {
                    *o = dot(prow, &vt[k * padded..][..len]); // o_k = sum_j P_ij V_jk
                }
            }
        }
    }

    /// `dqkv [L, 3w]` of one batch row from the context's gradient `d_out [L, w]`.
    fn backward(&self, qkv: &[f32], p: &[f32], d_out: &[f32], d: &mut [f32]) {
        let (len, dim, padded) = (self.len, self.dim, self.padded());
        let [mut kt, mut vt] = std::array::from_fn(|_| vec![0f32; dim * padded]);
        let [mut dkt, mut dvt] = std::array::from_fn(|_| vec![0f32; dim * len]);
        let mut ds = vec![0f32; len];
        for h in 0..self.heads {
            self.transpose(|j| &qkv[self.at(1, h, j)], 1.0, &mut kt);
            self.transpose(|j| &qkv[self.at(2, h, j)], 1.0, &mut vt);
            dkt.fill(0.0);
            dvt.fill(0.0);
            for i in 0..len {
                let prow = &p[self.p_row(h, i)];
                let d_o = &d_out[self.out(h, i)];
                // dP_ij = dO_i . V_j; D_i = sum_j P_ij dP_ij; dS_ij = s P_ij (dP_ij - D_i).
                ds.fill(0.0);
                for (k, g) in d_o.iter().enumerate() {
                    axpy(&mut ds, *g, &vt[k * padded..][..len]);
                }
                let rowsum = dot(prow, &ds);
                for (s, pij) in ds.iter_mut().zip(prow) {
                    *s = pij * (*s - rowsum) * self.scale;
                }
                let q_i = &qkv[self.at(0, h, i)];
                for k in 0..dim {
                    let row = k * len..(k + 1) * len;
                    axpy(&mut dvt[row.clone()], d_o[k], prow); // dV_jk += P_ij dO_ik
                    axpy(&mut dkt[row.clone()], q_i[k], &ds); // dK_jk += dS_ij Q_ik
                    d[self.at(0, h, i).start + k] = dot(&ds, &kt[k * padded..][..len]); // dQ_ik = sum_j dS_ij K_jk
                }
            }
            for j in 0..len {
                let (dk, dv) = (self.at(1, h, j).start, self.at(2, h, j).start);
                for k in 0..dim {
                    d[dk + k] = dkt[k * len + j];
                    d[dv + k] = dvt[k * len + j];
                }
            }
        }
    }

    /// Tokens rounded up to whole blocks of [`LANES`].
    fn padded(&self) -> usize {
        self.len.div_ceil(LANES) * LANES
    }

    /// Rows of `x(i)` (`dim` channels each, `i < len`) transposed into `t [dim, padded]`
    /// times `factor`: `t[k padded + i] = factor x(i)_k`. The padding (`i >= len`) is never
    /// written, so it stays the zeros the caller allocated `t` with.
    fn transpose<'a>(&self, x: impl Fn(usize) -> &'a [f32], factor: f32, t: &mut [f32]) {
        let padded = self.padded();
        for i in 0..self.len {
            for (k, x) in x(i).iter().enumerate() {
                t[k * padded + i] = factor * x;
            }
        }
    }

    /// `s_j = sum_k a_ik y_jk` for the block of rows from `i0` (`a_t [dim, padded]`,
    /// transposed) and every token `j` (`y(j)`: its `dim` channels), the sum in `k`'s order
    /// from zero.
    fn products<'a>(&self, a_t: &[f32], i0: usize, y: impl Fn(usize) -> &'a [f32]) -> Vec<Lanes> {
        let padded = self.padded();
        (0..self.len)
            .map(|j| {
                let mut acc = [0f32; LANES];
                for (k, b) in y(j).iter().enumerate() {
                    let a = &a_t[k * padded + i0..][..LANES];
                    (0..LANES).for_each(|l| acc[l] += a[l] * b);
                }
                acc
            })
            .collect()
    }

    /// The softmax over `j` of each lane's scores `s [len]`, in place.
    fn softmax_lanes(s: &mut [Lanes]) {
        let mut max = [f32::NEG_INFINITY; LANES];
        s.iter().for_each(|s| (0..LANES).for_each(|l| max[l] = max[l].max(s[l])));
        let mut sum = [-0.0f32; LANES];
        for s in s.iter_mut() {
            (0..LANES).for_each(|l| s[l] = exp_f32(s[l] - max[l]));
            (0..LANES).for_each(|l| sum[l] += s[l]);
        }
        let inv = lanes(|l| 1.0 / sum[l]);
        s.iter_mut().for_each(|s| (0..LANES).for_each(|l| s[l] *= inv[l]));
    }

    /// Head `h`'s softmax rows for the block from `i0`, `[len]` lanes (`q_t`: its queries
    /// transposed, times the scale).
    fn softmax_block(&self, qkv: &[f32], q_t: &[f32], h: usize, i0: usize) -> Vec<Lanes> {
        let mut s = self.products(q_t, i0, |j| &qkv[self.at(1, h, j)]); // s_ij = sum_k s q_ik K_jk
        Self::softmax_lanes(&mut s);
        s
    }

    /// The softmax rows `[heads, L, L]` of one batch row.
    fn softmax(&self, qkv: &[f32], p: &mut [f32]) {
        let mut q_t = vec![0f32; self.dim * self.padded()];
        for h in 0..self.heads {
            self.transpose(|i| &qkv[self.at(0, h, i)], self.scale, &mut q_t);
            for i0 in (0..self.len).step_by(LANES) {
                let s = self.softmax_block(qkv, &q_t, h, i0);
                for l in 0..(self.len - i0).min(LANES) {
                    let row = &mut p[self.p_row(h, i0 + l)];
                    row.iter_mut().zip(&s).for_each(|(p, s)| *p = s[l]);
                }
            }
        }
    }
}

/// `a . b`, in 8 lanes so that it vectorizes.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    let mut acc = [0f32; 8];
    for (x, y) in ca.zip(cb) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// `y += a x`.
fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    y.iter_mut().zip(x).for_each(|(y, x)| *y += a * x);
}

fn flex(values: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape))
}

impl AttentionBackend for Flex {
    fn fused_attention(qkv: FlexTensor, heads: usize) -> FlexTensor {
        let qkv = contiguous(qkv);
        let (batch, g) = Heads::of(&qkv, heads);
        let src = qkv.as_slice::<f32>().expect("contiguous");
        let mut out = vec![0f32; batch * g.len * g.width];
        if g.len > 0 {
            out.par_chunks_mut(g.len * g.width).zip(src.par_chunks(g.len * 3 * g.width)).for_each(
                |(o, x)| {
                    let mut p = vec![0f32; g.heads * g.len * g.len];
                    g.softmax(x, &mut p);
                    g.context(x, &p, o);
                },
            );
        }
        flex(out, vec![batch, g.len, g.width])
    }

    fn fused_attention_softmax(qkv: FlexTensor, heads: usize) -> FlexTensor {
        let qkv = contiguous(qkv);
        let (batch, g) = Heads::of(&qkv, heads);
        let src = qkv.as_slice::<f32>().expect("contiguous");
        let mut p = vec![0f32; batch * g.heads * g.len * g.len];
        if g.len > 0 {
            p.par_chunks_mut(g.heads * g.len * g.len)
                .zip(src.par_chunks(g.len * 3 * g.width))
                .for_each(|(p, x)| g.softmax(x, p));
        }
        flex(p, vec![batch, g.heads, g.len, g.len])
    }

    fn fused_attention_context(qkv: FlexTensor, softmax: FlexTensor, heads: usize) -> FlexTensor {
        let (qkv, softmax) = (contiguous(qkv), contiguous(softmax));
        let (batch, g) = Heads::of(&qkv, heads);
        let src = qkv.as_slice::<f32>().expect("contiguous");
        let p = softmax.as_slice::<f32>().expect("contiguous");
        let mut out = vec![0f32; batch * g.len * g.width];
        if g.len > 0 {
            out.par_chunks_mut(g.len * g.width)
                .zip(src.par_chunks(g.len * 3 * g.width))
                .zip(p.par_chunks(g.heads * g.len * g.len))
                .for_each(|((o, x), p)| g.context(x, p, o));
        }
        flex(out, vec![batch, g.len, g.width])
    }

    fn fused_attention_backward(
        qkv: FlexTensor,
        softmax: FlexTensor,
        grad: FlexTensor,
        heads: usize,
    ) -> FlexTensor {
        let (qkv, softmax, grad) = (contiguous(qkv), contiguous(softmax), contiguous(grad));
        let (batch, g) = Heads::of(&qkv, heads);
        let src = qkv.as_slice::<f32>().expect("contiguous");
        let p = softmax.as_slice::<f32>().expect("contiguous");
        let d_out = grad.as_slice::<f32>().expect("contiguous");
        let mut d = vec![0f32; batch * g.len * 3 * g.width];
        if g.len > 0 {
            d.par_chunks_mut(g.len * 3 * g.width)
                .zip(src.par_chunks(g.len * 3 * g.width))
                .zip(p.par_chunks(g.heads * g.len * g.len))
                .zip(d_out.par_chunks(g.len * g.width))
                .for_each(|(((d, x), p), d_o)| g.backward(x, p, d_o, d));
        }
        flex(d, vec![batch, g.len, 3 * g.width])
    }
}

/// The autodiff node of the fused attention; its state is the projection, the softmax and the
/// head count.
#[derive(Debug)]
struct AttentionNode;

impl<B: Backend + AttentionBackend> Backward<B, 1> for AttentionNode {
    type State = (FloatTensor<B>, FloatTensor<B>, usize);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [parent] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        if let Some(node) = parent {
            let (qkv, softmax, heads) = ops.state;
            grads.register::<B>(node.id, B::fused_attention_backward(qkv, softmax, grad, heads));
        }
    }
}

impl<B: Backend + AttentionBackend, C: CheckpointStrategy> AttentionBackend for Autodiff<B, C> {
    fn fused_attention(qkv: FloatTensor<Self>, heads: usize) -> FloatTensor<Self> {
        let node = qkv.node();
        let qkv = qkv.into_primitive();
        match AttentionNode.prepare::<C>([node]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let softmax = B::fused_attention_softmax(qkv.clone(), heads);
                let out = B::fused_attention_context(qkv.clone(), softmax.clone(), heads);
                prep.finish((qkv, softmax, heads), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_attention(qkv, heads)),
        }
    }

    fn fused_attention_softmax(qkv: FloatTensor<Self>, heads: usize) -> FloatTensor<Self> {
        let inner = B::fused_attention_softmax(qkv.into_primitive(), heads);
        <Self as burn::backend::AutodiffBackend>::from_inner(inner)
    }

    fn fused_attention_context(
        qkv: FloatTensor<Self>,
        softmax: FloatTensor<Self>,
        heads: usize,
    ) -> FloatTensor<Self> {
        let inner =
            B::fused_attention_context(qkv.into_primitive(), softmax.into_primitive(), heads);
        <Self as burn::backend::AutodiffBackend>::from_inner(inner)
    }

    fn fused_attention_backward(
        qkv: FloatTensor<Self>,
        softmax: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        heads: usize,
    ) -> FloatTensor<Self> {
        let inner = B::fused_attention_backward(
            qkv.into_primitive(),
            softmax.into_primitive(),
            grad.into_primitive(),
            heads,
        );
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

    fn close(ours: &[f32], theirs: &[f32], what: &str) {
        assert_eq!(ours.len(), theirs.len());
        for (i, (p, q)) in ours.iter().zip(theirs).enumerate() {
            assert!((p - q).abs() <= 1e-5 * (1.0 + q.abs()), "{what} at {i}: {p} vs {q}");
        }
    }

    #[test]
    fn the_fused_form_matches_burns_values_and_gradients() {
        // 7 tokens: one partial block of query rows; 17: two whole blocks and one row.
        for len in [7, 17] {
            matches_burns(len);
        }
    }

    fn matches_burns(len: usize) {
        let device = BackendKind::Flex.device().unwrap().autodiff();
        let (batch, width, heads) = (3, 8, 2);
        let n = batch * len * 3 * width;
        let values: Vec<f32> = (0..n).map(|i| ((i * 37) % 101) as f32 * 0.04 - 2.0).collect();
        let x = || {
            Tensor::<3>::from_data(
                TensorData::new(values.clone(), [batch, len, 3 * width]),
                &device,
            )
        };
        let (ours_x, theirs_x) = (x().require_grad(), x().require_grad());
        let ours = multi_head_attention(ours_x.clone(), heads, KernelForm::Fused);
        let theirs = multi_head_attention(theirs_x.clone(), heads, KernelForm::Burn);
        assert_eq!(ours.dims(), [batch, len, width]);
        close(&to_vec(ours.clone().detach()), &to_vec(theirs.clone().detach()), "context");
        let m = batch * len * width;
        let weights = Tensor::<3>::from_data(
            TensorData::new(
                (0..m).map(|i| 1.0 + (i % 11) as f32 * 0.25).collect(),
                [batch, len, width],
            ),
            &device,
        );
        let g_ours = (ours * weights.clone()).sum().backward();
        let g_theirs = (theirs * weights).sum().backward();
        close(
            &to_vec(ours_x.grad(&g_ours).unwrap()),
            &to_vec(theirs_x.grad(&g_theirs).unwrap()),
            "gradient",
        );
    }

    #[test]
    fn the_fused_form_runs_without_autodiff_on_strided_input() {
        let device = BackendKind::Flex.device().unwrap();
        let (batch, len, width, heads) = (2, 5, 4, 2);
        let n = batch * len * 3 * width;
        let values: Vec<f32> = (0..n).map(|i| ((i * 13) % 29) as f32 * 0.1 - 1.4).collect();
        // [B, L, 3w] as a transposed view of [B, 3w, L].
        let x = Tensor::<3>::from_data(TensorData::new(values, [batch, 3 * width, len]), &device)
            .swap_dims(1, 2);
        let fused = to_vec(multi_head_attention(x.clone(), heads, KernelForm::Fused));
        let burns = to_vec(multi_head_attention(x, heads, KernelForm::Burn));
        close(&fused, &burns, "context of a transposed projection");
    }
}
