//! Fused CPU kernels for burn's flex backend, each with its own autodiff node: Mish
//! ([`fused_mish`]), the exact GELU ([`fused_gelu`]) and tanh ([`fused_tanh`]), one pass
//! forward and one backward where burn composes several element-wise ops and their backward
//! passes or calls the C library's scalar functions per element.
//!
//! A network chooses per op with a [`KernelForm`]: [`KernelForm::Burn`] is burn's composition
//! (the default, on every backend), [`KernelForm::Fused`] ours on flex and burn's elsewhere
//! (ndarray, wgpu, cuda). A fused kernel computes the same function rounded differently, so a
//! run trained with it leaves the bit-identical path of one trained with burn's: judge such a
//! change by a score's mean over training seeds. ssd-model (the diffusion network) and
//! ssd-critic (the Q heads) take their activations from here, ssd-baselines its GoFAR
//! discriminator's tanh, and the fused attention's softmax its exponential ([`exp_f32`], one
//! that vectorizes).
//!
//! [`fused_adam`] is burn's Adam in one pass per parameter on flex: the same operations on each
//! element in the same order, so its numbers are burn's bit for bit (unlike the activations),
//! and its state is burn's, so checkpoints of either load into the other.
//!
//! # Example
//!
//! Both forms of each activation, forward and backward, on flex:
//!
//! ```
//! use burn::tensor::{Device, Tensor};
//! use ssd_kernels::{KernelForm, gelu, mish, tanh};
//!
//! let device = Device::flex().autodiff();
//! let x = Tensor::<1>::from_floats([-2.0, -0.5, 0.0, 0.5, 2.0], &device).require_grad();
//! let activations: [fn(Tensor<1>, KernelForm) -> Tensor<1>; 3] = [gelu, mish, tanh];
//! for activation in activations {
//!     let fused = activation(x.clone(), KernelForm::Fused);
//!     let burns = activation(x.clone(), KernelForm::Burn);
//!     let difference = (fused.clone() - burns.clone()).abs().max().into_scalar::<f32>();
//!     assert!(difference < 1e-5);
//!     let (g_fused, g_burns) = (fused.sum().backward(), burns.sum().backward());
//!     let gradients = x.grad(&g_fused).unwrap() - x.grad(&g_burns).unwrap();
//!     assert!(gradients.abs().max().into_scalar::<f32>() < 1e-5);
//! }
//! assert_eq!("fused".parse::<KernelForm>()?, KernelForm::Fused);
//! # Ok::<(), ssd_kernels::UnknownKernelForm>(())
//! ```
#![deny(missing_docs)]

mod activation;
mod adam;
mod exp;
mod form;
mod gelu;
mod mish;
mod tanh;

pub use activation::{
    Activation, ActivationBackend, fused_gelu, fused_mish, fused_tanh, gelu, mish, tanh,
};
pub use adam::{AdamBackend, AdamStep, FusedAdam, fused_adam};
pub use exp::exp_f32;
pub use form::{KernelForm, UnknownKernelForm, on_flex};
