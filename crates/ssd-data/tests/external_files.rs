//! Files made elsewhere: a D4RL file written by h5py exactly as D4RL's scripts write them, and
//! Fetch data in GoFAR's layout.

use std::path::Path;
use std::sync::{Mutex, MutexGuard};

use ssd_data::{
    Attributes, D4rlDataset, EpisodeStore, FetchDataset, GoalMap, Segmentation, StaleObservations,
};

/// HDF5 opens files without close-on-exec and locks them: the Python child of one test, started
/// while another test has a file open, inherits the descriptor and its lock until it exits, and
/// that file's next open fails with "unable to lock file". The tests take turns through this
/// lock: the Python test only while it starts its child, the others for their whole body.
static HDF5_OR_SPAWN: Mutex<()> = Mutex::new(());

fn hdf5_turn() -> MutexGuard<'static, ()> {
    HDF5_OR_SPAWN.lock().unwrap_or_else(|e| e.into_inner())
}

/// D4RL's `generate_maze2d_datasets.py` ends with
/// `dataset.create_dataset(k, data=npify(data[k]), compression='gzip')` for every key, floats as
/// float32 and flags as numpy bool; `infos/goal` etc. create the nested group. This writes such a
/// file with values we can predict. `cargo xtask test` provides h5py (SSD_TEST_PYTHONPATH).
#[test]
fn reads_a_d4rl_file_written_by_h5py() {
    let Some(pythonpath) = std::env::var_os("SSD_TEST_PYTHONPATH") else {
        eprintln!(
            "SSD_TEST_PYTHONPATH is not set (run `cargo xtask test`): skipping the h5py check"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("maze2d-like-v1.hdf5");
    let script = r#"
import sys, h5py, numpy as np
n = 1000
t = np.arange(n, dtype=np.float64)
obs = np.stack([t * 0.25, -t, t % 7, t / 3.0], axis=1)
data = {
    "observations": obs.astype(np.float32),
    "actions": np.stack([np.sin(t), np.cos(t)], axis=1).astype(np.float32),
    "rewards": (t % 10 == 0).astype(np.float32),
    "terminals": np.zeros(n, dtype=np.bool_),
    "timeouts": (t % 100 == 99),
    "infos/goal": np.ones((n, 2), dtype=np.float32),
    "infos/qpos": obs[:, :2].astype(np.float32),
    "infos/qvel": obs[:, 2:].astype(np.float32),
}
with h5py.File(sys.argv[1], "w") as f:
    for k, v in data.items():
        f.create_dataset(k, data=v, compression="gzip")
"#;
    let child = {
        let _turn = hdf5_turn();
        std::process::Command::new(std::env::var("PYTHON").unwrap_or_else(|_| "python3".into()))
            .env("PYTHONPATH", pythonpath)
            .arg("-c")
            .arg(script)
            .arg(&path)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
    };
    let out = child.and_then(|c| c.wait_with_output()).expect("python3 runs");
    assert!(out.status.success(), "h5py failed: {}", String::from_utf8_lossy(&out.stderr));

    let data = D4rlDataset::read(&path).unwrap();
    assert_eq!(data.len(), 1000);
    for t in [0usize, 1, 537, 999] {
        let tf = t as f64;
        let expected = [tf * 0.25, -tf, (t % 7) as f64, tf / 3.0].map(|v| v as f32);
        assert_eq!(data.observations.row(t).to_vec(), expected, "row {t}");
        assert_eq!(data.actions[[t, 0]], tf.sin() as f32);
        assert_eq!(data.rewards[t], if t % 10 == 0 { 1.0 } else { 0.0 });
        assert_eq!(data.timeouts[t], t % 100 == 99);
    }
    assert!(data.terminals.iter().all(|&x| !x));
    assert_eq!(data.infos.keys().collect::<Vec<_>>(), ["goal", "qpos", "qvel"]);
    assert_eq!(data.timeout_segments().len(), 10);

    // And on into training episodes, the stale-row repair finding nothing to do.
    let store = EpisodeStore::from_d4rl(
        data,
        &Segmentation::Timeouts { max_len: None },
        StaleObservations::Repair,
        &path,
    )
    .unwrap();
    assert_eq!(store.episodes().len(), 10);
    assert_eq!(store.observation(537)[0], 537.0 * 0.25);
}

fn fetch(n: usize, t: usize, obs_dim: usize) -> FetchDataset {
    let f = |len: usize, scale: f32| (0..len).map(|i| i as f32 * scale).collect::<Vec<f32>>();
    FetchDataset {
        n_episodes: n,
        obs_per_episode: t,
        obs_dim,
        o: f(n * t * obs_dim, 0.01),
        ag: f(n * t * 3, 0.1),
        g: f(n * (t - 1) * 3, 0.2),
        u: f(n * (t - 1) * 4, -0.001),
    }
}

#[test]
fn fetch_files_round_trip_and_become_episodes() {
    let _turn = hdf5_turn();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("push.hdf5");
    let data = fetch(6, 50, 25);
    data.write(&path, &Attributes::from([("task".into(), "FetchPush".into())])).unwrap();
    let back = FetchDataset::read(&path).unwrap();
    assert_eq!(back, data);
    let keys: Vec<String> =
        ssd_data::list_entries(&path).unwrap().into_iter().map(|e| e.key).collect();
    assert_eq!(keys, ["ag", "g", "o", "u"]);

    // The SSD authors keep the first 11 observation dims for object tasks.
    let store = EpisodeStore::from_fetch(&back, Some(11), GoalMap::fetch_object(), &path).unwrap();
    assert_eq!(store.obs_dim(), 11);
    assert_eq!(store.act_dim(), 4);
    assert_eq!(store.episodes().len(), 6);
    assert!(store.episodes().iter().all(|e| e.len() == 49));
    // Row 49 is episode 1, step 0: observation o[1, 0, :11], action u[1, 0].
    assert_eq!(store.observation(49), &data.o[50 * 25..50 * 25 + 11]);
    assert_eq!(store.action(49), &data.u[49 * 4..50 * 4]);
}

#[test]
fn fetch_shape_errors_name_the_key() {
    let _turn = hdf5_turn();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.hdf5");
    let mut data = fetch(2, 50, 10);
    data.u.truncate(2 * 48 * 4);
    let err = data.write(&path, &Attributes::new()).unwrap_err();
    assert!(err.to_string().contains("'u'"), "{err}");

    // A file whose actions have the wrong episode length (its own path, closed explicitly
    // before it is read).
    let path = dir.path().join("bad-u.hdf5");
    let file = hdf5::File::create(&path).unwrap();
    for (key, shape) in
        [("o", [2, 50, 10]), ("ag", [2, 50, 3]), ("g", [2, 49, 3]), ("u", [2, 48, 4])]
    {
        let arr = ndarray::Array3::<f32>::zeros(shape);
        file.new_dataset_builder().with_data(&arr).create(key).unwrap();
    }
    file.close().unwrap();
    let err = FetchDataset::read(&path).unwrap_err();
    assert!(err.to_string().contains("bad-u.hdf5") && err.to_string().contains("'u'"), "{err}");
    assert!(err.to_string().contains("[2, 49, 4]"), "{err}");
    assert!(FetchDataset::read(Path::new("/nonexistent.hdf5")).is_err());
}
