//! `ssd-bench --suite model`: the diffusion model's train step and 50-step planning latency per
//! preset on the CPU backend (the paper's Maze2D shape: h = 64, obs 4, act 2, goal 2).

use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use burn::module::Module;
use burn::optim::AdamConfig;
use burn::tensor::{Distribution, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use ssd_model::{
    BackendKind, Conditions, Diffusion, DiffusionConfig, KernelForm, TrajectoryShape, UnetPreset,
};

/// What to measure (also the model half of the compare suite's arguments).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModelBenchArgs {
    /// Presets to measure.
    pub presets: Vec<UnetPreset>,
    /// Repetitions (median reported) of each measurement.
    pub repeats: usize,
    /// Train steps per repetition.
    pub train_steps: usize,
    /// Training batch size (the authors' Maze2D batch: 128).
    pub train_batch: usize,
    /// Plan batch sizes.
    pub plan_batches: Vec<usize>,
    /// Diffusion steps per plan (paper: 50).
    pub n_timesteps: usize,
    /// Data-parallel slices of each training batch (`train.data_parallel`) and plan batch
    /// (`eval.data_parallel`); 1: none.
    #[serde(default = "one")]
    pub data_parallel: usize,
    /// burn's backend for every case (flex: the CPU; wgpu or cuda: a GPU, where each timing
    /// waits for the queued work).
    #[serde(default)]
    pub backend: BackendKind,
    /// The networks' Mish (`model.mish`): burn's or the fused form.
    #[serde(default)]
    pub mish: KernelForm,
    /// The temporal convolutions' im2col (`model.im2col`): burn's or the fused form.
    #[serde(default)]
    pub im2col: KernelForm,
    /// The transformer layers' self-attention (`model.attention`): burn's or the fused form.
    #[serde(default)]
    pub attention: KernelForm,
    /// The transformer layers' exact GELU (`model.gelu`): burn's or the fused form.
    #[serde(default)]
    pub gelu: KernelForm,
    /// The critic heads' Mish in the SSD iteration (`critic.mish`): burn's or the fused form.
    #[serde(default)]
    pub critic_mish: KernelForm,
}

/// The forms of the networks' fusable ops in a benchmark case (`model.mish`, `model.im2col`,
/// `model.attention`, `model.gelu`, `critic.mish`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct Kernels {
    pub mish: KernelForm,
    pub im2col: KernelForm,
    pub attention: KernelForm,
    pub gelu: KernelForm,
    pub critic_mish: KernelForm,
}

impl ModelBenchArgs {
    /// The preset's network with this benchmark's kernel forms.
    pub fn unet(&self, preset: UnetPreset) -> ssd_model::UnetConfig {
        ssd_model::UnetConfig {
            mish: self.mish,
            im2col: self.im2col,
            attention: self.attention,
            gelu: self.gelu,
            ..preset.config()
        }
    }

    /// The forms of the fusable ops.
    pub(crate) fn kernels(&self) -> Kernels {
        Kernels {
            mish: self.mish,
            im2col: self.im2col,
            attention: self.attention,
            gelu: self.gelu,
            critic_mish: self.critic_mish,
        }
    }

    /// What the SSD-iteration cases run with: slices, backend, kernel forms.
    pub(crate) fn setup(&self) -> Setup {
        (self.data_parallel, self.backend, self.kernels())
    }
}

/// Data-parallel slices, the backend and the kernel forms of an SSD-iteration case.
pub(crate) type Setup = (usize, BackendKind, Kernels);

fn one() -> usize {
    1
}

/// `", N data-parallel slices"` where there is more than one, for a row's name.
pub(crate) fn slices(n: usize) -> String {
    if n > 1 { format!(", {n} data-parallel slices") } else { String::new() }
}

/// [`slices`], then `", fused Mish"`, `", fused im2col"`, `", fused attention"`,
/// `", fused GELU"` and `", fused critic Mish"` where the networks use them, for a row's name.
pub(crate) fn variant(n: usize, kernels: Kernels) -> String {
    let fused = |form, what| if form == KernelForm::Fused { what } else { "" };
    let (mish, im2col) =
        (fused(kernels.mish, ", fused Mish"), fused(kernels.im2col, ", fused im2col"));
    let attention = fused(kernels.attention, ", fused attention");
    let gelu = fused(kernels.gelu, ", fused GELU");
    let critic = fused(kernels.critic_mish, ", fused critic Mish");
    format!("{}{mish}{im2col}{attention}{gelu}{critic}", slices(n))
}

#[derive(Debug, Serialize)]
struct Row {
    preset: &'static str,
    parameters: usize,
    what: String,
    backend: &'static str,
    /// Milliseconds per item (train step or plan call), median of the repetitions.
    ms_median: f64,
    ms_min: f64,
    ms_max: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    what: &'static str,
    command: String,
    shape: TrajectoryShape,
    rows: Vec<Row>,
}

pub(crate) fn median_ms(mut ms: Vec<f64>) -> (f64, f64, f64) {
    ms.sort_by(f64::total_cmp);
    (ms[ms.len() / 2], ms[0], ms[ms.len() - 1])
}

/// A measurement whose warm-up alone takes longer than this is reported from that one run.
const LONG_MS: f64 = 10_000.0;

/// Items per repetition: `wanted`, or 1 where the first item (started at `first`) took over a
/// second (a large preset on a slow machine).
pub(crate) fn items_per_run(wanted: usize, first: Instant) -> usize {
    if first.elapsed().as_secs_f64() > 1.0 { 1 } else { wanted.max(1) }
}

/// Runs `f` once to warm up, then `repeats` times; returns the milliseconds of the measured runs
/// (only the warm-up's when it was longer than [`LONG_MS`]: a slow preset on a slow machine).
pub(crate) fn measure(
    repeats: usize,
    mut f: impl FnMut() -> anyhow::Result<f64>,
) -> anyhow::Result<Vec<f64>> {
    let warm_up = f()?;
    if warm_up > LONG_MS {
        return Ok(vec![warm_up]);
    }
    (0..repeats.max(1)).map(|_| f()).collect()
}

/// Measures and writes `model.json` and `model.md` under `out`; returns the Markdown table.
///
/// (Longer than a screen on purpose: the measurements and the table rows they make are kept
/// next to each other, so that a row's numbers can be traced to the code that timed them.)
pub fn run(args: &ModelBenchArgs, command: String, out: &Path) -> anyhow::Result<String> {
    let shape = TrajectoryShape { obs_dim: 4, action_dim: 2, goal_dim: 2, horizon: 64 };
    let backend = args.backend;
    let device = backend.device()?;
    let diffusion = Diffusion::new(
        DiffusionConfig { n_timesteps: args.n_timesteps, ..Default::default() },
        shape,
    )?;
    let mut rows = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    for &preset in &args.presets {
        let b = args.train_batch;
        let (model, parameters, ms) = train_steps(
            &args.unet(preset),
            &shape,
            &diffusion,
            b,
            (args.train_steps, args.repeats, args.data_parallel),
            &mut rng,
            &device,
        )?;
        let (ms_median, ms_min, ms_max) = median_ms(ms);
        tracing::info!("{} train step batch {b}: {ms_median:.1} ms", preset.name());
        rows.push(Row {
            preset: preset.name(),
            parameters,
            what: format!(
                "train step (loss + backward + Adam), batch {b}{}",
                variant(args.data_parallel, args.kernels())
            ),
            backend: backend.name(),
            ms_median,
            ms_min,
            ms_max,
        });

        let planner = model.valid();
        for &pb in &args.plan_batches {
            let repeats = (args.repeats, args.data_parallel);
            let ms = plan_ms(&planner, &diffusion, pb, repeats, &mut rng, &device)?;
            let (ms_median, ms_min, ms_max) = median_ms(ms);
            tracing::info!("{} plan batch {pb}: {ms_median:.1} ms", preset.name());
            rows.push(Row {
                preset: preset.name(),
                parameters,
                what: format!(
                    "plan: {}-step sampling, batch {pb}{}",
                    args.n_timesteps,
                    variant(args.data_parallel.min(pb), args.kernels())
                ),
                backend: backend.name(),
                ms_median,
                ms_min,
                ms_max,
            });
        }
    }

    rows.extend(ssd_iteration_rows(args)?);

    let report = Report {
        what: "Condition-Prompted-Unet train step and planning latency (h = 64, Maze2D shape)",
        command,
        shape,
        rows,
    };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    std::fs::write(out.join("model.json"), serde_json::to_string_pretty(&report)?)?;
    let mut md = format!(
        "| model preset | parameters | measurement (median of {}) | backend | ms | min | max |\n|---|---:|---|---|---:|---:|---:|\n",
        args.repeats
    );
    for r in &report.rows {
        md.push_str(&format!(
            "| {} | {:.2}M | {} | {} | {:.1} | {:.1} | {:.1} |\n",
            r.preset,
            r.parameters as f64 / 1e6,
            r.what,
            r.backend,
            r.ms_median,
            r.ms_min,
            r.ms_max
        ));
    }
    std::fs::write(out.join("model.md"), &md)?;
    Ok(md)
}

/// Times diffusion train steps (loss + backward + Adam) of a fresh `unet` on a fixed random batch
/// of `batch` trajectories; returns the trained network, its parameter count and the
/// milliseconds per step of each repetition (see [`measure`]).
pub(crate) fn train_steps(
    unet: &ssd_model::UnetConfig,
    shape: &TrajectoryShape,
    diffusion: &Diffusion,
    batch: usize,
    (steps, repeats, data_parallel): (usize, usize, usize),
    rng: &mut ChaCha8Rng,
    device: &burn::tensor::Device,
) -> anyhow::Result<(ssd_model::ConditionPromptedUnet, usize, Vec<f64>)> {
    let train_device = device.clone().autodiff();
    let model = unet.init(shape, &train_device)?;
    let parameters = model.num_params();
    let b = batch;
    let x0 = Tensor::<3>::random(
        [b, shape.tokens(), shape.token_dim()],
        Distribution::Uniform(-1.0, 1.0),
        &train_device,
    );
    let conditions = Conditions {
        state: x0.clone().narrow(1, 0, 1).narrow(2, 0, shape.obs_dim).squeeze_dim::<2>(1),
        goal: Tensor::random([b, shape.goal_dim], Distribution::Uniform(-1.0, 1.0), &train_device),
        value: Tensor::random([b, 1], Distribution::Uniform(0.0, 1.0), &train_device),
    };
    let mut optim = AdamConfig::new().init();
    let mut step =
        |model: ssd_model::ConditionPromptedUnet, rng: &mut ChaCha8Rng| -> anyhow::Result<_> {
            let (_, grads) =
                diffusion.loss_and_grads(&model, x0.clone(), &conditions, rng, data_parallel)?;
            Ok(optim.step(2e-4, model, grads))
        };
    let t = Instant::now();
    let model = step(model, rng)?;
    let steps = items_per_run(steps, t);
    let mut slot = Some(model);
    let ms = measure(repeats, || {
        let mut model = slot.take().expect("the model is put back after each run");
        let t = Instant::now();
        for _ in 0..steps {
            model = step(model, rng)?;
        }
        // flex computes eagerly: the steps are done when `step` returns; a GPU queues them.
        train_device.sync()?;
        slot = Some(model);
        Ok(1e3 * t.elapsed().as_secs_f64() / steps as f64)
    })?;
    let model = slot.take().expect("the model is put back after each run");
    Ok((model, parameters, ms))
}

/// Times one plan (the full sampling chain) of `planner` for `batch` random conditions at
/// target value 0.2; milliseconds of each repetition (see [`measure`]).
pub(crate) fn plan_ms(
    planner: &ssd_model::ConditionPromptedUnet,
    diffusion: &Diffusion,
    batch: usize,
    (repeats, slices): (usize, usize),
    rng: &mut ChaCha8Rng,
    device: &burn::tensor::Device,
) -> anyhow::Result<Vec<f64>> {
    let shape = diffusion.shape();
    let pb = batch;
    let conditions = Conditions {
        state: Tensor::random([pb, shape.obs_dim], Distribution::Uniform(-1.0, 1.0), device),
        goal: Tensor::random([pb, shape.goal_dim], Distribution::Uniform(-1.0, 1.0), device),
        value: Tensor::ones([pb, 1], device).mul_scalar(0.2),
    };
    measure(repeats, || {
        let t = Instant::now();
        let x = diffusion.sample_sliced(planner, &conditions, rng, slices)?;
        let _ = x.into_data(); // wait for the result
        Ok(1e3 * t.elapsed().as_secs_f64())
    })
}

/// Algorithm 1 for `configs/maze2d-umaze.toml` under `profile` (none: quick) on a `samples`-step
/// umaze stream generated here, with the EMA averaging from the first step (the steady state of
/// training): the config, the learner and its data.
pub(crate) fn bench_ssd(
    profile: Option<&str>,
    samples: usize,
    (data_parallel, backend, kernels): Setup,
) -> anyhow::Result<(
    ssd_train::config::ExperimentConfig,
    ssd_train::algorithm::Ssd,
    ssd_train::datasets::PreparedData,
)> {
    use ssd_env::{Maze2dCollectConfig, MazeLayout, collect_maze2d};
    use ssd_train::algorithm::Ssd;
    use ssd_train::config::ExperimentConfig;
    use ssd_train::datasets::{maze2d_dataset, prepare_data};
    use ssd_train::trainer::trajectory_shape;

    let path = Path::new("configs/maze2d-umaze.toml");
    let mut config = ExperimentConfig::load(path)?.resolve(profile, &[], path)?;
    config.ema.start_step = 0;
    config.train.data_parallel = data_parallel;
    config.eval.data_parallel = data_parallel;
    config.train.backend = backend;
    config.model.mish = Some(kernels.mish);
    config.model.im2col = Some(kernels.im2col);
    config.model.attention = Some(kernels.attention);
    config.model.gelu = Some(kernels.gelu);
    config.critic.mish = kernels.critic_mish;
    let collect =
        Maze2dCollectConfig { n_samples: samples, ..Maze2dCollectConfig::d4rl(MazeLayout::Umaze) };
    let data = maze2d_dataset(collect_maze2d(&collect, usize::MAX, |_| {})?);
    let prepared = prepare_data(&config, data, "memory".as_ref())?;
    let normalizers = prepared.normalizers();
    let shape = trajectory_shape(&config, &prepared);
    let device = backend.device()?;
    let ssd = Ssd::new(&config, shape, normalizers, &device)?;
    Ok((config, ssd, prepared))
}

/// Times iterations of Algorithm 1 for [`bench_ssd`]'s learner: one iteration, then
/// `repeats` repetitions of `steps` iterations (one each where the first took over a second;
/// see [`measure`]). Returns the config, the learner after them and the milliseconds per
/// iteration of each repetition.
pub(crate) fn time_ssd_iterations(
    profile: Option<&str>,
    samples: usize,
    (steps, repeats): (usize, usize),
    setup: Setup,
) -> anyhow::Result<(ssd_train::config::ExperimentConfig, ssd_train::algorithm::Ssd, Vec<f64>)> {
    let (config, mut ssd, prepared) = bench_ssd(profile, samples, setup)?;
    let backend = setup.1;
    let device = backend.device()?;
    let sampler = ssd_data::WindowSampler::new(&prepared.store, config.sampler.clone())?;
    let t = Instant::now();
    ssd.train_step(&sampler)?;
    let steps = items_per_run(steps, t);
    let ms = measure(repeats, || {
        let t = Instant::now();
        for _ in 0..steps {
            ssd.train_step(&sampler)?;
        }
        device.sync()?;
        Ok(1e3 * t.elapsed().as_secs_f64() / steps as f64)
    })?;
    Ok((config, ssd, ms))
}

/// Milliseconds per iteration of Algorithm 1 (critic step + diffusion step + EMA) with the
/// quick profile of `configs/maze2d-umaze.toml`, on a 200k-step umaze stream generated here, and
/// milliseconds per evaluation episode of the same network.
fn ssd_iteration_rows(args: &ModelBenchArgs) -> anyhow::Result<Vec<Row>> {
    use ssd_env::MazeLayout;

    let (config, ssd, ms) =
        time_ssd_iterations(None, 200_000, (args.train_steps, args.repeats), args.setup())?;
    let shape = *ssd.diffusion.shape();
    let parameters = ssd.model.num_params();
    let (ms_median, ms_min, ms_max) = median_ms(ms);
    tracing::info!("SSD iteration (quick profile): {ms_median:.1} ms");
    let iteration = Row {
        preset: config.model.preset.name(),
        parameters,
        what: format!(
            "SSD iteration (critic + diffusion + EMA), quick profile, batch {}{}",
            config.sampler.batch_size,
            variant(args.data_parallel, args.kernels())
        ),
        backend: args.backend.name(),
        ms_median,
        ms_min,
        ms_max,
    };

    // Evaluation: single-task episodes in one lockstep batch, planning with the EMA network
    // (after the iterations above, so the plans are untrained: every episode runs its 300
    // steps and replans every h / 2, the most planning an episode can need).
    let episodes = EVAL_EPISODES;
    let eval = ssd_train::eval::EvalConfig {
        episodes,
        target_v: config.eval.target_v,
        replan_every: config
            .eval
            .replan_every(ssd_train::config::EnvKind::Maze2d(MazeLayout::Umaze), shape.horizon),
        task: ssd_env::MazeTask::SingleGoal,
        seed: 0,
    };
    let follower = ssd_train::eval::Follower::Waypoint;
    let planner = ssd_plan::Planner::new(ssd.ema.model(), &ssd.diffusion, &ssd.normalizers)
        .with_slices(config.eval.data_parallel);
    let ms = measure(args.repeats, || {
        let report =
            ssd_train::eval::evaluate_maze2d(&planner, MazeLayout::Umaze, eval, &follower)?;
        Ok(1e3 * report.seconds / episodes as f64)
    })?;
    let (ms_median, ms_min, ms_max) = median_ms(ms);
    tracing::info!("evaluation: {ms_median:.1} ms per episode ({:.2} episodes/s)", 1e3 / ms_median);
    let evaluation = Row {
        preset: config.model.preset.name(),
        parameters,
        what: format!(
            "evaluation, ms per episode (umaze single-task, {episodes} episodes in lockstep, \
             replanning every {})",
            eval.replan_every
        ),
        backend: args.backend.name(),
        ms_median,
        ms_min,
        ms_max,
    };
    Ok(vec![iteration, evaluation])
}

/// Episodes of the evaluation measurement.
const EVAL_EPISODES: usize = 16;
