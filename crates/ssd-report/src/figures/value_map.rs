//! The value-map figure of `ssd diagnose`: a critic's value toward one goal, per maze cell
//! (left) and against the geodesic distance from the goal (right, log axis).

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use super::{
    DrawResult, FONT_FAMILY, Figure, MAZE_MARGIN, MAZE_TITLE, MAZE_X_LABELS, MAZE_Y_LABELS,
    maze_chart, maze_point, maze_square, write_figure,
};
use crate::ReportError;

/// Values below this are drawn at it on the log axis (a critic's value can be ~0 or negative).
const LOG_FLOOR: f64 = 1e-4;

/// A critic's value toward a goal, ready to draw.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValueMap {
    /// The title (e.g. `"maze2d-large, step 5000: value toward (7, 9)"`).
    pub name: String,
    /// `walls[i][j]`: a wall square centred at observation `(x = i, y = j)`, as in
    /// [`crate::figures::MazeDrawing`].
    pub walls: Vec<Vec<bool>>,
    /// `(i, j, mean value)` of the free cells that hold sampled states.
    pub cells: Vec<(usize, usize, f64)>,
    /// The goal cell `(i, j)`.
    pub goal: (usize, usize),
    /// `(geodesic distance in cells, mean value, standard error)`, nearest first.
    pub by_distance: Vec<(usize, f64, f64)>,
    /// A reference curve `(distance, value)` drawn dashed (e.g. `gamma^(steps per cell * d)`);
    /// empty for none.
    pub reference: Vec<(usize, f64)>,
    /// The reference curve's legend label.
    pub reference_label: String,
}

struct ValueMapFigure<'a> {
    map: &'a ValueMap,
}

/// A colour from dark blue (low) through green to yellow (high), for `t` in `[0, 1]`.
fn heat(t: f64) -> RGBColor {
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 };
    let stops = [(68.0, 1.0, 84.0), (59.0, 82.0, 139.0), (33.0, 145.0, 140.0), (94.0, 201.0, 98.0)];
    let last = (253.0, 231.0, 37.0);
    let x = t * stops.len() as f64;
    let k = (x.floor() as usize).min(stops.len() - 1);
    let (a, b) = (stops[k], stops.get(k + 1).copied().unwrap_or(last));
    let f = x - k as f64;
    let mix = |p: f64, q: f64| (p + f * (q - p)).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

impl Figure for ValueMapFigure<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE)?;
        let area = root.titled(&self.map.name, (FONT_FAMILY, 22))?;
        let (left, right) = area.split_horizontally(area.dim_in_pixel().0 / 2);
        self.draw_cells(&left)?;
        self.draw_distance(&right)
    }
}

impl ValueMapFigure<'_> {
    fn draw_cells<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let mut chart = maze_chart(area, &self.map.walls)?;
        // Colours on a log scale between the smallest positive and the largest mean.
        let logs: Vec<f64> =
            self.map.cells.iter().map(|&(_, _, v)| v.max(LOG_FLOOR).log10()).collect();
        let (lo, hi) =
            logs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
        let span = (hi - lo).max(1e-9);
        for (&(i, j, v), &l) in self.map.cells.iter().zip(&logs) {
            chart
                .draw_series([Rectangle::new(maze_square(i, j), heat((l - lo) / span).filled())])?;
            let text = if v.abs() >= 0.01 { format!("{v:.2}") } else { format!("{v:.0e}") };
            let colour = if (l - lo) / span > 0.6 { BLACK } else { WHITE };
            let style = TextStyle::from((FONT_FAMILY, 12).into_font()).color(&colour).pos(
                plotters::style::text_anchor::Pos::new(
                    plotters::style::text_anchor::HPos::Center,
                    plotters::style::text_anchor::VPos::Center,
                ),
            );
            chart.draw_series([Text::new(text, maze_point([i as f64, j as f64]), style)])?;
        }
        let (gi, gj) = self.map.goal;
        // In the goal cell's upper left corner, clear of its number.
        let goal = maze_point([gi as f64 - 0.3, gj as f64 - 0.3]);
        chart.draw_series([Circle::new(goal, 5, RED.filled())])?;
        Ok(())
    }

    fn draw_distance<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> DrawResult
    where
        DB::ErrorType: 'static,
    {
        let points: Vec<(f64, f64)> =
            self.map.by_distance.iter().map(|&(d, m, _)| (d as f64, m.max(LOG_FLOOR))).collect();
        let max_d = points.iter().map(|p| p.0).fold(1.0, f64::max);
        let hi = points.iter().map(|p| p.1).fold(LOG_FLOOR, f64::max).max(1.0) * 1.5;
        let mut chart = ChartBuilder::on(area)
            .margin(14)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5..max_d + 0.5, (LOG_FLOOR * 0.8..hi).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("geodesic distance from the goal (cells)")
            .y_desc("mean min(Q1, Q2) (log; floor 1e-4)")
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .light_line_style(TRANSPARENT)
            .label_style((FONT_FAMILY, 13))
            .axis_desc_style((FONT_FAMILY, 15))
            .draw()?;
        let colour = RGBColor(31, 119, 180);
        chart
            .draw_series(LineSeries::new(points.clone(), colour.stroke_width(2)))?
            .label("critic, dataset states and actions")
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
        chart.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))?;
        let bars = self.map.by_distance.iter().filter(|b| b.2 > 0.0).map(|&(d, m, se)| {
            let (lo, hi) = ((m - se).max(LOG_FLOOR), (m + se).max(LOG_FLOOR));
            PathElement::new(vec![(d as f64, lo), (d as f64, hi)], colour.stroke_width(1))
        });
        chart.draw_series(bars)?;
        if !self.map.reference.is_empty() {
            let r: Vec<(f64, f64)> =
                self.map.reference.iter().map(|&(d, v)| (d as f64, v.max(LOG_FLOOR))).collect();
            chart
                .draw_series(DashedLineSeries::new(r, 6, 4, BLACK.stroke_width(1)))?
                .label(&self.map.reference_label)
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(1))
                });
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

/// Draws `map` into `<out_stem>.png` and `.svg`: the maze's free cells coloured by the mean value
/// (log colour scale, value written in each cell, the goal a red dot) beside the mean value
/// against the geodesic distance (log axis, standard-error bars, the reference dashed).
pub fn value_map_figure(map: &ValueMap, out_stem: &Path) -> Result<Vec<PathBuf>, ReportError> {
    let rows = map.walls.len();
    let cols = map.walls.iter().map(Vec::len).max().unwrap_or(0);
    if rows == 0 || cols == 0 || map.cells.is_empty() || map.by_distance.is_empty() {
        return Err(ReportError::NoData {
            figure: "value-map",
            reason: format!("{:?} has no maze or no values", map.name),
        });
    }
    let cell = (560 / rows.max(cols) as u32).clamp(20, 90);
    let maze_w = cols as u32 * cell + 2 * MAZE_MARGIN + MAZE_Y_LABELS;
    let height = (rows as u32 * cell + 2 * MAZE_MARGIN + MAZE_X_LABELS + MAZE_TITLE).max(420);
    let size = (2 * maze_w.max(520), height);
    write_figure("value-map", &ValueMapFigure { map }, size, out_stem)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_heat_scale_runs_from_dark_to_bright() {
        let lum = |c: RGBColor| 0.3 * c.0 as f64 + 0.59 * c.1 as f64 + 0.11 * c.2 as f64;
        let steps: Vec<f64> = (0..=10).map(|k| lum(heat(k as f64 / 10.0))).collect();
        assert!(steps.windows(2).all(|w| w[1] > w[0]), "{steps:?}");
        assert_eq!(heat(f64::NAN), heat(0.0));
        assert_eq!(heat(2.0), heat(1.0));
    }

    #[test]
    fn a_value_map_is_written_and_an_empty_one_refused() {
        let walls = vec![
            vec![true, true, true],
            vec![true, false, true],
            vec![true, false, true],
            vec![true, true, true],
        ];
        let map = ValueMap {
            name: "test".into(),
            walls,
            cells: vec![(1, 1, 0.9), (2, 1, 1e-6)],
            goal: (1, 1),
            by_distance: vec![(0, 0.9, 0.01), (1, 1e-6, 0.0)],
            reference: vec![(0, 1.0), (1, 0.5)],
            reference_label: "reference".into(),
        };
        let dir = tempfile::tempdir().unwrap();
        let paths = value_map_figure(&map, &dir.path().join("v")).unwrap();
        let png = std::fs::read(&paths[0]).unwrap();
        assert!(png.starts_with(b"\x89PNG"));
        let svg = std::fs::read_to_string(&paths[1]).unwrap();
        assert!(svg.contains("0.90") && svg.contains("1e-6"), "cell values are written");
        let empty = ValueMap { cells: Vec::new(), ..map };
        assert!(matches!(
            value_map_figure(&empty, &dir.path().join("e")),
            Err(ReportError::NoData { .. })
        ));
    }
}
