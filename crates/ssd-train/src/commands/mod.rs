//! One file per subcommand, plus the helpers they share (progress bar, flag parsers).

pub mod data;
pub mod diagnose;
pub mod eval;
pub mod gen_data;
pub mod reproduce;
pub mod train;

use indicatif::{ProgressBar, ProgressStyle};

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
