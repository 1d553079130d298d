//! `ssd reproduce-tables`: every run the paper's tables need (experiment x training seed),
//! locally or as Slurm job arrays, aggregated into the tables and figures under `results/`.
//!
//! The grid, its tasks, launchers and collection are [`ssd_reproduce`]. Each run is one task:
//! `ssd reproduce-tables <grid flags> --task I` trains run `I` of the grid (resuming its last
//! checkpoint), evaluates it at the config's target value and over the paper's target values,
//! and writes its record. The local launcher starts such tasks as child processes, `--jobs` at
//! once; the Slurm launcher submits them as array tasks. Complete runs are skipped, so every
//! form of the command can be run again after a failure.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, bail};
use ssd_reproduce::launch::SlurmOptions;
use ssd_reproduce::{EXPERIMENTS, Grid, Method, Outcome, Reproduction, reproduce};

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
    /// Methods, comma-separated: `ssd` and the baselines, `iql`, `diffuser`, `diffuser-her`,
    /// `diffuser-am` and `dd` on the Maze2D experiments, `gcsl`, `wgcsl`, `gofar`, `am` and `ddpg` on Fetch (GoFAR's settings; 20
    /// updates in the smoke profile); each gets its column in the tables beside the paper's.
    #[arg(long, value_delimiter = ',', default_value = "ssd")]
    pub methods: Vec<Method>,
    /// Training seeds: a count N (seeds 0 to N-1) or a comma-separated list such as `0,3`, or
    /// `4,` for seed 4 alone (default: 5, as in the paper; 2 with the smoke profile).
    #[arg(long, value_parser = parse_seeds)]
    pub seeds: Option<Seeds>,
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
    /// (repeatable; part of the grid: the runs' saved configs must match on resume; a complete
    /// run whose `[eval]` settings changed is evaluated again from its checkpoint, not retrained).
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

/// Training seeds, as `--seeds` gives them.
#[derive(Debug, Clone)]
pub struct Seeds(Vec<u64>);

fn parse_seeds(s: &str) -> Result<Seeds, String> {
    ssd_reproduce::parse_seeds(s).map(Seeds)
}

pub fn run(args: Args) -> anyhow::Result<ExitCode> {
    let grid = grid(&args)?;
    if let Some(index) = args.task {
        let holder = std::env::args().collect::<Vec<_>>().join(" ");
        let stop = super::train::sigterm::catch();
        ssd_reproduce::task::run_task_at(&grid, index, (&holder, stop), &super::Bars::default())?;
        return Ok(ExitCode::SUCCESS);
    }
    let launcher = match args.launcher {
        Launcher::Local => ssd_reproduce::Launcher::Local { jobs: args.jobs },
        Launcher::Slurm => ssd_reproduce::Launcher::Slurm {
            options: SlurmOptions { partition: args.partition, sbatch_args: args.sbatch_args },
            wait: args.wait,
        },
    };
    let results = args.results.unwrap_or_else(|| Path::new("results").join(&grid.profile));
    let program = std::env::current_exe().context("locating the ssd binary")?;
    let r = Reproduction { grid, launcher, results, collect_only: args.collect, program };
    match reproduce(&r, &super::Bars::default())? {
        Outcome::Complete => Ok(ExitCode::SUCCESS),
        Outcome::Submitted { jobs } => {
            eprintln!(
                "submitted Slurm job(s) {}; when they finish, collect the tables with the same \
                 flags and --collect",
                jobs.join(", ")
            );
            Ok(ExitCode::SUCCESS)
        }
        Outcome::Incomplete { missing } => {
            for dir in &missing {
                eprintln!("  not complete: {}", dir.display());
            }
            eprintln!(
                "{} run(s) of the grid are not complete: their cells are empty",
                missing.len()
            );
            Ok(ExitCode::FAILURE)
        }
    }
}

/// The grid the flags describe.
fn grid(args: &Args) -> anyhow::Result<Grid> {
    if !["smoke", "quick", "paper"].contains(&args.profile.as_str()) {
        bail!("--profile {:?}: expected smoke, quick or paper", args.profile);
    }
    let experiments = if args.envs.is_empty() {
        EXPERIMENTS.iter().map(|s| s.to_string()).collect()
    } else {
        args.envs.clone()
    };
    let default_seeds = if args.profile == "smoke" { 2 } else { 5 };
    Ok(Grid {
        profile: args.profile.clone(),
        experiments,
        methods: args.methods.clone(),
        seeds: args.seeds.clone().map_or_else(|| (0..default_seeds).collect(), |s| s.0),
        configs: args.configs.clone(),
        runs: args.runs.clone(),
        sets: args.sets.clone(),
        sweep_episodes: args.sweep_episodes,
        sweep: !args.no_sweep,
    })
}
