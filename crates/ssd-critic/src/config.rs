//! The critic's options, with the paper's values as defaults.

use serde::{Deserialize, Serialize};
use ssd_kernels::KernelForm;

use crate::error::CriticError;

/// How the target `y` is built for a goal outside the window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetKind {
    /// Multi-step goal chaining at `t + 1` (paper, equation 5): `gamma * Q'(s_{t+1}, a', g')`.
    #[default]
    GoalChaining,
    /// The naive target the paper rejects for over-estimation:
    /// `max_{1 <= k' <= h} gamma^k' * Q'(s_{t+k'}, a'_{k'}, g')`.
    MaxOverK,
    /// No chaining: a goal outside the window has target 0 (HER-style relabelling alone).
    InWindowOnly,
}

/// Where the next action `a'` of the bootstrapped target comes from. The critic takes `a'` from
/// the batch either way; this names which one the caller must put there.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NextActionSource {
    /// `a' ~ pi_theta(. | s_{t+1}, g')`, sampled from the diffusion model (the paper).
    Policy,
    /// `a' = a_{t+1}` from the dataset (the authors' code; the default: it costs no sampling).
    #[default]
    Dataset,
}

/// How the two target heads are combined in a bootstrapped target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetHeads {
    /// The smaller of the two (clipped double Q; the default).
    #[default]
    Min,
    /// Their mean.
    Mean,
}

/// The authors' conservative term: for each state, `n_actions` uniform random actions, one of
/// them drawn with probabilities softmax(Q), and a penalty `weight * (mean Q of the drawn)^2`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConservativeConfig {
    /// Random actions per state (authors: 10).
    pub n_actions: usize,
    /// Weight of the penalty.
    pub weight: f32,
    /// Random actions are uniform in `[-action_bound, action_bound]` per dimension.
    pub action_bound: f32,
}

impl Default for ConservativeConfig {
    fn default() -> Self {
        ConservativeConfig { n_actions: 10, weight: 1.0, action_bound: 1.0 }
    }
}

/// The goal-conditioned action value `Q_phi(s, a, g)` and how it is trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CriticConfig {
    /// Hidden widths of each Q head's MLP, Mish between layers (paper code: 256, 256, 256).
    pub hidden: Vec<usize>,
    /// Adam learning rate (paper: 2e-4).
    pub learning_rate: f64,
    /// Discount `gamma` (paper: 0.98; authors' code: 0.99).
    pub gamma: f64,
    /// Polyak rate of the target heads (paper code: 0.005).
    pub tau: f64,
    /// Update the target heads every this many critic steps (paper code: 10).
    pub target_every: usize,
    /// The target for goals outside the window.
    #[serde(default)]
    pub target: TargetKind,
    /// Which next action the caller provides.
    #[serde(default)]
    pub next_action: NextActionSource,
    /// How the target heads are combined.
    #[serde(default)]
    pub target_heads: TargetHeads,
    /// The authors' conservative regulariser; off (`None`) by default.
    #[serde(default)]
    pub conservative: Option<ConservativeConfig>,
    /// Critic updates per iteration of Algorithm 1, each on a batch of its own (ours; the paper
    /// and the authors: 1). Critic updates cost little beside the diffusion model's, and the
    /// value must propagate far: see `ssd diagnose critic-fit`. 0: the critic is not trained
    /// (Diffuser, whose model takes no value).
    #[serde(default = "one")]
    pub updates_per_step: usize,
    /// Feed the heads normalised inputs (ours): each of `[s | a | g]` mapped by the dataset's
    /// normalisers, which the trainer hands over ([`crate::Critic::set_input_scaling`]). The
    /// paper is silent and the authors' critic sees raw values; on Fetch, whose positions vary
    /// by centimetres around offsets of a metre, raw inputs leave the critic near its mean.
    #[serde(default)]
    pub normalize_inputs: bool,
    /// Steps `n` of goal chaining: an outside goal's target bootstraps `n` steps along the
    /// window, `gamma^n * Q'(s_{t+n}, a_{t+n}, g')` (ours; the paper's equation 5 and the
    /// authors: 1). Each sweep of the target heads then shrinks a wrong value by `gamma^n`
    /// instead of `gamma`; `n` must not exceed the window's `h`, and `a_{t+n}` is the
    /// dataset's, so `n > 1` needs `next_action = "dataset"`.
    #[serde(default = "one")]
    pub chain_steps: usize,
    /// Which Mish the heads compute between their layers: burn's composition (the default) or
    /// the fused one-pass form of ssd-kernels (flex; the same function rounded differently, so
    /// a run leaves the bit-identical path of one with burn's).
    #[serde(default, skip_serializing_if = "is_burn")]
    pub mish: KernelForm,
    /// Adam's epsilon (unset: burn's default, 1e-5, that of every run before this setting; the
    /// authors' PyTorch Adam: 1e-8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adam_epsilon: Option<f64>,
}

/// A fresh Adam optimiser with `epsilon`, or burn's default (1e-5) where it is `None` (PyTorch's,
/// in the SSD and GoFAR authors' code: 1e-8). The critic's, the trainer's and the baselines'.
/// It is burn's Adam (`burn::optim::AdamConfig`, betas 0.9 and 0.999) computed in one pass per
/// parameter on flex ([`ssd_kernels::fused_adam`]: the same numbers bit for bit, burn's state).
pub fn adam(epsilon: Option<f64>) -> burn::optim::ModuleOptimizer {
    ssd_kernels::fused_adam(epsilon.map(|eps| eps as f32))
}

/// `Ok` unless `epsilon` is set outside (0, 1); the error names the setting `adam_epsilon`.
pub fn check_adam_epsilon(epsilon: Option<f64>) -> Result<(), String> {
    match epsilon {
        Some(eps) if !(eps > 0.0 && eps < 1.0) => {
            Err(format!("adam_epsilon must be in (0, 1), got {eps}"))
        }
        _ => Ok(()),
    }
}

fn is_burn(form: &KernelForm) -> bool {
    *form == KernelForm::Burn
}

fn one() -> usize {
    1
}

impl Default for CriticConfig {
    fn default() -> Self {
        CriticConfig {
            hidden: vec![256, 256, 256],
            learning_rate: 2e-4,
            gamma: 0.98,
            tau: 0.005,
            target_every: 10,
            target: TargetKind::GoalChaining,
            next_action: NextActionSource::Dataset,
            target_heads: TargetHeads::Min,
            conservative: None,
            updates_per_step: 1,
            normalize_inputs: false,
            chain_steps: 1,
            mish: KernelForm::Burn,
            adam_epsilon: None,
        }
    }
}

impl CriticConfig {
    /// A fresh Adam optimiser with this config's epsilon.
    pub fn adam(&self) -> burn::optim::ModuleOptimizer {
        adam(self.adam_epsilon)
    }

    /// Checks the numbers.
    pub fn validate(&self) -> Result<(), CriticError> {
        let bad = |m: String| Err(CriticError::InvalidConfig(m));
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad(format!("hidden widths must be non-empty and positive: {:?}", self.hidden));
        }
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return bad(format!("gamma must be in (0, 1], got {}", self.gamma));
        }
        if !(self.tau > 0.0 && self.tau <= 1.0) {
            return bad(format!("tau must be in (0, 1], got {}", self.tau));
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad(format!("learning_rate must be positive, got {}", self.learning_rate));
        }
        if self.target_every == 0 {
            return bad("target_every must be positive".to_string());
        }
        check_adam_epsilon(self.adam_epsilon).map_err(CriticError::InvalidConfig)?;
        if self.chain_steps == 0 {
            return bad("chain_steps must be at least 1 (1: the paper's goal chaining)".into());
        }
        if self.chain_steps > 1 && self.next_action == NextActionSource::Policy {
            return bad(format!(
                "chain_steps = {} bootstraps with the dataset's a_(t+n); next_action = \"policy\" \
                 samples a' at s_(t+1) only: use chain_steps = 1 or next_action = \"dataset\"",
                self.chain_steps
            ));
        }
        if let Some(c) = &self.conservative
            && (c.n_actions == 0
                || !c.weight.is_finite()
                || c.action_bound.is_nan()
                || c.action_bound <= 0.0)
        {
            return bad(format!(
                "conservative needs n_actions > 0, finite weight, bound > 0: {c:?}"
            ));
        }
        Ok(())
    }
}
