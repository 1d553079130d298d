//! The Maze2D dataset pipeline across crates: ssd-env collects, ssd-data writes and reads the
//! HDF5 file, and the replay of ssd-train checks it against the simulator.

use ssd_data::{D4rlDataset, read_attributes};
use ssd_env::MazeLayout;
use ssd_tests::write_maze_dataset;
use ssd_train::datasets::replay_maze2d;

#[test]
fn generated_files_read_back_with_d4rl_shapes_and_replay_exactly() {
    let dir = tempfile::tempdir().unwrap();
    for (layout, n) in
        [(MazeLayout::Umaze, 50_000), (MazeLayout::Medium, 30_000), (MazeLayout::Large, 30_000)]
    {
        let (path, config) =
            write_maze_dataset(dir.path(), &format!("{layout}.hdf5"), layout, n, 1);
        let data = D4rlDataset::read(&path).unwrap();
        assert_eq!(data.observations.shape(), [n, 4]);
        assert_eq!(data.actions.shape(), [n, 2]);
        assert_eq!(data.rewards.len(), n);
        assert_eq!(data.terminals.len(), n);
        assert_eq!(data.timeouts.len(), n);
        for key in ["goal", "qpos", "qvel"] {
            assert_eq!(data.infos[key].shape(), [n, 2], "infos/{key}");
        }
        assert!(data.terminals.iter().all(|&t| !t), "Maze2D has no terminal states");
        assert!(data.actions.iter().all(|a| (-1.0..=1.0).contains(a)));
        let attrs = read_attributes(&path).unwrap();
        assert_eq!(attrs["env"], layout.name());
        assert_eq!(attrs["seed"], "1");
        assert_eq!(attrs["samples"], n.to_string());
        assert_eq!(attrs["action_noise"], config.action_noise.to_string());

        let report = replay_maze2d(&data, layout, &path, 2).unwrap();
        let one_step = report.max_one_step();
        let qpos_step = report.segments.iter().map(|s| s.one_step.qpos).fold(0.0, f64::max);
        let within = report.segments.iter().filter(|s| s.one_step.max() < 1e-5).count();
        let mut drift: Vec<f64> = report.segments.iter().map(|s| s.open_loop.max()).collect();
        drift.sort_by(f64::total_cmp);
        let median = drift[drift.len() / 2];
        eprintln!(
            "{layout}: {} segments, one-step max {one_step:.2e} ({within} within 1e-5), \
             open-loop median {median:.2e}, max {:.2e}",
            drift.len(),
            report.max_open_loop()
        );
        // States are stored as f32 (as in D4RL): one step from a recorded state reproduces the
        // next recorded state to f32 rounding, except for velocities at the rare steps where the
        // rounding moves a wall contact across its activation margin; open loop, the rounding
        // grows along a segment.
        assert!(qpos_step < 2e-6, "{layout}: one-step qpos deviation {qpos_step:e}");
        assert!(one_step < 1e-4, "{layout}: one-step deviation {one_step:e}");
        let share = within as f64 / report.segments.len() as f64;
        assert!(share >= 0.97, "{layout}: only {within} segments within 1e-5");
        assert!(median < 2e-6, "{layout}: median open-loop deviation {median:e}");
        assert!(report.max_open_loop() < 1e-3, "{layout}: {:e}", report.max_open_loop());
        // Every row whose observation is not qpos++qvel is D4RL's stale row after a timeout.
        assert_eq!(report.obs_state_mismatches, report.stale_after_timeout);
        assert!(report.stale_after_timeout > 0);
    }
}

#[test]
fn replay_detects_a_tampered_action() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = write_maze_dataset(dir.path(), "u.hdf5", MazeLayout::Umaze, 5_000, 2);
    let mut data = D4rlDataset::read(&path).unwrap();
    let clean = replay_maze2d(&data, MazeLayout::Umaze, &path, 1).unwrap().max_one_step();
    let row = 2_500;
    data.actions[[row, 0]] = -data.actions[[row, 0]] - 0.5_f32.copysign(data.actions[[row, 0]]);
    let report = replay_maze2d(&data, MazeLayout::Umaze, &path, 1).unwrap();
    let worst = report
        .segments
        .iter()
        .max_by(|a, b| a.one_step.max().total_cmp(&b.one_step.max()))
        .unwrap();
    assert!(worst.one_step.max() > 1e-3, "tampering went unnoticed: {worst:?} (clean {clean:e})");
    assert!((worst.start..worst.start + worst.len).contains(&row), "{worst:?}");
}

#[test]
fn same_seed_writes_the_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (a, _) = write_maze_dataset(dir.path(), "a.hdf5", MazeLayout::Medium, 20_000, 9);
    let (b, _) = write_maze_dataset(dir.path(), "b.hdf5", MazeLayout::Medium, 20_000, 9);
    let (c, _) = write_maze_dataset(dir.path(), "c.hdf5", MazeLayout::Medium, 20_000, 10);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    let (da, dc) = (D4rlDataset::read(&a).unwrap(), D4rlDataset::read(&c).unwrap());
    assert_ne!(da.observations, dc.observations);
}

#[test]
fn wrong_maze_fails_replay() {
    // Replaying umaze data in the large maze runs into walls where the umaze had none.
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = write_maze_dataset(dir.path(), "u.hdf5", MazeLayout::Umaze, 20_000, 3);
    let data = D4rlDataset::read(&path).unwrap();
    let report = replay_maze2d(&data, MazeLayout::Large, &path, 2).unwrap();
    assert!(report.max_one_step() > 1e-2, "{}", report.max_one_step());
}

/// h5py (the reader D4RL users have) sees D4RL's keys, dtypes and compression in our files.
/// `cargo xtask test` installs h5py into .tools/py-test and sets SSD_TEST_PYTHONPATH.
#[test]
fn h5py_reads_our_files_like_d4rl_files() {
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = write_maze_dataset(dir.path(), "u.hdf5", MazeLayout::Umaze, 10_000, 4);
    let data = D4rlDataset::read(&path).unwrap();
    let script = r#"
import sys, h5py, numpy as np
f = h5py.File(sys.argv[1], "r")
for key, dtype, ndim in [("observations", "float32", 2), ("actions", "float32", 2),
                         ("rewards", "float32", 1), ("terminals", "bool", 1), ("timeouts", "bool", 1),
                         ("infos/goal", "float32", 2), ("infos/qpos", "float32", 2), ("infos/qvel", "float32", 2)]:
    d = f[key]
    assert str(d.dtype) == dtype, (key, d.dtype)
    assert d.ndim == ndim, (key, d.shape)
    assert d.compression == "gzip", (key, d.compression)
obs = f["observations"][:]
print(obs.shape[0], int(f["timeouts"][:].sum()), repr(float(obs.astype(np.float64).sum())), f.attrs["env"])
"#;
    let Some(out) = ssd_tests::run_test_python(script, &path) else { return };
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "h5py check failed: {}{stdout}",
        String::from_utf8_lossy(&out.stderr)
    );
    let fields: Vec<&str> = stdout.split_whitespace().collect();
    assert_eq!(fields[0], "10000");
    assert_eq!(fields[1], data.timeouts.iter().filter(|&&t| t).count().to_string());
    let sum: f64 = data.observations.iter().map(|&v| v as f64).sum();
    let py_sum: f64 = fields[2].parse().unwrap();
    assert!((sum - py_sum).abs() <= 1e-9 * sum.abs().max(1.0), "{sum} vs {py_sum}");
    assert_eq!(fields[3], "maze2d-umaze");
}
