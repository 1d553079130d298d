//! Which form of an operation a network computes: burn's generic composition of tensor ops, or
//! a fused kernel of ours for the flex CPU backend ([`crate::fused_mish`],
//! [`crate::temporal_im2col`], [`crate::multi_head_attention`]). A fused kernel computes the same function, rounded differently,
//! so a run trained with it leaves the bit-identical path of one trained with burn's; on other
//! backends than flex (ndarray, wgpu, cuda) the fused form falls back to burn's.

/// burn's composition or our fused kernel (`model.mish`, `model.im2col`, `model.attention` in configs).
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
    type Err = crate::ModelError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [KernelForm::Burn, KernelForm::Fused].into_iter().find(|m| m.name() == s).ok_or_else(|| {
            crate::ModelError::InvalidConfig(format!("kernel form {s:?}: expected burn or fused"))
        })
    }
}

/// Whether `device` (with or without autodiff) is flex's, where the fused kernels run.
pub(crate) fn on_flex(device: &burn::tensor::Device) -> bool {
    device.clone().without_autodiff() == burn::tensor::Device::flex()
}
