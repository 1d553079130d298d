//! The error type of `ssd-train`.

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong composing environments, data and training.
#[derive(Debug, Error)]
pub enum TrainError {
    /// From an environment.
    #[error(transparent)]
    Env(#[from] ssd_env::EnvError),
    /// From a dataset.
    #[error(transparent)]
    Data(#[from] ssd_data::DataError),
    /// From the diffusion model.
    #[error(transparent)]
    Model(#[from] ssd_model::ModelError),
    /// From the critic.
    #[error(transparent)]
    Critic(#[from] ssd_critic::CriticError),
    /// From planning or evaluating.
    #[error(transparent)]
    Plan(#[from] ssd_plan::PlanError),
    /// A NaN or infinite loss: the run stops, keeping its last checkpoint.
    #[error("the {what} is {value} at iteration {step}; stopping (the last checkpoint is kept)")]
    NonFinite {
        /// Which loss.
        what: &'static str,
        /// Its value.
        value: f32,
        /// The iteration.
        step: usize,
    },
    /// A run folder or checkpoint that cannot be used.
    #[error("{path}: {message}")]
    Run {
        /// The file or folder.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A run folder that another training writes into.
    #[error(
        "{path} is in use by another training ({holder}); wait for it to end, or train under \
         another --name"
    )]
    RunInUse {
        /// The run folder.
        path: PathBuf,
        /// Who holds it: process id, machine, command line and for how long.
        holder: String,
    },
    /// A dataset that does not fit the spaces of the environment it is to train for.
    #[error("{path} does not fit {env}: {message}")]
    Spaces {
        /// The dataset file.
        path: PathBuf,
        /// The environment.
        env: String,
        /// What does not fit.
        message: String,
    },
    /// A configuration file that cannot be read or does not parse.
    #[error("{path}: {message}")]
    Config {
        /// The file.
        path: PathBuf,
        /// What is wrong (with line and column where the parser knows them).
        message: String,
    },
    /// A file or folder that cannot be read, written or created.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the system said.
        source: std::io::Error,
    },
    /// A file whose environment cannot be told from its attributes or name.
    #[error("{path}: {message}")]
    Undetermined {
        /// The file.
        path: PathBuf,
        /// What could not be told, and how to say it.
        message: String,
    },
    /// An experiment without a config file.
    #[error("no config {path} for experiment {experiment:?}; known experiments: {known}")]
    UnknownExperiment {
        /// The name asked for.
        experiment: String,
        /// Where its config was looked for.
        path: PathBuf,
        /// The experiments whose configs are there.
        known: String,
    },
    /// An experiment's dataset file that exists but cannot be read.
    #[error("the dataset of {config} is unusable; delete it to regenerate it: {source}")]
    UnusableDataset {
        /// The experiment's config.
        config: PathBuf,
        /// Why the file cannot be read.
        source: ssd_data::DataError,
    },
    /// A generated dataset file whose provenance differs from what its config would generate.
    #[error(
        "{path} was generated with {difference}; delete the file to regenerate it, or give \
         dataset.path another file",
        path = path.display()
    )]
    Provenance {
        /// The dataset file.
        path: PathBuf,
        /// Which attribute differs, its value in the file and the config's.
        difference: String,
    },
    /// A training stopped on request (SIGTERM) after checkpointing.
    #[error(
        "stopped by SIGTERM after iteration {step} of {steps}, its checkpoint written in \
         {run}; continue the run with --resume",
        run = run.display()
    )]
    Stopped {
        /// The iteration checkpointed.
        step: usize,
        /// The iterations the config asks for.
        steps: usize,
        /// The run folder.
        run: PathBuf,
    },
}
