//! GCSL (Ghosh et al., goal-conditioned supervised learning) as GoFAR's framework runs it
//! (`gcsl_agent.py`, method `gcsl`): every goal relabelled to a future achieved goal (`p = 1`),
//! and the deterministic actor regressed onto the dataset's actions,
//!
//! `L = mean_(batch, dims) (pi(s, g) - a)^2`,
//!
//! by Adam (lr 5e-4), batch 512, 40,000 updates.

use crate::error::BaselineError;
use crate::learner::{Batch, Learner, Losses};

pub(crate) fn update(l: &mut Learner, b: &Batch) -> Result<Losses, BaselineError> {
    let loss = (l.actor.forward(b.x.clone()) - b.actions.clone()).powi_scalar(2).mean();
    let actor = l.actor_step(loss, "GCSL loss")?;
    Ok(Losses { actor, critic: None })
}
