//! SSD's value- and goal-conditioned diffusion model, on any burn backend.
//!
//! This crate is pure maths on burn 0.22: it knows nothing of MuJoCo or HDF5. burn picks the
//! backend by device at run time; [`BackendKind`] names the ones we support: `flex` (default,
//! pure-Rust CPU), `ndarray` (older pure-Rust CPU) and `wgpu` (GPU, behind the `wgpu` feature).
//!
//! The Condition-Prompted-Unet and the DDPM of the paper (Section 3.1) arrive with their issue;
//! today the crate provides the backend selection the rest of the project uses.
//!
//! # Example
//!
//! ```
//! use burn::tensor::Tensor;
//! use ssd_model::BackendKind;
//!
//! let device = BackendKind::default().device()?; // flex
//! let x = Tensor::<2>::ones([2, 3], &device);
//! assert_eq!(x.sum().into_scalar::<f32>(), 6.0);
//! # Ok::<(), ssd_model::ModelError>(())
//! ```
//!
//! # Crate features
//!
//! - `wgpu`: adds burn's wgpu backend ([`BackendKind::Wgpu`]).
#![deny(missing_docs)]

mod backend;
mod error;

pub use backend::BackendKind;
pub use error::ModelError;
