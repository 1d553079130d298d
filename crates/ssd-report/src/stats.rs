//! Mean and standard error over training seeds.

use serde::{Deserialize, Serialize};

/// Mean, standard error and count over training seeds.
///
/// The standard error is `s / sqrt(n)` with the sample standard deviation `s` (divisor `n - 1`),
/// and 0 for a single seed: the paper's "mean and standard error over 5 seeds".
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stat {
    /// The mean over seeds.
    pub mean: f64,
    /// The standard error of the mean (`s / sqrt(n)`; 0 when `n == 1`).
    pub stderr: f64,
    /// How many seeds.
    pub n: usize,
}

impl Stat {
    /// The statistics of `values` (one per seed); `None` when there are none.
    ///
    /// The values are taken as they are: callers drop non-finite ones first (the tables do).
    pub fn of(values: &[f64]) -> Option<Stat> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let stderr = if n == 1 {
            0.0
        } else {
            let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            (var / n as f64).sqrt()
        };
        Some(Stat { mean, stderr, n })
    }

    /// The mean of several means (e.g. the tables' average over tasks), with the standard error
    /// of that mean taken as independent: `sqrt(sum se_i^2) / k`; `n` is the smallest count.
    pub fn mean_of(stats: &[Stat]) -> Option<Stat> {
        let k = stats.len();
        if k == 0 {
            return None;
        }
        let mean = stats.iter().map(|s| s.mean).sum::<f64>() / k as f64;
        let stderr = stats.iter().map(|s| s.stderr.powi(2)).sum::<f64>().sqrt() / k as f64;
        let n = stats.iter().map(|s| s.n).min().unwrap_or(0);
        Some(Stat { mean, stderr, n })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn standard_error_uses_the_sample_deviation() {
        // s = 1 (divisor n - 1 = 2), se = 1 / sqrt(3).
        let s = Stat::of(&[1.0, 2.0, 3.0]).unwrap();
        assert_eq!(s.n, 3);
        assert!((s.mean - 2.0).abs() < 1e-12);
        assert!((s.stderr - 1.0 / 3f64.sqrt()).abs() < 1e-12);
        // Two seeds 140, 150: s = sqrt(50), se = s / sqrt(2) = 5.
        let s = Stat::of(&[140.0, 150.0]).unwrap();
        assert!((s.mean - 145.0).abs() < 1e-12 && (s.stderr - 5.0).abs() < 1e-12);
    }

    #[test]
    fn one_seed_has_no_error_and_none_has_no_stat() {
        assert_eq!(Stat::of(&[7.5]), Some(Stat { mean: 7.5, stderr: 0.0, n: 1 }));
        assert_eq!(Stat::of(&[]), None);
    }

    #[test]
    fn mean_of_means_propagates_the_errors() {
        let a = Stat { mean: 1.0, stderr: 3.0, n: 5 };
        let b = Stat { mean: 3.0, stderr: 4.0, n: 3 };
        let m = Stat::mean_of(&[a, b]).unwrap();
        assert_eq!(m, Stat { mean: 2.0, stderr: 2.5, n: 3 });
        assert_eq!(Stat::mean_of(&[]), None);
    }
}
