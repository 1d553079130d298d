//! `ssd-bench`: throughput of the environments (Maze2D, each Fetch task) and of dataset
//! generation, each beside the raw MuJoCo step rate measured in the same run.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;
use ssd_env::{
    FetchEnv, FetchTask, GoalEnv, Maze2dCollectConfig, Maze2dEnv, MazeLayout, MazeTask,
    collect_maze2d,
};
use ssd_train::datasets::{maze2d_attributes, maze2d_dataset, replay_maze2d};

use crate::memory_mark::{mib, rss};

/// Flags of `ssd-bench`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Samples per dataset-generation measurement.
    #[arg(long, default_value_t = 1_000_000)]
    pub samples: usize,
    /// Repetitions of each measurement (the median is reported).
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    /// Environment steps per repetition of each Fetch measurement.
    #[arg(long, default_value_t = 20_000)]
    pub fetch_steps: usize,
    /// Train steps per repetition of the burn backend measurement.
    #[arg(long, default_value_t = 20)]
    pub train_steps: usize,
    /// Folder for the JSON and Markdown results.
    #[arg(long, default_value = "results/bench")]
    pub out: PathBuf,
    /// Which measurements: `env` (MuJoCo: Maze2D and Fetch, dataset generation, sampling, burn
    /// backends), `fetch` (only the Fetch environments), `model` (the diffusion model's train
    /// step and planning latency, burn only), `compare` (burn against PyTorch, and batched
    /// against sequential evaluation), or `all` (env and compare).
    #[arg(long, value_enum, default_value_t = Suite::All)]
    pub suite: Suite,
    /// Model presets for the model suite (comma-separated: tiny, small, paper).
    #[arg(long, value_delimiter = ',', default_value = "small,paper")]
    pub presets: Vec<String>,
    /// Training batch size of the model suite (the authors' Maze2D batch: 128).
    #[arg(long, default_value_t = 128)]
    pub train_batch: usize,
    /// Plan batch sizes of the model suite.
    #[arg(long, value_delimiter = ',', default_value = "1,64")]
    pub plan_batches: Vec<usize>,
    /// Diffusion steps per plan (paper: 50).
    #[arg(long, default_value_t = 50)]
    pub n_timesteps: usize,
    /// Data-parallel slices of each batch in the train-step, SSD-iteration and plan cases
    /// (`train.data_parallel`, `eval.data_parallel`; 2, the quick profiles' setting, splits each
    /// batch over two cores; 1 is one pass over the whole batch, the paper profiles' setting).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u64).range(1..))]
    pub data_parallel: u64,
    /// Profiles of `configs/maze2d-umaze.toml` whose Algorithm 1 iteration the compare suite
    /// times (comma-separated: quick, paper, smoke).
    #[arg(long, value_delimiter = ',', default_value = "quick,paper")]
    pub ssd_profiles: Vec<String>,
    /// Episodes of the compare suite's batched-against-sequential evaluation (0: skip it).
    #[arg(long, default_value_t = 16)]
    pub eval_episodes: usize,
    /// Steps of the window sampler's dataset (maze2d-large, the SSD authors' cut).
    #[arg(long, default_value_t = 4_000_000)]
    pub sampling_samples: usize,
    /// Python with torch for the PyTorch reference (`cargo xtask bench` passes the one it
    /// installed in .tools/bench-venv; else `$SSD_BENCH_PYTHON`); required by the compare suite
    /// unless --no-torch.
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Time burn only, without the PyTorch reference.
    #[arg(long)]
    pub no_torch: bool,
    /// The PyTorch reference script.
    #[arg(long, default_value = "benches/torch_ssd.py")]
    pub torch_script: PathBuf,
    /// How the PyTorch reference runs the temporal convolutions: `im2col` (a Linear over the k
    /// neighbouring tokens, as ours; the faster of the two in PyTorch on 2 cores) or `conv1d`
    /// (nn.Conv1d).
    #[arg(long, default_value = "im2col", value_parser = ["im2col", "conv1d"])]
    pub torch_conv: String,
    /// burn's backend in the model and compare suites: `flex` (the CPU), `wgpu` or `cuda` (a
    /// GPU; the program must be built with the feature of that name).
    #[arg(long, default_value = "flex")]
    pub backend: ssd_model::BackendKind,
    /// The diffusion networks' Mish in the model and compare suites: `burn` (burn's composition,
    /// what every score so far was trained with) or `fused` (one pass on flex; `model.mish`).
    #[arg(long, default_value = "burn")]
    pub mish: ssd_model::KernelForm,
    /// The diffusion networks' im2col in the model and compare suites: `burn` (burn's
    /// composition, what every score so far was trained with) or `fused` (one pass forward and
    /// backward on flex; `model.im2col`).
    #[arg(long, default_value = "burn")]
    pub im2col: ssd_model::KernelForm,
    /// The diffusion networks' self-attention in the model and compare suites: `burn` (burn's
    /// attention op, what every score so far was trained with) or `fused` (one pass per row
    /// forward and backward on flex; `model.attention`).
    #[arg(long, default_value = "burn")]
    pub attention: ssd_model::KernelForm,
    /// The diffusion networks' exact GELU in the model and compare suites: `burn` (burn's, what
    /// every score so far was trained with) or `fused` (one pass forward and backward on flex;
    /// `model.gelu`).
    #[arg(long, default_value = "burn")]
    pub gelu: ssd_model::KernelForm,
    /// The critic heads' Mish in the SSD-iteration cases: `burn` (what every score so far was
    /// trained with) or `fused` (`critic.mish`).
    #[arg(long, default_value = "burn")]
    pub critic_mish: ssd_model::KernelForm,
    /// Where the PyTorch reference runs: `cpu`, or `cuda` (its first GPU).
    #[arg(long, default_value = "cpu", value_parser = ["cpu", "cuda"])]
    pub torch_device: String,
    /// Every measurement for a moment (the tiny network, 5 diffusion steps, small datasets,
    /// one repetition), into results/bench/smoke unless --out is given: CI runs it so that the
    /// benchmarks cannot rot. Its numbers mean nothing.
    #[arg(long)]
    pub smoke: bool,
}

impl Args {
    /// The model measurements' arguments (`--presets` parsed).
    fn model_args(&self) -> anyhow::Result<crate::model::ModelBenchArgs> {
        Ok(crate::model::ModelBenchArgs {
            presets: self.presets.iter().map(|p| p.parse()).collect::<Result<Vec<_>, _>>()?,
            repeats: self.repeats,
            train_steps: self.train_steps,
            train_batch: self.train_batch,
            plan_batches: self.plan_batches.clone(),
            n_timesteps: self.n_timesteps,
            data_parallel: self.data_parallel as usize,
            backend: self.backend,
            mish: self.mish,
            im2col: self.im2col,
            attention: self.attention,
            gelu: self.gelu,
            critic_mish: self.critic_mish,
        })
    }

    /// The smoke sizes where `--smoke` is set.
    fn resolved(mut self) -> Self {
        if self.smoke {
            self.samples = 2_000;
            self.repeats = 1;
            self.fetch_steps = 100;
            self.train_steps = 1;
            self.presets = vec!["tiny".into()];
            self.train_batch = 8;
            self.plan_batches = vec![1, 4];
            self.n_timesteps = 5;
            self.ssd_profiles = vec!["smoke".into()];
            self.eval_episodes = 2;
            self.sampling_samples = 50_000;
            if self.out == Path::new("results/bench") {
                self.out = PathBuf::from("results/bench/smoke");
            }
        }
        self
    }
}

/// Groups of measurements.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Suite {
    /// Environment, dataset generation, data sampling and burn backend throughput.
    Env,
    /// Diffusion model train step and planning latency per preset.
    Model,
    /// Only the Fetch environments beside their physics bound (results/bench/fetch-env.*).
    Fetch,
    /// burn against the PyTorch reference (train step, Algorithm 1 iteration, plan latency,
    /// peak memory) and batched against sequential evaluation (results/bench/compare.*).
    Compare,
    /// Peak memory of a tiny training run after 2,000 and 20,000 iterations
    /// (results/bench/memory.*).
    Memory,
    /// Env, compare and memory.
    All,
}

#[derive(Debug, Serialize)]
struct Measurement {
    name: String,
    unit: &'static str,
    /// Median over repetitions.
    median: f64,
    min: f64,
    max: f64,
    /// median / the raw MuJoCo step rate of the same run.
    ratio_to_raw_mj_step: f64,
    /// Peak resident memory of the process during the repetitions, MiB.
    peak_rss_mb: Option<f64>,
}

#[derive(Debug, Serialize)]
struct Report {
    what: &'static str,
    command: String,
    threads: usize,
    samples: usize,
    repeats: usize,
    measurements: Vec<Measurement>,
    burn_cpu_backends: Vec<BackendMeasurement>,
    /// Train steps/s of flex divided by those of ndarray, same run.
    flex_over_ndarray: f64,
    sampling: Vec<SamplingMeasurement>,
    fetch: Vec<FetchEnvMeasurement>,
}

/// A Fetch task's environment step rate beside its physics bound, same run.
#[derive(Debug, Serialize)]
struct FetchEnvMeasurement {
    task: &'static str,
    steps: usize,
    /// `GoalEnv::step` with uniform random actions, a reset every 50 steps: median, min, max.
    env_steps_per_s: [f64; 3],
    /// The same steps' physics alone (`FetchEnv::physics_step`: the mocap target and 20 bare
    /// `mj_step`s): median, min, max.
    raw_steps_per_s: [f64; 3],
    /// Median env rate / median raw rate.
    ratio: f64,
    /// Peak resident memory during the env repetitions, MiB.
    peak_rss_mb: Option<f64>,
}

#[derive(Debug, Serialize)]
struct SamplingMeasurement {
    what: String,
    threads: usize,
    batches_per_s: f64,
    us_per_batch: f64,
    /// Time of one batch as a share of the flex MLP train step of the same run.
    share_of_mlp_step: f64,
    /// Peak resident memory during the batches (the dataset held), MiB.
    peak_rss_mb: Option<f64>,
}

#[derive(Debug, Serialize)]
struct BackendMeasurement {
    backend: &'static str,
    what: &'static str,
    unit: &'static str,
    median: f64,
    min: f64,
    max: f64,
    ms_per_step: f64,
    /// Peak resident memory during the repetitions, MiB.
    peak_rss_mb: Option<f64>,
}

/// Sorted rates of the repetitions and the peak resident memory while they ran (MiB).
struct Rates {
    sorted: Vec<f64>,
    peak_rss_mb: Option<f64>,
}

/// Runs `f` `repeats` times; each run returns (items, seconds); gives sorted rates.
fn rates(
    repeats: usize,
    mut f: impl FnMut() -> anyhow::Result<(usize, f64)>,
) -> anyhow::Result<Rates> {
    let (mut sorted, peak) = rss::during(|| {
        let mut out = Vec::with_capacity(repeats);
        for _ in 0..repeats.max(1) {
            let (items, secs) = f()?;
            out.push(items as f64 / secs);
        }
        Ok(out)
    })?;
    sorted.sort_by(f64::total_cmp);
    Ok(Rates { sorted, peak_rss_mb: rss::mb(peak) })
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    if let Some(task) = std::env::var_os(crate::compare::CHILD_VAR) {
        // One case of the compare suite, for a parent `ssd-bench`.
        crate::compare::run_child(Path::new(&task))?;
        return Ok(ExitCode::SUCCESS);
    }
    let args = args.resolved();
    let from_env = std::env::var_os("SSD_BENCH_PYTHON").map(PathBuf::from);
    let python = match (args.python.clone().or(from_env), args.no_torch) {
        (_, true) => None,
        (Some(p), false) => Some(p),
        (None, false) if matches!(args.suite, Suite::Compare | Suite::All) => anyhow::bail!(
            "the compare suite needs a Python with torch: run it as `cargo xtask bench` (which \
             installs one in .tools/bench-venv), pass --python PATH, or --no-torch for burn only"
        ),
        (None, false) => None,
    };
    if matches!(args.suite, Suite::Env | Suite::All) {
        run_env(&args)?;
    }
    if args.suite == Suite::Fetch {
        fetch_suite(&args)?;
    }
    if matches!(args.suite, Suite::Compare | Suite::All) {
        let compare = crate::compare::CompareArgs {
            model: args.model_args()?,
            ssd_profiles: args.ssd_profiles.clone(),
            ssd_samples: if args.smoke { 20_000 } else { 200_000 },
            eval_episodes: args.eval_episodes,
            python,
            script: args.torch_script.clone(),
            torch_conv: args.torch_conv.clone(),
            torch_device: args.torch_device.clone(),
        };
        let command = compare_command(&args);
        let md = crate::compare::run(&compare, command, &args.out)?;
        print!("\n{md}");
        tracing::info!("wrote {}", args.out.join("compare.json").display());
    }
    if matches!(args.suite, Suite::Memory | Suite::All) {
        let steps = if args.smoke { (20, 200) } else { (2_000, 20_000) };
        let command = if args.smoke {
            "cargo xtask bench --smoke".to_string()
        } else {
            "cargo xtask bench -- --suite memory".to_string()
        };
        let md = crate::memory::run(steps, command, &args.out)?;
        print!("\n{md}");
    }
    if args.suite == Suite::Model {
        let model_args = args.model_args()?;
        let command = format!(
            "cargo xtask bench -- --suite model --presets {} --repeats {} --train-steps {} --train-batch {} --plan-batches {} --data-parallel {} --backend {} --mish {} --im2col {} --attention {} --gelu {} --critic-mish {}",
            args.presets.join(","),
            args.repeats,
            args.train_steps,
            args.train_batch,
            args.plan_batches.iter().map(|b| b.to_string()).collect::<Vec<_>>().join(","),
            args.data_parallel,
            args.backend,
            args.mish,
            args.im2col,
            args.attention,
            args.gelu,
            args.critic_mish
        );
        let md = crate::model::run(&model_args, command, &args.out)?;
        print!("\n{md}");
        tracing::info!("wrote {}", args.out.join("model.json").display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The Fetch suite alone: its rows as JSON and Markdown.
fn fetch_suite(args: &Args) -> anyhow::Result<()> {
    let fetch = fetch_rows(args)?;
    let command = format!(
        "cargo xtask bench -- --suite fetch --fetch-steps {} --repeats {}",
        args.fetch_steps, args.repeats
    );
    let json = serde_json::json!({ "what": "Fetch environment throughput", "command": command, "threads": 1, "fetch": fetch });
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    std::fs::write(args.out.join("fetch-env.json"), serde_json::to_string_pretty(&json)?)?;
    let md = fetch_md(&fetch, args.fetch_steps, args.repeats);
    std::fs::write(args.out.join("fetch-env.md"), &md)?;
    print!("{md}");
    tracing::info!("wrote {}", args.out.join("fetch-env.json").display());
    Ok(())
}

/// The command that reruns the compare suite with `args`.
fn compare_command(args: &Args) -> String {
    if args.smoke {
        "cargo xtask bench --smoke".to_string()
    } else {
        format!(
            "cargo xtask bench -- --suite compare --presets {} --repeats {} --train-steps {} \
             --train-batch {} --plan-batches {} --ssd-profiles {} --eval-episodes {} \
             --data-parallel {} --backend {} --torch-device {} --mish {} --im2col {} --attention {} \
             --gelu {} --critic-mish {}",
            args.presets.join(","),
            args.repeats,
            args.train_steps,
            args.train_batch,
            args.plan_batches.iter().map(|b| b.to_string()).collect::<Vec<_>>().join(","),
            args.ssd_profiles.join(","),
            args.eval_episodes,
            args.data_parallel,
            args.backend,
            args.torch_device,
            args.mish,
            args.im2col,
            args.attention,
            args.gelu,
            args.critic_mish
        )
    }
}

fn run_env(args: &Args) -> anyhow::Result<()> {
    let (mut rows, raw_median) = maze_env_rows(args)?;
    rows.extend(gen_data_rows(args)?);
    let fetch = fetch_rows(args)?;
    let backends = backend_rows(args)?;
    let sampling = sampling_rows(args, backends[0].ms_per_step)?;

    let measurements: Vec<Measurement> = rows
        .into_iter()
        .map(|(name, Rates { sorted: r, peak_rss_mb })| {
            let median = r[r.len() / 2];
            Measurement {
                name,
                unit: "steps/s",
                median,
                min: r[0],
                max: r[r.len() - 1],
                ratio_to_raw_mj_step: median / raw_median,
                peak_rss_mb,
            }
        })
        .collect();
    let flex_over_ndarray = backends[0].median / backends[1].median;
    let report = Report {
        what: "Maze2D and Fetch environment and dataset-generation throughput",
        command: format!(
            "cargo xtask bench -- --samples {} --fetch-steps {} --repeats {}",
            args.samples, args.fetch_steps, args.repeats
        ),
        threads: 1,
        samples: args.samples,
        repeats: args.repeats,
        measurements,
        burn_cpu_backends: backends,
        flex_over_ndarray,
        sampling,
        fetch,
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let json = args.out.join("maze2d-env.json");
    std::fs::write(&json, serde_json::to_string_pretty(&report)?)?;
    let md = env_markdown(&report, args.fetch_steps);
    std::fs::write(args.out.join("maze2d-env.md"), &md)?;
    print!("{md}");
    tracing::info!("wrote {} and maze2d-env.md", json.display());
    Ok(())
}

/// The bare `mj_step` bound and each maze's `GoalEnv::step` rates; the bound's median.
fn maze_env_rows(args: &Args) -> anyhow::Result<(Vec<(String, Rates)>, f64)> {
    let steps = args.samples;
    let mut rows: Vec<(String, Rates)> = Vec::new();

    // The bound: bare mj_step on the U-maze model under the same bang-bang controls as the env
    // measurement below (set through `step_xy` every 50th step, bare `mj_step` otherwise). The
    // first repetition is discarded as warm-up.
    let raw_run = || -> anyhow::Result<(usize, f64)> {
        let mut env = Maze2dEnv::new(MazeLayout::Umaze, MazeTask::SingleGoal)?;
        env.reset(0);
        let t = Instant::now();
        for k in 0..steps {
            if k.is_multiple_of(50) {
                env.step_xy(bang_bang(k));
            } else {
                env.physics_step();
            }
        }
        Ok((steps, t.elapsed().as_secs_f64()))
    };
    raw_run()?;
    let raw = rates(args.repeats, raw_run)?;
    let raw_median = raw.sorted[raw.sorted.len() / 2];
    rows.push(("raw mj_step (umaze model)".into(), raw));

    for layout in MazeLayout::ALL {
        let env_rates = rates(args.repeats, || {
            let mut env = Maze2dEnv::new(layout, MazeTask::SingleGoal)?;
            env.reset(0);
            let t = Instant::now();
            for k in 0..steps {
                env.step(&bang_bang(k))?;
            }
            Ok((steps, t.elapsed().as_secs_f64()))
        })?;
        rows.push((format!("{layout} env step (GoalEnv::step)"), env_rates));
    }

    Ok((rows, raw_median))
}

/// Each maze's dataset generation: collection, the HDF5 write and the replay check.
fn gen_data_rows(args: &Args) -> anyhow::Result<Vec<(String, Rates)>> {
    let steps = args.samples;
    let mut rows = Vec::new();
    let dir = scratch_dir(&args.out)?;
    for layout in MazeLayout::ALL {
        let config = Maze2dCollectConfig { n_samples: steps, ..Maze2dCollectConfig::d4rl(layout) };
        let mut stream = None;
        let collect = rates(args.repeats, || {
            let t = Instant::now();
            let s = collect_maze2d(&config, usize::MAX, |_| {})?;
            let secs = t.elapsed().as_secs_f64();
            let n = s.len();
            stream = Some(s); // every repetition produces the same stream; keep the last
            Ok((n, secs))
        })?;
        rows.push((format!("{layout} gen-data: collect"), collect));
        let data = maze2d_dataset(stream.expect("at least one repetition"));
        let file = dir.join(format!("{layout}.hdf5"));
        let write = rates(args.repeats, || {
            let t = Instant::now();
            data.write(&file, &maze2d_attributes(&config))?;
            Ok((data.len(), t.elapsed().as_secs_f64()))
        })?;
        rows.push((format!("{layout} gen-data: write HDF5 (gzip)"), write));
        let replay = rates(args.repeats, || {
            let t = Instant::now();
            replay_maze2d(&data, layout, &file, 1)?;
            Ok((data.len(), t.elapsed().as_secs_f64()))
        })?;
        rows.push((format!("{layout} data verify: replay, 1 thread"), replay));
        std::fs::remove_file(&file).ok();
    }
    std::fs::remove_dir(&dir).ok();

    Ok(rows)
}

/// The Markdown tables of the env suite's report.
fn env_markdown(report: &Report, fetch_steps: usize) -> String {
    let mut md = format!(
        "| measurement ({} steps, median of {}) | steps/s | min | max | vs raw mj_step | peak RSS |\n|---|---:|---:|---:|---:|---:|\n",
        report.samples, report.repeats
    );
    for m in &report.measurements {
        md.push_str(&format!(
            "| {} | {:.0} | {:.0} | {:.0} | {:.2} | {} |\n",
            m.name,
            m.median,
            m.min,
            m.max,
            m.ratio_to_raw_mj_step,
            mib(m.peak_rss_mb)
        ));
    }
    md.push('\n');
    md.push_str(&fetch_md(&report.fetch, fetch_steps, report.repeats));
    md.push_str(&format!(
        "\n| burn backend: {} | train steps/s | min | max | ms/step | peak RSS |\n|---|---:|---:|---:|---:|---:|\n",
        report.burn_cpu_backends[0].what
    ));
    for b in &report.burn_cpu_backends {
        md.push_str(&format!(
            "| {} | {:.1} | {:.1} | {:.1} | {:.1} | {} |\n",
            b.backend,
            b.median,
            b.min,
            b.max,
            b.ms_per_step,
            mib(b.peak_rss_mb)
        ));
    }
    md.push_str(&format!("\nflex / ndarray: {:.2}x\n", report.flex_over_ndarray));
    md.push_str(
        "\n| data sampling | threads | batches/s | µs/batch | share of the MLP step | peak RSS |\n|---|---:|---:|---:|---:|---:|\n",
    );
    for m in &report.sampling {
        md.push_str(&format!(
            "| {} | {} | {:.0} | {:.0} | {:.2}% | {} |\n",
            m.what,
            m.threads,
            m.batches_per_s,
            m.us_per_batch,
            100.0 * m.share_of_mlp_step,
            mib(m.peak_rss_mb)
        ));
    }
    md
}

/// The Markdown table of [`fetch_rows`].
fn fetch_md(rows: &[FetchEnvMeasurement], steps: usize, repeats: usize) -> String {
    let mut md = format!(
        "| Fetch ({steps} steps, median of {repeats}, 1 thread) | env steps/s | min | max | physics only (20 x mj_step) /s | env / physics | peak RSS |\n|---|---:|---:|---:|---:|---:|---:|\n"
    );
    for f in rows {
        md.push_str(&format!(
            "| {} | {:.0} | {:.0} | {:.0} | {:.0} | {:.2} | {} |\n",
            f.task,
            f.env_steps_per_s[0],
            f.env_steps_per_s[1],
            f.env_steps_per_s[2],
            f.raw_steps_per_s[0],
            f.ratio,
            mib(f.peak_rss_mb)
        ));
    }
    md
}

/// Each Fetch task's `GoalEnv::step` rate (uniform random actions, a reset every 50 steps, as
/// in the random half of the datasets) beside its bound, `FetchEnv::physics_step` (the action's
/// mocap target and 20 bare `mj_step`s) on the same resets and actions, one thread. The first
/// repetition of each is a discarded warm-up.
fn fetch_rows(args: &Args) -> anyhow::Result<Vec<FetchEnvMeasurement>> {
    use rand::{RngExt, SeedableRng};
    let steps = args.fetch_steps.max(1);
    let mut out = Vec::new();
    for task in FetchTask::ALL {
        // The same resets and actions in both; `physics` picks the full step or its physics.
        let run = |physics: bool| -> anyhow::Result<(usize, f64)> {
            let mut env = FetchEnv::new(task)?;
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
            let t = Instant::now();
            for k in 0..steps {
                if k.is_multiple_of(ssd_env::fetch::MAX_EPISODE_STEPS) {
                    env.reset(k as u64);
                }
                let a: [f64; 4] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
                if physics {
                    env.physics_step(a);
                } else {
                    env.step(&a)?;
                }
            }
            Ok((steps, t.elapsed().as_secs_f64()))
        };
        let env_run = || run(false);
        let raw_run = || run(true);
        env_run()?;
        let Rates { sorted: env, peak_rss_mb } = rates(args.repeats, env_run)?;
        raw_run()?;
        let raw = rates(args.repeats, raw_run)?.sorted;
        let triple = |r: &[f64]| [r[r.len() / 2], r[0], r[r.len() - 1]];
        let (env, raw) = (triple(&env), triple(&raw));
        tracing::info!("{task}: {:.0} env steps/s, bound {:.0}/s", env[0], raw[0]);
        out.push(FetchEnvMeasurement {
            task: task.name(),
            steps,
            env_steps_per_s: env,
            raw_steps_per_s: raw,
            ratio: env[0] / raw[0],
            peak_rss_mb,
        });
    }
    Ok(out)
}

/// A bang-bang action pattern that keeps the particle moving and hitting walls.
fn bang_bang(k: usize) -> [f64; 2] {
    if (k / 50).is_multiple_of(2) { [1.0, 0.3] } else { [-0.4, -1.0] }
}

/// Adam train steps/s of a critic-sized [`ssd_critic::Mlp`] (the paper's Q head: 3 x 256,
/// Mish; input 8 = maze obs 4 + action 2 + goal 2, batch 256) on flex and ndarray, in that
/// order.
fn backend_rows(args: &Args) -> anyhow::Result<Vec<BackendMeasurement>> {
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::tensor::{Distribution, Tensor};
    const WHAT: &str = "MLP 8-256-256-256-1 (Mish), batch 256, MSE + Adam step";
    let mut out = Vec::new();
    for backend in [ssd_model::BackendKind::Flex, ssd_model::BackendKind::Ndarray] {
        let device = backend.device()?.autodiff();
        let mut model = ssd_critic::Mlp::new(&[8, 256, 256, 256, 1], &device);
        let mut optim = AdamConfig::new().init();
        let x = Tensor::<2>::random([256, 8], Distribution::Default, &device);
        let y = Tensor::<2>::random([256, 1], Distribution::Default, &device);
        let mut step = |model: ssd_critic::Mlp| {
            let loss = (model.forward(x.clone()) - y.clone()).powi_scalar(2).mean();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            optim.step(2e-4, model, grads)
        };
        for _ in 0..3 {
            model = step(model); // warm-up
        }
        let (mut r, peak) = rss::during(move || {
            let mut r = Vec::new();
            for _ in 0..args.repeats.max(1) {
                let t = Instant::now();
                for _ in 0..args.train_steps {
                    model = step(model);
                }
                // Wait for the last update before stopping the clock.
                let _ = model.layers()[0].weight.val().sum().into_scalar::<f32>();
                r.push(args.train_steps as f64 / t.elapsed().as_secs_f64());
            }
            Ok(r)
        })?;
        r.sort_by(f64::total_cmp);
        let median = r[r.len() / 2];
        out.push(BackendMeasurement {
            backend: backend.name(),
            what: WHAT,
            unit: "train steps/s",
            median,
            min: r[0],
            max: r[r.len() - 1],
            ms_per_step: 1000.0 / median,
            peak_rss_mb: rss::mb(peak),
        });
    }
    Ok(out)
}

/// Batches/s of the window sampler (batch 256, h = 64, relabelling and padding on) over a 4M-step
/// maze2d-large stream cut by the SSD authors' rule, on 1 and 2 threads.
fn sampling_rows(args: &Args, mlp_ms: f64) -> anyhow::Result<Vec<SamplingMeasurement>> {
    use ssd_data::{
        EpisodeStore, SamplerConfig, Segmentation, StaleObservations, WindowMode, WindowSampler,
    };
    let layout = MazeLayout::Large;
    let config = Maze2dCollectConfig {
        n_samples: args.sampling_samples,
        ..Maze2dCollectConfig::d4rl(layout)
    };
    let data = maze2d_dataset(collect_maze2d(&config, usize::MAX, |_| {})?);
    let segmentation = Segmentation::ssd_authors_maze2d(layout.max_episode_steps());
    let store =
        EpisodeStore::from_d4rl(data, &segmentation, StaleObservations::Repair, "memory".as_ref())?;
    let sampler = WindowSampler::new(
        &store,
        SamplerConfig {
            horizon: 64,
            batch_size: 256,
            in_window_prob: 0.5,
            pad_after_goal: true,
            windows: WindowMode::Inside,
            seed: 0,
            ..SamplerConfig::default()
        },
    )?;
    let mut out = Vec::new();
    for threads in [1, 2] {
        let mut batch = ssd_data::Batch::default();
        sampler.sample_into_threads(0, &mut batch, threads); // warm-up, allocation
        let n = 50 * args.repeats.max(1) as u64;
        let (per_s, peak) = rss::during(|| {
            let t = Instant::now();
            for i in 0..n {
                sampler.sample_into_threads(i, &mut batch, threads);
            }
            Ok(n as f64 / t.elapsed().as_secs_f64())
        })?;
        out.push(SamplingMeasurement {
            what: format!("batch 256, h = 64, maze2d-large {} steps", args.sampling_samples),
            threads,
            batches_per_s: per_s,
            us_per_batch: 1e6 / per_s,
            share_of_mlp_step: 1e3 / per_s / mlp_ms,
            peak_rss_mb: rss::mb(peak),
        });
    }
    Ok(out)
}

fn scratch_dir(base: &std::path::Path) -> anyhow::Result<PathBuf> {
    let dir = base.join(format!(".scratch-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}
