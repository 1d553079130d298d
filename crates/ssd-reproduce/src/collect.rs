//! The complete runs of a grid collected into the paper's tables (Markdown, LaTeX), the
//! comparison with the paper, the figures, and the runs' configs.

use std::path::{Path, PathBuf};

use ssd_report::{MazeDrawing, Observation, PlanPath};
use ssd_train::eval::{SampledPlan, write_reports};

use crate::error::{ReproduceError, io};
use crate::grid::{Grid, Method, RunRecord, RunSpec, learning_curve};
use crate::task::done_record;

/// A sampled plan as the figures draw it.
pub fn plan_path(p: SampledPlan) -> PlanPath {
    PlanPath { start: p.start, goal: p.goal, xy: p.xy }
}

/// What a collection found: the runs complete and not.
#[derive(Debug)]
pub struct Collected {
    /// Runs whose record was tabulated.
    pub complete: usize,
    /// Run folders of the grid that are not complete (their cells are empty).
    pub missing: Vec<PathBuf>,
}

/// Everything gathered from the complete runs.
#[derive(Default)]
struct Gathered {
    observations: Vec<Observation>,
    curves: Vec<ssd_report::Curve>,
    drawings: Vec<(String, MazeDrawing)>,
    records: Vec<RunRecord>,
    missing: Vec<PathBuf>,
}

/// Aggregates the complete runs into `results`: `tables.md` (headed by `command`, the command
/// that made them, and the machine), `tables.tex`, `summary.md`, `observations.json`, the
/// figures and the runs' configs, and keeps each complete run's files under `results/runs/`
/// ([`crate::keep`]). A grid with no complete run is an error.
pub fn collect(
    grid: &Grid,
    runs: &[RunSpec],
    results: &Path,
    command: &str,
) -> Result<Collected, ReproduceError> {
    let configs = results.join("configs");
    std::fs::create_dir_all(&configs).map_err(io(&configs))?;
    let g = gather(grid, runs, &configs)?;
    if g.records.is_empty() {
        return Err(ReproduceError::NothingComplete { grid: grid.describe() });
    }
    let main = ssd_report::main_tables(&g.observations);
    let swept = ssd_report::target_value_tables(&g.observations);
    let all: Vec<ssd_report::Table> = main.into_iter().chain(swept).collect();
    let summary = ssd_report::summary_markdown(&ssd_report::compare(&all));
    let mut md = format!(
        "# SSD reproduction: profile {}\n\n{}\n\n",
        grid.profile,
        provenance(grid, &g.records, command)
    );
    for t in &all {
        md.push_str(&t.to_markdown());
        md.push('\n');
    }
    md.push_str(&summary);
    let tex: String = all.iter().map(|t| t.to_latex() + "\n").collect();
    for (name, text) in [("tables.md", &md), ("tables.tex", &tex), ("summary.md", &summary)] {
        let path = results.join(name);
        std::fs::write(&path, text).map_err(io(&path))?;
    }
    write_reports(&results.join("observations.json"), &g.observations)?;
    let kept = crate::keep::keep(grid, runs, results)?;
    let figures = results.join("figures");
    let written = draw_figures(&g, &figures);
    tracing::info!(
        "wrote {} and {written} figure files under {} ({} of {} runs complete; {kept} kept \
         under {})",
        results.join("tables.md").display(),
        figures.display(),
        g.records.len(),
        runs.len(),
        results.join("runs").display()
    );
    Ok(Collected { complete: g.records.len(), missing: g.missing })
}

/// Reads every complete run's record, learning curve, config (copied into `configs`) and, once
/// per experiment, its sampled plans. A run whose record the grid would remake
/// ([`done_record`]) counts as missing.
fn gather(grid: &Grid, runs: &[RunSpec], configs: &Path) -> Result<Gathered, ReproduceError> {
    let mut g = Gathered::default();
    for spec in runs {
        let Some(record) = done_record(grid, spec)? else {
            g.missing.push(spec.dir.clone());
            continue;
        };
        g.observations.extend(record.observations());
        if spec.method == Method::Ssd {
            // The learning-curve figure is SSD's (a baseline without a critic has no curve
            // of its losses).
            g.curves.push(learning_curve(&spec.dir, &spec.experiment, spec.seed)?);
        }
        let saved = spec.dir.join("config.toml");
        if saved.exists() {
            let copy = configs.join(format!("{}-{}.toml", spec.experiment, spec.name));
            std::fs::copy(&saved, &copy).map_err(io(&copy))?;
        }
        // One drawing per experiment and method, from the same starts and goals (Multi2D
        // episodes of the run's seed).
        let stem = match spec.method {
            Method::Ssd => format!("{}-plans", spec.experiment),
            m => format!("{}-{m}-plans", spec.experiment),
        };
        if !g.drawings.iter().any(|(s, _)| s == &stem)
            && let Some(drawing) = plans_drawing(spec, &record)?
        {
            g.drawings.push((stem, drawing));
        }
        g.records.push(record);
    }
    Ok(g)
}

/// The run's sampled Multi2D plans in its maze, when it wrote some.
fn plans_drawing(
    spec: &RunSpec,
    record: &RunRecord,
) -> Result<Option<MazeDrawing>, ReproduceError> {
    let path = spec.dir.join("eval").join("plans.json");
    let Ok(text) = std::fs::read_to_string(&path) else { return Ok(None) };
    let plans: Vec<SampledPlan> = serde_json::from_str(&text)
        .map_err(|e| ReproduceError::File { path: path.clone(), message: e.to_string() })?;
    let layout: ssd_env::MazeLayout =
        spec.experiment.parse().map_err(ssd_train::TrainError::from)?;
    Ok(Some(MazeDrawing {
        name: {
            let (e, seed) = (&spec.experiment, spec.seed);
            let method = ssd_report::method_label(spec.method.name()).unwrap_or("?");
            match spec.method {
                Method::Ssd => format!("{e} {method} (seed {seed}, v = {})", record.main.target_v),
                _ => format!("{e} {method} (seed {seed})"),
            }
        },
        walls: layout.grid().wall_mask(),
        plans: plans.into_iter().map(plan_path).collect(),
    }))
}

/// Draws the target-value, learning-curve and plan figures under `figures`; how many files it
/// wrote. A figure without data is skipped, one that fails is a warning.
fn draw_figures(g: &Gathered, figures: &Path) -> usize {
    let mut written = 0;
    let mut figure = |what: &str, made: Result<Vec<PathBuf>, ssd_report::ReportError>| match made {
        Ok(paths) => written += paths.len(),
        Err(ssd_report::ReportError::NoData { .. }) => {
            tracing::info!("no data for the {what} figure")
        }
        Err(e) => tracing::warn!("the {what} figure failed: {e}"),
    };
    let obs = &g.observations;
    figure(
        "Maze2D target value",
        ssd_report::target_value_figure(obs, &figures.join("maze2d-target-value")),
    );
    figure(
        "Fetch target value",
        ssd_report::fetch_target_value_figure(obs, &figures.join("fetch-target-value")),
    );
    figure(
        "learning curves",
        ssd_report::learning_curves(&g.curves, &figures.join("learning-curves")),
    );
    for (stem, d) in &g.drawings {
        figure("plans", ssd_report::maze_plans_figure(d, &figures.join(stem)));
    }
    // Where several methods planned in one maze: their plans side by side.
    for experiment in ssd_report::paper::MAZE_EXPERIMENTS {
        let prefix = format!("{experiment}-");
        let drawings: Vec<&MazeDrawing> = g
            .drawings
            .iter()
            .filter(|(stem, _)| stem.starts_with(&prefix))
            .map(|(_, d)| d)
            .collect();
        if drawings.len() > 1 {
            let stem = figures.join(format!("{experiment}-methods-plans"));
            figure("plans by method", ssd_report::maze_plans_comparison(&drawings, &stem));
        }
    }
    written
}

/// Which command, machine and time made the tables.
fn provenance(grid: &Grid, records: &[RunRecord], command: &str) -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let train: f64 = records.iter().map(|r| r.train_seconds).sum();
    let eval: f64 = records.iter().map(|r| r.eval_seconds).sum();
    // The seeds that are complete, per experiment (a grid may be only partly run).
    let complete: Vec<String> = grid
        .experiments
        .iter()
        .filter_map(|e| {
            let methods = grid.methods.iter().filter_map(|m| {
                let seeds: Vec<String> = records
                    .iter()
                    .filter(|r| &r.experiment == e && r.method == m.name())
                    .map(|r| r.seed.to_string())
                    .collect();
                let who = if *m == Method::Ssd { String::new() } else { format!(" {m}") };
                (!seeds.is_empty()).then(|| format!("{e}{who} seeds {}", seeds.join(", ")))
            });
            let methods: Vec<String> = methods.collect();
            (!methods.is_empty()).then(|| methods.join("; "))
        })
        .collect();
    format!(
        "Made by `{command}` from {} complete runs ({}) on {cores} cores of {cpu}: {:.0} s of \
         training and {:.0} s of evaluation in all (the last invocation of each run). Each cell \
         is the mean ± standard error over training seeds, beside the paper's (5 seeds). The \
         resolved configs are in `configs/`.",
        records.len(),
        complete.join("; "),
        train,
        eval,
    )
}
