//! D4RL-layout HDF5 files: the released Maze2D files and the ones `gen-data` writes.
//!
//! Layout (as in the released files): `observations` `[N, obs_dim]` f32, `actions`
//! `[N, act_dim]` f32, `rewards` `[N]` f32, `terminals` `[N]` bool, `timeouts` `[N]` bool, and
//! per-step extras under `infos/` (Maze2D: `infos/goal`, `infos/qpos`, `infos/qvel`, each
//! `[N, 2]`), all gzip-compressed. Booleans are stored as h5py stores numpy's `bool`: an 8-bit
//! enum with members `FALSE = 0` and `TRUE = 1`.

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;

use hdf5::types::VarLenUnicode;
use ndarray::{Array1, Array2, ArrayView2, Axis};

use crate::error::{DataError, Result};
use crate::h5::{
    create, hdf5_err, open, read_bool_1d, read_f32_1d, read_f32_2d, write_1d, write_2d,
    write_atomic, write_attributes,
};

/// The group holding the per-step extras.
pub const INFOS: &str = "infos";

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
        write_atomic(path, |tmp| self.write_to(tmp, attributes))
    }

    fn write_to(&self, path: &Path, attributes: &Attributes) -> Result<()> {
        let file = create(path)?;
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
        write_attributes(&file, path, attributes)?;
        file.close().map_err(|e| hdf5_err(path, "/", e))
    }
}

/// Reads the string attributes of the root group (others are shown as their type).
pub fn read_attributes(path: impl AsRef<Path>) -> Result<Attributes> {
    let path = path.as_ref();
    let file = open(path)?;
    crate::h5::check_global_heaps(path)?;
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

fn check_finite(path: &Path, key: &str, arr: ArrayView2<'_, f32>) -> Result<()> {
    match arr.rows().into_iter().position(|row| row.iter().any(|v| !v.is_finite())) {
        Some(row) => Err(DataError::NonFinite { path: path.into(), key: key.into(), row }),
        None => Ok(()),
    }
}
