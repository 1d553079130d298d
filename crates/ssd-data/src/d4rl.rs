//! D4RL-layout HDF5 files: the released Maze2D files and the ones `gen-data` writes.
//!
//! Layout (as in the released files): `observations` `[N, obs_dim]` f32, `actions`
//! `[N, act_dim]` f32, `rewards` `[N]` f32, `terminals` `[N]` bool, `timeouts` `[N]` bool, and
//! per-step extras under `infos/` (Maze2D: `infos/goal`, `infos/qpos`, `infos/qvel`, each
//! `[N, 2]`), all gzip-compressed. Booleans are stored as h5py stores numpy's `bool`: an 8-bit
//! enum with members `FALSE = 0` and `TRUE = 1`.

use std::collections::BTreeMap;
use std::io::Read;
use std::ops::Range;
use std::path::{Path, PathBuf};

use hdf5::types::{TypeDescriptor, VarLenUnicode};
use ndarray::{Array1, Array2, ArrayView2, Axis};

use crate::error::{DataError, Result};

/// The group holding the per-step extras.
pub const INFOS: &str = "infos";
/// gzip level of every dataset we write (h5py's default for `compression="gzip"`).
pub const GZIP_LEVEL: u8 = 4;
/// Rows per chunk of every dataset we write.
pub const CHUNK_ROWS: usize = 65_536;

const HDF5_SIGNATURE: [u8; 8] = [0x89, b'H', b'D', b'F', b'\r', b'\n', 0x1a, b'\n'];

/// An offline dataset in D4RL's layout, held in memory as contiguous arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct D4rlDataset {
    /// `[N, obs_dim]`
    pub observations: Array2<f32>,
    /// `[N, act_dim]`
    pub actions: Array2<f32>,
    /// `[N]`
    pub rewards: Array1<f32>,
    /// `[N]` true at terminal states (none in Maze2D).
    pub terminals: Array1<bool>,
    /// `[N]` true at the last step of a segment (Maze2D: where a navigation goal ended).
    pub timeouts: Array1<bool>,
    /// `infos/<name>` → `[N, k]`; a 1-D dataset `[N]` is read as `[N, 1]`.
    pub infos: BTreeMap<String, Array2<f32>>,
}

/// File-level attributes: provenance of a generated file (generator, seed, parameters).
pub type Attributes = BTreeMap<String, String>;

impl D4rlDataset {
    /// Number of steps `N`.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether there are no steps.
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// `infos/<name>`, or [`DataError::MissingKey`] naming `path`.
    pub fn info(&self, name: &str, path: &Path) -> Result<&Array2<f32>> {
        self.infos.get(name).ok_or_else(|| DataError::MissingKey {
            path: path.to_path_buf(),
            key: format!("{INFOS}/{name}"),
        })
    }

    /// The stream split after every `timeouts` or `terminals` flag: half-open row ranges that
    /// cover all rows in order (the last one may end without a flag).
    pub fn timeout_segments(&self) -> Vec<Range<usize>> {
        let mut segments = Vec::new();
        let mut start = 0;
        for t in 0..self.len() {
            if self.timeouts[t] || self.terminals[t] {
                segments.push(start..t + 1);
                start = t + 1;
            }
        }
        if start < self.len() {
            segments.push(start..self.len());
        }
        segments
    }

    /// Checks the invariants of the layout: at least one row, the same `N` everywhere, and finite
    /// floats. `path` is used in the error.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let n = self.len();
        if n == 0 {
            return Err(DataError::Empty { path: path.to_path_buf() });
        }
        let rows = |key: &str, found: Vec<usize>, rows: usize| -> Result<()> {
            if rows != n {
                return Err(DataError::Shape {
                    path: path.to_path_buf(),
                    key: key.to_string(),
                    expected: format!("{n} rows (the length of 'rewards')"),
                    found,
                });
            }
            Ok(())
        };
        rows("observations", self.observations.shape().to_vec(), self.observations.nrows())?;
        rows("actions", self.actions.shape().to_vec(), self.actions.nrows())?;
        rows("terminals", vec![self.terminals.len()], self.terminals.len())?;
        rows("timeouts", vec![self.timeouts.len()], self.timeouts.len())?;
        check_finite(path, "observations", self.observations.view())?;
        check_finite(path, "actions", self.actions.view())?;
        if let Some(row) = self.rewards.iter().position(|v| !v.is_finite()) {
            return Err(DataError::NonFinite {
                path: path.to_path_buf(),
                key: "rewards".into(),
                row,
            });
        }
        for (name, arr) in &self.infos {
            let key = format!("{INFOS}/{name}");
            rows(&key, arr.shape().to_vec(), arr.nrows())?;
            check_finite(path, &key, arr.view())?;
        }
        Ok(())
    }

    /// Reads a D4RL-layout file. Requires `observations`, `actions`, `rewards`, `terminals` and
    /// `timeouts`; reads every dataset under `infos/`. Checks shapes, types and finiteness and
    /// names the file and key of the first problem.
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let file = open(path)?;
        let observations = read_f32_2d(&file, path, "observations")?;
        let actions = read_f32_2d(&file, path, "actions")?;
        let rewards = read_f32_1d(&file, path, "rewards")?;
        let terminals = read_bool_1d(&file, path, "terminals")?;
        let timeouts = read_bool_1d(&file, path, "timeouts")?;
        let mut infos = BTreeMap::new();
        if file.link_exists(INFOS) {
            let group = file.group(INFOS).map_err(|e| hdf5_err(path, INFOS, e))?;
            let names = group.member_names().map_err(|e| hdf5_err(path, INFOS, e))?;
            for name in names {
                let key = format!("{INFOS}/{name}");
                if group.dataset(&name).is_ok() {
                    infos.insert(name, read_f32_2d(&file, path, &key)?);
                }
            }
        }
        let dataset = D4rlDataset { observations, actions, rewards, terminals, timeouts, infos };
        dataset.validate(path)?;
        Ok(dataset)
    }

    /// Writes the dataset in D4RL's layout, gzip-compressed, with `attributes` on the root group.
    ///
    /// The file is written to a temporary name in the same folder and renamed into place, so an
    /// interrupted write never leaves a partial file at `path`. Object timestamps are off, so the
    /// same data and attributes give the same bytes.
    pub fn write(&self, path: impl AsRef<Path>, attributes: &Attributes) -> Result<()> {
        let path = path.as_ref();
        self.validate(path)?;
        let tmp = temp_path(path);
        let result = self.write_to(&tmp, attributes);
        if let Err(e) = result {
            let _ = std::fs::remove_file(&tmp);
            return Err(e);
        }
        std::fs::rename(&tmp, path).map_err(|source| DataError::Io { path: path.into(), source })
    }

    fn write_to(&self, path: &Path, attributes: &Attributes) -> Result<()> {
        let file = hdf5::File::with_options()
            .with_fcpl(|p| p.obj_track_times(false))
            .create(path)
            .map_err(|e| hdf5_err(path, "/", e))?;
        write_2d(&file, path, "observations", self.observations.view())?;
        write_2d(&file, path, "actions", self.actions.view())?;
        write_1d(&file, path, "rewards", &self.rewards)?;
        write_1d(&file, path, "terminals", &self.terminals)?;
        write_1d(&file, path, "timeouts", &self.timeouts)?;
        if !self.infos.is_empty() {
            file.create_group_builder()
                .obj_track_times(false)
                .create(INFOS)
                .map_err(|e| hdf5_err(path, INFOS, e))?;
            for (name, arr) in &self.infos {
                write_2d(&file, path, &format!("{INFOS}/{name}"), arr.view())?;
            }
        }
        for (name, value) in attributes {
            let value: VarLenUnicode = value.parse().map_err(|e| DataError::Hdf5 {
                path: path.into(),
                key: format!("@{name}"),
                message: format!("{e}"),
            })?;
            file.new_attr::<VarLenUnicode>()
                .shape(())
                .create(name.as_str())
                .and_then(|a| a.as_writer().write_scalar(&value))
                .map_err(|e| hdf5_err(path, &format!("@{name}"), e))?;
        }
        file.close().map_err(|e| hdf5_err(path, "/", e))
    }
}

/// Reads the string attributes of the root group (others are shown as their type).
pub fn read_attributes(path: impl AsRef<Path>) -> Result<Attributes> {
    let path = path.as_ref();
    let file = open(path)?;
    let mut out = Attributes::new();
    for name in file.attr_names().map_err(|e| hdf5_err(path, "/", e))? {
        let attr = file.attr(&name).map_err(|e| hdf5_err(path, &format!("@{name}"), e))?;
        let value = match attr.as_reader().read_scalar::<VarLenUnicode>() {
            Ok(s) => s.to_string(),
            Err(_) => match attr.dtype().and_then(|d| d.to_descriptor()) {
                Ok(d) => format!("<{d} {:?}>", attr.shape()),
                Err(_) => "<unreadable>".to_string(),
            },
        };
        out.insert(name, value);
    }
    Ok(out)
}

/// One dataset of a file, as `inspect` lists it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EntrySummary {
    /// Full key, e.g. `infos/qpos`.
    pub key: String,
    /// Shape.
    pub shape: Vec<usize>,
    /// Element type, e.g. `float32`, `bool`.
    pub dtype: String,
    /// Filters, e.g. `deflate(4)`.
    pub filters: Vec<String>,
}

/// Lists every dataset of any HDF5 file, depth first in name order.
pub fn list_entries(path: impl AsRef<Path>) -> Result<Vec<EntrySummary>> {
    let path = path.as_ref();
    let file = open(path)?;
    let mut out = Vec::new();
    walk(path, &file, "", &mut out)?;
    Ok(out)
}

fn walk(path: &Path, group: &hdf5::Group, prefix: &str, out: &mut Vec<EntrySummary>) -> Result<()> {
    let key_of = |name: &str| {
        if prefix.is_empty() { name.to_string() } else { format!("{prefix}/{name}") }
    };
    let mut names = group.member_names().map_err(|e| hdf5_err(path, prefix, e))?;
    names.sort();
    for name in names {
        let key = key_of(&name);
        if let Ok(ds) = group.dataset(&name) {
            let dtype = ds
                .dtype()
                .and_then(|d| d.to_descriptor())
                .map(|d| d.to_string())
                .unwrap_or_else(|_| "unknown".into());
            let filters = ds.filters().iter().map(|f| format!("{f:?}")).collect();
            out.push(EntrySummary { key, shape: ds.shape(), dtype, filters });
        } else if let Ok(sub) = group.group(&name) {
            walk(path, &sub, &key, out)?;
        }
    }
    Ok(())
}

/// Per-column statistics of a `[N, k]` array.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ColumnStats {
    /// Minimum.
    pub min: f64,
    /// Maximum.
    pub max: f64,
    /// Mean.
    pub mean: f64,
    /// Standard deviation (population).
    pub std: f64,
}

/// Statistics of every column of `array`.
pub fn column_stats(array: ArrayView2<'_, f32>) -> Vec<ColumnStats> {
    array
        .axis_iter(Axis(1))
        .map(|col| {
            let n = col.len().max(1) as f64;
            let (mut min, mut max, mut sum, mut sq) = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0.0);
            for &v in col {
                let v = v as f64;
                min = min.min(v);
                max = max.max(v);
                sum += v;
                sq += v * v;
            }
            let mean = sum / n;
            ColumnStats { min, max, mean, std: (sq / n - mean * mean).max(0.0).sqrt() }
        })
        .collect()
}

fn open(path: &Path) -> Result<hdf5::File> {
    let mut signature = [0u8; 8];
    match std::fs::File::open(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(DataError::NotFound { path: path.into() });
        }
        Err(source) => {
            return Err(DataError::Io { path: path.into(), source });
        }
        Ok(mut f) => {
            // A file shorter than the signature cannot be HDF5 either.
            if f.read_exact(&mut signature).is_err() || signature != HDF5_SIGNATURE {
                return Err(DataError::NotHdf5 { path: path.into() });
            }
        }
    }
    hdf5::File::open(path)
        .map_err(|e| DataError::Corrupt { path: path.into(), message: e.to_string() })
}

fn hdf5_err(path: &Path, key: &str, e: hdf5::Error) -> DataError {
    DataError::Hdf5 { path: path.into(), key: key.to_string(), message: e.to_string() }
}

fn dataset(file: &hdf5::File, path: &Path, key: &str) -> Result<(hdf5::Dataset, TypeDescriptor)> {
    if !link_exists(file, key) {
        return Err(DataError::MissingKey { path: path.into(), key: key.into() });
    }
    let ds = file.dataset(key).map_err(|e| hdf5_err(path, key, e))?;
    let dtype = ds.dtype().and_then(|d| d.to_descriptor()).map_err(|e| hdf5_err(path, key, e))?;
    Ok((ds, dtype))
}

/// `link_exists` on a nested key fails if an intermediate group is missing; check level by level.
fn link_exists(file: &hdf5::File, key: &str) -> bool {
    let mut prefix = String::new();
    for part in key.split('/') {
        if !prefix.is_empty() {
            prefix.push('/');
        }
        prefix.push_str(part);
        if !file.link_exists(&prefix) {
            return false;
        }
    }
    true
}

fn read_f32_2d(file: &hdf5::File, path: &Path, key: &str) -> Result<Array2<f32>> {
    let (ds, dtype) = dataset(file, path, key)?;
    let shape = ds.shape();
    let (n, k) = match shape.as_slice() {
        [n] => (*n, 1),
        [n, k] => (*n, *k),
        _ => {
            return Err(DataError::Shape {
                path: path.into(),
                key: key.into(),
                expected: "[N] or [N, k]".into(),
                found: shape,
            });
        }
    };
    let flat: Vec<f32> = match dtype {
        TypeDescriptor::Float(hdf5::types::FloatSize::U4) => ds.read_raw::<f32>(),
        TypeDescriptor::Float(_) => {
            ds.read_raw::<f64>().map(|v| v.into_iter().map(|x| x as f32).collect())
        }
        other => {
            return Err(DataError::Dtype {
                path: path.into(),
                key: key.into(),
                expected: "a float type",
                found: other.to_string(),
            });
        }
    }
    .map_err(|e| hdf5_err(path, key, e))?;
    Ok(Array2::from_shape_vec((n, k), flat).expect("HDF5 returned shape-many elements"))
}

fn read_f32_1d(file: &hdf5::File, path: &Path, key: &str) -> Result<Array1<f32>> {
    let arr = read_f32_2d(file, path, key)?;
    if arr.ncols() != 1 {
        return Err(DataError::Shape {
            path: path.into(),
            key: key.into(),
            expected: "[N]".into(),
            found: arr.shape().to_vec(),
        });
    }
    let n = arr.len();
    Ok(arr.into_shape_with_order(n).expect("one column"))
}

fn read_bool_1d(file: &hdf5::File, path: &Path, key: &str) -> Result<Array1<bool>> {
    let (ds, dtype) = dataset(file, path, key)?;
    if ds.ndim() != 1 {
        return Err(DataError::Shape {
            path: path.into(),
            key: key.into(),
            expected: "[N]".into(),
            found: ds.shape(),
        });
    }
    let values: Vec<bool> = match dtype {
        TypeDescriptor::Boolean => ds.read_raw::<bool>(),
        // Some converters write flags as 0/1 integers or floats.
        TypeDescriptor::Unsigned(_) | TypeDescriptor::Integer(_) => {
            ds.read_raw::<i64>().map(|v| v.into_iter().map(|x| x != 0).collect())
        }
        TypeDescriptor::Float(_) => {
            ds.read_raw::<f64>().map(|v| v.into_iter().map(|x| x != 0.0).collect())
        }
        other => {
            return Err(DataError::Dtype {
                path: path.into(),
                key: key.into(),
                expected: "bool",
                found: other.to_string(),
            });
        }
    }
    .map_err(|e| hdf5_err(path, key, e))?;
    Ok(Array1::from(values))
}

fn write_2d(file: &hdf5::File, path: &Path, key: &str, arr: ArrayView2<'_, f32>) -> Result<()> {
    let rows = arr.nrows().clamp(1, CHUNK_ROWS);
    file.new_dataset_builder()
        .chunk((rows, arr.ncols().max(1)))
        .deflate(GZIP_LEVEL)
        .with_data(arr.as_standard_layout().view())
        .create(key)
        .map(|_| ())
        .map_err(|e| hdf5_err(path, key, e))
}

fn write_1d<T: hdf5::H5Type>(
    file: &hdf5::File,
    path: &Path,
    key: &str,
    arr: &Array1<T>,
) -> Result<()> {
    let rows = arr.len().clamp(1, CHUNK_ROWS);
    file.new_dataset_builder()
        .chunk(rows)
        .deflate(GZIP_LEVEL)
        .with_data(arr.view())
        .create(key)
        .map(|_| ())
        .map_err(|e| hdf5_err(path, key, e))
}

fn check_finite(path: &Path, key: &str, arr: ArrayView2<'_, f32>) -> Result<()> {
    match arr.rows().into_iter().position(|row| row.iter().any(|v| !v.is_finite())) {
        Some(row) => Err(DataError::NonFinite { path: path.into(), key: key.into(), row }),
        None => Ok(()),
    }
}

fn temp_path(path: &Path) -> PathBuf {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    path.with_file_name(format!(".{name}.partial-{}", std::process::id()))
}
