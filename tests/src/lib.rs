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

/// Runs a Python `script` with `arg` as `sys.argv[1]`, with the test-only packages (h5py,
/// numpy, safetensors) that `cargo xtask test` installs and names in `SSD_TEST_PYTHONPATH`.
/// Returns `None`, after saying so, when that variable is not set (a plain `cargo test`).
pub fn run_test_python(script: &str, arg: &Path) -> Option<std::process::Output> {
    let Some(pythonpath) = std::env::var_os("SSD_TEST_PYTHONPATH") else {
        eprintln!(
            "SSD_TEST_PYTHONPATH is not set (run `cargo xtask test`): skipping the Python check"
        );
        return None;
    };
    let python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".into());
    let out = std::process::Command::new(&python)
        .env("PYTHONPATH", pythonpath)
        .arg("-c")
        .arg(script)
        .arg(arg)
        .output()
        .unwrap_or_else(|e| panic!("could not run {python}: {e}"));
    Some(out)
}
