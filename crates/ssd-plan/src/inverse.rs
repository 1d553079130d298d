//! The inverse dynamics model `a_t = F(s_t, s_{t+1})` of the paper's Maze2D planner: an MLP fitted
//! on the dataset's consecutive states, which turns a plan's next state into an action.
//!
//! The authors' code follows the plan with a waypoint PD controller instead
//! ([`crate::waypoint_action`]); `eval.follower` chooses between the two.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use ssd_critic::Mlp;
use ssd_data::{EpisodeStore, Normalizer};
use ssd_model::reinitialize;

use crate::error::PlanError;

/// How the inverse dynamics model is fitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InverseDynamicsConfig {
    /// Hidden widths of the MLP `[s_t | s_(t+1)] -> a_t` (Mish activations).
    pub hidden: Vec<usize>,
    /// Adam steps.
    pub steps: usize,
    /// Transitions per step.
    pub batch_size: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
}

impl Default for InverseDynamicsConfig {
    fn default() -> Self {
        InverseDynamicsConfig {
            hidden: vec![256, 256],
            steps: 1500,
            batch_size: 256,
            learning_rate: 1e-3,
        }
    }
}

/// A fitted `F(s_t, s_(t+1))`, with the state normaliser it was fitted with.
#[derive(Debug, Clone)]
pub struct InverseDynamics {
    net: Mlp,
    obs: Normalizer,
    obs_dim: usize,
    act_dim: usize,
    /// Mean squared action error on the last fitting batch.
    pub final_loss: f32,
}

impl InverseDynamics {
    /// Fits `F` on the consecutive states of `store`'s episodes (states normalised by `obs`,
    /// actions as recorded), seeded by `seed`.
    pub fn fit(
        store: &EpisodeStore,
        obs: &Normalizer,
        config: &InverseDynamicsConfig,
        seed: u64,
        device: &Device,
    ) -> Result<Self, PlanError> {
        let (od, ad) = (store.obs_dim(), store.act_dim());
        // Rows whose next row is in the same episode.
        let rows: Vec<usize> = store.episodes().iter().flat_map(|e| e.start..e.end - 1).collect();
        if rows.is_empty() || config.steps == 0 || config.batch_size == 0 {
            return Err(PlanError::InverseDynamicsSettings {
                transitions: rows.len(),
                steps: config.steps,
                batch_size: config.batch_size,
            });
        }
        let train_device = device.clone().autodiff();
        let mut widths = vec![2 * od];
        widths.extend_from_slice(&config.hidden);
        widths.push(ad);
        let mut net = reinitialize(Mlp::new(&widths, &train_device), seed);
        let mut optim: ModuleOptimizer = AdamConfig::new().init();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let b = config.batch_size;
        let mut final_loss = f32::NAN;
        for _ in 0..config.steps {
            let mut input = Vec::with_capacity(b * 2 * od);
            let mut target = Vec::with_capacity(b * ad);
            for _ in 0..b {
                let row = rows[rng.random_range(0..rows.len())];
                input.extend_from_slice(store.observation(row));
                input.extend_from_slice(store.observation(row + 1));
                target.extend_from_slice(store.action(row));
            }
            obs.normalize(&mut input); // both states of each [s | s'] row
            let x = Tensor::<2>::from_data(TensorData::new(input, [b, 2 * od]), &train_device);
            let y = Tensor::<2>::from_data(TensorData::new(target, [b, ad]), &train_device);
            let loss = (net.forward(x) - y).powi_scalar(2).mean();
            final_loss = loss.clone().detach().into_scalar::<f32>();
            if !final_loss.is_finite() {
                return Err(PlanError::NonFinite {
                    what: "inverse dynamics loss",
                    value: final_loss,
                });
            }
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = optim.step(config.learning_rate, net, grads);
        }
        Ok(InverseDynamics {
            net: net.valid(),
            obs: obs.clone(),
            obs_dim: od,
            act_dim: ad,
            final_loss,
        })
    }

    /// Actions `[n, act]` that take each raw state of `states` `[n, obs]` to the matching row of
    /// `next` `[n, obs]`, clipped to [-1, 1].
    pub fn actions(&self, states: &[f32], next: &[f32]) -> Vec<f32> {
        let n = states.len() / self.obs_dim.max(1);
        let mut input = Vec::with_capacity(n * 2 * self.obs_dim);
        for i in 0..n {
            input.extend_from_slice(&states[i * self.obs_dim..(i + 1) * self.obs_dim]);
            input.extend_from_slice(&next[i * self.obs_dim..(i + 1) * self.obs_dim]);
        }
        self.obs.normalize(&mut input); // both states of each [s | s'] row
        let device = self.net.devices().into_iter().next().expect("a module lives on a device");
        let x = Tensor::<2>::from_data(TensorData::new(input, [n, 2 * self.obs_dim]), &device);
        let out = self.net.forward(x).clamp(-1.0, 1.0).into_data();
        let out = out.try_to_vec::<f32>().expect("f32 actions");
        debug_assert_eq!(out.len(), n * self.act_dim);
        out
    }
}
