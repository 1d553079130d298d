//! Goal-conditioned IQL (Kostrikov et al. 2021) on Maze2D: an expectile value `V(s, g)`, twin
//! critics `Q(s, a, g)` regressed on `r + gamma (1 - r) V(s', g)`, and a Gaussian policy fitted
//! by advantage-weighted regression, `exp(beta (min Q' - V))` clipped at 100. The settings are
//! the IQL repository's defaults (its locomotion `tau`, `beta`; MLPs of 2 x 256 ReLU, Adam 3e-4,
//! gamma 0.99, Polyak 0.005 every update); how the paper ran IQL on Maze2D is not known
//! (`../shared/reference/baselines.md`, sec. 11), so the goals are ours: hindsight relabelling,
//! half the goals the xy of a later state of the same episode, half that of a random dataset
//! state, the reward 1 (and the episode's end) within 0.5 of the goal, Maze2D's success radius.
//! The trained policy's mean action is a [`GoalPolicy`], a plan source of one-action plans for
//! SSD's Maze2D evaluation loop (`ssd_plan::evaluate_maze2d_with`).
//!
//! [`IqlGoals::Task`] is IQL as the Diffuser paper's column ran it on D4RL's files instead
//! (the SSD paper copies that column): the dataset's sparse reward toward the single-task
//! target, no terminal states, and no goal the policy could tell apart, so that in Multi2D it
//! heads for the single-task target whatever the episode's goal.

use burn::module::{Module, Param};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use ssd_critic::soft_update;
use ssd_data::EpisodeStore;

use crate::error::BaselineError;
use crate::nets::QNet;
use crate::normalizer::RunningNormalizer;
use crate::policy::{Actor, GoalPolicy};

/// Maze2D's success radius: the reward's.
pub const GOAL_RADIUS: f32 = 0.5;

/// IQL's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IqlConfig {
    /// Gradient updates (the IQL repository: 1M).
    pub updates: usize,
    /// Transitions per update (256).
    pub batch_size: usize,
    /// Adam learning rate of every network (3e-4; the repository decays the actor's by a
    /// cosine, ours stays constant).
    pub learning_rate: f64,
    /// Hidden widths of every network (256, 256).
    pub hidden: Vec<usize>,
    /// Discount (0.99).
    pub gamma: f64,
    /// The value's expectile `tau` (0.7).
    pub expectile: f64,
    /// The policy's inverse temperature `beta` (3.0).
    pub temperature: f64,
    /// Polyak rate of the target critics, every update (0.005).
    pub polyak: f64,
    /// Share of goals relabelled to a later state of the same episode (ours: 0.5; hindsight
    /// goals only).
    pub future_p: f64,
    /// Which goals the value and the policy learn toward.
    #[serde(default)]
    pub goals: IqlGoals,
    /// Seed of the weights and the batches.
    pub seed: u64,
}

impl IqlConfig {
    /// The settings of a profile of the reproduction grid: 50,000 updates for `quick` (a CPU
    /// budget of minutes), the repository's 1M for `paper`, 20 updates of 16 on one hidden
    /// layer of 32 for `smoke`.
    pub fn for_profile(profile: &str) -> Self {
        let base = IqlConfig {
            updates: 50_000,
            batch_size: 256,
            learning_rate: 3e-4,
            hidden: vec![256, 256],
            gamma: 0.99,
            expectile: 0.7,
            temperature: 3.0,
            polyak: 0.005,
            future_p: 0.5,
            goals: IqlGoals::Hindsight,
            seed: 0,
        };
        match profile {
            "smoke" => IqlConfig { updates: 20, batch_size: 16, hidden: vec![32], ..base },
            "paper" => IqlConfig { updates: 1_000_000, ..base },
            _ => base,
        }
    }

    fn check(&self, goal_dim: usize) -> Result<(), BaselineError> {
        if let IqlGoals::Task { goal } = &self.goals
            && (goal.len() != goal_dim || !goal.iter().all(|x| x.is_finite()))
        {
            return Err(BaselineError::Settings(format!(
                "IQL: the task's goal must be {goal_dim} finite numbers, got {goal:?}"
            )));
        }
        let unit = |x: f64| (0.0..=1.0).contains(&x);
        if self.updates == 0 || self.batch_size == 0 || self.hidden.contains(&0) {
            return Err(BaselineError::Settings(
                "IQL: updates, batch and widths must be positive".into(),
            ));
        }
        if !(unit(self.gamma) && unit(self.expectile) && unit(self.polyak) && unit(self.future_p)) {
            return Err(BaselineError::Settings(
                "IQL: gamma, expectile, polyak and future_p must be in [0, 1]".into(),
            ));
        }
        Ok(())
    }
}

/// Which goals IQL learns toward.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum IqlGoals {
    /// Ours: hindsight goals (a later state of the episode with probability `future_p`, else a
    /// random dataset state), the reward 1 and the episode's end within [`GOAL_RADIUS`] of the
    /// goal; the policy is goal-conditioned.
    #[default]
    Hindsight,
    /// D4RL's task, as the Diffuser paper ran IQL: every goal is the task's `goal` (the
    /// single-task target's xy), the reward D4RL's sparse one toward it, no state terminal (the
    /// D4RL files have none); the goal input is that constant in training and in evaluation, so
    /// the policy is the state-only policy of D4RL's IQL.
    Task {
        /// The single-task target's xy.
        goal: Vec<f32>,
    },
}

/// One batch of relabelled transitions, normalised, as tensors on the training device.
struct Batch {
    /// `[s | g]`.
    x: Tensor<2>,
    /// `[s' | g]`.
    x_next: Tensor<2>,
    /// `[B, act]`.
    actions: Tensor<2>,
    /// 1 where `s'` is within [`GOAL_RADIUS`] of the goal, else 0: `[B, 1]`.
    rewards: Tensor<2>,
    /// 0 where the transition ends its episode (hindsight goals: at the goal), else 1: `[B, 1]`.
    not_done: Tensor<2>,
}

/// Draws relabelled transitions from the store's episodes.
struct Sampler<'a> {
    store: &'a EpisodeStore,
    /// `(episode, t)` of every transition `t -> t + 1` inside an episode.
    transitions: Vec<(usize, usize)>,
    obs: RunningNormalizer,
    goal: RunningNormalizer,
}

impl<'a> Sampler<'a> {
    fn new(store: &'a EpisodeStore) -> Result<Self, BaselineError> {
        let transitions: Vec<(usize, usize)> = (store.episodes().iter().enumerate())
            .flat_map(|(e, r)| (r.start..r.end.saturating_sub(1)).map(move |t| (e, t)))
            .collect();
        if transitions.is_empty() {
            return Err(BaselineError::Settings("IQL: the dataset has no transitions".into()));
        }
        let (od, gd) = (store.obs_dim(), store.goal_map().goal_dim());
        let mut obs = RunningNormalizer::new(od);
        obs.update(store.observations());
        let mut goals = vec![0.0; store.n_rows() * gd];
        for (row, g) in goals.chunks_exact_mut(gd).enumerate() {
            store.goal_map().apply(store.observation(row), g);
        }
        let mut goal = RunningNormalizer::new(gd);
        goal.update(&goals);
        Ok(Sampler { store, transitions, obs, goal })
    }

    fn sample(&self, config: &IqlConfig, rng: &mut ChaCha8Rng, device: &Device) -> Batch {
        let (s, gd) = (self.store, self.store.goal_map().goal_dim());
        let b = config.batch_size;
        let (mut o, mut o2, mut g, mut a, mut r) =
            (vec![], vec![], vec![0.0; b * gd], vec![], vec![]);
        let mut next_goal = vec![0.0; gd];
        for i in 0..b {
            let (e, t) = self.transitions[rng.random_range(0..self.transitions.len())];
            let goal = &mut g[i * gd..(i + 1) * gd];
            match &config.goals {
                IqlGoals::Hindsight => {
                    let end = s.episodes()[e].end;
                    let from = if rng.random::<f64>() < config.future_p {
                        rng.random_range(t + 1..end)
                    } else {
                        rng.random_range(0..s.n_rows())
                    };
                    s.goal_map().apply(s.observation(from), goal);
                }
                IqlGoals::Task { goal: task } => goal.copy_from_slice(task),
            }
            s.goal_map().apply(s.observation(t + 1), &mut next_goal);
            let dist = next_goal.iter().zip(goal.iter()).map(|(x, y)| (x - y).powi(2)).sum::<f32>();
            r.push(if dist.sqrt() <= GOAL_RADIUS { 1.0 } else { 0.0 });
            o.extend_from_slice(s.observation(t));
            o2.extend_from_slice(s.observation(t + 1));
            a.extend_from_slice(s.action(t));
        }
        self.obs.normalize(&mut o);
        self.obs.normalize(&mut o2);
        self.goal.normalize(&mut g);
        let with_goal = |obs: &[f32]| {
            let od = obs.len() / b;
            let rows: Vec<f32> = (0..b)
                .flat_map(|i| obs[i * od..(i + 1) * od].iter().chain(&g[i * gd..(i + 1) * gd]))
                .copied()
                .collect();
            Tensor::<2>::from_data(TensorData::new(rows, [b, od + gd]), device)
        };
        let act = a.len() / b;
        let not_done: Vec<f32> = match config.goals {
            IqlGoals::Hindsight => r.iter().map(|r| 1.0 - r).collect(),
            IqlGoals::Task { .. } => vec![1.0; b],
        };
        Batch {
            x: with_goal(&o),
            x_next: with_goal(&o2),
            actions: Tensor::from_data(TensorData::new(a, [b, act]), device),
            rewards: Tensor::from_data(TensorData::new(r, [b, 1]), device),
            not_done: Tensor::from_data(TensorData::new(not_done, [b, 1]), device),
        }
    }
}

/// The Gaussian policy: its mean `tanh(actor)` and a state-independent log standard deviation.
#[derive(Module, Debug)]
struct GaussianPolicy {
    actor: Actor,
    log_std: Param<Tensor<1>>,
}

/// The networks and their optimisers.
struct Nets {
    q: [QNet; 2],
    q_target: [QNet; 2],
    value: QNet,
    policy: GaussianPolicy,
    optims: [ModuleOptimizer; 4],
}

/// Trains IQL on `store`'s episodes on `device` (with autodiff; the target critics and the
/// returned policy without), calling `on_update(u, loss)`
/// after each update with the sum of its three losses; returns the policy's mean action as a
/// [`GoalPolicy`].
pub fn train_iql(
    store: &EpisodeStore,
    config: &IqlConfig,
    device: &Device,
    mut on_update: impl FnMut(usize, f32),
) -> Result<GoalPolicy, BaselineError> {
    config.check(store.goal_map().goal_dim())?;
    let sampler = Sampler::new(store)?;
    let (od, gd, ad) = (store.obs_dim(), store.goal_map().goal_dim(), store.act_dim());
    let widths = |d_in: usize, d_out: usize| -> Vec<usize> {
        std::iter::once(d_in).chain(config.hidden.iter().copied()).chain([d_out]).collect()
    };
    let (seed, train) = (config.seed, device.clone().autodiff());
    let q = [0, 1].map(|h| QNet::new(&widths(od + gd + ad, 1), seed.wrapping_add(h), &train));
    let mut nets = Nets {
        q_target: [q[0].valid(), q[1].valid()],
        q,
        value: QNet::new(&widths(od + gd, 1), seed.wrapping_add(2), &train),
        policy: GaussianPolicy {
            actor: Actor::new(&widths(od + gd, ad), seed, &train),
            log_std: Param::from_tensor(Tensor::zeros([ad], &train)),
        },
        optims: std::array::from_fn(|_| AdamConfig::new().init()),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for u in 1..=config.updates {
        let batch = sampler.sample(config, &mut rng, &train);
        let loss = update(&mut nets, &batch, config)?;
        if !loss.is_finite() {
            return Err(BaselineError::NonFinite { what: "IQL loss", value: loss, step: u });
        }
        on_update(u, loss);
    }
    let actor = nets.policy.actor.valid();
    let fixed_goal = match &config.goals {
        IqlGoals::Hindsight => None,
        IqlGoals::Task { goal } => Some(goal.clone()),
    };
    Ok(GoalPolicy { actor, obs: sampler.obs, goal: sampler.goal, obs_dim: od, fixed_goal })
}

/// One IQL update: the value's expectile step, the critics' TD step, the policy's weighted
/// regression, the target critics' Polyak step. Returns the summed losses.
fn update(nets: &mut Nets, batch: &Batch, c: &IqlConfig) -> Result<f32, BaselineError> {
    let lr = c.learning_rate;
    let plain = |t: Tensor<2>| t.detach();
    // min over the target heads of Q'(s, a, g), no gradient.
    let q_target = {
        let [a, b] = &nets.q_target;
        let (x, act) = (batch.x.clone().inner(), batch.actions.clone().inner());
        let q = a.forward(x.clone(), act.clone()).min_pair(b.forward(x, act));
        Tensor::<2>::from_data(q.into_data(), &batch.x.device())
    };
    // Value: expectile regression of V(s, g) on min Q'.
    let diff = q_target.clone() - nets.value.forward_input(batch.x.clone());
    let weight = diff
        .clone()
        .lower_elem(0.0)
        .float()
        .mul_scalar(1.0 - 2.0 * c.expectile)
        .add_scalar(c.expectile);
    let value_loss = (weight * diff.powi_scalar(2)).mean();
    let v_loss = value_loss.clone().into_scalar::<f32>();
    let grads = GradientsParams::from_grads(value_loss.backward(), &nets.value);
    nets.value = nets.optims[0].step(lr, nets.value.clone(), grads);

    // Critics: r + gamma (1 - done) V(s', g); hindsight goals end the episode at the goal.
    let v_next = plain(nets.value.forward_input(batch.x_next.clone()));
    let y = batch.rewards.clone() + v_next * batch.not_done.clone().mul_scalar(c.gamma);
    let mut q_loss = 0.0;
    for h in 0..2 {
        let q = nets.q[h].forward(batch.x.clone(), batch.actions.clone());
        let loss = (q - y.clone()).powi_scalar(2).mean();
        q_loss += loss.clone().into_scalar::<f32>();
        let grads = GradientsParams::from_grads(loss.backward(), &nets.q[h]);
        nets.q[h] = nets.optims[1 + h].step(lr, nets.q[h].clone(), grads);
    }

    // Policy: -exp(beta (min Q' - V)) log pi(a | s, g), the weight clipped at 100.
    let v = plain(nets.value.forward_input(batch.x.clone()));
    let weights = (q_target - v).mul_scalar(c.temperature).exp().clamp_max(100.0);
    let actor_loss = actor_loss(nets, batch, weights);
    let a_loss = actor_loss.clone().into_scalar::<f32>();
    let grads = GradientsParams::from_grads(actor_loss.backward(), &nets.policy);
    nets.policy = nets.optims[3].step(lr, nets.policy.clone(), grads);

    for h in 0..2 {
        nets.q_target[h] = soft_update(nets.q_target[h].clone(), &nets.q[h], c.polyak);
    }
    Ok(v_loss + q_loss + a_loss)
}

/// `-mean(w log pi(a | s, g))` of the Gaussian policy: mean `tanh(actor)`, a state-independent
/// log standard deviation clipped to `[-5, 2]`, the data's actions not squashed.
fn actor_loss(nets: &Nets, batch: &Batch, weights: Tensor<2>) -> Tensor<1> {
    let mean = nets.policy.actor.forward(batch.x.clone());
    let log_std = nets.policy.log_std.val().clamp(-5.0, 2.0).unsqueeze_dim::<2>(0); // [1, act]
    let z = (batch.actions.clone() - mean) / log_std.clone().exp();
    let log_prob = (z.powi_scalar(2).mul_scalar(-0.5) - log_std).sum_dim(1); // + const
    (weights * log_prob).mean().neg()
}

/// What one IQL run on Maze2D measured: its settings, training time and both protocols'
/// reports.
#[derive(Debug, Clone, Serialize)]
pub struct IqlRun {
    /// The settings.
    pub config: IqlConfig,
    /// Seconds of training.
    pub train_seconds: f64,
    /// The last update's summed losses.
    pub final_loss: f32,
    /// Single-task and Multi2D, in that order.
    pub reports: Vec<ssd_plan::EvalReport>,
}

/// Trains IQL on `store` (a Maze2D dataset's episodes) and evaluates its policy on `layout`
/// under both protocols, `episodes` episodes each on seed `seed`, in SSD's Maze2D evaluation
/// loop: the policy acts every step, and holds the goal once within 0.5 of it, as every method.
pub fn run_maze_iql(
    store: &EpisodeStore,
    layout: ssd_env::MazeLayout,
    (config, episodes, seed): (&IqlConfig, usize, u64),
    mut on_update: impl FnMut(usize, f32),
) -> Result<IqlRun, BaselineError> {
    let device = ssd_model::BackendKind::Flex.device()?;
    let started = std::time::Instant::now();
    let mut final_loss = f32::NAN;
    let policy = train_iql(store, config, &device, |u, loss| {
        final_loss = loss;
        on_update(u, loss)
    })?;
    let train_seconds = started.elapsed().as_secs_f64();
    let follower = ssd_plan::Follower::PlanActions;
    let reports = [ssd_env::MazeTask::SingleGoal, ssd_env::MazeTask::MultiGoal]
        .into_iter()
        .map(|task| {
            let eval =
                ssd_plan::EvalConfig { episodes, target_v: 1.0, replan_every: 1, task, seed };
            ssd_plan::evaluate_maze2d_with((&policy, policy.obs_dim, 1), layout, eval, &follower)
        })
        .collect::<Result<_, _>>()?;
    Ok(IqlRun { config: config.clone(), train_seconds, final_loss, reports })
}
