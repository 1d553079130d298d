//! What the Fetch methods share: a batch as tensors, the actor with its optimiser, and for the
//! methods with a critic ([`crate::nets::QNet`]), its TD target `clip(r + gamma Q'(s', pi'(s', g), g), -1 / (1 - gamma), 0)` from the target
//! networks, and their Polyak steps.

use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use ssd_critic::soft_update;
use ssd_data::{FETCH_ACTION_DIM, FETCH_GOAL_DIM};

use crate::config::{FetchConfig, FetchMethod};
use crate::error::BaselineError;
use crate::her::Transitions;
use crate::nets::{GofarNets, QNet};
use crate::policy::Actor;

/// One sampled batch as tensors, its observations and goals normalised: on the training
/// (autodiff) device, but for what only the target networks read, on the plain device.
pub(crate) struct Batch {
    /// `[B, obs + goal]`: `[s | g]`.
    pub x: Tensor<2>,
    /// `[B, obs + goal]`: `[s' | g]`, on the plain device.
    pub x_next: Tensor<2>,
    /// `[s' | g]` with the goals before Actionable Models' chaining permuted them, on the plain
    /// device (`None` for a batch never chained).
    pub x_next_unchained: Option<Tensor<2>>,
    /// The data's actions `[B, 4]`.
    pub actions: Tensor<2>,
    /// Rewards `[B, 1]` in {-1, 0}, on the plain device.
    pub rewards: Tensor<2>,
    /// `gamma^d` of each row's relabelling offset `d`, `[B, 1]`.
    pub discounts: Tensor<2>,
    /// `[s_0 | g]`, the row's episode's first state.
    pub x_first: Tensor<2>,
    /// `[ag_t | g]`.
    pub achieved_goal: Tensor<2>,
    /// `[g | g]`.
    pub goal_goal: Tensor<2>,
    /// [`Transitions::last_tenth`]: rows of the file's expert episodes (diagnostics only).
    pub last_tenth: Vec<bool>,
}

impl Batch {
    /// The tensors of `t` (normalised already), `od` observation dims per row, on the training
    /// `device` and the `plain` one.
    pub fn new(
        t: &Transitions,
        od: usize,
        gamma: f64,
        (device, plain): (&Device, &Device),
    ) -> Self {
        let b = t.rewards.len();
        // Each row of `first` (`width` wide) followed by the row's goal in `goals`.
        let with_goals = |first: &[f32], width: usize, goals: &[f32], device: &Device| {
            let mut rows = Vec::with_capacity(b * (width + FETCH_GOAL_DIM));
            for i in 0..b {
                rows.extend_from_slice(&first[i * width..(i + 1) * width]);
                rows.extend_from_slice(&goals[i * FETCH_GOAL_DIM..(i + 1) * FETCH_GOAL_DIM]);
            }
            Tensor::<2>::from_data(TensorData::new(rows, [b, width + FETCH_GOAL_DIM]), device)
        };
        let with_goal = |first: &[f32], width: usize, device: &Device| {
            with_goals(first, width, &t.goals, device)
        };
        let column = |v: Vec<f32>, device: &Device| {
            Tensor::<2>::from_data(TensorData::new(v, [b, 1]), device)
        };
        let discounts = t.offsets.iter().map(|&d| gamma.powi(d as i32) as f32).collect();
        Batch {
            x: with_goal(&t.obs, od, device),
            x_next: with_goal(&t.next_obs, od, plain),
            x_next_unchained: t
                .unchained_goals
                .as_ref()
                .map(|g| with_goals(&t.next_obs, od, g, plain)),
            actions: Tensor::from_data(
                TensorData::new(t.actions.clone(), [b, FETCH_ACTION_DIM]),
                device,
            ),
            rewards: column(t.rewards.clone(), plain),
            discounts: column(discounts, device),
            x_first: with_goal(&t.first_obs, od, device),
            achieved_goal: with_goal(&t.achieved, FETCH_GOAL_DIM, device),
            goal_goal: with_goal(&t.goals, FETCH_GOAL_DIM, device),
            last_tenth: t.last_tenth.clone(),
        }
    }
}

/// The critic and the target networks (on the plain device) of the methods that learn one.
pub(crate) struct Critics {
    pub online: QNet,
    pub target: QNet,
    pub actor_target: Actor,
    optim: ModuleOptimizer,
}

/// A method's update of the learner's networks on a batch.
pub(crate) type UpdateRule = fn(&mut Learner, &Batch) -> Result<Losses, BaselineError>;

/// The losses of one update.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Losses {
    pub actor: f32,
    pub critic: Option<f32>,
}

/// The networks being trained, their optimisers and the update count.
pub(crate) struct Learner {
    pub config: FetchConfig,
    /// The training device.
    device: Device,
    pub actor: Actor,
    actor_optim: ModuleOptimizer,
    pub critic: Option<Critics>,
    /// GoFAR's value and discriminator.
    pub gofar: Option<GofarNets>,
    steps: usize,
}

impl Learner {
    /// Fresh networks for `od` observation dims on the (autodiff) `device`; the target networks
    /// live on its plain form.
    pub fn new(config: &FetchConfig, od: usize, device: &Device) -> Self {
        let widths = |d_in: usize, d_out: usize| -> Vec<usize> {
            std::iter::once(d_in).chain(config.hidden.iter().copied()).chain([d_out]).collect()
        };
        let actor = Actor::new(&widths(od + FETCH_GOAL_DIM, FETCH_ACTION_DIM), config.seed, device);
        let critic = config.method.has_critic().then(|| {
            let online =
                QNet::new(&widths(od + FETCH_GOAL_DIM + FETCH_ACTION_DIM, 1), config.seed, device);
            Critics {
                target: online.valid(),
                online,
                actor_target: actor.valid(),
                optim: config.adam(),
            }
        });
        let gofar =
            (config.method == FetchMethod::Gofar).then(|| GofarNets::new(config, od, device));
        let actor_optim = config.adam();
        let device = device.clone();
        Learner { config: config.clone(), device, actor, actor_optim, critic, gofar, steps: 0 }
    }

    /// One update of `batch` by the method's `rule`; then, every `target_every` updates, the
    /// Polyak step of the target networks.
    pub fn update(&mut self, batch: &Batch, rule: UpdateRule) -> Result<Losses, BaselineError> {
        self.steps += 1;
        let losses = rule(self, batch)?;
        if self.steps.is_multiple_of(self.config.target_every) {
            let tau = self.config.polyak;
            if let Some(c) = self.critic.as_mut() {
                c.target = soft_update(c.target.clone(), &c.online, tau);
                c.actor_target = soft_update(c.actor_target.clone(), &self.actor, tau);
            }
            if let Some(g) = self.gofar.as_mut() {
                g.value_target = soft_update(g.value_target.clone(), &g.value, tau);
            }
        }
        Ok(losses)
    }

    /// Updates so far (counting the one under way).
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Writes the networks, their optimisers' state, the update count and GoFAR's stream into
    /// the folder `dir` (one file each).
    pub fn save(&self, dir: &std::path::Path) -> Result<(), BaselineError> {
        use crate::checkpoint::io_error;
        use ssd_model::checkpoint::save_pack;
        let optim = |o: &ModuleOptimizer, file: &str| {
            let path = dir.join(file);
            o.save(&path).map_err(|e| io_error(&path, e))
        };
        save_pack(&self.actor, &dir.join("actor.bpk"))?;
        optim(&self.actor_optim, "actor-optim.bpk")?;
        if let Some(c) = &self.critic {
            save_pack(&c.online, &dir.join("critic.bpk"))?;
            save_pack(&c.target, &dir.join("critic-target.bpk"))?;
            save_pack(&c.actor_target, &dir.join("actor-target.bpk"))?;
            optim(&c.optim, "critic-optim.bpk")?;
        }
        let mut rng = None;
        if let Some(g) = &self.gofar {
            save_pack(&g.value, &dir.join("value.bpk"))?;
            save_pack(&g.value_target, &dir.join("value-target.bpk"))?;
            save_pack(&g.discriminator, &dir.join("discriminator.bpk"))?;
            optim(&g.value_optim, "value-optim.bpk")?;
            optim(&g.disc_optim, "discriminator-optim.bpk")?;
            rng = Some(crate::checkpoint::RngState::of(&g.rng));
        }
        let path = dir.join("learner.json");
        let json = serde_json::to_string(&(self.steps, rng)).expect("plain data serialises");
        std::fs::write(&path, json).map_err(|e| io_error(&path, e))
    }

    /// Reads what [`Learner::save`] wrote in `dir` into this learner (of the same settings).
    pub fn load(&mut self, dir: &std::path::Path) -> Result<(), BaselineError> {
        use crate::checkpoint::io_error;
        use ssd_model::checkpoint::load_pack;
        let epsilon = self.config.adam_epsilon;
        let optim = |file: &str| {
            let path = dir.join(file);
            ssd_critic::adam(epsilon).load(&path).map_err(|e| io_error(&path, e))
        };
        load_pack(&mut self.actor, &dir.join("actor.bpk"))?;
        self.actor_optim = optim("actor-optim.bpk")?;
        if let Some(c) = self.critic.as_mut() {
            load_pack(&mut c.online, &dir.join("critic.bpk"))?;
            load_pack(&mut c.target, &dir.join("critic-target.bpk"))?;
            load_pack(&mut c.actor_target, &dir.join("actor-target.bpk"))?;
            c.optim = optim("critic-optim.bpk")?;
        }
        let path = dir.join("learner.json");
        let text = std::fs::read_to_string(&path).map_err(|e| io_error(&path, e))?;
        let (steps, rng): (usize, Option<crate::checkpoint::RngState>) =
            serde_json::from_str(&text).map_err(|e| io_error(&path, e))?;
        if let Some(g) = self.gofar.as_mut() {
            load_pack(&mut g.value, &dir.join("value.bpk"))?;
            load_pack(&mut g.value_target, &dir.join("value-target.bpk"))?;
            load_pack(&mut g.discriminator, &dir.join("discriminator.bpk"))?;
            g.value_optim = optim("value-optim.bpk")?;
            g.disc_optim = optim("discriminator-optim.bpk")?;
            let rng = rng.ok_or_else(|| io_error(&path, "GoFAR's stream is missing"))?;
            g.rng = rng.restore()?;
        }
        self.steps = steps;
        Ok(())
    }

    /// The critic (a method without one is a bug of this crate).
    pub fn critics(&self) -> &Critics {
        self.critic.as_ref().expect("the method learns a critic")
    }

    /// The TD target `clip(r + gamma Q'(s', pi'(s', g), g), -1 / (1 - gamma), 0)`, no gradient.
    pub fn td_target(&self, batch: &Batch) -> Tensor<2> {
        self.td_target_of(batch.rewards.clone(), batch.x_next.clone())
    }

    /// `clip(r + gamma Q'(x', pi'(x')), -1 / (1 - gamma), 0)` of rewards `r` and next inputs
    /// `x' = [s' | g]` (both on the plain device), no gradient.
    pub fn td_target_of(&self, rewards: Tensor<2>, x_next: Tensor<2>) -> Tensor<2> {
        let c = self.critics();
        let gamma = self.config.gamma;
        let next_action = c.actor_target.forward(x_next.clone());
        let q_next = c.target.forward(x_next, next_action);
        let y = (rewards + q_next.mul_scalar(gamma)).clamp(-1.0 / (1.0 - gamma), 0.0);
        Tensor::from_data(y.into_data(), &self.device)
    }

    /// An Adam step of the actor on `loss`; returns the loss's value.
    pub fn actor_step(
        &mut self,
        loss: Tensor<1>,
        what: &'static str,
    ) -> Result<f32, BaselineError> {
        let value = self.finite(&loss, what)?;
        let grads = GradientsParams::from_grads(loss.backward(), &self.actor);
        self.actor = self.actor_optim.step(self.config.actor_lr, self.actor.clone(), grads);
        Ok(value)
    }

    /// An Adam step of the critic on `loss`; returns the loss's value.
    pub fn critic_step(&mut self, loss: Tensor<1>) -> Result<f32, BaselineError> {
        let value = self.finite(&loss, "critic loss")?;
        let lr = self.config.critic_lr;
        let c = self.critic.as_mut().expect("the method learns a critic");
        let grads = GradientsParams::from_grads(loss.backward(), &c.online);
        c.online = c.optim.step(lr, c.online.clone(), grads);
        Ok(value)
    }

    fn finite(&self, loss: &Tensor<1>, what: &'static str) -> Result<f32, BaselineError> {
        let value = loss.clone().detach().into_scalar::<f32>();
        if !value.is_finite() {
            return Err(BaselineError::NonFinite { what, value, step: self.steps });
        }
        Ok(value)
    }
}
