//! Where our values differ from the paper's beyond the error bars.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::tables::fmt_stat;
use crate::{Stat, Table};

/// How our mean stands to the paper's, given both standard errors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// Our mean is larger than the paper's by more than the two standard errors together.
    Above,
    /// Our mean is smaller than the paper's by more than the two standard errors together.
    Below,
    /// The two means are within the sum of the two standard errors.
    Within,
}

impl Verdict {
    /// `Above` or `Below` when `|ours.mean - paper.mean| > ours.stderr + paper.stderr`, otherwise
    /// `Within`.
    pub fn of(ours: &Stat, paper: &Stat) -> Verdict {
        let diff = ours.mean - paper.mean;
        // A paper value printed without an error (a NaN standard error) counts as exact.
        if diff.abs() <= ours.stderr + paper.stderr.max(0.0) {
            Verdict::Within
        } else if diff > 0.0 {
            Verdict::Above
        } else {
            Verdict::Below
        }
    }
}

/// One cell of ours beside the paper's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// The table's id.
    pub table: String,
    /// The row's label.
    pub row: String,
    /// The column's name.
    pub column: String,
    /// Ours.
    pub ours: Stat,
    /// The paper's (`stderr == 0` for its averages, which it prints without error).
    pub paper: Stat,
    /// How ours stands to the paper's.
    pub verdict: Verdict,
    /// Whether smaller is better here (final distance: [`Verdict::Above`] is then worse).
    pub lower_is_better: bool,
    /// The decimals of the table.
    pub decimals: usize,
}

impl Comparison {
    /// Whether ours is better than the paper's beyond the error bars (`Some(false)`: worse,
    /// `None`: within), accounting for [`Comparison::lower_is_better`].
    pub fn better(&self) -> Option<bool> {
        match self.verdict {
            Verdict::Within => None,
            Verdict::Above => Some(!self.lower_is_better),
            Verdict::Below => Some(self.lower_is_better),
        }
    }
}

/// Every cell that has both our value and the paper's, with its [`Verdict`]. Averages over
/// fewer tasks than the paper's are left out (they do not measure the same thing).
pub fn compare(tables: &[Table]) -> Vec<Comparison> {
    let mut out = Vec::new();
    for table in tables {
        for row in &table.rows {
            for (column, cell) in table.columns.iter().zip(&row.cells) {
                if cell.average_of.is_some_and(|a| !a.complete()) {
                    continue;
                }
                if let (Some(ours), Some(paper)) = (cell.ours, cell.paper) {
                    out.push(Comparison {
                        table: table.id.clone(),
                        row: row.label.clone(),
                        column: column.clone(),
                        ours,
                        paper,
                        verdict: Verdict::of(&ours, &paper),
                        lower_is_better: table.lower_is_better,
                        decimals: table.decimals,
                    });
                }
            }
        }
    }
    out
}

/// A Markdown summary of [`compare`]'s result: per table, how many cells are above, within and
/// below the paper's, then a list of the cells beyond the error bars, each saying whether that
/// is better or worse (for final distance lower is better, so above is worse).
pub fn summary_markdown(comparisons: &[Comparison]) -> String {
    let mut out = String::from("## Ours against the paper\n\n");
    out.push_str(
        "A cell is *above* or *below* the paper when the two means differ by more than the sum \
         of the two standard errors, otherwise *within*. For the final distance lower is better, \
         so *above* there is worse. The paper prints its averages without error (taken as 0).\n\n",
    );
    if comparisons.is_empty() {
        out.push_str("No cell has both our value and the paper's.\n");
        return out;
    }
    let mut tables: Vec<&str> = Vec::new();
    for c in comparisons {
        if !tables.contains(&c.table.as_str()) {
            tables.push(&c.table);
        }
    }
    out.push_str("| Table | Cells | Above | Within | Below | Better | Worse |\n");
    out.push_str("|---|---:|---:|---:|---:|---:|---:|\n");
    for table in &tables {
        let of: Vec<&Comparison> = comparisons.iter().filter(|c| c.table == *table).collect();
        let count = |f: &dyn Fn(&Comparison) -> bool| of.iter().filter(|c| f(c)).count();
        let _ = writeln!(
            out,
            "| {table} | {} | {} | {} | {} | {} | {} |",
            of.len(),
            count(&|c| c.verdict == Verdict::Above),
            count(&|c| c.verdict == Verdict::Within),
            count(&|c| c.verdict == Verdict::Below),
            count(&|c| c.better() == Some(true)),
            count(&|c| c.better() == Some(false)),
        );
    }
    let beyond: Vec<&Comparison> =
        comparisons.iter().filter(|c| c.verdict != Verdict::Within).collect();
    out.push_str("\n### Beyond the error bars\n\n");
    if beyond.is_empty() {
        out.push_str("None: every compared cell is within the error bars.\n");
    }
    for c in beyond {
        let side = if c.verdict == Verdict::Above { "above" } else { "below" };
        let quality = match (c.better(), c.lower_is_better) {
            (Some(true), false) => "better",
            (Some(false), false) => "worse",
            (Some(true), true) => "better: lower is better",
            _ => "worse: lower is better",
        };
        let _ = writeln!(
            out,
            "- {} / {} / {}: ours {} (n={}) vs paper {}: **{side}** ({quality})",
            c.table,
            c.row,
            c.column,
            fmt_stat(&c.ours, c.decimals, true),
            c.ours.n,
            fmt_stat(&c.paper, c.decimals, true),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Cell, Metric, Observation, Row, main_tables};

    fn stat(mean: f64, stderr: f64) -> Stat {
        Stat { mean, stderr, n: 3 }
    }

    #[test]
    fn verdicts_use_the_sum_of_the_standard_errors() {
        let paper = stat(10.0, 1.0);
        assert_eq!(Verdict::of(&stat(12.5, 1.0), &paper), Verdict::Above);
        assert_eq!(Verdict::of(&stat(7.5, 1.0), &paper), Verdict::Below);
        assert_eq!(Verdict::of(&stat(11.9, 1.0), &paper), Verdict::Within);
        assert_eq!(Verdict::of(&stat(8.1, 1.0), &paper), Verdict::Within);
        assert_eq!(Verdict::of(&stat(10.0, 0.0), &stat(10.0, 0.0)), Verdict::Within);
        assert_eq!(Verdict::of(&stat(10.1, 0.0), &stat(10.0, 0.0)), Verdict::Above);
    }

    fn one_cell_table(id: &str, lower_is_better: bool, ours: Stat, paper: Stat) -> Table {
        Table {
            id: id.into(),
            title: id.into(),
            columns: vec!["x".into()],
            rows: vec![Row {
                label: "r".into(),
                cells: vec![Cell { ours: Some(ours), paper: Some(paper), average_of: None }],
            }],
            note: String::new(),
            decimals: 2,
            lower_is_better,
        }
    }

    #[test]
    fn compare_only_cells_with_both_values_and_wording_knows_lower_is_better() {
        let tables = [
            one_cell_table("score", false, stat(5.0, 0.1), stat(10.0, 0.1)),
            one_cell_table("distance", true, stat(0.5, 0.01), stat(0.3, 0.01)),
            one_cell_table("same", false, stat(1.0, 0.5), stat(1.2, 0.5)),
        ];
        let c = compare(&tables);
        assert_eq!(
            c.iter().map(|c| c.verdict).collect::<Vec<_>>(),
            [Verdict::Below, Verdict::Above, Verdict::Within]
        );
        assert_eq!(c[0].better(), Some(false));
        assert_eq!(c[1].better(), Some(false));
        let md = summary_markdown(&c);
        assert!(md.contains("| distance | 1 | 1 | 0 | 0 | 0 | 1 |"), "{md}");
        assert!(
            md.contains(
                "distance / r / x: ours 0.50 ± 0.01 (n=3) vs paper 0.30 ± 0.01: **above** \
                 (worse: lower is better)"
            ),
            "{md}"
        );
        assert!(md.contains(
            "score / r / x: ours 5.00 ± 0.10 (n=3) vs paper 10.00 ± 0.10: **below** (worse)"
        ));
        assert!(!md.contains("same / r"));
    }

    #[test]
    fn empty_tables_compare_nothing() {
        let tables = main_tables(&[]);
        assert!(compare(&tables).is_empty());
        assert!(summary_markdown(&[]).contains("No cell has both"));
        // A full set of averages is compared; a partial one is not.
        let obs: Vec<Observation> = crate::paper::MAZE_EXPERIMENTS
            .iter()
            .map(|e| Observation {
                method: "ssd".into(),
                experiment: e.to_string(),
                seed: 0,
                target_v: 0.1,
                main: true,
                one_plan: false,
                metric: Metric::MazeSingle,
                value: 100.0,
            })
            .collect();
        let c = compare(&main_tables(&obs));
        assert_eq!(c.len(), 4);
        let avg = c.iter().find(|c| c.row == "Single-task average").unwrap();
        assert_eq!((avg.paper.mean, avg.paper.stderr), (154.2, 0.0));
        assert_eq!(avg.verdict, Verdict::Below);
    }
}
