//! One file per subcommand, plus the progress-bar helper they share.

pub mod bench;
mod bench_compare;
mod bench_model;
pub mod data;
pub mod diagnose;
pub mod eval;
pub mod gen_data;
pub mod reproduce;
pub mod train;

use indicatif::{ProgressBar, ProgressStyle};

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
