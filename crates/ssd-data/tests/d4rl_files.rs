//! Reading and writing D4RL-layout files, good and malformed.

use std::path::{Path, PathBuf};

use ndarray::{Array1, Array2};
use ssd_data::{Attributes, D4rlDataset, DataError, list_entries};

fn sample(n: usize) -> D4rlDataset {
    let obs = Array2::from_shape_fn((n, 4), |(i, j)| (i * 4 + j) as f32 * 0.25);
    D4rlDataset {
        observations: obs,
        actions: Array2::from_shape_fn((n, 2), |(i, j)| ((i + j) % 3) as f32 - 1.0),
        rewards: Array1::from_shape_fn(n, |i| (i % 5 == 0) as u8 as f32),
        terminals: Array1::from(vec![false; n]),
        timeouts: Array1::from_shape_fn(n, |i| i % 7 == 6),
        infos: [
            ("goal".to_string(), Array2::from_elem((n, 2), 1.5)),
            ("qpos".to_string(), Array2::from_elem((n, 2), -0.5)),
        ]
        .into(),
    }
}

fn write_sample(dir: &Path, name: &str, n: usize) -> PathBuf {
    let path = dir.join(name);
    sample(n).write(&path, &Attributes::from([("seed".into(), "3".into())])).unwrap();
    path
}

/// Writes a file with the given float datasets (key, rows, cols) and bool datasets (key, rows).
fn write_raw(path: &Path, floats: &[(&str, usize, usize)], bools: &[(&str, usize)]) {
    let file = hdf5::File::create(path).unwrap();
    for &(key, rows, cols) in floats {
        let arr = Array2::<f32>::zeros((rows, cols));
        file.new_dataset_builder().with_data(&arr).create(key).unwrap();
    }
    for &(key, rows) in bools {
        let arr = Array1::from(vec![false; rows]);
        file.new_dataset_builder().with_data(&arr).create(key).unwrap();
    }
}

const GOOD_FLOATS: [(&str, usize, usize); 3] =
    [("observations", 10, 4), ("actions", 10, 2), ("rewards", 10, 1)];

#[test]
fn round_trip_keeps_every_array_and_attribute() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_sample(dir.path(), "a.hdf5", 1000);
    let back = D4rlDataset::read(&path).unwrap();
    assert_eq!(back, sample(1000));
    assert_eq!(ssd_data::read_attributes(&path).unwrap()["seed"], "3");
}

#[test]
fn files_use_d4rl_keys_dtypes_and_gzip() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_sample(dir.path(), "a.hdf5", 100);
    let entries = list_entries(&path).unwrap();
    let keys: Vec<&str> = entries.iter().map(|e| e.key.as_str()).collect();
    assert_eq!(
        keys,
        ["actions", "infos/goal", "infos/qpos", "observations", "rewards", "terminals", "timeouts"]
    );
    for e in &entries {
        let expected = if e.key == "terminals" || e.key == "timeouts" { "bool" } else { "float32" };
        assert_eq!(e.dtype, expected, "{}", e.key);
        assert!(e.filters.iter().any(|f| f.contains("Deflate")), "{}: {:?}", e.key, e.filters);
    }
    let obs = entries.iter().find(|e| e.key == "observations").unwrap();
    assert_eq!(obs.shape, vec![100, 4]);
}

#[test]
fn same_data_same_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let a = std::fs::read(write_sample(dir.path(), "a.hdf5", 500)).unwrap();
    let b = std::fs::read(write_sample(dir.path(), "b.hdf5", 500)).unwrap();
    assert_eq!(a, b);
}

#[test]
fn missing_file_is_named() {
    let err = D4rlDataset::read("/nonexistent/maze.hdf5").unwrap_err();
    assert!(matches!(err, DataError::NotFound { .. }), "{err}");
    assert!(err.to_string().contains("/nonexistent/maze.hdf5"), "{err}");
}

#[test]
fn not_hdf5_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notes.hdf5");
    std::fs::write(&path, "observations,actions\n1,2\n").unwrap();
    let err = D4rlDataset::read(&path).unwrap_err();
    assert!(matches!(err, DataError::NotHdf5 { .. }), "{err}");
    assert!(err.to_string().contains("notes.hdf5"), "{err}");
}

#[test]
fn truncated_file_is_an_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_sample(dir.path(), "cut.hdf5", 200_000);
    let bytes = std::fs::read(&path).unwrap();
    for keep in [bytes.len() / 2, bytes.len() - 100, 4096] {
        std::fs::write(&path, &bytes[..keep]).unwrap();
        let err = D4rlDataset::read(&path).unwrap_err();
        assert!(
            matches!(err, DataError::Corrupt { .. } | DataError::Hdf5 { .. }),
            "kept {keep} bytes: {err}"
        );
        assert!(err.to_string().contains("cut.hdf5"), "{err}");
    }
}

#[test]
fn missing_key_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nokey.hdf5");
    write_raw(&path, &GOOD_FLOATS, &[("terminals", 10)]);
    let err = D4rlDataset::read(&path).unwrap_err();
    match &err {
        DataError::MissingKey { key, path: p } => {
            assert_eq!(key, "timeouts");
            assert_eq!(p, &path);
        }
        other => panic!("expected MissingKey, got {other}"),
    }
    let info = D4rlDataset::read(write_sample(dir.path(), "ok.hdf5", 10)).unwrap();
    let err = info.info("qvel", &path).unwrap_err();
    assert!(err.to_string().contains("infos/qvel"), "{err}");
}

#[test]
fn wrong_row_count_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rows.hdf5");
    write_raw(
        &path,
        &[("observations", 10, 4), ("actions", 9, 2), ("rewards", 10, 1)],
        &[("terminals", 10), ("timeouts", 10)],
    );
    let err = D4rlDataset::read(&path).unwrap_err();
    match &err {
        DataError::Shape { key, found, .. } => {
            assert_eq!(key, "actions");
            assert_eq!(found, &vec![9, 2]);
        }
        other => panic!("expected Shape, got {other}"),
    }
}

#[test]
fn wrong_rank_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rank.hdf5");
    write_raw(&path, &GOOD_FLOATS, &[("terminals", 10), ("timeouts", 10)]);
    let file = hdf5::File::open_rw(&path).unwrap();
    file.unlink("observations").unwrap();
    let cube = ndarray::Array3::<f32>::zeros((10, 2, 2));
    file.new_dataset_builder().with_data(&cube).create("observations").unwrap();
    drop(file);
    let err = D4rlDataset::read(&path).unwrap_err();
    assert!(matches!(&err, DataError::Shape { key, .. } if key == "observations"), "{err}");
}

#[test]
fn wrong_dtype_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("dtype.hdf5");
    write_raw(&path, &GOOD_FLOATS[1..], &[("terminals", 10), ("timeouts", 10)]);
    let file = hdf5::File::open_rw(&path).unwrap();
    let ints = Array2::<i32>::zeros((10, 4));
    file.new_dataset_builder().with_data(&ints).create("observations").unwrap();
    drop(file);
    let err = D4rlDataset::read(&path).unwrap_err();
    match &err {
        DataError::Dtype { key, found, .. } => {
            assert_eq!(key, "observations");
            assert_eq!(found, "int32");
        }
        other => panic!("expected Dtype, got {other}"),
    }
}

#[test]
fn nan_is_named_with_its_row() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("nan.hdf5");
    let mut data = sample(20);
    data.actions[[13, 1]] = f32::NAN;
    let err = data.write(&path, &Attributes::new()).unwrap_err();
    assert!(matches!(&err, DataError::NonFinite { key, row: 13, .. } if key == "actions"), "{err}");
    assert!(!path.exists(), "a rejected write must not leave a file");

    // The same check on read, for files made elsewhere.
    write_raw(&path, &GOOD_FLOATS, &[("terminals", 10), ("timeouts", 10)]);
    let file = hdf5::File::open_rw(&path).unwrap();
    file.unlink("rewards").unwrap();
    let mut rewards = Array1::<f32>::zeros(10);
    rewards[4] = f32::INFINITY;
    file.new_dataset_builder().with_data(&rewards).create("rewards").unwrap();
    drop(file);
    let err = D4rlDataset::read(&path).unwrap_err();
    assert!(matches!(&err, DataError::NonFinite { key, row: 4, .. } if key == "rewards"), "{err}");
}

#[test]
fn integer_flags_are_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flags.hdf5");
    write_raw(&path, &GOOD_FLOATS, &[("terminals", 10)]);
    let file = hdf5::File::open_rw(&path).unwrap();
    let flags = Array1::from_shape_fn(10, |i| (i == 4) as u8);
    file.new_dataset_builder().with_data(&flags).create("timeouts").unwrap();
    drop(file);
    let data = D4rlDataset::read(&path).unwrap();
    assert_eq!(data.timeout_segments(), vec![0..5, 5..10]);
}

#[test]
fn failed_write_keeps_the_old_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_sample(dir.path(), "keep.hdf5", 50);
    let before = std::fs::read(&path).unwrap();
    let mut bad = sample(50);
    bad.observations[[0, 0]] = f32::NAN;
    assert!(bad.write(&path, &Attributes::new()).is_err());
    assert_eq!(std::fs::read(&path).unwrap(), before);
    let leftovers: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(leftovers.len(), 1, "no temporary files are left behind");
}

/// HDF5 1.14 loops forever reading a string attribute whose global heap collection was zeroed
/// past its header (found by the fuzzer in ssd-train's tests); the read says the file is
/// damaged instead, at once.
#[test]
fn a_zeroed_global_heap_is_damage_not_a_hang() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_sample(dir.path(), "a.hdf5", 100);
    let mut bytes = std::fs::read(&path).unwrap();
    let at = bytes.windows(4).position(|w| w == b"GCOL").expect("string attributes live there");
    bytes[at + 16..at + 64].fill(0);
    std::fs::write(&path, bytes).unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || tx.send(ssd_data::read_attributes(&path).map(|_| ())).unwrap());
    let result = rx.recv_timeout(std::time::Duration::from_secs(20)).expect("no hang");
    let e = result.unwrap_err();
    assert!(matches!(e, DataError::Corrupt { .. }), "{e}");
    assert!(e.to_string().contains("global heap collection"), "{e}");
}
