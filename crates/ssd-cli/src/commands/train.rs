//! `ssd train`: prepare an experiment (config, dataset) and train SSD on it.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use ssd_train::config::ExperimentConfig;
use ssd_train::experiment;
use ssd_train::run::RunDir;

/// Flags of `ssd train`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub experiment: super::ExperimentArgs,
    /// The burn backend, short for `--set train.backend=NAME`: `flex` (CPU, the default),
    /// `ndarray` (CPU), `wgpu` or `cuda` (GPU; build with `cargo build --release -p ssd-cli
    /// --features wgpu` or `--features cuda`).
    #[arg(long, value_name = "NAME")]
    pub backend: Option<String>,
    /// Run name: the run folder is `<runs>/<env>/<name>/` (letters, digits, `.`, `_` and `-`;
    /// no path).
    #[arg(long, default_value = "default", value_parser = run_name)]
    pub name: String,
    /// Folder of the run folders.
    #[arg(long, default_value = "runs")]
    pub runs: PathBuf,
    /// Continue the run from its last checkpoint (with the same config; only `train.steps`, the
    /// `[eval]` and the `[resources]` settings may differ, and an error names any other).
    #[arg(long)]
    pub resume: bool,
    /// Only prepare the dataset, do not train.
    #[arg(long)]
    pub prepare_only: bool,
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let backend = args.backend.iter().map(|b| format!("train.backend={b}"));
    let (config, config_path) = args.experiment.resolve(backend)?;
    if args.prepare_only {
        experiment::prepare_dataset(&config, &config_path, &super::Bars::default())?;
        println!(
            "{}: the dataset is ready at {}",
            args.experiment.experiment,
            config.dataset.path.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    train_and_evaluate(&config, &config_path, (&args.runs, &args.name), args.resume)
}

/// Trains `config` into `<runs>/<env>/<name>/` (continuing it with `resume`), then evaluates it
/// as its config asks: `ssd train`, and the baselines that are SSD with other settings.
pub fn train_and_evaluate(
    config: &ExperimentConfig,
    config_path: &Path,
    (runs, name): (&Path, &str),
    resume: bool,
) -> anyhow::Result<ExitCode> {
    let bars = super::Bars::default();
    let prepared = experiment::prepare_dataset(config, config_path, &bars)?;
    let run = RunDir::create(runs.join(config.env.name()).join(name))?;
    let _writer = run.lock(&std::env::args().collect::<Vec<_>>().join(" "))?;
    let stop = sigterm::catch();
    let summary = experiment::train(config, &prepared, (&run, resume), stop, &bars);
    sigterm::release();
    let summary = summary?;
    println!("{}: {}", config.env.name(), summary.line(run.root()));
    drop(prepared);
    if let Some(reports) = experiment::evaluate_at_end(config, &run)? {
        for line in reports.summaries() {
            println!("{line}");
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// SIGTERM (what Slurm and most schedulers send before they preempt or cancel a job) during
/// training: a flag the training loop checks after each iteration, checkpointing and stopping.
pub(crate) mod sigterm {
    use std::sync::atomic::{AtomicBool, Ordering};

    static TERMINATED: AtomicBool = AtomicBool::new(false);

    extern "C" fn on_signal(_: libc::c_int) {
        // A store to an atomic is async-signal-safe.
        TERMINATED.store(true, Ordering::SeqCst);
    }

    /// Catches SIGTERM from now on; the flag it sets.
    pub fn catch() -> &'static AtomicBool {
        // SAFETY: the handler only stores to an atomic.
        unsafe { libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t) };
        &TERMINATED
    }

    /// SIGTERM ends the program again (after training: evaluations are not resumable).
    pub fn release() {
        // SAFETY: installs the default disposition.
        unsafe { libc::signal(libc::SIGTERM, libc::SIG_DFL) };
    }
}

/// A run name that stays inside the runs folder: a plain name, not a path.
pub(crate) fn run_name(s: &str) -> Result<String, String> {
    let plain = s.chars().all(|c| c.is_ascii_alphanumeric() || "._-".contains(c));
    if s.is_empty() || !plain || s.starts_with('.') {
        return Err(format!(
            "{s:?} is not a run name: use letters, digits, '.', '_' and '-', not starting with \
             '.' (the run folder is <runs>/<env>/<name>/)"
        ));
    }
    Ok(s.to_string())
}
