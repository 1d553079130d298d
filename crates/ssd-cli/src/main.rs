//! `ssd`: the command-line program of the SSD workspace. `cargo xtask` builds it in release mode
//! and calls it; it can also be run directly as `target/release/ssd`.
//!
//! `main` only parses flags, sets up logging and maps errors to exit codes; each subcommand lives
//! in its own file under `commands/`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod commands;

/// mimalloc keeps freed tensor buffers for reuse (with purging off, see `main`); glibc's malloc
/// unmaps large ones on free, so every op's output paid page faults and the kernel's zeroing
/// again (16% of a CPU train step, by `perf`).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// `mi_option_purge_delay` of mimalloc 2's `mi_option_e` (not among the sys crate's constants).
const MI_OPTION_PURGE_DELAY: libmimalloc_sys::mi_option_t = 15;

/// SSD (Sub-trajectory Stitching with Diffusion) in Rust: datasets, training and evaluation.
#[derive(Debug, Parser)]
#[command(name = "ssd", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Prepare an experiment (config, dataset), train SSD on it (Algorithm 1) into a run folder,
    /// resumably, and evaluate the result (Maze2D: both protocols; Fetch: its task).
    Train(commands::train::Args),
    /// Plan with a run's newest checkpoint and report its scores: on Maze2D (single-task and
    /// Multi2D) D4RL's normalised score, on Fetch success, discounted return and final distance.
    Eval(commands::eval::Args),
    /// Generate a dataset: `data/<env>.hdf5`, Maze2D by the D4RL procedure in D4RL's layout,
    /// Fetch by GoFAR's (random and scripted-expert episodes) in GoFAR's layout.
    GenData(commands::gen_data::Args),
    /// Inspect or verify dataset files.
    #[command(subcommand)]
    Data(DataCommand),
    /// Reproduce the paper's tables and figures: train every experiment x seed (locally or as
    /// Slurm job arrays; complete runs are skipped), evaluate each at the config's target value
    /// and over the paper's target values, and write tables (Markdown, LaTeX) and figures (PNG,
    /// SVG) under results/<profile>/.
    ReproduceTables(commands::reproduce::Args),
    /// Train and evaluate one of the paper's baselines on our data, in SSD's evaluation loop:
    /// the Fetch methods GCSL, WGCSL, GoFAR, AM and DDPG (`ssd baseline wgcsl fetch-push`), and
    /// on Maze2D IQL, Diffuser, Diffuser-HER, Diffuser-AM and DD (`ssd baseline diffuser
    /// maze2d-umaze`).
    #[command(subcommand)]
    Baseline(commands::baseline::Method),
    /// Why a Maze2D run plans as it does: its critic's value toward the goal per maze cell and
    /// against the geodesic distance (figures under <RUN>/diagnostics/), or the same for a
    /// critic trained alone in minutes under any settings (`critic-fit`).
    #[command(subcommand)]
    Diagnose(commands::diagnose::Command),
}

#[derive(Debug, Subcommand)]
enum DataCommand {
    /// Print keys, shapes, dtypes, attributes, segment counts and statistics of a file.
    Inspect(commands::data::InspectArgs),
    /// Replay a file's recorded actions through our simulator and report the largest deviation:
    /// Maze2D from its recorded states, per segment; Fetch from each episode's recorded object
    /// position and goal, per episode.
    Verify(commands::data::VerifyArgs),
}

fn main() -> ExitCode {
    // Never hand freed memory back to the kernel: a training step frees and reallocates the
    // same tensor sizes thousands of times (purging cost ~45k page faults per benchmark run).
    // SAFETY: sets a plain integer option of the allocator; valid at any time.
    unsafe { libmimalloc_sys::mi_option_set(MI_OPTION_PURGE_DELAY, -1) };
    // Rust ignores SIGPIPE, so a write to a closed pipe (`ssd data inspect FILE | head`) fails and
    // `println!` panics; with the default action the program ends quietly, as `cat` does.
    // SAFETY: installs the default disposition of one signal before any thread is started.
    #[cfg(unix)]
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_target(false)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
    let result = match cli.command {
        Command::Train(args) => commands::train::run(args),
        Command::GenData(args) => commands::gen_data::run(args),
        Command::Data(DataCommand::Inspect(args)) => commands::data::inspect(args),
        Command::Data(DataCommand::Verify(args)) => commands::data::verify(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::ReproduceTables(args) => commands::reproduce::run(args),
        Command::Diagnose(command) => commands::diagnose::run(command),
        Command::Baseline(args) => commands::baseline::run(args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

/// The default dataset path of an environment: `data/<env>.hdf5`.
fn default_dataset_path(env: &str) -> PathBuf {
    PathBuf::from("data").join(format!("{env}.hdf5"))
}
