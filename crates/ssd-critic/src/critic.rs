//! The critic: online twin Q heads trained by Adam on the goal-chaining target, target heads
//! following them by Polyak averaging, and the conditioning value `min(Q1, Q2)(s_t, a_t, g')`.

use std::collections::VecDeque;

use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, RngExt};

use crate::config::{CriticConfig, TargetHeads, TargetKind};
use crate::error::CriticError;
use crate::network::{QNetwork, TwinQ};
use crate::target::{Bootstrap, RelabelledGoal, target_value};

/// Widths of the critic's inputs. The critic sees raw (unnormalised) states, actions and goals.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CriticDims {
    /// State dimensions.
    pub state_dim: usize,
    /// Action dimensions.
    pub action_dim: usize,
    /// Goal dimensions.
    pub goal_dim: usize,
}

impl CriticDims {
    fn input(&self) -> usize {
        self.state_dim + self.action_dim + self.goal_dim
    }
}

/// One critic batch: row-major host arrays, `B` rows each.
#[derive(Debug, Clone, Default)]
pub struct CriticBatch {
    /// `s_t`, `[B, S]`.
    pub states: Vec<f32>,
    /// `a_t`, `[B, A]`.
    pub actions: Vec<f32>,
    /// `g'`, `[B, G]`.
    pub goals: Vec<f32>,
    /// Where each goal lies, `[B]`.
    pub relabelled: Vec<RelabelledGoal>,
    /// `s_{t+1}`, `[B, S]` (goal chaining).
    pub next_states: Vec<f32>,
    /// `a'` at `s_{t+1}`, `[B, A]`: dataset or policy, see [`crate::NextActionSource`].
    pub next_actions: Vec<f32>,
    /// For [`TargetKind::MaxOverK`] only: `s_{t+1..=t+h}`, `[B, h, S]`.
    pub later_states: Vec<f32>,
    /// For [`TargetKind::MaxOverK`] only: the actions at those states, `[B, h, A]`.
    pub later_actions: Vec<f32>,
}

impl CriticBatch {
    /// Rows in the batch.
    pub fn len(&self) -> usize {
        self.relabelled.len()
    }

    /// Whether the batch has no rows.
    pub fn is_empty(&self) -> bool {
        self.relabelled.is_empty()
    }
}

/// What one update measured.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CriticMetrics {
    /// The TD loss `1/2 (Q1 - y)^2 + 1/2 (Q2 - y)^2`, batch mean (without the penalty).
    pub td_loss: f32,
    /// The conservative penalty (0 when off).
    pub penalty: f32,
    /// Mean of `Q1(s_t, a_t, g')` before the update.
    pub q_mean: f32,
    /// Mean target `y`.
    pub target_mean: f32,
    /// Share of rows whose goal is in the window.
    pub in_window: f32,
}

/// The goal-conditioned critic of the paper (Section 3.2).
pub struct Critic {
    config: CriticConfig,
    dims: CriticDims,
    device: Device,
    online: TwinQ,
    target: TwinQ,
    optim: ModuleOptimizer,
    steps: usize,
    scaling: Option<InputScaling>,
}

/// The conditioning value of each row and its gradient ([`Critic::value_gradient`]).
#[derive(Debug, Clone, PartialEq)]
pub struct ValueGradient {
    /// `min(Q1, Q2)(s, a, g)`, `[B]`.
    pub values: Vec<f32>,
    /// Its gradient with respect to the raw state, `[B, S]`.
    pub states: Vec<f32>,
    /// Its gradient with respect to the raw action, `[B, A]`.
    pub actions: Vec<f32>,
}

/// A per-column affine map of the heads' input rows `[s | a | g]`:
/// `x' = (x - shift) * scale - offset` (the form of a fitted normaliser).
#[derive(Debug, Clone, PartialEq)]
pub struct InputScaling {
    /// `(shift, scale, offset)` of each input column.
    pub columns: Vec<(f32, f32, f32)>,
}

impl std::fmt::Debug for Critic {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Critic")
            .field("config", &self.config)
            .field("dims", &self.dims)
            .field("steps", &self.steps)
            .finish_non_exhaustive()
    }
}

impl Critic {
    /// A fresh critic on `device` (a device without autodiff; training runs on its autodiff
    /// twin), heads seeded from `seed`, target heads equal to the online ones.
    pub fn new(
        config: CriticConfig,
        dims: CriticDims,
        seed: u64,
        device: &Device,
    ) -> Result<Self, CriticError> {
        config.validate()?;
        let online = TwinQ::new(dims.input(), &config.hidden, seed, &device.clone().autodiff());
        Ok(Self::from_parts(config, dims, device, online, None, None, 0))
    }

    /// Rebuilds a critic from saved parts (e.g. when resuming): the online heads (best built on
    /// `device.autodiff()`), the target heads (`None`: a copy of the online ones), the optimiser
    /// and the update count.
    pub fn from_parts(
        config: CriticConfig,
        dims: CriticDims,
        device: &Device,
        online: TwinQ,
        target: Option<TwinQ>,
        optim: Option<ModuleOptimizer>,
        steps: usize,
    ) -> Self {
        // `to_device` on an autodiff device records a graph node, which would tie the parameters
        // to the first backward pass: move only when the heads are elsewhere.
        let train_device = device.clone().autodiff();
        let online = if online.devices().contains(&train_device) {
            online
        } else {
            online.valid().to_device(device).train()
        };
        let online = online.with_mish(config.mish);
        let target = target.map(|t| t.valid().to_device(device)).unwrap_or_else(|| online.valid());
        let target = target.with_mish(config.mish);
        let optim = optim.unwrap_or_else(|| config.adam());
        Critic { config, dims, device: device.clone(), online, target, optim, steps, scaling: None }
    }

    /// Maps every input row by `scaling` from now on (see [`CriticConfig::normalize_inputs`]);
    /// an error unless it has one column per input.
    pub fn set_input_scaling(&mut self, scaling: InputScaling) -> Result<(), CriticError> {
        if scaling.columns.len() != self.dims.input() {
            return Err(CriticError::Shape(format!(
                "an input scaling of {} columns for inputs of {}",
                scaling.columns.len(),
                self.dims.input()
            )));
        }
        self.scaling = Some(scaling);
        Ok(())
    }

    /// The options.
    pub fn config(&self) -> &CriticConfig {
        &self.config
    }

    /// The input widths.
    pub fn dims(&self) -> CriticDims {
        self.dims
    }

    /// The trained heads (on the autodiff device).
    pub fn online(&self) -> &TwinQ {
        &self.online
    }

    /// The target heads.
    pub fn target(&self) -> &TwinQ {
        &self.target
    }

    /// The optimiser (its state is saved with checkpoints).
    pub fn optimizer(&self) -> &ModuleOptimizer {
        &self.optim
    }

    /// Updates applied so far.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// The conditioning value of the diffusion model, `min(Q1, Q2)(s, a, g)` of the online heads,
    /// without gradient; one number per row.
    pub fn value(
        &self,
        states: &[f32],
        actions: &[f32],
        goals: &[f32],
    ) -> Result<Vec<f32>, CriticError> {
        let rows = self.rows(states, actions, goals)?;
        let online = self.online.valid();
        let (q1, q2) =
            self.both_heads(&online, |head| head.forward(self.tensor(&rows, &self.device)));
        Ok(to_vec(q1.min_pair(q2)))
    }

    /// The conditioning value of [`Critic::value`] and its gradient with respect to each row's
    /// raw state and action (classifier guidance: Diffuser-HER and Diffuser-AM).
    pub fn value_gradient(
        &self,
        states: &[f32],
        actions: &[f32],
        goals: &[f32],
    ) -> Result<ValueGradient, CriticError> {
        let train_device = self.device.clone().autodiff();
        let x = self.inputs(states, actions, goals, &train_device)?.require_grad();
        let q = self.online.min(x.clone()); // [B, 1]
        let values = to_vec(q.clone().detach());
        let grads = q.sum().backward();
        let dx = x.grad(&grads).expect("the inputs require a gradient");
        let dx = dx.into_data().try_to_vec::<f32>().expect("f32 tensor");
        let d = self.dims;
        let (mut ds, mut da) = (Vec::new(), Vec::new());
        for row in dx.chunks_exact(d.input()) {
            // The heads saw (x - shift) * scale - offset: the chain rule multiplies by scale.
            let scale = |j: usize| self.scaling.as_ref().map_or(1.0, |s| s.columns[j].1);
            ds.extend((0..d.state_dim).map(|j| row[j] * scale(j)));
            da.extend((d.state_dim..d.state_dim + d.action_dim).map(|j| row[j] * scale(j)));
        }
        Ok(ValueGradient { values, states: ds, actions: da })
    }

    /// `(Q1, Q2)(s, a, g)` of the online heads, without gradient.
    pub fn q_values(
        &self,
        states: &[f32],
        actions: &[f32],
        goals: &[f32],
    ) -> Result<(Vec<f32>, Vec<f32>), CriticError> {
        let x = self.inputs(states, actions, goals, &self.device)?;
        let (q1, q2) = self.online.valid().forward(x);
        Ok((to_vec(q1), to_vec(q2)))
    }

    /// The targets `y` of a batch (paper, equation 5), from the target heads.
    pub fn targets(&self, batch: &CriticBatch) -> Result<Vec<f32>, CriticError> {
        let n = self.check(batch)?;
        let gamma = self.config.gamma;
        let kind = self.config.target;
        let outside = batch.relabelled.contains(&RelabelledGoal::Outside);
        let steps = self.config.chain_steps;
        let bootstrap: Vec<f32> = match kind {
            TargetKind::GoalChaining if outside && steps == 1 => {
                self.target_q(&batch.next_states, &batch.next_actions, &batch.goals)?
            }
            TargetKind::GoalChaining if outside => {
                let (s, a) = self.later_step(batch, steps);
                self.target_q(&s, &a, &batch.goals)?
            }
            TargetKind::MaxOverK if outside => {
                let h = batch.later_states.len() / (n * self.dims.state_dim).max(1);
                // Repeat each goal h times to line up with [B, h] later steps.
                let goals: Vec<f32> = batch
                    .goals
                    .chunks(self.dims.goal_dim)
                    .flat_map(|g| std::iter::repeat_n(g, h).flatten().copied())
                    .collect();
                self.target_q(&batch.later_states, &batch.later_actions, &goals)?
            }
            _ => Vec::new(),
        };
        let h = bootstrap.len().checked_div(n).unwrap_or(0);
        Ok((0..n)
            .map(|row| {
                let b = match (kind, batch.relabelled[row]) {
                    (_, RelabelledGoal::InWindow { .. }) | (TargetKind::InWindowOnly, _) => {
                        Bootstrap::None
                    }
                    (TargetKind::GoalChaining, _) => {
                        Bootstrap::Chained { steps, q: bootstrap[row] }
                    }
                    (TargetKind::MaxOverK, _) => {
                        Bootstrap::Later(&bootstrap[row * h..(row + 1) * h])
                    }
                };
                target_value(batch.relabelled[row], kind, gamma, b)
            })
            .collect())
    }

    /// One critic update on `batch`: TD regression of both heads onto `y`, plus the
    /// conservative penalty when configured, an Adam step, and every `target_every` updates a
    /// Polyak step of the target heads. A NaN or infinite loss is an error and changes nothing.
    pub fn update<R: Rng + ?Sized>(
        &mut self,
        batch: &CriticBatch,
        rng: &mut R,
    ) -> Result<CriticMetrics, CriticError> {
        let n = self.check(batch)?;
        let targets = self.targets(batch)?;
        let (td_loss, penalty_value, q_mean, grads) = match self.config.conservative {
            None => self.td_grads(batch, &targets)?,
            Some(c) => self.td_and_penalty_grads(batch, &targets, c, rng)?,
        };
        let total = td_loss + penalty_value;
        if !total.is_finite() {
            return Err(CriticError::NonFinite { value: total, step: self.steps + 1 });
        }

        self.online = self.optim.step(self.config.learning_rate, self.online.clone(), grads);
        self.steps += 1;
        if self.steps.is_multiple_of(self.config.target_every) {
            let target = self.target.clone();
            self.target = soft_update(target, &self.online, self.config.tau);
        }

        let in_window = batch.relabelled.iter().filter(|g| **g != RelabelledGoal::Outside).count()
            as f32
            / n as f32;
        Ok(CriticMetrics {
            td_loss,
            penalty: penalty_value,
            q_mean,
            target_mean: targets.iter().sum::<f32>() / n as f32,
            in_window,
        })
    }

    /// The TD loss `1/2 (Q1 - y)^2 + 1/2 (Q2 - y)^2` (batch means), its gradients and the mean
    /// of `Q1`, each head's half with a graph of its own, the two at once on the CPU
    /// ([`Critic::both_heads`]). The heads share no parameter, so each half's gradients are
    /// those of the sum, bit for bit: the sum's backward hands each half the same unit seed.
    fn td_grads(
        &self,
        batch: &CriticBatch,
        targets: &[f32],
    ) -> Result<(f32, f32, f32, GradientsParams), CriticError> {
        let train_device = self.device.clone().autodiff();
        let rows = self.rows(&batch.states, &batch.actions, &batch.goals)?;
        let n = targets.len();
        let half = |head: &QNetwork| {
            let y =
                Tensor::<2>::from_data(TensorData::new(targets.to_vec(), [n, 1]), &train_device);
            let q = head.forward(self.tensor(&rows, &train_device)); // [B, 1]
            let q_mean = q.clone().detach().mean().into_scalar::<f32>();
            let loss = (q - y).powi_scalar(2).mean().mul_scalar(0.5);
            let value = loss.clone().detach().into_scalar::<f32>();
            (value, q_mean, GradientsParams::from_grads(loss.backward(), head))
        };
        let ((l1, q_mean, mut grads), (l2, _, second)) = self.both_heads(&self.online, half);
        self.online.q2.visit(&mut MoveGrads { into: &mut grads, from: second });
        Ok((l1 + l2, 0.0, q_mean, grads))
    }

    /// The TD loss with the authors' conservative term (`critic.conservative`), one graph.
    fn td_and_penalty_grads<R: Rng + ?Sized>(
        &self,
        batch: &CriticBatch,
        targets: &[f32],
        c: crate::config::ConservativeConfig,
        rng: &mut R,
    ) -> Result<(f32, f32, f32, GradientsParams), CriticError> {
        let train_device = self.device.clone().autodiff();
        let rows = self.rows(&batch.states, &batch.actions, &batch.goals)?;
        let y = Tensor::<2>::from_data(
            TensorData::new(targets.to_vec(), [targets.len(), 1]),
            &train_device,
        );
        let (q1, q2) = self.online.forward(self.tensor(&rows, &train_device)); // [B, 1] each
        let q_mean = q1.clone().detach().mean().into_scalar::<f32>();
        let td = (q1 - y.clone()).powi_scalar(2).mean().mul_scalar(0.5)
            + (q2 - y).powi_scalar(2).mean().mul_scalar(0.5);
        let penalty = self.conservative_penalty(batch, c, rng, &train_device)?;
        let penalty_value = penalty.clone().detach().into_scalar::<f32>();
        let td_loss = td.clone().detach().into_scalar::<f32>();
        let grads = GradientsParams::from_grads((td + penalty).backward(), &self.online);
        Ok((td_loss, penalty_value, q_mean, grads))
    }

    /// `(f(heads.q1), f(heads.q2))`: both at once on rayon's threads when the critic runs on
    /// the CPU backend (flex) with more than one thread, else one after the other. The heads
    /// are independent networks, so their passes need not wait for each other: this is the
    /// critic's share of the cores while the diffusion model's slices wait for it.
    fn both_heads<T: Send>(&self, heads: &TwinQ, f: impl Fn(&QNetwork) -> T + Sync) -> (T, T) {
        if ssd_kernels::on_flex(&self.device) && rayon::current_num_threads() > 1 {
            rayon::join(|| f(&heads.q1), || f(&heads.q2))
        } else {
            (f(&heads.q1), f(&heads.q2))
        }
    }

    /// The authors' conservative term: `weight * (mean_b Q(s_b, a*_b, g_b))^2` per head, where
    /// `a*_b` is one of `n_actions` uniform random actions, drawn with probabilities softmax(Q).
    fn conservative_penalty<R: Rng + ?Sized>(
        &self,
        batch: &CriticBatch,
        c: crate::config::ConservativeConfig,
        rng: &mut R,
        train_device: &Device,
    ) -> Result<Tensor<1>, CriticError> {
        let d = self.dims;
        let (n, m) = (batch.len(), c.n_actions);
        let mut states = Vec::with_capacity(n * m * d.state_dim);
        let mut goals = Vec::with_capacity(n * m * d.goal_dim);
        for row in 0..n {
            for _ in 0..m {
                states.extend_from_slice(&batch.states[row * d.state_dim..(row + 1) * d.state_dim]);
                goals.extend_from_slice(&batch.goals[row * d.goal_dim..(row + 1) * d.goal_dim]);
            }
        }
        let actions: Vec<f32> = (0..n * m * d.action_dim)
            .map(|_| rng.random_range(-c.action_bound..=c.action_bound))
            .collect();
        let x = self.inputs(&states, &actions, &goals, train_device)?;
        let (q1, q2) = self.online.forward(x);
        let mut penalty = Tensor::<1>::zeros([1], train_device);
        for q in [q1, q2] {
            let q = q.reshape([n, m]); // [B, m]
            // Draw one action per row with probabilities softmax(Q) (no gradient through the draw).
            let probs = to_vec(burn::tensor::activation::softmax(q.clone().inner(), 1));
            let mut mask = vec![0.0f32; n * m];
            for row in 0..n {
                let u: f32 = rng.random();
                let mut acc = 0.0;
                let mut pick = m - 1;
                for j in 0..m {
                    acc += probs[row * m + j];
                    if u < acc {
                        pick = j;
                        break;
                    }
                }
                mask[row * m + pick] = 1.0;
            }
            let mask = Tensor::<2>::from_data(TensorData::new(mask, [n, m]), train_device);
            let chosen_mean = (q * mask).sum().div_scalar(n as f32); // [1]
            penalty = penalty + chosen_mean.powi_scalar(2).mul_scalar(c.weight);
        }
        Ok(penalty)
    }

    /// `reduce(Q'1, Q'2)(s, a, g)` of the target heads, one number per row.
    fn target_q(
        &self,
        states: &[f32],
        actions: &[f32],
        goals: &[f32],
    ) -> Result<Vec<f32>, CriticError> {
        let rows = self.rows(states, actions, goals)?;
        let (q1, q2) =
            self.both_heads(&self.target, |head| head.forward(self.tensor(&rows, &self.device)));
        let q = match self.config.target_heads {
            TargetHeads::Min => q1.min_pair(q2),
            TargetHeads::Mean => (q1 + q2).mul_scalar(0.5),
        };
        Ok(to_vec(q))
    }

    /// `[s | a | g]` rows as one tensor `[B, S + A + G]` on `device`.
    fn inputs(
        &self,
        states: &[f32],
        actions: &[f32],
        goals: &[f32],
        device: &Device,
    ) -> Result<Tensor<2>, CriticError> {
        Ok(self.tensor(&self.rows(states, actions, goals)?, device))
    }

    /// Input rows of [`Critic::rows`] as a tensor `[B, S + A + G]` on `device`.
    fn tensor(&self, rows: &[f32], device: &Device) -> Tensor<2> {
        let width = self.dims.input();
        Tensor::from_data(TensorData::new(rows.to_vec(), [rows.len() / width, width]), device)
    }

    /// `[s | a | g]` rows, row-major, mapped by the input scaling; an error on mismatched
    /// lengths or a non-finite input.
    fn rows(
        &self,
        states: &[f32],
        actions: &[f32],
        goals: &[f32],
    ) -> Result<Vec<f32>, CriticError> {
        let d = self.dims;
        let n = states.len() / d.state_dim;
        if states.len() != n * d.state_dim
            || actions.len() != n * d.action_dim
            || goals.len() != n * d.goal_dim
        {
            return Err(CriticError::Shape(format!(
                "{} state, {} action and {} goal numbers do not make rows of widths {}, {}, {}",
                states.len(),
                actions.len(),
                goals.len(),
                d.state_dim,
                d.action_dim,
                d.goal_dim
            )));
        }
        let mut rows = Vec::with_capacity(n * d.input());
        for i in 0..n {
            rows.extend_from_slice(&states[i * d.state_dim..(i + 1) * d.state_dim]);
            rows.extend_from_slice(&actions[i * d.action_dim..(i + 1) * d.action_dim]);
            rows.extend_from_slice(&goals[i * d.goal_dim..(i + 1) * d.goal_dim]);
        }
        if let Some(scaling) = &self.scaling {
            for row in rows.chunks_exact_mut(d.input()) {
                for (x, &(shift, scale, offset)) in row.iter_mut().zip(&scaling.columns) {
                    *x = (*x - shift) * scale - offset;
                }
            }
        }
        if let Some(bad) = rows.iter().position(|v| !v.is_finite()) {
            return Err(CriticError::Shape(format!(
                "row {} holds a non-finite input {}",
                bad / d.input(),
                rows[bad]
            )));
        }
        Ok(rows)
    }

    /// `(s_{t+n}, a_{t+n})` of every row, from the batch's later steps `s_{t+1..=t+h}`.
    fn later_step(&self, batch: &CriticBatch, n: usize) -> (Vec<f32>, Vec<f32>) {
        let (ds, da) = (self.dims.state_dim, self.dims.action_dim);
        let h = batch.later_states.len() / (batch.len() * ds);
        let pick = |v: &[f32], d: usize| -> Vec<f32> {
            v.chunks(h * d).flat_map(|row| row[(n - 1) * d..n * d].iter().copied()).collect()
        };
        (pick(&batch.later_states, ds), pick(&batch.later_actions, da))
    }

    /// Checks that every array of `batch` has its rows; returns `B`.
    fn check(&self, batch: &CriticBatch) -> Result<usize, CriticError> {
        let n = batch.len();
        let d = self.dims;
        if n == 0 {
            return Err(CriticError::Shape("the batch is empty".into()));
        }
        let mut need = vec![
            ("states", batch.states.len(), n * d.state_dim),
            ("actions", batch.actions.len(), n * d.action_dim),
            ("goals", batch.goals.len(), n * d.goal_dim),
        ];
        let outside = batch.relabelled.contains(&RelabelledGoal::Outside);
        let steps = self.config.chain_steps;
        match self.config.target {
            TargetKind::GoalChaining if outside && steps > 1 => {
                let h = batch.later_states.len() / (n * d.state_dim);
                if h < steps {
                    return Err(CriticError::Shape(format!(
                        "chain_steps = {steps} needs later_states of at least {steps} steps per \
                         row, got {h}"
                    )));
                }
                need.push(("later_states", batch.later_states.len(), n * h * d.state_dim));
                need.push(("later_actions", batch.later_actions.len(), n * h * d.action_dim));
            }
            TargetKind::GoalChaining if outside => {
                need.push(("next_states", batch.next_states.len(), n * d.state_dim));
                need.push(("next_actions", batch.next_actions.len(), n * d.action_dim));
            }
            TargetKind::MaxOverK if outside => {
                let h = batch.later_states.len() / (n * d.state_dim);
                if h == 0 {
                    return Err(CriticError::Shape("max-over-k needs later_states".into()));
                }
                need.push(("later_states", batch.later_states.len(), n * h * d.state_dim));
                need.push(("later_actions", batch.later_actions.len(), n * h * d.action_dim));
            }
            _ => {}
        }
        for (what, got, want) in need {
            if got != want {
                return Err(CriticError::Shape(format!(
                    "{what} holds {got} numbers, {n} rows need {want}"
                )));
            }
        }
        Ok(n)
    }
}

fn to_vec(t: Tensor<2>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().expect("f32 tensor")
}

/// Moves the gradients of the visited module's parameters from `from` into `into`.
struct MoveGrads<'a> {
    into: &'a mut GradientsParams,
    from: GradientsParams,
}

impl ModuleVisitor for MoveGrads<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(grad) = self.from.remove::<D>(param.id) {
            self.into.register(param.id, grad);
        }
    }
}

/// Polyak averaging: `target = (1 - tau) * target + tau * online`, parameter by parameter.
///
/// Parameters are paired by their order in the module tree (the two modules have the same
/// structure), not by parameter id: a target loaded from a checkpoint has ids of its own.
pub fn soft_update<M: Module>(target: M, online: &M, tau: f64) -> M {
    struct Collect(VecDeque<Tensor<1>>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let value = param.val().inner();
            let n = value.shape().num_elements();
            self.0.push_back(value.reshape([n]));
        }
    }
    struct Blend(VecDeque<Tensor<1>>, f64);
    impl ModuleMapper for Blend {
        fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            let online = self.0.pop_front().expect("target and online have the same structure");
            let tau = self.1;
            param.map(|t| {
                let online = online.reshape(t.shape());
                t.mul_scalar(1.0 - tau) + online.mul_scalar(tau)
            })
        }
    }
    let mut collect = Collect(VecDeque::new());
    online.visit(&mut collect);
    target.map(&mut Blend(collect.0, tau))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ConservativeConfig, CriticConfig};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    const DIMS: CriticDims = CriticDims { state_dim: 2, action_dim: 1, goal_dim: 1 };

    fn critic(target: TargetKind) -> Critic {
        let config = CriticConfig { hidden: vec![16], target, ..CriticConfig::default() };
        Critic::new(config, DIMS, 3, &Device::flex()).unwrap()
    }

    fn two_rows() -> CriticBatch {
        CriticBatch {
            states: vec![0.0, 0.1, 0.5, 0.5],
            actions: vec![1.0, -1.0],
            goals: vec![0.3, 0.9],
            relabelled: vec![RelabelledGoal::InWindow { k: 3 }, RelabelledGoal::Outside],
            next_states: vec![0.1, 0.1, 0.6, 0.4],
            next_actions: vec![0.5, 0.2],
            // h = 2 later steps per row.
            later_states: vec![0.1, 0.1, 0.2, 0.2, 0.6, 0.4, 0.7, 0.3],
            later_actions: vec![0.5, 0.4, 0.2, 0.1],
        }
    }

    fn target_min(c: &Critic, s: &[f32], a: &[f32], g: &[f32]) -> f32 {
        c.target_q(s, a, g).unwrap()[0]
    }

    #[test]
    fn the_value_gradient_matches_finite_differences_of_the_value() {
        let mut c = critic(TargetKind::GoalChaining);
        let columns = vec![(0.5, 2.0, 1.0), (0.0, 0.5, 0.0), (0.0, 3.0, 0.0), (0.0, 1.0, 0.0)];
        c.set_input_scaling(InputScaling { columns }).unwrap();
        let (s, a, g) = (vec![0.2, -0.4, 0.7, 0.1], vec![0.3, -0.6], vec![0.5, 0.9]);
        let ValueGradient { values, states: ds, actions: da } =
            c.value_gradient(&s, &a, &g).unwrap();
        assert_eq!(values, c.value(&s, &a, &g).unwrap());
        let eps = 1e-2;
        let slope = |s2: &[f32], a2: &[f32], row: usize| {
            (c.value(s2, a2, &g).unwrap()[row] - values[row]) / eps
        };
        for j in 0..4 {
            let mut s2 = s.clone();
            s2[j] += eps;
            let fd = slope(&s2, &a, j / 2);
            assert!((fd - ds[j]).abs() < 2e-2 + 0.1 * fd.abs(), "state {j}: {fd} vs {}", ds[j]);
        }
        for j in 0..2 {
            let mut a2 = a.clone();
            a2[j] += eps;
            let fd = slope(&s, &a2, j);
            assert!((fd - da[j]).abs() < 2e-2 + 0.1 * fd.abs(), "action {j}: {fd} vs {}", da[j]);
        }
        assert!(ds.iter().chain(&da).any(|v| v.abs() > 1e-4), "{ds:?} {da:?}");
    }

    #[test]
    fn an_input_scaling_maps_every_row_before_the_heads() {
        let mut c = critic(TargetKind::GoalChaining);
        let plain = c.value(&[0.5, 1.0], &[0.0], &[0.5]).unwrap()[0];
        // (x - shift) * scale - offset per column: state (2, 0.5, 0) maps 0.5 -> -0.75 and
        // 1.0 -> -0.5; the action's column is the identity; the goal (0, 1, 1) 0.5 -> -0.5.
        let columns = vec![(2.0, 0.5, 0.0), (2.0, 0.5, 0.0), (0.0, 1.0, 0.0), (0.0, 1.0, 1.0)];
        c.set_input_scaling(InputScaling { columns }).unwrap();
        let scaled = c.value(&[0.5, 1.0], &[0.0], &[0.5]).unwrap()[0];
        let mut reference = critic(TargetKind::GoalChaining);
        assert_eq!(scaled, reference.value(&[-0.75, -0.5], &[0.0], &[-0.5]).unwrap()[0]);
        assert_ne!(scaled, plain);
        let wrong = InputScaling { columns: vec![(0.0, 1.0, 0.0); 3] };
        let err = reference.set_input_scaling(wrong).unwrap_err().to_string();
        assert!(err.contains("3 columns for inputs of 4"), "{err}");
    }

    /// Every parameter's gradient, in module order, as bits.
    fn grad_bits(heads: &TwinQ, grads: &GradientsParams) -> Vec<u32> {
        struct Bits<'a>(&'a GradientsParams, Vec<u32>);
        impl ModuleVisitor for Bits<'_> {
            fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
                let g = self.0.get::<D>(param.id).expect("every parameter has a gradient");
                let g = g.into_data().try_to_vec::<f32>().unwrap();
                self.1.extend(g.iter().map(|v| v.to_bits()));
            }
        }
        let mut bits = Bits(grads, Vec::new());
        heads.visit(&mut bits);
        bits.1
    }

    #[test]
    fn each_heads_own_graph_gives_the_summed_losss_gradients_bit_for_bit() {
        let c = critic(TargetKind::GoalChaining);
        let b = two_rows();
        let targets = c.targets(&b).unwrap();
        // The loss as one graph: 1/2 mean (Q1 - y)^2 + 1/2 mean (Q2 - y)^2.
        let device = Device::flex().autodiff();
        let x = c.inputs(&b.states, &b.actions, &b.goals, &device).unwrap();
        let y = Tensor::<2>::from_data(TensorData::new(targets.clone(), [2, 1]), &device);
        let (q1, q2) = c.online.forward(x);
        let td = (q1 - y.clone()).powi_scalar(2).mean().mul_scalar(0.5)
            + (q2 - y).powi_scalar(2).mean().mul_scalar(0.5);
        let loss = td.clone().detach().into_scalar::<f32>();
        let summed = grad_bits(&c.online, &GradientsParams::from_grads(td.backward(), &c.online));
        assert!(summed.iter().any(|&g| f32::from_bits(g) != 0.0));
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            let (td_loss, _, _, grads) = pool.install(|| c.td_grads(&b, &targets)).unwrap();
            assert_eq!(td_loss.to_bits(), loss.to_bits(), "{threads} thread(s)");
            assert_eq!(grad_bits(&c.online, &grads), summed, "{threads} thread(s)");
        }
    }

    #[test]
    fn targets_follow_the_configured_rule_row_by_row() {
        let b = two_rows();
        let gamma = 0.98f32;
        let c = critic(TargetKind::GoalChaining);
        let y = c.targets(&b).unwrap();
        assert!((y[0] - gamma * gamma).abs() < 1e-6, "in-window k = 3: gamma^2");
        let chained = gamma * target_min(&c, &[0.6, 0.4], &[0.2], &[0.9]);
        assert!((y[1] - chained).abs() < 1e-6, "{} vs {chained}", y[1]);

        let c = critic(TargetKind::MaxOverK);
        let y = c.targets(&b).unwrap();
        let q1 = target_min(&c, &[0.6, 0.4], &[0.2], &[0.9]);
        let q2 = target_min(&c, &[0.7, 0.3], &[0.1], &[0.9]);
        let naive = (gamma * q1).max(gamma * gamma * q2);
        assert!((y[1] - naive).abs() < 1e-6, "{} vs {naive}", y[1]);

        let y = critic(TargetKind::InWindowOnly).targets(&b).unwrap();
        assert_eq!(y[1], 0.0);

        // Two-step chaining bootstraps at the row's second later step with gamma^2, and leaves
        // the in-window row alone.
        let config = CriticConfig { hidden: vec![16], chain_steps: 2, ..CriticConfig::default() };
        let c = Critic::new(config, DIMS, 3, &Device::flex()).unwrap();
        let y = c.targets(&b).unwrap();
        assert!((y[0] - gamma * gamma).abs() < 1e-6);
        let two = gamma * gamma * target_min(&c, &[0.7, 0.3], &[0.1], &[0.9]);
        assert!((y[1] - two).abs() < 1e-6, "{} vs {two}", y[1]);
        let config = CriticConfig { hidden: vec![16], chain_steps: 3, ..CriticConfig::default() };
        let err = Critic::new(config, DIMS, 3, &Device::flex()).unwrap().targets(&b).unwrap_err();
        assert!(err.to_string().contains("chain_steps = 3 needs later_states of at least 3"));
    }

    #[test]
    fn the_target_heads_follow_the_online_heads_slowly() {
        let mut c = critic(TargetKind::GoalChaining);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let probe = |c: &Critic| {
            (c.q_values(&[0.0, 0.1], &[1.0], &[0.3]).unwrap().0[0], {
                let (q1, _) =
                    c.target.forward(c.inputs(&[0.0, 0.1], &[1.0], &[0.3], &c.device).unwrap());
                to_vec(q1)[0]
            })
        };
        let (online0, target0) = probe(&c);
        assert_eq!(online0, target0, "the target starts as a copy");
        for _ in 0..9 {
            c.update(&two_rows(), &mut rng).unwrap();
        }
        assert_eq!(probe(&c).1, target0, "no Polyak step before step 10");
        c.update(&two_rows(), &mut rng).unwrap();
        let (online, target) = probe(&c);
        // After one Polyak step with tau = 0.005 the target moved 0.5% of the way.
        let expected = target0 + 0.005 * (online - target0);
        assert!((target - expected).abs() < 1e-4 * (1.0 + online.abs()), "{target} vs {expected}");
        assert_eq!(c.steps(), 10);
    }

    #[test]
    fn the_conservative_penalty_is_reported_and_trained() {
        let config = CriticConfig {
            hidden: vec![16],
            conservative: Some(ConservativeConfig::default()),
            ..CriticConfig::default()
        };
        let mut c = Critic::new(config, DIMS, 3, &Device::flex()).unwrap();
        let m = c.update(&two_rows(), &mut ChaCha8Rng::seed_from_u64(0)).unwrap();
        assert!(m.penalty > 0.0 && m.penalty.is_finite(), "{m:?}");
        assert_eq!(m.in_window, 0.5);
    }

    #[test]
    fn bad_batches_are_named_and_change_nothing() {
        let mut c = critic(TargetKind::GoalChaining);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut b = two_rows();
        b.next_states.pop();
        let err = c.update(&b, &mut rng).unwrap_err().to_string();
        assert!(err.contains("next_states holds 3 numbers, 2 rows need 4"), "{err}");
        let mut b = two_rows();
        b.goals[1] = f32::NAN;
        let err = c.update(&b, &mut rng).unwrap_err().to_string();
        assert!(err.contains("row 1") && err.contains("NaN"), "{err}");
        assert_eq!(c.steps(), 0);
        let err = c.update(&CriticBatch::default(), &mut rng).unwrap_err().to_string();
        assert!(err.contains("empty"), "{err}");
    }
}
