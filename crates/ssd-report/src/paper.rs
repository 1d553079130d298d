//! The paper's SSD numbers, transcribed from the AAAI 2024 paper's LaTeX (the "SSD (Ours)"
//! columns). Every value here is the **paper's**, never ours: mean and standard error over the
//! paper's 5 training seeds.
//!
//! - Table 1 (`tab:maze`): Maze2D / Multi2D normalised score (x100);
//! - Table 2 (`tab:fetch_sr`): Fetch success rate; Table 3 (`tab:fetch_dr`): discounted return;
//! - the appendix's `tab:fetch_fd_appx`: Fetch final distance (lower is better);
//! - the target-value tables `tab:maze_ablation`, `tab:fetch_ablation_sr`,
//!   `tab:fetch_ablation_fd` and `tab:fetch_ablation_dr`;
//! - `tab:hyperparam`: the target value `v` of each experiment's main evaluation.
//!
//! The paper is not fully self-consistent: the Maze2D main values equal the target-value table at
//! the chosen `v`, but several Fetch main values do not (e.g. FetchPush's discounted return 19.84
//! is the target-value table's `v = 0.4`, not its chosen `v = 0.025` (17.49); FetchSlide's success
//! is 0.1 ± 0.07 in Table 2 and 0.1 ± 0.04 at `v = 0.05`). [`paper_value`] with `None` gives the
//! main tables' numbers and with `Some(v)` the target-value tables', as printed.

use crate::{Metric, Stat};

/// The number of training seeds behind every paper value.
pub const PAPER_SEEDS: usize = 5;

/// The target values of the paper's Maze2D target-value table (`tab:maze_ablation`).
pub const MAZE_TARGET_VALUES: [f64; 7] = [0.0125, 0.025, 0.05, 0.1, 0.2, 0.4, 0.8];

/// The target values of the paper's Fetch target-value tables (`tab:fetch_ablation_*`).
pub const FETCH_TARGET_VALUES: [f64; 7] = [0.025, 0.05, 0.1, 0.2, 0.4, 0.8, 1.0];

/// The Maze2D experiments, in the paper's order (U-Maze, Medium, Large).
pub const MAZE_EXPERIMENTS: [&str; 3] = ["maze2d-umaze", "maze2d-medium", "maze2d-large"];

/// The Fetch experiments, in the paper's order (Reach, PickAndPlace, Push, Slide).
pub const FETCH_EXPERIMENTS: [&str; 4] =
    ["fetch-reach", "fetch-pick-and-place", "fetch-push", "fetch-slide"];

/// The paper's name for an experiment in its tables (e.g. `"U-Maze"`, `"FetchPush"`).
pub fn experiment_label(experiment: &str) -> Option<&'static str> {
    Some(match experiment {
        "maze2d-umaze" => "U-Maze",
        "maze2d-medium" => "Medium",
        "maze2d-large" => "Large",
        "fetch-reach" => "FetchReach",
        "fetch-pick-and-place" => "FetchPickAndPlace",
        "fetch-push" => "FetchPush",
        "fetch-slide" => "FetchSlide",
        _ => return None,
    })
}

/// The paper's target value `v` for an experiment's main evaluation (`tab:hyperparam`).
pub fn paper_target_v(experiment: &str) -> Option<f64> {
    Some(match experiment {
        "maze2d-umaze" => 0.2,
        "maze2d-medium" => 0.05,
        "maze2d-large" => 0.1,
        "fetch-reach" => 1.0,
        "fetch-pick-and-place" => 0.2,
        "fetch-push" => 0.025,
        "fetch-slide" => 0.05,
        _ => return None,
    })
}

/// One SSD value of the paper's main tables: (experiment, metric, mean, standard error).
type PaperCell = (&'static str, Metric, f64, f64);

/// The paper's main tables, SSD column (Tables 1-3 and `tab:fetch_fd_appx`).
const PAPER_MAIN: [PaperCell; 18] = [
    // Table 1, Maze2D (single task).
    ("maze2d-umaze", Metric::MazeSingle, 144.6, 3.4),
    ("maze2d-medium", Metric::MazeSingle, 134.4, 6.1),
    ("maze2d-large", Metric::MazeSingle, 183.5, 8.6),
    // Table 1, Multi2D (multi task).
    ("maze2d-umaze", Metric::MazeMulti, 158.2, 4.5),
    ("maze2d-medium", Metric::MazeMulti, 155.2, 7.9),
    ("maze2d-large", Metric::MazeMulti, 192.9, 8.5),
    // Table 2, success rate.
    ("fetch-reach", Metric::FetchSuccess, 1.0, 0.0),
    ("fetch-pick-and-place", Metric::FetchSuccess, 0.9, 0.03),
    ("fetch-push", Metric::FetchSuccess, 0.97, 0.02),
    ("fetch-slide", Metric::FetchSuccess, 0.1, 0.07),
    // Table 3, discounted return.
    ("fetch-reach", Metric::FetchReturn, 29.18, 0.32),
    ("fetch-pick-and-place", Metric::FetchReturn, 18.0, 0.25),
    ("fetch-push", Metric::FetchReturn, 19.84, 0.50),
    ("fetch-slide", Metric::FetchReturn, 2.6, 0.94),
    // Appendix, final distance.
    ("fetch-reach", Metric::FetchFinalDistance, 0.029, 0.001),
    ("fetch-pick-and-place", Metric::FetchFinalDistance, 0.062, 0.010),
    ("fetch-push", Metric::FetchFinalDistance, 0.029, 0.001),
    ("fetch-slide", Metric::FetchFinalDistance, 0.375, 0.019),
];

/// The methods of the paper's main tables as the observations name them, in the tables' column
/// order: SSD first, then the paper's baselines (Table 1: IQL, Diffuser, its guided variants,
/// DD; Table 2: the Fetch methods).
pub const METHODS: [&str; 11] = [
    "ssd",
    "iql",
    "diffuser",
    "diffuser-her",
    "diffuser-am",
    "dd",
    "gcsl",
    "wgcsl",
    "gofar",
    "am",
    "ddpg",
];

/// A method's column heading (`"SSD"`, `"Diffuser"`, ...); `None` for an unknown method.
pub fn method_label(method: &str) -> Option<&'static str> {
    Some(match method {
        "ssd" => "SSD",
        "iql" => "IQL",
        "diffuser" => "Diffuser",
        "diffuser-her" => "Diffuser-HER",
        "diffuser-am" => "Diffuser-AM",
        "dd" => "DD",
        "gcsl" => "GCSL",
        "wgcsl" => "WGCSL",
        "gofar" => "GoFAR",
        "am" => "AM",
        "ddpg" => "DDPG",
        _ => return None,
    })
}

/// One baseline value of the paper's main tables: (method, experiment, metric, mean, standard
/// error; IQL's are printed without one).
type BaselineCell = (&'static str, &'static str, Metric, f64, f64);

/// The standard error of a paper value printed without one (IQL's Maze2D cells).
const NO_ERROR: f64 = f64::NAN;

/// The paper's Table 1 baseline columns (HDMI has no public code and stays out) and those of
/// Tables 2 and 3 and of the appendix's final distance.
const PAPER_BASELINES: [BaselineCell; 90] = [
    ("iql", "maze2d-umaze", Metric::MazeSingle, 47.4, NO_ERROR),
    ("iql", "maze2d-medium", Metric::MazeSingle, 34.9, NO_ERROR),
    ("iql", "maze2d-large", Metric::MazeSingle, 58.6, NO_ERROR),
    ("iql", "maze2d-umaze", Metric::MazeMulti, 24.8, NO_ERROR),
    ("iql", "maze2d-medium", Metric::MazeMulti, 12.1, NO_ERROR),
    ("iql", "maze2d-large", Metric::MazeMulti, 13.9, NO_ERROR),
    ("diffuser", "maze2d-umaze", Metric::MazeSingle, 113.9, 1.8),
    ("diffuser", "maze2d-medium", Metric::MazeSingle, 121.5, 2.7),
    ("diffuser", "maze2d-large", Metric::MazeSingle, 123.0, 6.4),
    ("diffuser", "maze2d-umaze", Metric::MazeMulti, 128.9, 1.8),
    ("diffuser", "maze2d-medium", Metric::MazeMulti, 127.2, 3.4),
    ("diffuser", "maze2d-large", Metric::MazeMulti, 132.1, 5.8),
    ("diffuser-her", "maze2d-umaze", Metric::MazeSingle, 125.4, 0.4),
    ("diffuser-her", "maze2d-medium", Metric::MazeSingle, 130.3, 2.3),
    ("diffuser-her", "maze2d-large", Metric::MazeSingle, 135.8, 8.5),
    ("diffuser-her", "maze2d-umaze", Metric::MazeMulti, 132.7, 2.4),
    ("diffuser-her", "maze2d-medium", Metric::MazeMulti, 133.0, 2.4),
    ("diffuser-her", "maze2d-large", Metric::MazeMulti, 139.2, 6.6),
    ("diffuser-am", "maze2d-umaze", Metric::MazeSingle, 121.4, 1.8),
    ("diffuser-am", "maze2d-medium", Metric::MazeSingle, 127.2, 3.1),
    ("diffuser-am", "maze2d-large", Metric::MazeSingle, 135.0, 3.3),
    ("diffuser-am", "maze2d-umaze", Metric::MazeMulti, 135.4, 2.0),
    ("diffuser-am", "maze2d-medium", Metric::MazeMulti, 137.8, 1.0),
    ("diffuser-am", "maze2d-large", Metric::MazeMulti, 145.7, 7.7),
    ("dd", "maze2d-umaze", Metric::MazeSingle, 116.2, 2.7),
    ("dd", "maze2d-medium", Metric::MazeSingle, 122.3, 2.1),
    ("dd", "maze2d-large", Metric::MazeSingle, 125.9, 1.6),
    ("dd", "maze2d-umaze", Metric::MazeMulti, 128.2, 2.1),
    ("dd", "maze2d-medium", Metric::MazeMulti, 129.7, 2.7),
    ("dd", "maze2d-large", Metric::MazeMulti, 130.5, 4.2),
    ("gcsl", "fetch-reach", Metric::FetchSuccess, 0.98, 0.05),
    ("gcsl", "fetch-pick-and-place", Metric::FetchSuccess, 0.54, 0.20),
    ("gcsl", "fetch-push", Metric::FetchSuccess, 0.72, 0.15),
    ("gcsl", "fetch-slide", Metric::FetchSuccess, 0.17, 0.13),
    ("wgcsl", "fetch-reach", Metric::FetchSuccess, 0.99, 0.01),
    ("wgcsl", "fetch-pick-and-place", Metric::FetchSuccess, 0.54, 0.16),
    ("wgcsl", "fetch-push", Metric::FetchSuccess, 0.76, 0.12),
    ("wgcsl", "fetch-slide", Metric::FetchSuccess, 0.18, 0.14),
    ("gofar", "fetch-reach", Metric::FetchSuccess, 1.0, 0.0),
    ("gofar", "fetch-pick-and-place", Metric::FetchSuccess, 0.84, 0.12),
    ("gofar", "fetch-push", Metric::FetchSuccess, 0.88, 0.09),
    ("gofar", "fetch-slide", Metric::FetchSuccess, 0.18, 0.12),
    ("am", "fetch-reach", Metric::FetchSuccess, 1.0, 0.0),
    ("am", "fetch-pick-and-place", Metric::FetchSuccess, 0.78, 0.15),
    ("am", "fetch-push", Metric::FetchSuccess, 0.67, 0.14),
    ("am", "fetch-slide", Metric::FetchSuccess, 0.11, 0.09),
    ("ddpg", "fetch-reach", Metric::FetchSuccess, 0.99, 0.02),
    ("ddpg", "fetch-pick-and-place", Metric::FetchSuccess, 0.81, 0.13),
    ("ddpg", "fetch-push", Metric::FetchSuccess, 0.65, 0.18),
    ("ddpg", "fetch-slide", Metric::FetchSuccess, 0.08, 0.11),
    ("gcsl", "fetch-reach", Metric::FetchReturn, 20.91, 2.78),
    ("gcsl", "fetch-pick-and-place", Metric::FetchReturn, 8.94, 3.09),
    ("gcsl", "fetch-push", Metric::FetchReturn, 13.4, 3.02),
    ("gcsl", "fetch-slide", Metric::FetchReturn, 1.75, 1.3),
    ("wgcsl", "fetch-reach", Metric::FetchReturn, 21.9, 2.13),
    ("wgcsl", "fetch-pick-and-place", Metric::FetchReturn, 9.84, 2.58),
    ("wgcsl", "fetch-push", Metric::FetchReturn, 14.7, 2.65),
    ("wgcsl", "fetch-slide", Metric::FetchReturn, 2.73, 1.64),
    ("gofar", "fetch-reach", Metric::FetchReturn, 28.2, 0.61),
    ("gofar", "fetch-pick-and-place", Metric::FetchReturn, 19.7, 2.57),
    ("gofar", "fetch-push", Metric::FetchReturn, 18.2, 3.0),
    ("gofar", "fetch-slide", Metric::FetchReturn, 2.47, 1.44),
    ("am", "fetch-reach", Metric::FetchReturn, 30.1, 0.32),
    ("am", "fetch-pick-and-place", Metric::FetchReturn, 18.4, 3.51),
    ("am", "fetch-push", Metric::FetchReturn, 14.0, 2.81),
    ("am", "fetch-slide", Metric::FetchReturn, 1.46, 1.38),
    ("ddpg", "fetch-reach", Metric::FetchReturn, 29.8, 0.59),
    ("ddpg", "fetch-pick-and-place", Metric::FetchReturn, 16.8, 3.1),
    ("ddpg", "fetch-push", Metric::FetchReturn, 12.5, 4.93),
    ("ddpg", "fetch-slide", Metric::FetchReturn, 1.08, 1.35),
    ("gcsl", "fetch-reach", Metric::FetchFinalDistance, 0.008, 0.008),
    ("gcsl", "fetch-pick-and-place", Metric::FetchFinalDistance, 0.108, 0.06),
    ("gcsl", "fetch-push", Metric::FetchFinalDistance, 0.042, 0.018),
    ("gcsl", "fetch-slide", Metric::FetchFinalDistance, 0.204, 0.05),
    ("wgcsl", "fetch-reach", Metric::FetchFinalDistance, 0.007, 0.004),
    ("wgcsl", "fetch-pick-and-place", Metric::FetchFinalDistance, 0.094, 0.043),
    ("wgcsl", "fetch-push", Metric::FetchFinalDistance, 0.041, 0.02),
    ("wgcsl", "fetch-slide", Metric::FetchFinalDistance, 0.173, 0.04),
    ("gofar", "fetch-reach", Metric::FetchFinalDistance, 0.018, 0.003),
    ("gofar", "fetch-pick-and-place", Metric::FetchFinalDistance, 0.036, 0.013),
    ("gofar", "fetch-push", Metric::FetchFinalDistance, 0.033, 0.008),
    ("gofar", "fetch-slide", Metric::FetchFinalDistance, 0.12, 0.02),
    ("am", "fetch-reach", Metric::FetchFinalDistance, 0.007, 0.001),
    ("am", "fetch-pick-and-place", Metric::FetchFinalDistance, 0.04, 0.02),
    ("am", "fetch-push", Metric::FetchFinalDistance, 0.07, 0.039),
    ("am", "fetch-slide", Metric::FetchFinalDistance, 0.198, 0.06),
    ("ddpg", "fetch-reach", Metric::FetchFinalDistance, 0.041, 0.005),
    ("ddpg", "fetch-pick-and-place", Metric::FetchFinalDistance, 0.043, 0.021),
    ("ddpg", "fetch-push", Metric::FetchFinalDistance, 0.06, 0.026),
    ("ddpg", "fetch-slide", Metric::FetchFinalDistance, 0.353, 0.25),
];

/// The averages the paper prints under its baseline columns: (method, metric, value).
const PAPER_BASELINE_AVERAGES: [(&str, Metric, f64); 25] = [
    ("iql", Metric::MazeSingle, 47.0),
    ("iql", Metric::MazeMulti, 16.9),
    ("diffuser", Metric::MazeSingle, 119.5),
    ("diffuser", Metric::MazeMulti, 129.4),
    ("diffuser-her", Metric::MazeSingle, 130.5),
    ("diffuser-her", Metric::MazeMulti, 135.0),
    ("diffuser-am", Metric::MazeSingle, 127.9),
    ("diffuser-am", Metric::MazeMulti, 139.6),
    ("dd", Metric::MazeSingle, 121.5),
    ("dd", Metric::MazeMulti, 129.5),
    ("gcsl", Metric::FetchSuccess, 0.60),
    ("wgcsl", Metric::FetchSuccess, 0.62),
    ("gofar", Metric::FetchSuccess, 0.73),
    ("am", Metric::FetchSuccess, 0.64),
    ("ddpg", Metric::FetchSuccess, 0.63),
    ("gcsl", Metric::FetchReturn, 11.25),
    ("wgcsl", Metric::FetchReturn, 12.29),
    ("gofar", Metric::FetchReturn, 17.14),
    ("am", Metric::FetchReturn, 16.00),
    ("ddpg", Metric::FetchReturn, 15.05),
    ("gcsl", Metric::FetchFinalDistance, 0.091),
    ("wgcsl", Metric::FetchFinalDistance, 0.079),
    ("gofar", Metric::FetchFinalDistance, 0.052),
    ("am", Metric::FetchFinalDistance, 0.079),
    ("ddpg", Metric::FetchFinalDistance, 0.124),
];

/// The paper's main-table value of `method` (`"ssd"` or a baseline) for an experiment and
/// metric; `None` where the paper prints none, a NaN standard error where it prints the value
/// alone (IQL's Maze2D cells).
pub fn paper_method_value(method: &str, experiment: &str, metric: Metric) -> Option<Stat> {
    if method == "ssd" {
        return paper_value(experiment, metric, None);
    }
    PAPER_BASELINES
        .iter()
        .find(|(m, e, k, ..)| *m == method && *e == experiment && *k == metric)
        .map(|&(.., mean, se)| paper_stat(mean, se))
}

/// The average the paper prints under `method`'s column of a main table.
pub fn paper_method_average(method: &str, metric: Metric) -> Option<f64> {
    if method == "ssd" {
        return paper_average(metric);
    }
    PAPER_BASELINE_AVERAGES.iter().find(|(m, k, _)| *m == method && *k == metric).map(|&(.., v)| v)
}

/// The averages the paper prints (without an error) under its main tables.
const PAPER_AVERAGES: [(Metric, f64); 5] = [
    (Metric::MazeSingle, 154.2),
    (Metric::MazeMulti, 168.8),
    (Metric::FetchSuccess, 0.74),
    (Metric::FetchReturn, 17.40),
    (Metric::FetchFinalDistance, 0.124),
];

/// One row of a paper target-value table: (experiment, metric, (mean, se) per target value).
type PaperSweep = (&'static str, Metric, [(f64, f64); 7]);

/// `tab:maze_ablation`, columns [`MAZE_TARGET_VALUES`].
const PAPER_MAZE_SWEEP: [PaperSweep; 6] = [
    (
        "maze2d-umaze",
        Metric::MazeSingle,
        [
            (142.1, 5.8),
            (134.7, 6.9),
            (142.1, 3.4),
            (149.1, 5.4),
            (144.6, 3.4),
            (150.3, 7.4),
            (135.7, 6.9),
        ],
    ),
    (
        "maze2d-medium",
        Metric::MazeSingle,
        [
            (131.4, 5.4),
            (137.3, 5.5),
            (134.4, 6.1),
            (134.5, 3.2),
            (129.5, 5.0),
            (128.2, 4.6),
            (130.1, 6.8),
        ],
    ),
    (
        "maze2d-large",
        Metric::MazeSingle,
        [
            (171.4, 7.7),
            (170.6, 4.2),
            (184.9, 9.8),
            (183.5, 8.6),
            (175.2, 12.7),
            (161.3, 8.8),
            (160.4, 12.1),
        ],
    ),
    (
        "maze2d-umaze",
        Metric::MazeMulti,
        [
            (147.7, 5.7),
            (150.3, 3.0),
            (147.3, 4.2),
            (149.1, 4.1),
            (158.2, 4.5),
            (144.7, 3.0),
            (145.8, 3.8),
        ],
    ),
    (
        "maze2d-medium",
        Metric::MazeMulti,
        [
            (145.5, 6.7),
            (143.4, 6.6),
            (155.2, 7.9),
            (152.0, 3.3),
            (144.7, 9.4),
            (152.1, 4.7),
            (143.9, 8.6),
        ],
    ),
    (
        "maze2d-large",
        Metric::MazeMulti,
        [
            (195.8, 12.0),
            (187.9, 10.2),
            (190.0, 9.9),
            (192.9, 8.5),
            (188.9, 13.3),
            (190.6, 7.5),
            (165.1, 5.3),
        ],
    ),
];

/// `tab:fetch_ablation_sr`, `tab:fetch_ablation_fd` and `tab:fetch_ablation_dr`, columns
/// [`FETCH_TARGET_VALUES`].
const PAPER_FETCH_SWEEP: [PaperSweep; 12] = [
    // Success rate.
    (
        "fetch-reach",
        Metric::FetchSuccess,
        [(0.6, 0.03), (0.8, 0.01), (0.4, 0.05), (0.8, 0.03), (0.6, 0.02), (1.0, 0.0), (1.0, 0.0)],
    ),
    (
        "fetch-pick-and-place",
        Metric::FetchSuccess,
        [
            (0.58, 0.05),
            (0.64, 0.09),
            (0.8, 0.06),
            (0.9, 0.03),
            (0.81, 0.02),
            (0.83, 0.05),
            (0.84, 0.04),
        ],
    ),
    (
        "fetch-push",
        Metric::FetchSuccess,
        [
            (0.97, 0.02),
            (0.93, 0.03),
            (0.94, 0.02),
            (0.9, 0.05),
            (0.96, 0.02),
            (0.75, 0.07),
            (0.74, 0.07),
        ],
    ),
    (
        "fetch-slide",
        Metric::FetchSuccess,
        [
            (0.07, 0.02),
            (0.1, 0.04),
            (0.07, 0.03),
            (0.07, 0.04),
            (0.05, 0.04),
            (0.0, 0.0),
            (0.0, 0.0),
        ],
    ),
    // Final distance.
    (
        "fetch-reach",
        Metric::FetchFinalDistance,
        [
            (0.077, 0.001),
            (0.063, 0.004),
            (0.067, 0.004),
            (0.052, 0.003),
            (0.090, 0.001),
            (0.032, 0.002),
            (0.027, 0.001),
        ],
    ),
    (
        "fetch-pick-and-place",
        Metric::FetchFinalDistance,
        [
            (0.149, 0.011),
            (0.132, 0.031),
            (0.084, 0.025),
            (0.062, 0.01),
            (0.116, 0.024),
            (0.095, 0.021),
            (0.096, 0.016),
        ],
    ),
    (
        "fetch-push",
        Metric::FetchFinalDistance,
        [
            (0.029, 0.001),
            (0.041, 0.008),
            (0.037, 0.007),
            (0.060, 0.011),
            (0.043, 0.01),
            (0.149, 0.04),
            (0.117, 0.031),
        ],
    ),
    (
        "fetch-slide",
        Metric::FetchFinalDistance,
        [
            (0.476, 0.056),
            (0.353, 0.05),
            (0.479, 0.05),
            (0.414, 0.04),
            (0.48, 0.03),
            (0.519, 0.03),
            (0.567, 0.04),
        ],
    ),
    // Discounted return.
    (
        "fetch-reach",
        Metric::FetchReturn,
        [
            (14.24, 0.46),
            (19.17, 0.36),
            (11.44, 0.92),
            (18.36, 0.89),
            (15.36, 0.79),
            (26.14, 0.92),
            (29.82, 0.84),
        ],
    ),
    (
        "fetch-pick-and-place",
        Metric::FetchReturn,
        [
            (9.62, 1.02),
            (11.50, 1.43),
            (14.25, 0.77),
            (17.95, 0.25),
            (15.59, 1.10),
            (18.04, 1.15),
            (17.95, 1.24),
        ],
    ),
    (
        "fetch-push",
        Metric::FetchReturn,
        [
            (17.49, 0.95),
            (15.64, 0.83),
            (18.94, 0.91),
            (17.37, 1.14),
            (19.84, 0.50),
            (16.2, 1.33),
            (16.08, 1.87),
        ],
    ),
    (
        "fetch-slide",
        Metric::FetchReturn,
        [
            (1.66, 0.57),
            (2.04, 0.49),
            (1.25, 0.34),
            (2.47, 1.01),
            (1.24, 0.64),
            (0.32, 0.16),
            (0.57, 0.11),
        ],
    ),
];

/// Whether two target values are the same up to a relative tolerance of 1e-6.
pub fn same_target_v(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-6 * a.abs().max(b.abs())
}

fn paper_stat(mean: f64, stderr: f64) -> Stat {
    Stat { mean, stderr, n: PAPER_SEEDS }
}

/// The paper's SSD value (mean, standard error over its 5 seeds) for an experiment and metric:
/// with `target_v == None` the main tables' value, otherwise the target-value table's column for
/// that `v` (matched with a relative tolerance of 1e-6). `None` when the paper has no such value.
pub fn paper_value(experiment: &str, metric: Metric, target_v: Option<f64>) -> Option<Stat> {
    match target_v {
        None => PAPER_MAIN
            .iter()
            .find(|(e, m, ..)| *e == experiment && *m == metric)
            .map(|&(_, _, mean, se)| paper_stat(mean, se)),
        Some(v) => {
            let grid = if metric.is_maze() { &MAZE_TARGET_VALUES } else { &FETCH_TARGET_VALUES };
            let column = grid.iter().position(|&g| same_target_v(g, v))?;
            PAPER_MAZE_SWEEP
                .iter()
                .chain(&PAPER_FETCH_SWEEP)
                .find(|(e, m, _)| *e == experiment && *m == metric)
                .map(|(_, _, values)| paper_stat(values[column].0, values[column].1))
        }
    }
}

/// The average the paper prints under a main table for a metric (over the 3 mazes or the 4 Fetch
/// tasks). The paper gives no error for its averages.
pub fn paper_average(metric: Metric) -> Option<f64> {
    PAPER_AVERAGES.iter().find(|(m, _)| *m == metric).map(|&(_, v)| v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(s: Option<Stat>, mean: f64, stderr: f64) -> bool {
        s.is_some_and(|s| (s.mean - mean).abs() < 1e-12 && (s.stderr - stderr).abs() < 1e-12)
    }

    #[test]
    fn spot_checks_against_the_paper() {
        let diffuser = paper_method_value("diffuser", "maze2d-umaze", Metric::MazeSingle);
        assert!(close(diffuser, 113.9, 1.8));
        assert!(close(paper_method_value("gofar", "fetch-push", Metric::FetchSuccess), 0.88, 0.09));
        assert!(close(paper_method_value("gcsl", "fetch-push", Metric::FetchReturn), 13.4, 3.02));
        let slide = paper_method_value("ddpg", "fetch-slide", Metric::FetchFinalDistance);
        assert!(close(slide, 0.353, 0.25));
        assert!(paper_method_value("gcsl", "maze2d-umaze", Metric::MazeSingle).is_none());
        assert_eq!(paper_method_average("dd", Metric::MazeMulti), Some(129.5));
        assert!(METHODS.iter().all(|m| method_label(m).is_some()));
        assert!(close(paper_value("maze2d-large", Metric::MazeMulti, None), 192.9, 8.5));
        assert!(close(paper_value("maze2d-umaze", Metric::MazeSingle, None), 144.6, 3.4));
        assert!(close(paper_value("fetch-push", Metric::FetchSuccess, Some(0.4)), 0.96, 0.02));
        assert!(close(paper_value("fetch-slide", Metric::FetchReturn, None), 2.6, 0.94));
        assert!(close(
            paper_value("fetch-slide", Metric::FetchFinalDistance, Some(1.0)),
            0.567,
            0.04
        ));
        assert!(close(paper_value("maze2d-large", Metric::MazeMulti, Some(0.0125)), 195.8, 12.0));
        assert_eq!(paper_value("maze2d-umaze", Metric::MazeSingle, None).unwrap().n, 5);
        assert!(paper_value("fetch-push", Metric::MazeSingle, None).is_none());
        assert!(paper_value("fetch-push", Metric::FetchSuccess, Some(0.3)).is_none());
        // 0.0125 is on the Maze grid only.
        assert!(paper_value("fetch-push", Metric::FetchSuccess, Some(0.0125)).is_none());
        assert_eq!(paper_average(Metric::FetchReturn), Some(17.40));
    }

    #[test]
    fn maze_main_values_are_the_sweep_at_the_chosen_v() {
        for e in MAZE_EXPERIMENTS {
            for m in [Metric::MazeSingle, Metric::MazeMulti] {
                let v = paper_target_v(e);
                assert_eq!(paper_value(e, m, None), paper_value(e, m, v), "{e} {m:?}");
            }
        }
    }

    #[test]
    fn target_values_match_with_a_relative_tolerance() {
        assert!(same_target_v(0.05, 0.05 * (1.0 + 5e-7)));
        assert!(!same_target_v(0.05, 0.05 * (1.0 + 5e-6)));
        assert_eq!(paper_target_v("fetch-push"), Some(0.025));
        assert_eq!(paper_target_v("maze2d-open"), None);
    }

    #[test]
    fn the_printed_averages_are_the_means_of_the_rows() {
        for m in [
            Metric::MazeSingle,
            Metric::MazeMulti,
            Metric::FetchSuccess,
            Metric::FetchReturn,
            Metric::FetchFinalDistance,
        ] {
            let experiments: &[&str] =
                if m.is_maze() { &MAZE_EXPERIMENTS } else { &FETCH_EXPERIMENTS };
            let mean =
                experiments.iter().map(|e| paper_value(e, m, None).unwrap().mean).sum::<f64>()
                    / experiments.len() as f64;
            // The paper rounds its averages to the digits it prints.
            let half_digit = 0.5 * 10f64.powi(-(m.decimals() as i32)) + 1e-9;
            assert!((mean - paper_average(m).unwrap()).abs() <= half_digit, "{m:?} {mean}");
        }
    }
}
