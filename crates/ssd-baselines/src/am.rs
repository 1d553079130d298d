//! Actionable Models (Chebotar et al. 2021), offline, as GoFAR's framework runs it
//! (`actionablemodel_agent.py`, method `actionablemodel`): half the goals relabelled to future
//! achieved goals, a TD critic with
//!
//! - **goal chaining**: the second half of each batch takes goals permuted among its rows
//!   ([`crate::her::Transitions::chain_goals`]), so that values propagate between trajectories;
//!   their targets bootstrap on the permuted goal ([`AmChaining::Method`], the default);
//!   GoFAR's code instead takes the online `Q(s, a, g')` as their reward and bootstraps on the
//!   unpermuted goal ([`AmChaining::GofarCode`], an option);
//! - a **conservative term**, GoFAR's code's, off by default (the SSD paper's AM loss has none):
//!   per state 10 uniform random actions, one drawn with probabilities softmax(Q) (no gradient
//!   through the draw; the ten are valued without the autodiff graph, and only the drawn one
//!   with it), the mean of its Q added to the critic's loss (weight `conservative_weight`:
//!   0 by default, GoFAR's 1 as an option; linear, so it pushes Q down without bound where the
//!   TD term does not hold it up: on FetchPush it holds AM at the success of random actions,
//!   `docs/results.md`);
//!
//! and the actor ascending the critic, `L_pi = -mean Q(s, pi(s, g), g)`. Actor step, then critic.

use burn::module::Module;
use burn::tensor::activation::softmax;
use burn::tensor::{Tensor, TensorData};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssd_data::FETCH_ACTION_DIM;

use crate::config::AmChaining;
use crate::error::BaselineError;
use crate::learner::{Batch, Learner, Losses};

/// Random actions per state of the conservative term.
const RANDOM_ACTIONS: usize = 10;

pub(crate) fn update(l: &mut Learner, b: &Batch) -> Result<Losses, BaselineError> {
    let y = match l.config.am_chaining {
        AmChaining::Method => l.td_target(b),
        AmChaining::GofarCode => gofar_code_target(l, b),
    };
    let pi = l.actor.forward(b.x.clone());
    let actor =
        l.actor_step(l.critics().online.forward(b.x.clone(), pi).mean().neg(), "AM actor loss")?;
    let q = l.critics().online.forward(b.x.clone(), b.actions.clone());
    let mut loss = (q - y).powi_scalar(2).mean();
    // Weight 0 turns the term off: it is not computed (it costs more than the rest of the update).
    if l.config.conservative_weight > 0.0 {
        loss = loss + conservative_term(l, b).mul_scalar(l.config.conservative_weight);
    }
    let critic = l.critic_step(loss)?;
    Ok(Losses { actor, critic: Some(critic) })
}

/// GoFAR's code's targets: the first half's as DDPG's; the chained half's reward replaced by
/// the online `Q(s, a, g')` (no gradient) and bootstrapped on the goals before the permutation.
fn gofar_code_target(l: &Learner, b: &Batch) -> Tensor<2> {
    let rows = b.x.dims()[0];
    let x_next = b.x_next_unchained.clone().expect("AM's batches are chained");
    let q = l.critics().online.valid().forward(b.x.clone().inner(), b.actions.clone().inner());
    let q: Vec<f32> = q.into_data().try_to_vec().expect("f32");
    let mut rewards: Vec<f32> = b.rewards.clone().into_data().try_to_vec().expect("f32");
    rewards[rows / 2..].copy_from_slice(&q[rows / 2..]);
    let rewards = Tensor::<2>::from_data(TensorData::new(rewards, [rows, 1]), &x_next.device());
    l.td_target_of(rewards, x_next)
}

/// `mean_b Q(s_b, a*_b, g_b)`, `a*_b` one of [`RANDOM_ACTIONS`] uniform actions drawn with
/// probabilities softmax over their Q. The draw's Q are computed off the autodiff graph; the
/// term's gradient flows through the drawn actions' Q alone (a tenth of the rows).
fn conservative_term(l: &Learner, b: &Batch) -> Tensor<1> {
    let [rows, width] = b.x.dims();
    let mut rng = ChaCha8Rng::seed_from_u64(l.config.seed);
    rng.set_stream(11);
    rng.set_word_pos(u128::from(l.steps() as u64) << 24);
    let (m, a) = (RANDOM_ACTIONS, FETCH_ACTION_DIM);
    let actions: Vec<f32> = (0..rows * m * a).map(|_| rng.random_range(-1.0..=1.0)).collect();
    let x = b.x.clone().inner();
    let plain = x.device();
    let all = Tensor::<2>::from_data(TensorData::new(actions.clone(), [rows * m, a]), &plain);
    let x = x.unsqueeze_dim::<3>(1).expand([rows, m, width]).reshape([rows * m, width]);
    let q = l.critics().online.valid().forward(x, all).reshape([rows, m]);
    let probs: Vec<f32> = softmax(q, 1).into_data().try_to_vec().expect("f32");
    let mut drawn = Vec::with_capacity(rows * a);
    for (row, p) in probs.chunks_exact(m).enumerate() {
        let u: f32 = rng.random_range(0.0..1.0);
        let mut acc = 0.0;
        let chosen = p.iter().position(|&pj| {
            acc += pj;
            u < acc
        });
        let j = row * m + chosen.unwrap_or(m - 1);
        drawn.extend_from_slice(&actions[j * a..(j + 1) * a]);
    }
    let drawn = Tensor::<2>::from_data(TensorData::new(drawn, [rows, a]), &b.x.device());
    l.critics().online.forward(b.x.clone(), drawn).mean()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{FetchConfig, FetchMethod};
    use crate::her::Transitions;

    fn values(t: Tensor<2>) -> Vec<f32> {
        t.into_data().try_to_vec().expect("f32")
    }

    #[test]
    fn gofar_codes_chained_rows_take_the_online_q_as_reward_and_bootstrap_on_the_old_goal() {
        let (rows, od) = (16, 5);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut draw = |n: usize| (0..n).map(|_| rng.random_range(-3.0..3.0)).collect::<Vec<f32>>();
        let mut t = Transitions {
            obs: draw(rows * od),
            goals: draw(rows * 3),
            actions: draw(rows * 4),
            next_obs: draw(rows * od),
            rewards: vec![-1.0; rows],
            achieved: draw(rows * 3),
            next_achieved: draw(rows * 3),
            first_obs: draw(rows * od),
            offsets: vec![0; rows],
            unchained_goals: None,
            last_tenth: vec![false; rows],
        };
        t.chain_goals(&mut ChaCha8Rng::seed_from_u64(4));
        let config = FetchConfig {
            hidden: vec![32],
            am_chaining: AmChaining::GofarCode,
            ..FetchConfig::of(FetchMethod::Am)
        };
        let plain = ssd_model::BackendKind::Flex.device().unwrap();
        let train = plain.clone().autodiff();
        let l = Learner::new(&config, od, &train);
        let b = Batch::new(&t, od, config.gamma, (&train, &plain));
        let got = values(gofar_code_target(&l, &b));
        let c = l.critics();
        let x_old = b.x_next_unchained.clone().unwrap();
        let q_next = values(c.target.forward(x_old.clone(), c.actor_target.forward(x_old)));
        let q = values(c.online.valid().forward(b.x.clone().inner(), b.actions.clone().inner()));
        let method = values(l.td_target(&b));
        let gamma = config.gamma as f32;
        let mut differs = 0;
        for i in 0..rows {
            let r = if i < rows / 2 { t.rewards[i] } else { q[i] };
            let want = (r + gamma * q_next[i]).clamp(-50.0, 0.0);
            assert!((got[i] - want).abs() < 1e-5, "row {i}: {} against {want}", got[i]);
            if i < rows / 2 {
                assert!((got[i] - method[i]).abs() < 1e-5, "row {i}: the first half is DDPG's");
            } else if (got[i] - method[i]).abs() > 1e-3 {
                differs += 1;
            }
        }
        assert!(differs > 0, "the chained half's targets equal the method's: {got:?}");
    }
}
