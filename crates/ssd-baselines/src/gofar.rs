//! GoFAR (Ma et al. 2022, goal-conditioned f-advantage regression) as its authors' framework
//! runs it (`gofar_agent.py`, `discriminator.py`, method `gofar`, chi-square): no hindsight
//! relabelling (`p = 0`), and
//!
//! - a discriminator `D(x, g)` ([`crate::nets::Discriminator`], Adam 5e-4) telling goals
//!   `(g, g)` from achieved goals `(ag_t, g)`: binary cross-entropy plus
//!   `0.01 (||grad_x D(x_mix)|| - 1)^2`, `x_mix` a random mix of the two; `target_every` steps on
//!   batches of their own at the start of each cycle;
//! - its logit as the reward `r(ag_t, g)`, and a value `V(s, g)` trained on the chi-square dual,
//!   `e = r + gamma V'(s', g) - V(s, g)`, `L_V = (1 - gamma) mean V(s_0, g) + mean (e + 1)^2`,
//!   `s_0` the first state of the row's episode;
//! - the regression weighted by `w = max(0, e + 1)`: `L_pi = mean(w (pi(s, g) - a)^2)`; the
//!   actor's step, then the value's. Ours, as an option: `w` capped
//!   ([`crate::FetchConfig::gofar_weight_cap`]).

use burn::optim::GradientsParams;
use burn::tensor::activation::{relu, softplus};
use burn::tensor::{Tensor, TensorData};
use rand::RngExt;
use ssd_data::FETCH_GOAL_DIM;

use crate::error::BaselineError;
use crate::learner::{Batch, Learner, Losses};

/// One discriminator step on `b`: goals `(g, g)` against achieved goals `(ag_t, g)`.
pub(crate) fn discriminator_step(l: &mut Learner, b: &Batch) -> Result<f32, BaselineError> {
    let (lr, weight) = (l.config.discriminator_lr, l.config.gradient_penalty);
    // The steps run before the update they precede: that update's number.
    let step = l.steps() + 1;
    let nets = l.gofar.as_mut().expect("GoFAR's networks");
    let (positives, negatives) = (b.goal_goal.clone(), b.achieved_goal.clone());
    let rows = positives.dims()[0];
    let alpha: Vec<f32> = (0..rows).map(|_| nets.rng.random_range(0.0..1.0)).collect();
    let device = positives.device();
    let alpha = Tensor::<2>::from_data(TensorData::new(alpha, [rows, 1]), &device)
        .expand([rows, 2 * FETCH_GOAL_DIM]);
    let mix = positives.clone() * alpha.clone() + negatives.clone() * alpha.neg().add_scalar(1.0);
    let d = &nets.discriminator;
    let bce = softplus(d.forward(positives).neg(), 1.0).mean()
        + softplus(d.forward(negatives), 1.0).mean();
    let norm = d.input_gradient(mix).powi_scalar(2).sum_dim(1).sqrt();
    let loss = bce + norm.sub_scalar(1.0).powi_scalar(2).mean().mul_scalar(weight);
    let value = loss.clone().detach().into_scalar::<f32>();
    if !value.is_finite() {
        return Err(BaselineError::NonFinite { what: "GoFAR discriminator loss", value, step });
    }
    let grads = GradientsParams::from_grads(loss.backward(), &nets.discriminator);
    nets.discriminator = nets.disc_optim.step(lr, nets.discriminator.clone(), grads);
    Ok(value)
}

/// `RUST_LOG=ssd_baselines=debug`: the reward's and the residual's mean and spread, and how
/// the weights spread over the batch (the share at zero, the largest, the effective share
/// `(sum w)^2 / (n sum w^2)`, the share of their mass on rows at their goal, `r = 0`, and on
/// rows of the file's expert episodes).
fn log_weights(step: usize, (reward, e, weight): (&Tensor<2>, &Tensor<2>, &Tensor<2>), b: &Batch) {
    let vec = |t: &Tensor<2>| -> Vec<f64> {
        let v: Vec<f32> = t.clone().detach().into_data().try_to_vec().expect("f32");
        v.into_iter().map(f64::from).collect()
    };
    let (reward, e, w, r) = (vec(reward), vec(e), vec(weight), vec(&b.rewards));
    let n = w.len() as f64;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let std = |v: &[f64]| (v.iter().map(|x| (x - mean(v)).powi(2)).sum::<f64>() / n).sqrt();
    let (sum, sum_sq) = (w.iter().sum::<f64>(), w.iter().map(|x| x * x).sum::<f64>());
    let at_goal: f64 = w.iter().zip(&r).filter(|(_, r)| **r == 0.0).map(|(w, _)| w).sum();
    let expert: f64 = w.iter().zip(&b.last_tenth).filter(|(_, e)| **e).map(|(w, _)| w).sum();
    let expert_rows = b.last_tenth.iter().filter(|e| **e).count() as f64 / n;
    tracing::debug!(
        step,
        reward = mean(&reward),
        reward_std = std(&reward),
        residual = mean(&e),
        residual_std = std(&e),
        zero = w.iter().filter(|x| **x == 0.0).count() as f64 / n,
        max = w.iter().copied().fold(0.0, f64::max),
        effective = sum * sum / (n * sum_sq.max(f64::MIN_POSITIVE)),
        at_goal_rows = r.iter().filter(|r| **r == 0.0).count() as f64 / n,
        at_goal_mass = at_goal / sum.max(f64::MIN_POSITIVE),
        expert_rows,
        expert_mass = expert / sum.max(f64::MIN_POSITIVE),
        "GoFAR weights"
    );
}

pub(crate) fn update(l: &mut Learner, b: &Batch) -> Result<Losses, BaselineError> {
    let gamma = l.config.gamma;
    let nets = l.gofar.as_ref().expect("GoFAR's networks");
    let reward = nets.discriminator.forward(b.achieved_goal.clone()).detach();
    let next = nets.value_target.forward_input(b.x_next.clone());
    let next = Tensor::<2>::from_data(next.into_data(), &reward.device());
    let e = reward.clone() + next.mul_scalar(gamma) - nets.value.forward_input(b.x.clone());
    let initial = nets.value.forward_input(b.x_first.clone()).mean().mul_scalar(1.0 - gamma);
    let value_loss = initial + e.clone().add_scalar(1.0).powi_scalar(2).mean();
    let mut weight = relu(e.clone().detach().add_scalar(1.0));
    if let Some(cap) = l.config.gofar_weight_cap {
        weight = weight.clamp_max(cap);
    }
    if l.steps().is_multiple_of(1000) && tracing::enabled!(tracing::Level::DEBUG) {
        log_weights(l.steps(), (&reward, &e, &weight), b);
    }
    let error = (l.actor.forward(b.x.clone()) - b.actions.clone()).powi_scalar(2).mean_dim(1);
    let actor = l.actor_step((error * weight).mean(), "GoFAR actor loss")?;
    let lr = l.config.critic_lr;
    let value = value_loss.clone().detach().into_scalar::<f32>();
    if !value.is_finite() {
        let step = l.steps();
        return Err(BaselineError::NonFinite { what: "GoFAR value loss", value, step });
    }
    let nets = l.gofar.as_mut().expect("GoFAR's networks");
    let grads = GradientsParams::from_grads(value_loss.backward(), &nets.value);
    nets.value = nets.value_optim.step(lr, nets.value.clone(), grads);
    Ok(Losses { actor, critic: Some(value) })
}
