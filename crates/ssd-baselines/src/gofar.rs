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
//!   actor's step, then the value's.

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

pub(crate) fn update(l: &mut Learner, b: &Batch) -> Result<Losses, BaselineError> {
    let gamma = l.config.gamma;
    let nets = l.gofar.as_ref().expect("GoFAR's networks");
    let reward = nets.discriminator.forward(b.achieved_goal.clone()).detach();
    let next = nets.value_target.forward_input(b.x_next.clone());
    let next = Tensor::<2>::from_data(next.into_data(), &reward.device());
    let e = reward + next.mul_scalar(gamma) - nets.value.forward_input(b.x.clone());
    let initial = nets.value.forward_input(b.x_first.clone()).mean().mul_scalar(1.0 - gamma);
    let value_loss = initial + e.clone().add_scalar(1.0).powi_scalar(2).mean();
    let weight = relu(e.detach().add_scalar(1.0));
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
