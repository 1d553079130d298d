//! WGCSL (Yang et al. 2022) as GoFAR's framework runs it (`gcsl_agent.py`, method `wgcsl`):
//! every goal relabelled to a future achieved goal, a TD critic, and the GCSL regression
//! weighted per transition,
//!
//! `A = y - Q(s, a, g)`, `w = gamma^d * min(exp(A), 10)`,
//! `L_pi = mean(w * (pi(s, g) - a)^2)`, `L_Q = mean((y - Q(s, a, g))^2)`,
//!
//! with `y` the TD target and `d` the relabelling offset (the `gamma^d` factor can be dropped:
//! `discount_weights`); the actor's step, then the critic's. The advantage is the TD error, as
//! in GoFAR's code when its paper was published; with [`WgcslAdvantage::Policy`] it is
//! `y - clip(Q(s, pi(s, g), g), -50, 0)`, as since its commit "fix wgcsl implementation".
//! No best-advantage filter and no constant `C` (the WGCSL paper's; GoFAR's code has neither).

use crate::config::WgcslAdvantage;
use crate::error::BaselineError;
use crate::learner::{Batch, Learner, Losses};

/// The cap of the exponentiated advantage.
const MAX_WEIGHT: f32 = 10.0;

pub(crate) fn update(l: &mut Learner, b: &Batch) -> Result<Losses, BaselineError> {
    let y = l.td_target(b);
    let clip = 1.0 / (1.0 - l.config.gamma);
    let critic = &l.critics().online;
    let baseline = match l.config.advantage {
        WgcslAdvantage::Policy => {
            let q_pi = critic.forward(b.x.clone(), l.actor.forward(b.x.clone()).detach());
            q_pi.clamp(-clip, 0.0)
        }
        WgcslAdvantage::TdError => critic.forward(b.x.clone(), b.actions.clone()),
    };
    let advantage = y.clone() - baseline.detach();
    let mut weight = advantage.clone().exp().clamp_max(MAX_WEIGHT).detach();
    if l.config.discount_weights {
        weight = b.discounts.clone() * weight;
    }
    if l.steps().is_multiple_of(1000) {
        // `RUST_LOG=ssd_baselines=debug`: the weights' mean and how many hit the cap.
        let w: Vec<f32> = weight.clone().into_data().try_to_vec().expect("f32");
        let a: Vec<f32> = advantage.into_data().try_to_vec().expect("f32");
        let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        let capped = a.iter().filter(|x| x.exp() >= MAX_WEIGHT).count();
        tracing::debug!(
            step = l.steps(),
            weight = mean(&w),
            advantage = mean(&a),
            capped,
            "WGCSL weights"
        );
    }
    let error = (l.actor.forward(b.x.clone()) - b.actions.clone()).powi_scalar(2).mean_dim(1);
    let actor = l.actor_step((error * weight).mean(), "WGCSL actor loss")?;
    let q = l.critics().online.forward(b.x.clone(), b.actions.clone());
    let critic = l.critic_step((q - y).powi_scalar(2).mean())?;
    Ok(Losses { actor, critic: Some(critic) })
}
