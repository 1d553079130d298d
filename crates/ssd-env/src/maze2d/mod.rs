//! D4RL Maze2D: layouts, the MuJoCo environment, the data-collection controller and the
//! dataset procedure.

mod collect;
mod controller;
mod env;
mod layout;

pub use collect::{
    D4RL_ACTION_NOISE, GENERATOR_VERSION, Maze2dCollectConfig, Maze2dStream, collect_maze2d,
};
pub use controller::{
    ControllerConfig, GRID_ACTIONS, GridPlanner, WaypointController, free_cells_i64, gridify,
};
pub use env::{
    ACTION_DIM, CELL_JITTER, GOAL_RADIUS, INIT_VEL_STD, MAX_VELOCITY, Maze2dEnv, MazeTask, OBS_DIM,
    within_goal,
};
pub use layout::{
    CELL_HALF, Cell, CellIdx, LARGE_MAZE, MEDIUM_MAZE, MazeGrid, MazeLayout, PARTICLE_OFFSET,
    PARTICLE_RADIUS, U_MAZE, WALL_OFFSET, free_square,
};
