//! The error type of `ssd-report`.

use std::path::PathBuf;

use thiserror::Error;

/// Everything that can go wrong reading observations or writing figures.
#[derive(Debug, Error)]
pub enum ReportError {
    /// No font for the figures' text.
    #[error("no font for the figures: {0}")]
    Font(String),
    /// A figure with nothing to draw; the caller decides whether that matters.
    #[error("no data for the {figure} figure: {reason}")]
    NoData {
        /// Which figure (e.g. `"target-value"`).
        figure: &'static str,
        /// What was missing.
        reason: String,
    },
    /// Reading or writing a file, or creating a folder.
    #[error("{what} {path}: {source}")]
    Io {
        /// What was being done (e.g. `"creating the folder"`).
        what: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// An observations file that is not JSON (an array or one object per line) of
    /// [`Observation`](crate::Observation)s.
    #[error("observations {path} line {line}: {source}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// The line (counted from 1; 1 for a JSON array).
        line: usize,
        /// The JSON error.
        #[source]
        source: serde_json::Error,
    },
    /// plotters failed while drawing or writing a figure.
    #[error("drawing the {figure} figure into {path}: {message}")]
    Plot {
        /// Which figure.
        figure: &'static str,
        /// The PNG or SVG being written.
        path: PathBuf,
        /// plotters' message.
        message: String,
    },
}
