//! Per-dimension normalisers, fitted on the training data and saved beside the model so that
//! evaluation uses exactly the training statistics.

use serde::{Deserialize, Serialize};

/// A per-dimension affine normalisation, in one of two kinds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum Normalizer {
    /// The paper's: `2 (x - min) / (max - min) - 1`, mapping the data range to `[-1, 1]`. A
    /// constant dimension (`max == min`) maps to 0.
    MinMax {
        /// Per-dimension minimum.
        min: Vec<f32>,
        /// Per-dimension maximum.
        max: Vec<f32>,
    },
    /// `(x - mean) / std`; a constant dimension (`std == 0`) is only shifted.
    Gaussian {
        /// Per-dimension mean.
        mean: Vec<f32>,
        /// Per-dimension standard deviation (population).
        std: Vec<f32>,
    },
}

/// Which normaliser to fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum NormalizerKind {
    /// [`Normalizer::MinMax`] (the paper's).
    #[default]
    MinMax,
    /// [`Normalizer::Gaussian`].
    Gaussian,
}

impl Normalizer {
    /// Fits a normaliser of `kind` to row-major `data` with `dim` columns.
    pub fn fit(kind: NormalizerKind, data: &[f32], dim: usize) -> Self {
        assert!(dim > 0 && data.len().is_multiple_of(dim), "data is not [N, {dim}]");
        let n = (data.len() / dim).max(1) as f64;
        match kind {
            NormalizerKind::MinMax => {
                let (mut min, mut max) = (vec![f32::INFINITY; dim], vec![f32::NEG_INFINITY; dim]);
                for row in data.chunks_exact(dim) {
                    for j in 0..dim {
                        min[j] = min[j].min(row[j]);
                        max[j] = max[j].max(row[j]);
                    }
                }
                Normalizer::MinMax { min, max }
            }
            NormalizerKind::Gaussian => {
                let (mut sum, mut sq) = (vec![0f64; dim], vec![0f64; dim]);
                for row in data.chunks_exact(dim) {
                    for j in 0..dim {
                        sum[j] += row[j] as f64;
                        sq[j] += (row[j] as f64).powi(2);
                    }
                }
                let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
                let std = sq
                    .iter()
                    .zip(&mean)
                    .map(|(s, m)| (s / n - m * m).max(0.0).sqrt() as f32)
                    .collect();
                Normalizer::Gaussian { mean: mean.into_iter().map(|m| m as f32).collect(), std }
            }
        }
    }

    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        match self {
            Normalizer::MinMax { min, .. } => min.len(),
            Normalizer::Gaussian { mean, .. } => mean.len(),
        }
    }

    /// `(shift, scale, offset)` of dimension `j`: normalised = (x - shift) * scale - offset.
    fn affine(&self, j: usize) -> (f32, f32, f32) {
        match self {
            Normalizer::MinMax { min, max } => {
                let range = max[j] - min[j];
                if range > 0.0 { (min[j], 2.0 / range, 1.0) } else { (min[j], 0.0, 0.0) }
            }
            Normalizer::Gaussian { mean, std } => {
                (mean[j], if std[j] > 0.0 { 1.0 / std[j] } else { 1.0 }, 0.0)
            }
        }
    }

    /// `(shift, scale, offset)` of every dimension: normalised = `(x - shift) * scale - offset`.
    pub fn coefficients(&self) -> Vec<(f32, f32, f32)> {
        (0..self.dim()).map(|j| self.affine(j)).collect()
    }

    /// Normalises row-major `data` (`[*, dim]`) in place.
    pub fn normalize(&self, data: &mut [f32]) {
        let dim = self.dim();
        let coef: Vec<_> = (0..dim).map(|j| self.affine(j)).collect();
        for row in data.chunks_exact_mut(dim) {
            for (x, &(shift, scale, offset)) in row.iter_mut().zip(&coef) {
                *x = (*x - shift) * scale - offset;
            }
        }
    }

    /// Inverts [`Normalizer::normalize`] in place (a constant min-max dimension returns to its
    /// constant).
    pub fn unnormalize(&self, data: &mut [f32]) {
        let dim = self.dim();
        let coef: Vec<_> = (0..dim).map(|j| self.affine(j)).collect();
        for row in data.chunks_exact_mut(dim) {
            for (x, &(shift, scale, offset)) in row.iter_mut().zip(&coef) {
                *x = if scale > 0.0 { (*x + offset) / scale + shift } else { shift };
            }
        }
    }

    /// The normaliser of a subset of the dimensions, in the given order (e.g. the goal's
    /// dimensions of an observation normaliser: goals are normalised like the states they are).
    pub fn select(&self, dims: &[usize]) -> Normalizer {
        let pick = |v: &[f32]| dims.iter().map(|&d| v[d]).collect();
        match self {
            Normalizer::MinMax { min, max } => {
                Normalizer::MinMax { min: pick(min), max: pick(max) }
            }
            Normalizer::Gaussian { mean, std } => {
                Normalizer::Gaussian { mean: pick(mean), std: pick(std) }
            }
        }
    }

    /// As JSON, for saving beside a checkpoint.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("plain numbers serialise")
    }

    /// From [`Normalizer::to_json`]'s output.
    pub fn from_json(text: &str) -> Result<Self, serde_json::Error> {
        serde_json::from_str(text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_selection_normalises_like_its_source_dimensions() {
        let data = [0.0, 10.0, -4.0, 2.0, 20.0, 4.0];
        let full = Normalizer::fit(NormalizerKind::MinMax, &data, 3);
        let goal = full.select(&[2, 0]);
        let mut row = [1.0, 5.0, 0.0];
        full.normalize(&mut row);
        let mut g = [0.0, 1.0];
        goal.normalize(&mut g);
        assert_eq!(g, [row[2], row[0]]);
    }

    const DATA: [f32; 8] = [0.0, 5.0, 2.0, 5.0, 4.0, 5.0, 1.0, 5.0]; // [4, 2]: second column constant

    #[test]
    fn min_max_maps_the_range_to_minus_one_one() {
        let n = Normalizer::fit(NormalizerKind::MinMax, &DATA, 2);
        let mut x = DATA;
        n.normalize(&mut x);
        assert_eq!(x, [-1.0, 0.0, 0.0, 0.0, 1.0, 0.0, -0.5, 0.0]);
        n.unnormalize(&mut x);
        assert_eq!(x, DATA);
    }

    #[test]
    fn gaussian_standardises_and_round_trips() {
        let n = Normalizer::fit(NormalizerKind::Gaussian, &DATA, 2);
        let mut x = DATA;
        n.normalize(&mut x);
        let col: Vec<f32> = x.iter().step_by(2).copied().collect();
        let mean: f32 = col.iter().sum::<f32>() / 4.0;
        let var: f32 = col.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / 4.0;
        assert!(mean.abs() < 1e-6 && (var - 1.0).abs() < 1e-5, "{mean} {var}");
        assert_eq!(x[1], 0.0);
        n.unnormalize(&mut x);
        for (a, b) in x.iter().zip(DATA) {
            assert!((a - b).abs() < 1e-6);
        }
    }

    #[test]
    fn json_round_trip_keeps_every_bit() {
        let data: Vec<f32> = (0..300).map(|i| (i as f32 * 0.37).sin() * 3.3).collect();
        for kind in [NormalizerKind::MinMax, NormalizerKind::Gaussian] {
            let n = Normalizer::fit(kind, &data, 3);
            let back = Normalizer::from_json(&n.to_json()).unwrap();
            assert_eq!(back, n);
        }
        assert!(
            Normalizer::from_json(r#"{"kind": "min-max", "min": [0], "max": [1], "x": 1}"#)
                .is_err()
        );
    }
}

/// The normalisers of a diffusion model's inputs: observations, actions, and goals (the
/// observation normaliser restricted to the goal's dimensions). The critic sees raw values.
#[derive(Debug, Clone, PartialEq)]
pub struct Normalizers {
    /// Observations.
    pub obs: Normalizer,
    /// Actions.
    pub act: Normalizer,
    /// Goals.
    pub goal: Normalizer,
}

impl Normalizers {
    /// The triple of `obs` and `act`, goals by `obs` restricted to `goal_map`'s dimensions.
    pub fn new(obs: Normalizer, act: Normalizer, goal_map: &crate::GoalMap) -> Self {
        Normalizers { goal: obs.select(&goal_map.dims), obs, act }
    }
}
