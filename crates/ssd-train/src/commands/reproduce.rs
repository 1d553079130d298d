//! `ssd reproduce-tables`: every run the paper's tables need (experiment x training seed),
//! locally or as Slurm job arrays, aggregated into the tables and figures under `results/`.
//!
//! The grid and the run records are [`ssd_train::reproduce`]; the tables and figures are
//! [`ssd_report`]. Each run is one task: `ssd reproduce-tables <grid flags> --task I` trains
//! run `I` of the grid (resuming its last checkpoint), evaluates it at the config's target value
//! and over the paper's target values, and writes its record. The local launcher starts such
//! tasks as child processes, `--jobs` at once; the Slurm launcher submits them as array tasks.
//! Complete runs are skipped, so every form of the command can be run again after a failure.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use ssd_env::MazeTask;
use ssd_report::{MazeDrawing, Observation};
use ssd_train::config::{EnvKind, ExperimentConfig};
use ssd_train::eval::{MazePlanner, SampledPlan, evaluate_fetch_checkpoint, write_reports};
use ssd_train::reproduce::{
    EXPERIMENTS, Grid, RunRecord, RunSpec, SweepPoint, fetch_point, learning_curve, maze_point,
    sweep_values,
};
use ssd_train::run::RunDir;

/// Where the runs execute.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Launcher {
    /// On this machine, `--jobs` runs at once.
    Local,
    /// As Slurm job arrays (one per experiment, one array task per run), submitted with sbatch.
    Slurm,
}

/// Flags of `ssd reproduce-tables`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Profile of every run: `smoke` (the whole pipeline in minutes with tiny models; what CI
    /// runs), `quick` (the configs as written: small models on CPU) or `paper` (the paper's
    /// model size and iterations, for a GPU or a cluster).
    #[arg(long, default_value = "quick")]
    pub profile: String,
    /// Experiments, comma-separated (default: all seven of the paper's tables).
    #[arg(long, value_delimiter = ',')]
    pub envs: Vec<String>,
    /// Training seeds: a count N (seeds 0 to N-1) or a comma-separated list such as `0,3`, or
    /// `4,` for seed 4 alone (default: 5, as in the paper; 2 with the smoke profile).
    #[arg(long)]
    pub seeds: Option<String>,
    /// Where the runs execute.
    #[arg(long, value_enum, default_value = "local")]
    pub launcher: Launcher,
    /// Runs at once with the local launcher (the cores are shared among them).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Only aggregate the complete runs into tables and figures (after a Slurm submission).
    #[arg(long)]
    pub collect: bool,
    /// Episodes of each target-value sweep evaluation (default: the config's `eval.episodes`).
    #[arg(long)]
    pub sweep_episodes: Option<usize>,
    /// Leave out the target-value sweep (only the main tables then).
    #[arg(long)]
    pub no_sweep: bool,
    /// Override a config field of every run after the profile, e.g. `--set train.backend=wgpu`
    /// (repeatable; part of the grid: the runs' saved configs must match on resume).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub sets: Vec<String>,
    /// Folder of the run folders.
    #[arg(long, default_value = "runs")]
    pub runs: PathBuf,
    /// Folder of the experiment configs.
    #[arg(long, default_value = "configs")]
    pub configs: PathBuf,
    /// Folder of the tables and figures (default: `results/<profile>`).
    #[arg(long)]
    pub results: Option<PathBuf>,
    /// Slurm: the partition to submit to (default: the cluster's default).
    #[arg(long)]
    pub partition: Option<String>,
    /// Slurm: an extra sbatch flag for every array, e.g. `--sbatch-arg=--account=rl`
    /// (repeatable).
    #[arg(long = "sbatch-arg", allow_hyphen_values = true)]
    pub sbatch_args: Vec<String>,
    /// Slurm: wait for the arrays to finish, then collect.
    #[arg(long)]
    pub wait: bool,
    /// Run only task I of the grid (what each local child process and Slurm array task does).
    #[arg(long, value_name = "I")]
    pub task: Option<usize>,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let grid = grid(&args)?;
    let runs = grid.runs()?;
    if let Some(i) = args.task {
        let spec = runs.get(i).with_context(|| {
            format!("task {i} is outside the grid of {} runs ({})", runs.len(), describe(&grid))
        })?;
        run_task(&grid, spec, &args)?;
        return Ok(ExitCode::SUCCESS);
    }
    let results = args.results.clone().unwrap_or_else(|| Path::new("results").join(&grid.profile));
    if !args.collect {
        let mut pending = Vec::new();
        for spec in &runs {
            if !is_done(&grid, spec)? {
                pending.push(spec.clone());
            }
        }
        eprintln!(
            "reproduce-tables: {} ({} runs, {} complete, {} to do)",
            describe(&grid),
            runs.len(),
            runs.len() - pending.len(),
            pending.len()
        );
        if !pending.is_empty() {
            prepare_datasets(&grid, &pending)?;
            match args.launcher {
                Launcher::Local => run_local(&grid, &pending, &args)?,
                Launcher::Slurm => {
                    let jobs = submit_slurm(&grid, &pending, &args, &results)?;
                    if !args.wait {
                        eprintln!(
                            "submitted Slurm job(s) {}; when they finish, collect the tables \
                             with the same flags and --collect",
                            jobs.join(", ")
                        );
                        return Ok(ExitCode::SUCCESS);
                    }
                    wait_slurm(&jobs)?;
                }
            }
        }
    }
    let missing = collect(&grid, &runs, &results, &args)?;
    if missing > 0 {
        eprintln!("{missing} run(s) of the grid are not complete: their cells are empty");
        return Ok(ExitCode::FAILURE);
    }
    Ok(ExitCode::SUCCESS)
}

/// The grid the flags describe.
fn grid(args: &Args) -> anyhow::Result<Grid> {
    let experiments = if args.envs.is_empty() {
        EXPERIMENTS.iter().map(|s| s.to_string()).collect()
    } else {
        args.envs.clone()
    };
    let default_seeds = if args.profile == "smoke" { 2 } else { 5 };
    let seeds = match &args.seeds {
        None => (0..default_seeds).collect(),
        Some(s) => parse_seeds(s)?,
    };
    if !["smoke", "quick", "paper"].contains(&args.profile.as_str()) {
        bail!("--profile {:?}: expected smoke, quick or paper", args.profile);
    }
    Ok(Grid {
        profile: args.profile.clone(),
        experiments,
        seeds,
        configs: args.configs.clone(),
        runs: args.runs.clone(),
        sets: args.sets.clone(),
    })
}

/// `--seeds`: a count `N` (seeds 0 to N-1) or a comma-separated list (`0,3`, or `4,` for the
/// one seed 4).
fn parse_seeds(s: &str) -> anyhow::Result<Vec<u64>> {
    let seeds: Vec<u64> = if !s.contains(',') {
        let n: u64 = s.trim().parse().with_context(|| {
            format!("--seeds {s:?}: expected a count such as 5 or a list such as 0,3")
        })?;
        (0..n).collect()
    } else {
        s.split(',')
            .map(str::trim)
            .filter(|x| !x.is_empty())
            .map(str::parse::<u64>)
            .collect::<Result<_, _>>()
            .with_context(|| format!("--seeds {s:?}: expected a list of seeds such as 0,3"))?
    };
    if seeds.is_empty() {
        bail!(
            "--seeds {s:?}: no seeds (a number alone is a count: seed 0 alone is `--seeds 1` \
             or the list `--seeds 0,`)"
        );
    }
    Ok(seeds)
}

/// `--seeds` as a list that [`parse_seeds`] reads back as these seeds: a one-seed list needs
/// the comma to stay a list (`0` alone would be a count of none).
fn seeds_flag(seeds: &[u64]) -> String {
    let list: Vec<String> = seeds.iter().map(u64::to_string).collect();
    if list.len() == 1 { format!("{},", list[0]) } else { list.join(",") }
}

fn describe(grid: &Grid) -> String {
    let seeds: Vec<String> = grid.seeds.iter().map(u64::to_string).collect();
    format!("profile {}, {}, seeds {}", grid.profile, grid.experiments.join(" "), seeds.join(","))
}

/// The flags that make a child process or array task see the same grid.
fn grid_flags(grid: &Grid, args: &Args) -> anyhow::Result<Vec<String>> {
    let abs = |p: &Path| std::path::absolute(p).with_context(|| format!("{}", p.display()));
    let mut flags = vec![
        "--profile".into(),
        grid.profile.clone(),
        "--envs".into(),
        grid.experiments.join(","),
        "--seeds".into(),
        seeds_flag(&grid.seeds),
        "--runs".into(),
        abs(&grid.runs)?.display().to_string(),
        "--configs".into(),
        abs(&grid.configs)?.display().to_string(),
    ];
    for set in &grid.sets {
        flags.extend(["--set".into(), set.clone()]);
    }
    if let Some(n) = args.sweep_episodes {
        flags.extend(["--sweep-episodes".into(), n.to_string()]);
    }
    if args.no_sweep {
        flags.push("--no-sweep".into());
    }
    Ok(flags)
}

/// Generates the datasets the pending runs need (before any task starts, so that parallel
/// tasks never write the same file).
fn prepare_datasets(grid: &Grid, pending: &[RunSpec]) -> anyhow::Result<()> {
    let mut done = std::collections::BTreeSet::new();
    for spec in pending {
        if !done.insert(spec.experiment.clone()) {
            continue;
        }
        let config = grid.config(spec)?;
        if config.dataset.path.exists() {
            continue;
        }
        eprintln!("reproduce-tables: generating {}", config.dataset.path.display());
        super::train::run(train_args(grid, spec, true))?;
    }
    Ok(())
}

fn train_args(grid: &Grid, spec: &RunSpec, prepare_only: bool) -> super::train::Args {
    super::train::Args {
        experiment: spec.experiment.clone(),
        config: Some(spec.config_path.clone()),
        profile: Some(grid.profile.clone()),
        sets: spec.sets.clone(),
        backend: None,
        name: spec.name.clone(),
        runs: grid.runs.clone(),
        resume: true,
        prepare_only,
    }
}

/// One evaluation's file: its metrics and the full reports.
#[derive(serde::Serialize, serde::Deserialize)]
struct EvalFile {
    point: SweepPoint,
    reports: serde_json::Value,
}

/// Trains, evaluates and records one run. Evaluations already on disk are reused.
fn run_task(grid: &Grid, spec: &RunSpec, args: &Args) -> anyhow::Result<()> {
    let config = grid.config(spec)?;
    if let Some(mut record) = spec.record()? {
        // A record from before the one-plan evaluation existed gets it now.
        if record.one_plan.is_none()
            && let Some(point) = one_plan_point(spec, &config)?
        {
            record.one_plan = Some(point);
            write_reports(&spec.record_path(), &record)?;
        }
        tracing::info!("{} is complete", spec.dir.display());
        return Ok(());
    }
    let env = config.env_kind();
    let started = Instant::now();
    super::train::run(train_args(grid, spec, false))
        .with_context(|| format!("training {}", spec.dir.display()))?;
    let train_seconds = started.elapsed().as_secs_f64();
    let run = RunDir::create(&spec.dir)?;
    let checkpoint = run
        .latest_checkpoint()?
        .with_context(|| format!("{} has no complete checkpoint", spec.dir.display()))?;
    let started = Instant::now();
    let episodes = config.eval.episodes;
    let sweep_episodes = args.sweep_episodes.unwrap_or(episodes);
    let seed = config.train.seed;
    let values = if args.no_sweep { Vec::new() } else { sweep_values(env) };
    let (main, sweep) = match env {
        EnvKind::Maze2d(_) => {
            let planner = MazePlanner::load(&checkpoint, &config)?;
            let tasks = [MazeTask::SingleGoal, MazeTask::MultiGoal];
            let eval = |v: Option<f32>, n: usize| -> anyhow::Result<SweepPoint> {
                cached(&spec.eval_path(v), || {
                    let target_v = v.unwrap_or(config.eval.target_v);
                    let reports =
                        planner.evaluate(&tasks, n, target_v, planner.replan_every, seed)?;
                    for r in &reports {
                        tracing::info!("{}", r.summary());
                    }
                    Ok(EvalFile {
                        point: maze_point(target_v, &reports),
                        reports: serde_json::to_value(&reports)?,
                    })
                })
            };
            let main = eval(None, episodes)?;
            let sweep = values
                .iter()
                .map(|&v| eval(Some(v), sweep_episodes))
                .collect::<anyhow::Result<Vec<_>>>()?;
            // Sampled plans for the figure: Multi2D starts and goals at the main target value.
            let plans = planner.first_plans(MazeTask::MultiGoal, 6, config.eval.target_v, seed)?;
            write_reports(&spec.dir.join("eval").join("plans.json"), &plans)?;
            (main, sweep)
        }
        EnvKind::Fetch(task) => {
            let eval = |v: Option<f32>, n: usize| -> anyhow::Result<SweepPoint> {
                cached(&spec.eval_path(v), || {
                    let target_v = v.unwrap_or(config.eval.target_v);
                    let report = evaluate_fetch_checkpoint(
                        &checkpoint,
                        &config,
                        task,
                        n,
                        Some(target_v),
                        None,
                        seed,
                    )?;
                    tracing::info!("{}", report.summary());
                    Ok(EvalFile {
                        point: fetch_point(target_v, &report),
                        reports: serde_json::to_value([&report])?,
                    })
                })
            };
            let main = eval(None, episodes)?;
            let sweep = values
                .iter()
                .map(|&v| eval(Some(v), sweep_episodes))
                .collect::<anyhow::Result<Vec<_>>>()?;
            (main, sweep)
        }
    };
    let record = RunRecord {
        experiment: spec.experiment.clone(),
        seed: spec.seed,
        profile: grid.profile.clone(),
        steps: config.train.steps,
        main,
        episodes,
        sweep,
        one_plan: one_plan_point(spec, &config)?,
        train_seconds,
        eval_seconds: started.elapsed().as_secs_f64(),
    };
    write_reports(&spec.record_path(), &record)?;
    tracing::info!("{} is complete", spec.dir.display());
    Ok(())
}

/// Whether a run is complete: its record written, with the one-plan evaluation where its
/// config needs one (records from before that evaluation existed get it as a task).
fn is_done(grid: &Grid, spec: &RunSpec) -> anyhow::Result<bool> {
    let Some(record) = spec.record()? else { return Ok(false) };
    let config = grid.config(spec)?;
    let several = config.eval.plan_candidates.unwrap_or(1) > 1;
    let maze = matches!(config.env_kind(), EnvKind::Maze2d(_));
    Ok(record.one_plan.is_some() || !(maze && several))
}

/// Maze2D where `config` plans with several candidates: its main evaluation with one plan per
/// replanning (the paper's protocol), on the newest checkpoint; `None` otherwise.
fn one_plan_point(spec: &RunSpec, config: &ExperimentConfig) -> anyhow::Result<Option<SweepPoint>> {
    let env = config.env_kind();
    if !matches!(env, EnvKind::Maze2d(_)) || config.eval.plan_candidates.unwrap_or(1) <= 1 {
        return Ok(None);
    }
    let checkpoint = RunDir::create(&spec.dir)?
        .latest_checkpoint()?
        .with_context(|| format!("{} has no complete checkpoint", spec.dir.display()))?;
    let mut one = config.clone();
    one.eval.plan_candidates = Some(1);
    let planner = MazePlanner::load(&checkpoint, &one)?;
    let (v, seed) = (config.eval.target_v, config.train.seed);
    let tasks = [MazeTask::SingleGoal, MazeTask::MultiGoal];
    cached(&spec.one_plan_path(), || {
        let reports =
            planner.evaluate(&tasks, config.eval.episodes, v, planner.replan_every, seed)?;
        for r in &reports {
            tracing::info!("one plan: {}", r.summary());
        }
        Ok(EvalFile { point: maze_point(v, &reports), reports: serde_json::to_value(&reports)? })
    })
    .map(Some)
}

/// The point in `path` if an earlier attempt wrote it, else `make`'s, written there.
fn cached(
    path: &Path,
    make: impl FnOnce() -> anyhow::Result<EvalFile>,
) -> anyhow::Result<SweepPoint> {
    if let Ok(text) = std::fs::read_to_string(path)
        && let Ok(file) = serde_json::from_str::<EvalFile>(&text)
    {
        return Ok(file.point);
    }
    let file = make()?;
    write_reports(path, &file)?;
    Ok(file.point)
}

/// Runs the pending tasks as child processes, `args.jobs` at once, each logging to
/// `<run>/reproduce.log`. A failed task does not stop the others.
fn run_local(grid: &Grid, pending: &[RunSpec], args: &Args) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("locating the ssd binary")?;
    let flags = grid_flags(grid, args)?;
    let jobs = args.jobs.max(1);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / jobs).max(1);
    let bar = super::progress_bar(pending.len() as u64, "runs");
    let mut queue = pending.iter();
    let mut running: Vec<(&RunSpec, Child)> = Vec::new();
    let mut failed = Vec::new();
    loop {
        while running.len() < jobs
            && let Some(spec) = queue.next()
        {
            std::fs::create_dir_all(&spec.dir)?;
            let log_path = spec.dir.join("reproduce.log");
            let log = std::fs::File::create(&log_path)
                .with_context(|| format!("creating {}", log_path.display()))?;
            let child = Command::new(&exe)
                .arg("reproduce-tables")
                .args(&flags)
                .args(["--task", &spec.index.to_string()])
                .env("RAYON_NUM_THREADS", threads.to_string())
                .stdout(log.try_clone()?)
                .stderr(log)
                .stdin(Stdio::null())
                .spawn()
                .with_context(|| format!("starting {}", exe.display()))?;
            bar.set_message(format!("runs ({} {})", spec.experiment, spec.name));
            running.push((spec, child));
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
        let mut i = 0;
        while i < running.len() {
            if let Some(status) = running[i].1.try_wait()? {
                let (spec, _) = running.swap_remove(i);
                bar.inc(1);
                if !status.success() {
                    bar.println(format!(
                        "run {} failed ({status}); its log: {}",
                        spec.dir.display(),
                        spec.dir.join("reproduce.log").display()
                    ));
                    failed.push(spec.dir.display().to_string());
                }
            } else {
                i += 1;
            }
        }
    }
    bar.finish_and_clear();
    if !failed.is_empty() {
        eprintln!("{} run(s) failed: {}", failed.len(), failed.join(", "));
    }
    Ok(())
}

/// Writes one Slurm job array per experiment (its resources from the experiment's config, one
/// array task per pending run) under `<results>/slurm/`, submits each with sbatch, and returns
/// the job ids.
fn submit_slurm(
    grid: &Grid,
    pending: &[RunSpec],
    args: &Args,
    results: &Path,
) -> anyhow::Result<Vec<String>> {
    let exe = std::env::current_exe().context("locating the ssd binary")?;
    let root = std::env::current_dir()?;
    let slurm = std::path::absolute(results.join("slurm"))?;
    std::fs::create_dir_all(slurm.join("logs"))?;
    let flags = grid_flags(grid, args)?;
    let mut jobs = Vec::new();
    for experiment in &grid.experiments {
        let tasks: Vec<&RunSpec> = pending.iter().filter(|s| &s.experiment == experiment).collect();
        let Some(first) = tasks.first() else { continue };
        let config = grid.config(first)?;
        let places = SlurmPlaces { exe: &exe, root: &root, slurm: &slurm };
        let script = slurm_script(&config, (experiment, grid), &tasks, &flags, &places, args);
        let path = slurm.join(format!("{experiment}.sbatch"));
        std::fs::write(&path, script).with_context(|| format!("writing {}", path.display()))?;
        let out = Command::new("sbatch")
            .arg("--parsable")
            .arg(&path)
            .output()
            .context("running sbatch (is Slurm installed and on the PATH?)")?;
        if !out.status.success() {
            bail!(
                "sbatch {} failed: {}",
                path.display(),
                String::from_utf8_lossy(&out.stderr).trim()
            );
        }
        let id =
            String::from_utf8_lossy(&out.stdout).trim().split(';').next().unwrap_or("").to_string();
        eprintln!("submitted {} ({} runs) as job {id}", path.display(), tasks.len());
        jobs.push(id);
    }
    Ok(jobs)
}

/// Where a Slurm job runs from: the `ssd` program, the project folder, and the folder of the
/// job scripts and their logs.
struct SlurmPlaces<'a> {
    exe: &'a Path,
    root: &'a Path,
    slurm: &'a Path,
}

/// The job-array script of `experiment`'s pending `tasks`.
fn slurm_script(
    config: &ExperimentConfig,
    (experiment, grid): (&str, &Grid),
    tasks: &[&RunSpec],
    flags: &[String],
    places: &SlurmPlaces,
    args: &Args,
) -> String {
    let SlurmPlaces { exe, root, slurm } = *places;
    let r = &config.resources;
    let indices: Vec<String> = tasks.iter().map(|s| s.index.to_string()).collect();
    let mut lines = vec![
        "#!/bin/bash".to_string(),
        format!("#SBATCH --job-name=ssd-{experiment}-{}", grid.profile),
        format!("#SBATCH --array={}", indices.join(",")),
        format!("#SBATCH --cpus-per-task={}", r.cpus),
        format!("#SBATCH --mem={}G", r.memory_gb),
        format!("#SBATCH --time={}", r.time_minutes),
        format!("#SBATCH --output={}/logs/%x-%a.out", slurm.display()),
        // A preempted task gets SIGTERM, checkpoints, and is queued again; it then resumes
        // (every task trains with --resume), its log appended to.
        "#SBATCH --requeue".to_string(),
        "#SBATCH --open-mode=append".to_string(),
    ];
    if r.gpus > 0 {
        lines.push(format!("#SBATCH --gres=gpu:{}", r.gpus));
    }
    if let Some(p) = &args.partition {
        lines.push(format!("#SBATCH --partition={p}"));
    }
    for a in &args.sbatch_args {
        lines.push(format!("#SBATCH {a}"));
    }
    lines.push(String::new());
    lines.push(format!("# Written by `ssd reproduce-tables` ({}).", describe(grid)));
    lines.push("set -euo pipefail".into());
    lines.push(format!("cd {}", shell_quote(&root.display().to_string())));
    for var in ["LD_LIBRARY_PATH", "MUJOCO_DYNAMIC_LINK_DIR", "SSD_FETCH_ASSETS", "SSD_FONT"] {
        if let Ok(value) = std::env::var(var) {
            lines.push(format!("export {var}={}", shell_quote(&value)));
        }
    }
    lines.push("export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}".into());
    let quoted: Vec<String> = flags.iter().map(|f| shell_quote(f)).collect();
    lines.push(format!(
        "exec {} reproduce-tables {} --task \"$SLURM_ARRAY_TASK_ID\"",
        shell_quote(&exe.display().to_string()),
        quoted.join(" ")
    ));
    lines.join("\n") + "\n"
}

fn shell_quote(s: &str) -> String {
    if s.chars().all(|c| c.is_ascii_alphanumeric() || "/._-,=:".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// Waits until none of `jobs` is queued or running.
fn wait_slurm(jobs: &[String]) -> anyhow::Result<()> {
    let started = Instant::now();
    loop {
        let out = Command::new("squeue")
            .args(["--noheader", "--format=%i %T", "--jobs", &jobs.join(",")])
            .output()
            .context("running squeue")?;
        let text = String::from_utf8_lossy(&out.stdout);
        let left = text.lines().filter(|l| !l.trim().is_empty()).count();
        // squeue fails for job ids it no longer knows: all of them have finished.
        if left == 0 || !out.status.success() {
            eprintln!(
                "Slurm job(s) {} finished after {:.0} s",
                jobs.join(", "),
                started.elapsed().as_secs_f64()
            );
            return Ok(());
        }
        std::thread::sleep(Duration::from_secs(2));
    }
}

/// Aggregates the complete runs into `results`: the tables (Markdown, LaTeX), the comparison
/// with the paper, the figures, the runs' configs and the commands. Returns how many runs of
/// the grid are not complete.
fn collect(grid: &Grid, runs: &[RunSpec], results: &Path, args: &Args) -> anyhow::Result<usize> {
    let mut observations: Vec<Observation> = Vec::new();
    let mut curves = Vec::new();
    let mut drawings = Vec::new();
    let mut drawn = Vec::new();
    let mut records = Vec::new();
    let mut missing = Vec::new();
    let configs = results.join("configs");
    std::fs::create_dir_all(&configs)?;
    for spec in runs {
        let Some(record) = spec.record()? else {
            missing.push(spec);
            continue;
        };
        observations.extend(record.observations());
        curves.push(learning_curve(&spec.dir, &spec.experiment, spec.seed)?);
        let saved = spec.dir.join("config.toml");
        if saved.exists() {
            std::fs::copy(&saved, configs.join(format!("{}-{}.toml", spec.experiment, spec.name)))?;
        }
        let plans = spec.dir.join("eval").join("plans.json");
        if !drawn.contains(&spec.experiment)
            && let Ok(text) = std::fs::read_to_string(&plans)
        {
            let plans: Vec<SampledPlan> = serde_json::from_str(&text)
                .with_context(|| format!("reading {}", plans.display()))?;
            let layout: ssd_env::MazeLayout = spec.experiment.parse()?;
            let walls = layout.grid().wall_mask();
            drawn.push(spec.experiment.clone());
            drawings.push(MazeDrawing {
                name: format!(
                    "{} (seed {}, v = {})",
                    spec.experiment, spec.seed, record.main.target_v
                ),
                walls,
                plans: plans.into_iter().map(ssd_train::eval::plan_path).collect(),
            });
        }
        records.push(record);
    }
    if records.is_empty() {
        bail!("no run of the grid ({}) is complete: nothing to tabulate", describe(grid));
    }
    let main = ssd_report::main_tables(&observations);
    let swept = ssd_report::target_value_tables(&observations);
    let all: Vec<ssd_report::Table> = main.into_iter().chain(swept).collect();
    let comparisons = ssd_report::compare(&all);
    let summary = ssd_report::summary_markdown(&comparisons);

    let mut md = format!(
        "# SSD reproduction: profile {}\n\n{}\n\n",
        grid.profile,
        provenance(grid, &records, args)
    );
    for t in &all {
        md.push_str(&t.to_markdown());
        md.push('\n');
    }
    md.push_str(&summary);
    let tex: String = all.iter().map(|t| t.to_latex() + "\n").collect();
    std::fs::write(results.join("tables.md"), &md)?;
    std::fs::write(results.join("tables.tex"), tex)?;
    std::fs::write(results.join("summary.md"), &summary)?;
    write_reports(&results.join("observations.json"), &observations)?;

    let figures = results.join("figures");
    let mut written = Vec::new();
    let mut figure = |what: &str, made: Result<Vec<PathBuf>, ssd_report::ReportError>| match made {
        Ok(paths) => written.extend(paths),
        Err(ssd_report::ReportError::NoData { .. }) => {
            tracing::info!("no data for the {what} figure")
        }
        Err(e) => tracing::warn!("the {what} figure failed: {e}"),
    };
    figure(
        "Maze2D target value",
        ssd_report::target_value_figure(&observations, &figures.join("maze2d-target-value")),
    );
    figure(
        "Fetch target value",
        ssd_report::fetch_target_value_figure(&observations, &figures.join("fetch-target-value")),
    );
    figure(
        "learning curves",
        ssd_report::learning_curves(&curves, &figures.join("learning-curves")),
    );
    for (d, experiment) in drawings.iter().zip(&drawn) {
        let stem = figures.join(format!("{experiment}-plans"));
        figure("plans", ssd_report::maze_plans_figure(d, &stem));
    }
    eprintln!(
        "wrote {} and {} figure files under {} ({} of {} runs complete)",
        results.join("tables.md").display(),
        written.len(),
        figures.display(),
        records.len(),
        runs.len()
    );
    for spec in &missing {
        eprintln!("  not complete: {}", spec.dir.display());
    }
    Ok(missing.len())
}

/// Which command, machine and time made the tables.
fn provenance(grid: &Grid, records: &[RunRecord], args: &Args) -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let train: f64 = records.iter().map(|r| r.train_seconds).sum();
    let eval: f64 = records.iter().map(|r| r.eval_seconds).sum();
    let mut flags = vec![format!("--profile {}", grid.profile)];
    flags.push(format!("--envs {}", grid.experiments.join(",")));
    flags.push(format!("--seeds {}", seeds_flag(&grid.seeds)));
    for set in &grid.sets {
        flags.push(format!("--set {set}"));
    }
    if let Some(n) = args.sweep_episodes {
        flags.push(format!("--sweep-episodes {n}"));
    }
    if args.no_sweep {
        flags.push("--no-sweep".into());
    }
    // The seeds that are complete, per experiment (a grid may be only partly run).
    let complete: Vec<String> = grid
        .experiments
        .iter()
        .filter_map(|e| {
            let seeds: Vec<String> =
                records.iter().filter(|r| &r.experiment == e).map(|r| r.seed.to_string()).collect();
            (!seeds.is_empty()).then(|| format!("{e} seeds {}", seeds.join(", ")))
        })
        .collect();
    format!(
        "Made by `cargo xtask reproduce-tables {}` from {} complete runs ({}) on {cores} cores \
         of {cpu}: {:.0} s of training and {:.0} s of evaluation in all (the last invocation of \
         each run). Each cell is the mean ± standard error over training seeds, beside the \
         paper's (5 seeds). The resolved configs are in `configs/`.",
        flags.join(" "),
        records.len(),
        complete.join("; "),
        train,
        eval,
    )
}

#[cfg(test)]
mod tests {
    use super::{parse_seeds, seeds_flag};

    #[test]
    fn seeds_are_a_count_or_a_list() {
        assert_eq!(parse_seeds("3").unwrap(), [0, 1, 2]);
        assert_eq!(parse_seeds("0,3").unwrap(), [0, 3]);
        // One seed as a list, as the grid passes it on to its tasks.
        assert_eq!(parse_seeds("4,").unwrap(), [4]);
        let zero = parse_seeds("0").unwrap_err().to_string();
        assert!(zero.contains("no seeds") && zero.contains("--seeds 0,"), "{zero}");
        assert_eq!(parse_seeds("0,").unwrap(), [0]);
        assert!(parse_seeds("two").unwrap_err().to_string().contains("expected a count"));
        assert!(parse_seeds("1,x").unwrap_err().to_string().contains("a list"));
        for seeds in [vec![0], vec![3], vec![0, 1], vec![2, 5, 7]] {
            assert_eq!(parse_seeds(&seeds_flag(&seeds)).unwrap(), seeds);
        }
    }
}
