//! `ssd data inspect` and `ssd data verify`, for D4RL-layout (Maze2D) and GoFAR-layout (Fetch)
//! files.

use std::path::PathBuf;
use std::process::ExitCode;

use ssd_train::datasets::{VerifyOptions, inspect_file, verify_file};

/// Flags of `ssd data inspect`.
#[derive(Debug, clap::Args)]
pub struct InspectArgs {
    /// An HDF5 file in D4RL's layout (ours or a released D4RL file) or in GoFAR's Fetch layout
    /// (o, ag, g, u).
    pub file: PathBuf,
}

/// Flags of `ssd data verify`.
#[derive(Debug, clap::Args)]
pub struct VerifyArgs {
    /// A Maze2D HDF5 file with infos/qpos and infos/qvel, or a Fetch file in GoFAR's layout.
    pub file: PathBuf,
    /// The maze or Fetch task [default: from the file's `env` attribute or its name].
    #[arg(long)]
    pub env: Option<String>,
    /// Largest acceptable deviation; the exit status is 1 if any step exceeds it.
    ///
    /// Maze2D: the one-step deviation (simulator set to each recorded state, stepped with its
    /// action, compared with the next recorded state); open-loop drift is reported but not
    /// judged. The default allows for the f32 rounding of stored states: positions then replay
    /// to < 1e-6, and velocities to < 1e-6 except at the rare steps where the rounding moves a
    /// wall contact across its activation margin (up to ~5e-5 in our own files).
    ///
    /// Fetch: the open-loop deviation of the observations and achieved goals (the simulator
    /// reset to each episode's recorded object position and goal, then driven by its recorded
    /// actions), per group (positions, angles compared on the circle, velocities). Our own
    /// files replay to exactly 0; files made by another simulator differ by its rounding, grown
    /// by contacts along the episode, so an episode also passes within the simulator's own
    /// spread: how far a second replay from an object start moved by 1e-6 drifts (large where
    /// contacts make the task chaotic, as in Slide).
    #[arg(long, default_value_t = 1e-4)]
    pub tolerance: f64,
    /// Worker threads [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// How many of the worst segments to list.
    #[arg(long, default_value_t = 5)]
    pub show: usize,
}

pub fn inspect(args: InspectArgs) -> anyhow::Result<ExitCode> {
    print!("{}", inspect_file(&args.file)?);
    Ok(ExitCode::SUCCESS)
}

pub fn verify(args: VerifyArgs) -> anyhow::Result<ExitCode> {
    let VerifyArgs { file, env, tolerance, threads, show } = args;
    let verdict = verify_file(&file, &VerifyOptions { env, tolerance, threads, show })?;
    print!("{}", verdict.text);
    Ok(if verdict.passed { ExitCode::SUCCESS } else { ExitCode::from(1) })
}
