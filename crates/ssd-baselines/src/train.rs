//! A Fetch baseline trained on a dataset and evaluated in SSD's evaluation loop: GoFAR's loop of
//! sampled batches (each added to the running normalisers before it is used), one update of
//! the method per batch.

use burn::module::Module;
use burn::tensor::Device;
use rand::SeedableRng;
use serde::Serialize;
use ssd_data::FetchDataset;

use crate::checkpoint::{FetchCheckpoints, TrainState};
use crate::config::{FetchConfig, FetchMethod};
use crate::error::BaselineError;
use crate::her::HerSampler;
use crate::learner::{Batch, Learner, UpdateRule};
use crate::normalizer::RunningNormalizer;
use crate::policy::GoalPolicy;

/// Trains `config.method` on `data` on `device`; `on_update` sees each update's number and the
/// actor's loss.
pub fn train_fetch(
    data: &FetchDataset,
    config: &FetchConfig,
    device: &Device,
    on_update: impl FnMut(usize, f32),
) -> Result<GoalPolicy, BaselineError> {
    Ok(train_fetch_with(data, config, device, None, on_update)?.policy)
}

/// A Fetch baseline's training, done.
#[derive(Debug)]
pub struct FetchTraining {
    /// The trained policy.
    pub policy: GoalPolicy,
    /// Seconds of training over every resume.
    pub train_seconds: f64,
    /// The update it resumed after (0: a fresh start).
    pub resumed_from: usize,
    /// The actor's loss at the last update.
    pub final_loss: f32,
}

/// [`train_fetch`], writing a checkpoint into `checkpoints` (if given) every so many updates and
/// at the end, and resuming from the checkpoint found there (the same settings, but possibly
/// more updates; one that has all of them gives its policy back without training).
pub fn train_fetch_with(
    data: &FetchDataset,
    config: &FetchConfig,
    device: &Device,
    checkpoints: Option<&FetchCheckpoints>,
    mut on_update: impl FnMut(usize, f32),
) -> Result<FetchTraining, BaselineError> {
    let sampler = HerSampler::new(data, config.future_p, config.seed)?;
    let od = config.check(sampler.obs_dim())?;
    if checkpoints.is_some_and(|c| c.every == 0) {
        return Err(BaselineError::Settings(
            "checkpoints must come every 1 or more updates, got 0".into(),
        ));
    }
    let _lock = checkpoints.map(FetchCheckpoints::lock).transpose()?;
    let mut sampler = sampler.keep_obs_dims(od);
    let train_device = device.clone().autodiff();
    let mut learner = Learner::new(config, od, &train_device);
    let rule = update_rule(config.method);
    let (mut obs_norm, mut goal_norm) = (RunningNormalizer::new(od), RunningNormalizer::new(3));
    // Actionable Models' permutations: stream 12 of the seed.
    let mut chain_rng = rand_chacha::ChaCha8Rng::seed_from_u64(config.seed);
    chain_rng.set_stream(12);
    let (mut start, mut seconds_before, mut final_loss) = (0, 0.0, f32::NAN);
    if let Some(c) = checkpoints
        && let Some(state) = c.read_state(config)?
    {
        learner.load(&c.checkpoint())?;
        (obs_norm, goal_norm) = (state.obs_norm, state.goal_norm);
        *sampler.rng_mut() = state.sampler.restore()?;
        chain_rng = state.chain.restore()?;
        (start, seconds_before, final_loss) = (state.update, state.train_seconds, state.loss);
        tracing::info!("{}: resumed after update {start} from {}", config.method, c.dir.display());
    }
    let started = std::time::Instant::now();
    for update in start + 1..=config.updates {
        if config.method == FetchMethod::Gofar && (update - 1) % config.target_every == 0 {
            // GoFAR: a cycle's discriminator steps first, each on a batch of its own; the
            // step reads only its goals and achieved goals, normalised but not added to the
            // normalisers.
            for _ in 0..config.target_every {
                let mut t = sampler.sample(config.batch_size);
                goal_norm.normalize(&mut t.goals);
                goal_norm.normalize(&mut t.achieved);
                let batch = Batch::new(&t, od, config.gamma, (&train_device, device));
                crate::gofar::discriminator_step(&mut learner, &batch)?;
            }
        }
        let chain = (config.method == FetchMethod::Am).then_some(&mut chain_rng);
        let t = update_batch(&mut sampler, chain, (&mut obs_norm, &mut goal_norm), config);
        let batch = Batch::new(&t, od, config.gamma, (&train_device, device));
        let losses = learner.update(&batch, rule)?;
        if update % 1000 == 0
            && let Some(critic) = losses.critic
        {
            tracing::debug!(update, actor = losses.actor, critic, "{}", config.method);
        }
        on_update(update, losses.actor);
        final_loss = losses.actor;
        if let Some(c) = checkpoints
            && (update % c.every == 0 || update == config.updates)
        {
            let seconds = seconds_before + started.elapsed().as_secs_f64();
            let norms = (&obs_norm, &goal_norm);
            let rngs = (&*sampler.rng_mut(), &chain_rng);
            let state = TrainState::new(config, (update, seconds, final_loss), norms, rngs);
            c.write(&state, |dir| learner.save(dir))?;
        }
    }
    let policy = GoalPolicy {
        actor: learner.actor.valid(),
        obs: obs_norm,
        goal: goal_norm,
        obs_dim: od,
        fixed_goal: None,
    };
    let train_seconds = seconds_before + started.elapsed().as_secs_f64();
    Ok(FetchTraining { policy, train_seconds, resumed_from: start, final_loss })
}

/// The batch of an update: sampled (Actionable Models: its goals chained by `chain`), added to
/// the normalisers, then normalised (GoFAR adds each batch to them before using it).
fn update_batch(
    sampler: &mut HerSampler,
    chain: Option<&mut rand_chacha::ChaCha8Rng>,
    (obs_norm, goal_norm): (&mut RunningNormalizer, &mut RunningNormalizer),
    config: &FetchConfig,
) -> crate::her::Transitions {
    let mut t = sampler.sample(config.batch_size);
    if let Some(rng) = chain {
        t.chain_goals(rng);
    }
    obs_norm.update(&t.obs);
    goal_norm.update(&t.goals);
    obs_norm.normalize(&mut t.obs);
    obs_norm.normalize(&mut t.next_obs);
    obs_norm.normalize(&mut t.first_obs);
    goal_norm.normalize(&mut t.goals);
    goal_norm.normalize(&mut t.achieved);
    if let Some(g) = t.unchained_goals.as_mut() {
        goal_norm.normalize(g);
    }
    t
}

/// The method's update, one file each.
fn update_rule(method: FetchMethod) -> UpdateRule {
    match method {
        FetchMethod::Gcsl => crate::gcsl::update,
        FetchMethod::Wgcsl => crate::wgcsl::update,
        FetchMethod::Gofar => crate::gofar::update,
        FetchMethod::Am => crate::am::update,
        FetchMethod::Ddpg => crate::ddpg::update,
    }
}

/// A Fetch baseline's run on a dataset file, trained and evaluated.
#[derive(Debug, Clone, Serialize)]
pub struct FetchRun {
    /// The method.
    pub method: FetchMethod,
    /// Its settings.
    pub config: FetchConfig,
    /// The dataset file.
    pub data: std::path::PathBuf,
    /// The actor's loss at the last update.
    pub final_loss: f32,
    /// Seconds of training.
    pub train_seconds: f64,
    /// The evaluation by SSD's Fetch protocol.
    pub eval: ssd_plan::FetchEvalReport,
    /// The diagnostic of its first actions along the scripted expert's episodes (the
    /// evaluation's starts and goals, at most [`AGREEMENT_EPISODES`]).
    pub agreement: ssd_plan::AgreementReport,
}

/// Episodes of the expert-agreement diagnostic of a run.
pub const AGREEMENT_EPISODES: usize = 20;

impl FetchRun {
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

/// Trains `config.method` on the Fetch dataset at `path` for `task` (checked against the task's
/// spaces and the settings against their ranges first) and evaluates it in SSD's evaluation
/// loop with `eval`'s episodes and seed; with `checkpoints`, resumably ([`train_fetch_with`]).
pub fn run_fetch(
    path: &std::path::Path,
    task: ssd_env::FetchTask,
    (config, eval): (&FetchConfig, ssd_plan::FetchEvalConfig),
    checkpoints: Option<&FetchCheckpoints>,
    on_update: impl FnMut(usize, f32),
) -> Result<FetchRun, BaselineError> {
    let data = FetchDataset::read(path).map_err(|e| BaselineError::Settings(e.to_string()))?;
    if data.obs_dim != task.obs_dim() {
        return Err(BaselineError::Settings(format!(
            "{} holds observations of {} dims; {task} has {}",
            path.display(),
            data.obs_dim,
            task.obs_dim()
        )));
    }
    config.check(data.obs_dim)?;
    let device = ssd_model::BackendKind::Flex.device()?;
    let trained = train_fetch_with(&data, config, &device, checkpoints, on_update)?;
    let FetchTraining { policy, train_seconds, final_loss, .. } = trained;
    let shadow =
        ssd_plan::FetchEvalConfig { episodes: eval.episodes.min(AGREEMENT_EPISODES), ..eval };
    let agreement = ssd_plan::expert_agreement(&policy, None, policy.obs_dim, task, (shadow, 1))?;
    let eval = ssd_plan::evaluate_fetch_with(&policy, policy.obs_dim, task, eval)?;
    Ok(FetchRun {
        agreement,
        method: config.method,
        config: config.clone(),
        data: path.to_path_buf(),
        final_loss,
        train_seconds,
        eval,
    })
}
