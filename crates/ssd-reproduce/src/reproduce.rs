//! The whole reproduction in one call: the grid's pending runs launched (locally or on Slurm),
//! then the complete ones collected into tables and figures.

use std::path::{Path, PathBuf};

use ssd_train::progress::Progress;

use crate::collect::collect;
use crate::error::ReproduceError;
use crate::grid::{Grid, Method, seeds_flag};
use crate::launch::{SlurmOptions, TaskCommand, run_local, submit_slurm, wait_slurm};
use crate::task::{is_done, prepare_datasets};

/// Where the runs execute.
#[derive(Debug, Clone)]
pub enum Launcher {
    /// On this machine, `jobs` runs at once.
    Local {
        /// Runs at once (the cores are shared among them).
        jobs: usize,
    },
    /// As Slurm job arrays (one per experiment, one array task per run).
    Slurm {
        /// Partition and extra sbatch flags.
        options: SlurmOptions,
        /// Wait for the arrays to finish, then collect.
        wait: bool,
    },
}

/// A reproduction: the grid, where its runs execute and where its tables go.
#[derive(Debug, Clone)]
pub struct Reproduction {
    /// The runs.
    pub grid: Grid,
    /// Where they execute.
    pub launcher: Launcher,
    /// The folder of the tables and figures.
    pub results: PathBuf,
    /// Only collect the complete runs (after a Slurm submission).
    pub collect_only: bool,
    /// The `ssd` program, whose `reproduce-tables <grid flags> --task I` runs task `I`.
    pub program: PathBuf,
}

/// How a reproduction ended.
#[derive(Debug)]
pub enum Outcome {
    /// Every run of the grid is complete and tabulated.
    Complete,
    /// Slurm arrays were submitted (not waited for): collect once they finish.
    Submitted {
        /// Their job ids.
        jobs: Vec<String>,
    },
    /// The tables were written from the complete runs; these run folders are not complete.
    Incomplete {
        /// The incomplete runs.
        missing: Vec<PathBuf>,
    },
}

/// Runs the pending tasks of `r.grid` (complete runs are skipped) and collects the tables.
pub fn reproduce(r: &Reproduction, progress: &dyn Progress) -> Result<Outcome, ReproduceError> {
    let runs = r.grid.runs()?;
    let restored = crate::keep::restore(&r.grid, &runs, &r.results)?;
    if restored > 0 {
        tracing::info!(
            "reproduce-tables: {restored} complete run(s) restored from {}",
            r.results.join("runs").display()
        );
    }
    if !r.collect_only {
        let pending: Vec<_> = runs
            .iter()
            .filter_map(|spec| {
                is_done(&r.grid, spec).map(|done| (!done).then(|| spec.clone())).transpose()
            })
            .collect::<Result<_, _>>()?;
        tracing::info!(
            "reproduce-tables: {} ({} runs, {} complete, {} to do)",
            r.grid.describe(),
            runs.len(),
            runs.len() - pending.len(),
            pending.len()
        );
        if !pending.is_empty() {
            prepare_datasets(&r.grid, &pending, progress)?;
            let mut args = vec!["reproduce-tables".to_string()];
            args.extend(flags(&r.grid, true)?);
            args.push("--task".into());
            let command = TaskCommand { program: r.program.clone(), args };
            match &r.launcher {
                Launcher::Local { jobs } => {
                    let failed = run_local(&pending, &command, *jobs, progress)?;
                    if !failed.is_empty() {
                        let dirs: Vec<String> =
                            failed.iter().map(|d| d.display().to_string()).collect();
                        tracing::warn!("{} run(s) failed: {}", failed.len(), dirs.join(", "));
                    }
                }
                Launcher::Slurm { options, wait } => {
                    let slurm = r.results.join("slurm");
                    let jobs = submit_slurm(&r.grid, &pending, &command, options, &slurm)?;
                    if !wait {
                        return Ok(Outcome::Submitted { jobs });
                    }
                    wait_slurm(&jobs)?;
                }
            }
        }
    }
    let command = format!("cargo xtask reproduce-tables {}", flags(&r.grid, false)?.join(" "));
    let collected = collect(&r.grid, &runs, &r.results, &command)?;
    Ok(if collected.missing.is_empty() {
        Outcome::Complete
    } else {
        Outcome::Incomplete { missing: collected.missing }
    })
}

/// `grid` as the flags of `ssd reproduce-tables`: with `absolute` folders, what makes a task
/// process see the same grid; without the folders, the command the tables name.
fn flags(grid: &Grid, absolute: bool) -> Result<Vec<String>, ReproduceError> {
    let path = |p: &Path| -> Result<String, ReproduceError> {
        let p = std::path::absolute(p).map_err(crate::error::io(p))?;
        Ok(p.display().to_string())
    };
    let mut flags = vec![
        "--profile".into(),
        grid.profile.clone(),
        "--envs".into(),
        grid.experiments.join(","),
        "--seeds".into(),
        seeds_flag(&grid.seeds),
    ];
    if grid.methods != [Method::Ssd] {
        let methods: Vec<&str> = grid.methods.iter().map(|m| m.name()).collect();
        flags.extend(["--methods".into(), methods.join(",")]);
    }
    if absolute {
        flags.extend([
            "--runs".into(),
            path(&grid.runs)?,
            "--configs".into(),
            path(&grid.configs)?,
        ]);
    }
    for set in &grid.sets {
        flags.extend(["--set".into(), set.clone()]);
    }
    if let Some(n) = grid.sweep_episodes {
        flags.extend(["--sweep-episodes".into(), n.to_string()]);
    }
    if !grid.sweep {
        flags.push("--no-sweep".into());
    }
    Ok(flags)
}
