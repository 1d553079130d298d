//! The Fetch baselines and their settings: GoFAR's framework defaults per method
//! (`../shared/reference/baselines.md`, sec. 1 and 6).

use serde::{Deserialize, Serialize};

use crate::error::BaselineError;

/// A Fetch baseline of the paper's Tables 2-3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FetchMethod {
    /// Goal-conditioned supervised learning: the actor regressed onto the data's actions.
    Gcsl,
    /// Weighted GCSL: the regression weighted by `gamma^d * min(exp(A), 10)`, `A` from a TD critic.
    Wgcsl,
    /// Offline DDPG with HER relabelling: the actor ascends a TD critic.
    Ddpg,
    /// GoFAR: no relabelling; a discriminator's reward, the chi-square dual of occupancy
    /// matching for a value `V(s, g)`, and the regression weighted by `max(0, e + 1)`.
    Gofar,
    /// Actionable Models, offline: a TD critic with goal chaining (GoFAR's conservative term as
    /// an option), the actor ascending it.
    Am,
}

impl FetchMethod {
    /// Every Fetch method, in the paper's column order.
    pub const ALL: [FetchMethod; 5] = [
        FetchMethod::Gcsl,
        FetchMethod::Wgcsl,
        FetchMethod::Gofar,
        FetchMethod::Am,
        FetchMethod::Ddpg,
    ];

    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            FetchMethod::Gcsl => "gcsl",
            FetchMethod::Wgcsl => "wgcsl",
            FetchMethod::Ddpg => "ddpg",
            FetchMethod::Gofar => "gofar",
            FetchMethod::Am => "am",
        }
    }

    /// Whether the method learns a critic `Q(s, a, g)` by TD.
    pub fn has_critic(self) -> bool {
        matches!(self, FetchMethod::Wgcsl | FetchMethod::Ddpg | FetchMethod::Am)
    }
}

impl std::fmt::Display for FetchMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for FetchMethod {
    type Err = BaselineError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        FetchMethod::ALL.into_iter().find(|m| m.name() == s).ok_or_else(|| {
            let names: Vec<_> = FetchMethod::ALL.iter().map(|m| m.name()).collect();
            BaselineError::Settings(format!(
                "unknown Fetch baseline {s:?}; one of {}",
                names.join(", ")
            ))
        })
    }
}

/// What WGCSL's advantage `A = y - b` subtracts from the TD target `y`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WgcslAdvantage {
    /// `b = clip(Q(s, pi(s, g), g), -50, 0)`, the value of the actor's action (GoFAR's HEAD,
    /// commit "fix wgcsl implementation", 2022-10-04; the WGCSL paper's form). The default of
    /// records written before this setting existed, which all used it.
    #[default]
    Policy,
    /// `b = Q(s, a, g)` of the data's action: `A` is the TD error (GoFAR's code from June 2022,
    /// when its paper, whose WGCSL numbers the SSD paper's table shows, was published).
    /// [`FetchConfig::of`]'s choice: on FetchPush it scores the paper's WGCSL where `Policy`
    /// scores below GCSL (`docs/results.md`).
    TdError,
}

impl std::str::FromStr for WgcslAdvantage {
    type Err = BaselineError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "policy" => Ok(WgcslAdvantage::Policy),
            "td-error" => Ok(WgcslAdvantage::TdError),
            _ => Err(BaselineError::Settings(format!(
                "unknown WGCSL advantage {s:?}; one of policy, td-error"
            ))),
        }
    }
}

/// How Actionable Models' chained rows (the second half of a batch, goals permuted among them)
/// get their TD targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AmChaining {
    /// The method (Chebotar et al. 2021; the SSD paper's AM target): the reward recomputed at
    /// the permuted goal `g'`, the bootstrap `gamma Q'(s', pi'(s', g'), g')` at it too. The
    /// default, and that of records written before this setting existed.
    #[default]
    Method,
    /// GoFAR's code (`actionablemodel_agent.py`): the reward replaced by the online critic's
    /// `Q(s, a, g')` (no gradient) and the bootstrap on the row's goal before the permutation,
    /// `y = clip(Q(s, a, g') + gamma Q'(s', pi'(s', g), g), -50, 0)`: where `Q' < 0` it only
    /// pushes `Q(s, a, g')` down, toward the clip, so a permuted goal is valued as unreachable.
    GofarCode,
}

impl std::str::FromStr for AmChaining {
    type Err = BaselineError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "method" => Ok(AmChaining::Method),
            "gofar-code" => Ok(AmChaining::GofarCode),
            _ => Err(BaselineError::Settings(format!(
                "unknown AM chaining {s:?}; one of method, gofar-code"
            ))),
        }
    }
}

/// How GoFAR's discriminator draws its initial weights.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum DiscriminatorInit {
    /// Xavier-uniform weights and zero biases, as GoFAR's actor and value (`models.py`): ours,
    /// the default, and that of records written before this setting existed.
    #[default]
    Xavier,
    /// PyTorch's `nn.Linear` default, weights and biases `U(-1/sqrt(fan_in), 1/sqrt(fan_in))`:
    /// GoFAR's code (`discriminator.py` never applies its Xavier initialiser).
    Torch,
}

impl std::str::FromStr for DiscriminatorInit {
    type Err = BaselineError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "xavier" => Ok(DiscriminatorInit::Xavier),
            "torch" => Ok(DiscriminatorInit::Torch),
            _ => Err(BaselineError::Settings(format!(
                "unknown discriminator init {s:?}; one of xavier, torch"
            ))),
        }
    }
}

/// A Fetch baseline's settings ([`FetchConfig::of`]: GoFAR's for the method).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FetchConfig {
    /// The method.
    pub method: FetchMethod,
    /// Gradient updates (GoFAR: 100 epochs x 20 cycles x 20 = 40,000).
    pub updates: usize,
    /// Transitions per update (GoFAR: 512).
    pub batch_size: usize,
    /// Adam's learning rate of the actor (GoFAR: 5e-4 GCSL and WGCSL, 1e-3 DDPG).
    pub actor_lr: f64,
    /// Adam's learning rate of the critic (GoFAR: as the actor's).
    pub critic_lr: f64,
    /// Probability of relabelling a goal to a future achieved goal (GCSL, WGCSL: 1; DDPG: 0.5).
    pub future_p: f64,
    /// Hidden widths of the actor and the critic (GoFAR: 3 x 256).
    pub hidden: Vec<usize>,
    /// Discount (GoFAR: 0.98); TD targets are clipped to `[-1 / (1 - gamma), 0]`.
    pub gamma: f64,
    /// Polyak rate of the target networks (GoFAR: 0.05 ...)
    pub polyak: f64,
    /// ... every this many updates (GoFAR: 20, once per cycle).
    pub target_every: usize,
    /// DDPG's weight of the squared action in the actor's loss (GoFAR: 1).
    pub action_l2: f64,
    /// WGCSL's `gamma^d` factor in its weights (GoFAR's code: on; the WGCSL authors advise
    /// dropping it on the random datasets of the harder tasks).
    #[serde(default = "yes")]
    pub discount_weights: bool,
    /// WGCSL's advantage: as GoFAR's code had it when GoFAR published (the default), or as it
    /// has it now.
    #[serde(default)]
    pub advantage: WgcslAdvantage,
    /// Actionable Models' weight of the conservative term in the critic's loss (0, the SSD
    /// paper's AM loss, eq. L_Q, which has none; GoFAR's code: 1, which on FetchPush held AM at
    /// the success of random actions: 0.04 against 0.84 at 0 on training seed 0).
    pub conservative_weight: f64,
    /// Actionable Models' targets of its chained rows.
    #[serde(default)]
    pub am_chaining: AmChaining,
    /// GoFAR's discriminator: Adam's learning rate (5e-4) ...
    pub discriminator_lr: f64,
    /// ... and the weight of its gradient penalty (0.01).
    pub gradient_penalty: f64,
    /// ... and its initial weights.
    #[serde(default)]
    pub discriminator_init: DiscriminatorInit,
    /// GoFAR: a cap on its regression weights, `w = min(max(0, e + 1), cap)` (`None`: none, as
    /// GoFAR's chi-square; ours, a diagnostic: on FetchPush its weights concentrate on a few
    /// rows as the success falls).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gofar_weight_cap: Option<f64>,
    /// Adam's epsilon of every optimiser (`None`: burn's default, 1e-5, that of records written
    /// before this setting existed; GoFAR's code: PyTorch's default, 1e-8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adam_epsilon: Option<f64>,
    /// Seed of the weights and of every batch.
    pub seed: u64,
    /// Train and act on the first this many observation dims only (`None`: all of them, as
    /// GoFAR; SSD's Fetch configs keep 11, the authors' choice).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_obs_dims: Option<usize>,
}

fn yes() -> bool {
    true
}

impl FetchConfig {
    /// A fresh Adam optimiser with these settings' epsilon.
    pub(crate) fn adam(&self) -> burn::optim::ModuleOptimizer {
        ssd_critic::adam(self.adam_epsilon)
    }
}

impl FetchConfig {
    /// `method`'s settings under a profile of the reproduction grid: GoFAR's for `quick` and
    /// `paper` alike (the paper's Fetch columns are GoFAR's runs, cheap enough for a CPU), and
    /// for `smoke` 20 updates of batch 16 on one hidden layer of 32, to show that every stage
    /// runs.
    pub fn for_profile(method: FetchMethod, profile: &str) -> Self {
        let gofar = FetchConfig::of(method);
        match profile {
            "smoke" => FetchConfig { updates: 20, batch_size: 16, hidden: vec![32], ..gofar },
            _ => gofar,
        }
    }

    /// GoFAR's settings for `method` (its `train.py` defaults and per-method table).
    pub fn of(method: FetchMethod) -> Self {
        let (lr, future_p) = match method {
            FetchMethod::Gcsl | FetchMethod::Wgcsl => (5e-4, 1.0),
            FetchMethod::Ddpg | FetchMethod::Am => (1e-3, 0.5),
            FetchMethod::Gofar => (1e-3, 0.0),
        };
        FetchConfig {
            method,
            updates: 40_000,
            batch_size: 512,
            actor_lr: lr,
            critic_lr: lr,
            future_p,
            hidden: vec![256, 256, 256],
            gamma: 0.98,
            polyak: 0.05,
            target_every: 20,
            action_l2: 1.0,
            discount_weights: true,
            advantage: WgcslAdvantage::TdError,
            conservative_weight: 0.0,
            am_chaining: AmChaining::Method,
            discriminator_lr: 5e-4,
            gradient_penalty: 0.01,
            discriminator_init: DiscriminatorInit::Xavier,
            gofar_weight_cap: None,
            adam_epsilon: None,
            seed: 0,
            keep_obs_dims: None,
        }
    }

    /// The settings checked against their ranges; returns the observation dims kept of
    /// `obs_dim`.
    pub fn check(&self, obs_dim: usize) -> Result<usize, BaselineError> {
        let bad = |m: String| Err(BaselineError::Settings(format!("{}: {m}", self.method)));
        if self.updates == 0 || self.batch_size == 0 || self.target_every == 0 {
            return bad(format!(
                "updates, batch_size and target_every must be > 0, got {}, {} and {}",
                self.updates, self.batch_size, self.target_every
            ));
        }
        if !(self.actor_lr > 0.0 && self.critic_lr > 0.0 && self.discriminator_lr > 0.0) {
            return bad(format!(
                "learning rates must be > 0, got {}, {} and {}",
                self.actor_lr, self.critic_lr, self.discriminator_lr
            ));
        }
        let gamma_ok = self.gamma > 0.0 && self.gamma < 1.0;
        let polyak_ok = self.polyak > 0.0 && self.polyak <= 1.0;
        if !(gamma_ok && polyak_ok) {
            return bad(format!(
                "gamma must be in (0, 1) and polyak in (0, 1], got {} and {}",
                self.gamma, self.polyak
            ));
        }
        if !(self.conservative_weight >= 0.0 && self.conservative_weight.is_finite()) {
            return bad(format!(
                "conservative_weight must be >= 0 and finite, got {}",
                self.conservative_weight
            ));
        }
        if let Some(cap) = self.gofar_weight_cap
            && !(cap > 0.0 && cap.is_finite())
        {
            return bad(format!("gofar_weight_cap must be > 0 and finite, got {cap}"));
        }
        if let Err(m) = ssd_critic::check_adam_epsilon(self.adam_epsilon) {
            return bad(m);
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad(format!("hidden widths must be > 0, got {:?}", self.hidden));
        }
        let keep = self.keep_obs_dims.unwrap_or(obs_dim);
        if keep == 0 || keep > obs_dim {
            return bad(format!("keep_obs_dims must be in 1..={obs_dim}, got {keep}"));
        }
        Ok(keep)
    }
}
