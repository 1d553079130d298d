//! D4RL's data-collection controller: grid Q-iteration for a route of cells, jittered waypoints
//! along it, and a PD controller that follows them (`waypoint_controller.py`, `q_iteration.py`).

use rand::RngExt;

use super::layout::{CellIdx, MazeGrid};
use crate::seed::EnvRng;

/// The five grid actions in D4RL's order: noop, up, down, left, right. "Up" is `(0, -1)` in
/// `(i, j)` (x, y) cell coordinates. Q-iteration's argmax breaks ties to the lowest index.
pub const GRID_ACTIONS: [(i64, i64); 5] = [(0, 0), (0, -1), (0, 1), (-1, 0), (1, 0)];

/// Settings of the waypoint controller (D4RL's defaults).
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// Proportional gain on `waypoint - position` (D4RL: 10).
    pub p_gain: f64,
    /// Gain on velocity (D4RL: -1).
    pub d_gain: f64,
    /// Distance at which a waypoint (or the target) counts as reached (D4RL: 0.1).
    pub solve_thresh: f64,
    /// Displacement per call below which the particle counts as stopped (D4RL: 0.1).
    pub vel_thresh: f64,
    /// Q-iteration sweeps (D4RL: 50).
    pub q_iterations: usize,
    /// Q-iteration discount (D4RL: 0.99).
    pub discount: f64,
    /// Longest grid rollout turned into waypoints (D4RL: 100).
    pub max_route: usize,
    /// Scale of the jitter subtracted from each intermediate waypoint: `cell - U[0,1)^2 * scale`
    /// (D4RL: 0.2).
    pub waypoint_jitter: f64,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        ControllerConfig {
            p_gain: 10.0,
            d_gain: -1.0,
            solve_thresh: 0.1,
            vel_thresh: 0.1,
            q_iterations: 50,
            discount: 0.99,
            max_route: 100,
            waypoint_jitter: 0.2,
        }
    }
}

/// Q-iteration on the maze grid: every cell (walls included, as in D4RL) is a state, the five
/// [`GRID_ACTIONS`] move to the neighbour unless it is a wall or off the grid (then stay), and the
/// reward is 1 for arriving in the target cell.
#[derive(Debug, Clone)]
pub struct GridPlanner {
    grid: MazeGrid,
    discount: f64,
    iterations: usize,
}

impl GridPlanner {
    /// A planner for `grid` with `iterations` sweeps at `discount`.
    pub fn new(grid: MazeGrid, iterations: usize, discount: f64) -> Self {
        GridPlanner { grid, discount, iterations }
    }

    fn index(&self, cell: (i64, i64)) -> usize {
        cell.0 as usize * self.grid.cols() + cell.1 as usize
    }

    /// The cell reached from `cell` by grid action `a`.
    pub fn next_cell(&self, cell: (i64, i64), a: usize) -> (i64, i64) {
        let (di, dj) = GRID_ACTIONS[a];
        let next = (cell.0 + di, cell.1 + dj);
        if self.grid.is_free(next.0, next.1) { next } else { cell }
    }

    /// Q-values `[state][action]` for reaching `target`, states indexed row-major.
    pub fn q_values(&self, target: (i64, i64)) -> Vec<[f64; 5]> {
        let (rows, cols) = (self.grid.rows() as i64, self.grid.cols() as i64);
        let n = (rows * cols) as usize;
        let cells: Vec<(i64, i64)> =
            (0..rows).flat_map(|i| (0..cols).map(move |j| (i, j))).collect();
        let mut q = vec![[0.0; 5]; n];
        for _ in 0..self.iterations {
            let v: Vec<f64> =
                q.iter().map(|qs| qs.iter().copied().fold(f64::NEG_INFINITY, f64::max)).collect();
            for (s, &cell) in cells.iter().enumerate() {
                for (a, qa) in q[s].iter_mut().enumerate() {
                    let next = self.next_cell(cell, a);
                    let r = if next == target { 1.0 } else { 0.0 };
                    *qa = r + self.discount * v[self.index(next)];
                }
            }
        }
        q
    }

    /// The greedy route from `start` to `target`: the cells visited (start excluded), at most
    /// `max_len` of them, ending at `target` when it is reached.
    pub fn route(&self, start: (i64, i64), target: (i64, i64), max_len: usize) -> Vec<(i64, i64)> {
        let q = self.q_values(target);
        let mut cell = start;
        let mut route = Vec::new();
        for _ in 0..max_len {
            let qs = &q[self.index(cell)];
            // First maximum, as numpy's argmax.
            let a = (0..5).fold(0, |best, a| if qs[a] > qs[best] { a } else { best });
            cell = self.next_cell(cell, a);
            route.push(cell);
            if cell == target {
                break;
            }
        }
        route
    }
}

/// D4RL's `gridify_state`: round half to even (numpy), as integer cell coordinates.
pub fn gridify(xy: [f64; 2]) -> (i64, i64) {
    (xy[0].round_ties_even() as i64, xy[1].round_ties_even() as i64)
}

/// D4RL's `WaypointController`: replans when the (gridified) target changes, follows jittered
/// waypoints with a PD law, and reports `done` once the particle rests at the target cell.
#[derive(Debug, Clone)]
pub struct WaypointController {
    config: ControllerConfig,
    planner: GridPlanner,
    target: Option<(i64, i64)>,
    waypoints: Vec<[f64; 2]>,
    waypoint_idx: usize,
    prev_loc: [f64; 2],
}

impl WaypointController {
    /// A controller for `grid`.
    pub fn new(grid: MazeGrid, config: ControllerConfig) -> Self {
        let planner = GridPlanner::new(grid, config.q_iterations, config.discount);
        WaypointController {
            config,
            planner,
            target: None,
            waypoints: Vec::new(),
            waypoint_idx: 0,
            prev_loc: [0.0; 2],
        }
    }

    /// The waypoints of the current plan.
    pub fn waypoints(&self) -> &[[f64; 2]] {
        &self.waypoints
    }

    /// D4RL's `get_action`: the clipped PD action toward the current waypoint and whether the task
    /// is solved (within `solve_thresh` of the target cell and moving less than `vel_thresh` per
    /// call). `rng` draws the waypoint jitter when a new target needs a new plan.
    pub fn action(
        &mut self,
        pos: [f64; 2],
        vel: [f64; 2],
        target: [f64; 2],
        rng: &mut EnvRng,
    ) -> ([f64; 2], bool) {
        let target_cell = gridify(target);
        if self.target != Some(target_cell) {
            self.new_target(pos, target_cell, rng);
        }
        let t = [target_cell.0 as f64, target_cell.1 as f64];
        let dist = norm([pos[0] - t[0], pos[1] - t[1]]);
        let moved = norm([self.prev_loc[0] - pos[0], self.prev_loc[1] - pos[1]]);
        let solved = dist < self.config.solve_thresh && moved < self.config.vel_thresh;
        let next = if solved { t } else { self.waypoints[self.waypoint_idx] };
        let mut action = [0.0; 2];
        for k in 0..2 {
            action[k] = self.config.p_gain * (next[k] - pos[k]) + self.config.d_gain * vel[k];
        }
        let to_next = norm([pos[0] - next[0], pos[1] - next[1]]);
        if !solved
            && to_next < self.config.solve_thresh
            && self.waypoint_idx + 1 < self.waypoints.len()
        {
            self.waypoint_idx += 1;
        }
        self.prev_loc = pos;
        ([action[0].clamp(-1.0, 1.0), action[1].clamp(-1.0, 1.0)], solved)
    }

    fn new_target(&mut self, pos: [f64; 2], target: (i64, i64), rng: &mut EnvRng) {
        let start = gridify(pos);
        let route = self.planner.route(start, target, self.config.max_route);
        self.waypoints = route
            .into_iter()
            .map(|cell| {
                let c = [cell.0 as f64, cell.1 as f64];
                if cell == target {
                    c
                } else {
                    let (u, v): (f64, f64) = (rng.random(), rng.random());
                    [c[0] - u * self.config.waypoint_jitter, c[1] - v * self.config.waypoint_jitter]
                }
            })
            .collect();
        if self.waypoints.is_empty() {
            // Only when max_route is 0; D4RL would index an empty list. Aim at the target.
            self.waypoints.push([target.0 as f64, target.1 as f64]);
        }
        self.waypoint_idx = 0;
        self.prev_loc = [start.0 as f64, start.1 as f64];
        self.target = Some(target);
    }
}

fn norm(v: [f64; 2]) -> f64 {
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

/// The free cells of `grid` as signed coordinates, for tests and tools.
pub fn free_cells_i64(grid: &MazeGrid) -> Vec<(i64, i64)> {
    grid.free_cells().into_iter().map(|(i, j): CellIdx| (i as i64, j as i64)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::maze2d::MazeLayout;

    /// Shortest grid distance by breadth-first search, to check Q-iteration's routes.
    fn bfs(grid: &MazeGrid, start: (i64, i64), target: (i64, i64)) -> usize {
        let mut dist = std::collections::HashMap::from([(start, 0usize)]);
        let mut queue = std::collections::VecDeque::from([start]);
        while let Some(c) = queue.pop_front() {
            if c == target {
                return dist[&c];
            }
            for (di, dj) in GRID_ACTIONS[1..].iter() {
                let n = (c.0 + di, c.1 + dj);
                if grid.is_free(n.0, n.1) && !dist.contains_key(&n) {
                    dist.insert(n, dist[&c] + 1);
                    queue.push_back(n);
                }
            }
        }
        usize::MAX
    }

    #[test]
    fn q_iteration_routes_are_shortest_paths() {
        for layout in MazeLayout::ALL {
            let grid = layout.grid();
            let planner = GridPlanner::new(grid.clone(), 50, 0.99);
            let cells = free_cells_i64(&grid);
            for &s in &cells {
                for &t in cells.iter().step_by(3) {
                    let route = planner.route(s, t, 100);
                    let expected = bfs(&grid, s, t);
                    if s == t {
                        assert_eq!(route, vec![t]); // noop into the target
                    } else {
                        assert_eq!(route.len(), expected, "{layout} {s:?} -> {t:?}: {route:?}");
                        assert_eq!(route.last(), Some(&t));
                    }
                }
            }
        }
    }

    #[test]
    fn ties_break_to_the_lowest_action() {
        // In the medium maze, from (1, 1) to (2, 2) both "down" (0, +1) and "right" (+1, 0) start
        // a shortest path; numpy's argmax picks the lower index, "down" (2).
        let planner = GridPlanner::new(MazeLayout::Medium.grid(), 50, 0.99);
        assert_eq!(planner.route((1, 1), (2, 2), 100), vec![(1, 2), (2, 2)]);
    }

    #[test]
    fn gridify_rounds_half_to_even() {
        assert_eq!(gridify([0.5, 1.5]), (0, 2));
        assert_eq!(gridify([2.49, -0.2]), (2, 0));
    }

    #[test]
    fn waypoints_are_jittered_except_the_target() {
        let mut ctl =
            WaypointController::new(MazeLayout::Umaze.grid(), ControllerConfig::default());
        let mut rng = crate::seed::rng_for(3, 0);
        ctl.action([3.0, 1.0], [0.0, 0.0], [1.05, 0.95], &mut rng);
        let wps = ctl.waypoints();
        assert_eq!(wps.last(), Some(&[1.0, 1.0]));
        for w in &wps[..wps.len() - 1] {
            let (ci, cj) = (w[0].ceil(), w[1].ceil());
            assert!(ci - w[0] <= 0.2 && cj - w[1] <= 0.2, "{w:?}");
        }
    }
}
