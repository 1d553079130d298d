//! Cross-crate tests of the SSD workspace live in `tests/tests/`; this library only holds the
//! helpers they share.

use std::path::{Path, PathBuf};

use ssd_env::{Maze2dCollectConfig, MazeLayout, collect_maze2d};
use ssd_train::datasets::{maze2d_attributes, maze2d_dataset};

/// Generates `n` samples of `layout` with `seed` and writes them to `dir/<name>`, as
/// `ssd gen-data` does. Returns the path and the config used.
pub fn write_maze_dataset(
    dir: &Path,
    name: &str,
    layout: MazeLayout,
    n: usize,
    seed: u64,
) -> (PathBuf, Maze2dCollectConfig) {
    let config = Maze2dCollectConfig { n_samples: n, seed, ..Maze2dCollectConfig::d4rl(layout) };
    let data = maze2d_dataset(collect_maze2d(&config, usize::MAX, |_| {}).expect("collect"));
    let path = dir.join(name);
    data.write(&path, &maze2d_attributes(&config)).expect("write");
    (path, config)
}
