//! Fetch offline data in GoFAR's layout, stored as HDF5.
//!
//! GoFAR's buffers are pickled dicts of numpy arrays; we store the same arrays under the same
//! names in HDF5: `o` `[N, T, obs_dim]` observations, `ag` `[N, T, 3]` achieved goals, `g`
//! `[N, T-1, 3]` desired goals and `u` `[N, T-1, 4]` actions, for `N` episodes of `T`
//! observations (GoFAR: T = 50, obs_dim 25; Reach 10). All f32, gzip-compressed.

use std::path::Path;

use crate::d4rl::Attributes;
use crate::error::{DataError, Result};
use crate::h5::{
    create, hdf5_err, open, read_f32_any, write_atomic, write_attributes, write_f32_nd,
};

/// Episodes of a Fetch task in GoFAR's layout, as contiguous row-major f32 arrays.
#[derive(Debug, Clone, PartialEq)]
pub struct FetchDataset {
    /// Episodes `N`.
    pub n_episodes: usize,
    /// Observations per episode `T` (actions and desired goals: `T - 1`).
    pub obs_per_episode: usize,
    /// Observation size.
    pub obs_dim: usize,
    /// `[N, T, obs_dim]`
    pub o: Vec<f32>,
    /// `[N, T, 3]`
    pub ag: Vec<f32>,
    /// `[N, T-1, 3]`
    pub g: Vec<f32>,
    /// `[N, T-1, 4]`
    pub u: Vec<f32>,
}

/// Goal size of every Fetch task.
pub const FETCH_GOAL_DIM: usize = 3;
/// Action size of every Fetch task.
pub const FETCH_ACTION_DIM: usize = 4;

impl FetchDataset {
    /// Checks the array lengths against `N`, `T` and the sizes, and that all values are finite.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let (n, t, d) = (self.n_episodes, self.obs_per_episode, self.obs_dim);
        if n == 0 || t < 2 {
            return Err(DataError::Empty { path: path.into() });
        }
        for (key, data, shape) in [
            ("o", &self.o, [n, t, d]),
            ("ag", &self.ag, [n, t, FETCH_GOAL_DIM]),
            ("g", &self.g, [n, t - 1, FETCH_GOAL_DIM]),
            ("u", &self.u, [n, t - 1, FETCH_ACTION_DIM]),
        ] {
            if data.len() != shape.iter().product::<usize>() {
                return Err(DataError::Shape {
                    path: path.into(),
                    key: key.into(),
                    expected: format!("{shape:?}"),
                    found: vec![data.len()],
                });
            }
            let row_len = shape[2];
            if let Some(i) = data.iter().position(|v| !v.is_finite()) {
                return Err(DataError::NonFinite {
                    path: path.into(),
                    key: key.into(),
                    row: i / row_len,
                });
            }
        }
        Ok(())
    }

    /// Reads a file in this layout, checking shapes, types and finiteness.
    pub fn read(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let file = open(path)?;
        let (o, o_shape) = read_f32_any(&file, path, "o")?;
        let [n, t, obs_dim] = rank3(path, "o", &o_shape, None)?;
        let (ag, s) = read_f32_any(&file, path, "ag")?;
        rank3(path, "ag", &s, Some([n, t, FETCH_GOAL_DIM]))?;
        let (g, s) = read_f32_any(&file, path, "g")?;
        rank3(path, "g", &s, Some([n, t.saturating_sub(1), FETCH_GOAL_DIM]))?;
        let (u, s) = read_f32_any(&file, path, "u")?;
        rank3(path, "u", &s, Some([n, t.saturating_sub(1), FETCH_ACTION_DIM]))?;
        let data = FetchDataset { n_episodes: n, obs_per_episode: t, obs_dim, o, ag, g, u };
        data.validate(path)?;
        Ok(data)
    }

    /// Writes the dataset (atomically, see [`crate::D4rlDataset::write`]) with `attributes`.
    pub fn write(&self, path: impl AsRef<Path>, attributes: &Attributes) -> Result<()> {
        let path = path.as_ref();
        self.validate(path)?;
        let (n, t, d) = (self.n_episodes, self.obs_per_episode, self.obs_dim);
        write_atomic(path, |tmp| {
            let file = create(tmp)?;
            write_f32_nd(&file, tmp, "o", &self.o, &[n, t, d])?;
            write_f32_nd(&file, tmp, "ag", &self.ag, &[n, t, FETCH_GOAL_DIM])?;
            write_f32_nd(&file, tmp, "g", &self.g, &[n, t - 1, FETCH_GOAL_DIM])?;
            write_f32_nd(&file, tmp, "u", &self.u, &[n, t - 1, FETCH_ACTION_DIM])?;
            write_attributes(&file, tmp, attributes)?;
            file.close().map_err(|e| hdf5_err(tmp, "/", e))
        })
    }
}

fn rank3(
    path: &Path,
    key: &str,
    shape: &[usize],
    expected: Option<[usize; 3]>,
) -> Result<[usize; 3]> {
    let err = |expected: String| DataError::Shape {
        path: path.into(),
        key: key.into(),
        expected,
        found: shape.to_vec(),
    };
    let [a, b, c] = shape else {
        return Err(err(expected.map_or("[N, T, dim]".into(), |e| format!("{e:?}"))));
    };
    if let Some(e) = expected
        && e != [*a, *b, *c]
    {
        return Err(err(format!("{e:?} (from the shape of 'o')")));
    }
    Ok([*a, *b, *c])
}
