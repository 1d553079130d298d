//! The paper's figures, each written twice: `<stem>.png` and `<stem>.svg` (plotters).
//!
//! - [`target_value_figure`]: Maze2D / Multi2D normalised score against the target value `v`
//!   (the paper's `fig:maze-ablation-graph`), ours with error bars beside the paper's values;
//! - [`fetch_target_value_figure`]: the same for the Fetch success rate;
//! - [`learning_curves`]: diffusion and critic losses over training steps, one line per seed;
//! - [`maze_plans_figure`]: sampled plans drawn in the maze (start blue, goal red, as in the
//!   paper's `fig:maze-comparison`);
//! - [`value_map_figure`]: a critic's value toward a goal, per maze cell and against the
//!   geodesic distance (`ssd diagnose`).
//!
//! Text needs a TrueType font, registered once by [`load_font`] (no system fontconfig needed).
//! Empty inputs give [`ReportError::NoData`]; non-finite values are skipped with a warning.

use std::error::Error;
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::register_font;
use serde::{Deserialize, Serialize};

use crate::paper::{
    FETCH_EXPERIMENTS, FETCH_TARGET_VALUES, MAZE_EXPERIMENTS, MAZE_TARGET_VALUES, experiment_label,
    paper_value, same_target_v,
};
use crate::tables::{fmt_v, ours};
use crate::{Metric, Observation, ReportError, Stat};

mod value_map;

pub use value_map::{ValueMap, value_map_figure};

/// Where [`load_font`] looks when `SSD_FONT` is not set, in order.
pub const FONT_CANDIDATES: [&str; 10] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/usr/share/fonts/liberation-sans/LiberationSans-Regular.ttf",
    "/usr/share/fonts/truetype/noto/NotoSans-Regular.ttf",
    "/usr/share/fonts/noto/NotoSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
    "C:\\Windows\\Fonts\\arial.ttf",
];

/// The font registered so far (registration happens once per process).
static FONT: Mutex<Option<PathBuf>> = Mutex::new(None);

/// Registers the figures' font with plotters, once: the TrueType file at `$SSD_FONT` if set,
/// otherwise the first of [`FONT_CANDIDATES`] that exists. Every figure function calls it.
pub fn load_font() -> Result<(), ReportError> {
    let mut loaded = FONT.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if loaded.is_some() {
        return Ok(());
    }
    let (path, source, bytes) = font_file(std::env::var_os("SSD_FONT"), &FONT_CANDIDATES)?;
    // plotters keeps `&'static` font data; the one buffer lives for the rest of the process.
    let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
    for family in ["sans-serif", "serif", "monospace"] {
        register_font(family, FontStyle::Normal, bytes).map_err(|_| {
            ReportError::Font(format!(
                "{} (from {source}) is not a TrueType or OpenType font",
                path.display()
            ))
        })?;
    }
    tracing::debug!(font = %path.display(), "registered the figures' font");
    *loaded = Some(path);
    Ok(())
}

/// The font's path, where it came from, and its bytes: `ssd_font` (the `SSD_FONT` variable)
/// when set and not empty, otherwise the first of `candidates` that exists.
fn font_file(
    ssd_font: Option<OsString>,
    candidates: &[&str],
) -> Result<(PathBuf, &'static str, Vec<u8>), ReportError> {
    let (path, source) = match ssd_font.filter(|p| !p.is_empty()) {
        Some(p) => (PathBuf::from(p), "SSD_FONT"),
        None => {
            let found = candidates.iter().map(PathBuf::from).find(|p| p.is_file());
            let path = found.ok_or_else(|| {
                ReportError::Font(format!(
                    "SSD_FONT is not set and none of {} exists; run `cargo xtask setup` (which \
                     provides SSD_FONT) or install fonts-dejavu-core",
                    candidates.join(", ")
                ))
            })?;
            (path, "the system fonts")
        }
    };
    let bytes = std::fs::read(&path).map_err(|e| {
        ReportError::Font(format!("reading {} (from {source}): {e}", path.display()))
    })?;
    Ok((path, source, bytes))
}

/// matplotlib's "tab10" colours: one per line.
const TAB10: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Plan colours: tab10 without its blue and red, which mark starts and goals.
const PLAN_COLOURS: [RGBColor; 8] =
    [TAB10[1], TAB10[2], TAB10[4], TAB10[5], TAB10[6], TAB10[7], TAB10[8], TAB10[9]];

pub(crate) const WALL: RGBColor = RGBColor(150, 150, 150);
pub(crate) const FONT_FAMILY: &str = "sans-serif";

pub(crate) type DrawResult = Result<(), Box<dyn Error>>;

/// A figure that can draw itself on any plotters backend.
pub(crate) trait Figure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static;
}

/// `stem` with `.ext` appended (not replacing a dot already in the name).
fn with_suffix(stem: &Path, ext: &str) -> PathBuf {
    let mut name = stem.as_os_str().to_owned();
    name.push(".");
    name.push(ext);
    PathBuf::from(name)
}

/// Draws `fig` into `<out_stem>.png` and `<out_stem>.svg`, creating the parent folder.
pub(crate) fn write_figure(
    figure: &'static str,
    fig: &impl Figure,
    size: (u32, u32),
    out_stem: &Path,
) -> Result<Vec<PathBuf>, ReportError> {
    load_font()?;
    if let Some(parent) = out_stem.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|source| ReportError::Io {
            what: "creating the figure folder",
            path: parent.to_path_buf(),
            source,
        })?;
    }
    let png = with_suffix(out_stem, "png");
    let svg = with_suffix(out_stem, "svg");
    let plot_error = |path: &Path, e: Box<dyn Error>| ReportError::Plot {
        figure,
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        fig.draw(&root).and_then(|()| Ok(root.present()?)).map_err(|e| plot_error(&png, e))?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        fig.draw(&root).and_then(|()| Ok(root.present()?)).map_err(|e| plot_error(&svg, e))?;
    }
    tracing::info!(figure, png = %png.display(), svg = %svg.display(), "wrote figure");
    Ok(vec![png, svg])
}

/// `lo..hi` around every value, padded; a unit range when there is none.
fn padded_range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| (lo.min(v), hi.max(v)));
    if lo > hi {
        return (0.0, 1.0);
    }
    let pad = if hi > lo { 0.08 * (hi - lo) } else { 0.1 * hi.abs().max(1.0) };
    (lo - pad, hi + pad)
}

/// Decimals for the labels of an axis spanning `span`, enough that its ~10 ticks differ: none
/// for spans over 10, 1 over 1, 2 over 0.1, and so on, at most 6.
pub(crate) fn axis_decimals(span: f64) -> usize {
    if !(span.is_finite() && span > 0.0) {
        return 2;
    }
    ((2.0 - span.log10()).floor().max(0.0) as usize).min(6)
}

/// `v` with `decimals` decimals, never "-0.00": a tick just below zero reads as zero.
pub(crate) fn tick_label(v: f64, decimals: usize) -> String {
    let text = format!("{v:.decimals$}");
    match text.strip_prefix('-') {
        Some(rest) if rest.chars().all(|c| c == '0' || c == '.') => rest.to_string(),
        _ => text,
    }
}

// ---------------------------------------------------------------------------------------------
// Score against the target value.

/// One task's line: ours and the paper's `(v, stat)` points.
struct SweepLine {
    label: String,
    colour: RGBColor,
    ours: Vec<(f64, Stat)>,
    paper: Vec<(f64, Stat)>,
}

struct SweepPanel {
    caption: &'static str,
    y_desc: &'static str,
    grid: &'static [f64],
    lines: Vec<SweepLine>,
}

struct SweepFigure {
    panels: Vec<SweepPanel>,
}

fn sweep_line(
    obs: &[&Observation],
    experiment: &str,
    metric: Metric,
    grid: &[f64],
    colour: RGBColor,
) -> SweepLine {
    let at = |v: f64| ours(obs, experiment, metric, |o| same_target_v(o.target_v, v)).0;
    SweepLine {
        label: experiment_label(experiment).unwrap_or(experiment).to_string(),
        colour,
        ours: grid.iter().filter_map(|&v| at(v).map(|s| (v, s))).collect(),
        paper: grid
            .iter()
            .filter_map(|&v| paper_value(experiment, metric, Some(v)).map(|s| (v, s)))
            .collect(),
    }
}

impl Figure for SweepFigure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        for (area, panel) in root.split_evenly((1, self.panels.len())).iter().zip(&self.panels) {
            draw_sweep_panel(area, panel)?;
        }
        Ok(())
    }
}

fn error_bar(x: f64, s: Stat, colour: RGBColor, cap: f64) -> Vec<PathElement<(f64, f64)>> {
    let (lo, hi) = (s.mean - s.stderr, s.mean + s.stderr);
    let style = colour.stroke_width(1);
    vec![
        PathElement::new(vec![(x, lo), (x, hi)], style),
        PathElement::new(vec![(x / cap, lo), (x * cap, lo)], style),
        PathElement::new(vec![(x / cap, hi), (x * cap, hi)], style),
    ]
}

fn draw_sweep_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &SweepPanel,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let spread = |points: &[(f64, Stat)]| -> Vec<f64> {
        points.iter().flat_map(|(_, s)| [s.mean - s.stderr, s.mean + s.stderr]).collect()
    };
    let (lo, hi) = padded_range(panel.lines.iter().flat_map(|l| {
        let mut values = spread(&l.ours);
        values.extend(spread(&l.paper));
        values
    }));
    // Room below the lines for the legend (lower left).
    let lo = lo - 0.3 * (hi - lo);
    let decimals = axis_decimals(hi - lo);
    let (first, last) = (panel.grid[0], panel.grid[panel.grid.len() - 1]);
    let mut chart = ChartBuilder::on(area)
        .caption(panel.caption, (FONT_FAMILY, 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(
            (first / 1.4..last * 1.4).log_scale().with_key_points(panel.grid.to_vec()),
            lo..hi,
        )?;
    chart
        .configure_mesh()
        .x_desc("target value v (log scale)")
        .y_desc(panel.y_desc)
        .x_label_formatter(&|v| fmt_v(*v))
        .y_label_formatter(&|v| tick_label(*v, decimals))
        .light_line_style(TRANSPARENT)
        .label_style((FONT_FAMILY, 14))
        .axis_desc_style((FONT_FAMILY, 16))
        .draw()?;
    for line in &panel.lines {
        let colour = line.colour;
        let ours: Vec<(f64, f64)> = line.ours.iter().map(|&(v, s)| (v, s.mean)).collect();
        chart.draw_series(LineSeries::new(ours.clone(), colour.stroke_width(2)))?;
        chart.draw_series(ours.iter().map(|&p| Circle::new(p, 4, colour.filled())))?;
        chart.draw_series(
            line.ours
                .iter()
                .filter(|(_, s)| s.stderr > 0.0)
                .flat_map(|&(v, s)| error_bar(v, s, colour, 1.06)),
        )?;
        let paper: Vec<(f64, f64)> = line.paper.iter().map(|&(v, s)| (v, s.mean)).collect();
        chart.draw_series(DashedLineSeries::new(paper.clone(), 6, 4, colour.stroke_width(1)))?;
        chart.draw_series(paper.iter().map(|&p| Circle::new(p, 4, colour.stroke_width(1))))?;
        // The legend entry: ours' solid line and marker.
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label(&line.label)
            .legend(move |(x, y)| {
                EmptyElement::at((x, y))
                    + PathElement::new(vec![(0, 0), (20, 0)], colour.stroke_width(2))
                    + Circle::new((10, 0), 4, colour.filled())
            });
    }
    chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
        .label("paper (dashed, hollow)")
        .legend(|(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(vec![(0, 0), (6, 0)], BLACK.stroke_width(1))
                + PathElement::new(vec![(14, 0), (20, 0)], BLACK.stroke_width(1))
                + Circle::new((10, 0), 4, BLACK.stroke_width(1))
        });
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font((FONT_FAMILY, 14))
        .draw()?;
    Ok(())
}

/// The paper's `fig:maze-ablation-graph`: normalised score against the target value `v` (log
/// axis), left single-task (Maze2D), right multi-task (Multi2D), one line per maze with error
/// bars (ours, mean ± standard error over seeds) and the paper's values as dashed lines with
/// hollow markers in the same colour. Only `main == false` observations on the paper's grid
/// ([`MAZE_TARGET_VALUES`]) are drawn.
pub fn target_value_figure(
    obs: &[Observation],
    out_stem: &Path,
) -> Result<Vec<PathBuf>, ReportError> {
    let sweep: Vec<&Observation> = obs.iter().filter(|o| !o.main && o.method == "ssd").collect();
    let panel = |metric, caption| SweepPanel {
        caption,
        y_desc: "normalised score",
        grid: &MAZE_TARGET_VALUES,
        lines: MAZE_EXPERIMENTS
            .iter()
            .zip(TAB10)
            .map(|(e, colour)| sweep_line(&sweep, e, metric, &MAZE_TARGET_VALUES, colour))
            .collect(),
    };
    let figure = SweepFigure {
        panels: vec![
            panel(Metric::MazeSingle, "Maze2D (single task)"),
            panel(Metric::MazeMulti, "Multi2D (multi task)"),
        ],
    };
    if figure.panels.iter().all(|p| p.lines.iter().all(|l| l.ours.is_empty())) {
        return Err(ReportError::NoData {
            figure: "target-value",
            reason: "no Maze2D sweep observation (main == false, a Maze metric, v on the paper's \
                     grid, a finite value)"
                .into(),
        });
    }
    write_figure("target-value", &figure, (1400, 560), out_stem)
}

/// Fetch success rate against the target value `v` (log axis), one line per task with error
/// bars (ours) and the paper's values dashed with hollow markers. Only `main == false`
/// observations on the paper's grid ([`FETCH_TARGET_VALUES`]) are drawn.
pub fn fetch_target_value_figure(
    obs: &[Observation],
    out_stem: &Path,
) -> Result<Vec<PathBuf>, ReportError> {
    let sweep: Vec<&Observation> = obs.iter().filter(|o| !o.main && o.method == "ssd").collect();
    let lines: Vec<SweepLine> = FETCH_EXPERIMENTS
        .iter()
        .zip(TAB10)
        .map(|(e, colour)| {
            sweep_line(&sweep, e, Metric::FetchSuccess, &FETCH_TARGET_VALUES, colour)
        })
        .collect();
    if lines.iter().all(|l| l.ours.is_empty()) {
        return Err(ReportError::NoData {
            figure: "fetch-target-value",
            reason: "no Fetch success sweep observation (main == false, v on the paper's grid, \
                     a finite value)"
                .into(),
        });
    }
    let figure = SweepFigure {
        panels: vec![SweepPanel {
            caption: "Fetch success rate across target values",
            y_desc: "success rate",
            grid: &FETCH_TARGET_VALUES,
            lines,
        }],
    };
    write_figure("fetch-target-value", &figure, (900, 600), out_stem)
}

// ---------------------------------------------------------------------------------------------
// Learning curves.

/// The training losses of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Curve {
    /// The experiment (a config name, e.g. `"maze2d-umaze"`).
    pub experiment: String,
    /// The training seed.
    pub seed: u64,
    /// The logged points, in step order.
    pub points: Vec<CurvePoint>,
}

/// The losses at one training step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurvePoint {
    /// The training step.
    pub step: u64,
    /// The diffusion model's loss.
    pub diffusion_loss: f64,
    /// The critic's TD loss.
    pub critic_loss: f64,
}

/// One seed's two losses, only the points a log axis can show.
struct SeedLines {
    seed: u64,
    diffusion: Vec<(f64, f64)>,
    critic: Vec<(f64, f64)>,
}

struct CurvesPanel {
    experiment: String,
    seeds: Vec<SeedLines>,
}

struct CurvesFigure {
    panels: Vec<CurvesPanel>,
    grid: (usize, usize),
}

/// The points of one loss that are finite and positive (log axis); the others are counted.
fn log_points(curve: &Curve, loss: fn(&CurvePoint) -> f64, name: &str) -> Vec<(f64, f64)> {
    let points: Vec<(f64, f64)> = curve
        .points
        .iter()
        .map(|p| (p.step as f64, loss(p)))
        .filter(|&(_, v)| v.is_finite() && v > 0.0)
        .collect();
    let skipped = curve.points.len() - points.len();
    if skipped > 0 {
        tracing::warn!(
            experiment = %curve.experiment,
            seed = curve.seed,
            loss = name,
            skipped,
            "non-finite or non-positive losses left off the log axis"
        );
    }
    points
}

impl Figure for CurvesFigure {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        for (area, panel) in root.split_evenly(self.grid).iter().zip(&self.panels) {
            draw_curves_panel(area, panel)?;
        }
        Ok(())
    }
}

fn fmt_step(step: f64) -> String {
    if step >= 1e6 {
        format!("{}M", step / 1e6)
    } else if step >= 1e3 {
        format!("{}k", step / 1e3)
    } else {
        format!("{step}")
    }
}

fn draw_curves_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &CurvesPanel,
) -> DrawResult
where
    DB::ErrorType: 'static,
{
    let all = || panel.seeds.iter().flat_map(|s| s.diffusion.iter().chain(&s.critic));
    let x_max = all().map(|p| p.0).fold(0.0, f64::max).max(1.0);
    let (lo, hi) = all().fold((f64::INFINITY, 0.0f64), |(lo, hi), p| (lo.min(p.1), hi.max(p.1)));
    let (lo, hi) = if lo <= hi { (lo / 1.5, hi * 1.5) } else { (1e-3, 1.0) };
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.experiment, (FONT_FAMILY, 20))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(65)
        .build_cartesian_2d(0.0..x_max, (lo..hi).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("training step")
        .y_desc("loss (log scale)")
        .x_label_formatter(&|v| fmt_step(*v))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style((FONT_FAMILY, 13))
        .axis_desc_style((FONT_FAMILY, 15))
        .draw()?;
    for (seed, colour) in panel.seeds.iter().zip(TAB10.iter().cycle()) {
        let colour = *colour;
        chart.draw_series(LineSeries::new(seed.diffusion.clone(), colour.stroke_width(2)))?;
        chart.draw_series(DashedLineSeries::new(
            seed.critic.clone(),
            6,
            4,
            colour.stroke_width(2),
        ))?;
        chart
            .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
            .label(format!("seed {}", seed.seed))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
        .label("solid: diffusion, dashed: critic")
        .legend(|(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(vec![(0, 0), (8, 0)], BLACK.stroke_width(2))
                + PathElement::new(vec![(12, 0), (20, 0)], BLACK.stroke_width(1))
        });
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font((FONT_FAMILY, 13))
        .draw()?;
    Ok(())
}

/// Learning curves: one panel per experiment (a grid, experiments in name order), the diffusion
/// loss (solid) and the critic loss (dashed) on a log axis against the training step, one colour
/// per seed.
pub fn learning_curves(curves: &[Curve], out_stem: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let mut experiments: Vec<&str> = curves.iter().map(|c| c.experiment.as_str()).collect();
    experiments.sort_unstable();
    experiments.dedup();
    let panels: Vec<CurvesPanel> = experiments
        .iter()
        .map(|&experiment| CurvesPanel {
            experiment: experiment.to_string(),
            seeds: curves
                .iter()
                .filter(|c| c.experiment == experiment)
                .map(|c| SeedLines {
                    seed: c.seed,
                    diffusion: log_points(c, |p| p.diffusion_loss, "diffusion"),
                    critic: log_points(c, |p| p.critic_loss, "critic"),
                })
                .collect(),
        })
        .collect();
    let empty = |s: &SeedLines| s.diffusion.is_empty() && s.critic.is_empty();
    if panels.iter().all(|p| p.seeds.iter().all(empty)) {
        return Err(ReportError::NoData {
            figure: "learning-curves",
            reason: format!("{} curves without a finite, positive loss", curves.len()),
        });
    }
    let cols = (panels.len() as f64).sqrt().ceil() as usize;
    let rows = panels.len().div_ceil(cols);
    let figure = CurvesFigure { panels, grid: (rows, cols) };
    write_figure("learning-curves", &figure, (600 * cols as u32, 420 * rows as u32), out_stem)
}

// ---------------------------------------------------------------------------------------------
// Plans in the maze.

/// One sampled plan in a maze, in observation coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlanPath {
    /// Where the episode started.
    pub start: [f64; 2],
    /// The goal.
    pub goal: [f64; 2],
    /// The plan's positions `(x, y)`.
    pub xy: Vec<[f64; 2]>,
}

/// A maze and plans to draw in it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MazeDrawing {
    /// The title (e.g. `"maze2d-umaze, seed 0"`).
    pub name: String,
    /// `walls[i][j]`: a wall square of side 1 centred at observation `(x = i, y = j)` (it spans
    /// `i ± 0.5`, `j ± 0.5`). Maze2D's observation `x` is the row index `i`, `y` the column `j`.
    pub walls: Vec<Vec<bool>>,
    /// The plans.
    pub plans: Vec<PlanPath>,
}

struct MazeFigure<'a> {
    drawing: &'a MazeDrawing,
    rows: usize,
    cols: usize,
}

pub(crate) const MAZE_MARGIN: u32 = 10;
pub(crate) const MAZE_X_LABELS: u32 = 40;
pub(crate) const MAZE_Y_LABELS: u32 = 50;
pub(crate) const MAZE_TITLE: u32 = 40;

/// The chart's coordinates of an observation `(x, y)`: across is `y` (the column), down is `x`
/// (the row), so the picture reads like the maze's layout string.
pub(crate) fn maze_point(p: [f64; 2]) -> (f64, f64) {
    (p[1], -p[0])
}

/// A chart of a maze with one unit as long across as down (the shorter range widened), axes
/// labelled as the layout string reads (across `y`, down `x`), and the `walls` drawn grey.
pub(crate) fn maze_chart<'a, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    walls: &[Vec<bool>],
) -> Result<MazeChart<'a, DB>, Box<dyn Error>>
where
    DB::ErrorType: 'static,
{
    let rows = walls.len() as f64;
    let cols = walls.iter().map(Vec::len).max().unwrap_or(0) as f64;
    let (w, h) = area.dim_in_pixel();
    let plot_w = w.saturating_sub(2 * MAZE_MARGIN + MAZE_Y_LABELS).max(1) as f64;
    let plot_h = h.saturating_sub(2 * MAZE_MARGIN + MAZE_X_LABELS).max(1) as f64;
    let scale = (plot_w / cols.max(1.0)).min(plot_h / rows.max(1.0));
    let (x_mid, y_mid) = ((cols - 1.0) / 2.0, -(rows - 1.0) / 2.0);
    let (x_half, y_half) = (plot_w / scale / 2.0, plot_h / scale / 2.0);
    let mut chart = ChartBuilder::on(area)
        .margin(MAZE_MARGIN)
        .x_label_area_size(MAZE_X_LABELS)
        .y_label_area_size(MAZE_Y_LABELS)
        .build_cartesian_2d(x_mid - x_half..x_mid + x_half, y_mid - y_half..y_mid + y_half)?;
    let integer = |v: f64| if v.fract() == 0.0 { format!("{v:.0}") } else { format!("{v:.1}") };
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("y (column j)")
        .y_desc("x (row i)")
        .x_label_formatter(&|v| integer(*v + 0.0))
        .y_label_formatter(&|v| integer(-*v + 0.0))
        .label_style((FONT_FAMILY, 13))
        .axis_desc_style((FONT_FAMILY, 15))
        .draw()?;
    let squares = walls.iter().enumerate().flat_map(|(i, row)| {
        row.iter()
            .enumerate()
            .filter(|(_, wall)| **wall)
            .map(move |(j, _)| Rectangle::new(maze_square(i, j), WALL.filled()))
    });
    chart.draw_series(squares)?;
    Ok(chart)
}

/// The chart of [`maze_chart`].
pub(crate) type MazeChart<'a, DB> = ChartContext<
    'a,
    DB,
    plotters::coord::cartesian::Cartesian2d<
        plotters::coord::types::RangedCoordf64,
        plotters::coord::types::RangedCoordf64,
    >,
>;

/// The chart corners of cell `(i, j)`'s square, centred at observation `(x = i, y = j)`.
pub(crate) fn maze_square(i: usize, j: usize) -> [(f64, f64); 2] {
    let (x, y) = (i as f64, j as f64);
    [maze_point([x - 0.5, y - 0.5]), maze_point([x + 0.5, y + 0.5])]
}

impl Figure for MazeFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let area = root.titled(&self.drawing.name, (FONT_FAMILY, 24))?;
        let mut chart = maze_chart(&area, &self.drawing.walls)?;
        let (cols, rows) = (self.cols as f64, self.rows as f64);
        let finite = |p: &[f64; 2]| p[0].is_finite() && p[1].is_finite();
        for (k, (plan, colour)) in
            self.drawing.plans.iter().zip(PLAN_COLOURS.iter().cycle()).enumerate()
        {
            // Points off the maze (an untrained plan's) are drawn on its border, not over the
            // title and labels.
            let inside = |p: [f64; 2]| [p[0].clamp(-0.5, rows - 0.5), p[1].clamp(-0.5, cols - 0.5)];
            let xy: Vec<(f64, f64)> =
                plan.xy.iter().filter(|p| finite(p)).map(|&p| maze_point(inside(p))).collect();
            if xy.len() < plan.xy.len() {
                tracing::warn!(
                    plan = k,
                    skipped = plan.xy.len() - xy.len(),
                    "non-finite plan positions skipped"
                );
            }
            // Segment by segment: plotters joins a wide polyline's segments with unbounded
            // mitres on the inner side, so a plan that turns nearly straight back (a sampled
            // plan often does) got a thin spike hundreds of pixels long.
            let style = colour.stroke_width(2);
            chart.draw_series(xy.windows(2).map(|s| PathElement::new(s.to_vec(), style)))?;
        }
        for plan in &self.drawing.plans {
            if finite(&plan.start) {
                chart.draw_series([Circle::new(maze_point(plan.start), 6, BLUE.filled())])?;
            }
            if finite(&plan.goal) {
                chart.draw_series([Circle::new(maze_point(plan.goal), 6, RED.filled())])?;
            }
        }
        for (label, colour) in [("start", BLUE), ("goal", RED)] {
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
                .label(label)
                .legend(move |(x, y)| Circle::new((x + 10, y), 5, colour.filled()));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.4))
            .label_font((FONT_FAMILY, 13))
            .draw()?;
        Ok(())
    }
}

/// Plans drawn in the maze (the paper's `fig:maze-comparison`): walls filled grey, each plan a
/// coloured polyline, its start a blue dot and its goal a red dot; the title is
/// [`MazeDrawing::name`] and one unit is as long across as down. Across is the observation's `y`
/// (column `j`), down its `x` (row `i`), so the picture reads like the maze's layout string.
pub fn maze_plans_figure(
    drawing: &MazeDrawing,
    out_stem: &Path,
) -> Result<Vec<PathBuf>, ReportError> {
    let rows = drawing.walls.len();
    let cols = drawing.walls.iter().map(Vec::len).max().unwrap_or(0);
    if rows == 0 || cols == 0 {
        return Err(ReportError::NoData {
            figure: "maze-plans",
            reason: format!("the maze {:?} has no squares", drawing.name),
        });
    }
    let cell = (720 / rows.max(cols) as u32).clamp(20, 90);
    let size = (
        cols as u32 * cell + 2 * MAZE_MARGIN + MAZE_Y_LABELS,
        rows as u32 * cell + 2 * MAZE_MARGIN + MAZE_X_LABELS + MAZE_TITLE,
    );
    write_figure("maze-plans", &MazeFigure { drawing, rows, cols }, size, out_stem)
}

/// Several methods' plans in one maze side by side (the paper's `fig:maze-comparison`: Diffuser,
/// DD and SSD from the same starts toward the same goals), one panel per drawing as
/// [`maze_plans_figure`] draws it.
pub fn maze_plans_comparison(
    drawings: &[&MazeDrawing],
    out_stem: &Path,
) -> Result<Vec<PathBuf>, ReportError> {
    let rows = drawings.iter().map(|d| d.walls.len()).max().unwrap_or(0);
    let cols = drawings.iter().flat_map(|d| d.walls.iter().map(Vec::len)).max().unwrap_or(0);
    if rows == 0 || cols == 0 {
        return Err(ReportError::NoData {
            figure: "maze-plans-comparison",
            reason: "no drawing with a maze".into(),
        });
    }
    let cell = (720 / rows.max(cols) as u32).clamp(20, 90);
    let panel = (
        cols as u32 * cell + 2 * MAZE_MARGIN + MAZE_Y_LABELS,
        rows as u32 * cell + 2 * MAZE_MARGIN + MAZE_X_LABELS + MAZE_TITLE,
    );
    let panels: Vec<MazeFigure> = drawings
        .iter()
        .map(|&drawing| MazeFigure {
            drawing,
            rows: drawing.walls.len(),
            cols: drawing.walls.iter().map(Vec::len).max().unwrap_or(0),
        })
        .collect();
    let size = (panel.0 * panels.len() as u32, panel.1);
    write_figure("maze-plans-comparison", &Panels(panels), size, out_stem)
}

/// Figures side by side, each in its own equal share of the width.
struct Panels<F>(Vec<F>);

impl<F: Figure> Figure for Panels<F> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        for (figure, area) in self.0.iter().zip(root.split_evenly((1, self.0.len()))) {
            figure.draw(&area)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_labels_have_enough_decimals_and_no_negative_zero() {
        assert_eq!(axis_decimals(50.0), 0);
        assert_eq!(axis_decimals(20.0), 0);
        assert_eq!(axis_decimals(5.0), 1);
        assert_eq!(axis_decimals(0.5), 2);
        assert_eq!(axis_decimals(0.03), 3);
        assert_eq!(axis_decimals(0.0), 2);
        assert_eq!(tick_label(-0.001, 2), "0.00");
        assert_eq!(tick_label(-0.0, 0), "0");
        assert_eq!(tick_label(-0.25, 2), "-0.25");
        assert_eq!(tick_label(-10.0, 0), "-10");
        assert_eq!(tick_label(0.125, 1), "0.1");
    }

    fn sweep_obs() -> Vec<Observation> {
        let mut obs = Vec::new();
        for (k, &v) in MAZE_TARGET_VALUES.iter().enumerate() {
            for seed in 0..2 {
                for (metric, base) in [(Metric::MazeSingle, 120.0), (Metric::MazeMulti, 140.0)] {
                    obs.push(Observation {
                        method: "ssd".into(),
                        experiment: "maze2d-umaze".into(),
                        seed,
                        target_v: v,
                        main: false,
                        one_plan: false,
                        metric,
                        value: base + k as f64 + 3.0 * seed as f64,
                    });
                }
            }
        }
        obs
    }

    fn assert_written(paths: &[PathBuf]) {
        assert_eq!(paths.len(), 2);
        let png = std::fs::read(&paths[0]).unwrap();
        assert!(png.len() > 1000 && png.starts_with(b"\x89PNG\r\n\x1a\n"), "{:?}", paths[0]);
        let svg = std::fs::read_to_string(&paths[1]).unwrap();
        assert!(svg.contains("<svg") && svg.contains("<text"), "{:?}", paths[1]);
    }

    #[test]
    fn target_value_figures_are_written_as_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("figs/nested/maze-target-v");
        let paths = target_value_figure(&sweep_obs(), &stem).unwrap();
        assert_eq!(paths[0], dir.path().join("figs/nested/maze-target-v.png"));
        assert_written(&paths);
        assert!(std::fs::read_to_string(&paths[1]).unwrap().contains("Multi2D (multi task)"));

        let fetch: Vec<Observation> = FETCH_TARGET_VALUES
            .iter()
            .map(|&v| Observation {
                method: "ssd".into(),
                experiment: "fetch-push".into(),
                seed: 0,
                target_v: v,
                main: false,
                one_plan: false,
                metric: Metric::FetchSuccess,
                value: if v > 0.5 { f64::NAN } else { 0.9 },
            })
            .collect();
        assert_written(&fetch_target_value_figure(&fetch, &dir.path().join("fetch.v2")).unwrap());
        assert!(dir.path().join("fetch.v2.svg").is_file());
    }

    #[test]
    fn empty_inputs_give_no_data() {
        let dir = tempfile::tempdir().unwrap();
        let stem = dir.path().join("x");
        // Main evaluations only: nothing for the sweep figures.
        let mut main = sweep_obs();
        main.iter_mut().for_each(|o| o.main = true);
        let no_data =
            |r: Result<Vec<PathBuf>, ReportError>| matches!(r, Err(ReportError::NoData { .. }));
        assert!(no_data(target_value_figure(&main, &stem)));
        assert!(no_data(target_value_figure(&[], &stem)));
        assert!(no_data(fetch_target_value_figure(&sweep_obs(), &stem)));
        assert!(no_data(learning_curves(&[], &stem)));
        let nan = Curve {
            experiment: "fetch-push".into(),
            seed: 0,
            points: vec![CurvePoint { step: 1, diffusion_loss: f64::NAN, critic_loss: -1.0 }],
        };
        assert!(no_data(learning_curves(&[nan], &stem)));
        let maze = MazeDrawing { name: "empty".into(), walls: vec![], plans: vec![] };
        let err = maze_plans_figure(&maze, &stem).unwrap_err();
        assert!(err.to_string().contains("maze-plans"), "{err}");
        assert!(!dir.path().join("x.png").exists());
    }

    #[test]
    fn learning_curves_have_a_panel_per_experiment() {
        let dir = tempfile::tempdir().unwrap();
        let curve = |experiment: &str, seed: u64| Curve {
            experiment: experiment.into(),
            seed,
            points: (0..50)
                .map(|k| CurvePoint {
                    step: k * 1000,
                    diffusion_loss: 1.0 / (1.0 + k as f64 + seed as f64),
                    critic_loss: if k == 3 { f64::INFINITY } else { 0.01 + 0.1 / (1.0 + k as f64) },
                })
                .collect(),
        };
        let curves = [curve("maze2d-umaze", 0), curve("maze2d-umaze", 1), curve("fetch-push", 0)];
        let paths = learning_curves(&curves, &dir.path().join("curves")).unwrap();
        assert_written(&paths);
        let svg = std::fs::read_to_string(&paths[1]).unwrap();
        assert!(
            svg.contains("maze2d-umaze") && svg.contains("fetch-push") && svg.contains("seed 1")
        );
    }

    #[test]
    fn a_plan_that_turns_back_is_drawn_without_a_spike() {
        // One open row of 12 squares; each plan runs right from y = 4 to y = 8 and nearly
        // straight back. Wide lines joined by mitres put a long spike at such a turn (seen in
        // real plans' figures); drawn segment by segment, nothing passes the plan's ends.
        let cell = 60;
        let (w, h) = (
            12 * cell + 2 * MAZE_MARGIN + MAZE_Y_LABELS,
            cell + 2 * MAZE_MARGIN + MAZE_X_LABELS + MAZE_TITLE,
        );
        let plot_left = f64::from(MAZE_MARGIN + MAZE_Y_LABELS);
        let column = |y: f64| plot_left + (y + 0.5) * f64::from(cell);
        load_font().unwrap();
        for back in [0.01, 0.02, 0.03, 0.05, 0.1, 0.2] {
            let drawing = MazeDrawing {
                name: "turn".into(),
                walls: vec![vec![false; 12]],
                plans: vec![PlanPath {
                    start: [f64::NAN; 2],
                    goal: [f64::NAN; 2],
                    xy: vec![[0.0, 4.0], [0.0, 8.0], [back, 4.0]],
                }],
            };
            let fig = MazeFigure { drawing: &drawing, rows: 1, cols: 12 };
            let mut buf = vec![0u8; (w * h * 3) as usize];
            {
                let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
                fig.draw(&root).unwrap();
                root.present().unwrap();
            }
            let colour = PLAN_COLOURS[0];
            let columns: Vec<f64> = buf
                .chunks(3)
                .enumerate()
                .filter(|(_, px)| {
                    px.iter().zip([colour.0, colour.1, colour.2]).all(|(&a, b)| a.abs_diff(b) < 40)
                })
                .map(|(i, _)| f64::from(i as u32 % w))
                .collect();
            assert!(!columns.is_empty(), "the plan is not drawn");
            let (lo, hi) =
                columns.iter().fold((f64::MAX, f64::MIN), |(l, h), &c| (l.min(c), h.max(c)));
            assert!(
                lo > column(3.8) && hi < column(8.2),
                "turning back by {back}: plan pixels span columns {lo}..{hi}, the plan {}..{}",
                column(4.0),
                column(8.0)
            );
        }
    }

    #[test]
    fn maze_plans_are_drawn_in_the_walls() {
        let dir = tempfile::tempdir().unwrap();
        // The U-maze layout: 5 x 5 with a wall in the middle of rows 1-2.
        let layout = ["#####", "#...#", "###.#", "#...#", "#####"];
        let walls = layout.iter().map(|r| r.chars().map(|c| c == '#').collect()).collect();
        let plan = PlanPath {
            start: [1.0, 1.0],
            goal: [3.0, 1.0],
            xy: vec![[1.0, 1.0], [1.0, 3.0], [f64::NAN, 0.0], [3.0, 3.0], [3.0, 1.0]],
        };
        let drawing = MazeDrawing { name: "maze2d-umaze plans".into(), walls, plans: vec![plan] };
        let paths = maze_plans_figure(&drawing, &dir.path().join("plans")).unwrap();
        assert_written(&paths);
        let svg = std::fs::read_to_string(&paths[1]).unwrap();
        assert!(svg.contains("maze2d-umaze plans"));
        // Equal aspect: 5 x 5 squares make a square picture below the title.
        let (w, h) = (
            5 * 90 + 2 * MAZE_MARGIN + MAZE_Y_LABELS,
            5 * 90 + 2 * MAZE_MARGIN + MAZE_X_LABELS + MAZE_TITLE,
        );
        assert!(
            svg.contains(&format!("width=\"{w}\"")) && svg.contains(&format!("height=\"{h}\"")),
            "{}",
            &svg[..200]
        );
    }

    #[test]
    fn fonts_come_from_ssd_font_or_the_system() {
        let err = font_file(Some("/nonexistent/font.ttf".into()), &FONT_CANDIDATES).unwrap_err();
        let message = err.to_string();
        assert!(matches!(err, ReportError::Font(_)));
        assert!(message.contains("/nonexistent/font.ttf (from SSD_FONT)"), "{message}");
        let err = font_file(None, &["/nonexistent/a.ttf"]).unwrap_err().to_string();
        assert!(err.contains("cargo xtask setup") && err.contains("fonts-dejavu-core"), "{err}");
        // An empty SSD_FONT counts as unset.
        let dejavu = FONT_CANDIDATES[0];
        if Path::new(dejavu).is_file() {
            let (path, source, bytes) = font_file(Some("".into()), &[dejavu]).unwrap();
            assert_eq!((path.as_path(), source), (Path::new(dejavu), "the system fonts"));
            assert!(!bytes.is_empty());
        }
    }

    #[test]
    fn figure_paths_append_the_extension() {
        assert_eq!(with_suffix(Path::new("a/b.c"), "png"), PathBuf::from("a/b.c.png"));
    }
}
