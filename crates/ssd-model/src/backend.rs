//! Choosing the burn backend at run time.
//!
//! burn 0.22 has no backend type parameter: a tensor lives on a [`Device`], and the device says
//! which backend computes. This module maps our backend names to devices.
//!
//! We never use `Device::default()`: with wgpu compiled in it prefers wgpu, and on a machine with
//! Mesa GL but no Vulkan driver burn-wgpu hangs instead of failing. The backend is always named
//! explicitly (flex unless the user asks otherwise).

use std::fmt;
use std::str::FromStr;

use burn::tensor::Device;

use crate::error::ModelError;

/// A burn backend this crate can run on (in configs: `"flex"`, `"ndarray"`, `"wgpu"`, `"cuda"`).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// burn-flex, burn's pure-Rust CPU backend: the default (faster than ndarray here; see the
    /// README's measurement).
    #[default]
    Flex,
    /// burn-ndarray, the older pure-Rust CPU backend (deprecated by burn, kept selectable).
    Ndarray,
    /// burn-wgpu (Vulkan, Metal, DX12; lavapipe on CPU-only machines). Needs the `wgpu` feature.
    Wgpu,
    /// burn-cuda (NVIDIA GPUs; CubeCL's CUDA runtime, which loads the driver's libraries at run
    /// time, so the build needs no CUDA toolkit). Needs the `cuda` feature.
    Cuda,
}

impl BackendKind {
    /// Every backend, compiled in or not.
    pub const ALL: [BackendKind; 4] =
        [BackendKind::Flex, BackendKind::Ndarray, BackendKind::Wgpu, BackendKind::Cuda];

    /// The name used in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            BackendKind::Flex => "flex",
            BackendKind::Ndarray => "ndarray",
            BackendKind::Wgpu => "wgpu",
            BackendKind::Cuda => "cuda",
        }
    }

    /// Whether this build can run the backend.
    pub fn is_compiled(self) -> bool {
        match self {
            BackendKind::Flex | BackendKind::Ndarray => true,
            BackendKind::Wgpu => cfg!(feature = "wgpu"),
            BackendKind::Cuda => cfg!(feature = "cuda"),
        }
    }

    /// The device for this backend, without autodiff (call `.autodiff()` on it to train).
    ///
    /// For wgpu the device is lazy: the adapter is picked on first use, by wgpu's heuristics
    /// (override with `CUBECL_WGPU_DEFAULT_DEVICE`). For CUDA it is the first GPU.
    pub fn device(self) -> Result<Device, ModelError> {
        match self {
            BackendKind::Flex => Ok(Device::flex()),
            #[allow(deprecated)] // burn deprecates ndarray; users asked to keep it selectable
            BackendKind::Ndarray => Ok(Device::ndarray()),
            BackendKind::Wgpu => wgpu_device(),
            BackendKind::Cuda => cuda_device(),
        }
    }

    /// Whether the backend runs on a GPU (its work is queued: wait with [`Device::sync`] before
    /// reading a clock).
    pub fn is_gpu(self) -> bool {
        matches!(self, BackendKind::Wgpu | BackendKind::Cuda)
    }
}

#[cfg(feature = "wgpu")]
fn wgpu_device() -> Result<Device, ModelError> {
    Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice))
}

#[cfg(not(feature = "wgpu"))]
fn wgpu_device() -> Result<Device, ModelError> {
    Err(ModelError::BackendNotCompiled { backend: "wgpu", feature: "wgpu" })
}

#[cfg(feature = "cuda")]
fn cuda_device() -> Result<Device, ModelError> {
    Ok(Device::cuda(0))
}

#[cfg(not(feature = "cuda"))]
fn cuda_device() -> Result<Device, ModelError> {
    Err(ModelError::BackendNotCompiled { backend: "cuda", feature: "cuda" })
}

impl fmt::Display for BackendKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for BackendKind {
    type Err = ModelError;

    fn from_str(s: &str) -> Result<Self, ModelError> {
        BackendKind::ALL.into_iter().find(|b| b.name() == s).ok_or_else(|| {
            ModelError::UnknownBackend {
                name: s.to_string(),
                known: BackendKind::ALL.map(BackendKind::name).join(", "),
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Tensor;

    #[test]
    fn names_round_trip() {
        for b in BackendKind::ALL {
            assert_eq!(b.name().parse::<BackendKind>().unwrap(), b);
        }
        let err = "rocm".parse::<BackendKind>().unwrap_err().to_string();
        assert!(err.contains("rocm") && err.contains("flex, ndarray, wgpu, cuda"), "{err}");
    }

    #[test]
    fn cpu_backends_compute_the_same_gradient() {
        // d/dx sum(x^2 * 3) = 6x.
        for b in [BackendKind::Flex, BackendKind::Ndarray] {
            let device = b.device().unwrap().autodiff();
            let x = Tensor::<1>::from_floats([1.0, -2.0, 0.5], &device).require_grad();
            let grads = x.clone().powi_scalar(2).mul_scalar(3.0).sum().backward();
            let g = x.grad(&grads).unwrap().into_data().try_to_vec::<f32>().unwrap();
            assert_eq!(g, vec![6.0, -12.0, 3.0], "{b}");
        }
    }

    #[cfg(not(feature = "wgpu"))]
    #[test]
    fn wgpu_without_the_feature_is_a_clear_error() {
        let err = BackendKind::Wgpu.device().unwrap_err().to_string();
        assert!(err.contains("--features wgpu"), "{err}");
    }

    #[cfg(not(feature = "cuda"))]
    #[test]
    fn cuda_without_the_feature_is_a_clear_error() {
        let err = BackendKind::Cuda.device().unwrap_err().to_string();
        assert!(err.contains("--features cuda"), "{err}");
    }
}
