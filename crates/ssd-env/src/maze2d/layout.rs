//! The three D4RL Maze2D layouts, their grids and the MJCF model D4RL builds from them.
//!
//! Facts from D4RL (`d4rl/pointmaze/maze_model.py`): a layout is a string of rows separated by
//! `\`; `#` is a wall, `O` an empty cell and `G` the goal cell. Cell `(i, j)` is row `i`, column
//! `j`, and world/observation `x = i`, `y = j`. The particle body sits at `(1.2, 1.2)` and a wall
//! box at `(i + 1.0, j + 1.0)`, so in qpos coordinates the free square of cell `(i, j)` is
//! `[i - 0.7, i + 0.3] x [j - 0.7, j + 0.3]`.

use std::fmt;
use std::str::FromStr;

use crate::error::EnvError;

/// D4RL's `U_MAZE`.
pub const U_MAZE: &str = "#####\\#GOO#\\###O#\\#OOO#\\#####";
/// D4RL's `MEDIUM_MAZE`.
pub const MEDIUM_MAZE: &str =
    "########\\#OO##OO#\\#OO#OOO#\\##OOO###\\#OO#OOO#\\#O#OO#O#\\#OOO#OG#\\########";
/// D4RL's `LARGE_MAZE`.
pub const LARGE_MAZE: &str = "############\\#OOOO#OOOOO#\\#O##O#O#O#O#\\#OOOOOO#OOO#\\#O####O###O#\\#OO#O#OOOOO#\\##O#O#O#O###\\#OO#OOO#OGO#\\############";

/// Offset between a cell index and the world position of its wall box (D4RL: `w + 1.0`).
pub const WALL_OFFSET: f64 = 1.0;
/// World position of the particle body, i.e. the world point where qpos is zero.
pub const PARTICLE_OFFSET: f64 = 1.2;
/// Half the side of a cell (the wall boxes have half-size 0.5).
pub const CELL_HALF: f64 = 0.5;
/// Radius of the particle's sphere geom.
pub const PARTICLE_RADIUS: f64 = 0.1;

/// One of the D4RL Maze2D layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MazeLayout {
    /// `maze2d-umaze`: 5x5, 7 free cells.
    Umaze,
    /// `maze2d-medium`: 8x8, 26 free cells.
    Medium,
    /// `maze2d-large`: 9x12, 46 free cells.
    Large,
}

impl MazeLayout {
    /// All layouts, smallest first.
    pub const ALL: [MazeLayout; 3] = [MazeLayout::Umaze, MazeLayout::Medium, MazeLayout::Large];

    /// The environment name without version, e.g. `maze2d-umaze`.
    pub fn name(self) -> &'static str {
        match self {
            MazeLayout::Umaze => "maze2d-umaze",
            MazeLayout::Medium => "maze2d-medium",
            MazeLayout::Large => "maze2d-large",
        }
    }

    /// D4RL's layout string.
    pub fn spec(self) -> &'static str {
        match self {
            MazeLayout::Umaze => U_MAZE,
            MazeLayout::Medium => MEDIUM_MAZE,
            MazeLayout::Large => LARGE_MAZE,
        }
    }

    /// `max_episode_steps` of the registered `-v1` environment (300 / 600 / 800). D4RL's
    /// generation script uses the same value as the time limit of one navigation goal.
    pub fn max_episode_steps(self) -> usize {
        match self {
            MazeLayout::Umaze => 300,
            MazeLayout::Medium => 600,
            MazeLayout::Large => 800,
        }
    }

    /// D4RL's reference scores `(min, max)` for the normalised score.
    pub fn ref_scores(self) -> (f64, f64) {
        match self {
            MazeLayout::Umaze => (23.85, 161.86),
            MazeLayout::Medium => (13.13, 277.39),
            MazeLayout::Large => (6.7, 273.99),
        }
    }

    /// Dataset size of the released (umaze) or paper's (medium, large) datasets.
    pub fn default_samples(self) -> usize {
        match self {
            MazeLayout::Umaze => 1_000_000,
            MazeLayout::Medium => 2_000_000,
            MazeLayout::Large => 4_000_000,
        }
    }

    /// The parsed grid of this layout.
    pub fn grid(self) -> MazeGrid {
        MazeGrid::parse(self.spec()).expect("built-in layouts are valid")
    }

    /// D4RL's normalised score `100 * (R - min) / (max - min)` of an episode return `R`.
    pub fn normalized_score(self, episode_return: f64) -> f64 {
        let (lo, hi) = self.ref_scores();
        100.0 * (episode_return - lo) / (hi - lo)
    }
}

impl fmt::Display for MazeLayout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for MazeLayout {
    type Err = EnvError;

    /// Accepts `maze2d-umaze`, `maze2d-umaze-v1` and the bare `umaze` (likewise medium, large).
    fn from_str(s: &str) -> Result<Self, EnvError> {
        let bare = s.strip_suffix("-v1").unwrap_or(s);
        let bare = bare.strip_prefix("maze2d-").unwrap_or(bare);
        match bare {
            "umaze" => Ok(MazeLayout::Umaze),
            "medium" => Ok(MazeLayout::Medium),
            "large" => Ok(MazeLayout::Large),
            _ => Err(EnvError::UnknownEnv {
                name: s.to_string(),
                known: MazeLayout::ALL.iter().map(|l| l.name()).collect::<Vec<_>>().join(", "),
            }),
        }
    }
}

/// What occupies one cell of a maze.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cell {
    /// `#`
    Wall,
    /// `O`
    Empty,
    /// `G`: the fixed goal of the single-task environment (also free).
    Goal,
}

/// A grid cell index `(i, j)`: row `i` (world x), column `j` (world y).
pub type CellIdx = (usize, usize);

/// A parsed maze: a rectangle of cells.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MazeGrid {
    rows: usize,
    cols: usize,
    cells: Vec<Cell>,
}

impl MazeGrid {
    /// Parses a D4RL layout string (rows separated by `\`).
    pub fn parse(spec: &str) -> Result<Self, EnvError> {
        let lines: Vec<&str> = spec.split('\\').collect();
        let cols = lines.first().map_or(0, |l| l.len());
        if cols == 0 || lines.iter().any(|l| l.len() != cols) {
            return Err(EnvError::BadLayout(format!(
                "rows must be non-empty and of equal length: {spec:?}"
            )));
        }
        let mut cells = Vec::with_capacity(lines.len() * cols);
        for line in &lines {
            for ch in line.chars() {
                cells.push(match ch {
                    '#' => Cell::Wall,
                    'O' => Cell::Empty,
                    'G' => Cell::Goal,
                    other => {
                        return Err(EnvError::BadLayout(format!(
                            "unknown cell {other:?} in {spec:?}"
                        )));
                    }
                });
            }
        }
        Ok(MazeGrid { rows: lines.len(), cols, cells })
    }

    /// Number of rows (extent in x).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns (extent in y).
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// The cell at `(i, j)`; `None` outside the grid.
    pub fn get(&self, i: i64, j: i64) -> Option<Cell> {
        if i < 0 || j < 0 || i as usize >= self.rows || j as usize >= self.cols {
            return None;
        }
        Some(self.cells[i as usize * self.cols + j as usize])
    }

    /// Whether `(i, j)` is inside the grid and not a wall.
    pub fn is_free(&self, i: i64, j: i64) -> bool {
        matches!(self.get(i, j), Some(Cell::Empty | Cell::Goal))
    }

    /// Free cells in D4RL's order: the empty cells row-major, then the goal cells
    /// (`empty_and_goal_locations`).
    pub fn free_cells(&self) -> Vec<CellIdx> {
        let of = |kind: Cell| {
            (0..self.rows)
                .flat_map(move |i| (0..self.cols).map(move |j| (i, j)))
                .filter(move |&(i, j)| self.cells[i * self.cols + j] == kind)
        };
        of(Cell::Empty).chain(of(Cell::Goal)).collect()
    }

    /// Wall cells, row-major.
    pub fn wall_cells(&self) -> Vec<CellIdx> {
        (0..self.rows)
            .flat_map(|i| (0..self.cols).map(move |j| (i, j)))
            .filter(|&(i, j)| self.cells[i * self.cols + j] == Cell::Wall)
            .collect()
    }

    /// The goal cell (`G`).
    pub fn goal_cell(&self) -> Option<CellIdx> {
        self.free_cells().into_iter().find(|&(i, j)| self.cells[i * self.cols + j] == Cell::Goal)
    }

    /// The MJCF model of D4RL's `point_maze()` for this grid.
    ///
    /// `mask[i][j]`: whether cell `(i, j)` is a wall (the layout as rows of booleans, as the
    /// figures draw it).
    pub fn wall_mask(&self) -> Vec<Vec<bool>> {
        (0..self.rows as i64)
            .map(|i| (0..self.cols as i64).map(|j| !self.is_free(i, j)).collect())
            .collect()
    }

    /// The free cell whose square holds the qpos point `(x, y)` (see [`free_square`]), or
    /// `None` outside every free square (a point inside a wall, or off the grid).
    pub fn cell_of(&self, x: f64, y: f64) -> Option<CellIdx> {
        let index = |v: f64| (v + PARTICLE_OFFSET - WALL_OFFSET + CELL_HALF).floor();
        let (i, j) = (index(x), index(y));
        if !(i.is_finite() && j.is_finite() && self.is_free(i as i64, j as i64)) {
            return None;
        }
        Some((i as usize, j as usize))
    }

    /// Geodesic distances from `from` in cells: the fewest moves between 4-neighbouring free
    /// cells, by breadth-first search; `None` for walls and cells it cannot reach. Indexed
    /// `[i * cols + j]`.
    pub fn distances_from(&self, from: CellIdx) -> Vec<Option<usize>> {
        let mut dist = vec![None; self.rows * self.cols];
        if !self.is_free(from.0 as i64, from.1 as i64) {
            return dist;
        }
        dist[from.0 * self.cols + from.1] = Some(0);
        let mut queue = std::collections::VecDeque::from([from]);
        while let Some((i, j)) = queue.pop_front() {
            let d = dist[i * self.cols + j].expect("queued cells have a distance");
            for (di, dj) in [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)] {
                let (ni, nj) = (i as i64 + di, j as i64 + dj);
                if self.is_free(ni, nj) && dist[ni as usize * self.cols + nj as usize].is_none() {
                    dist[ni as usize * self.cols + nj as usize] = Some(d + 1);
                    queue.push_back((ni as usize, nj as usize));
                }
            }
        }
        dist
    }

    /// Differences from D4RL's generated XML, none of which changes the dynamics: no materials,
    /// textures or lights (we do not render), and no `coordinate="local"` compiler attribute
    /// (MuJoCo 3 only supports local coordinates and removed the attribute).
    pub fn mjcf(&self) -> String {
        let mut walls = String::new();
        for (i, j) in self.wall_cells() {
            walls.push_str(&format!(
                "    <geom name=\"wall_{i}_{j}\" type=\"box\" conaffinity=\"1\" \
                 pos=\"{x} {y} 0\" size=\"{h} {h} 0.2\"/>\n",
                x = i as f64 + WALL_OFFSET,
                y = j as f64 + WALL_OFFSET,
                h = CELL_HALF,
            ));
        }
        format!(
            r#"<mujoco model="point_maze">
  <compiler inertiafromgeom="true" angle="radian"/>
  <option timestep="0.01" gravity="0 0 0" iterations="20" integrator="Euler"/>
  <default>
    <joint damping="1" limited="false"/>
    <geom friction=".5 .1 .1" density="1000" margin="0.002" condim="1" contype="2" conaffinity="1"/>
  </default>
  <worldbody>
    <geom name="ground" type="plane" size="40 40 0.25" pos="0 0 -0.1" contype="1" conaffinity="0"/>
    <body name="particle" pos="{p} {p} 0">
      <geom name="particle_geom" type="sphere" size="{r}" contype="1"/>
      <site name="particle_site" pos="0 0 0" size="0.2"/>
      <joint name="ball_x" type="slide" pos="0 0 0" axis="1 0 0"/>
      <joint name="ball_y" type="slide" pos="0 0 0" axis="0 1 0"/>
    </body>
    <site name="target_site" pos="0 0 0" size="0.2"/>
{walls}  </worldbody>
  <actuator>
    <motor joint="ball_x" ctrlrange="-1.0 1.0" ctrllimited="true" gear="100"/>
    <motor joint="ball_y" ctrlrange="-1.0 1.0" ctrllimited="true" gear="100"/>
  </actuator>
</mujoco>
"#,
            p = PARTICLE_OFFSET,
            r = PARTICLE_RADIUS,
        )
    }
}

/// The free square of cell `(i, j)` in qpos coordinates: `([x_lo, x_hi], [y_lo, y_hi])`.
pub fn free_square(cell: CellIdx) -> ([f64; 2], [f64; 2]) {
    let lo = |k: usize| k as f64 + WALL_OFFSET - PARTICLE_OFFSET - CELL_HALF;
    let hi = |k: usize| k as f64 + WALL_OFFSET - PARTICLE_OFFSET + CELL_HALF;
    ([lo(cell.0), hi(cell.0)], [lo(cell.1), hi(cell.1)])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_cell_counts_match_d4rl() {
        // Reference: 7 / 26 / 46 free cells including the goal.
        let counts: Vec<usize> =
            MazeLayout::ALL.iter().map(|l| l.grid().free_cells().len()).collect();
        assert_eq!(counts, vec![7, 26, 46]);
    }

    #[test]
    fn cells_of_points_follow_the_free_squares() {
        let grid = MazeLayout::Umaze.grid();
        // The free square of cell (1, 1) is [0.3, 1.3] x [0.3, 1.3].
        assert_eq!(grid.cell_of(1.0, 1.0), Some((1, 1)));
        assert_eq!(grid.cell_of(0.31, 1.29), Some((1, 1)));
        assert_eq!(grid.cell_of(1.31, 1.0), None, "cell (2, 1) is a wall");
        assert_eq!(grid.cell_of(3.0, 3.0), Some((3, 3)));
        assert_eq!(grid.cell_of(-5.0, 1.0), None);
        assert_eq!(grid.cell_of(f64::NAN, 1.0), None);
        let mask = grid.wall_mask();
        assert_eq!((mask.len(), mask[0].len()), (5, 5));
        assert!(mask[2][1] && !mask[1][1] && !mask[3][3]);
    }

    #[test]
    fn geodesic_distances_go_round_the_walls() {
        // U-maze: G (1, 1) -> (1, 2) -> (1, 3) -> (2, 3) -> (3, 3) -> (3, 2) -> (3, 1).
        let grid = MazeLayout::Umaze.grid();
        let d = grid.distances_from((1, 1));
        let at = |i: usize, j: usize| d[i * grid.cols() + j];
        assert_eq!(at(1, 1), Some(0));
        assert_eq!(at(3, 3), Some(4));
        assert_eq!(at(3, 1), Some(6), "two rows from G in a straight line, six moves round");
        assert_eq!(at(2, 1), None, "a wall");
        // Every free cell of every layout is reachable from its goal.
        for layout in MazeLayout::ALL {
            let grid = layout.grid();
            let d = grid.distances_from(grid.goal_cell().unwrap());
            for (i, j) in grid.free_cells() {
                assert!(d[i * grid.cols() + j].is_some(), "{layout}: ({i}, {j})");
            }
        }
        assert_eq!(grid.distances_from((0, 0)).iter().flatten().count(), 0, "from a wall");
    }

    #[test]
    fn goal_cells_match_d4rl() {
        assert_eq!(MazeLayout::Umaze.grid().goal_cell(), Some((1, 1)));
        assert_eq!(MazeLayout::Medium.grid().goal_cell(), Some((6, 6)));
        assert_eq!(MazeLayout::Large.grid().goal_cell(), Some((7, 9)));
    }

    #[test]
    fn free_cells_put_the_goal_last() {
        let cells = MazeLayout::Umaze.grid().free_cells();
        assert_eq!(cells.last(), Some(&(1, 1)));
        assert_eq!(cells[0], (1, 2));
    }

    #[test]
    fn free_square_is_cell_minus_point_two_centred() {
        // Cell (1, 1): the wall box would span [1.5, 2.5] in world x; minus the particle
        // offset 1.2 -> [0.3, 1.3] = [i - 0.7, i + 0.3].
        let (x, y) = free_square((1, 1));
        assert!((x[0] - 0.3).abs() < 1e-12 && (x[1] - 1.3).abs() < 1e-12, "{x:?}");
        assert_eq!(x, y);
    }

    #[test]
    fn names_parse_with_and_without_version() {
        assert_eq!("maze2d-umaze".parse::<MazeLayout>().unwrap(), MazeLayout::Umaze);
        assert_eq!("maze2d-large-v1".parse::<MazeLayout>().unwrap(), MazeLayout::Large);
        let err = "maze2d-huge".parse::<MazeLayout>().unwrap_err().to_string();
        assert!(err.contains("maze2d-huge") && err.contains("maze2d-medium"), "{err}");
    }

    #[test]
    fn bad_layouts_are_rejected() {
        assert!(MazeGrid::parse("##\\#").is_err());
        assert!(MazeGrid::parse("#X#").is_err());
    }

    #[test]
    fn normalized_score_uses_reference_scores() {
        assert!((MazeLayout::Umaze.normalized_score(161.86) - 100.0).abs() < 1e-9);
        assert!(MazeLayout::Large.normalized_score(6.7).abs() < 1e-9);
    }
}
