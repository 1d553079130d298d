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
use std::time::Instant;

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
/// on stderr, one for each piece of work in turn. Where stderr is not a terminal (a log file,
/// a Slurm job) the bar is hidden, and a log line marks each tenth of the work instead.
#[derive(Default)]
pub struct Bars(Mutex<Option<Work>>);

/// One piece of work in progress: its bar, and what its log lines have said so far.
struct Work {
    bar: ProgressBar,
    what: String,
    len: u64,
    /// Units done at `begin` (a resumed run), left out of the rate.
    first: u64,
    start: Instant,
    /// Tenths of the work the log lines have marked.
    tenths: u64,
}

impl Work {
    /// `len` units of `what` begin with `done` of them done, shown by `bar`.
    fn new(bar: ProgressBar, what: &str, len: u64, done: u64) -> Self {
        bar.set_position(done);
        let tenths = (done.min(len) * 10).checked_div(len).unwrap_or(0);
        Work { bar, what: what.to_string(), len, first: done, start: Instant::now(), tenths }
    }

    /// A log line when `done` passes into a new tenth of the work and the bar is hidden.
    fn log(&mut self, done: u64) {
        let tenths = (done.min(self.len) * 10).checked_div(self.len).unwrap_or(0);
        if !self.bar.is_hidden() || tenths <= self.tenths {
            return;
        }
        self.tenths = tenths;
        let secs = self.start.elapsed().as_secs_f64();
        let rate = done.saturating_sub(self.first) as f64 / secs.max(1e-9);
        let left = self.len.saturating_sub(done) as f64 / rate.max(1e-9);
        tracing::info!(
            "{}: {done}/{} ({}%), {rate:.1}/s, {secs:.0} s so far, ~{left:.0} s to go",
            self.what,
            self.len,
            tenths * 10
        );
    }
}

impl Progress for Bars {
    fn begin(&self, what: &str, len: u64, done: u64) {
        let work = Work::new(progress_bar(len, what), what, len, done);
        if let Some(old) = self.0.lock().expect("not poisoned").replace(work) {
            old.bar.finish_and_clear();
        }
    }

    fn advance(&self, done: u64, note: Option<String>) {
        if let Some(work) = &mut *self.0.lock().expect("not poisoned") {
            work.bar.set_position(done);
            if let Some(note) = note {
                work.bar.set_message(note);
            }
            work.log(done);
        }
    }

    fn end(&self) {
        if let Some(work) = self.0.lock().expect("not poisoned").take() {
            work.bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hidden_bars_mark_each_tenth_once_and_resume_where_they_began() {
        let mut work = Work::new(ProgressBar::hidden(), "train", 200, 50);
        assert_eq!(work.tenths, 2, "a resumed run starts at the tenth it had reached");
        work.log(55);
        assert_eq!(work.tenths, 2);
        work.log(61);
        assert_eq!(work.tenths, 3);
        work.log(61);
        work.log(199);
        assert_eq!(work.tenths, 9);
        work.log(250);
        assert_eq!(work.tenths, 10, "counts past the end mark the last tenth");
        let mut empty = Work::new(ProgressBar::hidden(), "nothing", 0, 0);
        empty.log(3);
        assert_eq!(empty.tenths, 0);
    }
}
