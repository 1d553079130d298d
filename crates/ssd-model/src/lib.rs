//! SSD's value- and goal-conditioned diffusion model, on any burn backend.
//!
//! The paper's `pi_theta(x | s_t, g, v)` (Section 3.1): a DDPM over sub-trajectories of `h + 1`
//! tokens `[state | action]`, whose denoiser is the Condition-Prompted-Unet, a U-net of
//! transformer stages with the goal `g` and the target value `v` as prompt tokens. The current
//! state enters by inpainting the first token.
//!
//! - [`ConditionPromptedUnet`], built from a [`UnetConfig`] ([`UnetPreset`]: tiny, small, paper)
//!   and a [`TrajectoryShape`];
//! - [`Diffusion`]: the cosine-schedule DDPM with the weighted epsilon loss and batched,
//!   seeded ancestral sampling ([`DiffusionConfig`], [`Conditions`]);
//! - [`Ema`]: the moving average of the weights used for planning;
//! - [`checkpoint`]: safetensors files with the config and normaliser in the header;
//! - [`reinitialize`]: seeded, backend-independent initial weights;
//! - [`KernelForm`]: burn's composition of an op or our fused kernel on flex, for Mish
//!   ([`fused_mish`]) and the exact GELU ([`fused_gelu`], both from ssd-kernels), the temporal
//!   convolution's im2col ([`temporal_im2col`]) and multi-head self-attention
//!   ([`multi_head_attention`]);
//! - [`BackendKind`]: `flex` (default, pure-Rust CPU), `ndarray`, `wgpu` (feature `wgpu`),
//!   `cuda` (feature `cuda`).
//!
//! This crate is pure maths on burn 0.22: it knows nothing of MuJoCo or HDF5. burn picks the
//! backend by device at run time; train on `device.autodiff()`, sample on the plain device.
//!
//! # Example
//!
//! One training step and one batched sample with the tiny preset:
//!
//! ```
//! use burn::module::Module;
//! use burn::optim::{AdamConfig, GradientsParams};
//! use burn::tensor::{Tensor, Distribution};
//! use rand::SeedableRng;
//! use ssd_model::{BackendKind, Conditions, Diffusion, DiffusionConfig, TrajectoryShape, UnetPreset};
//!
//! let shape = TrajectoryShape { obs_dim: 4, action_dim: 2, goal_dim: 2, horizon: 8 };
//! let device = BackendKind::Flex.device()?;
//! let train_device = device.clone().autodiff();
//! let model = UnetPreset::Tiny.config().init(&shape, &train_device)?;
//! let diffusion = Diffusion::new(DiffusionConfig::default(), shape)?;
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//!
//! // A batch of 3 normalised trajectories [B, h + 1, obs + act] and their conditions.
//! let x0 = Tensor::<3>::random([3, 9, 6], Distribution::Uniform(-1.0, 1.0), &train_device);
//! let conditions = Conditions {
//!     state: x0.clone().narrow(1, 0, 1).narrow(2, 0, 4).squeeze_dim::<2>(1),
//!     goal: Tensor::zeros([3, 2], &train_device),
//!     value: Tensor::ones([3, 1], &train_device),
//! };
//! let loss = diffusion.loss(&model, x0, &conditions, &mut rng)?;
//! let mut optim = AdamConfig::new().init();
//! let grads = GradientsParams::from_grads(loss.backward(), &model);
//! let model = optim.step(2e-4, model, grads);
//!
//! // Plan for 2 states at once, without autodiff.
//! let planner = model.valid();
//! let conditions = Conditions::from_rows(&[0.1; 8], &[0.5; 4], &[0.2, 0.2], &shape, &device)?;
//! let plans = diffusion.sample(&planner, &conditions, &mut rng)?;
//! assert_eq!(plans.dims(), [2, 9, 6]);
//! # Ok::<(), ssd_model::ModelError>(())
//! ```
//!
//! # Crate features
//!
//! - `wgpu`: adds burn's wgpu backend ([`BackendKind::Wgpu`]).
//! - `cuda`: adds burn's CUDA backend ([`BackendKind::Cuda`]); it builds without a CUDA toolkit
//!   (but downloads Tracel's LLVM bundle from GitHub while it builds) and loads the driver's
//!   libraries when a CUDA device is first used.
#![deny(missing_docs)]

mod attention;
mod backend;
pub mod checkpoint;
mod diffusion;
mod ema;
mod error;
mod im2col;
mod init;
mod unet;

pub use attention::{AttentionBackend, multi_head_attention};
pub use backend::BackendKind;
pub use diffusion::{
    ActionWeightSteps, ClassifierGuide, Conditions, Diffusion, DiffusionConfig, Guidance,
    NoiseSchedule, Prediction, Prompts,
};
pub use ema::{Ema, EmaConfig};
pub use error::ModelError;
pub use im2col::{Im2colBackend, temporal_im2col};
pub use init::reinitialize;
pub use ssd_kernels::{
    Activation, ActivationBackend, KernelForm, UnknownKernelForm, fused_gelu, fused_mish, gelu,
    mish,
};
pub use unet::{
    ConditionPromptedUnet, PositionalEmbedding, TrajectoryShape, UnetConfig, UnetPreset,
};
