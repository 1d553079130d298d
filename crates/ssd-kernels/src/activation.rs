//! The fused element-wise activations, Mish, the exact GELU and tanh, as one burn backend extension:
//! flex computes an activation (or its backward) in one pass over the elements, and autodiff
//! records one node per call whose backward is [`ActivationBackend::fused_activation_backward`].
//! Each activation's maths lives in a module of its own (`mish.rs`, `gelu.rs`, `tanh.rs`). On other
//! backends than flex (ndarray, wgpu, cuda) the fused form falls back to burn's.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::{Autodiff, Backend, Dispatch, Flex, backend_extension, tensor::FloatTensor};
use burn::tensor::Tensor;

use crate::KernelForm;
use crate::form::{count_pass, on_flex};
use crate::gelu::{gelu_f32, gelu_f64, gelu_grad_f32, gelu_grad_f64};
use crate::mish::{mish_f32, mish_f64, mish_grad_f32, mish_grad_f64};
use crate::tanh::{tanh_f32, tanh_f64, tanh_grad_f32, tanh_grad_f64};

/// Mish of `x` in `form`.
pub fn mish<const D: usize>(x: Tensor<D>, form: KernelForm) -> Tensor<D> {
    in_form(x, Activation::Mish, form)
}

/// The fused Mish (flex; burn's on other backends).
pub fn fused_mish<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    fused(x, Activation::Mish)
}

/// The exact GELU of `x` in `form`.
pub fn gelu<const D: usize>(x: Tensor<D>, form: KernelForm) -> Tensor<D> {
    in_form(x, Activation::Gelu, form)
}

/// The fused exact GELU (flex; burn's on other backends).
pub fn fused_gelu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    fused(x, Activation::Gelu)
}

/// tanh of `x` in `form`.
pub fn tanh<const D: usize>(x: Tensor<D>, form: KernelForm) -> Tensor<D> {
    in_form(x, Activation::Tanh, form)
}

/// The fused tanh (flex; burn's on other backends).
pub fn fused_tanh<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    fused(x, Activation::Tanh)
}

/// An element-wise activation that has a fused kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    /// `x tanh(softplus(x))`.
    Mish,
    /// The exact GELU, `x Phi(x)`.
    Gelu,
    /// The hyperbolic tangent.
    Tanh,
}

impl Activation {
    /// burn's composition of this activation.
    fn burns<const D: usize>(self, x: Tensor<D>) -> Tensor<D> {
        match self {
            Activation::Mish => burn::tensor::activation::mish(x),
            Activation::Gelu => burn::tensor::activation::gelu(x),
            Activation::Tanh => x.tanh(),
        }
    }
}

fn in_form<const D: usize>(x: Tensor<D>, activation: Activation, form: KernelForm) -> Tensor<D> {
    match form {
        KernelForm::Burn => activation.burns(x),
        KernelForm::Fused => fused(x, activation),
    }
}

/// `activation` of `x` by the fused kernel on flex, by burn's composition elsewhere.
fn fused<const D: usize>(x: Tensor<D>, activation: Activation) -> Tensor<D> {
    if !on_flex(&x.device()) {
        return activation.burns(x);
    }
    let y = <Dispatch as ActivationBackend>::fused_activation(x.into_dispatch(), activation);
    Tensor::from_dispatch(y)
}

/// The fused activations as a backend operation.
#[backend_extension(Flex, Autodiff)]
pub trait ActivationBackend: Backend {
    /// `activation` of every element.
    fn fused_activation(x: FloatTensor<Self>, activation: Activation) -> FloatTensor<Self>;

    /// `grad * d activation / dx` at every element of `x`.
    fn fused_activation_backward(
        x: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        activation: Activation,
    ) -> FloatTensor<Self>;
}

impl ActivationBackend for Flex {
    fn fused_activation(x: FloatTensor<Self>, activation: Activation) -> FloatTensor<Self> {
        use burn_flex::ops::unary::unary_op;
        count_pass();
        // One monomorphised loop per activation, so that each vectorizes on its own.
        match activation {
            Activation::Mish => unary_op(x, mish_f32, mish_f64),
            Activation::Gelu => unary_op(x, gelu_f32, gelu_f64),
            Activation::Tanh => unary_op(x, tanh_f32, tanh_f64),
        }
    }

    fn fused_activation_backward(
        x: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        activation: Activation,
    ) -> FloatTensor<Self> {
        use burn_flex::ops::binary::binary_op;
        count_pass();
        match activation {
            Activation::Mish => {
                binary_op(x, grad, |x, g| g * mish_grad_f32(x), |x, g| g * mish_grad_f64(x), None)
            }
            Activation::Gelu => {
                binary_op(x, grad, |x, g| g * gelu_grad_f32(x), |x, g| g * gelu_grad_f64(x), None)
            }
            Activation::Tanh => {
                binary_op(x, grad, |x, g| g * tanh_grad_f32(x), |x, g| g * tanh_grad_f64(x), None)
            }
        }
    }
}

/// The autodiff node of a fused activation; its state is the input.
#[derive(Debug)]
struct ActivationNode(Activation);

impl<B: Backend + ActivationBackend> Backward<B, 1> for ActivationNode {
    type State = FloatTensor<B>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [parent] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        if let Some(node) = parent {
            let input_grad = B::fused_activation_backward(ops.state, grad, self.0);
            grads.register::<B>(node.id, input_grad);
        }
    }
}

impl<B: Backend + ActivationBackend, C: CheckpointStrategy> ActivationBackend for Autodiff<B, C> {
    fn fused_activation(x: FloatTensor<Self>, activation: Activation) -> FloatTensor<Self> {
        let node = x.node();
        let x = x.into_primitive();
        match ActivationNode(activation).prepare::<C>([node]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let y = B::fused_activation(x.clone(), activation);
                prep.finish(x, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_activation(x, activation)),
        }
    }

    fn fused_activation_backward(
        x: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        activation: Activation,
    ) -> FloatTensor<Self> {
        let inner =
            B::fused_activation_backward(x.into_primitive(), grad.into_primitive(), activation);
        <Self as burn::backend::AutodiffBackend>::from_inner(inner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::form::FUSED_PASSES;
    use burn::tensor::{Device, TensorData};

    const BOTH: [Activation; 3] = [Activation::Mish, Activation::Gelu, Activation::Tanh];

    fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    fn close(ours: &[f32], theirs: &[f32], at: &[f32], what: &str) {
        for (i, (p, q)) in ours.iter().zip(theirs).enumerate() {
            assert!((p - q).abs() <= 1e-5 * (1.0 + q.abs()), "{what} at {}: {p} vs {q}", at[i]);
        }
    }

    #[test]
    fn the_fused_forms_match_burns_values_and_gradients() {
        let device = Device::flex().autodiff();
        let values: Vec<f32> = (-400..=400).map(|i| i as f32 * 0.075).collect();
        let n = values.len();
        let x = || Tensor::<1>::from_data(TensorData::new(values.clone(), [n]), &device);
        // A weighted sum, so that the upstream gradient is not all ones.
        let weights = Tensor::<1>::from_data(
            TensorData::new((0..n).map(|i| 1.0 + (i % 7) as f32 * 0.25).collect(), [n]),
            &device,
        );
        for activation in BOTH {
            let what = format!("{activation:?}");
            let (ours_x, theirs_x) = (x().require_grad(), x().require_grad());
            let passes = FUSED_PASSES.load(std::sync::atomic::Ordering::SeqCst);
            let ours = in_form(ours_x.clone(), activation, KernelForm::Fused);
            let theirs = in_form(theirs_x.clone(), activation, KernelForm::Burn);
            close(&to_vec(ours.clone().detach()), &to_vec(theirs.clone().detach()), &values, &what);
            let g_ours = (ours * weights.clone()).sum().backward();
            let g_theirs = (theirs * weights.clone()).sum().backward();
            close(
                &to_vec(ours_x.grad(&g_ours).unwrap()),
                &to_vec(theirs_x.grad(&g_theirs).unwrap()),
                &values,
                &format!("d {what} / dx"),
            );
            // The fused kernels ran, forward and backward (other tests may add passes).
            assert!(FUSED_PASSES.load(std::sync::atomic::Ordering::SeqCst) >= passes + 2);
        }
    }

    #[test]
    fn the_fused_forms_run_without_autodiff_and_on_strided_input() {
        let device = Device::flex();
        let x = Tensor::<2>::from_floats([[-3.0, 0.0], [1.0, 25.0]], &device);
        let t = x.clone().transpose(); // a strided view
        for activation in BOTH {
            let fused = to_vec(in_form(t.clone(), activation, KernelForm::Fused));
            let burns = to_vec(in_form(t.clone(), activation, KernelForm::Burn));
            close(&fused, &burns, &[-3.0, 1.0, 0.0, 25.0], &format!("{activation:?} of a view"));
            assert_eq!(in_form(x.clone(), activation, KernelForm::Fused).dims(), [2, 2]);
        }
    }

    #[test]
    fn other_backends_fall_back_to_burns_form() {
        #[allow(deprecated)]
        let device = Device::ndarray();
        let x = Tensor::<1>::from_floats([-1.0, 0.5, 2.0], &device);
        for activation in BOTH {
            let fused = to_vec(in_form(x.clone(), activation, KernelForm::Fused));
            assert_eq!(fused, to_vec(in_form(x.clone(), activation, KernelForm::Burn)));
        }
    }
}
