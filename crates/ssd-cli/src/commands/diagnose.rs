//! `ssd diagnose`: why a run plans badly, measured: how far a Maze2D run's critic's value
//! reaches (`run`), the same for a critic trained alone under any settings (`critic-fit`), and
//! whether a Fetch run's first actions point where the scripted expert's do (`fetch`).

use std::path::PathBuf;
use std::process::ExitCode;

use ssd_reproduce::diagnose::{
    CriticFitOptions, FetchDiagnosis, RunDiagnosis, critic_fit, diagnose_fetch_run, diagnose_run,
};

/// Subcommands of `ssd diagnose`.
#[derive(Debug, clap::Subcommand)]
pub enum Command {
    /// A Maze2D run's newest checkpoint: its critic's value toward the maze's goal per cell and
    /// against the geodesic distance (a figure and a table), and toward every free cell
    /// (Spearman's rank correlation of value and distance, and how many cells the value keeps
    /// falling); then the first plans of both protocols' episodes: how many cross a wall and how
    /// many end nearer the goal (figures of a dozen). Written to <RUN>/diagnostics/.
    Run(RunArgs),
    /// Train a fresh critic alone (Algorithm 1's critic step on the experiment's sampler, no
    /// diffusion model; minutes, where a run takes tens), on Maze2D profiling its value every few
    /// updates (on Fetch its TD loss and mean Q), and write its heads to <OUT>/critic.bpk: the
    /// experiment behind the critic's settings, e.g. `ssd diagnose critic-fit maze2d-large --set
    /// critic.gamma=0.99`; `ssd eval RUN --set eval.critic_heads=<OUT>/critic.bpk` then chooses
    /// the run's plan candidates by it.
    CriticFit(FitArgs),
    /// A Fetch run's newest checkpoint planning along the scripted expert's episodes: the
    /// expert acts, and at each step the run plans from the same state and goal; prints the
    /// cosine of the first planned movement with the expert's (near 1: it steers as the expert
    /// does; near 0: it does not steer) at each target value. Written to
    /// <RUN>/diagnostics/agreement.json.
    Fetch(FetchArgs),
}

/// Flags of `ssd diagnose fetch`.
#[derive(Debug, clap::Args)]
pub struct FetchArgs {
    /// The run folder, e.g. runs/fetch-push/default.
    pub run: PathBuf,
    /// Target values to plan at, comma-separated, each in (0, 1] (default: the config's
    /// `eval.target_v`).
    #[arg(long, value_delimiter = ',', value_parser = super::target_value)]
    pub target_v: Vec<f32>,
    /// Expert episodes per target value.
    #[arg(long, default_value_t = 20)]
    pub episodes: usize,
    /// Plans sampled per step and episode; with more than 1 the cosine of their average
    /// movement is printed too (high where single plans scatter around the expert's action).
    #[arg(long, default_value_t = 1)]
    pub samples: usize,
    /// Seed of the episodes and of the sampling noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A checkpoint of the run by name, e.g. `step-00005000` (default: the newest).
    #[arg(long)]
    pub checkpoint: Option<String>,
    /// Where to write (default: <RUN>/diagnostics).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Flags of `ssd diagnose run`.
#[derive(Debug, clap::Args)]
pub struct RunArgs {
    /// The run folder, e.g. runs/maze2d-large/default.
    pub run: PathBuf,
    /// Dataset states sampled for the profile.
    #[arg(long, default_value_t = 20_000)]
    pub states: usize,
    /// Where to write (default: <RUN>/diagnostics).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Episodes whose first plans are checked against the walls, per protocol.
    #[arg(long, default_value_t = 50)]
    pub plans: usize,
    /// Target value of those plans (default: the config's `eval.target_v`), in (0, 1].
    #[arg(long, value_parser = super::target_value)]
    pub target_v: Option<f32>,
    /// Seed of those episodes and of the sampling noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// A checkpoint of the run by name, e.g. `step-00010000` (default: the newest).
    #[arg(long)]
    pub checkpoint: Option<String>,
}

/// Flags of `ssd diagnose critic-fit`.
#[derive(Debug, clap::Args)]
pub struct FitArgs {
    /// The experiment (Maze2D or Fetch) and its config.
    #[command(flatten)]
    pub experiment: super::ExperimentArgs,
    /// Critic updates (default: the config's train.steps times critic.updates_per_step).
    #[arg(long)]
    pub updates: Option<usize>,
    /// Profile every this many updates.
    #[arg(long, default_value_t = 1000)]
    pub every: usize,
    /// Dataset states sampled for each profile.
    #[arg(long, default_value_t = 8_000)]
    pub states: usize,
    /// Where to write the heads, the final profile and figure (default: runs/<env>/critic-fit).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(command: Command) -> anyhow::Result<ExitCode> {
    let mut say = |line: String| println!("{line}");
    match command {
        Command::Run(a) => {
            let RunArgs { run, states, out, plans, target_v, seed, checkpoint } = a;
            let diagnosis = RunDiagnosis { run, states, out, plans, target_v, seed, checkpoint };
            diagnose_run(&diagnosis, &mut say)?;
        }
        Command::Fetch(a) => {
            let FetchArgs { run, target_v, episodes, samples, seed, checkpoint, out } = a;
            let target_values = target_v;
            let diagnosis =
                FetchDiagnosis { run, checkpoint, target_values, episodes, samples, seed, out };
            diagnose_fetch_run(&diagnosis, &mut say)?;
        }
        Command::CriticFit(a) => {
            let (config, path) = a.experiment.resolve([])?;
            let options = CriticFitOptions {
                updates: a.updates,
                every: a.every,
                states: a.states,
                out: a.out,
            };
            critic_fit((&config, &path), &options, &mut say)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
