//! Mish, `x tanh(softplus(x))`, in two forms: burn's (a composition of element-wise tensor ops:
//! softplus as exp and log1p behind masks, then tanh, then a product, each with its own backward
//! pass) and a fused one for the flex CPU backend, one pass forward and one backward, each with
//! a single exponential per element.
//!
//! The fused form uses `tanh(ln(1 + e^x)) = n / (n + 2)` with `n = e^x (e^x + 2)`, and the
//! derivative `t + x (1 - t^2) sigmoid(x)` with `t = tanh(softplus(x))`; the exponent is capped
//! at 20, where `t` is 1 in f32. It is the same function, rounded differently, so a run trained
//! with it leaves the bit-identical path of one trained with burn's. On other backends than flex
//! (ndarray, wgpu, cuda) the fused form falls back to burn's.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension, tensor::FloatTensor};
use burn::tensor::Tensor;

use crate::KernelForm;
use crate::kernel::on_flex;

/// Passes of the fused kernels (forward and backward) so far, so that tests can tell they ran.
#[cfg(test)]
static FUSED_PASSES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);

fn count_pass() {
    #[cfg(test)]
    FUSED_PASSES.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
}

/// Mish of `x` in `form`.
pub fn mish<const D: usize>(x: Tensor<D>, form: KernelForm) -> Tensor<D> {
    match form {
        KernelForm::Burn => burn::tensor::activation::mish(x),
        KernelForm::Fused => fused_mish(x),
    }
}

/// The fused Mish (flex; burn's on other backends).
pub fn fused_mish<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    if !on_flex(&x.device()) {
        return burn::tensor::activation::mish(x);
    }
    Tensor::from_dispatch(<Dispatch as MishBackend>::fused_mish(x.into_dispatch()))
}

/// Mish at one point, f32 (see the module docs).
fn mish_f32(x: f32) -> f32 {
    let e = x.min(20.0).exp();
    let n = e * (e + 2.0);
    x * n / (n + 2.0)
}

/// d Mish / dx at one point, f32.
fn mish_grad_f32(x: f32) -> f32 {
    let e = x.min(20.0).exp();
    let n = e * (e + 2.0);
    let t = n / (n + 2.0);
    let sigmoid = e / (1.0 + e);
    t + x * (1.0 - t * t) * sigmoid
}

fn mish_f64(x: f64) -> f64 {
    x * x.exp().ln_1p().tanh()
}

fn mish_grad_f64(x: f64) -> f64 {
    let t = x.exp().ln_1p().tanh();
    t + x * (1.0 - t * t) / (1.0 + (-x).exp())
}

/// The fused Mish as a backend operation: flex computes it in one pass, autodiff records one
/// node whose backward is [`MishBackend::fused_mish_backward`].
#[backend_extension(Flex, Autodiff)]
pub trait MishBackend: Backend {
    /// Mish of every element.
    fn fused_mish(x: FloatTensor<Self>) -> FloatTensor<Self>;

    /// `grad * d Mish / dx` at every element of `x`.
    fn fused_mish_backward(x: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self>;
}

impl MishBackend for Flex {
    fn fused_mish(x: FloatTensor<Self>) -> FloatTensor<Self> {
        count_pass();
        burn_flex::ops::unary::unary_op(x, mish_f32, mish_f64)
    }

    fn fused_mish_backward(x: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
        count_pass();
        burn_flex::ops::binary::binary_op(
            x,
            grad,
            |x, g| g * mish_grad_f32(x),
            |x, g| g * mish_grad_f64(x),
            None,
        )
    }
}

/// The autodiff node of the fused Mish; its state is the input.
#[derive(Debug)]
struct MishNode;

impl<B: Backend + MishBackend> Backward<B, 1> for MishNode {
    type State = FloatTensor<B>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [parent] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        if let Some(node) = parent {
            grads.register::<B>(node.id, B::fused_mish_backward(ops.state, grad));
        }
    }
}

impl<B: Backend + MishBackend, C: CheckpointStrategy> MishBackend for Autodiff<B, C> {
    fn fused_mish(x: FloatTensor<Self>) -> FloatTensor<Self> {
        let node = x.node();
        let x = x.into_primitive();
        match MishNode.prepare::<C>([node]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let y = B::fused_mish(x.clone());
                prep.finish(x, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_mish(x)),
        }
    }

    fn fused_mish_backward(x: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
        let inner = B::fused_mish_backward(x.into_primitive(), grad.into_primitive());
        <Self as burn::backend::AutodiffBackend>::from_inner(inner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BackendKind;
    use burn::tensor::TensorData;

    fn mish_fused_form<const D: usize>(x: Tensor<D>) -> Tensor<D> {
        mish(x, KernelForm::Fused)
    }

    fn mish_burn_form<const D: usize>(x: Tensor<D>) -> Tensor<D> {
        mish(x, KernelForm::Burn)
    }

    fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    fn close(ours: &[f32], theirs: &[f32], at: &[f32], what: &str) {
        for (i, (p, q)) in ours.iter().zip(theirs).enumerate() {
            assert!((p - q).abs() <= 1e-5 * (1.0 + q.abs()), "{what} at {}: {p} vs {q}", at[i]);
        }
    }

    #[test]
    fn the_fused_form_matches_burns_values_and_gradients() {
        let device = BackendKind::Flex.device().unwrap().autodiff();
        let values: Vec<f32> = (-400..=400).map(|i| i as f32 * 0.075).collect();
        let n = values.len();
        let x = || Tensor::<1>::from_data(TensorData::new(values.clone(), [n]), &device);
        let (ours_x, theirs_x) = (x().require_grad(), x().require_grad());
        let passes = FUSED_PASSES.load(std::sync::atomic::Ordering::SeqCst);
        let ours = mish_fused_form(ours_x.clone());
        let theirs = mish_burn_form(theirs_x.clone());
        close(&to_vec(ours.clone().detach()), &to_vec(theirs.clone().detach()), &values, "mish");
        // A weighted sum, so that the upstream gradient is not all ones.
        let weights = Tensor::<1>::from_data(
            TensorData::new((0..n).map(|i| 1.0 + (i % 7) as f32 * 0.25).collect(), [n]),
            &device,
        );
        let g_ours = (ours * weights.clone()).sum().backward();
        let g_theirs = (theirs * weights).sum().backward();
        close(
            &to_vec(ours_x.grad(&g_ours).unwrap()),
            &to_vec(theirs_x.grad(&g_theirs).unwrap()),
            &values,
            "d mish / dx",
        );
        // The fused kernels ran, forward and backward (other tests may add passes of their own).
        assert!(FUSED_PASSES.load(std::sync::atomic::Ordering::SeqCst) >= passes + 2);
    }

    #[test]
    fn the_fused_form_runs_without_autodiff_and_on_strided_input() {
        let device = BackendKind::Flex.device().unwrap();
        let x = Tensor::<2>::from_floats([[-3.0, 0.0], [1.0, 25.0]], &device);
        let t = x.clone().transpose(); // a strided view
        let fused = to_vec(mish_fused_form(t.clone()));
        let burns = to_vec(mish_burn_form(t));
        close(&fused, &burns, &[-3.0, 1.0, 0.0, 25.0], "mish of a transposed tensor");
        assert_eq!(mish_fused_form(x).dims(), [2, 2]);
    }

    #[test]
    fn other_backends_fall_back_to_burns_form() {
        #[allow(deprecated)]
        let device = BackendKind::Ndarray.device().unwrap();
        let x = Tensor::<1>::from_floats([-1.0, 0.5, 2.0], &device);
        assert_eq!(to_vec(mish_fused_form(x.clone())), to_vec(mish_burn_form(x)));
    }
}
