//! GCSL (Ghosh et al., goal-conditioned supervised learning) as GoFAR's framework runs it
//! (`gcsl_agent.py`, method `gcsl`): every goal relabelled to a future achieved goal (`p = 1`),
//! and the deterministic actor regressed onto the dataset's actions,
//! `L = mean_(batch, dims) (pi(s, g) - a)^2`, by Adam (lr 5e-4), batch 512, 40,000 updates.

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};
use ssd_data::{FETCH_ACTION_DIM, FETCH_GOAL_DIM, FetchDataset};

use crate::error::BaselineError;
use crate::her::HerSampler;
use crate::normalizer::RunningNormalizer;
use crate::policy::{Actor, GoalPolicy};

/// GCSL's settings (defaults: GoFAR's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GcslConfig {
    /// Gradient updates (GoFAR: 100 epochs x 20 cycles x 20 = 40,000).
    pub updates: usize,
    /// Transitions per update (GoFAR: 512).
    pub batch_size: usize,
    /// Adam's learning rate (GoFAR: 5e-4).
    pub learning_rate: f64,
    /// Probability of relabelling a goal to a future achieved goal (GCSL: 1).
    pub future_p: f64,
    /// Hidden widths of the actor (GoFAR: 3 x 256).
    pub hidden: Vec<usize>,
    /// Seed of the weights and of every batch.
    pub seed: u64,
    /// Train and act on the first this many observation dims only (`None`: all of them, as
    /// GoFAR; SSD's Fetch configs keep 11, the authors' choice).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_obs_dims: Option<usize>,
}

impl Default for GcslConfig {
    fn default() -> Self {
        GcslConfig {
            updates: 40_000,
            batch_size: 512,
            learning_rate: 5e-4,
            future_p: 1.0,
            hidden: vec![256, 256, 256],
            seed: 0,
            keep_obs_dims: None,
        }
    }
}

/// Trains GCSL on `data` on `device`; `on_update` sees each update's number and loss.
pub fn train_gcsl(
    data: &FetchDataset,
    config: &GcslConfig,
    device: &Device,
    mut on_update: impl FnMut(usize, f32),
) -> Result<GoalPolicy, BaselineError> {
    if config.updates == 0 || config.batch_size == 0 || config.learning_rate <= 0.0 {
        return Err(BaselineError::Settings(format!(
            "GCSL needs updates, batch_size and learning_rate > 0, got {}, {} and {}",
            config.updates, config.batch_size, config.learning_rate
        )));
    }
    let sampler = HerSampler::new(data, config.future_p, config.seed)?;
    let keep = config.keep_obs_dims.unwrap_or(sampler.obs_dim());
    if keep == 0 || keep > sampler.obs_dim() {
        return Err(BaselineError::Settings(format!(
            "keep_obs_dims must be in 1..={}, got {keep}",
            sampler.obs_dim()
        )));
    }
    let mut sampler = sampler.keep_obs_dims(keep);
    let (od, b) = (keep, config.batch_size);
    let train_device = device.clone().autodiff();
    let widths: Vec<usize> = std::iter::once(od + FETCH_GOAL_DIM)
        .chain(config.hidden.iter().copied())
        .chain([FETCH_ACTION_DIM])
        .collect();
    let mut actor = Actor::new(&widths, config.seed, &train_device);
    let mut optim: ModuleOptimizer = AdamConfig::new().init();
    let (mut obs_norm, mut goal_norm) = (RunningNormalizer::new(od), RunningNormalizer::new(3));
    for update in 1..=config.updates {
        let mut batch = sampler.sample(b);
        // GoFAR adds each batch to the normalisers before using it.
        obs_norm.update(&batch.obs);
        goal_norm.update(&batch.goals);
        obs_norm.normalize(&mut batch.obs);
        goal_norm.normalize(&mut batch.goals);
        let mut input = Vec::with_capacity(b * (od + FETCH_GOAL_DIM));
        for i in 0..b {
            input.extend_from_slice(&batch.obs[i * od..(i + 1) * od]);
            input.extend_from_slice(&batch.goals[i * FETCH_GOAL_DIM..(i + 1) * FETCH_GOAL_DIM]);
        }
        let x = Tensor::<2>::from_data(TensorData::new(input, [b, od + 3]), &train_device);
        let y = Tensor::<2>::from_data(TensorData::new(batch.actions, [b, 4]), &train_device);
        let loss = (actor.forward(x) - y).powi_scalar(2).mean();
        let value = loss.clone().detach().into_scalar::<f32>();
        if !value.is_finite() {
            return Err(BaselineError::NonFinite { what: "GCSL loss", value, step: update });
        }
        let grads = GradientsParams::from_grads(loss.backward(), &actor);
        actor = optim.step(config.learning_rate, actor, grads);
        on_update(update, value);
    }
    Ok(GoalPolicy { actor: actor.valid(), obs: obs_norm, goal: goal_norm, obs_dim: od })
}

/// A GCSL run on a Fetch dataset file, trained and evaluated.
#[derive(Debug, Clone, Serialize)]
pub struct GcslRun {
    /// The method, `gcsl`.
    pub method: &'static str,
    /// Its settings.
    pub config: GcslConfig,
    /// The dataset file.
    pub data: std::path::PathBuf,
    /// The loss of the last update.
    pub final_loss: f32,
    /// Seconds of training.
    pub train_seconds: f64,
    /// The evaluation by SSD's Fetch protocol.
    pub eval: ssd_plan::FetchEvalReport,
}

impl GcslRun {
    /// One line for people: the training and the evaluation's metrics.
    pub fn summary(&self) -> String {
        let r = &self.eval;
        format!(
            "{} {} ({} updates in {:.0} s, final loss {:.4}; {} episodes, seed {}): success {:.2} \
             ± {:.2}, discounted return {:.2} ± {:.2}, final distance {:.3} ± {:.3} (s.e.)",
            self.method,
            r.env,
            self.config.updates,
            self.train_seconds,
            self.final_loss,
            r.episodes,
            r.seed,
            r.success,
            r.success_stderr,
            r.discounted_return,
            r.return_stderr,
            r.final_distance,
            r.distance_stderr
        )
    }
}

/// Trains GCSL on the Fetch dataset at `path` for `task` (checked against the task's spaces
/// first) and evaluates it in SSD's evaluation loop with `eval`'s episodes and seed.
pub fn run_gcsl(
    path: &std::path::Path,
    task: ssd_env::FetchTask,
    (config, eval): (&GcslConfig, ssd_plan::FetchEvalConfig),
    mut on_update: impl FnMut(usize, f32),
) -> Result<GcslRun, BaselineError> {
    let data = FetchDataset::read(path).map_err(|e| BaselineError::Settings(e.to_string()))?;
    if data.obs_dim != task.obs_dim() {
        return Err(BaselineError::Settings(format!(
            "{} holds observations of {} dims; {task} has {}",
            path.display(),
            data.obs_dim,
            task.obs_dim()
        )));
    }
    let device = ssd_model::BackendKind::Flex.device()?;
    let started = std::time::Instant::now();
    let mut final_loss = f32::NAN;
    let policy = train_gcsl(&data, config, &device, |u, loss| {
        final_loss = loss;
        on_update(u, loss)
    })?;
    let train_seconds = started.elapsed().as_secs_f64();
    let eval = ssd_plan::evaluate_fetch_with(&policy, policy.obs_dim, task, eval)?;
    let data = path.to_path_buf();
    Ok(GcslRun { method: "gcsl", config: config.clone(), data, final_loss, train_seconds, eval })
}
