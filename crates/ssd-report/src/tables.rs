//! The paper's tables from our observations: ours (mean ± standard error over our seeds) beside
//! the paper's SSD value, as Markdown or LaTeX.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::paper::{
    FETCH_EXPERIMENTS, FETCH_TARGET_VALUES, MAZE_EXPERIMENTS, MAZE_TARGET_VALUES, METHODS,
    PAPER_SEEDS, experiment_label, method_label, paper_method_average, paper_method_value,
    paper_target_v, paper_value, same_target_v,
};
use crate::{Metric, Observation, Stat};

/// One of the paper's tables with our values beside its own.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Table {
    /// A stable name, e.g. `"table1-maze2d"` (the LaTeX label).
    pub id: String,
    /// The title (the LaTeX caption), naming the paper's table.
    pub title: String,
    /// The value columns (each rendered as "ours" and "paper" beside each other).
    pub columns: Vec<String>,
    /// The rows, in the paper's order.
    pub rows: Vec<Row>,
    /// How to read the table (printed below it).
    pub note: String,
    /// The decimals shown (the paper's).
    pub decimals: usize,
    /// Whether smaller values are better (final distance).
    pub lower_is_better: bool,
}

/// One row of a [`Table`]: a task, or an average over tasks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// The row's name, with the target value `v` of our evaluation where it is one per row.
    pub label: String,
    /// One cell per [`Table::columns`] entry.
    pub cells: Vec<Cell>,
}

/// Our value beside the paper's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cell {
    /// Ours, over our training seeds; `None` when we have no observation.
    pub ours: Option<Stat>,
    /// The paper's SSD value (`n` = its 5 seeds); `None` when the paper has none.
    pub paper: Option<Stat>,
    /// For an average over tasks: how many tasks ours covers. The paper prints its averages
    /// without an error, so [`Cell::paper`] then has `stderr == 0`.
    pub average_of: Option<AverageOf>,
}

/// How many of an average's tasks we have.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct AverageOf {
    /// The tasks with a value of ours in this column.
    pub present: usize,
    /// The tasks the paper's average is over.
    pub total: usize,
}

impl AverageOf {
    /// Whether ours covers every task of the paper's average.
    pub fn complete(self) -> bool {
        self.present == self.total
    }
}

/// A block of rows: one metric over a set of experiments, then their average.
struct Group {
    /// The prefix of each row label (`"Maze2D"`, `"Multi2D"`, or empty for Fetch).
    name: &'static str,
    metric: Metric,
    experiments: &'static [&'static str],
    average: &'static str,
}

const MAZE_SINGLE: Group = Group {
    name: "Maze2D",
    metric: Metric::MazeSingle,
    experiments: &MAZE_EXPERIMENTS,
    average: "Single-task average",
};

const MAZE_MULTI: Group = Group {
    name: "Multi2D",
    metric: Metric::MazeMulti,
    experiments: &MAZE_EXPERIMENTS,
    average: "Multi-task average",
};

const fn fetch(metric: Metric) -> Group {
    Group { name: "", metric, experiments: &FETCH_EXPERIMENTS, average: "Average" }
}

const OURS_NOTE: &str = "Ours: mean ± standard error over our training seeds (n seeds); paper: \
    SSD's mean ± standard error over its 5 seeds.";

const AVERAGE_NOTE: &str = "Averages: ours is the mean over the tasks we have (the count is \
    given when some are missing; such averages are not compared), its ± the propagated standard \
    error sqrt(sum se²)/k.";

/// The paper's main tables: Table 1 (Maze2D and Multi2D, with the single- and multi-task
/// averages), Table 2 (Fetch success), Table 3 (Fetch discounted return) and the appendix's Fetch
/// final distance. Only `main == true` observations are used.
///
/// Each row shows ours beside the paper's SSD value; its label names the target `v` of our
/// evaluation (and the paper's `v` where it differs, or where we have no value).
pub fn main_tables(obs: &[Observation]) -> Vec<Table> {
    warn_unplaced(obs);
    let main: Vec<&Observation> = obs.iter().filter(|o| o.main).collect();
    let note = |extra: &str| {
        format!(
            "{OURS_NOTE} v: the target value of our main evaluation (the paper's, from its \
             tab:hyperparam, where it differs or we have no value). {AVERAGE_NOTE} The paper \
             prints its averages without error. A row marked \"one plan\" repeats the main \
             evaluation above it by the paper's protocol, one plan per replanning (on Fetch a new \
             plan every step), where ours chooses among several or replans less often; the \
             averages are of the main rows.{extra}"
        )
    };
    vec![
        main_table(
            "table1-maze2d",
            "Table 1 (paper: tab:maze): Maze2D and Multi2D normalised score (x100)",
            &[MAZE_SINGLE, MAZE_MULTI],
            &main,
            note(" Maze2D: the goal of the dataset; Multi2D: a goal sampled every episode."),
        ),
        main_table(
            "table2-fetch-success",
            "Table 2 (paper: tab:fetch_sr): Fetch success rate",
            &[fetch(Metric::FetchSuccess)],
            &main,
            note(""),
        ),
        main_table(
            "table3-fetch-return",
            "Table 3 (paper: tab:fetch_dr): Fetch discounted return",
            &[fetch(Metric::FetchReturn)],
            &main,
            note(""),
        ),
        main_table(
            "table-fetch-final-distance",
            "Appendix (paper: tab:fetch_fd_appx): Fetch final distance (lower is better)",
            &[fetch(Metric::FetchFinalDistance)],
            &main,
            note(" Lower is better."),
        ),
    ]
}

/// The paper's target-value tables: Maze2D and Multi2D over [`MAZE_TARGET_VALUES`]
/// (`tab:maze_ablation`), and Fetch success, final distance and discounted return over
/// [`FETCH_TARGET_VALUES`] (`tab:fetch_ablation_sr`, `_fd`, `_dr`). Only `main == false`
/// observations are used; their `v` is matched to a column with a relative tolerance of 1e-6.
pub fn target_value_tables(obs: &[Observation]) -> Vec<Table> {
    warn_unplaced(obs);
    let sweep: Vec<&Observation> = obs.iter().filter(|o| !o.main && o.method == "ssd").collect();
    for o in &sweep {
        let grid: &[f64] =
            if o.metric.is_maze() { &MAZE_TARGET_VALUES } else { &FETCH_TARGET_VALUES };
        if !grid.iter().any(|&v| same_target_v(v, o.target_v)) {
            tracing::warn!(
                experiment = %o.experiment,
                seed = o.seed,
                v = o.target_v,
                "target value is not a column of the paper's target-value table; left out"
            );
        }
    }
    let note = |extra: &str| {
        format!(
            "{OURS_NOTE} Columns: the target value v the plans were conditioned on. \
             {AVERAGE_NOTE} The paper prints no averages for this table.{extra}"
        )
    };
    vec![
        sweep_table(
            "table-maze2d-target-value",
            "Paper tab:maze_ablation: Maze2D and Multi2D normalised score (x100) across target \
             values",
            &[MAZE_SINGLE, MAZE_MULTI],
            &MAZE_TARGET_VALUES,
            &sweep,
            note(""),
        ),
        sweep_table(
            "table-fetch-success-target-value",
            "Paper tab:fetch_ablation_sr: Fetch success rate across target values",
            &[fetch(Metric::FetchSuccess)],
            &FETCH_TARGET_VALUES,
            &sweep,
            note(""),
        ),
        sweep_table(
            "table-fetch-final-distance-target-value",
            "Paper tab:fetch_ablation_fd: Fetch final distance across target values (lower is \
             better)",
            &[fetch(Metric::FetchFinalDistance)],
            &FETCH_TARGET_VALUES,
            &sweep,
            note(" Lower is better."),
        ),
        sweep_table(
            "table-fetch-return-target-value",
            "Paper tab:fetch_ablation_dr: Fetch discounted return across target values",
            &[fetch(Metric::FetchReturn)],
            &FETCH_TARGET_VALUES,
            &sweep,
            note(""),
        ),
    ]
}

fn main_table(
    id: &str,
    title: &str,
    groups: &[Group],
    obs: &[&Observation],
    note: String,
) -> Table {
    let metric = groups[0].metric;
    let methods = methods_of(obs, groups);
    let mut rows = Vec::new();
    for group in groups {
        let mut columns: Vec<Vec<Cell>> = vec![Vec::new(); methods.len()];
        for &experiment in group.experiments {
            let of = |method: &str, one_plan: bool| {
                ours(obs, experiment, group.metric, |o| {
                    o.method == method && o.one_plan == one_plan
                })
            };
            let label =
                row_label(group, experiment, &of("ssd", false).1, paper_target_v(experiment));
            let cells: Vec<Cell> = methods
                .iter()
                .map(|m| Cell {
                    ours: of(m, false).0,
                    paper: paper_method_value(m, experiment, group.metric),
                    average_of: None,
                })
                .collect();
            columns.iter_mut().zip(&cells).for_each(|(column, cell)| column.push(*cell));
            rows.push(Row { label: label.clone(), cells: cells.clone() });
            let one_plan: Vec<Option<Stat>> = methods.iter().map(|m| of(m, true).0).collect();
            if one_plan.iter().any(Option::is_some) {
                let cells = cells.iter().zip(one_plan).map(|(c, ours)| Cell { ours, ..*c });
                rows.push(Row { label: format!("{label}, one plan"), cells: cells.collect() });
            }
        }
        let averages = methods.iter().zip(&columns).map(|(m, cells)| {
            let paper = paper_method_average(m, group.metric).map(|mean| Stat {
                mean,
                stderr: 0.0,
                n: PAPER_SEEDS,
            });
            average(cells, paper)
        });
        rows.push(Row { label: group.average.to_string(), cells: averages.collect() });
    }
    Table {
        id: id.to_string(),
        title: title.to_string(),
        columns: match methods[..] {
            [_] => vec![metric.label().to_string()],
            _ => methods.iter().map(|m| method_label(m).unwrap_or(m).to_string()).collect(),
        },
        rows,
        note,
        decimals: metric.decimals(),
        lower_is_better: metric.lower_is_better(),
    }
}

/// The methods with a column in a table of `groups`: SSD always, then each baseline with an
/// observation of the tables' experiments and metrics, in [`METHODS`] order.
fn methods_of(obs: &[&Observation], groups: &[Group]) -> Vec<&'static str> {
    let placed = |o: &&&Observation, m: &str| {
        o.method == m
            && groups
                .iter()
                .any(|g| g.metric == o.metric && g.experiments.contains(&&*o.experiment))
    };
    METHODS.into_iter().filter(|m| *m == "ssd" || obs.iter().any(|o| placed(&o, m))).collect()
}

fn sweep_table(
    id: &str,
    title: &str,
    groups: &[Group],
    grid: &[f64],
    obs: &[&Observation],
    note: String,
) -> Table {
    let metric = groups[0].metric;
    let mut rows = Vec::new();
    for group in groups {
        let mut columns: Vec<Vec<Cell>> = vec![Vec::new(); grid.len()];
        for &experiment in group.experiments {
            let cells: Vec<Cell> = grid
                .iter()
                .map(|&v| Cell {
                    ours: ours(obs, experiment, group.metric, |o| same_target_v(o.target_v, v)).0,
                    paper: paper_value(experiment, group.metric, Some(v)),
                    average_of: None,
                })
                .collect();
            for (column, cell) in columns.iter_mut().zip(&cells) {
                column.push(*cell);
            }
            rows.push(Row { label: row_label(group, experiment, &[], None), cells });
        }
        let cells = columns.iter().map(|column| average(column, None)).collect();
        rows.push(Row { label: group.average.to_string(), cells });
    }
    Table {
        id: id.to_string(),
        title: title.to_string(),
        columns: grid.iter().map(|&v| format!("v = {}", fmt_v(v))).collect(),
        rows,
        note,
        decimals: metric.decimals(),
        lower_is_better: metric.lower_is_better(),
    }
}

/// The average cell over a group's task cells: ours over the tasks present.
fn average(tasks: &[Cell], paper: Option<Stat>) -> Cell {
    let present: Vec<Stat> = tasks.iter().filter_map(|c| c.ours).collect();
    Cell {
        ours: Stat::mean_of(&present),
        paper,
        average_of: Some(AverageOf { present: present.len(), total: tasks.len() }),
    }
}

/// Our statistic over seeds for one experiment and metric among `obs` (those `select` keeps), and
/// the distinct target values behind it. Non-finite values are skipped; several values of one
/// seed are averaged first, so that `n` counts seeds.
pub(crate) fn ours(
    obs: &[&Observation],
    experiment: &str,
    metric: Metric,
    select: impl Fn(&Observation) -> bool,
) -> (Option<Stat>, Vec<f64>) {
    let mut by_seed: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
    let mut vs: Vec<f64> = Vec::new();
    for o in obs.iter().filter(|o| o.experiment == experiment && o.metric == metric && select(o)) {
        if !o.value.is_finite() {
            tracing::warn!(
                experiment,
                seed = o.seed,
                ?metric,
                value = o.value,
                "non-finite value skipped"
            );
            continue;
        }
        by_seed.entry(o.seed).or_default().push(o.value);
        if !vs.iter().any(|&v| same_target_v(v, o.target_v)) {
            vs.push(o.target_v);
        }
    }
    let per_seed: Vec<f64> = by_seed
        .iter()
        .map(|(seed, values)| {
            if values.len() > 1 {
                tracing::warn!(
                    experiment,
                    seed,
                    ?metric,
                    n = values.len(),
                    "several values for one seed; their mean counts once"
                );
            }
            values.iter().sum::<f64>() / values.len() as f64
        })
        .collect();
    vs.sort_by(f64::total_cmp);
    (Stat::of(&per_seed), vs)
}

/// Observations that no table has a place for (an unknown experiment, or a Maze metric of a
/// Fetch experiment and the other way round).
fn warn_unplaced(obs: &[Observation]) {
    for o in obs {
        let maze = MAZE_EXPERIMENTS.contains(&o.experiment.as_str());
        let fetch = FETCH_EXPERIMENTS.contains(&o.experiment.as_str());
        if !METHODS.contains(&o.method.as_str()) {
            tracing::warn!(method = %o.method, seed = o.seed, "observation of an unknown method; left out");
        } else if !(maze && o.metric.is_maze() || fetch && !o.metric.is_maze()) {
            tracing::warn!(
                experiment = %o.experiment,
                metric = ?o.metric,
                seed = o.seed,
                "observation fits no table of the paper; left out"
            );
        }
    }
}

fn row_label(group: &Group, experiment: &str, ours_vs: &[f64], paper_v: Option<f64>) -> String {
    let task = experiment_label(experiment).unwrap_or(experiment);
    let base =
        if group.name.is_empty() { task.to_string() } else { format!("{} {task}", group.name) };
    let paper = paper_v.map(|v| format!("paper v = {}", fmt_v(v)));
    let list = |vs: &[f64]| vs.iter().map(|&v| fmt_v(v)).collect::<Vec<_>>().join(", ");
    let suffix = match (ours_vs, paper_v) {
        ([], None) => None,
        ([], Some(_)) => paper,
        ([v], Some(p)) if same_target_v(*v, p) => Some(format!("v = {}", fmt_v(*v))),
        ([v], _) => Some(format!(
            "v = {}{}",
            fmt_v(*v),
            paper.map(|p| format!("; {p}")).unwrap_or_default()
        )),
        (vs, _) => Some(format!(
            "v = {} across seeds{}",
            list(vs),
            paper.map(|p| format!("; {p}")).unwrap_or_default()
        )),
    };
    match suffix {
        Some(s) => format!("{base} ({s})"),
        None => base,
    }
}

/// A target value as the paper writes it (`0.0125`, `0.2`, `1.0`).
pub(crate) fn fmt_v(v: f64) -> String {
    if v.fract() == 0.0 { format!("{v:.1}") } else { format!("{v}") }
}

/// `mean ± se` with `decimals` digits; `mean` alone when `with_error` is false.
pub(crate) fn fmt_stat(s: &Stat, decimals: usize, with_error: bool) -> String {
    if with_error {
        format!("{:.d$} ± {:.d$}", s.mean, s.stderr, d = decimals)
    } else {
        format!("{:.d$}", s.mean, d = decimals)
    }
}

impl Cell {
    fn ours_text(&self, decimals: usize) -> Option<String> {
        let s = self.ours?;
        let tasks = match self.average_of {
            Some(a) if !a.complete() => format!("; {} of {} tasks", a.present, a.total),
            _ => String::new(),
        };
        Some(format!("{} (n={}{tasks})", fmt_stat(&s, decimals, true), s.n))
    }

    fn paper_text(&self, decimals: usize) -> Option<String> {
        // The paper prints averages, and a few baselines (IQL), without an error.
        self.paper
            .map(|p| fmt_stat(&p, decimals, self.average_of.is_none() && p.stderr.is_finite()))
    }
}

impl Row {
    fn is_average(&self) -> bool {
        self.cells.iter().any(|c| c.average_of.is_some())
    }
}

impl Table {
    /// The table as GitHub Markdown: a heading (the title), one "ours" and one "paper" column per
    /// value column, missing values as "–", and the note below.
    pub fn to_markdown(&self) -> String {
        let escape = |s: &str| s.replace('|', "\\|");
        let mut out = format!("### {}\n\n| Environment |", escape(&self.title));
        for c in &self.columns {
            let c = escape(c);
            let _ = write!(out, " {c}: ours | {c}: paper |");
        }
        out.push_str("\n|---|");
        out.push_str(&"---:|---:|".repeat(self.columns.len()));
        out.push('\n');
        for row in &self.rows {
            let _ = write!(out, "| {} |", escape(&row.label));
            for cell in &row.cells {
                let ours = cell.ours_text(self.decimals).unwrap_or_else(|| "–".into());
                let paper = cell.paper_text(self.decimals).unwrap_or_else(|| "–".into());
                let _ = write!(out, " {ours} | {paper} |");
            }
            out.push('\n');
        }
        let _ = writeln!(out, "\n{}", escape(&self.note));
        out
    }

    /// The table as LaTeX: a booktabs `tabular` inside a `table` environment with the title as
    /// caption and the id as label; missing values as "--". Needs `\usepackage{booktabs}`.
    pub fn to_latex(&self) -> String {
        let d = self.decimals;
        let k = self.columns.len();
        let mut out = String::from("\\begin{table}[ht]\n\\centering\n");
        out.push_str(if k > 2 {
            "\\scriptsize\n\\setlength{\\tabcolsep}{3pt}\n"
        } else {
            "\\small\n"
        });
        let _ = writeln!(out, "\\begin{{tabular}}{{l{}}}", "rr".repeat(k));
        out.push_str("\\toprule\nEnvironment");
        for c in &self.columns {
            let _ = write!(out, " & \\multicolumn{{2}}{{c}}{{{}}}", latex_escape(c));
        }
        out.push_str(" \\\\\n");
        let rules: Vec<String> =
            (0..k).map(|j| format!("\\cmidrule(lr){{{}-{}}}", 2 + 2 * j, 3 + 2 * j)).collect();
        let _ = writeln!(out, "{}", rules.join(" "));
        out.push_str(&" & ours & paper".repeat(k));
        out.push_str(" \\\\\n\\midrule\n");
        for (i, row) in self.rows.iter().enumerate() {
            if row.is_average() && i > 0 {
                out.push_str("\\midrule\n");
            }
            out.push_str(&latex_escape(&row.label));
            for cell in &row.cells {
                let ours = match cell.ours {
                    Some(s) => {
                        let tasks = match cell.average_of {
                            Some(a) if !a.complete() => {
                                format!("; {} of {} tasks", a.present, a.total)
                            }
                            _ => String::new(),
                        };
                        format!(
                            "${:.d$} \\pm {:.d$}$ {{\\tiny($n{{=}}{}${tasks})}}",
                            s.mean, s.stderr, s.n
                        )
                    }
                    None => "--".into(),
                };
                let paper = match cell.paper {
                    Some(p) if cell.average_of.is_none() && p.stderr.is_finite() => {
                        format!("${:.d$} \\pm {:.d$}$", p.mean, p.stderr)
                    }
                    Some(p) => format!("${:.d$}$", p.mean),
                    None => "--".into(),
                };
                let _ = write!(out, " & {ours} & {paper}");
            }
            out.push_str(" \\\\\n");
            if row.is_average() && i + 1 < self.rows.len() {
                out.push_str("\\midrule\n");
            }
        }
        out.push_str("\\bottomrule\n\\end{tabular}\n");
        let _ = writeln!(out, "\\par\\smallskip{{\\footnotesize {}}}", latex_escape(&self.note));
        let _ = writeln!(out, "\\caption{{{}}}", latex_escape(&self.title));
        let _ = writeln!(out, "\\label{{{}}}\n\\end{{table}}", self.id);
        out
    }
}

/// Text for LaTeX: its special characters escaped, and ±, ², – as math or dashes.
fn latex_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '\\' => out.push_str("\\textbackslash{}"),
            '&' | '%' | '$' | '#' | '_' | '{' | '}' => {
                out.push('\\');
                out.push(c);
            }
            '~' => out.push_str("\\textasciitilde{}"),
            '^' => out.push_str("\\textasciicircum{}"),
            '±' => out.push_str("$\\pm$"),
            '²' => out.push_str("$^2$"),
            '–' => out.push_str("--"),
            _ => out.push(c),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(
        experiment: &str,
        metric: Metric,
        seed: u64,
        v: f64,
        main: bool,
        value: f64,
    ) -> Observation {
        Observation {
            method: "ssd".into(),
            experiment: experiment.into(),
            seed,
            target_v: v,
            main,
            one_plan: false,
            metric,
            value,
        }
    }

    fn table<'a>(tables: &'a [Table], id: &str) -> &'a Table {
        tables.iter().find(|t| t.id == id).unwrap()
    }

    #[test]
    fn a_baselines_observations_get_a_column_of_their_own_beside_its_paper_numbers() {
        let diffuser = |seed, value| Observation {
            method: "diffuser".into(),
            ..obs("maze2d-umaze", Metric::MazeSingle, seed, 1.0, true, value)
        };
        let iql = Observation {
            method: "iql".into(),
            ..obs("maze2d-umaze", Metric::MazeSingle, 0, 1.0, true, 50.0)
        };
        let o = [
            obs("maze2d-umaze", Metric::MazeSingle, 0, 1.0, true, 120.0),
            diffuser(0, 90.0),
            diffuser(1, 110.0),
            iql,
        ];
        let tables = main_tables(&o);
        let t = table(&tables, "table1-maze2d");
        assert_eq!(t.columns, ["SSD", "IQL", "Diffuser"]);
        let md = t.to_markdown();
        // The paper prints IQL's values without an error.
        let row = "| Maze2D U-Maze (v = 1.0; paper v = 0.2) | 120.0 ± 0.0 (n=1) | 144.6 ± 3.4 | \
                   50.0 ± 0.0 (n=1) | 47.4 | 100.0 ± 10.0 (n=2) | 113.9 ± 1.8 |";
        assert!(md.contains(row), "{md}");
        let tex = t.to_latex();
        assert!(tex.contains("& $47.4$ &") && !tex.contains("NaN"), "{tex}");
        assert!(md.contains("| 119.5 |"), "Diffuser's printed average: {md}");
        // Fetch's tables have no Diffuser column; SSD alone keeps the metric's name.
        assert_eq!(table(&tables, "table2-fetch-success").columns, ["Success rate"]);
    }

    #[test]
    fn a_one_plan_repeat_gets_its_own_row_beside_the_main_one_and_not_in_the_average() {
        let one_plan = |seed, value| Observation {
            one_plan: true,
            ..obs("maze2d-umaze", Metric::MazeSingle, seed, 1.0, true, value)
        };
        let o = [
            obs("maze2d-umaze", Metric::MazeSingle, 0, 1.0, true, 120.0),
            obs("maze2d-umaze", Metric::MazeSingle, 1, 1.0, true, 100.0),
            one_plan(0, 60.0),
            one_plan(1, 40.0),
        ];
        let tables = main_tables(&o);
        let md = table(&tables, "table1-maze2d").to_markdown();
        assert!(
            md.contains("| Maze2D U-Maze (v = 1.0; paper v = 0.2) | 110.0 ± 10.0 (n=2) |"),
            "{md}"
        );
        assert!(
            md.contains("| Maze2D U-Maze (v = 1.0; paper v = 0.2), one plan | 50.0 ± 10.0 (n=2) |"),
            "{md}"
        );
        let average = md.lines().find(|l| l.starts_with("| Single-task average")).unwrap();
        assert!(average.contains("110.0"), "the average is of the main rows: {md}");
    }

    #[test]
    fn two_seeds_give_mean_and_standard_error_in_markdown_and_latex() {
        let o = [
            obs("maze2d-large", Metric::MazeMulti, 0, 0.1, true, 180.0),
            obs("maze2d-large", Metric::MazeMulti, 1, 0.1, true, 190.0),
            // A sweep point: not in the main tables.
            obs("maze2d-large", Metric::MazeMulti, 1, 0.4, false, 10.0),
        ];
        let tables = main_tables(&o);
        let t = table(&tables, "table1-maze2d");
        let md = t.to_markdown();
        // mean 185, s = sqrt(50), se = s / sqrt(2) = 5.
        assert!(
            md.contains("| Multi2D Large (v = 0.1) | 185.0 ± 5.0 (n=2) | 192.9 ± 8.5 |"),
            "{md}"
        );
        let tex = t.to_latex();
        assert!(
            tex.contains(
                r"Multi2D Large (v = 0.1) & $185.0 \pm 5.0$ {\tiny($n{=}2$)} & $192.9 \pm 8.5$ \\"
            ),
            "{tex}"
        );
        assert!(
            tex.contains(r"\caption{Table 1 (paper: tab:maze)")
                && tex.contains(r"\label{table1-maze2d}")
        );
        assert!(tex.contains(r"\toprule") && tex.contains(r"\bottomrule"));
    }

    #[test]
    fn missing_cells_are_dashes() {
        let tables = main_tables(&[]);
        let t = table(&tables, "table2-fetch-success");
        assert!(
            t.to_markdown().contains("| FetchPush (paper v = 0.025) | – | 0.97 ± 0.02 |"),
            "{}",
            t.to_markdown()
        );
        assert!(t.to_latex().contains(r"FetchPush (paper v = 0.025) & -- & $0.97 \pm 0.02$ \\"));
        // The paper's average has no error; ours is missing.
        assert!(t.to_markdown().contains("| Average | – | 0.74 |"));
        let sweep = target_value_tables(&[]);
        let t = table(&sweep, "table-maze2d-target-value");
        assert!(t.to_markdown().contains("| Single-task average | – | – |"));
    }

    #[test]
    fn averages_are_over_the_tasks_present() {
        let o = [
            obs("fetch-reach", Metric::FetchSuccess, 0, 1.0, true, 1.0),
            obs("fetch-push", Metric::FetchSuccess, 0, 0.1, true, 0.5),
            obs("fetch-push", Metric::FetchSuccess, 1, 0.2, true, 0.7),
        ];
        let tables = main_tables(&o);
        let t = table(&tables, "table2-fetch-success");
        let avg = t.rows.iter().find(|r| r.label == "Average").unwrap().cells[0];
        assert_eq!(avg.average_of, Some(AverageOf { present: 2, total: 4 }));
        let ours = avg.ours.unwrap();
        assert!((ours.mean - 0.8).abs() < 1e-12 && ours.n == 1);
        let md = t.to_markdown();
        assert!(md.contains("(n=1; 2 of 4 tasks)"), "{md}");
        // Mixed and non-paper target values are named in the label.
        assert!(md.contains("| FetchPush (v = 0.1, 0.2 across seeds; paper v = 0.025) |"), "{md}");
        assert!(md.contains("| FetchReach (v = 1.0) |"), "{md}");
    }

    #[test]
    fn sweep_tables_match_target_values_with_a_tolerance() {
        let o = [
            obs("fetch-push", Metric::FetchSuccess, 0, 0.4 * (1.0 + 1e-9), false, 0.9),
            obs("fetch-push", Metric::FetchSuccess, 1, 0.4, false, 1.0),
            obs("fetch-push", Metric::FetchSuccess, 2, 0.41, false, 0.0), // no column
            obs("fetch-push", Metric::FetchSuccess, 3, 0.4, true, 0.0),   // main: not a sweep point
            obs("fetch-push", Metric::FetchSuccess, 4, 0.4, false, f64::NAN), // skipped
        ];
        let tables = target_value_tables(&o);
        let t = table(&tables, "table-fetch-success-target-value");
        let push = t.rows.iter().find(|r| r.label == "FetchPush").unwrap();
        let column = FETCH_TARGET_VALUES.iter().position(|&v| v == 0.4).unwrap();
        let ours = push.cells[column].ours.unwrap();
        assert_eq!(ours.n, 2);
        assert!((ours.mean - 0.95).abs() < 1e-12 && (ours.stderr - 0.05).abs() < 1e-12);
        assert_eq!(push.cells[column].paper.unwrap().mean, 0.96);
        assert!(push.cells.iter().enumerate().all(|(j, c)| j == column || c.ours.is_none()));
        assert_eq!(t.columns[column], "v = 0.4");
        assert!(t.to_markdown().contains("| 0.95 ± 0.05 (n=2) | 0.96 ± 0.02 |"));
    }

    #[test]
    fn latex_escapes_special_characters() {
        assert_eq!(latex_escape("a_b & 50% ± x²"), r"a\_b \& 50\% $\pm$ x$^2$");
    }
}
