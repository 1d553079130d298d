//! `ssd-bench --suite compare`: our burn networks against the PyTorch reference
//! (`benches/torch_ssd.py`), the same architecture, batch and step, timed in the same invocation;
//! and batched evaluation against the sequential batch-1 protocol of the reference code.
//!
//! Every case runs in a process of its own, ours first (one item, a repetition as warm-up,
//! then the repetitions of `train_steps` items, or of one item where the first took over a
//! second; only the warm-up where it alone took longer than 10 s), then the Python script's, which
//! gets the case's specification (network widths, shapes, batch, learning rates, EMA; the
//! parameter count it must reproduce) and times its own network the same way. Each side's peak
//! resident memory per case is the kernel's high-water mark of that process (`VmHWM`), so it
//! includes the program itself (and on the Python side torch's libraries, given as the case's
//! starting memory).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{Context, bail};
use burn::module::Module;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::json;
use ssd_model::{Diffusion, DiffusionConfig, TrajectoryShape, UnetPreset};

use crate::memory_mark::{mib, rss};
use crate::model::{
    ModelBenchArgs, median_ms, plan_ms, slices, time_ssd_iterations, train_steps, variant,
};

/// What to compare.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CompareArgs {
    /// The train-step and planning cases: presets, repetitions, items per repetition, batches,
    /// diffusion steps (as for `--suite model`).
    pub model: ModelBenchArgs,
    /// Algorithm 1 iterations of these profiles of `configs/maze2d-umaze.toml` (`quick`,
    /// `paper`, `smoke`).
    pub ssd_profiles: Vec<String>,
    /// Steps of the umaze stream those iterations sample from.
    pub ssd_samples: usize,
    /// Episodes of the batched-against-sequential evaluation (0: none).
    pub eval_episodes: usize,
    /// The Python with torch (none: burn only).
    pub python: Option<PathBuf>,
    /// The reference script.
    pub script: PathBuf,
    /// How the reference runs its temporal convolutions (`im2col` or `conv1d`).
    pub torch_conv: String,
    /// Where the reference runs: `cpu` or `cuda` (its first GPU).
    #[serde(default = "cpu")]
    pub torch_device: String,
}

fn cpu() -> String {
    "cpu".into()
}

/// A measurement on both sides.
#[derive(Debug, Serialize)]
pub struct CompareRow {
    /// The case, e.g. `train step (loss + backward + Adam), small, batch 128`.
    pub name: String,
    /// Parameters of the diffusion network (the same on both sides; checked).
    pub parameters: usize,
    /// burn (the report's backend): milliseconds per item, median, min, max.
    pub burn_ms: [f64; 3],
    /// burn's peak resident memory during the case, MiB.
    pub burn_peak_rss_mb: Option<f64>,
    /// PyTorch: milliseconds per item, median, min, max.
    pub torch_ms: Option<[f64; 3]>,
    /// PyTorch's peak resident memory during the case, MiB (the process, torch loaded).
    pub torch_peak_rss_mb: Option<f64>,
    /// PyTorch's resident memory at the start of the case, MiB (mostly torch's libraries).
    pub torch_start_rss_mb: Option<f64>,
    /// PyTorch's median time / ours: above 1, we are faster.
    pub speedup: Option<f64>,
    /// Repetitions measured on our side (1: a single long run).
    pub runs: usize,
}

/// Batched evaluation beside the sequential protocol.
#[derive(Debug, Serialize, Deserialize)]
pub struct EvalRow {
    /// What was evaluated.
    pub what: String,
    /// Episodes.
    pub episodes: usize,
    /// All episodes in one lockstep batch: episodes per second.
    pub batched_episodes_per_s: f64,
    /// One episode after another, batch-1 plans: episodes per second.
    pub sequential_episodes_per_s: f64,
    /// batched / sequential.
    pub speedup: f64,
    /// Peak resident memory of the batched run, MiB.
    pub batched_peak_rss_mb: Option<f64>,
}

/// The comparison's results.
#[derive(Debug, Serialize)]
pub struct CompareReport {
    what: &'static str,
    command: String,
    backend: &'static str,
    threads: usize,
    /// The reference: torch version, threads, Python; none without it.
    torch: Option<serde_json::Value>,
    rows: Vec<CompareRow>,
    evaluation: Option<EvalRow>,
}

/// One result of the Python script.
#[derive(Debug, Serialize, Deserialize)]
struct TorchResult {
    name: String,
    parameters: usize,
    ms: Vec<f64>,
    peak_rss_kb: Option<u64>,
    /// Resident memory when the case started (torch imported, earlier cases freed).
    start_rss_kb: Option<u64>,
}

#[derive(Debug, Serialize, Deserialize)]
struct TorchOutput {
    torch: String,
    threads: usize,
    /// `cpu`, or the GPU's name.
    #[serde(default = "cpu")]
    device: String,
    python: String,
    results: Vec<TorchResult>,
}

/// One measurement of the suite. Each runs in a process of its own (this program again, see
/// [`run_child`]; the reference likewise), so that its peak resident memory is its own: the
/// allocators on both sides keep freed memory for reuse, so in one long process every case
/// would report the largest peak so far.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
enum Case {
    /// Diffusion loss + backward + Adam on a fixed random batch.
    Train(UnetPreset),
    /// The full sampling chain of a fresh network for a batch of conditions.
    Plan(UnetPreset, usize),
    /// One iteration of Algorithm 1 under a profile of `configs/maze2d-umaze.toml` (index into
    /// `ssd_profiles`).
    Ssd(usize),
    /// Batched against sequential evaluation with the first profile's network.
    Eval,
}

/// The cases of `args`, in order.
fn cases(args: &CompareArgs) -> Vec<Case> {
    let mut out = Vec::new();
    for &preset in &args.model.presets {
        out.push(Case::Train(preset));
        out.extend(args.model.plan_batches.iter().map(|&b| Case::Plan(preset, b)));
    }
    let profiles: Vec<usize> =
        (0..args.ssd_profiles.len()).filter(|&i| !args.ssd_profiles[i].is_empty()).collect();
    out.extend(profiles.iter().map(|&i| Case::Ssd(i)));
    if args.eval_episodes > 0 && !profiles.is_empty() {
        out.push(Case::Eval);
    }
    out
}

/// What a case measured on our side.
#[derive(Debug, Serialize, Deserialize)]
struct CaseResult {
    name: String,
    parameters: usize,
    ms: Vec<f64>,
    /// The process's peak resident memory (KiB) at the end of the case.
    peak_rss_kb: Option<u64>,
    /// The reference's specification of the same case (none for the evaluation).
    spec: Option<serde_json::Value>,
    evaluation: Option<EvalRow>,
}

/// What the parent hands a child: the suite's arguments and the case.
#[derive(Debug, Serialize, Deserialize)]
struct ChildTask {
    args: CompareArgs,
    case: Case,
}

/// The variable that makes `ssd-bench` run one case (a JSON file holding a [`ChildTask`]) and
/// write its [`CaseResult`] next to it (`<file>.out`).
pub const CHILD_VAR: &str = "SSD_BENCH_CASE";

/// Runs the one case named by [`CHILD_VAR`] (a child of [`run`]).
pub fn run_child(task_file: &Path) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(task_file)
        .with_context(|| format!("reading {}", task_file.display()))?;
    let task: ChildTask = serde_json::from_str(&text)?;
    let result = run_case(&task.args, task.case)?;
    let out = task_file.with_extension("out");
    std::fs::write(&out, serde_json::to_string(&result)?)
        .with_context(|| format!("writing {}", out.display()))
}

/// Measures `case` in this process.
///
/// (Longer than a screen on purpose: one arm per case of the suite, all measured through the
/// same shape, diffusion and result closures, so that the four measurements read side by side.)
fn run_case(args: &CompareArgs, case: Case) -> anyhow::Result<CaseResult> {
    let shape = TrajectoryShape { obs_dim: 4, action_dim: 2, goal_dim: 2, horizon: 64 };
    let device = args.model.backend.device()?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let diffusion = Diffusion::new(
        DiffusionConfig { n_timesteps: args.model.n_timesteps, ..Default::default() },
        shape,
    )?;
    let model_spec = |kind: &str, name: &str, preset: UnetPreset, batch: usize, steps: usize| {
        json!({
            "name": name, "kind": kind, "unet": args.model.unet(preset), "shape": shape,
            "n_timesteps": args.model.n_timesteps, "prediction": diffusion.config().prediction,
            "batch": batch, "steps": steps, "repeats": args.model.repeats,
        })
    };
    let result = |name: String, parameters, ms, spec| CaseResult {
        name,
        parameters,
        ms,
        peak_rss_kb: rss::peak_kb(),
        spec,
        evaluation: None,
    };
    // The learner of an Algorithm 1 profile after its timed iterations.
    let learner = |i: usize| -> anyhow::Result<_> {
        let profile = &args.ssd_profiles[i];
        let named = (profile != "quick").then_some(profile.as_str());
        let (config, ssd, ms) = time_ssd_iterations(
            named,
            args.ssd_samples,
            (args.model.train_steps, args.model.repeats),
            args.model.setup(),
        )?;
        Ok((profile.clone(), config, ssd, ms))
    };
    Ok(match case {
        Case::Train(preset) => {
            let b = args.model.train_batch;
            let name = format!(
                "train step (loss + backward + Adam), {}, batch {b}{}",
                preset.name(),
                variant(args.model.data_parallel, args.model.kernels())
            );
            let (_, parameters, ms) = train_steps(
                &args.model.unet(preset),
                &shape,
                &diffusion,
                b,
                (args.model.train_steps, args.model.repeats, args.model.data_parallel),
                &mut rng,
                &device,
            )?;
            let spec = model_spec("train", &name, preset, b, args.model.train_steps);
            result(name, parameters, ms, Some(spec))
        }
        Case::Plan(preset, pb) => {
            let name = format!(
                "plan: {}-step sampling, {}, batch {pb}{}",
                args.model.n_timesteps,
                preset.name(),
                variant(args.model.data_parallel.min(pb), args.model.kernels())
            );
            let planner = args.model.unet(preset).init(&shape, &device)?;
            let parameters = planner.num_params();
            let repeats = (args.model.repeats, args.model.data_parallel);
            let ms = plan_ms(&planner, &diffusion, pb, repeats, &mut rng, &device)?;
            let spec = model_spec("plan", &name, preset, pb, 1);
            result(name, parameters, ms, Some(spec))
        }
        Case::Ssd(i) => {
            let (profile, config, ssd, ms) = learner(i)?;
            let name = format!(
                "SSD iteration (critic + diffusion + EMA), {profile} profile ({}, batch {}){}",
                config.model.preset.name(),
                config.sampler.batch_size,
                variant(config.train.data_parallel, args.model.kernels())
            );
            let c = &config.critic;
            let spec = json!({
                "name": name, "kind": "ssd", "unet": config.model.unet_config()?,
                "shape": ssd.diffusion.shape(), "n_timesteps": config.diffusion.n_timesteps,
                "prediction": config.diffusion.prediction, "batch": config.sampler.batch_size,
                "steps": args.model.train_steps, "repeats": args.model.repeats,
                "learning_rate": config.train.learning_rate,
                "critic": { "hidden": c.hidden, "learning_rate": c.learning_rate,
                            "gamma": c.gamma, "tau": c.tau, "target_every": c.target_every },
                "ema": { "decay": config.ema.decay, "every": config.ema.every },
            });
            result(name, ssd.model.num_params(), ms, Some(spec))
        }
        Case::Eval => {
            let first = (0..args.ssd_profiles.len())
                .find(|&i| !args.ssd_profiles[i].is_empty())
                .context("the evaluation needs an Algorithm 1 profile")?;
            let (profile, config, ssd, _) = learner(first)?;
            let row = evaluation(&profile, &config, &ssd, args.eval_episodes)?;
            CaseResult {
                name: row.what.clone(),
                parameters: ssd.model.num_params(),
                ms: Vec::new(),
                peak_rss_kb: rss::peak_kb(),
                spec: None,
                evaluation: Some(row),
            }
        }
    })
}

/// Runs `case` in a child process (this program with [`CHILD_VAR`] set).
fn run_in_child(
    args: &CompareArgs,
    case: Case,
    scratch: &Path,
    index: usize,
) -> anyhow::Result<CaseResult> {
    let task_file = scratch.join(format!("case-{index}.json"));
    let task = ChildTask { args: args.clone(), case };
    std::fs::write(&task_file, serde_json::to_string(&task)?)
        .with_context(|| format!("writing {}", task_file.display()))?;
    let exe = std::env::current_exe().context("locating the ssd-bench program")?;
    let st = Command::new(&exe)
        .args(["--suite", "compare", "--no-torch"])
        .env(CHILD_VAR, &task_file)
        .status()
        .with_context(|| format!("could not run {}", exe.display()))?;
    if !st.success() {
        bail!("the benchmark case {case:?} failed ({st})");
    }
    let out = task_file.with_extension("out");
    let text =
        std::fs::read_to_string(&out).with_context(|| format!("reading {}", out.display()))?;
    Ok(serde_json::from_str(&text)?)
}

/// Runs the comparison and writes `compare.json` and `compare.md` under `out`; returns the
/// Markdown.
///
/// (Longer than a screen on purpose: the suite's steps in order, each case in its own child
/// process, then the reference, then the table, so that the order of the measurements (which
/// matters for their fairness) is visible in one place.)
pub fn run(args: &CompareArgs, command: String, out: &Path) -> anyhow::Result<String> {
    if let Some(python) = &args.python {
        // Fail before the long part if the reference cannot run at all.
        check_python(python, &args.script)?;
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let scratch = out.join(format!(".scratch-compare-{}", std::process::id()));
    std::fs::create_dir_all(&scratch).with_context(|| format!("creating {}", scratch.display()))?;
    let mut specs = Vec::new();
    let mut ours = Vec::new();
    let mut evaluation = None;
    for (index, case) in cases(args).into_iter().enumerate() {
        let r = run_in_child(args, case, &scratch, index)?;
        if let Some(e) = r.evaluation {
            evaluation = Some(e);
            continue;
        }
        tracing::info!("{}: {:.1} ms", r.name, median_ms(r.ms.clone()).0);
        if let Some(mut spec) = r.spec {
            spec["expected_parameters"] = json!(r.parameters);
            specs.push(spec);
        }
        ours.push((r.name, r.parameters, r.ms, r.peak_rss_kb));
    }
    std::fs::remove_dir_all(&scratch).ok();

    let (torch, mut theirs) = match &args.python {
        Some(python) => {
            for (spec, (_, parameters, _, _)) in specs.iter_mut().zip(&ours) {
                spec["expected_parameters"] = json!(parameters);
            }
            let output = run_torch(python, args, &specs, out)?;
            let info = json!({
                "version": output.torch, "threads": output.threads, "python": output.python,
                "conv": args.torch_conv, "device": output.device,
            });
            (Some(info), output.results)
        }
        None => (None, Vec::new()),
    };

    let rows = ours
        .into_iter()
        .map(|(name, parameters, ms, peak)| {
            let runs = ms.len();
            let (m, lo, hi) = median_ms(ms);
            let torch = theirs.iter().position(|r| r.name == name).map(|i| theirs.remove(i));
            if let Some(t) = &torch
                && t.parameters != parameters
            {
                bail!("{name}: PyTorch has {} parameters, burn {parameters}", t.parameters);
            }
            let torch_ms = torch.as_ref().map(|t| {
                let (m, lo, hi) = median_ms(t.ms.clone());
                [m, lo, hi]
            });
            Ok(CompareRow {
                speedup: torch_ms.map(|t| t[0] / m),
                torch_peak_rss_mb: rss::mb(torch.as_ref().and_then(|t| t.peak_rss_kb)),
                torch_start_rss_mb: rss::mb(torch.as_ref().and_then(|t| t.start_rss_kb)),
                torch_ms,
                name,
                parameters,
                burn_ms: [m, lo, hi],
                burn_peak_rss_mb: rss::mb(peak),
                runs,
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;

    let report = CompareReport {
        what: "burn against PyTorch: the same networks, batches and steps, one invocation",
        command,
        backend: args.model.backend.name(),
        threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
        torch,
        rows,
        evaluation,
    };
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    std::fs::write(out.join("compare.json"), serde_json::to_string_pretty(&report)?)?;
    let md = markdown(&report, args.model.repeats);
    std::fs::write(out.join("compare.md"), &md)?;
    Ok(md)
}

/// The comparison as Markdown tables.
fn markdown(report: &CompareReport, repeats: usize) -> String {
    let torch = report.torch.as_ref().map_or_else(
        || "PyTorch not run (--no-torch)".to_string(),
        |t| {
            format!(
                "PyTorch {} on {} ({} threads, Python {}, convolutions as {})",
                t["version"].as_str().unwrap_or("?"),
                t["device"].as_str().unwrap_or("cpu"),
                t["threads"],
                t["python"].as_str().unwrap_or("?"),
                t["conv"].as_str().unwrap_or("?")
            )
        },
    );
    let mut md = format!(
        "burn {} backend ({} CPU threads) against {torch}; median of {repeats} after a warm-up \
         (1 run where the warm-up alone took over 10 s).\n\n\
         | measurement | parameters | burn ms | min–max | PyTorch ms | min–max | PyTorch / burn | \
         burn peak RSS | PyTorch peak RSS (at the case's start: torch's libraries) |\n|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
        report.backend, report.threads
    );
    for r in &report.rows {
        let (t, t_range) = r.torch_ms.map_or_else(
            || ("–".to_string(), "–".to_string()),
            |t| (format!("{:.1}", t[0]), format!("{:.1}–{:.1}", t[1], t[2])),
        );
        md.push_str(&format!(
            "| {} | {:.2}M | {:.1} | {} | {t} | {t_range} | {} | {} | {} |\n",
            r.name,
            r.parameters as f64 / 1e6,
            r.burn_ms[0],
            if r.runs > 1 {
                format!("{:.1}–{:.1}", r.burn_ms[1], r.burn_ms[2])
            } else {
                "(1 run)".into()
            },
            r.speedup.map_or_else(|| "–".into(), |s| format!("{s:.2}x")),
            mib(r.burn_peak_rss_mb),
            match (r.torch_peak_rss_mb, r.torch_start_rss_mb) {
                (Some(p), Some(s)) => format!("{p:.0} MiB ({s:.0} at start)"),
                (p, _) => mib(p),
            },
        ));
    }
    if let Some(e) = &report.evaluation {
        md.push_str(&format!(
            "\n| evaluation | episodes | batched episodes/s | sequential episodes/s | batched / \
             sequential | batched peak RSS |\n|---|---:|---:|---:|---:|---:|\n| {} | {} | {:.2} | \
             {:.2} | {:.2}x | {} |\n",
            e.what,
            e.episodes,
            e.batched_episodes_per_s,
            e.sequential_episodes_per_s,
            e.speedup,
            mib(e.batched_peak_rss_mb)
        ));
    }
    md
}

/// Episodes per second of umaze single-task evaluation with `ssd`'s EMA network: all `n`
/// episodes in one lockstep batch (ours), and one after another with batch-1 plans (the
/// reference protocol). The network is barely trained, so every episode runs its 300 steps and
/// replans every `replan_every` steps: the most planning an episode can need.
fn evaluation(
    profile: &str,
    config: &ssd_train::config::ExperimentConfig,
    ssd: &ssd_train::algorithm::Ssd,
    n: usize,
) -> anyhow::Result<EvalRow> {
    use ssd_env::{MazeLayout, MazeTask};
    use ssd_train::eval::{EvalConfig, Follower, evaluate_maze2d};
    let shape = *ssd.diffusion.shape();
    let eval = EvalConfig {
        episodes: n,
        target_v: config.eval.target_v,
        replan_every: config
            .eval
            .replan_every(ssd_train::config::EnvKind::Maze2d(MazeLayout::Umaze), shape.horizon),
        task: MazeTask::SingleGoal,
        seed: 0,
    };
    let planner = ssd_plan::Planner::new(ssd.ema.model(), &ssd.diffusion, &ssd.normalizers)
        .with_slices(config.eval.data_parallel);
    let run = |config: EvalConfig| {
        evaluate_maze2d(&planner, MazeLayout::Umaze, config, &Follower::Waypoint)
    };
    let (batched, peak) = rss::during(|| Ok(run(eval)?))?;
    let mut sequential = 0.0;
    for i in 0..n {
        sequential += run(EvalConfig { episodes: 1, seed: i as u64, ..eval })?.seconds;
    }
    let (b, s) = (n as f64 / batched.seconds, n as f64 / sequential);
    tracing::info!("evaluation: batched {b:.2} episodes/s, sequential {s:.2} episodes/s");
    Ok(EvalRow {
        what: format!(
            "umaze single-task, {profile} profile's network ({}, {}-step sampling), replanning \
             every {}{}",
            config.model.preset.name(),
            config.diffusion.n_timesteps,
            eval.replan_every,
            slices(config.eval.data_parallel)
        ),
        episodes: n,
        batched_episodes_per_s: b,
        sequential_episodes_per_s: s,
        speedup: b / s,
        batched_peak_rss_mb: rss::mb(peak),
    })
}

/// Fails with a clear message when the reference's Python cannot import torch.
fn check_python(python: &Path, script: &Path) -> anyhow::Result<()> {
    let ok = Command::new(python)
        .args(["-c", "import torch"])
        .output()
        .with_context(|| format!("could not run {}", python.display()))?;
    if !ok.status.success() {
        bail!(
            "{} cannot import torch ({}); `cargo xtask bench` creates .tools/bench-venv, or pass \
             --no-torch for burn only",
            python.display(),
            String::from_utf8_lossy(&ok.stderr).lines().last().unwrap_or("")
        );
    }
    if !script.is_file() {
        bail!(
            "the PyTorch reference {} is missing (run from the project folder)",
            script.display()
        );
    }
    Ok(())
}

/// Runs the reference on `specs`; its results.
fn run_torch(
    python: &Path,
    args: &CompareArgs,
    specs: &[serde_json::Value],
    out: &Path,
) -> anyhow::Result<TorchOutput> {
    let script = &args.script;
    let spec_file = out.join("torch-spec.json");
    std::fs::write(&spec_file, serde_json::to_string_pretty(specs)?)?;
    tracing::info!(
        "PyTorch reference: {} cases, one process each ({})",
        specs.len(),
        python.display()
    );
    let t = Instant::now();
    let mut results = Vec::new();
    let mut last = None;
    for (i, spec) in specs.iter().enumerate() {
        let one = out.join(format!("torch-case-{i}.json"));
        let result_file = out.join(format!("torch-case-{i}.out.json"));
        std::fs::write(&one, serde_json::to_string(&[spec])?)?;
        let st = Command::new(python)
            .arg(script)
            .arg("--spec")
            .arg(&one)
            .arg("--out")
            .arg(&result_file)
            .arg("--conv")
            .arg(&args.torch_conv)
            .arg("--device")
            .arg(&args.torch_device)
            .status()
            .with_context(|| format!("could not run {}", python.display()))?;
        if !st.success() {
            bail!("the PyTorch reference {} failed on {} ({st})", script.display(), spec["name"]);
        }
        let text = std::fs::read_to_string(&result_file)
            .with_context(|| format!("reading {}", result_file.display()))?;
        let mut output: TorchOutput = serde_json::from_str(&text)
            .with_context(|| format!("parsing {}", result_file.display()))?;
        std::fs::remove_file(&one).ok();
        std::fs::remove_file(&result_file).ok();
        results.append(&mut output.results);
        last = Some(output);
    }
    tracing::info!("PyTorch reference done in {:.1} s", t.elapsed().as_secs_f64());
    let mut output = last.context("no PyTorch case ran")?;
    output.results = results;
    std::fs::write(out.join("torch.json"), serde_json::to_string_pretty(&output)?)?;
    Ok(output)
}
