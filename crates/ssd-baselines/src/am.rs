//! Actionable Models (Chebotar et al. 2021), offline, as GoFAR's framework runs it
//! (`actionablemodel_agent.py`, method `actionablemodel`): half the goals relabelled to future
//! achieved goals, a TD critic with
//!
//! - **goal chaining**: the second half of each batch takes goals permuted among its rows
//!   ([`crate::her::Transitions::chain_goals`]), so that values propagate between trajectories;
//!   their targets bootstrap on the permuted goal (GoFAR's code bootstraps those rows on the
//!   unpermuted one, which reads as a defect; ours follows the method);
//! - a **conservative term**: per state 10 uniform random actions, one drawn with probabilities
//!   softmax(Q) (no gradient through the draw), the mean of its Q added to the critic's loss
//!   (weight `conservative_weight`, GoFAR's 1; linear, so it pushes Q down without bound where
//!   the TD term does not hold it up);
//!
//! and the actor ascending the critic, `L_pi = -mean Q(s, pi(s, g), g)`. Actor step, then critic.

use burn::tensor::activation::softmax;
use burn::tensor::{Tensor, TensorData};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssd_data::FETCH_ACTION_DIM;

use crate::error::BaselineError;
use crate::learner::{Batch, Learner, Losses};

/// Random actions per state of the conservative term.
const RANDOM_ACTIONS: usize = 10;

pub(crate) fn update(l: &mut Learner, b: &Batch) -> Result<Losses, BaselineError> {
    let y = l.td_target(b);
    let pi = l.actor.forward(b.x.clone());
    let actor =
        l.actor_step(l.critics().online.forward(b.x.clone(), pi).mean().neg(), "AM actor loss")?;
    let q = l.critics().online.forward(b.x.clone(), b.actions.clone());
    let penalty = conservative_term(l, b).mul_scalar(l.config.conservative_weight);
    let critic = l.critic_step((q - y).powi_scalar(2).mean() + penalty)?;
    Ok(Losses { actor, critic: Some(critic) })
}

/// `mean_b Q(s_b, a*_b, g_b)`, `a*_b` one of [`RANDOM_ACTIONS`] uniform actions drawn with
/// probabilities softmax over their Q.
fn conservative_term(l: &Learner, b: &Batch) -> Tensor<1> {
    let [rows, width] = b.x.dims();
    let mut rng = ChaCha8Rng::seed_from_u64(l.config.seed);
    rng.set_stream(11);
    rng.set_word_pos(u128::from(l.steps() as u64) << 24);
    let m = RANDOM_ACTIONS;
    let actions: Vec<f32> =
        (0..rows * m * FETCH_ACTION_DIM).map(|_| rng.random_range(-1.0..=1.0)).collect();
    let device = b.x.device();
    let actions =
        Tensor::<2>::from_data(TensorData::new(actions, [rows * m, FETCH_ACTION_DIM]), &device);
    let x = b.x.clone().unsqueeze_dim::<3>(1).expand([rows, m, width]).reshape([rows * m, width]);
    let q = l.critics().online.forward(x, actions).reshape([rows, m]);
    let probs: Vec<f32> = softmax(q.clone().detach(), 1).into_data().try_to_vec().expect("f32");
    let mut pick = vec![0.0f32; rows * m];
    for (row, p) in probs.chunks_exact(m).enumerate() {
        let u: f32 = rng.random_range(0.0..1.0);
        let mut acc = 0.0;
        let chosen = p.iter().position(|&pj| {
            acc += pj;
            u < acc
        });
        pick[row * m + chosen.unwrap_or(m - 1)] = 1.0;
    }
    let pick = Tensor::<2>::from_data(TensorData::new(pick, [rows, m]), &device);
    (q * pick).sum_dim(1).mean()
}
