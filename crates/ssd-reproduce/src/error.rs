//! The error type of `ssd-reproduce`.

use std::path::PathBuf;

use ssd_train::TrainError;
use thiserror::Error;

/// Everything that can go wrong running or collecting the grid.
#[derive(Debug, Error)]
pub enum ReproduceError {
    /// From preparing, training or evaluating a run.
    #[error(transparent)]
    Train(#[from] TrainError),
    /// From drawing a table or a figure.
    #[error(transparent)]
    Report(#[from] ssd_report::ReportError),
    /// A Fetch baseline's run of the grid (trained and evaluated in one go).
    #[error("{run}: {source}")]
    Baseline {
        /// The run folder.
        run: PathBuf,
        /// What went wrong.
        #[source]
        source: ssd_baselines::BaselineError,
    },
    /// The training of one run of the grid.
    #[error("training {run}: {source}")]
    Training {
        /// The run folder.
        run: PathBuf,
        /// What went wrong.
        #[source]
        source: Box<TrainError>,
    },
    /// A file or folder that cannot be read, written or created.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// A file of a run (record, metrics, plans) that does not read as what it should hold.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An experiment of the grid without a config file.
    #[error("{path}: no config for experiment {experiment:?}; the paper's are: {known}")]
    UnknownExperiment {
        /// The experiment.
        experiment: String,
        /// Where its config was looked for.
        path: PathBuf,
        /// The paper's experiments.
        known: String,
    },
    /// A task index outside the grid.
    #[error("task {index} is outside the grid of {runs} runs ({grid})")]
    NoSuchTask {
        /// The index asked for.
        index: usize,
        /// How many runs the grid has.
        runs: usize,
        /// The grid, described.
        grid: String,
    },
    /// A launcher that could not start or watch its tasks (a process, sbatch, squeue).
    #[error("{what}: {message}")]
    Launch {
        /// What was being started.
        what: String,
        /// What went wrong.
        message: String,
    },
    /// A task stopped on request (SIGTERM) between two evaluations.
    #[error(
        "stopped by SIGTERM before the evaluation {before}; the evaluations done are kept: run \
         the task again to go on",
        before = before.display()
    )]
    Stopped {
        /// The evaluation file that was to be written next.
        before: std::path::PathBuf,
    },
    /// A diagnostic of mazes asked of an environment without one.
    #[error(
        "ssd diagnose measures the critic against geodesic distances in a maze; {env} has no \
         maze (its diagnostics are not written yet)"
    )]
    NoMaze {
        /// The environment.
        env: String,
    },
    /// A grid none of whose runs is complete, so that there is nothing to tabulate.
    #[error("no run of the grid ({grid}) is complete: nothing to tabulate")]
    NothingComplete {
        /// The grid, described.
        grid: String,
    },
}

/// `Io` for `path`, for `map_err`.
pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> ReproduceError + '_ {
    move |source| ReproduceError::Io { path: path.to_path_buf(), source }
}
