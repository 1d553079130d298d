//! One file per subcommand, plus the helpers they share (progress bar, flag parsers).

pub mod baseline;
pub mod data;
pub mod diagnose;
pub mod eval;
pub mod gen_data;
pub mod reproduce;
pub mod train;

use std::path::PathBuf;
use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};
use ssd_train::progress::Progress;

/// The flags that name an experiment and its config (`ssd train`, `ssd diagnose critic-fit`).
#[derive(Debug, Clone, clap::Args)]
pub struct ExperimentArgs {
    /// Experiment name: a file `configs/<name>.toml` (maze2d-umaze, maze2d-medium,
    /// maze2d-large, fetch-reach, fetch-push, fetch-pick-and-place, fetch-slide).
    pub experiment: String,
    /// Use this config file instead of `configs/<experiment>.toml`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Apply the config's `[profiles.<name>]` overrides (the file as written is the quick
    /// profile; `paper` is the paper's model size and iterations, meant for a GPU).
    #[arg(long)]
    pub profile: Option<String>,
    /// Override any field, e.g. `--set train.steps=2000 --set critic.tau=0.05` (applied after
    /// the profile; repeatable).
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub sets: Vec<String>,
}

impl ExperimentArgs {
    /// The resolved config and its file, with `extra` overrides after the flags' own.
    pub fn resolve(
        &self,
        extra: impl IntoIterator<Item = String>,
    ) -> anyhow::Result<(ssd_train::config::ExperimentConfig, PathBuf)> {
        let sets: Vec<String> = self.sets.iter().cloned().chain(extra).collect();
        let file = self.config.as_deref();
        Ok(ssd_train::experiment::resolve(&self.experiment, file, self.profile.as_deref(), &sets)?)
    }
}

/// A `--target-v` flag: a number in (0, 1].
pub fn target_value(s: &str) -> Result<f32, String> {
    let v: f32 = s.parse().map_err(|e| format!("{s:?} is not a number ({e})"))?;
    if v > 0.0 && v <= 1.0 {
        Ok(v)
    } else {
        Err(format!("{s} is outside (0, 1]: a target value is a discounted goal-reaching value"))
    }
}

/// A progress bar over `len` items with rate and ETA, on stderr (hidden when not a terminal).
pub fn progress_bar(len: u64, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(
            "{msg} [{bar:40}] {human_pos}/{human_len} {per_sec} eta {eta}",
        )
        .expect("valid template")
        .progress_chars("=> "),
    );
    bar.set_message(what.to_string());
    bar
}

/// The libraries' long work (dataset generation, training, the grid's runs) as progress bars
/// on stderr, one for each piece of work in turn.
#[derive(Default)]
pub struct Bars(Mutex<Option<ProgressBar>>);

impl Progress for Bars {
    fn begin(&self, what: &str, len: u64, done: u64) {
        let bar = progress_bar(len, what);
        bar.set_position(done);
        if let Some(old) = self.0.lock().expect("not poisoned").replace(bar) {
            old.finish_and_clear();
        }
    }

    fn advance(&self, done: u64, note: Option<String>) {
        if let Some(bar) = &*self.0.lock().expect("not poisoned") {
            bar.set_position(done);
            if let Some(note) = note {
                bar.set_message(note);
            }
        }
    }

    fn end(&self) {
        if let Some(bar) = self.0.lock().expect("not poisoned").take() {
            bar.finish_and_clear();
        }
    }
}
