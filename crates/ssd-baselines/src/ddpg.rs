//! Offline DDPG with HER relabelling as GoFAR's framework runs it (`ddpg_agent.py`, method
//! `ddpg`): half the goals relabelled to future achieved goals, a TD critic, and the actor
//! ascending it with a penalty on the action's size,
//!
//! `L_pi = -mean Q(s, pi(s, g), g) + 1.0 * mean(pi(s, g)^2)`, `L_Q = mean((y - Q(s, a, g))^2)`,
//!
//! with `y` the TD target; the actor's step, then the critic's.

use crate::error::BaselineError;
use crate::learner::{Batch, Learner, Losses};

pub(crate) fn update(l: &mut Learner, b: &Batch) -> Result<Losses, BaselineError> {
    let y = l.td_target(b);
    let pi = l.actor.forward(b.x.clone());
    let q_pi = l.critics().online.forward(b.x.clone(), pi.clone());
    let loss = q_pi.mean().neg() + pi.powi_scalar(2).mean().mul_scalar(l.config.action_l2);
    let actor = l.actor_step(loss, "DDPG actor loss")?;
    let q = l.critics().online.forward(b.x.clone(), b.actions.clone());
    let critic = l.critic_step((q - y).powi_scalar(2).mean())?;
    Ok(Losses { actor, critic: Some(critic) })
}
