//! The launchers: the grid's pending tasks as child processes on this machine, or as Slurm job
//! arrays. Either way a task is a process of its own, started as [`TaskCommand`] says.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use ssd_train::config::ExperimentConfig;
use ssd_train::progress::Progress;

use crate::error::{ReproduceError, io};
use crate::grid::{Grid, RunSpec};

/// How one task of the grid is started as a process: `program args... <index>` (for the `ssd`
/// program: `ssd reproduce-tables <the grid's flags> --task`).
#[derive(Debug, Clone)]
pub struct TaskCommand {
    /// The program.
    pub program: PathBuf,
    /// Its arguments before the task's index.
    pub args: Vec<String>,
}

fn launch_error(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> ReproduceError {
    let what = what.into();
    move |e| ReproduceError::Launch { what, message: e.to_string() }
}

/// Runs the pending tasks as child processes, `jobs` at once (the cores shared among them),
/// each logging to `<run>/reproduce.log`. A failed task does not stop the others; returns the
/// run folders of the failed ones.
pub fn run_local(
    pending: &[RunSpec],
    command: &TaskCommand,
    jobs: usize,
    progress: &dyn Progress,
) -> Result<Vec<PathBuf>, ReproduceError> {
    let jobs = jobs.max(1);
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let threads = (cores / jobs).max(1);
    progress.begin("runs", pending.len() as u64, 0);
    let (mut queue, mut finished) = (pending.iter(), 0);
    let mut running: Vec<(&RunSpec, Child)> = Vec::new();
    let mut failed = Vec::new();
    loop {
        while running.len() < jobs
            && let Some(spec) = queue.next()
        {
            running.push((spec, start_task(spec, command, threads)?));
            progress.advance(finished, Some(format!("runs ({} {})", spec.experiment, spec.name)));
        }
        if running.is_empty() {
            break;
        }
        std::thread::sleep(Duration::from_millis(200));
        let mut i = 0;
        while i < running.len() {
            let Some(status) = running[i].1.try_wait().map_err(launch_error("a task"))? else {
                i += 1;
                continue;
            };
            let (spec, _) = running.swap_remove(i);
            finished += 1;
            progress.advance(finished, None);
            if !status.success() {
                tracing::warn!(
                    "run {} failed ({status}); its log: {}",
                    spec.dir.display(),
                    spec.dir.join("reproduce.log").display()
                );
                failed.push(spec.dir.clone());
            }
        }
    }
    progress.end();
    Ok(failed)
}

/// Starts `spec`'s task on `threads` threads, its output to `<run>/reproduce.log`.
fn start_task(
    spec: &RunSpec,
    command: &TaskCommand,
    threads: usize,
) -> Result<Child, ReproduceError> {
    std::fs::create_dir_all(&spec.dir).map_err(io(&spec.dir))?;
    let log_path = spec.dir.join("reproduce.log");
    let log = std::fs::File::create(&log_path).map_err(io(&log_path))?;
    let out = log.try_clone().map_err(io(&log_path))?;
    Command::new(&command.program)
        .args(&command.args)
        .arg(spec.index.to_string())
        .env("RAYON_NUM_THREADS", threads.to_string())
        .stdout(out)
        .stderr(log)
        .stdin(Stdio::null())
        .spawn()
        .map_err(launch_error(format!("starting {}", command.program.display())))
}

/// Slurm settings beyond each experiment's `[resources]`.
#[derive(Debug, Clone, Default)]
pub struct SlurmOptions {
    /// The partition to submit to (`None`: the cluster's default).
    pub partition: Option<String>,
    /// Extra sbatch flags for every array, e.g. `--account=rl`.
    pub sbatch_args: Vec<String>,
}

/// Writes one Slurm job array per experiment (its resources from the experiment's config, one
/// array task per pending run) under `slurm`, submits each with sbatch from the current folder,
/// and returns the job ids.
pub fn submit_slurm(
    grid: &Grid,
    pending: &[RunSpec],
    command: &TaskCommand,
    options: &SlurmOptions,
    slurm: &Path,
) -> Result<Vec<String>, ReproduceError> {
    let root = std::env::current_dir().map_err(io(Path::new(".")))?;
    let slurm = std::path::absolute(slurm).map_err(io(slurm))?;
    std::fs::create_dir_all(slurm.join("logs")).map_err(io(&slurm))?;
    let mut jobs = Vec::new();
    for experiment in &grid.experiments {
        let tasks: Vec<&RunSpec> = pending.iter().filter(|s| &s.experiment == experiment).collect();
        let Some(first) = tasks.first() else { continue };
        let config = grid.config(first)?;
        let job = SlurmJob { experiment, grid, tasks: &tasks, root: &root, slurm: &slurm };
        let path = slurm.join(format!("{experiment}.sbatch"));
        std::fs::write(&path, job.script(&config, command, options)).map_err(io(&path))?;
        let id = sbatch(&path)?;
        tracing::info!("submitted {} ({} runs) as job {id}", path.display(), tasks.len());
        jobs.push(id);
    }
    Ok(jobs)
}

/// Submits one script; its job id.
fn sbatch(script: &Path) -> Result<String, ReproduceError> {
    let what = format!("sbatch {}", script.display());
    let out = Command::new("sbatch").arg("--parsable").arg(script).output().map_err(|e| {
        ReproduceError::Launch {
            what: what.clone(),
            message: format!("{e} (is Slurm installed and on the PATH?)"),
        }
    })?;
    if !out.status.success() {
        let message = String::from_utf8_lossy(&out.stderr).trim().to_string();
        return Err(ReproduceError::Launch { what: format!("{what} failed"), message });
    }
    Ok(String::from_utf8_lossy(&out.stdout).trim().split(';').next().unwrap_or("").to_string())
}

/// One experiment's job array: its pending tasks, the project folder it runs from and the
/// folder of the job scripts and their logs.
struct SlurmJob<'a> {
    experiment: &'a str,
    grid: &'a Grid,
    tasks: &'a [&'a RunSpec],
    root: &'a Path,
    slurm: &'a Path,
}

impl SlurmJob<'_> {
    /// The job-array script.
    fn script(
        &self,
        config: &ExperimentConfig,
        command: &TaskCommand,
        options: &SlurmOptions,
    ) -> String {
        let r = &config.resources;
        let indices: Vec<String> = self.tasks.iter().map(|s| s.index.to_string()).collect();
        let mut lines = vec![
            "#!/bin/bash".to_string(),
            format!("#SBATCH --job-name=ssd-{}-{}", self.experiment, self.grid.profile),
            format!("#SBATCH --array={}", indices.join(",")),
            format!("#SBATCH --cpus-per-task={}", r.cpus),
            format!("#SBATCH --mem={}G", r.memory_gb),
            format!("#SBATCH --time={}", r.time_minutes),
            format!("#SBATCH --output={}/logs/%x-%a.out", self.slurm.display()),
            // A preempted task gets SIGTERM, checkpoints, and is queued again; it then resumes
            // (every task trains with --resume), its log appended to.
            "#SBATCH --requeue".to_string(),
            "#SBATCH --open-mode=append".to_string(),
        ];
        if r.gpus > 0 {
            lines.push(format!("#SBATCH --gres=gpu:{}", r.gpus));
        }
        if let Some(p) = &options.partition {
            lines.push(format!("#SBATCH --partition={p}"));
        }
        for a in &options.sbatch_args {
            lines.push(format!("#SBATCH {a}"));
        }
        lines.push(String::new());
        lines.push(format!("# Written by `ssd reproduce-tables` ({}).", self.grid.describe()));
        lines.push("set -euo pipefail".into());
        lines.push(format!("cd {}", shell_quote(&self.root.display().to_string())));
        for var in ["LD_LIBRARY_PATH", "MUJOCO_DYNAMIC_LINK_DIR", "SSD_FETCH_ASSETS", "SSD_FONT"] {
            if let Ok(value) = std::env::var(var) {
                lines.push(format!("export {var}={}", shell_quote(&value)));
            }
        }
        lines.push("export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}".into());
        let quoted: Vec<String> = command.args.iter().map(|f| shell_quote(f)).collect();
        lines.push(format!(
            "exec {} {} \"$SLURM_ARRAY_TASK_ID\"",
            shell_quote(&command.program.display().to_string()),
            quoted.join(" ")
        ));
        lines.join("\n") + "\n"
    }
}

fn shell_quote(s: &str) -> String {
    if s.chars().all(|c| c.is_ascii_alphanumeric() || "/._-,=:".contains(c)) {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// Waits until none of `jobs` is queued or running.
pub fn wait_slurm(jobs: &[String]) -> Result<(), ReproduceError> {
    let started = Instant::now();
    loop {
        let out = Command::new("squeue")
            .args(["--noheader", "--format=%i %T", "--jobs", &jobs.join(",")])
            .output()
            .map_err(launch_error("running squeue"))?;
        let text = String::from_utf8_lossy(&out.stdout);
        let left = text.lines().filter(|l| !l.trim().is_empty()).count();
        // squeue fails for job ids it no longer knows: all of them have finished.
        if left == 0 || !out.status.success() {
            tracing::info!(
                "Slurm job(s) {} finished after {:.0} s",
                jobs.join(", "),
                started.elapsed().as_secs_f64()
            );
            return Ok(());
        }
        std::thread::sleep(Duration::from_secs(2));
    }
}
