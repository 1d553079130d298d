//! Which form of an operation a network computes: burn's generic composition of tensor ops, or
//! a fused kernel of ours for the flex CPU backend ([`crate::fused_mish`], [`crate::fused_gelu`],
//! and ssd-model's im2col and attention). A fused kernel computes the same function, rounded
//! differently, so a run trained with it leaves the bit-identical path of one trained with
//! burn's; on other backends than flex (ndarray, wgpu, cuda) the fused form falls back to burn's.

/// burn's composition or our fused kernel (`model.mish`, `model.gelu`, `model.im2col`,
/// `model.attention` and `critic.mish` in ssd-train's configs).
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum KernelForm {
    /// burn's composition of tensor ops, each with its own backward pass: the scores of the
    /// README were trained with it unless their profile says otherwise.
    #[default]
    Burn,
    /// One fused pass forward and one backward on flex; burn's composition elsewhere.
    Fused,
}

impl KernelForm {
    /// The name used in configs and on command lines (`burn`, `fused`).
    pub fn name(self) -> &'static str {
        match self {
            KernelForm::Burn => "burn",
            KernelForm::Fused => "fused",
        }
    }
}

impl std::fmt::Display for KernelForm {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for KernelForm {
    type Err = UnknownKernelForm;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [KernelForm::Burn, KernelForm::Fused]
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| UnknownKernelForm(s.to_string()))
    }
}

/// A kernel form's name that is neither `burn` nor `fused`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("kernel form {0:?}: expected burn or fused")]
pub struct UnknownKernelForm(pub String);

/// Whether `device` (with or without autodiff) is flex's, where the fused kernels run.
pub fn on_flex(device: &burn::tensor::Device) -> bool {
    device.clone().without_autodiff() == burn::tensor::Device::flex()
}

/// Passes of the fused kernels (forward and backward) so far, so that tests can tell they ran.
#[cfg(test)]
pub(crate) static FUSED_PASSES: std::sync::atomic::AtomicUsize =
    std::sync::atomic::AtomicUsize::new(0);

/// Counts one pass of a fused kernel (in tests; nothing otherwise).
pub(crate) fn count_pass() {
    #[cfg(test)]
    FUSED_PASSES.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
}
