//! SSD's evaluation numbers as the paper's tables and figures.
//!
//! Each training run's evaluation gives [`Observation`]s: one number (a [`Metric`]) for one
//! experiment, seed and target value `v`. From them this crate makes
//!
//! - the paper's main tables ([`main_tables`]: Table 1 Maze2D / Multi2D, Table 2 Fetch success,
//!   Table 3 Fetch discounted return, the appendix's Fetch final distance) and its target-value
//!   tables ([`target_value_tables`]), as Markdown ([`Table::to_markdown`]) or LaTeX
//!   ([`Table::to_latex`], booktabs), each of our cells (mean ± standard error over our seeds,
//!   [`Stat`]) beside the paper's SSD value ([`paper_value`]);
//! - a comparison with the paper ([`compare`], [`summary_markdown`]): where ours is above or
//!   below the paper's value beyond the two error bars;
//! - the figures ([`figures`], also re-exported here; PNG and SVG with plotters): score against
//!   the target value, learning curves, and sampled plans drawn in the maze.
//!
//! The paper's numbers ([`paper`]) are reference constants transcribed from its LaTeX, never
//! results of ours.
//!
//! # Example
//!
//! Two seeds of U-Maze beside the paper's 144.6 ± 3.4:
//!
//! ```
//! use ssd_report::{Metric, Observation, Verdict, compare, main_tables};
//!
//! let obs: Vec<Observation> = [(0, 140.0), (1, 150.0)]
//!     .into_iter()
//!     .map(|(seed, value)| Observation {
//!         method: "ssd".into(),
//!         experiment: "maze2d-umaze".into(),
//!         seed,
//!         target_v: 0.2,
//!         main: true,
//!         one_plan: false,
//!         metric: Metric::MazeSingle,
//!         value,
//!     })
//!     .collect();
//! let tables = main_tables(&obs);
//! let table1 = tables.iter().find(|t| t.id == "table1-maze2d").unwrap();
//! let markdown = table1.to_markdown();
//! assert!(markdown.contains("| Maze2D U-Maze (v = 0.2) | 145.0 ± 5.0 (n=2) | 144.6 ± 3.4 |"));
//! assert!(table1.to_latex().contains(r"$145.0 \pm 5.0$"));
//! // 145.0 - 144.6 is within 5.0 + 3.4; the 1-of-3-task average is not compared.
//! let comparisons = compare(&tables);
//! assert_eq!(comparisons.len(), 1);
//! assert_eq!(comparisons[0].verdict, Verdict::Within);
//! ```
#![deny(missing_docs)]

mod compare;
mod error;
pub mod figures;
pub mod paper;
mod stats;
mod tables;

use std::path::Path;

use serde::{Deserialize, Serialize};

pub use compare::{Comparison, Verdict, compare, summary_markdown};
pub use error::ReportError;
pub use figures::{
    Curve, CurvePoint, MazeDrawing, PlanPath, fetch_target_value_figure, learning_curves,
    load_font, maze_plans_comparison, maze_plans_figure, target_value_figure,
};
pub use paper::{
    FETCH_TARGET_VALUES, MAZE_TARGET_VALUES, METHODS, method_label, paper_average,
    paper_method_value, paper_target_v, paper_value,
};
pub use stats::Stat;
pub use tables::{AverageOf, Cell, Row, Table, main_tables, target_value_tables};

/// What an evaluation measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Metric {
    /// Maze2D, the goal fixed by the dataset (Table 1's "Maze2D" rows): D4RL normalised score x100.
    MazeSingle,
    /// Multi2D, a goal sampled every episode (Table 1's "Multi2D" rows): normalised score x100.
    MazeMulti,
    /// Fetch success rate in [0, 1] (Table 2).
    FetchSuccess,
    /// Fetch discounted return (Table 3).
    FetchReturn,
    /// Fetch final distance to the goal (the appendix's table; lower is better).
    FetchFinalDistance,
}

impl Metric {
    /// Every metric, in the paper's order.
    pub const ALL: [Metric; 5] = [
        Metric::MazeSingle,
        Metric::MazeMulti,
        Metric::FetchSuccess,
        Metric::FetchReturn,
        Metric::FetchFinalDistance,
    ];

    /// Whether this is a Maze2D metric (otherwise Fetch).
    pub fn is_maze(self) -> bool {
        matches!(self, Metric::MazeSingle | Metric::MazeMulti)
    }

    /// Whether a smaller value is better (only the final distance).
    pub fn lower_is_better(self) -> bool {
        self == Metric::FetchFinalDistance
    }

    /// The decimals the paper prints for this metric.
    pub fn decimals(self) -> usize {
        match self {
            Metric::MazeSingle | Metric::MazeMulti => 1,
            Metric::FetchSuccess | Metric::FetchReturn => 2,
            Metric::FetchFinalDistance => 3,
        }
    }

    /// What the metric is called in the tables and on the figures' axes.
    pub fn label(self) -> &'static str {
        match self {
            Metric::MazeSingle | Metric::MazeMulti => "Normalised score",
            Metric::FetchSuccess => "Success rate",
            Metric::FetchReturn => "Discounted return",
            Metric::FetchFinalDistance => "Final distance",
        }
    }
}

/// One number from one evaluation of one training run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// The method (see [`paper::METHODS`]): `"ssd"`, or a baseline such as `"diffuser"`.
    /// Observations written before methods existed are SSD's.
    #[serde(default = "ssd_method")]
    pub method: String,
    /// The experiment (a config name): `"maze2d-umaze"`, `"maze2d-medium"`, `"maze2d-large"`,
    /// `"fetch-reach"`, `"fetch-push"`, `"fetch-pick-and-place"` or `"fetch-slide"`.
    pub experiment: String,
    /// The training seed.
    pub seed: u64,
    /// The target value `v` the plans were conditioned on.
    pub target_v: f64,
    /// `true`: the run's main evaluation (the main tables); `false`: a point of a target-value
    /// sweep (the target-value tables and figures).
    pub main: bool,
    /// With `main`: the main evaluation repeated with one plan per replanning, the paper's
    /// protocol, where the main one chooses among several (the main tables show it in a row of
    /// its own beside the main one, so that like is compared with like).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub one_plan: bool,
    /// What was measured.
    pub metric: Metric,
    /// Maze: normalised score x100 (mean over episodes); Fetch: success rate in [0, 1],
    /// discounted return, or final distance.
    pub value: f64,
}

fn ssd_method() -> String {
    "ssd".into()
}

/// Reads observations from a JSON file: either one array of [`Observation`]s or one observation
/// per line (JSON lines; blank lines are skipped).
pub fn read_observations(path: &Path) -> Result<Vec<Observation>, ReportError> {
    let text = std::fs::read_to_string(path).map_err(|source| ReportError::Io {
        what: "reading observations from",
        path: path.to_path_buf(),
        source,
    })?;
    let parse_error = |line, source| ReportError::Parse { path: path.to_path_buf(), line, source };
    if text.trim_start().starts_with('[') {
        return serde_json::from_str(&text).map_err(|e| parse_error(1, e));
    }
    let mut observations = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if !line.trim().is_empty() {
            observations.push(serde_json::from_str(line).map_err(|e| parse_error(i + 1, e))?);
        }
    }
    tracing::debug!(path = %path.display(), n = observations.len(), "read observations");
    Ok(observations)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn observations_read_as_json_lines_or_an_array() {
        let dir = tempfile::tempdir().unwrap();
        let line = concat!(
            r#"{"experiment":"fetch-push","seed":3,"target_v":0.025,"main":true,"#,
            r#""metric":"fetch-final-distance","value":0.03}"#
        );
        let lines = dir.path().join("obs.jsonl");
        std::fs::write(&lines, format!("{line}\n\n{line}\n")).unwrap();
        let obs = read_observations(&lines).unwrap();
        assert_eq!(obs.len(), 2);
        assert_eq!(obs[0].metric, Metric::FetchFinalDistance);
        assert_eq!(obs[0].seed, 3);

        let array = dir.path().join("obs.json");
        std::fs::write(&array, serde_json::to_string(&obs).unwrap()).unwrap();
        assert_eq!(read_observations(&array).unwrap(), obs);

        let bad = dir.path().join("bad.jsonl");
        std::fs::write(&bad, format!("{line}\n{{\"seed\": 1}}\n")).unwrap();
        let err = read_observations(&bad).unwrap_err().to_string();
        assert!(err.contains("bad.jsonl line 2"), "{err}");
    }
}
